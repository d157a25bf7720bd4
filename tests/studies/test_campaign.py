"""Campaigns (pyrotsph.studies.campaign): a 2 x 2 matrix of tiny scenes with their still twins.

Most of the machinery runs with a fake runner that writes a summary.json whose numbers are known
functions of the case, so the table (mu_ej from the still twin, the SFD slope, ...) is checked
exactly; one real tiny end-to-end campaign runs `pyrotsph run` through mpirun and resumes."""
import json
import math
import os
import subprocess
import threading
import time

import numpy as np
import pytest

from pyrotsph.studies import campaign as cp
from pyrotsph import family, physics
from pyrotsph.scene import load_scene
from conftest import REPO


def _base(tmp_path, particles=300):
    return {"name": "tiny", "target": {"diameter": 10e3, "particles": particles, "period_h": 3.0},
            "impactor": {"diameter": 2000.0, "speed": 4000.0, "angle_deg": 45.0, "gap": 0.5},
            "stabilization": {"time": 20.0, "delta": 0.05, "cache_dir": str(tmp_path / "cache")},
            "numerics": {"end_time": 1.5, "theta": 0.7},
            "reaccumulation": {"end_time": 1800.0},
            "output": {"snapshots": 2, "dump": False}}


def _camp(tmp_path, **extra):
    d = {"name": "t", "out": str(tmp_path / "camp"), "base": _base(tmp_path),
         "axes": {"target": {"period_h": [3.0, 6.0]}, "impactor": {"angle_deg": [45.0, -45.0]}}}
    d.update(extra)
    return cp.campaign_from_dict(d)


SLOPE = -2.5
FIT_SLOPE = -1.234


def _fake_summary(case):
    """Ejected mass 1e12 kg (1 + omega/omega_crit) (2 for prograde): mu_ej = 1 + omega/omega_crit."""
    sc = case.scene
    f = sc.target.omega(sc.material.rho0) / physics.critical_omega(sc.material.rho0)
    m_tot = 1e15
    ej = 1e12 * (1 + f) * (2.0 if sc.impactor.angle_deg > 0 else 1.0)
    # N(>=D_k) = k: an exact power law, 50 sizes above the fit's limit 2 d_p (d_p of the scene) ...
    dp = family.particle_diameter(sc.target.diameter, sc.target.particles)
    d = 2 * dp * 50 ** (-1 / SLOPE) * np.arange(1, 201) ** (1 / SLOPE)
    d = np.concatenate([[2 * d[0]], d])  # ... and the largest remnant, which the fit leaves out
    # the SFD fit as the run reports it (a slope the table must take as it is), except for the
    # cases with a negative angle: a summary.json of before, with no fit (the table fits its SFD)
    fit = {"slope": FIT_SLOPE, "slope_error": 0.1, "d_min": 2 * dp, "d_max": d[1], "n_sizes": 50,
           "n_fragments": 50, "particle_diameter": dp, "multiple": 2.0, "min_sizes": 5, "samples": 200,
           "reason": None} if sc.impactor.angle_deg > 0 else None
    return {"total_mass": m_tot, "largest": {"mass": m_tot - ej, "mass_fraction": (m_tot - ej) / m_tot},
            "bound": {"ejected_mass": 123.0},  # the bound-mass definition: must not be used
            "spin_change": {"delta_omega": 1e-5 * sc.impactor.angle_deg},
            "momentum_transfer": {"gamma": 0.5 + f}, "n_fragments": 200,
            "sfd": {"diameter": list(d), **({"fit": fit} if fit else {})}, "wall_time_s": {"total": 1.0}}


