//! Fixed-step RK4 on the state `x = (q, q̇)` and the step size it can afford (DESIGN.md §4).
//!
//! The cilium is overdamped and stiff: with mg-scale masses in glycerol the fast mode `M/D` is
//! ~0.1 ms, so explicit RK4 needs `dt ≲ 1e-4 s`. [`stable_step`] computes the largest stable
//! step from the eigenvalues of the linearized dynamics and RK4's stability polynomial, so a
//! simulator can say which step would work instead of returning NaNs.

use crate::dynamics::{forward_dynamics, ModelError};
use crate::params::CiliumParams;
use nalgebra::{Complex, Matrix4, Vector2, Vector4};

/// The mechanical state `(q, q̇)`: curvatures (1/m) and their rates (1/(m·s)).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct State {
    /// Curvatures `q`.
    pub q: Vector2<f64>,
    /// Curvature rates `q̇`.
    pub qd: Vector2<f64>,
}

impl State {
    /// A state at rest at curvature `q`.
    pub fn at_rest(q: Vector2<f64>) -> Self {
        Self {
            q,
            qd: Vector2::zeros(),
        }
    }

    /// True when all four components are finite.
    #[inline]
    pub fn is_finite(&self) -> bool {
        self.q[0].is_finite()
            && self.q[1].is_finite()
            && self.qd[0].is_finite()
            && self.qd[1].is_finite()
    }

    fn to_vector(self) -> Vector4<f64> {
        Vector4::new(self.q[0], self.q[1], self.qd[0], self.qd[1])
    }

    fn from_vector(v: &Vector4<f64>) -> Self {
        Self {
            q: Vector2::new(v[0], v[1]),
            qd: Vector2::new(v[2], v[3]),
        }
    }
}

/// A state that RK4 can combine: `self + k·h`.
pub trait Axpy: Copy {
    /// `self + k·h`.
    fn axpy(&self, k: &Self, h: f64) -> Self;
}

impl Axpy for State {
    #[inline]
    fn axpy(&self, k: &Self, h: f64) -> Self {
        State {
            q: self.q + k.q * h,
            qd: self.qd + k.qd * h,
        }
    }
}

/// One classical RK4 step of `ẋ = f(t, x)` from `(t, x)` over `dt`. `f` may fail; the first
/// error is returned.
#[inline]
pub fn rk4<S: Axpy, E>(
    x: &S,
    t: f64,
    dt: f64,
    mut f: impl FnMut(f64, &S) -> Result<S, E>,
) -> Result<S, E> {
    let half = 0.5 * dt;
    // The four stages in a loop, so that `f` has one call site: inlined there once (not four
    // times), what it computes from its captured parameters alone is hoisted out of the stages.
    // Measured on the 10-s RK4 loop: 10% fewer instructions, ~2% less time than four calls.
    let mut k = [*x; 4];
    for s in 0..4 {
        let (ts, stage) = match s {
            0 => (t, *x),
            1 => (t + half, x.axpy(&k[0], half)),
            2 => (t + half, x.axpy(&k[1], half)),
            _ => (t + dt, x.axpy(&k[2], dt)),
        };
        k[s] = f(ts, &stage)?;
    }
    let w = dt / 6.0;
    Ok(x.axpy(&k[0], w)
        .axpy(&k[1], 2.0 * w)
        .axpy(&k[2], 2.0 * w)
        .axpy(&k[3], w))
}

/// `ẋ = (q̇, q̈(q, q̇, P))`.
#[inline]
pub fn state_derivative(
    params: &CiliumParams,
    x: &State,
    pressure: &Vector2<f64>,
) -> Result<State, ModelError> {
    Ok(State {
        q: x.qd,
        qd: forward_dynamics(params, &x.q, &x.qd, pressure)?,
    })
}

/// Largest bending angle `|q_i L_i|` (rad) a sane state has: four full turns. Beyond it the
/// integration has exploded (an unstable step) or the input is absurd.
pub const MAX_BEND: f64 = 8.0 * core::f64::consts::PI;

/// Largest bending rate `|q̇_i L_i|` (rad/s) a sane state has; a 1-mm cilium in glycerol moves at
/// tens of rad/s, and an exploding RK4 step passes this within a few steps.
pub const MAX_BEND_RATE: f64 = 1e5;

/// Why one integration step failed.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum StepError {
    /// `dt` is not finite and > 0.
    InvalidStep,
    /// The dynamics could not be evaluated (non-finite input, singular mass matrix).
    Model(ModelError),
    /// The step produced a non-finite state.
    NonFinite,
    /// The step produced a state beyond [`MAX_BEND`] or [`MAX_BEND_RATE`]: the step is beyond
    /// RK4's stability limit ([`stable_step`] says which would work) or the input is absurd.
    Exploded,
}

