"""The ejected mass (the paper's M_ej), the ejected-mass ratio mu_ej (Eq. 22) and averages over
impact angles (Eq. 24)."""
from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np

from ._util import _as_dict
from .fragments import _check_fragments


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
