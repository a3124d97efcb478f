"""A motion-blurred cilium measured from its exposure-averaged darkness (cilia.vision.smear).

Asserted: the dark-run kernel is the NumPy computation it replaced; on sharp frames the
darkness measures what the outline measures; the summed darkness is the silhouette's area
whatever the motion (the length check); the centroids are the exposure-mean centreline, so a
40-ms exposure at 1 cycle/s is measured to the mid-exposure curvature within the second-order
term; what the darkness cannot confirm (no cilium, a second dark object across the smear, a
window that cuts it) is flagged, never measured; the switch and the summary say what ran.
"""

from __future__ import annotations

import dataclasses
import math

import cv2
import numpy as np
import pytest

import cilia
from cilia import render, video
from cilia.vision import smear
from cilia.vision.measurement import measure_frame
from cilia.vision.region import analysis_region
from cilia.vision.settings import ExtractionSettings

FPS = 25.0
SCHEDULE = cilia.Trapezoid(period=1.0, delay=0.37)  # 1 cycle/s


def curvatures(times, bending=1.92):
    return render.realistic_trajectory(times, SCHEDULE, bending=(bending, bending))


def exposure_frame(scene, index, exposure, rng=None, subframes=32, bending=1.92):
    """Frame ``index`` at 25 fps integrating ``exposure`` s around its time (the renderer's
    motion blur, through ``Scene._frame`` as ``render_video`` calls it)."""
    time = index / FPS
    if exposure == 0.0:
        subframes = 1
    times = time + exposure * ((np.arange(subframes) + 0.5) / subframes - 0.5)
    q = curvatures(np.maximum(times, 0.0), bending)
    noise = None
    if rng is not None and scene.noise > 0.0:
        width, height = scene.size
        noise = rng.standard_normal((height, width)).astype(np.float32)
    return scene._frame(q, times, noise, None)


def crop(image, calibration, settings=None):
    settings = settings or ExtractionSettings()
    margin = settings.base_margin + 3.0 * settings.contour_smoothing / calibration.scale
    region = analysis_region(calibration, image.shape[:2], 0.5 * margin * calibration.scale)
    x, y, w, h = region.box
    return image[y : y + h, x : x + w], np.array([x, y], float), region, margin


# ---------------------------------------------------------------------------------------------
# The kernel


def _run_centroid_reference(t, row, predicted, level, margin):
    """The NumPy version the Rust kernel replaced."""
    dark = row > level
    if not dark.any():
        return math.nan, 0.0, math.nan
    edges = np.diff(np.concatenate([[0], dark.astype(np.int8), [0]]))
    starts = np.flatnonzero(edges == 1)
    stops = np.flatnonzero(edges == -1)
    centres = 0.5 * (t[starts] + t[stops - 1])
    inside = (t[starts] <= predicted) & (t[stops - 1] >= predicted)
    if inside.any():
        pick = int(np.flatnonzero(inside)[0])
    else:
        pick = int(np.argmin(np.abs(centres - predicted)))
    low, high = starts[pick] - margin, stops[pick] + margin
    if low < 0 or high > row.size:
        return math.nan, math.nan, math.nan
    values = row[low:high]
    if not np.isfinite(values).all():
        return math.nan, math.nan, math.nan
    step = t[1] - t[0]
    mass = float(values.sum()) * step
    if not mass > 0.0:
        return math.nan, 0.0, math.nan
    return (
        float(values @ t[low:high]) * step / mass,
        mass,
        0.5 * (t[stops[pick] - 1] - t[starts[pick]]),
    )


