"""Live tracking: the per-frame measurement as a stream, with bounded latency.

:class:`Tracker` measures one frame at a time (:meth:`Tracker.update`) or a whole source
(:meth:`Tracker.stream`: a video file, a camera index, an opened ``cv2.VideoCapture``). Its
results are those of :func:`~cilia.vision.measurement.measure_frame` on the full frame; what it
changes is the cost. After a measured frame the next one is analysed only in a *window*: the
previous outline's bounding box (and the base) grown by

* ``search_margin`` px for the motion between frames (default one tenth of the cilium's length
  in pixels, ``(L1 + L2) * scale / 10``: 29 px for the default 288-px cilium; the fastest frame
  of the rendered 25-fps beat grows the box by 26 px, a 100-fps camera by 7 px), and
* a guard band of ``9 + 3 * presmooth`` px (12 px by default) that keeps the measurement's own
  neighbourhood of the outline (the smoothed crop of ``8 + 3 * presmooth`` px around it) inside
  the window, so that the window sees exactly the pixels the full frame would.

The full frame (the calibration's ROI, if it has one) is measured instead when there is no
previous outline, every ``refresh_every`` frames, and, in the same call, whenever the window
fails: a failed measurement (any flag; :data:`FrameFlag.BORDER` when the window cuts the
cilium) or an outline closer to a window edge than the guard band. So a fast motion costs a
second measurement of that frame and never changes its result; the worst-case latency is one
windowed plus one full-frame measurement.

The window must not change the measurement, only its cost. With a fixed threshold
(``ExtractionSettings.threshold``) it does not: the window sees the pixels the full frame would
and gives the same result to rounding. An adaptive threshold (``threshold=None``) is a statistic
of the analysed region, which a window would change (on rendered frames by up to 1 % of the
curvature range). A windowed frame therefore uses a fixed threshold: the level the last
full-frame measurement reported (:attr:`FrameMeasurement.threshold`), re-estimated on every
full-frame measurement. With ``illumination="even"`` (one Otsu level per frame) that is the
frame's own level as long as the light is steady, and the results are again identical; with
``illumination="uneven"`` (the default: a threshold surface that follows the backlight) the
window's single level stands in for the surface near the cilium: on the rendered 640x480 beat
``q`` agrees with the full frame's to 0.02 % of the curvature range (RMS; 0.12 % at worst) and
is as close to the truth (0.04 % RMS either way). Use a fixed threshold or
``illumination="even"`` where the two must be identical.

Windows are kept while the outline stays clear of their edges by the margins, and are snapped
to a 16-px grid otherwise, so that a steady cilium is analysed in the same window frame after
frame.

:class:`TrackedPlant` makes a tracker the measurement source of the realistic loop
(:func:`cilia.simulate_external`): it films a plant (``camera(plant) -> image``, e.g.
:func:`pcc_camera`) at a frame rate and reports what the tracker measured.
"""

from __future__ import annotations

import math
import os
import threading
import time as _time
from collections import OrderedDict
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

from cilia.plants.protocol import Measurement, as_measurement
from cilia.vision.calibration import Calibration
from cilia.vision.flags import FrameFlag
from cilia.vision.measurement import FrameMeasurement, failed_measurement, measure_frame
from cilia.vision.reader import VideoFrames
from cilia.vision.segmentation import gray_image
from cilia.vision.settings import ExtractionSettings

__all__ = ["TrackedFrame", "TrackedPlant", "Tracker", "TrackerStats", "pcc_camera"]

# Window edges snap to multiples of this (px).
_GRID = 16

#: Most latencies the statistics keep (a ring buffer: no growth however long the run).
MAX_HISTORY = 1_000_000


@dataclass(frozen=True)
class TrackedFrame:
    """One frame's result from :meth:`Tracker.update`.

    Parameters
    ----------
    time : float [s]
        The frame's exposure time stamp; NaN for a decoding fault with no time.
    q : ndarray, shape (2,) [1/m]
        Curvatures ``(q1, q2)``; NaN when not measured.
    flags : FrameFlag
        Why the frame failed; ``FrameFlag.OK`` when measured.
    latency : float [s]
        Wall time spent in :meth:`Tracker.update`.
    frame_index : int
        The frame's number in its source (>= 0).
    measurement : FrameMeasurement
        The whole result (residuals, points, length ratio, outline in image px).
    window : tuple of int or None, optional [px]
        ``(x, y, width, height)`` of the window the result was measured in; ``None``
        (default) when it is the full frame's (or the calibration ROI's).
    analysed_pixels : int, optional
        Pixels analysed for this frame: the window's, plus the full frame's on a fallback.
        Default 0.
    """

    time: float
    q: NDArray[np.float64]
    flags: FrameFlag
    latency: float
    frame_index: int
    measurement: FrameMeasurement
    window: tuple[int, int, int, int] | None = None
    analysed_pixels: int = 0

    @property
    def ok(self) -> bool:
        """Whether both curvatures were measured.

        ``True`` when both entries of :attr:`q` are finite.
        """
        return bool(np.all(np.isfinite(self.q)))


