"""A motion-blurred cilium measured from its exposure-averaged darkness (DESIGN.md §8).

During an exposure the cilium sweeps over the backlight; each pixel's grey level is the
backlight dimmed by the fraction of the exposure the cilium covered it. With the *darkness*
``D = (B - I) / (B - C)`` (``B`` the fitted backlight, ``C`` the cilium's own dark level) that
fraction is read back per pixel, and two of its integrals survive any motion:

* across a section of the swept region, the darkness sums to the cilium's width (the mean of
  the instantaneous chords), and its centroid is the mean over the exposure of where the
  cilium crossed the section;
* the darkness centroids along the cilium are therefore the exposure-averaged centreline, to
  first order in the motion the centreline at mid-exposure, and the two-arc fit
  (:func:`cilia.vision.fits.fit_segments`) of them is the mid-exposure ``q`` up to the
  curvature's second derivative times the exposure squared, ``q'' T^2 / 24`` (up to 1.2 % of
  the range at 1 cycle/s with a 40-ms exposure, 0.3-0.6 % RMS over a beat; the outline cannot
  do better: a smeared tip has no one edge to find);
* the darkness summed over the whole cilium is its silhouette's area, whatever the motion:
  the length check of a smeared frame.

The outline measurement (:mod:`cilia.vision.measurement`) is the sharp, fast one; this one runs
only on a frame whose outline shows what a smear does (an outline longer or shorter than the
cilium, a fit far from two arcs, a smeared edge of low contrast, no tip).

The backlight is refitted for it: a cubic surface on the samples nothing darkens, since the
threshold's quadratic counts faintly darkened samples as light, and a smear is mostly such
pixels. The centreline is found by marching from the base: each step predicts the next point
along the current heading, samples the darkness along the normal there, and moves the point
to the centroid of the dark run it falls in (a particle or a second object is another run; a
section holding more than one cilium's darkness is stepped over). Two passes then re-sample
the sections along the normals of the fitted arcs, which removes the march's lag on a curving
path. The march stops half a diameter short of the tip, where the sections cross the fan of
the smeared tip ends.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import NDArray

from cilia import _cilia, pcc
from cilia.vision.backlight import quadratic_terms
from cilia.vision.calibration import Calibration
from cilia.vision.fits import fit_segments
from cilia.vision.region import AnalysisRegion
from cilia.vision.settings import ExtractionSettings

# Profile sample spacing (px) along the normal, the march's step (px) along the cilium, and
# the sections' spacing (px) in the refinement passes (the points the arcs are fitted to).
_PROFILE_STEP = 0.5
_MARCH_STEP = 4.0
_SECTION_STEP = 2.0
# A run of the profile is where the smoothed darkness exceeds this fraction; the centroid
# takes the run widened by _RUN_MARGIN px on each side (the optical blur's tails), unclipped.
_RUN_LEVEL = 0.04
_RUN_MARGIN = 4.0
# Gaussian smoothing (px) of the grey crop before the darkness is taken (sensor noise).
_SMOOTHING = 1.5
# Darkness tolerances (fractions of the contrast) of the backlight's successive refits.
_BACKLIGHT_TOLERANCES = (0.15, 0.06, 0.03, 0.02, 0.02)
# A section's summed darkness, over the diameter, that one cilium gives (its mean chord; the
# oblique crossings of a smear add a few percent, the tip's fan takes some away); and the
# longest run of sections outside it that the march steps over, in diameters.
_WIDTH_RANGE = (0.5, 1.3)
_MAX_GAP = 1.0
# The largest centroid offset (diameters) from the march's prediction: a 4-px step along a
# line through the last 16 px is off a cilium bent to a radius of one diameter by a pixel.
_MAX_STEP_OFFSET = 0.25
# In the passes, the sections nearest the tip whose centroids are further from the fitted arcs
# than this many times the sections' median distance (and than a pixel) are left out: the fan
# at the smeared tip.
_OUTLIER_FACTOR = 6.0
# The ring outside an outline (px) where a smear's partial darkness is looked for.
_RING = (4, 9)
# Grey levels at or above which a pixel is taken as saturated.
_SATURATED = 254.0
# Refinement passes along the fitted arcs' normals after the march.
_PASSES = 2
# Centroids the march's heading is fitted to (16 px of cilium).
_HEADING_POINTS = 5


class _Profiles:
    """Darkness sampled along sections of the cilium: lines through model points along given
    directions (model frame), read from the crop with OpenCV's bilinear ``remap``."""

    def __init__(
        self,
        darkness: NDArray[np.float32],
        calibration: Calibration,
        offset: NDArray[np.float64],
    ) -> None:
        self.darkness = darkness
        self.calibration = calibration
        self.scale = calibration.scale
        # Without a homography a model point maps to the crop by one affine map.
        self.affine: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        if calibration.homography is None:
            axes = calibration.scale * np.stack([calibration.lateral, calibration.tangent])
            self.affine = axes, np.asarray(calibration.base, dtype=float) - offset
        self.offset = offset

    def sample(
        self, centre: NDArray[np.float64], normal: NDArray[np.float64], reach: float
    ) -> tuple[float, NDArray[np.float64]]:
        """Darkness at ``centre + t normal`` (model frame, m) for ``t`` from ``-reach`` (px) in
        steps of ``_PROFILE_STEP`` through ``+reach``, one row per centre; returns the first
        ``t`` (px) and the samples ``(M, T)`` (NaN off the crop)."""
        count = math.floor(2.0 * reach / _PROFILE_STEP + 1e-9) + 1
        t = -reach + _PROFILE_STEP * np.arange(count)
        if self.affine is not None:
            # Sections are lines in the crop too: their middles and directions, mapped once.
            axes, shift = self.affine
            middle = centre @ axes + shift
            direction = (normal @ axes) / self.scale
            map_u = (middle[:, 0:1] + direction[:, 0:1] * t).astype(np.float32)
            map_v = (middle[:, 1:2] + direction[:, 1:2] * t).astype(np.float32)
        else:
            points = centre[:, None, :] + (t / self.scale)[None, :, None] * normal[:, None, :]
            uv = (self.calibration.to_image(points) - self.offset).astype(np.float32)
            map_u = np.ascontiguousarray(uv[..., 0])
            map_v = np.ascontiguousarray(uv[..., 1])
        values = cv2.remap(
            self.darkness,
            map_u,
            map_v,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=math.nan,
        )
        return float(t[0]), values.astype(np.float64)


