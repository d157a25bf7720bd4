"""The whole experiment in one call: stabilise (cached), impact and fragment (SPH), hand off,
reaccumulate (N-body) and analyse the synthetic family. This is what ``pyrotsph run`` does.

    from pyrotsph import load_scene, run_experiment
    summary = run_experiment(load_scene("inputs/default.toml"))
    summary.largest.mass_fraction, summary.sfd.slope

Writes to ``output.dir``: fragmentation.h5 (+ dumps, checkpoint), reaccumulated.h5 (the N-body
end state, written before the analysis), family.h5, the plots and last summary.json (each
file atomically). Keys of summary.json: docs/output.md and docs/analysis.md.
``analyse(out_dir)`` redoes the analysis from reaccumulated.h5 without simulating;
``pyrotsph.load(out_dir)`` reads everything back (:mod:`pyrotsph.outputs`).
"""
from __future__ import annotations

import json
import os
import time

import numpy as np

from . import family, outputs
from . import budgets, physics
from .phases import end_state
from .phases.handoff import handoff
from .phases.nbody import Escaped, run_reaccumulation
from .family.plots import GRANULAR_PLOTS, PLOTS, write_plots
from .phases.fragment import run_fragmentation
from .engine.sph_output import read_diagnostics
from .engine.sph_run import _comm, _log
from .scene import Scene


def _sph_all(frag) -> dict:
    """Final SPH state plus the particles taken out far away during the SPH phase."""
    st = dict(frag.final_state)
    keys = ("x", "v", "mass", "rho", "e", "type", "D", "h")
    if frag.escaped:
        for k in keys:
            st[k] = np.concatenate([st[k]] + [e[k] for e in frag.escaped])
    return {"x": st["x"], "v": st["v"], "m": st["mass"], "rho": st["rho"], "e": st["e"],
            "type": st["type"], "D": st["D"], "h": st["h"]}


def run_experiment(scene: Scene, *, progress=True, resume=True, stationary_reference=False) -> dict:
    """Run the whole chain; returns the summary (a dict whose keys are also attributes,
    :class:`pyrotsph.outputs.Summary`; also written to summary.json).

    output.dir holds the results of one scene: if it holds another scene's (another
    :meth:`Scene.key`), :class:`pyrotsph.outputs.OutputDirError` (``output.dir: ...``) is raised
    and nothing is written, unless resume=False.

    resume: reuse what exists for this scene in output.dir: a summary.json is returned as it is
    (any other analysis output that is missing, e.g. a plot, is written again from
    reaccumulated.h5); a reaccumulated.h5 (the N-body end state) is analysed without simulating
    again; otherwise the SPH phases resume from their checkpoint. resume=False (``--fresh``)
    removes the outputs of any earlier run in output.dir (pyrotsph's files only,
    :func:`pyrotsph.outputs.clear`) and recomputes everything.

    stationary_reference: also run the same impact into a non-rotating target (in
    <output.dir>/stationary) and report the ejected-mass ratio mu_ej = M_ej / M_ej(stationary)
    (the method's Eq. 22, M_ej all fragments but the largest remnant) under "ejected_mass_ratio"."""
    ref = stationary_scene(scene) if stationary_reference else None
    if resume:
        for sc in (scene, ref):
            if sc is not None:
                outputs.check_owner(sc)
    else:
        outputs.clear(scene, "run")
    if ref is not None:
        d_ref = _run_one(ref, progress, resume)
        d = _run_one(scene, progress, resume)
        return _with_reference(d, d_ref, os.path.expanduser(scene.output.dir))
    return _run_one(scene, progress, resume)


