"""The sweep's HTML summary: yield curves with their confidence intervals, the yield table,
the parameter sensitivities and the failures; also the section the ``cilia reproduce`` report
includes."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import numpy as np

from cilia._io import atomic_open
from cilia.population.run import SPEC_FILE, load_results
from cilia.population.spec import SweepSpec
from cilia.population.yields import sensitivities, yield_curves

LAW_LABELS = {
    "open_loop": "open loop (trapezoid)",
    "paper": "paper's law (computed torque, sampled)",
    "robust": "robust law (feed-forward + PI)",
}


def yield_figure(points: list, spec_area: float):
    """Yield against spread per law (95% Wilson intervals), one panel per frequency and loop
    size."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = sorted({(p.frequency, p.loop_size) for p in points})
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 3.6), squeeze=False)
    for ax, (f, a) in zip(axes[0], panels, strict=True):
        for law in sorted({p.law for p in points}):
            sel = sorted(
                (p for p in points if p.law == law and p.frequency == f and p.loop_size == a),
                key=lambda p: p.spread,
            )
            x = np.array([100 * p.spread for p in sel])
            y = np.array([100 * p.fraction for p in sel])
            lo = np.array([100 * p.interval[0] for p in sel])
            hi = np.array([100 * p.interval[1] for p in sel])
            ax.errorbar(
                x,
                y,
                yerr=[np.maximum(y - lo, 0.0), np.maximum(hi - y, 0.0)],
                marker="o",
                capsize=3,
                label=LAW_LABELS.get(law, law),
            )
        ax.set_xlabel("spread of the parameters (% standard deviation)")
        ax.set_ylabel(f"yield: plants with area ≥ {100 * spec_area:.0f}% of design (%)")
        ax.set_ylim(-3, 103)
        ax.set_title(f"{f:g} cycles/s, loop size {a:g}")
        ax.grid(alpha=0.3)
    axes[0][0].legend(fontsize=8, loc="best")
    fig.tight_layout()
    return fig


def add_sweep_section(report: Any, rows: dict[str, Any], spec: SweepSpec, prefix: str = "") -> None:
    """Adds the yield figure, the yield and sensitivity tables and the failures to a
    :class:`cilia.report.Report`."""
    points = yield_curves(rows)
    report.figure(
        f"{prefix}yield",
        yield_figure(points, spec.spec_area),
        f"Yield of {spec.plants} plants per spread ({', '.join(spec.parameters)} spread "
        f"independently per segment), {spec.cycles:g} cycles from rest; bars: 95% Wilson "
        "intervals.",
    )
    report.table(
        f"{prefix}yield",
        [
            {
                "law": p.law,
                "frequency_hz": p.frequency,
                "loop_size": p.loop_size,
                "spread": p.spread,
                "plants": p.plants,
                "meeting_spec": p.meeting,
                "yield": p.fraction,
                "ci95_low": p.interval[0],
                "ci95_high": p.interval[1],
                "median_area_fraction": p.median_area_fraction,
                "failed_runs": p.failed,
            }
            for p in points
        ],
        f"Yield: fraction of plants whose swept area is at least {100 * spec.spec_area:.0f}% "
        "of the design loop's, in its sense of travel.",
    )
    sens = sensitivities(rows)
    if sens:
        report.table(
            f"{prefix}sensitivity",
            [
                {
                    "law": s.law,
                    "parameter": s.parameter,
                    "segment": s.segment,
                    "spread": s.spread,
                    "yield_factor_below_median": s.yield_low,
                    "yield_factor_above_median": s.yield_high,
                    "effect": s.effect,
                }
                for s in sens
            ],
            "Which parameter's spread moves the yield most (at the largest spread): the yield of "
            "the plants with that factor above its median minus those below (negative: a larger "
            "value costs yield).",
        )
    kinds = Counter(str(k) for k in np.asarray(rows["error_kind"]) if k)
    if kinds:
        report.note(
            "Runs that stopped, by kind (each is a row with its error in the results): "
            + ", ".join(f"{k}: {n}" for k, n in sorted(kinds.items()))
            + ".",
            kind="warning",
        )


def write_summary(output: str | Path) -> Path:
    """Writes ``summary.html`` (figure embedded) and its figure and tables into ``output``."""
    from cilia.report import Report

    output = Path(output)
    spec = SweepSpec.from_dict(json.loads((output / SPEC_FILE).read_text("utf-8")))
    rows = load_results(output)
    report = Report(f"cilia sweep: {spec.name}")
    report.paragraph(
        f"Base cilium: {spec.base.name or 'given'}; {spec.plants} plants at each of the spreads "
        f"{', '.join(f'{100 * s:g}%' for s in spec.spreads)}; laws {', '.join(spec.laws)}; "
        f"frequencies {', '.join(f'{f:g}' for f in spec.frequencies)} cycles/s; loop sizes "
        f"{', '.join(f'{a:g}' for a in spec.loop_sizes)}; seed {spec.seed}. Open loop and the "
        f"robust law integrated by ROS2 at the {1e3 * spec.control_period:g}-ms control period, "
        "the paper's law by RK4 (its sampled behaviour lives in the fast mode ROS2 damps)."
    )
    add_sweep_section(report, rows, spec)
    for name, data in report.files.items():
        target = output / name
        target.parent.mkdir(parents=True, exist_ok=True)
        with atomic_open(target, "wb") as f:
            f.write(data)
    page = output / "summary.html"
    with atomic_open(page, "w", encoding="utf-8") as f:
        f.write(report.html())
    return page
