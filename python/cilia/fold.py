"""Folding: many cycles of a periodic measurement into one smooth cycle (DESIGN.md §7).

The paper groups the six measured cycles "in a single cycle and fit[s] to a curve" (Sec. II-B,
Figs. 1D-E) and differentiates numerically for the identification (Sec. II-C). Here the cycle is
a truncated periodic Fourier series

    q(phi) = a_0 + sum_{k=1..K} a_k cos(2 pi k phi) + b_k sin(2 pi k phi),
    phi = (t - t0) / P mod 1,

fitted by least squares to all samples at once. Its time derivatives are analytic,
``q' = sum (2 pi k / P) (-a_k sin + b_k cos)`` and
``q'' = -sum (2 pi k / P)^2 (a_k cos + b_k sin)``, so the identification gets ``q'`` and ``q''``
from the fit instead of from raw finite differences (DESIGN.md §7: "derivatives from the fit").

* The period is given, or estimated: the autocorrelation's first major peak, refined by
  minimising the residual of a Fourier fit over the period.
* The order ``K`` is given, or chosen per channel by K-fold cross-validation (the order with
  the least held-out RMS error; ties go to the lower order).
* Outliers (mis-detected frames) are rejected iteratively: samples further than
  ``outlier_threshold`` robust standard deviations (1.4826 MAD) from the fit, and further than
  ``outlier_floor`` of the channel's range, are dropped and the fit repeated until the set is
  stable.
* NaN rows (frames the extraction could not measure) are ignored.

Accuracy (what the tests check, see ``tests/python/test_fold.py``): for white noise of standard
deviation ``sigma`` on ``N`` samples, the fit's error at a phase has variance about
``sigma^2 (2K + 1) / N``; the derivatives' about ``sigma^2 (2 pi / P)^2 sum_k 2 k^2 / N`` and
``sigma^2 (2 pi / P)^4 sum_k 2 k^4 / N``, which grow as ``K^3`` and ``K^5``: the second derivative
is the fragile one. A trapezoid through a first-order lag has a second derivative that jumps
where the valves switch, so a truncated series also has a Gibbs error there that no amount of
data removes.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize

__all__ = ["FoldResult", "estimate_period", "fold", "fourier_design"]


def fourier_design(phase: ArrayLike, order: int) -> NDArray[np.float64]:
    """Design matrix ``[1, cos 2 pi phi, sin 2 pi phi, ..., cos 2 pi K phi, sin 2 pi K phi]``.

    Parameters
    ----------
    phase : array_like, shape (N,) [-]
        Phases, in cycles; any real, the series is 1-periodic.
    order : int
        ``K`` >= 0.

    Returns
    -------
    ndarray, shape (N, 2K + 1) [-]
        One row per phase; column 0 is 1, columns ``2k - 1`` and ``2k`` are
        ``cos 2 pi k phi`` and ``sin 2 pi k phi``.

    Raises
    ------
    ValueError
        If ``order`` is not an integer >= 0.
    """
    if int(order) != order or order < 0:
        raise ValueError(f"order must be an integer >= 0, got {order!r}")
    angle = 2.0 * np.pi * np.asarray(phase, dtype=float).ravel()[:, None] * np.arange(1, order + 1)
    design = np.empty((angle.shape[0], 2 * order + 1))
    design[:, 0] = 1.0
    design[:, 1::2] = np.cos(angle)
    design[:, 2::2] = np.sin(angle)
    return design


def _series(
    coefficients: NDArray[np.float64], phase: NDArray[np.float64], period: float, derivative: int
):
    order = (coefficients.size - 1) // 2
    k = np.arange(1, order + 1)
    angle = 2.0 * np.pi * phase[:, None] * k
    a, b = coefficients[1::2], coefficients[2::2]
    omega = 2.0 * np.pi * k / period
    cos, sin = np.cos(angle), np.sin(angle)
    if derivative == 0:
        return coefficients[0] + cos @ a + sin @ b
    if derivative == 1:
        return (-sin * omega) @ a + (cos * omega) @ b
    if derivative == 2:
        return (-cos * omega**2) @ a + (-sin * omega**2) @ b
    raise ValueError(f"derivative must be 0, 1 or 2, got {derivative!r}")


@dataclass(frozen=True)
class FoldResult:
    """One smooth cycle fitted to many.

    Below, ``u`` is the unit of the folded values (e.g. 1/m for curvatures), ``M`` the number of
    points of the phase grid, ``N`` the number of input samples and ``C`` of channels.

    Parameters
    ----------
    period : float [s]
        Period.
    t0 : float [s]
        Time of phase 0.
    orders : tuple of int
        Fourier order per channel.
    coefficients : tuple of ndarray [u]
        ``[a_0, a_1, b_1, ..., a_K, b_K]`` per channel.
    phase : ndarray, shape (M,) [-]
        Grid of phases in [0, 1), in cycles.
    q : ndarray, shape (M, C) [u]
        The cycle on the grid.
    dq : ndarray, shape (M, C) [u/s]
        Its first time derivative on the grid.
    ddq : ndarray, shape (M, C) [u/s^2]
        Its second time derivative on the grid.
    residual_std : ndarray, shape (C,) [u]
        RMS residual of the inliers per channel.
    inliers : ndarray of bool, shape (N, C) [-]
        Which input samples the final fit used (False for NaN and rejected outliers).
    outliers : ndarray of int, shape (C,) [-]
        Finite samples rejected as outliers per channel (a count).
    cv_error : tuple of ndarray, optional [u]
        Cross-validated RMS error per order ``0..max_order`` and channel (empty when the order
        was given). Default ``()``.
    """

    period: float
    t0: float
    orders: tuple[int, ...]
    coefficients: tuple[NDArray[np.float64], ...]
    phase: NDArray[np.float64]
    q: NDArray[np.float64]
    dq: NDArray[np.float64]
    ddq: NDArray[np.float64]
    residual_std: NDArray[np.float64]
    inliers: NDArray[np.bool_]
    outliers: NDArray[np.int64]
    cv_error: tuple[NDArray[np.float64], ...] = field(default_factory=tuple)

    @property
    def time(self) -> NDArray[np.float64]:
        """Grid times within the cycle.

        ``phase * period``, shape ``(M,)``, in s.
        """
        return self.phase * self.period

    def phase_of(self, times: ArrayLike) -> NDArray[np.float64]:
        """Phase in [0, 1) of times.

        Parameters
        ----------
        times : array_like [s]
            Times.

        Returns
        -------
        ndarray [-]
            ``(times - t0) / period`` modulo 1, in cycles, the shape of ``times``.
        """
        x = (np.asarray(times, dtype=float) - self.t0) / self.period
        return x - np.floor(x)

    def evaluate(self, times: ArrayLike, derivative: int = 0) -> NDArray[np.float64]:
        """The fitted cycle (or a time derivative) at arbitrary times, periodically.

        Parameters
        ----------
        times : array_like, shape (N,) [s]
            Times.
        derivative : {0, 1, 2}, optional
            0: value; 1: first time derivative; 2: second. Default 0.

        Returns
        -------
        ndarray, shape (N, C) [u, u/s or u/s^2]
            The value (in the unit ``u`` of the folded values) or its derivative (per s, per s^2).

        Raises
        ------
        ValueError
            If ``derivative`` is not 0, 1 or 2.
        """
        phase = self.phase_of(np.asarray(times, dtype=float).ravel())
        return np.stack(
            [_series(c, phase, self.period, derivative) for c in self.coefficients], axis=1
        )


def _least_squares(design: NDArray[np.float64], values: NDArray[np.float64]) -> NDArray[np.float64]:
    # Normal equations: Fourier columns over many phases are nearly orthogonal, so X^T X is
    # well conditioned (condition number ~1 for evenly spread phases) and this is 10x faster
    # than an SVD-based solver; fall back to one for degenerate sampling.
    gram = design.T @ design
    try:
        return np.linalg.solve(gram, design.T @ values)
    except np.linalg.LinAlgError:
        coefficients, *_ = np.linalg.lstsq(design, values, rcond=None)
        return coefficients


def _robust_fit(
    design: NDArray[np.float64],
    values: NDArray[np.float64],
    usable: NDArray[np.bool_],
    threshold: float,
    iterations: int,
    floor: float,
) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
    """Least squares with iterative rejection beyond ``threshold`` robust standard deviations.

    Residuals below ``floor`` are never rejected: on nearly noise-free data the MAD scale is
    tiny and the truncation error of the series at sharp corners would otherwise count as
    outliers.
    """
    inliers = usable.copy()
    coefficients = _least_squares(design[inliers], values[inliers])
    for _ in range(iterations):
        residual = values - design @ coefficients
        residual[~usable] = np.nan
        central = residual[inliers]
        scale = 1.4826 * float(np.median(np.abs(central - np.median(central))))
        limit = max(threshold * scale, floor)
        if not limit > 0.0:
            break
        updated = usable & (np.abs(residual) <= limit)
        if updated.sum() <= design.shape[1] or np.array_equal(updated, inliers):
            break
        inliers = updated
        coefficients = _least_squares(design[inliers], values[inliers])
    return coefficients, inliers


def _cross_validate(
    phase: NDArray[np.float64], values: NDArray[np.float64], max_order: int, folds: int
) -> NDArray[np.float64]:
    """Held-out RMS error per order 0..max_order (interleaved folds).

    The orders are nested column sets of one design matrix: one QR factorisation per fold
    gives every order's least-squares fit (the leading block of R and of Q^T y).
    """
    full = fourier_design(phase, max_order)
    assignment = np.arange(phase.size) % folds
    errors = np.zeros(max_order + 1)
    for fold_index in range(folds):
        train = assignment != fold_index
        test = ~train
        if train.sum() <= full.shape[1]:
            return np.full(max_order + 1, np.inf)
        q_matrix, r_matrix = np.linalg.qr(full[train])
        projected = q_matrix.T @ values[train]
        for order in range(max_order + 1):
            columns = 2 * order + 1
            try:
                coefficients = np.linalg.solve(r_matrix[:columns, :columns], projected[:columns])
            except np.linalg.LinAlgError:
                errors[order] = np.inf
                continue
            residual = values[test] - full[test, :columns] @ coefficients
            errors[order] += float(residual @ residual)
    return np.sqrt(errors / phase.size)


def estimate_period(
    times: ArrayLike,
    values: ArrayLike,
    *,
    min_period: float | None = None,
    max_period: float | None = None,
    order: int = 15,
) -> float:
    """Period of a periodic signal sampled at (possibly irregular, NaN-holed) times.

    The channels are standardised and resampled on a uniform grid; the summed autocorrelation's
    highest peak in ``[min_period, max_period]`` is the coarse period. It is refined by
    minimising the residual of an order-``order`` Fourier fit over the period, within one grid
    step of the peak (the residual is smooth there and sharply minimal at the true period).

    Parameters
    ----------
    times : array_like, shape (N,) [s]
        Sample times, increasing.
    values : array_like, shape (N,) or (N, C) [u]
        Samples in any unit ``u``; NaN rows are ignored.
    min_period, max_period : float or None, optional [s]
        Search range. Defaults: 4 samples (of the median sample step) and half the record.
    order : int, optional
        Fourier order of the refinement, >= 1. Default 15.

    Returns
    -------
    float [s]
        Period.

    Raises
    ------
    ValueError
        If there are fewer than 16 finite samples, the times are not strictly increasing, fewer
        than two periods fit in the record or nothing periodic is found.
    """
    times = np.asarray(times, dtype=float).ravel()
    values = np.asarray(values, dtype=float).reshape(times.size, -1)
    good = np.isfinite(times) & np.all(np.isfinite(values), axis=1)
    times, values = times[good], values[good]
    if times.size < 16:
        raise ValueError(f"need at least 16 finite samples to estimate a period, got {times.size}")
    if np.any(np.diff(times) <= 0):
        raise ValueError("times must be strictly increasing")
    step = float(np.median(np.diff(times)))
    span = float(times[-1] - times[0])
    low = 4 * step if min_period is None else float(min_period)
    high = span / 2.0 if max_period is None else float(max_period)
    if not (0.0 < low < high <= span / 2.0 + 1e-12):
        raise ValueError(
            f"need 0 < min_period < max_period <= half the record ({span / 2:g} s), "
            f"got min_period={low!r}, max_period={high!r}"
        )
    grid = np.arange(times[0], times[-1], step)
    spread = values.std(axis=0)
    spread[spread == 0] = 1.0
    standard = (values - values.mean(axis=0)) / spread
    correlation = np.zeros(grid.size)
    for channel in standard.T:
        resampled = np.interp(grid, times, channel)
        size = 1 << math.ceil(math.log2(2 * grid.size))
        spectrum = np.fft.rfft(resampled, size)
        auto = np.fft.irfft(spectrum * np.conj(spectrum), size)[: grid.size]
        # Unbiased: divide by the number of overlapping samples per lag.
        correlation += auto / (grid.size - np.arange(grid.size))
    lags = np.arange(grid.size) * step
    # Past the central lobe: the autocorrelation of a periodic signal falls below zero before
    # it peaks again at the period (a smooth signal correlates strongly at short lags).
    below = np.flatnonzero(correlation < 0.0)
    start = lags[below[0]] if below.size else 0.0
    window = (lags >= max(low, start)) & (lags <= high)
    if not window.any():
        raise ValueError("the signal shows no periodicity in the search range")
    candidates = np.flatnonzero(window)
    # Local maxima only; a multiple of the period correlates about as well as the period
    # itself, so take the shortest lag whose peak is close to the best.
    inner = candidates[(candidates > 0) & (candidates < grid.size - 1)]
    peaks = inner[
        (correlation[inner] >= correlation[inner - 1])
        & (correlation[inner] >= correlation[inner + 1])
    ]
    if peaks.size == 0:
        raise ValueError("the signal shows no periodicity in the search range")
    best = float(correlation[peaks].max())
    if best <= 0.2 * correlation[0]:
        raise ValueError("the signal shows no periodicity in the search range")
    peak = int(peaks[np.flatnonzero(correlation[peaks] >= 0.9 * best)[0]])
    coarse = float(lags[peak])

    def residual(period: float) -> float:
        phase = (times - times[0]) / period
        design = fourier_design(phase, order)
        coefficients, *_ = np.linalg.lstsq(design, standard, rcond=None)
        r = standard - design @ coefficients
        return float(np.sum(r * r))

    # A period error dP shifts the last cycle by (span/P) dP: the residual's valley is ~P^2/span
    # wide, so search a few valley widths around the coarse peak.
    width = max(step, coarse * coarse / span)
    result = optimize.minimize_scalar(
        residual,
        bounds=(max(low, coarse - 2 * width), min(high * 2, coarse + 2 * width)),
        method="bounded",
        options={"xatol": 1e-6 * coarse},
    )
    return float(result.x)


def fold(
    times: ArrayLike,
    values: ArrayLike,
    *,
    period: float | None = None,
    t0: float = 0.0,
    order: int | None = None,
    max_order: int = 40,
    folds: int = 5,
    outlier_threshold: float = 4.0,
    outlier_floor: float = 0.01,
    max_iterations: int = 10,
    grid: int = 200,
) -> FoldResult:
    """Fold cycles into one and fit a smooth periodic curve with its derivatives.

    Parameters
    ----------
    times : array_like, shape (N,) [s]
        Sample times.
    values : array_like, shape (N,) or (N, C) [u]
        Samples in any unit ``u`` (e.g. curvatures ``q1, q2`` in 1/m); NaN samples are ignored.
    period : float or None, optional [s]
        Period, > 0; estimated with :func:`estimate_period` when omitted.
    t0 : float, optional [s]
        Time of phase 0, e.g. the start of a pressure rise (:mod:`cilia.sync`). Default 0.0.
    order : int or None, optional
        Fourier order ``K`` >= 0 for all channels; chosen per channel by cross-validation when
        omitted.
    max_order : int, optional
        Largest order tried by cross-validation, >= 1. Default 40.
    folds : int, optional
        Cross-validation folds, >= 2. Default 5.
    outlier_threshold : float, optional [-]
        Rejection threshold in robust standard deviations (1.4826 MAD), > 0 (``inf`` disables
        rejection). Default 4.0.
    outlier_floor : float, optional [-]
        Residuals below this fraction of a channel's range (1st to 99th percentile) are never
        rejected, >= 0. Default 0.01.
    max_iterations : int, optional
        Most rejection rounds, >= 0. Default 10.
    grid : int, optional
        Points of the output phase grid, >= 8. Default 200.

    Returns
    -------
    FoldResult
        The fitted cycle, its derivatives on the phase grid, the chosen orders and the
        inlier masks.

    Raises
    ------
    ValueError
        For bad arguments or too few finite samples for the order.
    """
    times = np.asarray(times, dtype=float).ravel()
    values = np.asarray(values, dtype=float)
    if values.ndim == 1:
        values = values[:, None]
    if values.ndim != 2 or values.shape[0] != times.size:
        raise ValueError(
            f"values must have shape (N,) or (N, C) with N = len(times) = {times.size}, "
            f"got {values.shape}"
        )
    if period is not None and not (math.isfinite(period) and period > 0.0):
        raise ValueError(f"period must be finite and > 0 (s), got {period!r}")
    if not math.isfinite(t0):
        raise ValueError(f"t0 must be finite (s), got {t0!r}")
    if order is not None and (int(order) != order or order < 0):
        raise ValueError(f"order must be None or an integer >= 0, got {order!r}")
    if int(max_order) != max_order or max_order < 1:
        raise ValueError(f"max_order must be an integer >= 1, got {max_order!r}")
    if int(folds) != folds or folds < 2:
        raise ValueError(f"folds must be an integer >= 2, got {folds!r}")
    if not (outlier_threshold > 0.0):
        raise ValueError(f"outlier_threshold must be > 0, got {outlier_threshold!r}")
    if not (math.isfinite(outlier_floor) and outlier_floor >= 0.0):
        raise ValueError(f"outlier_floor must be finite and >= 0, got {outlier_floor!r}")
    if int(max_iterations) != max_iterations or max_iterations < 0:
        raise ValueError(f"max_iterations must be an integer >= 0, got {max_iterations!r}")
    if int(grid) != grid or grid < 8:
        raise ValueError(f"grid must be an integer >= 8, got {grid!r}")
    finite_time = np.isfinite(times)
    if period is None:
        period = estimate_period(times[finite_time], values[finite_time])

    x = (times - t0) / period
    phase = np.where(finite_time, x - np.floor(np.where(finite_time, x, 0.0)), 0.0)
    grid_phase = np.arange(grid) / grid
    channels = values.shape[1]
    orders: list[int] = []
    coefficients: list[NDArray[np.float64]] = []
    inliers = np.zeros(values.shape, dtype=bool)
    cv_errors: list[NDArray[np.float64]] = []
    residual_std = np.zeros(channels)
    nans = np.zeros(channels, dtype=int)
    iterations = max_iterations if math.isfinite(outlier_threshold) else 0
    for c in range(channels):
        usable = finite_time & np.isfinite(values[:, c])
        nans[c] = int((~usable).sum())
        y = np.where(usable, values[:, c], 0.0)
        chosen = order
        trial = order if order is not None else max_order
        if usable.sum() <= 2 * trial + 1:
            raise ValueError(
                f"channel {c}: {int(usable.sum())} finite samples cannot fit order {trial} "
                f"(needs > {2 * trial + 1}); lower the order"
            )
        # Outliers first, at the largest order considered (it follows the shape best), then the
        # order on the inliers, then the final robust fit at that order.
        low, high = np.percentile(y[usable], [1.0, 99.0]) if usable.any() else (0.0, 0.0)
        floor = outlier_floor * float(high - low)
        _, kept = _robust_fit(
            fourier_design(phase, trial), y, usable, outlier_threshold, iterations, floor
        )
        if chosen is None:
            errors = _cross_validate(phase[kept], y[kept], max_order, folds)
            best = float(errors.min())
            # The lowest order within 0.5 % of the best error: the data cannot tell them apart.
            chosen = int(np.flatnonzero(errors <= best * 1.005)[0])
            cv_errors.append(errors)
        design = fourier_design(phase, chosen)
        fitted, kept = _robust_fit(design, y, usable, outlier_threshold, iterations, floor)
        residual = (y - design @ fitted)[kept]
        residual_std[c] = float(np.sqrt(np.mean(residual**2)))
        orders.append(chosen)
        coefficients.append(fitted)
        inliers[:, c] = kept

    q = np.stack([_series(cf, grid_phase, period, 0) for cf in coefficients], axis=1)
    dq = np.stack([_series(cf, grid_phase, period, 1) for cf in coefficients], axis=1)
    ddq = np.stack([_series(cf, grid_phase, period, 2) for cf in coefficients], axis=1)
    return FoldResult(
        period=float(period),
        t0=float(t0),
        orders=tuple(orders),
        coefficients=tuple(coefficients),
        phase=grid_phase,
        q=q,
        dq=dq,
        ddq=ddq,
        residual_std=residual_std,
        inliers=inliers,
        outliers=(~inliers).sum(axis=0) - nans,
        cv_error=tuple(cv_errors),
    )
