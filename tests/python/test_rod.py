"""The Cosserat-rod cilium (PyElastica): checked against closed forms where they exist, and
against the camera's own definition of curvature. Runs are short: static cases use a large
inertia scale (inertia does not enter a static state) and the identification run a coarse rod.

Set CILIA_REQUIRE_EXTRAS=1 (CI does) to turn a missing PyElastica into a failure, not a skip.
"""

from __future__ import annotations

import math
import os
import warnings

import numpy as np
import pytest

import cilia

if os.environ.get("CILIA_REQUIRE_EXTRAS") != "1":
    pytest.importorskip("elastica")

from cilia.plants import RodCilium


def settle(rod: RodCilium, pressure, seconds: float):
    m = rod.reset()
    while rod.time < seconds - 1e-12:
        m = rod.step(pressure, 5e-3)
    return m


@pytest.mark.parametrize("pressure", [(60e3, 70e3), (120e3, 0.0), (0.0, 140e3)])
def test_static_bending_is_the_uniform_moment_arc(pressure):
    rod = RodCilium(inertia_scale=100.0)
    m = settle(rod, pressure, 1.5)
    want = np.array(rod.geometry.static_curvature(pressure))
    scale = np.array(rod.geometry.static_curvature((120e3, 140e3)))
    # Curvature m P / (E I) per segment, within 1% of the full range.
    assert np.all(np.abs(m.q - want) < 0.01 * scale), (m.q, want)
    # The real tip sits on the PCC tip of that arc (within 1% of the length).
    tip = cilia.Cilium(cilia.CiliumParams.from_geometry(rod.geometry)).tip(want)
    assert np.linalg.norm(m.tip - tip) < 0.01 * rod.geometry.total_length
    assert rod.strain < 1e-3


def test_buoyant_gravity_sags_like_a_cantilever_under_its_weight():
    # A denser-than-fluid cilium, gravity across it, no pressure: the tip deflection of a
    # cantilever under a uniform load w, integrated over the two segments' stiffness:
    # delta = ∫ w (L - s)^2 / (2 EI(s)) (L - s) ds.
    g = cilia.CiliumGeometry(body_density=2000.0, gravity=(-1.0, 0.0))
    rod = RodCilium(g, inertia_scale=100.0)
    m = settle(rod, (0.0, 0.0), 1.5)
    w = (g.body_density - g.fluid_density) * g.section_area * 1.0
    length = g.total_length
    s = np.linspace(0.0, length, 20001)
    ei = np.where(s <= g.length[0], g.bending_stiffness[0], g.bending_stiffness[1])
    delta = np.trapezoid(w * (length - s) ** 3 / (2.0 * ei), s)
    assert m.tip[0] < 0.0
    assert -m.tip[0] == pytest.approx(delta, rel=0.01)


def _place_on_pcc_shape(rod: RodCilium, q) -> None:
    """Puts the rod's centreline nodes exactly on the PCC curve of curvatures q."""
    model = cilia.Cilium(cilia.CiliumParams.from_geometry(rod.geometry))
    s = np.clip(rod._s_nodes, 0.0, None)  # the holder node sits at the base
    xy = model.point(np.asarray(q, dtype=float), s)
    xy[0] = (0.0, -rod._s_nodes[1] + rod._s_nodes[0])
    rod._rod.position_collection[:2] = xy.T


@pytest.mark.parametrize("q", [(300.0, -150.0), (0.0, 0.0), (600.0, 350.0), (-200.0, 1.0)])
def test_camera_fit_recovers_a_prescribed_pcc_shape(q):
    rod = RodCilium()
    rod.reset()
    _place_on_pcc_shape(rod, q)
    m = rod.measure()
    scale = np.array(rod.geometry.static_curvature((120e3, 140e3)))
    assert np.all(np.abs(m.q - q) < 1e-3 * scale), (m.q, q)


