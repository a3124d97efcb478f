"""Controller design for a real cilium (issue: sampled-data gains, reachable loops, the right
branch): the gain design against an independent pole computation, reach-aware loops that refuse
what the valves cannot give, and the two failures that used to pass silently."""

from __future__ import annotations

import math

import numpy as np
import pytest

import cilia
from cilia import gains


def _closed_loop_radius(loop_gain, rate, tau, h, delay_steps):
    """Largest pole modulus of 1 + C(z) G(z) z^-d = 0 for the discrete PI loop (independent of
    the frequency-response code): (z - 1)(z - φ) z^d + L (1 - φ)((1 + r h) z - 1) = 0."""
    phi = math.exp(-h / tau)
    base = np.polymul([1.0, -1.0], [1.0, -phi])
    lhs = np.polymul(base, np.r_[1.0, np.zeros(delay_steps)])
    rhs = loop_gain * (1.0 - phi) * np.array([1.0 + rate * h, -1.0])
    poly = lhs.copy()
    poly[-2:] += rhs
    return float(np.max(np.abs(np.roots(poly))))


@pytest.mark.parametrize("delay_steps", [0, 15, 60])
def test_gain_margin_agrees_with_the_closed_loop_poles(params, delay_steps):
    h = 1e-3
    design = gains.design_gains(params, control_period=h, delay=delay_steps * h)
    for s in design.segments:
        assert (
            _closed_loop_radius(s.loop_gain, s.integral_rate, s.time_constant, h, delay_steps) < 1
        )
        if math.isfinite(s.gain_margin):
            # At the gain margin a pole reaches the unit circle (within the grid's resolution).
            edge = _closed_loop_radius(
                s.loop_gain * s.gain_margin, s.integral_rate, s.time_constant, h, delay_steps
            )
            assert edge == pytest.approx(1.0, abs=2e-3), edge


def test_the_design_keeps_its_margins_and_the_feedthrough_bound_binds(params):
    d = gains.design_gains(params, control_period=1e-3)
    for s in d.segments:
        assert s.safe
        assert s.feedthrough_gain == pytest.approx(gains.MAX_FEEDTHROUGH_GAIN, rel=1e-3)
    # More delay, less gain; more assumed feedthrough, less gain.
    late = gains.design_gains(params, control_period=1e-3, delay=0.04)
    timid = gains.design_gains(params, control_period=1e-3, feedthrough=0.6)
    for a, b, c in zip(d.segments, late.segments, timid.segments, strict=True):
        assert b.loop_gain < a.loop_gain
        assert c.loop_gain < a.loop_gain
    # The old default (loop gain 10) is the chattering one: ~3 per sample for the feedthrough.
    old = gains.loop_margins(
        params,
        tuple(10 * params.stiffness[i] / params.area[i] for i in range(2)),
        tuple(200 * params.stiffness[i] / params.area[i] for i in range(2)),
        control_period=1e-3,
    )
    assert all(s.feedthrough_gain > 3.0 for s in old.segments)


def test_unsafe_gains_warn_with_the_reason_and_the_safe_value(params):
    loop = cilia.TipLoop.design(params, 0.5)
    with pytest.warns(RuntimeWarning, match=r"chatter.*Largest safe loop gains: 1\.6"):
        cilia.Controller(params, loop, "robust", loop_gain=10.0)
    with pytest.warns(RuntimeWarning, match="gain margin"):
        cilia.Controller(params, loop, "robust", loop_gain=1.0, sensing=cilia.Sensing(latency=0.5))


