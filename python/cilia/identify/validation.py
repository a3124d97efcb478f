"""Validation: the identified model simulated with the measured pressures (paper Fig. 3).

The simulation plan starts at the first row's state (curvatures and rates of the smooth fit)
and runs the built-in RK4 over the measurement, on a step chosen from the model's eigenvalues
over the measured states (DESIGN.md §4) and recorded every 1 ms, then interpolated (cubic
Hermite, with the simulated rates) to the measured frames. A trapezoid is replayed exactly;
any other input is resampled every 1 ms (held, sampled mid-interval: second-order accurate on
the ramps). The same plan serves the output-error refinement.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass
from types import SimpleNamespace
from typing import Any

import numpy as np
from scipy.interpolate import CubicHermiteSpline

from cilia.identify.data import Array, IdentificationData
from cilia.model import Cilium
from cilia.params import CiliumParams
from cilia.simulation import SimulationError, Trapezoid, simulate, simulate_batch


@dataclass(frozen=True)
class Validation:
    """The identified model simulated with the measured pressures, against the measurement.

    Made by :func:`validate` (and :func:`~cilia.identify.identify`); the fields are the
    constructor's arguments.

    Parameters
    ----------
    time : ndarray, shape (M,) [s]
        Times of the compared samples.
    measured, simulated : ndarray, shape (M, 2) [1/m]
        Curvatures.
    rms : ndarray, shape (2,) [1/m]
        RMS difference per segment.
    relative_rms : ndarray, shape (2,) [-]
        ``rms`` over the measured range (max - min) of each segment.
    r2 : ndarray, shape (2,) [-]
        ``1 - SS_res / SS_tot`` per segment.
    x0 : ndarray, shape (4,) [1/m, 1/m, 1/(m s), 1/(m s)]
        Initial state ``(q1, q2, q1', q2')`` of the simulation (from the smooth fit).
    dt : float [s]
        Plant step used.
    integrator : str, optional
        ``'rk4'`` (the reference, default) or ``'ros2'`` (:func:`validate` with
        ``integrator='ros2'``).
    """

    time: Array
    measured: Array
    simulated: Array
    rms: Array
    relative_rms: Array
    r2: Array
    x0: Array
    dt: float
    integrator: str = "rk4"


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


def _run(params: CiliumParams, plan: _Plan, integrator: str = "rk4") -> Array:
    kwargs: dict[str, Any] = {"integrator": integrator}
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


def _validation(simulated: Array, plan: _Plan, integrator: str = "rk4") -> Validation:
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
        integrator=integrator,
    )


def validate(
    params: CiliumParams, data: IdentificationData, *, integrator: str = "rk4"
) -> Validation:
    """Simulates ``params`` with the measured pressures and compares with the measurement.

    The comparison is that of the paper's Fig. 3, bottom: simulated against measured
    curvatures. The simulation starts at the first row's state (curvatures and rates of the
    smooth fit) and runs the built-in RK4 over the measurement; the wave is used exactly when it
    is a trapezoid, otherwise the pressures are resampled every 1 ms (held, sampled
    mid-interval).

    Parameters
    ----------
    params : CiliumParams
        The model to simulate (e.g. ``report.params``).
    data : IdentificationData
        The measurement.
    integrator : {'rk4', 'ros2'}, optional
        ``'rk4'`` (default): RK4 on the stable step, the reference. ``'ros2'``: the stiff step
        at the 1-ms record period itself (the input held over each millisecond); on the
        default cilium's noise-free identification its curvatures are within 0.2% of the
        range of RK4's and its error 0.036–0.038% of the range against RK4's 0.015–0.018%
        (tests/python/test_identify.py): fine to compare models, not to certify a 0.02% fit.

    Returns
    -------
    Validation
        The measured and simulated curvatures at the measured frames, their RMS difference,
        relative error and R² per segment, the initial state and the step used.

    Raises
    ------
    SimulationError
        If the model cannot be simulated stably.
    ValueError
        If ``params`` is not a :class:`~cilia.CiliumParams`, ``integrator`` is unknown, or the
        measurement spans no time.
    """
    if not isinstance(params, CiliumParams):
        raise ValueError("params must be a cilia.CiliumParams")
    if integrator not in ("rk4", "ros2"):
        raise ValueError(f"integrator must be 'rk4' or 'ros2', got {integrator!r}")
    plan = _plan(params, data)
    if integrator == "ros2":
        plan = dataclasses.replace(plan, dt=_RECORD_STEP, every=1)
    return _validation(_run(params, plan, integrator), plan, integrator)
