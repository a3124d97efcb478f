"""Tests of the PCC helper and the ground-truth renderer (cilia.pcc, cilia.render)."""

from __future__ import annotations

import math

import av
import numpy as np
import pytest
from scipy.integrate import cumulative_trapezoid

import cilia
from cilia import pcc, render, sync

LENGTHS = (3e-3, 5e-3)


# ---------------------------------------------------------------------------------------------
# pcc


def test_points_match_integrated_tangent_angle():
    # DESIGN.md §2: x' = sin(phi), y' = cos(phi); integrate numerically and compare.
    q = np.array([[640.0, 384.0], [-300.0, 150.0], [0.0, 0.0], [1e-9, -1e-9], [50.0, -384.0]])
    s = np.linspace(0.0, sum(LENGTHS), 40001)
    phi = pcc.tangent_angle(s, q, LENGTHS)
    x = cumulative_trapezoid(np.sin(phi), s, initial=0.0, axis=-1)
    y = cumulative_trapezoid(np.cos(phi), s, initial=0.0, axis=-1)
    expected = np.stack([x, y], axis=-1)
    assert np.max(np.abs(pcc.points(s, q, LENGTHS) - expected)) < 1e-11


def test_conventions_of_the_model_frame():
    # Straight: tip on +y at L1 + L2; q > 0 bends toward +x; a half turn of segment 1 ends at
    # (2/q1, 0) with the tangent pointing down.
    assert pcc.tip([0.0, 0.0], LENGTHS) == pytest.approx([0.0, 8e-3], abs=1e-18)
    assert pcc.tip([100.0, 0.0], LENGTHS)[0] > 0.0
    assert pcc.tip([-100.0, 0.0], LENGTHS)[0] < 0.0
    q1 = math.pi / LENGTHS[0]
    end = pcc.points(np.array([LENGTHS[0]]), [q1, 0.0], LENGTHS)[0]
    assert end == pytest.approx([2.0 / q1, 0.0], abs=1e-15)
    assert pcc.tangent_angle(np.array([LENGTHS[0]]), [q1, 0.0], LENGTHS)[0] == pytest.approx(
        math.pi
    )


def test_kernels_are_smooth_through_zero():
    # The Taylor branch and the closed form agree at the switch, and the naive forms' failure
    # region (t ~ 1e-8) is exact.
    t = np.array([0.1 - 1e-12, 0.1, 0.1 + 1e-12])
    assert np.ptp(pcc.sin_over_t(t)) < 1e-12
    assert np.ptp(pcc.versine_over_t(t)) < 1e-12
    assert pcc.versine_over_t(1e-8) == pytest.approx(5e-9, rel=1e-15)
    assert pcc.sin_over_t(0.0) == 1.0
    # Tip position is continuous (to first order) through q = 0.
    tips = pcc.tip(np.array([[-1e-6, 0.0], [0.0, 0.0], [1e-6, 0.0]]), LENGTHS)
    assert np.allclose(np.diff(tips[:, 0]), np.diff(tips[:, 0])[0], rtol=1e-6)


def test_pcc_shapes_and_errors():
    q = np.zeros((3, 4, 2))
    s, xy = pcc.backbone(q, LENGTHS, samples=11)
    assert s.shape == (11,)
    assert xy.shape == (3, 4, 11, 2)
    with pytest.raises(ValueError, match="lengths"):
        pcc.points(s, [0.0, 0.0], (3e-3, -1.0))
    with pytest.raises(ValueError, match="q must have shape"):
        pcc.points(s, [0.0, 0.0, 0.0], LENGTHS)
    with pytest.raises(ValueError, match=r"s must be .* \[0, L1 \+ L2\]"):
        pcc.points(np.array([0.0, 1.0]), [0.0, 0.0], LENGTHS)


# ---------------------------------------------------------------------------------------------
# Scene and coverage


