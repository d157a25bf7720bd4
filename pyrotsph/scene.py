"""A scene: the small declarative description of an impact experiment (TOML or Python).

Everything is validated here, in one place, with errors that name the field and the allowed
range; :mod:`pyrotsph.engine.commands` turns a validated scene into LAMMPS commands. Units are SI,
except where a field name says otherwise (``period_h`` in hours, ``angle_deg`` in degrees).

    from pyrotsph.scene import Impactor, Scene, Target, load_scene
    scene = load_scene("inputs/default.toml")
    scene = Scene(target=Target(diameter=10e3, particles=5000, period_h=3.0),
                  impactor=Impactor(q_ratio=0.3, speed=5000.0, angle_deg=45.0)).validate()
"""
from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import re
from dataclasses import dataclass, field
from typing import Any

try:  # Python >= 3.11
    import tomllib
except ImportError:  # pragma: no cover
    import tomli as tomllib

from . import physics
from .particles import LATTICES

_NAME = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}$")


class SceneError(ValueError):
    """A scene field is invalid; the message starts with the field's dotted name."""


def _err(path, msg):
    raise SceneError(f"{path}: {msg}")


def _num(path, v, lo=None, hi=None, lo_open=False, hi_open=False, integer=False):
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        _err(path, f"expected a number, got {v!r}")
    if isinstance(v, float) and not math.isfinite(v):
        _err(path, f"expected a finite number, got {v!r}")
    if integer and int(v) != v:
        _err(path, f"expected an integer, got {v!r}")
    try:
        v = int(v) if integer else float(v)
    except OverflowError:  # an int beyond the float range
        _err(path, f"expected a finite number, got {v!r}")
    if not math.isfinite(v):
        _err(path, f"expected a finite number, got {v!r}")
    if lo is not None and (v < lo or (lo_open and v == lo)):
        _err(path, f"must be {'>' if lo_open else '>='} {lo:g}, got {v:g}")
    if hi is not None and (v > hi or (hi_open and v == hi)):
        _err(path, f"must be {'<' if hi_open else '<='} {hi:g}, got {v:g}")
    return v


def _choice(path, v, choices):
    if v not in choices:
        _err(path, f"must be one of {', '.join(map(repr, choices))}, got {v!r}")
    return v


def _bool(path, v):
    if not isinstance(v, bool):
        _err(path, f"expected true or false, got {v!r}")
    return v


def _vec3(path, v):
    if not isinstance(v, (list, tuple)) or len(v) != 3:
        _err(path, f"expected 3 numbers, got {v!r}")
    out = tuple(_num(f"{path}[{k}]", x) for k, x in enumerate(v))
    if math.hypot(*out) == 0.0:
        _err(path, "must not be the zero vector")
    return out


# pair_coeff keywords a material may override, with their allowed ranges (lo, hi, lo_open)
MATERIAL_KEYS = {
    "rho0": (0, None, True), "till_A": (0, None, True), "till_B": (0, None, False),
    "till_a": (0, None, False), "till_b": (0, None, False), "till_alpha": (0, None, False),
    "till_beta": (0, None, False), "till_u0": (0, None, True), "u_iv": (0, None, False),
    "u_cv": (0, None, True), "shear": (0, None, False), "yield": (0, None, False),
    "u_melt": (0, None, True), "weibull_k": (0, None, True), "weibull_m": (0, None, True),
    "cg_frac": (0, 1, True), "cs_floor": (0, None, False),
}


@dataclass
class Material:
    """A material: a preset of the plugin (``basalt``) with keyword overrides in SI units, and the
    specific internal energy both bodies start with."""
    preset: str = "basalt"
    overrides: dict = field(default_factory=dict)
    # [J/kg] of target and impactor at the start of the stabilisation. 0: a cold body, in
    # equilibrium at rho0 under no pressure. OpenSPH's collision preset starts at 1e3 J/kg, whose
    # thermal pressure (~5 MPa at rho0) its 10 s stabilisation does not relax: the target then
    # shatters without any impact (docs/reference.md)
    initial_energy: float = 0.0

    def validate(self, path="material"):
        _choice(f"{path}.preset", self.preset, ("basalt",))
        self.initial_energy = _num(f"{path}.initial_energy", self.initial_energy, 0, 1e7)
        for k, v in self.overrides.items():
            if k not in MATERIAL_KEYS:
                _err(f"{path}.{k}", f"unknown material constant (known: {', '.join(sorted(MATERIAL_KEYS))})")
            lo, hi, lo_open = MATERIAL_KEYS[k]
            _num(f"{path}.{k}", v, lo, hi, lo_open=lo_open)
        u_iv = self.overrides.get("u_iv", 4.72e6)
        u_cv = self.overrides.get("u_cv", 1.82e7)
        if u_cv <= u_iv:
            _err(f"{path}.u_cv", f"must exceed u_iv ({u_iv:g}), got {u_cv:g}")

    @property
    def rho0(self) -> float:
        return float(self.overrides.get("rho0", 2700.0))


