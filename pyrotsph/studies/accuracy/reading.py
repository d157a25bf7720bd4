"""Reading the runs back: the observables and costs of each case (:func:`measure`), their errors
against the reference, the convergence in N, the table (accuracy.json, accuracy.md, accuracy.h5)."""
from __future__ import annotations

import json
import math
import os
import time

import numpy as np

from ... import preflight
from .. import campaign as cp
from .knobs import COLUMNS, ERRORS, STRICT
from .planning import Plan


def _json(path):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def _f(v):
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan


def _slope(summary, case) -> float:
    """The SFD's slope of a case: the one fit of the package (campaign.sfd_fit, as the summary
    reports it); NaN when undefined."""
    fit = cp.sfd_fit(summary, case.scene)
    return float(fit.slope) if fit is not None else math.nan


def measure(case: cp.Case) -> dict:
    """The observables and costs of a finished case (NaN where missing)."""
    s = _json(case.summary_file) or {}
    lr = s.get("largest") or {}
    m_tot = _f(s.get("total_mass"))
    sfd = np.sort(np.asarray((s.get("sfd") or {}).get("diameter") or [], float))[::-1]
    row = {"lr_mass_fraction": _f(lr.get("mass_fraction")),
           "ejected_mass": _f((s.get("ejected") or {}).get("ejected_mass", m_tot - _f(lr.get("mass")))),
           "delta_omega": _f((s.get("spin_change") or {}).get("delta_omega")),
           "gamma": _f((s.get("momentum_transfer") or {}).get("gamma")),
           "largest10": sfd[:10].tolist(), "n_fragments": _f(s.get("n_fragments")),
           "sfd_slope": _slope(s, case),
           "mu_ej": math.nan}
    cons = (s.get("conservation") or {}).get("fragmentation") or {}
    for k in ("energy", "momentum", "angular_momentum"):
        row[f"{k}_budget"] = abs(_f((cons.get(k) or {}).get("max_rel_error")))
    wall = s.get("wall_time") or s.get("wall_time_s") or {}  # summary.json schema 2, or before
    row.update(wall_nbody_s=_f(wall.get("reaccumulation")), nbody_steps=_f((s.get("reaccumulation") or {}).get("steps")))
    row.update(handoff_damage=math.nan, handoff_speed=math.nan, handoff_energy=math.nan, sph_steps=math.nan,
               wall_stabilization_s=math.nan, wall_fragmentation_s=math.nan)
    h5 = os.path.join(case.dir, "fragmentation.h5")
    if os.path.exists(h5):
        import h5py

        with h5py.File(h5, "r") as f:
            g = f["snapshots"][sorted(f["snapshots"])[-1]]
            m, D, v, e = (g[k][()] for k in ("mass", "D", "v", "e"))
            row["handoff_damage"] = float(np.sum(m * D) / np.sum(m))
            row["handoff_speed"] = float(np.sqrt(np.sum(m * np.sum(v * v, axis=1)) / np.sum(m)))
            row["handoff_energy"] = float(np.sum(m * e) / np.sum(m))
            dg = f["diagnostics"]
            if "step" in dg and len(dg["step"]):
                row["sph_steps"] = float(dg["step"][-1] - dg["step"][0])
                w = dg["wall_time"][()]
                row["wall_stabilization_s"], row["wall_fragmentation_s"] = float(w[0]), float(w[-1] - w[0])
    # the run's cost: fragmentation + N-body (the stabilised target is cached and shared)
    row["wall_s"] = row["wall_fragmentation_s"] + (row["wall_nbody_s"] if math.isfinite(row["wall_nbody_s"]) else 0.0)
    c = _json(os.path.join(case.dir, "cost.json")) or {}
    row["cpu_s"], row["peak_rss_mb"] = _f(c.get("cpu_s")), _f(c.get("peak_rss_mb"))
    # the cost compared: the CPU time of the run less the stabilisation's share (the stabilised
    # target is cached and shared by the runs of one target), the CPU split in proportion to the
    # phases' wall times. CPU, not wall: on a shared machine the wall time of the same SPH phase
    # varied by +-40 % between runs, the CPU time by ~5 %
    w_run = row["wall_s"]
    w_all = w_run + (row["wall_stabilization_s"] if math.isfinite(row["wall_stabilization_s"]) else 0.0)
    row["cost_s"] = row["cpu_s"] * w_run / w_all if w_all > 0 and math.isfinite(row["cpu_s"]) else math.nan
    return row


def _rel(a, b):
    return abs(a - b) / abs(b) if b not in (0.0,) and math.isfinite(b) else math.nan


