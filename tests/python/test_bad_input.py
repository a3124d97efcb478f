"""Bad input gives a ValueError naming the argument; no Rust panic ever reaches Python."""

from __future__ import annotations

import numpy as np
import pytest

import cilia
from cilia import _cilia


@pytest.fixture(scope="module")
def model(params):
    return cilia.Cilium(params)


@pytest.mark.parametrize(
    ("q", "needle"),
    [
        (np.zeros(3), "shape"),
        (np.zeros((4, 3)), "shape"),
        (np.zeros((2, 2, 2)), "shape"),
        ([[1.0, 2.0], [3.0]], "q"),
        (np.array(["a", "b"]), "real numbers"),
        (np.array([True, False]), "real numbers"),
        (np.array([1 + 2j, 0]), "real numbers"),
        (np.array([np.nan, 0.0]), "finite"),
        (np.array([[0.0, np.inf]]), "finite"),
    ],
)
def test_configurations_are_checked(model, q, needle):
    with pytest.raises(ValueError, match=needle):
        model.tip(q)


def test_mismatched_shapes_and_ranges_name_the_argument(model):
    with pytest.raises(ValueError, match="qd"):
        model.coriolis(np.zeros((3, 2)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="pressure"):
        model.forward_dynamics([0, 0], [0, 0], [np.nan, 0])
    with pytest.raises(ValueError, match=r"s must be in \[0, L1 \+ L2\]"):
        model.point([0, 0], 1.0)
    with pytest.raises(ValueError, match="s must be"):
        model.point([0, 0], [[1e-3]])
    assert model.tip(np.zeros((0, 2))).shape == (0, 2)
    # Integer input is numeric and accepted.
    np.testing.assert_array_equal(model.tip(np.array([0, 0])), model.tip([0.0, 0.0]))


def test_simulation_arguments_are_checked(params):
    w = cilia.Trapezoid()
    with pytest.raises(ValueError, match="dt"):
        cilia.simulate(params, duration=1.0, dt=-1.0, pressure=w)
    with pytest.raises(ValueError, match="duration"):
        cilia.simulate(params, duration=float("nan"), pressure=w)
    with pytest.raises(ValueError, match="control_period must be a whole multiple"):
        cilia.simulate(params, duration=1.0, pressure=w, control_period=1.23456e-4)
    with pytest.raises(ValueError, match="exactly one"):
        cilia.simulate(params, duration=1.0)
    with pytest.raises(ValueError, match="timing"):
        cilia.simulate(params, duration=1.0, pressure=w, timing="sometimes")
    with pytest.raises(ValueError, match="x0"):
        cilia.simulate(params, duration=1.0, pressure=w, x0=[np.nan, 0, 0, 0])
    with pytest.raises(ValueError, match="pressure"):
        cilia.simulate(params, duration=1.0, pressure=np.zeros((5, 3)))
    with pytest.raises(ValueError, match=r"pressure\(t\)"):
        cilia.simulate(params, duration=1.0, pressure=lambda t: [1.0, 2.0, 3.0], pressure_step=0.1)
    with pytest.raises(ValueError, match="period"):
        cilia.Trapezoid(period=0.0)
    with pytest.raises(ValueError, match="rise"):
        cilia.Trapezoid(rise=-0.1)
    with pytest.raises(ValueError, match="rise \\+ hold \\+ fall"):
        cilia.Trapezoid(hold=0.95)
    for cycles in (0, -1, 2.5, True, 2**40):
        with pytest.raises(ValueError, match="cycles must be None or an integer >= 1"):
            cilia.Trapezoid(cycles=cycles)
    with pytest.raises(ValueError, match="cycles"):
        _cilia.trapezoid_sample({**w.to_dict(), "cycles": "two"}, np.zeros(1))
    assert cilia.Trapezoid(cycles=3.0).cycles == 3
    with pytest.raises(ValueError, match="finite start <= stop"):
        w.switch_times(1.0, 0.0)
    with pytest.raises(ValueError, match="finite start <= stop"):
        w.switch_times(0.0, float("inf"))


def test_controller_arguments_are_checked(params):
    path = cilia.TipLoop.design(params.length, 0.5)
    with pytest.raises(ValueError, match="law"):
        cilia.Controller(params, path, "magic")
    with pytest.raises(ValueError, match="kappa"):
        cilia.Controller(params, path, kappa=0.0)
    with pytest.raises(ValueError, match="kp"):
        cilia.Controller(params, path, "robust", kp=(-1.0, 1.0))
    with pytest.raises(ValueError, match="ki"):
        cilia.Controller(params, path, "paper", ki=1.0)
    ctl = cilia.Controller(params, path, "robust")
    ctl.step(0.0, [400.0, 150.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="q must be finite"):
        ctl.step(1e-3, [np.nan, 150.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="qd must be two numbers"):
        ctl.step(1e-3, [400.0, 150.0], [0.0])
    with pytest.raises(ValueError, match="backwards"):
        ctl.step(-1.0, [400.0, 150.0], [0.0, 0.0])
    with pytest.raises(ValueError, match="frequency"):
        cilia.TipLoop.design(params.length, -1.0)
    with pytest.raises(ValueError, match="area ratio"):
        path.with_area_ratio(0.0)
    with pytest.raises(ValueError, match="non-zero area"):
        cilia.TipLoop.cartesian([0, 0], [[1e-3, 0]], [[2e-3, 0]], 1.0)
    with pytest.raises(ValueError, match="harmonic"):
        cilia.TipLoop.cartesian([0, 0], [[1e-3, 0]] * 9, [[0, 1e-3]] * 9, 1.0)


WEIRD = [
    None,
    0,
    -1,
    1e308,
    -1e308,
    float("nan"),
    float("inf"),
    "x",
    [],
    {},
    [1.0],
    [1.0, 2.0, 3.0],
    np.zeros(0),
    np.zeros((0, 2)),
    np.full((3, 2), 1e300),
    np.zeros((2, 2), dtype=np.float32),
    np.zeros((1, 2), dtype=np.int64),
    object(),
    2**70,
]


def test_no_rust_panic_reaches_python(params):
    """Throws odd values at every entry point; only ordinary exceptions may come back."""
    d = params.to_dict()
    path = cilia.TipLoop.design(params.length, 0.5)
    model = _cilia.Model(d)
    ctl = _cilia.Controller(d, path)
    estimator = _cilia.Estimator(d)
    estimator.start(0.0, [0.0, 0.0])
    targets = [
        lambda v: model.tip(v),
        lambda v: model.point(np.zeros((1, 2)), v),
        lambda v: model.point_jacobian(np.zeros((1, 2)), v),
        lambda v: model.forward_dynamics(v, v, v),
        lambda v: model.stable_step(v, v, v),
        lambda v: path.sample(v),
        lambda v: path.points(v),
        lambda v: path.with_area_ratio(v),
        lambda v: _cilia.TipLoop.design(v, v),
        lambda v: _cilia.TipLoop.cartesian(v, v, v, v),
        lambda v: ctl.step(v, v, v),
        lambda v: ctl.step(0.5, [1e300, -1e300], [1e300, 1e300]),
        lambda v: ctl.step_values(v, v, v, v, v),
        lambda v: _cilia.Model({**d, "length": v}),
        lambda v: _cilia.Model({**d, "damping": v}),
        lambda v: _cilia.simulate(d, v, 5e-5, trapezoid={"period": v}),
        lambda v: _cilia.simulate(d, 0.01, v, controller=ctl),
        lambda v: _cilia.simulate(d, 0.01, 5e-5, schedule=(0.0, v, np.zeros((3, 2)), "hold")),
        lambda v: _cilia.simulate(
            {**d, "stiffness": [1e-30, 1e30]}, 0.01, 5e-5, controller=ctl, x0=v
        ),
        lambda v: _cilia.simulate_batch([d, d], 0.01, 5e-5, controllers=v),
        lambda v: model.advance(v, v, v, v),
        lambda v: model.advance([0.0, 0.0, 0.0, 0.0], [0.0, 0.0], 0.01, v),
        lambda v: _cilia.Estimator(d, position_gain=v, bias_gain=v, max_step=v),
        lambda v: estimator.update(v, v, v),
        lambda v: estimator.command(v),
        lambda v: _cilia.metrics(np.array([0.0, 1.0]), v, v, v, v),
        lambda v: _cilia.fit_diagonal_damping(v, v, v),
        lambda v: _cilia.slender_body_coefficient(v, v, v),
        lambda v: _cilia.trapezoid_sample(v, np.zeros(2)),
    ]
    for target in targets:
        for v in WEIRD:
            try:
                target(v)
            except (ValueError, TypeError, OverflowError, cilia.SimulationError):
                pass
            except BaseException as e:  # a PanicException derives from BaseException
                pytest.fail(f"{type(e).__name__} escaped for input {v!r}: {e}")
