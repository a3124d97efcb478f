"""Calibration: pixel scale, base pose, geometry and an optional homography, and its
estimate from a frame in which the cilium is straight (DESIGN.md §8)."""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
from numpy.typing import ArrayLike, NDArray

from cilia import pcc
from cilia.vision.segmentation import dark_mask, gray_image, refine_outline, smoothed_crop
from cilia.vision.settings import ExtractionSettings
from cilia.vision.support import find_support, flatten, line_samples


@dataclass(frozen=True)
class Calibration:
    """Pixel scale, base pose and cilium geometry: what maps the image to the model frame.

    The model frame is DESIGN.md §2's: origin at the centre of the base, +y along the base
    tangent, +x the side toward which ``q > 0`` bends. Image coordinates are ``(u, v)`` in
    pixels with ``v`` pointing down (OpenCV's).

    Parameters
    ----------
    scale : float [px/m]
        Pixels per metre, > 0.
    base : tuple of float [px]
        Image position ``(u, v)`` of the centre of the cilium's base.
    direction : float [deg]
        Image angle of the base tangent (model +y), counter-clockwise from +u as seen on screen
        (so 90 is straight up even though ``v`` points down). Default 90.
    lengths : tuple of float [m]
        ``(L1, L2)``, base segment first. Default ``(3e-3, 5e-3)``.
    diameter : float [m]
        Cilium diameter, > 0. Default 1e-3.
    mirror : bool
        ``False`` (default): model +x is 90 degrees clockwise on screen from the base tangent
        (right of an upright cilium). ``True`` when the camera sees the cilium from the other
        side.
    tip : {"round", "flat"}
        Tip shape; a round tip extends ``diameter / 2`` beyond ``L1 + L2``. Default
        ``"round"``.
    roi : tuple of int or None
        ``(x, y, width, height)`` of the image region to analyse, in pixels (width and height
        at least 8); ``None`` (default) for all.
    holder_halfwidth : float or None [m]
        Half-width of the zone behind the base line that belongs to the holder and is cut
        away, >= 0; ``None`` (default): one diameter (a holder up to twice as wide as the
        cilium).
    homography : tuple of 9 float or None [-]
        Row-major 3x3 matrix ``H`` mapping camera-image points to points of the rectified image
        (the view a camera perpendicular to the cilium's plane would have), in which ``scale``,
        ``base`` and ``direction`` are given: ``[u', v', w']^T = H [u, v, 1]^T``, pixels to
        pixels (with ``H[2, 2] = 1``, the entries ``H[0:2, 2]`` are in px and ``H[2, 0:2]`` in
        1/px). It must be invertible. ``None`` (default): the camera is perpendicular (``H`` is
        the identity).
    face_tilt : float [deg]
        Angle, in (-45, 45), of the face of the holder or substrate the cilium stands on, from
        the model's +x axis toward +y: 0 (default) when the face is square to the base tangent.
        Dark pixels behind the face that are connected to the base are cut away.

    Raises
    ------
    ValueError
        If an argument is out of its range (non-finite or non-positive scale or diameter, a
        bad ``roi``, a singular homography, ...).
    """

    scale: float
    base: tuple[float, float]
    direction: float = 90.0
    lengths: tuple[float, float] = (3e-3, 5e-3)
    diameter: float = 1e-3
    mirror: bool = False
    tip: str = "round"
    roi: tuple[int, int, int, int] | None = None
    holder_halfwidth: float | None = None
    homography: tuple[float, ...] | None = None
    face_tilt: float = 0.0

    def __post_init__(self) -> None:
        if not (
            isinstance(self.scale, (int, float)) and math.isfinite(self.scale) and self.scale > 0
        ):
            raise ValueError(f"scale must be finite and > 0 (px/m), got {self.scale!r}")
        if len(self.base) != 2 or not all(math.isfinite(float(v)) for v in self.base):
            raise ValueError(f"base must be two finite pixel coordinates (u, v), got {self.base!r}")
        if not math.isfinite(self.direction):
            raise ValueError(f"direction must be a finite angle (deg), got {self.direction!r}")
        pcc.check_lengths(self.lengths)
        if not (math.isfinite(self.diameter) and self.diameter > 0.0):
            raise ValueError(f"diameter must be finite and > 0 (m), got {self.diameter!r}")
        if self.tip not in ("round", "flat"):
            raise ValueError(f"tip must be 'round' or 'flat', got {self.tip!r}")
        if self.roi is not None:
            if len(self.roi) != 4 or any(int(v) != v for v in self.roi):
                raise ValueError(
                    f"roi must be four integers (x, y, width, height), got {self.roi!r}"
                )
            if self.roi[0] < 0 or self.roi[1] < 0 or self.roi[2] < 8 or self.roi[3] < 8:
                raise ValueError(
                    f"roi must have x, y >= 0 and width, height >= 8, got {self.roi!r}"
                )
        if self.holder_halfwidth is not None and not (self.holder_halfwidth >= 0.0):
            raise ValueError(
                f"holder_halfwidth must be None or >= 0 (m), got {self.holder_halfwidth!r}"
            )
        if self.homography is not None:
            matrix = np.asarray(self.homography, dtype=float)
            if matrix.size != 9 or not np.all(np.isfinite(matrix)):
                raise ValueError(
                    f"homography must be None or 9 finite numbers (a 3x3 matrix, row-major), "
                    f"got {self.homography!r}"
                )
            if abs(np.linalg.det(matrix.reshape(3, 3))) < 1e-12 * np.abs(matrix).max() ** 3:
                raise ValueError("homography must be an invertible 3x3 matrix")
            object.__setattr__(self, "homography", tuple(float(v) for v in matrix.ravel()))
        if not (math.isfinite(self.face_tilt) and -45.0 < self.face_tilt < 45.0):
            raise ValueError(
                f"face_tilt must be an angle in (-45, 45) degrees, got {self.face_tilt!r}"
            )

    @property
    def homography_matrix(self) -> NDArray[np.float64] | None:
        """``H`` as a 3x3 array (camera image to rectified image), or ``None``.

        A float array of shape (3, 3) mapping homogeneous pixel coordinates to homogeneous
        pixel coordinates; ``None`` without a homography.
        """
        if self.homography is None:
            return None
        return np.asarray(self.homography, dtype=float).reshape(3, 3)

    def rectify(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Map camera-image points to the rectified image; the identity without a homography.

        Parameters
        ----------
        uv : array_like, shape (..., 2) [px]
            Camera-image points ``(u, v)``.

        Returns
        -------
        ndarray, shape (..., 2) [px]
            The points in the rectified image.
        """
        uv = np.asarray(uv, dtype=float)
        matrix = self.homography_matrix
        if matrix is None:
            return uv
        mapped = uv @ matrix[:, :2].T + matrix[:, 2]
        return mapped[..., :2] / mapped[..., 2:3]

    def unrectify(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Map rectified-image points back to the camera image: the inverse of :meth:`rectify`.

        Parameters
        ----------
        uv : array_like, shape (..., 2) [px]
            Points in the rectified image.

        Returns
        -------
        ndarray, shape (..., 2) [px]
            The points ``(u, v)`` in the camera image.
        """
        uv = np.asarray(uv, dtype=float)
        matrix = self.homography_matrix
        if matrix is None:
            return uv
        inverse = np.linalg.inv(matrix)
        mapped = uv @ inverse[:, :2].T + inverse[:, 2]
        return mapped[..., :2] / mapped[..., 2:3]

    @property
    def tangent(self) -> NDArray[np.float64]:
        """Unit vector of the model's +y in image coordinates ``(u, v)``.

        An ndarray of shape (2,) [-], from :attr:`direction` (the rectified image's axes when
        there is a homography).
        """
        angle = math.radians(self.direction)
        return np.array([math.cos(angle), -math.sin(angle)])

    @property
    def lateral(self) -> NDArray[np.float64]:
        """Unit vector of the model's +x in image coordinates ``(u, v)``.

        An ndarray of shape (2,) [-]: 90 degrees clockwise on screen from :attr:`tangent`, or
        counter-clockwise when :attr:`mirror` is set.
        """
        angle = math.radians(self.direction)
        side = -1.0 if self.mirror else 1.0
        # 90 degrees clockwise on screen from the tangent; v down flips the sign of the v part.
        return side * np.array([math.sin(angle), math.cos(angle)])

    @property
    def total_length(self) -> float:
        """Total length ``L1 + L2`` of the two segments.

        A float [m]; a round tip's cap is not included.
        """
        return float(self.lengths[0] + self.lengths[1])

    @property
    def holder_zone(self) -> float:
        """Half-width of the zone behind the base line that belongs to the holder.

        A float [m]: :attr:`holder_halfwidth`, or one diameter when that is ``None``; infinite
        for a substrate across the frame.
        """
        return self.diameter if self.holder_halfwidth is None else float(self.holder_halfwidth)

    def to_image(self, xy: ArrayLike) -> NDArray[np.float64]:
        """Map model points to camera-image points.

        Parameters
        ----------
        xy : array_like, shape (..., 2) [m]
            Model points ``(x, y)`` (DESIGN.md §2 frame).

        Returns
        -------
        ndarray, shape (..., 2) [px]
            Camera-image points ``(u, v)``.
        """
        xy = np.asarray(xy, dtype=float)
        return self.unrectify(
            np.asarray(self.base)
            + self.scale * (xy[..., 0:1] * self.lateral + xy[..., 1:2] * self.tangent)
        )

    def to_model(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Map camera-image points to model points.

        Parameters
        ----------
        uv : array_like, shape (..., 2) [px]
            Camera-image points ``(u, v)``.

        Returns
        -------
        ndarray, shape (..., 2) [m]
            Model points ``(x, y)`` (DESIGN.md §2 frame).
        """
        return self.rectified_to_model(self.rectify(uv))

    def rectified_to_model(self, uv: ArrayLike) -> NDArray[np.float64]:
        """Map rectified-image points (see :meth:`rectify`) to model points.

        Parameters
        ----------
        uv : array_like, shape (..., 2) [px]
            Points in the rectified image.

        Returns
        -------
        ndarray, shape (..., 2) [m]
            Model points ``(x, y)`` (DESIGN.md §2 frame).
        """
        d = np.asarray(uv, dtype=float) - np.asarray(self.base)
        return np.stack([d @ self.lateral, d @ self.tangent], axis=-1) / self.scale


def _edge_offset(
    gray: NDArray[np.uint8],
    point: NDArray[np.float64],
    axis: NDArray[np.float64],
    side: NDArray[np.float64],
    offsets: NDArray[np.float64],
    reach: float = 8.0,
) -> float:
    """Along-axis position (px from ``point``) of an edge crossing the axis, dark behind it.

    Samples the grey image on lines parallel to ``axis`` at lateral ``offsets`` and takes, on
    each, where the level rises through half-way between the dark plateau behind the edge and
    the bright one ahead of it. The half level, unlike a global threshold, puts a blurred
    one-sided edge where it is whatever the local lighting (a global threshold moves both
    edges of the cilium alike, which the centerline does not see, but moves a lone edge).
    Returns the median over the lines (0 if none crosses).
    """
    t, values = line_samples(gray, point, axis, side, offsets, reach)
    plateau = max(2, t.size // 8)
    found = []
    for row in values:
        threshold = 0.5 * (float(np.median(row[:plateau])) + float(np.median(row[-plateau:])))
        rising = np.flatnonzero((row[:-1] <= threshold) & (row[1:] > threshold))
        if rising.size:
            k = rising[np.argmin(np.abs(t[rising]))]
            fraction = (threshold - row[k]) / max(row[k + 1] - row[k], 1e-6)
            found.append(t[k] + fraction * (t[1] - t[0]))
    return float(np.median(found)) if found else 0.0


def estimate_calibration(
    frame: NDArray,
    *,
    lengths: Sequence[float] = (3e-3, 5e-3),
    diameter: float = 1e-3,
    tip: str = "round",
    scale: float | None = None,
    base: Sequence[float] | None = None,
    direction: float | None = None,
    mirror: bool = False,
    roi: tuple[int, int, int, int] | None = None,
    settings: ExtractionSettings | None = None,
    max_bending: float = 0.05,
    homography: Sequence[float] | None = None,
) -> Calibration:
    """Calibrate scale and base pose from a frame in which the cilium is straight (at rest).

    The cilium's straight edges (sub-pixel, as in :func:`measure_frame`) give its axis: their
    principal direction and, since both edges cover the same stretch, their centroid on the
    midline. The base is where the silhouette's width along that axis drops from the holder's
    to the cilium's; the holder also tells which end is the base. The scale follows from the
    known length: the outline's far end is ``L1 + L2`` (plus half a diameter for a round tip)
    from the base (DESIGN.md §8, "pixels -> metres from a calibration").

    Parameters
    ----------
    frame : ndarray, shape (H, W) or (H, W, 3) [grey level]
        Grey or BGR image of the straight cilium.
    lengths : sequence of float, optional [m]
        ``(L1, L2)``. Default ``(3e-3, 5e-3)``.
    diameter : float, optional [m]
        Cilium diameter. Default 1e-3.
    tip : {"round", "flat"}, optional
        Tip shape. Default ``"round"``.
    scale : float, optional [px/m]
        Pixels per metre, if known (else from the length).
    base : sequence of float, optional [px]
        Base position ``(u, v)``, if known (else from the holder).
    direction : float, optional [deg]
        Base tangent's image angle (counter-clockwise from +u on screen), if known (else the
        edges' direction, pointing away from the base).
    mirror : bool, optional
        See :class:`Calibration`; a straight frame cannot tell. Default ``False``.
    roi : tuple of int, optional
        ``(x, y, width, height)`` to analyse, in pixels.
    settings : ExtractionSettings, optional
        Threshold and smoothing; defaults when omitted.
    max_bending : float, optional [rad]
        Largest bending angle of the reference frame's cilium, > 0. Default 0.05.
    homography : sequence of 9 float, optional [-]
        Camera image to rectified image, as :attr:`Calibration.homography` (e.g. from
        :func:`cilia.vision.calibrate_target`); the frame is rectified first, and ``base``,
        ``direction``, ``scale`` and ``roi`` are then in the rectified image.

    Returns
    -------
    Calibration
        Scale, base pose, direction, the given geometry and, where the frame shows them, the
        holder's half-width and the tilt of the support's face.

    Raises
    ------
    ValueError
        If no cilium is found, the base end cannot be told (no holder and no ``base`` or
        ``direction`` given), or the cilium is not straight.
    """
    length1, length2 = pcc.check_lengths(lengths)
    if not (math.isfinite(diameter) and diameter > 0.0):
        raise ValueError(f"diameter must be finite and > 0 (m), got {diameter!r}")
    if scale is not None and not (math.isfinite(scale) and scale > 0.0):
        raise ValueError(f"scale must be None or finite and > 0 (px/m), got {scale!r}")
    if not (max_bending > 0.0):
        raise ValueError(f"max_bending must be > 0 (rad), got {max_bending!r}")
    settings = settings or ExtractionSettings()
    gray = gray_image(np.asarray(frame))
    if homography is not None:
        matrix = Calibration(scale=1.0, base=(0.0, 0.0), homography=homography).homography_matrix
        # dst(x) = src(H^-1 x): the rectified view of the camera's frame.
        gray = cv2.warpPerspective(
            gray, matrix, (gray.shape[1], gray.shape[0]), flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REPLICATE,
        )  # fmt: skip
    offset = np.zeros(2)
    if roi is not None:
        x, y, w, h = roi
        gray = gray[y : y + h, x : x + w]
        offset = np.array([x, y], dtype=float)
    # Uneven light made even, and a support wider than a holder painted out (cilia.vision.
    # support): what follows then sees a lone cilium on a uniform backlight, with its base on
    # the support's face.
    raw_gray = gray
    gray, backlight = flatten(gray)
    support = None
    if base is None:
        uniform, level = dark_mask(gray, settings)
        found = find_support(gray, level, backlight, raw_gray) if uniform is not None else None
        if found is not None:
            gray, support = found
            base = tuple(support.face_point + offset)
    mask, level = dark_mask(gray, settings)
    if mask is None:
        raise ValueError("no cilium in the reference frame: it has no contrast")
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        raise ValueError("no cilium in the reference frame: nothing dark on the background")
    largest = max(contours, key=cv2.contourArea)
    raw = largest[:, 0, :].astype(float)
    smoothed, crop_offset = smoothed_crop(gray, raw, settings)
    outline, contrast = refine_outline(raw - crop_offset, smoothed, level, settings)
    if contrast < settings.min_contrast:
        raise ValueError("no cilium in the reference frame: it has no contrast")
    outline += crop_offset + offset
    filled = np.zeros_like(mask)
    cv2.drawContours(filled, [largest], -1, 255, thickness=-1)
    pixels = np.flip(np.argwhere(filled > 0), axis=1).astype(float) + offset

    # Axis: given, or the principal direction of the region's pixels (refined below).
    centre = pixels.mean(axis=0)
    if direction is not None:
        angle = math.radians(direction)
        axis = np.array([math.cos(angle), -math.sin(angle)])
    else:
        _, vectors = np.linalg.eigh(np.cov((pixels - centre).T))
        axis = vectors[:, -1]
    if base is not None:
        base_point = np.asarray(base, dtype=float)
        if base_point.shape != (2,) or not np.all(np.isfinite(base_point)):
            raise ValueError(f"base must be two finite pixel coordinates (u, v), got {base!r}")
        if direction is None and (centre - base_point) @ axis < 0:
            axis = -axis

    along = (pixels - centre) @ axis
    low = math.floor(along.min())
    profile = np.bincount((along - low).astype(int)).astype(float)
    # Pixel centres per 1-px strip alternate at oblique angles (26, 52, 26, ... at 45 degrees):
    # a 5-px moving average gives the width.
    profile = np.convolve(profile, np.ones(5) / 5.0, mode="same")
    positions = low + np.arange(profile.size) + 0.5
    body = profile[profile.size // 4 : 3 * profile.size // 4]
    width = float(np.median(body))
    holder_bins = profile > 1.3 * width
    holder_at_low = holder_bins[: profile.size // 4].any()
    holder_at_high = holder_bins[3 * profile.size // 4 :].any()
    if base is None:
        if holder_at_low == holder_at_high:
            if direction is None:
                raise ValueError(
                    "cannot tell the base end of the cilium (no holder wider than the cilium "
                    "at exactly one end): give base or direction"
                )
            holder_at_low, holder_at_high = True, False
        if holder_at_high and direction is None:
            axis, along = -axis, -along
            profile, positions = profile[::-1], -positions[::-1]
            holder_bins = holder_bins[::-1]
        # The holder's face: where the width crosses half-way between holder and cilium.
        if holder_bins[: profile.size // 4].any():
            last = int(np.flatnonzero(holder_bins[: profile.size // 2])[-1])
            holder_width = float(np.median(profile[: last + 1][holder_bins[: last + 1]]))
            half = 0.5 * (holder_width + width)
            k = last
            while k + 1 < profile.size and profile[k + 1] > half:
                k += 1
            face = positions[k] + 0.5
        else:
            holder_width = width
            face = float(along.min())
    else:
        face = float((base_point - centre) @ axis)
        holder_width = width

    # Refine the axis on the straight stretch of both edges (sub-pixel outline points). Each
    # edge is a line; they share a slope and differ by an offset. Fitting them so (rather than
    # a principal axis of all points) does not care whether one edge has a point more: at
    # half a width from the axis such a point tilts a principal axis by ~0.06 degrees.
    far = float(along.max())
    side = np.array([-axis[1], axis[0]])
    outline_along = (outline - centre) @ axis
    stretch = (outline_along > face + 0.5 * width + 3.0) & (outline_along < far - 1.5 * width)
    if stretch.sum() < 20:
        raise ValueError("the reference frame's cilium is too short to calibrate from")
    a = outline_along[stretch]
    b = (outline[stretch] - centre) @ side
    sign = np.where(b > 0.5 * (b.min() + b.max()), 1.0, -1.0)
    design = np.stack([np.ones_like(a), a, sign], axis=1)
    (offset0, slope, _), *_ = np.linalg.lstsq(design, b, rcond=None)
    # Straight? A bend term shared by both edges (they bend together to first order).
    bent = np.stack([np.ones_like(a), a, 0.5 * a * a, sign], axis=1)
    bend_px = float(np.linalg.lstsq(bent, b, rcond=None)[0][2])
    if direction is None:
        # Rotate the axis onto the midline; its point at along-coordinate 0 is the new centre.
        centre = centre + offset0 * side
        axis = (axis + slope * side) / math.hypot(1.0, slope)
        side = np.array([-axis[1], axis[0]])
    else:
        centre = centre + offset0 * side

    # Base on the midline at the holder face; scale from the far end of the outline.
    if base is None:
        face_point = centre + axis * face
        overhang = 0.5 * (holder_width - width)
        if overhang >= 6.0:
            # The face to a fraction of a pixel: where the grey level crosses the threshold on
            # lines parallel to the axis through the holder's overhang, clear of the corners.
            offsets = np.linspace(0.5 * width + 2.5, 0.5 * holder_width - 2.5, 3)
            offsets = np.concatenate([offsets, -offsets])
            face_point = face_point + axis * _edge_offset(
                smoothed, face_point - offset - crop_offset, axis, side, offsets
            )
        base_point = face_point
    # The far end of the outline, then to a fraction of a pixel on lines near the midline.
    tip_extent = float(((outline - base_point) @ axis).max())
    tip_point = base_point + axis * tip_extent
    tip_extent += _edge_offset(
        smoothed, tip_point - offset - crop_offset, axis, side, np.array([-1.0, 0.0, 1.0])
    )
    if scale is None:
        span = length1 + length2 + (0.5 * diameter if tip == "round" else 0.0)
        scale = tip_extent / span
    bending = abs(bend_px) * (length1 + length2) * scale
    if bending > max_bending:
        raise ValueError(
            f"the reference frame's cilium is not straight (bending about {bending:.3f} rad > "
            f"max_bending = {max_bending:g} rad): choose a frame at rest"
        )
    if direction is None:
        direction = math.degrees(math.atan2(-axis[1], axis[0]))
    holder_halfwidth = max(diameter, 0.6 * holder_width / scale) if holder_width > width else None
    face_tilt = 0.0
    if support is not None:
        holder_halfwidth = max(diameter, support.half_width / scale)
        # The face's angle from the model's +x (the lateral, 90 degrees clockwise on screen
        # from the axis unless mirrored) toward +y.
        lateral = np.array([-axis[1], axis[0]]) * (-1.0 if mirror else 1.0)
        along_face = support.face_direction * math.copysign(1.0, support.face_direction @ lateral)
        face_tilt = math.degrees(math.atan2(along_face @ axis, along_face @ lateral))
        if not -45.0 < face_tilt < 45.0:
            face_tilt = 0.0
    return Calibration(
        scale=float(scale),
        base=(float(base_point[0]), float(base_point[1])),
        direction=float(direction),
        lengths=(length1, length2),
        diameter=float(diameter),
        mirror=bool(mirror),
        tip=tip,
        roi=roi,
        holder_halfwidth=holder_halfwidth,
        homography=None if homography is None else tuple(float(v) for v in homography),
        face_tilt=face_tilt,
    )
