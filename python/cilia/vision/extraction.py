"""The extraction run over many frames: rows streamed to an atomically written CSV, a summary,
partial results kept on interruption."""

from __future__ import annotations

import csv
import math
import os
import time as _time
from collections.abc import Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from cilia._io import read_csv_rows
from cilia.vision.calibration import Calibration, estimate_calibration
from cilia.vision.flags import FrameFlag
from cilia.vision.measurement import (
    FrameMeasurement,
    failed_measurement,
    measure_frame,
    measure_one,
)
from cilia.vision.parallel import ParallelMeasurements
from cilia.vision.reader import VideoFrames
from cilia.vision.refine import BaseRefinement, refine_base
from cilia.vision.settings import ExtractionSettings

CSV_COLUMNS = (
    "frame",
    "time_s",
    "q1_per_m",
    "q2_per_m",
    "rms1_m",
    "rms2_m",
    "points1",
    "points2",
    "length_ratio",
    "flags",
)


FAILURE_HINTS = {
    "LOW_CONTRAST": "no dark cilium on a bright background there; check the lighting, or give "
    "a fixed threshold (--threshold / ExtractionSettings.threshold)",
    "NO_CONTOUR": "nothing dark near the calibrated base; check --base and --direction",
    "OFF_BASE": "the dark region at the base does not stand on it; check --base and "
    "--direction, or calibrate again from a straight frame (--reference-frame)",
    "BORDER": "the cilium reaches the edge of the image or of --roi; widen --roi or the view",
    "NO_TIP": "no tip found; check --tip and --diameter",
    "LENGTH": "the outline's length is not L1 + L2, nor is the summed darkness's; check "
    "--lengths and --scale",
    "FEW_POINTS": "too little centreline per segment; check --lengths",
    "POOR_FIT": "the centreline is far from two arcs (something overlaps the cilium, or it is "
    "not piecewise constant curvature); ExtractionSettings.max_residual sets the tolerance",
    "DECODE_ERROR": "the file is damaged there (frames that could not be decoded) or ends early; "
    "every other row is kept",
    "ERROR": "the measurement raised; the messages follow",
    "SMEARED": "motion blur that the darkness could not measure (a particle on the smear, or "
    "the smear leaving the view); shorten the exposure or clear the fluid",
}
"""For each :class:`FrameFlag`, the likely cause and the option that would fix it (printed by
:class:`ExtractionSummary` and ``cilia extract``)."""


@dataclass
class ExtractionSummary:
    """What a run measured and what failed.

    The run fills it in as it goes; ``str()`` gives a report with a hint per failure (the
    likely cause and the option that would fix it).

    Parameters
    ----------
    frames : int, optional
        Rows written (one per decoded frame, plus one for a decoding fault). Default 0.
    measured : int, optional
        Rows with both curvatures. Default 0.
    failures : dict of str to int, optional
        Rows per flag name (a row may count under several). Default empty.
    fault : str or None, optional
        Why reading stopped early (corrupt or truncated file), if it did. Default ``None``.
    expected_frames : int or None, optional
        Frames announced by the container. Default ``None``.
    elapsed : float, optional [s]
        Wall time. Default 0.
    output : Path or None, optional
        The CSV written (the ``.partial.csv`` one after an interruption). Default ``None``.
    interrupted : bool, optional
        Whether the run stopped on an exception or KeyboardInterrupt. Default ``False``.
    errors : list of str, optional
        The first ten messages of measurements that raised (rows flagged ``ERROR``). Default
        empty.
    refinement : BaseRefinement or None, optional
        The base pose refined before the run, if it was (:func:`extract` with ``refine``).
        Default ``None``.
    smeared : int, optional
        Measured rows of motion-blurred frames, measured from their darkness
        (:attr:`FrameMeasurement.smeared`; counted during a run, 0 for a summary read back
        from a CSV). Default 0.
    """

    frames: int = 0
    measured: int = 0
    failures: dict[str, int] = field(default_factory=dict)
    fault: str | None = None
    expected_frames: int | None = None
    elapsed: float = 0.0
    output: Path | None = None
    interrupted: bool = False
    errors: list[str] = field(default_factory=list)
    refinement: BaseRefinement | None = None
    smeared: int = 0

    @property
    def failed(self) -> int:
        """Rows without both curvatures.

        An int: ``frames - measured``.
        """
        return self.frames - self.measured

    @property
    def rate(self) -> float:
        """Frames per second of wall time.

        A float [1/s]: ``frames / elapsed``; NaN before any time has elapsed.
        """
        return self.frames / self.elapsed if self.elapsed > 0 else math.nan

    def __str__(self) -> str:
        lines = [f"{self.measured}/{self.frames} frames measured, {self.failed} failed"]
        if self.smeared:
            lines.append(
                f"  {self.smeared} of them motion-blurred, measured from their darkness "
                "(cilia.vision.smear)"
            )
        for name, count in sorted(self.failures.items()):
            share = count / self.frames if self.frames else 0.0
            hint = FAILURE_HINTS.get(name)
            lines.append(f"  {name}: {count} ({share:.1%})" + (f": {hint}" if hint else ""))
        lines += [f"  error in {message}" for message in self.errors]
        if self.fault:
            lines.append(f"  stopped early: {self.fault}")
        if self.interrupted:
            lines.append("  interrupted: partial results kept")
        if self.refinement is not None:
            lines.append(f"  {self.refinement}")
        if self.output is not None:
            lines.append(f"  written to {self.output}")
        return "\n".join(lines)


