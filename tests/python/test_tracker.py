"""The live tracker (cilia.vision.tracker): its window changes the cost of a frame, never its
result; failures are flagged and recovered from; streams over files, captures and a real-time
reader; the tracker as the measurement source of the realistic loop; the track-video command.
"""

from __future__ import annotations

import dataclasses
import math
import time

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

import cilia
from cilia import cli_video, pcc, render, video
from cilia.plants import ModelPlant
from cilia.vision import FrameFlag, TrackedPlant, Tracker, pcc_camera
from cilia.vision.reader import VideoFrames

FPS = 25.0
FRAMES = 150  # 6 s: rest, rise, hold and fall of the first 8-s cycle
# A fixed threshold makes the measurement independent of what the analysed region holds, so
# the window must give the full frame's result to rounding; "even" holds Otsu's level, which
# is the frame's own on a steady scene.
EXACT = {
    "fixed threshold": video.ExtractionSettings(threshold=115),
    "even illumination": video.ExtractionSettings(illumination="even"),
}


def trajectory(frames: int, bending: float = 1.92, fps: float = FPS) -> np.ndarray:
    times = np.arange(frames) / fps
    return render.realistic_trajectory(
        times, cilia.Trapezoid(delay=0.37), bending=(bending, bending)
    )


@pytest.fixture(scope="module")
def clip(tmp_path_factory):
    """A 640x480, 25-fps MPEG-4 video of the realistic beat (noise, blur, vignette)."""
    path = tmp_path_factory.mktemp("tracker") / "beat.mp4"
    return render.render_video(path, trajectory(FRAMES), fps=FPS, seed=7)


@pytest.fixture(scope="module")
def decoded(clip):
    reader = VideoFrames(clip.path)
    try:
        return [(index, stamp, image.copy()) for index, stamp, image in reader]
    finally:
        reader.close()


def full_area(clip) -> int:
    width, height = clip.scene.size
    return width * height


@pytest.mark.parametrize("name", list(EXACT))
def test_windowed_frames_equal_the_full_frame_measurement(clip, decoded, name):
    settings = EXACT[name]
    tracker = Tracker(clip.calibration, settings)
    windowed = 0
    for index, stamp, image in decoded:
        tracked = tracker.update(image, stamp)
        full = video.measure_frame(image, clip.calibration, settings)
        assert tracked.frame_index == index
        assert tracked.time == stamp
        assert tracked.flags == full.flags
        np.testing.assert_allclose(tracked.q, full.q, rtol=0, atol=1e-9)
        np.testing.assert_allclose(tracked.measurement.rms, full.rms, rtol=0, atol=1e-12)
        assert tracked.measurement.points == full.points
        if tracked.window is not None:
            windowed += 1
            _x, _y, w, h = tracked.window
            assert tracked.analysed_pixels == w * h < full_area(clip)
        else:
            assert tracked.analysed_pixels >= full_area(clip)
        assert tracked.latency > 0.0
    stats = tracker.stats
    assert stats.frames == stats.measured == FRAMES
    # At least one frame in 25 is measured on the full frame; every other one in its window.
    assert windowed == stats.windowed >= FRAMES - math.ceil(FRAMES / 25) - stats.fallbacks
    assert windowed >= 0.9 * FRAMES
    assert stats.analysed_fraction < 0.5  # the cost: less than half the pixels
    assert 0.0 < stats.latency_median <= stats.latency_p99 <= stats.latency_max


def test_motion_beyond_the_margin_costs_a_second_measurement_never_the_result(clip, decoded):
    # No motion margin: whenever the cilium moves, its outline comes closer to the window's
    # edge than the guard band (or is cut, BORDER): that frame is measured again on the full
    # frame. Without the guard band the window would change q here by up to 0.7 1/m.
    settings = EXACT["fixed threshold"]
    tracker = Tracker(clip.calibration, settings, search_margin=0.0)
    for _, stamp, image in decoded:
        tracked = tracker.update(image, stamp)
        full = video.measure_frame(image, clip.calibration, settings)
        np.testing.assert_allclose(tracked.q, full.q, rtol=0, atol=1e-9)
    assert tracker.stats.fallbacks > 10
    assert tracker.stats.windowed > 0.5 * FRAMES


