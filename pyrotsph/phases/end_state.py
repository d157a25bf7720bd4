"""The simulation's end state on disk: ``<output.dir>/reaccumulated.h5``, written right after the
N-body phase and before any analysis, so an analysis that fails (or changes) never costs the
simulation. ``pyrotsph analyse OUTPUT_DIR`` and a rerun of ``pyrotsph run`` read it back.

Layout (SI units; docs/output.md)::

    /            attrs: format, format_version, pyrotsph_version, scene (JSON), scene_key,
                 nbody_ran, t [s], steps, chunks, wall_nbody [s], mass_initial [kg] (read by the
                 N-body phase), sph_mass [kg] (SPH mass at the hand-off, vapour included),
                 handoff_time [s], wall_sph [s], stabilization_cached, counters (JSON),
                 target_particles (SPH particles of the target: its particle size for the SFD fit)
    /spheres     id, type, x [m], v [m/s], m [kg], r [m], omega [rad/s]: spheres left at the end
    /escaped     id, m, r, x, v, omega, t [s]: fragments removed as escaping, state when removed
    /handoff     attrs: spheres, mass [kg], momentum [kg m/s], angular_momentum [kg m^2/s]
                 (about the origin, spin included) of the spheres handed to the N-body phase
    /removed     attrs: count, mass [kg], momentum, angular_momentum: vapour removed at the hand-off
    /history     the N-body phase, one row per chunk: t [s], dt [s], steps, n (spheres left),
                 largest_mass [kg], escaped, merges, ... (as the phase records them)

Written by rank 0 through a temporary file and ``os.replace`` (never half a file).
"""
from __future__ import annotations

import dataclasses
import json
import os

import numpy as np

from .handoff import Removed, Spheres
from .nbody import Escaped
from ..scene import Impactor, Material, Numerics, Output, Reaccumulation, Scene, Stabilization, Target

FILENAME = "reaccumulated.h5"
FORMAT = "pyrotsph reaccumulated state"
FORMAT_VERSION = 1
_SPHERE_FIELDS = ("id", "type", "x", "v", "m", "r", "omega")
_ESCAPED_FIELDS = ("id", "m", "r", "x", "v", "omega", "t")


def scene_key(scene: Scene) -> str:
    """A hash of everything in the scene that changes the result: all but ``name``,
    ``output`` and where the stabilisation cache lives (``Scene.key``: fields at their
    defaults left out, so a new field with a default keeps old keys)."""
    return scene.key()


def scene_from_saved(d: dict, out_dir: str | None = None) -> Scene:
    """The Scene of ``Scene.to_dict()`` output (as stored in the results), validated;
    ``out_dir`` replaces ``output.dir`` (the folder may have moved)."""
    out = dict(d["output"])
    if out_dir is not None:
        out["dir"] = os.fspath(out_dir)
    s = Scene(name=d["name"], material=Material(**d["material"]), target=Target(**d["target"]),
              impactor=None if d.get("impactor") is None else Impactor(**d["impactor"]),
              stabilization=Stabilization(**d["stabilization"]), numerics=Numerics(**d["numerics"]),
              reaccumulation=Reaccumulation(**d["reaccumulation"]), output=Output(**out))
    return s.validate()


@dataclasses.dataclass
class Reaccumulated:
    """What the analysis needs of a simulated run (the contents of reaccumulated.h5)."""

    scene: dict  # Scene.to_dict()
    scene_key: str
    spheres: Spheres  # left at the end of the N-body phase (the hand-off spheres if it did not run)
    escaped: Escaped
    nbody_ran: bool
    counters: dict
    t: float  # simulated N-body time [s]
    steps: int
    chunks: int
    wall_nbody: float  # [s]
    mass_initial: float  # mass read by the N-body phase [kg]
    sph_mass: float  # SPH mass at the hand-off, vapour included [kg]
    handoff_time: float  # [s]
    handoff: dict  # spheres, mass, momentum, angular_momentum of the spheres handed off
    removed: Removed  # vapour removed at the hand-off
    wall_sph: float  # [s]
    stabilization_cached: bool
    conservation: dict | None = None  # the budgets of every phase (pyrotsph.budgets.summary)
    target_particles: int | None = None  # SPH particles of the target (None: a file of before)
    history: dict = dataclasses.field(default_factory=dict)  # N-body phase per chunk: name -> array

    @property
    def mass_budget_error(self) -> float:
        """(left + escaped - initial) / initial of the N-body phase (0 if it did not run)."""
        if not self.nbody_ran:
            return 0.0
        return (self.spheres.mass + self.escaped.mass - self.mass_initial) / self.mass_initial

    @property
    def handoff_mass_budget_error(self) -> float:
        """(spheres + vapour - SPH) / SPH at the hand-off."""
        return (self.handoff["mass"] + self.removed.mass - self.sph_mass) / self.sph_mass


