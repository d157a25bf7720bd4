"""Reruns and resumes that always work (issue 9 item 1): a resume from a state whose ejecta left
the initial box, a finished scene that is not run again, unreadable checkpoints and caches moved
aside with a message naming them, and kill -9 of 2-rank runs in each SPH phase (tests/scripts/kill_resume.py).
"""
import os
import sys

import h5py
import numpy as np
import pytest

from pyrotsph.phases.fragment import run_fragmentation
from pyrotsph.engine.sph_output import read_diagnostics
from pyrotsph.scene import scene_from_dict
from pyrotsph.phases.stabilize import _cache_path, stabilized_target
from conftest import REPO

HERE = os.path.join(REPO, "tests", "scripts")  # the helper scripts run under mpirun
R = 5e3  # target radius [m]


class Killed(Exception):
    """Stands for a kill right after a checkpoint was written."""


def interrupt_after(monkeypatch, n, module="pyrotsph.phases.fragment"):
    """The phase in `module` stops (as if killed) right after its n-th mid-run checkpoint."""
    import importlib

    mod = importlib.import_module(module)
    orig = mod.save_checkpoint
    count = [0]

    def save(*a, **k):
        orig(*a, **k)
        if not k.get("finished"):
            count[0] += 1
            if count[0] >= n:
                raise Killed

    monkeypatch.setattr(mod, "save_checkpoint", save)


@pytest.fixture(autouse=True)
def short_chunks(monkeypatch):
    """10-step chunks in the fragmentation phase, a restart point (and a checkpoint) at every
    second one: enough mid-run checkpoints within the short fast scene now that its impactor is
    resolved (100 particles take fewer, longer steps than the single particle did), and chunks
    that go on in the same LAMMPS instance between them. Both runs of a comparison use them."""
    monkeypatch.setattr("pyrotsph.phases.fragment.CHUNK_STEPS", 10)
    monkeypatch.setattr("pyrotsph.phases.fragment.RESTART_STEPS", 20)


def reseal(f):
    """After editing a checkpoint by hand: its checksum anew (else it is refused as damaged)."""
    from pyrotsph.engine.checkpoint import _digest

    esc = [{k: g[k][()] for k in g} for _, g in sorted(f.get("escaped", {}).items())]
    f.attrs["sha256"] = _digest({k: f["state"][k][()] for k in f["state"]}, esc)


def fast_scene(tmp, **over):
    """400 target particles, a fast impactor (resolved: 100 particles), no stabilisation; a checkpoint
    after every chunk."""
    d = {"name": "fast", "target": {"diameter": 2 * R, "particles": 400, "period_h": 3.0},
         "impactor": {"diameter": 2500.0, "speed": 8000.0, "angle_deg": 30.0, "gap": 1.0},
         "stabilization": {"enabled": False, "cache_dir": str(tmp / "cache")},
         # the numerics these tests were measured with (the library's defaults before they became
         # the default experiment's, scene.DEFAULT_NUMERICS): their steps give the chunks and
         # checkpoints the interruptions count on
         "numerics": {"end_time": 0.35, "theta": 0.7, "scheme": "pc", "energy": "standard", "cd": 0.2,
                      "gravity_reuse": 0.0},
         "output": {"dir": str(tmp / "out"), "snapshots": 2, "dump": False, "checkpoint_every": 1e-3}}
    for k, v in over.items():
        d.setdefault(k, {}).update(v)
    return scene_from_dict(d)


@pytest.fixture(scope="module")
def far_resume(tmp_path_factory):
    """A run interrupted after its 2nd checkpoint; the checkpoint then holds a particle at 5 R
    (outside the initial 3 R box: the crash of issue 9) and one at 7 R (beyond the 6 R removal
    radius); the resumed run."""
    tmp = tmp_path_factory.mktemp("far")
    scene = fast_scene(tmp)
    chunks = pytest.MonkeyPatch()  # a restart point (and a checkpoint) at every chunk's end
    chunks.setattr("pyrotsph.phases.fragment.RESTART_STEPS", 1)
    mp = pytest.MonkeyPatch()
    interrupt_after(mp, 2)
    with pytest.raises(Killed):
        run_fragmentation(scene, progress=False, resume=False)
    mp.undo()
    ck = os.path.join(scene.output.dir, "checkpoint.h5")
    with h5py.File(ck, "a") as f:
        t0 = float(f.attrs["time"])
        ids, x, v = f["state/id"][()], f["state/x"][()], f["state/v"][()]
        i_imp = int(np.argmax(f["state/type"][()]))  # the impactor (type 2)
        i_far = int(np.argmax(x[:, 1]))  # a target surface particle
        x[i_imp], v[i_imp] = (5 * R, 0.0, 0.0), (3000.0, 0.0, 0.0)
        x[i_far] = (0.0, 7 * R, 0.0)
        f["state/x"][...] = x
        f["state/v"][...] = v
        reseal(f)
    res = run_fragmentation(scene, progress=False, resume=True)
    chunks.undo()
    return scene, res, t0, int(ids[i_imp]), int(ids[i_far])


