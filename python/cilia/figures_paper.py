"""Figures of the paper's results (Figs. 4, 5a, 5b, 6) and of the robustness study."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cilia.plots import MM, last_cycle

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from cilia.experiments import Case, RobustnessStudy
    from cilia.simulation import TipLoop


def _closed(path: TipLoop, n: int = 400) -> np.ndarray:
    pts = path.points(n)
    return np.vstack([pts, pts[:1]]) * MM


def convergence(case: Case, seconds: float = 3.0) -> Figure:
    """Fig. 4: the reference curvatures ``q̄`` and the actual ``q`` over the first seconds."""
    r = case.result
    fig, ax = plt.subplots(figsize=(7.0, 3.6))
    sl = r.time <= seconds
    for i, color in enumerate(("C0", "C1")):
        ax.plot(r.time[sl], r.q_ref[sl, i], color=color, ls="--", lw=1.4, label=f"q̄{i + 1}")
        ax.plot(r.time[sl], r.q[sl, i], color=color, lw=1.0, label=f"q{i + 1}")
    if case.metrics and case.metrics.convergence_time is not None:
        ax.axvline(case.metrics.convergence_time, color="k", lw=0.8, ls=":")
        ax.text(case.metrics.convergence_time, ax.get_ylim()[1], " converged", va="top", fontsize=8)
    ax.set_xlabel("time (s)")
    ax.set_ylabel("curvature (1/m)")
    ax.legend(ncol=4, fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title(f"{case.scheme}, {case.frequency} cycle/s", fontsize=10)
    return fig


def tip_paths_open_closed(path: TipLoop, open_loop: Case, closed: Sequence[Case]) -> Figure:
    """Fig. 5a: desired loop, open-loop trapezoid and closed-loop tip paths (last cycle)."""
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    c = _closed(path)
    ax.plot(c[:, 0], c[:, 1], "k--", lw=1.6, label="desired")
    for case, style in [(open_loop, "C3"), *[(k, f"C{i}") for i, k in enumerate(closed)]]:
        if case.result is None or case.result.time.size < 2:
            continue
        sl = last_cycle(case.result)
        tip = case.result.tip[sl] * MM
        lbl = case.scheme + (" (stopped)" if case.error else "")
        ax.plot(tip[:, 0], tip[:, 1], color=style, lw=1.3, label=lbl)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(f"Tip paths at {open_loop.frequency} cycle/s", fontsize=10)
    return fig


def tip_paths_by_frequency(
    cases: Sequence[Case], paths: dict[float, TipLoop], scheme: str
) -> Figure:
    """Fig. 5b: closed-loop tip paths of one scheme at each frequency and loop size."""
    fig, ax = plt.subplots(figsize=(5.5, 5.5))
    for ratio, path in sorted(paths.items()):
        c = _closed(path)
        ax.plot(c[:, 0], c[:, 1], "k--", lw=1.2, label=f"desired ×{ratio:g}")
    chosen = [c for c in cases if c.scheme == scheme and c.result is not None]
    colors = plt.cm.viridis(np.linspace(0.0, 0.9, max(1, len({c.frequency for c in chosen}))))
    freqs = sorted({c.frequency for c in chosen})
    for case in chosen:
        sl = last_cycle(case.result)
        tip = case.result.tip[sl] * MM
        color = colors[freqs.index(case.frequency)]
        ls = "-" if case.area_ratio == 1.0 else "-."
        ax.plot(tip[:, 0], tip[:, 1], color=color, lw=1.0, ls=ls,
                label=f"{case.frequency:g} cycle/s ×{case.area_ratio:g}")  # fmt: skip
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    ax.set_title(f"{scheme}: closed-loop paths by frequency", fontsize=10)
    return fig


def pressure_vs_frequency(cases: Sequence[Case]) -> Figure:
    """Fig. 6: mean and RMS pressure per segment against frequency, per scheme (design loop)."""
    fig, axes = plt.subplots(1, 2, figsize=(10.0, 3.8), sharey=True)
    schemes = list(dict.fromkeys(c.scheme for c in cases))
    for k, scheme in enumerate(schemes):
        sel = sorted(
            (c for c in cases if c.scheme == scheme and c.area_ratio == 1.0 and c.metrics),
            key=lambda c: c.frequency,
        )
        if not sel:
            continue
        f = [c.frequency for c in sel]
        for i, ax in enumerate(axes):
            ax.plot(f, [c.metrics.mean_pressure[i] / 1e3 for c in sel], "o-", color=f"C{k}",
                    label=f"{scheme} mean")  # fmt: skip
            ax.plot(f, [c.metrics.rms_pressure[i] / 1e3 for c in sel], "s--", color=f"C{k}",
                    label=f"{scheme} RMS", alpha=0.7)  # fmt: skip
    for i, ax in enumerate(axes):
        ax.set_xlabel("frequency (cycle/s)")
        ax.set_title(("base", "tip")[i] + " segment", fontsize=10)
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("pressure (kPa)")
    axes[1].legend(fontsize=7)
    return fig


def robustness(study: RobustnessStudy) -> Figure:
    """Distributions of swept-area fraction and RMS tip error (relative to the loop size) per
    scheme and parameter spread; failed runs are counted in the titles."""
    schemes = list(study.ratios)
    fig, axes = plt.subplots(1, 2, figsize=(11.0, 4.2))
    width = 0.8 / max(1, len(study.spreads))
    for j, spread in enumerate(study.spreads):
        pos = np.arange(len(schemes)) + (j - (len(study.spreads) - 1) / 2) * width
        for ax, values in ((axes[0], study.ratios), (axes[1], study.errors)):
            data = [values[s][spread][np.isfinite(values[s][spread])] for s in schemes]
            data = [d if d.size else np.array([np.nan]) for d in data]
            bp = ax.boxplot(data, positions=pos, widths=width * 0.9, patch_artist=True,
                            showfliers=True, manage_ticks=False)  # fmt: skip
            for patch in bp["boxes"]:
                patch.set_facecolor(f"C{j}")
                patch.set_alpha(0.6)
        axes[0].plot([], [], color=f"C{j}", lw=6, alpha=0.6, label=f"±{spread * 100:.0f}%")
    for ax in axes:
        ax.set_xticks(np.arange(len(schemes)))
        ax.set_xticklabels(schemes, rotation=15, fontsize=8)
        ax.grid(alpha=0.3, axis="y")
    axes[0].axhline(1.0, color="k", lw=0.8, ls="--")
    axes[0].set_ylabel("swept area / desired area")
    axes[1].set_ylabel("RMS tip error / loop size")
    axes[1].set_yscale("log")
    axes[0].legend(fontsize=8)
    failed = {s: sum(study.failures[s].values()) for s in schemes}
    fig.suptitle(
        f"Plant–model mismatch, {study.samples} plants per spread at {study.frequency} cycle/s "
        f"(failed runs: {', '.join(f'{s}: {n}' for s, n in failed.items())})",
        fontsize=9,
    )
    return fig
