"""The paper's statements on the 10 km matrix (section 3.4, 4; Figs. 4, 6, 8) read off a campaign
table: campaign_reading.py CAMPAIGN_OUT [--json OUT.json]

CAMPAIGN_OUT is a campaign's output folder (campaign.h5 from `pyrotsph campaign FILE --aggregate`).
Prints, per energy, the tables of mu_ej and Delta omega over (P / P_crit, angle), the angle
averages (Eq. 24) and each statement with our numbers beside it:

  S1  oblique prograde cratering near P_crit: mu_ej >= 1 (a), up to about 5 (b);
  S2  mu_ej <= 1.6 for P > 2 P_crit (every angle, energy);
  S3  prograde cratering mostly spins the target up, retrograde down;
  S4  the angle average <Delta omega> is a spin-down;
  S5  the zero crossing of <Delta omega>(P) lies between about 6 and 20 P_crit, depending on energy.

A statement is "holds", "fails" or "no data"; the numbers are what decides it, nothing is fitted.
The still twins at +phi and -phi must be mirror images; the script prints how far they are from
it (the resolution's asymmetry) and the angle average of Delta omega with the still target's own
average (0 by symmetry) subtracted, beside the raw one (S5 is judged on the raw one).
"""
import argparse
import json
import math
import os
import sys

import numpy as np

from pyrotsph import family
from pyrotsph.studies.campaign import read_table


