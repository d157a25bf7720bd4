"""Hand-off from the SPH (fragmentation) phase to the N-body (reaccumulation) phase.

Every SPH particle becomes a hard sphere of the same mass and of the same volume,
``r = (3 m / (4 pi rho))^(1/3)`` (the method's Eq. 18), carrying its position, velocity and spin
(zero unless given). Optionally, particles whose specific internal energy exceeds a sublimation
energy are taken out (vapour); their count, mass, momentum and angular momentum are kept in
:class:`Removed`, so no mass is lost from the statistics. :func:`write_nbody_data` writes the
spheres as a LAMMPS data file for ``atom_style sphere`` (diameter 2r, density, omega).

See docs/reaccumulation.md.
"""
from __future__ import annotations

import dataclasses
import os

import numpy as np

__all__ = ["Spheres", "Removed", "Handoff", "handoff", "write_nbody_data", "sphere_radius"]


def _arr(name, a, n, shape=(), positive=False, finite=True):
    try:
        out = np.array(np.broadcast_to(np.asarray(a, float), (n, *shape)))
    except ValueError:
        raise ValueError(f"{name}: expected shape {(n, *shape)}, got {np.shape(a)}") from None
    if finite and not np.all(np.isfinite(out)):
        raise ValueError(f"{name}: every value must be finite")
    if positive and not np.all(out > 0):
        raise ValueError(f"{name}: every value must be > 0")
    return out


@dataclasses.dataclass
class Spheres:
    """Hard spheres of the N-body phase (SI units). ``id`` are LAMMPS atom IDs (1-based)."""

    x: np.ndarray  # (N, 3) positions [m]
    v: np.ndarray  # (N, 3) velocities [m/s]
    m: np.ndarray  # (N,) masses [kg]
    r: np.ndarray  # (N,) radii [m]
    omega: np.ndarray | None = None  # (N, 3) spins (angular velocities) [rad/s]
    id: np.ndarray | None = None  # (N,) atom IDs
    type: np.ndarray | None = None  # (N,) LAMMPS atom types

    def __post_init__(self):
        self.x = np.asarray(self.x, float).reshape(-1, 3)
        n = len(self.x)
        self.x = _arr("Spheres.x", self.x, n, (3,))
        self.v = _arr("Spheres.v", self.v, n, (3,))
        self.m = _arr("Spheres.m", self.m, n, positive=True)
        self.r = _arr("Spheres.r", self.r, n, positive=True)
        self.omega = _arr("Spheres.omega", 0.0 if self.omega is None else self.omega, n, (3,))
        self.id = np.arange(1, n + 1) if self.id is None else np.asarray(self.id, np.int64).reshape(n)
        if n and (self.id.min() < 1 or len(np.unique(self.id)) != n):
            raise ValueError("Spheres.id: IDs must be unique and >= 1")
        self.type = np.ones(n, int) if self.type is None else np.broadcast_to(np.asarray(self.type, int), (n,)).copy()
        if n and self.type.min() < 1:
            raise ValueError("Spheres.type: types must be >= 1")

    def __len__(self):
        return len(self.x)

    # --- conserved totals (spin angular momentum uses I = 0.4 m r^2)
    @property
    def mass(self) -> float:
        return float(self.m.sum())

    @property
    def volume(self) -> float:
        return float((4.0 / 3.0 * np.pi * self.r**3).sum())

    @property
    def momentum(self) -> np.ndarray:
        return (self.m[:, None] * self.v).sum(axis=0)

    def angular_momentum(self, origin=(0.0, 0.0, 0.0)) -> np.ndarray:
        """Orbital (about ``origin``) plus spin angular momentum [kg m^2/s]."""
        d = self.x - np.asarray(origin, float)
        orb = (self.m[:, None] * np.cross(d, self.v)).sum(axis=0)
        return orb + ((0.4 * self.m * self.r**2)[:, None] * self.omega).sum(axis=0)

    def take(self, sel) -> "Spheres":
        return Spheres(x=self.x[sel], v=self.v[sel], m=self.m[sel], r=self.r[sel], omega=self.omega[sel],
                       id=self.id[sel], type=self.type[sel])


@dataclasses.dataclass
class Removed:
    """Particles taken out at the hand-off (above the sublimation energy)."""

    count: int = 0
    mass: float = 0.0
    momentum: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))
    angular_momentum: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(3))  # orbital about 0
    index: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(0, int))  # indices in the SPH state


@dataclasses.dataclass
class Handoff:
    spheres: Spheres
    removed: Removed
    mass_sph: float  # total SPH mass before the hand-off [kg]

    @property
    def mass_budget_error(self) -> float:
        """(spheres + removed - SPH) / SPH: zero to round-off."""
        return (self.spheres.mass + self.removed.mass - self.mass_sph) / self.mass_sph


def sphere_radius(m, rho):
    """Radius of the sphere of the same volume as an SPH particle: (3 m / (4 pi rho))^(1/3)."""
    return np.cbrt(3.0 * np.asarray(m, float) / (4.0 * np.pi * np.asarray(rho, float)))