def _run_one(scene: Scene, progress, resume) -> dict:
    out = os.path.expanduser(scene.output.dir)
    key = end_state.scene_key(scene)
    if resume:
        old = _existing_summary(out, key)
        if old is not None:
            lost = [n for n in outputs.missing(scene) if n != "summary.json"]
            if not lost:
                _log(f"results for this scene exist: {os.path.join(out, 'summary.json')} (--fresh recomputes "
                     f"everything; 'pyrotsph analyse {out}' redoes the analysis)")
            else:
                _complete(scene, old, lost)
            dumps = outputs.missing_dumps(scene)
            if dumps:
                _log(f"the dumps {', '.join(dumps)} are missing (fragmentation.h5 holds the same snapshots; "
                     "--fresh runs the SPH phase again to write them)")
            gone = [n for n in ("fragmentation.h5", end_state.FILENAME) if not os.path.isfile(os.path.join(out, n))]
            if gone:
                _log(f"{', '.join(gone)} of this run {'are' if len(gone) > 1 else 'is'} missing: the summary stands, "
                     "but only a new simulation writes them again (--fresh)")
            return outputs.Summary(old)
        state = end_state.load(os.path.join(out, end_state.FILENAME), key)
        if state is not None:
            _log(f"the N-body end state of this scene is in {os.path.join(out, end_state.FILENAME)}: "
                 "analysis only, no new simulation")
            return analyse_state(scene, state)
    return analyse_state(scene, simulate(scene, progress=progress, resume=resume))


def _complete(scene: Scene, d: dict, lost: list):
    """Write the analysis outputs ``lost`` (missing beside an existing summary.json, e.g. after an
    interruption) again from reaccumulated.h5; the others and summary.json stay as they are."""
    out = os.path.expanduser(scene.output.dir)
    state = end_state.load(os.path.join(out, end_state.FILENAME), d.get("scene_key"))
    if state is None:
        _log(f"results for this scene exist, but {', '.join(lost)} are missing and so is {end_state.FILENAME}: "
             "they cannot be written again (--fresh recomputes the run)")
        return
    _log(f"results for this scene exist, but {', '.join(lost)} are missing: writing them again from "
         f"{os.path.join(out, end_state.FILENAME)} (nothing else is recomputed)")
    frags, agg = _bodies(scene, state)
    if _comm().rank == 0:
        if "family.h5" in lost:
            _write_family(os.path.join(out, "family.h5"), frags, d)
        plots = [n for n in lost if n in PLOTS + GRANULAR_PLOTS]
        if plots:
            _write_plots(out, frags, plots, **_plot_inputs(scene, state, frags, agg))
    _comm().Barrier()


def stationary_scene(scene: Scene) -> Scene:
    """The same impact into a non-rotating target, with output in <output.dir>/stationary."""
    from dataclasses import replace

    ref = replace(scene, name=scene.name + "_stationary",
                  target=replace(scene.target, period_h=None, spin_fraction=None),
                  output=replace(scene.output, dir=os.path.join(scene.output.dir, "stationary")))
    return ref.validate()


def _existing_summary(out, key):
    path = os.path.join(out, "summary.json")
    if not os.path.exists(path):
        return None
    try:
        with open(path) as f:
            d = json.load(f)
    except (OSError, ValueError):
        return None
    return d if isinstance(d, dict) and d.get("scene_key") == key else None


