//! The loop's own curvature branch, the curvature-space reference and the reach (DESIGN.md
//! §10): checked against independent computations (tip kinematics, finite differences, the
//! closed-form decay), and the two failures that motivated them.

use cilia::branch::BranchError;
use cilia::integrate::{rk4_step, State};
use cilia::kinematics::tip;
use cilia::reach::{design_loop, largest_area_ratio, loop_pressure};
use cilia::reference::{reference_advance, reference_start, ClikConfig, ClikState, ReferenceMode};
use cilia::trajectory::{FourierCurve, LoopShape, TipLoop, TipPath, MAX_HARMONICS};
use cilia::{CiliumParams, Controller, PressureLaw, TrackingController};
use nalgebra::Vector2;

fn nominal_design(f: f64) -> TipLoop {
    TipLoop::design(CiliumParams::nominal().length, f).unwrap()
}

#[test]
fn a_curvature_loop_is_its_own_branch_with_exact_rates() {
    let path = nominal_design(0.5);
    let h = 1e-6;
    for k in 0..50 {
        let t = 0.04 * k as f64;
        let b = path.curvature(t).unwrap();
        let (p, m) = (
            path.curvature(t + h).unwrap(),
            path.curvature(t - h).unwrap(),
        );
        assert!((b.qd - (p.q - m.q) / (2.0 * h)).norm() < 1e-6 * b.qd.norm().max(1.0));
        assert!((b.qdd - (p.q - b.q * 2.0 + m.q) / (h * h)).norm() < 1e-3 * b.qdd.norm().max(1.0));
        // The branch reaches the desired tip exactly.
        let l = CiliumParams::nominal().length;
        assert!((tip(&l, &b.q).position - path.sample(t).position).norm() < 1e-15);
    }
}

#[test]
fn a_scaled_loop_gets_the_scaled_branch() {
    let l = CiliumParams::nominal().length;
    let path = nominal_design(0.5).with_area_ratio(1.1).unwrap();
    let size = 2.0 * (path.area() / core::f64::consts::PI).sqrt();
    for k in 0..400 {
        let t = 2.0 * k as f64 / 400.0;
        let b = path.curvature(t).unwrap();
        let err = (tip(&l, &b.q).position - path.sample(t).position).norm();
        assert!(err < 1e-3 * size, "tip error {err} at t = {t}");
        assert!(
            b.q[0] > 0.0 && b.q[1] > 0.0,
            "left the reachable branch at t = {t}"
        );
    }
}

#[test]
fn a_cartesian_loop_recovers_the_curvatures_that_drew_it() {
    // Sample the design loop's tip, fit it as a Cartesian Fourier loop, and solve its branch:
    // the curvatures must come back.
    let l = CiliumParams::nominal().length;
    let design = nominal_design(0.5);
    let n = 256;
    let mut cos = [[0.0; 2]; MAX_HARMONICS];
    let mut sin = [[0.0; 2]; MAX_HARMONICS];
    let mut mean = [0.0; 2];
    for k in 0..n {
        let phi = 2.0 * core::f64::consts::PI * k as f64 / n as f64;
        let x = design.point_at_phase(phi);
        for i in 0..2 {
            mean[i] += x[i] / n as f64;
            for h in 0..MAX_HARMONICS {
                let w = (h + 1) as f64 * phi;
                cos[h][i] += 2.0 * x[i] * w.cos() / n as f64;
                sin[h][i] += 2.0 * x[i] * w.sin() / n as f64;
            }
        }
    }
    let curve = FourierCurve {
        mean,
        cos,
        sin,
        order: MAX_HARMONICS,
    };
    let cartesian = TipLoop::new(LoopShape::Cartesian(curve), 0.5, 0.0).unwrap();
    assert!(cartesian.curvature(0.0).is_none());
    let seed = Vector2::new(1.0 / l[0], 0.5 / l[1]);
    let solved = cartesian.with_branch(l, seed).unwrap();
    let mut worst: f64 = 0.0;
    for k in 0..200 {
        let t = 2.0 * k as f64 / 200.0;
        let got = solved.curvature(t).unwrap().q;
        let want = design.curvature(t).unwrap().q;
        worst = worst.max(((got - want).component_div(&want)).abs().max());
    }
    assert!(worst < 1e-4, "relative curvature error {worst}");
}

