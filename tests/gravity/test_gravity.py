"""fix rotsph/gravity: Barnes-Hut accuracy against direct summation, conservation, MPI
independence, the uniform-sphere energy, softening kernels and input checking.

Numbers come from shared REFERENCE.md section 5 (tree errors, -3GM^2/(5R)) or exact formulas.
"""
import os

import numpy as np
import pytest
from scipy import integrate

import pyrotsph
from pyrotsph.particles import sphere
from pyrotsph.engine.sph_setup import gather

from conftest import REPO, mpirun

G = 6.674e-11
RHO = 2700.0
RADIUS = 5000.0


# ----------------------------------------------------------------------------- helpers
def write_atoms(path, x, m, h, box=None):
    """Minimal atom_style sphere data file: diameter 2h, density such that mass = m."""
    x = np.asarray(x, float).reshape(-1, 3)
    n = len(x)
    m = np.broadcast_to(np.asarray(m, float), (n,))
    h = np.broadcast_to(np.asarray(h, float), (n,))
    if box is None:
        ext = np.abs(x).max() + 4 * h.max() + 1.0
        box = (-float(ext), float(ext))
    dens = m / (4.0 / 3.0 * np.pi * h**3)
    with open(path, "w") as f:
        f.write(f"gravity test\n\n{n} atoms\n1 atom types\n\n")
        for ax in "xyz":
            f.write(f"{box[0]!r} {box[1]!r} {ax}lo {ax}hi\n")
        f.write("\nAtoms # sphere\n\n")
        np.savetxt(f, np.column_stack([np.arange(1, n + 1), np.ones(n), 2 * h, dens, x]),
                   fmt=["%d", "%d"] + ["%.17g"] * 5)
    return path


def run_gravity(datafile, fixargs, extra=()):
    """Evaluate the fix once (run 0) on 1 rank: (accelerations ordered by ID, masses, PE, lmp)."""
    lmp = pyrotsph.new_lammps()
    for c in ["units si", "atom_style sphere", "atom_modify map array", "boundary f f f",
              f"read_data {datafile}", *extra, f"fix grav all rotsph/gravity {fixargs}", "run 0"]:
        lmp.command(c)
    f = gather(lmp, "f")
    m = gather(lmp, "rmass")
    pe = lmp.extract_fix("grav", 0, 0)
    return f / m[:, None], m, pe, lmp


def spline_g(r, h):
    """Cubic-spline gravity kernel (Price & Monaghan 2007): force over r, per unit G m."""
    q = r / h
    qs = np.maximum(q, 1e-100)
    inner = (4 / 3 - 1.2 * q**2 + 0.5 * q**3) / h**3
    outer = (8 / 3 - 3 * q + 1.2 * q**2 - q**3 / 6 - 1 / (15 * qs**3)) / h**3
    return np.where(q < 1, inner, np.where(q < 2, outer, 1 / np.maximum(r, 1e-100) ** 3))


def spline_phi(r, h):
    """Its potential per unit G m (-1/r for q >= 2)."""
    q = r / h
    qs = np.maximum(q, 1e-100)
    inner = (2 / 3 * q**2 - 0.3 * q**4 + 0.1 * q**5 - 1.4) / h
    outer = (4 / 3 * q**2 - q**3 + 0.3 * q**4 - q**5 / 30 - 1.6 + 1 / (15 * qs)) / h
    return np.where(q < 1, inner, np.where(q < 2, outer, -1 / np.maximum(r, 1e-100)))


def direct_accel(x, m, h, chunk=400):
    """O(N^2) reference with SPH softening, h_ij = (h_i + h_j)/2."""
    n = len(x)
    a = np.empty((n, 3))
    for s in range(0, n, chunk):
        e = min(n, s + chunk)
        d = x[s:e, None, :] - x[None, :, :]
        r = np.sqrt(np.einsum("ijk,ijk->ij", d, d))
        g = spline_g(r, 0.5 * (h[s:e, None] + h[None, :]))
        g[np.arange(e - s), np.arange(s, e)] = 0.0
        a[s:e] = -G * np.einsum("ij,ijk->ik", g * m[None, :], d)
    return a


def rms_rel(a, ref):
    return float(np.sqrt(np.mean(np.sum((a - ref) ** 2, 1) / np.sum(ref**2, 1))))


