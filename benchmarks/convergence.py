"""Resolution convergence (issue 22; docs/convergence.md): whole pipelines of the default scene
(P = 3 h and its still twin, so mu_ej) and of the Q*_D case (10 km still basalt, head-on,
Q/Q*_D = 1) against the particle count, flaw-seed ensembles at each N, and the cost per phase.

    PY=.venv/bin/python; C=benchmarks/convergence.py
    $PY $C run default 20000 --seed 1234 [--ranks 2]   # one row (skipped if it exists)
    $PY $C queue [--upto 50000] [--ranks 2]            # every missing row of the plan, cheapest first
    $PY $C table                                       # the tables of docs/convergence.md + figure

CONVERGENCE_CHECKPOINT_EVERY=120 (wall seconds) checkpoints more often than the scene default
(600 s): a row killed with kill -9 and run again continues from its checkpoints, and keeps the
cost of the killed attempt (``earlier_attempts``).

Every row is an ordinary pyrotsph run with the scene defaults (only target.particles and
numerics.seed change), kept in runs/convergence/<case>/ and appended to
benchmarks/results/convergence/rows.jsonl with: the family (M_LR, M_ej, mu_ej, the LR spin
change, the SFD slope, fragments above 2x the target particle size), the hand-off (mass above
v_esc, kinetic energy), and the cost per phase (wall, CPU summed over ranks, peak RSS per rank
over an empty LAMMPS instance), with the load average at start and end.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(HERE)
RUNS = os.path.join(REPO, "runs", "convergence")
ROWS = os.path.join(HERE, "results", "convergence", "rows.jsonl")
DOC_FIG = os.path.join(REPO, "docs", "figures", "convergence.png")
PY = sys.executable

#: the plan: N -> flaw seeds of each case (the scene default seed is 1234)
PLAN = {"default": {5000: [1234, 1235, 1236], 10000: [1234, 1235, 1236], 20000: [1234, 1235, 1236],
                    50000: [1234, 1235], 100000: [1234], 200000: [1234]},
        "qstar": {5000: [1234, 1235, 1236], 10000: [1234, 1235, 1236], 20000: [1234, 1235, 1236],
                  50000: [1234, 1235], 100000: [1234]}}
# the same scenes on fcc, the default lattice since 2026-12-24 (the rows above are on hcp)
PLAN["default_fcc"] = {**{n: s for n, s in PLAN["default"].items() if n <= 20000},
                       50000: [1234, 1235], 100000: [1234, 1235], 200000: [1234, 1235]}
PLAN["qstar_fcc"] = {**{n: s for n, s in PLAN["qstar"].items() if n <= 50000}, 100000: [1234, 1235], 200000: [1234]}
CASES = ("default", "default_fcc", "qstar", "qstar_fcc")


def case_name(case, n, seed):
    return f"{case}_n{n}_s{seed}"


def scene_dict(case, n, seed):
    """The scene of one row: the default experiment (inputs/default.toml) or the Q*_D case,
    with target.particles = n and numerics.seed = seed; everything else the defaults. The cases
    without _fcc are on hcp (the study's first rows, measured before fcc became the default)."""
    import tomllib

    out = os.path.join(RUNS, case_name(case, n, seed))
    base, _, lattice = case.partition("_")
    if base == "default":
        with open(os.path.join(REPO, "inputs", "default.toml"), "rb") as f:
            d = tomllib.load(f)
    elif base == "qstar":
        d = {"target": {"diameter": 10e3, "period_h": 0.0},
             "impactor": {"q_ratio": 1.0, "speed": 5000.0, "angle_deg": 0.0},
             "numerics": {"end_time": 10.0}}
    else:
        raise SystemExit(f"convergence: case: expected default or qstar, got {case!r}")
    d["name"] = case_name(case, n, seed)
    d.setdefault("target", {})["particles"] = int(n)
    d["target"]["lattice"] = lattice or "hcp"
    d.setdefault("numerics", {})["seed"] = int(seed)
    d["output"] = {"dir": out, "snapshots": 2, "dump": False}
    if os.environ.get("CONVERGENCE_CHECKPOINT_EVERY"):  # [s] of wall (not in the scene's key)
        d["output"]["checkpoint_every"] = float(os.environ["CONVERGENCE_CHECKPOINT_EVERY"])
    d["stabilization"] = {**d.get("stabilization", {}), "cache_dir": os.path.join(RUNS, "cache")}
    return d


# --- the worker (inside mpirun) -----------------------------------------------------------------

def _usage(comm):
    """(CPU seconds summed over ranks, peak RSS [bytes] of each rank) so far."""
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    cpu = comm.allreduce(ru.ru_utime + ru.ru_stime)
    return cpu, comm.allgather(ru.ru_maxrss * 1024)


def _worker(case, n, seed, path):
    from mpi4py import MPI

    comm = MPI.COMM_WORLD
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot  # noqa: F401  (the analysis plots: part of the start-up, not of N)

    from pyrotsph.engine.lmp import new_lammps
    from pyrotsph.experiment import run_experiment, stationary_scene
    from pyrotsph.phases import run_fragmentation, stabilized_target
    from pyrotsph.scene import scene_from_dict

    new_lammps().close()  # the empty start-up: Python, the modules, LAMMPS and the plugin loaded
    cpu0, rss0 = _usage(comm)

    scene = scene_from_dict(scene_dict(case, n, seed))
    twins = [("still", stationary_scene(scene)), ("main", scene)] if scene.target.period_h else [("main", scene)]
    # a killed row resumes from its checkpoints: the cost of the attempts before is kept (each
    # attempt's phases as far as they got), so the row's cost is the sum, not the last attempt's
    partial = path + ".partial"
    earlier = []
    if comm.rank == 0 and os.path.exists(partial):
        with open(partial) as f:
            earlier = [json.loads(line) for line in f if line.strip()]
        os.replace(partial, path + ".attempts")
    attempt = {"attempt": len({e["attempt"] for e in earlier}) + 1 if earlier else 1}
    cost = {}
    for tag, sc in twins:
        marks = [("start", time.perf_counter(), *_usage(comm))]

        def mark(phase):
            marks.append((phase, time.perf_counter(), *_usage(comm)))
            a, b = marks[-2], marks[-1]
            c = {"wall_s": b[1] - a[1], "cpu_s": b[2] - a[2],
                 "peak_rss_over_empty_bytes": [int(r - r0) for r, r0 in zip(b[3], rss0)]}
            cost.setdefault(tag, {})[phase] = c
            if comm.rank == 0:  # as it goes: what a kill would otherwise lose
                with open(partial, "a") as f:
                    f.write(json.dumps({**attempt, "twin": tag, "phase": phase, **c}) + "\n")

        _, info = stabilized_target(sc, workdir=sc.output.dir, progress=False)
        mark("stabilization")
        run_fragmentation(sc, progress=False)
        mark("fragmentation")
        run_experiment(sc, progress=False, stationary_reference=(tag == "main" and len(twins) == 2))
        mark("reaccumulation+analysis")
        cost[tag]["stabilization"]["cached"] = bool(info.get("cached"))
    if comm.rank == 0:
        with open(path, "w") as f:
            json.dump({"cost": cost, "ranks": comm.size, "empty_rss_bytes": rss0, "earlier_attempts": earlier}, f)


# --- one row ------------------------------------------------------------------------------------

def _observables(out, D, v_imp):
    """The family (summary.json) and the hand-off (fragmentation.h5's last snapshot)."""
    sys.path.insert(0, os.path.join(HERE, "reference"))
    import states

    s = json.load(open(os.path.join(out, "summary.json")))
    st = states.load_state(os.path.join(out, "fragmentation.h5"))
    ho = states.handoff_observables(st, target_radius=0.5 * D, impact_speed=v_imp)
    vcm = (st["m"][:, None] * st["v"]).sum(0) / st["m"].sum()
    fit = s["sfd"]["fit"]
    return {"M_LR": s["largest"]["mass_fraction"], "M_ej": s["ejected"]["ejected_fraction"],
            "mu_ej": (s.get("ejected_mass_ratio") or {}).get("mu_ej"),
            "delta_omega": s["spin_change"]["delta_omega"], "omega_initial": s["spin_change"]["omega_initial"],
            "P_LR_h": s["largest"]["period"] / 3600.0,
            "sfd_slope": fit.get("slope"), "sfd_slope_error": fit.get("slope_error"),
            "n_fragments_resolved": fit.get("n_fragments"), "n_fragments": s["n_fragments"],
            "handoff_mass_above_vesc": ho["mass_above_1vesc"],
            "handoff_kinetic_energy_J": float(0.5 * (st["m"] * ((st["v"] - vcm) ** 2).sum(1)).sum())}


def run_row(case, n, seed, ranks):
    name = case_name(case, n, seed)
    if any(r["case"] == name for r in read_rows()):
        print(f"convergence: {name} exists, skipped", flush=True)
        return
    d = scene_dict(case, n, seed)
    os.makedirs(d["output"]["dir"], exist_ok=True)
    costf = os.path.join(d["output"]["dir"], "cost.json")
    load0, t0 = os.getloadavg(), time.time()
    mpirun = os.path.join(os.path.dirname(PY), "mpirun")
    cmd = ([mpirun, "-np", str(ranks)] if ranks > 1 else []) + [PY, os.path.abspath(__file__), "_worker", case,
                                                                  str(n), str(seed), costf]
    with open(os.path.join(d["output"]["dir"], "run.log"), "w") as log:
        rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT).returncode
    if rc != 0:
        raise SystemExit(f"convergence: {name} failed ({rc}), see {d['output']['dir']}/run.log")
    cost = json.load(open(costf))
    main = d["output"]["dir"]
    row = {"case": name, "scene": case, "N_requested": n, "seed": seed, "ranks": ranks,
           "wall_s": time.time() - t0, "load": [load0[0], os.getloadavg()[0]], "version": _git_version(),
           "cost": cost["cost"], "empty_rss_bytes": cost["empty_rss_bytes"],
           # phases of attempts killed before (the row resumed from their checkpoints)
           **({"earlier_attempts": cost["earlier_attempts"]} if cost.get("earlier_attempts") else {}),
           "main": _observables(main, d["target"].get("diameter", 10e3), d["impactor"]["speed"])}
    import h5py

    with h5py.File(os.path.join(main, "fragmentation.h5"), "r") as f:
        row["N_particles"] = int(np.count_nonzero(f["snapshots/0000/type"][()] == 1))
    if case.startswith("default"):
        row["still"] = _observables(os.path.join(main, "stationary"), 10e3, d["impactor"]["speed"])
    os.makedirs(os.path.dirname(ROWS), exist_ok=True)
    with open(ROWS, "a") as f:
        f.write(json.dumps(row, separators=(",", ":")) + "\n")
    print(json.dumps({k: row[k] for k in ("case", "wall_s", "load")} | {"M_LR": row["main"]["M_LR"]}), flush=True)


