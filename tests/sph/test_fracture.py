"""Benz & Asphaug (1994) fracture: Weibull flaws (fix rotsph/flaws) and scalar damage growth
(pair_style rotsph/solid ... fracture yes). Numbers from shared/REFERENCE.md sections 1 and 3 or
from exact formulas; statistical tolerances are stated where used."""
import ctypes
import math
import os

import numpy as np
import pytest

import pyrotsph
from conftest import REPO, expect_error, mpirun
from pyrotsph.particles import Particles, cubic_lattice, write_data
from pyrotsph.engine.sph_setup import gather, setup_sph

HERE = os.path.join(REPO, "tests", "scripts")  # the helper scripts run under mpirun

# basalt (REFERENCE section 1)
RHO0, K_BULK, MU = 2700.0, 2.67e10, 2.27e10
YOUNG = 9 * K_BULK * MU / (3 * K_BULK + MU)  # 53.06 GPa
C_L = math.sqrt((K_BULK + 4 * MU / 3) / RHO0)  # 4593.3 m/s
C_G = 0.4 * C_L  # 1837 m/s
WK, WM = 4.0e35, 9.0
EULER_GAMMA = 0.5772156649015329


# ------------------------------------------------------------------------------------------
# the model's C functions (fracture.h), called through ctypes on the loaded plugin

@pytest.fixture(scope="module")
def lib():
    lmp = pyrotsph.new_lammps()  # loads the plugin (and resolves its LAMMPS symbols)
    so = ctypes.CDLL(pyrotsph.plugin_path())
    dp = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")
    ip = np.ctypeslib.ndpointer(np.int32, flags="C_CONTIGUOUS")
    so.pyrotsph_draw_flaws.restype = ctypes.c_longlong
    so.pyrotsph_draw_flaws.argtypes = [ctypes.c_longlong, ctypes.c_ulonglong, ctypes.c_double,
                                       ctypes.c_double, ctypes.c_double, ip, dp, dp]
    so.pyrotsph_damage_rate.restype = ctypes.c_double
    so.pyrotsph_damage_rate.argtypes = [dp, ctypes.c_double, ctypes.c_int, ctypes.c_double,
                                        ctypes.c_double, ctypes.c_double, ctypes.c_double,
                                        ctypes.c_double]
    yield so
    lmp.close()


def draw(lib, n, seed, k=WK, m=WM, volume=1.0e6):
    cnt, emin, emax = np.zeros(n, np.int32), np.zeros(n), np.zeros(n)
    total = lib.pyrotsph_draw_flaws(n, seed, k, m, volume, cnt, emin, emax)
    assert total > 0
    return total, cnt, emin, emax


def rate(lib, sigma, s, n, emin, emax, h=100.0):
    return lib.pyrotsph_damage_rate(np.asarray(sigma, float), s, n, emin, emax, YOUNG, C_G, h)


def test_weakest_and_strongest_thresholds(lib):
    n, V = 2000, 3.7e8
    total, cnt, emin, emax = draw(lib, n, 11, volume=V)
    eps1 = (1.0 / (WK * V)) ** (1.0 / WM)  # the first flaw, j = 1
    assert emin.min() == pytest.approx(eps1, rel=1e-13)
    assert emax.max() == pytest.approx((total / (WK * V)) ** (1.0 / WM), rel=1e-13)
    assert cnt.min() >= 1 and cnt.sum() == total
    assert np.all(emin <= emax) and np.all(emin[cnt == 1] == emax[cnt == 1])
    # every threshold is (j/(kV))^(1/m) for an integer j in 1..total
    j = (emin / eps1) ** WM
    assert np.allclose(j, np.round(j), rtol=0, atol=1e-6 * total)
    assert len(np.unique(np.round(j))) == n  # first flaws of different particles are different j


def test_total_flaws_is_coupon_collector(lib):
    # draw until every particle holds a flaw: E[total] = N H_N = N (ln N + 0.5772 + 1/(2N)),
    # SD -> pi N / sqrt(6). 400 seeds at N = 1000: the mean is within 4 standard errors
    # (4 * 1283 / 20 = 257 = 3.4 %) and the SD within 20 %.
    n = 1000
    totals = np.array([draw(lib, n, seed)[0] for seed in range(1, 401)], float)
    h_n = float(np.sum(1.0 / np.arange(1, n + 1)))
    sd = math.pi * n / math.sqrt(6.0)
    assert abs(totals.mean() - n * h_n) < 4 * sd / math.sqrt(len(totals))
    assert totals.std() == pytest.approx(sd, rel=0.2)
    # and ~ N ln N at large N: 20 bodies of 1e5 particles, mean within 4 standard errors (10 %)
    big = 100000
    t = np.mean([draw(lib, big, seed)[0] for seed in range(20)])
    assert abs(t - big * (math.log(big) + EULER_GAMMA)) < 4 * math.pi * big / math.sqrt(6.0 * 20)


