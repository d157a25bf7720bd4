"""Campaigns: a matrix of impacts (the method's section 3) as one resumable command.

    pyrotsph campaign CAMPAIGN.toml            run every case not finished yet, then aggregate
    pyrotsph campaign CAMPAIGN.toml --list     the cases, their IDs and states
    pyrotsph campaign CAMPAIGN.toml --case K   run case K only (one task of a SLURM job array)
    pyrotsph campaign CAMPAIGN.toml --jobs 2 --ranks 1    two cases at once, one rank each
    pyrotsph campaign CAMPAIGN.toml --plots    aggregate and draw the paper's figures

A campaign file is a base scene plus axes (docs/campaigns.md). Each case is a full scene with its
own folder ``<out>/cases/<id>``; the ID is a readable name plus a hash of the resolved scene (its
physics: not its name, output or cache settings), so it stays the same when the campaign grows.
Every case runs as its own process, ``mpirun -np R python -m pyrotsph.cli run scene.toml``; a
case is finished when its summary.json exists, an interrupted one is run again and resumes from
its checkpoints, a failed one is recorded in its status.json with the error and the rest go on.
Each rotating case has a still twin (the same impact into a non-rotating target), a case of its
own that is shared by every case with the same impact; mu_ej (Eq. 22) comes from its row.
"""
from __future__ import annotations

import argparse
import concurrent.futures as cf
import csv
import dataclasses
import itertools
import json
import math
import os
import shlex
import socket
import subprocess
import sys
import time

import numpy as np

try:  # Python >= 3.11
    import tomllib
except ImportError:  # pragma: no cover
    import tomli as tomllib

from .. import family
from .. import physics
from ..scene import MATERIAL_KEYS, Scene, SceneError, _SECTIONS, scene_from_dict

CAMPAIGN_KEYS = ("name", "out", "base", "axes", "zip", "ranks", "still_twins", "launcher")
DEFAULT_LAUNCHER = "mpirun -np {ranks}"
STILL = "still"

# short labels of common axes in the readable case names
_SHORT = {"target.period_h": "P", "target.spin_fraction": "w", "target.diameter": "D",
          "target.particles": "N", "impactor.angle_deg": "phi", "impactor.q_ratio": "Q",
          "impactor.diameter": "d", "impactor.speed": "v"}


class CampaignError(SceneError):
    """A campaign file is invalid; the message starts with the key (or case) at fault."""


def _err(path, msg):
    raise CampaignError(f"{path}: {msg}")


# ---------------------------------------------------------------------------------------------
# the campaign file -> cases
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Case:
    """One scene of the matrix. ``values`` maps each axis (dotted field) to its value here
    ("still" kept as given); ``role`` is "case" (from the axes) or "still-twin" (added for
    mu_ej); ``twin`` the ID of the still twin (its own ID for a still case, None without)."""
    index: int
    id: str
    name: str
    scene: Scene
    values: dict
    role: str
    twin: str | None
    dir: str

    @property
    def scene_file(self):
        return os.path.join(self.dir, "scene.toml")

    @property
    def status_file(self):
        return os.path.join(self.dir, "status.json")

    @property
    def summary_file(self):
        return os.path.join(self.dir, "summary.json")

    @property
    def log_file(self):
        return os.path.join(self.dir, "run.log")

    @property
    def still(self):
        return self.scene.target.omega(self.scene.material.rho0) == 0.0


@dataclasses.dataclass
class Campaign:
    name: str
    out: str
    ranks: int | None  # MPI ranks per case; None: the cores shared among the jobs
    launcher: str
    axes: list
    cases: list
    path: str | None = None

    @property
    def csv_file(self):
        return os.path.join(self.out, "campaign.csv")

    @property
    def h5_file(self):
        return os.path.join(self.out, "campaign.h5")

    def case(self, k):
        if not isinstance(k, int) or not 0 <= k < len(self.cases):
            _err("--case", f"must be an index 0..{len(self.cases) - 1}, got {k!r}")
        return self.cases[k]


def _flatten(path, v, out):
    """Nested tables of lists -> {"section.field": [values]} (dotted TOML keys nest)."""
    if isinstance(v, dict):
        for k, vv in v.items():
            _flatten(f"{path}.{k}" if path else k, vv, out)
    else:
        out[path] = v


