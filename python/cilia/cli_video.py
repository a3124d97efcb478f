"""Command line for the vision pipeline: ``extract``, ``render``, ``fold`` and ``track-video``.

Each command is a plain function calling the library (:mod:`cilia.video`, :mod:`cilia.render`,
:mod:`cilia.fold`), so that the main ``cilia`` CLI can register it with
``main_app.command()(extract)`` or mount the whole sub-application with
``main_app.add_typer(cli_video.app)``. Bad input is reported as ``typer.BadParameter`` naming
the argument and its allowed range (exit code 2, no traceback).
"""

from __future__ import annotations

import csv
import math
from collections.abc import Iterator, Sequence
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
from cilia.vision import reader as video_reader
from cilia.vision.extraction import _refined, _Rows
from cilia.vision.tracker import Tracker

__all__ = ["MAX_FRAMES", "app", "extract", "fold", "render", "track_video"]

MAX_FRAMES = 1_000_000
"""Most frames ``cilia render`` writes (11 hours at 25 fps): a bound on its time and memory."""

REFINE_FRAMES = 100
"""Frames ``cilia track-video`` refines the base pose on (``extract``'s ``refine_frames``)."""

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


# The calibration and measurement options extract and track-video share: one definition each.
ScaleOption = Annotated[
    float | None,
    typer.Option(
        help="Pixels per metre (> 0). Default: from the known length in the reference frame."
    ),
]
BaseOption = Annotated[
    str | None,
    typer.Option(help="Base position U,V in pixels (V down). Default: found at the holder."),
]
DirectionOption = Annotated[
    float | None,
    typer.Option(
        help="Base tangent's image angle in degrees, counter-clockwise from +U on screen (90 = up)."
    ),
]
MirrorOption = Annotated[
    bool,
    typer.Option(
        help="Model +x (where q > 0 bends) is counter-clockwise from the base tangent on screen."
    ),
]
RoiOption = Annotated[
    str | None, typer.Option(help="Region X,Y,WIDTH,HEIGHT in pixels to analyse.")
]
LengthsOption = Annotated[
    str, typer.Option(help="Segment lengths L1,L2 in metres, base segment first.")
]
DiameterOption = Annotated[float, typer.Option(help="Cilium diameter in metres (> 0).")]
TipOption = Annotated[Tip, typer.Option(help="Tip shape.")]
# The default threshold follows the backlight (ExtractionSettings(illumination="uneven")).
ThresholdOption = Annotated[
    int | None,
    typer.Option(
        help="Fixed grey threshold in [0, 255] (cilium at or below). Default: adaptive, "
        "following the backlight."
    ),
]
MotionBlurOption = Annotated[
    bool,
    typer.Option(
        help="Measure a motion-blurred frame (a long exposure of a fast beat) from its "
        "exposure-averaged darkness when its outline is smeared; --no-motion-blur flags it."
    ),
]
MethodOption = Annotated[
    Method,
    typer.Option(help="pose: curvature with the base pose known; hyper: free circle fit."),
]
ReferenceFrameOption = Annotated[
    int,
    typer.Option(help="Index (>= 0) of a frame with the cilium straight, to calibrate from."),
]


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


def _calibration_hints(
    scale: float | None,
    base: str | None,
    direction: float | None,
    roi: str | None,
    lengths: str,
    diameter: float,
    threshold: int | None,
    reference_frame: int,
) -> tuple[tuple[float, ...] | None, tuple[int, ...] | None, tuple[float, float]]:
    """The calibration options of ``extract`` and ``track-video``, checked: the base ``(u, v)``,
    the ROI box and the segment lengths (a ``BadParameter`` naming the option otherwise)."""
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
    return base_uv, box, segment_lengths


