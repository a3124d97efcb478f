//! The two-stage controller (DESIGN.md §6): the corrected CLIK reference (eq. 4) and pressure
//! laws (eq. 5 corrected; feed-forward + PID) on matched and mismatched plants.

use cilia::control::saturate;
use cilia::integrate::State;
use cilia::reference::{clik_advance, clik_rates, clik_start, ClikConfig};
use cilia::simulate::{simulate, ControlTiming, SimulationConfig, SimulationErrorKind};
use cilia::trajectory::{FourierCurve, LoopShape, TipPath};
use cilia::{CiliumParams, ControlError, Controller, PressureLaw, TipLoop, TrackingController};
use nalgebra::Vector2;

fn plant() -> CiliumParams {
    CiliumParams::nominal()
}

/// Curvatures of the design loop at phase 0 (θ1 = 1.35, θ2 = 0.8).
fn design_start(p: &CiliumParams) -> Vector2<f64> {
    Vector2::new(1.35 / p.length[0], 0.8 / p.length[1])
}

#[test]
fn clik_tip_error_decays_at_rate_kappa() {
    let p = plant();
    let path = TipLoop::design(p.length, 0.5).unwrap();
    let cfg = ClikConfig::default();
    let q0 = design_start(&p) + Vector2::new(0.15 / p.length[0], -0.1 / p.length[1]);
    let (mut state, r0) = clik_start(&p.length, &cfg, &path, 0.0, &q0);
    let e0 = (path.position(0.0) - r0.tip()).norm();
    let dt = 1e-4;
    for k in 1..=3000 {
        let t = k as f64 * dt;
        let r = clik_advance(&p.length, &cfg, &path, &mut state, t).unwrap();
        if k % 1000 == 0 {
            let ratio = (path.position(t) - r.tip()).norm() / e0;
            let want = (-cfg.kappa * t).exp();
            assert!(
                (ratio / want - 1.0).abs() < 0.01,
                "t = {t}: e/e0 = {ratio}, e^(-κt) = {want}"
            );
        }
    }
}

#[test]
fn printed_eq4_sign_diverges() {
    // With the paper's sign, q̄' = J⁻¹[x̄' − κ(x̄ − h)], the tip error grows as e^{κt}.
    let p = plant();
    let path = TipLoop::design(p.length, 0.5).unwrap();
    let cfg = ClikConfig {
        kappa: -10.0,
        ..ClikConfig::default()
    };
    let q0 = design_start(&p) + Vector2::new(0.01 / p.length[0], 0.0);
    let (mut state, r0) = clik_start(&p.length, &cfg, &path, 0.0, &q0);
    let e0 = (path.position(0.0) - r0.tip()).norm();
    let mut last = 0.0;
    for k in 1..=1000 {
        let t = k as f64 * 1e-4;
        last = clik_advance(&p.length, &cfg, &path, &mut state, t)
            .map(|r| (path.position(t) - r.tip()).norm())
            .unwrap();
    }
    assert!(
        last > 2.0 * e0,
        "printed sign should amplify the error: {e0} -> {last}"
    );
}

fn check_acceleration_is_derivative_of_rate<P: TipPath>(
    path: &P,
    l: &[f64; 2],
    q: Vector2<f64>,
    t: f64,
) -> f64 {
    let cfg = ClikConfig::default();
    let r = clik_rates(l, &cfg, path, t, &q);
    // Total time derivative of q̄'(q̄(t), t) along the flow q̄' by central differences.
    let h = 1e-6;
    let plus = clik_rates(
        l,
        &cfg,
        path,
        t + h,
        &(q + r.qd * h + r.qdd * (0.5 * h * h)),
    );
    let minus = clik_rates(
        l,
        &cfg,
        path,
        t - h,
        &(q - r.qd * h + r.qdd * (0.5 * h * h)),
    );
    let fd = (plus.qd - minus.qd) / (2.0 * h);
    (fd - r.qdd).norm() / r.qdd.norm().max(1e-300)
}

