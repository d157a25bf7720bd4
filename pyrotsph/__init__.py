"""pyrotsph — solid-body SPH + N-body for asteroid collisions with rotating targets.

The physics runs in LAMMPS through the pyrotsph plugin (styles ``rotsph/...``); this package
sets LAMMPS up, describes scenes and analyses results.
"""
from . import _compat
from .engine._mpi import preload_mpi
from .engine._plugin import plugin_dir, plugin_path

preload_mpi()
_compat.install()

__version__ = "0.1.0"

__all__ = ["plugin_dir", "plugin_path", "__version__", "new_lammps"]


def new_lammps(*, log=None, screen=False, comm=None, args=()):
    """A LAMMPS instance with the pyrotsph styles loaded (MPI world communicator by default).

    Parameters: ``log`` file path or None (no log file); ``screen`` echo LAMMPS output.
    """
    from .engine.lmp import new_lammps as _new

    return _new(log=log, screen=screen, comm=comm, args=args)
