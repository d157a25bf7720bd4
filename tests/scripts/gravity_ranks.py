"""Helper for tests/gravity/test_gravity.py, run under mpirun: gravity on a data file, on any number of ranks.

usage: python gravity_ranks.py DATAFILE OUT.npz NSTEPS DT [fix rotsph/gravity keywords...]

Reads the data file, evaluates fix rotsph/gravity (run 0), then runs NSTEPS steps of fix nve
with time step DT, and writes (on rank 0) the forces of the first evaluation, the positions at
the end, both ordered by atom ID, and the potential energies to OUT.npz.
"""
import sys

import numpy as np

import pyrotsph
from pyrotsph.engine.lmp import integer, num, path_arg, word
from pyrotsph.engine.sph_setup import gather


def main(argv):
    from mpi4py import MPI

    data, out, nsteps, dt = argv[1], argv[2], int(argv[3]), float(argv[4])
    kw = " ".join(word(a, "keyword") if a.isidentifier() else integer(int(a), "value") if a.isdigit()
                  else num(a, "value") for a in argv[5:])
    lmp = pyrotsph.new_lammps()
    for c in ["units si", "atom_style sphere", "atom_modify map array", "boundary f f f",
              "comm_modify cutoff 1.0", f"read_data {path_arg(data, 'data')}",
              f"fix grav all rotsph/gravity {kw}", f"timestep {num(dt, 'dt')}", "run 0"]:
        lmp.command(c)
    f0 = gather(lmp, "f")
    pe0 = lmp.extract_fix("grav", 0, 0)
    lmp.command("fix move all nve")
    lmp.command(f"run {int(nsteps)}")
    x1 = gather(lmp, "x")
    pe1 = lmp.extract_fix("grav", 0, 0)
    nev = lmp.extract_fix("grav", 0, 1, 0)
    if MPI.COMM_WORLD.rank == 0:
        np.savez(out, f0=f0, x1=x1, pe=np.array([pe0, pe1]), nev=np.array([nev]),
                 nprocs=np.array([MPI.COMM_WORLD.size]))
    lmp.close()


if __name__ == "__main__":
    main(sys.argv)
