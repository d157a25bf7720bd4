"""Lattice handedness (issue 22, docs/convergence.md "Lattice handedness"): the still twins at +phi
and -phi of one lattice and flaw seed, through the stabilisation and the SPH phase to the
hand-off, one case per call (1 rank), one JSON line appended to the results file:

    .venv/bin/python benchmarks/lattice_twins.py --lattice fcc --particles 1500 --angle 45 --seed 1
    .venv/bin/python benchmarks/lattice_twins.py --report      # the table of the results file

The scene: D = 10 km still basalt target, Q/Q*_D = 0.1 at 5 km/s (the campaign's case whose still
twins differed, docs/campaigns.md), stabilisation 60 s at 0.05 /s, hand-off at 8 s. Per case:
the largest remnant at the hand-off (friends of friends, pairs within 1.5 (h_i + h_j) / 2), its
mass and spin omega_z (the still target's spin change), and the z angular momentum of the target
material (type 1) about the centre of mass. The mirror twin's spin is -omega_z exactly when the
lattice has no handedness and the flaws are mirrored too; flaws are random per particle, so
the twins differ by the flaw-seed noise: bias = (omega(+phi) + omega(-phi)) / 2 against the
spread of omega(+phi) over seeds. The stabilisation's relaxation of each lattice is recorded
too (the diagnostics' rms |v - v_rot| / v_ref, and the rms displacement from the lattice).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(REPO, "benchmarks", "results", "lattice_twins.jsonl")


def scene(lattice, particles, angle, seed, out, end_time=8.0, period_h=0.0):
    from pyrotsph.scene import scene_from_dict

    return scene_from_dict({
        "name": f"twin_{lattice}_{particles}_{angle:g}_{seed}",
        "target": {"diameter": 10e3, "particles": particles, "period_h": period_h, "lattice": lattice},
        "impactor": {"q_ratio": 0.1, "speed": 5000.0, "angle_deg": angle},
        "stabilization": {"time": 60.0, "delta": 0.05, "tolerance": 1e-3,
                          "cache_dir": os.path.join(out, "cache")},
        "numerics": {"preset": "balanced", "end_time": end_time, "seed": seed},
        "output": {"dir": os.path.join(out, f"{lattice}_{particles}_{angle:+g}_{seed}_P{period_h:g}"), "snapshots": 1,
                   "dump": False}})


def twin_case(sc) -> dict:
    """The SPH phase of one twin to its hand-off, and what is measured of it."""
    from pyrotsph.family.fragments import fragments
    from pyrotsph.phases.fragment import run_fragmentation
    from pyrotsph.phases.stabilize import target_particles

    t0 = time.process_time()
    res = run_fragmentation(sc, progress=False, resume=False)
    st = res.final_state
    m, x, v, h = st["mass"], st["x"], st["v"], st["h"]
    fr = fragments(m, x, v, density=st["rho"], linking_length=1.5 * h)
    tgt = st["type"] == 1
    com = (m[:, None] * x).sum(0) / m.sum()
    vcm = (m[:, None] * v).sum(0) / m.sum()
    lz_t = float(np.sum(m[tgt] * np.cross(x[tgt] - com, v[tgt] - vcm)[:, 2]))
    stab = res.stabilization
    p0 = target_particles(sc)  # the lattice before the stabilisation, in id order
    return {"lattice": sc.target.lattice, "particles_asked": sc.target.particles, "n_target": int(tgt.sum()),
            "n_impactor": int((~tgt).sum()), "angle": sc.impactor.angle_deg, "seed": sc.numerics.seed,
            "M_LR": float(fr.mass[0] / m.sum()), "omega_LR_z": float(fr.spin[0][2]),
            "Lz_target": lz_t, "stab_measure": stab.get("measure"), "stab_time": stab.get("time"),
            "n0": len(p0), "cpu_s": time.process_time() - t0}


def stabilisation_relaxation(sc) -> dict:
    """How far the stabilisation moved the lattice (turned by the rigid rotation omega t of a
    spinning target): rms and max displacement / spacing, rms
    density deviation / rho0, and the diagnostics' last rms |v - v_rot| / v_ref."""
    from pyrotsph.phases.stabilize import stabilized_target, target_particles

    p0 = target_particles(sc)
    p, info = stabilized_target(sc, workdir=sc.output.dir, progress=False)
    dx = float((p0.m[0] / sc.material.rho0) ** (1 / 3))
    assert len(p) == len(p0)  # the stabilised state comes in atom-ID order, the lattice's
    w = np.asarray(sc.omega, float)  # the lattice turned with the body's rigid rotation over the phase
    x0 = p0.x
    if np.linalg.norm(w) > 0:
        from scipy.spatial.transform import Rotation

        x0 = Rotation.from_rotvec(w * info["time"]).apply(p0.x)
    d = np.linalg.norm(p.x - x0, axis=1) / dx
    r = np.linalg.norm(p0.x, axis=1) / (0.5 * sc.target.diameter)
    return {"rms_disp": float(np.sqrt(np.mean(d**2))), "max_disp": float(d.max()),
            "rms_disp_outer": float(np.sqrt(np.mean(d[r > 0.8] ** 2))),
            "rms_drho": float(np.std(p.rho / sc.material.rho0 - 1.0)),
            "mean_drho": float(np.mean(p.rho / sc.material.rho0 - 1.0)), "measure": info.get("measure"),
            "time": info.get("time")}


