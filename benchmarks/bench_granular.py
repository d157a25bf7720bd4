"""Benchmark: a hand-off-like cloud reaccumulated with hard spheres (merge/bounce, fix rotsph/merge)
and with granular contacts (pair granular, aggregates) for the same simulated time.

    python benchmarks/bench_granular.py [--n 6] [--t 1500] [--spread 0.6]

Scene: a basalt ball of 1 km radius as an SPH-like cubic lattice (the lattice points inside the
ball: n^3 candidates -> ~0.52 n^3 particles; volume-equivalent hand-off spheres, Eq. 18) at the
hand-off, its particles moving outwards with a random fraction (uniform 0..``spread``) of the
body's escape speed plus a rigid spin of 0.3 of the critical rate: a disrupted body that partly
reaccumulates. Tree gravity theta 0.5 in both modes; granular with the scene defaults (basalt
boulders, reduced E for 1 % overlaps at the escape speed, t_c / 30 steps). Reports wall time of the
LAMMPS runs, largest remnant mass (a sphere in hard mode, an aggregate of touching spheres in
granular mode), its spin and shape (DEEVE axis ratios), number of fragments; writes
benchmarks/results/granular.json and granular_lr.png (the granular largest remnant, 3 projections).
One rank (2-core machine shared with other jobs: timings good to a factor ~1.5).
"""
from __future__ import annotations

import argparse
import json
import math
import os
import platform
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.dirname(HERE))

G, RHO, R = 6.674e-11, 2700.0, 1000.0


def scene(n, spread, seed=4):
    from pyrotsph.phases.handoff import handoff

    g = (np.arange(n) - (n - 1) / 2) * (2 * R / n)
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    x = x[np.linalg.norm(x, axis=1) <= R]
    dx = 2 * R / n
    m = np.full(len(x), RHO * dx**3)
    M = m.sum()
    v_esc = math.sqrt(2 * G * M / R)
    rng = np.random.default_rng(seed)
    rhat = x / np.maximum(np.linalg.norm(x, axis=1), 1e-9)[:, None]
    w_crit = math.sqrt(4 / 3 * math.pi * G * RHO)
    v = rhat * (spread * v_esc * rng.uniform(0, 1, len(x)))[:, None] + np.cross([0, 0, 0.3 * w_crit], x)
    return handoff({"x": x, "v": v, "m": m, "rho": np.full(len(x), RHO)}).spheres, v_esc


def lr_png(path, s, labels):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Circle

    sel = labels == 0
    x, r = s.x[sel] - s.x[sel].mean(0), s.r[sel]
    fig, axs = plt.subplots(1, 3, figsize=(12, 4.2))
    for ax, (i, j), name in zip(axs, [(0, 1), (0, 2), (1, 2)], ["x-y", "x-z", "y-z"]):
        for p, rr in zip(x, r):
            ax.add_patch(Circle((p[i], p[j]), rr, fc="tab:brown", ec="k", lw=0.3, alpha=0.6))
        lim = float(np.max(np.abs(x)) + r.max()) * 1.05
        ax.set_xlim(-lim, lim), ax.set_ylim(-lim, lim), ax.set_aspect("equal")
        ax.set_title(f"{name} [m]")
    fig.suptitle(f"granular largest remnant: {sel.sum()} spheres")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=8)
    ap.add_argument("--t", type=float, default=1500.0)
    ap.add_argument("--spread", type=float, default=0.6)
    a = ap.parse_args()
    from pyrotsph.family.aggregates import aggregates
    from pyrotsph.phases.granular import run_granular
    from pyrotsph.phases.nbody import run_reaccumulation

    s, v_esc = scene(a.n, a.spread)
    out = {"n_spheres": len(s), "t_sim_s": a.t, "v_esc_m_s": v_esc, "ranks": 1, "machine": platform.node(),
           "date": time.strftime("%Y-%m-%d %H:%M")}
    t0 = time.perf_counter()
    hard = run_reaccumulation(s, a.t, gravity="tree")
    w_hard = time.perf_counter() - t0
    f = hard.spheres.take(slice(None))
    allh = [f] + ([hard.escaped.spheres()] if len(hard.escaped) else [])
    from pyrotsph import family

    m = np.concatenate([p.m for p in allh])
    fr = family.fragments(m, np.concatenate([p.x for p in allh]), np.concatenate([p.v for p in allh]),
                          radius=np.concatenate([p.r for p in allh]), omega=np.concatenate([p.omega for p in allh]))
    out["hard"] = {"wall_s": w_hard, "lammps_wall_s": hard.wall, "steps": hard.steps, "lr_mass_fraction": fr.mass[0] / s.mass,
                   "lr_period_h": 2 * math.pi / np.linalg.norm(fr.spin[0]) / 3600 if np.linalg.norm(fr.spin[0]) else None,
                   "lr_axis_ratios": [1.0, 1.0], "fragments": len(fr), "counters": hard.counters}
    t0 = time.perf_counter()
    gran = run_granular(s, a.t, gravity="tree")
    w_gran = time.perf_counter() - t0
    g = gran.spheres
    allg = [g] + ([gran.escaped.spheres()] if len(gran.escaped) else [])
    cat = lambda k: np.concatenate([getattr(p, k) for p in allg])
    agg, frg = aggregates(cat("m"), cat("x"), cat("v"), cat("r"), cat("omega"))
    w = np.linalg.norm(agg.spin[0])
    out["granular"] = {"wall_s": w_gran, "lammps_wall_s": gran.wall, "steps": gran.steps,
                       "lr_mass_fraction": agg.mass[0] / s.mass, "lr_period_h": 2 * math.pi / w / 3600 if w else None,
                       "lr_axis_ratios": agg.axis_ratios[0].tolist(), "lr_bulk_density": agg.bulk_density[0],
                       "lr_porosity": agg.porosity[0], "lr_members": int(agg.n_members[0]), "fragments": len(agg),
                       "design": {k: gran.counters[k] for k in ("youngs_modulus", "design_speed", "contact_time",
                                                                 "dt_contact", "max_overlap")},
                       "energy_initial": gran.counters["energy_initial"], "energy_final": gran.history[-1]["energy"]}
    res = os.path.join(HERE, "results")
    os.makedirs(res, exist_ok=True)
    lr_png(os.path.join(res, "granular_lr.png"), _join(allg), agg.labels)
    with open(os.path.join(res, "granular.json"), "w") as fh:
        json.dump(family._jsonable(out), fh, indent=1)
    print(json.dumps(family._jsonable(out), indent=1))


def _join(parts):
    from pyrotsph.phases.handoff import Spheres

    c = lambda k: np.concatenate([getattr(p, k) for p in parts])
    return Spheres(x=c("x"), v=c("v"), m=c("m"), r=c("r"), omega=c("omega"), id=np.arange(1, len(c("m")) + 1))


if __name__ == "__main__":
    main()
