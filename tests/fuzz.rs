//! Fuzzing the per-step core (issue 11): `rk4_step`, one controller update and the reference
//! generator, fed arbitrary numbers (huge, tiny, negative, NaN, infinite), either succeed with
//! finite, in-range output or return a typed error: never NaN, never a panic.
//!
//! CI runs proptest's default case count (256 per property); the fuzz run of
//! `benches/README.md` sets `PROPTEST_CASES=1000000` (`cargo test --release --test fuzz`).

use cilia::integrate::{is_sane, rk4_step, State};
use cilia::reference::{clik_advance, clik_start, ClikConfig, ReferenceError};
use cilia::{CiliumParams, ControlError, Controller, PressureLaw, TipLoop, TrackingController};
use nalgebra::Vector2;
use proptest::prelude::*;

/// Any f64 a caller might pass: ordinary magnitudes, extreme ones and non-finite values.
fn any_number() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => -1e4..1e4f64,
        2 => -1e3..1e3f64,
        1 => prop::num::f64::ANY,
        1 => Just(f64::NAN),
        1 => Just(f64::INFINITY),
        1 => Just(-f64::INFINITY),
        1 => Just(0.0),
        1 => Just(1e300),
        1 => Just(-1e-300),
    ]
}

fn step_size() -> impl Strategy<Value = f64> {
    prop_oneof![
        4 => 1e-7..2e-4f64,
        1 => -1.0..1.0f64,
        1 => 1.0..1e4f64,
        1 => prop::num::f64::ANY,
        1 => Just(0.0),
        1 => Just(f64::NAN),
    ]
}

fn controllers() -> [TrackingController<TipLoop>; 3] {
    let model = CiliumParams::nominal();
    let path = TipLoop::design(model.length, 0.5).unwrap();
    let paper = TrackingController::paper(path, model);
    let robust = TrackingController {
        law: PressureLaw::robust(&model),
        ..paper
    };
    let adaptive = TrackingController {
        adaptation: Some(cilia::AdaptationConfig::default()),
        ..robust
    };
    [paper, robust, adaptive]
}

proptest! {
    #[test]
    fn rk4_step_is_finite_or_a_typed_error(
        q in (any_number(), any_number()),
        qd in (any_number(), any_number()),
        p in (any_number(), any_number()),
        dt in step_size(),
    ) {
        let params = CiliumParams::nominal();
        let x = State { q: Vector2::new(q.0, q.1), qd: Vector2::new(qd.0, qd.1) };
        let pressure = Vector2::new(p.0, p.1);
        if let Ok(next) = rk4_step(&params, &x, &pressure, dt) {
            prop_assert!(is_sane(&next, &params.length), "{next:?} from {x:?}, {pressure:?}, {dt}");
            prop_assert!(dt.is_finite() && dt > 0.0);
        }
    }

    #[test]
    fn controller_updates_are_finite_and_within_the_valve_limits(
        law in 0usize..3,
        start in (any_number(), any_number(), any_number(), any_number()),
        steps in prop::collection::vec(
            (step_size(), any_number(), any_number(), any_number(), any_number()), 1..8),
    ) {
        let ctl = &controllers()[law];
        let q0 = Vector2::new(start.0, start.1);
        let qd0 = Vector2::new(start.2, start.3);
        let Ok(mut state) = ctl.start(0.0, &q0, &qd0) else {
            prop_assert!(!(q0.iter().chain(qd0.iter()).all(|v| v.is_finite())));
            return Ok(());
        };
        let mut t = 0.0;
        for (dt, q1, q2, qd1, qd2) in steps {
            t += dt;
            let before = state;
            match ctl.update(&mut state, t, &Vector2::new(q1, q2), &Vector2::new(qd1, qd2)) {
                Ok(out) => {
                    for i in 0..2 {
                        prop_assert!(out.pressure[i].is_finite());
                        prop_assert!(out.pressure[i] >= ctl.model.pressure_min[i]);
                        prop_assert!(out.pressure[i] <= ctl.model.pressure_max[i]);
                    }
                    let r = out.reference.unwrap();
                    prop_assert!(r.q.iter().chain(r.qd.iter()).chain(r.qdd.iter())
                        .all(|v| v.is_finite()));
                    // The adaptation's memory stays finite and within its bounds.
                    if let (Some(cfg), Some(a)) = (ctl.adaptation, state.adaptation) {
                        for i in 0..2 {
                            prop_assert!(a.theta[i].iter()
                                .all(|v| (cfg.bounds[0]..=cfg.bounds[1]).contains(v)));
                            let e = a.covariance[i].symmetric_eigenvalues();
                            prop_assert!(e.min() > 0.0 && e.max() <= cfg.max_covariance * (1.0 + 1e-12));
                        }
                    }
                }
                Err(e) => {
                    // Nothing is committed on error: the memory is as it was.
                    prop_assert_eq!(state, before);
                    prop_assert!(matches!(
                        e,
                        ControlError::NonFiniteMeasurement
                            | ControlError::NonFinitePressure
                            | ControlError::Reference(_)
                    ));
                }
            }
        }
    }

    #[test]
    fn the_reference_is_finite_or_a_typed_error_and_bounded_per_update(
        q0 in (-3.0..3.0f64, -3.0..3.0f64),
        gaps in prop::collection::vec(step_size(), 1..10),
    ) {
        let l = CiliumParams::nominal().length;
        let path = TipLoop::design(l, 0.5).unwrap();
        let cfg = ClikConfig::default();
        let q = Vector2::new(q0.0 / l[0], q0.1 / l[1]);
        let (mut state, _) = clik_start(&l, &cfg, &path, 0.0, &q);
        let mut t = 0.0;
        for gap in gaps {
            let before = state;
            let target = t + gap;
            match clik_advance(&l, &cfg, &path, &mut state, target) {
                Ok(r) => {
                    prop_assert!(r.q.iter().chain(r.qd.iter()).chain(r.qdd.iter())
                        .all(|v| v.is_finite()));
                    prop_assert!(gap <= cfg.max_interval() || gap == 0.0);
                    t = target;
                }
                Err(ReferenceError::StepTooLong { interval, limit }) => {
                    prop_assert!(interval > limit);
                    prop_assert_eq!(state, before);
                }
                Err(ReferenceError::TimeWentBackwards) => prop_assert!(gap.is_nan() || gap < 0.0),
                Err(ReferenceError::NonFinite) => {}
            }
        }
    }
}
