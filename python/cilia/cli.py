"""The ``cilia`` command-line tool.

Every command writes into an output folder (files written atomically; on failure the partial
record and the error are written too) and prints a summary. ``cilia --help`` lists commands.
"""

from __future__ import annotations

import csv
import functools
import json
import math
import os
from enum import Enum
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

import cilia
from cilia._io import (
    OutputError,
    check_output_folder,
    check_outputs,
    raise_on_sigterm,
    write_folder,
)
from cilia.cli_args import positive as _positive

app = typer.Typer(
    name="cilia",
    help="A robotic brain for soft pneumatic artificial cilia: simulate, track, extract, "
    "identify and reproduce the paper's study.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    # Plain click errors: the message on one "Error: ..." line, never wrapped into a box.
    rich_markup_mode=None,
)
console = Console()


class Format(str, Enum):
    csv = "csv"
    npz = "npz"


class Law(str, Enum):
    paper = "paper"
    robust = "robust"


class Timing(str, Enum):
    auto = "auto"
    sampled = "sampled"
    continuous = "continuous"


def _load_params(path: Path | None, name: str) -> cilia.CiliumParams:
    if path is None:
        return cilia.CiliumParams.default()
    _check_input(path, name)
    try:
        return cilia.CiliumParams.load(path)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint=name) from None


def _check_input(path: Path, name: str) -> None:
    if not path.is_file():
        what = "is a folder" if path.is_dir() else "does not exist"
        raise typer.BadParameter(f"{str(path)!r} {what}; give a file", param_hint=name)


def _write_outputs(
    out: Path, result: cilia.SimulationResult, fmt: Format, desired, title: str, extra: dict
) -> list[Path]:
    """The run's record, figure and metrics as a cilia output folder (see ``cilia._io``)."""
    from cilia import plots

    record = (
        ("run.csv", result.csv_bytes()) if fmt is Format.csv else ("run.npz", result.npz_bytes())
    )
    summary = {"metrics": result.metrics.to_dict() if result.metrics else None, **extra}
    files = {
        record[0]: record[1],
        "run.png": plots.figure_bytes(plots.run_summary(result, desired, title=title)),
        "metrics.json": json.dumps(summary, indent=2, default=float).encode("utf-8"),
    }
    write_folder(out, files, kind="run")
    return [out / name for name in files]


def _print_metrics(m: cilia.Metrics, title: str) -> None:
    t = Table(title=title, show_header=True)
    t.add_column("measure")
    t.add_column("value", justify="right")
    t.add_row("swept area (mm²)", f"{m.swept_area * 1e6:.4f}")
    if m.area_ratio is not None:
        t.add_row("swept / desired area", f"{m.area_ratio:.4f}")
    if m.tracking_rms is not None:
        t.add_row(
            "tip error RMS / max (µm)", f"{m.tracking_rms * 1e6:.2f} / {m.tracking_max * 1e6:.2f}"
        )
    if m.convergence_time is not None:
        t.add_row("convergence time (s)", f"{m.convergence_time:.3f}")
    t.add_row("mean pressure (kPa)", " / ".join(f"{p / 1e3:.1f}" for p in m.mean_pressure))
    t.add_row("RMS pressure (kPa)", " / ".join(f"{p / 1e3:.1f}" for p in m.rms_pressure))
    t.add_row("peak pressure (kPa)", " / ".join(f"{p / 1e3:.1f}" for p in m.peak_pressure))
    t.add_row("time saturated", " / ".join(f"{100 * s:.1f}%" for s in m.saturation_fraction))
    console.print(t)


def _check_folder(out: Path, inputs: dict[str, Path | None]) -> None:
    """Refuses a bad output folder before any work (one line, exit code 2)."""
    try:
        check_output_folder(out)
        check_outputs({"--output": out}, inputs, folders=("--output",))
    except OutputError as e:
        raise typer.BadParameter(str(e), param_hint="--output") from None


def _run(out: Path, fmt: Format, title: str, extra: dict, desired, **kwargs) -> None:
    try:
        result = cilia.simulate(progress=True, **kwargs)
    except cilia.SimulationError as e:
        partial = getattr(e, "partial", None)
        if isinstance(partial, cilia.SimulationResult) and partial.time.size > 1:
            files = _write_outputs(
                out, partial, fmt, desired, title + " (stopped early)", {**extra, "error": str(e)}
            )
            console.print(f"[yellow]partial record written to {files[0]}[/]")
        typer.echo(f"Error: simulation stopped: {_one_line(str(e))}", err=True)
        raise typer.Exit(1) from None
    except ValueError as e:
        typer.echo(f"Error: {_one_line(str(e))}", err=True)
        raise typer.Exit(2) from None
    files = _write_outputs(out, result, fmt, desired, title, extra)
    if result.metrics:
        _print_metrics(result.metrics, title)
    console.print("wrote " + ", ".join(str(f) for f in files))