def _check_axis(where, path, values):
    parts = path.split(".")
    if len(parts) != 2 or parts[0] not in _SECTIONS:
        _err(f"{where}.{path}", f"expected section.field with a section of {', '.join(_SECTIONS)}")
    sec, key = parts
    if sec == "material":
        if key not in MATERIAL_KEYS and key != "preset":
            _err(f"{where}.{path}", f"unknown material constant (known: preset, {', '.join(sorted(MATERIAL_KEYS))})")
    else:
        names = {f.name for f in dataclasses.fields(_SECTIONS[sec])}
        if key not in names:
            _err(f"{where}.{path}", f"unknown key (known: {', '.join(sorted(names))})")
    if path in ("output.dir", "stabilization.cache_dir"):
        _err(f"{where}.{path}", "is set by the campaign, not an axis")
    if not isinstance(values, list) or not values:
        _err(f"{where}.{path}", f"expected a non-empty list of values, got {values!r}")
    for v in values:
        if isinstance(v, (dict, list)):
            _err(f"{where}.{path}", f"values must be numbers, strings or booleans, got {v!r}")
        if v == STILL and path not in ("target.period_h", "target.spin_fraction"):
            _err(f"{where}.{path}", '"still" is a value of target.period_h or target.spin_fraction only')
    return values


def _loadable(scene: Scene) -> dict:
    """A scene as the dict scene_from_dict reads (materials flat, no None values)."""
    d = scene.to_dict()
    mat = d.pop("material")
    d["material"] = {"preset": mat["preset"], **mat["overrides"]}
    for sec in list(d):
        if isinstance(d[sec], dict):
            d[sec] = {k: (list(v) if isinstance(v, tuple) else
                          {kk: vv for kk, vv in v.items() if vv is not None} if isinstance(v, dict) else v)
                      for k, v in d[sec].items() if v is not None}
    if d.get("impactor") is None:
        d.pop("impactor", None)
    return d


def _set(d, path, value):
    sec, key = path.split(".")
    if value == STILL:
        d["target"]["period_h"] = 0.0
        d["target"].pop("spin_fraction", None)
        return
    d.setdefault(sec, {})[key] = value
    exclusive = {"target.period_h": "spin_fraction", "target.spin_fraction": "period_h",
                 "impactor.diameter": "q_ratio", "impactor.q_ratio": "diameter"}
    if path in exclusive:
        d[sec].pop(exclusive[path], None)


def _resolve(d, where) -> Scene:
    try:
        scene = scene_from_dict(d)
    except SceneError as e:
        raise CampaignError(f"{where}: {e}") from None
    if scene.impactor is None:
        _err(where, "a campaign case needs an impactor")
    if scene.target.omega(scene.material.rho0) == 0.0:  # one spelling of "still" for the hash
        scene.target.period_h, scene.target.spin_fraction = 0.0, None
    return scene


def physics_key(scene: Scene) -> str:
    """Hash of everything in the scene that changes the result (not name, output or caches;
    ``Scene.key``: fields at their defaults left out)."""
    return scene.key(length=64)


def _fmt(v):
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, (int, float)):
        return f"{v:g}".replace("+", "")  # 1e+06 -> 1e06: scene names allow no "+"
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in str(v))


def _readable(values):
    parts = [f"{_SHORT.get(p, p.split('.')[1])}{_fmt(v)}" for p, v in values.items()]
    return ("_".join(parts) or "case")[:52]


