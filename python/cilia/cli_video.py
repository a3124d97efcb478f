"""Command line for the vision pipeline: ``extract``, ``render`` and ``fold``.

Each command is a plain function calling the library (:mod:`cilia.video`, :mod:`cilia.render`,
:mod:`cilia.fold`), so that the main ``cilia`` CLI can register it with
``main_app.command()(extract)`` or mount the whole sub-application with
``main_app.add_typer(cli_video.app)``. Bad input is reported as ``typer.BadParameter`` naming
the argument and its allowed range (exit code 2, no traceback).
"""

from __future__ import annotations

import csv
import math
from enum import Enum
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from cilia import fold as folding
from cilia import render as rendering
from cilia import video
from cilia._io import OutputError, atomic_open, check_outputs, read_csv_rows
from cilia.cli_args import numbers as _numbers
from cilia.cli_args import positive as _positive
from cilia.simulation import Trapezoid

__all__ = ["MAX_FRAMES", "app", "extract", "fold", "render"]

MAX_FRAMES = 1_000_000
"""Most frames ``cilia render`` writes (11 hours at 25 fps): a bound on its time and memory."""

app = typer.Typer(
    help="Video of a cilium -> segment curvatures -> one smooth cycle (paper Sec. II-B).",
    no_args_is_help=True,
)


class Tip(str, Enum):
    """Tip shapes."""

    round = "round"
    flat = "flat"


class Method(str, Enum):
    """Per-segment fits."""

    pose = "pose"
    hyper = "hyper"


class Audio(str, Enum):
    """Where valve clicks go."""

    none = "none"
    wav = "wav"
    mux = "mux"


def _lengths(text: str) -> tuple[float, float]:
    values = _numbers(
        text, 2, "--lengths", "two segment lengths L1,L2 > 0 in metres (e.g. 3e-3,5e-3)"
    )
    assert values is not None
    if min(values) <= 0.0:
        raise typer.BadParameter(
            f"must be two lengths > 0 (m), got {text!r}", param_hint="--lengths"
        )
    return (values[0], values[1])


