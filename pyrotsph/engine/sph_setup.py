"""Setting up a LAMMPS instance for an SPH run from a :class:`~pyrotsph.particles.Particles`.

This is the one place where the basic SPH set-up becomes LAMMPS commands; every value goes
through the checked formatters of :mod:`pyrotsph.engine.lmp`.
"""
from __future__ import annotations

import os
import tempfile

import numpy as np

from . import commands
from .lmp import num, word
from ..particles import Particles, write_data


def _kw(opts: dict, what: str) -> str:
    """Keyword options {name: value | (values...) | bool} as checked LAMMPS tokens."""
    out = []
    for k, v in opts.items():
        out.append(word(k, f"{what} keyword"))
        vals = v if isinstance(v, (tuple, list)) else (v,)
        for x in vals:
            if isinstance(x, bool):
                out.append("yes" if x else "no")
            elif isinstance(x, str):
                out.append(word(x, f"{what} {k}"))
            else:
                out.append(num(x, f"{what} {k}"))
    return " ".join(out)


def setup_sph(lmp, p: Particles, box_lo, box_hi, *, periodic=(False, False, False),
              pair: dict | None = None, materials: dict | None = None, integrate: dict | None = None,
              skin: float | None = None, timestep: float = 1e-6, datafile: str | None = None):
    """Issue the commands for an SPH run on ``lmp`` (a LAMMPS instance with the plugin).

    materials: {type: ("basalt", {keyword: value})}; default basalt for every type.
    pair / integrate: keyword options of ``pair_style rotsph/solid`` / ``fix rotsph/integrate``.
    skin [m]: neighbour skin, default 0.2 max(h). Returns the data-file path used (a temporary
    one, when none is given, is removed once LAMMPS has read it).
    """
    ntypes = int(p.type.max())
    from mpi4py import MPI

    temporary = datafile is None  # read once by LAMMPS (rank 0 reads it), removed afterwards
    if temporary:
        if MPI.COMM_WORLD.rank == 0:
            fd, datafile = tempfile.mkstemp(suffix=".data", prefix="pyrotsph_", dir=os.environ.get("PYROTSPH_TMP"))
            os.close(fd)
        datafile = MPI.COMM_WORLD.bcast(datafile, root=0)
    if MPI.COMM_WORLD.rank == 0:
        write_data(datafile, p, box_lo, box_hi, ntypes=ntypes)
    MPI.COMM_WORLD.Barrier()
    bnd = " ".join("p" if q else "f" for q in periodic)
    materials = materials or {t: ("basalt", {}) for t in range(1, ntypes + 1)}
    skin = 0.2 * float(p.h.max()) if skin is None else skin
    cmds = commands.setup(datafile, skin, boundary=bnd, impact=False)
    cmds.append(f"pair_style rotsph/solid {_kw(pair or {}, 'pair_style')}")
    for t, (name, kw) in materials.items():
        cmds.append(f"pair_coeff {int(t)} {int(t)} {word(name, 'material')} {_kw(kw, 'material')}")
    cmds += [f"fix integrate all rotsph/integrate {_kw(integrate or {}, 'fix rotsph/integrate')}",
             commands.REBUILD_BY_INTEGRATOR, f"timestep {num(timestep, 'timestep')}"]
    try:
        for c in cmds:
            lmp.command(c)
    finally:
        if temporary:
            MPI.COMM_WORLD.Barrier()
            if MPI.COMM_WORLD.rank == 0 and os.path.exists(datafile):
                os.remove(datafile)
    return datafile


def gather(lmp, name: str) -> np.ndarray:
    """A per-atom quantity of all atoms, ordered by atom ID, on every rank.

    name: 'x', 'v', 'f', 'radius', 'rmass', 'type' or a pyrotsph array ('d_rho', 'd2_S', ...)."""
    return gather_many(lmp, [name])[name]


def gather_many(lmp, names, root: int | None = None) -> dict | None:
    """Per-atom quantities {name: values of all atoms, ordered by atom ID} on every rank (names as
    :func:`gather`'s): the IDs and their order once, then each array with one ``Allgatherv``
    into its own buffer (no pickled copies: at 10k on 2 ranks, 15 arrays took 7 ms with a
    pickled allgather of IDs and values for each). With `root`, on that rank only (``Gatherv``;
    None elsewhere): the other ranks then hold no copy of the whole state (at 100k, 15 MB each)."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    nlocal = lmp.extract_global("nlocal")
    counts = np.asarray(comm.allgather(int(nlocal)), dtype=np.int64)
    ids = np.ascontiguousarray(lmp.numpy.extract_atom("id")[:nlocal], dtype=np.int64)
    got = _gatherv(comm, ids, counts, root)
    order = np.argsort(got, kind="stable") if got is not None else None
    del got
    out = {}
    for name in names:
        arr = lmp.numpy.extract_atom(name)
        if arr is None:
            raise KeyError(f"no per-atom quantity {name!r}")
        got = _gatherv(comm, np.ascontiguousarray(arr[:nlocal]), counts, root)
        if got is not None:
            out[name] = got[order]
        del got  # (one array's receive buffer at a time)
    return out if root is None or comm.rank == root else None


def _gatherv(comm, local: np.ndarray, counts: np.ndarray, root: int | None) -> np.ndarray | None:
    """The ranks' rows of `local` (counts[r] rows on rank r), concatenated in rank order, on every
    rank (root None) or on root only (None elsewhere)."""
    row = int(np.prod(local.shape[1:], dtype=np.int64))
    if root is not None and comm.rank != root:
        comm.Gatherv(local.reshape(-1), None, root=root)
        return None
    out = np.empty((int(counts.sum()),) + local.shape[1:], dtype=local.dtype)
    if comm.size == 1:
        out[...] = local
        return out
    n = [int(c) * row for c in counts]
    displs = [0] + list(np.cumsum(n[:-1], dtype=np.int64).tolist())
    if root is None:
        comm.Allgatherv(local.reshape(-1), [out.reshape(-1), (n, displs)])
    else:
        comm.Gatherv(local.reshape(-1), [out.reshape(-1), (n, displs)], root=root)
    return out


def bcast_arrays(arrays: dict | None, root: int = 0) -> dict:
    """rank root's {name: numpy array} on every rank: the names, dtypes and shapes pickled, each
    array with one ``Bcast`` into a buffer of its own (no pickled copy of the data)."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    if comm.size == 1:
        return arrays
    mine = comm.rank == root
    meta = comm.bcast([(k, np.asarray(v).dtype.str, np.shape(v)) for k, v in arrays.items()] if mine else None,
                      root=root)
    out = {}
    for k, dt, shape in meta:
        buf = np.ascontiguousarray(arrays[k]) if mine else np.empty(shape, dtype=np.dtype(dt))
        comm.Bcast(buf.reshape(-1), root=root)
        out[k] = arrays[k] if mine else buf
    return out
