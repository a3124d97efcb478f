//! Online adaptation (issue 10, item 5; `cilia::adaptation`): recursive least squares recovers
//! the multipliers from synthetic samples exactly without noise and within a stated bound with
//! noise; the parameter and covariance bounds, the saturation freeze and the excitation check
//! hold; the adapted multipliers scale both laws exactly like a rescaled model; and in the
//! sampled loop on the built-in model a plant 30% stiffer or softer than the controller's model
//! is learnt and tracked.

use cilia::adaptation::{AdaptationConfig, AdaptationState, RegressionSample, UpdateOutcome};
use cilia::integrate::State;
use cilia::metrics::swept_area;
use cilia::simulate::{simulate, ControlTiming, SimulationConfig, Trajectory};
use cilia::{
    CiliumParams, ControlError, Controller, DampingModel, PressureLaw, TipLoop, TrackingController,
};
use nalgebra::Vector2;

/// Raw samples (no filter) with the defaults otherwise.
fn raw() -> AdaptationConfig {
    AdaptationConfig {
        filter_time: 0.0,
        ..AdaptationConfig::default()
    }
}

/// Synthetic regressors at time `t`: elastic and damping terms in quadrature, at a different
/// frequency per segment (what a beat gives: `q` and `q̇` a quarter period apart).
fn regressors(t: f64) -> (Vector2<f64>, Vector2<f64>) {
    let (s0, c0) = (3.1 * t).sin_cos();
    let (s1, c1) = (4.7 * t).sin_cos();
    (
        Vector2::new(0.5 + 0.3 * s0, 0.4 + 0.25 * s1),
        Vector2::new(0.25 * c0, 0.2 * c1),
    )
}

/// A sample of multipliers `truth` (segment-wise `(s_k, s_d)`) plus `noise`.
fn sample(t: f64, truth: [(f64, f64); 2], noise: Vector2<f64>) -> RegressionSample {
    let (elastic, damping) = regressors(t);
    let target = Vector2::new(
        truth[0].0 * elastic[0] + truth[0].1 * damping[0],
        truth[1].0 * elastic[1] + truth[1].1 * damping[1],
    ) + noise;
    RegressionSample {
        target,
        elastic,
        damping,
    }
}

/// Uniform noise in [-1, 1) from a xorshift generator (deterministic, no dependency).
struct Noise(u64);

impl Noise {
    fn next(&mut self) -> f64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        (self.0 >> 11) as f64 / (1u64 << 52) as f64 - 1.0
    }
}

fn errors(state: &AdaptationState, truth: [(f64, f64); 2]) -> f64 {
    let m = state.multipliers();
    (0..2)
        .map(|i| {
            (m.stiffness[i] - truth[i].0)
                .abs()
                .max((m.damping[i] - truth[i].1).abs())
        })
        .fold(0.0, f64::max)
}

const TRUTH: [(f64, f64); 2] = [(1.3, 0.8), (0.6, 2.1)];

#[test]
fn noise_free_samples_recover_the_multipliers_exactly() {
    // The initial guess (1, 1) is forgotten as e^(−t/T): after 30 forgetting times it weighs
    // 1e-13 of the data.
    let cfg = raw();
    let mut state = cfg.start().unwrap();
    let dt = 1e-3;
    for k in 1..=30_000 {
        let out = cfg.update(
            &mut state,
            &sample(k as f64 * dt, TRUTH, Vector2::zeros()),
            dt,
            [false; 2],
        );
        assert_eq!(out, [UpdateOutcome::Updated; 2]);
    }
    assert!(errors(&state, TRUTH) < 1e-9, "{:?}", state.multipliers());
    assert_eq!(state.counts, [[30_000, 0, 0, 0]; 2]);
}

