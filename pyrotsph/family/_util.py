"""Helpers shared by the modules of :mod:`pyrotsph.family`: JSON-able values, input checks."""
from __future__ import annotations

import dataclasses
import math

import numpy as np

_Z = (0.0, 0.0, 1.0)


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