def report(path=RESULTS):
    """The markdown tables of docs/convergence.md ("Lattice handedness") from the results file."""
    rows = [json.loads(line) for line in open(path)]
    print("| lattice | N asked (made) | seeds | omega(+45) mean, sd over seeds [rad/s] | asymmetry a per seed [%] "
          "| mean (w(+) + w(-)) / 2 [rad/s] |\n|---|---|---|---|---|---|")
    for lat, n in sorted({(r["lattice"], r["particles_asked"]) for r in rows if "omega_LR_z" in r}):
        by_seed = {}
        for r in rows:
            if r.get("lattice") == lat and r.get("particles_asked") == n and "omega_LR_z" in r:
                by_seed.setdefault(r["seed"], {})[r["angle"]] = r
        pairs = [(s[45.0], s[-45.0]) for _, s in sorted(by_seed.items()) if 45.0 in s and -45.0 in s]
        wp = np.array([a["omega_LR_z"] for a, _ in pairs])
        wm = np.array([b["omega_LR_z"] for _, b in pairs])
        asym = np.abs(wp + wm) / (np.abs(wp) + np.abs(wm))
        sd = f"{np.std(wp, ddof=1):.2g}" if len(wp) > 1 else "-"
        print(f"| {lat} | {n} ({pairs[0][0]['n_target']}) | {len(pairs)} | {wp.mean():.4g}, {sd} | "
              + ", ".join(f"{100 * x:.2f}" for x in asym) + f" | {np.mean(0.5 * (wp + wm)):+.2g} |")
    print("\n| lattice | N | P [h] | rms displacement / spacing | outer 20 % | max | rms rho/rho0 - 1 | "
          "mean rho/rho0 - 1 | rms abs(v - v_rot) / v_ref | stopped at [s] |\n|---|---|---|---|---|---|---|---|---|---|")
    for r in rows:
        if "rms_disp" in r:
            print(f"| {r['lattice']} | {r['particles_asked']} | {r.get('period_h', 0.0):g} | " + " | ".join(
                f"{r[k]:.3g}" for k in ("rms_disp", "rms_disp_outer", "max_disp", "rms_drho", "mean_drho", "measure", "time")) + " |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--lattice", default="fcc")
    ap.add_argument("--particles", type=int, default=1500)
    ap.add_argument("--angle", type=float, default=45.0)
    ap.add_argument("--seed", type=int, default=1234)
    ap.add_argument("--end-time", type=float, default=8.0)
    ap.add_argument("--out", default=os.path.join(REPO, "out", "lattice_twins"))
    ap.add_argument("--stabilisation", action="store_true", help="only the stabilisation's relaxation")
    ap.add_argument("--period-h", type=float, default=0.0, help="the target's spin period (with --stabilisation)")
    ap.add_argument("--results", default=RESULTS)
    ap.add_argument("--report", action="store_true")
    a = ap.parse_args(argv)
    if a.report:
        return report(a.results)
    sc = scene(a.lattice, a.particles, a.angle, a.seed, a.out, a.end_time, a.period_h)
    row = ({"lattice": a.lattice, "particles_asked": a.particles, "period_h": a.period_h, **stabilisation_relaxation(sc)}
           if a.stabilisation else twin_case(sc))
    print(json.dumps(row))
    with open(a.results, "a") as f:
        f.write(json.dumps(row) + "\n")


if __name__ == "__main__":
    sys.exit(main())
