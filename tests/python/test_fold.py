"""Tests of folding cycles into one smooth cycle with derivatives (cilia.fold).

Ground truth: the renderer's realistic trajectory, a trapezoid (8-s period, 10/40/10 % rise,
hold, fall) through first-order lags of 0.08 s and 0.04 s, whose derivatives are exact from its
ODE: ``q' = (q_max shape - q) / tau`` and ``q'' = (q_max shape' - q') / tau``.

Tolerances, for six cycles at 25 fps (1200 samples) with white noise of 1 % of each channel's
range, 3 % gross outliers (+-30 % of the range) and 2 % NaN rows, period known:

* q: RMS error <= 0.5 % of the range. Noise alone gives sigma sqrt((2K + 1) / N) ~ 0.22 % for
  the K ~ 25 chosen by cross-validation; truncation adds a little at the corners (measured
  0.26-0.31 % over 8 seeds).
* q': RMS <= 4 % of its range (measured <= 2.9 %); noise alone gives ~1 %, the rest is the
  truncated series at the kinks where the valves switch. Away (> 0.3 s) from switches <= 2.5 %
  (measured <= 1.7 %).
* q'': RMS <= 8 % of its range (measured <= 6.0 %). q'' of a lagged trapezoid jumps at every
  switch; a Fourier series of order K leaves an RMS Gibbs error of about
  J sqrt(4 / (2 pi^2 K)) ~ 7 % of the range for jumps J ~ the range and K = 25, which no amount
  of data removes. Away from switches <= 4 % (measured <= 2.3 %).
* Period estimated from the data: within 0.01 s of 8 s (measured <= 2.5 ms).
"""

from __future__ import annotations

import numpy as np
import pytest
from typer.testing import CliRunner

import cilia
from cilia import cli_video, fold, render

PERIOD = 8.0
FPS = 25.0
DELAY = 0.37
LENGTHS = np.array([3e-3, 5e-3])
TAU = np.array([0.08, 0.04])
PEAK = 1.92 / LENGTHS
SCHEDULE = cilia.Trapezoid(delay=DELAY)


