"""Granular reaccumulation (pyrotsph.phases.granular, pyrotsph.family.aggregates): LAMMPS's pair granular
through our set-up, the hand-off without overlaps, and fragments as aggregates of touching spheres."""
import math
import os

import numpy as np
import pytest

from conftest import REPO, mpirun
from pyrotsph.engine import commands
from pyrotsph.family.aggregates import aggregates, contact_labels
from pyrotsph.phases.granular import kinetic_energy, overlaps, reduced_youngs_modulus, run_granular, separate
from pyrotsph.phases.handoff import Spheres, handoff, write_nbody_data
from pyrotsph.phases.nbody import cold_cloud
from pyrotsph.scene import Granular, SceneError, scene_from_dict

G = 6.674e-11
RHO = 2700.0


@pytest.mark.parametrize("e", [0.5, 0.9])
def test_head_on_rebound_with_the_restitution_coefficient(e):
    """Two equal spheres at 1 m/s: rebound speed e v (Hertz + coeff_restitution, t_c / 30 steps:
    measured 0.5029 and 0.9004), and the reduced E gives the design overlap of 1 % of r (e = 1:
    1.0002 %)."""
    r, v = 10.0, 1.0
    m = 4 / 3 * math.pi * r**3 * RHO
    ov = []
    for ee in (e, 1.0):
        s = Spheres(x=[[-r - 0.05, 0, 0], [r + 0.05, 0, 0]], v=[[v / 2, 0, 0], [-v / 2, 0, 0]], m=[m, m], r=[r, r])
        g = Granular(restitution=ee, impact_speed=v, max_overlap=0.01, rolling_friction=0.0)
        peak = []
        res = run_granular(s, 0.6, granular=g, gravity=None, chunk=1, callback=lambda h, lmp: peak.append(h["max_overlap"]))
        f = res.spheres
        ov.append(max(peak))
        if ee == e:
            assert f.v[1, 0] - f.v[0, 0] == pytest.approx(e * v, rel=0.01)
            assert np.allclose(f.momentum, 0.0, atol=1e-12 * m * v)
    assert ov[1] == pytest.approx(0.01, rel=0.01)  # undamped: the design overlap
    assert ov[0] < ov[1]


def _slope(theta_deg, mu=0.5, mu_roll=1.0, T=2.0):
    """A sphere (r = 1 m) resting on a fixed sphere of 1 km (a flat slope at this scale) under a
    uniform gravity 1 m/s^2 tilted by theta; commands.granular_setup/granular_pair as in a run."""
    import tempfile

    from pyrotsph.engine.lmp import new_lammps, num
    from pyrotsph.engine.sph_setup import gather

    r, R, g, nu = 1.0, 1000.0, 1.0, 0.25
    m = 4 / 3 * math.pi * r**3 * RHO
    F = m * g * math.cos(math.radians(theta_deg))
    d = 1e-3 * r  # rest overlap: F = 4/3 E* sqrt(R_eff d) d
    E = 2 * (1 - nu**2) * F / (4 / 3 * math.sqrt(r * R / (r + R) * d) * d)
    s = Spheres(x=[[0, 0, -R], [0, 0, r - d]], v=0, m=[4 / 3 * math.pi * R**3 * RHO, m], r=[R, r], type=[1, 2])
    f = os.path.join(tempfile.mkdtemp(), "slope.data")
    write_nbody_data(f, s)
    lmp = new_lammps()
    for c in commands.granular_setup(f) + commands.granular_pair(
            youngs_modulus=E, poisson_ratio=nu, restitution=0.5, friction=mu, rolling_stiffness=1.5 * F / d,
            rolling_friction=mu_roll, twisting=True):
        lmp.command(c)
    th = math.radians(theta_deg)
    lmp.command("group ball type 2")
    lmp.command("fix int ball nve/sphere")
    lmp.command(f"fix g ball gravity {num(g)} vector {num(math.sin(th))} 0.0 {num(-math.cos(th))}")
    dt = 2 * math.pi * math.sqrt(m / (1.5 * F / d)) / 50
    lmp.command("neighbor 0.1 nsq")
    lmp.command(f"timestep {num(dt)}")
    n = int(T / dt)
    lmp.command(f"run {n}")
    x, v = gather(lmp, "x")[1], gather(lmp, "v")[1]
    lmp.close()
    return x, v, n * dt


