"""Per-frame flags: why a frame's curvatures are missing or suspect."""

from __future__ import annotations

import enum


class FrameFlag(enum.IntFlag):
    """Why a frame's curvatures are missing or suspect (combinable)."""

    OK = 0
    #: The frame is (nearly) uniform: no dark object on a bright background (all black/white).
    LOW_CONTRAST = enum.auto()
    #: No foreground region at all.
    NO_CONTOUR = enum.auto()
    #: The largest region does not stand on the calibrated base (cilium missing or off base).
    OFF_BASE = enum.auto()
    #: The cilium's outline touches the image or ROI border (clipped).
    BORDER = enum.auto()
    #: No tip found on the outline (no half turn where the two edges meet).
    NO_TIP = enum.auto()
    #: The measured centerline length disagrees with ``L1 + L2`` beyond the tolerance.
    LENGTH = enum.auto()
    #: Too few centerline points on segment 1 or 2.
    FEW_POINTS = enum.auto()
    #: The RMS distance of the centerline to the fitted arcs exceeds the tolerance.
    POOR_FIT = enum.auto()
    #: The frame could not be decoded (a corrupt or truncated file); no row follows it.
    DECODE_ERROR = enum.auto()
    #: The measurement raised (an unforeseen frame or a bug); the message is in the summary.
    ERROR = enum.auto()

    def names(self) -> str:
        """``|``-joined flag names, ``""`` for OK."""
        return "|".join(flag.name for flag in FrameFlag if flag and flag in self and flag.name)

    @classmethod
    def parse(cls, text: str) -> FrameFlag:
        """Inverse of :meth:`names`."""
        value = cls.OK
        for name in filter(None, text.split("|")):
            value |= cls[name]
        return value


# Flags after which the frame's curvatures are NaN.
FATAL = (
    FrameFlag.LOW_CONTRAST
    | FrameFlag.NO_CONTOUR
    | FrameFlag.OFF_BASE
    | FrameFlag.BORDER
    | FrameFlag.NO_TIP
    | FrameFlag.LENGTH
    | FrameFlag.DECODE_ERROR
    | FrameFlag.ERROR
)
