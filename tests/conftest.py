import os
import subprocess
import sys

import pytest

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

# The suite mirrors the package (tests/sph, gravity, phases, family, studies); a few test
# modules share set-up helpers across folders (e.g. test_phases.small_scene,
# test_gravity.spline_phi), so every folder is importable whatever order pytest collects in.
for _sub in ("sph", "gravity", "phases", "family", "studies"):
    _p = os.path.join(REPO, "tests", _sub)
    if _p not in sys.path:
        sys.path.append(_p)


def kill_tree(pid: int, timeout: float = 30.0):
    """kill -9 of a process and every process below it, then wait until they are gone. MPICH's
    hydra starts its proxy and each rank in a session of its own, so a SIGKILL to mpirun's
    process group leaves the ranks running until the proxy notices: long enough, near a phase's
    end, to finish the phase after the "kill"."""
    import signal
    import time

    def children():
        kids = {}
        for d in os.listdir("/proc"):
            if d.isdigit():
                try:
                    with open(f"/proc/{d}/stat") as f:
                        ppid = int(f.read().rsplit(")", 1)[1].split()[1])
                except (OSError, IndexError, ValueError):
                    continue
                kids.setdefault(ppid, []).append(int(d))
        return kids

    kids, tree, todo = children(), [], [pid]
    while todo:
        q = todo.pop()
        tree.append(q)
        todo += kids.get(q, [])
    for q in reversed(tree):  # the ranks first
        try:
            os.kill(q, signal.SIGKILL)
        except ProcessLookupError:
            pass
    t0 = time.monotonic()
    for q in tree:
        while time.monotonic() - t0 < timeout:
            try:
                with open(f"/proc/{q}/stat") as f:
                    if f.read().rsplit(")", 1)[1].split()[0] == "Z":
                        break  # dead, not yet reaped
            except OSError:
                break
            time.sleep(0.01)


@pytest.fixture
def lmp():
    """A fresh LAMMPS instance with the pyrotsph plugin (1 rank), closed afterwards."""
    import pyrotsph

    inst = pyrotsph.new_lammps()
    yield inst
    inst.close()


_current = {}  # the running test item (for mpirun's marker check)


@pytest.fixture(autouse=True)
def _current_test(request):
    _current["node"] = request.node
    yield
    _current.pop("node", None)


def require_mpi_marker(np_: int):
    """A test that starts more than one rank must carry @pytest.mark.mpi (`-m "not mpi"` skips them)."""
    node = _current.get("node")
    if np_ > 1 and node is not None and node.get_closest_marker("mpi") is None:
        raise RuntimeError(f"{node.nodeid} runs {np_} MPI ranks: mark it @pytest.mark.mpi")


def mpirun(script: str, *args, np_: int = 2, timeout: int = 600, cwd=None):
    """Run `python script args` under the venv's mpirun with np_ ranks; return stdout.
    Tests that run more than one rank must be marked @pytest.mark.mpi (checked here)."""
    require_mpi_marker(np_)
    bindir = os.path.dirname(sys.executable)
    mpirun_exe = os.path.join(bindir, "mpirun")
    cmd = [mpirun_exe, "-np", str(np_), sys.executable, script, *map(str, args)]
    res = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=cwd)
    if res.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} failed ({res.returncode}):\n{res.stdout[-3000:]}\n{res.stderr[-3000:]}")
    return res.stdout


def expect_error(lmp, cmd, *words):
    """The LAMMPS command fails with an error whose message contains every one of `words`."""
    with pytest.raises(Exception) as e:
        lmp.command(cmd)
    msg = str(e.value)
    for w in words:
        assert w in msg, f"{cmd!r}: message {msg!r} does not mention {w!r}"


def damaged_versions(path):
    """Overwrite the file at path with damaged versions of itself (text, then its first half),
    yielding after each; the good bytes are yielded too, for putting it back."""
    good = open(path, "rb").read()
    for bad in (b"not a checkpoint", good[: len(good) // 2]):
        with open(path, "wb") as f:
            f.write(bad)
        yield good
