"""Step convergence of the N-body phase from a real hand-off (issue 8: "from a hand-off of 10k+
spheres, halving the step changes M_LR by < 0.5 % and the bound mass by < 1 %; mass budget closes
to round-off").

The hand-off (tests/data/paper10k_handoff.npz, 10,081 spheres: positions, velocities, masses and
radii rounded to float32) is the one `pyrotsph run` wrote for the paper scene: a 10 km basalt
target of 10k particles spinning with P = 3 h, hit by a 569 m impactor (101 particles) at 5 km/s
and 45 deg, handed off 10 s after the impact. The phase runs with the scene's settings (f_v = 4,
overlap pass, restitution 0.5 / 1, escape radius 20 target radii) for T_TEST with the step cap
10 s and with the whole step halved (cap 5 s, dt_factor 0.1). What it measures: M_LR / M and the
bound mass (spheres left) / M at T_TEST, i.e. the reaccumulation of the target's overlapping
spheres and of the slow ejecta over the first hours (most of M_LR is in place by then).

An N-body system with merging is chaotic: moving every sphere by 1 cm (rms) changes M_LR at 2 h
by up to 1.4 % (sd 0.6 %), so one pair of runs cannot tell the step's effect from chaos. The test
compares the means of an ensemble of four such perturbed hand-offs at each step (fixed seeds 1-4;
escapes are decided every 300 s of simulated time at either step). Measured: 0.7799 (sd 0.0074)
at 10 s, 0.7797 (sd 0.0047) at 5 s. History: with one event per sphere per step (cascade 1) M_LR
at 2 h followed the number of steps (0.633 at 10 s, 0.680 at 5 s); with the overlap cascade
alone single runs differed by 8.4e-3 and unperturbed-neighbourhood ensembles by 1.6 %, from the
defects removed since (docs/reaccumulation.md, "Step convergence").
"""
import os

import numpy as np
import pytest

from pyrotsph.phases.handoff import Spheres
from pyrotsph.phases.nbody import run_reaccumulation
from conftest import REPO

DATA = os.path.join(REPO, "tests", "data", "paper10k_handoff.npz")
T_TEST = 2.0 * 3600.0  # [s]
R_TARGET = 5000.0  # [m]


def paper10k_handoff() -> Spheres:
    d = np.load(DATA)
    return Spheres(x=d["x"].astype(float), v=d["v"].astype(float), m=d["m"].astype(float),
                   r=d["r"].astype(float), type=d["type"].astype(int))


def run(s, dt_max, **merge):
    return run_reaccumulation(s, T_TEST, merge=dict(f_v=4.0, f_w=1.0, normal=0.5, tangential=1.0, overlap="pass",
                                                    **merge),
                              dt_max=dt_max, dt_factor=0.2 * dt_max / 10.0, escape_radius=20 * R_TARGET,
                              chunk=int(300.0 / dt_max))  # escapes decided every 300 s at either step


def perturbed(s: Spheres, seed: int, rms: float = 0.01) -> Spheres:
    x = s.x + np.random.default_rng(seed).normal(0.0, rms / np.sqrt(3.0), s.x.shape)
    return Spheres(x=x, v=s.v, m=s.m, r=s.r, type=s.type)


def test_real_handoff_converges_when_the_step_is_halved():
    s0 = paper10k_handoff()
    assert len(s0) >= 10000
    res = {10.0: [], 5.0: []}
    for seed in (1, 2, 3, 4):
        s = perturbed(s0, seed)
        for dtm in res:
            r = run(s, dtm)
            res[dtm].append((r.spheres.m.max() / s.mass, r.spheres.mass / s.mass))
            print(f"seed {seed}, dt_max {dtm:g} s: {r.steps} steps, {len(r.spheres)} left, {len(r.escaped)} escaped, "
                  f"M_LR/M {res[dtm][-1][0]:.5f}, bound {res[dtm][-1][1]:.5f}, budget {r.mass_budget_error:.1e}")
            assert abs(r.mass_budget_error) < 1e-14
            assert len(r.spheres) + r.counters["merges"] + len(r.escaped) == len(s)  # every sphere accounted for
    (a, ba), (b, bb) = (np.mean(res[10.0], axis=0), np.mean(res[5.0], axis=0))
    sd = np.std([m for m, _ in res[10.0]], ddof=1), np.std([m for m, _ in res[5.0]], ddof=1)
    print(f"halving the step: mean M_LR {a:.4f} vs {b:.4f} (sd {sd[0]:.4f}, {sd[1]:.4f}): {abs(a / b - 1):.2e}; "
          f"bound {abs(ba / bb - 1):.2e}")
    assert abs(a / b - 1) < 0.005
    assert abs(ba / bb - 1) < 0.01


