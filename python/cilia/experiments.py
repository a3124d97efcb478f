"""The paper's experiments as functions (Sec. III, Figs. 4–6) and the robustness study its
motivation calls for: every function runs its simulations in Rust (batches in parallel) and
returns plain result objects that the report turns into figures and tables.

Controllers compared (DESIGN.md §6):

* ``open loop`` (``OPEN_LOOP``) — the paper's trapezoid (both segments, same wave),
  period = 1/frequency;
* ``paper (continuous)`` (``PAPER_CONTINUOUS``) — eq. (5) corrected, evaluated at every RK4
  stage: the paper's setting;
* ``paper (1 kHz)`` (``PAPER_SAMPLED``) — the same law sampled at 1 kHz with the pressure
  held, as hardware runs it;
* ``robust (1 kHz)`` (``ROBUST``) — the model's inverse dynamics along the reference plus PI
  in pressure units, sampled at 1 kHz.

Each is a :class:`Scheme`; ``SCHEMES`` is the tuple of all four, in this order. Two constants
set the steps: ``DT = 5e-5`` s, the largest plant step (below the default cilium's RK4 limit
of 6.8e-5 s), and ``CONTROL_PERIOD = 1e-3`` s, the sampled controller's period (a 1 kHz valve
controller).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from cilia.params import CiliumParams
from cilia.simulation import (
    Controller,
    Metrics,
    SimulationError,
    SimulationResult,
    TipLoop,
    Trapezoid,
    simulate,
    simulate_batch,
)

DT = 5e-5
"""Largest plant step (s): below the default cilium's RK4 limit of 6.8e-5 s."""

CONTROL_PERIOD = 1e-3
"""Sampled controller period (s): a 1 kHz valve controller."""


def plant_step(plants: Sequence[CiliumParams]) -> float:
    """A plant step that RK4 can take on every plant.

    Parameters
    ----------
    plants : sequence of CiliumParams
        The cilia the step must suit (plants and controller models alike).

    Returns
    -------
    float [s]
        The largest ``CONTROL_PERIOD / n`` (``n`` a whole number) at or below ``DT`` and
        each plant's recommended step at the straight pose and at the design loop's start
        (:func:`design_start`): an identified model's damping can be much stiffer than the
        default cilium's.
    """
    from cilia.model import Cilium

    limit = DT
    for p in plants:
        c = Cilium(p)
        start = design_start(p)
        for q in ((0.0, 0.0), start[:2]):
            limit = min(limit, float(c.stable_step(q)["recommended"]))
    n = math.ceil(CONTROL_PERIOD / limit - 1e-9)
    return CONTROL_PERIOD / n


@dataclass(frozen=True)
class Scheme:
    """A way of driving the cilium: which law, sampled or continuous, or open loop.

    Parameters
    ----------
    name : str
        The scheme's name in tables and figures (e.g. ``"robust (1 kHz)"``).
    law : str or None
        The controller's law (``"paper"`` or ``"robust"``, see :class:`cilia.Controller`);
        ``None`` for the open-loop trapezoid.
    timing : str, optional
        ``"sampled"`` (at ``CONTROL_PERIOD``, the pressure held) or ``"continuous"``
        (evaluated at every RK4 stage). Default ``"sampled"``.
    """

    name: str
    law: str | None  # None: open-loop trapezoid
    timing: str = "sampled"

    @property
    def control_period(self) -> float | None:
        """The controller's sampling period.

        ``CONTROL_PERIOD`` (s) for a sampled closed loop; ``None`` for continuous timing
        or the open loop.
        """
        return CONTROL_PERIOD if self.law is not None and self.timing == "sampled" else None


OPEN_LOOP = Scheme("open loop", None)
"""Open loop: the paper's trapezoid, both segments driven by the same wave."""
PAPER_CONTINUOUS = Scheme("paper (continuous)", "paper", "continuous")
"""Eq. (5) corrected, evaluated at every RK4 stage: the paper's setting."""
PAPER_SAMPLED = Scheme("paper (1 kHz)", "paper", "sampled")
"""Eq. (5) corrected, sampled at 1 kHz with the pressure held, as hardware runs it."""
ROBUST = Scheme("robust (1 kHz)", "robust", "sampled")
"""The robust law (inverse dynamics along the reference plus PI in pressure units) at 1 kHz."""
SCHEMES = (OPEN_LOOP, PAPER_CONTINUOUS, PAPER_SAMPLED, ROBUST)
"""The four schemes the experiments compare, in the order of the module notes."""


