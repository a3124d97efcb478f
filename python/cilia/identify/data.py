"""Identification data: measured curvatures and pressures turned into regression rows.

A row is one sample time with the curvatures ``q``, their rates ``q'`` and accelerations
``q''`` and the pressures ``P`` there (SI units: 1/m, 1/m/s, 1/m/s^2, Pa). Derivatives come
from the smooth periodic fit of :mod:`cilia.fold` (DESIGN.md §7: the cycles folded into one by
phase and fitted by a truncated Fourier series) or from Savitzky-Golay filtering of the raw
samples (``scipy.signal.savgol_filter``), never from finite differences of noisy data.

The pressure input is the wave driving the valves (a :class:`~cilia.Trapezoid`), measured
pressures at their own times (:class:`PressureRecord`), a function of times, or samples at the
curvature times; the validation simulation replays the same input.

The fold needs the period (DESIGN.md §7: "period known"). A trapezoid carries it; any other
input gives it through its switch edges, which a valve's pressure shows sharply even in a
single cycle; the curvatures' autocorrelation (two cycles or more) is the last resort.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

from cilia import fold as folding
from cilia.simulation import Trapezoid

Array = NDArray[np.float64]

# --- pressure input -------------------------------------------------------------------------


@dataclass(frozen=True)
class PressureRecord:
    """Measured pressures at their own times, linearly interpolated in between.

    Calling the record with times returns the pressures there, shape ``(T, 2)`` (Pa); outside
    the record's span it holds the end values, so :func:`identification_data` and
    :meth:`IdentificationData.from_derivatives` refuse rows outside the span (no silent
    extrapolation of measured data).

    Parameters
    ----------
    time : array_like, shape (M,) [s]
        Strictly increasing, finite times, M >= 2.
    pressure : array_like, shape (M, 2) [Pa]
        Gauge pressures ``(P1, P2)``, finite.

    Raises
    ------
    ValueError
        For fewer than two times, non-finite or non-increasing times, a pressure array of the
        wrong shape, or non-finite pressures.
    """

    time: Array
    pressure: Array

    def __post_init__(self) -> None:
        t = np.asarray(self.time, dtype=float).ravel()
        p = np.asarray(self.pressure, dtype=float)
        if t.size < 2 or not np.all(np.isfinite(t)) or np.any(np.diff(t) <= 0.0):
            raise ValueError(
                f"pressure times must be >= 2 finite, strictly increasing times (s), got {t.size}"
            )
        if p.shape != (t.size, 2):
            raise ValueError(
                f"pressure must have shape (M, 2) with M = {t.size} times, got {p.shape}"
            )
        if not np.all(np.isfinite(p)):
            raise ValueError("pressure must be finite (no NaN or inf)")
        object.__setattr__(self, "time", t)
        object.__setattr__(self, "pressure", p)

    def __call__(self, times: ArrayLike) -> Array:
        """Pressures (Pa) at ``times``, shape ``(T, 2)``."""
        t = np.atleast_1d(np.asarray(times, dtype=float))
        return np.stack([np.interp(t, self.time, self.pressure[:, i]) for i in range(2)], axis=1)


PressureInput = Trapezoid | PressureRecord | Callable[[Array], ArrayLike]


def _pressure_function(pressure: Any, time: Array) -> tuple[Any, float | None]:
    """``pressure`` as a callable of times plus its period if it has one."""
    if isinstance(pressure, Trapezoid):
        return pressure, pressure.period
    if isinstance(pressure, PressureRecord):
        return pressure, None
    if callable(pressure):
        return pressure, None
    try:
        arr = np.asarray(pressure, dtype=float)
    except (TypeError, ValueError):
        raise ValueError(
            "pressure must be a cilia.Trapezoid, a PressureRecord, a function of times, or an "
            "(N, 2) array of pressures (Pa) at the sample times"
        ) from None
    if arr.shape != (time.size, 2):
        raise ValueError(
            f"pressure samples must have shape (N, 2) with N = len(time) = {time.size}, "
            f"got {arr.shape}"
        )
    return PressureRecord(time, arr), None


def _covered(source: Any, times: Array) -> None:
    """A pressure record must cover the rows (no silent extrapolation of measured data)."""
    if isinstance(source, PressureRecord) and times.size:
        first, last = source.time[0], source.time[-1]
        slack = 1e-9 * max(1.0, abs(last - first))
        if times[0] < first - slack or times[-1] > last + slack:
            raise ValueError(
                f"sample times [{times[0]:g}, {times[-1]:g}] s reach outside the pressure "
                f"record [{first:g}, {last:g}] s"
            )


def _pressure_at(source: Any, times: Array) -> Array:
    try:
        values = source(times)
    except Exception as error:
        raise ValueError(f"pressure(times) failed: {error}") from error
    values = np.asarray(values, dtype=float)
    if values.shape != (times.size, 2):
        raise ValueError(
            f"pressure(times) must return shape (T, 2) for T = {times.size} times, "
            f"got {values.shape}"
        )
    if not np.all(np.isfinite(values)):
        raise ValueError("pressure must be finite (no NaN or inf) at the sample times")
    return values


# --- data -----------------------------------------------------------------------------------


@dataclass(frozen=True)
class IdentificationData:
    """The rows of the regression and the measurement they come from.

    Made by :func:`identification_data` (derivatives from a fold or a filter) or
    :meth:`from_derivatives` (derivatives already known); the fields are the constructor's
    arguments.

    Parameters
    ----------
    time : ndarray, shape (N,) [s]
        Row times.
    q, qd, qdd : ndarray, shape (N, 2) [1/m, 1/(m s), 1/(m s^2)]
        Curvatures and their first two time derivatives at the rows (from the smooth fit or
        the filter, not the raw samples).
    pressure : ndarray, shape (N, 2) [Pa]
        Pressures at the rows.
    method : str
        How the derivatives were obtained (fold orders and period, or the filter).
    measured_time : ndarray, shape (M,) [s]
        Times of the measured samples.
    measured_q : ndarray, shape (M, 2) [1/m]
        The measured curvatures, NaN where a frame was not measured.
    noise : ndarray, shape (2,) [1/m]
        RMS difference between the measured samples and the smooth curve: an estimate of the
        measurement noise.
    source : object
        The pressure input (a :class:`~cilia.Trapezoid`, :class:`PressureRecord` or a
        function of times), used by the validation simulation.
    fold : FoldResult or None, optional
        The fold, when the derivatives came from one. Default None.
    dropped : int, optional
        Measured samples that give no row (NaN, or too close to a gap for the filter).
        Default 0.
    effective_rows : tuple of float or None, optional [-]
        Independent values per segment among the rows, for the residual's degrees of freedom
        in the standard errors: the number of distinct phases for a fold (a phase measured in
        every cycle gives the same fitted row each time), ``N (p + 1) / w`` for a
        Savitzky-Golay filter of order ``p`` and window ``w`` (overlapping windows). Default
        None: every row independent.
    """

    time: Array
    q: Array
    qd: Array
    qdd: Array
    pressure: Array
    method: str
    measured_time: Array
    measured_q: Array
    noise: Array
    source: Any = field(repr=False)
    fold: folding.FoldResult | None = field(default=None, repr=False)
    dropped: int = 0
    effective_rows: tuple[float, float] | None = None

    @property
    def rows(self) -> int:
        """Number of sample times.

        Each sample time gives one regression row per segment (``int``, ``N``).
        """
        return int(self.time.size)

    def pressure_at(self, times: ArrayLike) -> Array:
        """The pressure input at arbitrary times.

        Parameters
        ----------
        times : array_like, shape (T,) [s]
            Times; a scalar is taken as one time.

        Returns
        -------
        ndarray, shape (T, 2) [Pa]
            The pressures ``(P1, P2)`` of :attr:`source` at ``times``.

        Raises
        ------
        ValueError
            If the pressure input fails, returns the wrong shape or non-finite values.
        """
        return _pressure_at(self.source, np.atleast_1d(np.asarray(times, dtype=float)))

    @classmethod
    def from_derivatives(
        cls,
        time: ArrayLike,
        q: ArrayLike,
        qd: ArrayLike,
        qdd: ArrayLike,
        pressure: PressureInput | ArrayLike,
        *,
        method: str = "given",
    ) -> IdentificationData:
        """Rows whose derivatives are already known (e.g. the cycle written by ``cilia fold``).

        The rows are also the measurement the validation compares with (``measured_time`` and
        ``measured_q`` are ``time`` and ``q``, ``noise`` is zero).

        Parameters
        ----------
        time : array_like, shape (N,) [s]
            Row times, finite and strictly increasing.
        q : array_like, shape (N, 2) [1/m]
            Curvatures, finite.
        qd : array_like, shape (N, 2) [1/(m s)]
            Curvature rates, finite.
        qdd : array_like, shape (N, 2) [1/(m s^2)]
            Curvature accelerations, finite.
        pressure : Trapezoid, PressureRecord, callable or array_like [Pa]
            The pressure input, as for :func:`identification_data`: the wave driving the
            valves, measured pressures at their own times (which must cover ``time``), a
            function of times returning ``(T, 2)``, or an ``(N, 2)`` array at ``time``.
        method : str, optional
            How the derivatives were obtained, for the report. Default ``'given'``.

        Returns
        -------
        IdentificationData
            The rows, with ``fold=None`` and ``dropped=0``.

        Raises
        ------
        ValueError
            For mismatched shapes, non-finite values, fewer than 16 rows, or a pressure record
            that does not cover the rows.
        """
        t = _times(time)
        arrays = {}
        for name, value in (("q", q), ("qd", qd), ("qdd", qdd)):
            arr = np.asarray(value, dtype=float)
            if arr.shape != (t.size, 2):
                raise ValueError(
                    f"{name} must have shape (N, 2) with N = len(time) = {t.size}, got {arr.shape}"
                )
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be finite (no NaN or inf)")
            arrays[name] = arr
        _enough(t.size)
        source, _ = _pressure_function(pressure, t)
        _covered(source, t)
        return cls(
            time=t,
            q=arrays["q"],
            qd=arrays["qd"],
            qdd=arrays["qdd"],
            pressure=_pressure_at(source, t),
            method=method,
            measured_time=t,
            measured_q=arrays["q"],
            noise=np.zeros(2),
            source=source,
        )


_MIN_ROWS = 16


def _require_excitation(data: IdentificationData) -> None:
    """Refuses data whose pressure never changes on a segment: k and d cannot be told apart."""
    for i in range(2):
        if np.ptp(data.pressure[:, i]) == 0.0:
            raise ValueError(
                f"the pressure of segment {i + 1} is constant ({data.pressure[0, i]:g} Pa): "
                "with no excitation k and d cannot be told apart; drive the valves"
            )


def _enough(count: int) -> None:
    if count < _MIN_ROWS:
        raise ValueError(f"need at least {_MIN_ROWS} measured samples, got {count}")


def _times(time: ArrayLike) -> Array:
    try:
        t = np.asarray(time, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("time must be a 1-d array of times (s)") from None
    if t.ndim != 1:
        raise ValueError(f"time must be a 1-d array of times (s), got shape {t.shape}")
    if not np.all(np.isfinite(t)):
        raise ValueError("time must be finite (no NaN or inf); drop unmeasured rows from q")
    if t.size > 1 and np.any(np.diff(t) <= 0.0):
        raise ValueError("time must be strictly increasing")
    return t


def identification_data(
    time: ArrayLike,
    q: ArrayLike,
    pressure: PressureInput | ArrayLike,
    *,
    derivatives: str = "fold",
    period: float | None = None,
    t0: float = 0.0,
    order: int | None = None,
    max_order: int = 40,
    window: int = 9,
    polyorder: int = 3,
) -> IdentificationData:
    """Rows for :func:`identify` from measured curvatures and the pressure input.

    Parameters
    ----------
    time : array_like, shape (N,) [s]
        Sample times, finite and strictly increasing.
    q : array_like, shape (N, 2) [1/m]
        Measured curvatures. Rows with NaN (frames the extraction could not measure) give
        no regression row; the fold ignores them, the filter treats them as gaps.
    pressure : Trapezoid, PressureRecord, callable or array_like [Pa]
        The pressures: the wave driving the valves, measured pressures at their own times
        (which must cover the rows), a function of times returning ``(T, 2)``, or an ``(N, 2)``
        array at the sample times.
    derivatives : {'fold', 'savgol'}, optional
        ``'fold'`` (default): the cycles are folded into one smooth periodic Fourier fit
        (:func:`cilia.fold.fold`) and ``q, q', q''`` are the fit's at the sample times.
        ``'savgol'``: Savitzky-Golay filtering of the raw samples (needs uniform sampling).
    period : float or None, optional [s]
        Period for the fold, > 0. Default None: the wave's period for a
        :class:`~cilia.Trapezoid`, else inferred from the pressure's switch edges (several
        cycles: the mean distance between matching edges; a single cycle: the record's span,
        when the pressure starts and ends at the same level), else estimated from the
        curvatures' autocorrelation (at least two cycles).
    t0 : float, optional [s]
        Phase origin of the fold. Default 0.
    order : int or None, optional
        Fourier order of the fold. Default None: chosen by cross-validation up to
        ``max_order``.
    max_order : int, optional
        Largest Fourier order the fold's cross-validation considers. Default 40.
    window : int, optional
        Savitzky-Golay window (odd, in samples), for ``'savgol'``. Default 9. Samples within
        ``window // 2`` of a gap or of the record's ends give no row (the filter's edge
        estimates of ``q''`` are poor).
    polyorder : int, optional
        Savitzky-Golay polynomial order, ``2 <= polyorder < window``. Default 3.

    Returns
    -------
    IdentificationData
        One row per measured sample time that gives one (finite for the fold; away from gaps
        and the record's ends for the filter), with ``q, q', q''``, the pressures there, the
        noise estimate and the rows' effective number for the standard errors.

    Raises
    ------
    ValueError
        Mismatched lengths, non-finite times or pressures, too few finite samples, irregular
        sampling for the filter, a period that cannot be inferred (the message says to pass
        ``period=``), or bad options (the message names the argument).
    """
    t = _times(time)
    try:
        measured = np.asarray(q, dtype=float)
    except (TypeError, ValueError):
        raise ValueError("q must be an (N, 2) array of curvatures (1/m)") from None
    if measured.shape != (t.size, 2):
        raise ValueError(
            f"q must have shape (N, 2) with N = len(time) = {t.size}, got {measured.shape}"
        )
    if np.any(np.isinf(measured)):
        raise ValueError("q must not hold inf (NaN marks an unmeasured frame)")
    finite = np.all(np.isfinite(measured), axis=1)
    _enough(int(finite.sum()))
    source, source_period = _pressure_function(pressure, t)
    if derivatives == "fold":
        use_period = period if period is not None else source_period
        if use_period is not None and not (math.isfinite(use_period) and use_period > 0.0):
            raise ValueError(f"period must be finite and > 0 (s), got {use_period!r}")
        origin = ""
        if use_period is None:
            use_period, origin = _infer_period(source, t[finite], measured[finite])
        fit = folding.fold(
            t[finite], measured[finite], period=use_period, t0=t0, order=order, max_order=max_order
        )
        rows = t[finite]
        values = [fit.evaluate(rows, derivative=k) for k in range(3)]
        noise = np.asarray(fit.residual_std, dtype=float)
        method = (
            f"fold: Fourier orders {fit.orders[0]}, {fit.orders[1]}, period {fit.period:.6g} s"
            + (f" ({origin})" if origin else "")
        )
        dropped = int((~finite).sum())
        # Each phase repeats once per cycle with the same fitted values: the rows hold as many
        # independent values as there are distinct phases.
        distinct = np.unique(np.round(fit.phase_of(rows) * 1e6)).size
        effective = (float(distinct), float(distinct))
    elif derivatives == "savgol":
        rows, values, noise = _savgol(t, measured, finite, window, polyorder)
        fit = None
        method = f"savgol: window {window} samples, polynomial order {polyorder}"
        dropped = int(t.size - rows.size)
        _enough(rows.size)
        effective = (rows.size * (polyorder + 1.0) / window,) * 2
    else:
        raise ValueError(f"derivatives must be 'fold' or 'savgol', got {derivatives!r}")
    _covered(source, rows)
    return IdentificationData(
        time=rows,
        q=values[0],
        qd=values[1],
        qdd=values[2],
        pressure=_pressure_at(source, rows),
        method=method,
        measured_time=t,
        measured_q=measured,
        noise=noise,
        source=source,
        fold=fit,
        dropped=dropped,
        effective_rows=(float(effective[0]), float(effective[1])),
    )


# Edges are found with hysteresis between these fractions of each channel's range (noise near
# the threshold must not count as switches); an edge's time is where the pressure crosses the
# middle of the range, interpolated linearly between samples (exact on a sampled linear ramp).
_LOW_LEVEL, _HIGH_LEVEL = 0.25, 0.75
# Matching edges must be this regular (relative spread of their distances) to give a period,
# and a single cycle's ends must agree within this fraction of the range.
_EDGE_TOLERANCE = 0.02


def _edges(time: Array, values: Array) -> tuple[Array, Array]:
    """Rising and falling switch times (s) of one sampled pressure channel."""
    low, high = float(np.min(values)), float(np.max(values))
    spread = high - low
    rising: list[float] = []
    falling: list[float] = []
    if not spread > 0.0:
        return np.zeros(0), np.zeros(0)
    middle = low + 0.5 * spread
    state: bool | None = None
    last = 0  # last sample in the current state
    for k, v in enumerate(values):
        if v >= low + _HIGH_LEVEL * spread:
            new = True
        elif v <= low + _LOW_LEVEL * spread:
            new = False
        else:
            continue
        if state is not None and new != state:
            # The last crossing of the middle between the two definite samples.
            segment = values[last : k + 1] - middle
            above = segment > 0.0
            m = last + int(np.flatnonzero(above[:-1] != above[1:])[-1])
            v0, v1 = values[m], values[m + 1]
            edge = time[m] + (middle - v0) / (v1 - v0) * (time[m + 1] - time[m])
            (rising if new else falling).append(float(edge))
        state = new
        last = k
    return np.asarray(rising), np.asarray(falling)


def _pressure_period(time: ArrayLike, pressure: ArrayLike) -> tuple[float, str]:
    """The period of a sampled valve pressure, from its switch edges.

    Several cycles: the mean distance between matching edges (rise to rise, fall to fall, per
    channel), which must be regular; otherwise the pressure's autocorrelation
    (:func:`cilia.fold.estimate_period`). A single cycle (no edge repeats): the record's span,
    provided the pressure starts and ends at the same level. A single cycle is thus assumed to be
    the whole record: a record of ``N`` samples ``h`` apart that stops one sample before the
    next cycle gives ``(N - 1) h``, one step short (harmless for the fold when the ends lie on a
    plateau, where the cilium is at rest); a record of less than two cycles, or of part of one,
    that starts and ends on the same plateau is taken for one cycle (pass ``period=`` then).

    Parameters
    ----------
    time : array_like, shape (M,)
        Sample times (s), strictly increasing.
    pressure : array_like, shape (M, C)
        Pressures (Pa), one column per valve.

    Returns
    -------
    period : float
        Period (s).
    origin : str
        How it was found, in words.

    Raises
    ------
    ValueError
        When the pressure never switches, or switches irregularly, or holds a single cycle
        that does not start and end at the same level.
    """
    t = np.asarray(time, dtype=float).ravel()
    p = np.asarray(pressure, dtype=float).reshape(t.size, -1)
    distances: list[Array] = []
    single = True
    ends_match = True
    switched = False
    for channel in p.T:
        rising, falling = _edges(t, channel)
        spread = float(np.ptp(channel))
        if rising.size + falling.size:
            switched = True
            ends_match &= abs(float(channel[-1] - channel[0])) <= _EDGE_TOLERANCE * spread
        for edges in (rising, falling):
            if edges.size >= 2:
                single = False
                distances.append(np.diff(edges))
    if not switched:
        raise ValueError("the pressure never switches (no valve edge in the record)")
    if not single:
        d = np.concatenate(distances)
        mean = float(np.mean(d))
        if float(np.ptp(d)) <= _EDGE_TOLERANCE * mean:
            return mean, f"inferred from {d.size + len(distances)} valve switch edges"
        try:
            estimate = folding.estimate_period(t, p)
        except ValueError as error:
            raise ValueError(
                f"the valve switch edges are irregular (distances {np.min(d):.4g} to "
                f"{np.max(d):.4g} s) and the pressure's autocorrelation gives no period "
                f"({error})"
            ) from None
        return estimate, "inferred from the pressure's autocorrelation"
    if not ends_match:
        raise ValueError(
            "the pressure switches but no edge repeats (less than two cycles), and it does not "
            "start and end at the same level, so the record is not one whole cycle"
        )
    return float(t[-1] - t[0]), "inferred: one cycle, the record's span"


def _infer_period(source: Any, time: Array, measured: Array) -> tuple[float, str]:
    """The fold's period when none is given: from the pressure, else from the curvatures."""
    if isinstance(source, PressureRecord):
        samples_t, samples_p = source.time, source.pressure
    else:
        samples_t, samples_p = time, _pressure_at(source, time)
    try:
        return _pressure_period(samples_t, samples_p)
    except ValueError as reason:
        from_pressure = str(reason)
    try:
        estimate = folding.estimate_period(time, measured)
    except ValueError as reason:
        raise ValueError(
            f"the period of the record cannot be inferred: from the pressure, {from_pressure}; "
            f"from the curvatures, {reason}. Pass the period of the valve schedule in seconds, "
            "period=8.0 (cilia identify --period 8), or the schedule itself as a "
            "cilia.Trapezoid (--trapezoid)"
        ) from None
    return estimate, "estimated from the curvatures' autocorrelation"


def _savgol(
    t: Array, measured: Array, finite: NDArray[np.bool_], window: int, polyorder: int
) -> tuple[Array, list[Array], Array]:
    if int(window) != window or window < 3 or window % 2 == 0:
        raise ValueError(f"window must be an odd integer >= 3 (samples), got {window!r}")
    if int(polyorder) != polyorder or not 2 <= polyorder < window:
        raise ValueError(
            f"polyorder must be an integer in [2, window) = [2, {window}), got {polyorder!r}"
        )
    step = float(np.median(np.diff(t)))
    if np.max(np.abs(np.diff(t) - step)) > 1e-3 * step:
        raise ValueError(
            "derivatives='savgol' needs uniformly sampled times (a frame rate); "
            "use derivatives='fold' for irregular sampling"
        )
    half = window // 2
    keep = np.zeros(t.size, dtype=bool)
    out = [np.full((t.size, 2), np.nan) for _ in range(3)]
    # Runs of consecutive measured frames are filtered separately: the filter must not
    # bridge a gap. mode='interp' fits the edge windows, but their q'' is poor: drop them.
    edges = np.flatnonzero(np.diff(np.r_[0, finite.astype(int), 0]))
    for start, stop in zip(edges[::2], edges[1::2], strict=True):
        if stop - start < window:
            continue
        run = measured[start:stop]
        for k in range(3):
            out[k][start:stop] = signal.savgol_filter(
                run, window, polyorder, deriv=k, delta=step, axis=0, mode="interp"
            )
        keep[start + half : stop - half] = True
    if keep.sum() == 0:
        raise ValueError(
            f"no run of consecutive measured samples is long enough for window = {window} "
            f"(needs {window} samples without NaN)"
        )
    noise = np.sqrt(np.mean((measured[keep] - out[0][keep]) ** 2, axis=0))
    return t[keep], [o[keep] for o in out], noise