@dataclass(frozen=True)
class TrackerStats:
    """Running statistics of a :class:`Tracker` (a snapshot).

    ``str()`` gives a short report.

    Parameters
    ----------
    frames : int, optional
        Frames returned (one per :meth:`Tracker.update`, plus one per decoding fault). Default
        0.
    measured : int, optional
        Frames with both curvatures. Default 0.
    failures : dict of str to int, optional
        Frames per flag name (a frame may count under several). Default empty.
    dropped : int, optional
        Frames a real-time stream skipped because a newer one had arrived. Default 0.
    windowed : int, optional
        Frames whose result was measured in a window. Default 0.
    fallbacks : int, optional
        Frames whose window failed and that were measured again on the full frame. Default 0.
    latency_median, latency_p99, latency_max : float, optional [s]
        Median, 99th percentile and maximum of :attr:`TrackedFrame.latency` over the last
        ``history`` frames; NaN (default) before the first frame.
    analysed_fraction : float, optional [-]
        Mean analysed pixels per frame over the full frame's (or ROI's) pixels, all frames;
        NaN (default) before the first frame.
    errors : tuple of str, optional
        The first ten messages of measurements that raised (frames flagged ``ERROR``). Default
        empty.
    fault : str or None, optional
        Why the last stream stopped early (a decoding fault, a camera that stopped). Default
        ``None``.
    """

    frames: int = 0
    measured: int = 0
    failures: dict[str, int] = field(default_factory=dict)
    dropped: int = 0
    windowed: int = 0
    fallbacks: int = 0
    latency_median: float = math.nan
    latency_p99: float = math.nan
    latency_max: float = math.nan
    analysed_fraction: float = math.nan
    errors: tuple[str, ...] = ()
    fault: str | None = None

    @property
    def failed(self) -> int:
        """Frames without both curvatures.

        An int: ``frames - measured``.
        """
        return self.frames - self.measured

    @property
    def measured_fraction(self) -> float:
        """Fraction of the frames with both curvatures.

        A float [-]: ``measured / frames``, in [0, 1]; NaN before the first frame.
        """
        return self.measured / self.frames if self.frames else math.nan

    def __str__(self) -> str:
        lines = [
            f"{self.measured}/{self.frames} frames measured, {self.failed} failed, "
            f"{self.dropped} dropped",
            f"  latency median {1e3 * self.latency_median:.2f} ms, "
            f"p99 {1e3 * self.latency_p99:.2f} ms; {self.windowed} windowed, "
            f"{self.fallbacks} fallbacks, {self.analysed_fraction:.0%} of the pixels analysed",
        ]
        lines += [f"  {name}: {count}" for name, count in sorted(self.failures.items())]
        lines += [f"  error in {message}" for message in self.errors]
        if self.fault:
            lines.append(f"  stopped early: {self.fault}")
        return "\n".join(lines)


def _positive_int(value: Any, name: str, low: int, high: int | None = None) -> int:
    if (
        isinstance(value, bool)
        or not isinstance(value, (int, np.integer))
        or value < low
        or (high is not None and value > high)
    ):
        allowed = f">= {low}" if high is None else f"in [{low}, {high}]"
        raise ValueError(f"{name} must be an integer {allowed}, got {value!r}")
    return int(value)


