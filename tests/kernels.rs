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
            // The last float on the Taylor branch and the first on the closed form: adjacent, so
            // any difference is the branches', not the function's slope.
            let below = f(side * f64::from_bits(SERIES_SWITCH.to_bits() - 1));
            let above = f(side * SERIES_SWITCH);
            for (what, a, b) in [
                ("value", below.value, above.value),
                ("d1", below.d1, above.d1),
                ("d2", below.d2, above.d2),
            ] {
                assert!(
                    (a - b).abs() < 1e-14,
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

/// Rows of `tests/data/kernels_reference.csv`: 40-digit values from mpmath
/// (`tests/data/make_kernels_reference.py`), an independent computation.
fn reference_rows() -> Vec<(f64, String, [f64; 3])> {
    include_str!("data/kernels_reference.csv")
        .lines()
        .skip(1)
        .map(|line| {
            let f: Vec<&str> = line.split(',').collect();
            let num = |s: &str| s.parse::<f64>().unwrap();
            (
                num(f[0]),
                f[1].to_string(),
                [num(f[2]), num(f[3]), num(f[4])],
            )
        })
        .collect()
}

#[test]
fn kernels_match_forty_digit_references() {
    use cilia::kernels::AngleKernels;
    let rows = reference_rows();
    assert!(rows.len() > 500);
    let mut worst_series: f64 = 0.0;
    for (t, name, want) in &rows {
        let k = AngleKernels::new(*t);
        let series = t.abs() < SERIES_SWITCH;
        let (got, tol) = match name.as_str() {
            // Absolute: the rotation's entries (the series' sin/cos within 1.5 ulp, libm's 0.5).
            "sin" | "cos" => {
                let v = if name == "sin" { k.sin } else { k.cos };
                let err = (v - want[0]).abs();
                let tol = if series { 4e-16 } else { 1.2e-16 };
                assert!(err <= tol, "{name} at t = {t}: {v} vs {}", want[0]);
                continue;
            }
            "sin_over_t" => (k.sin_over_t, 1.0),
            "one_minus_cos_over_t" => (k.one_minus_cos_over_t, 1.0),
            "one_minus_cos_over_t2" => (k.one_minus_cos_over_t2, 1.0),
            "t_minus_sin_over_t2" => (k.t_minus_sin_over_t2, 1.0),
            other => panic!("unknown kernel {other}"),
        };
        // Relative, floored at 5e-2 (the kernels and their derivatives are 0.08–1 at t = 0) where a
        // derivative crosses zero. The Taylor branch is
        // within a few ulps; the closed forms (|t| ≥ 2) lose up to a digit to cancellation.
        let tol = tol * if series { 4e-15 } else { 2e-14 };
        for (what, g, w) in [
            ("value", got.value, want[0]),
            ("d1", got.d1, want[1]),
            ("d2", got.d2, want[2]),
        ] {
            let err = (g - w).abs() / w.abs().max(5e-2);
            assert!(
                err <= tol,
                "{name} {what} at t = {t}: {g} vs {w} ({err:.1e})"
            );
            if series {
                worst_series = worst_series.max(err);
                if what != "d2" {
                    // Values and first derivatives: a few ulps.
                    assert!(err <= 1e-15, "{name} {what} at t = {t}: {err:.1e}");
                }
            }
        }
    }
    println!("worst relative error on the Taylor branch: {worst_series:.1e}");
}

#[test]
fn kernels_of_two_angles_are_those_of_each_to_the_bit() {
    use cilia::kernels::AngleKernels;
    // Both on the Taylor branch (computed side by side), one or none, through t = 0.
    let angles = (-300..=300).map(|i| i as f64 * 0.00997 + 1e-4 * (i % 7) as f64);
    let mut n = 0;
    for t1 in angles.clone().step_by(7) {
        for t2 in angles.clone() {
            let [a, b] = AngleKernels::pair([t1, t2]);
            assert_eq!(a, AngleKernels::new(t1), "t1 = {t1}, t2 = {t2}");
            assert_eq!(b, AngleKernels::new(t2), "t1 = {t1}, t2 = {t2}");
            n += 1;
        }
    }
    for t in [0.0, -0.0, 1e-300, SERIES_SWITCH, -SERIES_SWITCH] {
        let [a, b] = AngleKernels::pair([t, 0.3]);
        assert_eq!(
            (a, b),
            (AngleKernels::new(t), AngleKernels::new(0.3)),
            "t = {t}"
        );
    }
    assert!(n > 50_000);
}
