"""The HDF5 results file of an SPH phase (layout documented in docs/output.md).

    /                      attrs: scene (JSON), phase, pyrotsph_version, frame
    /diagnostics/<name>    one row per record: time [s], step, dt [s], kinetic_energy [J],
                           internal_energy [J], potential_energy [J], momentum [kg m/s] (n,3),
                           angular_momentum [kg m^2/s] (n,3) about the origin, damaged_mass [kg]
                           (sum m D), fully_damaged_mass [kg] (D >= 0.999), escaped_mass [kg],
                           natoms, wall_time [s]; removed_kinetic_energy, removed_internal_energy,
                           removed_potential_energy [J], removed_momentum, removed_angular_momentum
                           (n,3) of the particles removed far away (at removal), total_energy [J],
                           total_momentum, total_angular_momentum (n,3) of live + removed,
                           momentum_scale (sum m|v|), angular_momentum_scale (sum m|x x v|)
    /snapshots/NNNN        attrs: time [s], step; datasets id, type, x [m], v [m/s], mass [kg],
                           h [m], rho [kg/m3], e [J/kg], S [Pa] (n,6), D, p [Pa]
    /escaped               particles taken out of the SPH run far from the bodies (same fields)
All vectors are in the inertial frame (a co-rotating run is transformed on output).
"""
from __future__ import annotations

import json
import os

import h5py
import numpy as np

DIAG_FIELDS = ("time", "step", "dt", "kinetic_energy", "internal_energy", "potential_energy",
               "momentum", "angular_momentum", "damaged_mass", "fully_damaged_mass", "escaped_mass",
               "natoms", "wall_time", "removed_kinetic_energy", "removed_internal_energy",
               "removed_potential_energy", "removed_momentum", "removed_angular_momentum",
               "total_energy", "total_momentum", "total_angular_momentum", "momentum_scale",
               "angular_momentum_scale", "h_clamped")
SNAP_FIELDS = ("id", "type", "x", "v", "mass", "h", "rho", "e", "S", "D", "p")


class ResultsFile:
    """Appends diagnostics and snapshots to an HDF5 file (rank 0 only)."""

    def __init__(self, path, *, scene_json: str, phase: str, frame: str, version: str, resume=False):
        self.path = os.fspath(path)
        mode = "a" if resume and os.path.exists(self.path) else "w"
        with h5py.File(self.path, mode) as f:
            f.attrs["scene"] = scene_json
            f.attrs["phase"] = phase
            f.attrs["frame"] = frame
            f.attrs["pyrotsph_version"] = version
            f.require_group("diagnostics")
            f.require_group("snapshots")

    def add_diagnostics(self, rows: list[dict]):
        if not rows:
            return
        with h5py.File(self.path, "a") as f:
            g = f["diagnostics"]
            for k in DIAG_FIELDS:
                data = np.array([r[k] for r in rows], dtype=float)
                if k not in g:
                    g.create_dataset(k, data=data, maxshape=(None,) + data.shape[1:], chunks=True)
                else:
                    d = g[k]
                    n = d.shape[0]
                    d.resize(n + len(data), axis=0)
                    d[n:] = data

    def truncate_diagnostics(self, t_max: float):
        """Drop diagnostics rows after t_max (a resumed run repeats them)."""
        with h5py.File(self.path, "a") as f:
            g = f["diagnostics"]
            if "time" not in g:
                return
            keep = int(np.searchsorted(g["time"][:], t_max, side="right"))
            for k in list(g):
                g[k].resize(keep, axis=0)

    def add_snapshot(self, index: int, state: dict, time: float, step: int, where="snapshots"):
        with h5py.File(self.path, "a") as f:
            name = f"{where}/{index:04d}" if where == "snapshots" else where
            if name in f:
                del f[name]
            g = f.create_group(name)
            g.attrs["time"] = time
            g.attrs["step"] = step
            for k in SNAP_FIELDS:
                if k in state:
                    g.create_dataset(k, data=state[k], compression="gzip", compression_opts=1)


def read_snapshot(path, index=-1, fields=None) -> dict:
    """A snapshot as a dict of arrays (index -1 = the last); fields: only these arrays (those of
    them it has), else all (the plots of a 100k run read a few of 19 columns)."""
    with h5py.File(os.fspath(path), "r") as f:
        names = sorted(f["snapshots"])
        g = f["snapshots"][names[index]]
        out = {k: g[k][()] for k in g if fields is None or k in fields}
        out["time"] = float(g.attrs["time"])
        return out


def read_diagnostics(path) -> dict:
    with h5py.File(os.fspath(path), "r") as f:
        return {k: f["diagnostics"][k][()] for k in f["diagnostics"]}


def scene_of(path) -> dict:
    with h5py.File(os.fspath(path), "r") as f:
        return json.loads(f.attrs["scene"])
