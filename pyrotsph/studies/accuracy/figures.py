"""The figures: the Pareto front of cost against error per observable, and the convergence in N."""
from __future__ import annotations

import math
import os

import numpy as np

from .knobs import ERRORS, PLOTTED
from .planning import Plan
from .reading import CONVERGENCE


def pareto(cost, err):
    """Indices of the Pareto front (no other point is both cheaper and at least as accurate)."""
    pts = [(c, e, i) for i, (c, e) in enumerate(zip(cost, err)) if math.isfinite(c) and math.isfinite(e)]
    pts.sort()
    front, best = [], math.inf
    for c, e, i in pts:
        if e < best:
            front.append(i)
            best = e
    return front


def write_figures(p: Plan, t: dict) -> list:
    """accuracy_<observable>.png (wall time against error, Pareto front, labels) and
    convergence.png; returns the paths."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = [r for r in t["rows"] if r.get("status") == "done" and r["role"] != "still-twin"]
    paths = []
    floor = 1e-4
    for obs in PLOTTED:
        cost = [r["cost_s"] for r in rows]
        err = [r.get(f"err_{obs}", math.nan) for r in rows]
        if not any(math.isfinite(e) for e in err):
            continue
        fig, ax = plt.subplots(figsize=(7.5, 5.0))
        shown = [max(e, floor) if math.isfinite(e) else math.nan for e in err]
        for r, c, e in zip(rows, cost, shown):
            if not math.isfinite(e):
                continue
            mk = "*" if r["role"] == "reference" else ("s" if r["knob"] == "pair" else "o")
            ax.scatter(c, e, marker=mk, s=60 if mk == "*" else 25, color="C3" if r["knob"] == "N" else "C0", zorder=3)
            ax.annotate(r["label"], (c, e), fontsize=6.5, xytext=(3, 2), textcoords="offset points")
        front = pareto(cost, err)
        fc = [cost[i] for i in front]
        fe = [shown[i] for i in front]
        ax.step(fc, fe, where="post", color="C2", lw=1.2, label="Pareto front", zorder=2)
        nz = t.get("noise", {}).get("rms_error", {}).get(obs, math.nan)
        if math.isfinite(nz) and nz > 0:
            ax.axhspan(floor, max(nz, floor), color="0.85", zorder=1,
                       label=f"flaw-seed noise (rms of {len(t['noise']['runs'])} seeds)")
        ax.set_yscale("log")
        ax.set_xlabel("cost: CPU time less the (cached) stabilisation's share, 1 rank [s]")
        ax.set_ylabel(f"error: {ERRORS[obs][0][:60]}")
        ax.set_title(f"{t['reference'][:30]}…: {obs} (errors < {floor:g} drawn at {floor:g})", fontsize=9)
        ax.legend(fontsize=8)
        fig.tight_layout()
        path = os.path.join(p.out, f"accuracy_{obs}.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    conv = t["convergence"]
    if len(conv["particles"]) >= 2:
        fig, axs = plt.subplots(1, len(CONVERGENCE), figsize=(4.3 * len(CONVERGENCE), 3.8))
        for ax, (k, lab) in zip(axs, CONVERGENCE.items()):
            n, f = np.asarray(conv["particles"], float), np.asarray(conv[k]["values"], float)
            o = np.argsort(n)
            nz = t.get("noise", {}).get("rms_error", {}).get(k, math.nan)  # absolute for M_LR/M_tot, else relative
            yerr = (nz if k == "lr_mass_fraction" else nz * np.abs(f[o])) if math.isfinite(nz) else None
            ax.errorbar(n[o], f[o], yerr=yerr, fmt="o-", color="C3", capsize=3,
                        label="+- flaw-seed noise (rms)" if yerr is not None else None)
            pk, fi = conv[k]["observed_order"], conv[k]["richardson"]
            if math.isfinite(fi):
                ax.axhline(fi, ls="--", color="k", lw=0.8, label=f"Richardson {fi:.4g} (p = {pk:.2f} in h)")
            else:
                ax.plot([], [], " ", label="no monotone convergence: no order / Richardson estimate")
            ax.set_xscale("log")
            ax.set_xlabel("target particles N")
            ax.set_ylabel(lab)
            ax.legend(fontsize=7)
        fig.tight_layout()
        path = os.path.join(p.out, "convergence.png")
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths
