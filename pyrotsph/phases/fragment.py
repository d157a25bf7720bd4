"""The fragmentation phase: the impactor placed by the method's geometry (section 3.1) and the
SPH run from the impact to the hand-off. Runs SPMD under MPI: every rank executes the same
code, rank 0 writes.

    from pyrotsph.phases.fragment import run_fragmentation
    result = run_fragmentation(load_scene("inputs/default.toml"))
"""
from __future__ import annotations

import dataclasses
import json
import math
import os
import time

import numpy as np

from .. import physics
from ..engine.checkpoint import (Checkpoint, continue_from, load_checkpoint, quarantine, run_info, save_checkpoint,
                                shared)
from ..frames import to_corotating, to_inertial
from ..engine.lmp import path_arg
from ..engine import trajectory
from ..engine.sph_output import ResultsFile
from ..particles import ETA_H, Particles, sphere
from ..scene import Scene
from ..engine.sph_run import CHUNK_STEPS, FLAW_ARRAYS, SPHRun, _comm, _log, _progress, physics_summary
from ..engine.sph_setup import bcast_arrays
from .stabilize import stabilized_target

#: the fewest steps between two restart points: a chunk (CHUNK_STEPS, or up to a snapshot time)
#: ends with far particles out, the diagnostics and snapshots; a chunk that ends at least
#: RESTART_STEPS after the last restart point is one too, where the run continues in a new
#: LAMMPS instance (_restart_point), whose set-up and hand-over cost about 80 ms at 10k on 2
#: ranks. The chunks between go on in the same instance, with a set-up only where particles
#: were removed or h outgrew SPHRun's bound (sph_run.SETUP_AT). With a new instance at every
#: chunk, the cd 0.2 run of the 10k default impact spent 1.22-1.29 s outside its LAMMPS runs on
#: 2 ranks, with restart points 150 steps apart 0.84-0.86 s (docs/performance.md, "The 2-rank run")
RESTART_STEPS = 150
#: particles farther than FAR target radii from the target's centre of mass are taken out after
#: each chunk (ballistic ejecta, SPHRun.remove_far)
FAR = 6.0


def impactor_count(scene: Scene, target: Particles) -> int:
    """SPH particles of the impactor: max(n_density, n_min) (the method's ImpactorIc), n_density
    = its volume over the target's volume per particle, n_min = impactor.min_particles."""
    imp = scene.impactor
    d_imp = imp.resolved_diameter(scene.target, scene.material.rho0)
    spacing = float(np.mean(target.h)) / ETA_H
    n_density = int(round((math.pi / 6.0) * d_imp**3 / spacing**3))
    return max(n_density, imp.min_particles, 1)


def first_contact_time(a: Particles, b: Particles) -> float:
    """Earliest time [s] (negative if already in contact) at which some pair i in a, j in b comes
    within h_i + h_j (the kernel support of the symmetrised h_ij) moving on straight lines.

    Only the particles of a near b's path are paired (O(N_a) instead of O(N_a N_b)): by T, the
    time b's centre takes to reach a's centre, a particle of a whose distance from that path
    exceeds b's radius + the largest h_i + h_j + its own drift across the path cannot have come
    within reach. If none of the near ones comes within reach by T, all of a is paired."""
    c, vb = b.x.mean(0), b.v.mean(0)
    ca, va = a.x.mean(0), a.v.mean(0)
    u = vb - va
    speed = float(np.linalg.norm(u))
    if speed > 0.0 and len(a) > 256:
        T = float(np.linalg.norm(ca - c)) / speed
        uhat = u / speed
        rel = a.x - c
        rho = np.linalg.norm(rel - np.outer(rel @ uhat, uhat), axis=1)  # distance from b's path
        reach = (float(np.linalg.norm(b.x - c, axis=1).max()) + float(a.h.max()) + float(b.h.max())
                 + float(np.linalg.norm(a.v - va, axis=1).max()) * T)
        near = rho <= reach * (1.0 + 1e-9)
        sub = Particles(x=a.x[near], m=a.m[near], h=a.h[near], rho=a.rho[near], v=a.v[near])
        t = _first_contact(sub, b) if near.any() else math.inf
        if t <= T:
            return t
    return _first_contact(a, b)