def load_campaign(path) -> Campaign:
    """Read and expand a campaign TOML file (relative ``base`` paths: from the file's folder)."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            d = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise CampaignError(f"{path}: not valid TOML: {e}") from None
    return campaign_from_dict(d, base_dir=os.path.dirname(os.path.abspath(path)), path=path)


def campaign_from_dict(d, *, base_dir=".", path=None) -> Campaign:
    """Expand a campaign dict (the TOML file's content) into its cases."""
    if not isinstance(d, dict):
        _err("campaign", "expected a table")
    for k in d:
        if k not in CAMPAIGN_KEYS:
            _err(k, f"unknown key (known: {', '.join(CAMPAIGN_KEYS)})")
    name = d.get("name", "campaign")
    if not isinstance(name, str) or not name or len(name) > 64:
        _err("name", f"expected a short name, got {name!r}")
    out = d.get("out", os.path.join("out", name))
    if not isinstance(out, str) or not out:
        _err("out", f"expected a folder path, got {out!r}")
    out = os.path.abspath(os.path.expanduser(out))
    ranks = d.get("ranks")
    if ranks is not None and (isinstance(ranks, bool) or not isinstance(ranks, int) or ranks < 1):
        _err("ranks", f"expected a positive integer (MPI ranks per case), got {ranks!r}")
    launcher = d.get("launcher", DEFAULT_LAUNCHER)
    if not isinstance(launcher, str) or "{ranks}" not in launcher:
        _err("launcher", f'expected a command with "{{ranks}}" in it, e.g. "{DEFAULT_LAUNCHER}", got {launcher!r}')
    twins = d.get("still_twins", True)
    if not isinstance(twins, bool):
        _err("still_twins", f"expected true or false, got {twins!r}")

    base = d.get("base")
    if isinstance(base, str):
        bpath = os.path.join(base_dir, os.path.expanduser(base))
        try:
            with open(bpath, "rb") as f:
                base = tomllib.load(f)
        except (OSError, tomllib.TOMLDecodeError) as e:
            _err("base", f"cannot read the scene {bpath}: {e}")
    if not isinstance(base, dict):
        _err("base", "expected an inline table [base] or the path of a scene TOML file")
    base_scene = _resolve(base, "base")
    base_d = _loadable(base_scene)

    # dimensions of the product: each axis alone, then each zip group (values advance together)
    dims, seen = [], set()
    axes = {}
    _flatten("", d.get("axes", {}), axes)
    for p, vals in axes.items():
        dims.append([(p, v) for v in _check_axis("axes", p, vals)])
        seen.add(p)
    zips = d.get("zip", [])
    if isinstance(zips, dict):
        zips = [zips]
    if not isinstance(zips, list):
        _err("zip", "expected [[zip]] tables of equally long lists")
    for i, z in enumerate(zips):
        flat = {}
        _flatten("", z, flat)
        if not flat:
            _err(f"zip[{i}]", "is empty")
        lens = {p: len(_check_axis(f"zip[{i}]", p, v)) for p, v in flat.items()}
        if len(set(lens.values())) != 1:
            _err(f"zip[{i}]", f"zipped axes need equally long lists, got lengths {lens}")
        n = next(iter(lens.values()))
        dims.append([tuple((p, flat[p][k]) for p in flat) for k in range(n)])
        for p in flat:
            if p in seen:
                _err(f"zip[{i}].{p}", "is already an axis")
            seen.add(p)
    axis_names = []
    for dim in dims:
        first = dim[0]
        axis_names += [q for q, _ in first] if isinstance(first[0], tuple) else [first[0]]

    cases, by_key = [], {}
    case_dir = os.path.join(out, "cases")

    def add(scene, values, role):
        key = physics_key(scene)
        if key in by_key:
            return by_key[key]
        cid = f"{_readable(values)}-{key[:8]}"
        scene.name = cid[:64]
        scene.output.dir = os.path.join(case_dir, cid)
        c = Case(index=len(cases), id=cid, name=_readable(values), scene=scene, values=dict(values),
                 role=role, twin=None, dir=scene.output.dir)
        try:
            scene.validate()
        except SceneError as e:
            raise CampaignError(f"case {cid}: {e}") from None
        cases.append(c)
        by_key[key] = c
        return c

    for combo in itertools.product(*dims):
        values = {}
        for item in combo:
            for p, v in (item if isinstance(item[0], tuple) else (item,)):
                values[p] = v
        sd = json.loads(json.dumps(base_d))
        for p, v in values.items():
            _set(sd, p, v)
        where = "case " + ", ".join(f"{p} = {v!r}" for p, v in values.items())
        add(_resolve(sd, where), values, "case")
    n_axis = len(cases)
    for c in cases[:n_axis]:
        if c.still:
            c.twin = c.id
            continue
        if not twins:
            continue
        sd = _loadable(c.scene)
        _set(sd, "target.period_h", STILL)
        tv = {p: v for p, v in c.values.items() if p not in ("target.period_h", "target.spin_fraction")}
        tv["target.period_h"] = STILL
        c.twin = add(_resolve(sd, f"still twin of {c.id}"), tv, "still-twin").id
    for c in cases[n_axis:]:
        c.twin = c.id
    return Campaign(name=name, out=out, ranks=ranks, launcher=launcher, axes=axis_names, cases=cases, path=path)


# ---------------------------------------------------------------------------------------------
# case files and states
# ---------------------------------------------------------------------------------------------
def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} to TOML")


