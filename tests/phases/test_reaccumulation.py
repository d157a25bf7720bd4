"""The N-body (reaccumulation) phase: hand-off, fix rotsph/merge (merge / bounce / overlaps),
escapes, the Python driver, conservation, 1 vs 2 ranks, and bad input.

Criteria and defaults from shared REFERENCE.md section 8 (the method's Eqs. 18-20): merge if
f_v |dv|^2 < 2 G (m1 + m2) / (r1 + r2) and f_w |omega|^2 <= G M / r_m^3, else bounce with normal
restitution 0.5 and tangential 1; mergers conserve mass, volume, momentum and angular momentum
(orbital + spins, I = 0.4 m r^2).
"""
import os

import numpy as np
import pytest

import pyrotsph
from conftest import REPO, mpirun
from pyrotsph.phases.handoff import Spheres, handoff, write_nbody_data
from pyrotsph.phases.nbody import cold_cloud, find_escapers, run_reaccumulation

HERE = os.path.join(REPO, "tests", "scripts")  # the helper scripts run under mpirun
G = 6.674e-11
RHO = 2700.0
FAR = 1e12  # an escape radius nothing reaches


def mass_of(r, rho=RHO):
    return 4.0 / 3.0 * np.pi * r**3 * rho


def totals(s: Spheres):
    return s.mass, s.volume, s.momentum, s.angular_momentum()


def pair(r1, r2, gap_x, b, u, w1=(0, 0, 0), w2=(0, 0, 0)):
    """Sphere 1 at rest-frame origin side, sphere 2 at (gap_x, b, 0) relative to it, approaching
    along -x with relative speed u; centre of mass at rest at the origin."""
    m1, m2 = mass_of(r1), mass_of(r2)
    M = m1 + m2
    dx = np.array([gap_x, b, 0.0])
    x1, x2 = -m2 / M * dx, m1 / M * dx
    dv = np.array([-u, 0.0, 0.0])
    v1, v2 = -m2 / M * dv, m1 / M * dv
    return Spheres(x=[x1, x2], v=[v1, v2], m=[m1, m2], r=[r1, r2], omega=[w1, w2])


def merger_spin(s: Spheres):
    """Spin of the would-be merger (same formula as hard_sphere.h) and its critical value."""
    M = s.m.sum()
    rm = np.cbrt((s.r**3).sum())
    mu = s.m[0] * s.m[1] / M
    L = mu * np.cross(s.x[1] - s.x[0], s.v[1] - s.v[0]) + ((0.4 * s.m * s.r**2)[:, None] * s.omega).sum(0)
    return L / (0.4 * M * rm**2), np.sqrt(G * M / rm**3)


# ---------------------------------------------------------------------------------------------
# hand-off
def test_handoff_radius_volume_and_spin():
    rng = np.random.default_rng(0)
    n = 50
    m = rng.uniform(1e9, 2e9, n)
    rho = rng.uniform(2000.0, 3000.0, n)
    w = rng.normal(size=(n, 3)) * 1e-4
    st = dict(x=rng.normal(size=(n, 3)) * 1e3, v=rng.normal(size=(n, 3)), m=m, rho=rho,
              h=np.full(n, 50.0), type=np.ones(n, int), e=np.zeros(n), D=np.ones(n))
    ho = handoff(st, omega=w)
    s = ho.spheres
    assert np.allclose(4.0 / 3.0 * np.pi * s.r**3, m / rho, rtol=1e-14)  # equal volume
    assert np.array_equal(s.m, m) and np.array_equal(s.omega, w) and np.array_equal(s.v, st["v"])
    assert ho.removed.count == 0 and ho.mass_budget_error == 0.0
    assert np.array_equal(handoff(st).spheres.omega, np.zeros((n, 3)))  # spin defaults to zero
    # straight from an SPH particle set: the spheres fill the body's volume
    from pyrotsph.particles import sphere

    p = sphere(1000.0, 500, RHO)
    assert handoff(p).spheres.volume == pytest.approx(4 / 3 * np.pi * 1000.0**3, rel=1e-12)


