"""Scene validation: every invalid field gives an error that names it; nothing unchecked reaches
LAMMPS; the scene turns into the expected commands."""
import math
import os
import re

import pytest

from conftest import REPO
from pyrotsph import physics
from pyrotsph.engine import commands
from pyrotsph.scene import Scene, SceneError, load_scene, scene_from_dict

BAD = [
    ({"name": "x\nshell rm -rf /"}, "name"),
    ({"name": "two words"}, "name"),
    ({"target": {"diameter": -1.0}}, "target.diameter"),
    ({"target": {"diameter": "10 km"}}, "target.diameter"),
    ({"target": {"particles": 10}}, "target.particles"),
    ({"target": {"particles": 1000.5}}, "target.particles"),
    ({"target": {"period_h": -3}}, "target.period_h"),
    ({"target": {"period_h": 3, "spin_fraction": 0.5}}, "target.spin_fraction"),
    ({"target": {"spin_axis": [0, 0]}}, "target.spin_axis"),
    ({"target": {"spin_axis": [0, 0, 0]}}, "target.spin_axis"),
    ({"target": {"frame": "rotating"}}, "target.frame"),
    ({"target": {"colour": "grey"}}, "target.colour"),
    ({"impactor": {"q_ratio": 0.3, "diameter": 500.0}}, "impactor.diameter"),
    ({"impactor": {"q_ratio": -0.3}}, "impactor.q_ratio"),
    ({"impactor": {"speed": 0}}, "impactor.speed"),
    ({"impactor": {"angle_deg": 95}}, "impactor.angle_deg"),
    ({"material": {"rho0": -2700}}, "material.rho0"),
    ({"material": {"preset": "granite"}}, "material.preset"),
    ({"material": {"shear; shell ls": 1}}, "material.shear; shell ls"),
    ({"material": {"cg_frac": 1.5}}, "material.cg_frac"),
    ({"material": {"u_iv": 2e7}}, "material.u_cv"),
    ({"numerics": {"theta": 0}}, "numerics.theta"),
    ({"numerics": {"courant": 2}}, "numerics.courant"),
    ({"numerics": {"scheme": "euler"}}, "numerics.scheme"),
    ({"numerics": {"gravity": "yes"}}, "numerics.gravity"),
    ({"numerics": {"gravity_order": 1}}, "numerics.gravity_order"),
    ({"numerics": {"balsara": True, "av_alpha": 0, "av_beta": 0}}, "numerics.balsara"),
    ({"numerics": {"end_time": -1}}, "numerics.end_time"),
    ({"numerics": {"shear_pairs": "intact"}}, "numerics.shear_pairs"),
    ({"numerics": {"damage_h": "flaw"}}, "numerics.damage_h"),
    ({"numerics": {"correction_fallback": "svd"}}, "numerics.correction_fallback"),
    ({"numerics": {"courant_divergence": -0.1}}, "numerics.courant_divergence"),
    ({"numerics": {"evolve_h": "no"}}, "numerics.evolve_h"),
    ({"numerics": {"hooke_rotation": 0}}, "numerics.hooke_rotation"),
    ({"stabilization": {"time": 0}}, "stabilization.time"),
    ({"stabilization": {"cache_dir": "a\nb"}}, "stabilization.cache_dir"),
    ({"output": {"dir": "out dir"}}, "output.dir"),
    ({"output": {"dir": "out;shell"}}, "output.dir"),
    ({"bogus": {}}, "bogus"),
    ({"numerics": {"end_time": 0.01}, "impactor": {"gap": 5.0}}, "numerics.end_time"),
    ({"reaccumulation": {"restitution_n": 1.5}}, "reaccumulation.restitution_n"),
    ({"reaccumulation": {"restitution_t": -0.1}}, "reaccumulation.restitution_t"),
    ({"reaccumulation": {"overlap": "bounce"}}, "reaccumulation.overlap"),
    ({"reaccumulation": {"sublimation_energy": -1.0}}, "reaccumulation.sublimation_energy"),
]


@pytest.mark.parametrize("d,field", BAD)
def test_bad_field_is_named(d, field):
    with pytest.raises(SceneError) as e:
        scene_from_dict(d)
    assert str(e.value).startswith(field + ":"), str(e.value)


def test_default_scene_file_is_valid_and_resolves():
    s = load_scene(os.path.join(REPO, "inputs", "default.toml"))
    rho0 = s.material.rho0
    # P = 3 h about +z
    assert s.omega[2] == pytest.approx(2 * math.pi / (3 * 3600.0), rel=1e-12)
    assert s.target.omega(rho0) < physics.critical_omega(rho0)
    d = s.impactor.resolved_diameter(s.target, rho0)
    q = physics.impact_energy(d, s.target.diameter, s.impactor.speed, rho0)
    assert q / physics.q_star_d(s.target.diameter, rho0) == pytest.approx(0.3, rel=1e-9)


