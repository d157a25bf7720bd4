"""The N-body (reaccumulation) phase: hard spheres under self-gravity that merge or bounce.

    from pyrotsph.phases.handoff import handoff
    from pyrotsph.phases.nbody import run_reaccumulation
    res = run_reaccumulation(handoff(sph_state).spheres, t_end=3600.0 * 24)
    res.spheres, res.escaped, res.counters

LAMMPS does the physics: ``fix nve/sphere`` (translation and rotation), ``fix rotsph/gravity``
(Barnes-Hut, homogeneous-sphere softening; ``gravity="direct"`` sums all pairs) and
``fix rotsph/merge`` (collisions and overlaps), with ``pair_style rotsph/spheres`` giving the
neighbour lists a reach that fits the spheres. This driver runs in chunks; between chunks it

* deletes the spheres absorbed by mergers (``delete_atoms group dead compress no``; the next
  ``run`` re-initialises LAMMPS, which also re-sizes the neighbour reach to the grown spheres),
* records and deletes escaping fragments (:func:`find_escapers`: beyond ``escape_radius`` from
  the centre of mass and unbound), so the box and the neighbour search stay bounded,
* chooses the next time step (a fraction of min(sqrt(r^3 / (G m)), r / |v - v_cm|)) and skin.

Runs SPMD under MPI: every rank calls it with the same arguments and gets the same result.
See docs/reaccumulation.md.
"""
from __future__ import annotations

import dataclasses
import math
import os
import tempfile
import time as _time

import numpy as np

from .handoff import Spheres, write_nbody_data

G_SI = 6.674e-11

#: indices of fix rotsph/merge's global vector
COUNTERS = ("merges", "bounces", "passes", "overlap_merges", "repels", "deferred", "absorbed_mass",
            "max_radius", "reach", "stops")

OVERLAP_MODES = ("pass", "glue", "merge", "repel")
ESCAPE_MODES = ("largest", "inside")


@dataclasses.dataclass
class Escaped:
    """Fragments recorded when they left: one entry per sphere (SI units, time in s)."""

    id: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, np.int64))
    m: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    r: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))
    x: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    v: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    omega: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros((0, 3)))
    t: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0))

    def __len__(self):
        return len(self.id)

    def add(self, s: Spheres, t: float):
        self.id = np.concatenate([self.id, s.id])
        self.m = np.concatenate([self.m, s.m])
        self.r = np.concatenate([self.r, s.r])
        self.x = np.concatenate([self.x, s.x])
        self.v = np.concatenate([self.v, s.v])
        self.omega = np.concatenate([self.omega, s.omega])
        self.t = np.concatenate([self.t, np.full(len(s), float(t))])

    def spheres(self) -> Spheres:
        return Spheres(x=self.x, v=self.v, m=self.m, r=self.r, omega=self.omega, id=self.id)

    @property
    def mass(self) -> float:
        return float(self.m.sum())


@dataclasses.dataclass
class ReaccumulationResult:
    spheres: Spheres  # the spheres left at t_end (sorted by ID)
    escaped: Escaped  # fragments removed as escaping, with their state when removed
    counters: dict  # fix rotsph/merge counters (see COUNTERS)
    t: float  # simulated time reached [s]
    steps: int
    chunks: int
    wall: float  # wall-clock seconds of the LAMMPS runs
    mass_initial: float  # mass read by LAMMPS [kg]
    history: list  # one dict per chunk: t, dt, n, largest mass, escaped so far
    end_reason: str = ""  # which rule ended the phase

    @property
    def mass_budget_error(self) -> float:
        """(left + escaped - initial) / initial: zero to round-off (absorbed mass is in the survivors)."""
        return (self.spheres.mass + self.escaped.mass - self.mass_initial) / self.mass_initial

    def largest(self) -> int:
        """Index (in ``spheres``) of the most massive sphere."""
        return int(np.argmax(self.spheres.m))


# ---------------------------------------------------------------------------------------------
def bound_to_largest(s: Spheres, G: float = G_SI) -> float:
    """The mass [kg] of the spheres bound to the most massive one (two-body energy
    |v - v_lr|^2 / 2 - G (M_lr + m) / |x - x_lr| < 0), itself included: the N-body history's
    bound mass."""
    if not len(s):
        return 0.0
    k = int(np.argmax(s.m))
    d = np.linalg.norm(s.x - s.x[k], axis=1)
    e = 0.5 * np.sum((s.v - s.v[k]) ** 2, axis=1) - G * (s.m[k] + s.m) / np.where(d > 0, d, 1.0)
    return float(s.m[(d == 0) | (e < 0)].sum())


def find_escapers(s: Spheres, escape_radius: float, G: float = G_SI, mode: str = "inside") -> np.ndarray:
    """Boolean mask of spheres farther than ``escape_radius`` from the centre of mass of ``s``
    and on unbound orbits.

    mode "inside" (default): unbound both about the centre of mass and about the most massive
    sphere L, each with the mass inside: 0.5 |v - v_c|^2 - G M_c(<d) / d > 0 for (x_c, v_c) =
    (x_cm, v_cm) and (x_L, v_L), M_c(<d) the mass of all spheres at least as close to x_c as
    this one (itself included), d its distance from x_c; the largest sphere never escapes. The
    second test is needed because the largest remnant may itself move faster than the escape
    speed relative to the centre of mass (the impactor's momentum, ejecta thrown back): by the
    first test alone it and the fragments falling back onto it would leave (a 100 km target at
    Q*_D lost its largest remnant 36 min after the hand-off, docs/validation.md);
    mode "largest": positive two-body energy relative to the most massive sphere,
    0.5 |v - v_L|^2 - G (m + M_L) / |x - x_L| > 0 (the largest sphere never escapes). "largest"
    suits a dominant largest remnant; without one (a cloud of similar spheres) the largest
    sphere's own motion would make distant, bound fragments look unbound.
    """
    if mode not in ESCAPE_MODES:
        raise ValueError(f"escape_energy: unknown mode {mode!r} (one of {ESCAPE_MODES})")
    n = len(s)
    if n < 2:
        return np.zeros(n, bool)
    M = s.m.sum()
    xc = (s.m[:, None] * s.x).sum(0) / M
    vc = (s.m[:, None] * s.v).sum(0) / M
    d = np.linalg.norm(s.x - xc, axis=1)
    far = d > escape_radius
    if not far.any():
        return far
    if mode == "largest":
        L = int(np.argmax(s.m))
        rel = np.linalg.norm(s.x - s.x[L], axis=1)
        rel[L] = np.inf
        e = 0.5 * ((s.v - s.v[L]) ** 2).sum(1) - G * (s.m + s.m[L]) / rel
        out = far & (e > 0)
        out[L] = False
        return out
    L = int(np.argmax(s.m))
    out = far & _unbound_inside(s, xc, vc, G) & _unbound_inside(s, s.x[L], s.v[L], G)
    out[L] = False
    return out


