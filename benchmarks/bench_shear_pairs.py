"""Cost of `pair_style rotsph/solid shear_pairs body` (shear terms only within one intact body)
against `shear_pairs all`, on an impact-like set-up, 1 rank.

    python benchmarks/bench_shear_pairs.py [--quick]

A 10k-particle basalt sphere (R = 5 km) with a 100-particle impactor (type 2, its own h) in
contact at 5 km/s, no gravity, fracture off; (a) all intact, (b) 30 % of the target particles
fully damaged at random (the excluded-pair branch is taken often and unpredictably: the worst
case), (c) a fully damaged cap on the impact side (about 30 %, spatially coherent, as in an impact). Each configuration: a
warm-up of 5 steps, then 30 steps timed; the two switches alternate, 4 times (best kept).
Results: benchmarks/results/shear_pairs.json (particle-steps per CPU second).
"""
import json
import os
import sys
import tempfile
import time

import numpy as np

HERE = os.path.dirname(os.path.abspath(__file__))


def scene(damaged):
    from pyrotsph.particles import Particles, sphere

    tgt = sphere(5000.0, 10000, 2700.0)
    imp = sphere(285.0, 100, 2700.0)
    d = 5000.0 + 285.0 - 0.5 * float(imp.h[0])
    imp.x += [d / np.sqrt(2), d / np.sqrt(2), 0.0]
    imp.v[:] = [-5e3 / np.sqrt(2), -5e3 / np.sqrt(2), 0.0]
    imp.type[:] = 2
    if damaged == "random":
        rng = np.random.default_rng(1)
        tgt.D[rng.random(len(tgt)) < 0.3] = 1.0
    elif damaged == "cap":  # the impact side, as after the first second of an impact
        tgt.D[(tgt.x[:, 0] + tgt.x[:, 1]) / np.sqrt(2) > 0.2 * 5000.0] = 1.0
    p = Particles.concat([tgt, imp])
    return p


def measure(p, shear_pairs, nstep, tmp):
    import pyrotsph
    from pyrotsph.engine.sph_setup import setup_sph

    lmp = pyrotsph.new_lammps()
    try:
        setup_sph(lmp, p, [-8000.0] * 3, [8000.0] * 3,
                  pair={"shear_pairs": shear_pairs, "fracture": False},
                  materials={1: ("basalt", {}), 2: ("basalt", {})}, datafile=os.path.join(tmp, "b.data"))
        lmp.command("run 5")
        # CPU time of this (single-threaded) process: the machine is shared, wall time is not
        # reproducible under other users' load
        t0 = time.process_time()
        lmp.command(f"run {nstep} pre no post no")
        wall = time.process_time() - t0
    finally:
        lmp.close()
    return len(p) * nstep / wall


def main():
    quick = "--quick" in sys.argv
    nstep = 10 if quick else 30
    tmp = tempfile.mkdtemp(prefix="bench_shear_")
    rows = []
    for damaged in ("none", "random", "cap"):
        p = scene(damaged)
        rates = {"body": [], "all": []}
        for _ in range(1 if quick else 4):
            for sp in ("body", "all"):
                rates[sp].append(measure(p, sp, nstep, tmp))
        row = {"N": len(p), "damaged": damaged, "damaged_fraction": float(np.mean(p.D[p.type == 1])),
               "steps": nstep, "ranks": 1,
               "body_particle_steps_per_s": max(rates["body"]), "all_particle_steps_per_s": max(rates["all"]),
               "runs": rates}
        row["body_over_all"] = row["body_particle_steps_per_s"] / row["all_particle_steps_per_s"]
        rows.append(row)
        print(f"N={row['N']} damaged {damaged} ({row['damaged_fraction']:.0%}): body {row['body_particle_steps_per_s']:.3g}, "
              f"all {row['all_particle_steps_per_s']:.3g} particle-steps/s (ratio {row['body_over_all']:.3f}; "
              f"best of {len(rates['body'])})", flush=True)
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    with open(os.path.join(HERE, "results", "shear_pairs.json"), "w") as f:
        json.dump({"date": time.strftime("%Y-%m-%d"), "results": rows}, f, indent=1)


if __name__ == "__main__":
    main()
