"""The per-frame kernels moved to the extension (``rust/vision_kernels.rs``) against the NumPy,
SciPy and cKDTree code they replaced, kept here as the reference.

``refine_outline`` (sub-pixel edges), ``pair_edges`` (edge pairing), the two-arc pose fit with
its joint refinement (``fit_segments``, ``_fit_joint``) and the backlight samples' two-class
threshold and the backlight fit (``region._otsu_of_values``, ``backlight.fit_backlight``,
``region.threshold_surface``; with ``region._median`` and ``centerline.longest_run_indices``,
NumPy rewrites) must give the reference's results: bit for bit where the reference's arithmetic
is elementwise (the edges, the pairing, the Otsu level), to rounding where NumPy sums with BLAS
or solves with LAPACK in another order (the fits and the surface's level: 1e-12 relative; the
threshold image itself, whole grey levels, identical). They are
compared on the inputs the real pipeline hands them, frame after frame of rendered videos
(the shipped scene, a tilted camera with uneven drifting light, the live tracker's windows),
on awkward synthetic inputs, and end to end: ``measure_frame`` with the reference functions
patched in gives the same measurement as with the extension's.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest
from scipy.ndimage import gaussian_filter1d
from scipy.spatial import cKDTree

import cilia
from cilia import pcc, render, video
from cilia.vision import centerline, fits, measurement, region, segmentation

# -- the reference implementations (the NumPy code before rust/vision_kernels.rs) --------------

_EDGE_OFFSETS = np.arange(-3.0, 3.01, 0.5, dtype=np.float32)


def reference_refine_outline(raw, gray, level, settings, *, local=False):
    smooth = max(settings.contour_smoothing, 0.0)
    outline = gaussian_filter1d(raw, smooth, axis=0, mode="wrap") if smooth > 0 else raw.copy()
    tangent = np.gradient(gaussian_filter1d(raw, max(3.0, smooth), axis=0, mode="wrap"), axis=0)
    tangent /= np.maximum(np.hypot(tangent[:, 0], tangent[:, 1]), 1e-12)[:, None]
    area = 0.5 * float(
        np.sum(raw[:, 0] * np.roll(raw[:, 1], -1) - np.roll(raw[:, 0], -1) * raw[:, 1])
    )
    normal = np.stack([tangent[:, 1], -tangent[:, 0]], axis=1) * (1.0 if area > 0 else -1.0)
    map_u = (outline[:, 0:1] + normal[:, 0:1] * _EDGE_OFFSETS).astype(np.float32)
    map_v = (outline[:, 1:2] + normal[:, 1:2] * _EDGE_OFFSETS).astype(np.float32)
    samples = cv2.remap(
        gray, map_u, map_v, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    ).astype(np.float32)
    threshold = np.float32(level + 0.5)
    if local:
        inside = samples[:, :2].mean(axis=1)
        outside = samples[:, -2:].mean(axis=1)
        half = gaussian_filter1d(0.5 * (inside + outside), 3.0, mode="wrap")
        contrast_here = gaussian_filter1d(outside - inside, 3.0, mode="wrap")
        threshold = np.where(contrast_here >= settings.min_contrast, half, threshold)
        threshold = threshold.astype(np.float32)[:, None]
    crossing = (samples[:, :-1] <= threshold) & (samples[:, 1:] > threshold)
    centre = (len(_EDGE_OFFSETS) - 2) / 2.0
    rank = np.where(crossing, np.abs(np.arange(len(_EDGE_OFFSETS) - 1) - centre), np.inf)
    k = np.argmin(rank, axis=1)
    found = np.isfinite(rank[np.arange(k.size), k])
    before = samples[np.arange(k.size), k]
    after = samples[np.arange(k.size), k + 1]
    level_here = threshold[:, 0] if np.ndim(threshold) == 2 else threshold
    fraction = (level_here - before) / np.maximum(after - before, 1e-6)
    shift = _EDGE_OFFSETS[k] + fraction * (_EDGE_OFFSETS[1] - _EDGE_OFFSETS[0])
    shift = np.where(found, shift, 0.0)
    contrast = float(np.percentile(samples[:, -1] - samples[:, 0], 75))
    return outline + normal * shift[:, None], contrast


def reference_pair_edges(edge, edge_length, other, other_length):
    _, nearest = cKDTree(other, balanced_tree=False).query(edge)
    last = other.shape[0] - 1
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


def reference_arc_end(origin, angle, kappa, length):
    t = kappa * length
    lateral = length * float(pcc.versine_over_t(t))
    along = length * float(pcc.sin_over_t(t))
    sin_a, cos_a = math.sin(angle), math.cos(angle)
    end = origin + np.array([lateral * cos_a + along * sin_a, -lateral * sin_a + along * cos_a])
    return end, angle + t


def reference_fit_joint(first, second, q, length1, iterations=2):
    def second_residual(q1, q2):
        end, angle = reference_arc_end(np.zeros(2), 0.0, q1, length1)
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


def reference_fit_segments(xy, s, lengths, settings=None, *, tip_margin):
    settings = settings or video.ExtractionSettings()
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
        q[0], rms[0] = fits.fit_arc_with_pose(xy[first], (0.0, 0.0), 0.0)
        end, angle = reference_arc_end(np.zeros(2), 0.0, q[0], length1)
        q[1], rms[1] = fits.fit_arc_with_pose(xy[second], end, angle)
        if settings.joint and np.all(np.isfinite(q)):
            q, rms = reference_fit_joint(xy[first], xy[second], q, length1)
    else:
        q[0], rms[0] = fits.fit_circle_hyper(xy[first])
        q[1], rms[1] = fits.fit_circle_hyper(xy[second])
    return q, rms, counts


def reference_otsu_of_values(values):
    bins = np.clip(values, 0, 255).astype(np.int64)
    histogram = np.bincount(bins, minlength=256).astype(np.float64)
    level = region._otsu_of_histogram(histogram) or 0.0
    count = np.cumsum(histogram)
    mass = np.cumsum(np.bincount(bins, weights=values, minlength=256))
    for _ in range(4):
        k = min(max(math.floor(level), 0), 255)
        below, above = count[k], count[-1] - count[k]
        if below <= 0 or above <= 0:
            break
        level = 0.5 * (mass[k] / below + (mass[-1] - mass[k]) / above)
    return float(level)


def reference_fit_backlight(values, design, bright, iterations, upper=math.inf):
    coefficients = None
    for _ in range(iterations):
        if bright.sum() < 12:
            break
        rows = design[bright]
        try:
            coefficients = np.linalg.solve(rows.T @ rows, rows.T @ values[bright])
        except np.linalg.LinAlgError:
            break
        fitted = design @ coefficients
        bright = (values > 0.8 * fitted) & (values < upper * fitted)
    return coefficients


def reference_threshold_surface(gray, region_):
    values = gray[region_.samples[:, 1], region_.samples[:, 0]].astype(np.float64)
    if values.size < 12 or values.max() - values.min() < 1.0:
        return None
    coefficients = reference_fit_backlight(
        values, region_.design, values > reference_otsu_of_values(values), 2
    )
    if coefficients is None:
        return None
    surface = region_.design @ coefficients
    if not np.all(surface > 0.0):
        return None
    ratio = values / surface
    cut = reference_otsu_of_values(np.clip(ratio * 128.0, 0.0, 255.0)) / 128.0
    coarse = np.tensordot(coefficients, region_.coarse, axes=1) * cut
    height, width = gray.shape
    image = cv2.resize(
        np.clip(np.rint(coarse), 0.0, 255.0).astype(np.uint8),
        (width, height),
        interpolation=cv2.INTER_LINEAR,
    )
    return image, float(np.median(coarse))


# -- comparisons ---------------------------------------------------------------------------------

RTOL = 1e-12


def assert_close(new, old, rtol=RTOL, atol=0.0):
    new, old = np.asarray(new, dtype=float), np.asarray(old, dtype=float)
    assert new.shape == old.shape
    assert np.array_equal(np.isnan(new), np.isnan(old))
    finite = np.isfinite(old)
    scale = np.max(np.abs(old[finite])) if finite.any() else 0.0
    np.testing.assert_allclose(new[finite], old[finite], rtol=0.0, atol=rtol * scale + atol)


class Recorder:
    """Wraps the pipeline's kernel functions: each call also runs the reference on the same
    arguments and checks the two agree (bit for bit, or to RTOL for the fits)."""

    def __init__(self) -> None:
        self.calls = {"refine": 0, "pair": 0, "fit": 0, "surface": 0}

    def surface(self, gray, region_):
        new = region.threshold_surface(gray, region_)
        old = reference_threshold_surface(gray, region_)
        assert (new is None) == (old is None)
        if new is not None:
            np.testing.assert_array_equal(new[0], old[0])
            assert_close(new[1], old[1])
        self.calls["surface"] += 1
        return new

    def refine(self, raw, gray, level, settings, *, local=False):
        new = segmentation.refine_outline(raw, gray, level, settings, local=local)
        old = reference_refine_outline(raw, gray, level, settings, local=local)
        np.testing.assert_array_equal(new[0], old[0])
        assert new[1] == old[1]
        self.calls["refine"] += 1
        return new

    def pair(self, edge, edge_length, other, other_length):
        new = centerline.pair_edges(edge, edge_length, other, other_length)
        old = reference_pair_edges(edge, edge_length, other, other_length)
        for a, b in zip(new, old, strict=True):
            np.testing.assert_array_equal(a, b)
        self.calls["pair"] += 1
        return new

    def fit(self, xy, s, lengths, settings=None, *, tip_margin):
        new = fits.fit_segments(xy, s, lengths, settings, tip_margin=tip_margin)
        old = reference_fit_segments(xy, s, lengths, settings, tip_margin=tip_margin)
        assert_close(new[0], old[0])
        assert_close(new[1], old[1])
        assert new[2] == old[2]
        self.calls["fit"] += 1
        return new


def rendered(scene: render.Scene, frames: int, seed: int = 3):
    """Frames of the realistic beat rendered in memory (no codec), and the scene's
    calibration."""
    times = np.arange(frames) / 25.0 + 0.2
    q = render.realistic_trajectory(times, cilia.Trapezoid(delay=0.37))
    rng = np.random.default_rng(seed)
    images = [scene.image(qk, rng=rng, time=t) for qk, t in zip(q, times, strict=True)]
    return images, scene.calibration()


@pytest.fixture(scope="module")
def shipped():
    return rendered(render.Scene(), 40)


@pytest.fixture(scope="module")
def tilted():
    scene = render.Scene(
        homography=render.perspective(8.0, "u"),
        vignette=0.6,
        gradient=0.3,
        drift=0.3,
        drift_period=2.0,
    )
    return rendered(scene, 30, seed=5)


SETTINGS = [
    video.ExtractionSettings(),
    video.ExtractionSettings(edge_level="global", illumination="even", joint=False),
    video.ExtractionSettings(contour_smoothing=0.0, presmooth=0.0, min_contrast=31.7),
    video.ExtractionSettings(contour_smoothing=4.2, threshold=110),
]


@pytest.mark.parametrize("which", ["shipped", "tilted"])
@pytest.mark.parametrize("settings", SETTINGS, ids=["default", "v0.1", "unsmoothed", "smooth"])
def test_kernels_agree_on_rendered_frames(which, settings, request, monkeypatch):
    images, calibration = request.getfixturevalue(which)
    recorder = Recorder()
    monkeypatch.setattr(measurement, "refine_outline", recorder.refine)
    monkeypatch.setattr(measurement, "pair_edges", recorder.pair)
    monkeypatch.setattr(measurement, "fit_segments", recorder.fit)
    monkeypatch.setattr(measurement, "threshold_surface", recorder.surface)
    measured = [video.measure_frame(image, calibration, settings) for image in images]
    assert sum(m.ok for m in measured) >= 0.5 * len(images)
    assert recorder.calls["refine"] == len(images)
    assert recorder.calls["pair"] == 2 * recorder.calls["fit"] >= len(images)
    uneven = settings.threshold is None and settings.illumination == "uneven"
    assert recorder.calls["surface"] == (len(images) if uneven else 0)


def test_measure_frame_unchanged_end_to_end(shipped, tilted, monkeypatch):
    """The whole measurement with the reference kernels patched in equals the extension's."""
    cases = [(image, shipped[1]) for image in shipped[0][::3]]
    cases += [(image, tilted[1]) for image in tilted[0][::3]]
    new = [video.measure_frame(image, cal, keep_geometry=True) for image, cal in cases]
    monkeypatch.setattr(measurement, "refine_outline", reference_refine_outline)
    monkeypatch.setattr(measurement, "pair_edges", reference_pair_edges)
    monkeypatch.setattr(measurement, "fit_segments", reference_fit_segments)
    monkeypatch.setattr(region, "_otsu_of_values", reference_otsu_of_values)
    monkeypatch.setattr(measurement, "threshold_surface", reference_threshold_surface)
    monkeypatch.setattr(
        measurement,
        "longest_run_indices",
        lambda keep: (
            None
            if (run := centerline.longest_run(np.arange(keep.size, dtype=float)[:, None], keep))
            is None
            else run[:, 0].astype(int)
        ),
    )
    old = [video.measure_frame(image, cal, keep_geometry=True) for image, cal in cases]
    for a, b in zip(new, old, strict=True):
        assert_close(a.threshold, b.threshold)
    for a, b in zip(new, old, strict=True):
        assert a.flags == b.flags
        assert a.points == b.points
        assert_close(a.q, b.q)
        assert_close(a.rms, b.rms)
        assert a.length_ratio == b.length_ratio
        np.testing.assert_array_equal(a.outline, b.outline)
        np.testing.assert_array_equal(a.centerline, b.centerline)