def design_start(params: CiliumParams) -> list[float]:
    """State at rest at the design loop's phase 0 (θ1 = 1.35, θ2 = 0.8 rad).

    Parameters
    ----------
    params : CiliumParams
        The cilium whose segment lengths turn the angles into curvatures.

    Returns
    -------
    list of float [1/m, 1/m, 1/(m s), 1/(m s)]
        ``[1.35 / L1, 0.8 / L2, 0, 0]``: the state ``(q1, q2, qd1, qd2)``.
    """
    return [1.35 / params.length[0], 0.8 / params.length[1], 0.0, 0.0]


def loop_size(path: TipLoop) -> float:
    """Diameter of a disc with the loop's area: the scale of tracking errors.

    Parameters
    ----------
    path : TipLoop
        The desired tip loop.

    Returns
    -------
    float [m]
        ``2 √(|area| / π)``.
    """
    return 2.0 * math.sqrt(abs(path.area) / math.pi)


@dataclass(frozen=True)
class Case:
    """One simulated case with its metrics.

    Parameters
    ----------
    scheme : str
        The :attr:`Scheme.name` that drove the run.
    frequency : float [Hz]
        The loop's (or the trapezoid's) frequency, cycles per second.
    area_ratio : float [-]
        The desired loop's area over the design loop's.
    desired_area : float [m^2]
        Signed area of the desired tip loop, positive counter-clockwise.
    metrics : Metrics or None
        Metrics over the last cycle; ``None`` if the run stopped.
    result : SimulationResult or None
        The record, kept for figures (left out of ``repr`` and comparisons); when the run
        stopped, its partial record (or ``None``).
    error : str or None, optional
        Why the run stopped; ``None`` (the default) if it completed.
    """

    scheme: str
    frequency: float
    area_ratio: float
    desired_area: float
    metrics: Metrics | None
    result: SimulationResult | None = field(repr=False, compare=False)
    error: str | None = None

    def row(self) -> dict[str, Any]:
        """A flat table row (JSON-ready).

        Returns
        -------
        dict
            ``scheme``, ``frequency`` (Hz), ``area_scale`` (the area ratio),
            ``desired_area_mm2`` (mm²) and ``error``; with metrics also ``swept_area_mm2``
            (mm²), ``area_fraction`` (swept over desired area), ``tracking_rms_um`` and
            ``tracking_max_um`` (µm, or ``None``), ``convergence_time_s`` (s),
            ``mean_pressure_kpa``, ``rms_pressure_kpa`` and ``peak_pressure_kpa`` (kPa, per
            valve) and ``saturation`` (fraction of samples, per valve).
        """
        m = self.metrics
        out: dict[str, Any] = {
            "scheme": self.scheme,
            "frequency": self.frequency,
            "area_scale": self.area_ratio,
            "desired_area_mm2": self.desired_area * 1e6,
            "error": self.error,
        }
        if m is not None:
            out.update(
                swept_area_mm2=m.swept_area * 1e6,
                area_fraction=m.swept_area / self.desired_area,
                tracking_rms_um=None if m.tracking_rms is None else m.tracking_rms * 1e6,
                tracking_max_um=None if m.tracking_max is None else m.tracking_max * 1e6,
                convergence_time_s=m.convergence_time,
                mean_pressure_kpa=[p / 1e3 for p in m.mean_pressure],
                rms_pressure_kpa=[p / 1e3 for p in m.rms_pressure],
                peak_pressure_kpa=[p / 1e3 for p in m.peak_pressure],
                saturation=list(m.saturation_fraction),
            )
        return out


