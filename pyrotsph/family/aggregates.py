"""Fragments as aggregates of touching spheres (the granular reaccumulation's bodies).

    agg, frags = aggregates(m, x, v, r, omega)     # frags: family.Fragments of the aggregates
    agg.axis_ratios[0], agg.bulk_density[0], agg.porosity[0], agg.spin[0]

Bodies are the connected sets of the contact graph: spheres i, j are linked when
|x_i - x_j| <= (1 + tolerance) (r_i + r_j) (friends-of-friends at contact distance,
:func:`pyrotsph.family.friends_of_friends`). Per body (d_i = x_i - X, u_i = v_i - V):

* inertia tensor I = sum [m_i (|d_i|^2 1 - d_i d_i^T) + 0.4 m_i r_i^2 1] about the centre of mass;
* angular momentum L = sum [m_i d_i x u_i + 0.4 m_i r_i^2 omega_i]; spin omega = I^-1 L
  (exact for a rigid rotation about any axis);
* shape: the dynamically equivalent equal-volume ellipsoid (DEEVE) of the same mass and principal
  moments I1 <= I2 <= I3: a^2 = 5 (I2 + I3 - I1) / (2 M), b^2 = 5 (I1 + I3 - I2) / (2 M),
  c^2 = 5 (I1 + I2 - I3) / (2 M); axis ratios b/a, c/a;
* bulk density M / (4/3 pi a b c); grain density M / sum(4/3 pi r_i^3); macro-porosity
  1 - bulk / grain; equivalent diameter (6 V / pi)^(1/3) of the grains' volume (as
  :func:`pyrotsph.family.fragments`).

Pure numpy/scipy, SI units, sorted by mass as :class:`pyrotsph.family.Fragments` (index 0 is
the largest remnant).
"""
from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np

from ._util import _jsonable
from .fragments import Fragments, fragments, friends_of_friends


@dataclasses.dataclass
class Aggregates:
    """Per body (largest first): ``mass`` [kg], ``diameter`` [m] (equivalent, grains' volume),
    ``spin`` [rad/s] = I^-1 L, ``angular_momentum`` [kg m^2/s] about the body's centre of mass,
    ``inertia`` (3, 3) [kg m^2], ``principal_moments`` I1 <= I2 <= I3 [kg m^2], ``semi_axes``
    a >= b >= c [m] of the DEEVE, ``axis_ratios`` (b/a, c/a), ``bulk_density`` and
    ``grain_density`` [kg/m^3], ``porosity`` [1], ``n_members``; ``labels`` per sphere."""

    mass: np.ndarray
    diameter: np.ndarray
    spin: np.ndarray
    angular_momentum: np.ndarray
    inertia: np.ndarray
    principal_moments: np.ndarray
    semi_axes: np.ndarray
    axis_ratios: np.ndarray
    bulk_density: np.ndarray
    grain_density: np.ndarray
    porosity: np.ndarray
    n_members: np.ndarray
    labels: np.ndarray

    UNITS: ClassVar[dict] = {"mass": "kg", "diameter": "m", "spin": "rad/s", "angular_momentum": "kg m^2/s",
                             "inertia": "kg m^2", "principal_moments": "kg m^2", "semi_axes": "m",
                             "axis_ratios": "1", "bulk_density": "kg/m^3", "grain_density": "kg/m^3",
                             "porosity": "1", "n_members": "1"}

    def __len__(self):
        return len(self.mass)

    def body(self, k: int = 0) -> dict:
        """JSON-able dict of body ``k`` (0: the largest remnant)."""
        d = {f.name: getattr(self, f.name)[k] for f in dataclasses.fields(self) if f.name != "labels"}
        d = _jsonable(d)
        d["units"] = dict(self.UNITS)
        return d


def contact_labels(position, radius, tolerance: float = 0.01) -> np.ndarray:
    """Body label per sphere: connected components of |x_i - x_j| <= (1 + tolerance)(r_i + r_j)."""
    r = np.asarray(radius, float)
    if not (math.isfinite(tolerance) and tolerance >= 0):
        raise ValueError(f"tolerance: must be >= 0, got {tolerance!r}")
    return friends_of_friends(position, 2.0 * (1.0 + tolerance) * r)


def aggregates(mass, position, velocity, radius, omega=None, *, tolerance: float = 0.01,
               labels=None) -> tuple[Aggregates, Fragments]:
    """Bodies of touching spheres; returns (:class:`Aggregates`, :class:`pyrotsph.family.Fragments`)
    in the same order. The Fragments (for the SFD, the largest remnant and the summary) carry the
    tensor spin I^-1 L. ``labels`` (N,) gives the grouping directly instead of the contact graph."""
    m = np.asarray(mass, float)
    x = np.asarray(position, float)
    r = np.asarray(radius, float)
    lab = contact_labels(x, r, tolerance) if labels is None else np.asarray(labels)
    frags = fragments(m, x, velocity, radius=r, omega=omega, labels=lab)
    v = np.asarray(velocity, float)
    w = np.zeros_like(x) if omega is None else np.asarray(omega, float)
    g = frags.labels
    ng = len(frags)
    d = x - frags.position[g]
    u = v - frags.velocity[g]
    i_own = 0.4 * m * r**2
    eye = np.eye(3)
    per = m[:, None, None] * (np.einsum("ij,ij->i", d, d)[:, None, None] * eye - d[:, :, None] * d[:, None, :])
    per += i_own[:, None, None] * eye
    inertia = np.zeros((ng, 3, 3))
    np.add.at(inertia, g, per)
    L = np.zeros((ng, 3))
    np.add.at(L, g, m[:, None] * np.cross(d, u) + i_own[:, None] * w)
    spin = np.linalg.solve(inertia, L[:, :, None])[:, :, 0]
    pm = np.linalg.eigvalsh(inertia)  # ascending: I1 <= I2 <= I3
    M = frags.mass
    s2 = 2.5 / M[:, None] * np.stack([pm[:, 1] + pm[:, 2] - pm[:, 0], pm[:, 0] + pm[:, 2] - pm[:, 1],
                                      pm[:, 0] + pm[:, 1] - pm[:, 2]], axis=1)
    axes = np.sqrt(np.maximum(s2, 0.0))
    v_bulk = 4.0 / 3.0 * math.pi * axes.prod(axis=1)
    v_grain = np.bincount(g, weights=4.0 / 3.0 * math.pi * r**3, minlength=ng)
    with np.errstate(divide="ignore"):
        bulk = np.where(v_bulk > 0, M / np.where(v_bulk > 0, v_bulk, 1.0), np.inf)
    grain = M / v_grain
    agg = Aggregates(mass=M.copy(), diameter=frags.diameter.copy(), spin=spin, angular_momentum=L, inertia=inertia,
                     principal_moments=pm, semi_axes=axes,
                     axis_ratios=np.stack([axes[:, 1] / axes[:, 0], axes[:, 2] / axes[:, 0]], axis=1),
                     bulk_density=bulk, grain_density=grain, porosity=1.0 - bulk / grain,
                     n_members=frags.n_members.copy(), labels=g.copy())
    return agg, dataclasses.replace(frags, spin=spin)
