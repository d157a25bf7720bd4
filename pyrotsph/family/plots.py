"""The PNG plots of an experiment: the SFD with its fit, damage slices, energies, ejecta speeds,
the impact and the N-body phase over time, the largest remnant's shape (granular)."""
from __future__ import annotations

import os

import numpy as np

from .sfd import sfd
from ..engine.sph_output import read_diagnostics, read_snapshot

#: the files write_plots writes (a finished run has each of them; tests/family/test_plots.py);
#: remnant_shape.png only in granular mode (GRANULAR_PLOTS)
PLOTS = ("sfd.png", "damage.png", "energy.png", "ejecta_speed.png", "impact.png", "nbody.png")
GRANULAR_PLOTS = ("remnant_shape.png",)
G = 6.674e-11


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def write_plots(out, frags, results_file, *, fit=None, history=None, members=None):
    """The plots of :data:`PLOTS` in folder ``out``: the SFD with the resolution limit and the
    fit ``fit`` (:class:`pyrotsph.family.SFDFit`), the damage slice, the energies, the ejecta's
    cumulative mass against v / v_esc at the hand-off, the impact over time, the N-body phase
    over time (``history``: name -> array, as reaccumulated.h5 holds it) and, given ``members``
    (x, r of the spheres of the largest aggregate, granular mode), the largest remnant's shape."""
    plt = _plt()
    write_sfd_plot(os.path.join(out, "sfd.png"), frags, fit)
    snap = read_snapshot(results_file, -1, ("x", "D", "e", "h", "type"))
    fig, axs = plt.subplots(1, 2, figsize=(10, 4.5))
    for ax, key, lab in ((axs[0], "D", "damage D"), (axs[1], "e", "specific energy [J/kg]")):
        c = snap[key] if key == "D" else np.log10(np.maximum(snap[key], 1.0))
        sel = _slice(snap)
        lim = {"vmin": 0.0, "vmax": 1.0} if key == "D" else {}  # damage: always the full range
        sc = ax.scatter(snap["x"][sel, 0] / 1e3, snap["x"][sel, 1] / 1e3, c=c[sel], s=4, cmap="inferno", **lim)
        fig.colorbar(sc, ax=ax, label=lab if key == "D" else "log10 " + lab)
        ax.set_aspect("equal")
        ax.set_xlabel("x [km]")
        ax.set_ylabel("y [km]")
        ax.set_title(f"t = {snap['time']:.3g} s, equatorial slice")
    _save(fig, os.path.join(out, "damage.png"), 120)
    del snap  # (the hand-off's whole state: not held through the plots below)
    write_energy_plot(os.path.join(out, "energy.png"), read_diagnostics(results_file))
    write_ejecta_speed_plot(os.path.join(out, "ejecta_speed.png"), results_file)
    write_impact_plot(os.path.join(out, "impact.png"), results_file)
    write_nbody_plot(os.path.join(out, "nbody.png"), history or {})
    if members is not None:
        write_shape_plot(os.path.join(out, "remnant_shape.png"), *members)


def _save(fig, path, dpi=120):
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    _collect()


def _collect():
    """A closed figure is a cycle of objects that holds its artists' data until the collector
    runs: without this, each plot of a 100k run kept 6-20 MB until the analysis ended."""
    import gc

    gc.collect()


#: what a slice plot reads of a snapshot
SLICE_FIELDS = ("x", "v", "D", "h", "type")


def _slice(snap):
    """The particles of the equatorial slice (the impact plane z = 0): within one median
    smoothing length of the target's particles (type 1) of it."""
    if "h" not in snap:
        return np.ones(len(snap["x"]), bool)
    h = snap["h"][snap["type"] == 1] if "type" in snap and np.any(snap["type"] == 1) else snap["h"]
    return np.abs(snap["x"][:, 2]) <= float(np.median(h))