def test_derivative_time_scales_the_kp_in_use(params):
    # kd = kp·derivative_time with the designed (or given) kp, not the core's own default.
    loop = cilia.TipLoop.design(params, 0.5)
    designed = cilia.Controller(params, loop, "robust", derivative_time=0.01).gains
    assert designed["kd"] == pytest.approx([0.01 * k for k in designed["kp"]], rel=1e-12)
    given = cilia.Controller(params, loop, "robust", kp=(200.0, 300.0), derivative_time=0.02)
    assert given.gains["kd"] == pytest.approx([4.0, 6.0], rel=1e-12)
    explicit = cilia.Controller(params, loop, "robust", kd=1.5, derivative_time=0.02)
    assert explicit.gains["kd"] == pytest.approx([1.5, 1.5])
    assert cilia.Controller(params, loop, "robust").gains["kd"] == [0.0, 0.0]
    with pytest.raises(ValueError, match="derivative_time"):
        cilia.Controller(params, loop, "robust", derivative_time=-1.0)


def test_designed_loops_stay_inside_the_reach_at_their_frequency(params):
    for f in (0.1, 0.5, 1.0):
        loop = cilia.TipLoop.design(params, f, margin=0.1)
        low, high = cilia._cilia.loop_pressure_range(params.to_dict(), loop)
        for i in range(2):
            span = params.pressure_max[i] - params.pressure_min[i]
            assert low[i] >= params.pressure_min[i] + 0.1 * span - 1.0
            assert high[i] <= params.pressure_max[i] - 0.1 * span + 1.0
    # The damping pressure grows with frequency: the loop that fits at 1 Hz is smaller.
    assert cilia.TipLoop.design(params, 1.0).area < cilia.TipLoop.design(params, 0.1).area


def test_a_ratio_beyond_the_reach_is_refused_naming_the_largest(params):
    loop = cilia.TipLoop.design(params, 1.0)
    with pytest.raises(ValueError, match=r"largest feasible area ratio is (\d\.\d+)") as e:
        loop.with_area_ratio(1.5)
    best = float(e.value.args[0].rsplit(" ", 1)[-1])
    assert 1.0 < best < 1.5
    loop.with_area_ratio(0.99 * best)  # fits
    with pytest.raises(ValueError, match="largest feasible"):
        loop.with_area_ratio(1.02 * best)
    # A loop out of reach for the controller's model is refused before any run.
    stiff = params.scaled(stiffness=(1.5, 1.0))
    with pytest.raises(ValueError, match=r"out of the cilium's reach.*largest feasible"):
        cilia.Controller(stiff, loop.with_area_ratio(0.99 * best), "robust")


def test_a_reference_the_valves_cannot_follow_is_an_error(params):
    # A loop that fills the reach of the default cilium is out of reach for a base segment 50%
    # stiffer: at 0.1 cycle/s its valve saturates for seconds in each cycle. Run anyway, the
    # run stops once a valve has been saturated for a second without a break, keeping the
    # record; the external loop does the same.
    stiff = params.scaled(stiffness=(1.5, 1.0))
    loop = cilia.TipLoop.design(params, 0.1)
    ctl = cilia.Controller(stiff, loop, "robust", check_reach=False)
    x0 = [*ctl.path.start_curvature, 0.0, 0.0]
    with pytest.raises(cilia.SimulationError, match="stayed saturated") as e:
        cilia.simulate(stiff, duration=20.0, controller=ctl, control_period=1e-3, x0=x0)
    assert e.value.kind == "saturated"
    assert e.value.partial.time[-1] < 19.0
    with pytest.raises(cilia.SimulationError, match="stayed saturated") as e:
        cilia.simulate_external(
            cilia.plants.ModelPlant(stiff, x0=x0), ctl, duration=20.0, control_period=1e-3
        )
    assert e.value.kind == "saturated"
    run = cilia.simulate(
        stiff, duration=20.0, controller=ctl, control_period=1e-3, x0=x0, max_saturation=math.inf
    )
    assert max(run.metrics.saturation_fraction) > 0.05


def _near_straight_loop(params, frequency=0.5):
    l1, l2 = params.length
    c, a = 0.3, 0.28
    return cilia.TipLoop.curvature(
        [c / l1, c / l2],
        [[a / l1, 0.5 * a / l2]],
        [[0.0, -a * math.sqrt(3) / 2 / l2]],
        params.length,
        frequency,
    )


