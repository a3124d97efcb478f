"""Simulation from Python: against the NumPy reference, batch = single runs, the external-plant
path, failure reporting with partial records, and progress/cancellation."""

from __future__ import annotations

import numpy as np
import pytest

import cilia
import numpy_reference as ref


@pytest.fixture(scope="module")
def design_start(params):
    return np.array([1.35 / params.length[0], 0.8 / params.length[1]])


def test_open_loop_matches_the_numpy_reference(params, ref_params):
    wave = cilia.Trapezoid(period=0.1)
    # Continuous timing: the input is evaluated at every RK4 stage, as the reference does.
    res = cilia.simulate(
        params, duration=0.04, dt=5e-5, pressure=wave, timing="continuous", record_period=1e-3
    )
    t, x = ref.simulate(ref_params, np.zeros(4), lambda t, q, qd: wave(t), 5e-5, 0.04, 20)
    np.testing.assert_allclose(res.time, t, rtol=0, atol=1e-12)
    scale = np.max(np.abs(x[:, :2]))
    assert np.max(np.abs(res.q - x[:, :2])) < 1e-8 * scale
    assert np.max(np.abs(res.qd - x[:, 2:])) < 1e-7 * np.max(np.abs(x[:, 2:]))


def test_closed_loop_matches_the_numpy_reference(params, ref_params, design_start):
    path = cilia.TipLoop.design(params.length, 0.5)
    ctl = cilia.Controller(params, path, "paper")
    res = cilia.simulate(
        params,
        duration=0.02,
        dt=1e-4,
        controller=ctl,
        timing="continuous",
        x0=[*design_start, 0.0, 0.0],
    )
    r = ref.closed_loop(ref_params, design_start, duration=0.02, dt=1e-4, frequency=0.5)
    assert np.max(np.abs(res.q - r.q)) < 1e-7 * np.max(np.abs(r.q))
    assert np.max(np.abs(res.q_ref - r.qbar)) < 1e-7 * np.max(np.abs(r.qbar))
    assert np.max(np.abs(res.pressure - r.pressure)) < 1e-5 * np.max(np.abs(r.pressure))
    assert np.max(np.abs(res.tip_ref - r.tip_desired)) < 1e-10


def test_matched_plant_closed_loop_reaches_the_design_loop(params, design_start):
    path = cilia.TipLoop.design(params.length, 1.0)
    ctl = cilia.Controller(params, path, "robust")
    res = cilia.simulate(
        params,
        duration=3.0,
        controller=ctl,
        control_period=1e-3,
        record_period=1e-3,
        x0=[*design_start, 0, 0],
    )
    m = res.metrics
    assert m.area_ratio == pytest.approx(1.0, abs=0.02)
    assert m.tracking_max < 0.01 * 2 * np.sqrt(path.area / np.pi)
    assert m.saturation_fraction == [0.0, 0.0]
    t, q, p = res
    assert t.shape == (3001,)
    assert q.shape == (3001, 2)
    assert p.shape == (3001, 2)


def test_open_loop_inputs_callable_and_array(params):
    wave = cilia.Trapezoid(period=0.5)
    a = cilia.simulate(params, duration=0.5, pressure=wave, record_period=1e-3)
    b = cilia.simulate(params, duration=0.5, pressure=wave, pressure_step=5e-5, record_period=1e-3)
    # The same trapezoid given as samples every 1 ms, held, is close to the exact one.
    samples = wave(np.arange(0.0, 0.5 + 1e-3, 1e-3))
    c = cilia.simulate(
        params, duration=0.5, pressure=samples, pressure_step=1e-3, record_period=1e-3
    )
    scale = np.max(np.abs(a.q))
    assert np.max(np.abs(a.q - b.q)) < 1e-3 * scale
    assert np.max(np.abs(a.q - c.q)) < 2e-2 * scale
    assert not a.closed_loop
    assert a.tip_ref is None