def test_dark_run_centroids_are_the_numpy_computation():
    rng = np.random.default_rng(3)
    t0, step, count = -40.0, 0.5, 161
    t = t0 + step * np.arange(count)
    rows = []
    for _ in range(300):
        row = 0.01 * rng.standard_normal(count)
        for _ in range(rng.integers(0, 4)):
            middle, half = rng.uniform(-45, 45), rng.uniform(1, 25)
            row += np.clip(1.0 - np.abs(t - middle) / half, 0.0, None) * rng.uniform(0.2, 1.2)
        if rng.random() < 0.1:
            row[rng.integers(count)] = math.nan
        rows.append(row)
    rows = np.array(rows)
    for predicted in (0.0, 7.5, -20.0):
        got = cilia._cilia.vision_dark_run_centroids(rows, t0, step, predicted, 0.04, 8)
        want = np.array([_run_centroid_reference(t, r, predicted, 0.04, 8) for r in rows])
        np.testing.assert_array_equal(np.isnan(got), np.isnan(want))
        ok = np.isfinite(want)
        np.testing.assert_allclose(got[ok], want[ok], rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match="step"):
        cilia._cilia.vision_dark_run_centroids(rows, t0, 0.0, 0.0, 0.04, 8)


# ---------------------------------------------------------------------------------------------
# Sharp frames: the darkness measures what the outline measures


@pytest.mark.parametrize("q", [(0.0, 0.0), (300.0, -150.0), (636.0, 384.0), (-400.0, 200.0)])
def test_a_sharp_frame_measured_from_its_darkness_agrees_with_its_outline(q):
    scene = render.Scene()
    calibration = scene.calibration()
    image = scene.image(np.array(q), np.random.default_rng(1))
    outline = measure_frame(image, calibration)
    assert outline.ok
    assert not outline.smeared
    gray, offset, region, margin = crop(image, calibration)
    fit = smear.measure_smeared(
        gray, offset, region, calibration, ExtractionSettings(), margin, 0.5e-3
    )
    assert fit is not None
    # Within 0.1% of the default beat's range (640 / 384 1/m) of the truth and of the outline.
    span = np.array([640.0, 384.0])
    assert np.all(np.abs(fit.q - q) < 1e-3 * span)
    assert np.all(np.abs(fit.q - outline.q) < 1e-3 * span)
    assert abs(fit.length_ratio - 1.0) < 0.005
    widths = fit.centreline.width / calibration.diameter
    assert abs(float(np.median(widths)) - 1.0) < 0.01


# ---------------------------------------------------------------------------------------------
# The summed darkness is the silhouette's area whatever the motion


@pytest.mark.parametrize("exposure", [0.0, 0.01, 0.04])
def test_the_summed_darkness_is_the_silhouettes_area_whatever_the_motion(exposure):
    scene = render.Scene(noise=0.0)
    calibration = scene.calibration()
    settings = ExtractionSettings()
    for index in (11, 12, 24):  # the fastest frames of the rise and of the fall
        image = exposure_frame(scene, index, exposure)
        gray, offset, region, margin = crop(image, calibration)
        line = smear.smeared_centreline(
            gray, offset, region, calibration, settings, margin, calibration.total_length - 5e-4
        )
        assert line is not None
        # L1 + L2 = 8 mm to 1% (0.55% at worst: the fan's fastest edge darkens by less than
        # the run level), although the smear spans up to three diameters at the tip.
        assert abs(line.length / calibration.total_length - 1.0) < 0.01, (index, exposure)


def test_the_backlight_follows_a_vignette_and_ignores_the_smear():
    # The darkness needs the light under the smear to a fraction of a grey level: a cubic
    # refitted on the samples nothing darkens (the quadratic threshold surface would leave
    # several grey levels under a strong vignette times a gradient).
    scene = render.Scene(vignette=0.6, gradient=0.3, noise=0.0)
    calibration = scene.calibration()
    image = exposure_frame(scene, 12, 0.04)
    gray, _offset, region, _ = crop(image, calibration)
    smooth = cv2.GaussianBlur(gray.astype(np.float32), (0, 0), 1.5)
    backlight = smear._backlight(smooth, gray, region, scene.foreground, np.ones_like(smooth))
    x, y, w, h = region.box
    light = scene.lighting()[y : y + h, x : x + w]
    coverage = np.mean(
        [scene.coverage(q) for q in curvatures(12 / FPS + 0.04 * (np.arange(8) / 8 - 0.5))],
        axis=0,
    )[y : y + h, x : x + w]
    near = cv2.dilate((coverage > 0).astype(np.uint8), np.ones((41, 41), np.uint8)) > 0
    error = np.abs(backlight - light)[near]
    # Grey levels, under the cilium and its smear: 1.1 measured, 0.7% of the contrast.
    assert np.percentile(error, 95) < 1.5


