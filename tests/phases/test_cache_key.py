"""The stabilisation cache key (``stabilize._cache_path``) against what the stabilisation really
uses: every scene field is changed in turn, and the key must change exactly when the
stabilisation's input changes — the LAMMPS commands of its ``SPHRun`` (recorded by a stand-in
LAMMPS, nothing runs), the particles of its data file, and the two settings the Python loop reads
(``stabilization.enabled``, ``stabilization.tolerance``). A field that reaches the stabilisation
but not the key would load a stale target from the cache; one in the key that does not reach it
would redo a stabilisation for nothing.
"""
import dataclasses
import os

import numpy as np

import pytest

import pyrotsph.engine.lmp
from pyrotsph import scene as scene_mod
from pyrotsph.scene import MATERIAL_KEYS, scene_from_dict
from pyrotsph.engine.sph_run import SPHRun
from pyrotsph.phases.stabilize import _cache_path, target_particles

BASE = {"name": "small", "target": {"diameter": 10e3, "particles": 60, "period_h": 3.0},
        "impactor": {"diameter": 1500.0, "speed": 3000.0, "angle_deg": 45.0, "gap": 1.0},
        "stabilization": {"time": 40.0, "delta": 0.05, "cache_dir": "/tmp/pyrotsph_cache_key_test"},
        "numerics": {"end_time": 1.0, "theta": 0.7},
        "output": {"dir": "out_cache_key_test", "snapshots": 2}}

# material constants: a valid value other than basalt's default
MATERIAL_ALT = {"rho0": 2500.0, "till_A": 2.0e10, "till_B": 2.0e10, "till_a": 0.4, "till_b": 1.3,
                "till_alpha": 4.0, "till_beta": 4.0, "till_u0": 4.0e8, "u_iv": 4.0e6, "u_cv": 2.0e7,
                "shear": 2.0e10, "yield": 2.0e9, "u_melt": 3.0e6, "weibull_k": 1e35, "weibull_m": 8.0,
                "cg_frac": 0.3, "cs_floor": 0.4}
# fields whose generic change (see `alternatives`) is not valid or not possible
SPECIAL = {("target", "particles"): [{"particles": 70}],  # fcc holds whole shells: 61 makes the same 55 as 60
           ("target", "period_h"): [{"period_h": 2.5}, {"period_h": None, "spin_fraction": 0.5}],
           ("target", "spin_fraction"): [{"period_h": None, "spin_fraction": 0.5}],
           ("target", "spin_axis"): [{"spin_axis": [0.0, 0.2, 1.0]}],
           ("target", "frame"): [{"frame": "corotating"}],
           ("target", "lattice"): [{"lattice": "hcp"}, {"lattice": "cubic"}],
           ("impactor", "diameter"): [{"diameter": 1200.0}],
           ("impactor", "q_ratio"): [{"diameter": None, "q_ratio": 0.3}],
           ("numerics", "preset"): [{"preset": "reference"}],
           ("numerics", "scheme"): [{"scheme": "pc", "energy": "standard"}],
           ("numerics", "energy"): [{"energy": "standard", "scheme": "pc"}],
           ("numerics", "shear_pairs"): [{"shear_pairs": "all"}],
           ("numerics", "damage_h"): [{"damage_h": "current"}],
           ("numerics", "cd_stress"): [{"cd_stress": "reduced"}],
           ("numerics", "correction_fallback"): [{"correction_fallback": "identity"}],
           ("reaccumulation", "contacts"): [{"contacts": "granular"}],
           ("reaccumulation", "end_time"): [{"end_time": 3600.0}],
           ("reaccumulation", "granular"): [{"granular": {"friction": 0.3}}],
           ("reaccumulation", "quiet_periods"): [{"quiet_periods": 3.0}],
           ("numerics", "gravity_order"): [{"gravity_order": 2}, {"gravity_order": 0}],
           ("numerics", "astress"): [{"astress": 0.1}],
           ("numerics", "gravity_reuse"): [{"gravity_reuse": 0.0}, {"gravity_reuse": 1.0}],
           ("numerics", "av_alpha"): [{"av_alpha": 1.0}, {"av_alpha": 0.0, "av_beta": 0.0}],
           ("reaccumulation", "overlap"): [{"overlap": "merge"}],
           ("reaccumulation", "sublimation_energy"): [{"sublimation_energy": 1e7}],
           ("stabilization", "cache_dir"): [{"cache_dir": "/tmp/pyrotsph_cache_key_test2"}],
           ("output", "dir"): [{"dir": "out_cache_key_test2"}]}
NO_ALTERNATIVE = {("material", "preset")}  # basalt is the only preset


class FakeLammps:
    """Records the commands; SPHRun's constructor only issues commands and creates atoms."""

    def __init__(self, *a, **k):
        self.commands = []
        self.natoms = 0

    def command(self, c):
        self.commands.append(c)

    def create_atoms(self, n, *a, **k):  # the atoms' state is in the data file SPHRun writes
        self.natoms = n
        return n

    def get_natoms(self):
        return self.natoms

    def extract_global(self, name):  # no atoms: SPHRun's exact-mass pass has nothing to set
        return 0

    @property
    def numpy(self):
        return self

    def extract_atom(self, name):
        return np.zeros(0)

    def close(self):
        pass


def stabilisation_input(scene, workdir):
    """Everything the stabilisation of `scene` depends on, as comparable values."""
    p = target_particles(scene)
    run = SPHRun(scene, p, phase="stabilization", workdir=workdir, box_half=scene.target.diameter)
    with open(run.datafile) as f:
        data = f.read()
    s = scene.stabilization
    return tuple(run.lmp.commands), data, s.enabled, s.tolerance


