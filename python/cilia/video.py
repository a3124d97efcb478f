"""From video to curvatures: the vision pipeline of the paper's Sec. II-B (DESIGN.md §8).

Per frame: grayscale -> threshold (Otsu by default) -> largest contour -> the cilium's
centerline between both edges -> split into the two segments at the calibrated arclength ``L1``
-> one arc fit per segment -> signed curvatures ``(q1, q2)`` in 1/m, in the conventions of
DESIGN.md §2 (base tangent +y, ``q > 0`` bends toward the model's +x).

Where this differs from the paper and why:

* The paper fits the *upper profile* (one edge). An edge of a segment of curvature ``q`` and
  radius ``r`` has curvature ``q / (1 -+ q r)``, not ``q`` (DESIGN.md §8); PCC describes the
  centerline, so the centerline is used. It is the midpoint of paired points of the two edges;
  paired points also give the centerline arclength exactly, ``s = (s_A + s_B) / 2``, because the
  edges' arclengths are ``s -+ r phi(s)``.
* The paper fits a circle by least squares and reads its radius. ``1/R`` has no sign and blows
  up on the straight frames that every cycle passes through (the "well known numerical
  instability" of Sec. II-B). Here each segment is fitted with its base pose known (segment 1:
  the calibrated base; segment 2: the fitted end pose of segment 1), leaving the curvature as
  the only unknown. With the pose known the circle through the segment's base is
  ``kappa (u^2 + w^2) / 2 - w = 0`` in the segment's frame (``u`` along the base tangent, ``w``
  toward +x), linear in ``kappa``: a closed-form least-squares fit, continuous through zero and
  about five times less spread than a free circle (DESIGN.md §8). A free algebraic circle fit
  (Hyper, Al-Sharadqah & Chernov 2009) with the sign of ``kappa = 2A / sqrt(B^2 + C^2 - 4AD)``
  taken from the direction of travel is available as ``method="hyper"``.

Failures never raise mid-run: a frame where the cilium is not found or the fit is poor gets
NaN curvatures and :class:`FrameFlag` flags, and the run's :class:`ExtractionSummary` counts them.
Rows are streamed to a temporary CSV that is moved into place at the end; an interrupted run
leaves what it measured in ``<output>.partial.csv``.
"""

from __future__ import annotations

import csv
import enum
import math
import os
import time as _time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.ndimage import gaussian_filter1d
from scipy.spatial import cKDTree

from cilia import pcc
from cilia._io import read_csv_rows

__all__ = [
    "CSV_COLUMNS",
    "Calibration",
    "ExtractionResult",
    "ExtractionSettings",
    "ExtractionSummary",
    "FrameFlag",
    "FrameMeasurement",
    "estimate_calibration",
    "extract",
    "extract_frames",
    "fit_arc_with_pose",
    "fit_circle_hyper",
    "fit_segments",
    "measure_frame",
    "read_curvatures",
]

CSV_COLUMNS = (
    "frame",
    "time_s",
    "q1_per_m",
    "q2_per_m",
    "rms1_m",
    "rms2_m",
    "points1",
    "points2",
    "length_ratio",
    "flags",
)


class FrameFlag(enum.IntFlag):
    """Why a frame's curvatures are missing or suspect (combinable)."""

    OK = 0
    #: The frame is (nearly) uniform: no dark object on a bright background (all black/white).
    LOW_CONTRAST = enum.auto()
    #: No foreground region at all.
    NO_CONTOUR = enum.auto()
    #: The largest region does not stand on the calibrated base (cilium missing or off base).
    OFF_BASE = enum.auto()
    #: The cilium's outline touches the image or ROI border (clipped).
    BORDER = enum.auto()
    #: No tip found on the outline (no half turn where the two edges meet).
    NO_TIP = enum.auto()
    #: The measured centerline length disagrees with ``L1 + L2`` beyond the tolerance.
    LENGTH = enum.auto()
    #: Too few centerline points on segment 1 or 2.
    FEW_POINTS = enum.auto()
    #: The RMS distance of the centerline to the fitted arcs exceeds the tolerance.
    POOR_FIT = enum.auto()
    #: The frame could not be decoded (a corrupt or truncated file); no row follows it.
    DECODE_ERROR = enum.auto()
    #: The measurement raised (an unforeseen frame or a bug); the message is in the summary.
    ERROR = enum.auto()

    def names(self) -> str:
        """``|``-joined flag names, ``""`` for OK."""
        return "|".join(flag.name for flag in FrameFlag if flag and flag in self and flag.name)

    @classmethod
    def parse(cls, text: str) -> FrameFlag:
        """Inverse of :meth:`names`."""
        value = cls.OK
        for name in filter(None, text.split("|")):
            value |= cls[name]
        return value


# Flags after which the frame's curvatures are NaN.
_FATAL = (
    FrameFlag.LOW_CONTRAST
    | FrameFlag.NO_CONTOUR
    | FrameFlag.OFF_BASE
    | FrameFlag.BORDER
    | FrameFlag.NO_TIP
    | FrameFlag.LENGTH
    | FrameFlag.DECODE_ERROR
    | FrameFlag.ERROR
)