def _with_reference(d, d_ref, out):
    """Add mu_ej (Eq. 22) of run ``d`` against the stationary run ``d_ref``; rewrite summary.json."""
    m_ej, m_ref = d["ejected"]["ejected_mass"], d_ref["ejected"]["ejected_mass"]
    mu, why = None, None
    if m_ref > 0:
        mu = float(family.ejected_mass_ratio(m_ej, m_ref))
    else:
        why = "the stationary reference ejected no mass (only the largest remnant is left)"
    d["ejected_mass_ratio"] = {"mu_ej": mu, "ejected_mass": m_ej, "ejected_mass_stationary": m_ref,
                               "reference_dir": os.path.join(out, "stationary")}
    d["units"].update({"ejected_mass_ratio.mu_ej": "1", "ejected_mass_ratio.ejected_mass": "kg",
                       "ejected_mass_ratio.ejected_mass_stationary": "kg"})
    d["undefined"].pop("ejected_mass_ratio", None)
    d["undefined"].pop("ejected_mass_ratio.mu_ej", None)
    if why:
        d["undefined"]["ejected_mass_ratio.mu_ej"] = why
        _log(f"undefined: ejected_mass_ratio.mu_ej: {why}")
    else:
        _log(f"mu_ej = M_ej / M_ej(stationary) = {mu:.4g}")
    if _comm().rank == 0:
        import shutil

        import h5py

        def family_with(tmp):
            shutil.copyfile(os.path.join(out, "family.h5"), tmp)
            with h5py.File(tmp, "a") as f:
                f.attrs["summary"] = _dumps(d)

        outputs.replace_atomically(family_with, os.path.join(out, "family.h5"))
        _write_json(os.path.join(out, "summary.json"), d)
    _comm().Barrier()
    return outputs.Summary(d)


def reaccumulate_granular(scene: Scene, spheres, *, progress=True, resume=True):
    """The N-body phase of ``reaccumulation.contacts = "granular"``: all granular, or with
    ``granular.until`` the hybrid (the counters then hold the largest aggregate at the switch);
    its files in <output.dir>/nbody/ (checkpoints, result.npz or the hybrid's, the history CSV)."""
    from .phases.granular import run_granular
    from .phases.nbody import default_length

    out = os.path.expanduser(scene.output.dir)
    re = scene.reaccumulation
    R_t = 0.5 * scene.target.diameter
    gr = re.granular
    _log("reaccumulation: granular contacts (pair granular %s, mindlin, rolling sds), %s" % (
        f"jkr cohesion {gr.cohesion:g} J/m^2" if gr.cohesion > 0 else "hertz/material",
        f"merging (f_v {re.merge_speed_factor:g}, f_w {re.merge_spin_factor:g}, overlaps {re.overlap})"
        if gr.merge else "no merging"))
    t_gr = re.end_time if re.end_time is not None else default_length(spheres)
    nbdir = os.path.join(out, "nbody")
    merge = {"f_v": re.merge_speed_factor, "f_w": re.merge_spin_factor, "overlap": re.overlap}
    if gr.until is not None and gr.until < t_gr:  # the hybrid: granular, then hard spheres
        from .phases.hybrid import run_hybrid

        _log(f"reaccumulation: hybrid, granular until {gr.until:g} s, then the aggregates lumped and hard spheres")
        res, at_switch = run_hybrid(
            spheres, t_gr, t_granular=gr.until, granular=gr, theta=re.theta, escape_radius=re.escape_radius * R_t,
            workdir=nbdir, checkpoint_every=scene.output.checkpoint_every, resume=resume, progress=progress,
            hard=dict(merge=dict(merge, normal=re.restitution_n, tangential=re.restitution_t),
                      dt_factor=re.dt_factor, dt_max=re.dt_max))
        res.counters.update(_switch_aggregate(at_switch))
        return res
    return run_granular(spheres, t_gr, granular=gr, theta=re.theta, escape_radius=re.escape_radius * R_t,
                        workdir=nbdir, merge=merge, checkpoint=os.path.join(nbdir, "granular_checkpoint.npz"),
                        checkpoint_every=scene.output.checkpoint_every, resume=resume,
                        result=os.path.join(nbdir, "result.npz"), history=os.path.join(nbdir, "granular_history.csv"),
                        progress=progress)