#[test]
fn noisy_samples_stay_within_a_bound() {
    // Noise uniform within ±1% of the valve's span on the target. With a 1-s memory at 1 kHz
    // (~1000 samples) and regressors of standard deviation ~0.2 the multipliers' standard
    // deviation is ~0.006/(√1000 · 0.2) ≈ 1e-3; the bound is ten times that.
    let cfg = raw();
    let mut state = cfg.start().unwrap();
    let mut noise = Noise(0x9e3779b97f4a7c15);
    let dt = 1e-3;
    let mut worst = 0.0f64;
    for k in 1..=20_000 {
        let n = Vector2::new(noise.next(), noise.next()) * 0.01;
        cfg.update(&mut state, &sample(k as f64 * dt, TRUTH, n), dt, [false; 2]);
        if k > 10_000 {
            worst = worst.max(errors(&state, TRUTH));
        }
    }
    assert!(worst < 0.01, "worst error over the last 10 s: {worst}");
}

#[test]
fn multipliers_stay_within_their_bounds() {
    // Truth outside [0.3, 3]: the estimate is projected onto the box at every update and ends
    // on its faces.
    let cfg = raw();
    let mut state = cfg.start().unwrap();
    let truth = [(5.0, 0.1), (0.05, 4.0)];
    for k in 1..=5000 {
        cfg.update(
            &mut state,
            &sample(k as f64 * 1e-3, truth, Vector2::zeros()),
            1e-3,
            [false; 2],
        );
        for theta in state.theta {
            assert!(theta.iter().all(|v| (0.3..=3.0).contains(v)), "{theta:?}");
        }
    }
    let m = state.multipliers();
    assert_eq!(m.stiffness, [3.0, 0.3]);
    assert_eq!(m.damping, [0.3, 3.0]);
}

#[test]
fn a_saturated_segment_is_frozen() {
    let cfg = raw();
    let mut state = cfg.start().unwrap();
    let start = state;
    for k in 1..=10_000 {
        let out = cfg.update(
            &mut state,
            &sample(k as f64 * 1e-3, TRUTH, Vector2::zeros()),
            1e-3,
            [true, false],
        );
        assert_eq!(out, [UpdateOutcome::Frozen, UpdateOutcome::Updated]);
    }
    assert_eq!(state.theta[0], start.theta[0]);
    assert_eq!(state.covariance[0], start.covariance[0]);
    assert_eq!(state.counts[0], [0, 10_000, 0, 0]);
    assert!((state.multipliers().stiffness[1] - TRUTH[1].0).abs() < 1e-3);
    // No interval (dt = 0, e.g. the same time twice) freezes both.
    let before = state;
    let out = cfg.update(
        &mut state,
        &sample(1.0, TRUTH, Vector2::zeros()),
        0.0,
        [false; 2],
    );
    assert_eq!(out, [UpdateOutcome::Frozen; 2]);
    assert_eq!(
        (state.theta, state.covariance),
        (before.theta, before.covariance)
    );
}

