"""pyrotsph and the method's reference code (OpenSPH) side by side on one scene, phase by phase
(issue 21; docs/reference.md).

    PY=.venv/bin/python; H=benchmarks/reference/compare.py
    $PY $H sph default10k_still --code opensph [--particles N] [--osph key=value ...] [--label L]
    $PY $H sph default10k_still --code pyrotsph [--ranks 2] [--set numerics.key=value ...] [--label L]
    $PY $H nbody default10k_still --sph opensph:LABEL --nbody pyrotsph [--days 5]
    $PY $H table                     # markdown tables of every row, and the figures

OpenSPH runs as a tool (shared/tools/opensph, built once with its build.sh; ``OSPH_IMPACT`` = the
path of its binary BUILD_DIR/build/osph_impact, or ``osph_impact`` on PATH): its own preset, the scene's keys, and ``--osph`` overrides.
pyrotsph runs the same scene through its library (``--set`` overrides the scene). Labels: ``opensph*``
selects ``numerics.preset = "opensph"`` (OpenSPH's preset as it runs, its warm start with a
short stabilisation included); ``reference*`` the preset ``reference`` (OpenSPH's numerics) with
its 10 s stabilisation at 0.01 /s and its impactor offset, from pyrotsph's cold start (the
stabilisation may stop early once quiet); ``defaults*`` the default experiment's numerics and
stabilisation of inputs/default.toml.

Every run goes to runs/reference/<scene>/<code>-<label>/ and appends one row to
benchmarks/results/reference/sph.jsonl or nbody.jsonl: the scene, the code and its version
(git commit of this repository, or OpenSPH's commit from its build_info.txt), every setting
that made it, the wall time, the machine load, and the observables of states.py at every
snapshot (pyrotsph: each second of the SPH phase; OpenSPH: the hand-off). The N-body cells read a
hand-off of either code (through the tool's converters), run the N-body phase of either code
for the same length, and summarise the family with the tool's summarize.py (one definition for
both: the largest sphere is the largest remnant, M_ej = M_tot - M_LR).
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))
REPO = os.path.dirname(os.path.dirname(HERE))
sys.path.insert(0, HERE)
import states  # noqa: E402

TOOL = os.environ.get("OSPH_TOOL", os.path.join(REPO, "..", "shared", "tools", "opensph"))
OSPH = os.environ.get("OSPH_IMPACT") or shutil.which("osph_impact") or ""
RUNS = os.path.join(REPO, "runs", "reference")
RESULTS = os.path.join(REPO, "benchmarks", "results", "reference")
PY = sys.executable
DAY = 86400.0

#: the compared scenes: a still or spinning basalt target, an impactor given by diameter [m] or
#: Q/Q*_D, speed [m/s], angle [deg] (> 0 prograde), the SPH phase's length [s]
SCENES = {
    "default10k_p3h": dict(D=10e3, n=10000, period_h=3.0, d_imp=569.2, v=5e3, angle=45.0, t_sph=10.0),
    "default10k_still": dict(D=10e3, n=10000, period_h=0.0, d_imp=569.2, v=5e3, angle=45.0, t_sph=10.0),
    "retro10k_p3h": dict(D=10e3, n=10000, period_h=3.0, d_imp=569.2, v=5e3, angle=-45.0, t_sph=10.0),
    "qstar100km_headon": dict(D=100e3, n=10000, period_h=0.0, q=1.0, v=5e3, angle=0.0, t_sph=100.0),
    "qstar1km_headon": dict(D=1e3, n=10000, period_h=0.0, q=1.0, v=5e3, angle=0.0, t_sph=2.0),
    "default2k_still": dict(D=10e3, n=2000, period_h=0.0, d_imp=569.2, v=5e3, angle=45.0, t_sph=10.0),
}


def _impactor_diameter(sc):
    if "d_imp" in sc:
        return sc["d_imp"]
    from pyrotsph import physics

    return float(physics.impactor_diameter(sc["q"], sc["D"], sc["v"]))


def _load():
    return os.getloadavg()[0]


def _git_version():
    try:
        rev = subprocess.run(["git", "-C", REPO, "rev-parse", "--short", "HEAD"], capture_output=True, text=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", REPO, "status", "--porcelain", "--untracked-files=no", "pyrotsph", "lammps_plugin"],
                               capture_output=True, text=True).stdout.strip()
        return rev + ("+dirty" if dirty else "")
    except OSError:
        return "unknown"


def _osph_version():
    info = os.path.join(os.path.dirname(os.path.dirname(OSPH)), "build_info.txt")
    if os.path.exists(info):
        kv = dict(line.strip().split("=", 1) for line in open(info) if "=" in line)
        return f"OpenSPH {kv.get('opensph_version', '?')} ({kv.get('opensph_commit', '?')[:10]}, {kv.get('flags', '')})"
    return "OpenSPH (unknown build)"


def _append(name, row):
    os.makedirs(RESULTS, exist_ok=True)
    with open(os.path.join(RESULTS, name), "a") as f:
        f.write(json.dumps(row, separators=(",", ":")) + "\n")


def read_rows(name):
    p = os.path.join(RESULTS, name)
    if not os.path.exists(p):
        return []
    return [json.loads(line) for line in open(p) if line.strip()]


# --- OpenSPH --------------------------------------------------------------------------------------

def osph_keys(sc, n, extra):
    keys = dict(target_diameter=sc["D"], target_particles=n, target_period=sc["period_h"],
                impactor_diameter=_impactor_diameter(sc), impact_speed=sc["v"], impact_angle=sc["angle"],
                frag_time=sc["t_sph"], write_ssf=0)
    for item in extra or ():
        k, _, v = item.partition("=")
        keys[k] = v
    return keys


def _run_logged(cmd, log_path, what):
    """Run cmd with its output in log_path; its wall time [s]; a failure ends the script."""
    t0 = time.time()
    with open(log_path, "w") as log:
        rc = subprocess.run(cmd, stdout=log, stderr=subprocess.STDOUT).returncode
    if rc != 0:
        raise SystemExit(f"compare: {what} failed ({rc}), see {log_path}")
    return time.time() - t0


def _ours_cmd(ranks, *args):
    """This script's internal subcommand under mpirun (ranks > 1) or in one process."""
    mpirun = os.path.join(os.path.dirname(PY), "mpirun")
    return ([mpirun, "-np", str(ranks)] if ranks > 1 else []) + [PY, os.path.abspath(__file__), *args]