class Tracker:
    """Curvatures of a live cilium, frame after frame, with bounded latency.

    See the module notes for the window, its margins and when the full frame is measured.

    Parameters
    ----------
    calibration : Calibration
        Scale, base pose, lengths, diameter; its ``roi`` (if any) bounds every analysis.
    settings : ExtractionSettings, optional
        Per-frame tuning (defaults when omitted), as for
        :func:`~cilia.vision.measurement.measure_frame`.
    search_margin : float or None, optional [px]
        Largest motion of the cilium's outline between two frames that the window covers,
        finite and >= 0. Default (``None``) ``(L1 + L2) * scale / 10``. Larger motions are
        re-measured on the full frame (slower, same result).
    refresh_every : int, optional
        At least one frame in every ``refresh_every`` is measured on the full frame, >= 1
        (1: never a window). Default 25.
    history : int, optional
        Latencies kept for the median and p99 (a ring buffer), in [1, 1e6]. Default 1024.

    Attributes
    ----------
    search_margin : float [px]
        The motion margin in use.
    guard : int
        The guard band around the outline, in pixels: ``9 + ceil(3 * presmooth)``.

    Raises
    ------
    ValueError
        If ``calibration`` or ``settings`` is not of its type, or an option is out of range.
    """

    def __init__(
        self,
        calibration: Calibration,
        settings: ExtractionSettings | None = None,
        *,
        search_margin: float | None = None,
        refresh_every: int = 25,
        history: int = 1024,
    ) -> None:
        if not isinstance(calibration, Calibration):
            raise ValueError(
                f"calibration must be a cilia.video.Calibration, got {type(calibration).__name__}"
            )
        settings = settings if settings is not None else ExtractionSettings()
        if not isinstance(settings, ExtractionSettings):
            raise ValueError(
                "settings must be None or a cilia.video.ExtractionSettings, got "
                f"{type(settings).__name__}"
            )
        if search_margin is None:
            search_margin = 0.1 * calibration.total_length * calibration.scale
        if (
            isinstance(search_margin, bool)
            or not isinstance(search_margin, (int, float))
            or not (math.isfinite(search_margin) and search_margin >= 0.0)
        ):
            raise ValueError(f"search_margin must be finite and >= 0 (px), got {search_margin!r}")
        self.calibration = calibration
        self.settings = settings
        self.search_margin = float(search_margin)
        self.refresh_every = _positive_int(refresh_every, "refresh_every", 1)
        self.history = _positive_int(history, "history", 1, MAX_HISTORY)
        self.guard = 9 + math.ceil(3.0 * settings.presmooth)
        self._base = np.asarray(calibration.to_image(np.zeros(2)), dtype=float)
        self._window_settings: dict[int, ExtractionSettings] = {}
        self._window_calibrations: OrderedDict[tuple[int, int, int, int], Calibration] = (
            OrderedDict()
        )
        self._latencies = np.empty(self.history)
        self.reset()

    # -- state ---------------------------------------------------------------------------------

    def reset(self) -> None:
        """Forget the window and the statistics (a new run)."""
        self._forget_window()
        self._held_level: float | None = None
        self._next_index = 0
        self._current_index = 0
        self._frames = 0
        self._measured = 0
        self._failures: dict[str, int] = {}
        self._dropped = 0
        self._windowed = 0
        self._fallbacks = 0
        self._pixel_fraction_sum = 0.0
        self._latency_count = 0
        self._errors: list[str] = []
        self._fault: str | None = None

    def _forget_window(self) -> None:
        # The last outline's box (px): with the base (u0, v0, u1, v1), then without it.
        self._box: NDArray[np.float64] | None = None
        self._last_window: tuple[int, int, int, int] | None = None
        self._windowed_run = 0

    @property
    def stats(self) -> TrackerStats:
        """A snapshot of the running statistics.

        A :class:`TrackerStats`; later frames do not change it.
        """
        n = min(self._latency_count, self.history)
        if n:
            recent = self._latencies[:n]
            median, p99 = (float(v) for v in np.percentile(recent, [50.0, 99.0]))
            worst = float(recent.max())
        else:
            median = p99 = worst = math.nan
        return TrackerStats(
            frames=self._frames,
            measured=self._measured,
            failures=dict(self._failures),
            dropped=self._dropped,
            windowed=self._windowed,
            fallbacks=self._fallbacks,
            latency_median=median,
            latency_p99=p99,
            latency_max=worst,
            analysed_fraction=self._pixel_fraction_sum / self._frames if self._frames else math.nan,
            errors=tuple(self._errors),
            fault=self._fault,
        )

    # -- one frame -----------------------------------------------------------------------------

    def update(self, frame: Any, time: float, *, index: int | None = None) -> TrackedFrame:
        """Measure one frame.

        Parameters
        ----------
        frame : ndarray [grey level]
            Grey (H, W) or (H, W, 1), or BGR(A) (H, W, 3) or (H, W, 4) image. Anything else
            (``None``, an empty or non-numeric array, non-finite values) is a corrupt frame:
            flagged ``DECODE_ERROR``, not an exception.
        time : float [s]
            The frame's exposure time stamp, finite.
        index : int, optional
            The frame's number in its source, >= 0; default the previous one plus 1 (from 0).

        Returns
        -------
        TrackedFrame
            The curvatures and flags, the whole measurement, the window it was measured in
            and the time it took.

        Raises
        ------
        ValueError
            If ``time`` is not a finite number or ``index`` not an integer >= 0.
        """
        started = _time.perf_counter()
        if isinstance(time, bool) or not isinstance(time, (int, float, np.floating, np.integer)):
            raise ValueError(f"time must be a finite number (s), got {time!r}")
        time = float(time)
        if not math.isfinite(time):
            raise ValueError(f"time must be a finite number (s), got {time!r}")
        if index is None:
            index = self._next_index
        index = _positive_int(index, "index", 0)
        self._current_index = index
        image = _grey(frame)
        window = None
        pixels = 0
        region = None
        if image is None:
            measurement = failed_measurement(FrameFlag.DECODE_ERROR)
            self._box = None
        else:
            region = self._region(image.shape)
            measurement, window, pixels = self._measure(image, region)
        return self._finish(started, time, index, measurement, window, pixels, region)

    def _region(self, shape: tuple[int, ...]) -> tuple[int, int, int, int]:
        """``(x0, y0, x1, y1)`` (px) of what the full-frame measurement analyses."""
        height, width = shape[:2]
        if self.calibration.roi is None:
            return (0, 0, width, height)
        x, y, w, h = self.calibration.roi
        return (min(x, width), min(y, height), min(x + w, width), min(y + h, height))

    def _measure(
        self, image: NDArray, region: tuple[int, int, int, int]
    ) -> tuple[FrameMeasurement, tuple[int, int, int, int] | None, int]:
        x0, y0, x1, y1 = region
        pixels = 0
        window = self._window(region) if self._windowed_run + 1 < self.refresh_every else None
        settings = self._settings_for_window() if window is not None else None
        if window is not None and settings is not None:
            roi = (window[0], window[1], window[2] - window[0], window[3] - window[1])
            measurement = self._call(image, self._window_calibration(roi), settings)
            pixels += roi[2] * roi[3]
            box = self._bounds(measurement.outline) if measurement.ok else None
            if box is not None and self._inside(box, window, region):
                self._last_window = window
                self._windowed_run += 1
                self._windowed += 1
                self._box = box
                return measurement, roi, pixels
            self._fallbacks += 1
        measurement = self._call(image, self.calibration, self.settings)
        pixels += max(x1 - x0, 0) * max(y1 - y0, 0)
        self._windowed_run = 0
        self._last_window = None
        if measurement.ok and measurement.outline is not None:
            self._box = self._bounds(measurement.outline)
            if self.settings.threshold is None and math.isfinite(measurement.threshold):
                self._held_level = measurement.threshold
        else:
            self._box = None
        return measurement, None, pixels

    def _call(
        self, image: NDArray, calibration: Calibration, settings: ExtractionSettings
    ) -> FrameMeasurement:
        try:
            return measure_frame(image, calibration, settings, keep_geometry=True)
        except Exception as error:  # a bug on one frame must not end a live run
            if len(self._errors) < 10:
                self._errors.append(f"frame {self._current_index}: {type(error).__name__}: {error}")
            return failed_measurement(FrameFlag.ERROR)

    def _bounds(self, outline: NDArray[np.float64] | None) -> NDArray[np.float64] | None:
        """``(u0, v0, u1, v1)`` (px) of the outline, and of the outline with the base."""
        if outline is None or outline.size == 0:
            return None
        # Column by column: numpy reduces an (N, 2) array along axis 0 three times slower.
        u, v = outline[:, 0], outline[:, 1]
        u0, u1, v0, v1 = float(u.min()), float(u.max()), float(v.min()), float(v.max())
        bu, bv = float(self._base[0]), float(self._base[1])
        return np.array([min(u0, bu), min(v0, bv), max(u1, bu), max(v1, bv), u0, v0, u1, v1])

    def _window(self, region: tuple[int, int, int, int]) -> tuple[int, int, int, int] | None:
        """``(x0, y0, x1, y1)`` (px) of the window around the last outline, or ``None`` (full).

        The last window is kept while it holds the outline's box grown by the margins and is
        at most twice the area needed; else the grown box is snapped outward to the grid.
        """
        if self._box is None:
            return None
        pad = self.search_margin + self.guard
        need = (
            max(self._box[0] - pad, region[0]),
            max(self._box[1] - pad, region[1]),
            min(self._box[2] + pad + 1.0, region[2]),
            min(self._box[3] + pad + 1.0, region[3]),
        )
        need_area = max(need[2] - need[0], 1.0) * max(need[3] - need[1], 1.0)
        last = self._last_window
        if (
            last is not None
            and last[0] <= need[0]
            and last[1] <= need[1]
            and last[2] >= need[2]
            and last[3] >= need[3]
            and (last[2] - last[0]) * (last[3] - last[1]) <= 2.0 * need_area
        ):
            return last
        step = _GRID
        window = (
            max(math.floor(need[0] / step) * step, region[0]),
            max(math.floor(need[1] / step) * step, region[1]),
            min(math.ceil(need[2] / step) * step, region[2]),
            min(math.ceil(need[3] / step) * step, region[3]),
        )
        if window[2] - window[0] < 8 or window[3] - window[1] < 8:
            return None
        if window == tuple(region):
            return None  # the window is the whole region: measure it as such
        return window

    def _window_calibration(self, roi: tuple[int, int, int, int]) -> Calibration:
        """The calibration restricted to ``roi`` (a few recent ones are kept)."""
        cached = self._window_calibrations.get(roi)
        if cached is None:
            cached = replace(self.calibration, roi=roi)
            self._window_calibrations[roi] = cached
            if len(self._window_calibrations) > 32:
                self._window_calibrations.popitem(last=False)
        else:
            self._window_calibrations.move_to_end(roi)
        return cached

    def _settings_for_window(self) -> ExtractionSettings | None:
        """The settings of a windowed frame: the user's with a fixed threshold, else the held
        level (``None`` before the first full-frame level)."""
        if self.settings.threshold is not None:
            return self.settings
        if self._held_level is None:
            return None
        key = round(self._held_level)
        if not 0 <= key <= 255:
            return None
        cached = self._window_settings.get(key)
        if cached is None:
            cached = replace(self.settings, threshold=key)
            self._window_settings[key] = cached
        return cached

    def _inside(
        self,
        box: NDArray[np.float64],
        window: tuple[int, int, int, int],
        region: tuple[int, int, int, int],
    ) -> bool:
        """Whether the outline (``box[4:]``, see :meth:`_bounds`) keeps the guard band from every
        window edge inside the region (an edge shared with the region is the full frame's)."""
        g = self.guard
        return bool(
            (window[0] == region[0] or box[4] - window[0] >= g)
            and (window[1] == region[1] or box[5] - window[1] >= g)
            and (window[2] == region[2] or window[2] - 1 - box[6] >= g)
            and (window[3] == region[3] or window[3] - 1 - box[7] >= g)
        )

    def _finish(
        self,
        started: float,
        time: float,
        index: int,
        measurement: FrameMeasurement,
        window: tuple[int, int, int, int] | None,
        pixels: int,
        region: tuple[int, int, int, int] | None,
    ) -> TrackedFrame:
        self._next_index = index + 1
        self._frames += 1
        q = np.array(measurement.q, dtype=float)
        if np.isfinite(q).all():
            self._measured += 1
        if measurement.flags:
            for flag in FrameFlag:
                if flag and flag in measurement.flags:
                    self._failures[flag.name] = self._failures.get(flag.name, 0) + 1
        if region is not None:
            area = max(region[2] - region[0], 0) * max(region[3] - region[1], 0)
            self._pixel_fraction_sum += pixels / area if area else 0.0
        latency = _time.perf_counter() - started
        self._latencies[self._latency_count % self.history] = latency
        self._latency_count += 1
        return TrackedFrame(
            time=time,
            q=q,
            flags=measurement.flags,
            latency=latency,
            frame_index=index,
            measurement=measurement,
            window=window,
            analysed_pixels=pixels,
        )

    def _fault_frame(self, message: str, time: float, index: int) -> TrackedFrame:
        """The flagged frame where a stream stopped early."""
        self._fault = message
        self._box = None
        return self._finish(
            _time.perf_counter(),
            time,
            index,
            failed_measurement(FrameFlag.DECODE_ERROR),
            None,
            0,
            None,
        )

    # -- a whole source ------------------------------------------------------------------------

    def stream(
        self, source: Any, *, realtime: bool = False, max_frames: int | None = None
    ) -> Iterator[TrackedFrame]:
        """Track every frame (or, in real time, the newest frame) of a source.

        Parameters
        ----------
        source : str, Path, int or cv2.VideoCapture
            A video file (read with PyAV, its time stamps), a camera index >= 0 (opened with
            ``cv2.VideoCapture``, released at the end), or an opened ``cv2.VideoCapture`` (or
            any object with its ``read()``, ``get(prop)`` and ``isOpened()``; not released). A
            capture's time stamp is ``CAP_PROP_POS_MSEC`` (ms) while it advances, else the
            previous one plus the monotonic time between the two reads. A capture that
            announces a frame count and delivers fewer, or a live one (no count) that stops
            delivering, ends with a ``DECODE_ERROR`` frame.
        realtime : bool, optional
            ``False`` (default): every frame, in order, as fast as the tracker goes. ``True``:
            a reader thread keeps only the newest frame and the tracker measures that one, so
            it never falls behind; skipped frames count as ``dropped`` in :attr:`stats`. A file
            is then played at the pace of its time stamps, like a camera.
        max_frames : int, optional
            Stop after this many results, >= 1.

        Returns
        -------
        iterator of TrackedFrame
            A generator; closing it (or breaking out of the loop) stops the reader and releases
            what it opened. A corrupt frame gives a frame flagged ``DECODE_ERROR`` and the
            stream goes on; a decoding fault, a truncated file or a camera that stops
            delivering ends it with one such frame (the reason in ``stats.fault``). Neither
            raises.

        Raises
        ------
        ValueError
            At the call, if ``source`` cannot be opened (the message names it) or the options
            are out of range.
        """
        if not isinstance(realtime, bool):
            raise ValueError(f"realtime must be True or False, got {realtime!r}")
        if max_frames is not None:
            max_frames = _positive_int(max_frames, "max_frames", 1)
        producer = _open(source)
        self._fault = None
        self._forget_window()  # a new source: its first frame is measured on the full frame
        return self._stream(producer, realtime, max_frames)

    def _stream(
        self, producer: _Producer, realtime: bool, max_frames: int | None
    ) -> Iterator[TrackedFrame]:
        count = 0
        last_index, last_time = -1, math.nan
        slot: _Latest | None = None
        try:
            if realtime:
                slot = _Latest()
                slot.start(producer)
                items = slot.items(self)
            else:
                items = producer.frames()
            for index, stamp, image in items:
                result = self.update(image, stamp, index=max(index, last_index + 1))
                last_index, last_time = result.frame_index, result.time
                count += 1
                yield result
                if max_frames is not None and count >= max_frames:
                    return
            fault = slot.fault if slot is not None else producer.fault
            if fault is not None:
                period = producer.period
                time = last_time + period if math.isfinite(period) else last_time
                yield self._fault_frame(fault, time, last_index + 1)
        finally:
            # A reader still blocked in a device read keeps its source; it ends with the read.
            if slot is None or slot.stop():
                producer.close()