def test_default_settings_agree_with_the_full_frame_within_the_stated_tolerance(clip, decoded):
    # The adaptive threshold surface is a statistic of the analysed region: a window holds the
    # last full frame's level instead (see the module notes: 0.02 % RMS, 0.12 % at worst).
    tracker = Tracker(clip.calibration)
    tracked = np.array([tracker.update(image, stamp).q for _, stamp, image in decoded])
    full = np.array([video.measure_frame(image, clip.calibration).q for _, _, image in decoded])
    spread = np.ptp(clip.q, axis=0)
    error = np.abs(tracked - full) / spread
    assert np.all(np.isfinite(tracked))
    assert np.all(error.max(axis=0) < 0.005), error.max(axis=0)
    assert np.all(np.sqrt(np.mean(error**2, axis=0)) < 0.001)
    # And it is as close to the truth as the full frame's measurement.
    truth = np.sqrt(np.mean((full - clip.q) ** 2, axis=0))
    assert np.all(np.sqrt(np.mean((tracked - clip.q) ** 2, axis=0)) < 1.2 * truth)
    assert tracker.stats.windowed >= 0.9 * FRAMES


def test_a_full_exposure_clip_is_tracked_as_the_full_frame_measures_it(tmp_path):
    # 1 cycle/s, shutter open for the whole frame period: the smeared frames reach past the
    # last frame's window, so the windowed measurement flags them (SMEARED, or the outline's
    # flags) and the tracker measures them on the full frame, from their darkness.
    schedule = cilia.Trapezoid(period=1.0, delay=0.37)

    def curvatures(times):
        return render.realistic_trajectory(times, schedule)

    truth = curvatures(np.arange(50) / FPS)
    rendered = render.render_video(
        tmp_path / "smeared.mkv", truth, fps=FPS, exposure=0.04, trajectory=curvatures, subframes=16
    )
    reader = VideoFrames(rendered.path)
    try:
        frames = [(stamp, image.copy()) for _, stamp, image in reader]
    finally:
        reader.close()
    tracker = Tracker(rendered.calibration)
    tracked = [tracker.update(image, stamp) for stamp, image in frames]
    q = np.array([frame.q for frame in tracked])
    full = np.array([video.measure_frame(image, rendered.calibration).q for _, image in frames])
    spread = np.ptp(truth, axis=0)
    assert np.all(np.isfinite(q))
    assert sum(frame.measurement.smeared for frame in tracked) >= 8
    assert np.all(np.sqrt(np.mean((q - truth) ** 2, axis=0)) / spread < 0.01)
    assert np.all(np.sqrt(np.mean((q - full) ** 2, axis=0)) / spread < 0.003)


def test_refresh_and_statistics_stay_bounded(clip, decoded):
    tracker = Tracker(clip.calibration, EXACT["fixed threshold"], refresh_every=4, history=16)
    results = [tracker.update(image, stamp) for _, stamp, image in decoded[:40]]
    full = [r.window is None for r in results]
    # Never more than three windowed frames in a row.
    assert all(any(full[k : k + 4]) for k in range(len(full) - 3))
    assert tracker._latencies.shape == (16,)  # a ring buffer, however long the run
    latencies = [r.latency for r in results[-16:]]
    assert tracker.stats.latency_median == pytest.approx(np.median(latencies))
    assert tracker.stats.latency_max == pytest.approx(max(latencies))
    tracker.reset()
    assert tracker.stats.frames == 0
    assert math.isnan(tracker.stats.latency_median)
    # refresh_every=1: every frame on the full frame, never a window.
    always_full = Tracker(clip.calibration, refresh_every=1)
    assert all(always_full.update(i, t).window is None for _, t, i in decoded[:5])


