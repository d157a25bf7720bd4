"""pyrotsph against the reference code (OpenSPH) on one machine, in one script (issue 23;
docs/performance.md): the default scene (D = 10 km basalt, P = 3 h, the method's impactor at
5 km/s and 45 deg) at the same N, each code with its own defaults, in alternating rounds.

    OSPH_IMPACT=BUILD_DIR/build/osph_impact .venv/bin/python benchmarks/bench_reference.py \
        [--particles 10000] [--rounds 3] [--configs 2,1] [--nbody-days 0.25] [--quick]
    ... bench_reference.py equal-error [--particles 10000] [--configs 2]   # time to solution at equal error
        [--ours-variant cd=0.2 --ours-variant cd=0.2,cd_stress=reduced] [--only-variants]

An --ours-variant runs pyrotsph once more at its default step with those numerics changed
(KEY=VALUE of the scene's [numerics]), compared with the same 1/4-step reference.

A config c runs OpenSPH on c threads and pyrotsph on c MPI ranks. Each round runs every config,
the two codes in alternating order (round 1 OpenSPH first, round 2 pyrotsph first, ...). Recorded
per run: steps, wall and CPU time of the stabilisation and of the SPH phase to the hand-off
(10 s), SPH particle-steps per second, peak RSS per particle over each code's empty start-up
(OpenSPH: `osph_impact --help`; pyrotsph: Python, its modules, LAMMPS and the plugin loaded), and
then each code's N-body phase from the same hand-off (OpenSPH's, through the tool's converter)
for --nbody-days. A run is rejected (kept, flagged) when other processes used more than 10 % of
a core during it (from /proc/stat against the run's own CPU time), and the load average at its
start and end is recorded. Results: benchmarks/results/reference_perf.json (every round appended).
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
REPO = os.path.dirname(HERE)
RUNS = os.path.join(REPO, "runs", "bench_reference")
RESULTS = os.path.join(HERE, "results", "reference_perf.json")
TOOL = os.environ.get("OSPH_TOOL", os.path.join(REPO, "..", "shared", "tools", "opensph"))
OSPH = os.environ.get("OSPH_IMPACT") or shutil.which("osph_impact") or ""
PY = sys.executable
T_SPH = 10.0  # [s] the SPH phase of both codes (OpenSPH's preset length)
D_IMP = 569.2  # [m] the method's impactor (the reference comparison's default scene)
FOREIGN_MAX = 0.10  # cores: other processes' CPU share that rejects a run


def _cpu_busy():
    """Busy CPU seconds of the whole machine so far (/proc/stat, all cores)."""
    with open("/proc/stat") as f:
        v = [int(x) for x in f.readline().split()[1:]]
    hz = os.sysconf("SC_CLK_TCK")
    idle = v[3] + v[4]
    return (sum(v[:8]) - idle) / hz


def _measured(cmd, log):
    """Run cmd; wall [s], its own CPU [s] (children), other processes' CPU share [cores], loads."""
    import resource

    load0, busy0, t0 = os.getloadavg()[0], _cpu_busy(), time.time()
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    with open(log, "w") as f:
        rc = subprocess.run(cmd, stdout=f, stderr=subprocess.STDOUT).returncode
    wall = time.time() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    own = (r1.ru_utime + r1.ru_stime) - (r0.ru_utime + r0.ru_stime)
    foreign = max(0.0, (_cpu_busy() - busy0) - own) / wall
    if rc != 0:
        raise SystemExit(f"bench_reference: {cmd[0]} failed ({rc}), see {log}")
    return dict(wall_s=wall, cpu_s=own, foreign_cores=foreign, load=[load0, os.getloadavg()[0]],
                rejected=bool(foreign > FOREIGN_MAX))


# --- OpenSPH ------------------------------------------------------------------------------------

def _osph_rss(cmd, log):
    """Peak RSS [bytes] of one OpenSPH process through /usr/bin/time."""
    with open(log) as f:
        for line in f:
            if line.startswith("maxrss_kb="):
                return int(line.split("=")[1]) * 1024
    return None


