"""Step convergence of the N-body phase as an ensemble (issue 8): the paper scene's real 10k hand-off
(tests/data/paper10k_handoff.npz; see tests/phases/test_nbody_step.py) run for T seconds at the step cap
dt_max = 10 s and 5 s (dt_factor scaled with it, so the whole step is halved), unperturbed (seed 0)
and with every position moved by 1e-6 m rms (seeds 1..K; --perturb sets it), so that the effect of the step can be told
from the chaos of an N-body system with merging.

    .venv/bin/python benchmarks/nbody_step_ensemble.py --T 7200 --seeds 4 [--label NAME]
    .venv/bin/python benchmarks/nbody_step_ensemble.py --table

Rows (one per run) are appended to benchmarks/results/nbody_step_ensemble.json; --table prints the
mean and spread of M_LR/M and the bound mass per (label, T, dt_max).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
RESULTS = os.path.join(HERE, "results", "nbody_step_ensemble.json")
R_TARGET = 5000.0  # [m]


def handoff(perturb: float, seed: int):
    from pyrotsph.phases.handoff import Spheres

    d = np.load(os.path.join(HERE, "..", "tests", "data", "paper10k_handoff.npz"))
    x = d["x"].astype(float)
    if perturb > 0:
        x = x + np.random.default_rng(seed).normal(0.0, perturb / np.sqrt(3.0), x.shape)
    return Spheres(x=x, v=d["v"].astype(float), m=d["m"].astype(float), r=d["r"].astype(float),
                   type=d["type"].astype(int))


def one(dt_max: float, T: float, seed: int, perturb: float = 1e-6) -> dict:
    from pyrotsph.phases.nbody import run_reaccumulation

    p = perturb if seed > 0 else 0.0
    s = handoff(p, seed)
    t0 = time.time()
    r = run_reaccumulation(s, T, merge=dict(f_v=4.0, f_w=1.0, normal=0.5, tangential=1.0, overlap="pass"),
                           dt_max=dt_max, dt_factor=0.2 * dt_max / 10.0, escape_radius=20 * R_TARGET,
                           chunk=int(max(1, min(500, 300 / dt_max))))  # a chunk is 300 s at either step
    return dict(T=T, dt_max=dt_max, seed=seed, perturb=p, steps=r.steps, left=len(r.spheres),
                m_lr=float(r.spheres.m.max() / s.mass), bound=float(r.spheres.mass / s.mass),
                budget=float(r.mass_budget_error), wall_s=time.time() - t0,
                **{k: r.counters[k] for k in ("merges", "overlap_merges", "bounces", "passes", "deferred")},
                m_lr_history=[(round(h["t"]), round(h["largest_mass"] / s.mass, 5)) for h in r.history])


def table(rows) -> str:
    out = ["| label | T [s] | dt_max [s] | runs | M_LR/M mean | sd | min - max | bound/M mean | wall per run [s] |",
           "|---|---|---|---|---|---|---|---|---|"]
    keys = sorted({(r.get("label", ""), r["T"], r["dt_max"]) for r in rows}, key=lambda k: (k[0], k[1], -k[2]))
    for lab, T, dt in keys:
        g = [r for r in rows if (r.get("label", ""), r["T"], r["dt_max"]) == (lab, T, dt)]
        m = np.array([r["m_lr"] for r in g])
        out.append(f"| {lab} | {T:.0f} | {dt:g} | {len(g)} | {m.mean():.4f} | {m.std(ddof=1) if len(m) > 1 else 0:.4f} | "
                   f"{m.min():.4f} - {m.max():.4f} | {np.mean([r['bound'] for r in g]):.4f} | "
                   f"{np.mean([r['wall_s'] for r in g]):.0f} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--T", type=float, default=7200.0)
    ap.add_argument("--seeds", type=int, default=4, help="seed 0 unperturbed, 1.. perturbed by 1e-6 m")
    ap.add_argument("--dt", type=float, nargs="+", default=[10.0, 5.0])
    ap.add_argument("--label", default="default")
    ap.add_argument("--perturb", type=float, default=1e-6, help="rms position perturbation of seeds >= 1 [m]")
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--table", action="store_true")
    a = ap.parse_args(argv)
    rows = json.load(open(RESULTS)) if os.path.exists(RESULTS) else []
    if a.table:
        print(table(rows))
        return 0
    for seed in range(a.first_seed, a.first_seed + a.seeds):
        for dt in a.dt:
            row = dict(label=a.label, **one(dt, a.T, seed, a.perturb))
            print(json.dumps({k: v for k, v in row.items() if k != "m_lr_history"}), flush=True)
            rows = json.load(open(RESULTS)) if os.path.exists(RESULTS) else []
            rows.append(row)
            with open(RESULTS, "w") as f:  # one row per line
                f.write("[\n" + ",\n".join(json.dumps(r, separators=(",", ":")) for r in rows) + "\n]\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
