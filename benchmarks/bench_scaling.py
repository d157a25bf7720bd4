"""SPH cost per particle-step against N, 10k to 1M particles, on 1 and 2 ranks (issue 23 item 4;
docs/performance.md): the default scene's target (unstabilised: a lattice at rest, spinning
with P = 3 h) and impactor, the default numerics, a few steps of the impact's start.

    .venv/bin/python benchmarks/bench_scaling.py [--sizes 10000,100000,1000000] [--ranks 1,2] [--steps 20]

Per case: wall time of the steps (after a set-up run), cost per particle-step, the per-rank
memory LAMMPS reports and the peak RSS per rank over the empty start-up, and the gravity fix's
gather + tree build and walk times of its last evaluation (slowest rank). The 1M case runs
--steps-large steps. The steps run in windows of --window steps, each with its wall time and
its pair-list rebuilds; `s_per_particle_step_late` is the cost over the later half of them, and
`pairs_per_particle` the pairs within reach (r < h_i + h_j) per particle at the start. Both
matter for reading the cost against N: at the impact's start the list is rebuilt at every step
for a while at 100k and 1M, and at every other step at 10k, and a particle has 34, 37 and 38
pairs at 10k, 100k and 1M (fewer of them sit near the surface). The windows cost nothing
measurable: 120 steps of 10k on 1 rank took 1.60-1.64 s in 12 windows against 1.63-1.87 s in
one run (3 alternating pairs, 2026-12-25 00:11, load 0.2). Results:
benchmarks/results/scaling.json (appended). A rank count above the machine's cores is a
simulated one (`oversubscribed` in its row): its memory and the gather's bytes count, its times
do not.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
RESULTS = os.path.join(HERE, "results", "scaling.json")
PY = sys.executable


def lammps_memory(logfile):
    """LAMMPS's own count of its memory per rank, min/avg/max [bytes], from the last "Per MPI rank
    memory allocation" line of a log (it prints Mbytes of 2^20 bytes); None without one."""
    mem = None
    with open(logfile) as f:
        for line in f:
            if line.startswith("Per MPI rank memory allocation"):
                mem = [float(x) * 2**20 for x in line.split("=")[1].split("Mbytes")[0].split("|")]
    return mem


def pairs_per_particle(x, h, block=100_000):
    """Pairs within reach (r < h_i + h_j), each counted once, per particle: the SPH work per
    particle-step, which grows with N as the surface's share of the particles falls. In blocks
    of particles, so that 1M needs no more than ~150 MB."""
    import numpy as np
    from scipy.spatial import cKDTree

    tree, reach, count = cKDTree(x), 2.0 * float(h.max()), 0
    for a in range(0, len(x), block):
        m = cKDTree(x[a:a + block]).sparse_distance_matrix(tree, reach, output_type="ndarray")
        i, j = m["i"] + a, m["j"]
        count += int(np.count_nonzero((i < j) & (m["v"] < h[i] + h[j])))
    return count / len(x)


