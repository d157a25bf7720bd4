"""The package installs whole (issue 24, item 3): every module pyrotsph imports at run time (at
the top of a module or lazily in a function) is a standard-library module, pyrotsph itself, or
provided by a distribution in pyproject's ``dependencies`` (not only in an extra). The clean-venv
install that runs both contact modes is a step of .ci/run."""
import ast
import importlib.metadata
import os
import re
import sys

try:
    import tomllib
except ImportError:  # pragma: no cover
    import tomli as tomllib

from conftest import REPO

PKG = os.path.join(REPO, "pyrotsph")


def _project():
    with open(os.path.join(REPO, "pyproject.toml"), "rb") as f:
        return tomllib.load(f)["project"]


def _dist_name(requirement: str) -> str:
    return re.split(r"[\s<>=!~;\[]", requirement.strip(), maxsplit=1)[0].lower().replace("_", "-")


def runtime_imports() -> dict:
    """top-level module name -> the first file:line importing it (absolute imports only)."""
    found = {}
    for root, _, files in os.walk(PKG):
        for f in sorted(files):
            if not f.endswith(".py"):
                continue
            path = os.path.join(root, f)
            for node in ast.walk(ast.parse(open(path).read())):
                names = []
                if isinstance(node, ast.Import):
                    names = [a.name for a in node.names]
                elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
                    names = [node.module]
                for n in names:
                    found.setdefault(n.split(".")[0], f"{os.path.relpath(path, REPO)}:{node.lineno}")
    return found


def distributions_of(module: str) -> set:
    got = importlib.metadata.packages_distributions().get(module, [module])
    return {d.lower().replace("_", "-") for d in got}


def test_every_runtime_import_is_a_dependency():
    deps = {_dist_name(r) for r in _project()["dependencies"]}
    missing = []
    for mod, where in sorted(runtime_imports().items()):
        if mod in sys.stdlib_module_names or mod in ("pyrotsph", "__future__"):
            continue
        if not distributions_of(mod) & deps:
            missing.append(f"{mod} ({where}) from {sorted(distributions_of(mod))}")
    assert not missing, "imported at run time but not in pyproject's dependencies: " + "; ".join(missing)


def test_the_scan_sees_lazy_imports():
    """Negative control: the imports inside functions are found (scipy's are all lazy)."""
    imports = runtime_imports()
    assert imports["scipy"].startswith("pyrotsph/") and "matplotlib" in imports and "h5py" in imports
    assert "tomli" in imports  # Python < 3.11: a dependency with its marker
    tomli = [r for r in _project()["dependencies"] if _dist_name(r) == "tomli"]
    assert tomli and "python_version < '3.11'" in tomli[0]


def test_ci_installs_without_extras_and_runs_both_contact_modes():
    text = open(os.path.join(REPO, ".ci", "install_whole")).read()
    assert ".ci/install_whole" in open(os.path.join(REPO, ".ci", "run")).read()
    assert re.search(r"-m venv ", text) and re.search(r"pip install (--quiet )?\.\s*$", text, re.M)
    assert "for contacts in hard granular" in text and 'contacts = "$contacts"' in text