@dataclass
class Target:
    """The target: a homogeneous sphere at rest at the origin, spinning about ``spin_axis``."""
    diameter: float = 10e3  # [m]
    particles: int = 5000  # approximate SPH particle count
    period_h: float | None = 3.0  # spin period [hours]; None or 0 = not spinning
    spin_fraction: float | None = None  # alternatively: omega / omega_crit
    spin_axis: tuple = (0.0, 0.0, 1.0)
    frame: str = "inertial"  # or "corotating"
    # the lattice the sphere is cut from (particles.sphere; the impactor's too): "fcc" (the
    # default: mirror-symmetric, so the +phi and -phi impacts see mirror images; docs/convergence.md,
    # "Lattice handedness"), "hcp" (the default before: its twins differ by 6-21 %) or "cubic"
    lattice: str = "fcc"

    def validate(self, path="target"):
        self.diameter = _num(f"{path}.diameter", self.diameter, 0, 1e7, lo_open=True)  # <= 10,000 km
        self.particles = _num(f"{path}.particles", self.particles, 50, 5e7, integer=True)
        if self.period_h is not None and self.spin_fraction is not None:
            _err(f"{path}.spin_fraction", "give either period_h or spin_fraction, not both")
        if self.period_h is not None:
            self.period_h = _num(f"{path}.period_h", self.period_h, 0)
        if self.spin_fraction is not None:
            self.spin_fraction = _num(f"{path}.spin_fraction", self.spin_fraction, 0, 2.0)
        self.spin_axis = _vec3(f"{path}.spin_axis", self.spin_axis)
        _choice(f"{path}.frame", self.frame, ("inertial", "corotating"))
        _choice(f"{path}.lattice", self.lattice, LATTICES)

    def omega(self, rho0: float) -> float:
        """Spin rate [rad/s]."""
        if self.spin_fraction is not None:
            return self.spin_fraction * physics.critical_omega(rho0)
        if not self.period_h:
            return 0.0
        return 2.0 * math.pi / (self.period_h * 3600.0)

    def omega_vector(self, rho0):
        a = self.spin_axis
        n = math.sqrt(sum(c * c for c in a))
        w = self.omega(rho0)
        return tuple(w * c / n for c in a)


@dataclass
class Impactor:
    """The impactor: its size from ``diameter`` [m] or ``q_ratio`` = Q/Q*_D (Benz & Asphaug 1999)."""
    diameter: float | None = None
    q_ratio: float | None = 0.3
    speed: float = 5000.0  # [m/s]
    angle_deg: float = 45.0  # > 0 prograde, < 0 retrograde (target spin about +z)
    gap: float = 2.0  # time to the first SPH contact, in target smoothing lengths travelled
    min_particles: int = 100  # at least this many SPH particles (the method's n_min); 1 = one particle

    def validate(self, path="impactor"):
        if (self.diameter is None) == (self.q_ratio is None):
            _err(f"{path}.diameter", "give exactly one of diameter or q_ratio")
        if self.diameter is not None:
            self.diameter = _num(f"{path}.diameter", self.diameter, 0, None, lo_open=True)
        if self.q_ratio is not None:
            self.q_ratio = _num(f"{path}.q_ratio", self.q_ratio, 0, 100, lo_open=True)
        self.speed = _num(f"{path}.speed", self.speed, 0, 1e5, lo_open=True)
        self.angle_deg = _num(f"{path}.angle_deg", self.angle_deg, -89.9, 89.9)
        self.gap = _num(f"{path}.gap", self.gap, 0, 100)
        self.min_particles = _num(f"{path}.min_particles", self.min_particles, 1, 1e6, integer=True)

    def resolved_diameter(self, target: Target, rho0: float) -> float:
        if self.diameter is not None:
            return self.diameter
        return physics.impactor_diameter(self.q_ratio, target.diameter, self.speed, rho0)


@dataclass
class Stabilization:
    """The stabilisation phase (REFERENCE section 6): damping toward the bulk rotation."""
    enabled: bool = True
    time: float = 100.0  # phase length [s]
    delta: float = 0.01  # initial damping coefficient [1/s]
    tolerance: float = 1e-3  # stop early (after half the time) when rms |v - v_rot| / (omega R) falls below; 0: never
    cache: bool = True
    cache_dir: str = "~/.cache/pyrotsph"

    def validate(self, path="stabilization"):
        _bool(f"{path}.enabled", self.enabled)
        _bool(f"{path}.cache", self.cache)
        self.time = _num(f"{path}.time", self.time, 0, None, lo_open=True)
        self.delta = _num(f"{path}.delta", self.delta, 0)
        self.tolerance = _num(f"{path}.tolerance", self.tolerance, 0, 1)  # 0: always the whole time
        if not isinstance(self.cache_dir, str) or "\n" in self.cache_dir:
            _err(f"{path}.cache_dir", f"expected a folder path, got {self.cache_dir!r}")


#: the "balanced" point of the accuracy-cost front (PRESETS["balanced"], docs/accuracy.md)
_BALANCED = {"numerics": {"courant": 0.25, "cd": 0.0, "theta": 0.7, "gravity_order": 3, "gravity_reuse": 2.0},
             "reaccumulation": {"dt_factor": 0.2}}