def errors(row: dict, ref: dict, omega0: float) -> dict:
    """The errors of ``row`` against the reference row (:data:`ERRORS`)."""
    a, b = np.asarray(row["largest10"], float), np.asarray(ref["largest10"], float)
    k = min(len(a), len(b))
    e = {"lr_mass_fraction": abs(row["lr_mass_fraction"] - ref["lr_mass_fraction"]),
         "ejected_mass": _rel(row["ejected_mass"], ref["ejected_mass"]),
         "mu_ej": _rel(row["mu_ej"], ref["mu_ej"]),
         "delta_omega": abs(row["delta_omega"] - ref["delta_omega"]) / omega0 if omega0 > 0 else math.nan,
         "gamma": abs(row["gamma"] - ref["gamma"]),
         "largest10": float(np.sqrt(np.mean(np.log(a[:k] / b[:k]) ** 2))) if k else math.nan,
         "sfd_slope": abs(row.get("sfd_slope", math.nan) - ref.get("sfd_slope", math.nan)),
         "handoff_damage": abs(row["handoff_damage"] - ref["handoff_damage"]),
         "handoff_speed": _rel(row["handoff_speed"], ref["handoff_speed"]),
         "handoff_energy": _rel(row["handoff_energy"], ref["handoff_energy"]),
         "energy_budget": row["energy_budget"], "momentum_budget": row["momentum_budget"],
         "angular_momentum_budget": row["angular_momentum_budget"]}
    return {f"err_{k}": float(v) for k, v in e.items()}


def table(p: Plan) -> dict:
    """The harness table of plan ``p`` (what accuracy.json holds)."""
    cases = {c.id: c for c in p.campaign.cases}
    rows = []
    for r in p.rows:
        c = cases[r["id"]]
        row = {**{k: math.nan for k in COLUMNS}, **r, "status": cp.case_state(c), "particles": c.scene.target.particles}
        row.update(measure(c) if row["status"] == "done" else {})
        rows.append(row)
    by_id = {r["id"]: r for r in rows}
    for r in rows:  # mu_ej from the still twin (Eq. 22)
        t = by_id.get(cases[r["id"]].twin or "")
        if t is not None and t is not r and r.get("status") == t.get("status") == "done" and t["ejected_mass"] > 0:
            r["mu_ej"] = r["ejected_mass"] / t["ejected_mass"]
    ref = by_id[p.reference]
    omega0 = float(np.linalg.norm(cases[p.reference].scene.omega))
    for r in rows:
        if r["status"] == "done" and ref["status"] == "done" and r["role"] != "still-twin":
            r.update(errors(r, ref, omega0))
    sc = cases[p.reference].scene
    seeds = [r for r in rows if r["knob"] == "seed" and r["status"] == "done"]
    noise = {k: float(np.sqrt(np.mean([r[f"err_{k}"] ** 2 for r in seeds]))) if seeds else math.nan for k in ERRORS}
    return {"scene": sc.to_dict(), "reference": p.reference, "strict": STRICT, "rows": rows,
            "noise": {"runs": [r["id"] for r in seeds], "rms_error": noise},
            "columns": COLUMNS, "errors": {k: v[0] for k, v in ERRORS.items()},
            "convergence": convergence([r for r in rows if r["knob"] in ("reference", "N") and r["role"] != "still-twin"]),
            # the resolution error the N knob cannot see from below: the convergence study's
            # one-run error at the reference's N (preflight.resolution; docs/convergence.md)
            "resolution": preflight.resolution(sc.target.particles),
            "budget": {"cpu_s": float(np.nansum([_f(r.get("cpu_s")) for r in rows])),
                       "cost_s": float(np.nansum([_f(r.get("cost_s")) for r in rows])),
                       "wall_s": float(np.nansum([_f(r.get("wall_s")) for r in rows]))},
            "written": time.strftime("%Y-%m-%dT%H:%M:%S")}


def observed_order(n, f):
    """Observed convergence order p in the particle spacing h ~ N^(-1/3) from three runs at N
    ratios r (equal), and the Richardson estimate f_inf = f_1 + (f_1 - f_2) / (r_h^p - 1) (f_1 the
    finest). Returns (p, f_inf); (nan, nan) if the differences do not shrink monotonically."""
    order = np.argsort(n)[::-1]
    n, f = np.asarray(n, float)[order], np.asarray(f, float)[order]
    if len(n) < 3 or not np.all(np.isfinite(f[:3])):
        return math.nan, math.nan
    r_h = (n[0] / n[1]) ** (1.0 / 3.0)
    d21, d32 = f[0] - f[1], f[1] - f[2]
    if d21 == 0 or d32 == 0 or np.sign(d21) != np.sign(d32) or abs(d21) >= abs(d32):
        return math.nan, math.nan
    p = math.log(abs(d32 / d21)) / math.log(r_h)
    return float(p), float(f[0] + d21 / (r_h**p - 1.0))


