"""Online adaptation from Python (issue 10, item 5): ``cilia.Controller(..., adapt=...)`` on the
built-in model, robust law, 1 kHz sampled, default cilium, with the plant's stiffness 30% off
the controller's model on both segments: cycles to 95% of the desired swept area with and
without adaptation, the learnt multipliers, where they are visible, and the settings' checks."""

from __future__ import annotations

import numpy as np
import pytest

import cilia

CYCLES = 6  # at 0.5 cycle/s: 12 s


@pytest.fixture(scope="module")
def path(params):
    return cilia.TipLoop.design(params.length, 0.5)


@pytest.fixture(scope="module")
def x0(params):
    return [1.35 / params.length[0], 0.8 / params.length[1], 0.0, 0.0]


def run(params, path, x0, factor, adapt, **gains):
    plant = params.scaled(stiffness=factor)
    ctl = cilia.Controller(params, path, "robust", adapt=adapt, **gains)
    return cilia.simulate(
        plant,
        duration=CYCLES * path.period,
        controller=ctl,
        control_period=1e-3,
        record_period=1e-3,
        x0=x0,
    )


def cycles_to_area(result, within=0.05):
    """1-based index of the cycle from which every cycle's swept area is within ``within`` of
    the desired one (None if the last is not)."""
    ratios = [m.area_ratio for m in result.cycle_metrics()]
    assert len(ratios) == CYCLES
    needed = None
    for i in range(len(ratios) - 1, -1, -1):
        if abs(ratios[i] - 1.0) > within:
            break
        needed = i + 1
    return needed


def size(path):
    return 2.0 * np.sqrt(abs(path.area) / np.pi)


@pytest.mark.parametrize("factor", [1.3, 0.7])
def test_the_robust_law_with_adaptation_recovers_a_plant_30_percent_off(params, path, x0, factor):
    fixed = run(params, path, x0, factor, False)
    adaptive = run(params, path, x0, factor, True)
    # Measured (x1.3 / x0.7) with the gains designed for the 1-kHz loop: without adaptation
    # 0.960 / 1.054 of the area in the first cycle and 0.980 / 1.019 from the second on, RMS tip
    # error 4.3% / 4.5% of the loop's size; with it 0.994 / 1.003 in the first cycle, within
    # 0.05% of the area from the second and an RMS error of 0.03% / 0.02% from the third.
    assert cycles_to_area(adaptive) == 1
    assert cycles_to_area(fixed) == (1 if factor > 1 else 2)
    a = adaptive.cycle_metrics()
    f = fixed.cycle_metrics()
    for c in range(1, CYCLES):
        assert abs(a[c].area_ratio - 1) < 0.1 * abs(f[c].area_ratio - 1)
        assert a[c].tracking_rms < 0.1 * f[c].tracking_rms
        assert f[c].tracking_rms > 0.04 * size(path)
        assert a[c].tracking_rms < 0.001 * size(path)
        assert a[c].saturation_fraction == [0.0, 0.0]
    # The learnt multipliers: stiffness as the plant's, damping unchanged.
    np.testing.assert_allclose(adaptive.stiffness_scale[-1], [factor, factor], rtol=1e-3)
    np.testing.assert_allclose(adaptive.damping_scale[-1], [1.0, 1.0], atol=0.02)
    assert fixed.stiffness_scale is None
    assert fixed.damping_scale is None


@pytest.mark.parametrize(("factor", "fixed_area"), [(1.3, 0.486), (0.7, 2.473)])
def test_adaptation_alone_recovers_the_area_without_feedback(params, path, x0, factor, fixed_area):
    # Feed-forward only: the model's inverse dynamics along the reference, no feedback.
    gains = {"loop_gain": 0.0, "integral_rate": 0.0}
    fixed = run(params, path, x0, factor, False, **gains)
    adaptive = run(params, path, x0, factor, True, **gains)
    assert cycles_to_area(fixed) is None
    assert fixed.cycle_metrics()[-1].area_ratio == pytest.approx(fixed_area, abs=0.005)
    # Measured: 0.979 / 1.018 in the first cycle, within 0.25% from the second.
    assert cycles_to_area(adaptive) == 1
    for m in adaptive.cycle_metrics()[1:]:
        assert m.area_ratio == pytest.approx(1.0, abs=0.005)


