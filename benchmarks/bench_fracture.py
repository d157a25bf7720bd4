"""Cost of the fracture model: Weibull flaw assignment and damage growth.

    python benchmarks/bench_fracture.py [--quick]          (runs mpirun itself)

1. Flaw assignment, N = 1e5 and 1e6: the draw alone (fracture::draw_flaws through ctypes, 1
   thread) and fix rotsph/flaws in LAMMPS on 1 and 2 ranks (gather IDs, sort, draw, scatter;
   the fix's own timer, vector element 8).
2. Fracture on vs off: a 10k-particle basalt sphere (R = 5 km) for 30 steps, particle-steps/s,
   (a) with a compression pulse (most particles intact, some in tension) and (b) pulled apart
   (v = 2e-3/s r: every particle above its thresholds, cracking during the whole measurement);
   `fracture no` vs `fracture yes` with fix rotsph/flaws.
Results: benchmarks/results/fracture.json.
"""
import json
import os
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results")

FLAWS_WORKER = r'''
import sys, json
from mpi4py import MPI
import pyrotsph
n = int(sys.argv[1])
side = round(n ** (1 / 3))
lmp = pyrotsph.new_lammps()
# a simple cubic block made by LAMMPS (no data file); tiny h so that the one force evaluation of
# `run 0` has no neighbours: only the assignment is measured
for c in ["units si", "atom_style sphere", "atom_modify map array", "newton off", "boundary f f f",
          "atom_modify sort 0 0.0", "lattice sc 1.0", f"region b block 0 {side} 0 {side} 0 {side}", "create_box 1 b",
          "create_atoms 1 region b", "set group all diameter 0.01", "set group all mass 2700.0",
          "pair_style rotsph/solid", "pair_coeff * * basalt", "neighbor 0.5 bin",
          "fix flaws all rotsph/flaws seed 1", "fix int all rotsph/integrate", "timestep 1e-6"]:
    lmp.command(c)
t0 = MPI.Wtime()
lmp.command("run 0")
wall = MPI.Wtime() - t0
if MPI.COMM_WORLD.rank == 0:
    print("RESULT", json.dumps({"N": int(lmp.get_natoms()), "ranks": MPI.COMM_WORLD.size,
                                "flaws": lmp.extract_fix("flaws", 0, 1, 0),
                                "assign_s": lmp.extract_fix("flaws", 0, 1, 7),
                                "run0_wall_s": wall}))
'''

STEP_WORKER = r'''
import sys, time, json
import numpy as np
from mpi4py import MPI
import pyrotsph
from pyrotsph.particles import sphere
from pyrotsph.engine.sph_setup import setup_sph, gather
n, steps, case, frac, data = int(sys.argv[1]), int(sys.argv[2]), sys.argv[3], sys.argv[4] == "yes", sys.argv[5]
R = 5000.0
p = sphere(R, n, 2700.0)
r = np.linalg.norm(p.x, axis=1)
if case == "pulse":
    p.v -= (5.0 * np.exp(-((r - 0.5 * R) / (0.1 * R)) ** 2) / np.maximum(r, 1.0))[:, None] * p.x
else:  # pulled apart
    p.v = 2e-3 * p.x
lmp = pyrotsph.new_lammps()
setup_sph(lmp, p, [-2 * R] * 3, [2 * R] * 3, pair={"fracture": frac}, datafile=data)
lmp.command("fix flaws all rotsph/flaws seed 1")
lmp.command("run 3")
MPI.COMM_WORLD.Barrier()
t0 = time.perf_counter()
lmp.command(f"run {steps}")
MPI.COMM_WORLD.Barrier()
wall = time.perf_counter() - t0
D = gather(lmp, "d_D")
ds = gather(lmp, "d_dD13")
if MPI.COMM_WORLD.rank == 0:
    print("RESULT", json.dumps({"N": len(p), "ranks": MPI.COMM_WORLD.size, "steps": steps,
                                "case": case, "fracture": frac, "wall_s": wall,
                                "particle_steps_per_s": len(p) * steps / wall,
                                "mean_D_end": float(D.mean()),
                                "cracking_fraction_end": float(np.mean(ds > 0))}))
'''


