"""Calibration from a target: a chessboard in the cilium's plane, or two marks a known distance
apart (a ruler).

A camera that is not quite perpendicular to the cilium's plane sees it through a homography;
lengths along one side of the image are then shorter than along the other, and a curvature
measured in pixels is wrong by that much (DESIGN.md §8). A chessboard laid in the plane of the
cilium fixes the homography: :func:`calibrate_target` finds its inner corners (OpenCV, to a
fraction of a pixel), fits the homography from the image to the board's metric plane, and
composes it with the similarity that keeps the rectified image as close as possible to the
camera's (same orientation, position and pixel size near the board), so that a rectified
image looks like the camera's, only square to the plane. The result's ``homography`` and
``scale`` go into :class:`~cilia.vision.calibration.Calibration` (or as hints to
:func:`~cilia.vision.calibration.estimate_calibration`).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from cilia.vision.segmentation import gray_image

__all__ = ["TargetCalibration", "calibrate_target", "scale_from_points"]


@dataclass(frozen=True)
class TargetCalibration:
    """What a chessboard target says about the camera.

    Parameters
    ----------
    homography : tuple of 9 float [-]
        Camera image to rectified image, row-major, normalised to ``H[2, 2] = 1`` (see
        :attr:`~cilia.vision.calibration.Calibration.homography`).
    scale : float [px/m]
        Pixels per metre in the rectified image.
    rms : float [px]
        RMS distance between the detected corners and the board's corners mapped back into
        the image: the fit's own residual.
    corners : ndarray, shape (N, 2) [px]
        The detected inner corners in the camera image, in OpenCV's order.
    """

    homography: tuple[float, ...]
    scale: float
    rms: float
    corners: NDArray[np.float64]


def _similarity(source: NDArray, target: NDArray) -> NDArray[np.float64]:
    """The 3x3 similarity (rotation, uniform scale, translation, and a reflection if that fits
    better) that maps ``source`` points closest to ``target`` points, least squares."""
    best, best_error = None, math.inf
    for reflect in (1.0, -1.0):
        x, y = source[:, 0], reflect * source[:, 1]
        ones, zeros = np.ones_like(x), np.zeros_like(x)
        # u = a x - b y + c, v = b x + a y + d
        design = np.concatenate(
            [np.stack([x, -y, ones, zeros], 1), np.stack([y, x, zeros, ones], 1)]
        )
        values = np.concatenate([target[:, 0], target[:, 1]])
        (a, b, c, d), *_ = np.linalg.lstsq(design, values, rcond=None)
        error = float(np.sum((design @ np.array([a, b, c, d]) - values) ** 2))
        if error < best_error:
            best_error = error
            best = np.array([[a, -b * reflect, c], [b, a * reflect, d], [0.0, 0.0, 1.0]])
    assert best is not None
    return best


def calibrate_target(
    image: ArrayLike, pattern: Sequence[int] = (9, 6), square: float = 0.5e-3
) -> TargetCalibration:
    """The homography and scale from a frame showing a chessboard in the cilium's plane.

    Parameters
    ----------
    image : array_like, shape (H, W) or (H, W, 3) [grey level]
        Grey or BGR frame of the target.
    pattern : (int, int), optional
        Inner corners per row and per column (OpenCV's ``patternSize``), each >= 2. Default
        ``(9, 6)``.
    square : float, optional [m]
        Side of one square, > 0. Default 0.5e-3.

    Returns
    -------
    TargetCalibration
        The homography, the rectified image's scale, the fit's residual and the corners.

    Raises
    ------
    ValueError
        For bad arguments, or when the board is not found in the frame.
    """
    if len(pattern) != 2 or any(int(n) != n or n < 2 for n in pattern):
        raise ValueError(f"pattern must be two integers >= 2 (inner corners), got {pattern!r}")
    if not (math.isfinite(square) and square > 0.0):
        raise ValueError(f"square must be finite and > 0 (m), got {square!r}")
    columns, rows = int(pattern[0]), int(pattern[1])
    gray = gray_image(np.asarray(image))
    found, corners = cv2.findChessboardCorners(
        gray, (columns, rows), flags=cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    )
    if not found:
        raise ValueError(
            f"no {columns}x{rows} chessboard (inner corners) found in the target frame: check "
            "pattern, lighting and focus"
        )
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
    corners = cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), criteria).reshape(-1, 2)
    corners = corners.astype(np.float64)
    index = np.arange(columns * rows)
    board = np.stack([index % columns, index // columns], axis=1).astype(float) * square
    to_board, _ = cv2.findHomography(corners, board, 0)
    if to_board is None:
        raise ValueError("the target's corners do not determine a homography")
    to_camera = _similarity(board, corners)
    homography = to_camera @ to_board
    homography /= homography[2, 2]
    scale = float(math.sqrt(abs(np.linalg.det(to_camera[:2, :2]))))
    # Residual: board corners mapped back into the image against the detected ones.
    back = cv2.perspectiveTransform(board.reshape(-1, 1, 2), np.linalg.inv(to_board)).reshape(-1, 2)
    rms = float(np.sqrt(np.mean(np.sum((back - corners) ** 2, axis=1))))
    return TargetCalibration(tuple(float(v) for v in homography.ravel()), scale, rms, corners)


def scale_from_points(first: ArrayLike, second: ArrayLike, distance: float) -> float:
    """Pixels per metre from two image points a known distance apart (a ruler's marks).

    Parameters
    ----------
    first, second : array_like, shape (2,) [px]
        The marks' image positions ``(u, v)``.
    distance : float [m]
        Their distance in the cilium's plane, > 0.

    Returns
    -------
    float [px/m]
        Scale: the marks' distance in pixels over ``distance``.

    Raises
    ------
    ValueError
        For non-finite points, coincident points or a distance that is not > 0.
    """
    a, b = np.asarray(first, dtype=float), np.asarray(second, dtype=float)
    if (
        a.shape != (2,)
        or b.shape != (2,)
        or not (np.all(np.isfinite(a)) and np.all(np.isfinite(b)))
    ):
        raise ValueError("first and second must each be two finite pixel coordinates (u, v)")
    if not (math.isfinite(distance) and distance > 0.0):
        raise ValueError(f"distance must be finite and > 0 (m), got {distance!r}")
    pixels = float(np.hypot(*(b - a)))
    if pixels <= 0.0:
        raise ValueError("first and second are the same point")
    return pixels / distance
