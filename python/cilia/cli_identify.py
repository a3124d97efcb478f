"""Command line for the identification: ``cilia identify CURVATURES ... -o params.toml``.

``identify`` is a plain function calling :mod:`cilia.identify`, registered on ``app`` so that
the main ``cilia`` CLI can append ``cli_identify.app.registered_commands`` (as it does for
:mod:`cilia.cli_video`). Inputs:

* the curvatures: the per-frame CSV of ``cilia extract`` (``frame,time_s,q1_per_m,...``; rows
  that failed are NaN and skipped), the cycle of ``cilia fold`` (``phase,time_s,q1_per_m,...,
  ddq2_per_m_s2``: its derivatives are used as they are, at times ``t0 + time_s``), or any CSV
  with ``time_s,q1_per_m,q2_per_m`` columns (e.g. ``cilia render --truth``);
* the pressure: the valves' trapezoid (``--trapezoid PERIOD,RISE,HOLD,FALL`` with
  ``--amplitude``, ``--baseline`` and ``--delay``, in the curvature CSV's time base), or a
  measured pressure CSV ``time_s,P1_Pa,P2_Pa`` (or any three columns time, P1, P2 in s and Pa).

Bad input is reported as ``typer.BadParameter`` naming the option (exit code 2); an
identification whose parameters are not a valid cilium exits with code 1 after the report.
"""

from __future__ import annotations

import math
import warnings
from enum import Enum
from pathlib import Path
from typing import Annotated

import numpy as np
import typer
from rich.console import Console
from rich.table import Table

from cilia import identify as identification
from cilia import video
from cilia._io import OutputError, check_outputs, read_csv_rows
from cilia.cli_args import numbers
from cilia.params import CiliumParams
from cilia.simulation import Trapezoid

__all__ = ["app", "identify"]

app = typer.Typer(
    help="Identify the cilium's model from curvatures and pressures (paper Sec. II-C).",
    no_args_is_help=True,
)
console = Console()

_FOLD_COLUMNS = (
    "phase",
    "time_s",
    "q1_per_m",
    "q2_per_m",
    "dq1_per_m_s",
    "dq2_per_m_s",
    "ddq1_per_m_s2",
    "ddq2_per_m_s2",
)


class Formulation(str, Enum):
    """Regression formulations."""

    ratio = "ratio"
    paper = "paper"


class Derivatives(str, Enum):
    """Where the derivatives come from."""

    fold = "fold"
    savgol = "savgol"


def _pair(text: str, name: str, what: str) -> tuple[float, float]:
    values = numbers(text, 2, name, what)
    assert values is not None
    return (values[0], values[1])


def _rows(path: Path, name: str) -> tuple[list[str], list[list[str]]]:
    try:
        rows = read_csv_rows(path)
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint=name) from None
    if len(rows) < 2:
        raise typer.BadParameter(f"{str(path)!r} needs a header and data rows", param_hint=name)
    return [h.strip() for h in rows[0]], rows[1:]


def _columns(rows: list[list[str]], index: list[int], name: str) -> np.ndarray:
    try:
        return np.array([[float(r[i]) for i in index] for r in rows])
    except (ValueError, IndexError) as error:
        raise typer.BadParameter(f"bad row: {error}", param_hint=name) from error


def _read_pressure(path: Path) -> identification.PressureRecord:
    header, rows = _rows(path, "--pressure")
    names = ("time_s", "P1_Pa", "P2_Pa")
    index = [header.index(n) for n in names] if all(n in header for n in names) else [0, 1, 2]
    values = _columns(rows, index, "--pressure")
    try:
        return identification.PressureRecord(values[:, 0], values[:, 1:])
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint="--pressure") from error


