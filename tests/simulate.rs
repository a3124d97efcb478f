//! The recording simulator: step-size diagnosis, partial records, valve dynamics, batch runs.

use cilia::integrate::{stable_step, State};
use cilia::simulate::{
    simulate, simulate_batch, ControlTiming, SimulationConfig, SimulationErrorKind,
};
use cilia::{CiliumParams, DampingModel, TrapezoidWave};
use nalgebra::Vector2;

fn plant() -> CiliumParams {
    CiliumParams::nominal()
}

#[test]
fn too_large_a_step_is_diagnosed_and_the_suggestion_works() {
    let p = plant();
    let wave = TrapezoidWave::paper(8.0);
    let cfg = SimulationConfig::new(2e-4, 1.0);
    let limit = match simulate(&p, &wave, State::default(), &cfg) {
        Err(e) => match e.kind {
            SimulationErrorKind::StepTooLarge { dt, limit } => {
                assert_eq!(dt, 2e-4);
                assert!(!limit.has_growing_mode);
                let msg = e.to_string();
                assert!(msg.contains("use dt <="), "{msg}");
                limit
            }
            other => panic!("unexpected {other:?}"),
        },
        Ok(_) => panic!("dt = 2e-4 should be beyond RK4's limit for the default cilium"),
    };
    // The limit is real: just above it RK4 blows up, at the recommendation it is fine.
    let mut x = State::at_rest(Vector2::new(1e-3, 1e-3));
    let mut blew_up = false;
    for _ in 0..2000 {
        match cilia::integrate::rk4_step(&p, &x, &Vector2::zeros(), 1.1 * limit.boundary) {
            Ok(n) if n.q.norm() < 1e6 => x = n,
            _ => {
                blew_up = true;
                break;
            }
        }
    }
    assert!(
        blew_up || x.q.norm() > 1.0,
        "1.1× the boundary should be unstable: {:?}",
        x.q
    );
    let ok = SimulationConfig::new(limit.recommended, 1.0);
    let run = simulate(&p, &wave, State::default(), &ok).expect("recommended step is stable");
    assert!(run.samples.iter().all(|s| s.state.is_finite()));
}

#[test]
fn full_drag_plant_is_less_stiff_than_the_diagonal_model() {
    // The coupled drag matches the coupled mass matrix; the diagonal model does not, which is
    // what makes the paper's model stiff (DESIGN.md §4–5).
    let diag = plant();
    let mut full = diag;
    full.damping_model = DampingModel::FullDrag;
    let x = State::default();
    let a = stable_step(&diag, &x, &Vector2::zeros()).unwrap();
    let b = stable_step(&full, &x, &Vector2::zeros()).unwrap();
    assert!(
        b.boundary > 3.0 * a.boundary,
        "{} vs {}",
        b.boundary,
        a.boundary
    );
}

#[test]
fn records_have_the_requested_spacing() {
    let p = plant();
    let mut cfg = SimulationConfig::new(5e-5, 0.5);
    cfg.record_every = 100;
    let run = simulate(&p, &TrapezoidWave::paper(8.0), State::default(), &cfg).unwrap();
    assert_eq!(run.samples.len(), 101);
    assert!((run.samples[1].t - 5e-3).abs() < 1e-15);
    assert!((run.samples.last().unwrap().t - 0.5).abs() < 1e-12);
}

#[test]
fn valve_lag_is_first_order() {
    let p = plant();
    let mut wave = TrapezoidWave::paper(100.0);
    wave.rise = 0.0;
    wave.hold = 0.99;
    let mut cfg = SimulationConfig::new(5e-5, 0.2);
    cfg.valve_time_constant = 0.02;
    cfg.control = ControlTiming::Sampled(2);
    let run = simulate(&p, &wave, State::default(), &cfg).unwrap();
    for s in run.samples.iter().filter(|s| s.t > 0.0) {
        let want = 120e3 * (1.0 - (-s.t / 0.02).exp());
        assert!(
            (s.pressure[0] - want).abs() < 1e-3 * 120e3,
            "t = {}: {} vs {want}",
            s.t,
            s.pressure[0]
        );
    }
}

#[test]
fn bad_settings_name_the_field() {
    let p = plant();
    let w = TrapezoidWave::paper(8.0);
    let kind = |cfg: SimulationConfig| {
        simulate(&p, &w, State::default(), &cfg)
            .map(|_| ())
            .unwrap_err()
            .kind
    };
    assert!(matches!(
        kind(SimulationConfig::new(-1.0, 1.0)),
        SimulationErrorKind::InvalidConfig { field: "dt", .. }
    ));
    assert!(matches!(
        kind(SimulationConfig::new(1e-4, f64::NAN)),
        SimulationErrorKind::InvalidConfig {
            field: "duration",
            ..
        }
    ));
    let mut c = SimulationConfig::new(5e-5, 1.0);
    c.control = ControlTiming::Sampled(0);
    assert!(matches!(kind(c), SimulationErrorKind::InvalidConfig { .. }));
    let mut bad = p;
    bad.length[0] = -1.0;
    let e = simulate(
        &bad,
        &w,
        State::default(),
        &SimulationConfig::new(5e-5, 1.0),
    )
    .map(|_| ())
    .unwrap_err();
    assert!(
        matches!(e.kind, SimulationErrorKind::InvalidParams(pe) if pe.field == "length" && pe.index == Some(0))
    );
    let nan = State::at_rest(Vector2::new(f64::NAN, 0.0));
    let e = simulate(&p, &w, nan, &SimulationConfig::new(5e-5, 1.0))
        .map(|_| ())
        .unwrap_err();
    assert_eq!(e.kind, SimulationErrorKind::NonFiniteInitialState);
}

#[test]
fn batch_runs_equal_single_runs() {
    let mut jobs = Vec::new();
    for k in 0..6 {
        let mut p = plant();
        p.stiffness[0] *= 1.0 + 0.05 * k as f64;
        jobs.push((p, TrapezoidWave::paper(2.0), State::default()));
    }
    let mut cfg = SimulationConfig::new(5e-5, 1.0);
    cfg.record_every = 50;
    let batch = simulate_batch(&jobs, &cfg);
    for ((p, w, x0), b) in jobs.iter().zip(&batch) {
        let single = simulate(p, w, *x0, &cfg).unwrap();
        assert_eq!(&single, b.as_ref().unwrap());
    }
}