def run_osph(out, keys, threads):
    if not OSPH or not os.access(OSPH, os.X_OK):
        raise SystemExit("compare: OSPH_IMPACT: set it to OpenSPH's osph_impact binary (shared/tools/opensph/build.sh "
                         f"GIT_DIR BUILD_DIR makes BUILD_DIR/build/osph_impact), got {OSPH!r}")
    os.makedirs(out, exist_ok=True)
    args = [OSPH] + [f"{k}={v}" for k, v in {**keys, "output_dir": out, "threads": threads}.items()]
    return _run_logged(args, os.path.join(out, "driver.log"), "osph_impact")


# --- pyrotsph -------------------------------------------------------------------------------------

def ours_scene(sc, n, label, sets, out):
    """The scene dict of pyrotsph for one case."""
    d = {"name": "reference_compare",
         "target": {"diameter": sc["D"], "particles": n, "period_h": sc["period_h"]},
         "impactor": {"diameter": _impactor_diameter(sc), "speed": sc["v"], "angle_deg": sc["angle"]},
         "numerics": {"end_time": sc["t_sph"]},
         "reaccumulation": {"enabled": False},
         "output": {"dir": out, "snapshots": int(round(sc["t_sph"] / max(sc["t_sph"] / 10.0, 1e-9))), "dump": False}}
    if label.startswith("opensph"):
        # everything as OpenSPH's preset runs, its warm, briefly stabilised start included
        d["numerics"]["preset"] = "opensph"
    elif label.startswith("reference"):
        # the reference code's choices: its numerics (the preset), its 10 s stabilisation with a
        # damping of 0.01 /s, and its impactor offset of 4 target smoothing lengths
        d["numerics"]["preset"] = "reference"
        d["stabilization"] = {"time": 10.0, "delta": 0.01}
        d["impactor"]["gap"] = 4.0
    elif label.startswith("defaults"):
        import tomllib

        with open(os.path.join(REPO, "inputs", "default.toml"), "rb") as f:
            dflt = tomllib.load(f)
        d["numerics"] = {**dflt["numerics"], "end_time": sc["t_sph"]}
        d["stabilization"] = dict(dflt["stabilization"])
    for item in sets or ():
        key, _, val = item.partition("=")
        sec, _, k = key.partition(".")
        try:
            val = json.loads(val)
        except ValueError:
            pass
        d.setdefault(sec, {})[k] = val
    return d


