"""The cumulative size-frequency distribution and its power-law slope: :class:`SFD`, :func:`sfd`,
:class:`SFDFit`, :func:`sfd_fit` (the one fit used by the summary, campaigns and the accuracy
harness), :func:`sfd_slope` and :func:`particle_diameter`."""
from __future__ import annotations

import dataclasses
import math
from typing import ClassVar

import numpy as np

from ._util import _as_dict
from .fragments import Fragments

#: The fit of the SFD starts at this multiple of the target's particle size d_p (the diameter of
#: the sphere of one target particle's volume, :func:`particle_diameter`). A body of 2 d_p holds
#: the volume of 8 target particles; the hand-off spheres of single particles (about d_p: the
#: sphere of one particle's mass at its density at the hand-off), pairs of them (1.26 d_p) and
#: the impactor's smaller particles are the resolution limit, not the family.
RESOLUTION_MULTIPLE = 2.0
#: Fewer distinct sizes than this in the fit range: the slope is undefined (with the reason).
MIN_SIZES = 5
#: Families drawn for the slope's uncertainty (a parametric bootstrap; fixed seed: reproducible).
BOOTSTRAP_SAMPLES = 200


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
    d = _diameters(diameter)
    ds = np.sort(d)[::-1]
    count = len(ds) - np.searchsorted(np.sort(d), ds, side="left")
    return SFD(diameter=ds, count=count.astype(int))


def particle_diameter(target_diameter, particles):
    """d_p [m]: the diameter of the sphere of one target particle's volume, V_t / N, for a target
    of ``target_diameter`` [m] made of ``particles`` equal particles: D_t / N^(1/3)."""
    n = int(particles)
    if not (math.isfinite(float(target_diameter)) and float(target_diameter) > 0):
        raise ValueError(f"target_diameter: must be > 0, got {target_diameter!r}")
    if n < 1:
        raise ValueError(f"particles: must be >= 1, got {particles!r}")
    return float(target_diameter) / n ** (1.0 / 3.0)


@dataclasses.dataclass
class SFDFit:
    """The power-law fit N(>=D) ~ D^slope of the fragments other than the largest remnant.

    ``slope`` [1] (< 0) the least-squares slope of log N(>=D) against log D over the distinct
    diameters in [``d_min``, ``d_max``] [m]; ``d_min`` = ``multiple`` x ``particle_diameter``
    (the target's particle size d_p [m]); ``n_sizes`` the distinct diameters fitted and
    ``n_fragments`` the fragments in the range; ``slope_error`` [1] the standard deviation of the
    slope fitted in the same way to ``samples`` families of ``n_fragments`` bodies drawn from the
    fitted power law above ``d_min`` (a parametric bootstrap: how much the slope of a family of
    this size scatters).
    Undefined (slope and slope_error NaN, null in to_dict) when fewer than ``min_sizes`` distinct
    sizes are in the range; ``reason`` then says why (None when defined).
    """

    slope: float
    slope_error: float
    d_min: float
    d_max: float
    n_sizes: int
    n_fragments: int
    particle_diameter: float
    multiple: float
    min_sizes: int
    samples: int
    reason: str | None = None

    UNITS: ClassVar[dict] = {"slope": "1", "slope_error": "1", "d_min": "m", "d_max": "m", "n_sizes": "1",
                             "n_fragments": "1", "particle_diameter": "m", "multiple": "1", "min_sizes": "1",
                             "samples": "1"}

    @property
    def defined(self) -> bool:
        return self.reason is None

    def to_dict(self):
        d = _as_dict(self)
        d["method"] = (f"least squares of log10 N(>=D) against log10 D over the distinct diameters >= "
                       f"{self.multiple:g} x the target particle size, the largest remnant left out; "
                       f"slope_error: standard deviation of the same fit to {self.samples} families of "
                       "n_fragments bodies drawn from the fitted power law above d_min")
        return d