@dataclass(frozen=True)
class Calibration:
    """Pixel scale, base pose and cilium geometry: what maps the image to the model frame.

    The model frame is DESIGN.md §2's: origin at the centre of the base, +y along the base
    tangent, +x the side toward which ``q > 0`` bends. Image coordinates are ``(u, v)`` in
    pixels with ``v`` pointing down (OpenCV's).

    Parameters
    ----------
    scale : float
        Pixels per metre, > 0.
    base : tuple of float
        Image position ``(u, v)`` of the centre of the cilium's base (px).
    direction : float
        Image angle of the base tangent (model +y), degrees counter-clockwise from +u as seen on
        screen (so 90 is straight up even though ``v`` points down).
    lengths : tuple of float
        ``(L1, L2)`` (m), base segment first.
    diameter : float
        Cilium diameter (m), > 0.
    mirror : bool
        ``False``: model +x is 90 degrees clockwise on screen from the base tangent (right of an
        upright cilium). ``True`` when the camera sees the cilium from the other side.
    tip : {"round", "flat"}
        Tip shape; a round tip extends ``diameter / 2`` beyond ``L1 + L2``.
    roi : tuple of int or None
        ``(x, y, width, height)`` of the image region to analyse (px); ``None`` for all.
    holder_halfwidth : float or None
        Half-width (m) of the zone behind the base line that belongs to the holder and is cut
        away; ``None``: one diameter (a holder up to twice as wide as the cilium).
    """

    scale: float
    base: tuple[float, float]
    direction: float = 90.0
    lengths: tuple[float, float] = (3e-3, 5e-3)
    diameter: float = 1e-3
    mirror: bool = False
    tip: str = "round"
    roi: tuple[int, int, int, int] | None = None
    holder_halfwidth: float | None = None

    def __post_init__(self) -> None:
        if not (
            isinstance(self.scale, (int, float)) and math.isfinite(self.scale) and self.scale > 0
        ):
            raise ValueError(f"scale must be finite and > 0 (px/m), got {self.scale!r}")
        if len(self.base) != 2 or not all(math.isfinite(float(v)) for v in self.base):
            raise ValueError(f"base must be two finite pixel coordinates (u, v), got {self.base!r}")
        if not math.isfinite(self.direction):
            raise ValueError(f"direction must be a finite angle (deg), got {self.direction!r}")
        pcc.check_lengths(self.lengths)
        if not (math.isfinite(self.diameter) and self.diameter > 0.0):
            raise ValueError(f"diameter must be finite and > 0 (m), got {self.diameter!r}")
        if self.tip not in ("round", "flat"):
            raise ValueError(f"tip must be 'round' or 'flat', got {self.tip!r}")
        if self.roi is not None:
            if len(self.roi) != 4 or any(int(v) != v for v in self.roi):
                raise ValueError(
                    f"roi must be four integers (x, y, width, height), got {self.roi!r}"
                )
            if self.roi[0] < 0 or self.roi[1] < 0 or self.roi[2] < 8 or self.roi[3] < 8:
                raise ValueError(
                    f"roi must have x, y >= 0 and width, height >= 8, got {self.roi!r}"
                )
        if self.holder_halfwidth is not None and not (self.holder_halfwidth >= 0.0):
            raise ValueError(
                f"holder_halfwidth must be None or >= 0 (m), got {self.holder_halfwidth!r}"
            )

    @property
    def tangent(self) -> NDArray[np.float64]:
        """Unit vector of the model's +y in image coordinates ``(u, v)``."""
        angle = math.radians(self.direction)
        return np.array([math.cos(angle), -math.sin(angle)])

    @property
    def lateral(self) -> NDArray[np.float64]:
        """Unit vector of the model's +x in image coordinates ``(u, v)``."""
        angle = math.radians(self.direction)
        side = -1.0 if self.mirror else 1.0
        # 90 degrees clockwise on screen from the tangent; v down flips the sign of the v part.
        return side * np.array([math.sin(angle), math.cos(angle)])

    @property
    def total_length(self) -> float:
        """``L1 + L2`` (m)."""
        return float(self.lengths[0] + self.lengths[1])

    def to_image(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Model points ``(x, y)`` (m) to image points ``(u, v)`` (px)."""
        xy = np.asarray(xy, dtype=float)
        return np.asarray(self.base) + self.scale * (
            xy[..., 0:1] * self.lateral + xy[..., 1:2] * self.tangent
        )

    def to_model(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Image points ``(u, v)`` (px) to model points ``(x, y)`` (m)."""
        d = np.asarray(uv, dtype=float) - np.asarray(self.base)
        return np.stack([d @ self.lateral, d @ self.tangent], axis=-1) / self.scale


@dataclass(frozen=True)
class ExtractionSettings:
    """Tuning of the per-frame measurement; the defaults suit 20-60 px wide cilia.

    Parameters
    ----------
    threshold : int or None
        Fixed grey-level threshold in [0, 255] (pixels at or below it are the cilium); ``None``
        for Otsu's per frame.
    presmooth : float
        Gaussian blur (px) of the cilium's neighbourhood where sub-pixel edges are found, >= 0;
        0 disables.
    contour_smoothing : float
        Gaussian smoothing of the outline along its length (px), >= 0.
    min_contrast : float
        Least grey-level difference between background and cilium across the outline (3 px
        outside minus 3 px inside, medians), >= 0.
    method : {"pose", "hyper"}
        ``"pose"``: curvature alone, base pose known (default); ``"hyper"``: free circle fit.
    junction_gap : float
        Centerline within this arclength (m) of the segment junction is used by neither fit
        (the split is uncertain by a few pixels), >= 0.
    base_margin : float
        Centerline within this arclength (m) of the base is not used (the outline bends into
        the holder there), >= 0.
    tip_margin : float or None
        Centerline within this arclength (m) of the tip is not used (paired edges end at the
        tip); ``None``: half a diameter.
    max_residual : float or None
        Largest RMS distance (m) of a segment's centerline to its arc; ``None``: 5 % of the
        diameter.
    length_tolerance : float
        Largest relative mismatch of the measured and calibrated centerline length, in (0, 1).
    min_points : int
        Least centerline points per segment, >= 3.
    joint : bool
        With ``method="pose"``: refine both curvatures together after the sequential fit
        (Gauss-Newton on the same residuals). On rendered PCC cilia the two agree to 0.1 1/m;
        the joint fit spreads local errors of a real, not quite PCC, cilium over both segments
        instead of handing them from segment 1 to segment 2.
    """

    threshold: int | None = None
    presmooth: float = 1.0
    contour_smoothing: float = 1.5
    min_contrast: float = 25.0
    method: str = "pose"
    junction_gap: float = 0.1e-3
    base_margin: float = 0.1e-3
    tip_margin: float | None = None
    max_residual: float | None = None
    length_tolerance: float = 0.1
    min_points: int = 8
    joint: bool = False

    def __post_init__(self) -> None:
        if self.threshold is not None and (
            int(self.threshold) != self.threshold or not 0 <= self.threshold <= 255
        ):
            raise ValueError(
                f"threshold must be None or an integer in [0, 255], got {self.threshold!r}"
            )
        for name in (
            "presmooth",
            "contour_smoothing",
            "min_contrast",
            "junction_gap",
            "base_margin",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if self.method not in ("pose", "hyper"):
            raise ValueError(f"method must be 'pose' or 'hyper', got {self.method!r}")
        for name in ("tip_margin", "max_residual"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be None or finite and >= 0 (m), got {value!r}")
        if not (0.0 < self.length_tolerance < 1.0):
            raise ValueError(f"length_tolerance must be in (0, 1), got {self.length_tolerance!r}")
        if int(self.min_points) != self.min_points or self.min_points < 3:
            raise ValueError(f"min_points must be an integer >= 3, got {self.min_points!r}")


@dataclass(frozen=True)
class FrameMeasurement:
    """The result of one frame.

    Attributes
    ----------
    q : ndarray, shape (2,)
        Curvatures ``(q1, q2)`` (1/m); NaN when not measured.
    rms : ndarray, shape (2,)
        RMS distance of each segment's centerline points to its fitted arc (m).
    points : tuple of int
        Centerline points used per segment.
    length_ratio : float
        Measured over calibrated centerline length (NaN when not measured).
    flags : FrameFlag
        Why the frame failed or is suspect; ``FrameFlag.OK`` otherwise.
    threshold : float
        The grey level used.
    centerline : ndarray or None
        Centerline points ``(u, v)`` (px), base to tip, when geometry was kept.
    arclength : ndarray or None
        Their arclengths (m).
    outline : ndarray or None
        The cilium's outline used (px), when geometry was kept.
    """

    q: NDArray[np.float64]
    rms: NDArray[np.float64]
    points: tuple[int, int]
    length_ratio: float
    flags: FrameFlag
    threshold: float = math.nan
    centerline: NDArray[np.float64] | None = None
    arclength: NDArray[np.float64] | None = None
    outline: NDArray[np.float64] | None = None

    @property
    def ok(self) -> bool:
        """Whether both curvatures were measured."""
        return bool(np.all(np.isfinite(self.q)))


def _failed(flags: FrameFlag, threshold: float = math.nan) -> FrameMeasurement:
    nan2 = np.full(2, math.nan)
    return FrameMeasurement(nan2, nan2.copy(), (0, 0), math.nan, flags, threshold)


# ----------------------------------------------------------------------------------------------
# Arc fits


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
    points : array_like, shape (N, 2)
        Points on the segment's centerline, model frame (m).
    origin : array_like, shape (2,)
        The segment's base point (m).
    angle : float
        The segment's base tangent angle from +y toward +x (rad).

    Returns
    -------
    kappa : float
        Signed curvature (1/m), > 0 toward the pose's +x side; NaN for fewer than 2 points.
    rms : float
        RMS of the residuals ``kappa g - w`` (m).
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
    points : array_like, shape (N, 2)
        Ordered points (m), N >= 3.

    Returns
    -------
    kappa : float
        Signed curvature (1/m); NaN for fewer than 3 points.
    rms : float
        RMS distance of the points to the circle (m), to first order.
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
    iterations: int = 3,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Refine ``(q1, q2)`` on both segments' points at once (Gauss-Newton).

    The sequential fit hands segment 2 the end pose of segment 1 as exact; an error of ``q1``
    then tilts segment 2's frame and comes back amplified in ``q2`` (about ``-1.5 dq1`` for the
    default lengths). Fitting both together lets segment 2's points, which are the most
    sensitive to ``q1``, share in its estimate. Residuals are those of
    :func:`fit_arc_with_pose`; ``d r2 / d q1`` is a central difference.
    """

    def second_residual(q1: float, q2: float) -> NDArray[np.float64]:
        end, angle = _arc_end(np.zeros(2), 0.0, q1, length1)
        d = second - end
        sin_a, cos_a = math.sin(angle), math.cos(angle)
        u = d[:, 0] * sin_a + d[:, 1] * cos_a
        w = d[:, 0] * cos_a - d[:, 1] * sin_a
        return q2 * 0.5 * (u * u + w * w) - w, 0.5 * (u * u + w * w)

    g1 = 0.5 * (first[:, 0] ** 2 + first[:, 1] ** 2)
    q = q.astype(float).copy()
    for _ in range(iterations):
        r1 = q[0] * g1 - first[:, 0]
        r2, g2 = second_residual(q[0], q[1])
        h = 1e-4 / length1
        dr2 = (second_residual(q[0] + h, q[1])[0] - second_residual(q[0] - h, q[1])[0]) / (2 * h)
        jtj = np.array([[g1 @ g1 + dr2 @ dr2, dr2 @ g2], [dr2 @ g2, g2 @ g2]])
        jtr = np.array([g1 @ r1 + dr2 @ r2, g2 @ r2])
        try:
            q -= np.linalg.solve(jtj, jtr)
        except np.linalg.LinAlgError:
            break
    r1 = q[0] * g1 - first[:, 0]
    r2, _ = second_residual(q[0], q[1])
    return q, np.array([math.sqrt(r1 @ r1 / r1.size), math.sqrt(r2 @ r2 / r2.size)])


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
    xy : array_like, shape (N, 2)
        Centreline points in the model frame (m): base at the origin, base tangent +y.
    s : array_like, shape (N,)
        Their arclengths from the base (m).
    lengths : (float, float)
        Segment lengths (m).
    settings : ExtractionSettings, optional
        Margins and the fit method; defaults when omitted.
    tip_margin : float
        Centreline within this arclength of the tip is not used (m).

    Returns
    -------
    q, rms : ndarray, shape (2,)
        Curvatures (1/m) and RMS residuals (m); NaN where a segment has fewer than
        ``settings.min_points`` points.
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
        q[0], rms[0] = fit_arc_with_pose(xy[first], (0.0, 0.0), 0.0)
        end, angle = _arc_end(np.zeros(2), 0.0, q[0], length1)
        q[1], rms[1] = fit_arc_with_pose(xy[second], end, angle)
        if settings.joint and np.all(np.isfinite(q)):
            q, rms = _fit_joint(xy[first], xy[second], q, length1)
    else:
        q[0], rms[0] = fit_circle_hyper(xy[first])
        q[1], rms[1] = fit_circle_hyper(xy[second])
    return q, rms, counts


# ----------------------------------------------------------------------------------------------
# Per-frame measurement


def _gray(frame: NDArray) -> NDArray[np.uint8]:
    if frame.ndim == 3:
        frame = cv2.cvtColor(
            frame, cv2.COLOR_BGR2GRAY if frame.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        )
    if frame.dtype != np.uint8:
        frame = np.clip(frame, 0, 255).astype(np.uint8)
    return frame


def _segment(
    gray: NDArray[np.uint8], settings: ExtractionSettings
) -> tuple[NDArray[np.uint8] | None, float]:
    """Mask of dark pixels and the threshold; no mask if the frame is uniform.

    The threshold works on the raw frame: its pixel outline is only a starting point that
    :func:`_refine_outline` moves to the sub-pixel edge on a smoothed copy of the cilium's
    neighbourhood (smoothing the whole frame would cost more than the rest of the frame).
    """
    if settings.threshold is None:
        level, mask = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY_INV | cv2.THRESH_OTSU)
    else:
        level, mask = cv2.threshold(gray, settings.threshold, 255, cv2.THRESH_BINARY_INV)
    count = cv2.countNonZero(mask)
    # A uniform frame (all black, all white) leaves one class empty.
    if count == 0 or count == mask.size:
        return None, float(level)
    return mask, float(level)


def _smoothed_crop(
    gray: NDArray[np.uint8], raw: NDArray[np.float64], settings: ExtractionSettings
) -> tuple[NDArray[np.uint8], NDArray[np.float64]]:
    """The frame around an outline, Gaussian-smoothed, and the crop's (u, v) offset."""
    margin = 8 + math.ceil(3 * settings.presmooth)
    height, width = gray.shape
    low = np.maximum(np.floor(raw.min(axis=0)).astype(int) - margin, 0)
    high = np.minimum(np.ceil(raw.max(axis=0)).astype(int) + margin + 1, [width, height])
    crop = gray[low[1] : high[1], low[0] : high[0]]
    if settings.presmooth > 0.0:
        # A kernel of +-2 sigma (OpenCV's default for 8-bit images is +-3 sigma, twice the cost
        # for weights below 14 % of the peak).
        size = 2 * math.ceil(2.0 * settings.presmooth) + 1
        crop = cv2.GaussianBlur(crop, (size, size), settings.presmooth)
    return crop, low.astype(float)


# Offsets (px) along the outward normal where the grey image is sampled to place an edge point
# at sub-pixel precision.
_EDGE_OFFSETS = np.arange(-3.0, 3.01, 0.5, dtype=np.float32)


def _refine_outline(
    raw: NDArray[np.float64], gray: NDArray[np.uint8], level: float, settings: ExtractionSettings
) -> tuple[NDArray[np.float64], float]:
    """Move each outline pixel to where the grey level crosses the threshold (sub-pixel).

    A binary outline is quantised to whole pixels: on a nearly straight edge it is a staircase
    with long treads, a lateral error of up to half a pixel that repeats from frame to frame,
    which the arc fits (DESIGN.md §8) read as curvature: a bias on the straight frames. The
    grey level along the edge normal crosses the threshold between pixels; linear
    interpolation finds where.

    Returns the refined outline and the edge contrast: the median grey level 3 px outside the
    outline minus 3 px inside.
    """
    smooth = max(settings.contour_smoothing, 0.0)
    outline = gaussian_filter1d(raw, smooth, axis=0, mode="wrap") if smooth > 0 else raw.copy()
    # Normals from a more strongly smoothed outline: their noise times the offset is position
    # noise.
    tangent = np.gradient(gaussian_filter1d(raw, max(3.0, smooth), axis=0, mode="wrap"), axis=0)
    tangent /= np.maximum(np.hypot(tangent[:, 0], tangent[:, 1]), 1e-12)[:, None]
    # OpenCV's shoelace area is positive for a counter-clockwise traversal in (u, v) treated as
    # (x, y); the outward normal is then the tangent turned clockwise.
    area = 0.5 * float(
        np.sum(raw[:, 0] * np.roll(raw[:, 1], -1) - np.roll(raw[:, 0], -1) * raw[:, 1])
    )
    normal = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1) * (1.0 if area > 0 else -1.0)
    map_u = (outline[:, 0:1] + normal[:, 0:1] * _EDGE_OFFSETS).astype(np.float32)
    map_v = (outline[:, 1:2] + normal[:, 1:2] * _EDGE_OFFSETS).astype(np.float32)
    samples = cv2.remap(
        gray, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    ).astype(np.float32)
    # Dark inside, bright outside: the crossing nearest the pixel outline wins.
    threshold = np.float32(level + 0.5)
    crossing = (samples[:, :-1] <= threshold) & (samples[:, 1:] > threshold)
    centre = (len(_EDGE_OFFSETS) - 2) / 2.0
    rank = np.where(crossing, np.abs(np.arange(len(_EDGE_OFFSETS) - 1) - centre), np.inf)
    k = np.argmin(rank, axis=1)
    found = np.isfinite(rank[np.arange(k.size), k])
    before = samples[np.arange(k.size), k]
    after = samples[np.arange(k.size), k + 1]
    fraction = (threshold - before) / np.maximum(after - before, 1e-6)
    shift = _EDGE_OFFSETS[k] + fraction * (_EDGE_OFFSETS[1] - _EDGE_OFFSETS[0])
    shift = np.where(found, shift, 0.0)
    contrast = float(np.median(samples[:, -1]) - np.median(samples[:, 0]))
    return outline + normal * shift[:, None], contrast


def _chain(outline: NDArray[np.float64], keep: NDArray[np.bool_]) -> NDArray[np.float64] | None:
    """The longest circular run of kept outline points, in outline order."""
    if keep.all():
        return outline
    if not keep.any():
        return None
    # Rotate so that the outline starts at a removed point; runs are then not wrapped.
    start = int(np.flatnonzero(~keep)[0])
    keep = np.roll(keep, -start)
    rolled = np.roll(outline, -start, axis=0)
    edges = np.diff(np.concatenate([[0], keep.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    longest = int(np.argmax(stops - starts))
    return rolled[starts[longest] : stops[longest]]


def _cumulative_length(points: NDArray[np.float64]) -> NDArray[np.float64]:
    steps = np.hypot(*np.diff(points, axis=0).T)
    return np.concatenate([[0.0], np.cumsum(steps)])


def _pair(
    edge: NDArray[np.float64],
    edge_length: NDArray[np.float64],
    other: NDArray[np.float64],
    other_length: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Pair every point of ``edge`` with its nearest point on the polyline ``other``.

    Returns midpoints, centerline arclengths ``(s_edge + s_other) / 2`` and pair distances.
    """
    # An unbalanced tree builds faster and answers as fast for a few hundred ordered points.
    _, nearest = cKDTree(other, balanced_tree=False).query(edge)
    last = other.shape[0] - 1
    # The nearest point lies on one of the two polyline segments at the nearest vertex.
    start = other[np.stack([np.maximum(nearest - 1, 0), nearest], axis=1)]
    stop_index = np.stack([nearest, np.minimum(nearest + 1, last)], axis=1)
    stop = other[stop_index]
    step = stop - start
    step2 = np.einsum("nkd,nkd->nk", step, step)
    offset = edge[:, None, :] - start
    t = np.clip(np.einsum("nkd,nkd->nk", offset, step) / np.where(step2 > 0, step2, 1.0), 0, 1)
    gap = offset - t[..., None] * step
    distance2 = np.einsum("nkd,nkd->nk", gap, gap)
    k = np.argmin(distance2, axis=1)
    rows = np.arange(edge.shape[0])
    point = start[rows, k] + t[rows, k, None] * step[rows, k]
    start_length = other_length[np.where(k == 0, np.maximum(nearest - 1, 0), nearest)]
    stop_length = other_length[stop_index[rows, k]]
    length = start_length + t[rows, k] * (stop_length - start_length)
    return 0.5 * (edge + point), 0.5 * (edge_length + length), np.sqrt(distance2[rows, k])


def measure_frame(
    frame: NDArray,
    calibration: Calibration,
    settings: ExtractionSettings | None = None,
    *,
    keep_geometry: bool = False,
) -> FrameMeasurement:
    """Measure ``(q1, q2)`` in one frame; never raises for what the frame shows.

    Parameters
    ----------
    frame : ndarray
        Grey (H, W) or BGR (H, W, 3) image.
    calibration : Calibration
        Scale, base pose, lengths, diameter, optional ROI.
    settings : ExtractionSettings, optional
        Tuning; defaults when omitted.
    keep_geometry : bool
        Keep the outline and centerline (for overlays).

    Returns
    -------
    FrameMeasurement
    """
    settings = settings or ExtractionSettings()
    frame = np.asarray(frame)
    if frame.ndim not in (2, 3) or frame.shape[0] < 8 or frame.shape[1] < 8:
        return _failed(FrameFlag.NO_CONTOUR)
    gray = _gray(frame)
    offset = np.zeros(2)
    if calibration.roi is not None:
        x, y, w, h = calibration.roi
        gray = gray[y : y + h, x : x + w]
        offset = np.array([x, y], dtype=float)
        if gray.shape[0] < 8 or gray.shape[1] < 8:
            return _failed(FrameFlag.NO_CONTOUR)
    mask, level = _segment(gray, settings)
    if mask is None:
        return _failed(FrameFlag.LOW_CONTRAST, level)
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return _failed(FrameFlag.NO_CONTOUR, level)
    largest = max(contours, key=cv2.contourArea)
    if largest.shape[0] < 16:
        return _failed(FrameFlag.NO_CONTOUR, level)
    raw = largest[:, 0, :].astype(float)
    height, width = gray.shape
    touches = (
        (raw[:, 0] <= 0) | (raw[:, 1] <= 0) | (raw[:, 0] >= width - 1) | (raw[:, 1] >= height - 1)
    )
    crop, crop_offset = _smoothed_crop(gray, raw, settings)
    outline, contrast = _refine_outline(raw - crop_offset, crop, level, settings)
    if contrast < settings.min_contrast:
        return _failed(FrameFlag.LOW_CONTRAST, level)
    outline += crop_offset + offset

    scale = calibration.scale
    radius_px = 0.5 * calibration.diameter * scale
    model = calibration.to_model(outline)
    holder = (
        calibration.holder_halfwidth
        if calibration.holder_halfwidth is not None
        else calibration.diameter
    )
    # Cut the holder away: the outline behind the base line (plus a margin where the outline
    # turns into the holder) and within the holder zone's half-width.
    margin = settings.base_margin + 3.0 * settings.contour_smoothing / scale
    behind = (model[:, 1] < margin) & (np.abs(model[:, 0]) <= holder + margin)
    chain_index = _chain(np.arange(outline.shape[0], dtype=float)[:, None], ~behind)
    if chain_index is None:
        return _failed(FrameFlag.OFF_BASE, level)
    index = chain_index[:, 0].astype(int)
    chain = outline[index]
    if chain.shape[0] < 16:
        return _failed(FrameFlag.OFF_BASE, level)
    # Both ends of the chain must sit at the base, one on each side of it.
    ends = model[index[[0, -1]]]
    near = np.abs(ends[:, 1]) < margin + 4.0 / scale + 0.25 * calibration.diameter
    sides = np.abs(np.abs(ends[:, 0]) - 0.5 * calibration.diameter) < 0.35 * calibration.diameter
    if not (near.all() and sides.all() and ends[0, 0] * ends[1, 0] < 0):
        return _failed(FrameFlag.OFF_BASE, level)
    if touches[index].any():
        return _failed(FrameFlag.BORDER, level)

    # The tip: where the outline turns by half a turn within one tip cap's length (pi r for a
    # round tip; a flat one turns by pi over 2 r). Over the same length an edge turns by
    # pi q r / (1 - q r), less than the cap while q r < 0.5, i.e. while the bending radius is
    # more than the cilium's diameter (the default cilium reaches q r = 0.32 at 110 degrees on
    # its base segment). A peak below 0.6 pi means no tip.
    chain_length = _cumulative_length(chain)
    total = float(chain_length[-1])
    step = np.gradient(chain, axis=0)
    heading = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
    orientation = math.copysign(1.0, heading[-1] - heading[0])
    window = math.pi * radius_px
    grid = np.arange(window / 2.0, total - window / 2.0, 1.0)
    if grid.size < 3:
        return _failed(FrameFlag.NO_TIP, level)
    turning = orientation * (
        np.interp(grid + window / 2.0, chain_length, heading)
        - np.interp(grid - window / 2.0, chain_length, heading)
    )
    peak = float(turning.max())
    if peak < 0.6 * math.pi:
        return _failed(FrameFlag.NO_TIP, level)
    # Centre of the top of the peak (a flat tip gives a plateau): the run of near-peak values
    # around the maximum.
    top = turning >= peak - 0.05 * math.pi
    best = int(np.argmax(turning))
    low = best - int(np.argmin(top[best::-1])) + 1 if not top[: best + 1].all() else 0
    high = best + int(np.argmin(top[best:])) - 1 if not top[best:].all() else top.size - 1
    tip_length = float(0.5 * (grid[low] + grid[high]))
    split = int(np.searchsorted(chain_length, tip_length))
    split = min(max(split, 2), chain.shape[0] - 3)

    # The two edges, both from the base; pair each with the other.
    edge_a, length_a = chain[: split + 1], chain_length[: split + 1]
    edge_b = chain[split:][::-1]
    length_b = total - chain_length[split:][::-1]
    # Every other point of each edge is paired with the other edge: as many centerline points
    # as one edge has, spread evenly over both (the outer edge is the longer).
    mid_ab, s_ab, width_ab = _pair(edge_a[::2], length_a[::2], edge_b, length_b)
    mid_ba, s_ba, width_ba = _pair(edge_b[::2], length_b[::2], edge_a, length_a)
    centre = np.concatenate([mid_ab, mid_ba])
    s_px = np.concatenate([s_ab, s_ba])
    widths = np.concatenate([width_ab, width_ba])
    order = np.argsort(s_px, kind="stable")
    centre, s_px, widths = centre[order], s_px[order], widths[order]

    # Outline length = 2 (L1 + L2) + cap; the measured half-width gives the cap.
    half_width = 0.5 * float(np.median(widths))
    cap = math.pi * half_width if calibration.tip == "round" else 2.0 * half_width
    measured = 0.5 * (total - cap)
    # The chain starts `margin` above the base line on both edges: add it back.
    measured_length = measured / scale + margin
    length_ratio = measured_length / calibration.total_length
    # Arclengths rescaled to the calibrated length: what remains of the outline's pixel-step
    # excess cancels, and the split lands at L1 of the cilium as measured.
    s = (s_px / scale + margin) / length_ratio
    flags = FrameFlag.OK
    if abs(length_ratio - 1.0) > settings.length_tolerance:
        flags |= FrameFlag.LENGTH

    tip_margin = 0.5 * calibration.diameter if settings.tip_margin is None else settings.tip_margin
    xy = calibration.to_model(centre)
    q, rms, counts = fit_segments(xy, s, calibration.lengths, settings, tip_margin=tip_margin)
    if counts[0] < settings.min_points or counts[1] < settings.min_points:
        flags |= FrameFlag.FEW_POINTS
    elif not flags & _FATAL:
        limit = (
            0.05 * calibration.diameter if settings.max_residual is None else settings.max_residual
        )
        if not np.all(np.isfinite(q)) or np.any(rms > limit):
            flags |= FrameFlag.POOR_FIT
    if flags & (_FATAL | FrameFlag.FEW_POINTS | FrameFlag.POOR_FIT):
        q[:] = math.nan
    return FrameMeasurement(
        q=q,
        rms=rms,
        points=counts,
        length_ratio=float(length_ratio),
        flags=flags,
        threshold=level,
        centerline=centre if keep_geometry else None,
        arclength=s if keep_geometry else None,
        outline=chain if keep_geometry else None,
    )


# ----------------------------------------------------------------------------------------------
# Calibration from a reference frame


def _edge_offset(
    gray: NDArray[np.uint8],
    point: NDArray[np.float64],
    axis: NDArray[np.float64],
    side: NDArray[np.float64],
    offsets: NDArray[np.float64],
    reach: float = 8.0,
) -> float:
    """Along-axis position (px from ``point``) of an edge crossing the axis, dark behind it.

    Samples the grey image on lines parallel to ``axis`` at lateral ``offsets`` and takes, on
    each, where the level rises through half-way between the dark plateau behind the edge and
    the bright one ahead of it. The half level, unlike a global threshold, puts a blurred
    one-sided edge where it is whatever the local lighting (a global threshold moves both
    edges of the cilium alike, which the centerline does not see, but moves a lone edge).
    Returns the median over the lines (0 if none crosses).
    """
    t = np.arange(-reach, reach + 1e-9, 0.25)
    starts = point + offsets[:, None] * side
    map_u = (starts[:, 0:1] + t * axis[0]).astype(np.float32)
    map_v = (starts[:, 1:2] + t * axis[1]).astype(np.float32)
    values = cv2.remap(gray, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    values = values.astype(np.float32)
    plateau = max(2, t.size // 8)
    found = []
    for row in values:
        threshold = 0.5 * (float(np.median(row[:plateau])) + float(np.median(row[-plateau:])))
        rising = np.flatnonzero((row[:-1] <= threshold) & (row[1:] > threshold))
        if rising.size:
            k = rising[np.argmin(np.abs(t[rising]))]
            fraction = (threshold - row[k]) / max(row[k + 1] - row[k], 1e-6)
            found.append(t[k] + fraction * (t[1] - t[0]))
    return float(np.median(found)) if found else 0.0


def estimate_calibration(
    frame: NDArray,
    *,
    lengths: Sequence[float] = (3e-3, 5e-3),
    diameter: float = 1e-3,
    tip: str = "round",
    scale: float | None = None,
    base: Sequence[float] | None = None,
    direction: float | None = None,
    mirror: bool = False,
    roi: tuple[int, int, int, int] | None = None,
    settings: ExtractionSettings | None = None,
    max_bending: float = 0.05,
) -> Calibration:
    """Calibrate scale and base pose from a frame in which the cilium is straight (at rest).

    The cilium's straight edges (sub-pixel, as in :func:`measure_frame`) give its axis: their
    principal direction and, since both edges cover the same stretch, their centroid on the
    midline. The base is where the silhouette's width along that axis drops from the holder's
    to the cilium's; the holder also tells which end is the base. The scale follows from the
    known length: the outline's far end is ``L1 + L2`` (plus half a diameter for a round tip)
    from the base (DESIGN.md §8, "pixels -> metres from a calibration").

    Parameters
    ----------
    frame : ndarray
        Grey or BGR image of the straight cilium.
    lengths : sequence of float
        ``(L1, L2)`` (m).
    diameter : float
        Cilium diameter (m).
    tip : {"round", "flat"}
        Tip shape.
    scale : float, optional
        Pixels per metre, if known (else from the length).
    base : sequence of float, optional
        Base position ``(u, v)`` (px), if known (else from the holder).
    direction : float, optional
        Base tangent's image angle (degrees, counter-clockwise from +u on screen), if known
        (else the edges' direction, pointing away from the base).
    mirror : bool
        See :class:`Calibration`; a straight frame cannot tell.
    roi : tuple of int, optional
        ``(x, y, width, height)`` to analyse.
    settings : ExtractionSettings, optional
        Threshold and smoothing.
    max_bending : float
        Largest bending angle (rad) of the reference frame's cilium, > 0.

    Returns
    -------
    Calibration

    Raises
    ------
    ValueError
        If no cilium is found, the base end cannot be told (no holder and no ``base`` or
        ``direction`` given), or the cilium is not straight.
    """
    length1, length2 = pcc.check_lengths(lengths)
    if not (math.isfinite(diameter) and diameter > 0.0):
        raise ValueError(f"diameter must be finite and > 0 (m), got {diameter!r}")
    if scale is not None and not (math.isfinite(scale) and scale > 0.0):
        raise ValueError(f"scale must be None or finite and > 0 (px/m), got {scale!r}")
    if not (max_bending > 0.0):
        raise ValueError(f"max_bending must be > 0 (rad), got {max_bending!r}")
    settings = settings or ExtractionSettings()
    gray = _gray(np.asarray(frame))
    offset = np.zeros(2)
    if roi is not None:
        x, y, w, h = roi
        gray = gray[y : y + h, x : x + w]
        offset = np.array([x, y], dtype=float)
    mask, level = _segment(gray, settings)
    if mask is None:
        raise ValueError("no cilium in the reference frame: it has no contrast")
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise ValueError("no cilium in the reference frame: nothing dark on the background")
    largest = max(contours, key=cv2.contourArea)
    raw = largest[:, 0, :].astype(float)
    smoothed, crop_offset = _smoothed_crop(gray, raw, settings)
    outline, contrast = _refine_outline(raw - crop_offset, smoothed, level, settings)
    if contrast < settings.min_contrast:
        raise ValueError("no cilium in the reference frame: it has no contrast")
    outline += crop_offset + offset
    filled = np.zeros_like(mask)
    cv2.drawContours(filled, [largest], -1, 255, thickness=-1)
    pixels = np.flip(np.argwhere(filled > 0), axis=1).astype(float) + offset

    # Axis: given, or the principal direction of the region's pixels (refined below).
    centre = pixels.mean(axis=0)
    if direction is not None:
        angle = math.radians(direction)
        axis = np.array([math.cos(angle), -math.sin(angle)])
    else:
        _, vectors = np.linalg.eigh(np.cov((pixels - centre).T))
        axis = vectors[:, -1]
    if base is not None:
        base_point = np.asarray(base, dtype=float)
        if base_point.shape != (2,) or not np.all(np.isfinite(base_point)):
            raise ValueError(f"base must be two finite pixel coordinates (u, v), got {base!r}")
        if direction is None and (centre - base_point) @ axis < 0:
            axis = -axis

    along = (pixels - centre) @ axis
    low = math.floor(along.min())
    profile = np.bincount((along - low).astype(int)).astype(float)
    # Pixel centres per 1-px strip alternate at oblique angles (26, 52, 26, ... at 45 degrees):
    # a 5-px moving average gives the width.
    profile = np.convolve(profile, np.ones(5) / 5.0, mode="same")
    positions = low + np.arange(profile.size) + 0.5
    body = profile[profile.size // 4 : 3 * profile.size // 4]
    width = float(np.median(body))
    holder_bins = profile > 1.3 * width
    holder_at_low = holder_bins[: profile.size // 4].any()
    holder_at_high = holder_bins[3 * profile.size // 4 :].any()
    if base is None:
        if holder_at_low == holder_at_high:
            if direction is None:
                raise ValueError(
                    "cannot tell the base end of the cilium (no holder wider than the cilium "
                    "at exactly one end): give base or direction"
                )
            holder_at_low, holder_at_high = True, False
        if holder_at_high and direction is None:
            axis, along = -axis, -along
            profile, positions = profile[::-1], -positions[::-1]
            holder_bins = holder_bins[::-1]
        # The holder's face: where the width crosses half-way between holder and cilium.
        if holder_bins[: profile.size // 4].any():
            last = int(np.flatnonzero(holder_bins[: profile.size // 2])[-1])
            holder_width = float(np.median(profile[: last + 1][holder_bins[: last + 1]]))
            half = 0.5 * (holder_width + width)
            k = last
            while k + 1 < profile.size and profile[k + 1] > half:
                k += 1
            face = positions[k] + 0.5
        else:
            holder_width = width
            face = float(along.min())
    else:
        face = float((base_point - centre) @ axis)
        holder_width = width

    # Refine the axis on the straight stretch of both edges (sub-pixel outline points). Each
    # edge is a line; they share a slope and differ by an offset. Fitting them so (rather than
    # a principal axis of all points) does not care whether one edge has a point more: at
    # half a width from the axis such a point tilts a principal axis by ~0.06 degrees.
    far = float(along.max())
    side = np.array([-axis[1], axis[0]])
    outline_along = (outline - centre) @ axis
    stretch = (outline_along > face + 0.5 * width + 3.0) & (outline_along < far - 1.5 * width)
    if stretch.sum() < 20:
        raise ValueError("the reference frame's cilium is too short to calibrate from")
    a = outline_along[stretch]
    b = (outline[stretch] - centre) @ side
    sign = np.where(b > 0.5 * (b.min() + b.max()), 1.0, -1.0)
    design = np.stack([np.ones_like(a), a, sign], axis=1)
    (offset0, slope, _), *_ = np.linalg.lstsq(design, b, rcond=None)
    # Straight? A bend term shared by both edges (they bend together to first order).
    bent = np.stack([np.ones_like(a), a, 0.5 * a * a, sign], axis=1)
    bend_px = float(np.linalg.lstsq(bent, b, rcond=None)[0][2])
    if direction is None:
        # Rotate the axis onto the midline; its point at along-coordinate 0 is the new centre.
        centre = centre + offset0 * side
        axis = (axis + slope * side) / math.hypot(1.0, slope)
        side = np.array([-axis[1], axis[0]])
    else:
        centre = centre + offset0 * side

    # Base on the midline at the holder face; scale from the far end of the outline.
    if base is None:
        face_point = centre + axis * face
        overhang = 0.5 * (holder_width - width)
        if overhang >= 6.0:
            # The face to a fraction of a pixel: where the grey level crosses the threshold on
            # lines parallel to the axis through the holder's overhang, clear of the corners.
            offsets = np.linspace(0.5 * width + 2.5, 0.5 * holder_width - 2.5, 3)
            offsets = np.concatenate([offsets, -offsets])
            face_point = face_point + axis * _edge_offset(
                smoothed, face_point - offset - crop_offset, axis, side, offsets
            )
        base_point = face_point
    # The far end of the outline, then to a fraction of a pixel on lines near the midline.
    tip_extent = float(((outline - base_point) @ axis).max())
    tip_point = base_point + axis * tip_extent
    tip_extent += _edge_offset(
        smoothed, tip_point - offset - crop_offset, axis, side, np.array([-1.0, 0.0, 1.0])
    )
    if scale is None:
        span = length1 + length2 + (0.5 * diameter if tip == "round" else 0.0)
        scale = tip_extent / span
    bending = abs(bend_px) * (length1 + length2) * scale
    if bending > max_bending:
        raise ValueError(
            f"the reference frame's cilium is not straight (bending about {bending:.3f} rad > "
            f"max_bending = {max_bending:g} rad): choose a frame at rest"
        )
    if direction is None:
        direction = math.degrees(math.atan2(-axis[1], axis[0]))
    holder_halfwidth = max(diameter, 0.6 * holder_width / scale) if holder_width > width else None
    return Calibration(
        scale=float(scale),
        base=(float(base_point[0]), float(base_point[1])),
        direction=float(direction),
        lengths=(length1, length2),
        diameter=float(diameter),
        mirror=bool(mirror),
        tip=tip,
        roi=roi,
        holder_halfwidth=holder_halfwidth,
    )


# ----------------------------------------------------------------------------------------------
# Reading videos


class _VideoFrames:
    """Grey frames of a video file via PyAV, remembering why decoding stopped."""

    def __init__(self, path: Path) -> None:
        import av  # imported here: only reading files needs PyAV

        self._av = av
        if not path.is_file():
            raise ValueError(f"video {str(path)!r} is not a file")
        try:
            self.container = av.open(str(path))
        except (av.error.FFmpegError, OSError, UnicodeDecodeError) as error:
            raise ValueError(f"cannot open video {str(path)!r}: {error}") from error
        if not self.container.streams.video:
            self.container.close()
            raise ValueError(f"{str(path)!r} has no video stream")
        self.stream = self.container.streams.video[0]
        self.stream.thread_type = "AUTO"
        rate = self.stream.average_rate or self.stream.guessed_rate
        self.fps = float(rate) if rate else math.nan
        self.expected = int(self.stream.frames) or None
        # Frames that may be missing without calling the file truncated.
        self.slack = 0
        if self.expected is None and self.container.duration and math.isfinite(self.fps):
            # Matroska and others announce a duration, not a frame count: allow a frame of
            # rounding.
            self.expected = round(self.container.duration / 1e6 * self.fps) or None
            self.slack = 1
        self.fault: str | None = None
        self.decoded = 0
        start = self.stream.start_time
        self.start = float(start * self.stream.time_base) if start is not None else 0.0

    def __iter__(self) -> Iterator[tuple[int, float, NDArray[np.uint8]]]:
        av = self._av
        iterator = self.container.decode(self.stream)
        previous: int | None = None
        while True:
            try:
                frame = next(iterator)
            except StopIteration:
                break
            except (av.error.FFmpegError, OSError, ValueError) as error:
                self.fault = f"decoding failed after {self.decoded} frames: {error}"
                break
            # The frame number follows the timestamp, so that frames a damaged file loses leave a
            # gap instead of shifting every later row.
            index = self.decoded if previous is None else previous + 1
            if frame.time is not None:
                time = float(frame.time)
                if math.isfinite(self.fps):
                    index = max(index, round((time - self.start) * self.fps))
            else:
                time = index / self.fps
            previous = index
            self.decoded += 1
            yield index, time, _luma(frame)
        if (
            self.fault is None
            and self.expected is not None
            and self.decoded < self.expected - self.slack
        ):
            self.fault = (
                f"the file ends after {self.decoded} frames but its header announces "
                f"{self.expected} (truncated?)"
            )

    def close(self) -> None:
        self.container.close()


def _luma(frame) -> NDArray[np.uint8]:
    """The grey image of a PyAV frame: its luma plane when it has one (no conversion)."""
    name = frame.format.name
    if name in (
        "gray",
        "yuv420p",
        "yuvj420p",
        "yuv422p",
        "yuvj422p",
        "yuv444p",
        "yuvj444p",
        "nv12",
    ):
        plane = frame.planes[0]
        data = np.frombuffer(plane, dtype=np.uint8).reshape(frame.height, plane.line_size)
        return data[:, : frame.width]
    return frame.to_ndarray(format="gray")


# ----------------------------------------------------------------------------------------------
# Running over many frames


@dataclass
class ExtractionSummary:
    """What a run measured and what failed.

    Attributes
    ----------
    frames : int
        Rows written (one per decoded frame, plus one for a decoding fault).
    measured : int
        Rows with both curvatures.
    failures : dict of str to int
        Rows per flag name (a row may count under several).
    fault : str or None
        Why reading stopped early (corrupt or truncated file), if it did.
    expected_frames : int or None
        Frames announced by the container.
    elapsed : float
        Wall time (s).
    output : Path or None
        The CSV written (the ``.partial.csv`` one after an interruption).
    interrupted : bool
        Whether the run stopped on an exception or KeyboardInterrupt.
    errors : list of str
        The first ten messages of measurements that raised (rows flagged ``ERROR``).
    """

    frames: int = 0
    measured: int = 0
    failures: dict[str, int] = field(default_factory=dict)
    fault: str | None = None
    expected_frames: int | None = None
    elapsed: float = 0.0
    output: Path | None = None
    interrupted: bool = False
    errors: list[str] = field(default_factory=list)

    @property
    def failed(self) -> int:
        """Rows without both curvatures."""
        return self.frames - self.measured

    @property
    def rate(self) -> float:
        """Frames per second of wall time."""
        return self.frames / self.elapsed if self.elapsed > 0 else math.nan

    def __str__(self) -> str:
        lines = [f"{self.measured}/{self.frames} frames measured, {self.failed} failed"]
        lines += [f"  {name}: {count}" for name, count in sorted(self.failures.items())]
        lines += [f"  error in {message}" for message in self.errors]
        if self.fault:
            lines.append(f"  stopped early: {self.fault}")
        if self.interrupted:
            lines.append("  interrupted: partial results kept")
        if self.output is not None:
            lines.append(f"  written to {self.output}")
        return "\n".join(lines)


@dataclass
class ExtractionResult:
    """Curvatures per frame, with the calibration used and a summary.

    Attributes
    ----------
    frame : ndarray of int, shape (N,)
    time : ndarray, shape (N,)
        Frame time (s).
    q : ndarray, shape (N, 2)
        Curvatures (1/m); NaN where not measured.
    rms : ndarray, shape (N, 2)
        Fit residuals (m).
    points : ndarray of int, shape (N, 2)
        Centerline points per segment.
    length_ratio : ndarray, shape (N,)
    flags : ndarray of int, shape (N,)
        :class:`FrameFlag` values.
    calibration : Calibration or None
    summary : ExtractionSummary
    """

    frame: NDArray[np.int64]
    time: NDArray[np.float64]
    q: NDArray[np.float64]
    rms: NDArray[np.float64]
    points: NDArray[np.int64]
    length_ratio: NDArray[np.float64]
    flags: NDArray[np.int64]
    calibration: Calibration | None
    summary: ExtractionSummary

    @property
    def ok(self) -> NDArray[np.bool_]:
        """Rows with both curvatures."""
        return np.all(np.isfinite(self.q), axis=1)


class _Rows:
    """Collects rows in memory and streams them to a temporary CSV beside the output."""

    def __init__(self, output: Path | None, flush_every: int = 25) -> None:
        self.output = output
        self.rows: list[tuple] = []
        self.flush_every = flush_every
        self.handle = None
        self.temporary: Path | None = None
        if output is not None:
            output.parent.mkdir(parents=True, exist_ok=True)
            self.temporary = output.with_name(f".{output.name}.{os.getpid()}.tmp")
            self.handle = open(self.temporary, "w", newline="")  # noqa: SIM115 - closed in finish
            self.writer = csv.writer(self.handle)
            self.writer.writerow(CSV_COLUMNS)

    def add(self, index: int, time: float, measurement: FrameMeasurement) -> None:
        row = (
            index,
            time,
            float(measurement.q[0]),
            float(measurement.q[1]),
            float(measurement.rms[0]),
            float(measurement.rms[1]),
            measurement.points[0],
            measurement.points[1],
            measurement.length_ratio,
            int(measurement.flags),
        )
        self.rows.append(row)
        if self.handle is not None:
            self.writer.writerow(
                [
                    index,
                    f"{time:.6f}",
                    *(f"{v:.6g}" for v in row[2:6]),
                    row[6],
                    row[7],
                    f"{row[8]:.6g}",
                    measurement.flags.names(),
                ]
            )
            if len(self.rows) % self.flush_every == 0:
                self.handle.flush()

    def finish(self, complete: bool) -> Path | None:
        """Close the file; move it into place, or to ``<stem>.partial<suffix>`` if incomplete."""
        if self.handle is None or self.output is None or self.temporary is None:
            return None
        self.handle.close()
        target = (
            self.output
            if complete
            else self.output.with_name(f"{self.output.stem}.partial{self.output.suffix}")
        )
        # os.replace is atomic on one filesystem: readers see the old file or the whole new one.
        os.replace(self.temporary, target)
        return target

    def result(
        self, calibration: Calibration | None, summary: ExtractionSummary
    ) -> ExtractionResult:
        columns = list(zip(*self.rows, strict=True)) if self.rows else [[] for _ in CSV_COLUMNS]
        return ExtractionResult(
            frame=np.asarray(columns[0], dtype=np.int64),
            time=np.asarray(columns[1], dtype=float),
            q=np.asarray(np.stack([columns[2], columns[3]], axis=1), dtype=float).reshape(-1, 2),
            rms=np.asarray(np.stack([columns[4], columns[5]], axis=1), dtype=float).reshape(-1, 2),
            points=np.asarray(np.stack([columns[6], columns[7]], axis=1), dtype=np.int64).reshape(
                -1, 2
            ),
            length_ratio=np.asarray(columns[8], dtype=float),
            flags=np.asarray(columns[9], dtype=np.int64),
            calibration=calibration,
            summary=summary,
        )


class _Progress:
    """A rich progress bar with frames per second, or nothing."""

    def __init__(self, enabled: bool, total: int | None, description: str) -> None:
        self.progress = None
        if not enabled:
            return
        from rich.progress import (  # imported here: only interactive runs draw a bar
            BarColumn,
            MofNCompleteColumn,
            Progress,
            ProgressColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )
        from rich.text import Text

        class _Rate(ProgressColumn):
            def render(self, task) -> Text:
                speed = task.finished_speed or task.speed
                return Text(f"{speed:6.0f} fps" if speed else "    ? fps")

        self.progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            _Rate(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
        )
        self.progress.start()
        self.task = self.progress.add_task(description, total=total)

    def advance(self) -> None:
        if self.progress is not None:
            self.progress.advance(self.task)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()


def _run(
    frames: Iterable[tuple[int, float, NDArray]],
    calibration: Calibration,
    settings: ExtractionSettings,
    output: Path | None,
    progress: bool,
    total: int | None,
    fault: callable | None = None,
    fps: float = math.nan,
    expected: int | None = None,
) -> ExtractionResult:
    rows = _Rows(output)
    summary = ExtractionSummary(expected_frames=expected)
    bar = _Progress(progress, total, "extracting")
    started = _time.perf_counter()
    complete = False
    try:
        for index, time, image in frames:
            try:
                measurement = measure_frame(image, calibration, settings)
            except Exception as error:  # one bad frame must not end a long run
                measurement = _failed(FrameFlag.ERROR)
                if len(summary.errors) < 10:
                    summary.errors.append(f"frame {index}: {type(error).__name__}: {error}")
            rows.add(index, time, measurement)
            summary.frames += 1
            if measurement.ok:
                summary.measured += 1
            for flag in FrameFlag:
                if flag and flag in measurement.flags:
                    summary.failures[flag.name] = summary.failures.get(flag.name, 0) + 1
            bar.advance()
        summary.fault = fault() if fault is not None else None
        if summary.fault is not None:
            # One flagged row where the data ends, so that the CSV itself says so.
            index = rows.rows[-1][0] + 1 if rows.rows else 0
            time = rows.rows[-1][1] + 1.0 / fps if rows.rows and fps > 0 else math.nan
            rows.add(index, time, _failed(FrameFlag.DECODE_ERROR))
            summary.frames += 1
            summary.failures["DECODE_ERROR"] = summary.failures.get("DECODE_ERROR", 0) + 1
        complete = True
    finally:
        bar.close()
        summary.elapsed = _time.perf_counter() - started
        summary.interrupted = not complete
        summary.output = rows.finish(complete)
    return rows.result(calibration, summary)


def extract_frames(
    frames: Iterable[NDArray],
    calibration: Calibration,
    *,
    fps: float,
    settings: ExtractionSettings | None = None,
    output: str | Path | None = None,
    progress: bool = False,
) -> ExtractionResult:
    """Measure every frame of an in-memory sequence (see :func:`extract`).

    Parameters
    ----------
    frames : iterable of ndarray
        Grey or BGR images.
    calibration : Calibration
    fps : float
        Frame rate (Hz), > 0: frame ``i`` is at ``i / fps``.
    settings : ExtractionSettings, optional
    output : str or Path, optional
        CSV to stream rows to.
    progress : bool
        Draw a progress bar.

    Returns
    -------
    ExtractionResult
    """
    if not (math.isfinite(fps) and fps > 0.0):
        raise ValueError(f"fps must be finite and > 0 (Hz), got {fps!r}")
    total = len(frames) if hasattr(frames, "__len__") else None
    numbered = ((i, i / fps, frame) for i, frame in enumerate(frames))
    return _run(
        numbered,
        calibration,
        settings or ExtractionSettings(),
        Path(output) if output is not None else None,
        progress,
        total,
        fps=fps,
    )


def extract(
    video: str | Path,
    output: str | Path | None = None,
    calibration: Calibration | None = None,
    *,
    settings: ExtractionSettings | None = None,
    reference_frame: int = 0,
    lengths: Sequence[float] = (3e-3, 5e-3),
    diameter: float = 1e-3,
    tip: str = "round",
    scale: float | None = None,
    base: Sequence[float] | None = None,
    direction: float | None = None,
    mirror: bool = False,
    roi: tuple[int, int, int, int] | None = None,
    progress: bool = False,
) -> ExtractionResult:
    """Curvatures ``(q1, q2)`` of every frame of a video (paper Sec. II-B, DESIGN.md §8).

    Rows ``frame, time_s, q1_per_m, q2_per_m, rms1_m, rms2_m, points1, points2, length_ratio,
    flags`` are streamed to a temporary file beside ``output`` and moved into place when the run
    ends (atomically). If the run is interrupted (an exception, KeyboardInterrupt) the rows so
    far are kept in ``<stem>.partial<suffix>`` and the exception propagates. A frame that
    cannot be measured gets NaN and flags, never an exception; a file that stops decoding keeps
    the rows before the fault, ends with a ``DECODE_ERROR`` row and says so in the summary.

    Parameters
    ----------
    video : str or Path
        Any file PyAV (FFmpeg) reads.
    output : str or Path, optional
        CSV file to write.
    calibration : Calibration, optional
        Scale and base pose. When omitted it is estimated (:func:`estimate_calibration`) from
        frame ``reference_frame``, which must show the cilium straight, using the hints
        ``lengths``, ``diameter``, ``tip``, ``scale``, ``base``, ``direction``, ``mirror``,
        ``roi`` (ignored when a calibration is given).
    settings : ExtractionSettings, optional
        Per-frame tuning.
    reference_frame : int
        Index of the straight frame to calibrate from, >= 0.
    progress : bool
        Draw a progress bar with the frame rate (rich).

    Returns
    -------
    ExtractionResult

    Raises
    ------
    ValueError
        If the file cannot be opened as a video, or calibration fails.
    """
    if int(reference_frame) != reference_frame or reference_frame < 0:
        raise ValueError(f"reference_frame must be an integer >= 0, got {reference_frame!r}")
    settings = settings or ExtractionSettings()
    reader = _VideoFrames(Path(video))
    try:
        frames = iter(reader)
        buffered: list[tuple[int, float, NDArray]] = []
        if calibration is None:
            for item in frames:
                buffered.append((item[0], item[1], item[2].copy()))
                if item[0] >= reference_frame:
                    break
            if not buffered or buffered[-1][0] < reference_frame:
                raise ValueError(
                    f"reference_frame = {reference_frame} is beyond the video's "
                    f"{len(buffered)} decodable frames"
                )
            calibration = estimate_calibration(
                buffered[-1][2],
                lengths=lengths,
                diameter=diameter,
                tip=tip,
                scale=scale,
                base=base,
                direction=direction,
                mirror=mirror,
                roi=roi,
                settings=settings,
            )

        def chained():
            yield from buffered
            yield from frames

        # Decoding stays in this thread: a read-ahead thread was measured slower (PyAV holds
        # the GIL while decoding, and the GIL hand-offs around every OpenCV call cost more than
        # the overlap gains on two cores).
        return _run(
            chained(),
            calibration,
            settings,
            Path(output) if output is not None else None,
            progress,
            reader.expected,
            fault=lambda: reader.fault,
            fps=reader.fps,
            expected=reader.expected,
        )
    finally:
        reader.close()


def read_curvatures(path: str | Path) -> ExtractionResult:
    """Load a curvature CSV written by :func:`extract`.

    Parameters
    ----------
    path : str or Path

    Returns
    -------
    ExtractionResult
        With ``calibration=None`` and a summary rebuilt from the flags.

    Raises
    ------
    ValueError
        If the file is missing or is not such a CSV.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"curvature file {str(path)!r} is not a file")
    rows = _Rows(None)
    summary = ExtractionSummary(output=path)
    reader = iter(read_csv_rows(path))  # binary or malformed CSV: a ValueError
    header = next(reader, None)
    if header is None or tuple(header[: len(CSV_COLUMNS)]) != CSV_COLUMNS:
        raise ValueError(f"{str(path)!r} is not a curvature CSV (header {CSV_COLUMNS})")
    for number, record in enumerate(reader, start=2):
        try:
            flags = FrameFlag.parse(record[9]) if len(record) > 9 else FrameFlag.OK
            measurement = FrameMeasurement(
                q=np.array([float(record[2]), float(record[3])]),
                rms=np.array([float(record[4]), float(record[5])]),
                points=(int(record[6]), int(record[7])),
                length_ratio=float(record[8]),
                flags=flags,
            )
            rows.add(int(record[0]), float(record[1]), measurement)
        except (ValueError, IndexError, KeyError) as error:
            raise ValueError(f"{str(path)!r} line {number}: bad row ({error})") from error
        summary.frames += 1
        summary.measured += int(measurement.ok)
        for flag in FrameFlag:
            if flag and flag in flags:
                summary.failures[flag.name] = summary.failures.get(flag.name, 0) + 1
    return rows.result(None, summary)
