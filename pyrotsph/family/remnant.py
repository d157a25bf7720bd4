"""The largest remnant, the mass bound to it, its spin change and the angular-momentum transfer
(the method's section 4)."""
from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np

from ..physics import G
from ._util import _Z, _as_dict, _axis
from .fragments import Fragments, _check_fragments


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
    (> 0 spin-up, < 0 spin-down); ``period_initial`` [s] = 2 pi / |omega_initial|,
    ``period_final`` [s] = 2 pi / |spin| of the largest remnant, its rotation period about its own
    spin axis, the same as ``LargestRemnant.period`` (one definition of a period: 2 pi over the
    length of the spin vector; None in to_dict when not rotating); ``axis`` unit vector.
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
                      period_final=p(float(np.linalg.norm(lr.spin))), axis=ax)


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