def test_tracker_windows_agree(shipped, monkeypatch):
    """The live tracker's windowed frames (fixed threshold, cropped regions) as well."""
    recorder = Recorder()
    monkeypatch.setattr(measurement, "refine_outline", recorder.refine)
    monkeypatch.setattr(measurement, "pair_edges", recorder.pair)
    monkeypatch.setattr(measurement, "fit_segments", recorder.fit)
    tracker = video.Tracker(shipped[1])
    results = [tracker.update(image, k / 25.0) for k, image in enumerate(shipped[0])]
    assert tracker.stats.windowed >= 30
    assert all(r.ok for r in results)


# -- awkward inputs ------------------------------------------------------------------------------


def blob(n: int, clockwise: bool = False, seed: int = 0):
    """A dark ellipse on a bright noisy image and its pixel outline (OpenCV's, or a coarse
    polygon of ``n`` points), optionally traversed the other way."""
    rng = np.random.default_rng(seed)
    image = np.full((80, 100), 200.0)
    cv2.ellipse(image, (50, 40), (30, 12), 17.0, 0, 360, 40.0, -1)
    image = cv2.GaussianBlur(image, (7, 7), 1.5) + rng.normal(0.0, 4.0, image.shape)
    gray = np.clip(image, 0, 255).astype(np.uint8)
    angles = np.linspace(0.0, 2.0 * math.pi, n, endpoint=False)
    raw = np.stack([50 + 30 * np.cos(angles), 40 + 12 * np.sin(angles)], axis=1).round()
    return gray, (raw[::-1].copy() if clockwise else raw)