@dataclass
class ExtractionResult:
    """Curvatures per frame, with the calibration used and a summary.

    Parameters
    ----------
    frame : ndarray of int, shape (N,) [-]
        Frame index of each row.
    time : ndarray, shape (N,) [s]
        Frame time.
    q : ndarray, shape (N, 2) [1/m]
        Curvatures ``(q1, q2)``; NaN where not measured.
    rms : ndarray, shape (N, 2) [m]
        Fit residuals: RMS distance of each segment's centerline to its arc.
    points : ndarray of int, shape (N, 2) [-]
        Centerline points per segment.
    length_ratio : ndarray, shape (N,) [-]
        Measured over calibrated centerline length.
    flags : ndarray of int, shape (N,) [-]
        :class:`FrameFlag` values.
    calibration : Calibration or None
        The calibration the frames were measured with; ``None`` when read back from a CSV
        (:func:`read_curvatures`).
    summary : ExtractionSummary
        What the run measured and what failed.
    """

    frame: NDArray[np.int64]
    time: NDArray[np.float64]
    q: NDArray[np.float64]
    rms: NDArray[np.float64]
    points: NDArray[np.int64]
    length_ratio: NDArray[np.float64]
    flags: NDArray[np.int64]
    calibration: Calibration | None
    summary: ExtractionSummary

    @property
    def ok(self) -> NDArray[np.bool_]:
        """Rows with both curvatures.

        A boolean ndarray of shape (N,): ``True`` where both curvatures are finite.
        """
        return np.all(np.isfinite(self.q), axis=1)


