//! Fluid drag on the backbone (DESIGN.md §5).
//!
//! Resistive-force theory: every element `ds` feels `−d v_s ds`, so the generalized drag is
//! `D_full(q) q̇` with `D_full = d ∫_0^{L1+L2} J_sᵀ J_s ds`, a full, coupled, even
//! (`D_full(−q) = D_full(q)`) 2×2 matrix. The paper keeps only a diagonal polynomial
//! `d_i(q_i) = d0 + d2 q² + d4 q⁴` (eq. 2); [`fit_diagonal_damping`] builds that polynomial
//! from `D_full`, so that `d0,1` includes segment 2 being dragged sideways by `q1` (it is
//! `d·D_full,11(0)`, not the `d L1⁵/20` of segment 1 alone).

use crate::kernels::AngleKernels;
use crate::kinematics::{end_derivatives_in_end_frame, local_point_from, quarter_turn};
use crate::quadrature::{gauss_legendre, GaussLegendre};
use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

/// Gauss–Legendre points per segment for the drag integral. The integrand is entire with a
/// phase that turns by at most `2 q L` over a segment; 8 points are converged to ~1e-12
/// relative for bends up to 180° per segment (tested against a 64-point rule and against an
/// independent composite Simpson integration).
pub const DRAG_NODES: usize = 8;

const RULE: GaussLegendre<DRAG_NODES> = gauss_legendre();

/// `∫_0^{L1+L2} J_sᵀ J_s ds` (m⁵): the full drag matrix per unit drag coefficient, so that
/// `D_full = d · unit_drag_matrix(L, q)`.
///
/// # Example
/// ```
/// use approx::assert_relative_eq;
/// use nalgebra::Vector2;
/// let l = [1.0, 1.0];
/// let d = cilia::drag::unit_drag_matrix(&l, &Vector2::zeros());
/// // Straight pose, unit lengths: D11 = 1/20 + ∫(1/2 + σ)² dσ, D22 = 1/20, D12 = 1/12 + 1/8.
/// assert_relative_eq!(d[(0, 0)], 1.0 / 20.0 + 13.0 / 12.0, max_relative = 1e-14);
/// assert_relative_eq!(d[(1, 1)], 1.0 / 20.0, max_relative = 1e-14);
/// assert_relative_eq!(d[(0, 1)], 5.0 / 24.0, max_relative = 1e-14);
/// ```
pub fn unit_drag_matrix(length: &[f64; 2], q: &Vector2<f64>) -> Matrix2<f64> {
    let (l1, l2) = (length[0], length[1]);
    let (h1, h2) = (0.5 * l1, 0.5 * l2);
    // Segment 2, p = e1(q1) + R(q1 L1) w(q2; σ), in the frame of segment 1's end: the integrand
    // `J_sᵀ J_s` is invariant under that rotation (as in `crate::inertia`).
    let (end_d1, _) = end_derivatives_in_end_frame(&AngleKernels::new(q[0] * l1), l1);
    let mut d11 = 0.0;
    let (mut a11, mut a12, mut a22) = (0.0, 0.0, 0.0);
    for k in 0..DRAG_NODES {
        // Node k of either segment, side by side: one pass for both angles.
        let (sigma1, sigma2) = (h1 * (1.0 + RULE.nodes[k]), h2 * (1.0 + RULE.nodes[k]));
        let [k1, k2] = AngleKernels::pair([q[0] * sigma1, q[1] * sigma2]);
        let wk = RULE.weights[k];
        // Segment 1: J_s = [∂p/∂q1, 0].
        d11 += wk * local_point_from(&k1, sigma1).d1.norm_squared();
        let w = local_point_from(&k2, sigma2);
        let col1 = end_d1 + quarter_turn(&w.v) * l1;
        let col2 = w.d1;
        a11 += wk * col1.norm_squared();
        a12 += wk * col1.dot(&col2);
        a22 += wk * col2.norm_squared();
    }
    let d11 = d11 * h1 + a11 * h2;
    Matrix2::new(d11, a12 * h2, a12 * h2, a22 * h2)
}

/// Drag coefficient per unit length of a slender cylinder moving normally to its axis at low
/// Reynolds number, from slender-body theory: `4πμ / (ln(L/a) + 1/2)` (N·s/m²), with `μ` the
/// viscosity (Pa·s), `L` the length and `a` the radius (m).
///
/// # Example
/// ```
/// // 8 mm × 1 mm cilium in glycerol: d ≈ 5.4 N·s/m² (DESIGN.md §5).
/// let d = cilia::drag::slender_body_coefficient(1.412, 8e-3, 0.5e-3);
/// assert!((d - 5.43).abs() < 0.01);
/// ```
pub fn slender_body_coefficient(viscosity: f64, length: f64, radius: f64) -> f64 {
    4.0 * core::f64::consts::PI * viscosity / (crate::math::ln(length / radius) + 0.5)
}

/// Gray–Hancock resistive-force coefficients `(C_N, C_T)` (N·s/m²) for a filament of radius `a`
/// beating with wavelength `λ`: `C_N = 4πμ/(ln(2λ/a) + 1/2)`, `C_T = 2πμ/(ln(2λ/a) − 1/2)`.
pub fn gray_hancock_coefficients(viscosity: f64, wavelength: f64, radius: f64) -> (f64, f64) {
    let l = crate::math::ln(2.0 * wavelength / radius);
    let pi = core::f64::consts::PI;
    (
        4.0 * pi * viscosity / (l + 0.5),
        2.0 * pi * viscosity / (l - 0.5),
    )
}

/// Least-squares fit of the paper's diagonal damping (eq. 2) to the diagonal of the full drag
/// matrix: for each segment `i`, `d·D_full,ii(q_i e_i) ≈ d0 + d2 q_i² + d4 q_i⁴` over
/// `|q_i| ≤ q_max[i]` with the other curvature at zero. Returns `[[d0, d2, d4]; 2]`.
///
/// This is the diagonal model's best stand-in for the physics; it cannot represent the
/// off-diagonal coupling (`D12/√(D11 D22) ≈ 0.9` at `q = 0`), which is why the full drag plant
/// is kept as a separate, more faithful damping model.
pub fn fit_diagonal_damping(length: &[f64; 2], drag: f64, q_max: [f64; 2]) -> [[f64; 3]; 2] {
    const SAMPLES: usize = 64;
    let mut out = [[0.0; 3]; 2];
    for (i, coeffs) in out.iter_mut().enumerate() {
        let qm = q_max[i];
        // Normal equations in the scaled variable u = (q/q_max)², basis (1, u, u²).
        let mut ata = Matrix3::zeros();
        let mut atb = Vector3::zeros();
        for k in 0..SAMPLES {
            // Chebyshev points on [0, q_max] (the function is even, so half the range suffices).
            let x = 0.5
                * (1.0
                    - crate::math::sin_cos(
                        core::f64::consts::PI * (k as f64 + 0.5) / SAMPLES as f64,
                    )
                    .1);
            let q = qm * x;
            let mut qv = Vector2::zeros();
            qv[i] = q;
            let target = drag * unit_drag_matrix(length, &qv)[(i, i)];
            let u = x * x;
            let basis = Vector3::new(1.0, u, u * u);
            ata += basis * basis.transpose();
            atb += basis * target;
        }
        let c = ata.lu().solve(&atb).unwrap_or_else(Vector3::zeros);
        let u_scale = if qm > 0.0 { 1.0 / (qm * qm) } else { 0.0 };
        *coeffs = [c[0], c[1] * u_scale, c[2] * u_scale * u_scale];
    }
    out
}
