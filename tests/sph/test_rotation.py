"""Validation: rigid rotation of an elastic body (shared/REFERENCE.md section 9, "Rotating elastic
body").

1. With the correction tensor, the SPH velocity gradient of v = omega x r is exactly the spin
   tensor: zero strain rate (d_divv, d2_dS) to round-off, and for a pre-stressed body the stress
   rate is the pure Jaumann co-rotation Omega S - S Omega. Without the correction the surface
   particles see a spurious shear rate (a negative control).
2. A basalt sphere (R = 100 m, about 1000 particles, no gravity) spun at omega R = 0.05 c keeps
   |L| to 1e-3 over one full rotation (about 2700 CFL steps), with the rotation period and the
   mean radius within 1 %. The centrifugal stress rho omega^2 R^2 = 6.7e7 Pa is 2 % of the von
   Mises strength Y0 = 3.5e9 Pa, so the body stays elastic. Without the correction the spurious
   surface shear builds stress that torques the body: |L| drifts by O(1) within a quarter turn.
"""
import math

import numpy as np
import pytest

import pyrotsph
from pyrotsph.particles import sphere
from pyrotsph.engine.sph_setup import gather, setup_sph

R = 100.0  # [m]
RHO0 = 2700.0
C_BULK = math.sqrt(2.67e10 / RHO0)
MU = 2.27e10
OMEGA = 0.05 * C_BULK / R  # [rad/s]; period 4.0 s
BASALT = ("basalt", {"fracture": "none"})


def _spinning_sphere(n=1000, S0=None):
    p = sphere(R, n, RHO0)
    p.v = np.cross(np.array([0.0, 0.0, OMEGA]), p.x)
    if S0 is not None:
        p.S = np.tile(np.asarray(S0, float), (len(p), 1))
    return p


def _setup(p, correction=True):
    lmp = pyrotsph.new_lammps()
    setup_sph(lmp, p, [-3 * R] * 3, [3 * R] * 3, pair={"correction": correction},
              materials={1: BASALT})
    return lmp


def _run0(p, correction):
    lmp = _setup(p, correction)
    lmp.command("run 0")
    out = gather(lmp, "d_divv"), gather(lmp, "d2_dS")
    lmp.close()
    return out


def test_rigid_rotation_has_zero_strain_rate():
    p = _spinning_sphere()
    scale = 2.0 * MU * OMEGA  # stress rate of a strain rate omega [Pa/s]
    divv_c, dS_c = _run0(p, True)
    divv_u, dS_u = _run0(p, False)
    # corrected: zero to round-off
    assert np.abs(divv_c).max() < 1e-12 * OMEGA
    assert np.abs(dS_c).max() < 1e-12 * scale
    # uncorrected: tr(Omega M) = 0 for any symmetric M, so div v is still zero ...
    assert np.abs(divv_u).max() < 1e-12 * OMEGA
    # ... but the symmetric part of Omega M is not: the surface shears spuriously
    worst = np.abs(dS_u).max() / scale
    print(f"\nrigid rotation: max |dS|/(2 mu omega) corrected {np.abs(dS_c).max() / scale:.2e}, "
          f"uncorrected {worst:.3f}")
    assert worst > 0.05


def test_prestressed_rotation_is_pure_jaumann():
    # a uniform deviatoric stress carried by a rigid rotation about z: dS/dt = Omega S - S Omega
    S0 = np.array([1e7, -4e6, -6e6, 3e6, -2e6, 5e6])  # traceless, Voigt xx yy zz xy xz yz [Pa]
    p = _spinning_sphere(S0=S0)
    _, dS = _run0(p, True)
    Sf = np.array([[S0[0], S0[3], S0[4]], [S0[3], S0[1], S0[5]], [S0[4], S0[5], S0[2]]])
    Om = np.array([[0.0, -OMEGA, 0.0], [OMEGA, 0.0, 0.0], [0.0, 0.0, 0.0]])  # (L - L^T)/2
    J = Om @ Sf - Sf @ Om
    expect = np.array([J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]])
    assert np.abs(dS - expect).max() < 1e-10 * np.abs(S0).max() * OMEGA