#: the library's default numerics, which are the default experiment's (inputs/default.toml): the
#: balanced preset with the compatible energy equation and the leapfrog it needs. Why: impacts are
#: what the library runs, and the standard equation gains or loses energy through one (-6 to -8 %
#: at the hand-off of a default-like scene, +84 % with a one-particle impactor: docs/output.md);
#: balanced keeps the errors at the hand-off below the flaw-seed noise at a fraction of the
#: accurate cost. A target spinning alone for a whole rotation wants scheme = "pc" with
#: energy = "standard" (docs/output.md, "Energy schemes"); so does the reference preset.
DEFAULT_NUMERICS = {**_BALANCED["numerics"], "scheme": "leapfrog", "energy": "compatible"}


@dataclass
class Numerics:
    """What runs and how accurately. A term that is off costs nothing."""
    preset: str | None = None  # a named set of values (PRESETS), applied by scene_from_dict
    end_time: float = 10.0  # fragmentation phase [s]
    courant: float = DEFAULT_NUMERICS["courant"]
    cd: float = DEFAULT_NUMERICS["cd"]  # value-to-derivative criterion (0 = off)
    cd_target_only: bool = True
    # the stress's value-to-derivative criterion on "full" dS/dt (OpenSPH's) or on the
    # damage-reduced (1 - D) dS/dt ("reduced"): the stress a nearly broken particle can hold is
    # capped at (1 - D) Y (docs/performance.md, "Time to solution at equal error")
    cd_stress: str = "full"
    # value-to-derivative scales s_q (OpenSPH's impact preset: energy 10 J/kg, deviatoric stress
    # 4e6 Pa, damage 0.25 on D^(1/3), density 100 kg/m3)
    scale_rho: float = 100.0
    scale_e: float = 10.0
    scale_S: float = 4.0e6
    scale_D: float = 0.25
    scheme: str = DEFAULT_NUMERICS["scheme"]  # "leapfrog" (kick-drift-kick) or the method's predictor-corrector "pc"
    # energy equation: "standard" du/dt = (-p div v + S:eps)/rho + AV heating, or "compatible"
    # (Owen 2014: pairwise work, kinetic + internal energy conserved; needs leapfrog; the default,
    # DEFAULT_NUMERICS). Long runs of a spinning body alone should use standard with pc: with
    # leapfrog it fails the one-rotation test (damage appears).
    energy: str = DEFAULT_NUMERICS["energy"]
    av_alpha: float = 1.5
    av_beta: float = 3.0
    balsara: bool = False
    astress: float = 0.0  # artificial stress eps (0 = off)
    correction: bool = True
    strength: bool = True
    fracture: bool = True
    gravity: bool = True
    theta: float = DEFAULT_NUMERICS["theta"]
    gravity_order: int = DEFAULT_NUMERICS["gravity_order"]
    gravity_reuse: float = DEFAULT_NUMERICS["gravity_reuse"]  # re-use the gravity tree for this long [s] (0 = every step)
    seed: int = 1234  # flaw assignment
    # method details (docs/pair_rotsph_solid.md, docs/fix_rotsph_integrate.md); OpenSPH's choice
    # in brackets where it differs from the default
    shear_pairs: str = "body"  # shear terms only within one intact body ("body"), or every pair ("all")
    damage_h: str = "initial"  # h in the damage growth c_g/(2h): at flaw assignment, or "current"
    correction_fallback: str = "pinv"  # near-singular correction tensor: pseudo-inverse [identity]
    courant_divergence: float = 0.0  # dt <= C / |div v| (0 = off) [0.005]
    accel: float = 0.25  # dt <= accel sqrt(h / |a|) (0 = off) [off in its impact presets]
    evolve_h: bool = True  # dh/dt = (h/3) div v [false: h constant]
    hooke_rotation: bool = True  # Jaumann rotation terms in Hooke's law [false]
    # switch off, before the run, the terms this scene does not need (auto_decisions; logged;
    # explicit values win; docs/accuracy.md)
    auto: bool = False

    def validate(self, path="numerics"):
        if self.preset is not None:
            _choice(f"{path}.preset", self.preset, tuple(PRESETS))
        self.end_time = _num(f"{path}.end_time", self.end_time, 0, None, lo_open=True)
        self.courant = _num(f"{path}.courant", self.courant, 0, 1, lo_open=True)
        self.cd = _num(f"{path}.cd", self.cd, 0, 10)
        for k in ("scale_rho", "scale_e", "scale_S", "scale_D"):
            setattr(self, k, _num(f"{path}.{k}", getattr(self, k), 0, None, lo_open=True))
        _choice(f"{path}.scheme", self.scheme, ("pc", "leapfrog"))
        _choice(f"{path}.energy", self.energy, ("standard", "compatible"))
        if self.energy == "compatible" and self.scheme != "leapfrog":
            _err(f"{path}.scheme", f"energy = \"compatible\" (the default) needs scheme = \"leapfrog\", got "
                 f"{self.scheme!r} (with \"pc\" set energy = \"standard\")")
        self.av_alpha = _num(f"{path}.av_alpha", self.av_alpha, 0, 10)
        self.av_beta = _num(f"{path}.av_beta", self.av_beta, 0, 20)
        self.astress = _num(f"{path}.astress", self.astress, 0, 1)
        _choice(f"{path}.cd_stress", self.cd_stress, ("full", "reduced"))
        for k in ("cd_target_only", "balsara", "correction", "strength", "fracture", "gravity"):
            _bool(f"{path}.{k}", getattr(self, k))
        if self.balsara and self.av_alpha == 0 and self.av_beta == 0:
            _err(f"{path}.balsara", "needs artificial viscosity (av_alpha or av_beta > 0)")
        self.theta = _num(f"{path}.theta", self.theta, 0, 2, lo_open=True)
        self.gravity_order = _choice(f"{path}.gravity_order", self.gravity_order, (0, 2, 3))
        self.gravity_reuse = _num(f"{path}.gravity_reuse", self.gravity_reuse, 0)
        self.seed = _num(f"{path}.seed", self.seed, 1, 2**31 - 1, integer=True)
        _choice(f"{path}.shear_pairs", self.shear_pairs, ("body", "all"))
        _choice(f"{path}.damage_h", self.damage_h, ("initial", "current"))
        _choice(f"{path}.correction_fallback", self.correction_fallback, ("pinv", "identity"))
        self.courant_divergence = _num(f"{path}.courant_divergence", self.courant_divergence, 0, 1)
        self.accel = _num(f"{path}.accel", self.accel, 0, 10)
        for k in ("evolve_h", "hooke_rotation", "auto"):
            _bool(f"{path}.{k}", getattr(self, k))


