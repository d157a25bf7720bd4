"""pyrotsph — solid-body SPH + N-body for asteroid collisions with rotating targets.

The physics runs in LAMMPS through the pyrotsph plugin (styles ``rotsph/...``); this package
sets LAMMPS up, describes scenes and analyses results. The package face (imported when first
used, so ``import pyrotsph`` stays light)::

    import pyrotsph
    from pyrotsph import load_scene, run_experiment
    summary = run_experiment(load_scene("inputs/default.toml"))
    r = pyrotsph.load("out/default")
    r.summary.largest.mass_fraction, r.family.mass, r.snapshots[-1]["D"], r.nbody_history["t"]

``load_scene`` (:mod:`pyrotsph.scene`), ``run_experiment`` and ``analyse``
(:mod:`pyrotsph.experiment`), ``load`` and ``Results`` (:mod:`pyrotsph.outputs`), ``new_lammps``.
"""
from . import _compat
from .engine._mpi import preload_mpi
from .engine._plugin import plugin_dir, plugin_path

preload_mpi()
_compat.install()

__version__ = "0.1.0"

__all__ = ["plugin_dir", "plugin_path", "__version__", "new_lammps", "load_scene", "Scene", "run_experiment",
           "analyse", "load", "Results"]


def __getattr__(name):
    """The public API, imported on first use (no import cycles: the package face sits above
    every layer, docs/DEVELOPING.md)."""
    if name in ("load_scene", "Scene"):
        from . import scene as mod
    elif name in ("run_experiment", "analyse"):
        from . import experiment as mod
    elif name in ("load", "Results"):
        from . import outputs as mod
    else:
        raise AttributeError(f"module 'pyrotsph' has no attribute {name!r}")
    value = getattr(mod, name)
    globals()[name] = value
    return value


def __dir__():
    return sorted(set(globals()) | set(__all__))


def new_lammps(*, log=None, screen=False, comm=None, args=()):
    """A LAMMPS instance with the pyrotsph styles loaded (MPI world communicator by default).

    Parameters: ``log`` file path or None (no log file); ``screen`` echo LAMMPS output.
    """
    from .engine.lmp import new_lammps as _new

    return _new(log=log, screen=screen, comm=comm, args=args)