def _first_contact(a: Particles, b: Particles) -> float:
    t_first = math.inf
    for k in range(0, len(b), 256):  # (N_a x 256) at a time: small memory
        dx = b.x[None, k:k + 256] - a.x[:, None]
        dv = b.v[None, k:k + 256] - a.v[:, None]
        s = a.h[:, None] + b.h[None, k:k + 256]
        # |dx + dv t| = s: A t^2 + 2 B t + C = 0, the earlier root
        A = np.einsum("ijk,ijk->ij", dv, dv)
        B = np.einsum("ijk,ijk->ij", dx, dv)
        C = np.einsum("ijk,ijk->ij", dx, dx) - s * s
        disc = B * B - A * C
        ok = (disc >= 0) & (A > 0)
        if ok.any():
            t = (-B[ok] - np.sqrt(disc[ok])) / A[ok]
            t_first = min(t_first, float(t.min()))
    return t_first


def impactor_particles(scene: Scene, target: Particles) -> Particles:
    """The impactor placed by the method's geometry (section 3.1), in the scene's frame.

    impactor_count() particles on its own lattice (the target's kind, target.lattice) with its own h = 1.3 (V/N)^(1/3) and equal
    masses (total = the sphere's mass), moving with the impact velocity. One particle
    (min_particles = 1 and smaller than a target spacing) gets the target's h. It is set back along
    its velocity so that the first pair within h_i + h_j comes exactly at scene.contact_time()
    (= gap target h of travel): at t = 0 nothing touches, whatever the two h are."""
    imp = scene.impactor
    rho0 = scene.material.rho0
    d_imp = imp.resolved_diameter(scene.target, rho0)
    n = impactor_count(scene, target)
    geo = physics.impact_geometry(scene.target.diameter, d_imp, imp.angle_deg, imp.speed,
                                  distance=0.0, impactor_density=rho0)
    if n > 1:
        n_ask = n
        while True:  # the lattice cut to the sphere holds about n_ask: ask until it holds >= n
            p = sphere(0.5 * d_imp, n_ask, rho0, center=geo.position, lattice=scene.target.lattice)
            if len(p) >= n:
                break
            n_ask = int(math.ceil(n_ask * 1.02)) + 1
    else:  # the legacy unresolved impactor: one particle of the right mass and the target's h
        m = physics.sphere_mass(d_imp, rho0)
        p = Particles(x=np.array([geo.position]), m=m, h=float(np.mean(target.h)), rho=rho0)
    p.type[:] = 2
    p.e[:] = scene.material.initial_energy
    p.v[:] = geo.velocity
    # set back along the velocity so that the first contact is at contact_time()
    tgt = Particles(x=target.x, m=target.m, h=target.h, rho=target.rho,
                    v=target.v if scene.target.frame == "inertial" else np.zeros_like(target.x))
    vhat = np.asarray(geo.velocity) / imp.speed
    t_c = scene.contact_time()
    for _ in range(8):  # a shift changes every pair's time by shift / v (up to the target's spin)
        t0 = first_contact_time(tgt, p)
        if not math.isfinite(t0):
            raise ValueError("impactor: its path misses every target particle (angle too grazing)")
        if abs(t0 - t_c) <= 1e-13 * max(t_c, tgt.h.min() / imp.speed):
            break
        p.x = p.x - vhat * imp.speed * (t_c - t0)
    if scene.target.frame == "corotating":
        _, p.v = to_corotating(p.x, p.v, scene.omega)
    return p


@dataclasses.dataclass
class FragmentationResult:
    results_file: str
    final_state: dict
    escaped: list
    stabilization: dict
    scene: Scene
    wall_time: float
    already_done: bool = False  # the results existed: nothing was run


