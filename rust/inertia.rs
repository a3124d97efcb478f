//! The inertial terms of eq. (1) in one pass: `M(q)`, the Coriolis/centrifugal force `C(q, q̇) q̇`
//! and gravity `G(q)`, without `∂M/∂q` (DESIGN.md §4).
//!
//! Forward dynamics, the integrators and the pressure laws need the force `C q̇`, never the
//! matrix `C`. For bodies whose angular-velocity Jacobians are constant (planar PCC segments,
//! [`crate::kinematics::angular_jacobians`]), Lagrange's equations give it directly from the
//! centres of mass' accelerations: `M q̈ + C q̇ = Σ m_i J_iᵀ (J_i q̈ + J̇_i q̇) + Σ I_i ω_i ω_iᵀ q̈`,
//! so `C q̇ = Σ m_i J_iᵀ (J̇_i q̇)` — the same vector as the Christoffel-symbol matrix of
//! [`crate::dynamics::coriolis_from`] times `q̇` (tested to rounding), at a fraction of the
//! work: no gradient of `M`, no 2×2×2 contraction.
//!
//! Segment 2's centre of mass `c2 = e1(q1) + R(θ1) w(q2)` is handled in the frame of segment 1's
//! end, where every entry is a dot product and so does not change: rotating `e1`'s two
//! derivatives by `R(θ1)ᵀ` replaces the rotation of every `w` term, and `R(θ1)ᵀ R'(θ1) = S` with
//! `S v = (v_y, −v_x)`. In that frame `e1`'s derivatives are the centre-of-mass kernels at `θ1`
//! (`kinematics::end_derivatives_in_end_frame`), so no rotation is needed at all
//! (gravity, which is not rotation invariant, is the exception).

use crate::kinematics::{
    angular_jacobians, end_derivatives_in_end_frame, local_center_of_mass_from, quarter_turn,
    rotate, SegmentAngles,
};
use crate::math::sin_cos;
use crate::params::CiliumParams;
use nalgebra::{Matrix2, Vector2};

/// `M(q)`, `C(q, q̇) q̇` and `G(q)` at one state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct InertialTerms {
    /// `M(q)` (kg·m⁴), symmetric positive definite.
    pub m: Matrix2<f64>,
    /// `C(q, q̇) q̇` (N·m²).
    pub coriolis_force: Vector2<f64>,
    /// `G(q) = −Σ m_b,i J_ciᵀ g` (N·m²; zero without gravity).
    pub gravity: Vector2<f64>,
}

/// `R(θ)ᵀ v = R(−θ) v`, `(s, c) = (sin θ, cos θ)`.
#[inline(always)]
fn unrotate(s: f64, c: f64, v: &Vector2<f64>) -> Vector2<f64> {
    rotate(-s, c, v)
}

/// [`InertialTerms`] at `(q, q̇)`.
///
/// # Example
/// ```
/// use approx::assert_relative_eq;
/// use nalgebra::Vector2;
/// use cilia::dynamics::{coriolis_from, mass_matrix};
/// let p = cilia::CiliumParams::nominal();
/// let (q, qd) = (Vector2::new(300.0, -160.0), Vector2::new(-120.0, 45.0));
/// let t = cilia::inertia::inertial_terms(&p, &q, &qd);
/// let mass = mass_matrix(&p, &q);
/// assert_relative_eq!(t.m, mass.m, max_relative = 1e-14);
/// assert_relative_eq!(t.coriolis_force, coriolis_from(&mass, &qd) * qd, max_relative = 1e-12);
/// ```
#[inline]
pub fn inertial_terms(params: &CiliumParams, q: &Vector2<f64>, qd: &Vector2<f64>) -> InertialTerms {
    inertial_terms_from(params, qd, &SegmentAngles::new(&params.length, q))
}

/// [`inertial_terms`] given the configuration's [`SegmentAngles`] (shared with the tip
/// kinematics at the same `q`: no transcendental function here).
#[inline(always)]
pub fn inertial_terms_from(
    params: &CiliumParams,
    qd: &Vector2<f64>,
    angles: &SegmentAngles,
) -> InertialTerms {
    let (l1, l2) = (params.length[0], params.length[1]);
    let [k1, k2] = &angles.kernels;
    let com1 = local_center_of_mass_from(k1, l1);
    let w = local_center_of_mass_from(k2, l2);
    let (m1, m2) = (params.inertial_mass(0), params.inertial_mass(1));

    // Segment 2's Jacobian columns and second derivatives in the frame of segment 1's end, where
    // segment 1's end-point derivatives need no rotation: `M` and `C q̇` depend on `θ1` only
    // through the centre-of-mass kernels, as they must (they are invariant under rotating the
    // whole cilium).
    let (end_d1, end_d2) = end_derivatives_in_end_frame(k1, l1);
    let col1 = end_d1 + quarter_turn(&w.v) * l1;
    let col2 = w.d1;
    let d11 = end_d2 - w.v * (l1 * l1);
    let d12 = quarter_turn(&w.d1) * l1;
    let (v1, v2) = (qd[0], qd[1]);
    // J̇₂ q̇ = Σ_jk ∂²c₂/∂q_j∂q_k q̇_j q̇_k.
    let a2 = d11 * (v1 * v1) + d12 * (2.0 * v1 * v2) + w.d2 * (v2 * v2);

    let m11 = m1 * com1.d1.norm_squared() + m2 * col1.norm_squared();
    let m12 = m2 * col1.dot(&col2);
    let m22 = m2 * col2.norm_squared();
    // The bodies' rotation, Σ I_i ω_i ω_iᵀ with the constant angular Jacobians.
    let [omega1, omega2] = angular_jacobians(&params.length);
    let rotational = omega1 * omega1.transpose() * params.inertia[0]
        + omega2 * omega2.transpose() * params.inertia[1];
    let coriolis_force = Vector2::new(
        m1 * com1.d1.dot(&com1.d2) * (v1 * v1) + m2 * col1.dot(&a2),
        m2 * col2.dot(&a2),
    );
    let gravity = if params.has_gravity() {
        let g = Vector2::new(params.gravity[0], params.gravity[1]);
        // Gravity is the one term that is not rotation invariant. Its own `sin_cos`, spent only
        // with gravity on: reading the kernels' `(sin θ1, cos θ1)` here kept the compiler
        // computing them on every evaluation without gravity too (21 of its ~450 instructions).
        let (s1, c1) = sin_cos(k1.angle);
        let g_end = unrotate(s1, c1, &g);
        let (b1, b2) = (params.buoyant_mass(0), params.buoyant_mass(1));
        -Vector2::new(
            b1 * com1.d1.dot(&g) + b2 * col1.dot(&g_end),
            b2 * col2.dot(&g_end),
        )
    } else {
        Vector2::zeros()
    };
    InertialTerms {
        m: Matrix2::new(m11, m12, m12, m22) + rotational,
        coriolis_force,
        gravity,
    }
}