def _f(x):
    return float(x) if x is not None and np.isfinite(x) else math.nan


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("out", help="the campaign's output folder (holds campaign.h5)")
    ap.add_argument("--json", help="write the reading here")
    args = ap.parse_args(argv)
    rows, _ = read_table(os.path.join(args.out, "campaign.h5"))
    rows = [r for r in rows if r["status"] == "done"]
    if not rows:
        sys.exit("campaign_reading: no finished case in the table")
    qs = sorted({_f(r["q_ratio"]) for r in rows})
    reading = {"cases_done": len(rows), "energies": {}, "statements": {}}
    s1, s2, s3_pro, s3_ret, s4, s5 = [], [], [], [], [], []
    for q in qs:
        sel = [r for r in rows if _f(r["q_ratio"]) == q and np.isfinite(_f(r["period_over_pcrit"]))]
        ps = sorted({_f(r["period_over_pcrit"]) for r in sel})
        angs = sorted({_f(r["angle_deg"]) for r in sel})
        tab = {"P_over_Pcrit": ps, "angle_deg": angs, "lr_mass_fraction": {}, "mu_ej": {}, "delta_omega": {},
               "angle_average": {}}
        print(f"\n## Q/Q*_D = {q:g}  (rows: P / P_crit; columns: impact angle [deg])")
        for col, key, fmt in (("lr_mass_fraction", "lr_mass_fraction", "{:7.3f}"), ("mu_ej", "mu_ej", "{:7.2f}"),
                              ("delta_omega_rad_s", "delta_omega", "{:9.2e}")):
            print(f"\n{key}\n{'P/Pcrit':>8} " + " ".join(f"{a:>9g}" for a in angs))
            for p in ps:
                vals = []
                for a in angs:
                    m = [r for r in sel if _f(r["period_over_pcrit"]) == p and _f(r["angle_deg"]) == a]
                    vals.append(_f(m[0][col]) if m else math.nan)
                tab[key][f"{p:g}"] = vals
                print(f"{p:8.3g} " + " ".join(f"{fmt.format(v):>9}" for v in vals))
        for p in ps:
            avg = {}
            for key in ("delta_omega", "mu_ej"):
                v = np.array(tab[key][f"{p:g}"])
                ok = np.isfinite(v)
                avg[key] = family.angle_average(np.array(angs)[ok], v[ok]) if ok.sum() >= 2 else math.nan
            tab["angle_average"][f"{p:g}"] = avg
        print("\nangle averages (Eq. 24): P/Pcrit  <delta_omega> [rad/s]  <mu_ej>")
        for p in ps:
            a = tab["angle_average"][f"{p:g}"]
            print(f"{p:8.3g}  {a['delta_omega']:10.3e}  {a['mu_ej']:6.2f}")
        # the still twins must be mirror images under phi -> -phi (Delta omega changes sign, the
        # rest is equal); what they are not is the resolution's asymmetry (the lattice is not
        # mirror-symmetric), and their angle average of Delta omega (0 by symmetry) is its bias
        still = {_f(r["angle_deg"]): r for r in rows
                 if _f(r["q_ratio"]) == q and not np.isfinite(_f(r["period_over_pcrit"]))}
        pairs = sorted(a for a in still if a > 0 and -a in still)
        tab["still_mirror"] = {f"{a:g}": {"lr_mass_fraction": [_f(still[-a]["lr_mass_fraction"]), _f(still[a]["lr_mass_fraction"])],
                                          "delta_omega": [_f(still[-a]["delta_omega_rad_s"]), _f(still[a]["delta_omega_rad_s"])]}
                               for a in pairs}
        sa = sorted(still)
        bias = family.angle_average(np.array(sa), np.array([_f(still[a]["delta_omega_rad_s"]) for a in sa])) \
            if len(sa) >= 2 else math.nan
        tab["still_angle_average_delta_omega"] = bias
        print(f"\nstill target, mirror pairs (-phi | +phi): " + "; ".join(
            f"{a} deg: M_LR {v['lr_mass_fraction'][0]:.4f} | {v['lr_mass_fraction'][1]:.4f}, "
            f"d_omega {v['delta_omega'][0]:.2e} | {v['delta_omega'][1]:.2e}" for a, v in tab["still_mirror"].items()))
        print(f"still target's <delta_omega> (0 by symmetry; the resolution's bias): {bias:.3e} rad/s")
        print("bias-corrected <delta_omega> - <delta_omega>_still: " + ", ".join(
            f"{p:g} P_crit {tab['angle_average'][f'{p:g}']['delta_omega'] - bias:.2e}" for p in ps))
        reading["energies"][f"{q:g}"] = tab
        for r in sel:
            p, a, mu, dw = (_f(r["period_over_pcrit"]), _f(r["angle_deg"]), _f(r["mu_ej"]), _f(r["delta_omega_rad_s"]))
            if q <= 0.3 and abs(a) >= 30 and a > 0 and p <= 1.01:
                s1.append(mu)
            if p > 2.01:
                s2.append(mu)
            if q <= 0.3:
                (s3_pro if a > 0 else s3_ret).append(dw)
        for p in ps:
            s4.append(tab["angle_average"][f"{p:g}"]["delta_omega"])
        # zero crossing of <delta omega>(P): between the neighbouring periods where the sign changes
        for corr, name in ((0.0, "crossings_between"), (tab.get("still_angle_average_delta_omega", math.nan),
                                                          "crossings_between_bias_corrected")):
            dws = [tab["angle_average"][f"{p:g}"]["delta_omega"] - (corr if np.isfinite(corr) else math.nan)
                   for p in ps]
            cross = [(ps[i], ps[i + 1]) for i in range(len(ps) - 1)
                     if np.isfinite(dws[i]) and np.isfinite(dws[i + 1]) and np.sign(dws[i]) != np.sign(dws[i + 1])]
            if name == "crossings_between":
                s5.append({"q_ratio": q, name: cross})
            else:
                s5[-1][name] = cross

    def verdict(ok, have):
        return "no data" if not have else ("holds" if ok else "fails")

    s1f = [x for x in s1 if np.isfinite(x)]
    s2f = [x for x in s2 if np.isfinite(x)]
    st = reading["statements"]
    st["S1a oblique prograde cratering at P_crit: mu_ej >= 1"] = {
        "values": s1f, "verdict": verdict(bool(s1f) and min(s1f) >= 1.0, s1f)}
    st["S1b ... and mu_ej up to about 5 (not beyond ~7)"] = {
        "max": max(s1f) if s1f else None, "verdict": verdict(bool(s1f) and max(s1f) <= 7.0, s1f)}
    st["S2 mu_ej <= 1.6 for P > 2 P_crit"] = {
        "max": max(s2f) if s2f else None, "n": len(s2f), "n_above_1.6": int(sum(x > 1.6 for x in s2f)),
        "verdict": verdict(bool(s2f) and max(s2f) <= 1.6, s2f)}
    pro = [x for x in s3_pro if np.isfinite(x)]
    ret = [x for x in s3_ret if np.isfinite(x)]
    st["S3 prograde cratering spins up, retrograde down (fractions of cases)"] = {
        "prograde_spin_up": float(np.mean(np.array(pro) > 0)) if pro else None,
        "retrograde_spin_down": float(np.mean(np.array(ret) < 0)) if ret else None,
        "verdict": verdict(bool(pro and ret) and np.mean(np.array(pro) > 0) > 0.5 and np.mean(np.array(ret) < 0) > 0.5,
                           pro and ret)}
    s4f = [x for x in s4 if np.isfinite(x)]
    st["S4 angle-averaged delta omega < 0 (spin-down)"] = {
        "fraction_negative": float(np.mean(np.array(s4f) < 0)) if s4f else None,
        "verdict": verdict(bool(s4f) and np.mean(np.array(s4f) < 0) > 0.5, s4f)}
    # a crossing somewhere between two sampled periods [lo, hi] that overlaps 6-20 P_crit
    ok5 = all(any(lo <= 20.0 and hi >= 6.0 for lo, hi in c["crossings_between"]) for c in s5) if s5 else False
    st["S5 zero crossing of <delta omega>(P) between ~6 and 20 P_crit"] = {
        "crossings": s5, "verdict": verdict(ok5, s5)}
    print("\n## The paper's statements")
    for k, v in st.items():
        print(f"- {k}: {v['verdict']}  " + json.dumps({a: b for a, b in v.items() if a != 'verdict'}, default=float))
    if args.json:
        with open(args.json, "w") as f:
            json.dump(reading, f, indent=1, default=float)
        print(f"\nwritten {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