def test_same_seed_same_flaws(lib):
    a, b, c = draw(lib, 5000, 77), draw(lib, 5000, 77), draw(lib, 5000, 78)
    assert a[0] == b[0] and all(np.array_equal(x, y) for x, y in zip(a[1:], b[1:]))
    assert not np.array_equal(a[1], c[1])


def test_damage_rate_function(lib):
    h = 100.0
    t_fail = 2 * h / C_G
    assert t_fail == pytest.approx(0.109, abs=5e-4)  # REFERENCE section 3
    e1, e2 = 1e-4, 2e-4
    uni = lambda s1: [s1, 0, 0, 0, 0, 0]  # uniaxial stress sigma_xx = s1
    # one flaw, above threshold: ds/dt = c_g / (2h), i.e. D: 0 -> 1 in 2h/c_g
    assert rate(lib, uni(1.5 * e1 * YOUNG), 0.0, 1, e1, e1) == pytest.approx(1.0 / t_fail, rel=1e-14)
    # below threshold, in compression, or fully damaged: no growth
    assert rate(lib, uni(0.99 * e1 * YOUNG), 0.0, 1, e1, e1) == 0.0
    assert rate(lib, [-1e9, -1e9, -1e9, 0, 0, 0], 0.0, 5, e1, e2) == 0.0
    assert rate(lib, uni(1e9), 1.0, 5, e1, e2) == 0.0
    # all of n = 8 flaws active: n^(1/3) = 2 times faster
    assert rate(lib, uni(3 * e2 * YOUNG), 0.0, 8, e1, e2) == pytest.approx(2.0 / t_fail, rel=1e-14)
    # Weibull interpolation between (eps_min, 1) and (eps_max, n): at the geometric mean n^(1/2)
    gm = math.sqrt(e1 * e2)
    assert rate(lib, uni(gm * YOUNG), 0.0, 8, e1, e2) == pytest.approx(8 ** (1 / 6) / t_fail, rel=1e-12)
    # the strain uses the damaged modulus (1 - D) E: with s = 0.9 (D = 0.729) a stress of
    # 0.3 eps_max E is a strain of 1.107 eps_max, so all flaws are active
    assert rate(lib, uni(0.3 * e2 * YOUNG), 0.9, 8, e1, e2) == pytest.approx(2.0 / t_fail, rel=1e-14)
    # sigma_max is the largest principal value: pure shear tau has sigma_max = tau
    tau = 1.5 * e2 * YOUNG
    assert rate(lib, [0, 0, 0, tau, 0, 0], 0.0, 8, e1, e2) == pytest.approx(2.0 / t_fail, rel=1e-14)
    assert rate(lib, [0, 0, 0, 0.99 * e1 * YOUNG, 0, 0], 0.0, 8, e1, e2) == 0.0
    # a rotated tensor: principal values (3, 1, -2) e1 E in a random frame
    rng = np.random.default_rng(3)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    t = q @ np.diag([3.0, 1.0, -2.0]) @ q.T * e1 * YOUNG
    voigt = [t[0, 0], t[1, 1], t[2, 2], t[0, 1], t[0, 2], t[1, 2]]
    n_act = min(3.0 ** (math.log(8) / math.log(e2 / e1)), 8)
    assert rate(lib, voigt, 0.0, 8, e1, e2) == pytest.approx(n_act ** (1 / 3) / t_fail, rel=1e-9)


# ------------------------------------------------------------------------------------------
# the fix in LAMMPS

def cube(n_side, size, v_rate=0.0, free=True):
    """A basalt cube of n_side^3 particles, side `size` [m], velocity v = v_rate (x - centre)."""
    dx = size / n_side
    x = cubic_lattice([0, 0, 0], [size] * 3, dx)
    x -= x.mean(axis=0)
    return Particles(x=x, m=RHO0 * dx**3, h=1.3 * dx, rho=RHO0, v=v_rate * x)


