"""What the cilium stands on, found in a straight reference frame (DESIGN.md §8).

:func:`cilia.vision.calibration.estimate_calibration` finds the cilium's axis, base and scale on
a frame in which it is straight. Real rigs put two things in its way, both handled here before
it looks:

* **Uneven light.** :func:`flatten` divides the frame by its backlight, fitted as a smooth
  (quadratic) surface on the pixels that are not dark, so that a vignette's dim corners are not
  darker than the threshold.
* **A support wider than a holder.** A substrate across the frame (or a wide block) is dark,
  mid-grey or brighter than the backlight. When it is darker than the threshold it merges with
  the cilium into one region; :func:`find_support` separates them by their thickness (a
  morphological opening with a disc twice the cilium's radius keeps the support and removes the
  cilium), finds the support's face where the cilium meets it (sub-pixel, on lines across the
  face on both sides of the cilium), and paints the support over with the backlight's level, so
  that the calibration sees a lone cilium whose base lies on the face. A support brighter than
  the backlight is found by the same face search at the end of the cilium whose far side is not
  backlight.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from cilia.vision.backlight import fit_backlight, quadratic_terms

__all__ = ["Support", "find_support", "flatten", "line_samples"]

_STEP = 8  # spacing (px) of the backlight samples


@lru_cache(maxsize=8)
def _grid(shape: tuple[int, int]) -> tuple[NDArray, NDArray, NDArray]:
    height, width = shape
    u, v = np.meshgrid(np.arange(4, width, _STEP), np.arange(4, height, _STEP))
    points = np.stack([u.ravel(), v.ravel()], axis=1)
    cu, cv = np.meshgrid(
        np.linspace(0.0, width - 1.0, max(2, width // _STEP)),
        np.linspace(0.0, height - 1.0, max(2, height // _STEP)),
    )
    box = (0, 0, width, height)
    return points, quadratic_terms(points[:, 0], points[:, 1], box), quadratic_terms(cu, cv, box)


def flatten(gray: NDArray[np.uint8]) -> tuple[NDArray[np.uint8], float]:
    """The frame with its backlight made uniform, and the backlight's level after.

    The backlight is a quadratic surface fitted to a sparse grid of the pixels brighter than the
    frame's Otsu threshold, then twice more on those within -20%/+10% of the fit (a support
    brighter than the backlight is not backlight); the frame is multiplied by
    ``median(surface) / surface``. Edges stay where they are: a smooth factor does not move a
    half-level crossing.
    """
    points, design, coarse = _grid(gray.shape)
    values = gray[points[:, 1], points[:, 0]].astype(np.float64)
    level, _ = cv2.threshold(gray, 0, 255, cv2.THRESH_BINARY | cv2.THRESH_OTSU)
    coefficients = fit_backlight(values, design, values > level, 3, upper=1.1)
    if coefficients is None:
        return gray, float(np.median(values))
    surface_coarse = np.tensordot(coarse, coefficients, axes=([-1], [0]))
    if not np.all(surface_coarse > 1.0):
        return gray, float(np.median(values))
    target = float(np.median(surface_coarse))
    gain = cv2.resize(
        (target / surface_coarse).astype(np.float32),
        (gray.shape[1], gray.shape[0]),
        interpolation=cv2.INTER_LINEAR,
    )
    flat = np.clip(gray.astype(np.float32) * gain, 0.0, 255.0)
    return np.rint(flat).astype(np.uint8), target


@dataclass(frozen=True)
class Support:
    """The holder or substrate found under the cilium (image px).

    Attributes
    ----------
    face_point : ndarray, shape (2,)
        Where the cilium's axis meets the support's face (the base, to a fraction of a pixel).
    face_direction : ndarray, shape (2,)
        Unit vector along the face.
    axis : ndarray, shape (2,)
        Unit vector of the cilium's axis, away from the support.
    half_width : float
        Half the support's extent along the face (px); ``inf`` when it reaches the image border.
    """

    face_point: NDArray[np.float64]
    face_direction: NDArray[np.float64]
    axis: NDArray[np.float64]
    half_width: float


def line_samples(
    gray: NDArray[np.uint8],
    point: NDArray[np.float64],
    axis: NDArray[np.float64],
    side: NDArray[np.float64],
    offsets: NDArray[np.float64],
    reach: float,
) -> tuple[NDArray[np.float64], NDArray[np.float32]]:
    """The grey image sampled (bilinear, every 0.25 px over ``[-reach, reach]``) along lines
    parallel to ``axis`` through ``point + offset * side``: the positions ``t`` along the lines
    and one row of samples per offset."""
    t = np.arange(-reach, reach + 1e-9, 0.25)
    starts = point + offsets[:, None] * side
    map_u = (starts[:, 0:1] + t * axis[0]).astype(np.float32)
    map_v = (starts[:, 1:2] + t * axis[1]).astype(np.float32)
    values = cv2.remap(gray, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return t, values.astype(np.float32)


def _crossings(
    gray: NDArray[np.uint8],
    point: NDArray[np.float64],
    axis: NDArray[np.float64],
    side: NDArray[np.float64],
    offsets: NDArray[np.float64],
    reach: float,
) -> NDArray[np.float64]:
    """Points where the grey level along lines parallel to ``axis`` (at lateral ``offsets``
    from ``point``) crosses half-way between its plateaus before and after, nearest ``point``;
    rising or falling. Lines without a clear step are left out."""
    t, values = line_samples(gray, point, axis, side, offsets, reach)
    plateau = max(2, t.size // 8)
    found = []
    for offset, row in zip(offsets, values, strict=True):
        low, high = float(np.median(row[:plateau])), float(np.median(row[-plateau:]))
        if abs(high - low) < 15.0:
            continue
        half = 0.5 * (low + high)
        sign = 1.0 if high > low else -1.0
        above = sign * (row - half) > 0
        change = np.flatnonzero(~above[:-1] & above[1:])
        if change.size == 0:
            continue
        k = change[np.argmin(np.abs(t[change]))]
        fraction = (half - row[k]) / (row[k + 1] - row[k]) if row[k + 1] != row[k] else 0.5
        along = t[k] + fraction * (t[1] - t[0])
        found.append(point + offset * side + along * axis)
    return np.asarray(found, dtype=float).reshape(-1, 2)


def _fit_face(
    gray: NDArray[np.uint8], foot: NDArray[np.float64], axis: NDArray[np.float64], radius: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]] | None:
    """The face line near ``foot``: crossings on both sides of the cilium, fitted by a line;
    its intersection with the axis through ``foot`` and its direction."""
    side = np.array([-axis[1], axis[0]])
    offsets = np.concatenate([np.linspace(2.0, 6.0, 9), -np.linspace(2.0, 6.0, 9)]) * radius
    points = _crossings(gray, foot, axis, side, offsets, reach=3.0 * radius)
    if points.shape[0] < 6 or not ((points - foot) @ side > 0).any():
        return None
    if not ((points - foot) @ side < 0).any():
        return None
    centre = points.mean(axis=0)
    _, vectors = np.linalg.eigh(np.cov((points - centre).T))
    direction = vectors[:, -1]
    # The face line through `centre` along `direction`, met by the axis through `foot`.
    matrix = np.stack([axis, -direction], axis=1)
    try:
        t, _ = np.linalg.solve(matrix, centre - foot)
    except np.linalg.LinAlgError:
        return None
    return foot + t * axis, direction


def find_support(
    flat: NDArray[np.uint8], level: float, backlight: float, raw: NDArray[np.uint8] | None = None
) -> tuple[NDArray[np.uint8], Support] | None:
    """Find a support wider than a holder under a straight cilium, and paint it out.

    Parameters
    ----------
    flat : ndarray of uint8
        The flattened frame (:func:`flatten`).
    level : float
        The grey threshold (the cilium is at or below it).
    backlight : float
        The flattened backlight's level, painted over the support.
    raw : ndarray of uint8, optional
        The frame before flattening, where a support that is not dark is looked for (a
        support brighter than the backlight pulls the flattening's fit; default ``flat``).

    Returns
    -------
    (ndarray, Support) or None
        The frame with the support painted over, and the support; ``None`` when there is none
        the frame shows (a lone cilium, or one on a holder narrow enough for the width
        profile of :func:`~cilia.vision.calibration.estimate_calibration`).
    """
    _, mask = cv2.threshold(flat, level, 255, cv2.THRESH_BINARY_INV)
    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
    if count < 2:
        return None
    largest = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    region = np.where(labels == largest, 255, 0).astype(np.uint8)
    # A support near the threshold has a speckled rim whose little ridges would pass for a thin
    # cilium's: smooth the region first.
    region = cv2.medianBlur(region, 5)
    distance = cv2.distanceTransform(region, cv2.DIST_L2, 5)
    ridge = (distance >= cv2.dilate(distance, np.ones((3, 3), np.uint8))) & (distance > 2.0)
    values = distance[ridge]
    if values.size < 10:
        return None
    # The cilium's radius: the ridge's typical height (the cilium's ridge is long and even; a
    # substrate's interior ridge is high but short).
    low = values[values < 0.5 * values.max()]
    radius = float(np.median(low if low.size >= 10 else values))
    if not radius >= 2.0:
        return None
    size = 2 * math.ceil(2.2 * radius) + 1
    thick = cv2.morphologyEx(
        region, cv2.MORPH_OPEN, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (size, size))
    )
    if cv2.countNonZero(thick) < 4 * size * size:
        found = _support_not_dark(flat if raw is None else raw, region, radius)
        return None if found is None else (flat, found)
    near_thick = cv2.dilate(thick, np.ones((5, 5), np.uint8), iterations=2)
    thin = cv2.bitwise_and(region, cv2.bitwise_not(near_thick))
    count, labels, stats, _ = cv2.connectedComponentsWithStats(thin, connectivity=8)
    if count < 2:
        return None
    cilium = 1 + int(np.argmax(stats[1:, cv2.CC_STAT_AREA]))
    pixels = np.flip(np.argwhere(labels == cilium), axis=1).astype(float)
    centre = pixels.mean(axis=0)
    _, vectors = np.linalg.eigh(np.cov((pixels - centre).T))
    axis = vectors[:, -1]
    along = (pixels - centre) @ axis
    # The end nearer the support is the foot; the axis points away from it.
    ends = centre + np.outer([along.min(), along.max()], axis)
    support_pixels = np.flip(np.argwhere(thick > 0), axis=1).astype(float)
    nearest = [float(np.min(np.hypot(*(support_pixels - end).T))) for end in ends]
    if nearest[1] < nearest[0]:
        axis, ends = -axis, ends[::-1]
    face = _fit_face(flat, ends[0] - 2.0 * radius * axis, axis, radius)
    if face is None:
        return None
    face_point, face_direction = face
    # Paint the support (and its blurred rim) over with the backlight.
    cover = cv2.dilate(thick, np.ones((3, 3), np.uint8), iterations=3)
    side_of_face = (np.flip(np.argwhere(cover > 0), axis=1) - face_point) @ axis
    ys, xs = np.nonzero(cover)
    behind = side_of_face < 1.5
    cleaned = flat.copy()
    cleaned[ys[behind], xs[behind]] = np.uint8(min(max(backlight, 0.0), 255.0))
    x, y, w, h = cv2.boundingRect(thick)
    height, width = flat.shape
    touches = x <= 0 or y <= 0 or x + w >= width or y + h >= height
    extent = (support_pixels - face_point) @ face_direction
    half_width = math.inf if touches else 0.5 * float(extent.max() - extent.min())
    return cleaned, Support(face_point, face_direction, axis, half_width)


def _support_not_dark(
    flat: NDArray[np.uint8], region: NDArray[np.uint8], radius: float
) -> Support | None:
    """A support that is not darker than the threshold (mid-grey, or brighter than the
    backlight): the cilium's dark region ends at it. The foot is the end beyond which the frame
    is not backlight; the face is found there as for a dark support."""
    pixels = np.flip(np.argwhere(region > 0), axis=1).astype(float)
    centre = pixels.mean(axis=0)
    _, vectors = np.linalg.eigh(np.cov((pixels - centre).T))
    axis = vectors[:, -1]
    along = (pixels - centre) @ axis
    # A holder at one end (wider than the cilium) is the calibration's own business.
    profile = np.bincount((along - along.min()).astype(int)).astype(float)
    tenth = max(1, profile.size // 10)
    if max(profile[:tenth].max(), profile[-tenth:].max()) > 1.3 * float(np.median(profile)):
        return None
    ends = centre + np.outer([along.min(), along.max()], axis)
    outward = np.array([-axis, axis])
    height, width = flat.shape
    side = np.array([-axis[1], axis[0]])
    r = max(1, int(radius // 2))

    def patch_median(point: NDArray[np.float64]) -> float | None:
        u, v = round(point[0]), round(point[1])
        if not (0 <= u < width and 0 <= v < height):
            return None
        return float(np.median(flat[max(v - r, 0) : v + r + 1, max(u - r, 0) : u + r + 1]))

    # Beyond each end against beside it (the backlight at the same place, either side of the
    # cilium): local, so that what is left of uneven light does not count.
    deviation = []
    for end, out in zip(ends, outward, strict=True):
        beyond = patch_median(end + 4.0 * radius * out)
        beside = [patch_median(end - radius * out + k * 4.0 * radius * side) for k in (-1, 1)]
        beside = [b for b in beside if b is not None]
        deviation.append(abs(beyond - float(np.mean(beside))) if beyond and beside else 0.0)
    foot = int(np.argmax(deviation))
    if deviation[foot] < 15.0 or deviation[1 - foot] > 0.5 * deviation[foot]:
        return None
    axis = -outward[foot]  # away from the support, into the cilium
    face = _fit_face(flat, ends[foot], axis, radius)
    if face is None:
        return None
    return Support(face[0], face[1], axis, math.inf)
