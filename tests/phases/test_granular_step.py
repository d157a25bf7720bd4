"""The granular phase's time step (pyrotsph.phases.granular.contact_step, docs/granular.md "Time
step"): the stiffest active or imminent contact's time over steps_per_contact and the free flight
of the fastest sphere against the neighbour skin, chosen before every chunk; halving it leaves
the largest aggregate's mass, shape and porosity where they were (issue 25)."""
import math

import numpy as np
import pytest

from pyrotsph.family.aggregates import aggregates
from pyrotsph.phases.granular import contact_step, contact_time, run_granular, separate
from pyrotsph.phases.handoff import Spheres
from pyrotsph.phases.nbody import cold_cloud, fragment_cloud
from pyrotsph.scene import Granular

RHO = 2700.0
G = 6.674e-11


def test_contact_time_of_a_head_on_pair_and_of_a_resting_one():
    """Two equal spheres touching and approaching at w: the rule's t_c is pi sqrt(m*/k) at the
    Hertz peak overlap, pi / (2.9432 sqrt(15/8)) = 0.7795 of Hertz's contact time 2.94 d_max / w;
    receding (or at rest and apart) they set no contact limit; a pair pressed by an overlap d at
    rest has pi sqrt(m*/k(d))."""
    r, w, E, nu = 10.0, 1.0, 1e9, 0.25
    m = 4 / 3 * math.pi * r**3 * RHO
    s = Spheres(x=[[-r, 0, 0], [r, 0, 0]], v=[[w / 2, 0, 0], [-w / 2, 0, 0]], m=[m, m], r=[r, r])
    rule = contact_step(s, E, nu, 30.0, dt_max=1e9)
    assert rule["t_contact"] / contact_time(r, RHO, w, E, nu) == pytest.approx(math.pi / (2.9432 * math.sqrt(15 / 8)),
                                                                                rel=1e-4)
    assert rule["dt_contact"] == pytest.approx(rule["t_contact"] / 30.0, rel=1e-14)
    away = Spheres(x=s.x, v=-s.v, m=[m, m], r=[r, r])
    assert math.isinf(contact_step(away, E, nu, 30.0)["dt_contact"])
    d = 1e-3 * r
    pressed = Spheres(x=[[-r + d / 2, 0, 0], [r - d / 2, 0, 0]], v=0, m=[m, m], r=[r, r])
    e_star = E / (2 * (1 - nu**2))
    k = 2 * e_star * math.sqrt(0.5 * r * d)
    assert contact_step(pressed, E, nu, 30.0)["t_contact"] == pytest.approx(math.pi * math.sqrt(0.5 * m / k), rel=1e-9)


def test_free_flight_and_the_fast_early_phase():
    """A body with ejecta, ten of them at 300 m/s: while these are about, the step is the free
    flight of the fastest sphere against the skin (skin / 2 v_max, the skin at most half a median
    radius), far below the contact limit; the receding unbound ejecta leave within the first
    chunks (beyond 2 r90) and the step becomes the contacts' (the hard-sphere rule 0.05 r / |v|
    of the former step, 0.05 s, would hold until they reached the escape radius)."""
    s = fragment_cloud(200, 2000.0, ejecta_fraction=0.3, v_max=20.0, period_h=5.0, seed=1)
    fast = np.argsort(np.linalg.norm(s.v, axis=1))[-10:]
    s.v[fast] *= 300.0 / np.linalg.norm(s.v[fast], axis=1)[:, None]
    res = run_granular(s, 100.0, granular=Granular(max_overlap=0.03, steps_per_contact=15), gravity="direct")
    h = res.history
    first, last = h[0], h[-2]  # (the last chunk is shortened to end at t_end)
    # measured: 0.18-0.19 s while the fast ones are near the body (their imminent contacts and
    # their flight), 0.26-0.31 s once they are out (the flight against the largest skin,
    # 0.5 r_med rounded up), 0.62-0.68 s once they have left (from 45 s on: the body's contacts)
    rounded = lambda x, t: t / 2 ** (1 / 16) < x["dt"] <= t  # the step: rounded down to 1/16 octave
    assert rounded(first, min(first["dt_flight"], first["dt_contact"])) and first["steps"] <= 5
    r_med = float(np.median(separate(s).r))  # the skin: at most 0.5 r_med, rounded up to half an octave
    assert any(rounded(x, x["dt_flight"]) and x["dt_flight"] < x["dt_contact"] and
               0.5 * r_med <= x["skin"] <= 0.5 * r_med * 2**0.5 for x in h)
    assert rounded(last, last["dt_contact"]) and last["dt_contact"] <= last["dt_flight"]
    assert last["dt"] > 2 * first["dt"] and len(res.escaped) >= 9
    v_max = float(np.max(np.linalg.norm(s.v - s.momentum / s.mass, axis=1)))
    assert res.t / res.steps > 5 * 0.05 * float(separate(s).r.min()) / v_max  # the former cap


def _observables(s, **kw):
    res = run_granular(s, 5000.0, granular=Granular(max_overlap=0.03, steps_per_contact=15), gravity="direct", **kw)
    f = res.spheres
    agg, _ = aggregates(f.m, f.x, f.v, f.r, f.omega)
    return np.array([agg.mass[0] / s.mass, *agg.axis_ratios[0], agg.porosity[0]]), res


