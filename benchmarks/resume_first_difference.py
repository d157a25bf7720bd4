"""Where does a resumed SPH run first differ from the uninterrupted one? (issue 26)

    mpirun -np R python benchmarks/resume_first_difference.py TMPDIR [K] [--phase fragment|stabilize]

Run A: the fragmentation phase of a small scene uninterrupted, with a checkpoint after every chunk;
the checkpoint of chunk K is copied aside and, at that chunk, the set-up (forces, derivatives, dt)
is evaluated once more (``run 0``, which changes nothing: every chunk starts with a set-up).
Run B: the same scene resumed from that copy. Printed: field by field, max |a - b| / max |a| and
the number of atoms that differ, (1) for the state the chunk ends with (what the checkpoint holds
and what a resumed run starts from), (2) for the set-up at the checkpoint's step (derivatives, the
time step: what the next chunk integrates with), (3) after the first chunk of the resumed run;
and whether each rank holds its atoms in the same order, the box and the neighbour skin.
"""
import os
import shutil
import sys

import numpy as np

from pyrotsph.engine import sph_run
from pyrotsph.engine.sph_setup import gather
from pyrotsph.phases import fragment
from pyrotsph.scene import scene_from_dict

from mpi4py import MPI

comm = MPI.COMM_WORLD
TMP = os.path.abspath(sys.argv[1])
K = int(sys.argv[2]) if len(sys.argv) > 2 and not sys.argv[2].startswith("-") else 4
STATE = ["x", "v", "radius", "rmass", "d_rho", "d_e", "d2_S", "d_D", "d_D13", "i_nflaws", "d_eps_min",
         "d_eps_max", "d_h_flaw"]
DERIV = ["f", "d_drho", "d_de", "d2_dS", "d_dD13", "d_dh", "d_p", "d_cs", "d_divv"]


def scene(out):
    return scene_from_dict({
        "name": "resume_diff", "target": {"diameter": 10e3, "particles": 400, "period_h": 3.0},
        "impactor": {"diameter": 1500.0, "speed": 3000.0, "angle_deg": 45.0, "gap": 1.0},
        "stabilization": {"enabled": False},
        "numerics": {"end_time": 1.2, "theta": 0.7},
        "output": {"dir": out, "snapshots": 3, "dump": False, "checkpoint_every": 1e9}})


def probe(run, names):
    d = {n: gather(run.lmp, n) for n in names if run.lmp.numpy.extract_atom(n) is not None}
    nlocal = run.lmp.extract_global("nlocal")
    d["order"] = comm.allgather(np.array(run.lmp.numpy.extract_atom("id")[:nlocal], dtype=np.int64))
    d["dt"] = float(run.lmp.get_thermo("dt"))
    d["box"] = [run.lmp.extract_global(k) for k in ("boxlo", "boxhi")]
    return d


fragment.CHUNK_STEPS = 10  # more chunk ends to compare at (as tests/phases/test_reliability.py)
HOOK = "_restart_point" if hasattr(fragment, "_restart_point") else "_maybe_checkpoint"  # new, old code
ORIG_ADVANCE, ORIG_MAYBE = sph_run.SPHRun.advance, getattr(fragment, HOOK)


flag = [False]  # the next continued run evaluates its set-up once (recorded)
if HOOK == "_restart_point":
    ORIG_CONTINUED = fragment._continued

    def continued(*a, **k):
        run = ORIG_CONTINUED(*a, **k)
        if flag[0]:
            flag[0] = False
            run.advance(0)
        return run

    fragment._continued = continued


def record(path_state, path_setup):
    """Hooks: after every chunk the state (and a checkpoint); setup probes after every run 0."""
    ends, setups, n = {}, {}, [0]

    def advance(self, steps=sph_run.CHUNK_STEPS, until=None):
        ORIG_ADVANCE(self, steps, until)
        if steps == 0 and self.step not in setups:
            setups[self.step] = probe(self, DERIV + STATE)

    def maybe(ph, st):
        n[0] += 1
        ends[ph.run.step] = probe(ph.run, STATE)
        if path_state is not None:
            fragment._checkpoint(ph, st)
            if HOOK == "_restart_point":
                flag[0] = n[0] == K
                ORIG_MAYBE(ph, st)  # the run continues from the saved state
            if n[0] == K:
                if comm.rank == 0:
                    shutil.copy(ph.ckpt, path_state)
                    shutil.copy(os.path.join(ph.out, "fragmentation.h5"), path_setup)
                if HOOK != "_restart_point":
                    ph.run.advance(0)  # the next chunk's set-up, recorded

    sph_run.SPHRun.advance = advance
    setattr(fragment, HOOK, maybe if path_state is not None else ORIG_MAYBE)
    if path_state is None:  # the resumed run: its chunk ends recorded, its checkpoints as usual
        def maybe_b(ph, st):
            ends[ph.run.step] = probe(ph.run, STATE)
            ORIG_MAYBE(ph, st)
        setattr(fragment, HOOK, maybe_b)
    return ends, setups


def compare(a, b, names, what):
    if comm.rank:
        return
    print(f"--- {what}")
    for n in names:
        if n not in a:
            continue
        x, y = np.asarray(a[n], float), np.asarray(b[n], float)
        if x.shape != y.shape:
            print(f"  {n:10s} shapes differ {x.shape} {y.shape}")
            continue
        diff = x != y
        rows = diff.reshape(len(x), -1).any(1).sum() if x.ndim else int(diff)
        scale = np.abs(x).max() or 1.0
        print(f"  {n:10s} max|a-b|/max|a| {np.abs(x - y).max() / scale:.2e}   atoms differing {rows}/{len(x)}")
    for k in ("dt", "box"):
        if k in a:
            print(f"  {k:10s} {'same' if a[k] == b[k] else f'{a[k]} vs {b[k]}'}")
    same = all(np.array_equal(p, q) for p, q in zip(a["order"], b["order"]))
    print(f"  per-rank atom order {'same' if same else 'DIFFERS'} "
          f"({[len(p) for p in a['order']]} vs {[len(p) for p in b['order']]} atoms per rank)")


# A: uninterrupted
ck_copy, res_copy = os.path.join(TMP, "ck_K.h5"), os.path.join(TMP, "res_K.h5")
endsA, setupsA = record(ck_copy, res_copy)
fragment.run_fragmentation(scene(os.path.join(TMP, "a")), progress=False, resume=False)
# B: resumed from the copy of chunk K
outB = os.path.join(TMP, "b")
if comm.rank == 0:
    os.makedirs(outB, exist_ok=True)
    shutil.copy(ck_copy, os.path.join(outB, "checkpoint.h5"))
    shutil.copy(res_copy, os.path.join(outB, "fragmentation.h5"))
comm.Barrier()
endsB, setupsB = record(None, None)
flag[0] = True
fragment.run_fragmentation(scene(outB), progress=False, resume=True)
s0 = min(setupsB)
if comm.rank == 0:
    print(f"{comm.size} rank(s); resumed at step {s0}")
compare(endsA[s0], setupsB[s0], STATE, f"(1) the state at the checkpoint (step {s0}): running vs re-read")
compare(setupsA[s0], setupsB[s0], DERIV, f"(2) the set-up at step {s0}: derivatives and dt")
s1 = min(s for s in endsB if s > s0)
compare(endsA[s1], endsB[s1], STATE, f"(3) after the first chunk of the resumed run (step {s1})")
last = max(endsB)
compare(endsA[last], endsB[last], STATE, f"(4) at the end (step {last})")
