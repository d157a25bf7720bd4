"""The target's lattice (target.lattice, particles.sphere): which lattices the mirror of the impact
geometry maps onto themselves, and how near their counts come to the request.

The impact at -phi is that at +phi mirrored by y -> -y (physics.impact_geometry puts the impactor
at ((R_t + R_i) cos phi, (R_t + R_i) sin phi, 0) moving along -x), so a still target's twins at
±phi are mirror images exactly when the target and the impactor lattices are mapped onto
themselves by y -> -y about their centres. hcp is not (its B layers sit over the triangles that
point one way in y: the campaign's handedness bias, docs/campaigns.md); fcc in its cubic
orientation is, bit for bit, with the impact plane z = 0 a mirror too (docs/convergence.md)."""
import numpy as np
import pytest
from scipy.spatial import cKDTree

from pyrotsph.particles import fcc_ball, sphere
from pyrotsph.phases.fragment import impactor_particles
from pyrotsph.phases.stabilize import target_particles
from pyrotsph.scene import SceneError, scene_from_dict


def _still(lattice, angle, n=2000):
    return scene_from_dict({"target": {"diameter": 10e3, "particles": n, "period_h": 0.0, "lattice": lattice},
                            "impactor": {"q_ratio": 0.1, "speed": 5000.0, "angle_deg": angle},
                            "stabilization": {"enabled": False}})


def _rows(x, v=None):
    """The particle set as a set of rows (positions, and velocities if given)."""
    a = x if v is None else np.hstack([x, v])
    return {tuple(r) for r in a.tolist()}


def _mirror_gap(x, axis):
    """Largest distance from a mirrored particle to the nearest particle [m]."""
    y = x.copy()
    y[:, axis] = -y[:, axis]
    return float(cKDTree(x).query(y)[0].max())


@pytest.mark.parametrize("n", [60, 300, 2000, 20000])
def test_fcc_ball_has_every_mirror_of_the_cube(n):
    x = sphere(5e3, n, 2700.0, lattice="fcc").x
    for axis in range(3):
        y = x.copy()
        y[:, axis] = -y[:, axis]
        assert _rows(y) == _rows(x)  # bit for bit
    assert _rows(x[:, [1, 0, 2]]) == _rows(x) == _rows(x[:, [0, 2, 1]])  # exchange of axes
    assert np.abs(x.mean(0)).max() < 1e-9 * 5e3  # centred: every point has its opposite


def test_fcc_ball_is_a_close_packing():
    """12 nearest neighbours at dx in the interior (as hcp), the next shell at sqrt 2 dx (6)."""
    x = fcc_ball(10.0, 1.0)
    inner = np.linalg.norm(x, axis=1) < 7.0
    d, _ = cKDTree(x).query(x[inner], k=19)
    np.testing.assert_allclose(d[:, 1:13], 1.0, rtol=1e-12)
    np.testing.assert_allclose(d[:, 13:19], np.sqrt(2.0), rtol=1e-12)
    assert len(fcc_ball(10.0, 1.0, centre="hole")) != len(x)


@pytest.mark.parametrize("lattice", ["fcc", "cubic"])
def test_still_twins_at_plus_and_minus_phi_are_mirror_images(lattice):
    """Target and impactor (placed, set back to first contact at contact_time()) at -45 deg are
    those at +45 deg mirrored by y -> -y, positions and velocities; the impact plane z = 0 is a
    mirror of both as well."""
    sp, sm = _still(lattice, 45.0), _still(lattice, -45.0)
    tp, tm = target_particles(sp), target_particles(sm)
    assert _rows(tp.x) == _rows(tm.x)
    ip, im = impactor_particles(sp, tp), impactor_particles(sm, tm)
    assert len(ip) >= 100
    flip = np.array([1.0, -1.0, 1.0])
    gap = lambda a, b: cKDTree(a).query(b)[0].max()
    assert gap(ip.x * flip, im.x) <= 1e-12 * 5e3 and len(ip) == len(im)
    np.testing.assert_array_equal(ip.v * flip, im.v)
    for axis in (1, 2):  # the target alone: y and z mirrors
        assert _mirror_gap(tp.x, axis) <= 1e-12 * 5e3
    z = ip.x - ip.x.mean(0)
    assert _mirror_gap(z, 2) <= 1e-9 * 5e3 and _mirror_gap(z, 1) <= 1e-9 * 5e3


def test_hcp_is_not_mirror_symmetric_negative_control():
    """The default lattice fails the same check: a mirrored particle lands 0.86-1.0 spacings from
    the nearest one (measured at 1k-20k particles), so the ±phi twins are not mirror images."""
    for n in (1000, 2000, 5000, 20000):
        p = sphere(5e3, n, 2700.0, lattice="hcp")
        dx = (p.m[0] / 2700.0) ** (1 / 3)  # volume per particle^(1/3)
        assert _mirror_gap(p.x, 1) > 0.8 * dx


@pytest.mark.parametrize("lattice, lo, hi, rms_max, max_max", [
    # measured over these 40 log-uniform requests per range (docs/convergence.md, "Lattice
    # handedness"): fcc rms 0.0084 | 0.0043 | 0.0020, max 0.0235 | 0.0102 | 0.0053; hcp rms
    # 0.0056 | 0.0030 | 0.0014, max 0.0187 | 0.0094 | 0.0047
    ("fcc", 1000, 3000, 0.0105, 0.03), ("fcc", 3000, 10000, 0.0055, 0.013), ("fcc", 10000, 30000, 0.0025, 0.0066),
    ("hcp", 1000, 3000, 0.007, 0.023), ("hcp", 3000, 10000, 0.0038, 0.012)])
def test_count_accuracy(lattice, lo, hi, rms_max, max_max):
    """|n / n_requested - 1|: fcc's shells are coarser (multiplicities up to 48 about a centre of the
    cube's symmetry), so it comes 1.4-1.5x less near than hcp (another sample: 2-3x); the masses and h follow the count made."""
    ns = np.unique(np.exp(np.random.default_rng(1).uniform(np.log(lo), np.log(hi), 40)).astype(int))
    e = np.array([len(sphere(5e3, n, 2700.0, lattice=lattice)) / n - 1.0 for n in ns])
    assert np.sqrt(np.mean(e**2)) <= rms_max and np.abs(e).max() <= max_max


def test_lattice_is_validated():
    with pytest.raises(SceneError, match=r"^target\.lattice: must be one of 'hcp', 'fcc', 'cubic', got 'bcc'"):
        scene_from_dict({"target": {"lattice": "bcc"}})
    with pytest.raises(ValueError, match="lattice"):
        sphere(1.0, 100, 1.0, lattice="bcc")
