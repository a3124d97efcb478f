//! Kinematics against an independent path (integrating the tangent angle) and every Jacobian
//! against central finite differences, at and across q = 0, the kernels' switch and the
//! singular line (DESIGN.md §3).

mod common;

use approx::assert_relative_eq;
use cilia::kinematics::{angular_jacobians, centers_of_mass, point, tip, tip_angle};
use common::{configurations, fd_jacobian, fd_matrix, point_by_integration, rel, simpson2};
use nalgebra::{Matrix2, Vector2};

const L: [f64; 2] = [3e-3, 5e-3];

#[test]
fn points_match_integration_of_the_tangent_angle() {
    for q in configurations(&L, 40, 1) {
        for s in [0.0, 1e-4, 0.7 * L[0], L[0], L[0] + 1e-3, L[0] + L[1]] {
            let got = point(&L, &q, s).position;
            let want = point_by_integration(&L, &q, s);
            assert!(
                (got - want).norm() < 1e-14,
                "q = {q:?}, s = {s}: {got:?} vs {want:?}"
            );
        }
        assert!((tip(&L, &q).position - point_by_integration(&L, &q, L[0] + L[1])).norm() < 1e-14);
    }
}

#[test]
fn tangent_angles_follow_the_convention() {
    let q = Vector2::new(200.0, -100.0);
    assert_relative_eq!(tip_angle(&L, &q), 200.0 * L[0] - 100.0 * L[1]);
    assert_relative_eq!(tip(&L, &q).angle, tip_angle(&L, &q));
    // q > 0 bends toward +x.
    assert!(tip(&L, &Vector2::new(100.0, 100.0)).position.x > 0.0);
    assert!(tip(&L, &Vector2::new(-100.0, -100.0)).position.x < 0.0);
}

/// Step for finite differences in curvature: small against 1/L, large against rounding.
const H: f64 = 1e-2;

#[test]
fn point_and_tip_jacobians_match_finite_differences() {
    for q in configurations(&L, 40, 2) {
        for s in [0.3 * L[0], L[0], L[0] + 0.5 * L[1], L[0] + L[1]] {
            let k = point(&L, &q, s);
            let fd = fd_jacobian(|x| point(&L, x, s).position, &q, H);
            assert!(
                rel(&k.jacobian, &fd, 1e-8) < 1e-8,
                "J at q = {q:?}, s = {s}"
            );
            for j in 0..2 {
                let fdh = fd_matrix(|x| point(&L, x, s).jacobian, &q, j, H);
                assert!(
                    rel(&k.jacobian_gradient[j], &fdh, 1e-10) < 1e-8,
                    "dJ/dq{j} at q = {q:?}, s = {s}"
                );
            }
        }
        let k = tip(&L, &q);
        assert!(
            rel(
                &k.jacobian,
                &fd_jacobian(|x| tip(&L, x).position, &q, H),
                1e-8
            ) < 1e-8
        );
    }
}

#[test]
fn jacobian_derivative_matches_finite_differences_in_time() {
    for (n, q) in configurations(&L, 20, 3).into_iter().enumerate() {
        let qd = Vector2::new(300.0 * (n as f64).sin(), -200.0 + 10.0 * n as f64);
        let h = 1e-5;
        let fd = (tip(&L, &(q + qd * h)).jacobian - tip(&L, &(q - qd * h)).jacobian) / (2.0 * h);
        let jdot = tip(&L, &q).jacobian_derivative(&qd);
        assert!(rel(&jdot, &fd, 1e-12) < 1e-7, "J̇ at q = {q:?}");
    }
}

#[test]
fn jacobians_are_smooth_across_zero_and_the_kernel_switch() {
    // Finite differences straddling q = 0 and |q L| = 1 in each coordinate.
    for centre in [
        Vector2::zeros(),
        Vector2::new(1.0 / L[0], 1.0 / L[1]),
        Vector2::new(-1.0 / L[0], 0.0),
    ] {
        for offset in [-H, 0.0, H] {
            let q = centre + Vector2::new(offset, -offset);
            let k = tip(&L, &q);
            let fd = fd_jacobian(|x| tip(&L, x).position, &q, H);
            assert!(rel(&k.jacobian, &fd, 1e-8) < 1e-8);
            for j in 0..2 {
                let fdh = fd_matrix(|x| tip(&L, x).jacobian, &q, j, H);
                assert!(rel(&k.jacobian_gradient[j], &fdh, 1e-10) < 1e-8);
            }
        }
    }
}

#[test]
fn straight_pose_jacobian_is_rank_one_with_the_known_entries() {
    let j = tip(&L, &Vector2::zeros()).jacobian;
    let want = Matrix2::new(L[0] * L[0] / 2.0 + L[0] * L[1], L[1] * L[1] / 2.0, 0.0, 0.0);
    assert!((j - want).norm() < 1e-20);
    assert_eq!(j.determinant(), 0.0);
}

