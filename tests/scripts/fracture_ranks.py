"""Flaws and damage of a small basalt cube under tension, saved on rank 0 (for test_fracture.py).

usage: fracture_ranks.py DATAFILE OUT.npz NSTEPS   — run the same data on 1 and 2 ranks and compare.
"""
import sys

import numpy as np
from mpi4py import MPI

import pyrotsph
from pyrotsph.particles import STATE_FIX, STATE_SECTION
from pyrotsph.engine.sph_setup import gather

datafile, out, nsteps = sys.argv[1], sys.argv[2], int(sys.argv[3])
lmp = pyrotsph.new_lammps()
for c in ["units si", "atom_style sphere", "atom_modify map array", "newton off", "boundary f f f",
          "comm_modify vel yes", STATE_FIX, f"read_data {datafile} fix ROTSPH_STATE NULL {STATE_SECTION}",
          "pair_style rotsph/solid", "pair_coeff * * basalt", "neighbor 0.3 bin",
          "neigh_modify every 1 delay 0 check yes", "fix flaws all rotsph/flaws seed 2024",
          "fix int all rotsph/integrate", "timestep 1e-6", f"run {nsteps}"]:
    lmp.command(c)
res = {k: gather(lmp, k) for k in ("i_nflaws", "d_eps_min", "d_eps_max", "d_D", "d_D13", "x")}
res["total"] = np.array(lmp.extract_fix("flaws", 0, 1, 0))
res["time"] = np.array(lmp.get_thermo("time"))
if MPI.COMM_WORLD.rank == 0:
    np.savez(out, **res)
lmp.close()
