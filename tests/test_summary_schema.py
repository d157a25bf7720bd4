"""summary.json in one convention (issue 24, item 10): SI units, all in the top-level "units"
(no unit in a key's name, no nested units blocks), integer counters, the N-body phase's settings
apart from its counters, one definition of a period (2 pi / |spin|: largest.period ==
spin_change.period_final) and a schema version; pyrotsph.load and the campaign and accuracy
readers read it. The schema: docs/output.md."""
import fnmatch
import json
import math
import re

import numpy as np
import pytest

import pyrotsph
from pyrotsph import experiment, family
from pyrotsph.cli import main
from pyrotsph.studies.campaign.reading import summary_fields
from tiny import tiny_scene


def leaves(d, path=""):
    for k, v in d.items():
        if isinstance(v, dict):
            yield from leaves(v, f"{path}{k}.")
        else:
            yield f"{path}{k}", v


@pytest.fixture(scope="module")
def summary(tmp_path_factory):
    d = tmp_path_factory.mktemp("schema")
    assert main(["run", str(tiny_scene(d)), "--no-progress"]) == 0
    return d / "out", json.loads((d / "out" / "summary.json").read_text())


def test_units_in_one_place_and_every_number_has_one(summary):
    out, s = summary
    assert s["schema"] == experiment.SUMMARY_SCHEMA == 2
    units = s["units"]
    body = {k: v for k, v in s.items() if k not in ("schema", "scene", "auto", "units", "undefined")}
    numbers = 0
    for key, v in leaves(body):
        assert ".units." not in f".{key}" and not key.endswith("units"), key  # no nested units block
        assert not re.search(r"_(s|kg|m|J|rad_s|h)$", key.split(".")[-1]), key  # no unit in a name
        if isinstance(v, (int, float)) and not isinstance(v, bool) or (isinstance(v, list) and v and
                                                                       isinstance(v[0], (int, float))):
            numbers += 1
            assert any(fnmatch.fnmatchcase(key, p) for p in units), f"{key} has no unit"
    assert numbers > 60
    for k in ("largest.mass", "largest.period", "handoff.time", "reaccumulation.t_end", "wall_time.total",
              "momentum_transfer.l_target", "sfd.fit.d_min", "spin_change.omega_final"):
        assert units[k] in ("kg", "s", "kg m^2/s", "m", "rad/s"), k
    assert units["largest.mass"] == "kg" and units["handoff.vaporised_removed_mass"] == "kg"


def test_counters_are_integers_and_settings_are_apart(summary):
    _, s = summary
    re_ = s["reaccumulation"]
    assert set(re_["counters"]) >= {"merges", "bounces", "passes", "stops"}
    assert all(type(v) is int for v in re_["counters"].values()) and type(re_["steps"]) is int
    assert type(s["n_fragments"]) is int and type(s["handoff"]["spheres"]) is int
    assert set(re_["quantities"]) == {"absorbed_mass", "max_radius", "reach"} and re_["settings"] == {}
    assert isinstance(s["stabilization_cached"], bool) and "stabilization_cached" not in s["wall_time"]
    # granular contacts: the contact design is a setting, not a counter
    g = experiment._split_counters({"contacts": 12.0, "merges": 3.0, "youngs_modulus": 1e7, "design_speed": 2.0,
                                    "contact_time": 10.0, "dt_contact": 0.3, "overlap_design": 0.01,
                                    "rolling_stiffness": 5.0, "max_overlap": 0.02, "energy_initial": -1e12,
                                    "viscoelastic": 0.0})
    assert g["counters"] == {"contacts": 12, "merges": 3} and type(g["counters"]["contacts"]) is int
    assert set(g["settings"]) == {"youngs_modulus", "design_speed", "contact_time", "dt_contact",
                                  "overlap_design", "rolling_stiffness", "viscoelastic"}
    assert set(g["quantities"]) == {"max_overlap", "energy_initial"}


def test_one_period_two_pi_over_the_length_of_the_spin():
    """A largest remnant spinning about a tilted axis: its period is 2 pi / |omega| in both places
    (spin_change.period_final was 2 pi / |omega_z|)."""
    w = np.array([[3e-4, 0.0, 4e-4], [0.0, 0.0, 0.0]])
    f = family.fragments(np.array([10.0, 1.0]) * 1e12, np.array([[0.0, 0, 0], [1e5, 0, 0]]), np.zeros((2, 3)),
                         radius=np.array([1e3, 400.0]), omega=w)
    d = family.summarize(f, target_omega=5e-4).to_dict()
    assert d["largest"]["period"] == pytest.approx(2 * math.pi / 5e-4, rel=1e-12)
    assert d["spin_change"]["period_final"] == d["largest"]["period"]
    assert d["spin_change"]["omega_final"] == pytest.approx(4e-4, rel=1e-12)  # the component along the axis


def test_the_readers_read_it(summary):
    out, s = summary
    r = pyrotsph.load(out)
    assert r.summary.largest.mass_fraction == s["largest"]["mass_fraction"]
    assert r.summary.handoff.time == pytest.approx(0.6) and r.sfd_fit.n_sizes == s["sfd"]["fit"]["n_sizes"]
    f = summary_fields(s)
    assert f["wall_time_s"] == s["wall_time"]["total"] > 0 and f["n_fragments"] == s["n_fragments"]
    from types import SimpleNamespace

    from pyrotsph.studies.accuracy.reading import measure

    row = measure(SimpleNamespace(summary_file=str(out / "summary.json"), dir=str(out), scene=r.scene))
    assert row["wall_nbody_s"] == s["wall_time"]["reaccumulation"] and row["nbody_steps"] == s["reaccumulation"]["steps"]
