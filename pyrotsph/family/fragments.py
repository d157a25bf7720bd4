"""Fragments (bodies) of a family from particles: :class:`Fragments`, :func:`fragments` and
:func:`friends_of_friends` (SPH output grouped into bodies)."""
from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np

from ._util import _jsonable, _per_particle, _periods, _vec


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
    m, x, v, w, a, volume = _particles(mass, position, velocity, radius, omega, density)
    raw = _group_of(x, labels, linking_length)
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


def _particles(mass, position, velocity, radius, omega, density):
    """The checked per-particle inputs of :func:`fragments`: m, x, v, omega, the sphere radius a
    and the volume."""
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
    return m, x, v, w, a, volume


def _group_of(x, labels, linking_length):
    """The group of each particle (N,) before sorting: from ``labels``, by friends-of-friends
    with ``linking_length``, or one group per particle."""
    n = len(x)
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
    return raw.ravel()


def _check_fragments(frags):
    if not isinstance(frags, Fragments):
        raise ValueError(f"fragments: expected a Fragments (from analysis.fragments), got {type(frags).__name__}")
    if len(frags) == 0:
        raise ValueError("fragments: empty")
    return frags