def _given_calibration(
    scale: float | None,
    base_uv: tuple[float, ...] | None,
    direction: float | None,
    lengths: tuple[float, float],
    diameter: float,
    mirror: bool,
    tip: Tip,
    box: tuple[int, ...] | None,
) -> video.Calibration | None:
    """The calibration the options give outright (scale, base and direction), else ``None``."""
    if scale is None or base_uv is None or direction is None:
        return None
    return video.Calibration(
        scale=scale,
        base=(base_uv[0], base_uv[1]),
        direction=direction,
        lengths=lengths,
        diameter=diameter,
        mirror=mirror,
        tip=tip.value,
        roi=box,
    )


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
    scale: ScaleOption = None,
    base: BaseOption = None,
    direction: DirectionOption = None,
    mirror: MirrorOption = False,
    roi: RoiOption = None,
    lengths: LengthsOption = "3e-3,5e-3",
    diameter: DiameterOption = 1e-3,
    tip: TipOption = Tip.round,
    threshold: ThresholdOption = None,
    method: MethodOption = Method.pose,
    motion_blur: MotionBlurOption = True,
    reference_frame: ReferenceFrameOption = 0,
    refine: Annotated[
        bool,
        typer.Option(help="Refine the base pose on the first 100 frames before the run."),
    ] = True,
    workers: Annotated[
        int | None,
        typer.Option(
            help="Processes decoding and measuring (>= 1). Default: one per core for videos "
            "of 1000 frames or more."
        ),
    ] = None,
    progress: Annotated[bool, typer.Option(help="Show a progress bar with the frame rate.")] = True,
) -> None:
    """Measure the curvatures (q1, q2) of both segments in every frame of a video.

    Exit code 0 when every frame was measured, 3 when some were not (flagged rows, or the file
    ended early: every row is still written), 1 when none was, 2 for bad options."""
    if workers is not None and workers < 1:
        raise typer.BadParameter(f"must be >= 1, got {workers}", param_hint="--workers")
    if not video_path.is_file():
        raise typer.BadParameter(f"{str(video_path)!r} is not a file", param_hint="VIDEO")
    _distinct({"--output": output}, {"VIDEO": video_path})
    base_uv, box, segment_lengths = _calibration_hints(
        scale, base, direction, roi, lengths, diameter, threshold, reference_frame
    )
    settings = video.ExtractionSettings(
        threshold=threshold, method=method.value, motion_blur=motion_blur
    )
    calibration = _given_calibration(
        scale, base_uv, direction, segment_lengths, diameter, mirror, tip, box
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
            refine=refine,
            workers=workers,
            progress=progress,
        )
    except ValueError as error:
        raise typer.BadParameter(str(error), param_hint="VIDEO") from error
    typer.echo(str(result.summary))
    if result.summary.measured == 0:
        typer.echo("no frame could be measured", err=True)
        raise typer.Exit(code=1)
    if result.summary.failed > 0 or result.summary.fault is not None:
        # Partial: the rows are all written (flagged), the code says not every frame is there.
        typer.echo(
            f"partial: {result.summary.failed} of {result.summary.frames} rows without both "
            "curvatures (their flags and the hints above say why)",
            err=True,
        )
        raise typer.Exit(code=3)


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
    exposure: Annotated[
        float,
        typer.Option(
            help="Exposure time in seconds, in [0, 1 / --fps]: each frame integrates the "
            "motion over it (motion blur; the built-in trajectory only). 0: instantaneous."
        ),
    ] = 0.0,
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
    if not (math.isfinite(exposure) and 0.0 <= exposure <= (1.0 + 1e-9) / fps):
        raise typer.BadParameter(
            f"must be in [0, 1 / --fps] = [0, {1.0 / fps:.6g}] (s), got {exposure!r}",
            param_hint="--exposure",
        )
    if exposure > 0.0 and csv_path is not None:
        raise typer.BadParameter(
            "motion blur needs the curvatures between frames: use the built-in trajectory "
            "(no --csv) or --exposure 0",
            param_hint="--exposure",
        )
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

        def trajectory(at: np.ndarray) -> np.ndarray:
            return rendering.realistic_trajectory(at, schedule, bending=(sign * 1.92, sign * 1.92))

        q = trajectory(times)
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
            output,
            q,
            fps=fps,
            scene=scene,
            schedule=schedule,
            audio=audio.value,
            seed=seed,
            exposure=exposure,
            trajectory=trajectory if exposure > 0.0 else None,
            subframes=16,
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


