"""``pyrotsph check``: a scene's pre-flight. What it resolves to before anything runs (Q/Q*_D, the
SPH particle counts of target and impactor, the lengths of the phases, a rough cost and memory)
and warnings for scenes that are valid but implausible (:data:`PLAUSIBLE`): a diameter of 1 m
where 1 km was meant, an impactor larger than its target, a spin above the critical rate, a
density of a gas or of a neutron star, end times of years. Warnings are not errors (``--strict``
makes them errors).

    from pyrotsph.preflight import preflight
    from pyrotsph.scene import load_scene
    info = preflight(load_scene("inputs/default.toml"))
    info["Q_over_QstarD"], info["particles"], info["cost"]["core_hours"], info["warnings"]
"""
from __future__ import annotations

import math
import os

from . import physics

#: what a plausible scene stays within (outside: a warning)
PLAUSIBLE = {"min_diameter_m": 10.0, "density_kg_m3": (100.0, 20000.0), "max_end_time_s": 1e6}
#: the rough cost's rates, measured on whole phases with their set-up (benchmarks/results/
#: accuracy_default: the default scene at 4,000 particles, 1 core): SPH particle-steps per core
#: second, and N-body seconds per step and hand-off sphere
SPH_RATE = 1.5e5
NBODY_SECONDS_PER_SPHERE_STEP = 2e-7
#: the rough peak memory per rank: MEMORY_START_UP_B (Python with its modules, LAMMPS and the plugin,
#: before any particle; benchmarks/results/convergence/rows.jsonl, empty_rss_bytes) plus, per SPH
#: particle, MEMORY_DISTRIBUTED_B / ranks + MEMORY_REPLICATED_B: the peak of the run's largest phase,
#: the fragmentation phase, of the default scene at 100k particles on 1 and 2 ranks
#: (benchmarks/memory_phases.py; docs/performance.md, "Memory"), solved for the part that the ranks
#: share and the part that each holds whole (the gravity tree, the gathered state, the ghosts)
MEMORY_START_UP_B = 112e6
MEMORY_DISTRIBUTED_B = 1410.0
MEMORY_REPLICATED_B = 585.0
#: the target is cut from its lattice exactly up to this many particles (beyond: as asked)
EXACT_COUNT_UP_TO = 5_000_000


def _sound_speed(scene) -> float:
    """sqrt((K + 4/3 mu) / rho0) [m/s], K = till_A, mu = shear (the plugin's basalt unless overridden)."""
    o = scene.material.overrides
    K, mu = o.get("till_A", 2.67e10), o.get("shear", 2.27e10) if scene.numerics.strength else 0.0
    return math.sqrt((K + 4.0 * mu / 3.0) / scene.material.rho0)


def particle_counts(scene) -> dict:
    """SPH particles of the target (its lattice cut to the sphere, as the run builds it) and
    of the impactor (max(n_density, min_particles), its own lattice: pyrotsph.phases.fragment),
    with the particle volumes' h [m]."""
    from .particles import ETA_H, sphere

    rho0, R = scene.material.rho0, 0.5 * scene.target.diameter
    exact = scene.target.particles <= EXACT_COUNT_UP_TO
    lat = scene.target.lattice
    n_t = len(sphere(R, scene.target.particles, rho0, lattice=lat)) if exact else int(scene.target.particles)
    v_t = math.pi / 6.0 * scene.target.diameter**3
    out = {"target": n_t, "target_exact": exact, "target_h_m": ETA_H * (v_t / n_t) ** (1 / 3),
           "impactor": 0, "impactor_h_m": None}
    if scene.impactor is not None:
        d_imp = scene.impactor.resolved_diameter(scene.target, rho0)
        v_i = math.pi / 6.0 * d_imp**3
        n = max(int(round(v_i / (v_t / n_t))), scene.impactor.min_particles, 1)
        if n > EXACT_COUNT_UP_TO:
            out["impactor"], out["impactor_h_m"] = n, ETA_H * (v_i / n) ** (1 / 3)
        elif n > 1:  # as impactor_particles: ask the lattice until it holds >= n
            n_ask = n
            while True:
                got = len(sphere(0.5 * d_imp, n_ask, rho0, lattice=lat))
                if got >= n:
                    break
                n_ask = int(math.ceil(n_ask * 1.02)) + 1
            out["impactor"], out["impactor_h_m"] = got, ETA_H * (v_i / got) ** (1 / 3)
        else:  # one particle with the target's h
            out["impactor"], out["impactor_h_m"] = 1, out["target_h_m"]
    out["total"] = out["target"] + out["impactor"]
    return out


