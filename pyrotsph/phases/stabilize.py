"""The stabilisation phase: the rotating target damped toward its rigid rotation (fracture off),
cached in ``stabilization.cache_dir`` keyed by every input that affects it.

    from pyrotsph.phases.stabilize import stabilized_target
    particles, info = stabilized_target(scene, workdir="out")
"""
from __future__ import annotations

import json
import os
import time

import numpy as np

from .. import physics
from ..engine.checkpoint import Checkpoint, _digest, continue_from, load_checkpoint, read_collectively, run_info, save_checkpoint
from ..particles import Particles, sphere
from ..scene import Scene
from ..engine.sph_run import CHUNK_STEPS, SPHRun, _comm, _from_state, _log, _progress, physics_summary


def target_particles(scene: Scene) -> Particles:
    """The target sphere (on its lattice, target.lattice), in the scene's frame: spinning if inertial."""
    R = 0.5 * scene.target.diameter
    p = sphere(R, scene.target.particles, scene.material.rho0, lattice=scene.target.lattice)
    p.type[:] = 1
    p.e[:] = scene.material.initial_energy
    if scene.target.frame == "inertial":
        p.v = np.cross(np.asarray(scene.omega), p.x)
    return p


def _cache_path(scene: Scene) -> str:
    from .. import __version__

    # exactly the inputs of the stabilisation's commands, particles and loop enter the key
    # (tests/phases/test_cache_key.py changes every scene field and checks both directions)
    d = scene.to_dict()
    mat = dict(d["material"])
    if not mat.get("initial_energy"):  # a field added later: its default keeps the old keys
        mat.pop("initial_energy", None)
    tgt = dict(d["target"])
    if tgt.get("lattice") == "hcp":  # the same for target.lattice
        tgt.pop("lattice")
    sub = {"material": mat, "target": tgt, "version": __version__,
           "stabilization": {k: d["stabilization"][k] for k in ("enabled", "time", "delta", "tolerance")},
           "numerics": {k: d["numerics"][k] for k in ("courant", "cd", "scheme", "energy", "scale_rho", "scale_e",
                                                      "scale_S", "scale_D", "av_alpha", "av_beta",
                                                      "balsara", "astress", "correction", "strength",
                                                      "gravity", "theta", "gravity_order", "gravity_reuse",
                                                      "correction_fallback", "courant_divergence", "accel", "evolve_h",
                                                      "hooke_rotation", "shear_pairs", "damage_h")}}
    if d["numerics"]["cd_stress"] != "full":  # added later: the default keeps the old keys
        sub["numerics"]["cd_stress"] = d["numerics"]["cd_stress"]
    import hashlib

    key = hashlib.sha256(json.dumps(sub, sort_keys=True).encode()).hexdigest()[:24]
    folder = os.path.expanduser(scene.stabilization.cache_dir)
    return os.path.join(folder, f"target_{key}.h5")


def _read_cache(path):
    import h5py

    with h5py.File(path, "r") as f:
        st = {k: f["state"][k][()] for k in f["state"]}
        info = json.loads(f.attrs["info"])
        if "sha256" in f.attrs and f.attrs["sha256"] != _digest(st, []):
            raise ValueError("checksum mismatch (damaged data)")
    n = len(st["id"])
    if any(len(v) != n for v in st.values()) or st["x"].shape != (n, 3) or not np.isfinite(st["x"]).all():
        raise ValueError("inconsistent or non-finite state arrays")
    return st, info


def stabilized_target(scene: Scene, *, workdir: str, progress=True, resume=True) -> tuple[Particles, dict]:
    """The stabilised target (from the cache when the same inputs were stabilised before).
    A stabilisation interrupted after a checkpoint (<workdir>/stabilization_checkpoint.h5,
    every output.checkpoint_every wall seconds) continues from it unless resume is False.

    Returns the particles (in the scene's frame) and info {cached, path, time, measure}."""
    comm = _comm()
    path = _cache_path(scene)
    cached = read_collectively(path, _read_cache) if scene.stabilization.cache else None
    if cached is not None:
        st, info = cached
        info.update(cached=True, path=path)
        _log(f"stabilised target from the cache: {path}")
        return _from_state(st), info
    if not scene.stabilization.enabled:
        return target_particles(scene), {"cached": False, "path": None, "time": 0.0, "measure": None}
    ckpt = os.path.join(workdir, "stabilization_checkpoint.h5")
    key = os.path.basename(path)  # the cache key: every input of the stabilisation
    start = load_checkpoint(ckpt, key) if resume else None
    if start is not None and start.finished:
        return _from_finished_checkpoint(start, ckpt)
    _log(physics_summary(scene, "stabilization"))
    if start is not None:
        t0, history = start.time, [tuple(h) for h in start.info["history"]]
        _log(f"stabilisation: resuming from the checkpoint at t = {t0:.4g} s")
        run = _continued(scene, start, workdir)
    else:
        t0, history = 0.0, []
        run = SPHRun(scene, target_particles(scene), phase="stabilization", workdir=workdir,
                     box_half=scene.target.diameter)
    run, t, measure = _damp(scene, run, t0, history, ckpt, key, progress)
    st = run.state(inertial=False)
    run.close()
    st["D"][:] = 0.0
    info = {"cached": False, "path": path if scene.stabilization.cache else None, "time": t,
            "measure": measure, "history": history, "N": int(len(st["mass"]))}
    _log(f"stabilised for {t:.4g} s: rms |v - v_rot| / v_ref = {measure:.3g}")
    _keep(scene, path, ckpt, key, st, info)
    comm.Barrier()
    return _from_state(st), info