def osph_sph(out, n, threads, step_factor=1.0):
    """step_factor: OpenSPH's Courant number 0.2 times it (its preset's divergence criterion,
    not a key of the tool, stays)."""
    os.makedirs(out, exist_ok=True)
    keys = dict(output_dir=out, threads=threads, target_particles=n, target_period=3.0, impactor_diameter=D_IMP,
                impact_speed=5000.0, impact_angle=45.0, frag_time=T_SPH, reac_time=1.0, write_ssf=0)
    if step_factor != 1.0:
        keys["courant"] = 0.2 * step_factor
    cmd = ["/usr/bin/time", "-f", "maxrss_kb=%M", OSPH] + [f"{k}={v}" for k, v in keys.items()]
    m = _measured(cmd, os.path.join(out, "driver.log"))
    info = json.load(open(os.path.join(out, "run.json")))
    ph = {p["class"]: p for p in info["phases"]}
    stab, frag = ph["SPH stabilization"], ph["SPH run"]
    n_sph = info["counts"]["sph_particles"]
    return dict(m, code="opensph", threads=threads, particles=n_sph,
                stabilization=dict(wall_s=stab["wall_s"], cpu_s=stab["cpu_s"], steps=stab["steps"]),
                sph=dict(wall_s=frag["wall_s"], cpu_s=frag["cpu_s"], steps=frag["steps"],
                         particle_steps_per_s=n_sph * frag["steps"] / frag["wall_s"]),
                peak_rss_bytes=_osph_rss(cmd, os.path.join(out, "driver.log")))


def osph_empty_rss(out):
    os.makedirs(out, exist_ok=True)
    log = os.path.join(out, "empty.log")
    with open(log, "w") as f:
        subprocess.run(["/usr/bin/time", "-f", "maxrss_kb=%M", OSPH, "--help"], stdout=f, stderr=subprocess.STDOUT)
    return _osph_rss(None, log)


def osph_nbody(out, handoff_npz, days, threads):
    os.makedirs(out, exist_ok=True)
    csv = os.path.join(out, "handoff_in.csv")
    subprocess.run([PY, os.path.join(TOOL, "to_npz.py"), "to-csv", handoff_npz, csv], check=True)
    cmd = [OSPH, "mode=reaccumulation", f"handoff_input={csv}", f"reac_time={days * 86400.0}",
           f"output_dir={out}", f"threads={threads}", "write_ssf=0"]
    m = _measured(cmd, os.path.join(out, "driver.log"))
    info = json.load(open(os.path.join(out, "run.json")))
    nb = [p for p in info["phases"] if p["class"] == "N-body run"][0]
    return dict(m, code="opensph", threads=threads, steps=nb["steps"], bodies=info["counts"].get("nbody_final_bodies"))


# --- pyrotsph -----------------------------------------------------------------------------------

def ours_scene(n, out, step_factor=1.0, numerics=None):
    """The default experiment (inputs/default.toml) at n particles, its SPH phase T_SPH long,
    the stabilisation run (into an empty cache of the run's own), no N-body. step_factor: every
    time-step criterion of the SPH phase times it (Courant 0.25, acceleration 0.25; the balanced
    preset has no value-to-derivative criterion). numerics: scene [numerics] values to set."""
    import tomllib

    with open(os.path.join(REPO, "inputs", "default.toml"), "rb") as f:
        d = tomllib.load(f)
    d["name"] = "bench_reference"
    d["target"]["particles"] = n
    d["impactor"] = {"diameter": D_IMP, "speed": 5000.0, "angle_deg": 45.0}
    d["numerics"]["end_time"] = T_SPH
    if step_factor != 1.0:
        from pyrotsph.scene import scene_from_dict

        n0 = scene_from_dict(json.loads(json.dumps(d))).numerics
        d["numerics"].update(courant=n0.courant * step_factor, accel=n0.accel * step_factor)
    d["numerics"].update(numerics or {})
    # a cache of this run's own (run_fragmentation reads the target the timed stabilisation made)
    d["stabilization"]["cache_dir"] = os.path.join(out, "cache")
    d["reaccumulation"] = {"enabled": False}
    d["output"] = {"dir": out, "snapshots": 1, "dump": False}
    return d


