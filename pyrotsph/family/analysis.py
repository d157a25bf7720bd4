"""Analysis of a synthetic asteroid family: fragments, SFD, largest remnant, spin and momentum transfer.

Pure functions on numpy arrays, SI units (m, kg, s, rad/s, kg m^2/s); nothing here needs LAMMPS.
The usual path::

    frags = analysis.fragments(m, x, v, radius=r, omega=w)      # N-body spheres: one fragment each
    frags = analysis.fragments(m, x, v, density=rho, linking_length=l)   # SPH output: FoF bodies
    lr = analysis.largest_remnant(frags, total_mass=M_target + m_imp)
    summary = analysis.summarize(frags, total_mass=..., target_omega=..., l_target=..., l_impactor=...)
    json.dump(summary.to_dict(), f)

Scalars along the spin axis follow the impact geometry of :mod:`pyrotsph.physics`: the target
spins about +z, so a spin, an angular momentum or a spin change is the component along
``axis = (0, 0, 1)``, positive in the sense of the target's initial spin (prograde).
Every result class has ``to_dict()`` returning JSON-able values (lists, floats, ints, None for
an infinite period) plus a ``"units"`` entry; docs/analysis.md lists the keys.
"""
from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np

from ..physics import G

_Z = (0.0, 0.0, 1.0)


# ---------------------------------------------------------------------------------------------
# helpers
# ---------------------------------------------------------------------------------------------
def _jsonable(value):
    """numpy scalars/arrays -> Python floats/ints/lists; non-finite floats -> None."""
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return float(value) if math.isfinite(value) else None
    return value


def _as_dict(obj):
    d = {f.name: getattr(obj, f.name) for f in dataclasses.fields(obj)}
    d = _jsonable(d)
    d["units"] = dict(obj.UNITS)
    return d


def _vec(name, value, n):
    arr = np.asarray(value, dtype=float)
    if arr.shape != (n, 3):
        raise ValueError(f"{name}: expected shape ({n}, 3), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name}: every value must be finite")
    return arr


