"""pyrotsph.family.analysis on synthetic data with known answers."""
import json
import math

import numpy as np
import pytest
from hypothesis import given, settings, strategies as st
from hypothesis.extra import numpy as hnp

from pyrotsph import family as an
from pyrotsph import physics as ph


def ball(radius, spacing, centre=(0.0, 0.0, 0.0)):
    """Simple cubic lattice points inside a sphere (cubic symmetry: isotropic inertia tensor)."""
    k = np.arange(-int(radius / spacing) - 1, int(radius / spacing) + 2) * spacing
    g = np.stack(np.meshgrid(k, k, k, indexing="ij"), axis=-1).reshape(-1, 3)
    return g[np.linalg.norm(g, axis=1) <= radius] + np.asarray(centre)


# --- fragments ---------------------------------------------------------------------------------
def test_each_sphere_is_a_fragment_sorted_by_mass():
    m = np.array([1.0, 5.0, 3.0])
    x = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0]], float)
    v = np.array([[1, 0, 0], [0, 2, 0], [0, 0, 3]], float)
    r = np.array([0.5, 1.0, 0.8])
    w = np.array([[0, 0, 1e-3], [0, 0, 0], [2e-3, 0, 0]])
    f = an.fragments(m, x, v, radius=r, omega=w)
    assert len(f) == 3
    np.testing.assert_array_equal(f.mass, [5.0, 3.0, 1.0])
    np.testing.assert_allclose(f.diameter, [2.0, 1.6, 1.0])
    np.testing.assert_allclose(f.position[0], [10, 0, 0])
    np.testing.assert_allclose(f.velocity[2], [1, 0, 0])
    np.testing.assert_allclose(f.spin[1], [2e-3, 0, 0], rtol=1e-12)  # own spin of the sphere
    np.testing.assert_allclose(f.moment_of_inertia[1], 0.4 * 3.0 * 0.8**2)
    assert f.period[0] == math.inf
    assert f.period[2] == pytest.approx(2 * math.pi / 1e-3)
    np.testing.assert_array_equal(f.labels, [2, 0, 1])
    d = json.loads(json.dumps(f.to_dict()))
    assert d["period"][0] is None and d["units"]["spin"] == "rad/s"


def test_friends_of_friends_two_clumps():
    a = ball(5.0, 1.0)
    b = ball(3.0, 1.0, centre=(30.0, 0, 0))
    x = np.concatenate([b, a])  # the smaller clump first: labels must still put the larger first
    labels = an.friends_of_friends(x, 1.5)
    assert set(labels) == {0, 1}
    assert np.all(labels[: len(b)] == 1) and np.all(labels[len(b):] == 0)
    # with a per-particle linking length: same answer
    np.testing.assert_array_equal(an.friends_of_friends(x, np.full(len(x), 1.5)), labels)
    # linking length below the spacing: every particle alone
    assert len(set(an.friends_of_friends(x, 0.9))) == len(x)


def test_fof_fragments_of_two_clumps():
    a = ball(5.0, 1.0)
    b = ball(3.0, 1.0, centre=(30.0, 4.0, -2.0))
    x = np.concatenate([a, b])
    m = np.full(len(x), 2.0)
    v = np.zeros_like(x)
    v[len(a):] = [0.0, 1.0, 0.0]
    rho = 2.0  # each particle fills 1 m^3 (m / rho)
    f = an.fragments(m, x, v, density=rho, linking_length=1.5)
    assert len(f) == 2
    np.testing.assert_allclose(f.mass, [2.0 * len(a), 2.0 * len(b)])
    np.testing.assert_allclose(f.position[1], [30.0, 4.0, -2.0], atol=1e-12)
    np.testing.assert_allclose(f.velocity[1], [0.0, 1.0, 0.0])
    np.testing.assert_allclose(f.diameter, (6 * np.array([len(a), len(b)]) / np.pi) ** (1 / 3))
    np.testing.assert_array_equal(f.n_members, [len(a), len(b)])
    np.testing.assert_allclose(f.spin, 0.0, atol=1e-15)


