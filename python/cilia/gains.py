"""Feedback gains designed for the sampled loop a real cilium runs in (DESIGN.md §10).

The robust law (feed-forward of the model's inverse dynamics along the reference plus PI on
``q̄ − q`` in pressure units) leaves the feedback only the model's errors to correct. Its gains
must respect what the loop does not model. Per segment, in units of the static gain
``g = a/k`` (so that ``L = k_p g`` is the loop gain), the design uses:

* **the model's slow mode**: ``q`` follows the pressure as a first-order lag of time constant
  ``τ = D_ii(q_c)/k`` at the loop's centre ``q_c`` (inertia relaxes in ~25 µs, DESIGN.md §4),
  held for each control period ``h``: ``G(z) = (1 − φ)/(z − φ)``, ``φ = e^{−h/τ}``;
* **the measurement's delay**: the sensing latency plus half a frame interval (a camera's
  frame is held until the next one), ``e^{−jω θ}``;
* **a margin for unmodelled fast dynamics**: a continuum cilium's segment-mean curvature moves
  faster than the lag in its first milliseconds (its higher bending modes); bounded as a
  direct feedthrough of up to ``β`` of the static gain, of either sign, within one period.

The PI controller ``C(z) = L (1 + ω_i h z/(z − 1))`` with ``ω_i = ω_c/4`` (``ω_c`` the loop's
crossover) is the largest ``L`` (found by bisection) for which the model's loop has a gain
margin ≥ 2 and a phase margin ≥ 45°, and the feedthrough cannot destabilize it:
``β |C S| ≤ 1/2`` at every frequency (small-gain theorem with a factor-2 margin; ``S`` the
model loop's sensitivity). :class:`GainDesign` reports all of it; :func:`loop_margins` gives
the same measures for gains chosen by hand.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from cilia import _check
from cilia.params import CiliumParams

__all__ = ["GainDesign", "SegmentDesign", "design_gains", "loop_margins"]

#: Gain margin, phase margin (degrees) and feedthrough small-gain bound the design keeps.
MIN_GAIN_MARGIN = 2.0
MIN_PHASE_MARGIN = 45.0
MAX_FEEDTHROUGH_GAIN = 0.5


@dataclass(frozen=True)
class SegmentDesign:
    """The sampled loop of one segment with given gains, and its margins.

    Built by :func:`design_gains` and :func:`loop_margins` (module notes).

    Parameters
    ----------
    loop_gain : float [-]
        ``L = k_p a/k``.
    integral_rate : float [1/s]
        ``ω_i = k_i/k_p``.
    kp : float [Pa m]
        Proportional gain in pressure units (Pa per 1/m).
    ki : float [Pa m/s]
        Integral gain in pressure units (Pa per (1/m)·s).
    time_constant : float [s]
        ``τ`` of the model's slow mode.
    delay : float [s]
        Measurement delay assumed.
    crossover : float [rad/s]
        Frequency where ``|L(e^{jωh})| = 1``; NaN when the loop gain stays below 1.
    gain_margin : float [-]
        Factor by which the loop gain can grow before instability (inf if never).
    phase_margin : float [deg]
        Phase margin (inf when there is no crossover).
    feedthrough_gain : float [-]
        ``max_ω β |C S|``: below 1 the assumed fast dynamics cannot destabilize the loop
        (the design keeps it at most 1/2).
    """

    loop_gain: float
    integral_rate: float
    kp: float
    ki: float
    time_constant: float
    delay: float
    crossover: float
    gain_margin: float
    phase_margin: float
    feedthrough_gain: float

    @property
    def safe(self) -> bool:
        """Whether the margins meet the design's bounds.

        True when the gain margin is at least 2, the phase margin at least 45° and the
        feedthrough gain at most 1/2.
        """
        return (
            self.gain_margin >= MIN_GAIN_MARGIN
            and self.phase_margin >= MIN_PHASE_MARGIN
            and self.feedthrough_gain <= MAX_FEEDTHROUGH_GAIN
        )

    def problems(self) -> list[str]:
        """What falls short of the design's bounds, in words.

        Returns
        -------
        list of str
            One sentence per margin that falls short (empty when :attr:`safe`).
        """
        out = []
        if self.gain_margin < MIN_GAIN_MARGIN:
            out.append(f"gain margin {self.gain_margin:.2f} < {MIN_GAIN_MARGIN}")
        if self.phase_margin < MIN_PHASE_MARGIN:
            out.append(f"phase margin {self.phase_margin:.0f}° < {MIN_PHASE_MARGIN:.0f}°")
        if self.feedthrough_gain > MAX_FEEDTHROUGH_GAIN:
            out.append(
                f"the fast response assumed unmodelled gets a loop gain of "
                f"{self.feedthrough_gain:.2f} > {MAX_FEEDTHROUGH_GAIN} (it would chatter at the "
                "Nyquist rate on a continuum cilium)"
            )
        return out


@dataclass(frozen=True)
class GainDesign:
    """Gains of both segments and what they were designed for.

    Parameters
    ----------
    segments : (SegmentDesign, SegmentDesign)
        The loop of the (base, tip) segment.
    control_period : float [s]
        ``h``, the controller period.
    delay : float [s]
        Measurement delay assumed.
    feedthrough : float [-]
        ``β``, the unmodelled fast response assumed, a fraction of the static gain.
    """

    segments: tuple[SegmentDesign, SegmentDesign]
    control_period: float
    delay: float
    feedthrough: float

    @property
    def kp(self) -> tuple[float, float]:
        """Proportional gains of the (base, tip) segment.

        In Pa per 1/m (Pa m).
        """
        return (self.segments[0].kp, self.segments[1].kp)

    @property
    def ki(self) -> tuple[float, float]:
        """Integral gains of the (base, tip) segment.

        In Pa per (1/m)·s (Pa m/s).
        """
        return (self.segments[0].ki, self.segments[1].ki)

    def to_dict(self) -> dict[str, Any]:
        """The design as plain values (JSON-ready).

        Returns
        -------
        dict
            ``control_period`` (s), ``delay`` (s), ``feedthrough`` and ``segments``, a list of
            two dicts of the :class:`SegmentDesign` fields (in their units).
        """
        return {
            "control_period": self.control_period,
            "delay": self.delay,
            "feedthrough": self.feedthrough,
            "segments": [s.__dict__.copy() for s in self.segments],
        }

    def summary(self) -> str:
        """The design in words: one line per segment with its gains and margins.

        Returns
        -------
        str
            A header line (period and delay in ms, feedthrough), then one line per segment.
        """
        lines = [
            f"gains for a {1e3 * self.control_period:g}-ms loop, measurement delay "
            f"{1e3 * self.delay:.1f} ms, unmodelled feedthrough {self.feedthrough:g}:"
        ]
        for i, s in enumerate(self.segments):
            lines.append(
                f"  segment {i + 1}: loop gain {s.loop_gain:.3g}, integral rate "
                f"{s.integral_rate:.3g} 1/s (kp {s.kp:.4g} Pa m, ki {s.ki:.4g} Pa m/s); "
                f"gain margin {s.gain_margin:.2f}, phase margin {s.phase_margin:.0f}°, "
                f"feedthrough loop gain {s.feedthrough_gain:.2f}"
            )
        return "\n".join(lines)


def _time_constants(model: CiliumParams, centre: Any) -> tuple[float, float]:
    from cilia.model import Cilium

    d = Cilium(model).damping_matrix(np.asarray(centre, dtype=float))
    return (float(d[0, 0] / model.stiffness[0]), float(d[1, 1] / model.stiffness[1]))


def _analyse(
    loop_gain: float, integral_rate: float, tau: float, h: float, delay: float, beta: float
) -> tuple[float, float, float, float]:
    """Crossover, gain margin, phase margin, feedthrough gain of one segment's loop."""
    w = np.geomspace(1e-3 / tau, math.pi / h, 4000)
    z = np.exp(1j * w * h)
    phi = math.exp(-h / tau)
    plant = (1.0 - phi) / (z - phi) * np.exp(-1j * w * delay)
    controller = loop_gain * (1.0 + integral_rate * h * z / (z - 1.0))
    open_loop = controller * plant
    sensitivity = 1.0 / (1.0 + open_loop)
    feedthrough = float(beta * np.max(np.abs(controller * sensitivity)))
    mag = np.abs(open_loop)
    phase = np.unwrap(np.angle(open_loop))
    # Gain margin: where the phase first falls through -180°.
    below = np.flatnonzero(phase <= -math.pi)
    # A vanishing loop there has an infinite margin (Python floats: no overflow warning).
    at = float(mag[below[0]]) if below.size else 0.0
    gain_margin = 1.0 / at if at > 0.0 else math.inf
    above = np.flatnonzero(mag >= 1.0)
    if above.size == 0:
        return math.nan, gain_margin, math.inf, feedthrough
    k = above[-1]
    crossover = float(w[k])
    phase_margin = float(180.0 + math.degrees(phase[k]))
    return crossover, gain_margin, phase_margin, feedthrough


