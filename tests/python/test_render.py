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


# ---------------------------------------------------------------------------------------------
# Scene conditions of a real rig: substrate, particles, drift, vignette, perspective


def _face_row(scene, u, tilt_deg):
    # Upright, unmirrored scene: model +x is +u, model +y is -v; the face line through the base
    # centre rises toward +u for a positive tilt.
    u0, v0 = scene.base_px
    return v0 - math.tan(math.radians(tilt_deg)) * (u - u0)


def _away_from(mask, distance):
    # Pixels farther than `distance` px from every nonzero pixel of `mask`.
    import cv2

    near = cv2.dilate((mask > 0).astype(np.uint8), np.ones((2 * distance + 1,) * 2, np.uint8))
    return near == 0


@pytest.mark.parametrize("level", [20.0, 120.0, 240.0])
def test_substrate_fills_the_half_plane_behind_the_tilted_face(level):
    # Darker than the cilium, between cilium and backlight, brighter than the backlight.
    tilt = 12.0
    scene = render.Scene(substrate=level, substrate_tilt=tilt, vignette=0.0, gradient=0.0)
    q = [300.0, 150.0]
    image = scene.image(q, np.random.default_rng(2)).astype(float)
    height, width = image.shape
    v, u = np.mgrid[0:height, 0:width]
    # Signed distance below the face line (px), along the line's normal.
    below = (v - _face_row(scene, u, tilt)) * math.cos(math.radians(tilt))
    free = _away_from(scene.coverage(q), 12)
    behind, ahead = free & (below > 5.0), free & (below < -5.0)
    assert behind.sum() > 20000
    assert ahead.sum() > 20000
    assert image[behind].mean() == pytest.approx(level, abs=0.3)
    assert image[behind].std() == pytest.approx(4.0, rel=0.15)
    assert image[ahead].mean() == pytest.approx(205.0, abs=0.3)
    # The holder stands in front of the substrate at the foreground grey.
    u0, v0 = scene.base_px
    depth = scene.holder[1] * scene.scale
    assert image[round(v0 + depth / 2), round(u0)] == pytest.approx(40.0, abs=15.0)


def test_substrate_edge_has_exact_area_coverage():
    # Without blur and noise, each column's substrate coverage sums to the length of the column
    # below the face line: (height - 0.5) - v_face(u), to the grey levels' rounding.
    tilt = -7.5
    scene = render.Scene(
        substrate=60.0, substrate_tilt=tilt, vignette=0.0, gradient=0.0, noise=0.0, blur=0.0
    )
    image = scene.image([np.nan, np.nan]).astype(float)
    height = image.shape[0]
    for u in (20, 100, 530, 610):
        covered = ((205.0 - image[:, u]) / (205.0 - 60.0)).sum()
        assert covered == pytest.approx((height - 0.5) - _face_row(scene, u, tilt), abs=0.02)
    # The half-plane is the substrate side of the face: darker pixels are below the line.
    v = np.arange(height)
    for u in (20, 610):
        assert np.all(image[v > _face_row(scene, u, tilt) + 1.0, u] == 60.0)
        assert np.all(image[v < _face_row(scene, u, tilt) - 1.0, u] == 205.0)