def _nbody_length(scene) -> tuple[float, bool]:
    """(length [s], automatic?) of the N-body phase: given, or 5 days x sqrt(rho_basalt / rho0)
    (pyrotsph.phases.nbody.default_length of spheres at rho0)."""
    from .phases.nbody import DEFAULT_DAYS, DEFAULT_RHO

    re = scene.reaccumulation
    if re.end_time is not None:
        return float(re.end_time), False
    return DEFAULT_DAYS * 86400.0 * math.sqrt(DEFAULT_RHO / scene.material.rho0), True


def warnings_of(scene) -> list[dict]:
    """The implausible parts of a valid scene: [{"field", "message"}] (empty: plausible)."""
    w = []
    rho0 = scene.material.rho0
    dmin = PLAUSIBLE["min_diameter_m"]
    if scene.target.diameter < dmin:
        w.append({"field": "target.diameter", "message": f"{scene.target.diameter:g} m is below {dmin:g} m: "
                  f"diameters are in metres (10 km = 10e3)"})
    lo, hi = PLAUSIBLE["density_kg_m3"]
    if not lo <= rho0 <= hi:
        w.append({"field": "material.rho0", "message": f"{rho0:g} kg/m^3 is outside {lo:g}-{hi:g} kg/m^3 "
                  "(rock: 2000-3500, ice: ~900, iron: ~7800; SI units)"})
    w_spin, w_c = scene.target.omega(rho0), physics.critical_omega(rho0)
    if w_spin > w_c:
        f = "target.spin_fraction" if scene.target.spin_fraction is not None else "target.period_h"
        w.append({"field": f, "message": f"the target spins above the critical rate (omega / omega_crit = "
                  f"{w_spin / w_c:.3g}; P = {2 * math.pi / w_spin / 3600:.3g} h < P_crit = "
                  f"{2 * math.pi / w_c / 3600:.3g} h at {rho0:g} kg/m^3): a rubble pile would fly apart"})
    if scene.impactor is not None:
        d_imp = scene.impactor.resolved_diameter(scene.target, rho0)
        if d_imp > scene.target.diameter:
            f = "impactor.diameter" if scene.impactor.diameter is not None else "impactor.q_ratio"
            w.append({"field": f, "message": f"the impactor (D = {d_imp:.4g} m) is larger than the target "
                      f"(D = {scene.target.diameter:.4g} m)"})
    t_max = PLAUSIBLE["max_end_time_s"]
    for f, t in (("stabilization.time", scene.stabilization.time if scene.stabilization.enabled else None),
                 ("numerics.end_time", scene.numerics.end_time),
                 ("reaccumulation.end_time", scene.reaccumulation.end_time if scene.reaccumulation.enabled else None)):
        if t is not None and t > t_max:
            w.append({"field": f, "message": f"{t:g} s is beyond {t_max:g} s ({t / 86400 / 365.25:.3g} years): "
                      "times are in seconds"})
    return w


def preflight(scene, *, output_check=True) -> dict:
    """What a scene resolves to, what it will cost and what is implausible about it (a dict;
    ``pyrotsph check`` prints it). ``output_check``: also warn when output.dir holds another
    scene's results (``pyrotsph run`` would refuse)."""
    rho0 = scene.material.rho0
    w_spin, w_c = scene.target.omega(rho0), physics.critical_omega(rho0)
    info = {"scene": scene.to_dict(), "omega_rad_s": scene.omega, "omega_over_critical": w_spin / w_c,
            "period_h": 2 * math.pi / w_spin / 3600 if w_spin > 0 else None, "auto": getattr(scene, "auto_log", None)}
    if scene.impactor is not None:
        d = scene.impactor.resolved_diameter(scene.target, rho0)
        q, qs = physics.impact_energy(d, scene.target.diameter, scene.impactor.speed, rho0), \
            physics.q_star_d(scene.target.diameter, rho0)
        info.update(impactor_diameter_m=d, Q_J_per_kg=q, QstarD_J_per_kg=qs, Q_over_QstarD=q / qs)
    n = particle_counts(scene)
    info["particles"] = n
    t_nb, auto = _nbody_length(scene)
    st, re = scene.stabilization, scene.reaccumulation
    info["lengths_s"] = {"stabilization": st.time if st.enabled else 0.0, "sph": scene.numerics.end_time,
                         "nbody": t_nb if re.enabled else 0.0, "nbody_automatic": auto and re.enabled}
    info["cost"] = _cost(scene, n, info["lengths_s"])
    info["memory"] = memory(n["total"])
    info["resolution"] = resolution(scene.target.particles)
    warnings = warnings_of(scene)
    if output_check:
        warnings += _output_warning(scene)
    info["warnings"] = warnings
    return info