def run_case(
    plant: CiliumParams,
    model: CiliumParams,
    scheme: Scheme,
    frequency: float,
    area_ratio: float = 1.0,
    cycles: float = 4.0,
    valve_time_constant: float = 0.0,
    record_period: float = 2e-3,
    open_loop_wave: Trapezoid | None = None,
    start: tuple[float, float] | None = None,
) -> Case:
    """Simulates one scheme on ``plant`` (the controller uses ``model``).

    The desired loop is the design loop for ``model``'s segment lengths at ``frequency``,
    scaled to ``area_ratio``; metrics are over the last cycle. Closed loops start at rest on
    the loop's phase 0 (:func:`design_start`), or at rest at curvatures ``start``. The plant
    step is :func:`plant_step` of both cilia.

    Parameters
    ----------
    plant : CiliumParams
        The simulated cilium.
    model : CiliumParams
        The controller's model.
    scheme : Scheme
        How the cilium is driven.
    frequency : float [Hz]
        Cycles per second of the loop (and of the open-loop trapezoid).
    area_ratio : float, optional [-]
        The desired loop's area over the design loop's. Default 1.
    cycles : float, optional [-]
        Number of cycles simulated. Default 4.
    valve_time_constant : float, optional [s]
        First-order valve lag. Default 0: ideal valves.
    record_period : float, optional [s]
        Recording period. Default 2e-3.
    open_loop_wave : Trapezoid or None, optional
        The open-loop drive. Default: the paper's trapezoid with period ``1 / frequency``.
    start : tuple of float or None, optional [1/m]
        Closed loop: initial curvatures ``(q1, q2)``, at rest. Default: the loop's phase 0.

    Returns
    -------
    Case
        The case; a run that stopped (:class:`cilia.SimulationError`) is returned with
        ``metrics=None``, its partial record and the error's message, not raised.

    Notes
    -----
    The study runs the paper's fixed loop even where it leaves the reach, and reports the
    saturation instead of stopping (DESIGN.md §10): the controller is built with
    ``check_reach=False`` and the run with no saturation limit.
    """
    path = TipLoop.design(model.length, frequency).with_area_ratio(area_ratio)
    duration = cycles / frequency
    dt = plant_step([plant, model])
    kwargs: dict[str, Any] = dict(
        duration=duration,
        dt=dt,
        record_period=record_period,
        valve_time_constant=valve_time_constant,
        period=1.0 / frequency,
    )
    if scheme.law is None:
        wave = open_loop_wave or Trapezoid(period=1.0 / frequency)
        kwargs.update(pressure=wave, x0=None)
    else:
        # The study runs the paper's fixed loop even where it leaves the reach, and reports the
        # saturation instead of stopping (DESIGN.md §10; users get the refusal by default).
        ctl = Controller(model, path, scheme.law, check_reach=False)
        kwargs.update(
            controller=ctl,
            timing=scheme.timing,
            control_period=scheme.control_period,
            x0=design_start(model) if start is None else [start[0], start[1], 0.0, 0.0],
        )
    try:
        res = simulate(plant, max_saturation=math.inf, **kwargs)
    except SimulationError as e:
        partial = getattr(e, "partial", None)
        return Case(scheme.name, frequency, area_ratio, path.area, None, partial, str(e))
    return Case(scheme.name, frequency, area_ratio, path.area, res.metrics, res)


def frequency_sweep(
    plant: CiliumParams,
    model: CiliumParams,
    frequencies: Sequence[float] = (0.1, 0.25, 0.5, 0.75, 1.0),
    area_ratios: Sequence[float] = (1.0, 1.1),
    schemes: Sequence[Scheme] = SCHEMES,
    cycles: float = 4.0,
) -> list[Case]:
    """Every scheme at every frequency and loop size (Figs. 5b and 6).

    Parameters
    ----------
    plant : CiliumParams
        The simulated cilium.
    model : CiliumParams
        The controller's model.
    frequencies : sequence of float, optional [Hz]
        Loop frequencies. Default ``(0.1, 0.25, 0.5, 0.75, 1.0)``.
    area_ratios : sequence of float, optional [-]
        Desired loop areas over the design loop's, for closed loops (the open loop runs once,
        at 1). Default ``(1.0, 1.1)``.
    schemes : sequence of Scheme, optional
        Default ``SCHEMES``.
    cycles : float, optional [-]
        Number of cycles per run. Default 4.

    Returns
    -------
    list of Case
        One per run (see :func:`run_case`), by scheme, then area ratio, then frequency.
    """
    cases = []
    for scheme in schemes:
        for ratio in area_ratios if scheme.law is not None else (1.0,):
            for f in frequencies:
                cases.append(run_case(plant, model, scheme, f, ratio, cycles=cycles))
    return cases