def test_particles_move_with_their_velocity_and_are_reproducible():
    scene = render.Scene(particles=24, noise=0.0, vignette=0.0, gradient=0.0, holder=None)
    none = [np.nan, np.nan]
    times = (0.0, 0.08)
    images = [scene.image(none, time=t, particle_seed=3).astype(float) for t in times]
    states = [scene.particle_states(t, seed=3) for t in times]
    assert states[0].shape == (24, 6)
    assert np.array_equal(states[0][:, 2:], states[1][:, 2:])
    radius, bubble = states[0][:, 4], states[0][:, 5]
    assert np.all((radius >= 1.5) & (radius <= 5.0))
    assert bubble.sum() == 8
    # Isolated discs well inside the frame at both times: the darkness centroid is the
    # particle's position, and it moves by velocity * dt (2-6 px here).
    tracked = 0
    for i in np.flatnonzero(bubble == 0):
        centres = [s[i, :2] for s in states]
        others = [np.delete(s[:, :2], i, axis=0) for s in states]
        if any(np.min(np.hypot(*(o - c).T)) < 20.0 for o, c in zip(others, centres, strict=True)):
            continue
        if any(np.any(c < 10.0) or c[0] > 630.0 or c[1] > 470.0 for c in centres):
            continue
        measured = []
        for image, (cu, cv) in zip(images, centres, strict=True):
            u0, v0 = round(cu) - 8, round(cv) - 8
            darkness = 205.0 - image[v0 : v0 + 17, u0 : u0 + 17]
            vv, uu = np.mgrid[v0 : v0 + 17, u0 : u0 + 17]
            measured.append(
                [(darkness * uu).sum() / darkness.sum(), (darkness * vv).sum() / darkness.sum()]
            )
            assert darkness.max() > 40.0
        assert measured[0] == pytest.approx(centres[0], abs=0.1)
        step = np.subtract(measured[1], measured[0])
        assert step == pytest.approx(states[0][i, 2:4] * 0.08, abs=0.1)
        assert 1.5 < np.hypot(*step) < 7.0
        tracked += 1
    assert tracked >= 3
    # Bubbles: a bright centre in a dark rim.
    for i in np.flatnonzero((bubble == 1) & (radius > 3.0)):
        cu, cv = states[0][i, :2]
        if 8 < cu < 632 and 8 < cv < 472:
            window = images[0][round(cv) - 6 : round(cv) + 7, round(cu) - 6 : round(cu) + 7]
            assert window.min() < 205.0 - 30.0
            assert images[0][round(cv), round(cu)] > 205.0 + 5.0
    # Reproducible for a seed, different for another.
    again = scene.image(none, time=0.08, particle_seed=3)
    assert np.array_equal(again, images[1].astype(np.uint8))
    assert not np.array_equal(scene.image(none, time=0.08, particle_seed=4), again)
    # Nothing but backlight without particles.
    plain = render.Scene(noise=0.0, vignette=0.0, gradient=0.0, holder=None).image(none)
    assert np.all(plain == 205)


def test_particles_pass_behind_the_cilium():
    # A particle's darkness never shows through the cilium: inside the silhouette the frame
    # with particles equals the one without.
    q = [300.0, 150.0]
    kwargs = dict(noise=0.0, blur=0.0, vignette=0.0, gradient=0.0)
    with_particles = render.Scene(particles=400, **kwargs)
    inside = with_particles.coverage(q) == 255
    states = with_particles.particle_states(0.5)
    u, v = np.rint(states[:, :2]).astype(int).T
    keep = (u >= 0) & (u < 640) & (v >= 0) & (v < 480)
    assert inside[v[keep], u[keep]].sum() >= 3  # some particles are behind the cilium
    image = with_particles.image(q, time=0.5)
    assert np.array_equal(image[inside], render.Scene(**kwargs).image(q)[inside])
    assert np.count_nonzero(image[~inside] != render.Scene(**kwargs).image(q)[~inside]) > 1000


@pytest.mark.parametrize("substrate", [None, 100.0])
def test_drift_scales_backlight_and_substrate(substrate):
    scene = render.Scene(
        drift=0.2, drift_period=4.0, substrate=substrate, noise=0.0, vignette=0.0, gradient=0.0
    )
    none = [np.nan, np.nan]
    for time, factor in ((0.0, 1.0), (1.0, 1.2), (3.0, 0.8), (5.0, 1.2)):
        image = scene.image(none, time=time).astype(float)
        assert image[:100, :].mean() == pytest.approx(205.0 * factor, abs=0.5)
        if substrate is not None:
            assert image[-60:, :].mean() == pytest.approx(100.0 * factor, abs=0.5)


def test_strong_vignette_renders_sensibly():
    scene = render.Scene(vignette=0.6, gradient=0.0, noise=0.0)
    q = [400.0, 200.0]
    image = scene.image(q).astype(float)
    # Corners at 40 % of the backlight, the centre at the full level; the cilium stays darker
    # than the darkest backlight, and nothing clips.
    assert image[0, 0] == pytest.approx(0.4 * 205.0, abs=1.0)
    assert image[240, 320] == pytest.approx(205.0, abs=0.5)
    free = _away_from(scene.coverage(q), 3)
    assert image[free].min() > 40.0 + 35.0
    assert image.min() >= 39.0
    assert image.max() <= 205.5


