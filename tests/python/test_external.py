"""The realistic loop (cilia.simulate_external) on the built-in model behind the plant
protocol: it must equal the built-in simulator where they overlap, deliver measurements exactly
as late as the sensing says, estimate what it is not told, and fail loudly on bad plants with
the record kept."""

from __future__ import annotations

import numpy as np
import pytest

import cilia
from cilia.plants import Measurement, ModelPlant


@pytest.fixture(scope="module")
def start(params):
    return [1.35 / params.length[0], 0.8 / params.length[1], 0.0, 0.0]


def test_model_plant_loop_equals_the_built_in_simulator(params, start):
    # Tip learning off: the external loop feeds it tips, the built-in simulator does not.
    path = cilia.TipLoop.design(params.length, 0.5)
    ext = cilia.simulate_external(
        ModelPlant(params, dt=5e-5, x0=start),
        cilia.Controller(params, path, "robust", tip_learning=0.0),
        duration=0.5,
        control_period=1e-3,
        estimator=cilia.Estimator(params, position_gain=1.0),
    )
    built_in = cilia.simulate(
        params,
        duration=0.5,
        dt=5e-5,  # the model plant's own RK4 step
        controller=cilia.Controller(params, path, "robust", tip_learning=0.0),
        control_period=1e-3,
        record_period=1e-3,
        x0=start,
    )
    assert built_in.integrator == "rk4"
    np.testing.assert_allclose(ext.q, built_in.q, rtol=1e-9)
    np.testing.assert_allclose(ext.command, built_in.command, rtol=1e-9)
    np.testing.assert_allclose(ext.tip, built_in.tip, rtol=1e-9)
    # The estimated rate is the model's inertia-free rate under the command held until now;
    # the true rate moves with every new command (by ~1% of its peak here), so they agree to 2%.
    late = ext.time > 0.1
    err = np.abs(ext.qd[late] - built_in.qd[late]).max(axis=0)
    assert np.all(err < 0.02 * np.abs(built_in.qd[late]).max(axis=0)), err


def test_measurements_arrive_exactly_one_latency_after_exposure(params):
    # A 100-fps camera, 30 ms late, on an open-loop step: what the loop receives at t is the
    # plant's curvature at t - 30 ms, every 10 ms, and nothing in between.
    wave = cilia.Trapezoid(period=0.4, rise=0.0, hold=0.5, fall=0.0)
    run = cilia.simulate_external(
        ModelPlant(params, dt=5e-5),
        wave,
        duration=0.4,
        control_period=1e-3,
        sensing=cilia.Sensing(rate=100.0, latency=0.03),
    )
    got = np.flatnonzero(np.isfinite(run.q_measured[:, 0]))
    # The rest pose at t = 0, then frames exposed at 0.01, 0.02, ... arriving 30 ms later.
    expected = np.r_[0, np.arange(40, 401, 10)]
    np.testing.assert_array_equal(got, expected)
    for i in got[1:]:
        np.testing.assert_allclose(run.q_measured[i], run.q[i - 30], rtol=0, atol=1e-12)
    # The step response shows only 30 ms after the valves open.
    assert np.all(run.q_measured[got[got <= 30]] == 0.0)
    assert np.all(run.q_measured[got[got > 40]][:, 0] > 0.0)


def test_the_estimate_beats_the_late_measurement(params, start):
    # 100 fps, one frame late, 0.5% noise: the estimate of the present is closer to the truth
    # than the latest delivered frame, and the loop still tracks.
    sensing = cilia.Sensing.camera(100, noise=0.005, params=params)
    path = cilia.TipLoop.design(params.length, 0.5)
    run = cilia.simulate_external(
        ModelPlant(params, x0=start),
        cilia.Controller(params, path, "robust"),
        duration=4.0,
        control_period=1e-3,
        sensing=sensing,
    )
    late = run.time > 2.0
    held = run.q_measured.copy()
    for i in range(1, held.shape[0]):  # the frame the loop last received, held
        if not np.isfinite(held[i, 0]):
            held[i] = held[i - 1]
    est = np.sqrt(np.mean((run.q_estimate[late] - run.q[late]) ** 2, axis=0))
    frame = np.sqrt(np.mean((held[late] - run.q[late]) ** 2, axis=0))
    assert np.all(est < 0.5 * frame), (est, frame)
    assert abs(run.metrics.area_ratio - 1.0) < 0.02
    assert max(run.metrics.saturation_fraction) == 0.0


def test_a_rig_repeating_its_last_frame_is_fused_once(params):
    class SlowCamera(ModelPlant):
        """A rig whose camera gives a new frame only every 5th step (with its time stamp)."""

        def __init__(self, p):
            super().__init__(p)
            self.n = 0
            self.frame = None

        def reset(self):
            self.n = 0
            self.frame = super().reset()
            return self.frame

        def step(self, pressure, dt):
            m = super().step(pressure, dt)
            self.n += 1
            if self.n % 5 == 0:
                self.frame = m
            return Measurement(self.frame.q, self.frame.tip, self.frame.time)

    run = cilia.simulate_external(
        SlowCamera(params), cilia.Trapezoid(period=0.1), duration=0.05, control_period=1e-3
    )
    got = np.flatnonzero(np.isfinite(run.q_measured[:, 0]))
    np.testing.assert_array_equal(got, np.arange(0, 51, 5))