def history_columns(rows: list) -> dict:
    """The N-body phase's history (a list of one dict per chunk) as name -> array (numeric
    entries only; a list entry, e.g. ``events``, becomes a 2-d array)."""
    out = {}
    for k in (rows[0] if rows else {}):
        try:
            a = np.asarray([r.get(k) for r in rows], dtype=float)
        except (TypeError, ValueError):
            continue
        out[k] = a
    return out


def _json_default(o):
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    return str(o)


def save(path, r: Reaccumulated):
    """Write ``r`` to ``path`` atomically (call on one rank only)."""
    import h5py

    from .. import __version__

    path = os.fspath(path)
    tmp = path + ".tmp"
    with h5py.File(tmp, "w") as f:
        a = f.attrs
        a["format"], a["format_version"], a["pyrotsph_version"] = FORMAT, FORMAT_VERSION, __version__
        a["scene"] = json.dumps(r.scene, default=str)
        a["scene_key"] = r.scene_key
        a["nbody_ran"] = bool(r.nbody_ran)
        a["t"], a["steps"], a["chunks"], a["wall_nbody"] = float(r.t), int(r.steps), int(r.chunks), float(r.wall_nbody)
        a["mass_initial"], a["sph_mass"] = float(r.mass_initial), float(r.sph_mass)
        a["handoff_time"], a["wall_sph"] = float(r.handoff_time), float(r.wall_sph)
        a["stabilization_cached"] = bool(r.stabilization_cached)
        a["counters"] = json.dumps({k: float(v) for k, v in r.counters.items()})
        a["conservation"] = json.dumps(r.conservation, default=_json_default)
        if r.target_particles is not None:
            a["target_particles"] = int(r.target_particles)
        g = f.create_group("history")
        for k, v in r.history.items():
            g.create_dataset(k, data=np.asarray(v, dtype=float))
        g = f.create_group("spheres")
        for k in _SPHERE_FIELDS:
            g.create_dataset(k, data=np.asarray(getattr(r.spheres, k)))
        g = f.create_group("escaped")
        for k in _ESCAPED_FIELDS:
            g.create_dataset(k, data=np.asarray(getattr(r.escaped, k)))
        g = f.create_group("handoff")
        for k, v in r.handoff.items():
            g.attrs[k] = np.asarray(v)
        g = f.create_group("removed")
        rm = r.removed
        g.attrs["count"], g.attrs["mass"] = int(rm.count), float(rm.mass)
        g.attrs["momentum"], g.attrs["angular_momentum"] = np.asarray(rm.momentum), np.asarray(rm.angular_momentum)
    os.replace(tmp, path)


def load(path, key: str | None = None) -> Reaccumulated | None:
    """Read reaccumulated.h5; None if it does not exist or (with ``key``) belongs to another scene."""
    import h5py

    path = os.fspath(path)
    if not os.path.exists(path):
        return None
    with h5py.File(path, "r") as f:
        a = f.attrs
        if a.get("format") != FORMAT:
            raise ValueError(f"{path}: not a pyrotsph reaccumulated.h5 file")
        if key is not None and a.get("scene_key") != key:
            return None
        sp = {k: f["spheres"][k][()] for k in _SPHERE_FIELDS}
        es = {k: f["escaped"][k][()] for k in _ESCAPED_FIELDS}
        ho = {k: (v.item() if np.ndim(v) == 0 else np.asarray(v)) for k, v in f["handoff"].attrs.items()}
        rm = f["removed"].attrs
        removed = Removed(count=int(rm["count"]), mass=float(rm["mass"]), momentum=np.asarray(rm["momentum"]),
                          angular_momentum=np.asarray(rm["angular_momentum"]))
        return Reaccumulated(
            scene=json.loads(a["scene"]), scene_key=str(a["scene_key"]),
            spheres=Spheres(x=sp["x"], v=sp["v"], m=sp["m"], r=sp["r"], omega=sp["omega"], id=sp["id"],
                            type=sp["type"]),
            escaped=Escaped(id=es["id"].astype(np.int64), m=es["m"], r=es["r"], x=es["x"].reshape(-1, 3),
                            v=es["v"].reshape(-1, 3), omega=es["omega"].reshape(-1, 3), t=es["t"]),
            nbody_ran=bool(a["nbody_ran"]), counters=json.loads(a["counters"]), t=float(a["t"]),
            steps=int(a["steps"]), chunks=int(a["chunks"]), wall_nbody=float(a["wall_nbody"]),
            mass_initial=float(a["mass_initial"]), sph_mass=float(a["sph_mass"]),
            handoff_time=float(a["handoff_time"]), handoff=ho, removed=removed, wall_sph=float(a["wall_sph"]),
            stabilization_cached=bool(a["stabilization_cached"]),
            conservation=json.loads(a["conservation"]) if "conservation" in a else None,
            target_particles=int(a["target_particles"]) if "target_particles" in a else None,
            history={k: f["history"][k][()] for k in f.get("history", {})})