@pytest.mark.parametrize("n", [5, 11, 16, 64, 400])
@pytest.mark.parametrize("clockwise", [False, True])
@pytest.mark.parametrize("local", [False, True])
@pytest.mark.parametrize("smoothing", [0.0, 1.5, 3.7])
def test_refine_outline_awkward(n, clockwise, local, smoothing):
    gray, raw = blob(n, clockwise)
    settings = video.ExtractionSettings(contour_smoothing=smoothing, min_contrast=97.3)
    new = segmentation.refine_outline(raw, gray, 117.4, settings, local=local)
    old = reference_refine_outline(raw, gray, 117.4, settings, local=local)
    np.testing.assert_array_equal(new[0], old[0])
    assert new[1] == old[1]
    # A uniform image: no crossing anywhere, every point stays on the smoothed outline.
    flat = np.full_like(gray, 90)
    new = segmentation.refine_outline(raw, flat, 117.4, settings, local=local)
    old = reference_refine_outline(raw, flat, 117.4, settings, local=local)
    np.testing.assert_array_equal(new[0], old[0])
    assert new[1] == old[1] == 0.0


def test_refine_outline_takes_views():
    """Non-contiguous and integer outlines are read as the NumPy code read them."""
    gray, raw = blob(64)
    settings = video.ExtractionSettings()
    wide = np.repeat(raw.astype(np.int32), 2, axis=1)[:, ::2]
    new = segmentation.refine_outline(wide, gray, 100.0, settings, local=True)
    old = reference_refine_outline(raw, gray, 100.0, settings, local=True)
    np.testing.assert_array_equal(new[0], old[0])