def _worker_sph(path, result):
    from mpi4py import MPI
    import resource

    import matplotlib

    matplotlib.use("Agg")
    from pyrotsph.engine.lmp import new_lammps
    from pyrotsph.engine.sph_output import read_diagnostics
    from pyrotsph.phases import run_fragmentation, stabilized_target
    from pyrotsph.scene import scene_from_dict

    comm = MPI.COMM_WORLD
    new_lammps().close()
    rss0 = comm.allgather(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
    scene = scene_from_dict(json.load(open(path)))
    cpu = lambda: comm.allreduce(sum(resource.getrusage(resource.RUSAGE_SELF)[:2]))
    c0, t0 = cpu(), time.perf_counter()
    _, info = stabilized_target(scene, workdir=scene.output.dir, progress=False)
    c1, t1 = cpu(), time.perf_counter()
    res = run_fragmentation(scene, progress=False, resume=False)
    c2, t2 = cpu(), time.perf_counter()
    rss = comm.allgather(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024)
    if comm.rank == 0:
        d = read_diagnostics(res.results_file)
        n_all = int(len(res.final_state["mass"]))
        steps = int(d["step"][-1] - d["step"][0])
        # cost per particle-step in each second of the run, against the first second's
        sec = np.ceil(np.asarray(d["time"][1:]) - 1e-9).astype(int)
        ps = np.diff(d["step"]) * np.asarray(d["natoms"][1:])
        dw = np.diff(d["wall_time"])
        cost = [float(dw[sec == k].sum() / ps[sec == k].sum()) for k in sorted(set(sec)) if ps[sec == k].sum() > 0]
        drift = dict(s_per_particle_step_by_second=cost, max_over_first=max(cost) / cost[0], last_over_first=cost[-1] / cost[0])
        json.dump(dict(particles=n_all, stabilization=dict(wall_s=t1 - t0, cpu_s=c1 - c0,
                                                          steps=_log_steps(os.path.join(scene.output.dir, "stabilization.log"))),
                       sph=dict(wall_s=t2 - t1, cpu_s=c2 - c1, steps=steps, particle_steps_per_s=n_all * steps / (t2 - t1)),
                       peak_rss_bytes=int(sum(rss)), empty_rss_bytes=int(sum(rss0)), cost_drift=drift), open(result, "w"))


def _log_steps(log):
    """Steps of a phase: the sum over its LAMMPS runs ("Loop time of ... for N steps")."""
    n = 0
    with open(log) as f:
        for line in f:
            if line.startswith("Loop time of"):
                n += int(line.split(" for ")[1].split()[0])
    return n


def _mpi(ranks, *args):
    mpirun = os.path.join(os.path.dirname(PY), "mpirun")
    return ([mpirun, "-np", str(ranks)] if ranks > 1 else []) + [PY, os.path.abspath(__file__), *args]


def ours_sph(out, n, ranks, step_factor=1.0, numerics=None):
    os.makedirs(out, exist_ok=True)
    path, result = os.path.join(out, "scene.json"), os.path.join(out, "result.json")
    json.dump(ours_scene(n, out, step_factor, numerics), open(path, "w"))
    m = _measured(_mpi(ranks, "_worker_sph", path, result), os.path.join(out, "run.log"))
    return dict(m, code="pyrotsph", ranks=ranks, **json.load(open(result)))


def ours_nbody(out, handoff_npz, days, ranks):
    os.makedirs(out, exist_ok=True)
    sys.path.insert(0, os.path.join(HERE, "reference"))
    cmd = _mpi(ranks, "_worker_nbody", handoff_npz, str(days * 86400.0), out)
    m = _measured(cmd, os.path.join(out, "run.log"))
    info = json.load(open(os.path.join(out, "run.json")))
    return dict(m, code="pyrotsph", ranks=ranks, steps=info["steps"])


def _worker_nbody(npz, T, out):
    sys.path.insert(0, os.path.join(HERE, "reference"))
    import compare

    compare._ours_nbody(npz, float(T), out)


# --- rounds -------------------------------------------------------------------------------------

def _git_version():
    r = subprocess.run(["git", "-C", REPO, "rev-parse", "--short", "HEAD"], capture_output=True, text=True)
    return r.stdout.strip() or "unknown"


def one_round(k, n, configs, nbody_days, empty):
    rnd = dict(round=k, particles_requested=n, started=time.strftime("%Y-%m-%d %H:%M:%S"),
               version=_git_version(), load_start=os.getloadavg()[0], runs=[], empty_rss_bytes=empty)
    for c in configs:
        order = ["opensph", "pyrotsph"] if k % 2 == 1 else ["pyrotsph", "opensph"]
        for code in order:
            out = os.path.join(RUNS, f"round{k}", f"{code}_{c}")
            shutil.rmtree(out, ignore_errors=True)
            r = osph_sph(out, n, c) if code == "opensph" else ours_sph(out, n, c)
            rnd["runs"].append(r)
            print(json.dumps({"round": k, "code": code, "c": c, "sph_ps": round(r["sph"]["particle_steps_per_s"]),
                              "sph_wall": round(r["sph"]["wall_s"], 1), "steps": r["sph"]["steps"],
                              "rejected": r["rejected"]}), flush=True)
    if nbody_days > 0:  # the N-body phase of both codes from OpenSPH's hand-off of this round
        c = max(configs)
        src = os.path.join(RUNS, f"round{k}", f"opensph_{c}")
        npz = os.path.join(src, "handoff_spheres.npz")
        subprocess.run([PY, os.path.join(TOOL, "to_npz.py"), "to-npz", os.path.join(src, "handoff.csv"), npz,
                        "--frame", "com"], check=True, stdout=subprocess.DEVNULL)
        order = ["opensph", "pyrotsph"] if k % 2 == 1 else ["pyrotsph", "opensph"]
        for code in order:
            out = os.path.join(RUNS, f"round{k}", f"nbody_{code}_{c}")
            shutil.rmtree(out, ignore_errors=True)
            r = (osph_nbody(out, npz, nbody_days, c) if code == "opensph" else ours_nbody(out, npz, nbody_days, c))
            r["days"] = nbody_days
            rnd.setdefault("nbody", []).append(r)
            print(json.dumps({"round": k, "nbody": code, "c": c, "wall": round(r["wall_s"], 1),
                              "rejected": r["rejected"]}), flush=True)
    rnd["load_end"] = os.getloadavg()[0]
    return rnd


def _append(rnd):
    rows = json.load(open(RESULTS)) if os.path.exists(RESULTS) else []
    rows.append(rnd)
    os.makedirs(os.path.dirname(RESULTS), exist_ok=True)
    with open(RESULTS, "w") as f:
        json.dump(rows, f, indent=1)


def table(rows=None):
    """The side-by-side table of docs/performance.md: one line per round and config."""
    rows = rows if rows is not None else (json.load(open(RESULTS)) if os.path.exists(RESULTS) else [])
    out = ["| round (version) | cores | OpenSPH SPH p-steps/s | pyrotsph SPH p-steps/s | ratio | steps (OpenSPH / ours) | "
           "SPH wall [s] | stab + SPH wall [s] | peak RSS / particle (OpenSPH / ours) | load start-end | rejected |",
           "|---|---|---|---|---|---|---|---|---|---|---|"]
    for rnd in rows:
        e_o = rnd["empty_rss_bytes"]["opensph"]
        for c in sorted({r.get("threads") or r.get("ranks") for r in rnd["runs"]}, reverse=True):
            o = [r for r in rnd["runs"] if r["code"] == "opensph" and r["threads"] == c][0]
            p = [r for r in rnd["runs"] if r["code"] == "pyrotsph" and r["ranks"] == c][0]
            rss_o = (o["peak_rss_bytes"] - e_o) / o["particles"]
            rss_p = (p["peak_rss_bytes"] - p["empty_rss_bytes"]) / p["particles"]
            out.append(f"| {rnd['round']} ({rnd.get('version', '?')}) | {c} | {o['sph']['particle_steps_per_s']:.3g} | {p['sph']['particle_steps_per_s']:.3g} | "
                       f"{p['sph']['particle_steps_per_s'] / o['sph']['particle_steps_per_s']:.2f} | "
                       f"{o['sph']['steps']} / {p['sph']['steps']} | {o['sph']['wall_s']:.1f} / {p['sph']['wall_s']:.1f} | "
                       f"{o['stabilization']['wall_s'] + o['sph']['wall_s']:.1f} / {p['stabilization']['wall_s'] + p['sph']['wall_s']:.1f} | "
                       f"{rss_o / 1e3:.2f} / {rss_p / 1e3:.2f} kB | {min(o['load'][0], p['load'][0]):.2f}-{max(o['load'][1], p['load'][1]):.2f} | "
                       f"{'yes' if o['rejected'] or p['rejected'] else 'no'} |")
    nb = [(rnd["round"], r) for rnd in rows for r in rnd.get("nbody", [])]
    if nb:
        out += ["", "| round | N-body | cores | days | wall [s] | steps | rejected |", "|---|---|---|---|---|---|---|"]
        for k, r in nb:
            out.append(f"| {k} | {r['code']} | {r.get('threads') or r.get('ranks')} | {r['days']:g} | {r['wall_s']:.1f} | "
                       f"{r['steps']} | {'yes' if r['rejected'] else 'no'} |")
    return "\n".join(out)


# --- time to solution at equal error (issue 23 item 2) -------------------------------------------

EE_FACTORS = (1.0, 0.5, 0.25)  # the time-step criteria times these; 0.25 is each code's own reference
EE_KEYS = (("mass_above_1vesc", "mass > v_esc"), ("ke_fraction", "KE / KE_imp"), ("damaged_fraction", "damaged mass"),
           ("median_speed", "median speed"))
EE_RESULTS = os.path.join(HERE, "results", "reference_equal_error.json")


def _handoff_observables(code, out):
    sys.path.insert(0, os.path.join(HERE, "reference"))
    import states

    path = os.path.join(out, "sph_handoff.csv") if code == "opensph" else os.path.join(out, "fragmentation.h5")
    return states.handoff_observables(states.load_state(path), target_radius=5000.0, impact_speed=5000.0)


def _variant(text):
    """--ours-variant KEY=VALUE[,KEY=VALUE...] -> {key: float}, keys of the scene's [numerics]."""
    import dataclasses

    from pyrotsph.scene import Numerics

    kinds = {f.name: type(f.default) for f in dataclasses.fields(Numerics)}
    out = {}
    for item in text.split(","):
        k, eq, v = item.partition("=")
        k = k.strip()
        try:
            if not eq or k not in kinds:
                raise ValueError
            out[k] = v.strip() if kinds[k] is str else float(v)
        except ValueError:
            raise SystemExit(f"bench_reference: --ours-variant: expected KEY=VALUE of [numerics], got {item!r}") from None
    return out


def equal_error(n, c, variants=(), only_variants=False):
    """Each code at its own default step and at 1/2 and 1/4 of it (c threads / ranks), the
    hand-off observables of each against that code's 1/4 run, and the SPH wall time; then
    pyrotsph at its default step with each variant's numerics. only_variants: run only those and
    add them to the results already there (their references are that file's runs)."""
    rows = []
    runs = [] if only_variants else [(f, code, None) for f in EE_FACTORS for code in ("opensph", "pyrotsph")]
    runs += [(1.0, "pyrotsph", v) for v in variants]
    for f, code, numerics in runs:
        tag = "_" + "_".join(f"{k}{v:g}" if isinstance(v, float) else f"{k}{v}" for k, v in numerics.items()) if numerics else ""
        out = os.path.join(RUNS, "equal_error", f"{code}_{c}_f{f:g}{tag}")
        shutil.rmtree(out, ignore_errors=True)
        r = osph_sph(out, n, c, f) if code == "opensph" else ours_sph(out, n, c, f, numerics)
        r.update(step_factor=f, numerics=numerics, handoff=_handoff_observables(code, out))
        rows.append(r)
        print(json.dumps({"code": code, "f": f, "numerics": numerics, "steps": r["sph"]["steps"],
                          "sph_wall": round(r["sph"]["wall_s"], 1), "rejected": r["rejected"],
                          **{k: round(r["handoff"][k], 5) for k, _ in EE_KEYS}}), flush=True)
    if only_variants:
        res = json.load(open(EE_RESULTS))
        if (res["particles_requested"], res["cores"]) != (n, c):
            raise SystemExit(f"bench_reference: --only-variants: {EE_RESULTS} holds {res['particles_requested']} particles "
                             f"on {res['cores']} cores, not {n} on {c}")
        for r in rows:
            r.update(version=_git_version(), date=time.strftime("%Y-%m-%d %H:%M"))
        res["runs"] += rows
    else:
        res = dict(particles_requested=n, cores=c, version=_git_version(), date=time.strftime("%Y-%m-%d %H:%M"), runs=rows)
    with open(EE_RESULTS, "w") as fh:
        json.dump(res, fh, indent=1)
    print(equal_error_table(res))


def equal_error_table(res=None):
    res = res or json.load(open(EE_RESULTS))
    out = ["| code | step factor | steps | SPH wall [s] | " + " | ".join(f"{lab} (error)" for _, lab in EE_KEYS) +
           " | load | rejected |", "|---|---|---|---|" + "---|" * len(EE_KEYS) + "---|---|"]
    for code in ("opensph", "pyrotsph"):
        rs = sorted((r for r in res["runs"] if r["code"] == code), key=lambda r: (bool(r.get("numerics")), -r["step_factor"]))
        ref = [r for r in rs if r["step_factor"] == min(EE_FACTORS) and not r.get("numerics")][0]["handoff"]
        for r in rs:
            cells = [f"{r['handoff'][k]:.4g} ({abs(r['handoff'][k] / ref[k] - 1) * 100:.1f} %)" if r["handoff"] is not ref else
                     f"{r['handoff'][k]:.4g} (ref)" for k, _ in EE_KEYS]
            var = " (" + ", ".join(f"{k} {v:g}" if isinstance(v, float) else f"{k} {v}" for k, v in r["numerics"].items()) + ")" if r.get("numerics") else ""
            out.append(f"| {code} | {r['step_factor']:g}{var} | {r['sph']['steps']} | {r['sph']['wall_s']:.1f} | " + " | ".join(cells) +
                       f" | {r['load'][0]:.2f}-{r['load'][1]:.2f} | {'yes' if r['rejected'] else 'no'} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("cmd", nargs="?", default="rounds", choices=["rounds", "table", "equal-error", "equal-error-table", "_worker_sph", "_worker_nbody"])
    ap.add_argument("args", nargs="*")
    ap.add_argument("--particles", type=int, default=10000)
    ap.add_argument("--rounds", type=int, default=3)
    ap.add_argument("--configs", default="2,1")
    ap.add_argument("--nbody-days", type=float, default=0.25)
    ap.add_argument("--quick", action="store_true", help="2,000 particles, 1 round, 0.01 day (a check of the script)")
    ap.add_argument("--ours-variant", action="append", default=[], help="equal-error: KEY=VALUE[,...] of pyrotsph's [numerics]")
    ap.add_argument("--only-variants", action="store_true", help="equal-error: run only the variants, added to the results there")
    a = ap.parse_args(argv)
    if a.cmd == "_worker_sph":
        return _worker_sph(*a.args)
    if a.cmd == "_worker_nbody":
        return _worker_nbody(*a.args)
    if a.cmd == "table":
        print(table())
        return
    if a.cmd == "equal-error-table":
        print(equal_error_table())
        return
    variants = [_variant(v) for v in a.ours_variant]
    if not OSPH or not os.access(OSPH, os.X_OK):
        raise SystemExit("bench_reference: OSPH_IMPACT: set it to OpenSPH's osph_impact binary "
                         f"(../shared/tools/opensph/build.sh GIT_DIR BUILD_DIR), got {OSPH!r}")
    if a.quick:
        a.particles, a.rounds, a.nbody_days = 2000, 1, 0.01
    configs = [int(c) for c in a.configs.split(",")]
    if a.cmd == "equal-error":
        return equal_error(a.particles, configs[0], variants, a.only_variants)
    empty = {"opensph": osph_empty_rss(os.path.join(RUNS, "empty"))}
    for k in range(1, a.rounds + 1):
        rnd = one_round(k, a.particles, configs, a.nbody_days, empty)
        rnd["quick"] = bool(a.quick)
        _append(rnd)
    print(table([r for r in json.load(open(RESULTS))][-a.rounds:]))


if __name__ == "__main__":
    main()
