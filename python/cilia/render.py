"""Ground-truth videos of a PCC cilium: a dark silhouette on a backlit background.

The renderer is the test bench of the vision pipeline (:mod:`cilia.video`, DESIGN.md §8): it
draws the two-segment cilium whose centerline is the PCC backbone of :mod:`cilia.pcc`
(DESIGN.md §2-3), swept with a disc of the cilium's diameter (two offset curves joined by a
rounded or flat tip), standing on a rectangular holder behind its base. A camera looks at it
against a backlight with uneven illumination (vignette and a linear gradient), optical blur and
sensor noise, and the frames are written to a real video file with OpenCV. Optionally the valve
clicks of the pressure wave (:class:`cilia.Trapezoid`, :mod:`cilia.sync`) are written as audio:
a WAV file beside the video, or muxed into the container with PyAV.

The conditions of a real rig are optional :class:`Scene` fields, all off by default (a default
scene renders as before, bit for bit): a substrate behind the base face (a half-plane with a
tilted face, exact coverage), particles and bubbles drifting behind the cilium, a slow drift of
the illumination, and a camera not quite perpendicular to the cilium's plane (a homography, as
:class:`cilia.video.Calibration` takes it; :func:`perspective` makes one). Motion blur
integrates ``subframes`` renderings over the exposure (:func:`render_video`), and
:meth:`Scene.target_image` draws a chessboard calibration target with known corners.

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
from collections.abc import Callable, Sequence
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
    "perspective",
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

# Particles: radius range (px), patch side that holds the largest one with its anti-aliased
# rim (px), margin beyond the frame over which they wrap (px), and the fraction of the way from
# the foreground to the background grey of discs, bubble rims; bubble centres' gain.
_PARTICLE_RADII = (1.5, 5.0)
_PARTICLE_PATCH = 13
_PARTICLE_MARGIN = 8.0
_PARTICLE_LEVELS = (0.15, 0.75)
_BUBBLE_RIM_LEVEL = 0.25
_BUBBLE_GAIN = 1.15


@dataclass(frozen=True)
class Scene:
    """Camera, lighting and cilium of a rendered video.

    Layers from back to front: the backlight, the substrate, the particles, the cilium and its
    holder. The scene is drawn in the rectified image (the view of a camera perpendicular to the
    cilium's plane), warped to the camera image by ``homography``, blurred and noised.

    Parameters
    ----------
    size : tuple of int [px]
        ``(width, height)``, each >= 16. Default ``(640, 480)``.
    scale : float [px/m]
        Pixels per metre, > 0; the default 36e3 puts the 8-mm cilium on 288 px.
    base : tuple of float or None [px]
        Image position ``(u, v)`` of the centre of the cilium's base (``v`` down), in the
        rectified image. ``None`` (default) places it 20 % of the height behind the image
        centre along ``direction``.
    direction : float [deg]
        Image angle of the base tangent (model +y), counter-clockwise from the image's +u axis
        as seen on screen: 90 (default) is straight up.
    mirror : bool
        ``False`` (default): the model's +x (where ``q > 0`` bends) is 90 degrees clockwise on
        screen from the base tangent (right of an upright cilium). ``True`` mirrors it.
    lengths : tuple of float [m]
        Segment lengths ``(L1, L2)``; base segment first. Default ``(3e-3, 5e-3)``.
    diameter : float [m]
        Cilium diameter, > 0 and less than twice the smallest radius of curvature drawn.
        Default 1e-3.
    tip : {"round", "flat"}
        Tip shape: a half disc beyond ``L1 + L2`` (default) or a flat cut at ``L1 + L2``.
    holder : tuple of float or None [m]
        ``(width, depth)`` of the holder block behind the base, each > 0, drawn at the
        foreground grey; ``None`` for none. Default ``(1.6e-3, 0.8e-3)``.
    background, foreground : float [grey level]
        Grey levels of the backlight at the image centre and of the cilium, in [0, 255].
        Defaults 205 and 40.
    vignette : float [-]
        Fractional darkening of the backlight at the image corners, in [0, 1) (quadratic in the
        distance from the centre: 0.6 leaves 40 % of ``background`` in the corners). Default
        0.25.
    gradient : float [-]
        Fractional change of the backlight across the image width (left to right), in (-1, 1).
        Default 0.1.
    blur : float [px]
        Standard deviation of the Gaussian optical blur, >= 0. Default 1.
    noise : float [grey level]
        Standard deviation of the additive sensor noise, >= 0. Default 4.
    samples : int
        Backbone points per segment on each edge of the drawn silhouette, >= 8. Default 60.
    substrate : float or None [grey level]
        Grey level in [0, 255] of a substrate (or a holder wider than the frame) that fills the
        half-plane behind the base face across the whole frame, in front of the backlight and
        behind the cilium; ``None`` (default) for none. It is uniform (the backlight's vignette
        and gradient do not apply to it; ``drift`` does) and may be darker than the cilium or
        brighter than the backlight. Its edge has exact area coverage.
    substrate_tilt : float [deg]
        Angle of the substrate's face line from the model +x axis (positive toward model +y),
        in (-45, 45); the face passes through the centre of the base. Default 0.
    particles : int
        Number of particles drifting in the fluid, >= 0 (default 0): dark discs of radius
        1.5-5 px with a grey between ``foreground`` and ``background`` (as transmissions of the
        light behind them), and every third one a bubble (a centre 15 % brighter than the light
        behind it and a dark rim about 1 px wide). They lie behind the cilium. Their tracks are
        drawn from a seed (:meth:`particle_states`), so a video is reproducible.
    particle_speed : float [px/s]
        Typical particle speed, >= 0: each particle moves on a straight line at a constant
        speed uniform in [0.5, 1.5] times this (1-3 px per frame at 25 fps by default, 50),
        wrapping around the frame edges.
    drift : float [-]
        Amplitude of the slow illumination drift, in [0, 1): the backlight and the substrate
        are multiplied by ``1 + drift sin(2 pi t / drift_period)`` at frame time ``t`` (s).
        Default 0.
    drift_period : float [s]
        Period of the drift, > 0. Default 7.
    homography : tuple of 9 float or None [-]
        Row-major 3x3 ``H`` mapping camera-image px to rectified-image px,
        ``[u', v', w']^T = H [u, v, 1]^T``, as :class:`cilia.video.Calibration` takes it (see
        :func:`perspective`); ``scale``, ``base`` and ``direction`` are in the rectified image.
        It must be invertible and keep the whole frame in front of its horizon. The rectified
        rendering is warped to the camera image (``dst(x) = src(H x)``, bilinear, replicated
        border) before blur and noise. ``None`` (default): a perpendicular camera.

    Raises
    ------
    ValueError
        If a field is out of its range.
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
    substrate: float | None = None
    substrate_tilt: float = 0.0
    particles: int = 0
    particle_speed: float = 50.0
    drift: float = 0.0
    drift_period: float = 7.0
    homography: tuple[float, ...] | None = None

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
        if self.substrate is not None and not (0.0 <= self.substrate <= 255.0):
            raise ValueError(
                f"substrate must be None or a grey level in [0, 255], got {self.substrate!r}"
            )
        if not (-45.0 < self.substrate_tilt < 45.0):
            raise ValueError(
                f"substrate_tilt must be an angle in (-45, 45) (deg), got {self.substrate_tilt!r}"
            )
        if (
            isinstance(self.particles, bool)
            or int(self.particles) != self.particles
            or self.particles < 0
        ):
            raise ValueError(f"particles must be an integer >= 0 (count), got {self.particles!r}")
        if not (math.isfinite(self.particle_speed) and self.particle_speed >= 0.0):
            raise ValueError(
                f"particle_speed must be finite and >= 0 (px/s), got {self.particle_speed!r}"
            )
        if not (0.0 <= self.drift < 1.0):
            raise ValueError(
                f"drift must be in [0, 1) (fraction of the backlight), got {self.drift!r}"
            )
        if not (math.isfinite(self.drift_period) and self.drift_period > 0.0):
            raise ValueError(f"drift_period must be finite and > 0 (s), got {self.drift_period!r}")
        if self.homography is not None:
            object.__setattr__(self, "homography", _check_homography(self.homography, self.size))

    @property
    def base_px(self) -> tuple[float, float]:
        """The base position in the rectified image, resolving the default.

        A tuple ``(u, v)`` [px]: ``base``, or, when it is ``None``, the point 20 % of the
        height behind the image centre along ``direction``.
        """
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
        """The exact calibration of this scene, homography and substrate included.

        For :func:`cilia.video.extract`: a substrate across the frame is a holder zone of
        unbounded half-width whose face is tilted by ``substrate_tilt``.

        Returns
        -------
        Calibration
            The scene's scale, base (:attr:`base_px`), direction, geometry and homography.
        """
        return Calibration(
            scale=self.scale,
            base=self.base_px,
            direction=self.direction,
            lengths=self.lengths,
            diameter=self.diameter,
            mirror=self.mirror,
            tip=self.tip,
            homography=self.homography,
            holder_halfwidth=math.inf if self.substrate is not None else None,
            face_tilt=self.substrate_tilt if self.substrate is not None else 0.0,
        )

    def to_rectified(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Map model points ``(x, y)`` to rectified-image points ``(u, v)``.

        Without a homography the rectified image is the camera image; with one,
        ``self.calibration().to_image(xy)`` is ``H^-1`` applied to this.

        Parameters
        ----------
        xy : array_like, shape (..., 2) [m]
            Model points (DESIGN.md §2 frame).

        Returns
        -------
        ndarray, shape (..., 2) [px]
            The points in the rectified image.
        """
        xy = np.asarray(xy, dtype=float)
        angle = math.radians(self.direction)
        side = -1.0 if self.mirror else 1.0
        tangent = np.array([math.cos(angle), -math.sin(angle)])
        lateral = side * np.array([math.sin(angle), math.cos(angle)])
        return np.asarray(self.base_px) + self.scale * (
            xy[..., 0:1] * lateral + xy[..., 1:2] * tangent
        )

    def outline(self, q: ArrayLike, shrink: float = 0.0) -> NDArray[np.float64]:
        """The silhouette's outline (holder and cilium) in model coordinates.

        Parameters
        ----------
        q : array_like, shape (2,) [1/m]
            Curvatures ``(q1, q2)``.
        shrink : float, optional [m]
            Inward offset of the whole outline, >= 0. Default 0.

        Returns
        -------
        ndarray, shape (M, 2) [m]
            Closed polygon, counter-clockwise in the model frame.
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
        """Silhouette coverage per pixel of the rectified image, before blur.

        Coverage is the fraction of each pixel inside the outline, by supersampling: OpenCV's
        anti-aliased polygons are biased (an edge at v = 222.3 comes out near 221.3 on one side
        and 258.6 instead of 258.3 on the other, a third of a pixel of lateral bias), which would
        be ground-truth error. The polygon is filled without anti-aliasing on a grid
        ``_SUPERSAMPLE`` (8) times finer over its bounding box, then averaged down
        (INTER_AREA).

        Parameters
        ----------
        q : array_like, shape (2,) [1/m]
            Curvatures ``(q1, q2)``; NaN covers only the holder (if any).

        Returns
        -------
        ndarray of uint8, shape (height, width) [-]
            Coverage times 255: 0 background, 255 cilium or holder.
        """
        width, height = self.size
        canvas = np.zeros((height, width), dtype=np.uint8)
        patch = self._coverage_patch(q)
        if patch is not None:
            (u0, v0), (u1, v1), values = patch
            canvas[v0:v1, u0:u1] = values
        return canvas

    def _coverage_patch(
        self, q: ArrayLike
    ) -> tuple[tuple[int, int], tuple[int, int], NDArray[np.uint8]] | None:
        """Coverage over the silhouette's bounding box: ``(low, high, values)``, ``values``
        covering pixels ``low <= (u, v) < high``; ``None`` when nothing is in the frame."""
        width, height = self.size
        q = np.asarray(q, dtype=float)
        k = _SUPERSAMPLE
        # cv2.fillPoly fills whole fine pixels from round(a) to round(b) inclusive, half a fine
        # pixel beyond the outline on every side: draw the outline that much smaller.
        shrink = 0.5 / (k * self.scale)
        if not np.all(np.isfinite(q)):
            # A frame without a cilium (it left the view): only the holder, if any.
            if self.holder is None:
                return None
            polygon = self._holder_polygon(shrink)
        else:
            polygon = self.outline(q, shrink=shrink)
        pixels = self.to_rectified(polygon)
        low = np.maximum(np.floor(pixels.min(axis=0)).astype(int) - 2, 0)
        high = np.minimum(np.ceil(pixels.max(axis=0)).astype(int) + 3, [width, height])
        if np.any(high <= low):
            return None
        box = high - low
        fine = np.zeros((box[1] * k, box[0] * k), dtype=np.uint8)
        # Output pixel i spans [i - 0.5, i + 0.5]; its k fine pixels are centred at
        # k (x - low + 0.5) - 0.5 in fine coordinates.
        local = k * (pixels - low + 0.5) - 0.5
        vertices = np.round(local * (1 << _SHIFT)).astype(np.int32)
        cv2.fillPoly(fine, [vertices], 255, lineType=cv2.LINE_8, shift=_SHIFT)
        values = cv2.resize(fine, (int(box[0]), int(box[1])), interpolation=cv2.INTER_AREA)
        return (int(low[0]), int(low[1])), (int(high[0]), int(high[1])), values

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

    def image(
        self,
        q: ArrayLike,
        rng: np.random.Generator | None = None,
        time: float = 0.0,
        *,
        particle_seed: int | None = 0,
    ) -> NDArray[np.uint8]:
        """One grey frame of the camera: the scene's layers, warped, blurred and noised.

        Parameters
        ----------
        q : array_like, shape (2,) [1/m]
            Curvatures ``(q1, q2)``; NaN draws no cilium (only the holder).
        rng : numpy.random.Generator, optional
            Noise source; a fresh unseeded one when omitted.
        time : float, optional [s]
            Frame time, finite: where the particles are and the phase of the drift. Default 0.
        particle_seed : int or None, optional
            Seed of the particles' tracks (:meth:`particle_states`); :func:`render_video` uses
            its ``seed``. ``None`` draws fresh tracks. Default 0.

        Returns
        -------
        ndarray of uint8, shape (height, width) [grey level]
            The camera frame.

        Raises
        ------
        ValueError
            If ``time`` is not finite.
        """
        if not math.isfinite(time):
            raise ValueError(f"time must be finite (s), got {time!r}")
        noise = None
        if self.noise > 0.0:
            rng = rng if rng is not None else np.random.default_rng()
            noise = rng.standard_normal((self.size[1], self.size[0]), dtype=np.float32)
        q = np.asarray(q, dtype=float).reshape(1, 2)
        return self._frame(q, np.array([float(time)]), noise, particle_seed)

    def _frame(
        self,
        q: NDArray[np.float64],
        times: NDArray[np.float64],
        noise: NDArray[np.float32] | None,
        particle_seed: int | None,
    ) -> NDArray[np.uint8]:
        """The camera frame integrating the scene over ``times`` (s), with curvatures ``q``
        (one row per time): an average of the light, before blur and noise."""
        count = len(times)
        if self._layered:
            radiance = self._radiance(q[0], times[0], particle_seed)
            for row, time in zip(q[1:], times[1:], strict=True):
                radiance += self._radiance(row, time, particle_seed)
            if count > 1:
                radiance *= np.float32(1.0 / count)
            return self._finish(radiance, noise)
        # The plain scene (backlight and silhouette only): blur the coverage, not the light.
        if count == 1:
            alpha = self.coverage(q[0])
        else:
            width, height = self.size
            alpha = np.zeros((height, width), dtype=np.float32)
            for row in q:
                patch = self._coverage_patch(row)
                if patch is not None:
                    (u0, v0), (u1, v1), values = patch
                    alpha[v0:v1, u0:u1] += values
            alpha *= np.float32(1.0 / count)
        if self.blur > 0.0:
            alpha = cv2.GaussianBlur(alpha, (0, 0), self.blur)
        light = self._light
        if self.drift > 0.0:
            light = light * np.float32(self._drift_factor(float(np.mean(times))))
        # light - (light - dark) * coverage
        image = light - (light - np.float32(self.foreground)) * (alpha * np.float32(1.0 / 255.0))
        if noise is not None:
            image += noise * np.float32(self.noise)
        np.clip(image, 0.0, 255.0, out=image)
        return np.rint(image).astype(np.uint8)

    @property
    def _layered(self) -> bool:
        # Substrate, particles or a homography: composite the light itself, then blur it.
        return self.substrate is not None or self.particles > 0 or self.homography is not None

    def _radiance(
        self, q: NDArray[np.float64], time: float, particle_seed: int | None
    ) -> NDArray[np.float32]:
        """Light leaving the scene toward each pixel of the rectified image at ``time`` (s),
        before blur: backlight and substrate, particles, then the cilium in front."""
        radiance = self._backdrop * np.float32(self._drift_factor(time))
        if self.particles > 0:
            self._draw_particles(radiance, time, particle_seed)
        patch = self._coverage_patch(q)
        if patch is not None:
            (u0, v0), (u1, v1), values = patch
            region = radiance[v0:v1, u0:u1]
            region -= (region - np.float32(self.foreground)) * (values * np.float32(1.0 / 255.0))
        return radiance

    def _finish(
        self, radiance: NDArray[np.float32], noise: NDArray[np.float32] | None
    ) -> NDArray[np.uint8]:
        """Rectified light to a camera frame: warp, optical blur, sensor noise, 8 bits."""
        if self.homography is not None:
            width, height = self.size
            radiance = cv2.warpPerspective(
                radiance,
                np.asarray(self.homography, dtype=float).reshape(3, 3),
                (width, height),
                flags=cv2.INTER_LINEAR | cv2.WARP_INVERSE_MAP,
                borderMode=cv2.BORDER_REPLICATE,
            )
        if self.blur > 0.0:
            radiance = cv2.GaussianBlur(radiance, (0, 0), self.blur)
        if noise is not None:
            radiance += noise * np.float32(self.noise)
        np.clip(radiance, 0.0, 255.0, out=radiance)
        return np.rint(radiance).astype(np.uint8)

    def _drift_factor(self, time: float) -> float:
        if self.drift == 0.0:
            return 1.0
        return 1.0 + self.drift * math.sin(2.0 * math.pi * time / self.drift_period)

    @cached_property
    def _light(self) -> NDArray[np.float32]:
        # Once per scene (cached_property writes the instance dict, which a frozen dataclass
        # allows).
        return self.lighting()

    @cached_property
    def _backdrop(self) -> NDArray[np.float32]:
        # Backlight with the substrate over it, without drift: once per scene.
        if self.substrate is None:
            return self._light
        cover = self.substrate_coverage()
        return self._light * (1.0 - cover) + np.float32(self.substrate) * cover

    def lighting(self) -> NDArray[np.float32]:
        """Backlight grey level per pixel (vignette times gradient), without drift.

        Returns
        -------
        ndarray of float32, shape (height, width) [grey level]
            ``background`` times the vignette and gradient factors.
        """
        width, height = self.size
        u = (np.arange(width, dtype=np.float32) - (width - 1) / 2.0) / (width / 2.0)
        v = (np.arange(height, dtype=np.float32) - (height - 1) / 2.0) / (height / 2.0)
        radius2 = (u[None, :] ** 2 + v[:, None] ** 2) / 2.0
        light = (1.0 - self.vignette * radius2) * (1.0 + 0.5 * self.gradient * u[None, :])
        return (self.background * light).astype(np.float32)

    def substrate_coverage(self) -> NDArray[np.float32]:
        """Fraction of each rectified-image pixel behind the substrate's face line.

        Exact area coverage of the square pixel by the half-plane (zero without a substrate).

        Returns
        -------
        ndarray of float32, shape (height, width) [-]
            Covered fraction of each pixel, in [0, 1].
        """
        width, height = self.size
        if self.substrate is None:
            return np.zeros((height, width), dtype=np.float32)
        tilt = math.radians(self.substrate_tilt)
        # Unit normal of the face toward the fluid, model (-sin t, cos t), in the image.
        origin, ahead = self.to_rectified(np.array([[0.0, 0.0], [-math.sin(tilt), math.cos(tilt)]]))
        normal = (ahead - origin) / self.scale
        return _halfplane_coverage((width, height), normal, float(normal @ origin))

    def particle_states(self, time: float, seed: int | None = 0) -> NDArray[np.float64]:
        """Where the particles are at ``time``.

        Parameters
        ----------
        time : float [s]
            Time.
        seed : int or None, optional
            Seed of the tracks; the same seed gives the same particles at every time. Default
            0; ``None`` draws fresh tracks.

        Returns
        -------
        ndarray, shape (particles, 6) [px, px, px/s, px/s, px, -]
            Per particle: rectified-image position ``u, v`` (px), velocity ``du/dt, dv/dt``
            (px/s), radius (px) and 1.0 for a bubble, 0.0 for a disc.
        """
        tracks = self._particle_tracks(seed)
        width, height = self.size
        margin = _PARTICLE_MARGIN
        span = np.array([width + 2.0 * margin, height + 2.0 * margin])
        position = np.mod(tracks[:, 0:2] + margin + tracks[:, 2:4] * time, span) - margin
        return np.column_stack([position, tracks[:, 2:4], tracks[:, 4:6]])

    def _particle_tracks(self, seed: int | None) -> NDArray[np.float64]:
        """Columns: start u, v (px), velocity (px/s), radius (px), bubble flag, transmission."""
        cache = self.__dict__.setdefault("_particle_cache", {})
        if seed is not None and seed in cache:
            return cache[seed]
        # A stream of its own: the sensor noise of render_video draws from the same seed.
        rng = np.random.default_rng(np.random.SeedSequence(seed, spawn_key=(0x9A27,)))
        count = self.particles
        width, height = self.size
        margin = _PARTICLE_MARGIN
        start = rng.uniform([-margin, -margin], [width + margin, height + margin], (count, 2))
        speed = self.particle_speed * rng.uniform(0.5, 1.5, count)
        heading = rng.uniform(0.0, 2.0 * math.pi, count)
        radius = rng.uniform(*_PARTICLE_RADII, count)
        bubble = (np.arange(count) % 3 == 2).astype(float)
        transmission = self._transmission(rng.uniform(*_PARTICLE_LEVELS, count))
        tracks = np.column_stack(
            [start, speed * np.cos(heading), speed * np.sin(heading), radius, bubble, transmission]
        )
        if seed is not None:
            cache[seed] = tracks
        return tracks

    def _transmission(self, fraction: ArrayLike) -> NDArray[np.float64]:
        """Transmission that turns the background grey into the grey ``fraction`` of the way
        from the foreground to the background."""
        fraction = np.asarray(fraction, dtype=float)
        if self.background <= 0.0:
            return np.ones_like(fraction)
        level = self.foreground + fraction * (self.background - self.foreground)
        return level / self.background

    def _draw_particles(self, radiance: NDArray[np.float32], time: float, seed: int | None) -> None:
        """Multiply the particles' transmission into ``radiance`` (rectified, in place)."""
        tracks = self._particle_tracks(seed)
        states = self.particle_states(time, seed)
        centre, radius = states[:, 0:2], states[:, 4]
        half = _PARTICLE_PATCH // 2
        corner = np.floor(centre).astype(int) - half
        offsets = np.arange(_PARTICLE_PATCH)
        du = corner[:, 0:1] + offsets - centre[:, 0:1]
        dv = corner[:, 1:2] + offsets - centre[:, 1:2]
        distance = np.sqrt(du[:, None, :] ** 2 + dv[:, :, None] ** 2)
        # Area coverage of a disc, to first order in the pixel size: a 1-px ramp at the edge.
        outer = np.clip(radius[:, None, None] + 0.5 - distance, 0.0, 1.0)
        inner = np.clip(radius[:, None, None] - 0.5 - distance, 0.0, 1.0)
        disc = 1.0 - (1.0 - tracks[:, 5, None, None]) * outer
        rim = self._transmission(_BUBBLE_RIM_LEVEL)
        bubble = 1.0 - (1.0 - rim) * (outer - inner) + (_BUBBLE_GAIN - 1.0) * inner
        factor = np.where(states[:, 5, None, None] > 0.5, bubble, disc).astype(np.float32)
        height, width = radiance.shape
        for (u0, v0), patch in zip(corner, factor, strict=True):
            a0, b0 = max(u0, 0), max(v0, 0)
            a1, b1 = min(u0 + _PARTICLE_PATCH, width), min(v0 + _PARTICLE_PATCH, height)
            if a1 > a0 and b1 > b0:
                radiance[b0:b1, a0:a1] *= patch[b0 - v0 : b1 - v0, a0 - u0 : a1 - u0]

    def target_image(
        self,
        pattern: tuple[int, int] = (9, 6),
        square: float | None = None,
        rng: np.random.Generator | None = None,
    ) -> NDArray[np.uint8]:
        """A chessboard calibration target in the cilium's plane, seen by this camera.

        A backlit glass target: opaque squares at the ``foreground`` grey on the backlight,
        with exact area coverage, axis-aligned and centred on the rectified image's centre;
        warped by ``homography``, blurred and noised like a frame (no cilium, holder,
        substrate, particles or drift). Its corners are :meth:`target_corners`.

        Parameters
        ----------
        pattern : tuple of int, optional
            Inner corners ``(columns, rows)``, each >= 2, as :func:`cv2.findChessboardCorners`
            takes them: the board has ``(columns + 1) x (rows + 1)`` squares, the top-left one
            dark. Default ``(9, 6)``.
        square : float or None, optional [m]
            Side of a square, > 0, small enough for the board to fit in the frame; by default
            (``None``) the board spans about 60 % of the frame.
        rng : numpy.random.Generator, optional
            Noise source; a fresh unseeded one when omitted.

        Returns
        -------
        ndarray of uint8, shape (height, width) [grey level]
            The camera frame of the target.

        Raises
        ------
        ValueError
            If ``pattern`` or ``square`` is out of range.
        """
        columns, rows, side = self._board(pattern, square)
        width, height = self.size
        centre = ((width - 1) / 2.0, (height - 1) / 2.0)
        across = _interval_coverage(width, centre[0], columns + 1, side)
        down = _interval_coverage(height, centre[1], rows + 1, side)
        # Square (i, j) is dark when i + j is even: both even or both odd.
        cover = np.outer(down[0::2].sum(axis=0), across[0::2].sum(axis=0))
        cover += np.outer(down[1::2].sum(axis=0), across[1::2].sum(axis=0))
        cover = cover.astype(np.float32)
        light = self._light
        radiance = light - (light - np.float32(self.foreground)) * cover
        noise = None
        if self.noise > 0.0:
            rng = rng if rng is not None else np.random.default_rng()
            noise = rng.standard_normal((height, width), dtype=np.float32)
        return self._finish(radiance, noise)

    def target_corners(
        self, pattern: tuple[int, int] = (9, 6), square: float | None = None
    ) -> NDArray[np.float64]:
        """True inner corners of :meth:`target_image` in the camera image.

        Parameters
        ----------
        pattern : tuple of int, optional
            Inner corners ``(columns, rows)``. Default ``(9, 6)``.
        square : float or None, optional [m]
            Side of a square; the same default as :meth:`target_image`.

        Returns
        -------
        ndarray, shape (columns * rows, 2) [px]
            Camera-image ``(u, v)`` (pixel centres at integers), row by row from the top-left
            corner of the rectified board, left to right: the order in which
            :func:`cv2.findChessboardCorners` returns them for a board seen upright (it may
            return them reversed for a board turned by about 180 degrees).
        """
        columns, rows, side = self._board(pattern, square)
        width, height = self.size
        u = (width - 1) / 2.0 + (np.arange(columns) - (columns - 1) / 2.0) * side
        v = (height - 1) / 2.0 + (np.arange(rows) - (rows - 1) / 2.0) * side
        rectified = np.stack(np.meshgrid(u, v), axis=-1).reshape(-1, 2)
        return self.calibration().unrectify(rectified)

    def _board(self, pattern: tuple[int, int], square: float | None) -> tuple[int, int, float]:
        """Validated ``(columns, rows, square side in px)`` of a chessboard."""
        if len(pattern) != 2 or any(isinstance(n, bool) or int(n) != n or n < 2 for n in pattern):
            raise ValueError(
                f"pattern must be two integers >= 2 (inner corners per row, per column), "
                f"got {pattern!r}"
            )
        columns, rows = (int(n) for n in pattern)
        width, height = self.size
        if square is None:
            return columns, rows, 0.6 * min(width / (columns + 1), height / (rows + 1))
        if not (math.isfinite(square) and square > 0.0):
            raise ValueError(f"square must be None or finite and > 0 (m), got {square!r}")
        side = square * self.scale
        if (columns + 1) * side > width or (rows + 1) * side > height:
            raise ValueError(
                f"square must let the board fit in the frame: {columns + 1} x {rows + 1} squares "
                f"of {side:.4g} px exceed {width} x {height} px (square <= "
                f"{min(width / (columns + 1), height / (rows + 1)) / self.scale:.4g} m)"
            )
        return columns, rows, side


@dataclass(frozen=True)
class RenderResult:
    """Ground truth of a rendered video.

    Parameters
    ----------
    path : Path
        The video file.
    times : ndarray, shape (N,) [s]
        Frame times, ``frame / fps``.
    q : ndarray, shape (N, 2) [1/m]
        True curvatures per frame; NaN where the cilium was not drawn.
    fps : float [Hz]
        Frame rate.
    scene : Scene
        Camera, lighting and cilium.
    calibration : Calibration
        Exact pixel scale and base pose, for the extractor.
    clicks : ndarray, optional [s]
        Valve click times written to the audio track; empty (default) without audio.
    audio_path : Path or None, optional
        The WAV file, the video itself when muxed, or ``None`` (default).
    exposure : float, optional [s]
        Exposure time of each frame; 0 (default) for instantaneous frames.
    particle_seed : int or None, optional
        Seed of the particles' tracks (:meth:`Scene.particle_states`); ``None`` (default)
        without particles.
    """

    path: Path
    times: NDArray[np.float64]
    q: NDArray[np.float64]
    fps: float
    scene: Scene
    calibration: Calibration
    clicks: NDArray[np.float64] = field(default_factory=lambda: np.empty(0))
    audio_path: Path | None = None
    exposure: float = 0.0
    particle_seed: int | None = None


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
    times : array_like, shape (N,) [s]
        Increasing times, >= 0.
    schedule : Trapezoid, optional
        Pressure timing; ``Trapezoid()`` when omitted (its amplitude is ignored: the peak
        bending is ``bending``).
    lengths : sequence of float, optional [m]
        ``(L1, L2)``. Default ``(3e-3, 5e-3)``.
    bending : sequence of float, optional [rad]
        Peak bending angles ``q_i L_i``; negative bends toward -x. Default ``(1.92, 1.92)``.
    time_constants : sequence of float, optional [s]
        Lags ``tau_i``, > 0. Default ``(0.08, 0.04)``.

    Returns
    -------
    ndarray, shape (N, 2) [1/m]
        Curvatures ``(q1, q2)`` at ``times``.

    Raises
    ------
    ValueError
        If ``times`` is empty, not increasing or negative, or ``bending`` or
        ``time_constants`` is not two finite numbers (lags > 0).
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
    clicks : array_like [s]
        Click times; a click whose first sample falls outside the track is left out.
    duration : float [s]
        Track length, > 0.
    rate : int, optional [Hz]
        Sample rate, > 0. Default 44100.
    level, noise : float, optional [-]
        Click peak and background noise standard deviation, relative to full scale. Defaults
        0.5 and 0.005.
    frequency : float, optional [Hz]
        Tone of the click. Default 3000.
    decay : float, optional [s]
        Decay time constant, > 0. Default 4e-3.
    seed : int or None, optional
        Noise seed. Default 0.

    Returns
    -------
    ndarray, shape (round(duration * rate),) [-]
        Samples relative to full scale, clipped to [-1, 1].

    Raises
    ------
    ValueError
        If ``duration``, ``rate`` or ``decay`` is not > 0.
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


def perspective(
    tilt_deg: float,
    axis: str = "u",
    size: tuple[int, int] = (640, 480),
    focal: float | None = None,
) -> tuple[float, ...]:
    """Homography of a camera tilted from perpendicular to the cilium's plane.

    A pinhole camera looks at the plane, turned by ``tilt_deg`` about the image's vertical
    (``"u"``) or horizontal (``"v"``) axis through the image centre; the point at the centre
    stays there, with the same scale along the axis of the tilt.

    Parameters
    ----------
    tilt_deg : float [deg]
        Tilt, in (-45, 45). Positive turns the plane's +u side (``axis="u"``) or +v side
        (``axis="v"``) away from the camera, where it looks smaller.
    axis : {"u", "v"}, optional
        Image axis the plane turns about: ``"u"`` (default) the vertical one (the tilt
        foreshortens u), ``"v"`` the horizontal one.
    size : tuple of int, optional [px]
        ``(width, height)`` of the image; the axis passes through its centre. Default
        ``(640, 480)``.
    focal : float or None, optional [px]
        Focal length and distance to the plane along the optical axis, > 0; the image width
        when omitted.

    Returns
    -------
    tuple of 9 float [-]
        Row-major ``H`` from camera-image px to rectified-image px, normalised to
        ``H[2, 2] = 1``, for :attr:`Scene.homography` and
        :attr:`cilia.video.Calibration.homography`.

    Raises
    ------
    ValueError
        If an argument is out of range.
    """
    if not (-45.0 < tilt_deg < 45.0):
        raise ValueError(f"tilt_deg must be an angle in (-45, 45) (deg), got {tilt_deg!r}")
    if axis not in ("u", "v"):
        raise ValueError(f"axis must be 'u' or 'v', got {axis!r}")
    width, height = size
    if not (width > 0 and height > 0):
        raise ValueError(f"size must be (width, height) > 0 (px), got {size!r}")
    focal = float(width) if focal is None else focal
    if not (math.isfinite(focal) and focal > 0.0):
        raise ValueError(f"focal must be None or finite and > 0 (px), got {focal!r}")
    angle = math.radians(tilt_deg)
    # Rectified point (x, y) from the centre lies at depth f + x sin(t) and lateral x cos(t)
    # (for axis "u"); the pinhole divides by depth / f.
    tilt = np.eye(3)
    index = 0 if axis == "u" else 1
    tilt[index, index] = math.cos(angle)
    tilt[2, index] = math.sin(angle) / focal
    centre = np.array([[1.0, 0.0, (width - 1) / 2.0], [0.0, 1.0, (height - 1) / 2.0], [0, 0, 1]])
    forward = centre @ tilt @ np.linalg.inv(centre)  # rectified to camera
    matrix = np.linalg.inv(forward)
    return tuple(float(v) for v in (matrix / matrix[2, 2]).ravel())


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
    exposure: float = 0.0,
    trajectory: Callable[[NDArray[np.float64]], ArrayLike] | None = None,
    subframes: int = 8,
) -> RenderResult:
    """Render a curvature trajectory to a video file.

    Parameters
    ----------
    path : str or Path
        Output video; the container follows the suffix (``.mp4``: MPEG-4 part 2, ``.avi``:
        Motion-JPEG, ``.mkv``: lossless FFV1) unless ``codec`` is given.
    q : array_like, shape (N, 2) [1/m]
        Curvatures per frame, N >= 1; a row with NaN draws no cilium (only the holder).
    fps : float, optional [Hz]
        Frame rate, > 0. Default 25.
    scene : Scene, optional
        Camera, lighting and cilium; ``Scene()`` when omitted.
    schedule : Trapezoid, optional
        Valve timing for the click track (its ``delay`` is the video time of the first rise).
        Required unless ``audio == "none"``.
    audio : {"none", "wav", "mux"}, optional
        ``"none"`` (default) writes no audio; ``"wav"`` writes ``<path>.wav`` beside the
        video; ``"mux"`` muxes the clicks into the video container with PyAV (AAC in
        .mp4/.mov, 16-bit PCM in .avi/.mkv), falling back to the WAV with a RuntimeWarning if
        the container refuses (``audio_path`` says which).
    audio_rate : int, optional [Hz]
        Audio sample rate. Default 44100.
    codec : str, optional
        FourCC for ``cv2.VideoWriter``; by default the one of the suffix.
    seed : int or None, optional
        Seed of the sensor noise and of the particles' tracks (frame ``k`` without noise is
        ``scene.image(q[k], time=k / fps, particle_seed=seed)``). Default 0.
    exposure : float, optional [s]
        Exposure time, in [0, 1 / fps]; 0 (default) for instantaneous frames. With
        ``exposure > 0`` each frame integrates the light over
        ``[t - exposure / 2, t + exposure / 2]`` around its time ``t``: the mean of
        ``subframes`` renderings at the midpoints of equal sub-intervals (coverage and light
        averaged before blur and noise), the cilium following ``trajectory``.
    trajectory : callable, optional
        ``trajectory(times) -> (n, 2)`` curvatures (1/m) at increasing times (s) >= 0 (times
        before 0 are evaluated at 0), e.g. ``lambda t: realistic_trajectory(t, schedule)``.
        Required when ``exposure > 0``, unused otherwise; ``q`` stays the ground truth at the
        frame times and should be ``trajectory(times)``.
    subframes : int, optional
        Renderings per frame when ``exposure > 0``, >= 1. Default 8.

    Returns
    -------
    RenderResult
        The file, the frame times, the true curvatures, the scene and its exact calibration,
        and the audio written.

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
    times = np.arange(q.shape[0]) / fps
    exposure_times, exposure_q = _exposures(times, fps, exposure, trajectory, subframes)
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
        particle_seed: int | None = None
        if scene.particles > 0:
            particle_seed = seed if seed is not None else int(rng.integers(2**63))
        bank = _NoiseBank((height, width), rng) if scene.noise > 0.0 else None
        try:
            for k, row in enumerate(q):
                noise = bank.sample() if bank is not None else None
                if exposure_q is None:
                    frame = scene._frame(row[None, :], times[k : k + 1], noise, particle_seed)
                else:
                    frame = scene._frame(exposure_q[k], exposure_times[k], noise, particle_seed)
                writer.write(frame)
        finally:
            writer.release()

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
        exposure=float(exposure),
        particle_seed=particle_seed,
    )


def _exposures(
    times: NDArray[np.float64],
    fps: float,
    exposure: float,
    trajectory: Callable[[NDArray[np.float64]], ArrayLike] | None,
    subframes: int,
) -> tuple[NDArray[np.float64], NDArray[np.float64] | None]:
    """Validate the motion-blur arguments; sub-frame times ``(N, subframes)`` (s) and
    curvatures ``(N, subframes, 2)`` (1/m), or ``(times, None)`` for instantaneous frames."""
    if not (math.isfinite(exposure) and 0.0 <= exposure <= (1.0 + 1e-9) / fps):
        raise ValueError(
            f"exposure must be in [0, 1 / fps] = [0, {1.0 / fps:.6g}] (s), got {exposure!r}"
        )
    if isinstance(subframes, bool) or int(subframes) != subframes or subframes < 1:
        raise ValueError(f"subframes must be an integer >= 1 (renderings), got {subframes!r}")
    if exposure == 0.0:
        return times, None
    if trajectory is None:
        raise ValueError(
            "trajectory is required when exposure > 0 (the curvatures between frame times), "
            "e.g. trajectory=lambda t: realistic_trajectory(t, schedule)"
        )
    count = int(subframes)
    offsets = exposure * ((np.arange(count) + 0.5) / count - 0.5)
    sub = times[:, None] + offsets
    # One call at increasing, distinct times (realistic_trajectory insists), clamped to >= 0.
    unique, inverse = np.unique(np.maximum(sub.ravel(), 0.0), return_inverse=True)
    curvatures = np.asarray(trajectory(unique), dtype=float)
    if curvatures.shape != (unique.size, 2):
        raise ValueError(
            f"trajectory(times) must return shape (n, 2) = ({unique.size}, 2) curvatures (1/m), "
            f"got {curvatures.shape}"
        )
    return sub, curvatures[inverse.ravel()].reshape(*sub.shape, 2)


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


def _check_homography(homography: ArrayLike, size: tuple[int, int]) -> tuple[float, ...]:
    """Validate a camera-to-rectified homography for a frame of ``size``; as a 9-tuple."""
    matrix = np.asarray(homography, dtype=float)
    if matrix.size != 9 or not np.all(np.isfinite(matrix)):
        raise ValueError(
            "homography must be None or 9 finite numbers (a row-major 3x3 matrix from camera px "
            f"to rectified px), got {homography!r}"
        )
    matrix = matrix.reshape(3, 3)
    if abs(np.linalg.det(matrix)) < 1e-12 * np.abs(matrix).max() ** 3:
        raise ValueError("homography must be an invertible 3x3 matrix (camera px to rectified px)")
    width, height = size
    corners = np.array([[-0.5, -0.5], [width - 0.5, -0.5], [-0.5, height - 0.5]])
    corners = np.vstack([corners, [width - 0.5, height - 0.5]])
    depth = corners @ matrix[2, :2] + matrix[2, 2]
    if not (np.all(depth > 0.0) or np.all(depth < 0.0)):
        raise ValueError(
            "homography must map the whole frame to finite rectified points (its horizon must "
            "lie outside the image)"
        )
    return tuple(float(v) for v in matrix.ravel())


def _halfplane_coverage(
    size: tuple[int, int], normal: NDArray[np.float64], offset: float
) -> NDArray[np.float32]:
    """Exact area of each square pixel inside ``{p : normal . p <= offset}`` (unit normal, px).

    A pixel's offsets projected on the normal are the sum of two uniform variables of widths
    ``|n_u|`` and ``|n_v|``: the covered fraction is their CDF at the pixel centre's depth into
    the half-plane, quadratic near both ends and linear between.
    """
    width, height = size
    a, b = abs(float(normal[0])), abs(float(normal[1]))
    low, high = min(a, b), max(a, b)
    u = np.arange(width, dtype=float)
    v = np.arange(height, dtype=float)
    depth = offset - (normal[0] * u[None, :] + normal[1] * v[:, None])
    t = np.clip(depth + (low + high) / 2.0, 0.0, low + high)
    if low < 1e-9:
        cover = t / high
    else:
        cover = np.where(
            t < low,
            t * t / (2.0 * low * high),
            np.where(
                t <= high, (t - low / 2.0) / high, 1.0 - (low + high - t) ** 2 / (2.0 * low * high)
            ),
        )
    return cover.astype(np.float32)


def _interval_coverage(size: int, centre: float, count: int, side: float) -> NDArray[np.float64]:
    """Overlap (0-1) of pixel ``x`` (spanning ``x -+ 0.5``) with each of ``count`` adjacent
    intervals of length ``side`` centred together on ``centre``; shape ``(count, size)``."""
    edges = centre + (np.arange(count + 1) - count / 2.0) * side
    x = np.arange(size, dtype=float)
    overlap = np.minimum(x + 0.5, edges[1:, None]) - np.maximum(x - 0.5, edges[:-1, None])
    return np.clip(overlap, 0.0, 1.0)