def run_ours(out, scene_dict, ranks):
    os.makedirs(out, exist_ok=True)
    path = os.path.join(out, "scene.json")
    with open(path, "w") as f:
        json.dump(scene_dict, f, indent=1)
    return _run_logged(_ours_cmd(ranks, "_ours_sph", path), os.path.join(out, "run.log"), "pyrotsph")


def _ours_sph(path):
    """(inside mpirun) the stabilisation and fragmentation phases of a scene dict."""
    from pyrotsph.phases import run_fragmentation
    from pyrotsph.scene import scene_from_dict

    with open(path) as f:
        scene = scene_from_dict(json.load(f))
    run_fragmentation(scene, progress=False)


# --- N-body cells ---------------------------------------------------------------------------------

def _sph_dir(scene, spec):
    code, _, label = spec.partition(":")
    return code, os.path.join(RUNS, scene, f"{code}-{label or 'reference'}")


def handoff_npz(scene, spec):
    """The hand-off spheres of one SPH run as the tool's npz (pyrotsph's hand-off format)."""
    code, d = _sph_dir(scene, spec)
    npz = os.path.join(d, "handoff_spheres.npz")
    if os.path.exists(npz):
        return npz
    if code == "opensph":
        subprocess.run([PY, os.path.join(TOOL, "to_npz.py"), "to-npz", os.path.join(d, "handoff.csv"), npz, "--frame", "com"], check=True)
        return npz
    from pyrotsph.phases.handoff import handoff

    # the hand-off as the experiment makes it: the last snapshot plus the particles removed far
    # away. OpenSPH removes u > u_sublimation at its hand-off; the cells use its rule for both
    # codes (pyrotsph's default keeps them: reaccumulation.sublimation_energy)
    st = states.load_state(os.path.join(d, "fragmentation.h5"))
    ho = handoff(dict(x=st["x"], v=st["v"], m=st["m"], rho=st["rho"], e=st["u"], type=st["body"] + 1),
                 sublimation_energy=4.87e8)
    s = ho.spheres
    np.savez(npz, x=s.x.astype(np.float32), v=s.v.astype(np.float32), m=s.m.astype(np.float32),
             r=s.r.astype(np.float32), type=s.type.astype(np.int8))
    return npz


