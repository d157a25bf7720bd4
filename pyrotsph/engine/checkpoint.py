"""Checkpoints of the SPH phases: the particles' state in the frame of the run (co-rotating
coordinates in a co-rotating run), the time and step, the next snapshot, the particles removed
far away and a few phase-specific attributes, in one HDF5 file written atomically by rank 0.

A file that cannot be read (truncated by a kill, corrupt, not HDF5) is moved aside to
``<name>.bad`` (``.bad1``... if taken) with a log message naming it, and the phase starts clean.
"""
from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from .sph_run import GRAVITY_CACHE, SPHRun, _comm, _from_state, _log


@dataclasses.dataclass
class Checkpoint:
    state: dict  # per-atom arrays in the frame of the run
    time: float  # [s]
    step: int
    snap_next: int
    escaped: list
    finished: bool  # the phase had reached its end
    info: dict  # phase-specific (e.g. the stabilisation history, the stabilisation info)

    def particles(self):
        return _from_state(self.state, keep_ids=True)


def shared(ck: Checkpoint, root: int = 0) -> Checkpoint:
    """rank root's checkpoint on every rank (the others' may hold no state, :meth:`SPHRun.state`'s
    root): the state's arrays broadcast into buffers of their own, the rest pickled."""
    from .sph_setup import bcast_arrays

    comm = _comm()
    if comm.size == 1:
        return ck
    mine = comm.rank == root
    rest = comm.bcast(dataclasses.replace(ck, state={}) if mine else None, root=root)
    return dataclasses.replace(rest, state=bcast_arrays(ck.state if mine else None, root=root))


def continue_from(scene, ck: Checkpoint, *, phase: str, workdir: str, box_half: float) -> SPHRun:
    """The SPH run that continues from a saved state (a checkpoint read back, or the running
    phase's own state at a restart point). A resumed run and the running one take this one path
    after every chunk (docs/output.md, "Checkpoints and resumes"), so both continue from the same
    LAMMPS state: the same box, the same atoms on each rank in the same order, hence the same
    neighbour sums to the last bit, on any number of ranks. ck.info may carry the phase's
    neighbour skin ("skin"), the first total energy of the energy warning ("energy0",
    "energy_warned") and the held gravity field ("gravity_held", with its cache as state "gacc")."""
    info = json.loads(json.dumps(ck.info, default=_jsonable))  # as a checkpoint file gives it back
    restore = {"d_D13": ck.state["D13"]} if "D13" in ck.state else {}
    held = info.get("gravity_held") if "gacc" in ck.state else None
    if held is not None:  # the field the run held goes on being held until it is due
        restore[GRAVITY_CACHE] = ck.state["gacc"]
    run = SPHRun(scene, ck.particles(), phase=phase, workdir=workdir, box_half=box_half, time=ck.time,
                 step=ck.step, restore=restore, skin=info.get("skin"), log_append=True, gravity_held=held)
    run._e0, run._warned = info.get("energy0"), bool(info.get("energy_warned", False))
    run.escaped = list(ck.escaped)
    return run


def run_info(run: SPHRun) -> dict:
    """What :func:`continue_from` takes over from a run besides its particles (checkpoint info)."""
    return {"skin": run.skin, "energy0": run._e0, "energy_warned": run._warned,
            "gravity_held": run.gravity_held()}


def quarantine(path: str, why: str) -> str | None:
    """Move an unreadable file aside (rank 0) and log it; returns the new name."""
    comm = _comm()
    new = None
    if comm.rank == 0 and os.path.exists(path):
        new, i = path + ".bad", 0
        while os.path.exists(new):
            i += 1
            new = f"{path}.bad{i}"
        os.replace(path, new)
    new = comm.bcast(new, root=0)
    _log(f"{path} is unreadable ({why}); moved it to {new} and starting clean")
    return new


def read_collectively(path: str, reader):
    """reader(path) on every rank; if it fails on any rank, the file is quarantined and None
    returned on all ranks. A missing file gives None."""
    comm = _comm()
    if not os.path.exists(path):
        return None
    try:
        out, why = reader(path), ""
    except Exception as e:  # h5py raises OSError, KeyError, ValueError, TypeError...
        out, why = None, f"{type(e).__name__}: {e}"
    whys = comm.allgather(why)
    why = next((w for w in whys if w), "")
    if why:
        quarantine(path, why)
        return None
    return out


def save_checkpoint(path: str, key: str, st: dict, *, time: float, step: int, snap_next: int = 0,
                    escaped=(), finished=False, info=None):
    import h5py

    if _comm().rank != 0:
        return
    tmp = path + ".tmp"
    with h5py.File(tmp, "w") as f:
        f.attrs["key"], f.attrs["time"], f.attrs["step"] = key, time, step
        f.attrs["snap_next"], f.attrs["finished"] = snap_next, bool(finished)
        f.attrs["info"] = json.dumps(info or {}, default=_jsonable)
        f.attrs["sha256"] = _digest(st, escaped)
        g = f.create_group("state")
        for k, v in st.items():
            g.create_dataset(k, data=v)
        for i, e in enumerate(escaped):
            ge = f.create_group(f"escaped/{i:05d}")
            for k, v in e.items():
                ge.create_dataset(k, data=v)
    os.replace(tmp, path)


def _read(path):
    import h5py

    with h5py.File(path, "r") as f:
        st = {k: f["state"][k][()] for k in f["state"]}
        n = len(st["id"])
        for k, v in st.items():
            if len(v) != n or (k in ("x", "v") and v.shape != (n, 3)):
                raise ValueError(f"state/{k} has shape {v.shape}, expected {n} rows")
        esc = [{k: g[k][()] for k in g} for _, g in sorted(f.get("escaped", {}).items())]
        if "sha256" in f.attrs and f.attrs["sha256"] != _digest(st, esc):
            raise ValueError("checksum mismatch (damaged data)")
        t = float(f.attrs["time"])
        if not np.isfinite(t) or not all(np.isfinite(st[k]).all() for k in ("x", "v", "mass", "h")):
            raise ValueError("non-finite time or state")
        return (str(f.attrs["key"]), Checkpoint(st, t, int(f.attrs.get("step", 0)), int(f.attrs["snap_next"]), esc,
                                                bool(f.attrs.get("finished", False)),
                                                json.loads(f.attrs.get("info", "{}"))))


def load_checkpoint(path: str, key: str) -> Checkpoint | None:
    """The checkpoint at path if it belongs to key (the scene's relevant inputs), else None.
    An unreadable file is moved aside (see :func:`quarantine`)."""
    got = read_collectively(path, _read)
    if got is None:
        return None
    k, ck = got
    if k != key:
        _log(f"{path} belongs to other inputs: not resumed (it is overwritten)")
        return None
    return ck


def _digest(st: dict, escaped) -> str:
    """SHA-256 of the arrays (HDF5 keeps no checksums: a flipped byte would load silently)."""
    import hashlib

    h = hashlib.sha256()
    for d in [st] + list(escaped):
        for k in sorted(d):
            a = np.ascontiguousarray(d[k])
            h.update(k.encode() + str(a.dtype).encode() + str(a.shape).encode())
            h.update(a)  # its own buffer, not a bytes copy (10 MB at 100k)
    return h.hexdigest()


def _jsonable(o):
    if isinstance(o, np.generic):
        return o.item()
    if isinstance(o, np.ndarray):
        return o.tolist()
    return str(o)


# old names (pyrotsph.phases re-exports them)
_save_checkpoint, _load_checkpoint = save_checkpoint, load_checkpoint