@pytest.fixture(scope="module")
def rod_open_loop():
    """Two cycles of the paper's 8-s trapezoid on a coarse rod (8 + 12 elements, inertia
    x16): one to identify from, one held out."""
    rod = RodCilium(elements=(8, 12), inertia_scale=16.0)
    wave = cilia.Trapezoid(period=8.0)
    run = cilia.simulate_external(rod, wave, duration=16.0, control_period=1e-3, record_period=1e-2)
    return rod, wave, run


def test_model_identified_on_the_rod_explains_a_held_out_cycle(rod_open_loop):
    from cilia import identify

    rod, wave, run = rod_open_loop
    prior = cilia.CiliumParams.from_geometry(rod.geometry)
    train = run.time < 8.0
    data = identify.identification_data(
        run.time[train], run.q[train], wave, derivatives="fold", period=8.0
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        model = identify.identify(data, prior, formulation="ratio").params
    for i in range(2):
        want = prior.stiffness[i] / prior.area[i]
        assert model.stiffness[i] / model.area[i] == pytest.approx(want, rel=0.03)
    # Held out: the identified model, simulated over the second cycle from the same drive.
    c = cilia.Cilium(model)
    step = min(c.stable_step(q)["recommended"] for q in ((0.0, 0.0), (600.0, 350.0)))
    dt = 1e-2 / math.ceil(1e-2 / step)
    sim = cilia.simulate(model, duration=16.0, pressure=wave, record_period=1e-2, dt=dt)
    held = run.time >= 8.0
    for i in range(2):
        y = run.q[held, i]
        err = y - np.interp(run.time[held], sim.time, sim.q[:, i])
        r2 = 1.0 - np.mean(err**2) / np.var(y)
        assert r2 >= 0.99, (i, r2)


def test_open_loop_record_has_the_rod_tip_and_no_estimate(rod_open_loop):
    rod, _, run = rod_open_loop
    assert run.q_estimate is not None
    assert np.all(np.isnan(run.q_estimate))
    assert run.tip_ref is None
    # The tip reported is the rod's, which sits off the PCC tip of its fitted curvatures
    # while the rod moves (higher modes), and on it at rest.
    pcc = cilia.Cilium(cilia.CiliumParams.from_geometry(rod.geometry)).tip(run.q)
    gap = np.linalg.norm(run.tip - pcc, axis=1)
    assert gap.max() > 1e-6
    assert gap.max() < 0.1 * rod.geometry.total_length


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"elements": (3, 20)}, "elements must be two integers >= 4"),
        ({"elements": (12.5, 20)}, "elements must be two integers >= 4"),
        ({"elements": "many"}, "elements must be two integers >= 4"),
        ({"inertia_scale": 0.5}, r"inertia_scale must be in \[1, 1e4\]"),
        ({"inertia_scale": float("nan")}, r"inertia_scale must be in \[1, 1e4\]"),
        ({"dt": 1.0}, r"dt must be in .* \(the rod's stability limit\)"),
        ({"dt": -1e-6}, "dt must be in"),
        ({"geometry": {"radius": 1e-3}}, r"geometry must be a cilia\.CiliumGeometry"),
    ],
)
def test_bad_rod_parameters_are_named(kwargs, message):
    with pytest.raises(ValueError, match=message):
        RodCilium(**kwargs)


def test_bad_step_input_is_named():
    rod = RodCilium(inertia_scale=100.0)
    rod.reset()
    with pytest.raises(ValueError, match="pressure must be two finite numbers"):
        rod.step((np.nan, 0.0), 1e-3)
    with pytest.raises(ValueError, match="pressure must be two finite numbers"):
        rod.step((1.0, 2.0, 3.0), 1e-3)
    with pytest.raises(ValueError, match="dt must be finite and > 0"):
        rod.step((0.0, 0.0), 0.0)
    # Nothing moved.
    assert rod.time == 0.0