def test_spin_fraction_and_commands():
    s = scene_from_dict({"target": {"spin_fraction": 0.5, "frame": "corotating"},
                         "material": {"yield": 1e9}, "numerics": {"balsara": True, "astress": 0.04}})
    assert s.target.omega(2700.0) == pytest.approx(0.5 * 8.688e-4, rel=1e-3)
    assert commands.material(s) == "pair_coeff * * basalt yield 1000000000.0"
    ps = commands.pair_style(s, fracture=False)
    assert "balsara yes" in ps and "astress 0.04 4" in ps and "fracture no" in ps
    # the method-detail switches, defaults and the OpenSPH choices
    assert ps.endswith("shear_pairs body damage_h initial correction_fallback pinv evolve_h yes hooke_rotation yes")
    assert "divergence" not in commands.integrate(s, target_only_group=True)
    o = scene_from_dict({"numerics": {"shear_pairs": "all", "damage_h": "current", "correction_fallback": "identity",
                                      "courant_divergence": 0.005, "evolve_h": False, "hooke_rotation": False}})
    assert commands.pair_style(o, fracture=True).endswith(
        "shear_pairs all damage_h current correction_fallback identity evolve_h no hooke_rotation no")
    assert commands.integrate(o, target_only_group=True).endswith("divergence 0.005 accel 0.25 hstop 0.95")
    off = scene_from_dict({"numerics": {"accel": 0.0}})
    assert commands.integrate(off, target_only_group=True).endswith("accel off hstop 0.95")
    fr = commands.frame(s)[0]
    assert fr.startswith("fix frame all rotsph/frame omega 0.0 0.0 ")
    # stabilisation in the co-rotating frame damps toward rest
    assert "omega 0.0 0.0 0.0" in commands.stabilize(s)[0]


def test_python_scene_api():
    from pyrotsph.scene import Impactor, Target

    s = Scene(name="py_scene", target=Target(diameter=2e3, particles=500, period_h=None),
              impactor=Impactor(diameter=100.0, q_ratio=None, angle_deg=-30)).validate()
    assert s.omega == (0.0, 0.0, 0.0)
    assert s.impactor.resolved_diameter(s.target, 2700.0) == 100.0


def test_reference_preset_resolves_to_the_method_values_and_explicit_values_win():
    from pyrotsph.scene import PRESETS

    s = scene_from_dict({"numerics": {"preset": "reference", "courant": 0.3},
                         "reaccumulation": {"merge_speed_factor": 2.0}})
    ref = PRESETS["reference"]
    for sec, vals in ref.items():
        for k, v in vals.items():
            got = getattr(getattr(s, sec), k)
            if (sec, k) == ("numerics", "courant"):
                assert got == 0.3  # explicit value wins
            elif (sec, k) == ("reaccumulation", "merge_speed_factor"):
                assert got == 2.0
            else:
                assert got == v, (sec, k)
    # the values the issue names for the reference code
    n = s.numerics
    assert (n.evolve_h, n.hooke_rotation, n.gravity_reuse, n.courant_divergence, n.end_time) == (False, False, 5.0, 0.005, 10.0)
    assert s.impactor.min_particles == 100 and n.preset == "reference"
    # without the preset the defaults stay pyrotsph's own
    d = scene_from_dict({})
    assert d.numerics.evolve_h is True and d.numerics.preset is None


def test_opensph_preset_is_reference_plus_its_warm_start_and_both_bodies_start_with_it():
    """numerics.preset = "opensph" (docs/reference.md): the reference preset's values, plus
    OpenSPH's initial state (1 kJ/kg in both bodies, 10 s of stabilisation at 0.01/s that never
    stops early, the impactor 4 h from contact); the energy reaches both bodies' particles."""
    from pyrotsph.phases.fragment import impactor_particles
    from pyrotsph.phases.stabilize import target_particles
    from pyrotsph.scene import PRESETS

    s = scene_from_dict({"numerics": {"preset": "opensph"}, "target": {"particles": 300}})
    for sec, vals in PRESETS["reference"].items():
        for k, v in vals.items():
            if (sec, k) != ("impactor", "gap"):
                assert getattr(getattr(s, sec), k) == v, (sec, k)
    assert (s.material.initial_energy, s.stabilization.time, s.stabilization.delta, s.stabilization.tolerance,
            s.impactor.gap) == (1e3, 10.0, 0.01, 0.0, 4.0)
    tgt = target_particles(s)
    assert (tgt.e == 1e3).all()
    assert (impactor_particles(s, tgt).e == 1e3).all()
    # the default stays cold, and a cold scene's keys do not see the new field
    d = scene_from_dict({})
    assert d.material.initial_energy == 0.0 and (target_particles(d).e == 0.0).all()
    with pytest.raises(SceneError, match="material.initial_energy"):
        scene_from_dict({"material": {"initial_energy": -1.0}})


