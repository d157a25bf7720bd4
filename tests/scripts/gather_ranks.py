"""engine.sph_setup.gather_many under MPI: atoms created in scrambled ID order, all of them in
the box's lower half in x (so with 2 ranks cut in x, the upper rank holds none); each rank
writes what it gathered. usage: gather_ranks.py OUT_PREFIX"""
import sys

import numpy as np
from mpi4py import MPI

import pyrotsph
from pyrotsph.engine.lmp import create_atoms
from pyrotsph.engine.sph_setup import gather, gather_many

out = sys.argv[1]
rng = np.random.default_rng(7)
n = 257
ids = rng.permutation(np.arange(1, n + 1)).astype(np.int64)
x = np.column_stack([rng.uniform(-9.0, -1.0, n), rng.uniform(-9.0, 9.0, n), rng.uniform(-9.0, 9.0, n)])
types = 1 + (ids % 2).astype(np.int32)
lmp = pyrotsph.new_lammps()
for c in ["units si", "atom_style sphere", "atom_modify map array", "boundary f f f",
          "processors * 1 1", "region b block -10 10 -10 10 -10 10", "create_box 2 b",
          "fix S all property/atom d2_S 6"]:
    lmp.command(c)
create_atoms(lmp, ids, types, x, np.zeros((n, 3)))
nlocal = lmp.extract_global("nlocal")
mine = lmp.numpy.extract_atom("id")[:nlocal]
S = lmp.numpy.extract_atom("d2_S")
S[:nlocal] = np.asarray(mine, float)[:, None] * np.arange(1, 7)  # row of atom k: k * (1..6)
got = gather_many(lmp, ["id", "x", "type", "d2_S"])
got = {k.replace("2_", "2"): v for k, v in got.items()}  # d2_S -> d2S
np.savez(f"{out}_{MPI.COMM_WORLD.rank}.npz", nlocal=nlocal, one=gather(lmp, "x"), ids=ids, x_in=x,
         types_in=types, **got)
lmp.close()
