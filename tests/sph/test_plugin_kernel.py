"""The plugin's kernel W and grad W, seen through pairs of particles, against the independent
M4 kernel of tests/sph/test_kernel_eos.py (Monaghan & Lattanzio form, not the plugin's polynomial).

Many isolated pairs sit in one box, far beyond each other's support, so one ``run 0`` samples the
kernel at many distances q = r / h_ij (h_ij = (h_i + h_j)/2, both branches and beyond 2):

* grad W through the pressure force of a pair at rest (strength off, ideal gas):
  f_1 = -m_1 m_2 (p_1/rho_1^2 + p_2/rho_2^2) dW/dr (x_1 - x_2)/r;
* grad W through the velocity gradient (pass 1): d_divv_1 = -V_2 (v_1 - v_2) . grad_1 W, and
  d_dh = h div v / 3;
* W through the only place the SPH pass uses it, the artificial-stress factor
  (W(r)/W(h_ij/eta))^n: a pair in tension (linear EOS, rho < rho0) feels
  f = f_0 (1 - eps (W(r)/W(dp))^n);
* W's normalisation through the gravity kernel (soften sph): the force of a point mass on a mass
  smeared with W is G m_1 m_2 M(<r)/r^2, M(<r) = int_0^r 4 pi s^2 W ds (quadrature of the
  independent W), and the energy its integral.
"""
import numpy as np
import pytest
from scipy import integrate

import pyrotsph
from pyrotsph.particles import Particles
from pyrotsph.engine.sph_setup import gather, setup_sph
from test_kernel_eos import dw_m4, w_m4

G = 6.674e-11
H1, H2 = 1.0, 1.4  # the two smoothing lengths of every pair: h_ij = 1.2 m
HIJ = 0.5 * (H1 + H2)
Q = np.array([0.02, 0.1, 0.37, 0.5, 0.8, 0.99, 1.0, 1.01, 1.3, 1.5, 1.77, 1.95, 1.999, 2.05, 2.4])
SPACING = 20.0  # between pairs [m]: beyond 2 h_max + skin


def pairs(q, v_rel=None, rho=1.0, e=1.0, rho2=1.25):
    """Particles: pair k at x = k SPACING, separated by q_k h_ij along a direction that turns
    with k (so every component of the gradient is exercised). Returns (particles, unit vectors)."""
    n = len(q)
    ang = np.linspace(0.1, 2.9, n)
    u = np.stack([np.cos(ang), np.sin(ang) * np.cos(2 * ang), np.sin(ang) * np.sin(2 * ang)], 1)
    base = np.stack([np.arange(n) * SPACING, np.zeros(n), np.zeros(n)], 1)
    x = np.empty((2 * n, 3))
    x[0::2] = base
    x[1::2] = base - (q * HIJ)[:, None] * u  # x_1 - x_2 = r u
    h = np.tile([H1, H2], n)
    v = np.zeros((2 * n, 3))
    if v_rel is not None:
        v[0::2] = v_rel * u  # particle 1 moves away from 2 at v_rel
    m = np.tile([1.0, 2.0], n)
    rho = np.tile([rho, rho2 * rho], n)
    e = np.tile([e, 3.0 * e], n)
    return Particles(x=x, m=m, h=h, rho=rho, e=e, v=v), u


def run0(p, material, pair):
    lmp = pyrotsph.new_lammps()
    lo = p.x.min(0) - 10.0
    hi = p.x.max(0) + 10.0
    setup_sph(lmp, p, lo, hi, pair=pair, materials={1: material}, skin=0.5)
    lmp.command("run 0")
    out = {k: gather(lmp, k) for k in ("f", "rmass", "d_rho", "d_p", "d_divv", "d_dh", "radius")}
    lmp.close()
    return out


def test_pressure_force_is_grad_w():
    p, u = pairs(Q)
    o = run0(p, ("idealgas", {"gamma": 1.4}), {"strength": False, "av": "off", "correction": False})
    m, rho, P = o["rmass"], o["d_rho"], o["d_p"]
    np.testing.assert_allclose(P, 0.4 * rho * p.e, rtol=1e-14)  # the EOS the force uses
    i, j = slice(0, None, 2), slice(1, None, 2)
    Pi = P[i] / rho[i] ** 2 + P[j] / rho[j] ** 2
    r = Q * HIJ
    # f_1 . u = -m_1 m_2 Pi dW/dr (repulsive), and f_2 = -f_1
    expect = -m[i] * m[j] * Pi * dw_m4(r, HIJ)
    f1 = o["f"][i]
    np.testing.assert_allclose(np.einsum("ij,ij->i", f1, u), expect, rtol=1e-12, atol=0)
    np.testing.assert_allclose(f1 - np.einsum("i,ij->ij", np.einsum("ij,ij->i", f1, u), u), 0.0, atol=1e-14 * np.abs(expect).max())
    np.testing.assert_array_equal(o["f"][j], -f1)
    # beyond the support: nothing; inside: repulsive
    assert np.all(f1[Q >= 2.0] == 0.0) and np.all(expect[Q < 2.0] > 0)


