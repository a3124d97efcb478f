"""Extraction throughput at 640x480 (frames per second); target >= 400 fps on 2 cores.

Renders a 640x480, 25-fps MPEG-4 video of the realistic trajectory (noise, blur, vignette) once,
then times, best of a few repeats:

* decoding alone (PyAV, luma plane),
* the per-frame measurement alone on decoded frames in memory (``measure_frame``, one core),
* the whole ``extract`` run (decode, measure, stream the CSV) on one process and on
  ``--workers`` processes (:mod:`cilia.vision.parallel`); the base refinement is timed apart.

Run: ``python benches/python/bench_extract.py [--frames 1200] [--repeats 3] [--workers 2]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import av
import numpy as np

import cilia
from cilia import render, video
from cilia.vision.reader import luma


def best_of(repeats: int, run) -> float:
    """Shortest wall time of ``repeats`` calls (s)."""
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        run()
        times.append(time.perf_counter() - start)
    return min(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=1200, help="frames in the test video")
    parser.add_argument("--workers", type=int, default=2, help="processes of the parallel run")
    parser.add_argument("--repeats", type=int, default=3, help="repeats per measurement")
    arguments = parser.parse_args()
    frames = arguments.frames

    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "bench.mp4"
        schedule = cilia.Trapezoid(delay=0.37)
        q = render.realistic_trajectory(np.arange(frames) / 25.0, schedule)
        start = time.perf_counter()
        rendered = render.render_video(path, q, fps=25.0)
        render_time = time.perf_counter() - start
        calibration = rendered.calibration

        def decode() -> list[np.ndarray]:
            with av.open(str(path)) as container:
                stream = container.streams.video[0]
                stream.thread_type = "AUTO"
                return [luma(f).copy() for f in container.decode(stream)]

        decoded = decode()
        decode_time = best_of(arguments.repeats, decode)
        settings = video.ExtractionSettings()
        measure_time = best_of(
            arguments.repeats,
            lambda: [video.measure_frame(f, calibration, settings) for f in decoded],
        )
        output = Path(folder) / "q.csv"
        serial_time = best_of(
            arguments.repeats,
            lambda: video.extract(path, output, calibration, workers=1, refine=False),
        )
        parallel_time = best_of(
            arguments.repeats,
            lambda: video.extract(
                path, output, calibration, workers=arguments.workers, refine=False
            ),
        )
        refine_time = best_of(
            arguments.repeats,
            lambda: video.extract(path, output, calibration, workers=1, refine=True),
        )
        result = video.extract(path, output, calibration, workers=arguments.workers)
        error = np.sqrt(np.nanmean((result.q - q) ** 2, axis=0)) / np.ptp(q, axis=0)

    print(f"video: {frames} frames, 640x480, MPEG-4 (rendered at {frames / render_time:.0f} fps)")
    print(f"decode only:          {frames / decode_time:7.0f} fps")
    print(f"measure_frame only:   {frames / measure_time:7.0f} fps")
    print(f"extract, 1 process:   {frames / serial_time:7.0f} fps")
    print(
        f"extract, {arguments.workers} processes: {frames / parallel_time:7.0f} fps   "
        "(target >= 400 on 2 cores)"
    )
    print(f"base refinement:      {refine_time - serial_time:7.2f} s per run")
    print(
        f"measured {result.summary.measured}/{frames}; "
        f"RMS error / range: {error[0]:.2%}, {error[1]:.2%}"
    )


if __name__ == "__main__":
    main()
