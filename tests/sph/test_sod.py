"""Validation: the Sod shock tube in 3-D, hydrodynamics only (pair_style rotsph/solid strength no,
material idealgas gamma 1.4), against the exact Riemann solution (REFERENCE section 9).

Set-up: a periodic tube x in [-1, 1) with a thin periodic cross-section (4 x 4 dense-lattice
spacings). The dense state (rho 1, p 1) fills |x| < 0.5 on a cubic lattice of spacing dx, the light
state (rho 0.125, p 0.1) the rest on a lattice of spacing 2 dx: equal-mass particles, density set
by the spacing. Periodicity gives two mirrored Riemann problems (diaphragms at x = +-0.5); the
solution at |x| is compared with the exact one of a tube [0, 1] with its diaphragm at 0.5.
N = dense particles per half tube (0.5 / dx), as in the 1-D reference's "particles per half tube".

Smoothing length h = 1.7 x spacing, not the code default 1.3: in this planar flow the rarefied
left star region is a cubic lattice stretched 2.35x along x, and with h = 1.3 (V)^(1/3) the
cubic-spline first moment sum_j V_j x_ij dW/dx_ij that sets the effective pressure in the
standard SPH momentum equation is only 0.66 there (0.91 with 1.5, 0.996 with 1.7). With 1.3 the
contact then holds a spurious pressure jump (p 0.35 | 0.29 instead of 0.303 on both sides) that
does not shrink with resolution: L1 = 0.026, 0.023, 0.022 at N = 50, 100, 200. With 1.7 the
error converges: L1 = 0.0116, 0.0074, 0.0055 at N = 50, 100, 200 (1-D reference: 8.8e-3 at 100,
5.5e-3 at 200). AV alpha 1, beta 2 gave lower errors than the default 1.5, 3 (0.0076 at N=100).
"""
import numpy as np
import pytest

import pyrotsph
from pyrotsph.particles import Particles
from pyrotsph.engine.sph_setup import gather, setup_sph

GAMMA = 1.4
LEFT = (1.0, 0.0, 1.0)  # rho, u, p
RIGHT = (0.125, 0.0, 0.1)
T_END = 0.2
ETA = 1.7
NY = 4  # cross-section, in dense-lattice spacings (must be even)


# --------------------------- exact Riemann solver (Toro 2009, ch. 4) ---------------------------
def _pressure_function(p, rho_k, p_k, g):
    """f_k(p) and f_k'(p) of Toro: velocity jump across the left/right wave."""
    c_k = np.sqrt(g * p_k / rho_k)
    if p > p_k:  # shock
        A, B = 2.0 / ((g + 1.0) * rho_k), (g - 1.0) / (g + 1.0) * p_k
        q = np.sqrt(A / (p + B))
        return (p - p_k) * q, q * (1.0 - 0.5 * (p - p_k) / (B + p))
    r = p / p_k  # rarefaction
    return (2.0 * c_k / (g - 1.0) * (r ** ((g - 1.0) / (2.0 * g)) - 1.0),
            r ** (-(g + 1.0) / (2.0 * g)) / (rho_k * c_k))


def star_state(left, right, g=GAMMA):
    """p*, u* by Newton iteration on f_L(p) + f_R(p) + u_R - u_L = 0."""
    (rl, ul, pl), (rr, ur, pr) = left, right
    cl, cr = np.sqrt(g * pl / rl), np.sqrt(g * pr / rr)
    p = max(1e-10, 0.5 * (pl + pr) - 0.125 * (ur - ul) * (rl + rr) * (cl + cr))  # PVRS guess
    for _ in range(100):
        fl, dl = _pressure_function(p, rl, pl, g)
        fr, dr = _pressure_function(p, rr, pr, g)
        p_new = max(1e-14, p - (fl + fr + ur - ul) / (dl + dr))
        converged = abs(p_new - p) <= 1e-15 * (p_new + p)
        p = p_new
        if converged:
            break
    fl, _ = _pressure_function(p, rl, pl, g)
    fr, _ = _pressure_function(p, rr, pr, g)
    return p, 0.5 * (ul + ur) + 0.5 * (fr - fl)