def test_fix_assigns_in_id_order(lmp, lib, tmp_path):
    p = cube(10, 10.0)
    setup_sph(lmp, p, [-20] * 3, [20] * 3, datafile=str(tmp_path / "c.data"))
    lmp.command("fix fl all rotsph/flaws seed 31")
    lmp.command("run 0")
    V = float(np.sum(p.m / p.rho))
    total, cnt, emin, emax = draw(lib, len(p), 31, volume=V)
    assert np.array_equal(gather(lmp, "i_nflaws"), cnt)
    assert np.allclose(gather(lmp, "d_eps_min"), emin, rtol=1e-14, atol=0)
    assert np.allclose(gather(lmp, "d_eps_max"), emax, rtol=1e-14, atol=0)
    info = [lmp.extract_fix("fl", 0, 1, k) for k in range(7)]
    assert info[0] == total and info[1] == len(p) and info[2] == pytest.approx(V, rel=1e-12)
    assert info[3] == pytest.approx((1 / (WK * V)) ** (1 / WM), rel=1e-13)  # 5.139e-5 for 1000 m3
    assert info[5] == WK and info[6] == WM
    # a second run keeps the flaws (they are drawn once)
    lmp.command("run 0")
    assert np.array_equal(gather(lmp, "i_nflaws"), cnt)


def test_volume_keyword(lmp, tmp_path):
    p = cube(6, 6.0)
    setup_sph(lmp, p, [-20] * 3, [20] * 3, datafile=str(tmp_path / "c.data"))
    lmp.command("fix fl all rotsph/flaws seed 3 volume 1e9")
    lmp.command("run 0")
    assert lmp.extract_fix("fl", 0, 1, 2) == 1e9
    assert gather(lmp, "d_eps_min").min() == pytest.approx((1 / (WK * 1e9)) ** (1 / WM), rel=1e-13)


@pytest.mark.mpi
def test_one_vs_two_ranks(tmp_path):
    # same seed, same data: identical flaws (exactly) and the same damage after 25 steps of tension
    p = cube(10, 10.0, v_rate=10.0)
    data = tmp_path / "cube.data"
    write_data(data, p, [-20] * 3, [20] * 3)
    script = os.path.join(HERE, "fracture_ranks.py")
    mpirun(script, data, tmp_path / "np1.npz", 25, np_=1)
    mpirun(script, data, tmp_path / "np2.npz", 25, np_=2)
    a, b = np.load(tmp_path / "np1.npz"), np.load(tmp_path / "np2.npz")
    assert a["total"] == b["total"]
    for k in ("i_nflaws", "d_eps_min", "d_eps_max"):
        assert np.array_equal(a[k], b[k]), k
    assert a["d_D"].max() > 1e-3  # damage did grow
    assert np.abs(a["d_D"] - b["d_D"]).max() < 1e-9
    assert np.abs(a["time"] - b["time"]) <= 1e-12 * a["time"]


def test_one_flaw_fails_in_2h_over_cg(lmp, tmp_path):
    # One isolated particle (its own body: exactly one flaw) under a constant tensile deviatoric
    # stress, p = 0: s = D^(1/3) grows linearly, s = t c_g / (2h), D = 1 at 2h/c_g = 0.109 s.
    h = 100.0
    sig = 1e7  # sigma_max / E = 1.9e-4, above the flaw's threshold 2.6e-5
    p = Particles(x=[[0.0, 0.0, 0.0]], m=RHO0 * (h / 1.3) ** 3, h=h, rho=RHO0,
                  S=[[sig, -sig / 2, -sig / 2, 0, 0, 0]])
    setup_sph(lmp, p, [-500] * 3, [500] * 3, datafile=str(tmp_path / "p.data"))
    lmp.command("fix fl all rotsph/flaws seed 1")
    lmp.command("run 0")
    assert lmp.extract_fix("fl", 0, 1, 0) == 1
    assert gather(lmp, "d_eps_min")[0] < sig / YOUNG
    t_fail = 2 * h / C_G
    # the first step is set by the damage criterion dt = 0.2 (s + 0.03) / (ds/dt)
    assert lmp.extract_fix("integrate", 0, 1, 2) == pytest.approx(0.2 * 0.03 * t_fail, rel=1e-12)
    t_prev = 0.0
    for _ in range(200):
        lmp.command("run 1 pre no post no")
        t = lmp.get_thermo("time")
        s, D = gather(lmp, "d_D13")[0], gather(lmp, "d_D")[0]
        if D >= 1.0:
            break
        assert s == pytest.approx(t / t_fail, rel=1e-10)
        assert D == pytest.approx(s**3, rel=1e-14)
        t_prev = t
    assert D == 1.0 and gather(lmp, "d_D13")[0] == 1.0
    assert t_prev < t_fail <= t  # failed in the step that crossed 2h/c_g
    lmp.command("run 3 pre no post no")  # and stays failed
    assert gather(lmp, "d_D")[0] == 1.0 and gather(lmp, "d_dD13")[0] == 0.0