def _unbound_inside(s: Spheres, xc, vc, G: float) -> np.ndarray:
    """0.5 |v - vc|^2 - G M(<d) / d > 0 about the point xc moving with vc, M(<d) the mass of the
    spheres at least as close to xc (itself included); the sphere at xc itself: False."""
    d = np.linalg.norm(s.x - xc, axis=1)
    order = np.argsort(d, kind="stable")
    inside = np.empty(len(s))
    inside[order] = np.cumsum(s.m[order])
    with np.errstate(divide="ignore"):
        e = 0.5 * ((s.v - vc) ** 2).sum(1) - G * inside / d
    return e > 0


def time_step(s: Spheres, G: float = G_SI, factor: float = 0.05, dt_max: float | None = None) -> float:
    """factor * min over spheres of min(sqrt(r^3 / (G m)), r / |v - v_cm|)."""
    M = s.m.sum()
    vc = (s.m[:, None] * s.v).sum(0) / M
    speed = np.linalg.norm(s.v - vc, axis=1)
    t_dyn = np.sqrt(s.r**3 / (G * s.m))
    with np.errstate(divide="ignore"):
        t_cross = np.where(speed > 0, s.r / speed, np.inf)
    dt = factor * float(np.min(np.minimum(t_dyn, t_cross)))
    return min(dt, dt_max) if dt_max else dt


# ---------------------------------------------------------------------------------------------
def _gather_spheres(lmp) -> Spheres:
    from ..engine.sph_setup import gather

    ids = gather(lmp, "id").astype(np.int64)
    if len(ids) == 0:
        return Spheres(x=np.zeros((0, 3)), v=np.zeros((0, 3)), m=np.zeros(0), r=np.zeros(0))
    return Spheres(x=gather(lmp, "x"), v=gather(lmp, "v"), m=gather(lmp, "rmass"), r=gather(lmp, "radius"),
                   omega=gather(lmp, "omega"), id=ids, type=gather(lmp, "type").astype(int))


def _counters(lmp, fix_id):
    return {name: float(lmp.extract_fix(fix_id, 0, 1, k)) for k, name in enumerate(COUNTERS)}


def gravity_time_step(s: Spheres, acc: np.ndarray, factor: float = 0.2, dt_max: float = 10.0) -> float:
    """The method's N-body step (OpenSPH NBodyJob, acceleration criterion): factor * min over
    spheres of sqrt(r / |a|), at most ``dt_max`` [s]. Collisions within a step are found from the
    predicted contact times, so the step only has to follow gravity."""
    a = np.linalg.norm(np.asarray(acc, float).reshape(-1, 3), axis=1)
    with np.errstate(divide="ignore"):
        t = np.where(a > 0, np.sqrt(s.r / np.where(a > 0, a, 1.0)), np.inf)
    dt = factor * float(np.min(t)) if len(t) else np.inf
    return float(min(dt, dt_max)) if dt_max else float(dt)


#: the default length is 5 days for a basalt body (the method's impact tool runs 10 days, its
#: N-body job 1e6 s), scaled by the dynamical time sqrt(R^3 / (G M)) = sqrt(3 / (4 pi G rho))
DEFAULT_DAYS, DEFAULT_RHO = 5.0, 2700.0


def dynamical_time(s: Spheres, G: float = G_SI) -> float:
    """sqrt(R^3 / (G M)) [s] of the spheres' total mass M and volume (R = the radius of one body
    of their total volume)."""
    return math.sqrt(float((s.r**3).sum()) / (G * s.mass))


def default_length(s: Spheres, G: float = G_SI) -> float:
    """5 days times sqrt(R^3/(G M)) / that of a basalt sphere [s]."""
    t_ref = math.sqrt(3.0 / (4.0 * math.pi * G * DEFAULT_RHO))
    return DEFAULT_DAYS * 86400.0 * dynamical_time(s, G) / t_ref