def loop_margins(
    model: CiliumParams,
    kp: tuple[float, float],
    ki: tuple[float, float],
    *,
    control_period: float,
    delay: float = 0.0,
    feedthrough: float = 0.3,
    centre: Any = None,
) -> GainDesign:
    """The margins of given gains in the sampled loop.

    The same measures as :func:`design_gains` reports, for gains chosen by hand; the inputs
    are not checked.

    Parameters
    ----------
    model : CiliumParams
        The controller's model (identified).
    kp : (float, float) [Pa m]
        Proportional gains of the (base, tip) segment (Pa per 1/m).
    ki : (float, float) [Pa m/s]
        Integral gains (Pa per (1/m)·s); the integral rate is ``ki/kp`` (0 where ``kp`` is
        not > 0).
    control_period : float [s]
        Controller period ``h``, > 0.
    delay : float [s]
        Measurement delay, >= 0 (default 0; see :func:`design_gains`).
    feedthrough : float [-]
        ``β``, the unmodelled fast response as a fraction of the static gain (default 0.3).
    centre : (float, float) or None, optional [1/m]
        Curvatures where the time constants are taken (default: the middle of the reach).

    Returns
    -------
    GainDesign
        The given gains with their loops' margins.
    """
    centre = _centre(model) if centre is None else centre
    taus = _time_constants(model, centre)
    segments = []
    for i in range(2):
        g = model.area[i] / model.stiffness[i]
        loop_gain = kp[i] * g
        rate = ki[i] / kp[i] if kp[i] > 0 else 0.0
        c, gm, pm, ft = _analyse(loop_gain, rate, taus[i], control_period, delay, feedthrough)
        segments.append(SegmentDesign(loop_gain, rate, kp[i], ki[i], taus[i], delay, c, gm, pm, ft))
    return GainDesign((segments[0], segments[1]), control_period, delay, feedthrough)


