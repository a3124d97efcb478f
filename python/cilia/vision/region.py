"""Where in a frame the cilium can be: the analysis region a calibration implies (DESIGN.md §8).

A cilium of length ``L = L1 + L2`` standing on its calibrated base cannot leave the disc of
radius ``L + D`` around the base, so the frame outside that disc's bounding box (or outside a
user's ROI) is never looked at. Inside it the region is split by the base's face: the line
through the base centre perpendicular to the base tangent, tilted by the calibration's
``face_tilt`` when the substrate's face is not square to the cilium.

* The threshold is computed on the pixels *in front of* the face only, so that a substrate or
  holder behind it, of any width and any grey level (darker than the cilium, between it and the
  backlight, or brighter than the backlight), does not take part in the statistics.
* Dark pixels *behind* the face that are connected to the base (the holder, a substrate across
  the whole frame) are removed from the mask before the cilium's contour is traced, so that the
  contour closes across the base instead of running around the substrate.
* The cilium's contour is the one that contains a probe point just in front of the base, not
  the largest one: particles, bubbles or a second dark object elsewhere in view are ignored.

With a homography (a camera that is not quite perpendicular) lines stay lines, so the face and
the front half-plane are polygons in the camera image too.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from functools import lru_cache

import cv2
import numpy as np
from numpy.typing import NDArray

from cilia import _cilia
from cilia.vision.backlight import quadratic_terms
from cilia.vision.calibration import Calibration

__all__ = [
    "AnalysisRegion",
    "analysis_region",
    "otsu_level",
    "threshold_surface",
]

# The reach disc's radius over L + D: room for a cilium a little longer than calibrated, whose
# LENGTH flag then says so instead of a clipped outline.
_REACH_MARGIN = 1.15

# Spacing (px) of the backlight samples: a quadratic surface needs few.
_SAMPLE_STEP = 12


@dataclass(frozen=True)
class AnalysisRegion:
    """The part of a frame analysed for one calibration and frame size (all in camera px).

    Attributes
    ----------
    box : tuple of int
        ``(x, y, width, height)`` of the analysed crop.
    front : ndarray of uint8, shape (height, width)
        255 on the crop's pixels in front of the base face (model ``y`` above the face): the
        pixels the threshold is computed from.
    behind : ndarray of uint8, shape (height, width)
        255 on the crop's pixels behind the face.
    seeds : ndarray of int, shape (K, 2)
        Crop pixels just behind the face, across the holder zone (``holder_halfwidth``, one
        diameter by default): a dark component there is the holder or substrate.
    probe : tuple of int
        Crop pixel just in front of the base centre, inside the cilium's foot.
    samples : ndarray of int, shape (M, 2)
        A sparse grid of crop pixels ``(u, v)`` in front of the face, where the backlight is
        sampled.
    design : ndarray, shape (M, 6)
        The quadratic surface's terms at the samples (coordinates scaled to [-1, 1]).
    coarse : ndarray, shape (6, m, n)
        The same terms on a coarse grid over the crop, resized to the crop for the threshold
        surface.
    image_border : tuple of bool
        Whether the crop's left, top, right and bottom edges are the image's (or the ROI's)
        edges: an outline touching them is clipped.
    """

    box: tuple[int, int, int, int]
    front: NDArray[np.uint8]
    behind: NDArray[np.uint8]
    seeds: NDArray[np.int64]
    probe: tuple[int, int]
    image_border: tuple[bool, bool, bool, bool]
    samples: NDArray[np.int64]
    design: NDArray[np.float64]
    coarse: NDArray[np.float64]

    @property
    def front_count(self) -> int:
        """Pixels in front of the face (cached: every frame asks)."""
        count = self.__dict__.get("_front_count")
        if count is None:
            count = cv2.countNonZero(self.front)
            object.__setattr__(self, "_front_count", count)
        return count


def _face_direction(calibration: Calibration) -> NDArray[np.float64]:
    """Unit vector of the face line in the model frame (the model's +x, tilted by face_tilt)."""
    tilt = math.radians(calibration.face_tilt)
    return np.array([math.cos(tilt), math.sin(tilt)])


def analysis_region(
    calibration: Calibration, shape: tuple[int, int], band: float = 4.0
) -> AnalysisRegion | None:
    """The analysis region of frames of ``shape = (height, width)`` under ``calibration``.

    ``band`` (px): the cut behind the face reaches this far in front of it, so that the blurred
    rim of a dark substrate, a thin dark strip along the whole face, goes with the substrate
    instead of joining the cilium's contour.

    The reach region is cached per calibration and frame size (a video's frames share it); a
    ROI cuts a window out of it, cheaply, so that a tracker moving its window every frame pays
    no more than the slicing, and the windows of the last 32 ROIs are cached as well (a
    tracker's window is kept while the cilium stays in it). ``None`` when the region misses the
    frame (or the ROI).
    """
    if calibration.roi is None:
        return _reach_region(calibration, shape, band)
    return _roi_region(calibration, tuple(shape), band)


@lru_cache(maxsize=32)
def _roi_region(
    calibration: Calibration, shape: tuple[int, int], band: float
) -> AnalysisRegion | None:
    """The region of a calibration with a ROI: cached too, since a tracker's window comes back
    frame after frame (it is kept while the cilium stays inside it) and cutting it costs as
    much as a tenth of a windowed frame."""
    full = _reach_region(dataclasses.replace(calibration, roi=None), shape, band)
    return None if full is None else _window(full, calibration.roi, shape)


def _window(
    full: AnalysisRegion, roi: tuple[int, int, int, int], shape: tuple[int, int]
) -> AnalysisRegion | None:
    """The part of ``full`` inside ``roi``; an edge of the ROI (or of the image) is a border."""
    height, width = shape
    bx, by, bw, bh = full.box
    rx, ry, rw, rh = (int(v) for v in roi)
    x0, y0 = max(rx, bx), max(ry, by)
    x1, y1 = min(rx + rw, bx + bw, width), min(ry + rh, by + bh, height)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return None
    box = (x0, y0, x1 - x0, y1 - y0)
    shift = np.array([bx - x0, by - y0])

    def inside(points: NDArray[np.int64]) -> NDArray[np.bool_]:
        return (
            (points[:, 0] >= 0)
            & (points[:, 0] < box[2])
            & (points[:, 1] >= 0)
            & (points[:, 1] < box[3])
        )

    seeds = full.seeds + shift
    samples = full.samples + shift
    samples = samples[inside(samples)]
    cu, cv = np.meshgrid(
        np.linspace(0.0, box[2] - 1.0, max(2, box[2] // _SAMPLE_STEP)),
        np.linspace(0.0, box[3] - 1.0, max(2, box[3] // _SAMPLE_STEP)),
    )
    rows = slice(y0 - by, y1 - by)
    columns = slice(x0 - bx, x1 - bx)
    return AnalysisRegion(
        box=box,
        front=np.ascontiguousarray(full.front[rows, columns]),
        behind=np.ascontiguousarray(full.behind[rows, columns]),
        seeds=seeds[inside(seeds)],
        probe=(int(full.probe[0] + shift[0]), int(full.probe[1] + shift[1])),
        image_border=(
            x0 in (rx, 0),
            y0 in (ry, 0),
            x1 in (rx + rw, width),
            y1 in (ry + rh, height),
        ),
        samples=samples,
        design=quadratic_terms(samples[:, 0], samples[:, 1], box),
        coarse=np.moveaxis(quadratic_terms(cu, cv, box), -1, 0),
    )


@lru_cache(maxsize=16)
def _reach_region(
    calibration: Calibration, shape: tuple[int, int], band: float
) -> AnalysisRegion | None:
    """The region of the reach disc's bounding box (no ROI), see :func:`analysis_region`."""
    height, width = shape
    scale = calibration.scale
    reach = _REACH_MARGIN * (calibration.total_length + calibration.diameter)
    square = np.array([[-reach, -reach], [reach, -reach], [reach, reach], [-reach, reach]])
    corners = calibration.to_image(square)
    low = np.floor(corners.min(axis=0)).astype(int)
    high = np.ceil(corners.max(axis=0)).astype(int) + 1
    x0, y0 = max(int(low[0]), 0), max(int(low[1]), 0)
    x1, y1 = min(int(high[0]), width), min(int(high[1]), height)
    border = (x0 == 0, y0 == 0, x1 == width, y1 == height)
    if x1 - x0 < 8 or y1 - y0 < 8:
        return None
    box = (x0, y0, x1 - x0, y1 - y0)
    offset = np.array([x0, y0], dtype=float)

    # The face as a long segment in the model frame, and the half-planes on either side of it
    # as quadrilaterals reaching well past the crop (a line maps to a line under a homography).
    along = _face_direction(calibration)
    normal = np.array([-along[1], along[0]])  # toward the cilium (+y for no tilt)
    far = 4.0 * reach
    face = np.array([-far * along, far * along])
    front_polygon = np.concatenate([face, face[::-1] + far * normal])
    crop_shape = (box[3], box[2])

    def fill(polygon: NDArray[np.float64]) -> NDArray[np.uint8]:
        out = np.zeros(crop_shape, dtype=np.uint8)
        pixels = calibration.to_image(polygon) - offset
        # Far vertices of a perspective map can land at huge coordinates; clip to a safe range.
        pixels = np.clip(pixels, -1e5, 1e5)
        cv2.fillPoly(out, [np.round(pixels * 16).astype(np.int32)], 255, shift=4)
        return out

    front = fill(front_polygon)
    behind = cv2.bitwise_not(fill(front_polygon + (band / scale) * normal))
    # Keep the statistics inside the reach disc (a square crop has corners outside it).
    disc = np.zeros(crop_shape, dtype=np.uint8)
    angles = np.linspace(0.0, 2.0 * math.pi, 64, endpoint=False)
    circle = reach * np.stack([np.cos(angles), np.sin(angles)], axis=1)
    cv2.fillPoly(
        disc,
        [np.round((calibration.to_image(circle) - offset) * 16).astype(np.int32)],
        255,
        shift=4,
    )
    front = cv2.bitwise_and(front, disc)

    step = 3.0 / scale  # three pixels
    # Seeds along the face, one and three pixels behind it, over the holder zone's width (the
    # whole reach for a substrate across the frame): a dark component that touches them is
    # holder or substrate, even when its grey level is so near the threshold that noise breaks
    # it into pieces.
    holder = min(calibration.holder_zone, reach)
    lateral = np.arange(-holder, holder + 1e-12, 3.0 / scale)
    rows = [lateral[:, None] * along - depth * normal for depth in (1.0 / scale, step)]
    seeds_model = np.concatenate(rows)
    seeds = np.round(calibration.to_image(seeds_model) - offset).astype(np.int64)
    inside = (
        (seeds[:, 0] >= 0) & (seeds[:, 0] < box[2]) & (seeds[:, 1] >= 0) & (seeds[:, 1] < box[3])
    )
    probe_model = (step + 0.25 * calibration.diameter) * normal
    probe = np.round(calibration.to_image(probe_model) - offset).astype(int)
    grid = np.stack(
        np.meshgrid(np.arange(4, box[2], _SAMPLE_STEP), np.arange(4, box[3], _SAMPLE_STEP)), axis=-1
    ).reshape(-1, 2)
    grid = grid[front[grid[:, 1], grid[:, 0]] > 0]
    coarse_u = np.linspace(0.0, box[2] - 1.0, max(2, box[2] // _SAMPLE_STEP))
    coarse_v = np.linspace(0.0, box[3] - 1.0, max(2, box[3] // _SAMPLE_STEP))
    cu, cv = np.meshgrid(coarse_u, coarse_v)
    return AnalysisRegion(
        box=box,
        front=front,
        behind=behind,
        seeds=seeds[inside],
        probe=(int(probe[0]), int(probe[1])),
        image_border=border,
        samples=grid,
        design=quadratic_terms(grid[:, 0], grid[:, 1], box),
        coarse=np.moveaxis(quadratic_terms(cu, cv, box), -1, 0),
    )


def threshold_surface(
    gray: NDArray[np.uint8], region: AnalysisRegion
) -> tuple[NDArray[np.uint8], float] | None:
    """A threshold per pixel that follows the backlight: uneven and drifting light.

    The backlight is fitted, on the sparse samples in front of the face that are not dark, by a
    quadratic surface (vignetting and a light gradient are smooth); Otsu's method on the
    samples' grey levels *relative to that surface* then gives one dark-to-bright ratio, and
    the threshold is that ratio times the surface. Under even light this is Otsu's threshold;
    under a vignette whose dim corners are darker than a global threshold it still puts them
    on the bright side. Returns the threshold image of the crop and its median, or ``None``
    when the view is uniform.
    """
    values = gray[region.samples[:, 1], region.samples[:, 0]].astype(np.float64)
    if values.size < 12 or values.max() - values.min() < 1.0:
        return None
    # fit_backlight(values, design, values > _otsu_of_values(values), 2), the surface at the
    # samples (positive or no threshold) and the two-class level of values / surface, in one
    # call to the extension (rust/vision_kernels.rs).
    fitted = _cilia.vision_backlight_threshold(values, region.design)
    if fitted is None:
        return None
    coefficients, cut = fitted
    coarse = np.tensordot(coefficients, region.coarse, axes=1) * cut
    height, width = gray.shape
    # Upsampled as 8-bit: the mask only has to be right to a pixel (the edges are placed to a
    # fraction of one by refine_outline), and an 8-bit resize costs a quarter of a float one.
    image = cv2.resize(
        np.clip(np.rint(coarse), 0.0, 255.0).astype(np.uint8),
        (width, height),
        interpolation=cv2.INTER_LINEAR,
    )
    return image, _median(coarse)


def _median(values: NDArray[np.float64]) -> float:
    """``np.median`` of finite values (the same number: the middle one, or the two middle ones'
    sum halved) from one partition, without ``np.median``'s overhead (a tenth of the surface's
    cost)."""
    flat = values.ravel()
    n = flat.size
    if n == 0 or not np.isfinite(flat).all():
        return float(np.median(flat))
    k = n // 2
    if n % 2:
        return float(np.partition(flat, k)[k])
    part = np.partition(flat, [k - 1, k])
    return float((part[k - 1] + part[k]) / 2.0)


def _otsu_of_values(values: NDArray[np.float64]) -> float:
    """A two-class threshold of grey levels in [0, 255] given as a sparse sample.

    Otsu's threshold, then moved half-way between the two classes' means (Ridler and Calvard's
    iteration): with few dark samples Otsu's objective is flat over the whole gap between the
    classes and its first maximum sits just above the dark class, where a sparse sample's
    threshold would cut into the cilium's blurred edge.

    Computed in the extension (``cilia._cilia.vision_otsu_of_values``, ``rust/
    vision_kernels.rs``): the same histogram, cumulative sums and steps, bit for bit
    (``tests/python/test_vision_kernels.py`` keeps the NumPy version as the reference).
    """
    return _cilia.vision_otsu_of_values(np.ascontiguousarray(values, dtype=np.float64))


def otsu_level(gray: NDArray[np.uint8], mask: NDArray[np.uint8]) -> float | None:
    """Otsu's threshold of the pixels of ``gray`` where ``mask`` is set; ``None`` when they hold a
    single grey level (a uniform view: nothing to separate).

    From the masked histogram (``cv2.calcHist``), so that no copy of the pixels is made.
    """
    histogram = cv2.calcHist([gray], [0], mask, [256], [0, 256]).ravel().astype(np.float64)
    return _otsu_of_histogram(histogram)


def _otsu_of_histogram(histogram: NDArray[np.float64]) -> float | None:
    total = histogram.sum()
    if total <= 0.0:
        return None
    levels = np.arange(256, dtype=np.float64)
    weight = np.cumsum(histogram)
    mass = np.cumsum(histogram * levels)
    below, above = weight, total - weight
    valid = (below > 0) & (above > 0)
    if not valid.any():
        return None
    mean_below = np.where(valid, mass / np.where(below > 0, below, 1.0), 0.0)
    mean_above = np.where(valid, (mass[-1] - mass) / np.where(above > 0, above, 1.0), 0.0)
    between = np.where(valid, below * above * (mean_below - mean_above) ** 2, -1.0)
    return float(np.argmax(between))
