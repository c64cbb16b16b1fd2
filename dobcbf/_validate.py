"""Input checks shared by the public API: every error names the argument and its value."""

from __future__ import annotations

import math

import numpy as np


def check_finite_array(name: str, value, shape: tuple | None = None) -> np.ndarray:
    """``value`` as a float array; ``ValueError`` naming ``name`` if it is not finite or has the
    wrong shape (``None`` in ``shape`` matches any length)."""
    if (
        type(value) is np.ndarray
        and value.dtype == np.float64
        and value.shape == shape
        and value.ndim == 1
    ):
        # fast path of the filter's hot loop: a few floats are checked quicker as Python floats
        if not all(map(math.isfinite, value.tolist())):
            raise ValueError(f"{name} must be finite, got {value!r}")
        return value.copy()
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be numeric, got {value!r}") from exc
    if shape is not None:
        ok = arr.ndim == len(shape) and all(s is None or s == d for s, d in zip(shape, arr.shape))
        if not ok:
            want = "(" + ", ".join("N" if s is None else str(s) for s in shape) + ")"
            raise ValueError(f"{name} must have shape {want}, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return arr


def check_positive(name: str, value) -> float:
    """``value`` as a float > 0, else ``ValueError`` naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number > 0, got {value!r}") from exc
    if not math.isfinite(v) or v <= 0:
        raise ValueError(f"{name} must be a finite number > 0, got {value!r}")
    return v


def check_nonnegative(name: str, value) -> float:
    """``value`` as a float >= 0, else ``ValueError`` naming ``name``."""
    try:
        v = float(value)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{name} must be a number >= 0, got {value!r}") from exc
    if not math.isfinite(v) or v < 0:
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
    return v
