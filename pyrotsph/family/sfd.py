"""The cumulative size-frequency distribution: :class:`SFD`, :func:`sfd`, :func:`sfd_slope`."""
from __future__ import annotations

import dataclasses
from typing import ClassVar

import numpy as np

from ._util import _as_dict
from .fragments import Fragments, _check_fragments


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