def test_perspective_fixes_the_centre_and_shrinks_the_far_side():
    for axis, index in (("u", 0), ("v", 1)):
        matrix = np.reshape(render.perspective(6.0, axis, size=(640, 480)), (3, 3))
        assert matrix[2, 2] == 1.0

        def rectify(uv, matrix=matrix):
            mapped = np.append(uv, 1.0) @ matrix.T
            return mapped[:2] / mapped[2]

        centre = np.array([319.5, 239.5])
        assert rectify(centre) == pytest.approx(centre, abs=1e-9)
        step = np.zeros(2)
        step[index] = 100.0
        # A camera-image span on the far (+) side covers more of the plane than on the near side.
        far = np.linalg.norm(rectify(centre + step) - centre)
        near = np.linalg.norm(rectify(centre - step) - centre)
        # A pinhole at distance f = 640 px: camera x = X cos(t) / (1 + X sin(t) / f).
        t = math.radians(6.0)
        assert far == pytest.approx(100.0 / (math.cos(t) - 100.0 * math.sin(t) / 640.0))
        assert near == pytest.approx(100.0 / (math.cos(t) + 100.0 * math.sin(t) / 640.0))
    assert render.perspective(0.0) == tuple(np.eye(3).ravel())


@pytest.mark.parametrize(("tilt", "axis"), [(8.0, "u"), (-6.0, "v")])
def test_homography_puts_the_ground_truth_on_the_silhouette_centre(tilt, axis):
    from scipy import ndimage

    homography = render.perspective(tilt, axis)
    scene = render.Scene(homography=homography, noise=0.0, vignette=0.0, gradient=0.0)
    calibration = scene.calibration()
    assert calibration.homography == pytest.approx(homography)
    q = np.array([300.0, 150.0])
    image = scene.image(q).astype(float)
    total = sum(LENGTHS)
    s = np.array([0.5e-3, 1.5e-3, 2.5e-3, 4e-3, 6e-3, 7.5e-3, total])
    centre = pcc.points(s, q, LENGTHS)
    phi = pcc.tangent_angle(s, q, LENGTHS)
    normal = np.stack([np.cos(phi), -np.sin(phi)], axis=-1)
    points = calibration.to_image(centre)
    # The camera image's normal to the silhouette is the image of the model normal.
    across = calibration.to_image(centre + 1e-5 * normal) - points
    across /= np.linalg.norm(across, axis=1, keepdims=True)
    offsets = np.arange(-30.0, 30.0, 0.02)
    shifted = 0.0
    for point, direction, rectified in zip(points, across, scene.to_rectified(centre), strict=True):
        path = point + offsets[:, None] * direction
        profile = ndimage.map_coordinates(image, [path[:, 1], path[:, 0]], order=1)
        dark = offsets[profile < (205.0 + 40.0) / 2.0]
        middle = (dark.min() + dark.max()) / 2.0
        assert abs(middle) < 0.15
        assert dark.max() - dark.min() == pytest.approx(36.0, rel=0.1)
        shifted = max(shifted, np.linalg.norm(rectified - point))
    # The warp moved the cilium by pixels: the test would see a missing warp.
    assert shifted > 1.5


