//! The robust PCC kernels against independent integral representations, and their smoothness
//! across the Taylor/closed-form switch (DESIGN.md §3).

mod common;

use cilia::kernels::{
    one_minus_cos_over_t, one_minus_cos_over_t2, sin_over_t, t_minus_sin_over_t2, Jet,
    SERIES_SWITCH,
};
use common::simpson;

/// Value and derivatives of `∫_0^1 g(u) cos(t u) du` or `∫_0^1 g(u) sin(t u) du` by Simpson's
/// rule (differentiating under the integral sign).
fn integral_jet(t: f64, g: impl Fn(f64) -> f64, use_sin: bool) -> Jet {
    let n = 4000;
    if use_sin {
        Jet {
            value: simpson(|u| g(u) * (t * u).sin(), 0.0, 1.0, n),
            d1: simpson(|u| g(u) * u * (t * u).cos(), 0.0, 1.0, n),
            d2: simpson(|u| -g(u) * u * u * (t * u).sin(), 0.0, 1.0, n),
        }
    } else {
        Jet {
            value: simpson(|u| g(u) * (t * u).cos(), 0.0, 1.0, n),
            d1: simpson(|u| -g(u) * u * (t * u).sin(), 0.0, 1.0, n),
            d2: simpson(|u| -g(u) * u * u * (t * u).cos(), 0.0, 1.0, n),
        }
    }
}

const POINTS: [f64; 14] = [
    0.0, 1e-12, 1e-8, -1e-7, 1e-3, 0.3, -0.7, 0.999_999, 1.000_001, -1.0, 1.7, 3.0, -5.0, 9.0,
];

fn assert_jet_close(name: &str, t: f64, got: Jet, want: Jet, tol: f64) {
    for (what, g, w) in [
        ("value", got.value, want.value),
        ("d1", got.d1, want.d1),
        ("d2", got.d2, want.d2),
    ] {
        let scale = w.abs().max(1e-2);
        assert!(
            (g - w).abs() <= tol * scale,
            "{name} {what} at t = {t}: {g} vs {w}"
        );
    }
}

#[test]
fn sin_over_t_matches_its_integral_representation() {
    // sin t / t = ∫_0^1 cos(t u) du.
    for t in POINTS {
        assert_jet_close(
            "sin(t)/t",
            t,
            sin_over_t(t),
            integral_jet(t, |_| 1.0, false),
            1e-12,
        );
    }
}

#[test]
fn one_minus_cos_over_t2_matches_its_integral_representation() {
    // (1 − cos t)/t² = ∫_0^1 (1 − u) cos(t u) du.
    for t in POINTS {
        assert_jet_close(
            "(1-cos t)/t^2",
            t,
            one_minus_cos_over_t2(t),
            integral_jet(t, |u| 1.0 - u, false),
            1e-12,
        );
    }
}

#[test]
fn t_minus_sin_over_t2_matches_its_integral_representation() {
    // (t − sin t)/t² = ∫_0^1 (1 − u) sin(t u) du.
    for t in POINTS {
        assert_jet_close(
            "(t-sin t)/t^2",
            t,
            t_minus_sin_over_t2(t),
            integral_jet(t, |u| 1.0 - u, true),
            1e-12,
        );
    }
}

#[test]
fn one_minus_cos_over_t_matches_its_integral_representation() {
    // (1 − cos t)/t = ∫_0^1 sin(t u) du.
    for t in POINTS {
        assert_jet_close(
            "(1-cos t)/t",
            t,
            one_minus_cos_over_t(t),
            integral_jet(t, |_| 1.0, true),
            1e-12,
        );
    }
}

#[test]
fn naive_formulas_fail_where_the_kernels_do_not() {
    // The failure mode the Taylor branches exist for (DESIGN.md §3).
    let t: f64 = 1e-8;
    let naive = (1.0 - t.cos()) / (t * t);
    assert_eq!(naive, 0.0);
    assert!((one_minus_cos_over_t2(t).value - 0.5).abs() < 1e-16);
    let t: f64 = 1e-7;
    let naive = (1.0 - t.cos()) / (t * t);
    assert!(
        (naive - 0.5).abs() > 1e-4,
        "naive is wrong at 1e-7: {naive}"
    );
    assert!((one_minus_cos_over_t2(t).value - 0.5).abs() < 1e-15);
}

#[test]
fn branches_join_smoothly_at_the_switch() {
    type Kernel = fn(f64) -> Jet;
    let kernels: [(&str, Kernel); 4] = [
        ("sin(t)/t", sin_over_t),
        ("(1-cos t)/t^2", one_minus_cos_over_t2),
        ("(t-sin t)/t^2", t_minus_sin_over_t2),
        ("(1-cos t)/t", one_minus_cos_over_t),
    ];
    for (name, f) in kernels {
        for side in [1.0, -1.0] {
            let below = f(side * SERIES_SWITCH * (1.0 - 1e-13));
            let above = f(side * SERIES_SWITCH * (1.0 + 1e-13));
            for (what, a, b) in [
                ("value", below.value, above.value),
                ("d1", below.d1, above.d1),
                ("d2", below.d2, above.d2),
            ] {
                assert!(
                    (a - b).abs() < 1e-13,
                    "{name} {what} jumps by {} at the switch",
                    a - b
                );
            }
            // Derivatives are the derivatives of the value on both sides and across the switch.
            let h = 1e-5;
            for t0 in [
                side * (SERIES_SWITCH - 2e-5),
                side * SERIES_SWITCH,
                side * (SERIES_SWITCH + 2e-5),
            ] {
                let fd1 = (f(t0 + h).value - f(t0 - h).value) / (2.0 * h);
                let fd2 = (f(t0 + h).d1 - f(t0 - h).d1) / (2.0 * h);
                assert!(
                    (fd1 - f(t0).d1).abs() < 1e-9,
                    "{name} d1 vs finite difference at {t0}"
                );
                assert!(
                    (fd2 - f(t0).d2).abs() < 1e-9,
                    "{name} d2 vs finite difference at {t0}"
                );
            }
        }
    }
}
