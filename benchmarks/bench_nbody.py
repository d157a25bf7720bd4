"""Benchmark of the reaccumulation phase as it runs after a hand-off: a synthetic hand-off of
~20k spheres (pyrotsph.phases.nbody.fragment_cloud: a 10 km basalt body of overlapping spheres spinning
with P = 3 h, plus 15% ejecta in a cone with speeds from 0.3 v_esc to 2 km/s, dN/dv ~ v^-2.5)
run for 5 simulated days with the defaults of pyrotsph.phases.nbody.run_reaccumulation (the method's
overlap rule with f_v = 4, step 0.2 sqrt(r/|a|) <= 10 s, swept-path collision search, tree
gravity theta 0.5 quadrupole, early removal of receding unbound spheres) on 2 MPI ranks.

    python benchmarks/bench_nbody.py [--n 20000] [--ranks 2] [--days 5] [--wall-limit 900]
    python benchmarks/bench_nbody.py --halve --days 1     # step convergence: dt_max 10 s vs 5 s

Reports wall time (total and in LAMMPS runs), steps, spheres left, escaped, M_LR / M and the
wall time per simulated day, to benchmarks/results/nbody.json. With --wall-limit the run stops
after that many wall seconds (rank 0 decides) and the record says how far it got.
Goal (issue 8): 5 simulated days of a 20k-sphere hand-off in <= 5 min wall on 2 ranks.
The machine is shared: the record has each rank's user and system CPU seconds (on an
oversubscribed machine MPI ranks wait for each other at every collective, so wall >> CPU) and the
gravity fix's wall/CPU ratio of its tree walk as a load factor.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))


def worker(n, days, wall_limit, out, dt_max=10.0):
    import numpy as np
    from mpi4py import MPI

    from pyrotsph.phases.nbody import fragment_cloud, run_reaccumulation

    comm = MPI.COMM_WORLD
    s = fragment_cloud(n, 5000.0, period_h=3.0, seed=1)
    t0 = time.perf_counter()
    load = []

    class Stop(Exception):
        pass

    def cb(h, lmp):
        load.append((lmp.extract_fix("nb_grav", 0, 1, 4), lmp.extract_fix("nb_grav", 0, 1, 6)))
        if comm.bcast(time.perf_counter() - t0 > wall_limit if comm.rank == 0 else None, root=0):
            raise Stop

    ck = os.path.join(HERE, "results", f"_nbody_ck_{n}.npz")
    try:
        res = run_reaccumulation(s, days * 86400.0, merge=dict(f_v=4.0), escape_radius=20 * 5000.0, callback=cb,
                                 dt_max=dt_max, dt_factor=0.2 * dt_max / 10.0,
                                 checkpoint=ck, checkpoint_every=30.0, resume=False)
        done = True
    except Stop:
        from pyrotsph.phases.nbody import _read_npz

        done = False
        res = None
    total = time.perf_counter() - t0
    import resource

    ru = resource.getrusage(resource.RUSAGE_SELF)
    cpu = comm.gather((ru.ru_utime, ru.ru_stime), root=0)
    if comm.rank == 0:
        if res is None:
            meta, sp, esc = _read_npz(ck)
            rec = dict(finished=False, t_reached_s=meta["t"], steps=meta["steps"], lammps_wall_s=meta["wall"],
                       n_end=len(sp), escaped=len(esc), largest_mass_fraction=float(sp.m.max() / s.mass))
        else:
            rec = dict(finished=True, t_reached_s=res.t, steps=res.steps, lammps_wall_s=res.wall,
                       n_end=len(res.spheres), escaped=len(res.escaped), counters=res.counters,
                       largest_mass_fraction=float(res.spheres.m.max() / s.mass), end_reason=res.end_reason,
                       mass_budget_error=res.mass_budget_error,
                       n_by_day={str(round(h["t"] / 86400, 2)): h["n"] for h in res.history[:: max(1, len(res.history) // 20)]})
        lw = [a for a, b in load if b > 0]
        rec.update(n=n, ranks=comm.size, days=days, dt_max=dt_max, driver_wall_s=total,
                   cpu_user_s_per_rank=[c[0] for c in cpu], cpu_sys_s_per_rank=[c[1] for c in cpu],
                   bound_mass_fraction=None if res is None else float(res.spheres.mass / s.mass),
                   wall_per_sim_day_s=total / max(rec["t_reached_s"] / 86400.0, 1e-9),
                   load_factor=float(np.median([a / b for a, b in load if b > 0])) if lw else None)
        with open(out, "w") as f:
            json.dump(rec, f, indent=1)
        try:
            os.remove(ck)
        except OSError:
            pass


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--ranks", type=int, default=2)
    ap.add_argument("--days", type=float, default=5.0)
    ap.add_argument("--wall-limit", type=float, default=900.0)
    ap.add_argument("--halve", action="store_true", help="also run with the step halved and compare")
    ap.add_argument("--worker", nargs=5, metavar=("N", "DAYS", "WALL", "OUT", "DTMAX"))
    args = ap.parse_args()
    if args.worker:
        n, d, w, out, dtm = args.worker
        worker(int(n), float(d), float(w), out, float(dtm))
        return
    os.makedirs(os.path.join(HERE, "results"), exist_ok=True)
    mpirun = os.path.join(os.path.dirname(sys.executable), "mpirun")
    recs = []
    for dtm in ((10.0, 5.0) if args.halve else (10.0,)):
        out = os.path.join(HERE, "results", f"_nbody_{args.n}.json")
        cmd = [mpirun, "-np", str(args.ranks), sys.executable, os.path.abspath(__file__), "--worker", str(args.n),
               str(args.days), str(args.wall_limit), out, str(dtm)]
        subprocess.run(cmd, check=True)
        with open(out) as f:
            recs.append(json.load(f))
        os.remove(out)
        print(json.dumps(recs[-1], indent=1), flush=True)
    res = dict(benchmark="N-body phase of a synthetic 20k-sphere hand-off (pyrotsph.phases.nbody.run_reaccumulation)",
               machine=platform.node(), cpus=os.cpu_count(), date=time.strftime("%Y-%m-%d %H:%M"),
               load_average=os.getloadavg(), goal="5 simulated days in <= 300 s wall on 2 ranks", run=recs[0])
    if args.halve:
        a, b = recs
        res["step_halving"] = dict(runs=recs, d_largest_mass=abs(a["largest_mass_fraction"] / b["largest_mass_fraction"] - 1),
                                   d_bound_mass=(abs(a["bound_mass_fraction"] / b["bound_mass_fraction"] - 1)
                                                 if a["bound_mass_fraction"] and b["bound_mass_fraction"] else None))
        name = "nbody_halving.json"
    else:
        name = "nbody.json"
    with open(os.path.join(HERE, "results", name), "w") as f:
        json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
