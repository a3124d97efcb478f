//! The state estimator against the full model (inertia, RK4 at 50 µs) as the plant: it must
//! track the present curvatures and rates from camera-rate, delayed measurements, absorb a
//! stiffness error through its disturbance state, and refuse what it cannot use.

mod common;

use cilia::estimator::{Estimator, EstimatorError, HISTORY};
use cilia::integrate::{rk4_step, State};
use cilia::{CiliumParams, TrapezoidWave};
use common::Rng;
use nalgebra::Vector2;

const DT: f64 = 5e-5;
const CONTROL: usize = 20; // plant steps per update: 1 kHz

/// Range of each curvature the valves reach quasi-statically (1/m).
fn range(p: &CiliumParams) -> Vector2<f64> {
    Vector2::new(
        p.area[0] * p.pressure_max[0] / p.stiffness[0],
        p.area[1] * p.pressure_max[1] / p.stiffness[1],
    )
}

struct Run {
    /// RMS over the second half of the run of `q̂ − q` and `q̂' − q̇`, per segment.
    q_error: Vector2<f64>,
    qd_error: Vector2<f64>,
    /// RMS of the delayed measurement against the present truth (what a controller without
    /// the estimator would see).
    delayed_error: Vector2<f64>,
    /// RMS of the true rate (scale for `qd_error`).
    qd_scale: Vector2<f64>,
}

/// The plant driven by a 1-s trapezoid; measurements every `frame` updates taken at the frame
/// time and delivered `latency` updates later, with white noise of `noise` (fraction of range).
fn run(
    plant: &CiliumParams,
    estimator: &Estimator,
    frame: usize,
    latency: usize,
    noise: f64,
    seconds: f64,
) -> Run {
    let wave = TrapezoidWave::paper(1.0);
    let mut rng = Rng::new(7);
    let scale = range(plant);
    let mut x = State::default();
    let mut state = estimator
        .start(0.0, &x.q, &Vector2::zeros())
        .expect("start");
    let updates = (seconds / (DT * CONTROL as f64)).round() as usize;
    let mut pending: Vec<(usize, f64, Vector2<f64>)> = Vec::new();
    let (mut sq, mut sqd, mut sdel, mut sscale, mut n) = (
        Vector2::zeros(),
        Vector2::zeros(),
        Vector2::zeros(),
        Vector2::zeros(),
        0.0,
    );
    let mut last_delivered: Option<Vector2<f64>> = None;
    for k in 0..updates {
        let t = k as f64 * DT * CONTROL as f64;
        if k % frame == 0 {
            let noisy = Vector2::new(
                x.q[0] + noise * scale[0] * gauss(&mut rng),
                x.q[1] + noise * scale[1] * gauss(&mut rng),
            );
            pending.push((k + latency, t, noisy));
        }
        let ready = pending.iter().position(|(due, _, _)| *due <= k);
        let measurement = ready.map(|i| {
            let (_, tm, y) = pending.remove(i);
            (tm, y)
        });
        if let Some((_, y)) = measurement {
            last_delivered = Some(y);
        }
        let e = estimator
            .update(&mut state, t, measurement)
            .expect("update");
        if t >= 0.5 * seconds {
            let qd_true = x.qd;
            for i in 0..2 {
                sq[i] += (e.q[i] - x.q[i]).powi(2);
                sqd[i] += (e.qd[i] - qd_true[i]).powi(2);
                sscale[i] += qd_true[i].powi(2);
                if let Some(y) = last_delivered {
                    sdel[i] += (y[i] - x.q[i]).powi(2);
                }
            }
            n += 1.0;
        }
        let p = wave.sample(t);
        estimator.command(&mut state, &p);
        for _ in 0..CONTROL {
            x = rk4_step(plant, &x, &p, DT).unwrap();
        }
    }
    let rms = |s: Vector2<f64>| Vector2::new((s[0] / n).sqrt(), (s[1] / n).sqrt());
    Run {
        q_error: rms(sq),
        qd_error: rms(sqd),
        delayed_error: rms(sdel),
        qd_scale: rms(sscale),
    }
}

fn gauss(rng: &mut Rng) -> f64 {
    // Box–Muller.
    let (u, v) = (rng.uniform().max(1e-300), rng.uniform());
    (-2.0 * u.ln()).sqrt() * (2.0 * core::f64::consts::PI * v).cos()
}

#[test]
fn matched_model_tracks_the_present_from_late_camera_frames() {
    let plant = CiliumParams::nominal();
    let est = Estimator::new(plant);
    let scale = range(&plant);
    // 100 fps, one frame (10 ms) late, noise-free.
    let r = run(&plant, &est, 10, 10, 0.0, 3.0);
    for i in 0..2 {
        // The inertia-free prediction is exact to the model's 25 µs inertial lag.
        assert!(r.q_error[i] < 2e-3 * scale[i], "{i}: {:?}", r.q_error);
        assert!(
            r.qd_error[i] < 0.02 * r.qd_scale[i],
            "{i}: {:?} vs {:?}",
            r.qd_error,
            r.qd_scale
        );
        // A controller fed the late frames directly would be off by far more.
        assert!(
            r.delayed_error[i] > 20.0 * r.q_error[i],
            "{i}: {r:?}",
            r = r.delayed_error
        );
    }
}

