"""The scene pipeline: stabilisation (cached), rotating targets, frames, the fragmentation phase
and its outputs (HDF5, LAMMPS dumps), on 1 and 2 ranks."""
import json
import math
import os

import h5py
import numpy as np
import pytest

from conftest import REPO, mpirun
from pyrotsph import physics
from pyrotsph.engine.sph_output import read_diagnostics, read_snapshot
from pyrotsph.phases import SPHRun, run_fragmentation, stabilized_target
from pyrotsph.scene import scene_from_dict

HERE = os.path.join(REPO, "tests", "scripts")  # the helper scripts run under mpirun


def small_scene(tmp, **over):
    d = {"name": "small", "target": {"diameter": 10e3, "particles": 400, "period_h": 3.0},
         "impactor": {"diameter": 1500.0, "speed": 3000.0, "angle_deg": 45.0, "gap": 1.0},
         "stabilization": {"time": 40.0, "delta": 0.05, "cache_dir": str(tmp / "cache")},
         # pc + standard energy: a target spinning alone for a rotation needs them (docs/output.md);
         # the numerics these tests were measured with (before the library's defaults became the
         # default experiment's, scene.DEFAULT_NUMERICS)
         "numerics": {"end_time": 1.0, "theta": 0.7, "scheme": "pc", "energy": "standard", "cd": 0.2,
                      "gravity_reuse": 0.0},
         "output": {"dir": str(tmp / "out"), "snapshots": 2}}
    for k, v in over.items():
        d.setdefault(k, {}).update(v)
    return scene_from_dict(d)


ROT_N = 250  # particles of the rotating-target tests (one rotation is ~8e4 steps)


def spin_one_rotation(scene, p, workdir):
    """Run a target alone, undamped, fracture on, for one rotation; return start and end states."""
    from dataclasses import replace

    sc = replace(scene, impactor=None)
    run = SPHRun(sc, p, phase="fragmentation", workdir=str(workdir), box_half=3 * 0.5 * sc.target.diameter)
    run.advance(0)
    s0 = run.state()
    period = 2 * math.pi / np.linalg.norm(sc.omega)
    while run.time < period * (1 - 1e-12):
        run.advance(2000, until=period)
    s1 = run.state()
    run.close()
    return s0, s1, period


def rotation_checks(s0, s1, omega):
    m = s0["mass"]
    L0 = (m[:, None] * np.cross(s0["x"], s0["v"])).sum(0)
    L1 = (m[:, None] * np.cross(s1["x"], s1["v"])).sum(0)
    com = lambda s: (m[:, None] * s["x"]).sum(0) / m.sum()
    rad = lambda s: np.sqrt((m * ((s["x"] - com(s)) ** 2).sum(1)).sum() / m.sum())
    w = np.array([0, 0, omega])
    vcm = (m[:, None] * s1["v"]).sum(0) / m.sum()
    vrot = vcm + np.cross(w, s1["x"] - com(s1))  # the rigid rotation at the scene's spin rate
    dev = np.sqrt((m * ((s1["v"] - vrot) ** 2).sum(1)).sum() / m.sum())
    v_eq = omega * np.sqrt(((s1["x"][:, :2] - com(s1)[:2]) ** 2).sum(1)).max()
    return {"dL": np.linalg.norm(L1 - L0) / np.linalg.norm(L0), "dR": abs(rad(s1) / rad(s0) - 1),
            "dev": dev / v_eq, "vcm": np.linalg.norm(vcm) / v_eq, "Dmax": float(s1["D"].max())}


