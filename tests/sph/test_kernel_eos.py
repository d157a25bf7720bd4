"""Validation: the SPH kernel (normalisation, gradient sign and size) and the equations of state.

Reference numbers: shared/REFERENCE.md section 1 (basalt) and section 2 (Tillotson table,
hand-checked in the OpenSPH convention). Every plugin value is read from the per-atom
diagnostics (d_p, d_cs, d_divv) after ``run 0``.
"""
import math

import numpy as np
import pytest
from scipy import integrate

import pyrotsph
from pyrotsph.particles import Particles, cubic_lattice
from pyrotsph.engine.sph_setup import gather, setup_sph


# --- an independent M4 kernel (Monaghan & Lattanzio 1985 form, not the plugin's polynomial) ---
def w_m4(r, h):
    """W(r, h) = 1/(4 pi h^3) [(2 - q)_+^3 - 4 (1 - q)_+^3], q = r/h."""
    q = np.asarray(r, float) / h
    return (np.clip(2.0 - q, 0, None) ** 3 - 4.0 * np.clip(1.0 - q, 0, None) ** 3) / (4.0 * np.pi * h**3)


def dw_m4(r, h):
    """dW/dr of the same form."""
    q = np.asarray(r, float) / h
    return -3.0 * (np.clip(2.0 - q, 0, None) ** 2 - 4.0 * np.clip(1.0 - q, 0, None) ** 2) / (4.0 * np.pi * h**4)


@pytest.mark.parametrize("h", [1e-3, 1.0, 250.0])
def test_kernel_normalisation_quadrature(h):
    # 4 pi int_0^2h W r^2 dr = 1 (split at the joint q = 1 for full quadrature accuracy)
    f = lambda r: 4.0 * np.pi * r * r * w_m4(r, h)
    total = sum(integrate.quad(f, a * h, b * h, epsabs=0, epsrel=1e-13)[0] for a, b in ((0, 1), (1, 2)))
    assert abs(total - 1.0) < 1e-6
    # gradient: int grad W dV = 0 and the first moment -int r (x) grad W dV = I, i.e.
    # -(4 pi / 3) int_0^2h r^3 dW/dr dr = 1 (integration by parts of the normalisation)
    g = lambda r: -4.0 * np.pi / 3.0 * r**3 * dw_m4(r, h)
    m1 = sum(integrate.quad(g, a * h, b * h, epsabs=0, epsrel=1e-13)[0] for a, b in ((0, 1), (1, 2)))
    assert abs(m1 - 1.0) < 1e-6
    # sign: W decreasing, dW/dr < 0 inside the support, W and dW/dr vanish at 2h
    r = np.linspace(1e-9, 2 * h, 401)[:-1]
    assert np.all(dw_m4(r, h) < 0)
    assert w_m4(2 * h, h) == 0 and dw_m4(2 * h, h) == 0
    # W(0) = 1/(pi h^3) (the plugin's normalisation constant sigma = 1/pi)
    assert math.isclose(w_m4(0.0, h), 1.0 / (math.pi * h**3), rel_tol=1e-14)


def test_lattice_density_sum():
    """On a uniform cubic lattice with h = 1.3 dx, sum_j m W(r_ij, h) = rho within 1 %."""
    dx, eta = 1.0, 1.3
    k = np.arange(-4, 5)
    g = np.stack(np.meshgrid(k, k, k, indexing="ij"), -1).reshape(-1, 3) * dx
    r = np.linalg.norm(g, axis=1)
    rho = 2700.0
    m = rho * dx**3
    assert abs(np.sum(m * w_m4(r, eta * dx)) / rho - 1.0) < 0.01


def _lmp_lattice(n_side, dx, rho, e, v, material, pair=None, h=None):
    x = cubic_lattice([0, 0, 0], [n_side * dx] * 3, dx)
    n = len(x)
    p = Particles(x=x, m=np.broadcast_to(rho, (n,)) * dx**3, h=1.3 * dx if h is None else h,
                  rho=rho, e=e, v=v(x) if callable(v) else v)
    lmp = pyrotsph.new_lammps()
    setup_sph(lmp, p, [0, 0, 0], [n_side * dx] * 3, periodic=(True, True, True),
              pair=pair or {"strength": False}, materials={1: material})
    lmp.command("run 0")
    return lmp, p