@dataclass
class Granular:
    """Soft-sphere contacts of ``reaccumulation.contacts = "granular"`` (LAMMPS pair_style
    granular: hertz/material + damping coeff_restitution, or with cohesion jkr + damping
    viscoelastic; tangential mindlin + rolling sds + twisting marshall; docs/granular.md).
    Defaults: basalt boulders, no cohesion, no merging."""
    youngs_modulus: float | None = None  # E [Pa]; None: reduced so the overlap is max_overlap r at impact_speed
    poisson_ratio: float = 0.25  # basalt
    restitution: float = 0.5  # normal coefficient of restitution
    friction: float = 0.6  # sliding friction mu_s (rock, Byerlee)
    rolling_friction: float = 0.1  # mu_roll of rolling sds
    twisting: bool = True  # twisting marshall (twisting friction from the tangential model)
    max_overlap: float = 0.01  # design overlap / radius for the reduced E
    impact_speed: float | None = None  # design speed [m/s]; None: escape speed of the hand-off mass
    steps_per_contact: float = 30.0  # time step = contact time / this
    cohesion: float = 0.0  # surface energy gamma [J/m^2] of the JKR model (pull-off 3 pi gamma R_eff); 0 = off
    merge: bool = False  # fix rotsph/merge merges pairs passing the method's tests (f_v, f_w); false: aggregates
    until: float | None = None  # hybrid: granular until this time [s] after the hand-off, then the aggregates
    # lumped and hard spheres to the end (docs/granular.md, "Hybrid"); None: granular to the end
    gravity_reuse: float = 2.0  # [s]: the gravity field held this long between evaluations (the fix's
    # `reuse`; 0 = every step): it changes on the dynamical time (~1000 s), and the tree was 78 % of a
    # step on the 20k hand-off (docs/granular.md, "Gravity")

    def validate(self, path="reaccumulation.granular"):
        if self.youngs_modulus is not None:
            self.youngs_modulus = _num(f"{path}.youngs_modulus", self.youngs_modulus, 0, None, lo_open=True)
        self.poisson_ratio = _num(f"{path}.poisson_ratio", self.poisson_ratio, -1, 0.5, lo_open=True, hi_open=True)
        self.restitution = _num(f"{path}.restitution", self.restitution, 0, 1, lo_open=True)
        self.friction = _num(f"{path}.friction", self.friction, 0, None)
        self.rolling_friction = _num(f"{path}.rolling_friction", self.rolling_friction, 0, None)
        _bool(f"{path}.twisting", self.twisting)
        self.max_overlap = _num(f"{path}.max_overlap", self.max_overlap, 0, 0.2, lo_open=True)
        if self.impact_speed is not None:
            self.impact_speed = _num(f"{path}.impact_speed", self.impact_speed, 0, None, lo_open=True)
        self.steps_per_contact = _num(f"{path}.steps_per_contact", self.steps_per_contact, 5, None)
        self.cohesion = _num(f"{path}.cohesion", self.cohesion, 0, None)
        _bool(f"{path}.merge", self.merge)
        if self.until is not None:
            self.until = _num(f"{path}.until", self.until, 0, None, lo_open=True)
        self.gravity_reuse = _num(f"{path}.gravity_reuse", self.gravity_reuse, 0, 3600.0)


