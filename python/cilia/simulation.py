"""Simulation from Python: open loop, closed loop, batches and external plants.

Every loop runs in Rust with the GIL released; Python only converts arguments and wraps the
record in a :class:`SimulationResult`. Two controller timings (DESIGN.md §6):

* ``timing="sampled"`` — the controller runs every ``control_period`` seconds and its
  pressure is held in between, as a valve controller runs it;
* ``timing="continuous"`` — the law is evaluated at every RK4 stage (continuous-time control,
  what an ODE-solver simulation such as the paper's does).

The paper's computed-torque law only works in the second: with mg-scale masses in glycerol the
plant's velocity relaxes within ``M/D ≈ 25 µs``, so a held pressure realizes a fraction of the
commanded acceleration. The ``'robust'`` law (feed-forward on the reference + PI) works sampled.

Constants:

``DEFAULT_MEMORY_BUDGET``
    Bytes a simulation's in-memory record may take (``2 << 30``, 2 GiB) unless
    ``memory_budget=`` or the environment variable ``CILIA_MEMORY_BUDGET`` (bytes) says
    otherwise. A run whose record would not fit is refused before it starts, with the record
    period that would fit; ``stream_to=`` writes the record to a file as the run goes instead
    (constant memory).
``INTEGRATORS``
    The plant integrators :func:`simulate` and :func:`simulate_batch` accept:
    ``('auto', 'rk4', 'ros2')``.
"""

from __future__ import annotations

import dataclasses
import io
import math
import os
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cilia import _check, _cilia
from cilia._cilia import SimulationError, TipLoop
from cilia._io import atomic_open
from cilia.params import CiliumParams

Array = NDArray[np.float64]

__all__ = [
    "DEFAULT_MEMORY_BUDGET",
    "INTEGRATORS",
    "Controller",
    "Metrics",
    "SimulationError",
    "SimulationResult",
    "TipLoop",
    "Trapezoid",
    "simulate",
    "simulate_batch",
]


DEFAULT_MEMORY_BUDGET = 2 << 30
"""Bytes a simulation's in-memory record may take (2 GiB) unless ``memory_budget=`` or the
environment variable ``CILIA_MEMORY_BUDGET`` (bytes) says otherwise. A run whose record would
not fit is refused before it starts, with the record period that would fit; ``stream_to=``
writes the record to a file as the run goes instead (constant memory)."""


MAX_SATURATION = 1.0
"""Longest a valve may stay saturated without a break in a closed-loop run (s) by default."""


def _pair_of(value: Any) -> tuple[float, float] | None:
    if value is None:
        return None
    if isinstance(value, tuple):
        return value  # type: ignore[return-value]
    return (value, value)


def _check_reach(model: CiliumParams, path: TipLoop) -> None:
    """Refuses a loop whose inverse dynamics on ``model`` leaves the valve limits."""
    span = _cilia.loop_pressure_range(model.to_dict(), path)
    if span is None:
        return
    low, high = span
    bad = [
        i
        for i in range(2)
        if low[i] < model.pressure_min[i] - 1e-9 * abs(model.pressure_max[i])
        or high[i] > model.pressure_max[i] * (1 + 1e-9)
    ]
    if not bad:
        return
    best = _cilia.loop_largest_area_ratio(model.to_dict(), path, 0.0, path.scale**2)
    needs = "; ".join(
        f"segment {i + 1} needs {low[i] / 1e3:.1f} to {high[i] / 1e3:.1f} kPa where the valve "
        f"gives {model.pressure_min[i] / 1e3:.0f} to {model.pressure_max[i] / 1e3:.0f} kPa"
        for i in bad
    )
    raise ValueError(
        f"the loop is out of the cilium's reach at {path.frequency:g} cycle/s: {needs}. The "
        f"largest feasible area ratio of this loop is {best:.3f} (TipLoop.with_area_ratio); "
        "TipLoop.design(cilium, frequency) fits one inside; check_reach=False runs it anyway"
    )


def _budget(memory_budget: int | None) -> int:
    if memory_budget is None:
        env = os.environ.get("CILIA_MEMORY_BUDGET")
        if env is None:
            return DEFAULT_MEMORY_BUDGET
        try:
            memory_budget = int(float(env))
        except ValueError:
            raise ValueError(
                f"CILIA_MEMORY_BUDGET must be a number of bytes, got {env!r}"
            ) from None
        name = "CILIA_MEMORY_BUDGET"
    else:
        name = "memory_budget"
    value = _check.number(memory_budget, name)
    if value < 1 or value > 2**62:
        raise ValueError(f"{name} must be in [1, 2**62] bytes, got {memory_budget!r}")
    return int(value)


def _x0(x0: ArrayLike | None) -> tuple[float, ...] | None:
    return None if x0 is None else _check.numbers_of(x0, 4, "x0", "numbers (q1, q2, qd1, qd2)")


