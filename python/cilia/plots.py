"""Figures of simulation runs: tip paths (the paper's Fig. 5) and curvatures and pressures over
time, saved atomically as PNG/SVG. Matplotlib with the non-interactive Agg backend."""

from __future__ import annotations

import io
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cilia._io import atomic_write_bytes

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from cilia.simulation import SimulationResult, TipLoop

MM = 1e3  # metres to millimetres for axes


def save_figure(fig: Figure, path: str | Path, dpi: int = 150) -> Path:
    """Saves a figure atomically (format from the suffix) and closes it."""
    p = Path(path)
    atomic_write_bytes(p, figure_bytes(fig, p.suffix.lstrip(".") or "png", dpi))
    return p


def figure_bytes(fig: Figure, fmt: str = "png", dpi: int = 150) -> bytes:
    """A figure as the bytes of an image file (``fmt``: png, svg, pdf), and closes it."""
    buf = io.BytesIO()
    fig.savefig(buf, format=fmt, dpi=dpi, bbox_inches="tight")
    plt.close(fig)
    return buf.getvalue()


def last_cycle(result: SimulationResult) -> slice:
    """Index range of the last full period of a result."""
    t = result.time
    if result.period <= 0 or t[-1] - t[0] < result.period:
        return slice(0, t.size)
    start = int(np.searchsorted(t, t[-1] - result.period - 1e-9))
    return slice(start, t.size)


def tip_paths(
    runs: Sequence[tuple[str, SimulationResult]],
    desired: TipLoop | None = None,
    title: str = "Tip paths over the last cycle",
    ax=None,
) -> Figure:
    """Tip paths of several runs over their last cycle, with the desired loop (Fig. 5)."""
    fig = None
    if ax is None:
        fig, ax = plt.subplots(figsize=(5.0, 5.0))
    if desired is not None:
        pts = desired.points(400)
        closed = np.vstack([pts, pts[:1]]) * MM
        ax.plot(closed[:, 0], closed[:, 1], "k--", lw=1.5, label="desired")
    for label, r in runs:
        sl = last_cycle(r)
        ax.plot(r.tip[sl, 0] * MM, r.tip[sl, 1] * MM, lw=1.5, label=label)
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title(title, fontsize=10)
    return fig if fig is not None else ax.figure


def _curvature_axes(result: SimulationResult, ax_q, ax_p) -> None:
    """Curvatures (with ``q̄`` for closed loops) on ``ax_q``, pressures on ``ax_p``."""
    for i, color in enumerate(("C0", "C1")):
        ax_q.plot(result.time, result.q[:, i], color=color, lw=1.2, label=f"q{i + 1}")
        if result.q_ref is not None:
            ax_q.plot(
                result.time, result.q_ref[:, i], color=color, ls="--", lw=1.0, label=f"q̄{i + 1}"
            )
        ax_p.plot(result.time, result.pressure[:, i] / 1e3, color=color, lw=1.2, label=f"P{i + 1}")
    ax_q.set_ylabel("curvature (1/m)")
    ax_q.legend(fontsize=8, ncol=4)
    ax_q.grid(alpha=0.3)
    ax_p.set_ylabel("pressure (kPa)")
    ax_p.set_xlabel("time (s)")
    ax_p.legend(fontsize=8, ncol=2)
    ax_p.grid(alpha=0.3)


def run_summary(
    result: SimulationResult, desired: TipLoop | None = None, title: str = ""
) -> Figure:
    """One figure for one run: tip path (left), curvatures and pressures (right)."""
    fig = plt.figure(figsize=(11.0, 4.5))
    grid = fig.add_gridspec(2, 2, width_ratios=(1.0, 1.6))
    ax_tip = fig.add_subplot(grid[:, 0])
    label = "closed loop" if result.closed_loop else "open loop"
    tip_paths([(label, result)], desired, ax=ax_tip, title="Tip path, last cycle")
    ax_q = fig.add_subplot(grid[0, 1])
    ax_p = fig.add_subplot(grid[1, 1], sharex=ax_q)
    _curvature_axes(result, ax_q, ax_p)
    if title:
        fig.suptitle(title, fontsize=11)
    return fig
