"""Planning a campaign: the campaign file (its keys, checked by :func:`campaign_from_dict`), the
case matrix (axes, zip groups, still twins) and :class:`Case` / :class:`Campaign`."""
from __future__ import annotations

import dataclasses
import itertools
import json
import os

try:  # Python >= 3.11
    import tomllib
except ImportError:  # pragma: no cover
    import tomli as tomllib

from ...scene import MATERIAL_KEYS, Scene, SceneError, _SECTIONS, scene_from_dict

CAMPAIGN_KEYS = ("name", "out", "base", "axes", "zip", "ranks", "still_twins", "launcher")
DEFAULT_LAUNCHER = "mpirun -np {ranks}"
STILL = "still"

# short labels of common axes in the readable case names
_SHORT = {"target.period_h": "P", "target.spin_fraction": "w", "target.diameter": "D",
          "target.particles": "N", "impactor.angle_deg": "phi", "impactor.q_ratio": "Q",
          "impactor.diameter": "d", "impactor.speed": "v"}


class CampaignError(SceneError):
    """A campaign file is invalid; the message starts with the key (or case) at fault."""


def _err(path, msg):
    raise CampaignError(f"{path}: {msg}")


# ---------------------------------------------------------------------------------------------
# the campaign file -> cases
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Case:
    """One scene of the matrix. ``values`` maps each axis (dotted field) to its value here
    ("still" kept as given); ``role`` is "case" (from the axes) or "still-twin" (added for
    mu_ej); ``twin`` the ID of the still twin (its own ID for a still case, None without)."""
    index: int
    id: str
    name: str
    scene: Scene
    values: dict
    role: str
    twin: str | None
    dir: str

    @property
    def scene_file(self):
        return os.path.join(self.dir, "scene.toml")

    @property
    def status_file(self):
        return os.path.join(self.dir, "status.json")

    @property
    def summary_file(self):
        return os.path.join(self.dir, "summary.json")

    @property
    def log_file(self):
        return os.path.join(self.dir, "run.log")

    @property
    def still(self):
        return self.scene.target.omega(self.scene.material.rho0) == 0.0


@dataclasses.dataclass
class Campaign:
    name: str
    out: str
    ranks: int | None  # MPI ranks per case; None: the cores shared among the jobs
    launcher: str
    axes: list
    cases: list
    path: str | None = None

    @property
    def csv_file(self):
        return os.path.join(self.out, "campaign.csv")

    @property
    def h5_file(self):
        return os.path.join(self.out, "campaign.h5")

    def case(self, k):
        if not isinstance(k, int) or not 0 <= k < len(self.cases):
            _err("--case", f"must be an index 0..{len(self.cases) - 1}, got {k!r}")
        return self.cases[k]


def _flatten(path, v, out):
    """Nested tables of lists -> {"section.field": [values]} (dotted TOML keys nest)."""
    if isinstance(v, dict):
        for k, vv in v.items():
            _flatten(f"{path}.{k}" if path else k, vv, out)
    else:
        out[path] = v


def _check_axis(where, path, values):
    parts = path.split(".")
    if len(parts) != 2 or parts[0] not in _SECTIONS:
        _err(f"{where}.{path}", f"expected section.field with a section of {', '.join(_SECTIONS)}")
    sec, key = parts
    if sec == "material":
        if key not in MATERIAL_KEYS and key != "preset":
            _err(f"{where}.{path}", f"unknown material constant (known: preset, {', '.join(sorted(MATERIAL_KEYS))})")
    else:
        names = {f.name for f in dataclasses.fields(_SECTIONS[sec])}
        if key not in names:
            _err(f"{where}.{path}", f"unknown key (known: {', '.join(sorted(names))})")
    if path in ("output.dir", "stabilization.cache_dir"):
        _err(f"{where}.{path}", "is set by the campaign, not an axis")
    if not isinstance(values, list) or not values:
        _err(f"{where}.{path}", f"expected a non-empty list of values, got {values!r}")
    for v in values:
        if isinstance(v, (dict, list)):
            _err(f"{where}.{path}", f"values must be numbers, strings or booleans, got {v!r}")
        if v == STILL and path not in ("target.period_h", "target.spin_fraction"):
            _err(f"{where}.{path}", '"still" is a value of target.period_h or target.spin_fraction only')
    return values


