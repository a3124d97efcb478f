"""The realistic loop: cilia's controller on a plant it does not simulate itself (DESIGN.md §10).

One protocol (:mod:`cilia.plants.protocol`) for the built-in model, the Cosserat-rod cilium and
a real rig. Every control period the loop

1. fuses the measurements that have *arrived* by now into the state estimate
   (:class:`Estimator`: ``q̂`` and ``q̂'`` at the present, from camera-rate, delayed, noisy ``q``;
   the plant's own ``q'`` is never used, since a rig has none);
2. runs the controller (Rust) on ``(q̂, q̂')``;
3. sends the command through the valves (optional first-order lag, the mean pressure over the
   period is what the plant receives: exact for a held command) and steps the plant.

For a simulated plant, :class:`Sensing` says what the camera does: a frame every ``1/rate``
seconds (a whole number of control periods), ``latency`` seconds from exposure to the
controller, white noise on ``q``. A rig's own measurements carry their own time stamps
(``Measurement.time``, the exposure time); a repeated time stamp means "no new frame".

The record's ``q`` and ``tip`` are the plant's own (noise-free) report, ``q_measured`` what the
controller received, ``q_estimate`` and ``qd`` the estimate; metrics use the plant's tip when it
reports one.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cilia import _check, _cilia
from cilia._cilia import SimulationError
from cilia.params import CiliumParams
from cilia.plants.protocol import Measurement, as_measurement

__all__ = ["Estimator", "Sensing", "simulate_external"]

Array = NDArray[np.float64]


def _number(value: Any, name: str, unit: str, *, strict: bool = True) -> float:
    """A finite number > 0 (``strict``) or >= 0, named in the error (see :mod:`cilia._check`)."""
    return _check.positive(value, name, unit) if strict else _check.non_negative(value, name, unit)


@dataclass(frozen=True)
class Sensing:
    """What the controller sees of a simulated plant: how often, how late, how noisy.

    Parameters
    ----------
    rate : float or None, optional [1/s]
        Measurements per second (a camera's frame rate), > 0; ``None`` (default) for one at
        every control update. ``1/rate`` must be a whole number of control periods.
    latency : float [s]
        Time from a frame's exposure to its arrival at the controller, >= 0. Default 0.
    noise : float or (float, float) [1/m]
        Standard deviation of white noise added to each measured curvature, >= 0: one for
        both segments or one per segment (stored as a pair). Default 0.
    tip_noise : float [m]
        Standard deviation of white noise added to each coordinate of a measured tip, >= 0.
        Default 0.
    seed : int
        Seed of the noise. Default 0.

    Raises
    ------
    ValueError
        A value out of its range (the message names it and its unit).
    """

    rate: float | None = None
    latency: float = 0.0
    noise: float | tuple[float, float] = 0.0
    tip_noise: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        if self.rate is not None:
            object.__setattr__(self, "rate", _number(self.rate, "sensing rate", "1/s"))
        object.__setattr__(
            self, "latency", _number(self.latency, "sensing latency", "s", strict=False)
        )
        noise = self.noise
        pair = (noise, noise) if np.ndim(noise) == 0 else tuple(noise)
        if len(pair) != 2:
            raise ValueError(f"sensing noise must be a number or two numbers (1/m), got {noise!r}")
        object.__setattr__(
            self,
            "noise",
            tuple(_number(v, "sensing noise", "1/m", strict=False) for v in pair),
        )
        object.__setattr__(
            self, "tip_noise", _number(self.tip_noise, "sensing tip_noise", "m", strict=False)
        )

    @property
    def delay(self) -> float:
        """Mean delay of what the controller sees.

        In s: the latency plus half a frame interval (a frame is held until the next arrives);
        what :mod:`cilia.gains` designs for.
        """
        return self.latency + (0.5 / self.rate if self.rate is not None else 0.0)

    @classmethod
    def camera(
        cls,
        fps: float,
        *,
        latency_frames: float = 1.0,
        noise: float = 0.0,
        params: CiliumParams | None = None,
        seed: int = 0,
    ) -> Sensing:
        """A camera: its frame rate, its latency in frames and its noise as a fraction.

        ``Sensing.camera(100, noise=0.005)`` is 100 fps, one frame late, 0.5% noise. The tip's
        noise is the lateral displacement that the tip segment's curvature noise makes at its
        end, ``σ_q2 L2²/2``.

        Parameters
        ----------
        fps : float [1/s]
            Frames per second, > 0.
        latency_frames : float [frames]
            How many frame intervals late each frame arrives, >= 0 (default 1): the latency
            is ``latency_frames / fps``.
        noise : float [-]
            Curvature noise as a fraction of each segment's quasi-static range
            ``a_i P_max,i / k_i`` of ``params``, >= 0 (default 0).
        params : CiliumParams, optional
            The cilium whose range scales the noise (default: the shipped cilium).
        seed : int
            Seed of the noise. Default 0.

        Returns
        -------
        Sensing
            ``rate = fps``, ``latency = latency_frames / fps``, the curvature noise in 1/m and
            the tip noise in m.
        """
        fps = _number(fps, "fps", "frames/s")
        latency_frames = _number(latency_frames, "latency_frames", "frames", strict=False)
        fraction = _number(noise, "noise", "fraction of the range", strict=False)
        p = params if params is not None else CiliumParams.default()
        scale = [p.area[i] * p.pressure_max[i] / p.stiffness[i] for i in range(2)]
        return cls(
            rate=fps,
            latency=latency_frames / fps,
            noise=(fraction * scale[0], fraction * scale[1]),
            tip_noise=0.5 * fraction * scale[1] * p.length[1] ** 2,
            seed=seed,
        )


class Estimator:
    """The model-based estimate of ``q`` and ``q'`` from delayed camera-rate measurements.

    Between measurements it follows the model's inertia-free dynamics
    ``q' = D(q)⁻¹(A P − K q − G(q)) + b`` (at Re ≪ 1 inertia relaxes within ~25 µs) with a rate
    disturbance ``b`` that absorbs model error; a measurement taken at ``t_m`` corrects the
    estimate at ``t_m`` (``q̂ += α e``, ``b += β e / Δt``) and it is predicted again to the
    present over the recorded commands. Runs in the Rust core (allocation-free, bounded work);
    details and the gain design in ``rust/estimator.rs``.

    Parameters
    ----------
    model : CiliumParams
        The controller's model.
    position_gain : float or (float, float) [-]
        ``α`` in (0, 1], one for both segments or one per segment; 1 trusts every
        measurement fully (default 0.5).
    bias_gain : float or (float, float) [-]
        ``β`` >= 0 per measurement (default 1/16: with ``α = 0.5`` a critically damped error
        that settles in about ten measurements); 0 disables the disturbance state.
    valve_time_constant : float [s]
        The valves' first-order lag between command and pressure, >= 0 (default 0).
    max_step : float [s]
        Largest prediction step, > 0 (default 1e-3).

    Raises
    ------
    ValueError
        A setting out of its range (the message names it).

    Notes
    -----
    Use: :meth:`start` once at the first measurement, then at every control update
    :meth:`update` (with the measurements that arrived) and :meth:`command` (with the
    pressure sent to the valves).
    """

    def __init__(
        self,
        model: CiliumParams,
        *,
        position_gain: float | tuple[float, float] = 0.5,
        bias_gain: float | tuple[float, float] = 1.0 / 16.0,
        valve_time_constant: float = 0.0,
        max_step: float = 1e-3,
    ) -> None:
        if not isinstance(model, CiliumParams):
            raise ValueError("model must be a cilia.CiliumParams")
        self.model = model
        self._inner = _cilia.Estimator(
            model.to_dict(),
            position_gain=position_gain,
            bias_gain=bias_gain,
            max_step=_number(max_step, "max_step", "s"),
            valve_time_constant=_number(
                valve_time_constant, "valve_time_constant", "s", strict=False
            ),
        )

    @property
    def settings(self) -> dict[str, Any]:
        """The gains, prediction step, valve lag and history length.

        A dict with ``position_gain`` and ``bias_gain`` (per segment, dimensionless),
        ``max_step`` (s), ``valve_time_constant`` (s) and ``history`` (the number of past
        updates kept for delayed measurements).
        """
        return self._inner.settings

    def start(self, t: float, q: ArrayLike, pressure: ArrayLike | None = None) -> None:
        """Starts the estimate at a measured ``q`` at time ``t``.

        Also clears :attr:`last`.

        Parameters
        ----------
        t : float [s]
            Time of the measurement.
        q : array_like, shape (2,) [1/m]
            The measured curvatures.
        pressure : array_like, shape (2,), optional [Pa]
            The valves' pressure at ``t`` (default zero).

        Raises
        ------
        ValueError
            Non-finite or malformed inputs.
        """
        self._inner.start(float(t), np.asarray(q, dtype=np.float64), pressure)

    def update(
        self, t: float, measured_at: float | None = None, q: ArrayLike | None = None
    ) -> tuple[Array, Array]:
        """Advances to ``t`` and fuses ``q`` measured at ``measured_at``, if given.

        Parameters
        ----------
        t : float [s]
            The present: the time of the estimate, not before the previous update's.
        measured_at : float or None, optional [s]
            When the measurement was taken (its exposure), at most ``t`` and within the
            recorded history. Give both ``measured_at`` and ``q``, or neither (prediction
            only).
        q : array_like, shape (2,), optional [1/m]
            The measured curvatures.

        Returns
        -------
        q_hat : ndarray, shape (2,) [1/m]
            The estimate ``q̂`` at ``t``.
        qd_hat : ndarray, shape (2,) [1/(m s)]
            The estimate ``q̂'`` at ``t``.

        Raises
        ------
        ValueError
            Before :meth:`start`, only one of ``measured_at`` and ``q``, a time that went
            backwards, a measurement from the future or older than the history, non-finite
            input, or a prediction that became non-finite; the estimate is then unchanged.
        """
        y = None if q is None else np.asarray(q, dtype=np.float64)
        q1, q2, r1, r2 = self._inner.update(float(t), measured_at, y)
        return np.array([q1, q2]), np.array([r1, r2])

    def command(self, pressure: ArrayLike) -> None:
        """Records the pressure commanded from now on.

        Parameters
        ----------
        pressure : array_like, shape (2,) [Pa]
            The command sent to the valves (the estimator applies its valve lag).

        Raises
        ------
        ValueError
            Before :meth:`start`, or a malformed pressure.
        """
        self._inner.command(np.asarray(pressure, dtype=np.float64))

    @property
    def last(self) -> dict[str, Any] | None:
        """The last update's ``q``, ``qd``, ``bias``, ``pressure`` and ``innovation``.

        ``q`` (1/m), ``qd`` (1/(m s)), the rate disturbance ``bias`` (1/(m s)), the modelled
        pressure acting on the cilium ``pressure`` (Pa) and ``innovation`` (``y − q̂(t_m)`` of
        the measurement fused at this update, 1/m, or ``None`` without one); ``None`` before
        the first update.
        """
        return self._inner.last

    def __repr__(self) -> str:
        return repr(self._inner)


def _valve(start: Array, command: Array, h: float, tau: float) -> tuple[Array, Array]:
    """The valves' mean pressure over a held period and their pressure at its end."""
    if tau <= 0.0:
        return command, command
    decay = math.exp(-h / tau)
    mean = command + (start - command) * (tau / h) * (1.0 - decay)
    return mean, command + (start - command) * decay


class _Record:
    """Preallocated arrays of a run, filled row by row."""

    PAIRS = (
        "q",
        "qd",
        "pressure",
        "command",
        "unsaturated",
        "tip",
        "q_ref",
        "qd_ref",
        "qdd_ref",
        "tip_ref",
        "q_measured",
        "q_estimate",
        "stiffness_scale",
        "damping_scale",
    )

    def __init__(self, rows: int) -> None:
        self.rows = 0
        self.time = np.full(rows, np.nan)
        self.condition = np.full(rows, np.nan)
        self.saturated = np.zeros((rows, 2), dtype=bool)
        self.arrays = {name: np.full((rows, 2), np.nan) for name in self.PAIRS}
        self.adaptive = False

    def add(self, t: float, values: dict[str, Any], last: dict[str, Any] | None) -> None:
        i = self.rows
        self.time[i] = t
        for name, v in values.items():
            if v is not None:
                self.arrays[name][i] = v
        if last is None:
            self.arrays["unsaturated"][i] = values["command"]
        else:
            self.arrays["unsaturated"][i] = last["unsaturated"]
            self.saturated[i] = last["saturated"]
            if "q_ref" in last:
                for key in ("q_ref", "qd_ref", "qdd_ref", "tip_ref"):
                    self.arrays[key][i] = last[key]
                self.condition[i] = last["condition"]
            if "stiffness_scale" in last:
                self.adaptive = True
                for key in ("stiffness_scale", "damping_scale"):
                    self.arrays[key][i] = last[key]
        self.rows += 1

    def result(self, period: float | None, desired_area: float | None):
        from cilia.simulation import Metrics, SimulationResult

        n = self.rows
        closed = desired_area is not None
        a = {k: v[:n].copy() for k, v in self.arrays.items()}
        metrics = None
        if period is not None and n >= 2:
            d = _cilia.metrics(
                np.ascontiguousarray(self.time[:n]),
                np.ascontiguousarray(a["tip"]),
                np.ascontiguousarray(a["pressure"]),
                np.ascontiguousarray(self.saturated[:n]),
                float(period),
                tip_ref=None if desired_area is None else np.ascontiguousarray(a["tip_ref"]),
                desired_area=desired_area,
            )
            metrics = Metrics.from_dict(d)
        return SimulationResult(
            time=self.time[:n].copy(),
            q=a["q"],
            qd=a["qd"],
            pressure=a["pressure"],
            command=a["command"],
            unsaturated=a["unsaturated"],
            saturated=self.saturated[:n].copy(),
            tip=a["tip"],
            q_ref=None if closed is False else a["q_ref"],
            qd_ref=None if closed is False else a["qd_ref"],
            qdd_ref=None if closed is False else a["qdd_ref"],
            tip_ref=None if closed is False else a["tip_ref"],
            condition=None if closed is False else self.condition[:n].copy(),
            metrics=metrics,
            period=float(period or 0.0),
            q_measured=a["q_measured"],
            q_estimate=a["q_estimate"],
            stiffness_scale=a["stiffness_scale"] if self.adaptive else None,
            damping_scale=a["damping_scale"] if self.adaptive else None,
        )


def _failure(message: str, kind: str, record: _Record, period: float, area: float):
    err = SimulationError(message)
    err.kind = kind  # type: ignore[attr-defined]
    err.recommended_dt = None  # type: ignore[attr-defined]
    err.partial = record.result(period, area)  # type: ignore[attr-defined]
    return err


def simulate_external(
    plant: Any,
    controller: Any,
    *,
    duration: float,
    control_period: float,
    sensing: Sensing | None = None,
    estimator: Estimator | bool | None = None,
    valve_time_constant: float = 0.0,
    record_period: float | None = None,
    period: float | None = None,
    model: CiliumParams | None = None,
    memory_budget: int | None = None,
    max_saturation: float = 1.0,
    progress: bool | Callable[[float], Any] = False,
):
    """Closes the loop on a plant behind the external-plant protocol (see the module notes).

    Parameters
    ----------
    plant : object
        ``reset()`` and ``step(pressure, dt)``, each returning a :class:`~cilia.plants.Measurement`
        (or a mapping with ``"q"``, a bare ``q``, or the older ``(q, qd)`` pair): a
        :class:`~cilia.plants.ModelPlant`, a :class:`~cilia.plants.RodCilium`, a rig driver.
    controller : Controller or Trapezoid
        A :class:`~cilia.Controller` runs every ``control_period`` on the estimate (restarted
        at the first one); a :class:`~cilia.Trapezoid` drives the plant open loop (sampled
        every ``control_period``), e.g. to record data for identification.
    duration, control_period : float [s]
        Run length and controller period, > 0, ``duration >= control_period``; at most 1e9
        periods.
    sensing : Sensing, optional
        Camera rate, latency and noise for a simulated plant; default: every step's
        measurement arrives at once, noise-free (a rig's own time stamps are honoured).
    estimator : Estimator or bool, optional
        Default (``None`` or ``True``): an :class:`Estimator` on the controller's model with
        its default gains and the loop's valve lag. ``False`` feeds the controller the latest
        measurement as ``q`` and its finite difference between frames as ``q'`` (the naive
        loop, for comparison). Ignored open loop (no estimator runs).
    valve_time_constant : float [s]
        First-order valve lag, >= 0; 0 (default) for ideal valves.
    record_period : float or None, optional [s]
        Recording period, a whole multiple of ``control_period`` (default: every update).
    period : float or None, optional [s]
        Cycle for the metrics, > 0 (default: the controller's loop period or the
        trapezoid's).
    model : CiliumParams, optional
        Kinematics for the tip when the plant does not report one (default: the controller's
        model; open loop: the shipped cilium).
    memory_budget : int, optional
        Bytes the record may take (see :func:`cilia.simulate`); a longer run is refused before
        it starts, with the record period that would fit.
    max_saturation : float [s]
        Closed loop: longest a valve may stay saturated without a break (> 0; ``inf`` for no
        limit) before the run stops with ``kind='saturated'`` (see :func:`cilia.simulate`;
        default 1 s).
    progress : bool or callable, optional
        Show a progress bar (or call ``progress(fraction)`` with the fraction done, 0 to 1).
        Default False.

    Returns
    -------
    SimulationResult
        With ``q_measured`` and ``q_estimate``; ``qd`` is the estimate.

    Raises
    ------
    ValueError
        Bad arguments (the message names the argument).
    SimulationError
        The plant's ``step`` raised (``kind='plant'``, the cause chained), returned a bad
        measurement (``kind='measurement'``), or the estimator or controller failed;
        ``.partial`` holds the record up to then. ``KeyboardInterrupt`` carries it too.
    """
    from cilia.simulation import Controller, Trapezoid, _budget, _progress_callback, _steps

    open_loop = isinstance(controller, Trapezoid)
    if not (open_loop or isinstance(controller, Controller)):
        raise ValueError("controller must be a cilia.Controller or a cilia.Trapezoid (open loop)")
    if model is not None and not isinstance(model, CiliumParams):
        raise ValueError("model must be a cilia.CiliumParams")
    h = _number(control_period, "control_period", "s")
    duration = _number(duration, "duration", "s")
    if duration < h:
        raise ValueError(f"duration must be >= control_period ({h} s), got {duration}")
    n_f = round(duration / h)
    if n_f > 1e9:
        raise ValueError(
            f"duration / control_period = {n_f:.3e} updates: at most 1e9 in one run; "
            "split the run or lengthen the control period"
        )
    n = int(n_f)
    record_every = _steps(record_period, h, "record_period")
    for method in ("reset", "step"):
        if not callable(getattr(plant, method, None)):
            raise ValueError(f"plant must have a {method}() method")
    rows = n // record_every + 2
    size = rows * (len(_Record.PAIRS) * 16 + 8 + 8 + 2)
    budget = _budget(memory_budget)
    if size > budget:
        raise ValueError(
            f"the record would need {size / 2**30:.2f} GiB, more than the memory budget of "
            f"{budget / 2**30:.2f} GiB: use record_period >= "
            f"{math.ceil(size / budget) * record_every * h:.4g} s (or raise memory_budget)"
        )
    if not open_loop and h > controller._inner.max_interval:
        raise ValueError(
            f"control_period must be <= {controller._inner.max_interval} s (the reference "
            f"integrates at most that between two updates), got {h} s"
        )
    tau = _number(valve_time_constant, "valve_time_constant", "s", strict=False)
    if isinstance(max_saturation, bool) or not (
        isinstance(max_saturation, (int, float)) and max_saturation > 0
    ):
        raise ValueError(
            f"max_saturation must be > 0 (s; inf for no limit), got {max_saturation!r}"
        )
    sensing = sensing if sensing is not None else Sensing()
    if not isinstance(sensing, Sensing):
        raise ValueError("sensing must be a cilia.Sensing")
    frame_every = 1
    if sensing.rate is not None:
        frame_every = round(1.0 / (sensing.rate * h))
        if frame_every < 1 or abs(frame_every * h * sensing.rate - 1.0) > 1e-6:
            raise ValueError(
                f"sensing rate {sensing.rate} /s must divide the control rate {1 / h:g} /s "
                "(its period must be a whole number of control periods)"
            )
    if open_loop:
        kinematics = model or CiliumParams.default()
        estimator = False
        own_period, desired_area = controller.period, None
    else:
        kinematics = model or controller.params
        if estimator is None or estimator is True:
            estimator = Estimator(controller.params, valve_time_constant=tau)
        elif estimator is not False and not isinstance(estimator, Estimator):
            raise ValueError("estimator must be a cilia.Estimator, None or False")
        own_period, desired_area = controller.path.period, controller.path.area
    model_tip = _cilia.Model(kinematics.to_dict())
    metric_period = own_period if period is None else _number(period, "period", "s")
    rng = np.random.default_rng(sensing.seed)
    noise = np.asarray(sensing.noise, dtype=np.float64)
    record = _Record(rows)
    pending: deque[tuple[float, float, Array, Array | None]] = deque()

    def tip_of(m: Measurement) -> Array:
        return m.tip if m.tip is not None else model_tip.tip(m.q.reshape(1, 2))[0]

    def capture(m: Measurement, t_end: float, latency: float) -> None:
        exposure = m.time if m.time is not None else t_end
        y = m.q + noise * rng.standard_normal(2) if noise.any() else m.q
        tip = m.tip
        if tip is not None and sensing.tip_noise > 0:
            tip = tip + sensing.tip_noise * rng.standard_normal(2)
        pending.append((exposure + latency, exposure, y, tip))

    m = as_measurement(plant.reset(), "plant.reset()")
    # The cilium rests before the run, so its pose at t = 0 is known without waiting a
    # latency; every later frame arrives `sensing.latency` after its exposure.
    capture(m, 0.0, 0.0)
    valve = np.zeros(2)
    callback, bar = _progress_callback(progress, "closed loop")
    report_every = max(1, n // 200)
    last_stamp = -math.inf
    held_q: Array | None = None
    held_qd = np.zeros(2)
    prev_frame: tuple[float, Array] | None = None
    started = False
    saturated_since: list[float | None] = [None, None]
    t = 0.0
    try:
        for k in range(n + 1):
            t = k * h
            ready = [p for p in pending if p[0] <= t + 1e-9 * h]
            for p in ready:
                pending.remove(p)
            ready.sort(key=lambda p: p[1])
            fused = None
            try:
                for _, stamp, y, seen_tip in ready:
                    if stamp <= last_stamp:
                        continue  # a rig's repeated frame: nothing new
                    last_stamp = stamp
                    tm = min(stamp, t)  # a plant's clock may round a hair past the loop's
                    fused = y
                    if estimator is False:
                        if prev_frame is not None and tm > prev_frame[0]:
                            held_qd = (y - prev_frame[1]) / (tm - prev_frame[0])
                        prev_frame = (tm, y)
                        held_q = y
                    elif not started:
                        estimator.start(tm, y)
                        started = True
                        q_hat, qd_hat = estimator.update(t)
                    else:
                        q_hat, qd_hat = estimator.update(t, tm, y)
                    if seen_tip is not None and not open_loop:
                        controller._inner.learn_tip(tm, seen_tip)
                if estimator is False:
                    q_hat, qd_hat = held_q, held_qd
                elif fused is None:
                    q_hat, qd_hat = estimator.update(t)
            except ValueError as e:
                raise _failure(
                    f"estimator at t = {t:.6f} s: {e}",
                    "estimator",
                    record,
                    metric_period,
                    desired_area,
                ) from e
            try:
                if open_loop:
                    command = controller(t)
                else:
                    if k == 0:
                        controller.reset(0.0, q_hat)
                    command = controller.step(t, q_hat, qd_hat)
            except ValueError as e:
                raise _failure(str(e), "controller", record, metric_period, desired_area) from e
            if estimator is not False:
                estimator.command(command)
            if not open_loop:
                last = controller.last
                for i in range(2):
                    if not last["saturated"][i]:
                        saturated_since[i] = None
                    elif saturated_since[i] is None:
                        saturated_since[i] = t
                    elif t - saturated_since[i] > max_saturation:
                        raise _failure(
                            f"valve {i + 1} stayed saturated from t = {saturated_since[i]:.3f} s "
                            f"to {t:.3f} s (asking for {last['unsaturated'][i] / 1e3:.1f} kPa at "
                            "the end): the reference needs pressures the valves cannot give; "
                            "design the loop inside the cilium's reach (TipLoop.design with the "
                            "cilium, cilia.reach)",
                            "saturated",
                            record,
                            metric_period,
                            desired_area,
                        )
            if k % record_every == 0 or k == n:
                record.add(
                    t,
                    {
                        "q": m.q,
                        "qd": qd_hat,
                        "pressure": valve,
                        "command": command,
                        "tip": tip_of(m),
                        "q_measured": fused,
                        "q_estimate": None if estimator is False else q_hat,
                    },
                    None if open_loop else controller.last,
                )
            if callback is not None and k % report_every == 0:
                callback(k / n)
            if k == n:
                break
            applied, valve = _valve(valve, command, h, tau)
            try:
                raw = plant.step(applied.copy(), h)
            except Exception as e:
                raise _failure(
                    f"plant.step() raised at t = {t:.6f} s: {type(e).__name__}: {e}",
                    "plant",
                    record,
                    metric_period,
                    desired_area,
                ) from e
            try:
                m = as_measurement(raw, f"plant.step() at t = {t + h:.6f} s")
            except ValueError as e:
                raise _failure(str(e), "measurement", record, metric_period, desired_area) from None
            if (k + 1) % frame_every == 0:
                capture(m, t + h, sensing.latency)
    except KeyboardInterrupt as e:
        e.partial = record.result(metric_period, desired_area)  # type: ignore[attr-defined]
        raise
    finally:
        if bar is not None:
            bar.stop()
    return record.result(metric_period, desired_area)
