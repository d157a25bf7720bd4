"""The accuracy-cost harness (pyrotsph.studies.accuracy), the presets and numerics.auto.

The harness runs for real on a tiny scene (a 10 km target of 600 particles, 1.5 s of SPH, 30 min
of N-body): the reference and two coarser variants (N/2, N/4), through the campaign machinery.
"""
import json
import math
import os

import numpy as np
import pytest

from pyrotsph.studies import accuracy as acc
from pyrotsph import physics
from pyrotsph.scene import AUTO_TOLERANCE, PRESETS, SceneError, auto_decisions, scene_from_dict


def tiny(tmp_path, particles=600):
    """The campaign tests' tiny scene (test_campaign._base) with its own output folder."""
    from test_campaign import _base

    return {**_base(tmp_path, particles), "output": {"dir": str(tmp_path / "o"), "snapshots": 2, "dump": False}}


# --- presets --------------------------------------------------------------------------------
@pytest.mark.parametrize("name", ["fast", "balanced", "accurate", "reference"])
def test_preset_names_resolve_to_their_values(tmp_path, name):
    sc = scene_from_dict({**tiny(tmp_path), "numerics": {"preset": name}})
    for sec, tab in PRESETS[name].items():
        for k, v in tab.items():
            assert getattr(getattr(sc, sec), k) == v, f"{name}: {sec}.{k}"
    # an explicit value wins over the preset's
    k, v = next(iter(PRESETS[name]["numerics"].items()))
    other = {bool: lambda x: not x, float: lambda x: x * 0.5 + 0.01, int: lambda x: 2 if x != 2 else 3,
             str: lambda x: x}[type(v)](v)
    if other != v:
        sc = scene_from_dict({**tiny(tmp_path), "numerics": {"preset": name, k: other}})
        assert getattr(sc.numerics, k) == other


def test_presets_are_ordered_by_strictness():
    """fast <= balanced <= accurate in resolution-independent strictness: the Courant number."""
    c = [PRESETS[p]["numerics"].get("courant") for p in ("fast", "balanced", "accurate")]
    assert c[0] >= c[1] >= c[2]


# --- numerics.auto --------------------------------------------------------------------------
def test_auto_estimates_and_switches(tmp_path):
    d = tiny(tmp_path)
    d["numerics"] = {"end_time": 8.0, "auto": True}
    sc = scene_from_dict(d)
    log = {x["field"]: x for x in sc.auto_log}
    # g T / v_esc from the sphere's surface gravity and escape speed (physics), independently
    R, rho, T = 5e3, 2700.0, 8.0
    g = physics.G * physics.sphere_mass(10e3, rho) / R**2
    iv = log["numerics.gravity"]["estimate"]["g_T_over_v_esc"]
    assert iv == pytest.approx(g * T / physics.escape_speed(R, rho), rel=1e-12)
    assert iv < AUTO_TOLERANCE["gravity"]
    # the body turns omega T in the phase: 2 pi / 3 h x 8 s
    assert log["numerics.hooke_rotation"]["estimate"]["omega_T_rad"] == pytest.approx(2 * math.pi / 10800 * 8, rel=1e-12)
    assert sc.numerics.gravity is False and sc.numerics.hooke_rotation is False
    assert log["numerics.gravity"]["applied"] and log["numerics.hooke_rotation"]["applied"]
    assert "negligible" in log["numerics.gravity"]["reason"]
    # an explicit value wins, and the log says so
    d["numerics"]["gravity"] = True
    sc = scene_from_dict(d)
    g_log = {x["field"]: x for x in sc.auto_log}["numerics.gravity"]
    assert sc.numerics.gravity is True and not g_log["applied"] and "set explicitly" in g_log["reason"]
    # a 100 km target over 60 s needs both: nothing switched off
    d = tiny(tmp_path)
    d["target"]["diameter"] = 100e3
    d["impactor"]["diameter"] = 20e3
    d["numerics"] = {"end_time": 60.0, "auto": True}
    sc = scene_from_dict(d)
    assert sc.numerics.gravity and sc.numerics.hooke_rotation
    assert not any(x["applied"] for x in sc.auto_log) and all("needed" in x["reason"] for x in sc.auto_log)
    # without auto: no decisions applied, no log
    assert not hasattr(scene_from_dict(tiny(tmp_path)), "auto_log")
    assert [x["field"] for x in auto_decisions(sc)] == ["numerics.gravity", "numerics.hooke_rotation"]