#[test]
fn reference_acceleration_matches_finite_differences_of_the_rate() {
    let p = plant();
    let path = TipLoop::design(p.length, 1.0).unwrap();
    // On and off the path, away from singularities (λ = 0).
    for (k, dq) in [(0.0, 0.0), (0.1, -0.05), (-0.2, 0.3)]
        .into_iter()
        .enumerate()
    {
        let q = design_start(&p) + Vector2::new(dq.0 / p.length[0], dq.1 / p.length[1]);
        let e = check_acceleration_is_derivative_of_rate(&path, &p.length, q, 0.1 * k as f64);
        assert!(e < 1e-6, "relative error {e}");
    }
    // Inside the damped band near the straight pose, where the damping changes with q̄.
    let l = p.length;
    for q in [
        Vector2::new(20.0, -10.0),
        Vector2::new(5.0, 3.0),
        Vector2::new(-40.0, 15.0),
    ] {
        let cfg = ClikConfig::default();
        let r = clik_rates(&l, &cfg, &path, 0.0, &q);
        assert!(r.damping > 0.0, "expected damped least squares at {q:?}");
        let e = check_acceleration_is_derivative_of_rate(&path, &l, q, 0.0);
        assert!(e < 1e-5, "relative error {e} in the damped band at {q:?}");
    }
}

#[test]
fn reference_through_the_straight_pose_stays_finite() {
    let p = plant();
    let l = p.length;
    // A Cartesian loop through the straight-up tip (0, L1 + L2), where J_tip is singular.
    let total = l[0] + l[1];
    let r = 1e-3;
    let curve = FourierCurve::ellipse([r, total - 0.2e-3], [-r, 0.0], [0.0, 0.2e-3]);
    let path = TipLoop::new(LoopShape::Cartesian(curve), 1.0, 0.0).unwrap();
    let cfg = ClikConfig::default();
    let (mut state, start) = clik_start(&l, &cfg, &path, 0.0, &Vector2::zeros());
    assert!(start.condition().is_infinite() && start.damping > 0.0);
    let mut min_damping_seen = f64::INFINITY;
    for k in 1..=30_000 {
        let r = clik_advance(&l, &cfg, &path, &mut state, k as f64 * 1e-4).unwrap();
        assert!(r
            .q
            .iter()
            .chain(r.qd.iter())
            .chain(r.qdd.iter())
            .all(|v| v.is_finite()));
        min_damping_seen = min_damping_seen.min(r.damping);
    }
    assert!(
        min_damping_seen == 0.0,
        "damping must switch off away from the singularity"
    );
}

/// Loop size used for error tolerances: the diameter of a disc of the loop's area.
fn loop_size(path: &TipLoop) -> f64 {
    2.0 * (path.area().abs() / core::f64::consts::PI).sqrt()
}

fn run_tracking(
    frequency: f64,
    ratio: f64,
    law: PressureLaw,
    timing: ControlTiming,
    dt: f64,
    cycles: f64,
) -> (TipLoop, cilia::simulate::Trajectory) {
    let p = plant();
    let path = TipLoop::design(p.length, frequency)
        .unwrap()
        .with_area_ratio(ratio)
        .unwrap();
    let mut controller = TrackingController::paper(path, p);
    controller.law = law;
    let mut cfg = SimulationConfig::new(dt, cycles / frequency);
    cfg.control = timing;
    cfg.record_every = (2e-3 / dt).round() as usize;
    let run = simulate(&p, &controller, State::at_rest(design_start(&p)), &cfg).unwrap();
    (path, run)
}

