"""Identification: the cilium's model fitted to curvatures and pressures (paper Sec. II-C).

The model is eq. (1) with the paper's diagonal damping, eq. (2)::

    M(q) q'' + C(q, q') q' + K q + D(q) q' = A P,   d_i(q_i) = d0_i + d2_i q_i^2 + d4_i q_i^4.

Lengths, masses and inertias are known (a prior :class:`~cilia.CiliumParams`), so
``delta = M q'' + C q'`` is computed from the measured motion and two linear regressions are
offered (DESIGN.md §7):

* ``formulation="paper"`` — eq. (3): per segment and sample the row
  ``delta_i = -k_i q_i - (d0_i + d2_i q_i^2 + d4_i q_i^4) q_i' + a_i P_i``, i.e. ``delta = Y pi``
  with ``pi = (k1, k2, d0_1, d0_2, d2_1, d2_2, d4_1, d4_2, a1, a2)``, stacked over all samples and
  solved by least squares (the pseudo-inverse of the paper). With mg-scale masses in glycerol
  ``delta`` is ~1e-4 of ``A P``: ``Y`` has a near-null vector (the true ``pi``) and ``pi`` is
  determined only up to scale; ``pi = 0`` explains ``delta`` almost as well as any ``pi``.
  The report says so (R² of the fit, ``delta``'s share of the pressure balance).
* ``formulation="ratio"`` (default) — eq. (1) divided by ``a_i`` and regressed on the pressure,
  ``P_i = (k_i/a_i) q_i + (d0_i/a_i) q_i' + (d2_i/a_i) q_i^2 q_i' + (d4_i/a_i) q_i^4 q_i'
  + delta_i / a_i``, which estimates the ratios the controller needs (DESIGN.md §6-7) and is
  well conditioned. The ``delta_i / a_i`` term uses a known ``a_i`` (``fixed`` or the prior's)
  unless ``estimate_scale=True`` makes ``1/a_i`` a regression coefficient (identifiable only
  when inertia is significant). Fixing an absolute parameter of segment ``i`` (``k_i`` or a
  ``d·_i``) also makes the scale identifiable: its term ``(p/a_i) x = (1/a_i)(p x)`` joins the
  ``delta_i`` column.

Columns are scaled to unit RMS before solving (raw units span ~30 orders of magnitude), the
condition number reported is that of the scaled regressor, and standard errors come from the
residual variance and ``(YᵀY)^-1`` of the scaled problem, per segment (the two segments'
unknowns never share a row, so the stacked problem is block diagonal), propagated to the
ratios and absolute values by the delta method.

Beyond the paper: the fit checks ``d_i(q) > 0`` over the measured range (and warns when not);
when the polynomial is positive there but not up to the simulator's check range
``|q| <= 1.5 a P_max / k``, the segment is refitted with ``d_i(q) >= eps`` imposed there (the
closest model the simulator accepts). A richer regression with coupled-drag terms (DESIGN.md
§5) measures how much of the residual the diagonal model cannot represent.

Derivatives come from the smooth periodic fit of :mod:`cilia.fold` (DESIGN.md §7) or from
Savitzky-Golay filtering of the raw samples (``scipy.signal.savgol_filter``), never from finite
differences of noisy data.

Accuracy and its limits (what ``tests/python/test_identify.py`` measures): at 25 frames/s the
default cilium's time constants (80 ms base, 40 ms tip) span one to two frames, and the valves'
switches put kinks into ``q'`` that a truncated Fourier series (or any filter) smears over
several frames. The derivative error near the switches, not the noise, limits the equation-error
fit: noise-free it recovers ``k_i/a_i`` to ~1e-4 and ``d0_i/a_i`` to ~1 % but the collinear
``d2_i``, ``d4_i`` (whose terms are ≤ 15 % and ≤ 2 % of the damping, itself a few percent of the
pressure balance) only to tens of percent. ``refine=True`` then minimises the simulation error
(output error: simulate the model with the measured pressure and match the measured curvatures,
the maximum-likelihood estimate for white curvature noise), which needs no derivatives.
"""

from __future__ import annotations

import dataclasses
import math
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import optimize, signal
from scipy.interpolate import CubicHermiteSpline

from cilia import fold as folding
from cilia.model import Cilium
from cilia.params import CiliumParams
from cilia.simulation import SimulationError, Trapezoid, simulate, simulate_batch

Array = NDArray[np.float64]

__all__ = [
    "COUPLING_THRESHOLD",
    "PARAMETER_NAMES",
    "RATIO_NAMES",
    "Coupling",
    "IdentificationData",
    "IdentificationReport",
    "IdentificationWarning",
    "LinearFit",
    "PressureRecord",
    "Refinement",
    "Validation",
    "identification_data",
    "identify",
    "validate",
]

#: The paper's unknowns ``pi`` in the paper's order (Sec. II-C).
PARAMETER_NAMES = ("k1", "k2", "d0_1", "d0_2", "d2_1", "d2_2", "d4_1", "d4_2", "a1", "a2")

# Per segment: the four terms of eq. (1) that the regression weighs, then the area factor.
_TERMS = ("k", "d0", "d2", "d4")


def _name(term: str, segment: int) -> str:
    """``k1``, ``d0_1``, ``a2``, ... (segment is 0-based)."""
    return f"{term}{segment + 1}" if term in ("k", "a") else f"{term}_{segment + 1}"


_SEGMENT_PARAMETERS = tuple(tuple(_name(t, i) for t in (*_TERMS, "a")) for i in range(2))

#: The ratios the controller needs, ``k_i/a_i`` and ``d·_i/a_i``, per segment.
RATIO_NAMES = tuple(f"{_name(t, i)}/a{i + 1}" for i in range(2) for t in _TERMS)

#: Fraction of the diagonal model's residual variance that coupled drag terms must explain
#: before the report says the data show coupling the diagonal model cannot represent. On the
#: default cilium at 25 frames/s, a diagonal plant gives 5 % (noise-free) to 29 % (1 % curvature
#: noise) through the derivative errors the extra columns absorb; a full-drag plant gives 88-98 %
#: in the tip segment's rows and 21-62 % in the base segment's, where the coupling is smaller
#: relative to ``D_11`` and mostly absorbed by it (q1' and q2' are 97 % correlated under the
#: synchronous trapezoid). See ``tests/python/test_identify.py``.
COUPLING_THRESHOLD = 0.5


class IdentificationWarning(UserWarning):
    """The identified model is not physical where it was measured (e.g. ``d_i(q) <= 0``)."""


# --- pressure input -------------------------------------------------------------------------


