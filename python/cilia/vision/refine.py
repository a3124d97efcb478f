"""The base pose refined from the data: a calibration that does not hand on its bias.

Every curvature fit (DESIGN.md §8) starts from the calibrated base: segment 1's arc is forced
through the base point with the base tangent, segment 2's through segment 1's end. A base that
is off by a pixel tilts and shifts both arcs; measured on the shipped renders, a 1-px error adds
1.2% / 4.3% of the curvature ranges with the sequential fit and 0.55% / 1.2% with the joint fit.

But the error is the same in every frame, while the shapes differ: across frames that bend
differently there is one base pose ``(dx, dy, dphi)`` (model frame: lateral, along the
tangent, rotation) under which every frame's centreline is two arcs. :func:`refine_base`
finds it by least squares over many frames at once, each frame's ``(q1, q2)`` fitted jointly
inside (variable projection); ``dy`` moves the arclength origin too. Straight frames fix the
lateral offset and the angle; bent frames are needed for ``dy``. A weak prior (a few pixels)
keeps a direction the frames do not determine at the calibrated value instead of letting it
wander. Its uncertainty is measured, not modelled: the pose is refined separately on two
halves of the frames, and half their difference is reported.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from cilia.vision.calibration import Calibration
from cilia.vision.fits import _arc_end, _fit_joint, fit_arc_with_pose
from cilia.vision.measurement import FrameMeasurement
from cilia.vision.settings import ExtractionSettings

__all__ = ["BaseRefinement", "refine_base"]

# The prior's width (px): a calibration is rarely off by more than this.
_PRIOR_PX = 3.0

FLOOR = (0.2, 0.15)
"""Corrections below ``(px, degrees)`` are within what the refinement itself gets wrong on an
exact calibration (see :attr:`BaseRefinement.significant`)."""


@dataclass(frozen=True)
class BaseRefinement:
    """The refined base pose and what it rests on.

    Parameters
    ----------
    calibration : Calibration
        The input calibration with ``base`` and ``direction`` corrected.
    offset : tuple of float [px]
        The correction of the base in the rectified image ``(du, dv)``.
    rotation : float [deg]
        The correction of ``direction``, counter-clockwise on screen.
    uncertainty : tuple of float [px, deg]
        ``(base_px, rotation_deg)``: half the difference between the poses refined on two
        halves of the frames (the base as a distance).
    frames : int
        Frames used.
    residual : tuple of float [m]
        RMS distance of the centrelines to their arcs before and after.
    """

    calibration: Calibration
    offset: tuple[float, float]
    rotation: float
    uncertainty: tuple[float, float]
    frames: int
    residual: tuple[float, float]

    @property
    def significant(self) -> bool:
        """Whether the correction exceeds the refinement's own bias floor.

        ``True`` when the base moves by more than 0.2 px or turns by more than 0.15 degrees
        (``FLOOR``). On exact calibrations of rendered cilia the refinement moves the base by
        0.05-0.07 px and turns it by 0.05-0.06 degrees, systematically (the centreline's own
        small deviations from two arcs); a smaller correction is not worth applying.
        """
        return bool(math.hypot(*self.offset) > FLOOR[0] or abs(self.rotation) > FLOOR[1])

    def __str__(self) -> str:
        applied = "" if self.significant else " (not applied: within its bias floor)"
        return (
            f"base refined on {self.frames} frames{applied}: moved by ({self.offset[0]:+.2f}, "
            f"{self.offset[1]:+.2f}) px ± {self.uncertainty[0]:.2f} px, turned by "
            f"{self.rotation:+.3f}° ± {self.uncertainty[1]:.3f}° (statistical; bias floor "
            f"{FLOOR[0]:g} px, {FLOOR[1]:g}°); centreline residual "
            f"{self.residual[0] * 1e6:.2f} → {self.residual[1] * 1e6:.2f} µm"
        )


@dataclass
class _Frame:
    xy: NDArray[np.float64]
    s: NDArray[np.float64]
    first: NDArray[np.bool_]
    second: NDArray[np.bool_]


def _frames(
    measurements: Sequence[FrameMeasurement], calibration: Calibration, settings: ExtractionSettings
) -> list[_Frame]:
    length1, length2 = calibration.lengths
    tip_margin = 0.5 * calibration.diameter if settings.tip_margin is None else settings.tip_margin
    frames = []
    for m in measurements:
        if not m.ok or m.centerline is None or m.arclength is None:
            continue
        xy = calibration.to_model(m.centerline)[::2]
        s = np.asarray(m.arclength)[::2]
        first = (s >= settings.base_margin) & (s <= length1 - settings.junction_gap)
        second = (s >= length1 + settings.junction_gap) & (s <= length1 + length2 - tip_margin)
        if first.sum() >= settings.min_points and second.sum() >= settings.min_points:
            frames.append(_Frame(xy, s, first, second))
    return frames


def _residuals(pose: NDArray[np.float64], frames: list[_Frame], length1: float) -> NDArray:
    """Every frame's joint-fit residuals (m) with the base at ``pose = (dx, dy, dphi)``."""
    dx, dy, dphi = pose
    cos_p, sin_p = math.cos(dphi), math.sin(dphi)
    pieces = []
    for frame in frames:
        d = frame.xy - (dx, dy)
        # Rotate by -dphi: the true base tangent is the calibrated one turned by dphi toward +x.
        xy = np.stack([d[:, 0] * cos_p - d[:, 1] * sin_p, d[:, 0] * sin_p + d[:, 1] * cos_p], 1)
        first, second = xy[frame.first], xy[frame.second]
        q1, _ = fit_arc_with_pose(first, (0.0, 0.0), 0.0)
        end, angle = _arc_end(np.zeros(2), 0.0, q1, length1)
        q2, _ = fit_arc_with_pose(second, end, angle)
        q, _ = _fit_joint(first, second, np.array([q1, q2]), length1)
        r1 = q[0] * 0.5 * (first[:, 0] ** 2 + first[:, 1] ** 2) - first[:, 0]
        end, angle = _arc_end(np.zeros(2), 0.0, q[0], length1)
        e = second - end
        u = e[:, 0] * math.sin(angle) + e[:, 1] * math.cos(angle)
        w = e[:, 0] * math.cos(angle) - e[:, 1] * math.sin(angle)
        r2 = q[1] * 0.5 * (u * u + w * w) - w
        # Each frame weighs the same, whatever its number of points.
        weight = 1.0 / math.sqrt(r1.size + r2.size)
        pieces.append(np.concatenate([r1, r2]) * weight)
    return np.concatenate(pieces)


