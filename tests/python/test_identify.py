"""Tests of the identification (cilia.identify, paper Sec. II-C, DESIGN.md §7) against ground
truth: data simulated by the Rust core from known parameters, sampled at 25 frames/s over six
8-s cycles of the paper's trapezoid (120/140 kPa, 10/40/10 % rise/hold/fall).

What the default cilium allows at 25 fps, and the tolerances (measured values in brackets):

* Noise-free, the equation-error fit (ratio formulation, derivatives from the fold) is limited
  by the derivative error at the valve switches, where q'' jumps and the truncated Fourier series
  smears it over several frames (the time constants, 80 and 40 ms, are one to two frames):
  k_i/a_i within 0.05 % [0.008 %], d0_i/a_i within 2 % [0.5, 1.0 %], d_i(q)/a_i within 5 % over
  the measured range [1.9, 3.9 %], while the collinear d2_i, d4_i are off by tens of percent.
  The output-error refinement needs no derivatives and recovers every ratio within 0.5 %
  [<= 0.02 %].
* With 1 % curvature noise: k_i/a_i within 1 % (issue: 5 %) [<= 0.1 %]. The damping terms are a
  few percent of the pressure balance, so d_i(q)/a_i is known to ~2 % RMS over the measured range
  [1.5-4.5 % over 20 seeds] but only to ~5-12 % at the range's ends, where the cilium barely
  moves (q' -> 0 at the plateaus): the test asserts the RMS <= 5 % and the maximum <= 15 %
  (the issue's "within 5 % over the range" holds for about 60 % of noise draws; the
  maximum-likelihood output-error fit does no better, so it is the information in the data,
  not the method). The validation simulation is within 1 % RMS of the truth (issue: 5 %)
  [<= 0.1 %].
* Through video (render 400x300 MPEG-4, extract with the calibration from the first frame,
  fold, identify): k_i/a_i and d_i(q)/a_i within 10 % [0.3 %, 3.6 %].
"""

from __future__ import annotations

import csv
import functools
import warnings

import numpy as np
import pytest
from typer.testing import CliRunner

import cilia
from cilia import cli_identify, cli_video, figures_identify, render, video
from cilia import identify as idf

FPS = 25.0
PERIOD = 8.0
CYCLES = 6
WAVE = cilia.Trapezoid(period=PERIOD)
DEFAULT = cilia.CiliumParams.default()
HEAVY = DEFAULT.scaled(mass=1e4, added_mass=1e4, inertia=1e4)
FULL_DRAG = DEFAULT.replace(damping_model="full_drag")


@functools.cache
def record(plant: cilia.CiliumParams) -> tuple[np.ndarray, np.ndarray]:
    """Times and true curvatures at 25 fps over six cycles, starting straight at rest."""
    result = cilia.simulate(
        plant, duration=CYCLES * PERIOD, dt=5e-5, pressure=WAVE, record_period=1.0 / FPS
    )
    frames = round(CYCLES * PERIOD * FPS)
    return result.time[:frames].copy(), result.q[:frames].copy()


def noisy(q: np.ndarray, fraction: float, seed: int) -> np.ndarray:
    """Gaussian curvature noise of ``fraction`` of each segment's range."""
    rng = np.random.default_rng(seed)
    return q + fraction * np.ptp(q, axis=0) * rng.standard_normal(q.shape)


def true_ratios(plant: cilia.CiliumParams) -> dict[str, float]:
    out = {}
    for i in range(2):
        a = plant.area[i]
        out[f"k{i + 1}/a{i + 1}"] = plant.stiffness[i] / a
        for j, term in enumerate(("d0", "d2", "d4")):
            out[f"{term}_{i + 1}/a{i + 1}"] = plant.damping[i][j] / a
    return out


def damping_errors(
    report: idf.IdentificationReport, plant: cilia.CiliumParams
) -> tuple[np.ndarray, np.ndarray]:
    """Max and RMS relative error of d_i(q)/a_i over the measured range, per segment."""
    worst, rms = np.zeros(2), np.zeros(2)
    for i in range(2):
        low, high = report.damping_range[i]
        q = np.linspace(low, high, 401)
        value, _ = report.damping(i, q)
        d0, d2, d4 = plant.damping[i]
        truth = (d0 + d2 * q**2 + d4 * q**4) / plant.area[i]
        error = value / truth - 1.0
        worst[i], rms[i] = np.max(np.abs(error)), np.sqrt(np.mean(error**2))
    return worst, rms


def relative_errors(report: idf.IdentificationReport, plant: cilia.CiliumParams) -> dict:
    truth = true_ratios(plant)
    return {name: report.ratios[name] / truth[name] - 1.0 for name in idf.RATIO_NAMES}


@pytest.fixture(scope="module")
def clean_data() -> idf.IdentificationData:
    t, q = record(DEFAULT)
    return idf.identification_data(t, q, WAVE)


@pytest.fixture(scope="module")
def clean_report(clean_data) -> idf.IdentificationReport:
    return idf.identify(clean_data, DEFAULT)


