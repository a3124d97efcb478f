"""One frame's measurement: outline, tip, centreline, arc fits, flags."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from cilia.vision.calibration import Calibration
from cilia.vision.centerline import cumulative_length, longest_run_indices, pair_edges
from cilia.vision.fits import fit_segments
from cilia.vision.flags import FATAL, FrameFlag
from cilia.vision.region import AnalysisRegion, analysis_region, otsu_level, threshold_surface
from cilia.vision.segmentation import gray_image, refine_outline, smoothed_crop
from cilia.vision.settings import ExtractionSettings
from cilia.vision.smear import measure_smeared, smear_fraction

# What a motion blur does to the outline measurement: a smeared tip has no edge or a long,
# ragged one, and the smeared edges have little contrast. A frame flagged so is measured again
# from its darkness when ExtractionSettings.motion_blur is on (cilia.vision.smear).
_SMEAR_SIGNS = (
    FrameFlag.LOW_CONTRAST
    | FrameFlag.OFF_BASE
    | FrameFlag.NO_TIP
    | FrameFlag.LENGTH
    | FrameFlag.FEW_POINTS
    | FrameFlag.POOR_FIT
)
# A sharp frame's outline length is within a few tenths of a percent of the calibrated one
# (0.3-0.4 % short on the renders: the pixel steps); beyond this a smear lengthens it.
_SMEAR_LENGTH = 0.03
# Nor is its residual to the two arcs more than this fraction of the diameter (0.1-0.2 % on
# the renders; the default POOR_FIT limit is 5 %).
_SMEAR_RESIDUAL = 0.015
# And the fraction of the ring just outside it that is partly dark (cilia.vision.smear.
# smear_fraction): at most 0.01 on the sharp renders (0.05 beside a mid-grey substrate), about
# 0.2 on a smeared frame.
_SMEAR_RING = 0.08


@dataclass(frozen=True)
class FrameMeasurement:
    """The result of one frame.

    Parameters
    ----------
    q : ndarray, shape (2,) [1/m]
        Curvatures ``(q1, q2)``; NaN when not measured.
    rms : ndarray, shape (2,) [m]
        RMS distance of each segment's centerline points to its fitted arc.
    points : tuple of int
        Centerline points used per segment.
    length_ratio : float [-]
        Measured over calibrated centerline length (NaN when not measured).
    flags : FrameFlag
        Why the frame failed or is suspect; ``FrameFlag.OK`` otherwise.
    threshold : float [grey level]
        The grey level used. Default NaN.
    centerline : ndarray, shape (M, 2) or None [px]
        Centerline points ``(u, v)`` in the camera image, base to tip, when geometry was kept;
        ``None`` (default) otherwise.
    arclength : ndarray, shape (M,) or None [m]
        Their arclengths, when geometry was kept; ``None`` (default) otherwise.
    outline : ndarray, shape (K, 2) or None [px]
        The cilium's outline used, in the camera image, when geometry was kept; ``None``
        (default) otherwise.
    smeared : bool
        Measured from the exposure-averaged darkness of a motion-blurred frame
        (:mod:`cilia.vision.smear`), its outline having been rejected or looking smeared.
        Default ``False``.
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
    smeared: bool = False

    @property
    def ok(self) -> bool:
        """Whether both curvatures were measured.

        ``True`` when both entries of :attr:`q` are finite.
        """
        return bool(np.all(np.isfinite(self.q)))


def failed_measurement(flags: FrameFlag, threshold: float = math.nan) -> FrameMeasurement:
    nan2 = np.full(2, math.nan)
    return FrameMeasurement(nan2, nan2.copy(), (0, 0), math.nan, flags, threshold)


def measure_one(
    index: int, image, calibration: Calibration, settings: ExtractionSettings
) -> tuple[FrameMeasurement, str | None]:
    """One frame's measurement, never raising: an unforeseen exception is an ``ERROR`` flag and
    its message."""
    try:
        return measure_frame(image, calibration, settings), None
    except Exception as error:  # one bad frame must not end a long run
        return failed_measurement(
            FrameFlag.ERROR
        ), f"frame {index}: {type(error).__name__}: {error}"