@dataclass(frozen=True)
class SmearedCentreline:
    """The exposure-averaged centreline of one frame.

    Attributes
    ----------
    xy : ndarray, shape (N, 2) [m]
        Darkness centroids in the model frame, base to tip.
    s : ndarray, shape (N,) [m]
        Their arclengths from the base.
    width : ndarray, shape (N,) [m]
        The darkness summed across each section: the cilium's mean chord there.
    length : float [m]
        The cilium's length ``L1 + L2`` read from its summed darkness (NaN when its foot is
        not dark).
    profiles : _Profiles
        The frame's darkness, for sampling more sections.
    reach : float [px]
        Half-length of the sections that holds the widest smear seen.
    """

    xy: NDArray[np.float64]
    s: NDArray[np.float64]
    width: NDArray[np.float64]
    length: float
    profiles: _Profiles
    reach: float


@dataclass(frozen=True)
class SmearedFit:
    """A motion-blurred frame's measurement (:func:`measure_smeared`).

    Attributes
    ----------
    q : ndarray, shape (2,) [1/m]
        Curvatures of the two arcs fitted to the darkness centroids.
    rms : ndarray, shape (2,) [m]
        RMS distance of each segment's centroids to its arc.
    points : tuple of int
        Centroids used per segment.
    length_ratio : float [-]
        The length from the summed darkness over the calibrated ``L1 + L2``.
    centreline : SmearedCentreline
        The centroids of the last pass.
    outline : ndarray, shape (K, 2) [m]
        The swept region's sides (model frame), one then the other back: what the cilium
        covered during the exposure.
    """

    q: NDArray[np.float64]
    rms: NDArray[np.float64]
    points: tuple[int, int]
    length_ratio: float
    centreline: SmearedCentreline
    outline: NDArray[np.float64]