# --- acceptance: the default cilium ---------------------------------------------------------


def test_noise_free_linear_fit(clean_data, clean_report):
    report = clean_report
    assert clean_data.rows == CYCLES * PERIOD * FPS
    assert clean_data.method.startswith("fold")
    errors = relative_errors(report, DEFAULT)
    for i in (1, 2):
        assert abs(errors[f"k{i}/a{i}"]) < 5e-4
        assert abs(errors[f"d0_{i}/a{i}"]) < 0.02
    worst, _ = damping_errors(report, DEFAULT)
    assert np.all(worst < 0.05)
    # Well conditioned, and the fit explains the pressure (the residual is the derivative error
    # at the valve switches, a few hundred Pa out of 120-140 kPa).
    assert report.fit.condition_number < 20
    assert np.all(report.fit.r2 > 0.9999)
    assert np.all(report.fit.residual_rms < 1e3)
    # d2, d4 are collinear with d0: reported, with their correlation and large relative errors.
    for i in range(2):
        corr = report.damping_correlation[i]
        assert np.max(np.abs(corr[np.triu_indices(3, 1)])) > 0.9
        name = f"d4_{i + 1}/a{i + 1}"
        assert report.ratio_standard_errors[name] > 0.1 * abs(report.ratios[name])
    assert sum("collinear" in n for n in report.notes) == 2
    # Only ratios are identified: a_i comes from the prior and says so.
    assert report.scale_source == ("prior", "prior")
    assert report.estimates["a1"] == DEFAULT.area[0]
    assert np.isnan(report.standard_errors["a1"])
    assert all(report.damping_positive)
    assert report.problems == ()
    # The validation simulation reproduces the measurement.
    assert np.all(report.validation.relative_rms < 1e-3)
    assert np.all(report.validation.r2 > 0.99999)
    # Inertia is negligible in the pressure balance (DESIGN.md §4).
    assert np.all(report.inertia_share < 1e-3)


def test_noise_free_refinement_recovers_every_ratio(clean_data):
    report = idf.identify(clean_data, DEFAULT, refine=True)
    errors = relative_errors(report, DEFAULT)
    assert max(abs(e) for e in errors.values()) < 0.005, errors
    assert max(abs(e) for e in errors.values()) < 1e-3  # measured 2e-4 (d4_1)
    refinement = report.refinement
    assert refinement is not None
    assert refinement.converged
    assert np.all(refinement.final_rms < refinement.initial_rms)
    # The refined absolute values use the prior's a_i.
    assert report.params.stiffness[0] == pytest.approx(DEFAULT.stiffness[0], rel=1e-5)
    assert report.params.damping[1][0] == pytest.approx(DEFAULT.damping[1][0], rel=1e-4)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_realistic_curvature_noise(seed):
    t, q = record(DEFAULT)
    measured = noisy(q, 0.01, seed)
    data = idf.identification_data(t, measured, WAVE)
    report = idf.identify(data, DEFAULT)
    errors = relative_errors(report, DEFAULT)
    for i in (1, 2):
        assert abs(errors[f"k{i}/a{i}"]) < 0.01  # issue: 5 %
    worst, rms = damping_errors(report, DEFAULT)
    assert np.all(rms < 0.05)
    assert np.all(worst < 0.15)
    # The standard errors are calibrated: the error of d(q) at mid-range is within 3 SE.
    for i in range(2):
        low, high = report.damping_range[i]
        middle = np.array([0.5 * (low + high)])
        value, se = report.damping(i, middle)
        d0, d2, d4 = DEFAULT.damping[i]
        truth = (d0 + d2 * middle**2 + d4 * middle**4) / DEFAULT.area[i]
        assert abs(value[0] - truth[0]) < 3 * se[0]
        assert se[0] < 0.05 * truth[0]
    # Validation against the measurement (noise ~1 % of the range) and against the truth.
    validation = report.validation
    assert np.all(validation.relative_rms < 0.015)
    truth_rms = np.sqrt(np.mean((validation.simulated - q) ** 2, axis=0)) / np.ptp(q, axis=0)
    assert np.all(truth_rms < 0.05)  # issue
    assert np.all(truth_rms < 0.01)  # measured <= 0.1 %
    # No coupling is claimed on a diagonal plant.
    assert report.coupling.detected == (False, False)
    assert np.all(report.coupling.explained < idf.COUPLING_THRESHOLD)


def test_damping_is_kept_positive_beyond_the_measured_range():
    """With this noise draw the free d4_1 makes d_1(q) negative between the measured range
    (q <= 640 1/m) and the simulator's check range (1.5 a P_max / k = 960 1/m): the segment is
    refitted with d_1(q) > 0 there, and the parameters are a valid cilium."""
    t, q = record(DEFAULT)
    report = idf.identify(idf.identification_data(t, noisy(q, 0.01, 3), WAVE), DEFAULT)
    note = next(n for n in report.notes if "refitted" in n)
    assert note.startswith("segment 1:")
    assert report.params is not None
    operating = 1.5 * DEFAULT.pressure_max[0] / report.ratios["k1/a1"]
    value, _ = report.damping(0, np.linspace(0.0, operating, 500))
    assert np.all(value > 0.0)
    _, rms = damping_errors(report, DEFAULT)
    assert np.all(rms < 0.05)
    assert abs(relative_errors(report, DEFAULT)["k1/a1"]) < 0.01


