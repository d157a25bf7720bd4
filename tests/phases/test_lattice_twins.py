"""The still twins at +45 and -45 deg (issue 22; docs/convergence.md, "Lattice handedness"): on
the fcc lattice their spin changes are equal and opposite within the flaw-seed noise; on hcp they
are not (the handedness bias the campaign found, docs/campaigns.md) — already at 1000 particles.

The measure: omega_z of the largest remnant at the hand-off (friends of friends, 1.5 h), the
spin change of a still target, for a 10 km basalt target hit at Q/Q*_D = 0.1, 5 km/s, through the
stabilisation and 8 s of SPH (benchmarks/lattice_twins.py, the same scene). Measured at 976 (fcc)
and 1000 (hcp) target particles, flaw seeds 1-4: the asymmetry a = |w(+) + w(-)| / (|w(+)| + |w(-)|)
is 0.44, 0.37, 0.37, 0.93 % on fcc (the seed spread of w(+45): sd 0.66 % of its mean, so a ~ 0.5 %
is the noise of two independent flaw draws), and 6.2, 6.2, 7.0, 6.2 % on hcp (|w(-45)| > |w(+45)|
for every seed: the lattice, not the flaws; at 2000 and 4000 particles 15-17 % and 21 %, with
|w(+45)| the larger at 2000: the sign depends on where the impact meets the lattice). Seed 1 here.
"""
import os

import pytest

from pyrotsph.family.fragments import fragments
from pyrotsph.phases.fragment import run_fragmentation
from pyrotsph.scene import scene_from_dict

FCC_MAX = 0.02  # the noise's 3 sigma (0.47 % per twin pair) with room: the largest of 4 seeds was 0.93 %
HCP_MIN = 0.04  # the bias measured 6.2-7.0 %


def _spin_change(tmp_path, lattice, angle, seed=1, particles=1000):
    sc = scene_from_dict({
        "target": {"diameter": 10e3, "particles": particles, "period_h": 0.0, "lattice": lattice},
        "impactor": {"q_ratio": 0.1, "speed": 5000.0, "angle_deg": angle},
        "stabilization": {"time": 60.0, "delta": 0.05, "tolerance": 1e-3, "cache_dir": str(tmp_path / "cache")},
        "numerics": {"preset": "balanced", "end_time": 8.0, "seed": seed},
        "output": {"dir": str(tmp_path / f"{lattice}{angle:g}"), "snapshots": 1, "dump": False}})
    st = run_fragmentation(sc, progress=False, resume=False).final_state
    fr = fragments(st["mass"], st["x"], st["v"], density=st["rho"], linking_length=1.5 * st["h"])
    assert fr.mass[0] > 0.999 * st["mass"].sum()  # a cratering impact: the target stays whole
    return float(fr.spin[0][2])


@pytest.mark.parametrize("lattice", ["fcc", "hcp"])
def test_still_twins_spin_changes_are_mirror_images(tmp_path, lattice):
    wp, wm = _spin_change(tmp_path, lattice, 45.0), _spin_change(tmp_path, lattice, -45.0)
    asym = abs(wp + wm) / (abs(wp) + abs(wm))
    print(f"\n{lattice}: omega(+45) {wp:+.4e}, omega(-45) {wm:+.4e} rad/s, asymmetry {asym:.4f}")
    assert wp > 5e-5 and wm < -5e-5  # prograde spins up, retrograde the other way (6.4e-5 rad/s)
    if lattice == "fcc":
        assert asym < FCC_MAX
    else:  # the negative control: hcp's handedness (the default before fcc) is above the noise
        assert asym > HCP_MIN
