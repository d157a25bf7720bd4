"""The N-body (reaccumulation) phase with soft-sphere contacts: LAMMPS's GRANULAR package.

    from pyrotsph.phases.granular import run_granular
    from pyrotsph.scene import Granular
    res = run_granular(handoff(sph_state).spheres, t_end=3600.0, granular=Granular())
    res.spheres, res.escaped, res.counters["youngs_modulus"], res.history[-1]["energy"]

The spheres interact through ``pair_style granular`` (Hertz normal force with material
constants, damping from the restitution coefficient, Mindlin tangential friction, rolling and
twisting resistance), are integrated by ``fix nve/sphere`` and attract each other through
``fix rotsph/gravity soften sphere``. By default nothing merges: fragments stay aggregates of
touching spheres (:mod:`pyrotsph.family.aggregates` finds them). With ``Granular.merge``, ``fix
rotsph/merge ... bounce no`` merges the pairs that pass the method's escape-speed (f_v) and spin
(f_w) tests at the start of their contact and leaves every other contact to pair granular.
With ``Granular.cohesion`` (surface energy [J/m^2]) the normal model is JKR with viscoelastic
damping calibrated to the restitution coefficient (:func:`viscoelastic_coefficient`).

Stiffness and time step (docs/granular.md): the Young's modulus is reduced so that two equal
spheres meeting head-on at the design speed v overlap by ``max_overlap`` of their radius,
E* = (5 sqrt(2) pi / 8) rho v^2 / eps^(5/2), E = 2 (1 - nu^2) E*. The time step follows the
contact physics, chosen before every chunk (:func:`contact_step`): the contact time of the
stiffest active or imminent contact over ``steps_per_contact``, and the free flight of the fastest
sphere against the neighbour skin.

Protection (as the hard-sphere phase): checkpoints every ``checkpoint_every`` wall seconds (an
.npz and LAMMPS's restart file, which holds the contact histories) from which a killed run
resumes to the same answer, a tqdm bar (escaped, merged and sphere counts, an ETA from the
recent chunks), a summary line at the end and the history (M_LR(t), bound mass, aggregates) on
disk as CSV.

Hand-off: :func:`separate` shrinks every sphere to at most half the distance to its nearest
neighbour (mass kept, density raised), so no pair overlaps at the start and the contacts store
no elastic energy (the volume-equivalent spheres of Eq. 18 overlap by ~24 % of a diameter in an
SPH lattice, which a soft contact would turn into an explosion).

Runs SPMD under MPI: every rank calls it with the same arguments and gets the same result.
"""
from __future__ import annotations

import dataclasses
import math
import os
import time as _time

import numpy as np

from ..engine import commands
from .handoff import Spheres, write_nbody_data
from ..engine.lmp import integer, num, path_arg
from .nbody import (CHECKPOINT_VERSION, G_SI, Escaped, ReaccumulationResult, _arrays, _fingerprint, _gather_spheres,
                    _load_checkpoint as _read_checkpoint, _mass_radius_90, _receding_escapers, _remove_workdir,
                    _write_npz, find_escapers, lammps_and_workdir, save_result)
from ..scene import Granular, Reaccumulation

#: Hertz: the contact time of a head-on collision is 2.94 delta_max / v (Johnson 1985, Sect. 11.4)
HERTZ_TC = 2.9432


def reduced_youngs_modulus(density: float, speed: float, max_overlap: float = 0.01,
                           poisson_ratio: float = 0.25) -> float:
    """Young's modulus E [Pa] for which two equal spheres of ``density`` [kg/m^3] meeting head-on
    at relative ``speed`` [m/s] overlap by ``max_overlap`` times their radius (any radius):
    (8/15) E* sqrt(R*) d^(5/2) = (1/2) m* v^2 with m* = m/2, R* = r/2, d = eps r gives
    E* = (5 sqrt(2) pi / 8) rho v^2 eps^(-5/2); LAMMPS mixes E_eff = E / (2 (1 - nu^2))."""
    e_star = 5.0 * math.sqrt(2.0) * math.pi / 8.0 * density * speed**2 / max_overlap**2.5
    return 2.0 * (1.0 - poisson_ratio**2) * e_star


def max_overlap(radius: float, density: float, speed: float, youngs_modulus: float,
                poisson_ratio: float = 0.25) -> float:
    """Largest overlap [m] of two equal spheres (radius [m]) meeting head-on at ``speed`` (Hertz, no damping)."""
    e_star = youngs_modulus / (2.0 * (1.0 - poisson_ratio**2))
    m_eff = 0.5 * 4.0 / 3.0 * math.pi * radius**3 * density
    return (15.0 * m_eff * speed**2 / (16.0 * e_star * math.sqrt(0.5 * radius))) ** 0.4


def contact_time(radius: float, density: float, speed: float, youngs_modulus: float,
                 poisson_ratio: float = 0.25) -> float:
    """Hertz contact time [s] of two equal spheres meeting head-on at ``speed``: 2.94 d_max / v."""
    return HERTZ_TC * max_overlap(radius, density, speed, youngs_modulus, poisson_ratio) / speed


def _hertz_rebound(b: float) -> float:
    """Restitution of the scaled viscoelastic Hertz contact x'' = -(5/4) x^(3/2) - b x^(1/2) x',
    x(0) = 0, x'(0) = 1 (x = overlap / undamped largest overlap, time in units of that overlap /
    the impact speed): -x' when x returns to 0."""
    from scipy.integrate import solve_ivp

    def rhs(t, y):
        x = max(y[0], 0.0)
        return [y[1], -1.25 * x**1.5 - b * math.sqrt(x) * y[1]]

    def out(t, y):
        return y[0]
    out.terminal, out.direction = True, -1
    sol = solve_ivp(rhs, (0.0, 50.0), [0.0, 1.0], events=out, rtol=1e-10, atol=1e-12, first_step=1e-6)
    return float(-sol.y_events[0][0][1]) if len(sol.t_events[0]) else 0.0


