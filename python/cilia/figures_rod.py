"""Figures of the study on the Cosserat-rod cilium (:mod:`cilia.rod_study`)."""

from __future__ import annotations

from typing import TYPE_CHECKING

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

from cilia.plots import MM, last_cycle

if TYPE_CHECKING:
    from matplotlib.figure import Figure

    from cilia.rod_study import RodStudy


def tip_paths(study: RodStudy) -> Figure:
    """Per frequency: the desired loop, the rod's own tip in closed loop (every-ms and camera
    sensing, last cycle) and in open loop."""
    freqs = list(study.settings.frequencies)
    fig, axes = plt.subplots(1, len(freqs), figsize=(4.2 * len(freqs), 4.4), squeeze=False)
    desired = study.loop.points(400) * MM
    desired = np.vstack([desired, desired[:1]])
    for ax, f in zip(axes[0], freqs, strict=True):
        ax.plot(desired[:, 0], desired[:, 1], "k--", lw=1.5, label="desired")
        runs = [r for r in study.runs if r.frequency == f and r.result is not None]
        opens = [r for r in runs if r.label == "open loop"]
        if abs(f - 1.0 / study.settings.open_loop_period) < 1e-9 or (not opens and f < 0.2):
            opens = [study.open_loop] if study.open_loop is not None else []
        for r in opens:
            tip = r.result.tip[last_cycle(r.result)] * MM
            ax.plot(
                tip[:, 0], tip[:, 1], color="C3", lw=1.0, label=f"open loop ({r.frequency:g} Hz)"
            )
        for r, color in zip(
            (r for r in runs if r.label != "open loop"), ("C0", "C2", "C4"), strict=False
        ):
            sl = last_cycle(r.result)
            tip = r.result.tip[sl] * MM
            ax.plot(tip[:, 0], tip[:, 1], color=color, lw=1.2, label=f"closed loop, {r.sensing}")
        ax.set_aspect("equal", adjustable="datalim")
        ax.set_title(f"{f:g} cycle/s", fontsize=10)
        ax.set_xlabel("x (mm)")
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel("y (mm)")
    axes[0][0].legend(fontsize=7, loc="best")
    fig.tight_layout()
    return fig


def learning(study: RodStudy) -> Figure:
    """Swept area and RMS tip error per cycle of each closed-loop run: the first cycle starts
    from the straight rod; later ones show the tip learning at work."""
    fig, (ax_a, ax_e) = plt.subplots(1, 2, figsize=(9.0, 3.6))
    runs = [x for x in study.runs if x.cycle_area]
    if study.adaptation is not None and study.adaptation.cycle_area:
        runs.append(study.adaptation)
    for i, r in enumerate(runs):
        cycles = np.arange(1, len(r.cycle_area) + 1)
        label = f"{r.frequency:g} Hz, {r.sensing}"
        if r is study.adaptation:
            label = f"{r.frequency:g} Hz, {r.label.removeprefix('robust law, ')}"
        style = "s--" if r is study.adaptation else "o-"
        ax_a.plot(cycles[1:], r.cycle_area[1:], style, color=f"C{i}", ms=3, label=label)
        ax_e.plot(cycles[1:], 100 * np.asarray(r.cycle_rms[1:]), style, color=f"C{i}", ms=3)
    ax_a.axhspan(0.95, 1.05, color="0.9", zorder=0)
    ax_a.set_xlabel("cycle")
    ax_a.set_ylabel("swept / desired area")
    ax_e.axhline(5.0, color="k", ls=":", lw=0.8)
    ax_e.set_xlabel("cycle")
    ax_e.set_ylabel("RMS tip error (% of the loop's size)")
    ax_e.set_yscale("log")
    for ax in (ax_a, ax_e):
        ax.grid(alpha=0.3)
    ax_a.legend(fontsize=7)
    fig.tight_layout()
    return fig


def tracking(study: RodStudy) -> Figure:
    """The fastest closed loop with a camera: reference, estimate and the rod's curvatures,
    and the tip error, over the last two cycles."""
    runs = [r for r in study.runs if r.label != "open loop" and r.result is not None]
    fast = max((r.frequency for r in runs), default=None)
    chosen = [r for r in runs if r.frequency == fast and r.sensing != "every ms"] or runs[:1]
    fig, (ax_q, ax_e) = plt.subplots(2, 1, figsize=(8.0, 5.6), sharex=True)
    if not chosen:
        return fig
    r = chosen[0].result
    sel = r.time >= r.time[-1] - 2.0 / fast
    for i, c in enumerate(("C0", "C1")):
        ax_q.plot(r.time[sel], r.q_ref[sel, i], color=c, ls="--", lw=1.3, label=f"q̄{i + 1}")
        ax_q.plot(r.time[sel], r.q[sel, i], color=c, lw=1.0, label=f"q{i + 1} (rod)")
        meas = r.q_measured[sel, i]
        ok = np.isfinite(meas)
        ax_q.plot(r.time[sel][ok], meas[ok], ".", color=c, ms=2, alpha=0.5)
    ax_q.set_ylabel("curvature (1/m)")
    ax_q.legend(ncol=4, fontsize=7)
    err = np.linalg.norm(r.tip - r.tip_ref, axis=1) / study.loop_size * 100
    ax_e.plot(r.time[sel], err[sel], "k", lw=1.0)
    ax_e.set_ylabel("tip error (% of size)")
    ax_e.set_xlabel("time (s)")
    for ax in (ax_q, ax_e):
        ax.grid(alpha=0.3)
    ax_q.set_title(
        f"{fast:g} cycle/s, {chosen[0].sensing} (dots: the frames received)", fontsize=10
    )
    fig.tight_layout()
    return fig


def comparison(study: RodStudy) -> Figure:
    """Each law on each plant against frequency: swept area over the desired loop's, RMS tip
    error over the loop's size and the larger valve saturation (every-ms measurements; a run
    that stopped is drawn with a cross at what it had done)."""
    from cilia.rod_study import LAWS, PLANTS

    fig, axes = plt.subplots(1, 3, figsize=(12.0, 3.6))
    rows = study.comparison_rows()
    styles = {"model": ("o", "-"), "perturbed model": ("^", "--"), "rod": ("s", ":")}
    for li, law in enumerate(LAWS):
        for plant in PLANTS:
            sel = [r for r in rows if r["law"] == law and r["plant"] == plant]
            if not sel:
                continue
            f = np.array([r["frequency"] for r in sel])
            area = np.array([r.get("area_fraction") or np.nan for r in sel], dtype=float)
            rms = np.array(
                [100 * (r.get("rms_error_fraction_of_size") or np.nan) for r in sel], dtype=float
            )
            sat = np.array([100 * max(r.get("saturation") or [np.nan]) for r in sel])
            stopped = np.array([bool(r.get("error")) for r in sel])
            marker, ls = styles[plant]
            for ax, y in zip(axes, (area, rms, sat), strict=True):
                ax.plot(f, y, marker=marker, ls=ls, color=f"C{li}", ms=5, label=f"{law}, {plant}")
                if stopped.any():
                    ax.plot(f[stopped], y[stopped], "x", color="k", ms=8)
    axes[0].axhspan(0.95, 1.05, color="0.9", zorder=0)
    axes[0].set_ylabel("swept / desired area")
    axes[1].set_ylabel("RMS tip error (% of the loop's size)")
    axes[1].set_yscale("log")
    axes[2].set_ylabel("valve saturated (% of the last cycle)")
    for ax in axes:
        ax.set_xlabel("frequency (cycle/s)")
        ax.set_xscale("log")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6, ncol=1, loc="best")
    fig.tight_layout()
    return fig