def scene_toml(scene: Scene) -> str:
    """The scene as a TOML text that load_scene reads back to the same scene."""
    d = _loadable(scene)
    lines = [f"name = {_toml_value(d.pop('name'))}"]
    for sec, tab in d.items():
        lines.append(f"\n[{sec}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in tab.items() if not isinstance(v, dict)]
        for k, v in tab.items():  # sub-tables (e.g. reaccumulation.granular) after the plain keys
            if isinstance(v, dict):
                lines.append(f"\n[{sec}.{k}]")
                lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def _write_json(path, obj):
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=1, default=str)
    os.replace(tmp, path)


def read_status(case: Case) -> dict | None:
    try:
        with open(case.status_file) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def _alive(pid):
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError, TypeError, OverflowError):
        return True
    return True


def case_state(case: Case) -> str:
    """"done" (summary.json exists), "running" (by a live process on this host), "interrupted"
    (a run that stopped before its end), "failed" (see status.json's error) or "pending"."""
    if os.path.exists(case.summary_file):
        return "done"
    st = read_status(case)
    if st is None:
        return "pending"
    state = st.get("state")
    if state == "running":
        if st.get("host") == socket.gethostname() and _alive(st.get("pid")):
            return "running"
        return "interrupted"
    return state if state in ("failed", "interrupted") else "pending"


def _error_line(log_path, returncode):
    """The one line that says what went wrong: the CLI's `pyrotsph: ...` or the exception."""
    try:
        with open(log_path, errors="replace") as f:
            lines = [ln.rstrip() for ln in f.readlines()[-200:] if ln.strip()]
    except OSError:
        lines = []
    for ln in reversed(lines):
        if ln.startswith("pyrotsph:") or ln.startswith("ERROR"):
            return ln
    for ln in reversed(lines):
        if not ln.startswith((" ", "[", "\t")) and ("Error" in ln or "Exception" in ln):
            return ln
    return f"exit code {returncode}" + (f": {lines[-1]}" if lines else "")


def find_mpirun():
    """The mpirun next to this Python (the venv's), else the one on PATH."""
    exe = os.path.join(os.path.dirname(sys.executable), "mpirun")
    return exe if os.path.exists(exe) else "mpirun"


def launch_command(case: Case, ranks: int, launcher: str = DEFAULT_LAUNCHER) -> list:
    """``mpirun -np R python -m pyrotsph.cli run <case>/scene.toml --no-progress``."""
    pre = shlex.split(launcher.replace("{ranks}", str(int(ranks))))
    if pre and pre[0] == "mpirun":
        pre[0] = find_mpirun()
    return pre + [sys.executable, "-m", "pyrotsph.cli", "run", case.scene_file, "--no-progress"]