def late_cost(windows, n):
    """Cost per particle-step [s] over the later half of the windows (all of one window)."""
    late = windows[len(windows) // 2:]
    return sum(w["wall_s"] for w in late) / (n * max(sum(w["steps"] for w in late), 1))


def _worker(n, steps, out, result, window):
    import resource

    import numpy as np
    import tomllib
    from mpi4py import MPI

    from pyrotsph.engine.lmp import new_lammps
    from pyrotsph.particles import Particles
    from pyrotsph.phases import SPHRun
    from pyrotsph.phases.fragment import box_half, impactor_particles
    from pyrotsph.phases.stabilize import target_particles
    from pyrotsph.scene import scene_from_dict

    comm = MPI.COMM_WORLD
    new_lammps().close()
    rss0 = comm.allgather(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
    with open(os.path.join(REPO, "inputs", "default.toml"), "rb") as f:
        d = tomllib.load(f)
    d["target"]["particles"] = n
    d["output"] = {"dir": out, "dump": False}
    scene = scene_from_dict(d)
    t0 = time.perf_counter()
    tgt = target_particles(scene)
    p = Particles.concat([tgt, impactor_particles(scene, tgt)])
    t_build = time.perf_counter() - t0
    run = SPHRun(scene, p, phase="fragmentation", workdir=out, box_half=box_half(scene))
    t1 = time.perf_counter()
    run.advance(0)
    # the steps in windows: their wall times and the list rebuilds in each (fix rotsph/integrate's
    # forced-rebuild count, vector element 5)
    windows = []
    t2 = time.perf_counter()
    while run.step < steps:
        k = min(window, steps - run.step)
        r0, a = run.fix_vector("integrate", 4), time.perf_counter()
        run.advance(k)
        windows.append(dict(steps=k, wall_s=time.perf_counter() - a, rebuilds=run.fix_vector("integrate", 4) - r0))
    t3 = time.perf_counter()
    g = [run.lmp.extract_fix("gravity", 0, 1, k) for k in range(7)]
    mem = lammps_memory(run.logfile) if comm.rank == 0 else None
    steps_done = run.step
    run.close()
    rss = comm.allgather(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
    if comm.rank == 0:
        N = len(p)
        pairs = pairs_per_particle(p.x, p.h)
        json.dump(dict(N=N, ranks=comm.size, steps=steps_done, wall_steps_s=t3 - t2, setup_s=t2 - t1,
                       particles_s=t_build, s_per_particle_step=(t3 - t2) / (N * max(steps_done, 1)),
                       lammps_memory_per_rank_bytes=mem, peak_rss_over_empty_bytes=[r - r0 for r, r0 in zip(rss, rss0)],
                       gravity={"evaluations": g[0], "gather_build_s": g[3], "walk_s": g[4]},
                       windows=windows, pairs_per_particle=pairs,
                       # the later half of the windows: past the impact start's transient
                       s_per_particle_step_late=late_cost(windows, N),
                       rebuilds_per_step=sum(w["rebuilds"] for w in windows) / max(steps_done, 1)),
                  open(result, "w"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cmd", nargs="?", default="run", choices=["run", "_worker"])
    ap.add_argument("args", nargs="*")
    ap.add_argument("--sizes", default="10000,100000,1000000")
    ap.add_argument("--ranks", default="1,2")
    ap.add_argument("--steps", type=int, default=20)
    ap.add_argument("--steps-large", type=int, default=5)
    ap.add_argument("--window", type=int, default=10, help="steps per timed window (default 10)")
    a = ap.parse_args(argv)
    if a.cmd == "_worker":
        n, steps, out, result, window = a.args
        return _worker(int(n), int(steps), out, result, int(window))
    rows = json.load(open(RESULTS)) if os.path.exists(RESULTS) else []
    for n in [int(x) for x in a.sizes.split(",")]:
        for r in [int(x) for x in a.ranks.split(",")]:
            out = os.path.join(REPO, "runs", "scaling", f"n{n}_r{r}")
            os.makedirs(out, exist_ok=True)
            res = os.path.join(out, "result.json")
            steps = a.steps if n < 500000 else a.steps_large
            mpirun = os.path.join(os.path.dirname(PY), "mpirun")
            cmd = ([mpirun, "-np", str(r)] if r > 1 else []) + [PY, os.path.abspath(__file__), "_worker", str(n), str(steps), out, res,
                                                       str(a.window)]
            load0 = os.getloadavg()[0]
            with open(os.path.join(out, "run.log"), "w") as log:
                rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT).returncode
            if rc != 0:
                raise SystemExit(f"bench_scaling: n={n} ranks={r} failed ({rc}), see {out}/run.log")
            # more ranks than cores: a simulated rank count, for memory and traffic only (its
            # times are not timings)
            row = dict(json.load(open(res)), load=[load0, os.getloadavg()[0]],
                       started=time.strftime("%Y-%m-%d %H:%M:%S"), oversubscribed=r > (os.cpu_count() or 1))
            rows.append(row)
            print(json.dumps({k: row[k] for k in ("N", "ranks", "steps", "s_per_particle_step", "s_per_particle_step_late",
                                                  "rebuilds_per_step", "pairs_per_particle", "load")}), flush=True)
            os.makedirs(os.path.dirname(RESULTS), exist_ok=True)
            json.dump(rows, open(RESULTS, "w"), indent=1)


if __name__ == "__main__":
    main()