# ----------------------------------------------------------------------------- fixtures
@pytest.fixture(scope="module")
def ball(tmp_path_factory):
    """A uniform basalt sphere, R = 5 km, N >= 1e4, with its direct-summation accelerations."""
    p = sphere(RADIUS, 10500, RHO)
    assert len(p) >= 10000
    path = write_atoms(str(tmp_path_factory.mktemp("grav") / "ball.data"), p.x, p.m, p.h)
    return {"path": path, "x": p.x, "m": p.m, "h": p.h, "a": direct_accel(p.x, p.m, p.h)}


@pytest.fixture(scope="module")
def errors(ball):
    """RMS relative force error of the tree for (theta, order)."""
    out = {}
    for theta, order in [(0.3, 3), (0.5, 0), (0.5, 2), (0.5, 3), (0.7, 3)]:
        a, _, _, lmp = run_gravity(ball["path"], f"theta {theta} order {order}")
        lmp.close()
        out[(theta, order)] = rms_rel(a, ball["a"])
    print("rms relative force errors:", {f"theta={t} order={o}": f"{e:.2e}" for (t, o), e in out.items()})
    return out


# ----------------------------------------------------------------------------- accuracy
def test_direct_method_matches_numpy(ball):
    a, _, _, lmp = run_gravity(ball["path"], "method direct")
    lmp.close()
    assert rms_rel(a, ball["a"]) < 1e-12


def test_octupole_error_theta_05(errors):
    assert errors[(0.5, 3)] <= 5e-4  # REFERENCE.md: 3.3e-4


def test_octupole_error_theta_07(errors):
    assert errors[(0.7, 3)] <= 3e-3  # REFERENCE.md: 1.9e-3


def test_error_falls_with_theta(errors):
    assert errors[(0.3, 3)] < errors[(0.5, 3)] < errors[(0.7, 3)]


def test_error_falls_with_order(errors):
    assert errors[(0.5, 3)] < errors[(0.5, 2)] < errors[(0.5, 0)]
    assert errors[(0.5, 0)] <= 1.5e-2  # REFERENCE.md: monopole 7.0e-3
    assert errors[(0.5, 2)] <= 2e-3  # REFERENCE.md: quadrupole 9.8e-4


def test_momentum_conserved(ball):
    a, m, _, lmp = run_gravity(ball["path"], "theta 0.5")
    lmp.close()
    f = a * m[:, None]
    scale = np.linalg.norm(f, axis=1).sum()
    # the tree is not symmetric: a net force at the level of its errors / sqrt(N) (measured 4e-6)
    assert np.linalg.norm(f.sum(0)) / scale < 3e-5
    a, m, _, lmp = run_gravity(ball["path"], "method direct")
    lmp.close()
    f = a * m[:, None]
    assert np.linalg.norm(f.sum(0)) / scale < 1e-13


def test_uniform_sphere_potential_energy(ball):
    _, m, pe, lmp = run_gravity(ball["path"], "theta 0.5")
    lmp.close()
    exact = -3.0 * G * m.sum() ** 2 / (5.0 * RADIUS)
    assert abs(pe / exact - 1.0) < 0.01
    # and the tree's energy agrees with the direct sum
    _, _, pe_direct, lmp = run_gravity(ball["path"], "method direct")
    lmp.close()
    assert abs(pe / pe_direct - 1.0) < 1e-4


# ----------------------------------------------------------------------------- MPI
@pytest.mark.mpi
def test_one_and_two_ranks_agree(tmp_path):
    p = sphere(RADIUS, 3000, RHO)
    data = write_atoms(str(tmp_path / "s.data"), p.x, p.m, p.h)
    script = os.path.join(REPO, "tests", "scripts", "gravity_ranks.py")
    res = {}
    for np_ in (1, 2):
        out = str(tmp_path / f"r{np_}.npz")
        # 12 steps of 100 s (free fall ~ 2300 s): atoms cross the rank boundary; cache every 3
        mpirun(script, data, out, 12, 100.0, "theta", 0.6, "every", 3, np_=np_)
        res[np_] = np.load(out)
    assert int(res[2]["nprocs"][0]) == 2
    # docs/fix_rotsph_gravity.md: forces (so the trajectory) identical to the last bit on 1 and 2 ranks
    np.testing.assert_array_equal(res[1]["f0"], res[2]["f0"])
    np.testing.assert_array_equal(res[1]["x1"], res[2]["x1"])
    # the energy is a sum over each rank's atoms, then over ranks: the order differs (measured 2e-15)
    assert np.allclose(res[1]["pe"], res[2]["pe"], rtol=1e-13, atol=0)
    assert int(res[1]["nev"][0]) == int(res[2]["nev"][0]) == 6  # run 0, setup of run 12, steps 3 6 9 12