def test_gaussian_weights_are_scipys():
    for sigma in (0.5, 1.0, 1.5, 3.0, 3.7):
        x = np.zeros(61)
        x[30] = 1.0
        expected = gaussian_filter1d(x, sigma, mode="wrap")
        weights = segmentation.gaussian_weights(sigma)
        radius = weights.size // 2
        np.testing.assert_array_equal(expected[30 - radius : 31 + radius], weights[::-1])


@pytest.mark.parametrize("seed", range(6))
def test_pair_edges_awkward(seed):
    rng = np.random.default_rng(seed)
    # Two noisy, unevenly sampled edges of a bent strip, the other one longer; seed 3 with
    # repeated vertices (zero-length segments), seed 4 on a 1/8-px grid (equidistant vertices).
    s = np.sort(rng.uniform(0, 6, 80))
    edge = np.stack([np.sin(s) * 30, s * 40], axis=1) + rng.normal(0, 0.3, (80, 2))
    t = np.sort(rng.uniform(0, 6.5, 150))
    other = np.stack([np.sin(t) * 30 + 12, t * 40], axis=1) + rng.normal(0, 0.3, (150, 2))
    if seed == 3:
        other[40:45] = other[40]
    if seed == 4:
        edge, other = np.round(edge * 8.0) / 8.0, np.round(other * 8.0) / 8.0
    edge_length = centerline.cumulative_length(edge)
    other_length = centerline.cumulative_length(other)
    for args in [
        (edge, edge_length, other, other_length),
        (other, other_length, edge, edge_length),
        (edge[::2], edge_length[::2], other[::-1], other_length[::-1]),
        (edge, edge_length, other[:1], other_length[:1]),
        (edge, edge_length, other[:2], other_length[:2]),
    ]:
        new = centerline.pair_edges(*args)
        old = reference_pair_edges(*args)
        # Where several vertices are exactly the nearest (repeated or rounded points), cKDTree
        # and the kernel may name different ones: compare the rows with one nearest vertex.
        query, points = args[0], args[2]
        distance2 = ((query[:, None, :] - points[None, :, :]) ** 2).sum(axis=2)
        unique = (distance2 == distance2.min(axis=1, keepdims=True)).sum(axis=1) == 1
        assert unique.mean() > (0.5 if seed in (3, 4) else 0.999)
        for a, b in zip(new, old, strict=True):
            np.testing.assert_array_equal(a[unique], b[unique])