def true_cycle(times: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact q, q', q'' of the lagged trapezoid at times (s) after the first cycle."""
    q = render.realistic_trajectory(np.concatenate([[0.0], times]), SCHEDULE)[1:]
    shape = SCHEDULE.shape(times)[:, None]
    dq = (PEAK * shape - q) / TAU
    u = SCHEDULE.phase(times)
    slope = np.where(u < 0.1, 1.0, np.where((u >= 0.5) & (u < 0.6), -1.0, 0.0)) / (0.1 * PERIOD)
    ddq = (PEAK * slope[:, None] - dq) / TAU
    return q, dq, ddq


def noisy_cycles(seed: int):
    times = np.arange(round(6 * PERIOD * FPS)) / FPS
    q = render.realistic_trajectory(times, SCHEDULE)
    rng = np.random.default_rng(seed)
    spread = np.ptp(q, axis=0)
    noisy = q + rng.standard_normal(q.shape) * 0.01 * spread
    outliers = rng.random(times.size) < 0.03
    noisy[outliers] += rng.choice([-1.0, 1.0], size=(outliers.sum(), 1)) * 0.3 * spread
    noisy[rng.random(times.size) < 0.02] = np.nan
    return times, noisy, outliers, spread


def relative_rms(estimate: np.ndarray, truth: np.ndarray, mask=None) -> np.ndarray:
    error = estimate - truth
    if mask is not None:
        error = error[mask]
    return np.sqrt(np.mean(error**2, axis=0)) / np.ptp(truth, axis=0)


@pytest.mark.parametrize("seed", [0, 1])
def test_six_noisy_cycles_recover_the_true_cycle_and_its_derivatives(seed):
    times, noisy, outliers, spread = noisy_cycles(seed)
    fit = fold.fold(times, noisy, period=PERIOD, t0=DELAY)
    q, dq, ddq = true_cycle(DELAY + 2 * PERIOD + fit.time)
    distance = np.min(
        [
            np.abs((fit.time - o + PERIOD / 2) % PERIOD - PERIOD / 2)
            for o in SCHEDULE.switch_offsets()
        ],
        axis=0,
    )
    away = distance > 0.3
    assert np.all(relative_rms(fit.q, q) <= 0.005)
    assert np.all(relative_rms(fit.dq, dq) <= 0.04)
    assert np.all(relative_rms(fit.dq, dq, away) <= 0.025)
    assert np.all(relative_rms(fit.ddq, ddq) <= 0.08)
    assert np.all(relative_rms(fit.ddq, ddq, away) <= 0.04)
    # Outliers: nearly all gross ones rejected, no good sample lost.
    finite = np.isfinite(noisy)
    rejected = ~fit.inliers & finite
    assert rejected[outliers & finite[:, 0]].mean() >= 0.95
    assert rejected[~outliers].mean() <= 0.005
    # Cross-validation: the held-out error at the chosen order is the noise, barely more.
    for channel in range(2):
        assert 0.95 <= fit.cv_error[channel].min() / (0.01 * spread[channel]) <= 1.15
        assert fit.residual_std[channel] == pytest.approx(0.01 * spread[channel], rel=0.1)


def test_period_estimated_from_the_data():
    times, noisy, _, _ = noisy_cycles(2)
    assert fold.estimate_period(times, noisy) == pytest.approx(PERIOD, abs=0.01)
    fit = fold.fold(times, noisy, t0=DELAY)
    assert fit.period == pytest.approx(PERIOD, abs=0.01)
    q, _, _ = true_cycle(DELAY + 2 * PERIOD + fit.time)
    assert np.all(relative_rms(fit.q, q) <= 0.005)


def test_a_sinusoid_is_recovered_exactly_with_its_derivatives():
    # Order 1 on a noise-free sinusoid: coefficients, q' and q'' exact to rounding.
    period, omega = 2.5, 2 * np.pi / 2.5
    times = np.sort(np.random.default_rng(4).uniform(0.0, 10.0, 300))
    values = 3.0 + 2.0 * np.cos(omega * (times - 0.2)) - 0.5 * np.sin(omega * (times - 0.2))
    fit = fold.fold(times, values, period=period, t0=0.2, order=1, grid=50)
    t = 0.2 + fit.time
    assert fit.q[:, 0] == pytest.approx(
        3.0 + 2.0 * np.cos(omega * (t - 0.2)) - 0.5 * np.sin(omega * (t - 0.2))
    )
    assert fit.dq[:, 0] == pytest.approx(
        omega * (-2.0 * np.sin(omega * (t - 0.2)) - 0.5 * np.cos(omega * (t - 0.2)))
    )
    assert fit.ddq[:, 0] == pytest.approx(-(omega**2) * (fit.q[:, 0] - 3.0))
    # evaluate() is the same series at any time, periodically.
    later = np.array([1.0, 7.3, 100.0])
    assert fit.evaluate(later) == pytest.approx(fit.evaluate(later - 4 * period), abs=1e-12)
    assert fit.evaluate(t, derivative=1)[:, 0] == pytest.approx(fit.dq[:, 0])
    assert fit.outliers.tolist() == [0]


def test_nan_rows_are_ignored():
    times = np.arange(400) / 20.0
    values = np.sin(2 * np.pi * times / 5.0)
    values[::7] = np.nan
    fit = fold.fold(times, values, period=5.0, order=2)
    assert fit.inliers[::7].sum() == 0
    assert np.max(np.abs(fit.q[:, 0] - np.sin(2 * np.pi * fit.time / 5.0))) < 1e-9


def test_fold_rejects_bad_arguments():
    times = np.arange(100) / 10.0
    with pytest.raises(ValueError, match=r"period must be finite and > 0"):
        fold.fold(times, np.sin(times), period=-1.0)
    with pytest.raises(ValueError, match=r"values must have shape \(N,\) or \(N, C\)"):
        fold.fold(times, np.zeros(5), period=1.0)
    with pytest.raises(ValueError, match="cannot fit order 60"):
        fold.fold(times, np.sin(times), period=1.0, order=60)
    with pytest.raises(ValueError, match="folds must be an integer >= 2"):
        fold.fold(times, np.sin(times), period=1.0, folds=1)
    with pytest.raises(ValueError, match="no periodicity"):
        fold.estimate_period(times, times**2)


def test_fold_command_writes_the_cycle(tmp_path):
    times, noisy, _, _ = noisy_cycles(3)
    source = tmp_path / "curvatures.csv"
    lines = ["frame,time_s,q1_per_m,q2_per_m,rms1_m,rms2_m,points1,points2,length_ratio,flags"]
    for i, (t, (q1, q2)) in enumerate(zip(times, noisy, strict=True)):
        lines.append(f"{i},{t},{q1},{q2},0,0,100,100,1,")
    source.write_text("\n".join(lines) + "\n")
    output = tmp_path / "cycle.csv"
    figure = tmp_path / "folded.png"
    runner = CliRunner()
    result = runner.invoke(
        cli_video.app,
        [
            "fold",
            str(source),
            "--period",
            "8",
            "--t0",
            str(DELAY),
            "-o",
            str(output),
            "--figure",
            str(figure),
        ],
    )
    assert result.exit_code == 0, result.output
    data = np.genfromtxt(output, delimiter=",", names=True)
    assert data.size == 200
    q, dq, _ = true_cycle(DELAY + 2 * PERIOD + data["time_s"])
    assert relative_rms(np.stack([data["q1_per_m"], data["q2_per_m"]], axis=1), q).max() <= 0.005
    assert (
        relative_rms(np.stack([data["dq1_per_m_s"], data["dq2_per_m_s"]], axis=1), dq).max() <= 0.04
    )
    assert figure.stat().st_size > 10_000
    bad = runner.invoke(cli_video.app, ["fold", str(source), "--period", "-8"])
    assert bad.exit_code == 2
    assert "--period" in bad.output
    assert "Traceback" not in bad.output
