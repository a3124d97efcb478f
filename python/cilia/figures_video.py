"""Figures of the vision pipeline, after the paper's Fig. 1 (panels B-E).

* :func:`plot_curvatures` — curvatures over the recorded cycles (Fig. 1C);
* :func:`plot_folded` — the cycles folded into one with the smooth fit and the valve pressure
  on a twin axis (Figs. 1D for the short base segment, 1E for the long tip segment);
* :func:`plot_overlay` — a frame with the detected outline, centerline, segment split and
  fitted arcs (the idea of Fig. 1B, subfigures 3-6).

Matplotlib's object API with the Agg canvas is used directly: no pyplot state and no global
backend switch, so importing this module never changes how a user's session draws. Every
function writes a PNG and returns its path.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from numpy.typing import ArrayLike, NDArray

from cilia import pcc
from cilia._io import atomic_open
from cilia.fold import FoldResult
from cilia.simulation import Trapezoid
from cilia.video import Calibration, FrameMeasurement

__all__ = ["plot_curvatures", "plot_folded", "plot_overlay"]

_SEGMENT_NAMES = ("segment 1 (base, short)", "segment 2 (tip, long)")
_COLORS = ("tab:blue", "tab:orange")


class _Curvatures(Protocol):
    time: NDArray[np.float64]
    q: NDArray[np.float64]


def _save(figure: Figure, path: str | Path, dpi: int) -> Path:
    path = Path(path)
    FigureCanvasAgg(figure)
    with atomic_open(path, "wb") as f:
        figure.savefig(f, dpi=dpi, format=path.suffix.lstrip(".").lower() or "png")
    return path


def plot_curvatures(
    result: _Curvatures,
    path: str | Path,
    *,
    reference: tuple[ArrayLike, ArrayLike] | None = None,
    schedule: Trapezoid | None = None,
    dpi: int = 120,
) -> Path:
    """Curvatures of both segments over time (paper Fig. 1C).

    Parameters
    ----------
    result : object with ``time`` (N,) and ``q`` (N, 2)
        E.g. a :class:`cilia.video.ExtractionResult`; NaN rows leave gaps.
    path : str or Path
        PNG file.
    reference : tuple of array_like, optional
        ``(times, q)`` drawn dashed, e.g. the ground truth of a rendered video.
    schedule : Trapezoid, optional
        Valve pressure drawn on a twin axis.
    dpi : int
        Resolution.

    Returns
    -------
    Path
    """
    time = np.asarray(result.time, dtype=float)
    q = np.asarray(result.q, dtype=float).reshape(time.size, 2)
    figure = Figure(figsize=(9.0, 3.6), layout="constrained")
    axes = figure.add_subplot()
    for i in range(2):
        axes.plot(
            time,
            q[:, i],
            ".",
            markersize=2.5,
            color=_COLORS[i],
            label=f"$q_{i + 1}$ {_SEGMENT_NAMES[i]}",
        )
    if reference is not None:
        ref_time = np.asarray(reference[0], dtype=float)
        ref_q = np.asarray(reference[1], dtype=float).reshape(ref_time.size, 2)
        for i in range(2):
            axes.plot(ref_time, ref_q[:, i], "--", linewidth=0.8, color="0.2")
        axes.plot([], [], "--", linewidth=0.8, color="0.2", label="reference")
    axes.set_xlabel("time (s)")
    axes.set_ylabel("curvature (1/m)")
    axes.grid(alpha=0.3)
    if schedule is not None:
        twin = axes.twinx()
        fine = np.linspace(time.min(initial=0.0), time.max(initial=1.0), 2000)
        twin.plot(fine, schedule.pressures(fine) / 1e3, color="0.6", linewidth=0.8)
        twin.set_ylabel("pressure (kPa)", color="0.4")
    axes.legend(loc="upper right", fontsize=8)
    axes.set_title("Segment curvatures per frame")
    return _save(figure, path, dpi)


def plot_folded(
    fit: FoldResult,
    time: ArrayLike,
    q: ArrayLike,
    path: str | Path,
    *,
    schedule: Trapezoid | None = None,
    segments: Sequence[int] = (0, 1),
    dpi: int = 120,
) -> Path:
    """Folded data, fitted cycle and pressure on a twin axis (paper Figs. 1D and 1E).

    Parameters
    ----------
    fit : FoldResult
        The fitted cycle (its ``t0`` is phase 0).
    time : array_like, shape (N,)
        Sample times (s).
    q : array_like, shape (N, C)
        The samples that were folded.
    path : str or Path
        PNG file.
    schedule : Trapezoid, optional
        Valve pressures, placed in video time (e.g. by :func:`cilia.sync.fit_offset`).
    segments : sequence of int
        Which channels to draw, one panel each: ``(0,)`` is Fig. 1D, ``(1,)`` Fig. 1E.
    dpi : int
        Resolution.

    Returns
    -------
    Path
    """
    time = np.asarray(time, dtype=float).ravel()
    q = np.asarray(q, dtype=float).reshape(time.size, -1)
    if not segments or any(int(s) != s or not 0 <= s < q.shape[1] for s in segments):
        raise ValueError(
            f"segments must be channel indices in [0, {q.shape[1] - 1}], got {segments!r}"
        )
    cycle_time = fit.phase_of(time) * fit.period
    figure = Figure(figsize=(4.6 * len(segments), 3.6), layout="constrained")
    panels = figure.subplots(1, len(segments), squeeze=False)[0]
    order = np.argsort(fit.time)
    for axes, segment in zip(panels, segments, strict=True):
        color = _COLORS[segment % 2]
        used = fit.inliers[:, segment]
        axes.plot(
            cycle_time[used],
            q[used, segment],
            ".",
            markersize=2.5,
            color=color,
            alpha=0.6,
            label="frames",
        )
        rejected = ~used & np.isfinite(q[:, segment])
        if rejected.any():
            axes.plot(
                cycle_time[rejected],
                q[rejected, segment],
                "x",
                markersize=3,
                color="tab:red",
                label="rejected",
            )
        closed_t = np.append(fit.time[order], fit.period)
        closed_q = np.append(fit.q[order, segment], fit.q[order[0], segment])
        axes.plot(
            closed_t,
            closed_q,
            "-",
            color="k",
            linewidth=1.2,
            label=f"fit (order {fit.orders[segment]})",
        )
        axes.set_xlim(0.0, fit.period)
        axes.set_xlabel("time in cycle (s)")
        axes.set_ylabel(f"$q_{segment + 1}$ (1/m)")
        name = _SEGMENT_NAMES[segment] if segment < 2 else f"channel {segment}"
        axes.set_title(name)
        axes.grid(alpha=0.3)
        if schedule is not None:
            twin = axes.twinx()
            fine = np.linspace(0.0, fit.period, 1000)
            pressure = schedule.pressures(fit.t0 + fine)[:, min(segment, 1)] / 1e3
            twin.plot(fine, pressure, color="0.5", linewidth=1.0, linestyle="--")
            twin.set_ylabel("pressure (kPa)", color="0.4")
        axes.legend(loc="upper right", fontsize=7)
    return _save(figure, path, dpi)


def plot_overlay(
    frame: ArrayLike,
    measurement: FrameMeasurement,
    calibration: Calibration,
    path: str | Path,
    *,
    dpi: int = 120,
) -> Path:
    """A frame with the detected outline, centerline, segment split and fitted arcs.

    Parameters
    ----------
    frame : array_like
        The grey (or BGR) frame.
    measurement : FrameMeasurement
        From :func:`cilia.video.measure_frame` with ``keep_geometry=True``.
    calibration : Calibration
        The calibration used (draws the base pose and the model arcs).
    path : str or Path
        PNG file.
    dpi : int
        Resolution.

    Returns
    -------
    Path
    """
    image = np.asarray(frame)
    if image.ndim == 3:
        image = image[..., ::-1]  # OpenCV's BGR to RGB
    height, width = image.shape[:2]
    figure = Figure(figsize=(width / dpi * 1.5, height / dpi * 1.5), layout="constrained")
    axes = figure.add_subplot()
    axes.imshow(image, cmap="gray", vmin=0, vmax=255, interpolation="nearest")
    base = np.asarray(calibration.base)
    axes.plot(*base, "s", color="tab:green", markersize=5, label="base")
    axes.annotate(
        "",
        xy=base + 40 * calibration.tangent,
        xytext=base,
        arrowprops={"arrowstyle": "->", "color": "tab:green"},
    )
    if measurement.outline is not None:
        axes.plot(
            measurement.outline[:, 0],
            measurement.outline[:, 1],
            "-",
            color="tab:cyan",
            linewidth=0.8,
            label="outline",
        )
    if measurement.centerline is not None and measurement.arclength is not None:
        first = measurement.arclength <= calibration.lengths[0]
        axes.plot(
            *measurement.centerline[first].T,
            ".",
            color=_COLORS[0],
            markersize=1.5,
            label="centerline 1",
        )
        axes.plot(
            *measurement.centerline[~first].T,
            ".",
            color=_COLORS[1],
            markersize=1.5,
            label="centerline 2",
        )
    if measurement.ok:
        _, xy = pcc.backbone(measurement.q, calibration.lengths, 200)
        arc = calibration.to_image(xy)
        axes.plot(*arc.T, "-", color="tab:red", linewidth=1.0, label="fitted arcs")
        split = calibration.to_image(
            pcc.points(np.array([calibration.lengths[0]]), measurement.q, calibration.lengths)
        )[0]
        axes.plot(
            *split, "o", color="tab:red", markersize=5, fillstyle="none", label="split at $L_1$"
        )
        q1, q2 = measurement.q
        title = f"q1 = {q1:.1f} 1/m, q2 = {q2:.1f} 1/m"
    else:
        title = f"not measured: {measurement.flags.names() or 'no geometry'}"
    axes.set_title(title, fontsize=9)
    axes.set_xlim(-0.5, width - 0.5)
    axes.set_ylim(height - 0.5, -0.5)
    axes.legend(loc="lower left", fontsize=6)
    axes.set_axis_off()
    return _save(figure, path, dpi)