def homogeneous(lmp, tmp_path, rate_, *, size=10.0, n_side=10, pair=None, scale_D=0.03, seed=7):
    """A cube whose particles keep the velocity field v = rate (x - centre) (forces zeroed): a
    uniform isotropic strain rate, so every particle sees the same stress until it cracks."""
    p = cube(n_side, size, v_rate=rate_)
    setup_sph(lmp, p, [-size] * 3, [size] * 3, pair=pair, integrate={"scale": ("D", scale_D)},
              datafile=str(tmp_path / "h.data"))
    lmp.command(f"fix fl all rotsph/flaws seed {seed}")
    lmp.command("fix zero all setforce 0.0 0.0 0.0")
    lmp.command("run 0")
    return p


def test_tension_fractures(lmp, tmp_path):
    # imposed expansion at 10/s: the strain passes the strongest flaw (1.4e-4) after 10 us, each
    # particle then fails within 2h/c_g = 1.4 ms / n^(1/3)
    homogeneous(lmp, tmp_path, 10.0)
    lmp.command("run 300 pre no post no")
    assert lmp.get_thermo("time") > 2e-3
    D = gather(lmp, "d_D")
    assert D.min() == 1.0
    # fully damaged: no tension left, no deviatoric stress
    assert gather(lmp, "d_p").min() >= 0.0 and np.abs(gather(lmp, "d2_S")).max() == 0.0


def test_compression_does_not_fracture(lmp, tmp_path):
    homogeneous(lmp, tmp_path, -10.0)
    lmp.command("run 300 pre no post no")
    assert lmp.get_thermo("time") > 2e-3
    assert gather(lmp, "d_p").min() > 1e8  # strongly compressed ...
    assert gather(lmp, "d_D").max() == 0.0 and gather(lmp, "d_D13").max() == 0.0  # ... intact


def test_free_body_tension_vs_compression(tmp_path):
    # A free cube given v = +-10/s (x - centre), no imposed forces: the interior is pulled apart
    # and cracks; the compressed one stays intact until release waves from the corners arrive
    # (about 0.8 ms, a third of the crossing time 10 m / 4593 m/s), so compare at 0.5 ms.
    out = {}
    for sign in (+1, -1):
        lmp = pyrotsph.new_lammps()
        try:
            setup_sph(lmp, cube(10, 10.0, v_rate=sign * 10.0), [-20] * 3, [20] * 3,
                      datafile=str(tmp_path / f"f{sign}.data"))
            lmp.command("fix fl all rotsph/flaws seed 7")
            lmp.command("run 0")
            while lmp.get_thermo("time") < 5e-4:
                lmp.command("run 5 pre no post no")
            out[sign] = gather(lmp, "d_D")
        finally:
            lmp.close()
    assert out[+1].mean() > 0.2 and out[+1].max() > 0.5
    assert out[-1].max() == 0.0


def test_fracture_off_costs_nothing_and_grows_nothing(lmp, tmp_path):
    homogeneous(lmp, tmp_path, 10.0, pair={"fracture": False})
    lmp.command("run 100 pre no post no")
    assert gather(lmp, "d_p").min() < -1e8  # in strong tension ...
    assert gather(lmp, "d_D").max() == 0.0 and np.abs(gather(lmp, "d_dD13")).max() == 0.0


def failure_strain(lmp, rate_):
    """Imposed strain rate * time at which the mean damage crosses 1/2 (linear interpolation)."""
    lmp.command("compute dd all property/atom d_D")
    lmp.command("compute dm all reduce ave c_dd")
    t0, d0 = 0.0, 0.0
    for _ in range(2000):
        lmp.command("run 5 pre no post no")
        t, d = lmp.get_thermo("time"), lmp.extract_compute("dm", 0, 0)
        if d >= 0.5:
            return rate_ * (t0 + (0.5 - d0) * (t - t0) / (d - d0))
        t0, d0 = t, d
    raise AssertionError("no failure")