def test_handoff_sublimation_keeps_the_statistics(tmp_path):
    n = 40
    x = np.column_stack([np.arange(n) * 300.0, np.zeros(n), np.zeros(n)])
    v = np.tile([1.0, 2.0, 0.0], (n, 1)) * np.arange(n)[:, None]
    m = np.full(n, 1e10)
    e = np.where(np.arange(n) % 4 == 0, 5e8, 1e5)  # every 4th particle is vapour
    ho = handoff(dict(x=x, v=v, m=m, rho=RHO, e=e), sublimation_energy=4.87e8)
    gone = e > 4.87e8
    assert ho.removed.count == gone.sum() == 10
    assert ho.removed.mass == pytest.approx(m[gone].sum(), rel=1e-15)
    assert np.allclose(ho.removed.momentum, (m[gone, None] * v[gone]).sum(0), rtol=1e-15)
    assert abs(ho.mass_budget_error) < 1e-15
    assert len(ho.spheres) == n - 10
    # the data file carries mass (as density x volume), radius and spin to LAMMPS
    ho.spheres.omega[:, 2] = 1e-4
    path = write_nbody_data(tmp_path / "h.data", ho.spheres)
    lmp = pyrotsph.new_lammps()
    for c in ["units si", "atom_style sphere", "atom_modify map array", "boundary m m m", f"read_data {path}"]:
        lmp.command(c)
    from pyrotsph.engine.sph_setup import gather

    assert np.allclose(gather(lmp, "rmass"), ho.spheres.m, rtol=1e-14)
    assert np.allclose(gather(lmp, "radius"), ho.spheres.r, rtol=1e-15)
    assert np.allclose(gather(lmp, "omega")[:, 2], 1e-4, rtol=1e-15)
    lmp.close()


@pytest.mark.parametrize("kw,field", [
    (dict(time=1.0, impact_time=2.0), "time"),
    (dict(time=1.0), "time"),
    (dict(sublimation_energy=-1.0), "sublimation_energy"),
    (dict(omega=np.zeros((3, 3))), "omega"),
])
def test_handoff_bad_input(kw, field):
    st = dict(x=np.zeros((5, 3)), v=np.zeros((5, 3)), m=np.ones(5), rho=RHO, e=np.zeros(5))
    with pytest.raises(ValueError, match=field):
        handoff(st, **kw)


def test_handoff_bad_state():
    with pytest.raises(ValueError, match="state.rho"):
        handoff(dict(x=np.zeros((2, 3)), m=np.ones(2), rho=[1.0, -1.0]))
    with pytest.raises(ValueError, match="state.e"):
        handoff(dict(x=np.zeros((2, 3)), m=np.ones(2), rho=RHO), sublimation_energy=1e6)


# ---------------------------------------------------------------------------------------------
# two spheres
def test_slow_pair_merges_conserving_everything():
    r1, r2 = 100.0, 70.0
    R = r1 + r2
    vesc = np.sqrt(2 * G * (mass_of(r1) + mass_of(r2)) / R)
    s = pair(r1, r2, 3.0 * R, 0.5 * R, 0.5 * vesc, w1=(1e-5, -2e-5, 3e-5), w2=(0.0, 4e-5, -1e-5))
    m0, V0, P0, L0 = totals(s)
    res = run_reaccumulation(s, 3e4, gravity="direct", dt=2.0, chunk=500, escape_radius=FAR)
    f = res.spheres
    assert len(f) == 1 and res.counters["merges"] == 1 and res.counters["bounces"] == 0
    assert f.id[0] == 1  # the lower atom ID survives
    m1, V1, P1, L1 = totals(f)
    print(f"merge: dm/m {m1 / m0 - 1:.2e}, dV/V {V1 / V0 - 1:.2e}, |dP| {np.linalg.norm(P1 - P0):.2e} "
          f"(of m v {m0 * vesc:.2e}), |dL|/|L| {np.linalg.norm(L1 - L0) / np.linalg.norm(L0):.2e}")
    assert abs(m1 / m0 - 1) < 1e-14
    assert abs(V1 / V0 - 1) < 1e-13
    assert np.linalg.norm(P1 - P0) < 1e-12 * m0 * vesc
    assert np.linalg.norm(L1 - L0) < 1e-12 * np.linalg.norm(L0)
    assert np.abs(f.x[0]).max() < 1e-9 * R  # the merger sits at the centre of mass (at rest)
    assert abs(res.counters["absorbed_mass"] - mass_of(r2)) < 1e-12 * mass_of(r2)


def contact_normal(R, gap_x, b):
    return np.array([np.sqrt(R * R - b * b), b, 0.0]) / R


