"""The pipeline's phases, in order: :mod:`.stabilize` (the cached stabilised target),
:mod:`.fragment` (the impact and the SPH fragmentation phase), :mod:`.handoff` (SPH particles to
hard spheres), :mod:`.nbody` (hard-sphere reaccumulation) or :mod:`.granular` (LAMMPS GRANULAR
contacts), and :mod:`.end_state` (the N-body end state on disk, ``reaccumulated.h5``).
Imports go down to :mod:`pyrotsph.engine` and the base, never up.

    from pyrotsph.phases import run_fragmentation
    from pyrotsph.scene import load_scene
    result = run_fragmentation(load_scene("inputs/default.toml"))
"""
from ..engine.checkpoint import _load_checkpoint, _save_checkpoint  # noqa: F401
from ..engine.sph_run import CHUNK_STEPS, STATE_ARRAYS, SPHRun, _comm, _log, physics_summary  # noqa: F401
from .fragment import FragmentationResult, impactor_particles, run_fragmentation  # noqa: F401
from .stabilize import _cache_path, stabilized_target, target_particles  # noqa: F401