def _cost(scene, n, lengths) -> dict:
    """The rough cost: CFL steps (dt = C h_min / c, c = sqrt((K + 4/3 mu)/rho0)) times particles
    at :data:`SPH_RATE`; the N-body phase at its largest step (reaccumulation.dt_max). Measured
    runs took 0.5-6 times these steps (fewer once the impactor's particles expand, more with the
    value-to-derivative criterion, numerics.cd > 0, during contact): good to a factor of ~5."""
    from .phases.stabilize import _cache_path

    c, C = _sound_speed(scene), scene.numerics.courant
    h_min = min(h for h in (n["target_h_m"], n["impactor_h_m"]) if h is not None)
    cached = scene.stabilization.enabled and scene.stabilization.cache and os.path.exists(_cache_path(scene))
    stab = 0.0 if cached else lengths["stabilization"] * c / (C * n["target_h_m"]) * n["target"]
    sph_steps = lengths["sph"] * c / (C * h_min)
    sph = sph_steps * n["total"]
    re = scene.reaccumulation
    nb_steps = lengths["nbody"] / re.dt_max if re.enabled else 0.0
    s_nb = nb_steps * n["total"] * NBODY_SECONDS_PER_SPHERE_STEP
    if re.enabled and re.contacts == "granular":
        s_nb = math.nan  # its step follows the contact time (docs/granular.md): not estimated
    total = (stab + sph) / SPH_RATE + (0.0 if math.isnan(s_nb) else s_nb)
    return {"stabilization_particle_steps": stab, "stabilization_cached": bool(cached), "sph_steps": sph_steps,
            "sph_particle_steps": sph, "nbody_steps": nb_steps, "nbody_s": s_nb, "core_hours": total / 3600.0,
            "basis": f"CFL steps x particles at {SPH_RATE:g} particle-steps per core-second (SPH), the N-body "
                     f"phase at dt_max; rough: a factor of ~5"}


def memory(particles: int, ranks=(1, 2)) -> dict:
    """The rough peak memory [bytes] per rank of a run with this many SPH particles on each rank
    count (:data:`MEMORY_DISTRIBUTED_B`): measured on the default scene at 100k particles on 1 and
    2 ranks; for other scenes, sizes and rank counts a guide (the ghosts' share depends on the
    scene and grows with the rank count)."""
    per_rank = {int(p): MEMORY_START_UP_B + particles * (MEMORY_DISTRIBUTED_B / p + MEMORY_REPLICATED_B)
                for p in ranks}
    return {"per_rank_bytes": per_rank,
            "basis": f"{MEMORY_START_UP_B / 1e6:.0f} MB start-up + N x ({MEMORY_DISTRIBUTED_B:g} B / ranks + "
                     f"{MEMORY_REPLICATED_B:g} B) per rank: the fragmentation phase's peak, default scene, 100k "
                     f"particles, 1 and 2 ranks (docs/performance.md, Memory)"}


def _bytes(b) -> str:
    return f"{b / 1e9:.2g} GB" if b >= 1e9 else f"{b / 1e6:.0f} MB"


def resolution_table() -> dict:
    """The measured resolution errors (pyrotsph/data/resolution.json, written by
    ``benchmarks/convergence.py table`` from the convergence study's rows; docs/convergence.md)."""
    import json
    from importlib import resources

    return json.loads(resources.files("pyrotsph").joinpath("data", "resolution.json").read_text())


def resolution(n_target: int, table: dict | None = None) -> dict:
    """What the convergence study measured near this target particle count, case by case: one
    run's error at the finest measured N <= n_target (its bias against the finest N of the study,
    its seed scatter and the reference's noise), and the N each tolerance needs. Measured on two
    scenes only (the default one and the Q*_D case): for another scene a guide, not its error.
    {case: {what, at_N, observables: {key: {error, reference, reference_N, needed}}}}."""
    table = resolution_table() if table is None else table
    out = {}
    for case, c in table["cases"].items():
        obs = {}
        for key, o in c["observables"].items():
            ns = sorted(int(k) for k in o["error"])
            below = [k for k in ns if k <= n_target]
            at = below[-1] if below else None
            beyond = n_target >= o["reference_N"]
            obs[key] = {"error": None if at is None or beyond else o["error"][str(at)], "at_N": at,
                        "beyond_study": beyond, "coarsest_N": ns[0], "checked_up_to_N": ns[-1],
                        "reference": o["reference"], "reference_N": o["reference_N"], "needed": o["needed"]}
        out[case] = {"what": c["what"], "observables": obs}
    return out


