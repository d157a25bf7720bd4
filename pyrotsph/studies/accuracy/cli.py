"""The accuracy-cost harness (issue 10): run time against error on a real impact.

    pyrotsph accuracy SCENE [--particles N] [--knobs N,courant,gravity,...] [--pairs]
                            [--budget SECONDS] [--jobs J] [--wrap CMD] [--out DIR] [--set k=v ...]
    pyrotsph accuracy SCENE --report       only (re)write the table and the figures

A reference run (the scene at ``--particles`` with the strictest numerics of :data:`STRICT`) and
variants that change one knob of :data:`KNOBS` at a time (and the interacting :data:`PAIRS`).
Every run is a case of :mod:`pyrotsph.studies.campaign` (its own folder ``<out>/cases/<id>``, the ID a
readable label plus the hash of the resolved scene; a finished case is skipped, an interrupted
one resumes), run as ``[wrap] mpirun -np 1 python -m pyrotsph.cli run`` with its CPU time and
peak memory taken from the kernel (``os.wait4``). The reference and the resolution series also
get a still twin (a non-rotating target), for mu_ej.

For each run the table (accuracy.json, accuracy.h5; keys in :data:`COLUMNS` and docs/accuracy.md)
holds the observables, their errors against the reference (:data:`ERRORS`) and the cost; the
figures (accuracy_<observable>.png: wall time against error with the Pareto front, each point
labelled with its knob; convergence.png: M_LR/M_tot and the ejected mass against N with the
observed order and the Richardson estimate) go next to it.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys

try:  # Python >= 3.11
    import tomllib
except ImportError:  # pragma: no cover
    import tomli as tomllib

from .. import campaign as cp
from ...scene import SceneError, scene_from_dict
from .figures import write_figures
from .knobs import KNOBS, _set
from .planning import plan
from .reading import _f, _json, write_table
from .running import run


def _value(s):
    try:
        return json.loads(s)
    except json.JSONDecodeError:
        return s


def load_base(path, sets=()):
    with open(path, "rb") as f:
        try:
            d = tomllib.load(f)
        except tomllib.TOMLDecodeError as e:
            raise SceneError(f"{path}: not valid TOML: {e}") from None
    for s in sets:
        if "=" not in s or "." not in s.split("=", 1)[0]:
            raise SceneError(f"--set: expected section.key=value, got {s!r}")
        k, v = s.split("=", 1)
        _set(d, k.strip(), _value(v.strip()))
    scene_from_dict(json.loads(json.dumps(d)))  # validate early: errors name the field
    return d


def parser():
    ap = argparse.ArgumentParser(prog="pyrotsph accuracy", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("scene", help="scene TOML file")
    ap.add_argument("--out", help="folder of the harness (default out/accuracy/<scene name>)")
    ap.add_argument("--particles", type=int, help="target particles of the reference (default: the scene's)")
    ap.add_argument("--knobs", help=f"comma-separated knobs (default all: {','.join(KNOBS)})")
    ap.add_argument("--no-pairs", action="store_true", help="no interacting pairs")
    ap.add_argument("--labels", help="only the variants with these labels (comma-separated, in this order)")
    ap.add_argument("--no-still", action="store_true", help="no still twins (no mu_ej)")
    ap.add_argument("--still-reference-only", action="store_true", help="a still twin for the reference only")
    ap.add_argument("--budget", type=float, metavar="SECONDS",
                    help="CPU seconds for the whole harness; with the reference measured, drop what does not fit")
    ap.add_argument("--jobs", type=int, default=1, help="cases at once (1 rank each)")
    ap.add_argument("--wrap", help="a command prefix of every case, e.g. a CPU-slot wrapper")
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="override a scene field of the reference (repeatable)")
    ap.add_argument("--shard", metavar="I/N", help="run only the cases with index %% N == I (N processes share a harness)")
    ap.add_argument("--report", action="store_true", help="only write the table and the figures")
    ap.add_argument("--list", action="store_true", help="print the cases, run nothing")
    return ap


def main(argv=None) -> int:
    args = parser().parse_args(argv)
    try:
        if not os.path.isfile(args.scene):
            raise SceneError(f"{args.scene}: no such scene file")
        base = load_base(args.scene, args.set)
        out = args.out or os.path.join("out", "accuracy", str(base.get("name", "scene")))
        knobs = [k.strip() for k in args.knobs.split(",")] if args.knobs else None
        kw = dict(out=out, particles=args.particles, knobs=knobs, pairs=not args.no_pairs,
                  labels=[x.strip() for x in args.labels.split(",")] if args.labels else None, still=False if args.no_still else "reference" if args.still_reference_only else True)
        p = plan(base, **kw)
        if args.budget is not None and not args.report:
            ref = p.campaign.cases[0]
            if cp.case_state(ref) != "done":  # measure the reference first, then fit the rest
                run(dataclasses.replace(p, campaign=dataclasses.replace(p.campaign, cases=[ref])),
                    wrap=args.wrap)
            cost = _json(os.path.join(ref.dir, "cost.json")) or {}
            per_run = _f(cost.get("cpu_s"))
            if math.isfinite(per_run) and per_run > 0:
                p = plan(base, **kw, budget=args.budget, seconds_per_run=per_run)
                print(f"[accuracy] budget {args.budget:g} CPU s at ~{per_run:.0f} s per run: "
                      f"{len(p.campaign.cases)} cases")
        if args.list:
            cp.list_cases(p.campaign)
            return 0
        shard = None
        if args.shard:
            try:
                i, n = (int(x) for x in args.shard.split("/"))
                assert 0 <= i < n
            except (ValueError, AssertionError):
                raise SceneError(f"--shard: expected I/N with 0 <= I < N, got {args.shard!r}") from None
            shard = (i, n)
        counts = {} if args.report else run(p, jobs=args.jobs, wrap=args.wrap, shard=shard)
        t = write_table(p)
        for path in write_figures(p, t):
            print(f"[accuracy] {path}")
        print(f"[accuracy] table: {p.json_file} ({', '.join(f'{v} {k}' for k, v in sorted(counts.items())) or 'report'})")
        return 1 if counts.get("failed") else 0
    except (SceneError, OSError) as e:
        print(f"pyrotsph: {e}", file=sys.stderr)
        return 2