def simulate(scene: Scene, *, progress=True, resume=True) -> end_state.Reaccumulated:
    """Stabilise, fragment, hand off and reaccumulate; writes <output.dir>/reaccumulated.h5
    (before any analysis) and returns its contents."""
    comm = _comm()
    out = os.path.expanduser(scene.output.dir)
    for dec in getattr(scene, "auto_log", None) or []:  # numerics.auto (scene.auto_decisions)
        _log(f"auto: {dec['field']} = {dec['value']}: {dec['reason']}" if dec["applied"] else
             f"auto: {dec['field']} unchanged: {dec['reason']}")
    t0 = time.perf_counter()
    frag = run_fragmentation(scene, progress=progress, resume=resume)
    t_frag = time.perf_counter() - t0
    sph = _sph_all(frag)
    frag.final_state, frag.escaped = None, None  # (sph holds what the hand-off needs)
    R_t = 0.5 * scene.target.diameter
    re = scene.reaccumulation
    ho = handoff(sph, sublimation_energy=re.sublimation_energy, time=scene.numerics.end_time,
                 impact_time=scene.contact_time() if scene.impactor is not None else None)
    spheres = ho.spheres
    # what the summary needs of the SPH state, taken now: the state (20 MB per rank at 100k with S,
    # the flaws and the IDs) is not held through the N-body phase
    handoff_block = budgets.handoff_budget(sph, ho)
    target_particles = int(np.count_nonzero(np.asarray(sph["type"]) == 1))
    del sph
    t1 = time.perf_counter()
    _log(f"hand-off at t = {scene.numerics.end_time:g} s: {len(spheres)} spheres "
         f"({ho.removed.count} vaporised particles removed, {ho.removed.mass:.4g} kg recorded)")
    if re.enabled and re.contacts == "granular":
        res = reaccumulate_granular(scene, spheres, progress=progress, resume=resume)
        nb = dict(spheres=res.spheres, escaped=res.escaped, counters=res.counters, t=res.t, steps=res.steps,
                  chunks=res.chunks, mass_initial=res.mass_initial)
    elif re.enabled:
        _log("reaccumulation: gravity tree (theta %g, homogeneous spheres), merging (f_v %g, f_w %g), "
             "bounces (n %g, t %g), overlaps %s" % (re.theta, re.merge_speed_factor, re.merge_spin_factor,
                                                   re.restitution_n, re.restitution_t, re.overlap))
        res = run_reaccumulation(spheres, re.end_time, theta=re.theta,
                                 merge={"f_v": re.merge_speed_factor, "f_w": re.merge_spin_factor,
                                        "normal": re.restitution_n, "tangential": re.restitution_t,
                                        "overlap": re.overlap},
                                 dt_factor=re.dt_factor, dt_max=re.dt_max, quiet_periods=re.quiet_periods,
                                 escape_radius=re.escape_radius * R_t, workdir=os.path.join(out, "nbody"),
                                 checkpoint=os.path.join(out, "nbody", "checkpoint.npz"),
                                 checkpoint_every=scene.output.checkpoint_every, resume=resume,
                                 result=os.path.join(out, "nbody", "result.npz"), progress=progress)
        _log(f"reaccumulation ended at t = {res.t:.4g} s ({res.end_reason}) after {res.steps} steps")
        nb = dict(spheres=res.spheres, escaped=res.escaped, counters=res.counters, t=res.t, steps=res.steps,
                  chunks=res.chunks, mass_initial=res.mass_initial)
    else:
        _log("reaccumulation: off (reaccumulation.enabled = false); the fragments are the hand-off spheres")
        nb = dict(spheres=spheres, escaped=Escaped(), counters={}, t=0.0, steps=0, chunks=0,
                  mass_initial=spheres.mass)
    state = end_state.Reaccumulated(
        scene=scene.to_dict(), scene_key=end_state.scene_key(scene), nbody_ran=bool(re.enabled),
        wall_nbody=time.perf_counter() - t1, sph_mass=ho.mass_sph, handoff_time=scene.numerics.end_time,
        handoff={"spheres": len(spheres), "mass": spheres.mass, "momentum": spheres.momentum,
                 "angular_momentum": spheres.angular_momentum()},
        removed=ho.removed, wall_sph=t_frag, stabilization_cached=bool(frag.stabilization.get("cached")),
        conservation=budgets.summary(read_diagnostics(frag.results_file), None, ho, res if re.enabled else None,
                                     warn=_log, handoff_block=handoff_block),
        target_particles=target_particles,
        history=end_state.history_columns(res.history if re.enabled else []), **nb)
    path = os.path.join(out, end_state.FILENAME)
    if comm.rank == 0:
        end_state.save(path, state)
    comm.Barrier()
    _log(f"N-body end state saved: {path}")
    return state