def _spin(correction, turns, n=1000):
    """Run a spinning sphere for `turns` nominal periods 2 pi/omega; return the history of
    (t, swept angle, |L|/|L0| - 1, <|r - r_com|>/<...>_0 - 1)."""
    p = _spinning_sphere(n)
    lmp = _setup(p, correction)
    m = p.m

    def state():
        x, v = gather(lmp, "x"), gather(lmp, "v")
        xc = x - np.average(x, axis=0, weights=m)
        return np.sum(m[:, None] * np.cross(xc, v), axis=0), xc

    L0, xc = state()
    r0 = np.linalg.norm(xc, axis=1).mean()
    far = np.hypot(xc[:, 0], xc[:, 1]) > 0.3 * R  # azimuth well defined
    phi = np.arctan2(xc[:, 1], xc[:, 0])
    swept = np.zeros(len(m))
    hist = [(0.0, 0.0, 0.0, 0.0)]
    try:
        while hist[-1][0] < turns * 2 * np.pi / OMEGA:
            lmp.command("run 50 pre no post no")
            L, xc = state()
            phi_new = np.arctan2(xc[:, 1], xc[:, 0])
            swept += np.angle(np.exp(1j * (phi_new - phi)))
            phi = phi_new
            hist.append((lmp.extract_global("atime"), swept[far].mean(),
                         np.linalg.norm(L) / np.linalg.norm(L0) - 1.0,
                         np.linalg.norm(xc, axis=1).mean() / r0 - 1.0))
    finally:
        lmp.close()
    return np.array(hist)


@pytest.fixture(scope="module")
def corrected_turn():
    return _spin(True, 1.02)  # a little past one turn, to interpolate the period


def test_rotating_sphere_one_turn(corrected_turn):
    h = corrected_turn
    period = np.interp(2 * np.pi, h[:, 1], h[:, 0])
    dL = np.abs(h[:, 2]).max()
    dr = np.abs(h[:, 3]).max()
    print(f"\nrotation with correction: max |dL|/L {dL:.2e}, period/(2 pi/omega) "
          f"{period * OMEGA / (2 * np.pi):.5f}, max mean-radius change {dr:.2e}")
    assert dL < 1e-3
    assert abs(period * OMEGA / (2 * np.pi) - 1.0) < 0.01
    assert dr < 0.01


def test_rotating_sphere_without_correction_drifts(corrected_turn):
    # negative control over a quarter turn (enough: the spurious shear torques the body at once)
    h_u = _spin(False, 0.25)
    h_c = corrected_turn[corrected_turn[:, 0] <= h_u[-1, 0]]
    dL_c = np.abs(h_c[:, 2]).max()
    dL_u = np.abs(h_u[:, 2]).max()
    print(f"\nquarter turn: max |dL|/L corrected {dL_c:.2e}, uncorrected {dL_u:.2e}")
    assert dL_u > 100 * dL_c
    assert dL_u > 1e-2


# --- the co-rotating frame (fix rotsph/frame), issue 12 item 2 --------------------------------
from pyrotsph.frames import to_corotating, to_inertial  # noqa: E402
from pyrotsph.engine.lmp import num  # noqa: E402
from pyrotsph.particles import Particles  # noqa: E402


def _nums(*a):
    return " ".join(num(x) for x in a)

W_FRAME = np.array([0.3, -0.2, 0.5])  # [rad/s], off every axis


def _isolated(x, v, h=10.0):
    """Particles far from each other (no SPH interaction): only the frame forces act."""
    return Particles(x=np.asarray(x, float), m=np.linspace(1.0, 2.0, len(x)) * 1e3, h=h, rho=RHO0,
                     v=np.asarray(v, float))


def test_frame_force_is_centrifugal_plus_coriolis(tmp_path):
    rng = np.random.default_rng(3)
    x = rng.uniform(-50, 50, (4, 3)) + np.arange(4)[:, None] * 300.0  # far apart: h = 10 m
    v = rng.uniform(-20, 20, (4, 3))
    p = _isolated(x, v)
    origin = np.array([10.0, -5.0, 3.0])
    lmp = pyrotsph.new_lammps()
    try:
        setup_sph(lmp, p, [-1000] * 3, [2000] * 3, materials={1: BASALT}, datafile=str(tmp_path / "f.data"))
        lmp.command("atom_modify sort 0 0.0")  # a few far-apart atoms: no sorting bins
        lmp.command("run 0")
        f0 = gather(lmp, "f")  # SPH forces alone (none: the particles are isolated)
        lmp.command(f"fix frame all rotsph/frame omega {_nums(*W_FRAME)} origin {_nums(*origin)}")
        lmp.command("run 0")
        f = gather(lmp, "f")
    finally:
        lmp.close()
    assert np.abs(f0).max() == 0.0
    m = p.m[:, None]
    expect = -m * np.cross(W_FRAME, np.cross(W_FRAME, x - origin)) - 2.0 * m * np.cross(W_FRAME, v)
    np.testing.assert_allclose(f, expect, rtol=1e-13, atol=1e-13 * np.abs(expect).max())


