//! The full drag matrix (DESIGN.md §5) against an independent quadrature, its small-q series,
//! its symmetry, and the quadrature rule itself.

mod common;

use cilia::drag::{
    fit_diagonal_damping, gray_hancock_coefficients, slender_body_coefficient, unit_drag_matrix,
};
use cilia::quadrature::{gauss_legendre, GaussLegendre};
use cilia::CiliumParams;
use common::{configurations, fd_jacobian, point_by_integration, rel, simpson};
use nalgebra::{Matrix2, Vector2};

const L: [f64; 2] = [3e-3, 5e-3];

/// `∫ J_sᵀ J_s ds` by Simpson's rule over the backbone, with `J_s` from finite differences of
/// positions obtained by integrating the tangent angle.
fn drag_independent(l: &[f64; 2], q: &Vector2<f64>) -> Matrix2<f64> {
    let integrand = |s: f64, i: usize, j: usize| {
        let jac = fd_jacobian(|x| point_by_integration(l, x, s), q, 1e-2);
        jac.column(i).dot(&jac.column(j))
    };
    let mut d = Matrix2::zeros();
    for i in 0..2 {
        for j in 0..2 {
            d[(i, j)] = simpson(|s| integrand(s, i, j), 0.0, l[0], 16)
                + simpson(|s| integrand(s, i, j), l[0], l[0] + l[1], 16);
        }
    }
    d
}

#[test]
fn drag_matrix_matches_an_independent_quadrature() {
    for q in configurations(&L, 4, 20) {
        let got = unit_drag_matrix(&L, &q);
        let want = drag_independent(&L, &q);
        assert!(
            rel(&got, &want, 0.0) < 1e-5,
            "D at {q:?}: {}",
            rel(&got, &want, 0.0)
        );
    }
}

#[test]
fn drag_quadrature_is_converged() {
    // Same integrand with a 64-point rule per segment, by brute force over the point Jacobians.
    const FINE: GaussLegendre<64> = gauss_legendre();
    for q in configurations(&L, 20, 21) {
        let mut d = Matrix2::zeros();
        for (a, b) in [(0.0, L[0]), (L[0], L[0] + L[1])] {
            for i in 0..2 {
                for j in 0..2 {
                    d[(i, j)] += FINE.integrate(a, b, |s| {
                        let jac = cilia::kinematics::point(&L, &q, s).jacobian;
                        jac.column(i).dot(&jac.column(j))
                    });
                }
            }
        }
        assert!(
            rel(&unit_drag_matrix(&L, &q), &d, 0.0) < 1e-12,
            "8-point rule not converged at {q:?}"
        );
    }
}

#[test]
fn drag_matrix_is_even_in_q() {
    for q in configurations(&L, 30, 22) {
        let a = unit_drag_matrix(&L, &q);
        let b = unit_drag_matrix(&L, &-q);
        assert!(rel(&a, &b, 0.0) < 1e-14);
        assert!((a - a.transpose()).norm() == 0.0);
        assert!(
            a[(0, 0)] > 0.0 && a.determinant() > 0.0,
            "D must be positive definite"
        );
    }
}

/// Second-order series of `∫ J_sᵀ J_s ds` in q, derived symbolically (sympy: expand the PCC
/// positions in q, differentiate, integrate the polynomial products over each segment; the
/// derivation is `tests/python/test_drag_series.py`).
fn drag_series(l: &[f64; 2], q: &Vector2<f64>) -> Matrix2<f64> {
    let (a, b) = (l[0], l[1]);
    let (q1, q2) = (q[0], q[1]);
    let d11 =
        a.powi(5) / 20.0 + a.powi(4) * b / 4.0 + a.powi(3) * b * b / 2.0 + a * a * b.powi(3) / 3.0
            - a.powi(4) * b.powi(3) * q1 * q2 / 18.0
            + q1 * q1 * (-a.powi(7) / 504.0 - a.powi(6) * b / 72.0 - a.powi(5) * b * b / 24.0)
            + q2 * q2 * (-a.powi(3) * b.powi(4) / 24.0 - a * a * b.powi(5) / 60.0);
    let d12 = a * a * b.powi(3) / 12.0 + a * b.powi(4) / 8.0
        - a.powi(4) * b.powi(3) * q1 * q1 / 144.0
        - a.powi(3) * b.powi(4) * q1 * q2 / 72.0
        + q2 * q2 * (-a * a * b.powi(5) / 80.0 - a * b.powi(6) / 144.0);
    let d22 = b.powi(5) / 20.0 - b.powi(7) * q2 * q2 / 504.0;
    Matrix2::new(d11, d12, d12, d22)
}

