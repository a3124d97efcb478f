//! PCC kinematics of the two-segment cilium (DESIGN.md §2–3).
//!
//! Base at the origin, base tangent along +y, `q_i > 0` bends toward +x. The tangent angle at
//! arclength `s` is `q1 s` on segment 1 and `θ1 + q2 (s − L1)` on segment 2, `θ_i = q_i L_i`.
//! A point at local arclength `σ` of a segment of curvature `q` sits, in that segment's own frame
//! (x lateral, y along its base tangent), at `σ·[(1 − cos t)/t, sin(t)/t]`, `t = qσ` — the
//! same point as DESIGN.md's `σ·sinc(t/2)·[sin(t/2), cos(t/2)]`, written with the robust
//! kernels of [`crate::kernels`] so that it is exact through `q = 0`.
//!
//! Every function returns the position together with its Jacobian `∂p/∂q` and the Jacobian's
//! derivatives `∂J/∂q_k` (what J̇, the Christoffel symbols and the CLIK acceleration need), all
//! from one [`AngleKernels`] per segment (no `sin_cos` below 2 rad of bend).

use crate::kernels::AngleKernels;
use nalgebra::{Matrix2, Vector2};

/// A point of the cilium (a backbone point or a centre of mass) with its derivatives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PointKinematics {
    /// Position `p(q)` in the base frame (m).
    pub position: Vector2<f64>,
    /// `J = ∂p/∂q` (m²): column `k` is `∂p/∂q_k`.
    pub jacobian: Matrix2<f64>,
    /// `[∂J/∂q_1, ∂J/∂q_2]` (m³).
    pub jacobian_gradient: [Matrix2<f64>; 2],
    /// Tangent angle at the point, from +y toward +x (rad).
    pub angle: f64,
}

impl PointKinematics {
    /// `J̇ = Σ_k ∂J/∂q_k q̇_k`.
    #[inline]
    pub fn jacobian_derivative(&self, qd: &Vector2<f64>) -> Matrix2<f64> {
        self.jacobian_gradient[0] * qd[0] + self.jacobian_gradient[1] * qd[1]
    }
}

/// A vector function of one curvature with its first two derivatives.
#[derive(Clone, Copy, Debug)]
pub(crate) struct VecJet {
    pub(crate) v: Vector2<f64>,
    pub(crate) d1: Vector2<f64>,
    pub(crate) d2: Vector2<f64>,
}

/// Point at local arclength `sigma` of a segment of curvature `q`, in the segment frame.
/// `(sin t, cos t)` of `t = q σ` is returned too: it is the rotation to the next segment.
#[inline]
pub(crate) fn local_point(q: f64, sigma: f64) -> (VecJet, f64, f64) {
    let k = AngleKernels::new(q * sigma);
    (local_point_from(&k, sigma), k.sin, k.cos)
}

/// [`local_point`] without the rotation (for a point that is not a segment's end).
#[inline(always)]
pub(crate) fn local_point_jet(q: f64, sigma: f64) -> VecJet {
    local_point_from(&AngleKernels::new(q * sigma), sigma)
}

/// [`local_point`] from the [`AngleKernels`] of `t = q σ`.
#[inline(always)]
pub(crate) fn local_point_from(k: &AngleKernels, sigma: f64) -> VecJet {
    let (x, y) = (&k.one_minus_cos_over_t, &k.sin_over_t);
    let s2 = sigma * sigma;
    VecJet {
        v: Vector2::new(sigma * x.value, sigma * y.value),
        d1: Vector2::new(s2 * x.d1, s2 * y.d1),
        d2: Vector2::new(s2 * sigma * x.d2, s2 * sigma * y.d2),
    }
}

/// Centre of mass of a uniform arc of curvature `q` and length `l`, in the segment frame:
/// `L·[(θ − sin θ)/θ², (1 − cos θ)/θ²]`, `θ = qL` (DESIGN.md §4), from `θ`'s [`AngleKernels`].
#[inline(always)]
pub(crate) fn local_center_of_mass_from(k: &AngleKernels, l: f64) -> VecJet {
    let (x, y) = (&k.t_minus_sin_over_t2, &k.one_minus_cos_over_t2);
    let l2 = l * l;
    VecJet {
        v: Vector2::new(l * x.value, l * y.value),
        d1: Vector2::new(l2 * x.d1, l2 * y.d1),
        d2: Vector2::new(l2 * l * x.d2, l2 * l * y.d2),
    }
}