# ----------------------------------------------------------------------------- re-use
@pytest.mark.parametrize("kw, expected", [("", 11), ("every 5", 3), ("reuse 40.0", 3)])
def test_evaluation_count(tmp_path, kw, expected):
    p = sphere(RADIUS, 200, RHO)
    data = write_atoms(str(tmp_path / "s.data"), p.x, p.m, p.h)
    _, _, _, lmp = run_gravity(data, kw)
    lmp.command("fix move all nve")
    lmp.command("timestep 10.0")
    lmp.command("run 10")  # setup + steps 1..10 / 5, 10 / 4, 8 (t >= 40 s since the last)
    assert lmp.extract_fix("grav", 0, 1, 0) - 1 == expected
    lmp.close()


# ----------------------------------------------------------------------------- softening
def two_body(tmp_path, r, h, soften, h2=None):
    """PE and the force on atom 1 for two particles (1e6 and 2e6 kg) r apart along x."""
    h2 = h if h2 is None else h2
    data = write_atoms(str(tmp_path / "two.data"), [[0.0, 0.0, 0.0], [r, 0.0, 0.0]], [1.0e6, 2.0e6],
                       [h, h2], box=(-10.0, 10.0))
    a, m, pe, lmp = run_gravity(data, f"soften {soften}")
    lmp.close()
    return pe, a[0] * m[0]


def test_spline_softening_matches_kernel(tmp_path):
    h, m1, m2 = 1.0, 1.0e6, 2.0e6
    hij = h
    for r in [0.0, 0.3, 0.99, 1.5, 1.99, 2.5]:
        pe, f = two_body(tmp_path, r, h, "sph")
        assert np.all(np.isfinite(f))
        # energy = G m1 m2 times the kernel's analytic potential
        assert pe == pytest.approx(G * m1 * m2 * float(spline_phi(np.array(r), hij)), rel=1e-12)
        # force = -dU/dr, by a central difference of the fix's own energy
        eps = 1e-4
        if r >= eps:
            up, _ = two_body(tmp_path, r + eps, h, "sph")
            dn, _ = two_body(tmp_path, r - eps, h, "sph")
            assert f[0] == pytest.approx((up - dn) / (2 * eps), rel=1e-5)
        else:
            assert np.abs(f).max() == 0.0
    # Newtonian beyond the support 2 h_ij
    pe, f = two_body(tmp_path, 2.5, h, "sph")
    assert f[0] == pytest.approx(G * m1 * m2 / 2.5**2, rel=1e-13)
    assert pe == pytest.approx(-G * m1 * m2 / 2.5, rel=1e-13)


def sphere_pair_P(r, a, b):
    """<1/|x-y|> over two homogeneous spheres by quadrature (independent of the closed form)."""
    def I(s):  # integral_0^s g(u) u du, g the potential shape of sphere a
        return (6 * a * a * s * s - s**4) / (8 * a**3) if s <= a else s - 3 * a / 8

    def shell(t):
        return (I(r + t) - I(abs(r - t))) / (2 * r * t)

    val, _ = integrate.quad(lambda t: 3 * t * t / b**3 * shell(t), 0, b, points=[abs(a - r), r], limit=200)
    return val