def mpirun(worker_src, name, ranks, *args):
    worker = os.path.join(RESULTS, name)
    with open(worker, "w") as f:
        f.write(worker_src)
    bindir = os.path.dirname(sys.executable)
    cmd = [os.path.join(bindir, "mpirun"), "-np", str(ranks), sys.executable, worker, *map(str, args)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout
    line = [l for l in out.splitlines() if l.startswith("RESULT")][0]
    return json.loads(line[7:])


def draw_alone(n):
    """fracture::draw_flaws through the plugin's C entry point, best of 3."""
    import ctypes

    import numpy as np

    import pyrotsph

    lmp = pyrotsph.new_lammps()
    lib = ctypes.CDLL(pyrotsph.plugin_path())
    dp = np.ctypeslib.ndpointer(np.float64, flags="C_CONTIGUOUS")
    ip = np.ctypeslib.ndpointer(np.int32, flags="C_CONTIGUOUS")
    lib.pyrotsph_draw_flaws.restype = ctypes.c_longlong
    lib.pyrotsph_draw_flaws.argtypes = [ctypes.c_longlong, ctypes.c_ulonglong, ctypes.c_double,
                                        ctypes.c_double, ctypes.c_double, ip, dp, dp]
    c, a, b = np.zeros(n, np.int32), np.zeros(n), np.zeros(n)
    best, total = 1e30, 0
    for seed in (1, 2, 3):
        t0 = time.perf_counter()
        total = lib.pyrotsph_draw_flaws(n, seed, 4e35, 9.0, 1e9, c, a, b)
        best = min(best, time.perf_counter() - t0)
    lmp.close()
    return {"N": n, "flaws": int(total), "draw_s": best, "flaws_per_s": total / best}


def main():
    quick = "--quick" in sys.argv
    os.makedirs(RESULTS, exist_ok=True)
    out = {"machine": os.uname().nodename, "cpu_count": os.cpu_count(),
           "load_average_1_5_15min": list(os.getloadavg()), "date": time.strftime("%Y-%m-%d %H:%M"),
           "draw": [], "fix_assign": [], "steps": []}
    sizes = [100000] if quick else [100000, 1000000]
    for n in sizes:
        r = draw_alone(n)
        out["draw"].append(r)
        print(f"draw alone   N={n:8d}: {r['flaws']} flaws in {r['draw_s']:.3f} s", flush=True)
    for n in sizes:
        for ranks in (1, 2):
            r = mpirun(FLAWS_WORKER, "_flaws_worker.py", ranks, n)
            out["fix_assign"].append(r)
            print(f"fix assign   N={r['N']:8d} ranks={ranks}: {r['flaws']:.0f} flaws in {r['assign_s']:.3f} s "
                  f"(run 0 total {r['run0_wall_s']:.2f} s)", flush=True)
    n, steps = (10000, 10) if quick else (10000, 30)
    data = os.path.join(RESULTS, "_frac_10k.data")
    # the machine is shared and noisy (+-10 %): off and on alternate, best of `reps` each
    reps = 1 if quick else 3
    for case in ("pulse", "pulled"):
        best = {}
        for _ in range(reps):
            for frac in ("no", "yes"):
                r = mpirun(STEP_WORKER, "_frac_worker.py", 1, n, steps, case, frac, data)
                if frac not in best or r["particle_steps_per_s"] > best[frac]["particle_steps_per_s"]:
                    best[frac] = r
        for frac in ("no", "yes"):
            r = best[frac]
            r["repeats"] = reps
            out["steps"].append(r)
            print(f"steps N={r['N']} {case:6s} fracture {frac:3s}: {r['particle_steps_per_s']:.4g} "
                  f"particle-steps/s, best of {reps} (mean D at end {r['mean_D_end']:.3g}, cracking "
                  f"{r['cracking_fraction_end']:.2f})", flush=True)
    for case in ("pulse", "pulled"):
        off = [r for r in out["steps"] if r["case"] == case and not r["fracture"]][0]
        on = [r for r in out["steps"] if r["case"] == case and r["fracture"]][0]
        out[f"cost_ratio_on_over_off_{case}"] = off["particle_steps_per_s"] / on["particle_steps_per_s"]
    with open(os.path.join(RESULTS, "fracture.json"), "w") as f:
        json.dump(out, f, indent=1)
    print(json.dumps({k: v for k, v in out.items() if k.startswith("cost")}))


if __name__ == "__main__":
    main()
