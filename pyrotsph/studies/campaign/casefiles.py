"""A case's files and state: its scene.toml, status.json and :func:`case_state`."""
from __future__ import annotations

import json
import os
import socket

from ...scene import Scene
from .planning import Case, _loadable


def _toml_value(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise TypeError(f"cannot write {v!r} to TOML")


def scene_toml(scene: Scene) -> str:
    """The scene as a TOML text that load_scene reads back to the same scene."""
    d = _loadable(scene)
    lines = [f"name = {_toml_value(d.pop('name'))}"]
    for sec, tab in d.items():
        lines.append(f"\n[{sec}]")
        lines += [f"{k} = {_toml_value(v)}" for k, v in tab.items() if not isinstance(v, dict)]
        for k, v in tab.items():  # sub-tables (e.g. reaccumulation.granular) after the plain keys
            if isinstance(v, dict):
                lines.append(f"\n[{sec}.{k}]")
                lines += [f"{kk} = {_toml_value(vv)}" for kk, vv in v.items()]
    return "\n".join(lines) + "\n"


def _write_json(path, obj):
    tmp = f"{path}.tmp{os.getpid()}"
    with open(tmp, "w") as f:
        json.dump(obj, f, indent=1, default=str)
    os.replace(tmp, path)


def read_status(case: Case) -> dict | None:
    try:
        with open(case.status_file) as f:
            return json.load(f)
    except (OSError, ValueError):
        return None


def _alive(pid):
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError, TypeError, OverflowError):
        return True
    return True


def case_state(case: Case) -> str:
    """"done" (summary.json exists), "running" (by a live process on this host), "interrupted"
    (a run that stopped before its end), "failed" (see status.json's error) or "pending"."""
    if os.path.exists(case.summary_file):
        return "done"
    st = read_status(case)
    if st is None:
        return "pending"
    state = st.get("state")
    if state == "running":
        if st.get("host") == socket.gethostname() and _alive(st.get("pid")):
            return "running"
        return "interrupted"
    return state if state in ("failed", "interrupted") else "pending"