@pytest.mark.parametrize(
    "q", [(300.0, -200.0), (0.0, 0.0), (1e-9, -1e-9), (40.0, 0.5), (-420.0, 380.0)]
)
@pytest.mark.parametrize("joint", [False, True])
def test_fits_agree(q, joint):
    lengths = (3e-3, 5e-3)
    rng = np.random.default_rng(7)
    s = np.sort(rng.uniform(0.0, 8e-3, 300))
    xy = pcc.points(s, np.array(q), lengths) + rng.normal(0.0, 2e-6, (300, 2))
    settings = video.ExtractionSettings(joint=joint)
    new = fits.fit_segments(xy, s, lengths, settings, tip_margin=0.2e-3)
    old = reference_fit_segments(xy, s, lengths, settings, tip_margin=0.2e-3)
    assert_close(new[0], old[0])
    assert_close(new[1], old[1])
    assert new[2] == old[2]
    # From an arbitrary start and with other iteration counts (cilia.vision.refine's use).
    first, second = xy[s < 2.9e-3], xy[s > 3.1e-3]
    for iterations in (0, 1, 2, 5):
        start = np.array([q[0] + 25.0, q[1] - 40.0])
        a = fits._fit_joint(first, second, start, lengths[0], iterations)
        b = reference_fit_joint(first, second, start, lengths[0], iterations)
        assert_close(a[0], b[0], rtol=1e-11)
        assert_close(a[1], b[1], rtol=1e-10)


def test_fits_degenerate():
    lengths = (3e-3, 5e-3)
    settings = video.ExtractionSettings(min_points=3)
    # Points all at the base: g = 0, no fit (NaN), as before.
    xy = np.zeros((20, 2))
    s = np.linspace(0.2e-3, 7e-3, 20)
    new = fits.fit_segments(xy, s, lengths, settings, tip_margin=0.0)
    old = reference_fit_segments(xy, s, lengths, settings, tip_margin=0.0)
    assert_close(new[0], old[0])
    assert new[2] == old[2]
    assert np.all(np.isnan(new[0]))