def _disc(radius: int) -> NDArray[np.uint8]:
    return cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * radius + 1, 2 * radius + 1))


def smear_fraction(crop: NDArray[np.uint8], outline: NDArray[np.float64], level: float) -> float:
    """How much of the backlight just outside an outline is dimmed: the fraction of the ring
    ``_RING[0]``-``_RING[1]`` px outside it that is darker than 30% of the way from the ring's
    median to the cilium's grey but not as dark as the threshold ``level`` (half way).

    A sharp cilium's blurred edge is within 3 px of its outline, so the ring is backlight
    (and a particle that touches it a few percent of it); a smear is a wide band of partial
    darkness beside the dark core the threshold outlines. ``crop`` is the grey image the
    outline's pixel coordinates ``(u, v)`` refer to.
    """
    inner = np.zeros(crop.shape[:2], dtype=np.uint8)
    cv2.fillPoly(inner, [np.rint(outline).astype(np.int32).reshape(-1, 1, 2)], 1)
    near = cv2.dilate(inner, _disc(_RING[0]))
    far = cv2.dilate(inner, _disc(_RING[1]))
    ring = crop[(far > 0) & (near == 0)]
    # What is darker than the threshold there is another dark object's core (the holder, a
    # particle), not a smear's partial darkness.
    ring = ring[ring > level]
    if ring.size < 50:
        return 0.0
    light = float(np.median(ring))
    dim = light - 0.6 * (light - level)
    return float(np.count_nonzero(ring < dim)) / ring.size


def _cubic_terms(u: NDArray, v: NDArray, box: tuple[int, int, int, int]) -> NDArray:
    """The 10 monomials of degree <= 3 in the crop coordinates scaled to [-1, 1]: the
    threshold surface's quadratic terms, then ``x^3, x^2 y, x y^2, y^3``."""
    quadratic = quadratic_terms(u, v, box)
    x, y, xx, yy = (quadratic[..., k] for k in (1, 2, 3, 5))
    return np.concatenate([quadratic, np.stack([xx * x, xx * y, x * yy, yy * y], axis=-1)], axis=-1)


def _backlight(
    smooth: NDArray[np.float32],
    gray: NDArray[np.uint8],
    region: AnalysisRegion,
    dark_level: float,
    keep: NDArray[np.float32],
) -> NDArray[np.float32] | None:
    """The backlight over the crop, fitted to the samples in front of the face where nothing
    darkens it.

    The threshold's quadratic surface (:func:`cilia.vision.region.threshold_surface`) counts a
    sample as backlight up to a quarter of the way to the cilium's grey: right for a threshold,
    but a smear is mostly such pixels, and a section's darkness sums a few hundred of them. So
    the samples are re-selected on their darkness under the current fit (below 2 % of the
    contrast, on the smoothed frame) and refitted by a cubic surface, which also follows a
    vignette times a gradient (the renderer's light) where a quadratic leaves a few grey
    levels.
    """
    samples = region.samples
    values = gray[samples[:, 1], samples[:, 0]].astype(np.float64)
    if values.size < 20 or values.max() - values.min() < 1.0:
        return None
    fitted = _cilia.vision_backlight_threshold(values, region.design)
    if fitted is None:
        return None
    surface = region.design @ fitted[0]
    smoothed = smooth[samples[:, 1], samples[:, 0]].astype(np.float64)
    # A saturated sample says only that the light is at least white: it is left out of the
    # fit, and the surface is capped at white where it runs above it (an overexposed or
    # brightening backlight; what darkens such a pixel by less than the excess is not seen).
    usable = (keep[samples[:, 1], samples[:, 0]] > 0.0) & (values < _SATURATED)
    design = _cubic_terms(samples[:, 0], samples[:, 1], region.box)
    coefficients = None
    # The tolerance tightens as the fit improves: a first fit off by more than the final
    # tolerance (a strong vignette under the quadratic) must not shut out the background it is
    # wrong about.
    for tolerance in _BACKLIGHT_TOLERANCES:
        span = np.maximum(surface - dark_level, 1.0)
        bright = usable & (np.abs(surface - smoothed) / span < tolerance)
        if bright.sum() < 3 * design.shape[1]:
            return None
        coefficients, *_ = np.linalg.lstsq(design[bright], smoothed[bright], rcond=None)
        surface = design @ coefficients
    height, width = gray.shape
    # The surface on a coarse grid, resized: a cubic is smooth on the grid's scale.
    step = 8
    grid_u = np.arange(0, width + step, step, dtype=float)
    grid_v = np.arange(0, height + step, step, dtype=float)
    uu, vv = np.meshgrid(grid_u, grid_v)
    coarse = (_cubic_terms(uu, vv, region.box) @ coefficients).astype(np.float32)
    full = cv2.resize(
        coarse,
        (grid_u.size * step, grid_v.size * step),
        interpolation=cv2.INTER_LINEAR,
    )
    return np.minimum(full[:height, :width], np.float32(255.0))