def test_sphere_on_a_slope_holds_below_the_friction_angle():
    """mu_s = 0.5 (friction angle 26.6 deg), mu_roll = 1: at 20 deg the sphere stays (elastic creep of
    the Mindlin spring, 1.0 mm); at 35 deg it slides with a = g (sin - mu cos) (measured 3.4 % more:
    the friction force is ~1 % below mu m g cos(theta) at 35 and 60 deg, not traced)."""
    x, v, t = _slope(20.0)
    a_slide_20 = math.sin(math.radians(20)) - 0.5 * math.cos(math.radians(20))
    assert a_slide_20 < 0
    assert abs(x[0]) < 2e-3 and np.linalg.norm(v) < 1e-3
    x, v, t = _slope(35.0)
    a = math.sin(math.radians(35)) - 0.5 * math.cos(math.radians(35))
    assert v[0] == pytest.approx(a * t, rel=0.05)
    assert x[0] == pytest.approx(0.5 * a * t * t, rel=0.08)


def _lattice(n=6, spacing=50.0):
    """An SPH-like cubic lattice at rest: volume-equivalent spheres (Eq. 18) overlap by 24 % of a diameter."""
    g = (np.arange(n) - (n - 1) / 2) * spacing
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return {"x": x, "v": np.zeros_like(x), "m": np.full(len(x), RHO * spacing**3), "rho": np.full(len(x), RHO)}


def test_handoff_without_overlaps_adds_no_energy():
    """separate(): r = min(r, d_nn / 2) keeps mass, momentum and kinetic energy, leaves no overlap;
    the soft contacts then start with zero elastic energy: without gravity nothing moves (kinetic
    energy exactly 0 after 60 steps), while the unseparated hand-off explodes."""
    sp = handoff(_lattice()).spheres
    assert len(overlaps(sp)) > 0
    sep = separate(sp)
    assert len(overlaps(sep)) == 0
    assert sep.mass == sp.mass and np.array_equal(sep.v, sp.v) and kinetic_energy(sep) == kinetic_energy(sp)
    assert np.allclose(sep.r, 25.0, rtol=1e-12)  # half the lattice spacing: neighbours touch
    g = Granular(impact_speed=1.0)
    res = run_granular(sp, 60 * 0.3, granular=g, gravity=None, dt=0.3, chunk=60)
    assert kinetic_energy(res.spheres) == 0.0
    bad = run_granular(sp, 60 * 0.3, granular=g, gravity=None, dt=0.3, chunk=60, separate_overlaps=False)
    # the overlaps' elastic energy flings every sphere away (all escape but the largest, which
    # never does: nbody.find_escapers), far above the binding energy
    assert len(bad.escaped) == len(sp) - 1 and len(bad.spheres) == 1 and bad.history[-1]["energy"] > 1e6 * G * sp.mass**2 / 300.0
    # with gravity the total energy (kinetic + gravity of the separated spheres) only decreases
    res = run_granular(sp, 30.0, granular=g, gravity="direct", dt=0.05, chunk=100)
    e = [h["energy"] for h in res.history]
    assert max(e) <= res.counters["energy_initial"] + 1e-9 * abs(res.counters["energy_initial"])


