"""Tests of the pressure schedule and the click-based synchronisation (cilia.sync)."""

from __future__ import annotations

import numpy as np
import pytest

import cilia
from cilia import render, sync

FPS = 25.0
FRAME = 1.0 / FPS


def test_schedule_values_match_the_paper_wave():
    # The Rust core's TrapezoidWave::paper(8.0) doctest: 60 kPa half-way up the 0.8-s ramp,
    # 140 kPa holding, nothing at rest.
    schedule = cilia.Trapezoid()
    p = schedule.pressures(np.array([0.4, 2.0, 7.0, 4.4]))
    assert p[0, 0] == pytest.approx(60e3)
    assert p[1, 1] == pytest.approx(140e3)
    assert p[2] == pytest.approx([0.0, 0.0])
    assert p[3] == pytest.approx([60e3, 70e3])  # half-way down the fall
    assert schedule.switch_offsets() == pytest.approx([0.0, 0.8, 4.0, 4.8])


def test_schedule_delay_cycles_and_switch_times():
    schedule = cilia.Trapezoid(period=8.0, delay=1.0, cycles=2)
    assert schedule.switch_times(0.0, 100.0) == pytest.approx(
        [1.0, 1.8, 5.0, 5.8, 9.0, 9.8, 13.0, 13.8]
    )
    # Before the first and after the last cycle the valves rest.
    assert schedule.shape(np.array([0.5, 3.0, 11.0, 20.0])) == pytest.approx([0, 1, 1, 0])
    endless = cilia.Trapezoid(delay=1.0)
    assert endless.switch_times(-8.0, 0.0) == pytest.approx([-7.0, -6.2, -3.0, -2.2])
    assert endless.phase(np.array([1.0, 5.0, 9.0])) == pytest.approx([0.0, 0.5, 0.0])


def test_schedule_rejects_bad_values():
    with pytest.raises(ValueError, match=r"period must be finite and > 0"):
        cilia.Trapezoid(period=0.0)
    with pytest.raises(ValueError, match=r"rise \+ hold \+ fall must be <= 1"):
        cilia.Trapezoid(rise=0.5, hold=0.5, fall=0.1)
    with pytest.raises(ValueError, match="hold must be a fraction"):
        cilia.Trapezoid(hold=-0.1)
    with pytest.raises(ValueError, match="cycles must be None or an integer >= 1"):
        cilia.Trapezoid(cycles=0)


def test_detect_clicks_finds_onsets_to_a_millisecond():
    true = np.array([0.37, 1.17, 4.37, 5.17, 8.3712])
    track = render.click_track(true, 10.0, 44100, noise=0.01, seed=3)
    # A loud mains hum (10 % of the click level) is high-passed away.
    t = np.arange(track.size) / 44100
    track = track + 0.05 * np.sin(2 * np.pi * 50 * t)
    found = sync.detect_clicks(track, 44100)
    assert found.size == true.size
    assert np.max(np.abs(found - true)) < 1e-3


def test_detect_clicks_rejects_bad_arguments():
    with pytest.raises(ValueError, match=r"highpass must be in \(0, rate/2\)"):
        sync.detect_clicks(np.zeros(100), 1000, highpass=600.0)
    with pytest.raises(ValueError, match="rate must be a positive integer"):
        sync.detect_clicks(np.zeros(100), 0)
    assert sync.detect_clicks(np.zeros(10), 8000).size == 0


def test_click_sync_from_the_videos_own_audio_recovers_the_offset(tmp_path):
    # The acceptance check: a known offset of the schedule in video time, clicks muxed into
    # the video container, recovered to within one frame (1/25 s). In fact to ~1 ms.
    offset = 1.234
    schedule = cilia.Trapezoid(delay=offset, cycles=3)
    frames = round(26.0 * FPS)
    q = render.realistic_trajectory(np.arange(frames) / FPS, schedule)
    scene = render.Scene(size=(96, 72), scale=5e3)
    result = render.render_video(
        tmp_path / "clip.mp4", q, fps=FPS, scene=scene, schedule=schedule, audio="mux"
    )
    samples, rate = sync.read_audio(result.path)
    clicks = sync.detect_clicks(samples, rate)
    assert clicks.size == 12
    fit = sync.fit_offset(clicks, cilia.Trapezoid())
    assert abs(fit.offset - offset) < FRAME
    assert abs(fit.offset - offset) < 2e-3
    assert fit.matched.all()
    assert fit.rms_residual < 2e-3
    # The default trapezoid switches every 0.8 / 3.2 s: the clicks repeat every half period.
    assert fit.ambiguous


def test_click_sync_from_a_wav_with_spurious_and_missing_clicks(tmp_path):
    offset = 0.52
    schedule = cilia.Trapezoid(delay=offset, cycles=4)
    clicks = schedule.switch_times(0.0, 40.0)
    clicks = np.delete(clicks, [3, 9])  # two valve clicks not heard
    heard = np.sort(np.concatenate([clicks, [2.345, 17.9]]))  # two knocks that are no valve
    track = render.click_track(heard, 40.0, 16000, seed=5)
    path = sync.write_wav(tmp_path / "clicks.wav", track, 16000)
    samples, rate = sync.read_audio(path)
    found = sync.detect_clicks(samples, rate)
    assert found.size == heard.size
    fit = sync.fit_offset(found, cilia.Trapezoid())
    assert abs(fit.offset - offset) < 2e-3
    assert fit.matched.sum() == clicks.size


def test_half_period_ambiguity_is_resolved_by_the_curvatures():
    # The video starts during a hold: its first click closes the valve (start of the fall),
    # so "the first click opens the valve" picks the wrong half period, 4 s off. The bending
    # measured in the video tells which half is which.
    truth = cilia.Trapezoid(delay=-2.0)  # rise 2 s before the video starts
    clicks = truth.switch_times(0.0, 30.0)
    assert clicks[0] == pytest.approx(2.0)  # a fall
    guessed = sync.fit_offset(clicks, cilia.Trapezoid())
    assert guessed.ambiguous
    assert abs((guessed.offset - truth.delay) % 8.0 - 4.0) < 1e-6  # the wrong half period
    times = np.arange(0.0, 30.0, FRAME)
    # Curvatures of the cilium already bent at t = 0: simulate from rest 8 s earlier.
    q = render.realistic_trajectory(times + 8.0, truth.shifted(6.0))
    resolved = sync.fit_offset(clicks, cilia.Trapezoid(), curvature_times=times, curvatures=q)
    assert resolved.offset == pytest.approx(-2.0, abs=1e-6)
    assert resolved.schedule.pressures(np.array([1.0]))[0] == pytest.approx([120e3, 140e3])


def test_fit_offset_rejects_bad_input():
    with pytest.raises(ValueError, match="at least two click times"):
        sync.fit_offset([1.0], cilia.Trapezoid())
    with pytest.raises(ValueError, match=r"tolerance must be in \(0, 0.4\)"):
        sync.fit_offset([1.0, 2.0], cilia.Trapezoid(), tolerance=0.5)


def test_read_audio_errors(tmp_path):
    with pytest.raises(ValueError, match="is not a file"):
        sync.read_audio(tmp_path / "none.wav")
    bad = tmp_path / "bad.wav"
    bad.write_bytes(b"not a wav file at all")
    with pytest.raises(ValueError, match="cannot read WAV"):
        sync.read_audio(bad)