def _read_curvatures(path: Path) -> tuple[str, np.ndarray]:
    """``('fold', columns)`` for a ``cilia fold`` cycle, else ``('samples', time, q1, q2)``."""
    header, rows = _rows(path, "CURVATURES")
    if tuple(header[: len(_FOLD_COLUMNS)]) == _FOLD_COLUMNS:
        return "fold", _columns(rows, list(range(1, 8)), "CURVATURES")
    if tuple(header[: len(video.CSV_COLUMNS)]) == video.CSV_COLUMNS:
        try:
            data = video.read_curvatures(path)
        except ValueError as error:
            raise typer.BadParameter(str(error), param_hint="CURVATURES") from error
        return "samples", np.column_stack([data.time, data.q])
    if all(n in header for n in ("time_s", "q1_per_m", "q2_per_m")):
        index = [header.index(n) for n in ("time_s", "q1_per_m", "q2_per_m")]
        return "samples", _columns(rows, index, "CURVATURES")
    raise typer.BadParameter(
        "must be a curvature CSV of `cilia extract`, a cycle of `cilia fold`, or have "
        "time_s,q1_per_m,q2_per_m columns",
        param_hint="CURVATURES",
    )


def _fixed(items: list[str] | None, prior: CiliumParams) -> dict[str, float]:
    out: dict[str, float] = {}
    allowed = ", ".join(identification.PARAMETER_NAMES)
    for item in items or []:
        name, _, value = item.partition("=")
        name = name.strip()
        if name not in identification.PARAMETER_NAMES:
            raise typer.BadParameter(
                f"must be NAME=VALUE with NAME one of {allowed}, got {item!r}", param_hint="--fix"
            )
        if value.strip() == "prior":
            out[name] = _prior_value(prior, name)
            continue
        try:
            number = float(value)
        except ValueError:
            number = math.nan
        if not math.isfinite(number):
            raise typer.BadParameter(
                f"VALUE must be a finite number (SI units) or 'prior', got {item!r}",
                param_hint="--fix",
            )
        out[name] = number
    return out


def _prior_value(prior: CiliumParams, name: str) -> float:
    segment = int(name[-1]) - 1
    if name.startswith("k"):
        return prior.stiffness[segment]
    if name.startswith("a"):
        return prior.area[segment]
    return prior.damping[segment][("d0", "d2", "d4").index(name[:2])]


def _print(report: identification.IdentificationReport, output: Path | None) -> None:
    table = Table(title=f"Identified parameters ({report.formulation} formulation)")
    table.add_column("parameter")
    table.add_column("estimate", justify="right")
    table.add_column("std. error", justify="right")
    table.add_column("rel.", justify="right")
    table.add_column("source")
    sources = {f"a{i + 1}": report.scale_source[i] for i in range(2)}
    for name in identification.PARAMETER_NAMES:
        value = report.estimates[name]
        error = report.standard_errors[name]
        rel = f"{100 * error / abs(value):.2g}%" if value and math.isfinite(error) else "-"
        source = "fixed" if name in report.fixed else sources.get(name, "fit")
        table.add_row(name, f"{value:.5g}", f"{error:.3g}", rel, source)
    console.print(table)
    ratios = Table(title="Ratios the controller uses")
    ratios.add_column("ratio")
    ratios.add_column("estimate", justify="right")
    ratios.add_column("std. error", justify="right")
    ratios.add_column("rel.", justify="right")
    for name in identification.RATIO_NAMES:
        value = report.ratios[name]
        error = report.ratio_standard_errors[name]
        rel = f"{100 * error / abs(value):.2g}%" if value and math.isfinite(error) else "-"
        ratios.add_row(name, f"{value:.5g}", f"{error:.3g}", rel)
    console.print(ratios)
    quality = Table(title="Fit and validation", show_header=True)
    quality.add_column("measure")
    quality.add_column("segment 1", justify="right")
    quality.add_column("segment 2", justify="right")
    fit = report.fit
    quality.add_row("R² of the regression", *(f"{v:.4f}" for v in fit.r2))
    quality.add_row("residual RMS", *(f"{v:.3g}" for v in fit.residual_rms))
    quality.add_row("condition number", *(f"{v:.3g}" for v in fit.segment_condition_numbers))
    quality.add_row(
        "d(q) > 0 where measured", *("yes" if p else "NO" for p in report.damping_positive)
    )
    if report.coupling is not None:
        quality.add_row(
            "residual explained by coupling",
            *(f"{100 * v:.0f}%" for v in report.coupling.explained),
        )
    if report.validation is not None:
        v = report.validation
        quality.add_row("simulation RMS (1/m)", *(f"{x:.3g}" for x in v.rms))
        quality.add_row("simulation RMS / range", *(f"{100 * x:.2f}%" for x in v.relative_rms))
        quality.add_row("simulation R²", *(f"{x:.4f}" for x in v.r2))
    console.print(quality)
    console.print(f"derivatives: {report.data.method}; {report.data.rows} rows")
    for note in report.notes:
        console.print(f"- {note}")
    for problem in report.problems:
        console.print(f"[red]! {problem}[/]")
    if output is not None:
        console.print(f"wrote {output}")