@pytest.mark.parametrize("et", [1.0, 0.5])
def test_fast_pair_bounces_with_restitution(et):
    r1, r2 = 100.0, 60.0
    R = r1 + r2
    vesc = np.sqrt(2 * G * (mass_of(r1) + mass_of(r2)) / R)
    b = 0.6 * R
    s = pair(r1, r2, 2.0 * R, b, 3.0 * vesc, w1=(0.0, 0.0, 2e-4), w2=(1e-4, 0.0, -3e-4))
    m0, V0, P0, L0 = totals(s)
    dt = 0.05 * R / (3.0 * vesc)
    res = run_reaccumulation(s, 80 * dt, gravity=None, dt=dt, chunk=100, escape_radius=FAR,
                             merge=dict(tangential=et))
    f = res.spheres
    assert len(f) == 2 and res.counters["bounces"] == 1 and res.counters["merges"] == 0
    n = contact_normal(R, 2.0 * R, b)  # exact: straight lines until the contact
    dv0, dv1 = s.v[1] - s.v[0], f.v[1] - f.v[0]
    ratio = (dv1 @ n) / (dv0 @ n)
    print(f"e_t = {et}: normal ratio {ratio:.15f}")
    assert ratio == pytest.approx(-0.5, abs=1e-12)
    m1, V1, P1, L1 = totals(f)
    assert np.linalg.norm(P1 - P0) < 1e-12 * m0 * vesc
    assert np.linalg.norm(L1 - L0) < 1e-12 * np.linalg.norm(L0)
    if et == 1.0:
        # no friction: tangential relative velocity and spins unchanged
        assert np.allclose(dv1 - (dv1 @ n) * n, dv0 - (dv0 @ n) * n, rtol=0, atol=1e-12 * vesc)
        assert np.array_equal(f.omega, s.omega)
    else:
        # the contact points' tangential relative velocity is scaled by e_t
        def ut(sp):
            u = sp.v[1] - sp.v[0] - np.cross(sp.r[0] * sp.omega[0] + sp.r[1] * sp.omega[1], n)
            return u - (u @ n) * n
        assert np.allclose(ut(f), et * ut(s), rtol=0, atol=1e-12 * vesc)
        assert not np.allclose(f.omega, s.omega)


def test_supercritical_merger_does_not_happen():
    r = 100.0
    R = 2 * r
    vesc = np.sqrt(2 * G * 2 * mass_of(r) / R)
    s = pair(r, r, 1.5 * R, 0.9 * R, 0.9 * vesc, w1=(0, 0, 6e-4), w2=(0, 0, 6e-4))
    # at the contact (straight lines: no gravity fix) the merger would spin above critical
    w, wcrit = merger_spin(s)
    assert np.linalg.norm(w) > 1.2 * wcrit
    dt = 0.05 * r / vesc
    res = run_reaccumulation(s, 60 * dt, gravity=None, dt=dt, chunk=100, escape_radius=FAR)
    assert len(res.spheres) == 2 and res.counters["merges"] == 0 and res.counters["bounces"] == 1
    # control: with a lenient spin limit (f_w small) the same pair merges
    res = run_reaccumulation(s, 60 * dt, gravity=None, dt=dt, chunk=100, escape_radius=FAR, merge=dict(f_w=0.1))
    assert len(res.spheres) == 1 and res.counters["merges"] == 1


@pytest.mark.parametrize("mode", ["pass", "merge", "repel"])
def test_overlap_modes(mode):
    r = 100.0
    m = mass_of(r)
    wc = np.sqrt(G * 2 * m / (2 * r**3))  # critical spin of the would-be merger
    w = 2.0 * wc * 2 ** (2 / 3)  # both spinning: merger at twice its critical spin
    s = Spheres(x=[[-80.0, 0, 0], [80.0, 0, 0]], v=np.zeros((2, 3)), m=m, r=r, omega=[[0, 0, w]] * 2)
    assert np.linalg.norm(merger_spin(s)[0]) == pytest.approx(2 * merger_spin(s)[1], rel=1e-12)
    res = run_reaccumulation(s, 10.0, gravity=None, dt=1.0, chunk=10, escape_radius=FAR, merge=dict(overlap=mode))
    f, c = res.spheres, res.counters
    if mode == "pass":
        assert len(f) == 2 and c["merges"] == 0 and c["passes"] == 10  # one pair, 10 steps
        assert np.array_equal(f.x, s.x)
    elif mode == "merge":
        assert len(f) == 1 and c["overlap_merges"] == 1
        assert f.r[0] == pytest.approx(2 ** (1 / 3) * r, rel=1e-14)
    else:
        assert len(f) == 2 and c["repels"] == 1
        assert np.linalg.norm(f.x[1] - f.x[0]) == pytest.approx(2 * r, rel=1e-14)  # touching
        assert np.allclose(f.x.sum(0), 0.0, atol=1e-9) and np.array_equal(f.v, s.v)
    # in pass mode a sub-critical overlap merges
    if mode == "pass":
        s.omega[:] = 0.0
        res = run_reaccumulation(s, 3.0, gravity=None, dt=1.0, chunk=10, escape_radius=FAR)
        assert len(res.spheres) == 1 and res.counters["overlap_merges"] == 1