class _Rows:
    """Collects rows in memory and streams them to a temporary CSV beside the output."""

    def __init__(self, output: Path | None, flush_every: int = 25) -> None:
        self.output = output
        self.rows: list[tuple] = []
        self.flush_every = flush_every
        self.handle = None
        self.temporary: Path | None = None
        if output is not None:
            output.parent.mkdir(parents=True, exist_ok=True)
            self.temporary = output.with_name(f".{output.name}.{os.getpid()}.tmp")
            self.handle = open(self.temporary, "w", newline="")  # noqa: SIM115 - closed in finish
            self.writer = csv.writer(self.handle)
            self.writer.writerow(CSV_COLUMNS)

    def add(self, index: int, time: float, measurement: FrameMeasurement) -> None:
        row = (
            index,
            time,
            float(measurement.q[0]),
            float(measurement.q[1]),
            float(measurement.rms[0]),
            float(measurement.rms[1]),
            measurement.points[0],
            measurement.points[1],
            measurement.length_ratio,
            int(measurement.flags),
        )
        self.rows.append(row)
        if self.handle is not None:
            self.writer.writerow(
                [
                    index,
                    f"{time:.6f}",
                    *(f"{v:.6g}" for v in row[2:6]),
                    row[6],
                    row[7],
                    f"{row[8]:.6g}",
                    measurement.flags.names(),
                ]
            )
            if len(self.rows) % self.flush_every == 0:
                self.handle.flush()

    def finish(self, complete: bool) -> Path | None:
        """Close the file; move it into place, or to ``<stem>.partial<suffix>`` if incomplete."""
        if self.handle is None or self.output is None or self.temporary is None:
            return None
        self.handle.close()
        target = (
            self.output
            if complete
            else self.output.with_name(f"{self.output.stem}.partial{self.output.suffix}")
        )
        # os.replace is atomic on one filesystem: readers see the old file or the whole new one.
        os.replace(self.temporary, target)
        return target

    def result(
        self, calibration: Calibration | None, summary: ExtractionSummary
    ) -> ExtractionResult:
        columns = list(zip(*self.rows, strict=True)) if self.rows else [[] for _ in CSV_COLUMNS]
        return ExtractionResult(
            frame=np.asarray(columns[0], dtype=np.int64),
            time=np.asarray(columns[1], dtype=float),
            q=np.asarray(np.stack([columns[2], columns[3]], axis=1), dtype=float).reshape(-1, 2),
            rms=np.asarray(np.stack([columns[4], columns[5]], axis=1), dtype=float).reshape(-1, 2),
            points=np.asarray(np.stack([columns[6], columns[7]], axis=1), dtype=np.int64).reshape(
                -1, 2
            ),
            length_ratio=np.asarray(columns[8], dtype=float),
            flags=np.asarray(columns[9], dtype=np.int64),
            calibration=calibration,
            summary=summary,
        )


class _Progress:
    """A rich progress bar with frames per second, or nothing."""

    def __init__(self, enabled: bool, total: int | None, description: str) -> None:
        self.progress = None
        if not enabled:
            return
        from rich.progress import (  # imported here: only interactive runs draw a bar
            BarColumn,
            MofNCompleteColumn,
            Progress,
            ProgressColumn,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )
        from rich.text import Text

        class _Rate(ProgressColumn):
            def render(self, task) -> Text:
                speed = task.finished_speed or task.speed
                return Text(f"{speed:6.0f} fps" if speed else "    ? fps")

        self.progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            _Rate(),
            TimeElapsedColumn(),
            TimeRemainingColumn(),
        )
        self.progress.start()
        self.task = self.progress.add_task(description, total=total)

    def advance(self) -> None:
        if self.progress is not None:
            self.progress.advance(self.task)

    def close(self) -> None:
        if self.progress is not None:
            self.progress.stop()


def _measured(
    frames: Iterable[tuple[int, float, NDArray]],
    calibration: Calibration,
    settings: ExtractionSettings,
) -> Iterator[tuple[int, float, FrameMeasurement, str | None]]:
    """The serial run's rows: each frame measured as it is decoded."""
    for index, time, image in frames:
        measurement, error = measure_one(index, image, calibration, settings)
        yield index, time, measurement, error


def _run(
    measured: Iterable[tuple[int, float, FrameMeasurement, str | None]],
    calibration: Calibration,
    settings: ExtractionSettings,
    output: Path | None,
    progress: bool,
    total: int | None,
    fault: callable | None = None,
    fps: float = math.nan,
    expected: int | None = None,
    refinement: BaseRefinement | None = None,
) -> ExtractionResult:
    rows = _Rows(output)
    summary = ExtractionSummary(expected_frames=expected, refinement=refinement)
    bar = _Progress(progress, total, "extracting")
    started = _time.perf_counter()
    complete = False
    try:
        last = -1
        for index, time, measurement, error in measured:
            if error is not None and len(summary.errors) < 10:
                summary.errors.append(error)
            # Frames a damaged file lost between two decoded ones: a flagged row each, so that
            # every frame of the video has its row and the run says it was partial.
            for lost in range(last + 1, index):
                lost_time = time - (index - lost) / fps if fps > 0 else math.nan
                rows.add(lost, lost_time, failed_measurement(FrameFlag.DECODE_ERROR))
                summary.frames += 1
                summary.failures["DECODE_ERROR"] = summary.failures.get("DECODE_ERROR", 0) + 1
            last = max(last, index)
            rows.add(index, time, measurement)
            summary.frames += 1
            if measurement.ok:
                summary.measured += 1
                summary.smeared += int(measurement.smeared)
            for flag in FrameFlag:
                if flag and flag in measurement.flags:
                    summary.failures[flag.name] = summary.failures.get(flag.name, 0) + 1
            bar.advance()
        summary.fault = fault() if fault is not None else None
        if summary.fault is not None:
            # One flagged row where the data ends, so that the CSV itself says so.
            index = rows.rows[-1][0] + 1 if rows.rows else 0
            time = rows.rows[-1][1] + 1.0 / fps if rows.rows and fps > 0 else math.nan
            rows.add(index, time, failed_measurement(FrameFlag.DECODE_ERROR))
            summary.frames += 1
            summary.failures["DECODE_ERROR"] = summary.failures.get("DECODE_ERROR", 0) + 1
        complete = True
    finally:
        bar.close()
        summary.elapsed = _time.perf_counter() - started
        summary.interrupted = not complete
        summary.output = rows.finish(complete)
    return rows.result(calibration, summary)


