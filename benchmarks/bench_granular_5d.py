"""Benchmark (issue 25): the default scene's hand-off reaccumulated for the method's 5 days in
granular or hybrid mode, against the hard-sphere phase on the same hand-off; and the granular
phase on 1 and 2 ranks.

    mpirun -np 2 python benchmarks/bench_granular_5d.py --data OUT/nbody/nbody_start.data \
        [--mode hybrid --until 1800] [--max-overlap 0.03 --steps-per-contact 15] [--ranks-check 60]

The hand-off: ``--data``, the N-body start of a finished hard-mode run of the scene
(``<output.dir>/nbody/nbody_start.data``, the spheres of Eq. 18), or ``--npz`` (x, v, m, r[, type],
as tests/data/paper10k_handoff.npz); ``--subsample N`` keeps the N spheres nearest the centre of
mass (a small try). Length ``--t`` [s], default the method's: 5 days x sqrt(R^3/GM) / basalt's
(nbody.default_length). Modes: "granular" (all granular), "hybrid" (granular until ``--until`` s,
then the aggregates lumped and hard spheres, pyrotsph.phases.hybrid). Settings: the scene's
(tree gravity theta 0.5, escape radius 20 target radii, hard: f_v 4, f_w 1, e_n 0.5, overlap
pass; granular: basalt boulders with ``--max-overlap`` and ``--steps-per-contact``). Reports per
mode the wall time, steps, M_LR / M, the largest remnant's DEEVE axis ratios, bulk density and
porosity (hybrid: of its largest aggregate at the switch), its period, the bodies; writes
``--out``.json (default benchmarks/results/granular_5d.json) and prints a table.

``--ranks-check T``: also a granular run of T seconds whose end state goes to
``--out``_ranks_np<size>.npz; when the other rank count's file is there, the largest
differences in x and v (relative to their ranges) are printed and stored
(``--only-ranks-check``: that run alone, e.g. the 1-rank half).

Checkpoints of the long runs go to ``--workdir`` (default benchmarks/results/granular_5d_work):
a killed benchmark run again continues its granular part.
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

G = 6.674e-11


def fail(field: str, msg: str):
    print(f"pyrotsph: {field}: {msg}", file=sys.stderr)
    sys.exit(2)


def load(a):
    from pyrotsph.phases.handoff import Spheres

    if bool(a.data) == bool(a.npz):
        fail("--data/--npz", "give exactly one hand-off")
    path = a.data or a.npz
    if not os.path.exists(path):
        fail("--data" if a.data else "--npz", f"no such file {path}")
    if a.data:
        from bench_granular_handoff import read_nbody_data

        s = read_nbody_data(path)
    else:
        d = np.load(path)
        s = Spheres(x=d["x"].astype(float), v=d["v"].astype(float), m=d["m"].astype(float), r=d["r"].astype(float),
                    type=d["type"].astype(int) if "type" in d.files else 1)
    if a.subsample:
        if a.subsample < 2 or a.subsample > len(s):
            fail("--subsample", f"between 2 and {len(s)} spheres, got {a.subsample}")
        xc = (s.m[:, None] * s.x).sum(0) / s.mass
        near = np.argsort(np.linalg.norm(s.x - xc, axis=1), kind="stable")[:a.subsample]
        s = s.take(np.sort(near))
    return s


def describe(spheres, escaped, M, *, switch=None) -> dict:
    """M_LR, its shape, porosity and period, the number of bodies (aggregates of touching spheres)."""
    from bench_granular import _join
    from pyrotsph.family.aggregates import aggregates

    s = _join([spheres] + ([escaped.spheres()] if len(escaped) else []))
    agg, _ = aggregates(s.m, s.x, s.v, s.r, s.omega)
    w = float(np.linalg.norm(agg.spin[0]))
    out = {"lr_mass_fraction": float(agg.mass[0] / M), "lr_members": int(agg.n_members[0]),
           "lr_period_h": 2 * math.pi / w / 3600 if w else None, "lr_axis_ratios": agg.axis_ratios[0].tolist(),
           "lr_bulk_density": float(agg.bulk_density[0]), "lr_porosity": float(agg.porosity[0]), "bodies": len(agg)}
    if switch is not None:  # the hybrid: the shape is that of the largest aggregate at the switch
        sw, _ = aggregates(switch.m, switch.x, switch.v, switch.r, switch.omega)
        out.update({"at_switch_lr_mass_fraction": float(sw.mass[0] / M), "lr_axis_ratios": sw.axis_ratios[0].tolist(),
                    "lr_bulk_density": float(sw.bulk_density[0]), "lr_porosity": float(sw.porosity[0]),
                    "shape_from": "the largest aggregate at the switch"})
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--data", help="nbody_start.data of a hard-mode run of the scene")
    ap.add_argument("--npz", help="hand-off spheres as .npz (x, v, m, r[, type])")
    ap.add_argument("--subsample", type=int, default=0, help="keep the N spheres nearest the centre of mass")
    ap.add_argument("--target-radius", type=float, default=5000.0, help="[m] (escape radius = 20 of it)")
    ap.add_argument("--t", type=float, default=None, help="[s]; default nbody.default_length (5 days for basalt)")
    ap.add_argument("--mode", default="hybrid", help="granular or hybrid")
    ap.add_argument("--until", type=float, default=1800.0, help="hybrid: granular until this time [s]")
    ap.add_argument("--max-overlap", type=float, default=0.03)
    ap.add_argument("--steps-per-contact", type=float, default=15.0)
    ap.add_argument("--gravity-reuse", type=float, default=2.0, help="[s] the gravity field held between tree evaluations")
    ap.add_argument("--ranks-check", type=float, default=0.0, help="[s] of granular for the 1- vs 2-rank comparison")
    ap.add_argument("--skip-hard", action="store_true", help="no hard-sphere reference")
    ap.add_argument("--only-ranks-check", action="store_true", help="only the --ranks-check run (e.g. on 1 rank)")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "granular_5d"))
    ap.add_argument("--workdir", default=None)
    a = ap.parse_args()
    if a.mode not in ("granular", "hybrid"):
        fail("--mode", f"granular or hybrid, got {a.mode!r}")
    from mpi4py import MPI

    from pyrotsph import family
    from pyrotsph.phases.granular import design, run_granular, separate
    from pyrotsph.phases.hybrid import run_hybrid
    from pyrotsph.phases.nbody import default_length, run_reaccumulation
    from pyrotsph.scene import Granular, Reaccumulation, SceneError

    comm = MPI.COMM_WORLD
    s = load(a)
    T = float(a.t) if a.t is not None else default_length(s)
    if not T > 0:
        fail("--t", f"must be > 0 s, got {a.t!r}")
    if a.mode == "hybrid" and not a.only_ranks_check and not 0 < a.until < T:
        fail("--until", f"must be in (0, {T:g}) s, got {a.until!r}")
    try:
        g = Granular(max_overlap=a.max_overlap, steps_per_contact=a.steps_per_contact, gravity_reuse=a.gravity_reuse)
        g.validate("granular")
    except SceneError as e:
        print(f"pyrotsph: {e}", file=sys.stderr)
        sys.exit(2)
    re = Reaccumulation()
    R_esc = re.escape_radius * a.target_radius
    hard_kw = dict(merge={"f_v": re.merge_speed_factor, "f_w": re.merge_spin_factor, "normal": re.restitution_n,
                          "tangential": re.restitution_t, "overlap": re.overlap},
                   dt_factor=re.dt_factor, dt_max=re.dt_max)
    work = a.workdir or a.out + "_work"
    uptime = open("/proc/loadavg").read().split()[:3] if os.path.exists("/proc/loadavg") else None
    out = {"handoff": a.data or a.npz, "spheres": len(s), "mass_kg": s.mass, "subsample": a.subsample or None,
           "t_sim_s": T, "t_sim_days": T / 86400, "ranks": comm.size, "machine": platform.node(),
           "date": time.strftime("%Y-%m-%d %H:%M"), "load_at_start": uptime, "mode": a.mode,
           "until_s": a.until if a.mode == "hybrid" else None,
           "granular_settings": {"max_overlap": g.max_overlap, "steps_per_contact": g.steps_per_contact,
                                 "gravity_reuse_s": g.gravity_reuse},
           "design": design(separate(s), g)}
    log = lambda *x: print(*x, flush=True) if comm.rank == 0 else None

    if a.only_ranks_check and not a.ranks_check > 0:
        fail("--only-ranks-check", "needs --ranks-check T > 0")
    t0 = time.perf_counter()
    if a.only_ranks_check:
        pass
    elif a.mode == "hybrid":
        res, sw = run_hybrid(s, T, t_granular=a.until, granular=g, theta=re.theta, escape_radius=R_esc,
                             hard=hard_kw, workdir=work, progress=True)
        desc = describe(res.spheres, res.escaped, s.mass, switch=sw.spheres)
        gsteps = sw.steps
    else:
        res = run_granular(s, T, granular=g, theta=re.theta, escape_radius=R_esc, workdir=work, progress=True,
                           checkpoint=os.path.join(work, "granular_checkpoint.npz"),
                           history=os.path.join(work, "granular_history.csv"))
        desc = describe(res.spheres, res.escaped, s.mass)
        gsteps = res.steps
    w = time.perf_counter() - t0
    if not a.only_ranks_check:
        out[a.mode] = {"wall_s": w, "lammps_wall_s": res.wall, "steps": res.steps, "granular_steps": gsteps,
                       "escaped": len(res.escaped), "mass_budget_error": res.mass_budget_error, **desc}
        log(json.dumps(family._jsonable(out[a.mode]), indent=1))
    if not (a.skip_hard or a.only_ranks_check):
        t0 = time.perf_counter()
        hd = run_reaccumulation(s, T, theta=re.theta, escape_radius=R_esc, progress=True, **hard_kw)
        out["hard"] = {"wall_s": time.perf_counter() - t0, "lammps_wall_s": hd.wall, "steps": hd.steps,
                       "escaped": len(hd.escaped), **describe(hd.spheres, hd.escaped, s.mass),
                       "note": "merged spheres: the shape of the LR is a sphere's; grouped by contact here"}
    if a.ranks_check > 0:
        rc = run_granular(s, a.ranks_check, granular=g, theta=re.theta, escape_radius=R_esc)
        f = rc.spheres
        mine = f"{a.out}_ranks_np{comm.size}.npz"
        if comm.rank == 0:
            np.savez(mine, id=f.id, x=f.x, v=f.v, steps=rc.steps)
            other = f"{a.out}_ranks_np{2 if comm.size == 1 else 1}.npz"
            if os.path.exists(other):
                o = np.load(other)
                same_ids = bool(np.array_equal(o["id"], f.id))
                rec = {"t_s": a.ranks_check, "same_ids": same_ids, "steps": [int(o["steps"]), rc.steps]}
                if same_ids:
                    rec["max_dx_rel"] = float(np.max(np.abs(o["x"] - f.x)) / np.ptp(f.x))
                    rec["max_dv_rel"] = float(np.max(np.abs(o["v"] - f.v)) / np.max(np.abs(f.v)))
                out["ranks_check"] = rec
    if comm.rank == 0:
        os.makedirs(os.path.dirname(os.path.abspath(a.out)), exist_ok=True)
        if a.only_ranks_check:
            print("1 vs 2 ranks:", out.get("ranks_check", f"written {a.out}_ranks_np{comm.size}.npz; run the other rank count"))
            if "ranks_check" in out and os.path.exists(a.out + ".json"):  # beside the long run's results
                with open(a.out + ".json") as fh:
                    prev = json.load(fh)
                prev["ranks_check"] = out["ranks_check"]
                with open(a.out + ".json", "w") as fh:
                    json.dump(family._jsonable(prev), fh, indent=1)
            return
        with open(a.out + ".json", "w") as fh:
            json.dump(family._jsonable(out), fh, indent=1)
        rows = [m for m in (a.mode, "hard") if m in out]
        print(f"\n{len(s)} spheres, {T:.6g} s ({T / 86400:.3g} days), {comm.size} ranks, load {uptime}")
        print("| | " + " | ".join(rows) + " |\n|---|" + "---|" * len(rows))
        for k in ("wall_s", "steps", "lr_mass_fraction", "lr_members", "lr_axis_ratios", "lr_porosity",
                  "lr_bulk_density", "lr_period_h", "bodies", "escaped"):
            cell = lambda v: ", ".join(f"{x:.3f}" for x in v) if isinstance(v, list) else (
                f"{v:.4g}" if isinstance(v, float) else str(v))
            print(f"| {k} | " + " | ".join(cell(out[m].get(k)) for m in rows) + " |")
        if "ranks_check" in out:
            print("1 vs 2 ranks:", out["ranks_check"])
        print(f"written {a.out}.json")


if __name__ == "__main__":
    main()
