"""Shear only within one intact body (pair_style rotsph/solid shear_pairs body, OpenSPH's "sum only
undamaged"), and the method-detail switches: the divergence time-step criterion, the identity
fallback of the correction tensor and damage growth with the h at flaw assignment.

Set-ups are small lattices evaluated with `run 0` (exact numbers, no time integration), so each
check is a sum that can be predicted:
- two basalt blocks (types 1 and 2) on one cubic lattice, touching at z = 0, the upper one sliding
  along x, p = 0 (rho = rho0, e = 0) and a uniform deviatoric stress S_xz in both: within a block
  the pair forces cancel exactly, so the x-force on the upper block is what crosses the contact.
  `body`: pressure and AV only; `all`: S_xz times the contact area;
- a block in a linear shear flow with one fully damaged particle moving on its own: with `body`
  its intact neighbours keep the exact strain rate (the corrected gradient of a linear field).
"""
import os

import numpy as np
import pytest

from conftest import REPO, mpirun
import pyrotsph
from pyrotsph.particles import Particles, cubic_lattice, write_data
from pyrotsph.engine.sph_setup import gather, setup_sph

HERE = os.path.join(REPO, "tests", "scripts")  # the helper scripts run under mpirun
RHO0, MU = 2700.0, 2.27e10
DX, ETA = 1.0, 1.3
BASALT = ("basalt", {"fracture": "none"})
SXZ = 1e6  # [Pa]


def _blocks(nxy=8, nz=4, slide=1.0):
    """Two blocks on one lattice, type 1 below z = 0 and type 2 above; the upper one slides at
    `slide` m/s along x; S_xz = SXZ in both."""
    x = cubic_lattice([0, 0, -nz * DX], [nxy * DX, nxy * DX, nz * DX], DX)
    typ = np.where(x[:, 2] > 0, 2, 1)
    v = np.zeros_like(x)
    v[typ == 2, 0] = slide
    S = np.zeros((len(x), 6))
    S[:, 4] = SXZ
    return Particles(x=x, m=RHO0 * DX**3, h=ETA * DX, rho=RHO0, v=v, S=S, type=typ)


def _force_on_upper(tmp_path, p, **pair):
    lmp = pyrotsph.new_lammps()
    try:
        setup_sph(lmp, p, [-20.0] * 3, [30.0] * 3, pair=pair, materials={1: BASALT, 2: BASALT},
                  datafile=str(tmp_path / "b.data"))
        lmp.command("run 0")
        f = gather(lmp, "f")
    finally:
        lmp.close()
    return f[p.type == 2].sum(axis=0), f


