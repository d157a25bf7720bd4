"""Particle sets for SPH runs: lattices, masses and smoothing lengths, and LAMMPS data files.

A :class:`Particles` holds plain numpy arrays in SI units. :func:`write_data` writes them as a
LAMMPS data file for ``atom_style sphere`` (diameter = 2 h) with the pyrotsph state in a
``fix property/atom`` section, so every rank count starts from the identical state.
"""
from __future__ import annotations

import dataclasses
import os

import numpy as np

ETA_H = 1.3  # h = eta (V/N)^(1/3), about 65 neighbours with the cubic spline

#: the state section's fix and its columns (they must match lammps_plugin/src/state.cpp)
STATE_FIX = "fix ROTSPH_STATE all property/atom d_rho d_e d2_S 6 d_D ghost yes"
STATE_SECTION = "SPHState"
#: restored flaws (a resumed run does not draw them again); names as fix rotsph/flaws makes them
FLAWS_FIX = "fix ROTSPH_FLAWS all property/atom i_nflaws d_eps_min d_eps_max d_h_flaw"
FLAWS_SECTION = "SPHFlaws"


@dataclasses.dataclass
class Particles:
    x: np.ndarray  # (N, 3) positions [m]
    m: np.ndarray  # (N,) masses [kg]
    h: np.ndarray  # (N,) smoothing lengths [m]
    rho: np.ndarray  # (N,) densities [kg/m^3]
    v: np.ndarray | None = None  # (N, 3) velocities [m/s]
    e: np.ndarray | None = None  # (N,) specific internal energy [J/kg]
    S: np.ndarray | None = None  # (N, 6) deviatoric stress [Pa], Voigt xx yy zz xy xz yz
    D: np.ndarray | None = None  # (N,) damage
    type: np.ndarray | None = None  # (N,) LAMMPS atom types (1-based)
    ids: np.ndarray | None = None  # (N,) atom IDs (default 1..N); kept across phases and restarts
    flaws: dict | None = None  # Weibull flaws {nflaws, eps_min, eps_max, h_flaw} (fix rotsph/flaws)

    def __post_init__(self):
        n = len(self.x)
        self.x = np.asarray(self.x, float).reshape(n, 3)
        for name in ("m", "h", "rho"):
            arr = np.broadcast_to(np.asarray(getattr(self, name), float), (n,)).copy()
            if not np.all(arr > 0):
                raise ValueError(f"Particles.{name}: every value must be > 0")
            setattr(self, name, arr)
        self.v = np.zeros((n, 3)) if self.v is None else np.asarray(self.v, float).reshape(n, 3)
        self.e = np.zeros(n) if self.e is None else np.broadcast_to(np.asarray(self.e, float), (n,)).copy()
        self.S = np.zeros((n, 6)) if self.S is None else np.asarray(self.S, float).reshape(n, 6)
        self.D = np.zeros(n) if self.D is None else np.broadcast_to(np.asarray(self.D, float), (n,)).copy()
        self.type = (np.ones(n, int) if self.type is None
                     else np.broadcast_to(np.asarray(self.type, int), (n,)).copy())
        if self.ids is not None:
            self.ids = np.asarray(self.ids, np.int64).reshape(n)
            if len(np.unique(self.ids)) != n or self.ids.min() < 1:
                raise ValueError("Particles.ids: atom IDs must be unique and >= 1")
        if self.flaws is not None:
            self.flaws = {k: np.asarray(self.flaws[k]).reshape(n) for k in ("nflaws", "eps_min", "eps_max", "h_flaw")}

    def __len__(self):
        return len(self.x)

    @staticmethod
    def concat(parts: "list[Particles]") -> "Particles":
        """Join particle sets; IDs are renumbered 1..N (flaws are not carried)."""
        f = lambda name: np.concatenate([getattr(p, name) for p in parts])
        return Particles(x=f("x"), m=f("m"), h=f("h"), rho=f("rho"), v=f("v"), e=f("e"),
                         S=f("S"), D=f("D"), type=f("type"))