#[test]
fn paper_controller_tracks_on_a_matched_plant_in_continuous_time() {
    for (f, ratio) in [(0.1, 1.0), (0.5, 1.0), (1.0, 1.0), (1.0, 1.1)] {
        // The low-level error's slow pole is −1.01 1/s: leave 6 s for the start-up transient.
        let cycles = (6.0_f64 * f).max(2.0);
        let (path, run) = run_tracking(
            f,
            ratio,
            PressureLaw::paper(),
            ControlTiming::Continuous,
            1e-4,
            cycles,
        );
        let m = run.metrics(path.period(), Some(path.area()), 0.01 * loop_size(&path));
        let size = loop_size(&path);
        let rms = m.tracking_rms.unwrap();
        assert!(
            m.tracking_max.unwrap() < 0.01 * size,
            "f = {f}: max error {} of {size}",
            m.tracking_max.unwrap()
        );
        let area_ratio = m.area_ratio.unwrap();
        assert!(
            (area_ratio - 1.0).abs() < 0.02,
            "f = {f}, ratio {ratio}: swept area ratio {area_ratio}"
        );
        assert_eq!(m.saturation_fraction, [0.0, 0.0], "f = {f}: saturated");
        let p = plant();
        for i in 0..2 {
            assert!(m.peak_pressure[i] < p.pressure_max[i]);
        }
        assert!(rms < 0.005 * size);
    }
}

#[test]
fn feedforward_pid_tracks_on_a_matched_plant_at_one_kilohertz() {
    let p = plant();
    for f in [0.1, 1.0] {
        let law = PressureLaw::feedforward_pid(&p, 2.0, 5.0, 0.0);
        let (path, run) = run_tracking(f, 1.0, law, ControlTiming::Sampled(20), 5e-5, 2.0);
        let m = run.metrics(path.period(), Some(path.area()), 0.01 * loop_size(&path));
        assert!(
            m.tracking_max.unwrap() < 0.01 * loop_size(&path),
            "f = {f}: {:?}",
            m.tracking_max
        );
        assert!((m.area_ratio.unwrap() - 1.0).abs() < 0.02);
    }
}

#[test]
fn paper_controller_loses_authority_when_sampled_at_one_kilohertz() {
    // The computed-torque law steers only through M v; a held pressure realizes a fraction
    // M/(D h) of the commanded acceleration when the sample time h ≫ M/D ≈ 25 µs. Pins the
    // finding reported in DESIGN.md §6's "weak point".
    let (path, run) = run_tracking(
        0.5,
        1.0,
        PressureLaw::paper(),
        ControlTiming::Sampled(20),
        5e-5,
        3.0,
    );
    let m = run.metrics(path.period(), Some(path.area()), 0.0);
    assert!(m.area_ratio.unwrap() < 0.5, "area ratio {:?}", m.area_ratio);
}

#[test]
fn overestimated_damping_destabilizes_the_paper_controller() {
    // Eq. (5) cancels D with the measured q̇: with D̂ = 1.3 D the closed loop has negative
    // damping (D̂ − D)/M ≈ 1e4 1/s (DESIGN.md §6).
    let p = plant();
    let mut model = p;
    for i in 0..2 {
        for k in 0..3 {
            model.damping[i][k] *= 1.3;
        }
    }
    let path = TipLoop::design(p.length, 0.5).unwrap();
    let mut cfg = SimulationConfig::new(1e-5, 1.0);
    cfg.control = ControlTiming::Continuous;
    cfg.record_every = 100;
    // With real valves the instability is caught by saturation: the loop is lost.
    let controller = TrackingController::paper(path, model);
    let run = simulate(&p, &controller, State::at_rest(design_start(&p)), &cfg)
        .expect("bounded by the valves");
    let m = run.metrics(path.period(), Some(path.area()), 0.0);
    assert!(
        m.saturation_fraction.iter().all(|&f| f > 0.5),
        "saturation {:?}",
        m.saturation_fraction
    );
    assert!(m.tracking_max.unwrap() > 0.1 * loop_size(&path));
    // With unbounded valves it diverges, and the simulator says the closed loop itself is
    // unstable instead of returning NaNs.
    let mut unbounded = model;
    unbounded.pressure_min = [-1e12; 2];
    unbounded.pressure_max = [1e12; 2];
    let controller = TrackingController::paper(path, unbounded);
    match simulate(&p, &controller, State::at_rest(design_start(&p)), &cfg) {
        Ok(_) => panic!("expected divergence"),
        Err(e) => match e.kind {
            SimulationErrorKind::Diverged { limit: Some(l), .. } => {
                assert!(l.has_growing_mode, "growing mode not detected");
                assert!(!e.partial.samples.is_empty());
                assert!(e.partial.samples.iter().all(|s| s.state.is_finite()));
            }
            SimulationErrorKind::StepTooLarge { limit, .. } => assert!(limit.has_growing_mode),
            other => panic!("unexpected {other:?}"),
        },
    }
    // An underestimate adds damping instead and stays stable.
    let mut model = p;
    model.damping[0][0] *= 0.7;
    model.damping[1][0] *= 0.7;
    let controller = TrackingController::paper(path, model);
    let run = simulate(&p, &controller, State::at_rest(design_start(&p)), &cfg).expect("stable");
    assert!(run.samples.iter().all(|s| s.state.is_finite()));
}