# ---------------------------------------------------------------------------------------------
# escapes
def test_find_escapers():
    big = mass_of(1000.0)
    s = Spheres(x=[[0, 0, 0], [2e4, 0, 0], [2e4, 1e3, 0], [500.0, 0, 0]], v=[[0, 0, 0], [5.0, 0, 0], [0.01, 0, 0], [9, 0, 0]],
                m=[big, 1e9, 1e9, 1e9], r=[1000.0, 50, 50, 50])
    vesc = np.sqrt(2 * G * big / 2e4)
    assert 0.01 < vesc < 5.0
    for mode in ("largest", "inside"):
        out = find_escapers(s, 1e4, G, mode)
        assert out.tolist() == [False, True, False, False]  # fast and far; slow one bound; near one stays


def _remnant_moving_off_the_centre_of_mass():
    """A remnant A (R = 1 km) with a satellite on a bound orbit 3 km out, both moving at 2 m/s
    (1.6 A's surface escape speed) from the centre of mass, balanced by a fast fragment B
    (M_A / 2 at -4 m/s): 50 km / 100 km from the centre of mass on opposite sides (the
    remnant of a disruption moving off the system's centre of mass, docs/validation.md)."""
    ma = mass_of(1000.0)
    vsat = 0.3  # circular speed at 3 km: sqrt(G M_A / 3e3) = 0.50 m/s; escape 0.71 m/s
    return Spheres(x=[[5e4, 0, 0], [5.3e4, 0, 0], [-1e5, 0, 0]], v=[[2.0, 0, 0], [2.0, vsat, 0], [-4.0, 0, 0]],
                   m=[ma, 1e6, 0.5 * ma], r=[1000.0, 5.0, 794.0])


def test_the_largest_remnant_and_what_is_bound_to_it_do_not_escape():
    s = _remnant_moving_off_the_centre_of_mass()
    G_ma = G * s.m[0]
    assert 0.5 * 2.0**2 > G_ma / 5e4 + G * s.m[1] / 5.3e4  # unbound about the centre of mass
    assert 0.5 * 0.3**2 < G_ma / 3e3  # the satellite is bound to A
    for mode in ("inside", "largest"):
        assert find_escapers(s, 1e4, G, mode).tolist() == [False, False, True]
    # in a run (escapes decided before the first chunk and after each): A keeps its satellite
    res = run_reaccumulation(s, 200.0, gravity="direct", dt=1.0, chunk=20, escape_radius=1e4)
    assert res.escaped.id.tolist() == [3] and sorted(res.spheres.id.tolist()) == [1, 2]


def test_far_ejecta_at_the_handoff_leave_before_the_first_run():
    # LAMMPS_NOTES "far-flung ejecta": fragments 1000 km out would break the bins. Placed in
    # opposite pairs, so the centre of mass stays at the body.
    c = cold_cloud(100, 2500.0, 100.0, RHO, seed=2)
    far = np.array([[1e6, 0, 0], [-1e6, 0, 0], [0, 0, 2e6], [0, 0, -2e6], [3e5, 3e5, 0], [-3e5, -3e5, 0]])
    vfar = np.array([[100.0, 0, 0], [-100.0, 0, 0], [0, 0, 100.0], [0, 0, -100.0], [0, 0, 0], [0, 0, 0]])
    s = Spheres(x=np.vstack([c.x, far]), v=np.vstack([c.v, vfar]), m=np.concatenate([c.m, np.full(6, c.m[0])]),
                r=np.full(106, 100.0))
    res = run_reaccumulation(s, 200.0, gravity="tree", chunk=20)
    assert sorted(res.escaped.id.tolist()) == [101, 102, 103, 104] and np.all(res.escaped.t == 0.0)
    assert {105, 106} <= set(res.spheres.id)  # bound: they stay (far away: wider bins, no failure)
    assert abs(res.mass_budget_error) < 1e-14


