"""The ``cilia`` command-line tool.

Every command writes into an output folder (files written atomically; on failure the partial
record and the error are written too) and prints a summary. ``cilia --help`` lists commands.
"""

from __future__ import annotations

import json
import math
from enum import Enum
from pathlib import Path

import typer
from rich.console import Console
from rich.table import Table

import cilia
from cilia._io import atomic_open
from cilia.cli_args import positive as _positive

app = typer.Typer(
    name="cilia",
    help="A robotic brain for soft pneumatic artificial cilia: simulate, track, extract, "
    "identify and reproduce the paper's study.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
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
    try:
        return cilia.CiliumParams.load(path)
    except ValueError as e:
        raise typer.BadParameter(str(e), param_hint=name) from None


def _write_outputs(
    out: Path, result: cilia.SimulationResult, fmt: Format, desired, title: str, extra: dict
) -> list[Path]:
    from cilia import plots

    out.mkdir(parents=True, exist_ok=True)
    files = [
        result.save_csv(out / "run.csv") if fmt is Format.csv else result.save_npz(out / "run.npz")
    ]
    fig = plots.run_summary(result, desired, title=title)
    files.append(plots.save_figure(fig, out / "run.png"))
    summary = {"metrics": result.metrics.to_dict() if result.metrics else None, **extra}
    with atomic_open(out / "metrics.json", "w") as f:
        json.dump(summary, f, indent=2, default=float)
    files.append(out / "metrics.json")
    return files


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
        console.print(f"[red]simulation stopped:[/] {e}")
        raise typer.Exit(1) from None
    except ValueError as e:
        console.print(f"[red]error:[/] {e}")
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
    plant = _load_params(config, "--config")
    ctl_model = _load_params(model, "--model") if model else plant
    path = cilia.TipLoop.design(ctl_model.length, frequency).with_area_ratio(area_scale)
    controller = cilia.Controller(ctl_model, path, law.value)
    mode = (
        timing.value
        if timing is not Timing.auto
        else ("continuous" if law is Law.paper else "sampled")
    )
    control_period = None
    if mode == "sampled":
        steps = max(1, round(1.0 / control_rate / dt))
        control_period = steps * dt
    start = [1.35 / ctl_model.length[0], 0.8 / ctl_model.length[1], 0.0, 0.0]
    _run(
        output,
        fmt,
        f"Closed loop ({law.value} law, {mode}), {frequency} cycle/s, area x{area_scale}",
        {"frequency": frequency, "area_scale": area_scale, "law": law.value, "timing": mode},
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

    if video is not None and not video.exists():
        raise typer.BadParameter(f"{video} does not exist", param_hint="--video")
    prior = _load_params(config, "--config") if config else None
    settings = StudySettings.quick() if quick else StudySettings()
    settings = replace(settings, seed=seed)
    try:
        index = run_study(output, settings=settings, video=video, config=prior)
    except ValueError as e:
        console.print(f"[red]error:[/] {e}")
        raise typer.Exit(2) from None
    res = results_json(index)
    control = res.get("control", {})
    for s in control.get("statements", []):
        style = {"note": "green", "warning": "yellow", "failure": "red"}[s["kind"]]
        console.print(f"[{style}]•[/] {s['text']}")
    console.print(f"\nreport: [bold]{index}[/]")


def _register_stage_commands() -> None:
    """The pipeline's other stages (video, identification) as commands of this tool."""
    from cilia import cli_identify, cli_video

    for sub in (cli_video.app, cli_identify.app):
        for command in sub.registered_commands:
            app.registered_commands.append(command)


_register_stage_commands()


def main() -> None:
    """Entry point of the ``cilia`` script."""
    app()


if __name__ == "__main__":
    main()