def test_kernel_gradient_in_plugin():
    """Sign and size of the plugin's kernel gradient, through the uncorrected velocity divergence of
    a uniform expansion v = c (x - x_c) on a free cubic lattice: it must equal the same sum built
    from the independent kernel to round-off, and 3c within 1 % in the interior (the lattice
    first moment of grad W). With the correction tensor it is 3c everywhere."""
    dx, nside = 1.0, 12
    c = 1e-3
    x = cubic_lattice([0, 0, 0], [nside * dx] * 3, dx)
    n = len(x)
    centre = x.mean(axis=0)
    v = c * (x - centre)
    p = Particles(x=x, m=dx**3, h=1.3 * dx, rho=1.0, v=v)
    results = {}
    for corr in (False, True):
        lmp = pyrotsph.new_lammps()
        setup_sph(lmp, p, [-10.0] * 3, [nside * dx + 10.0] * 3, pair={"strength": False, "correction": corr},
                  materials={1: ("idealgas", {})})
        lmp.command("run 0")
        results[corr] = gather(lmp, "d_divv")
        lmp.close()
    # independent sum with the independent kernel: divv_i = -sum_j V_j (v_j - v_i).grad_i W, which
    # for v = c x is 3 c * (1/3) sum_j V_j (-dW/dr) r  -> 3c in the continuum limit
    from scipy.spatial import cKDTree

    pairs = cKDTree(x).query_pairs(2.6 * dx, output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    d = x[i] - x[j]
    r = np.linalg.norm(d, axis=1)
    gradW = (dw_m4(r, 1.3 * dx) / r)[:, None] * d  # grad_i W_ij
    dv = v[j] - v[i]
    div = np.zeros(n)
    np.add.at(div, i, np.sum(dv * gradW, 1) * dx**3)
    np.add.at(div, j, np.sum(-dv * -gradW, 1) * dx**3)
    assert np.allclose(results[False], div, rtol=1e-12, atol=1e-15 * c)
    interior = np.all(np.abs(x - centre) < (nside / 2 - 3) * dx, axis=1)
    assert interior.sum() > 0
    # sign and size: positive expansion, 3c within 1 % (lattice sum of the first moment)
    assert np.all(np.abs(results[False][interior] / (3 * c) - 1.0) < 0.01)
    # with the correction tensor a linear field is differentiated exactly, surface included
    assert np.allclose(results[True], 3 * c, rtol=1e-10)


# --- Tillotson: independent implementation of REFERENCE section 2 ---
BASALT = dict(rho0=2700.0, A=2.67e10, B=2.67e10, a=0.5, b=1.5, alpha=5.0, beta=5.0, u0=4.87e8,
              u_iv=4.72e6, u_cv=1.82e7)


def tillotson_p(rho, u, P=BASALT):
    eta = rho / P["rho0"]
    mu = eta - 1.0
    w = u / (P["u0"] * eta * eta) + 1.0
    pc = (P["a"] + P["b"] / w) * rho * u + P["A"] * mu + P["B"] * mu * mu
    if rho >= P["rho0"] or u <= P["u_iv"]:
        return pc
    x = P["rho0"] / rho - 1.0
    pe = P["a"] * rho * u + (P["b"] * rho * u / w + P["A"] * mu * math.exp(-P["beta"] * x)) * math.exp(-P["alpha"] * x * x)
    if u >= P["u_cv"]:
        return pe
    return ((u - P["u_iv"]) * pe + (P["u_cv"] - u) * pc) / (P["u_cv"] - P["u_iv"])


def tillotson_c(rho, u, P=BASALT, floor_frac=0.5):
    """c^2 = dp/drho|_u + p/rho^2 dp/du|_rho by central differences, floored (OpenSPH)."""
    hr, hu = 1e-6 * rho, 1e-6 * max(u, 1e3)
    dpdr = (tillotson_p(rho + hr, u, P) - tillotson_p(rho - hr, u, P)) / (2 * hr)
    dpdu = (tillotson_p(rho, u + hu, P) - tillotson_p(rho, u - hu, P)) / (2 * hu)
    c2 = dpdr + tillotson_p(rho, u, P) / rho**2 * dpdu
    floor = floor_frac * math.sqrt(P["A"] / P["rho0"])
    return math.sqrt(c2) if c2 > floor * floor else floor


# (rho/rho0, u [J/kg], p [Pa]) exactly as printed in REFERENCE section 2
TILLOTSON_TABLE = [
    (1.1, 1e5, 3.53092e9), (1.0, 0.0, 0.0), (1.0, 1e6, 5.39170e9), (0.95, 0.0, -1.26825e9),
    (1.5, 1e6, 2.81195e10), (2.0, 1e7, 1.60986e11), (0.92, 1e7, 4.65519e10), (0.8, 5e6, 1.70488e10),
    (0.5, 2e7, 1.37338e10), (0.5, 1e8, 6.82485e10),
]


@pytest.fixture(scope="module")
def tillotson_run():
    """One lattice of basalt particles; the first ones carry the tabulated (rho, u) states."""
    nside, dx = 5, 10.0
    n = nside**3
    rho = np.full(n, 2700.0)
    e = np.zeros(n)
    for k, (eta, u, _) in enumerate(TILLOTSON_TABLE):
        rho[k], e[k] = eta * 2700.0, u
    lmp, _ = _lmp_lattice(nside, dx, rho, e, np.zeros((n, 3)), ("basalt", {"fracture": "none"}))
    out = {name: gather(lmp, name) for name in ("d_p", "d_cs", "d_rho", "d_e")}
    lmp.close()
    return out


def test_tillotson_table(tillotson_run):
    P, rho, e = tillotson_run["d_p"], tillotson_run["d_rho"], tillotson_run["d_e"]
    for k, (eta, u, p_ref) in enumerate(TILLOTSON_TABLE):
        assert rho[k] == eta * 2700.0 and e[k] == u
        # the plugin rounds to the 6 printed significant digits ...
        assert float(f"{P[k]:.5e}") == p_ref, (eta, u, P[k], p_ref)
        # ... and agrees with the independent formulas to round-off
        p_py = tillotson_p(eta * 2700.0, u)
        assert P[k] == pytest.approx(p_py, rel=1e-12, abs=1e-3), (eta, u, P[k], p_py)


def test_tillotson_sound_speed(tillotson_run):
    cs = tillotson_run["d_cs"]
    # an untouched particle (rho0, u = 0): bulk sound speed sqrt(A/rho0) = 3144.66 m/s
    assert round(cs[-1], 2) == 3144.66
    assert cs[-1] == pytest.approx(math.sqrt(2.67e10 / 2700.0), rel=1e-12)
    # analytic derivatives in eos.h against central differences of the independent p(rho, u)
    for k, (eta, u, _) in enumerate(TILLOTSON_TABLE):
        assert cs[k] == pytest.approx(tillotson_c(eta * 2700.0, u), rel=1e-6), (eta, u, cs[k])
    # expanded cold states are floored at 0.5 sqrt(A/rho0) (OpenSPH convention)
    assert cs.min() >= 0.5 * math.sqrt(2.67e10 / 2700.0) * (1 - 1e-15)


def test_idealgas_and_linear_eos():
    n = 4**3
    rho = np.linspace(0.5, 2.0, n)
    e = np.linspace(1.0, 3.0, n)
    lmp, _ = _lmp_lattice(4, 1.0, rho, e, np.zeros((n, 3)), ("idealgas", {"gamma": 1.4}))
    P, C = gather(lmp, "d_p"), gather(lmp, "d_cs")
    lmp.close()
    np.testing.assert_allclose(P, 0.4 * rho * e, rtol=1e-14)
    np.testing.assert_allclose(C, np.sqrt(1.4 * 0.4 * e), rtol=1e-14)
    lmp, _ = _lmp_lattice(4, 1.0, rho, 0.0, np.zeros((n, 3)),
                          ("linear", {"rho0": 1.0, "c0": 2.0, "shear": 0.5}), pair={"strength": True})
    P, C = gather(lmp, "d_p"), gather(lmp, "d_cs")
    lmp.close()
    np.testing.assert_allclose(P, 4.0 * (rho - 1.0), rtol=1e-14, atol=1e-15)
    np.testing.assert_allclose(C, 2.0, rtol=1e-15)
