//! The recording simulator: step-size diagnosis, partial records, valve dynamics, batch runs.

use cilia::integrate::{stable_step, State};
use cilia::simulate::{
    simulate, simulate_batch, simulate_batch_measured, ControlTiming, SimulationConfig,
    SimulationErrorKind,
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
            SimulationErrorKind::StepTooLarge { dt, limit, .. } => {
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
    // The measured batch keeps what the measure makes of the same records, nothing else; a
    // failed run keeps its kind without its partial record.
    let measure = |_: &TrapezoidWave, tr: &cilia::simulate::Trajectory| tr.metrics(0.5, None, 0.0);
    let cancel = std::sync::atomic::AtomicBool::new(false);
    let measured = simulate_batch_measured(&jobs, &cfg, &cancel, measure);
    for (m, b) in measured.iter().zip(&batch) {
        assert_eq!(
            *m.as_ref().unwrap(),
            b.as_ref().unwrap().metrics(0.5, None, 0.0)
        );
    }
    let mut broken = jobs[0];
    broken.0.stiffness[0] = -1.0;
    let failed = simulate_batch_measured(&[broken], &cfg, &cancel, measure);
    let e = failed[0].as_ref().unwrap_err();
    assert!(matches!(e.kind, SimulationErrorKind::InvalidParams(_)));
    assert!(e.partial.samples.is_empty());
}

#[test]
fn a_step_unstable_later_in_the_run_is_caught_along_it() {
    // Issue 11: the default cilium, robust law at 1 kHz, dt = 1e-4 s from the loop's start.
    // The step is stable at t = 0 but not where the loop goes (limit 6.8e-5 s); without the
    // check along the run this returned an area ratio of 1.27 and q2 down to -312 1/m.
    use cilia::{PressureLaw, TipLoop, TrackingController};
    let p = plant();
    let path = TipLoop::design(p.length, 0.5).unwrap();
    let ctl = TrackingController {
        law: PressureLaw::robust(&p),
        ..TrackingController::paper(path, p)
    };
    let x0 = State::at_rest(Vector2::new(1.35 / p.length[0], 0.8 / p.length[1]));
    let run = |dt: f64| {
        let mut cfg = SimulationConfig::new(dt, 10.0);
        cfg.control = ControlTiming::Sampled((1e-3 / dt).round() as usize);
        cfg.record_every = cfg.steps() / 1000;
        simulate(&p, &ctl, x0, &cfg)
    };
    let e = run(1e-4).unwrap_err();
    match e.kind {
        SimulationErrorKind::StepTooLarge { time, dt, limit } => {
            assert!(time > 0.0, "caught only at the start");
            assert_eq!(dt, 1e-4);
            assert!((6.0e-5..7.5e-5).contains(&limit.boundary), "{limit:?}");
        }
        other => panic!("unexpected {other:?}"),
    }
    assert!(e.to_string().contains("at the state reached at t ="));
    // The check does not fire where the step is stable: at 5e-5 s the loop is tracked.
    let tr = run(5e-5).unwrap();
    let m = tr.metrics(2.0, Some(path.area()), 0.0);
    assert!((m.area_ratio.unwrap() - 1.0).abs() < 1e-3, "{m:?}");
}

#[test]
fn a_record_beyond_the_memory_budget_is_refused_before_it_starts() {
    let p = plant();
    // 50 000 s at the default step, recorded every step: 1e9 samples, 240 GB.
    let cfg = SimulationConfig::new(5e-5, 50_000.0);
    let e = simulate(&p, &TrapezoidWave::paper(8.0), State::default(), &cfg).unwrap_err();
    match e.kind {
        SimulationErrorKind::RecordTooLarge {
            samples, budget, ..
        } => {
            assert_eq!(samples, 1_000_000_002);
            assert_eq!(budget, cilia::simulate::DEFAULT_MEMORY_BUDGET);
        }
        other => panic!("unexpected {other:?}"),
    }
    assert!(e.to_string().contains("record less often"));
    // The same run recorded every 10 s fits (and is not run here: only sized).
    let mut small = SimulationConfig::new(5e-5, 50_000.0);
    small.record_every = 200_000;
    assert_eq!(small.recorded_samples(), 5002);
    assert!(small.record_bytes() < 1e-5 * cfg.record_bytes());
}

#[test]
fn a_cancelled_batch_stops_every_run_promptly() {
    use std::sync::atomic::{AtomicBool, Ordering};
    let p = plant();
    let wave = TrapezoidWave::paper(8.0);
    let jobs: Vec<_> = (0..4).map(|_| (p, wave, State::default())).collect();
    let mut cfg = SimulationConfig::new(5e-5, 1000.0); // 2e7 steps per run: minutes
    cfg.record_every = 20_000;
    let cancel = AtomicBool::new(true);
    let results = cilia::simulate::simulate_batch_cancellable(&jobs, &cfg, &cancel);
    cancel.store(false, Ordering::Relaxed);
    assert_eq!(results.len(), 4);
    for r in results {
        match r.unwrap_err().kind {
            SimulationErrorKind::Cancelled { time } => {
                assert!(time <= cilia::simulate::OBSERVE_EVERY as f64 * 5e-5)
            }
            other => panic!("unexpected {other:?}"),
        }
    }
}
