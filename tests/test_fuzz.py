"""Fuzzing (issue 9 item 4), with hypothesis:

* random scene dictionaries (wrong types, out of range, unknown keys, odd strings, huge and
  tiny numbers, NaN/inf) -> a valid scene or a SceneError naming the field, nothing else;
* random argument lists for each LAMMPS style of ours, run in subprocesses (tests/scripts/fuzz_lammps.py)
  with a timeout -> accepted (and `run 0` survives) or a LAMMPS error, never a segfault or a hang;
* random bytes and truncated files as data files, checkpoints and caches -> clear errors.

The suite runs a few cases of each (PYROTSPH_FUZZ=1 or benchmarks/fuzz.py: the full counts,
1000 scenes and 300 argument lists per style).
"""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as hs

from pyrotsph.scene import _SECTIONS, SceneError, scene_from_dict
from conftest import REPO

HERE = os.path.join(REPO, "tests", "scripts")  # the helper scripts run under mpirun
FULL = os.environ.get("PYROTSPH_FUZZ") == "1"
N_SCENES = 1000 if FULL else 150
N_ARGS = 300 if FULL else 25

# ---------------------------------------------------------------------------------------------
ODD_STRINGS = ["", " ", "basalt", "corotating", "inertial", "pc", "leapfrog", "pass", "merge",
               "a b", "x\ny", "${x}", "$(1/0)", "#", "shell rm -rf /", "é", "\x00", "1e3", "nan",
               "~/x", "../../etc", "a" * 300, "true"]
NUMBERS = hs.one_of(hs.integers(-10**20, 10**20), hs.floats(allow_nan=True, allow_infinity=True),
                    hs.sampled_from([0, 1, -1, 0.5, 1e-320, 5e-324, 1e308, -1e308, 2**63, 2**31 - 1,
                                     1e6, 100.0, 3.0, 0.25, 50, 400]))
VALUES = hs.one_of(NUMBERS, hs.booleans(), hs.none(), hs.sampled_from(ODD_STRINGS),
                   hs.text(max_size=12), hs.lists(NUMBERS, max_size=4),
                   hs.dictionaries(hs.text(max_size=5), NUMBERS, max_size=2))
FIELDS = {s: [f.name for f in __import__("dataclasses").fields(c)] for s, c in _SECTIONS.items()}
FIELDS["material"] = ["preset", "rho0", "shear", "yield", "u_iv", "u_cv", "weibull_m", "cg_frac", "colour"]


@hs.composite
def scene_dicts(draw):
    d = {}
    if draw(hs.booleans()):
        d["name"] = draw(hs.one_of(hs.sampled_from(ODD_STRINGS), VALUES))
    for sec in draw(hs.lists(hs.sampled_from(list(FIELDS) + ["bogus"]), max_size=5, unique=True)):
        if draw(hs.integers(0, 9)) == 0:
            d[sec] = draw(VALUES)  # not a table
            continue
        keys = draw(hs.lists(hs.sampled_from(FIELDS.get(sec, []) + ["unknown_key"]), max_size=4, unique=True))
        d[sec] = {k: draw(VALUES) for k in keys}
    return d


def _names_a_field(msg: str, d: dict) -> bool:
    """The message starts with the dotted name of a field of the dict (or of the scene)."""
    head = msg.split(":", 1)[0]
    sec, _, key = head.partition(".")
    if head in ("scene", "name") or (sec in d and not key):
        return True
    return sec in _SECTIONS and (key.split("[")[0] in FIELDS[sec] or key in (d.get(sec) or {}))


def check_scene(d):
    try:
        scene_from_dict(d)
    except SceneError as e:
        msg = str(e)
        assert ":" in msg and _names_a_field(msg, d), msg
        return "SceneError: " + msg.split(":", 1)[1].split(",")[0].strip()[:40]
    return "valid"


