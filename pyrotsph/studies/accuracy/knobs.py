"""What the harness varies and what it measures: the reference's numerics (:data:`STRICT`), the
knobs (:data:`KNOBS`, the presets among them) and their :data:`PAIRS`, the observables' errors
(:data:`ERRORS`) and the columns of the table (:data:`COLUMNS`); scene-dict helpers."""
from __future__ import annotations

import json

from ...scene import SceneError, scene_from_dict

# the reference's numerics: tighter than the defaults where the budget allows (gravity exact to
# the tree's best, time step 0.2 of Courant's, N-body step factor 0.1)
STRICT = {"numerics.theta": 0.5, "numerics.gravity_order": 3, "numerics.gravity_reuse": 0.0,
          "numerics.courant": 0.2, "reaccumulation.dt_factor": 0.1}


def _scale(field, factor, integer=False):
    def f(ref):
        v = _get(ref, field) * factor
        return {field: int(round(v)) if integer else v}
    return f


#: knob -> [(label, overrides or a function of the reference's scene dict -> overrides)]
KNOBS = {  # in the order of the plan: the first variant of every knob, then the others
    # other flaw seeds: the run-to-run noise of the observables (the floor below which a knob
    # "changes nothing" in a single run)
    "seed": [("flaw seed" if k == 1 else f"flaw seed +{k}", (lambda k: lambda ref: {"numerics.seed": _get(ref, "numerics.seed") + k})(k))
             for k in (1, 2, 3)],
    "N": [("N/2", _scale("target.particles", 0.5, True)), ("N/4", _scale("target.particles", 0.25, True))],
    "gravity": [("no SPH gravity", {"numerics.gravity": False})],
    # numerics.auto: what it switches off on this scene (scene.auto_decisions)
    "auto": [("auto", lambda ref: _auto_overrides(ref))],
    "courant": [("C=0.4", {"numerics.courant": 0.4}), ("C=0.3", {"numerics.courant": 0.3})],
    "cd": [("Cd=0", {"numerics.cd": 0.0}), ("Cd=1", {"numerics.cd": 1.0})],
    "reuse": [("reuse 2 s", {"numerics.gravity_reuse": 2.0}), ("reuse 0.5 s", {"numerics.gravity_reuse": 0.5})],
    "theta": [("theta=1", {"numerics.theta": 1.0})],
    "correction": [("no correction", {"numerics.correction": False})],
    "evolve_h": [("h const", {"numerics.evolve_h": False})],
    "hooke_rotation": [("no Jaumann", {"numerics.hooke_rotation": False})],
    "energy": [("E standard", lambda ref: {"numerics.energy": "compatible" if _get(ref, "numerics.energy") == "standard"
                                           else "standard"})],
    "handoff": [("hand-off x0.6", _scale("numerics.end_time", 0.6)), ("hand-off x1.5", _scale("numerics.end_time", 1.5))],
    "merging": [("f_v=1", {"reaccumulation.merge_speed_factor": 1.0}),
                ("f_w=0.5", {"reaccumulation.merge_spin_factor": 0.5})],
    "nbody_dt": [("N-body dt x4", _scale("reaccumulation.dt_factor", 4.0))],
    "order": [("monopole", {"numerics.gravity_order": 0})],
    "divergence": [("div=0.005", {"numerics.courant_divergence": 0.005})],
    "scales": [("s_S x10", _scale("numerics.scale_S", 10.0))],
    "astress": [("astress 0.3", {"numerics.astress": 0.3})],
    "balsara": [("Balsara", {"numerics.balsara": True})],
    # the named presets (scene.PRESETS), every value of the preset forced onto the reference
    "preset": [(f"preset {name}", (lambda name: lambda ref: _preset_overrides(name))(name))
               for name in ("fast", "balanced", "accurate")],
}
#: pairs of knobs that interact: (label, [knob variant labels whose overrides are combined])
PAIRS = [("C=0.4 + reuse 2 s", ["C=0.4", "reuse 2 s"]),
         ("N/2 + C=0.4", ["N/2", "C=0.4"]),
         ("no SPH gravity + hand-off x1.5", ["no SPH gravity", "hand-off x1.5"]),
         ("theta=1 + monopole", ["theta=1", "monopole"]),
         ("Cd=0 + no SPH gravity", ["Cd=0", "no SPH gravity"])]
