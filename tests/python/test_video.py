"""Tests of the vision pipeline (cilia.video) on rendered videos with known ground truth.

Acceptance (issue 4): 640x480, 25 fps, six 8-s cycles of the realistic trajectory (straight
rest phases included) with sensor noise and blur, written as MPEG-4 and decoded back: RMS
curvature error <= 3 % of each segment's curvature range, bias <= 1 % of the range on the
straight frames; the same with the cilium bending the other way and with a rotated base. The
measured errors are far below (about 0.1 % RMS and 0.05 % bias, see the assertions' margins in
the report of the issue); the tests keep the issue's tolerances and add tighter sanity bounds
where a regression would otherwise hide.
"""

from __future__ import annotations

import dataclasses
import math

import av
import numpy as np
import pytest
from typer.testing import CliRunner

import cilia
from cilia import cli_video, figures_video, pcc, render, video

FPS = 25.0
LENGTHS = (3e-3, 5e-3)
DELAY = 0.37


def trajectory(frames: int, bending: float = 1.92) -> np.ndarray:
    schedule = cilia.Trapezoid(delay=DELAY)
    return render.realistic_trajectory(
        np.arange(frames) / FPS, schedule, bending=(bending, bending)
    )


def errors(measured: np.ndarray, truth: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """RMS error and straight-frame bias, as fractions of each segment's curvature range."""
    spread = np.ptp(truth, axis=0)
    error = measured - truth
    straight = np.all(np.abs(truth * LENGTHS) < 1e-3, axis=1)
    assert straight.sum() > 50  # the trajectory has rest phases
    rms = np.sqrt(np.nanmean(error**2, axis=0)) / spread
    bias = np.abs(np.nanmean(error[straight], axis=0)) / spread
    return rms, bias


@pytest.fixture(scope="module")
def six_cycles(tmp_path_factory):
    """The acceptance video: 1200 frames, 640x480, noise 4 grey levels, blur 1 px, vignette."""
    path = tmp_path_factory.mktemp("video") / "six_cycles.mp4"
    q = trajectory(1200)
    schedule = cilia.Trapezoid(delay=DELAY)
    result = render.render_video(path, q, fps=FPS, schedule=schedule, audio="wav", seed=11)
    return result


def test_acceptance_six_cycles_with_the_true_calibration(six_cycles, tmp_path):
    output = tmp_path / "curvatures.csv"
    result = video.extract(six_cycles.path, output, six_cycles.calibration)
    assert result.summary.frames == 1200
    assert result.summary.measured == 1200
    assert result.summary.fault is None
    assert result.time == pytest.approx(six_cycles.times, abs=1e-6)
    rms, bias = errors(result.q, six_cycles.q)
    assert np.all(rms <= 0.03)
    assert np.all(bias <= 0.01)
    # Much better than asked (measured ~0.1 % and ~0.05 %): a regression shows here first.
    assert np.all(rms <= 0.005)
    assert np.all(bias <= 0.002)
    # The CSV on disk holds the same rows.
    reread = video.read_curvatures(output)
    assert reread.q == pytest.approx(result.q, rel=1e-5)
    assert reread.summary.measured == 1200
    assert not list(tmp_path.glob(".*.tmp"))


def test_acceptance_six_cycles_calibrated_from_the_first_frame(six_cycles):
    result = video.extract(six_cycles.path)
    truth = six_cycles.calibration
    found = result.calibration
    assert found.scale == pytest.approx(truth.scale, rel=3e-3)
    offset = np.subtract(found.base, truth.base)
    assert abs(offset @ truth.lateral) < 0.2  # px
    assert abs(offset @ truth.tangent) < 0.3  # px
    assert found.direction == pytest.approx(truth.direction, abs=0.05)
    rms, bias = errors(result.q, six_cycles.q)
    assert np.all(rms <= 0.03)
    assert np.all(bias <= 0.01)
    assert np.all(rms <= 0.005)


@pytest.mark.parametrize(
    ("bending", "direction", "base", "mirror"),
    [
        (-1.92, 90.0, None, False),  # bending the other way
        (1.92, 125.0, (380.0, 380.0), False),  # rotated base
        (-1.92, 200.0, (470.0, 240.0), True),  # rotated, mirrored camera, bending back
        (1.92, -90.0, (320.0, 140.0), False),  # hanging down
    ],
)
def test_acceptance_other_bending_and_rotated_bases(tmp_path, bending, direction, base, mirror):
    # One full cycle plus rest (240 frames) per pose keeps the test fast.
    q = trajectory(240, bending)
    scene = render.Scene(direction=direction, base=base, mirror=mirror)
    rendered = render.render_video(tmp_path / "pose.mp4", q, fps=FPS, scene=scene, seed=3)
    result = video.extract(rendered.path, None, rendered.calibration)
    assert result.summary.measured == 240
    assert np.sign(np.nanmean(result.q)) == np.sign(bending)
    rms, bias = errors(result.q, q)
    assert np.all(rms <= 0.03)
    assert np.all(bias <= 0.01)
    # And from the first frame, with only the camera's handedness given.
    auto = video.extract(rendered.path, mirror=mirror)
    rms, bias = errors(auto.q, q)
    assert np.all(rms <= 0.03)
    assert np.all(bias <= 0.01)


def test_hyper_fit_method_also_meets_the_tolerance(tmp_path):
    q = trajectory(240)
    rendered = render.render_video(tmp_path / "hyper.mp4", q, fps=FPS, seed=5)
    settings = video.ExtractionSettings(method="hyper")
    result = video.extract(rendered.path, None, rendered.calibration, settings=settings)
    rms, bias = errors(result.q, q)
    assert np.all(rms <= 0.03)
    assert np.all(bias <= 0.01)


# ---------------------------------------------------------------------------------------------
# Failures: flagged rows, never an exception mid-run


def test_bad_frames_are_flagged_not_raised(tmp_path):
    scene = render.Scene(size=(320, 240), scale=18e3)
    calibration = scene.calibration()
    good = np.array([300.0, 150.0])
    rng = np.random.default_rng(0)
    frames = [
        scene.image(good, rng),
        scene.image([np.nan, np.nan], rng),  # cilium missing: only the holder
        np.zeros((240, 320), np.uint8),  # all black
        np.full((240, 320), 255, np.uint8),  # all white
        np.full((240, 320), 120, np.uint8) + rng.integers(0, 3, (240, 320), dtype=np.uint8),
        scene.image(good, rng),
    ]
    # The cilium shifted sideways off its base (a wrong or moved calibration).
    frames.append(np.roll(scene.image(good, rng), 60, axis=1))
    output = tmp_path / "bad.csv"
    result = video.extract_frames(frames, calibration, fps=FPS, output=output)
    flags = [video.FrameFlag(f) for f in result.flags]
    assert result.summary.frames == 7
    assert result.summary.measured == 2
    assert result.ok.tolist() == [True, False, False, False, False, True, False]
    # Only the holder is left: either nothing stands on the base or, with the vignette, Otsu
    # splits the backlight itself and finds no contrast.
    assert flags[1] & (video.FrameFlag.OFF_BASE | video.FrameFlag.LOW_CONTRAST)
    assert flags[2] & video.FrameFlag.LOW_CONTRAST
    assert flags[3] & video.FrameFlag.LOW_CONTRAST
    assert flags[4] & video.FrameFlag.LOW_CONTRAST
    assert flags[6] & video.FrameFlag.OFF_BASE
    assert np.all(np.isnan(result.q[~result.ok]))
    assert result.q[0] == pytest.approx(good, abs=0.01 * good.max())
    low_contrast = sum(bool(f & video.FrameFlag.LOW_CONTRAST) for f in flags)
    assert result.summary.failures["LOW_CONTRAST"] == low_contrast >= 3
    text = output.read_text().splitlines()
    assert len(text) == 8
    assert text[3].endswith("LOW_CONTRAST")
    assert f"LOW_CONTRAST: {low_contrast}" in str(result.summary)


def test_a_frame_that_raises_is_flagged_and_the_run_goes_on():
    scene = render.Scene(size=(320, 240), scale=18e3)
    unreadable = np.full((240, 320), None, dtype=object)  # no grey levels at all
    result = video.extract_frames(
        [unreadable, scene.image([200.0, 100.0])], scene.calibration(), fps=FPS
    )
    assert video.FrameFlag(result.flags[0]) == video.FrameFlag.ERROR
    assert result.ok.tolist() == [False, True]
    assert "frame 0: TypeError" in result.summary.errors[0]


def test_clipped_cilium_is_flagged(tmp_path):
    # The tip leaves the image: the outline touches the border.
    scene = render.Scene(size=(320, 240), scale=18e3, base=(160.0, 130.0))
    image = scene.image([0.0, 0.0], np.random.default_rng(1))
    measurement = video.measure_frame(image, scene.calibration())
    assert measurement.flags & video.FrameFlag.BORDER
    assert not measurement.ok


def small_video(path, frames=100):
    scene = render.Scene(size=(320, 240), scale=18e3)
    q = trajectory(frames)
    return render.render_video(path, q, fps=FPS, scene=scene, seed=2)


@pytest.mark.parametrize("suffix", [".avi", ".mkv"])
def test_truncated_file_keeps_the_rows_before_the_fault(tmp_path, suffix):
    rendered = small_video(tmp_path / f"full{suffix}")
    data = rendered.path.read_bytes()
    cut = tmp_path / f"cut{suffix}"
    cut.write_bytes(data[: len(data) // 2])
    output = tmp_path / "cut.csv"
    result = video.extract(cut, output, rendered.calibration)
    kept = result.summary.measured
    assert 30 <= kept < 100
    assert result.summary.fault is not None
    assert "truncated" in result.summary.fault or "decoding failed" in result.summary.fault
    assert video.FrameFlag(result.flags[-1]) & video.FrameFlag.DECODE_ERROR
    good = result.ok
    spread = np.ptp(rendered.q, axis=0)
    error = np.abs(result.q[good] - rendered.q[result.frame[good]])
    assert np.all(error <= 0.03 * spread)
    assert output.is_file()
    assert "DECODE_ERROR" in output.read_text().splitlines()[-1]


@pytest.mark.parametrize("noise_bytes", [30_000, 80_000])
def test_corrupt_bytes_mid_file_lose_only_the_damaged_frames(tmp_path, noise_bytes):
    # Noise over the middle of an MJPEG AVI (about four or ten frames' worth). FFmpeg's demuxer
    # resynchronises after it and numbers the next frames as if nothing was lost; the AVI's
    # own index puts each frame back at its number. So: one row per frame of the video, the
    # lost ones flagged DECODE_ERROR (a partial run), every measured row the right frame.
    rendered = small_video(tmp_path / "full.avi")
    data = bytearray(rendered.path.read_bytes())
    middle = len(data) // 2
    noise = np.random.default_rng(0).integers(0, 256, noise_bytes, dtype=np.uint8)
    data[middle : middle + noise.size] = noise.tobytes()
    broken = tmp_path / "broken.avi"
    broken.write_bytes(bytes(data))
    result = video.extract(broken, None, rendered.calibration)
    assert result.frame.tolist() == list(range(100))
    assert result.time == pytest.approx(result.frame / FPS, abs=1e-6)
    lost = np.flatnonzero(~result.ok)
    assert 2 <= lost.size <= noise_bytes // 4000  # frames are ~7.5 kB: the damaged ones only
    assert np.ptp(lost) == lost.size - 1  # one stretch, where the noise is
    assert all(video.FrameFlag(f) & video.FrameFlag.DECODE_ERROR for f in result.flags[lost])
    assert result.summary.failures == {"DECODE_ERROR": lost.size}
    assert result.summary.fault is None  # the file itself is complete
    good = result.ok
    error = np.abs(result.q[good] - rendered.q[result.frame[good]])
    assert np.all(error <= 0.03 * np.ptp(rendered.q, axis=0))


def test_avi_index_names_every_chunk_in_order(tmp_path):
    import av

    from cilia.vision.avi_index import avi_frame_positions

    rendered = small_video(tmp_path / "v.avi", frames=30)
    positions = avi_frame_positions(rendered.path)
    with av.open(str(rendered.path)) as container:
        packets = [p.pos for p in container.demux(container.streams.video[0]) if p.size]
    # Independently: the demuxer's packet positions of the undamaged file, in order.
    assert positions == {pos: frame for frame, pos in enumerate(packets)}
    # Not an AVI, or an index that does not match the chunks it names: no index.
    other = small_video(tmp_path / "v.mkv", frames=5)
    assert avi_frame_positions(other.path) is None
    data = bytearray(rendered.path.read_bytes())
    index = data.rfind(b"idx1")
    data[index + 8 : index + 24] = b"\x00" * 16  # the first entry names no chunk
    bad = tmp_path / "bad-index.avi"
    bad.write_bytes(bytes(data))
    assert avi_frame_positions(bad) is None


def test_unreadable_files_give_a_clear_error(tmp_path):
    rendered = small_video(tmp_path / "full.mp4", frames=20)
    data = rendered.path.read_bytes()
    cut = tmp_path / "cut.mp4"  # MPEG-4's index sits at the end: without it nothing decodes
    cut.write_bytes(data[: len(data) // 2])
    with pytest.raises(ValueError, match="cannot open video"):
        video.extract(cut, None, rendered.calibration)
    garbage = tmp_path / "garbage.mp4"
    garbage.write_bytes(b"\x00\x01" * 1000)
    with pytest.raises(ValueError, match="cannot open video"):
        video.extract(garbage, None, rendered.calibration)
    with pytest.raises(ValueError, match="is not a file"):
        video.extract(tmp_path / "missing.mp4")


def test_interrupted_run_keeps_a_partial_csv(tmp_path):
    scene = render.Scene(size=(320, 240), scale=18e3)
    rng = np.random.default_rng(0)

    def frames():
        for i in range(30):
            if i == 12:
                raise KeyboardInterrupt
            yield scene.image([10.0 * i, 5.0 * i], rng)

    output = tmp_path / "run.csv"
    with pytest.raises(KeyboardInterrupt):
        video.extract_frames(frames(), scene.calibration(), fps=FPS, output=output)
    assert not output.exists()
    partial = tmp_path / "run.partial.csv"
    rows = video.read_curvatures(partial)
    assert rows.summary.frames == 12
    assert rows.q[:, 0] == pytest.approx(10.0 * np.arange(12), abs=3.0)
    assert not list(tmp_path.glob(".*.tmp"))


# ---------------------------------------------------------------------------------------------
# Fits, calibration and conventions


def arc_points(kappa: float, length: float, origin, angle: float, count: int = 60) -> np.ndarray:
    sigma = np.linspace(0.0, length, count)
    t = kappa * sigma
    lateral = sigma * pcc.versine_over_t(t)
    along = sigma * pcc.sin_over_t(t)
    s, c = math.sin(angle), math.cos(angle)
    return np.asarray(origin) + np.stack(
        [lateral * c + along * s, -lateral * s + along * c], axis=1
    )


@pytest.mark.parametrize("kappa", [-640.0, -1e-6, 0.0, 1e-6, 120.0, 640.0])
def test_fit_arc_with_pose_is_exact_and_continuous_through_zero(kappa):
    origin, angle = np.array([1e-3, 2e-3]), 0.7
    points = arc_points(kappa, 3e-3, origin, angle)
    fitted, rms = video.fit_arc_with_pose(points, origin, angle)
    assert fitted == pytest.approx(kappa, abs=1e-6 * 640)
    assert rms < 1e-12
    free, free_rms = video.fit_circle_hyper(points)
    assert free == pytest.approx(kappa, abs=1e-3)
    assert free_rms < 1e-9


def test_known_pose_fit_spreads_less_than_a_free_circle():
    # DESIGN.md §8: fitting kappa alone with the base pose known is about 5x less spread.
    rng = np.random.default_rng(7)
    pose, free = [], []
    for _ in range(200):
        points = arc_points(200.0, 3e-3, (0.0, 0.0), 0.0, 100)
        points = points + rng.normal(0.0, 10e-6, points.shape)  # 10 um ~ 0.4 px
        pose.append(video.fit_arc_with_pose(points, (0.0, 0.0), 0.0)[0])
        free.append(video.fit_circle_hyper(points)[0])
    assert abs(np.mean(pose) - 200.0) < 1.0
    assert abs(np.mean(free) - 200.0) < 5.0
    assert np.std(free) / np.std(pose) > 3.0


def test_calibration_maps_model_to_image_and_back():
    calibration = video.Calibration(scale=36e3, base=(300.5, 400.25), direction=120.0, mirror=True)
    xy = np.array([[1e-3, 2e-3], [-3e-3, 0.5e-3]])
    assert calibration.to_model(calibration.to_image(xy)) == pytest.approx(xy, abs=1e-15)
    # +y along the direction on screen (v down), +x mirrored: counter-clockwise of it.
    up = calibration.to_image([[0.0, 1e-3]])[0] - calibration.base
    assert up == pytest.approx(
        36.0 * np.array([math.cos(math.radians(120)), -math.sin(math.radians(120))])
    )
    # Mirrored: +x is 90 degrees counter-clockwise on screen, (-sin, cos) in screen (u, -v).
    angle = math.radians(120)
    assert calibration.lateral == pytest.approx([-math.sin(angle), -math.cos(angle)])
    plain = video.Calibration(scale=36e3, base=(0.0, 0.0), direction=90.0)
    assert plain.lateral == pytest.approx([1.0, 0.0], abs=1e-15)  # upright: +x to the right
    with pytest.raises(ValueError, match=r"scale must be finite and > 0"):
        video.Calibration(scale=-1.0, base=(0.0, 0.0))
    with pytest.raises(ValueError, match="roi must have"):
        video.Calibration(scale=1.0, base=(0.0, 0.0), roi=(0, 0, 2, 2))


def test_sign_convention_follows_the_camera_handedness():
    # The same picture read with the other handedness gives the opposite curvatures.
    scene = render.Scene(size=(320, 240), scale=18e3)
    image = scene.image([400.0, 200.0], np.random.default_rng(2))
    right = video.measure_frame(image, scene.calibration())
    flipped = dataclasses.replace(scene.calibration(), mirror=True)
    left = video.measure_frame(image, flipped)
    assert right.q == pytest.approx([400.0, 200.0], abs=8.0)
    assert left.q == pytest.approx(-right.q, abs=1e-6)


def test_a_dark_object_elsewhere_is_not_the_cilium_and_a_roi_still_restricts():
    scene = render.Scene(size=(320, 240), scale=18e3)
    image = scene.image([300.0, 100.0], np.random.default_rng(3))
    # A dark blob larger than the cilium: the contour on the base is the cilium's, not the
    # largest one, so no ROI is needed.
    image[5:120, 5:60] = 30
    calibration = scene.calibration()
    measured = video.measure_frame(image, calibration)
    assert measured.ok
    assert measured.q == pytest.approx([300.0, 100.0], abs=6.0)
    boxed = dataclasses.replace(calibration, roi=(100, 0, 220, 240))
    assert video.measure_frame(image, boxed).q == pytest.approx(measured.q, abs=0.5)
    # A ROI that cuts the cilium off: clipped, flagged.
    clipped = dataclasses.replace(calibration, roi=(100, 100, 220, 140))
    assert video.measure_frame(image, clipped).flags & video.FrameFlag.BORDER


def test_estimate_calibration_errors():
    bent = render.Scene(size=(320, 240), scale=18e3).image([300.0, 100.0], np.random.default_rng(4))
    with pytest.raises(ValueError, match="not straight"):
        video.estimate_calibration(bent)
    plain = render.Scene(size=(320, 240), scale=18e3, holder=None).image([0.0, 0.0])
    with pytest.raises(ValueError, match="give base or direction"):
        video.estimate_calibration(plain)
    found = video.estimate_calibration(plain, direction=90.0, scale=18e3)
    assert found.base[0] == pytest.approx(160.0, abs=0.2)
    with pytest.raises(ValueError, match="no cilium"):
        video.estimate_calibration(np.full((240, 320), 200, np.uint8))


def test_overlay_and_curvature_figures(tmp_path):
    scene = render.Scene()
    image = scene.image([500.0, 250.0], np.random.default_rng(0))
    measurement = video.measure_frame(image, scene.calibration(), keep_geometry=True)
    # The centerline kept for the overlay lies on the true backbone (sub-pixel).
    backbone = scene.calibration().to_image(pcc.backbone([500.0, 250.0], LENGTHS, 2000)[1])
    gaps = np.min(np.linalg.norm(measurement.centerline[:, None] - backbone[None], axis=2), axis=1)
    assert np.median(gaps) < 0.3
    path = figures_video.plot_overlay(image, measurement, scene.calibration(), tmp_path / "o.png")
    assert path.stat().st_size > 20_000
    times = np.arange(300) / FPS
    result = video.ExtractionResult(
        frame=np.arange(300),
        time=times,
        q=trajectory(300),
        rms=np.zeros((300, 2)),
        points=np.zeros((300, 2), int),
        length_ratio=np.ones(300),
        flags=np.zeros(300, int),
        calibration=None,
        summary=video.ExtractionSummary(),
    )
    curves = figures_video.plot_curvatures(
        result, tmp_path / "c.png", schedule=cilia.Trapezoid(delay=DELAY)
    )
    assert curves.stat().st_size > 20_000


# ---------------------------------------------------------------------------------------------
# Command line


def test_render_and_extract_commands(tmp_path):
    runner = CliRunner()
    clip = tmp_path / "demo.avi"
    truth = tmp_path / "truth.csv"
    rendered = runner.invoke(
        cli_video.app,
        [
            "render",
            str(clip),
            "--cycles",
            "1",
            "--size",
            "320x240",
            "--scale",
            "18000",
            "--delay",
            "0.4",
            "--truth",
            str(truth),
            "--audio",
            "mux",
        ],
    )
    assert rendered.exit_code == 0, rendered.output
    with av.open(str(clip)) as container:
        assert len(container.streams.audio) == 1
    output = tmp_path / "q.csv"
    extracted = runner.invoke(
        cli_video.app, ["extract", str(clip), "-o", str(output), "--no-progress"]
    )
    assert extracted.exit_code == 0, extracted.output
    assert "measured" in extracted.output
    expected = np.genfromtxt(truth, delimiter=",", names=True)
    measured = video.read_curvatures(output)
    q = np.stack([expected["q1_per_m"], expected["q2_per_m"]], axis=1)
    rms, bias = errors(measured.q, q)
    assert np.all(rms <= 0.03)
    assert np.all(bias <= 0.01)


@pytest.mark.parametrize(
    ("arguments", "named"),
    [
        (["--scale", "-1"], "--scale"),
        (["--base", "1,2,3"], "--base"),
        (["--threshold", "300"], "--threshold"),
        (["--lengths", "3e-3"], "--lengths"),
        (["--roi", "0,0,4,4"], "--roi"),
        (["--reference-frame", "-2"], "--reference-frame"),
    ],
)
def test_extract_command_rejects_bad_arguments(tmp_path, arguments, named):
    clip = tmp_path / "x.avi"
    clip.write_bytes(b"")
    result = CliRunner().invoke(cli_video.app, ["extract", str(clip), *arguments])
    assert result.exit_code == 2
    assert named in result.output
    assert "Traceback" not in result.output


def test_extract_command_reports_unreadable_video(tmp_path):
    clip = tmp_path / "broken.mp4"
    clip.write_bytes(b"\x00" * 100)
    result = CliRunner().invoke(cli_video.app, ["extract", str(clip), "--no-progress"])
    assert result.exit_code == 2
    assert "cannot open video" in result.output
    missing = CliRunner().invoke(cli_video.app, ["extract", str(tmp_path / "nothing.mp4")])
    assert missing.exit_code == 2
    render_bad = CliRunner().invoke(cli_video.app, ["render", str(tmp_path / "a.gif")])
    assert render_bad.exit_code == 2
    assert "OUTPUT" in render_bad.output
