"""Per-frame latency of the live tracker (``Tracker.update``); target: median <= 3 ms at 640x480.

Renders the realistic beat (noise, blur, vignette) as a 25-fps MPEG-4 video at 640x480 and at
1280x1024, with the cilium scaled to fill the same fraction of the frame (36e3 and 72e3 px/m:
288 and 576 px long), decodes it once, then times per frame, in rounds:

* ``measure_frame`` on the full frame (what ``cilia extract`` does per frame);
* ``Tracker.update`` with its window (the default);
* ``Tracker.update`` without a window (``refresh_every=1``: every frame on the full frame),

interleaved frame by frame so that a busy machine slows all three alike. For each it prints
the median and the 99th percentile of the per-frame wall time of the round with the lowest
median (the machine is shared: rounds differ), the fraction of the pixels analysed, and how
many frames the window measured. ``--settings`` picks the measurement's
threshold: ``default`` (adaptive, a threshold surface), ``even`` (one Otsu level per frame) or
``fixed`` (``threshold=115``).

The adaptive threshold fits a surface by least squares, in the extension since the per-frame
kernels moved to Rust (``rust/vision_kernels.rs``): OpenBLAS's threads, which cost more than
they gave on a two-core VM, no longer take part (``OPENBLAS_NUM_THREADS`` is still printed).

Run: ``python benches/python/bench_tracker.py [--frames 300] [--rounds 3]``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

import numpy as np

import cilia
from cilia import render, video
from cilia.vision import Tracker
from cilia.vision.reader import VideoFrames

SIZES = {"640x480": ((640, 480), 36e3), "1280x1024": ((1280, 1024), 72e3)}
SETTINGS = {
    "default": video.ExtractionSettings(),
    "even": video.ExtractionSettings(illumination="even"),
    "fixed": video.ExtractionSettings(threshold=115),
}


def decoded_frames(size: tuple[int, int], scale: float, frames: int, folder: Path):
    """The rendered beat as decoded grey frames, with its calibration and true curvatures."""
    q = render.realistic_trajectory(np.arange(frames) / 25.0, cilia.Trapezoid(delay=0.37))
    scene = render.Scene(size=size, scale=scale)
    path = folder / f"beat_{size[0]}x{size[1]}.mp4"
    rendered = render.render_video(path, q, fps=25.0, scene=scene, seed=3)
    reader = VideoFrames(path)
    try:
        images = [image.copy() for _, _, image in reader]
    finally:
        reader.close()
    return images, rendered.calibration, q


def time_round(images, calibration, settings, trackers) -> list[np.ndarray]:
    """Per-frame wall times (s) of ``measure_frame`` and of each tracker, interleaved frame by
    frame (in rotating order) so that a busy machine slows all of them alike."""
    for tracker in trackers:
        tracker.reset()
    runs = [lambda image, k: video.measure_frame(image, calibration, settings)]
    runs += [lambda image, k, t=tracker: t.update(image, k / 25.0) for tracker in trackers]
    latencies = np.empty((len(runs), len(images)))
    for k, image in enumerate(images):
        for j in range(len(runs)):
            which = (j + k) % len(runs)
            start = time.perf_counter()
            runs[which](image, k)
            latencies[which, k] = time.perf_counter() - start
    return list(latencies)


def best_round(rounds: list[np.ndarray]) -> tuple[float, float]:
    """Median and p99 (s) of the round with the lowest median."""
    best = min(rounds, key=np.median)
    return float(np.median(best)), float(np.percentile(best, 99.0))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=300, help="frames per video (>= 10)")
    parser.add_argument("--rounds", type=int, default=3, help="timed rounds (>= 1)")
    parser.add_argument("--settings", choices=sorted(SETTINGS), default="default")
    arguments = parser.parse_args()
    if arguments.frames < 10 or arguments.rounds < 1:
        parser.error("--frames must be >= 10 and --rounds >= 1")
    settings = SETTINGS[arguments.settings]
    print(
        f"{arguments.frames} frames per size, best of {arguments.rounds} rounds, settings "
        f"{arguments.settings!r}, OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, "
        f"load average {os.getloadavg()[0]:.2f}"
    )
    print(
        f"{'size':>10} {'variant':<34} {'median ms':>9} {'p99 ms':>8} {'pixels':>7} {'windowed':>9}"
    )
    with tempfile.TemporaryDirectory() as folder:
        for label, (size, scale) in SIZES.items():
            images, calibration, _ = decoded_frames(size, scale, arguments.frames, Path(folder))
            windowed = Tracker(calibration, settings)
            unwindowed = Tracker(calibration, settings, refresh_every=1)
            trackers = [windowed, unwindowed]
            time_round(images[:10], calibration, settings, trackers)  # warm-up (caches, BLAS)
            rounds = [time_round(images, calibration, settings, trackers)]
            rounds += [
                time_round(images, calibration, settings, trackers)
                for _ in range(arguments.rounds - 1)
            ]
            rows = [
                ("measure_frame, full frame", [r[0] for r in rounds], 1.0, 0),
                (
                    "Tracker.update, window",
                    [r[1] for r in rounds],
                    windowed.stats.analysed_fraction,
                    windowed.stats.windowed,
                ),
                (
                    "Tracker.update, no window",
                    [r[2] for r in rounds],
                    unwindowed.stats.analysed_fraction,
                    unwindowed.stats.windowed,
                ),
            ]
            for name, rounds, pixels, windows in rows:
                median, p99 = best_round(rounds)
                print(
                    f"{label:>10} {name:<34} {1e3 * median:9.2f} {1e3 * p99:8.2f} "
                    f"{pixels:7.0%} {windows:>4}/{len(images)}"
                )
    print("target: Tracker.update median <= 3 ms at 640x480")


if __name__ == "__main__":
    main()