DEFAULT_KNOBS = ["scene"] + [k for k in KNOBS if k != "preset"]  # presets: --knobs preset, once defined

#: observable -> (how its error against the reference is measured, unit of the error)
ERRORS = {
    "lr_mass_fraction": ("|f - f_ref|, f = M_LR/M_tot", "1"),
    "ejected_mass": ("|M_ej - M_ej,ref| / M_ej,ref, M_ej = all fragments but the largest (Eq. 22)", "1"),
    "mu_ej": ("|mu - mu_ref| / mu_ref (runs with a still twin)", "1"),
    "delta_omega": ("|dw - dw_ref| / w_0, dw the largest remnant's spin change, w_0 the target's spin", "1"),
    "gamma": ("|gamma - gamma_ref|", "1"),
    "largest10": ("rms over k <= 10 of ln(D_k / D_k,ref), the k-th largest fragment's diameter", "1"),
    "sfd_slope": ("|q - q_ref|, q the SFD's slope (summary.json sfd.fit: pyrotsph.family.sfd_fit)", "1"),
    "handoff_damage": ("|<D>_m - <D>_m,ref|, the mass-weighted mean damage at the hand-off", "1"),
    "handoff_speed": ("|v_rms - v_rms,ref| / v_rms,ref, mass-weighted rms speed at the hand-off", "1"),
    "handoff_energy": ("|<e>_m - <e>_m,ref| / <e>_m,ref, mass-weighted specific internal energy", "1"),
    "energy_budget": ("|max relative energy error of the fragmentation phase| (own budget, not vs ref)", "1"),
    "momentum_budget": ("|max relative momentum error of the fragmentation phase| (own budget)", "1"),
    "angular_momentum_budget": ("|max relative angular-momentum error of the fragmentation phase| (own)", "1"),
}
#: observables shown in the figures
PLOTTED = ("lr_mass_fraction", "ejected_mass", "delta_omega", "gamma", "largest10", "handoff_damage",
           "handoff_speed", "mu_ej")
#: columns of a row (accuracy.json "rows", accuracy.h5 /table) -> unit
COLUMNS = {
    "id": "", "label": "", "knob": "", "role": "", "status": "", "overrides": "", "particles": "1",
    # observables
    "lr_mass_fraction": "1", "ejected_mass": "kg", "mu_ej": "1", "delta_omega": "rad/s", "gamma": "1",
    "largest10": "m", "sfd_slope": "1", "n_fragments": "1", "handoff_damage": "1", "handoff_speed": "m/s",
    "handoff_energy": "J/kg", "energy_budget": "1", "momentum_budget": "1", "angular_momentum_budget": "1",
    # cost
    "cost_s": "s", "wall_s": "s", "wall_stabilization_s": "s", "wall_fragmentation_s": "s", "wall_nbody_s": "s",
    "cpu_s": "s", "peak_rss_mb": "MB", "sph_steps": "1", "nbody_steps": "1",
    # errors against the reference (ERRORS)
    **{f"err_{k}": "1" for k in ERRORS},
}
FILENAME = "accuracy.json"


def _auto_overrides(ref):
    from ...scene import auto_decisions

    sc = scene_from_dict(json.loads(json.dumps(ref)))
    o = {d["field"]: (None if d["value"] == "off" else d["value"]) for d in auto_decisions(sc) if d["value"] is not None}
    return {**o, "numerics.auto": True}


def _preset_overrides(name):
    from ...scene import PRESETS

    if name not in PRESETS:
        raise SceneError(f"--knobs preset: no preset {name!r} in scene.PRESETS")
    return {f"{sec}.{k}": v for sec, tab in PRESETS[name].items() for k, v in tab.items()}


def _get(d, dotted):
    sec, key = dotted.split(".")
    return d[sec][key] if key in d.get(sec, {}) else getattr(_defaults()[sec], key)


def _defaults():
    from ...scene import Scene

    s = Scene()
    return {"numerics": s.numerics, "reaccumulation": s.reaccumulation, "target": s.target,
            "impactor": s.impactor, "stabilization": s.stabilization, "output": s.output}


def _set(d, dotted, value):
    sec, key = dotted.split(".")
    if value is None:
        d.setdefault(sec, {}).pop(key, None)
    else:
        d.setdefault(sec, {})[key] = value
    if dotted == "numerics.energy" and value == "compatible":
        d["numerics"]["scheme"] = "leapfrog"  # the compatible scheme needs kick-drift-kick

