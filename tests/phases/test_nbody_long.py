"""The N-body phase as the method runs it: the overlap rule (an overlapping pair merges only if
it passes the escape-speed test f_v |dv|^2 < v_esc^2 AND the spin test, else it passes: OpenSPH
core/gravity/Collision.h, MergeBoundHandler), the gravity step 0.2 sqrt(r/|a|) (<= 10 s; OpenSPH
NBodyJob), the automatic length, convergence in the step, checkpoints (resume = uninterrupted,
also after kill -9 of a 2-rank run) and result files.
"""
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from pyrotsph.phases.handoff import Spheres
from pyrotsph.phases.nbody import (default_length, fragment_cloud, load_result, run_reaccumulation, save_result)
from conftest import REPO, damaged_versions, kill_tree

HERE = os.path.join(REPO, "tests", "scripts")  # the helper scripts run under mpirun
G, RHO = 6.674e-11, 2700.0
FAR = 1e12


def mass_of(r):
    return 4.0 / 3.0 * np.pi * r**3 * RHO


def separating_pair(u, r=100.0, d=100.0):
    """Two equal spheres overlapping (centres d apart, d < 2r), separating along x at relative
    speed u, centre of mass at rest; returns the spheres and their mutual escape speed."""
    m = mass_of(r)
    vesc = np.sqrt(2 * G * 2 * m / (2 * r))
    s = Spheres(x=[[-d / 2, 0, 0], [d / 2, 0, 0]], v=[[-u / 2, 0, 0], [u / 2, 0, 0]], m=m, r=r,
                omega=[[0, 0, 1e-6], [0, 0, -2e-6]])
    return s, vesc


def totals(s):
    return s.mass, s.momentum, s.angular_momentum()


@pytest.mark.parametrize("search", ["swept", "list"])
def test_overlap_rule_escape_speed_and_spin(search):
    # f_v = 4: the threshold is |dv| = v_esc / 2; both spheres spin far below critical
    run = lambda s, **kw: run_reaccumulation(s, 20.0, gravity=None, dt=1.0, chunk=20, escape_radius=FAR,
                                             escape_early=False, search=search, **kw)
    fast, vesc = separating_pair(0.6 * np.sqrt(2 * G * 2 * mass_of(100.0) / 200.0))
    res = run(fast, merge=dict(f_v=4.0))
    c = res.counters
    print(f"{search}: fast pair (0.6 v_esc, f_v 4): {c}")
    assert len(res.spheres) == 2 and c["merges"] == 0 and c["passes"] == 20  # passes through, 20 steps
    assert np.allclose(res.spheres.x, fast.x + 20.0 * fast.v, rtol=0, atol=1e-9)  # free motion
    # the same pair under the old rule (glue: the spin test alone) merges
    res = run(fast, merge=dict(f_v=4.0, overlap="glue"))
    assert len(res.spheres) == 1 and res.counters["overlap_merges"] == 1
    # with f_v = 1 (threshold v_esc) it is slow enough to merge
    res = run(fast, merge=dict(f_v=1.0))
    assert len(res.spheres) == 1 and res.counters["overlap_merges"] == 1
    # a slower pair merges, conserving mass, momentum and angular momentum (orbital + spins)
    slow, _ = separating_pair(0.4 * vesc)
    m0, P0, L0 = totals(slow)
    res = run(slow, merge=dict(f_v=4.0))
    f = res.spheres
    m1, P1, L1 = totals(f)
    print(f"slow pair: dm/m {m1 / m0 - 1:.1e}, |dP| {np.linalg.norm(P1 - P0):.1e}, |dL|/|L| "
          f"{np.linalg.norm(L1 - L0) / np.linalg.norm(L0):.1e}")
    assert len(f) == 1 and res.counters["overlap_merges"] == 1
    assert abs(m1 / m0 - 1) < 1e-15
    assert np.linalg.norm(P1 - P0) < 1e-12 * m0 * vesc
    assert np.linalg.norm(L1 - L0) < 1e-12 * np.linalg.norm(L0)
    # the spin test still applies: a slow pair whose merger would spin super-critically passes
    wc = np.sqrt(G * 2 * mass_of(100.0) / (2 * 100.0**3))
    slow.omega[:] = [0, 0, 2.0 * wc * 2 ** (2 / 3)]
    res = run(slow, merge=dict(f_v=4.0))
    assert len(res.spheres) == 2 and res.counters["passes"] == 20


def kepler_energy(s):
    d = np.linalg.norm(s.x[1] - s.x[0])
    ke = 0.5 * (s.m * (s.v**2).sum(1)).sum() + 0.5 * (0.4 * s.m * s.r**2 * (s.omega**2).sum(1)).sum()
    return ke - G * s.m[0] * s.m[1] / d


