"""The output folder of a run (``output.dir``): the files a run writes, whose results they are
(a folder holds the results of one scene), what ``--fresh`` clears, which outputs of a finished
run are missing, and the results read back as one object (:func:`load` -> :class:`Results`)::

    import pyrotsph
    r = pyrotsph.load("out/default")
    r.summary.largest.mass_fraction, r.sfd_fit.slope, r.sfd_fit.slope_error
    r.family.diameter, r.snapshots[-1]["D"], r.diagnostics["total_energy"]
    r.nbody_history["largest_mass"], r.end_state.spheres.m

File layouts: docs/output.md. Every function that writes or removes files runs on rank 0 and
tells the other ranks the outcome (call them on every rank).
"""
from __future__ import annotations

import fnmatch
import json
import math
import os
import shutil

import numpy as np

from .family.plots import GRANULAR_PLOTS, PLOTS
from .scene import SceneError

#: the sections of the scene the SPH phases depend on: the key of checkpoint.h5 (and so of
#: fragmentation.h5; pyrotsph.phases.fragment keys its checkpoint with them)
SPH_PARTS = ("material", "target", "impactor", "stabilization", "numerics")
#: what each command writes into output.dir (a trailing "/" is a folder; "*" a pattern)
STABILIZATION = ("stabilization_checkpoint.h5", "stabilization.log", "stabilization.data")
FRAGMENTATION = ("checkpoint.h5", "fragmentation.h5", "trajectory.h5md", "fragmentation.log", "fragmentation.data",
                 "fragment_[0-9][0-9][0-9][0-9].dump")
NBODY = ("reaccumulated.h5", "nbody/")
#: the analysis: summary.json is written last, so its presence marks a finished analysis
ANALYSIS = ("family.h5",) + tuple(PLOTS) + tuple(GRANULAR_PLOTS) + ("summary.json",)
STATIONARY = "stationary"
WRITES = {"stabilize": STABILIZATION, "fragment": STABILIZATION + FRAGMENTATION,
          "run": STABILIZATION + FRAGMENTATION + NBODY + ANALYSIS + (STATIONARY + "/",)}


class OutputDirError(SceneError):
    """output.dir holds results a command would replace (message ``output.dir: ...``)."""


def _comm():
    from mpi4py import MPI

    return MPI.COMM_WORLD


def _log(msg):
    if _comm().rank == 0:
        print(f"[pyrotsph] {msg}", flush=True)


def _on_rank0(fn, *args):
    """fn(*args) on rank 0, its result (or its exception) on every rank."""
    comm = _comm()
    got = None
    if comm.rank == 0:
        try:
            got = (True, fn(*args))
        except Exception as e:  # noqa: BLE001 - re-raised on every rank
            got = (False, e)
    ok, value = comm.bcast(got, root=0) if comm.size > 1 else got
    if not ok:
        raise value
    return value


# --- whose results are these ------------------------------------------------------------------
def owners(out) -> list[tuple[str, str, str, str]]:
    """(file, kind, key, scene name) of every result file in ``out`` that names its scene: kind
    "scene" (compared with Scene.key()) or "sph" (with Scene.key(*SPH_PARTS)). A file that cannot
    be read is not listed (it holds nothing a run could lose)."""
    import h5py

    out = os.path.expanduser(os.fspath(out))
    found = []

    def h5attrs(name):
        path = os.path.join(out, name)
        if not os.path.isfile(path):
            return None
        try:
            with h5py.File(path, "r") as f:
                return dict(f.attrs)
        except Exception:  # noqa: BLE001 - damaged: the phase itself moves it aside
            return None

    path = os.path.join(out, "summary.json")
    if os.path.isfile(path):
        try:
            with open(path) as f:
                d = json.load(f)
            found.append(("summary.json", "scene", str(d["scene_key"]), str(d["scene"]["name"])))
        except (OSError, ValueError, KeyError, TypeError):
            pass
    a = h5attrs("family.h5")
    if a and "summary" in a:
        try:
            d = json.loads(a["summary"])
            found.append(("family.h5", "scene", str(d["scene_key"]), str(d["scene"]["name"])))
        except (ValueError, KeyError, TypeError):
            pass
    a = h5attrs("reaccumulated.h5")
    if a and "scene_key" in a:
        found.append(("reaccumulated.h5", "scene", str(a["scene_key"]), _name(a.get("scene"))))
    a = h5attrs("checkpoint.h5")
    if a and "key" in a:
        found.append(("checkpoint.h5", "sph", str(a["key"]), "?"))
    a = h5attrs("fragmentation.h5")
    if a and "scene" in a:
        found.append(("fragmentation.h5", "sph", _sph_key(a["scene"]), _name(a["scene"])))
    return found