def test_chessboard_corners_are_found_where_rendered_with_and_without_perspective():
    import cv2

    for homography in (None, render.perspective(6.0, "u"), render.perspective(-5.0, "v")):
        scene = render.Scene(homography=homography, noise=1.0)
        image = scene.target_image((9, 6), rng=np.random.default_rng(0))
        truth = scene.target_corners((9, 6))
        assert truth.shape == (54, 2)
        found, corners = cv2.findChessboardCorners(image, (9, 6))
        assert found
        criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
        corners = cv2.cornerSubPix(image, corners.reshape(-1, 1, 2), (7, 7), (-1, -1), criteria)
        error = np.linalg.norm(corners.reshape(-1, 2) - truth, axis=1)
        assert error.max() < 0.1
    # A given square side (m): 8 x 5 squares of 1 mm fit in 640 x 480 px at 36 px/mm.
    scene = render.Scene(noise=1.0)
    image = scene.target_image((7, 4), square=1e-3, rng=np.random.default_rng(1))
    truth = scene.target_corners((7, 4), square=1e-3)
    assert np.diff(truth[:2, 0])[0] == pytest.approx(36.0)
    found, corners = cv2.findChessboardCorners(image, (7, 4))
    assert found
    corners = cv2.cornerSubPix(image, corners.reshape(-1, 1, 2), (7, 7), (-1, -1), criteria)
    assert np.abs(corners.reshape(-1, 2) - truth).max() < 0.1


# ---------------------------------------------------------------------------------------------
# Motion blur


def _read_frames(path):
    with av.open(str(path)) as container:
        return [f.to_ndarray(format="gray") for f in container.decode(video=0)]


def test_motion_blur_is_the_mean_of_subframe_coverages(tmp_path):
    import cv2

    schedule = cilia.Trapezoid(delay=0.1)
    fps, exposure, subframes = 25.0, 0.03, 6

    def trajectory(t):
        return render.realistic_trajectory(t, schedule)

    times = np.arange(4, 12) / fps  # the fast rise of the bend
    scene = render.Scene(noise=0.0)
    q = trajectory(np.concatenate([[0.0], times]))[1:]
    # Frames at `times`: render from 0 and keep the ones on the rise.
    full_q = trajectory(np.arange(12) / fps)
    result = render.render_video(
        tmp_path / "blur.mkv",
        full_q,
        fps=fps,
        scene=scene,
        exposure=exposure,
        trajectory=trajectory,
        subframes=subframes,
    )
    assert result.exposure == exposure
    frames = _read_frames(result.path)[4:]
    light = scene.lighting()
    offsets = exposure * ((np.arange(subframes) + 0.5) / subframes - 0.5)
    moved = 0.0
    for frame, time, row in zip(frames, times, q, strict=True):
        sub_q = trajectory(time + offsets)
        coverage = np.mean([scene.coverage(r).astype(np.float32) for r in sub_q], axis=0) / 255
        alpha = cv2.GaussianBlur(coverage.astype(np.float32), (0, 0), scene.blur)
        expected = np.rint(np.clip(light - (light - 40.0) * alpha, 0, 255))
        difference = np.abs(frame.astype(float) - expected)
        assert difference.max() <= 1.0
        assert difference.mean() < 0.01
        moved = max(moved, np.abs(frame.astype(float) - scene.image(row).astype(float)).max())
    assert moved > 20.0  # the blur is visible: a sharp frame differs


def test_zero_exposure_is_the_plain_render(tmp_path):
    scene = render.Scene(noise=0.0, particles=10, drift=0.1)
    q = render.realistic_trajectory(np.arange(10) / 25.0 + 0.3)
    sharp = render.render_video(tmp_path / "a.mkv", q, scene=scene, seed=5)
    zero = render.render_video(
        tmp_path / "b.mkv",
        q,
        scene=scene,
        seed=5,
        exposure=0.0,
        trajectory=lambda t: render.realistic_trajectory(t + 0.3),
    )
    assert sharp.particle_seed == 5
    frames = _read_frames(sharp.path)
    for k, (a, b) in enumerate(zip(frames, _read_frames(zero.path), strict=True)):
        assert np.array_equal(a, b)
        # Frame k is the scene at time k / fps, particles from the render's seed.
        assert np.array_equal(a, scene.image(q[k], time=k / 25.0, particle_seed=5))