def analyse(out_dir) -> dict:
    """Redo the analysis of a finished simulation from <out_dir>/reaccumulated.h5 (no
    simulation); with <out_dir>/stationary/reaccumulated.h5 also mu_ej. What ``pyrotsph
    analyse`` does. Returns the summary (also written to summary.json, family.h5, plots)."""
    out = os.path.expanduser(os.fspath(out_dir))

    def one(folder):
        path = os.path.join(folder, end_state.FILENAME)
        state = end_state.load(path)
        if state is None:
            raise FileNotFoundError(f"{path}: no such file (run the simulation first: pyrotsph run SCENE)")
        return analyse_state(end_state.scene_from_saved(state.scene, folder), state)

    d = one(out)
    ref = os.path.join(out, "stationary")
    saved = end_state.load(os.path.join(ref, end_state.FILENAME))
    if saved is not None:
        mine = stationary_scene(end_state.scene_from_saved(d["scene"], out)).key()
        if saved.scene_key == mine:
            d = _with_reference(d, one(ref), out)
        else:
            _log(f"{ref} holds the results of another scene than this run's stationary reference: not used for mu_ej")
    return d


def analyse_state(scene: Scene, st: end_state.Reaccumulated) -> dict:
    """The family analysis of a simulated run (``st``, e.g. from reaccumulated.h5): writes
    summary.json, family.h5 and the plots in scene.output.dir and returns the summary dict.
    Never runs a simulation; an undefined quantity is null with its reason in "undefined"."""
    out = os.path.expanduser(scene.output.dir)
    try:
        return _analyse(scene, st, out)
    except Exception as e:
        _log(f"the analysis failed ({type(e).__name__}: {e}); the simulation is safe in "
             f"{os.path.join(out, end_state.FILENAME)}: 'pyrotsph analyse {out}' redoes the analysis")
        raise


def _analyse(scene, st, out):
    comm = _comm()
    t0 = time.perf_counter()
    frags, agg = _bodies(scene, st)
    d = _family_summary(scene, st, frags)
    _add_run_records(d, scene, st)
    d["contacts"] = _contacts(scene, agg, st.counters if st.nbody_ran else None)
    t_an = time.perf_counter() - t0
    d["wall_time"] = {"sph_phases": st.wall_sph, "reaccumulation": st.wall_nbody, "analysis": t_an,
                      "total": st.wall_sph + st.wall_nbody + t_an}
    d["stabilization_cached"] = bool(st.stabilization_cached)
    for k, why in d["undefined"].items():
        _log(f"undefined: {k}: {why}")
    d["conservation"] = st.conservation
    if getattr(scene, "auto_log", None):
        d["auto"] = scene.auto_log
    d = _schema(d)
    fit = (d.get("sfd") or {}).get("fit") or {}
    if fit.get("slope") is not None:
        _log(f"SFD slope {fit['slope']:.3g} +- {fit['slope_error'] or float('nan'):.2g} from {fit['n_sizes']} "
             f"sizes with D >= {fit['d_min']:.4g} m ({fit['multiple']:g} x the target particle size)")
    if comm.rank == 0:
        _write_outputs(out, frags, d, _plot_inputs(scene, st, frags, agg))
    comm.Barrier()
    return outputs.Summary(d)


