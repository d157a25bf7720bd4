"""fix rotsph/integrate and the pointwise parts of pair_style rotsph/solid against exact solutions:

* dh/dt = (h/3) div v and drho/dt = -rho div v on a uniform expansion v = c x0 (no forces):
  h = h0 (1 + c t), rho = rho0 / (1 + c t)^3 exactly, and the predictor-corrector's error on them
  falls as dt^2;
* the predictor-corrector (and leapfrog) on a harmonic oscillator (fix spring/self): the error
  after one period falls as dt^2;
* the time-step criteria: dt = C min(h/c) where the CFL criterion limits, dt = Ca min sqrt(h/|a|)
  where the acceleration limits, dt = Cd min (|rho| + s_rho)/|drho/dt| where the derivative does;
* von Mises yield limiting with melting: sqrt(3 J2) of S capped at Y0 (1 - u/u_melt)(1 - D).
"""
import math

import numpy as np
import pytest

import pyrotsph
from pyrotsph.particles import Particles, cubic_lattice
from pyrotsph.engine.sph_setup import gather, setup_sph


# ----------------------------------------------------------------------------- uniform expansion
C_EXP = 0.1  # expansion rate [1/s]
T_EXP = 2.0  # h grows by 20 %


def expansion(dt, scheme="pc"):
    dx, nside = 1.0, 6
    x = cubic_lattice([0, 0, 0], [nside * dx] * 3, dx)
    x -= x.mean(0)
    p = Particles(x=x, m=dx**3, h=1.3 * dx, rho=1.0, v=C_EXP * x)  # e = 0: p = 0, c = 0
    lmp = pyrotsph.new_lammps()
    setup_sph(lmp, p, [-30.0] * 3, [30.0] * 3, pair={"strength": False, "correction": True},
              materials={1: ("idealgas", {})}, integrate={"adapt": False, "scheme": scheme}, timestep=dt)
    lmp.command("run 0")
    first = {k: gather(lmp, k) for k in ("d_divv", "d_dh", "d_drho", "radius", "d_rho")}
    lmp.command(f"run {int(round(T_EXP / dt))}")
    t = lmp.get_thermo("time")
    out = {k: gather(lmp, k) for k in ("x", "v", "radius", "d_rho")}
    lmp.close()
    return first, out, t


@pytest.fixture(scope="module")
def expansions():
    return {dt: expansion(dt) for dt in (0.2, 0.1)}


def test_dh_dt_on_uniform_expansion(expansions):
    first, out, t = expansions[0.1]
    assert t == pytest.approx(T_EXP, rel=1e-12)
    # at t = 0: div v = 3c everywhere (correction tensor), dh/dt = h c, drho/dt = -3 c rho
    np.testing.assert_allclose(first["d_divv"], 3 * C_EXP, rtol=1e-10)
    np.testing.assert_allclose(first["d_dh"], first["radius"] * C_EXP, rtol=1e-10)
    np.testing.assert_allclose(first["d_drho"], -3 * C_EXP * first["d_rho"], rtol=1e-10)
    # no force: the velocity field stays v = c x0
    np.testing.assert_allclose(out["v"], C_EXP * out["x"] / (1 + C_EXP * t), rtol=1e-12, atol=1e-15)
    g = 1 + C_EXP * t
    err_h = np.abs(out["radius"] / (1.3 * g) - 1).max()
    err_rho = np.abs(out["d_rho"] * g**3 - 1).max()
    print(f"uniform expansion dt 0.1: |h/h_exact - 1| {err_h:.2e}, |rho/rho_exact - 1| {err_rho:.2e}")
    # h = h0 (1 + c t) is linear in t and x is exact (no force): the predictor lands on it and
    # the corrector has nothing to correct, so h is exact to round-off
    assert err_h < 1e-13 and err_rho < 1e-3


def test_first_order_quantities_are_second_order_in_dt(expansions):
    """rho = rho0 / (1 + c t)^3 (predictor q + dt dq/dt, trapezoidal corrector): error ~ dt^2."""
    e = {}
    for dt, (_, out, t) in expansions.items():
        e[dt] = np.abs(out["d_rho"] * (1 + C_EXP * t) ** 3 - 1).max()
    ratio = e[0.2] / e[0.1]
    print(f"rho: error {e[0.2]:.3e} (dt 0.2) / {e[0.1]:.3e} (dt 0.1) = {ratio:.3f}")
    assert ratio == pytest.approx(4.0, rel=0.1)


# ----------------------------------------------------------------------------- harmonic oscillator
K_SPRING, M_OSC, A_OSC = 4.0, 1.0, 2.0  # omega = 2 rad/s