class FakeRunner:
    def __init__(self, fail=(), raise_for=()):
        self.calls, self.ranks, self.fail, self.raise_for = [], [], set(fail), set(raise_for)
        self.lock = threading.Lock()

    def __call__(self, case, ranks):
        with self.lock:
            self.calls.append(case.id)
            self.ranks.append(ranks)
        if case.id in self.raise_for:
            raise RuntimeError("runner broke")
        if case.id in self.fail:
            with open(case.log_file, "a") as f:
                f.write("pyrotsph: warning: target.diameter: 1 m is below 10 m\n[pyrotsph] stabilising\n"
                        "pyrotsph: numerics.end_time: deliberately wrong\n")
            return 2
        with open(case.summary_file, "w") as f:
            json.dump(_fake_summary(case), f)
        return 0


def test_cases_ids_and_shared_still_twins(tmp_path):
    c = _camp(tmp_path)
    assert c.axes == ["target.period_h", "impactor.angle_deg"]
    assert [x.role for x in c.cases] == ["case"] * 4 + ["still-twin"] * 2
    ids = [x.id for x in c.cases]
    assert len(set(ids)) == 6 and len({x.dir for x in c.cases}) == 6
    # both periods of one angle share one twin: the same impact into a still target
    by = {(x.values["target.period_h"], x.values["impactor.angle_deg"]): x for x in c.cases[:4]}
    assert by[3.0, 45.0].twin == by[6.0, 45.0].twin != by[3.0, -45.0].twin == by[6.0, -45.0].twin
    twin = next(x for x in c.cases if x.id == by[3.0, 45.0].twin)
    assert twin.still and twin.scene.impactor.angle_deg == 45.0 and twin.twin == twin.id
    # stable: the same file gives the same IDs; a changed physics field gives new ones
    assert [x.id for x in _camp(tmp_path).cases] == ids
    b = _base(tmp_path)
    b["numerics"]["theta"] = 0.8
    assert not set(ids) & {x.id for x in _camp(tmp_path, base=b).cases}
    # "still" in the axes is the twin itself: no extra case
    c2 = _camp(tmp_path, axes={"target": {"period_h": [3.0, "still"]}, "impactor": {"angle_deg": [45.0]}})
    assert len(c2.cases) == 2 and c2.cases[0].twin == c2.cases[1].id
    # the case file reads back to the same physics
    s = c.cases[0]
    os.makedirs(s.dir)
    with open(s.scene_file, "w") as f:
        f.write(cp.scene_toml(s.scene))
    assert cp.physics_key(load_scene(s.scene_file)) == cp.physics_key(s.scene)


def test_zip_and_bad_files(tmp_path):
    c = _camp(tmp_path, axes={"impactor": {"angle_deg": [15.0, 75.0]}},
              zip=[{"target": {"spin_fraction": [0.5, "still"]}, "impactor": {"speed": [4000.0, 3000.0]}}],
              still_twins=False)
    got = [(x.scene.impactor.angle_deg, x.scene.target.spin_fraction, x.scene.target.period_h,
            x.scene.impactor.speed) for x in c.cases]
    assert got == [(15.0, 0.5, None, 4000.0), (15.0, None, 0.0, 3000.0),
                   (75.0, 0.5, None, 4000.0), (75.0, None, 0.0, 3000.0)]
    q = _camp(tmp_path, axes={"impactor": {"q_ratio": [0.1]}}).cases[0].scene.impactor
    assert q.diameter is None and q.q_ratio == 0.1  # the exclusive field was cleared
    for extra, words in (({"axes": {"impactor": {"angle": [1]}}}, "axes.impactor.angle: unknown key"),
                         ({"axes": {"impactor": {"angle_deg": ["still"]}}}, '"still" is a value'),
                         ({"axes": {"impactor": {"angle_deg": [95.0]}}}, "impactor.angle_deg: must be <="),
                         ({"zip": [{"impactor": {"angle_deg": [1, 2], "speed": [1e3]}}]}, "equally long"),
                         ({"rank": 2}, "rank: unknown key"), ({"ranks": 0}, "ranks:")):
        with pytest.raises(cp.CampaignError, match=words):
            _camp(tmp_path, **extra)