def test_motion_blur_of_a_layered_scene_averages_subframe_images(tmp_path):
    scene = render.Scene(
        noise=0.0, substrate=110.0, substrate_tilt=5.0, particles=30, particle_speed=200.0
    )
    fps, exposure, subframes = 25.0, 0.04, 4

    def trajectory(t):
        return render.realistic_trajectory(t + 0.3)

    q = trajectory(np.arange(5) / fps)
    result = render.render_video(
        tmp_path / "c.mkv",
        q,
        fps=fps,
        scene=scene,
        seed=2,
        exposure=exposure,
        trajectory=trajectory,
        subframes=subframes,
    )
    offsets = exposure * ((np.arange(subframes) + 0.5) / subframes - 0.5)
    for k, frame in enumerate(_read_frames(result.path)):
        sub_times = k / fps + offsets
        # Sub-frames before t = 0 see the trajectory at 0.
        images = [
            scene.image(trajectory(np.array([max(t, 0.0)]))[0], time=t, particle_seed=2)
            for t in sub_times
        ]
        images = np.array(images, dtype=float)
        # Each image is rounded on its own: within one grey level of the rounded mean.
        assert np.abs(frame - np.mean(images, axis=0)).max() <= 1.0
        assert np.abs(frame.astype(float) - images[0]).max() > 20.0


# ---------------------------------------------------------------------------------------------
# Validation of the new conditions


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(substrate=256.0), r"substrate must be None or a grey level in \[0, 255\]"),
        (dict(substrate=float("nan")), r"substrate must be None or a grey level"),
        (dict(substrate_tilt=45.0), r"substrate_tilt must be an angle in \(-45, 45\) \(deg\)"),
        (dict(particles=-1), r"particles must be an integer >= 0"),
        (dict(particles=2.5), r"particles must be an integer >= 0"),
        (dict(particle_speed=-1.0), r"particle_speed must be finite and >= 0 \(px/s\)"),
        (dict(drift=1.0), r"drift must be in \[0, 1\)"),
        (dict(drift=-0.1), r"drift must be in \[0, 1\)"),
        (dict(drift_period=0.0), r"drift_period must be finite and > 0 \(s\)"),
        (dict(homography=(1.0, 0.0, 0.0)), r"homography must be None or 9 finite numbers"),
        (dict(homography=(1.0,) * 9), "homography must be an invertible 3x3 matrix"),
        (
            dict(homography=(1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.01, 0.0, -1.0)),
            "horizon must lie outside the image",
        ),
    ],
)
def test_scene_rejects_bad_conditions(kwargs, message):
    with pytest.raises(ValueError, match=message):
        render.Scene(**kwargs)


def test_bad_motion_blur_targets_and_perspectives_are_rejected(tmp_path):
    q = np.zeros((3, 2))
    with pytest.raises(ValueError, match=r"exposure must be in \[0, 1 / fps\]"):
        render.render_video(tmp_path / "x.mkv", q, exposure=0.05, trajectory=lambda t: q)
    with pytest.raises(ValueError, match=r"exposure must be in \[0, 1 / fps\]"):
        render.render_video(tmp_path / "x.mkv", q, exposure=-0.01)
    with pytest.raises(ValueError, match="trajectory is required when exposure > 0"):
        render.render_video(tmp_path / "x.mkv", q, exposure=0.01)
    with pytest.raises(ValueError, match=r"subframes must be an integer >= 1"):
        render.render_video(tmp_path / "x.mkv", q, subframes=0)
    with pytest.raises(ValueError, match=r"trajectory\(times\) must return shape \(n, 2\)"):
        render.render_video(
            tmp_path / "x.mkv", q, exposure=0.01, trajectory=lambda t: np.zeros((2, 2))
        )
    assert not (tmp_path / "x.mkv").exists()
    scene = render.Scene()
    with pytest.raises(ValueError, match="pattern must be two integers >= 2"):
        scene.target_image((1, 6))
    with pytest.raises(ValueError, match=r"square must be None or finite and > 0 \(m\)"):
        scene.target_corners((9, 6), square=0.0)
    with pytest.raises(ValueError, match="square must let the board fit in the frame"):
        scene.target_image((9, 6), square=2e-3)
    with pytest.raises(ValueError, match=r"tilt_deg must be an angle in \(-45, 45\)"):
        render.perspective(50.0)
    with pytest.raises(ValueError, match="axis must be 'u' or 'v'"):
        render.perspective(5.0, "w")
    with pytest.raises(ValueError, match="time must be finite"):
        scene.image([0.0, 0.0], time=float("inf"))