def test_end_to_end_through_video(tmp_path):
    """render -> extract -> fold -> identify. 400x300 (a 22-px-wide cilium) is the smallest
    frame at which the calibration from the first frame stays accurate: at 320x240 (18 px) the
    estimated base is ~0.8 px off and the curvatures 2-5 % of their range wrong."""
    _, q = record(DEFAULT)
    scene = render.Scene(size=(400, 300), scale=22.5e3)
    rendered = render.render_video(tmp_path / "cilium.mp4", q, fps=FPS, scene=scene, seed=1)
    extracted = video.extract(rendered.path, tmp_path / "curvatures.csv")
    assert extracted.summary.measured == q.shape[0]
    measured = video.read_curvatures(tmp_path / "curvatures.csv")
    data = idf.identification_data(measured.time, measured.q, WAVE)
    report = idf.identify(data, DEFAULT)
    errors = relative_errors(report, DEFAULT)
    for i in (1, 2):
        assert abs(errors[f"k{i}/a{i}"]) < 0.10
        assert abs(errors[f"k{i}/a{i}"]) < 0.02  # measured 0.3 %
    worst, _ = damping_errors(report, DEFAULT)
    assert np.all(worst < 0.10)
    assert np.all(report.validation.relative_rms < 0.01)


# --- a plant the diagonal model cannot represent ----------------------------------------------


@pytest.mark.parametrize("fraction", [0.0, 0.01])
def test_full_drag_plant_is_reported_with_what_the_model_cannot_explain(fraction):
    t, q = record(FULL_DRAG)
    data = idf.identification_data(t, noisy(q, fraction, 5), WAVE)
    report = idf.identify(data, FULL_DRAG)
    coupling = report.coupling
    # The tip segment's rows show the coupled drag D21 q1' (DESIGN.md §5): most of the residual.
    assert coupling.detected[1]
    assert coupling.explained[1] > 0.8
    assert coupling.coupled_residual_rms[1] < 0.5 * coupling.residual_rms[1]
    note = next(n for n in report.notes if n.startswith("segment 2: coupled drag"))
    assert "cannot represent" in note
    assert f"{100 * coupling.explained[1]:.0f}%" in note
    assert f"{coupling.residual_rms[1]:.3g}" in note
    # The residual is several times that of a diagonal plant with the same noise.
    diagonal = idf.identify(
        idf.identification_data(t, noisy(record(DEFAULT)[1], fraction, 5), WAVE),
        DEFAULT,
        validate=False,
    )
    assert report.fit.residual_rms[1] > 3 * diagonal.fit.residual_rms[1]
    assert not any("cannot represent" in n for n in diagonal.notes)
    # The diagonal fit is an effective model: the tip's d0 absorbs the coupling and is several
    # times the plant's own D22(0), while the stiffness ratios stay right.
    drag = cilia.Cilium(FULL_DRAG).drag_matrix([0.0, 0.0])
    assert report.ratios["d0_2/a2"] > 3 * drag[1, 1] / FULL_DRAG.area[1]
    assert report.ratios["k1/a1"] == pytest.approx(
        FULL_DRAG.stiffness[0] / FULL_DRAG.area[0], rel=0.01
    )
    # Its validation error is reported, with numbers: small along this trajectory, but larger
    # than for a plant it can represent.
    validation = report.validation
    truth_rms = np.sqrt(np.mean((validation.simulated - q) ** 2, axis=0)) / np.ptp(q, axis=0)
    assert np.all(truth_rms < 0.05)
    assert truth_rms[1] > 0.005  # measured 1.0 %
    assert any(n.startswith("validation") and f"{validation.rms[1]:.3g}" in n for n in report.notes)


# --- the paper's formulation --------------------------------------------------------------------


def test_paper_formulation_is_degenerate_when_inertia_is_negligible(clean_data):
    with pytest.warns(idf.IdentificationWarning):
        report = idf.identify(clean_data, DEFAULT, formulation="paper")
    pi = np.array([report.estimates[n] for n in idf.PARAMETER_NAMES])
    truth = np.array(
        [
            *DEFAULT.stiffness,
            *(DEFAULT.damping[i][j] for j in range(3) for i in range(2)),
            *DEFAULT.area,
        ]
    )
    # delta is ~1e-4 of A P: pi = 0 nearly fits, the estimate collapses toward it...
    assert np.all(report.inertia_share < 1e-3)
    assert np.all(report.fit.r2 < 0.2)
    assert np.all(np.abs(pi[[0, 1, 8, 9]] / truth[[0, 1, 8, 9]]) < 0.02)
    # ...the regressor is ill conditioned compared with the ratio formulation's...
    ratio = idf.identify(clean_data, DEFAULT, validate=False)
    assert report.fit.condition_number > 30 * ratio.fit.condition_number
    # ...and the report says so, with no usable cilium.
    assert any("degenerate" in n for n in report.notes)
    assert report.params is None
    assert any("not > 0" in p for p in report.problems)
    with pytest.raises(ValueError, match="not a valid cilium"):
        report.save_toml("never.toml")