def _run_centroids(t0: float, rows: NDArray[np.float64]) -> NDArray[np.float64]:
    """Per section ``(centroid, summed darkness, half-width)`` (px) of the dark run at its
    middle, or the nearest one (``cilia._cilia.vision_dark_run_centroids``,
    ``rust/vision_kernels.rs``; ``tests/python/test_smear.py`` keeps the NumPy version as the
    reference)."""
    return _cilia.vision_dark_run_centroids(
        np.ascontiguousarray(rows, dtype=np.float64),
        t0,
        _PROFILE_STEP,
        0.0,
        _RUN_LEVEL,
        round(_RUN_MARGIN / _PROFILE_STEP),
    )


def smeared_centreline(
    gray: NDArray[np.uint8],
    offset: NDArray[np.float64],
    region: AnalysisRegion,
    calibration: Calibration,
    settings: ExtractionSettings,
    margin: float,
    stop: float,
    support: NDArray[np.uint8] | None = None,
) -> SmearedCentreline | None:
    """The exposure-averaged centreline of a (motion-blurred) frame's crop.

    Parameters
    ----------
    gray : ndarray of uint8, shape (H, W) [grey level]
        The analysed crop of the frame.
    offset : ndarray, shape (2,) [px]
        The crop's ``(u, v)`` in the camera image.
    region : AnalysisRegion
        The crop's analysis region (its backlight samples and front mask).
    calibration : Calibration
        Scale, base pose, lengths and diameter.
    settings : ExtractionSettings
        ``min_contrast`` applies to backlight minus the dark level.
    margin : float [m]
        The march starts this far in front of the base face.
    stop : float [m]
        It ends at this arclength (short of the tip, where the sections cross the fan of the
        smeared tip ends and their centroids run off toward the lagging ones).
    support : ndarray of uint8, shape (H, W), optional
        Non-zero on the holder or substrate (dark, behind the face, connected to the base):
        excluded. ``None`` (default): nothing excluded.

    Returns
    -------
    SmearedCentreline or None
        ``None`` when there is no backlight to fit or no dark cilium at the base.
    """
    smooth = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), _SMOOTHING)
    # What is dark behind the face and connected to the base (holder, substrate) is not the
    # cilium; the support's fill reaches the band in front of the face where its blurred rim
    # is (cilia.vision.region). The rest behind the face stays: a curled cilium's tip may
    # reach there.
    keep = np.ones_like(smooth)
    if support is not None:
        keep[support > 0] = 0.0
    scale = calibration.scale
    diameter = calibration.diameter * scale
    # The dark level: the grey of the cilium's middle half near the base, where it hardly
    # moves (the first tenth of L1). The darkness divides by backlight minus it per pixel, so a
    # vignette's dim corners are not read as a thinner cilium.
    base_s = np.linspace(margin, margin + 0.1 * calibration.lengths[0], 8)
    centre = np.stack([np.zeros_like(base_s), base_s], axis=1)
    probe = _Profiles(smooth, calibration, offset)
    _, rows = probe.sample(centre, np.tile([1.0, 0.0], (base_s.size, 1)), 0.25 * diameter)
    if not np.isfinite(rows).all():
        return None
    dark_level = float(np.median(rows))
    backlight = _backlight(smooth, gray, region, dark_level, keep)
    if backlight is None:
        return None
    span = backlight - np.float32(dark_level)
    contrast = float(
        np.median(
            span[
                np.clip(region.samples[:, 1], 0, span.shape[0] - 1),
                np.clip(region.samples[:, 0], 0, span.shape[1] - 1),
            ]
        )
    )
    if not contrast >= max(settings.min_contrast, 1.0):
        return None
    # (B - I) / (B - C), with OpenCV's vector arithmetic (a frame's worth of float32 pixels).
    darkness = cv2.divide(cv2.subtract(backlight, smooth), cv2.max(span, float(0.5 * contrast)))
    if support is not None:
        darkness = cv2.multiply(darkness, keep)
    profiles = _Profiles(darkness, calibration, offset)

    # March from the base.
    step = _MARCH_STEP / scale
    count = max(math.ceil((stop - margin) / step) + 1, 0)
    points = np.full((count, 2), math.nan)
    widths = np.full(count, math.nan)
    s = margin + step * np.arange(count)
    point = np.array([0.0, margin])
    heading = 0.0  # from +y toward +x (DESIGN.md §8)
    reach = 1.0 * diameter
    widest = reach
    last = -1
    gap = 0
    for k in range(count):
        normal = np.array([[math.cos(heading), -math.sin(heading)]])
        t0, row = profiles.sample(point[None, :], normal, reach)
        centroid, mass, half = _run_centroids(t0, row)[0]
        if (
            math.isfinite(centroid)
            and _WIDTH_RANGE[0] * diameter <= mass <= _WIDTH_RANGE[1] * diameter
            and abs(centroid) <= _MAX_STEP_OFFSET * diameter
        ):
            gap = 0
            point = point + (centroid / scale) * normal[0]
            points[k], widths[k] = point, mass / scale
            last = k
            # Heading from a line through the last _HEADING_POINTS centroids: one centroid's
            # jitter over a short chord would swing the next section.
            steps = np.arange(max(k + 1 - _HEADING_POINTS, 0), k + 1)
            steps = steps[np.isfinite(points[steps, 0])]  # not the skipped sections
            if steps.size >= 3:
                heading = _heading(steps, points[steps])
            reach = max(diameter, 1.5 * half + _RUN_MARGIN + 2.0)
            widest = max(widest, reach)
        else:
            # A section that holds more than one cilium's darkness (a particle touching the
            # smear) or none, or whose centroid is far off the prediction (the section ran
            # along a fan of smeared tip ends): skipped, the march goes on along its heading
            # for up to _MAX_GAP diameters.
            gap += 1
            if gap * _MARCH_STEP > _MAX_GAP * diameter or last < 0:
                break
        point = point + step * np.array([math.sin(heading), math.cos(heading)])
    if last < 4:
        return None
    found = np.isfinite(points[: last + 1, 0])
    points, widths, s = points[: last + 1][found], widths[: last + 1][found], s[: last + 1][found]
    length = _length_from_mass(darkness, calibration, offset, margin)
    return SmearedCentreline(points, s, widths, length, profiles, widest)