#: observables of the resolution study (convergence.png): the family's and the hand-off speed
CONVERGENCE = {"lr_mass_fraction": "M_LR / M_tot", "ejected_mass": "ejected mass [kg]",
               "handoff_speed": "rms speed at the hand-off [m/s]"}


def convergence(rows) -> dict:
    rows = [r for r in rows if r.get("status") == "done"]
    n = [r["particles"] for r in rows]
    out = {"particles": n}
    for k in CONVERGENCE:
        f = [r[k] for r in rows]
        p, f_inf = observed_order(n, f)
        out[k] = {"values": f, "observed_order": p, "richardson": f_inf}
    return out


def write_table(p: Plan, t: dict | None = None) -> dict:
    t = table(p) if t is None else t
    os.makedirs(p.out, exist_ok=True)
    cp._write_json(p.json_file, json.loads(json.dumps(t, default=_jsonable)))
    with open(os.path.join(p.out, "accuracy.md"), "w") as f:
        f.write(markdown(t) + "\n")
    import h5py

    with h5py.File(os.path.join(p.out, "accuracy.h5"), "w") as f:
        f.attrs["reference"] = t["reference"]
        f.attrs["scene"] = json.dumps(t["scene"], default=str)
        g = f.create_group("table")
        for col, unit in COLUMNS.items():
            vals = [r.get(col, math.nan) for r in t["rows"]]
            if col in ("id", "label", "knob", "role", "status", "overrides"):
                ds = g.create_dataset(col, data=np.array([json.dumps(v) if isinstance(v, dict) else str(v)
                                                          for v in vals], dtype=object), dtype=h5py.string_dtype())
            elif col == "largest10":
                arr = np.full((len(vals), 10), np.nan)
                for i, v in enumerate(vals):
                    v = [] if isinstance(v, float) else v
                    arr[i, :len(v)] = v
                ds = g.create_dataset(col, data=arr)
            else:
                ds = g.create_dataset(col, data=np.asarray([_f(v) for v in vals], float))
            ds.attrs["unit"] = unit
    return t


def markdown(t: dict) -> str:
    """The table as markdown (what docs/accuracy.md shows): per run its cost and main errors."""
    ref = next(r for r in t["rows"] if r["role"] == "reference")
    nz = t.get("noise", {}).get("rms_error", {})

    def g(v, fmt):
        return "-" if not isinstance(v, (int, float)) or not math.isfinite(v) else format(v, fmt)

    cols = [("err_handoff_speed", ".2g"), ("err_handoff_energy", ".2g"), ("err_lr_mass_fraction", ".3f"),
            ("err_ejected_mass", ".2f"), ("err_gamma", ".2f"), ("err_delta_omega", ".3f"), ("err_largest10", ".2f")]
    out = ["| run | N | cost [s] | cost / ref | SPH steps | CPU [s] | RSS [MB] | v_rms hand-off | e hand-off | "
           "M_LR/M_tot | M_ej | gamma | spin change | 10 largest |", "|---" * 14 + "|"]
    for r in t["rows"]:
        if r["role"] == "still-twin":
            continue
        if r["status"] != "done":
            out.append(f"| {r['label']} | {r['particles']} | {r['status']} |" + " |" * 11)
            continue
        out.append(f"| {r['label']} | {r['particles']} | {g(r['cost_s'], '.1f')} | {g(r['cost_s'] / ref['cost_s'], '.2f')} | "
                   f"{g(r['sph_steps'], '.0f')} | {g(r['cpu_s'], '.0f')} | {g(r['peak_rss_mb'], '.0f')} | "
                   + " | ".join(g(r[c], f) for c, f in cols) + " |")
    out.append("| *flaw-seed noise (rms)* | | | | | | | " + " | ".join(g(nz.get(c[4:]), f) for c, f in cols) + " |")
    res = t.get("resolution") or {}
    if res:
        out.append("")
        out.append("The resolution error at the reference's N, from the convergence study (docs/convergence.md, "
                   "'N needed'; measured on two scenes, for another a guide): "
                   + "; ".join(preflight.resolution_summary(c) for c in res.values()) + ".")
    return "\n".join(out)


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)
