//! A stiff-aware step beside RK4 (which stays the paper's reference): ROS2, the two-stage
//! linearly implicit Rosenbrock–W method of Verwer, Spee, Blom and Hundsdorfer (SIAM J. Sci.
//! Comput. 20, 1999), order 2 for *any* approximation `J` of the Jacobian and L-stable with
//! `γ = 1 + 1/√2` where `J` holds the stiff modes (DESIGN.md §4).
//!
//! The lumped cilium is stiff in one place only: its fastest mode is inertia against drag,
//! `M⁻¹D` (~4e4 1/s on the default cilium), which forces RK4 below ~6.8e-5 s although the motion
//! lives at 10–100 ms. The Jacobian of `ẋ = (q̇, q̈)` is `[[0, I], [∂q̈/∂q, ∂q̈/∂q̇]]` with
//! `∂q̈/∂q̇ = −M⁻¹(D + ∂(C q̇)/∂q̇)` and `∂q̈/∂q = −M⁻¹(K + ∂(D q̇ + C q̇ + G − M q̈)/∂q)`.
//! The step uses `J = [[0, I], [−M⁻¹K, −M⁻¹D]]` at the step's start: it holds the stiff
//! inertia–drag mode and the elastic one exactly; the left-out terms are quadratic in `q̇` (the
//! Coriolis ones, Re ≪ 1) or carry `∂D/∂q · q̇` and `∂G/∂q`, slow next to `M⁻¹D`. A W-method
//! keeps its order with them left out.
//!
//! With that `J`, the linear system `(I − γhJ) k = r` of each stage reduces to one symmetric
//! positive definite 2×2 system: with `k = (k_q, k_v)`, `r = (r_q, r_v)`,
//! `(M + γhD + γ²h²K) k_v = M r_v − γhK r_q` and `k_q = r_q + γh k_v`. Its matrix is the same for
//! both stages; nothing is inverted but it.
//!
//! ROS2 (autonomous form; the pressure is sampled at the step's start and end):
//! `W k₁ = f(tₙ, xₙ)`, `W k₂ = f(tₙ₊₁, xₙ + h k₁) − 2k₁`, `xₙ₊₁ = xₙ + (3/2)h k₁ + (1/2)h k₂`.
//!
//! Allocation-free and panic-free, like the rest of the per-step path.

use crate::dynamics::{damping_matrix, forward_dynamics_from, ModelError};
use crate::inertia::inertial_terms;
use crate::integrate::{is_sane, state_derivative, State, StepError};
use crate::params::CiliumParams;
use nalgebra::{Matrix2, Vector2};

/// `γ = 1 + 1/√2`: ROS2's L-stable choice.
pub const GAMMA: f64 = 1.0 + core::f64::consts::FRAC_1_SQRT_2;

/// The stage matrix at one state: `M + γhD + γ²h²K` inverted, with `M`, `K` and `γh` kept to
/// form the right-hand sides.
struct StageSystem {
    inverse: Matrix2<f64>,
    mass: Matrix2<f64>,
    stiffness: Vector2<f64>,
    gamma_h: f64,
}

impl StageSystem {
    fn new(
        params: &CiliumParams,
        mass: Matrix2<f64>,
        damping: &Matrix2<f64>,
        dt: f64,
    ) -> Result<Self, StepError> {
        let stiffness = Vector2::new(params.stiffness[0], params.stiffness[1]);
        let gamma_h = GAMMA * dt;
        let s = mass + damping * gamma_h + Matrix2::from_diagonal(&stiffness) * (gamma_h * gamma_h);
        let inverse = s
            .try_inverse()
            .ok_or(StepError::Model(ModelError::SingularMassMatrix))?;
        Ok(Self {
            inverse,
            mass,
            stiffness,
            gamma_h,
        })
    }

    /// `k` with `(I − γhJ) k = r`.
    #[inline]
    fn solve(&self, r: &State) -> State {
        let rhs = self.mass * r.qd - self.stiffness.component_mul(&r.q) * self.gamma_h;
        let qd = self.inverse * rhs;
        State {
            q: r.q + qd * self.gamma_h,
            qd,
        }
    }
}

/// One ROS2 step of length `dt` with the pressure `start` at the step's start and `end` at its
/// end (equal for a held pressure, as a sampled valve controller gives).
///
/// Errors as [`crate::integrate::rk4_step`]'s: a bad `dt`, a failed dynamics evaluation, a
/// non-finite or exploded result.
///
/// # Example
/// ```
/// use nalgebra::Vector2;
/// use cilia::integrate::{rk4_step, State};
/// use cilia::rosenbrock::ros2_step;
/// let p = cilia::CiliumParams::nominal();
/// let pressure = Vector2::new(60e3, 70e3);
/// // The valve controller's 1-ms period as the step: RK4 explodes there, ROS2 does not.
/// assert!(rk4_step(&p, &State::default(), &pressure, 1e-3).is_err());
/// let mut x = State::default();
/// for _ in 0..2000 {
///     x = ros2_step(&p, &x, &pressure, &pressure, 1e-3).unwrap();
/// }
/// // After 2 s the cilium sits at q = A P / K, as with RK4 at 5e-5 s.
/// assert!((x.q[0] - p.area[0] * 60e3 / p.stiffness[0]).abs() < 1e-6 * x.q[0]);
/// ```
#[inline]
pub fn ros2_step(
    params: &CiliumParams,
    x: &State,
    start: &Vector2<f64>,
    end: &Vector2<f64>,
    dt: f64,
) -> Result<State, StepError> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(StepError::InvalidStep);
    }
    // M(q) and D(q) at the step's start serve both the first stage's derivative and the stage
    // matrix; the derivative checks the state and pressure (a typed error for NaN input).
    let inertial = inertial_terms(params, &x.q, &x.qd);
    let damping = damping_matrix(params, &x.q);
    let f0 = State {
        q: x.qd,
        qd: forward_dynamics_from(params, &inertial, &damping, &x.q, &x.qd, start)?,
    };
    let system = StageSystem::new(params, inertial.m, &damping, dt)?;
    let k1 = system.solve(&f0);
    let stage = State {
        q: x.q + k1.q * dt,
        qd: x.qd + k1.qd * dt,
    };
    let f1 = state_derivative(params, &stage, end)?;
    let k2 = system.solve(&State {
        q: f1.q - k1.q * 2.0,
        qd: f1.qd - k1.qd * 2.0,
    });
    let next = State {
        q: x.q + (k1.q * 1.5 + k2.q * 0.5) * dt,
        qd: x.qd + (k1.qd * 1.5 + k2.qd * 0.5) * dt,
    };
    if !next.is_finite() {
        return Err(StepError::NonFinite);
    }
    if !is_sane(&next, &params.length) {
        return Err(StepError::Exploded);
    }
    Ok(next)
}