def test_kepler_orbit_with_the_gravity_step():
    # two spheres (r = 100 m, 50 m) on an e = 0.3 orbit, a = 2 km: the step 0.2 sqrt(r/|a|)
    # (no cap) gives ~70 steps per period at periapsis; 20 periods
    m1, m2 = mass_of(100.0), mass_of(50.0)
    M = m1 + m2
    a, e = 2000.0, 0.3
    rp = a * (1 - e)
    vp = np.sqrt(G * M * (1 + e) / rp)
    dx, dv = np.array([rp, 0, 0]), np.array([0, vp, 0])
    s = Spheres(x=[-m2 / M * dx, m1 / M * dx], v=[-m2 / M * dv, m1 / M * dv], m=[m1, m2], r=[100.0, 50.0])
    P = 2 * np.pi * np.sqrt(a**3 / (G * M))
    E0, L0 = kepler_energy(s), s.angular_momentum()
    res = run_reaccumulation(s, 20 * P, gravity="direct", dt_max=None, chunk=20, escape_radius=FAR)
    f = res.spheres
    dE = abs(kepler_energy(f) / E0 - 1)
    dL = np.linalg.norm(f.angular_momentum() - L0) / np.linalg.norm(L0)
    dts = [h["dt"] for h in res.history]
    print(f"Kepler: {res.steps} steps over 20 periods ({res.steps / 20:.0f}/period, dt {min(dts):.4g}-{max(dts):.4g} s), "
          f"|dE/E| {dE:.2e}, |dL|/|L| {dL:.2e}")
    assert len(f) == 2 and res.counters["merges"] == 0
    assert dL < 1e-12  # central forces, velocity Verlet: to round-off
    # the step follows gravity; it is chosen per chunk (here every 20 steps), and those changes
    # make velocity Verlet drift slowly: 1.3e-4 per period (6e-6 with a step chosen every step)
    assert dE < 3e-3


def test_default_length_scales_with_the_dynamical_time():
    s = fragment_cloud(500, 5000.0, seed=1)
    assert default_length(s) == pytest.approx(5 * 86400.0, rel=1e-12)  # basalt: 5 days, any size
    s.m *= 0.5  # half the density: sqrt(2) longer
    assert default_length(s) == pytest.approx(5 * 86400.0 * np.sqrt(2.0), rel=1e-12)


def cloud_run(dt_max, **kw):
    s = fragment_cloud(1200, 2000.0, period_h=4.0, seed=2)
    res = run_reaccumulation(s, 0.5 * 86400.0, merge=dict(f_v=4.0), dt_max=dt_max, dt_factor=0.2 * dt_max / 40.0,
                             chunk=200, escape_radius=20 * 2000.0, **kw)
    return s, res


def test_fragment_cloud_converges_in_the_step_and_closes_the_mass_budget():
    # a hand-off-like cloud (1200 spheres, 15% ejecta up to 2 km/s) for half a day; the step
    # (capped at 40 s, then 20 s) halved
    runs = [cloud_run(dtm) for dtm in (40.0, 20.0)]
    s = runs[0][0]
    out = []
    for (_, r), dtm in zip(runs, (40.0, 20.0)):
        m_lr = r.spheres.m.max() / s.mass
        bound = r.spheres.mass / s.mass
        out.append((m_lr, bound))
        print(f"dt_max {dtm:g} s: {r.steps} steps, {len(r.spheres)} left, {len(r.escaped)} escaped, M_LR/M {m_lr:.6f}, "
              f"bound {bound:.6f}, merges {r.counters['merges']:.0f}, bounces {r.counters['bounces']:.0f}, "
              f"passes {r.counters['passes']:.0f}, budget {r.mass_budget_error:.1e}; {r.end_reason}")
        assert abs(r.mass_budget_error) < 1e-14
        assert len(r.spheres) + r.counters["merges"] + len(r.escaped) == len(s)
        assert r.counters["passes"] > 0 and len(r.escaped) > 0  # the rule let pairs pass; ejecta left
    (a, ba), (b, bb) = out
    print(f"halving the step: dM_LR {abs(a / b - 1):.2e}, d bound {abs(ba / bb - 1):.2e}")
    assert abs(a / b - 1) < 0.005
    assert abs(ba / bb - 1) < 0.01


def short(ck=None, **kw):
    s = fragment_cloud(600, 2000.0, period_h=4.0, seed=4)
    return run_reaccumulation(s, 0.1 * 86400.0, merge=dict(f_v=4.0), dt_max=40.0, chunk=25,
                              escape_radius=20 * 2000.0, checkpoint=ck, checkpoint_every=0.0, **kw)


def same(a, b):
    assert a.t == b.t and a.steps == b.steps and a.chunks == b.chunks
    for k in ("id", "x", "v", "m", "r", "omega"):
        assert np.array_equal(getattr(a.spheres, k), getattr(b.spheres, k)), k
    for k in ("id", "m", "x", "v", "t"):
        assert np.array_equal(getattr(a.escaped, k), getattr(b.escaped, k)), k
    # counters equal (the absorbed-mass sum continues from the saved value in the fix)
    assert {k: v for k, v in a.counters.items() if k != "reach"} == {k: v for k, v in b.counters.items() if k != "reach"}