def _results_readable(path) -> str:
    """'' if the results file opens with its diagnostics, else why not (rank 0 checks)."""
    import h5py

    try:
        with h5py.File(path, "r") as f:
            f["diagnostics"], f["snapshots"]
            if "time" in f["diagnostics"]:
                f["diagnostics/time"][()]
        return ""
    except Exception as e:
        return f"{type(e).__name__}: {e}"


@dataclasses.dataclass
class _Phase:
    """One fragmentation run between chunks: the SPH run, its outputs and what the loop changes."""

    scene: Scene
    comm: object
    run: SPHRun
    res: object  # the ResultsFile (rank 0 only: HDF5 locks it), else None
    out: str
    ckpt: str
    key: str
    stab_info: dict
    fresh: bool  # no checkpoint: the state at t0 is recorded too
    t0: float  # simulated time at the start [s]
    far: float  # particles farther than this from the centre are taken out [m]
    snap_times: np.ndarray
    snap_next: int
    bar: object
    t_wall0: float
    rows: list = dataclasses.field(default_factory=list)  # diagnostics not yet in the results file
    st: dict | None = None  # the state at the last chunk's end (run.state(root=0): rank 0 only; None during a run)
    t_prev: float = 0.0
    t_ckpt: float = 0.0  # wall clock of the last checkpoint
    restart_step: int = 0  # the step of the last restart point (where this LAMMPS instance began)
    restart_due: bool = False  # the last chunk ended at a restart point (RESTART_STEPS)

    @property
    def T(self) -> float:
        return self.scene.numerics.end_time


def run_fragmentation(scene: Scene, *, progress=True, resume=True) -> FragmentationResult:
    """Stabilise (or load) the target, place the impactor and run the fragmentation phase to
    scene.numerics.end_time. Writes <output.dir>/fragmentation.h5, dumps and a checkpoint.

    resume: continue from <output.dir>/checkpoint.h5 if it belongs to this scene; a finished
    phase is not run again (its results are returned, already_done=True). resume=False starts
    over (the stabilisation cache is still used)."""
    comm = _comm()
    out = os.path.expanduser(scene.output.dir)
    if comm.rank == 0:
        os.makedirs(out, exist_ok=True)
    comm.Barrier()
    t_wall0 = time.perf_counter()
    ckpt = os.path.join(out, "checkpoint.h5")
    results = os.path.join(out, "fragmentation.h5")
    key = scene.key("material", "target", "impactor", "stabilization", "numerics")
    start = _usable_checkpoint(ckpt, key, results, resume, comm)
    if start is not None and start.finished:
        return _already_done(scene, start, results, t_wall0)
    tgt, stab_info = stabilized_target(scene, workdir=out, progress=progress, resume=resume)
    _log(physics_summary(scene, "fragmentation"))
    R = 0.5 * scene.target.diameter
    T = scene.numerics.end_time
    snap_times = np.linspace(0.0, T, scene.output.snapshots + 1)
    if start is None:  # the target and the impactor at t = 0
        parts = [tgt] + ([impactor_particles(scene, tgt)] if scene.impactor is not None else [])
        run = SPHRun(scene, Particles.concat(parts), phase="fragmentation", workdir=out, box_half=box_half(scene))
        # the atoms hold the target now: not held through the set-up, where the phase's memory
        # peaks on 1 rank, nor to the end (14 MB per rank at 100k)
        tgt = parts = None
        t0, snap_next = 0.0, 0
        # set-up: forces, derivatives, gravity energy and the first time step, which already
        # lands on the first chunk's end (_chunk), as the set-up of a chunk's own run would
        run.advance(0, until=float(snap_times[1]) if len(snap_times) > 1 else T)
        st = run.state(root=0)
    else:
        _log(f"resuming from the checkpoint at t = {start.time:.4g} s (step {start.step})")
        tgt = None  # (its stabilisation info is what a resumed run needs of it)
        run, t0, snap_next, st = _continued(scene, start, out), start.time, start.snap_next, None
    res = _open_results(scene, results, start, t0, comm)
    fresh, start = start is None, None  # a resumed run's checkpoint is in the atoms too (22 MB per rank at 100k)
    ph = _Phase(scene=scene, comm=comm, run=run, res=res, out=out, ckpt=ckpt, key=key, stab_info=stab_info,
                fresh=fresh, t0=t0, far=FAR * R, snap_times=snap_times,
                snap_next=snap_next, bar=_progress(T, "fragmentation", progress), t_wall0=t_wall0, t_prev=t0)
    ph.bar.update(min(t0, T))
    ph.t_ckpt = time.perf_counter()
    ph.st, st = st, None  # the loop keeps one state, in ph (a chunk drops it before its run)
    ph.restart_step = run.step  # a start and a resume begin at a restart point
    while not _chunk(ph):
        if ph.restart_due:
            _restart_point(ph, ph.st)
    return _finish(ph, ph.st, results)