def write_sfd_plot(path, frags, fit=None):
    """N(>=D) with the resolution limit (d_p, the target's particle size, and the fit's d_min)
    and the power-law fit with its slope (or why it is undefined)."""
    plt = _plt()
    s = sfd(frags)
    d, n = np.asarray(s.diameter, float), np.asarray(s.count, float)
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    ax.loglog(d / 1e3, n, drawstyle="steps-post", color="k", label="N(>=D)")
    if fit is not None:
        ax.axvline(fit.particle_diameter / 1e3, color="gray", ls=":", label=f"d_p = {fit.particle_diameter:.3g} m")
        ax.axvline(fit.d_min / 1e3, color="tab:red", ls="--",
                   label=f"resolution limit {fit.multiple:g} d_p = {fit.d_min:.3g} m")
        if fit.defined:
            sel = (d >= fit.d_min) & (d <= fit.d_max)
            b = float(np.mean(np.log10(n[sel]) - fit.slope * np.log10(d[sel])))
            dd = np.array([fit.d_min, fit.d_max])
            ax.loglog(dd / 1e3, 10 ** (b + fit.slope * np.log10(dd)), color="tab:blue", lw=2,
                      label=f"fit: slope {fit.slope:.2f} +- {fit.slope_error:.2f} ({fit.n_sizes} sizes)")
        else:
            ax.text(0.03, 0.03, f"slope undefined: {fit.reason}"[:90], transform=ax.transAxes, fontsize=6, wrap=True)
    ax.set_xlabel("D [km]")
    ax.set_ylabel("N(>=D)")
    ax.set_title("size-frequency distribution")
    ax.legend(fontsize=7)
    _save(fig, path, 120)


def handoff_speeds(results_file) -> tuple[np.ndarray, np.ndarray, float]:
    """(speed / v_esc, mass) of every SPH particle at the hand-off (the last snapshot, with the
    particles removed far away before it at their removal), relative to the centre of mass;
    v_esc = sqrt(2 G M / R_t) of the whole mass M at the target's radius R_t."""
    import h5py

    from ..engine.sph_output import scene_of

    snap = read_snapshot(results_file, -1, ("v", "mass"))
    v, m = snap["v"], snap["mass"]
    with h5py.File(os.fspath(results_file), "r") as f:
        if "escaped" in f and "v" in f["escaped"]:
            v = np.concatenate([v, f["escaped/v"][()]])
            m = np.concatenate([m, f["escaped/mass"][()]])
    R = 0.5 * float(scene_of(results_file)["target"]["diameter"])
    M = float(m.sum())
    vcm = (m[:, None] * v).sum(0) / M
    v_esc = float(np.sqrt(2.0 * G * M / R))
    return np.linalg.norm(v - vcm, axis=1) / v_esc, m, v_esc


def write_ejecta_speed_plot(path, results_file):
    """The cumulative mass fraction with speed above v / v_esc at the hand-off."""
    plt = _plt()
    u, m, v_esc = handoff_speeds(results_file)
    k = np.argsort(u)[::-1]
    cum = np.cumsum(m[k]) / m.sum()
    fig, ax = plt.subplots(figsize=(5.5, 4.2))
    ax.loglog(np.maximum(u[k], 1e-3), cum, drawstyle="steps-post", color="k")
    ax.axvline(1.0, color="tab:red", ls="--", label=f"v_esc = {v_esc:.3g} m/s")
    ax.set_xlabel("speed / v_esc (centre-of-mass frame)")
    ax.set_ylabel("mass fraction faster than v")
    ax.set_title("ejecta speeds at the hand-off")
    ax.legend(fontsize=7)
    _save(fig, path, 120)


def write_impact_plot(path, results_file, panels=4):
    """The impact over time: equatorial slices of up to ``panels`` snapshots (first to last),
    coloured by damage (top row) and by speed (bottom row)."""
    import h5py

    plt = _plt()
    with h5py.File(os.fspath(results_file), "r") as f:
        n = len(f["snapshots"])
    idx = sorted({int(round(k)) for k in np.linspace(0, n - 1, min(panels, n))})
    # one snapshot at a time, and of each only its slice kept: the scales over all of them first
    lim, vmax, slices = 0.0, 0.0, []
    for k in idx:
        s = read_snapshot(results_file, k, SLICE_FIELDS)
        lim = max(lim, float(np.abs(s["x"][:, :2]).max()) / 1e3)
        vmax = max(vmax, float(np.linalg.norm(s["v"], axis=1).max()))
        sel = _slice(s)
        slices.append({"x": s["x"][sel], "D": s["D"][sel], "speed": np.linalg.norm(s["v"][sel], axis=1),
                       "time": s["time"]})
        del s, sel
    vmax = vmax or 1.0
    fig, axs = plt.subplots(2, len(slices), figsize=(3.2 * len(slices) + 1, 6.4), squeeze=False)
    for j, s in enumerate(slices):
        for i, (c, kw, lab) in enumerate(((s["D"], {"vmin": 0.0, "vmax": 1.0, "cmap": "inferno"}, "damage D"),
                                          (s["speed"], {"vmin": 0.0, "vmax": vmax,
                                                        "cmap": "viridis"}, "speed [m/s]"))):
            ax = axs[i, j]
            sc = ax.scatter(s["x"][:, 0] / 1e3, s["x"][:, 1] / 1e3, c=c, s=3, **kw)
            ax.set_xlim(-lim, lim), ax.set_ylim(-lim, lim), ax.set_aspect("equal")
            ax.set_title(f"t = {s['time']:.3g} s", fontsize=8)
            ax.set_xlabel("x [km]", fontsize=7)
            if j == 0:
                ax.set_ylabel("y [km]", fontsize=7)
            if j == len(slices) - 1:
                fig.colorbar(sc, ax=ax, label=lab)
    fig.suptitle("the impact over time: equatorial slices")
    _save(fig, path, 110)