def _contour_at(
    contours: Sequence[NDArray[np.int32]], probe: tuple[int, int], reach: float
) -> NDArray[np.int32] | None:
    """The contour that contains ``probe`` (px), or else the nearest one within ``reach`` px:
    the cilium's, whatever else is dark in view (particles, bubbles, a second object)."""
    best, best_distance = None, -math.inf
    point = (float(probe[0]), float(probe[1]))
    for contour in contours:
        if contour.shape[0] < 16:
            continue
        bx, by, bw, bh = cv2.boundingRect(contour)
        if not (
            bx - reach <= point[0] <= bx + bw + reach and by - reach <= point[1] <= by + bh + reach
        ):
            continue
        distance = cv2.pointPolygonTest(contour, point, True)  # > 0 inside
        if distance >= 0.0:
            return contour
        if distance > best_distance:
            best, best_distance = contour, distance
    return best if best is not None and best_distance >= -reach else None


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
    frame : ndarray, shape (H, W) or (H, W, 3) [grey level]
        Grey (H, W) or BGR (H, W, 3) image; values outside [0, 255] are clipped.
    calibration : Calibration
        Scale, base pose, lengths, diameter, optional ROI.
    settings : ExtractionSettings, optional
        Tuning; defaults when omitted.
    keep_geometry : bool, optional
        Keep the outline and centerline (for overlays). Default ``False``.

    Returns
    -------
    FrameMeasurement
        The curvatures, residuals and flags; a frame in which the cilium is not found or the
        fit is poor has NaN curvatures and the flags that say why.
    """
    settings = settings or ExtractionSettings()
    frame = np.asarray(frame)
    if frame.ndim not in (2, 3) or frame.shape[0] < 8 or frame.shape[1] < 8:
        return failed_measurement(FrameFlag.NO_CONTOUR)
    gray = gray_image(frame)
    # The chain below starts `margin` in front of the base face; the cut behind the face
    # reaches half as far.
    margin = settings.base_margin + 3.0 * settings.contour_smoothing / calibration.scale
    tip_margin = 0.5 * calibration.diameter if settings.tip_margin is None else settings.tip_margin
    region = analysis_region(calibration, gray.shape[:2], 0.5 * margin * calibration.scale)
    if region is None:
        return failed_measurement(FrameFlag.NO_CONTOUR)
    x, y, w, h = region.box
    gray = gray[y : y + h, x : x + w]
    offset = np.array([x, y], dtype=float)
    # The threshold from the pixels in front of the base face only (DESIGN.md §8; see
    # cilia.vision.region): a substrate behind it, of any grey level, is not in the statistics.
    if settings.threshold is not None:
        level = float(settings.threshold)
        _, mask = cv2.threshold(gray, level, 255, cv2.THRESH_BINARY_INV)
    elif settings.illumination == "uneven":
        surface = threshold_surface(gray, region)
        if surface is None:
            return failed_measurement(FrameFlag.LOW_CONTRAST)
        threshold_image, level = surface
        mask = cv2.compare(gray, threshold_image, cv2.CMP_LE)
    else:
        otsu = otsu_level(gray, region.front)
        if otsu is None:
            return failed_measurement(FrameFlag.LOW_CONTRAST)
        level = otsu
        _, mask = cv2.threshold(gray, level, 255, cv2.THRESH_BINARY_INV)
    count = cv2.countNonZero(cv2.bitwise_and(mask, region.front))
    if count == 0 or count == region.front_count:
        return failed_measurement(FrameFlag.LOW_CONTRAST, level)
    # Cut away what is dark behind the face and connected to the foot: holder, substrate.
    behind = cv2.bitwise_and(mask, region.behind)
    cut = False
    for seed_u, seed_v in region.seeds:
        if behind[seed_v, seed_u] == 255:
            cv2.floodFill(behind, None, (int(seed_u), int(seed_v)), 128)
            cut = True
    support = None
    if cut:
        # The filled component (128) out of the mask, with OpenCV's vector code.
        support = cv2.inRange(behind, 128, 128)
        cv2.subtract(mask, support, dst=mask)

    def from_darkness() -> FrameMeasurement | None:
        """The frame measured from its motion blur's darkness (or ``None``)."""
        return _smeared_measurement(
            gray, offset, region, calibration, settings, margin, tip_margin, support, keep_geometry
        )

    def rejected(flags: FrameFlag) -> FrameMeasurement:
        """The frame's failure, or its measurement from the motion blur's darkness."""
        smeared = from_darkness() if settings.motion_blur and flags & _SMEAR_SIGNS else None
        return smeared if smeared is not None else failed_measurement(flags, level)

    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cilium = _contour_at(contours, region.probe, 0.5 * calibration.diameter * calibration.scale)
    if cilium is None:
        return failed_measurement(
            FrameFlag.NO_CONTOUR if not contours else FrameFlag.OFF_BASE, level
        )
    raw = cilium[:, 0, :].astype(float)
    left, top, right, bottom = region.image_border
    touches = (
        (left & (raw[:, 0] <= 0))
        | (top & (raw[:, 1] <= 0))
        | (right & (raw[:, 0] >= w - 1))
        | (bottom & (raw[:, 1] >= h - 1))
    )
    crop, crop_offset = smoothed_crop(gray, raw, settings)
    outline, contrast = refine_outline(
        raw - crop_offset, crop, level, settings, local=settings.edge_level == "local"
    )
    if contrast < settings.min_contrast:
        return rejected(FrameFlag.LOW_CONTRAST)
    # From here on, rectified pixels (the camera's perspective removed; the identity without a
    # homography): lengths and turning angles along the outline are the cilium's.
    outline = calibration.rectify(outline + crop_offset + offset)

    scale = calibration.scale
    radius_px = 0.5 * calibration.diameter * scale
    model = calibration.rectified_to_model(outline)
    holder = calibration.holder_zone
    # Cut the holder away: the outline behind the base line (plus a margin where the outline
    # turns into the holder) and within the holder zone's half-width.
    tilt = math.radians(calibration.face_tilt)
    above_face = model[:, 1] * math.cos(tilt) - model[:, 0] * math.sin(tilt)
    behind = (above_face < margin) & (np.abs(model[:, 0]) <= holder + margin)
    index = longest_run_indices(~behind)
    if index is None:
        return rejected(FrameFlag.OFF_BASE)
    chain = outline[index]
    if chain.shape[0] < 16:
        return rejected(FrameFlag.OFF_BASE)
    # Both ends of the chain must sit at the base, one on each side of it.
    ends = model[index[[0, -1]]]
    near = np.abs(above_face[index[[0, -1]]]) < margin + 4.0 / scale + 0.25 * calibration.diameter
    sides = np.abs(np.abs(ends[:, 0]) - 0.5 * calibration.diameter) < 0.35 * calibration.diameter
    if not (near.all() and sides.all() and ends[0, 0] * ends[1, 0] < 0):
        return rejected(FrameFlag.OFF_BASE)
    if touches[index].any():
        return failed_measurement(FrameFlag.BORDER, level)

    # The tip: where the outline turns by half a turn within one tip cap's length (pi r for a
    # round tip; a flat one turns by pi over 2 r). Over the same length an edge turns by
    # pi q r / (1 - q r), less than the cap while q r < 0.5, i.e. while the bending radius is
    # more than the cilium's diameter (the default cilium reaches q r = 0.32 at 110 degrees on
    # its base segment). A peak below 0.6 pi means no tip.
    chain_length = cumulative_length(chain)
    total = float(chain_length[-1])
    step = np.gradient(chain, axis=0)
    heading = np.unwrap(np.arctan2(step[:, 1], step[:, 0]))
    orientation = math.copysign(1.0, heading[-1] - heading[0])
    window = math.pi * radius_px
    grid = np.arange(window / 2.0, total - window / 2.0, 1.0)
    if grid.size < 3:
        return rejected(FrameFlag.NO_TIP)
    turning = orientation * (
        np.interp(grid + window / 2.0, chain_length, heading)
        - np.interp(grid - window / 2.0, chain_length, heading)
    )
    peak = float(turning.max())
    if peak < 0.6 * math.pi:
        return rejected(FrameFlag.NO_TIP)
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
    mid_ab, s_ab, width_ab = pair_edges(edge_a[::2], length_a[::2], edge_b, length_b)
    mid_ba, s_ba, width_ba = pair_edges(edge_b[::2], length_b[::2], edge_a, length_a)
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

    xy = calibration.rectified_to_model(centre)
    q, rms, counts = fit_segments(xy, s, calibration.lengths, settings, tip_margin=tip_margin)
    if counts[0] < settings.min_points or counts[1] < settings.min_points:
        flags |= FrameFlag.FEW_POINTS
    elif not flags & FATAL:
        limit = (
            0.05 * calibration.diameter if settings.max_residual is None else settings.max_residual
        )
        if not np.all(np.isfinite(q)) or np.any(rms > limit):
            flags |= FrameFlag.POOR_FIT
    if settings.motion_blur and not flags & FrameFlag.BORDER:
        # Within the tolerances but longer, shorter or more ragged than a sharp frame's
        # outline ever is, with the light just outside it dimmed: a smeared tip (the outline
        # runs around the part of the smear that is darker than the threshold). A particle on
        # the outline or a cilium that is not quite two arcs also lengthens or roughens it, but
        # leaves the light beside it alone: its outline stands. The darkness measures a smear;
        # when it cannot (a particle on the smear, the smear leaving the analysed window), the
        # frame is flagged rather than trusted.
        smeared_outline = (
            abs(length_ratio - 1.0) > _SMEAR_LENGTH
            or bool(np.any(rms > _SMEAR_RESIDUAL * calibration.diameter))
        ) and smear_fraction(crop, raw - crop_offset, level) > _SMEAR_RING
        if flags & _SMEAR_SIGNS or smeared_outline:
            smeared = from_darkness()
            if smeared is not None:
                return smeared
            if smeared_outline:
                flags |= FrameFlag.SMEARED
    if flags & (FATAL | FrameFlag.FEW_POINTS | FrameFlag.POOR_FIT):
        q[:] = math.nan
    return FrameMeasurement(
        q=q,
        rms=rms,
        points=counts,
        length_ratio=float(length_ratio),
        flags=flags,
        threshold=level,
        centerline=calibration.unrectify(centre) if keep_geometry else None,
        arclength=s if keep_geometry else None,
        outline=calibration.unrectify(chain) if keep_geometry else None,
    )


def _smeared_measurement(
    gray: NDArray[np.uint8],
    offset: NDArray[np.float64],
    region: AnalysisRegion,
    calibration: Calibration,
    settings: ExtractionSettings,
    margin: float,
    tip_margin: float,
    support: NDArray[np.uint8] | None,
    keep_geometry: bool,
) -> FrameMeasurement | None:
    """The frame measured from its darkness (:func:`cilia.vision.smear.measure_smeared`), or
    ``None`` when that finds no cilium or one that fails its own checks (so that the outline's
    flags stand)."""
    result = measure_smeared(
        gray, offset, region, calibration, settings, margin, tip_margin, support
    )
    if result is None:
        return None
    return FrameMeasurement(
        q=result.q,
        rms=result.rms,
        points=result.points,
        length_ratio=result.length_ratio,
        flags=FrameFlag.OK,
        threshold=math.nan,
        centerline=calibration.to_image(result.centreline.xy) if keep_geometry else None,
        arclength=result.centreline.s if keep_geometry else None,
        outline=calibration.to_image(result.outline) if keep_geometry else None,
        smeared=True,
    )
