"""The accuracy-cost harness (issue 10): run time against error on a real impact.

    pyrotsph accuracy SCENE [--particles N] [--knobs N,courant,gravity,...] [--pairs]
                            [--budget SECONDS] [--jobs J] [--wrap CMD] [--out DIR] [--set k=v ...]
    pyrotsph accuracy SCENE --report       only (re)write the table and the figures

A reference run (the scene at ``--particles`` with the strictest numerics of :data:`STRICT`) and
variants that change one knob of :data:`KNOBS` at a time (and the interacting :data:`PAIRS`).
Every run is a case of :mod:`pyrotsph.studies.campaign` (its own folder ``<out>/cases/<id>``, the ID a
readable label plus the hash of the resolved scene; a finished case is skipped, an interrupted
one resumes), run as ``[wrap] mpirun -np 1 python -m pyrotsph.cli run`` with its CPU time and
peak memory taken from the kernel (``os.wait4``). The reference and the resolution series also
get a still twin (a non-rotating target), for mu_ej.

For each run the table (accuracy.json, accuracy.h5; keys in :data:`COLUMNS` and docs/accuracy.md)
holds the observables, their errors against the reference (:data:`ERRORS`) and the cost; the
figures (accuracy_<observable>.png: wall time against error with the Pareto front, each point
labelled with its knob; convergence.png: M_LR/M_tot and the ejected mass against N with the
observed order and the Richardson estimate) go next to it.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import shlex
import subprocess
import sys
import time

import numpy as np

try:  # Python >= 3.11
    import tomllib
except ImportError:  # pragma: no cover
    import tomli as tomllib

from . import campaign as cp
from ..scene import SceneError, scene_from_dict

# the reference's numerics: tighter than the defaults where the budget allows (gravity exact to
# the tree's best, time step 0.2 of Courant's, N-body step factor 0.1)
STRICT = {"numerics.theta": 0.5, "numerics.gravity_order": 3, "numerics.gravity_reuse": 0.0,
          "numerics.courant": 0.2, "reaccumulation.dt_factor": 0.1}


def _scale(field, factor, integer=False):
    def f(ref):
        v = _get(ref, field) * factor
        return {field: int(round(v)) if integer else v}
    return f


#: knob -> [(label, overrides or a function of the reference's scene dict -> overrides)]
KNOBS = {  # in the order of the plan: the first variant of every knob, then the others
    # other flaw seeds: the run-to-run noise of the observables (the floor below which a knob
    # "changes nothing" in a single run)
    "seed": [("flaw seed" if k == 1 else f"flaw seed +{k}", (lambda k: lambda ref: {"numerics.seed": _get(ref, "numerics.seed") + k})(k))
             for k in (1, 2, 3)],
    "N": [("N/2", _scale("target.particles", 0.5, True)), ("N/4", _scale("target.particles", 0.25, True))],
    "gravity": [("no SPH gravity", {"numerics.gravity": False})],
    # numerics.auto: what it switches off on this scene (scene.auto_decisions)
    "auto": [("auto", lambda ref: _auto_overrides(ref))],
    "courant": [("C=0.4", {"numerics.courant": 0.4}), ("C=0.3", {"numerics.courant": 0.3})],
    "cd": [("Cd=0", {"numerics.cd": 0.0}), ("Cd=1", {"numerics.cd": 1.0})],
    "reuse": [("reuse 2 s", {"numerics.gravity_reuse": 2.0}), ("reuse 0.5 s", {"numerics.gravity_reuse": 0.5})],
    "theta": [("theta=1", {"numerics.theta": 1.0})],
    "correction": [("no correction", {"numerics.correction": False})],
    "evolve_h": [("h const", {"numerics.evolve_h": False})],
    "hooke_rotation": [("no Jaumann", {"numerics.hooke_rotation": False})],
    "energy": [("E standard", lambda ref: {"numerics.energy": "compatible" if _get(ref, "numerics.energy") == "standard"
                                           else "standard"})],
    "handoff": [("hand-off x0.6", _scale("numerics.end_time", 0.6)), ("hand-off x1.5", _scale("numerics.end_time", 1.5))],
    "merging": [("f_v=1", {"reaccumulation.merge_speed_factor": 1.0}),
                ("f_w=0.5", {"reaccumulation.merge_spin_factor": 0.5})],
    "nbody_dt": [("N-body dt x4", _scale("reaccumulation.dt_factor", 4.0))],
    "order": [("monopole", {"numerics.gravity_order": 0})],
    "divergence": [("div=0.005", {"numerics.courant_divergence": 0.005})],
    "scales": [("s_S x10", _scale("numerics.scale_S", 10.0))],
    "astress": [("astress 0.3", {"numerics.astress": 0.3})],
    "balsara": [("Balsara", {"numerics.balsara": True})],
    # the named presets (scene.PRESETS), every value of the preset forced onto the reference
    "preset": [(f"preset {name}", (lambda name: lambda ref: _preset_overrides(name))(name))
               for name in ("fast", "balanced", "accurate")],
}
#: pairs of knobs that interact: (label, [knob variant labels whose overrides are combined])
PAIRS = [("C=0.4 + reuse 2 s", ["C=0.4", "reuse 2 s"]),
         ("N/2 + C=0.4", ["N/2", "C=0.4"]),
         ("no SPH gravity + hand-off x1.5", ["no SPH gravity", "hand-off x1.5"]),
         ("theta=1 + monopole", ["theta=1", "monopole"]),
         ("Cd=0 + no SPH gravity", ["Cd=0", "no SPH gravity"])]
DEFAULT_KNOBS = ["scene"] + [k for k in KNOBS if k != "preset"]  # presets: --knobs preset, once defined

#: observable -> (how its error against the reference is measured, unit of the error)
ERRORS = {
    "lr_mass_fraction": ("|f - f_ref|, f = M_LR/M_tot", "1"),
    "ejected_mass": ("|M_ej - M_ej,ref| / M_ej,ref, M_ej = all fragments but the largest (Eq. 22)", "1"),
    "mu_ej": ("|mu - mu_ref| / mu_ref (runs with a still twin)", "1"),
    "delta_omega": ("|dw - dw_ref| / w_0, dw the largest remnant's spin change, w_0 the target's spin", "1"),
    "gamma": ("|gamma - gamma_ref|", "1"),
    "largest10": ("rms over k <= 10 of ln(D_k / D_k,ref), the k-th largest fragment's diameter", "1"),
    "handoff_damage": ("|<D>_m - <D>_m,ref|, the mass-weighted mean damage at the hand-off", "1"),
    "handoff_speed": ("|v_rms - v_rms,ref| / v_rms,ref, mass-weighted rms speed at the hand-off", "1"),
    "handoff_energy": ("|<e>_m - <e>_m,ref| / <e>_m,ref, mass-weighted specific internal energy", "1"),
    "energy_budget": ("|max relative energy error of the fragmentation phase| (own budget, not vs ref)", "1"),
    "momentum_budget": ("|max relative momentum error of the fragmentation phase| (own budget)", "1"),
    "angular_momentum_budget": ("|max relative angular-momentum error of the fragmentation phase| (own)", "1"),
}
#: observables shown in the figures
PLOTTED = ("lr_mass_fraction", "ejected_mass", "delta_omega", "gamma", "largest10", "handoff_damage",
           "handoff_speed", "mu_ej")
#: columns of a row (accuracy.json "rows", accuracy.h5 /table) -> unit
COLUMNS = {
    "id": "", "label": "", "knob": "", "role": "", "status": "", "overrides": "", "particles": "1",
    # observables
    "lr_mass_fraction": "1", "ejected_mass": "kg", "mu_ej": "1", "delta_omega": "rad/s", "gamma": "1",
    "largest10": "m", "n_fragments": "1", "handoff_damage": "1", "handoff_speed": "m/s",
    "handoff_energy": "J/kg", "energy_budget": "1", "momentum_budget": "1", "angular_momentum_budget": "1",
    # cost
    "cost_s": "s", "wall_s": "s", "wall_stabilization_s": "s", "wall_fragmentation_s": "s", "wall_nbody_s": "s",
    "cpu_s": "s", "peak_rss_mb": "MB", "sph_steps": "1", "nbody_steps": "1",
    # errors against the reference (ERRORS)
    **{f"err_{k}": "1" for k in ERRORS},
}
FILENAME = "accuracy.json"


def _auto_overrides(ref):
    from ..scene import auto_decisions

    sc = scene_from_dict(json.loads(json.dumps(ref)))
    o = {d["field"]: (None if d["value"] == "off" else d["value"]) for d in auto_decisions(sc) if d["value"] is not None}
    return {**o, "numerics.auto": True}


def _preset_overrides(name):
    from ..scene import PRESETS

    if name not in PRESETS:
        raise SceneError(f"--knobs preset: no preset {name!r} in scene.PRESETS")
    return {f"{sec}.{k}": v for sec, tab in PRESETS[name].items() for k, v in tab.items()}


def _get(d, dotted):
    sec, key = dotted.split(".")
    return d[sec][key] if key in d.get(sec, {}) else getattr(_defaults()[sec], key)


def _defaults():
    from ..scene import Scene

    s = Scene()
    return {"numerics": s.numerics, "reaccumulation": s.reaccumulation, "target": s.target,
            "impactor": s.impactor, "stabilization": s.stabilization, "output": s.output}


def _set(d, dotted, value):
    sec, key = dotted.split(".")
    if value is None:
        d.setdefault(sec, {}).pop(key, None)
    else:
        d.setdefault(sec, {})[key] = value
    if dotted == "numerics.energy" and value == "compatible":
        d["numerics"]["scheme"] = "leapfrog"  # the compatible scheme needs kick-drift-kick


# ---------------------------------------------------------------------------------------------
# the plan: reference + variants as campaign cases
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Plan:
    campaign: cp.Campaign
    reference: str  # case ID
    rows: list  # [{"id", "label", "knob", "role", "overrides"}] in run order
    out: str

    @property
    def json_file(self):
        return os.path.join(self.out, FILENAME)


def _resolved(d, where):
    try:
        return cp._resolve(d, where)
    except SceneError as e:
        raise SceneError(f"{where}: {e}") from None


def plan(base: dict, *, out: str, particles=None, knobs=None, pairs=True, still=True, budget=None,
         seconds_per_run=None, labels=None) -> Plan:
    """The cases of a harness on scene dict ``base``: the reference (``base`` at ``particles``
    with :data:`STRICT`), one variant per entry of each knob in ``knobs`` (default all), the
    :data:`PAIRS` among them, and still twins of the reference and the N variants. ``budget``
    [s of one core] with ``seconds_per_run`` drops the variants (pairs first, then the knobs from
    the end of the list) that would not fit."""
    knobs = DEFAULT_KNOBS if knobs is None else list(knobs)
    for k in knobs:
        if k not in KNOBS and k != "scene":
            raise SceneError(f"--knobs: unknown knob {k!r} (known: scene, {', '.join(KNOBS)})")
    ref = json.loads(json.dumps(base))
    ref.pop("name", None)
    if particles:
        _set(ref, "target.particles", int(particles))
    for k, v in STRICT.items():
        _set(ref, k, v)
    ref.setdefault("output", {}).update({"dump": False, "snapshots": 2})
    ref["stabilization"] = {**ref.get("stabilization", {}), "cache_dir": os.path.join(os.path.abspath(out), "cache")}
    ref_scene = _resolved(ref, "reference")
    ref = cp._loadable(ref_scene)  # every field explicit: variants change exactly theirs
    by_label = {}
    entries = [("reference", "reference", {})]
    if "scene" in knobs:  # the scene's own values of what STRICT tightens
        b = cp._loadable(_resolved({**json.loads(json.dumps(base)), "output": {}}, "scene"))
        own = {k: _get(b, k) for k in STRICT}
        entries.append(("scene", "scene as given", own))
        if "auto" in knobs:  # what auto saves on the scene's own numerics
            d = json.loads(json.dumps(ref))
            for k, v in own.items():
                _set(d, k, v)
            entries.append(("auto", "scene + auto", {**own, **_auto_overrides(d)}))
    for first in (True, False):  # the first variant of every knob, then the others
        for k in knobs:
            n1 = 2 if k == "N" else 1  # the N series complete early (convergence)
            for label, ov in (KNOBS.get(k, [])[:n1] if first else KNOBS.get(k, [])[n1:]):
                o = ov(ref) if callable(ov) else dict(ov)
                by_label[label] = o
                entries.append((k, label, o))
    if pairs:
        for label, parts in PAIRS:
            if all(p in by_label for p in parts):
                o = {}
                for p in parts:
                    o.update(by_label[p])
                entries.append(("pair", label, o))
    if labels is not None:  # only these variants (by label), in this order
        entries = [e for e in entries if e[0] == "reference"] + \
            sorted((e for e in entries if e[1] in labels), key=lambda e: list(labels).index(e[1]))
    cases, rows, by_key = [], [], {}
    case_dir = os.path.join(os.path.abspath(out), "cases")

    def add(d, label, knob, role, overrides):
        sc = _resolved(d, f"variant {label!r}")
        key = cp.physics_key(sc)
        if key in by_key:  # the same physics as another entry (e.g. a knob at the reference value)
            return by_key[key]
        cid = f"{cp._fmt(label)}-{key[:8]}"
        sc.name = cid[:64]
        sc.output.dir = os.path.join(case_dir, cid)
        c = cp.Case(index=len(cases), id=cid, name=label, scene=sc.validate(), values=dict(overrides),
                    role=role, twin=None, dir=sc.output.dir)
        cases.append(c)
        by_key[key] = c
        rows.append({"id": cid, "label": label, "knob": knob, "role": role, "overrides": dict(overrides)})
        return c

    for knob, label, o in entries:
        d = json.loads(json.dumps(ref))
        for k, v in o.items():
            _set(d, k, v)
        c = add(d, label, knob, "reference" if knob == "reference" else "variant", o)
        if still and knob in (("reference",) if still == "reference" else ("reference", "N")) and c.role != "still-twin":
            sd = cp._loadable(c.scene)
            cp._set(sd, "target.period_h", cp.STILL)
            t = add(sd, f"{label} still", knob, "still-twin", {**o, "target.period_h": 0.0})
            c.twin = t.id
            t.twin = t.id
    if budget is not None and seconds_per_run:  # keep what fits, in plan order (twins after theirs)
        cases = cases[:max(1, int(budget // seconds_per_run))]
        kept = {c.id for c in cases}
        rows = [r for r in rows if r["id"] in kept]
        for c in cases:
            c.twin = c.twin if c.twin in kept else None
    camp = cp.Campaign(name="accuracy", out=os.path.abspath(out), ranks=1, launcher=cp.DEFAULT_LAUNCHER,
                       axes=[], cases=cases)
    return Plan(campaign=camp, reference=cases[0].id, rows=rows, out=os.path.abspath(out))


# ---------------------------------------------------------------------------------------------
# running: the campaign machinery with a runner that measures the cost
# ---------------------------------------------------------------------------------------------
def measured_runner(wrap=None):
    """A campaign runner: ``[wrap] mpirun -np R python -m pyrotsph.cli run`` with the CPU time
    (user + system) and peak RSS of the whole process tree from ``os.wait4``, added to
    <case>/cost.json over attempts."""
    pre = shlex.split(wrap) if wrap else []

    def run(case, ranks):
        cmd = pre + cp.launch_command(case, ranks)
        with open(case.log_file, "a") as log:
            log.write(f"\n=== {time.strftime('%Y-%m-%dT%H:%M:%S')} {' '.join(cmd)}\n")
            log.flush()
            proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
            try:
                _, status, ru = os.wait4(proc.pid, 0)
            except BaseException:
                proc.terminate()
                proc.wait()
                raise
            proc.returncode = os.waitstatus_to_exitcode(status)
        path = os.path.join(case.dir, "cost.json")
        old = {}
        if os.path.exists(path):
            with open(path) as f:
                old = json.load(f)
        cost = {"cpu_s": old.get("cpu_s", 0.0) + ru.ru_utime + ru.ru_stime,
                "peak_rss_mb": max(old.get("peak_rss_mb", 0.0), ru.ru_maxrss / 1024.0),
                "attempts": old.get("attempts", 0) + 1, "ranks": ranks}
        cp._write_json(path, cost)
        return proc.returncode

    return run


def run(p: Plan, *, jobs=1, wrap=None, runner=None, shard=None, log=print) -> dict:
    """Run the cases not finished yet (``jobs`` at a time, one rank each; ``shard`` (i, n): only
    the cases with index % n == i, for n processes that share the work); returns {state: count}."""
    idx = None if shard is None else [c.index for c in p.campaign.cases if c.index % shard[1] == shard[0]]
    return cp.run_campaign(p.campaign, idx, jobs=jobs, ranks=1, cores=max(jobs, 1),
                           runner=runner or measured_runner(wrap), log=log)


# ---------------------------------------------------------------------------------------------
# the table
# ---------------------------------------------------------------------------------------------
def _json(path):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def _f(v):
    return float(v) if isinstance(v, (int, float)) and not isinstance(v, bool) else math.nan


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
           "mu_ej": math.nan}
    cons = (s.get("conservation") or {}).get("fragmentation") or {}
    for k in ("energy", "momentum", "angular_momentum"):
        row[f"{k}_budget"] = abs(_f((cons.get(k) or {}).get("max_rel_error")))
    wall = s.get("wall_time_s") or {}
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
    return "\n".join(out)


def _jsonable(v):
    if isinstance(v, (np.floating, np.integer)):
        return v.item()
    if isinstance(v, np.ndarray):
        return v.tolist()
    return str(v)


def pareto(cost, err):
    """Indices of the Pareto front (no other point is both cheaper and at least as accurate)."""
    pts = [(c, e, i) for i, (c, e) in enumerate(zip(cost, err)) if math.isfinite(c) and math.isfinite(e)]
    pts.sort()
    front, best = [], math.inf
    for c, e, i in pts:
        if e < best:
            front.append(i)
            best = e
    return front


def write_figures(p: Plan, t: dict) -> list:
    """accuracy_<observable>.png (wall time against error, Pareto front, labels) and
    convergence.png; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in t["rows"] if r.get("status") == "done" and r["role"] != "still-twin"]
    paths = []
    floor = 1e-4
    for obs in PLOTTED:
        cost = [r["cost_s"] for r in rows]
        err = [r.get(f"err_{obs}", math.nan) for r in rows]
        if not any(math.isfinite(e) for e in err):
            continue
        fig, ax = plt.subplots(figsize=(7.5, 5.0))
        shown = [max(e, floor) if math.isfinite(e) else math.nan for e in err]
        for r, c, e in zip(rows, cost, shown):
            if not math.isfinite(e):
                continue
            mk = "*" if r["role"] == "reference" else ("s" if r["knob"] == "pair" else "o")
            ax.scatter(c, e, marker=mk, s=60 if mk == "*" else 25, color="C3" if r["knob"] == "N" else "C0", zorder=3)
            ax.annotate(r["label"], (c, e), fontsize=6.5, xytext=(3, 2), textcoords="offset points")
        front = pareto(cost, err)
        fc = [cost[i] for i in front]
        fe = [shown[i] for i in front]
        ax.step(fc, fe, where="post", color="C2", lw=1.2, label="Pareto front", zorder=2)
        nz = t.get("noise", {}).get("rms_error", {}).get(obs, math.nan)
        if math.isfinite(nz) and nz > 0:
            ax.axhspan(floor, max(nz, floor), color="0.85", zorder=1,
                       label=f"flaw-seed noise (rms of {len(t['noise']['runs'])} seeds)")
        ax.set_yscale("log")
        ax.set_xlabel("cost: CPU time less the (cached) stabilisation's share, 1 rank [s]")
        ax.set_ylabel(f"error: {ERRORS[obs][0][:60]}")
        ax.set_title(f"{t['reference'][:30]}…: {obs} (errors < {floor:g} drawn at {floor:g})", fontsize=9)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = os.path.join(p.out, f"accuracy_{obs}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    conv = t["convergence"]
    if len(conv["particles"]) >= 2:
        fig, axs = plt.subplots(1, len(CONVERGENCE), figsize=(4.3 * len(CONVERGENCE), 3.8))
        for ax, (k, lab) in zip(axs, CONVERGENCE.items()):
            n, f = np.asarray(conv["particles"], float), np.asarray(conv[k]["values"], float)
            o = np.argsort(n)
            nz = t.get("noise", {}).get("rms_error", {}).get(k, math.nan)  # absolute for M_LR/M_tot, else relative
            yerr = (nz if k == "lr_mass_fraction" else nz * np.abs(f[o])) if math.isfinite(nz) else None
            ax.errorbar(n[o], f[o], yerr=yerr, fmt="o-", color="C3", capsize=3,
                        label="+- flaw-seed noise (rms)" if yerr is not None else None)
            pk, fi = conv[k]["observed_order"], conv[k]["richardson"]
            if math.isfinite(fi):
                ax.axhline(fi, ls="--", color="k", lw=0.8, label=f"Richardson {fi:.4g} (p = {pk:.2f} in h)")
            else:
                ax.plot([], [], " ", label="no monotone convergence: no order / Richardson estimate")
            ax.set_xscale("log")
            ax.set_xlabel("target particles N")
            ax.set_ylabel(lab)
            ax.legend(fontsize=7)
        fig.tight_layout()
        path = os.path.join(p.out, "convergence.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


# ---------------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------------
def _value(s):
    try:
        return json.loads(s)
    except json.JSONDecodeError:
        return s


def load_base(path, sets=()):
    with open(path, "rb") as f:
        try:
            d = tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise SceneError(f"{path}: not valid TOML: {e}") from None
    for s in sets:
        if "=" not in s or "." not in s.split("=", 1)[0]:
            raise SceneError(f"--set: expected section.key=value, got {s!r}")
        k, v = s.split("=", 1)
        _set(d, k.strip(), _value(v.strip()))
    scene_from_dict(json.loads(json.dumps(d)))  # validate early: errors name the field
    return d


def parser():
    ap = argparse.ArgumentParser(prog="pyrotsph accuracy", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", help="scene TOML file")
    ap.add_argument("--out", help="folder of the harness (default out/accuracy/<scene name>)")
    ap.add_argument("--particles", type=int, help="target particles of the reference (default: the scene's)")
    ap.add_argument("--knobs", help=f"comma-separated knobs (default all: {','.join(KNOBS)})")
    ap.add_argument("--no-pairs", action="store_true", help="no interacting pairs")
    ap.add_argument("--labels", help="only the variants with these labels (comma-separated, in this order)")
    ap.add_argument("--no-still", action="store_true", help="no still twins (no mu_ej)")
    ap.add_argument("--still-reference-only", action="store_true", help="a still twin for the reference only")
    ap.add_argument("--budget", type=float, metavar="SECONDS",
                    help="CPU seconds for the whole harness; with the reference measured, drop what does not fit")
    ap.add_argument("--jobs", type=int, default=1, help="cases at once (1 rank each)")
    ap.add_argument("--wrap", help="a command prefix of every case, e.g. a CPU-slot wrapper")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override a scene field of the reference (repeatable)")
    ap.add_argument("--shard", metavar="I/N", help="run only the cases with index %% N == I (N processes share a harness)")
    ap.add_argument("--report", action="store_true", help="only write the table and the figures")
    ap.add_argument("--list", action="store_true", help="print the cases, run nothing")
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        if not os.path.isfile(args.scene):
            raise SceneError(f"{args.scene}: no such scene file")
        base = load_base(args.scene, args.set)
        out = args.out or os.path.join("out", "accuracy", str(base.get("name", "scene")))
        knobs = [k.strip() for k in args.knobs.split(",")] if args.knobs else None
        kw = dict(out=out, particles=args.particles, knobs=knobs, pairs=not args.no_pairs,
                  labels=[x.strip() for x in args.labels.split(",")] if args.labels else None, still=False if args.no_still else "reference" if args.still_reference_only else True)
        p = plan(base, **kw)
        if args.budget is not None and not args.report:
            ref = p.campaign.cases[0]
            if cp.case_state(ref) != "done":  # measure the reference first, then fit the rest
                run(dataclasses.replace(p, campaign=dataclasses.replace(p.campaign, cases=[ref])),
                    wrap=args.wrap)
            cost = _json(os.path.join(ref.dir, "cost.json")) or {}
            per_run = _f(cost.get("cpu_s"))
            if math.isfinite(per_run) and per_run > 0:
                p = plan(base, **kw, budget=args.budget, seconds_per_run=per_run)
                print(f"[accuracy] budget {args.budget:g} CPU s at ~{per_run:.0f} s per run: "
                      f"{len(p.campaign.cases)} cases")
        if args.list:
            cp.list_cases(p.campaign)
            return 0
        shard = None
        if args.shard:
            try:
                i, n = (int(x) for x in args.shard.split("/"))
                assert 0 <= i < n
            except (ValueError, AssertionError):
                raise SceneError(f"--shard: expected I/N with 0 <= I < N, got {args.shard!r}") from None
            shard = (i, n)
        counts = {} if args.report else run(p, jobs=args.jobs, wrap=args.wrap, shard=shard)
        t = write_table(p)
        for path in write_figures(p, t):
            print(f"[accuracy] {path}")
        print(f"[accuracy] table: {p.json_file} ({', '.join(f'{v} {k}' for k, v in sorted(counts.items())) or 'report'})")
        return 1 if counts.get("failed") else 0
    except (SceneError, OSError) as e:
        print(f"pyrotsph: {e}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
