"""A short impact of test_phases.small_scene, run under mpirun: mpi_phase_run.py CACHE OUTDIR"""
import pathlib
import sys

sys.path[:0] = [str(pathlib.Path(__file__).parent.parent), str(pathlib.Path(__file__).parent.parent / "phases")]
from test_phases import small_scene  # noqa: E402

from pyrotsph.phases import run_fragmentation  # noqa: E402

cache, out = sys.argv[1], pathlib.Path(sys.argv[2])
tmp = pathlib.Path(cache).parent
scene = small_scene(tmp, output={"dir": str(out), "dump": False}, numerics={"end_time": 0.5})
run_fragmentation(scene, progress=False, resume=False)