def _usable_checkpoint(ckpt, key, results, resume, comm):
    """The checkpoint to continue from (None: start over)."""
    start = load_checkpoint(ckpt, key) if resume else None
    if start is not None:
        why = comm.bcast(_results_readable(results) if comm.rank == 0 else None, root=0)
        if why:  # the checkpoint is useless without the results written before it
            quarantine(results, why)
            start = None
    return start


def _already_done(scene: Scene, start, results, t_wall0) -> FragmentationResult:
    """The result of a finished phase, from its checkpoint (in the inertial frame)."""
    _log(f"the fragmentation phase of this scene is finished: {results} (use --fresh to redo it)")
    traj = os.path.join(os.path.dirname(results), trajectory.FILENAME)
    if _comm().rank == 0 and not os.path.isfile(traj):  # a run of before it was written
        trajectory.write(results, traj)
    _comm().Barrier()
    st = dict(start.state)
    if scene.target.frame == "corotating":
        st["x"], st["v"] = to_inertial(st["x"], st["v"], scene.omega, start.time)
    return FragmentationResult(results_file=results, final_state=st, escaped=start.escaped,
                               stabilization=start.info.get("stabilization", {}), scene=scene,
                               wall_time=time.perf_counter() - t_wall0, already_done=True)


def box_half(scene: Scene) -> float:
    """The fragmentation box's half-width [m]: the far-removal sphere (FAR target radii) and a
    quarter of it for what ejecta travel in a chunk. The box is shrink-wrapped (boundary m), and
    LAMMPS keeps the sub-domain cuts as fractions of it, so a box that grows during a chunk moves
    the cut that `balance` set at the chunk's start: with a box of 3 radii, 7,424 atoms against
    2,692 on 2 ranks at a chunk's end late in the 10k default impact; with this box, within 0.2 %
    (docs/performance.md, "The 2-rank run")."""
    return 1.25 * FAR * 0.5 * scene.target.diameter


def _continued(scene: Scene, ck: Checkpoint, out) -> SPHRun:
    """The SPH run that continues from a saved state (:func:`box_half`, D^(1/3), the skin):
    a resumed run and, at every restart point, the running one (:func:`_restart_point`)."""
    return continue_from(scene, ck, phase="fragmentation", workdir=out, box_half=box_half(scene))


def _open_results(scene: Scene, results, start, t0, comm):
    """The results file on rank 0 (None elsewhere), cut back to the checkpoint's time on a resume."""
    from .. import __version__

    res = None  # only rank 0 touches the HDF5 file (HDF5 locks it)
    if comm.rank == 0:
        res = ResultsFile(results, scene_json=json.dumps(scene.to_dict(), default=str),
                          phase="fragmentation", frame=scene.target.frame, version=__version__,
                          resume=start is not None)
    if comm.rank == 0 and start is not None:
        res.truncate_diagnostics(t0)
    return res