def test_the_issues_near_straight_loop_tracks_and_its_tip_reference_is_refused(params):
    loop = _near_straight_loop(params)
    ctl = cilia.Controller(params, loop, "robust")
    x0 = [*loop.start_curvature, 0.0, 0.0]
    run = cilia.simulate(params, duration=8.0, controller=ctl, control_period=1e-3, x0=x0)
    assert run.metrics.area_ratio >= 0.95
    assert max(run.metrics.saturation_fraction) == 0.0
    assert run.q_ref[:, 1].min() > 0.0  # stays on the reachable branch
    # The paper's tip-space reference jumps to the other branch there: now an error.
    tip = cilia.Controller(params, loop, "robust", reference="tip")
    with pytest.raises(cilia.SimulationError, match="stayed saturated"):
        cilia.simulate(params, duration=8.0, controller=tip, control_period=1e-3, x0=x0)


def test_the_issues_mirrored_start_comes_back_to_the_loop(params):
    loop = cilia.TipLoop.design(params, 0.5)
    ctl = cilia.Controller(params, loop, "robust")
    run = cilia.simulate(
        params, duration=8.0, controller=ctl, control_period=1e-3, x0=[-450, -160, 0, 0]
    )
    assert run.metrics.area_ratio >= 0.95
    assert run.metrics.tracking_rms < 0.01 * 2 * math.sqrt(loop.area / math.pi)


def test_camera_rate_sensing_with_designed_gains_tracks_the_model(params):
    # 100 fps, one frame late, 0.5% noise: the gains designed for that delay and the estimator
    # keep the matched model on its loop.
    sensing = cilia.Sensing.camera(100, noise=0.005, params=params)
    loop = cilia.TipLoop.design(params, 0.5)
    ctl = cilia.Controller(params, loop, "robust", sensing=sensing)
    assert all(s.delay == pytest.approx(0.015) for s in ctl.design.segments)
    run = cilia.simulate_external(
        cilia.plants.ModelPlant(params, x0=[*loop.start_curvature, 0, 0]),
        ctl,
        duration=6.0,
        control_period=1e-3,
        sensing=sensing,
    )
    assert run.metrics.area_ratio == pytest.approx(1.0, abs=0.03)


def test_the_loop_learns_a_tip_offset_the_curvatures_cannot_see(params):
    # A "rig" whose camera sees the model's tip displaced by a fixed 2% of the loop's size
    # (a kinematic mismatch): the external loop feeds the tips to the controller's tip
    # learning, and the measured tip error falls by e every two cycles.
    loop = cilia.TipLoop.design(params, 0.5)
    size = 2 * math.sqrt(loop.area / math.pi)

    class Offset(cilia.plants.ModelPlant):
        def _measure(self):
            m = super()._measure()
            shift = np.array([0.02 * size, 0.01 * size])
            return cilia.plants.Measurement(m.q, m.tip + shift, m.time)

    def cycle_errors(rate):
        ctl = cilia.Controller(params, loop, "robust", tip_learning=rate)
        run = cilia.simulate_external(
            Offset(params, x0=[*loop.start_curvature, 0, 0]),
            ctl,
            duration=16.0,
            control_period=1e-3,
            sensing=cilia.Sensing(rate=100.0),
            record_period=1e-3,
        )
        err = np.linalg.norm(run.tip - run.tip_ref, axis=1) / size
        return [float(np.sqrt(np.mean(err[(run.time >= 2 * c) & (run.time < 2 * c + 2)] ** 2)))
                for c in range(8)]  # fmt: skip

    learned, fixed = cycle_errors(0.5), cycle_errors(0.0)
    assert fixed[-1] == pytest.approx(0.022, abs=0.003)  # without learning it stays
    assert learned[0] > 0.015
    assert learned[-1] < 0.1 * learned[0]