def test_a_frame_without_the_cilium_is_flagged_and_the_next_ones_recover(clip, decoded):
    settings = EXACT["fixed threshold"]
    rng = np.random.default_rng(3)
    empty = clip.scene.image([np.nan, np.nan], rng)  # only the holder
    frames = [image for _, _, image in decoded[60:70]]
    frames.insert(5, empty)
    tracker = Tracker(clip.calibration, settings)
    results = [tracker.update(image, k / FPS) for k, image in enumerate(frames)]
    assert not results[5].ok
    assert results[5].flags != FrameFlag.OK
    assert np.all(np.isnan(results[5].q))
    assert tracker.stats.failures  # counted by flag
    assert sum(tracker.stats.failures.values()) >= 1
    # The next frame is measured on the full frame (no outline to follow), then windows again.
    assert results[6].ok
    assert results[6].window is None
    assert all(r.ok for r in results[6:])
    assert any(r.window is not None for r in results[7:])
    for image, result in zip(frames, results, strict=True):
        full = video.measure_frame(image, clip.calibration, settings)
        np.testing.assert_allclose(result.q, full.q, rtol=0, atol=1e-9)
    assert tracker.stats.measured == len(frames) - 1
    assert tracker.stats.measured_fraction == pytest.approx((len(frames) - 1) / len(frames))


def test_a_jump_between_two_videos_is_measured_on_the_full_frame():
    # Two videos back to back: bent fully to +x, then fully to -x. The cilium leaves the
    # window between the two frames; the window's failure sends that frame to the full frame.
    scene = render.Scene()
    settings = EXACT["fixed threshold"]
    rng = np.random.default_rng(5)
    right = np.array([1.9 / 3e-3, 1.9 / 5e-3])
    frames = [scene.image(right * (1 - 0.02 * k), rng) for k in range(4)]
    frames += [scene.image(-right * (1 - 0.02 * k), rng) for k in range(4)]
    tracker = Tracker(scene.calibration(), settings)
    results = [tracker.update(image, k / FPS) for k, image in enumerate(frames)]
    assert all(r.ok for r in results)
    assert results[4].window is None  # the jump: measured again on the full frame
    assert results[4].analysed_pixels > 640 * 480  # after a failed window
    assert tracker.stats.fallbacks == 1
    assert results[3].window is not None
    assert results[5].window is not None
    for image, result in zip(frames, results, strict=True):
        full = video.measure_frame(image, scene.calibration(), settings)
        np.testing.assert_allclose(result.q, full.q, rtol=0, atol=1e-9)
    assert np.sign(results[4].q[0]) == -1.0


def test_corrupt_frames_are_flagged_not_raised(clip, decoded):
    tracker = Tracker(clip.calibration)
    corrupt = [
        None,
        np.zeros((0, 0), np.uint8),
        np.full((480, 640), "x"),
        np.full((480, 640), np.nan),
        np.zeros((480, 640, 2), np.uint8),
        "not an image",
    ]
    for k, frame in enumerate(corrupt):
        result = tracker.update(frame, 0.1 * k)
        assert result.flags == FrameFlag.DECODE_ERROR
        assert not result.ok
    good = tracker.update(decoded[0][2], 1.0)
    assert good.ok
    assert good.frame_index == len(corrupt)
    # A BGR frame is measured as its grey image.
    bgr = cv2.cvtColor(decoded[1][2], cv2.COLOR_GRAY2BGR)
    assert tracker.update(bgr, 1.04).ok
    assert tracker.stats.failures == {"DECODE_ERROR": len(corrupt)}
    with pytest.raises(ValueError, match="time must be a finite number"):
        tracker.update(decoded[0][2], math.nan)
    with pytest.raises(ValueError, match="index must be an integer >= 0"):
        tracker.update(decoded[0][2], 2.0, index=-1)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"search_margin": -1.0}, r"search_margin must be finite and >= 0 \(px\)"),
        ({"search_margin": math.inf}, "search_margin must be finite"),
        ({"refresh_every": 0}, "refresh_every must be an integer >= 1"),
        ({"history": 0}, r"history must be an integer in \[1, 1000000\]"),
        ({"settings": "fast"}, "settings must be None or"),
    ],
)
def test_tracker_arguments_are_checked(clip, kwargs, message):
    with pytest.raises(ValueError, match=message):
        Tracker(clip.calibration, **kwargs)
    with pytest.raises(ValueError, match="calibration must be"):
        Tracker("calibration")