@pytest.mark.parametrize("axis", [(0, 0, 1), (1, 2, -0.5)])
def test_rigidly_rotating_cluster_has_its_spin(axis):
    x = ball(6.0, 1.0, centre=(100.0, -50.0, 20.0))
    n = len(x)
    omega = 1e-3 * np.asarray(axis, float) / np.linalg.norm(axis)
    com = x.mean(axis=0)
    V = np.array([3.0, -1.0, 0.5])
    v = V + np.cross(omega, x - com)
    r = np.full(n, 0.5)
    # members spin with the body as well, as the merged spheres of a rigid body would
    f = an.fragments(np.ones(n), x, v, radius=r, omega=np.tile(omega, (n, 1)), labels=np.zeros(n, int))
    assert len(f) == 1
    np.testing.assert_allclose(f.spin[0], omega, rtol=1e-10, atol=1e-16)
    np.testing.assert_allclose(f.velocity[0], V, rtol=1e-12)
    assert f.period[0] == pytest.approx(2 * np.pi / 1e-3, rel=1e-10)
    I = np.sum(np.sum((x - com) ** 2, axis=1) - ((x - com) @ (omega / 1e-3)) ** 2) + n * 0.4 * 0.25
    assert f.moment_of_inertia[0] == pytest.approx(I, rel=1e-12)
    np.testing.assert_allclose(f.angular_momentum[0], I * omega, rtol=1e-10)


def test_sph_radius_from_density():
    m, rho = np.array([4.0]), 3.0
    f = an.fragments(m, np.zeros((1, 3)), np.zeros((1, 3)), omega=[[0, 0, 1.0]], density=rho)
    a = (3 * 4.0 / (4 * math.pi * 3.0)) ** (1 / 3)
    assert f.moment_of_inertia[0] == pytest.approx(0.4 * 4.0 * a**2)
    assert f.diameter[0] == pytest.approx(2 * a)