def _solve(frames: list[_Frame], calibration: Calibration) -> tuple[NDArray, float, float]:
    length1 = calibration.lengths[0]
    pixel = 1.0 / calibration.scale
    start = _residuals(np.zeros(3), frames, length1)
    before = float(np.sqrt(np.mean(start**2) * start.size / len(frames)))
    # The prior: each parameter's deviation in units of _PRIOR_PX pixels (the angle as the
    # lateral move it makes at the tip), weighted like one frame's RMS residual.
    spread = np.array([_PRIOR_PX * pixel, _PRIOR_PX * pixel, _PRIOR_PX * pixel / length1])
    typical = max(before / math.sqrt(len(frames)), 1e-9)

    def residuals(pose: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.concatenate([_residuals(pose, frames, length1), typical * pose / spread])

    solution = least_squares(
        residuals, np.zeros(3), x_scale=spread, diff_step=1e-3, method="lm", max_nfev=200
    )
    end = _residuals(solution.x, frames, length1)
    after = float(np.sqrt(np.mean(end**2) * end.size / len(frames)))
    return solution.x, before, after


def _apply(calibration: Calibration, pose: NDArray[np.float64]) -> Calibration:
    dx, dy, dphi = pose
    base = np.asarray(calibration.base) + calibration.scale * (
        dx * calibration.lateral + dy * calibration.tangent
    )
    # dphi turns the tangent toward the model's +x: clockwise on screen unless mirrored.
    turn = -math.degrees(dphi) * (-1.0 if calibration.mirror else 1.0)
    return dataclasses.replace(
        calibration,
        base=(float(base[0]), float(base[1])),
        direction=float(calibration.direction + turn),
    )


def refine_base(
    measurements: Sequence[FrameMeasurement],
    calibration: Calibration,
    settings: ExtractionSettings | None = None,
) -> BaseRefinement:
    """Refine the calibration's base pose on frames measured with it (see the module notes).

    Parameters
    ----------
    measurements : sequence of FrameMeasurement
        Frames measured with ``calibration`` and ``keep_geometry=True``; failed ones are
        skipped. Frames of different shapes (straight and bent) determine the pose best.
    calibration : Calibration
        The calibration they were measured with.
    settings : ExtractionSettings, optional
        Their settings (margins); defaults when omitted.

    Returns
    -------
    BaseRefinement
        The corrected calibration, the correction, its uncertainty (from two halves of the
        frames) and the residuals before and after.

    Raises
    ------
    ValueError
        With fewer than 4 usable frames (kept geometry, both curvatures measured).
    """
    settings = settings or ExtractionSettings()
    frames = _frames(measurements, calibration, settings)
    if len(frames) < 4:
        raise ValueError(
            f"refine_base needs at least 4 measured frames with kept geometry, got {len(frames)}"
        )
    pose, before, after = _solve(frames, calibration)
    halves = [_solve(frames[k::2], calibration)[0] for k in (0, 1)]
    refined = _apply(calibration, pose)
    half_base = 0.5 * calibration.scale * float(np.hypot(*(halves[0][:2] - halves[1][:2])))
    half_angle = 0.5 * math.degrees(abs(halves[0][2] - halves[1][2]))
    rectified = np.asarray(refined.base) - np.asarray(calibration.base)
    return BaseRefinement(
        calibration=refined,
        offset=(float(rectified[0]), float(rectified[1])),
        rotation=float(refined.direction - calibration.direction),
        uncertainty=(half_base, half_angle),
        frames=len(frames),
        residual=(before, after),
    )
