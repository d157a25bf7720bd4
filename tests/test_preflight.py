"""`pyrotsph check` as a pre-flight (issue 24, item 8): Q/Q*_D, the SPH particle counts of target
and impactor (those the run builds), the lengths of the phases and a rough cost (against a real
run's steps), and a warning for each implausible scene (an error with --strict), none for a
plausible one."""
import json
import math

import h5py
import numpy as np
import pytest

from pyrotsph import physics, preflight
from pyrotsph.cli import main
from pyrotsph.scene import load_scene
from tiny import tiny_scene

def write(tmp_path, nbody=600.0, **kw):
    return tiny_scene(tmp_path, name="pre", reaccumulation=f"end_time = {nbody}", **kw)


def test_check_reports_what_the_run_will_be(tmp_path, capsys):
    path = write(tmp_path)
    assert main(["check", str(path)]) == 0
    cap = capsys.readouterr()
    assert cap.err == ""  # a plausible scene: no warning
    text = cap.out
    q = physics.impact_energy(2000.0, 10e3, 3000.0, 2700.0)
    qs = physics.q_star_d(10e3, 2700.0)
    assert f"Q/Q*_D = {q / qs:.3g}" in text and f"Q*_D = {qs:.4g} J/kg" in text
    info = preflight.preflight(load_scene(path))
    assert info["Q_over_QstarD"] == pytest.approx(q / qs, rel=1e-12)
    n = info["particles"]
    assert f"{n['target']} SPH particles" in text and f"{n['impactor']} SPH particles" in text
    assert info["lengths_s"] == {"stabilization": 2.0, "sph": 0.6, "nbody": 600.0, "nbody_automatic": False}
    assert "SPH 0.6 s" in text and "N-body 600 s" in text and "cost " in text and "memory    peak ~" in text
    # the counts and the cost against the run itself
    assert main(["run", str(path), "--no-progress"]) == 0
    with h5py.File(tmp_path / "out" / "fragmentation.h5", "r") as f:
        first = f["snapshots"][sorted(f["snapshots"])[0]]
        types = first["type"][()]
        steps = f["diagnostics/step"][-1] - f["diagnostics/step"][0]
    assert (n["target"], n["impactor"]) == (np.count_nonzero(types == 1), np.count_nonzero(types == 2))
    assert 0.2 < steps / info["cost"]["sph_steps"] < 5  # the rough cost's step estimate
    s = json.load(open(tmp_path / "out" / "summary.json"))
    assert s["reaccumulation"]["steps"] == pytest.approx(info["cost"]["nbody_steps"], rel=0.5)
    # --json: the same numbers
    capsys.readouterr()
    assert main(["check", str(path), "--json"]) == 0
    got = json.loads(capsys.readouterr().out)
    assert got["particles"]["target"] == n["target"] and got["Q_over_QstarD"] == pytest.approx(q / qs, rel=1e-12)


def test_the_automatic_nbody_length_is_five_days_for_basalt(tmp_path):
    path = write(tmp_path).read_text().replace("end_time = 600.0\n", "")
    (tmp_path / "auto.toml").write_text(path)
    L = preflight.preflight(load_scene(tmp_path / "auto.toml"))["lengths_s"]
    assert L["nbody"] == pytest.approx(5 * 86400.0, rel=1e-12) and L["nbody_automatic"] is True