def _chunk(ph: _Phase) -> bool:
    """One chunk up to the next snapshot time (or the end): far particles out, diagnostics,
    snapshots, and whether it ends at a restart point (ph.restart_due: RESTART_STEPS after the
    last one, or the end); ph.st becomes the state at its end. Returns whether the phase is done."""
    run, T = ph.run, ph.T
    if ph.t_prev == ph.t0 and ph.fresh:
        _diagnostics(ph, ph.st)
        _snapshot(ph, ph.st)
    # the last state is not needed any more: not held beside the next one while it is gathered
    # (at 50k, 9 MB per rank of each peak)
    ph.st = None
    # stop chunks at the next snapshot time and at the end (within one step)
    t_next = min(T, ph.snap_times[ph.snap_next]) if ph.snap_next < len(ph.snap_times) else T
    run.advance(CHUNK_STEPS, until=t_next)
    # a remainder of up to half a chunk (at the time step the run goes on with) is run in the same
    # chunk: as a chunk of its own it could end at a restart point and carry a whole instance's
    # set-up for a few steps (at 10k, 60 ms: the last 18 steps of the default SPH phase cost
    # 1.2-1.5x the phase's average per particle-step). Decided from the state, so a resumed run
    # decides the same
    left = t_next - run.time
    if left > 1e-12 * T and left <= 0.5 * CHUNK_STEPS * float(run.lmp.get_thermo("dt")):
        run.advance(CHUNK_STEPS, until=t_next)
    t = run.time
    done = t >= T * (1 - 1e-12)
    # decided from the step count since the last restart point, which a resumed run (it starts
    # at one) counts the same way
    ph.restart_due = done or run.step - ph.restart_step >= RESTART_STEPS
    # the state on rank 0 only (None elsewhere), which writes the results: the other ranks hold
    # no copy of it (at 100k, 15 MB and the diagnostics' temporaries on each)
    st = run.state(root=0)
    # removed at once (the next run of this instance sets up again for the particles left)
    run.remove_far(st, ph.far, root=0)  # st: the particles left
    _diagnostics(ph, st)
    _snapshot(ph, st)
    ph.bar.update(min(t, T) - min(ph.t_prev, T))
    ph.bar.set_postfix(step=run.step, dt=f"{float(run.lmp.get_thermo('dt')):.2e}")
    ph.t_prev = t
    if ph.comm.rank == 0 and (done or len(ph.rows) >= 50):
        ph.res.add_diagnostics(ph.rows)
        ph.rows = []
    ph.st = st
    return done


def _diagnostics(ph: _Phase, st: dict | None):
    """The diagnostics row of st (rank 0, which holds the state and writes the rows)."""
    row = ph.run.diagnostics(st, time.perf_counter() - ph.t_wall0)
    if row is not None:
        ph.rows.append(row)


def _snapshot(ph: _Phase, st: dict | None):
    """The snapshots (and dumps) whose times the run has reached."""
    run, T = ph.run, ph.T
    while ph.snap_next < len(ph.snap_times) and run.time >= ph.snap_times[ph.snap_next] - 1e-12 * T:
        if ph.comm.rank == 0:
            ph.res.add_snapshot(ph.snap_next, st, run.time, run.step)
        if ph.scene.output.dump:
            dump = path_arg(os.path.join(ph.out, f'fragment_{ph.snap_next:04d}.dump'))
            run.lmp.command(f"write_dump all custom {dump} "
                            "id type mass radius x y z vx vy vz d_rho d_e d_D d_p "
                            "modify sort id")
        ph.snap_next += 1


