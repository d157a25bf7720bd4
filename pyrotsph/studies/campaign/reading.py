"""Reading a campaign back: one row per case from its summary.json (:data:`SUMMARY_FIELDS`),
the table campaign.csv / campaign.h5 (:func:`aggregate`, :func:`read_table`)."""
from __future__ import annotations

import csv
import json
import math
import os

import numpy as np

from ... import family, physics
from .casefiles import case_state, read_status
from .planning import Campaign, Case, _fmt


# Where the numbers of a row come from in a case's summary.json: a list of key paths, the first
# present (not null) wins. The one place to adapt when summary.json's keys change.
SUMMARY_FIELDS = {
    "lr_mass_fraction": [("largest", "mass_fraction")],
    "lr_mass_kg": [("largest", "mass")],
    "total_mass_kg": [("total_mass",)],
    # the paper's ejected mass (Eq. 22): everything but the largest remnant. Not bound.ejected_mass
    # (mass unbound from the largest remnant); when missing: total_mass - largest.mass.
    "ejected_mass_kg": [("ejected", "ejected_mass"), ("ejected_mass",)],
    "delta_omega_rad_s": [("spin_change", "delta_omega")],
    "gamma": [("momentum_transfer", "gamma")],
    "n_fragments": [("n_fragments",)],
    "wall_time_s": [("wall_time", "total"), ("wall_time_s", "total")],  # schema 2, then before
    "sfd_diameter_m": [("sfd", "diameter")],
}


def _get(d, path):
    for k in path:
        if not isinstance(d, dict) or d.get(k) is None:
            return None
        d = d[k]
    return d


def _number(v):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return math.nan
    return float(v)


def summary_fields(summary: dict) -> dict:
    """The row's numbers from a summary.json dict: a missing key or null -> NaN."""
    out = {}
    for col, paths in SUMMARY_FIELDS.items():
        v = next((x for x in (_get(summary, p) for p in paths) if x is not None), None)
        if col == "sfd_diameter_m":
            try:
                out[col] = np.asarray(v if v is not None else [], dtype=float).ravel()
            except (TypeError, ValueError):
                out[col] = np.zeros(0)
        else:
            out[col] = _number(v)
    if math.isnan(out["ejected_mass_kg"]):
        out["ejected_mass_kg"] = out["total_mass_kg"] - out["lr_mass_kg"]
    return out


def sfd_fit(summary: dict, scene) -> family.SFDFit | None:
    """The SFD's power-law fit of a case: the one its summary.json reports (``sfd.fit``, written
    by :func:`pyrotsph.family.sfd_fit` in the run: the summary and the table agree); for a
    summary written before the fit was reported, the same function on its ``sfd.diameter`` with
    the particle size of ``target.particles``. None without an SFD."""
    sfd = summary.get("sfd") if isinstance(summary, dict) else None
    if not isinstance(sfd, dict):
        return None
    fit = sfd.get("fit")
    if isinstance(fit, dict):
        kw = {f: fit.get(f) for f in ("slope", "slope_error", "d_min", "d_max", "n_sizes", "n_fragments",
                                      "particle_diameter", "multiple", "min_sizes", "samples", "reason")}
        for k in ("slope", "slope_error", "d_max"):
            kw[k] = _number(kw[k])
        return family.SFDFit(**kw)
    try:
        d = np.asarray(sfd.get("diameter") or [], dtype=float).ravel()
    except (TypeError, ValueError):
        return None
    d = d[np.isfinite(d) & (d > 0)]
    if len(d) == 0:
        return None
    return family.sfd_fit(d, family.particle_diameter(scene.target.diameter, scene.target.particles))


# column -> unit; the documented table (docs/campaigns.md)
COLUMNS = {
    "index": "1", "id": "", "role": "", "status": "", "error": "", "still_id": "",
    "target_diameter_m": "m", "particles": "1", "spin_fraction": "1", "period_h": "h",
    "period_over_pcrit": "1", "impactor_diameter_m": "m", "q_ratio": "1", "speed_m_s": "m/s",
    "angle_deg": "deg",
    "lr_mass_fraction": "1", "ejected_mass_kg": "kg", "ejected_fraction": "1", "mu_ej": "1",
    "delta_omega_rad_s": "rad/s", "gamma": "1", "sfd_slope": "1", "sfd_slope_error": "1", "sfd_fit_sizes": "1",
    "n_fragments": "1",
    "wall_time_s": "s",
}
_TEXT = ("id", "role", "status", "error", "still_id")


def case_inputs(case: Case) -> dict:
    """The resolved inputs of a case (SI; period inf and spin_fraction 0 for a still target)."""
    sc = case.scene
    rho0 = sc.material.rho0
    w = sc.target.omega(rho0)
    w_c = physics.critical_omega(rho0)
    d_imp = sc.impactor.resolved_diameter(sc.target, rho0)
    q = physics.impact_energy(d_imp, sc.target.diameter, sc.impactor.speed, rho0) / physics.q_star_d(sc.target.diameter, rho0)
    d = {"target_diameter_m": sc.target.diameter, "particles": sc.target.particles,
         "spin_fraction": w / w_c, "period_h": 2 * math.pi / w / 3600 if w > 0 else math.inf,
         "period_over_pcrit": w_c / w if w > 0 else math.inf, "impactor_diameter_m": d_imp,
         "q_ratio": q, "speed_m_s": sc.impactor.speed, "angle_deg": sc.impactor.angle_deg}
    return {k: float(v) if k != "particles" else int(v) for k, v in d.items()}