def test_batch_equals_single_runs(params, design_start):
    plants = [params.scaled(stiffness=1.0 + 0.1 * k) for k in range(4)]
    path = cilia.TipLoop.design(params.length, 0.5)
    ctls = [cilia.Controller(params, path, "robust") for _ in plants]
    kw = dict(duration=0.5, control_period=1e-3, record_period=5e-3, x0=[*design_start, 0, 0])
    batch = cilia.simulate_batch(plants, controllers=ctls, **kw)
    assert batch["q"].shape == (4, 101, 2)
    assert batch["ok"].all()
    for i, p in enumerate(plants):
        single = cilia.simulate(p, controller=cilia.Controller(params, path, "robust"), **kw)
        np.testing.assert_array_equal(batch["q"][i], single.q)
        np.testing.assert_array_equal(batch["tip_ref"][i], single.tip_ref)
        assert batch["metrics"][i] == single.metrics
    wave = cilia.Trapezoid(period=0.5)
    open_batch = cilia.simulate_batch(plants, pressure=wave, duration=0.5, record_period=5e-3)
    np.testing.assert_array_equal(
        open_batch["q"][2],
        cilia.simulate(plants[2], pressure=wave, duration=0.5, record_period=5e-3).q,
    )


def test_a_finite_trapezoid_drives_only_its_cycles(params):
    endless = cilia.Trapezoid(period=0.1, delay=0.02)
    finite = cilia.Trapezoid(period=0.1, delay=0.02, cycles=2)
    kw = {"duration": 0.4, "dt": 5e-5, "record_period": 1e-3}
    a = cilia.simulate(params, pressure=endless, **kw)
    b = cilia.simulate(params, pressure=finite, **kw)
    t = a.time
    driving = (t >= 0.02) & (t < 0.22)
    np.testing.assert_array_equal(b.pressure[driving], a.pressure[driving])
    assert np.all(b.pressure[~driving] == 0.0)
    # Same input up to the end of the second cycle, so the same motion; afterwards the
    # undriven cilium relaxes toward straight while the endless wave bends it again.
    np.testing.assert_allclose(b.q[t <= 0.22], a.q[t <= 0.22], rtol=0, atol=1e-9)
    after = np.linalg.norm(b.q[t >= 0.22], axis=1)
    assert np.all(np.diff(after) < 0.0)
    k = int(np.argmin(np.abs(t - 0.3)))
    assert np.linalg.norm(a.q[k]) > 3 * np.linalg.norm(b.q[k])
    # The sampling helpers are the core's wave: pressure = baseline + amplitude * shape.
    times = np.linspace(-0.1, 0.5, 601)
    expected = np.outer(finite.shape(times), finite.amplitude)
    np.testing.assert_array_equal(finite.pressures(times), expected)
    np.testing.assert_array_equal(finite.phase(times), endless.phase(times))
    assert finite.shape(times).max() == 1.0
    assert np.all(finite.shape(times)[(times < 0.02) | (times >= 0.22)] == 0.0)


class PythonPlant:
    """An external plant: the same model integrated by RK4 in Python."""

    def __init__(self, params, x0, dt=5e-5):
        self.model = cilia.Cilium(params)
        self.x0 = np.asarray(x0, dtype=float)
        self.dt = dt
        self.calls = 0

    def reset(self):
        self.x = self.x0.copy()
        return self.x[:2], self.x[2:]

    def step(self, pressure, dt):
        self.calls += 1
        f = lambda x: np.concatenate([x[2:], self.model.forward_dynamics(x[:2], x[2:], pressure)])  # noqa: E731
        for _ in range(round(dt / self.dt)):
            k1 = f(self.x)
            k2 = f(self.x + 0.5 * self.dt * k1)
            k3 = f(self.x + 0.5 * self.dt * k2)
            k4 = f(self.x + self.dt * k3)
            self.x = self.x + self.dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        return self.x[:2], self.x[2:]


def test_external_plant_equals_the_built_in_plant(params, design_start):
    path = cilia.TipLoop.design(params.length, 0.5)
    x0 = [*design_start, 0.0, 0.0]
    plant = PythonPlant(params, x0)
    # Measurements trusted fully (position gain 1): the controller sees the true q, and the
    # robust law (no derivative term) does not use the estimated rate.
    ext = cilia.simulate_external(
        plant,
        cilia.Controller(params, path, "robust"),
        duration=0.1,
        control_period=1e-3,
        estimator=cilia.Estimator(params, position_gain=1.0),
    )
    built_in = cilia.simulate(
        params,
        duration=0.1,
        dt=plant.dt,  # RK4 at the Python plant's step
        controller=cilia.Controller(params, path, "robust"),
        control_period=1e-3,
        record_period=1e-3,
        x0=x0,
    )
    assert built_in.integrator == "rk4"
    assert plant.calls == 100
    np.testing.assert_allclose(ext.q, built_in.q, rtol=1e-10)
    np.testing.assert_allclose(ext.command, built_in.command, rtol=1e-9)