def test_random_scene_dicts_are_valid_or_a_scene_error():
    kinds = {}

    @settings(max_examples=N_SCENES, deadline=None, database=None,
              suppress_health_check=list(HealthCheck))
    @given(scene_dicts())
    def one(d):
        k = check_scene(d)
        kinds[k] = kinds.get(k, 0) + 1

    one()
    n = sum(kinds.values())
    print(f"\n{n} scene dicts: " + ", ".join(f"{v} {k}" for k, v in sorted(kinds.items(), key=lambda x: -x[1])[:12]))
    assert n >= N_SCENES * 0.9


@pytest.mark.parametrize("d", [
    {"target": {"diameter": 1e308, "particles": 400}},
    {"target": {"diameter": 5e-324}},
    {"target": {"particles": 2**63}},
    {"impactor": {"q_ratio": None, "diameter": 1e300}},
    {"numerics": {"seed": float("nan")}},
    {"numerics": {"gravity_order": 3.0000001}},
    {"numerics": {"gravity_order": "3"}},
    {"material": {"rho0": 1e-320}},
    {"material": {"preset": ["basalt"]}},
    {"stabilization": {"cache_dir": 3}},
    {"reaccumulation": {"sublimation_energy": float("inf")}},
    {"target": {"spin_axis": [1e308, 1e308, 1e308]}},
    {"target": {"spin_axis": [1e-200, 0, 0]}},
    {"target": {"period_h": 1e-300}},
    {"output": {"checkpoint_every": float("nan")}},
    {"name": "x" * 65},
])
def test_edge_scenes(d):
    check_scene(d)


# ---------------------------------------------------------------------------------------------
TOKENS_NUM = ["0", "1", "-1", "0.5", "2", "3", "1e308", "-1e308", "1e-320", "nan", "inf", "-inf",
              "9223372036854775808", "2147483648", "-2147483649", "1.5e", "0x10", "1,5", "10000000"]
TOKENS_WORD = ["yes", "no", "on", "off", "all", "target", "impactor", "none", "basalt", "idealgas",
               "linear", "tillotson", "vonmises", "elastic", "weibull", "pc", "leapfrog", "sph",
               "sphere", "tree", "direct", "pass", "merge", "repel", "exact", "compatible", "NULL",
               "${undefined}", "$(1/0)", "v_x", "c_x", "'quoted word'", "x" * 200, "&", "*"]
STYLES = {  # (command prefix, keywords of the style, base set-up)
    "pair rotsph/solid": ("pair_style rotsph/solid", ["av", "balsara", "astress", "correction", "strength",
                                                      "fracture", "energy", "hgrow", "hmax"], "sph"),
    "pair_coeff": ("pair_coeff * *", ["basalt", "idealgas", "linear", "rho0", "shear", "yield", "eos", "rheology",
                                      "fracture", "weibull_m", "weibull_k", "u_iv", "u_cv", "u_melt", "gamma",
                                      "cg_frac", "cs_floor", "till_A", "till_B"], "sph"),
    "fix rotsph/integrate": ("fix fz all rotsph/integrate", ["scheme", "courant", "cd", "caccel", "cd_group",
                                                              "scale", "rho", "e", "S", "D", "dtmin", "dtmax", "hstop"], "sph_noint"),
    "fix rotsph/flaws": ("fix fz target rotsph/flaws", ["seed", "volume"], "sph_frac"),
    "fix rotsph/gravity": ("fix fz all rotsph/gravity", ["theta", "order", "soften", "G", "every", "reuse",
                                                         "method", "leaf"], "sph"),
    "fix rotsph/stabilize": ("fix fz target rotsph/stabilize", ["omega", "delta", "time", "start"], "sph"),
    "fix rotsph/frame": ("fix fz all rotsph/frame", ["omega", "origin"], "sph"),
    "fix rotsph/merge": ("fix fz all rotsph/merge", ["G", "fv", "fw", "normal", "tangential", "overlap",
                                                     "dead", "rounds", "outgrow"], "nbody"),
    "pair rotsph/spheres": ("pair_style rotsph/spheres", ["growth"], "nbody_nopair"),
    "compute rotsph/gravpe": ("compute cz all rotsph/gravpe", ["theta", "order", "soften", "G", "method", "leaf"], "sph"),
}