def test_cold_cloud_collapses_into_one_aggregate():
    """300 spheres (filling 0.2, slight spin) over 2.5 free-fall times with direct gravity: one
    aggregate of all 300, mass exact, momentum to 1e-15 of M v_ff, angular momentum to 1e-13,
    bulk density (DEEVE) below the grains' (measured 1571 vs 2700 kg/m^3: random loose packing),
    energy dissipated. The gravity field of every step (gravity_reuse 0): the contacts and direct
    gravity conserve L exactly; a held field does not (tests/phases/test_granular_step.py)."""
    n, r = 300, 100.0
    Rc = r * (n / 0.2) ** (1 / 3)
    s = cold_cloud(n, Rc, r, RHO, spin=(0.0, 0.0, 2e-5), seed=3)
    tff = np.pi / 2 * np.sqrt(Rc**3 / (2 * G * s.mass))
    res = run_granular(s, 2.5 * tff, granular=Granular(max_overlap=0.03, steps_per_contact=15, gravity_reuse=0.0),
                       gravity="direct", chunk=1000)
    f = res.spheres
    assert len(f) + len(res.escaped) == n and len(res.escaped) == 0
    agg, frags = aggregates(f.m, f.x, f.v, f.r, f.omega)
    assert len(agg) == 1 and agg.n_members[0] == n
    assert f.mass == pytest.approx(s.mass, rel=1e-15)
    assert np.linalg.norm(f.momentum - s.momentum) < 1e-15 * s.mass * math.sqrt(G * s.mass / Rc) * 10
    L0 = s.angular_momentum()
    assert np.linalg.norm(f.angular_momentum() - L0) < 1e-13 * np.linalg.norm(L0)
    assert agg.bulk_density[0] < 0.75 * agg.grain_density[0]
    assert agg.grain_density[0] == pytest.approx(RHO, rel=1e-12)
    assert res.history[-1]["energy"] < res.counters["energy_initial"]
    # the aggregate spins about z with its angular momentum: spin = I^-1 L
    assert agg.spin[0] @ (np.linalg.inv(agg.inertia[0]) @ agg.angular_momentum[0]) > 0
    assert frags.mass[0] == pytest.approx(s.mass, rel=1e-14)


def test_aggregate_spin_and_shape_against_a_hand_built_one():
    """A rod of 5 touching spheres (centres at -4r..4r on x) rotating rigidly about a non-principal
    axis, and a lone sphere 2 % of a diameter away: I_xx = 2 m r^2, I_yy = I_zz = 42 m r^2, so the
    DEEVE has a = sqrt(41) r, b = c = r; bulk density 5 rho / sqrt(41); spin = omega exactly."""
    r, m = 3.0, 1000.0
    rho = m / (4 / 3 * math.pi * r**3)
    X = np.array([[k * 2 * r, 0.0, 0.0] for k in range(-2, 3)])
    Q = np.linalg.qr(np.random.default_rng(2).normal(size=(3, 3)))[0]  # any orientation
    X = X @ Q.T + [10.0, -5.0, 3.0]
    w = np.array([1e-3, -2e-3, 3e-3])
    V = np.cross(w, X - X.mean(0)) + [0.1, 0.2, 0.0]
    lone = X[-1] + (X[-1] - X[-2]) / np.linalg.norm(X[-1] - X[-2]) * 2 * r * 1.02
    x = np.vstack([X, lone])
    v = np.vstack([V, [[0.0, 0.0, 0.0]]])
    om = np.vstack([np.tile(w, (5, 1)), [[0.0, 0.0, 0.0]]])
    agg, frags = aggregates(np.full(6, m), x, v, np.full(6, r), om)
    assert len(agg) == 2 and list(agg.n_members) == [5, 1]
    assert np.allclose(agg.spin[0], w, rtol=1e-12, atol=1e-15)
    assert np.allclose(frags.spin[0], w, rtol=1e-12, atol=1e-15)
    assert np.allclose(agg.principal_moments[0], [2 * m * r**2, 42 * m * r**2, 42 * m * r**2], rtol=1e-12)
    assert np.allclose(agg.semi_axes[0], [math.sqrt(41) * r, r, r], rtol=1e-12)
    assert np.allclose(agg.axis_ratios[0], [1 / math.sqrt(41)] * 2, rtol=1e-12)
    assert agg.bulk_density[0] == pytest.approx(5 * rho / math.sqrt(41), rel=1e-12)
    assert agg.porosity[0] == pytest.approx(1 - 5 / math.sqrt(41), rel=1e-12)
    # a single sphere is its own DEEVE: bulk density = its density, spin = its omega
    assert agg.semi_axes[1] == pytest.approx([r, r, r], rel=1e-12)
    assert agg.bulk_density[1] == pytest.approx(rho, rel=1e-12)
    # with tolerance 3 % the lone sphere joins the rod
    assert len(set(contact_labels(x, np.full(6, r), tolerance=0.03))) == 1


def test_reduced_stiffness_formula():
    """E* = (5 sqrt(2) pi / 8) rho v^2 / eps^(5/2): basalt at 6.1 m/s (escape speed of a 10 km
    body) and 1 % overlap gives E = 5.9e10 Pa, the stiffness of real basalt."""
    E = reduced_youngs_modulus(RHO, 6.1, 0.01, 0.25)
    assert E == pytest.approx(2 * (1 - 0.25**2) * 5 * math.sqrt(2) * math.pi / 8 * RHO * 6.1**2 * 1e5, rel=1e-14)
    assert 5e10 < E < 7e10