def test_resume_with_ejecta_beyond_the_initial_box(far_resume):
    scene, res, t0, id_imp, id_far = far_resume
    st = res.final_state
    T = scene.numerics.end_time
    # the particle beyond 6 R was removed on the first chunk, as in a live run, and recorded
    assert id_far not in st["id"]
    esc = np.concatenate([e["id"] for e in res.escaped])
    assert list(esc) == [id_far]
    # the one at 5 R flew on ballistically (gravity of the target there: 1.5e-4 m/s2)
    k = int(np.flatnonzero(st["id"] == id_imp)[0])
    np.testing.assert_allclose(st["x"][k], [5 * R + 3000.0 * (T - t0), 0, 0], rtol=0, atol=0.1)
    d = read_diagnostics(res.results_file)
    assert d["time"][-1] == pytest.approx(T, rel=1e-12)
    assert np.all(np.diff(d["time"]) > 0) and np.all(np.diff(d["step"]) > 0)
    assert d["escaped_mass"][-1] == pytest.approx(res.escaped[0]["mass"].sum(), rel=1e-12)


def test_finished_scene_is_reported_and_not_rerun(far_resume, capsys):
    scene, res, _, _, _ = far_resume
    path = res.results_file
    before = open(path, "rb").read()
    again = run_fragmentation(scene, progress=False, resume=True)
    assert again.already_done
    assert "is finished" in capsys.readouterr().out
    assert open(path, "rb").read() == before  # nothing was written
    for k in ("id", "x", "v", "D"):
        assert np.array_equal(again.final_state[k], res.final_state[k]), k
    assert [list(e["id"]) for e in again.escaped] == [list(e["id"]) for e in res.escaped]


def test_unreadable_checkpoint_is_moved_aside_and_the_run_starts_clean(tmp_path, capsys):
    scene = fast_scene(tmp_path, numerics={"end_time": 0.25})
    out = scene.output.dir
    os.makedirs(out)
    ck = os.path.join(out, "checkpoint.h5")
    # a checkpoint truncated by a kill in the middle of writing it
    junk = b"\x89HDF\r\n\x1a\n" + os.urandom(3000)
    with open(ck, "wb") as f:
        f.write(junk)
    res = run_fragmentation(scene, progress=False, resume=True)
    log = capsys.readouterr().out
    assert f"{ck} is unreadable" in log and f"moved it to {ck}.bad" in log
    assert open(ck + ".bad", "rb").read() == junk  # kept, not deleted
    d = read_diagnostics(res.results_file)
    assert d["time"][0] == 0.0 and d["step"][0] == 0 and d["time"][-1] == pytest.approx(0.25, rel=1e-12)
    # a results file that does not open: the checkpoint cannot be used without it; both kept
    with open(res.results_file, "r+b") as f:
        f.truncate(200)
    run_fragmentation(scene, progress=False, resume=True)
    log = capsys.readouterr().out
    assert f"{res.results_file} is unreadable" in log
    assert os.path.getsize(res.results_file + ".bad") == 200
    assert read_diagnostics(res.results_file)["time"][0] == 0.0