def wave_structure(left, right, g=GAMMA):
    """Star densities and wave speeds for a left rarefaction + right shock (the Sod case)."""
    (rl, ul, pl), (rr, ur, pr) = left, right
    ps, us = star_state(left, right, g)
    assert ps < pl and ps > pr, "not a rarefaction-shock problem"
    cl, cr = np.sqrt(g * pl / rl), np.sqrt(g * pr / rr)
    gm = (g - 1.0) / (g + 1.0)
    rho_sl = rl * (ps / pl) ** (1.0 / g)
    rho_sr = rr * (ps / pr + gm) / (gm * ps / pr + 1.0)
    c_sl = cl * (ps / pl) ** ((g - 1.0) / (2.0 * g))
    shock = ur + cr * np.sqrt((g + 1.0) / (2.0 * g) * ps / pr + (g - 1.0) / (2.0 * g))
    return dict(p=ps, u=us, rho_l=rho_sl, rho_r=rho_sr, head=ul - cl, tail=us - c_sl,
                contact=us, shock=shock)


def exact_sod(x, t, x0=0.5, left=LEFT, right=RIGHT, g=GAMMA):
    """rho, u, p of the exact solution at positions x (array) and time t."""
    w = wave_structure(left, right, g)
    (rl, ul, pl), (rr, ur, pr) = left, right
    cl = np.sqrt(g * pl / rl)
    xi = (np.asarray(x, float) - x0) / t
    rho, u, p = np.full_like(xi, rl), np.full_like(xi, ul), np.full_like(xi, pl)
    fan = (xi > w["head"]) & (xi < w["tail"])
    fac = 2.0 / (g + 1.0) + (g - 1.0) / ((g + 1.0) * cl) * (ul - xi[fan])
    rho[fan] = rl * fac ** (2.0 / (g - 1.0))
    u[fan] = 2.0 / (g + 1.0) * (cl + 0.5 * (g - 1.0) * ul + xi[fan])
    p[fan] = pl * fac ** (2.0 * g / (g - 1.0))
    for sel, r_, u_, p_ in (((xi >= w["tail"]) & (xi < w["contact"]), w["rho_l"], w["u"], w["p"]),
                            ((xi >= w["contact"]) & (xi < w["shock"]), w["rho_r"], w["u"], w["p"]),
                            (xi >= w["shock"], rr, ur, pr)):
        rho[sel], u[sel], p[sel] = r_, u_, p_
    return rho, u, p


def test_exact_riemann_solver_reference_values():
    w = wave_structure(LEFT, RIGHT)
    for key, ref in (("p", 0.303130), ("u", 0.927453), ("rho_l", 0.426319), ("rho_r", 0.265574),
                     ("shock", 1.752156)):
        assert abs(w[key] - ref) < 1e-5, (key, w[key], ref)
    # wave positions at t = 0.2, diaphragm at 0.5 (REFERENCE section 9)
    for key, ref in (("head", 0.26336), ("tail", 0.48595), ("contact", 0.68549), ("shock", 0.85043)):
        assert abs(0.5 + w[key] * T_END - ref) < 1e-5, (key, ref)
    # the sampled solution is continuous through the fan and has the star states on the plateaus
    xs = 0.5 + T_END * np.array([w["head"] + 1e-9, w["tail"] - 1e-9, 0.5 * (w["tail"] + w["contact"]),
                                 0.5 * (w["contact"] + w["shock"])])
    rho, u, p = exact_sod(xs, T_END)
    np.testing.assert_allclose(rho, [1.0, 0.426319, 0.426319, 0.265574], atol=2e-6)
    np.testing.assert_allclose(p[2:], 0.303130, atol=1e-6)


# ------------------------------------------- SPH run -------------------------------------------
def _lattice(x0, x1, spacing, width):
    nx, ny = int(round((x1 - x0) / spacing)), int(round(width / spacing))
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(ny), indexing="ij")
    return np.stack([x0 + (i.ravel() + 0.5) * spacing, (j.ravel() + 0.5) * spacing,
                     (k.ravel() + 0.5) * spacing], axis=1)