#[test]
fn a_loop_leaving_the_workspace_has_no_branch() {
    // A circle around the straight tip position: half of it lies beyond the reach of any
    // curvatures (farther from the base than the cilium is long).
    let l = CiliumParams::nominal().length;
    let total = l[0] + l[1];
    let circle = FourierCurve::ellipse([0.0, total], [0.3e-3, 0.0], [0.0, 0.3e-3]);
    let path = TipLoop::new(LoopShape::Cartesian(circle), 0.5, 0.0).unwrap();
    let err = path
        .with_branch(l, Vector2::new(170.0, 40.0))
        .expect_err("no single branch");
    assert!(matches!(
        err,
        BranchError::CrossesSingularLine { .. } | BranchError::Unreachable { .. }
    ));
}

/// A curvature-mode reference on the 0.5-Hz design started at rest far off its branch (on the
/// other side of the straight pose): segment lengths, path, settings, start and memory.
fn curvature_reference_off_branch() -> ([f64; 2], TipLoop, ClikConfig, Vector2<f64>, ClikState) {
    let l = CiliumParams::nominal().length;
    let path = nominal_design(0.5);
    let cfg = ClikConfig {
        mode: ReferenceMode::Curvature,
        ..ClikConfig::default()
    };
    let q0 = Vector2::new(-450.0, -160.0);
    let (state, _) = reference_start(&l, &cfg, &path, 0.0, &q0);
    (l, path, cfg, q0, state)
}

#[test]
fn curvature_reference_decays_exactly_and_costs_the_same_for_any_interval() {
    let (l, path, cfg, q0, mut fine) = curvature_reference_off_branch();
    let mut coarse = fine;
    let e0 = path.curvature(0.0).unwrap().q - q0;
    let mut last = None;
    for k in 1..=3000 {
        last = Some(reference_advance(&l, &cfg, &path, &mut fine, k as f64 * 1e-3).unwrap());
    }
    // One update after a 3-s gap lands on the same reference (bounded work, no sub-steps).
    let jump = reference_advance(&l, &cfg, &path, &mut coarse, 3.0).unwrap();
    let r = last.unwrap();
    assert!((jump.q - r.q).norm() < 1e-9 * r.q.norm());
    let b = path.curvature(3.0).unwrap();
    let e = e0 * (-10.0f64 * 3.0).exp();
    assert!((b.q - r.q - e).norm() < 1e-9 * e0.norm());
    assert!((r.qd - (b.qd + e * 10.0)).norm() < 1e-9 * b.qd.norm());
    // Time running backwards is still refused.
    assert!(reference_advance(&l, &cfg, &path, &mut fine, 1.0).is_err());
}

#[test]
fn the_decaying_offset_is_flushed_to_zero_never_subnormal() {
    let (l, path, cfg, _, mut state) = curvature_reference_off_branch();
    let e0 = state.offset;
    let mut flushed_at = None;
    // 80 s at 1 kHz: e0 e^{−κt} passes 1e-250 near 57 s and would be subnormal from ~70 s.
    for k in 1..=80_000 {
        let t = k as f64 * 1e-3;
        let r = reference_advance(&l, &cfg, &path, &mut state, t).unwrap();
        let e = state.offset;
        for v in [e[0], e[1]] {
            assert!(v == 0.0 || v.is_normal(), "t = {t}: offset {v:e}");
        }
        if e == Vector2::zeros() {
            flushed_at.get_or_insert(t);
            // On the branch exactly from then on.
            assert_eq!(r.q, path.curvature(t).unwrap().q);
        } else {
            assert!(flushed_at.is_none(), "t = {t}: an offset came back");
            // Until then the exact decay, to rounding (one exp per update, compounded).
            let want = e0 * (-cfg.kappa * t).exp();
            assert!((e - want).norm() <= 1e-10 * want.norm(), "t = {t}");
        }
    }
    let t = flushed_at.expect("the offset must be flushed within 80 s");
    let expected = (e0.amax() / cilia::reference::NEGLIGIBLE_OFFSET).ln() / cfg.kappa;
    assert!(
        (t - expected).abs() < 0.01,
        "flushed at {t} s, not {expected} s"
    );
}

