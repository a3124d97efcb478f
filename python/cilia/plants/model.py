"""The built-in PCC model behind the external-plant protocol: the same loop that drives a rod
or a rig can drive the model, which makes every loop checkable against the built-in
simulator (algorithm against algorithm)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from cilia import _cilia
from cilia.params import CiliumParams
from cilia.plants.protocol import Measurement

__all__ = ["ModelPlant"]

Array = NDArray[np.float64]


class ModelPlant:
    """The lumped PCC model (eq. 1) integrated by the core's RK4, as a plant.

    Parameters
    ----------
    params : CiliumParams or None, optional
        The simulated cilium. Default: the shipped default.
    dt : float or None, optional [s]
        Largest RK4 step. Default: the recommended stable step at the straight pose and at the
        design loop's start, whichever is smaller.
    x0 : array_like, shape (4,) or None, optional [1/m, 1/m, 1/(m s), 1/(m s)]
        State ``(q1, q2, qd1, qd2)`` after :meth:`reset`. Default: straight, at rest.

    Attributes
    ----------
    params : CiliumParams
        The simulated cilium.
    dt : float [s]
        Largest RK4 step (given or chosen).

    Raises
    ------
    ValueError
        ``params`` not a :class:`~cilia.CiliumParams`, ``dt`` not finite and > 0, or ``x0``
        not four finite numbers.

    Notes
    -----
    Measurements are exact: ``q`` is the model's curvature and ``tip`` its PCC tip; the loop's
    :class:`cilia.Sensing` adds camera rate, latency and noise. :attr:`state` is the true state
    (for tests; a real plant has none).
    """

    def __init__(
        self,
        params: CiliumParams | None = None,
        *,
        dt: float | None = None,
        x0: ArrayLike | None = None,
    ) -> None:
        self.params = params if params is not None else CiliumParams.default()
        if not isinstance(self.params, CiliumParams):
            raise ValueError("params must be a cilia.CiliumParams")
        self._model = _cilia.Model(self.params.to_dict())
        if dt is None:
            limits = [
                float(self._model.stable_step(q, (0.0, 0.0), (0.0, 0.0))["recommended"])
                for q in ((0.0, 0.0), (1.35 / self.params.length[0], 0.8 / self.params.length[1]))
            ]
            dt = min(limits)
        if not (isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0):
            raise ValueError(f"dt must be finite and > 0 (s), got {dt!r}")
        self.dt = float(dt)
        start = np.zeros(4) if x0 is None else np.asarray(x0, dtype=np.float64).ravel()
        if start.shape != (4,) or not np.all(np.isfinite(start)):
            raise ValueError(f"x0 must be four finite numbers (q1, q2, qd1, qd2), got {x0!r}")
        self._x0 = start
        self._x = start.copy()
        self._t = 0.0

    @property
    def state(self) -> Array:
        """The true state ``(q1, q2, qd1, qd2)``.

        A copy, shape ``(4,)``: curvatures in 1/m, their rates in 1/(m s).
        """
        return self._x.copy()

    def _measure(self) -> Measurement:
        q = self._x[:2].copy()
        tip = self._model.tip(q.reshape(1, 2))[0]
        return Measurement(q=q, tip=tip, time=self._t)

    def reset(self) -> Measurement:
        """Back to ``x0`` at time 0.

        Returns
        -------
        Measurement
            The measurement at ``x0``: curvatures (1/m), PCC tip (m), time 0 s.
        """
        self._x = self._x0.copy()
        self._t = 0.0
        return self._measure()

    def step(self, pressure: ArrayLike, dt: float) -> Measurement:
        """Holds ``pressure`` for ``dt`` seconds (RK4 steps of at most :attr:`dt`).

        Parameters
        ----------
        pressure : array_like, shape (2,) [Pa]
            Gauge pressures ``(P1, P2)``, held during the step.
        dt : float [s]
            Duration of the step.

        Returns
        -------
        Measurement
            The exact curvatures (1/m), the PCC tip (m) and the time (s) at the end of the step.

        Raises
        ------
        ValueError
            ``pressure`` not of shape ``(2,)``.
        """
        p = np.asarray(pressure, dtype=np.float64).ravel()
        if p.shape != (2,):
            raise ValueError(f"pressure must have shape (2,), got {np.shape(pressure)}")
        x = self._model.advance(tuple(self._x), tuple(p), float(dt), self.dt)
        self._x = np.array(x)
        self._t += float(dt)
        return self._measure()
