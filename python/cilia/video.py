"""From video to curvatures: the public names of :mod:`cilia.vision`, under the name the
pipeline has always had (``cilia.video.extract`` and friends). See :mod:`cilia.vision`."""

from cilia.vision import (
    CSV_COLUMNS,
    Calibration,
    ExtractionResult,
    ExtractionSettings,
    ExtractionSummary,
    FrameFlag,
    FrameMeasurement,
    estimate_calibration,
    extract,
    extract_frames,
    fit_arc_with_pose,
    fit_circle_hyper,
    fit_segments,
    measure_frame,
    read_curvatures,
)

__all__ = [
    "CSV_COLUMNS",
    "Calibration",
    "ExtractionResult",
    "ExtractionSettings",
    "ExtractionSummary",
    "FrameFlag",
    "FrameMeasurement",
    "estimate_calibration",
    "extract",
    "extract_frames",
    "fit_arc_with_pose",
    "fit_circle_hyper",
    "fit_segments",
    "measure_frame",
    "read_curvatures",
]