def base_commands(kind, datafile):
    from pyrotsph.engine import commands

    setup = commands.setup(datafile, skin=5.0, flaws=False)
    sph = setup + ["pair_style rotsph/solid fracture yes", "pair_coeff * * basalt"]
    integ = ["fix integrate all rotsph/integrate", "timestep 1e-6"]
    nb = commands.setup(datafile, skin=5.0, boundary="s s s") + ["group nb_dead empty", "fix nb_int all nve/sphere"]
    return {"sph": sph + integ, "sph_noint": sph, "sph_frac": sph + integ,
            "nbody": nb + ["pair_style rotsph/spheres", "pair_coeff * *"], "nbody_nopair": nb}[kind]


@hs.composite
def arg_lists(draw, keywords):
    """Mostly keyword + value clauses (so that many reach the set-up and `run 0`), with odd tokens."""
    num = hs.one_of(hs.sampled_from(TOKENS_NUM), hs.floats(allow_nan=False, allow_infinity=False).map(repr),
                    hs.floats(-10, 10).map(repr), hs.integers(-10**12, 10**12).map(str))
    tok = hs.one_of(num, num, hs.sampled_from(TOKENS_WORD), hs.sampled_from(keywords))
    out = []
    for _ in range(draw(hs.integers(0, 4))):
        out.append(draw(hs.sampled_from(keywords)))
        out += draw(hs.lists(tok, min_size=0, max_size=3))
    return out


def collect(strategy, n):
    out = []

    @settings(max_examples=n, deadline=None, database=None, suppress_health_check=list(HealthCheck))
    @given(strategy)
    def one(x):
        out.append(x)

    one()
    return out


def run_cases(base, cases, tmp, per_case=2.0):
    """Run cases in worker processes; returns ({index: result}, [crashed or hung indices]).
    A worker that dies or hangs loses the cases from the first one without output: that case
    is recorded and the rest rerun in a new worker."""
    results, bad, todo = {}, [], list(range(len(cases)))
    while todo:
        job = {"base": base, "cases": [cases[i] for i in todo], "tmp": str(tmp)}
        try:
            r = subprocess.run([sys.executable, os.path.join(HERE, "fuzz_lammps.py")], input=json.dumps(job),
                               capture_output=True, text=True, timeout=30 + per_case * len(todo))
            out, died = r.stdout, r.returncode != 0
        except subprocess.TimeoutExpired as e:
            out, died = (e.stdout or b"").decode() if isinstance(e.stdout, bytes) else (e.stdout or ""), True
        done = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
        for d in done:
            results[todo[d["i"]]] = d
        if not died and len(done) == len(todo):
            break
        k = len(done)
        if k >= len(todo):
            break
        bad.append(todo[k])
        todo = todo[k + 1:]
    return results, bad


@pytest.mark.parametrize("style", list(STYLES))
def test_random_arguments_of_our_styles(style, tmp_path):
    from pyrotsph.particles import sphere, write_data  # noqa: F401 (the worker writes the data)

    prefix, keywords, kind = STYLES[style]
    base = base_commands(kind, str(tmp_path / "fuzz.data"))
    args = collect(arg_lists(keywords), N_ARGS)
    cases = [[f"{prefix} {' '.join(a)}".strip()] for a in args]
    results, bad = run_cases(base, cases, tmp_path)
    kinds = {}
    unclear = []
    for i, r in results.items():
        if "ok" in r:
            kinds["accepted"] = kinds.get("accepted", 0) + 1
            continue
        msg = r["error"]
        kinds_key = msg.split(":")[1].strip()[:30] if ":" in msg else msg[:30]
        kinds[kinds_key] = kinds.get(kinds_key, 0) + 1
        if not msg.startswith("ERROR"):
            unclear.append((cases[i], msg))
    print(f"\n{style}: {len(cases)} cases, {len(bad)} crashes/hangs; "
          + ", ".join(f"{v} {k!r}" for k, v in sorted(kinds.items(), key=lambda x: -x[1])[:10]))
    assert not bad, [cases[i] for i in bad]
    assert not unclear, unclear[:5]
    assert len(results) == len(cases)