def test_scene_granular_fields():
    sc = scene_from_dict({"reaccumulation": {"contacts": "granular", "granular": {"friction": 0.4}}})
    assert sc.reaccumulation.contacts == "granular" and sc.reaccumulation.granular.friction == 0.4
    assert scene_from_dict({}).reaccumulation.contacts == "hard"
    with pytest.raises(SceneError, match="reaccumulation.contacts"):
        scene_from_dict({"reaccumulation": {"contacts": "soft"}})
    with pytest.raises(SceneError, match="reaccumulation.granular.restitution"):
        scene_from_dict({"reaccumulation": {"granular": {"restitution": 1.5}}})
    with pytest.raises(SceneError, match="reaccumulation.granular.stiff"):
        scene_from_dict({"reaccumulation": {"granular": {"stiff": 1.0}}})
    g = scene_from_dict({"reaccumulation": {"granular": {"merge": True, "cohesion": 0.5}}}).reaccumulation.granular
    assert g.merge is True and g.cohesion == 0.5 and Granular().merge is False and Granular().cohesion == 0.0
    with pytest.raises(SceneError, match="reaccumulation.granular.merge"):
        scene_from_dict({"reaccumulation": {"granular": {"merge": "yes"}}})
    with pytest.raises(SceneError, match="reaccumulation.granular.cohesion"):
        scene_from_dict({"reaccumulation": {"granular": {"cohesion": -1.0}}})


@pytest.mark.mpi
@pytest.mark.parametrize("merge", [0, 1])
def test_one_and_two_ranks_agree(tmp_path, merge):
    """120 spheres collapsing with granular contacts for half a free-fall time (the step of the
    contact rule): the same spheres, steps, contacts (and with merging the same mergers and
    surviving IDs) on 1 and 2 ranks, positions within 1e-6 and velocities within 1e-4 of their
    range (merging: see below).
    Chunks follow each other with `run N pre no` (docs/granular.md, "Chunks, ranks and restarts");
    where a run must set up (every 5th chunk, after deletions, new neighbour settings), a contact
    between spheres owned by the two ranks jumps away from 1 rank's (not round-off growth: with
    dt 0.17 s and 100-step chunks all set up, 0 up to chunk 58, 5.4e-5 m at chunk 59; with pre no
    throughout, bit-identical; a 1e-15 change of one velocity on 1 rank grows to 1e-9 m only).
    Measured with the rule (7 chunks, one set-up): 1.4e-8 of the range in x, 5.5e-6 in v (all
    set up: 5.0e-8, 3.2e-5; main, whose 500-step chunks crossed no such event: 5e-14). With
    merging, a set-up after every chunk with mergers: the same mergers and surviving IDs, 1,838 and
    1,933 steps (the step follows the state), 9e-4 in x and 1.9e-2 in v (tolerances 1e-2, 5e-2).
    The defect (pair granular's contact history across ranks at a run's set-up, newton on) is not
    fixed."""
    script = os.path.join(REPO, "tests", "scripts", "granular_ranks.py")
    out = {}
    for n in (1, 2):
        p = tmp_path / f"g{n}.npz"
        mpirun(script, p, 0.5, merge, np_=n)
        out[n] = np.load(p)
    a, b = out[1], out[2]
    scale = np.ptp(a["x"])
    print(f"1 vs 2 ranks: steps {a['steps'][0]}, {b['steps'][0]}; x {np.max(np.abs(a['x'] - b['x'])) / scale:.2e}, v {np.max(np.abs(a['v'] - b['v'])) / np.max(np.abs(a['v'])):.2e} of the range")
    assert np.array_equal(a["id"], b["id"]) and abs(a["steps"][0] / b["steps"][0] - 1) < 0.1
    assert a["merges"][0] == b["merges"][0] and (a["merges"][0] > 5) == bool(merge)
    assert a["contacts"][0] == b["contacts"][0] > (0 if merge else 20)
    tol_x, tol_v = (1e-2, 5e-2) if merge else (1e-6, 1e-4)
    assert np.max(np.abs(a["x"] - b["x"])) < tol_x * scale
    assert np.max(np.abs(a["v"] - b["v"])) < tol_v * np.max(np.abs(a["v"]))