def _field(state, name):
    if isinstance(state, dict):
        return state.get(name)
    return getattr(state, name, None)


def handoff(state, *, omega=None, sublimation_energy=None, time=None, impact_time=None) -> Handoff:
    """Hard spheres from an SPH state.

    state: a :class:`pyrotsph.particles.Particles` or a mapping / object with arrays ``x`` (N,3),
    ``v`` (N,3), ``m``, ``rho`` (and optionally ``h``, ``type``, ``e`` [J/kg], ``D``).
    omega: per-particle spins (N,3) [rad/s], default zero.
    sublimation_energy [J/kg]: if given, particles with ``e`` above it are removed (recorded in
    ``removed``). time, impact_time [s]: if both are given, the hand-off must not precede the
    impact. Raises ValueError naming the offending field.
    """
    x = _field(state, "x")
    if x is None:
        raise ValueError("state.x: missing (positions are required)")
    x = np.asarray(x, float).reshape(-1, 3)
    n = len(x)
    x = _arr("state.x", x, n, (3,))
    for req in ("m", "rho"):
        if _field(state, req) is None:
            raise ValueError(f"state.{req}: missing")
    v = _arr("state.v", 0.0 if _field(state, "v") is None else _field(state, "v"), n, (3,))
    m = _arr("state.m", _field(state, "m"), n, positive=True)
    rho = _arr("state.rho", _field(state, "rho"), n, positive=True)
    typ = _field(state, "type")
    typ = np.ones(n, int) if typ is None else np.broadcast_to(np.asarray(typ, int), (n,)).copy()
    w = _arr("omega", 0.0 if omega is None else omega, n, (3,))
    if time is not None or impact_time is not None:
        if time is None or impact_time is None:
            raise ValueError("time: give both the hand-off time and impact_time, or neither")
        t, ti = float(time), float(impact_time)
        if not (np.isfinite(t) and np.isfinite(ti)):
            raise ValueError("time: the hand-off and impact times must be finite")
        if t < ti:
            raise ValueError(f"time: the hand-off time {t} s is before the impact at {ti} s")

    keep = np.ones(n, bool)
    if sublimation_energy is not None:
        esub = float(sublimation_energy)
        if not np.isfinite(esub) or esub < 0:
            raise ValueError(f"sublimation_energy: must be a specific energy >= 0 J/kg, got {sublimation_energy!r}")
        if _field(state, "e") is None:
            raise ValueError("state.e: needed to compare with sublimation_energy")
        e = _arr("state.e", _field(state, "e"), n)
        keep = e <= esub
    gone = ~keep
    rem = Removed(count=int(gone.sum()), mass=float(m[gone].sum()),
                  momentum=(m[gone, None] * v[gone]).sum(axis=0),
                  angular_momentum=(m[gone, None] * np.cross(x[gone], v[gone])).sum(axis=0),
                  index=np.flatnonzero(gone))
    r = sphere_radius(m, rho)
    sph = Spheres(x=x[keep], v=v[keep], m=m[keep], r=r[keep], omega=w[keep],
                  id=np.arange(1, int(keep.sum()) + 1), type=typ[keep])
    return Handoff(spheres=sph, removed=rem, mass_sph=float(m.sum()))


def write_nbody_data(path, s: Spheres, box=None, margin=0.01, ntypes=None, title="pyrotsph N-body spheres"):
    """LAMMPS data file for ``atom_style sphere``: Atoms (id type diameter density x y z) and
    Velocities (id vx vy vz wx wy wz). The density is m / (4/3 pi r^3), so LAMMPS recovers the mass.

    box: ((xlo, xhi), (ylo, yhi), (zlo, zhi)), default the extent of the spheres widened by
    ``margin`` times itself (at least 4 radii) on each side.
    """
    n = len(s)
    if box is None:
        if n:
            lo = (s.x - s.r[:, None]).min(axis=0)
            hi = (s.x + s.r[:, None]).max(axis=0)
        else:
            lo, hi = -np.ones(3), np.ones(3)
        pad = np.maximum(margin * (hi - lo), 4.0 * (s.r.max() if n else 1.0))
        box = np.stack([lo - pad, hi + pad], axis=1)
    box = np.asarray(box, float).reshape(3, 2)
    ntypes = int(ntypes or (s.type.max() if n else 1))
    dens = s.m / (4.0 / 3.0 * np.pi * s.r**3)
    with open(os.fspath(path), "w") as f:
        f.write(f"{title}\n\n{n} atoms\n{ntypes} atom types\n\n")
        for k, ax in enumerate("xyz"):
            f.write(f"{float(box[k, 0])!r} {float(box[k, 1])!r} {ax}lo {ax}hi\n")
        f.write("\nAtoms # sphere\n\n")
        np.savetxt(f, np.column_stack([s.id, s.type, 2.0 * s.r, dens, s.x]), fmt=["%d", "%d"] + ["%.17g"] * 5)
        f.write("\nVelocities\n\n")
        np.savetxt(f, np.column_stack([s.id, s.v, s.omega]), fmt=["%d"] + ["%.17g"] * 6)
    return os.fspath(path)