def identify(
    curvatures: Annotated[
        Path,
        typer.Argument(
            metavar="CURVATURES",
            help="Curvature CSV: `cilia extract` frames, a `cilia fold` cycle, or "
            "time_s,q1_per_m,q2_per_m columns.",
            show_default=False,
        ),
    ],
    output: Annotated[
        Path, typer.Option("--output", "-o", help="Identified parameters (TOML) to write.")
    ] = Path("identified.toml"),
    pressure: Annotated[
        Path | None,
        typer.Option(help="Measured pressures CSV: time_s,P1_Pa,P2_Pa (s, Pa)."),
    ] = None,
    trapezoid: Annotated[
        str | None,
        typer.Option(
            help="The valves' wave PERIOD,RISE,HOLD,FALL: period in s, phases as fractions of "
            "it (e.g. 8,0.1,0.4,0.1)."
        ),
    ] = None,
    amplitude: Annotated[
        str, typer.Option(help="Trapezoid peak above baseline P1,P2 in Pa.")
    ] = "120e3,140e3",
    baseline: Annotated[str, typer.Option(help="Trapezoid rest pressure P1,P2 in Pa.")] = "0,0",
    delay: Annotated[
        float, typer.Option(help="Time of the first pressure rise in the CSV's time base (s).")
    ] = 0.0,
    config: Annotated[
        Path | None,
        typer.Option(
            help="Prior parameters (TOML): lengths, masses, inertias, pressure limits and the "
            "a_i used when only ratios are identified. Default: the shipped cilium."
        ),
    ] = None,
    formulation: Annotated[
        Formulation,
        typer.Option(help="ratio: P regressed on the terms (well conditioned); paper: eq. (3)."),
    ] = Formulation.ratio,
    fix: Annotated[
        list[str] | None,
        typer.Option(
            help="Hold a parameter: NAME=VALUE in SI units or NAME=prior, NAME one of "
            "k1,k2,d0_1,d0_2,d2_1,d2_2,d4_1,d4_2,a1,a2 (repeatable)."
        ),
    ] = None,
    estimate_scale: Annotated[
        bool, typer.Option(help="Ratio formulation: also estimate 1/a_i from the inertia term.")
    ] = False,
    derivatives: Annotated[
        Derivatives,
        typer.Option(help="fold: smooth periodic fit of the cycles; savgol: filtered samples."),
    ] = Derivatives.fold,
    period: Annotated[
        float | None,
        typer.Option(help="Fold period in s (> 0). Default: the trapezoid's, else estimated."),
    ] = None,
    t0: Annotated[
        float,
        typer.Option(help="Phase origin of the fold (s); for a `cilia fold` cycle, the one used."),
    ] = 0.0,
    order: Annotated[
        int | None,
        typer.Option(help="Fourier order of the fold (0 to 100). Default: cross-validated."),
    ] = None,
    window: Annotated[int, typer.Option(help="Savitzky-Golay window (odd, >= 3 samples).")] = 9,
    polyorder: Annotated[
        int, typer.Option(help="Savitzky-Golay polynomial order (2 to window - 1).")
    ] = 3,
    refine: Annotated[
        bool, typer.Option(help="Refine the ratios by output error (simulations; slower).")
    ] = False,
    validate: Annotated[
        bool, typer.Option(help="Simulate the identified model against the data.")
    ] = True,
    figure: Annotated[
        Path | None, typer.Option(help="Also draw the paper's Fig. 3 for this fit (PNG).")
    ] = None,
) -> None:
    """Fit k, d and a of the cilium's model (eq. 1-3) and show how well it explains the data."""
    if (pressure is None) == (trapezoid is None):
        raise typer.BadParameter(
            "give exactly one of --pressure (a CSV) and --trapezoid (the valves' wave)",
            param_hint="--pressure/--trapezoid",
        )
    if not math.isfinite(delay):
        raise typer.BadParameter(f"must be finite (s), got {delay!r}", param_hint="--delay")
    if not math.isfinite(t0):
        raise typer.BadParameter(f"must be finite (s), got {t0!r}", param_hint="--t0")
    if period is not None and not (math.isfinite(period) and period > 0.0):
        raise typer.BadParameter(
            f"must be finite and > 0 (s), got {period!r}", param_hint="--period"
        )
    if order is not None and not 0 <= order <= 100:
        raise typer.BadParameter(f"must be in [0, 100], got {order}", param_hint="--order")
    if window < 3 or window % 2 == 0:
        raise typer.BadParameter(
            f"must be an odd integer >= 3, got {window}", param_hint="--window"
        )
    if not 2 <= polyorder < window:
        raise typer.BadParameter(
            f"must be in [2, window - 1] = [2, {window - 1}], got {polyorder}",
            param_hint="--polyorder",
        )
    try:
        check_outputs(
            {"--output": output, "--figure": figure},
            {"CURVATURES": curvatures, "--pressure": pressure, "--config": config},
        )
    except OutputError as error:
        raise typer.BadParameter(str(error), param_hint="--output") from None
    for name, path in (("--output", output), ("--figure", figure)):
        if path is not None and path.is_dir():
            raise typer.BadParameter(
                f"{str(path)!r} is a folder; give a file name", param_hint=name
            )
    if config is None:
        prior = CiliumParams.default()
    else:
        try:
            prior = CiliumParams.load(config)
        except ValueError as error:
            raise typer.BadParameter(str(error), param_hint="--config") from error
    fixed = _fixed(fix, prior)
    source: identification.PressureRecord | Trapezoid
    if trapezoid is not None:
        parts = [p for p in trapezoid.split(",") if p.strip()]
        try:
            shape = [float(p) for p in parts]
        except ValueError:
            shape = []
        if len(shape) != 4 or not all(math.isfinite(v) for v in shape) or shape[0] <= 0.0:
            raise typer.BadParameter(
                f"must be PERIOD,RISE,HOLD,FALL with period > 0 (s) and fractions of it, "
                f"got {trapezoid!r}",
                param_hint="--trapezoid",
            )
        peaks = _pair(amplitude, "--amplitude", "two pressures P1,P2 in Pa")
        rests = _pair(baseline, "--baseline", "two pressures P1,P2 in Pa")
        try:
            source = Trapezoid(
                amplitude=peaks,
                period=shape[0],
                rise=shape[1],
                hold=shape[2],
                fall=shape[3],
                baseline=rests,
                delay=delay,
            )
        except ValueError as error:
            raise typer.BadParameter(str(error), param_hint="--trapezoid") from error
    else:
        assert pressure is not None
        source = _read_pressure(pressure)

    kind, columns = _read_curvatures(curvatures)
    try:
        if kind == "fold":
            data = identification.IdentificationData.from_derivatives(
                t0 + columns[:, 0],
                columns[:, 1:3],
                columns[:, 3:5],
                columns[:, 5:7],
                source,
                method=f"given by the fold cycle {curvatures.name}",
            )
        else:
            data = identification.identification_data(
                columns[:, 0],
                columns[:, 1:3],
                source,
                derivatives=derivatives.value,
                period=period,
                t0=t0,
                order=order,
                window=window,
                polyorder=polyorder,
            )
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint="CURVATURES") from error
    try:
        with warnings.catch_warnings():
            # Printed with the report's problems instead.
            warnings.simplefilter("ignore", identification.IdentificationWarning)
            report = identification.identify(
                data,
                prior,
                formulation=formulation.value,
                fixed=fixed,
                estimate_scale=estimate_scale,
                validate=validate,
                refine=refine,
            )
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint="CURVATURES") from error
    written = report.save_toml(output) if report.params is not None else None
    if figure is not None:
        from cilia.figures_identify import plot_identification  # matplotlib is slow to load

        plot_identification(report, figure)
    _print(report, written)
    if written is None:
        console.print("[red]no parameter file written: the identified model is not valid[/]")
        raise typer.Exit(code=1)


app.command("identify")(identify)