# ---------------------------------------------------------------------------------------------
# A full-exposure frame at 1 cycle/s


def test_a_full_exposure_is_measured_to_the_mid_exposure_curvature():
    # The whole 40-ms frame period open: the frames of the rise and fall, which the outline
    # rejects (its smeared tip has no one edge), are measured from their darkness.
    scene = render.Scene()
    calibration = scene.calibration()
    rng = np.random.default_rng(5)
    truth = curvatures(np.arange(9, 28) / FPS)
    span = np.array([636.0, 384.0])  # the beat's range
    plain = ExtractionSettings(motion_blur=False)
    errors, rejected = [], 0
    for k, index in enumerate(range(9, 28)):
        image = exposure_frame(scene, index, 0.04, rng)
        rejected += not measure_frame(image, calibration, plain).ok
        measured = measure_frame(image, calibration)
        assert measured.ok, (index, measured.flags)
        errors.append((measured.q - truth[k]) / span)
    errors = np.array(errors)
    assert rejected >= 5  # without the darkness the fast frames are lost
    # The exposure-mean and the mid-exposure curvature differ by q'' T^2 / 24: up to 1.2% of
    # the range here; RMS 0.3% / 0.6% measured.
    assert np.all(np.sqrt(np.mean(errors**2, axis=0)) < 0.01)
    assert np.all(np.abs(errors) < 0.03)


def test_motion_blur_off_keeps_the_outline_and_its_flags():
    scene = render.Scene()
    calibration = scene.calibration()
    image = exposure_frame(scene, 11, 0.04, np.random.default_rng(2))
    on = measure_frame(image, calibration, keep_geometry=True)
    off = measure_frame(image, calibration, ExtractionSettings(motion_blur=False))
    assert on.ok
    assert on.smeared
    assert not off.ok
    assert off.flags & (video.FrameFlag.LENGTH | video.FrameFlag.POOR_FIT)
    # The geometry of a smeared frame: its centroids, and the swept region as its outline.
    assert on.centerline is not None
    assert on.outline is not None
    assert on.outline.shape[0] == 2 * on.centerline.shape[0]
    with pytest.raises(ValueError, match="motion_blur"):
        ExtractionSettings(motion_blur="yes")


# ---------------------------------------------------------------------------------------------
# What the darkness cannot confirm is flagged


def test_a_frame_without_a_cilium_is_not_measured_from_darkness():
    scene = render.Scene()
    calibration = scene.calibration()
    light = np.clip(np.rint(scene.lighting()), 0, 255).astype(np.uint8)
    gray, offset, region, margin = crop(light, calibration)
    assert (
        smear.smeared_centreline(
            gray, offset, region, calibration, ExtractionSettings(), margin, 7.5e-3
        )
        is None
    )
    assert not measure_frame(light, calibration).ok


def test_a_second_dark_object_across_the_smear_is_flagged_not_measured():
    # A dark bar across the smeared part of segment 2: the sections there hold more than one
    # cilium's darkness and the summed darkness is too long.
    scene = render.Scene()
    calibration = scene.calibration()
    image = exposure_frame(scene, 11, 0.04, np.random.default_rng(4)).copy()
    tip = calibration.to_image(np.array([1.2e-3, 6.0e-3]))
    u, v = int(tip[0]), int(tip[1])
    image[v - 60 : v + 60, u - 8 : u + 8] = 40
    result = measure_frame(image, calibration)
    assert not result.ok
    assert not result.smeared