def test_overlap_cascade_completes_within_one_step():
    # five equal spheres at rest in a row 0.5 r apart (every pair overlaps, and every merger
    # overlaps the rest): every pair is bound and no merger spins, so all of them merge. One step:
    # with the cascade one sphere is left; with one event per sphere per step (cascade 1) the
    # matching merges (1,2) and (3,4) and three are left
    r, rho = 100.0, 2700.0
    m = 4.0 / 3.0 * np.pi * r**3 * rho
    x = np.array([[0.5 * r * k, 0.0, 0.0] for k in range(5)])
    s = Spheres(x=x, v=np.zeros((5, 3)), m=np.full(5, m), r=np.full(5, r))
    kw = dict(gravity=None, dt=1.0, escape_radius=1e9, escape_early=False)
    one = run_reaccumulation(s, 1.0, merge=dict(f_v=4.0, overlap="pass"), **kw)
    old = run_reaccumulation(s, 1.0, merge=dict(f_v=4.0, overlap="pass", cascade=1), **kw)
    assert one.steps == 1 and old.steps == 1
    assert len(old.spheres) == 3 and old.counters["overlap_merges"] == 2
    f = one.spheres
    assert len(f) == 1 and one.counters["overlap_merges"] == 4 and f.id[0] == 1
    assert abs(f.m[0] / (5 * m) - 1) < 1e-15
    assert abs(f.r[0] / (5 ** (1 / 3) * r) - 1) < 1e-14  # volume conserved
    assert np.allclose(f.x[0], [1.0 * r, 0, 0], rtol=0, atol=1e-12 * r)  # at the centre of mass
    assert np.abs(f.v).max() == 0.0 and np.abs(f.omega).max() == 0.0


KW = dict(gravity=None, escape_radius=1e9, escape_early=False)


def test_two_bounces_within_one_step_follow_the_exact_ballistic_sequence():
    # equal spheres (r = 1 m, no gravity, far too fast to merge) on the x axis: A (1 m/s) hits B
    # at rest 1 s into the second step, B (now 0.75 m/s, e_n = 0.5) hits C 0.667 s later, within
    # the same 2.5-s step. With the event queue both bounces happen in that step and the
    # positions after it are the exact event-driven ones; with one event per sphere per step
    # (cascade 1) the second is found only after B has run into C
    r, m = 1.0, 1.0
    x = np.array([[-5.5, 0, 0], [0.0, 0, 0], [2.5, 0, 0]])
    v = np.array([[1.0, 0, 0], [0, 0, 0], [0, 0, 0]])
    s = Spheres(x=x, v=v, m=np.full(3, m), r=np.full(3, r))
    res = run_reaccumulation(s, 5.0, merge=dict(f_v=4.0, normal=0.5, tangential=1.0), dt=2.5, **KW)
    assert res.steps == 2 and res.counters["bounces"] == 2 and res.counters["merges"] == 0
    # after the second step (t = 5 s): A -3 + 1 x 1 + 0.25 x 1.5; B 0.75 x 0.667 + 0.1875 x 0.833;
    # C 2.5 + 0.5625 x 0.833
    assert np.allclose(res.spheres.x[:, 0], [-1.625, 0.65625, 2.96875], rtol=0, atol=1e-12)
    assert np.allclose(res.spheres.v[:, 0], [0.25, 0.1875, 0.5625], rtol=0, atol=1e-14)
    old = run_reaccumulation(s, 5.0, merge=dict(f_v=4.0, normal=0.5, tangential=1.0, cascade=1), dt=2.5, **KW)
    # there B runs 0.83 s into C before the second bounce is found, at the end of the step
    assert old.counters["bounces"] == 2 and np.abs(old.spheres.x[:, 0] - res.spheres.x[:, 0]).max() > 0.1


