"""What one SPH instance holds, by parts (issues 22 and 23, docs/performance.md "Memory").

    .venv/bin/python benchmarks/memory_parts.py [--case qstar_fcc] [--particles 50000] [--seed 1234] [--ranks 2]
    .venv/bin/python benchmarks/memory_parts.py --particles 100000 --results benchmarks/results/memory_parts_100k.json

A LAMMPS instance is set up from the finished fragmentation checkpoint of a convergence run
(benchmarks/convergence.py run CASE N --seed S; runs/convergence/<case>_n<N>_s<seed>/) and runs
20 steps, once with the run's numerics and once with each part switched off in turn (gravity;
the compatible energy, whose pair forces the standard equation does without). Per variant and
rank: RSS over an empty LAMMPS instance after the set-up and after the steps, LAMMPS's own count
("Per MPI rank memory allocation"), and the local, ghost and allocated (nmax) atom counts. The
differences between variants are what a part holds. Results: benchmarks/results/memory_parts.json.
Memory only: the machine's load does not matter, and the timings are not recorded.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
RESULTS = os.path.join(HERE, "results", "memory_parts.json")
VARIANTS = {"default": {}, "gravity off": {"gravity": False}, "standard energy": {"energy": "standard"}}


def _rss():
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _worker(case, n, seed, variant, result):
    import gc

    import h5py
    import matplotlib

    matplotlib.use("Agg")
    from mpi4py import MPI

    sys.path.insert(0, HERE)
    import convergence as cv
    from bench_scaling import lammps_memory
    from pyrotsph.engine.checkpoint import Checkpoint, continue_from
    from pyrotsph.engine.lmp import new_lammps
    from pyrotsph.phases.fragment import box_half
    from pyrotsph.scene import scene_from_dict

    comm = MPI.COMM_WORLD
    run_dir = os.path.join(cv.RUNS, f"{case}_n{n}_s{seed}")
    out = os.path.join(REPO, "runs", "memory_parts", f"{case}_n{n}_s{seed}")
    d = cv.scene_dict(case, n, seed)
    d["output"]["dir"] = out
    d["numerics"].update(VARIANTS[variant])
    scene = scene_from_dict(d)
    with h5py.File(os.path.join(run_dir, "checkpoint.h5"), "r") as f:
        st = {k: f["state"][k][()] for k in f["state"]}
        t, step = float(f.attrs["time"]), int(f.attrs["step"])
    ck = Checkpoint(state=st, time=t, step=step, snap_next=0, escaped=[], finished=False, info={})
    new_lammps().close()
    gc.collect()
    comm.Barrier()
    base = _rss()
    run = continue_from(scene, ck, phase="fragmentation", workdir=out, box_half=box_half(scene))
    run.advance(0)
    after_setup = _rss() - base
    run.advance(20)
    after_steps = _rss() - base
    atoms = [run.lmp.extract_global(k) for k in ("nlocal", "nghost", "nmax")]
    count = lammps_memory(run.logfile) if comm.rank == 0 else None
    run.close()
    rows = comm.gather(dict(rss_after_setup_bytes=after_setup, rss_after_20_steps_bytes=after_steps,
                            nlocal=atoms[0], nghost=atoms[1], nmax=atoms[2]), root=0)
    if comm.rank == 0:
        json.dump(dict(case=case, particles=len(st["id"]), seed=seed, time_s=t, variant=variant,
                       numerics=VARIANTS[variant], lammps_count_per_rank_bytes=count, ranks=rows),
                  open(result, "w"))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cmd", nargs="?", default="run", choices=["run", "_worker"])
    ap.add_argument("args", nargs="*")
    ap.add_argument("--case", default="qstar_fcc")
    ap.add_argument("--particles", type=int, default=50000)
    ap.add_argument("--seed", type=int, default=1234)
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--results", default=RESULTS, help="where the rows go (default: %(default)s)")
    a = ap.parse_args(argv)
    if a.cmd == "_worker":
        case, n, seed, variant, result = a.args
        return _worker(case, int(n), int(seed), variant, result)
    rows = []
    for variant in VARIANTS:
        out = os.path.join(REPO, "runs", "memory_parts", f"{a.case}_n{a.particles}_s{a.seed}")
        os.makedirs(out, exist_ok=True)
        res = os.path.join(out, "result.json")
        mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
        cmd = ([mpirun, "-np", str(a.ranks)] if a.ranks > 1 else []) + [
            sys.executable, os.path.abspath(__file__), "_worker", a.case, str(a.particles), str(a.seed), variant, res]
        with open(os.path.join(out, "run.log"), "w") as log:
            if subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT).returncode != 0:
                raise SystemExit(f"memory_parts: {variant} failed, see {out}/run.log")
        rows.append(json.load(open(res)))
    n = rows[0]["particles"]
    print(f"| instance | RSS per rank [MB] | LAMMPS's count per rank [MB] | per particle, all ranks [kB] |")
    print("|---|---|---|---|")
    for r in rows:
        rss = [x["rss_after_20_steps_bytes"] for x in r["ranks"]]
        print(f"| {r['variant']} | {', '.join(f'{x / 1e6:.1f}' for x in rss)} | "
              f"{max(r['lammps_count_per_rank_bytes']) / 2**20:.1f} | {sum(rss) / n / 1e3:.2f} |")
    json.dump(rows, open(a.results, "w"), indent=1)


if __name__ == "__main__":
    main()
