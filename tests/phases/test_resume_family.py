"""A 2-rank `pyrotsph run` killed with kill -9 during its fragmentation phase, then the same command
again: the family equals the uninterrupted run's (issue 26). Not only the SPH state: the N-body phase
is chaotic (docs/reaccumulation.md: 1 cm moves M_LR by up to 1.4 %), so a resumed state that differs
in the last bit ends in another family. Before the fix the resumed fragmentation differed at 2e-16
after its first set-up (each rank held its atoms in another order), and the fragments' positions
and velocities differed in every run; the issue's 3,000-particle case ended at M_LR 0.3835 against 0.3895.
"""
import json
import os
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from conftest import kill_tree

# a tiny version of the scene: a 10 km target (600 particles, P = 3 h) hit at Q/Q*_D = 1, no
# stabilisation, a short fragmentation phase in 8 snapshot intervals (chunks of <= 50 steps), a
# checkpoint at every restart point, 1,800 s of N-body
SCENE = """
name = "kill_family"
[target]
diameter = 10e3
particles = 600
period_h = 3.0
[impactor]
q_ratio = 1.0
speed = 5000.0
angle_deg = 45.0
[stabilization]
enabled = false
[numerics]
end_time = 2.0
theta = 0.7
[reaccumulation]
end_time = 1800.0
[output]
dir = "out"
snapshots = 8
dump = false
checkpoint_every = 0.01
"""
BIN = os.path.dirname(sys.executable)
T_KILL = 1.0  # [s] of the 2 s phase: the ranks have exchanged many atoms by then
CMD = [os.path.join(BIN, "mpirun"), "-np", "2", os.path.join(BIN, "pyrotsph"), "run", "scene.toml", "--no-progress"]


def start(cwd):
    os.makedirs(cwd, exist_ok=True)
    with open(os.path.join(cwd, "scene.toml"), "w") as f:
        f.write(SCENE)
    log = open(os.path.join(cwd, f"stdout_{time.monotonic_ns()}.txt"), "w+")
    # a session of its own; kill_tree kills mpirun, its proxy and both ranks
    return subprocess.Popen(CMD, cwd=cwd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True), log


def finish(p, log, what):
    rc = p.wait(timeout=300)
    log.seek(0)
    text = log.read()
    log.close()
    assert rc == 0, f"{what} failed ({rc}):\n{text[-3000:]}"
    return text


def checkpoint_time(path) -> float:
    """Simulated time of the checkpoint at path (-1: none yet; it is replaced atomically)."""
    try:
        with h5py.File(path, "r") as f:
            return float(f.attrs["time"])
    except (OSError, KeyError):
        return -1.0


def without_wall(d):
    return {k: without_wall(v) if isinstance(v, dict) else v for k, v in d.items() if "wall" not in k}


def family(cwd):
    with open(os.path.join(cwd, "out", "summary.json")) as f:
        summary = without_wall(json.load(f))
    with h5py.File(os.path.join(cwd, "out", "family.h5")) as f:
        frags = {k: f["fragments"][k][()] for k in f["fragments"]}
    return summary, frags


@pytest.mark.mpi
def test_kill_9_in_the_fragmentation_phase_then_rerun_gives_the_same_family(tmp_path):
    ref = tmp_path / "ref"
    finish(*start(ref), "the uninterrupted run")
    kdir = tmp_path / "kill"
    p, log = start(kdir)
    ck = kdir / "out" / "checkpoint.h5"
    t0 = time.time()
    while checkpoint_time(ck) < T_KILL:  # a checkpoint after T_KILL: kill at once
        assert p.poll() is None and time.time() - t0 < 120, "the run ended before it could be killed"
        time.sleep(0.01)
    kill_tree(p.pid)
    p.wait(timeout=30)
    log.close()
    with h5py.File(ck) as f:  # killed in the fragmentation phase, after a checkpoint
        t_ck, finished = float(f.attrs["time"]), bool(f.attrs["finished"])
    assert not finished and not (kdir / "out" / "reaccumulated.h5").exists()
    text = finish(*start(kdir), "the rerun")
    assert "resuming from the checkpoint" in text, text[-2000:]
    (s_ref, f_ref), (s_kill, f_kill) = family(ref), family(kdir)
    m_ref, m_kill = s_ref["largest"]["mass_fraction"], s_kill["largest"]["mass_fraction"]
    print(f"killed after the checkpoint at t = {t_ck:.3g} s of 2 s; M_LR/M_tot {m_ref:.6f} (uninterrupted), "
          f"{m_kill:.6f} (resumed); {s_ref['n_fragments']} fragments")
    assert m_kill == pytest.approx(m_ref, rel=1e-6)  # the acceptance
    # the family to the last bit: every fragment's mass, position, velocity and spin, the summary
    assert sorted(f_ref) == sorted(f_kill)
    differ = {k: "shapes differ" if f_ref[k].shape != f_kill[k].shape else
              f"max |a - b| / max |a| = {np.abs(f_ref[k] - f_kill[k]).max() / (np.abs(f_ref[k]).max() or 1):.1e}"
              for k in f_ref if not np.array_equal(f_ref[k], f_kill[k])}
    assert not differ, f"fragments differ from the uninterrupted run's: {differ}"
    assert s_kill == s_ref