# -- sources ------------------------------------------------------------------------------------


def _grey(frame: Any) -> NDArray | None:
    """The frame as a grey uint8 image, or ``None`` if it is corrupt."""
    if frame is None:
        return None
    try:
        array = np.asarray(frame)
    except Exception:
        return None
    if array.dtype.kind not in "uif" or array.size == 0:
        return None
    if array.ndim == 3 and array.shape[2] == 1:
        array = array[:, :, 0]
    if array.ndim not in (2, 3) or (array.ndim == 3 and array.shape[2] not in (3, 4)):
        return None
    if array.dtype.kind == "f" and not np.all(np.isfinite(array)):
        return None
    try:
        return gray_image(array)
    except cv2.error:
        return None


class _Producer:
    """Frames ``(index, time, image)`` of one source, its fault and its frame period."""

    fault: str | None = None
    period: float = math.nan
    paced = False

    def frames(self) -> Iterator[tuple[int, float, NDArray]]:
        raise NotImplementedError

    def close(self) -> None:
        pass


class _FileFrames(_Producer):
    def __init__(self, path: Path) -> None:
        try:
            self.reader = VideoFrames(path)
        except ValueError as error:
            raise ValueError(f"source: {error}") from error
        self.period = 1.0 / self.reader.fps if self.reader.fps > 0 else math.nan
        self.paced = True

    def frames(self) -> Iterator[tuple[int, float, NDArray]]:
        yield from self.reader
        self.fault = self.reader.fault

    def close(self) -> None:
        self.reader.close()