@dataclass(frozen=True)
class Trapezoid:
    """The paper's open-loop input: a periodic trapezoidal pressure per segment.

    Both segments are driven synchronously: rise, hold at ``baseline + amplitude``, fall, rest
    at ``baseline``. The paper gives 120 kPa (base) / 140 kPa (tip) and an 8-s period; the ramp
    fractions (10% / 40% / 10%) are an assumption (DESIGN.md §9). The wave is the Rust core's
    ``TrapezoidWave``: every value below is computed there.

    Parameters
    ----------
    amplitude : (float, float) [Pa]
        Peak minus baseline pressure of the (base, tip) segment. Default ``(120e3, 140e3)``.
    period : float [s]
        Period, > 0. Default 8.
    rise, hold, fall : float [-]
        Durations as fractions of the period, >= 0, summing to <= 1; the rest of the period is
        spent at rest. Defaults 0.1, 0.4 and 0.1.
    baseline : (float, float) [Pa]
        Gauge pressure at rest of the (base, tip) segment. Default ``(0, 0)``.
    delay : float [s]
        Time of the first rise's start; in video time, where the wave sits in the video.
        Default 0.
    cycles : int or None, optional
        Number of cycles driven from ``delay`` on (an integral float such as 2.0 is accepted),
        >= 1; ``None`` (default) for an endless wave. Outside them the pressure is at its
        baseline and the valves are silent.

    Raises
    ------
    ValueError
        A field is not a finite number (or pair of numbers), ``cycles`` is not a whole number
        >= 1, or the core rejects the wave (the message names the field).

    Notes
    -----
    Calling the wave, ``wave(t)``, gives the pressures (Pa) at times ``t`` (s): a ``(2,)``
    array for a scalar ``t``, shape ``t.shape + (2,)`` for an array (see :meth:`pressures`).
    """

    amplitude: tuple[float, float] = (120e3, 140e3)
    period: float = 8.0
    rise: float = 0.1
    hold: float = 0.4
    fall: float = 0.1
    baseline: tuple[float, float] = (0.0, 0.0)
    delay: float = 0.0
    cycles: int | None = None

    def __post_init__(self) -> None:
        for name in ("amplitude", "baseline"):
            v = _check.numbers_of(getattr(self, name), 2, name, "pressures (Pa), one per segment")
            object.__setattr__(self, name, v)
        for name in ("period", "rise", "hold", "fall", "delay"):
            object.__setattr__(self, name, _check.number(getattr(self, name), name))
        if self.cycles is not None:
            # Integral floats (2.0) are accepted as counts; the core checks cycles >= 1.
            try:
                whole = not isinstance(self.cycles, bool) and int(self.cycles) == self.cycles
            except (TypeError, ValueError, OverflowError):
                whole = False
            if not whole:
                raise ValueError(f"cycles must be None or an integer >= 1, got {self.cycles!r}")
            object.__setattr__(self, "cycles", int(self.cycles))
        # Validated by the core (names the field).
        _cilia.trapezoid_sample(self.to_dict(), np.zeros(1))

    def to_dict(self) -> dict[str, Any]:
        """The wave as plain values for the core.

        Returns
        -------
        dict
            The fields by name, ``amplitude`` and ``baseline`` as lists (Pa); times in s.
        """
        d = dataclasses.asdict(self)
        d["amplitude"] = list(self.amplitude)
        d["baseline"] = list(self.baseline)
        return d

    def _times(self, t: ArrayLike) -> Array:
        return np.ascontiguousarray(np.asarray(t, dtype=np.float64).ravel())

    def __call__(self, t: ArrayLike) -> Array:
        """Pressures (Pa) at times ``t``: ``(2,)`` for a scalar, ``(T, 2)`` for an array."""
        out = _cilia.trapezoid_sample(self.to_dict(), self._times(t))
        return out[0] if np.ndim(t) == 0 else out.reshape((*np.shape(t), 2))

    def pressures(self, times: ArrayLike) -> Array:
        """Gauge pressures ``(P1, P2)`` at ``times``; the same as calling the wave.

        Parameters
        ----------
        times : float or array_like, shape (N,) [s]
            Times, finite.

        Returns
        -------
        ndarray, shape (N, 2) [Pa]
            The pressures of the (base, tip) segment at each time; shape ``(2,)`` for a scalar
            time (in general ``times.shape + (2,)``).
        """
        return self(times)

    def phase(self, times: ArrayLike) -> Array:
        """Phase in ``[0, 1)`` at ``times``, 0 at the start of a rise (also outside the cycles).

        Parameters
        ----------
        times : float or array_like [s]
            Times, finite.

        Returns
        -------
        ndarray [-]
            The phase as a fraction of the period, of the same shape as ``times``.
        """
        return _cilia.trapezoid_phase(self.to_dict(), self._times(times)).reshape(np.shape(times))

    def shape(self, times: ArrayLike) -> Array:
        """Normalised wave in ``[0, 1]`` at ``times``: 0 at rest, 1 holding, 0 outside the cycles.

        Parameters
        ----------
        times : float or array_like [s]
            Times, finite.

        Returns
        -------
        ndarray [-]
            The level, of the same shape as ``times``.
        """
        return _cilia.trapezoid_level(self.to_dict(), self._times(times)).reshape(np.shape(times))

    def switch_offsets(self) -> Array:
        """Times within a period (s after a rise starts) where the valves switch.

        Returns
        -------
        ndarray, shape (4,) [s]
            Start of rise, of hold, of fall and of rest: ``[0, r, r + h, r + h + f] * period``;
            a zero-length phase repeats a time.
        """
        return np.array(_cilia.trapezoid_switch_offsets(self.to_dict()))

    def switch_times(self, start: float, stop: float) -> Array:
        """All valve switching times in ``[start, stop)``, strictly increasing.

        Every driven cycle switches at its :meth:`switch_offsets`; a zero-length phase gives one
        time, not two.

        Parameters
        ----------
        start, stop : float [s]
            The window, ``start`` included and ``stop`` excluded.

        Returns
        -------
        ndarray [s]
            The switching times, strictly increasing.

        Raises
        ------
        ValueError
            Unless ``start`` and ``stop`` are finite with ``start <= stop``.
        """
        return _cilia.trapezoid_switch_times(self.to_dict(), float(start), float(stop))

    def shifted(self, delay: float) -> Trapezoid:
        """The same wave with its first rise at ``delay``.

        Parameters
        ----------
        delay : float [s]
            The new wave's ``delay``: the time its first rise starts.

        Returns
        -------
        Trapezoid
            A copy with only ``delay`` changed.
        """
        return dataclasses.replace(self, delay=float(delay))


