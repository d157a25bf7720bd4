"""Fast subset of the stress suite (benchmarks/stress.py): scenes at the edges, tiny N and short
phases, through the ordinary pipeline (scene_from_dict -> run_fragmentation). Each must finish
with no non-finite value, close its mass budget to round-off, conserve momentum and angular
momentum within the bounds below, and keep its time step above a floor.

Bounds, from the measurements in docs/stability.md:
- momentum: the SPH pair forces are antisymmetric (gravity off: 4e-16); Barnes-Hut gravity is
  not (theta 0.5: 1e-8, theta 0.2: 1e-10 at N = 500). Bound 1e-6.
- angular momentum: the deviatoric-stress force of standard SPH is not pairwise central, so it
  conserves L only as sum_j V_j r_ij (x) grad W_ij -> -I, which fails at the surface (strength off:
  1.7e-4; on: 1.6e-2 at N = 500, 2.7e-3 at N = 2000 — it falls with resolution). Measured here
  (N = 250) 6e-4 .. 6.1e-3 for the impacts: bound 2e-2; the target alone (no shock) 4.6e-7 over
  its short phase: bound 1e-5.
- dt: a collapsing step is orders of magnitude below the Courant step of the initial state
  (stress.dt_scale); measured here dt_min / dt_scale = 0.036 (100 km) .. 1.46 (spin). Floor 1e-2.
"""
import os
import sys

import pytest

from conftest import REPO

sys.path.insert(0, os.path.join(REPO, "benchmarks"))
import stress  # noqa: E402

N = 250  # target particles
CASES = ["spin_095", "q10", "grazing85", "retro75", "v10", "d100km", "d1km", "ice"]


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("stress_cache"))


@pytest.mark.parametrize("case", CASES)
def test_stress_case(case, tmp_path, cache):
    d = stress.scene_dict(case, N, str(tmp_path), cache, crossings=0.3, rotations=0.005, stab_time=2.0)
    d["_target_only"] = bool(stress.CASES[case][1].get("_spin"))
    r = stress.run_case_here(d)
    assert r["finished"], r.get("traceback")
    assert r["nonfinite"] == 0
    assert abs(r["mass_budget"]) < 1e-12
    assert r["momentum_error"] < 1e-6
    assert r["angular_momentum_error"] < (1e-5 if case == "spin_095" else 2e-2)
    assert r["dt_min_over_scale"] > 1e-2, (r["dt_min"], r["dt_scale"])
    assert r["t_end"] == pytest.approx(d["numerics"]["end_time"], rel=1e-9)


def test_stress_removed_particles_close_the_budgets(tmp_path, cache):
    """10 km/s, six crossing times: the impactor particle flies beyond 6 R and is removed. Counted
    at removal, mass closes exactly and momentum to the bound above; the live particles alone
    miss the impactor's momentum (negative control: measured 0.14 of sum m|v|; energy 0.70
    live-only against 0.18 counted)."""
    d = stress.scene_dict("v10", N, str(tmp_path), cache, crossings=6.0, stab_time=2.0)
    r = stress.run_case_here(d)
    assert r["finished"], r.get("traceback")
    assert r["removed"] >= 1 and r["nonfinite"] == 0
    assert abs(r["mass_budget"]) < 1e-12
    assert r["momentum_error"] < 1e-6
    assert r["momentum_error_live_only"] > 0.05
    assert r["energy_error"] < r["energy_error_live_only"]