class _CaptureFrames(_Producer):
    def __init__(self, capture: Any, owned: bool, name: str) -> None:
        self.capture = capture
        self.owned = owned
        self.name = name
        fps = float(capture.get(cv2.CAP_PROP_FPS) or 0.0)
        self.period = 1.0 / fps if math.isfinite(fps) and fps > 0 else math.nan
        count = capture.get(cv2.CAP_PROP_FRAME_COUNT)
        self.expected = int(count) if math.isfinite(count) and count > 0 else None

    def frames(self) -> Iterator[tuple[int, float, NDArray]]:
        clock = _CaptureClock()
        read = 0
        while True:
            try:
                ok, image = self.capture.read()
            except cv2.error as error:
                self.fault = f"{self.name}: reading failed after {read} frames: {error}"
                return
            if not ok or image is None:
                if self.expected is None:
                    self.fault = f"{self.name} stopped delivering frames after {read} frames"
                elif read < self.expected:
                    self.fault = (
                        f"{self.name} ends after {read} frames but announces {self.expected} "
                        "(truncated?)"
                    )
                return
            stamp = clock.stamp(self.capture.get(cv2.CAP_PROP_POS_MSEC))
            yield read, stamp, image
            read += 1

    def close(self) -> None:
        if self.owned:
            self.capture.release()