def _ours_nbody(npz, T, out):
    """(inside mpirun) pyrotsph's N-body phase from a hand-off npz, with the scene defaults."""
    from pyrotsph.phases.handoff import Spheres
    from pyrotsph.phases.nbody import run_reaccumulation
    from pyrotsph.scene import Reaccumulation

    d = np.load(npz)
    x = d["x"].astype(float)
    m = d["m"].astype(float)
    v = d["v"].astype(float)
    # the centre-of-mass frame, as OpenSPH's hand-off job
    x = x - (m[:, None] * x).sum(0) / m.sum()
    v = v - (m[:, None] * v).sum(0) / m.sum()
    s = Spheres(x=x, v=v, m=m, r=d["r"].astype(float), type=d["type"].astype(int))
    re = Reaccumulation()
    R = float(np.quantile(np.linalg.norm(x, axis=1), 0.9))  # ~ the target's radius
    r = run_reaccumulation(s, T, theta=re.theta,
                           merge={"f_v": re.merge_speed_factor, "f_w": re.merge_spin_factor, "normal": re.restitution_n,
                                  "tangential": re.restitution_t, "overlap": re.overlap},
                           dt_factor=re.dt_factor, dt_max=re.dt_max, quiet_periods=re.quiet_periods,
                           escape_radius=re.escape_radius * R, workdir=os.path.join(out, "work"), progress=False)
    from mpi4py import MPI

    if MPI.COMM_WORLD.rank == 0:
        sp = r.spheres
        es = r.escaped.spheres() if len(r.escaped) else None
        cols = [sp.x, sp.v, sp.m[:, None], sp.r[:, None], sp.omega]
        rows = np.hstack(cols)
        if es is not None:  # escapers are bodies of the family too (OpenSPH keeps every sphere)
            rows = np.vstack([rows, np.hstack([es.x, es.v, es.m[:, None], es.r[:, None], es.omega])])
        np.savetxt(os.path.join(out, "nbody_final.csv"), rows, delimiter=",", fmt="%.17g",
                   header="x,y,z,vx,vy,vz,m,r,wx,wy,wz", comments="")
        with open(os.path.join(out, "run.json"), "w") as f:
            json.dump({"steps": r.steps, "t": r.t, "counters": r.counters}, f)


def cell(scene, sph_spec, nbody_code, days, ranks, threads):
    npz = handoff_npz(scene, sph_spec)
    out = os.path.join(RUNS, scene, f"nbody_{sph_spec.replace(':', '-')}_by_{nbody_code}_{days:g}d")
    os.makedirs(out, exist_ok=True)
    T = days * DAY
    load0 = _load()
    t0 = time.time()
    if nbody_code == "opensph":
        csv = os.path.join(out, "handoff_in.csv")
        subprocess.run([PY, os.path.join(TOOL, "to_npz.py"), "to-csv", npz, csv], check=True)
        run_osph(out, {"mode": "reaccumulation", "handoff_input": csv, "reac_time": T, "write_ssf": 0}, threads)
        if json.load(open(os.path.join(out, "run.json"))).get("aborted"):
            raise SystemExit(f"compare: OpenSPH's N-body run in {out} was stopped before its end: no row")
    else:
        _run_logged(_ours_cmd(ranks, "_ours_nbody", npz, str(T), out), os.path.join(out, "run.log"), "pyrotsph N-body")
    wall = time.time() - t0
    summ = os.path.join(out, "summary.json")
    subprocess.run([PY, os.path.join(TOOL, "summarize.py"), os.path.join(out, "nbody_final.csv"), "--json", summ],
                   check=True, stdout=subprocess.DEVNULL)
    fam = json.load(open(summ))
    d0 = np.load(npz)
    row = dict(scene=scene, sph=sph_spec, nbody=nbody_code, days=days, handoff_spheres=int(len(d0["m"])),
               handoff_mass=float(d0["m"].astype(float).sum()), wall_s=wall, load=[load0, _load()],
               version=_git_version() if nbody_code == "pyrotsph" else _osph_version(), family=fam,
               ranks=ranks if nbody_code == "pyrotsph" else None, threads=threads if nbody_code == "opensph" else None)
    _append("nbody.jsonl", row)
    print(json.dumps({k: row[k] for k in ("scene", "sph", "nbody", "wall_s")}), flush=True)


# --- SPH rows -------------------------------------------------------------------------------------