def test_checkpoint_resume_equals_an_uninterrupted_run(tmp_path, capsys):
    ref = short()
    ck = str(tmp_path / "nb.npz")

    class Kill(Exception):
        pass

    def cb(h, lmp):
        if h["t"] > 0.4 * ref.t:
            raise Kill

    with pytest.raises(Kill):
        short(ck, callback=cb)
    assert os.path.exists(ck)
    res = short(ck, result=str(tmp_path / "final.npz"))
    assert "resumed from" in capsys.readouterr().out
    print(f"resumed: {res.steps} steps, {len(res.spheres)} left, {len(res.escaped)} escaped, {res.counters['merges']:.0f} merges")
    same(res, ref)
    # the final state on disk is the result
    same(load_result(tmp_path / "final.npz"), ref)
    # damaged checkpoints: a clear message and a clean start with the same answer
    for _ in damaged_versions(ck):
        res = short(ck)
        assert "is unreadable" in capsys.readouterr().out
        same(res, ref)
    with pytest.raises(ValueError, match="not a readable N-body result"):
        load_result(ck)


def test_save_and_load_result(tmp_path):
    s, _ = separating_pair(0.0)
    res = run_reaccumulation(s, 5.0, gravity=None, dt=1.0, escape_radius=FAR)
    save_result(tmp_path / "r.npz", res)
    back = load_result(tmp_path / "r.npz")
    same(back, res)
    assert back.history == res.history and back.mass_initial == res.mass_initial and back.end_reason == res.end_reason


def test_quiet_stop_is_reported():
    # two spheres far apart at rest, no gravity: nothing ever happens
    s = Spheres(x=[[0, 0, 0], [1e4, 0, 0]], v=np.zeros((2, 3)), m=1e9, r=10.0)
    res = run_reaccumulation(s, None, gravity=None, dt=100.0, chunk=10, quiet_periods=1.0, escape_radius=FAR)
    T = 2 * np.pi * np.sqrt(2 * 10.0**3 / (G * 2e9))
    assert res.end_reason.startswith("nothing changed") and T <= res.t <= T + 1000.0


@pytest.mark.mpi
def test_kill_minus_9_of_a_two_rank_run_then_resume(tmp_path):
    script = os.path.join(HERE, "nbody_kill_run.py")
    mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
    cmd = lambda ck, out, pace=0.0: [mpirun, "-np", "2", sys.executable, script, ck, out, str(pace)]
    ref = tmp_path / "ref.npz"
    subprocess.run(cmd("", str(ref)), check=True, capture_output=True, timeout=300)
    ck, out = tmp_path / "ck.npz", tmp_path / "out.npz"
    # the run to be killed waits 0.2 s after each of its ~22 chunks, so it is still running
    p = subprocess.Popen(cmd(str(ck), str(out), 0.2), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         start_new_session=True)
    t0 = time.time()
    while not ck.exists() and p.poll() is None and time.time() - t0 < 200:
        time.sleep(0.05)
    time.sleep(0.2)  # a moment into the phase, past the first checkpoint
    assert p.poll() is None, "the run ended before it could be killed"
    kill_tree(p.pid)
    p.wait(timeout=30)
    assert not out.exists() and ck.exists()
    r = subprocess.run(cmd(str(ck), str(out)), check=True, capture_output=True, text=True, timeout=300)
    assert "resumed from" in r.stdout
    a, b = load_result(ref), load_result(out)
    print(f"kill -9 at ~{time.time() - t0:.0f} s: resumed; {b.steps} steps, {len(b.spheres)} left, "
          f"{b.counters['merges']:.0f} merges; identical to the uninterrupted run")
    same(a, b)


def test_scene_fields_and_fix_errors(tmp_path):
    from pyrotsph.scene import SceneError, scene_from_dict

    from test_reaccumulation import nbody_lammps

    base = {"target": {"diameter": 10e3, "particles": 400}}
    re = scene_from_dict(base).reaccumulation
    assert re.end_time is None and re.merge_speed_factor == 4.0 and re.dt_factor == 0.2 and re.dt_max == 10.0
    assert scene_from_dict({**base, "reaccumulation": {"overlap": "glue", "quiet_periods": 3}}).reaccumulation.overlap == "glue"
    for k, v in (("dt_max", 0.0), ("dt_factor", -1.0), ("end_time", -5.0), ("quiet_periods", 0.0)):
        with pytest.raises(SceneError, match=f"reaccumulation.{k}"):
            scene_from_dict({**base, "reaccumulation": {k: v}})
    lmp = nbody_lammps(tmp_path)
    with pytest.raises(Exception, match="unknown search 'sideways'"):
        lmp.command("fix m live rotsph/merge search sideways")
    with pytest.raises(Exception, match=r"unknown overlap mode 'x' \(pass, glue, merge, repel\)"):
        lmp.command("fix m live rotsph/merge overlap x")
    lmp.close()
    s, _ = separating_pair(0.0)
    for kw, field in ((dict(search="tree"), "search"), (dict(dt_max=-1.0), "dt_max"), (dict(quiet_periods=0), "quiet_periods")):
        with pytest.raises(ValueError, match=field):
            run_reaccumulation(s, 1.0, **kw)
