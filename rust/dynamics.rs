//! Lumped-mass dynamics of the cilium, eq. (1) of the paper (DESIGN.md §4):
//!
//! `M(q) q̈ + C(q, q̇) q̇ + K q + D(q) q̇ + G(q) = A P`.
//!
//! Each segment's mass sits at the geometric centre of mass of its arc (not the chord midpoint
//! of the rigid RPPR chain), plus a rotational inertia about it. `C` comes from the Christoffel
//! symbols of `M`, so that `Ṁ − 2C` is skew-symmetric. `G` is gravity with buoyancy, zero unless
//! [`CiliumParams::gravity`] is set (the paper has none: PDMS is near-buoyant in glycerol).

use crate::drag::unit_drag_matrix;
use crate::inertia::{inertial_terms, InertialTerms};
use crate::kinematics::{angular_jacobians, centers_of_mass, centers_of_mass_from, SegmentAngles};
use crate::params::{CiliumParams, DampingModel};
use core::fmt;
use nalgebra::{Matrix2, Vector2};

/// Why a dynamics evaluation could not produce a finite answer.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ModelError {
    /// An input (`q`, `q̇` or `P`) was NaN or infinite.
    NonFiniteInput,
    /// The mass matrix was not positive definite (only with invalid parameters).
    SingularMassMatrix,
    /// The inputs are finite but so large that the model's terms overflow (e.g. `|q| ~ 1e300`).
    Overflow,
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFiniteInput => write!(f, "non-finite curvature, rate or pressure"),
            Self::SingularMassMatrix => write!(f, "mass matrix is not positive definite"),
            Self::Overflow => write!(
                f,
                "curvature, rate or pressure so large that the model overflows"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ModelError {}

/// `M(q)` and its partial derivatives `∂M/∂q_k`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MassMatrix {
    /// `M(q)` (kg·m⁴), symmetric positive definite.
    pub m: Matrix2<f64>,
    /// `[∂M/∂q1, ∂M/∂q2]`.
    pub gradient: [Matrix2<f64>; 2],
    /// Generalized gravity force `G(q) = −Σ m_eff,i J_ciᵀ g` (zero without gravity).
    pub gravity: Vector2<f64>,
}

/// `M = Σ (m_i + m_added,i) J_ciᵀ J_ci + I_i J_ωiᵀ J_ωi` with its gradient (and the gravity force, which needs
/// the same centre-of-mass Jacobians).
///
/// # Example
/// ```
/// use nalgebra::Vector2;
/// let p = cilia::CiliumParams::nominal();
/// let m = cilia::dynamics::mass_matrix(&p, &Vector2::new(100.0, 200.0)).m;
/// assert!((m - m.transpose()).norm() == 0.0 && m.determinant() > 0.0);
/// ```
#[inline]
pub fn mass_matrix(params: &CiliumParams, q: &Vector2<f64>) -> MassMatrix {
    mass_matrix_from(params, q, &SegmentAngles::new(&params.length, q))
}

/// [`mass_matrix`] given the configuration's [`SegmentAngles`] (shared with the tip kinematics
/// at the same `q`).
#[inline(always)]
pub fn mass_matrix_from(
    params: &CiliumParams,
    q: &Vector2<f64>,
    angles: &SegmentAngles,
) -> MassMatrix {
    let coms = centers_of_mass_from(&params.length, q, angles);
    let omegas = angular_jacobians(&params.length);
    let mut m = Matrix2::zeros();
    let mut gradient = [Matrix2::zeros(); 2];
    let mut gravity = Vector2::zeros();
    let g = Vector2::new(params.gravity[0], params.gravity[1]);
    for i in 0..2 {
        let j = &coms[i].jacobian;
        let mi = params.inertial_mass(i);
        m += j.transpose() * j * mi + omegas[i] * omegas[i].transpose() * params.inertia[i];
        for (k, grad) in gradient.iter_mut().enumerate() {
            let h = &coms[i].jacobian_gradient[k];
            let t = h.transpose() * j;
            *grad += (t + t.transpose()) * mi;
        }
        if params.has_gravity() {
            gravity -= j.transpose() * g * params.buoyant_mass(i);
        }
    }
    MassMatrix {
        m,
        gradient,
        gravity,
    }
}

