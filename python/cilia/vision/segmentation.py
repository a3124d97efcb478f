"""Segmentation: the dark cilium's pixels and its sub-pixel outline."""

from __future__ import annotations

import math
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from cilia import _cilia
from cilia.vision.settings import ExtractionSettings


def gray_image(frame: NDArray) -> NDArray[np.uint8]:
    if frame.ndim == 3:
        frame = cv2.cvtColor(
            frame, cv2.COLOR_BGR2GRAY if frame.shape[2] == 3 else cv2.COLOR_BGRA2GRAY
        )
    if frame.dtype != np.uint8:
        frame = np.clip(frame, 0, 255).astype(np.uint8)
    return frame


def dark_mask(
    gray: NDArray[np.uint8], settings: ExtractionSettings
) -> tuple[NDArray[np.uint8] | None, float]:
    """Mask of dark pixels and the threshold; no mask if the frame is uniform.

    The threshold works on the raw frame: its pixel outline is only a starting point that
    :func:`refine_outline` moves to the sub-pixel edge on a smoothed copy of the cilium's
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


def smoothed_crop(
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


@lru_cache(maxsize=16)
def gaussian_weights(sigma: float) -> NDArray[np.float64]:
    """SciPy's ``gaussian_filter1d`` kernel of ``sigma`` (px; truncated at 4 sigma), built as
    SciPy builds it, so that filtering with it gives SciPy's numbers bit for bit."""
    sigma = float(sigma)
    radius = int(4.0 * sigma + 0.5)
    x = np.arange(-radius, radius + 1)
    phi = np.exp(-0.5 / (sigma * sigma) * x**2)
    weights = phi / phi.sum()
    weights.setflags(write=False)
    return weights


# Offsets (px) along the outward normal where the grey image is sampled to place an edge point
# at sub-pixel precision.
_EDGE_OFFSETS = np.arange(-3.0, 3.01, 0.5, dtype=np.float32)


def refine_outline(
    raw: NDArray[np.float64],
    gray: NDArray[np.uint8],
    level: float,
    settings: ExtractionSettings,
    *,
    local: bool = False,
) -> tuple[NDArray[np.float64], float]:
    """Move each outline pixel to where the grey level crosses the edge level (sub-pixel).

    A binary outline is quantised to whole pixels: on a nearly straight edge it is a staircase
    with long treads, a lateral error of up to half a pixel that repeats from frame to frame,
    which the arc fits (DESIGN.md §8) read as curvature: a bias on the straight frames. The
    grey level along the edge normal crosses the edge level between pixels; linear
    interpolation finds where.

    The edge level is the global threshold ``level``, or with ``local`` the half-way level
    between the dark plateau 3 px inside and the bright one 3 px outside each point, smoothed
    along the outline. Under uneven light a global level sits nearer the dark side where the
    backlight is dim and nearer the bright side where it is bright, and the two edges of the
    cilium then move unequally; the local half level is where a symmetric blur puts the true
    edge whatever the light (points with too little local contrast keep the global level).

    Returns the refined outline and the edge contrast: the upper quartile over the outline of
    the grey level 3 px outside minus 3 px inside.

    The arithmetic runs in the extension (``cilia._cilia.vision_outline_normals`` and
    ``vision_edge_crossings``, ``rust/vision_kernels.rs``) around OpenCV's sampling: SciPy's
    wrapped Gaussian filters with SciPy's weights, summed in SciPy's order, and NumPy's float32
    steps in float32, so the result is the NumPy computation's (``tests/python/
    test_vision_kernels.py`` keeps it as the reference).
    """
    smooth = max(settings.contour_smoothing, 0.0)
    raw = np.ascontiguousarray(raw, dtype=np.float64)
    # Normals from a more strongly smoothed outline: their noise times the offset is position
    # noise.
    outline, normal, map_u, map_v = _cilia.vision_outline_normals(
        raw,
        gaussian_weights(smooth) if smooth > 0 else None,
        gaussian_weights(max(3.0, smooth)),
        _EDGE_OFFSETS,
    )
    samples = cv2.remap(
        gray, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    ).astype(np.float32)
    # Dark inside, bright outside: the crossing nearest the pixel outline wins; the contrast of
    # the sharpest half of the outline (where the cilium moves during the exposure its edges
    # are smeared over more than the +-3 px sampled, and the still base still tells a real edge
    # from a uniform frame).
    return _cilia.vision_edge_crossings(
        samples,
        _EDGE_OFFSETS,
        outline,
        normal,
        float(level),
        gaussian_weights(3.0) if local else None,
        float(settings.min_contrast),
    )
