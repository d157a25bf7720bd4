"""The granular phase's protection (issue 25): checkpoints (an .npz and the LAMMPS restart file
with the contact histories) from which a stopped or killed run continues to the uninterrupted
answer bit for bit, damaged checkpoints, the history on disk, the end-of-phase line."""
import csv
import os
import subprocess
import sys
import time

import numpy as np
import pytest

from conftest import REPO, damaged_versions, kill_tree
from pyrotsph.phases.granular import run_granular
from pyrotsph.phases.nbody import fragment_cloud, load_result
from pyrotsph.scene import Granular

SCRIPT = os.path.join(REPO, "tests", "scripts", "granular_kill_run.py")
T = 1500.0


def short(ck=None, **kw):
    s = fragment_cloud(120, 2000.0, ejecta_fraction=0.3, v_max=20.0, period_h=5.0, seed=2)
    return run_granular(s, T, granular=Granular(max_overlap=0.03, steps_per_contact=15), gravity="direct",
                        checkpoint=ck, **kw)


def same(a, b):
    assert a.t == b.t and a.steps == b.steps
    for k in ("id", "x", "v", "m", "r", "omega"):
        assert np.array_equal(getattr(a.spheres, k), getattr(b.spheres, k)), k
    for k in ("id", "m", "x", "v", "t"):
        assert np.array_equal(getattr(a.escaped, k), getattr(b.escaped, k)), k


def test_stop_and_resume_equals_an_uninterrupted_run(tmp_path, capsys):
    """Stopped (an exception in the callback) after the checkpoint of a chunk 40 % of the way, the
    same call continues from it: positions, velocities, spins and the escaped spheres equal the
    uninterrupted run's bit for bit (the contact histories come back from the restart file). The history CSV holds one row per
    chunk with M_LR(t), the bound mass and the number of aggregates; the log ends with the
    summary line. A damaged checkpoint, or one whose restart file is gone: a message and a clean
    start to the same answer."""
    ref = short(history=str(tmp_path / "ref.csv"))
    out = capsys.readouterr().out
    assert "granular phase ended: t = 1500 s" in out and "largest aggregate" in out
    ck = str(tmp_path / "gr.npz")

    class Kill(Exception):
        pass

    def cb(h, lmp):
        if h["t"] > 0.4 * T:
            raise Kill

    with pytest.raises(Kill):
        short(ck, checkpoint_every=0.0, callback=cb)
    assert os.path.exists(ck) and len([f for f in os.listdir(tmp_path) if f.endswith(".restart")]) == 1
    res = short(ck, result=str(tmp_path / "final.npz"), history=str(tmp_path / "h.csv"))
    assert "resumed from" in capsys.readouterr().out
    same(res, ref)
    same(load_result(tmp_path / "final.npz"), ref)
    rows = list(csv.DictReader(open(tmp_path / "h.csv")))
    assert len(rows) == res.chunks == len(ref.history)
    assert float(rows[-1]["t"]) == T and float(rows[-1]["lr_mass"]) == ref.history[-1]["lr_mass"]
    m0 = res.mass_initial
    lr = [float(r["lr_mass"]) / m0 for r in rows]
    assert 0.5 < lr[-1] < 1 and all(0 < float(r["bound_mass"]) <= m0 * (1 + 1e-12) for r in rows)
    assert int(float(rows[-1]["aggregates"])) >= 1
    # damaged: text, or a truncated file
    for good in damaged_versions(ck):
        res = short(ck)
        assert "is unreadable" in capsys.readouterr().out
        same(res, ref)
    # a good .npz whose restart file is gone
    with open(ck, "wb") as f:
        f.write(good)
    for f in os.listdir(tmp_path):
        if f.endswith(".restart"):
            os.remove(tmp_path / f)
    same(short(ck), ref)
    assert "restart file" in capsys.readouterr().out


def test_kill_minus_9_then_resume(tmp_path):
    """kill -9 of a running granular phase (1 rank) after its first checkpoint, then the same
    command: the result equals an uninterrupted run's bit for bit."""
    cmd = lambda ck, out, pace=0.0: [sys.executable, SCRIPT, ck, out, str(pace)]
    env = dict(os.environ, PYTHONPATH=REPO + os.pathsep + os.environ.get("PYTHONPATH", ""))
    ref = tmp_path / "ref.npz"
    subprocess.run(cmd("", str(ref)), check=True, capture_output=True, timeout=300, env=env)
    ck, out = tmp_path / "ck.npz", tmp_path / "out.npz"
    p = subprocess.Popen(cmd(str(ck), str(out), 0.1), stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         start_new_session=True, env=env)
    t0 = time.time()
    while not ck.exists() and p.poll() is None and time.time() - t0 < 200:
        time.sleep(0.05)
    time.sleep(0.3)
    assert p.poll() is None, "the run ended before it could be killed"
    kill_tree(p.pid)
    p.wait(timeout=30)
    assert not out.exists() and ck.exists()
    r = subprocess.run(cmd(str(ck), str(out)), check=True, capture_output=True, text=True, timeout=300, env=env)
    assert "resumed from" in r.stdout
    a, b = load_result(ref), load_result(out)
    print(f"kill -9 at ~{time.time() - t0:.0f} s: resumed; {b.steps} steps, {len(b.spheres)} left; identical")
    same(a, b)