def test_velocity_gradient_is_grad_w():
    v_rel = 1e-3
    p, u = pairs(Q, v_rel=v_rel)
    o = run0(p, ("idealgas", {"gamma": 1.4}), {"strength": False, "av": "off", "correction": False})
    m, rho = o["rmass"], o["d_rho"]
    i, j = slice(0, None, 2), slice(1, None, 2)
    r = Q * HIJ
    # div v_1 = -V_2 (v_1 - v_2) . grad_1 W = -V_2 v_rel dW/dr; div v_2 = -V_1 v_rel dW/dr
    dw = dw_m4(r, HIJ)
    np.testing.assert_allclose(o["d_divv"][i], -(m[j] / rho[j]) * v_rel * dw, rtol=1e-12, atol=0)
    np.testing.assert_allclose(o["d_divv"][j], -(m[i] / rho[i]) * v_rel * dw, rtol=1e-12, atol=0)
    assert np.all(o["d_divv"][i][Q < 2] > 0)  # separating pair: expansion
    # dh/dt = h div v / 3
    np.testing.assert_allclose(o["d_dh"], o["radius"] * o["d_divv"] / 3.0, rtol=1e-14, atol=0)


@pytest.mark.parametrize("n", [1.0, 4.0])
def test_artificial_stress_factor_is_w_ratio(n):
    eps, eta = 0.3, 1.3
    mat = ("linear", {"rho0": 1.0, "c0": 2.0})
    p, u = pairs(Q, rho=0.9, e=0.0, rho2=0.95)  # rho < rho0: tension, p = c0^2 (rho - rho0) < 0
    base = {"strength": False, "av": "off", "correction": False}
    f0 = run0(p, mat, base)["f"][0::2]
    o = run0(p, mat, dict(base, astress=(eps, n), astress_eta=eta))
    assert np.all(o["d_p"] < 0)
    f = o["f"][0::2]
    inside = Q < 2.0
    ratio = np.einsum("ij,ij->i", f[inside], u[inside]) / np.einsum("ij,ij->i", f0[inside], u[inside])
    r = Q[inside] * HIJ
    expect = 1.0 - eps * (w_m4(r, HIJ) / w_m4(HIJ / eta, HIJ)) ** n
    np.testing.assert_allclose(ratio, expect, rtol=1e-12, atol=1e-14)
    assert np.all(f[~inside] == 0.0)


def _enclosed(r, h):
    """int_0^r 4 pi s^2 W(s, h) ds with the independent kernel (split at s = h)."""
    f = lambda s: 4.0 * np.pi * s * s * w_m4(s, h)
    if r <= h:
        return integrate.quad(f, 0.0, r, epsabs=0, epsrel=1e-13)[0]
    return (integrate.quad(f, 0.0, h, epsabs=0, epsrel=1e-13)[0]
            + integrate.quad(f, h, min(r, 2 * h), epsabs=0, epsrel=1e-13)[0])


def test_gravity_kernel_is_the_potential_of_w(tmp_path):
    """Force and energy of two particles with soften sph (a mass smeared with W of h_ij)."""
    from test_gravity import write_atoms

    m1, m2 = 1.0e6, 2.0e6
    for q in (0.0, 0.3, 0.99, 1.0, 1.6, 2.0, 2.5):
        r = q * HIJ
        data = write_atoms(str(tmp_path / "two.data"), [[0.0, 0.0, 0.0], [r, 0.0, 0.0]], [m1, m2],
                           [H1, H2], box=(-10.0, 10.0))
        lmp = pyrotsph.new_lammps()
        for c in ["units si", "atom_style sphere", "atom_modify map array", "boundary f f f",
                  f"read_data {data}", "fix grav all rotsph/gravity soften sph method direct", "run 0"]:
            lmp.command(c)
        f = gather(lmp, "f")
        pe = lmp.extract_fix("grav", 0, 0)
        lmp.close()
        menc = _enclosed(r, HIJ)
        assert f[0][0] == pytest.approx(G * m1 * m2 * menc / max(r, 1e-300) ** 2 if r > 0 else 0.0,
                                        rel=1e-10, abs=1e-20)
        # phi(r) = -int_r^inf M(<s)/s^2 ds = -1/(2h) - int_r^2h M(<s)/s^2 ds (M = 1 beyond 2h)
        tail = integrate.quad(lambda s: _enclosed(s, HIJ) / s**2, max(r, 1e-12), 2 * HIJ,
                              epsabs=0, epsrel=1e-12, limit=200)[0] if r < 2 * HIJ else 0.0
        phi = -1.0 / max(r, 2 * HIJ) - tail
        assert pe == pytest.approx(G * m1 * m2 * phi, rel=1e-9)