def test_the_multipliers_are_visible_in_the_controller_and_the_record(params, path, x0):
    plant = cilia.plants.ModelPlant(params.scaled(stiffness=1.3), x0=x0)
    ctl = cilia.Controller(params, path, "robust", adapt={"forgetting_time": 2.0})
    before = ctl.adaptation
    assert before["stiffness"] == [1.0, 1.0]
    assert before["updates"] == [0, 0]
    assert before["settings"]["forgetting_time"] == 2.0
    res = cilia.simulate_external(plant, ctl, duration=4.0, control_period=1e-3)
    after = ctl.adaptation
    np.testing.assert_allclose(after["stiffness"], [1.3, 1.3], rtol=2e-3)
    # One update per recorded sample; all but the first (no command yet) learn.
    updates = res.time.size
    assert updates == 4001
    assert after["frozen"] == [1, 1]
    assert after["updates"] == [updates - 1, updates - 1]
    assert after["not_excited"] == [0, 0]
    assert after["rejected"] == [0, 0]
    for cov in after["covariance"]:
        assert np.all(np.linalg.eigvalsh(cov) > 0)
    assert ctl.last["stiffness_scale"] == after["stiffness"]
    assert ctl.last["damping_scale"] == after["damping"]
    np.testing.assert_array_equal(res.stiffness_scale[-1], after["stiffness"])
    assert res.stiffness_scale.shape == res.q.shape
    assert "adapt=True" in repr(ctl)
    # A restart forgets what was learnt.
    ctl.reset(0.0, x0[:2])
    assert ctl.adaptation["stiffness"] == [1.0, 1.0]


def test_a_saturated_valve_freezes_its_segment(params, path, x0):
    ctl = cilia.Controller(params, path, "robust", adapt=True)
    ctl.reset(0.0, x0[:2])
    # Measured straight while the reference bends: the feedback drives both valves to P_max.
    for k in range(200):
        ctl.step(k * 1e-3, [0.0, 0.0], [0.0, 0.0])
    assert ctl.last["saturated"] == [True, True]
    a = ctl.adaptation
    assert a["updates"] == [0, 0]
    assert a["frozen"] == [200, 200]
    assert a["stiffness"] == [1.0, 1.0]
    assert a["damping"] == [1.0, 1.0]


def test_batch_and_streamed_records_carry_the_multipliers(params, path, x0, tmp_path):
    ctls = [cilia.Controller(params, path, "robust", adapt=a) for a in (True, True)]
    plants = [params.scaled(stiffness=f) for f in (1.3, 0.7)]
    out = cilia.simulate_batch(
        plants, duration=2.0, controllers=ctls, control_period=1e-3, record_period=1e-2, x0=x0
    )
    assert out["stiffness_scale"].shape == (2, 201, 2)
    np.testing.assert_allclose(out["stiffness_scale"][:, -1, 0], [1.3, 0.7], rtol=5e-3)
    res = cilia.simulate(
        plants[0],
        duration=2.0,
        controller=ctls[0],
        control_period=1e-3,
        record_period=1e-2,
        x0=x0,
        stream_to=tmp_path / "run.npy",
    )
    np.testing.assert_array_equal(res.stiffness_scale, out["stiffness_scale"][0])


@pytest.mark.parametrize(
    ("adapt", "message"),
    [
        ({"forgeting_time": 1.0}, "unknown adapt setting 'forgeting_time'"),
        ({"forgetting_time": 0.0}, "forgetting_time"),
        ({"bounds": (1.5, 3.0)}, r"bounds\[0\]"),
        ({"bounds": 2.0}, "adapt\\['bounds'\\] must be two numbers"),
        ({"max_covariance": 0.1}, "max_covariance"),
        ({"filter_time": -1.0}, "filter_time"),
        ({"min_excitation": "x"}, "adapt\\['min_excitation'\\] must be a number"),
        ("yes", "adapt must be True, False or a dict"),
    ],
)
def test_bad_adaptation_settings_are_refused(params, path, adapt, message):
    with pytest.raises(ValueError, match=message):
        cilia.Controller(params, path, "robust", adapt=adapt)


def test_track_adapts_on_request(params, tmp_path):
    import json

    from typer.testing import CliRunner

    from cilia.cli import app

    params.save(tmp_path / "model.toml")
    params.scaled(stiffness=1.3).save(tmp_path / "plant.toml")
    out = tmp_path / "track"
    r = CliRunner().invoke(
        app,
        [
            "track",
            "--config",
            str(tmp_path / "plant.toml"),
            "--model",
            str(tmp_path / "model.toml"),
            "--adapt",
            "--cycles",
            "2",
            "--format",
            "npz",
            "-o",
            str(out),
        ],
    )
    assert r.exit_code == 0, r.output
    run = np.load(out / "run.npz")
    np.testing.assert_allclose(run["stiffness_scale"][-1], [1.3, 1.3], rtol=1e-3)
    assert json.loads((out / "metrics.json").read_text())["adapt"] is True


def test_without_adaptation_nothing_is_reported(params, path):
    ctl = cilia.Controller(params, path, "robust")
    assert ctl.adaptation is None
    ctl.step(0.0, [450.0, 160.0], [0.0, 0.0])
    assert "stiffness_scale" not in ctl.last