impl core::fmt::Display for StepError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::InvalidStep => write!(f, "dt must be finite and > 0 (s)"),
            Self::Model(e) => write!(f, "dynamics: {e}"),
            Self::NonFinite => write!(f, "the step produced a non-finite state"),
            Self::Exploded => write!(
                f,
                "the step produced a state beyond {MAX_BEND:.1} rad or {MAX_BEND_RATE:e} rad/s \
                 per segment: dt is likely beyond RK4's stability limit (see stable_step)"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for StepError {}

impl From<ModelError> for StepError {
    fn from(e: ModelError) -> Self {
        Self::Model(e)
    }
}

/// Whether `x` is finite and within [`MAX_BEND`] and [`MAX_BEND_RATE`] for segment lengths
/// `length`.
#[inline]
pub fn is_sane(x: &State, length: &[f64; 2]) -> bool {
    x.is_finite()
        && (0..2).all(|i| {
            (x.q[i] * length[i]).abs() <= MAX_BEND && (x.qd[i] * length[i]).abs() <= MAX_BEND_RATE
        })
}

/// One classical RK4 step of length `dt` with the pressure held constant (zero-order hold).
///
/// Never returns a non-finite or exploded state: a bad `dt`, a failed dynamics evaluation, a
/// non-finite result and a state beyond [`MAX_BEND`]/[`MAX_BEND_RATE`] are typed errors.
///
/// # Example
/// ```
/// use nalgebra::Vector2;
/// use cilia::integrate::{rk4_step, State, StepError};
/// let p = cilia::CiliumParams::nominal();
/// let mut x = State::default();
/// for _ in 0..40_000 {
///     x = rk4_step(&p, &x, &Vector2::new(60e3, 70e3), 5e-5).unwrap();
/// }
/// // After 2 s (25 time constants) the cilium sits at q = A P / K.
/// assert!((x.q[0] - p.area[0] * 60e3 / p.stiffness[0]).abs() < 1e-6 * x.q[0]);
/// // A negative step, or one far beyond the stability limit, is an error, never NaN.
/// assert_eq!(rk4_step(&p, &x, &Vector2::zeros(), -5e-5), Err(StepError::InvalidStep));
/// assert!(rk4_step(&p, &x, &Vector2::zeros(), 1e3).is_err());
/// ```
#[inline]
pub fn rk4_step(
    params: &CiliumParams,
    x: &State,
    pressure: &Vector2<f64>,
    dt: f64,
) -> Result<State, StepError> {
    if !(dt.is_finite() && dt > 0.0) {
        return Err(StepError::InvalidStep);
    }
    let next = rk4(x, 0.0, dt, |_, s| state_derivative(params, s, pressure))?;
    if !next.is_finite() {
        return Err(StepError::NonFinite);
    }
    if !is_sane(&next, &params.length) {
        return Err(StepError::Exploded);
    }
    Ok(next)
}

/// Jacobian `∂ẋ/∂x` (4×4) at `x` of the dynamics driven by `pressure(x)` (a held pressure, or
/// a control law evaluated at the perturbed state for a closed loop), by central differences.
pub fn linearize(
    params: &CiliumParams,
    x: &State,
    mut pressure: impl FnMut(&State) -> Option<Vector2<f64>>,
) -> Result<Matrix4<f64>, ModelError> {
    let base = x.to_vector();
    let scale = 1.0 / params.total_length();
    let mut a = Matrix4::zeros();
    let mut f = |v: &Vector4<f64>| -> Result<Vector4<f64>, ModelError> {
        let s = State::from_vector(v);
        let p = pressure(&s).ok_or(ModelError::NonFiniteInput)?;
        Ok(state_derivative(params, &s, &p)?.to_vector())
    };
    for j in 0..4 {
        // q̇ gets a step in the units of q per the fastest physical time scale.
        let unit = if j < 2 { scale } else { scale * 1e3 };
        let h = 1e-6 * base[j].abs().max(unit);
        let mut plus = base;
        let mut minus = base;
        plus[j] += h;
        minus[j] -= h;
        a.set_column(j, &((f(&plus)? - f(&minus)?) / (2.0 * h)));
    }
    Ok(a)
}

/// `|R(z)|` for RK4's stability polynomial `R(z) = 1 + z + z²/2 + z³/6 + z⁴/24`.
fn rk4_amplification(z: Complex<f64>) -> f64 {
    let r = Complex::new(1.0, 0.0)
        + z * (Complex::new(1.0, 0.0) + z * (0.5 + z * (1.0 / 6.0 + z / 24.0)));
    crate::math::hypot(r.re, r.im)
}

fn magnitude(z: &Complex<f64>) -> f64 {
    crate::math::hypot(z.re, z.im)
}

/// Largest `h` with `|R(h λ)| ≤ 1` on the whole ray `(0, h]` (∞ for `λ = 0`).
fn rk4_step_limit(lambda: Complex<f64>) -> f64 {
    let mag = magnitude(&lambda);
    if mag == 0.0 || !mag.is_finite() {
        return f64::INFINITY;
    }
    // RK4's region reaches |z| ≈ 2.8 on the real and imaginary axes: scan, then bisect.
    let step = 0.01 / mag;
    let mut lo = 0.0;
    let mut hi = f64::INFINITY;
    for k in 1..=400 {
        let h = step * k as f64;
        if rk4_amplification(lambda * h) > 1.0 + 1e-12 {
            hi = h;
            break;
        }
        lo = h;
    }
    if !hi.is_finite() {
        return hi;
    }
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if rk4_amplification(lambda * mid) > 1.0 + 1e-12 {
            hi = mid;
        } else {
            lo = mid;
        }
    }
    lo
}

