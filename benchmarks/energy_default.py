"""The fragmentation phase of the default scene (inputs/default.toml) with a chosen energy
scheme; prints the conservation errors of live + removed (budgets.phase_errors).

    mpirun -np 2 python benchmarks/energy_default.py compatible out/energy_default_c [n_min] [scheme] [end_time]
"""
import json
import os
import sys
from dataclasses import replace

from pyrotsph import budgets
from pyrotsph.phases.fragment import run_fragmentation
from pyrotsph.engine.sph_output import read_diagnostics
from pyrotsph.family.plots import write_energy_plot
from pyrotsph.scene import load_scene

HERE = os.path.dirname(os.path.abspath(__file__))
energy, out = sys.argv[1], sys.argv[2]
n_min = int(sys.argv[3]) if len(sys.argv) > 3 else 100
sc = load_scene(os.path.join(HERE, "..", "inputs", "default.toml"))
scheme = "leapfrog" if energy == "compatible" else (sys.argv[4] if len(sys.argv) > 4 else "pc")
end = float(sys.argv[5]) if len(sys.argv) > 5 else sc.numerics.end_time
sc = replace(sc, numerics=replace(sc.numerics, energy=energy, scheme=scheme, end_time=end),
             impactor=replace(sc.impactor, min_particles=n_min),
             output=replace(sc.output, dir=out, dump=False)).validate()
r = run_fragmentation(sc, progress=False, resume=False)
from mpi4py import MPI

if MPI.COMM_WORLD.rank == 0:
    d = read_diagnostics(r.results_file)
    e = budgets.phase_errors(d)
    e["live_only"] = budgets.phase_errors(d, removed=False)["energy"]
    e["removed_mass"] = float(d["escaped_mass"][-1])
    e["removed_energy_end"] = float(d["removed_kinetic_energy"][-1] + d["removed_internal_energy"][-1]
                                    + d["removed_potential_energy"][-1])
    e["removed_potential_energy_end"] = float(d["removed_potential_energy"][-1])
    e["steps"], e["wall"] = int(d["step"][-1]), float(d["wall_time"][-1])
    e["scene"] = {"energy": energy, "scheme": scheme, "impactor_min_particles": n_min, "end_time": end}
    name = f"default_{energy}_{scheme}_n{n_min}_t{end:g}"
    with open(os.path.join(HERE, "results", f"energy_{name}.json"), "w") as f:
        json.dump(e, f, indent=1)
    write_energy_plot(os.path.join(HERE, "results", f"energy_{name}.png"), d)
    print(json.dumps(e))