def _free_flight(frame_fix: str, t_end: float, tmp_path):
    """Particles moving freely in the inertial frame, integrated in the co-rotating frame;
    returns (inertial start x, inertial start v, inertial x at t_end)."""
    xi = np.array([[30.0, 0.0, 0.0], [0.0, -40.0, 10.0], [200.0, 200.0, 0.0]])
    vi = np.array([[0.0, 15.0, 2.0], [-10.0, 0.0, 0.0], [5.0, -5.0, 5.0]])
    xr, vr = to_corotating(xi, vi, W_FRAME)
    lmp = pyrotsph.new_lammps()
    try:
        setup_sph(lmp, _isolated(xr, vr), [-500] * 3, [500] * 3, materials={1: BASALT},
                  integrate={"dtmax": 1e-3}, datafile=str(tmp_path / "free.data"))
        lmp.command("atom_modify sort 0 0.0")
        if frame_fix:
            lmp.command(frame_fix)
        lmp.command(f"fix_modify integrate tstop {num(t_end)}")
        while lmp.extract_global("atime") < t_end * (1 - 1e-12):
            lmp.command("run 100000 pre yes post no")
        t = lmp.extract_global("atime")
        x, v = gather(lmp, "x"), gather(lmp, "v")
    finally:
        lmp.close()
    xe, _ = to_inertial(x, v, W_FRAME, t)
    return xi, vi, xe, t


def test_free_particle_moves_straight_in_the_inertial_frame(tmp_path):
    """Over 1/|omega| (the frame turns by 1 rad) a free particle integrated in the co-rotating
    frame, transformed back, is on its straight inertial line: to 1e-5 of the distance flown.
    Without the frame forces it is off by O(1) (negative control)."""
    w = np.linalg.norm(W_FRAME)
    fix = f"fix frame all rotsph/frame omega {_nums(*W_FRAME)}"
    xi, vi, xe, t = _free_flight(fix, 1.0 / w, tmp_path)
    assert t == pytest.approx(1.0 / w, rel=1e-12)
    straight = xi + vi * t
    scale = np.linalg.norm(vi, axis=1) * t + np.linalg.norm(xi, axis=1) * 1.0  # flown + swept [m]
    err = np.linalg.norm(xe - straight, axis=1) / scale
    print(f"\nfree flight over 1/omega: relative error {err.max():.2e}")
    assert err.max() < 1e-5
    _, _, xe0, _ = _free_flight("", 1.0 / w, tmp_path)
    assert (np.linalg.norm(xe0 - straight, axis=1) / scale).min() > 0.1


def _one_rotation(frame: bool, tmp_path, n=300):
    """The basalt sphere spun at OMEGA for one rotation (4 s): in the inertial frame (spinning)
    or at rest in the co-rotating frame. Returns the inertial x, v at the start and the end."""
    w = np.array([0.0, 0.0, OMEGA])
    period = 2 * np.pi / OMEGA
    p = sphere(R, n, RHO0) if frame else _spinning_sphere(n)
    lmp = pyrotsph.new_lammps()
    try:
        setup_sph(lmp, p, [-3 * R] * 3, [3 * R] * 3, materials={1: BASALT},
                  datafile=str(tmp_path / f"rot{int(frame)}.data"))
        if frame:
            lmp.command(f"fix frame all rotsph/frame omega 0 0 {num(OMEGA)}")
        lmp.command(f"fix_modify integrate tstop {num(period)}")
        while lmp.extract_global("atime") < period * (1 - 1e-12):
            lmp.command("run 100000 pre yes post no")
        t = lmp.extract_global("atime")
        x, v = gather(lmp, "x"), gather(lmp, "v")
    finally:
        lmp.close()
    assert t == pytest.approx(period, rel=1e-12)
    if frame:
        return to_inertial(p.x, p.v, w, 0.0), to_inertial(x, v, w, t), p.m
    return (p.x, p.v), (x, v), p.m


def test_corotating_target_at_rest_for_one_rotation_matches_the_spinning_one(tmp_path):
    """The basalt sphere at rest in a frame co-rotating at OMEGA and the same sphere spinning in
    the inertial frame, one rotation each: the same motion (both breathe elastically under the
    centrifugal load, about 5 % of omega R, and lag by the same angle). In the inertial frame:
    positions agree to 1e-3 R, velocities to 1e-2 omega R, |L| is kept to 1e-3 (rigid-rotation
    test above) and the mean radius to 1 %."""
    (x0, v0), (xc, vc), m = _one_rotation(True, tmp_path)
    _, (xi, vi), _ = _one_rotation(False, tmp_path)
    L = lambda x, v: np.linalg.norm((m[:, None] * np.cross(x, v)).sum(0))
    dx = np.abs(xc - xi).max() / R
    dv = np.sqrt((m * ((vc - vi) ** 2).sum(1)).sum() / m.sum()) / (OMEGA * R)
    dL = L(xc, vc) / L(x0, v0) - 1
    dr = np.linalg.norm(xc, axis=1).mean() / np.linalg.norm(x0, axis=1).mean() - 1
    print(f"\nco-rotating vs inertial, one rotation: max |dx|/R {dx:.2e}, rms |dv|/(omega R) {dv:.2e}, "
          f"co-rotating |L|/|L0| - 1 {dL:.2e}, mean radius {dr:.2e}")
    assert dx < 1e-3
    assert dv < 1e-2
    assert abs(dL) < 1e-3
    assert abs(dr) < 0.01