def sfd_fit(fragments_or_diameters, particle_diameter, *, multiple=RESOLUTION_MULTIPLE, min_sizes=MIN_SIZES,
            samples=BOOTSTRAP_SAMPLES) -> SFDFit:
    """The slope of the cumulative SFD of a family (:class:`SFDFit`); never raises for too few
    fragments (the fit is then undefined with its reason).

    ``fragments_or_diameters``: a :class:`Fragments` or the diameters [m] of every body, the
    largest remnant included (the largest body is left out of the fit and of the counts);
    ``particle_diameter`` [m] the target's particle size d_p (:func:`particle_diameter`); the fit
    takes the fragments with D >= ``multiple`` d_p (default :data:`RESOLUTION_MULTIPLE`) and
    needs ``min_sizes`` distinct diameters there (default :data:`MIN_SIZES`).
    """
    d = np.sort(_diameters(fragments_or_diameters))[::-1]
    dp = float(particle_diameter)
    if not (math.isfinite(dp) and dp > 0):
        raise ValueError(f"particle_diameter: must be > 0, got {particle_diameter!r}")
    multiple, min_sizes, samples = float(multiple), int(min_sizes), int(samples)
    if not (math.isfinite(multiple) and multiple > 0):
        raise ValueError(f"multiple: must be > 0, got {multiple!r}")
    if min_sizes < 2:
        raise ValueError(f"min_sizes: a line needs at least 2 sizes, got {min_sizes}")
    d_min = multiple * dp
    rest = d[1:]  # the largest remnant is not part of the fragments' SFD
    inside = rest[rest >= d_min]
    n_sizes = len(np.unique(inside))
    fit = SFDFit(slope=math.nan, slope_error=math.nan, d_min=d_min,
                 d_max=float(inside[0]) if len(inside) else math.nan, n_sizes=n_sizes, n_fragments=len(inside),
                 particle_diameter=dp, multiple=multiple, min_sizes=min_sizes, samples=samples)
    if len(rest) == 0:
        fit.reason = "only the largest remnant is left: no fragments for a slope"
    elif n_sizes < min_sizes:
        fit.reason = (f"{n_sizes} distinct fragment size{'' if n_sizes == 1 else 's'} at or above {multiple:g} x the target particle size "
                      f"(D >= {d_min:.4g} m; {len(rest)} fragments besides the largest remnant, "
                      f"{len(rest) - len(inside)} below the limit), {min_sizes} needed")
    if fit.reason is not None:
        return fit
    fit.slope = _slope(inside)
    # parametric bootstrap: the same fit of families of the same size drawn from the fitted
    # power law above d_min, N(>=D) = n (D / d_min)^slope
    rng = np.random.default_rng(0)
    boot = [_slope(d_min * rng.uniform(size=len(inside)) ** (1.0 / fit.slope)) for _ in range(samples)]
    fit.slope_error = float(np.std(boot, ddof=1)) if samples >= 2 else math.nan
    return fit


def sfd_slope(fragments_or_diameters, particle_diameter, **kw) -> float:
    """The slope of :func:`sfd_fit`; raises ValueError (``fragments: ...`` and the reason) when
    it is undefined."""
    fit = sfd_fit(fragments_or_diameters, particle_diameter, **kw)
    if not fit.defined:
        raise ValueError(f"fragments: {fit.reason}")
    return fit.slope


def _slope(d):
    """Least-squares slope of log10 N(>=D) against log10 D over the distinct diameters of ``d``."""
    s = sfd(d)
    dd, first = np.unique(s.diameter, return_index=True)
    q, _ = np.polyfit(np.log10(dd), np.log10(s.count[first]), 1)
    return float(q)


def _diameters(x):
    d = np.asarray(x.diameter if isinstance(x, Fragments) else x, dtype=float).ravel()
    if isinstance(x, Fragments) and len(d) == 0:
        raise ValueError("fragments: empty")
    if not np.all(np.isfinite(d)) or not np.all(d > 0):
        raise ValueError("diameter: every value must be finite and > 0")
    return d


__all__ = ["SFD", "sfd", "SFDFit", "sfd_fit", "sfd_slope", "particle_diameter", "RESOLUTION_MULTIPLE",
           "MIN_SIZES", "BOOTSTRAP_SAMPLES"]
