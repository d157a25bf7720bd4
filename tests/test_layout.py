"""The package's layers (docs/DEVELOPING.md): cli -> studies -> experiment -> family -> phases ->
engine -> base. Every import inside pyrotsph, lazy ones in functions included, goes to its own
layer or below; none goes up."""
import ast
import os

from conftest import REPO

PKG = os.path.join(REPO, "pyrotsph")
#: layer of each top-level name under pyrotsph (higher imports lower)
LAYERS = {"cli": 6, "studies": 5, "experiment": 4, "outputs": 4, "preflight": 4, "family": 3, "phases": 2, "engine": 1,
          "scene": 0, "physics": 0, "particles": 0, "frames": 0, "budgets": 0, "_compat": 0,
          "__init__": 7}  # the package's face: re-exports the public API (lazily)


def _modules():
    for root, _, files in os.walk(PKG):
        for f in files:
            if f.endswith(".py"):
                rel = os.path.relpath(os.path.join(root, f), PKG)[:-3].split(os.sep)
                yield rel, os.path.join(root, f)


def _targets(rel, tree):
    """Top-level names under pyrotsph that a module imports."""
    pkg = rel[:-1]  # the package the module is in, relative to pyrotsph
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = pkg[:len(pkg) - (node.level - 1)] if node.level > 1 else pkg
            parts = base + (node.module.split(".") if node.module else [])
            if parts:
                yield parts[0], node.lineno
            else:  # from . import x (at the top level): each name is a module
                for a in node.names:
                    yield a.name, node.lineno
        elif isinstance(node, ast.ImportFrom) and (node.module or "").startswith("pyrotsph."):
            yield node.module.split(".")[1], node.lineno
        elif isinstance(node, ast.Import):
            for a in node.names:
                if a.name.startswith("pyrotsph."):
                    yield a.name.split(".")[1], node.lineno


def test_imports_only_go_down():
    bad = []
    for rel, path in _modules():
        own = LAYERS[rel[0] if len(rel) > 1 else rel[0]]
        tree = ast.parse(open(path).read())
        for name, line in _targets(rel, tree):
            if name in LAYERS and LAYERS[name] > own:
                bad.append(f"{'/'.join(rel)}.py:{line} imports {name} (layer {LAYERS[name]} > {own})")
    assert not bad, "\n".join(bad)


def test_no_flat_folder():
    """No package folder holds more than 12 modules (issue 20)."""
    for root, _, files in os.walk(PKG):
        mods = [f for f in files if f.endswith(".py") and f != "__init__.py"]
        assert len(mods) <= 12, (root, len(mods))
