"""Motion blur over the whole frame period: what is measured, how well, and what it costs.

Renders the realistic beat at 1 cycle/s (``Trapezoid(period=1)``), 25 fps, with the shutter
open for the whole 40-ms frame period (``exposure=0.04``, ``subframes`` renderings averaged per
frame), for each rig condition of the README's scene table, and measures it with ``extract``
(default settings, no ROI). Prints per condition the fraction of frames measured, how many of
them from their darkness (``cilia.vision.smear``), and the RMS curvature error against the
mid-exposure truth as a fraction of each segment's range. Then, on the shipped scene, the
per-frame cost of ``measure_frame`` on the frames measured from their darkness and on the
others (interleaved, median of the best of ``--rounds`` rounds), and the live tracker's
latency (median, p99) over the clip.

Run: ``python benches/python/bench_smear.py [--frames 200] [--subframes 16] [--rounds 3]``.
"""

from __future__ import annotations

import argparse
import tempfile
import time
from pathlib import Path

import numpy as np

import cilia
from cilia import render, video
from cilia.vision import Tracker
from cilia.vision.reader import VideoFrames

FPS = 25.0
SCENES = {
    "the shipped scene (holder, vignette 0.25, noise 4)": (render.Scene(), 1.92),
    "dark substrate, face tilted 4 degrees": (
        render.Scene(holder=None, substrate=20.0, substrate_tilt=4.0),
        1.2,
    ),
    "substrate brighter than the light": (render.Scene(holder=None, substrate=240.0), 1.2),
    "vignette 0.6, gradient 0.3, light drifting 30%": (
        render.Scene(vignette=0.6, gradient=0.3, drift=0.3, drift_period=2.0),
        1.92,
    ),
    "camera tilted 8 degrees (homography known)": (
        render.Scene(homography=render.perspective(8.0, "u")),
        1.92,
    ),
    "40 particles drifting past": (render.Scene(particles=40), 1.92),
}


def render_clip(folder: Path, name: str, scene, bending: float, frames: int, subframes: int):
    schedule = cilia.Trapezoid(period=1.0, delay=0.37)

    def curvatures(times):
        return render.realistic_trajectory(times, schedule, bending=(bending, bending))

    truth = curvatures(np.arange(frames) / FPS)
    path = folder / f"{abs(hash(name))}.mkv"
    return render.render_video(
        path,
        truth,
        scene=scene,
        fps=FPS,
        exposure=1.0 / FPS,
        trajectory=curvatures,
        subframes=subframes,
        seed=3,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=200)
    parser.add_argument("--subframes", type=int, default=16)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        print("| scene | frames measured | of them from their darkness | RMS error q1 / q2 |")
        print("| --- | --- | --- | --- |")
        shipped = None
        for name, (scene, bending) in SCENES.items():
            clip = render_clip(Path(folder), name, scene, bending, args.frames, args.subframes)
            shipped = shipped or clip
            result = video.extract(clip.path, None, clip.calibration)
            ok = result.ok
            rms = np.sqrt(np.mean((result.q[ok] - clip.q[ok]) ** 2, axis=0)) / np.ptp(
                clip.q, axis=0
            )
            print(
                f"| {name} | {ok.mean():.1%} | {result.summary.smeared} | "
                f"{100 * rms[0]:.2f}% / {100 * rms[1]:.2f}% |"
            )

        reader = VideoFrames(shipped.path)
        try:
            frames = [image.copy() for _, _, image in reader]
        finally:
            reader.close()
        calibration = shipped.calibration
        smeared = np.array([video.measure_frame(image, calibration).smeared for image in frames])
        best = None
        for _ in range(args.rounds):
            costs = np.empty(len(frames))
            for k, image in enumerate(frames):
                start = time.perf_counter()
                video.measure_frame(image, calibration)
                costs[k] = time.perf_counter() - start
            medians = (np.median(costs[smeared]), np.median(costs[~smeared]))
            if best is None or sum(medians) < sum(best):
                best = medians
        print(
            f"\nmeasure_frame, 640x480: {1e3 * best[0]:.1f} ms median on the {smeared.sum()} "
            f"frames measured from their darkness, {1e3 * best[1]:.2f} ms on the other "
            f"{(~smeared).sum()}"
        )
        tracker = Tracker(calibration)
        latencies = np.array(
            [tracker.update(image, k / FPS).latency for k, image in enumerate(frames)]
        )
        print(
            f"Tracker.update over the clip: median {1e3 * np.median(latencies):.2f} ms, "
            f"p99 {1e3 * np.percentile(latencies, 99):.1f} ms, max {1e3 * latencies.max():.1f} ms"
        )


if __name__ == "__main__":
    main()