def test_stream_over_a_file_equals_the_offline_extract_rows(clip, tmp_path):
    settings = EXACT["fixed threshold"]
    offline = video.extract(
        clip.path, tmp_path / "q.csv", clip.calibration, settings=settings, refine=False
    )
    tracker = Tracker(clip.calibration, settings)
    rows = list(tracker.stream(clip.path))
    assert [r.frame_index for r in rows] == offline.frame.tolist()
    assert [r.time for r in rows] == offline.time.tolist()
    np.testing.assert_allclose([r.q for r in rows], offline.q, rtol=0, atol=1e-9)
    assert [int(r.flags) for r in rows] == offline.flags.tolist()
    assert tracker.stats.fault is None
    assert tracker.stats.windowed >= 0.9 * FRAMES
    # max_frames stops early; the generator releases the file.
    assert len(list(tracker.stream(str(clip.path), max_frames=7))) == 7


def test_stream_from_a_capture_uses_its_time_stamps(clip):
    capture = cv2.VideoCapture(str(clip.path))
    try:
        rows = list(Tracker(clip.calibration).stream(capture, max_frames=30))
        assert capture.isOpened()  # a capture the caller opened stays open
    finally:
        capture.release()
    assert [r.frame_index for r in rows] == list(range(30))
    assert [r.time for r in rows] == pytest.approx(np.arange(30) / FPS, abs=1e-6)
    error = np.abs(np.array([r.q for r in rows]) - clip.q[:30])
    assert np.all(error <= 0.03 * np.ptp(clip.q, axis=0))


def test_a_capture_without_time_stamps_gets_a_monotonic_clock():
    scene = render.Scene(size=(320, 240), scale=18e3)

    class Camera:
        """A device (cv2.VideoCapture's methods) with no time stamps and no frame count that
        delivers five frames and then stops."""

        def __init__(self):
            self.count = 0
            self.image = cv2.cvtColor(scene.image([100.0, 50.0]), cv2.COLOR_GRAY2BGR)

        def isOpened(self):
            return True

        def get(self, prop):
            return 0.0

        def read(self):
            self.count += 1
            time.sleep(0.01)
            return (True, self.image) if self.count <= 5 else (False, None)

    tracker = Tracker(scene.calibration())
    rows = list(tracker.stream(Camera()))
    assert [r.frame_index for r in rows] == [0, 1, 2, 3, 4, 5]
    assert all(r.ok for r in rows[:5])
    times = np.array([r.time for r in rows[:5]])
    assert times[0] == 0.0
    assert np.all(np.diff(times) >= 0.009)
    # A live device that stops delivering: a flagged last frame, not an exception.
    assert rows[-1].flags == FrameFlag.DECODE_ERROR
    assert "stopped delivering frames after 5 frames" in tracker.stats.fault


def test_realtime_stream_measures_the_newest_frame_and_counts_the_dropped(tmp_path):
    # A 1000-fps file played at its pace: the reader thread offers a frame every millisecond,
    # faster than the tracker measures; it never falls behind: it drops frames and counts them.
    scene = render.Scene(size=(320, 240), scale=18e3)
    fps, count = 1000.0, 200
    q = trajectory(count, fps=fps) + np.array([400.0, 200.0])  # bent: a moving cilium
    rendered = render.render_video(tmp_path / "fast.mkv", q, fps=fps, scene=scene, seed=1)
    tracker = Tracker(rendered.calibration)
    started = time.perf_counter()
    rows = list(tracker.stream(rendered.path, realtime=True))
    elapsed = time.perf_counter() - started
    stats = tracker.stats
    assert stats.dropped > 0
    assert len(rows) + stats.dropped == count
    assert stats.frames == len(rows)
    indices = [r.frame_index for r in rows]
    assert indices == sorted(set(indices))
    assert indices[-1] == count - 1  # the newest frame is always the one measured
    assert [r.time for r in rows] == pytest.approx(np.array(indices) / fps, abs=1e-6)
    assert elapsed < count / fps + 1.0  # paced by the file, not by the measurement
    for r in rows:
        assert r.ok
        assert np.all(np.abs(r.q - q[r.frame_index]) <= 0.03 * np.ptp(q, axis=0) + 5.0)


