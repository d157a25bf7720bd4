"""The plan: the reference and its variants as campaign cases (:func:`plan`)."""
from __future__ import annotations

import dataclasses
import json
import os

from .. import campaign as cp
from ...scene import SceneError
from .knobs import DEFAULT_KNOBS, FILENAME, KNOBS, PAIRS, STRICT, _auto_overrides, _get, _set


@dataclasses.dataclass
class Plan:
    campaign: cp.Campaign
    reference: str  # case ID
    rows: list  # [{"id", "label", "knob", "role", "overrides"}] in run order
    out: str

    @property
    def json_file(self):
        return os.path.join(self.out, FILENAME)


def _resolved(d, where):
    try:
        return cp._resolve(d, where)
    except SceneError as e:
        raise SceneError(f"{where}: {e}") from None

def plan(base: dict, *, out: str, particles=None, knobs=None, pairs=True, still=True, budget=None,
         seconds_per_run=None, labels=None) -> Plan:
    """The cases of a harness on scene dict ``base``: the reference (``base`` at ``particles``
    with :data:`STRICT`), one variant per entry of each knob in ``knobs`` (default all), the
    :data:`PAIRS` among them, and still twins of the reference and the N variants. ``budget``
    [s of one core] with ``seconds_per_run`` drops the variants (pairs first, then the knobs from
    the end of the list) that would not fit."""
    knobs = DEFAULT_KNOBS if knobs is None else list(knobs)
    for k in knobs:
        if k not in KNOBS and k != "scene":
            raise SceneError(f"--knobs: unknown knob {k!r} (known: scene, {', '.join(KNOBS)})")
    ref = _reference(base, out, particles)
    entries = _entries(base, ref, knobs, pairs, labels)
    cases, rows, by_key = [], [], {}
    case_dir = os.path.join(os.path.abspath(out), "cases")

    def add(d, label, knob, role, overrides):
        sc = _resolved(d, f"variant {label!r}")
        key = cp.physics_key(sc)
        if key in by_key:  # the same physics as another entry (e.g. a knob at the reference value)
            return by_key[key]
        cid = f"{cp._fmt(label)}-{key[:8]}"
        sc.name = cid[:64]
        sc.output.dir = os.path.join(case_dir, cid)
        c = cp.Case(index=len(cases), id=cid, name=label, scene=sc.validate(), values=dict(overrides),
                    role=role, twin=None, dir=sc.output.dir)
        cases.append(c)
        by_key[key] = c
        rows.append({"id": cid, "label": label, "knob": knob, "role": role, "overrides": dict(overrides)})
        return c

    for knob, label, o in entries:
        d = json.loads(json.dumps(ref))
        for k, v in o.items():
            _set(d, k, v)
        c = add(d, label, knob, "reference" if knob == "reference" else "variant", o)
        if still and knob in (("reference",) if still == "reference" else ("reference", "N")) and c.role != "still-twin":
            sd = cp._loadable(c.scene)
            cp._set(sd, "target.period_h", cp.STILL)
            t = add(sd, f"{label} still", knob, "still-twin", {**o, "target.period_h": 0.0})
            c.twin = t.id
            t.twin = t.id
    if budget is not None and seconds_per_run:  # keep what fits, in plan order (twins after theirs)
        cases = cases[:max(1, int(budget // seconds_per_run))]
        kept = {c.id for c in cases}
        rows = [r for r in rows if r["id"] in kept]
        for c in cases:
            c.twin = c.twin if c.twin in kept else None
    camp = cp.Campaign(name="accuracy", out=os.path.abspath(out), ranks=1, launcher=cp.DEFAULT_LAUNCHER,
                       axes=[], cases=cases)
    return Plan(campaign=camp, reference=cases[0].id, rows=rows, out=os.path.abspath(out))


def _reference(base, out, particles):
    """The reference's scene dict: ``base`` at ``particles`` with :data:`STRICT`, every field
    explicit (variants change exactly theirs)."""
    ref = json.loads(json.dumps(base))
    ref.pop("name", None)
    if particles:
        _set(ref, "target.particles", int(particles))
    for k, v in STRICT.items():
        _set(ref, k, v)
    ref.setdefault("output", {}).update({"dump": False, "snapshots": 2})
    ref["stabilization"] = {**ref.get("stabilization", {}), "cache_dir": os.path.join(os.path.abspath(out), "cache")}
    ref_scene = _resolved(ref, "reference")
    return cp._loadable(ref_scene)  # every field explicit: variants change exactly theirs


def _entries(base, ref, knobs, pairs, labels):
    """(knob, label, overrides) of every run in plan order: the reference, the scene as given
    (and + auto), the first variant of every knob, then the others, the pairs; ``labels``: only
    these variants, in this order."""
    by_label = {}
    entries = [("reference", "reference", {})]
    if "scene" in knobs:  # the scene's own values of what STRICT tightens
        b = cp._loadable(_resolved({**json.loads(json.dumps(base)), "output": {}}, "scene"))
        own = {k: _get(b, k) for k in STRICT}
        entries.append(("scene", "scene as given", own))
        if "auto" in knobs:  # what auto saves on the scene's own numerics
            d = json.loads(json.dumps(ref))
            for k, v in own.items():
                _set(d, k, v)
            entries.append(("auto", "scene + auto", {**own, **_auto_overrides(d)}))
    for first in (True, False):  # the first variant of every knob, then the others
        for k in knobs:
            n1 = 2 if k == "N" else 1  # the N series complete early (convergence)
            for label, ov in (KNOBS.get(k, [])[:n1] if first else KNOBS.get(k, [])[n1:]):
                o = ov(ref) if callable(ov) else dict(ov)
                by_label[label] = o
                entries.append((k, label, o))
    if pairs:
        for label, parts in PAIRS:
            if all(p in by_label for p in parts):
                o = {}
                for p in parts:
                    o.update(by_label[p])
                entries.append(("pair", label, o))
    if labels is not None:  # only these variants (by label), in this order
        entries = [e for e in entries if e[0] == "reference"] + \
            sorted((e for e in entries if e[1] in labels), key=lambda e: list(labels).index(e[1]))
    return entries