def test_a_window_that_cuts_the_smear_is_flagged_not_measured():
    # A ROI narrower than the smear: sections leave it, the darkness cannot measure, and the
    # outline (cut by the window) is not trusted either.
    scene = render.Scene()
    full = scene.calibration()
    image = exposure_frame(scene, 11, 0.04, np.random.default_rng(6))
    base_u = int(full.base[0])
    narrow = dataclasses.replace(full, roi=(base_u - 60, 0, 120, 400))
    result = measure_frame(image, narrow)
    assert not result.ok
    assert measure_frame(image, full).ok


def test_the_summary_counts_the_frames_measured_from_darkness(tmp_path):
    truth = curvatures(np.arange(30) / FPS)
    rendered = render.render_video(
        tmp_path / "blur.mkv",
        truth,
        fps=FPS,
        exposure=0.04,
        trajectory=curvatures,
        subframes=16,
    )
    result = video.extract(rendered.path, None, rendered.calibration, refine=False)
    assert result.summary.measured == 30
    assert 3 <= result.summary.smeared <= 15
    assert f"{result.summary.smeared} of them motion-blurred" in str(result.summary)


def test_the_commands_render_and_measure_a_full_exposure(tmp_path):
    from typer.testing import CliRunner

    from cilia import cli_video

    runner = CliRunner()
    clip = tmp_path / "fast.mkv"
    common = ["--period", "1", "--cycles", "1", "--delay", "0.4", "--audio", "none"]
    rendered = runner.invoke(cli_video.app, ["render", str(clip), *common, "--exposure", "0.04"])
    assert rendered.exit_code == 0, rendered.output
    output = tmp_path / "q.csv"
    measured = runner.invoke(
        cli_video.app, ["extract", str(clip), "-o", str(output), "--no-progress"]
    )
    assert measured.exit_code == 0, measured.output
    assert "motion-blurred, measured from their darkness" in measured.output
    plain = runner.invoke(
        cli_video.app,
        ["extract", str(clip), "-o", str(tmp_path / "p.csv"), "--no-progress", "--no-motion-blur"],
    )
    assert plain.exit_code == 3, plain.output  # partial: the smeared frames flagged
    for bad in (["--exposure", "0.05"], ["--exposure", "-1"]):
        result = runner.invoke(cli_video.app, ["render", str(tmp_path / "x.mkv"), *bad])
        assert result.exit_code == 2
        assert "--exposure" in result.output


def test_a_smear_is_told_by_the_dimmed_light_beside_the_outline():
    # The ring just outside a sharp outline is backlight (a particle's core there is darker
    # than the threshold and not counted); beside a smear it is partly dark.
    from cilia.vision.region import threshold_surface
    from cilia.vision.segmentation import smoothed_crop

    scene = render.Scene()
    calibration = scene.calibration()
    rng = np.random.default_rng(8)
    sharp = scene.image(curvatures(np.array([11 / FPS]))[0], rng)
    touched = sharp.copy()
    side = calibration.to_image(np.array([0.6e-3, 2.0e-3])).astype(int)
    cv2.circle(touched, (int(side[0]), int(side[1])), 7, 40, -1)  # a particle on its edge
    smeared = exposure_frame(scene, 11, 0.04, rng)

    def fraction(image):
        gray, _, region, _ = crop(image, calibration)
        surface, level = threshold_surface(gray, region)
        mask = cv2.compare(gray, surface, cv2.CMP_LE)
        contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
        raw = max(contours, key=cv2.contourArea)[:, 0, :].astype(float)
        smooth, shift = smoothed_crop(gray, raw, ExtractionSettings())
        return smear.smear_fraction(smooth, raw - shift, level)

    assert fraction(sharp) < 0.02
    assert fraction(touched) < 0.02
    assert fraction(smeared) > 0.1
    # The touched outline is longer and rougher than a sharp one, but it stands.
    result = measure_frame(touched, calibration)
    assert result.ok
    assert not result.smeared