@dataclass
class Reaccumulation:
    """The N-body phase after the hand-off (REFERENCE section 8; the method's Appendix A)."""
    enabled: bool = True
    end_time: float | None = None  # length [s]; None = 5 days x sqrt(R^3/GM) / that of basalt
    quiet_periods: float | None = None  # also stop after this many orbital periods without events
    dt_factor: float = 0.2  # step = dt_factor sqrt(r / |a|) (the method's N-body criterion) ...
    dt_max: float = 10.0  # ... at most this [s]
    restitution_n: float = 0.5  # normal coefficient of restitution of bounces
    restitution_t: float = 1.0  # tangential coefficient (1 = no friction)
    merge_speed_factor: float = 4.0  # f_v: merge if f_v |dv|^2 < v_esc^2 (the method's N-body preset: 4)
    merge_spin_factor: float = 1.0  # f_w: merge if f_w |w|^2 <= G M / r^3
    overlap: str = "pass"  # pass (merge if bound and sub-critical, else let pass), glue, merge, repel
    sublimation_energy: float | None = None  # remove SPH particles above this u [J/kg]
    escape_radius: float = 20.0  # record and remove unbound spheres beyond this [target radii]
    theta: float = 0.5  # gravity opening angle of the N-body phase
    contacts: str = "hard"  # hard: the method's merge/bounce; granular: LAMMPS soft contacts (docs/granular.md)
    granular: Granular = field(default_factory=Granular)  # settings of contacts = "granular"

    def validate(self, path="reaccumulation"):
        _bool(f"{path}.enabled", self.enabled)
        if self.end_time is not None:
            self.end_time = _num(f"{path}.end_time", self.end_time, 0, None, lo_open=True)
        if self.quiet_periods is not None:
            self.quiet_periods = _num(f"{path}.quiet_periods", self.quiet_periods, 0, None, lo_open=True)
        self.dt_factor = _num(f"{path}.dt_factor", self.dt_factor, 0, 10, lo_open=True)
        self.dt_max = _num(f"{path}.dt_max", self.dt_max, 0, None, lo_open=True)
        self.restitution_n = _num(f"{path}.restitution_n", self.restitution_n, 0, 1)
        self.restitution_t = _num(f"{path}.restitution_t", self.restitution_t, 0, 1)
        self.merge_speed_factor = _num(f"{path}.merge_speed_factor", self.merge_speed_factor, 0, None, lo_open=True)
        self.merge_spin_factor = _num(f"{path}.merge_spin_factor", self.merge_spin_factor, 0, None, lo_open=True)
        _choice(f"{path}.overlap", self.overlap, ("pass", "glue", "merge", "repel"))
        if self.sublimation_energy is not None:
            self.sublimation_energy = _num(f"{path}.sublimation_energy", self.sublimation_energy, 0, None, lo_open=True)
        self.escape_radius = _num(f"{path}.escape_radius", self.escape_radius, 2, 1e4)
        self.theta = _num(f"{path}.theta", self.theta, 0, 2, lo_open=True)
        _choice(f"{path}.contacts", self.contacts, ("hard", "granular"))
        if isinstance(self.granular, dict):
            names = {f.name for f in dataclasses.fields(Granular)}
            for k in self.granular:
                if k not in names:
                    _err(f"{path}.granular.{k}", f"unknown key (known: {', '.join(sorted(names))})")
            self.granular = Granular(**self.granular)
        if not isinstance(self.granular, Granular):
            _err(f"{path}.granular", "expected a table")
        self.granular.validate(f"{path}.granular")


@dataclass
class Output:
    """Where results go and how often [s of simulated time]."""
    dir: str = "out"
    snapshots: int = 10  # snapshots of the fragmentation phase in the HDF5 file and dumps
    dump: bool = True  # LAMMPS dump files (OVITO/MDAnalysis)
    checkpoint_every: float = 600.0  # wall-clock seconds between checkpoints (> 0; checked per chunk)

    def validate(self, path="output"):
        if not isinstance(self.dir, str) or not re.fullmatch(r"[A-Za-z0-9_./~+-]+", self.dir):
            _err(f"{path}.dir", f"use letters, digits and _ . / ~ + - only, got {self.dir!r}")
        self.snapshots = _num(f"{path}.snapshots", self.snapshots, 1, 10000, integer=True)
        _bool(f"{path}.dump", self.dump)
        self.checkpoint_every = _num(f"{path}.checkpoint_every", self.checkpoint_every, 0, lo_open=True)