def test_paper_formulation_works_when_inertia_is_significant():
    """Masses and inertias 1e4 times larger: delta is 40-80 % of A P (the same data generation;
    at 1e5-1e6 the plant rings at the drive frequency and the record is no longer periodic)."""
    t, q = record(HEAVY)
    data = idf.identification_data(t, q, WAVE)
    report = idf.identify(data, HEAVY, formulation="paper", validate=False)
    assert np.all(report.inertia_share > 0.3)
    assert np.all(report.fit.r2 > 0.95)
    assert report.fit.condition_number < 20
    for i in range(2):
        assert report.estimates[f"k{i + 1}"] == pytest.approx(HEAVY.stiffness[i], rel=0.005)
        assert report.estimates[f"a{i + 1}"] == pytest.approx(HEAVY.area[i], rel=0.005)
        assert report.estimates[f"d0_{i + 1}"] == pytest.approx(HEAVY.damping[i][0], rel=0.05)
    assert report.scale_source == ("fit", "fit")
    # The ratio formulation can then estimate the scale too (1/a_i from the delta column).
    scaled = idf.identify(data, HEAVY, estimate_scale=True, validate=False)
    assert scaled.scale_source == ("fit", "fit")
    for i in range(2):
        assert scaled.estimates[f"a{i + 1}"] == pytest.approx(HEAVY.area[i], rel=0.05)
    assert not any("degenerate" in n for n in report.notes)


# --- gravity ----------------------------------------------------------------------------------


@pytest.mark.parametrize(("g", "share"), [(1.0, 0.0039), (10.0, 0.038)])
def test_gravity_is_part_of_delta(g, share):
    """A body denser than the fluid (2000 vs 1261 kg/m^3) pointing up against gravity: G(q) is
    0.39 % (1 g) and 3.8 % (10 g) of A P and acts as a negative stiffness. Left out of delta,
    k_i/a_i came out low by that much (-0.37 %, -0.25 % at 1 g; -3.5 %, -2.2 % at 10 g) while
    the returned parameters kept the prior's gravity; with it, the noise-free error is the one
    without gravity [0.008 %]."""
    plant = cilia.CiliumParams.default(gravity=(0.0, -9.80665 * g), body_density=2000.0)
    t, q = record(plant)
    data = idf.identification_data(t, q, WAVE)
    report = idf.identify(data, plant)
    errors = relative_errors(report, plant)
    for i in (1, 2):
        assert abs(errors[f"k{i}/a{i}"]) < 1e-3
    assert report.gravity_share == pytest.approx([share, share], rel=0.05)
    assert sum(n.startswith("gravity included") for n in report.notes) == 1
    # The identified cilium keeps the prior's gravity and reproduces the measurement with it
    # (2.4 % RMS of the range at 10 g without G in delta).
    assert report.params.gravity == plant.gravity
    assert np.all(report.validation.relative_rms < 1e-3)
    # The paper's formulation with the areas known: the same stiffness.
    area = {"a1": plant.area[0], "a2": plant.area[1]}
    paper = idf.identify(data, plant, formulation="paper", fixed=area, validate=False)
    for i in range(2):
        assert paper.estimates[f"k{i + 1}"] == pytest.approx(plant.stiffness[i], rel=1e-3)
    # A prior without gravity attributes G to the stiffness: the bias the fix removes.
    weightless = idf.identify(data, plant.replace(gravity=(0.0, 0.0)), validate=False)
    assert weightless.gravity_share.tolist() == [0.0, 0.0]
    assert not any(n.startswith("gravity included") for n in weightless.notes)
    bias = relative_errors(weightless, plant)["k1/a1"]
    assert -1.2 * share < bias < -0.8 * share


# --- the period ---------------------------------------------------------------------------


def one_cycle(wave: cilia.Trapezoid, cycles: float = 1.0) -> tuple[np.ndarray, np.ndarray]:
    """Times and true curvatures at 25 fps from rest over ``cycles`` periods, both ends kept."""
    result = cilia.simulate(
        DEFAULT, duration=cycles * wave.period, dt=5e-5, pressure=wave, record_period=1.0 / FPS
    )
    return result.time, result.q