def _from_finished_checkpoint(start, ckpt) -> tuple[Particles, dict]:
    """The target of a finished stabilisation without a cache (its checkpoint stands in for it)."""
    h = start.info["history"]
    _log(f"stabilised target from {ckpt}")
    return _from_state(start.state), {"cached": False, "path": None, "time": start.time,
                                      "measure": h[-1][1] if h else None, "history": h,
                                      "N": int(len(start.state["mass"]))}


def _continued(scene: Scene, ck: Checkpoint, workdir) -> SPHRun:
    """The stabilisation run that continues from a saved state (box of 2 target radii): a resumed
    run and, after every chunk, the running one (see fragment._restart_point)."""
    return continue_from(scene, ck, phase="stabilization", workdir=workdir, box_half=scene.target.diameter)


def _damp(scene: Scene, run: SPHRun, t0, history: list, ckpt, key, progress) -> tuple[SPHRun, float, float]:
    """Chunks until stabilization.time, or from half of it on until the rms deviation from the
    rigid rotation / v_ref is below the tolerance; appends (t, measure) to ``history``, writes
    checkpoints. After every chunk the run continues from its saved state through the path of a
    resumed run (a resume is exact). Returns (the run, t [s], measure)."""
    comm = _comm()
    R = 0.5 * scene.target.diameter
    w = float(np.linalg.norm(scene.omega))
    vref = max(w * R, physics.escape_speed(R, scene.material.rho0))
    T = scene.stabilization.time
    bar = _progress(T, "stabilising", progress)
    bar.update(min(t0, T))
    measure = history[-1][1] if history else float("nan")
    t_prev, t = t0, t0
    t_ckpt = time.perf_counter()
    while True:
        run.advance(CHUNK_STEPS, until=T)
        t = run.time
        measure = run.fix_vector("stabilize", 0) / vref
        history.append((t, measure))
        bar.update(min(t, T) - min(t_prev, T))
        bar.set_postfix(dev=f"{measure:.2e}")
        t_prev = t
        if t >= T * (1 - 1e-12) or (t >= 0.5 * T and measure < scene.stabilization.tolerance):
            break
        ck = Checkpoint(state={**run.state(inertial=False), **run.restart_arrays()}, time=t, step=run.step,
                        snap_next=0, escaped=[],
                        finished=False, info={"history": history, **run_info(run)})
        if comm.bcast(time.perf_counter() - t_ckpt > scene.output.checkpoint_every, root=0):  # collective
            save_checkpoint(ckpt, key, ck.state, time=ck.time, step=ck.step, info=ck.info)
            t_ckpt = time.perf_counter()
        run.close()
        run = _continued(scene, ck, run.workdir)
        ck = None  # not held beside the next chunk's state while it is gathered
    bar.close()
    return run, t, measure


def _keep(scene: Scene, path, ckpt, key, st: dict, info: dict):
    """The stabilised state into the cache (rank 0) or, without a cache, the finished checkpoint."""
    if scene.stabilization.cache and _comm().rank == 0:
        _write_cache(path, st, info, scene)
        if os.path.exists(ckpt):
            os.remove(ckpt)  # superseded by the cache
    elif not scene.stabilization.cache:  # no cache: the finished checkpoint stands in for it
        save_checkpoint(ckpt, key, st, time=info["time"], step=0, finished=True, info={"history": info["history"]})


def _write_cache(path, st: dict, info: dict, scene: Scene):
    """The stabilised state in the cache file, atomically (rank 0)."""
    import h5py

    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = path + f".tmp{os.getpid()}"
    with h5py.File(tmp, "w") as f:
        g = f.create_group("state")
        for k, v in st.items():
            g.create_dataset(k, data=v)
        f.attrs["info"] = json.dumps({k: v for k, v in info.items() if k != "path"})
        f.attrs["scene"] = json.dumps(scene.to_dict(), default=str)
        f.attrs["sha256"] = _digest(st, [])
    os.replace(tmp, path)
