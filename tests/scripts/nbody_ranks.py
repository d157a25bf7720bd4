"""Helper for tests/phases/test_reaccumulation.py, run under mpirun: a small deterministic cloud
collapse (tree gravity, merging and bouncing) on any number of ranks.

usage: python nbody_ranks.py OUT.npz

Writes (rank 0) the surviving spheres ordered by ID (id, x, m, r) and the merge counters.
"""
import sys

import numpy as np

from pyrotsph.phases.nbody import COUNTERS, cold_cloud, run_reaccumulation

G, RHO = 6.674e-11, 2700.0


def main(out):
    from mpi4py import MPI

    n, r = 300, 100.0
    Rc = r * (n / 0.1) ** (1 / 3)
    s = cold_cloud(n, Rc, r, RHO, spin=(0.0, 0.0, 5e-5), seed=11)
    # a velocity dispersion of the order of the spheres' mutual escape speed (0.12 m/s): both
    # mergers and bounces
    s.v += np.random.default_rng(5).normal(scale=0.1, size=s.v.shape)
    tff = np.pi / 2 * np.sqrt(Rc**3 / (2 * G * s.mass))
    res = run_reaccumulation(s, 0.6 * tff, gravity="tree", chunk=40)
    f = res.spheres
    if MPI.COMM_WORLD.rank == 0:
        np.savez(out, id=f.id, x=f.x, m=f.m, r=f.r, counters=np.array([res.counters[k] for k in COUNTERS]),
                 steps=np.array([res.steps]), nprocs=np.array([MPI.COMM_WORLD.size]))


if __name__ == "__main__":
    main(sys.argv[1])