class Controller:
    """The two-stage tracking controller (eq. 4 + eq. 5, corrected), with its memory.

    Parameters
    ----------
    model : CiliumParams
        The controller's model of the cilium (identified parameters, in practice); it may
        differ from the plant it drives.
    path : TipLoop
        Desired tip loop (``TipLoop.design(cilium, f)``, ``TipLoop.cartesian(...)``, ...).
    law : {'paper', 'robust'}, optional
        ``'paper'`` (default): computed torque (eq. 5), gains ``kp = kd = 100`` unless given; its
        reference is the paper's tip-space CLIK (eq. 4). It works only in continuous time on
        its own model (DESIGN.md §6): it is the reference, not the law for a real cilium.
        ``'robust'``: the model's inverse dynamics along the reference plus per-segment PI(D) in
        pressure units, with gains designed for the sampled loop (:mod:`cilia.gains`) from
        ``control_period``, ``sensing`` and ``feedthrough`` unless ``kp``/``ki`` or
        ``loop_gain``/``integral_rate`` are given (then their margins are checked and a
        ``RuntimeWarning`` says when they are unsafe); its reference converges in curvature
        space on the loop's reachable branch. ``'computed_torque'`` and ``'feedforward_pid'``
        are accepted as aliases of the two.
    kp : float or (float, float), optional [Pa m (robust) or 1/s^2 (paper)]
        Proportional gain, >= 0. Robust law: in pressure units (Pa per 1/m), one number for
        both segments or one per segment; default designed. Paper's law: ``κ_P`` of eq. 5 on
        the curvature error in acceleration units, one number; default 100.
    ki : float or (float, float), optional [Pa m/s]
        Robust law only: integral gain in pressure units (Pa per (1/m)·s), >= 0; default
        designed.
    kd : float or (float, float), optional [Pa m s (robust) or 1/s (paper)]
        Derivative gain, >= 0. Robust law: in pressure units (Pa per 1/(m·s)), default from
        ``derivative_time``. Paper's law: ``κ_D`` of eq. 5 on the curvature-rate error, one
        number; default 100.
    loop_gain : float, optional [-]
        Robust law only: ``kp = loop_gain·k/a`` per segment (``k/a`` the model's static gain,
        the pressure per unit curvature), unless ``kp`` is given.
    integral_rate : float, optional [1/s]
        Robust law only: ``ki = kp·integral_rate``, unless ``ki`` is given; without either,
        each segment's designed integral rate.
    derivative_time : float [s]
        Robust law: ``kd`` when ``kd`` is not given, as ``kp·derivative_time`` per segment with
        the ``kp`` in use (designed or given). Default 0 (no derivative action).
    kappa : float [1/s]
        Reference convergence rate, > 0; the paper uses 10 (the default).
    singular_threshold : float [-]
        The tip-space reference damps its inverse Jacobian where the smallest singular value
        of ``J_tip`` falls below ``singular_threshold·(L1 + L2)²/2``; in [0, 1), default 0.02.
        The design loop never comes near it; the straight pose is at 0.
    reference : {'tip', 'curvature'}, optional
        Where the reference converges (default: 'tip' for the paper's law, 'curvature' for the
        robust law).
    control_period : float [s]
        The period the robust law's gains are designed for, > 0 (default 1e-3); run it at that
        period.
    sensing : Sensing, optional
        The measurement the gains must tolerate (latency plus half a frame interval of
        delay); default: a measurement every period, no latency.
    feedthrough : float [-]
        Unmodelled fast response the gains must tolerate, a fraction of the static gain in
        [0, 1] (default 0.3; see :mod:`cilia.gains`).
    check_reach : bool
        Refuse (``ValueError``, naming the largest feasible area ratio) a loop whose inverse
        dynamics on the model needs pressures outside the valve limits. Default True.
    tip_learning : float or None, optional [1/cycle]
        Rate in [0, 10] (0 turns it off) at which measured tips correct the reference's
        curvature branch (``rust/tip_learning.rs``): each harmonic of the tip error falls by
        ``e`` in ``1/tip_learning`` cycles. The real tip of a continuum cilium sits off the PCC
        tip of its curvatures while it moves. Default: 0.5 with the curvature reference (the
        robust law), off otherwise; a rate > 0 needs ``reference='curvature'``.
        :func:`cilia.simulate_external` feeds it the tips a plant reports; a rig calls
        :meth:`learn_tip`.
    adapt : bool or dict, optional
        Online adaptation of the model's ``k_i/a_i`` and ``d_i/a_i`` (the paper's stated
        future work): ``True`` for the defaults, or a dict overriding some of them (default
        False, no adaptation):

        ``forgetting_time`` (s, default 1.0)
            Data this old weigh ``1/e`` (exponential forgetting, independent of the rate).
        ``initial_covariance`` (default 1.0)
            Initial covariance of each multiplier.
        ``max_covariance`` (default 100.0)
            Cap on the eigenvalues of each segment's covariance (no wind-up in a direction
            without excitation).
        ``bounds`` (default ``(0.3, 3.0)``)
            Range of the multipliers.
        ``min_excitation`` (default 0.02)
            No update while the regressor is below this fraction of the valve's pressure span.
        ``filter_time`` (s, default 0.03)
            Both sides of the regression are low-pass filtered with this time constant and
            the damping regressor uses the filter's derivative of ``q`` instead of the given
            ``q'`` (an estimate on any rig, which biases least squares); 0 regresses the raw
            samples. A segment waits ``3·filter_time`` after a saturated interval.

        Two multipliers per segment (dimensionless, 1 = the model as given) scale the
        model's elastic and damping pressures ``A⁻¹K q`` and ``A⁻¹D(q) q'`` (Pa) wherever the
        law uses them; recursive least squares learns them from the pressure held over each
        control interval and the state measured at its end (the Rust core's ``adaptation``
        module documents the regression). A segment's valve at its limit freezes its update.
        The robust law's feedback gains follow the learnt stiffness multiplier (its loop
        gain is relative to ``k/a``), so a model 30% too stiff does not keep gains 30% too
        high: on the Cosserat rod at 1 cycle/s that alone made the valve chatter at its limit.
        The regression trusts ``q``: with camera-rate sensing the estimate between frames is
        the estimator's model prediction, and the damping multipliers come out low (measured
        at 100 fps: 0.87 / 0.50 for a true 1); behind a valve lag the damping multipliers
        also absorb the lag (10 ms: 1.17 / 1.34), which the feed-forward then compensates.
        The multipliers are in :attr:`adaptation`, in :attr:`last` and, for :func:`simulate`,
        in the result's ``stiffness_scale`` and ``damping_scale``. With the paper's law they
        scale its cancellation terms, which does not rescue that law on a mismatched plant:
        it saturates before the multipliers have learnt, and saturated intervals are not used.

    Attributes
    ----------
    design : GainDesign or None
        The robust law's gains and margins (``None`` for the paper's law).
    params : CiliumParams
        The controller's model (``model``).

    Raises
    ------
    ValueError
        Bad arguments (the message names the argument), or, with ``check_reach``, a loop out
        of the model's reach.

    Warns
    -----
    RuntimeWarning
        Robust law with gains given by hand whose margins fall short of the design's bounds
        (the warning gives the largest safe loop gains).

    Notes
    -----
    ``step(t, q, qd)`` performs one update with the measured curvatures ``q`` (1/m) and their
    rates ``qd`` (1/(m s)) at time ``t`` (s) and returns the saturated pressures (Pa) as a
    ``(2,)`` array; ``step_values(t, q1, q2, qd1, qd2)`` returns a tuple with less overhead.
    The first call after construction or :meth:`reset` starts the reference at ``q`` (and the
    adaptation at multipliers 1).
    """

    def __init__(
        self,
        model: CiliumParams,
        path: TipLoop,
        law: str = "paper",
        *,
        kp: float | Sequence[float] | None = None,
        ki: float | Sequence[float] | None = None,
        kd: float | Sequence[float] | None = None,
        loop_gain: float | None = None,
        integral_rate: float | None = None,
        derivative_time: float = 0.0,
        kappa: float = 10.0,
        singular_threshold: float = 0.02,
        reference: str | None = None,
        control_period: float = 1e-3,
        sensing: Any = None,
        feedthrough: float = 0.3,
        check_reach: bool = True,
        tip_learning: float | None = None,
        adapt: bool | Mapping[str, Any] = False,
    ) -> None:
        from cilia import gains as gain_design

        if not isinstance(model, CiliumParams):
            raise ValueError("model must be a cilia.CiliumParams")
        if not isinstance(path, TipLoop):
            raise ValueError("path must be a cilia.TipLoop")
        if not isinstance(law, str):
            raise ValueError(f"law must be 'paper' or 'robust', got {law!r}")
        if reference is not None and reference not in ("tip", "curvature"):
            raise ValueError(f"reference must be 'tip' or 'curvature', got {reference!r}")
        gains = {}
        for name, value in (("kp", kp), ("ki", ki), ("kd", kd)):
            if value is None:
                gains[name] = None
            elif not hasattr(value, "__iter__") or isinstance(value, (str, bytes)):
                gains[name] = _check.number(value, name)
            elif law in ("paper", "computed_torque"):
                raise ValueError(
                    f"{name} must be one number: the paper's law (eq. 5) has one gain for both "
                    f"segments, got {value!r}"
                )
            else:
                gains[name] = _check.numbers_of(value, 2, name, "gains (one per segment)")
        kp, ki, kd = gains["kp"], gains["ki"], gains["kd"]
        derivative_time = _check.number(derivative_time, "derivative_time")
        kappa = _check.number(kappa, "kappa")
        singular_threshold = _check.number(singular_threshold, "singular_threshold")
        control_period = _check.positive(control_period, "control_period")
        if isinstance(adapt, Mapping):
            adapt = dict(adapt)
        elif not isinstance(adapt, bool):
            raise ValueError(f"adapt must be True, False or a dict of settings, got {adapt!r}")
        self.params = model
        self.design = None
        robust = law in ("robust", "feedforward_pid")
        designed: dict[str, Any] = {}
        if robust:
            delay = 0.0
            if sensing is not None:
                from cilia.external import Sensing

                if not isinstance(sensing, Sensing):
                    raise ValueError("sensing must be a cilia.Sensing")
                delay = sensing.delay
            by_hand = any(v is not None for v in (kp, ki, loop_gain, integral_rate))
            design = gain_design.design_gains(
                model, control_period=control_period, delay=delay, feedthrough=feedthrough
            )
            if by_hand:
                static = [model.stiffness[i] / model.area[i] for i in range(2)]
                lg = _check.number(loop_gain, "loop_gain") if loop_gain is not None else None
                rate = (
                    _check.number(integral_rate, "integral_rate")
                    if integral_rate is not None
                    else None
                )
                kp_pair = _pair_of(kp) or (
                    tuple(lg * g for g in static) if lg is not None else design.kp
                )
                ki_pair = _pair_of(ki) or (
                    tuple(k * rate for k in kp_pair)
                    if rate is not None
                    else tuple(
                        k * s.integral_rate for k, s in zip(kp_pair, design.segments, strict=True)
                    )
                )
                design = gain_design.loop_margins(
                    model,
                    kp_pair,
                    ki_pair,
                    control_period=control_period,
                    delay=delay,
                    feedthrough=feedthrough,
                )
                problems = [
                    f"segment {i + 1}: " + "; ".join(s.problems())
                    for i, s in enumerate(design.segments)
                    if not s.safe
                ]
                if problems:
                    safe = gain_design.design_gains(
                        model, control_period=control_period, delay=delay, feedthrough=feedthrough
                    )
                    warnings.warn(
                        "the robust law's gains are beyond the safe range for a "
                        f"{1e3 * control_period:g}-ms loop: "
                        + "; ".join(problems)
                        + ". Largest safe loop gains: "
                        + ", ".join(f"{s.loop_gain:.3g}" for s in safe.segments)
                        + " (cilia.gains)",
                        RuntimeWarning,
                        stacklevel=2,
                    )
            self.design = design
            designed = {"kp": design.kp, "ki": design.ki}
        elif loop_gain is not None or integral_rate is not None:
            raise ValueError("loop_gain and integral_rate apply only to law='robust'")
        self._inner = _cilia.Controller(
            model.to_dict(),
            path,
            law,
            kp=designed.get("kp", kp),
            ki=designed.get("ki", ki),
            kd=kd,
            derivative_time=derivative_time,
            kappa=kappa,
            singular_threshold=singular_threshold,
            reference=reference,
            tip_learning=None
            if tip_learning is None
            else _check.number(tip_learning, "tip_learning"),
            adapt=adapt,
        )
        if check_reach:
            _check_reach(model, self._inner.path)
        # Bound methods of the Rust object: no Python frame per call on the hot path.
        self.step = self._inner.step
        self.step_values = self._inner.step_values

    def learn_tip(self, t: float, tip: ArrayLike) -> None:
        """Learns from a measured tip: the branch correction of ``tip_learning``.

        A no-op when tip learning is off, before the first update, or while a valve is
        saturated.

        Parameters
        ----------
        t : float [s]
            Time the tip was measured (its exposure).
        tip : array_like, shape (2,) [m]
            The measured tip position ``(x, y)``.

        Raises
        ------
        ValueError
            The core rejected the tip or its time.
        """
        self._inner.learn_tip(float(t), np.asarray(tip, dtype=np.float64))

    @property
    def tip_correction(self) -> dict[str, Any] | None:
        """The learned branch correction, if any.

        ``{'cos': [[dq1, dq2], ...], 'sin': [...]}``: the Fourier coefficients (1/m) of the
        correction of the reference's curvature branch in the loop's phase, the mean at
        ``cos`` index 0 (``sin`` index 0 unused); ``None`` without tip learning or before the
        first update.
        """
        return self._inner.tip_correction

    def reset(
        self, t: float = 0.0, q: ArrayLike | None = None, qd: ArrayLike | None = None
    ) -> None:
        """Restarts the reference at ``q`` at time ``t``.

        Also clears :attr:`last`.

        Parameters
        ----------
        t : float [s]
            Time of the restart, finite. Default 0.
        q : array_like, shape (2,), optional [1/m]
            Curvatures the reference starts at. Default: straight, ``(0, 0)``.
        qd : array_like, shape (2,), optional [1/(m s)]
            Curvature rates at the start. Default ``(0, 0)``.

        Raises
        ------
        ValueError
            A non-finite time or a bad ``q`` or ``qd``.
        """
        self._inner.reset(t, q, qd)

    @property
    def path(self) -> TipLoop:
        """The desired loop."""
        return self._inner.path

    @property
    def law(self) -> str:
        """The control law's name.

        ``'paper'`` or ``'robust'`` (also when constructed with an alias).
        """
        return self._inner.law

    @property
    def gains(self) -> dict[str, Any]:
        """The gains in use.

        A dict with ``kp`` and ``kd`` (paper's law: numbers, 1/s² and 1/s) or ``kp``, ``ki``
        and ``kd`` per segment (robust law: Pa m, Pa m/s and Pa m s), and ``kappa`` (1/s).
        """
        return self._inner.gains

    @property
    def last(self) -> dict[str, Any] | None:
        """Details of the last update, or ``None`` before the first.

        A dict with ``pressure`` (saturated, Pa), ``unsaturated`` (Pa), ``saturated``
        (bools), the reference ``q_ref`` (1/m), ``qd_ref`` (1/(m s)), ``qdd_ref``
        (1/(m s²)) and ``tip_ref`` (m), the condition number ``condition`` of ``J_tip(q̄)``,
        ``damping`` (the reference's singularity damping) and, with adaptation,
        ``stiffness_scale`` and ``damping_scale`` (dimensionless).
        """
        return self._inner.last

    @property
    def adaptation(self) -> dict[str, Any] | None:
        """The adaptation's state, or ``None`` without adaptation.

        A dict with ``stiffness`` and ``damping`` (the multipliers per segment, dimensionless),
        ``covariance`` (per segment, 2×2), the counts per segment of ``updates`` made and of
        updates skipped as ``frozen`` (valve saturated), ``not_excited`` and ``rejected``
        (non-finite sample), and the ``settings``. It follows this controller's own updates
        (:meth:`step`, :func:`cilia.simulate_external`); :func:`simulate` runs a copy and
        records the multipliers in the result instead.
        """
        return self._inner.adaptation

    def __repr__(self) -> str:
        return repr(self._inner)