def test_run_skip_fail_resume_and_table(tmp_path):
    c = _camp(tmp_path)
    bad = c.cases[1].id
    r = FakeRunner(fail={bad}, raise_for={c.cases[3].id})
    counts = cp.run_campaign(c, runner=r, jobs=2, ranks=1, cores=2, log=lambda s: None)
    assert counts == {"done": 4, "failed": 2}
    assert sorted(r.calls) == sorted(x.id for x in c.cases)  # every case once, each twin once
    st = cp.read_status(c.cases[1])
    assert st["state"] == "failed" and st["error"] == "pyrotsph: numerics.end_time: deliberately wrong"
    assert st["returncode"] == 2
    assert cp.read_status(c.cases[3])["error"] == "RuntimeError: runner broke"

    rows, sfds = cp.aggregate(c)
    assert len(rows) == len(c.cases)
    assert list(rows[0]) == list(cp.COLUMNS) + ["axis:target.period_h", "axis:impactor.angle_deg"]
    wc = physics.critical_omega(2700.0)
    for row, case in zip(rows, c.cases):
        assert row["id"] == case.id and row["still_id"] == case.twin
        f = case.scene.target.omega(2700.0) / wc
        assert row["spin_fraction"] == pytest.approx(f, rel=1e-12)
        p = case.scene.target.period_h
        assert row["period_over_pcrit"] == (pytest.approx(p * 3600 * wc / (2 * math.pi), rel=1e-12) if p else math.inf)
        if row["status"] != "done":
            assert math.isnan(row["lr_mass_fraction"]) and math.isnan(row["mu_ej"])
            continue
        ej = 1e12 * (1 + f) * (2.0 if row["angle_deg"] > 0 else 1.0)
        assert row["ejected_mass_kg"] == pytest.approx(ej, rel=1e-9)  # M_tot - M_lr, not bound mass
        assert row["mu_ej"] == pytest.approx(1 + f, rel=1e-9)
        assert row["gamma"] == pytest.approx(0.5 + f, rel=1e-12)
        if row["angle_deg"] > 0:  # the summary's fit, as the run wrote it
            assert row["sfd_slope"] == FIT_SLOPE and row["sfd_slope_error"] == 0.1 and row["sfd_fit_sizes"] == 50
        else:  # no fit in the summary: the same fit (pyrotsph.family.sfd_fit) of its SFD
            assert row["sfd_slope"] == pytest.approx(SLOPE, rel=1e-9) and row["sfd_fit_sizes"] == 50
            assert 0 < row["sfd_slope_error"] < 1
        assert row["wall_time_s"] > 0
    # the files hold the same table
    back, bsfd = cp.read_table(c.h5_file)
    assert [b["id"] for b in back] == [x["id"] for x in rows]
    assert np.allclose([b["mu_ej"] for b in back], [x["mu_ej"] for x in rows], equal_nan=True)
    assert len(bsfd) == 4
    with open(c.csv_file) as f:
        assert len(f.read().strip().splitlines()) == 1 + len(c.cases)

    # second run: finished cases are skipped, the failed ones are tried again
    r2 = FakeRunner()
    assert cp.run_campaign(c, runner=r2, log=lambda s: None, cores=1) == {"done": 6}
    assert sorted(r2.calls) == sorted([bad, c.cases[3].id])
    assert cp.read_status(c.cases[1])["attempts"] == 2

    # an interrupted case (its process died mid-run): run again, its checkpoints kept
    k = c.cases[0]
    os.remove(k.summary_file)
    with open(os.path.join(k.dir, "checkpoint.h5"), "w") as f:
        f.write("partial")
    dead = subprocess.Popen(["true"])
    dead.wait()
    st = cp.read_status(k)
    st.update(state="running", pid=dead.pid)
    with open(k.status_file, "w") as f:
        json.dump(st, f)
    assert cp.case_state(k) == "interrupted"
    seen = []
    r3 = FakeRunner()
    cp.run_campaign(c, runner=lambda case, n: (seen.append(os.path.exists(os.path.join(case.dir, "checkpoint.h5"))),
                                               r3(case, n))[1], log=lambda s: None, cores=1)
    assert r3.calls == [k.id] and seen == [True]
    st = cp.read_status(k)
    assert st["state"] == "done" and st["resumed"] and st["attempts"] == 2
    # a live run of this machine is left alone
    st.update(state="running", pid=os.getpid())
    os.remove(k.summary_file)
    with open(k.status_file, "w") as f:
        json.dump(st, f)
    assert cp.case_state(k) == "running"
    r4 = FakeRunner()
    assert cp.run_campaign(c, runner=r4, log=lambda s: None, cores=1)["running"] == 1 and r4.calls == []


