"""The module names of pyrotsph 0.1's flat layout (``pyrotsph.nbody``, ``pyrotsph.analysis``, ...),
and of modules since split into packages (``pyrotsph.family.analysis``), kept importable for one
release: each is an alias of its new module, with a DeprecationWarning.
"""
import importlib
import importlib.abc
import importlib.util
import sys
import warnings

#: old module -> new module (both under pyrotsph)
MOVED = {
    "lmp": "engine.lmp", "commands": "engine.commands", "sph": "engine.sph_setup",
    "sphrun": "engine.sph_run", "checkpoint": "engine.checkpoint", "output": "engine.sph_output",
    "_mpi": "engine._mpi", "_plugin": "engine._plugin",
    "stabilize": "phases.stabilize", "fragment": "phases.fragment", "handoff": "phases.handoff",
    "nbody": "phases.nbody", "granular": "phases.granular", "results": "phases.end_state",
    "analysis": "family", "aggregates": "family.aggregates", "plots": "family.plots",
    "campaign": "studies.campaign", "campaign_plots": "studies.campaign.plots",
    "accuracy": "studies.accuracy",
}

#: module split into a package (or moved into one) -> its new module (full names)
SPLIT = {"pyrotsph.family.analysis": "pyrotsph.family",
         "pyrotsph.studies.campaign_plots": "pyrotsph.studies.campaign.plots"}


def _new_name(fullname):
    head, _, tail = fullname.partition(".")
    if head == "pyrotsph" and tail in MOVED:
        return "pyrotsph." + MOVED[tail]
    return SPLIT.get(fullname)


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname, path=None, target=None):
        if _new_name(fullname) is not None:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec):
        new = _new_name(spec.name)
        warnings.warn(f"{spec.name} is now {new}; the old name goes in the next release",
                      DeprecationWarning, stacklevel=3)
        return importlib.import_module(new)

    def exec_module(self, module):
        pass


def install():
    if not any(isinstance(f, _Alias) for f in sys.meta_path):
        sys.meta_path.append(_Alias())