@dataclass(frozen=True)
class RobustnessStudy:
    """Monte Carlo over plant-model mismatch.

    The dictionaries are keyed by :attr:`Scheme.name`, then by spread.

    Parameters
    ----------
    spreads : tuple of float [-]
        Relative parameter spreads (see :func:`perturbed_plants`).
    samples : int
        Plants per spread.
    frequency : float [Hz]
        Loop frequency.
    ratios : dict of str to dict of float to ndarray [-]
        ``ratios[scheme][spread]``: per-sample swept area over the desired loop's (NaN where
        a run failed).
    errors : dict of str to dict of float to ndarray [-]
        ``errors[scheme][spread]``: per-sample RMS tip error relative to the loop size
        (:func:`loop_size`; NaN where a run failed).
    failures : dict of str to dict of float to int [-]
        Failed runs (divergence) per scheme and spread.
    saturation : dict of str to dict of float to ndarray [-]
        Per-sample fraction of the run with a valve saturated (the larger of the two; NaN
        where a run failed).
    conditions : list of dict
        The extra single-condition cases (full drag plant, valve lag): each a
        :meth:`Case.row` with a ``"condition"`` entry naming it.
    """

    spreads: tuple[float, ...]
    samples: int
    frequency: float
    ratios: dict[str, dict[float, np.ndarray]]
    errors: dict[str, dict[float, np.ndarray]]
    failures: dict[str, dict[float, int]]
    saturation: dict[str, dict[float, np.ndarray]]
    conditions: list[dict[str, Any]]

    def summary_rows(self) -> list[dict[str, Any]]:
        """One row per scheme and spread: median and 10th/90th percentiles.

        Returns
        -------
        list of dict
            ``scheme``, ``spread``, ``samples``, ``failed``, ``area_fraction_median``,
            ``area_fraction_p10``, ``area_fraction_p90``, ``rms_error_rel_median``,
            ``rms_error_rel_p90`` and ``saturated_median``, all fractions, over the runs that
            did not fail (``None`` if every run failed).
        """
        rows = []
        for scheme, by_spread in self.ratios.items():
            for s, r in by_spread.items():
                e = self.errors[scheme][s]

                def q(a: np.ndarray, p: float) -> float | None:
                    finite = a[np.isfinite(a)]
                    return float(np.percentile(finite, p)) if finite.size else None

                rows.append(
                    {
                        "scheme": scheme,
                        "spread": s,
                        "samples": int(r.size),
                        "failed": self.failures[scheme][s],
                        "area_fraction_median": q(r, 50),
                        "area_fraction_p10": q(r, 10),
                        "area_fraction_p90": q(r, 90),
                        "rms_error_rel_median": q(e, 50),
                        "rms_error_rel_p90": q(e, 90),
                        "saturated_median": q(self.saturation[scheme][s], 50),
                    }
                )
        return rows


PERTURBED = ("stiffness", "area", "damping", "length")


def perturbed_plants(
    nominal: CiliumParams, spread: float, samples: int, seed: int = 0
) -> list[CiliumParams]:
    """Plants whose ``k``, ``a``, ``d`` (per segment) and lengths differ from ``nominal``.

    Each factor is independent and uniform in ``[1 − spread, 1 + spread]`` (lengths by a
    third of that: they are measured, not identified); a segment's damping coefficients share
    one factor.

    Parameters
    ----------
    nominal : CiliumParams
        The cilium the plants vary around.
    spread : float [-]
        Largest relative deviation, e.g. 0.2 for ±20%.
    samples : int
        Number of plants.
    seed : int, optional
        Seed of the random generator (``numpy.random.default_rng``). Default 0.

    Returns
    -------
    list of CiliumParams
        ``samples`` perturbed plants.
    """
    rng = np.random.default_rng(seed)
    plants = []
    for _ in range(samples):
        f = {name: tuple(1.0 + rng.uniform(-spread, spread, 2)) for name in PERTURBED}
        f["length"] = tuple(1.0 + (np.asarray(f["length"]) - 1.0) / 3.0)
        plants.append(nominal.scaled(**f))
    return plants