@dataclass(frozen=True)
class Metrics:
    """Measures of one run over its last full cycle (the paper's Figs. 5–6).

    The core computes them (:func:`simulate` and the other runs build them with
    :meth:`from_dict`); the closed-loop measures are ``None`` for an open-loop run.

    Parameters
    ----------
    swept_area : float [m^2]
        Signed area swept by the tip over the last cycle, positive counter-clockwise.
    desired_area : float or None [m^2]
        The desired loop's signed area (closed loop).
    area_ratio : float or None [-]
        ``swept_area / desired_area`` (closed loop).
    tracking_rms, tracking_max : float or None [m]
        RMS and largest tip tracking error ``|x̄ − x|`` over the last cycle (closed loop).
    convergence_time : float or None [s]
        Time from the record's start after which the tip error stays at or below the
        tolerance, by default 2% of the loop's size (of the diameter of a disc of the desired
        area); ``None`` when the last sample is off by more.
    mean_pressure, rms_pressure, peak_pressure : (float, float) [Pa]
        Applied pressure statistics over the last cycle, per segment.
    saturation_fraction : (float, float) [-]
        Fraction of the run's samples with each valve saturated.
    full_cycle : bool
        Whether the record covered a full cycle.
    """

    swept_area: float
    desired_area: float | None
    area_ratio: float | None
    tracking_rms: float | None
    tracking_max: float | None
    convergence_time: float | None
    mean_pressure: tuple[float, float]
    rms_pressure: tuple[float, float]
    peak_pressure: tuple[float, float]
    saturation_fraction: tuple[float, float]
    full_cycle: bool

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Metrics:
        """Builds the metrics from the core's dict.

        Parameters
        ----------
        d : dict
            A value for every field, by name (extra keys are ignored).

        Returns
        -------
        Metrics
            The metrics.
        """
        return cls(**{f.name: d[f.name] for f in dataclasses.fields(cls)})

    def to_dict(self) -> dict[str, Any]:
        """The metrics as plain values (JSON-ready).

        Returns
        -------
        dict
            Every field by name, in the units above.
        """
        return dataclasses.asdict(self)


