"""The method's figures from a campaign table (rows of :func:`pyrotsph.studies.campaign.aggregate`):

    sfd_D<D>km.png           SFDs of each impact, rotating over still (Figs. 2-3)
    mu_ej_D<D>km.png         M_ej(P) / M_ej(inf) against the impact angle, a panel per energy (Fig. 4)
    spin_change_D<D>km.png   the largest remnant's Delta omega against P / P_crit (Fig. 6)
    gamma_D<D>km.png         the effectivity gamma (Eq. 23) against P / P_crit (Fig. 7)
    angle_average_D<D>km.png <Delta omega> and <mu_ej> over angles with |sin 2 phi| weights
                             (Eq. 24, Fig. 8); the numbers also in angle_average_D<D>km.csv

Only finished rows with finite values are drawn; an angle average uses the angles with a finite
value at that period and energy (weights renormalised by :func:`pyrotsph.family.angle_average`).
"""
from __future__ import annotations

import csv
import math
import os

import numpy as np

from ... import family


def _finite(x):
    try:
        return math.isfinite(float(x))
    except (TypeError, ValueError):
        return False


def _groups(rows):
    """{target diameter: {energy key: [rows]}}, energy = (impactor diameter, speed)."""
    out = {}
    for r in rows:
        if r["status"] != "done":
            continue
        e = (round(float(r["impactor_diameter_m"]), 1), round(float(r["speed_m_s"]), 1))
        out.setdefault(float(r["target_diameter_m"]), {}).setdefault(e, []).append(r)
    return out


def _elabel(rows):
    r = rows[0]
    return f"d_imp = {r['impactor_diameter_m']:.0f} m, Q/Q*_D = {r['q_ratio']:.2g}"


def _plabel(r):
    return "still" if not np.isfinite(r["period_over_pcrit"]) else f"P = {r['period_over_pcrit']:.3g} P_crit"


def _panels(plt, n):
    fig, axs = plt.subplots(1, n, figsize=(4.2 * n, 3.8), squeeze=False)
    return fig, axs[0]


def _save(fig, path, paths):
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    paths.append(path)


