"""Conservation budgets: total energy, momentum and angular momentum of every phase, with what
left the live set counted (particles removed far away in the SPH phase, vapour at the hand-off,
escaping spheres in the N-body phase). Pure functions of numpy arrays, SI units (J, kg m/s,
kg m^2/s, angular momentum about the origin of the inertial frame).

    row = budgets.totals(live, budgets.removed_totals(run.escaped))
    err = budgets.phase_errors(read_diagnostics("out/fragmentation.h5"))
    d["conservation"] = budgets.summary(read_diagnostics("out/fragmentation.h5"), sph, handoff, nbody_result)

A particle removed at 6 target radii takes its kinetic and internal energy, momentum and angular
momentum with it, and also its gravitational potential energy with respect to everything left
(the live potential energy no longer contains those pairs): :func:`removal_potential` gives it
at the moment of removal, so live + removed is what an uninterrupted run would conserve.
See docs/output.md.
"""
from __future__ import annotations


import numpy as np

from .physics import G as G_SI

#: an error above this fraction is worth a warning in the log
WARN_THRESHOLD = 0.05


def kinetic_energy(m, v) -> float:
    """sum m v^2 / 2 [J]."""
    v = np.asarray(v, float).reshape(-1, 3)
    return 0.5 * float(np.sum(np.asarray(m, float) * np.einsum("ij,ij->i", v, v)))


def momentum(m, v) -> np.ndarray:
    return (np.asarray(m, float)[:, None] * np.asarray(v, float).reshape(-1, 3)).sum(0)


def angular_momentum(m, x, v) -> np.ndarray:
    """Orbital angular momentum about the origin [kg m^2/s]."""
    x = np.asarray(x, float).reshape(-1, 3)
    return (np.asarray(m, float)[:, None] * np.cross(x, np.asarray(v, float).reshape(-1, 3))).sum(0)


