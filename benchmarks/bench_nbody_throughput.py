"""Benchmark of the reaccumulation phase: throughput (particle-steps per second) of a cold-cloud
collapse with Barnes-Hut gravity (fix rotsph/gravity, soften sphere) and merging
(fix rotsph/merge), run by pyrotsph.phases.nbody.run_reaccumulation, at ~10^4 and ~5x10^4 spheres on 1
and 2 MPI ranks.

    python benchmarks/bench_nbody_throughput.py [--sizes 10000 50000] [--ranks 1 2] [--t-frac 0.4]

Scene: n equal basalt spheres (r = 100 m) at random, without overlaps, in a ball at filling
factor 0.1, at rest; run from t = 0 to t_frac times the free-fall time with the driver's adaptive
step (since issue 8: 0.2 sqrt(r/|a|) <= 10 s; the stored results used the former 0.05 min(sqrt(r^3/(G m)),
r/|v|) and the list search), 50 steps per chunk. Particle-steps counts the live
spheres of each chunk (mean of its start and end counts: merging removes spheres as it goes)
times its steps; the
time is the wall time of the LAMMPS runs only (not the set-up of the scene, not the Python
clean-ups between chunks, which are reported apart). Gravity: theta 0.5 with monopoles
("order 0", as the REBOUND anchor) and with octupoles ("order 3", the fix's default).
Results go to benchmarks/results/nbody_throughput.json. Compare with shared ANCHORS.md (REBOUND, 1 thread,
tree gravity theta 0.5 monopole + tree collision search + merging: ~1e5 particle-steps/s at 10k,
7e4 at 50k), keeping in mind that the machines are shared and noisy.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
sys.path.insert(0, REPO)

G, RHO, R = 6.674e-11, 2700.0, 100.0
FILL = 0.1


def worker(n, order, t_frac, out):
    from mpi4py import MPI

    from pyrotsph.phases.nbody import cold_cloud, run_reaccumulation

    Rc = R * (n / FILL) ** (1 / 3)
    s = cold_cloud(n, Rc, R, RHO, seed=1)
    tff = np.pi / 2 * np.sqrt(Rc**3 / (2 * G * s.mass))
    t0 = time.perf_counter()
    res = run_reaccumulation(s, t_frac * tff, gravity="tree", theta=0.5, order=order, chunk=50)
    total = time.perf_counter() - t0
    # spheres alive during a chunk: the mean of its start and end counts (merging removes them)
    psteps = sum(0.5 * (h["n_start"] + h["n"]) * h["steps"] for h in res.history)
    if MPI.COMM_WORLD.rank == 0:
        rec = dict(n=n, ranks=MPI.COMM_WORLD.size, order=order, theta=0.5, t_end_s=t_frac * tff, t_ff_s=tff,
                   steps=res.steps, chunks=res.chunks, n_end=len(res.spheres),
                   largest_mass_fraction=float(res.spheres.m.max() / s.mass),
                   merges=res.counters["merges"], bounces=res.counters["bounces"],
                   particle_steps=psteps, lammps_wall_s=res.wall, driver_wall_s=total,
                   particle_steps_per_s=psteps / res.wall)
        with open(out, "w") as f:
            json.dump(rec, f)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--sizes", type=int, nargs="+", default=[10000, 50000])
    ap.add_argument("--ranks", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--orders", type=int, nargs="+", default=[0, 3])
    ap.add_argument("--t-frac", type=float, default=0.4)
    ap.add_argument("--worker", nargs=4, metavar=("N", "ORDER", "TFRAC", "OUT"))
    args = ap.parse_args()
    if args.worker:
        n, order, tf, out = args.worker
        worker(int(n), int(order), float(tf), out)
        return
    mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
    runs = []
    for n in args.sizes:
        for order in args.orders:
            for np_ in args.ranks:
                out = os.path.join(HERE, "results", f"_nbody_{n}_{order}_{np_}.json")
                cmd = [mpirun, "-np", str(np_), sys.executable, os.path.abspath(__file__), "--worker", str(n),
                       str(order), str(args.t_frac), out]
                subprocess.run(cmd, check=True)
                with open(out) as f:
                    rec = json.load(f)
                os.remove(out)
                print(f"n={n:6d} order={order} ranks={np_}: {rec['steps']} steps, {rec['n']} -> {rec['n_end']} spheres, "
                      f"{rec['particle_steps_per_s']:.3g} particle-steps/s (LAMMPS {rec['lammps_wall_s']:.1f} s, "
                      f"driver {rec['driver_wall_s']:.1f} s)", flush=True)
                runs.append(rec)
    res = dict(benchmark="cold-cloud collapse, tree gravity + merging (pyrotsph.phases.nbody.run_reaccumulation)",
               machine=platform.node(), cpus=os.cpu_count(), date=time.strftime("%Y-%m-%d %H:%M"),
               scene=dict(sphere_radius_m=R, density=RHO, filling_factor=FILL, seed=1),
               anchor="REBOUND, 1 thread, theta 0.5 monopole: ~1e5 particle-steps/s at 10k, 7e4 at 50k",
               runs=runs)
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "nbody_throughput.json"), "w") as f:
        json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