def _bodies(scene, st):
    """(fragments, aggregates or None) of the spheres left and escaped: granular contacts,
    aggregates of touching spheres (pyrotsph.family.aggregates); hard ones, the spheres."""
    m, x, v, r, w = _spheres(st)
    if scene.reaccumulation.contacts == "granular":
        from .family.aggregates import aggregates

        agg, frags = aggregates(m, x, v, r, w)
        return frags, agg
    return family.fragments(m, x, v, radius=r, omega=w), None


def _spheres(st):
    """(m, x, v, r, omega) of the spheres left and escaped at the end of the N-body phase."""
    parts = [st.spheres] + ([st.escaped.spheres()] if len(st.escaped) else [])
    parts = [p for p in parts if len(p)]
    return tuple(np.concatenate([getattr(p, k) for p in parts]) for k in ("m", "x", "v", "r", "omega"))


def _plot_inputs(scene, st, frags, agg) -> dict:
    """What the plots need beside the fragments: the SFD's fit, the N-body history and (granular
    contacts) the spheres of the largest aggregate."""
    kw = {"fit": family.sfd_fit(frags, target_particle_diameter(scene, st)), "history": dict(st.history or {})}
    if agg is not None:
        _, x, _, r, _ = _spheres(st)
        kw["members"] = (x[agg.labels == 0], r[agg.labels == 0])
    return kw


def _family_summary(scene, st, frags) -> dict:
    """The family's summary (mass, spin and momentum transfer against the target and impactor)."""
    rho0 = scene.material.rho0
    R_t = 0.5 * scene.target.diameter
    omega_t = float(np.linalg.norm(scene.omega))
    axis = np.asarray(scene.target.spin_axis, float)
    axis = axis / np.linalg.norm(axis)
    I_t = 0.4 * physics.sphere_mass(scene.target.diameter, rho0) * R_t**2
    l_imp = None
    if scene.impactor is not None:
        d_imp = scene.impactor.resolved_diameter(scene.target, rho0)
        geo = physics.impact_geometry(scene.target.diameter, d_imp, scene.impactor.angle_deg,
                                      scene.impactor.speed, impactor_density=rho0)
        l_imp = geo.angular_momentum
    # M_tot: the SPH mass at the hand-off, which already holds the vapour removed there
    summ = family.summarize(frags, total_mass=st.sph_mass, target_omega=omega_t, axis=axis,
                            l_target=I_t * omega_t if l_imp is not None else None, l_impactor=l_imp,
                            particle_diameter=target_particle_diameter(scene, st))
    d = summ.to_dict()
    d["ejected_mass_ratio"] = None
    d["undefined"]["ejected_mass_ratio"] = (
        "the target does not spin: this run is the stationary reference itself" if omega_t == 0 else
        "no stationary reference run (pyrotsph run --stationary-reference runs one and gives mu_ej)")
    return d


def target_particle_diameter(scene, st=None) -> float:
    """d_p [m], the diameter of the sphere of one target particle's volume (V_t / N): where the
    SFD's fit starts (family.RESOLUTION_MULTIPLE d_p). N: the target's SPH particles of the run
    (``st.target_particles``), or target.particles for an end state of before."""
    n = getattr(st, "target_particles", None) or scene.target.particles
    return family.particle_diameter(scene.target.diameter, n)


def _add_run_records(d: dict, scene, st):
    """The scene, its key, the hand-off and the reaccumulation's counters and budgets."""
    d["scene"] = scene.to_dict()
    d["scene_key"] = st.scene_key
    d["handoff"] = {"time": st.handoff_time, "spheres": int(st.handoff["spheres"]),
                    "vaporised_removed_count": int(st.removed.count), "vaporised_removed_mass": st.removed.mass,
                    "mass_budget_error": st.handoff_mass_budget_error}
    if st.nbody_ran:
        d["reaccumulation"] = {**_split_counters(st.counters), "steps": int(st.steps), "t_end": st.t,
                               "mass_budget_error": st.mass_budget_error, "escaped_count": len(st.escaped)}
    else:
        d["reaccumulation"] = None
        d["undefined"]["reaccumulation"] = "reaccumulation.enabled = false: the fragments are the hand-off spheres"


