"""The vision pipeline on scenes as a real rig makes them, without a hand-drawn ROI.

Each scene is rendered with known curvatures (cilia.render) and measured with the scene's
calibration and default settings. Asserted per condition: the fraction of frames measured and
the RMS curvature error as a fraction of each segment's range (the issue's targets: >= 99% and
<= 1%), and that what is not the cilium (a second dark object, particles) is ignored while a
cilium that leaves the view is flagged, not mismeasured.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

import cilia
from cilia import pcc, render, video

LENGTHS = (3e-3, 5e-3)

FPS = 25.0
FRAMES = 60


def trajectory(bending: float = 1.92, frames: int = FRAMES, period: float = 8.0) -> np.ndarray:
    schedule = cilia.Trapezoid(period=period, delay=0.37)
    return render.realistic_trajectory(
        np.arange(frames) / FPS, schedule, bending=(bending, bending)
    )


def measure(scene: render.Scene, q: np.ndarray, calibration=None, settings=None, seed=1):
    calibration = calibration or scene.calibration()
    rng = np.random.default_rng(seed)
    results = [
        video.measure_frame(scene.image(row, rng, time=k / FPS), calibration, settings)
        for k, row in enumerate(q)
    ]
    measured = np.array([m.q for m in results])
    return measured, [m.flags for m in results]


def fast_beat(times, bending: float = 1.92) -> np.ndarray:
    """The realistic beat at 1 cycle/s: the curvatures of a motion-blurred exposure."""
    schedule = cilia.Trapezoid(period=1.0, delay=0.37)
    return render.realistic_trajectory(times, schedule, bending=(bending, bending))


def score(measured: np.ndarray, truth: np.ndarray) -> tuple[float, np.ndarray]:
    ok = np.all(np.isfinite(measured), axis=1)
    rms = np.sqrt(np.mean((measured[ok] - truth[ok]) ** 2, axis=0)) / np.ptp(truth, axis=0)
    return float(ok.mean()), rms


# A cilium standing on a substrate across the frame cannot curl below the substrate's face: the
# substrate scenes bend each segment by 1.2 rad (69 degrees), the tip stays in front of it.
SCENES = {
    "dark substrate, tilted face": (
        render.Scene(holder=None, substrate=20.0, substrate_tilt=4.0),
        1.2,
    ),
    "mid-grey substrate (between cilium and light)": (
        render.Scene(holder=None, substrate=120.0, substrate_tilt=-3.0),
        1.2,
    ),
    "substrate brighter than the backlight": (render.Scene(holder=None, substrate=240.0), 1.2),
    "holder on a substrate, tilted camera roll": (
        render.Scene(substrate=20.0, direction=60.0),
        1.2,
    ),
    "strong vignette, gradient and drifting light": (
        render.Scene(vignette=0.6, gradient=0.3, drift=0.3, drift_period=2.0),
        1.92,
    ),
    "particles and bubbles in the fluid": (render.Scene(particles=40), 1.92),
    "camera tilted 8 degrees (known homography)": (
        render.Scene(homography=render.perspective(8.0, "u")),
        1.92,
    ),
    "camera tilted 6 degrees about the other axis": (
        render.Scene(homography=render.perspective(6.0, "v")),
        1.92,
    ),
}


@pytest.mark.parametrize("name", list(SCENES))
def test_every_rig_condition_is_measured_without_a_roi(name):
    scene, bending = SCENES[name]
    truth = trajectory(bending)
    measured, flags = measure(scene, truth)
    fraction, rms = score(measured, truth)
    failed = {video.FrameFlag(f).names() for f in flags if f}
    assert fraction >= 0.99, f"{name}: {fraction:.1%} measured, flags {failed}"
    assert np.all(rms <= 0.01), f"{name}: RMS error {rms} of the range"


def test_the_substrate_needs_no_hint():
    # The geometry alone (scale, base, direction; no holder width, no face tilt), as a user
    # gives it on the command line: the dark part behind the face is cut wherever it reaches.
    scene = render.Scene(holder=None, substrate=120.0, substrate_tilt=4.0)
    bare = dataclasses.replace(scene.calibration(), holder_halfwidth=None, face_tilt=0.0)
    truth = trajectory(1.2)
    fraction, rms = score(measure(scene, truth, bare)[0], truth)
    assert fraction >= 0.99
    assert np.all(rms <= 0.01)


def test_without_the_homography_a_tilted_camera_is_measurably_worse():
    # The homography is not decoration: ignoring an 8-degree tilt foreshortens one side of the
    # image by ~1% and bends the measured curvatures more than rectifying does.
    scene = render.Scene(homography=render.perspective(8.0, "u"))
    truth = trajectory()
    _, with_h = score(measure(scene, truth)[0], truth)
    ignored = dataclasses.replace(scene.calibration(), homography=None)
    _, without_h = score(measure(scene, truth, ignored)[0], truth)
    assert with_h.max() < 0.5 * without_h.max()


def test_a_second_cilium_in_view_is_not_measured_instead():
    # Two cilia far enough apart not to touch (a touching pair is one dark region: flagged).
    scene = render.Scene(size=(960, 480), base=(260.0, 336.0))
    other = render.Scene(size=(960, 480), base=(760.0, 336.0), holder=None, noise=0.0)
    truth = trajectory(frames=40)
    rng = np.random.default_rng(2)
    calibration = scene.calibration()
    measured = []
    for row in truth:
        image = np.minimum(scene.image(row, rng), other.image(row[::-1] * 0.5))
        measured.append(video.measure_frame(image, calibration).q)
    fraction, rms = score(np.array(measured), truth)
    assert fraction >= 0.99
    assert np.all(rms <= 0.01)


def test_a_cilium_leaving_the_frame_is_flagged_not_mismeasured():
    # The base near the right edge: bent frames reach out of the image.
    scene = render.Scene(base=(560.0, 400.0))
    truth = trajectory()
    measured, flags = measure(scene, truth)
    clipped = np.array([bool(f & video.FrameFlag.BORDER) for f in flags])
    assert clipped.any()
    assert not clipped.all()
    assert np.all(np.isnan(measured[clipped]))
    summary = video.ExtractionSummary(
        frames=len(flags), measured=int((~clipped).sum()), failures={"BORDER": int(clipped.sum())}
    )
    assert "widen --roi" in str(summary)
    good = ~clipped
    error = np.abs(measured[good] - truth[good]) / np.ptp(truth, axis=0)
    assert np.nanmax(error) < 0.03


def test_joint_fit_hands_on_less_of_a_base_error():
    # A 1-px error in the calibrated base: the sequential fit hands segment 1's error on to
    # segment 2 through the end pose; the default joint fit shares it.
    scene = render.Scene()
    truth = trajectory()
    exact = scene.calibration()
    added = {}
    for joint in (False, True):
        settings = video.ExtractionSettings(joint=joint)
        _, base_rms = score(measure(scene, truth, exact, settings)[0], truth)
        worst = np.zeros(2)
        for du, dv in ((1.0, 0.0), (0.0, -1.0)):
            shifted = dataclasses.replace(exact, base=(exact.base[0] + du, exact.base[1] + dv))
            _, rms = score(measure(scene, truth, shifted, settings)[0], truth)
            worst = np.maximum(worst, rms - base_rms)
        added[joint] = worst
    assert video.ExtractionSettings().joint
    assert np.all(added[True] < 0.6 * added[False])
    # Measured on this scene: ~0.55% and ~1.2% of the ranges added (the sequential fit: 1.2%
    # and 4.3%).
    assert np.all(added[True] < [0.0075, 0.015])


def test_motion_blur_at_one_cycle_per_second(tmp_path):
    # 1 cycle/s, 25 fps, an exposure of a quarter of the frame period: each frame is the mean of
    # 8 sub-frames over 10 ms. The truth is the curvature at the frame's mid-exposure time.
    curvatures = fast_beat

    truth = curvatures(np.arange(50) / FPS)
    rendered = render.render_video(
        tmp_path / "blurred.mkv", truth, fps=FPS, exposure=0.01, trajectory=curvatures
    )
    result = video.extract(rendered.path, None, rendered.calibration)
    fraction, rms = score(result.q, truth)
    assert fraction >= 0.99
    assert np.all(rms <= 0.01)


def test_extract_refines_a_base_that_is_a_pixel_off(tmp_path):
    # The calibration that does not hand on bias: the base pose refined on the video's first
    # frames takes a 1-px, 0.3-degree error out of the run (DESIGN.md §8; cilia.vision.refine).
    truth = trajectory(frames=120)
    rendered = render.render_video(tmp_path / "v.mkv", truth, fps=FPS, seed=4)
    exact = rendered.calibration
    wrong = dataclasses.replace(
        exact, base=(exact.base[0] + 0.8, exact.base[1] - 0.6), direction=exact.direction + 0.3
    )
    baseline = video.extract(rendered.path, None, exact, refine=False)
    plain = video.extract(rendered.path, None, wrong, refine=False)
    refined = video.extract(rendered.path, None, wrong)
    _, base_rms = score(baseline.q, truth)
    _, plain_rms = score(plain.q, truth)
    fraction, refined_rms = score(refined.q, truth)
    assert fraction >= 0.99
    assert np.all(refined_rms - base_rms <= 0.005)
    assert np.all(refined_rms - base_rms < 0.2 * (plain_rms - base_rms))
    refinement = refined.summary.refinement
    assert refinement is not None
    assert np.hypot(*np.subtract(refined.calibration.base, exact.base)) < 0.2
    assert abs(refined.calibration.direction - exact.direction) < 0.1
    assert refinement.uncertainty[0] < 0.2
    assert "base refined on" in str(refined.summary)


CALIBRATION_SCENES = {
    "holder (the shipped scene)": render.Scene(),
    "dark substrate, tilted face": render.Scene(holder=None, substrate=20.0, substrate_tilt=4.0),
    "mid-grey substrate": render.Scene(holder=None, substrate=120.0, substrate_tilt=3.0),
    "substrate brighter than the backlight": render.Scene(
        holder=None, substrate=240.0, substrate_tilt=-3.0, direction=70.0
    ),
    "holder on a substrate, camera roll": render.Scene(substrate=20.0, direction=60.0),
    "strong vignette and gradient": render.Scene(vignette=0.6, gradient=0.3),
    "particles": render.Scene(particles=40),
}


@pytest.mark.parametrize("name", list(CALIBRATION_SCENES))
def test_calibration_from_a_straight_frame_without_hints(name):
    # Scale, base and direction from one straight frame, nothing given but the geometry: the
    # support under the cilium, whatever its width and grey level, is found and cut away.
    scene = CALIBRATION_SCENES[name]
    truth = scene.calibration()
    found = video.estimate_calibration(scene.image([0.0, 0.0], np.random.default_rng(0)))
    assert np.hypot(*np.subtract(found.base, truth.base)) < 0.35
    assert found.direction == pytest.approx(truth.direction, abs=0.02)
    assert found.scale == pytest.approx(truth.scale, rel=2e-3)
    if scene.substrate is not None:
        assert found.face_tilt == pytest.approx(scene.substrate_tilt, abs=0.3)
        assert found.holder_halfwidth == math.inf


def test_a_lone_cilium_without_support_still_asks_for_its_base():
    plain = render.Scene(holder=None).image([0.0, 0.0], np.random.default_rng(0))
    with pytest.raises(ValueError, match="give base or direction"):
        video.estimate_calibration(plain)


@pytest.mark.parametrize("tilt", [(8.0, "u"), (-6.0, "v")])
def test_a_chessboard_target_rectifies_a_tilted_camera(tilt):
    scene = render.Scene(homography=render.perspective(*tilt))
    square = 1e-3
    target = video.calibrate_target(
        scene.target_image(square=square, rng=np.random.default_rng(0)), (9, 6), square
    )
    assert target.rms < 0.2
    # Metric: distances between points of the cilium's plane, seen by the camera and rectified
    # with the target's homography, are the true ones times one scale.
    model = pcc.backbone([300.0, 200.0], LENGTHS, 40)[1]
    camera = scene.calibration().to_image(model)
    rectified = video.Calibration(scale=1.0, base=(0, 0), homography=target.homography).rectify(
        camera
    )
    i, j = np.triu_indices(len(model), 1)
    ratio = np.hypot(*(rectified[i] - rectified[j]).T) / np.hypot(*(model[i] - model[j]).T)
    assert ratio.std() / ratio.mean() < 1e-3
    assert ratio.mean() == pytest.approx(target.scale, rel=1e-3)
    # And the whole chain: calibrate the straight frame through the homography, measure.
    rng = np.random.default_rng(5)
    calibration = video.estimate_calibration(
        scene.image([0.0, 0.0], rng), homography=target.homography, scale=target.scale
    )
    truth = trajectory(frames=40)
    measured = np.array([video.measure_frame(scene.image(q, rng), calibration).q for q in truth])
    fraction, rms = score(measured, truth)
    assert fraction >= 0.99
    assert np.all(rms <= 0.01)


def test_target_and_ruler_errors():
    blank = np.full((480, 640), 200, np.uint8)
    with pytest.raises(ValueError, match="chessboard"):
        video.calibrate_target(blank)
    with pytest.raises(ValueError, match="square"):
        video.calibrate_target(blank, square=0.0)
    with pytest.raises(ValueError, match="pattern"):
        video.calibrate_target(blank, pattern=(1, 6))
    assert video.scale_from_points((10.0, 20.0), (10.0, 380.0), 0.01) == pytest.approx(36e3)
    with pytest.raises(ValueError, match="distance"):
        video.scale_from_points((0.0, 0.0), (1.0, 0.0), -1.0)
    with pytest.raises(ValueError, match="same point"):
        video.scale_from_points((1.0, 1.0), (1.0, 1.0), 1e-3)


FULL_EXPOSURE_SCENES = {
    "holder (the shipped scene)": (render.Scene(), 1.92),
    "dark substrate, tilted face": (
        render.Scene(holder=None, substrate=20.0, substrate_tilt=4.0),
        1.2,
    ),
    "strong vignette, gradient and drifting light": (
        render.Scene(vignette=0.6, gradient=0.3, drift=0.3, drift_period=2.0),
        1.92,
    ),
    "camera tilted 8 degrees (known homography)": (
        render.Scene(homography=render.perspective(8.0, "u")),
        1.92,
    ),
    # Other cilia: the fan of a flat tip or of a thinner cilium (five diameters of sweep) is
    # where the march's last sections run off (cilia.vision.smear trims them).
    "a flat tip": (render.Scene(tip="flat"), 1.92),
    "a 0.6-mm cilium": (render.Scene(diameter=0.6e-3), 1.92),
    "mirrored on screen": (render.Scene(mirror=True), 1.92),
}


def _extract_full_exposure(path, scene, curvatures):
    """50 frames of ``scene`` with the shutter open for the whole 40-ms frame period (16
    renderings averaged per exposure), extracted: the mid-exposure truth and the result."""
    truth = curvatures(np.arange(50) / FPS)
    rendered = render.render_video(
        path, truth, scene=scene, fps=FPS, exposure=0.04, trajectory=curvatures, subframes=16
    )
    return truth, video.extract(rendered.path, None, rendered.calibration)


@pytest.mark.parametrize("name", list(FULL_EXPOSURE_SCENES))
def test_a_full_frame_exposure_at_one_cycle_per_second(tmp_path, name):
    # 1 cycle/s with the shutter open for the whole 40-ms frame period at 25 fps: during the
    # fast rise and fall the tip sweeps up to three diameters while it is open. The outline
    # rejects those frames; their exposure-averaged darkness measures them (cilia.vision.smear).
    # Truth: the curvature at mid-exposure; the exposure mean differs by up to 1.2% of the
    # range (q'' T^2 / 24), inside the 1% RMS.
    scene, bending = FULL_EXPOSURE_SCENES[name]

    truth, result = _extract_full_exposure(
        tmp_path / "smeared.mkv", scene, lambda times: fast_beat(times, bending)
    )
    fraction, rms = score(result.q, truth)
    assert fraction >= 0.99, f"{name}: {fraction:.1%} measured\n{result.summary}"
    assert np.all(rms <= 0.01), f"{name}: RMS error {rms} of the range"
    assert result.summary.smeared >= 8  # the fast frames, from their darkness


def test_a_full_exposure_with_particles_is_flagged_where_they_touch_the_smear(tmp_path):
    # Particles drifting across a smear add their darkness to it: those frames are flagged
    # (their summed darkness is too long), the others measured; none is mismeasured.
    truth, result = _extract_full_exposure(
        tmp_path / "particles.mkv", render.Scene(particles=40), fast_beat
    )
    fraction, rms = score(result.q, truth)
    # Measured: 92-97.5% of the frames (50 and 200 of them), RMS 0.3% / 0.5%.
    assert fraction >= 0.85
    assert np.all(rms <= 0.01)
    ok = result.ok
    assert np.all(np.abs(result.q[ok] - truth[ok]) < 0.03 * np.ptp(truth, axis=0))