_ARRAYS = (
    "time",
    "q",
    "qd",
    "pressure",
    "command",
    "unsaturated",
    "saturated",
    "tip",
    "q_ref",
    "qd_ref",
    "qdd_ref",
    "tip_ref",
    "condition",
    "q_measured",
    "q_estimate",
    "stiffness_scale",
    "damping_scale",
)


@dataclass(frozen=True)
class SimulationResult:
    """A recorded run (python-control style): ``t, q, P = result`` unpacks it.

    Unpacking gives time, curvatures and applied pressures. Each array has one row per
    recorded sample (``T`` of them); the second axis is the (base, tip) segment.

    Parameters
    ----------
    time : ndarray, shape (T,) [s]
        Sample times.
    q : ndarray, shape (T, 2) [1/m]
        Curvatures.
    qd : ndarray, shape (T, 2) [1/(m s)]
        Curvature rates (external loops: the estimate the controller used).
    pressure : ndarray, shape (T, 2) [Pa]
        Pressure acting on the plant (after valve dynamics).
    command, unsaturated : ndarray, shape (T, 2) [Pa]
        The controller's saturated command and what it asked for.
    saturated : ndarray of bool, shape (T, 2) [-]
        Which valves were at a limit.
    tip : ndarray, shape (T, 2) [m]
        Tip positions.
    q_ref : ndarray, shape (T, 2), or None [1/m]
        The reference curvatures ``q̄`` (closed loop only).
    qd_ref : ndarray, shape (T, 2), or None [1/(m s)]
        The reference's rates ``q̄'`` (closed loop only).
    qdd_ref : ndarray, shape (T, 2), or None [1/(m s^2)]
        The reference's accelerations ``q̄''`` (closed loop only).
    tip_ref : ndarray, shape (T, 2), or None [m]
        The desired tip ``x̄`` (closed loop only).
    condition : ndarray, shape (T,), or None [-]
        Condition number of ``J_tip(q̄)`` (closed loop only).
    metrics : Metrics or None
        Measures over the last full ``period``.
    period : float [s]
        Cycle used for the metrics (0 when there was none).
    q_measured : ndarray, shape (T, 2), or None, optional [1/m]
        External loops (:func:`cilia.simulate_external`): the measurement the controller
        received at each update (NaN where none arrived).
    q_estimate : ndarray, shape (T, 2), or None, optional [1/m]
        External loops: the state estimate the controller used.
    stiffness_scale, damping_scale : ndarray, shape (T, 2), or None, optional [-]
        Adaptive controllers: the multipliers on the model's elastic and damping terms that
        the command in force used.
    integrator : str or None, optional
        How the plant was integrated: ``'rk4'`` or ``'ros2'`` (see :func:`simulate`);
        ``None`` for plants integrated elsewhere (the rod).
    dt : float or None, optional [s]
        The plant step it used.
    """

    time: Array
    q: Array
    qd: Array
    pressure: Array
    command: Array
    unsaturated: Array
    saturated: NDArray[np.bool_]
    tip: Array
    q_ref: Array | None
    qd_ref: Array | None
    qdd_ref: Array | None
    tip_ref: Array | None
    condition: Array | None
    metrics: Metrics | None
    period: float
    q_measured: Array | None = None
    q_estimate: Array | None = None
    stiffness_scale: Array | None = None
    damping_scale: Array | None = None
    integrator: str | None = None
    dt: float | None = None

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> SimulationResult:
        """Builds a result from the core's dict of arrays.

        Parameters
        ----------
        d : dict
            The arrays by field name (missing ones become ``None``), and optionally
            ``metrics`` (the core's metrics dict), ``period`` (s), ``integrator`` and ``dt``
            (s).

        Returns
        -------
        SimulationResult
            The result.
        """
        metrics = Metrics.from_dict(d["metrics"]) if "metrics" in d else None
        kwargs = {k: d.get(k) for k in _ARRAYS}
        period = float(d.get("period", 0.0) or 0.0)
        dt = d.get("dt")
        return cls(
            **kwargs,
            metrics=metrics,
            period=period,
            integrator=d.get("integrator"),
            dt=None if dt is None else float(dt),
        )

    def __iter__(self) -> Iterator[Array]:
        return iter((self.time, self.q, self.pressure))

    @property
    def closed_loop(self) -> bool:
        """Whether the run had a reference.

        True when :attr:`tip_ref` was recorded.
        """
        return self.tip_ref is not None

    def metrics_over(self, period: float, tolerance: float | None = None) -> Metrics:
        """Metrics over another final window ``period``.

        Parameters
        ----------
        period : float [s]
            Length of the final window, > 0.
        tolerance : float or None, optional [m]
            Tip error below which the run counts as converged (``convergence_time``).
            Default: 2% of the diameter of a disc of the desired loop's area (0 open loop).

        Returns
        -------
        Metrics
            The metrics over the window (``saturation_fraction`` and ``convergence_time`` over
            the whole record).

        Raises
        ------
        ValueError
            A ``period`` that is not finite and > 0, or a record of fewer than 2 samples.
        """
        area = self.metrics.desired_area if self.metrics else None
        d = _cilia.metrics(
            self.time,
            self.tip,
            self.pressure,
            np.ascontiguousarray(self.saturated),
            float(period),
            tip_ref=self.tip_ref,
            desired_area=area,
            tolerance=tolerance,
        )
        return Metrics.from_dict(d)

    def cycle_metrics(self, period: float | None = None) -> list[Metrics]:
        """Metrics over each whole cycle of the record, from its first sample on.

        Parameters
        ----------
        period : float or None, optional [s]
            Cycle length, > 0; default the run's :attr:`period`.

        Returns
        -------
        list of Metrics
            One per whole cycle ``[t0 + nT, t0 + (n + 1)T]``, in order. Each is computed on
            that cycle's samples alone (its ``saturation_fraction`` too, and its
            ``convergence_time`` from the cycle's start), so that e.g.
            ``[m.area_ratio for m in result.cycle_metrics()]`` shows how fast a loop
            converges.
        """
        period = _check.positive(self.period if period is None else period, "period")
        t = np.asarray(self.time)
        if t.size < 2:
            return []
        area = self.metrics.desired_area if self.metrics else None
        tol = 1e-9 * period
        count = math.floor((t[-1] - t[0]) / period + 1e-9)
        out = []
        for n in range(count):
            lo = int(np.searchsorted(t, t[0] + n * period - tol))
            hi = int(np.searchsorted(t, t[0] + (n + 1) * period + tol, side="right"))
            w = slice(lo, hi)
            d = _cilia.metrics(
                np.ascontiguousarray(t[w]),
                np.ascontiguousarray(self.tip[w]),
                np.ascontiguousarray(self.pressure[w]),
                np.ascontiguousarray(self.saturated[w]),
                period,
                tip_ref=None if self.tip_ref is None else np.ascontiguousarray(self.tip_ref[w]),
                desired_area=area,
            )
            out.append(Metrics.from_dict(d))
        return out

    def arrays(self) -> dict[str, Array]:
        """The recorded arrays by name.

        Returns
        -------
        dict of str to ndarray
            Every array field that is not ``None`` (closed-loop, external-loop and adaptation
            arrays only when present), in the units of the fields.
        """
        return {k: getattr(self, k) for k in _ARRAYS if getattr(self, k) is not None}

    def save_npz(self, path: str | Path) -> Path:
        """Writes all arrays to a compressed ``.npz`` file, atomically.

        Parameters
        ----------
        path : str or Path
            The file to write (replaced if it exists).

        Returns
        -------
        Path
            ``path``, as a :class:`~pathlib.Path`.
        """
        p = Path(path)
        with atomic_open(p, "wb") as f:
            f.write(self.npz_bytes())
        return p

    def npz_bytes(self) -> bytes:
        """The arrays as the bytes of a compressed ``.npz`` file.

        Returns
        -------
        bytes
            The file's content, one entry per array of :meth:`arrays`.
        """
        buf = io.BytesIO()
        np.savez_compressed(buf, **self.arrays())
        return buf.getvalue()

    def save_csv(self, path: str | Path) -> Path:
        """Writes the arrays as CSV columns (``time, q1, q2, ...``), atomically.

        Parameters
        ----------
        path : str or Path
            The file to write (replaced if it exists); its content is :meth:`csv_bytes`.

        Returns
        -------
        Path
            ``path``, as a :class:`~pathlib.Path`.
        """
        p = Path(path)
        with atomic_open(p, "wb") as f:
            f.write(self.csv_bytes())
        return p

    def csv_bytes(self) -> bytes:
        """The arrays as the bytes of a CSV file with columns ``time, q1, q2, ...``.

        Returns
        -------
        bytes
            UTF-8 text: a header line of column names, then one line per sample. A ``(T,)``
            array is one column, a ``(T, 2)`` array two (its name with ``1`` and ``2``
            appended); values in the fields' units with 10 significant digits, booleans as
            0 and 1.
        """
        cols: list[tuple[str, Array]] = []
        for name, a in self.arrays().items():
            a = np.asarray(a)
            if a.ndim == 1:
                cols.append((name, a))
            else:
                cols += [(f"{name}{i + 1}", a[:, i]) for i in range(a.shape[1])]
        header = ",".join(n for n, _ in cols)
        data = np.column_stack([c.astype(np.float64) for _, c in cols])
        buf = io.StringIO()
        np.savetxt(buf, data, delimiter=",", header=header, comments="", fmt="%.10g")
        return buf.getvalue().encode("utf-8")


