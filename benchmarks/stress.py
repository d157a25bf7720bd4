"""Stress suite for numerical stability: scenes at the edges, each run through the ordinary
pipeline (scene_from_dict -> pyrotsph.phases.fragment.run_fragmentation: stabilisation + the
fragmentation phase) in its own MPI subprocess, so that a crash of one case is recorded and the
others still run.

    python benchmarks/stress.py [--cases a,b,...] [--n 2000] [--ranks 2] [--crossings 1.0]
                                [--rotations 3] [--spin-n 500] [--list]
Results: benchmarks/results/stress.json (one record per case; the table in docs/stability.md).

Per case: finished (or the error), count of non-finite values in the final state, the largest
relative errors over all diagnostic rows of total energy, momentum and angular momentum (live
particles + particles removed beyond 6 R, counted at removal: see `budget_errors`), the mass
budget, the smallest time step at the diagnostic rows (every 50 steps; row 0, the set-up, left out), and
the wall time.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time

HERE = os.path.dirname(os.path.abspath(__file__))

# Ice by overrides: Tillotson constants of water ice from Benz & Asphaug (1999, Icarus 142, 5),
# Table II (rho0 0.917 g/cm3, A = B = 9.47e10 erg/cm3, a 0.3, b 0.1, alpha 10, beta 5,
# E0 1e11, Eiv 7.73e9, Ecv 3.04e10 erg/g), shear modulus 2.8e10 dyn/cm2 and yield 1e10 dyn/cm2
# (same paper); u_melt = latent heat of fusion 3.34e5 J/kg. Flaws (Weibull k, m) stay basalt's.
ICE = {"rho0": 917.0, "till_A": 9.47e9, "till_B": 9.47e9, "till_a": 0.3, "till_b": 0.1,
       "till_alpha": 10.0, "till_beta": 5.0, "till_u0": 1.0e7, "u_iv": 7.73e5, "u_cv": 3.04e6,
       "shear": 2.8e9, "yield": 1.0e9, "u_melt": 3.34e5}

#: case name -> (what it stresses, changes to the base scene). "spin" cases have no impactor.
CASES = {
    "spin_095": ("target alone at 0.95 omega_crit, fracture on, held for `rotations` periods",
                 {"target": {"spin_fraction": 0.95}, "_spin": True}),
    "p_crit": ("impact into a target spinning at P = P_crit (omega = omega_crit)",
               {"target": {"spin_fraction": 1.0}}),
    "q10": ("Q/Q*_D = 10 (supercatastrophic)", {"impactor": {"q_ratio": 10.0}}),
    "grazing85": ("grazing impact, 85 deg", {"impactor": {"angle_deg": 85.0}}),
    "retro75": ("retrograde impact, -75 deg", {"impactor": {"angle_deg": -75.0}}),
    "v10": ("10 km/s", {"impactor": {"speed": 10000.0}}),
    "d100km": ("100 km target (gravity-dominated)", {"target": {"diameter": 100e3}}),
    "d1km": ("1 km target (strength-dominated)", {"target": {"diameter": 1e3}}),
    "ice": ("icy target and impactor (Benz & Asphaug 1999 ice, rho0 917 kg/m3)", {"material": ICE}),
    "n500": ("500 particles", {"target": {"particles": 500}}),
    "n100k": ("100k particles (benchmark only)", {"target": {"particles": 100000}}),
}
DEFAULT_CASES = [c for c in CASES if c != "n100k"]


def scene_dict(case: str, n: int, workdir: str, cache: str, *, crossings=1.0, rotations=3.0,
               spin_n=None, stab_time=None) -> dict:
    """The scene of one case: a 10 km basalt target of n particles spinning at P = 3 h, hit by an
    impactor of Q/Q*_D = 0.3 at 5 km/s and 45 deg (1 smoothing length away), then the case's
    changes. The fragmentation phase lasts the contact time + `crossings` target crossing times
    (D / v_imp); a spin case lasts `rotations` periods. Stabilisation: `stab_time` [s] (default
    1 s per km of diameter: ~4 sound crossings, the stress is in the phase after it)."""
    _, over = CASES[case]
    d = {"name": f"stress_{case}", "target": {"diameter": 10e3, "particles": n, "period_h": 3.0},
         "impactor": {"q_ratio": 0.3, "speed": 5000.0, "angle_deg": 45.0, "gap": 1.0},
         "stabilization": {"delta": 0.05, "tolerance": 1e-2, "cache_dir": cache},
         # the numerics docs/stability.md's results were measured with (the library's defaults
         # before they became the default experiment's; pc + standard for the spin cases, docs/output.md)
         "numerics": {"scheme": "pc", "energy": "standard", "cd": 0.2, "theta": 0.5, "gravity_reuse": 0.0},
         "output": {"dir": os.path.join(workdir, case), "snapshots": 2, "dump": False}}
    for k, v in over.items():
        if k == "_spin":
            continue
        if k == "material":
            d["material"] = dict(v)
            continue
        d.setdefault(k, {}).update(v)
        if k == "target" and "spin_fraction" in v:
            d["target"].pop("period_h", None)
        if k == "impactor" and "diameter" in v:
            d["impactor"].pop("q_ratio", None)
    if over.get("_spin") and spin_n:
        d["target"]["particles"] = spin_n
    D = d["target"]["diameter"]
    d["stabilization"]["time"] = stab_time if stab_time else 1.0 * D / 1e3
    if over.get("_spin"):
        from pyrotsph import physics

        rho0 = d.get("material", {}).get("rho0", 2700.0)
        P = 2 * math.pi / (d["target"]["spin_fraction"] * physics.critical_omega(rho0))
        d["numerics"]["end_time"] = rotations * P
        d["output"]["snapshots"] = 3
    else:
        h = 1.3 * (math.pi / 6 * D**3 / d["target"]["particles"]) ** (1 / 3)
        v = d["impactor"]["speed"]
        d["numerics"]["end_time"] = d["impactor"]["gap"] * h / v + crossings * D / v
    return d


# ---- the measures (own small functions; at merge they can read pyrotsph/budgets.py) ----------
def nonfinite_count(state: dict) -> int:
    """Number of non-finite values in the per-atom arrays of a state."""
    import numpy as np

    return int(sum(np.size(a) - np.count_nonzero(np.isfinite(a)) for k, a in state.items()
                   if np.issubdtype(np.asarray(a).dtype, np.floating)))


def removed_budget(escaped: list[dict], times):
    """Cumulative kinetic + internal energy [J], momentum [kg m/s] and angular momentum about the
    origin [kg m2/s] of the particles removed beyond 6 R up to each time (at their removal)."""
    import numpy as np

    times = np.asarray(times)
    E, P, L = np.zeros(len(times)), np.zeros((len(times), 3)), np.zeros((len(times), 3))
    for rec in escaped:
        m, v, x = rec["mass"], rec["v"], rec["x"]
        at = times >= float(rec["time"][0]) - 1e-12 * max(1.0, abs(times[-1]))
        E[at] += 0.5 * np.sum(m * np.einsum("ij,ij->i", v, v)) + np.sum(m * rec["e"])
        P[at] += (m[:, None] * v).sum(0)
        L[at] += (m[:, None] * np.cross(x, v)).sum(0)
    return E, P, L


def budget_errors(diag: dict, escaped: list[dict], state0: dict) -> dict:
    """Largest relative errors over the diagnostic rows of (live + removed) total energy,
    momentum and angular momentum. Scales: energy, KE0 + U0 + |W0| (W = gravitational energy,
    so the error means the same for a bound target and a fast impactor); momentum, sum m|v| at
    t = 0; angular momentum, sum m |x x v| at t = 0 (both the magnitudes the pair forces
    exchange). The removed particles' gravitational energy at removal is not added (it is
    ~G M m / 6R per particle, small against their kinetic energy for ejecta above escape speed)."""
    import numpy as np

    t = diag["time"]
    E_rem, P_rem, L_rem = removed_budget(escaped, t)
    E = diag["kinetic_energy"] + diag["internal_energy"] + diag["potential_energy"] + E_rem
    P = diag["momentum"] + P_rem
    L = diag["angular_momentum"] + L_rem
    m, v, x = state0["mass"], state0["v"], state0["x"]
    e_scale = diag["kinetic_energy"][0] + abs(diag["internal_energy"][0]) + abs(diag["potential_energy"][0])
    p_scale = float(np.sum(m * np.linalg.norm(v, axis=1)))
    l_scale = float(np.sum(m * np.linalg.norm(np.cross(x, v), axis=1)))
    return {"energy_error": float(np.max(np.abs(E - E[0])) / e_scale),
            "energy_error_end": float((E[-1] - E[0]) / e_scale),
            "energy_error_live_only": float(np.max(np.abs(E - E_rem - E[0])) / e_scale),
            "momentum_error": float(np.max(np.linalg.norm(P - P[0], axis=1)) / p_scale),
            "momentum_error_live_only": float(np.max(np.linalg.norm(P - P_rem - P[0], axis=1)) / p_scale),
            "angular_momentum_error": float(np.max(np.linalg.norm(L - L[0], axis=1)) / l_scale)}


def mass_budget(state0: dict, state1: dict, escaped: list[dict]) -> float:
    """(live mass at the end + removed mass - initial mass) / initial mass."""
    import numpy as np

    m0 = float(np.sum(state0["mass"]))
    m_rem = float(sum(np.sum(e["mass"]) for e in escaped))
    return (float(np.sum(state1["mass"])) + m_rem - m0) / m0


def measure(r) -> dict:
    """All measures of a finished pyrotsph.phases.fragment.FragmentationResult."""
    import numpy as np

    from pyrotsph.engine.sph_output import read_diagnostics, read_snapshot

    diag = read_diagnostics(r.results_file)
    s0 = read_snapshot(r.results_file, 0)
    st = r.final_state
    out = {"N": int(len(s0["mass"])), "N_end": int(len(st["mass"])),
           "removed": int(sum(len(e["mass"]) for e in r.escaped)),
           "nonfinite": nonfinite_count(st) + nonfinite_count({k: diag[k] for k in diag}),
           "mass_budget": mass_budget(s0, st, r.escaped),
           # row 0 is the set-up's first step (the integrator ramps dt up from 1e-6 s): not a collapse
           "dt_min": float(np.min(diag["dt"][1:])), "dt_first": float(diag["dt"][0]),
           "steps": int(diag["step"][-1]), "t_end": float(diag["time"][-1]),
           "damaged_mass_fraction": float(diag["damaged_mass"][-1] / np.sum(s0["mass"])),
           "h_min_ratio": float(np.min(st["h"]) / np.min(s0["h"])),
           "rho_max_ratio": float(np.max(st["rho"]) / np.median(s0["rho"]))}
    out.update(budget_errors(diag, r.escaped, s0))
    return out


def dt_scale(scene, h_min: float) -> float:
    """The Courant step of the initial state [s]: courant * h_min / (c_L + v_imp), with the
    longitudinal sound speed c_L = sqrt((A + 4 mu / 3) / rho0) of the (possibly overridden)
    basalt constants. The floor of the tests is a fraction of it."""
    o = scene.material.overrides
    c_l = math.sqrt((o.get("till_A", 2.67e10) + 4.0 / 3.0 * o.get("shear", 2.27e10)) / scene.material.rho0)
    v = scene.impactor.speed if scene.impactor is not None else 0.0
    return scene.numerics.courant * h_min / (c_l + v)


def run_case_here(d: dict) -> dict:
    """Run one case in this process (SPMD under MPI) and measure it; never raises."""
    import traceback
    from dataclasses import replace

    from pyrotsph.phases.fragment import run_fragmentation
    from pyrotsph.scene import scene_from_dict

    t0 = time.perf_counter()
    spin = d.pop("_target_only", False)
    try:
        s = scene_from_dict(d)
        if spin:  # a target-only scene is expressed as Scene(impactor=None)
            s = replace(s, impactor=None)
        r = run_fragmentation(s, progress=False, resume=False)
        res = {"finished": True, "error": None}
        res.update(measure(r))
        res["dt_scale"] = dt_scale(s, s.target_h())
        res["dt_min_over_scale"] = res["dt_min"] / res["dt_scale"]
    except Exception as e:  # recorded, not hidden: the table shows the error
        res = {"finished": False, "error": f"{type(e).__name__}: {str(e).strip().splitlines()[-1][:300]}",
               "traceback": traceback.format_exc()[-2000:]}
    res["wall_s"] = time.perf_counter() - t0
    return res


WORKER = r'''
import json, sys
sys.path.insert(0, sys.argv[1])
import stress
from mpi4py import MPI
d = json.loads(open(sys.argv[2]).read())
res = stress.run_case_here(d)
res["ranks"] = MPI.COMM_WORLD.size
if MPI.COMM_WORLD.rank == 0:
    print("RESULT " + json.dumps(res), flush=True)
'''


def run_case(case: str, d: dict, ranks: int, timeout: float) -> dict:
    """Run one case in an MPI subprocess (a segfault or hang is recorded as not finished)."""
    tmp = os.path.dirname(d["output"]["dir"])
    spec = os.path.join(tmp, f"{case}.json")
    worker = os.path.join(tmp, "_stress_worker.py")
    with open(worker, "w") as f:
        f.write(WORKER)
    with open(spec, "w") as f:
        json.dump(dict(d, _target_only=bool(CASES[case][1].get("_spin"))), f)
    mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
    cmd = ([mpirun, "-np", str(ranks)] if ranks > 1 else []) + [sys.executable, worker, HERE, spec]
    t0 = time.perf_counter()
    try:
        p = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"finished": False, "error": f"timeout after {timeout:g} s wall", "wall_s": timeout, "ranks": ranks}
    lines = [l for l in p.stdout.splitlines() if l.startswith("RESULT ")]
    if not lines:
        return {"finished": False, "error": f"process exited {p.returncode}: {(p.stderr or p.stdout)[-400:]}",
                "wall_s": time.perf_counter() - t0, "ranks": ranks}
    return json.loads(lines[-1][7:])


def _fmt(x, f="{:.2e}"):
    return "—" if x is None else f.format(x)


def table(rows: list[dict]) -> str:
    """The markdown table of docs/stability.md."""
    out = ["| case | N | ranks | finished | non-finite | max dE/E | dE/E end | max dP/P | max dL/L | "
           "mass budget | removed | dt_min [s] | dt_min / dt_C0 | damaged | steps | wall [s] |", "|" + "---|" * 16]
    for r in rows:
        if not r.get("finished"):
            out.append(f"| {r['case']} | {r.get('N_req', '')} | {r.get('ranks', '')} | **no**: {r.get('error')} |"
                       + " |" * 11 + f" {r.get('wall_s', 0):.0f} |")
            continue
        out.append(f"| {r['case']} | {r['N']} | {r['ranks']} | yes | {r['nonfinite']} | {_fmt(r['energy_error'])} | "
                   f"{_fmt(r['energy_error_end'], '{:+.2e}')} | {_fmt(r['momentum_error'])} | "
                   f"{_fmt(r['angular_momentum_error'])} | {_fmt(r['mass_budget'], '{:.0e}')} | {r['removed']} | "
                   f"{_fmt(r['dt_min'], '{:.2e}')} | {_fmt(r.get('dt_min_over_scale'), '{:.2g}')} | "
                   f"{r['damaged_mass_fraction']:.2f} | {r['steps']} | {r['wall_s']:.0f} |")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", default=",".join(DEFAULT_CASES), help=f"comma list or 'all' (known: {', '.join(CASES)})")
    ap.add_argument("--n", type=int, default=2000, help="target particles of the impact cases")
    ap.add_argument("--spin-n", type=int, default=500, help="target particles of the spin case (3 rotations ~ 2e5 steps)")
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--crossings", type=float, default=1.0, help="impact phase length in target crossing times D/v")
    ap.add_argument("--rotations", type=float, default=3.0)
    ap.add_argument("--timeout", type=float, default=3600.0, help="per case [wall s]")
    ap.add_argument("--out", default=os.path.join(HERE, "results", "stress.json"))
    ap.add_argument("--list", action="store_true")
    a = ap.parse_args(argv)
    if a.list:
        for k, (what, _) in CASES.items():
            print(f"{k:10s} {what}")
        return 0
    cases = list(CASES) if a.cases == "all" else [c.strip() for c in a.cases.split(",") if c.strip()]
    for c in cases:
        if c not in CASES:
            ap.error(f"unknown case {c!r} (known: {', '.join(CASES)})")
    tmp = tempfile.mkdtemp(prefix="stress_")
    cache = os.path.join(tmp, "cache")
    old = {}
    if os.path.exists(a.out):  # keep other cases' records: re-running one case updates its row
        with open(a.out) as f:
            old = {r["case"]: r for r in json.load(f).get("cases", [])}
    for c in cases:
        d = scene_dict(c, a.n, tmp, cache, crossings=a.crossings, rotations=a.rotations, spin_n=a.spin_n)
        r = run_case(c, d, a.ranks, a.timeout)
        r.update(case=c, what=CASES[c][0], N_req=d["target"]["particles"], end_time_s=d["numerics"]["end_time"],
                 scene=d, date=time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()))
        old[c] = r
        msg = (f"nonfinite {r['nonfinite']}, dE {r['energy_error']:.2e}, dP {r['momentum_error']:.2e}, "
               f"dL {r['angular_momentum_error']:.2e}, mass {r['mass_budget']:.1e}, dt_min {r['dt_min']:.2e} s"
               if r.get("finished") else f"NOT FINISHED: {r.get('error')}")
        print(f"{c:10s} N={r.get('N', r['N_req'])} ranks={r.get('ranks')} wall {r.get('wall_s', 0):.0f} s: {msg}", flush=True)
        rows = [old[k] for k in CASES if k in old]
        os.makedirs(os.path.dirname(a.out), exist_ok=True)
        with open(a.out, "w") as f:
            json.dump({"machine": {"cpu_count": os.cpu_count(), "load_average": os.getloadavg()},
                       "cases": rows}, f, indent=1, default=float)
    print(table([old[k] for k in CASES if k in old]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