/// Segment 1's end-point derivatives `∂e1/∂q1` and `∂²e1/∂q1²` in the frame of its own end,
/// `R(θ1)ᵀ ∂e1/∂q1 = L1² (f, g)` and `R(θ1)ᵀ ∂²e1/∂q1² = L1³ (f' + g, g' − f)` with
/// `f = (1 − cos θ1)/θ1²` and `g = (θ1 − sin θ1)/θ1²`, from `θ1`'s [`AngleKernels`].
///
/// Differentiate `e1 = L1 ((1 − cos θ)/θ, sin θ/θ)` and rotate back for the first; the second
/// follows from it by the product rule and `R(θ)ᵀ R'(θ) = S` ([`quarter_turn`]). Whatever is
/// invariant under rotating the whole cilium (the mass matrix, `C q̇`, the drag matrix) is a
/// function of these and of segment 2's local kinematics alone: no rotation, no `sin θ1`.
#[inline(always)]
pub(crate) fn end_derivatives_in_end_frame(
    k: &AngleKernels,
    l: f64,
) -> (Vector2<f64>, Vector2<f64>) {
    let (f, g) = (&k.one_minus_cos_over_t2, &k.t_minus_sin_over_t2);
    let l2 = l * l;
    (
        Vector2::new(f.value, g.value) * l2,
        Vector2::new(f.d1 + g.value, g.d1 - f.value) * (l2 * l),
    )
}

/// `S v = R(θ)ᵀ R'(θ) v = (v_y, −v_x)`: in segment 2's base frame, what the rotation's
/// derivative does to a vector of segment 2.
#[inline(always)]
pub(crate) fn quarter_turn(v: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(v.y, -v.x)
}

/// `R(θ) v` with `R` the rotation of segment 2's frame by the tangent angle `θ`
/// (lateral axis `[cos θ, −sin θ]`, tangent `[sin θ, cos θ]`).
#[inline]
pub(crate) fn rotate(s: f64, c: f64, v: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(v.x * c + v.y * s, -v.x * s + v.y * c)
}

/// `dR/dθ v`.
#[inline]
pub(crate) fn rotate_derivative(s: f64, c: f64, v: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(-v.x * s + v.y * c, -v.x * c - v.y * s)
}

/// A quantity of segment 1: depends on `q1` only.
#[inline]
fn on_segment1(jet: &VecJet, angle: f64) -> PointKinematics {
    let z = Vector2::zeros();
    PointKinematics {
        position: jet.v,
        jacobian: Matrix2::from_columns(&[jet.d1, z]),
        jacobian_gradient: [Matrix2::from_columns(&[jet.d2, z]), Matrix2::zeros()],
        angle,
    }
}

/// A quantity of segment 2, `p = e1(q1) + R(q1 L1) w(q2)`, with `e1` the end of segment 1 and
/// `(s1, c1) = (sin q1 L1, cos q1 L1)`. Always inlined, so that a caller that needs the
/// position or the Jacobian alone (the reference's tip, the condition number) does not pay for
/// the gradient.
#[inline(always)]
fn on_segment2(e1: &VecJet, s1: f64, c1: f64, l1: f64, w: &VecJet, angle: f64) -> PointKinematics {
    let rw = rotate(s1, c1, &w.v);
    let drw = rotate_derivative(s1, c1, &w.v);
    let col1 = e1.d1 + drw * l1;
    let col2 = rotate(s1, c1, &w.d1);
    let d11 = e1.d2 - rw * (l1 * l1);
    let d12 = rotate_derivative(s1, c1, &w.d1) * l1;
    let d22 = rotate(s1, c1, &w.d2);
    PointKinematics {
        position: e1.v + rw,
        jacobian: Matrix2::from_columns(&[col1, col2]),
        jacobian_gradient: [
            Matrix2::from_columns(&[d11, d12]),
            Matrix2::from_columns(&[d12, d22]),
        ],
        angle,
    }
}

/// Backbone point at arclength `s` from the base (`0 ≤ s ≤ L1 + L2`; beyond the tip the last
/// arc is continued, so the function is total), with its Jacobian and the Jacobian's gradient.
///
/// # Example
/// ```
/// use approx::assert_relative_eq;
/// use nalgebra::Vector2;
/// let l = [3e-3, 5e-3];
/// // A quarter circle on segment 1 ends one radius over and one radius up.
/// let q1 = core::f64::consts::FRAC_PI_2 / l[0];
/// let p = cilia::kinematics::point(&l, &Vector2::new(q1, 0.0), l[0]);
/// assert_relative_eq!(p.position, Vector2::new(1.0 / q1, 1.0 / q1), max_relative = 1e-14);
/// ```
#[inline]
pub fn point(length: &[f64; 2], q: &Vector2<f64>, s: f64) -> PointKinematics {
    let l1 = length[0];
    if s <= l1 {
        let jet = local_point_jet(q[0], s);
        return on_segment1(&jet, q[0] * s);
    }
    let (e1, s1, c1) = local_point(q[0], l1);
    let sigma = s - l1;
    let w = local_point_jet(q[1], sigma);
    on_segment2(&e1, s1, c1, l1, &w, q[0] * l1 + q[1] * sigma)
}