def test_hyper_method_untouched():
    settings = dataclasses.replace(video.ExtractionSettings(), method="hyper")
    rng = np.random.default_rng(1)
    s = np.sort(rng.uniform(0.0, 8e-3, 200))
    xy = pcc.points(s, np.array([200.0, -100.0]), (3e-3, 5e-3)) + rng.normal(0, 1e-6, (200, 2))
    new = fits.fit_segments(xy, s, (3e-3, 5e-3), settings, tip_margin=0.2e-3)
    old = reference_fit_segments(xy, s, (3e-3, 5e-3), settings, tip_margin=0.2e-3)
    np.testing.assert_array_equal(new[0], old[0])


def test_longest_run_indices_is_longest_run():
    rng = np.random.default_rng(2)
    for n in (1, 2, 5, 17, 300):
        for p in (0.0, 0.05, 0.3, 0.7, 1.0):
            for _ in range(20):
                keep = rng.random(n) >= p
                run = centerline.longest_run(np.arange(n, dtype=float)[:, None], keep)
                index = centerline.longest_run_indices(keep)
                if run is None:
                    assert index is None
                else:
                    np.testing.assert_array_equal(index, run[:, 0].astype(int))


@pytest.mark.parametrize("seed", range(8))
def test_otsu_of_values_is_numpys(seed):
    rng = np.random.default_rng(seed)
    dark = rng.normal(50 + 10 * seed, 8, 40 * seed + 1)
    bright = rng.normal(180, 12, 900)
    cases = [
        np.concatenate([dark, bright]),
        np.clip(np.concatenate([dark, bright]), 0, 255).round(),
        bright,
        np.full(30, 12.0),
        rng.uniform(-20, 300, 500),
        np.array([3.0]),
    ]
    for values in cases:
        assert region._otsu_of_values(values) == reference_otsu_of_values(values)


KERNELS = [
    "vision_outline_normals",
    "vision_edge_crossings",
    "vision_pair_edges",
    "vision_fit_two_arcs",
    "vision_refine_two_arcs",
    "vision_otsu_of_values",
    "vision_fit_backlight",
    "vision_backlight_threshold",
]


@pytest.mark.parametrize("name", KERNELS)
def test_kernel_docstrings_state_units(name):
    """The extension's kernels carry numpydoc docstrings, every numeric parameter its unit (the
    project's rule, tests/python/test_docstrings.py), and name the parameters they take."""
    docscrape = pytest.importorskip("numpydoc.docscrape")
    import inspect
    import re

    from cilia import _cilia

    function = getattr(_cilia, name)
    doc = docscrape.NumpyDocString(function.__doc__)
    assert doc["Summary"]
    assert doc["Returns"]
    documented = [p.name for p in doc["Parameters"]]
    assert documented == list(inspect.signature(function).parameters)
    numeric = re.compile(r"\b(float|ndarray|array_like)\b")
    for parameter in doc["Parameters"]:
        if numeric.search(parameter.type) and not re.search(r"\bof (bool|int)\b", parameter.type):
            assert re.search(r"\[[^\[\]]+\]\s*$", parameter.type), (name, parameter.name)
        assert parameter.desc, (name, parameter.name)


@pytest.mark.parametrize("seed", range(6))
def test_fit_backlight_agrees(seed):
    from cilia.vision import backlight

    rng = np.random.default_rng(seed)
    box = (0, 0, 300, 200)
    u, v = rng.uniform(0, 300, 900), rng.uniform(0, 200, 900)
    design = backlight.quadratic_terms(u, v, box)
    light = design @ np.array([160.0, 12.0, -7.0, -25.0, 4.0, -18.0])
    values = light + rng.normal(0, 3, 900)
    values[rng.random(900) < 0.1] = 40.0  # dark: the cilium
    values[rng.random(900) < 0.05] *= 1.3  # brighter than the light: a support
    for iterations, upper in ((2, math.inf), (3, 1.1), (1, math.inf), (0, math.inf)):
        bright = values > 100.0
        new = backlight.fit_backlight(values, design, bright, iterations, upper)
        old = reference_fit_backlight(values, design, bright.copy(), iterations, upper)
        if old is None:
            assert new is None
        else:
            assert_close(new, old)
    # Too few bright samples, a singular design: no fit.
    few = np.zeros(900, dtype=bool)
    few[:11] = True
    assert backlight.fit_backlight(values, design, few, 2) is None
    flat = design.copy()
    flat[:, 1:] = 0.0
    assert backlight.fit_backlight(values, flat, values > 100.0, 2) is None
    assert reference_fit_backlight(values, flat, values > 100.0, 2) is None