/// Coriolis/centrifugal matrix from the Christoffel symbols of the first kind:
/// `C_ij = Σ_k ½ (∂_k M_ij + ∂_j M_ik − ∂_i M_jk) q̇_k`.
#[inline]
pub fn coriolis_from(mass: &MassMatrix, qd: &Vector2<f64>) -> Matrix2<f64> {
    let dm = &mass.gradient;
    let mut c = Matrix2::zeros();
    for i in 0..2 {
        for j in 0..2 {
            let mut cij = 0.0;
            for k in 0..2 {
                cij += 0.5 * (dm[k][(i, j)] + dm[j][(i, k)] - dm[i][(j, k)]) * qd[k];
            }
            c[(i, j)] = cij;
        }
    }
    c
}

/// `C(q, q̇)`.
#[inline]
pub fn coriolis(params: &CiliumParams, q: &Vector2<f64>, qd: &Vector2<f64>) -> Matrix2<f64> {
    coriolis_from(&mass_matrix(params, q), qd)
}

/// The generalized damping matrix `D(q)` of the configured [`DampingModel`].
#[inline]
pub fn damping_matrix(params: &CiliumParams, q: &Vector2<f64>) -> Matrix2<f64> {
    match params.damping_model {
        DampingModel::Diagonal => Matrix2::new(
            params.diagonal_damping(0, q[0]),
            0.0,
            0.0,
            params.diagonal_damping(1, q[1]),
        ),
        DampingModel::FullDrag => unit_drag_matrix(&params.length, q) * params.drag_coefficient,
    }
}

/// `K q`.
#[inline]
pub fn elastic_force(params: &CiliumParams, q: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(params.stiffness[0] * q[0], params.stiffness[1] * q[1])
}

/// `A P`.
#[inline]
pub fn actuation_force(params: &CiliumParams, pressure: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(params.area[0] * pressure[0], params.area[1] * pressure[1])
}

/// Inverse dynamics: the generalized force `A P = M q̈ + C q̇ + K q + D q̇ + G` that produces
/// the acceleration `q̈` (N·m²). Divide by `a_i` for the pressures.
#[inline]
pub fn inverse_dynamics(
    params: &CiliumParams,
    q: &Vector2<f64>,
    qd: &Vector2<f64>,
    qdd: &Vector2<f64>,
) -> Vector2<f64> {
    let inertial = inertial_terms(params, q, qd);
    inertial.m * qdd
        + inertial.coriolis_force
        + elastic_force(params, q)
        + damping_matrix(params, q) * qd
        + inertial.gravity
}

/// Forward dynamics `q̈ = M⁻¹ (A P − C q̇ − K q − D q̇ − G)`.
///
/// Allocation-free and panic-free; non-finite inputs give an error instead of NaN.
///
/// # Example
/// ```
/// use approx::assert_relative_eq;
/// use nalgebra::Vector2;
/// let p = cilia::CiliumParams::nominal();
/// // At the quasi-static equilibrium q = A P / K and rest, the acceleration vanishes.
/// let pressure = Vector2::new(60e3, 70e3);
/// let q = Vector2::new(p.area[0] * 60e3 / p.stiffness[0], p.area[1] * 70e3 / p.stiffness[1]);
/// let qdd = cilia::dynamics::forward_dynamics(&p, &q, &Vector2::zeros(), &pressure).unwrap();
/// assert_relative_eq!(qdd.norm(), 0.0, epsilon = 1e-6);
/// ```
// Always inlined: its one call site in RK4's stage loop (`integrate::rk4`) then computes what
// depends on the parameters alone once per step (measured: 10% fewer instructions on the 10-s
// RK4 loop; inlining it at four call sites instead made that loop slower).
#[inline(always)]
pub fn forward_dynamics(
    params: &CiliumParams,
    q: &Vector2<f64>,
    qd: &Vector2<f64>,
    pressure: &Vector2<f64>,
) -> Result<Vector2<f64>, ModelError> {
    // forward_dynamics_from checks the inputs' finiteness.
    let inertial = inertial_terms(params, q, qd);
    forward_dynamics_from(
        params,
        &inertial,
        &damping_matrix(params, q),
        q,
        qd,
        pressure,
    )
}

