"""The command line (issue 12 item 9): check, stabilize, fragment, run, --out, --fresh,
--stationary-reference; user mistakes -> `pyrotsph: field: ...` and exit 2, LAMMPS errors -> one
line with the log file and exit 1, no Python traceback (--debug shows it)."""
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from pyrotsph import physics
from pyrotsph.cli import main
from pyrotsph.engine.sph_output import read_diagnostics
from tiny import tiny_scene



@pytest.fixture
def scene_file(tmp_path):
    return tiny_scene(tmp_path, name="cli", reaccumulation="enabled = false")


def test_check_prints_the_resolved_scene(scene_file, capsys):
    assert main(["check", str(scene_file), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    w = 2 * np.pi / (3 * 3600)
    assert info["omega_rad_s"] == pytest.approx([0, 0, w], rel=1e-12)
    assert info["omega_over_critical"] == pytest.approx(w / physics.critical_omega(2700.0), rel=1e-12)
    assert info["Q_J_per_kg"] == pytest.approx(physics.impact_energy(2000.0, 10e3, 3000.0, 2700.0), rel=1e-12)


@pytest.mark.parametrize("text,message", [
    ("[target]\ndiameter = -3\n", "pyrotsph: target.diameter: must be > 0, got -3"),
    ("[impactor]\nspeed = 'fast'\n", "pyrotsph: impactor.speed: expected a number, got 'fast'"),
    ("[colour]\nx = 1\n", "pyrotsph: colour: unknown section"),
    ("[output]\ndir = 'a b'\n", "pyrotsph: output.dir: use letters"),
    ("x = [\n", "not valid TOML"),
])
def test_user_mistakes_exit_2_without_a_traceback(tmp_path, capsys, text, message):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["check", str(path)]) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err
    assert err.count("\n") == 1


@pytest.mark.parametrize("data, where", [
    (b'name = "caf\xe9"\n', "byte 0xe9 in line 1"),  # Latin-1
    (b'# \xff\xfe\n[target]\ndiameter = 3e3\n', "byte 0xff in line 1"),
    (b'[target]\ndiameter = 3e3\n\x00\x9c\n', "byte 0x9c in line 3"),
])
def test_a_scene_that_is_not_utf8_is_one_line(tmp_path, capsys, data, where):
    path = tmp_path / "latin1.toml"
    path.write_bytes(data)
    for cmd in ("check", "run"):
        assert main([cmd, str(path)]) == 2
        err = capsys.readouterr().err
        assert err == f"pyrotsph: {path}: not UTF-8 text (a TOML scene must be UTF-8): {where}; save the file as UTF-8\n"


def test_missing_file_and_bad_out(scene_file, capsys):
    assert main(["fragment", str(scene_file.parent / "nope.toml")]) == 2
    assert "pyrotsph: " in capsys.readouterr().err
    assert main(["check", str(scene_file), "--out", "a;shell rm"]) == 2
    assert "pyrotsph: output.dir:" in capsys.readouterr().err


def test_a_real_process_prints_one_line_and_debug_shows_the_traceback(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text("[target]\nparticles = 3.5\n")
    exe = os.path.join(os.path.dirname(sys.executable), "pyrotsph")
    r = subprocess.run([exe, "check", str(path)], capture_output=True, text=True, timeout=120)
    assert r.returncode == 2
    assert r.stderr == "pyrotsph: target.particles: expected an integer, got 3.5\n"
    r = subprocess.run([exe, "check", str(path), "--debug"], capture_output=True, text=True, timeout=120)
    assert r.returncode == 1 and "Traceback" in r.stderr and "SceneError" in r.stderr


def test_lammps_error_in_a_run_is_one_line_with_the_log(scene_file, tmp_path, capsys):
    out = tmp_path / "out"
    os.makedirs(out / "fragment_0000.dump")  # LAMMPS cannot open its first dump file
    text = scene_file.read_text().replace("dump = false", "dump = true").replace(
        "[stabilization]\n", "[stabilization]\nenabled = false\n")
    scene_file.write_text(text)
    assert main(["fragment", str(scene_file), "--no-progress"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith("pyrotsph: LAMMPS error: ERROR") and "dump" in err
    assert f"(log: {out / 'fragmentation.log'})" in err
    with pytest.raises(Exception, match="dump"):
        main(["fragment", str(scene_file), "--no-progress", "--debug"])


def test_stabilize_fragment_fresh_and_out(scene_file, tmp_path, capsys):
    assert main(["stabilize", str(scene_file), "--no-progress"]) == 0
    info = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert info["cached"] is False and info["time"] > 0 and os.path.exists(info["path"])
    assert main(["stabilize", str(scene_file), "--no-progress"]) == 0
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["cached"] is True
    out = tmp_path / "elsewhere"
    assert main(["fragment", str(scene_file), "--no-progress", "--out", str(out)]) == 0
    assert f"results written: {out / 'fragmentation.h5'}" in capsys.readouterr().out
    assert not os.path.exists(tmp_path / "out" / "fragmentation.h5")
    d1 = read_diagnostics(out / "fragmentation.h5")
    assert d1["time"][-1] == pytest.approx(0.6, rel=1e-12)
    # a finished scene: reported, exit 0, nothing run
    assert main(["fragment", str(scene_file), "--no-progress", "--out", str(out)]) == 0
    assert "results exist" in capsys.readouterr().out
    assert np.array_equal(read_diagnostics(out / "fragmentation.h5")["wall_time"], d1["wall_time"])
    # --fresh redoes it (the same numbers, new wall times)
    assert main(["fragment", str(scene_file), "--no-progress", "--out", str(out), "--fresh"]) == 0
    d2 = read_diagnostics(out / "fragmentation.h5")
    assert np.array_equal(d2["kinetic_energy"], d1["kinetic_energy"])
    assert not np.array_equal(d2["wall_time"], d1["wall_time"])


def test_run_with_the_stationary_reference(scene_file, tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["run", str(scene_file), "--no-progress", "--stationary-reference"]) == 0
    d = json.load(open(out / "summary.json"))
    ref = json.load(open(out / "stationary" / "summary.json"))
    assert ref["scene"]["target"]["period_h"] is None
    m, m_ref = d["ejected"]["ejected_mass"], ref["ejected"]["ejected_mass"]
    mu = d["ejected_mass_ratio"]["mu_ej"]
    assert d["ejected_mass_ratio"]["ejected_mass_stationary"] == m_ref
    assert (mu is None and m_ref == 0) or mu == pytest.approx(m / m_ref, rel=1e-12)


def test_a_second_run_into_a_busy_output_folder_is_refused(scene_file, tmp_path, capsys):
    """Two processes writing one output folder would interleave checkpoints and diagnostics: while
    another process holds <out>/.pyrotsph.lock, `run` exits 2 naming the folder and the holder,
    and writes nothing; once it is released the same command runs."""
    import fcntl

    out = tmp_path / "out"
    out.mkdir()
    other = open(out / ".pyrotsph.lock", "a+")  # another run's lock (a separate open file)
    fcntl.flock(other, fcntl.LOCK_EX | fcntl.LOCK_NB)
    other.write("4242\n"), other.flush()
    assert main(["fragment", str(scene_file), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"output.dir {out} is in use by another pyrotsph run (pid 4242)" in err and "Traceback" not in err
    assert sorted(os.listdir(out)) == [".pyrotsph.lock"]
    other.close()
    assert main(["fragment", str(scene_file), "--no-progress"]) == 0
    assert os.path.exists(out / "fragmentation.h5")
    # the lock is released when the command returns: the next command may take it
    probe = open(out / ".pyrotsph.lock", "a+")
    fcntl.flock(probe, fcntl.LOCK_EX | fcntl.LOCK_NB)
    probe.close()