def _git_version():
    r = subprocess.run(["git", "-C", REPO, "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return r.stdout.strip() or "unknown"


def read_rows():
    if not os.path.exists(ROWS):
        return []
    return [json.loads(line) for line in open(ROWS) if line.strip()]


def queue(upto, ranks, cases):
    jobs = sorted((n, case, s) for case in cases for n, seeds in PLAN[case].items() if n <= upto for s in seeds)
    for n, case, s in jobs:
        run_row(case, n, s, ranks)


# --- the tables ---------------------------------------------------------------------------------

KEYS = [("M_LR", "M_LR/M_tot"), ("M_ej", "M_ej/M_tot"), ("mu_ej", "mu_ej"), ("delta_omega", "Δω [rad/s]"),
        ("sfd_slope", "SFD slope"), ("n_fragments_resolved", "fragments ≥ 2 d_p"),
        ("handoff_mass_above_vesc", "hand-off mass > v_esc"), ("handoff_kinetic_energy_J", "hand-off KE [J]")]


def ensemble(rows, key, body="main"):
    """{N: (mean, standard error or nan, count)} of one observable over the seeds."""
    by = {}
    for r in rows:
        v = r.get(body, {}).get(key)
        if v is not None:
            by.setdefault(r["N_requested"], []).append(float(v))
    return {n: (float(np.mean(v)), float(np.std(v, ddof=1) / np.sqrt(len(v))) if len(v) > 1 else float("nan"), len(v))
            for n, v in sorted(by.items())}


def richardson(ns, f, se=None):
    """Observed order p and the extrapolated value from the three finest points, f(h) = f* + C h^p
    with h = N^(-1/3); None where the differences do not shrink monotonically (over the four
    finest points where there are four: three points alone always fit some p, and a flat step
    before them says the asymptotic range has not started), where the last one is within twice
    its noise, or where one of the three has no noise estimate (se: the points' standard errors;
    nan = one seed)."""
    if len(ns) < 3:
        return None
    if se is not None and any(x != x for x in se[-3:]):
        return None  # a single seed at one of the three: no noise to judge the differences by
    h = np.asarray(ns[-3:], dtype=float) ** (-1.0 / 3.0)
    f1, f2, f3 = f[-3:]
    d1, d2 = f2 - f1, f3 - f2
    if d1 == 0 or d1 * d2 <= 0 or abs(d2) >= abs(d1):
        return None
    if len(ns) >= 4:
        d0 = f[-3] - f[-4]
        if d0 * d1 <= 0 or abs(d1) >= abs(d0):
            return None
    if se is not None:
        e2, e3 = (0.0 if x != x else x for x in se[-2:])
        if abs(d2) < 2.0 * np.hypot(e2, e3):
            return None
    from scipy.optimize import brentq

    g = lambda p: (h[0] ** p - h[1] ** p) / (h[1] ** p - h[2] ** p) - d1 / d2
    try:
        p = brentq(g, 0.05, 8.0)
    except ValueError:
        return None
    C = d2 / (h[2] ** p - h[1] ** p)
    return {"order": float(p), "extrapolated": float(f3 - C * h[2] ** p)}


def _within_noise(e, ns):
    (m2, s2, _), (m3, s3, _) = e[ns[-2]], e[ns[-1]]
    s2, s3 = (0.0 if x != x else x for x in (s2, s3))
    return abs(m3 - m2) < 2.0 * np.hypot(s2, s3)


NEEDED_KEYS = [("M_LR", "M_LR"), ("M_ej", "M_ej"), ("mu_ej", "mu_ej")]
NEEDED_TOL = (0.01, 0.05, 0.10)


def error_of_one_run(e, ns):
    """{N: relative error of one run at N} against the finest N's value (or the Richardson
    value where there is one): the bias |mean(N) - ref| and one run's seed scatter (the
    standard deviation over the seeds, sqrt(count) x the standard error) and the reference's own
    standard error added in quadrature; the finest N itself is the reference and gets no entry.
    (ref, {N: error})."""
    rk = richardson(ns, [e[n][0] for n in ns], [e[n][1] for n in ns])
    ref = rk["extrapolated"] if rk else e[ns[-1]][0]
    se_ref = 0.0 if rk or e[ns[-1]][1] != e[ns[-1]][1] else e[ns[-1]][1]
    out = {}
    for n in ns[:-1] if not rk else ns:
        m, se, c = e[n]
        sd = se * np.sqrt(c) if se == se else 0.0
        out[n] = float(np.sqrt((m - ref) ** 2 + sd ** 2 + se_ref ** 2) / abs(ref)) if ref else float("nan")
    return ref, out


def needed(err: dict, tol: float):
    """The smallest N whose error and every finer N's error are within tol; None if none is."""
    ok = None
    for n in sorted(err, reverse=True):
        if not err[n] <= tol:
            break
        ok = n
    return ok


def needed_table(rows) -> list[str]:
    """The table "N needed for X % in M_LR / M_ej / mu_ej" (docs/convergence.md)."""
    lines = ["\n**N needed for a single run's error within X %** (against the finest N, or its Richardson value; "
             "error = the bias, one run's seed scatter and the reference's standard error in quadrature; '> N' = not reached below the finest N)\n",
             "| case | observable | reference (N) | error of one run at each N | " +
             " | ".join(f"N for {int(t * 100)} %" for t in NEEDED_TOL) + " |",
             "|---|---|---|---|" + "---|" * len(NEEDED_TOL)]
    for case, body in [(c, b) for c in CASES for b in (("main", "still") if c.startswith("default") else ("main",))]:
        rs = [r for r in rows if r["scene"] == case]
        for key, label in NEEDED_KEYS:
            e = ensemble(rs, key, body)
            if len(e) < 2:
                continue
            ns = sorted(e)
            ref, err = error_of_one_run(e, ns)
            cells = []
            for t in NEEDED_TOL:
                n = needed(err, t)
                cells.append(f"{n // 1000}k" if n else f"> {max(err) // 1000}k")
            name = f"{case} ({'P = 3 h' if body == 'main' else 'still'})" if case.startswith("default") else case
            lines.append(f"| {name} | {label} | {ref:.4g} ({ns[-1] // 1000}k) | " +
                         ", ".join(f"{n // 1000}k {100 * x:.1f} %" for n, x in sorted(err.items())) +
                         " | " + " | ".join(cells) + " |")
    return lines


#: the table of "N needed" as pyrotsph check reads it (written by `table`)
PACKAGED = os.path.join(REPO, "pyrotsph", "data", "resolution.json")
#: the cases pyrotsph check quotes, with what they are (the default lattice's rows)
PACKAGED_CASES = {"default_fcc": "the default scene (inputs/default.toml: 10 km basalt, P = 3 h, "
                                 "Q/Q*_D = 0.3 at 5 km/s and 45 deg)",
                  "qstar_fcc": "the Q*_D case (10 km basalt, still, head-on at Q = Q*_D, 5 km/s)"}


def resolution_data(rows) -> dict:
    """{case: {what, observables: {key: {reference, reference_N, error: {N: one run's error},
    needed: {tol: N or None}}}}} of the packaged cases' main bodies (error_of_one_run, needed)."""
    out = {}
    for case, what in PACKAGED_CASES.items():
        rs = [r for r in rows if r["scene"] == case]
        obs = {}
        for key, _ in NEEDED_KEYS:
            e = ensemble(rs, key, "main")
            if len(e) < 2:
                continue
            ns = sorted(e)
            ref, err = error_of_one_run(e, ns)
            obs[key] = {"reference": ref, "reference_N": ns[-1],
                        "error": {str(n): round(x, 4) for n, x in sorted(err.items())},
                        "needed": {f"{t:g}": needed(err, t) for t in NEEDED_TOL}}
        if obs:
            out[case] = {"what": what, "observables": obs}
    return {"source": "benchmarks/results/convergence/rows.jsonl (docs/convergence.md, 'N needed')",
            "cases": out}


def table(args):
    rows = read_rows()
    os.makedirs(os.path.dirname(PACKAGED), exist_ok=True)
    with open(PACKAGED, "w") as f:
        json.dump(resolution_data(rows), f, indent=1)
        f.write("\n")
    lines = []
    for case in CASES:
        rs = [r for r in rows if r["scene"] == case]
        if not rs:
            continue
        bodies = ["main", "still"] if case.startswith("default") else ["main"]
        for body in bodies:
            lines.append(f"\n**{case}{' (' + ('P = 3 h' if body == 'main' else 'still twin') + ')' if case.startswith('default') else ''}**"
                         " — mean ± standard error over the flaw seeds (n seeds)\n")
            ns = sorted({r["N_requested"] for r in rs})
            lines.append("| observable | " + " | ".join(f"{n // 1000}k" for n in ns) + " | order p | Richardson |")
            lines.append("|---|" + "---|" * (len(ns) + 2))
            for key, label in KEYS:
                e = ensemble(rs, key, body)
                if not e:
                    continue
                cells = []
                for n in ns:
                    if n in e:
                        m, se, c = e[n]
                        cells.append(f"{m:.4g}" + (f" ± {se:.2g}" if se == se else "") + f" ({c})")
                    else:
                        cells.append("")
                ns_e = sorted(e)
                rk = richardson(ns_e, [e[n][0] for n in ns_e], [e[n][1] for n in ns_e])
                why = "needs 3 N" if len(e) < 3 else (
                    "one seed at a finest N" if any(e[n][1] != e[n][1] for n in ns_e[-3:]) else
                    "last step within noise" if _within_noise(e, ns_e) else
                    "not monotone" + (" (4 finest)" if len(e) >= 4 else ""))
                lines.append(f"| {label} | " + " | ".join(cells) + " | " +
                             (f"{rk['order']:.2f} | {rk['extrapolated']:.4g} |" if rk else f"{why} | |"))
        # cost per phase of the main body, first seed
        lines.append(f"\n**{case}: cost per phase** (seed 1234; wall / CPU summed over ranks; peak RSS over the empty start-up, all ranks)\n")
        lines.append("| N | ranks | load | stabilisation | fragmentation | reaccumulation + analysis | peak RSS / particle |")
        lines.append("|---|---|---|---|---|---|---|")
        walls = {}
        for r in sorted(rs, key=lambda r: r["N_requested"]):
            if r["seed"] != 1234:
                continue
            c = r["cost"]["main"]
            cell = lambda ph: (f"{c[ph]['wall_s']:.0f} s / {c[ph]['cpu_s']:.0f} s" +
                               (" (cached)" if c[ph].get("cached") else ""))
            peak = max(sum(c[ph]["peak_rss_over_empty_bytes"]) for ph in c)
            npart = r.get("N_particles") or r["N_requested"]
            lines.append(f"| {r['N_requested']} | {r['ranks']} | {r['load'][0]:.1f}-{r['load'][1]:.1f} | {cell('stabilization')} | "
                         f"{cell('fragmentation')} | {cell('reaccumulation+analysis')} | {peak / npart:.0f} B |")
            for ph in c:
                if not c[ph].get("cached"):
                    walls.setdefault(ph, []).append((r["N_requested"], c[ph]["wall_s"]))
        for ph, pts in walls.items():
            if len(pts) >= 2:
                x, y = np.log([p[0] for p in pts]), np.log([p[1] for p in pts])
                lines.append(f"\nwall time of {ph} ∝ N^{np.polyfit(x, y, 1)[0]:.2f} ({len(pts)} points)")
    lines += needed_table(rows)
    text = "\n".join(lines)
    print(text)
    if args.figure:
        _figure(rows)


def _figure(rows):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    keys = [("M_LR", "M_LR/M_tot"), ("M_ej", "M_ej/M_tot"), ("mu_ej", "mu_ej"), ("handoff_mass_above_vesc", "hand-off mass > v_esc")]
    fig, axes = plt.subplots(1, len(keys), figsize=(4 * len(keys), 3.4))
    for ax, (k, label) in zip(axes, keys):
        for case, body, mk in (("default", "main", "o"), ("default", "still", "s"), ("qstar", "main", "^"),
                               ("default_fcc", "main", "o"), ("default_fcc", "still", "s"), ("qstar_fcc", "main", "^")):
            e = ensemble([r for r in rows if r["scene"] == case], k, body)
            if e:
                ns = sorted(e)
                ax.errorbar(ns, [e[n][0] for n in ns], yerr=[0 if e[n][1] != e[n][1] else e[n][1] for n in ns],
                            marker=mk, capsize=3, ls="--" if case.endswith("_fcc") else "-",
                            mfc="none" if case.endswith("_fcc") else None, label=f"{case} {body}")
        ax.set_xscale("log")
        ax.set_xlabel("N (target particles)")
        ax.set_title(label)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    os.makedirs(os.path.dirname(DOC_FIG), exist_ok=True)
    fig.savefig(DOC_FIG, dpi=110)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run")
    r.add_argument("case", choices=sorted(PLAN))
    r.add_argument("n", type=int)
    r.add_argument("--seed", type=int, default=1234)
    r.add_argument("--ranks", type=int, default=2)
    q = sub.add_parser("queue")
    q.add_argument("--upto", type=int, default=50000)
    q.add_argument("--ranks", type=int, default=2)
    q.add_argument("--cases", default="default,qstar")
    t = sub.add_parser("table")
    t.add_argument("--figure", action="store_true")
    w = sub.add_parser("_worker")
    w.add_argument("case")
    w.add_argument("n", type=int)
    w.add_argument("seed", type=int)
    w.add_argument("path")
    a = ap.parse_args(argv)
    if a.cmd == "run":
        run_row(a.case, a.n, a.seed, a.ranks)
    elif a.cmd == "queue":
        bad = [c for c in a.cases.split(",") if c not in PLAN]
        if bad:
            raise SystemExit(f"convergence: --cases: unknown {', '.join(bad)} (known: {', '.join(CASES)})")
        queue(a.upto, a.ranks, a.cases.split(","))
    elif a.cmd == "table":
        table(a)
    else:
        _worker(a.case, a.n, a.seed, a.path)


if __name__ == "__main__":
    main()
