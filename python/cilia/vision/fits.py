"""Arc fits of centreline points: the definition of ``q`` every measurement shares
(DESIGN.md §8)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cilia import _cilia, pcc
from cilia.vision.settings import ExtractionSettings


def fit_arc_with_pose(points: ArrayLike, origin: ArrayLike, angle: float) -> tuple[float, float]:
    """Curvature of an arc through a known point with a known tangent (DESIGN.md §8).

    In the frame of the pose (``u`` along the tangent ``(sin angle, cos angle)``, ``w`` toward
    its +x side ``(cos angle, -sin angle)``) the circle of curvature ``kappa`` through the origin
    tangent to ``u`` is ``kappa (u^2 + w^2) / 2 - w = 0``. Its left side is, to first order, the
    signed distance of a point to the circle, and linear in ``kappa``: least squares give
    ``kappa = sum(w g) / sum(g^2)`` with ``g = (u^2 + w^2) / 2``. No division by ``kappa``
    anywhere, so a straight segment is an ordinary case.

    Parameters
    ----------
    points : array_like, shape (N, 2) [m]
        Points on the segment's centerline, model frame.
    origin : array_like, shape (2,) [m]
        The segment's base point, model frame.
    angle : float [rad]
        The segment's base tangent angle from +y toward +x.

    Returns
    -------
    kappa : float [1/m]
        Signed curvature, > 0 toward the pose's +x side; NaN for fewer than 2 points.
    rms : float [m]
        RMS of the residuals ``kappa g - w``; NaN with ``kappa``.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    d = points - np.asarray(origin, dtype=float)
    sin_a, cos_a = math.sin(angle), math.cos(angle)
    u = d[:, 0] * sin_a + d[:, 1] * cos_a
    w = d[:, 0] * cos_a - d[:, 1] * sin_a
    g = 0.5 * (u * u + w * w)
    denominator = float(g @ g)
    if points.shape[0] < 2 or not denominator > 0.0:
        return math.nan, math.nan
    kappa = float(w @ g) / denominator
    residual = kappa * g - w
    return kappa, float(math.sqrt(residual @ residual / residual.size))


def fit_circle_hyper(points: ArrayLike) -> tuple[float, float]:
    """Signed curvature of a free algebraic circle fit (Hyper fit), continuous through zero.

    Fits ``A (x^2 + y^2) + B x + C y + D = 0`` with the Hyper constraint (Al-Sharadqah and
    Chernov 2009, unbiased to second order), and returns ``kappa = 2A / sqrt(B^2 + C^2 - 4AD)``
    with the coefficients' overall sign chosen so that ``kappa > 0`` means the points, in their
    order, turn toward the +x side of their direction of travel (clockwise in the model frame,
    DESIGN.md §2). A straight line is ``A = 0``: no special case.

    Parameters
    ----------
    points : array_like, shape (N, 2) [m]
        Ordered points, N >= 3.

    Returns
    -------
    kappa : float [1/m]
        Signed curvature; NaN for fewer than 3 points (or points that fix no circle).
    rms : float [m]
        RMS distance of the points to the circle, to first order; NaN with ``kappa``.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    if points.shape[0] < 3:
        return math.nan, math.nan
    centre = points.mean(axis=0)
    spread = float(np.sqrt(np.mean(np.sum((points - centre) ** 2, axis=1))))
    if not spread > 0.0:
        return math.nan, math.nan
    # Centred and scaled coordinates keep the 4x4 problem well conditioned.
    x = (points[:, 0] - centre[0]) / spread
    y = (points[:, 1] - centre[1]) / spread
    z = x * x + y * y
    design = np.stack([z, x, y, np.ones_like(z)], axis=1)
    _, singular, vt = np.linalg.svd(design, full_matrices=False)
    if singular[3] < 1e-12 * singular[0]:
        coefficients = vt[3]
    else:
        y_matrix = vt.T @ np.diag(singular) @ vt
        z_mean = float(z.mean())
        # Inverse of the Hyper constraint matrix [[8 zm, 0, 0, 2], [0, 1, 0, 0], [0, 0, 1, 0],
        # [2, 0, 0, 0]].
        b_inverse = np.array(
            [
                [0.0, 0.0, 0.0, 0.5],
                [0.0, 1.0, 0.0, 0.0],
                [0.0, 0.0, 1.0, 0.0],
                [0.5, 0.0, 0.0, -2.0 * z_mean],
            ]
        )
        values, vectors = np.linalg.eig(y_matrix @ b_inverse @ y_matrix)
        values = values.real
        positive = np.flatnonzero(values > 0.0)
        if positive.size == 0:
            return math.nan, math.nan
        star = vectors[:, positive[np.argmin(values[positive])]].real
        coefficients = np.linalg.solve(y_matrix, star)
    a, b, c, d = coefficients
    norm2 = b * b + c * c - 4.0 * a * d
    if not norm2 > 0.0:
        return math.nan, math.nan
    # Sign: the gradient of F at the middle point must point away from the +x side of travel,
    # so that the centre (A > 0) lies on that side.
    travel = np.array([x[-1] - x[0], y[-1] - y[0]])
    side = np.array([travel[1], -travel[0]])
    middle = points.shape[0] // 2
    gradient = np.array([2.0 * a * x[middle] + b, 2.0 * a * y[middle] + c])
    if gradient @ side > 0.0:
        a, b, c, d = -a, -b, -c, -d
    scale = math.sqrt(norm2)
    kappa = 2.0 * a / scale / spread
    distance = (a * z + b * x + c * y + d) / scale * spread
    return float(kappa), float(math.sqrt(np.mean(distance * distance)))


def _fit_joint(
    first: NDArray[np.float64],
    second: NDArray[np.float64],
    q: NDArray[np.float64],
    length1: float,
    iterations: int = 2,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Refine ``(q1, q2)`` on both segments' points at once (Gauss-Newton).

    The sequential fit hands segment 2 the end pose of segment 1 as exact; an error of ``q1``
    then tilts segment 2's frame and comes back amplified in ``q2`` (about ``-1.5 dq1`` for the
    default lengths). Fitting both together lets segment 2's points, which are the most
    sensitive to ``q1``, share in its estimate. Residuals are those of
    :func:`fit_arc_with_pose`; ``d r2 / d q1`` is a central difference (step
    ``1e-4 / length1``); a singular step ends the refinement. Computed in the extension
    (``cilia._cilia.vision_refine_two_arcs``, ``rust/vision_kernels.rs``;
    ``tests/python/test_vision_kernels.py`` keeps the NumPy version as the reference).
    """
    q_new, rms = _cilia.vision_refine_two_arcs(
        np.ascontiguousarray(first, dtype=np.float64).reshape(-1, 2),
        np.ascontiguousarray(second, dtype=np.float64).reshape(-1, 2),
        (float(q[0]), float(q[1])),
        float(length1),
        int(iterations),
    )
    return np.array(q_new), np.array(rms)