def resolution_summary(c: dict) -> str:
    """One case of :func:`resolution` as text: its name, one run's errors at the measured N and
    the N that 10 % in M_LR needs (what ``pyrotsph check`` and the accuracy table print)."""
    name = c["what"].split(" (")[0].removeprefix("the ")
    obs = c["observables"]
    lr = obs.get("M_LR") or next(iter(obs.values()))
    if lr["beyond_study"]:
        text = f"not measured at or beyond the study's finest N ({lr['reference_N'] // 1000}k)"
    elif lr["error"] is None:
        text = f"not measured below the study's coarsest N ({lr['coarsest_N'] // 1000}k)"
    else:
        text = ", ".join(f"{k} {100 * o['error']:.0f} %" for k, o in obs.items() if o["error"] is not None)
        text += f" at {lr['at_N'] // 1000}k"
    need = lr["needed"].get("0.1")
    need = f"N >= {need // 1000}k" if need else f"more than {lr['checked_up_to_N'] // 1000}k"
    return f"{name}: {text} (10 % in M_LR: {need})"


def _resolution_lines(res: dict, n_target: int) -> list[str]:
    lines = [f"  resolution  {resolution_summary(c)}" for c in res.values()]
    if lines:
        lines.insert(0, f"  resolution  one run's error at N = {n_target} as measured on two scenes "
                        "(docs/convergence.md, 'N needed'); for another scene a guide only")
    return lines


def _output_warning(scene) -> list[dict]:
    from .outputs import conflicts

    out = os.path.expanduser(scene.output.dir)
    bad = conflicts(scene) if os.path.isdir(out) else []
    if not bad:
        return []
    return [{"field": "output.dir", "message": f"{out} holds the results of another scene "
             f"({', '.join(f for f, _ in bad)}): a run there is refused (another --out, or --fresh replaces them)"}]


def _length(d) -> str:
    return f"{d / 1e3:.4g} km" if d >= 1e3 else f"{d:.4g} m"


def _core_time(hours) -> str:
    if not hours * 60 >= 1:
        return "under a core-minute"
    return f"~{hours * 60:.2g} core-minutes" if hours < 2 else f"~{hours:.2g} core-hours"


def report(info) -> str:
    """The pre-flight as text (what ``pyrotsph check`` prints)."""
    sc, n, L, c = info["scene"], info["particles"], info["lengths_s"], info["cost"]
    t = sc["target"]
    lines = [f"scene {sc['name']!r}: valid"]
    w = info["omega_over_critical"]
    spin = f"P = {info['period_h']:.3g} h, " if info["period_h"] else "not spinning, "
    lines.append(f"  target    D = {_length(t['diameter'])}, {n['target']} SPH particles"
                 f"{'' if n['target_exact'] else ' (as asked)'}, h = {n['target_h_m']:.3g} m, {spin}"
                 f"omega / omega_crit = {w:.3g}")
    if sc["impactor"] is not None:
        imp = sc["impactor"]
        lines.append(f"  impactor  D = {_length(info['impactor_diameter_m'])}, {n['impactor']} SPH particles, "
                     f"h = {n['impactor_h_m']:.3g} m, {imp['speed']:g} m/s at {imp['angle_deg']:g} deg")
        lines.append(f"  energy    Q = {info['Q_J_per_kg']:.4g} J/kg, Q*_D = {info['QstarD_J_per_kg']:.4g} J/kg: "
                     f"Q/Q*_D = {info['Q_over_QstarD']:.3g}")
    else:
        lines.append("  impactor  none (the target alone)")
    nb = (f"N-body {L['nbody']:.4g} s = {L['nbody'] / 86400:.3g} days"
          f"{' (automatic)' if L['nbody_automatic'] else ''}" if L["nbody"] else "N-body off")
    lines.append(f"  lengths   stabilisation {L['stabilization']:g} s"
                 f"{' (cached)' if c['stabilization_cached'] else ''}, SPH {L['sph']:g} s (to the hand-off), {nb}")
    nb_cost = "not estimated (granular)" if math.isnan(c["nbody_s"]) else f"{c['nbody_s'] / 60:.2g} min"
    lines.append(f"  cost      {_core_time(c['core_hours'])} (set-up aside): SPH ~{c['sph_steps']:.3g} steps x "
                 f"{n['total']} particles, stabilisation {c['stabilization_particle_steps']:.3g} particle-steps, "
                 f"N-body ~{c['nbody_steps']:.3g} steps ({nb_cost}); rough, a factor of ~5")
    mem = info.get("memory")
    if mem:
        per = mem["per_rank_bytes"]
        lines.append("  memory    peak ~" + ", ".join(f"{_bytes(b)} per rank on {p} rank{'s' if p > 1 else ''}"
                                               for p, b in sorted(per.items()))
                     + f" ({_bytes(MEMORY_START_UP_B)} of it the start-up); rough: measured at 100k on the "
                       "default scene")
    lines += _resolution_lines(info.get("resolution") or {}, t["particles"])
    for d in info.get("auto") or []:
        lines.append(f"  auto      {d['field']}: {d['reason']}")
    lines.append(f"  output    {sc['output']['dir']}")
    return "\n".join(lines)