@pytest.mark.parametrize(
    ("period", "delay", "cycles", "frames", "expected", "origin"),
    [
        # One cycle, both ends recorded: its span [exact].
        (8.0, 0.0, 1.0, None, 8.0, "one cycle"),
        # One cycle that stops a frame before the next: one frame short [exactly].
        (8.0, 0.0, 1.0, -1, 8.0 - 1 / FPS, "one cycle"),
        # One cycle starting on the low plateau, switching mid-record.
        (8.0, 2.0, 1.0, None, 8.0, "one cycle"),
        # 2.5 cycles, the wave delayed: the distance between matching edges [exact].
        (5.0, 1.3, 2.5, None, 5.0, "switch edges"),
    ],
)
def test_period_inferred_from_a_pressure_array(period, delay, cycles, frames, expected, origin):
    wave = cilia.Trapezoid(period=period, delay=delay)
    t, q = one_cycle(wave, cycles)
    t, q = t[:frames], q[:frames]
    data = idf.identification_data(t, q, wave(t))
    assert data.fold.period == pytest.approx(expected, rel=1e-9)
    assert origin in data.method
    if cycles == 1.0:
        # A period one frame off changes nothing at a plateau, where the cilium is at rest.
        errors = relative_errors(idf.identify(data, DEFAULT, validate=False), DEFAULT)
        assert abs(errors["k1/a1"]) < 5e-4
        assert abs(errors["k2/a2"]) < 5e-4


def test_period_inferred_from_a_noisy_pressure_record():
    """A pressure sensor at 1 kHz with 1 % noise over the six cycles: the hysteresis keeps the
    noise from counting as switches and 24 edges average it out [0.008 %]."""
    t, q = record(DEFAULT)
    times = np.linspace(0.0, t[-1], round(t[-1] * 1e3) + 1)
    rng = np.random.default_rng(3)
    noise = 0.01 * np.max(WAVE(times), axis=0) * rng.standard_normal((times.size, 2))
    data = idf.identification_data(t, q, idf.PressureRecord(times, WAVE(times) + noise))
    assert data.fold.period == pytest.approx(PERIOD, rel=1e-3)
    assert "from 24 valve switch edges" in data.method


def test_period_that_cannot_be_inferred_says_how_to_give_it():
    wave = cilia.Trapezoid(period=PERIOD)
    t, q = one_cycle(wave)
    part = t <= 3.0  # rises but has not fallen yet: not a whole cycle
    with pytest.raises(ValueError, match=r"not one whole cycle.*Pass the period .* period=8\.0"):
        idf.identification_data(t[part], q[part], wave(t[part]))
    with pytest.raises(ValueError, match=r"pressure never switches.*period="):
        idf.identification_data(t, q, np.full((t.size, 2), 5e4))
    # Given, it is used as is.
    given = idf.identification_data(t[part], q[part], wave(t[part]), period=PERIOD, max_order=9)
    assert given.fold.period == PERIOD


# --- options ----------------------------------------------------------------------------------


def test_fixed_parameters(clean_data):
    # A known a_i (e.g. from the cavity geometry) makes k, d absolute.
    area = {"a1": 2 * DEFAULT.area[0], "a2": 2 * DEFAULT.area[1]}
    report = idf.identify(clean_data, DEFAULT, fixed=area, validate=False)
    assert report.scale_source == ("fixed", "fixed")
    assert report.estimates["k1"] == pytest.approx(2 * DEFAULT.stiffness[0], rel=1e-3)
    assert report.estimates["d0_2"] == pytest.approx(2 * DEFAULT.damping[1][0], rel=0.02)
    assert report.standard_errors["a1"] == 0.0
    assert report.ratios["k2/a2"] == pytest.approx(true_ratios(DEFAULT)["k2/a2"], rel=1e-3)
    # A quadratic damping (d4 = 0): the function stays within the model error (~2 %).
    quadratic = idf.identify(clean_data, DEFAULT, fixed={"d4_1": 0.0, "d4_2": 0.0})
    assert quadratic.estimates["d4_1"] == 0.0
    assert quadratic.scale_source == ("prior", "prior")  # a zero carries no scale
    worst, _ = damping_errors(quadratic, DEFAULT)
    assert np.all(worst < 0.05)
    # A fixed nonzero absolute parameter makes the scale identifiable: k1 known -> a1 found.
    anchored = idf.identify(clean_data, DEFAULT, fixed={"k1": DEFAULT.stiffness[0]})
    assert anchored.scale_source == ("fit", "prior")
    assert anchored.estimates["a1"] == pytest.approx(DEFAULT.area[0], rel=1e-3)
    # The paper's formulation with both a_i fixed is no longer degenerate.
    paper = idf.identify(clean_data, DEFAULT, formulation="paper", fixed=area, validate=False)
    assert paper.estimates["k1"] == pytest.approx(2 * DEFAULT.stiffness[0], rel=0.01)


def test_row_weights(clean_data, clean_report):
    # Leaving out the frames next to the valve switches (where q'' jumps) changes the fit
    # but it still recovers the stiffness ratios.
    switches = WAVE.switch_times(0.0, CYCLES * PERIOD)
    distance = np.min(np.abs(clean_data.time[:, None] - switches[None, :]), axis=1)
    weights = (distance > 0.1).astype(float)
    report = idf.identify(clean_data, DEFAULT, weights=weights, validate=False)
    assert report.ratios["d0_1/a1"] != clean_report.ratios["d0_1/a1"]
    assert abs(relative_errors(report, DEFAULT)["k1/a1"]) < 1e-3
    with pytest.raises(ValueError, match="weights must have shape"):
        idf.identify(clean_data, DEFAULT, weights=np.ones(5))
    with pytest.raises(ValueError, match="weights must be finite and >= 0"):
        idf.identify(clean_data, DEFAULT, weights=-np.ones(clean_data.rows))


