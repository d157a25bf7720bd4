"""The SFD's slope (issue 24, item 1): fitted from a stated multiple of the target's particle size,
never from the smallest body (the single hand-off spheres and the impactor's particles are the
resolution limit), reported with its range, its number of sizes and an uncertainty, or undefined
with the reason."""
import json
import math

import numpy as np
import pytest

from pyrotsph import family as an

Q = -1.6
DP = 10e3 / 20000 ** (1 / 3)  # the default target: 10 km in 20,000 particles, d_p = 368 m


def default_like_family(seed=1):
    """A largest remnant, an exact power law N(>=D_k) = k with slope Q from 4 km down to 1.3 d_p,
    2,865 single-particle hand-off spheres around d_p (their density at the hand-off varies) and
    360 impactor particles of 164 m: the default run's make-up (issue 24)."""
    rng = np.random.default_rng(seed)
    k = np.arange(1, 400)
    law = 4000.0 * k ** (1 / Q)
    law = law[law >= 1.3 * DP]
    singles = DP * rng.uniform(0.97, 1.1, 2865)
    impactor = 164.0 * rng.uniform(0.99, 1.01, 360)
    return np.concatenate([[9.5e3], law, singles, impactor]), law


def test_the_fit_starts_at_twice_the_target_particle_size():
    d, law = default_like_family()
    fit = an.sfd_fit(d, DP)
    inside = law[law >= 2 * DP]
    assert an.RESOLUTION_MULTIPLE == 2.0
    assert fit.d_min == pytest.approx(2 * DP, rel=1e-15) and fit.particle_diameter == DP
    assert fit.n_sizes == fit.n_fragments == len(inside) == 14
    assert fit.d_max == 4000.0
    assert fit.slope == pytest.approx(Q, rel=1e-9)  # the power law, exactly
    # the old fit (D >= 2 x the smallest body, an impactor particle) takes in the cliff of single
    # spheres and measures the resolution limit: the issue's -6 to -10
    old = an.sfd_fit(d, d.min(), multiple=2.0)
    assert old.n_sizes > 2800 and old.slope < -5.0
    # the same family with no cliff below the limit gives the same fit: the limit excludes it
    same = an.sfd_fit(np.concatenate([[9.5e3], law]), DP)
    assert (same.slope, same.n_sizes) == (fit.slope, fit.n_sizes)


def test_the_uncertainty_is_the_scatter_of_the_slope_between_families():
    """100 random families of 100 fragments from one power law: the scatter of the fitted
    slope is what each fit reports as its uncertainty (within 25 %)."""
    rng = np.random.default_rng(5)
    slopes, errors = [], []
    for _ in range(100):
        d = 2 * DP * rng.uniform(size=100) ** (1 / Q)
        fit = an.sfd_fit(np.concatenate([[1e5], d]), DP)
        assert fit.n_fragments == 100
        slopes.append(fit.slope)
        errors.append(fit.slope_error)
    ratio = np.median(errors) / np.std(slopes)
    assert 0.75 < ratio < 1.25, ratio
    # the least-squares slope of a cumulative SFD is biased shallow (documented: -1.49 at 100)
    assert Q < np.mean(slopes) < 0.85 * Q
    # reproducible: the bootstrap has a fixed seed
    assert an.sfd_fit(d, DP).slope_error == an.sfd_fit(d, DP).slope_error


def test_too_few_sizes_is_undefined_with_the_reason():
    law = 4000.0 * np.arange(1, 6) ** (1 / Q)  # 5 sizes, all >= 2 d_p
    ok = an.sfd_fit(np.concatenate([[9e3], law]), DP)
    assert ok.defined and ok.n_sizes == 5 and math.isfinite(ok.slope_error)
    few = an.sfd_fit(np.concatenate([[9e3], law[:4], np.full(50, DP)]), DP)
    assert not few.defined and math.isnan(few.slope) and math.isnan(few.slope_error)
    assert few.n_sizes == 4
    assert "4 distinct fragment sizes at or above 2 x the target particle size" in few.reason
    assert "54 fragments besides the largest remnant, 50 below the limit), 5 needed" in few.reason
    assert "only the largest remnant" in an.sfd_fit([9e3], DP).reason
    with pytest.raises(ValueError, match="^fragments: 4 distinct"):
        an.sfd_slope(np.concatenate([[9e3], law[:4]]), DP)
    assert an.sfd_slope(np.concatenate([[9e3], law]), DP) == ok.slope
    with pytest.raises(ValueError, match="^particle_diameter:"):
        an.sfd_fit(law, 0.0)


def test_particle_diameter_is_that_of_one_particles_volume():
    dp = an.particle_diameter(10e3, 20000)
    assert math.pi / 6 * dp**3 == pytest.approx(math.pi / 6 * 10e3**3 / 20000, rel=1e-12)
    with pytest.raises(ValueError, match="^particles:"):
        an.particle_diameter(10e3, 0)


def test_the_summary_reports_the_fit_with_its_range():
    d, law = default_like_family()
    m = 2700.0 * math.pi / 6 * d**3
    x = np.arange(len(d))[:, None] * np.array([[1e5, 0.0, 0.0]])
    f = an.fragments(m, x, np.zeros_like(x), radius=d / 2)
    s = json.loads(json.dumps(an.summarize(f, particle_diameter=DP).to_dict(), allow_nan=False))
    fit = s["sfd"]["fit"]
    assert s["sfd"]["slope"] == fit["slope"] == pytest.approx(Q, rel=1e-9)
    assert fit["slope_error"] > 0 and fit["n_sizes"] == 14 and fit["d_min"] == pytest.approx(2 * DP)
    assert fit["units"]["d_min"] == "m" and "least squares" in fit["method"]
    assert "sfd.slope" not in s["undefined"]
    # without the particle size there is no honest fit range: undefined, with the reason
    s = an.summarize(f).to_dict()
    assert s["sfd"]["slope"] is None and "particle size" in s["undefined"]["sfd.slope"]
