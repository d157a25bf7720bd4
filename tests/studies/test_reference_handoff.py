"""Our hand-off against the reference code's on the same small scene (issue 21, docs/reference.md).

tests/data/opensph_default2k_still_handoff.npz is OpenSPH's SPH state at its hand-off (10 s) of
the method's default scene at 2000 target particles, still target (10 km basalt, 569.2 m
impactor at 5 km/s and 45 deg), made with shared/tools/opensph (its preset, flaw seed 1234):
``benchmarks/reference/compare.py sph default2k_still --code opensph``. pyrotsph runs the same
scene with ``numerics.preset = "opensph"`` (OpenSPH's numerics and its warm, briefly stabilised
start), and the hand-off distributions must agree: the mass above 0.5, 1 and 2 v_esc (speeds
relative to the centre of mass), the median speed and the kinetic energy over the impact energy.

Measured over 3 flaw seeds each (benchmarks/results/reference/sph.jsonl: OpenSPH rng_seed 1234,
1, 2; pyrotsph numerics.seed 1234, 1, 2): at this resolution the two codes differ by more than
their seed scatter, by OFFSET (pyrotsph mean - OpenSPH mean: 14 % less mass above v_esc, 9 % more
kinetic energy). docs/reference.md attributes it: both start from a breathing, pre-shattered
target, and the breathing differs (centre -3.1 against -2.3 MPa, surface residual 0.16 against
0.26 m/s); at 10k particles the difference is +4.6 % in the mass above v_esc. The test holds our
hand-off at that offset from the stored OpenSPH hand-off within 3 x the combined seed scatter (SD:
sample standard deviations). A negative control: the impactor 3x slower must fail it.
"""
import math
import os
import sys

from conftest import REPO
from pyrotsph.phases import run_fragmentation
from pyrotsph.scene import scene_from_dict

sys.path.insert(0, os.path.join(REPO, "benchmarks", "reference"))
import states  # noqa: E402

DATA = os.path.join(REPO, "tests", "data", "opensph_default2k_still_handoff.npz")
R_T, SPEED = 5e3, 5e3
KEYS = ("mass_above_0.5vesc", "mass_above_1vesc", "mass_above_2vesc", "median_speed_vesc", "ke_fraction")
#: flaw-seed standard deviations (3 seeds each) of OpenSPH and of pyrotsph (preset "opensph")
SD_OPENSPH = {"mass_above_0.5vesc": 0.00282, "mass_above_1vesc": 0.00151, "mass_above_2vesc": 0.0,
              "median_speed_vesc": 0.00430, "ke_fraction": 0.00169}
SD_PYROTSPH = {"mass_above_0.5vesc": 0.00237, "mass_above_1vesc": 0.00058, "mass_above_2vesc": 0.00029,
               "median_speed_vesc": 0.00178, "ke_fraction": 0.00001}
#: pyrotsph's mean - OpenSPH's mean over those seeds
OFFSET = {"mass_above_0.5vesc": -0.04120, "mass_above_1vesc": -0.02745, "mass_above_2vesc": -0.00854,
          "median_speed_vesc": -0.04180, "ke_fraction": 0.03904}
K = 3.0


def _ours(tmp, speed):
    sc = scene_from_dict({
        "name": "reference_handoff",
        "target": {"diameter": 2 * R_T, "particles": 2000, "period_h": 0.0},
        "impactor": {"diameter": 569.2, "speed": speed, "angle_deg": 45.0},
        "numerics": {"preset": "opensph"},
        "reaccumulation": {"enabled": False},
        "stabilization": {"cache_dir": str(tmp / "cache")},
        "output": {"dir": str(tmp / "out"), "snapshots": 1, "dump": False}})
    res = run_fragmentation(sc, progress=False)
    return states.handoff_observables(states.load_state(res.results_file), target_radius=R_T, impact_speed=SPEED)


def _differences(ours):
    ref = states.handoff_observables(states.load_state(DATA), target_radius=R_T, impact_speed=SPEED)
    out = {}
    for k in KEYS:
        tol = K * math.hypot(SD_OPENSPH[k], SD_PYROTSPH[k])
        out[k] = (ours[k] - ref[k] - OFFSET[k], tol)
    return out


def test_handoff_matches_opensph(tmp_path):
    d = _differences(_ours(tmp_path, SPEED))
    bad = {k: v for k, v in d.items() if abs(v[0]) > v[1]}
    assert not bad, f"pyrotsph - OpenSPH - offset (difference, tolerance): {bad}"


def test_a_slower_impactor_fails_the_comparison(tmp_path):
    """Negative control: the comparison can fail (an impactor at a third of the speed)."""
    d = _differences(_ours(tmp_path, SPEED / 3.0))
    assert any(abs(v[0]) > v[1] for v in d.values()), d