@app.command()
def simulate(
    output: Path = typer.Option(Path("cilia-simulate"), "--output", "-o", help="Output folder."),
    config: Path | None = typer.Option(
        None, "--config", help="Cilium parameters (TOML); default: the shipped cilium."
    ),
    period: float = typer.Option(8.0, help="Trapezoid period (s)."),
    cycles: float = typer.Option(3.0, help="Number of periods to simulate."),
    amplitude: tuple[float, float] = typer.Option(
        (120e3, 140e3), help="Peak pressures, base and tip (Pa)."
    ),
    rise: float = typer.Option(0.1, help="Rise time as a fraction of the period."),
    hold: float = typer.Option(0.4, help="Hold time as a fraction of the period."),
    fall: float = typer.Option(0.1, help="Fall time as a fraction of the period."),
    dt: float = typer.Option(5e-5, help="RK4 step (s)."),
    record_period: float = typer.Option(1e-3, help="Recording period (s), a multiple of dt."),
    fmt: Format = typer.Option(Format.csv, "--format", help="Format of the recorded arrays."),
) -> None:
    """Open loop: the paper's trapezoidal pressure wave on both segments (Sec. II-B)."""
    _positive(period, "--period", "s")
    _positive(cycles, "--cycles", "periods")
    _positive(dt, "--dt", "s")
    _check_folder(output, {"--config": config})
    plant = _load_params(config, "--config")
    try:
        wave = cilia.Trapezoid(amplitude=amplitude, period=period, rise=rise, hold=hold, fall=fall)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="--rise/--hold/--fall/--period") from None
    design = cilia.TipLoop.design(plant.length, 1.0 / period)
    _run(
        output,
        fmt,
        "Open loop, trapezoidal pressure",
        {"period": period, "amplitude": list(amplitude), "design_area": design.area},
        design,
        plant=plant,
        duration=cycles * period,
        dt=dt,
        pressure=wave,
        record_period=record_period,
    )


@app.command()
def track(
    frequency: float = typer.Option(0.5, help="Beat frequency (cycles/s)."),
    area_scale: float = typer.Option(
        1.0, help="Desired loop area relative to the design loop (the paper's larger loop is 1.1)."
    ),
    law: Law = typer.Option(
        Law.robust,
        help="Pressure law: the paper's computed torque (eq. 5) or the robust feed-forward + PI.",
    ),
    timing: Timing = typer.Option(
        Timing.auto,
        help="Controller timing; auto = continuous for the paper's law, sampled otherwise.",
    ),
    control_rate: float = typer.Option(1000.0, help="Sampled controller rate (Hz)."),
    adapt: bool = typer.Option(
        False,
        "--adapt/--no-adapt",
        help="Adapt the model's k/a and d/a online (recursive least squares; default settings).",
    ),
    cycles: float = typer.Option(5.0, help="Number of beats to simulate."),
    output: Path = typer.Option(Path("cilia-track"), "--output", "-o", help="Output folder."),
    config: Path | None = typer.Option(
        None, "--config", help="Plant parameters (TOML); default: the shipped cilium."
    ),
    model: Path | None = typer.Option(
        None, "--model", help="Controller model (TOML); default: the plant's parameters."
    ),
    dt: float = typer.Option(5e-5, help="RK4 step (s)."),
    valve_lag: float = typer.Option(0.0, help="First-order valve time constant (s)."),
    record_period: float = typer.Option(1e-3, help="Recording period (s), a multiple of dt."),
    fmt: Format = typer.Option(Format.csv, "--format", help="Format of the recorded arrays."),
) -> None:
    """Closed loop: track the design loop with the model-based controller (Sec. III)."""
    _positive(frequency, "--frequency", "cycles/s")
    _positive(area_scale, "--area-scale", "ratio")
    _positive(control_rate, "--control-rate", "Hz")
    _positive(cycles, "--cycles", "beats")
    _positive(dt, "--dt", "s")
    if not (math.isfinite(valve_lag) and valve_lag >= 0):
        raise typer.BadParameter("must be finite and >= 0 (s)", param_hint="--valve-lag")
    _check_folder(output, {"--config": config, "--model": model})
    plant = _load_params(config, "--config")
    ctl_model = _load_params(model, "--model") if model else plant
    # The design loop fitted inside the controller model's reach at this frequency; a larger
    # --area-scale than the reach allows is refused with the largest feasible one.
    try:
        path = cilia.TipLoop.design(ctl_model, frequency).with_area_ratio(area_scale)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint="--area-scale/--frequency") from None
    mode = (
        timing.value
        if timing is not Timing.auto
        else ("continuous" if law is Law.paper else "sampled")
    )
    control_period = None
    if mode == "sampled":
        # The reference integrates at most 0.128 s between updates; a rate above 1/dt is
        # not a sampled controller.
        slowest, fastest = 1.0 / 0.128, 1.0 / dt
        if not slowest <= control_rate <= fastest * (1 + 1e-9):
            raise typer.BadParameter(
                f"must be in [{slowest:g}, {fastest:g}] Hz (8 Hz to 1/--dt), got {control_rate:g}",
                param_hint="--control-rate",
            )
        steps = max(1, round(1.0 / control_rate / dt))
        control_period = steps * dt
    controller = cilia.Controller(
        ctl_model, path, law.value, control_period=control_period or 1e-3, adapt=adapt
    )
    # Start at rest where the loop starts (its curvatures at phase 0).
    start = [*path.start_curvature, 0.0, 0.0]
    _run(
        output,
        fmt,
        f"Closed loop ({law.value} law{', adaptive' if adapt else ''}, {mode}), {frequency} "
        f"cycle/s, area x{area_scale}",
        {
            "frequency": frequency,
            "area_scale": area_scale,
            "law": law.value,
            "timing": mode,
            "adapt": adapt,
        },
        path,
        plant=plant,
        duration=cycles / frequency,
        dt=dt,
        controller=controller,
        timing=mode,
        control_period=control_period,
        valve_time_constant=valve_lag,
        record_period=record_period,
        x0=start,
    )


