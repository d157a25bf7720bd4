"""Running the cases: one process per case (``mpirun ... python -m pyrotsph.cli run``), the
outcome in its status.json, ``jobs`` cases at a time (:func:`run_campaign`); an interrupted case
resumes from its checkpoints, one task of a SLURM job array runs one case (``--case K``)."""
from __future__ import annotations

import concurrent.futures as cf
import json
import os
import shlex
import socket
import subprocess
import sys
import time

from .casefiles import _write_json, case_state, read_status, scene_toml
from .planning import DEFAULT_LAUNCHER, Campaign, Case, _err


def _error_line(log_path, returncode):
    """The one line that says what went wrong: the CLI's `pyrotsph: ...` or the exception."""
    try:
        with open(log_path, errors="replace") as f:
            lines = [ln.rstrip() for ln in f.readlines()[-200:] if ln.strip()]
    except OSError:
        lines = []
    for ln in reversed(lines):
        if (ln.startswith("pyrotsph:") and not ln.startswith("pyrotsph: warning:")) or ln.startswith("ERROR"):
            return ln
    for ln in reversed(lines):
        if not ln.startswith((" ", "[", "\t")) and ("Error" in ln or "Exception" in ln):
            return ln
    return f"exit code {returncode}" + (f": {lines[-1]}" if lines else "")


def find_mpirun():
    """The mpirun next to this Python (the venv's), else the one on PATH."""
    exe = os.path.join(os.path.dirname(sys.executable), "mpirun")
    return exe if os.path.exists(exe) else "mpirun"


def launch_command(case: Case, ranks: int, launcher: str = DEFAULT_LAUNCHER) -> list:
    """``mpirun -np R python -m pyrotsph.cli run <case>/scene.toml --no-progress``."""
    pre = shlex.split(launcher.replace("{ranks}", str(int(ranks))))
    if pre and pre[0] == "mpirun":
        pre[0] = find_mpirun()
    return pre + [sys.executable, "-m", "pyrotsph.cli", "run", case.scene_file, "--no-progress"]


def mpirun_runner(case: Case, ranks: int, launcher: str = DEFAULT_LAUNCHER) -> int:
    """Run one case as its own process group; output appended to <case>/run.log. Returns the
    exit code."""
    with open(case.log_file, "a") as log:
        log.write(f"\n=== {time.strftime('%Y-%m-%dT%H:%M:%S')} {' '.join(launch_command(case, ranks, launcher))}\n")
        log.flush()
        proc = subprocess.Popen(launch_command(case, ranks, launcher), stdout=log, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL)
        try:
            return proc.wait()
        except BaseException:
            proc.terminate()
            try:
                proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                proc.kill()
            raise


def run_case(campaign: Campaign, case: Case, ranks: int, runner=None) -> str:
    """Run one case (resuming from its checkpoints if it was interrupted) and record the
    outcome in its status.json; never raises for a failing run. Returns the final state."""
    # mpirun_runner is looked up on the package when called, as before the split:
    # replacing pyrotsph.studies.campaign.mpirun_runner (a test does) replaces the runner
    runner = runner or (lambda c, r: sys.modules[__package__].mpirun_runner(c, r, campaign.launcher))
    os.makedirs(case.dir, exist_ok=True)
    before = case_state(case)
    if before == "done":
        return "done"
    prev = read_status(case) or {}
    with open(case.scene_file, "w") as f:
        f.write(scene_toml(case.scene))
    with open(os.path.join(case.dir, "case.json"), "w") as f:
        json.dump({"index": case.index, "id": case.id, "role": case.role, "twin": case.twin,
                   "values": case.values, "campaign": campaign.name}, f, indent=1)
    attempts = int(prev.get("attempts", 0)) + 1
    st = {"state": "running", "id": case.id, "index": case.index, "attempts": attempts,
          "resumed": before in ("interrupted", "failed"), "ranks": ranks, "host": socket.gethostname(),
          "pid": os.getpid(), "started": time.strftime("%Y-%m-%dT%H:%M:%S"),
          "wall_time_s": float(prev.get("wall_time_s", 0.0)), "error": None, "log": case.log_file}
    _write_json(case.status_file, st)
    t0 = time.perf_counter()
    try:
        rc = runner(case, ranks)
        err = None if rc == 0 else _error_line(case.log_file, rc)
    except KeyboardInterrupt:
        st.update(state="interrupted", wall_time_s=st["wall_time_s"] + time.perf_counter() - t0)
        _write_json(case.status_file, st)
        raise
    except Exception as e:  # a broken runner must not stop the campaign either
        rc, err = -1, f"{type(e).__name__}: {e}"
    st["wall_time_s"] += time.perf_counter() - t0
    st["finished"] = time.strftime("%Y-%m-%dT%H:%M:%S")
    st["returncode"] = rc
    if rc == 0 and not os.path.exists(case.summary_file):
        err = "the run ended without writing summary.json"
    st["state"] = "done" if err is None else "failed"
    st["error"] = err
    _write_json(case.status_file, st)
    return st["state"]