@dataclass
class Scene:
    name: str = "impact"
    material: Material = field(default_factory=Material)
    target: Target = field(default_factory=Target)
    impactor: Impactor | None = field(default_factory=Impactor)  # None: target only
    stabilization: Stabilization = field(default_factory=Stabilization)
    numerics: Numerics = field(default_factory=Numerics)
    reaccumulation: Reaccumulation = field(default_factory=Reaccumulation)
    output: Output = field(default_factory=Output)

    def validate(self) -> "Scene":
        if not isinstance(self.name, str) or not _NAME.fullmatch(self.name):
            _err("name", f"use 1-64 letters, digits, _ . - (no spaces, newlines or commands), got {self.name!r}")
        self.material.validate()
        self.target.validate()
        if self.impactor is not None:
            self.impactor.validate()
        self.stabilization.validate()
        self.numerics.validate()
        self.reaccumulation.validate()
        self.output.validate()
        if self.impactor is not None:
            t_contact = self.contact_time()
            if self.numerics.end_time <= t_contact:
                _err("numerics.end_time", f"the hand-off ({self.numerics.end_time:g} s, the end of the "
                     f"fragmentation phase) must come after the impact (contact at {t_contact:.3g} s)")
        return self

    def target_h(self) -> float:
        """Initial smoothing length of the target particles [m]: eta (V/N)^(1/3)."""
        vol = math.pi / 6.0 * self.target.diameter**3
        return 1.3 * (vol / self.target.particles) ** (1.0 / 3.0)

    def contact_time(self) -> float:
        """Time [s] of the first SPH contact (a target-impactor pair within h_i + h_j): the
        impactor is placed `gap` target smoothing lengths of travel before it."""
        return self.impactor.gap * self.target_h() / self.impactor.speed

    # --- derived quantities ---
    @property
    def omega(self):
        return self.target.omega_vector(self.material.rho0)

    def to_dict(self) -> dict:
        return dataclasses.asdict(self)

    def key_dict(self, *parts: str) -> dict:
        """The named sections (all but name and output if none are named) as dicts without the
        fields at their defaults, and without where the stabilisation cache lives: what a hash of
        the result must see. A field added to a section later, with a default that keeps the old
        behaviour, therefore leaves the keys of existing scenes (caches, finished runs, campaign
        cases) unchanged."""
        d = self.to_dict()
        parts = parts or tuple(k for k in _SECTIONS if k != "output")
        out = {}
        for p in parts:
            v = d[p]
            if p == "stabilization":
                v = {k: x for k, x in v.items() if k not in ("cache", "cache_dir")}
            out[p] = _without_defaults(v, _DEFAULT_DICTS[p]) if isinstance(v, dict) else v
        return out

    def key(self, *parts: str, length: int = 20) -> str:
        """A hash of :meth:`key_dict` (for caches and result identities)."""
        text = json.dumps(self.key_dict(*parts), sort_keys=True, default=str)
        return hashlib.sha256(text.encode()).hexdigest()[:length]


def _without_defaults(d: dict, ref: dict) -> dict:
    out = {}
    for k, v in d.items():
        if k in ref and isinstance(v, dict) and isinstance(ref[k], dict):
            v = _without_defaults(v, ref[k])
            if v:
                out[k] = v
        elif k not in ref or v != ref[k]:
            out[k] = v
    return out


_SECTIONS = {"material": Material, "target": Target, "impactor": Impactor,
             "stabilization": Stabilization, "numerics": Numerics, "reaccumulation": Reaccumulation,
             "output": Output}
#: what Scene.key_dict leaves out: each section's fields at their defaults, except the numerics
#: whose defaults became the default experiment's (DEFAULT_NUMERICS, issue 24), at the values
#: they had before: the keys of existing scenes (caches, finished runs, campaign cases) stay
#: as they were, and a scene that leaves them unset gets a key of its new numerics
_DEFAULT_DICTS = {k: dataclasses.asdict(c()) for k, c in _SECTIONS.items()}
_DEFAULT_DICTS["numerics"].update({"courant": 0.25, "cd": 0.2, "theta": 0.5, "gravity_order": 3,
                                   "gravity_reuse": 0.0, "scheme": "pc", "energy": "standard"})
_DEFAULT_DICTS["target"]["lattice"] = "hcp"  # the default lattice before fcc (issue 22), likewise


#: named sets of scene values, section -> field -> value. A scene selects one with
#: ``numerics.preset``; the values it sets explicitly override the preset's (docs/scene.md).
PRESETS = {
    # the method's reference code (OpenSPH) where pyrotsph's defaults differ, for like-with-like
    # comparisons (shared/ANCHORS.md; its impact presets, core/run/jobs/Presets.cpp, and its
    # N-body job): its predictor-corrector with the standard energy equation, theta 0.5, h
    # constant, no rotation terms in Hooke's law, gravity re-used for 5 s, CFL 0.2
    # + divergence criterion 0.005 (its impact presets use neither the value-to-derivative nor the
    # acceleration criterion: TIMESTEPPING_CRITERION = COURANT | DIVERGENCE),
    # identity fallback of the correction tensor, damage growth with the h at flaw assignment,
    # shear only within intact bodies, f_v = 4, hand-off at 10 s, impactor >= 100 particles, and
    # its HexagonalPacking, which is our hcp (the same stacking, the same handedness)
    "reference": {
        "target": {"lattice": "hcp"},
        "numerics": {"scheme": "pc", "energy": "standard", "theta": 0.5, "evolve_h": False, "hooke_rotation": False,
                     "gravity_reuse": 5.0, "courant": 0.2,
                     "courant_divergence": 0.005, "cd": 0.0, "accel": 0.0, "correction_fallback": "identity",
                     "damage_h": "initial", "shear_pairs": "body", "end_time": 10.0},
        "reaccumulation": {"merge_speed_factor": 4.0, "merge_spin_factor": 1.0, "overlap": "pass",
                           "dt_factor": 0.2, "dt_max": 10.0},
        "impactor": {"min_particles": 100},
    },
    # points of the accuracy-cost front measured by the harness (pyrotsph accuracy; docs/accuracy.md,
    # the default scene at 4000 particles): the numerics whose errors at the hand-off stay below
    # the flaw-seed noise of a single run, at decreasing cost. None of them changes the resolution
    # (target.particles), the dominant error, or the physics choices (energy scheme, hand-off time,
    # merging limits), which changed the results beyond the noise.
    # accurate: the harness's reference numerics (gravity to the tree's best every step, C = 0.2)
    "accurate": {"numerics": {"courant": 0.2, "cd": 0.2, "theta": 0.5, "gravity_order": 3, "gravity_reuse": 0.0},
                 "reaccumulation": {"dt_factor": 0.2}},
    # balanced: C = 0.25, no value-to-derivative criterion (at 100 km it held dt at 1e-4 s: 37x the
    # steps), theta 0.7 and the gravity field re-used for 2 s
    "balanced": _BALANCED,
    # fast: monopole gravity at theta 1 re-used for 2 s, no value-to-derivative criterion, N-body
    # step factor 0.4 (the step is held at dt_max anyway)
    "fast": {"numerics": {"courant": 0.25, "cd": 0.0, "theta": 1.0, "gravity_order": 0, "gravity_reuse": 2.0},
             "reaccumulation": {"dt_factor": 0.4}},
}


