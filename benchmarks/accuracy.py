"""Driver of the accuracy-cost harness (pyrotsph.studies.accuracy, issue 10) on the two scenes of
docs/accuracy.md, at the reduced resolution today's budget allows:

    .venv/bin/python benchmarks/accuracy.py default  [--jobs 2 --wrap "nice -n 5"] [--knobs ...]
    .venv/bin/python benchmarks/accuracy.py default --shard 0/2 &   # or: two processes,
    .venv/bin/python benchmarks/accuracy.py default --shard 1/2 &   # one core each
    .venv/bin/python benchmarks/accuracy.py target100km [...]
    .venv/bin/python benchmarks/accuracy.py default --report      # table + figures only

* ``default``: inputs/default.toml (D = 10 km, P = 3 h, Q/Q*_D = 0.3, 5 km/s, 45 deg) with the
  reference at 6000 target particles (the scene has 20000) and the N-body phase cut to 1 day
  (the scene's is 5 days);
* ``target100km``: the same impact (Q/Q*_D = 0.3, 5 km/s, 45 deg, P = 3 h) into a D = 100 km
  target, 3000 particles, hand-off at 60 s, stabilisation 300 s, N-body 1 day; a subset of knobs.

Cases run one rank each (``--jobs`` of them at once, each through ``--wrap``, a command prefix
such as ``nice -n 5`` or a scheduler's launcher); the table (accuracy.json, accuracy.h5) and the PNG figures go to
benchmarks/results/accuracy_<scene>/ and the runs to out/accuracy/<scene>/.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import sys

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

SCENES = {
    "default": {"file": os.path.join(REPO, "inputs", "default.toml"), "particles": 4000,
                "set": ["reaccumulation.end_time=86400"], "knobs": None},
    "target100km": {"scene": {
        "name": "target100km",
        "target": {"diameter": 100e3, "particles": 4000, "period_h": 3.0},
        "impactor": {"q_ratio": 0.3, "speed": 5000.0, "angle_deg": 45.0},
        "stabilization": {"time": 300.0, "delta": 0.005},
        "numerics": {"end_time": 60.0, "theta": 0.7, "gravity_reuse": 0.5, "energy": "compatible",
                     "scheme": "leapfrog"},
        "reaccumulation": {"end_time": 86400.0, "merge_speed_factor": 4.0}},
        "particles": 3000, "set": [],
        "knobs": ["scene", "N", "courant", "cd", "reuse", "gravity", "hooke_rotation", "handoff", "auto", "seed"]},
}


def _toml(d):
    from pyrotsph.studies.campaign import _toml_value

    lines = [f"name = {_toml_value(d['name'])}"]
    for sec, tab in d.items():
        if isinstance(tab, dict):
            lines.append(f"[{sec}]")
            lines += [f"{k} = {_toml_value(v)}" for k, v in tab.items()]
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("scene", choices=list(SCENES))
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--wrap")
    ap.add_argument("--knobs")
    ap.add_argument("--report", action="store_true")
    ap.add_argument("--shard", help="I/N: this process runs the cases with index %% N == I")
    ap.add_argument("--no-pairs", action="store_true")
    ap.add_argument("--labels")
    ap.add_argument("--still-reference-only", action="store_true")
    args = ap.parse_args(argv)
    from pyrotsph.studies.accuracy import main as accuracy_main

    cfg = SCENES[args.scene]
    out = os.path.join(REPO, "out", "accuracy", args.scene)
    os.makedirs(out, exist_ok=True)
    path = cfg.get("file")
    if path is None:
        path = os.path.join(out, "scene_base.toml")
        with open(path, "w") as f:
            f.write(_toml(cfg["scene"]))
    argv = [path, "--out", out, "--particles", str(cfg["particles"]), "--jobs", str(args.jobs)]
    for s in cfg["set"]:
        argv += ["--set", s]
    knobs = args.knobs or (",".join(cfg["knobs"]) if cfg["knobs"] else None)
    if knobs:
        argv += ["--knobs", knobs]
    if args.wrap:
        argv += ["--wrap", args.wrap]
    if args.report:
        argv.append("--report")
    if args.shard:
        argv += ["--shard", args.shard]
    if args.no_pairs:
        argv.append("--no-pairs")
    if args.labels:
        argv += ["--labels", args.labels]
    if args.still_reference_only:
        argv.append("--still-reference-only")
    rc = accuracy_main(argv)
    res = os.path.join(REPO, "benchmarks", "results", f"accuracy_{args.scene}")
    os.makedirs(res, exist_ok=True)
    for name in os.listdir(out):
        if name.endswith((".png", ".json", ".md")) and name.startswith(("accuracy", "convergence")):
            shutil.copy(os.path.join(out, name), os.path.join(res, name))
    with open(os.path.join(res, "accuracy.json")) as f:
        t = json.load(f)
    print(f"[accuracy] {len(t['rows'])} rows; CPU {t['budget']['cpu_s']:.0f} s; results in {res}")
    return rc


if __name__ == "__main__":
    sys.exit(main())
