"""One unit of a sweep's work: a chunk of plants under one law, frequency and loop size, run
through the Rust batch simulator (GIL released, metrics only) and turned into result rows.

A chunk is what the Dask scheduler sees; :func:`run_chunk` is a pure function of the spec and
the chunk's key, so a chunk recomputed after a lost worker gives the same rows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cilia.population.spec import PARAMETERS, SweepSpec
from cilia.simulation import Controller, TipLoop, Trapezoid, simulate_batch


@dataclass(frozen=True, order=True)
class ChunkKey:
    """Which runs a chunk holds: a range of plants at one point of the sweep's grid.

    The fields are indices into the :class:`~cilia.SweepSpec`'s grids: the chunk runs plants
    ``[start, stop)`` at ``spreads[spread]`` under ``laws[law]``, ``frequencies[frequency]`` and
    ``loop_sizes[loop_size]``. Keys order as tuples of their fields.

    Parameters
    ----------
    spread : int
        Index into ``spreads``.
    law : int
        Index into ``laws``.
    frequency : int
        Index into ``frequencies``.
    loop_size : int
        Index into ``loop_sizes``.
    start : int
        First plant of the chunk.
    stop : int
        One past the last plant of the chunk.
    """

    spread: int
    law: int
    frequency: int
    loop_size: int
    start: int
    stop: int

    @property
    def name(self) -> str:
        """The chunk's file stem (unique within a sweep).

        A ``str`` such as ``'s000-l0-f000-a000-p000000000-000001000'``.
        """
        return (
            f"s{self.spread:03d}-l{self.law}-f{self.frequency:03d}-a{self.loop_size:03d}-"
            f"p{self.start:09d}-{self.stop:09d}"
        )


def chunk_keys(spec: SweepSpec) -> list[ChunkKey]:
    """Every chunk of the sweep, in a fixed order.

    Parameters
    ----------
    spec : SweepSpec
        The sweep.

    Returns
    -------
    list of ChunkKey
        By spread, then law, frequency, loop size and plants, each chunk ``spec.chunk``
        plants (the last of a grid point may hold fewer).
    """
    keys = []
    for s in range(len(spec.spreads)):
        for law in range(len(spec.laws)):
            for f in range(len(spec.frequencies)):
                for a in range(len(spec.loop_sizes)):
                    for start in range(0, spec.plants, spec.chunk):
                        keys.append(
                            ChunkKey(s, law, f, a, start, min(start + spec.chunk, spec.plants))
                        )
    return keys


COLUMNS = (
    "spread",
    "plant",
    "law",
    "frequency",
    "loop_size",
    *(f"{p}_{i}" for p in PARAMETERS for i in (1, 2)),
    "ok",
    "error_kind",
    "error",
    "swept_area",
    "design_area",
    "area_fraction",
    "tracking_rms",
    "tracking_max",
    "saturation",
    "meets_spec",
    "integrator",
)
"""One row per (plant, law, frequency, loop size). ``frequency`` is in Hz, ``swept_area`` and
``design_area`` in m^2; ``area_fraction`` is the swept area over the design loop's (loop
size 1) area in its sense of travel; ``tracking_*`` are relative to the desired loop's size
(NaN open loop); ``saturation`` is the larger valve's saturated fraction;
factors of parameters the sweep does not spread are 1."""


def run_chunk(spec: SweepSpec | dict[str, Any], key: ChunkKey) -> dict[str, np.ndarray]:
    """The rows of chunk ``key`` as columns (:data:`COLUMNS`).

    A pure function of the spec and the key: a chunk recomputed after a lost worker gives the
    same rows. The open loop is the paper's trapezoid on both valves, held every control
    period (ROS2 at that step); a closed-loop run starts at rest at the loop's phase 0 of the
    model, the paper's law run by RK4 (at the step each plant needs), the robust law by ROS2 at
    the control period.

    Parameters
    ----------
    spec : SweepSpec or dict
        The sweep, or its :meth:`~cilia.SweepSpec.to_dict` form (what a Dask task carries).
    key : ChunkKey
        The chunk.

    Returns
    -------
    dict of str to ndarray
        One array per name of :data:`COLUMNS`, one entry per plant of the chunk.
    """
    if not isinstance(spec, SweepSpec):
        spec = SweepSpec.from_dict(spec)
    law = spec.laws[key.law]
    frequency = spec.frequencies[key.frequency]
    size = spec.loop_sizes[key.loop_size]
    factors = [spec.factors(key.spread, i) for i in range(key.start, key.stop)]
    plants = [spec.plant_from(f, key.start + j) for j, f in enumerate(factors)]
    model = spec.base
    design = TipLoop.design(model.length, frequency)
    path = design.with_area_ratio(size) if size != 1.0 else design
    period = 1.0 / frequency
    common: dict[str, Any] = dict(
        duration=spec.cycles * period,
        record_period=spec.record_period,
        period=period,
        on_error="nan",
        records=False,
        max_saturation=spec.max_saturation,
    )
    if law == "open_loop":
        # The paper's trapezoid on both valves, held every control period (ROS2 at that step).
        out = simulate_batch(
            plants,
            pressure=Trapezoid(period=period),
            dt=spec.control_period,
            integrator="ros2",
            **common,
        )
    else:
        # Each run starts at rest at the loop's phase 0 of the model; the paper's law is run by
        # RK4 (integrator 'auto' says why), the robust law by ROS2 at the control period.
        start = [1.35 / model.length[0], 0.8 / model.length[1], 0.0, 0.0]
        # One controller for the chunk: its settings are shared, each run gets its own memory.
        controller = Controller(
            model, path, law, control_period=spec.control_period, check_reach=False
        )
        if law == "paper":
            out = _rk4_batches(plants, controller, spec.control_period, start, common)
        else:
            out = simulate_batch(
                plants,
                controllers=[controller] * len(plants),
                control_period=spec.control_period,
                x0=start,
                **common,
            )
    n = len(plants)
    rows: dict[str, Any] = {
        "spread": np.full(n, spec.spreads[key.spread]),
        "plant": np.arange(key.start, key.stop, dtype=np.int64),
        "law": np.array([law] * n, dtype=object),
        "frequency": np.full(n, frequency),
        "loop_size": np.full(n, size),
    }
    for p in PARAMETERS:
        for i in (1, 2):
            rows[f"{p}_{i}"] = np.array([f.get(p, (1.0, 1.0))[i - 1] for f in factors])
    scale = 2.0 * math.sqrt(abs(path.area) / math.pi)
    nan = np.full(n, np.nan)
    swept, rms, peak, sat = nan.copy(), nan.copy(), nan.copy(), nan.copy()
    for j, m in enumerate(out["metrics"]):
        if m is None:
            continue
        swept[j] = m.swept_area
        sat[j] = max(m.saturation_fraction)
        if m.tracking_rms is not None:
            rms[j] = m.tracking_rms / scale
            peak[j] = m.tracking_max / scale
    ok = np.asarray(out["ok"], dtype=bool)
    fraction = swept / design.area
    rows.update(
        ok=ok,
        error_kind=np.array([k or "" for k in out["error_kinds"]], dtype=object),
        error=np.array(["" if e is None else str(e) for e in out["errors"]], dtype=object),
        swept_area=swept,
        design_area=np.full(n, design.area),
        area_fraction=fraction,
        tracking_rms=rms,
        tracking_max=peak,
        saturation=sat,
        meets_spec=ok & (np.nan_to_num(fraction, nan=-np.inf) >= spec.spec_area),
        integrator=np.array([out["integrator"]] * n, dtype=object),
    )
    return rows


def rk4_steps(plant: Any, control_period: float) -> int:
    """RK4 steps per control period that plant ``plant`` needs: at most 5e-5 s, and at most the
    recommended stable step at the straight pose and at the design loop's start (a stiffer or
    more damped plant needs smaller steps). Per plant, so that a plant's run does not depend on
    which plants share its chunk."""
    from cilia.model import Cilium

    c = Cilium(plant)
    limit = 5e-5
    for q in ((0.0, 0.0), (1.35 / plant.length[0], 0.8 / plant.length[1])):
        limit = min(limit, float(c.stable_step(q)["recommended"]))
    return math.ceil(control_period / limit - 1e-9)


def _rk4_batches(
    plants: list, controller: Controller, period: float, start: list, common: dict
) -> dict[str, Any]:
    """``simulate_batch`` with RK4, the plants grouped by the step each needs; results in the
    plants' order."""
    steps = [rk4_steps(p, period) for p in plants]
    out: dict[str, Any] = {"metrics": [None] * len(plants), "errors": [None] * len(plants)}
    out["error_kinds"] = [None] * len(plants)
    ok = np.zeros(len(plants), dtype=bool)
    for n in sorted(set(steps)):
        index = [i for i, k in enumerate(steps) if k == n]
        part = simulate_batch(
            [plants[i] for i in index],
            controllers=[controller] * len(index),
            control_period=period,
            x0=start,
            dt=period / n,
            integrator="rk4",
            **common,
        )
        for j, i in enumerate(index):
            out["metrics"][i] = part["metrics"][j]
            out["errors"][i] = part["errors"][j]
            out["error_kinds"][i] = part["error_kinds"][j]
            ok[i] = part["ok"][j]
    out["ok"] = ok
    out["integrator"] = "rk4"
    return out
