"""Entry point for LAMMPS (group ``lammps.plugins``): where ``pyrotsphplugin.so`` lives.

Kept free of imports so that ``import lammps`` can call it without importing pyrotsph itself.
An environment variable ``PYROTSPH_PLUGIN_DIR`` overrides the installed copy (developers'
builds).
"""
import os


def plugin_dir() -> str:
    override = os.environ.get("PYROTSPH_PLUGIN_DIR")
    if override:
        return override
    # pyrotsph/lib, beside the package's __init__.py (one level up from engine/)
    here = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "lib")
    if os.path.exists(os.path.join(here, "pyrotsphplugin.so")):
        return here
    # Imported from a source tree (e.g. `python -m pytest` in the repository): use the copy that
    # `pip install .` put into site-packages.
    try:
        import importlib.metadata as md

        for f in md.files("pyrotsph") or []:
            if str(f).endswith("pyrotsphplugin.so"):
                return os.path.dirname(str(f.locate()))
    except Exception:
        pass
    return here


def plugin_path() -> str:
    """Full path of the plugin library, for ``plugin load`` in an input script."""
    return os.path.join(plugin_dir(), "pyrotsphplugin.so")