#[test]
fn saturation_is_applied_and_reported() {
    let mut p = plant();
    let (out, sat) = saturate(&p, &Vector2::new(-5.0, 1e6));
    assert_eq!(out, Vector2::new(0.0, p.pressure_max[1]));
    assert_eq!(sat, [true, true]);
    // A valve limit below what the loop needs: saturation is reported, pressure never exceeds it.
    p.pressure_max = [70e3, 140e3];
    let path = TipLoop::design(p.length, 0.5).unwrap();
    let controller = TrackingController::paper(path, p);
    let mut cfg = SimulationConfig::new(1e-4, 2.0);
    cfg.control = ControlTiming::Continuous;
    let run = simulate(&p, &controller, State::at_rest(design_start(&p)), &cfg).unwrap();
    let m = run.metrics(2.0, Some(path.area()), 0.0);
    assert!(
        m.saturation_fraction[0] > 0.1 && m.saturation_fraction[1] == 0.0,
        "{:?}",
        m.saturation_fraction
    );
    assert!(run.samples.iter().all(|s| s.pressure[0] <= 70e3));
}

#[test]
fn controller_errors_leave_its_memory_untouched() {
    let p = plant();
    let path = TipLoop::design(p.length, 0.5).unwrap();
    let c = TrackingController::paper(path, p);
    let q = design_start(&p);
    let mut s = c.start(0.0, &q, &Vector2::zeros()).unwrap();
    c.update(&mut s, 1e-3, &q, &Vector2::zeros()).unwrap();
    let before = s;
    assert_eq!(
        c.update(
            &mut s,
            2e-3,
            &Vector2::new(f64::NAN, 0.0),
            &Vector2::zeros()
        ),
        Err(ControlError::NonFiniteMeasurement)
    );
    assert!(matches!(
        c.update(&mut s, 0.0, &q, &Vector2::zeros()),
        Err(ControlError::Reference(_))
    ));
    assert!(matches!(
        c.update(&mut s, 1e9, &q, &Vector2::zeros()),
        Err(ControlError::Reference(_))
    ));
    assert_eq!(s, before);
}

#[test]
fn a_gap_in_the_update_times_is_bounded_and_names_the_remedy() {
    let p = plant();
    let path = TipLoop::design(p.length, 0.5).unwrap();
    let ctl = TrackingController::paper(path, p);
    let q = design_start(&p);
    let mut state = ctl.start(0.0, &q, &Vector2::zeros()).unwrap();
    ctl.update(&mut state, 0.001, &q, &Vector2::zeros())
        .unwrap();
    // A 1-s pause: refused at once (no 500 sub-steps), the memory kept, the remedy named.
    let before = state;
    let e = ctl
        .update(&mut state, 1.001, &q, &Vector2::zeros())
        .unwrap_err();
    assert_eq!(state, before);
    match e {
        ControlError::Reference(cilia::reference::ReferenceError::StepTooLong {
            interval,
            limit,
        }) => {
            assert!((interval - 1.0).abs() < 1e-12);
            assert_eq!(limit, ClikConfig::default().max_interval());
            assert!((limit - 0.128).abs() < 1e-12);
        }
        other => panic!("unexpected {other:?}"),
    }
    assert!(e
        .to_string()
        .contains("restart the controller at the measured state"));
    // The remedy works: restarted at the measured state, the next update succeeds.
    let mut state = ctl.start(1.001, &q, &Vector2::zeros()).unwrap();
    assert!(ctl.update(&mut state, 1.002, &q, &Vector2::zeros()).is_ok());
}
