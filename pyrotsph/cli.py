"""Command line: ``pyrotsph run scene.toml`` (under ``mpirun -np 2`` for 2 ranks).

    pyrotsph check SCENE       the pre-flight: validate a scene and print what it resolves to
                               (Q/Q*_D, particle counts, phase lengths, a rough cost) and warn
                               on implausible values (--strict: exit 2; --json: as JSON)
    pyrotsph stabilize SCENE   build (or fetch from the cache) the stabilised target
    pyrotsph fragment SCENE    stabilise + the SPH fragmentation phase
    pyrotsph run SCENE         the whole experiment (fragmentation, hand-off, reaccumulation,
                               analysis) — what the README's main job runs; again on the same
                               scene: reports the existing results and writes any missing
                               output again (or only redoes the analysis if the N-body end
                               state, reaccumulated.h5, is there)
    pyrotsph analyse OUTDIR    redo the analysis from OUTDIR/reaccumulated.h5, no simulation
    pyrotsph campaign FILE     a matrix of runs (docs/campaigns.md; `pyrotsph campaign -h`)
    pyrotsph accuracy SCENE    run time against error: reference + variants (docs/accuracy.md;
                               `pyrotsph accuracy -h`)

output.dir holds the results of one scene: stabilize, fragment and run refuse a folder that holds
another scene's results (``pyrotsph: output.dir: ...``, exit 2) unless ``--fresh``, which removes
the earlier outputs first.

A mistake in the input prints ``pyrotsph: <what was wrong>`` and exits with 2; a LAMMPS error
in a run prints ``pyrotsph: LAMMPS error: <message> (log: <file>)`` and exits with 1.
``--debug`` shows the Python traceback instead.
"""
from __future__ import annotations

import argparse
import json
import os
import sys


# --- one function per command: (scene, args) -> exit code ----------------------------------
def cmd_check(scene, args) -> int:
    """The pre-flight (pyrotsph.preflight): the resolved scene, counts, lengths, cost, warnings."""
    from .preflight import report

    info = _preflight(scene, args)
    _print(json.dumps(info, indent=1, default=str) if args.json else report(info))
    return 0


def _preflight(scene, args):
    """check: the scene's whole pre-flight; the other commands: only its warnings (the counts
    and the cost are not needed to run). The warnings go to stderr (``pyrotsph: warning: field:
    ...``), or with --strict the first is the error (UsageError: exit 2)."""
    from . import preflight as pf

    if args.command == "check":
        info = pf.preflight(scene)
        w = info["warnings"]
    else:  # another scene's output.dir: the command refuses it itself (one error, not a warning too)
        info, w = None, pf.warnings_of(scene)
    if w and args.strict:
        more = f" (and {len(w) - 1} more: pyrotsph check lists them)" if len(w) > 1 else ""
        raise UsageError(f"{w[0]['field']}: {w[0]['message']} (--strict: warnings are errors){more}")
    for x in w:
        _print(f"pyrotsph: warning: {x['field']}: {x['message']}", err=True)
    return info


def _own_output(scene, args, command):
    """output.dir holds one scene's results: refuse another scene's folder, or with --fresh
    clear what the command writes (pyrotsph.outputs)."""
    from . import outputs

    if args.fresh:
        outputs.clear(scene, command)
    else:
        outputs.check_owner(scene)


def cmd_stabilize(scene, args) -> int:
    from .phases.stabilize import stabilized_target

    _preflight(scene, args)
    _own_output(scene, args, "stabilize")
    _, info = stabilized_target(scene, workdir=os.path.expanduser(scene.output.dir), progress=not args.no_progress,
                                resume=not args.fresh)
    _print(json.dumps({k: v for k, v in info.items() if k != "history"}, default=str))
    return 0


def cmd_fragment(scene, args) -> int:
    from .phases.fragment import run_fragmentation

    _preflight(scene, args)
    _own_output(scene, args, "fragment")
    r = run_fragmentation(scene, progress=not args.no_progress, resume=not args.fresh)
    _print(f"results {'exist' if r.already_done else 'written'}: {r.results_file}"
           + (" (--fresh redoes the phase)" if r.already_done else ""))
    return 0


def cmd_run(scene, args) -> int:
    from .experiment import run_experiment

    _preflight(scene, args)
    run_experiment(scene, progress=not args.no_progress, resume=not args.fresh,
                   stationary_reference=args.stationary_reference)
    return 0


def cmd_analyse(out_dir, args) -> int:
    from .experiment import analyse

    analyse(out_dir)  # a missing reaccumulated.h5 is a FileNotFoundError: "pyrotsph: ...", exit 2
    return 0


#: command name -> (function, help); a new command adds one entry
COMMANDS = {"check": (cmd_check, "the pre-flight: what a scene resolves to, its cost, warnings"),
            "stabilize": (cmd_stabilize, "build (or fetch from the cache) the stabilised target"),
            "fragment": (cmd_fragment, "stabilise + the SPH fragmentation phase"),
            "run": (cmd_run, "the whole experiment"),
            "analyse": (cmd_analyse, "redo the analysis of OUTDIR (given instead of SCENE) from reaccumulated.h5")}
#: commands whose argument is an output folder, not a scene file
NO_SCENE = {"analyse"}
#: commands that write into the output folder: one process at a time per folder
LOCKED = {"stabilize", "fragment", "run", "analyse"}


class UsageError(Exception):
    """A mistake of the user outside the scene file (exit code 2)."""