/// The [`AngleKernels`] of the segments' bending angles `θ_i = q_i L_i`: all the
/// transcendental work a function of one configuration needs (`sin θ1` and `cos θ1` rotate
/// segment 2's frame), computed once so that the tip and the centres of mass at one `q` (the
/// reference and the pressure law's mass matrix at `q̄`) share it. Below 2 rad of bend it is
/// two polynomial sums per segment and no `sin_cos`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SegmentAngles {
    pub(crate) kernels: [AngleKernels; 2],
}

impl SegmentAngles {
    /// The angles of configuration `q` for segment lengths `length`.
    #[inline(always)]
    pub fn new(length: &[f64; 2], q: &Vector2<f64>) -> Self {
        Self {
            kernels: AngleKernels::pair([q[0] * length[0], q[1] * length[1]]),
        }
    }
}

/// Tip `h(q)` with `J_tip`, `∂J_tip/∂q_k` and the tip angle `θ1 + θ2`.
///
/// # Example
/// ```
/// use approx::assert_relative_eq;
/// use nalgebra::{Matrix2, Vector2};
/// let l = [3e-3, 5e-3];
/// let tip = cilia::kinematics::tip(&l, &Vector2::zeros());
/// // Straight pose: the tip is at (0, L1 + L2) and J_tip has rank 1 (DESIGN.md §3).
/// assert_relative_eq!(tip.position, Vector2::new(0.0, 8e-3), epsilon = 1e-18);
/// let j = Matrix2::new(l[0] * l[0] / 2.0 + l[0] * l[1], l[1] * l[1] / 2.0, 0.0, 0.0);
/// assert_relative_eq!(tip.jacobian, j, epsilon = 1e-18);
/// ```
#[inline]
pub fn tip(length: &[f64; 2], q: &Vector2<f64>) -> PointKinematics {
    tip_from(length, q, &SegmentAngles::new(length, q))
}

/// [`tip`] given the configuration's [`SegmentAngles`] (no transcendental function).
#[inline(always)]
pub fn tip_from(length: &[f64; 2], q: &Vector2<f64>, angles: &SegmentAngles) -> PointKinematics {
    let [k1, k2] = &angles.kernels;
    let e1 = local_point_from(k1, length[0]);
    let w = local_point_from(k2, length[1]);
    on_segment2(
        &e1,
        k1.sin,
        k1.cos,
        length[0],
        &w,
        q[0] * length[0] + q[1] * length[1],
    )
}

/// The tip position `h(q)` alone (no derivatives), given the configuration's [`SegmentAngles`]:
/// what a desired or reported tip needs.
#[inline(always)]
pub fn tip_position_from(length: &[f64; 2], angles: &SegmentAngles) -> Vector2<f64> {
    let [k1, k2] = &angles.kernels;
    let e1 = local_point_from(k1, length[0]).v;
    let w = local_point_from(k2, length[1]).v;
    e1 + rotate(k1.sin, k1.cos, &w)
}

/// Centres of mass of the two arcs (DESIGN.md §4), with their Jacobians. The `angle` of each is
/// the tangent angle at the arc's midpoint, whose rate is the body's angular velocity.
#[inline]
pub fn centers_of_mass(length: &[f64; 2], q: &Vector2<f64>) -> [PointKinematics; 2] {
    centers_of_mass_from(length, q, &SegmentAngles::new(length, q))
}

/// [`centers_of_mass`] given the configuration's [`SegmentAngles`].
#[inline(always)]
pub fn centers_of_mass_from(
    length: &[f64; 2],
    q: &Vector2<f64>,
    angles: &SegmentAngles,
) -> [PointKinematics; 2] {
    let (l1, l2) = (length[0], length[1]);
    let [k1, k2] = &angles.kernels;
    let com1 = local_center_of_mass_from(k1, l1);
    let e1 = local_point_from(k1, l1);
    let com2 = local_center_of_mass_from(k2, l2);
    [
        on_segment1(&com1, q[0] * l1 / 2.0),
        on_segment2(&e1, k1.sin, k1.cos, l1, &com2, q[0] * l1 + q[1] * l2 / 2.0),
    ]
}

/// Jacobians of the bodies' angular velocities: `ω1 = (L1/2) q̇1`, `ω2 = L1 q̇1 + (L2/2) q̇2`
/// (the rate of the tangent angle at each arc's midpoint, DESIGN.md §4). Constant in `q`.
#[inline]
pub fn angular_jacobians(length: &[f64; 2]) -> [Vector2<f64>; 2] {
    [
        Vector2::new(length[0] / 2.0, 0.0),
        Vector2::new(length[0], length[1] / 2.0),
    ]
}

/// Tip angle `θ1 + θ2 = q1 L1 + q2 L2` (rad).
#[inline]
pub fn tip_angle(length: &[f64; 2], q: &Vector2<f64>) -> f64 {
    q[0] * length[0] + q[1] * length[1]
}