def test_savgol_derivatives_and_nan_rows():
    t, q = record(DEFAULT)
    data = idf.identification_data(t, q, WAVE, derivatives="savgol", window=7, polyorder=3)
    assert data.method == "savgol: window 7 samples, polynomial order 3"
    assert data.rows == q.shape[0] - 6  # half a window dropped at each end
    errors = relative_errors(idf.identify(data, DEFAULT, validate=False), DEFAULT)
    assert abs(errors["k1/a1"]) < 1e-3
    assert abs(errors["d0_2/a2"]) < 0.03
    # NaN rows (frames the extraction missed): the fold ignores them, the filter splits runs.
    gaps = q.copy()
    gaps[::10] = np.nan
    gaps[300:340] = np.nan
    finite = int(np.all(np.isfinite(gaps), axis=1).sum())
    folded = idf.identification_data(t, gaps, WAVE)
    assert folded.rows == finite
    assert folded.dropped == q.shape[0] - finite
    assert abs(relative_errors(idf.identify(folded, DEFAULT), DEFAULT)["k2/a2"]) < 1e-3
    filtered = idf.identification_data(t, gaps, WAVE, derivatives="savgol", window=7)
    assert filtered.rows < finite  # rows within half a window of a gap are dropped
    assert np.all(np.isfinite(filtered.qdd))


def test_unphysical_damping_warns_and_gives_no_parameters():
    # Synthetic rows whose pressure implies negative damping: P = (k q - d q') / a.
    t = np.linspace(0.0, 8.0, 400, endpoint=False)
    q = np.column_stack([300 + 250 * np.sin(2 * np.pi * t / 8), 200 + 150 * np.cos(np.pi * t / 4)])
    qd = np.column_stack(
        [250 * np.pi / 4 * np.cos(2 * np.pi * t / 8), -150 * np.pi / 4 * np.sin(np.pi * t / 4)]
    )
    qdd = np.column_stack(
        [
            -250 * (np.pi / 4) ** 2 * np.sin(np.pi * t / 4),
            -150 * (np.pi / 4) ** 2 * np.cos(np.pi * t / 4),
        ]
    )
    pressure = 190.0 * q - 40.0 * qd
    data = idf.IdentificationData.from_derivatives(t, q, qd, qdd, pressure)
    with pytest.warns(idf.IdentificationWarning) as caught:
        report = idf.identify(data, DEFAULT)
    messages = [str(w.message) for w in caught]
    assert sum("not positive over the measured range" in m for m in messages) == 2
    assert any("not a valid cilium" in m for m in messages)
    assert report.damping_positive == (False, False)
    assert np.all(report.damping_minimum < 0)
    assert report.ratios["d0_1/a1"] == pytest.approx(-40.0, rel=1e-3)
    assert report.params is None
    assert report.validation is None
    with pytest.raises(ValueError, match="not a valid cilium"):
        report.save_toml("never.toml")


# --- bad data ---------------------------------------------------------------------------------


def _bad(case: str):
    t, q = record(DEFAULT)
    if case == "too few samples":
        return idf.identification_data(t[:10], q[:10], WAVE)
    if case == "mismatched lengths":
        return idf.identification_data(t, q[:-3], WAVE)
    if case == "pressure samples of the wrong length":
        return idf.identification_data(t, q, np.zeros((5, 2)))
    if case == "NaN pressure":
        pressure = WAVE(t)
        pressure[7, 0] = np.nan
        return idf.identification_data(t, q, pressure)
    if case == "inf curvature":
        bad = q.copy()
        bad[3, 1] = np.inf
        return idf.identification_data(t, bad, WAVE)
    if case == "NaN time":
        bad = t.copy()
        bad[4] = np.nan
        return idf.identification_data(bad, q, WAVE)
    if case == "time not increasing":
        return idf.identification_data(t[::-1], q, WAVE)
    if case == "all rows NaN":
        return idf.identification_data(t, np.full_like(q, np.nan), WAVE)
    if case == "irregular times for the filter":
        jitter = t + np.r_[0.0, 0.01 * np.ones(t.size - 1)] * (np.arange(t.size) % 2)
        return idf.identification_data(jitter, q, WAVE, derivatives="savgol")
    if case == "even window":
        return idf.identification_data(t, q, WAVE, derivatives="savgol", window=8)
    if case == "unknown derivatives":
        return idf.identification_data(t, q, WAVE, derivatives="diff")
    if case == "pressure beyond the record":
        record_ = idf.PressureRecord([0.0, 1.0], [[0.0, 0.0], [1.0, 1.0]])
        return idf.identification_data(t, q, record_)
    raise AssertionError(case)


