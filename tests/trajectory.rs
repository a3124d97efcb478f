//! Desired loops, the trapezoid, and the metrics against closed-form geometry.

use approx::assert_relative_eq;
use cilia::metrics::{convergence_time, error_stats, last_cycle_start, swept_area};
use cilia::trajectory::{FourierCurve, LoopShape, TipPath, MAX_HARMONICS};
use cilia::{TipLoop, TrapezoidWave};
use core::f64::consts::PI;
use nalgebra::Vector2;

const L: [f64; 2] = [3e-3, 5e-3];

fn rich_curve() -> FourierCurve {
    let mut c = FourierCurve::ellipse([250.0, 160.0], [150.0, 20.0], [-10.0, -100.0]);
    c.order = 3;
    c.cos[1] = [20.0, -5.0];
    c.sin[2] = [3.0, 8.0];
    c
}

#[test]
fn loop_derivatives_match_finite_differences_in_time() {
    let shapes = [
        LoopShape::Curvature {
            curve: rich_curve(),
            length: L,
        },
        LoopShape::Cartesian(FourierCurve::ellipse(
            [1e-3, 6e-3],
            [1e-3, 2e-4],
            [3e-4, -5e-4],
        )),
    ];
    for shape in shapes {
        let path = TipLoop::new(shape, 0.7, 0.3)
            .unwrap()
            .with_area_ratio(1.1)
            .unwrap();
        for t in [0.0, 0.31, 1.07] {
            let h = 1e-5;
            let s = path.sample(t);
            let fd_v = (path.sample(t + h).position - path.sample(t - h).position) / (2.0 * h);
            let fd_a = (path.sample(t + h).velocity - path.sample(t - h).velocity) / (2.0 * h);
            assert!((fd_v - s.velocity).norm() < 1e-7 * s.velocity.norm());
            assert!((fd_a - s.acceleration).norm() < 1e-6 * s.acceleration.norm());
        }
    }
}

#[test]
fn ellipse_area_and_centroid_are_exact() {
    let (a, b) = (2e-3, 0.5e-3);
    let curve = FourierCurve::ellipse([1e-3, 7e-3], [a, 0.0], [0.0, b]);
    let path = TipLoop::new(LoopShape::Cartesian(curve), 1.0, 0.0).unwrap();
    assert_relative_eq!(path.area(), PI * a * b, max_relative = 1e-13);
    assert_relative_eq!(
        path.centroid(),
        Vector2::new(1e-3, 7e-3),
        max_relative = 1e-12
    );
    // Scaling about the centroid multiplies the area and keeps the centroid.
    let big = path.with_area_ratio(1.1).unwrap();
    assert_relative_eq!(big.area(), 1.1 * PI * a * b, max_relative = 1e-13);
    let far = big.point_at_phase(0.0) - big.centroid();
    assert_relative_eq!(far.norm(), 1.1f64.sqrt() * a, max_relative = 1e-12);
    // Reversed traversal flips the sign.
    let cw = FourierCurve::ellipse([0.0, 0.0], [a, 0.0], [0.0, -b]);
    assert_relative_eq!(
        TipLoop::new(LoopShape::Cartesian(cw), 1.0, 0.0)
            .unwrap()
            .area(),
        -PI * a * b,
        max_relative = 1e-13
    );
}

#[test]
fn loop_area_matches_a_fine_shoelace_polygon() {
    let path = TipLoop::new(
        LoopShape::Curvature {
            curve: rich_curve(),
            length: L,
        },
        1.0,
        0.0,
    )
    .unwrap();
    let n = 20_000;
    let poly = (0..n).map(|k| path.point_at_phase(2.0 * PI * k as f64 / n as f64));
    assert_relative_eq!(swept_area(poly), path.area(), max_relative = 1e-7);
}

#[test]
fn design_loop_stays_in_the_reachable_bent_region() {
    let path = TipLoop::design(L, 0.5).unwrap();
    let LoopShape::Curvature { curve, .. } = *path.shape() else {
        panic!("design loop is a curvature loop")
    };
    for k in 0..360 {
        let q = curve.eval(k as f64 * PI / 180.0).value;
        for i in 0..2 {
            let theta = q[i] * L[i];
            assert!(
                (0.25 - 1e-12..=1.35 + 1e-12).contains(&theta),
                "θ{i} = {theta}"
            );
        }
    }
    assert!(path.area() > 0.0);
}

