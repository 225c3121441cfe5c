"""
Checks in one place.

The core's arguments (``positive``, ``per_joint``: ValueError naming the
argument) and parameter values (``distinct``, ``not_empty``: SettingsError).
"""

from collections import Counter
import math
from typing import Optional

from flma_ros.params.spec import SettingsError
import numpy as np


def positive(name: str, value) -> float:
    """Return value as a positive finite float."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a positive number, got {value!r}') from None
    if not (math.isfinite(value) and value > 0.0):
        raise ValueError(f'{name} must be a positive number, got {value}')
    return value


def non_negative(name: str, value) -> float:
    """Return value as a finite float >= 0."""
    try:
        value = float(value)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a number >= 0, got {value!r}') from None
    if not (math.isfinite(value) and value >= 0.0):
        raise ValueError(f'{name} must be a number >= 0, got {value}')
    return value


def per_joint(name: str, value, require_positive: bool = False, *, n_joints: int,
              allow_inf: bool = False, minimum: Optional[float] = None) -> np.ndarray:
    """
    Broadcast one number (or a list of one), or check ``n_joints`` numbers, to an array.

    One value means every joint; a list must have one entry per controlled
    joint. Entries must be finite (``allow_inf``: +inf too), positive with
    ``require_positive``, and at least ``minimum`` when it is given.
    """
    try:
        arr = np.array(value, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(f'{name} must be a number or a list of {n_joints} numbers, '
                         f'got {value!r}') from None
    if arr.ndim == 0 or arr.shape == (1,):
        arr = np.full(n_joints, float(arr.reshape(-1)[0]))
    if arr.shape != (n_joints,):
        raise ValueError(f'{name} must be a number or a list of {n_joints} numbers (one per '
                         f'joint), got {arr.size}')
    bad = np.isnan(arr) | (np.isneginf(arr) if allow_inf else np.isinf(arr))
    if bad.any():
        raise ValueError(f'{name} must be finite, got {arr.tolist()}')
    if require_positive and np.any(arr <= 0.0):
        raise ValueError(f'{name} must be positive, got {arr.tolist()}')
    if minimum is not None and np.any(arr < minimum):
        raise ValueError(f'{name} must be >= {minimum:g}, got {arr.tolist()}')
    return arr


def distinct(name: str, value: tuple) -> tuple:
    """Refuse repeated entries (in linear time: values may come from a message)."""
    repeated = [v for v, count in Counter(value).items() if count > 1]
    if repeated:
        shown = ', '.join(map(str, repeated[:5])) + (', ...' if len(repeated) > 5 else '')
        raise SettingsError(f'{name} must not repeat entries: {shown}')
    return value


def not_empty(name: str, value: tuple) -> tuple:
    """Refuse an empty list."""
    if not value:
        raise SettingsError(f'{name} must not be empty')
    return value


def chain(*checks):
    def check(name, value):
        for one in checks:
            value = one(name, value)
        return value
    return check
