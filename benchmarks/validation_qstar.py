"""Validation against the field's scaling laws (issue 16): the largest remnant of still basalt
targets against Q/Q*_D, in the strength (1 km) and gravity (10 km, 100 km) regimes.

    .venv/bin/mpirun -np 2 .venv/bin/python benchmarks/validation_qstar.py \
        [--sizes 1e3,10e3,100e3] [--q 0.1,0.3,1,3,10] [--angles 0,45] [--particles 5000] [--plot]
    # a variant (cause-finding runs): scene overrides for every case, kept apart by a tag
    .venv/bin/python benchmarks/validation_qstar.py --sizes 10e3 --q 1 --angles 0 --particles 2000 \
        --set reaccumulation.merge_speed_factor=1 --tag fv1

Every case is an ordinary pyrotsph run (stabilisation, SPH, hand-off, N-body, analysis) into a
non-rotating target at 5 km/s with the scene defaults, so what is validated is what users run.
Each finished case is kept in out/validation/<case>/ and skipped when the script runs again;
rows go to benchmarks/results/validation_qstar.json, the figure to
benchmarks/results/validation_qstar.png. Q*_D is measured where M_LR/M_tot crosses 0.5
(linear interpolation in log Q between the two bracketing cases) and compared with the Benz &
Asphaug (1999) basalt fit that sizes the impactors (pyrotsph.physics.q_star_d). The curve
drawn beside the points is the universal law of Leinhardt & Stewart (2012):
M_LR/M_tot = 1 - 0.5 Q/Q*_D below 1.8 Q*_D and 0.1 (Q/(1.8 Q*_D))^-1.5 above.

The SPH phase lasts 10 s for D = 10 km and scales with the sound-crossing time (D / c) for
other sizes (at least 2 s), so the number of steps is about the same for every size.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(REPO, "benchmarks", "results", "validation_qstar.json")


def universal_law(q_ratio):
    """Leinhardt & Stewart (2012), their Eqs. 43-44: M_LR/M_tot against Q/Q*_D."""
    q = np.asarray(q_ratio, dtype=float)
    return np.where(q < 1.8, 1.0 - 0.5 * q, 0.1 * (q / 1.8) ** -1.5)


def measured_qstar(q_ratios, m_lr):
    """Q/Q*_D where M_LR/M_tot crosses 0.5 (interpolated in log Q), or None if not bracketed."""
    q = np.asarray(q_ratios, float)
    m = np.asarray(m_lr, float)
    o = np.argsort(q)
    q, m = q[o], m[o]
    for k in range(len(q) - 1):
        if (m[k] - 0.5) * (m[k + 1] - 0.5) <= 0 and m[k] != m[k + 1]:
            f = (m[k] - 0.5) / (m[k] - m[k + 1])
            return float(math.exp(math.log(q[k]) + f * (math.log(q[k + 1]) - math.log(q[k]))))
    return None


def _parse_value(v: str):
    """A --set value: a JSON literal (number, true/false, quoted string) or a bare string."""
    try:
        return json.loads(v)
    except ValueError:
        return v


def overrides_from(sets):
    """["section.key=value", ...] -> {section: {key: value}} for scene_from_dict."""
    out = {}
    for item in sets or ():
        key, sep, val = item.partition("=")
        sec, dot, k = key.partition(".")
        if not sep or not dot or not k:
            raise SystemExit(f"--set: expected section.key=value, got {item!r}")
        out.setdefault(sec, {})[k] = _parse_value(val)
    return out


def case_scene(D, q, angle, n, outroot, overrides=None, tag=""):
    """The scene of one case: a still basalt target of diameter D [m] with n particles, an impactor
    of Q/Q*_D = q at 5 km/s and angle [deg], scene defaults plus ``overrides`` (section -> key ->
    value, e.g. from --set). Returns (case name, Scene)."""
    from pyrotsph.scene import scene_from_dict

    t_sph = max(2.0, 10.0 * D / 10e3)
    name = f"D{D / 1e3:g}km_q{q:g}_a{angle:g}_n{n}" + (f"_{tag}" if tag else "")
    d = {"name": name.replace("km", "k"),
         "target": {"diameter": D, "particles": n, "period_h": 0.0},
         "impactor": {"q_ratio": q, "speed": 5000.0, "angle_deg": angle},
         "numerics": {"end_time": t_sph},
         "output": {"dir": os.path.join(outroot, name), "snapshots": 2, "dump": False}}
    for sec, kv in (overrides or {}).items():
        d[sec] = {**d.get(sec, {}), **kv}
    return name, scene_from_dict(d)


def reuse_sph(src_dir, dst_dir):
    """Copy the SPH phase's results and finished checkpoint of another case (the fragmentation
    phase resumes from them only if the scene key of its settings is the same)."""
    import shutil

    os.makedirs(dst_dir, exist_ok=True)
    for f in ("checkpoint.h5", "fragmentation.h5"):
        if os.path.exists(os.path.join(src_dir, f)) and not os.path.exists(os.path.join(dst_dir, f)):
            shutil.copy2(os.path.join(src_dir, f), os.path.join(dst_dir, f))


def load_rows(path):
    if os.path.exists(path):
        with open(path) as f:
            return json.load(f)
    return []


def save_row(path, row):
    """Add (or replace) one row in the results file; re-read first, so that runs in parallel
    processes (one case each) do not lose each other's rows."""
    rows = [r for r in load_rows(path) if r["case"] != row["case"]]
    rows.append(row)
    rows.sort(key=lambda r: (r.get("tag", ""), r["particles"], r["D_m"], r["angle_deg"], r["q_ratio"]))
    os.makedirs(os.path.dirname(path), exist_ok=True)
    tmp = path + f".tmp{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(rows, f, indent=1)
    os.replace(tmp, path)


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--sizes", default="1e3,10e3,100e3")
    ap.add_argument("--q", default="0.1,0.3,1,3,10")
    ap.add_argument("--angles", default="0,45")
    ap.add_argument("--particles", default="5000")
    ap.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                    help="scene override for every case (repeatable), e.g. reaccumulation.merge_speed_factor=1")
    ap.add_argument("--tag", default="", help="case-name suffix of a variant (needed with --set)")
    ap.add_argument("--sph-from", default=None, metavar="TAG",
                    help="start from the finished SPH phase of the case with this tag ('base': no tag) when "
                         "its SPH settings are the same (a variant of the N-body phase only); the checkpoint's "
                         "scene key decides, so a changed SPH setting still reruns the SPH phase")
    ap.add_argument("--results", default=RESULTS)
    ap.add_argument("--outroot", default=os.path.join(REPO, "out", "validation"))
    ap.add_argument("--plot", action="store_true", help="only redraw the figure and print the tables")
    ap.add_argument("--table-tag", default="", metavar="TAG",
                    help="the set of cases the figure and the main table show (default: the base cases)")
    args = ap.parse_args(argv)
    overrides = overrides_from(args.set)
    if overrides and not args.tag:
        raise SystemExit("--set needs --tag (a variant is a different case)")
    if not args.plot:
        from mpi4py import MPI

        from pyrotsph import physics
        from pyrotsph.experiment import run_experiment

        comm = MPI.COMM_WORLD
        for n in map(int, args.particles.split(",")):
            for D in map(float, args.sizes.split(",")):
                for angle in map(float, args.angles.split(",")):
                    for q in map(float, args.q.split(",")):
                        name, scene = case_scene(D, q, angle, n, args.outroot, overrides, args.tag)
                        if any(r["case"] == name for r in load_rows(args.results)):
                            continue
                        if args.sph_from is not None and comm.rank == 0:
                            src, _ = case_scene(D, q, angle, n, args.outroot, None,
                                                "" if args.sph_from == "base" else args.sph_from)
                            reuse_sph(os.path.join(args.outroot, src), scene.output.dir)
                        comm.Barrier()
                        t0 = time.perf_counter()
                        s = run_experiment(scene, progress=False)
                        lr = s["largest"]
                        re = s.get("reaccumulation") or {}
                        wall = s.get("wall_time") or s.get("wall_time_s", {})
                        row = {"case": name, "tag": args.tag, "overrides": overrides, "D_m": D, "q_ratio": q,
                               "angle_deg": angle, "particles": n,
                               "M_LR_over_M_tot": lr["mass_fraction"], "n_fragments": s["n_fragments"],
                               "QstarD_BA99_J_kg": physics.q_star_d(D, scene.material.rho0),
                               "impactor_diameter_m": scene.impactor.resolved_diameter(scene.target,
                                                                                       scene.material.rho0),
                               "handoff_spheres": s["handoff"]["spheres"], "nbody_t_end_s": re.get("t_end"),
                               "nbody_steps": re.get("steps"), "nbody_counters": re.get("counters"),
                               "wall_sph_s": wall.get("sph_phases"), "wall_nbody_s": wall.get("reaccumulation"),
                               "wall_s": time.perf_counter() - t0, "ranks": comm.size}
                        if comm.rank == 0:
                            save_row(args.results, row)
                            print(json.dumps({k: row[k] for k in ("case", "M_LR_over_M_tot", "n_fragments",
                                                                 "wall_sph_s", "wall_nbody_s", "nbody_t_end_s",
                                                                 "nbody_steps")}), flush=True)
        if comm.rank != 0:
            return 0
    rows = load_rows(args.results)
    main_rows = [r for r in rows if r.get("tag", "") == args.table_tag]
    suffix = f"_{args.table_tag}" if args.table_tag else ""
    plot(main_rows, os.path.splitext(args.results)[0] + suffix + ".png")
    table(rows, args.table_tag)
    return 0


