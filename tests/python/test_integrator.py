"""The stiff-aware integrator from Python: which one ``integrator='auto'`` picks (and says it
picked), its agreement with RK4 at a small step over the closed-loop study's runs, the refusals,
and the metrics-only batch that Monte Carlo studies use."""

from __future__ import annotations

import math

import numpy as np
import pytest

import cilia

P = cilia.CiliumParams.default()


def _robust(frequency: float) -> cilia.Controller:
    return cilia.Controller(P, cilia.TipLoop.design(P.length, frequency), "robust")


def _loop_size(path: cilia.TipLoop) -> float:
    return 2.0 * math.sqrt(abs(path.area) / math.pi)


def test_auto_takes_ros2_at_the_control_period_for_the_robust_law_and_says_so():
    r = cilia.simulate(P, duration=1.0, controller=_robust(1.0), control_period=1e-3)
    assert r.integrator == "ros2"
    assert r.dt == pytest.approx(1e-3)
    # The record is every step: one sample per millisecond plus the first.
    assert r.time.size == 1001


@pytest.mark.parametrize(
    "kwargs",
    [
        dict(dt=5e-5, control_period=1e-3),  # a step named: the RK4 run it always was
        dict(timing="continuous"),
        dict(control_period=1e-3, valve_time_constant=5e-3),
        dict(control_period=1e-3, record_period=1e-4),  # finer than the control period
        dict(),  # no control period: the controller runs every RK4 step
    ],
)
def test_auto_keeps_rk4_where_ros2_does_not_apply(kwargs):
    r = cilia.simulate(P, duration=0.05, controller=_robust(1.0), **kwargs)
    assert r.integrator == "rk4"
    assert r.dt == pytest.approx(kwargs.get("dt", 5e-5))


def test_auto_keeps_rk4_for_the_papers_law():
    # Its sampled behaviour lives in the ~25-µs velocity relaxation that ROS2 damps.
    path = cilia.TipLoop.design(P.length, 1.0)
    ctl = cilia.Controller(P, path, "paper", check_reach=False)
    r = cilia.simulate(P, duration=0.05, controller=ctl, control_period=1e-3)
    assert r.integrator == "rk4"


@pytest.mark.parametrize("frequency", [0.1, 0.5, 1.0])
def test_ros2_at_the_control_period_agrees_with_rk4_on_the_robust_loop(frequency):
    """The closed-loop study's robust runs (1-kHz control, 4 cycles from rest at the loop's
    start): area ratio within 1e-4, RMS tracking error within 5%, every recorded tip within
    0.5% of the loop's size of RK4's at 5e-5 s (measured: 4e-5, 3%, 0.3%)."""
    runs = {}
    for integrator in ("rk4", "ros2"):
        runs[integrator] = cilia.simulate(
            P,
            duration=4.0 / frequency,
            controller=_robust(frequency),
            control_period=1e-3,
            record_period=2e-3,
            integrator=integrator,
        )
    a, b = runs["rk4"], runs["ros2"]
    assert (a.integrator, b.integrator) == ("rk4", "ros2")
    np.testing.assert_allclose(a.time, b.time, atol=1e-12)
    assert b.metrics.area_ratio == pytest.approx(a.metrics.area_ratio, abs=1e-4)
    assert b.metrics.tracking_rms == pytest.approx(a.metrics.tracking_rms, rel=0.05)
    size = _loop_size(cilia.TipLoop.design(P.length, frequency))
    assert np.abs(a.tip - b.tip).max() < 5e-3 * size


def test_ros2_agrees_with_rk4_on_the_open_loop_trapezoid():
    """The same 1-ms-held trapezoid through both: swept area within 0.2% (measured 0.03–0.07%)."""
    for frequency in (0.5, 1.0):
        areas = [
            cilia.simulate(
                P,
                duration=3.0 / frequency,
                pressure=cilia.Trapezoid(period=1.0 / frequency),
                pressure_step=1e-3,
                record_period=2e-3,
                integrator=integrator,
            ).metrics.swept_area
            for integrator in ("rk4", "ros2")
        ]
        assert areas[1] == pytest.approx(areas[0], rel=2e-3)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        (dict(integrator="euler"), "integrator must be one of"),
        (dict(integrator="ros2", timing="continuous"), "integrator 'ros2' needs"),
        (dict(integrator="ros2", valve_time_constant=0.01), "integrator 'ros2' needs"),
        (dict(integrator="ros2", dt=-1.0), "dt"),
    ],
)
def test_bad_integrator_settings_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        cilia.simulate(P, duration=0.1, controller=_robust(1.0), control_period=1e-3, **kwargs)


def test_metrics_only_batch_gives_the_recorded_batchs_metrics_and_keeps_failures():
    plants = [P.replace(stiffness=[k * s for k in P.stiffness]) for s in (0.9, 1.0, 1.1)]
    controllers = [_robust(1.0) for _ in plants]
    common = dict(duration=2.0, control_period=1e-3, record_period=2e-3)
    full = cilia.simulate_batch(plants, controllers=controllers, **common)
    lean = cilia.simulate_batch(plants, controllers=controllers, records=False, **common)
    assert full["integrator"] == lean["integrator"] == "ros2"
    assert "tip" in full
    assert "tip" not in lean
    assert "time" not in lean
    for a, b in zip(full["metrics"], lean["metrics"], strict=True):
        assert a == b
    # A run that fails is a row with its error, not a lost batch.
    bad = [*plants, P.replace(stiffness=[P.stiffness[0] * 1e-6, P.stiffness[1]])]
    out = cilia.simulate_batch(
        bad,
        controllers=[_robust(1.0) for _ in bad],
        records=False,
        on_error="nan",
        **common,
    )
    assert list(out["ok"]) == [True, True, True, False]
    assert out["errors"][3]
    assert out["metrics"][3] is None
    with pytest.raises(ValueError, match="records must be True or False"):
        cilia.simulate_batch(plants, controllers=controllers, records="no", **common)