class _StreamRows(_Rows):
    """``extract``'s CSV writer (same columns, same atomic move into place) that keeps no rows
    in memory: a live run may last for hours."""

    def add(self, index: int, time: float, measurement: video.FrameMeasurement) -> None:
        super().add(index, time, measurement)
        # _Rows flushes the file every `flush_every` rows (counted in memory): then forget them.
        if len(self.rows) >= self.flush_every:
            self.rows.clear()


_BARS = "▁▂▃▄▅▆▇█"


def _sparkline(values: Sequence[float]) -> str:
    """Unicode bars of ``values`` between their least and largest finite value (``·`` for NaN)."""
    data = np.asarray(values, dtype=float)
    finite = np.isfinite(data)
    if not finite.any():
        return "·" * data.size
    low, high = float(data[finite].min()), float(data[finite].max())
    span = high - low if high > low else 1.0
    steps = len(_BARS) - 1
    return "".join(
        _BARS[round((v - low) / span * steps)] if math.isfinite(v) else "·" for v in data
    )


def _live_view(stats, last, recent: Sequence[Sequence[float]], elapsed: float, source: str):
    """The live panel: current q, recent values, measured fraction, latency, drops."""
    from rich.table import Table  # imported here: only interactive runs draw

    table = Table(title=f"cilia track-video: {source}", show_header=False, box=None)
    table.add_column(justify="right", style="bold")
    table.add_column(justify="right")
    table.add_column()
    history = np.asarray(recent, dtype=float).reshape(-1, 2)
    for k in range(2):
        value = float(last.q[k]) if last is not None else math.nan
        text = f"{value:+9.1f} 1/m" if math.isfinite(value) else "      --- 1/m"
        table.add_row(f"q{k + 1}", text, _sparkline(history[:, k]))
    if last is None:
        table.add_row("frame", "---", "waiting for the first frame")
    else:
        flags = last.flags.names() if last.flags else "ok"
        table.add_row("frame", f"{last.time:.3f} s", f"number {last.frame_index}: {flags}")
    fraction = stats.measured_fraction
    table.add_row(
        "measured",
        f"{fraction:6.1%}" if math.isfinite(fraction) else "   ---",
        f"{stats.measured}/{stats.frames}, {stats.dropped} dropped, "
        f"{stats.frames / elapsed if elapsed > 0 else 0.0:.1f} fps",
    )
    table.add_row(
        "latency",
        f"{1e3 * stats.latency_median:6.2f} ms",
        f"median, p99 {1e3 * stats.latency_p99:.2f} ms",
    )
    table.add_row(
        "window",
        f"{stats.analysed_fraction:6.0%}" if math.isfinite(stats.analysed_fraction) else "   ---",
        f"of the pixels; {stats.windowed} windowed, {stats.fallbacks} fallbacks",
    )
    return table


def _first_frames(source) -> Iterator[tuple[int, np.ndarray]]:
    """Frames ``(number, image)`` of a video file (a Path: opened and closed here) or of an
    opened capture (its frames are consumed), for the calibration."""
    if isinstance(source, Path):
        reader = video_reader.VideoFrames(source)
        try:
            for number, _, image in reader:
                yield number, image.copy()
        finally:
            reader.close()
        return
    number = 0
    while True:
        ok, image = source.read()
        if not ok or image is None:
            return
        yield number, image
        number += 1


def _calibrate(
    source,
    calibration: video.Calibration | None,
    refine: bool,
    reference_frame: int,
    settings: video.ExtractionSettings,
    hint: str,
    **hints,
) -> tuple[video.Calibration, object | None]:
    """The calibration as ``extract`` makes it: estimated from frame ``reference_frame`` unless
    given, then (``refine``) its base pose refined on the first frames (every other one of
    extract's ``refine_frames``); the refinement or ``None``."""
    frames = _first_frames(source)
    buffered: list[np.ndarray] = []
    try:
        if calibration is None:
            number = -1
            for number, image in frames:
                buffered.append(image)
                if number >= reference_frame:
                    break
            if number < reference_frame:
                raise typer.BadParameter(
                    f"is {reference_frame}, beyond the {len(buffered)} frames the source delivered",
                    param_hint="--reference-frame",
                )
            try:
                calibration = video.estimate_calibration(buffered[-1], settings=settings, **hints)
            except ValueError as error:
                raise typer.BadParameter(str(error), param_hint=hint) from error
        refinement = None
        if refine:
            for _, image in frames:
                buffered.append(image)
                if len(buffered) >= REFINE_FRAMES:
                    break
            calibration, refinement = _refined(buffered[::2], calibration, settings)
    finally:
        frames.close()
    return calibration, refinement