def _centre(model: CiliumParams) -> tuple[float, float]:
    """The middle of the quasi-static reach (1/m): where the design loop is centred."""
    return tuple(
        0.5 * model.area[i] * (model.pressure_min[i] + model.pressure_max[i]) / model.stiffness[i]
        for i in range(2)
    )


def design_gains(
    model: CiliumParams,
    *,
    control_period: float = 1e-3,
    delay: float = 0.0,
    feedthrough: float = 0.3,
    centre: Any = None,
) -> GainDesign:
    """PI gains for the sampled loop (module notes).

    Parameters
    ----------
    model : CiliumParams
        The controller's model (identified).
    control_period : float [s]
        Controller period ``h``, > 0 (default 1e-3).
    delay : float [s]
        Measurement delay, >= 0 (default 0): the sensing latency plus half the frame interval
        (a 1-frame-late 100-fps camera: 15 ms; ``cilia.Sensing.delay`` gives it).
    feedthrough : float [-]
        ``β``, the unmodelled fast response as a fraction of the static gain, in [0, 1]
        (default 0.3: a segment-mean curvature of a rod moves up to that much within a few
        milliseconds beyond what the lag predicts).
    centre : (float, float) or None, optional [1/m]
        Curvatures where the time constants are taken (default: the middle of the reach).

    Returns
    -------
    GainDesign
        Per segment, the largest loop gain (at most 100) that keeps a gain margin >= 2, a
        phase margin >= 45° and a feedthrough gain <= 1/2, with its integral rate and
        margins.

    Raises
    ------
    ValueError
        A ``control_period``, ``delay`` or ``feedthrough`` out of its range.
    """
    control_period = _check.positive(control_period, "control_period")
    delay = _check.non_negative(delay, "delay")
    if not 0.0 <= _check.number(feedthrough, "feedthrough") <= 1.0:
        raise ValueError(f"feedthrough must be in [0, 1], got {feedthrough!r}")
    centre = _centre(model) if centre is None else centre
    taus = _time_constants(model, centre)
    h = float(control_period)
    segments = []
    for i in range(2):
        tau = taus[i]

        def trial(loop_gain: float, tau: float = tau) -> tuple[float, tuple]:
            # ω_i from the proportional loop's crossover, ω_c ≈ sqrt(L² − 1)/τ, at most 1/(4h)
            # and at least 1/τ (an integral slower than the plant does nothing useful).
            wc = math.sqrt(max(loop_gain**2 - 1.0, 0.0)) / tau
            rate = min(max(wc / 4.0, 1.0 / tau), 0.25 / h)
            return rate, _analyse(loop_gain, rate, tau, h, delay, feedthrough)

        def ok(loop_gain: float) -> bool:
            _, (_, gm, pm, ft) = trial(loop_gain)
            return gm >= MIN_GAIN_MARGIN and pm >= MIN_PHASE_MARGIN and ft <= MAX_FEEDTHROUGH_GAIN

        lo, hi = 0.0, 100.0
        if ok(hi):
            lo = hi
        else:
            for _ in range(40):
                mid = 0.5 * (lo + hi)
                lo, hi = (mid, hi) if ok(mid) else (lo, mid)
        loop_gain = lo
        rate, (c, gm, pm, ft) = trial(loop_gain)
        g = model.area[i] / model.stiffness[i]
        kp = loop_gain / g
        segments.append(SegmentDesign(loop_gain, rate, kp, kp * rate, tau, delay, c, gm, pm, ft))
    return GainDesign((segments[0], segments[1]), h, float(delay), float(feedthrough))
