"""Negative controls of the rotating-target tests of test_phases.py.

The one-rotation checks there (radius within 1 %, rms deviation from the rigid rotation below 1 %
of the equatorial speed, D = 0) cannot fail for lack of strength or of stabilisation at this size:
a 10 km body's stresses are far below its strength and artificial viscosity damps any start-up
transient within ~25 s. Measured with 250 particles: a strengthless body at P = 2 h keeps its
radius to 1e-5 over 300 s, and an unstabilised one at P = 3 h deviates from the rigid rotation by
4e-6 after 300 s — both pass. What strength and stabilisation do show is in the velocity field
(rms |v - v_rigid| / v_eq, `dev`):

* strength off, same spin (P = 2 h, beyond the critical period 2.009 h), same stabilised start:
  the deviatoric stress that held the shape is gone and the body starts to flow
  (dev 1.9e-3 after 10 s, against 5e-6 with strength on);
* no stabilisation (P = 3 h): the lattice starts without its equilibrium stresses and rings
  (dev 2.5e-4 in the first second, against 7e-6 for the stabilised target).
"""
from dataclasses import replace

import numpy as np
import pytest

from pyrotsph.phases import SPHRun, stabilized_target
from test_phases import ROT_N, rotation_checks, small_scene


def spin(scene, p, workdir, t_end):
    """The target alone, undamped, fracture on, to t_end [s]: rotation_checks at the end."""
    sc = replace(scene, impactor=None)
    run = SPHRun(sc, p, phase="fragmentation", workdir=str(workdir), box_half=1.5 * sc.target.diameter)
    run.advance(0)
    s0 = run.state()
    while run.time < t_end * (1 - 1e-12):
        run.advance(500, until=t_end)
    s1 = run.state()
    run.close()
    return rotation_checks(s0, s1, np.linalg.norm(sc.omega))


def test_supercritical_target_without_strength_flows(tmp_path):
    scene = small_scene(tmp_path, target={"period_h": 2.0, "particles": ROT_N})
    p, _ = stabilized_target(scene, workdir=str(tmp_path / "out"), progress=False)
    held = spin(scene, p, tmp_path / "on", 10.0)
    fluid = spin(replace(scene, numerics=replace(scene.numerics, strength=False)), p, tmp_path / "off", 10.0)
    print(f"P = 2 h, 10 s: strength on {held}, strength off {fluid}")
    assert held["dev"] < 5e-5  # held rigidly by its strength (one rotation: 8e-5, test_phases)
    assert fluid["dev"] > 5e-4  # the same body without strength deforms


def test_unstabilised_target_is_not_in_equilibrium(tmp_path):
    scene = small_scene(tmp_path, target={"particles": ROT_N})
    p, info = stabilized_target(scene, workdir=str(tmp_path / "out"), progress=False)
    assert info["time"] > 0
    raw = replace(scene, stabilization=replace(scene.stabilization, enabled=False))
    p_raw, info_raw = stabilized_target(raw, workdir=str(tmp_path / "out"), progress=False)
    assert info_raw["time"] == 0.0 and not np.array_equal(p_raw.S, p.S)
    stab = spin(scene, p, tmp_path / "stab", 1.0)
    unstab = spin(raw, p_raw, tmp_path / "raw", 1.0)
    print(f"P = 3 h, 1 s: stabilised {stab}, unstabilised {unstab}")
    assert stab["dev"] < 3e-5
    assert unstab["dev"] > 1e-4