def track_video(
    video_path: Annotated[
        Path | None,
        typer.Argument(
            metavar="VIDEO",
            help="Video file of the cilium (any format FFmpeg reads); or give --camera.",
            show_default=False,
        ),
    ] = None,
    camera: Annotated[
        int | None,
        typer.Option(help="Index (>= 0) of a camera to track live instead of a file."),
    ] = None,
    output: Annotated[
        Path | None,
        typer.Option(
            "--output", "-o", help="CSV of curvatures per frame to write (the columns of extract)."
        ),
    ] = None,
    max_frames: Annotated[
        int | None, typer.Option(help="Stop after this many frames (>= 1).")
    ] = None,
    realtime: Annotated[
        bool,
        typer.Option(
            help="Play VIDEO at its frame rate and measure only the newest frame, counting the "
            "skipped ones as dropped (a camera always runs so)."
        ),
    ] = False,
    live: Annotated[
        bool, typer.Option(help="Show the curvatures live in the terminal (rich).")
    ] = True,
    search_margin: Annotated[
        float | None,
        typer.Option(
            help="Largest motion between frames that the analysis window covers, in pixels "
            "(>= 0). Default: a tenth of the cilium's length."
        ),
    ] = None,
    scale: ScaleOption = None,
    base: BaseOption = None,
    direction: DirectionOption = None,
    mirror: MirrorOption = False,
    roi: RoiOption = None,
    lengths: LengthsOption = "3e-3,5e-3",
    diameter: DiameterOption = 1e-3,
    tip: TipOption = Tip.round,
    threshold: ThresholdOption = None,
    method: MethodOption = Method.pose,
    motion_blur: MotionBlurOption = True,
    reference_frame: ReferenceFrameOption = 0,
    refine: Annotated[
        bool,
        typer.Option(
            help=f"Refine the base pose on the first {REFINE_FRAMES} frames before tracking, as "
            "extract does (kept only if it fits the centrelines better; a camera's first "
            "frames go to it before the live view starts)."
        ),
    ] = True,
) -> None:
    """Track the curvatures (q1, q2) of a video or a live camera, shown as they are measured.

    Exit code 0 when every frame was measured, 3 when some frames failed or the video stopped
    early (a decoding fault, or Ctrl-C on a file: the rows so far are then kept in
    <stem>.partial.csv), 1 when no frame could be measured. Ctrl-C ends a camera run normally.
    The --output CSV has extract's columns; in real time (a camera, or --realtime) it has a row
    per measured frame and none for a dropped one.
    """
    import cv2  # imported here: OpenCV's camera access is only needed by this command

    if (video_path is None) == (camera is None):
        raise typer.BadParameter(
            "give either a VIDEO file or --camera N, not both"
            if video_path is not None
            else "give a VIDEO file or --camera N",
            param_hint="VIDEO/--camera",
        )
    if video_path is not None and not video_path.is_file():
        raise typer.BadParameter(f"{str(video_path)!r} is not a file", param_hint="VIDEO")
    if camera is not None and camera < 0:
        raise typer.BadParameter(f"must be >= 0, got {camera}", param_hint="--camera")
    if max_frames is not None and max_frames < 1:
        raise typer.BadParameter(f"must be >= 1, got {max_frames}", param_hint="--max-frames")
    if search_margin is not None and not (math.isfinite(search_margin) and search_margin >= 0):
        raise typer.BadParameter(
            f"must be finite and >= 0 (px), got {search_margin!r}", param_hint="--search-margin"
        )
    _distinct({"--output": output}, {"VIDEO": video_path})
    base_uv, box, segment_lengths = _calibration_hints(
        scale, base, direction, roi, lengths, diameter, threshold, reference_frame
    )
    settings = video.ExtractionSettings(
        threshold=threshold, method=method.value, motion_blur=motion_blur
    )
    hint = "VIDEO" if video_path is not None else "--camera"
    capture = None
    if camera is not None:
        capture = cv2.VideoCapture(camera)
        if not capture.isOpened():
            capture.release()
            raise typer.BadParameter(f"camera {camera} cannot be opened", param_hint="--camera")
    try:
        try:
            calibration, refinement = _calibrate(
                video_path if video_path is not None else capture,
                _given_calibration(
                    scale, base_uv, direction, segment_lengths, diameter, mirror, tip, box
                ),
                refine,
                reference_frame,
                settings,
                hint,
                lengths=segment_lengths,
                diameter=diameter,
                tip=tip.value,
                scale=scale,
                base=base_uv,
                direction=direction,
                mirror=mirror,
                roi=box,
            )
        except ValueError as error:  # an unreadable file
            raise typer.BadParameter(str(error), param_hint=hint) from error
        if refinement is not None:
            typer.echo(str(refinement))
        tracker = Tracker(calibration, settings, search_margin=search_margin)
        try:
            frames = tracker.stream(
                video_path if video_path is not None else capture,
                realtime=realtime or camera is not None,
                max_frames=max_frames,
            )
        except ValueError as error:
            raise typer.BadParameter(str(error), param_hint=hint) from error
        interrupted = _show(
            frames, tracker, output, live, str(video_path) if video_path else f"camera {camera}"
        )
    finally:
        if capture is not None:
            capture.release()
    stats = tracker.stats
    stopped_early = stats.fault is not None or (interrupted and camera is None)
    if stats.measured == 0:
        typer.echo("no frame could be measured", err=True)
        raise typer.Exit(code=1)
    if stats.failed > 0 or stopped_early:
        raise typer.Exit(code=3)


