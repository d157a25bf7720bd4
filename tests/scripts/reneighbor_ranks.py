"""Two basalt blocks that collide, with the neighbour list rebuilt by fix rotsph/integrate's
relative or absolute trigger; the final state and the rebuild counts saved on rank 0 (for
tests/sph/test_reneighbor.py).

usage: reneighbor_ranks.py DATAFILE OUT.npz NSTEPS relative|absolute [HGROW]
(HGROW: the pair style's hgrow, its default 2 if not given; the ghost cutoff is 2 hgrow max h + skin)
"""
import sys

import numpy as np
from mpi4py import MPI

import pyrotsph
from pyrotsph.engine import commands
from pyrotsph.engine.sph_setup import gather
from pyrotsph.particles import STATE_FIX, STATE_SECTION

datafile, out, nsteps, mode = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
hgrow = float(sys.argv[5]) if len(sys.argv) > 5 else 2.0
assert mode in ("relative", "absolute")
lmp = pyrotsph.new_lammps()
for c in ["units si", "atom_style sphere", "atom_modify map array", "newton off", "boundary f f f",
          "comm_modify vel yes", STATE_FIX, f"read_data {datafile} fix ROTSPH_STATE NULL {STATE_SECTION}",
          f"pair_style rotsph/solid hgrow {hgrow!r}", "pair_coeff * * basalt", "neighbor 0.26 bin",
          f"fix int all rotsph/integrate reneighbor {mode}", commands.REBUILD_BY_INTEGRATOR,
          "timestep 1e-6", f"run {nsteps}"]:
    lmp.command(c)
res = {k: gather(lmp, k) for k in ("x", "v", "radius", "d_rho", "d_e", "d2_S")}
res["time"] = np.array(lmp.get_thermo("time"))
res["forced"] = np.array(lmp.extract_fix("int", 0, 1, 4))
res["spared"] = np.array(lmp.extract_fix("int", 0, 1, 9))
res["nghost"] = np.array(MPI.COMM_WORLD.allreduce(lmp.extract_global("nghost")))
if MPI.COMM_WORLD.rank == 0:
    np.savez(out, **res)
lmp.close()