def test_unknown_preset_is_a_scene_error_naming_the_field():
    with pytest.raises(SceneError, match="numerics.preset"):
        scene_from_dict({"numerics": {"preset": "fastest"}})
    with pytest.raises(SceneError, match="numerics.preset"):
        scene_from_dict({"numerics": {"preset": 3}})


def test_a_scene_written_from_the_docs_gets_the_default_experiments_numerics():
    """Issue 24, item 6: the library's defaults are inputs/default.toml's numerics (the balanced
    preset, leapfrog, compatible energy), so a scene that names only its bodies runs like the
    default experiment; only the hand-off time is the default scene's own choice."""
    import dataclasses

    from pyrotsph.scene import DEFAULT_NUMERICS, PRESETS, Numerics, Reaccumulation

    default = load_scene(os.path.join(REPO, "inputs", "default.toml"))
    minimal = scene_from_dict({"target": {"diameter": 10e3, "particles": 2000, "period_h": 3.0},
                               "impactor": {"q_ratio": 0.3, "speed": 5000.0, "angle_deg": 45.0}})
    for cls, sec, own in ((Numerics, "numerics", {"preset", "end_time"}), (Reaccumulation, "reaccumulation", set())):
        for f in dataclasses.fields(cls):
            if f.name not in own:
                assert getattr(getattr(minimal, sec), f.name) == getattr(getattr(default, sec), f.name), (sec, f.name)
    n = minimal.numerics
    assert (n.scheme, n.energy, n.courant, n.cd, n.theta, n.gravity_order, n.gravity_reuse) == \
        ("leapfrog", "compatible", 0.25, 0.0, 0.7, 3, 2.0)
    assert Numerics().scheme == "leapfrog" and Scene().numerics.energy == "compatible"  # the Python API too
    assert {**PRESETS["balanced"]["numerics"], "scheme": "leapfrog", "energy": "compatible"} == DEFAULT_NUMERICS
    assert minimal.reaccumulation.dt_factor == PRESETS["balanced"]["reaccumulation"]["dt_factor"]
    # docs/scene.md's table states the same defaults
    text = open(os.path.join(REPO, "docs", "scene.md")).read()
    rows = {m.group(1): m.group(2) for m in re.finditer(r"^\| `numerics\.([^|]+)` \| ([^|]+) \|", text, re.M)}
    seen = 0
    for names, vals in rows.items():
        names = [k.strip(" `") for k in names.split(",")]
        vals = [v.strip(' "') for v in vals.split(",")]
        if len(names) != len(vals):
            continue
        for k, v in zip(names, vals):
            if k in DEFAULT_NUMERICS:
                ref = DEFAULT_NUMERICS[k]
                assert (v == ref) if isinstance(ref, str) else float(v) == ref, (k, v, ref)
                seen += 1
    assert seen == len(DEFAULT_NUMERICS)


def test_the_new_defaults_keep_the_keys_of_existing_scenes_and_the_reference_preset():
    """Keys (caches, finished runs, campaign cases) of scenes that set their numerics are those
    of before the defaults changed (hashes of the old code), and so are those of scenes on the
    lattice of before (hcp, the default until fcc); a scene that leaves a changed default unset
    is another scene and gets another key. The reference preset keeps the method's
    predictor-corrector, standard energy and theta 0.5."""
    import tomllib

    with open(os.path.join(REPO, "inputs", "default.toml"), "rb") as f:
        default = tomllib.load(f)
    assert scene_from_dict(default).key() != "1d7c6524ed3b1754d395"  # now on fcc
    default["target"]["lattice"] = "hcp"
    assert scene_from_dict(default).key() == "1d7c6524ed3b1754d395"
    hcp = {"lattice": "hcp"}
    old = {"scheme": "pc", "energy": "standard", "cd": 0.2, "theta": 0.5, "gravity_reuse": 0.0}
    assert scene_from_dict({"numerics": old, "target": hcp}).key() == "73a2227b91187b82e2c6"  # the old scene_from_dict({})
    assert scene_from_dict({"target": hcp}).key() != "73a2227b91187b82e2c6"  # its numerics changed: so does its key
    assert scene_from_dict({"numerics": old}).key() != "73a2227b91187b82e2c6"  # and its lattice
    ref = scene_from_dict({"numerics": {"preset": "reference"}})  # on hcp, as OpenSPH's packing
    assert ref.key() == "4c1c38e22995093431c3"
    assert (ref.numerics.scheme, ref.numerics.energy, ref.numerics.theta) == ("pc", "standard", 0.5)
    assert ref.target.lattice == "hcp"
    with pytest.raises(SceneError, match='numerics.scheme: .*set energy = "standard"'):
        scene_from_dict({"numerics": {"scheme": "pc"}})