/// Whether an RK4 step `dt` is stable at `x` for the dynamics driven by `pressure(x)`: every
/// decaying mode of the linearized dynamics has `|R(dt·λ)| ≤ 1`. Much cheaper than
/// [`stable_step_with`] (no search for the boundary), for checks along a run.
pub fn step_is_stable(
    params: &CiliumParams,
    x: &State,
    dt: f64,
    pressure: impl FnMut(&State) -> Option<Vector2<f64>>,
) -> Result<bool, ModelError> {
    let a = linearize(params, x, pressure)?;
    if !a.iter().all(|v| v.is_finite()) {
        return Err(ModelError::NonFiniteInput);
    }
    let eig = a.complex_eigenvalues();
    let growth_tol = 1e-9 * eig.iter().map(magnitude).fold(0.0, f64::max);
    Ok(eig
        .iter()
        .filter(|l| l.re <= growth_tol)
        .all(|l| rk4_amplification(*l * dt) <= 1.0 + 1e-12))
}

/// The stability estimate of the linearized dynamics at one state.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StepLimit {
    /// Largest RK4 step on the stability boundary of the stiffest decaying mode (s).
    pub boundary: f64,
    /// A step with a 20% margin, `0.8 · boundary` (s): what to use.
    pub recommended: f64,
    /// Magnitude of the stiffest eigenvalue (1/s).
    pub fastest_rate: f64,
    /// True when some mode grows (positive real part): the physics, not the step, is unstable.
    pub has_growing_mode: bool,
}

/// Largest stable RK4 step at `x` with the pressure held at `P`, from the eigenvalues of the
/// linearized dynamics.
///
/// # Example
/// ```
/// use nalgebra::Vector2;
/// use cilia::integrate::{stable_step, State};
/// let p = cilia::CiliumParams::nominal();
/// let limit = stable_step(&p, &State::default(), &Vector2::zeros()).unwrap();
/// // The default cilium is stiff (fast mode ~4e4 1/s): RK4 needs dt ≲ 5e-5 s.
/// assert!(limit.recommended > 3e-5 && limit.recommended < 1e-4);
/// ```
pub fn stable_step(
    params: &CiliumParams,
    x: &State,
    pressure: &Vector2<f64>,
) -> Result<StepLimit, ModelError> {
    stable_step_with(params, x, |_| Some(*pressure))
}

/// [`stable_step`] for dynamics driven by `pressure(x)`: a control law evaluated inside the
/// integrator (continuous-time control), whose feedback changes the stiffness.
pub fn stable_step_with(
    params: &CiliumParams,
    x: &State,
    pressure: impl FnMut(&State) -> Option<Vector2<f64>>,
) -> Result<StepLimit, ModelError> {
    let a = linearize(params, x, pressure)?;
    if !a.iter().all(|v| v.is_finite()) {
        return Err(ModelError::NonFiniteInput);
    }
    let eig = a.complex_eigenvalues();
    let mut boundary = f64::INFINITY;
    let mut fastest: f64 = 0.0;
    let mut growing = false;
    let growth_tol = 1e-9 * eig.iter().map(magnitude).fold(0.0, f64::max);
    for lambda in eig.iter() {
        fastest = fastest.max(magnitude(lambda));
        if lambda.re > growth_tol {
            growing = true;
            continue;
        }
        boundary = boundary.min(rk4_step_limit(*lambda));
    }
    Ok(StepLimit {
        boundary,
        recommended: 0.8 * boundary,
        fastest_rate: fastest,
        has_growing_mode: growing,
    })
}
