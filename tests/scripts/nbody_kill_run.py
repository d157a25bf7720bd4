"""Runner for the N-body kill test (tests/phases/test_nbody_long.py), under mpirun:

    python nbody_kill_run.py CHECKPOINT OUT.npz [PACE]

A small fragment cloud (a body of overlapping spheres plus ejecta) for 0.6 days with the
defaults of run_reaccumulation, a checkpoint every second of wall time; the final state goes
to OUT.npz through nbody.save_result (rank 0). Run it, kill it, run it again: it resumes.
PACE [s]: wall time to wait after every chunk (the run to be killed lasts long enough on a fast
machine; waiting changes nothing in the physics).
"""
import sys
import time

from pyrotsph.phases.nbody import fragment_cloud, run_reaccumulation


def main(ck, out, pace=0.0):
    s = fragment_cloud(800, 2000.0, period_h=4.0, seed=3)
    run_reaccumulation(s, 0.6 * 86400.0, merge=dict(f_v=4.0), dt_max=40.0, chunk=60, escape_radius=20 * 2000.0,
                       checkpoint=ck or None, checkpoint_every=1.0, result=out,
                       callback=(lambda h, lmp: time.sleep(pace)) if pace > 0 else None)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], float(sys.argv[3]) if len(sys.argv) > 3 else 0.0)