#[test]
fn invalid_loops_are_rejected_with_the_argument_named() {
    let c = FourierCurve::ellipse([0.0; 2], [1.0, 0.0], [0.0, 1.0]);
    assert_eq!(
        TipLoop::new(LoopShape::Cartesian(c), 0.0, 0.0)
            .unwrap_err()
            .field,
        "frequency"
    );
    assert_eq!(
        TipLoop::new(LoopShape::Cartesian(c), f64::NAN, 0.0)
            .unwrap_err()
            .field,
        "frequency"
    );
    let flat = FourierCurve::ellipse([0.0; 2], [1.0, 0.0], [2.0, 0.0]);
    assert_eq!(
        TipLoop::new(LoopShape::Cartesian(flat), 1.0, 0.0)
            .unwrap_err()
            .field,
        "shape"
    );
    let mut bad = c;
    bad.order = MAX_HARMONICS + 1;
    assert_eq!(
        TipLoop::new(LoopShape::Cartesian(bad), 1.0, 0.0)
            .unwrap_err()
            .field,
        "order"
    );
    let ok = TipLoop::new(LoopShape::Cartesian(c), 1.0, 0.0).unwrap();
    assert_eq!(ok.with_area_ratio(-1.0).unwrap_err().field, "area ratio");
}

#[test]
fn trapezoid_has_the_papers_shape() {
    let w = TrapezoidWave::paper(8.0);
    w.validate().unwrap();
    let at = |t: f64| w.sample(t);
    assert_eq!(at(0.0), Vector2::new(0.0, 0.0));
    assert_relative_eq!(at(0.4), Vector2::new(60e3, 70e3), max_relative = 1e-12);
    assert_eq!(at(0.8), Vector2::new(120e3, 140e3));
    assert_eq!(at(4.0), Vector2::new(120e3, 140e3));
    assert_relative_eq!(at(4.4), Vector2::new(60e3, 70e3), max_relative = 1e-12);
    assert_eq!(at(5.0), Vector2::zeros());
    assert_relative_eq!(at(8.4), at(0.4), max_relative = 1e-12);
    assert_relative_eq!(at(-7.6), at(0.4), max_relative = 1e-12);
    assert_eq!(w.switch_offsets(), [0.0, 0.8, 4.0, 4.8]);
    let mut bad = w;
    bad.hold = 0.95;
    assert_eq!(bad.validate().unwrap_err().field, "rise + hold + fall");
    bad = w;
    bad.period = 0.0;
    assert_eq!(bad.validate().unwrap_err().field, "period");
}

#[test]
fn finite_trapezoid_rests_outside_its_cycles() {
    let endless = TrapezoidWave {
        delay: 1.0,
        ..TrapezoidWave::paper(8.0)
    };
    let w = TrapezoidWave {
        cycles: Some(2),
        ..endless
    };
    w.validate().unwrap();
    // Inside [delay, delay + 2 period) the finite wave is the endless one; outside at baseline.
    for k in 0..2000 {
        let t = -10.0 + k as f64 * 0.0173;
        let inside = (1.0..17.0).contains(&t);
        assert_eq!(w.is_driving(t), inside, "t = {t}");
        let want = if inside {
            endless.sample(t)
        } else {
            Vector2::zeros()
        };
        assert_eq!(w.sample(t), want, "t = {t}");
        assert_eq!(w.phase(t), endless.phase(t));
    }
    // The end is exclusive: the third rise never starts.
    assert_eq!(w.level(17.0 + 0.4), 0.0);
    assert_relative_eq!(endless.level(17.0 + 0.4), 0.5, max_relative = 1e-12);
    let mut bad = w;
    bad.cycles = Some(0);
    assert_eq!(bad.validate().unwrap_err().field, "cycles");
}

#[test]
fn switch_times_honour_delay_cycles_and_the_window() {
    let w = TrapezoidWave {
        delay: 1.0,
        cycles: Some(2),
        ..TrapezoidWave::paper(8.0)
    };
    let all: Vec<f64> = w.switch_times(0.0, 100.0).collect();
    let want = [1.0, 1.8, 5.0, 5.8, 9.0, 9.8, 13.0, 13.8];
    assert_eq!(all.len(), want.len());
    for (t, e) in all.iter().zip(want) {
        assert_relative_eq!(*t, e, max_relative = 1e-12);
    }
    // Half-open window: a switch at `start` counts, one at `stop` does not.
    assert_eq!(w.switch_times(5.0, 9.0).count(), 2);
    assert_eq!(w.switch_times(5.0, 9.0).next(), Some(5.0));
    // Every switch is a kink of the wave (its slope jumps), and the wave has no other kink.
    let endless = TrapezoidWave { cycles: None, ..w };
    let slope = |t: f64, h: f64| (endless.level(t + h) - endless.level(t)) / h;
    let switches: Vec<f64> = endless.switch_times(0.0, 24.0).collect();
    assert_eq!(switches.len(), 12);
    for k in 1..2400 {
        let t = k as f64 * 0.01;
        let kink = (slope(t, 1e-4) - slope(t, -1e-4)).abs() > 1e-3;
        let near = switches.iter().any(|s| (s - t).abs() < 1e-9);
        assert_eq!(kink, near, "t = {t}");
    }
    let before: Vec<f64> = endless.switch_times(-8.0, 0.0).collect();
    for (t, e) in before.iter().zip([-7.0, -6.2, -3.0, -2.2]) {
        assert_relative_eq!(*t, e, max_relative = 1e-12);
    }
    assert_eq!(before.len(), 4);
    // Zero-length rest: the end of the fall is the next rise's start, one switch, not two; the
    // last cycle's fall still ends with a switch.
    let no_rest = TrapezoidWave {
        rise: 0.5,
        hold: 0.0,
        fall: 0.5,
        delay: 0.0,
        cycles: Some(2),
        ..w
    };
    let t: Vec<f64> = no_rest.switch_times(-1.0, 20.0).collect();
    assert_eq!(t, [0.0, 4.0, 8.0, 12.0, 16.0]);
    let t: Vec<f64> = TrapezoidWave {
        cycles: None,
        ..no_rest
    }
    .switch_times(0.0, 16.0)
    .collect();
    assert_eq!(t, [0.0, 4.0, 8.0, 12.0]);
    // Degenerate windows give nothing rather than looping or panicking.
    assert_eq!(w.switch_times(3.0, 2.0).count(), 0);
    assert_eq!(w.switch_times(f64::NAN, 2.0).count(), 0);
    assert_eq!(endless.switch_times(0.0, f64::INFINITY).count(), 0);
}