def plot(rows, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4.8))
    qq = np.geomspace(0.05, 20, 200)
    ax.plot(qq, universal_law(qq), "k-", lw=1, label="Leinhardt & Stewart (2012)")
    ax.plot([1.0], [0.5], "k*", ms=12, label="definition of Q*_D")
    colours = {1e3: "tab:green", 10e3: "tab:blue", 100e3: "tab:red"}
    for D, a, n in _groups(rows):
        sel = sorted(_sel(rows, D, a, n), key=lambda r: r["q_ratio"])
        ax.plot([r["q_ratio"] for r in sel], [r["M_LR_over_M_tot"] for r in sel],
                ("o-" if a == 0 else "s--"), color=colours.get(D), alpha=1.0 if n >= 4000 else 0.55,
                ms=5 if n >= 4000 else 4, label=f"D = {D / 1e3:g} km, {a:g} deg, N = {n}")
    ax.set_xscale("log")
    ax.set_xlabel("Q / Q*_D (Benz & Asphaug 1999, Q = m_imp v^2 / 2 M_target)")
    ax.set_ylabel("M_LR / M_tot")
    ax.set_ylim(0, 1.05)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    print(f"figure: {path}")


def _groups(rows):
    return sorted({(r["D_m"], r["angle_deg"], r["particles"]) for r in rows})


