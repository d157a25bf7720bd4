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


def frames(results) -> tuple[np.ndarray, list[dict]]:
    """(ids, frames) of fragmentation.h5: every particle's id (ascending) and, per snapshot, a
    dict of arrays over all of them (time, step, x, v, mass, h, rho, D, type, removed); a
    particle absent from a snapshot (removed far away before it) takes its state at removal."""
    with h5py.File(os.fspath(results), "r") as f:
        snaps = [f["snapshots"][k] for k in sorted(f["snapshots"])]
        raw = [({k: g[k][()] for k in ("id", "x", "v", "mass", "h", "rho", "D", "type")},
                float(g.attrs["time"]), int(g.attrs["step"])) for g in snaps]
        esc = ({k: f["escaped"][k][()] for k in ("id", "x", "v", "mass", "h", "rho", "D", "type")}
               if "escaped" in f and "id" in f["escaped"] else None)
    ids = np.unique(np.concatenate([r[0]["id"] for r in raw] + ([esc["id"]] if esc is not None else [])))
    out = []
    for s, t, step in raw:
        fr = {"time": t, "step": step, "removed": np.ones(len(ids), np.int8)}
        where = np.searchsorted(ids, s["id"])
        fr["removed"][where] = 0
        for k in ("x", "v", "mass", "h", "rho", "D", "type"):
            a = np.zeros((len(ids),) + s[k].shape[1:], s[k].dtype)
            a[where] = s[k]
            if esc is not None:
                gone = np.isin(esc["id"], s["id"], invert=True)
                a[np.searchsorted(ids, esc["id"][gone])] = esc[k][gone]
            fr[k] = a
        if esc is None and fr["removed"].any():
            raise ValueError(f"{results}: particles missing from a snapshot and not in /escaped")
        out.append(fr)
    return ids, out


def write(results, path):
    """Write the H5MD trajectory of fragmentation.h5 ``results`` to ``path`` (atomically: a
    temporary file beside it, then renamed)."""
    from .. import __version__

    ids, frs = frames(results)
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
        step = np.array([fr["step"] for fr in frs], np.int64)
        time = np.array([fr["time"] for fr in frs], float)
        radius = [(3.0 * fr["mass"] / (4.0 * np.pi * fr["rho"])) ** (1.0 / 3.0) for fr in frs]
        for name, data in (("position", [fr["x"] for fr in frs]), ("velocity", [fr["v"] for fr in frs]),
                           ("mass", [fr["mass"] for fr in frs]), ("radius", radius), ("h", [fr["h"] for fr in frs]),
                           ("density", [fr["rho"] for fr in frs]), ("damage", [fr["D"] for fr in frs]),
                           ("removed", [fr["removed"] for fr in frs])):
            g = p.create_group(name)
            g.create_dataset("step", data=step)
            g.create_dataset("time", data=time).attrs["unit"] = UNITS["time"]
            v = g.create_dataset("value", data=np.stack(data), compression="gzip", compression_opts=1)
            if name == "position":
                v.attrs["unit_si"] = UNITS[name]  # MDAnalysis refuses "m" as a unit (module docstring)
            elif UNITS[name] != "1":
                v.attrs["unit"] = UNITS[name]
        p.create_dataset("id", data=ids)
        p.create_dataset("species", data=frs[0]["type"] if frs else np.zeros(0, int))
    os.replace(tmp, path)