def test_weibull_volume_scaling(tmp_path):
    # Slow tension (quasi-static: cracks grow in ~1 ms, failure takes ~0.1 s) of two cubes of the
    # same particle count and seed, sides 10 m and 20 m: the failure strain (mean D = 1/2) scales
    # as V^(-1/m), 8^(-1/9) = 0.7937, in the quasi-static limit. The finite crack growth time
    # raises the ratio slightly (a point model: 0.810 at 1e-3/s, 0.799 at 3e-4/s); so the ratio
    # must approach 0.7937 as the rate falls and be within 1.5 % of it at 3e-4/s.
    ratio = {}
    for rate_ in (1e-3, 3e-4):
        eps = {}
        for size in (10.0, 20.0):
            lmp = pyrotsph.new_lammps()
            try:
                homogeneous(lmp, tmp_path, rate_, size=size, scale_D=0.3)
                eps[size] = failure_strain(lmp, rate_)
            finally:
                lmp.close()
            # between the weakest flaw and the strongest of the body (1000 m3: 5.14e-5 to 1.4e-4,
            # times (3K/E)^-1 = 0.66 for the imposed strain of an isotropic expansion)
            w = (1 / (WK * size**3)) ** (1 / WM) * YOUNG / (3 * K_BULK)
            assert w < eps[size] < 3 * w
        ratio[rate_] = eps[20.0] / eps[10.0]
        print(f"rate {rate_:g}/s: failure strains {eps}, ratio {ratio[rate_]:.4f} "
              f"(V^(-1/m) = {8 ** (-1 / WM):.4f})")
    target = 8 ** (-1 / WM)
    assert abs(ratio[3e-4] - target) < abs(ratio[1e-3] - target)
    assert ratio[3e-4] == pytest.approx(target, rel=0.015)
    assert ratio[1e-3] == pytest.approx(target, rel=0.03)


# ------------------------------------------------------------------------------------------
# bad input



@pytest.mark.parametrize("cmd,words", [
    ("fix f all rotsph/flaws", ["missing 'seed"]),
    ("fix f all rotsph/flaws seed", ["seed", "missing its value"]),
    ("fix f all rotsph/flaws seed -4", ["seed must be a positive integer"]),
    ("fix f all rotsph/flaws seed 1.5", ["integer"]),
    ("fix f all rotsph/flaws seed 1 volume -3", ["volume must be positive"]),
    ("fix f all rotsph/flaws seed 1 colour red", ["unknown keyword", "colour"]),
    ("pair_style rotsph/solid fracture maybe", ["maybe"]),
])
def test_flaws_syntax_errors(lmp, tmp_path, cmd, words):
    setup_sph(lmp, cube(4, 4.0), [-10] * 3, [10] * 3, datafile=str(tmp_path / "c.data"))
    expect_error(lmp, cmd, *words)


@pytest.mark.parametrize("coeff,words", [
    ("basalt weibull_m -9", ["weibull_m", "positive"]),
    ("basalt weibull_k 0", ["weibull_k", "positive"]),
    ("basalt cg_frac 2", ["cg_frac"]),
])
def test_bad_weibull_constants(lmp, tmp_path, coeff, words):
    setup_sph(lmp, cube(4, 4.0), [-10] * 3, [10] * 3, datafile=str(tmp_path / "c.data"))
    expect_error(lmp, f"pair_coeff * * {coeff}", *words)


def test_missing_masses(lmp):
    for c in ["units si", "atom_style atomic", "region b block 0 1 0 1 0 1", "create_box 1 b"]:
        lmp.command(c)
    expect_error(lmp, "fix f all rotsph/flaws seed 1", "masses")


def test_material_without_fracture(lmp, tmp_path):
    setup_sph(lmp, cube(4, 4.0), [-10] * 3, [10] * 3, datafile=str(tmp_path / "c.data"),
              materials={1: ("basalt", {"fracture": "none"})})
    lmp.command("fix f all rotsph/flaws seed 1")
    expect_error(lmp, "run 0", "without fracture")


def test_material_without_shear(lmp, tmp_path):
    # a fluid basalt (no shear modulus, so no Young's modulus) runs, but cannot hold flaws
    setup_sph(lmp, cube(4, 4.0), [-10] * 3, [10] * 3, datafile=str(tmp_path / "c.data"),
              materials={1: ("basalt", {"rheology": "none"})})
    lmp.command("run 0")
    lmp.command("fix f all rotsph/flaws seed 1")
    expect_error(lmp, "run 0", "without fracture", "Young")


def test_two_materials_in_one_body(lmp, tmp_path):
    p = cube(4, 4.0)
    p.type[: len(p) // 2] = 2
    setup_sph(lmp, p, [-10] * 3, [10] * 3, datafile=str(tmp_path / "c.data"),
              materials={1: ("basalt", {}), 2: ("basalt", {"weibull_m": 8.0})})
    lmp.command("fix f all rotsph/flaws seed 1")
    expect_error(lmp, "run 0", "different Weibull constants")


def test_empty_group(lmp, tmp_path):
    setup_sph(lmp, cube(4, 4.0), [-10] * 3, [10] * 3, datafile=str(tmp_path / "c.data"))
    lmp.command("group none empty")
    lmp.command("fix f none rotsph/flaws seed 1")
    expect_error(lmp, "run 0", "no atoms")
