"""Strict argument checks shared by the Python API: every message names the argument.

Python's ``float()`` accepts ``True``, ``"1.5"`` and (with a warning, dropping the imaginary
part) NumPy complex scalars; a cilium parameter or a simulation setting given as any of those
is a mistake, so these checks accept only real numbers: ``int``, ``float`` and NumPy's integer
and floating types, never ``bool``.
"""

from __future__ import annotations

import math
import numbers
from collections.abc import Mapping
from typing import Any

import numpy as np


def number(value: Any, name: str, *, finite: bool = True) -> float:
    """``value`` as a float if it is a real number (not a bool, str or complex)."""
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Real):
        raise ValueError(f"{name} must be a number, got {value!r}")
    v = float(value)
    if finite and not math.isfinite(v):
        raise ValueError(f"{name} must be finite (no NaN or inf), got {v}")
    return v


def positive(value: Any, name: str, unit: str = "s") -> float:
    """A finite number > 0."""
    v = number(value, name, finite=False)
    if not (math.isfinite(v) and v > 0.0):
        raise ValueError(f"{name} must be finite and > 0 ({unit}), got {v}")
    return v


def non_negative(value: Any, name: str, unit: str = "s") -> float:
    """A finite number >= 0."""
    v = number(value, name, finite=False)
    if not (math.isfinite(v) and v >= 0.0):
        raise ValueError(f"{name} must be finite and >= 0 ({unit}), got {v}")
    return v


def numbers_of(value: Any, count: int, name: str, what: str = "numbers") -> tuple[float, ...]:
    """Exactly ``count`` finite real numbers from a sequence or array."""
    if isinstance(value, (str, bytes, Mapping)) or not hasattr(value, "__iter__"):
        raise ValueError(f"{name} must be {count} {what}, got {value!r}")
    if isinstance(value, np.ndarray) and value.dtype.kind not in "iuf":
        raise ValueError(f"{name} must be {count} real {what}, got an array of {value.dtype}")
    items = list(np.asarray(value).ravel()) if isinstance(value, np.ndarray) else list(value)
    if len(items) != count:
        raise ValueError(f"{name} must be {count} {what}, got {len(items)}")
    return tuple(number(v, f"{name}[{i}]") for i, v in enumerate(items))