#[test]
fn without_excitation_nothing_moves_and_the_covariance_stays_bounded() {
    let cfg = raw();
    let mut state = cfg.start().unwrap();
    let still = RegressionSample {
        target: Vector2::new(0.3, 0.3),
        elastic: Vector2::new(0.01, 0.0),
        damping: Vector2::new(0.01, 0.0),
    };
    let start = state;
    for _ in 0..1000 {
        let out = cfg.update(&mut state, &still, 1e-3, [false; 2]);
        assert_eq!(out, [UpdateOutcome::NotExcited; 2]);
    }
    assert_eq!(
        (state.theta, state.covariance),
        (start.theta, start.covariance)
    );

    // Excitation in one direction only (a held pose: q constant, q̇ = 0) for 100 forgetting
    // times: unbounded, the damping direction's covariance would grow by e^100. The cap limits
    // that direction only.
    let held = RegressionSample {
        target: Vector2::new(0.65, 0.3),
        elastic: Vector2::new(0.5, 0.5),
        damping: Vector2::zeros(),
    };
    for _ in 0..100_000 {
        cfg.update(&mut state, &held, 1e-3, [false; 2]);
        for p in state.covariance {
            let e = p.symmetric_eigenvalues();
            assert!(e.max() <= cfg.max_covariance * (1.0 + 1e-12), "{p}");
            assert!(e.min() > 0.0 && p[(0, 1)] == p[(1, 0)], "{p}");
        }
    }
    // The bound is active in the damping direction, the stiffness direction keeps its own
    // steady state (1 − λ)/φ² ≈ 4e-3, and is learnt.
    for p in state.covariance {
        assert!((p[(1, 1)] / cfg.max_covariance - 1.0).abs() < 1e-9, "{p}");
        assert!(
            (p[(0, 0)] / ((1.0 - (-1e-3f64).exp()) / 0.25) - 1.0).abs() < 1e-6,
            "{p}"
        );
    }
    let m = state.multipliers();
    assert!(
        (m.stiffness[0] - 1.3).abs() < 1e-9 && (m.stiffness[1] - 0.6).abs() < 1e-9,
        "{m:?} {:?}",
        state.covariance
    );
}

#[test]
fn non_finite_samples_are_rejected_and_change_nothing() {
    let cfg = raw();
    let mut state = cfg.start().unwrap();
    let start = state;
    for bad in [f64::NAN, f64::INFINITY, 1e300] {
        let s = RegressionSample {
            target: Vector2::new(bad, 0.5),
            elastic: Vector2::new(bad, 0.5),
            damping: Vector2::new(0.2, bad),
        };
        let out = cfg.update(&mut state, &s, 1e-3, [false; 2]);
        assert_eq!(out, [UpdateOutcome::Rejected; 2], "{bad}");
    }
    assert_eq!(
        (state.theta, state.covariance),
        (start.theta, start.covariance)
    );
    assert_eq!(state.counts, [[0, 0, 0, 3]; 2]);
}

#[test]
fn settings_out_of_range_are_typed_errors_when_the_controller_starts() {
    type Spoil = fn(&mut AdaptationConfig);
    let cases: [(&str, Spoil); 8] = [
        ("forgetting_time", |c| c.forgetting_time = 0.0),
        ("forgetting_time", |c| c.forgetting_time = f64::INFINITY),
        ("initial_covariance", |c| c.initial_covariance = -1.0),
        ("max_covariance", |c| c.max_covariance = 0.5),
        ("bounds[0]", |c| c.bounds[0] = 1.2),
        ("bounds[1]", |c| c.bounds[1] = 0.9),
        ("min_excitation", |c| c.min_excitation = f64::NAN),
        ("filter_time", |c| c.filter_time = -0.01),
    ];
    let model = CiliumParams::nominal();
    let path = TipLoop::design(model.length, 0.5).unwrap();
    for (field, spoil) in cases {
        let mut cfg = AdaptationConfig::default();
        spoil(&mut cfg);
        assert_eq!(cfg.validate().unwrap_err().field, field);
        let ctl = TrackingController {
            law: PressureLaw::robust(&model),
            adaptation: Some(cfg),
            ..TrackingController::paper(path, model)
        };
        match ctl.start(0.0, &Vector2::new(400.0, 150.0), &Vector2::zeros()) {
            Err(ControlError::Adaptation(e)) => assert_eq!(e.field, field),
            other => panic!("{field}: {other:?}"),
        }
    }
}

