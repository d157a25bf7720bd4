"""Step-convergence study of the N-body phase: one run of pyrotsph.phases.nbody.run_reaccumulation from a
hand-off (the synthetic 20k `fragment_cloud`, P = 3 h; `paper10k`, the real 10k hand-off of the
paper scene in tests/data (float32-rounded); or a LAMMPS data file of a hand-off written by
`pyrotsph run`, <out>/nbody/nbody_start.data), with the step cap dt_max (dt_factor scaled with it, so the whole step
is halved), an optional tiny perturbation of the positions (chaos test) and merge options.

    python benchmarks/nbody_step_study.py --scene synthetic|PATH.data --dt-max 10 --days 5 \
        [--perturb 1e-6 --seed 2] [--merge overlap=pass] --out OUT.json
"""
from __future__ import annotations

import argparse
import json
import os
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def read_nbody_data(path):
    from pyrotsph.phases.handoff import Spheres

    with open(path) as f:
        lines = f.read().splitlines()
    ia = lines.index("Atoms # sphere")
    iv = lines.index("Velocities")
    A = np.array([l.split() for l in lines[ia + 2:iv] if l.strip()], float)
    V = np.array([l.split() for l in lines[iv + 2:] if l.strip()], float)
    A = A[np.argsort(A[:, 0])]
    V = V[np.argsort(V[:, 0])]
    r = 0.5 * A[:, 2]
    m = A[:, 3] * 4.0 / 3.0 * np.pi * r**3
    return Spheres(x=A[:, 4:7], v=V[:, 1:4], m=m, r=r, omega=V[:, 4:7], id=A[:, 0].astype(int), type=A[:, 1].astype(int))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--scene", default="synthetic")
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--dt-max", type=float, default=10.0)
    ap.add_argument("--days", type=float, default=5.0)
    ap.add_argument("--perturb", type=float, default=0.0, help="rms position perturbation [m]")
    ap.add_argument("--seed", type=int, default=2)
    ap.add_argument("--merge", nargs="*", default=[])
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    from mpi4py import MPI

    from pyrotsph.phases.handoff import Spheres
    from pyrotsph.phases.nbody import fragment_cloud, run_reaccumulation

    if a.scene == "synthetic":
        s = fragment_cloud(a.n, 5000.0, period_h=3.0, seed=1)
        R_t = 5000.0
    elif a.scene == "paper10k":  # the test's copy of the real hand-off (float32-rounded)
        d = np.load(os.path.join(HERE, "..", "tests", "data", "paper10k_handoff.npz"))
        s = Spheres(x=d["x"].astype(float), v=d["v"].astype(float), m=d["m"].astype(float),
                    r=d["r"].astype(float), type=d["type"].astype(int))
        R_t = 5000.0
    else:
        s = read_nbody_data(a.scene)
        R_t = 5000.0
    if a.perturb > 0:
        s.x = s.x + np.random.default_rng(a.seed).normal(scale=a.perturb, size=s.x.shape)
    merge = dict(f_v=4.0, f_w=1.0, normal=0.5, tangential=1.0, overlap="pass")
    for kv in a.merge:
        k, v = kv.split("=")
        for conv in (int, float, str):
            try:
                merge[k] = conv(v)
                break
            except ValueError:
                pass
    t0 = time.perf_counter()
    res = run_reaccumulation(s, a.days * 86400.0, merge=merge, escape_radius=20 * R_t,
                             dt_max=a.dt_max, dt_factor=0.2 * a.dt_max / 10.0)
    wall = time.perf_counter() - t0
    if MPI.COMM_WORLD.rank == 0:
        M = s.mass
        h = res.history
        rec = dict(scene=a.scene, n=len(s), dt_max=a.dt_max, days=a.days, perturb=a.perturb, seed=a.seed, merge=merge,
                   M_LR=float(res.spheres.m.max() / M), bound=float(res.spheres.mass / M), n_end=len(res.spheres),
                   escaped=len(res.escaped), steps=res.steps, wall=wall, lammps_wall=res.wall,
                   mass_budget_error=res.mass_budget_error, counters=res.counters,
                   history=[(x["t"], x["n"], x["largest_mass"] / M) for i, x in enumerate(h)
                            if x["t"] < 2e4 or i % max(1, len(h) // 200) == 0])
        with open(a.out, "w") as f:
            json.dump(rec, f, indent=1)
        print(a.out, "M_LR", rec["M_LR"], "bound", rec["bound"], "n", rec["n_end"], "wall", wall, flush=True)


if __name__ == "__main__":
    main()
