"""The gravity field that a phase holds (numerics.gravity_reuse) is handed on when the phase
continues in a new LAMMPS instance after a chunk, as every SPH phase does (checkpoint.continue_from):

* while it is not due, the new instance's set-up does not evaluate gravity; the accelerations it
  applies are the held ones, bit for bit, and the potential energy is the held one;
* once gravity_reuse has passed since the evaluation, the set-up evaluates;
* when the atoms changed (a particle removed far away), it evaluates at once.

Before, every new instance evaluated at its set-up, so the field was held for one chunk at most
(up to 50 steps, ending at the output times): 10 evaluations in the 10k default impact's 10 s
where gravity_reuse = 2 s gives 5 (docs/fix_rotsph_gravity.md).
"""
from dataclasses import replace

import numpy as np
import pytest

from pyrotsph.engine.checkpoint import Checkpoint, continue_from, run_info
from pyrotsph.engine.sph_run import GRAVITY_CACHE, SPHRun
from pyrotsph.engine.sph_setup import gather
from pyrotsph.phases.fragment import impactor_particles
from pyrotsph.particles import Particles
from pyrotsph.phases.stabilize import target_particles
from test_phases import small_scene


def _scene(tmp, reuse):
    s = small_scene(tmp, stabilization={"enabled": False})
    return replace(s, numerics=replace(s.numerics, gravity_reuse=reuse))


def _first_chunk(scene, tmp, steps=20):
    tgt = target_particles(scene)
    run = SPHRun(scene, Particles.concat([tgt, impactor_particles(scene, tgt)]), phase="fragmentation",
                 workdir=str(tmp / "w"), box_half=1.5 * scene.target.diameter)
    run.advance(steps)
    return run


def _continued(scene, run, tmp, drop=0):
    """The next instance as the phases make it (run is closed); drop: remove the last `drop`
    particles first."""
    st = {**run.state(inertial=False), **run.restart_arrays()}
    if drop:
        st = {k: v[:-drop] for k, v in st.items()}
    ck = Checkpoint(state=st, time=run.time, step=run.step, snap_next=0, escaped=[], finished=False,
                    info=run_info(run))
    run.close()
    return continue_from(scene, ck, phase="fragmentation", workdir=str(tmp / "w"), box_half=1.5 * scene.target.diameter)


def test_a_held_field_is_handed_on_and_not_evaluated_again(tmp_path):
    scene = _scene(tmp_path, 100.0)  # held longer than the test runs
    run = _first_chunk(scene, tmp_path)
    assert run.fix_vector("gravity", 0) == 1  # the set-up's evaluation, then held
    acc, held = gather(run.lmp, GRAVITY_CACHE), run.gravity_held()
    assert held["time"] == 0.0 and held["count"] == len(acc)
    nxt = _continued(scene, run, tmp_path)
    nxt.advance(10)
    assert nxt.fix_vector("gravity", 0) == 0  # no evaluation in the new instance
    assert np.array_equal(gather(nxt.lmp, GRAVITY_CACHE), acc)
    assert nxt.fix_scalar("gravity") == held["energy"]
    assert nxt.gravity_held() == held
    nxt.close()


def test_a_due_field_is_evaluated_at_the_set_up(tmp_path):
    run = _first_chunk(_scene(tmp_path, 100.0), tmp_path)
    t1 = run.time
    assert run.gravity_held()["time"] == 0.0 and t1 > 0.0
    # the field of t = 0 handed to an instance that holds a field for t1 / 2 only: it is due
    nxt = _continued(_scene(tmp_path, 0.5 * t1), run, tmp_path)
    nxt.advance(0)
    assert nxt.fix_vector("gravity", 0) == 1
    assert nxt.gravity_held()["time"] == t1
    nxt.close()


def test_changed_atoms_are_evaluated_at_once(tmp_path):
    scene = _scene(tmp_path, 100.0)
    run = _first_chunk(scene, tmp_path)
    n = run.gravity_held()["count"]
    nxt = _continued(scene, run, tmp_path, drop=1)
    nxt.advance(0)
    assert nxt.fix_vector("gravity", 0) == 1
    assert nxt.gravity_held()["count"] == n - 1
    nxt.close()


def test_a_set_up_in_the_same_instance_keeps_the_field(tmp_path):
    """A set-up for a new neighbour reach (h neared its cap: SPHRun.advance, fix rotsph/integrate
    hstop) changes no atom: the held field stays, bit for bit, with its energy. After a deletion
    in the same instance the set-up evaluates at once, as in a new one."""
    scene = _scene(tmp_path, 100.0)
    run = _first_chunk(scene, tmp_path)
    acc, held = gather(run.lmp, GRAVITY_CACHE), run.gravity_held()
    run.need_setup = True
    run.advance(5)
    assert run.fix_vector("gravity", 0) == 1  # still the first set-up's evaluation only
    assert run.gravity_held() == held and np.array_equal(gather(run.lmp, GRAVITY_CACHE), acc)
    n = held["count"]
    run.lmp.command(f"group gone id {n}")
    run.lmp.command("delete_atoms group gone compress no")
    run.need_setup = True
    run.advance(0)
    assert run.fix_vector("gravity", 0) == 2 and run.gravity_held()["count"] == n - 1
    run.close()
