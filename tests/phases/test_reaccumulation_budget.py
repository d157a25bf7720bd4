"""The N-body phase's angular-momentum budget, escapers included, to round-off.

A cold rotating cloud with a velocity dispersion (so spheres merge and bounce) and a few fast
spheres thrown out on unbound orbits with a tangential velocity (so they carry angular momentum
away). Direct gravity (central pair forces: velocity Verlet conserves L exactly up to round-off),
mergers and frictionless bounces conserve L (orbital + spins, I = 0.4 m r^2), and a sphere that
escapes takes its L with it: L(live spheres, spins included) + L(escaped, at their removal) = L(0)
at the end, to round-off of the sum of |m x x v| + |I omega| (the scale of the additions).
"""
import numpy as np
import pytest

from pyrotsph.phases.handoff import Spheres
from pyrotsph.phases.nbody import cold_cloud, run_reaccumulation

G, RHO = 6.674e-11, 2700.0


def scale_of(s: Spheres):
    return (np.linalg.norm(s.m[:, None] * np.cross(s.x, s.v), axis=1).sum()
            + np.linalg.norm((0.4 * s.m * s.r**2)[:, None] * s.omega, axis=1).sum())


@pytest.fixture(scope="module")
def cloud_run():
    n, r = 150, 100.0
    Rc = r * (n / 0.1) ** (1 / 3)
    c = cold_cloud(n, Rc, r, RHO, spin=(0.0, 0.0, 2e-4), seed=21)
    rng = np.random.default_rng(4)
    v = c.v + rng.normal(scale=0.1, size=c.v.shape)  # about the mutual escape speed: merges and bounces
    omega = rng.normal(scale=1e-4, size=(n, 3))  # spins, so that their share of L is tested too
    # six spheres thrown out from just outside the cloud, radially and tangentially (5 and 1 m/s;
    # the escape speed there is 0.4 m/s)
    ang = np.arange(6) * np.pi / 3
    xo = 1.3 * Rc * np.stack([np.cos(ang), np.sin(ang), 0.3 * np.cos(3 * ang)], 1)
    vo = 5.0 * xo / np.linalg.norm(xo, axis=1)[:, None] + np.cross([0.0, 0.0, 1.0], xo) / (1.3 * Rc)
    s = Spheres(x=np.vstack([c.x, xo]), v=np.vstack([v, vo]), m=np.full(n + 6, c.m[0]), r=np.full(n + 6, r),
                omega=np.vstack([omega, rng.normal(scale=1e-4, size=(6, 3))]))
    L0, scale = s.angular_momentum(), scale_of(s)
    res = run_reaccumulation(s, 1500.0, gravity="direct", chunk=50, escape_radius=3.0 * Rc)
    return s, res, L0, scale


def test_angular_momentum_budget_with_escapers(cloud_run):
    s, res, L0, scale = cloud_run
    esc = res.escaped
    L_live = res.spheres.angular_momentum()
    L_esc = esc.spheres().angular_momentum() if len(esc) else np.zeros(3)
    err = np.linalg.norm(L_live + L_esc - L0)
    print(f"{res.steps} steps, {len(res.spheres)} left, {len(esc)} escaped (L {np.linalg.norm(L_esc):.3e}), "
          f"counters {res.counters}; |L0| {np.linalg.norm(L0):.3e}, scale {scale:.3e}; "
          f"|L_live + L_esc - L0| / scale {err / scale:.2e}; without the escapers {np.linalg.norm(L_live - L0) / scale:.2e}")
    assert len(esc) >= 6 and res.counters["merges"] > 0 and res.counters["bounces"] > 0
    # the escapers carry a share of L far above round-off: leaving them out fails the budget
    assert np.linalg.norm(L_esc) > 1e-3 * scale
    assert err < 1e-13 * scale
