"""The backlight as a smooth surface: vignetting and light gradients, fitted on sparse samples
(DESIGN.md §8). Shared by the per-frame threshold (:mod:`cilia.vision.region`) and the
flattening of a calibration frame (:mod:`cilia.vision.support`)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from cilia import _cilia

__all__ = ["fit_backlight", "quadratic_terms"]


def quadratic_terms(u: NDArray, v: NDArray, box: tuple[int, int, int, int]) -> NDArray:
    """``1, x, y, x^2, x y, y^2`` with ``(x, y)`` the crop coordinates scaled to [-1, 1]."""
    x = 2.0 * np.asarray(u, dtype=float) / max(box[2] - 1, 1) - 1.0
    y = 2.0 * np.asarray(v, dtype=float) / max(box[3] - 1, 1) - 1.0
    return np.stack([np.ones_like(x), x, y, x * x, x * y, y * y], axis=-1)


def fit_backlight(
    values: NDArray[np.float64],
    design: NDArray[np.float64],
    bright: NDArray[np.bool_],
    iterations: int,
    upper: float = math.inf,
) -> NDArray[np.float64] | None:
    """Coefficients of the quadratic backlight through the ``bright`` samples, refitted
    ``iterations - 1`` more times on the samples within ``[0.8, upper]`` times the fit (neither
    the dark cilium nor, with a finite ``upper``, a support brighter than the backlight).
    ``None`` when too few samples are bright or the first fit is singular.

    Normal equations of the 6-term fit: a LAPACK least-squares solve on a few thousand rows was
    measured at 10 ms on a busy two-core machine (thread contention); the 6x6 normal matrix of
    the selected rows costs ~50 us. Computed in the extension (``cilia._cilia.
    vision_fit_backlight``, ``rust/vision_kernels.rs``): sums in sample order and a pivoted
    elimination instead of BLAS and LAPACK, the same coefficients to rounding
    (``tests/python/test_vision_kernels.py`` keeps the NumPy version as the reference).
    """
    return _cilia.vision_fit_backlight(
        np.ascontiguousarray(values, dtype=np.float64),
        np.ascontiguousarray(design, dtype=np.float64),
        np.ascontiguousarray(bright, dtype=np.bool_),
        int(iterations),
        float(upper),
    )
