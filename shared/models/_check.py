"""Input checks shared by the models: every failure is a ValueError that names the parameter."""
from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np


def positive(name: str, value: float) -> float:
    """A finite scalar > 0."""
    v = finite_scalar(name, value)
    if v <= 0.0:
        raise ValueError(f"{name} must be > 0, got {v!r}")
    return v


def non_negative(name: str, value: float) -> float:
    """A finite scalar >= 0."""
    v = finite_scalar(name, value)
    if v < 0.0:
        raise ValueError(f"{name} must be >= 0, got {v!r}")
    return v


def finite_scalar(name: str, value: float) -> float:
    """A finite real scalar (bool is refused: it is almost always a mistake)."""
    if type(value) is float:                      # the common case, kept cheap for hot paths
        if math.isfinite(value):
            return value
        raise ValueError(f"{name} must be finite, got {value!r}")
    if isinstance(value, (bool, np.bool_)):
        raise ValueError(f"{name} must be a number, got a bool")
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be a number, got {value!r}") from None
    if arr.ndim != 0:
        raise ValueError(f"{name} must be a scalar, got shape {arr.shape}")
    v = float(arr)
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {v!r}")
    return v


def finite_array(name: str, value, shape_tail: Sequence[int] | None = None) -> np.ndarray:
    """A float array with finite entries; ``shape_tail`` fixes the trailing dimensions."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f"{name} must be numeric, got {type(value).__name__}") from None
    if shape_tail is not None:
        tail = tuple(shape_tail)
        if arr.ndim < len(tail) or arr.shape[arr.ndim - len(tail):] != tail:
            raise ValueError(f"{name} must have trailing shape {tail}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN/inf)")
    return arr


def vector(name: str, value, n: int) -> np.ndarray:
    """A finite 1-D vector of exactly ``n`` numbers."""
    arr = finite_array(name, value)
    if arr.shape != (n,):
        raise ValueError(f"{name} must have {n} values, got shape {arr.shape}")
    return arr
