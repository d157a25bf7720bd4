"""Make the MPI library of the PyPI ``mpich`` wheel loadable, so LAMMPS works without
LD_LIBRARY_PATH (shared/LAMMPS_NOTES.md: ``lammps.lammps()`` fails with ``libmpi.so.12`` not
found unless MPI is loaded first)."""
import ctypes
import importlib.metadata
import os

_loaded = False


def preload_mpi() -> None:
    global _loaded
    if _loaded:
        return
    # ctypes only: importing mpi4py here would call MPI_Init, and this module is imported by the
    # lammps.plugins entry point even inside the `lmp` launcher process (which must not be an
    # MPI process itself).
    for f in importlib.metadata.files("mpich") or []:
        if os.path.basename(str(f)) == "libmpi.so.12":
            ctypes.CDLL(str(f.locate()), mode=ctypes.RTLD_GLOBAL)
            _loaded = True
            return
    raise ImportError("pyrotsph: cannot find libmpi.so.12 of the 'mpich' package; pip install mpich")