def _check(spheres, t_end, merge, gravity, escape_energy, dt, dt_factor, dt_max, chunk, escape_radius, G, growth,
           search, quiet_periods, checkpoint_every):
    if not isinstance(spheres, Spheres):
        raise ValueError("spheres: expected a pyrotsph.phases.handoff.Spheres")
    if len(spheres) == 0:
        raise ValueError("spheres: no spheres to run")
    if t_end is not None and not (math.isfinite(float(t_end)) and float(t_end) > 0):
        raise ValueError(f"t_end: must be a time > 0 s (or None: automatic), got {t_end!r}")
    if not (math.isfinite(float(G)) and float(G) > 0):
        raise ValueError(f"G: must be > 0, got {G!r}")
    for k in merge:
        if k not in ("f_v", "f_w", "normal", "tangential", "overlap", "cascade"):
            raise ValueError(f"merge: unknown setting {k!r} (f_v, f_w, normal, tangential, overlap, cascade)")
    if "cascade" in merge and not (isinstance(merge["cascade"], int) and merge["cascade"] >= 1):
        raise ValueError(f"merge.cascade: passes per step, an integer >= 1, got {merge['cascade']!r}")
    for k in ("normal", "tangential"):
        if k in merge and not (0.0 <= float(merge[k]) <= 1.0):
            raise ValueError(f"merge.{k}: restitution must be in [0, 1], got {merge[k]!r}")
    for k in ("f_v", "f_w"):
        if k in merge and not (float(merge[k]) >= 0):
            raise ValueError(f"merge.{k}: must be >= 0, got {merge[k]!r}")
    if merge.get("overlap", "pass") not in OVERLAP_MODES:
        raise ValueError(f"merge.overlap: unknown mode {merge['overlap']!r} (one of {OVERLAP_MODES})")
    if gravity not in ("tree", "direct", None):
        raise ValueError(f"gravity: 'tree', 'direct' or None, got {gravity!r}")
    if escape_energy not in ESCAPE_MODES:
        raise ValueError(f"escape_energy: unknown mode {escape_energy!r} (one of {ESCAPE_MODES})")
    if dt is not None and not (float(dt) > 0):
        raise ValueError(f"dt: must be > 0 s, got {dt!r}")
    if not (float(dt_factor) > 0):
        raise ValueError(f"dt_factor: must be > 0, got {dt_factor!r}")
    if dt_max is not None and not (float(dt_max) > 0):
        raise ValueError(f"dt_max: must be > 0 s, got {dt_max!r}")
    if int(chunk) < 1:
        raise ValueError(f"chunk: must be >= 1 step, got {chunk!r}")
    if escape_radius is not None and not (float(escape_radius) > 0):
        raise ValueError(f"escape_radius: must be > 0 m, got {escape_radius!r}")
    if not (float(growth) >= 1.0):
        raise ValueError(f"growth: must be >= 1, got {growth!r}")
    if search not in ("swept", "list"):
        raise ValueError(f"search: 'swept' or 'list', got {search!r}")
    if quiet_periods is not None and not (float(quiet_periods) > 0):
        raise ValueError(f"quiet_periods: must be > 0 (or None), got {quiet_periods!r}")
    if not (float(checkpoint_every) >= 0):
        raise ValueError(f"checkpoint_every: must be >= 0 s, got {checkpoint_every!r}")


# ---------------------------------------------------------------------------------------------
# checkpoints and results (rank 0 writes, atomically; numpy .npz, no pickles)
CHECKPOINT_VERSION = 1


def _fingerprint(s: Spheres) -> str:
    import hashlib

    h = hashlib.sha1()
    for a in (s.id, s.m, s.r, s.x, s.v, s.omega):
        h.update(np.ascontiguousarray(a))  # its own buffer, not a bytes copy
    return h.hexdigest()


def _arrays(s: Spheres, esc: Escaped) -> dict:
    return dict(id=s.id, type=s.type, x=s.x, v=s.v, m=s.m, r=s.r, omega=s.omega, esc_id=esc.id, esc_m=esc.m,
                esc_r=esc.r, esc_x=esc.x, esc_v=esc.v, esc_omega=esc.omega, esc_t=esc.t)