def _show(frames, tracker: Tracker, output: Path | None, live: bool, source: str) -> bool:
    """Run the stream, drawing it live and writing its rows; whether Ctrl-C stopped it."""
    import time
    from collections import deque

    from rich.console import Console
    from rich.live import Live

    rows = _StreamRows(output) if output is not None else None
    recent: deque[tuple[float, float]] = deque(maxlen=36)
    started = time.perf_counter()
    last = None
    drawn = -math.inf
    interrupted = False
    complete = False
    view = Live(console=Console(), auto_refresh=False) if live else None
    try:
        if view is not None:
            view.start()
        try:
            for tracked in frames:
                last = tracked
                recent.append((float(tracked.q[0]), float(tracked.q[1])))
                if rows is not None:
                    rows.add(tracked.frame_index, tracked.time, tracked.measurement)
                now = time.perf_counter()
                if view is not None and now - drawn >= 0.1:  # at most 10 redraws a second
                    view.update(
                        _live_view(tracker.stats, last, recent, now - started, source),
                        refresh=True,
                    )
                    drawn = now
        except KeyboardInterrupt:
            interrupted = True
        finally:
            frames.close()
        if view is not None:
            view.update(
                _live_view(tracker.stats, last, recent, time.perf_counter() - started, source),
                refresh=True,
            )
        # A camera run ends with Ctrl-C: its CSV is complete. A file's is partial.
        complete = not interrupted or source.startswith("camera ")
    finally:
        if view is not None:
            view.stop()
            if not view.console.is_terminal:
                view.console.line()  # a terminal's Live ends its last line itself
        written = rows.finish(complete) if rows is not None else None
    typer.echo(str(tracker.stats))
    if interrupted:
        typer.echo("  interrupted" + (": partial results kept" if not complete else ""))
    if written is not None:
        typer.echo(f"  written to {written}")
    return interrupted


app.command("extract")(extract)
app.command("render")(render)
app.command("fold")(fold)
app.command("track-video")(track_video)
