"""Throughput of the solid-SPH core: particle-steps per second at ~10k and ~40k particles on 1
and 2 MPI ranks, for the full solid model, hydro only, and with optional terms off.

    python benchmarks/bench_sph.py [--quick]          (runs mpirun itself)
Results: benchmarks/results/sph.json (N, ranks, steps, wall time, particle-steps/s).
Compare with OpenSPH (shared/ANCHORS.md): 2.4e5 (10k, 1 thread), 4.3e5 (10k, 2 threads),
4.4e5 (40k, 2 threads) particle-steps/s for its full impact set-up (which also has gravity).
"""
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
WORKER = r'''
import sys, time, json
import numpy as np
from mpi4py import MPI
import pyrotsph
from pyrotsph.particles import sphere
from pyrotsph.engine.sph_setup import setup_sph
n, steps, variant, data = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4]
variants = {
    "full": {},
    "full+balsara+astress": {"balsara": True, "astress": (0.04, 4)},
    "hydro": {"strength": False},
    "no-correction": {"correction": False},
    "no-av": {"av": "off"},
    "minimal": {"strength": False, "correction": False, "av": "off"},
}
R = 5000.0
p = sphere(R, n, 2700.0)
omega = 2 * np.pi / (3 * 3600.0)
p.v[:, 0], p.v[:, 1] = -omega * p.x[:, 1], omega * p.x[:, 0]
# a radial compression pulse so that stress, AV and the EOS all work
r = np.linalg.norm(p.x, axis=1)
p.v -= (5.0 * np.exp(-((r - 0.5 * R) / (0.1 * R)) ** 2) / np.maximum(r, 1.0))[:, None] * p.x
lmp = pyrotsph.new_lammps()
setup_sph(lmp, p, [-2 * R] * 3, [2 * R] * 3, pair=variants[variant], datafile=data)
lmp.command("run 3")
MPI.COMM_WORLD.Barrier()
t0 = time.perf_counter()
lmp.command(f"run {steps}")
MPI.COMM_WORLD.Barrier()
wall = time.perf_counter() - t0
if MPI.COMM_WORLD.rank == 0:
    print("RESULT", json.dumps({"N": len(p), "ranks": MPI.COMM_WORLD.size, "steps": steps,
                                "variant": variant, "wall_s": wall,
                                "particle_steps_per_s": len(p) * steps / wall}))
'''


def run(n, ranks, steps, variant):
    worker = os.path.join(HERE, "results", "_sph_worker.py")
    with open(worker, "w") as f:
        f.write(WORKER)
    data = os.path.join(HERE, "results", f"_sph_{n}.data")
    bindir = os.path.dirname(sys.executable)
    cmd = [os.path.join(bindir, "mpirun"), "-np", str(ranks), sys.executable, worker, str(n), str(steps), variant, data]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    line = [l for l in out.splitlines() if l.startswith("RESULT")][0]
    return json.loads(line[7:])


def main():
    quick = "--quick" in sys.argv
    rows = []
    sizes = [(10000, 30), (40000, 10)] if not quick else [(10000, 10)]
    for n, steps in sizes:
        for variant in ["full", "full+balsara+astress", "hydro", "no-correction", "no-av", "minimal"]:
            for ranks in (1, 2):
                if variant not in ("full", "hydro") and ranks == 2:
                    continue
                r = run(n, ranks, steps, variant)
                rows.append(r)
                print(f"N={r['N']:6d} ranks={ranks} {variant:22s} steps={steps:3d} wall={r['wall_s']:7.2f} s "
                      f"-> {r['particle_steps_per_s']:.3g} particle-steps/s", flush=True)
    with open(os.path.join(HERE, "results", "sph.json"), "w") as f:
        json.dump({"machine": os.uname().nodename, "date": time.strftime("%Y-%m-%d"), "results": rows}, f, indent=1)


if __name__ == "__main__":
    main()