def robustness_study(
    nominal: CiliumParams,
    spreads: Sequence[float] = (0.1, 0.2, 0.3),
    samples: int = 64,
    frequency: float = 0.5,
    schemes: Sequence[Scheme] = SCHEMES,
    cycles: float = 3.0,
    valve_time_constants: Sequence[float] = (0.01, 0.03),
    seed: int = 1,
) -> RobustnessStudy:
    """Runs the Monte Carlo over plant-model mismatch (:class:`RobustnessStudy`).

    The controller's model is ``nominal``; the plants are perturbed around it
    (:func:`perturbed_plants`) and run in batches, on the design loop for ``nominal``'s
    segment lengths. Also runs the full-drag plant (diagonal model) and valve lags on the
    nominal plant, per scheme.

    Parameters
    ----------
    nominal : CiliumParams
        The controller's model and the centre of the plants' spread.
    spreads : sequence of float, optional [-]
        Relative parameter spreads. Default ``(0.1, 0.2, 0.3)``.
    samples : int, optional
        Plants per spread. Default 64.
    frequency : float, optional [Hz]
        Loop frequency. Default 0.5.
    schemes : sequence of Scheme, optional
        Default ``SCHEMES``.
    cycles : float, optional [-]
        Number of cycles per run. Default 3.
    valve_time_constants : sequence of float, optional [s]
        Valve lags of the extra cases on the nominal plant. Default ``(0.01, 0.03)``.
    seed : int, optional
        Seed of the first spread's plants; spread ``k`` uses ``seed + k``. Default 1.

    Returns
    -------
    RobustnessStudy
        Per-sample metrics per scheme and spread, failure counts and the extra cases.
    """
    path = TipLoop.design(nominal.length, frequency)
    size = loop_size(path)
    ratios: dict[str, dict[float, np.ndarray]] = {}
    errors: dict[str, dict[float, np.ndarray]] = {}
    failures: dict[str, dict[float, int]] = {}
    saturation: dict[str, dict[float, np.ndarray]] = {}
    for scheme in schemes:
        ratios[scheme.name], errors[scheme.name] = {}, {}
        failures[scheme.name], saturation[scheme.name] = {}, {}
        for k, spread in enumerate(spreads):
            plants = perturbed_plants(nominal, spread, samples, seed + k)
            batch = _batch(plants, nominal, scheme, path, cycles)
            r = np.full(samples, np.nan)
            e = np.full(samples, np.nan)
            sat = np.full(samples, np.nan)
            for i, m in enumerate(batch["metrics"]):
                if batch["errors"][i] is None and m is not None:
                    r[i] = m.swept_area / path.area
                    e[i] = (m.tracking_rms if m.tracking_rms is not None else np.nan) / size
                    sat[i] = max(m.saturation_fraction)
            ratios[scheme.name][spread] = r
            errors[scheme.name][spread] = e
            saturation[scheme.name][spread] = sat
            failures[scheme.name][spread] = int(sum(x is not None for x in batch["errors"]))
    conditions = []
    full_drag = nominal.replace(damping_model="full_drag", name="full drag plant")
    for scheme in schemes:
        c = run_case(full_drag, nominal, scheme, frequency, cycles=cycles)
        conditions.append({"condition": "full drag plant, diagonal model", **c.row()})
        for tau in valve_time_constants:
            c = run_case(
                nominal, nominal, scheme, frequency, cycles=cycles, valve_time_constant=tau
            )
            conditions.append({"condition": f"valve lag {tau * 1e3:.0f} ms", **c.row()})
    return RobustnessStudy(
        tuple(spreads), samples, frequency, ratios, errors, failures, saturation, conditions
    )


def _batch(
    plants: list[CiliumParams], model: CiliumParams, scheme: Scheme, path: TipLoop, cycles: float
) -> dict[str, Any]:
    duration = cycles / path.frequency
    dt = plant_step([*plants, model])
    common = dict(duration=duration, dt=dt, record_period=2e-3, period=path.period, on_error="nan")
    if scheme.law is None:
        return simulate_batch(plants, pressure=Trapezoid(period=path.period), **common)
    controllers = [Controller(model, path, scheme.law, check_reach=False) for _ in plants]
    return simulate_batch(
        plants,
        max_saturation=math.inf,
        controllers=controllers,
        timing=scheme.timing,
        control_period=scheme.control_period,
        x0=design_start(model),
        **common,
    )


__all__ = [
    "CONTROL_PERIOD",
    "DT",
    "OPEN_LOOP",
    "PAPER_CONTINUOUS",
    "PAPER_SAMPLED",
    "ROBUST",
    "SCHEMES",
    "Case",
    "RobustnessStudy",
    "Scheme",
    "design_start",
    "frequency_sweep",
    "loop_size",
    "perturbed_plants",
    "plant_step",
    "robustness_study",
    "run_case",
]