def viscoelastic_coefficient(restitution: float, radius: float, density: float, speed: float,
                             youngs_modulus: float, poisson_ratio: float = 0.25) -> float:
    """eta_n0 [1/(m s)] of LAMMPS's ``damping viscoelastic`` (F = -eta_n0 m_eff a v_n, a = sqrt(R_eff d)
    the contact radius) for which two equal spheres (radius [m], density [kg/m^3]) meeting head-on
    at ``speed`` [m/s] rebound with ``restitution`` (Hertz without cohesion). The scaled contact has
    one parameter b = eta_n0 sqrt(R_eff) d_max^(3/2) / v; b is found for e, and e depends on speed
    and size (1 - e grows as v^(1/5) at fixed size, Brilliantov et al. 1996), unlike coeff_restitution."""
    from scipy.optimize import brentq

    if not 0 < restitution <= 1:
        raise ValueError(f"restitution: must be in (0, 1], got {restitution!r}")
    if restitution == 1:
        return 0.0
    b = brentq(lambda b: _hertz_rebound(b) - restitution, 0.0, 1e3, xtol=1e-12, rtol=1e-10)
    d = max_overlap(radius, density, speed, youngs_modulus, poisson_ratio)
    return b * speed / (math.sqrt(0.5 * radius) * d**1.5)


def escape_speed(s: Spheres, G: float = G_SI) -> float:
    """sqrt(2 G M / R) of the spheres' total mass M packed at their mean density into one ball."""
    rho = s.mass / s.volume
    R = (3.0 * s.mass / (4.0 * math.pi * rho)) ** (1.0 / 3.0)
    return math.sqrt(2.0 * G * s.mass / R)


def separate(s: Spheres) -> Spheres:
    """Hand-off without overlaps: each radius becomes min(r_i, d_i / 2), d_i the distance to the
    nearest other sphere, so r_i + r_j <= |x_i - x_j| for every pair; masses, positions,
    velocities and spins are kept (the density m / (4/3 pi r^3) rises)."""
    from scipy.spatial import cKDTree

    if len(s) < 2:
        return s.take(slice(None))
    d, _ = cKDTree(s.x).query(s.x, k=2)
    r = np.minimum(s.r, 0.5 * d[:, 1])
    if not np.all(r > 0):
        raise ValueError("spheres: two spheres share a position (no radius separates them)")
    return Spheres(x=s.x, v=s.v, m=s.m, r=r, omega=s.omega, id=s.id, type=s.type)


