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


def new_lammps(*, log=None, screen=False, comm=None, args=()):
    preload_mpi()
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