def test_older_plant_protocol_still_works(params):
    class Pair:
        def __init__(self):
            self.inner = ModelPlant(params)

        def reset(self):
            m = self.inner.reset()
            return m.q, np.zeros(2)

        def step(self, p, dt):
            m = self.inner.step(p, dt)
            return m.q, np.full(2, 1e9)  # a plant's own rate is never used

    path = cilia.TipLoop.design(params.length, 0.5)
    a = cilia.simulate_external(
        Pair(), cilia.Controller(params, path, "paper"), duration=0.05, control_period=1e-3
    )
    b = cilia.simulate_external(
        ModelPlant(params), cilia.Controller(params, path, "paper"), duration=0.05,
        control_period=1e-3,
    )  # fmt: skip
    np.testing.assert_allclose(a.command, b.command, rtol=1e-12)


class _Faulty(ModelPlant):
    def __init__(self, p, fault, after=5):
        super().__init__(p)
        self.fault, self.after, self.calls = fault, after, 0

    def step(self, pressure, dt):
        self.calls += 1
        m = super().step(pressure, dt)
        if self.calls <= self.after:
            return m
        if self.fault == "raise":
            raise ConnectionError("rig disconnected")
        if self.fault == "nan":
            return Measurement(np.array([np.nan, 1.0]), m.tip, m.time)
        if self.fault == "shape":
            return np.zeros(3)
        return {"curvature": m.q}


@pytest.mark.parametrize(
    ("fault", "kind", "message"),
    [
        ("raise", "plant", "rig disconnected"),
        ("nan", "measurement", "not finite"),
        ("shape", "measurement", r"shape \(2,\)"),
        ("mapping", "measurement", "without 'q'"),
    ],
)
def test_bad_plants_stop_with_a_clear_error_and_the_record(params, fault, kind, message):
    path = cilia.TipLoop.design(params.length, 0.5)
    with pytest.raises(cilia.SimulationError, match=message) as e:
        cilia.simulate_external(
            _Faulty(params, fault),
            cilia.Controller(params, path, "robust"),
            duration=1.0,
            control_period=1e-3,
        )
    assert e.value.kind == kind
    assert e.value.partial.time.shape == (6,)
    assert np.all(np.isfinite(e.value.partial.q))
    if fault == "raise":
        assert isinstance(e.value.__cause__, ConnectionError)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"sensing": cilia.Sensing(rate=300.0)}, "sensing rate 300"),
        ({"control_period": 0.0}, "control_period must be finite and > 0"),
        ({"duration": "x"}, "duration must be a number"),
        ({"duration": 1e300}, "at most 1e9"),
        ({"record_period": 1.5e-3}, "record_period must be a whole multiple"),
        ({"valve_time_constant": -1.0}, "valve_time_constant must be finite and >= 0"),
        ({"estimator": "yes"}, "estimator must be"),
    ],
)
def test_bad_loop_arguments_are_named(params, kwargs, message):
    path = cilia.TipLoop.design(params.length, 0.5)
    args = {"duration": 0.1, "control_period": 1e-3, **kwargs}
    with pytest.raises(ValueError, match=message):
        cilia.simulate_external(ModelPlant(params), cilia.Controller(params, path), **args)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"latency": -0.01}, "sensing latency must be finite and >= 0"),
        ({"rate": 0.0}, "sensing rate must be finite and > 0"),
        ({"noise": (0.1, 0.2, 0.3)}, "sensing noise must be a number or two"),
        ({"noise": float("nan")}, "sensing noise must be finite"),
    ],
)
def test_bad_sensing_is_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        cilia.Sensing(**kwargs)


def test_bad_estimator_settings_are_named(params):
    with pytest.raises(ValueError, match=r"position_gain must be in \(0, 1\]"):
        cilia.Estimator(params, position_gain=0.0)
    with pytest.raises(ValueError, match="bias_gain must be finite and >= 0"):
        cilia.Estimator(params, bias_gain=-1.0)
    with pytest.raises(ValueError, match="model must be"):
        cilia.Estimator("default")


def test_valve_lag_in_the_loop_matches_the_built_in_simulator(params, start):
    # The loop hands the plant the exact mean of a first-order valve over each held period; the
    # built-in simulator integrates the valve with the plant. They agree to the valve's
    # sub-period shape (a few percent of the lag's effect at most).
    path = cilia.TipLoop.design(params.length, 0.5)
    tau = 0.02
    ext = cilia.simulate_external(
        ModelPlant(params, x0=start),
        cilia.Controller(params, path, "robust", tip_learning=0.0),
        duration=1.0,
        control_period=1e-3,
        valve_time_constant=tau,
        estimator=cilia.Estimator(params, position_gain=1.0, valve_time_constant=tau),
    )
    built_in = cilia.simulate(
        params,
        duration=1.0,
        controller=cilia.Controller(params, path, "robust", tip_learning=0.0),
        control_period=1e-3,
        record_period=1e-3,
        valve_time_constant=tau,
        x0=start,
    )
    lag_effect = np.abs(built_in.pressure - built_in.command).max()
    assert lag_effect > 1e3  # the lag matters here
    assert np.abs(ext.pressure - built_in.pressure).max() < 0.05 * lag_effect
    assert np.abs(ext.q - built_in.q).max() < 1e-3 * np.abs(built_in.q).max()