#[test]
fn disturbance_state_absorbs_a_stiffness_error() {
    let mut plant = CiliumParams::nominal();
    plant.stiffness[0] *= 1.3;
    plant.stiffness[1] *= 0.7;
    let model = CiliumParams::nominal();
    let scale = range(&model);
    let with_bias = run(&plant, &Estimator::new(model), 4, 4, 0.0, 4.0);
    let mut no_bias = Estimator::new(model);
    no_bias.bias_gain = [0.0; 2];
    let without = run(&plant, &no_bias, 4, 4, 0.0, 4.0);
    for i in 0..2 {
        assert!(
            with_bias.q_error[i] < 0.02 * scale[i],
            "{i}: {:?}",
            with_bias.q_error
        );
        assert!(
            with_bias.q_error[i] < 0.5 * without.q_error[i],
            "{i}: {:?} vs {:?}",
            with_bias.q_error,
            without.q_error
        );
    }
}

#[test]
fn noise_is_attenuated_as_documented() {
    // White noise of 0.5% of the range at 100 fps: the estimate's error stays below the
    // documented pass-through gain (0.58) times the noise plus the noise-free error.
    let plant = CiliumParams::nominal();
    let est = Estimator::new(plant);
    let scale = range(&plant);
    let clean = run(&plant, &est, 10, 10, 0.0, 3.0);
    let noisy = run(&plant, &est, 10, 10, 0.005, 3.0);
    for i in 0..2 {
        let bound = clean.q_error[i] + 0.7 * 0.005 * scale[i];
        assert!(
            noisy.q_error[i] < bound,
            "{i}: {:?} vs {bound}",
            noisy.q_error
        );
        assert!(noisy.q_error[i] > clean.q_error[i], "noise must show");
    }
}

#[test]
fn position_gain_one_reproduces_the_measurement_when_it_is_current() {
    let p = CiliumParams::nominal();
    let mut est = Estimator::new(p);
    est.position_gain = [1.0; 2];
    let mut s = est
        .start(0.0, &Vector2::zeros(), &Vector2::zeros())
        .unwrap();
    let y = Vector2::new(123.0, 45.0);
    let e = est.update(&mut s, 1e-3, Some((1e-3, y))).unwrap();
    assert!((e.q - y).norm() < 1e-12);
    assert_eq!(e.innovation, Some(y)); // at rest with no pressure the prediction stayed at 0
}

#[test]
fn refuses_what_it_cannot_use_and_keeps_its_state() {
    let p = CiliumParams::nominal();
    let est = Estimator::new(p);
    let mut s = est
        .start(0.0, &Vector2::new(10.0, 20.0), &Vector2::zeros())
        .unwrap();
    for k in 1..=HISTORY + 10 {
        est.update(&mut s, k as f64 * 1e-3, None).unwrap();
    }
    let before = s;
    let now = s.time();
    let too_old = est.update(&mut s, now + 1e-3, Some((now - 0.2, Vector2::zeros())));
    assert!(matches!(
        too_old,
        Err(EstimatorError::MeasurementTooOld { .. })
    ));
    assert_eq!(s, before);
    let future = est.update(&mut s, now + 1e-3, Some((now + 2e-3, Vector2::zeros())));
    assert_eq!(future, Err(EstimatorError::MeasurementFromFuture));
    let nan = est.update(&mut s, now + 1e-3, Some((now, Vector2::new(f64::NAN, 0.0))));
    assert_eq!(nan, Err(EstimatorError::NonFiniteInput));
    assert_eq!(
        est.update(&mut s, now - 1.0, None),
        Err(EstimatorError::TimeWentBackwards)
    );
    assert_eq!(
        est.update(&mut s, now + 10.0, None),
        Err(EstimatorError::IntervalTooLong)
    );
    assert_eq!(s, before);
    let mut bad = est;
    bad.position_gain = [0.0, 0.5];
    assert!(matches!(
        bad.start(0.0, &Vector2::zeros(), &Vector2::zeros()),
        Err(EstimatorError::InvalidSettings {
            field: "position_gain",
            ..
        })
    ));
}

#[test]
fn valve_lag_is_predicted_in_closed_form() {
    // Ideal measurements of a plant behind 20-ms valves: the estimator with the same valve model
    // tracks it; without it, its prediction between frames leads the plant.
    let p = CiliumParams::nominal();
    let tau = 0.02;
    let mut lagged = Estimator::new(p);
    lagged.valve_time_constant = tau;
    let ideal = Estimator::new(p);
    let mut errs = [0.0; 2];
    for (j, est) in [lagged, ideal].iter().enumerate() {
        let mut s = est
            .start(0.0, &Vector2::zeros(), &Vector2::zeros())
            .unwrap();
        let mut x = State::default();
        let mut valve = Vector2::zeros();
        let command = Vector2::new(100e3, 100e3);
        let mut err: f64 = 0.0;
        for k in 0..200 {
            let t = k as f64 * 1e-3;
            let m = if k % 40 == 0 { Some((t, x.q)) } else { None };
            let e = est.update(&mut s, t, m).unwrap();
            err = err.max((e.q - x.q).norm());
            est.command(&mut s, &command);
            for _ in 0..CONTROL {
                valve += (command - valve) * (DT / tau);
                x = rk4_step(&p, &x, &valve, DT).unwrap();
            }
        }
        errs[j] = err;
    }
    assert!(errs[0] < 0.1 * errs[1], "{errs:?}");
}