#[test]
fn metrics_helpers_follow_their_definitions() {
    // A regular N-gon inscribed in a circle of radius r has area (N/2) r² sin(2π/N).
    let (r, n) = (2.0, 64);
    let poly = (0..n).map(|k| {
        Vector2::new(
            r * (2.0 * PI * k as f64 / n as f64).cos(),
            r * (2.0 * PI * k as f64 / n as f64).sin(),
        )
    });
    assert_relative_eq!(
        swept_area(poly),
        0.5 * n as f64 * r * r * (2.0 * PI / n as f64).sin(),
        max_relative = 1e-14
    );
    let time: Vec<f64> = (0..=100).map(|k| k as f64 * 0.1).collect();
    assert_eq!(last_cycle_start(&time, 2.5), Some(75));
    assert_eq!(last_cycle_start(&time, 20.0), None);
    let s = error_stats([3.0, 4.0]);
    assert_relative_eq!(s.rms, (12.5f64).sqrt());
    assert_eq!(s.max, 4.0);
    let err = [5.0, 3.0, 0.5, 2.0, 0.4, 0.3, 0.2];
    let t = [0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0];
    assert_eq!(convergence_time(&t, &err, 1.0), Some(4.0));
    assert_eq!(convergence_time(&t, &[2.0, 2.0], 1.0), None);
}

/// The shared-work evaluations (one phase `sin_cos`, position-only kinematics) against the full
/// ones they stand in for: the same numbers to rounding, for both shapes, scaled and at several
/// phases, with and without a learnt correction on top.
#[test]
fn fused_path_evaluations_agree_with_the_full_ones() {
    use cilia::tip_learning::{Corrected, TipCorrection};
    let cartesian = TipLoop::new(
        LoopShape::Cartesian(FourierCurve::ellipse(
            [1.5e-3, 6e-3],
            [1e-3, 2e-4],
            [3e-4, -5e-4],
        )),
        0.7,
        0.3,
    )
    .unwrap()
    .with_branch(L, Vector2::new(600.0, 200.0))
    .unwrap();
    let curvature = TipLoop::new(
        LoopShape::Curvature {
            curve: rich_curve(),
            length: L,
        },
        1.3,
        -0.4,
    )
    .unwrap()
    .with_area_ratio(1.1)
    .unwrap();
    let mut correction = TipCorrection::default();
    correction.cos[0] = Vector2::new(3.0, -2.0);
    correction.cos[1] = Vector2::new(1.5, 0.5);
    correction.sin[2] = Vector2::new(-0.7, 2.5);
    for path in [cartesian, curvature] {
        let corrected = Corrected {
            path: &path,
            correction: &correction,
            harmonics: 3,
        };
        for k in 0..17 {
            let t = 0.123 * k as f64 + 1e3 * (k % 3) as f64;
            let x = path.sample(t).position;
            assert_relative_eq!(path.position(t), x, max_relative = 1e-13);
            for (fused, full) in [
                (path.branch_point(t).unwrap(), path.curvature(t).unwrap()),
                (
                    corrected.branch_point(t).unwrap(),
                    corrected.curvature(t).unwrap(),
                ),
            ] {
                assert_relative_eq!(fused.branch.q, full.q, max_relative = 1e-13);
                assert_relative_eq!(fused.branch.qd, full.qd, max_relative = 1e-12);
                assert_relative_eq!(fused.branch.qdd, full.qdd, max_relative = 1e-12);
                let phase = fused.phase.unwrap();
                assert_relative_eq!(phase.phi, path.phase(t).unwrap().0, max_relative = 1e-15);
            }
        }
    }
}