def alternatives(section, name, value):
    """Valid changes {field: value} of one scene field."""
    if (section, name) in SPECIAL:
        return SPECIAL[(section, name)]
    if isinstance(value, bool):
        return [{name: not value}]
    if isinstance(value, int):
        return [{name: value + 1}]
    if isinstance(value, float):
        return [{name: v} for v in (value * 1.1, value * 0.9, 0.5, 1.0) if v != value]
    if isinstance(value, str):
        return [{name: value + "x"}]
    return []


def cases():
    """(label, scene dict) for every field of every section, and every material constant."""
    out = []
    base_scene = scene_from_dict(BASE)
    for section, cls in scene_mod._SECTIONS.items():
        if section == "material":
            for k in sorted(MATERIAL_KEYS):
                d = {**BASE, "material": {k: MATERIAL_ALT[k]}}
                if k == "u_cv":
                    d["material"] = {"u_cv": 2.0e7}
                out.append((f"material.{k}", [d]))
            continue
        obj = getattr(base_scene, section)
        for f in dataclasses.fields(cls):
            if (section, f.name) in NO_ALTERNATIVE:
                continue
            ds = []
            special = (section, f.name) in SPECIAL
            for alt in alternatives(section, f.name, getattr(obj, f.name)):
                d = {**BASE, section: {**BASE.get(section, {}), **alt}}
                try:
                    scene_from_dict(d)
                except scene_mod.SceneError:
                    if special:
                        raise
                    continue
                ds.append(d)
                if not special:  # the first valid generic change
                    break
            out.append((f"{section}.{f.name}", ds))
    out.append(("name", [{**BASE, "name": "other"}]))
    out.append(("impactor (none)", ["no impactor"]))
    return out


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    wd = str(tmp_path_factory.mktemp("stab_inputs"))
    mp = pytest.MonkeyPatch()
    mp.setattr(pyrotsph.engine.lmp, "new_lammps", FakeLammps)
    # SPHRun hands the atoms to the C library's create_atoms; the stand-in only counts them
    mp.setattr(pyrotsph.engine.sph_run, "create_atoms", lambda lmp, ids, *arrays: lmp.create_atoms(len(ids)))
    try:  # undo the stand-in whatever happens: later test files need the real LAMMPS
        base = scene_from_dict(BASE)
        yield wd, base, stabilisation_input(base, wd), os.path.basename(_cache_path(base)), mp
    finally:
        mp.undo()


def test_every_field_is_exercised():
    labels = {label for label, ds in cases() if ds}
    for section, cls in scene_mod._SECTIONS.items():
        if section == "material":
            continue
        for f in dataclasses.fields(cls):
            if (section, f.name) not in NO_ALTERNATIVE:
                assert f"{section}.{f.name}" in labels, f"{section}.{f.name}: no valid change found"


def test_key_changes_exactly_when_the_stabilisation_input_does(reference):
    wd, base, ref_input, ref_key, _ = reference
    wrong = []
    n = 0
    for label, ds in cases():
        for d in ds:
            if d == "no impactor":
                sc = dataclasses.replace(base, impactor=None)
            else:
                sc = scene_from_dict(d)
            reaches = stabilisation_input(sc, wd) != ref_input
            keyed = os.path.basename(_cache_path(sc)) != ref_key
            n += 1
            if reaches != keyed:
                wrong.append(f"{label}: {'reaches the stabilisation' if reaches else 'does not reach it'} "
                             f"but the key {'changes' if keyed else 'does not change'}")
    print(f"{n} changes checked")
    assert not wrong, "\n".join(wrong)


def test_result_keys_leave_out_fields_at_their_defaults(monkeypatch):
    """results.scene_key and campaign.physics_key (which identify finished runs and campaign
    cases) hash only the fields away from their defaults: a field added to a section later, with
    the default that keeps the old behaviour, leaves every existing key unchanged, while the same
    field set away from its default, or any value changed, gives a new key. Where the cache lives
    and the output never enter."""
    from pyrotsph.studies import campaign
    from pyrotsph.phases import end_state as results
    from pyrotsph.scene import Scene

    s = scene_from_dict(BASE)
    k, pk = results.scene_key(s), campaign.physics_key(s)
    assert len(k) == 20 and len(pk) == 64 and pk.startswith(k)
    orig = Scene.to_dict

    def with_field(value):
        def to_dict(self):
            d = orig(self)
            d["numerics"]["future_term"] = value
            d["reaccumulation"]["granular"]["future_knob"] = value
            return d
        return to_dict

    monkeypatch.setitem(scene_mod._DEFAULT_DICTS["numerics"], "future_term", False)
    monkeypatch.setitem(scene_mod._DEFAULT_DICTS["reaccumulation"]["granular"], "future_knob", False)
    monkeypatch.setattr(Scene, "to_dict", with_field(False))
    assert results.scene_key(s) == k and campaign.physics_key(s) == pk
    monkeypatch.setattr(Scene, "to_dict", with_field(True))
    assert results.scene_key(s) != k and campaign.physics_key(s) != pk
    monkeypatch.setattr(Scene, "to_dict", orig)
    other = scene_from_dict({**BASE, "numerics": {**BASE["numerics"], "theta": 0.6}})
    assert results.scene_key(other) != k
    moved = scene_from_dict({**BASE, "output": {"dir": "elsewhere", "snapshots": 5},
                             "stabilization": {**BASE["stabilization"], "cache_dir": "/tmp/other"}})
    assert results.scene_key(moved) == k
    explicit = scene_from_dict({**BASE, "numerics": {**BASE["numerics"], "courant": s.numerics.courant}})
    assert results.scene_key(explicit) == k