@pytest.fixture(scope="module")
def sliding(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("slide")
    p = _blocks()
    out = {}
    for name, pair in {"body_noav": dict(shear_pairs="body", av="off"),
                       "all_noav": dict(shear_pairs="all", av="off"),
                       "body_av": dict(shear_pairs="body"),
                       "hydro_av": dict(strength=False)}.items():
        out[name] = _force_on_upper(tmp, p, **pair)
    return p, out


def test_sliding_blocks_no_shear_across_bodies(sliding):
    p, out = sliding
    area = (8 * DX) ** 2
    F_all = out["all_noav"][0][0]
    F_body = out["body_noav"][0][0]
    print(f"\nx-force on the upper block / (S_xz A): all {F_all / (SXZ * area):+.4f}, "
          f"body {F_body / (SXZ * area):+.2e}")
    # all: the contact transmits the shear stress, about S_xz times the contact area (the
    # lateral edges lose part of the kernel support)
    assert 0.7 < abs(F_all) / (SXZ * area) < 1.05
    # body: nothing crosses (p = 0, no AV); the within-block pair forces cancel to round-off
    assert abs(F_body) < 1e-12 * abs(F_all)
    # the upper block's particles still feel S from their own block (its free surfaces)
    assert np.abs(out["body_noav"][1][:, 0]).max() > 1e-3 * abs(F_all)


def test_sliding_blocks_only_av_with_body(sliding):
    p, out = sliding
    F_av = out["hydro_av"][0]  # strength off: pressure (0) and AV only
    F_body = out["body_av"][0]
    print(f"\nAV x-force on the sliding block {F_av[0]:.4e} N, body {F_body[0]:.4e} N")
    assert F_av[0] < 0  # AV resists the sliding ...
    assert abs(F_av[0]) > 1e-6 * SXZ * 64
    # ... and is the only force that crosses the contact with `body`
    assert np.abs(F_body - F_av).max() < 1e-10 * abs(F_av[0])


def _sheared_block(tmp_path, pair, kick=(0.5, -0.3, 0.2), n=8, gamma=1.0):
    """Block in v = (gamma z, 0, 0) with a fully damaged particle near the centre given an extra
    velocity `kick`; returns (d2_dS, index of the damaged particle, neighbour mask)."""
    x = cubic_lattice([0, 0, 0], [n * DX] * 3, DX)
    c = np.argmin(np.linalg.norm(x - 0.5 * n * DX, axis=1))
    v = np.zeros_like(x)
    v[:, 0] = gamma * x[:, 2]
    v[c] += np.asarray(kick)
    D = np.zeros(len(x))
    D[c] = 1.0
    p = Particles(x=x, m=RHO0 * DX**3, h=ETA * DX, rho=RHO0, v=v, D=D)
    lmp = pyrotsph.new_lammps()
    try:
        setup_sph(lmp, p, [-10.0] * 3, [20.0] * 3, pair=pair, materials={1: BASALT},
                  datafile=str(tmp_path / "s.data"))
        lmp.command("run 0")
        dS = gather(lmp, "d2_dS")
    finally:
        lmp.close()
    r = np.linalg.norm(x - x[c], axis=1)
    near = (r > 0) & (r < 2 * ETA * DX)
    return dS, c, near


def test_damaged_particle_does_not_change_neighbours_strain_rate(tmp_path):
    gamma = 1.0
    exact = np.array([0, 0, 0, 0, MU * gamma, 0])  # 2 mu eps_xz, eps_xz = gamma/2; S = 0
    scale = MU * gamma
    dS_b, c, near = _sheared_block(tmp_path, {"shear_pairs": "body"})
    dS_a, _, _ = _sheared_block(tmp_path, {"shear_pairs": "all"})
    err_b = np.abs(dS_b[near] - exact).max() / scale
    err_a = np.abs(dS_a[near] - exact).max() / scale
    print(f"\nneighbours of a damaged particle: max |dS - exact|/(mu gamma) body {err_b:.2e}, all {err_a:.3f}")
    assert near.sum() > 20
    assert err_b < 1e-10
    assert err_a > 0.05
    assert np.all(dS_b[c] == 0.0)  # no Hooke rate of its own


def test_rigid_rotation_two_bodies_zero_strain_rate(tmp_path):
    omega = 0.3
    p = _blocks(slide=0.0)
    p.S[:] = 0.0
    cen = p.x.mean(axis=0)
    p.v = np.cross([0.0, 0.0, omega], p.x - cen)
    k = np.argmin(np.linalg.norm(p.x - cen - [0, 0, 0.5], axis=1))
    p.D[k] = 1.0
    lmp = pyrotsph.new_lammps()
    try:
        setup_sph(lmp, p, [-20.0] * 3, [30.0] * 3, pair={"shear_pairs": "body"},
                  materials={1: BASALT, 2: BASALT}, datafile=str(tmp_path / "r.data"))
        lmp.command("run 0")
        divv, dS = gather(lmp, "d_divv"), gather(lmp, "d2_dS")
    finally:
        lmp.close()
    assert np.abs(divv).max() < 1e-12 * omega
    assert np.abs(dS).max() < 1e-11 * 2 * MU * omega


@pytest.mark.mpi
def test_shear_pairs_one_vs_two_ranks(tmp_path):
    # two blocks (types 1, 2) pressed together and sliding, a fifth of the particles (at random)
    # fully damaged and moving on their own: every branch of `shear_pairs body` acts, and ghosts
    # need their "carries shear" flags (wrong flags on ghosts change the intact neighbours)
    rng = np.random.default_rng(8)
    x = cubic_lattice([0, 0, -4.0], [8.0, 8.0, 4.0], DX)
    typ = np.where(x[:, 2] > 0, 2, 1)
    v = np.zeros_like(x)
    v[typ == 2] = [20.0, 0.0, -30.0]
    D = np.zeros(len(x))
    D[rng.random(len(x)) < 0.2] = 1.0
    v[D == 1] += rng.normal(0.0, 10.0, (int(D.sum()), 3))
    p = Particles(x=x, m=RHO0, h=ETA, rho=RHO0, v=v, D=D, type=typ)
    data = tmp_path / "blocks.data"
    # off-centre box: a cut at x, y = 4.2 or z = 1.2 crosses a block (z = 0 would split the bodies)
    write_data(data, p, [-25.8, -25.8, -28.8], [34.2, 34.2, 31.2])
    script = os.path.join(HERE, "mpi_sph_run.py")
    mpirun(script, data, tmp_path / "np1.npz", 30, np_=1)
    mpirun(script, data, tmp_path / "np2.npz", 30, np_=2)
    a, b = np.load(tmp_path / "np1.npz"), np.load(tmp_path / "np2.npz")
    assert np.abs(a["d2_S"]).max() > 1e6  # the contact stressed the blocks
    for key in ("x", "v", "d_rho", "d_e", "d2_S"):
        err = np.abs(a[key] - b[key]).max() / np.abs(a[key]).max()
        print(f"{key}: {err:.3g}")
        assert err < 1e-9, key


def test_compatible_energy_conserved_with_body_pairs(tmp_path):
    # two elastic blocks (types 1, 2) collide obliquely, some particles fully damaged: the pair
    # forces that act (shear only within a body) hand their work to e, K + U conserved to round-off
    solid = ("linear", {"rho0": 1.0, "c0": 1.2, "shear": 0.5})
    dx = 0.1
    x = cubic_lattice([0, 0, -0.3], [0.6, 0.6, 0.3], dx)
    typ = np.where(x[:, 2] > 0, 2, 1)
    x[typ == 2, 2] += 0.02
    v = np.zeros_like(x)
    v[typ == 2] = [0.3, 0.0, -0.4]
    D = np.zeros(len(x))
    D[(x[:, 2] < 0) & (x[:, 2] > -0.1) & (x[:, 0] < 0.2)] = 1.0
    p = Particles(x=x, m=dx**3, h=1.3 * dx, rho=1.0, e=1.0, v=v, D=D, type=typ)
    m = p.m
    lmp = pyrotsph.new_lammps()
    try:
        setup_sph(lmp, p, [-2.0] * 3, [2.0] * 3, pair={"energy": "compatible", "shear_pairs": "body"},
                  materials={1: solid, 2: solid}, integrate={"scheme": "leapfrog"},
                  datafile=str(tmp_path / "e.data"))

        def total():
            vv = gather(lmp, "v")
            return np.sum(m * gather(lmp, "d_e")) + 0.5 * np.sum(m[:, None] * vv * vv)

        lmp.command("run 0")
        e0, k0 = total(), 0.5 * np.sum(m[:, None] * v * v)
        worst = 0.0
        for _ in range(4):
            lmp.command("run 50 pre no post no")
            worst = max(worst, abs(total() - e0) / k0)
        S = gather(lmp, "d2_S")
        moved = np.abs(np.sum(m * gather(lmp, "d_e")) - np.sum(m * p.e)) / k0
    finally:
        lmp.close()
    print(f"\ncompatible energy, body pairs: max |dE|/K0 {worst:.2e}; energy exchanged {moved:.3f} K0")
    assert np.abs(S).max() > 0 and moved > 1e-3  # the contact did work
    assert worst < 1e-10


# --- the method-detail switches ----------------------------------------------------------------
def test_divergence_criterion_limits_dt(lmp, tmp_path):
    # a cube compressed uniformly at v = -rate (x - c) (forces zeroed): div v = -3 rate exactly
    # (corrected gradient of a linear field), p = 0 and no shear at t = 0, so the step is the
    # divergence criterion C / (3 rate), far below the CFL step 0.25 h / c = 1e-4 s (cd off: the AV
    # heating of e = 0 would set a tiny value-to-derivative step)
    rate, C = 100.0, 0.005
    x = cubic_lattice([0, 0, 0], [6.0] * 3, DX)
    p = Particles(x=x, m=RHO0, h=ETA, rho=RHO0, v=-rate * (x - x.mean(axis=0)))
    setup_sph(lmp, p, [-10.0] * 3, [20.0] * 3, materials={1: BASALT}, integrate={"divergence": C, "cd": 0},
              datafile=str(tmp_path / "c.data"))
    lmp.command("fix zero all setforce 0.0 0.0 0.0")
    lmp.command("run 0")
    assert np.abs(gather(lmp, "d_divv") + 3 * rate).max() < 1e-9 * rate
    dt, dt_cfl, dt_div = (lmp.extract_fix("integrate", 0, 1, k) for k in (0, 1, 8))
    assert dt_div == pytest.approx(C / (3 * rate), rel=1e-9)
    assert dt == dt_div and dt_cfl > 5 * dt_div


def test_cfl_per_particle_with_two_h(lmp, tmp_path):
    # a resolved impactor has its own, smaller h: the CFL step is the smallest C h_i / c_i, and
    # the pair sums use the symmetrised h_ij, so the momentum stays zero to round-off
    p = _blocks(slide=0.0)
    p.h[p.type == 2] = 0.25 * ETA * DX
    p.v[p.type == 2, 2] = -50.0
    setup_sph(lmp, p, [-20.0] * 3, [30.0] * 3, materials={1: BASALT, 2: BASALT},
              integrate={"cd": 0, "accel": "off"}, datafile=str(tmp_path / "h.data"))
    lmp.command("run 0")
    h, c, f = gather(lmp, "radius"), gather(lmp, "d_cs"), gather(lmp, "f")
    assert lmp.extract_fix("integrate", 0, 1, 1) == pytest.approx(0.25 * np.min(h / c), rel=1e-14)
    assert lmp.extract_fix("integrate", 0, 1, 0) == pytest.approx(0.25 * 0.25 * ETA * DX / c.max(), rel=1e-12)
    assert np.abs(f.sum(axis=0)).max() < 1e-12 * np.abs(f).sum()


@pytest.mark.parametrize("evolve_h", [True, False])
def test_evolve_h_switch(tmp_path, evolve_h):
    # uniform compression: dh/dt = (h/3) div v = -rate h, or 0 with evolve_h no (h constant)
    rate = 10.0
    x = cubic_lattice([0, 0, 0], [5.0] * 3, DX)
    p = Particles(x=x, m=RHO0, h=ETA, rho=RHO0, v=-rate * (x - x.mean(axis=0)))
    lmp = pyrotsph.new_lammps()
    try:
        setup_sph(lmp, p, [-10.0] * 3, [20.0] * 3, pair={"evolve_h": evolve_h}, materials={1: BASALT},
                  datafile=str(tmp_path / "h.data"))
        lmp.command("run 0")
        dh = gather(lmp, "d_dh")
    finally:
        lmp.close()
    expect = -rate * ETA if evolve_h else 0.0
    assert np.abs(dh - expect).max() <= 1e-9 * rate * ETA


def test_hooke_rotation_switch(tmp_path):
    # a rigidly rotating pre-stressed block: zero strain rate, so dS/dt is the Jaumann term
    # Omega S - S Omega with hooke_rotation yes, and exactly 0 without (OpenSPH's Hooke's law)
    omega = 0.2
    S0 = np.array([1e7, -4e6, -6e6, 3e6, -2e6, 5e6])
    x = cubic_lattice([0, 0, 0], [5.0] * 3, DX)
    c = x.mean(axis=0)
    out = {}
    for rot in (True, False):
        p = Particles(x=x, m=RHO0, h=ETA, rho=RHO0, v=np.cross([0.0, 0.0, omega], x - c),
                      S=np.tile(S0, (len(x), 1)))
        lmp = pyrotsph.new_lammps()
        try:
            setup_sph(lmp, p, [-10.0] * 3, [20.0] * 3, pair={"hooke_rotation": rot}, materials={1: BASALT},
                      datafile=str(tmp_path / f"r{rot}.data"))
            lmp.command("run 0")
            out[rot] = gather(lmp, "d2_dS")
        finally:
            lmp.close()
    Sf = np.array([[S0[0], S0[3], S0[4]], [S0[3], S0[1], S0[5]], [S0[4], S0[5], S0[2]]])
    Om = np.array([[0.0, -omega, 0.0], [omega, 0.0, 0.0], [0.0, 0.0, 0.0]])
    J = Om @ Sf - Sf @ Om
    jaumann = np.array([J[0, 0], J[1, 1], J[2, 2], J[0, 1], J[0, 2], J[1, 2]])
    assert np.abs(out[True] - jaumann).max() < 1e-9 * np.abs(S0).max() * omega
    assert np.abs(out[False]).max() < 1e-9 * np.abs(S0).max() * omega


def _pair_gradient(tmp_path, pair):
    # two particles: M = V (-F) r r^T has rank 1 (det = 0)
    p = Particles(x=[[0.0, 0, 0], [1.0, 0, 0]], m=RHO0, h=ETA, rho=RHO0,
                  v=[[0.0, 0, 0], [-3.0, 2.0, 0.5]])
    lmp = pyrotsph.new_lammps()
    try:
        setup_sph(lmp, p, [-10.0] * 3, [10.0] * 3, pair=pair, materials={1: BASALT},
                  datafile=str(tmp_path / "p.data"))
        lmp.command("run 0")
        return gather(lmp, "d_divv"), gather(lmp, "d2_dS")
    finally:
        lmp.close()


def test_identity_fallback_is_the_uncorrected_gradient(tmp_path):
    d_id, s_id = _pair_gradient(tmp_path, {"correction_fallback": "identity"})
    d_un, s_un = _pair_gradient(tmp_path, {"correction": False})
    d_pi, s_pi = _pair_gradient(tmp_path, {"correction_fallback": "pinv"})
    print(f"\ntwo particles: div v identity {d_id[0]:.6g}, uncorrected {d_un[0]:.6g}, pinv {d_pi[0]:.6g}")
    assert np.array_equal(d_id, d_un) and np.array_equal(s_id, s_un)
    # the pseudo-inverse rescales the gradient along the pair: the exact finite difference
    assert d_pi[0] == pytest.approx(-3.0 / 1.0, rel=1e-12)
    assert abs(d_un[0] / d_pi[0] - 1) > 0.1


def _damage_rates(tmp_path, damage_h):
    # one particle with one flaw under tension (as test_fracture): ds/dt = c_g / (2 h)
    h = 100.0
    sig = 1e7
    p = Particles(x=[[0.0, 0.0, 0.0]], m=RHO0 * (h / 1.3) ** 3, h=h, rho=RHO0,
                  S=[[sig, -sig / 2, -sig / 2, 0, 0, 0]])
    lmp = pyrotsph.new_lammps()
    try:
        setup_sph(lmp, p, [-500] * 3, [500] * 3, pair={"damage_h": damage_h},
                  datafile=str(tmp_path / f"d_{damage_h}.data"))
        lmp.command("fix fl all rotsph/flaws seed 1")
        lmp.command("run 0")
        r0, hf = gather(lmp, "d_dD13")[0], gather(lmp, "d_h_flaw")[0]
        lmp.command(f"set atom 1 diameter {4 * h}")  # h doubled after the flaws were set
        lmp.command("run 0")
        assert gather(lmp, "radius")[0] == 2 * h
        return r0, hf, gather(lmp, "d_dD13")[0]
    finally:
        lmp.close()


def test_damage_grows_with_the_h_at_flaw_assignment(tmp_path):
    r0, hf, r_init = _damage_rates(tmp_path, "initial")
    r0c, _, r_cur = _damage_rates(tmp_path, "current")
    print(f"\nds/dt: at assignment {r0:.6g} 1/s; after h doubled: initial-h {r_init:.6g}, current-h {r_cur:.6g}")
    assert hf == 100.0
    assert r0 > 0 and r0c == r0
    assert r_init == pytest.approx(r0, rel=1e-14)
    assert r_cur == pytest.approx(0.5 * r0, rel=1e-14)