#[test]
fn drag_matrix_matches_its_small_curvature_series() {
    // The residual of a second-order series is fourth order: it drops 16× when q halves.
    for dir in [
        Vector2::new(1.0, 0.0),
        Vector2::new(0.0, 1.0),
        Vector2::new(0.6, -0.8),
        Vector2::new(0.3, 0.9),
    ] {
        let q = Vector2::new(dir[0] / L[0], dir[1] / L[1]) * 0.1;
        let err = |q: &Vector2<f64>| {
            (unit_drag_matrix(&L, q) - drag_series(&L, q)).norm() / drag_series(&L, q).norm()
        };
        let (e1, e2) = (err(&q), err(&(q * 0.5)));
        assert!(e1 < 1e-5, "series residual {e1} along {dir:?}");
        let order = (e1 / e2).log2();
        assert!(
            (3.8..4.2).contains(&order),
            "residual order {order} along {dir:?}"
        );
    }
    // At q = 0 the series is exact.
    assert!(
        rel(
            &unit_drag_matrix(&L, &Vector2::zeros()),
            &drag_series(&L, &Vector2::zeros()),
            0.0
        ) < 1e-14
    );
}

#[test]
fn straight_pose_coupling_is_strong() {
    // D12/√(D11 D22) ≈ 0.91 at q = 0 for the default lengths (DESIGN.md §5).
    let d = unit_drag_matrix(&L, &Vector2::zeros());
    let c = d[(0, 1)] / (d[(0, 0)] * d[(1, 1)]).sqrt();
    assert!((c - 0.913).abs() < 1e-3, "coupling {c}");
}

#[test]
fn slender_body_estimates_give_the_glycerol_range() {
    // DESIGN.md §5: 8 mm × 1 mm in glycerol gives d ≈ 4.5–6 N·s/m² (Gray–Hancock with λ = L
    // gives 4.47, which that range rounds).
    let sb = slender_body_coefficient(1.412, 8e-3, 0.5e-3);
    let (cn, ct) = gray_hancock_coefficients(1.412, 8e-3, 0.5e-3);
    for d in [sb, cn] {
        assert!((4.4..6.0).contains(&d), "d = {d}");
    }
    assert!(ct < cn, "tangential drag is smaller than normal drag");
}

#[test]
fn diagonal_fit_captures_the_diagonal_of_the_full_drag() {
    let p = CiliumParams::nominal();
    let q_max = [p.operating_curvature(0), p.operating_curvature(1)];
    let fit = fit_diagonal_damping(&p.length, p.drag_coefficient, q_max);
    // The shipped default is this fit (to 1e-12: the quadratic coefficients are least-squares
    // differences that amplify the quadrature's rounding; changing the sin/cos implementation
    // moves d0,2 by 1.3e-13).
    for i in 0..2 {
        for k in 0..3 {
            assert!(
                (fit[i][k] - p.damping[i][k]).abs() <= 1e-12 * fit[i][k].abs(),
                "damping[{i}][{k}]: {} vs {} ({:e})",
                fit[i][k],
                p.damping[i][k],
                (fit[i][k] - p.damping[i][k]) / fit[i][k]
            );
        }
    }
    // d0,1 includes segment 2 dragged sideways by q1: it is D_full,11(0), not d L1⁵/20.
    let d0 = unit_drag_matrix(&p.length, &Vector2::zeros()) * p.drag_coefficient;
    assert!((fit[0][0] - d0[(0, 0)]).abs() < 0.01 * d0[(0, 0)]);
    assert!(fit[0][0] > 50.0 * p.drag_coefficient * p.length[0].powi(5) / 20.0);
    for i in 0..2 {
        for k in 0..=20 {
            let q = q_max[i] * k as f64 / 20.0;
            let mut v = Vector2::zeros();
            v[i] = q;
            let exact = p.drag_coefficient * unit_drag_matrix(&p.length, &v)[(i, i)];
            let poly = fit[i][0] + fit[i][1] * q * q + fit[i][2] * q.powi(4);
            assert!(
                (poly - exact).abs() < 0.02 * exact,
                "segment {i}, q = {q}: {poly} vs {exact}"
            );
        }
    }
}

#[test]
fn gauss_legendre_rules_are_exact_for_their_degree() {
    fn check<const N: usize>() {
        let rule: GaussLegendre<N> = gauss_legendre();
        assert!((rule.weights.iter().sum::<f64>() - 2.0).abs() < 1e-14);
        for deg in 0..2 * N {
            let exact = if deg % 2 == 1 {
                0.0
            } else {
                2.0 / (deg as f64 + 1.0)
            };
            let got = rule.integrate(-1.0, 1.0, |x| x.powi(deg as i32));
            assert!(
                (got - exact).abs() < 1e-14,
                "N = {N}, degree {deg}: {got} vs {exact}"
            );
        }
        // ...and not beyond: x^(2N) has the error 2^(2N+1)(N!)⁴/((2N+1)((2N)!)²) ≥ 1.9e-7 for N ≤ 12.
        let d = 2 * N as i32;
        assert!((rule.integrate(-1.0, 1.0, |x| x.powi(d)) - 2.0 / (d as f64 + 1.0)).abs() > 1e-10);
    }
    check::<1>();
    check::<5>();
    check::<8>();
    check::<12>();
}