def available_cores() -> int:
    """Cores this process may use: SLURM's task count inside a job, else the CPU affinity."""
    for var in ("SLURM_NTASKS", "SLURM_NPROCS"):
        if os.environ.get(var, "").isdigit():
            return int(os.environ[var])
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover
        return os.cpu_count() or 1


def _stab_key(case):
    from ...phases.stabilize import _cache_path

    sc = case.scene
    if not (sc.stabilization.enabled and sc.stabilization.cache):
        return None
    return _cache_path(sc)


def run_campaign(campaign: Campaign, indices=None, *, jobs=1, ranks=None, cores=None, runner=None,
                 log=print) -> dict:
    """Run the cases (all, or ``indices``) that are not finished, ``jobs`` at a time with
    ``ranks`` MPI ranks each (default: the file's ``ranks``, else cores // jobs; jobs * ranks
    <= cores). Cases sharing a stabilised target wait for
    the first of them to fill the cache. Returns {state: count} over the cases asked for."""
    jobs = int(jobs)
    cores = int(cores or available_cores())
    ranks = int(ranks or campaign.ranks or max(1, cores // max(jobs, 1)))
    if jobs < 1 or ranks < 1:
        _err("--jobs", f"jobs and ranks must be >= 1, got jobs {jobs}, ranks {ranks}")
    if jobs * ranks > cores:
        _err("--jobs", f"{jobs} jobs x {ranks} ranks = {jobs * ranks} exceeds the {cores} available cores")
    todo = [campaign.case(k) for k in (range(len(campaign.cases)) if indices is None else indices)]
    counts = {}
    queue = []
    for c in todo:
        s = case_state(c)
        if s in ("done", "running"):
            counts[s] = counts.get(s, 0) + 1
            log(f"[campaign] {c.index:4d} {c.id}: {'finished, skipped' if s == 'done' else 'running elsewhere, skipped'}")
        else:
            queue.append(c)
    running = {}
    with cf.ThreadPoolExecutor(max_workers=jobs) as pool:
        try:
            while queue or running:
                busy = {_stab_key(c) for c in running.values()}
                for c in list(queue):
                    if len(running) >= jobs:
                        break
                    k = _stab_key(c)
                    if k is not None and k in busy and not os.path.exists(k):
                        continue  # the same target is being stabilised: use its cache afterwards
                    queue.remove(c)
                    busy.add(k)
                    log(f"[campaign] {c.index:4d} {c.id}: {case_state(c)} -> running on {ranks} rank(s)")
                    running[pool.submit(run_case, campaign, c, ranks, runner)] = c
                done, _ = cf.wait(list(running), return_when=cf.FIRST_COMPLETED)
                for fut in done:
                    c = running.pop(fut)
                    s = fut.result()
                    counts[s] = counts.get(s, 0) + 1
                    extra = "" if s == "done" else f": {(read_status(c) or {}).get('error')}"
                    log(f"[campaign] {c.index:4d} {c.id}: {s}{extra}")
        except KeyboardInterrupt:
            queue.clear()
            raise
    return counts