@pytest.mark.parametrize("change, field, words", [
    ({"diameter": 1.0, "impactor": 0.2}, "target.diameter", "1 m is below 10 m"),
    ({"impactor": 12e3}, "impactor.diameter", "is larger than the target"),
    ({"spin": "period_h = 1.0"}, "target.period_h", "spins above the critical rate"),
    ({"spin": "spin_fraction = 1.5"}, "target.spin_fraction", "omega / omega_crit = 1.5"),
    ({"material": "rho0 = 1e-30", "spin": "period_h = 0.0"}, "material.rho0", "outside 100-20000 kg/m^3"),
    ({"material": "rho0 = 5e4"}, "material.rho0", "outside 100-20000 kg/m^3"),
    ({"end_time": 1e12}, "numerics.end_time", "beyond 1e+06 s"),
    ({"nbody": 1e12}, "reaccumulation.end_time", "beyond 1e+06 s"),
])
def test_implausible_scenes_warn_and_strict_refuses(tmp_path, capsys, change, field, words):
    path = write(tmp_path, **change)
    assert main(["check", str(path)]) == 0
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"pyrotsph: warning: {field}: ") and words in lines[0], err
    assert main(["check", str(path), "--strict"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"pyrotsph: {field}: ") and "--strict" in err
    # --strict refuses a run before anything is written
    assert main(["run", str(path), "--strict", "--no-progress"]) == 2
    assert not (tmp_path / "out" / "fragmentation.h5").exists()


def test_the_limits_are_the_stated_ones():
    assert preflight.PLAUSIBLE == {"min_diameter_m": 10.0, "density_kg_m3": (100.0, 20000.0), "max_end_time_s": 1e6}
    # at the edges: plausible
    # (P_crit = 10.4 h at 100 kg/m^3: a 12 h spin is below the critical rate, a 10 h one above)
    sc = load_scene_from(diameter=10.0, impactor=1.0, material="rho0 = 100.0", end_time=1e6, spin="period_h = 12.0")
    assert [w["field"] for w in preflight.warnings_of(sc)] == []
    assert math.isclose(preflight.preflight(sc)["omega_over_critical"],
                        2 * math.pi / 12 / 3600 / physics.critical_omega(100.0), rel_tol=1e-12)
    sc = load_scene_from(material="rho0 = 100.0", spin="period_h = 10.0")
    assert [w["field"] for w in preflight.warnings_of(sc)] == ["target.period_h"]


def load_scene_from(**kw):
    import tempfile
    from pathlib import Path

    d = Path(tempfile.mkdtemp())
    return load_scene(write(d, **kw))


def test_the_resolution_error_is_the_convergence_study_s():
    """pyrotsph check quotes one run's resolution error from the packaged table, which is the
    convergence study's (benchmarks/convergence.py table, from the committed rows): the same
    numbers, looked up at the finest measured N at or below the scene's N."""
    import importlib.util
    import os

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    spec = importlib.util.spec_from_file_location("convergence", os.path.join(root, "benchmarks", "convergence.py"))
    cv = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(cv)
    table = preflight.resolution_table()
    assert table == json.loads(json.dumps(cv.resolution_data(cv.read_rows())))  # regenerated with the rows
    lr = table["cases"]["default_fcc"]["observables"]["M_LR"]
    ns = sorted(int(k) for k in lr["error"])
    at = preflight.resolution(ns[1] + 1, table)["default_fcc"]["observables"]["M_LR"]
    assert (at["at_N"], at["error"]) == (ns[1], lr["error"][str(ns[1])])
    assert preflight.resolution(ns[0] - 1, table)["default_fcc"]["observables"]["M_LR"]["error"] is None
    beyond = preflight.resolution(lr["reference_N"], table)["default_fcc"]["observables"]["M_LR"]
    assert beyond["beyond_study"] and beyond["error"] is None
    # and what check prints for the default N (20k): the table's 20k errors
    text = "\n".join(preflight._resolution_lines(preflight.resolution(20000, table), 20000))
    line = next(x for x in text.splitlines() if "default scene" in x)
    assert f"M_LR {100 * lr['error']['20000']:.0f} %, " in line and " at 20k " in line


def test_the_memory_estimate_is_the_measured_peak():
    """pyrotsph check's memory estimate per rank is the measured peak of the run's largest phase,
    the default scene's fragmentation phase at 100k particles on 1 and 2 ranks (the latest rows of
    benchmarks/results/memory_phases.json), solved for the share that the ranks divide and the
    share that each rank holds whole; the constants are those two, rounded to 10 B."""
    import os

    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    rows = json.load(open(os.path.join(root, "benchmarks", "results", "memory_phases.json")))
    latest = {r["ranks"]: r for r in rows if "fragmentation" in r["phases"] and r["requested_particles"] == 100000}
    per = {p: sum(latest[p]["phases"]["fragmentation"]["peak_rss_over_empty_bytes"]) / latest[p]["particles"]
           for p in (1, 2)}
    assert preflight.MEMORY_DISTRIBUTED_B == pytest.approx(2 * per[1] - per[2], abs=5)
    assert preflight.MEMORY_REPLICATED_B == pytest.approx(per[2] - per[1], abs=5)
    for p in (1, 2):
        n = latest[p]["particles"]
        est = preflight.memory(n)["per_rank_bytes"][p] - preflight.MEMORY_START_UP_B
        assert est * p == pytest.approx(per[p] * n, rel=5e-3)  # the ranks' sum (constants rounded to 5 B)