def _sel(rows, D, a, n):
    return [r for r in rows if (r["D_m"], r["angle_deg"], r["particles"]) == (D, a, n)]


def table(rows, main_tag=""):
    """Print the markdown tables: M_LR/M_tot by case (the cases tagged ``main_tag``; default the
    base cases), measured Q*_D against BA99, the other variants."""
    base = [r for r in rows if r.get("tag", "") == main_tag]
    qs = sorted({r["q_ratio"] for r in base})
    print("| D [km] | angle [deg] | N | " + " | ".join(f"Q/Q*_D = {q:g}" for q in qs)
          + " | Q*_D measured / BA99 | Q*_D measured [J/kg] | BA99 [J/kg] |")
    print("|---" * (len(qs) + 6) + "|")
    for D, a, n in _groups(base):
        sel = _sel(base, D, a, n)
        by_q = {r["q_ratio"]: r["M_LR_over_M_tot"] for r in sel}
        m = measured_qstar(list(by_q), list(by_q.values()))
        qstar = sel[0]["QstarD_BA99_J_kg"]
        cells = " | ".join(f"{by_q[q]:.3f}" if q in by_q else "" for q in qs)
        meas = "not bracketed" if m is None else f"{m:.3g}"
        meas_abs = "" if m is None else f"{m * qstar:.3g}"
        print(f"| {D / 1e3:g} | {a:g} | {n} | {cells} | {meas} | {meas_abs} | {qstar:.3g} |")
    var = [r for r in rows if r.get("tag", "") != main_tag]
    if var:
        print("\n| variant | case | overrides | M_LR/M_tot | fragments | N-body end [s] | wall SPH + N-body [s] |")
        print("|---|---|---|---|---|---|---|")
        for r in var:
            print(f"| {r['tag']} | {r['case']} | {json.dumps(r.get('overrides'))} | {r['M_LR_over_M_tot']:.3f} | "
                  f"{r['n_fragments']} | {r.get('nbody_t_end_s') or 0:.3g} | "
                  f"{r.get('wall_sph_s') or 0:.0f} + {r.get('wall_nbody_s') or 0:.0f} |")


if __name__ == "__main__":
    sys.exit(main())