class _CaptureClock:
    """Time stamps of a capture: the device's (``CAP_PROP_POS_MSEC``) while it advances, else
    the previous stamp plus the monotonic time since the previous read."""

    def __init__(self) -> None:
        self.last: float | None = None
        self.last_read = 0.0
        self.device = True  # until the device's clock is seen not to advance

    def stamp(self, milliseconds: float) -> float:
        now = _time.monotonic()
        device = milliseconds / 1e3 if math.isfinite(milliseconds) and milliseconds >= 0 else None
        if self.last is None:
            stamp = device if device is not None else 0.0
            self.device = device is not None
        elif self.device and device is not None and device > self.last:
            stamp = device
        else:
            stamp = self.last + (now - self.last_read)
        self.last, self.last_read = stamp, now
        return stamp


def _open(source: Any) -> _Producer:
    if isinstance(source, (str, os.PathLike)):
        return _FileFrames(Path(source))
    if isinstance(source, bool):
        raise ValueError(f"source must be a video path, a camera index or a capture, got {source}")
    if isinstance(source, (int, np.integer)):
        if source < 0:
            raise ValueError(f"source: a camera index must be >= 0, got {source}")
        capture = cv2.VideoCapture(int(source))
        if not capture.isOpened():
            capture.release()
            raise ValueError(f"source: camera {int(source)} cannot be opened")
        return _CaptureFrames(capture, owned=True, name=f"camera {int(source)}")
    if all(callable(getattr(source, name, None)) for name in ("read", "get", "isOpened")):
        if not source.isOpened():
            raise ValueError("source: the capture is not opened")
        return _CaptureFrames(source, owned=False, name="the capture")
    raise ValueError(
        "source must be a video file path, a camera index >= 0 or an opened cv2.VideoCapture, "
        f"got {type(source).__name__}"
    )