def test_summary_fields_defensive():
    f = cp.summary_fields({"largest": {"mass": 2.0, "mass_fraction": None}, "total_mass": 5.0,
                           "momentum_transfer": None, "sfd": None})
    assert math.isnan(f["lr_mass_fraction"]) and math.isnan(f["gamma"]) and math.isnan(f["delta_omega_rad_s"])
    assert f["ejected_mass_kg"] == 3.0 and len(f["sfd_diameter_m"]) == 0
    assert cp.summary_fields({"ejected_mass": 7.0, "total_mass": 5.0})["ejected_mass_kg"] == 7.0
    assert math.isnan(cp.summary_fields({})["ejected_mass_kg"])


def test_one_stabilisation_per_target_at_a_time(tmp_path):
    c = _camp(tmp_path)
    running, clashes, lock = [], [], threading.Lock()
    inner = FakeRunner()

    def runner(case, n):
        k = cp._stab_key(case)
        with lock:
            clashes.extend(k for k2 in running if k2 == k)
            running.append(k)
        time.sleep(0.05)
        os.makedirs(os.path.dirname(k), exist_ok=True)
        open(k, "w").close()  # this case filled the cache
        with lock:
            running.remove(k)
        return inner(case, n)

    cp.run_campaign(c, runner=runner, jobs=2, cores=4, log=lambda s: None)
    assert clashes == [] and len(inner.calls) == 6
    assert inner.ranks == [2] * 6  # each job its share of the cores


def test_cli_list_case_and_core_check(tmp_path, monkeypatch, capsys):
    path = tmp_path / "c.toml"
    base = tmp_path / "base.toml"
    c = _camp(tmp_path)
    base.write_text(cp.scene_toml(load_scene_from(tmp_path)))
    path.write_text(f'name = "t"\nout = "{tmp_path / "camp"}"\nbase = "base.toml"\n'
                    '[axes]\ntarget.period_h = [3.0, 6.0]\nimpactor.angle_deg = [45.0, -45.0]\n')
    from pyrotsph.cli import main

    assert main(["campaign", str(path), "--list"]) == 0
    out = capsys.readouterr().out.strip().splitlines()
    assert len(out) == 2 + 6 and "--array=0-5" in out[0]
    assert [ln.split()[3] for ln in out[2:]] == [x.id for x in c.cases]  # same IDs as the inline base
    r = FakeRunner()
    monkeypatch.setattr(cp, "mpirun_runner", lambda case, ranks, launcher: r(case, ranks))
    assert main(["campaign", str(path), "--case", "2"]) == 0
    assert r.calls == [c.cases[2].id]
    assert not os.path.exists(c.csv_file)  # one task of an array leaves the table to --aggregate
    assert main(["campaign", str(path), "--jobs", "2", "--ranks", "2", "--cores", "3"]) == 2
    assert "2 jobs x 2 ranks = 4 exceeds the 3 available cores" in capsys.readouterr().err
    assert main(["campaign", str(path), "--case", "6"]) == 2
    assert main(["campaign", str(path)]) == 0 and len(r.calls) == 6 and os.path.exists(c.csv_file)


def load_scene_from(tmp_path):
    from pyrotsph.scene import scene_from_dict

    return scene_from_dict(_base(tmp_path))