def test_halving_the_step_leaves_the_largest_aggregate_in_place():
    """A hand-off-like cloud (a 2 km lattice body spinning with 5 h, 30 % of the spheres as ejecta
    at 0.3 v_esc..20 m/s; 3 % design overlap, t_c / 15) for 5000 s: fallback, escapes (16-22) and a
    largest aggregate of 0.70-0.74 M. Halving the step (step_scale 0.5) moves the ensemble means
    of M_LR / M, b/a, c/a and the porosity by at most 1 %, 0.005, 0.005, 0.005 (measured on seeds
    1 and 3: M_LR identical, axis ratios within 2e-4, porosity 1e-4, 8,766-9,254 steps at the rule's
    step; seeds 1-4 with the look-ahead before the swept paths of fast spheres: M_LR identical,
    axis ratios within 5e-4; single runs agree as closely as the means).
    Control: a fixed step 10 x the rule's (5 s) flings the body apart (M_LR 0.015)."""
    out = {1.0: [], 0.5: []}
    for seed in (1, 3):
        s = fragment_cloud(200, 2000.0, ejecta_fraction=0.3, v_max=20.0, period_h=5.0, seed=seed)
        for scale in out:
            obs, res = _observables(s, step_scale=scale)
            out[scale].append(obs)
            assert abs(res.mass_budget_error) < 1e-14
            print(f"seed {seed}, step x {scale}: {res.steps} steps, M_LR {obs[0]:.4f}, b/a {obs[1]:.4f}, "
                  f"c/a {obs[2]:.4f}, porosity {obs[3]:.4f}, {len(res.escaped)} escaped")
    a, b = np.mean(out[1.0], axis=0), np.mean(out[0.5], axis=0)
    assert 0.6 < a[0] < 0.8
    assert abs(a[0] / b[0] - 1) <= 0.01
    assert np.all(np.abs(a[1:3] - b[1:3]) <= 0.005) and abs(a[3] - b[3]) <= 0.005
    bad, _ = _observables(fragment_cloud(200, 2000.0, ejecta_fraction=0.3, v_max=20.0, period_h=5.0, seed=1), dt=5.0)
    assert bad[0] < 0.5 * a[0]


def test_gravity_reuse_leaves_the_largest_aggregate_in_place():
    """The gravity field held for reaccumulation.granular.gravity_reuse seconds between
    evaluations and extrapolated linearly in time (default 2 s; the field changes on the
    dynamical time, ~1000 s here). On the step test's cloud (seed 1, tree gravity) M_LR is
    identical with the field of every step, of 2 s and of 20 s, the axis ratios and the porosity
    move by <= 1e-4 (measured; the step test's tolerances 1 %, 0.005, 0.005); 2 s: 2.6 s of wall
    against 6.2 s. Angular momentum: a field only held spins a turning body up (the collapse of
    test_cold_cloud_collapses_into_one_aggregate, 2 s: +2.4e-3 of L); extrapolated, 1.2e-6 at
    2 s (6.0e-8 at 0.5 s, 1.9e-5 at 8 s: second order), momentum still to round-off."""
    s = fragment_cloud(200, 2000.0, ejecta_fraction=0.3, v_max=20.0, period_h=5.0, seed=1)
    obs = {}
    for reuse in (0.0, 2.0, 20.0):
        res = run_granular(s, 5000.0, granular=Granular(max_overlap=0.03, steps_per_contact=15, gravity_reuse=reuse))
        f = res.spheres
        agg, _ = aggregates(f.m, f.x, f.v, f.r, f.omega)
        obs[reuse] = np.array([agg.mass[0] / s.mass, *agg.axis_ratios[0], agg.porosity[0]])
        assert abs(res.mass_budget_error) < 1e-14
    assert 0.6 < obs[0.0][0] < 0.8
    for reuse in (2.0, 20.0):
        assert abs(obs[reuse][0] / obs[0.0][0] - 1) <= 0.01
        assert np.all(np.abs(obs[reuse][1:] - obs[0.0][1:]) <= 0.005)
    # the collapse of test_granular's cold cloud, with the default reuse
    n, r = 300, 100.0
    Rc = r * (n / 0.2) ** (1 / 3)
    c = cold_cloud(n, Rc, r, RHO, spin=(0.0, 0.0, 2e-5), seed=3)
    tff = np.pi / 2 * np.sqrt(Rc**3 / (2 * G * c.mass))
    res = run_granular(c, 2.5 * tff, granular=Granular(max_overlap=0.03, steps_per_contact=15), gravity="direct",
                       chunk=1000)
    L0 = c.angular_momentum()
    assert np.linalg.norm(res.spheres.angular_momentum() - L0) < 2e-6 * np.linalg.norm(L0)
    assert np.linalg.norm(res.spheres.momentum - c.momentum) < 1e-14 * c.mass * math.sqrt(G * c.mass / Rc)


def test_bad_step_arguments():
    s = fragment_cloud(20, 2000.0, seed=1)
    for kw, field in ((dict(step_scale=0.0), "step_scale"), (dict(step_scale=2.0), "step_scale"),
                      (dict(dt_max=-1.0), "dt_max"), (dict(checkpoint_every=-1.0), "checkpoint_every")):
        with pytest.raises(ValueError, match=f"^{field}: "):
            run_granular(s, 1.0, **kw)
