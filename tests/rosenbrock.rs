//! ROS2 (`rust/rosenbrock.rs`) against RK4 at a small step (an independent, explicit method):
//! second-order convergence, agreement at the valve controller's 1-ms period where RK4 is
//! unstable, exact equilibria, monotone energy decay, typed errors.

use cilia::dynamics::{kinetic_energy, potential_energy, ModelError};
use cilia::integrate::{rk4_step, State, StepError};
use cilia::rosenbrock::ros2_step;
use cilia::{CiliumParams, DampingModel, PressureLaw, TipLoop, TrackingController, TrapezoidWave};
use nalgebra::Vector2;

fn cilia() -> [CiliumParams; 2] {
    let diagonal = CiliumParams::nominal();
    let mut full = diagonal;
    full.damping_model = DampingModel::FullDrag;
    [diagonal, full]
}

/// A smooth pressure ramp-and-wave, zero with zero slope at t = 0 (no start-up transient).
fn smooth_pressure(t: f64) -> Vector2<f64> {
    let w = 2.0 * std::f64::consts::PI * 2.0;
    Vector2::new(
        50e3 * (1.0 - (w * t).cos()),
        60e3 * (1.0 - (0.5 * w * t).cos()),
    )
}

fn rk4_reference(p: &CiliumParams, duration: f64, pressure: impl Fn(f64) -> Vector2<f64>) -> State {
    let n = 200_000;
    let h = duration / n as f64;
    let mut x = State::default();
    for k in 0..n {
        // The midpoint sample: second order in the input, negligible at this step.
        x = rk4_step(p, &x, &pressure((k as f64 + 0.5) * h), h).unwrap();
    }
    x
}

fn ros2_run(
    p: &CiliumParams,
    duration: f64,
    n: usize,
    pressure: impl Fn(f64) -> Vector2<f64>,
) -> State {
    let h = duration / n as f64;
    let mut x = State::default();
    for k in 0..n {
        let t = k as f64 * h;
        x = ros2_step(p, &x, &pressure(t), &pressure(t + h), h).unwrap();
    }
    x
}

#[test]
fn converges_at_second_order_from_the_control_period_down() {
    for p in cilia() {
        let duration = 0.2;
        let reference = rk4_reference(&p, duration, smooth_pressure);
        let scale = reference.q.norm();
        let errors: Vec<f64> = [200, 400, 800, 1600]
            .iter()
            .map(|&n| (ros2_run(&p, duration, n, smooth_pressure).q - reference.q).norm() / scale)
            .collect();
        println!(
            "{:?}: relative errors at h = 1, 0.5, 0.25, 0.125 ms: {errors:?}",
            p.damping_model
        );
        // Measured: 2.20, 2.21, 1.99 (diagonal) and 1.77, 1.98, 2.17 (full drag: the coarsest
        // pair is not yet asymptotic); the finest pair must be second order.
        let orders: Vec<f64> = errors.windows(2).map(|w| (w[0] / w[1]).log2()).collect();
        assert!(
            orders.iter().all(|o| (1.7..2.3).contains(o)),
            "{orders:?} {errors:?}"
        );
        assert!((1.9..2.25).contains(&orders[2]), "{orders:?}");
        // At the 1-ms control period: within 0.1% of the curvature.
        assert!(errors[0] < 1e-3, "{errors:?}");
    }
}

#[test]
fn an_equilibrium_is_a_fixed_point_of_the_step() {
    // At q = K⁻¹ A P, at rest, f = 0: both stages vanish and the step returns the state.
    for p in cilia() {
        let pressure = Vector2::new(60e3, 70e3);
        let q = Vector2::new(
            p.area[0] * pressure[0] / p.stiffness[0],
            p.area[1] * pressure[1] / p.stiffness[1],
        );
        let x = State::at_rest(q);
        for h in [1e-4, 1e-3, 1e-2, 1.0] {
            let next = ros2_step(&p, &x, &pressure, &pressure, h).unwrap();
            assert!((next.q - q).norm() < 1e-12 * q.norm(), "{h}: {next:?}");
            assert!(next.qd.norm() < 1e-9 * q.norm(), "{h}: {next:?}");
        }
    }
}