/// [`forward_dynamics`] with the [`InertialTerms`] and `D(q)` already evaluated at `(q, q̇)`,
/// for a caller that needs them too (the stage matrix of [`crate::rosenbrock`]): the same
/// result, without evaluating them twice.
#[inline]
pub fn forward_dynamics_from(
    params: &CiliumParams,
    inertial: &InertialTerms,
    damping: &Matrix2<f64>,
    q: &Vector2<f64>,
    qd: &Vector2<f64>,
    pressure: &Vector2<f64>,
) -> Result<Vector2<f64>, ModelError> {
    let force = actuation_force(params, pressure)
        - inertial.coriolis_force
        - elastic_force(params, q)
        - damping * qd
        - inertial.gravity;
    match solve_spd(&inertial.m, &force) {
        // A non-finite input or term cannot give a finite solution (IEEE arithmetic keeps an
        // infinity or NaN; only dividing by one gives a finite number, and `det` is checked
        // finite), so the checks below run only on failure, to say which it was.
        Some(x) => Ok(x),
        None => Err(diagnose(q, qd, pressure, &inertial.m, &force)),
    }
}

/// Why [`forward_dynamics_from`] found no finite solution.
#[cold]
fn diagnose(
    q: &Vector2<f64>,
    qd: &Vector2<f64>,
    pressure: &Vector2<f64>,
    m: &Matrix2<f64>,
    force: &Vector2<f64>,
) -> ModelError {
    if !(all_finite(q) && all_finite(qd) && all_finite(pressure)) {
        return ModelError::NonFiniteInput;
    }
    // M is symmetric: three entries to check.
    let mass_finite = m[(0, 0)].is_finite() && m[(0, 1)].is_finite() && m[(1, 1)].is_finite();
    if !(mass_finite && all_finite(force)) {
        return ModelError::Overflow;
    }
    ModelError::SingularMassMatrix
}

/// Kinetic energy `½ q̇ᵀ M q̇` (J).
pub fn kinetic_energy(params: &CiliumParams, q: &Vector2<f64>, qd: &Vector2<f64>) -> f64 {
    0.5 * qd.dot(&(mass_matrix(params, q).m * qd))
}

/// Potential energy: elastic `½ qᵀ K q` plus buoyancy-corrected gravity `−Σ m_eff,i g·c_i` (J).
pub fn potential_energy(params: &CiliumParams, q: &Vector2<f64>) -> f64 {
    let elastic = 0.5 * (params.stiffness[0] * q[0] * q[0] + params.stiffness[1] * q[1] * q[1]);
    if !params.has_gravity() {
        return elastic;
    }
    let coms = centers_of_mass(&params.length, q);
    let g = Vector2::new(params.gravity[0], params.gravity[1]);
    elastic
        - (0..2)
            .map(|i| params.buoyant_mass(i) * g.dot(&coms[i].position))
            .sum::<f64>()
}

/// Solves `M x = b` for a 2×2 symmetric positive definite `M`; `None` if it is not.
#[inline]
pub(crate) fn solve_spd(m: &Matrix2<f64>, b: &Vector2<f64>) -> Option<Vector2<f64>> {
    let det = m[(0, 0)] * m[(1, 1)] - m[(0, 1)] * m[(1, 0)];
    if !(det > 0.0 && m[(0, 0)] > 0.0 && det.is_finite()) {
        return None;
    }
    let inv = 1.0 / det;
    let x = Vector2::new(
        (m[(1, 1)] * b[0] - m[(0, 1)] * b[1]) * inv,
        (m[(0, 0)] * b[1] - m[(1, 0)] * b[0]) * inv,
    );
    all_finite(&x).then_some(x)
}

#[inline]
pub(crate) fn all_finite(v: &Vector2<f64>) -> bool {
    v[0].is_finite() && v[1].is_finite()
}
