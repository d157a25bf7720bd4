"""The whole chain on tiny scenes (300 target particles, 1.5 s of SPH, 30 min of N-body): the
numbers of summary.json against what the independent files say (fragmentation.h5: the SPH
state at the hand-off; reaccumulated.h5: the N-body end state; family.h5: the fragments), the
budgets from one phase to the next, null for undefined quantities, and an analysis that fails
without losing the simulation."""
import json
import math
import os

import h5py
import numpy as np
import pytest

from pyrotsph import cli, experiment
from pyrotsph import family as analysis
from pyrotsph.experiment import run_experiment
from pyrotsph.scene import load_scene, scene_from_dict

RHO = 2700.0
D_T, D_I, SPEED = 10e3, 2000.0, 4000.0
M_I = RHO * math.pi / 6 * D_I**3
E_SUB = 5e5  # J/kg: a few shocked particles (the impactor among them) are vapour at the hand-off


def tiny(out, cache, angle=45.0, period_h=3.0, sublimation=None):
    re = {"end_time": 1800.0}
    if sublimation is not None:
        re["sublimation_energy"] = sublimation
    return {"name": "tiny", "target": {"diameter": D_T, "particles": 300, "period_h": period_h},
            "impactor": {"diameter": D_I, "speed": SPEED, "angle_deg": angle, "gap": 0.5},
            "stabilization": {"time": 20.0, "delta": 0.05, "cache_dir": str(cache)},
            "numerics": {"end_time": 1.5, "theta": 0.7},
            "reaccumulation": re,
            "output": {"dir": str(out), "snapshots": 2, "dump": False}}


def sph_state(out):
    """The SPH particles handed off (last snapshot + those removed far away) from fragmentation.h5."""
    with h5py.File(os.path.join(out, "fragmentation.h5"), "r") as f:
        snap = f["snapshots"][sorted(f["snapshots"])[-1]]
        assert snap.attrs["time"] == pytest.approx(1.5, rel=1e-9)
        parts = [snap] + ([f["escaped"]] if "escaped" in f else [])
        return {k: np.concatenate([p[k][()] for p in parts]) for k in ("mass", "x", "v", "e")}


def orbital_l(m, x, v):
    return (m[:, None] * np.cross(x, v)).sum(0)


def sphere_l(g):
    m, x, v, r, w = (np.asarray(g[k][()]) for k in ("m", "x", "v", "r", "omega"))
    return orbital_l(m, x.reshape(-1, 3), v.reshape(-1, 3)) + ((0.4 * m * r**2)[:, None] * w.reshape(-1, 3)).sum(0)


def family(out):
    with h5py.File(os.path.join(out, "family.h5"), "r") as f:
        d = {k: f["fragments"][k][()] for k in f["fragments"]}
        d["sfd_diameter"], d["sfd_count"] = f["sfd/diameter"][()], f["sfd/count"][()]
        d["summary"] = json.loads(f.attrs["summary"])
    return d


def summary(out):
    with open(os.path.join(out, "summary.json")) as f:
        return json.load(f)


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return tmp_path_factory.mktemp("cache")


@pytest.fixture(scope="module")
def rotating(tmp_path_factory, cache):
    """A prograde 45 deg impact into a target spinning with P = 3 h, vapour removed at the
    hand-off, and the same impact into a still target (<out>/stationary)."""
    out = tmp_path_factory.mktemp("rot") / "out"
    scene = scene_from_dict(tiny(out, cache, sublimation=E_SUB))
    d = run_experiment(scene, progress=False, stationary_reference=True)
    return str(out), d


@pytest.mark.parametrize("sub", ["", "stationary"])
def test_mass_budget_with_sublimation(rotating, sub):
    """M_tot is the SPH mass at the hand-off (the vapour is part of it, counted once); the
    fragments plus the vapour are that mass to round-off."""
    out = os.path.join(rotating[0], sub)
    s, fam, sph = summary(out), family(out), sph_state(out)
    m_sph = sph["mass"].sum()
    vapour = sph["e"] > E_SUB
    assert vapour.sum() >= 1  # the sublimation cut does remove something here
    assert s["handoff"]["vaporised_removed_count"] == vapour.sum()
    assert s["handoff"]["vaporised_removed_mass"] == pytest.approx(sph["mass"][vapour].sum(), rel=1e-14)
    assert s["total_mass"] == pytest.approx(m_sph, rel=1e-14)  # was m_sph + vapour: counted twice
    assert fam["mass"].sum() + sph["mass"][vapour].sum() == pytest.approx(m_sph, rel=1e-13)
    assert s["largest"]["mass_fraction"] == pytest.approx(fam["mass"][0] / m_sph, rel=1e-14)
    assert s["reaccumulation"]["mass_budget_error"] == pytest.approx(0.0, abs=1e-13)