def test_unreadable_cache_is_moved_aside(tmp_path, capsys):
    scene = fast_scene(tmp_path, stabilization={"enabled": True, "time": 1.0})
    path = _cache_path(scene)
    p, info = stabilized_target(scene, workdir=str(tmp_path / "out"), progress=False)
    assert not info["cached"]
    with open(path, "r+b") as f:  # truncated
        f.truncate(os.path.getsize(path) // 2)
    p2, info2 = stabilized_target(scene, workdir=str(tmp_path / "out"), progress=False)
    assert f"{path} is unreadable" in capsys.readouterr().out
    assert not info2["cached"] and os.path.exists(path + ".bad")
    assert np.array_equal(p2.x, p.x)  # the same stabilisation again (1 rank: deterministic)
    assert stabilized_target(scene, workdir=str(tmp_path / "out"), progress=False)[1]["cached"]


@pytest.mark.mpi
@pytest.mark.parametrize("phase", ["stabilize", "fragment"])
def test_kill_9_and_rerun_gives_the_uninterrupted_result(tmp_path, phase):
    """kill -9 of `mpirun -np 2 pyrotsph PHASE` at a random moment, then the same command again:
    the result equals an uninterrupted run's bit for bit (tests/scripts/kill_resume.py)."""
    import subprocess

    res = subprocess.run([sys.executable, os.path.join(HERE, "kill_resume.py"), phase, str(tmp_path)],
                         capture_output=True, text=True, timeout=900)
    print(res.stdout[-3000:], res.stderr[-3000:])
    assert res.returncode == 0


def test_one_rank_resume_is_bit_identical(tmp_path, monkeypatch):
    """On 1 rank a run interrupted after a checkpoint and resumed ends bit for bit where the
    uninterrupted run ends (fragmentation and stabilisation)."""
    a = fast_scene(tmp_path / "a")
    b = fast_scene(tmp_path / "b")
    ra = run_fragmentation(a, progress=False, resume=False)
    with monkeypatch.context() as mp:
        interrupt_after(mp, 3)
        with pytest.raises(Killed):
            run_fragmentation(b, progress=False, resume=False)
    rb = run_fragmentation(b, progress=False, resume=True)
    for k in ("id", "x", "v", "mass", "h", "rho", "e", "S", "D", "eps_min"):
        assert np.array_equal(ra.final_state[k], rb.final_state[k]), k
    da, db = read_diagnostics(ra.results_file), read_diagnostics(rb.results_file)
    for k in da:
        if k != "wall_time":
            assert np.array_equal(da[k], db[k]), k
    # stabilisation: killed after its first checkpoint
    sa = fast_scene(tmp_path / "a", stabilization={"enabled": True, "time": 8.0, "cache": False,
                                                   "tolerance": 1e-9})
    sb = fast_scene(tmp_path / "b", stabilization={"enabled": True, "time": 8.0, "cache": False,
                                                   "tolerance": 1e-9})
    pa, ia = stabilized_target(sa, workdir=sa.output.dir, progress=False)
    with monkeypatch.context() as mp:
        interrupt_after(mp, 1, "pyrotsph.phases.stabilize")
        with pytest.raises(Killed):
            stabilized_target(sb, workdir=sb.output.dir, progress=False)
    pb, ib = stabilized_target(sb, workdir=sb.output.dir, progress=False)
    assert ib["history"][0] == ia["history"][0] and len(ib["history"]) == len(ia["history"])
    for k in ("x", "v", "m", "h", "rho", "e", "S"):
        assert np.array_equal(getattr(pa, k), getattr(pb, k)), k


def test_corotating_resume(tmp_path, monkeypatch):
    """A co-rotating run resumed from a mid-run checkpoint ends bit for bit where the
    uninterrupted one ends (1 rank). The checkpoint holds the run's own (co-rotating) x and v:
    reloading the inertial ones as frame coordinates (the old bug) spun the target twice."""
    a = fast_scene(tmp_path / "a", target={"frame": "corotating"})
    b = fast_scene(tmp_path / "b", target={"frame": "corotating"})
    ra = run_fragmentation(a, progress=False, resume=False)
    with monkeypatch.context() as mp:
        interrupt_after(mp, 3)
        with pytest.raises(Killed):
            run_fragmentation(b, progress=False, resume=False)
    rb = run_fragmentation(b, progress=False, resume=True)
    for k in ("x", "v", "rho", "S", "D"):
        assert np.array_equal(ra.final_state[k], rb.final_state[k]), k
    # and the finished co-rotating scene returns the inertial state too
    again = run_fragmentation(b, progress=False, resume=True)
    assert again.already_done and np.array_equal(again.final_state["v"], ra.final_state["v"])