def oscillator(nsteps, scheme):
    p = Particles(x=[[0.0, 0.0, 0.0]], m=M_OSC, h=0.1, rho=1.0)
    lmp = pyrotsph.new_lammps()
    period = 2 * math.pi / math.sqrt(K_SPRING / M_OSC)
    dt = period / nsteps
    setup_sph(lmp, p, [-5.0] * 3, [5.0] * 3, pair={"strength": False}, materials={1: ("idealgas", {})},
              integrate={"adapt": False, "scheme": scheme}, timestep=dt)
    # anchored where the atom is when the fix is defined (the origin): F = -K x
    lmp.command(f"fix spring all spring/self {K_SPRING!r}")
    lmp.command(f"set atom 1 x {A_OSC!r}")
    lmp.command(f"run {nsteps}")
    x, v = gather(lmp, "x")[0], gather(lmp, "v")[0]
    lmp.close()
    # exact: x = A cos(w t) -> back at (A, 0) after one period
    return math.hypot(x[0] - A_OSC, v[0] / math.sqrt(K_SPRING / M_OSC))


@pytest.mark.parametrize("scheme", ["pc", "leapfrog"])
def test_oscillator_error_falls_as_dt_squared(scheme):
    e = {n: oscillator(n, scheme) for n in (50, 100, 200)}
    print(scheme, {n: f"{v:.3e}" for n, v in e.items()})
    assert e[50] / e[100] == pytest.approx(4.0, rel=0.1)
    assert e[100] / e[200] == pytest.approx(4.0, rel=0.1)
    assert e[200] < 1e-3 * A_OSC


# ----------------------------------------------------------------------------- time-step criteria
def lattice_run(nside=4, **kw):
    """A small lattice with different h, e and m per particle; returns the lammps instance."""
    dx = 1.0
    x = cubic_lattice([0, 0, 0], [nside * dx] * 3, dx)
    n = len(x)
    rng = np.random.default_rng(3)
    h = 1.3 * dx * rng.uniform(0.9, 1.1, n)
    m = rng.uniform(0.5, 2.0, n)
    p = Particles(x=x, m=m, h=h, rho=1.0, e=kw.pop("e", rng.uniform(0.5, 2.0, n)), v=kw.pop("v", None))
    lmp = pyrotsph.new_lammps()
    setup_sph(lmp, p, [-20.0] * 3, [24.0] * 3, pair=kw.pop("pair", {"strength": False}), materials={1: ("idealgas", {"gamma": 5 / 3})},
              **kw)
    return lmp


def dts(lmp):
    return [lmp.extract_fix("integrate", 0, 1, k) for k in range(4)]  # dt, cfl, deriv, accel


def test_cfl_criterion_limits():
    lmp = lattice_run(integrate={"courant": 0.3, "cd": 0.0, "accel": "off"})
    lmp.command("run 0")
    dt, cfl, deriv, acc = dts(lmp)
    h, cs, e = gather(lmp, "radius"), gather(lmp, "d_cs"), gather(lmp, "d_e")
    lmp.close()
    np.testing.assert_allclose(cs, np.sqrt(5 / 3 * 2 / 3 * e), rtol=1e-14)
    assert cfl == pytest.approx(0.3 * np.min(h / cs), rel=1e-14)
    assert dt == cfl and deriv > 1e300 and acc > 1e300


def test_acceleration_criterion_limits():
    # cold gas (p = c = 0): only an external force; the criterion sees the total force
    lmp = lattice_run(e=0.0, integrate={"courant": 0.3, "cd": 0.0, "accel": 0.2})
    lmp.command("fix push all addforce 3.0 -4.0 0.0")  # |F| = 5 N on every atom
    lmp.command("run 1")  # the step's end chooses dt from the forces of that step
    dt, cfl, deriv, acc = dts(lmp)
    h, m = gather(lmp, "radius"), gather(lmp, "rmass")
    lmp.close()
    assert acc == pytest.approx(0.2 * np.min(np.sqrt(h / (5.0 / m))), rel=1e-12)
    assert dt == acc and cfl > 1e300


def test_derivative_criterion_limits():
    # a uniform expansion of a cold gas: only drho/dt (and dh/dt, not a criterion) are non-zero
    dx, nside = 1.0, 4
    x = cubic_lattice([0, 0, 0], [nside * dx] * 3, dx)
    lmp = lattice_run(e=0.0, v=0.5 * (x - x.mean(0)), pair={"strength": False, "correction": True},
                      integrate={"courant": 0.3, "cd": 0.2, "accel": "off", "scale": ("rho", 0.5)})
    lmp.command("run 0")
    dt, cfl, deriv, acc = dts(lmp)
    rho, drho = gather(lmp, "d_rho"), gather(lmp, "d_drho")
    lmp.close()
    np.testing.assert_allclose(drho, -1.5 * rho, rtol=1e-10)
    assert deriv == pytest.approx(0.2 * np.min((np.abs(rho) + 0.5) / np.abs(drho)), rel=1e-12)
    assert dt == deriv


# ----------------------------------------------------------------------------- von Mises and melting
Y0, U_MELT = 1.0e8, 1.0e6


