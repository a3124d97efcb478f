"""From video to curvatures: the vision pipeline of the paper's Sec. II-B (DESIGN.md §8).

Per frame: grayscale -> threshold (Otsu by default) -> largest contour -> the cilium's
centerline between both edges -> split into the two segments at the calibrated arclength ``L1``
-> one arc fit per segment -> signed curvatures ``(q1, q2)`` in 1/m, in the conventions of
DESIGN.md §2 (base tangent +y, ``q > 0`` bends toward the model's +x).

Where this differs from the paper and why:

* The paper fits the *upper profile* (one edge). An edge of a segment of curvature ``q`` and
  radius ``r`` has curvature ``q / (1 -+ q r)``, not ``q`` (DESIGN.md §8); PCC describes the
  centerline, so the centerline is used. It is the midpoint of paired points of the two edges;
  paired points also give the centerline arclength exactly, ``s = (s_A + s_B) / 2``, because the
  edges' arclengths are ``s -+ r phi(s)``.
* The paper fits a circle by least squares and reads its radius. ``1/R`` has no sign and blows
  up on the straight frames that every cycle passes through (the "well known numerical
  instability" of Sec. II-B). Here each segment is fitted with its base pose known (segment 1:
  the calibrated base; segment 2: the fitted end pose of segment 1), leaving the curvature as
  the only unknown. With the pose known the circle through the segment's base is
  ``kappa (u^2 + w^2) / 2 - w = 0`` in the segment's frame (``u`` along the base tangent, ``w``
  toward +x), linear in ``kappa``: a closed-form least-squares fit, continuous through zero and
  about five times less spread than a free circle (DESIGN.md §8). A free algebraic circle fit
  (Hyper, Al-Sharadqah & Chernov 2009) with the sign of ``kappa = 2A / sqrt(B^2 + C^2 - 4AD)``
  taken from the direction of travel is available as ``method="hyper"``.

Failures never raise mid-run: a frame where the cilium is not found or the fit is poor gets
NaN curvatures and :class:`FrameFlag` flags, and the run's :class:`ExtractionSummary` counts them.
Rows are streamed to a temporary CSV that is moved into place at the end; an interrupted run
leaves what it measured in ``<output>.partial.csv``. The CSV's header is ``CSV_COLUMNS``:
``frame, time_s, q1_per_m, q2_per_m, rms1_m, rms2_m, points1, points2, length_ratio, flags``,
that is the frame index, its time [s], the curvatures ``(q1, q2)`` [1/m], each segment's RMS
distance to its arc [m], the centerline points per segment, the measured over the calibrated
centerline length [-], and the frame's :class:`FrameFlag` names joined by ``|`` (empty when
measured). :func:`read_curvatures` reads such a file back.

The package has one module per concept: :mod:`~cilia.vision.calibration` (scale, base pose,
homography; the estimate from a straight frame), :mod:`~cilia.vision.support` (uneven light and
a substrate under the cilium, in that frame), :mod:`~cilia.vision.target` (homography and scale
from a chessboard or a ruler), :mod:`~cilia.vision.backlight` (the backlight as a smooth surface),
:mod:`~cilia.vision.region` (where in a frame
the cilium can be: no hand-drawn ROI, substrates and holders of any width cut away),
:mod:`~cilia.vision.segmentation` (dark pixels, sub-pixel outline),
:mod:`~cilia.vision.centerline` (edge pairing), :mod:`~cilia.vision.fits` (the arc fits),
:mod:`~cilia.vision.measurement` (one frame), :mod:`~cilia.vision.smear` (a motion-blurred
frame, from its exposure-averaged darkness), :mod:`~cilia.vision.refine` (the base pose refined
across frames), :mod:`~cilia.vision.reader` (video files), :mod:`~cilia.vision.extraction` (the
run over a video) and :mod:`~cilia.vision.tracker` (the live tracker). :mod:`cilia.video`
re-exports the same public names.
"""

from cilia.vision.calibration import Calibration, estimate_calibration
from cilia.vision.extraction import (
    CSV_COLUMNS,
    ExtractionResult,
    ExtractionSummary,
    extract,
    extract_frames,
    read_curvatures,
)
from cilia.vision.fits import fit_arc_with_pose, fit_circle_hyper, fit_segments
from cilia.vision.flags import FrameFlag
from cilia.vision.measurement import FrameMeasurement, measure_frame
from cilia.vision.refine import BaseRefinement, refine_base
from cilia.vision.settings import ExtractionSettings
from cilia.vision.target import TargetCalibration, calibrate_target, scale_from_points
from cilia.vision.tracker import TrackedFrame, TrackedPlant, Tracker, TrackerStats, pcc_camera

__all__ = [
    "CSV_COLUMNS",
    "BaseRefinement",
    "Calibration",
    "ExtractionResult",
    "ExtractionSettings",
    "ExtractionSummary",
    "FrameFlag",
    "FrameMeasurement",
    "TargetCalibration",
    "TrackedFrame",
    "TrackedPlant",
    "Tracker",
    "TrackerStats",
    "calibrate_target",
    "estimate_calibration",
    "extract",
    "extract_frames",
    "fit_arc_with_pose",
    "fit_circle_hyper",
    "fit_segments",
    "measure_frame",
    "pcc_camera",
    "read_curvatures",
    "refine_base",
    "scale_from_points",
]