#: summary.json's schema (docs/output.md, "summary.json"): its version, and the N-body phase's
#: records by kind: counts (integers), measured quantities with their units, and the settings the
#: phase ran with (granular contacts: the design of the contact model)
SUMMARY_SCHEMA = 2
COUNTS = ("merges", "bounces", "passes", "overlap_merges", "repels", "deferred", "stops", "contacts")
QUANTITIES = {"absorbed_mass": "kg", "max_radius": "m", "reach": "m", "max_overlap": "1", "energy_initial": "J"}
SETTINGS = {"youngs_modulus": "Pa", "design_speed": "m/s", "contact_time": "s", "dt_contact": "s",
            "overlap_design": "1", "rolling_stiffness": "N/m", "viscoelastic": "1"}
#: units of the keys of summary.json outside the family's parts (those carry theirs)
RUN_UNITS = {"handoff.time": "s", "handoff.spheres": "1", "handoff.vaporised_removed_count": "1",
             "handoff.vaporised_removed_mass": "kg", "handoff.mass_budget_error": "1",
             "reaccumulation.steps": "1", "reaccumulation.t_end": "s", "reaccumulation.mass_budget_error": "1",
             "reaccumulation.escaped_count": "1", "stabilization_cached": "1",
             **{f"wall_time.{k}": "s" for k in ("sph_phases", "reaccumulation", "analysis", "total")},
             **{f"reaccumulation.counters.{k}": "1" for k in COUNTS},
             **{f"reaccumulation.quantities.{k}": u for k, u in QUANTITIES.items()},
             **{f"reaccumulation.settings.{k}": u for k, u in SETTINGS.items()}}


def _split_counters(c: dict) -> dict:
    """The N-body phase's counters as counts (int), quantities and settings (SUMMARY_SCHEMA);
    a name of none of them is a quantity."""
    out = {"counters": {}, "quantities": {}, "settings": {}}
    for k, v in c.items():
        if k in COUNTS:
            out["counters"][k] = int(round(float(v)))
        else:
            out["settings" if k in SETTINGS else "quantities"][k] = v
    return out


def _schema(d: dict) -> dict:
    """summary.json in one convention: SI units, all in the top-level "units" (dotted key ->
    unit; a "*" matches any name), no unit in a key's name; "schema" its version."""
    units = {}

    def lift(node, path):
        if not isinstance(node, dict):
            return
        for k, u in (node.pop("units", None) or {}).items():
            units[f"{path}{k}"] = u
        for k, v in node.items():
            if k not in ("scene", "auto"):
                lift(v, f"{path}{k}.")

    lift(d, "")
    units.update(RUN_UNITS)
    units["largest.period"] = units["spin_change.period_initial"] = units["spin_change.period_final"] = "s"
    out = {"schema": SUMMARY_SCHEMA}
    out.update({k: v for k, v in d.items() if k != "units"})
    out["units"] = dict(sorted(units.items()))
    return out


def _switch_aggregate(at_switch) -> dict:
    """The hybrid's largest aggregate at the switch to hard spheres (counters: floats)."""
    from .family.aggregates import aggregates

    f = at_switch.spheres
    agg, _ = aggregates(f.m, f.x, f.v, f.r, f.omega)
    return {"switch_lr_mass": float(agg.mass[0]), "switch_lr_spheres": float(agg.n_members[0]),
            "switch_lr_b_a": float(agg.axis_ratios[0][0]), "switch_lr_c_a": float(agg.axis_ratios[0][1]),
            "switch_lr_bulk_density": float(agg.bulk_density[0]), "switch_lr_porosity": float(agg.porosity[0])}