def test_end_to_end_tiny_campaign(tmp_path):
    """A real case and its still twin through `mpirun -np 1 pyrotsph run`, a real resume, the plots."""
    from pyrotsph.cli import main

    path = tmp_path / "c.toml"
    base = _base(tmp_path)
    path.write_text(f'name = "e2e"\nout = "{tmp_path / "camp"}"\nranks = 1\n[axes]\ntarget.period_h = [3.0]\n'
                    + "".join(f"[base.{sec}]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in tab.items())
                              for sec, tab in base.items() if isinstance(tab, dict)))
    assert main(["campaign", str(path)]) == 0
    c = cp.load_campaign(path)
    assert [cp.case_state(x) for x in c.cases] == ["done", "done"]
    rows, _ = cp.read_table(c.h5_file)
    s = [json.load(open(x.summary_file)) for x in c.cases]
    ej = [d["total_mass"] - d["largest"]["mass"] for d in s]
    assert rows[0]["mu_ej"] == pytest.approx(ej[0] / ej[1], rel=1e-12) and rows[1]["mu_ej"] == 1.0
    assert rows[0]["lr_mass_fraction"] == s[0]["largest"]["mass_fraction"]
    assert rows[0]["gamma"] == s[0]["momentum_transfer"]["gamma"]
    assert rows[0]["delta_omega_rad_s"] == s[0]["spin_change"]["delta_omega"]
    # interrupted after the fragmentation phase (no N-body end state, no summary): the rerun
    # takes the SPH phase from its checkpoint instead of computing it again
    k = c.cases[0]
    os.remove(k.summary_file)
    os.remove(os.path.join(os.path.dirname(k.summary_file), "reaccumulated.h5"))
    st = cp.read_status(k)
    st.update(state="running", pid=2**22 + 12345)
    with open(k.status_file, "w") as f:
        json.dump(st, f)
    assert main(["campaign", str(path)]) == 0
    log = open(k.log_file).read()
    last = log.split("===")[-1]  # the finished SPH phase is taken from its checkpoint, not rerun
    assert "the fragmentation phase of this scene is finished" in last or "resuming from the checkpoint" in last
    assert cp.read_status(k)["attempts"] == 2 and cp.case_state(k) == "done"
    assert main(["campaign", str(path), "--plots"]) == 0
    for name in ("sfd", "mu_ej", "spin_change", "gamma", "angle_average"):
        assert os.path.getsize(os.path.join(c.out, "plots", f"{name}_D10km.png")) > 1000


def test_the_shipped_10km_matrix_loads_with_its_documented_cases():
    """inputs/campaign_10km.toml (docs/campaigns.md): 7 spins x 6 angles x 2 energies = 84 cases, the
    still row being the twins (no extra twin cases), every impactor resolved (>= 100 particles)."""
    from pyrotsph.studies.campaign import load_campaign

    camp = load_campaign(os.path.join(REPO, "inputs", "campaign_10km.toml"))
    assert len(camp.cases) == 84
    assert sum(c.role == "case" for c in camp.cases) == 84
    assert {c.scene.target.particles for c in camp.cases} == {4000}
    assert {c.scene.impactor.min_particles for c in camp.cases} == {100}
    still = [c for c in camp.cases if c.values["target.spin_fraction"] == "still"]
    assert len(still) == 12 and all(c.scene.target.period_h == 0.0 for c in still)
    assert {c.twin for c in camp.cases} == {c.id for c in still}  # every case's twin is a still case


def test_the_error_line_is_not_a_warning(tmp_path):
    """A case's error is its failure, not a pre-flight warning printed when it started."""
    from pyrotsph.studies.campaign.running import _error_line

    log = tmp_path / "run.log"
    log.write_text("pyrotsph: warning: material.rho0: 50 kg/m^3 is outside 100-20000 kg/m^3\n"
                   "[pyrotsph] stabilising\nTraceback (most recent call last):\n  File \"x\", line 1\n"
                   "RuntimeError: boom\n")
    assert _error_line(str(log), 1) == "RuntimeError: boom"