def _write_npz(path: str, meta: dict, arrays: dict):
    import json

    path = os.fspath(path)
    d = os.path.dirname(os.path.abspath(path))
    os.makedirs(d, exist_ok=True)
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "wb") as f:
        np.savez(f, meta=np.array(json.dumps(meta, default=float)), **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def _read_npz(path: str):
    import json

    with np.load(os.fspath(path), allow_pickle=False) as d:
        meta = json.loads(str(d["meta"]))
        arr = {k: np.array(d[k]) for k in d.files if k != "meta"}
    s = Spheres(x=arr["x"], v=arr["v"], m=arr["m"], r=arr["r"], omega=arr["omega"], id=arr["id"], type=arr["type"])
    esc = Escaped(id=arr["esc_id"].astype(np.int64), m=arr["esc_m"], r=arr["esc_r"], x=arr["esc_x"].reshape(-1, 3),
                  v=arr["esc_v"].reshape(-1, 3), omega=arr["esc_omega"].reshape(-1, 3), t=arr["esc_t"])
    return meta, s, esc


def save_result(path, res: "ReaccumulationResult"):
    """Write the final state of the N-body phase (spheres with IDs and spins, escaped fragments,
    counters, t, steps, history) to ``path`` (.npz), atomically. Call on one rank."""
    meta = dict(kind="pyrotsph nbody result", version=CHECKPOINT_VERSION, t=res.t, steps=res.steps,
                chunks=res.chunks, wall=res.wall, mass_initial=res.mass_initial, counters=res.counters,
                history=res.history, end_reason=res.end_reason)
    _write_npz(path, meta, _arrays(res.spheres, res.escaped))


def load_result(path) -> "ReaccumulationResult":
    """Read a file written by :func:`save_result` (ValueError if it is not one)."""
    try:
        meta, s, esc = _read_npz(path)
        if meta.get("kind") != "pyrotsph nbody result":
            raise ValueError("not an N-body result file")
        return ReaccumulationResult(spheres=s, escaped=esc, counters=dict(meta["counters"]), t=float(meta["t"]),
                                    steps=int(meta["steps"]), chunks=int(meta["chunks"]), wall=float(meta["wall"]),
                                    mass_initial=float(meta["mass_initial"]), history=list(meta["history"]),
                                    end_reason=str(meta.get("end_reason", "")))
    except Exception as e:  # noqa: BLE001 - any damage is reported the same way
        raise ValueError(f"{os.fspath(path)}: not a readable N-body result ({type(e).__name__}: {e})") from None


def _load_checkpoint(path, fingerprint, *, kind: str = "pyrotsph nbody checkpoint", label: str = "N-body",
                     required=("t", "steps", "chunks", "wall", "mass_initial", "counters", "history", "next_dt"),
                     check=None):
    """(meta, spheres, escaped) or None with a log line saying why (missing, damaged, another
    run): a file of ``kind`` and this version with the ``required`` meta keys, spheres with finite
    positions, and ``check(path, meta)`` (raises ValueError if the file is unusable); ``label``
    names the phase in the log (the granular phase reads its checkpoints through this too)."""
    from ..engine.sph_run import _log

    if not path or not os.path.exists(path):
        return None
    try:
        meta, s, esc = _read_npz(path)
        if meta.get("kind") != kind or meta.get("version") != CHECKPOINT_VERSION:
            raise ValueError(f"not a {label} checkpoint of this version")
        for k in required:
            if k not in meta:
                raise ValueError(f"missing {k!r}")
        if len(s) == 0 or not np.all(np.isfinite(s.x)):
            raise ValueError("no spheres or non-finite positions")
        if check is not None:
            check(path, meta)
    except Exception as e:  # noqa: BLE001 - a damaged file must never stop the run
        _log(f"{label} checkpoint {path} is unreadable ({type(e).__name__}: {e}); starting the phase from the hand-off")
        return None
    if meta.get("fingerprint") != fingerprint:
        _log(f"{label} checkpoint {path} belongs to other initial spheres; starting the phase from the hand-off")
        return None
    return meta, s, esc


# ---------------------------------------------------------------------------------------------
def _place_exact(lmp, s: Spheres):
    """Overwrite the local atoms' x, v, omega, mass and radius with the exact (binary) values of
    ``s`` (the data file's text and density round-trip would change the last bits)."""
    nlocal = lmp.extract_global("nlocal")
    if nlocal == 0:
        return
    tag = np.asarray(lmp.numpy.extract_atom("id")[:nlocal], np.int64)
    order = np.argsort(s.id)
    k = order[np.searchsorted(s.id, tag, sorter=order)]
    for name, val in (("x", s.x), ("v", s.v), ("omega", s.omega)):
        a = lmp.numpy.extract_atom(name)
        a[:nlocal] = val[k]
    lmp.numpy.extract_atom("rmass")[:nlocal] = s.m[k]
    lmp.numpy.extract_atom("radius")[:nlocal] = s.r[k]


def _accelerations(lmp) -> np.ndarray:
    from ..engine.sph_setup import gather

    f = gather(lmp, "f")
    m = gather(lmp, "rmass")
    return f / m[:, None] if len(m) else np.zeros((0, 3))


def lammps_and_workdir(lmp, workdir, prefix: str, *, screen=False, log=None):
    """The LAMMPS instance of an N-body run (a new one unless ``lmp`` is given) and its working
    folder (unless given, a temporary one made on rank 0 and shared): (lmp, own, workdir, tmpdir),
    ``own`` whether the caller must close lmp, ``tmpdir`` the folder to remove (or None)."""
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    own = lmp is None
    if own:
        from ..engine.lmp import new_lammps

        lmp = new_lammps(screen=screen, log=log)
    tmpdir = None
    if workdir is None:
        tmpdir = tempfile.mkdtemp(prefix=prefix, dir=os.environ.get("PYROTSPH_TMP")) if comm.rank == 0 else None
        workdir = comm.bcast(tmpdir, root=0)
    return lmp, own, workdir, tmpdir


@dataclasses.dataclass
class _Run:
    """What the chunk loop of one N-body run reads (the arguments, SI units, times in s)."""

    lmp: object
    comm: object
    G: float
    gravity: str | None
    dt: float | None
    dt_factor: float
    dt_max: float | None
    chunk: int
    search: str
    growth: float
    skin: float | None
    balance: bool  # rcb balance between chunks (2+ ranks)
    escape_energy: str
    escape_early: bool
    r90: float  # radius about the centre of mass that holds 90 % of the initial mass [m]
    r_esc: float
    r_early: float
    t_end: float
    quiet: float | None  # quiet_periods orbital periods [s]
    quiet_periods: float | None
    checkpoint: str | None
    checkpoint_every: float
    fp: str  # fingerprint of the initial spheres
    callback: object


@dataclasses.dataclass
class _Loop:
    """What changes from chunk to chunk (what a checkpoint holds)."""

    mass_initial: float
    escaped: Escaped
    history: list
    t: float = 0.0
    steps: int = 0
    chunks: int = 0
    wall: float = 0.0
    next_dt: float | None = None
    t_change: float = 0.0  # when the last merge, bounce or escape happened [s]
    offset: dict = dataclasses.field(default_factory=lambda: {k: 0.0 for k in COUNTERS})
    n_esc0: int = 0  # escaped before the first chunk
    end_reason: str = "end time"
    t_ck: float = 0.0  # wall clock of the last checkpoint


def run_reaccumulation(spheres: Spheres, t_end: float | None = None, *, G: float = G_SI, merge: dict | None = None,
                       gravity: str | None = "tree", theta: float = 0.5, order: int = 2,
                       dt: float | None = None, dt_factor: float = 0.2, dt_max: float | None = 10.0,
                       chunk: int = 500, escape_radius: float | None = None, escape_energy: str = "inside",
                       escape_early: bool = True, quiet_periods: float | None = None, search: str = "swept",
                       growth: float = 1.26, skin: float | None = None, balance: bool = True,
                       checkpoint: str | None = None, checkpoint_every: float = 600.0, resume: bool = True,
                       result: str | None = None, progress: bool = False,
                       workdir: str | None = None, screen: bool = False, log: str | None = None,
                       lmp=None, callback=None) -> ReaccumulationResult:
    """Reaccumulation of ``spheres`` from t = 0 to ``t_end`` [s]; see docs/reaccumulation.md.

    t_end: None = automatic, :func:`default_length` (5 days for basalt, scaled by sqrt(R^3/(G M))).
    quiet_periods: also stop once nothing (merge, bounce, escape) happened for this many orbital
    periods 2 pi sqrt(R^3/(G M)). The log says which rule ended the phase (``res.end_reason``).
    merge: settings of fix rotsph/merge: ``f_v``, ``f_w`` (merge factors, default 1), ``normal``
    (0.5), ``tangential`` (1) restitution, ``overlap`` ("pass": merge an overlapping pair only
    if it passes the escape-speed and the spin test, else let it pass - the method's rule;
    "glue": merge whenever the merger spins sub-critically; "merge"; "repel"), ``cascade``
    (search swept: most event passes per step, default 100: overlap merges continue within the
    step, as in OpenSPH; 1 = one event per sphere per step, the former behaviour).
    gravity: "tree" (Barnes-Hut, ``theta``, multipole ``order`` 0/2/3), "direct" or None.
    dt: fixed time step [s]; default ``dt_factor`` * min sqrt(r/|a|), at most ``dt_max`` (the
    method's 0.2 and 10 s), chosen before every chunk of at most ``chunk`` steps.
    search: "swept" (default: the merge fix finds the pairs whose paths over the step meet,
    cost independent of the fastest sphere) or "list" (LAMMPS's size list with a reach of 2 growth
    r_max + skin, skin default 16 v_max dt).
    escape_radius [m]: unbound spheres beyond it are recorded and removed (default 5 times the
    radius about the centre of mass that holds 90% of the mass, r90); escape_early: also unbound
    spheres beyond 2 r90 that move away from the centre of mass (on an unbound orbit in a
    spherical potential they never come back).
    checkpoint: path of a checkpoint (.npz), written by rank 0 at the end of a chunk when
    ``checkpoint_every`` wall seconds have passed; a run that finds a valid one for the same
    spheres continues from it (``resume=False`` ignores it). result: path where the final state
    is written (:func:`save_result`). progress: a tqdm bar on rank 0.
    callback(history_entry, lmp) is called after every chunk (on every rank).
    """
    merge = dict(merge or {})
    _check(spheres, t_end, merge, gravity, escape_energy, dt, dt_factor, dt_max, chunk, escape_radius, G, growth,
           search, quiet_periods, checkpoint_every)
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    r90 = _mass_radius_90(spheres)
    t_dyn = dynamical_time(spheres, G)
    auto = t_end is None
    t_end = default_length(spheres, G) if auto else float(t_end)
    fp = _fingerprint(spheres)
    ck = _load_checkpoint(checkpoint, fp) if (checkpoint and resume and comm.rank == 0) else None
    ck = comm.bcast(ck, root=0)  # rank 0's reading decides for all
    start = spheres if ck is None else ck[1]
    lmp, own, workdir, tmpdir = lammps_and_workdir(lmp, workdir, "pyrotsph_nb_", screen=screen, log=log)
    run = _Run(lmp=lmp, comm=comm, G=G, gravity=gravity, dt=dt, dt_factor=dt_factor, dt_max=dt_max, chunk=chunk,
               search=search, growth=growth, skin=skin, balance=balance and comm.size > 1,
               escape_energy=escape_energy, escape_early=escape_early, r90=r90,
               r_esc=float(escape_radius) if escape_radius is not None else 5.0 * r90, r_early=2.0 * r90,
               t_end=t_end, quiet=None if quiet_periods is None else float(quiet_periods) * 2.0 * math.pi * t_dyn,
               quiet_periods=quiet_periods, checkpoint=checkpoint, checkpoint_every=checkpoint_every, fp=fp,
               callback=callback)
    datafile = _load_spheres(run, workdir, spheres, start, ck, merge=merge, theta=theta, order=order)
    loop = _fresh_loop(run, spheres) if ck is None else _resumed_loop(run, ck, checkpoint, start)
    _log_plan(run, auto, merge)
    final = _chunks(run, loop, progress)
    return _finish(run, loop, final, own=own, tmpdir=tmpdir, datafile=datafile, result=result)


def _mass_radius_90(s: Spheres) -> float:
    """Radius [m] about the centre of mass of ``s`` within which (sphere centre distance plus
    radius) 90 % of the mass lies."""
    M0 = s.m.sum()
    xc0 = (s.m[:, None] * s.x).sum(0) / M0
    d0 = np.linalg.norm(s.x - xc0, axis=1) + s.r
    by_d = np.argsort(d0, kind="stable")
    return float(d0[by_d][min(np.searchsorted(np.cumsum(s.m[by_d]), 0.9 * M0), len(s) - 1)])


def _load_spheres(run: _Run, workdir, s0: Spheres, start: Spheres, ck, *, merge, theta, order) -> str:
    """Write ``start`` to the data file (rank 0), read it, set up the physics and overwrite the
    atoms with the exact values; returns the data file's path."""
    from ..engine import commands as C

    lmp, comm = run.lmp, run.comm
    datafile = os.path.join(workdir, "nbody_start.data")
    if comm.rank == 0:
        os.makedirs(workdir, exist_ok=True)
        write_nbody_data(datafile, start, ntypes=max(int(s0.type.max()), int(start.type.max())))
    comm.Barrier()
    cmds = C.nbody_setup(datafile, tiled=run.balance)
    cmds += C.nbody_physics(G=run.G, gravity=run.gravity, theta=theta, order=order, merge=merge, search=run.search,
                            growth=run.growth,
                            absorbed=0.0 if ck is None else float(ck[0]["counters"]["absorbed_mass"]))
    for c in cmds:
        lmp.command(c)
    _place_exact(lmp, start)
    return datafile


def _fresh_loop(run: _Run, s0: Spheres) -> _Loop:
    """The loop state at the hand-off: fragments that are already escaping leave before the first run."""
    loop = _Loop(mass_initial=float(s0.m.sum()), escaped=Escaped(), history=[])
    _remove_escapers(run, loop, _gather_spheres(run.lmp), early=False)
    return loop


def _resumed_loop(run: _Run, ck, checkpoint, start: Spheres) -> _Loop:
    """The loop state of a checkpoint; LAMMPS's step counter continues from it."""
    from ..engine import commands as C
    from ..engine.sph_run import _log

    meta, _, escaped = ck
    loop = _Loop(mass_initial=float(meta["mass_initial"]), escaped=escaped, history=list(meta["history"]),
                 t=float(meta["t"]), steps=int(meta["steps"]), chunks=int(meta["chunks"]), wall=float(meta["wall"]))
    loop.next_dt, loop.t_change = meta["next_dt"], float(meta.get("t_change", loop.t))
    loop.offset = {k: float(meta["counters"][k]) for k in COUNTERS}
    run.lmp.command(C.reset_step(int(meta.get("lammps_step", loop.steps))))
    _log(f"N-body phase resumed from {checkpoint} at t = {loop.t:.6g} s ({len(start)} spheres, {loop.steps} steps)")
    return loop


def _log_plan(run: _Run, auto: bool, merge: dict):
    from ..engine.sph_run import _log

    t_end, quiet, dt = run.t_end, run.quiet, run.dt
    _log(f"N-body phase: until t = {t_end:.6g} s ({t_end / 86400:.3g} days; "
         f"{'automatic: 5 days x sqrt(R^3/GM) / basalt' if auto else 'given'}), "
         + (f"or quiet for {run.quiet_periods:g} orbital periods ({quiet:.4g} s); " if quiet else "")
         + f"dt = {'%g s' % dt if dt else '%g sqrt(r/|a|) <= %s s' % (run.dt_factor, run.dt_max)}, "
           f"search {run.search}, overlap {merge.get('overlap', 'pass')}, f_v {merge.get('f_v', 1.0):g}")


def _counters_now(run: _Run, loop: _Loop) -> dict:
    """fix rotsph/merge's counters plus those of the runs before a resume."""
    c = _counters(run.lmp, "nb_merge")
    for k in COUNTERS:
        if k not in ("max_radius", "reach", "absorbed_mass"):  # the fix continues that one itself
            c[k] += loop.offset[k]
    return c


def _end_reason(run: _Run, loop: _Loop, cur: Spheres) -> str | None:
    """Which rule ends the phase before the next chunk (None: none does)."""
    if loop.t >= run.t_end - 1e-12 * run.t_end:
        return f"end time {run.t_end:.6g} s reached"
    if len(cur) < 2:
        return "one sphere left"
    if run.quiet is not None and loop.t - loop.t_change >= run.quiet:
        return f"nothing changed for {run.quiet_periods:g} orbital periods ({loop.t - loop.t_change:.4g} s)"
    return None


def _chunks(run: _Run, loop: _Loop, progress: bool) -> Spheres:
    """Chunks until a rule ends the phase (``loop.end_reason``); returns the spheres left."""
    from ..engine.sph_run import _progress

    bar = _progress(run.t_end, "reaccumulation", progress)
    bar.update(loop.t)
    loop.t_ck = _time.perf_counter()
    loop.n_esc0 = len(loop.escaped)
    while True:
        cur = _gather_spheres(run.lmp)
        reason = _end_reason(run, loop, cur)
        if reason is not None:
            loop.end_reason = reason
            break
        _chunk(run, loop, cur, bar)
    bar.close()
    return cur


def _chunk(run: _Run, loop: _Loop, cur: Spheres, bar):
    """One chunk: its step and length, the neighbour settings, the run; then the absorbed and
    escaping spheres leave and the chunk is recorded (history, callback, checkpoint)."""
    from ..engine import commands as C

    step, n = _chunk_size(run, loop, cur)
    _set_neighbours(run, cur, step)
    n_start = len(cur)
    done, w_run = _run_steps(run, loop, step, n, bar)
    for c in C.nbody_delete("nb_dead"):  # absorbed spheres: their mass is already in the survivors
        run.lmp.command(c)
    cur = _remove_escapers(run, loop, _gather_spheres(run.lmp), early=run.escape_early)
    cnt = _counters_now(run, loop)
    events = [cnt["merges"], cnt["bounces"], len(loop.escaped)]
    if events != (loop.history[-1]["events"] if loop.history else [0.0, 0.0, loop.n_esc0]):
        loop.t_change = loop.t
    loop.next_dt = (gravity_time_step(cur, _accelerations(run.lmp), run.dt_factor, run.dt_max)
                    if (run.dt is None and run.gravity is not None and len(cur)) else None)
    loop.history.append(dict(t=loop.t, dt=step, steps=done, n_start=n_start, n=len(cur), wall=w_run,
                             largest_mass=float(cur.m.max()) if len(cur) else 0.0,
                             bound_mass=bound_to_largest(cur, run.G), escaped=len(loop.escaped),
                             merges=cnt["merges"], events=events))
    bar.set_postfix(spheres=len(cur), merges=int(cnt["merges"]), escaped=len(loop.escaped))
    if run.callback is not None:
        run.callback(loop.history[-1], run.lmp)
    _maybe_checkpoint(run, loop, cur, cnt)


def _first_step(run: _Run, loop: _Loop, cur: Spheres) -> float:
    """The time step [s] of the next chunk: fixed, chosen at the end of the last chunk, or from
    the forces now."""
    if run.dt is not None:
        return float(run.dt)
    if loop.next_dt is not None:
        return float(loop.next_dt)
    if run.gravity is None:
        return float(run.dt_max or run.t_end)
    run.lmp.command("run 0 post no")  # forces at the start
    return gravity_time_step(cur, _accelerations(run.lmp), run.dt_factor, run.dt_max)


def _chunk_size(run: _Run, loop: _Loop, cur: Spheres) -> tuple[float, int]:
    """(time step [s], steps) of the next chunk, which ends at t_end at the latest."""
    step = _first_step(run, loop, cur)
    left = run.t_end - loop.t
    # short chunks while unbound spheres are about (escapers are removed between chunks): the
    # fastest of them moves at most r90 per chunk
    unb = find_escapers(cur, 0.0, run.G, "inside") if len(cur) > 1 else np.zeros(len(cur), bool)
    v_unb = float(np.max(np.linalg.norm(cur.v[unb] - cur.momentum / cur.mass, axis=1))) if unb.any() else 0.0
    n_cap = int(min(int(run.chunk), max(10, math.ceil(run.r90 / max(v_unb * step, 1e-300)))))
    n = int(min(n_cap, math.ceil(left / step - 1e-9)))
    n = max(n, 1)
    if n * step > left:
        step = left / n
    return step, n


def _set_neighbours(run: _Run, cur: Spheres, step: float):
    """Neighbour settings of the chunk: search list, a reach of 2 growth r_max + skin; swept, ghosts only."""
    from ..engine import commands as C

    skin = run.skin
    if run.search == "list":
        vmax = float(np.max(np.linalg.norm(cur.v, axis=1)))
        sk = float(skin) if skin is not None else max(16.0 * vmax * step, 0.05 * float(np.median(cur.r)))
        reach = 2.0 * float(run.growth) * float(cur.r.max()) + sk
        ext = np.ptp(cur.x, axis=0)
        nsq = len(cur) <= 256 or float(ext.min()) < reach / 50.0
        ncmd = C.nbody_neighbors(sk, nsq=nsq, binsize=max(reach, float(ext.max()) / 200.0),
                                 one=max(2000, len(cur) + 16))
    else:
        # no neighbour lists: the skin only sets the ghost shell (unused by our fixes)
        ncmd = C.nbody_neighbors(float(skin) if skin is not None else float(np.median(cur.r)), nsq=True)
    for c in ncmd:
        run.lmp.command(c)


def _run_steps(run: _Run, loop: _Loop, step: float, n: int, bar) -> tuple[int, float]:
    """Run n steps of ``step`` [s]; returns (steps done, wall seconds)."""
    from ..engine import commands as C

    lmp = run.lmp
    s_before = int(lmp.get_thermo("step"))
    t0 = _time.perf_counter()
    for c in C.nbody_chunk(step, n, balance=run.balance):
        lmp.command(c)
    w_run = _time.perf_counter() - t0
    loop.wall += w_run
    done = int(lmp.get_thermo("step")) - s_before
    loop.t += done * step
    loop.steps += done
    loop.chunks += 1
    bar.update(done * step)
    return done, w_run


def _remove_escapers(run: _Run, loop: _Loop, cur: Spheres, *, early: bool) -> Spheres:
    """Record and delete the escaping spheres of ``cur`` (early: also the receding ones beyond
    r_early); returns the spheres left."""
    out = find_escapers(cur, run.r_esc, run.G, run.escape_energy)
    if early and len(cur) > 1:
        out |= _receding_escapers(cur, run.r_early, run.G)
    if out.any():
        loop.escaped.add(cur.take(out), loop.t)
        _flag_and_delete(run.lmp, set(cur.id[out].tolist()))
        cur = cur.take(~out)
    return cur


def _maybe_checkpoint(run: _Run, loop: _Loop, cur: Spheres, cnt: dict):
    """Rank 0 writes a checkpoint when checkpoint_every wall seconds have passed since the last."""
    if run.checkpoint and run.comm.rank == 0 and _time.perf_counter() - loop.t_ck >= float(run.checkpoint_every):
        meta = dict(kind="pyrotsph nbody checkpoint", version=CHECKPOINT_VERSION, fingerprint=run.fp, t=loop.t,
                    steps=loop.steps, chunks=loop.chunks, wall=loop.wall, mass_initial=loop.mass_initial,
                    counters=cnt, history=loop.history, next_dt=loop.next_dt, t_change=loop.t_change,
                    lammps_step=int(run.lmp.get_thermo("step")), t_end=run.t_end)
        _write_npz(run.checkpoint, meta, _arrays(cur, loop.escaped))
        loop.t_ck = _time.perf_counter()


def _remove_workdir(comm, tmpdir, datafile):
    """Rank 0 removes the data file and the temporary folder made by :func:`lammps_and_workdir` (if any)."""
    if tmpdir is not None and comm.rank == 0:
        try:
            os.remove(datafile)
            os.rmdir(tmpdir)
        except OSError:
            pass


def _finish(run: _Run, loop: _Loop, final: Spheres, *, own, tmpdir, datafile, result) -> ReaccumulationResult:
    """Close LAMMPS (if ours), tidy up, log the end, write ``result`` (rank 0) and return the result."""
    from ..engine.sph_run import _log

    counters = _counters_now(run, loop)
    if own:
        run.lmp.close()
    _remove_workdir(run.comm, tmpdir, datafile)
    escaped = loop.escaped
    res = ReaccumulationResult(spheres=final, escaped=escaped, counters=counters, t=loop.t, steps=loop.steps,
                               chunks=loop.chunks, wall=loop.wall, mass_initial=loop.mass_initial,
                               history=loop.history, end_reason=loop.end_reason)
    _log(f"N-body phase ended: {loop.end_reason}; t = {loop.t:.6g} s, {loop.steps} steps, {len(final)} spheres left, "
         f"{len(escaped)} escaped, {int(counters['merges'])} merges, {int(counters['bounces'])} bounces, "
         f"mass budget {res.mass_budget_error:.1e}")
    if result and run.comm.rank == 0:
        save_result(result, res)
    run.comm.Barrier()
    return res


def _receding_escapers(s: Spheres, radius: float, G: float) -> np.ndarray:
    """Spheres beyond ``radius`` from the centre of mass, unbound by :func:`find_escapers`
    ("inside"), that move away from the centre of mass and from the largest sphere."""
    M = s.m.sum()
    xc = (s.m[:, None] * s.x).sum(0) / M
    vc = (s.m[:, None] * s.v).sum(0) / M
    L = int(np.argmax(s.m))
    out = find_escapers(s, radius, G, "inside")
    out &= np.einsum("ij,ij->i", s.x - xc, s.v - vc) > 0
    return out & (np.einsum("ij,ij->i", s.x - s.x[L], s.v - s.v[L]) > 0)


def _flag_and_delete(lmp, ids: set):
    """Delete the atoms with these IDs (on every rank) through a per-atom flag and a group."""
    from ..engine import commands as C

    nlocal = lmp.extract_global("nlocal")
    tag = lmp.numpy.extract_atom("id")[:nlocal]
    flag = lmp.numpy.extract_atom("i_nb_escape")
    flag[:nlocal] = np.fromiter((1 if int(t) in ids else 0 for t in tag), dtype=flag.dtype, count=nlocal)
    before, after = C.nbody_flagged()
    for c in before + after:
        lmp.command(c)


def cold_cloud(n: int, cloud_radius: float, sphere_radius: float, density: float = 2700.0, *,
               spin=(0.0, 0.0, 0.0), seed: int = 1) -> Spheres:
    """A test scene: ``n`` equal spheres placed at random, without overlaps, in a ball of radius
    ``cloud_radius``, at rest in the frame rotating rigidly with angular velocity ``spin``
    (v = spin x (x - x_cm)). Deterministic for a given seed."""
    if n < 1 or sphere_radius <= 0 or cloud_radius <= sphere_radius:
        raise ValueError("cold_cloud: need n >= 1 and cloud_radius > sphere_radius > 0")
    fill = n * sphere_radius**3 / (cloud_radius - sphere_radius) ** 3
    if fill > 0.3:
        raise ValueError(f"cold_cloud: filling factor {fill:.2f} is too high for random placement (<= 0.3)")
    rng = np.random.default_rng(seed)
    pts = np.empty((n, 3))
    cell = 2.0 * sphere_radius
    lim = cloud_radius - sphere_radius
    grid: dict = {}
    k = 0
    while k < n:
        p = rng.uniform(-lim, lim, size=3)
        if p @ p > lim * lim:
            continue
        key = tuple(np.floor(p / cell).astype(int))
        near = [q for dx in (-1, 0, 1) for dy in (-1, 0, 1) for dz in (-1, 0, 1)
                for q in grid.get((key[0] + dx, key[1] + dy, key[2] + dz), ())]
        if near and np.min(np.sum((pts[near] - p) ** 2, axis=1)) < cell * cell:
            continue
        grid.setdefault(key, []).append(k)
        pts[k] = p
        k += 1
    pts -= pts.mean(axis=0)
    m = np.full(n, 4.0 / 3.0 * np.pi * sphere_radius**3 * density)
    v = np.cross(np.asarray(spin, float), pts)
    return Spheres(x=pts, v=v, m=m, r=np.full(n, float(sphere_radius)))


def fragment_cloud(n: int, radius: float, density: float = 2700.0, *, ejecta_fraction: float = 0.15,
                   v_max: float = 2000.0, dispersion: float = 0.05, period_h: float | None = None,
                   seed: int = 1) -> Spheres:
    """A test scene shaped like a hand-off after a cratering impact: a body of radius ``radius``
    made of overlapping spheres on a cubic lattice (volumes summing to the body's), with a small
    random velocity ``dispersion`` [m/s] (and rigid spin of period ``period_h``), plus a fraction
    ``ejecta_fraction`` of the spheres as ejecta just above the surface in a 45-degree cone about +x,
    moving outwards with speeds from 0.3 v_esc to ``v_max`` (a power law, dN/dv ~ v^-2.5: most
    slow and bound, a tail fast and unbound). Deterministic for a given seed."""
    rng = np.random.default_rng(seed)
    n_ej = int(round(ejecta_fraction * n))
    n_b = n - n_ej
    vol = 4.0 / 3.0 * np.pi * radius**3
    a = (vol / n_b) ** (1.0 / 3.0)
    k = int(np.ceil(radius / a)) + 1
    g = np.arange(-k, k + 1) * a
    X = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3) + 0.5 * a
    X = X[np.argsort(np.linalg.norm(X, axis=1), kind="stable")][:n_b]
    r_s = (3.0 * a**3 / (4.0 * np.pi)) ** (1.0 / 3.0)
    m_s = density * a**3
    M = m_s * n
    v_esc = math.sqrt(2.0 * G_SI * M / radius)
    V = rng.normal(scale=dispersion, size=(n_b, 3))
    if period_h:
        V += np.cross([0.0, 0.0, 2.0 * np.pi / (3600.0 * period_h)], X)
    # ejecta: directions in a cone, speeds by inverse transform of a v^-2.5 law
    u = rng.uniform(size=n_ej)
    v_lo = 0.3 * v_esc
    sp = v_lo * (1.0 - u * (1.0 - (v_lo / v_max) ** 1.5)) ** (-1.0 / 1.5)
    ct = rng.uniform(np.cos(np.pi / 4), 1.0, n_ej)
    ph = rng.uniform(0, 2 * np.pi, n_ej)
    st = np.sqrt(1 - ct**2)
    dirs = np.column_stack([ct, st * np.cos(ph), st * np.sin(ph)])
    R_ej = radius + r_s + rng.uniform(0.0, 10.0 * a, n_ej)
    Xe = dirs * R_ej[:, None]
    Ve = dirs * sp[:, None]
    x = np.vstack([X, Xe])
    v = np.vstack([V, Ve])
    v -= v.mean(axis=0)
    return Spheres(x=x, v=v, m=np.full(n, m_s), r=np.full(n, r_s))