#[test]
fn the_designed_loop_fits_the_reach_with_its_margin_and_fills_it() {
    let p = CiliumParams::nominal();
    for f in [0.1, 0.5, 1.0] {
        let path = design_loop(&p, f, 0.1).unwrap();
        let lp = loop_pressure(&p, &path).unwrap();
        assert!(lp.within(&p, 0.1), "{f}: {lp:?}");
        // Filled: 2% more area already needs more than the margin allows.
        let grown = largest_area_ratio(&p, &path, 0.1, 2.0);
        assert!(grown < 1.05, "{f}: the design leaves room to {grown}");
    }
    // Slower is reachable by the loop designed for the fastest frequency.
    let fast = design_loop(&p, 1.0, 0.1).unwrap();
    let slow = fast.with_frequency(0.1).unwrap();
    assert!(loop_pressure(&p, &slow).unwrap().within(&p, 0.1));
}

/// Runs the robust law on the matched default cilium at 1 kHz from `x0`; returns the swept
/// area over the last cycle relative to the desired one, and the largest saturation run (s).
fn track(path: TipLoop, mode: ReferenceMode, x0: Vector2<f64>, cycles: f64) -> (f64, f64) {
    let p = CiliumParams::nominal();
    let controller = TrackingController {
        law: PressureLaw::robust(&p),
        clik: ClikConfig {
            mode,
            ..ClikConfig::default()
        },
        ..TrackingController::paper(path, p)
    };
    let dt = 5e-5;
    let steps = (cycles * path.period() / dt).round() as usize;
    let mut x = State::at_rest(x0);
    let mut memory = controller.start(0.0, &x.q, &x.qd).unwrap();
    let mut pressure = Vector2::zeros();
    let mut tips = Vec::new();
    let (mut run, mut longest) = (0.0f64, 0.0f64);
    for k in 0..steps {
        let t = k as f64 * dt;
        if k % 20 == 0 {
            let out = controller.update(&mut memory, t, &x.q, &x.qd).unwrap();
            pressure = out.pressure;
            run = if out.saturated.iter().any(|s| *s) {
                run + 1e-3
            } else {
                0.0
            };
            longest = longest.max(run);
        }
        x = rk4_step(&p, &x, &pressure, dt).unwrap();
        if t >= (cycles - 1.0) * path.period() {
            tips.push(tip(&p.length, &x.q).position);
        }
    }
    (
        cilia::metrics::swept_area(tips.iter().copied()) / path.area(),
        longest,
    )
}

#[test]
fn the_issues_near_straight_loop_and_mirrored_start_track_on_the_branch() {
    let l = CiliumParams::nominal().length;
    // θ1 = 0.3 + 0.28 cos φ, θ2 = 0.3 + 0.28 cos(φ + 60°): it passes near the straight pose.
    let (c, a, s60) = (0.3, 0.28, 3f64.sqrt() / 2.0);
    let curve = FourierCurve::ellipse(
        [c / l[0], c / l[1]],
        [a / l[0], 0.5 * a / l[1]],
        [0.0, -s60 * a / l[1]],
    );
    let near = TipLoop::new(LoopShape::Curvature { curve, length: l }, 0.5, 0.0).unwrap();
    let start = near.curvature(0.0).unwrap().q;
    let (area, _) = track(near, ReferenceMode::Curvature, start, 4.0);
    assert!((area - 1.0).abs() < 0.02, "near-straight loop: {area}");
    // The paper's tip-space reference jumps to the other branch there: the valve of the tip
    // segment then sits at its limit for seconds (what the simulators refuse).
    let (_, saturated) = track(near, ReferenceMode::Tip, start, 4.0);
    assert!(
        saturated > 1.0,
        "tip reference saturated only {saturated} s"
    );
    // From the mirrored start (bent the impossible way) the curvature reference comes back.
    let design = design_loop(&CiliumParams::nominal(), 0.5, 0.1).unwrap();
    let (area, saturated) = track(
        design,
        ReferenceMode::Curvature,
        Vector2::new(-450.0, -160.0),
        4.0,
    );
    assert!((area - 1.0).abs() < 0.02, "mirrored start: {area}");
    assert!(saturated < 0.5, "mirrored start saturated {saturated} s");
}

