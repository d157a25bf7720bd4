"""Run a short solid-SPH impact-like scene from a data file and save the final state (rank 0).

Used by test_mpi.py under 1 and 2 ranks: usage  mpi_sph_run.py DATAFILE OUT.npz NSTEPS [pair opts]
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
          "pair_style rotsph/solid balsara yes astress 0.04 4", "pair_coeff * * basalt",
          "neighbor 8 bin", "neigh_modify every 1 delay 0 check yes",
          "fix int all rotsph/integrate", "timestep 1e-3", f"run {nsteps}"]:
    lmp.command(c)
res = {k: gather(lmp, k) for k in ("x", "v", "radius", "d_rho", "d_e", "d2_S")}
res["time"] = np.array(lmp.get_thermo("time"))
if MPI.COMM_WORLD.rank == 0:
    np.savez(out, **res)
lmp.close()