#[test]
fn the_filtered_regression_recovers_the_multipliers_of_a_synthetic_beat() {
    // A beat q(t) on a model with constant damping (d2 = d4 = 0), the "plant" pressure made from
    // multipliers (1.3, 0.8) / (0.7, 1.25) and held over each 1-ms interval at its midpoint
    // value. Filtering is exact in continuous time here; what is left is discretization.
    let mut model = CiliumParams::nominal();
    for row in model.damping.iter_mut() {
        row[1] = 0.0;
        row[2] = 0.0;
    }
    let truth = [(1.3, 0.8), (0.7, 1.25)];
    let beat = |t: f64| {
        let w = std::f64::consts::PI; // 0.5 cycle/s
        let q = Vector2::new(
            300.0 + 120.0 * (w * t).sin(),
            150.0 + 80.0 * (w * t + 1.0).sin(),
        );
        let qd = Vector2::new(120.0 * w * (w * t).cos(), 80.0 * w * (w * t + 1.0).cos());
        (q, qd)
    };
    let pressure = |t: f64| {
        let (q, qd) = beat(t);
        Vector2::new(
            (truth[0].0 * model.stiffness[0] * q[0] + truth[0].1 * model.damping[0][0] * qd[0])
                / model.area[0],
            (truth[1].0 * model.stiffness[1] * q[1] + truth[1].1 * model.damping[1][0] * qd[1])
                / model.area[1],
        )
    };
    let cfg = AdaptationConfig::default();
    let mut state = cfg.start().unwrap();
    let dt = 1e-3;
    let mut frozen_for = [0u32; 2];
    // 20 s: the initial guess is forgotten (e^-20), what is left is the filter's discretization.
    for k in 1..=20_000 {
        let t = k as f64 * dt;
        let (q, qd) = beat(t);
        // Segment 0's valve saturated from 2.0 s to 2.5 s: frozen then and for 3τ after.
        let saturated = [(2.0..2.5).contains(&(t - dt)), false];
        let before = state.theta[0];
        let out = cfg.learn(&model, &mut state, &q, &qd, dt, saturated);
        if (2.0..2.5 + 3.0 * cfg.filter_time - dt).contains(&(t - dt)) {
            assert_eq!(out[0], UpdateOutcome::Frozen, "t = {t}");
            assert_eq!(state.theta[0], before);
        }
        for i in 0..2 {
            frozen_for[i] += u32::from(out[i] == UpdateOutcome::Frozen);
        }
        state.command = Some(pressure(t + 0.5 * dt));
    }
    // Only the first update (no command yet): the filter starts consistent with the sample.
    // Segment 0 also the saturated half second and 3τ = 90 ms after it (±1 update for the
    // rounding of the times).
    assert_eq!(frozen_for[1], 1);
    assert!((588..=591).contains(&(frozen_for[0] - 1)), "{frozen_for:?}");
    let m = state.multipliers();
    for i in 0..2 {
        assert!((m.stiffness[i] - truth[i].0).abs() < 1e-6, "{m:?}");
        assert!((m.damping[i] - truth[i].1).abs() < 1e-4, "{m:?}");
    }
}

#[test]
fn the_multipliers_scale_both_laws_like_a_rescaled_model() {
    // A controller on the nominal model whose multipliers are held at (1.3, 0.8) (no update
    // is excited enough) commands what an unadapted controller on the rescaled model does,
    // with the robust law's gains designed for the rescaled model (loop gain × k/a: the
    // adaptive law schedules its gains on the learnt stiffness).
    let model = CiliumParams::nominal();
    let mut rescaled = model;
    for i in 0..2 {
        rescaled.stiffness[i] *= 1.3;
        for d in rescaled.damping[i].iter_mut() {
            *d *= 0.8;
        }
    }
    let path = TipLoop::design(model.length, 0.5).unwrap();
    let held = AdaptationConfig {
        min_excitation: 1e300,
        ..AdaptationConfig::default()
    };
    let laws = [
        (PressureLaw::paper(), PressureLaw::paper()),
        (PressureLaw::robust(&model), PressureLaw::robust(&rescaled)),
    ];
    for (law, rescaled_law) in laws {
        let adaptive = TrackingController {
            law,
            adaptation: Some(held),
            ..TrackingController::paper(path, model)
        };
        let reference = TrackingController {
            law: rescaled_law,
            ..TrackingController::paper(path, rescaled)
        };
        let (q, qd) = (Vector2::new(420.0, 170.0), Vector2::new(-30.0, 12.0));
        let mut a = adaptive.start(0.0, &q, &qd).unwrap();
        let mut b = reference.start(0.0, &q, &qd).unwrap();
        let memory = a.adaptation.as_mut().unwrap();
        memory.theta = [Vector2::new(1.3, 0.8); 2];
        for k in 1..=50 {
            let t = k as f64 * 1e-3;
            let (q, qd) = (q + qd * t, qd);
            let pa = adaptive.update(&mut a, t, &q, &qd).unwrap();
            let pb = reference.update(&mut b, t, &q, &qd).unwrap();
            assert!(
                (pa.unsaturated - pb.unsaturated).norm() < 1e-9 * pb.unsaturated.norm(),
                "{law:?}: {pa:?} vs {pb:?}"
            );
            let m = pa.adaptation.unwrap();
            assert_eq!((m.stiffness, m.damping), ([1.3; 2], [0.8; 2]));
            assert_eq!(pb.adaptation, None);
        }
    }
}