def _heading(steps: NDArray[np.intp], points: NDArray[np.float64]) -> float:
    """Tangent angle (rad, from +y toward +x) of the least-squares line through ``points``
    (model frame) against their march step numbers ``steps`` (at least 2 distinct).

    A line, not a quadratic: a quadratic's slope at its last point amplifies the centroids'
    jitter, and the march then zig-zags and runs off along a wide smear. A line through the
    last 16 px lags a curving cilium by a few degrees, which tilts the next section a little
    and moves its centroid not at all; the passes along the fitted arcs' normals follow.
    """
    sigma = steps - steps.mean()
    velocity = (sigma @ points) / float(sigma @ sigma)
    return math.atan2(float(velocity[0]), float(velocity[1]))


def _length_from_mass(
    darkness: NDArray[np.float32],
    calibration: Calibration,
    offset: NDArray[np.float64],
    start: float,
) -> float:
    """The cilium's length ``L1 + L2`` from its darkness: whatever the motion, the summed
    darkness is the silhouette's area, ``D (L - start) + cap`` beyond the line ``start`` (m) in
    front of the face (a round cap is ``pi D^2 / 8``, a flat end none). Summed over the dark
    region connected to the cilium's foot (a particle elsewhere is not counted), widened by the
    optical blur's tails; NaN when the foot is not dark."""
    height, width = darkness.shape
    # The foot's strip up to `start` is left out (where the holder's rim is), the cilium's part
    # of it counted as D start; beside the foot, a curled cilium may reach behind the face.
    holder = calibration.holder_zone
    tilt = math.radians(calibration.face_tilt)
    along = np.array([math.cos(tilt), math.sin(tilt)])  # the face line (model frame)
    above = np.array([-math.sin(tilt), math.cos(tilt)])
    # A substrate across the frame has no finite holder: the strip then spans the reach.
    depth = calibration.total_length + calibration.diameter
    half = min(holder + start, depth)
    corners = np.array(
        [
            a * along + h * above
            for a, h in ((-half, -depth), (half, -depth), (half, start), (-half, start))
        ]
    )
    # Corners to 1/16 px (OpenCV's fixed-point `shift`): the strip's edge is not rounded to a
    # pixel, which would move the length by up to half a pixel times the diameter.
    polygon = np.rint(16.0 * (calibration.to_image(corners) - offset)).astype(np.int32)
    excluded = np.zeros((height, width), dtype=np.uint8)
    cv2.fillConvexPoly(excluded, polygon, 1, lineType=cv2.LINE_8, shift=4)
    ahead = excluded == 0
    dark = ((darkness > _RUN_LEVEL) & ahead).astype(np.uint8)
    foot = calibration.to_image(np.array([0.0, start + 0.25 * calibration.diameter])) - offset
    fu, fv = round(foot[0]), round(foot[1])
    if not (0 <= fu < width and 0 <= fv < height) or not dark[fv, fu]:
        return math.nan
    _, labels = cv2.connectedComponents(dark, connectivity=8)
    body = (labels == labels[fv, fu]).astype(np.uint8)
    body = cv2.dilate(body, _disc(math.ceil(_RUN_MARGIN)))
    area = float(darkness[(body > 0) & ahead].sum())  # px^2
    scale = calibration.scale
    diameter = calibration.diameter * scale
    cap = math.pi * diameter * diameter / 8.0 if calibration.tip == "round" else 0.0
    return start + (area - cap) / diameter / scale


