"""Energy budget of small default-like impacts (issue 14): the largest and the final relative
error of the total energy (live + removed) of the fragmentation phase, for a one-particle and a
resolved impactor and both energy schemes. Figures and JSON go to benchmarks/results/.

    python benchmarks/energy_budget.py                         # the table
    python benchmarks/energy_budget.py '{"numerics": {"correction": false}}' 1 '{"end_time": 1.5}' n1_nocorr
                                       # one case: overrides, impactor min_particles, scene kw, label
Results: results/energy_budget.json (the table, 8 s), results/energy_isolation.jsonl (1.5 s
runs isolating the spike: correction tensor off, strength off, gravity off, CFL 0.05, leapfrog),
results/energy_<label>.png.
"""
import json
import os
import sys
import tempfile
import time

import numpy as np

from pyrotsph import budgets
from pyrotsph.phases.fragment import run_fragmentation
from pyrotsph.engine.sph_output import read_diagnostics
from pyrotsph.family.plots import write_energy_plot
from pyrotsph.scene import scene_from_dict

HERE = os.path.dirname(os.path.abspath(__file__))


def scene(over, n_imp, tmp, particles=3000, end_time=8.0):
    d = {"name": "budget", "target": {"diameter": 10e3, "particles": particles, "period_h": 3.0},
         "impactor": {"q_ratio": 0.3, "speed": 5000.0, "angle_deg": 45.0, "min_particles": n_imp},
         "stabilization": {"enabled": False},
         "numerics": {"end_time": end_time, "theta": 0.7, "gravity_reuse": 0.5},
         "output": {"dir": tmp, "snapshots": 2, "dump": False}}
    for k, v in over.items():
        d.setdefault(k, {}).update(v)
    return scene_from_dict(d)


def one(over, n_imp, label, **kw):
    tmp = tempfile.mkdtemp(prefix="ebud_")
    sc = scene(over, n_imp, tmp, **kw)
    t0 = time.perf_counter()
    r = run_fragmentation(sc, progress=False, resume=False)
    d = read_diagnostics(r.results_file)
    e = budgets.phase_errors(d)
    live = budgets.phase_errors(d, removed=False)["energy"]
    k = int(np.argmax(np.abs((d["total_energy"] - d["total_energy"][0]))))
    row = {"case": label, "n_impactor": int((r.final_state["type"] == 2).sum()) + sum(int((x["type"] == 2).sum()) for x in r.escaped),
           "E_max": e["energy"]["max_rel_error"], "t_max": e["energy"]["at_time"], "E_end": e["energy"]["end_rel_error"],
           "E_end_live_only": live["end_rel_error"], "P_max": e["momentum"]["max_rel_error"],
           "L_max": e["angular_momentum"]["max_rel_error"], "steps": int(d["step"][-1]),
           "removed_mass_frac": float(d["escaped_mass"][-1] / (r.final_state["mass"].sum() + d["escaped_mass"][-1])),
           "at_max": {q: float(d[q][k] - d[q][0]) for q in ("kinetic_energy", "internal_energy", "potential_energy")},
           "wall": time.perf_counter() - t0}
    write_energy_plot(os.path.join(HERE, "results", f"energy_{label}.png"), d)
    print(json.dumps(row), flush=True)
    return row


if __name__ == "__main__":
    if len(sys.argv) > 1:
        over = json.loads(sys.argv[1])
        n_imp = int(sys.argv[2]) if len(sys.argv) > 2 else 100
        kw = json.loads(sys.argv[3]) if len(sys.argv) > 3 else {}
        one(over, n_imp, sys.argv[4] if len(sys.argv) > 4 else "case", **kw)
    else:
        rows = []
        for n_imp in (1, 100):
            for energy in ("standard", "compatible"):
                num = {"energy": energy, "scheme": "leapfrog" if energy == "compatible" else "pc"}
                rows.append(one({"numerics": num}, n_imp, f"n{n_imp}_{energy}"))
        with open(os.path.join(HERE, "results", "energy_budget.json"), "w") as f:
            json.dump(rows, f, indent=1)