# ---------------------------------------------------------------------------------------------
def _junk(kind, rng, good: bytes):
    if kind == "random":
        return bytes(rng.integers(0, 256, int(rng.integers(0, 5000)), dtype=np.uint8))
    if kind == "truncated":
        return good[: int(rng.integers(0, len(good)))]
    b = bytearray(good)  # flipped bytes
    for i in rng.integers(0, len(b), 20):
        b[i] ^= 0xFF
    return bytes(b)


@pytest.mark.parametrize("kind", ["random", "truncated", "flipped"])
def test_bad_checkpoints_and_caches_are_refused_cleanly(tmp_path, kind, capsys):
    """load_checkpoint and the cache reader on damaged files: None and the file moved aside
    (with a message naming it), or -- for flips that missed the data (the state is checksummed)
    -- the saved state itself; never an exception."""
    from pyrotsph.engine.checkpoint import load_checkpoint, read_collectively, save_checkpoint
    from pyrotsph.phases.stabilize import _read_cache

    rng = np.random.default_rng({"random": 1, "truncated": 2, "flipped": 3}[kind])
    st = {"id": np.arange(1, 51), "type": np.ones(50, int), "x": rng.normal(size=(50, 3)), "v": np.zeros((50, 3)),
          "mass": np.ones(50), "h": np.ones(50), "rho": np.ones(50), "e": np.zeros(50), "S": np.zeros((50, 6)),
          "D": np.zeros(50), "p": np.zeros(50)}
    good = tmp_path / "good.h5"
    save_checkpoint(str(good), "k", st, time=1.0, step=5, snap_next=1)
    gb = good.read_bytes()
    n = 30 if FULL else 8
    refused = 0
    for j in range(n):
        path = str(tmp_path / f"ck{j}.h5")
        with open(path, "wb") as f:
            f.write(_junk(kind, rng, gb))
        ck = load_checkpoint(path, "k")
        if ck is None:
            assert f"{path} is unreadable" in capsys.readouterr().out and os.path.exists(path + ".bad")
            refused += 1
        else:  # the flips missed the data (checksummed): the state is the saved one
            for k in st:
                assert np.array_equal(ck.state[k], st[k]), k
        with open(path, "wb") as f:
            f.write(_junk(kind, rng, gb))
        got = read_collectively(path, _read_cache)  # the same layout as a cache
        assert (got is None and os.path.exists(path + ".bad")) or len(got[0]["x"]) == len(got[0]["id"])
    print(f"\n{kind}: {refused}/{n} checkpoints refused")
    assert kind == "flipped" or refused == n


@pytest.mark.parametrize("kind", ["random", "truncated", "flipped"])
def test_bad_data_files_give_a_lammps_error(tmp_path, kind):
    from pyrotsph.engine import commands
    from pyrotsph.particles import sphere, write_data

    rng = np.random.default_rng(7)
    good = tmp_path / "good.data"
    write_data(str(good), sphere(100.0, 60, 2700.0), [-300] * 3, [300] * 3, ntypes=2)
    gb = good.read_bytes()
    cases = []
    for j in range(20 if FULL else 6):
        path = tmp_path / f"d{j}.data"
        path.write_bytes(_junk(kind, rng, gb))
        cmds = commands.setup(str(path), skin=5.0)
        cases.append([c for c in cmds if not c.startswith(("units", "atom_style", "atom_modify", "newton",
                                                             "boundary", "comm_modify"))]
                     + ["pair_style rotsph/solid", "pair_coeff * * basalt", "fix integrate all rotsph/integrate"])
    base = ["units si", "atom_style sphere", "atom_modify map array sort 0 0.0", "newton off", "boundary m m m",
            "comm_modify vel yes"]
    results, bad = run_cases(base, cases, tmp_path, per_case=5.0)
    assert not bad, bad
    errs = [r["error"] for r in results.values() if "error" in r]
    print(f"\n{kind}: {len(errs)}/{len(cases)} refused: {sorted(set(e[:60] for e in errs))[:4]}")
    assert all(e.startswith("ERROR") for e in errs)