class _Latest:
    """A reader thread and a one-frame slot: a new frame replaces one not yet taken."""

    def __init__(self) -> None:
        self.condition = threading.Condition()
        self.item: tuple[int, float, NDArray] | None = None
        self.done = False
        self.fault: str | None = None
        self.dropped = 0
        self.halt = threading.Event()
        self.thread: threading.Thread | None = None

    def start(self, producer: _Producer) -> None:
        self.thread = threading.Thread(
            target=self._read, args=(producer,), name="cilia-tracker-reader", daemon=True
        )
        self.thread.start()

    def _read(self, producer: _Producer) -> None:
        fault = None
        try:
            origin: tuple[float, float] | None = None
            for index, stamp, image in producer.frames():
                if self.halt.is_set():
                    return
                if producer.paced:
                    # A file plays at the pace of its time stamps, like a camera.
                    now = _time.monotonic()
                    if origin is None:
                        origin = (now, stamp)
                    wait = origin[0] + (stamp - origin[1]) - now
                    if wait > 0 and self.halt.wait(wait):
                        return
                image = image.copy()  # a decoder or driver may reuse its buffers
                with self.condition:
                    if self.item is not None:
                        self.dropped += 1
                    self.item = (index, stamp, image)
                    self.condition.notify()
            fault = producer.fault
        except Exception as error:  # the reader must end the stream, not the process
            fault = f"reading failed: {type(error).__name__}: {error}"
        finally:
            with self.condition:
                self.done = True
                self.fault = fault
                self.condition.notify()

    def items(self, tracker: Tracker) -> Iterator[tuple[int, float, NDArray]]:
        while True:
            with self.condition:
                while self.item is None and not self.done:
                    self.condition.wait(0.5)
                item, self.item = self.item, None
                tracker._dropped += self.dropped
                self.dropped = 0
            if item is None:
                return
            yield item

    def stop(self) -> bool:
        """Stop the reader; whether it has ended (a blocked device read may outlast the wait)."""
        self.halt.set()
        if self.thread is not None:
            self.thread.join(timeout=5.0)
            return not self.thread.is_alive()
        return True


# -- the tracker as the loop's measurement source ----------------------------------------------


class TrackedPlant:
    """A plant filmed by a camera and measured by a :class:`Tracker` (the plant protocol).

    Every ``1 / fps`` seconds of plant time (at :meth:`reset` and after the :meth:`step` that
    reaches the next frame time) it takes a frame, ``camera(plant)``, and runs the tracker on
    it. Each call returns a :class:`~cilia.plants.Measurement` with

    * ``q``: the tracker's curvatures of the latest *good* frame (1/m);
    * ``time``: that frame's exposure time (s; the wrapped plant's clock when it reports one,
      else the sum of the steps). Between frames the same measurement is returned with its old
      time stamp, which the loop reads as "no new frame";
    * ``tip``: the wrapped plant's own tip *now* (m; ``None`` if it reports none), not a camera
      measurement: the loop scores its metrics on the real cilium (DESIGN.md §10), and it reads
      a tip with a frame only when the frame's time stamp is new, i.e. at its exposure, when the
      two coincide.

    When the tracker fails on a frame (any flag), the last good measurement is held: ``q`` and
    its old time stamp are returned again, so the loop sees no new frame and its estimator
    predicts on; the frame counts in :attr:`held`. After ``max_lost`` seconds of plant time
    without a good frame :meth:`step` raises ``RuntimeError`` (the loop then stops with
    ``kind='plant'`` and the record so far). If the frame at :meth:`reset` fails there is
    nothing to hold and :meth:`reset` raises ``RuntimeError``.

    The tracker's processing time is wall time, not plant time: give the loop the camera's
    delivery delay with its sensing, e.g. ``Sensing(latency=1 / fps)`` for a frame arriving
    one frame late, the timing of ``Sensing.camera(fps)`` (whose ``rate`` must stay ``None``
    here: the frames are taken by this wrapper).

    Parameters
    ----------
    plant : object
        The filmed plant (``reset()``, ``step(pressure, dt)``).
    camera : callable
        ``camera(plant) -> image``: what the camera sees of ``plant`` now (grey or BGR).
    tracker : Tracker
        Measures the frames; :meth:`reset` resets it.
    fps : float [1/s]
        Frame rate (frames per second of plant time), finite and > 0.
    max_lost : float or None, optional [s]
        Longest time (of plant time) without a good frame, > 0; ``None`` holds forever.
        Default 1.

    Attributes
    ----------
    frames : int
        Frames taken since :meth:`reset` (its own included).
    held : int
        Of those, frames the tracker failed on (the last good measurement was held).
    last : TrackedFrame or None
        The tracker's result on the latest frame.
    """

    def __init__(
        self,
        plant: Any,
        camera: Callable[[Any], Any],
        tracker: Tracker,
        fps: float,
        *,
        max_lost: float | None = 1.0,
    ) -> None:
        for method in ("reset", "step"):
            if not callable(getattr(plant, method, None)):
                raise ValueError(f"plant must have a {method}() method")
        if not callable(camera):
            raise ValueError("camera must be a callable camera(plant) -> image")
        if not isinstance(tracker, Tracker):
            raise ValueError(f"tracker must be a cilia.vision.Tracker, got {type(tracker)}")
        if (
            isinstance(fps, bool)
            or not isinstance(fps, (int, float))
            or not (math.isfinite(fps) and fps > 0)
        ):
            raise ValueError(f"fps must be finite and > 0 (frames/s), got {fps!r}")
        if max_lost is not None and not (
            isinstance(max_lost, (int, float)) and not isinstance(max_lost, bool) and max_lost > 0
        ):
            raise ValueError(f"max_lost must be None or > 0 (s), got {max_lost!r}")
        self.plant = plant
        self.camera = camera
        self.tracker = tracker
        self.fps = float(fps)
        self.max_lost = None if max_lost is None else float(max_lost)
        self.frames = 0
        self.held = 0
        self.last: TrackedFrame | None = None
        self._next = 0
        self._clock = 0.0
        self._q: NDArray[np.float64] | None = None
        self._stamp = 0.0

    def _film(self, exposure: float) -> TrackedFrame:
        try:
            image = self.camera(self.plant)
        except Exception as error:
            raise RuntimeError(
                f"camera(plant) raised at t = {exposure:.6f} s: {type(error).__name__}: {error}"
            ) from error
        tracked = self.tracker.update(image, exposure, index=self._next)
        self.frames += 1
        self._next += 1
        self.last = tracked
        return tracked

    def reset(self) -> Measurement:
        """Reset the plant and the tracker, film the cilium at rest and return its measurement.

        Returns
        -------
        Measurement
            The tracker's curvatures ``q`` [1/m] of the first frame, the wrapped plant's tip
            [m] and the frame's time stamp [s] (the plant's clock, else 0).

        Raises
        ------
        RuntimeError
            If the tracker cannot measure that first frame (its flags are named).
        """
        inner = as_measurement(self.plant.reset(), "plant.reset()")
        self.tracker.reset()
        self.frames = 0
        self.held = 0
        self._next = 0
        self._clock = 0.0
        exposure = inner.time if inner.time is not None else 0.0
        tracked = self._film(exposure)
        if not tracked.ok:
            raise RuntimeError(
                f"the tracker could not measure the cilium at rest (flags "
                f"{tracked.flags.names()}): the loop needs a first measurement; check the "
                "camera, calibration and settings"
            )
        self._q, self._stamp = tracked.q.copy(), exposure
        return Measurement(q=self._q.copy(), tip=inner.tip, time=self._stamp)

    def step(self, pressure: Any, dt: float) -> Measurement:
        """Step the plant, film and track it if a frame is due, and return the latest good frame.

        See the class notes for what the measurement holds between frames and after a failed
        frame.

        Parameters
        ----------
        pressure : array_like, shape (2,) [Pa]
            Gauge pressures ``(P1, P2)``, passed to the wrapped plant's ``step``.
        dt : float [s]
            Duration of the step (plant time).

        Returns
        -------
        Measurement
            The latest good frame's curvatures ``q`` [1/m] and time stamp [s], with the
            wrapped plant's tip now [m].

        Raises
        ------
        RuntimeError
            If :meth:`reset` was not called, or no frame was good for ``max_lost`` seconds.
        """
        if self._q is None:
            raise RuntimeError("TrackedPlant.step() before reset()")
        inner = as_measurement(self.plant.step(pressure, dt), "plant.step()")
        self._clock += float(dt)
        if self._clock * self.fps >= self._next - 1e-6:
            exposure = inner.time if inner.time is not None else self._clock
            tracked = self._film(exposure)
            # A step longer than a frame interval takes one frame: the next is due after it.
            self._next = max(self._next, math.floor(self._clock * self.fps + 1e-6) + 1)
            if tracked.ok:
                self._q, self._stamp = tracked.q.copy(), exposure
            else:
                self.held += 1
                lost = exposure - self._stamp
                if self.max_lost is not None and lost > self.max_lost:
                    raise RuntimeError(
                        f"the tracker found no cilium for {lost:.3f} s > max_lost = "
                        f"{self.max_lost:g} s (last flags {tracked.flags.names()})"
                    )
        return Measurement(q=self._q.copy(), tip=inner.tip, time=self._stamp)


