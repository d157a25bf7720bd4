"""Attribution of the method-fidelity changes (issue 8): the family observables of two scenes,
each impact into a rotating (P = 3 h) and a still target, at one stage of the code.

    .venv/bin/mpirun -np 2 .venv/bin/python benchmarks/attribution.py STAGE [--scenes paper10k,default]
        [--set section.key=value ...]

Appends one row per (stage, scene) to benchmarks/results/attribution.json: M_LR/M_tot, the
ejected mass of the paper's Eq. 22 (every fragment but the largest remnant, M_tot - M_LR, read
from family.h5 so that the definition is the same at every stage), mu_ej (rotating over still),
the largest remnant's spin change and the wall time of each phase. Scenes:

* ``paper10k``: the method's own default scene — D = 10 km basalt, 10k particles, a 569 m
  impactor at 5 km/s and 45 deg, f_v = 4, hand-off at 10 s;
* ``default``: inputs/default.toml.

``--set`` overrides scene fields for this stage (e.g. ``reaccumulation.end_time=7200`` for the
code before the long N-body phase existed).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(REPO, "benchmarks", "results", "attribution.json")


def _scene_dict(name):
    import tomllib

    if name == "default":
        with open(os.path.join(REPO, "inputs", "default.toml"), "rb") as f:
            return tomllib.load(f)
    if name == "paper10k":
        return {"name": "paper10k",
                "target": {"diameter": 10e3, "particles": 10000, "period_h": 3.0},
                "impactor": {"diameter": 569.0, "speed": 5000.0, "angle_deg": 45.0},
                "numerics": {"end_time": 10.0},
                "reaccumulation": {"merge_speed_factor": 4.0},
                "output": {"snapshots": 2, "dump": False}}
    raise SystemExit(f"attribution: unknown scene {name!r} (paper10k, default)")


def _set(d, dotted, value):
    sec, key = dotted.split(".", 1)
    try:
        value = json.loads(value)
    except json.JSONDecodeError:
        pass
    d.setdefault(sec, {})[key] = value


def _observables(out, summary):
    import h5py
    import numpy as np

    with h5py.File(os.path.join(out, "family.h5"), "r") as f:
        m = np.asarray(f["fragments/mass"][()])
    total = float(summary.get("total_mass") or m.sum())
    lr = summary.get("largest") or {}
    m_lr = float(lr.get("mass", m.max()))
    sc = summary.get("spin_change") or {}
    wall = summary.get("wall_time") or summary.get("wall_time_s") or {}
    return {"M_LR_over_M_tot": m_lr / total, "M_ej_kg": total - m_lr, "n_fragments": int(len(m)),
            "delta_omega_rad_s": sc.get("delta_omega"), "period_final_h":
            (sc["period_final"] / 3600.0) if sc.get("period_final") else None,
            "wall_sph_s": wall.get("sph_phases"), "wall_nbody_s": wall.get("reaccumulation"),
            "wall_total_s": wall.get("total"),
            "nbody_t_end_s": (summary.get("reaccumulation") or {}).get("t_end")}


def table(rows=None) -> str:
    """The attribution table (markdown) of benchmarks/results/attribution.json."""
    if rows is None:
        with open(RESULTS) as f:
            rows = json.load(f)
    out = ["| stage | scene | M_LR/M_tot rotating | still | M_ej rotating [kg] | still [kg] | mu_ej | "
           "LR period [h] (P0 = 3 h) | fragments rot / still | wall SPH + N-body, both runs [s] | N-body end [s] |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        a, b = r["rotating"], r["still"]
        wall = sum((x.get("wall_sph_s") or 0) + (x.get("wall_nbody_s") or 0) for x in (a, b))
        mu = f"{r['mu_ej']:.3g}" if r.get("mu_ej") is not None else "-"
        per = f"{a['period_final_h']:.3g}" if a.get("period_final_h") else "-"
        out.append(f"| {r['stage']} | {r['scene']} | {a['M_LR_over_M_tot']:.4f} | {b['M_LR_over_M_tot']:.4f} | "
                   f"{a['M_ej_kg']:.3g} | {b['M_ej_kg']:.3g} | {mu} | {per} | {a['n_fragments']} / {b['n_fragments']} | "
                   f"{wall:.0f} | {a.get('nbody_t_end_s') or 0:.3g} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("stage", help="a label for this stage, or 'table' to print the table")
    ap.add_argument("--scenes", default="paper10k,default")
    ap.add_argument("--set", action="append", default=[])
    ap.add_argument("--outroot", default=os.path.join(REPO, "out", "attribution"))
    args = ap.parse_args(argv)
    if args.stage == "table":
        print(table())
        return 0
    from mpi4py import MPI

    from pyrotsph.experiment import run_experiment
    from pyrotsph.scene import scene_from_dict

    comm = MPI.COMM_WORLD
    rows = []
    for name in args.scenes.split(","):
        d = _scene_dict(name)
        for s in args.set:
            k, v = s.split("=", 1)
            _set(d, k, v)
        out = os.path.join(args.outroot, args.stage, name)
        d.setdefault("output", {})["dir"] = out
        scene = scene_from_dict(d)
        t0 = time.perf_counter()
        summ = run_experiment(scene, progress=False, resume=True, stationary_reference=True)
        wall = time.perf_counter() - t0
        still_dir = os.path.join(out, "stationary")
        with open(os.path.join(still_dir, "summary.json")) as f:
            still = json.load(f)
        rot, sti = _observables(out, summ), _observables(still_dir, still)
        rows.append({"stage": args.stage, "scene": name, "overrides": args.set, "rotating": rot, "still": sti,
                     "mu_ej": rot["M_ej_kg"] / sti["M_ej_kg"] if sti["M_ej_kg"] > 0 else None,
                     "wall_both_runs_s": wall, "ranks": comm.size,
                     "date": time.strftime("%Y-%m-%d %H:%M")})
    if comm.rank == 0:
        old = []
        if os.path.exists(RESULTS):
            with open(RESULTS) as f:
                old = json.load(f)
        old = [r for r in old if (r["stage"], r["scene"]) not in {(x["stage"], x["scene"]) for x in rows}]
        with open(RESULTS, "w") as f:
            json.dump(old + rows, f, indent=1, default=str)
        for r in rows:
            print(json.dumps(r, default=str))
    return 0


if __name__ == "__main__":
    sys.exit(main())