def _arc_end(origin: NDArray[np.float64], angle: float, kappa: float, length: float):
    """End point and end angle of an arc (DESIGN.md §3 kernels, exact through kappa = 0)."""
    t = kappa * length
    lateral = length * float(pcc.versine_over_t(t))
    along = length * float(pcc.sin_over_t(t))
    sin_a, cos_a = math.sin(angle), math.cos(angle)
    end = origin + np.array([lateral * cos_a + along * sin_a, -lateral * sin_a + along * cos_a])
    return end, angle + t


def fit_segments(
    xy: ArrayLike,
    s: ArrayLike,
    lengths: tuple[float, float],
    settings: ExtractionSettings | None = None,
    *,
    tip_margin: float,
) -> tuple[NDArray[np.float64], NDArray[np.float64], tuple[int, int]]:
    """Each segment's curvature from points of a centreline: the definition of ``q`` that every
    measurement in cilia shares (video frames, the Cosserat-rod plant's camera).

    Segment 1 is the centreline with ``base_margin <= s <= L1 - junction_gap``, segment 2 the
    part with ``L1 + junction_gap <= s <= L1 + L2 - tip_margin``; each is fitted by
    ``settings.method`` (``"pose"``: :func:`fit_arc_with_pose` from the base, then from the
    fitted end pose of segment 1, optionally refined jointly; ``"hyper"``: free circles).

    Parameters
    ----------
    xy : array_like, shape (N, 2) [m]
        Centreline points in the model frame: base at the origin, base tangent +y.
    s : array_like, shape (N,) [m]
        Their arclengths from the base.
    lengths : (float, float) [m]
        Segment lengths ``(L1, L2)``.
    settings : ExtractionSettings, optional
        Margins and the fit method; defaults when omitted.
    tip_margin : float [m]
        Centreline within this arclength of the tip is not used.

    Returns
    -------
    q : ndarray, shape (2,) [1/m]
        Curvatures ``(q1, q2)``; both NaN when a segment has fewer than
        ``settings.min_points`` points.
    rms : ndarray, shape (2,) [m]
        RMS residuals of the two fits; NaN as ``q``.
    counts : (int, int)
        Points used per segment.
    """
    settings = settings or ExtractionSettings()
    xy = np.asarray(xy, dtype=float).reshape(-1, 2)
    s = np.asarray(s, dtype=float).ravel()
    length1, length2 = lengths
    gap = settings.junction_gap
    first = (s >= settings.base_margin) & (s <= length1 - gap)
    second = (s >= length1 + gap) & (s <= length1 + length2 - tip_margin)
    counts = (int(first.sum()), int(second.sum()))
    q = np.full(2, math.nan)
    rms = np.full(2, math.nan)
    if min(counts) < settings.min_points:
        return q, rms, counts
    if settings.method == "pose":
        # fit_arc_with_pose from the base, then from segment 1's fitted end pose (_arc_end),
        # then (joint) _fit_joint: in one call to the extension (rust/vision_kernels.rs).
        fitted, residuals = _cilia.vision_fit_two_arcs(
            xy[first], xy[second], float(length1), bool(settings.joint)
        )
        q, rms = np.array(fitted), np.array(residuals)
    else:
        q[0], rms[0] = fit_circle_hyper(xy[first])
        q[1], rms[1] = fit_circle_hyper(xy[second])
    return q, rms, counts