#[test]
fn a_loop_across_the_singular_line_cannot_be_scaled_on_one_branch() {
    // θ2 swings through the singular line L1 θ1 + (2 L1 + L2) θ2 = 0 (DESIGN.md §3): drawn in
    // curvature space the loop exists, but its tip loop scaled about the centroid has no
    // single-branch curvatures.
    let l = CiliumParams::nominal().length;
    let curve = FourierCurve::ellipse(
        [0.5 / l[0], -0.15 / l[1]],
        [0.3 / l[0], 0.0],
        [0.0, 0.3 / l[1]],
    );
    let path = TipLoop::new(LoopShape::Curvature { curve, length: l }, 0.5, 0.0).unwrap();
    assert!(path.with_area_ratio(1.05).is_err());
    assert!(path.with_area_ratio(1.0).is_ok());
}

#[test]
fn tip_learning_cancels_a_periodic_kinematic_mismatch() {
    // The "camera" sees the model's tip displaced by a periodic offset d(φ) (what a continuum
    // cilium's shape does to its tip): curvature feedback cannot see it, tip learning removes
    // it from the measured tip error within a few cycles.
    use cilia::tip_learning::TipLearning;
    let p = CiliumParams::nominal();
    let path = design_loop(&p, 0.5, 0.1).unwrap();
    let size = 2.0 * (path.area() / core::f64::consts::PI).sqrt();
    let controller = TrackingController {
        law: PressureLaw::robust(&p),
        clik: ClikConfig {
            mode: ReferenceMode::Curvature,
            ..ClikConfig::default()
        },
        tip_learning: Some(TipLearning::default()),
        ..TrackingController::paper(path, p)
    };
    let offset = |t: f64| {
        let (phi, _) = path.phase(t).unwrap();
        Vector2::new(
            0.04 * size * phi.cos(),
            0.03 * size * (phi + 0.5).sin() + 0.01 * size,
        )
    };
    let dt = 5e-5;
    let mut x = State::at_rest(path.curvature(0.0).unwrap().q);
    let mut memory = controller.start(0.0, &x.q, &x.qd).unwrap();
    let mut pressure = Vector2::zeros();
    let cycles = 8;
    let mut rms = vec![0.0; cycles];
    let mut count = vec![0.0; cycles];
    let steps = (cycles as f64 * path.period() / dt).round() as usize;
    for k in 0..steps {
        let t = k as f64 * dt;
        if k % 20 == 0 {
            pressure = controller
                .update(&mut memory, t, &x.q, &x.qd)
                .unwrap()
                .pressure;
        }
        if k % 200 == 0 {
            // A 100-fps camera frame.
            let seen = tip(&p.length, &x.q).position + offset(t);
            controller.learn_tip(&mut memory, t, &seen).unwrap();
            let c = ((t / path.period()) as usize).min(cycles - 1);
            rms[c] += (path.sample(t).position - seen).norm_squared();
            count[c] += 1.0;
        }
        x = rk4_step(&p, &x, &pressure, dt).unwrap();
    }
    let rms: Vec<f64> = rms
        .iter()
        .zip(&count)
        .map(|(s, n)| (s / n).sqrt() / size)
        .collect();
    // 3% of the loop's size at first, falling by e every 1/rate = 2 cycles.
    assert!(rms[0] > 0.02, "the offset must show at first: {rms:?}");
    assert!(
        rms[cycles - 1] < 0.05 * rms[0],
        "learning did not remove it: {rms:?}"
    );
    assert!(rms.windows(2).all(|w| w[1] < w[0]), "not monotone: {rms:?}");
}