# OpenSPH's collision preset as it runs (docs/reference.md): "reference" plus its initial state,
# 1 kJ/kg in both bodies, a stabilisation of 10 s at 0.01 /s without an early stop, and the
# impactor 4 target smoothing lengths from contact. That stabilisation leaves the warm target
# breathing, under ~3 MPa of tension at its centre: it shatters without any impact as soon as
# fracture is on, and the impact then runs through rubble. For like-with-like comparisons with
# OpenSPH only; pyrotsph's default starts cold and stabilised.
_OPENSPH_START = {"impactor": {"gap": 4.0}, "material": {"initial_energy": 1.0e3},
                  "stabilization": {"time": 10.0, "delta": 0.01, "tolerance": 0.0}}
PRESETS["opensph"] = {sec: {**PRESETS["reference"].get(sec, {}), **_OPENSPH_START.get(sec, {})}
                      for sec in {*PRESETS["reference"], *_OPENSPH_START}}

def apply_preset(d: dict, name) -> dict:
    """The scene dict ``d`` with the values of preset ``name`` under its own (explicit values win)."""
    if not isinstance(name, str) or name not in PRESETS:
        _err("numerics.preset", f"must be one of {', '.join(map(repr, PRESETS))}, got {name!r}")
    out = dict(d)
    for sec, vals in PRESETS[name].items():
        mine = out.get(sec, {})
        if not isinstance(mine, dict):
            _err(sec, "expected a table")
        out[sec] = {**vals, **mine}
    return out


#: numerics.auto: a term is switched off when its estimated importance (auto_decisions) is below
#: this; each was checked with the accuracy harness (docs/accuracy.md)
AUTO_TOLERANCE = {"gravity": 0.01, "gravity_pressure": 0.1, "hooke_rotation": 0.01}


def _tensile_strength(scene: Scene) -> float:
    """Tensile strength [Pa] of the whole target: Young's modulus times the activation strain of
    its weakest flaw, (k V)^(-1/m) (Grady-Kipp flaws; the plugin's basalt constants unless overridden)."""
    o = scene.material.overrides
    K, mu = o.get("till_A", 2.67e10), o.get("shear", 2.27e10)
    k, m = o.get("weibull_k", 4.0e35), o.get("weibull_m", 9.0)
    E = 9.0 * K * mu / (3.0 * K + mu)
    V = math.pi / 6.0 * scene.target.diameter**3
    return E * (k * V) ** (-1.0 / m)


def auto_decisions(scene: Scene) -> list[dict]:
    """What ``numerics.auto`` does to this scene: one dict per term with ``field`` (dotted), the
    ``value`` auto gives it (None: left as it is), the dimensionless ``estimate`` of its importance,
    the ``tolerance`` (AUTO_TOLERANCE) and ``reason``. Depends on the scene's physics only.

    * self-gravity in the SPH phase (numerics.gravity): the speed gravity gives in the phase,
      g T / v_esc = T sqrt(2 pi G rho / 3) (phase length over the dynamical time), and the
      central overburden pressure (2 pi / 3) G rho^2 R^2 over the target's tensile strength: off
      when both are below their tolerances;
    * rotation terms in Hooke's law (numerics.hooke_rotation): the angle omega T the body turns
      during the phase: off below the tolerance (the impact's own vorticity: measured by the
      harness, docs/accuracy.md);
    * sublimation (reaccumulation.sublimation_energy): no particle can exceed it when v_imp^2 / 2
      (all the impact energy in the impactor's mass) is below it: off."""
    n, out = scene.numerics, []
    rho, R, T = scene.material.rho0, 0.5 * scene.target.diameter, n.end_time
    i_v = T * math.sqrt(2.0 * math.pi * physics.G * rho / 3.0)
    i_p = (2.0 * math.pi / 3.0) * physics.G * rho**2 * R**2 / _tensile_strength(scene)
    tv, tp = AUTO_TOLERANCE["gravity"], AUTO_TOLERANCE["gravity_pressure"]
    off = i_v < tv and i_p < tp
    out.append({"field": "numerics.gravity", "value": False if off else None,
                "estimate": {"g_T_over_v_esc": i_v, "overburden_over_strength": i_p},
                "tolerance": {"g_T_over_v_esc": tv, "overburden_over_strength": tp}, "reason": f"self-gravity in the SPH phase: g T / v_esc = {i_v:.3g} (tolerance {tv:g}), "
                f"overburden / tensile strength = {i_p:.3g} (tolerance {tp:g}): " + ("negligible" if off else "needed")})
    wt = scene.target.omega(rho) * T
    tr = AUTO_TOLERANCE["hooke_rotation"]
    out.append({"field": "numerics.hooke_rotation", "value": False if wt < tr else None,
                "estimate": {"omega_T_rad": wt}, "tolerance": {"omega_T_rad": tr}, "reason": f"rotation terms in Hooke's law: the body turns omega T = {wt:.3g} rad in the "
                f"phase (tolerance {tr:g}): " + ("negligible" if wt < tr else "needed")})
    e_sub = scene.reaccumulation.sublimation_energy
    if e_sub is not None and scene.impactor is not None:
        q = 0.5 * scene.impactor.speed**2
        out.append({"field": "reaccumulation.sublimation_energy", "value": None if q >= e_sub else "off",
                    "estimate": {"half_v2_over_e_sub": q / e_sub}, "tolerance": {"half_v2_over_e_sub": 1.0},
                    "reason": f"sublimation: v_imp^2 / 2 = {q:.3g} J/kg " + ("reaches" if q >= e_sub else "is below") +
                    f" the sublimation energy {e_sub:.3g} J/kg"})
    return out