@pytest.mark.parametrize("sub", ["", "stationary"])
def test_angular_momentum_budget(rotating, sub):
    """L about the origin: SPH state at the hand-off -> spheres + vapour (round-off) -> N-body
    end, left + escaped (Barnes-Hut gravity is not pairwise symmetric: 1e-5 of sum |m r x v|;
    measured 3e-7) -> fragments of family.h5, orbital + spin (round-off)."""
    out = os.path.join(rotating[0], sub)
    sph = sph_state(out)
    L_sph = orbital_l(sph["mass"], sph["x"], sph["v"])
    scale = np.linalg.norm(np.abs(sph["mass"][:, None] * np.cross(sph["x"], sph["v"])).sum(0))
    with h5py.File(os.path.join(out, "reaccumulated.h5"), "r") as f:
        L_ho, L_vap = f["handoff"].attrs["angular_momentum"], f["removed"].attrs["angular_momentum"]
        L_end = sphere_l(f["spheres"]) + sphere_l(f["escaped"])
        assert len(f["escaped/m"]) > 0  # escapers are in the budget
    fam = family(out)
    L_frag = orbital_l(fam["mass"], fam["position"], fam["velocity"]) + fam["angular_momentum"].sum(0)
    assert np.linalg.norm(L_vap) > 0
    np.testing.assert_allclose(L_ho + L_vap, L_sph, rtol=0, atol=1e-14 * scale)
    np.testing.assert_allclose(L_end, L_ho, rtol=0, atol=1e-5 * scale)
    np.testing.assert_allclose(L_frag, L_end, rtol=0, atol=1e-14 * scale)


@pytest.mark.parametrize("sub", ["", "stationary"])
def test_family_h5_equals_summary(rotating, sub):
    out = os.path.join(rotating[0], sub)
    s, fam = summary(out), family(out)
    assert s["n_fragments"] == len(fam["mass"])
    assert np.all(np.diff(fam["mass"]) <= 0)
    assert s["largest"]["mass"] == fam["mass"][0]
    assert s["largest"]["diameter"] == fam["diameter"][0]
    # the paper's ejected mass: all fragments but the largest remnant
    assert s["ejected"]["ejected_mass"] == pytest.approx(fam["mass"][1:].sum(), rel=1e-14)
    assert s["ejected"]["n_ejected"] == len(fam["mass"]) - 1
    assert s["bound"]["bound_mass"] + s["bound"]["unbound_mass"] == pytest.approx(fam["mass"].sum(), rel=1e-14)
    assert s["bound"]["unbound_mass"] <= s["ejected"]["ejected_mass"] * (1 + 1e-14)
    assert s["momentum_transfer"]["l_remnant"] == pytest.approx(fam["angular_momentum"][0, 2], rel=1e-14)
    np.testing.assert_array_equal(s["sfd"]["diameter"], fam["sfd_diameter"])
    np.testing.assert_array_equal(s["sfd"]["count"], fam["sfd_count"])
    assert fam["summary"] == s


@pytest.mark.parametrize("sub", ["", "stationary"])
def test_the_sfd_fit_starts_at_twice_the_runs_target_particle_size(rotating, sub):
    """d_p from the run's own target particles (fragmentation.h5); the fit (or its reason) is the
    one function's on the family's diameters; the N-body history is in reaccumulated.h5."""
    out = os.path.join(rotating[0], sub)
    s, fam = summary(out), family(out)
    with h5py.File(os.path.join(out, "fragmentation.h5"), "r") as f:
        first = f["snapshots"][sorted(f["snapshots"])[0]]
        n_t = int(np.count_nonzero(first["type"][()] == 1))
    dp = D_T / n_t ** (1 / 3)
    fit = s["sfd"]["fit"]
    assert fit["particle_diameter"] == pytest.approx(dp, rel=1e-12)
    assert fit["d_min"] == pytest.approx(2 * dp, rel=1e-12)
    again = analysis.sfd_fit(fam["diameter"], dp).to_dict()
    units = again.pop("units")  # summary.json: in its one units map (schema 2)
    assert all(s["units"][f"sfd.fit.{k}"] == u for k, u in units.items())
    assert fit == json.loads(json.dumps(again))
    assert fit["n_sizes"] == len(np.unique(fam["diameter"][1:][fam["diameter"][1:] >= 2 * dp]))
    assert (s["sfd"]["slope"] is None) == ("sfd.slope" in s["undefined"])
    with h5py.File(os.path.join(out, "reaccumulated.h5"), "r") as f:
        h = {k: f["history"][k][()] for k in f["history"]}
        assert f.attrs["target_particles"] == n_t
        assert h["n"][-1] == len(f["spheres/m"])
    assert h["t"][-1] == pytest.approx(s["reaccumulation"]["t_end"], rel=1e-12)
    assert np.all(np.diff(h["t"]) > 0)
    assert h["largest_mass"][-1] == pytest.approx(fam["mass"][0], rel=1e-12)  # the largest remnant stays