def sph(args):
    sc = SCENES[args.scene]
    n = args.particles or sc["n"]
    label = args.label or ("reference" if args.code == "pyrotsph" else "preset")
    out = os.path.join(RUNS, args.scene, f"{args.code}-{label}")
    load0 = _load()
    if args.code == "opensph":
        keys = osph_keys(sc, n, args.osph)
        keys["reac_time"] = args.reac_time
        snaps = []
        wall = 0.0
        for t in sorted(args.times or []):  # earlier states: the same run, ended at t
            k2 = dict(keys, frag_time=t)
            wall += run_osph(f"{out}_t{t:g}", k2, args.threads)
            snaps.append(dict(states.load_state(os.path.join(f"{out}_t{t:g}", "sph_handoff.csv")), time=t))
        wall += run_osph(out, keys, args.threads)
        st = states.load_state(os.path.join(out, "sph_handoff.csv"))
        info = json.load(open(os.path.join(out, "run.json")))
        st["time"] = float(keys["frag_time"])
        snaps.append(st)
        settings, version = keys, _osph_version()
        extra = dict(osph_run=info.get("counts"), osph_jobs={k: v for k, v in info.items() if k in ("wall_s",)})
    else:
        d = ours_scene(sc, n, label, args.set, out)
        wall = run_ours(out, d, args.ranks)
        import h5py

        h5 = os.path.join(out, "fragmentation.h5")
        with h5py.File(h5, "r") as f:
            k = len(f["snapshots"])
        snaps = [states.load_state(h5, i) for i in range(1, k)]
        settings, version, extra = d, _git_version(), {}
    obs = [states.handoff_observables(s, target_radius=0.5 * sc["D"], impact_speed=sc["v"]) for s in snaps]
    curve = states.cumulative_speed(snaps[-1], obs[-1]["v_esc"]).tolist()
    row = dict(scene=args.scene, code=args.code, label=label, particles_requested=n, version=version,
               settings=settings, wall_s=wall, load=[load0, _load()], observables=obs, curve=curve, **extra)
    _append("sph.jsonl", row)
    last = obs[-1]
    print(json.dumps({"scene": args.scene, "code": args.code, "label": label, "wall_s": round(wall, 1),
                      **{k: round(last[k], 4) for k in ("mass_above_1vesc", "median_speed", "ke_fraction", "damaged_fraction")}}),
          flush=True)


# --- the stabilised target -----------------------------------------------------------------------

def target(args):
    """Profiles of the stabilised target: pyrotsph's from the first snapshot (t = 0) of an SPH
    row's fragmentation.h5; OpenSPH's from a run whose fragmentation phase lasts 1 ms."""
    sc = SCENES[args.scene]
    n = args.particles or sc["n"]
    w = 2.0 * np.pi / (sc["period_h"] * 3600.0) if sc["period_h"] else 0.0
    if args.code == "opensph":
        out = os.path.join(RUNS, args.scene, f"opensph-{args.label or 'preset'}_target")
        keys = osph_keys(sc, n, args.osph)
        keys.update(frag_time=1e-3, reac_time=1.0)
        wall = run_osph(out, keys, args.threads)
        st = states.load_state(os.path.join(out, "sph_handoff.csv"))
        settings, version = keys, _osph_version()
    else:
        out = os.path.join(RUNS, args.scene, f"pyrotsph-{args.label or 'reference'}")
        st = states.load_state(os.path.join(out, "fragmentation.h5"), 0)
        settings, version, wall = json.load(open(os.path.join(out, "scene.json"))), _git_version(), float("nan")
    prof = states.target_profiles(st, 0.5 * sc["D"], (0.0, 0.0, w))
    row = dict(scene=args.scene, code=args.code, label=args.label or ("preset" if args.code == "opensph" else "reference"),
               version=version, settings=settings, wall_s=wall, load=_load(), profiles=prof)
    _append("target.jsonl", row)
    print(json.dumps({k: row[k] for k in ("scene", "code", "label")} | {k: prof[k] for k in ("spin", "damaged_fraction")}
                     | {"p_centre": prof["pressure"][0], "v_res_surface": prof["v_residual"][-1]}), flush=True)


# --- tables ---------------------------------------------------------------------------------------

def _short(version):
    """'OpenSPH 0.4.1-6-gf3033faf (...)' -> 'OpenSPH f3033faf'; a git commit stays as it is."""
    return "OpenSPH " + version.split()[1].split("-g")[-1] if version.startswith("OpenSPH") else version