def _two_arcs(
    q: NDArray[np.float64], lengths: tuple[float, float], s: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Points (m) and tangent angles (rad, from +y toward +x) of the two-arc centreline at
    arclengths ``s`` (DESIGN.md §3; past ``L1 + L2`` the second arc goes on)."""
    length1 = lengths[0]
    first = np.minimum(s, length1)
    second = np.maximum(s - length1, 0.0)
    t1 = q[0] * first
    # The first arc from the base, then the second from its end pose.
    x = first * pcc.versine_over_t(t1)
    y = first * pcc.sin_over_t(t1)
    angle1 = q[0] * length1
    t2 = q[1] * second
    lateral = second * pcc.versine_over_t(t2)
    along = second * pcc.sin_over_t(t2)
    sin_a, cos_a = math.sin(angle1), math.cos(angle1)
    x = np.where(s > length1, x + lateral * cos_a + along * sin_a, x)
    y = np.where(s > length1, y - lateral * sin_a + along * cos_a, y)
    heading = np.where(s > length1, angle1 + t2, t1)
    return np.stack([x, y], axis=1), heading


def measure_smeared(
    gray: NDArray[np.uint8],
    offset: NDArray[np.float64],
    region: AnalysisRegion,
    calibration: Calibration,
    settings: ExtractionSettings,
    margin: float,
    tip_margin: float,
    support: NDArray[np.uint8] | None = None,
) -> SmearedFit | None:
    """A motion-blurred frame measured from its darkness centroids, refined along the fitted
    arcs' normals; ``None`` when no centreline is found or it fails the outline measurement's
    own checks (its length against ``settings.length_tolerance``, its fit against
    ``max_residual``, ``min_points``) or its mean chord is not the diameter (two objects, a
    particle on it)."""
    stop = calibration.total_length - tip_margin
    line = smeared_centreline(gray, offset, region, calibration, settings, margin, stop, support)
    # The centreline must reach the tip's margin: a march that ended early (lost in a fan, at a
    # particle) leaves segment 2 to a few points near the junction.
    if line is None or not math.isfinite(line.length) or line.s[-1] < stop - calibration.diameter:
        return None
    length_ratio = line.length / calibration.total_length
    if abs(length_ratio - 1.0) > settings.length_tolerance:
        return None
    lengths = calibration.lengths
    q, rms, counts = fit_segments(line.xy, line.s, lengths, settings, tip_margin=tip_margin)
    if not np.all(np.isfinite(q)):
        return None
    limit = 0.05 * calibration.diameter if settings.max_residual is None else settings.max_residual
    # All sections first; when the arcs are then far from them, again without the fan's
    # sections at the tip (a thin cilium's or a flat tip's fan can run the last sections off).
    for trim in (False, True):
        refined = _refine(q, line, calibration, settings, margin, tip_margin, trim)
        if refined is None:
            continue
        fit_q, rms, counts, fitted, outline = refined
        if min(counts) < settings.min_points or np.any(rms > limit):
            continue
        body = fitted.width[fitted.s <= fitted.length - calibration.diameter]
        if body.size == 0 or abs(float(np.median(body)) / calibration.diameter - 1.0) > 0.15:
            return None
        return SmearedFit(fit_q, rms, counts, length_ratio, fitted, outline)
    return None


def _refine(
    q: NDArray[np.float64],
    line: SmearedCentreline,
    calibration: Calibration,
    settings: ExtractionSettings,
    margin: float,
    tip_margin: float,
    trim: bool,
) -> (
    tuple[
        NDArray[np.float64],
        NDArray[np.float64],
        tuple[int, int],
        SmearedCentreline,
        NDArray[np.float64],
    ]
    | None
):
    """``_PASSES`` passes of sections along the normals of the arcs ``q``, each refitting them:
    ``(q, rms, counts, centreline, outline)``, or ``None`` when a fit fails. With ``trim`` the
    sections nearest the tip that are far off the arcs are left out."""
    lengths = calibration.lengths
    scale = calibration.scale
    diameter = calibration.diameter * scale
    s = np.arange(margin, min(float(line.s[-1]), line.length), _SECTION_STEP / scale)
    sides = None
    for _ in range(_PASSES):
        centre, heading = _two_arcs(q, lengths, s)
        normal = np.stack([np.cos(heading), -np.sin(heading)], axis=1)
        t0, rows = line.profiles.sample(centre, normal, line.reach)
        found = _run_centroids(t0, rows)
        ok = (
            np.isfinite(found[:, 0])
            & (found[:, 1] >= _WIDTH_RANGE[0] * diameter)
            & (found[:, 1] <= _WIDTH_RANGE[1] * diameter)
        )
        if trim and ok.any():
            # From the tip back to the first section that is near the arcs (the body's
            # sections all stay).
            distance = np.abs(found[:, 0])
            limit_px = max(_OUTLIER_FACTOR * float(np.median(distance[ok])), 1.0)
            kept = np.flatnonzero(ok)
            end = kept.size
            while end > 0 and distance[kept[end - 1]] > limit_px:
                end -= 1
            ok[kept[end:]] = False
        xy = centre[ok] + (found[ok, 0] / scale)[:, None] * normal[ok]
        q, rms, counts = fit_segments(xy, s[ok], lengths, settings, tip_margin=tip_margin)
        if not np.all(np.isfinite(q)):
            return None
        widths = found[ok, 1] / scale
        line = SmearedCentreline(xy, s[ok], widths, line.length, line.profiles, line.reach)
        # The swept region's sides: each dark run's ends (with the tails) on its section.
        extent = (found[ok, 2:3] + _RUN_MARGIN) / scale
        sides = (centre[ok] + (found[ok, 0:1] / scale) * normal[ok], normal[ok] * extent)
    if sides is None:
        return None
    middle, across = sides
    outline = np.concatenate([middle + across, (middle - across)[::-1]])
    return q, rms, counts, line, outline
