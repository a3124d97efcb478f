"""Extraction on several cores: the video cut into chunks of frames, each decoded and measured
by a worker process, the rows put back in order.

One process decoding and measuring is bound by its own core (decoding alone runs at ~530
frames/s at 640x480 on the reference machine, the measurement at ~380). Threads do not help:
the measurement is many small NumPy steps that hold the GIL between OpenCV's calls. So each
worker opens the file itself, seeks to the key frame before its chunk, decodes forward and
measures; only the rows (a few hundred bytes per frame) cross between processes, never the
frames. The workers are forked, so that they start in milliseconds with the pipeline imported.

The result is row for row what the serial run gives (the same frames, numbers, times and
measurements): chunks are consumed in order; a chunk whose decoding fails ends the run there,
as the serial reader stops at the fault.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Iterator
from concurrent.futures import Future, ProcessPoolExecutor
from pathlib import Path

from cilia.vision.calibration import Calibration
from cilia.vision.measurement import FrameMeasurement, measure_one
from cilia.vision.reader import VideoFrames
from cilia.vision.settings import ExtractionSettings

__all__ = ["ParallelMeasurements"]

Row = tuple[int, float, FrameMeasurement, "str | None"]


def _chunk(
    path: str, start: int, stop: int, calibration: Calibration, settings: ExtractionSettings
) -> tuple[list[Row], str | None]:
    """Frames ``start <= index < stop`` of ``path``, measured; and the decoding fault, if one
    happened inside the chunk."""
    reader = VideoFrames(Path(path), threads=False)
    rows: list[Row] = []
    try:
        for index, time, image in reader.frames_from(start):
            if index >= stop:
                break
            measurement, error = measure_one(index, image, calibration, settings)
            rows.append((index, time, measurement, error))
    finally:
        reader.close()
    return rows, reader.fault


class ParallelMeasurements:
    """The measured rows of a video, in order, from ``workers`` processes.

    Iterate it for ``(index, time, measurement, error message or None)``; afterwards
    :attr:`fault` says why the data ended early, as :class:`~cilia.vision.reader.VideoFrames`
    does (a decoding failure, or fewer frames than the header announces).
    """

    def __init__(
        self,
        path: Path,
        calibration: Calibration,
        settings: ExtractionSettings,
        *,
        expected: int,
        slack: int,
        workers: int,
        chunk: int,
    ) -> None:
        self.path = path
        self.calibration = calibration
        self.settings = settings
        self.expected = expected
        self.slack = slack
        self.workers = workers
        self.chunk = chunk
        self.fault: str | None = None
        self.rows = 0
        self.last_index = -1

    def __iter__(self) -> Iterator[Row]:
        # Forked: the workers inherit the imported pipeline (no second import, no re-run of the
        # caller's main script as "spawn" and "forkserver" do, which would need a __main__
        # guard in every user script); they use none of the parent's threads or open files.
        context = multiprocessing.get_context("fork")
        starts = list(range(0, self.expected, self.chunk))
        with ProcessPoolExecutor(max_workers=self.workers, mp_context=context) as pool:
            futures: list[Future] = [
                pool.submit(
                    _chunk,
                    str(self.path),
                    start,
                    start + self.chunk if k + 1 < len(starts) else 1 << 62,
                    self.calibration,
                    self.settings,
                )
                for k, start in enumerate(starts)
            ]
            try:
                for future in futures:
                    rows, fault = future.result()
                    for row in rows:
                        self.rows += 1
                        self.last_index = max(self.last_index, row[0])
                        yield row
                    if fault is not None:
                        self.fault = f"decoding failed after {self.rows} frames: " + (
                            fault.split(": ", 1)[1] if ": " in fault else fault
                        )
                        return
            finally:
                for future in futures:
                    future.cancel()
        # The end is what counts, not the number of rows: frames a damaged file lost in the
        # middle are gaps the extraction flags row by row (as the serial reader does).
        if self.last_index + 1 < self.expected - self.slack:
            self.fault = (
                f"the file ends after {self.last_index + 1} frames but its header announces "
                f"{self.expected} (truncated?)"
            )
