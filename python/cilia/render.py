"""Ground-truth videos of a PCC cilium: a dark silhouette on a backlit background.

The renderer is the test bench of the vision pipeline (:mod:`cilia.video`, DESIGN.md §8): it
draws the two-segment cilium whose centerline is the PCC backbone of :mod:`cilia.pcc`
(DESIGN.md §2-3), swept with a disc of the cilium's diameter (two offset curves joined by a
rounded or flat tip), standing on a rectangular holder behind its base. A camera looks at it
against a backlight with uneven illumination (vignette and a linear gradient), optical blur and
sensor noise, and the frames are written to a real video file with OpenCV. Optionally the valve
clicks of the pressure wave (:class:`cilia.Trapezoid`, :mod:`cilia.sync`) are written as audio:
a WAV file beside the video, or muxed into the container with PyAV.

:func:`realistic_trajectory` is the built-in curvature history: each segment follows the
trapezoidal pressure through a first-order lag, ``tau q' + q = q_max shape(t)``. It is an
assumption standing in for the paper's measured data (DESIGN.md §9): the defaults bend both
segments to about 1.92 rad (110 degrees) and rest straight for 40 % of every period.
"""

from __future__ import annotations

import contextlib
import math
import os
import warnings
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy import signal

from cilia import pcc
from cilia._io import atomic_path, temporary_path
from cilia.simulation import Trapezoid
from cilia.sync import write_wav
from cilia.video import Calibration

__all__ = [
    "RenderResult",
    "Scene",
    "click_track",
    "realistic_trajectory",
    "render_video",
]

# Codecs that opencv-python-headless writes on Linux without extra libraries (tested): MPEG-4
# part 2 in .mp4, Motion-JPEG in .avi, lossless FFV1 in .mkv or .avi.
_CODECS = {".mp4": "mp4v", ".avi": "MJPG", ".mkv": "FFV1", ".mov": "mp4v"}

# Sub-pixel precision of cv2.fillPoly vertices: coordinates are given in 1/16 px.
_SHIFT = 4

# Supersampling factor of the silhouette's coverage (edge positions exact to ~1/(2k) px).
_SUPERSAMPLE = 8


