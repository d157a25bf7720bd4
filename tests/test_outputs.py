"""No lost results (issue 24, item 2): output.dir holds one scene's results; a run of another
scene into it is refused (one line, exit 2) unless --fresh, which removes the earlier outputs
(stale dumps included); the final outputs are written atomically and summary.json last; a rerun
writes again exactly the outputs that are missing, nothing else. Tiny scenes (60 particles,
~4 s a run)."""
import json
import os

import h5py
import numpy as np
import pytest

from pyrotsph import experiment, outputs
from pyrotsph.cli import main
from pyrotsph.scene import load_scene
from tiny import tiny_scene



def scene_file(tmp_path, name="a", speed=3000.0, snapshots=1, dump="false", out=None):
    return tiny_scene(tmp_path, f"{name}_{snapshots}.toml", name=name, speed=speed, snapshots=snapshots, dump=dump,
                      out=out or tmp_path / "out")


def listing(out):
    """name -> bytes of every file in out (the lock file aside)."""
    got = {}
    for root, _, files in os.walk(out):
        for f in files:
            p = os.path.join(root, f)
            if f != ".pyrotsph.lock":
                got[os.path.relpath(p, out)] = open(p, "rb").read()
    return got


def no_simulation(*a, **k):
    raise AssertionError("a simulation ran")


def test_another_scene_is_refused_and_fresh_replaces_the_results(tmp_path, capsys):
    a, b = scene_file(tmp_path, "a"), scene_file(tmp_path, "b", speed=3500.0)
    out = tmp_path / "out"
    assert main(["run", str(a), "--no-progress"]) == 0
    before = listing(out)
    assert json.loads(before["summary.json"])["scene"]["name"] == "a"
    capsys.readouterr()
    for cmd in ("run", "fragment", "stabilize"):
        assert main([cmd, str(b), "--no-progress"]) == 2, cmd
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "Traceback" not in err
        assert err.startswith(f"pyrotsph: output.dir: {out} holds the results of another scene (scene 'a'): summary.json"), err
        assert "--fresh" in err and "--out" in err
        assert listing(out) == before  # nothing written, nothing removed
    # the pre-flight says so (a warning; an error with --strict)
    assert main(["check", str(b)]) == 0
    assert capsys.readouterr().err.startswith(f"pyrotsph: warning: output.dir: {out} holds the results of another")
    assert main(["check", str(b), "--strict"]) == 2
    capsys.readouterr()
    # the library refuses the same way (an OutputDirError is a SceneError: field first)
    with pytest.raises(outputs.OutputDirError, match="^output.dir: "):
        experiment.run_experiment(load_scene(b), progress=False)
    # a scene that differs only in name and output is the same scene: its results are reported
    assert main(["run", str(scene_file(tmp_path, "a_again")), "--no-progress"]) == 0
    assert "results for this scene exist" in capsys.readouterr().out
    # --fresh: b's results replace a's, nothing of a's is left
    assert main(["run", str(b), "--no-progress", "--fresh"]) == 0
    assert "--fresh: removed from" in capsys.readouterr().out
    s = json.load(open(out / "summary.json"))
    assert s["scene"]["name"] == "b" and s["scene"]["impactor"]["speed"] == 3500.0
    assert s["scene_key"] == load_scene(b).key()
    assert outputs.conflicts(load_scene(b)) == []
    assert {f for f, _ in outputs.conflicts(load_scene(a))} >= {"summary.json", "reaccumulated.h5", "family.h5",
                                                                "checkpoint.h5", "fragmentation.h5"}


def test_the_sph_key_is_the_fragmentation_phases(tmp_path):
    """outputs.SPH_PARTS is what the fragmentation phase keys its checkpoint with: a scene that
    differs only in the N-body settings may reuse a finished SPH phase (and is not refused)."""
    a = scene_file(tmp_path, "a")
    assert main(["fragment", str(a), "--no-progress"]) == 0
    sc = load_scene(a)
    with h5py.File(tmp_path / "out" / "checkpoint.h5", "r") as f:
        assert f.attrs["key"] == sc.key(*outputs.SPH_PARTS)
    text = a.read_text().replace("end_time = 600.0", "end_time = 300.0")
    a.write_text(text)
    assert outputs.conflicts(load_scene(a)) == []
    assert main(["run", str(a), "--no-progress"]) == 0


def test_fresh_removes_the_stale_dumps(tmp_path):
    out = tmp_path / "out"
    assert main(["run", str(scene_file(tmp_path, snapshots=3, dump="true")), "--no-progress"]) == 0
    assert sorted(f for f in os.listdir(out) if f.endswith(".dump")) == [f"fragment_000{k}.dump" for k in range(4)]
    (out / "notes.txt").write_text("mine")  # not pyrotsph's: never touched
    assert main(["run", str(scene_file(tmp_path, snapshots=1, dump="true")), "--no-progress", "--fresh"]) == 0
    assert sorted(f for f in os.listdir(out) if f.endswith(".dump")) == ["fragment_0000.dump", "fragment_0001.dump"]
    with h5py.File(out / "fragmentation.h5", "r") as f:
        assert len(f["snapshots"]) == 2
    assert (out / "notes.txt").read_text() == "mine"