def _loadable(scene: Scene) -> dict:
    """A scene as the dict scene_from_dict reads (materials flat, no None values)."""
    d = scene.to_dict()
    mat = d.pop("material")
    d["material"] = {"preset": mat["preset"], **mat["overrides"]}
    for sec in list(d):
        if isinstance(d[sec], dict):
            d[sec] = {k: (list(v) if isinstance(v, tuple) else
                          {kk: vv for kk, vv in v.items() if vv is not None} if isinstance(v, dict) else v)
                      for k, v in d[sec].items() if v is not None}
    if d.get("impactor") is None:
        d.pop("impactor", None)
    return d


def _set(d, path, value):
    sec, key = path.split(".")
    if value == STILL:
        d["target"]["period_h"] = 0.0
        d["target"].pop("spin_fraction", None)
        return
    d.setdefault(sec, {})[key] = value
    exclusive = {"target.period_h": "spin_fraction", "target.spin_fraction": "period_h",
                 "impactor.diameter": "q_ratio", "impactor.q_ratio": "diameter"}
    if path in exclusive:
        d[sec].pop(exclusive[path], None)


def _resolve(d, where) -> Scene:
    try:
        scene = scene_from_dict(d)
    except SceneError as e:
        raise CampaignError(f"{where}: {e}") from None
    if scene.impactor is None:
        _err(where, "a campaign case needs an impactor")
    if scene.target.omega(scene.material.rho0) == 0.0:  # one spelling of "still" for the hash
        scene.target.period_h, scene.target.spin_fraction = 0.0, None
    return scene


def physics_key(scene: Scene) -> str:
    """Hash of everything in the scene that changes the result (not name, output or caches;
    ``Scene.key``: fields at their defaults left out)."""
    return scene.key(length=64)


def _fmt(v):
    if isinstance(v, bool):
        return str(v).lower()
    if isinstance(v, (int, float)):
        return f"{v:g}".replace("+", "")  # 1e+06 -> 1e06: scene names allow no "+"
    return "".join(c if c.isalnum() or c in "._-" else "_" for c in str(v))


def _readable(values):
    parts = [f"{_SHORT.get(p, p.split('.')[1])}{_fmt(v)}" for p, v in values.items()]
    return ("_".join(parts) or "case")[:52]


def load_campaign(path) -> Campaign:
    """Read and expand a campaign TOML file (relative ``base`` paths: from the file's folder)."""
    path = os.fspath(path)
    try:
        with open(path, "rb") as f:
            d = tomllib.load(f)
    except tomllib.TOMLDecodeError as e:
        raise CampaignError(f"{path}: not valid TOML: {e}") from None
    return campaign_from_dict(d, base_dir=os.path.dirname(os.path.abspath(path)), path=path)


def campaign_from_dict(d, *, base_dir=".", path=None) -> Campaign:
    """Expand a campaign dict (the TOML file's content) into its cases."""
    name, out, ranks, launcher, twins = _options(d)
    base_d = _base_dict(d, base_dir)
    dims, axis_names = _dims(d)
    cases = _cases(dims, base_d, os.path.join(out, "cases"), twins)
    return Campaign(name=name, out=out, ranks=ranks, launcher=launcher, axes=axis_names, cases=cases, path=path)


def _options(d):
    """The campaign's own keys, checked: (name, out, ranks, launcher, still_twins)."""
    if not isinstance(d, dict):
        _err("campaign", "expected a table")
    for k in d:
        if k not in CAMPAIGN_KEYS:
            _err(k, f"unknown key (known: {', '.join(CAMPAIGN_KEYS)})")
    name = d.get("name", "campaign")
    if not isinstance(name, str) or not name or len(name) > 64:
        _err("name", f"expected a short name, got {name!r}")
    out = d.get("out", os.path.join("out", name))
    if not isinstance(out, str) or not out:
        _err("out", f"expected a folder path, got {out!r}")
    out = os.path.abspath(os.path.expanduser(out))
    ranks = d.get("ranks")
    if ranks is not None and (isinstance(ranks, bool) or not isinstance(ranks, int) or ranks < 1):
        _err("ranks", f"expected a positive integer (MPI ranks per case), got {ranks!r}")
    launcher = d.get("launcher", DEFAULT_LAUNCHER)
    if not isinstance(launcher, str) or "{ranks}" not in launcher:
        _err("launcher", f'expected a command with "{{ranks}}" in it, e.g. "{DEFAULT_LAUNCHER}", got {launcher!r}')
    twins = d.get("still_twins", True)
    if not isinstance(twins, bool):
        _err("still_twins", f"expected true or false, got {twins!r}")
    return name, out, ranks, launcher, twins