def test_coverage_area_equals_the_silhouette_area():
    # Straight cilium, round tip: area = d (L1 + L2) + pi r^2 / 2, plus the holder.
    scene = render.Scene(noise=0.0, blur=0.0, base=(320.3, 400.6))
    coverage = scene.coverage([0.0, 0.0]).astype(float) / 255.0
    d, (w, h) = scene.diameter, scene.holder
    area = d * sum(LENGTHS) + math.pi * (d / 2) ** 2 / 2 + w * h
    assert coverage.sum() / scene.scale**2 == pytest.approx(area, rel=2e-3)
    # A bent one keeps the area (the swept disc only bends).
    bent = scene.coverage([500.0, 300.0]).astype(float) / 255.0
    assert bent.sum() == pytest.approx(coverage.sum(), rel=3e-3)


def test_edges_are_where_the_model_puts_them():
    # A horizontal cilium (direction 0): rows of its edges at v = 240.3 -+ r. Coverage summed
    # down a column puts each edge within 0.07 px (supersampling 8x rounds vertices to 1/8 px).
    scene = render.Scene(direction=0.0, base=(150.4, 240.3), noise=0.0, blur=0.0)
    coverage = scene.coverage([0.0, 0.0]).astype(float) / 255.0
    column = coverage[:, 300]
    radius = scene.diameter / 2 * scene.scale
    top = 239.5 - column[200:240].sum()
    bottom = 239.5 + column[240:280].sum()
    assert top == pytest.approx(240.3 - radius, abs=0.07)
    assert bottom == pytest.approx(240.3 + radius, abs=0.07)


def test_positive_curvature_bends_to_the_right_of_an_upright_cilium():
    scene = render.Scene(noise=0.0, blur=0.0)
    u0 = scene.base_px[0]
    for q, side in (([400.0, 200.0], 1.0), ([-400.0, -200.0], -1.0)):
        coverage = scene.coverage(q)
        columns = np.flatnonzero(coverage.max(axis=0) > 128)
        # Mass centre of the silhouette moves to the side of the bending.
        u = (coverage.sum(axis=0) * np.arange(coverage.shape[1])).sum() / coverage.sum()
        assert side * (u - u0) > 20.0
        assert columns.size > 0
    mirrored = render.Scene(noise=0.0, blur=0.0, mirror=True).coverage([400.0, 200.0])
    u = (mirrored.sum(axis=0) * np.arange(mirrored.shape[1])).sum() / mirrored.sum()
    assert u < u0 - 20.0


def test_image_levels_blur_and_noise():
    scene = render.Scene(vignette=0.0, gradient=0.0, noise=4.0, blur=1.0)
    image = scene.image([0.0, 0.0], np.random.default_rng(1)).astype(float)
    background = image[:50, :50]
    assert background.mean() == pytest.approx(205.0, abs=0.5)
    assert background.std() == pytest.approx(4.0, rel=0.1)
    u, v = (round(c) for c in scene.base_px)
    assert image[v - 100, u] == pytest.approx(40.0, abs=15.0)


def test_scene_rejects_bad_values():
    with pytest.raises(ValueError, match=r"size must be two integers >= 16"):
        render.Scene(size=(8, 480))
    with pytest.raises(ValueError, match=r"vignette must be in \[0, 1\)"):
        render.Scene(vignette=1.5)
    with pytest.raises(ValueError, match="tip must be 'round' or 'flat'"):
        render.Scene(tip="pointy")
    with pytest.raises(ValueError, match=r"scale must be finite and > 0"):
        render.Scene(scale=0.0)


# ---------------------------------------------------------------------------------------------
# Trajectory


