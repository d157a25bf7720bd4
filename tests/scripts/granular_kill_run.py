"""Runner for the granular kill test (tests/phases/test_granular_resume.py), on 1 rank or under mpirun:

    python granular_kill_run.py CHECKPOINT OUT.npz [PACE]

A small hand-off-like cloud (a 2 km lattice body with ejecta, 3 % design overlap, t_c / 15) for
1500 s of granular reaccumulation, a checkpoint every 0.5 s of wall time; the final state goes to
OUT.npz through nbody.save_result (rank 0). Run it, kill it, run it again: it resumes.
PACE [s]: wall time to wait after every chunk (so the run to be killed lasts long enough on a
fast machine; waiting changes nothing in the physics).
"""
import sys
import time

from pyrotsph.phases.granular import run_granular
from pyrotsph.phases.nbody import fragment_cloud
from pyrotsph.scene import Granular


def main(ck, out, pace=0.0):
    s = fragment_cloud(120, 2000.0, ejecta_fraction=0.3, v_max=20.0, period_h=5.0, seed=2)
    run_granular(s, 1500.0, granular=Granular(max_overlap=0.03, steps_per_contact=15), gravity="direct",
                 checkpoint=ck or None, checkpoint_every=0.5, result=out,
                 callback=(lambda h, lmp: time.sleep(pace)) if pace > 0 else None)


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2], float(sys.argv[3]) if len(sys.argv) > 3 else 0.0)