@dataclass(frozen=True)
class Scene:
    """Camera, lighting and cilium of a rendered video.

    Parameters
    ----------
    size : tuple of int
        ``(width, height)`` in pixels.
    scale : float
        Pixels per metre; the default puts the 8-mm cilium on 288 px.
    base : tuple of float or None
        Image position ``(u, v)`` of the centre of the cilium's base (px, ``v`` down). ``None``
        places it 20 % of the height behind the image centre along ``direction``.
    direction : float
        Image angle of the base tangent (model +y) in degrees, counter-clockwise from the image's
        +u axis as seen on screen: 90 is straight up.
    mirror : bool
        ``False``: the model's +x (where ``q > 0`` bends) is 90 degrees clockwise on screen from
        the base tangent (right of an upright cilium). ``True`` mirrors it.
    lengths : tuple of float
        Segment lengths ``(L1, L2)`` (m); base segment first.
    diameter : float
        Cilium diameter (m), > 0 and less than twice the smallest radius of curvature drawn.
    tip : {"round", "flat"}
        Tip shape: a half disc beyond ``L1 + L2`` or a flat cut at ``L1 + L2``.
    holder : tuple of float or None
        ``(width, depth)`` of the holder block behind the base (m); ``None`` for none.
    background, foreground : float
        Grey levels of the backlight at the image centre and of the cilium, in [0, 255].
    vignette : float
        Fractional darkening of the backlight at the image corners, in [0, 1).
    gradient : float
        Fractional change of the backlight across the image width (left to right), in (-1, 1).
    blur : float
        Standard deviation of the Gaussian optical blur (px), >= 0.
    noise : float
        Standard deviation of the additive sensor noise (grey levels), >= 0.
    samples : int
        Backbone points per segment on each edge of the drawn silhouette, >= 8.
    """

    size: tuple[int, int] = (640, 480)
    scale: float = 36e3
    base: tuple[float, float] | None = None
    direction: float = 90.0
    mirror: bool = False
    lengths: tuple[float, float] = (3e-3, 5e-3)
    diameter: float = 1e-3
    tip: str = "round"
    holder: tuple[float, float] | None = (1.6e-3, 0.8e-3)
    background: float = 205.0
    foreground: float = 40.0
    vignette: float = 0.25
    gradient: float = 0.1
    blur: float = 1.0
    noise: float = 4.0
    samples: int = 60

    def __post_init__(self) -> None:
        width, height = self.size
        if int(width) != width or int(height) != height or width < 16 or height < 16:
            raise ValueError(
                f"size must be two integers >= 16 (width, height px), got {self.size!r}"
            )
        if not (math.isfinite(self.scale) and self.scale > 0.0):
            raise ValueError(f"scale must be finite and > 0 (px/m), got {self.scale!r}")
        if self.base is not None and (
            len(self.base) != 2 or not all(math.isfinite(v) for v in self.base)
        ):
            raise ValueError(
                f"base must be None or two finite pixel coordinates, got {self.base!r}"
            )
        if not math.isfinite(self.direction):
            raise ValueError(f"direction must be a finite angle (deg), got {self.direction!r}")
        pcc.check_lengths(self.lengths)
        if not (math.isfinite(self.diameter) and self.diameter > 0.0):
            raise ValueError(f"diameter must be finite and > 0 (m), got {self.diameter!r}")
        if self.tip not in ("round", "flat"):
            raise ValueError(f"tip must be 'round' or 'flat', got {self.tip!r}")
        if self.holder is not None and (
            len(self.holder) != 2 or not all(math.isfinite(v) and v > 0.0 for v in self.holder)
        ):
            raise ValueError(f"holder must be None or (width, depth) > 0 in m, got {self.holder!r}")
        for name in ("background", "foreground"):
            value = getattr(self, name)
            if not (0.0 <= value <= 255.0):
                raise ValueError(f"{name} must be a grey level in [0, 255], got {value!r}")
        if not (0.0 <= self.vignette < 1.0):
            raise ValueError(f"vignette must be in [0, 1), got {self.vignette!r}")
        if not (-1.0 < self.gradient < 1.0):
            raise ValueError(f"gradient must be in (-1, 1), got {self.gradient!r}")
        if not (math.isfinite(self.blur) and self.blur >= 0.0):
            raise ValueError(f"blur must be finite and >= 0 (px), got {self.blur!r}")
        if not (math.isfinite(self.noise) and self.noise >= 0.0):
            raise ValueError(f"noise must be finite and >= 0 (grey levels), got {self.noise!r}")
        if int(self.samples) != self.samples or self.samples < 8:
            raise ValueError(f"samples must be an integer >= 8, got {self.samples!r}")

    @property
    def base_px(self) -> tuple[float, float]:
        """The base position in the image (px), resolving the default."""
        if self.base is not None:
            return (float(self.base[0]), float(self.base[1]))
        width, height = self.size
        angle = math.radians(self.direction)
        # Image v points down, so the on-screen direction (cos, sin) is (cos, -sin) in (u, v).
        return (
            width / 2.0 - 0.2 * height * math.cos(angle),
            height / 2.0 + 0.2 * height * math.sin(angle),
        )

    def calibration(self) -> Calibration:
        """The exact calibration of this scene, for :func:`cilia.video.extract`."""
        return Calibration(
            scale=self.scale,
            base=self.base_px,
            direction=self.direction,
            lengths=self.lengths,
            diameter=self.diameter,
            mirror=self.mirror,
            tip=self.tip,
        )

    def outline(self, q: ArrayLike, shrink: float = 0.0) -> NDArray[np.float64]:
        """The silhouette's outline (holder and cilium) in model coordinates.

        Parameters
        ----------
        q : array_like, shape (2,)
            Curvatures (1/m).
        shrink : float
            Inward offset of the whole outline (m), >= 0.

        Returns
        -------
        ndarray, shape (M, 2)
            Closed polygon (m), counter-clockwise in the model frame.
        """
        length1, length2 = self.lengths
        radius = self.diameter / 2.0 - shrink
        s = np.concatenate(
            [
                np.linspace(0.0, length1, self.samples, endpoint=False),
                np.linspace(length1, length1 + length2, self.samples),
            ]
        )
        q = np.asarray(q, dtype=float)
        centre = pcc.points(s, q, self.lengths)
        phi = pcc.tangent_angle(s, q, self.lengths)
        # Unit normal toward +x of the local tangent (sin phi, cos phi) (DESIGN.md §2).
        normal = np.stack([np.cos(phi), -np.sin(phi)], axis=-1)
        plus = centre + radius * normal
        minus = centre - radius * normal
        end, end_normal = centre[-1], normal[-1]
        end_tangent = np.array([np.sin(phi[-1]), np.cos(phi[-1])])
        if self.tip == "round":
            # Half disc from the +x edge over the tip to the -x edge.
            alpha = np.linspace(0.0, np.pi, 24)[1:-1]
            cap = end + radius * (
                np.cos(alpha)[:, None] * end_normal + np.sin(alpha)[:, None] * end_tangent
            )
        else:
            cap = np.empty((0, 2))
        parts = [plus, cap, minus[::-1]]
        if self.holder is not None:
            parts.append(self._holder_polygon(shrink))
        return np.concatenate(parts)

    def coverage(self, q: ArrayLike) -> NDArray[np.uint8]:
        """Silhouette coverage per pixel (0 background, 255 cilium), before blur.

        Coverage is the fraction of each pixel inside the outline, by supersampling: OpenCV's
        anti-aliased polygons are biased (an edge at v = 222.3 comes out near 221.3 on one side
        and 258.6 instead of 258.3 on the other, a third of a pixel of lateral bias), which would
        be ground-truth error. The polygon is filled without anti-aliasing on a grid
        ``_SUPERSAMPLE`` times finer over its bounding box, then averaged down (INTER_AREA).
        """
        width, height = self.size
        canvas = np.zeros((height, width), dtype=np.uint8)
        q = np.asarray(q, dtype=float)
        k = _SUPERSAMPLE
        # cv2.fillPoly fills whole fine pixels from round(a) to round(b) inclusive, half a fine
        # pixel beyond the outline on every side: draw the outline that much smaller.
        shrink = 0.5 / (k * self.scale)
        if not np.all(np.isfinite(q)):
            # A frame without a cilium (it left the view): only the holder, if any.
            if self.holder is None:
                return canvas
            polygon = self._holder_polygon(shrink)
        else:
            polygon = self.outline(q, shrink=shrink)
        pixels = self.calibration().to_image(polygon)
        low = np.maximum(np.floor(pixels.min(axis=0)).astype(int) - 2, 0)
        high = np.minimum(np.ceil(pixels.max(axis=0)).astype(int) + 3, [width, height])
        if np.any(high <= low):
            return canvas
        box = high - low
        fine = np.zeros((box[1] * k, box[0] * k), dtype=np.uint8)
        # Output pixel i spans [i - 0.5, i + 0.5]; its k fine pixels are centred at
        # k (x - low + 0.5) - 0.5 in fine coordinates.
        local = k * (pixels - low + 0.5) - 0.5
        vertices = np.round(local * (1 << _SHIFT)).astype(np.int32)
        cv2.fillPoly(fine, [vertices], 255, lineType=cv2.LINE_8, shift=_SHIFT)
        canvas[low[1] : high[1], low[0] : high[0]] = cv2.resize(
            fine, (int(box[0]), int(box[1])), interpolation=cv2.INTER_AREA
        )
        return canvas

    def _holder_polygon(self, shrink: float = 0.0) -> NDArray[np.float64]:
        assert self.holder is not None
        half_width, depth = self.holder[0] / 2.0 - shrink, self.holder[1] - 2.0 * shrink
        top = -shrink
        return np.array(
            [
                [-half_width, top],
                [-half_width, top - depth],
                [half_width, top - depth],
                [half_width, top],
            ]
        )

    def image(self, q: ArrayLike, rng: np.random.Generator | None = None) -> NDArray[np.uint8]:
        """One grey frame: backlight dimmed by the blurred silhouette, plus sensor noise.

        Parameters
        ----------
        q : array_like, shape (2,)
            Curvatures (1/m); NaN draws no cilium.
        rng : numpy.random.Generator, optional
            Noise source; a fresh unseeded one when omitted.

        Returns
        -------
        ndarray, shape (height, width), uint8
        """
        noise = None
        if self.noise > 0.0:
            rng = rng if rng is not None else np.random.default_rng()
            noise = rng.standard_normal((self.size[1], self.size[0]), dtype=np.float32)
        return self._compose(q, noise)

    def _compose(self, q: ArrayLike, noise: NDArray[np.float32] | None) -> NDArray[np.uint8]:
        alpha = self.coverage(q)
        if self.blur > 0.0:
            alpha = cv2.GaussianBlur(alpha, (0, 0), self.blur)
        light = self._light
        # light - (light - dark) * coverage
        image = light - (light - np.float32(self.foreground)) * (alpha * np.float32(1.0 / 255.0))
        if noise is not None:
            image += noise * np.float32(self.noise)
        np.clip(image, 0.0, 255.0, out=image)
        return np.rint(image).astype(np.uint8)

    @cached_property
    def _light(self) -> NDArray[np.float32]:
        # Once per scene (cached_property writes the instance dict, which a frozen dataclass
        # allows).
        return self.lighting()

    def lighting(self) -> NDArray[np.float32]:
        """Backlight grey level per pixel (vignette times gradient)."""
        width, height = self.size
        u = (np.arange(width, dtype=np.float32) - (width - 1) / 2.0) / (width / 2.0)
        v = (np.arange(height, dtype=np.float32) - (height - 1) / 2.0) / (height / 2.0)
        radius2 = (u[None, :] ** 2 + v[:, None] ** 2) / 2.0
        light = (1.0 - self.vignette * radius2) * (1.0 + 0.5 * self.gradient * u[None, :])
        return (self.background * light).astype(np.float32)