@pytest.fixture(scope="module")
def stabilized(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("stab")
    scene = small_scene(tmp)
    p, info = stabilized_target(scene, workdir=str(tmp / "out"), progress=False)
    return tmp, scene, p, info


def test_cache_is_used_and_invalidated(stabilized):
    tmp, scene, p, info = stabilized
    assert info["cached"] is False and os.path.exists(info["path"])
    p2, info2 = stabilized_target(scene, workdir=str(tmp / "out"), progress=False)
    assert info2["cached"] is True and info2["path"] == info["path"]
    assert np.array_equal(p2.x, p.x)
    # a changed input that affects the target: a new stabilisation
    changed = small_scene(tmp, material={"yield": 2e9})
    from pyrotsph.phases import _cache_path

    assert _cache_path(changed) != info["path"]
    # an input that does not (the impactor) keeps the cache
    other = small_scene(tmp, impactor={"speed": 4000.0})
    assert _cache_path(other) == info["path"]


def test_stabilized_target_rotates_rigidly_for_one_rotation(stabilized):
    """P = 3 h, D = 10 km: one rotation undamped with fracture on: radius within 1%, no damage,
    |L| within 1e-3, rigid rotation (rms deviation < 1% of the equatorial speed)."""
    tmp, _, _, _ = stabilized
    scene = small_scene(tmp, target={"particles": ROT_N})
    p, _ = stabilized_target(scene, workdir=str(tmp / "out"), progress=False)
    s0, s1, period = spin_one_rotation(scene, p, tmp / "spin")
    r = rotation_checks(s0, s1, np.linalg.norm(scene.omega))
    print("P = 3 h:", r)
    assert r["Dmax"] == 0.0
    assert r["dR"] < 0.01
    assert r["dL"] < 1e-3
    assert r["dev"] < 0.01


def test_supercritical_target_held_by_strength_survives(tmp_path):
    """P = 2.0 h is just beyond the critical period 2.009 h: strength holds it, no fracture."""
    assert 2.0 * 3600 < physics.critical_period(2700.0)
    scene = small_scene(tmp_path, target={"period_h": 2.0, "particles": ROT_N})
    p, _ = stabilized_target(scene, workdir=str(tmp_path / "out"), progress=False)
    s0, s1, _ = spin_one_rotation(scene, p, tmp_path / "spin")
    r = rotation_checks(s0, s1, np.linalg.norm(scene.omega))
    print("P = 2 h:", r)
    assert r["Dmax"] == 0.0
    assert r["dR"] < 0.01


def test_fragmentation_outputs(stabilized):
    tmp, scene, p, info = stabilized
    res = run_fragmentation(scene, progress=False, resume=False)
    with h5py.File(res.results_file, "r") as f:
        assert json.loads(f.attrs["scene"])["name"] == "small"
        assert f.attrs["frame"] == "inertial"
        for k in ("time", "dt", "kinetic_energy", "internal_energy", "potential_energy", "momentum",
                  "angular_momentum", "damaged_mass", "fully_damaged_mass"):
            assert k in f["diagnostics"], k
        assert sorted(f["snapshots"]) == ["0000", "0001", "0002"]
        assert f["snapshots/0002"].attrs["time"] == pytest.approx(1.0, rel=1e-9)
    d = read_diagnostics(res.results_file)
    assert d["time"][-1] == pytest.approx(1.0, rel=1e-9)
    assert d["damaged_mass"][-1] > 0.0  # the impact damaged the target
    # momentum: SPH forces are pairwise; gravity tree and frame-free: conserved closely
    p0, p1 = d["momentum"][0], d["momentum"][-1]
    m_imp = read_snapshot(res.results_file, 0)["mass"][read_snapshot(res.results_file, 0)["type"] == 2].sum()
    assert np.linalg.norm(p1 - p0) < 1e-3 * m_imp * 3000.0
    # the dump opens in MDAnalysis with the atoms and per-atom fields
    import MDAnalysis as mda

    dump = os.path.join(scene.output.dir, "fragment_0002.dump")
    u = mda.Universe(dump, format="LAMMPSDUMP", lammps_coordinate_convention="unscaled")
    snap = read_snapshot(res.results_file, 2)
    assert len(u.atoms) == len(snap["id"])
    order = np.argsort(u.atoms.ids)
    with open(dump) as fh:
        lines = fh.read().splitlines()
    header = [l for l in lines if l.startswith("ITEM: ATOMS")][0].split()
    k = lines.index([l for l in lines if l.startswith("ITEM: BOX BOUNDS")][0])
    lo = np.array([float(lines[k + 1 + a].split()[0]) for a in range(3)])
    # MDAnalysis puts the box origin at 0 (float32 positions)
    np.testing.assert_allclose(u.atoms.positions[order] + lo, snap["x"][np.argsort(snap["id"])], rtol=0, atol=5e-3 * 1e3)
    for col in ("d_rho", "d_e", "d_D", "d_p", "radius", "mass"):
        assert col in header


def test_checkpoint_resume_continues_from_a_real_checkpoint(stabilized, tmp_path, monkeypatch):
    """A run stopped (as by a kill) right after its 3rd mid-run checkpoint, then resumed: the
    diagnostics' step/time series continues (the rows up to the checkpoint are the interrupted
    run's own, wall time included; one t = 0 row), the flaws are the checkpoint's (they were
    perturbed there by 1e-9, so a redraw would show) and the end state is the uninterrupted
    run's to 1e-6 R (the flaw perturbation; without it a 1-rank resume is bit-identical,
    test_reliability)."""
    from dataclasses import replace

    from test_reliability import Killed, interrupt_after, reseal

    tmp, scene, p, info = stabilized
    sc = {d: replace(scene, output=replace(scene.output, dir=str(tmp_path / d), dump=False, checkpoint_every=1e-3))
          for d in "ab"}
    # 10-step chunks, a restart point (and a checkpoint) at every second one, in both runs:
    # enough mid-run checkpoints in this short phase with the resolved impactor
    monkeypatch.setattr("pyrotsph.phases.fragment.CHUNK_STEPS", 10)
    monkeypatch.setattr("pyrotsph.phases.fragment.RESTART_STEPS", 20)
    full = run_fragmentation(sc["a"], progress=False, resume=False)
    with monkeypatch.context() as mp:
        interrupt_after(mp, 3)
        with pytest.raises(Killed):
            run_fragmentation(sc["b"], progress=False, resume=False)
    results = os.path.join(sc["b"].output.dir, "fragmentation.h5")
    d_int = read_diagnostics(results)
    with h5py.File(tmp_path / "b" / "checkpoint.h5", "a") as f:
        t_ck, step_ck = float(f.attrs["time"]), int(f.attrs["step"])
        for k in ("eps_min", "eps_max"):
            f["state"][k][...] = f["state"][k][()] * (1 + 2.0**-30)
        eps = {k: f["state"][k][()] for k in ("id", "eps_min", "eps_max")}
        reseal(f)
    assert 0 < t_ck < scene.numerics.end_time and step_ck > 0
    resumed = run_fragmentation(sc["b"], progress=False, resume=True)
    d = read_diagnostics(results)
    n = int(np.sum(d_int["time"] <= t_ck))
    assert d_int["time"][n - 1] == t_ck and d_int["step"][n - 1] == step_ck
    for k in d:  # the rows up to the checkpoint were not redone
        assert np.array_equal(d[k][:n], d_int[k][:n]), k
    assert np.sum(d["time"] == 0.0) == 1
    assert np.all(np.diff(d["time"]) > 0) and np.all(np.diff(d["step"]) > 0)
    assert d["time"][n] > t_ck and d["step"][n] > step_ck
    d_full = read_diagnostics(full.results_file)  # the same series as the uninterrupted run's
    assert np.array_equal(d["step"], d_full["step"])
    np.testing.assert_allclose(d["time"], d_full["time"], rtol=1e-6)
    assert d["time"][-1] == pytest.approx(scene.numerics.end_time, rel=1e-12)
    a, b = full.final_state, resumed.final_state
    oa, ob = np.argsort(a["id"]), np.argsort(b["id"])
    assert np.array_equal(a["id"][oa], b["id"][ob])
    assert np.array_equal(b["id"], eps["id"])
    for k in ("eps_min", "eps_max"):  # restored, not redrawn
        assert np.array_equal(b[k], eps[k]), k
        assert not np.array_equal(a[k][oa], b[k][ob]), k
    rel = np.abs(a["x"][oa] - b["x"][ob]).max() / 5e3
    assert rel < 1e-6, rel


def test_inertial_and_corotating_frames_agree(stabilized, tmp_path):
    """The same impact in the inertial and in the co-rotating frame: same damaged mass and
    ejecta speeds (inertial) within a stated tolerance."""
    tmp, scene, p, info = stabilized
    from dataclasses import replace

    out = {}
    for frame in ("inertial", "corotating"):
        sc = replace(scene, target=replace(scene.target, frame=frame),
                     stabilization=replace(scene.stabilization, enabled=False),
                     output=replace(scene.output, dir=str(tmp_path / frame), dump=False))
        r = run_fragmentation(sc, progress=False, resume=False)
        d = read_diagnostics(r.results_file)
        s = r.final_state
        out[frame] = (d["damaged_mass"][-1], np.sort(np.linalg.norm(s["v"], axis=1))[-20:].mean(),
                      d["kinetic_energy"][-1])
    print(out)
    dm_i, v_i, ke_i = out["inertial"]
    dm_c, v_c, ke_c = out["corotating"]
    assert dm_i > 0
    assert abs(dm_c / dm_i - 1) < 0.05
    assert abs(v_c / v_i - 1) < 0.02
    assert abs(ke_c / ke_i - 1) < 0.02


@pytest.mark.mpi
def test_one_and_two_ranks_give_the_same_diagnostics(stabilized, tmp_path):
    tmp, scene, p, info = stabilized
    script = os.path.join(HERE, "mpi_phase_run.py")
    for n in (1, 2):
        mpirun(script, scene.stabilization.cache_dir, tmp_path / f"np{n}", np_=n)
    a = read_diagnostics(tmp_path / "np1" / "fragmentation.h5")
    b = read_diagnostics(tmp_path / "np2" / "fragmentation.h5")
    assert len(a["time"]) == len(b["time"])
    for k in ("time", "kinetic_energy", "internal_energy", "damaged_mass"):
        np.testing.assert_allclose(a[k], b[k], rtol=1e-6, atol=1e-12 * np.abs(a[k]).max(), err_msg=k)


def test_size_collections_cover_every_h_the_run_allows():
    from pyrotsph.engine import commands

    h = np.r_[np.full(990, 380.0), np.linspace(400.0, 600.0, 10)]
    b = commands.size_collections(h)
    assert b[-1] >= 2 * commands.HGROW * 600.0          # the integrator caps h at hgrow * max h
    assert b[0] >= 2 * np.quantile(h, 0.99)              # the bulk in the first collection
    assert all(x < y for x, y in zip(b, b[1:])) and len(b) <= 6
    assert commands.size_collections(np.full(10, 1.0), hgrow=2.0) == pytest.approx([2.2, 3.3, 4.0], rel=1e-8)
    assert commands.size_collections(np.full(10, 1.0), hgrow=1.15) == pytest.approx([2.2, 2.3], rel=1e-8)


def test_pair_lists_change_only_the_order_of_sums(stabilized, tmp_path, monkeypatch):
    """The pair style's own list (pair_list.h), LAMMPS's `neighbor multi` size list and its one
    bin grid hold the same pairs: the impact agrees to round-off."""
    from dataclasses import replace

    from pyrotsph.engine import commands

    tmp, scene, p, info = stabilized
    finals = {}
    for mode in ("own", "multi", "bin"):
        if mode != "own":
            monkeypatch.setattr(commands, "PAIR_LIST", "lammps")
        if mode == "bin":
            monkeypatch.setattr(commands, "size_collections", lambda h, **kw: None)
        sc = replace(scene, output=replace(scene.output, dir=str(tmp_path / mode)))
        res = run_fragmentation(sc, progress=False, resume=False)
        with open(os.path.join(sc.output.dir, "fragmentation.log")) as fh:
            log = fh.read()
        if mode == "own":
            assert " list own " in log and "half/size/" not in log    # LAMMPS builds no list
        else:
            assert f"half/size/{mode}/atomonly/newtoff" in log
        finals[mode] = read_snapshot(res.results_file, 2)
    a = finals["own"]
    ia = np.argsort(a["id"])
    scale = np.abs(a["v"]).max()
    for mode in ("multi", "bin"):
        b = finals[mode]
        ib = np.argsort(b["id"])
        dv = np.abs(a["v"][ia] - b["v"][ib]).max() / scale
        dx = np.abs(a["x"][ia] - b["x"][ib]).max() / scene.target.diameter
        print(f"own against {mode}: speeds {dv:.2e} of the largest, positions {dx:.2e} D")
        # measured (1 s of impact, summation order only): multi against bin 4.6e-15 and 2.7e-16;
        # 100x that
        assert dv < 5e-13
        assert dx < 3e-14