def _name(scene_json) -> str:
    try:
        return str(json.loads(scene_json)["name"])
    except (TypeError, ValueError, KeyError):
        return "?"


def _sph_key(scene_json) -> str:
    """The SPH key of a stored scene ("?" if it does not read back as a scene)."""
    from .phases.end_state import scene_from_saved

    try:
        return scene_from_saved(json.loads(scene_json)).key(*SPH_PARTS)
    except Exception:  # noqa: BLE001 - a scene of another version: another scene's results
        return "?"


def conflicts(scene, out=None) -> list[tuple[str, str]]:
    """(file, scene name) of the results in ``out`` (default: scene.output.dir) that belong to
    another scene than ``scene``."""
    out = os.path.expanduser(out or scene.output.dir)
    keys = {"scene": scene.key(), "sph": scene.key(*SPH_PARTS)}
    return [(f, name) for f, kind, key, name in owners(out) if key != keys[kind]]


def check_owner(scene, out=None):
    """Raise :class:`OutputDirError` (on every rank) if ``out`` (default: scene.output.dir) holds
    the results of another scene: a run there would replace them."""
    out = os.path.expanduser(out or scene.output.dir)
    bad = _on_rank0(conflicts, scene, out)
    if bad:
        files = ", ".join(f for f, _ in bad)
        names = sorted({n for _, n in bad if n != "?"})
        who = f" (scene {', '.join(map(repr, names))})" if names else ""
        raise OutputDirError(f"output.dir: {out} holds the results of another scene{who}: {files}; a run "
                             "here would replace them: give another output.dir (--out DIR), or --fresh to "
                             "replace them")


# --- --fresh ------------------------------------------------------------------------------------
def _matches(out, patterns):
    """The paths in ``out`` that the patterns name (with the leftovers of atomic writes)."""
    if not os.path.isdir(out):
        return []
    names = os.listdir(out)
    hits = []
    for p in patterns:
        pat = p.rstrip("/")
        for n in names:
            if fnmatch.fnmatchcase(n, pat) or (not p.endswith("/") and fnmatch.fnmatchcase(n, pat + ".tmp*")):
                hits.append(n)
    hits += [n for n in names if n.startswith(".plots.")]  # an interrupted plot folder
    return sorted(set(hits))


def _clear(out, patterns):
    removed = []
    for n in _matches(out, patterns):
        path = os.path.join(out, n)
        if os.path.isdir(path) and not os.path.islink(path):
            shutil.rmtree(path)
        else:
            os.remove(path)
        removed.append(n)
    return removed


def clear(scene, command="run", out=None) -> list[str]:
    """What ``--fresh`` does before ``command`` (stabilize, fragment, run) starts: remove the
    outputs it writes (:data:`WRITES`), and every output of a run if the folder holds another
    scene's results. Only pyrotsph's own files: nothing else in the folder is touched. Returns
    the names removed (logged)."""
    out = os.path.expanduser(out or scene.output.dir)

    def go():
        patterns = WRITES["run"] if conflicts(scene, out) else WRITES[command]
        return _clear(out, patterns)

    removed = _on_rank0(go)
    if removed:
        _log(f"--fresh: removed from {out}: {', '.join(removed)}")
    return removed


# --- completeness ---------------------------------------------------------------------------
def missing(scene, out=None) -> list[str]:
    """The analysis outputs (family.h5, the plots, summary.json) not in ``out`` (the granular
    mode's plots only of a granular scene)."""
    out = os.path.expanduser(out or scene.output.dir)
    granular = scene.reaccumulation.enabled and scene.reaccumulation.contacts == "granular"
    return [n for n in ANALYSIS if not os.path.isfile(os.path.join(out, n)) and (granular or n not in GRANULAR_PLOTS)]