@dataclass(frozen=True)
class RenderResult:
    """Ground truth of a rendered video.

    Attributes
    ----------
    path : Path
        The video file.
    times : ndarray, shape (N,)
        Frame times (s), ``frame / fps``.
    q : ndarray, shape (N, 2)
        True curvatures per frame (1/m); NaN where the cilium was not drawn.
    fps : float
        Frame rate (Hz).
    scene : Scene
        Camera, lighting and cilium.
    calibration : Calibration
        Exact pixel scale and base pose, for the extractor.
    clicks : ndarray
        Valve click times written to the audio track (s); empty without audio.
    audio_path : Path or None
        The WAV file, the video itself when muxed, or ``None``.
    """

    path: Path
    times: NDArray[np.float64]
    q: NDArray[np.float64]
    fps: float
    scene: Scene
    calibration: Calibration
    clicks: NDArray[np.float64] = field(default_factory=lambda: np.empty(0))
    audio_path: Path | None = None


def realistic_trajectory(
    times: ArrayLike,
    schedule: Trapezoid | None = None,
    *,
    lengths: Sequence[float] = (3e-3, 5e-3),
    bending: Sequence[float] = (1.92, 1.92),
    time_constants: Sequence[float] = (0.08, 0.04),
) -> NDArray[np.float64]:
    """Curvatures of a cilium following a trapezoidal pressure through first-order lags.

    ``tau_i q_i' + q_i = (bending_i / L_i) shape(t)``, starting straight at rest. With the
    default schedule (8-s period, 10/40/10 % rise/hold/fall) both segments bend to about
    1.92 rad (110 degrees) and rest straight for the last 40 % of every period.

    Parameters
    ----------
    times : array_like, shape (N,)
        Increasing times (s), >= 0.
    schedule : Trapezoid, optional
        Pressure timing; ``Trapezoid()`` when omitted (its amplitude is ignored: the peak
        bending is ``bending``).
    lengths : sequence of float
        ``(L1, L2)`` (m).
    bending : sequence of float
        Peak bending angles ``q_i L_i`` (rad); negative bends toward -x.
    time_constants : sequence of float
        Lags ``tau_i`` (s), > 0.

    Returns
    -------
    ndarray, shape (N, 2)
        Curvatures (1/m).
    """
    times = np.asarray(times, dtype=float)
    if times.ndim != 1 or times.size == 0 or not np.all(np.isfinite(times)):
        raise ValueError("times must be a non-empty 1-D array of finite times (s)")
    if np.any(np.diff(times) <= 0.0) or times[0] < 0.0:
        raise ValueError("times must be increasing and >= 0 (s)")
    length1, length2 = pcc.check_lengths(lengths)
    bending = np.asarray(bending, dtype=float)
    taus = np.asarray(time_constants, dtype=float)
    if bending.shape != (2,) or not np.all(np.isfinite(bending)):
        raise ValueError(f"bending must be two finite angles (rad), got {bending!r}")
    if taus.shape != (2,) or not np.all(np.isfinite(taus)) or np.any(taus <= 0.0):
        raise ValueError(f"time_constants must be two finite lags > 0 (s), got {taus!r}")
    schedule = schedule or Trapezoid()
    # Fine grid from 0: the lag starts at rest. The input is sampled mid-step, which makes the
    # zero-order-hold recursion second-order accurate (error ~1e-7 of the range for dt = 1e-4 s).
    dt = min(1e-4, float(taus.min()) / 50.0)
    steps = math.ceil(times[-1] / dt) + 2
    grid = np.arange(steps) * dt
    drive = schedule.shape(grid - dt / 2.0)
    q = np.empty((times.size, 2))
    for i, (tau, peak) in enumerate(zip(taus, bending / np.array([length1, length2]), strict=True)):
        decay = math.exp(-dt / tau)
        response = signal.lfilter([1.0 - decay], [1.0, -decay], drive)
        response[0] = 0.0
        q[:, i] = peak * np.interp(times, grid, response)
    return q