#[test]
fn energy_decays_monotonically_at_the_control_period_and_beyond() {
    // Unforced from a bent state at rest: a dissipative system, L-stable steps. RK4 explodes at
    // these steps (checked), ROS2 loses energy every step and relaxes to the straight pose.
    for p in cilia() {
        let start = State::at_rest(Vector2::new(300.0, 150.0));
        for h in [1e-3, 5e-3] {
            let rk4 = (0..200).try_fold(start, |x, _| rk4_step(&p, &x, &Vector2::zeros(), h));
            assert!(rk4.is_err(), "RK4 at {h} s should explode");
            let mut x = start;
            let mut energy = potential_energy(&p, &x.q);
            for _ in 0..(2.0 / h) as usize {
                x = ros2_step(&p, &x, &Vector2::zeros(), &Vector2::zeros(), h).unwrap();
                let e = kinetic_energy(&p, &x.q, &x.qd) + potential_energy(&p, &x.q);
                assert!(e <= energy * (1.0 + 1e-12), "{h}: {e} > {energy}");
                energy = e;
            }
            assert!(x.q.norm() < 1e-6 * start.q.norm(), "{h}: {x:?}");
        }
    }
}

#[test]
fn the_paper_open_loop_at_the_control_period_agrees_with_rk4() {
    // The paper's trapezoid (2-s period, ramps included) over one period: ROS2 at 1 ms against
    // RK4 at 5e-5 s, both sampling the wave at their own steps.
    let wave = TrapezoidWave::paper(2.0);
    for p in cilia() {
        let (mut fine, mut coarse) = (State::default(), State::default());
        let mut worst: f64 = 0.0;
        let mut range: f64 = 0.0;
        for k in 0..2000 {
            let t = k as f64 * 1e-3;
            for j in 0..20 {
                let s = t + j as f64 * 5e-5;
                fine = rk4_step(&p, &fine, &wave.sample(s + 2.5e-5), 5e-5).unwrap();
            }
            coarse = ros2_step(&p, &coarse, &wave.sample(t), &wave.sample(t + 1e-3), 1e-3).unwrap();
            worst = worst.max((coarse.q - fine.q).amax());
            range = range.max(fine.q.amax());
        }
        println!(
            "{:?}: largest curvature difference {:.3e} of the range",
            p.damping_model,
            worst / range
        );
        assert!(
            worst < 0.01 * range,
            "{:?}: {worst} of {range}",
            p.damping_model
        );
    }
}

#[test]
fn bad_steps_and_states_are_typed_errors() {
    let p = CiliumParams::nominal();
    let x = State::default();
    let z = Vector2::zeros();
    for h in [0.0, -1e-3, f64::NAN, f64::INFINITY] {
        assert_eq!(ros2_step(&p, &x, &z, &z, h), Err(StepError::InvalidStep));
    }
    let bad = State::at_rest(Vector2::new(f64::NAN, 0.0));
    assert_eq!(
        ros2_step(&p, &bad, &z, &z, 1e-3),
        Err(StepError::Model(ModelError::NonFiniteInput))
    );
    let nan_pressure = Vector2::new(f64::NAN, 0.0);
    assert!(ros2_step(&p, &x, &nan_pressure, &z, 1e-3).is_err());
    assert!(ros2_step(&p, &x, &z, &nan_pressure, 1e-3).is_err());
}

/// The robust law on `p`'s own model tracking the 1-cycle/s design loop, and the state at rest
/// on the loop's phase 0 where the closed loops start.
fn robust_loop(p: &CiliumParams) -> (TipLoop, TrackingController<TipLoop>, State) {
    let path = TipLoop::design(p.length, 1.0).unwrap();
    let law = TrackingController {
        law: PressureLaw::robust(p),
        ..TrackingController::paper(path, *p)
    };
    let x0 = State::at_rest(Vector2::new(1.35 / p.length[0], 0.8 / p.length[1]));
    (path, law, x0)
}