def missing_dumps(scene, out=None) -> list[str]:
    """The dumps of the fragmentation phase (output.dump) not in ``out``."""
    out = os.path.expanduser(out or scene.output.dir)
    if not scene.output.dump:
        return []
    names = [f"fragment_{k:04d}.dump" for k in range(scene.output.snapshots + 1)]
    return [n for n in names if not os.path.isfile(os.path.join(out, n))]


def replace_atomically(write, path):
    """``write(tmp)`` then rename tmp to ``path``: readers see the old file or the whole new one."""
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        write(tmp)
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


# --- the results read back ------------------------------------------------------------------
class Summary(dict):
    """summary.json: a dict (``s["largest"]["mass_fraction"]``) whose keys are also attributes
    (``s.largest.mass_fraction``); nested tables are Summary too. Keys: docs/output.md."""

    def __init__(self, d=(), **kw):
        super().__init__({k: _wrap(v) for k, v in dict(d, **kw).items()})

    def __getattr__(self, k):
        try:
            return self[k]
        except KeyError:
            raise AttributeError(f"summary has no key {k!r} (keys: {', '.join(self)})") from None

    def __dir__(self):
        return sorted(set(dir(dict)) | {k for k in self if isinstance(k, str) and k.isidentifier()})


def _wrap(v):
    if isinstance(v, dict) and not isinstance(v, Summary):
        return Summary(v)
    if isinstance(v, list):
        return [_wrap(x) for x in v]
    return v


class Snapshots:
    """The snapshots of the fragmentation phase in fragmentation.h5, read when indexed:
    ``snaps[i]`` a dict of arrays (id, type, x [m], v [m/s], mass [kg], h [m], rho [kg/m^3],
    e [J/kg], S [Pa], D, p [Pa]) with ``time`` [s]; ``snaps.times`` [s]; ``len``, iteration."""

    def __init__(self, path):
        import h5py

        self.path = path
        with h5py.File(path, "r") as f:
            self._names = sorted(f["snapshots"])
            self.times = np.array([float(f["snapshots"][n].attrs["time"]) for n in self._names])

    def __len__(self):
        return len(self._names)

    def __getitem__(self, i):
        from .engine.sph_output import read_snapshot

        n = len(self._names)
        if not -n <= i < n:
            raise IndexError(f"snapshot {i}: {self.path} holds {n}")
        return read_snapshot(self.path, i)

    def __iter__(self):
        return (self[i] for i in range(len(self)))

    def __repr__(self):
        return f"Snapshots({self.path!r}: {len(self)} at t = {', '.join(f'{t:g}' for t in self.times)} s)"


