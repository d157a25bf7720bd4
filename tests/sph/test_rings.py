"""Validation: colliding rubber rings (Monaghan 2000; Gray, Monaghan & Swift 2001; REFERENCE
section 9) — the tensile instability and Monaghan's artificial stress.

Two elastic annuli (inner radius 3, outer 4, centres x = -+5, rho0 1, `linear` material c0 1,
shear modulus 0.22) approach at +-0.059 (first contact at t = 16.9), AV alpha 1 beta 2. With the
artificial stress (eps 0.3, n 4) they bounce and separate; without it they tear and clump.

Choices made to fit the test budget, and why:
- spacing 0.15 (the reference uses 0.075): 6.7 particles across the ring wall, 4 layers in z
  (thickness 0.6, free top and bottom faces): 7904 particles;
- h = 1.7 x spacing, not the default 1.3: with 1.3 the bent rings crack at the most stretched
  outer fibres during the contact even with artificial stress (t ~ 55; with 1.5, in a plane-strain
  variant, at t ~ 99 just after the rebound): the nearest neighbours then sit beyond the cubic
  spline's inflection point q = 2/3, where tension is unstable. With 2.0 the pairing instability
  of the cubic spline sets in. With 1.7 the rings bounce and come apart intact;
- the run takes t = 170: the contact lasts from t = 16.9 to t ~ 155 (the rings flatten to about
  half their width; the n = 2 ovalisation mode of these rings has a period ~120).
Outcome checked: each ring's centre-of-mass velocity reverses (to more than half the approach
speed; measured 0.77), friends-of-friends (linking length 1.5 spacings, scipy cKDTree) finds each
ring's own particles in exactly one group at all times and exactly 2 bodies, the two rings,
before contact and at the end; total momentum is conserved to round-off; the minimum pair
distance stays above 0.4 spacings (measured 0.46). Without artificial stress the same check
fails: the rings tear at t ~ 95 into pieces that clump (minimum pair distance 0.1 spacing) and
the centres of mass barely reverse (0.15 of the approach speed by t = 170 in a full run).
The total energy (kinetic + internal) is printed, not asserted: with the correction tensor the
stress power uses the corrected velocity gradient while the momentum equation is the standard
one, so the standard energy scheme is not conservative on these thin bodies, which are within
2h of a free surface everywhere (measured: up to +28 % during the contact, -1 % at the end).
"""
import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

import pyrotsph
from pyrotsph.particles import Particles
from pyrotsph.engine.sph_setup import gather, setup_sph

DP, NZ, ETA = 0.15, 4, 1.7
V0, T_END, T_CONTACT = 0.059, 170.0, 16.9
MATERIAL = ("linear", {"rho0": 1.0, "c0": 1.0, "shear": 0.22})


def _ring(cx):
    n = int(np.ceil(4.0 / DP)) + 1
    g = np.arange(-n, n + 1) * DP
    X, Y = np.meshgrid(g, g, indexing="ij")
    X, Y = X.ravel(), Y.ravel()
    keep = (np.hypot(X, Y) >= 3.0) & (np.hypot(X, Y) <= 4.0)
    X, Y = X[keep], Y[keep]
    z = (np.arange(NZ) - (NZ - 1) / 2.0) * DP
    return np.column_stack([np.tile(X + cx, NZ), np.tile(Y, NZ), np.repeat(z, len(X))])


def _fof(x, link=1.5 * DP):
    """Friends-of-friends group sizes (largest first)."""
    pairs = cKDTree(x).query_pairs(link, output_type="ndarray")
    a = sp.coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(x), len(x)))
    _, labels = connected_components(a, directed=False)
    return np.sort(np.bincount(labels))[::-1]


def collide(astress, stop_on_tear=False):
    x1, x2 = _ring(-5.0), _ring(5.0)
    n1 = len(x1)
    x = np.vstack([x1, x2])
    v = np.zeros_like(x)
    v[:n1, 0], v[n1:, 0] = V0, -V0
    typ = np.r_[np.ones(n1, int), np.full(len(x2), 2)]
    p = Particles(x=x, m=DP**3, h=ETA * DP, rho=1.0, v=v, type=typ)
    pair = {"av": (1.0, 2.0)}
    if astress:
        pair.update({"astress": (0.3, 4), "astress_eta": ETA})  # W(dp) with dp = h / ETA
    lmp = pyrotsph.new_lammps()
    hist = []
    m = p.m
    try:
        setup_sph(lmp, p, [-30.0, -15.0, -4.0], [30.0, 15.0, 4.0], pair=pair,
                  materials={1: MATERIAL, 2: MATERIAL})
        lmp.command("run 0")
        e0 = 0.5 * np.sum(m[:, None] * v * v)
        while True:
            lmp.command("run 200 pre no post no")
            t = lmp.extract_global("atime")
            X, V, e = gather(lmp, "x"), gather(lmp, "v"), gather(lmp, "d_e")
            r1, r2 = _fof(X[:n1]), _fof(X[n1:])
            hist.append(dict(
                t=t, v1=V[:n1, 0].mean(), v2=V[n1:, 0].mean(), groups=_fof(X),
                pieces=max(len(r1), len(r2)),
                momentum=np.abs(np.sum(m[:, None] * V, axis=0)).max() / (np.sum(m) * V0),
                dmin=cKDTree(X).query(X, k=2)[0][:, 1].min() / DP,
                energy=(np.sum(m * e) + 0.5 * np.sum(m[:, None] * V * V)) / e0 - 1.0))
            if t >= T_END or (stop_on_tear and hist[-1]["pieces"] > 1):
                break
    finally:
        lmp.close()
    return hist


def bounced(hist):
    """The success criterion: separated into exactly 2 bodies, each ring in one piece all along,
    centre-of-mass velocities reversed to more than half the approach speed."""
    end = hist[-1]
    return (len(end["groups"]) == 2 and max(h["pieces"] for h in hist) == 1
            and end["v1"] < -0.5 * V0 and end["v2"] > 0.5 * V0)


def _report(name, hist):
    end = hist[-1]
    print(f"\n{name}: t_end {end['t']:.1f}, FoF bodies at end {len(end['groups'])} "
          f"{list(end['groups'][:4])}, most pieces of one ring {max(h['pieces'] for h in hist)}, "
          f"COM vx {end['v1']:+.4f} / {end['v2']:+.4f} (approach +-{V0}), min pair distance "
          f"{min(h['dmin'] for h in hist):.3f} dp, max |P|/(M v0) {max(h['momentum'] for h in hist):.1e}, "
          f"energy change: largest {max((h['energy'] for h in hist), key=abs):+.3f}, at end {end['energy']:+.3f}")


def test_rings_bounce_with_artificial_stress():
    hist = collide(astress=True)
    _report("with artificial stress", hist)
    before = [h for h in hist if h["t"] < T_CONTACT - 2.0]
    assert before and all(len(h["groups"]) == 2 for h in before)
    assert max(h["momentum"] for h in hist) < 1e-12
    assert min(h["dmin"] for h in hist) > 0.4
    assert bounced(hist)
    # the two final bodies are the two rings
    assert list(hist[-1]["groups"]) == [len(_ring(0.0))] * 2


def test_rings_tear_without_artificial_stress():
    hist = collide(astress=False, stop_on_tear=True)
    _report("without artificial stress (negative control)", hist)
    assert max(h["momentum"] for h in hist) < 1e-12
    assert not bounced(hist)
