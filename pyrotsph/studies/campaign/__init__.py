"""Campaigns: a matrix of impacts (the method's section 3) as one resumable command,
``pyrotsph campaign CAMPAIGN.toml`` (docs/campaigns.md; the options: :mod:`.cli`).

The modules, in the order of a campaign (every name is re-exported here):
:mod:`.planning` (the campaign file -> :class:`Campaign` and its :class:`Case` matrix),
:mod:`.casefiles` (a case's scene.toml, status.json and state), :mod:`.running` (one process per
case, ``jobs`` at a time, resumable; :func:`run_campaign`), :mod:`.reading` (one row per case
from its summary.json: campaign.csv, campaign.h5), :mod:`.plots` (the paper's figures from the
table) and :mod:`.cli` (``pyrotsph campaign``).
"""
from .planning import (CAMPAIGN_KEYS, DEFAULT_LAUNCHER, STILL, Campaign, CampaignError, Case, _fmt,
                       _loadable, _resolve, _set, campaign_from_dict, load_campaign, physics_key)
from .casefiles import _toml_value, _write_json, case_state, read_status, scene_toml
from .running import (_stab_key, available_cores, find_mpirun, launch_command, mpirun_runner, run_campaign,
                      run_case)
from .reading import COLUMNS, SUMMARY_FIELDS, aggregate, case_inputs, read_table, sfd_fit, summary_fields
from .plots import write_campaign_plots
from .cli import list_cases, main

__all__ = ["CAMPAIGN_KEYS", "DEFAULT_LAUNCHER", "STILL", "Campaign", "CampaignError", "Case",
           "campaign_from_dict", "load_campaign", "physics_key", "case_state", "read_status", "scene_toml",
           "available_cores", "find_mpirun", "launch_command", "mpirun_runner", "run_campaign", "run_case",
           "COLUMNS", "SUMMARY_FIELDS", "aggregate", "case_inputs", "read_table", "sfd_fit", "summary_fields",
           "write_campaign_plots", "list_cases", "main"]