def test_cloud_collapses_to_one_body_conserving_mass_momentum_and_spin():
    n, r = 300, 100.0
    fill = 0.1
    Rc = r * (n / fill) ** (1 / 3)
    Rf = r * n ** (1 / 3)
    wcrit = np.sqrt(4 * np.pi * G * RHO / 3)
    s = cold_cloud(n, Rc, r, RHO, spin=(0.0, 0.0, 0.3 * wcrit * (Rf / Rc) ** 2), seed=3)
    m0, V0, P0, L0 = totals(s)
    tff = np.pi / 2 * np.sqrt(Rc**3 / (2 * G * m0))
    res = run_reaccumulation(s, 2.0 * tff, gravity="direct", chunk=100)
    f = res.spheres
    i = res.largest()
    m1, V1, P1, L1 = totals(f)
    Pesc = (res.escaped.m[:, None] * res.escaped.v).sum(0)
    vff = np.sqrt(2 * G * m0 / Rc)
    frac = f.m[i] / m0
    w_expect = L0 / (0.4 * m0 * Rf**2)
    werr = np.linalg.norm(f.omega[i] - w_expect) / np.linalg.norm(w_expect)
    print(f"cloud: {res.steps} steps, {len(f)} left, largest {frac:.4f} of the mass, {len(res.escaped)} escaped, "
          f"counters {res.counters}; budget {res.mass_budget_error:.1e}; |dP|/(M v_ff) "
          f"{np.linalg.norm(P1 + Pesc - P0) / (m0 * vff):.1e}; |dL|/|L| {np.linalg.norm(L1 - L0) / np.linalg.norm(L0):.1e}; "
          f"spin {f.omega[i]} vs L/(0.4 M R^2) {w_expect}: {werr:.2e}")
    assert frac > 0.9
    assert abs(res.mass_budget_error) < 1e-14
    assert V1 + 4 / 3 * np.pi * (res.escaped.r**3).sum() == pytest.approx(V0, rel=1e-13)
    assert np.linalg.norm(P1 + Pesc - P0) < 1e-9 * m0 * vff
    if len(res.escaped) == 0:
        assert np.linalg.norm(L1 - L0) < 1e-9 * np.linalg.norm(L0)
    # the body spins with the cloud's angular momentum (mass fraction outside it: the tolerance)
    assert werr < max(0.02, 2 * (1 - frac))
    assert np.linalg.norm(f.omega[i]) < wcrit  # and sub-critically


def test_mass_budget_through_handoff_merging_and_escapes():
    # an SPH-like state: a cloud of particles, some vapour (hot), some fast ejecta
    n, r = 200, 100.0
    c = cold_cloud(n, r * (n / 0.08) ** (1 / 3), r, RHO, seed=7)
    rho = np.full(n, RHO) * np.linspace(0.9, 1.1, n)
    m = 4 / 3 * np.pi * r**3 * rho  # radius of the hand-off = r again
    e = np.where(np.arange(n) % 10 == 0, 1e9, 1e4)
    v = c.v.copy()
    fast = np.arange(n) % 10 == 5
    v[fast] = 50.0 * c.x[fast] / np.linalg.norm(c.x[fast], axis=1)[:, None]  # radially out, unbound
    ho = handoff(dict(x=c.x, v=v, m=m, rho=rho, e=e), sublimation_energy=4.87e8, time=10.0, impact_time=0.0)
    sp = ho.spheres
    res = run_reaccumulation(sp, 4000.0, gravity="tree", chunk=50, escape_radius=3000.0)
    left, esc = res.spheres, res.escaped
    total = left.mass + esc.mass + ho.removed.mass
    print(f"budget: SPH {ho.mass_sph:.6e} = left {left.mass:.6e} + escaped {esc.mass:.6e} ({len(esc)}) + "
          f"vapour {ho.removed.mass:.6e} ({ho.removed.count}); error {total / ho.mass_sph - 1:.1e}; {res.counters}")
    assert ho.removed.count == 20 and len(esc) >= 15
    assert abs(total / ho.mass_sph - 1) < 1e-14
    # every sphere of the hand-off is accounted for: left, absorbed by a merger, or escaped
    assert len(left) + res.counters["merges"] + len(esc) == len(sp)
    assert set(left.id) | set(esc.id) <= set(sp.id) and not (set(left.id) & set(esc.id))
    assert np.all(esc.t > 0) and np.all(np.linalg.norm(esc.x, axis=1) > 3000.0 - 1e3)