def extract_frames(
    frames: Iterable[NDArray],
    calibration: Calibration,
    *,
    fps: float,
    settings: ExtractionSettings | None = None,
    output: str | Path | None = None,
    progress: bool = False,
) -> ExtractionResult:
    """Measure every frame of an in-memory sequence (see :func:`extract`).

    Parameters
    ----------
    frames : iterable of ndarray [grey level]
        Grey (H, W) or BGR (H, W, 3) images.
    calibration : Calibration
        Scale, base pose and geometry the frames are measured with.
    fps : float [Hz]
        Frame rate, > 0: frame ``i`` is at ``i / fps``.
    settings : ExtractionSettings, optional
        Per-frame tuning; defaults when omitted.
    output : str or Path, optional
        CSV to stream rows to (as :func:`extract`); none is written when omitted.
    progress : bool, optional
        Draw a progress bar. Default ``False``.

    Returns
    -------
    ExtractionResult
        One row per frame, with ``calibration`` and the run's summary.

    Raises
    ------
    ValueError
        If ``fps`` is not finite and > 0.
    """
    if not (math.isfinite(fps) and fps > 0.0):
        raise ValueError(f"fps must be finite and > 0 (Hz), got {fps!r}")
    total = len(frames) if hasattr(frames, "__len__") else None
    settings = settings or ExtractionSettings()
    numbered = ((i, i / fps, frame) for i, frame in enumerate(frames))
    return _run(
        _measured(numbered, calibration, settings),
        calibration,
        settings,
        Path(output) if output is not None else None,
        progress,
        total,
        fps=fps,
    )