#[test]
fn determinant_near_the_origin_follows_the_singular_line_formula() {
    // det J ≈ −(L1 L2²/12)(L1² q1 + L2(2L1 + L2) q2) near q = 0 (DESIGN.md §3).
    for (q1, q2) in [(1.0, 0.0), (0.0, 1.0), (0.5, -0.3), (-2.0, 1.0)] {
        let q = Vector2::new(q1, q2);
        let want =
            -(L[0] * L[1] * L[1] / 12.0) * (L[0] * L[0] * q1 + L[1] * (2.0 * L[0] + L[1]) * q2);
        let got = tip(&L, &q).jacobian.determinant();
        assert!((got - want).abs() < 1e-3 * want.abs(), "{got} vs {want}");
    }
    // On the line L1 θ1 + (2L1 + L2) θ2 = 0 the determinant vanishes to second order.
    let theta1 = 1e-3;
    let theta2 = -L[0] * theta1 / (2.0 * L[0] + L[1]);
    let q = Vector2::new(theta1 / L[0], theta2 / L[1]);
    let j = tip(&L, &q).jacobian;
    let off_line = tip(&L, &Vector2::new(theta1 / L[0], 0.0))
        .jacobian
        .determinant();
    assert!(j.determinant().abs() < 1e-3 * off_line.abs());
    // ...and the Jacobians there still match finite differences.
    let fd = fd_jacobian(|x| tip(&L, x).position, &q, 1e-3);
    assert!(rel(&j, &fd, 1e-8) < 1e-8);
}

#[test]
fn centres_of_mass_are_arc_averages_of_the_backbone() {
    for q in configurations(&L, 20, 4) {
        let coms = centers_of_mass(&L, &q);
        let c1 = simpson2(|s| point_by_integration(&L, &q, s), 0.0, L[0], 200) / L[0];
        let c2 = simpson2(|s| point_by_integration(&L, &q, s), L[0], L[0] + L[1], 200) / L[1];
        assert!(
            (coms[0].position - c1).norm() < 1e-12,
            "c1 at {q:?}: {}",
            (coms[0].position - c1).norm()
        );
        assert!(
            (coms[1].position - c2).norm() < 1e-12,
            "c2 at {q:?}: {}",
            (coms[1].position - c2).norm()
        );
        for (i, c) in coms.iter().enumerate() {
            let fd = fd_jacobian(|x| centers_of_mass(&L, x)[i].position, &q, H);
            assert!(rel(&c.jacobian, &fd, 1e-8) < 1e-8, "J_c{i} at {q:?}");
            for j in 0..2 {
                let fdh = fd_matrix(|x| centers_of_mass(&L, x)[i].jacobian, &q, j, H);
                assert!(
                    rel(&c.jacobian_gradient[j], &fdh, 1e-10) < 1e-8,
                    "dJ_c{i}/dq{j}"
                );
            }
        }
    }
    // The arc's centre of mass is not the chord midpoint (DESIGN.md §4).
    let q = Vector2::new(1.5 / L[0], 0.0);
    let chord_mid = point(&L, &q, L[0]).position / 2.0;
    assert!((centers_of_mass(&L, &q)[0].position - chord_mid).norm() > 0.05 * L[0]);
}

#[test]
fn body_angular_velocity_is_the_midpoint_tangent_rate() {
    let w = angular_jacobians(&L);
    let q = Vector2::new(123.0, -45.0);
    let qd = Vector2::new(7.0, 3.0);
    let h = 1e-6;
    for (i, mid) in [0.5 * L[0], L[0] + 0.5 * L[1]].into_iter().enumerate() {
        let rate = (common::tangent_angle(&L, &(q + qd * h), mid)
            - common::tangent_angle(&L, &(q - qd * h), mid))
            / (2.0 * h);
        assert_relative_eq!(w[i].dot(&qd), rate, max_relative = 1e-9);
    }
}

/// The position-only tip (what desired and reported tips use) is the tip of the full kinematics
/// and of the backbone at `s = L1 + L2`, through the straight pose and the kernels' switch.
#[test]
fn position_only_tip_is_the_tip() {
    use cilia::kinematics::{tip_position_from, SegmentAngles};
    for &(a, b) in &[
        (0.0, 0.0),
        (1e-9, -3e-7),
        (1.0 / L[0], -1.0 / L[1]),
        (450.0, 160.0),
        (-900.0, 700.0),
        (2.9 / L[0], 0.3),
    ] {
        let q = Vector2::new(a, b);
        let x = tip_position_from(&L, &SegmentAngles::new(&L, &q));
        assert_relative_eq!(x, tip(&L, &q).position, max_relative = 1e-15);
        assert_relative_eq!(
            x,
            point(&L, &q, L[0] + L[1]).position,
            max_relative = 1e-13,
            epsilon = 1e-18
        );
    }
}