def test_von_mises_yield_and_melting():
    # isolated particles (beyond each other's support), each with a traceless S, energy and damage
    cases = []  # (|S| scale as a multiple of the yield, u / u_melt, D)
    for s in (0.5, 2.0, 10.0):
        for u in (0.0, 0.3, 0.999, 1.0, 1.5):
            for d in (0.0, 0.4):
                cases.append((s, u, d))
    n = len(cases)
    rng = np.random.default_rng(1)
    S = []
    for s, u, d in cases:
        a = rng.normal(size=(3, 3))
        a = 0.5 * (a + a.T)
        a -= np.trace(a) / 3 * np.eye(3)
        a *= s * Y0 / math.sqrt(1.5 * np.sum(a * a))  # sqrt(3 J2) = s Y0
        S.append([a[0, 0], a[1, 1], a[2, 2], a[0, 1], a[0, 2], a[1, 2]])
    S = np.array(S)
    x = np.stack([np.arange(n) * 100.0, np.zeros(n), np.zeros(n)], 1)
    p = Particles(x=x, m=1e3, h=10.0, rho=2700.0, S=S, e=[c[1] * U_MELT for c in cases], D=[c[2] for c in cases])
    lmp = pyrotsph.new_lammps()
    setup_sph(lmp, p, [-50.0] * 3, [n * 100.0] * 3, pair={"strength": True, "fracture": False},
              materials={1: ("basalt", {"yield": Y0, "u_melt": U_MELT, "fracture": "none"})})
    lmp.command("run 0")
    S1 = gather(lmp, "d2_S")
    lmp.close()

    def vm(s):  # sqrt(3 J2) from the full tensor
        t = np.array([[s[0], s[3], s[4]], [s[3], s[1], s[5]], [s[4], s[5], s[2]]])
        return math.sqrt(1.5 * np.sum(t * t))

    for k, (s, u, d) in enumerate(cases):
        y = Y0 * max(1 - u, 0.0) * (1 - d)
        if s * Y0 <= y:
            np.testing.assert_array_equal(S1[k], S[k])  # below the yield surface: untouched
        else:
            assert vm(S1[k]) == pytest.approx(y, rel=1e-12, abs=1e-6), (s, u, d)
            if y > 0:  # radial return: the direction of S is kept
                np.testing.assert_allclose(S1[k] * vm(S[k]) / y, S[k], rtol=1e-12, atol=1e-6 * Y0)
            else:
                assert np.all(S1[k] == 0.0)


@pytest.mark.parametrize("damage", [0.0, 0.5, 0.9])
def test_reduced_stress_criterion_is_the_full_one_over_one_minus_d(lmp, tmp_path, damage):
    """cd_stress reduced: the stress's value-to-derivative step on (1 - D) dS/dt. A basalt cube
    at S = 0 in uniform shear v_x = rate y with damage D everywhere (no fracture, so D stays):
    dS/dt = 2 mu rate wherever the SPH gradient sees the shear, the full criterion gives
    cd s_S / |dS/dt| and the reduced one exactly 1 / (1 - D) times it (the same particle limits
    both); the other quantities' scales are set out of reach."""
    dx, rate = 1.0, 1e-3
    x = cubic_lattice([0, 0, 0], [8.0] * 3, dx)
    x -= x.mean(axis=0)
    v = np.zeros_like(x)
    v[:, 0] = rate * x[:, 1]
    out = {}
    for mode in ("full", "reduced"):
        inst = lmp if mode == "full" else pyrotsph.new_lammps()
        p = Particles(x=x, m=2700.0 * dx**3, h=1.3 * dx, rho=2700.0, v=v, D=damage)
        setup_sph(inst, p, [-10] * 3, [10] * 3, datafile=str(tmp_path / f"{mode}.data"))
        # the same fix ID and style again: LAMMPS replaces it (several "scale" keywords)
        inst.command("fix integrate all rotsph/integrate cd 0.2 scale rho 1e12 scale e 1e15 scale D 1e6 "
                     f"accel off cd_stress {mode}")
        inst.command("run 0")
        out[mode] = [inst.extract_fix("integrate", 0, 1, k) for k in (2, 6, 7)]  # deriv dt, atom, quantity
        if inst is not lmp:
            inst.close()
    (d_full, a_full, q_full), (d_red, a_red, q_red) = out["full"], out["reduced"]
    print(f"\nD = {damage}: full {d_full:.6e} s, reduced {d_red:.6e} s (atom {a_full:g})")
    assert q_full == q_red == 4 and a_full == a_red  # the stress limits, at the same particle
    # Hooke: dS_xy/dt = mu rate (basalt mu = 2.27e10 Pa), |dS| = sqrt(2) mu rate; s_S = 1e5 Pa (the fix's default)
    assert d_full == pytest.approx(0.2 * 1e5 / (math.sqrt(2) * 2.27e10 * rate), rel=1e-9)
    assert d_red == pytest.approx(d_full / (1.0 - damage), rel=1e-12)