def _restart_point(ph: _Phase, st: dict):
    """After a chunk at a restart point: the state as a checkpoint holds it, written if
    output.checkpoint_every wall seconds have passed; then the run continues from that state through the path a resumed
    run takes (a new LAMMPS instance that gets the saved state through the library, :func:`_continued`).
    So a run resumed from any checkpoint continues exactly as the uninterrupted run did, and the
    trajectory does not depend on when the checkpoints were written (docs/output.md)."""
    ck = _saved_state(ph, st)
    # rank 0's clock decides for all: the checkpoint gathers (a collective), and the ranks'
    # clocks differ, so a per-rank decision deadlocks 2-rank runs with short intervals
    if ph.comm.bcast(time.perf_counter() - ph.t_ckpt > ph.scene.output.checkpoint_every, root=0):
        _write_checkpoint(ph, ck)
        ph.t_ckpt = time.perf_counter()
    ph.run.close()
    # every rank creates the atoms from the whole state: sent from rank 0 once the instance
    # has given its memory back
    ph.run = _continued(ph.scene, shared(ck), ph.out)
    ph.restart_step = ph.run.step


def _saved_state(ph: _Phase, st: dict, finished=False) -> Checkpoint:
    """What a checkpoint holds: the state in the run's own frame (as it restarts), D^(1/3), the
    time, step, next snapshot, the removed particles and what the run continues with. The state
    and the removed particles are rank 0's (st is there only; :func:`shared` sends them on)."""
    run = ph.run
    raw = run.state(inertial=False, root=0) if ph.scene.target.frame == "corotating" else st
    more = run.restart_arrays(root=0)  # D^(1/3), the held gravity field
    raw = {**raw, **more} if raw is not None else None
    return Checkpoint(state=raw, time=run.time, step=run.step, snap_next=ph.snap_next, escaped=list(run.escaped),
                      finished=finished, info={"stabilization": ph.stab_info, **run_info(run)})


def _write_checkpoint(ph: _Phase, ck: Checkpoint):
    """The diagnostics so far, then the checkpoint."""
    if ph.comm.rank == 0:  # every row up to the checkpoint is on disk before it
        ph.res.add_diagnostics(ph.rows)
    ph.rows = []
    save_checkpoint(ph.ckpt, ph.key, ck.state, time=ck.time, step=ck.step, snap_next=ck.snap_next,
                    escaped=ck.escaped, finished=ck.finished, info=ck.info)


def _checkpoint(ph: _Phase, st: dict, finished=False) -> Checkpoint:
    ck = _saved_state(ph, st, finished)
    _write_checkpoint(ph, ck)
    return ck


def _finish(ph: _Phase, st: dict, results) -> FragmentationResult:
    """The last diagnostics, the escaped particles and the finished checkpoint; close the run."""
    run, comm = ph.run, ph.comm
    ph.bar.close()
    if comm.rank == 0:
        ph.res.add_diagnostics(ph.rows)
        if run.escaped:
            # (the keys all records have: those of a checkpoint of before 2026-12-25 also held flaws)
            keys = set.intersection(*(set(e) for e in run.escaped))
            esc = {k: np.concatenate([e[k] for e in run.escaped]) for k in run.escaped[0] if k in keys}
            ph.res.add_snapshot(0, esc, run.time, run.step, where="escaped")
    ck = _checkpoint(ph, st, finished=True)
    # the final state with the flaws, which the checkpoint gathered (the phase does not change them)
    if st is not None:
        st = {**st, **{k: ck.state[k] for k in FLAW_ARRAYS if k in ck.state}}
    del ck
    run.close()
    if comm.rank == 0:  # after the close: LAMMPS's memory is given back before the frames are read
        trajectory.write(results, os.path.join(ph.out, trajectory.FILENAME))
    # rank 0's state and removed particles on every rank, which all continue with them
    st = bcast_arrays(st, root=0)
    escaped_list = comm.bcast(run.escaped if comm.rank == 0 else None, root=0)
    comm.Barrier()  # rank 0 has finished writing
    return FragmentationResult(results_file=results, final_state=st,
                               escaped=escaped_list, stabilization=ph.stab_info, scene=ph.scene,
                               wall_time=time.perf_counter() - ph.t_wall0)