#[test]
fn the_sampled_robust_loop_with_ros2_at_the_control_period_tracks_like_rk4() {
    // The robust law at 1 kHz, the plant advanced by ROS2 in one 1-ms step per update or by RK4
    // in twenty 5e-5-s steps: the curvatures agree within 0.2% of their range over 2 s (the
    // loop from rest at its phase 0, so the start-up transient is included).
    use cilia::Controller;
    for p in cilia() {
        let (_, law, x0) = robust_loop(&p);
        let (mut a, mut b) = (x0, x0);
        let mut ma = law.start(0.0, &a.q, &a.qd).unwrap();
        let mut mb = law.start(0.0, &b.q, &b.qd).unwrap();
        let (mut worst, mut range): (f64, f64) = (0.0, 0.0);
        for k in 0..2000 {
            let t = k as f64 * 1e-3;
            let pa = law.update(&mut ma, t, &a.q, &a.qd).unwrap().pressure;
            a = ros2_step(&p, &a, &pa, &pa, 1e-3).unwrap();
            let pb = law.update(&mut mb, t, &b.q, &b.qd).unwrap().pressure;
            for _ in 0..20 {
                b = rk4_step(&p, &b, &pb, 5e-5).unwrap();
            }
            worst = worst.max((a.q - b.q).amax());
            range = range.max(b.q.amax());
        }
        println!(
            "{:?}: closed loop, largest difference {:.2e} of the range",
            p.damping_model,
            worst / range
        );
        assert!(
            worst < 2e-3 * range,
            "{:?}: {worst} of {range}",
            p.damping_model
        );
    }
}

#[test]
fn simulate_with_ros2_at_the_control_period_gives_rk4s_metrics() {
    // `simulate` with Integrator::Ros2, one 1-ms step per controller update, against RK4 at
    // 5e-5 s (twenty steps per update): the robust law's last-cycle area and tracking error
    // agree to 0.1% of the area and 1% of the RMS error; 20× fewer plant steps.
    use cilia::simulate::{simulate, ControlTiming, Integrator, SimulationConfig};
    for p in cilia() {
        let (path, law, x0) = robust_loop(&p);
        let mut rk4 = SimulationConfig::new(5e-5, 3.0);
        rk4.control = ControlTiming::Sampled(20);
        rk4.record_every = 20;
        let mut ros2 = SimulationConfig::new(1e-3, 3.0);
        ros2.integrator = Integrator::Ros2;
        let a = simulate(&p, &law, x0, &rk4)
            .unwrap()
            .metrics(1.0, Some(path.area()), 0.05);
        let b = simulate(&p, &law, x0, &ros2)
            .unwrap()
            .metrics(1.0, Some(path.area()), 0.05);
        let (ra, rb) = (a.area_ratio.unwrap(), b.area_ratio.unwrap());
        let (ea, eb) = (a.tracking_rms.unwrap(), b.tracking_rms.unwrap());
        println!(
            "{:?}: area {ra:.6} vs {rb:.6}, RMS {ea:.3e} vs {eb:.3e} m",
            p.damping_model
        );
        assert!((ra - rb).abs() < 1e-3, "{ra} vs {rb}");
        // Within 1% of the RMS error, or 0.01% of the loop's size where the error itself is
        // that small (measured: diagonal 2.3e-6 vs 2.4e-6 m, 3e-5 of the size; full drag 0.3%).
        let size = 2.0 * (path.area().abs() / std::f64::consts::PI).sqrt();
        let tolerance = (0.01 * ea).max(1e-4 * size);
        assert!((ea - eb).abs() < tolerance, "{ea} vs {eb} of {size}");
        // The same step with RK4 is refused before it runs, with the step that would work.
        let mut explicit = ros2;
        explicit.integrator = Integrator::Rk4;
        let err = simulate(&p, &law, x0, &explicit).unwrap_err();
        assert!(matches!(
            err.kind,
            cilia::simulate::SimulationErrorKind::StepTooLarge { .. }
        ));
    }
}

#[test]
fn ros2_refuses_continuous_control_and_valve_lag_by_name() {
    use cilia::simulate::{
        simulate, ControlTiming, Integrator, SimulationConfig, SimulationErrorKind,
    };
    use cilia::{TipLoop, TrackingController};
    let p = CiliumParams::nominal();
    let law = TrackingController::paper(TipLoop::design(p.length, 1.0).unwrap(), p);
    let mut continuous = SimulationConfig::new(1e-3, 1.0);
    continuous.integrator = Integrator::Ros2;
    continuous.control = ControlTiming::Continuous;
    let mut lagged = SimulationConfig::new(1e-3, 1.0);
    lagged.integrator = Integrator::Ros2;
    lagged.valve_time_constant = 0.01;
    for cfg in [continuous, lagged] {
        let err = simulate(&p, &law, State::default(), &cfg).unwrap_err();
        match err.kind {
            SimulationErrorKind::InvalidConfig { field, requirement } => {
                assert_eq!(field, "integrator");
                assert!(
                    requirement.contains("valve_time_constant = 0"),
                    "{requirement}"
                );
            }
            other => panic!("{other:?}"),
        }
    }
}