def _apply_auto(scene: Scene, explicit: set) -> Scene:
    """Apply auto_decisions to ``scene`` except to the fields in ``explicit`` (dotted names the
    scene file sets); the decisions, with ``applied``, go to ``scene.auto_log``."""
    log = []
    for dec in auto_decisions(scene):
        sec, key = dec["field"].split(".")
        dec = dict(dec, applied=False)
        target = None if dec["value"] == "off" else dec["value"]
        if dec["value"] is not None and getattr(getattr(scene, sec), key) == target:
            dec["applied"] = True  # e.g. a campaign case file that holds the resolved scene
        elif dec["value"] is not None and dec["field"] in explicit:
            dec["reason"] += f"; kept: {dec['field']} is set explicitly"
        elif dec["value"] is not None:
            setattr(getattr(scene, sec), key, target)
            dec["applied"] = True
        log.append(dec)
    scene.validate()
    scene.auto_log = log
    return scene


def scene_from_dict(d: dict[str, Any]) -> Scene:
    """Build and validate a scene from a TOML-like dict; unknown keys are errors. A
    ``numerics.preset`` fills in the preset's values the dict does not set (:data:`PRESETS`);
    ``numerics.auto = true`` then switches off the terms the scene does not need
    (:func:`auto_decisions`, except the fields the dict sets; the log: ``scene.auto_log``)."""
    if not isinstance(d, dict):
        _err("scene", "expected a table")
    explicit = {f"{sec}.{k}" for sec, tab in d.items() if isinstance(tab, dict) for k in tab}
    if isinstance(d.get("numerics"), dict) and d["numerics"].get("preset") is not None:
        d = apply_preset(d, d["numerics"]["preset"])
    kw = {}
    for k, v in d.items():
        if k == "name":
            kw["name"] = v
        elif k in _SECTIONS:
            if not isinstance(v, dict):
                _err(k, "expected a table")
            cls = _SECTIONS[k]
            if cls is Material:
                v = dict(v)
                preset = v.pop("preset", "basalt")
                kw[k] = Material(preset=preset, initial_energy=v.pop("initial_energy", 0.0), overrides=v)
                continue
            names = {f.name for f in dataclasses.fields(cls)}
            for kk in v:
                if kk not in names:
                    _err(f"{k}.{kk}", f"unknown key (known: {', '.join(sorted(names))})")
            vv = dict(v)
            if cls is Target and "spin_fraction" in vv and "period_h" not in vv:
                vv["period_h"] = None
            if cls is Impactor and "diameter" in vv and "q_ratio" not in vv:
                vv["q_ratio"] = None
            kw[k] = cls(**vv)
        else:
            _err(k, f"unknown section (known: name, {', '.join(_SECTIONS)})")
    scene = Scene(**kw).validate()
    return _apply_auto(scene, explicit) if scene.numerics.auto else scene


def load_scene(path) -> Scene:
    """Read and validate a scene TOML file (UTF-8 text, as TOML requires)."""
    with open(os.fspath(path), "rb") as f:
        raw = f.read()
    try:
        text = raw.decode("utf-8")
    except UnicodeDecodeError as e:
        line = raw.count(b"\n", 0, e.start) + 1
        raise SceneError(f"{path}: not UTF-8 text (a TOML scene must be UTF-8): byte 0x{raw[e.start]:02x} "
                         f"in line {line}; save the file as UTF-8") from None
    try:
        d = tomllib.loads(text)
    except tomllib.TOMLDecodeError as e:
        raise SceneError(f"{path}: not valid TOML: {e}") from None
    return scene_from_dict(d)