def _steps(period: float | None, dt: float, name: str) -> int:
    if period is None:
        return 1
    period = _check.positive(period, name)
    if period / dt > 1e9:
        raise ValueError(f"{name} must be at most 1e9 steps of dt = {dt} s, got {period}")
    n = round(period / dt)
    if n < 1 or abs(n * dt - period) > 1e-9 * max(period, dt):
        raise ValueError(f"{name} must be a whole multiple of dt = {dt} s, got {period}")
    return n


INTEGRATORS = ("auto", "rk4", "ros2")
"""The plant integrators :func:`simulate` and :func:`simulate_batch` accept."""

DEFAULT_DT = 5e-5
"""RK4's default step (s): below the default cilium's explicit-stability limit (~6.8e-5 s)."""

ROS2_DEFAULT_DT = 1e-3
"""ROS2's default step (s), when no control or pressure period gives one: the 1-kHz loop."""


def _integrator(
    integrator: str,
    dt: float | None,
    timing: str,
    valve_time_constant: float,
    period: float | None,
    record_period: float | None,
    laws: Sequence[str] = (),
) -> tuple[str, float]:
    """Resolves ``integrator`` and ``dt`` (see :func:`simulate`): ``(name, dt)``.

    ``'auto'`` takes ROS2 at ``period`` (the control or pressure period) when the user gave no
    ``dt``, the run is sampled with ideal valves, ``record_period`` is a whole multiple of it
    and no controller in ``laws`` is the paper's computed torque; RK4 at ``dt`` (default
    :data:`DEFAULT_DT`) otherwise, which keeps every run that names its step the RK4 run it
    was. The paper's law steers through ``M v`` alone, so what it does under a held pressure
    lives in the plant's ~25-µs velocity relaxation, which ROS2 at 1 ms damps instead of
    resolving: its swept area there differs from RK4's by 8–20% (measured at 0.1–1 Hz).
    """
    if integrator not in INTEGRATORS:
        raise ValueError(f"integrator must be one of {', '.join(INTEGRATORS)}, got {integrator!r}")
    ros2_applies = timing == "sampled" and valve_time_constant == 0.0
    if integrator == "rk4":
        return "rk4", _check.positive(DEFAULT_DT if dt is None else dt, "dt")
    if integrator == "ros2":
        if not ros2_applies:
            raise ValueError(
                "integrator 'ros2' needs timing='sampled' and valve_time_constant=0; "
                "use 'rk4' for continuous control or valve dynamics"
            )
        step = dt if dt is not None else (period if period is not None else ROS2_DEFAULT_DT)
        return "ros2", _check.positive(step, "dt")
    if dt is None and period is not None and ros2_applies and "paper" not in laws:
        period = _check.positive(period, "control_period")
        if record_period is None or _whole_multiple(record_period, period):
            return "ros2", period
    return "rk4", _check.positive(DEFAULT_DT if dt is None else dt, "dt")


def _whole_multiple(value: float, step: float) -> bool:
    n = round(value / step)
    return n >= 1 and abs(n * step - value) <= 1e-9 * max(value, step)


def _progress_callback(progress: bool | Callable[[float], Any], label: str):
    if callable(progress):
        return progress, None
    if not progress:
        return None, None
    from rich.progress import BarColumn, Progress, TextColumn, TimeRemainingColumn

    bar = Progress(
        TextColumn(label),
        BarColumn(),
        TextColumn("{task.percentage:>3.0f}%"),
        TimeRemainingColumn(),
    )
    task = bar.add_task(label, total=1.0)
    bar.start()
    return (lambda f: bar.update(task, completed=f)), bar