def _pair(v, b=0.0, w=(0.0, 0.0)):
    """Two equal basalt spheres (r = 10 m) approaching along x at relative speed v [m/s], offset
    by b [m] in y, spins w [rad/s] about z, 0.05 m of travel before they touch."""
    r = 10.0
    m = 4 / 3 * math.pi * r**3 * RHO
    h = 0.5 * math.sqrt(4 * r * r - b * b) + 0.025
    return Spheres(x=[[-h, -b / 2, 0], [h, b / 2, 0]], v=[[v / 2, 0, 0], [-v / 2, 0, 0]], m=[m, m],
                   r=[r, r], omega=[[0, 0, w[0]], [0, 0, w[1]]]), m, r


def test_merging_in_granular_mode():
    """merge = true: fix rotsph/merge bounce no. Mutual escape speed of the pair v_esc = 1.23e-2
    m/s, f_v = 4: a pair at 0.25 v_esc (oblique, spinning) merges at contact, mass, momentum and
    angular momentum (orbital + spins) conserved to round-off; a head-on pair at v_esc fails the
    test and rebounds through pair granular with its restitution 0.8 (the fix's hard-sphere
    bounce would give 0.5); with merge = false the slow pair never merges (rebounds with 0.8)."""
    s, m, r = _pair(1.0)
    v_esc = math.sqrt(2 * G * 2 * m / (2 * r))
    g = dict(restitution=0.8, impact_speed=v_esc, rolling_friction=0.0)
    slow, _, _ = _pair(0.25 * v_esc, b=r, w=(1e-4, -3e-5))
    res = run_granular(slow, 60.0, granular=Granular(merge=True, **g), gravity=None, merge={"f_v": 4.0})
    f = res.spheres
    assert len(f) == 1 and res.counters["merges"] == 1
    assert f.mass == pytest.approx(slow.mass, rel=1e-15)
    assert f.r[0] == pytest.approx(2 ** (1 / 3) * r, rel=1e-14)
    p = np.linalg.norm(slow.m[0] * slow.v[0])
    assert np.linalg.norm(f.momentum - slow.momentum) < 1e-13 * p
    L0 = slow.angular_momentum()
    assert np.linalg.norm(f.angular_momentum() - L0) < 1e-12 * np.linalg.norm(L0)
    fast, _, _ = _pair(v_esc)
    res = run_granular(fast, 45.0, granular=Granular(merge=True, **g), gravity=None, merge={"f_v": 4.0})
    f = res.spheres
    assert len(f) == 2 and res.counters["merges"] == 0
    assert f.v[1, 0] - f.v[0, 0] == pytest.approx(0.8 * v_esc, rel=0.01)
    head_on, _, _ = _pair(0.25 * v_esc)
    res = run_granular(head_on, 70.0, granular=Granular(merge=False, **g), gravity=None)
    f = res.spheres
    assert len(f) == 2 and res.counters["merges"] == 0
    assert f.v[1, 0] - f.v[0, 0] == pytest.approx(0.8 * 0.25 * v_esc, rel=0.02)


def test_merging_in_a_collapsing_cloud_conserves_and_does_not_explode():
    """merge = true in a cold cloud of 120 spheres (2.5 free-fall times, direct gravity): mergers
    are shrunk to fit among their neighbours, so their new overlaps cannot explode through the soft
    contacts (without the fit 27 spheres were flung out and the angular momentum changed by 2.5x
    its value). Measured: 74 merges, none escapes, mass 4e-16, momentum 3e-16 of M v_ff, angular
    momentum 6e-15 relative; overlaps stay below the design 3 % (0.8 %). With the gravity field of
    every step (gravity_reuse 0); with the default held field (2 s, extrapolated; its rates start
    again from 0 after each merger) the momentum is still exact and L moves by 3.7e-5 (measured)."""
    n, r = 120, 100.0
    Rc = r * (n / 0.2) ** (1 / 3)
    s = cold_cloud(n, Rc, r, RHO, spin=(0.0, 0.0, 2e-5), seed=3)
    tff = np.pi / 2 * np.sqrt(Rc**3 / (2 * G * s.mass))
    L0 = s.angular_momentum()
    for reuse, tol_L in ((0.0, 1e-13), (2.0, 5e-5)):
        res = run_granular(s, 2.5 * tff, granular=Granular(max_overlap=0.03, steps_per_contact=15, merge=True,
                                                           gravity_reuse=reuse), gravity="direct", chunk=500)
        f = res.spheres
        assert len(res.escaped) == 0 and res.counters["merges"] > 20 and len(f) == n - res.counters["merges"]
        assert f.mass == pytest.approx(s.mass, rel=1e-14)
        assert np.linalg.norm(f.momentum - s.momentum) < 1e-14 * s.mass * math.sqrt(G * s.mass / Rc)
        assert np.linalg.norm(f.angular_momentum() - L0) < tol_L * np.linalg.norm(L0)
        assert res.counters["max_overlap"] < 0.03


