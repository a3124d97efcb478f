"""Tuning of the per-frame measurement."""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class ExtractionSettings:
    """Tuning of the per-frame measurement; the defaults suit 20-60 px wide cilia.

    Parameters
    ----------
    threshold : int or None [grey level]
        Fixed grey-level threshold in [0, 255] (pixels at or below it are the cilium); ``None``
        (default) for Otsu's per frame.
    presmooth : float [px]
        Gaussian blur of the cilium's neighbourhood where sub-pixel edges are found, >= 0;
        0 disables. Default 1.0.
    contour_smoothing : float [px]
        Gaussian smoothing of the outline along its length, >= 0. Default 1.5.
    min_contrast : float [grey level]
        Least grey-level difference between background and cilium across the outline (3 px
        outside minus 3 px inside, medians), >= 0. Default 25.
    method : {"pose", "hyper"}
        ``"pose"``: curvature alone, base pose known (default); ``"hyper"``: free circle fit.
    junction_gap : float [m]
        Centerline within this arclength of the segment junction is used by neither fit
        (the split is uncertain by a few pixels), >= 0. Default 0.1e-3.
    base_margin : float [m]
        Centerline within this arclength of the base is not used (the outline bends into
        the holder there), >= 0. Default 0.1e-3.
    tip_margin : float or None [m]
        Centerline within this arclength of the tip is not used (paired edges end at the
        tip), >= 0; ``None`` (default): half a diameter.
    max_residual : float or None [m]
        Largest RMS distance of a segment's centerline to its arc, >= 0; ``None`` (default):
        5 % of the diameter.
    length_tolerance : float [-]
        Largest relative mismatch of the measured and calibrated centerline length, in (0, 1).
        Default 0.1.
    min_points : int
        Least centerline points per segment, >= 3. Default 8.
    joint : bool
        With ``method="pose"``: refine both curvatures together after the sequential fit
        (Gauss-Newton on the same residuals; default). The sequential fit hands segment 1's
        error to segment 2 through the end pose; the joint fit spreads local errors of a real,
        not quite PCC, cilium and of the calibration over both segments. On the shipped
        renders it is 2.5-3x more accurate (0.018% / 0.041% of the range against 0.050% /
        0.123%) and 2-4x less sensitive to a 1-px error in the calibrated base.
    edge_level : {"local", "global"}
        Where a sub-pixel edge is placed: at the half-way level between the local dark and
        bright plateaus (default; right under uneven light), or at the frame's threshold.
    illumination : {"uneven", "even"}
        ``"uneven"`` (default): the threshold follows the backlight, fitted per frame as a
        smooth surface (vignetting, gradients, drift;
        :func:`cilia.vision.region.threshold_surface`); ``"even"``: one Otsu threshold per
        frame. Both are computed in front of the base face only. Ignored when ``threshold`` is
        given.
    motion_blur : bool
        Measure a frame whose outline shows a motion blur (a smeared tip: the outline's length
        or its fit off, no tip, little edge contrast) from its exposure-averaged darkness
        instead (:mod:`cilia.vision.smear`; default). ``False``: such a frame keeps the
        outline's flags, or its measurement when those are within the tolerances.
    """

    threshold: int | None = None
    presmooth: float = 1.0
    contour_smoothing: float = 1.5
    min_contrast: float = 25.0
    method: str = "pose"
    junction_gap: float = 0.1e-3
    base_margin: float = 0.1e-3
    tip_margin: float | None = None
    max_residual: float | None = None
    length_tolerance: float = 0.1
    min_points: int = 8
    joint: bool = True
    edge_level: str = "local"
    illumination: str = "uneven"
    motion_blur: bool = True

    def __post_init__(self) -> None:
        if self.threshold is not None and (
            int(self.threshold) != self.threshold or not 0 <= self.threshold <= 255
        ):
            raise ValueError(
                f"threshold must be None or an integer in [0, 255], got {self.threshold!r}"
            )
        for name in (
            "presmooth",
            "contour_smoothing",
            "min_contrast",
            "junction_gap",
            "base_margin",
        ):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be finite and >= 0, got {value!r}")
        if self.edge_level not in ("local", "global"):
            raise ValueError(f"edge_level must be 'local' or 'global', got {self.edge_level!r}")
        if self.illumination not in ("uneven", "even"):
            raise ValueError(f"illumination must be 'uneven' or 'even', got {self.illumination!r}")
        if not isinstance(self.motion_blur, bool):
            raise ValueError(f"motion_blur must be True or False, got {self.motion_blur!r}")
        if self.method not in ("pose", "hyper"):
            raise ValueError(f"method must be 'pose' or 'hyper', got {self.method!r}")
        for name in ("tip_margin", "max_residual"):
            value = getattr(self, name)
            if value is not None and not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"{name} must be None or finite and >= 0 (m), got {value!r}")
        if not (0.0 < self.length_tolerance < 1.0):
            raise ValueError(f"length_tolerance must be in (0, 1), got {self.length_tolerance!r}")
        if int(self.min_points) != self.min_points or self.min_points < 3:
            raise ValueError(f"min_points must be an integer >= 3, got {self.min_points!r}")