def _per_particle(name, value, n, positive=True):
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,):
        raise ValueError(f"{name}: expected a scalar or shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)) or (positive and not np.all(arr > 0)):
        raise ValueError(f"{name}: every value must be finite{' and > 0' if positive else ''}")
    return arr


def _axis(axis):
    a = np.asarray(axis, dtype=float)
    if a.shape != (3,) or not np.all(np.isfinite(a)) or not np.linalg.norm(a) > 0:
        raise ValueError(f"axis: must be a non-zero 3-vector, got {axis!r}")
    return a / np.linalg.norm(a)


def _periods(spin):
    w = np.linalg.norm(np.atleast_2d(spin), axis=1)
    return np.where(w > 0, 2.0 * math.pi / np.where(w > 0, w, 1.0), np.inf)


# ---------------------------------------------------------------------------------------------
# fragments
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass
class Fragments:
    """Bodies of a family, sorted by mass, largest first (index 0 is the largest remnant).

    Per fragment: ``mass`` [kg]; ``diameter`` [m] of the sphere of equal volume; ``position`` [m]
    and ``velocity`` [m/s] of the centre of mass; ``spin`` [rad/s] angular-velocity vector;
    ``angular_momentum`` [kg m^2/s] spin angular momentum about the fragment's own centre of mass;
    ``moment_of_inertia`` [kg m^2] about the spin axis; ``n_members`` number of particles.
    ``labels`` maps each input particle to its fragment index (not written by ``to_dict``).
    """

    mass: np.ndarray
    diameter: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    spin: np.ndarray
    angular_momentum: np.ndarray
    moment_of_inertia: np.ndarray
    n_members: np.ndarray
    labels: np.ndarray

    UNITS: ClassVar[dict] = {"mass": "kg", "diameter": "m", "position": "m", "velocity": "m/s",
                             "spin": "rad/s", "angular_momentum": "kg m^2/s",
                             "moment_of_inertia": "kg m^2", "period": "s", "n_members": "1"}

    def __len__(self):
        return len(self.mass)

    @property
    def period(self):
        """Rotation periods [s], 2 pi / |spin| (inf for a non-rotating fragment)."""
        return _periods(self.spin)

    @property
    def total_mass(self):
        """Sum of the fragment masses [kg]."""
        return float(np.sum(self.mass))

    def to_dict(self):
        """JSON-able dict of per-fragment lists (keys as the fields plus ``period``, not ``labels``)."""
        d = {name: getattr(self, name) for name in ("mass", "diameter", "position", "velocity", "spin",
                                                    "angular_momentum", "moment_of_inertia", "n_members")}
        d["period"] = self.period
        d = _jsonable(d)
        d["units"] = dict(self.UNITS)
        return d


def friends_of_friends(position, linking_length):
    """Group particles into bodies: two particles are friends if closer than the linking length.

    ``position`` (N, 3) [m]; ``linking_length`` [m], a scalar or one value per particle (then
    particles i, j are friends if |r_i - r_j| <= (l_i + l_j) / 2, e.g. l = 2 h for SPH).
    Returns an int array (N,) of group labels 0..n_groups-1, ordered by group size, largest first
    (ties: by lowest particle index). Uses scipy.spatial.cKDTree.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    from scipy.spatial import cKDTree

    x = np.asarray(position, dtype=float)
    if x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"position: expected shape (N, 3), got {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError("position: every value must be finite")
    n = len(x)
    ll = _per_particle("linking_length", linking_length, n)
    if n == 0:
        return np.zeros(0, dtype=int)
    pairs = cKDTree(x).query_pairs(float(ll.max()), output_type="ndarray")
    if len(pairs) and np.ptp(ll) > 0:
        dist = np.linalg.norm(x[pairs[:, 0]] - x[pairs[:, 1]], axis=1)
        pairs = pairs[dist <= 0.5 * (ll[pairs[:, 0]] + ll[pairs[:, 1]])]
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, raw = connected_components(graph, directed=False)
    return _relabel(raw, -np.bincount(raw))


def _relabel(raw, key_per_group):
    """Renumber groups 0.. by ascending key (then by first particle index)."""
    first = np.full(len(key_per_group), len(raw))
    np.minimum.at(first, raw, np.arange(len(raw)))
    order = np.lexsort((first, key_per_group))
    new = np.empty(len(order), dtype=int)
    new[order] = np.arange(len(order))
    return new[raw]


def fragments(mass, position, velocity, radius=None, omega=None, *, density=None,
              linking_length=None, labels=None):
    """Fragments (bodies) of a family from particles; see :class:`Fragments`.

    ``mass`` (N,) [kg]; ``position`` (N, 3) [m]; ``velocity`` (N, 3) [m/s]; ``radius`` (N,) [m]
    of each sphere (N-body phase; not the SPH smoothing length); ``omega`` (N, 3) [rad/s] each
    sphere's own spin (default 0); ``density`` [kg/m^3] scalar or (N,) (SPH phase). Give ``radius``
    or ``density`` or both.

    Grouping: by default every particle is a fragment (N-body spheres after reaccumulation);
    ``linking_length`` [m] groups them with :func:`friends_of_friends`; ``labels`` (N,) ints gives
    the grouping directly.

    Per group g with members i (d_i = r_i - R_g, u_i = v_i - V_g):
      M = sum m_i;  R = sum m_i r_i / M;  V = sum m_i v_i / M;
      L = sum [m_i d_i x u_i + I_i omega_i],  I_i = 0.4 m_i a_i^2 (a_i the sphere radius);
      n = L / |L|;  I = sum [m_i (|d_i|^2 - (d_i . n)^2) + I_i];  spin = L / I;
      volume = sum m_i / rho_i if ``density`` is given, else sum 4/3 pi a_i^3;
      diameter = (6 volume / pi)^(1/3).
    a_i is ``radius`` if given, else the sphere of equal volume (3 m_i / (4 pi rho_i))^(1/3).
    For a group with L = 0, spin = 0 and I is the mean of the diagonal of the inertia tensor.
    The spin is exact for a rigid rotation about a principal axis (and for any axis when the
    inertia tensor is isotropic); the spin of a single sphere is its own ``omega``.
    """
    m = np.asarray(mass, dtype=float)
    if m.ndim != 1:
        raise ValueError(f"mass: expected shape (N,), got {m.shape}")
    n = len(m)
    if n == 0:
        raise ValueError("mass: no particles given")
    m = _per_particle("mass", m, n)
    x = _vec("position", position, n)
    v = _vec("velocity", velocity, n)
    w = np.zeros((n, 3)) if omega is None else _vec("omega", omega, n)
    if radius is None and density is None:
        raise ValueError("radius: give the sphere radii, or density for SPH particles")
    rho = None if density is None else _per_particle("density", density, n)
    a = (3.0 * m / (4.0 * math.pi * rho)) ** (1.0 / 3.0) if radius is None else _per_particle("radius", radius, n)
    volume = m / rho if rho is not None else 4.0 / 3.0 * math.pi * a**3

    if labels is not None and linking_length is not None:
        raise ValueError("labels: give either labels or linking_length, not both")
    if labels is not None:
        lab = np.asarray(labels)
        if lab.shape != (n,) or not np.issubdtype(lab.dtype, np.integer) or (n and lab.min() < 0):
            raise ValueError(f"labels: expected non-negative ints of shape ({n},)")
        _, raw = np.unique(lab, return_inverse=True)
    elif linking_length is not None:
        raw = friends_of_friends(x, linking_length)
    else:
        raw = np.arange(n)
    raw = raw.ravel()
    ng = int(raw.max()) + 1

    def gsum(q):  # sum per group of a per-particle quantity (N,) or (N, 3)
        if q.ndim == 1:
            return np.bincount(raw, weights=q, minlength=ng)
        return np.stack([np.bincount(raw, weights=q[:, k], minlength=ng) for k in range(q.shape[1])], axis=1)

    M = gsum(m)
    R = gsum(m[:, None] * x) / M[:, None]
    V = gsum(m[:, None] * v) / M[:, None]
    d = x - R[raw]
    u = v - V[raw]
    i_own = 0.4 * m * a**2
    L = gsum(m[:, None] * np.cross(d, u) + i_own[:, None] * w)
    Lnorm = np.linalg.norm(L, axis=1)
    spinning = Lnorm > 0
    nhat = np.where(spinning[:, None], L / np.where(spinning, Lnorm, 1.0)[:, None], 0.0)
    d2 = np.einsum("ij,ij->i", d, d)
    dn = np.einsum("ij,ij->i", d, nhat[raw])
    I_axis = gsum(m * (d2 - dn**2) + i_own)
    I_mean = gsum(m * d2 * (2.0 / 3.0) + i_own)
    I = np.where(spinning, I_axis, I_mean)
    spin = np.where(spinning[:, None], L / np.where(I > 0, I, 1.0)[:, None], 0.0)
    diameter = (6.0 * gsum(volume) / math.pi) ** (1.0 / 3.0)
    count = np.bincount(raw, minlength=ng)

    # sort by mass, largest first (ties: lower original group index first)
    order = np.lexsort((np.arange(ng), -M))
    rank = np.empty(ng, dtype=int)
    rank[order] = np.arange(ng)
    return Fragments(mass=M[order], diameter=diameter[order], position=R[order], velocity=V[order],
                     spin=spin[order], angular_momentum=L[order], moment_of_inertia=I[order],
                     n_members=count[order], labels=rank[raw])


def _check_fragments(frags):
    if not isinstance(frags, Fragments):
        raise ValueError(f"fragments: expected a Fragments (from analysis.fragments), got {type(frags).__name__}")
    if len(frags) == 0:
        raise ValueError("fragments: empty")
    return frags


# ---------------------------------------------------------------------------------------------
# size-frequency distribution
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass
class SFD:
    """Cumulative size-frequency distribution: ``count[k]`` = N(>= diameter[k]).

    ``diameter`` [m] sorted in decreasing order; ``count`` [1] the number of bodies with a
    diameter at least as large (equal diameters share the same count).
    """

    diameter: np.ndarray
    count: np.ndarray

    UNITS: ClassVar[dict] = {"diameter": "m", "count": "1"}

    def __len__(self):
        return len(self.diameter)

    def to_dict(self):
        return _as_dict(self)


def sfd(diameter):
    """Cumulative SFD N(>=D) of ``diameter`` [m] (an array, or a :class:`Fragments`)."""
    d = np.asarray(diameter.diameter if isinstance(diameter, Fragments) else diameter, dtype=float).ravel()
    if not np.all(np.isfinite(d)) or not np.all(d > 0):
        raise ValueError("diameter: every value must be finite and > 0")
    ds = np.sort(d)[::-1]
    count = len(ds) - np.searchsorted(np.sort(d), ds, side="left")
    return SFD(diameter=ds, count=count.astype(int))


def sfd_slope(frags, min_points=5, resolution_factor=2.0):
    """Cumulative slope q of the SFD, N(>=D) ~ D^q (q < 0), by least squares in log-log.

    Fitted over the distinct diameters of the fragments other than the largest remnant that
    are at least ``resolution_factor`` times the smallest diameter (the smallest bodies are
    single hand-off spheres: the resolution limit, not the SFD). Raises ValueError (message
    starting with ``fragments:``) if fewer than ``min_points`` distinct diameters remain.
    """
    frags = _check_fragments(frags)
    d = np.asarray(frags.diameter, dtype=float)
    s = sfd(d[1:]) if len(d) > 1 else None
    if s is None:
        raise ValueError("fragments: too few for a slope: only the largest remnant is left")
    keep = s.diameter >= resolution_factor * float(d.min())
    dd, nn = np.unique(s.diameter[keep], return_index=True)
    if len(dd) < int(min_points):
        raise ValueError(f"fragments: too few for a slope: {len(dd)} distinct diameters besides the largest "
                         f"remnant at least {resolution_factor:g} x the smallest, {int(min_points)} needed")
    counts = s.count[keep][nn]
    q, _ = np.polyfit(np.log10(dd), np.log10(counts), 1)
    return float(q)


# ---------------------------------------------------------------------------------------------
# largest remnant and bound mass
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass
class LargestRemnant:
    """The most massive fragment.

    ``mass`` [kg]; ``mass_fraction`` = M_lr / M_tot [1]; ``diameter`` [m]; ``position`` [m];
    ``velocity`` [m/s]; ``spin`` [rad/s] vector; ``omega`` = |spin| [rad/s]; ``period`` [s]
    (None in to_dict if not rotating); ``angular_momentum`` [kg m^2/s] spin angular momentum;
    ``moment_of_inertia`` [kg m^2]; ``total_mass`` M_tot [kg].
    """

    mass: float
    mass_fraction: float
    diameter: float
    position: np.ndarray
    velocity: np.ndarray
    spin: np.ndarray
    omega: float
    period: float
    angular_momentum: np.ndarray
    moment_of_inertia: float
    total_mass: float

    UNITS: ClassVar[dict] = {"mass": "kg", "mass_fraction": "1", "diameter": "m", "position": "m",
                             "velocity": "m/s", "spin": "rad/s", "omega": "rad/s", "period": "s",
                             "angular_momentum": "kg m^2/s", "moment_of_inertia": "kg m^2",
                             "total_mass": "kg"}

    def to_dict(self):
        return _as_dict(self)


def largest_remnant(frags, total_mass=None):
    """The largest remnant of ``frags`` (:class:`Fragments`).

    ``total_mass`` [kg] M_tot for the mass fraction (e.g. target + impactor); default: the sum
    of the fragment masses.
    """
    frags = _check_fragments(frags)
    mtot = frags.total_mass if total_mass is None else float(total_mass)
    if not (math.isfinite(mtot) and mtot > 0):
        raise ValueError(f"total_mass: must be finite and > 0, got {total_mass!r}")
    w = float(np.linalg.norm(frags.spin[0]))
    return LargestRemnant(mass=float(frags.mass[0]), mass_fraction=float(frags.mass[0]) / mtot,
                          diameter=float(frags.diameter[0]), position=frags.position[0].copy(),
                          velocity=frags.velocity[0].copy(), spin=frags.spin[0].copy(), omega=w,
                          period=2.0 * math.pi / w if w > 0 else math.inf,
                          angular_momentum=frags.angular_momentum[0].copy(),
                          moment_of_inertia=float(frags.moment_of_inertia[0]), total_mass=mtot)


@dataclasses.dataclass
class BoundMass:
    """Mass gravitationally bound to the largest remnant, and the unbound rest.

    ``bound`` per-fragment flags (the largest remnant is always bound); ``bound_mass`` [kg]
    (including the largest remnant); ``unbound_mass`` = M_tot - bound_mass [kg];
    ``unbound_fraction`` = unbound_mass / M_tot [1]; ``n_bound``, ``n_unbound`` counts;
    ``iterations`` passes of the criterion that were needed. (The paper's ejected mass, all
    fragments but the largest remnant, is :func:`ejected_mass`.)
    """

    bound: np.ndarray
    bound_mass: float
    unbound_mass: float
    unbound_fraction: float
    n_bound: int
    n_unbound: int
    iterations: int

    UNITS: ClassVar[dict] = {"bound": "1", "bound_mass": "kg", "unbound_mass": "kg",
                             "unbound_fraction": "1", "n_bound": "1", "n_unbound": "1", "iterations": "1"}

    def to_dict(self):
        return _as_dict(self)


def bound_mass(frags, iterate=True, max_iterations=100):
    """Which fragments are gravitationally bound to the largest remnant (two-body energy).

    A fragment i (mass m, position r, velocity v) is bound to a core (mass M, centre of mass R,
    velocity V) if its two-body orbital energy per reduced mass is negative:
        e = |v - V|^2 / 2 - G (M + m) / |r - R| < 0.
    The core starts as the largest remnant. With ``iterate`` the bound fragments are added to
    the core (mass, centre of mass and its velocity recomputed) and the test is repeated on the
    remaining ones until nothing changes (at most ``max_iterations`` passes); otherwise one pass.
    M_tot is the sum of the fragment masses.
    """
    frags = _check_fragments(frags)
    m, x, v = frags.mass, frags.position, frags.velocity
    bound = np.zeros(len(m), dtype=bool)
    bound[0] = True
    passes = 0
    while passes < max(1, int(max_iterations)):
        passes += 1
        mc = m[bound].sum()
        rc = (m[bound, None] * x[bound]).sum(axis=0) / mc
        vc = (m[bound, None] * v[bound]).sum(axis=0) / mc
        dist = np.linalg.norm(x - rc, axis=1)
        with np.errstate(divide="ignore"):
            e = 0.5 * np.sum((v - vc) ** 2, axis=1) - G * (mc + m) / dist
        new = ~bound & (e < 0)
        if not new.any():
            break
        bound |= new
        if not iterate:
            break
    mtot = float(m.sum())
    mb = float(m[bound].sum())
    return BoundMass(bound=bound, bound_mass=mb, unbound_mass=mtot - mb, unbound_fraction=(mtot - mb) / mtot,
                     n_bound=int(bound.sum()), n_unbound=int((~bound).sum()), iterations=passes)


@dataclasses.dataclass
class EjectedMass:
    """The paper's ejected mass (section 3.4, Eq. 22): all fragments but the largest remnant.

    ``ejected_mass`` = sum of the fragment masses other than the largest remnant's [kg];
    ``ejected_fraction`` = ejected_mass / M_tot [1]; ``n_ejected`` = number of those fragments.
    """

    ejected_mass: float
    ejected_fraction: float
    n_ejected: int

    UNITS: ClassVar[dict] = {"ejected_mass": "kg", "ejected_fraction": "1", "n_ejected": "1"}

    def to_dict(self):
        return _as_dict(self)


def ejected_mass(frags, total_mass=None):
    """:class:`EjectedMass` of ``frags``: the total mass of every fragment except the largest
    remnant at the end of the reaccumulation (the paper's M_ej of Eq. 22). ``total_mass`` [kg]
    M_tot for the fraction (default: the sum of the fragment masses)."""
    frags = _check_fragments(frags)
    mtot = frags.total_mass if total_mass is None else float(total_mass)
    if not (math.isfinite(mtot) and mtot > 0):
        raise ValueError(f"total_mass: must be finite and > 0, got {total_mass!r}")
    m_ej = float(np.sum(frags.mass[1:]))
    return EjectedMass(ejected_mass=m_ej, ejected_fraction=m_ej / mtot, n_ejected=len(frags) - 1)


# ---------------------------------------------------------------------------------------------
# spin change and angular-momentum transfer (the method's section 4)
# ---------------------------------------------------------------------------------------------
def _largest(obj):
    if isinstance(obj, LargestRemnant):
        return obj
    if isinstance(obj, Fragments):
        return largest_remnant(obj)
    raise ValueError(f"largest: expected a LargestRemnant or Fragments, got {type(obj).__name__}")


def _along(name, value, axis):
    arr = np.asarray(value, dtype=float)
    if arr.shape == (3,):
        arr = arr @ axis
    if arr.shape != () or not math.isfinite(float(arr)):
        raise ValueError(f"{name}: expected a finite scalar (component along axis) or a 3-vector, got {value!r}")
    return float(arr)


@dataclasses.dataclass
class SpinChange:
    """Spin of the largest remnant against the target's initial spin, along ``axis``.

    ``omega_initial``, ``omega_final`` [rad/s] signed components along the axis (positive in the
    sense of the target's spin, +z); ``delta_omega`` = omega_final - omega_initial [rad/s]
    (> 0 spin-up, < 0 spin-down); ``period_initial``, ``period_final`` [s] = 2 pi / |omega|
    (None in to_dict when not rotating); ``axis`` unit vector.
    """

    omega_initial: float
    omega_final: float
    delta_omega: float
    period_initial: float
    period_final: float
    axis: np.ndarray

    UNITS: ClassVar[dict] = {"omega_initial": "rad/s", "omega_final": "rad/s", "delta_omega": "rad/s",
                             "period_initial": "s", "period_final": "s", "axis": "1"}

    def to_dict(self):
        return _as_dict(self)


def spin_change(largest, target_omega, axis=_Z):
    """Change of spin rate of the largest remnant: Delta omega = omega_lr . axis - omega_pb.

    ``largest`` a :class:`LargestRemnant` (or :class:`Fragments`); ``target_omega`` [rad/s] the
    target's initial spin, a signed scalar along ``axis`` or a 3-vector (projected on ``axis``);
    ``axis`` default +z, the target's spin axis in the impact geometry.
    """
    lr = _largest(largest)
    ax = _axis(axis)
    w0 = _along("target_omega", target_omega, ax)
    w1 = float(lr.spin @ ax)
    p = lambda w: 2.0 * math.pi / abs(w) if w != 0 else math.inf
    return SpinChange(omega_initial=w0, omega_final=w1, delta_omega=w1 - w0, period_initial=p(w0),
                      period_final=p(w1), axis=ax)


def transfer_efficiency(l_lr, l_pb, l_imp):
    """Effectivity of the angular-momentum transfer (the method's Eq. 23):

        gamma = (L_lr - L_pb) / L_imp,

    ``l_lr`` rotational (spin) angular momentum of the largest remnant, ``l_pb`` that of the
    target before the impact, ``l_imp`` the impactor's angular momentum with respect to the
    target, all [kg m^2/s] as signed scalars along the target's spin axis: L_imp < 0 for
    retrograde impacts (as the paper assigns), which is what the z-component gives in the
    impact geometry (:attr:`pyrotsph.physics.ImpactGeometry.angular_momentum`). gamma is not
    confined to [0, 1]: large for nearly head-on impacts, negative when a prograde impact spins
    the target down. Works elementwise on arrays.
    """
    lr = np.asarray(l_lr, dtype=float)
    lp = np.asarray(l_pb, dtype=float)
    li = np.asarray(l_imp, dtype=float)
    for name, arr in (("l_lr", lr), ("l_pb", lp), ("l_imp", li)):
        if not np.all(np.isfinite(arr)):
            raise ValueError(f"{name}: must be finite, got {arr!r}")
    if np.any(li == 0):
        raise ValueError("l_imp: is zero (head-on impact or no impactor); gamma is undefined")
    g = (lr - lp) / li
    return g if g.ndim else float(g)


@dataclasses.dataclass
class MomentumTransfer:
    """Angular-momentum budget of the largest remnant (the method's section 4.1), along ``axis``.

    ``l_target`` L_pb, ``l_remnant`` L_lr, ``l_impactor`` L_imp [kg m^2/s] signed components;
    ``delta_l`` = L_lr - L_pb [kg m^2/s]; ``gamma`` = (L_lr - L_pb) / L_imp [1]; ``axis``.
    """

    l_target: float
    l_remnant: float
    l_impactor: float
    delta_l: float
    gamma: float
    axis: np.ndarray

    UNITS: ClassVar[dict] = {"l_target": "kg m^2/s", "l_remnant": "kg m^2/s", "l_impactor": "kg m^2/s",
                             "delta_l": "kg m^2/s", "gamma": "1", "axis": "1"}

    def to_dict(self):
        return _as_dict(self)


def momentum_transfer(largest, l_target, l_impactor, axis=_Z):
    """:class:`MomentumTransfer` of the largest remnant: gamma by :func:`transfer_efficiency`.

    ``largest`` a :class:`LargestRemnant` (or :class:`Fragments`), whose spin angular momentum
    is projected on ``axis``; ``l_target`` the target's spin angular momentum before the impact
    (e.g. :func:`pyrotsph.physics.spin_angular_momentum`, or measured from the particles) and
    ``l_impactor`` the impactor's angular momentum about the target (e.g.
    ``impact_geometry(...).angular_momentum``), signed scalars along ``axis`` or 3-vectors.
    Raises ValueError if L_imp = 0 (gamma undefined; :func:`summarize` reports it as null).
    """
    mt = _momentum_transfer(largest, l_target, l_impactor, axis)
    if mt.l_impactor == 0:
        raise ValueError("l_impactor: is zero (head-on impact or no impactor); gamma is undefined")
    return mt


def _momentum_transfer(largest, l_target, l_impactor, axis):
    """As :func:`momentum_transfer`, but gamma = nan when L_imp = 0."""
    lr = _largest(largest)
    ax = _axis(axis)
    l0 = _along("l_target", l_target, ax)
    li = _along("l_impactor", l_impactor, ax)
    l1 = float(lr.angular_momentum @ ax)
    gamma = transfer_efficiency(l1, l0, li) if li != 0 else math.nan
    return MomentumTransfer(l_target=l0, l_remnant=l1, l_impactor=li, delta_l=l1 - l0, gamma=gamma, axis=ax)


def ejected_mass_ratio(m_ej, m_ej_stationary):
    """Ejected-mass ratio (the method's Eq. 22): mu_ej = M_ej(P) / M_ej(inf).

    ``m_ej`` [kg] ejected mass of the run with the rotating target, ``m_ej_stationary`` [kg]
    that of the same impact into a non-rotating target (the paper's definition: all fragments
    but the largest remnant, ``ejected_mass(frags).ejected_mass`` of each run). Elementwise.
    """
    a = np.asarray(m_ej, dtype=float)
    b = np.asarray(m_ej_stationary, dtype=float)
    if not np.all(np.isfinite(a)) or not np.all(a >= 0):
        raise ValueError(f"m_ej: must be finite and >= 0, got {m_ej!r}")
    if not np.all(np.isfinite(b)) or not np.all(b > 0):
        raise ValueError(f"m_ej_stationary: must be finite and > 0, got {m_ej_stationary!r}")
    r = a / b
    return r if r.ndim else float(r)


# ---------------------------------------------------------------------------------------------
# averages over impact angles (the method's Eq. 24)
# ---------------------------------------------------------------------------------------------
def angle_weights(angles_deg, method="points"):
    """Normalised weights (summing to 1) of impact angles for the sin(2 phi) average.

    The probability density of the impact angle is sin(2 phi) on [0, 90] deg; prograde and
    retrograde impacts (phi < 0) are equally likely, so the weight of an angle is |sin(2 phi)|.
    ``method="points"``: w_k = |sin 2 phi_k| / sum_j |sin 2 phi_j| (the midpoint rule on a
    uniform grid such as +-15, 45, 75 deg); ``method="trapezoid"``: trapezoidal quadrature of
    the integral over the sorted angles divided by the same quadrature of the weight alone (for
    uneven grids that include the ends). Either way a constant averages to itself.
    """
    phi = np.asarray(angles_deg, dtype=float)
    if phi.ndim != 1 or len(phi) == 0:
        raise ValueError(f"angles_deg: expected a non-empty 1-D array, got shape {phi.shape}")
    if not np.all(np.isfinite(phi)) or not np.all(np.abs(phi) <= 90.0):
        raise ValueError("angles_deg: every angle must lie in [-90, 90] degrees")
    s = np.abs(np.sin(2.0 * np.radians(phi)))
    s[s < 1e-12] = 0.0  # sin(2 * 90 deg) is 1.2e-16 in floating point
    if method == "points":
        w = s
    elif method == "trapezoid":
        order = np.argsort(phi, kind="stable")
        p = np.radians(phi[order])
        if len(p) < 2 or np.any(np.diff(p) == 0):
            raise ValueError("angles_deg: the trapezoid rule needs at least 2 distinct angles, no repeats")
        dp = np.diff(p)
        cell = np.zeros(len(p))
        cell[:-1] += 0.5 * dp
        cell[1:] += 0.5 * dp
        w = np.empty(len(p))
        w[order] = s[order] * cell
    else:
        raise ValueError(f"method: expected 'points' or 'trapezoid', got {method!r}")
    total = w.sum()
    if not total > 0:
        raise ValueError("angles_deg: all weights are zero (only 0 and +-90 deg given)")
    return w / total


def angle_average(angles_deg, values, method="points"):
    """Average of ``values`` over impact angles weighted by sin(2 phi) (the method's Eq. 24):

        <X> = sum_k w_k X(phi_k),  w = :func:`angle_weights` (angles_deg, method).

    ``angles_deg`` (n,) in [-90, 90]; ``values`` (n,) or (n, ...) (averaged over the first axis),
    in whatever unit they have, e.g. delta_omega [rad/s] or mu_ej [1].
    """
    w = angle_weights(angles_deg, method)
    x = np.asarray(values, dtype=float)
    if x.ndim == 0 or x.shape[0] != len(w):
        raise ValueError(f"values: expected first dimension {len(w)} (one per angle), got shape {x.shape}")
    avg = np.tensordot(w, x, axes=(0, 0))
    return avg if np.ndim(avg) else float(avg)


# ---------------------------------------------------------------------------------------------
# one summary for a run
# ---------------------------------------------------------------------------------------------
@dataclasses.dataclass
class FamilySummary:
    """Summary of one run: the parts are the result classes above (None when not computed).

    ``n_fragments``; ``total_mass`` [kg] (M_tot used for the mass fraction); ``largest``
    :class:`LargestRemnant`; ``ejected`` :class:`EjectedMass` (the paper's M_ej); ``bound``
    :class:`BoundMass` (its per-fragment flags are not written by to_dict); ``spin_change``
    :class:`SpinChange`; ``momentum_transfer`` :class:`MomentumTransfer`; ``sfd`` :class:`SFD`;
    ``sfd_slope`` (written as ``sfd.slope``); ``undefined`` maps the dotted key of every value
    that is undefined for this run (null in to_dict) to the reason.
    """

    n_fragments: int
    total_mass: float
    largest: LargestRemnant
    ejected: EjectedMass
    bound: BoundMass
    spin_change: SpinChange | None
    momentum_transfer: MomentumTransfer | None
    sfd: SFD | None
    sfd_slope: float = math.nan
    undefined: dict = dataclasses.field(default_factory=dict)

    def to_dict(self):
        d = {"n_fragments": int(self.n_fragments), "total_mass": _jsonable(self.total_mass),
             "units": {"n_fragments": "1", "total_mass": "kg"}}
        for name in ("largest", "ejected", "bound", "spin_change", "momentum_transfer", "sfd"):
            part = getattr(self, name)
            d[name] = None if part is None else part.to_dict()
        if d["bound"] is not None:
            d["bound"].pop("bound", None)
            d["bound"]["units"].pop("bound", None)
        if d["sfd"] is not None:
            d["sfd"]["slope"] = _jsonable(self.sfd_slope)
            d["sfd"]["units"]["slope"] = "1"
        d["undefined"] = dict(self.undefined)
        return d


def summarize(frags, *, total_mass=None, target_omega=None, l_target=None, l_impactor=None,
              axis=_Z, iterate=True, with_sfd=True):
    """All the per-run numbers of a family in one :class:`FamilySummary`.

    ``total_mass`` [kg] for the largest remnant's mass fraction (default: sum of fragments);
    ``target_omega`` [rad/s] initial spin of the target (gives ``spin_change``); ``l_target`` and
    ``l_impactor`` [kg m^2/s] (both needed for ``momentum_transfer``); ``axis`` the target's spin
    axis; ``iterate`` for :func:`bound_mass`; ``with_sfd`` include the SFD and its slope.

    A quantity that is undefined for the run (gamma when L_imp = 0, the period of a body that
    does not rotate, the SFD slope of too few fragments, a part whose inputs are not given) is
    NaN/None and its reason is in ``undefined``; it never raises for that.
    """
    frags = _check_fragments(frags)
    if (l_target is None) != (l_impactor is None):
        raise ValueError("l_impactor: give both l_target and l_impactor, or neither")
    undefined = {}
    lr = largest_remnant(frags, total_mass)
    no_spin = "the largest remnant does not rotate (infinite period)"
    if not lr.omega > 0:
        undefined["largest.period"] = no_spin
    sc = None
    if target_omega is None:
        undefined["spin_change"] = "no initial spin of the target given"
    else:
        sc = spin_change(lr, target_omega, axis)
        if sc.omega_initial == 0:
            undefined["spin_change.period_initial"] = "the target does not spin (infinite period)"
        if sc.omega_final == 0:
            undefined["spin_change.period_final"] = no_spin
    mt = None
    if l_impactor is None:
        undefined["momentum_transfer"] = "no impactor: no angular momentum to transfer"
    else:
        mt = _momentum_transfer(lr, l_target, l_impactor, axis)
        if mt.l_impactor == 0:
            undefined["momentum_transfer.gamma"] = ("L_imp = 0 (head-on impact): gamma = (L_lr - L_pb) / L_imp "
                                                    "is undefined; delta_l is the transferred angular momentum")
    slope = math.nan
    if with_sfd:
        try:
            slope = sfd_slope(frags)
        except ValueError as e:
            undefined["sfd.slope"] = str(e).removeprefix("fragments: ")
    return FamilySummary(n_fragments=len(frags), total_mass=lr.total_mass, largest=lr,
                         ejected=ejected_mass(frags, lr.total_mass),
                         bound=bound_mass(frags, iterate=iterate), spin_change=sc, momentum_transfer=mt,
                         sfd=sfd(frags) if with_sfd else None, sfd_slope=slope, undefined=undefined)