def removal_potential(x_rem, m_rem, x_live, m_live, soft=None, G=G_SI) -> np.ndarray:
    """Per removed particle [J]: its share of the gravitational potential energy that leaves the
    live total when the particles ``rem`` are taken out, - G m_i (sum_live m_j / r_ij + 1/2
    sum_rem m_k / r_ik), Newtonian with r at least ``soft`` (per removed particle [m], e.g. its
    h: only near neighbours feel the softening, and they hold a negligible share)."""
    x_rem = np.asarray(x_rem, float).reshape(-1, 3)
    m_rem = np.asarray(m_rem, float).reshape(-1)
    out = np.zeros(len(m_rem))
    soft = np.zeros(len(m_rem)) if soft is None else np.broadcast_to(np.asarray(soft, float), (len(m_rem),))
    for src, w in ((np.asarray(x_live, float).reshape(-1, 3), np.asarray(m_live, float).reshape(-1)),
                   (x_rem, 0.5 * m_rem)):
        if not len(src):
            continue
        # b removed particles at a time against all sources, in two (b, n) arrays of at most 1 MB
        # worked in place (a (64, n, 3) difference and its four (64, n) follow-ups were up to
        # 180 MB on every rank at 50k live particles; blocks of 8 MB set the 100k phase's peak)
        b = max(1, min(64, 125_000 // len(src)))
        for k in range(0, len(m_rem), b):
            d = np.zeros((min(b, len(x_rem) - k), len(src)))
            for c in range(3):  # |x_i - x_j|^2 summed as norm() sums it: x, then y, then z
                t = x_rem[k:k + b, c, None] - src[None, :, c]
                t *= t
                d += t
            np.sqrt(d, out=d)
            np.maximum(d, soft[k:k + b, None], out=d)
            np.divide(1.0, d, out=d, where=d > 0)  # a particle and itself (d = 0): no pair
            out[k:k + b] += d @ w
    return -G * m_rem * out


def removed_totals(records) -> dict:
    """What the removed particles carried at removal: records are dicts with ``mass``, ``x``,
    ``v``, ``e`` [J/kg] and optionally ``pe`` [J] (:func:`removal_potential`) per particle."""
    out = {"mass": 0.0, "kinetic_energy": 0.0, "internal_energy": 0.0, "potential_energy": 0.0,
           "momentum": np.zeros(3), "angular_momentum": np.zeros(3), "count": 0}
    for r in records:
        m = np.asarray(r["mass"], float)
        out["mass"] += float(m.sum())
        out["count"] += len(m)
        out["kinetic_energy"] += kinetic_energy(m, r["v"])
        out["internal_energy"] += float(np.sum(m * np.asarray(r["e"], float)))
        out["potential_energy"] += float(np.sum(r["pe"])) if "pe" in r else 0.0
        out["momentum"] = out["momentum"] + momentum(m, r["v"])
        out["angular_momentum"] = out["angular_momentum"] + angular_momentum(m, r["x"], r["v"])
    return out


def totals(live: dict, removed: dict) -> dict:
    """Diagnostics columns of live + removed. live: kinetic_energy, internal_energy,
    potential_energy [J], momentum, angular_momentum; removed: :func:`removed_totals`."""
    return {"removed_kinetic_energy": removed["kinetic_energy"],
            "removed_internal_energy": removed["internal_energy"],
            "removed_potential_energy": removed["potential_energy"],
            "removed_momentum": np.asarray(removed["momentum"], float),
            "removed_angular_momentum": np.asarray(removed["angular_momentum"], float),
            "total_energy": (live["kinetic_energy"] + live["internal_energy"] + live["potential_energy"]
                             + removed["kinetic_energy"] + removed["internal_energy"]
                             + removed["potential_energy"]),
            "total_momentum": np.asarray(live["momentum"], float) + removed["momentum"],
            "total_angular_momentum": np.asarray(live["angular_momentum"], float) + removed["angular_momentum"]}


def _vec_error(P, scale):
    P = np.asarray(P, float).reshape(len(P), -1)
    return np.linalg.norm(P - P[0], axis=1) / scale


def phase_errors(diag: dict, *, removed=True) -> dict:
    """Largest and final errors of a phase's diagnostics (arrays by row).

    energy: (E - E0) / |E0| with E = total_energy (live + removed; ``removed=False``: the live
    kinetic + internal + potential energy only, as before the budgets counted removed particles).
    momentum / angular momentum: |P - P0| / scale, the scale from the first row's
    ``momentum_scale`` (sum m |v|) / ``angular_momentum_scale`` (sum m |x x v|) columns, or the
    largest |P| of the phase for files written without them."""
    t = np.asarray(diag["time"], float)
    if removed and "total_energy" in diag:
        E = np.asarray(diag["total_energy"], float)
        P, L = diag["total_momentum"], diag["total_angular_momentum"]
    else:
        E = (np.asarray(diag["kinetic_energy"], float) + np.asarray(diag["internal_energy"], float)
             + np.asarray(diag["potential_energy"], float))
        P, L = diag["momentum"], diag["angular_momentum"]
    out = {}
    rel = (E - E[0]) / abs(E[0]) if E[0] != 0 else np.zeros_like(E)
    k = int(np.argmax(np.abs(rel)))
    out["energy"] = {"initial": float(E[0]), "max_rel_error": float(rel[k]), "at_time": float(t[k]),
                     "end_rel_error": float(rel[-1])}
    for name, V, sk in (("momentum", P, "momentum_scale"), ("angular_momentum", L, "angular_momentum_scale")):
        V = np.asarray(V, float).reshape(len(t), -1)
        scale = float(np.asarray(diag[sk])[0]) if sk in diag else float(np.max(np.linalg.norm(V, axis=1)))
        err = _vec_error(V, scale if scale > 0 else 1.0)
        k = int(np.argmax(err))
        out[name] = {"scale": scale, "max_rel_error": float(err[k]), "at_time": float(t[k]),
                     "end_rel_error": float(err[-1])}
    return out


def handoff_budget(sph: dict, handoff) -> dict:
    """SPH state (live + removed far away: x, v, m, e) -> spheres + vapour removed at the hand-off.

    Kinetic energy, momentum and angular momentum are carried over exactly (same positions and
    velocities, spins zero); the internal energy sum m e is dropped by construction (hard spheres
    have none) and reported as ``internal_energy_dropped`` [J] and as a fraction of the total
    kinetic + internal energy."""
    m, x, v = np.asarray(sph["m"], float), sph["x"], sph["v"]
    ke0, ie0 = kinetic_energy(m, v), float(np.sum(m * np.asarray(sph["e"], float)))
    P0, L0 = momentum(m, v), angular_momentum(m, x, v)
    s, rem = handoff.spheres, handoff.removed
    gone = rem.index
    ke1 = kinetic_energy(s.m, s.v) + (kinetic_energy(m[gone], np.asarray(v)[gone]) if len(gone) else 0.0)
    ke1 += 0.5 * float(np.sum(0.4 * s.m * s.r**2 * np.einsum("ij,ij->i", s.omega, s.omega)))
    P1 = s.momentum + rem.momentum
    L1 = s.angular_momentum() + rem.angular_momentum
    pscale = float(np.sum(m * np.linalg.norm(v, axis=1))) or 1.0
    lscale = float(np.sum(m * np.linalg.norm(np.cross(x, v), axis=1))) or 1.0
    return {"kinetic_energy_before": ke0, "kinetic_energy_after": ke1,
            "internal_energy_dropped": ie0, "internal_energy_dropped_fraction": ie0 / (ke0 + ie0) if ke0 + ie0 else 0.0,
            "kinetic_energy_rel_change": (ke1 - ke0) / ke0 if ke0 else 0.0,
            "momentum_rel_error": float(np.linalg.norm(P1 - P0)) / pscale,
            "angular_momentum_rel_error": float(np.linalg.norm(L1 - L0)) / lscale,
            "mass_budget_error": handoff.mass_budget_error}


def nbody_budget(initial, final, escaped=None) -> dict:
    """Spheres at the start of the N-body phase -> survivors + escaped (state at escape).
    Momentum and angular momentum (orbital + spin) are conserved by gravity, merges and bounces;
    the kinetic energy is not (inelastic bounces and merges dissipate it by design)."""
    parts = [final] + ([escaped] if escaped is not None and len(escaped) else [])
    P1 = sum(p.momentum for p in parts)
    L1 = sum(p.angular_momentum() for p in parts)
    ke = lambda p: kinetic_energy(p.m, p.v) + 0.5 * float(np.sum(0.4 * p.m * p.r**2 * np.einsum("ij,ij->i", p.omega, p.omega)))
    pscale = float(np.sum(initial.m * np.linalg.norm(initial.v, axis=1))) or 1.0
    lscale = float(np.sum(initial.m * np.linalg.norm(np.cross(initial.x, initial.v), axis=1))) or 1.0
    k0, k1 = ke(initial), sum(ke(p) for p in parts)
    return {"momentum_rel_error": float(np.linalg.norm(P1 - initial.momentum)) / pscale,
            "angular_momentum_rel_error": float(np.linalg.norm(L1 - initial.angular_momentum())) / lscale,
            "kinetic_energy_before": k0, "kinetic_energy_after": k1,
            "kinetic_energy_dissipated_fraction": (k0 - k1) / k0 if k0 else 0.0}


def summary(diag, sph: dict | None = None, handoff=None, nbody=None, *, threshold=WARN_THRESHOLD,
            warn=None, handoff_block: dict | None = None) -> dict:
    """The ``conservation`` block of summary.json: the largest energy, momentum and angular
    momentum errors of each phase (fragmentation: live + removed; hand-off; reaccumulation).
    handoff_block: :func:`handoff_budget`'s result, computed before (then sph is not needed).

    diag: the fragmentation diagnostics (dict of arrays, as
    :func:`pyrotsph.engine.sph_output.read_diagnostics` returns them);
    sph: the SPH state handed off (x, v, m, e; removed particles included); handoff: the
    :class:`pyrotsph.phases.handoff.Handoff`; nbody: the ReaccumulationResult. warn(msg) is called for
    every error above ``threshold``."""
    out = {"fragmentation": phase_errors(diag),
           "fragmentation_without_removed": {"energy": phase_errors(diag, removed=False)["energy"]},
           "threshold": threshold}
    if handoff_block is not None:
        out["handoff"] = handoff_block
    elif sph is not None and handoff is not None:
        out["handoff"] = handoff_budget(sph, handoff)
    if nbody is not None:
        out["reaccumulation"] = nbody_budget(handoff.spheres, nbody.spheres,
                                             nbody.escaped.spheres() if len(nbody.escaped) else None)
    warnings = []
    fr = out["fragmentation"]
    for k in ("energy", "momentum", "angular_momentum"):
        e = fr[k]["max_rel_error"]
        if abs(e) > threshold:
            warnings.append(f"fragmentation: the {k.replace('_', ' ')} error reached {e:+.3g} at "
                            f"t = {fr[k]['at_time']:.3g} s (threshold {threshold:g})")
    for ph in ("handoff", "reaccumulation"):
        for k in ("momentum_rel_error", "angular_momentum_rel_error"):
            if ph in out and abs(out[ph][k]) > threshold:
                warnings.append(f"{ph}: {k.replace('_', ' ')} {out[ph][k]:.3g} (threshold {threshold:g})")
    out["warnings"] = warnings
    if warn is not None:
        for w in warnings:
            warn(f"WARNING: {w}")
    # a "*" matches any part of a dotted key (fnmatch); summary.json prefixes them "conservation."
    out["units"] = {"*.energy.initial": "J", "*_energy_before": "J", "*_energy_after": "J", "*_energy_dropped": "J",
                    "*_fraction": "1", "*rel_error": "1", "*rel_change": "1", "*.at_time": "s", "threshold": "1",
                    "*.momentum.scale": "kg m/s", "*.angular_momentum.scale": "kg m^2/s", "*mass_budget_error": "1"}
    return out
