"""Peak memory of each phase of a whole run (issues 22 and 23; docs/performance.md, "Memory").

    .venv/bin/python benchmarks/memory_phases.py --particles 100000 [--ranks 2] [--seed 1234]
    .venv/bin/python benchmarks/memory_phases.py --particles 100000 --ranks 1 --phases fragmentation

The default scene (inputs/default.toml on its fcc lattice, target.particles = N) phase by phase,
each in a process of its own, since a process's peak RSS (`ru_maxrss`) only grows: the
stabilisation (run anew, into a cache of its own), the fragmentation phase (from that cache), and
the hand-off, the N-body phase and the analysis (`run_experiment`, which continues after the
finished fragmentation phase). The stabilised target's cache
(runs/memory_phases/cache_n<N>_s<seed>) is shared by the rank counts: `--phases fragmentation`
alone starts from it. Per phase and rank: the peak RSS over an empty LAMMPS instance (Python, the
modules, LAMMPS and the plugin loaded), as the benchmarks count it, and the sum over the ranks
per particle. `pyrotsph check`'s memory estimate (pyrotsph.preflight.MEMORY_*) is the
fragmentation phase's rows at 100k on 1 and 2 ranks. Results are appended to benchmarks/results/memory_phases.json.
Memory only: the load does not matter; the wall times are recorded but are not timings.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
RESULTS = os.path.join(HERE, "results", "memory_phases.json")
PHASES = ("stabilization", "fragmentation", "nbody+analysis")


def _cache(n, seed):
    return os.path.join(REPO, "runs", "memory_phases", f"cache_n{n}_s{seed}")


def _scene(n, seed, out):
    sys.path.insert(0, HERE)
    import convergence as cv

    d = cv.scene_dict("default_fcc", n, seed)
    d["output"]["dir"] = out
    d["stabilization"]["cache_dir"] = _cache(n, seed)  # run anew by the stabilization phase, then reused
    return d


def _worker(phase, n, seed, out, result):
    import resource

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401  (the analysis plots: part of the start-up, not of N)
    from mpi4py import MPI

    from pyrotsph.engine.lmp import new_lammps
    from pyrotsph.experiment import run_experiment
    from pyrotsph.phases import run_fragmentation, stabilized_target
    from pyrotsph.scene import scene_from_dict

    comm = MPI.COMM_WORLD
    new_lammps().close()
    comm.Barrier()
    with open("/proc/self/statm") as f:
        base = int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")
    scene = scene_from_dict(_scene(n, seed, out))
    t0 = time.perf_counter()
    if phase == "stabilization":
        stabilized_target(scene, workdir=scene.output.dir, progress=False)
    elif phase == "fragmentation":
        run_fragmentation(scene, progress=False, resume=False)
    else:
        run_experiment(scene, progress=False)
    wall = time.perf_counter() - t0
    peak = comm.gather(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024 - base, root=0)
    if comm.rank == 0:
        json.dump({"phase": phase, "peak_rss_over_empty_bytes": peak, "wall_s": wall}, open(result, "w"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--particles", type=int, default=100000)
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--seed", type=int, default=1234)
    ap.add_argument("--phases", default=",".join(PHASES),
                    help="a comma-separated subset, in this order: " + ",".join(PHASES))
    ap.add_argument("--worker", nargs=5, metavar=("PHASE", "N", "SEED", "OUT", "RESULT"), help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.worker:
        phase, n, seed, out, result = a.worker
        return _worker(phase, int(n), int(seed), out, result)
    phases = [p for p in PHASES if p in a.phases.split(",")]
    if not phases or len(phases) != len(a.phases.split(",")):
        raise SystemExit(f"memory_phases: --phases: a comma-separated subset of {','.join(PHASES)}")
    out = os.path.join(REPO, "runs", "memory_phases", f"n{a.particles}_r{a.ranks}_s{a.seed}")
    shutil.rmtree(out, ignore_errors=True)
    os.makedirs(out)
    if "stabilization" in phases:
        shutil.rmtree(_cache(a.particles, a.seed), ignore_errors=True)
    mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
    row = {"started": time.strftime("%Y-%m-%d %H:%M:%S"), "requested_particles": a.particles, "ranks": a.ranks,
           "seed": a.seed, "version": subprocess.run(["git", "-C", REPO, "rev-parse", "--short", "HEAD"],
                                                     capture_output=True, text=True).stdout.strip(),
           "phases": {}}
    for phase in phases:
        res = os.path.join(out, f"{phase}.json")
        cmd = [mpirun, "-np", str(a.ranks), sys.executable, os.path.abspath(__file__), "--worker", phase,
               str(a.particles), str(a.seed), out, res]
        with open(os.path.join(out, f"{phase}.log"), "w") as log:
            if subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT).returncode != 0:
                raise SystemExit(f"memory_phases: {phase} failed, see {out}/{phase}.log")
        r = json.load(open(res))
        row["phases"][phase] = {"peak_rss_over_empty_bytes": r["peak_rss_over_empty_bytes"], "wall_s": r["wall_s"]}
    import h5py

    frag = os.path.join(out, "fragmentation.h5")
    if os.path.exists(frag):  # the run's particles: the target and the impactor
        with h5py.File(frag, "r") as f:
            row["particles"] = int(len(f["snapshots"][sorted(f["snapshots"])[0]]["type"]))
    else:  # the stabilisation alone: the target's
        cached = [c for c in os.listdir(_cache(a.particles, a.seed)) if c.endswith(".h5")]
        with h5py.File(os.path.join(_cache(a.particles, a.seed), cached[0]), "r") as f:
            row["particles"] = int(len(f["state"]["id"]))
    for phase, p in row["phases"].items():
        p["kB_per_particle_all_ranks"] = sum(p["peak_rss_over_empty_bytes"]) / row["particles"] / 1e3
        print(f"{phase:16s} peak per rank {', '.join(f'{b / 1e6:.1f}' for b in p['peak_rss_over_empty_bytes'])} MB, "
              f"{p['kB_per_particle_all_ranks']:.2f} kB per particle (all ranks), {p['wall_s']:.0f} s", flush=True)
    rows = json.load(open(RESULTS)) if os.path.exists(RESULTS) else []
    rows.append(row)
    os.makedirs(os.path.dirname(RESULTS), exist_ok=True)
    json.dump(rows, open(RESULTS, "w"), indent=1)


if __name__ == "__main__":
    main()