class Results:
    """Everything a run wrote in one folder, read when first asked for (:func:`load`).

    ``dir``; ``scene`` (:class:`pyrotsph.scene.Scene`); ``summary`` (:class:`Summary`,
    summary.json); ``family`` (:class:`pyrotsph.family.Fragments` of family.h5, largest first;
    no ``labels``); ``sfd`` (:class:`pyrotsph.family.SFD`) and ``sfd_fit``
    (:class:`pyrotsph.family.SFDFit`); ``snapshots`` (:class:`Snapshots`) and ``diagnostics``
    (name -> array, one row per record) of fragmentation.h5; ``end_state``
    (:class:`pyrotsph.phases.end_state.Reaccumulated`, reaccumulated.h5); ``nbody_history``
    (name -> array, one row per chunk of the N-body phase: t [s], n, largest_mass [kg], escaped,
    merges, ...); ``stationary`` (the Results of <dir>/stationary, or None); ``missing`` (the
    analysis outputs not on disk). A part whose file is not there raises FileNotFoundError.
    """

    def __init__(self, out):
        self.dir = os.path.expanduser(os.fspath(out))
        self._cache = {}
        if not any(os.path.isfile(self._path(n)) for n in ("summary.json", "reaccumulated.h5", "fragmentation.h5")):
            raise FileNotFoundError(f"{self.dir}: no results of a pyrotsph run here (none of summary.json, "
                                    "reaccumulated.h5, fragmentation.h5)")

    def _path(self, name):
        return os.path.join(self.dir, name)

    def _need(self, name):
        path = self._path(name)
        if not os.path.isfile(path):
            raise FileNotFoundError(f"{path}: no such file (docs/output.md: which step writes it)")
        return path

    def _once(self, name, make):
        if name not in self._cache:
            self._cache[name] = make()
        return self._cache[name]

    @property
    def summary(self) -> Summary:
        def make():
            with open(self._need("summary.json")) as f:
                return Summary(json.load(f))
        return self._once("summary", make)

    @property
    def scene(self):
        def make():
            from .engine.sph_output import scene_of
            from .phases.end_state import scene_from_saved

            if os.path.isfile(self._path("summary.json")):
                d = self.summary["scene"]
            elif os.path.isfile(self._path("reaccumulated.h5")):
                d = self.end_state.scene
            else:
                d = scene_of(self._path("fragmentation.h5"))
            return scene_from_saved(d, self.dir)
        return self._once("scene", make)

    @property
    def family(self):
        def make():
            import h5py

            from .family import Fragments

            with h5py.File(self._need("family.h5"), "r") as f:
                g = f["fragments"]
                kw = {k: g[k][()] for k in ("mass", "diameter", "position", "velocity", "spin", "angular_momentum",
                                            "moment_of_inertia", "n_members")}
            return Fragments(labels=np.zeros(0, dtype=int), **kw)
        return self._once("family", make)

    @property
    def sfd(self):
        def make():
            import h5py

            from .family import SFD

            with h5py.File(self._need("family.h5"), "r") as f:
                return SFD(diameter=f["sfd/diameter"][()], count=f["sfd/count"][()])
        return self._once("sfd", make)

    @property
    def sfd_fit(self):
        """The SFD's power-law fit as written in summary.json (None for a summary of before)."""
        from .family import SFDFit

        fit = (self.summary.get("sfd") or {}).get("fit")
        if not fit:
            return None
        import dataclasses

        kw = {f.name: fit.get(f.name) for f in dataclasses.fields(SFDFit)}
        for k in ("slope", "slope_error", "d_max"):
            kw[k] = math.nan if kw[k] is None else float(kw[k])
        return SFDFit(**kw)

    @property
    def snapshots(self) -> Snapshots:
        return self._once("snapshots", lambda: Snapshots(self._need("fragmentation.h5")))

    @property
    def trajectory(self) -> str:
        """The path of trajectory.h5md (H5MD: every particle in every frame; docs/output.md)."""
        return self._need("trajectory.h5md")

    @property
    def diagnostics(self) -> dict:
        from .engine.sph_output import read_diagnostics

        return self._once("diagnostics", lambda: read_diagnostics(self._need("fragmentation.h5")))

    @property
    def end_state(self):
        from .phases.end_state import FILENAME, load as load_state

        return self._once("end_state", lambda: load_state(self._need(FILENAME)))

    @property
    def nbody_history(self) -> dict:
        def make():
            h = self.end_state.history
            if h:
                return dict(h)
            old = self._path(os.path.join("nbody", "result.npz"))  # a run of before: the N-body result file
            if os.path.isfile(old):
                from .phases.end_state import history_columns
                from .phases.nbody import load_result

                return history_columns(load_result(old).history)
            return {}
        return self._once("nbody_history", make)

    @property
    def stationary(self):
        sub = self._path(STATIONARY)
        return self._once("stationary", lambda: Results(sub) if os.path.isdir(sub) and any(
            os.path.isfile(os.path.join(sub, n)) for n in ("summary.json", "reaccumulated.h5")) else None)

    @property
    def missing(self) -> list[str]:
        return missing(self.scene, self.dir)

    def __repr__(self):
        have = [n for n in ("summary.json", "family.h5", "fragmentation.h5", "reaccumulated.h5")
                if os.path.isfile(self._path(n))]
        return f"Results({self.dir!r}: {', '.join(have)})"


def load(out) -> Results:
    """The results of the run in folder ``out`` (:class:`Results`); FileNotFoundError if it
    holds none."""
    return Results(out)