def mpirun_runner(case: Case, ranks: int, launcher: str = DEFAULT_LAUNCHER) -> int:
    """Run one case as its own process group; output appended to <case>/run.log. Returns the
    exit code."""
    with open(case.log_file, "a") as log:
        log.write(f"\n=== {time.strftime('%Y-%m-%dT%H:%M:%S')} {' '.join(launch_command(case, ranks, launcher))}\n")
        log.flush()
        proc = subprocess.Popen(launch_command(case, ranks, launcher), stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
        try:
            return proc.wait()
        except BaseException:
            proc.terminate()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
            raise


def run_case(campaign: Campaign, case: Case, ranks: int, runner=None) -> str:
    """Run one case (resuming from its checkpoints if it was interrupted) and record the
    outcome in its status.json; never raises for a failing run. Returns the final state."""
    runner = runner or (lambda c, r: mpirun_runner(c, r, campaign.launcher))
    os.makedirs(case.dir, exist_ok=True)
    before = case_state(case)
    if before == "done":
        return "done"
    prev = read_status(case) or {}
    with open(case.scene_file, "w") as f:
        f.write(scene_toml(case.scene))
    with open(os.path.join(case.dir, "case.json"), "w") as f:
        json.dump({"index": case.index, "id": case.id, "role": case.role, "twin": case.twin,
                   "values": case.values, "campaign": campaign.name}, f, indent=1)
    attempts = int(prev.get("attempts", 0)) + 1
    st = {"state": "running", "id": case.id, "index": case.index, "attempts": attempts,
          "resumed": before in ("interrupted", "failed"), "ranks": ranks, "host": socket.gethostname(),
          "pid": os.getpid(), "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
          "wall_time_s": float(prev.get("wall_time_s", 0.0)), "error": None, "log": case.log_file}
    _write_json(case.status_file, st)
    t0 = time.perf_counter()
    try:
        rc = runner(case, ranks)
        err = None if rc == 0 else _error_line(case.log_file, rc)
    except KeyboardInterrupt:
        st.update(state="interrupted", wall_time_s=st["wall_time_s"] + time.perf_counter() - t0)
        _write_json(case.status_file, st)
        raise
    except Exception as e:  # a broken runner must not stop the campaign either
        rc, err = -1, f"{type(e).__name__}: {e}"
    st["wall_time_s"] += time.perf_counter() - t0
    st["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    st["returncode"] = rc
    if rc == 0 and not os.path.exists(case.summary_file):
        err = "the run ended without writing summary.json"
    st["state"] = "done" if err is None else "failed"
    st["error"] = err
    _write_json(case.status_file, st)
    return st["state"]


def available_cores() -> int:
    """Cores this process may use: SLURM's task count inside a job, else the CPU affinity."""
    for var in ("SLURM_NTASKS", "SLURM_NPROCS"):
        if os.environ.get(var, "").isdigit():
            return int(os.environ[var])
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        return os.cpu_count() or 1


def _stab_key(case):
    from ..phases.stabilize import _cache_path

    sc = case.scene
    if not (sc.stabilization.enabled and sc.stabilization.cache):
        return None
    return _cache_path(sc)


def run_campaign(campaign: Campaign, indices=None, *, jobs=1, ranks=None, cores=None, runner=None,
                 log=print) -> dict:
    """Run the cases (all, or ``indices``) that are not finished, ``jobs`` at a time with
    ``ranks`` MPI ranks each (default: the file's ``ranks``, else cores // jobs; jobs * ranks
    <= cores). Cases sharing a stabilised target wait for
    the first of them to fill the cache. Returns {state: count} over the cases asked for."""
    jobs = int(jobs)
    cores = int(cores or available_cores())
    ranks = int(ranks or campaign.ranks or max(1, cores // max(jobs, 1)))
    if jobs < 1 or ranks < 1:
        _err("--jobs", f"jobs and ranks must be >= 1, got jobs {jobs}, ranks {ranks}")
    if jobs * ranks > cores:
        _err("--jobs", f"{jobs} jobs x {ranks} ranks = {jobs * ranks} exceeds the {cores} available cores")
    todo = [campaign.case(k) for k in (range(len(campaign.cases)) if indices is None else indices)]
    counts = {}
    queue = []
    for c in todo:
        s = case_state(c)
        if s in ("done", "running"):
            counts[s] = counts.get(s, 0) + 1
            log(f"[campaign] {c.index:4d} {c.id}: {'finished, skipped' if s == 'done' else 'running elsewhere, skipped'}")
        else:
            queue.append(c)
    running = {}
    with cf.ThreadPoolExecutor(max_workers=jobs) as pool:
        try:
            while queue or running:
                busy = {_stab_key(c) for c in running.values()}
                for c in list(queue):
                    if len(running) >= jobs:
                        break
                    k = _stab_key(c)
                    if k is not None and k in busy and not os.path.exists(k):
                        continue  # the same target is being stabilised: use its cache afterwards
                    queue.remove(c)
                    busy.add(k)
                    log(f"[campaign] {c.index:4d} {c.id}: {case_state(c)} -> running on {ranks} rank(s)")
                    running[pool.submit(run_case, campaign, c, ranks, runner)] = c
                done, _ = cf.wait(list(running), return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    c = running.pop(fut)
                    s = fut.result()
                    counts[s] = counts.get(s, 0) + 1
                    extra = "" if s == "done" else f": {(read_status(c) or {}).get('error')}"
                    log(f"[campaign] {c.index:4d} {c.id}: {s}{extra}")
        except KeyboardInterrupt:
            queue.clear()
            raise
    return counts


# ---------------------------------------------------------------------------------------------
# aggregation: one row per case
# ---------------------------------------------------------------------------------------------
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
    "wall_time_s": [("wall_time_s", "total")],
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


def sfd_slope(diameters, min_points=3):
    """Slope q of the cumulative SFD, N(>D) ~ D^q: least squares of log N against log D over
    the fragments other than the largest remnant that are at least twice as large as the
    smallest fragment (bodies of about one SPH particle are the resolution limit). NaN with
    fewer than ``min_points`` distinct sizes."""
    d = np.asarray(diameters, dtype=float)
    d = np.sort(d[np.isfinite(d) & (d > 0)])[::-1]
    if len(d) < 2:
        return math.nan
    s = family.sfd(d)
    keep = (np.arange(len(s.diameter)) >= 1) & (s.diameter >= 2.0 * d[-1])
    x, y = np.log10(s.diameter[keep]), np.log10(s.count[keep])
    if len(np.unique(x)) < min_points:
        return math.nan
    return float(np.polyfit(x, y, 1)[0])


# column -> unit; the documented table (docs/campaigns.md)
COLUMNS = {
    "index": "1", "id": "", "role": "", "status": "", "error": "", "still_id": "",
    "target_diameter_m": "m", "particles": "1", "spin_fraction": "1", "period_h": "h",
    "period_over_pcrit": "1", "impactor_diameter_m": "m", "q_ratio": "1", "speed_m_s": "m/s",
    "angle_deg": "deg",
    "lr_mass_fraction": "1", "ejected_mass_kg": "kg", "ejected_fraction": "1", "mu_ej": "1",
    "delta_omega_rad_s": "rad/s", "gamma": "1", "sfd_slope": "1", "n_fragments": "1",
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
        wall = st.get("wall_time_s")
        row = {"index": c.index, "id": c.id, "role": c.role, "status": state,
               "error": (st.get("error") or "") if state in ("failed", "interrupted") else "",
               "still_id": c.twin or "", **case_inputs(c),
               "lr_mass_fraction": f["lr_mass_fraction"], "ejected_mass_kg": f["ejected_mass_kg"],
               "ejected_fraction": f["ejected_mass_kg"] / f["total_mass_kg"],
               "mu_ej": math.nan, "delta_omega_rad_s": f["delta_omega_rad_s"], "gamma": f["gamma"],
               "sfd_slope": sfd_slope(f["sfd_diameter_m"]), "n_fragments": f["n_fragments"],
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


# ---------------------------------------------------------------------------------------------
# command line
# ---------------------------------------------------------------------------------------------
def list_cases(campaign: Campaign, out=print):
    out(f"# campaign {campaign.name}: {len(campaign.cases)} cases in {campaign.out}/cases "
        f"(SLURM: --array=0-{len(campaign.cases) - 1})")
    out("# K  state  role  id  still_twin  " + "  ".join(campaign.axes))
    for c in campaign.cases:
        vals = "  ".join(_fmt(c.values[p]) if p in c.values else "-" for p in campaign.axes)
        out(f"{c.index}  {case_state(c)}  {c.role}  {c.id}  {c.twin or '-'}  {vals}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="pyrotsph campaign", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("campaign", help="campaign TOML file")
    ap.add_argument("--list", action="store_true", help="print the cases and their states, run nothing")
    ap.add_argument("--case", type=int, action="append", metavar="K",
                    help="run case K only (repeatable); e.g. --case $SLURM_ARRAY_TASK_ID")
    ap.add_argument("--jobs", type=int, default=1, metavar="J", help="cases at once on this machine (default 1)")
    ap.add_argument("--ranks", type=int, metavar="R", help="MPI ranks per case (default: the file's ranks, else cores // jobs)")
    ap.add_argument("--cores", type=int, metavar="N", help="cores available (default: SLURM_NTASKS or the CPU affinity)")
    ap.add_argument("--launcher", help='MPI launcher, e.g. "srun -n {ranks}" (default: the file\'s, "mpirun -np {ranks}")')
    ap.add_argument("--aggregate", action="store_true", help="only write campaign.csv and campaign.h5")
    ap.add_argument("--plots", action="store_true", help="only aggregate and draw the paper's figures (PNG)")
    args = ap.parse_args(argv)
    try:
        camp = load_campaign(args.campaign)
        if args.launcher:
            if "{ranks}" not in args.launcher:
                _err("--launcher", f'needs "{{ranks}}" in it, got {args.launcher!r}')
            camp.launcher = args.launcher
        if args.list:
            list_cases(camp)
            return 0
        if args.aggregate or args.plots:
            rows, sfds = aggregate(camp)
            print(f"[campaign] {len(rows)} rows: {camp.csv_file}, {camp.h5_file}")
            if args.plots:
                from .campaign_plots import write_campaign_plots

                for p in write_campaign_plots(rows, sfds, os.path.join(camp.out, "plots")):
                    print(f"[campaign] {p}")
            return 0
        counts = run_campaign(camp, args.case, jobs=args.jobs, ranks=args.ranks, cores=args.cores)
    except CampaignError as e:
        print(f"pyrotsph: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"pyrotsph: {e}", file=sys.stderr)
        return 2
    print("[campaign] " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())))
    if not args.case:  # one task of a job array leaves the table to a final --aggregate
        aggregate(camp)
        print(f"[campaign] table: {camp.csv_file}, {camp.h5_file}")
    return 1 if counts.get("failed") else 0
