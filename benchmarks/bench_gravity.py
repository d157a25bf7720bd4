"""Benchmark of fix rotsph/gravity: cost per particle against N, Barnes-Hut tree (theta 0.5 and
0.8, octupole, SPH softening) and direct summation (small N only; nothing is extrapolated), on
uniform spheres. Also the tree's force error against direct summation where both were run.

    python benchmarks/bench_gravity.py [--max-n 300000] [--max-direct 30000] [--repeat 2]
    mpirun -np 2 python benchmarks/bench_gravity.py      (ranks are recorded)

Times are the fix's own clocks (vector outputs 4 and 5: wall time of gather + tree build and of
the walk; 6 and 7: the same in CPU time, steadier on a shared machine; slowest rank), best of
--repeat evaluations. Results go to benchmarks/results/gravity.json, one entry per
number of ranks ("runs" -> "ranks=1", "ranks=2").
Compare with shared ANCHORS.md (OpenSPH, 2 threads: 4.0 us/particle at theta 0.5 and 2.0 us at
0.8 for 10^4 particles; direct summation 30 us at 10^4) — ideally in the same run, as the
machines are shared and noisy.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

import pyrotsph  # noqa: E402
from pyrotsph.engine.lmp import path_arg  # noqa: E402
from pyrotsph.particles import sphere  # noqa: E402
from pyrotsph.engine.sph_setup import gather  # noqa: E402

RADIUS, RHO = 5000.0, 2700.0


def write_atoms(path, p):
    n = len(p)
    ext = float(np.abs(p.x).max() + 4 * p.h.max() + 1.0)
    dens = p.m / (4.0 / 3.0 * np.pi * p.h**3)
    with open(path, "w") as f:
        f.write(f"bench\n\n{n} atoms\n1 atom types\n\n")
        for ax in "xyz":
            f.write(f"{-ext!r} {ext!r} {ax}lo {ax}hi\n")
        f.write("\nAtoms # sphere\n\n")
        np.savetxt(f, np.column_stack([np.arange(1, n + 1), np.ones(n), 2 * p.h, dens, p.x]),
                   fmt=["%d", "%d"] + ["%.17g"] * 5)


def evaluate(datafile, fixargs, repeat, want_forces=False):
    """Best-of-repeat gravity evaluation: dict of times [s] and per-atom counts (+ accelerations)."""
    lmp = pyrotsph.new_lammps()
    for c in ["units si", "atom_style sphere", "atom_modify map array", "boundary f f f",
              f"read_data {path_arg(datafile, 'data')}", f"fix grav all rotsph/gravity {fixargs}"]:
        lmp.command(c)
    best = None
    acc = None
    for _ in range(repeat):
        t0 = time.perf_counter()
        lmp.command("run 0")
        wall = time.perf_counter() - t0
        v = [lmp.extract_fix("grav", 0, 1, i) for i in range(7)]
        rec = {"build_s": v[3], "walk_s": v[4], "build_cpu_s": v[5], "walk_cpu_s": v[6], "run0_wall_s": wall,
               "nodes_per": v[1], "pairs_per": v[2]}
        if best is None or rec["build_s"] + rec["walk_s"] < best["build_s"] + best["walk_s"]:
            best = rec
    if want_forces:
        acc = gather(lmp, "f") / gather(lmp, "rmass")[:, None]
    n = lmp.get_natoms()
    lmp.close()
    return best, acc, n


def main():
    from mpi4py import MPI

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--max-n", type=float, default=3e5)
    ap.add_argument("--max-direct", type=float, default=3e4)
    ap.add_argument("--repeat", type=int, default=2)
    ap.add_argument("--out", default=os.path.join(HERE, "results", "gravity.json"))
    args = ap.parse_args()
    comm = MPI.COMM_WORLD
    rank0 = comm.rank == 0

    sizes = [n for n in (1e3, 3e3, 1e4, 3e4, 1e5, 3e5, 1e6, 3e6) if n <= args.max_n * 1.0001]
    tmpdir = tempfile.mkdtemp(prefix="bench_gravity_") if rank0 else None
    tmpdir = comm.bcast(tmpdir)
    rows, errors = [], []
    for target in sizes:
        p = sphere(RADIUS, int(target), RHO)
        data = os.path.join(tmpdir, f"s{int(target)}.data")
        if rank0:
            write_atoms(data, p)
        comm.Barrier()
        runs = [("tree", 0.5, "theta 0.5 order 3"), ("tree", 0.8, "theta 0.8 order 3")]
        if target <= args.max_direct * 1.0001:
            runs.append(("direct", None, "method direct"))
        accs = {}
        for method, theta, kw in runs:
            rec, acc, n = evaluate(data, kw, 1 if method == "direct" else args.repeat,
                                   want_forces=target <= args.max_direct * 1.0001)
            accs[(method, theta)] = acc
            us = 1e6 * (rec["build_s"] + rec["walk_s"]) / n
            row = {"method": method, "theta": theta, "order": 3 if method == "tree" else None, "N": int(n),
                   "us_per_particle": us, "build_us_per_particle": 1e6 * rec["build_s"] / n,
                   "walk_us_per_particle": 1e6 * rec["walk_s"] / n,
                   "cpu_us_per_particle": 1e6 * (rec["build_cpu_s"] + rec["walk_cpu_s"]) / n,
                   "cells_per_particle": rec["nodes_per"], "pairs_per_particle": rec["pairs_per"],
                   "us_per_particle_over_log2N": us / np.log2(n)}
            rows.append(row)
            if rank0:
                print(f"{method:6s} theta={theta!s:4s} N={n:8d}  {us:9.2f} us/particle, cpu "
                      f"{row['cpu_us_per_particle']:8.2f} "
                      f"(build {row['build_us_per_particle']:.2f}, walk {row['walk_us_per_particle']:.2f}; "
                      f"cells {rec['nodes_per']:.0f}, pairs {rec['pairs_per']:.0f} per particle)", flush=True)
        if ("direct", None) in accs:
            ref = accs[("direct", None)]
            for theta in (0.5, 0.8):
                a = accs[("tree", theta)]
                e = np.sqrt(np.sum((a - ref) ** 2, 1) / np.sum(ref**2, 1))
                errors.append({"N": int(len(ref)), "theta": theta, "order": 3, "rms": float(np.sqrt(np.mean(e**2))),
                               "mean": float(e.mean()), "max": float(e.max())})
                if rank0:
                    print(f"   error theta={theta}: rms {errors[-1]['rms']:.2e}, mean {errors[-1]['mean']:.2e}, "
                          f"max {errors[-1]['max']:.2e}", flush=True)
        if rank0:
            os.remove(data)

    # crossover: smallest measured N where the tree (theta 0.5) is cheaper than direct summation
    cross = None
    for r in rows:
        if r["method"] == "direct":
            t = next(x for x in rows if x["method"] == "tree" and x["theta"] == 0.5 and x["N"] == r["N"])
            if t["us_per_particle"] < r["us_per_particle"] and cross is None:
                cross = r["N"]
    result = {
        "benchmark": "fix rotsph/gravity, uniform sphere R = 5 km, SPH softening (h = 1.3 (V/N)^(1/3))",
        "ranks": comm.size, "threads_per_rank": 1, "machine": platform.node(), "cpu_count": os.cpu_count(),
        "load_average_1_5_15min": list(os.getloadavg()),
        "when": time.strftime("%Y-%m-%d %H:%M:%S"),
        "timing": "us_per_particle: wall time of the fix's gather + tree build and walk (slowest rank), "
                  "best of repeats; cpu_us_per_particle: the same in CPU time of one rank",
        "results": rows, "errors_vs_direct": errors,
        "crossover_tree_theta05_cheaper_than_direct_from_N": cross,
        "anchor_OpenSPH_2threads": {"theta0.5_10k_us": 4.0, "theta0.8_10k_us": 2.0, "theta0.5_42k_us": 4.8,
                                    "theta0.8_42k_us": 2.4, "theta0.8_106k_us": 2.6, "direct_10k_us": 30,
                                    "direct_42k_us": 122},
    }
    if rank0:
        # one file for all rank counts: this run replaces the entry of its own rank count
        os.makedirs(os.path.dirname(args.out), exist_ok=True)
        doc = {}
        if os.path.exists(args.out):
            try:
                with open(args.out) as f:
                    doc = json.load(f)
            except ValueError:
                doc = {}
        doc.setdefault("runs", {})[f"ranks={comm.size}"] = result
        with open(args.out, "w") as f:
            json.dump(doc, f, indent=1)
        print(json.dumps({k: v for k, v in result.items() if k not in ("results", "errors_vs_direct")}, indent=1))
        print(f"written {args.out}")


if __name__ == "__main__":
    main()