def test_a_large_body_takes_every_sphere_that_hits_it_within_the_step():
    # a 1-km sphere at rest; four 10-m spheres approach it from four sides at 0.1 m/s (well below
    # the pair escape speed, 1.2 m/s) and touch it at 1, 2, 3 and 4 s into the second 5-s step.
    # All four merge in that step (the event queue); with one event per sphere per step only the
    # first does in that step (and one more, caught late, in the next)
    R, r, rho = 1000.0, 10.0, 2700.0
    M, m = 4 / 3 * np.pi * R**3 * rho, 4 / 3 * np.pi * r**3 * rho
    u = 0.1
    dirs = np.array([[1, 0, 0], [-1, 0, 0], [0, 1, 0], [0, -1, 0]], float)
    gaps = u * (5.0 + np.array([1.0, 2.0, 3.0, 4.0]))  # first step free, then contact at 1..4 s
    x = np.vstack([[0, 0, 0], dirs * (R + r + gaps)[:, None]])
    v = np.vstack([[0, 0, 0], -u * dirs])
    s = Spheres(x=x, v=v, m=np.r_[M, np.full(4, m)], r=np.r_[R, np.full(4, r)])
    res = run_reaccumulation(s, 10.0, merge=dict(f_v=4.0), dt=5.0, **KW)
    assert len(res.spheres) == 1 and res.counters["merges"] == 4 and res.counters["overlap_merges"] == 0
    P0, P1 = (s.m[:, None] * s.v).sum(0), (res.spheres.m[:, None] * res.spheres.v).sum(0)
    assert abs(res.spheres.m[0] / s.mass - 1) < 1e-15 and np.linalg.norm(P1 - P0) < 1e-12 * m * u
    old = run_reaccumulation(s, 10.0, merge=dict(f_v=4.0, cascade=1), dt=5.0, **KW)
    assert len(old.spheres) == 3 and old.counters["merges"] == 2  # one per step (the next one caught late)


def test_a_receding_overlap_is_judged_by_the_overlap_rule_whatever_the_step():
    # two equal spheres (r = 100 m, basalt) overlapping by 0.9 m and receding at 5 cm/s (below
    # the pair escape speed over f_v: 4 x 0.05^2 < 0.0151 m^2/s^2): the method's rule merges them
    # at the first look (after the first step). The former rule left a receding pair alone if it
    # would be apart within two steps, so the answer depended on the step (a 10-s step let this
    # pair go, a 1-s step merged it)
    r, rho = 100.0, 2700.0
    m = 4 / 3 * np.pi * r**3 * rho
    for dt in (1.0, 10.0):
        s = Spheres(x=[[0, 0, 0], [199.1, 0, 0]], v=[[0, 0, 0], [0.05, 0, 0]], m=np.full(2, m), r=np.full(2, r))
        res = run_reaccumulation(s, 2 * dt, merge=dict(f_v=4.0), dt=dt, **KW)
        assert len(res.spheres) == 1 and res.counters["overlap_merges"] == 1, dt
    # within the allowed overlap (relative 1e-4, OpenSPH's collision.allowed_overlap 0.01) a
    # receding pair is a contact that is ending: nothing happens
    s = Spheres(x=[[0, 0, 0], [2 * r * (1 - 1e-6), 0, 0]], v=[[0, 0, 0], [1e-3, 0, 0]], m=np.full(2, m), r=np.full(2, r))
    res = run_reaccumulation(s, 20.0, merge=dict(f_v=4.0), dt=10.0, **KW)
    assert len(res.spheres) == 2 and res.counters["merges"] == 0 and res.counters["bounces"] == 0