def write_nbody_plot(path, history):
    """The N-body phase over time: the largest body's mass, the mass bound to it and the number
    of bodies left (``history`` columns t, largest_mass, bound_mass, n)."""
    plt = _plt()
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(6, 6), sharex=True)
    t = np.asarray(history.get("t", []), float) / 3600.0
    if len(t):
        ax.plot(t, history["largest_mass"], "k", label="M_LR (largest body)")
        if "bound_mass" in history:
            ax.plot(t, history["bound_mass"], "tab:blue", label="bound to it (two-body energy)")
        if "n" in history:
            ax2.plot(t, history["n"], "tab:red", label="bodies left")
        if "escaped" in history:
            ax2.plot(t, history["escaped"], "tab:gray", ls="--", label="escaped")
        ax.legend(fontsize=7), ax2.legend(fontsize=7)
        ax2.set_yscale("log")
    else:
        ax.text(0.5, 0.5, "no N-body phase (reaccumulation.enabled = false)", ha="center", transform=ax.transAxes)
    ax.set_ylabel("mass [kg]")
    ax2.set_ylabel("number")
    ax2.set_xlabel("t [h] since the hand-off")
    ax.set_title("the N-body phase over time")
    _save(fig, path, 120)


def write_shape_plot(path, x, r):
    """The largest remnant's shape (granular mode): its spheres ``x`` (N, 3) [m], radii ``r``,
    about their centre, in the planes of its principal axes (largest first)."""
    plt = _plt()
    from matplotlib.patches import Circle

    x = np.asarray(x, float) - np.asarray(x, float).mean(0)
    w, vec = np.linalg.eigh(x.T @ x)
    y = x @ vec[:, ::-1]  # along the principal axes, longest first
    fig, axs = plt.subplots(1, 3, figsize=(11, 4))
    lim = float(np.abs(y).max() + np.max(r)) / 1e3
    for ax, (a, b) in zip(axs, ((0, 1), (0, 2), (1, 2))):
        for p, rr in zip(y, r):
            ax.add_patch(Circle((p[a] / 1e3, p[b] / 1e3), rr / 1e3, alpha=0.5, color="tab:brown"))
        ax.set_xlim(-lim, lim), ax.set_ylim(-lim, lim), ax.set_aspect("equal")
        ax.set_xlabel(f"axis {a + 1} [km]"), ax.set_ylabel(f"axis {b + 1} [km]")
    ext = 2 * np.abs(y).max(0) + 2 * np.max(r)
    fig.suptitle(f"largest remnant: {len(y)} spheres, extents {ext[0]:.3g} x {ext[1]:.3g} x {ext[2]:.3g} m")
    _save(fig, path, 110)


def write_energy_plot(path, d):
    """Energies of the SPH phase (kinetic, internal, potential, removed, total = live + removed)
    and the relative error of the total, (E - E0) / |E0| (with and without the removed particles)."""
    plt = _plt()

    t = d["time"]
    live = d["kinetic_energy"] + d["internal_energy"] + d["potential_energy"]
    total = d["total_energy"] if "total_energy" in d else live
    removed = total - live
    fig, (ax, ax2) = plt.subplots(2, 1, figsize=(6, 6.5), sharex=True, height_ratios=(3, 2))
    for k in ("kinetic_energy", "internal_energy", "potential_energy"):
        ax.plot(t, d[k], label=k.replace("_", " "))
    ax.plot(t, removed, label="removed far away (at removal)")
    ax.plot(t, total, "k", lw=2, label="total (live + removed)")
    ax.set_ylabel("J")
    ax.legend(fontsize=8)
    ax.set_title("energy budget of the SPH phase")
    ax2.plot(t, (total - total[0]) / abs(total[0]), "k", lw=2, label="total (live + removed)")
    ax2.plot(t, (live - live[0]) / abs(live[0]), "--", color="gray", label="live only")
    ax2.axhline(0.0, color="k", lw=0.5)
    ax2.set_xlabel("t [s]")
    ax2.set_ylabel("(E - E0) / |E0|")
    ax2.legend(fontsize=8)
    _save(fig, path, 120)