/// Per-cycle swept-area ratio and RMS tip error (fraction of the loop's size) of a run.
fn per_cycle(run: &Trajectory, path: &TipLoop) -> Vec<(f64, f64)> {
    let period = path.period();
    let size = 2.0 * (path.area().abs() / std::f64::consts::PI).sqrt();
    let cycles = (run.samples.last().unwrap().t / period + 1e-9).floor() as usize;
    (0..cycles)
        .map(|c| {
            let (lo, hi) = (c as f64 * period - 1e-9, (c + 1) as f64 * period - 1e-9);
            let cycle: Vec<_> = run
                .samples
                .iter()
                .filter(|s| s.t >= lo && s.t < hi)
                .collect();
            let area = swept_area(cycle.iter().map(|s| s.tip)) / path.area();
            let square: f64 = cycle
                .iter()
                .map(|s| (s.tip - s.tip_desired.unwrap()).norm_squared())
                .sum();
            (area, (square / cycle.len() as f64).sqrt() / size)
        })
        .collect()
}

/// Six cycles at 0.5 cycle/s, 1 kHz sampled control, from the design loop's start.
fn run(
    plant: &CiliumParams,
    model: &CiliumParams,
    law: PressureLaw,
    adaptation: Option<AdaptationConfig>,
) -> Trajectory {
    let path = TipLoop::design(model.length, 0.5).unwrap();
    let ctl = TrackingController {
        law,
        adaptation,
        ..TrackingController::paper(path, *model)
    };
    let mut cfg = SimulationConfig::new(5e-5, 12.0);
    cfg.control = ControlTiming::Sampled(20);
    cfg.record_every = 20;
    let x0 = State::at_rest(Vector2::new(1.35 / model.length[0], 0.8 / model.length[1]));
    simulate(plant, &ctl, x0, &cfg).unwrap()
}

fn final_multipliers(run: &Trajectory) -> cilia::Multipliers {
    run.samples.last().unwrap().command.adaptation.unwrap()
}