def overlaps(s: Spheres) -> np.ndarray:
    """Overlap / (smaller radius) of every overlapping pair (empty if none)."""
    from scipy.spatial import cKDTree

    if len(s) < 2:
        return np.zeros(0)
    pairs = cKDTree(s.x).query_pairs(2.0 * float(s.r.max()), output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros(0)
    i, j = pairs[:, 0], pairs[:, 1]
    ov = s.r[i] + s.r[j] - np.linalg.norm(s.x[i] - s.x[j], axis=1)
    keep = ov > 0
    return ov[keep] / np.minimum(s.r[i], s.r[j])[keep]


def kinetic_energy(s: Spheres) -> float:
    """Translational plus rotational (I = 0.4 m r^2) kinetic energy [J]."""
    return float(0.5 * (s.m * (s.v**2).sum(1)).sum() + 0.5 * (0.4 * s.m * s.r**2 * (s.omega**2).sum(1)).sum())


def _delete(lmp, ids: set):
    """Delete the atoms with these IDs on every rank (per-atom flag -> group -> delete_atoms)."""
    nlocal = lmp.extract_global("nlocal")
    tag = lmp.numpy.extract_atom("id")[:nlocal]
    flag = lmp.numpy.extract_atom("i_nb_escape")
    flag[:nlocal] = np.fromiter((1 if int(t) in ids else 0 for t in tag), dtype=flag.dtype, count=nlocal)
    lmp.command("group gr_gone variable gr_esc")
    lmp.command("delete_atoms group gr_gone compress no")
    lmp.command("group gr_gone delete")


#: look-ahead of the step rule [median radii]: pairs closer than this (gap) are the candidate
#: contacts of the next chunk, and a chunk lasts at most the time two spheres at the fastest
#: sphere's speed need to close it
LOOK_AHEAD = 2.0
#: the fastest spheres (this fraction of them) are followed along their paths over the horizon
FAST_FRACTION = 0.01
#: the neighbour skin, between these fractions of the median radius (2 v_max dt within them)
SKIN_MIN, SKIN_MAX = 0.05, 0.5


def _pairs_near(s: Spheres, gap: float):
    """(i, j, overlap [m]) of the pairs whose surfaces are closer than ``gap`` [m] (overlap < 0: apart)."""
    from scipy.spatial import cKDTree

    if len(s) < 2:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
    pairs = cKDTree(s.x).query_pairs(2.0 * float(s.r.max()) + gap, output_type="ndarray")
    if len(pairs) == 0:
        return np.zeros(0, int), np.zeros(0, int), np.zeros(0)
    i, j = pairs[:, 0], pairs[:, 1]
    d = s.r[i] + s.r[j] - np.linalg.norm(s.x[j] - s.x[i], axis=1)
    keep = d > -gap
    return i[keep], j[keep], d[keep]


def contact_step(s: Spheres, youngs_modulus: float, poisson_ratio: float, steps_per_contact: float, *,
                 a_max: float = 0.0, dt_max: float = 10.0, skin: float | None = None) -> dict:
    """The granular time step of the next chunk for spheres ``s`` (docs/granular.md, "Time step"),
    ``a_max`` [m/s^2] the largest acceleration of a sphere now:

    * horizon: the chunk lasts at most the time T in which two spheres at speed v_b (relative
      to the centre of mass) and acceleration a_max close a gap of LOOK_AHEAD median radii
      (2 v_b T + a_max T^2 = look-ahead): no pair farther apart touches within it. v_b is the
      fastest speed but that of the fastest FAST_FRACTION of the spheres, which are followed
      along their paths over T instead (every sphere within r_i + r_max + look-ahead of the path
      is a candidate): a few fast ejecta do not shorten the chunks of all.
    * contacts: every candidate pair (in contact or closer than the look-ahead, or near a fast
      sphere's path), with its overlap d and its approach speed w = max(0, -dv.n) (for a pair
      apart, w^2 + min(4 a_max gap, (2 a_max T)^2): what falling through the gap within T can
      add); its largest overlap if it keeps approaching is
      d_max^(5/2) = d^(5/2) + (15/16) m* w^2 / (E* sqrt(R*)) (Hertz energy), its normal stiffness
      there k = 2 E* sqrt(R* d_max), its contact time t_c = pi sqrt(m* / k) (the half period of the
      contact's oscillation; for a fresh head-on impact 0.78 of Hertz's 2.94 d_max / w). The step
      is the smallest t_c / ``steps_per_contact``: a resting contact under a light load is soft and
      long, a fast impact or a heavily loaded contact short.
    * free flight: no sphere moves more than half the neighbour skin in a step, skin / (2 v_hi),
      v_hi = v_max + a_max T (the skin is 2 v_hi dt_contact within SKIN_MIN..SKIN_MAX median radii
      unless given), so LAMMPS's lists never let a contact start unseen.

    Returns dt, dt_contact, dt_flight, skin, horizon (T [s]), contacts (pairs overlapping), the
    stiffest pair's t_c and v_hi."""
    e_star = youngs_modulus / (2.0 * (1.0 - poisson_ratio**2))
    r_med = float(np.median(s.r))
    look = LOOK_AHEAD * r_med
    speed = np.linalg.norm(s.v - s.momentum / s.mass, axis=1) if len(s) > 1 else np.zeros(len(s))
    vmax = float(speed.max()) if len(s) else 0.0
    # the fastest FAST_FRACTION of the spheres are followed along their paths (swept), so the
    # horizon is set by the others
    fast = speed > float(np.quantile(speed, 1.0 - FAST_FRACTION)) if len(s) >= 2 / FAST_FRACTION else \
        np.zeros(len(s), bool)
    v_b = float(speed[~fast].max()) if (~fast).any() else 0.0
    a = max(float(a_max), 0.0)
    if a > 0:
        horizon = (math.sqrt(4.0 * v_b**2 + 4.0 * a * look) - 2.0 * v_b) / (2.0 * a)
    else:
        horizon = look / (2.0 * v_b) if v_b > 0 else math.inf
    i, j, d = _pairs_near(s, look)
    if fast.any() and math.isfinite(horizon):
        i, j, d = _swept_pairs(s, np.flatnonzero(fast), horizon, look, (i, j, d))
    t_c = math.inf
    if len(i):
        n = s.x[j] - s.x[i]
        n /= np.linalg.norm(n, axis=1)[:, None]
        gain2 = np.minimum(4.0 * a * np.maximum(-d, 0.0), (2.0 * a * horizon) ** 2 if math.isfinite(horizon) else np.inf)
        w2 = np.maximum(-np.einsum("ij,ij->i", s.v[j] - s.v[i], n), 0.0) ** 2 + gain2
        m_eff = s.m[i] * s.m[j] / (s.m[i] + s.m[j])
        r_eff = s.r[i] * s.r[j] / (s.r[i] + s.r[j])
        d_max = (np.maximum(d, 0.0) ** 2.5 + 15.0 / 16.0 * m_eff * w2 / (e_star * np.sqrt(r_eff))) ** 0.4
        live = d_max > 0
        if live.any():
            k = 2.0 * e_star * np.sqrt(r_eff[live] * d_max[live])
            t_c = float(np.min(np.pi * np.sqrt(m_eff[live] / k)))
    dt_contact = t_c / float(steps_per_contact)
    v_hi = vmax + a * (horizon if math.isfinite(horizon) else 0.0)
    if skin is None:
        skin = min(max(2.0 * v_hi * min(dt_contact, dt_max), SKIN_MIN * r_med), SKIN_MAX * r_med)
    dt_flight = float(skin) / (2.0 * v_hi) if v_hi > 0 else math.inf
    dt = float(min(dt_contact, dt_flight, dt_max))
    return dict(dt=dt, dt_contact=dt_contact, dt_flight=dt_flight, skin=float(skin), horizon=float(horizon),
                contacts=int(np.count_nonzero(d > 0)), t_contact=t_c, v_hi=float(v_hi))


def _swept_pairs(s: Spheres, fast: np.ndarray, horizon: float, look: float, near):
    """``near`` (i, j, overlap) plus the pairs of each fast sphere with every sphere within
    r_i + r_max + look of its path x_i + (v_i - v_cm) t, 0 <= t <= horizon (points every median
    radius): the others move less than the look-ahead within the horizon. Pairs once, i < j."""
    from scipy.spatial import cKDTree

    tree = cKDTree(s.x)
    vc = s.momentum / s.mass
    step = float(np.median(s.r))
    r_max = float(s.r.max())
    extra = []
    for k in fast:
        u = s.v[k] - vc
        n_pts = int(min(1000, math.ceil(float(np.linalg.norm(u)) * horizon / step))) + 1
        pts = s.x[k] + np.linspace(0.0, horizon, n_pts)[:, None] * u
        hit = np.unique(np.concatenate(tree.query_ball_point(pts, float(s.r[k]) + r_max + look)).astype(int))
        hit = hit[hit != k]
        extra.append(np.column_stack([np.minimum(hit, k), np.maximum(hit, k)]))
    i, j, _ = near
    allp = np.unique(np.vstack([np.column_stack([i, j])] + extra).astype(int), axis=0) if extra else \
        np.column_stack([i, j])
    i, j = allp[:, 0], allp[:, 1]
    return i, j, s.r[i] + s.r[j] - np.linalg.norm(s.x[j] - s.x[i], axis=1)


def _neighbour_commands(cur: Spheres, skin: float) -> list[str]:
    """Skin, bins as wide as the reach rounded up to half an octave (at most 200^3; nsq for few
    spheres or a flat set): the same commands from chunk to chunk while nothing moves much."""
    reach = 2.0 * float(cur.r.max()) + skin
    ext = np.ptp(cur.x, axis=0)
    if len(cur) <= 256 or float(ext.min()) < reach / 50.0:
        return [f"neighbor {num(skin, 'skin')} nsq"]
    return [f"neighbor {num(skin, 'skin')} bin",
            f"neigh_modify binsize {num(_round_up(max(reach, float(ext.max()) / 200.0), 2), 'binsize')}"]


def design(s: Spheres, g: Granular, G: float = G_SI) -> dict:
    """The stiffness/time-step pair for spheres ``s``: design speed [m/s], E [Pa], rolling
    stiffness [N/m] (the normal stiffness dF/dd at the design overlap of the median sphere), the
    contact time [s] of the smallest spheres, the granular time step [s] and, with cohesion, the
    viscoelastic damping [1/(m s)] that gives the restitution for median spheres at the design speed."""
    rho = float(np.median(s.m / (4.0 / 3.0 * np.pi * s.r**3)))
    v = float(g.impact_speed) if g.impact_speed is not None else escape_speed(s, G)
    E = float(g.youngs_modulus) if g.youngs_modulus is not None else reduced_youngs_modulus(
        rho, v, g.max_overlap, g.poisson_ratio)
    e_star = E / (2.0 * (1.0 - g.poisson_ratio**2))
    r_med = float(np.median(s.r))
    d_med = max_overlap(r_med, rho, v, E, g.poisson_ratio)
    k_roll = 2.0 * e_star * math.sqrt(0.5 * r_med * d_med)
    t_c = contact_time(float(s.r.min()), rho, v, E, g.poisson_ratio)
    eta = viscoelastic_coefficient(g.restitution, r_med, rho, v, E, g.poisson_ratio) if g.cohesion > 0 else None
    return dict(speed=v, density=rho, youngs_modulus=E, rolling_stiffness=k_roll, contact_time=t_c,
                dt=t_c / float(g.steps_per_contact), overlap_design=d_med / r_med, viscoelastic=eta)


@dataclasses.dataclass
class _GranularRun:
    """One granular run: what the chunk loop reads (SI units, times in s) and what it changes
    (what a checkpoint holds)."""

    lmp: object
    comm: object
    G: float
    gravity: str | None
    dt: float | None
    dt_max: float
    step_scale: float
    chunk: int
    skin: float | None
    escape_energy: str
    escape_early: bool
    r_esc: float
    r_early: float
    t_end: float
    des: dict  # design(): E, time step, ...
    g: Granular
    merging: bool  # fix rotsph/merge is on
    callback: object
    mass_initial: float
    checkpoint: str | None = None
    checkpoint_every: float = 600.0
    fp: str = ""  # fingerprint of the hand-off spheres
    history_path: str | None = None
    escaped: Escaped = dataclasses.field(default_factory=Escaped)
    history: list = dataclasses.field(default_factory=list)
    t: float = 0.0
    steps: int = 0
    chunks: int = 0
    wall: float = 0.0
    e_initial: float | None = None  # energy before the first chunk [J]
    a_max: float = 0.0  # the largest acceleration at the end of the last chunk [m/s^2]
    merges_before: float = 0.0  # mergers of the runs before a resume
    setup: bool = True  # the next run needs LAMMPS's set-up (pre yes)
    last_ncmd: list | None = None  # the neighbour commands of the last run
    last_skin: float | None = None
    t_ck: float = 0.0  # wall clock of the last checkpoint


def run_granular(spheres: Spheres, t_end: float, *, granular: Granular | None = None, G: float = G_SI,
                 gravity: str | None = "tree", theta: float = 0.5, order: int = 2, separate_overlaps: bool = True,
                 dt: float | None = None, dt_max: float = 10.0, step_scale: float = 1.0, chunk: int = 2000,
                 escape_radius: float | None = None, escape_energy: str = "inside", escape_early: bool = True,
                 skin: float | None = None, checkpoint: str | None = None, checkpoint_every: float = 600.0,
                 resume: bool = True, result: str | None = None, history: str | None = None,
                 progress: bool = False, workdir: str | None = None, screen: bool = False, log: str | None = None,
                 lmp=None, callback=None, merge: dict | None = None) -> ReaccumulationResult:
    """Soft-sphere reaccumulation of ``spheres`` from t = 0 to ``t_end`` [s]; see the module docstring.

    granular: contact settings (:class:`pyrotsph.scene.Granular`, default basalt boulders).
    gravity: "tree" (``theta``, multipole ``order``), "direct" or None. separate_overlaps: apply
    :func:`separate` first (the hand-off). dt [s]: fixed step; default :func:`contact_step` (the
    stiffest active or imminent contact's time / ``steps_per_contact``, and the free flight of the
    fastest sphere against the skin; at most ``dt_max``), times ``step_scale`` (0.5: the step
    halved), chosen before every chunk of at most ``chunk`` steps. Escapes as in
    :func:`pyrotsph.phases.nbody.run_reaccumulation` (between chunks, :func:`find_escapers`;
    escape_early: also the unbound spheres beyond 2 r90 that recede from the centre of mass and
    from the largest sphere). Returns a :class:`pyrotsph.phases.nbody.ReaccumulationResult` whose
    ``counters`` hold the design (E, contact time, ...) and ``history`` per chunk also the step's
    parts, the total energy (kinetic + gravity, J), the largest overlap / radius, the largest
    aggregate's mass and spheres (contact graph), the bound mass and the number of aggregates.

    checkpoint: path (.npz) of a checkpoint written at the first restart point (every RESTART_EVERY
    chunks) after ``checkpoint_every`` wall seconds (with
    the LAMMPS restart file ``<checkpoint>.<step>.restart`` beside it, which holds the contact
    histories); a run that finds a valid one for the same spheres continues from it to the same
    answer (``resume=False`` ignores it). result: path where the final state is written
    (:func:`pyrotsph.phases.nbody.save_result`). history: path of a CSV file of the history
    (rewritten at every checkpoint and at the end). progress: a tqdm bar on rank 0.

    merge: with ``granular.merge``, the tests of fix rotsph/merge: ``f_v``, ``f_w`` and the
    ``overlap`` mode of overlapping pairs that are not contacts (a merger's new overlaps), defaults
    those of :class:`pyrotsph.scene.Reaccumulation` (4, 1, pass). Absorbed spheres are deleted
    between chunks; ``counters["merges"]`` counts the mergers. (The fix's memory of the contacts
    it has judged is not in the restart file: a resumed merging run judges them again.)
    """
    g = _check(spheres, t_end, granular, gravity, dt, chunk, dt_max, step_scale, checkpoint_every)
    mk = _merge_settings(merge) if g.merge else None
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    s0 = separate(spheres) if separate_overlaps else spheres
    des = design(s0, g, G)
    fp = _fingerprint(spheres)
    ck = _load_checkpoint(checkpoint, fp) if (checkpoint and resume and comm.rank == 0) else None
    ck = comm.bcast(ck, root=0)  # rank 0's reading decides for all
    lmp, own, workdir, tmpdir = lammps_and_workdir(lmp, workdir, "pyrotsph_gr_", screen=screen, log=log)
    datafile = os.path.join(workdir, "granular_start.data")
    if ck is None:
        if comm.rank == 0:
            os.makedirs(workdir, exist_ok=True)
            write_nbody_data(datafile, s0)
        comm.Barrier()
    r90 = _mass_radius_90(s0)
    _set_up(lmp, datafile if ck is None else ck[0]["restart"], g, des, mk, G=G, gravity=gravity, theta=theta,
            order=order, restart=ck is not None)
    run = _GranularRun(lmp=lmp, comm=comm, G=G, gravity=gravity, dt=dt, dt_max=float(dt_max),
                       step_scale=float(step_scale), chunk=chunk, skin=skin, escape_energy=escape_energy,
                       escape_early=bool(escape_early),
                       r_esc=float(escape_radius) if escape_radius is not None else 5.0 * r90, r_early=2.0 * r90,
                       t_end=float(t_end), des=des, g=g, merging=mk is not None, callback=callback,
                       mass_initial=float(s0.m.sum()), checkpoint=checkpoint,
                       checkpoint_every=float(checkpoint_every), fp=fp, history_path=history)
    if ck is None:
        _remove_escapers(run, _gather_spheres(lmp), early=False)
    else:
        _resume(run, ck, checkpoint)
    _log_plan(run)
    final = _chunks(run, progress)
    return _finish(run, final, own=own, tmpdir=tmpdir, datafile=datafile, result=result)


def _check(spheres, t_end, granular, gravity, dt, chunk, dt_max, step_scale, checkpoint_every) -> Granular:
    """The validated contact settings; ValueError for a bad argument."""
    g = Granular() if granular is None else granular
    if isinstance(g, dict):
        g = Granular(**g)
    g.validate()
    if not isinstance(spheres, Spheres) or len(spheres) == 0:
        raise ValueError("spheres: expected a non-empty pyrotsph.phases.handoff.Spheres")
    if not (math.isfinite(float(t_end)) and float(t_end) > 0):
        raise ValueError(f"t_end: must be a time > 0 s, got {t_end!r}")
    if gravity not in ("tree", "direct", None):
        raise ValueError(f"gravity: 'tree', 'direct' or None, got {gravity!r}")
    if dt is not None and not (float(dt) > 0):
        raise ValueError(f"dt: must be > 0 s, got {dt!r}")
    if not (float(dt_max) > 0):
        raise ValueError(f"dt_max: must be > 0 s, got {dt_max!r}")
    if not (0 < float(step_scale) <= 1):
        raise ValueError(f"step_scale: must be in (0, 1], got {step_scale!r}")
    if int(chunk) < 1:
        raise ValueError(f"chunk: must be >= 1 step, got {chunk!r}")
    if not (float(checkpoint_every) >= 0):
        raise ValueError(f"checkpoint_every: must be >= 0 s, got {checkpoint_every!r}")
    return g


def _merge_settings(merge: dict | None) -> dict:
    """f_v, f_w and overlap of fix rotsph/merge: those of ``merge`` over Reaccumulation's defaults."""
    re = Reaccumulation()
    mk = {"f_v": re.merge_speed_factor, "f_w": re.merge_spin_factor, "overlap": re.overlap}
    for k, v in (merge or {}).items():
        if k not in mk:
            raise ValueError(f"merge.{k}: unknown (known: f_v, f_w, overlap)")
        mk[k] = v
    Reaccumulation(merge_speed_factor=mk["f_v"], merge_spin_factor=mk["f_w"], overlap=mk["overlap"]).validate("merge")
    return mk


def _set_up(lmp, datafile: str, g: Granular, des: dict, mk: dict | None, *, G, gravity, theta, order,
            restart: bool = False):
    """Read the spheres (a data file, or with ``restart`` a LAMMPS restart file with the contact
    histories) and set up contacts, gravity, integration and (mk) merging."""
    # brick decomposition, not balanced: with newton on (commands.granular_setup) comm_style tiled
    # cannot reverse-communicate the contact history, and shifting the brick cuts between chunks
    # (balance shift) moved 2-rank runs away from 1 rank by 3e-5 in velocity (4e-12 without)
    setup = commands.granular_restart(datafile) if restart else commands.granular_setup(datafile)
    cmds = setup + ["variable gr_esc atom i_nb_escape>0"]
    cmds += commands.granular_pair(youngs_modulus=des["youngs_modulus"], poisson_ratio=g.poisson_ratio,
                                   restitution=g.restitution, friction=g.friction,
                                   rolling_stiffness=des["rolling_stiffness"], rolling_friction=g.rolling_friction,
                                   twisting=g.twisting, cohesion=g.cohesion, viscoelastic=des["viscoelastic"])
    cmds += commands.granular_dynamics(G=G, gravity=gravity, theta=theta, order=order, reuse=g.gravity_reuse)
    if mk is not None:
        cmds += commands.granular_merge(G=G, f_v=mk["f_v"], f_w=mk["f_w"], overlap=mk["overlap"])
        cmds += ["variable gr_ndead equal count(gr_dead)"]
    cmds += ["thermo_style custom step atoms", "thermo 0"]
    for c in cmds:
        lmp.command(c)


def _energy(run: _GranularRun, cur: Spheres) -> float:
    """Kinetic plus gravitational energy [J] (the gravity fix's energy of the last force evaluation)."""
    u = float(run.lmp.extract_fix("gr_grav", 0, 0)) if run.gravity is not None else 0.0
    return kinetic_energy(cur) + u


def _remove_escapers(run: _GranularRun, cur: Spheres, *, early: bool) -> Spheres:
    """Record and delete the escaping spheres of ``cur`` (early: also the receding unbound ones
    beyond 2 r90, as in the hard-sphere phase); returns the spheres left."""
    out = find_escapers(cur, run.r_esc, run.G, run.escape_energy)
    if early and len(cur) > 1:
        out |= _receding_escapers(cur, run.r_early, run.G)
    if out.any():
        run.escaped.add(cur.take(out), run.t)
        _delete(run.lmp, set(cur.id[out].tolist()))
        cur = cur.take(~out)
    return cur


def bodies(s: Spheres, tol: float = 0.01) -> tuple[np.ndarray, int]:
    """Labels of the connected sets of the contact graph |x_i - x_j| <= (1 + tol) (r_i + r_j) (the
    aggregates of :mod:`pyrotsph.family.aggregates`) and their number."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    i, j, d = _pairs_near(s, 2.0 * tol * float(s.r.max()) if len(s) else 0.0)
    if len(i):
        keep = np.linalg.norm(s.x[j] - s.x[i], axis=1) <= (1.0 + tol) * (s.r[i] + s.r[j])
        i, j = i[keep], j[keep]
    n = len(s)
    graph = coo_matrix((np.ones(len(i)), (i, j)), shape=(n, n))
    k, labels = connected_components(graph, directed=False)
    return labels, int(k)


def _body_stats(run: _GranularRun, cur: Spheres) -> dict:
    """The largest aggregate's mass and spheres, the number of aggregates and the bound mass
    (the spheres that :func:`find_escapers` does not call unbound at any distance)."""
    if len(cur) == 0:
        return dict(lr_mass=0.0, lr_spheres=0, aggregates=0, bound_mass=0.0)
    labels, k = bodies(cur)
    mass = np.bincount(labels, weights=cur.m, minlength=k)
    big = int(np.argmax(mass))
    unbound = find_escapers(cur, 0.0, run.G, "inside") if len(cur) > 1 else np.zeros(1, bool)
    return dict(lr_mass=float(mass[big]), lr_spheres=int(np.count_nonzero(labels == big)), aggregates=k,
                bound_mass=float(cur.m[~unbound].sum()))


def _chunk_size(run: _GranularRun, cur: Spheres) -> tuple[float, int, dict]:
    """(time step [s], steps, the step's parts) of the next chunk, which ends at t_end at the latest."""
    g = run.g
    rule = contact_step(cur, run.des["youngs_modulus"], g.poisson_ratio, g.steps_per_contact, a_max=run.a_max,
                        dt_max=run.dt_max, skin=run.skin)
    if run.skin is None:  # keep the last skin while it is 1-4 times the rule's (fewer set-ups, below)
        want = rule["skin"]
        skin = run.last_skin if (run.last_skin and want <= run.last_skin <= 4.0 * want) else _round_up(want, 2)
        flight = skin / (2.0 * rule["v_hi"]) if rule["v_hi"] > 0 else math.inf
        rule = dict(rule, skin=skin, dt_flight=flight, dt=float(min(rule["dt_contact"], flight, run.dt_max)))
    # the rule's step and horizon rounded down to 1/16 and 1/4 of an octave: they follow the state,
    # and runs on 1 and 2 ranks, whose states differ by round-off, must take the same steps
    step = float(run.dt) if run.dt is not None else run.step_scale * _round_down(rule["dt"], 16)
    # the rule's candidate contacts hold for its horizon (a fixed dt: chunks of ``chunk`` steps)
    horizon = _round_down(rule["horizon"], 4) if run.dt is None else math.inf
    n_max = int(max(1, min(float(run.chunk), horizon / step * (1 + 1e-12))))
    left = run.t_end - run.t
    n = max(int(min(n_max, math.ceil(left / step - 1e-9))), 1)
    if n * step > left:
        step = left / n
    return step, n, rule


def _round_up(x: float, per_octave: int) -> float:
    """x rounded up to the grid 2^(k / per_octave)."""
    return 2.0 ** (math.ceil(per_octave * math.log2(x)) / per_octave) if (math.isfinite(x) and x > 0) else x


def _round_down(x: float, per_octave: int) -> float:
    """x rounded down to the grid 2^(k / per_octave) (inf and 0 kept)."""
    if not (math.isfinite(x) and x > 0):
        return x
    return 2.0 ** (math.floor(per_octave * math.log2(x)) / per_octave)


def _chunks(run: _GranularRun, progress: bool) -> Spheres:
    """Chunks until t_end (or one sphere left); returns the spheres left."""
    bar = _bar(run, progress)
    run.t_ck = _time.perf_counter()
    tol = 1e-12 * run.t_end
    while True:
        cur = _gather_spheres(run.lmp)
        if run.t >= run.t_end - tol or len(cur) < 1:
            break
        _chunk(run, cur, bar)
    bar.close()
    return cur


def _bar(run: _GranularRun, enabled: bool):
    """A tqdm bar in simulated seconds on rank 0; its ETA (postfix) is from the recent chunks'
    simulated time per wall second (the step changes during the phase, so the mean rate since the
    start would mislead)."""
    from ..engine.sph_run import _progress

    bar = _progress(run.t_end, "granular", enabled)
    if hasattr(bar, "bar_format"):
        bar.bar_format = "{l_bar}{bar}| {n:.4g}/{total:.4g} s [{elapsed}{postfix}]"
    bar.update(run.t)
    return bar


def eta(history: list, t_end: float, recent: int = 5) -> float:
    """Wall seconds left at the rate of the last ``recent`` chunks (simulated s per wall s)."""
    last = history[-recent:]
    sim = sum(h["dt"] * h["steps"] for h in last)
    wall = sum(h["wall"] for h in last)
    if not last or sim <= 0:
        return float("nan")
    return (t_end - last[-1]["t"]) * wall / sim


def _chunk(run: _GranularRun, cur: Spheres, bar):
    """One chunk: step and length, neighbours, the run; then the absorbed and escaping spheres
    leave and the chunk is recorded (history, progress, callback, checkpoint)."""
    lmp = run.lmp
    if run.e_initial is None:  # the energy and the forces at the start (run 0 evaluates them)
        for c in _neighbour_commands(cur, SKIN_MIN * float(np.median(cur.r))):
            lmp.command(c)
        lmp.command("run 0 post no")
        run.e_initial = _energy(run, cur)
        run.a_max = _a_max(lmp)
    step, n, rule = _chunk_size(run, cur)
    ncmd = _neighbour_commands(cur, rule["skin"])
    if ncmd != run.last_ncmd:
        for c in ncmd:
            lmp.command(c)
        run.last_ncmd, run.setup = ncmd, True
    run.last_skin = rule["skin"]
    lmp.command(f"timestep {num(step, 'dt')}")
    s_before = int(lmp.get_thermo("step"))
    n_start = len(cur)
    t0 = _time.perf_counter()
    # "pre no" unless atoms left or the neighbour settings changed: a run's set-up recomputes the
    # forces with the full-step velocities (damping, friction: the chunk boundary would show, 2e-2 m
    # in 60 chunks of a 120-sphere collapse) and on 2 ranks moves contacts across the ranks' border
    # away from 1 rank's (docs/granular.md, "Chunks, ranks and restarts"); the step itself may change
    lmp.command(f"run {integer(n, 'steps')}" + ("" if run.setup else " pre no"))
    run.setup = False
    done = int(lmp.get_thermo("step")) - s_before
    run.t += done * step
    run.steps += done
    run.chunks += 1
    if run.merging and lmp.extract_variable("gr_ndead") > 0:  # absorbed spheres leave between runs
        lmp.command("delete_atoms group gr_dead compress no")
        run.setup = True
    cur = _gather_spheres(lmp)
    en = _energy(run, cur)
    run.a_max = _a_max(lmp)
    n_before = len(cur)
    cur = _remove_escapers(run, cur, early=run.escape_early)
    run.setup |= len(cur) != n_before
    ov = overlaps(cur)
    merges = _merges(run)
    w_run = _time.perf_counter() - t0
    run.wall += w_run
    h = dict(t=run.t, dt=step, steps=done, n_start=n_start, n=len(cur), wall=w_run, energy=en,
             dt_contact=rule["dt_contact"], dt_flight=rule["dt_flight"], skin=rule["skin"],
             max_overlap=float(ov.max()) if len(ov) else 0.0, contacts=int(len(ov)),
             largest_mass=float(cur.m.max()) if len(cur) else 0.0, escaped=len(run.escaped), merges=merges)
    h.update(_body_stats(run, cur))
    run.history.append(h)
    left = eta(run.history, run.t_end)
    bar.update(done * step)
    bar.set_postfix(spheres=len(cur), merged=int(merges), escaped=len(run.escaped), dt=f"{step:.3g}",
                    eta=_hms(left))
    if run.callback is not None:
        run.callback(run.history[-1], lmp)
    if run.chunks % RESTART_EVERY == 0:  # a restart point: the next run sets up, as a resumed one
        run.setup = True
        if run.checkpoint and _time.perf_counter() - run.t_ck >= run.checkpoint_every:
            _write_checkpoint(run, cur)


def _a_max(lmp) -> float:
    """The largest |f| / m of the spheres [m/s^2] (all ranks)."""
    from mpi4py import MPI

    nlocal = lmp.extract_global("nlocal")
    f = lmp.numpy.extract_atom("f")[:nlocal]
    m = lmp.numpy.extract_atom("rmass")[:nlocal]
    a = float(np.max(np.linalg.norm(f, axis=1) / m)) if nlocal else 0.0
    return float(MPI.COMM_WORLD.allreduce(a, op=MPI.MAX))


def _hms(s: float) -> str:
    if not math.isfinite(s):
        return "?"
    s = int(round(s))
    return f"{s // 3600}:{s // 60 % 60:02d}:{s % 60:02d}"


def _merges(run: _GranularRun) -> float:
    return (float(run.lmp.extract_fix("gr_merge", 0, 1, 0)) if run.merging else 0.0) + run.merges_before


# ---------------------------------------------------------------------------------------------
# checkpoints: <checkpoint>.npz (rank 0, nbody's format) + the LAMMPS restart file it names
CHECKPOINT_KIND = "pyrotsph granular checkpoint"
#: every this many chunks a restart point: the next run sets up (pre yes) whether or not a
#: checkpoint is written there, as a run resumed from one must (read_restart), so a resumed run
#: continues bit for bit and the answer does not depend on when the wall clock let checkpoints be written
RESTART_EVERY = 5


def _write_checkpoint(run: _GranularRun, cur: Spheres):
    """The LAMMPS restart file of this step (every rank takes part), then rank 0 writes the .npz
    that names it (atomically) and removes the older restart files; a kill between the two leaves
    the last complete pair."""
    import glob

    lmp = run.lmp
    step = int(lmp.get_thermo("step"))
    rst = f"{run.checkpoint}.{step}.restart"
    lmp.command(f"write_restart {path_arg(rst, 'checkpoint')}")
    if run.comm.rank == 0:
        meta = dict(kind=CHECKPOINT_KIND, version=CHECKPOINT_VERSION, fingerprint=run.fp, t=run.t, steps=run.steps,
                    chunks=run.chunks, wall=run.wall, mass_initial=run.mass_initial, history=run.history,
                    e_initial=run.e_initial, a_max=run.a_max, merges=_merges(run), last_skin=run.last_skin, lammps_step=step, t_end=run.t_end,
                    restart=os.path.basename(rst))
        _write_npz(run.checkpoint, meta, _arrays(cur, run.escaped))
        for old in glob.glob(glob.escape(run.checkpoint) + ".*.restart"):
            if old != rst:
                os.remove(old)
        _write_history(run)
    run.comm.Barrier()
    run.t_ck = _time.perf_counter()


def _load_checkpoint(path: str, fingerprint: str):
    """(meta with the restart file's full path, spheres, escaped) or None with a log line saying
    why (missing, damaged, another run's, its restart file gone): nbody's reader."""
    def restart_file(p, meta):
        meta["restart"] = os.path.join(os.path.dirname(os.path.abspath(p)), str(meta["restart"]))
        if not os.path.exists(meta["restart"]):
            raise ValueError(f"its restart file {meta['restart']} is missing")

    return _read_checkpoint(path, fingerprint, kind=CHECKPOINT_KIND, label="granular",
                            required=("t", "steps", "chunks", "wall", "mass_initial", "history", "restart",
                                      "lammps_step"), check=restart_file)


def _resume(run: _GranularRun, ck, path: str):
    """The loop state of a checkpoint (LAMMPS's own state came from its restart file)."""
    from ..engine.sph_run import _log

    meta, _, escaped = ck
    run.escaped, run.history = escaped, list(meta["history"])
    run.t, run.steps, run.chunks, run.wall = float(meta["t"]), int(meta["steps"]), int(meta["chunks"]), float(meta["wall"])
    run.e_initial, run.merges_before = meta.get("e_initial"), float(meta.get("merges", 0.0))
    run.a_max = float(meta.get("a_max", 0.0))
    run.last_skin = meta.get("last_skin")
    _log(f"granular phase resumed from {path} at t = {run.t:.6g} s ({run.steps} steps)")


def _write_history(run: _GranularRun):
    """Rank 0 rewrites the history CSV (one row per chunk)."""
    if not run.history_path or run.comm.rank != 0:
        return
    cols = ["t", "dt", "steps", "n", "escaped", "merges", "lr_mass", "lr_spheres", "bound_mass", "aggregates",
            "contacts", "max_overlap", "energy", "dt_contact", "dt_flight", "wall"]
    d = os.path.dirname(os.path.abspath(run.history_path))
    os.makedirs(d, exist_ok=True)
    tmp = f"{run.history_path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        f.write(",".join(cols) + "\n")
        for h in run.history:
            f.write(",".join(repr(float(h.get(c, float("nan")))) for c in cols) + "\n")
    os.replace(tmp, run.history_path)


def _log_plan(run: _GranularRun):
    from ..engine.sph_run import _log

    d = run.des
    _log(f"granular phase: until t = {run.t_end:.6g} s ({run.t_end / 86400:.3g} days); E = {d['youngs_modulus']:.3g} Pa "
         f"(design speed {d['speed']:.3g} m/s, overlap {100 * d['overlap_design']:.2g} %), "
         + (f"dt = {run.dt:g} s" if run.dt is not None else
            f"dt = stiffest contact's t_c / {run.g.steps_per_contact:g} and skin / (2 v_max), <= {run.dt_max:g} s"
            + (f", x {run.step_scale:g}" if run.step_scale != 1 else "")))


def _finish(run: _GranularRun, final: Spheres, *, own, tmpdir, datafile, result) -> ReaccumulationResult:
    """Close LAMMPS (if ours), tidy up, log the end, write ``result`` and the history (rank 0)."""
    from ..engine.sph_run import _log

    merges = _merges(run)
    if own:
        run.lmp.close()
    _remove_workdir(run.comm, tmpdir, datafile)
    res = ReaccumulationResult(spheres=final, escaped=run.escaped, counters=_result_counters(run, final, merges),
                               t=run.t, steps=run.steps, chunks=run.chunks, wall=run.wall,
                               mass_initial=run.mass_initial, history=run.history, end_reason="end time")
    last = run.history[-1] if run.history else _body_stats(run, final)
    mean_dt = run.t / run.steps if run.steps else float("nan")
    _log(f"granular phase ended: t = {run.t:.6g} s, {run.steps} steps (mean dt {mean_dt:.3g} s), {run.wall:.4g} s wall; "
         f"{len(final)} spheres left, {len(run.escaped)} escaped, {int(merges)} merges; largest aggregate "
         f"{last['lr_mass'] / run.mass_initial:.4g} M ({last['lr_spheres']} spheres), {last['aggregates']} aggregates, "
         f"bound {last['bound_mass'] / run.mass_initial:.4g} M; mass budget {res.mass_budget_error:.1e}")
    if run.comm.rank == 0 and result:
        save_result(result, res)
    _write_history(run)
    run.comm.Barrier()
    return res


def _result_counters(run: _GranularRun, final: Spheres, merges: float) -> dict:
    """The result's counters: the design, contacts and the largest overlap, energy, mergers."""
    des, e_initial = run.des, run.e_initial
    return dict(contacts=float(len(overlaps(final))), youngs_modulus=des["youngs_modulus"],
                design_speed=des["speed"], contact_time=des["contact_time"], dt_contact=des["dt"],
                overlap_design=des["overlap_design"], rolling_stiffness=des["rolling_stiffness"],
                max_overlap=max((h["max_overlap"] for h in run.history), default=0.0),
                energy_initial=e_initial if e_initial is not None else float('nan'), merges=merges,
                viscoelastic=des["viscoelastic"] if des["viscoelastic"] is not None else 0.0)