def test_realistic_trajectory_follows_a_lagged_trapezoid():
    schedule = cilia.Trapezoid(delay=0.5)
    t = np.arange(0.0, 16.0, 0.01)
    q = render.realistic_trajectory(t, schedule)
    peak = np.array([1.92 / LENGTHS[0], 1.92 / LENGTHS[1]])
    # Starts straight, holds at the peak, rests straight: bending angles 0 .. 1.92 rad.
    assert np.all(q[t < 0.5] == 0.0)
    # The lag's ramp error tau * slope decays as exp(-dt / tau): gone (< 1e-6) 1.5 s into hold.
    holding = (t > 0.5 + 0.8 + 1.5) & (t < 0.5 + 4.0)
    assert np.allclose(q[holding], peak, rtol=1e-6)
    resting = (t > 0.5 + 6.0) & (t < 0.5 + 8.0)
    assert np.all(np.abs(q[resting] * LENGTHS) < 1e-6)
    # First-order lag on a ramp: at steady ramping, q lags the input by tau.
    ramp_end = 0.5 + 0.8
    u = np.interp(ramp_end - 0.08, [0.5, ramp_end], [0.0, 1.0])
    lagged = render.realistic_trajectory(np.array([ramp_end]), schedule)[0, 0] / peak[0]
    assert lagged == pytest.approx(u, abs=0.01)


def test_trajectory_rejects_bad_times():
    with pytest.raises(ValueError, match="increasing"):
        render.realistic_trajectory(np.array([0.0, 1.0, 0.5]))
    with pytest.raises(ValueError, match="time_constants"):
        render.realistic_trajectory(np.array([0.0, 1.0]), time_constants=(0.0, 1.0))


# ---------------------------------------------------------------------------------------------
# Video files and audio


@pytest.mark.parametrize("suffix", [".mp4", ".avi", ".mkv"])
def test_render_video_writes_a_readable_file(tmp_path, suffix):
    scene = render.Scene(size=(160, 120), scale=9e3)
    q = render.realistic_trajectory(np.arange(30) / 25.0)
    result = render.render_video(tmp_path / f"clip{suffix}", q, fps=25.0, scene=scene)
    with av.open(str(result.path)) as container:
        stream = container.streams.video[0]
        frames = [f.to_ndarray(format="gray") for f in container.decode(stream)]
    assert len(frames) == 30
    assert frames[0].shape == (120, 160)
    # The decoded frame is the rendered one up to compression: background near 205.
    assert np.median(frames[0]) == pytest.approx(np.median(scene.image(q[0])), abs=6)
    assert result.calibration.scale == 9e3
    assert result.times[-1] == pytest.approx(29 / 25.0)


def test_click_audio_beside_and_inside_the_video(tmp_path):
    scene = render.Scene(size=(64, 48), scale=3e3)
    schedule = cilia.Trapezoid(delay=0.37)
    q = np.zeros((250, 2))
    beside = render.render_video(tmp_path / "a.mp4", q, scene=scene, schedule=schedule, audio="wav")
    assert beside.audio_path == tmp_path / "a.mp4.wav"
    # 10 s: rises at 0.37 and 8.37, holds from 1.17, falls at 4.37, rests from 5.17 and 9.17.
    assert beside.clicks == pytest.approx([0.37, 1.17, 4.37, 5.17, 8.37, 9.17])
    samples, rate = sync.read_audio(beside.audio_path)
    assert rate == 44100
    assert samples.size == 10 * 44100
    inside = render.render_video(tmp_path / "b.mp4", q, scene=scene, schedule=schedule, audio="mux")
    with av.open(str(inside.path)) as container:
        assert len(container.streams.audio) == 1
        assert sum(1 for _ in container.decode(video=0)) == 250
    muxed, rate = sync.read_audio(inside.path)
    clicks = sync.detect_clicks(muxed, rate)
    assert clicks == pytest.approx(inside.clicks, abs=2e-3)


def test_render_video_rejects_bad_arguments(tmp_path):
    with pytest.raises(ValueError, match=r"q must have shape \(N, 2\)"):
        render.render_video(tmp_path / "x.mp4", np.zeros((3, 3)))
    with pytest.raises(ValueError, match="suffix"):
        render.render_video(tmp_path / "x.gif", np.zeros((3, 2)))
    with pytest.raises(ValueError, match="schedule is required"):
        render.render_video(tmp_path / "x.mp4", np.zeros((3, 2)), audio="wav")