def pcc_camera(scene: Any, *, seed: int | None = 0) -> Callable[[Any], NDArray[np.uint8]]:
    """A camera for plants whose shape is PCC, for :class:`TrackedPlant`.

    The camera renders ``scene.image(q, rng)`` of the plant's true curvatures
    ``q = plant.state[:2]`` (1/m), with one random generator for the sensor noise of all its
    frames.

    Parameters
    ----------
    scene : cilia.render.Scene
        Camera, lighting and cilium (its lengths should be the plant's).
    seed : int or None, optional
        Seed of the sensor noise. Default 0.

    Raises
    ------
    ValueError
        If ``scene`` has no ``image(q, rng)`` method.

    Returns
    -------
    callable
        ``camera(plant) -> image`` (grey uint8); raises ``ValueError`` for a plant without a
        ``state`` of at least two finite numbers.
    """
    if not callable(getattr(scene, "image", None)):
        raise ValueError("scene must have an image(q, rng) method (a cilia.render.Scene)")
    rng = np.random.default_rng(seed)

    def camera(plant: Any) -> NDArray[np.uint8]:
        try:
            state = np.asarray(getattr(plant, "state", None), dtype=float).ravel()
        except (TypeError, ValueError):
            state = np.empty(0)
        if state.size < 2 or not np.all(np.isfinite(state[:2])):
            raise ValueError(
                "pcc_camera needs a plant with a state property starting with (q1, q2) in 1/m "
                "(e.g. cilia.plants.ModelPlant)"
            )
        return scene.image(state[:2], rng)

    return camera