@pytest.mark.parametrize(
    ("case", "message"),
    [
        ("too few samples", "at least 16"),
        ("mismatched lengths", "q must have shape"),
        ("pressure samples of the wrong length", "pressure samples must have shape"),
        ("NaN pressure", "pressure must be finite"),
        ("inf curvature", "must not hold inf"),
        ("NaN time", "time must be finite"),
        ("time not increasing", "strictly increasing"),
        ("all rows NaN", "at least 16"),
        ("irregular times for the filter", "uniformly sampled"),
        ("even window", "window must be an odd integer"),
        ("unknown derivatives", "derivatives must be 'fold' or 'savgol'"),
        ("pressure beyond the record", "outside the pressure record"),
    ],
)
def test_bad_data_is_a_clear_value_error(case, message):
    with pytest.raises(ValueError, match=message):
        _bad(case)


def test_data_that_cannot_determine_the_model(clean_data):
    t, q = record(DEFAULT)
    constant = idf.identification_data(t, q, np.full((t.size, 2), 5e4))
    with pytest.raises(ValueError, match="pressure of segment 1 is constant"):
        idf.identify(constant, DEFAULT)
    still = idf.identification_data(t, np.zeros_like(q), WAVE)
    with pytest.raises(ValueError, match=r"column of .* is zero"):
        idf.identify(still, DEFAULT)
    with pytest.raises(ValueError, match="fixed names unknown parameter 'k3'"):
        idf.identify(clean_data, DEFAULT, fixed={"k3": 1.0})
    with pytest.raises(ValueError, match=r"fixed value of a1 must be > 0"):
        idf.identify(clean_data, DEFAULT, fixed={"a1": -1.0})
    with pytest.raises(ValueError, match="formulation must be 'ratio' or 'paper'"):
        idf.identify(clean_data, DEFAULT, formulation="pinv")
    with pytest.raises(ValueError, match="data must be an IdentificationData"):
        idf.identify((t, q), DEFAULT)


# --- outputs ----------------------------------------------------------------------------------


def test_parameters_round_trip_and_drive_the_simulator(clean_report, tmp_path):
    path = clean_report.save_toml(tmp_path / "identified.toml")
    loaded = cilia.CiliumParams.load(path)
    assert loaded == clean_report.params
    assert loaded.damping_model == "diagonal"
    assert loaded.length == DEFAULT.length
    assert loaded.mass == DEFAULT.mass
    assert loaded.stiffness[1] == pytest.approx(clean_report.estimates["k2"])
    # The controller accepts it as its model.
    controller = cilia.Controller(loaded, cilia.TipLoop.design(loaded.length, 0.5), "robust")
    assert controller.params == loaded
    # validate() is the report's validation.
    again = idf.validate(loaded, clean_report.data)
    assert again.rms == pytest.approx(clean_report.validation.rms, rel=1e-9)


def test_validation_with_the_stiff_step_agrees_with_rk4(clean_report):
    """ROS2 at the 1-ms record period against RK4 on the stable step, on the same model and
    measurement: the simulated curvatures within 0.2% of each segment's range, the validation
    error within 0.1% of the range and R² within 1e-4 of RK4's (issue: nothing in the
    identification validation changes beyond tolerance). On this noise-free fit RK4's error is
    0.015–0.018% of the range and ROS2's 0.036–0.038%: its step error is the difference."""
    rk4 = idf.validate(clean_report.params, clean_report.data)
    ros2 = idf.validate(clean_report.params, clean_report.data, integrator="ros2")
    assert (rk4.integrator, ros2.integrator, ros2.dt) == ("rk4", "ros2", 1e-3)
    spread = np.ptp(rk4.measured, axis=0)
    assert np.all(np.abs(ros2.simulated - rk4.simulated).max(axis=0) < 2e-3 * spread)
    assert np.all(np.abs(ros2.relative_rms - rk4.relative_rms) < 1e-3)
    assert np.all(np.abs(ros2.r2 - rk4.r2) < 1e-4)
    with pytest.raises(ValueError, match="integrator must be"):
        idf.validate(clean_report.params, clean_report.data, integrator="euler")


def test_figures(clean_report, tmp_path):
    fig3 = figures_identify.plot_identification(clean_report, tmp_path / "fig3.png")
    assert fig3.stat().st_size > 20_000
    damping = figures_identify.plot_damping(clean_report, tmp_path / "d.png", reference=DEFAULT)
    assert damping.stat().st_size > 10_000
    with pytest.raises(ValueError, match="report must be"):
        figures_identify.plot_identification(None, tmp_path / "x.png")


# --- command line -----------------------------------------------------------------------------

runner = CliRunner()