def _pressure_source(pressure: Any, duration: float, sample: float, dt: float) -> dict[str, Any]:
    if isinstance(pressure, Trapezoid):
        return {"trapezoid": pressure.to_dict()}
    if callable(pressure):
        t = np.arange(0.0, duration + sample, sample)
        try:
            values = np.array([np.asarray(pressure(ti), dtype=np.float64) for ti in t])
        except Exception as e:
            raise ValueError(f"pressure(t) must return two pressures (Pa): {e}") from e
        if values.shape != (t.size, 2):
            raise ValueError(
                f"pressure(t) must return two pressures (Pa), got shape {values.shape[1:]}"
            )
        return {"schedule": (0.0, sample, np.ascontiguousarray(values), "hold")}
    arr = np.asarray(pressure, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 2:
        raise ValueError(
            "pressure must be a Trapezoid, a function of t, or an (M, 2) array sampled every "
            f"pressure_step seconds; got shape {arr.shape}"
        )
    return {"schedule": (0.0, sample, np.ascontiguousarray(arr), "hold")}


def simulate(
    plant: CiliumParams | None = None,
    *,
    duration: float,
    dt: float | None = None,
    pressure: Trapezoid | Callable[[float], ArrayLike] | ArrayLike | None = None,
    pressure_step: float | None = None,
    controller: Controller | None = None,
    timing: str = "sampled",
    control_period: float | None = None,
    record_period: float | None = None,
    valve_time_constant: float = 0.0,
    x0: ArrayLike | None = None,
    period: float | None = None,
    progress: bool | Callable[[float], Any] = False,
    memory_budget: int | None = None,
    stream_to: str | Path | None = None,
    max_saturation: float = MAX_SATURATION,
    integrator: str = "auto",
) -> SimulationResult:
    """Simulates the built-in plant driven open or closed loop.

    Parameters
    ----------
    plant : CiliumParams, optional
        The simulated cilium (default: the shipped default).
    duration : float [s]
        Simulated time, > 0.
    dt : float or None, optional [s]
        Plant step. For RK4 (default 5e-5 s) the default cilium needs ``dt <= 5.4e-5`` s
        with sampled control; an unstable step is diagnosed with the step that would work.
    pressure : Trapezoid, callable or array_like, shape (M, 2), optional [Pa]
        Open-loop input: a trapezoid, a function ``f(t) -> (P1, P2)`` of the time (s) sampled
        every ``pressure_step``, or samples every ``pressure_step`` seconds (held).
    pressure_step : float or None, optional [s]
        Sample period of a callable or array ``pressure``, > 0 (default ``control_period``,
        else ``dt``); with ``integrator='auto'`` also the step ROS2 takes open loop.
    controller : Controller, optional
        Closed loop (exactly one of ``pressure`` and ``controller``).
    timing : {'sampled', 'continuous'}, optional
        See the module notes. Default ``'sampled'``.
    control_period, record_period : float or None, optional [s]
        Controller and recording periods (whole multiples of ``dt``; default every step).
    valve_time_constant : float [s]
        First-order valve lag; 0 (default) for ideal valves.
    x0 : array_like, shape (4,), optional [1/m, 1/m, 1/(m s), 1/(m s)]
        Initial ``(q1, q2, qd1, qd2)`` (default: straight, at rest).
    period : float or None, optional [s]
        Cycle for the metrics, > 0 (default: the loop's or trapezoid's period).
    progress : bool or callable, optional
        Show a progress bar (or call ``progress(fraction)`` with the fraction done, 0 to 1).
        Default False.
    memory_budget : int, optional
        Bytes the in-memory record may take (default :data:`DEFAULT_MEMORY_BUDGET`, 2 GiB, or
        the environment variable ``CILIA_MEMORY_BUDGET``), in ``[1, 2**62]``; a run beyond it
        is refused before it starts, with the record period that would fit.
    stream_to : str or Path, optional
        Write the record to this ``.npy`` file as the run goes (constant memory; see
        :mod:`cilia.stream`); the result's arrays are then memory-mapped views of the file.
        The file appears only once the run succeeded.
    max_saturation : float [s]
        Closed loop: longest a valve may stay saturated without a break (> 0; ``inf`` for
        no limit) before the run stops with ``SimulationError(kind='saturated')``: a reference
        the valves cannot follow is an error, not a result (default 1 s).
    integrator : {'auto', 'rk4', 'ros2'}, optional
        How the plant advances. ``'rk4'``: classical RK4 at ``dt``, the paper's reference.
        ``'ros2'``: the L-stable Rosenbrock step of the core, which takes the control period
        itself as its step (sampled control and ideal valves only; ``dt`` defaults to
        ``control_period``, or ``pressure_step`` open loop, or 1 ms): 10–15× faster, and
        within the tolerances stated in the README of RK4 at a small step. ``'auto'``
        (default): ROS2 at the control (or pressure) period when ``dt`` is not given, the
        timing is sampled, valves are ideal, ``record_period`` is a multiple of that period
        and the law is not the paper's (whose sampled behaviour lives in the fast mode ROS2
        damps); RK4 otherwise. The result's ``integrator`` and ``dt`` say which was used.

    Returns
    -------
    SimulationResult
        The record and its :class:`Metrics` over the last full ``period``
        (``saturation_fraction`` and ``convergence_time`` over the whole run).

    Raises
    ------
    ValueError
        Bad arguments (the message names the argument), or a record beyond the memory budget.
    SimulationError
        The run stopped early; ``.partial`` holds the record so far, ``.kind`` says why and
        ``.recommended_dt`` a stable step where that is the cause.
    """
    plant = plant if plant is not None else CiliumParams.default()
    if not isinstance(plant, CiliumParams):
        raise ValueError("plant must be a cilia.CiliumParams")
    duration = _check.positive(duration, "duration")
    period = None if period is None else _check.positive(period, "period")
    valve_time_constant = _check.number(valve_time_constant, "valve_time_constant")
    if not isinstance(timing, str):
        raise ValueError(f"timing must be 'sampled' or 'continuous', got {timing!r}")
    step_period = control_period if controller is not None else pressure_step
    integrator, dt = _integrator(
        integrator,
        dt,
        timing,
        valve_time_constant,
        step_period,
        record_period,
        () if controller is None else (controller.law,),
    )
    budget = _budget(memory_budget)
    control_every = _steps(control_period, dt, "control_period")
    record_every = _steps(record_period, dt, "record_period")
    if (pressure is None) == (controller is None):
        raise ValueError("give exactly one of pressure (open loop) and controller (closed loop)")
    kwargs: dict[str, Any] = {}
    if controller is not None:
        if not isinstance(controller, Controller):
            raise ValueError("controller must be a cilia.Controller")
        kwargs["controller"] = controller._inner
    else:
        sample = _check.positive(
            pressure_step if pressure_step is not None else (control_period or dt),
            "pressure_step",
        )
        kwargs.update(_pressure_source(pressure, duration, sample, dt))
    stream = None
    if stream_to is not None:
        from cilia.stream import CHUNK_SAMPLES, RecordStream

        area = controller.path.area if controller is not None else None
        tolerance = 0.0 if area is None else 0.04 * math.sqrt(abs(area) / math.pi)
        stream = RecordStream(stream_to, tolerance)
        kwargs["chunk"] = (CHUNK_SAMPLES, stream)
    callback, bar = _progress_callback(progress, "simulating")
    ok = False
    try:
        d = _cilia.simulate(
            plant.to_dict(),
            duration,
            dt,
            timing=timing,
            control_every=control_every,
            record_every=record_every,
            valve_time_constant=valve_time_constant,
            x0=_x0(x0),
            period=period,
            progress=callback,
            memory_budget=budget,
            max_saturation=_check.number(max_saturation, "max_saturation", finite=False),
            integrator=integrator,
            **kwargs,
        )
        ok = True
    except BaseException as e:
        partial = getattr(e, "partial", None)
        if isinstance(partial, dict):
            e.partial = SimulationResult.from_dict(partial)  # type: ignore[attr-defined]
        raise
    finally:
        if bar is not None:
            bar.stop()
        if stream is not None:
            stream.close(ok)
    if stream is not None:
        return _streamed_result(stream, controller, float(d["period"]))
    return SimulationResult.from_dict(d)


def _streamed_result(stream, controller: Controller | None, period: float) -> SimulationResult:
    """The result of a streamed run: arrays mapped from the file, metrics over its last cycle
    (computed from that slice only) and over the whole run (from the stream's counters)."""
    from cilia.stream import load_record

    arrays = load_record(stream.path)
    t = arrays["time"]
    # Bisect by hand: searchsorted would copy the strided, file-backed time column whole.
    lo, hi, first = 0, t.size - 1, float(t[-1]) - period * (1 + 1e-9)
    while lo < hi:
        mid = (lo + hi) // 2
        lo, hi = (mid + 1, hi) if t[mid] < first else (lo, mid)
    window = slice(max(lo - 1, 0), None)
    area = controller.path.area if controller is not None else None
    tip_ref = arrays.get("tip_ref")
    m = _cilia.metrics(
        np.ascontiguousarray(t[window]),
        np.ascontiguousarray(arrays["tip"][window]),
        np.ascontiguousarray(arrays["pressure"][window]),
        np.ascontiguousarray(arrays["saturated"][window]),
        period,
        tip_ref=None if tip_ref is None else np.ascontiguousarray(tip_ref[window]),
        desired_area=area,
        tolerance=stream.tolerance,
    )
    m["saturation_fraction"] = stream.saturation_fraction()
    m["full_cycle"] = bool(t[-1] - t[0] >= period * (1 - 1e-9))
    if tip_ref is not None:
        i = stream.convergence_index()
        m["convergence_time"] = None if i is None else float(t[min(i, t.size - 1)] - t[0])
    return SimulationResult.from_dict({**arrays, "metrics": m, "period": period})


def simulate_batch(
    plants: Sequence[CiliumParams],
    *,
    duration: float,
    dt: float | None = None,
    controllers: Sequence[Controller] | None = None,
    pressure: Trapezoid | None = None,
    timing: str = "sampled",
    control_period: float | None = None,
    record_period: float | None = None,
    valve_time_constant: float = 0.0,
    x0: ArrayLike | None = None,
    period: float | None = None,
    on_error: str = "raise",
    memory_budget: int | None = None,
    max_saturation: float = MAX_SATURATION,
    integrator: str = "auto",
    records: bool = True,
) -> dict[str, Any]:
    """Runs many plants in parallel (one Rust thread per core) and stacks the results.

    Give either one ``Controller`` per plant or one ``pressure`` trapezoid for all. All records
    together must fit in ``memory_budget``. Ctrl-C (or SIGTERM under the ``cilia`` command)
    stops every run within a millisecond or so and raises.

    Parameters
    ----------
    plants : sequence of CiliumParams
        The simulated cilia, at least one.
    duration : float [s]
        Simulated time of each run, > 0.
    dt : float or None, optional [s]
        Plant step, as in :func:`simulate` (where ``'auto'`` takes ROS2 at
        ``control_period``).
    controllers : sequence of Controller, optional
        Closed loop: one controller per plant.
    pressure : Trapezoid, optional
        Open loop: one trapezoidal input for every plant (exactly one of ``controllers`` and
        ``pressure``).
    timing : {'sampled', 'continuous'}, optional
        As in :func:`simulate`. Default ``'sampled'``.
    control_period, record_period : float or None, optional [s]
        Controller and recording periods (whole multiples of ``dt``; default every step).
    valve_time_constant : float [s]
        First-order valve lag; 0 (default) for ideal valves.
    x0 : array_like, shape (4,), optional [1/m, 1/m, 1/(m s), 1/(m s)]
        Initial ``(q1, q2, qd1, qd2)`` of every run (default: straight, at rest).
    period : float or None, optional [s]
        Cycle for the metrics, > 0 (default: the loop's or trapezoid's period).
    on_error : {'raise', 'nan'}, optional
        ``'raise'`` (default): a failed run raises ``SimulationError`` naming it. ``'nan'``:
        failed runs are NaN-filled in the stacked arrays instead.
    memory_budget : int, optional
        Bytes all records together may take (see :func:`simulate`).
    max_saturation : float [s]
        Runs whose valves stay saturated longer than this fail (see :func:`simulate`;
        default 1 s).
    integrator : {'auto', 'rk4', 'ros2'}, optional
        As in :func:`simulate`. Default ``'auto'``.
    records : bool, optional
        False keeps only each run's metrics (no arrays; one record per thread in memory at
        a time): what Monte Carlo studies need. Default True.

    Returns
    -------
    dict
        Stacked arrays ``(B, T, ...)`` for each recorded quantity (by the names of the
        :class:`SimulationResult` fields, in their units; absent when no run succeeded or
        with ``records=False``), ``metrics`` (a list of :class:`Metrics` or ``None``),
        ``errors`` (a list of messages or ``None``), ``error_kinds`` (each failed run's
        ``SimulationError.kind``, else ``None``), ``ok`` (a bool array), and ``integrator``
        and ``dt`` (how the plants were integrated; ``dt`` in s).

    Raises
    ------
    ValueError
        Bad arguments (the message names the argument), or records beyond the memory budget.
    SimulationError
        With ``on_error='raise'``, the first failed run (``batch run i: ...``).
    """
    if on_error not in ("raise", "nan"):
        raise ValueError(f"on_error must be 'raise' or 'nan', not {on_error!r}")
    if not isinstance(records, bool):
        raise ValueError(f"records must be True or False, got {records!r}")
    plants = list(plants)
    if not plants or not all(isinstance(p, CiliumParams) for p in plants):
        raise ValueError("plants must be a non-empty sequence of cilia.CiliumParams")
    if not isinstance(timing, str):
        raise ValueError(f"timing must be 'sampled' or 'continuous', got {timing!r}")
    duration = _check.positive(duration, "duration")
    period = None if period is None else _check.positive(period, "period")
    kwargs: dict[str, Any] = {}
    if controllers is not None:
        controllers = list(controllers)
        if not all(isinstance(c, Controller) for c in controllers):
            raise ValueError("controllers must be cilia.Controller objects")
        kwargs["controllers"] = [c._inner for c in controllers]
    integrator, dt = _integrator(
        integrator,
        dt,
        timing,
        _check.number(valve_time_constant, "valve_time_constant"),
        control_period if controllers is not None else None,
        record_period,
        [c.law for c in controllers] if controllers is not None else (),
    )
    if pressure is not None:
        if not isinstance(pressure, Trapezoid):
            raise ValueError("pressure must be a cilia.Trapezoid for batch runs")
        kwargs["trapezoid"] = pressure.to_dict()
    raw = _cilia.simulate_batch(
        [p.to_dict() for p in plants],
        duration,
        dt,
        timing=timing,
        control_every=_steps(control_period, dt, "control_period"),
        record_every=_steps(record_period, dt, "record_period"),
        valve_time_constant=_check.number(valve_time_constant, "valve_time_constant"),
        x0=_x0(x0),
        period=period,
        memory_budget=_budget(memory_budget),
        max_saturation=_check.number(max_saturation, "max_saturation", finite=False),
        integrator=integrator,
        records=records,
        **kwargs,
    )
    errors = [r.get("error") for r in raw]
    if on_error == "raise":
        for i, e in enumerate(errors):
            if e is not None:
                raise SimulationError(f"batch run {i}: {e}")
    good = next((r for r in raw if "error" not in r), None)
    out: dict[str, Any] = {
        "errors": errors,
        "error_kinds": [r.get("kind") for r in raw],
        "ok": np.array([e is None for e in errors]),
        "integrator": integrator,
        "dt": dt,
    }
    out["metrics"] = [Metrics.from_dict(r["metrics"]) if "metrics" in r else None for r in raw]
    if good is None:
        return out
    for key in _ARRAYS:
        if key not in good:
            continue
        template = np.asarray(good[key])
        stack = np.full((len(raw), *template.shape), np.nan)
        for i, r in enumerate(raw):
            if "error" not in r:
                stack[i] = r[key]
        out[key] = stack.astype(bool) if template.dtype == bool else stack
    return out
