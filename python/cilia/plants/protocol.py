"""The external-plant protocol: what cilia needs from a cilium it does not simulate itself.

A plant is any object with two methods (a simulator, or the driver of a real rig)::

    plant.reset()              -> Measurement   # the cilium at rest, before the run
    plant.step(pressure, dt)   -> Measurement   # apply pressure (Pa, (2,)) for dt seconds

and each returns what a camera would give: the curvatures ``q`` (1/m, fitted to the cilium's
centreline as :func:`cilia.video.fit_segments` defines them), optionally the real tip (m) and
a time stamp (s, the exposure time of the frame; ``None`` means "now"). A rig whose camera has
no new frame returns the last one with its old time stamp. The rate ``q'`` is never part of a
measurement: on a rig nobody measures it, so cilia estimates it (:class:`cilia.Estimator`).

For convenience a plant may also return a :class:`Measurement`-like mapping with a ``"q"`` key,
a bare ``q``, or the older ``(q, qd)`` pair (its ``qd`` is ignored).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

__all__ = ["Measurement", "Plant", "as_measurement"]

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Measurement:
    """What a camera sees of the cilium at one instant.

    Parameters
    ----------
    q : ndarray, shape (2,) [1/m]
        Segment curvatures ``(q1, q2)``, segment 1 at the base.
    tip : ndarray, shape (2,) or None, optional [m]
        Tip position in the base frame, when the plant can tell it. Default ``None``.
    time : float or None, optional [s]
        Time stamp of the measurement on the run's clock. Default ``None``: the end of the step.
    """

    q: Array
    tip: Array | None = None
    time: float | None = None


@runtime_checkable
class Plant(Protocol):
    """Anything cilia can close its loop on (see the module notes).

    A structural protocol: any object with ``reset()`` and ``step(pressure, dt)`` is a plant,
    whether or not it derives from this class (``isinstance`` checks that both methods exist).

    Parameters
    ----------
    *args
        Not used: a protocol cannot be instantiated itself, and a class that derives from it
        keeps its own constructor.
    **kwargs
        Not used (as ``*args``).
    """

    def reset(self) -> Any:
        """Puts the cilium at rest and returns its measurement.

        Returns
        -------
        Measurement or object
            The cilium at rest, before the run: a :class:`Measurement`, or any of the forms
            :func:`as_measurement` accepts.
        """
        ...

    def step(self, pressure: Array, dt: float) -> Any:
        """Applies ``pressure`` for ``dt`` seconds and returns the measurement after.

        Parameters
        ----------
        pressure : ndarray, shape (2,) [Pa]
            Gauge pressures ``(P1, P2)`` of the two valves, held during the step.
        dt : float [s]
            Duration of the step.

        Returns
        -------
        Measurement or object
            What the camera sees at the end of the step: a :class:`Measurement`, or any of
            the forms :func:`as_measurement` accepts.
        """
        ...


def _vector(value: Any, what: str) -> Array:
    try:
        arr = np.asarray(value)
    except Exception as e:
        raise ValueError(f"{what} must be two numbers, got {value!r}: {e}") from None
    if arr.dtype.kind not in "iuf":
        raise ValueError(f"{what} must be two real numbers, got dtype {arr.dtype}")
    arr = arr.astype(np.float64).ravel() if arr.shape in ((2,), (1, 2), (2, 1)) else arr
    if arr.shape != (2,):
        raise ValueError(f"{what} must have shape (2,), got {np.shape(value)}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{what} is not finite: {arr.tolist()}")
    return arr


def as_measurement(value: Any, what: str) -> Measurement:
    """``value`` (a plant's return) as a validated :class:`Measurement`.

    Parameters
    ----------
    value : Measurement, mapping, tuple or array_like [1/m]
        What a plant returned: a :class:`Measurement`; a mapping with a ``"q"`` key and
        optional ``"tip"`` (m) and ``"time"`` (s) keys; the older ``(q, qd)`` pair, whose
        ``qd`` is ignored; or a bare ``q``. Curvatures in 1/m, as two real numbers (shape
        ``(2,)``, ``(1, 2)`` or ``(2, 1)``).
    what : str
        The call that returned ``value``, for the error messages (e.g.
        ``"plant.step() at t = 0.25 s"``).

    Returns
    -------
    Measurement
        ``q`` (1/m) and ``tip`` (m, or ``None``) as finite float64 arrays of shape ``(2,)``,
        ``time`` as a finite float (s) or ``None``.

    Raises
    ------
    ValueError
        Naming ``what`` (e.g. ``"plant.step() at t = 0.25 s"``) and the problem: a wrong shape,
        a non-finite curvature or tip, a bad time stamp.
    """
    tip: Any = None
    time: Any = None
    if isinstance(value, Measurement):
        q, tip, time = value.q, value.tip, value.time
    elif isinstance(value, Mapping):
        if "q" not in value:
            raise ValueError(f"{what} returned a mapping without 'q': keys {sorted(value)}")
        q, tip, time = value["q"], value.get("tip"), value.get("time")
    elif isinstance(value, tuple) and len(value) == 2 and np.ndim(value[0]) == 1:
        q = value[0]  # the older (q, qd) form: qd is not a measurement
    else:
        q = value
    q_arr = _vector(q, f"q returned by {what}")
    tip_arr = None if tip is None else _vector(tip, f"tip returned by {what}")
    stamp = None
    if time is not None:
        if isinstance(time, bool):
            raise ValueError(f"time returned by {what} must be a number (s), got {time!r}")
        try:
            stamp = float(time)
        except (TypeError, ValueError):
            raise ValueError(
                f"time returned by {what} must be a number (s), got {time!r}"
            ) from None
        if not math.isfinite(stamp):
            raise ValueError(f"time returned by {what} must be finite (s), got {stamp}")
    return Measurement(q_arr, tip_arr, stamp)