def click_track(
    clicks: ArrayLike,
    duration: float,
    rate: int = 44100,
    *,
    level: float = 0.5,
    noise: float = 0.005,
    frequency: float = 3000.0,
    decay: float = 4e-3,
    seed: int | None = 0,
) -> NDArray[np.float64]:
    """A synthetic audio track with a valve click at each given time.

    Each click is a decaying burst (a tone plus broadband noise, sharp attack, exponential
    decay); the background is white noise.

    Parameters
    ----------
    clicks : array_like
        Click times (s).
    duration : float
        Track length (s), > 0.
    rate : int
        Sample rate (Hz), > 0.
    level, noise : float
        Click peak and background noise standard deviation, relative to full scale.
    frequency : float
        Tone of the click (Hz).
    decay : float
        Decay time constant (s), > 0.
    seed : int or None
        Noise seed.

    Returns
    -------
    ndarray, shape (round(duration * rate),)
        Samples in [-1, 1].
    """
    if not (math.isfinite(duration) and duration > 0.0):
        raise ValueError(f"duration must be finite and > 0 (s), got {duration!r}")
    if int(rate) != rate or rate <= 0:
        raise ValueError(f"rate must be a positive integer (Hz), got {rate!r}")
    if not (decay > 0.0):
        raise ValueError(f"decay must be > 0 (s), got {decay!r}")
    rng = np.random.default_rng(seed)
    count = round(duration * rate)
    track = noise * rng.standard_normal(count)
    span = round(8 * decay * rate)
    local = np.arange(span) / rate
    for time in np.asarray(clicks, dtype=float).ravel():
        start = math.ceil(time * rate)
        if start >= count or start < 0:
            continue
        # Sub-sample onset: the burst starts at `time` exactly.
        t = local + (start / rate - time)
        burst = np.exp(-t / decay) * (
            0.7 * np.sin(2 * np.pi * frequency * t) + 0.3 * rng.standard_normal(span)
        )
        stop = min(count, start + span)
        track[start:stop] += level * burst[: stop - start]
    return np.clip(track, -1.0, 1.0)


