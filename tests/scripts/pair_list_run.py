"""A cloud of particles with widely spread h, run for a few steps with one pair list; saves the
final state (rank 0). Used by tests/sph/test_pair_list.py under 1 and 2 ranks.
usage: pair_list_run.py DATAFILE OUT.npz NSTEPS own|lammps"""
import sys

import numpy as np
from mpi4py import MPI

import pyrotsph
from pyrotsph.engine import commands
from pyrotsph.engine.sph_setup import gather
from pyrotsph.particles import STATE_FIX, STATE_SECTION

datafile, out, nsteps, mode = sys.argv[1], sys.argv[2], int(sys.argv[3]), sys.argv[4]
assert mode in ("own", "lammps")
lmp = pyrotsph.new_lammps()
for c in ["units si", "atom_style sphere", "atom_modify map array sort 0 0.0", "newton off", "boundary f f f",
          "comm_modify vel yes", STATE_FIX, f"read_data {datafile} fix ROTSPH_STATE NULL {STATE_SECTION}",
          f"pair_style rotsph/solid energy compatible list {mode}", "pair_coeff * * basalt",
          "neighbor 0.4 bin", "neigh_modify every 1 delay 0 check yes",
          "fix int all rotsph/integrate scheme leapfrog", commands.REBUILD_BY_INTEGRATOR, "timestep 2e-5",
          f"run {nsteps}"]:
    lmp.command(c)
res = {k: gather(lmp, k) for k in ("x", "v", "radius", "d_rho", "d_e", "d2_S")}
if MPI.COMM_WORLD.rank == 0:
    np.savez(out, **res)
lmp.close()