def run_sod(n_half, av=(1.0, 2.0), eta=ETA, t_end=T_END):
    """Positions, density, pressure, velocity and time of the SPH tube at t >= t_end."""
    dx = 0.5 / n_half
    W = NY * dx
    dense = _lattice(-0.5, 0.5, dx, W)
    light = _lattice(0.5, 1.5, 2 * dx, W)
    light[:, 0] = np.where(light[:, 0] >= 1.0, light[:, 0] - 2.0, light[:, 0])
    nd, nl = len(dense), len(light)
    (rl, _, pl), (rr, _, pr) = LEFT, RIGHT
    rho = np.r_[np.full(nd, rl), np.full(nl, rr)]
    e = np.r_[np.full(nd, pl / ((GAMMA - 1) * rl)), np.full(nl, pr / ((GAMMA - 1) * rr))]
    h = np.r_[np.full(nd, eta * dx), np.full(nl, 2 * eta * dx)]
    p = Particles(x=np.vstack([dense, light]), m=dx**3, h=h, rho=rho, e=e)
    lmp = pyrotsph.new_lammps()
    try:
        # h never exceeds its initial maximum here (the light gas is only compressed), so a
        # small hgrow keeps the neighbour reach (and the periodic ghost count) small
        setup_sph(lmp, p, [-1.0, 0.0, 0.0], [1.0, W, W], periodic=(True, True, True),
                  pair={"strength": False, "av": av, "hgrow": 1.1},
                  materials={1: ("idealgas", {"gamma": GAMMA})}, skin=0.5 * h.max())
        lmp.command(f"fix_modify integrate tstop {t_end!r}")  # land exactly on t_end
        lmp.command("run 1000000")
        assert abs(lmp.extract_global("atime") - t_end) < 1e-12
        out = dict(x=gather(lmp, "x")[:, 0], rho=gather(lmp, "d_rho"), p=gather(lmp, "d_p"),
                   u=gather(lmp, "v")[:, 0], t=lmp.extract_global("atime"), h=gather(lmp, "radius"))
    finally:
        lmp.close()
    return out


def l1_density(run):
    """Volume-weighted L1 error of rho over the tube [0, 1] (= int |rho - rho_exact| dx), both
    mirrored halves folded onto |x|."""
    rho_ex, _, _ = exact_sod(np.abs(run["x"]), run["t"])
    vol = 1.0 / run["rho"]
    return np.sum(vol * np.abs(run["rho"] - rho_ex)) / np.sum(vol)


@pytest.fixture(scope="module")
def runs():
    return {n: run_sod(n) for n in (50, 100)}


def test_sod_l1_density_error(runs):
    l1 = {n: l1_density(r) for n, r in runs.items()}
    print(f"\nSod 3-D L1(rho): N=50 {l1[50]:.4e}, N=100 {l1[100]:.4e} "
          f"(1-D reference: 8.8e-3 at 100, 5.5e-3 at 200)")
    # Bounds: at N = 100 the 1-D reference's 8.8e-3 (measured 7.4e-3); at N = 50 1.3e-2
    # (measured 1.16e-2); the error must fall with resolution (measured ratio 0.64; first-order
    # convergence at the discontinuities would give 0.5).
    assert l1[100] < 8.8e-3
    assert l1[50] < 1.3e-2
    assert l1[100] < 0.8 * l1[50]


def test_sod_shock_position_and_plateaus(runs):
    w = wave_structure(LEFT, RIGHT)
    for n, r in runs.items():
        xa = np.abs(r["x"])
        # shock: outermost particle denser than the mean of the post- and pre-shock densities
        x_shock = xa[r["rho"] > 0.5 * (w["rho_r"] + RIGHT[0])].max()
        x_exact = 0.5 + w["shock"] * r["t"]
        h_post = np.median(r["h"][(xa > x_exact - 0.1) & (xa < x_exact - 0.03)])
        print(f"N={n}: shock at {x_shock:.4f}, exact {x_exact:.4f}, |diff| = "
              f"{abs(x_shock - x_exact) / h_post:.2f} h")
        assert abs(x_shock - x_exact) < 2.0 * h_post
    # star plateaus on both sides of the contact (away from the waves): the pressure error falls
    # with resolution and is below 3 % at N = 100 (measured: -4.6 %, +1.4 % at N = 50 and
    # -1.8 %, +1.4 % at N = 100; with h = 1.3 dx it stays at +15 % | -6 % at every N)
    err = {}
    for n, r in runs.items():
        xa = np.abs(r["x"])
        for lo, hi in ((0.52, 0.64), (0.72, 0.80)):
            sel = (xa > lo) & (xa < hi)
            err[n, lo] = (abs(r["p"][sel].mean() / w["p"] - 1.0), abs(np.abs(r["u"][sel]).mean() / w["u"] - 1.0))
            print(f"N={n}: plateau {lo}-{hi}: p {r['p'][sel].mean():.4f}, |u| {np.abs(r['u'][sel]).mean():.4f}")
    for lo in (0.52, 0.72):
        assert max(err[100, lo]) < 0.03
        assert max(err[100, lo]) <= max(err[50, lo]) + 0.005