def extract(
    video_path: Annotated[
        Path,
        typer.Argument(
            metavar="VIDEO",
            help="Video file of the cilium (any format FFmpeg reads).",
            show_default=False,
        ),
    ],
    output: Annotated[
        Path, typer.Option("--output", "-o", help="CSV of curvatures per frame to write.")
    ] = Path("curvatures.csv"),
    scale: Annotated[
        float | None,
        typer.Option(
            help="Pixels per metre (> 0). Default: from the known length in the reference frame."
        ),
    ] = None,
    base: Annotated[
        str | None,
        typer.Option(help="Base position U,V in pixels (V down). Default: found at the holder."),
    ] = None,
    direction: Annotated[
        float | None,
        typer.Option(
            help="Base tangent's image angle in degrees, counter-clockwise from +U on screen "
            "(90 = up)."
        ),
    ] = None,
    mirror: Annotated[
        bool,
        typer.Option(
            help="Model +x (where q > 0 bends) is counter-clockwise from the base tangent on "
            "screen."
        ),
    ] = False,
    roi: Annotated[
        str | None, typer.Option(help="Region X,Y,WIDTH,HEIGHT in pixels to analyse.")
    ] = None,
    lengths: Annotated[
        str, typer.Option(help="Segment lengths L1,L2 in metres, base segment first.")
    ] = "3e-3,5e-3",
    diameter: Annotated[float, typer.Option(help="Cilium diameter in metres (> 0).")] = 1e-3,
    tip: Annotated[Tip, typer.Option(help="Tip shape.")] = Tip.round,
    threshold: Annotated[
        int | None,
        typer.Option(
            help="Fixed grey threshold in [0, 255] (cilium at or below). Default: Otsu per frame."
        ),
    ] = None,
    method: Annotated[
        Method,
        typer.Option(help="pose: curvature with the base pose known; hyper: free circle fit."),
    ] = (Method.pose),
    reference_frame: Annotated[
        int,
        typer.Option(help="Index (>= 0) of a frame with the cilium straight, to calibrate from."),
    ] = 0,
    progress: Annotated[bool, typer.Option(help="Show a progress bar with the frame rate.")] = True,
) -> None:
    """Measure the curvatures (q1, q2) of both segments in every frame of a video."""
    if not video_path.is_file():
        raise typer.BadParameter(f"{str(video_path)!r} is not a file", param_hint="VIDEO")
    _distinct({"--output": output}, {"VIDEO": video_path})
    _positive(scale, "--scale", "px/m")
    _positive(diameter, "--diameter", "m")
    base_uv = _numbers(base, 2, "--base", "two pixel coordinates U,V")
    roi_box = _numbers(roi, 4, "--roi", "four integers X,Y,WIDTH,HEIGHT")
    if roi_box is not None and (
        any(v != int(v) for v in roi_box) or min(roi_box[2:]) < 8 or min(roi_box[:2]) < 0
    ):
        raise typer.BadParameter(
            "must be integers with X, Y >= 0 and WIDTH, HEIGHT >= 8", param_hint="--roi"
        )
    if direction is not None and not math.isfinite(direction):
        raise typer.BadParameter(
            f"must be a finite angle in degrees, got {direction!r}", param_hint="--direction"
        )
    if threshold is not None and not 0 <= threshold <= 255:
        raise typer.BadParameter(f"must be in [0, 255], got {threshold}", param_hint="--threshold")
    if reference_frame < 0:
        raise typer.BadParameter(
            f"must be >= 0, got {reference_frame}", param_hint="--reference-frame"
        )
    segment_lengths = _lengths(lengths)
    box = tuple(int(v) for v in roi_box) if roi_box is not None else None
    settings = video.ExtractionSettings(threshold=threshold, method=method.value)
    calibration = None
    if scale is not None and base_uv is not None and direction is not None:
        calibration = video.Calibration(
            scale=scale,
            base=(base_uv[0], base_uv[1]),
            direction=direction,
            lengths=segment_lengths,
            diameter=diameter,
            mirror=mirror,
            tip=tip.value,
            roi=box,
        )
    try:
        result = video.extract(
            video_path,
            output,
            calibration,
            settings=settings,
            reference_frame=reference_frame,
            lengths=segment_lengths,
            diameter=diameter,
            tip=tip.value,
            scale=scale,
            base=base_uv,
            direction=direction,
            mirror=mirror,
            roi=box,
            progress=progress,
        )
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint="VIDEO") from error
    typer.echo(str(result.summary))
    if result.summary.measured == 0:
        typer.echo("no frame could be measured", err=True)
        raise typer.Exit(code=1)


def _read_q(path: Path) -> np.ndarray:
    """q from a curvature CSV of ``extract`` or a plain two-column CSV (1/m, with a header)."""
    try:
        rows = read_csv_rows(path)
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint="--csv") from None
    if len(rows) < 2:
        raise typer.BadParameter("needs a header and at least one row", param_hint="--csv")
    header = [h.strip() for h in rows[0]]
    try:
        if "q1_per_m" in header and "q2_per_m" in header:
            i, j = header.index("q1_per_m"), header.index("q2_per_m")
        else:
            i, j = 0, 1
        q = np.array([[float(r[i]), float(r[j])] for r in rows[1:]])
    except (ValueError, IndexError) as error:
        raise typer.BadParameter(
            "rows must hold two curvatures (1/m), columns q1_per_m,q2_per_m or the first two: "
            f"{error}",
            param_hint="--csv",
        ) from error
    if not np.any(np.all(np.isfinite(q), axis=1)):
        raise typer.BadParameter(
            f"no row of {str(path)!r} has two finite curvatures: nothing to render",
            param_hint="--csv",
        )
    return q


def _distinct(outputs: dict[str, Path | None], inputs: dict[str, Path | None]) -> None:
    """Refuses an output that is an input (or another output), or a folder (one line, exit 2)."""
    for name, path in outputs.items():
        if path is not None and path.is_dir():
            raise typer.BadParameter(
                f"{str(path)!r} is a folder; give a file name", param_hint=name
            )
    try:
        check_outputs(outputs, inputs)
    except OutputError as error:
        raise typer.BadParameter(str(error), param_hint=next(iter(outputs))) from None