@settings(max_examples=40, deadline=None)
@given(data=st.data(), n=st.integers(1, 30))
def test_fragments_conserve_mass_momentum_angular_momentum(data, n):
    fl = lambda lo, hi: st.floats(lo, hi, allow_nan=False, allow_infinity=False)
    m = data.draw(hnp.arrays(float, n, elements=fl(0.1, 10.0)))
    x = data.draw(hnp.arrays(float, (n, 3), elements=fl(-100, 100)))
    v = data.draw(hnp.arrays(float, (n, 3), elements=fl(-5, 5)))
    w = data.draw(hnp.arrays(float, (n, 3), elements=fl(-1, 1)))
    r = data.draw(hnp.arrays(float, n, elements=fl(0.1, 2.0)))
    labels = data.draw(hnp.arrays(int, n, elements=st.integers(0, 4)))
    f = an.fragments(m, x, v, radius=r, omega=w, labels=labels)
    assert f.mass.sum() == pytest.approx(m.sum(), rel=1e-12)
    assert np.all(np.diff(f.mass) <= 0)
    np.testing.assert_allclose((f.mass[:, None] * f.velocity).sum(0), (m[:, None] * v).sum(0), atol=1e-9)
    L_in = (m[:, None] * np.cross(x, v)).sum(0) + ((0.4 * m * r**2)[:, None] * w).sum(0)
    L_out = (f.mass[:, None] * np.cross(f.position, f.velocity)).sum(0) + f.angular_momentum.sum(0)
    np.testing.assert_allclose(L_out, L_in, rtol=1e-9, atol=1e-7)
    # the spin times the moment of inertia about the spin axis gives back the angular momentum
    np.testing.assert_allclose(f.spin * f.moment_of_inertia[:, None], f.angular_momentum, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(np.bincount(f.labels, weights=m, minlength=len(f)), f.mass, rtol=1e-12)
    assert f.n_members.sum() == n


# --- SFD ---------------------------------------------------------------------------------------
def test_sfd_of_known_diameters():
    s = an.sfd([1.0, 5.0, 3.0, 3.0, 2.0])
    np.testing.assert_array_equal(s.diameter, [5.0, 3.0, 3.0, 2.0, 1.0])
    np.testing.assert_array_equal(s.count, [1, 3, 3, 4, 5])
    assert json.loads(json.dumps(s.to_dict()))["count"] == [1, 3, 3, 4, 5]


@settings(max_examples=50, deadline=None)
@given(hnp.arrays(float, st.integers(1, 50), elements=st.floats(1e-3, 1e5)))
def test_sfd_monotone(d):
    s = an.sfd(d)
    assert np.all(np.diff(s.diameter) <= 0)
    assert np.all(np.diff(s.count) >= 0)
    assert s.count[-1] == len(d) and s.count[0] >= 1
    for dk, nk in zip(s.diameter, s.count):
        assert nk == np.sum(d >= dk)


# --- largest remnant, bound mass ---------------------------------------------------------------
def spheres(m, x, v, rho=2700.0, w=None):
    m = np.asarray(m, float)
    r = (3 * m / (4 * np.pi * rho)) ** (1 / 3)
    return an.fragments(m, np.asarray(x, float), np.asarray(v, float), radius=r, omega=w)


def test_largest_remnant():
    M = ph.sphere_mass(10e3)
    w = np.array([[0, 0, 2 * np.pi / 7200], [0, 0, 0], [0, 0, 0]])
    f = spheres([M, 0.1 * M, 0.05 * M], [[0, 0, 0], [1e5, 0, 0], [0, 1e5, 0]], np.zeros((3, 3)), w=w)
    lr = an.largest_remnant(f, total_mass=1.25 * M)
    assert lr.mass == M and lr.mass_fraction == pytest.approx(0.8)
    assert lr.diameter == pytest.approx(10e3, rel=1e-12)
    assert lr.period == pytest.approx(7200.0, rel=1e-12)
    d = json.loads(json.dumps(lr.to_dict()))
    assert d["mass_fraction"] == pytest.approx(0.8) and d["units"]["period"] == "s"
    assert an.largest_remnant(f).mass_fraction == pytest.approx(1 / 1.15)


def test_bound_mass_two_body_energy():
    M = ph.sphere_mass(10e3)
    m = 1e-6 * M
    d = 50e3
    v_esc = math.sqrt(2 * ph.G * (M + m) / d)
    x = [[0, 0, 0], [d, 0, 0], [-d, 0, 0]]
    v = [[0, 0, 0], [0, 0.9 * v_esc, 0], [0, 0, -1.1 * v_esc]]
    b = an.bound_mass(spheres([M, m, m], x, v))
    np.testing.assert_array_equal(b.bound, [True, True, False])
    assert b.bound_mass == pytest.approx(M + m) and b.unbound_mass == pytest.approx(m)
    assert b.n_unbound == 1


def test_bound_mass_iterates():
    """B escapes the largest remnant alone but is bound to it together with A."""
    M = ph.sphere_mass(10e3)
    mb = 1e-9 * M
    D = 1e6
    A = [[200e3, 0, 0], [0, 0, 0]]  # as heavy as half the remnant, at rest: bound
    vb = 1.1 * math.sqrt(2 * ph.G * M / D)  # > escape from M (1.0), < escape from 1.5 M (1.22)
    x = [[0, 0, 0], A[0], [0, D, 0]]
    v = [[0, 0, 0], A[1], [vb, 0, 0]]
    f = spheres([M, 0.5 * M, mb], x, v)
    once = an.bound_mass(f, iterate=False)
    np.testing.assert_array_equal(once.bound, [True, True, False])
    it = an.bound_mass(f)
    np.testing.assert_array_equal(it.bound, [True, True, True])
    assert it.unbound_mass == 0.0 and it.iterations == 3


# --- spin change, efficiency, mu_ej ------------------------------------------------------------
def remnant_with_spin(omega_z, D=10e3):
    M = ph.sphere_mass(D)
    f = spheres([M], [[0, 0, 0]], [[0, 0, 0]], w=[[0, 0, omega_z]])
    return an.largest_remnant(f)


def test_spin_change():
    w0 = ph.critical_omega() / 2
    sc = an.spin_change(remnant_with_spin(0.8 * w0), w0)
    assert sc.delta_omega == pytest.approx(-0.2 * w0)
    assert sc.period_final == pytest.approx(2 * np.pi / (0.8 * w0))
    assert sc.period_initial == pytest.approx(2 * ph.critical_period())
    # a vector target spin is projected on the axis; a stationary target
    assert an.spin_change(remnant_with_spin(1e-4), [0, 0, 0]).delta_omega == pytest.approx(1e-4)
    d = json.loads(json.dumps(an.spin_change(remnant_with_spin(1e-4), 0.0).to_dict()))
    assert d["period_initial"] is None and d["units"]["delta_omega"] == "rad/s"


def test_transfer_efficiency_constructed():
    D, w0 = 10e3, 5e-4
    L0 = ph.spin_angular_momentum(D, w0)
    g = ph.impact_geometry(D, 850.0, 45.0)
    # the remnant (same body) takes up exactly half of the impactor's angular momentum
    w1 = w0 + 0.5 * g.angular_momentum / (0.4 * ph.sphere_mass(D) * (D / 2) ** 2)
    mt = an.momentum_transfer(remnant_with_spin(w1, D), L0, g.angular_momentum)
    assert mt.gamma == pytest.approx(0.5, rel=1e-10)
    assert mt.delta_l == pytest.approx(0.5 * g.angular_momentum, rel=1e-10)
    # retrograde (L_imp < 0) spinning the target down by the same amount: gamma > 0 as well
    r = ph.impact_geometry(D, 850.0, -45.0)
    w2 = w0 - 0.5 * g.angular_momentum / (0.4 * ph.sphere_mass(D) * (D / 2) ** 2)
    assert an.momentum_transfer(remnant_with_spin(w2, D), L0, r.angular_momentum).gamma == pytest.approx(0.5)
    # prograde impact that spins the target down: negative effectivity
    assert an.transfer_efficiency(0.9 * L0, L0, g.angular_momentum) < 0
    # plain formula, elementwise
    np.testing.assert_allclose(an.transfer_efficiency([3.0, 1.0], 1.0, [4.0, -2.0]), [0.5, 0.0])
    assert json.loads(json.dumps(mt.to_dict()))["gamma"] == pytest.approx(0.5)


def test_ejected_mass_ratio():
    assert an.ejected_mass_ratio(3.0e12, 2.0e12) == pytest.approx(1.5)
    np.testing.assert_allclose(an.ejected_mass_ratio([1.0, 5.0], [1.0, 1.0]), [1.0, 5.0])


# --- angle averages ----------------------------------------------------------------------------
ANGLES = [-75.0, -45.0, -15.0, 15.0, 45.0, 75.0]


@settings(max_examples=50, deadline=None)
@given(c=st.floats(-1e6, 1e6), method=st.sampled_from(["points", "trapezoid"]))
def test_angle_average_of_constant(c, method):
    assert an.angle_average(ANGLES, np.full(6, c), method) == pytest.approx(c, rel=1e-12, abs=1e-300)


def test_angle_average_weights():
    w = an.angle_weights(ANGLES)
    np.testing.assert_allclose(w, np.array([0.5, 1, 0.5, 0.5, 1, 0.5]) / 4)
    assert an.angle_average(ANGLES, [0, 0, 0, 0, 4.0, 0]) == pytest.approx(1.0)
    # (n, k) values are averaged along the first axis
    vals = np.stack([np.arange(6.0), np.ones(6)], axis=1)
    np.testing.assert_allclose(an.angle_average(ANGLES, vals), [w @ np.arange(6.0), 1.0])


def test_angle_average_trapezoid_converges_to_integral():
    # <sin^2(2 phi)... > check with f(phi) = cos(2 phi) on [0, 90]:
    # int cos(2p) sin(2p) dp / int sin(2p) dp = 0 exactly
    phi = np.linspace(0, 90, 181)
    assert an.angle_average(phi, np.cos(2 * np.radians(phi)), "trapezoid") == pytest.approx(0.0, abs=1e-4)
    # f = sin(2 phi): int sin^2 / int sin = (pi/4) / 1
    assert an.angle_average(phi, np.sin(2 * np.radians(phi)), "trapezoid") == pytest.approx(math.pi / 4, rel=1e-4)


# --- summary -----------------------------------------------------------------------------------
def test_summary_is_json():
    M = ph.sphere_mass(10e3)
    w0 = 2 * np.pi / (3 * 3600)
    # two escaping fragments and a satellite at rest 50 km away (bound to the remnant)
    f = spheres([M, 1e-3 * M, 1e-4 * M, 1e-5 * M], [[0, 0, 0], [1e6, 0, 0], [0, 1e6, 0], [0, 0, 5e4]],
                [[0, 0, 0], [0, 100.0, 0], [0, 0, 100.0], [0, 0, 0]],
                w=[[0, 0, 0.9 * w0], [0, 0, 0], [0, 0, 0], [0, 0, 0]])
    g = ph.impact_geometry(10e3, 850.0, 45.0)
    s = an.summarize(f, total_mass=1.02 * M, target_omega=w0,
                     l_target=ph.spin_angular_momentum(10e3, w0), l_impactor=g.angular_momentum)
    d = json.loads(json.dumps(s.to_dict(), allow_nan=False))
    assert d["n_fragments"] == 4
    assert d["largest"]["mass_fraction"] == pytest.approx(1 / 1.02)
    # the paper's ejected mass: every fragment but the largest remnant, the bound satellite too
    assert d["ejected"]["ejected_mass"] == pytest.approx(1.11e-3 * M, rel=1e-12)
    assert d["ejected"]["ejected_fraction"] == pytest.approx(1.11e-3 / 1.02, rel=1e-12)
    assert d["ejected"]["n_ejected"] == 3
    # the unbound mass leaves the satellite out
    assert d["bound"]["unbound_mass"] == pytest.approx(1.1e-3 * M, rel=1e-12) and "bound" not in d["bound"]
    assert d["bound"]["n_bound"] == 2
    assert d["spin_change"]["delta_omega"] == pytest.approx(-0.1 * w0)
    assert d["momentum_transfer"]["gamma"] < 0
    assert d["sfd"]["count"] == [1, 2, 3, 4]
    # everything is defined here except the slope of the SFD (no target particle size given)
    assert d["sfd"]["slope"] is None and sorted(d["undefined"]) == ["sfd.fit", "sfd.slope"]


def test_summary_undefined_quantities_are_null_with_a_reason():
    """Head-on impact into a still target, a non-rotating remnant: null, never an exception."""
    M = ph.sphere_mass(10e3)
    f = spheres([M, 1e-3 * M], [[0, 0, 0], [1e6, 0, 0]], [[0, 0, 0], [0, 100.0, 0]])
    head_on = ph.impact_geometry(10e3, 850.0, 0.0)
    assert head_on.angular_momentum == 0.0
    s = an.summarize(f, target_omega=0.0, l_target=0.0, l_impactor=head_on.angular_momentum)
    d = json.loads(json.dumps(s.to_dict(), allow_nan=False))
    assert d["momentum_transfer"]["gamma"] is None
    assert d["momentum_transfer"]["l_impactor"] == 0.0 and d["momentum_transfer"]["delta_l"] == 0.0
    assert d["largest"]["period"] is None and d["spin_change"]["period_initial"] is None
    assert d["spin_change"]["period_final"] is None and d["spin_change"]["delta_omega"] == 0.0
    assert set(d["undefined"]) == {"momentum_transfer.gamma", "largest.period", "spin_change.period_initial",
                                   "spin_change.period_final", "sfd.slope", "sfd.fit"}
    assert "head-on" in d["undefined"]["momentum_transfer.gamma"]
    # no impactor, no target spin given: the whole parts are null, with the reason
    d = an.summarize(f).to_dict()
    assert d["momentum_transfer"] is None and d["spin_change"] is None
    assert "momentum_transfer" in d["undefined"] and "spin_change" in d["undefined"]
    # the direct functions still refuse an undefined gamma
    with pytest.raises(ValueError, match="^l_impactor:"):
        an.momentum_transfer(f, 0.0, 0.0)


# --- validation --------------------------------------------------------------------------------
def _f():
    return spheres([1.0, 2.0], [[0, 0, 0], [5, 0, 0]], np.zeros((2, 3)))


@pytest.mark.parametrize("call, name", [
    (lambda: an.fragments([1.0, -1.0], np.zeros((2, 3)), np.zeros((2, 3)), radius=1.0), "mass"),
    (lambda: an.fragments([1.0, 1.0], np.zeros((3, 3)), np.zeros((2, 3)), radius=1.0), "position"),
    (lambda: an.fragments([1.0, 1.0], np.zeros((2, 3)), np.zeros((2, 2)), radius=1.0), "velocity"),
    (lambda: an.fragments([1.0, 1.0], np.zeros((2, 3)), np.zeros((2, 3)), radius=[1.0, 0.0]), "radius"),
    (lambda: an.fragments([1.0, 1.0], np.zeros((2, 3)), np.zeros((2, 3))), "radius"),
    (lambda: an.fragments([1.0, 1.0], np.zeros((2, 3)), np.zeros((2, 3)), density=-1.0), "density"),
    (lambda: an.fragments([1.0, 1.0], np.zeros((2, 3)), np.zeros((2, 3)), radius=1.0,
                          omega=np.zeros(2)), "omega"),
    (lambda: an.fragments([1.0, 1.0], np.zeros((2, 3)), np.zeros((2, 3)), radius=1.0,
                          labels=[0.5, 1.0]), "labels"),
    (lambda: an.friends_of_friends(np.zeros((4, 3)), -1.0), "linking_length"),
    (lambda: an.friends_of_friends(np.zeros((4, 2)), 1.0), "position"),
    (lambda: an.sfd([1.0, -2.0]), "diameter"),
    (lambda: an.largest_remnant(_f(), total_mass=0.0), "total_mass"),
    (lambda: an.largest_remnant([1, 2]), "fragments"),
    (lambda: an.spin_change(_f(), 1.0, axis=(0, 0, 0)), "axis"),
    (lambda: an.spin_change(_f(), [1.0, 2.0]), "target_omega"),
    (lambda: an.transfer_efficiency(1.0, 0.5, 0.0), "l_imp"),
    (lambda: an.momentum_transfer(_f(), 1.0, 0.0), "l_impactor"),
    (lambda: an.ejected_mass_ratio(1.0, 0.0), "m_ej_stationary"),
    (lambda: an.ejected_mass_ratio(-1.0, 1.0), "m_ej"),
    (lambda: an.angle_average([15.0, 100.0], [1.0, 1.0]), "angles_deg"),
    (lambda: an.angle_average([15.0, 45.0], [1.0, 1.0, 1.0]), "values"),
    (lambda: an.angle_average([0.0, 90.0], [1.0, 1.0]), "angles_deg"),
    (lambda: an.angle_average([15.0, 45.0], [1.0, 1.0], method="simpson"), "method"),
    (lambda: an.summarize(_f(), l_target=1.0), "l_impactor"),
])
def test_bad_input_names_the_argument(call, name):
    with pytest.raises(ValueError, match=rf"^{name}:"):
        call()