def _base_dict(d, base_dir):
    """The base scene (inline table or TOML file), resolved, as a loadable dict."""
    base = d.get("base")
    if isinstance(base, str):
        bpath = os.path.join(base_dir, os.path.expanduser(base))
        try:
            with open(bpath, "rb") as f:
                base = tomllib.load(f)
        except (OSError, tomllib.TOMLDecodeError) as e:
            _err("base", f"cannot read the scene {bpath}: {e}")
    if not isinstance(base, dict):
        _err("base", "expected an inline table [base] or the path of a scene TOML file")
    base_scene = _resolve(base, "base")
    return _loadable(base_scene)


def _dims(d):
    """The dimensions of the product: each axis alone, then each zip group (values advance
    together); returns (dims, the axis names in order)."""
    dims, seen = [], set()
    axes = {}
    _flatten("", d.get("axes", {}), axes)
    for p, vals in axes.items():
        dims.append([(p, v) for v in _check_axis("axes", p, vals)])
        seen.add(p)
    zips = d.get("zip", [])
    if isinstance(zips, dict):
        zips = [zips]
    if not isinstance(zips, list):
        _err("zip", "expected [[zip]] tables of equally long lists")
    for i, z in enumerate(zips):
        flat = {}
        _flatten("", z, flat)
        if not flat:
            _err(f"zip[{i}]", "is empty")
        lens = {p: len(_check_axis(f"zip[{i}]", p, v)) for p, v in flat.items()}
        if len(set(lens.values())) != 1:
            _err(f"zip[{i}]", f"zipped axes need equally long lists, got lengths {lens}")
        n = next(iter(lens.values()))
        dims.append([tuple((p, flat[p][k]) for p in flat) for k in range(n)])
        for p in flat:
            if p in seen:
                _err(f"zip[{i}].{p}", "is already an axis")
            seen.add(p)
    axis_names = []
    for dim in dims:
        first = dim[0]
        axis_names += [q for q, _ in first] if isinstance(first[0], tuple) else [first[0]]
    return dims, axis_names


def _cases(dims, base_d, case_dir, twins):
    """The case matrix: one case per combination of ``dims`` on the base scene dict, then the
    still twins (cases of the same physics are one case)."""
    cases, by_key = [], {}

    def add(scene, values, role):
        key = physics_key(scene)
        if key in by_key:
            return by_key[key]
        cid = f"{_readable(values)}-{key[:8]}"
        scene.name = cid[:64]
        scene.output.dir = os.path.join(case_dir, cid)
        c = Case(index=len(cases), id=cid, name=_readable(values), scene=scene, values=dict(values),
                 role=role, twin=None, dir=scene.output.dir)
        try:
            scene.validate()
        except SceneError as e:
            raise CampaignError(f"case {cid}: {e}") from None
        cases.append(c)
        by_key[key] = c
        return c

    for combo in itertools.product(*dims):
        values = {}
        for item in combo:
            for p, v in (item if isinstance(item[0], tuple) else (item,)):
                values[p] = v
        sd = json.loads(json.dumps(base_d))
        for p, v in values.items():
            _set(sd, p, v)
        where = "case " + ", ".join(f"{p} = {v!r}" for p, v in values.items())
        add(_resolve(sd, where), values, "case")
    n_axis = len(cases)
    for c in cases[:n_axis]:
        if c.still:
            c.twin = c.id
            continue
        if not twins:
            continue
        sd = _loadable(c.scene)
        _set(sd, "target.period_h", STILL)
        tv = {p: v for p, v in c.values.items() if p not in ("target.period_h", "target.spin_fraction")}
        tv["target.period_h"] = STILL
        c.twin = add(_resolve(sd, f"still twin of {c.id}"), tv, "still-twin").id
    for c in cases[n_axis:]:
        c.twin = c.id
    return cases