def write_campaign_plots(rows, sfds, folder):
    """Write the PNGs (and angle_average_*.csv) into ``folder``; returns the paths written."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(folder, exist_ok=True)
    paths = []
    for D, energies in sorted(_groups(rows).items()):
        tag = f"D{D / 1e3:g}km"
        ekeys = sorted(energies)
        _sfd_figure(plt, energies, ekeys, sfds, os.path.join(folder, f"sfd_{tag}.png"), paths)
        _mu_ej_figure(plt, energies, ekeys, os.path.join(folder, f"mu_ej_{tag}.png"), paths)
        for col, ylabel, name in (("delta_omega_rad_s", "Delta omega [rad/s]", "spin_change"),
                                  ("gamma", "gamma (Eq. 23)", "gamma")):
            _trend_figure(plt, energies, ekeys, col, ylabel, os.path.join(folder, f"{name}_{tag}.png"), paths)
        _angle_average_figure(plt, energies, ekeys, folder, tag, paths)
    return paths


def _sfd_figure(plt, energies, ekeys, sfds, path, paths):
    """Figs. 2-3: one panel per (energy, angle); still in black, rotating coloured by period."""
    from matplotlib.ticker import NullFormatter

    angles = sorted({float(r["angle_deg"]) for e in ekeys for r in energies[e]})
    fig, axs = plt.subplots(len(ekeys), len(angles), figsize=(3.2 * len(angles), 2.8 * len(ekeys)),
                            squeeze=False)
    for i, e in enumerate(ekeys):
        for j, a in enumerate(angles):
            ax = axs[i, j]
            sel = sorted((r for r in energies[e] if float(r["angle_deg"]) == a),
                         key=lambda r: -float(r["period_over_pcrit"]))
            for r in sel:
                d = np.asarray(sfds.get(r["id"], []), dtype=float)
                if len(d) == 0:
                    continue
                s = family.sfd(d)
                still = not np.isfinite(r["period_over_pcrit"])
                ax.loglog(s.diameter / 1e3, s.count, drawstyle="steps-post", color="k" if still else None,
                          lw=1.6 if still else 1.0, label=_plabel(r))
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_title(f"phi = {a:g} deg, d = {e[0]:.0f} m", fontsize=8)
            ax.set_xlabel("D [km]", fontsize=8)
            ax.set_ylabel("N(>D)", fontsize=8)
            if i == 0 and j == len(angles) - 1:
                ax.legend(fontsize=6)
    _save(fig, path, paths)
    plt.close(fig)


def _mu_ej_figure(plt, energies, ekeys, path, paths):
    """Fig. 4: mu_ej against the impact angle, a line per period."""
    fig, axs = _panels(plt, len(ekeys))
    for ax, e in zip(axs, ekeys):
        rot = [r for r in energies[e] if np.isfinite(r["period_over_pcrit"]) and _finite(r["mu_ej"])]
        for p in sorted({r["period_over_pcrit"] for r in rot}):
            sel = sorted((r for r in rot if r["period_over_pcrit"] == p), key=lambda r: r["angle_deg"])
            ax.plot([r["angle_deg"] for r in sel], [r["mu_ej"] for r in sel], "o-", label=f"{p:.3g} P_crit")
        ax.axhline(1.0, color="0.6", lw=0.8)
        ax.set_xlabel("impact angle [deg]")
        ax.set_ylabel("M_ej(P) / M_ej(inf)")
        ax.set_title(_elabel(energies[e]), fontsize=9)
        if rot:
            ax.legend(fontsize=7)
    _save(fig, path, paths)
    plt.close(fig)


def _trend_figure(plt, energies, ekeys, col, ylabel, path, paths):
    """Figs. 6-7: column ``col`` (Delta omega, gamma) against P / P_crit, a line per angle."""
    fig, axs = _panels(plt, len(ekeys))
    for ax, e in zip(axs, ekeys):
        rot = [r for r in energies[e] if np.isfinite(r["period_over_pcrit"]) and _finite(r[col])]
        for a in sorted({r["angle_deg"] for r in rot}):
            sel = sorted((r for r in rot if r["angle_deg"] == a), key=lambda r: r["period_over_pcrit"])
            ax.plot([r["period_over_pcrit"] for r in sel], [r[col] for r in sel], "o-",
                    label=f"{a:g} deg")
        ax.axhline(0.0, color="0.6", lw=0.8)
        ax.set_xscale("log")
        ax.set_xlabel("P / P_crit")
        ax.set_ylabel(ylabel)
        ax.set_title(_elabel(energies[e]), fontsize=9)
        if rot:
            ax.legend(fontsize=7)
    _save(fig, path, paths)
    plt.close(fig)


def _angle_average_figure(plt, energies, ekeys, folder, tag, paths):
    """Fig. 8: angle averages (Eq. 24) against P / P_crit, a line per energy; the numbers also
    in angle_average_<tag>.csv."""
    avg_rows = []
    fig, axs = _panels(plt, 2)
    for e in ekeys:
        rot = [r for r in energies[e] if np.isfinite(r["period_over_pcrit"])]
        for ax, col in zip(axs, ("delta_omega_rad_s", "mu_ej")):
            xs, ys = [], []
            for p in sorted({r["period_over_pcrit"] for r in rot}):
                sel = [r for r in rot if r["period_over_pcrit"] == p and _finite(r[col])]
                ang = [r["angle_deg"] for r in sel]
                if not sel or not np.any(np.abs(np.sin(2 * np.radians(ang))) > 1e-12):
                    continue
                avg = family.angle_average(ang, [r[col] for r in sel])
                xs.append(p)
                ys.append(avg)
                avg_rows.append({"impactor_diameter_m": e[0], "speed_m_s": e[1],
                                 "q_ratio": energies[e][0]["q_ratio"], "period_over_pcrit": p,
                                 "quantity": col, "angle_average": avg, "angles": len(sel)})
            if xs:
                ax.plot(xs, ys, "o-", label=_elabel(energies[e]))
    for ax, ylabel in zip(axs, ("<Delta omega> [rad/s]", "<M_ej(P) / M_ej(inf)>")):
        ax.set_xscale("log")
        ax.set_xlabel("P / P_crit")
        ax.set_ylabel(ylabel)
        ax.axhline(0.0 if "omega" in ylabel else 1.0, color="0.6", lw=0.8)
        if avg_rows:
            ax.legend(fontsize=7)
    axs[0].set_title("angle average, |sin 2 phi| weights (Eq. 24)", fontsize=9)
    _save(fig, os.path.join(folder, f"angle_average_{tag}.png"), paths)
    plt.close(fig)
    p = os.path.join(folder, f"angle_average_{tag}.csv")
    with open(p, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["impactor_diameter_m", "speed_m_s", "q_ratio", "period_over_pcrit",
                                          "quantity", "angle_average", "angles"])
        w.writeheader()
        w.writerows(avg_rows)
    paths.append(p)
