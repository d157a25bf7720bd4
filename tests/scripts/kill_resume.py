"""Kill test of one SPH phase: kill_resume.py PHASE TMPDIR [SEED]   (PHASE: stabilize | fragment)

1. `mpirun -np 2 pyrotsph PHASE scene.toml` uninterrupted (in TMPDIR/ref);
2. the same command in TMPDIR/kill, killed with SIGKILL (mpirun, its proxy and both ranks) at a random
   moment after its first checkpoint and before its end;
3. the same command again in TMPDIR/kill: it must resume from the checkpoint;
4. the results of 1 and 3 compared: bit for bit (exit 0), else exit 1 with the arrays that
   differ. Every chunk of an SPH phase continues from its saved state through the path of a
   resumed run (docs/output.md), so a resume is bit-identical on 2 ranks too. (Before issue 26
   each rank kept its atoms in the order of their migrations, which a re-read data file does not
   reproduce: fragmentation <= 3e-13, stabilisation <= 3.4e-9 of each array's largest value.)

Checkpoints every 0.2 s (stabilisation) or 0.1 s (fragmentation) of wall time; the scene is small (400 particles).
A fast machine can finish the phase before its first checkpoint or before any kill (seen: the
whole 40 s stabilisation in 0.6 s of wall with the start-up): then the phase's simulated time
is made 4x longer, and the reference run is run again, up to twice.
"""
import os
import random
import subprocess
import sys
import time

import h5py
import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))  # tests/
from conftest import kill_tree  # noqa: E402

PHASE, TMP = sys.argv[1], os.path.abspath(sys.argv[2])
SEED = int(sys.argv[3]) if len(sys.argv) > 3 else random.randrange(10**6)
BIN = os.path.dirname(sys.executable)

SCENE = {
    "stabilize": """
name = "kill_stab"
[target]
diameter = 10e3
particles = 400
period_h = 3.0
[stabilization]
time = {length}
delta = 0.05
tolerance = 1e-9
cache_dir = "cache"
[output]
dir = "out"
checkpoint_every = 0.2
""",
    "fragment": """
name = "kill_frag"
[target]
diameter = 10e3
particles = 400
period_h = 3.0
[impactor]
diameter = 1500.0
speed = 3000.0
angle_deg = 45.0
gap = 1.0
[stabilization]
enabled = false
[numerics]
end_time = {length}
theta = 0.7
[output]
dir = "out"
snapshots = 3
dump = false
checkpoint_every = 0.1
"""}[PHASE]
LENGTH = {"stabilize": 40.0, "fragment": 1.2}[PHASE]  # [s] of simulated time, at first
CKPT = {"stabilize": "out/stabilization_checkpoint.h5", "fragment": "out/checkpoint.h5"}[PHASE]
CMD = [os.path.join(BIN, "mpirun"), "-np", "2", os.path.join(BIN, "pyrotsph"), PHASE, "scene.toml",
       "--no-progress"]


def start(cwd, length):
    os.makedirs(cwd, exist_ok=True)
    with open(os.path.join(cwd, "scene.toml"), "w") as f:
        f.write(SCENE.format(length=length))
    log = open(os.path.join(cwd, f"stdout_{time.monotonic_ns()}.txt"), "w")
    # a session of its own (kill_tree kills every process below mpirun)
    return subprocess.Popen(CMD, cwd=cwd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True), log


def finish(p, log, what):
    rc = p.wait(timeout=600)
    log.close()
    text = open(log.name).read()
    if rc != 0:
        sys.exit(f"{what} failed ({rc}):\n{text[-3000:]}")
    return text


def result(cwd) -> dict:
    """The phase's result: the cached stabilised target, or the fragmentation's final snapshot,
    escaped particles and diagnostics (wall_time excluded)."""
    if PHASE == "stabilize":
        (name,) = [n for n in os.listdir(os.path.join(cwd, "cache")) if n.endswith(".h5")]
        with h5py.File(os.path.join(cwd, "cache", name)) as f:
            return {f"state/{k}": f["state"][k][()] for k in f["state"]}
    with h5py.File(os.path.join(cwd, "out", "fragmentation.h5")) as f:
        out = {f"diagnostics/{k}": f["diagnostics"][k][()] for k in f["diagnostics"] if k != "wall_time"}
        last = sorted(f["snapshots"])[-1]
        out.update({f"snapshot/{k}": f["snapshots"][last][k][()] for k in f["snapshots"][last]})
        if "escaped" in f:
            out.update({f"escaped/{k}": f["escaped"][k][()] for k in f["escaped"]})
    return out