@app.command()
def reproduce(
    output: Path = typer.Option(Path("cilia-report"), "--output", "-o", help="Report folder."),
    quick: bool = typer.Option(
        False, "--quick", help="A smaller study (3 filmed cycles, 3 frequencies, 8 plants)."
    ),
    video: Path | None = typer.Option(
        None,
        "--video",
        help="Your own recording (trapezoidal drive, valve clicks in its audio); "
        "default: a synthetic experiment.",
    ),
    config: Path | None = typer.Option(
        None,
        "--config",
        help="Prior parameters (TOML): lengths, masses, inertias, pressure limits, nominal areas.",
    ),
    seed: int = typer.Option(
        0, help="Seed of the rendered video's noise and the Monte Carlo study."
    ),
) -> None:
    """The paper's whole study: film, extract, sync, fold, identify, control, robustness.

    Writes an HTML report with figures (PNG, SVG) and tables (CSV, JSON) into --output.
    """
    from dataclasses import replace

    from cilia.reproduce import StudySettings, results_json
    from cilia.reproduce import reproduce as run_study

    if video is not None:
        _check_input(video, "--video")
    prior = _load_params(config, "--config") if config else None
    settings = StudySettings.quick() if quick else StudySettings()
    settings = replace(settings, seed=seed)
    try:
        index = run_study(output, settings=settings, video=video, config=prior)
    except ValueError as e:
        typer.echo(f"Error: {_one_line(str(e))}", err=True)
        raise typer.Exit(2) from None
    res = results_json(index)
    control = res.get("control", {})
    for s in control.get("statements", []):
        style = {"note": "green", "warning": "yellow", "failure": "red"}[s["kind"]]
        console.print(f"[{style}]•[/] {s['text']}")
    console.print(f"\nreport: [bold]{index}[/]")


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


# Typer's exits and usage errors (typer ships its own copy of click's exception classes).
_PASS_THROUGH = (
    typer.Exit,
    typer.Abort,
    *(c for c in typer.BadParameter.__mro__ if c.__name__ == "ClickException"),
)


def _guard(callback):
    """Wraps a command so that any error is one line on stderr and exit code 2, never a
    traceback (set ``CILIA_TRACEBACK=1`` to see one). Typer's own exits, usage errors and
    interrupts pass through."""

    @functools.wraps(callback)
    def run(*args, **kwargs):
        try:
            return callback(*args, **kwargs)
        except _PASS_THROUGH:
            raise
        except MemoryError:
            message = "not enough memory for this request; ask for less (shorter, coarser)"
        except (OSError, ValueError, csv.Error, RuntimeError) as e:
            if os.environ.get("CILIA_TRACEBACK"):
                raise
            # OSError names the file; UnicodeDecodeError (a ValueError) a binary input.
            if isinstance(e, UnicodeDecodeError):
                message = f"an input is not a text file ({e.reason} at byte {e.start})"
            else:
                message = str(e) or type(e).__name__
        except Exception as e:
            if os.environ.get("CILIA_TRACEBACK"):
                raise
            message = (
                f"internal error ({type(e).__name__}: {e}); set CILIA_TRACEBACK=1 to see where"
            )
        typer.echo(f"Error: {_one_line(message)}", err=True)
        raise typer.Exit(2)

    return run


def _register_stage_commands() -> None:
    """The pipeline's other stages (video, identification) as commands of this tool, and every
    command guarded by :func:`_guard`."""
    from cilia import cli_identify, cli_sweep, cli_video

    for sub in (cli_video.app, cli_identify.app, cli_sweep.app):
        for command in sub.registered_commands:
            app.registered_commands.append(command)
    for command in app.registered_commands:
        command.callback = _guard(command.callback)


_register_stage_commands()


def main() -> None:
    """Entry point of the ``cilia`` script: SIGTERM runs the same clean-up as Ctrl-C."""
    raise_on_sigterm()
    app()


if __name__ == "__main__":
    main()