def test_external_plant_errors_keep_the_partial_record(params):
    class Broken(PythonPlant):
        def step(self, pressure, dt):
            if self.calls >= 5:
                raise RuntimeError("rig disconnected")
            return super().step(pressure, dt)

    path = cilia.TipLoop.design(params.length, 0.5)
    with pytest.raises(RuntimeError, match="rig disconnected") as e:
        cilia.simulate_external(
            Broken(params, [400, 150, 0, 0]),
            cilia.Controller(params, path),
            duration=1.0,
            control_period=1e-3,
        )
    assert e.value.partial.time.shape == (6,)
    with pytest.raises(ValueError, match="reset"):
        cilia.simulate_external(
            object(), cilia.Controller(params, path), duration=1.0, control_period=1e-3
        )


def test_divergence_is_reported_with_the_partial_record(params, design_start):
    model = params.scaled(damping=1.3).replace(
        pressure_min=(-1e12, -1e12), pressure_max=(1e12, 1e12)
    )
    ctl = cilia.Controller(model, cilia.TipLoop.design(params.length, 0.5), "paper")
    with pytest.raises(cilia.SimulationError, match="growing mode") as e:
        cilia.simulate(
            params,
            duration=1.0,
            dt=1e-5,
            controller=ctl,
            timing="continuous",
            x0=[*design_start, 0, 0],
        )
    assert e.value.kind == "unstable"
    partial = e.value.partial
    assert isinstance(partial, cilia.SimulationResult)
    assert partial.time.size > 10
    assert np.all(np.isfinite(partial.q))


def test_too_large_a_step_says_which_would_work(params):
    with pytest.raises(cilia.SimulationError, match="use dt <=") as e:
        cilia.simulate(params, duration=1.0, dt=2e-4, pressure=cilia.Trapezoid())
    assert e.value.kind == "step_too_large"
    dt = e.value.recommended_dt
    assert 3e-5 < dt < 7e-5
    cilia.simulate(params, duration=0.1, dt=dt, pressure=cilia.Trapezoid())


def test_progress_is_reported_and_an_interrupt_keeps_the_record(params):
    seen = []
    cilia.simulate(params, duration=0.2, pressure=cilia.Trapezoid(), progress=seen.append)
    assert len(seen) >= 50
    assert seen == sorted(seen)
    assert seen[-1] == pytest.approx(1.0)

    def interrupt(fraction):
        if fraction > 0.3:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt) as e:
        cilia.simulate(params, duration=0.2, pressure=cilia.Trapezoid(), progress=interrupt)
    partial = e.value.partial
    assert 0.05 < partial.time[-1] < 0.1


def test_results_save_atomically(tmp_path, params):
    res = cilia.simulate(params, duration=0.1, pressure=cilia.Trapezoid(), record_period=1e-3)
    npz = np.load(res.save_npz(tmp_path / "run.npz"))
    np.testing.assert_array_equal(npz["q"], res.q)
    csv = np.loadtxt(res.save_csv(tmp_path / "run.csv"), delimiter=",", skiprows=1)
    np.testing.assert_allclose(csv[:, 1:3], res.q, rtol=1e-9)
    assert not list(tmp_path.glob(".*.tmp"))


def test_metrics_over_other_windows_use_the_core(params, design_start):
    path = cilia.TipLoop.design(params.length, 0.5)
    res = cilia.simulate(
        params,
        duration=4.0,
        controller=cilia.Controller(params, path, "robust"),
        control_period=1e-3,
        record_period=1e-3,
        x0=[*design_start, 0, 0],
    )
    again = res.metrics_over(path.period)
    assert again.swept_area == pytest.approx(res.metrics.swept_area, rel=1e-12)
    assert again.tracking_rms == pytest.approx(res.metrics.tracking_rms, rel=1e-9)
