"""Benchmark: a real hand-off (the method's default scene, 10 km basalt target, 10k SPH particles)
reaccumulated with hard spheres (fix rotsph/merge, the method) and with granular contacts (pair
granular, aggregates) for the same simulated time.

    python benchmarks/bench_granular_handoff.py --data out/paper10k/nbody/nbody_start.data \
        [--t 600] [--vmax 2] [--max-overlap 0.03] [--steps-per-contact 15]

The data file is the N-body start of a finished run (``<output.dir>/nbody/nbody_start.data``: the
hand-off spheres of Eq. 18 at the end of the SPH phase). Subset: the spheres moving slower than
``vmax`` times the target's escape speed sqrt(2 G M / R_t) relative to the centre of mass (the
fast ejecta escape in either mode and, in granular mode, their speed would cap the step at
0.05 r / |v|). Both modes run this subset for ``t`` seconds, tree gravity theta 0.5, escape radius
20 R_t, the scene's defaults otherwise (hard: f_v 4, f_w 1, e_n 0.5, overlap pass; granular: the
basalt defaults except ``max_overlap`` and ``steps_per_contact``, which set the step). Reports wall
time, steps, largest remnant mass, spin period, shape (DEEVE axis ratios; a sphere in hard mode),
number of fragments; writes benchmarks/results/granular_handoff.json and
granular_handoff_lr.png (the granular largest remnant, 3 projections). One rank.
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
sys.path.insert(0, HERE)

G, R_T = 6.674e-11, 5000.0


def read_nbody_data(path):
    """Spheres from a write_nbody_data file (Atoms: id type diameter density x y z; Velocities)."""
    from pyrotsph.phases.handoff import Spheres

    lines = open(path).read().split("\n")
    ia, iv = lines.index("Atoms # sphere"), lines.index("Velocities")
    A = np.loadtxt([ln for ln in lines[ia + 1:iv] if ln.strip()])
    V = np.loadtxt([ln for ln in lines[iv + 1:] if ln.strip()])
    A, V = A[np.argsort(A[:, 0])], V[np.argsort(V[:, 0])]
    assert np.array_equal(A[:, 0], V[:, 0])
    r = 0.5 * A[:, 2]
    return Spheres(x=A[:, 4:7], v=V[:, 1:4], m=A[:, 3] * 4.0 / 3.0 * np.pi * r**3, r=r, omega=V[:, 4:7],
                   id=A[:, 0].astype(int), type=A[:, 1].astype(int))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--data", default=os.path.join(os.path.dirname(HERE), "out", "paper10k", "nbody", "nbody_start.data"))
    ap.add_argument("--t", type=float, default=600.0)
    ap.add_argument("--vmax", type=float, default=2.0)
    ap.add_argument("--max-overlap", type=float, default=0.03)
    ap.add_argument("--steps-per-contact", type=float, default=15.0)
    ap.add_argument("--hard-only", action="store_true", help="re-run the hard mode into an existing JSON")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "granular_handoff"))
    a = ap.parse_args()
    from mpi4py import MPI

    from bench_granular import _join, lr_png
    from pyrotsph import family
    from pyrotsph.family.aggregates import aggregates
    from pyrotsph.phases.granular import design, run_granular, separate
    from pyrotsph.phases.nbody import run_reaccumulation
    from pyrotsph.scene import Granular, Reaccumulation

    rank = MPI.COMM_WORLD.rank
    full = read_nbody_data(a.data)
    vc = full.momentum / full.mass
    v_esc = math.sqrt(2 * G * full.mass / R_T)
    keep = np.linalg.norm(full.v - vc, axis=1) < a.vmax * v_esc
    s = full.take(keep)
    re = Reaccumulation()
    g = Granular(max_overlap=a.max_overlap, steps_per_contact=a.steps_per_contact)
    des = design(separate(s), g)
    out = {"data": os.path.relpath(a.data, os.path.dirname(HERE)), "spheres_handoff": len(full),
           "mass_handoff_kg": full.mass, "subset": f"|v - v_cm| < {a.vmax:g} v_esc (v_esc = {v_esc:.4g} m/s)",
           "spheres": len(s), "mass_kg": s.mass, "mass_fraction_of_handoff": s.mass / full.mass,
           "t_sim_s": a.t, "ranks": MPI.COMM_WORLD.size, "machine": platform.node(),
           "date": time.strftime("%Y-%m-%d %H:%M"),
           "granular_settings": {"max_overlap": g.max_overlap, "steps_per_contact": g.steps_per_contact,
                                 "others": "scene defaults (basalt boulders)"},
           "design": des}
    R_esc = re.escape_radius * R_T

    def bodies_summary(fr, M):
        w = float(np.linalg.norm(fr.spin[0]))
        return {"lr_mass_fraction": fr.mass[0] / M, "lr_mass_kg": fr.mass[0],
                "lr_period_h": 2 * math.pi / w / 3600 if w else None, "fragments": len(fr)}

    t0 = time.perf_counter()
    hard = run_reaccumulation(s, a.t, theta=re.theta, merge={"f_v": re.merge_speed_factor, "f_w": re.merge_spin_factor,
                                                             "normal": re.restitution_n, "tangential": re.restitution_t,
                                                             "overlap": re.overlap},
                              dt_factor=re.dt_factor, dt_max=re.dt_max, escape_radius=R_esc, progress=False)
    w_hard = time.perf_counter() - t0
    allh = [hard.spheres] + ([hard.escaped.spheres()] if len(hard.escaped) else [])
    h = _join(allh)
    fr = family.fragments(h.m, h.x, h.v, radius=h.r, omega=h.omega)
    ah, _ = aggregates(h.m, h.x, h.v, h.r, h.omega)  # touching/overlapping spheres as one body
    wa = float(np.linalg.norm(ah.spin[0]))
    out["hard"] = {"wall_s": w_hard, "lammps_wall_s": hard.wall, "steps": hard.steps, **bodies_summary(fr, s.mass),
                   "lr_axis_ratios": [1.0, 1.0], "lr_shape": "a sphere (mergers are spheres)",
                   "escaped": len(hard.escaped), "counters": hard.counters,
                   "as_aggregates": {"note": "the same spheres grouped by contact (pyrotsph.family.aggregates): the "
                                             "cluster of spheres not yet merged into the largest one",
                                     "lr_mass_fraction": ah.mass[0] / s.mass, "lr_members": int(ah.n_members[0]),
                                     "lr_period_h": 2 * math.pi / wa / 3600 if wa else None,
                                     "lr_axis_ratios": ah.axis_ratios[0].tolist(), "bodies": len(ah)}}
    if rank == 0:
        print(json.dumps(family._jsonable(out["hard"]), indent=1), flush=True)

    if a.hard_only:  # re-run the hard mode only, keep the granular results of the JSON
        if rank == 0:
            with open(a.out + ".json") as fh:
                old = json.load(fh)
            old["hard"] = family._jsonable(out["hard"])
            old["cost_ratio_granular_over_hard"] = old["granular"]["wall_s"] / w_hard
            with open(a.out + ".json", "w") as fh:
                json.dump(old, fh, indent=1)
        return
    t0 = time.perf_counter()
    gran = run_granular(s, a.t, granular=g, theta=re.theta, escape_radius=R_esc,
                        callback=(lambda hh, lmp: print(hh, flush=True)) if rank == 0 else None)
    w_gran = time.perf_counter() - t0
    allg = [gran.spheres] + ([gran.escaped.spheres()] if len(gran.escaped) else [])
    gg = _join(allg)
    agg, frg = aggregates(gg.m, gg.x, gg.v, gg.r, gg.omega)
    out["granular"] = {"wall_s": w_gran, "lammps_wall_s": gran.wall, "steps": gran.steps, **bodies_summary(frg, s.mass),
                       "lr_axis_ratios": agg.axis_ratios[0].tolist(), "lr_semi_axes_m": agg.semi_axes[0].tolist(),
                       "lr_bulk_density": agg.bulk_density[0], "lr_grain_density": agg.grain_density[0],
                       "lr_porosity": agg.porosity[0], "lr_members": int(agg.n_members[0]),
                       "escaped": len(gran.escaped), "max_overlap_seen": gran.counters["max_overlap"],
                       "energy_initial": gran.counters["energy_initial"], "energy_final": gran.history[-1]["energy"],
                       "mean_dt_s": a.t / max(gran.steps, 1)}
    out["cost_ratio_granular_over_hard"] = w_gran / w_hard
    if rank == 0:
        os.makedirs(os.path.dirname(a.out), exist_ok=True)
        lr_png(a.out + "_lr.png", gg, agg.labels)
        with open(a.out + ".json", "w") as fh:
            json.dump(family._jsonable(out), fh, indent=1)
        print(json.dumps(family._jsonable(out), indent=1))


if __name__ == "__main__":
    main()
