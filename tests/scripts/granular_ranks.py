"""Helper for tests/phases/test_granular.py, run under mpirun: a small cold cloud collapsing with
granular contacts (direct gravity) on any number of ranks.

usage: python granular_ranks.py OUT.npz [FAC [MERGE]]   (rank 0 writes id, x, v of the spheres by ID;
FAC free-fall times, default 0.5; MERGE 1: reaccumulation.granular.merge = true)
"""
import sys

import numpy as np

from pyrotsph.phases.granular import run_granular
from pyrotsph.phases.nbody import cold_cloud
from pyrotsph.scene import Granular

G = 6.674e-11


def main(out, fac=0.5, merge=0):
    from mpi4py import MPI

    n, r = 120, 100.0
    Rc = r * (n / 0.2) ** (1 / 3)
    s = cold_cloud(n, Rc, r, 2700.0, spin=(0.0, 0.0, 2e-5), seed=7)
    tff = np.pi / 2 * np.sqrt(Rc**3 / (2 * G * s.mass))
    res = run_granular(s, float(fac) * tff, granular=Granular(max_overlap=0.03, steps_per_contact=15, merge=bool(int(merge))), gravity="direct",
                       chunk=500)
    f = res.spheres
    if MPI.COMM_WORLD.rank == 0:
        np.savez(out, id=f.id, x=f.x, v=f.v, steps=np.array([res.steps]), contacts=np.array([res.counters["contacts"]]),
                 merges=np.array([res.counters["merges"]]))


if __name__ == "__main__":
    main(*sys.argv[1:])