def table(args):
    keep = set(args.scenes.split(",")) if args.scenes else None
    rows = [r for r in read_rows("sph.jsonl") if keep is None or r["scene"] in keep]
    print("| scene | code | label | N | t [s] | M(>0.5) | M(>1) | M(>2) | M(>5 v_esc) | median |v| [m/s] | KE/E_imp | "
          "expanding | D=1 | crater depth/R | version |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        o = r["observables"][-1]
        print(f"| {r['scene']} | {r['code']} | {r['label']} | {o['particles']} | {o['time']:.3g} | "
              f"{o['mass_above_0.5vesc']:.3f} | {o['mass_above_1vesc']:.3f} | {o['mass_above_2vesc']:.3f} | "
              f"{o['mass_above_5vesc']:.3f} | {o['median_speed']:.2f} | {o['ke_fraction']:.3f} | "
              f"{o['expanding_fraction']:.2f} | {o['damaged_fraction']:.2f} | {o['crater_depth_R']:.3f} | {_short(r['version'])} |")
    nb = [r for r in read_rows("nbody.jsonl") if keep is None or r["scene"] in keep]
    if nb:
        print()
        print("| scene | SPH | N-body | days | M_LR/M | M_ej [kg] | LR P [h] | bodies | wall [s] | version |")
        print("|---|---|---|---|---|---|---|---|---|---|")
        for r in nb:
            f = r["family"]
            lr = f["largest_sphere"]
            period = lr["spin_period_h"] if lr["spin_period_h"] is not None else float("inf")
            print(f"| {r['scene']} | {r['sph']} | {r['nbody']} | {r['days']:g} | {lr['M_LR/M_tot']:.4f} | "
                  f"{f['M_ej_kg']:.3g} | {period:.3g} | {f['bodies']} | "
                  f"{r['wall_s']:.0f} | {_short(r['version'])} |")


def _row(rows, scene, code, label):
    for r in reversed(rows):
        if (r["scene"], r["code"], r["label"]) == (scene, code, label):
            return r
    return None


def figures(args):
    """docs/figures/reference_*.png from the rows and the run folders."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = read_rows("sph.jsonl")
    os.makedirs(args.out, exist_ok=True)
    runs = [("opensph", "preset", "OpenSPH preset"), ("pyrotsph", "reference", "pyrotsph reference (cold start)"),
            ("pyrotsph", "opensph", "pyrotsph preset opensph (warm start)"), ("pyrotsph", "defaults", "pyrotsph defaults")]
    # 1. cumulative mass against speed at the hand-off, per scene
    scenes = [s for s in SCENES if any(r["scene"] == s for r in rows)]
    fig, axes = plt.subplots(1, len(scenes), figsize=(4.2 * len(scenes), 3.8), squeeze=False)
    for ax, scn in zip(axes[0], scenes):
        for code, label, name in runs:
            r = _row(rows, scn, code, label)
            if r:
                ax.loglog(states.CURVE_Q, np.maximum(r["curve"], 1e-5), label=name)
        ax.axvline(1.0, color="0.6", lw=0.8)
        ax.set(xlabel="|v - v_cm| / v_esc", ylabel="M(> v) / M", title=scn, ylim=(1e-4, 1.2))
        ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "reference_speed_cdf.png"), dpi=100)
    # 2. when the codes part: damage and fast mass against time (2k, still)
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    for code, label, name, st in [("opensph", "preset_times", "OpenSPH preset", "o-"),
                                  ("pyrotsph", "reference", "pyrotsph reference", "s-"),
                                  ("pyrotsph", "opensph", "pyrotsph preset opensph", "^-")]:
        r = _row(rows, "default2k_still", code, label)
        if not r:
            continue
        t = [o["time"] for o in r["observables"]]
        for ax, key in zip(axes, ("damaged_fraction", "mass_above_1vesc", "ke_fraction")):
            ax.plot(t, [o[key] for o in r["observables"]], st, label=name, ms=4)
    for ax, key in zip(axes, ("fully damaged mass fraction", "M(> v_esc) / M", "KE (cm frame) / E_imp")):
        ax.set(xlabel="t [s] (first contact at ~0.5 s)", ylabel=key)
    axes[0].legend(fontsize=7)
    fig.suptitle("default scene, 2000 particles, still target")
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "reference_time.png"), dpi=100)
    # 3. equatorial slices at the hand-off (10k, still)
    cases = [("opensph", "preset", "sph_handoff.csv"), ("pyrotsph", "reference", "fragmentation.h5"),
             ("pyrotsph", "opensph", "fragmentation.h5")]
    fig, axes = plt.subplots(1, len(cases), figsize=(4.4 * len(cases), 4.2))
    sc = None
    for ax, (code, label, f) in zip(axes, cases):
        p = os.path.join(RUNS, "default10k_still", f"{code}-{label}", f)
        if os.path.exists(p):
            st = states.load_state(p)
            o = states.handoff_observables(st, target_radius=5e3, impact_speed=5e3)
            sc = states.slice_plot(ax, st, o["v_esc"], 300.0, 8000.0, f"{code} {label}: M(>v_esc) {o['mass_above_1vesc']:.3f}")
    if sc is not None:
        fig.colorbar(sc, ax=list(axes), label="|v - v_cm| / v_esc")
    fig.savefig(os.path.join(args.out, "reference_slices.png"), dpi=90)
    # 4. the stabilised target: pressure and velocity residual against radius
    trows = read_rows("target.jsonl")
    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    for r in trows:
        pr = r["profiles"]
        name = f"{r['code']} {r['label']} ({r['scene']})"
        axes[0].plot(pr["r_mid"], np.array(pr["pressure"]) / 1e6, "o-", label=name, ms=3)
        axes[1].semilogy(pr["r_mid"], pr["v_residual"], "o-", label=name, ms=3)
    axes[0].set(xlabel="r / R", ylabel="Tillotson pressure [MPa]")
    axes[1].set(xlabel="r / R", ylabel="rms |v - omega x r| [m/s]")
    axes[0].axhline(0.0, color="0.6", lw=0.8)
    axes[0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "reference_target.png"), dpi=100)
    print(f"figures in {args.out}")


def main(argv=None):
    if argv is None:
        argv = sys.argv[1:]
    if argv and argv[0] == "_ours_sph":
        return _ours_sph(argv[1])
    if argv and argv[0] == "_ours_nbody":
        return _ours_nbody(argv[1], float(argv[2]), argv[3])
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("sph")
    a.add_argument("scene", choices=sorted(SCENES))
    a.add_argument("--code", choices=("pyrotsph", "opensph"), required=True)
    a.add_argument("--particles", type=int)
    a.add_argument("--label")
    a.add_argument("--set", action="append", help="pyrotsph scene override section.key=value")
    a.add_argument("--osph", action="append", help="osph_impact key=value")
    a.add_argument("--ranks", type=int, default=2)
    a.add_argument("--threads", type=int, default=2)
    a.add_argument("--times", type=float, nargs="*", help="OpenSPH: also the states at these earlier times [s] (one run each)")
    a.add_argument("--reac-time", type=float, default=1.0, help="OpenSPH's N-body phase of the sph row [s] (the cells run it)")
    b = sub.add_parser("nbody")
    b.add_argument("scene", choices=sorted(SCENES))
    b.add_argument("--sph", required=True, help="CODE:LABEL of the SPH run whose hand-off is used")
    b.add_argument("--nbody", choices=("pyrotsph", "opensph"), required=True)
    b.add_argument("--days", type=float, default=5.0)
    b.add_argument("--ranks", type=int, default=2)
    b.add_argument("--threads", type=int, default=2)
    t = sub.add_parser("target")
    t.add_argument("scene", choices=sorted(SCENES))
    t.add_argument("--code", choices=("pyrotsph", "opensph"), required=True)
    t.add_argument("--particles", type=int)
    t.add_argument("--label", help="pyrotsph: the SPH row whose t = 0 state is read")
    t.add_argument("--osph", action="append")
    t.add_argument("--threads", type=int, default=2)
    fg = sub.add_parser("figures")
    fg.add_argument("--out", default=os.path.join(REPO, "docs", "figures"))
    c = sub.add_parser("table")
    c.add_argument("--scenes", help="comma-separated scene names (default: all)")
    args = ap.parse_args(argv)
    {"sph": sph, "nbody": lambda a: cell(a.scene, a.sph, a.nbody, a.days, a.ranks, a.threads), "target": target, "figures": figures, "table": table}[args.cmd](args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