def _contacts(scene, agg, counters=None) -> dict:
    """The contact model of the reaccumulation (granular: with the largest aggregate; the hybrid:
    with the largest aggregate at the switch, its end state being lumps)."""
    if scene.reaccumulation.contacts != "granular":
        return {"model": "hard: fix rotsph/merge (merge or bounce, the method's Appendix A)"}
    gr = scene.reaccumulation.granular
    if counters and "switch_lr_mass" in counters:
        return {"model": f"hybrid: granular until {counters['t_switch']:g} s (pair_style granular), then the "
                         "aggregates lumped into spheres and hard spheres (fix rotsph/merge)",
                "largest_aggregate_at_switch": {k[len("switch_lr_"):]: v for k, v in counters.items()
                                                if k.startswith("switch_lr_")}}
    return {"model": "granular: pair_style granular " + (
                f"jkr (cohesion {gr.cohesion:g} J/m^2) + damping viscoelastic" if gr.cohesion > 0 else
                "hertz/material + damping coeff_restitution") + " + tangential mindlin + rolling sds + "
            "twisting marshall" + (" + fix rotsph/merge bounce no (merging)" if gr.merge else " (no merging)"),
            "largest_aggregate": agg.body(0)}


def _write_outputs(out, frags, d, plot_kw=None):
    """family.h5, the plots and last summary.json (rank 0; each atomically, so a file is there
    whole or not at all, and summary.json marks a finished analysis), and the largest remnant
    in the log."""
    _write_family(os.path.join(out, "family.h5"), frags, d)
    _write_plots(out, frags, **(plot_kw or {}))
    _write_json(os.path.join(out, "summary.json"), d)
    lr = d["largest"]
    _log(f"largest remnant: M_lr/M_tot = {lr['mass_fraction']:.4f}, D = {lr['diameter']:.4g} m, "
         f"P = {lr['period'] / 3600 if lr.get('period') else float('inf'):.4g} h; "
         f"ejected mass (all but the largest remnant) {d['ejected']['ejected_mass']:.4g} kg, "
         f"unbound {d['bound']['unbound_mass']:.4g} kg; {d['n_fragments']} fragments; "
         f"summary in {os.path.join(out, 'summary.json')}")


def _write_plots(out, frags, only=None, **kw):
    """The plots (PLOTS; ``only`` these names) in ``out``: drawn in a temporary folder there,
    then each renamed into place. A plot that fails is logged, never costs the numbers."""
    import shutil
    import tempfile

    tmp = tempfile.mkdtemp(prefix=".plots.", dir=out)
    try:
        try:
            write_plots(tmp, frags, os.path.join(out, "fragmentation.h5"), **kw)
        except Exception as e:  # plots are a convenience: never lose the numbers for them
            _log(f"plots skipped: {e} (a rerun of 'pyrotsph run' draws them again)")
        for name in os.listdir(tmp):
            if only is None or name in only:
                os.replace(os.path.join(tmp, name), os.path.join(out, name))
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


def _write_json(path, d):
    def write(tmp):
        with open(tmp, "w") as f:
            f.write(_dumps(d, indent=1))

    outputs.replace_atomically(write, path)


def _write_family(path, frags, d):
    """family.h5 (atomically): the fragments, the SFD and (attribute "summary") summary.json's content."""
    outputs.replace_atomically(lambda tmp: _write_family_to(tmp, frags, d), path)


def _write_family_to(path, frags, d):
    import h5py

    with h5py.File(path, "w") as f:
        g = f.create_group("fragments")
        for k in ("mass", "diameter", "position", "velocity", "spin", "angular_momentum",
                  "moment_of_inertia", "n_members"):
            if hasattr(frags, k):
                g.create_dataset(k, data=np.asarray(getattr(frags, k)))
        s = family.sfd(frags)
        f.create_dataset("sfd/diameter", data=np.asarray(s.diameter))
        f.create_dataset("sfd/count", data=np.asarray(s.count))
        f.attrs["summary"] = _dumps(d)


def _dumps(d, **kw):
    return json.dumps(family._jsonable(d), default=end_state._json_default, allow_nan=False, **kw)
