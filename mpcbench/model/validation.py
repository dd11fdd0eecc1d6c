"""Checks of physical parameters and gains: a bad value raises ParameterError naming the field."""

from __future__ import annotations

import math

import numpy as np

from mpcbench.errors import ParameterError

__all__ = ["check_positive", "check_vec3"]


def check_positive(name: str, value: float, *, allow_zero: bool = False) -> float:
    """``value`` as a float, checked positive (or non-negative) and finite."""
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise ParameterError(f"{name} must be a number, got {value!r}") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise ParameterError(f"{name} must be {'non-negative' if allow_zero else 'positive'} and "
                             f"finite, got {value!r}")
    return v


def check_vec3(name: str, value, *, positive: bool = False, allow_zero: bool = True
               ) -> tuple[float, float, float]:
    """A scalar (all three) or a 3-vector as a tuple of floats, checked finite (and
    non-negative)."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(3, float(arr))
    if arr.shape != (3,):
        raise ParameterError(f"{name} must be a scalar or a 3-vector, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ParameterError(f"{name} must be finite, got {arr.tolist()}")
    if positive and (np.any(arr < 0) or (not allow_zero and np.any(arr == 0))):
        raise ParameterError(f"{name} must be {'non-negative' if allow_zero else 'positive'}, got "
                             f"{arr.tolist()}")
    return float(arr[0]), float(arr[1]), float(arr[2])