def test_mu_ej_is_the_ratio_of_the_ejected_masses(rotating):
    out, d = rotating
    m_ej, m_ref = family(out)["mass"][1:].sum(), family(os.path.join(out, "stationary"))["mass"][1:].sum()
    assert m_ref > 0
    s = summary(out)
    assert s["ejected_mass_ratio"]["mu_ej"] == pytest.approx(m_ej / m_ref, rel=1e-13)
    assert s["ejected_mass_ratio"]["ejected_mass_stationary"] == pytest.approx(m_ref, rel=1e-14)
    assert "ejected_mass_ratio" not in s["undefined"] and "ejected_mass_ratio.mu_ej" not in s["undefined"]
    assert d["ejected_mass_ratio"]["mu_ej"] == s["ejected_mass_ratio"]["mu_ej"]


def test_spinning_and_still_target_summaries(rotating):
    """The values that are defined are the scene's own; the ones that are not are null with
    the reason: the still target has no initial period and is its own stationary reference."""
    out = rotating[0]
    l_imp = M_I * SPEED * 0.5 * (D_T + D_I) * math.sin(math.radians(45.0))
    w0 = 2 * math.pi / (3 * 3600.0)
    l_t = 0.4 * RHO * math.pi / 6 * D_T**3 * (D_T / 2) ** 2 * w0
    for sub, l_target, w_init in (("", l_t, w0), ("stationary", 0.0, 0.0)):
        s, fam = summary(os.path.join(out, sub)), family(os.path.join(out, sub))
        mt = s["momentum_transfer"]
        assert mt["l_impactor"] == pytest.approx(l_imp, rel=1e-12)
        assert mt["l_target"] == pytest.approx(l_target, rel=1e-12)
        assert mt["gamma"] == pytest.approx((fam["angular_momentum"][0, 2] - l_target) / l_imp, rel=1e-12)
        sc = s["spin_change"]
        assert sc["omega_initial"] == pytest.approx(w_init, rel=1e-12)
        assert sc["omega_final"] == pytest.approx(fam["spin"][0, 2], rel=1e-14)
        assert "momentum_transfer.gamma" not in s["undefined"]
    still = summary(os.path.join(out, "stationary"))
    assert still["spin_change"]["period_initial"] is None
    assert "does not spin" in still["undefined"]["spin_change.period_initial"]
    assert still["ejected_mass_ratio"] is None and "stationary reference itself" in still["undefined"]["ejected_mass_ratio"]
    assert summary(out)["spin_change"]["period_initial"] == pytest.approx(3 * 3600.0, rel=1e-12)
    assert "spin_change.period_initial" not in summary(out)["undefined"]
    # every null of the summaries (outside the scene) has a reason
    for sub in ("", "stationary"):
        s = summary(os.path.join(out, sub))
        for k in ("largest", "spin_change", "momentum_transfer", "sfd"):
            for kk, v in s[k].items():
                if v is None:
                    assert f"{k}.{kk}" in s["undefined"], (sub, k, kk)


def test_analyse_from_reaccumulated_h5_gives_the_same_summary(rotating, monkeypatch):
    out = rotating[0]
    before = summary(out)
    monkeypatch.setattr(experiment, "run_reaccumulation", _no_simulation)
    monkeypatch.setattr(experiment, "run_fragmentation", _no_simulation)
    d = experiment.analyse(out)
    after = summary(out)
    for s in (before, after, d):
        s.pop("wall_time")
    assert json.loads(json.dumps(d)) == after == before


