"""Planar piecewise-constant-curvature (PCC) kinematics of the two-segment cilium, in numpy.

A small, vectorised helper for the video renderer and for drawing fits: it mirrors the Rust
core's kinematics (DESIGN.md §2-3) without its Jacobians. Conventions (DESIGN.md §2): base at the
origin, base tangent along +y, ``q_i`` is the curvature of segment ``i`` in 1/m and ``q > 0``
bends toward +x. The tangent angle at arclength ``s``, measured from +y toward +x, is
``phi(s) = q1 s`` on segment 1 and ``q1 L1 + q2 (s - L1)`` on segment 2.

A point at local arclength ``sigma`` of a segment of curvature ``q`` sits, in the segment's own
frame (x lateral toward the bending side of ``q > 0``, y along its base tangent), at
``sigma * [(1 - cos t)/t, sin(t)/t]`` with ``t = q sigma``: the same point as DESIGN.md's
``sigma sinc(t/2) [sin(t/2), cos(t/2)]``. Both kernels switch to a Taylor series for small ``|t|``
so that ``q = 0`` is an ordinary point (DESIGN.md §3: never divide by ``q``, never clamp it).

Examples
--------
>>> import numpy as np
>>> from cilia import pcc
>>> pcc.tip([0.0, 0.0], (3e-3, 5e-3))  # straight: the tip is on +y at L1 + L2
array([0.   , 0.008])
>>> bool(pcc.tip([1e3, 0.0], (3e-3, 5e-3))[0] > 0)  # q1 > 0 bends toward +x
True
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "backbone",
    "check_lengths",
    "points",
    "sin_over_t",
    "tangent_angle",
    "tip",
    "versine_over_t",
]

# Below this |t| the kernels use their Taylor series. At |t| = 0.1 the 5-term series is
# converged to ~1e-19 and the closed forms have lost at most one digit to cancellation.
_SERIES_SWITCH = 0.1


def sin_over_t(t: ArrayLike) -> NDArray[np.float64]:
    """``sin(t)/t``, exact through ``t = 0``.

    Parameters
    ----------
    t : array_like [rad]
        Argument.

    Returns
    -------
    ndarray [-]
        ``sin(t)/t`` with the limit 1 at ``t = 0``, the shape of ``t``.

    Notes
    -----
    A Taylor series below ``|t| = 0.1``, where it is converged to about 1e-19.
    """
    t = np.asarray(t, dtype=float)
    t2 = t * t
    small = np.abs(t) < _SERIES_SWITCH
    series = 1.0 - t2 / 6.0 * (1.0 - t2 / 20.0 * (1.0 - t2 / 42.0 * (1.0 - t2 / 72.0)))
    safe_t = np.where(small, 1.0, t)
    return np.where(small, series, np.sin(safe_t) / safe_t)


def versine_over_t(t: ArrayLike) -> NDArray[np.float64]:
    """``(1 - cos t)/t``, exact through ``t = 0`` (no cancellation near 0).

    Parameters
    ----------
    t : array_like [rad]
        Argument.

    Returns
    -------
    ndarray [-]
        ``(1 - cos t)/t`` with the limit 0 at ``t = 0``, the shape of ``t``.

    Notes
    -----
    A Taylor series below ``|t| = 0.1``; above it ``2 sin²(t/2)/t``, which avoids the
    cancellation of the naive form for moderate ``t``.
    """
    t = np.asarray(t, dtype=float)
    t2 = t * t
    small = np.abs(t) < _SERIES_SWITCH
    series = t / 2.0 * (1.0 - t2 / 12.0 * (1.0 - t2 / 30.0 * (1.0 - t2 / 56.0 * (1.0 - t2 / 90.0))))
    safe_t = np.where(small, 1.0, t)
    # 1 - cos t = 2 sin^2(t/2) avoids the cancellation of the naive form for moderate t.
    return np.where(small, series, 2.0 * np.sin(safe_t / 2.0) ** 2 / safe_t)


def check_lengths(lengths: Sequence[float]) -> tuple[float, float]:
    """Validate segment lengths ``(L1, L2)``.

    Parameters
    ----------
    lengths : sequence of float [m]
        Lengths of the base and tip segments.

    Returns
    -------
    tuple of float [m]
        ``(L1, L2)``.

    Raises
    ------
    ValueError
        If there are not two finite lengths > 0.
    """
    values = np.asarray(lengths, dtype=float).ravel()
    if values.shape != (2,) or not np.all(np.isfinite(values)) or np.any(values <= 0.0):
        raise ValueError(f"lengths must be two finite segment lengths > 0 (m), got {lengths!r}")
    return float(values[0]), float(values[1])


def _curvatures(q: ArrayLike) -> NDArray[np.float64]:
    q = np.asarray(q, dtype=float)
    if q.ndim == 0 or q.shape[-1] != 2:
        raise ValueError(f"q must have shape (..., 2) (curvatures q1, q2 in 1/m), got {q.shape}")
    return q


def _arclengths(s: ArrayLike, total: float) -> NDArray[np.float64]:
    s = np.asarray(s, dtype=float)
    tolerance = 1e-12 * total
    if (
        s.ndim != 1
        or np.any(~np.isfinite(s))
        or np.any(s < -tolerance)
        or np.any(s > total + tolerance)
    ):
        raise ValueError(f"s must be a 1-D array of arclengths in [0, L1 + L2] = [0, {total:g}] m")
    return np.clip(s, 0.0, total)


def tangent_angle(s: ArrayLike, q: ArrayLike, lengths: Sequence[float]) -> NDArray[np.float64]:
    """Tangent angle ``phi(s)`` from +y toward +x (DESIGN.md §2).

    Parameters
    ----------
    s : array_like, shape (M,) [m]
        Arclengths from the base, in ``[0, L1 + L2]``.
    q : array_like, shape (..., 2) [1/m]
        Curvatures ``(q1, q2)``, one row per frame.
    lengths : sequence of float [m]
        Segment lengths ``(L1, L2)``.

    Returns
    -------
    ndarray, shape (..., M) [rad]
        Tangent angle: ``q1 s`` on segment 1, ``q1 L1 + q2 (s - L1)`` on segment 2.

    Raises
    ------
    ValueError
        If ``q`` does not have shape ``(..., 2)``, the lengths are not two finite numbers > 0, or
        ``s`` is not a 1-d array of finite arclengths within ``[0, L1 + L2]``.
    """
    length1, length2 = check_lengths(lengths)
    q = _curvatures(q)
    s = _arclengths(s, length1 + length2)
    q1 = q[..., 0:1]
    q2 = q[..., 1:2]
    on_first = s <= length1
    return np.where(on_first, q1 * s, q1 * length1 + q2 * (s - length1))


def points(s: ArrayLike, q: ArrayLike, lengths: Sequence[float]) -> NDArray[np.float64]:
    """Backbone points at arclengths ``s`` (DESIGN.md §3).

    Parameters
    ----------
    s : array_like, shape (M,) [m]
        Arclengths from the base, in ``[0, L1 + L2]``.
    q : array_like, shape (..., 2) [1/m]
        Curvatures ``(q1, q2)``, one row per frame.
    lengths : sequence of float [m]
        Segment lengths ``(L1, L2)``.

    Returns
    -------
    ndarray, shape (..., M, 2) [m]
        Points ``(x, y)`` in the base frame.

    Raises
    ------
    ValueError
        If ``q`` does not have shape ``(..., 2)``, the lengths are not two finite numbers > 0, or
        ``s`` is not a 1-d array of finite arclengths within ``[0, L1 + L2]``.
    """
    length1, length2 = check_lengths(lengths)
    q = _curvatures(q)
    s = _arclengths(s, length1 + length2)
    q1 = q[..., 0:1]
    q2 = q[..., 1:2]

    # Segment 1 in the base frame.
    sigma1 = np.minimum(s, length1)
    t1 = q1 * sigma1
    x = sigma1 * versine_over_t(t1)
    y = sigma1 * sin_over_t(t1)

    # Segment 2: its own-frame point, rotated by the end angle of segment 1 and shifted to the
    # end point of segment 1 (lateral axis (cos a, -sin a), tangent axis (sin a, cos a)).
    sigma2 = np.maximum(s - length1, 0.0)
    t2 = q2 * sigma2
    lateral = sigma2 * versine_over_t(t2)
    along = sigma2 * sin_over_t(t2)
    theta1 = q1 * length1
    cos_a, sin_a = np.cos(theta1), np.sin(theta1)
    x = x + lateral * cos_a + along * sin_a
    y = y - lateral * sin_a + along * cos_a
    return np.stack([x, y], axis=-1)


def backbone(
    q: ArrayLike, lengths: Sequence[float], samples: int = 101
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Evenly spaced backbone points from base to tip.

    Parameters
    ----------
    q : array_like, shape (..., 2) [1/m]
        Curvatures ``(q1, q2)``.
    lengths : sequence of float [m]
        Segment lengths ``(L1, L2)``.
    samples : int, optional
        Number of points, >= 2. Default 101.

    Returns
    -------
    s : ndarray, shape (samples,) [m]
        Arclengths, from 0 to ``L1 + L2``.
    xy : ndarray, shape (..., samples, 2) [m]
        Points ``(x, y)`` in the base frame.

    Raises
    ------
    ValueError
        If ``samples`` is not an integer >= 2, or ``q`` or the lengths are invalid.
    """
    if int(samples) != samples or samples < 2:
        raise ValueError(f"samples must be an integer >= 2, got {samples!r}")
    length1, length2 = check_lengths(lengths)
    s = np.linspace(0.0, length1 + length2, int(samples))
    return s, points(s, q, (length1, length2))


def tip(q: ArrayLike, lengths: Sequence[float]) -> NDArray[np.float64]:
    """Tip position ``h(q) = p(L1 + L2)`` (DESIGN.md §3).

    Parameters
    ----------
    q : array_like, shape (..., 2) [1/m]
        Curvatures ``(q1, q2)``.
    lengths : sequence of float [m]
        Segment lengths ``(L1, L2)``.

    Returns
    -------
    ndarray, shape (..., 2) [m]
        Tip position ``(x, y)`` in the base frame.

    Raises
    ------
    ValueError
        If ``q`` does not have shape ``(..., 2)`` or the lengths are not two finite numbers > 0.
    """
    length1, length2 = check_lengths(lengths)
    return points(np.array([length1 + length2]), q, (length1, length2))[..., 0, :]
