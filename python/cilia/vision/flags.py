"""Per-frame flags: why a frame's curvatures are missing or suspect."""

from __future__ import annotations

import enum


class FrameFlag(enum.IntFlag):
    """Why a frame's curvatures are missing or suspect (combinable).

    An :class:`enum.IntFlag`: a frame's flags are or-ed together, and ``OK`` (0) is none. The
    CSV of :func:`extract` writes them as their ``|``-joined names (:meth:`names`), which
    :meth:`parse` reads back. In :func:`measure_frame` any flag but ``OK`` leaves the frame's
    curvatures NaN. Each flag's meaning is documented with it, as a member of the class.

    Parameters
    ----------
    value : int
        The flags' bits: ``FrameFlag(5)`` is ``LOW_CONTRAST | OFF_BASE``.
    names, module, qualname, type, start, boundary : optional
        :class:`enum.Enum`'s functional API, inherited; they cannot be used with
        ``FrameFlag``, which has members (``TypeError``).
    """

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
    #: The outline shows a motion blur (longer than the cilium or far from two arcs) that the
    #: exposure-averaged darkness could not measure (a particle on the smear, the smear
    #: leaving the view or the window); see :mod:`cilia.vision.smear`.
    SMEARED = enum.auto()

    def names(self) -> str:
        """The flags' names joined by ``|``, as the CSV of :func:`extract` writes them.

        Returns
        -------
        str
            E.g. ``"LOW_CONTRAST|OFF_BASE"``; ``""`` for ``OK``.
        """
        return "|".join(flag.name for flag in FrameFlag if flag and flag in self and flag.name)

    @classmethod
    def parse(cls, text: str) -> FrameFlag:
        """Read flags from their names: the inverse of :meth:`names`.

        Parameters
        ----------
        text : str
            Flag names joined by ``|``; ``""`` (or ``"OK"``) is ``OK``.

        Returns
        -------
        FrameFlag
            The or of the named flags.

        Raises
        ------
        KeyError
            For a name that is not a flag's.
        """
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
    | FrameFlag.SMEARED
)