def _pull_off(cohesion, rate, eta=1500.0, T=320.0):
    """Two touching spheres (r = 1 m, E = 1e8 Pa) pulled apart by opposite forces F = rate * t
    [N]: the force [N] when their centres pass r1 + r2 + the JKR pull-off distance (or T)."""
    import tempfile

    from pyrotsph.engine.lmp import new_lammps, num
    from pyrotsph.engine.sph_setup import gather

    r, E, nu = 1.0, 1e8, 0.25
    m = 4 / 3 * math.pi * r**3 * RHO
    s = Spheres(x=[[-r, 0, 0], [r - 1e-6, 0, 0]], v=0, m=[m, m], r=[r, r], type=[1, 2])
    f = os.path.join(tempfile.mkdtemp(), "pull.data")
    write_nbody_data(f, s)
    lmp = new_lammps()
    for c in commands.granular_setup(f) + commands.granular_pair(
            youngs_modulus=E, poisson_ratio=nu, restitution=0.5, friction=0.5, rolling_stiffness=0.0,
            rolling_friction=0.0, twisting=False, cohesion=cohesion, viscoelastic=eta):
        lmp.command(c)
    lmp.command("group a type 1")
    lmp.command("group b type 2")
    lmp.command("fix int all nve/sphere")
    lmp.command(f"variable fa equal -{num(rate)}*time")
    lmp.command(f"variable fb equal {num(rate)}*time")
    lmp.command("fix pa a addforce v_fa 0.0 0.0")
    lmp.command("fix pb b addforce v_fb 0.0 0.0")
    lmp.command("neighbor 0.01 nsq")
    e_mix = E / (2 * (1 - nu**2))
    d_po = 1.2277228507842888 * (0.5 * r * cohesion**2 / e_mix**2) ** (1 / 3)
    dt = 2e-3
    lmp.command(f"timestep {num(dt)}")
    t = 0.0
    while t < T:
        lmp.command("run 50")
        t += 50 * dt
        x = gather(lmp, "x")
        if x[1, 0] - x[0, 0] > 2 * r + d_po + 1e-9:
            break
    lmp.close()
    return rate * t


def test_cohesion_jkr_pull_off_force():
    """cohesion = surface energy gamma: JKR with viscoelastic damping. Pulled apart by a slowly
    growing force, a resting pair separates at the JKR pull-off force 3 pi gamma R_eff (load
    control; here 4.71 N, measured within 2 %), while without cohesion it separates at once (below
    1 % of that force). The viscoelastic damping from viscoelastic_coefficient gives the set
    restitution 0.5 at the design speed (head-on pair, cohesion negligible: measured within 1 %)."""
    gamma, R_eff = 1.0, 0.5
    F_po = 3 * math.pi * gamma * R_eff
    rate = 1.5 * F_po / 320.0
    assert _pull_off(gamma, rate) == pytest.approx(F_po, rel=0.02)
    assert _pull_off(0.0, rate) < 0.01 * F_po
    s, m, r = _pair(1.0)
    g = Granular(restitution=0.5, impact_speed=1.0, rolling_friction=0.0, cohesion=1e-6)
    res = run_granular(s, 0.6, granular=g, gravity=None)
    assert res.counters["viscoelastic"] > 0
    assert res.spheres.v[1, 0] - res.spheres.v[0, 0] == pytest.approx(0.5, rel=0.01)