import shutil


def kill_once(length, rng):
    """The reference run, then up to 5 runs killed at a random moment after their first
    checkpoint: (the killed run's directory, the kill's time and delay), or None if every run
    finished first (a quiet machine: shorter delays each time)."""
    shutil.rmtree(os.path.join(TMP, "ref"), ignore_errors=True)
    t0 = time.perf_counter()
    p, log = start(os.path.join(TMP, "ref"), length)
    finish(p, log, "reference run")
    wall_ref = time.perf_counter() - t0
    print(f"seed {SEED}; phase length {length:g} s; reference run {wall_ref:.1f} s wall")
    for attempt in range(5):
        kdir = os.path.join(TMP, "kill")
        shutil.rmtree(kdir, ignore_errors=True)
        t0 = time.perf_counter()
        p, log = start(kdir, length)
        while not os.path.exists(os.path.join(kdir, CKPT)):  # the first checkpoint
            if p.poll() is not None:
                break
            time.sleep(0.02)
        else:
            t_ck = time.perf_counter() - t0
            delay = rng.uniform(0.0, 0.6 / 2**attempt) * max(wall_ref - t_ck, 0.2)
            time.sleep(delay)
            alive = p.poll() is None
            kill_tree(p.pid)  # mpirun, the proxy and both ranks (each in a session of its own)
            p.wait()
            # killed after the phase's end but before the process exited: nothing left to resume
            # (stabilisation: the cache written and the checkpoint it supersedes removed, or about to be)
            if alive and not os.path.exists(os.path.join(kdir, CKPT)):
                alive = False
            if alive and PHASE == "stabilize" and os.path.isdir(os.path.join(kdir, "cache")):
                alive = not any(n.endswith(".h5") for n in os.listdir(os.path.join(kdir, "cache")))
            if alive and PHASE == "fragment":
                with h5py.File(os.path.join(kdir, CKPT)) as f:
                    alive = not bool(f.attrs.get("finished", False))
            log.close()
            if alive:
                return kdir, t_ck, delay
            print(f"attempt {attempt}: the run finished before the kill ({delay:.2f} s after its first checkpoint)")
            continue
        finish(p, log, "killed run")
        print(f"attempt {attempt}: the run ended before its first checkpoint")
        return None
    return None


rng = random.Random(SEED)
for length in (LENGTH, 4 * LENGTH, 16 * LENGTH):
    killed = kill_once(length, rng)
    if killed:
        break
else:
    sys.exit("every run finished before its kill, at 16x the phase's length: lengthen the phase")
kdir, t_ck, delay = killed
with h5py.File(os.path.join(kdir, CKPT)) as f:
    t_resume = float(f.attrs["time"])
print(f"killed {t_ck + delay:.1f} s after the start ({delay:.1f} s after the first checkpoint); "
      f"last checkpoint at t = {t_resume:.4g} s of simulated time")

p, log = start(kdir, length)
text = finish(p, log, "rerun")
assert "resuming from the checkpoint" in text, text[-2000:]

a, b = result(os.path.join(TMP, "ref")), result(kdir)
assert sorted(a) == sorted(b), (sorted(a), sorted(b))
worst = {}
for k in a:
    if a[k].shape != b[k].shape:
        sys.exit(f"{k}: shapes differ {a[k].shape} {b[k].shape}")
    if not np.array_equal(a[k], b[k]):
        scale = np.abs(a[k]).max() or 1.0
        worst[k] = float(np.abs(a[k] - b[k]).max() / scale)
if not worst:
    print(f"{PHASE}: the resumed result is bit-identical to the uninterrupted run's ({len(a)} arrays)")
    sys.exit(0)
sys.exit(f"{PHASE}: not bit-identical; max |a - b| / max |a|: "
         + ", ".join(f"{k} {v:.2e}" for k, v in sorted(worst.items())))
