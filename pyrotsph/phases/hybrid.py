"""Hybrid reaccumulation: soft-sphere contacts while the aggregates form, hard spheres for the tail.

    from pyrotsph.phases.hybrid import run_hybrid
    res, at_switch = run_hybrid(spheres, t_end=5 * 86400.0, t_granular=1800.0, granular=Granular())
    at_switch.spheres      # the granular phase's spheres at the switch (shape, porosity: family.aggregates)
    res.spheres            # the end state: the aggregates lumped into spheres, then hard-sphere merging

A switch in time (docs/granular.md, "Hybrid"): :func:`pyrotsph.phases.granular.run_granular` for
``t_granular`` seconds, then every aggregate of touching spheres (the contact graph of
:func:`pyrotsph.phases.granular.bodies`) becomes one sphere (:func:`lump`) and
:func:`pyrotsph.phases.nbody.run_reaccumulation` (the method's merge/bounce) carries the rest to
``t_end``. The aggregates' shape and porosity are those at the switch; the tail adds the late
fallback's mass. Runs SPMD under MPI like both phases.
"""
from __future__ import annotations

import os

import numpy as np

from .granular import bodies, run_granular
from .handoff import Spheres
from .nbody import Escaped, ReaccumulationResult, run_reaccumulation


def lump(s: Spheres, labels: np.ndarray | None = None) -> Spheres:
    """Each body (``labels``; default the contact graph of :func:`bodies`) as one sphere at its
    centre of mass with its mass and momentum, the radius of its DEEVE's volume (a b c)^(1/3)
    (so the density is the body's bulk density) and the spin that keeps its angular momentum
    about its centre of mass with I = 0.4 M R^2 (so mass, momentum and angular momentum are
    exact); single spheres are kept as they are. The ID and type of a lump are those of its
    lowest-ID member."""
    if labels is None:
        labels, _ = bodies(s)
    ids, x, v, m, r, w, ty = [], [], [], [], [], [], []
    for k in np.unique(labels):
        j = np.flatnonzero(labels == k)
        if len(j) == 1:
            i = j[0]
            ids.append(s.id[i]), x.append(s.x[i]), v.append(s.v[i]), m.append(s.m[i]), r.append(s.r[i])
            w.append(s.omega[i]), ty.append(s.type[i])
            continue
        mj = s.m[j]
        M = mj.sum()
        X = (mj[:, None] * s.x[j]).sum(0) / M
        V = (mj[:, None] * s.v[j]).sum(0) / M
        d, u = s.x[j] - X, s.v[j] - V
        own = 0.4 * mj * s.r[j] ** 2
        L = (mj[:, None] * np.cross(d, u)).sum(0) + (own[:, None] * s.omega[j]).sum(0)
        inertia = (np.eye(3) * ((mj * (d**2).sum(1)).sum() + own.sum())) - np.einsum("i,ij,ik->jk", mj, d, d)
        I1, I2, I3 = np.sort(np.linalg.eigvalsh(inertia))
        abc2 = np.maximum([I2 + I3 - I1, I1 + I3 - I2, I1 + I2 - I3], 0.0) * 2.5 / M
        R = float(np.prod(np.sqrt(abc2)) ** (1.0 / 3.0))
        first = j[np.argmin(s.id[j])]
        ids.append(s.id[first]), x.append(X), v.append(V), m.append(M), r.append(R)
        w.append(L / (0.4 * M * R**2)), ty.append(s.type[first])
    order = np.argsort(ids)
    pick = lambda a: np.asarray(a)[order]
    return Spheres(x=pick(x), v=pick(v), m=pick(m), r=pick(r), omega=pick(w), id=pick(ids), type=pick(ty))


def run_hybrid(spheres: Spheres, t_end: float, *, t_granular: float, granular=None, hard: dict | None = None,
               workdir: str | None = None, progress: bool = False, resume: bool = True,
               checkpoint_every: float = 600.0, **common) -> tuple[ReaccumulationResult, ReaccumulationResult]:
    """Granular contacts until ``t_granular`` [s], then the aggregates lumped (:func:`lump`) and
    hard spheres until ``t_end``. ``common``: the arguments both phases take (G, gravity, theta,
    escape_radius, escape_energy); ``hard``: the other arguments of
    :func:`pyrotsph.phases.nbody.run_reaccumulation` (merge, dt_factor, dt_max, ...). With
    ``workdir`` each phase checkpoints there (granular_checkpoint.npz, then checkpoint.npz) and
    a rerun resumes where it stopped. Returns (the whole phase: the end state, escapes and
    history of both parts with the tail's times counted from the hand-off; counters: the
    granular design, the tail's merges and the switch time), and the granular part's result
    (the aggregates at the switch)."""
    t_end, t_granular = float(t_end), float(t_granular)
    if not (0 < t_granular < t_end):
        raise ValueError(f"t_granular: must be in (0, t_end = {t_end:g}) s, got {t_granular!r}")
    path = (lambda name: os.path.join(workdir, name)) if workdir else (lambda name: None)
    gr = run_granular(spheres, t_granular, granular=granular, workdir=workdir, progress=progress, resume=resume,
                      checkpoint=path("granular_checkpoint.npz"), checkpoint_every=checkpoint_every,
                      result=path("granular_result.npz"), history=path("granular_history.csv"), **common)
    lumped = lump(gr.spheres)
    hd = run_reaccumulation(lumped, t_end - t_granular, workdir=workdir, progress=progress, resume=resume,
                            checkpoint=path("checkpoint.npz"), checkpoint_every=checkpoint_every, **common,
                            **(hard or {}))
    esc = Escaped()
    if len(gr.escaped):
        esc.add(gr.escaped.spheres(), 0.0)
        esc.t = gr.escaped.t.copy()
    if len(hd.escaped):
        esc.add(hd.escaped.spheres(), 0.0)
        esc.t[len(gr.escaped):] = hd.escaped.t + t_granular
    tail = [dict(h, t=h["t"] + t_granular, phase="hard") for h in hd.history]
    counters = dict(gr.counters, **{f"hard_{k}": v for k, v in hd.counters.items()}, t_switch=t_granular,
                    lumps=float(len(gr.spheres) - len(lumped)))
    res = ReaccumulationResult(spheres=hd.spheres, escaped=esc, counters=counters, t=t_granular + hd.t,
                               steps=gr.steps + hd.steps, chunks=gr.chunks + hd.chunks, wall=gr.wall + hd.wall,
                               mass_initial=gr.mass_initial,
                               history=[dict(h, phase="granular") for h in gr.history] + tail,
                               end_reason=f"granular until {t_granular:g} s, then hard spheres: {hd.end_reason}")
    return res, gr