def _rank() -> int:
    if "mpi4py" not in sys.modules:  # not started yet: the launcher's variables
        for k in ("PMI_RANK", "OMPI_COMM_WORLD_RANK"):
            if os.environ.get(k, "").isdigit():
                return int(os.environ[k])
        return 0
    from mpi4py import MPI

    return MPI.COMM_WORLD.rank


def _print(msg, err=False):
    if _rank() == 0:
        print(msg, file=sys.stderr if err else sys.stdout, flush=True)


def _parser():
    ap = argparse.ArgumentParser(prog="pyrotsph", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("command", choices=list(COMMANDS))
    ap.add_argument("scene", help="scene TOML file (analyse: the output folder of a run)")
    ap.add_argument("--out", help="override output.dir")
    ap.add_argument("--no-progress", action="store_true", help="no progress bar")
    ap.add_argument("--fresh", action="store_true",
                    help="start over: remove the outputs of an earlier run in output.dir (pyrotsph's files only; "
                         "also another scene's results, which are otherwise refused)")
    ap.add_argument("--stationary-reference", action="store_true",
                    help="run: also run a non-rotating target and report mu_ej (Eq. 22)")
    ap.add_argument("--strict", action="store_true",
                    help="warnings about implausible scenes (pyrotsph check) are errors: exit 2 before anything runs")
    ap.add_argument("--json", action="store_true", help="check: print the pre-flight as JSON")
    ap.add_argument("--debug", action="store_true", help="show Python tracebacks of errors")
    return ap


def _load(args):
    from .scene import load_scene

    if not os.path.isfile(args.scene):
        raise UsageError(f"{args.scene}: no such scene file")
    scene = load_scene(args.scene)
    if args.out:
        scene.output.dir = args.out
        scene.validate()
    return scene


_LOCK = None  # the open lock file of this process's output folder (released when it ends)


def _lock_output(out_dir: str, create: bool = True):
    """Hold an exclusive lock on <output.dir>/.pyrotsph.lock (rank 0) for the process's life, so
    a second run into the same folder is refused instead of interleaving checkpoints and
    diagnostics with the first. A killed run's lock goes with its process."""
    global _LOCK
    import fcntl

    out_dir = os.path.expanduser(out_dir)
    if _rank() != 0 or not os.path.isdir(out_dir) and not create:
        return
    os.makedirs(out_dir, exist_ok=True)
    f = open(os.path.join(out_dir, ".pyrotsph.lock"), "a+")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.seek(0)
        holder = f.read().strip() or "?"
        f.close()
        raise UsageError(f"output.dir {out_dir} is in use by another pyrotsph run (pid {holder}); "
                         "wait for it or give another --out")
    f.seek(0), f.truncate(), f.write(f"{os.getpid()}\n"), f.flush()
    _LOCK = f


def _abort(code):
    """Exit with code; under MPI with several ranks, end every rank (another may be waiting)."""
    if "mpi4py" in sys.modules:
        from mpi4py import MPI

        if MPI.COMM_WORLD.size > 1:
            sys.stdout.flush(), sys.stderr.flush()
            MPI.COMM_WORLD.Abort(code)
    return code


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv[:1] == ["campaign"]:  # its own options (docs/campaigns.md)
        from .studies.campaign import main as campaign_main

        return campaign_main(argv[1:])
    if argv[:1] == ["accuracy"]:  # its own options (docs/accuracy.md)
        from .studies.accuracy import main as accuracy_main

        return accuracy_main(argv[1:])
    args = _parser().parse_args(argv)  # argparse itself exits with 2 on bad arguments
    try:
        return _dispatch(args)
    finally:
        _unlock_output()


def _unlock_output():
    global _LOCK
    if _LOCK is not None:
        _LOCK.close()  # closing the file releases the lock
        _LOCK = None


def _dispatch(args):
    from .scene import SceneError
    from .engine.sph_run import LammpsRunError

    try:
        what = args.scene if args.command in NO_SCENE else _load(args)
        if args.command in LOCKED:
            _lock_output(what if args.command in NO_SCENE else what.output.dir, create=args.command not in NO_SCENE)
        return COMMANDS[args.command][0](what, args)
    except (SceneError, UsageError, OSError) as e:
        if args.debug:
            raise
        _print(f"pyrotsph: {e}", err=True)  # every rank sees the same input: rank 0 says it
        return _abort(2)
    except LammpsRunError as e:
        if args.debug:
            raise
        msg = str(e)
        # error->all: every rank raises the same; error->one ("ERROR on proc N"): only that rank
        if _rank() == 0 or "on proc" in msg:
            print(f"pyrotsph: LAMMPS error: {msg}", file=sys.stderr, flush=True)
        return _abort(1)
    except Exception as e:
        if args.debug or not str(e).startswith("ERROR"):  # not from LAMMPS: a bug, show it
            raise
        msg = " ".join(str(e).split("\n")[0].split())
        if _rank() == 0 or "on proc" in msg:  # a LAMMPS instance that is not an SPHRun's
            print(f"pyrotsph: LAMMPS error: {msg} (logs in {getattr(args, 'out', None) or 'output.dir'})",
                  file=sys.stderr, flush=True)
        return _abort(1)
    except KeyboardInterrupt:
        _print("pyrotsph: interrupted (a rerun resumes from the last checkpoint)", err=True)
        return _abort(130)


if __name__ == "__main__":
    sys.exit(main())