def render_video(
    path: str | Path,
    q: ArrayLike,
    *,
    fps: float = 25.0,
    scene: Scene | None = None,
    schedule: Trapezoid | None = None,
    audio: str = "none",
    audio_rate: int = 44100,
    codec: str | None = None,
    seed: int | None = 0,
) -> RenderResult:
    """Render a curvature trajectory to a video file.

    Parameters
    ----------
    path : str or Path
        Output video; the container follows the suffix (``.mp4``: MPEG-4 part 2, ``.avi``:
        Motion-JPEG, ``.mkv``: lossless FFV1) unless ``codec`` is given.
    q : array_like, shape (N, 2)
        Curvatures per frame (1/m); a row with NaN draws no cilium (only the holder).
    fps : float
        Frame rate (Hz), > 0.
    scene : Scene, optional
        Camera, lighting and cilium; ``Scene()`` when omitted.
    schedule : Trapezoid, optional
        Valve timing for the click track (its ``delay`` is the video time of the first rise).
        Required unless ``audio == "none"``.
    audio : {"none", "wav", "mux"}
        ``"wav"`` writes ``<path>.wav`` beside the video; ``"mux"`` muxes the clicks into the
        video container with PyAV (AAC in .mp4/.mov, 16-bit PCM in .avi/.mkv), falling back
        to the WAV with a RuntimeWarning if the container refuses (``audio_path`` says which).
    audio_rate : int
        Audio sample rate (Hz).
    codec : str, optional
        FourCC for ``cv2.VideoWriter``.
    seed : int or None
        Seed of the sensor noise.

    Returns
    -------
    RenderResult

    Raises
    ------
    ValueError
        For bad arguments, or if OpenCV cannot open a writer for the container and codec.
    """
    path = Path(path)
    scene = scene or Scene()
    q = np.asarray(q, dtype=float)
    if q.ndim != 2 or q.shape[1] != 2 or q.shape[0] == 0:
        raise ValueError(f"q must have shape (N, 2) with N >= 1 (1/m), got {q.shape}")
    if not (math.isfinite(fps) and fps > 0.0):
        raise ValueError(f"fps must be finite and > 0 (Hz), got {fps!r}")
    if audio not in ("none", "wav", "mux"):
        raise ValueError(f"audio must be 'none', 'wav' or 'mux', got {audio!r}")
    if audio != "none" and schedule is None:
        raise ValueError("schedule is required when audio is 'wav' or 'mux'")
    fourcc = codec or _CODECS.get(path.suffix.lower())
    if fourcc is None or len(fourcc) != 4:
        raise ValueError(
            f"codec must be a 4-character FourCC, or path must end in one of {sorted(_CODECS)}; "
            f"got path suffix {path.suffix!r}, codec {codec!r}"
        )
    if path.is_dir():
        raise ValueError(f"{str(path)!r} is a folder; give a video file name")
    width, height = scene.size
    # Every file is written under a temporary name and renamed into place once complete, so an
    # interrupted render leaves neither a truncated video nor temporary files behind.
    with contextlib.ExitStack() as stack:
        frames_path = stack.enter_context(
            temporary_path(path) if audio == "mux" else atomic_path(path)
        )
        writer = cv2.VideoWriter(
            str(frames_path), cv2.VideoWriter_fourcc(*fourcc), fps, (width, height), False
        )
        if not writer.isOpened():
            raise ValueError(f"OpenCV cannot write {fourcc!r} video to {str(path)!r}")
        rng = np.random.default_rng(seed)
        bank = _NoiseBank((height, width), rng) if scene.noise > 0.0 else None
        try:
            for row in q:
                writer.write(scene._compose(row, bank.sample() if bank is not None else None))
        finally:
            writer.release()

        times = np.arange(q.shape[0]) / fps
        duration = q.shape[0] / fps
        clicks = np.empty(0)
        audio_path: Path | None = None
        if audio != "none":
            assert schedule is not None
            clicks = schedule.switch_times(0.0, duration)
            track = click_track(clicks, duration, audio_rate, seed=seed)
            if audio == "wav":
                audio_path = write_wav(path.with_suffix(path.suffix + ".wav"), track, audio_rate)
            else:
                import av  # imported here: PyAV is only needed for muxing

                try:
                    with atomic_path(path) as muxed:
                        _mux_audio(frames_path, muxed, track, audio_rate)
                    audio_path = path
                except (av.error.FFmpegError, ValueError) as error:
                    # Keep the video as OpenCV wrote it and the clicks beside it.
                    os.replace(frames_path, path)
                    audio_path = write_wav(
                        path.with_suffix(path.suffix + ".wav"), track, audio_rate
                    )
                    warnings.warn(
                        f"muxing audio into {str(path)!r} failed ({error}); clicks written to "
                        f"{str(audio_path)!r} instead",
                        RuntimeWarning,
                        stacklevel=2,
                    )
    return RenderResult(
        path=path,
        times=times,
        q=q.copy(),
        fps=float(fps),
        scene=scene,
        calibration=scene.calibration(),
        clicks=clicks,
        audio_path=audio_path,
    )