def _write_extract_csv(path, t, q):
    with open(path, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(video.CSV_COLUMNS)
        for k, (time, (q1, q2)) in enumerate(zip(t, q, strict=True)):
            writer.writerow([k, f"{time:.6f}", f"{q1:.8g}", f"{q2:.8g}", 0, 0, 50, 80, 1.0, ""])


def test_identify_command(tmp_path):
    t, q = record(DEFAULT)
    measured = noisy(q, 0.003, 9)
    frames = tmp_path / "curvatures.csv"
    _write_extract_csv(frames, t, measured)
    out = tmp_path / "params.toml"
    figure = tmp_path / "fig3.png"
    result = runner.invoke(
        cli_identify.app,
        [str(frames), "--trapezoid", "8,0.1,0.4,0.1", "-o", str(out), "--figure", str(figure)],
    )
    assert result.exit_code == 0, result.output
    assert "Identified parameters" in result.output
    assert "k1/a1" in result.output
    assert figure.stat().st_size > 20_000
    params = cilia.CiliumParams.load(out)
    assert 'damping_model = "diagonal"' in out.read_text()
    assert params.stiffness[0] / params.area[0] == pytest.approx(
        true_ratios(DEFAULT)["k1/a1"], rel=0.005
    )
    # A measured pressure record instead of the wave, and a fixed a2.
    pressure = tmp_path / "pressure.csv"
    with open(pressure, "w", newline="") as handle:
        writer = csv.writer(handle)
        writer.writerow(["time_s", "P1_Pa", "P2_Pa"])
        grid = np.arange(0.0, CYCLES * PERIOD + 0.01, 0.01)
        for time, (p1, p2) in zip(grid, WAVE(grid), strict=True):
            writer.writerow([f"{time:.4f}", p1, p2])
    result = runner.invoke(
        cli_identify.app,
        [
            str(frames),
            "--pressure",
            str(pressure),
            "--period",
            "8",
            "--fix",
            "a2=1e-13",
            "--no-validate",
            "-o",
            str(tmp_path / "p.toml"),
        ],
    )
    assert result.exit_code == 0, result.output
    assert cilia.CiliumParams.load(tmp_path / "p.toml").area[1] == 1e-13
    # The cycle written by `cilia fold`, with its derivatives.
    cycle = tmp_path / "cycle.csv"
    folded = runner.invoke(cli_video.app, ["fold", str(frames), "-o", str(cycle), "--period", "8"])
    assert folded.exit_code == 0, folded.output
    result = runner.invoke(
        cli_identify.app,
        [
            str(cycle),
            "--trapezoid",
            "8,0.1,0.4,0.1",
            "-o",
            str(tmp_path / "c.toml"),
            "--no-validate",
        ],
    )
    assert result.exit_code == 0, result.output
    assert "given by the fold cycle" in result.output
    params = cilia.CiliumParams.load(tmp_path / "c.toml")
    assert params.stiffness[1] / params.area[1] == pytest.approx(
        true_ratios(DEFAULT)["k2/a2"], rel=0.01
    )


@pytest.mark.parametrize(
    ("arguments", "named"),
    [
        ([], "--pressure/--trapezoid"),
        (["--trapezoid", "8,0.1,0.4,0.1", "--pressure", "p.csv"], "--pressure/--trapezoid"),
        (["--trapezoid", "8,0.1"], "--trapezoid"),
        (["--trapezoid", "8,0.6,0.4,0.1"], "--trapezoid"),
        (["--trapezoid", "8,0.1,0.4,0.1", "--amplitude", "1e5"], "--amplitude"),
        (["--trapezoid", "8,0.1,0.4,0.1", "--fix", "k9=1"], "--fix"),
        (["--trapezoid", "8,0.1,0.4,0.1", "--fix", "a1=abc"], "--fix"),
        (["--trapezoid", "8,0.1,0.4,0.1", "--window", "4"], "--window"),
        (["--trapezoid", "8,0.1,0.4,0.1", "--period", "-1"], "--period"),
        (["--pressure", "missing.csv"], "--pressure"),
    ],
)
def test_identify_command_rejects_bad_arguments(tmp_path, arguments, named):
    t, q = record(DEFAULT)
    frames = tmp_path / "curvatures.csv"
    _write_extract_csv(frames, t[:50], q[:50])
    result = runner.invoke(cli_identify.app, [str(frames), *arguments])
    assert result.exit_code == 2, result.output
    assert named in result.output


def test_identify_command_rejects_bad_files(tmp_path):
    missing = runner.invoke(
        cli_identify.app, [str(tmp_path / "nope.csv"), "--trapezoid", "8,0,0,0"]
    )
    assert missing.exit_code == 2
    assert "CURVATURES" in missing.output
    other = tmp_path / "other.csv"
    other.write_text("a,b\n1,2\n")
    wrong = runner.invoke(cli_identify.app, [str(other), "--trapezoid", "8,0.1,0.4,0.1"])
    assert wrong.exit_code == 2
    assert "CURVATURES" in wrong.output
    short = tmp_path / "short.csv"
    _write_extract_csv(short, np.arange(5) / FPS, np.ones((5, 2)))
    few = runner.invoke(cli_identify.app, [str(short), "--trapezoid", "8,0.1,0.4,0.1"])
    assert few.exit_code == 2
    assert "at least 16" in few.output


def test_warnings_do_not_leak_from_a_clean_fit(clean_data):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        idf.identify(clean_data, DEFAULT, validate=False)