# ---------------------------------------------------------------------------------------------
@pytest.mark.mpi
def test_one_vs_two_ranks_same_merges(tmp_path):
    script = os.path.join(HERE, "nbody_ranks.py")
    mpirun(script, tmp_path / "np1.npz", np_=1)
    mpirun(script, tmp_path / "np2.npz", np_=2)
    a, b = np.load(tmp_path / "np1.npz"), np.load(tmp_path / "np2.npz")
    assert int(b["nprocs"][0]) == 2
    print(f"1 rank: {len(a['id'])} left, counters {a['counters']}; 2 ranks: {len(b['id'])} left, counters {b['counters']}")
    assert a["counters"][0] > 20 and a["counters"][1] > 100  # it merged and bounced a lot
    assert np.array_equal(a["counters"][:6], b["counters"][:6])  # merges, bounces, passes, ... identical
    assert np.array_equal(a["id"], b["id"])  # the same survivors
    ia, ib = np.argmax(a["m"]), np.argmax(b["m"])
    assert a["id"][ia] == b["id"][ib] and a["m"][ia] == b["m"][ib]  # the same largest remnant
    np.testing.assert_array_equal(a["x"], b["x"])  # docs/fix_rotsph_merge.md: identical positions


# ---------------------------------------------------------------------------------------------
# bad input
def nbody_lammps(tmp_path, pair=True):
    s = Spheres(x=[[0, 0, 0], [500.0, 0, 0]], v=np.zeros((2, 3)), m=1e9, r=100.0)
    path = write_nbody_data(tmp_path / "b.data", s)
    lmp = pyrotsph.new_lammps()
    for c in ["units si", "atom_style sphere", "atom_modify map array", "boundary m m m", "newton off",
              f"read_data {path}", "group live union all"]:
        lmp.command(c)
    if pair:
        lmp.command("pair_style rotsph/spheres")
        lmp.command("pair_coeff * *")
    return lmp


@pytest.mark.parametrize("args,words", [
    ("normal 1.5", ["normal restitution", "[0, 1]", "1.5"]),
    ("tangential -0.1", ["tangential restitution", "[0, 1]"]),
    ("overlap sideways", ["unknown overlap mode", "sideways"]),
    ("fv -1", ["fv"]),
    ("G 0", ["G must be > 0"]),
    ("normal", ["normal", "missing its value"]),
    ("colour red", ["unknown keyword", "colour"]),
    ("outgrow maybe", ["outgrow", "maybe"]),
    ("cascade 0", ["cascade", "integer >= 1", "0"]),
])
def test_merge_fix_errors(tmp_path, args, words):
    lmp = nbody_lammps(tmp_path)
    with pytest.raises(Exception) as e:
        lmp.command(f"fix m live rotsph/merge {args}")
    for w in words:
        assert w in str(e.value), f"{args!r}: {e.value!r} does not mention {w!r}"
    lmp.close()


def test_merge_fix_setup_errors(tmp_path):
    lmp = nbody_lammps(tmp_path)
    with pytest.raises(Exception, match="cannot be 'all'"):
        lmp.command("fix m all rotsph/merge")
    lmp.command("fix m live rotsph/merge")
    lmp.command("fix int all nve/sphere")
    with pytest.raises(Exception, match="integrates group 'all'"):
        lmp.command("run 1")
    lmp.close()
    lmp = nbody_lammps(tmp_path, pair=False)  # no pair style: no neighbour reach
    for c in ["fix m live rotsph/merge", "fix int live nve/sphere"]:
        lmp.command(c)
    with pytest.raises(Exception, match="rotsph/spheres"):
        lmp.command("run 1")
    lmp.close()
    lmp = nbody_lammps(tmp_path, pair=False)
    with pytest.raises(Exception, match="growth"):
        lmp.command("pair_style rotsph/spheres growth 0.5")
    lmp.close()


@pytest.mark.parametrize("kw,field", [
    (dict(merge=dict(normal=1.2)), "merge.normal"),
    (dict(merge=dict(overlap="bounce")), "merge.overlap"),
    (dict(merge=dict(bogus=1)), "bogus"),
    (dict(merge=dict(cascade=0)), "merge.cascade"),
    (dict(gravity="pm"), "gravity"),
    (dict(escape_energy="total"), "escape_energy"),
    (dict(dt=-1.0), "dt"),
])
def test_driver_bad_input(kw, field):
    s = Spheres(x=[[0, 0, 0], [500.0, 0, 0]], v=np.zeros((2, 3)), m=1e9, r=100.0)
    with pytest.raises(ValueError, match=field):
        run_reaccumulation(s, 10.0, **kw)
    with pytest.raises(ValueError, match="t_end"):
        run_reaccumulation(s, -1.0)