@pytest.mark.parametrize("a, b", [(1.0, 1.0), (1.0, 0.5), (0.3, 1.2)])
def test_sphere_softening(tmp_path, a, b):
    m1, m2 = 1.0e6, 2.0e6
    for r in [0.05, 0.4, 0.75, 1.1, 1.6, 2.3]:
        pe, f = two_body(tmp_path, r, a, "sphere", h2=b)
        assert pe == pytest.approx(-G * m1 * m2 * sphere_pair_P(r, a, b), rel=1e-9)
        eps = 1e-5
        up, _ = two_body(tmp_path, r + eps, a, "sphere", h2=b)
        dn, _ = two_body(tmp_path, r - eps, a, "sphere", h2=b)
        assert f[0] == pytest.approx((up - dn) / (2 * eps), rel=1e-5)
        if r >= a + b:
            assert f[0] == pytest.approx(G * m1 * m2 / r**2, rel=1e-13)
    pe, f = two_body(tmp_path, 0.0, a, "sphere", h2=b)
    assert np.abs(f).max() == 0.0 and np.isfinite(pe)


def test_group_only(tmp_path):
    """An atom outside the fix group neither feels nor exerts gravity."""
    p = sphere(RADIUS, 300, RHO)
    x = np.vstack([p.x, [[3 * RADIUS, 0.0, 0.0]]])
    m = np.append(p.m, 1e15)
    h = np.append(p.h, p.h[0])
    data = write_atoms(str(tmp_path / "g.data"), x, m, h)
    lmp = pyrotsph.new_lammps()
    for c in ["units si", "atom_style sphere", "atom_modify map array", "boundary f f f",
              f"read_data {data}", f"group body id 1:{len(p)}",
              "fix grav body rotsph/gravity method direct", "run 0"]:
        lmp.command(c)
    f = gather(lmp, "f")
    lmp.close()
    assert np.abs(f[-1]).max() == 0.0
    ref = direct_accel(p.x, p.m, p.h) * p.m[:, None]
    assert np.abs(f[:-1] - ref).max() <= 1e-10 * np.abs(ref).max()


# ----------------------------------------------------------------------------- bad input
@pytest.mark.parametrize("args, words", [
    ("theta 0", "theta"),
    ("theta -0.5", "theta"),
    ("theta", "missing"),
    ("order 1", "order"),
    ("soften plummer", "softening"),
    ("foo 1", "unknown keyword"),
    ("G -1", "G must be"),
    ("every 0", "every"),
    ("every 2 reuse 1.0", "either"),
    ("theta abc", "theta"),
    ("method fmm", "method"),
])
def test_bad_input(tmp_path, args, words):
    data = write_atoms(str(tmp_path / "b.data"), [[0.0, 0.0, 0.0], [1.0, 0.0, 0.0]], 1.0, 0.1)
    lmp = pyrotsph.new_lammps()
    for c in ["units si", "atom_style sphere", f"read_data {data}"]:
        lmp.command(c)
    with pytest.raises(Exception, match=words):
        lmp.command(f"fix grav all rotsph/gravity {args}")
    lmp.close()


def test_needs_per_atom_mass():
    lmp = pyrotsph.new_lammps()
    for c in ["units si", "atom_style atomic", "region b block 0 1 0 1 0 1", "create_box 1 b",
              "create_atoms 1 single 0.5 0.5 0.5", "mass 1 1.0", "fix grav all rotsph/gravity"]:
        lmp.command(c)
    with pytest.raises(Exception, match="per-atom masses"):
        lmp.command("run 0")
    lmp.close()


def test_compute_gravpe_reports_the_potential_energy(tmp_path):
    """compute rotsph/gravpe: the energy of two point masses, -G m1 m2 / r, and clear errors."""
    data = write_atoms(tmp_path / "two.data", [[0, 0, 0], [1000.0, 0, 0]], [1e12, 3e12], 1.0)
    acc, m, pe_fix, lmp = run_gravity(data, "soften none",
                                      extra=())
    lmp.command("compute pe all rotsph/gravpe grav")
    lmp.command("thermo_style custom step c_pe")
    lmp.command("run 0")
    pe = lmp.extract_compute("pe", 0, 0)
    assert pe == pytest.approx(-G * 1e12 * 3e12 / 1000.0, rel=1e-12)
    assert pe == pytest.approx(pe_fix, rel=1e-12)
    with pytest.raises(Exception, match="not a fix rotsph/gravity"):
        lmp.command("fix other all nve")
        lmp.command("compute bad all rotsph/gravpe other")
        lmp.command("thermo_style custom step c_bad")
        lmp.command("run 0")
    lmp.close()