class _NoiseBank:
    """Unit Gaussian noise frames, fast: random windows into a few larger noise fields.

    Drawing 300 k normal variates costs ~3.5 ms, more than the rest of a frame. A window at a
    random offset into one of a few fields drawn once is a fresh-looking noise frame for free
    (a view, no copy); with 8 fields and 64 x 64 offsets no two frames of a video need share
    a pattern at the same place.
    """

    def __init__(
        self, shape: tuple[int, int], rng: np.random.Generator, fields: int = 8, margin: int = 64
    ) -> None:
        self.shape = shape
        self.rng = rng
        self.margin = margin
        self.fields = rng.standard_normal(
            (fields, shape[0] + margin, shape[1] + margin), dtype=np.float32
        )

    def sample(self) -> NDArray[np.float32]:
        k = int(self.rng.integers(self.fields.shape[0]))
        dy, dx = (int(v) for v in self.rng.integers(self.margin, size=2))
        return self.fields[k, dy : dy + self.shape[0], dx : dx + self.shape[1]]


def _mux_audio(video_path: Path, output: Path, track: NDArray[np.float64], rate: int) -> None:
    """Copy the video stream of ``video_path`` and add ``track`` as audio, into ``output``."""
    import av

    audio_codec = "aac" if output.suffix.lower() in (".mp4", ".mov", ".m4v") else "pcm_s16le"
    with av.open(str(video_path)) as source, av.open(str(output), "w") as target:
        video_in = source.streams.video[0]
        video_out = target.add_stream_from_template(video_in)
        audio_out = target.add_stream(audio_codec, rate=rate, layout="mono")
        for packet in source.demux(video_in):
            if packet.dts is None:  # the demuxer's flush packet
                continue
            packet.stream = video_out
            target.mux(packet)
        sample_format = audio_out.codec_context.format.name
        chunk = 1024
        for start in range(0, track.size, chunk):
            piece = track[start : start + chunk]
            if sample_format.startswith("s16"):
                data = np.round(piece * 32767.0).astype(np.int16)[None, :]
                frame = av.AudioFrame.from_ndarray(data, format="s16", layout="mono")
            else:
                data = piece.astype(np.float32)[None, :]
                frame = av.AudioFrame.from_ndarray(data, format="fltp", layout="mono")
            frame.sample_rate = rate
            frame.pts = start
            for packet in audio_out.encode(frame):
                target.mux(packet)
        for packet in audio_out.encode(None):
            target.mux(packet)