def test_truncated_file_ends_with_a_decode_error_frame(tmp_path):
    scene = render.Scene(size=(320, 240), scale=18e3)
    rendered = render.render_video(tmp_path / "full.avi", trajectory(60), fps=FPS, scene=scene)
    data = rendered.path.read_bytes()
    cut = tmp_path / "cut.avi"
    cut.write_bytes(data[: len(data) // 2])
    tracker = Tracker(rendered.calibration)
    rows = list(tracker.stream(cut))
    assert 15 <= len(rows) < 60
    assert rows[-1].flags == FrameFlag.DECODE_ERROR
    assert rows[-1].frame_index == rows[-2].frame_index + 1
    assert rows[-1].time == pytest.approx(rows[-2].time + 1 / FPS)
    assert all(r.ok for r in rows[:-1])
    fault = tracker.stats.fault
    assert "truncated" in fault or "decoding failed" in fault
    assert tracker.stats.failures == {"DECODE_ERROR": 1}


def test_bad_sources_are_refused_naming_the_source(tmp_path, clip):
    tracker = Tracker(clip.calibration)
    with pytest.raises(ValueError, match=r"source: video .* is not a file"):
        tracker.stream(tmp_path / "missing.mp4")
    garbage = tmp_path / "garbage.mp4"
    garbage.write_bytes(b"\x00\x01" * 500)
    with pytest.raises(ValueError, match="source: cannot open video"):
        tracker.stream(garbage)
    with pytest.raises(ValueError, match="source: camera 97 cannot be opened"):
        tracker.stream(97)
    with pytest.raises(ValueError, match="camera index must be >= 0"):
        tracker.stream(-1)
    with pytest.raises(ValueError, match="source must be a video file path"):
        tracker.stream(3.5)
    with pytest.raises(ValueError, match="is not opened"):
        tracker.stream(cv2.VideoCapture())
    with pytest.raises(ValueError, match="max_frames must be an integer >= 1"):
        tracker.stream(clip.path, max_frames=0)


# ---------------------------------------------------------------------------------------------
# The tracker as the loop's measurement source


def test_tracked_plant_closes_the_loop_like_a_camera(params):
    start = [1.35 / params.length[0], 0.8 / params.length[1], 0.0, 0.0]
    path = cilia.TipLoop.design(params.length, 1.0)
    duration = 2.0
    camera_loop = cilia.simulate_external(
        ModelPlant(params, x0=start),
        cilia.Controller(params, path, "robust"),
        duration=duration,
        control_period=1e-3,
        sensing=cilia.Sensing.camera(100, noise=0.005, params=params),
    )
    scene = render.Scene(lengths=tuple(params.length))
    film = pcc_camera(scene, seed=4)
    truth = []

    def camera(plant):
        truth.append(plant.state[:2])
        return film(plant)

    tracker = Tracker(scene.calibration())
    plant = TrackedPlant(ModelPlant(params, x0=start), camera, tracker, fps=100)
    tracked_loop = cilia.simulate_external(
        plant,
        cilia.Controller(params, path, "robust"),
        duration=duration,
        control_period=1e-3,
        # Each frame arrives one frame after its exposure, as Sensing.camera(100) has it.
        sensing=cilia.Sensing(latency=0.01),
    )
    frames = round(duration * 100) + 1
    assert plant.frames == len(truth) == frames
    assert plant.held == 0
    assert tracker.stats.windowed > 0.8 * frames
    # The loop fused a new frame every 10 ms, each arriving 10 ms after its exposure.
    got = np.flatnonzero(np.isfinite(tracked_loop.q_measured[:, 0]))
    np.testing.assert_array_equal(got, np.r_[0, np.arange(20, 10 * frames, 10)])
    # The record's q is the plant's report, the tracker's q at each exposure: it is what the
    # cilium was, within the vision's accuracy.
    spread = np.ptp(np.array(truth), axis=0)
    error = np.abs(tracked_loop.q[::10] - np.array(truth)) / spread
    assert np.all(error < 0.01), error.max(axis=0)
    # It tracks as the camera-model loop does (metrics on the plant's own tip).
    camera_metrics, tracked_metrics = camera_loop.metrics, tracked_loop.metrics
    assert abs(tracked_metrics.area_ratio - 1.0) < 0.02
    assert abs(tracked_metrics.area_ratio - camera_metrics.area_ratio) < 0.02
    assert tracked_metrics.tracking_rms < 2.0 * camera_metrics.tracking_rms
    assert max(tracked_metrics.saturation_fraction) == 0.0


def test_tracked_plant_holds_the_last_good_frame(params):
    scene = render.Scene(lengths=tuple(params.length))
    film = pcc_camera(scene, seed=1)
    shots = []
    blank = {3, 4}  # shots at 20 and 30 ms: the light flashed, nothing to see

    def camera(plant):
        shots.append(len(shots) + 1)
        if shots[-1] in blank:
            return np.full((480, 640), 200, np.uint8)
        return film(plant)

    pressure = np.array([40e3, 40e3])
    model = ModelPlant(params)
    plant = TrackedPlant(model, camera, Tracker(scene.calibration()), fps=100, max_lost=0.025)
    first = plant.reset()
    assert first.time == 0.0
    assert first.q == pytest.approx([0.0, 0.0], abs=2.0)
    stamps = []
    for _ in range(45):
        m = plant.step(pressure, 1e-3)
        stamps.append(m.time)
        # The tip is the plant's own, now (for the metrics), not the held frame's.
        tip = pcc.points(np.array([sum(params.length)]), model.state[:2], params.length)[-1]
        assert m.tip == pytest.approx(tip, abs=1e-9)
    assert stamps[9] == pytest.approx(0.01)
    # The frames at 20 and 30 ms failed: the 10-ms frame is held, with its time stamp.
    assert stamps[19] == stamps[29] == stamps[9]
    assert stamps[39] == pytest.approx(0.04)
    assert plant.held == 2
    assert plant.frames == 5
    assert plant.tracker.stats.measured == 3
    # From now on the camera sees nothing: the frames at 50 and 60 ms are held, the one at
    # 70 ms is 30 ms after the last good frame (40 ms), more than max_lost.
    blank.update(range(6, 20))
    for _ in range(24):
        plant.step(pressure, 1e-3)
    assert plant.held == 4
    with pytest.raises(RuntimeError, match=r"no cilium for 0\.030 s > max_lost = 0\.025 s"):
        plant.step(pressure, 1e-3)

    blind = TrackedPlant(ModelPlant(params), lambda p: None, Tracker(scene.calibration()), 100)
    with pytest.raises(RuntimeError, match="could not measure the cilium at rest"):
        blind.reset()
    with pytest.raises(ValueError, match="fps must be finite and > 0"):
        TrackedPlant(model, camera, Tracker(scene.calibration()), 0.0)
    with pytest.raises(ValueError, match="pcc_camera needs a plant with a state"):
        pcc_camera(scene)(object())


# ---------------------------------------------------------------------------------------------
# The command


def test_track_video_command_writes_the_extract_csv(tmp_path, clip):
    runner = CliRunner()
    tracked_csv = tmp_path / "tracked.csv"
    extracted_csv = tmp_path / "extracted.csv"
    common = ["--threshold", "115"]
    tracked = runner.invoke(
        cli_video.app,
        ["track-video", str(clip.path), "-o", str(tracked_csv), "--no-live", *common],
    )
    assert tracked.exit_code == 0, tracked.output
    assert f"{FRAMES}/{FRAMES} frames measured" in tracked.output
    extracted = runner.invoke(
        cli_video.app,
        ["extract", str(clip.path), "-o", str(extracted_csv), "--no-progress", *common],
    )
    assert extracted.exit_code == 0, extracted.output
    ours, theirs = tracked_csv.read_text().splitlines(), extracted_csv.read_text().splitlines()
    assert ours[0] == ",".join(video.CSV_COLUMNS)
    assert len(ours) == FRAMES + 1
    # The same calibration (estimated, then its base pose refined, as extract does) and the
    # same rows, to the last digit written.
    assert ours == theirs
    assert video.read_curvatures(tracked_csv).summary.measured == FRAMES
    assert not list(tmp_path.glob(".*.tmp"))
    # Live, a few frames, through the main CLI: the panel shows q, latency and the drops.
    from cilia.cli import app

    shown = runner.invoke(app, ["track-video", str(clip.path), "--max-frames", "12", "--no-refine"])
    assert shown.exit_code == 0, shown.output
    assert "q1" in shown.output
    assert "latency" in shown.output
    assert "dropped" in shown.output
    assert "12/12 frames measured" in shown.output


def test_track_video_command_exit_codes_for_partial_runs(tmp_path, monkeypatch):
    scene = render.Scene(size=(320, 240), scale=18e3)
    rendered = render.render_video(tmp_path / "full.avi", trajectory(50), fps=FPS, scene=scene)
    cut = tmp_path / "cut.avi"
    data = rendered.path.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    output = tmp_path / "cut.csv"
    calibration = [
        "--scale",
        "18000",
        "--base",
        ",".join(f"{v:.6f}" for v in rendered.calibration.base),
        "--direction",
        "90",
    ]
    result = CliRunner().invoke(
        cli_video.app, ["track-video", str(cut), "-o", str(output), "--no-live", *calibration]
    )
    # Stopped early: the rows before the fault and a DECODE_ERROR row, as extract writes them.
    assert result.exit_code == 3, result.output
    assert "stopped early" in result.output
    assert output.read_text().splitlines()[-1].endswith("DECODE_ERROR")

    # Ctrl-C on a file: the rows so far in <stem>.partial.csv, exit code 3.
    class Interrupted(Tracker):
        def update(self, frame, time, *, index=None):
            if self.stats.frames == 10:
                raise KeyboardInterrupt
            return super().update(frame, time, index=index)

    monkeypatch.setattr(cli_video, "Tracker", Interrupted)
    output = tmp_path / "stopped.csv"
    result = CliRunner().invoke(
        cli_video.app,
        ["track-video", str(rendered.path), "-o", str(output), "--no-live", *calibration],
    )
    assert result.exit_code == 3, result.output
    assert "interrupted: partial results kept" in result.output
    assert not output.exists()
    assert video.read_curvatures(tmp_path / "stopped.partial.csv").summary.measured == 10
    assert not list(tmp_path.glob(".*.tmp"))


@pytest.mark.parametrize(
    ("arguments", "named"),
    [
        (["missing.mp4"], "VIDEO"),
        (["--camera", "97"], "--camera"),
        (["--camera", "-1"], "--camera"),
        ([], "VIDEO/--camera"),
        (["CLIP", "--camera", "0"], "VIDEO/--camera"),
        (["CLIP", "--max-frames", "0"], "--max-frames"),
        (["CLIP", "--search-margin", "-3"], "--search-margin"),
        (["CLIP", "--roi", "0,0,4,4"], "--roi"),
        (["CLIP", "--threshold", "300"], "--threshold"),
        (["CLIP", "-o", "CLIP"], "--output"),
    ],
)
def test_track_video_command_rejects_bad_input(tmp_path, clip, arguments, named):
    arguments = [str(clip.path) if a == "CLIP" else a for a in arguments]
    arguments = [str(tmp_path / a) if a == "missing.mp4" else a for a in arguments]
    result = CliRunner().invoke(cli_video.app, ["track-video", *arguments, "--no-live"])
    assert result.exit_code == 2, result.output
    assert named in result.output
    assert "Traceback" not in result.output


def test_window_only_changes_the_cost_with_a_calibration_roi(clip, decoded):
    # With the calibration's own ROI the fallback is that ROI, and windows stay inside it.
    roi = (40, 0, 600, 480)
    calibration = dataclasses.replace(clip.calibration, roi=roi)
    settings = EXACT["fixed threshold"]
    tracker = Tracker(calibration, settings)
    for _, stamp, image in decoded[:40]:
        tracked = tracker.update(image, stamp)
        full = video.measure_frame(image, calibration, settings)
        np.testing.assert_allclose(tracked.q, full.q, rtol=0, atol=1e-9)
        if tracked.window is not None:
            x, y, w, h = tracked.window
            assert x >= roi[0]
            assert y >= roi[1]
            assert x + w <= roi[0] + roi[2]
            assert y + h <= roi[1] + roi[3]
        else:
            assert tracked.analysed_pixels >= roi[2] * roi[3]
    assert tracker.stats.windowed > 30
