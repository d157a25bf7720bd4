"""Creating LAMMPS instances with the plugin, and safe command building.

Every value that reaches a LAMMPS command goes through :func:`num`, :func:`word` or
:func:`path_arg`: numbers are formatted from floats, words must be plain identifiers, paths must
not contain whitespace, quotes or LAMMPS-special characters. LAMMPS has a ``shell`` command,
so no unchecked string is ever passed on.
"""
from __future__ import annotations

import math
import os
import re

from ._mpi import preload_mpi
from ._plugin import plugin_path

_WORD = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")
_PATH = re.compile(r"^[A-Za-z0-9_./+-]+$")


def num(x, name="value") -> str:
    """A finite number as a LAMMPS token."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a number, got {x!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{name}: expected a finite number, got {x!r}")
    return repr(v)


def integer(x, name="value") -> str:
    if isinstance(x, bool) or int(x) != x:
        raise ValueError(f"{name}: expected an integer, got {x!r}")
    return str(int(x))


def word(s, name="name") -> str:
    """An identifier (group, fix ID, material name...)."""
    if not isinstance(s, str) or not _WORD.fullmatch(s):
        raise ValueError(f"{name}: {s!r} is not a plain identifier (letters, digits, underscore)")
    return s


def path_arg(p, name="path") -> str:
    p = os.fspath(p)
    if not _PATH.fullmatch(p):
        raise ValueError(
            f"{name}: {p!r} contains characters that are not allowed in a LAMMPS file name "
            "(use letters, digits and _ . / + -)"
        )
    return p


_M_MMAP_THRESHOLD = -3  # glibc malloc.h
_MMAP_THRESHOLD_BYTES = 128 * 1024  # glibc's initial value, held fixed


def return_freed_memory() -> bool:
    """Hold glibc malloc's mmap threshold at its initial 128 KiB, so that large blocks are
    mapped on their own and go back to the system when freed. glibc otherwise raises the
    threshold after each large free (up to 32 MiB): the arrays that LAMMPS and the plugin
    re-allocate at every run set-up then come from the heap and leave it fragmented. Measured
    on the default scene's stabilisation at 50k particles, 1 rank: the free heap grew from 1.7
    to 88 MB over 9 chunks (RSS 247 -> 366 MB); with the threshold held, RSS 236 -> 264 MB.
    Once per process, before LAMMPS allocates; False where the C library is not glibc, or when
    the environment sets PYROTSPH_MALLOC=default (glibc's own dynamic threshold)."""
    global _malloc_set
    if _malloc_set is None and os.environ.get("PYROTSPH_MALLOC") == "default":
        _malloc_set = False
    if _malloc_set is None:
        import ctypes
        import ctypes.util

        try:
            libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
            _malloc_set = bool(libc.mallopt(_M_MMAP_THRESHOLD, _MMAP_THRESHOLD_BYTES))
        except (OSError, AttributeError):  # not glibc (no mallopt): nothing to hold
            _malloc_set = False
    return _malloc_set


_malloc_set = None


def new_lammps(*, log=None, screen=False, comm=None, args=()):
    preload_mpi()
    return_freed_memory()
    from mpi4py import MPI
    import lammps

    cmdargs = ["-nocite"]
    cmdargs += ["-log", path_arg(log, "log")] if log else ["-log", "none"]
    if not screen:
        cmdargs += ["-screen", "none"]
    cmdargs += list(args)
    lmp = lammps.lammps(cmdargs=cmdargs, comm=comm if comm is not None else MPI.COMM_WORLD)
    if not lmp.has_style("pair", "rotsph/solid"):
        # the `lammps.plugins` entry point should have loaded it: say so, do not hide it
        import warnings

        warnings.warn("pyrotsph: the lammps.plugins entry point did not load the plugin; loading "
                      f"{plugin_path()} with 'plugin load' (input scripts run with lmp will not find it)",
                      RuntimeWarning, stacklevel=3)
        lmp.command(f"plugin load {path_arg(plugin_path(), 'plugin')}")
    return lmp


def create_atoms(lmp, ids, types, x, v) -> int:
    """lammps_create_atoms from numpy arrays, without the Python lists the lammps module's
    wrapper asks for (at 100k atoms, ~30 MB of Python objects on every rank and ~0.1 s per
    call). ids (n,), types (n,), x and v (n, 3) [m, m/s]; every rank passes all atoms and each
    keeps those in its sub-domain. Returns the number made, over all ranks."""
    import ctypes

    import numpy as np
    from lammps.core import ExceptionCheck

    n = len(ids)
    tag = np.ascontiguousarray(ids, dtype=np.int64 if ctypes.sizeof(lmp.c_tagint) == 8 else np.int32)
    typ = np.ascontiguousarray(types, dtype=np.intc)
    xs = np.ascontiguousarray(x, dtype=np.float64).reshape(n * 3)
    vs = np.ascontiguousarray(v, dtype=np.float64).reshape(n * 3)
    f = lmp.lib.lammps_create_atoms
    f.argtypes = [ctypes.c_void_p, ctypes.c_int] + [ctypes.c_void_p] * 5 + [ctypes.c_int]
    f.restype = ctypes.c_int
    with ExceptionCheck(lmp):
        return f(lmp.lmp, n, tag.ctypes.data, typ.ctypes.data, xs.ctypes.data, vs.ctypes.data, None, 0)