def _no_simulation(*a, **k):
    raise AssertionError("a simulation ran")


def _write_toml(path, d):
    lines = [f"name = {json.dumps(d['name'])}"]
    for sec, vals in d.items():
        if sec != "name":
            lines.append(f"[{sec}]")
            lines += [f"{k} = {json.dumps(v)}" for k, v in vals.items()]
    path.write_text("\n".join(lines) + "\n")


def test_head_on_still_target_failed_analysis_and_rerun(tmp_path, cache, monkeypatch, capsys):
    """A head-on impact into a still target: the forced failure of the analysis keeps the
    N-body end state; the rerun only analyses; gamma is null with its reason; the CLI reruns
    report, `analyse` redoes the analysis, `--fresh` simulates again."""
    out = tmp_path / "out"
    toml = tmp_path / "headon.toml"
    _write_toml(toml, tiny(out, cache, angle=0.0, period_h=0.0))
    scene = load_scene(toml)

    def boom(*a, **k):
        raise RuntimeError("forced analysis failure")

    with monkeypatch.context() as mp:
        mp.setattr(analysis, "summarize", boom)
        with pytest.raises(RuntimeError, match="forced"):
            run_experiment(scene, progress=False)
    assert (out / "reaccumulated.h5").exists()
    assert not (out / "summary.json").exists() and not (out / "family.h5").exists()
    assert "pyrotsph analyse" in capsys.readouterr().out

    monkeypatch.setattr(experiment, "run_reaccumulation", _no_simulation)
    monkeypatch.setattr(experiment, "run_fragmentation", _no_simulation)
    d = run_experiment(scene, progress=False)
    assert "analysis only" in capsys.readouterr().out
    s, fam, sph = summary(out), family(out), sph_state(out)
    assert s == json.loads(json.dumps(d))
    mt = s["momentum_transfer"]
    assert mt["l_impactor"] == 0.0 and mt["l_target"] == 0.0 and mt["gamma"] is None
    assert "head-on" in s["undefined"]["momentum_transfer.gamma"]
    assert mt["delta_l"] == mt["l_remnant"] == pytest.approx(fam["angular_momentum"][0, 2], rel=1e-14)
    assert s["spin_change"]["omega_initial"] == 0.0 and s["spin_change"]["period_initial"] is None
    assert s["spin_change"]["delta_omega"] == pytest.approx(fam["spin"][0, 2], rel=1e-14)
    assert s["total_mass"] == pytest.approx(sph["mass"].sum(), rel=1e-14)
    assert s["ejected"]["ejected_mass"] == pytest.approx(fam["mass"][1:].sum(), rel=1e-14)
    assert s["handoff"]["vaporised_removed_mass"] == 0.0
    assert s["ejected_mass_ratio"] is None and "ejected_mass_ratio" in s["undefined"]
    # a head-on impact into a still target brings no angular momentum: what the fragments carry
    # is the SPH phase's own drift (it does not conserve L exactly: measured 4e-3 of the
    # m_i v (R_t + R_i) that a grazing impact would bring)
    L_frag = orbital_l(fam["mass"], fam["position"], fam["velocity"]) + fam["angular_momentum"].sum(0)
    assert np.linalg.norm(L_frag) < 1e-2 * M_I * SPEED * 0.5 * (D_T + D_I)

    # pyrotsph run again: the results exist, nothing is recomputed (not even the analysis)
    monkeypatch.setattr(analysis, "fragments", _no_simulation)
    assert cli.main(["run", str(toml), "--no-progress"]) == 0
    assert "results for this scene exist" in capsys.readouterr().out
    assert summary(out) == s
    monkeypatch.undo()
    # pyrotsph analyse OUTDIR: the same numbers again, from reaccumulated.h5
    monkeypatch.setattr(experiment, "run_reaccumulation", _no_simulation)
    monkeypatch.setattr(experiment, "run_fragmentation", _no_simulation)
    assert cli.main(["analyse", str(out)]) == 0
    again = summary(out)
    for x in (again, s):
        x.pop("wall_time")
    assert again == s
    assert cli.main(["analyse", str(tmp_path / "nothing")]) == 2
    assert "reaccumulated.h5: no such file" in capsys.readouterr().err
    # --fresh simulates again
    with pytest.raises(AssertionError, match="a simulation ran"):
        cli.main(["run", str(toml), "--no-progress", "--fresh"])