def cubic_lattice(lo, hi, dx, offset=0.5):
    """Points of a simple cubic lattice with spacing dx [m] in the box lo..hi (half-open)."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    axes = [lo[k] + (np.arange(int(np.floor((hi[k] - lo[k]) / dx + 1e-9))) + offset) * dx for k in range(3)]
    g = np.meshgrid(*axes, indexing="ij")
    return np.stack([a.ravel() for a in g], axis=1)


def hcp_lattice(lo, hi, dx):
    """Hexagonal close packing with nearest-neighbour distance dx [m] inside lo..hi."""
    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    a, cz, cy = dx, dx * np.sqrt(2.0 / 3.0), dx * np.sqrt(3.0) / 2.0
    nx = int((hi[0] - lo[0]) / a) + 2
    ny = int((hi[1] - lo[1]) / cy) + 2
    nz = int((hi[2] - lo[2]) / cz) + 2
    i, j, k = np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij")
    x = lo[0] + (i + 0.5 * ((j + k) % 2)) * a
    y = lo[1] + (j + (k % 2) / 3.0) * cy
    z = lo[2] + k * cz
    p = np.stack([x.ravel(), y.ravel(), z.ravel()], axis=1)
    keep = np.all((p >= lo) & (p < hi), axis=1)
    return p[keep]


def fcc_ball(radius, dx, centre="site"):
    """The points of a face-centred cubic lattice (nearest-neighbour distance dx [m], cubic axes
    along x, y, z) within ``radius`` [m] of the origin, which is a lattice site (``centre`` =
    "site") or an octahedral hole ("hole", the centre of a cubic cell's edge).

    The points are (i, j, k) s with s = dx / sqrt 2 and i + j + k even (site) or odd (hole), so
    the set is mapped onto itself, bit for bit, by every mirror x -> -x, y -> -y, z -> -z and
    every exchange of axes (the cube's 48 symmetries): an impact at +phi and its twin at -phi
    (impactor position y -> -y, physics.impact_geometry) see mirror-image lattices."""
    parity = {"site": 0, "hole": 1}[centre]
    s = dx / np.sqrt(2.0)
    m = int(np.floor(radius / s)) + 1
    j, k = np.meshgrid(np.arange(-m, m + 1), np.arange(-m, m + 1), indexing="ij")
    rows = []
    for i in range(-m, m + 1):  # one plane x = i s at a time: memory of the ball, not of its cube
        keep = ((i + j + k) % 2 == parity) & ((i * i + j * j + k * k) * (s * s) <= radius * radius)
        rows.append(np.stack([np.full(np.count_nonzero(keep), i), j[keep], k[keep]], axis=1))
    return np.concatenate(rows) * s


def _fcc_spacing(radius, n_target):
    """(dx [m], centre) of the fcc ball (fcc_ball) that holds the count nearest n_target. The
    squared norms q = i^2 + j^2 + k^2 of the points are integers, even about a site and odd about
    a hole, so the count steps at u^2 = q (u = radius / s): take the shell q* whose cumulative
    count is nearest n_target and put the surface halfway to the next shell of its parity,
    u^2 = q* + 1 (no point within round-off of it)."""
    m = int(np.ceil((n_target * 3.0 / (2.0 * np.pi)) ** (1.0 / 3.0) * 1.2)) + 2  # u ~ (3 n / 2 pi)^(1/3)
    j, k = np.meshgrid(np.arange(-m, m + 1), np.arange(-m, m + 1), indexing="ij")
    best = None
    for centre, parity in (("site", 0), ("hole", 1)):
        per_q = np.zeros(m * m, np.int64)  # points per squared norm q < m^2 (complete shells)
        for i in range(-m, m + 1):
            q = i * i + j * j + k * k
            per_q += np.bincount(q[((i + j + k) % 2 == parity) & (q < m * m)], minlength=m * m)
        shells = np.flatnonzero(per_q)
        cum = np.cumsum(per_q[shells])
        at = int(np.argmin(np.abs(cum - n_target)))
        if best is None or abs(cum[at] - n_target) < best[0]:
            best = (abs(cum[at] - n_target), int(shells[at]), centre)
    _, q_star, centre = best
    return np.sqrt(2.0) * radius / np.sqrt(q_star + 1.0), centre


#: the lattices a sphere can be cut from (target.lattice)
LATTICES = ("hcp", "fcc", "cubic")


def sphere(radius, n_target, rho0, center=(0.0, 0.0, 0.0), eta=ETA_H, lattice="hcp"):
    """A homogeneous sphere of about n_target particles: positions, equal masses rho0 V/N and
    h = eta (V/N)^(1/3). ``lattice``: "hcp" (the default; not symmetric under y -> -y), "fcc"
    (fcc_ball: mirror-symmetric about every axis plane through its centre, and the count nearest
    n_target that such a ball can hold) or "cubic" (simple cubic, cell-centred)."""
    if lattice not in LATTICES:
        raise ValueError(f"sphere: lattice must be one of {', '.join(LATTICES)}, got {lattice!r}")
    vol = 4.0 / 3.0 * np.pi * radius**3
    per = vol / n_target
    if lattice == "fcc":
        pts = fcc_ball(radius, *_fcc_spacing(radius, n_target))
    else:
        # spacing so that the packing holds n_target particles (hcp: volume per particle dx^3/sqrt 2)
        dx = (per * np.sqrt(2.0)) ** (1.0 / 3.0) if lattice == "hcp" else per ** (1.0 / 3.0)
        gen = hcp_lattice if lattice == "hcp" else cubic_lattice
        pts = gen([-radius - dx] * 3, [radius + dx] * 3, dx)
        pts = pts - pts.mean(axis=0)
        pts = pts[np.einsum("ij,ij->i", pts, pts) <= radius * radius]
    n = len(pts)
    per = vol / n
    return Particles(x=pts + np.asarray(center, float), m=rho0 * per, h=eta * per ** (1.0 / 3.0),
                     rho=rho0)


def write_data(path, p: Particles, box_lo, box_hi, ntypes=None, title="pyrotsph particles"):
    """Write a LAMMPS data file (atom_style sphere: id type diameter density x y z) with
    Velocities and the pyrotsph state section (read with ``fix ROTSPH_STATE NULL SPHState``)."""
    n = len(p)
    ntypes = int(ntypes or p.type.max())
    vol = 4.0 / 3.0 * np.pi * p.h**3
    dens = p.m / vol  # atom_style sphere stores mass as density * volume of the diameter
    ids = np.arange(1, n + 1) if p.ids is None else p.ids
    with open(os.fspath(path), "w") as f:
        f.write(f"{title}\n\n{n} atoms\n{ntypes} atom types\n\n")
        for k, ax in enumerate("xyz"):
            f.write(f"{float(box_lo[k])!r} {float(box_hi[k])!r} {ax}lo {ax}hi\n")
        f.write("\nAtoms # sphere\n\n")
        _rows(f, [ids, p.type, 2.0 * p.h, dens, p.x], ["%d", "%d"] + ["%.17g"] * 5)
        f.write("\nVelocities\n\n")
        _rows(f, [ids, p.v, np.zeros((n, 3))], ["%d"] + ["%.17g"] * 6)
        f.write(f"\n{STATE_SECTION}\n\n")
        _rows(f, [ids, p.rho, p.e, p.S, p.D], ["%d"] + ["%.17g"] * 9)
        if p.flaws is not None:
            f.write(f"\n{FLAWS_SECTION}\n\n")
            _rows(f, [ids, p.flaws["nflaws"], p.flaws["eps_min"], p.flaws["eps_max"], p.flaws["h_flaw"]],
                  ["%d", "%d", "%.17g", "%.17g", "%.17g"])


#: rows per formatting call in _rows: the call's Python floats and text (~0.75 kB per row of
#: the state section) stay a few MB whatever the particle count
_ROWS_PER_CALL = 4096


def _rows(f, cols, fmt):
    """The columns as text lines, what np.savetxt(f, np.column_stack(cols), fmt=fmt) writes, one
    formatting call per block of rows (2-3 times faster than savetxt)."""
    a = np.column_stack(cols)
    line = " ".join(fmt) + "\n"
    for k in range(0, len(a), _ROWS_PER_CALL):
        b = a[k:k + _ROWS_PER_CALL]
        f.write(line * len(b) % tuple(b.ravel().tolist()))
