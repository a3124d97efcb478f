"""Figures of the identification, after the paper's Fig. 3.

* :func:`plot_identification` — both panels of Fig. 3: (top) the rows of the regression, the
  left-hand side against the model's ``Y pi`` (``delta`` for the paper's formulation, the
  pressure for the ratio formulation), with the residual; (bottom) the identified model
  simulated with the measured pressures against the measured curvatures;
* :func:`plot_damping` — the identified damping functions ``d_i(q)/a_i`` over the measured
  range with their standard-error band (and a reference, e.g. the truth of a simulated plant).

Matplotlib's object API with the Agg canvas is used directly (as in :mod:`cilia.figures_video`):
no pyplot state and no global backend switch. Every function writes a PNG and returns its path.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from cilia._io import atomic_open
from cilia.identify import IdentificationReport
from cilia.params import CiliumParams

__all__ = ["plot_damping", "plot_identification"]

_SEGMENT_NAMES = ("segment 1 (base, short)", "segment 2 (tip, long)")
_COLORS = ("tab:blue", "tab:orange")


def _save(figure: Figure, path: str | Path, dpi: int) -> Path:
    path = Path(path)
    FigureCanvasAgg(figure)
    with atomic_open(path, "wb") as f:
        figure.savefig(f, dpi=dpi, format=path.suffix.lstrip(".").lower() or "png")
    return path


def _check(report: IdentificationReport) -> None:
    if not isinstance(report, IdentificationReport):
        raise ValueError("report must be a cilia.identify.IdentificationReport")


def plot_identification(report: IdentificationReport, path: str | Path, *, dpi: int = 120) -> Path:
    """Both panels of the paper's Fig. 3 for an identification.

    Parameters
    ----------
    report : IdentificationReport
        From :func:`cilia.identify.identify`.
    path : str or Path
        PNG file.
    dpi : int
        Resolution.

    Returns
    -------
    Path

    Notes
    -----
    Without a validation (``report.validation is None``, e.g. unphysical parameters) the bottom
    panels say why instead.
    """
    _check(report)
    fit = report.fit
    time = report.data.time
    paper = report.formulation == "paper"
    # delta is ~1e-12 N m^2; the pressure in kPa reads better.
    factor, unit = (1.0, "N m²") if paper else (1e-3, "kPa")
    figure = Figure(figsize=(10.0, 6.4), layout="constrained")
    panels = figure.subplots(2, 2, sharex="col")
    for i in range(2):
        color = _COLORS[i]
        top = panels[0, i]
        top.plot(
            time,
            fit.lhs[:, i] * factor,
            ".",
            markersize=2.0,
            color=color,
            alpha=0.6,
            label=r"$\delta_i$ (data)" if paper else r"$P_i$ (measured)",
        )
        top.plot(
            time,
            fit.fitted[:, i] * factor,
            "-",
            color="k",
            linewidth=0.9,
            label=r"$Y\pi$" if paper else "model",
        )
        top.plot(
            time,
            fit.residuals[:, i] * factor,
            "-",
            color="tab:red",
            linewidth=0.7,
            alpha=0.8,
            label="residual",
        )
        top.set_ylabel(f"{'δ' if paper else 'pressure'} ({unit})")
        top.set_title(
            f"{_SEGMENT_NAMES[i]}\nR² = {fit.r2[i]:.4f}, residual RMS "
            f"{fit.residual_rms[i] * factor:.3g} {unit}",
            fontsize=9,
        )
        top.grid(alpha=0.3)
        top.legend(loc="upper right", fontsize=7)
        bottom = panels[1, i]
        validation = report.validation
        if validation is None:
            bottom.text(
                0.5,
                0.5,
                "no validation:\n" + "\n".join(report.problems[:3]),
                transform=bottom.transAxes,
                ha="center",
                va="center",
                fontsize=7,
                wrap=True,
            )
        else:
            bottom.plot(
                validation.time,
                validation.measured[:, i],
                ".",
                markersize=2.0,
                color=color,
                alpha=0.6,
                label="measured",
            )
            bottom.plot(
                validation.time,
                validation.simulated[:, i],
                "-",
                color="k",
                linewidth=0.9,
                label="simulated",
            )
            bottom.set_title(
                f"simulated with the measured pressure: RMS {validation.rms[i]:.3g} 1/m\n"
                f"({100 * validation.relative_rms[i]:.2f}% of the range), "
                f"R² {validation.r2[i]:.4f}",
                fontsize=9,
            )
            bottom.legend(loc="upper right", fontsize=7)
        bottom.set_xlabel("time (s)")
        bottom.set_ylabel(f"$q_{i + 1}$ (1/m)")
        bottom.grid(alpha=0.3)
    figure.suptitle(
        f"identification ({report.formulation} formulation; {report.data.method}; "
        f"condition number {fit.condition_number:.3g})",
        fontsize=10,
    )
    return _save(figure, path, dpi)


def plot_damping(
    report: IdentificationReport,
    path: str | Path,
    *,
    reference: CiliumParams | None = None,
    dpi: int = 120,
) -> Path:
    """The identified ``d_i(q)/a_i`` over the measured range, with a ±2 standard-error band.

    Parameters
    ----------
    report : IdentificationReport
    path : str or Path
        PNG file.
    reference : CiliumParams, optional
        Parameters whose diagonal damping ``d_i(q)/a_i`` to draw too (e.g. the truth).
    dpi : int
        Resolution.

    Returns
    -------
    Path
    """
    _check(report)
    figure = Figure(figsize=(9.0, 3.6), layout="constrained")
    panels = figure.subplots(1, 2)
    for i, axes in enumerate(panels):
        low, high = report.damping_range[i]
        q = np.linspace(low, high, 300)
        value, error = report.damping(i, q)
        axes.plot(q, value, color=_COLORS[i], label="identified")
        if np.all(np.isfinite(error)):
            axes.fill_between(
                q,
                value - 2 * error,
                value + 2 * error,
                color=_COLORS[i],
                alpha=0.25,
                linewidth=0,
                label="± 2 SE",
            )
        if reference is not None:
            d0, d2, d4 = reference.damping[i]
            truth = (d0 + d2 * q**2 + d4 * q**4) / reference.area[i]
            axes.plot(q, truth, "--", color="k", linewidth=1.0, label="reference")
        axes.set_xlabel(f"$q_{i + 1}$ (1/m)")
        axes.set_ylabel(f"$d_{i + 1}(q)/a_{i + 1}$ (Pa s m)")
        axes.set_title(_SEGMENT_NAMES[i], fontsize=9)
        axes.grid(alpha=0.3)
        axes.legend(fontsize=7)
    return _save(figure, path, dpi)