def extract(
    video: str | Path,
    output: str | Path | None = None,
    calibration: Calibration | None = None,
    *,
    settings: ExtractionSettings | None = None,
    reference_frame: int = 0,
    lengths: Sequence[float] = (3e-3, 5e-3),
    diameter: float = 1e-3,
    tip: str = "round",
    scale: float | None = None,
    base: Sequence[float] | None = None,
    direction: float | None = None,
    mirror: bool = False,
    roi: tuple[int, int, int, int] | None = None,
    refine: bool = True,
    refine_frames: int = 100,
    workers: int | None = None,
    progress: bool = False,
) -> ExtractionResult:
    """Curvatures ``(q1, q2)`` of every frame of a video (paper Sec. II-B, DESIGN.md §8).

    Rows ``frame, time_s, q1_per_m, q2_per_m, rms1_m, rms2_m, points1, points2, length_ratio,
    flags`` are streamed to a temporary file beside ``output`` and moved into place when the run
    ends (atomically). If the run is interrupted (an exception, KeyboardInterrupt) the rows so
    far are kept in ``<stem>.partial<suffix>`` and the exception propagates. A frame that
    cannot be measured gets NaN and flags, never an exception; a file that stops decoding keeps
    the rows before the fault, ends with a ``DECODE_ERROR`` row and says so in the summary.

    Parameters
    ----------
    video : str or Path
        Any file PyAV (FFmpeg) reads.
    output : str or Path, optional
        CSV file to write.
    calibration : Calibration, optional
        Scale and base pose. When omitted it is estimated (:func:`estimate_calibration`) from
        frame ``reference_frame``, which must show the cilium straight, using the hints
        ``lengths``, ``diameter``, ``tip``, ``scale``, ``base``, ``direction``, ``mirror``,
        ``roi`` (ignored when a calibration is given).
    settings : ExtractionSettings, optional
        Per-frame tuning; defaults when omitted.
    reference_frame : int, optional
        Index of the straight frame to calibrate from, >= 0. Default 0.
    lengths : sequence of float, optional [m]
        Calibration hint: ``(L1, L2)``. Default ``(3e-3, 5e-3)``.
    diameter : float, optional [m]
        Calibration hint: the cilium's diameter. Default 1e-3.
    tip : {"round", "flat"}, optional
        Calibration hint: the tip shape. Default ``"round"``.
    scale : float, optional [px/m]
        Calibration hint: pixels per metre, if known (else from the length).
    base : sequence of float, optional [px]
        Calibration hint: base position ``(u, v)``, if known (else from the holder).
    direction : float, optional [deg]
        Calibration hint: the base tangent's image angle, counter-clockwise from +u on screen,
        if known.
    mirror : bool, optional
        Calibration hint: see :class:`Calibration`. Default ``False``.
    roi : tuple of int, optional
        Calibration hint: ``(x, y, width, height)`` to analyse, in pixels.
    refine : bool, optional
        Refine the base pose on the video's first ``refine_frames`` frames before the run
        (:func:`cilia.vision.refine.refine_base`): a 1-px error of the base then adds ~0.03% of
        the curvature ranges instead of 0.5-1.2%. Applied only if it lowers the centrelines'
        residual and exceeds the refinement's own bias floor (0.2 px, 0.15 degrees); the
        summary says what it found and how sure it is. Default ``True``.
    refine_frames : int, optional
        Frames to refine on (every other one is measured), >= 8; frames that bend differently
        determine the pose best. Default 100.
    workers : int, optional
        Processes that decode and measure chunks of the video (:mod:`cilia.vision.parallel`;
        the rows are the serial run's, in order), >= 1. Default: one per core for a video of
        at least ``PARALLEL_MIN_FRAMES`` (1000) frames with time stamps and a known frame
        count, else 1; never more than one per 50 frames.
    progress : bool, optional
        Draw a progress bar with the frame rate (rich). Default ``False``.

    Returns
    -------
    ExtractionResult
        One row per frame (plus a ``DECODE_ERROR`` row after a decoding fault), the
        calibration used (estimated and refined where asked) and the run's summary.

    Raises
    ------
    ValueError
        If the file cannot be opened as a video, ``reference_frame`` is beyond its frames, an
        integer argument is out of range, or calibration fails.
    """
    if workers is not None and (int(workers) != workers or workers < 1):
        raise ValueError(f"workers must be None or an integer >= 1, got {workers!r}")
    if int(reference_frame) != reference_frame or reference_frame < 0:
        raise ValueError(f"reference_frame must be an integer >= 0, got {reference_frame!r}")
    if int(refine_frames) != refine_frames or refine_frames < 8:
        raise ValueError(f"refine_frames must be an integer >= 8, got {refine_frames!r}")
    settings = settings or ExtractionSettings()
    reader = VideoFrames(Path(video))
    try:
        frames = iter(reader)
        buffered: list[tuple[int, float, NDArray]] = []
        if calibration is None:
            for item in frames:
                buffered.append((item[0], item[1], item[2].copy()))
                if item[0] >= reference_frame:
                    break
            if not buffered or buffered[-1][0] < reference_frame:
                raise ValueError(
                    f"reference_frame = {reference_frame} is beyond the video's "
                    f"{len(buffered)} decodable frames"
                )
            calibration = estimate_calibration(
                buffered[-1][2],
                lengths=lengths,
                diameter=diameter,
                tip=tip,
                scale=scale,
                base=base,
                direction=direction,
                mirror=mirror,
                roi=roi,
                settings=settings,
            )
        refinement = None
        if refine:
            for item in frames:
                buffered.append((item[0], item[1], item[2].copy()))
                if len(buffered) >= refine_frames:
                    break
            calibration, refinement = _refined(
                [image for _, _, image in buffered[::2]], calibration, settings
            )

        def chained():
            yield from buffered
            yield from frames

        count = _worker_count(workers, reader)
        if count > 1:
            # Every worker decodes its own chunks (cilia.vision.parallel): only rows cross.
            assert reader.expected is not None
            parallel = ParallelMeasurements(
                Path(video),
                calibration,
                settings,
                expected=reader.expected,
                slack=reader.slack,
                workers=count,
                chunk=max(50, -(-reader.expected // (4 * count))),
            )
            measured, fault = iter(parallel), (lambda: parallel.fault)
        else:
            # Decoding stays in this thread: a read-ahead thread was measured slower (PyAV
            # holds the GIL while decoding, and the GIL hand-offs around every OpenCV call cost
            # more than the overlap gains on two cores).
            measured, fault = _measured(chained(), calibration, settings), (lambda: reader.fault)
        return _run(
            measured,
            calibration,
            settings,
            Path(output) if output is not None else None,
            progress,
            reader.expected,
            fault=fault,
            fps=reader.fps,
            expected=reader.expected,
            refinement=refinement,
        )
    finally:
        reader.close()


PARALLEL_MIN_FRAMES = 1000
"""Shortest video that :func:`extract` splits over processes by default: starting a worker pool
costs about a second, the time of ~300 frames."""


def _worker_count(workers: int | None, reader: VideoFrames) -> int:
    """Workers for a run: as asked, or one per core for a long, seekable, counted video."""
    if reader.expected is None or not math.isfinite(reader.fps):
        return 1
    if workers is None:
        if reader.expected < PARALLEL_MIN_FRAMES:
            return 1
        workers = os.cpu_count() or 1
    return max(1, min(int(workers), reader.expected // 50 or 1))


def _refined(
    images: list[NDArray], calibration: Calibration, settings: ExtractionSettings
) -> tuple[Calibration, BaseRefinement | None]:
    """The calibration with its base pose refined on ``images``, if that lowers the residual."""
    sample = [measure_frame(image, calibration, settings, keep_geometry=True) for image in images]
    try:
        refinement = refine_base(sample, calibration, settings)
    except ValueError:  # too few measured frames: keep the calibration as it is
        return calibration, None
    if not refinement.residual[1] < refinement.residual[0]:
        return calibration, None
    if not refinement.significant:
        return calibration, refinement
    return refinement.calibration, refinement


def read_curvatures(path: str | Path) -> ExtractionResult:
    """Load a curvature CSV written by :func:`extract`.

    Parameters
    ----------
    path : str or Path
        The CSV file, with the header ``CSV_COLUMNS`` (see :mod:`cilia.vision`).

    Returns
    -------
    ExtractionResult
        With ``calibration=None`` and a summary rebuilt from the flags.

    Raises
    ------
    ValueError
        If the file is missing or is not such a CSV.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"curvature file {str(path)!r} is not a file")
    rows = _Rows(None)
    summary = ExtractionSummary(output=path)
    reader = iter(read_csv_rows(path))  # binary or malformed CSV: a ValueError
    header = next(reader, None)
    if header is None or tuple(header[: len(CSV_COLUMNS)]) != CSV_COLUMNS:
        raise ValueError(f"{str(path)!r} is not a curvature CSV (header {CSV_COLUMNS})")
    for number, record in enumerate(reader, start=2):
        try:
            flags = FrameFlag.parse(record[9]) if len(record) > 9 else FrameFlag.OK
            measurement = FrameMeasurement(
                q=np.array([float(record[2]), float(record[3])]),
                rms=np.array([float(record[4]), float(record[5])]),
                points=(int(record[6]), int(record[7])),
                length_ratio=float(record[8]),
                flags=flags,
            )
            rows.add(int(record[0]), float(record[1]), measurement)
        except (ValueError, IndexError, KeyError) as error:
            raise ValueError(f"{str(path)!r} line {number}: bad row ({error})") from error
        summary.frames += 1
        summary.measured += int(measurement.ok)
        for flag in FrameFlag:
            if flag and flag in flags:
                summary.failures[flag.name] = summary.failures.get(flag.name, 0) + 1
    return rows.result(None, summary)
