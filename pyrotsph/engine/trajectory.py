"""trajectory.h5md: the fragmentation phase's snapshots as one H5MD trajectory (h5py only).

H5MD (https://www.nongnu.org/h5md/) is the HDF5 trajectory format that MDAnalysis, among others,
reads. The file is written from fragmentation.h5 at the end of the phase; every particle of the
run is in every frame, in the same order (ascending LAMMPS id), so no particle is renumbered or
dropped: one taken out far away (``remove_far``) keeps its position and velocity at its removal
from then on, and ``particles/all/removed`` is 1 for it in those frames. Positions are in the
inertial frame about the origin (the target's centre at t = 0), never shifted by a box corner.

    /h5md                       attrs version [1, 1]; author, creator groups (H5MD)
    /particles/all/box          attrs dimension 3, boundary ["none"] * 3 (no periodic box)
    /particles/all/position     step, time [s], value (frames, N, 3) [m]
    /particles/all/velocity     step, time [s], value (frames, N, 3) [m/s]
    /particles/all/{mass, radius, h, density, damage, removed}   (frames, N): kg; m, the radius
                                of the sphere of the particle's volume (3 m / (4 pi rho))^(1/3);
                                m, the smoothing length; kg/m^3; D in [0, 1]; 1 after a removal
    /particles/all/{id, species}                         (N,): the LAMMPS id; 1 target, 2 impactor
    /parameters                 attrs units (JSON: the unit of every dataset, SI)

Units: every ``value`` dataset carries an H5MD ``unit`` attribute, except ``position``: its unit
is the metre, which MDAnalysis does not know (it reads Angstrom, nm, pm, fm) and refuses; it is
stated in ``position/value`` as ``unit_si = "m"`` and in /parameters. Open it in MDAnalysis with
``MDAnalysis.Universe("trajectory.h5md", convert_units=False)``: positions in m, velocities in
m/s, times in s (docs/output.md).
"""
from __future__ import annotations

import json
import os

import h5py
import numpy as np

FILENAME = "trajectory.h5md"
#: the unit of every dataset of particles/all (SI)
UNITS = {"time": "s", "position": "m", "velocity": "m s-1", "mass": "kg", "radius": "m", "h": "m",
         "density": "kg m-3", "damage": "1", "removed": "1", "id": "1", "species": "1"}


_FIELDS = ("x", "v", "mass", "h", "rho", "D", "type")


def _read(group, keys=_FIELDS) -> dict:
    return {k: group[k][()] for k in ("id",) + tuple(keys)}


def frames(results):
    """(ids, frames) of fragmentation.h5: every particle's id (ascending) and an iterator over the
    snapshots, each a dict of arrays over all of them (time, step, x, v, mass, h, rho, D, type,
    removed); a particle absent from a snapshot (removed far away before it) takes its state at
    removal. The frames are read one at a time (a 100k run's 9 frames at once were ~1.4 kB per
    particle, three times over, on rank 0)."""
    with h5py.File(os.fspath(results), "r") as f:
        names = sorted(f["snapshots"])
        esc = _read(f["escaped"]) if "escaped" in f and "id" in f["escaped"] else None
        ids = np.unique(np.concatenate([f["snapshots"][k]["id"][()] for k in names]
                                       + ([esc["id"]] if esc is not None else [])))
        meta = [(float(f["snapshots"][k].attrs["time"]), int(f["snapshots"][k].attrs["step"])) for k in names]

    def one(i):
        with h5py.File(os.fspath(results), "r") as f:
            s = _read(f["snapshots"][names[i]])
        t, step = meta[i]
        fr = {"time": t, "step": step, "removed": np.ones(len(ids), np.int8)}
        where = np.searchsorted(ids, s["id"])
        fr["removed"][where] = 0
        gone = np.isin(esc["id"], s["id"], invert=True) if esc is not None else None
        for k in _FIELDS:
            a = np.zeros((len(ids),) + s[k].shape[1:], s[k].dtype)
            a[where] = s[k]
            if esc is not None:
                a[np.searchsorted(ids, esc["id"][gone])] = esc[k][gone]
            fr[k] = a
        if esc is None and fr["removed"].any():
            raise ValueError(f"{results}: particles missing from a snapshot and not in /escaped")
        return fr

    return ids, (one(i) for i in range(len(names))), meta


#: trajectory dataset -> (per-frame value from a frame, dtype); radius: of the sphere of its volume
_DATASETS = (("position", lambda fr: fr["x"]), ("velocity", lambda fr: fr["v"]), ("mass", lambda fr: fr["mass"]),
             ("radius", lambda fr: (3.0 * fr["mass"] / (4.0 * np.pi * fr["rho"])) ** (1.0 / 3.0)),
             ("h", lambda fr: fr["h"]), ("density", lambda fr: fr["rho"]), ("damage", lambda fr: fr["D"]),
             ("removed", lambda fr: fr["removed"]))


def write(results, path):
    """Write the H5MD trajectory of fragmentation.h5 ``results`` to ``path`` (atomically: a
    temporary file beside it, then renamed), one frame at a time."""
    from .. import __version__

    ids, frs, meta = frames(results)
    tmp = os.fspath(path) + ".tmp"
    with h5py.File(tmp, "w") as f:
        h = f.create_group("h5md")
        h.attrs["version"] = np.array([1, 1], np.int32)
        h.create_group("author").attrs["name"] = "pyrotsph"
        c = h.create_group("creator")
        c.attrs["name"], c.attrs["version"] = "pyrotsph", __version__
        f.create_group("parameters").attrs["units"] = json.dumps(UNITS)
        p = f.create_group("particles/all")
        box = p.create_group("box")
        box.attrs["dimension"] = np.int32(3)
        box.attrs["boundary"] = np.array([b"none"] * 3)
        step = np.array([m[1] for m in meta], np.int64)
        time = np.array([m[0] for m in meta], float)
        values, species = {}, None
        for i, fr in enumerate(frs):
            for name, get in _DATASETS:
                a = np.asarray(get(fr))
                if name not in values:
                    g = p.create_group(name)
                    g.create_dataset("step", data=step)
                    g.create_dataset("time", data=time).attrs["unit"] = UNITS["time"]
                    v = g.create_dataset("value", shape=(len(meta),) + a.shape, dtype=a.dtype,
                                         chunks=(1,) + a.shape if a.size else None,
                                         compression="gzip", compression_opts=1)
                    if name == "position":
                        v.attrs["unit_si"] = UNITS[name]  # MDAnalysis refuses "m" as a unit (module docstring)
                    elif UNITS[name] != "1":
                        v.attrs["unit"] = UNITS[name]
                    values[name] = v
                values[name][i] = a
            if species is None:
                species = fr["type"]
        p.create_dataset("id", data=ids)
        p.create_dataset("species", data=species if species is not None else np.zeros(0, int))
    os.replace(tmp, path)