def aggregate(campaign: Campaign, write=True):
    """One row per case (dicts with COLUMNS plus one "axis:<field>" column per axis) and the
    SFD of each finished case {id: diameters}; writes campaign.csv and campaign.h5."""
    rows, sfds = [], {}
    for c in campaign.cases:
        state = case_state(c)
        st = read_status(c) or {}
        summ = {}
        if state == "done":
            try:
                with open(c.summary_file) as f:
                    summ = json.load(f)
            except (OSError, ValueError) as e:
                state, st = "failed", {**st, "error": f"unreadable summary.json: {e}"}
        f = summary_fields(summ)
        sfds[c.id] = f["sfd_diameter_m"]
        fit = sfd_fit(summ, c.scene)
        wall = st.get("wall_time_s")
        row = {"index": c.index, "id": c.id, "role": c.role, "status": state,
               "error": (st.get("error") or "") if state in ("failed", "interrupted") else "",
               "still_id": c.twin or "", **case_inputs(c),
               "lr_mass_fraction": f["lr_mass_fraction"], "ejected_mass_kg": f["ejected_mass_kg"],
               "ejected_fraction": f["ejected_mass_kg"] / f["total_mass_kg"],
               "mu_ej": math.nan, "delta_omega_rad_s": f["delta_omega_rad_s"], "gamma": f["gamma"],
               "sfd_slope": fit.slope if fit else math.nan,
               "sfd_slope_error": fit.slope_error if fit else math.nan,
               "sfd_fit_sizes": float(fit.n_sizes) if fit else math.nan, "n_fragments": f["n_fragments"],
               "wall_time_s": _number(wall) if wall is not None else f["wall_time_s"]}
        for p in campaign.axes:
            row[f"axis:{p}"] = _fmt(c.values[p]) if p in c.values else ""
        rows.append(row)
    by_id = {r["id"]: r for r in rows}
    for r in rows:
        t = by_id.get(r["still_id"])
        if t is not None and np.isfinite(r["ejected_mass_kg"]) and np.isfinite(t["ejected_mass_kg"]) \
                and t["ejected_mass_kg"] > 0 and r["ejected_mass_kg"] >= 0:
            r["mu_ej"] = family.ejected_mass_ratio(r["ejected_mass_kg"], t["ejected_mass_kg"])
    if write:
        os.makedirs(campaign.out, exist_ok=True)
        _write_csv(campaign.csv_file, rows)
        _write_h5(campaign.h5_file, campaign, rows, sfds)
    return rows, sfds


def _columns(rows):
    return list(rows[0]) if rows else list(COLUMNS)


def _write_csv(path, rows):
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=_columns(rows))
        w.writeheader()
        for r in rows:
            w.writerow({k: (repr(float(v)) if isinstance(v, (float, np.floating)) else v) for k, v in r.items()})
    os.replace(tmp, path)


def _write_h5(path, campaign, rows, sfds):
    import h5py

    tmp = f"{path}.tmp{os.getpid()}"
    with h5py.File(tmp, "w") as f:
        f.attrs["campaign"] = campaign.name
        f.attrs["columns"] = json.dumps(_columns(rows))
        g = f.create_group("table")
        for col in _columns(rows):
            vals = [r[col] for r in rows]
            if col in _TEXT or col.startswith("axis:"):
                ds = g.create_dataset(col.replace("/", "|"), data=np.array(vals, dtype=object),
                                      dtype=h5py.string_dtype())
            else:
                ds = g.create_dataset(col, data=np.asarray(vals, dtype=float))
            ds.attrs["unit"] = COLUMNS.get(col, "")
        s = f.create_group("sfd")
        for cid, d in sfds.items():
            if len(d):
                s.create_dataset(cid, data=np.asarray(d, dtype=float)).attrs["unit"] = "m"
    os.replace(tmp, path)


def read_table(path):
    """campaign.h5 -> (rows as dicts, {id: SFD diameters [m]})."""
    import h5py

    with h5py.File(path, "r") as f:
        cols = json.loads(f.attrs["columns"])
        data = {}
        for col in cols:
            ds = f["table"][col.replace("/", "|")]
            data[col] = [x.decode() if isinstance(x, bytes) else x for x in ds[()]] \
                if h5py.check_string_dtype(ds.dtype) else list(ds[()])
        sfds = {k: f["sfd"][k][()] for k in f.get("sfd", {})}
    n = len(data[cols[0]]) if cols else 0
    rows = [{c: data[c][i] for c in cols} for i in range(n)]
    for r in rows:
        r["index"] = int(r["index"])
    return rows, sfds
