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
E* = (5 sqrt(2) pi / 8) rho v^2 / eps^(5/2), E = 2 (1 - nu^2) E*; the time step is the Hertz
contact time of the smallest spheres divided by ``steps_per_contact`` (and never longer than
the hard-sphere mode's step).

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
from ..engine.lmp import integer, num
from .nbody import (G_SI, Escaped, ReaccumulationResult, _gather_spheres, _mass_radius_90, _remove_workdir,
                    find_escapers, lammps_and_workdir, time_step)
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


def _neighbours(lmp, cur: Spheres, step: float, skin):
    """Skin (4 v_max dt, at least 5 % of the median radius), bins as wide as the reach (at most
    200^3; nsq for few spheres or a flat set) and the time step."""
    vmax = float(np.max(np.linalg.norm(cur.v - cur.momentum / cur.mass, axis=1)))
    sk = float(skin) if skin is not None else max(4.0 * vmax * step, 0.05 * float(np.median(cur.r)))
    reach = 2.0 * float(cur.r.max()) + sk
    ext = np.ptp(cur.x, axis=0)
    if len(cur) <= 256 or float(ext.min()) < reach / 50.0:
        lmp.command(f"neighbor {num(sk, 'skin')} nsq")
    else:
        lmp.command(f"neighbor {num(sk, 'skin')} bin")
        lmp.command(f"neigh_modify binsize {num(max(reach, float(ext.max()) / 200.0), 'binsize')}")
    lmp.command(f"timestep {num(step, 'dt')}")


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
    """One granular run: what the chunk loop reads (SI units, times in s) and what it changes."""

    lmp: object
    G: float
    gravity: str | None
    dt: float | None
    chunk: int
    skin: float | None
    escape_energy: str
    r_esc: float
    des: dict  # design(): E, time step, ...
    merging: bool  # fix rotsph/merge is on
    callback: object
    mass_initial: float
    escaped: Escaped = dataclasses.field(default_factory=Escaped)
    history: list = dataclasses.field(default_factory=list)
    t: float = 0.0
    steps: int = 0
    chunks: int = 0
    wall: float = 0.0
    e_initial: float | None = None  # energy before the first chunk [J]


def run_granular(spheres: Spheres, t_end: float, *, granular: Granular | None = None, G: float = G_SI,
                 gravity: str | None = "tree", theta: float = 0.5, order: int = 2, separate_overlaps: bool = True,
                 dt: float | None = None, chunk: int = 2000, escape_radius: float | None = None,
                 escape_energy: str = "inside", skin: float | None = None,
                 workdir: str | None = None, screen: bool = False, log: str | None = None, lmp=None,
                 callback=None, merge: dict | None = None) -> ReaccumulationResult:
    """Soft-sphere reaccumulation of ``spheres`` from t = 0 to ``t_end`` [s]; see the module docstring.

    granular: contact settings (:class:`pyrotsph.scene.Granular`, default basalt boulders).
    gravity: "tree" (``theta``, multipole ``order``), "direct" or None. separate_overlaps: apply
    :func:`separate` first (the hand-off). dt [s]: fixed step (default from :func:`design`, capped
    by the hard-sphere step of :func:`pyrotsph.phases.nbody.time_step`, chosen before every chunk of at
    most ``chunk`` steps). Escapes as in :func:`pyrotsph.phases.nbody.run_reaccumulation` (between
    chunks, :func:`pyrotsph.phases.nbody.find_escapers`). Returns a
    :class:`pyrotsph.phases.nbody.ReaccumulationResult` whose ``counters`` hold the design (E, contact
    time, ...) and ``history`` per chunk also the total energy (kinetic + gravity, J) and the
    largest overlap / radius at the chunk's end.

    merge: with ``granular.merge``, the tests of fix rotsph/merge: ``f_v``, ``f_w`` and the
    ``overlap`` mode of overlapping pairs that are not contacts (a merger's new overlaps), defaults
    those of :class:`pyrotsph.scene.Reaccumulation` (4, 1, pass). Absorbed spheres are deleted
    between chunks; ``counters["merges"]`` counts the mergers.
    """
    g = _check(spheres, t_end, granular, gravity, dt, chunk)
    mk = _merge_settings(merge) if g.merge else None
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    s0 = separate(spheres) if separate_overlaps else spheres
    des = design(s0, g, G)
    lmp, own, workdir, tmpdir = lammps_and_workdir(lmp, workdir, "pyrotsph_gr_", screen=screen, log=log)
    datafile = os.path.join(workdir, "granular_start.data")
    if comm.rank == 0:
        os.makedirs(workdir, exist_ok=True)
        write_nbody_data(datafile, s0)
    comm.Barrier()
    r90 = _mass_radius_90(s0)
    _set_up(lmp, datafile, g, des, mk, G=G, gravity=gravity, theta=theta, order=order)
    run = _GranularRun(lmp=lmp, G=G, gravity=gravity, dt=dt, chunk=chunk, skin=skin, escape_energy=escape_energy,
                       r_esc=float(escape_radius) if escape_radius is not None else 5.0 * r90, des=des,
                       merging=mk is not None, callback=callback, mass_initial=float(_gather_spheres(lmp).m.sum()))
    _remove_escapers(run, _gather_spheres(lmp))
    tol = 1e-12 * float(t_end)
    while run.t < float(t_end) - tol:
        cur = _gather_spheres(lmp)
        if len(cur) < 1:
            break
        _chunk(run, cur, float(t_end))
    final = _gather_spheres(lmp)
    merges = float(lmp.extract_fix("gr_merge", 0, 1, 0)) if mk is not None else 0.0
    if own:
        lmp.close()
    _remove_workdir(comm, tmpdir, datafile)
    return ReaccumulationResult(spheres=final, escaped=run.escaped, counters=_result_counters(run, final, merges),
                                t=run.t, steps=run.steps, chunks=run.chunks, wall=run.wall,
                                mass_initial=run.mass_initial, history=run.history)


def _check(spheres, t_end, granular, gravity, dt, chunk) -> Granular:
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
    if int(chunk) < 1:
        raise ValueError(f"chunk: must be >= 1 step, got {chunk!r}")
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


def _set_up(lmp, datafile: str, g: Granular, des: dict, mk: dict | None, *, G, gravity, theta, order):
    """Read the spheres and set up contacts, gravity, integration and (mk) merging."""
    # brick decomposition, not balanced: with newton on (commands.granular_setup) comm_style tiled
    # cannot reverse-communicate the contact history, and shifting the brick cuts between chunks
    # (balance shift) moved 2-rank runs away from 1 rank by 3e-5 in velocity (4e-12 without)
    cmds = commands.granular_setup(datafile) + ["variable gr_esc atom i_nb_escape>0"]
    cmds += commands.granular_pair(youngs_modulus=des["youngs_modulus"], poisson_ratio=g.poisson_ratio,
                                   restitution=g.restitution, friction=g.friction,
                                   rolling_stiffness=des["rolling_stiffness"], rolling_friction=g.rolling_friction,
                                   twisting=g.twisting, cohesion=g.cohesion, viscoelastic=des["viscoelastic"])
    cmds += commands.granular_dynamics(G=G, gravity=gravity, theta=theta, order=order)
    if mk is not None:
        cmds += commands.granular_merge(G=G, f_v=mk["f_v"], f_w=mk["f_w"], overlap=mk["overlap"])
    cmds += ["thermo_style custom step atoms", "thermo 0"]
    for c in cmds:
        lmp.command(c)


def _energy(run: _GranularRun, cur: Spheres) -> float:
    """Kinetic plus gravitational energy [J] (the gravity fix's energy of the last force evaluation)."""
    u = float(run.lmp.extract_fix("gr_grav", 0, 0)) if run.gravity is not None else 0.0
    return kinetic_energy(cur) + u


def _remove_escapers(run: _GranularRun, cur: Spheres) -> Spheres:
    """Record and delete the escaping spheres of ``cur``; returns the spheres left."""
    out = find_escapers(cur, run.r_esc, run.G, run.escape_energy)
    if out.any():
        run.escaped.add(cur.take(out), run.t)
        _delete(run.lmp, set(cur.id[out].tolist()))
        cur = cur.take(~out)
    return cur


def _chunk_size(run: _GranularRun, cur: Spheres, t_end: float) -> tuple[float, int]:
    """(time step [s], steps) of the next chunk, which ends at t_end at the latest."""
    des = run.des
    if run.dt is not None:
        step = float(run.dt)
    else:  # never longer than the hard-sphere step
        step = min(des["dt"], time_step(cur, run.G, 0.05) if len(cur) > 1 else des["dt"])
    left = t_end - run.t
    n = max(int(min(int(run.chunk), math.ceil(left / step - 1e-9))), 1)
    if n * step > left:
        step = left / n
    return step, n


def _chunk(run: _GranularRun, cur: Spheres, t_end: float):
    """One chunk: step and length, neighbours, the run; then the absorbed and escaping spheres
    leave and the chunk is recorded."""
    lmp = run.lmp
    step, n = _chunk_size(run, cur, t_end)
    _neighbours(lmp, cur, step, run.skin)
    if run.e_initial is None:  # the energy at the start (run 0 evaluates the gravity)
        lmp.command("run 0 post no")
        run.e_initial = _energy(run, cur)
    s_before = int(lmp.get_thermo("step"))
    n_start = len(cur)
    t0 = _time.perf_counter()
    lmp.command(f"run {integer(n, 'steps')}")
    w_run = _time.perf_counter() - t0
    run.wall += w_run
    done = int(lmp.get_thermo("step")) - s_before
    run.t += done * step
    run.steps += done
    run.chunks += 1
    if run.merging:  # absorbed spheres (group gr_dead) leave between runs
        lmp.command("delete_atoms group gr_dead compress no")
    cur = _gather_spheres(lmp)
    en = _energy(run, cur)
    cur = _remove_escapers(run, cur)
    ov = overlaps(cur)
    run.history.append(dict(t=run.t, dt=step, steps=done, n_start=n_start, n=len(cur), wall=w_run, energy=en,
                            max_overlap=float(ov.max()) if len(ov) else 0.0, contacts=int(len(ov)),
                            largest_mass=float(cur.m.max()) if len(cur) else 0.0, escaped=len(run.escaped)))
    if run.callback is not None:
        run.callback(run.history[-1], lmp)


def _result_counters(run: _GranularRun, final: Spheres, merges: float) -> dict:
    """The result's counters: the design, contacts and the largest overlap, energy, mergers."""
    des, e_initial = run.des, run.e_initial
    return dict(contacts=float(len(overlaps(final))), youngs_modulus=des["youngs_modulus"],
                design_speed=des["speed"], contact_time=des["contact_time"], dt_contact=des["dt"],
                overlap_design=des["overlap_design"], rolling_stiffness=des["rolling_stiffness"],
                max_overlap=max((h["max_overlap"] for h in run.history), default=0.0),
                energy_initial=e_initial if e_initial is not None else float('nan'), merges=merges,
                viscoelastic=des["viscoelastic"] if des["viscoelastic"] is not None else 0.0)
