"""The PNG plots of an experiment: size-frequency distribution, damage and energy slices, energies."""
from __future__ import annotations

import os

import numpy as np

from .sfd import sfd
from ..engine.sph_output import read_diagnostics, read_snapshot

#: the files write_plots writes (a finished run has each of them; tests/family/test_plots.py)
PLOTS = ("sfd.png", "damage.png", "energy.png")


def write_plots(out, frags, results_file):
    """The plots of :data:`PLOTS` (sfd.png, damage.png, energy.png) in folder ``out``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = sfd(frags)
    fig, ax = plt.subplots(figsize=(5, 4))
    ax.loglog(np.asarray(s.diameter) / 1e3, s.count, drawstyle="steps-post")
    ax.set_xlabel("D [km]")
    ax.set_ylabel("N(>D)")
    ax.set_title("size-frequency distribution")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "sfd.png"), dpi=120)
    plt.close(fig)
    snap = read_snapshot(results_file, -1)
    fig, axs = plt.subplots(1, 2, figsize=(10, 4.5))
    for ax, key, lab in ((axs[0], "D", "damage D"), (axs[1], "e", "specific energy [J/kg]")):
        c = snap[key] if key == "D" else np.log10(np.maximum(snap[key], 1.0))
        sel = np.abs(snap["x"][:, 2]) < 0.5 * np.std(snap["x"][:, 2]) + 1e-9
        lim = {"vmin": 0.0, "vmax": 1.0} if key == "D" else {}  # damage: always the full range
        sc = ax.scatter(snap["x"][sel, 0] / 1e3, snap["x"][sel, 1] / 1e3, c=c[sel], s=4, cmap="inferno", **lim)
        fig.colorbar(sc, ax=ax, label=lab if key == "D" else "log10 " + lab)
        ax.set_aspect("equal")
        ax.set_xlabel("x [km]")
        ax.set_ylabel("y [km]")
        ax.set_title(f"t = {snap['time']:.3g} s, equatorial slice")
    fig.tight_layout()
    fig.savefig(os.path.join(out, "damage.png"), dpi=120)
    plt.close(fig)
    write_energy_plot(os.path.join(out, "energy.png"), read_diagnostics(results_file))


def write_energy_plot(path, d):
    """Energies of the SPH phase (kinetic, internal, potential, removed, total = live + removed)
    and the relative error of the total, (E - E0) / |E0| (with and without the removed particles)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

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
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)