#[test]
fn a_plant_30_percent_off_is_learnt_in_the_sampled_loop() {
    for damping_model in [DampingModel::Diagonal, DampingModel::FullDrag] {
        let mut model = CiliumParams::nominal();
        model.damping_model = damping_model;
        let path = TipLoop::design(model.length, 0.5).unwrap();
        for factor in [1.3, 0.7] {
            let mut plant = model;
            plant.stiffness = plant.stiffness.map(|k| k * factor);
            let law = PressureLaw::robust(&model);
            let fixed = per_cycle(&run(&plant, &model, law, None), &path);
            let adapted = run(&plant, &model, law, Some(AdaptationConfig::default()));
            let m = final_multipliers(&adapted);
            let adaptive = per_cycle(&adapted, &path);
            let saturated = adapted
                .samples
                .iter()
                .filter(|s| s.command.saturated[1])
                .count() as f64
                / adapted.samples.len() as f64;
            println!(
                "{damping_model:?} x{factor}: fixed {fixed:.4?}\n  adaptive {adaptive:.4?}\n  \
                 {m:?}, tip valve saturated {saturated:.3}"
            );
            // Learnt either way, also from the unsaturated part of a saturating loop.
            for i in 0..2 {
                assert!((m.stiffness[i] / factor - 1.0).abs() < 1e-3, "{m:?}");
                assert!((m.damping[i] - 1.0).abs() < 0.02, "{m:?}");
            }
            if damping_model == DampingModel::FullDrag {
                // With the coupled drag the loop 30% off needs pressures beyond the valves' range
                // for part of the beat (30% stiffer: ~159 kPa of the tip valve's 140 kPa; 30%
                // softer, the weaker spring cannot pull the tip back against the drag fast
                // enough: −59 kPa). Out of reach, whatever the model; the multipliers are still
                // right (above), learnt while the valves were within their limits.
                assert!(saturated > 0.05, "{saturated}");
                continue;
            }
            assert_eq!(saturated, 0.0);
            // The feedback alone leaves a tracking error the adapted feed-forward removes:
            // from the second cycle on, at least ten times smaller.
            for c in 1..6 {
                assert!(
                    (adaptive[c].0 - 1.0).abs() < 0.002,
                    "cycle {c}: {adaptive:?}"
                );
                assert!(
                    adaptive[c].1 < 0.1 * fixed[c].1,
                    "cycle {c}: {adaptive:?} {fixed:?}"
                );
            }
            assert!((adaptive[0].0 - 1.0).abs() < 0.05);
        }
    }
}

#[test]
fn adaptation_alone_recovers_the_loop_without_feedback() {
    // Feed-forward only (no feedback gains): on a plant 30% off the unadapted feed-forward
    // misses the loop by far; the adapted one sweeps it from the second cycle on.
    let model = CiliumParams::nominal();
    let path = TipLoop::design(model.length, 0.5).unwrap();
    let law = PressureLaw::feedforward_pid(&model, 0.0, 0.0, 0.0);
    for (factor, open) in [(1.3, 0.49), (0.7, 2.47)] {
        let mut plant = model;
        plant.stiffness = plant.stiffness.map(|k| k * factor);
        let fixed = per_cycle(&run(&plant, &model, law, None), &path);
        let adaptive = per_cycle(
            &run(&plant, &model, law, Some(AdaptationConfig::default())),
            &path,
        );
        println!("feed-forward only x{factor}: fixed {fixed:.4?}\n  adaptive {adaptive:.4?}");
        assert!((fixed[5].0 - open).abs() < 0.01, "{fixed:?}");
        // The start (a plant at rest under a mismatched command) is the largest excitation of
        // the run and takes a few forgetting times to leave the estimate: within 0.5% of the
        // area from the second cycle, the RMS error within 1% and then 0.3% of the loop's size.
        for c in 1..6 {
            assert!(
                (adaptive[c].0 - 1.0).abs() < 0.005,
                "cycle {c}: {adaptive:?}"
            );
            let limit = if c == 1 { 0.01 } else { 0.003 };
            assert!(adaptive[c].1 < limit, "cycle {c}: {adaptive:?}");
        }
    }
}

#[test]
fn on_a_matched_plant_the_multipliers_stay_near_one() {
    let model = CiliumParams::nominal();
    let adapted = run(
        &model,
        &model,
        PressureLaw::robust(&model),
        Some(AdaptationConfig::default()),
    );
    let m = final_multipliers(&adapted);
    for i in 0..2 {
        assert!((m.stiffness[i] - 1.0).abs() < 1e-3, "{m:?}");
        assert!((m.damping[i] - 1.0).abs() < 0.02, "{m:?}");
    }
}