@dataclass(frozen=True)
class PressureRecord:
    """Measured pressures at their own times, linearly interpolated in between.

    Parameters
    ----------
    time : array_like, shape (M,)
        Strictly increasing times (s), M >= 2.
    pressure : array_like, shape (M, 2)
        Gauge pressures ``(P1, P2)`` (Pa), finite.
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

    Attributes
    ----------
    time : ndarray, shape (N,)
        Row times (s).
    q, qd, qdd : ndarray, shape (N, 2)
        Curvatures (1/m) and their first two time derivatives at the rows (from the smooth fit
        or the filter, not the raw samples).
    pressure : ndarray, shape (N, 2)
        Pressures (Pa) at the rows.
    method : str
        How the derivatives were obtained (fold orders and period, or the filter).
    measured_time : ndarray, shape (M,)
        Times of the measured samples (s).
    measured_q : ndarray, shape (M, 2)
        The measured curvatures (1/m), NaN where a frame was not measured.
    noise : ndarray, shape (2,)
        RMS difference between the measured samples and the smooth curve (1/m): an estimate
        of the measurement noise.
    source : object
        The pressure input (a :class:`~cilia.Trapezoid`, :class:`PressureRecord` or a
        function of times), used by the validation simulation.
    fold : FoldResult or None
        The fold, when the derivatives came from one.
    dropped : int
        Measured samples that give no row (NaN, or too close to a gap for the filter).
    effective_rows : tuple of float or None
        Independent values per segment among the rows, for the residual's degrees of freedom
        in the standard errors: the number of distinct phases for a fold (a phase measured in
        every cycle gives the same fitted row each time), ``N (p + 1) / w`` for a
        Savitzky-Golay filter of order ``p`` and window ``w`` (overlapping windows); ``None``:
        every row independent.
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
        """Number of sample times (each gives one row per segment)."""
        return int(self.time.size)

    def pressure_at(self, times: ArrayLike) -> Array:
        """The pressure input at arbitrary times (Pa), shape ``(T, 2)``."""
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

        The rows are also the measurement the validation compares with.

        Raises
        ------
        ValueError
            For mismatched shapes, non-finite values or fewer than 16 rows.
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
    time : array_like, shape (N,)
        Sample times (s), finite and strictly increasing.
    q : array_like, shape (N, 2)
        Measured curvatures (1/m). Rows with NaN (frames the extraction could not measure) give
        no regression row; the fold ignores them, the filter treats them as gaps.
    pressure : Trapezoid, PressureRecord, callable or array_like
        The pressures: the wave driving the valves, measured pressures at their own times, a
        function of times returning ``(T, 2)`` (Pa), or an ``(N, 2)`` array at the sample times.
    derivatives : {'fold', 'savgol'}
        ``'fold'``: the cycles are folded into one smooth periodic Fourier fit
        (:func:`cilia.fold.fold`) and ``q, q', q''`` are the fit's at the sample times.
        ``'savgol'``: Savitzky-Golay filtering of the raw samples (needs uniform sampling).
    period : float, optional
        Period for the fold (s), > 0; default: the pressure wave's period, else estimated.
    t0 : float
        Phase origin of the fold (s).
    order, max_order : int
        Fourier order of the fold (default: chosen by cross-validation up to ``max_order``).
    window, polyorder : int
        Savitzky-Golay window (odd, samples) and polynomial order (2 <= polyorder < window).
        Samples within ``window // 2`` of a gap or of the record's ends give no row (the
        filter's edge estimates of ``q''`` are poor).

    Returns
    -------
    IdentificationData

    Raises
    ------
    ValueError
        Mismatched lengths, non-finite times or pressures, too few finite samples, irregular
        sampling for the filter, or bad options (the message names the argument).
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
        fit = folding.fold(
            t[finite], measured[finite], period=use_period, t0=t0, order=order, max_order=max_order
        )
        rows = t[finite]
        values = [fit.evaluate(rows, derivative=k) for k in range(3)]
        noise = np.asarray(fit.residual_std, dtype=float)
        method = f"fold: Fourier orders {fit.orders[0]}, {fit.orders[1]}, period {fit.period:.6g} s"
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


# --- results --------------------------------------------------------------------------------


@dataclass(frozen=True)
class LinearFit:
    """The linear least-squares problem that was solved, and its solution.

    Attributes
    ----------
    formulation : {'paper', 'ratio'}
    unknowns : tuple of str
        Names of the regression coefficients, in column order: paper names (``k1``, ...) for
        ``'paper'``; ratio names (``k1/a1``, ...) and ``1/a1`` for ``'ratio'``.
    coefficients, standard_errors : ndarray
        The solution and its standard errors (units of the coefficients).
    covariance : ndarray
        Their covariance.
    segment_of : tuple of int
        Segment (0 or 1) of each unknown.
    lhs, fitted, residuals : ndarray, shape (N, 2)
        Left-hand side per row and segment (``delta`` in N m^2 for ``'paper'``, the pressure in
        Pa for ``'ratio'``, less any fixed terms), ``Y pi`` and their difference.
    r2 : ndarray, shape (2,)
        Coefficient of determination per segment, ``1 - SS_res / SS_tot`` (centered).
    residual_rms : ndarray, shape (2,)
    condition_number : float
        Of the column-scaled stacked regressor.
    segment_condition_numbers : tuple of float
    column_scales : ndarray
        RMS of each raw column (the scaling applied before solving).
    rows : int
        Sample times used (rows per segment).
    """

    formulation: str
    unknowns: tuple[str, ...]
    coefficients: Array
    standard_errors: Array
    covariance: Array
    segment_of: tuple[int, ...]
    lhs: Array
    fitted: Array
    residuals: Array
    r2: Array
    residual_rms: Array
    condition_number: float
    segment_condition_numbers: tuple[float, float]
    column_scales: Array
    rows: int


@dataclass(frozen=True)
class Coupling:
    """What the diagonal model leaves unexplained and a coupled drag would explain.

    A richer regression adds, for segment ``i``'s row, the other segment's rate
    ``q_j' (1, q1^2, q1 q2, q2^2)`` (the off-diagonal of ``D_full``, DESIGN.md §5) and the terms
    ``q_i' (q_j^2, q1 q2)`` that the paper drops from ``D_ii``.

    Attributes
    ----------
    residual_rms : ndarray, shape (2,)
        RMS residual of the diagonal model (units of the left-hand side).
    coupled_residual_rms : ndarray, shape (2,)
        RMS residual with the coupling terms.
    explained : ndarray, shape (2,)
        Fraction of the diagonal model's residual variance the coupling terms explain.
    detected : tuple of bool
        ``explained >= COUPLING_THRESHOLD``.
    """

    residual_rms: Array
    coupled_residual_rms: Array
    explained: Array
    detected: tuple[bool, bool]


@dataclass(frozen=True)
class Validation:
    """The identified model simulated with the measured pressures, against the measurement.

    Attributes
    ----------
    time : ndarray, shape (M,)
        Times of the compared samples (s).
    measured, simulated : ndarray, shape (M, 2)
        Curvatures (1/m).
    rms : ndarray, shape (2,)
        RMS difference per segment (1/m).
    relative_rms : ndarray, shape (2,)
        ``rms`` over the measured range (max - min) of each segment.
    r2 : ndarray, shape (2,)
        ``1 - SS_res / SS_tot`` per segment.
    x0 : ndarray, shape (4,)
        Initial state ``(q1, q2, q1', q2')`` of the simulation (from the smooth fit).
    dt : float
        RK4 step used (s).
    """

    time: Array
    measured: Array
    simulated: Array
    rms: Array
    relative_rms: Array
    r2: Array
    x0: Array
    dt: float


@dataclass(frozen=True)
class Refinement:
    """The output-error refinement: ratios that minimise the simulation error.

    Attributes
    ----------
    ratios, standard_errors : dict of str to float
        Refined ``k_i/a_i``, ``d·_i/a_i`` and their standard errors (Gauss-Newton, from the
        Jacobian of the simulated curvatures and the residual variance).
    initial_rms, final_rms : ndarray, shape (2,)
        Simulation error (1/m) before and after.
    evaluations : int
        Simulations run.
    converged : bool
        Whether the optimiser met its tolerance.
    covariance : tuple of ndarray
        Per segment the 4x4 covariance of ``(k, d0, d2, d4)/a`` (zero rows for fixed ones).
    """

    ratios: dict[str, float]
    standard_errors: dict[str, float]
    initial_rms: Array
    final_rms: Array
    evaluations: int
    converged: bool
    covariance: tuple[Array, Array] = field(
        repr=False, default=(np.zeros((4, 4)), np.zeros((4, 4)))
    )


@dataclass(frozen=True)
class IdentificationReport:
    """The identified model and how well it explains the data.

    Attributes
    ----------
    formulation : str
        ``'paper'`` or ``'ratio'``.
    estimates : dict of str to float
        Absolute parameters ``k1 ... a2`` (SI units), fitted, fixed or (for ``a_i`` when only
        ratios are identified) the prior's.
    standard_errors : dict of str to float
        Their standard errors; 0 for fixed values, NaN where not identified (``a_i`` from the
        prior). Absolute ``k, d`` from ratios and a known ``a_i`` have the ratio's relative error.
    ratios, ratio_standard_errors : dict of str to float
        ``k_i/a_i``, ``d·_i/a_i`` (the controller's needs) and their standard errors.
    scale_source : tuple of str
        Per segment where ``a_i`` comes from: ``'fit'``, ``'fixed'`` or ``'prior'``.
    fixed : dict of str to float
        Parameters held at known values.
    fit : LinearFit
        The regression (left-hand side, fitted values, residuals per row, condition numbers).
    damping_range : tuple of (float, float)
        Measured curvature range per segment (1/m), over which ``d_i(q)`` is checked.
    damping_minimum : ndarray, shape (2,)
        Smallest ``d_i(q)/a_i`` over that range (Pa s m).
    damping_positive : tuple of bool
        Whether ``d_i(q) > 0`` over that range.
    damping_correlation : tuple of ndarray
        Per segment the 3x3 correlation matrix of the ``(d0, d2, d4)`` estimates: near ±1 means
        the data cannot tell the coefficients apart (only the function ``d_i(q)`` is known).
    inertia_share : ndarray, shape (2,)
        ``||delta_i|| / ||a_i P_i||``: how much of the pressure balance inertia takes.
    coupling : Coupling or None
    refinement : Refinement or None
    params : CiliumParams or None
        The identified model for the simulator and controller (None when unphysical).
    validation : Validation or None
    problems : tuple of str
        Why ``params`` or ``validation`` is missing, or what is unphysical.
    notes : tuple of str
        Findings in words, with numbers: fit quality, degeneracy, coupling, validation.
    data : IdentificationData
    """

    formulation: str
    estimates: dict[str, float]
    standard_errors: dict[str, float]
    ratios: dict[str, float]
    ratio_standard_errors: dict[str, float]
    scale_source: tuple[str, str]
    fixed: dict[str, float]
    fit: LinearFit
    damping_range: tuple[tuple[float, float], tuple[float, float]]
    damping_minimum: Array
    damping_positive: tuple[bool, bool]
    damping_correlation: tuple[Array, Array]
    inertia_share: Array
    coupling: Coupling | None
    refinement: Refinement | None
    params: CiliumParams | None
    validation: Validation | None
    problems: tuple[str, ...]
    notes: tuple[str, ...]
    data: IdentificationData = field(repr=False)
    ratio_covariance: tuple[Array, Array] = field(
        repr=False, default=(np.zeros((4, 4)), np.zeros((4, 4)))
    )

    def damping(self, segment: int, q: ArrayLike) -> tuple[Array, Array]:
        """``d_i(q)/a_i`` (Pa s m) and its standard error at curvatures ``q`` (1/m).

        Parameters
        ----------
        segment : {0, 1}
            0 for the base segment.
        q : array_like
            Curvatures (1/m).
        """
        if segment not in (0, 1):
            raise ValueError(f"segment must be 0 or 1, got {segment!r}")
        x = np.asarray(q, dtype=float)
        names = [f"{_name(t, segment)}/a{segment + 1}" for t in _TERMS[1:]]
        c = np.array([self.ratios[n] for n in names])
        basis = np.stack([np.ones_like(x), x**2, x**4], axis=-1)
        value = basis @ c
        cov = self.ratio_covariance[segment]
        if cov.shape != (4, 4):
            return value, np.full_like(value, np.nan)
        var = np.einsum("...i,ij,...j->...", basis, cov[1:, 1:], basis)
        return value, np.sqrt(np.maximum(var, 0.0))

    def save_toml(self, path: str | Path) -> Path:
        """Writes the identified parameters as a TOML file ``CiliumParams.load`` reads.

        Raises
        ------
        ValueError
            If the identified model is not physical (see ``problems``).
        """
        if self.params is None:
            raise ValueError(
                "the identified parameters are not a valid cilium: " + "; ".join(self.problems)
            )
        return self.params.save(path)

    def summary(self) -> str:
        """A plain-text summary: estimates, ratios, fit quality, validation and notes."""
        lines = [f"identification ({self.formulation} formulation; {self.data.method})"]
        for name in PARAMETER_NAMES:
            lines.append(
                f"  {name:6s} = {self.estimates[name]: .6g}  ± {self.standard_errors[name]:.3g}"
                + ("  (fixed)" if name in self.fixed else "")
            )
        for name in RATIO_NAMES:
            lines.append(
                f"  {name:9s} = {self.ratios[name]: .6g}  ± {self.ratio_standard_errors[name]:.3g}"
            )
        lines.append(f"  condition number {self.fit.condition_number:.3g}")
        lines += [f"  - {n}" for n in self.notes]
        lines += [f"  ! {p}" for p in self.problems]
        return "\n".join(lines)


# --- the regression -------------------------------------------------------------------------


def _dynamic_forces(prior: CiliumParams, data: IdentificationData) -> Array:
    """``delta = M(q) q'' + C(q, q') q'`` per row (N m^2), from the known masses and lengths."""
    model = Cilium(prior)
    mass = model.mass_matrix(data.q)
    coriolis = model.coriolis(data.q, data.qd)
    return np.einsum("nij,nj->ni", mass, data.qdd) + np.einsum("nij,nj->ni", coriolis, data.qd)


def _terms(data: IdentificationData, segment: int) -> Array:
    """Columns ``q_i, q_i', q_i^2 q_i', q_i^4 q_i'`` of segment ``i`` (the eq. (1)/(2) terms)."""
    q, qd = data.q[:, segment], data.qd[:, segment]
    return np.column_stack([q, qd, q**2 * qd, q**4 * qd])


def _weights(weights: ArrayLike | None, rows: int) -> Array:
    if weights is None:
        return np.ones((rows, 2))
    w = np.asarray(weights, dtype=float)
    if w.shape == (rows,):
        w = np.repeat(w[:, None], 2, axis=1)
    if w.shape != (rows, 2):
        raise ValueError(
            f"weights must have shape (N,) or (N, 2) with N = {rows} rows, got {w.shape}"
        )
    if not np.all(np.isfinite(w)) or np.any(w < 0.0):
        raise ValueError("weights must be finite and >= 0")
    for i in range(2):
        if np.count_nonzero(w[:, i]) < _MIN_ROWS:
            raise ValueError(
                f"weights leave {np.count_nonzero(w[:, i])} rows for segment {i + 1}; "
                f"need at least {_MIN_ROWS}"
            )
    return w


def _fixed(fixed: Mapping[str, float] | None) -> dict[str, float]:
    out: dict[str, float] = {}
    for name, value in (fixed or {}).items():
        if name not in PARAMETER_NAMES:
            raise ValueError(
                f"fixed names unknown parameter {name!r}; allowed: {', '.join(PARAMETER_NAMES)}"
            )
        v = float(value)
        if not math.isfinite(v):
            raise ValueError(f"fixed value of {name} must be finite, got {value!r}")
        if name.startswith("a") and v <= 0.0:
            raise ValueError(f"fixed value of {name} must be > 0 (m^4), got {v!r}")
        out[name] = v
    return out


@dataclass
class _Block:
    """One segment's part of the stacked problem."""

    lhs: Array
    columns: Array
    unknowns: list[str]
    kind: list[str]  # which parameter (k, d0, d2, d4, a, s=1/a) each column estimates
    scale: float | None = None  # known a_i in the ratio formulation


def _blocks(
    data: IdentificationData,
    prior: CiliumParams,
    delta: Array,
    formulation: str,
    fixed: dict[str, float],
    estimate_scale: bool,
) -> tuple[list[_Block], list[str]]:
    blocks: list[_Block] = []
    sources: list[str] = []
    for i in range(2):
        names = _SEGMENT_PARAMETERS[i]
        terms = _terms(data, i)
        pressure = data.pressure[:, i]
        if formulation == "paper":
            # delta_i = -k q - d0 q' - d2 q^2 q' - d4 q^4 q' + a P  (Sec. II-C)
            columns = np.column_stack([-terms, pressure])
            lhs = delta[:, i].copy()
            free = []
            for j, name in enumerate(names):
                if name in fixed:
                    lhs -= columns[:, j] * fixed[name]
                else:
                    free.append(j)
            blocks.append(
                _Block(lhs, columns[:, free], [names[j] for j in free], [names[j] for j in free])
            )
            sources.append("fixed" if names[4] in fixed else "fit")
            continue
        # Ratio formulation: P = sum (p_j / a) x_j + (1/a) delta. A fixed absolute p_j joins
        # the 1/a column, (p_j / a) x_j = (1/a)(p_j x_j), so it keeps the problem linear.
        scale_column = delta[:, i].copy()
        free = []
        for j, name in enumerate(names[:4]):
            if name in fixed:
                scale_column += fixed[name] * terms[:, j]
            else:
                free.append(j)
        # A term fixed at zero carries no scale (the usual case: d4 = 0 for a quadratic d).
        any_absolute = any(fixed.get(name, 0.0) != 0.0 for name in names[:4])
        unknowns = [f"{names[j]}/a{i + 1}" for j in free]
        kind = [names[j] for j in free]
        lhs = pressure.copy()
        if names[4] in fixed or not (estimate_scale or any_absolute):
            area = fixed.get(names[4], prior.area[i])
            lhs -= scale_column / area
            blocks.append(_Block(lhs, terms[:, free], unknowns, kind, scale=area))
            sources.append("fixed" if names[4] in fixed else "prior")
        else:
            blocks.append(
                _Block(
                    lhs,
                    np.column_stack([terms[:, free], scale_column]),
                    [*unknowns, f"1/a{i + 1}"],
                    [*kind, "s"],
                )
            )
            sources.append("fit")
    return blocks, sources


def _check_block(block: _Block, segment: int, formulation: str) -> None:
    if block.columns.shape[1] == 0:
        return
    scales = np.sqrt(np.mean(block.columns**2, axis=0))
    for name, s in zip(block.unknowns, scales, strict=True):
        if not s > 0.0:
            raise ValueError(
                f"segment {segment + 1}: the column of {name} is zero (the curvature or its rate "
                "never moves): the data cannot determine it; vary the pressure or fix it"
            )
    if formulation == "ratio" and not np.sqrt(np.mean(block.lhs**2)) > 0.0:
        raise ValueError(f"segment {segment + 1}: the pressure is zero at every row")


def _solve(
    blocks: list[_Block],
    weights: Array,
    formulation: str,
    rows: int,
    effective: tuple[float, float] | None = None,
) -> LinearFit:
    """Stacked, column-scaled least squares (eq. 3) with per-segment statistics."""
    total = sum(b.columns.shape[1] for b in blocks)
    design = np.zeros((2 * rows, total))
    lhs = np.zeros(2 * rows)
    scales = np.ones(total)
    lhs_scales = np.ones(2)
    segment_of: list[int] = []
    spans: list[slice] = []
    start = 0
    for i, block in enumerate(blocks):
        p = block.columns.shape[1]
        root = np.sqrt(weights[:, i])
        if p:
            scales[start : start + p] = np.sqrt(np.mean(block.columns**2, axis=0))
        lhs_scales[i] = float(np.sqrt(np.mean(block.lhs**2))) or 1.0
        # Rows alternate segment 1, segment 2 per sample time, as in eq. (3). Each segment's
        # left-hand side is scaled to unit RMS too (delta ~ 1e-12 N m^2, P ~ 1e5 Pa): its
        # unknowns share no row with the other segment's, so the solution is unchanged.
        design[i::2, start : start + p] = block.columns * root[:, None] / scales[start : start + p]
        lhs[i::2] = block.lhs * root / lhs_scales[i]
        segment_of += [i] * p
        spans.append(slice(start, start + p))
        start += p
    beta, *_ = np.linalg.lstsq(design, lhs, rcond=None)
    coefficients = np.zeros(total)
    covariance = np.zeros((total, total))
    fitted = np.zeros((rows, 2))
    residuals = np.zeros((rows, 2))
    lhs_rows = np.zeros((rows, 2))
    r2 = np.zeros(2)
    residual_rms = np.zeros(2)
    conditions = [1.0, 1.0]
    singular: list[Array] = []
    for i, block in enumerate(blocks):
        sl = spans[i]
        p = sl.stop - sl.start
        lhs_rows[:, i] = block.lhs
        if p:
            x = design[i::2, sl]
            sv = np.linalg.svd(x, compute_uv=False)
            singular.append(sv)
            conditions[i] = float(sv[0] / sv[-1]) if sv[-1] > 0 else math.inf
            weighted_residual = lhs[i::2] - x @ beta[sl]
            # Residual variance over the effective degrees of freedom: rows from a smooth fit
            # are not independent (IdentificationData.effective_rows).
            used = int(np.count_nonzero(weights[:, i]))
            if effective is not None:
                used = min(used, effective[i] * used / rows)
            dof = used - p
            dof = dof if dof > 0 else math.nan
            sigma2 = float(weighted_residual @ weighted_residual) / dof
            unscale = lhs_scales[i] / scales[sl]
            coefficients[sl] = beta[sl] * unscale
            covariance[sl, sl] = sigma2 * np.linalg.pinv(x.T @ x) * np.outer(unscale, unscale)
            fitted[:, i] = block.columns @ coefficients[sl]
        residuals[:, i] = block.lhs - fitted[:, i]
        w = weights[:, i]
        mean = np.sum(w * block.lhs) / np.sum(w)
        ss_tot = float(np.sum(w * (block.lhs - mean) ** 2))
        ss_res = float(np.sum(w * residuals[:, i] ** 2))
        r2[i] = 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan
        residual_rms[i] = math.sqrt(ss_res / np.sum(w))
    all_sv = np.concatenate(singular) if singular else np.ones(1)
    condition = float(all_sv.max() / all_sv.min()) if all_sv.min() > 0 else math.inf
    return LinearFit(
        formulation=formulation,
        unknowns=tuple(n for b in blocks for n in b.unknowns),
        coefficients=coefficients,
        standard_errors=np.sqrt(np.maximum(np.diag(covariance), 0.0)),
        covariance=covariance,
        segment_of=tuple(segment_of),
        lhs=lhs_rows,
        fitted=fitted,
        residuals=residuals,
        r2=r2,
        residual_rms=residual_rms,
        condition_number=condition,
        segment_condition_numbers=(conditions[0], conditions[1]),
        column_scales=scales,
        rows=rows,
    )


def _segment_outputs(
    fit: LinearFit,
    block: _Block,
    segment: int,
    fixed: dict[str, float],
    formulation: str,
    source: str,
) -> tuple[Array, Array, Array, Array, Array]:
    """Absolute ``(k, d0, d2, d4, a)`` and ratios ``(k, d0, d2, d4)/a`` of one segment, with
    standard errors and the ratios' covariance (delta method on the fit's covariance)."""
    names = _SEGMENT_PARAMETERS[segment]
    index = [j for j, s in enumerate(fit.segment_of) if s == segment]
    c0 = fit.coefficients[index]
    cov = fit.covariance[np.ix_(index, index)]
    scale = fit.column_scales[index] if index else np.ones(0)

    def outputs(c: Array) -> Array:
        value = dict(zip(block.kind, c, strict=True))
        absolute = np.zeros(5)
        if formulation == "paper":
            for j, name in enumerate(names):
                absolute[j] = fixed[name] if name in fixed else value[name]
        else:
            if block.scale is not None:
                area = block.scale
            else:
                area = 1.0 / value["s"] if value["s"] != 0 else math.nan
            for j, name in enumerate(names[:4]):
                absolute[j] = fixed[name] if name in fixed else value[name] * area
            absolute[4] = area
        with np.errstate(divide="ignore", invalid="ignore"):
            ratios = absolute[:4] / absolute[4]
        return np.concatenate([absolute, ratios])

    center = outputs(c0)
    # Central differences in the scaled coordinates, where every coefficient is O(1).
    beta = c0 * scale
    h = 1e-6 * (float(np.max(np.abs(beta))) if index else 1.0) or 1e-6
    jac = np.zeros((9, len(index)))
    for j in range(len(index)):
        step = np.zeros(len(index))
        step[j] = h / scale[j]
        jac[:, j] = (outputs(c0 + step) - outputs(c0 - step)) / (2.0 * step[j])
    out_cov = jac @ cov @ jac.T if index else np.zeros((9, 9))
    se = np.sqrt(np.maximum(np.diag(out_cov), 0.0))
    for j, name in enumerate(names):
        if name in fixed:
            se[j] = 0.0
    if source == "prior":
        se[4] = math.nan
    return center[:5], se[:5], center[5:], se[5:], out_cov[5:, 5:]


def _operating_curvature(prior: CiliumParams, stiffness_ratio: float, segment: int) -> float:
    """The core's check range ``1.5 a P_max / k`` (``rust/params.rs``) for a ratio ``k/a``."""
    p = max(abs(prior.pressure_max[segment]), abs(prior.pressure_min[segment]))
    return 1.5 * p / stiffness_ratio


def _positive_damping(
    fit: LinearFit,
    blocks: list[_Block],
    weights: Array,
    segment: int,
    fixed: dict[str, float],
    formulation: str,
    low: float,
    high: float,
    q_operating: float,
) -> tuple[LinearFit, str | None]:
    """Refits one segment with ``d_i(q) >= eps`` imposed over the operating range, when the
    least-squares polynomial is positive where measured but turns negative beyond it.

    The simulator and the controller need ``d_i(q) > 0`` up to ``1.5 a P_max / k``
    (``CiliumParams`` validation); the data only see the measured range, where a free ``d4``
    often extrapolates badly. The constrained solution is the closest (in least squares) one
    that the simulator accepts; the covariance stays the unconstrained one.
    """
    block = blocks[segment]
    i = segment
    index = [j for j, s in enumerate(fit.segment_of) if s == i]
    coefficients = fit.coefficients[index]
    names = [_name(t, i) for t in _TERMS[1:]]
    free: list[int | None] = []
    constant = np.zeros(3)
    for k, name in enumerate(names):
        if name in block.kind:
            free.append(block.kind.index(name))
        elif name in fixed:
            if formulation == "ratio" and block.scale is None:
                return fit, None  # a fixed absolute d with a fitted scale: not linear
            free.append(None)
            constant[k] = fixed[name] / (block.scale if formulation == "ratio" else 1.0)
        else:  # pragma: no cover - every term is either free or fixed
            return fit, None
    d = constant.copy()
    for k, j in enumerate(free):
        if j is not None:
            d[k] = coefficients[j]
    measured, _ = _min_damping(d, low, high)
    operating, _ = _min_damping(d, -q_operating, q_operating)
    if operating > 0.0 or measured <= 0.0:
        return fit, None
    grid = np.linspace(0.0, q_operating, 201) ** 2
    largest = max(d[0] + d[1] * u + d[2] * u**2 for u in np.linspace(low**2, high**2, 51))
    eps = 0.01 * largest
    p = len(index)
    root = np.sqrt(weights[:, i])
    scales = fit.column_scales[index]
    lhs_scale = float(np.sqrt(np.mean(block.lhs**2))) or 1.0
    x = block.columns * root[:, None] / scales
    y = block.lhs * root / lhs_scale
    unscale = lhs_scale / scales
    # Constraint rows: d(u_k) = sum_j free coefficient_j u_k^(power j) + constant(u_k) >= eps.
    g = np.zeros((grid.size, p))
    for k, j in enumerate(free):
        if j is not None:
            g[:, j] = grid**k * unscale[j]
    offset = constant[0] + constant[1] * grid + constant[2] * grid**2
    result = optimize.minimize(
        lambda b: 0.5 * float(np.sum((x @ b - y) ** 2)),
        coefficients / unscale,
        jac=lambda b: x.T @ (x @ b - y),
        constraints=[
            {
                "type": "ineq",
                "fun": lambda b: (g @ b + offset - eps) / eps,
                "jac": lambda b: g / eps,
            }
        ],
        method="SLSQP",
        options={"maxiter": 200, "ftol": 1e-14},
    )
    beta = result.x
    if not np.all(g @ beta + offset > 0.0):
        return fit, None
    new = fit.coefficients.copy()
    new[index] = beta * unscale
    fitted = fit.fitted.copy()
    residuals = fit.residuals.copy()
    fitted[:, i] = block.columns @ new[index]
    residuals[:, i] = block.lhs - fitted[:, i]
    w = weights[:, i]
    mean = np.sum(w * block.lhs) / np.sum(w)
    ss_tot = float(np.sum(w * (block.lhs - mean) ** 2))
    ss_res = float(np.sum(w * residuals[:, i] ** 2))
    r2 = fit.r2.copy()
    rms = fit.residual_rms.copy()
    r2[i] = 1.0 - ss_res / ss_tot if ss_tot > 0 else math.nan
    rms[i] = math.sqrt(ss_res / np.sum(w))
    updated = dataclasses.replace(
        fit, coefficients=new, fitted=fitted, residuals=residuals, r2=r2, residual_rms=rms
    )
    unit = "Pa s m (d/a)" if formulation == "ratio" else "N s m^3"
    note = (
        f"segment {i + 1}: the least-squares damping polynomial is positive over the measured "
        f"range but not up to the simulator's check range |q| <= {q_operating:.4g} 1/m "
        f"(minimum {operating:.3g} {unit}); refitted with d(q) >= {eps:.3g} there (residual "
        f"RMS {fit.residual_rms[i]:.4g} -> {rms[i]:.4g})"
    )
    return updated, note


def _coupling(data: IdentificationData, blocks: list[_Block], weights: Array) -> Coupling:
    """Residual reduction when the coupled-drag terms join the diagonal model (DESIGN.md §5)."""
    q1, q2 = data.q[:, 0], data.q[:, 1]
    rms = np.zeros(2)
    coupled = np.zeros(2)
    explained = np.zeros(2)
    for i, block in enumerate(blocks):
        j = 1 - i
        other = data.qd[:, j]
        own = data.qd[:, i]
        extra = np.column_stack(
            [
                other,
                other * q1**2,
                other * q1 * q2,
                other * q2**2,
                own * data.q[:, j] ** 2,
                own * q1 * q2,
            ]
        )
        root = np.sqrt(weights[:, i])
        results = []
        for columns in (block.columns, np.column_stack([block.columns, extra])):
            x = columns * root[:, None]
            y = block.lhs * root
            s = np.sqrt(np.mean(x**2, axis=0))
            s[s == 0] = 1.0
            beta, *_ = np.linalg.lstsq(x / s, y, rcond=None)
            r = y - (x / s) @ beta
            results.append(float(r @ r))
        total = float(np.sum(weights[:, i]))
        rms[i] = math.sqrt(results[0] / total)
        coupled[i] = math.sqrt(results[1] / total)
        explained[i] = 1.0 - results[1] / results[0] if results[0] > 0 else 0.0
    detected = (bool(explained[0] >= COUPLING_THRESHOLD), bool(explained[1] >= COUPLING_THRESHOLD))
    return Coupling(rms, coupled, explained, detected)


def _min_damping(coefficients: Array, low: float, high: float) -> tuple[float, float]:
    """Minimum of ``d0 + d2 q^2 + d4 q^4`` over ``q`` in ``[low, high]`` and where (exact: a
    quadratic in ``u = q^2``)."""
    d0, d2, d4 = coefficients
    candidates = [low, high]
    if low < 0.0 < high:
        candidates.append(0.0)
    if d4 != 0.0:
        u = -d2 / (2.0 * d4)
        if u > 0.0:
            for r in (math.sqrt(u), -math.sqrt(u)):
                if low < r < high:
                    candidates.append(r)
    values = [d0 + d2 * x**2 + d4 * x**4 for x in candidates]
    k = int(np.argmin(values))
    return float(values[k]), float(candidates[k])


def _build_params(
    prior: CiliumParams, absolute: list[Array], name: str
) -> tuple[CiliumParams | None, str | None]:
    for i in range(2):
        for j, label in ((0, "stiffness k"), (4, "area factor a")):
            if not absolute[i][j] > 0.0:
                return None, (
                    f"segment {i + 1}: identified {label}{i + 1} = {absolute[i][j]:.3g} is not > 0"
                )
    try:
        params = prior.replace(
            stiffness=(float(absolute[0][0]), float(absolute[1][0])),
            area=(float(absolute[0][4]), float(absolute[1][4])),
            damping=(tuple(map(float, absolute[0][1:4])), tuple(map(float, absolute[1][1:4]))),
            damping_model="diagonal",
            name=name,
        )
    except ValueError as error:
        return None, f"the identified parameters are not a valid cilium: {error}"
    return params, None


# --- simulation: validation and refinement --------------------------------------------------

# Pressure schedule / record step of the validation simulation (s); a multiple of dt.
_RECORD_STEP = 1e-3


def _step_for(params: CiliumParams, data: IdentificationData) -> float:
    """An RK4 step that is stable over the measured states (DESIGN.md §4: pick it from the
    eigenvalues), at most the simulator's default 5e-5 s."""
    model = Cilium(params)
    states = [
        (np.zeros(2), np.zeros(2), np.zeros(2)),
        (np.nanmax(data.q, axis=0), np.zeros(2), np.max(data.pressure, axis=0)),
        (np.nanmin(data.q, axis=0), np.zeros(2), np.min(data.pressure, axis=0)),
    ]
    recommended = min(float(model.stable_step(q, qd, p)["recommended"]) for q, qd, p in states)
    return min(5e-5, recommended)


@dataclass(frozen=True)
class _Plan:
    """How to simulate the measurement: window, input and steps."""

    start: float
    duration: float
    dt: float
    every: int
    x0: Array
    trapezoid: Trapezoid | None
    schedule: Array | None
    times: Array
    measured: Array


def _plan(params: CiliumParams, data: IdentificationData) -> _Plan:
    start = float(data.time[0])
    finite = np.all(np.isfinite(data.measured_q), axis=1) & (data.measured_time >= start - 1e-12)
    times = data.measured_time[finite]
    measured = data.measured_q[finite]
    duration = float(times[-1] - start)
    if not duration > 0.0:
        raise ValueError("the measurement spans no time")
    # Records every 1 ms exactly, on a step at most the stable one.
    every = math.ceil(_RECORD_STEP / _step_for(params, data) - 1e-9)
    dt = _RECORD_STEP / every
    step = _RECORD_STEP
    x0 = np.concatenate([data.q[0], data.qd[0]])
    trapezoid = None
    schedule = None
    source = data.source
    if isinstance(source, Trapezoid):
        # Simulation time starts at the first row: shift the wave (exact, no resampling).
        trapezoid = source.shifted(source.delay - start)
    else:
        # Held samples taken mid-interval: second-order accurate on the ramps.
        grid = start + (np.arange(math.ceil(duration / step) + 2) + 0.5) * step
        schedule = data.pressure_at(grid)
    return _Plan(start, duration, dt, every, x0, trapezoid, schedule, times, measured)


def _interpolate(result: Any, plan: _Plan) -> Array:
    t = plan.start + result.time
    out = np.empty((plan.times.size, 2))
    for i in range(2):
        spline = CubicHermiteSpline(t, result.q[:, i], result.qd[:, i])
        out[:, i] = spline(np.clip(plan.times, t[0], t[-1]))
    return out


def _run(params: CiliumParams, plan: _Plan) -> Array:
    kwargs: dict[str, Any] = {}
    if plan.trapezoid is not None:
        kwargs["pressure"] = plan.trapezoid
    else:
        kwargs["pressure"] = plan.schedule
        kwargs["pressure_step"] = plan.dt * plan.every
    result = simulate(
        params,
        duration=plan.duration + plan.dt * plan.every,
        dt=plan.dt,
        record_period=plan.dt * plan.every,
        x0=plan.x0,
        **kwargs,
    )
    return _interpolate(result, plan)


def _run_many(plants: list[CiliumParams], plan: _Plan) -> list[Array | None]:
    """Several plants on the same input; in parallel in Rust when the input is a trapezoid."""
    if plan.trapezoid is not None and len(plants) > 1:
        out = simulate_batch(
            plants,
            duration=plan.duration + plan.dt * plan.every,
            dt=plan.dt,
            pressure=plan.trapezoid,
            record_period=plan.dt * plan.every,
            x0=plan.x0,
            on_error="nan",
        )
        runs: list[Array | None] = []
        for b in range(len(plants)):
            if not out["ok"][b]:
                runs.append(None)
                continue
            record = SimpleNamespace(time=out["time"][b], q=out["q"][b], qd=out["qd"][b])
            runs.append(_interpolate(record, plan))
        return runs
    results: list[Array | None] = []
    for plant in plants:
        try:
            results.append(_run(plant, plan))
        except (SimulationError, ValueError):
            results.append(None)
    return results


def _validation(simulated: Array, plan: _Plan) -> Validation:
    error = simulated - plan.measured
    rms = np.sqrt(np.mean(error**2, axis=0))
    spread = np.ptp(plan.measured, axis=0)
    centered = plan.measured - plan.measured.mean(axis=0)
    ss_tot = np.sum(centered**2, axis=0)
    with np.errstate(divide="ignore", invalid="ignore"):
        r2 = 1.0 - np.sum(error**2, axis=0) / ss_tot
        relative = rms / spread
    return Validation(
        time=plan.times,
        measured=plan.measured,
        simulated=simulated,
        rms=rms,
        relative_rms=relative,
        r2=r2,
        x0=plan.x0,
        dt=plan.dt,
    )


def validate(params: CiliumParams, data: IdentificationData) -> Validation:
    """Simulates ``params`` with the measured pressures and compares with the measured
    curvatures (the paper's Fig. 3, bottom).

    The simulation starts at the first row's state (curvatures and rates of the smooth fit)
    and runs the built-in RK4 over the measurement; the wave is used exactly when it is a
    trapezoid, otherwise the pressures are resampled every 1 ms (held, sampled mid-interval).

    Parameters
    ----------
    params : CiliumParams
        The model to simulate (e.g. ``report.params``).
    data : IdentificationData
        The measurement.

    Returns
    -------
    Validation

    Raises
    ------
    SimulationError
        If the model cannot be simulated stably.
    """
    if not isinstance(params, CiliumParams):
        raise ValueError("params must be a cilia.CiliumParams")
    plan = _plan(params, data)
    return _validation(_run(params, plan), plan)


def _refine(
    params: CiliumParams,
    data: IdentificationData,
    fixed: dict[str, float],
    max_evaluations: int,
) -> tuple[CiliumParams, Refinement]:
    """Output-error least squares over the free ratios, the areas held (module notes)."""
    plan = _plan(params, data)
    area = np.array(params.area)
    start = (
        np.array([[params.stiffness[i], *params.damping[i]] for i in range(2)], dtype=float)
        / area[:, None]
    )
    free = [
        (i, j) for i in range(2) for j, term in enumerate(_TERMS) if _name(term, i) not in fixed
    ]
    # Scale each ratio by its term's typical contribution, so that every unknown is O(1)
    # and the finite-difference steps are meaningful even for d4 ~ 0.
    q_scale = np.nanmax(np.abs(data.q), axis=0)
    qd_scale = np.sqrt(np.mean(data.qd**2, axis=0))
    term_scale = np.stack([q_scale, qd_scale, q_scale**2 * qd_scale, q_scale**4 * qd_scale], axis=1)
    pressure_scale = np.sqrt(np.mean(data.pressure**2, axis=0))
    unit = np.array([pressure_scale[i] / term_scale[i, j] for i, j in free])
    x_start = np.array([start[i, j] for i, j in free]) / unit
    initial = np.sqrt(np.mean((_run(params, plan) - plan.measured) ** 2, axis=0))
    # Residuals weighted by the measurement noise per segment (maximum likelihood for white
    # noise); a floor keeps noise-free data well scaled.
    floor = np.maximum(np.asarray(data.noise, dtype=float), 1e-6 * np.ptp(plan.measured, axis=0))
    sigma = np.maximum(floor, 1e-12)
    # The initial state comes from the smooth fit, not the truth: skip its transient (five of
    # the slowest viscous time constants d0/k) so the parameters do not absorb it.
    tau = max(params.damping[i][0] / params.stiffness[i] for i in range(2))
    used = plan.times >= plan.start + 5.0 * tau

    def plant(x: Array) -> CiliumParams | None:
        ratio = start.copy()
        for (i, j), v, u in zip(free, x, unit, strict=True):
            ratio[i, j] = v * u
        absolute = ratio * area[:, None]
        try:
            return params.replace(
                stiffness=(float(absolute[0, 0]), float(absolute[1, 0])),
                damping=(tuple(map(float, absolute[0, 1:])), tuple(map(float, absolute[1, 1:]))),
            )
        except ValueError:
            return None

    bad = np.full(2 * int(used.sum()), 1e6)
    count = [0]
    cache: dict[bytes, Array] = {}

    def residual_of(run: Array | None) -> Array:
        if run is None:
            return bad
        return ((run[used] - plan.measured[used]) / sigma).ravel()

    def fun(x: Array) -> Array:
        key = x.tobytes()
        if key not in cache:
            p = plant(x)
            count[0] += 1
            cache.clear()
            cache[key] = residual_of(_run_many([p], plan)[0] if p is not None else None)
        return cache[key]

    def jac(x: Array) -> Array:
        base = fun(x)
        steps = 1e-5 * np.maximum(np.abs(x), 1e-2)
        plants = [plant(x + np.eye(x.size)[j] * steps[j]) for j in range(x.size)]
        runs = iter(_run_many([p for p in plants if p is not None], plan))
        count[0] += sum(p is not None for p in plants)
        columns = []
        for j, p in enumerate(plants):
            run = next(runs) if p is not None else None
            columns.append((residual_of(run) - base) / steps[j])
        return np.stack(columns, axis=1)

    solution = optimize.least_squares(
        fun,
        x_start,
        jac=jac,
        method="trf",
        x_scale="jac",
        max_nfev=max_evaluations,
        xtol=1e-10,
        ftol=1e-10,
        gtol=1e-10,
    )
    best = plant(solution.x)
    assert best is not None
    dof = max(solution.fun.size - x_start.size, 1)
    s2 = 2.0 * solution.cost / dof
    cov_x = s2 * np.linalg.pinv(solution.jac.T @ solution.jac)
    ratios: dict[str, float] = {}
    errors: dict[str, float] = {}
    covariance = (np.zeros((4, 4)), np.zeros((4, 4)))
    for k, (i, j) in enumerate(free):
        for m, (i2, j2) in enumerate(free):
            if i2 == i:
                covariance[i][j, j2] = cov_x[k, m] * unit[k] * unit[m]
    for i in range(2):
        for j, term in enumerate(_TERMS):
            label = f"{_name(term, i)}/a{i + 1}"
            k = free.index((i, j)) if (i, j) in free else None
            ratios[label] = float(solution.x[k] * unit[k]) if k is not None else float(start[i, j])
            errors[label] = float(math.sqrt(max(covariance[i][j, j], 0.0)))
    final = _run(best, plan)
    refinement = Refinement(
        ratios=ratios,
        standard_errors=errors,
        initial_rms=initial,
        final_rms=np.sqrt(np.mean((final - plan.measured) ** 2, axis=0)),
        evaluations=count[0],
        converged=bool(solution.status > 0),
        covariance=covariance,
    )
    return best, refinement


# --- the entry point ------------------------------------------------------------------------


def identify(
    data: IdentificationData,
    prior: CiliumParams | None = None,
    *,
    formulation: str = "ratio",
    fixed: Mapping[str, float] | None = None,
    weights: ArrayLike | None = None,
    estimate_scale: bool = False,
    validate: bool = True,
    refine: bool = False,
    max_evaluations: int = 12,
    name: str = "identified cilium",
) -> IdentificationReport:
    """Fits ``k_i, d·_i, a_i`` (or their ratios) of eq. (1)-(2) to measured data (eq. 3).

    Parameters
    ----------
    data : IdentificationData
        Rows from :func:`identification_data` (or ``IdentificationData.from_derivatives``).
    prior : CiliumParams, optional
        The known parameters: lengths, masses, inertias (for ``delta = M q'' + C q'``),
        pressure limits, and the ``a_i`` used when only ratios are identified. Default: the
        shipped default cilium.
    formulation : {'ratio', 'paper'}
        See the module notes; ``'ratio'`` is well conditioned, ``'paper'`` is eq. (3).
    fixed : mapping of str to float, optional
        Parameters held at known values, by the paper's names (``'k1'``, ``'d4_2'``, ``'a1'``,
        ...), e.g. ``{'a1': 2.98e-13, 'a2': 5.81e-14}`` from the cavity geometry, or
        ``{'d4_1': 0, 'd4_2': 0}`` for a quadratic damping.
    weights : array_like, shape (N,) or (N, 2), optional
        Non-negative row weights (per sample time, or per sample time and segment); rows of
        weight 0 are left out, e.g. frames next to a valve switch.
    estimate_scale : bool
        Ratio formulation: make ``1/a_i`` a regression coefficient (the ``delta_i`` column).
    validate : bool
        Simulate the identified model with the measured pressures (:func:`validate`).
    refine : bool
        Refine the ratios by output error (simulation error least squares; the areas held),
        starting from the linear fit. Costs ``~(free ratios + 1)`` simulations per iteration.
    max_evaluations : int
        Most optimiser iterations of the refinement, >= 1.
    name : str
        Label of the identified :class:`~cilia.CiliumParams`.

    Returns
    -------
    IdentificationReport

    Raises
    ------
    ValueError
        Bad arguments, or data that cannot determine the unknowns (a constant pressure, a
        segment that never moves, too few rows).

    Warns
    -----
    IdentificationWarning
        When an identified ``d_i(q)`` is not positive over the measured range, or the
        identified parameters are not a valid cilium.

    Notes
    -----
    The residual variance behind the standard errors is taken over the rows' effective degrees
    of freedom (``data.effective_rows``): six cycles folded into one give the same fitted row at
    each phase six times, which counts once. On the default cilium with 1 % curvature noise the
    errors of ``k_i/a_i`` and ``d_i(q)/a_i`` then scatter with about one standard error (0.8-1.2
    over 16 noise draws). Noise-free, the error is the derivatives' bias at the valve switches,
    which the residual only roughly measures.
    """
    if not isinstance(data, IdentificationData):
        raise ValueError("data must be an IdentificationData (see identification_data)")
    prior = prior if prior is not None else CiliumParams.default()
    if not isinstance(prior, CiliumParams):
        raise ValueError("prior must be a cilia.CiliumParams")
    if formulation not in ("ratio", "paper"):
        raise ValueError(f"formulation must be 'ratio' or 'paper', got {formulation!r}")
    if int(max_evaluations) != max_evaluations or max_evaluations < 1:
        raise ValueError(f"max_evaluations must be an integer >= 1, got {max_evaluations!r}")
    fixed_values = _fixed(fixed)
    rows = data.rows
    _enough(rows)
    w = _weights(weights, rows)
    for i in range(2):
        if np.ptp(data.pressure[:, i]) == 0.0:
            raise ValueError(
                f"the pressure of segment {i + 1} is constant ({data.pressure[0, i]:g} Pa): "
                "with no excitation k and d cannot be told apart; drive the valves"
            )
    delta = _dynamic_forces(prior, data)
    blocks, sources = _blocks(data, prior, delta, formulation, fixed_values, estimate_scale)
    for i, block in enumerate(blocks):
        _check_block(block, i, formulation)
        needed = block.columns.shape[1] + 2
        if np.count_nonzero(w[:, i]) < needed:
            raise ValueError(f"segment {i + 1}: {rows} rows cannot determine its unknowns")
    fit = _solve(blocks, w, formulation, rows, data.effective_rows)
    if not math.isfinite(fit.condition_number) or fit.condition_number > 1e12:
        raise ValueError(
            f"the regressor is rank deficient (condition number {fit.condition_number:.3g}): "
            "the data cannot separate the unknowns; fix some or excite the cilium more"
        )

    notes: list[str] = []
    problems: list[str] = []
    for i in range(2):
        stiffness_ratio = _segment_outputs(
            fit, blocks[i], i, fixed_values, formulation, sources[i]
        )[2][0]
        if stiffness_ratio > 0.0:
            fit, note = _positive_damping(
                fit,
                blocks,
                w,
                i,
                fixed_values,
                formulation,
                float(np.min(data.q[:, i])),
                float(np.max(data.q[:, i])),
                _operating_curvature(prior, stiffness_ratio, i),
            )
            if note is not None:
                notes.append(note)

    estimates: dict[str, float] = {}
    errors: dict[str, float] = {}
    ratios: dict[str, float] = {}
    ratio_errors: dict[str, float] = {}
    ratio_cov: list[Array] = []
    absolute: list[Array] = []
    for i in range(2):
        values, se, r, r_se, r_cov = _segment_outputs(
            fit, blocks[i], i, fixed_values, formulation, sources[i]
        )
        absolute.append(values)
        ratio_cov.append(r_cov)
        for name_j, v, e in zip(_SEGMENT_PARAMETERS[i], values, se, strict=True):
            estimates[name_j] = float(v)
            errors[name_j] = float(e)
        for j, term in enumerate(_TERMS):
            label = f"{_name(term, i)}/a{i + 1}"
            ratios[label] = float(r[j])
            ratio_errors[label] = float(r_se[j])
    estimates = {n: estimates[n] for n in PARAMETER_NAMES}
    errors = {n: errors[n] for n in PARAMETER_NAMES}
    ratios = {n: ratios[n] for n in RATIO_NAMES}
    ratio_errors = {n: ratio_errors[n] for n in RATIO_NAMES}

    unit = "N m^2" if formulation == "paper" else "Pa"
    for i in range(2):
        spread = float(np.ptp(fit.lhs[:, i]))
        share = fit.residual_rms[i] / spread if spread > 0 else math.nan
        notes.append(
            f"segment {i + 1}: R^2 = {fit.r2[i]:.4f}, residual RMS {fit.residual_rms[i]:.3g} "
            f"{unit} ({100 * share:.2f}% of the left-hand side's range)"
        )
    # Inertia's share of the pressure balance, with the known (fixed or prior) area factors.
    known_area = np.array([fixed_values.get(f"a{i + 1}", prior.area[i]) for i in range(2)])
    inertia_share = np.linalg.norm(delta, axis=0) / np.linalg.norm(
        data.pressure * known_area, axis=0
    )
    if formulation == "paper" and np.nanmin(fit.r2) < 0.5:
        notes.append(
            "the paper's regression is degenerate here: delta = M q'' + C q' is "
            + " and ".join(f"{100 * s:.2g}%" for s in inertia_share)
            + " of A P, below what the fit can resolve (R^2 "
            + ", ".join(f"{r:.3f}" for r in fit.r2)
            + "), so pi is determined only up to scale and pi = 0 explains the data about as "
            "well (DESIGN.md §7); use formulation='ratio' or fix a_i"
        )
    if formulation == "ratio":
        for i, source in enumerate(sources):
            if source == "prior":
                notes.append(
                    f"segment {i + 1}: only ratios identified; a{i + 1} = {prior.area[i]:.4g} m^4 "
                    "is the prior's and sets the absolute k and d"
                )
            elif source == "fit":
                label = f"a{i + 1}"
                rel = errors[label] / abs(estimates[label]) if estimates[label] else math.inf
                notes.append(
                    f"segment {i + 1}: scale identified from delta, {label} = "
                    f"{estimates[label]:.4g} m^4 ± {100 * rel:.2g}%"
                )

    params, reason = _build_params(prior, absolute, name)
    if reason is not None:
        problems.append(reason)
        warnings.warn(reason, IdentificationWarning, stacklevel=2)

    refinement = None
    if refine and params is not None:
        try:
            params, refinement = _refine(params, data, fixed_values, int(max_evaluations))
        except (SimulationError, ValueError) as error:
            problems.append(f"refinement failed: {error}")
        else:
            ratios = dict(refinement.ratios)
            ratio_errors = dict(refinement.standard_errors)
            ratio_cov = list(refinement.covariance)
            for i in range(2):
                area = params.area[i]
                absolute[i] = np.array([*np.array(_ratios_of(ratios, i)) * area, area])
                for term in _TERMS:
                    label = _name(term, i)
                    if label not in fixed_values:
                        estimates[label] = ratios[f"{label}/a{i + 1}"] * area
                        errors[label] = ratio_errors[f"{label}/a{i + 1}"] * area
            notes.append(
                "refined by output error: simulation RMS "
                + ", ".join(f"{v:.3g}" for v in refinement.initial_rms)
                + " -> "
                + ", ".join(f"{v:.3g}" for v in refinement.final_rms)
                + f" 1/m in {refinement.evaluations} simulations"
                + ("" if refinement.converged else " (not converged)")
            )

    correlations = [_correlation(ratio_cov[i][1:, 1:]) for i in range(2)]
    for i in range(2):
        corr = correlations[i]
        off = [abs(corr[0, 1]), abs(corr[0, 2]), abs(corr[1, 2])]
        if np.all(np.isfinite(off)) and max(off) > 0.9:
            notes.append(
                f"segment {i + 1}: the damping coefficients are collinear (|correlation| up to "
                f"{max(off):.3f}); relative errors d0 {_percent(ratio_errors, ratios, 1, i)}, "
                f"d2 {_percent(ratio_errors, ratios, 2, i)}, d4 "
                f"{_percent(ratio_errors, ratios, 3, i)}: only the function d(q) is well "
                "determined"
            )

    coupling = _coupling(data, blocks, w) if all(b.columns.shape[1] for b in blocks) else None
    if coupling is not None:
        for i in range(2):
            verdict = (
                "the diagonal model cannot represent it (DESIGN.md §5: D_full)"
                if coupling.detected[i]
                else f"below the {100 * COUPLING_THRESHOLD:.0f}% that would show coupling"
            )
            notes.append(
                f"segment {i + 1}: coupled drag terms (the other segment's rate q{2 - i}') "
                f"explain {100 * coupling.explained[i]:.0f}% of the diagonal model's residual "
                f"variance (RMS {coupling.residual_rms[i]:.3g} -> "
                f"{coupling.coupled_residual_rms[i]:.3g} {unit}): {verdict}"
            )

    ranges = tuple((float(np.min(data.q[:, i])), float(np.max(data.q[:, i]))) for i in range(2))
    minimum = np.zeros(2)
    positive = [True, True]
    for i in range(2):
        low, high = ranges[i]
        value, where = _min_damping(np.array(_ratios_of(ratios, i)[1:]), low, high)
        abs_value, abs_where = _min_damping(np.asarray(absolute[i][1:4]), low, high)
        minimum[i] = value
        if not (value > 0.0 and abs_value > 0.0):
            positive[i] = False
            message = (
                f"segment {i + 1}: the identified damping d{i + 1}(q) is not positive over the "
                f"measured range [{low:.4g}, {high:.4g}] 1/m (minimum d/a = {value:.3g} Pa s m "
                f"at q = {where:.4g} 1/m, minimum d = {abs_value:.3g} N s m^3 at q = "
                f"{abs_where:.4g} 1/m): the model would inject energy there"
            )
            problems.append(message)
            warnings.warn(message, IdentificationWarning, stacklevel=2)

    validation = None
    if validate and params is not None:
        try:
            plan = _plan(params, data)
            validation = _validation(_run(params, plan), plan)
        except (SimulationError, ValueError) as error:
            problems.append(f"validation simulation failed: {error}")
        else:
            notes.append(
                "validation (simulated with the measured pressures): RMS "
                + ", ".join(f"{v:.3g}" for v in validation.rms)
                + " 1/m = "
                + ", ".join(f"{100 * v:.2f}%" for v in validation.relative_rms)
                + " of the range, R^2 "
                + ", ".join(f"{v:.4f}" for v in validation.r2)
            )

    return IdentificationReport(
        formulation=formulation,
        estimates=estimates,
        standard_errors=errors,
        ratios=ratios,
        ratio_standard_errors=ratio_errors,
        scale_source=(sources[0], sources[1]),
        fixed=fixed_values,
        fit=fit,
        damping_range=(ranges[0], ranges[1]),
        damping_minimum=minimum,
        damping_positive=(positive[0], positive[1]),
        damping_correlation=(correlations[0], correlations[1]),
        inertia_share=inertia_share,
        coupling=coupling,
        refinement=refinement,
        params=params,
        validation=validation,
        problems=tuple(problems),
        notes=tuple(notes),
        data=data,
        ratio_covariance=(ratio_cov[0], ratio_cov[1]),
    )


def _ratios_of(ratios: Mapping[str, float], segment: int) -> list[float]:
    """``(k, d0, d2, d4)/a`` of one segment (0-based) from a ratio dict."""
    return [ratios[f"{_name(t, segment)}/a{segment + 1}"] for t in _TERMS]


def _correlation(cov: Array) -> Array:
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
    with np.errstate(divide="ignore", invalid="ignore"):
        return cov / np.outer(sd, sd)


def _percent(errors: dict[str, float], values: dict[str, float], term: int, segment: int) -> str:
    label = f"{_name(_TERMS[term], segment)}/a{segment + 1}"
    v = values[label]
    return f"{100 * errors[label] / abs(v):.2g}%" if v else "inf"