def test_an_interrupted_analysis_is_finished_by_the_rerun(tmp_path, monkeypatch, capsys):
    """Ctrl-C while the plots are drawn: summary.json is not written (it comes last), so the
    rerun analyses again from reaccumulated.h5, without simulating, and every output is there."""
    a = scene_file(tmp_path)
    out = tmp_path / "out"
    real = experiment.write_plots

    def ctrl_c(folder, frags, results, **kw):
        real(folder, frags, results, **kw)  # drawn in the temporary folder ...
        raise KeyboardInterrupt  # ... and interrupted before they are in place

    with monkeypatch.context() as mp:
        mp.setattr(experiment, "write_plots", ctrl_c)
        assert main(["run", str(a), "--no-progress"]) == 130
    left = set(os.listdir(out))
    assert "summary.json" not in left and not left & {"sfd.png", "damage.png", "energy.png"}
    assert not [f for f in left if ".tmp" in f or f.startswith(".plots.")]  # no half-written files
    monkeypatch.setattr(experiment, "run_fragmentation", no_simulation)
    monkeypatch.setattr(experiment, "run_reaccumulation", no_simulation)
    capsys.readouterr()
    assert main(["run", str(a), "--no-progress"]) == 0
    assert "analysis only" in capsys.readouterr().out
    assert outputs.missing(load_scene(a)) == []
    for n in outputs.ANALYSIS:
        if n not in outputs.GRANULAR_PLOTS:  # hard contacts: no aggregate's shape
            assert os.path.getsize(out / n) > 100, n


def test_a_rerun_writes_only_what_is_missing(tmp_path, monkeypatch, capsys):
    a = scene_file(tmp_path)
    out = tmp_path / "out"
    assert main(["run", str(a), "--no-progress"]) == 0
    before = listing(out)
    with h5py.File(out / "family.h5", "r") as f:
        mass = f["fragments/mass"][()]
    os.remove(out / "damage.png")
    os.remove(out / "family.h5")
    monkeypatch.setattr(experiment, "run_fragmentation", no_simulation)
    monkeypatch.setattr(experiment, "run_reaccumulation", no_simulation)
    monkeypatch.setattr(experiment.family, "summarize", no_simulation)  # the numbers are not redone
    capsys.readouterr()
    assert main(["run", str(a), "--no-progress"]) == 0
    log = capsys.readouterr().out
    assert "family.h5, damage.png are missing: writing them again" in log
    after = listing(out)
    assert set(after) == set(before)
    for n in ("summary.json", "sfd.png", "energy.png", "reaccumulated.h5", "fragmentation.h5"):
        assert after[n] == before[n], n  # untouched
    with h5py.File(out / "family.h5", "r") as f:
        np.testing.assert_array_equal(f["fragments/mass"][()], mass)
        assert json.loads(f.attrs["summary"]) == json.loads(before["summary.json"])
    # without the N-body end state the missing files cannot come back: said, nothing invented
    os.remove(out / "energy.png")
    os.remove(out / "reaccumulated.h5")
    assert main(["run", str(a), "--no-progress"]) == 0
    log = capsys.readouterr().out
    assert "energy.png are missing and so is reaccumulated.h5" in log
    assert "reaccumulated.h5 of this run is missing: the summary stands" in log
    assert not (out / "energy.png").exists()


def test_outputs_are_replaced_atomically(tmp_path):
    """A write that fails half-way leaves the old file whole and no temporary file."""
    path = tmp_path / "summary.json"
    path.write_text('{"old": 1}')

    def half(tmp):
        with open(tmp, "w") as f:
            f.write('{"new": ')
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        outputs.replace_atomically(half, str(path))
    assert json.loads(path.read_text()) == {"old": 1} and os.listdir(tmp_path) == ["summary.json"]
    outputs.replace_atomically(lambda tmp: open(tmp, "w").write('{"new": 2}'), str(path))
    assert json.loads(path.read_text()) == {"new": 2} and os.listdir(tmp_path) == ["summary.json"]


def test_analyse_ignores_a_stationary_folder_of_another_scene(tmp_path, capsys):
    """<out>/stationary that is not this scene's stationary reference gives no mu_ej."""
    import shutil

    a = scene_file(tmp_path)
    out = tmp_path / "out"
    assert main(["run", str(a), "--no-progress"]) == 0
    shutil.copytree(out, tmp_path / "copy")
    shutil.move(str(tmp_path / "copy"), str(out / "stationary"))  # a spinning run, not a still one
    capsys.readouterr()
    d = experiment.analyse(out)
    assert "not used for mu_ej" in capsys.readouterr().out
    assert d["ejected_mass_ratio"] is None