def render(
    output: Annotated[
        Path,
        typer.Argument(
            help="Video to write: .mp4 (MPEG-4), .avi (MJPEG) or .mkv (FFV1, lossless)."
        ),
    ],
    csv_path: Annotated[
        Path | None,
        typer.Option(
            "--csv",
            help="Curvatures per frame (q1_per_m,q2_per_m columns, 1/m). "
            "Default: the built-in trajectory.",
        ),
    ] = None,
    cycles: Annotated[int, typer.Option(help="Cycles of the built-in trajectory (>= 1).")] = 6,
    period: Annotated[float, typer.Option(help="Pressure period in seconds (> 0).")] = 8.0,
    delay: Annotated[
        float, typer.Option(help="Video time of the first pressure rise in seconds (>= 0).")
    ] = 0.5,
    fps: Annotated[float, typer.Option(help="Frame rate in Hz (> 0).")] = 25.0,
    size: Annotated[
        str, typer.Option(help="Frame size WIDTHxHEIGHT in pixels (each >= 16).")
    ] = "640x480",
    scale: Annotated[float, typer.Option(help="Pixels per metre (> 0).")] = 36e3,
    base: Annotated[
        str | None, typer.Option(help="Base position U,V in pixels. Default: below the centre.")
    ] = None,
    direction: Annotated[
        float, typer.Option(help="Base tangent's image angle in degrees (90 = up).")
    ] = 90.0,
    mirror: Annotated[bool, typer.Option(help="Mirror the model's +x on screen.")] = False,
    negative: Annotated[
        bool, typer.Option(help="Bend the built-in trajectory toward -x (q < 0).")
    ] = False,
    noise: Annotated[
        float, typer.Option(help="Sensor noise standard deviation in grey levels (>= 0).")
    ] = 4.0,
    blur: Annotated[
        float, typer.Option(help="Optical blur standard deviation in pixels (>= 0).")
    ] = 1.0,
    audio: Annotated[
        Audio, typer.Option(help="Valve clicks: none, a WAV beside the video, or muxed into it.")
    ] = Audio.wav,
    truth: Annotated[
        Path | None,
        typer.Option(help="Also write the ground truth (time_s,q1_per_m,q2_per_m) here."),
    ] = None,
    seed: Annotated[int, typer.Option(help="Noise seed.")] = 0,
) -> None:
    """Render a ground-truth video of a PCC cilium (a demo, or a test of `extract`)."""
    _positive(period, "--period", "s")
    _positive(fps, "--fps", "Hz")
    _positive(scale, "--scale", "px/m")
    if cycles < 1:
        raise typer.BadParameter(f"must be >= 1, got {cycles}", param_hint="--cycles")
    if not (math.isfinite(delay) and delay >= 0.0):
        raise typer.BadParameter(
            f"must be finite and >= 0 (s), got {delay!r}", param_hint="--delay"
        )
    if not (math.isfinite(noise) and noise >= 0.0):
        raise typer.BadParameter(f"must be >= 0 (grey levels), got {noise!r}", param_hint="--noise")
    if not (math.isfinite(blur) and blur >= 0.0):
        raise typer.BadParameter(f"must be >= 0 (px), got {blur!r}", param_hint="--blur")
    dims = _numbers(size, 2, "--size", "WIDTHxHEIGHT in pixels, e.g. 640x480")
    assert dims is not None
    if any(v != int(v) or v < 16 for v in dims):
        raise typer.BadParameter(f"must be two integers >= 16, got {size!r}", param_hint="--size")
    if output.suffix.lower() not in (".mp4", ".avi", ".mkv", ".mov"):
        raise typer.BadParameter("must end in .mp4, .avi, .mkv or .mov", param_hint="OUTPUT")
    base_uv = _numbers(base, 2, "--base", "two pixel coordinates U,V")
    wav = Path(str(output) + ".wav") if audio is Audio.wav else None
    _distinct({"OUTPUT": output, "--truth": truth, "clicks WAV": wav}, {"--csv": csv_path})
    schedule = Trapezoid(period=period, delay=delay, cycles=cycles)
    if csv_path is not None:
        q = _read_q(csv_path)
    else:
        count = round((delay + cycles * period) * fps)
        if count > MAX_FRAMES:
            raise typer.BadParameter(
                f"(--delay + --cycles x --period) x --fps = {count:.3g} frames; at most "
                f"{MAX_FRAMES} are rendered: fewer cycles or a lower frame rate",
                param_hint="--cycles/--fps",
            )
        times = np.arange(count) / fps
        sign = -1.0 if negative else 1.0
        q = rendering.realistic_trajectory(times, schedule, bending=(sign * 1.92, sign * 1.92))
    try:
        scene = rendering.Scene(
            size=(int(dims[0]), int(dims[1])),
            scale=scale,
            base=base_uv,
            direction=direction,
            mirror=mirror,
            noise=noise,
            blur=blur,
        )
        result = rendering.render_video(
            output, q, fps=fps, scene=scene, schedule=schedule, audio=audio.value, seed=seed
        )
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint="OUTPUT") from error
    if truth is not None:
        with atomic_open(truth, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow(["time_s", "q1_per_m", "q2_per_m"])
            for t, (q1, q2) in zip(result.times, result.q, strict=True):
                writer.writerow([f"{t:.6f}", f"{q1:.6g}", f"{q2:.6g}"])
    calibration = result.calibration
    typer.echo(
        f"wrote {len(result.times)} frames to {result.path}"
        + (f", clicks to {result.audio_path}" if result.audio_path else "")
        + f"\ncalibration: --scale {calibration.scale:g}"
        f" --base {calibration.base[0]:g},{calibration.base[1]:g}"
        f" --direction {calibration.direction:g}" + (" --mirror" if calibration.mirror else "")
    )


def fold(
    curvatures: Annotated[
        Path, typer.Argument(help="Curvature CSV written by `extract`.", show_default=False)
    ],
    output: Annotated[
        Path, typer.Option("--output", "-o", help="CSV of the fitted cycle to write.")
    ] = Path("cycle.csv"),
    period: Annotated[
        float | None,
        typer.Option(help="Period in seconds (> 0). Default: estimated from the data."),
    ] = None,
    t0: Annotated[
        float, typer.Option(help="Time of phase 0 in seconds, e.g. the first pressure rise.")
    ] = 0.0,
    order: Annotated[
        int | None,
        typer.Option(help="Fourier order (0 to 100). Default: chosen by cross-validation."),
    ] = None,
    points: Annotated[
        int, typer.Option(help="Points of the output phase grid (8 to 100000).")
    ] = 200,
    figure: Annotated[
        Path | None, typer.Option(help="Also draw the folded data and fit to this PNG.")
    ] = None,
) -> None:
    """Fold the cycles of a curvature CSV into one smooth cycle with q, q' and q''."""
    if not curvatures.is_file():
        raise typer.BadParameter(f"{str(curvatures)!r} is not a file", param_hint="CURVATURES")
    _positive(period, "--period", "s")
    if order is not None and not 0 <= order <= 100:
        raise typer.BadParameter(f"must be in [0, 100], got {order}", param_hint="--order")
    if not 8 <= points <= 100000:
        raise typer.BadParameter(f"must be in [8, 100000], got {points}", param_hint="--points")
    if not math.isfinite(t0):
        raise typer.BadParameter(f"must be finite (s), got {t0!r}", param_hint="--t0")
    _distinct({"--output": output, "--figure": figure}, {"CURVATURES": curvatures})
    try:
        data = video.read_curvatures(curvatures)
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint="CURVATURES") from error
    try:
        fit = folding.fold(data.time, data.q, period=period, t0=t0, order=order, grid=points)
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint="CURVATURES") from error
    with atomic_open(output, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(
            [
                "phase",
                "time_s",
                "q1_per_m",
                "q2_per_m",
                "dq1_per_m_s",
                "dq2_per_m_s",
                "ddq1_per_m_s2",
                "ddq2_per_m_s2",
            ]
        )
        for k in range(fit.phase.size):
            writer.writerow(
                [f"{fit.phase[k]:.6f}", f"{fit.time[k]:.6f}"]
                + [f"{v:.6g}" for v in (*fit.q[k], *fit.dq[k], *fit.ddq[k])]
            )
    if figure is not None:
        from cilia.figures_video import plot_folded  # imported here: matplotlib is slow to load

        plot_folded(fit, data.time, data.q, figure)
    residuals = ", ".join(f"{r:.3g}" for r in fit.residual_std)
    outliers = tuple(int(o) for o in fit.outliers)
    typer.echo(
        f"period {fit.period:.4f} s, orders {fit.orders}, residual RMS {residuals} 1/m, "
        f"outliers {outliers}"
        f"\nwrote {fit.phase.size} points to {output}"
    )


app.command("extract")(extract)
app.command("render")(render)
app.command("fold")(fold)
