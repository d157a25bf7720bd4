"""Campaigns: a matrix of impacts (the method's section 3) as one resumable command.

    pyrotsph campaign CAMPAIGN.toml            run every case not finished yet, then aggregate
    pyrotsph campaign CAMPAIGN.toml --list     the cases, their IDs and states
    pyrotsph campaign CAMPAIGN.toml --case K   run case K only (one task of a SLURM job array)
    pyrotsph campaign CAMPAIGN.toml --jobs 2 --ranks 1    two cases at once, one rank each
    pyrotsph campaign CAMPAIGN.toml --plots    aggregate and draw the paper's figures

A campaign file is a base scene plus axes (docs/campaigns.md). Each case is a full scene with its
own folder ``<out>/cases/<id>``; the ID is a readable name plus a hash of the resolved scene (its
physics: not its name, output or cache settings), so it stays the same when the campaign grows.
Every case runs as its own process, ``mpirun -np R python -m pyrotsph.cli run scene.toml``; a
case is finished when its summary.json exists, an interrupted one is run again and resumes from
its checkpoints, a failed one is recorded in its status.json with the error and the rest go on.
Each rotating case has a still twin (the same impact into a non-rotating target), a case of its
own that is shared by every case with the same impact; mu_ej (Eq. 22) comes from its row.
"""
from __future__ import annotations

import argparse
import os
import sys

from .casefiles import case_state
from .planning import Campaign, CampaignError, _err, _fmt, load_campaign
from .reading import aggregate
from .running import run_campaign


def list_cases(campaign: Campaign, out=print):
    out(f"# campaign {campaign.name}: {len(campaign.cases)} cases in {campaign.out}/cases "
        f"(SLURM: --array=0-{len(campaign.cases) - 1})")
    out("# K  state  role  id  still_twin  " + "  ".join(campaign.axes))
    for c in campaign.cases:
        vals = "  ".join(_fmt(c.values[p]) if p in c.values else "-" for p in campaign.axes)
        out(f"{c.index}  {case_state(c)}  {c.role}  {c.id}  {c.twin or '-'}  {vals}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="pyrotsph campaign", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("campaign", help="campaign TOML file")
    ap.add_argument("--list", action="store_true", help="print the cases and their states, run nothing")
    ap.add_argument("--case", type=int, action="append", metavar="K",
                    help="run case K only (repeatable); e.g. --case $SLURM_ARRAY_TASK_ID")
    ap.add_argument("--jobs", type=int, default=1, metavar="J", help="cases at once on this machine (default 1)")
    ap.add_argument("--ranks", type=int, metavar="R", help="MPI ranks per case (default: the file's ranks, else cores // jobs)")
    ap.add_argument("--cores", type=int, metavar="N", help="cores available (default: SLURM_NTASKS or the CPU affinity)")
    ap.add_argument("--launcher", help='MPI launcher, e.g. "srun -n {ranks}" (default: the file\'s, "mpirun -np {ranks}")')
    ap.add_argument("--aggregate", action="store_true", help="only write campaign.csv and campaign.h5")
    ap.add_argument("--plots", action="store_true", help="only aggregate and draw the paper's figures (PNG)")
    args = ap.parse_args(argv)
    try:
        camp = load_campaign(args.campaign)
        if args.launcher:
            if "{ranks}" not in args.launcher:
                _err("--launcher", f'needs "{{ranks}}" in it, got {args.launcher!r}')
            camp.launcher = args.launcher
        if args.list:
            list_cases(camp)
            return 0
        if args.aggregate or args.plots:
            rows, sfds = aggregate(camp)
            print(f"[campaign] {len(rows)} rows: {camp.csv_file}, {camp.h5_file}")
            if args.plots:
                from .plots import write_campaign_plots

                for p in write_campaign_plots(rows, sfds, os.path.join(camp.out, "plots")):
                    print(f"[campaign] {p}")
            return 0
        counts = run_campaign(camp, args.case, jobs=args.jobs, ranks=args.ranks, cores=args.cores)
    except CampaignError as e:
        print(f"pyrotsph: {e}", file=sys.stderr)
        return 2
    except OSError as e:
        print(f"pyrotsph: {e}", file=sys.stderr)
        return 2
    print("[campaign] " + ", ".join(f"{v} {k}" for k, v in sorted(counts.items())))
    if not args.case:  # one task of a job array leaves the table to a final --aggregate
        aggregate(camp)
        print(f"[campaign] table: {camp.csv_file}, {camp.h5_file}")
    return 1 if counts.get("failed") else 0
