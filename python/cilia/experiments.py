"""The paper's experiments as functions (Sec. III, Figs. 4–6) and the robustness study its
motivation calls for: every function runs its simulations in Rust (batches in parallel) and
returns plain result objects that the report turns into figures and tables.

Controllers compared (DESIGN.md §6):

* ``open loop`` — the paper's trapezoid (both segments, same wave), period = 1/frequency;
* ``paper (continuous)`` — eq. (5) corrected, evaluated at every RK4 stage: the paper's setting;
* ``paper (1 kHz)`` — the same law sampled at 1 kHz with the pressure held, as hardware runs it;
* ``robust (1 kHz)`` — the model's inverse dynamics along the reference plus PI in pressure
  units, sampled at 1 kHz.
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
    """A plant step that RK4 can take on every plant: the largest ``CONTROL_PERIOD / n`` at or
    below ``DT`` and the recommended step at the straight pose and at the design loop's start
    (an identified model's damping can be much stiffer than the default cilium's)."""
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
    """A way of driving the cilium: which law, sampled or continuous, or open loop."""

    name: str
    law: str | None  # None: open-loop trapezoid
    timing: str = "sampled"

    @property
    def control_period(self) -> float | None:
        return CONTROL_PERIOD if self.law is not None and self.timing == "sampled" else None


OPEN_LOOP = Scheme("open loop", None)
PAPER_CONTINUOUS = Scheme("paper (continuous)", "paper", "continuous")
PAPER_SAMPLED = Scheme("paper (1 kHz)", "paper", "sampled")
ROBUST = Scheme("robust (1 kHz)", "robust", "sampled")
SCHEMES = (OPEN_LOOP, PAPER_CONTINUOUS, PAPER_SAMPLED, ROBUST)


def design_start(params: CiliumParams) -> list[float]:
    """State at rest at the design loop's phase 0 (θ1 = 1.35, θ2 = 0.8 rad)."""
    return [1.35 / params.length[0], 0.8 / params.length[1], 0.0, 0.0]


def loop_size(path: TipLoop) -> float:
    """Diameter of a disc with the loop's area (m): the scale of tracking errors."""
    return 2.0 * math.sqrt(abs(path.area) / math.pi)


@dataclass(frozen=True)
class Case:
    """One simulated case with its metrics (``result`` is kept for figures; ``error`` says
    why a run stopped, with its partial record in ``result``)."""

    scheme: str
    frequency: float
    area_ratio: float
    desired_area: float
    metrics: Metrics | None
    result: SimulationResult | None = field(repr=False, compare=False)
    error: str | None = None

    def row(self) -> dict[str, Any]:
        """A flat table row (JSON-ready)."""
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
    """Simulates one scheme on ``plant`` (the controller uses ``model``) tracking the design
    loop of ``model`` at ``frequency``, scaled to ``area_ratio``; metrics over the last cycle.
    Closed loops start at rest on the loop's phase 0, or at rest at curvatures ``start``."""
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
    """Every scheme at every frequency and loop size (Figs. 5b and 6)."""
    cases = []
    for scheme in schemes:
        for ratio in area_ratios if scheme.law is not None else (1.0,):
            for f in frequencies:
                cases.append(run_case(plant, model, scheme, f, ratio, cycles=cycles))
    return cases


@dataclass(frozen=True)
class RobustnessStudy:
    """Monte Carlo over plant-model mismatch.

    ``ratios[scheme][spread]`` and ``errors[scheme][spread]`` hold per-sample swept-area
    fractions and RMS tip errors relative to the loop size (NaN where a run failed);
    ``failures`` counts failed runs (divergence) per scheme and spread; ``conditions`` names the
    extra single-condition cases (full drag plant, valve lag) with their rows.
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
        """One row per scheme and spread: median and 10th/90th percentiles."""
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
    """Plants whose ``k``, ``a``, ``d`` (per segment) and lengths differ from ``nominal`` by
    independent factors uniform in ``[1 − spread, 1 + spread]`` (lengths by a third of that:
    they are measured, not identified)."""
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
    """The controller's model is ``nominal``; the plants are perturbed around it. Also runs the
    full-drag plant (diagonal model) and valve lags on the nominal plant, per scheme."""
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
