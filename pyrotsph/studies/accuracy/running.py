"""Running the plan: the campaign machinery with a runner that measures the cost."""
from __future__ import annotations

import json
import os
import shlex
import subprocess
import time

from .. import campaign as cp
from .planning import Plan


def measured_runner(wrap=None):
    """A campaign runner: ``[wrap] mpirun -np R python -m pyrotsph.cli run`` with the CPU time
    (user + system) and peak RSS of the whole process tree from ``os.wait4``, added to
    <case>/cost.json over attempts."""
    pre = shlex.split(wrap) if wrap else []

    def run(case, ranks):
        cmd = pre + cp.launch_command(case, ranks)
        with open(case.log_file, "a") as log:
            log.write(f"\n=== {time.strftime('%Y-%m-%dT%H:%M:%S')} {' '.join(cmd)}\n")
            log.flush()
            proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL)
            try:
                _, status, ru = os.wait4(proc.pid, 0)
            except BaseException:
                proc.terminate()
                proc.wait()
                raise
            proc.returncode = os.waitstatus_to_exitcode(status)
        path = os.path.join(case.dir, "cost.json")
        old = {}
        if os.path.exists(path):
            with open(path) as f:
                old = json.load(f)
        cost = {"cpu_s": old.get("cpu_s", 0.0) + ru.ru_utime + ru.ru_stime,
                "peak_rss_mb": max(old.get("peak_rss_mb", 0.0), ru.ru_maxrss / 1024.0),
                "attempts": old.get("attempts", 0) + 1, "ranks": ranks}
        cp._write_json(path, cost)
        return proc.returncode

    return run


def run(p: Plan, *, jobs=1, wrap=None, runner=None, shard=None, log=print) -> dict:
    """Run the cases not finished yet (``jobs`` at a time, one rank each; ``shard`` (i, n): only
    the cases with index % n == i, for n processes that share the work); returns {state: count}."""
    idx = None if shard is None else [c.index for c in p.campaign.cases if c.index % shard[1] == shard[0]]
    return cp.run_campaign(p.campaign, idx, jobs=jobs, ranks=1, cores=max(jobs, 1),
                           runner=runner or measured_runner(wrap), log=log)