@pytest.fixture(scope="module")
def rod_model(rod_open_loop):
    """The coupled-drag model identified from the rod's first open-loop cycle."""
    from cilia import identify

    rod, wave, run = rod_open_loop
    first = run.time < 8.0
    data = identify.identification_data(
        run.time[first], run.q[first], wave, derivatives="fold", period=8.0
    )
    fit = identify.identify_coupled(data, cilia.CiliumParams.from_geometry(rod.geometry))
    assert min(fit.r2) > 0.99
    return fit.params


def _closed_loop_on_rod(model, inertia_scale, cycles=3, frequency=1.0):
    loop = cilia.TipLoop.design(model, frequency)
    ctl = cilia.Controller(model, loop, "robust")
    rod = RodCilium(elements=(8, 12), inertia_scale=inertia_scale)
    run = cilia.simulate_external(
        rod, ctl, duration=cycles / frequency, control_period=1e-3, record_period=2e-3
    )
    size = 2 * math.sqrt(loop.area / math.pi)
    return (
        run.metrics.area_ratio,
        run.metrics.tracking_rms / size,
        max(run.metrics.saturation_fraction),
    )


def test_the_robust_law_tracks_the_rod_and_the_inertia_speed_up_does_not_change_it(rod_model):
    # The identified model's loop at 1 cycle/s on the physical rod and on the rod with its
    # inertia scaled x16 (the documented speed-up): the closed-loop metrics agree to 1% of the
    # area and 0.5% of the loop's size, and the loop is tracked on the rod's own tip.
    area1, rms1, sat1 = _closed_loop_on_rod(rod_model, 1.0)
    area16, rms16, _ = _closed_loop_on_rod(rod_model, 16.0)
    assert abs(area16 - area1) < 0.01, (area1, area16)
    assert abs(rms16 - rms1) < 0.005, (rms1, rms16)
    assert 0.95 <= area1 <= 1.15, area1
    assert rms1 < 0.05, rms1
    assert sat1 < 0.1, sat1


def test_adaptation_recovers_the_loop_on_the_rod_from_a_model_30_percent_too_stiff(rod_model):
    # The case, on the rod itself: the controller's model is the identified one with its
    # stiffness 30% too high. Unadapted, its feed-forward asks segment 2's valve for more than it
    # gives and its gains (loop gain x k/a) are 30% high: the loop falls short. Adaptive, the
    # multipliers learn 1/1.3 and the gains follow them: every beat after the first (which
    # starts from the straight rod) sweeps >= 95% of the area, beat for beat what the adaptive
    # law does from the right stiffness (whose beats settle from ~1.17 as tip learning works).
    loop = cilia.TipLoop.design(rod_model, 1.0)
    size = 2 * math.sqrt(loop.area / math.pi)
    outcome = {}
    cases = (("wrong", 1.3, True), ("right", 1.0, True), ("fixed", 1.3, False))
    for name, stiffness, adapt in cases:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the wrong model thinks the loop is out of reach
            ctl = cilia.Controller(
                rod_model.scaled(stiffness=(stiffness, stiffness)), loop, "robust",
                adapt=adapt, check_reach=False,
            )  # fmt: skip
        rod = RodCilium(elements=(8, 12), inertia_scale=16.0)
        run = cilia.simulate_external(rod, ctl, duration=5.0, control_period=1e-3)
        outcome[name] = (run, run.cycle_metrics(loop.period))
    run, cycles = outcome["wrong"]
    areas = np.array([c.swept_area / loop.area for c in cycles])
    right = np.array([c.swept_area / loop.area for c in outcome["right"][1]])
    assert len(areas) == 5
    assert areas[1:].min() >= 0.95, areas
    np.testing.assert_allclose(areas[1:], right[1:], atol=0.03)
    assert cycles[-1].tracking_rms / size < 0.05
    assert max(cycles[-1].saturation_fraction) < 0.01
    np.testing.assert_allclose(run.stiffness_scale[-1], 1 / 1.3, rtol=0.03)
    last = outcome["fixed"][1][-1]
    assert last.swept_area / loop.area < 0.95 or max(last.saturation_fraction) > 0.1