# --- the numbers of the harness ----------------------------------------------------------------
def test_observed_order_and_richardson_exact():
    """f = f_inf + c h^p with h ~ N^(-1/3): the order and the limit come back exactly."""
    n = np.array([8000, 4000, 2000])
    for p in (1.0, 2.0):
        f = 0.7 + 0.3 * (n ** (-1.0 / 3.0)) ** p
        q, f_inf = acc.observed_order(n, f)
        assert q == pytest.approx(p, rel=1e-9) and f_inf == pytest.approx(0.7, rel=1e-9)
    assert all(math.isnan(x) for x in acc.observed_order(n, [0.7, 0.8, 0.75]))  # not monotone


def test_pareto_front():
    cost, err = [1, 2, 3, 4, 5], [0.5, 0.6, 0.1, 0.1, 0.01]
    assert acc.pareto(cost, err) == [0, 2, 4]


def test_unknown_knob(tmp_path):
    with pytest.raises(SceneError, match="--knobs: unknown knob 'nope'"):
        acc.plan(tiny(tmp_path), out=str(tmp_path / "h"), knobs=["nope"])


def test_harness_on_a_tiny_scene(tmp_path, capsys):
    """Reference + N/2 + N/4, real runs: the reference's errors against itself are 0, the
    coarsest run's are the largest, the JSON has the documented keys, a rerun runs nothing."""
    base = tmp_path / "tiny.toml"
    from pyrotsph.studies.campaign import _toml_value

    d = tiny(tmp_path)
    # hcp, the lattice this was measured on: on fcc the hand-off energy error at these sizes is
    # not monotone (measured 0.037 at N/2, 0.0089 at N/4); the harness is what is tested here
    d["target"] = {**d["target"], "lattice": "hcp"}
    base.write_text(f'name = "tiny"\n' + "".join(
        f"[{sec}]\n" + "".join(f"{k} = {_toml_value(v)}\n" for k, v in tab.items())
        for sec, tab in d.items() if isinstance(tab, dict)))
    out = tmp_path / "h"
    argv = [str(base), "--out", str(out), "--knobs", "N", "--no-pairs", "--no-still"]
    assert acc.main(argv) == 0
    t = json.load(open(out / acc.FILENAME))
    assert set(t) >= {"scene", "reference", "strict", "rows", "columns", "errors", "convergence", "budget"}
    assert [r["label"] for r in t["rows"]] == ["reference", "N/2", "N/4"]
    assert [r["particles"] for r in t["rows"]] == [600, 300, 150]
    for r in t["rows"]:
        assert r["status"] == "done"
        assert set(acc.COLUMNS) <= set(r), set(acc.COLUMNS) - set(r)
        assert r["cpu_s"] > 0 and r["peak_rss_mb"] > 10 and r["sph_steps"] > 0 and r["wall_s"] > 0
    ref, half, quarter = t["rows"]
    assert all(ref[f"err_{k}"] == 0.0 for k in acc.ERRORS if "budget" not in k and k not in ("mu_ej", "sfd_slope"))
    # coarser is worse: the hand-off fields and the largest remnant
    for k in ("err_handoff_energy", "err_lr_mass_fraction"):
        assert quarter[k] > half[k] > 0.0, k
    # the table is the runs' numbers
    s = json.load(open(out / "cases" / ref["id"] / "summary.json"))
    assert ref["lr_mass_fraction"] == s["largest"]["mass_fraction"]
    assert ref["ejected_mass"] == s["ejected"]["ejected_mass"]
    # the SFD's slope is the summary's (undefined in runs this small: NaN, and so its error)
    q = s["sfd"]["fit"]["slope"]
    assert (ref["sfd_slope"] == q and ref["err_sfd_slope"] == 0.0) if q is not None else \
        (math.isnan(ref["sfd_slope"]) and math.isnan(ref["err_sfd_slope"]) and "sfd.slope" in s["undefined"])
    assert half["err_ejected_mass"] == pytest.approx(abs(half["ejected_mass"] / ref["ejected_mass"] - 1), rel=1e-12)
    assert os.path.getsize(out / "accuracy.h5") > 0 and os.path.getsize(out / "convergence.png") > 1000
    assert os.path.getsize(out / "accuracy_lr_mass_fraction.png") > 1000
    capsys.readouterr()
    assert acc.main(argv) == 0  # resumable: the finished cases are skipped
    assert capsys.readouterr().out.count("finished, skipped") == 3
