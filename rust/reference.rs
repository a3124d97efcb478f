//! The first stage of the controller: the closed-loop inverse kinematics (CLIK) reference
//! generator of eq. (4), corrected (DESIGN.md §6).
//!
//! As printed, `q̄' = J⁻¹[x̄' − κ(x̄ − h(q̄))]` makes the tip error grow as `e^{κt}`. The
//! stable law is `q̄' = J⁻¹(q̄)[x̄' + κ(x̄ − h(q̄))]`, under which `x̄ − h(q̄)` decays as
//! `e^{−κt}`. The printed acceleration also has `x̄''` where `J q̄'` belongs; differentiating the
//! corrected law gives `q̄'' = J⁻¹[x̄'' − κ²(x̄ − h)] − J⁻¹ J̇ q̄'`.
//!
//! `J_tip` is singular at the straight pose (rank 1) and along `L1 θ1 + (2L1 + L2) θ2 ≈ 0`
//! (DESIGN.md §3). Instead of `J⁻¹` the generator uses damped least squares,
//! `q̄' = (JᵀJ + λ²I)⁻¹ Jᵀ u`, `u = x̄' + κ(x̄ − h)`, with `λ² = 0` while the smallest singular
//! value of `J` is above a threshold and growing smoothly (C¹) to `λ_max²` at a singular `J`.
//! `q̄''` is the exact time derivative of that expression (including `dλ²/dt`), so it matches
//! finite differences of `q̄'` everywhere, and equals the formula above where `λ = 0`.

use crate::kinematics::{tip, tip_from, tip_position_from, SegmentAngles};
use crate::math::{exp, sqrt};
use crate::trajectory::{BranchPoint, PathSample, TipPath};
use nalgebra::{Matrix2, Vector2};

/// Which space the reference converges in.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ReferenceMode {
    /// The paper's eq. (4), corrected: closed-loop inverse kinematics in tip space. Near the
    /// straight pose it can settle on the unreachable branch (DESIGN.md §10).
    Tip,
    /// Convergence in curvature space to the path's own branch `q_b(t)` (for paths that know
    /// it, see [`crate::branch`]; others fall back to [`ReferenceMode::Tip`]):
    /// `q̄' = q_b' + κ (q_b − q̄)`, solved exactly, so the reference never leaves the reachable
    /// branch, has no singularity and costs the same for any interval.
    Curvature,
}

/// Settings of the reference generator.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClikConfig {
    /// Where the reference converges: [`ReferenceMode::Tip`] (the paper) by default.
    pub mode: ReferenceMode,
    /// Tip error convergence rate `κ` (1/s); the paper uses 10. In curvature mode it is the
    /// rate at which `q̄` converges to the branch.
    pub kappa: f64,
    /// Damping switches on when `σ_min(J) < singular_threshold · (L1 + L2)² / 2`. The design loop
    /// never comes near it; the straight pose is at `σ_min = 0`.
    pub singular_threshold: f64,
    /// Largest internal integration step (s); longer intervals between calls are sub-stepped.
    pub max_step: f64,
    /// Most sub-steps one call may take before it reports [`ReferenceError::StepTooLong`]: a
    /// bound on the work of one update (64 rate evaluations, ~10 µs), so that a gap in the
    /// update times cannot make one update overrun a real-time loop.
    pub max_substeps: usize,
}

impl Default for ClikConfig {
    fn default() -> Self {
        Self {
            mode: ReferenceMode::Tip,
            kappa: 10.0,
            singular_threshold: 0.02,
            max_step: 2e-3,
            max_substeps: 64,
        }
    }
}

impl ClikConfig {
    /// Longest interval between two updates the reference integrates (s):
    /// `max_substeps · max_step`, 0.128 s by default (controllers at ≥ 8 Hz).
    pub fn max_interval(&self) -> f64 {
        self.max_step * self.max_substeps as f64
    }
}

/// The reference generator's memory: `q̄` at time `t` and everything last computed for it
/// (its rates are what the next Taylor step integrates with).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ClikState {
    /// Time of the sample (s).
    pub t: f64,
    /// `q̄`, `q̄'`, `q̄''` and the rest at `t`.
    pub sample: ReferenceSample,
    /// Curvature mode: `q_b(t) − q̄(t)`, which decays as `e^{−κt}` (zero in tip mode).
    pub offset: Vector2<f64>,
}

/// What the pressure law needs from the reference at one time, and the segment lengths `q̄` is
/// for. What is only reported (the reference's tip `h(q̄)`, the condition number of
/// `J_tip(q̄)`) is computed on request ([`ReferenceSample::tip`], [`ReferenceSample::condition`]),
/// not at every update: a recorder asks at its record rate, a valve controller never. The desired
/// tip is the path's ([`crate::Controller::desired_tip`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReferenceSample {
    /// `q̄` (1/m).
    pub q: Vector2<f64>,
    /// `q̄'`.
    pub qd: Vector2<f64>,
    /// `q̄''`.
    pub qdd: Vector2<f64>,
    /// Damping `λ²` used by the damped least squares (m⁴); 0 away from singularities and in
    /// curvature mode.
    pub damping: f64,
    /// Segment lengths of the model the reference is computed for (m).
    pub length: [f64; 2],
}

impl ReferenceSample {
    /// Tip of the reference, `h(q̄)` (m), with the model's lengths.
    #[inline]
    pub fn tip(&self) -> Vector2<f64> {
        tip_position_from(&self.length, &SegmentAngles::new(&self.length, &self.q))
    }

    /// Condition number `σ_max/σ_min` of `J_tip(q̄)` (∞ at a singular pose).
    #[inline]
    pub fn condition(&self) -> f64 {
        SingularValues::of(&tip(&self.length, &self.q).jacobian).condition()
    }
}

/// Why the reference generator could not advance.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ReferenceError {
    /// Time went backwards between two calls.
    TimeWentBackwards,
    /// The interval since the last call needs more than `max_substeps` sub-steps. The reference
    /// is left as it was: restart it at the measured state (the controller's `start`) after a
    /// pause, or update more often.
    StepTooLong {
        /// The interval since the last update (s).
        interval: f64,
        /// [`ClikConfig::max_interval`] (s).
        limit: f64,
    },
    /// The reference became non-finite (only with invalid settings or paths).
    NonFinite,
}

impl core::fmt::Display for ReferenceError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::TimeWentBackwards => write!(f, "controller time went backwards"),
            Self::StepTooLong { interval, limit } => write!(
                f,
                "the {interval:.4} s since the last controller update exceed the {limit:.4} s \
                 the reference integrates in one update; restart the controller at the \
                 measured state after a pause (start(); reset() from Python), or update it \
                 more often"
            ),
            Self::NonFinite => write!(f, "reference became non-finite"),
        }
    }
}

/// The eigenvalues `μ_min ≤ μ_max` of `JᵀJ` (the squared singular values of a 2×2 `J`) from
/// `JᵀJ` and `det J`, robust for a nearly singular `J`.
#[derive(Clone, Copy, Debug)]
struct SingularValues {
    mu_min: f64,
    mu_max: f64,
    /// `|det J| = σ_min σ_max`.
    det_abs: f64,
    /// `JᵀJ` as `(a, b, c)` = `(G11, G12, G22)`.
    gram: (f64, f64, f64),
}

impl SingularValues {
    #[inline]
    fn of(j: &Matrix2<f64>) -> Self {
        let g = j.transpose() * j;
        let (a, b, c) = (g[(0, 0)], g[(0, 1)], g[(1, 1)]);
        // The entries are ~L⁴ ≈ 1e-10 m⁴: squaring them cannot overflow or underflow.
        let half = 0.5 * (a - c);
        let r = sqrt(half * half + b * b);
        let mu_max = 0.5 * (a + c) + r;
        let det = j.determinant();
        // μ_min = det(JᵀJ)/μ_max = det(J)²/μ_max avoids the cancellation in mean − r.
        let mu_min = if mu_max > 0.0 {
            det * det / mu_max
        } else {
            0.0
        };
        Self {
            mu_min,
            mu_max,
            det_abs: det.abs(),
            gram: (a, b, c),
        }
    }

    /// Unit eigenvector of `JᵀJ` for `μ_min`: the larger-norm of its two equivalent forms.
    /// Only the damped least squares near a singularity needs it.
    #[inline]
    fn v_min(&self) -> Vector2<f64> {
        let (a, b, c) = self.gram;
        let v1 = Vector2::new(b, self.mu_min - a);
        let v2 = Vector2::new(self.mu_min - c, b);
        let v = if v1.norm_squared() >= v2.norm_squared() {
            v1
        } else {
            v2
        };
        let n = v.norm();
        if n > 0.0 {
            v / n
        } else {
            Vector2::new(1.0, 0.0)
        }
    }

    /// Condition number `σ_max/σ_min = μ_max/|det J|` (∞ at a singular pose).
    #[inline]
    fn condition(&self) -> f64 {
        if self.det_abs > 0.0 {
            self.mu_max / self.det_abs
        } else {
            f64::INFINITY
        }
    }
}

/// `q̄'` and `q̄''` at `(q̄, t)` for the path: the right-hand side of eq. (4) and its derivative.
///
/// # Example
/// ```
/// use approx::assert_relative_eq;
/// use cilia::{reference::{clik_rates, ClikConfig}, trajectory::TipPath, TipLoop};
/// let l = cilia::CiliumParams::nominal().length;
/// let path = TipLoop::design(l, 0.5).unwrap();
/// // Start on the path: then J q̄' = x̄' exactly.
/// let q = nalgebra::Vector2::new(1.35 / l[0], 0.8 / l[1]);
/// let r = clik_rates(&l, &ClikConfig::default(), &path, 0.0, &q);
/// let x = path.sample(0.0);
/// assert_relative_eq!(r.tip(), x.position, max_relative = 1e-12);
/// let j = cilia::kinematics::tip(&l, &q).jacobian;
/// assert_relative_eq!(j * r.qd, x.velocity, max_relative = 1e-9);
/// ```
#[inline]
pub fn clik_rates<P: TipPath + ?Sized>(
    length: &[f64; 2],
    cfg: &ClikConfig,
    path: &P,
    t: f64,
    q: &Vector2<f64>,
) -> ReferenceSample {
    clik_rates_at(length, cfg, path, t, q, &SegmentAngles::new(length, q))
}

/// [`clik_rates`] given `q̄`'s [`SegmentAngles`].
#[inline(always)]
fn clik_rates_at<P: TipPath + ?Sized>(
    length: &[f64; 2],
    cfg: &ClikConfig,
    path: &P,
    t: f64,
    q: &Vector2<f64>,
    angles: &SegmentAngles,
) -> ReferenceSample {
    let x: PathSample = path.sample(t);
    let k = tip_from(length, q, angles);
    let j = k.jacobian;
    let jt = j.transpose();
    let err = x.position - k.position;
    let u = x.velocity + err * cfg.kappa;

    let sing = SingularValues::of(&j);
    let sigma_ref = 0.5 * (length[0] + length[1]) * (length[0] + length[1]);
    let lambda_max = cfg.singular_threshold * sigma_ref;
    let mu_thr = lambda_max * lambda_max;
    let (damping, ddamping_dmu) = if sing.mu_min < mu_thr && mu_thr > 0.0 {
        let w = 1.0 - sing.mu_min / mu_thr;
        (mu_thr * w * w, -2.0 * w)
    } else {
        (0.0, 0.0)
    };
    let g = jt * j + Matrix2::identity() * damping;
    let g_inv = inverse2(&g);
    let qd = g_inv * (jt * u);

    let jdot = k.jacobian_derivative(&qd);
    let gdot0 = jdot.transpose() * j + jt * jdot;
    let damping_rate = if ddamping_dmu == 0.0 {
        0.0
    } else {
        let v_min = sing.v_min();
        ddamping_dmu * v_min.dot(&(gdot0 * v_min))
    };
    let udot = x.acceleration + (x.velocity - j * qd) * cfg.kappa;
    let rhs = jdot.transpose() * u + jt * udot - (gdot0 + Matrix2::identity() * damping_rate) * qd;
    let qdd = g_inv * rhs;
    ReferenceSample {
        q: *q,
        qd,
        qdd,
        damping,
        length: *length,
    }
}

/// `G⁻¹` of a 2×2 `G` by the adjugate (`G` is SPD here: `JᵀJ + λ²I` with `λ > 0` whenever `J`
/// is singular), computed once for `q̄'` and `q̄''`, which share `G`. A zero or non-finite
/// determinant yields zeros rather than a panic or NaN.
#[inline]
fn inverse2(g: &Matrix2<f64>) -> Matrix2<f64> {
    let det = g[(0, 0)] * g[(1, 1)] - g[(0, 1)] * g[(1, 0)];
    if det == 0.0 || !det.is_finite() {
        return Matrix2::zeros();
    }
    let inv = 1.0 / det;
    Matrix2::new(
        g[(1, 1)] * inv,
        -g[(0, 1)] * inv,
        -g[(1, 0)] * inv,
        g[(0, 0)] * inv,
    )
}

/// Starts the generator at `q̄(t0) = q0`.
pub fn clik_start<P: TipPath + ?Sized>(
    length: &[f64; 2],
    cfg: &ClikConfig,
    path: &P,
    t0: f64,
    q0: &Vector2<f64>,
) -> (ClikState, ReferenceSample) {
    let r = clik_rates(length, cfg, path, t0, q0);
    (
        ClikState {
            t: t0,
            sample: r,
            offset: Vector2::zeros(),
        },
        r,
    )
}

/// Advances `q̄` to time `t` and returns the reference there.
///
/// Integration is the second-order Taylor step `q̄ ← q̄ + h q̄' + h²/2 q̄''` with the rates already
/// computed at the previous call, so a call costs one evaluation of the rates (none when `t` is
/// the state's own time: the reference does not depend on the measurement); intervals longer
/// than `max_step` are split. The CLIK feedback `κ(x̄ − h(q̄))` corrects the integration error.
#[inline]
pub fn clik_advance<P: TipPath + ?Sized>(
    length: &[f64; 2],
    cfg: &ClikConfig,
    path: &P,
    state: &mut ClikState,
    t: f64,
) -> Result<ReferenceSample, ReferenceError> {
    clik_advance_at(length, cfg, path, state, t).map(|(r, _)| r)
}

/// [`clik_advance`], with the [`SegmentAngles`] of the returned `q̄`.
#[inline(always)]
fn clik_advance_at<P: TipPath + ?Sized>(
    length: &[f64; 2],
    cfg: &ClikConfig,
    path: &P,
    state: &mut ClikState,
    t: f64,
) -> Result<(ReferenceSample, SegmentAngles), ReferenceError> {
    let span = t - state.t;
    if span.is_nan() || span < 0.0 {
        return Err(ReferenceError::TimeWentBackwards);
    }
    if span == 0.0 {
        return Ok((state.sample, SegmentAngles::new(length, &state.sample.q)));
    }
    let steps_f = libm::ceil(span / cfg.max_step);
    if steps_f.is_nan() || steps_f > cfg.max_substeps as f64 {
        return Err(ReferenceError::StepTooLong {
            interval: span,
            limit: cfg.max_interval(),
        });
    }
    let steps = (steps_f as usize).max(1);
    let h = span / steps as f64;
    let t_start = state.t;
    let mut sample = None;
    for n in 0..steps {
        let last = &state.sample;
        let q_next = last.q + last.qd * h + last.qdd * (0.5 * h * h);
        let t_next = if n + 1 == steps {
            t
        } else {
            t_start + h * (n + 1) as f64
        };
        let angles = SegmentAngles::new(length, &q_next);
        let r = clik_rates_at(length, cfg, path, t_next, &q_next, &angles);
        *state = ClikState {
            t: t_next,
            sample: r,
            offset: Vector2::zeros(),
        };
        sample = Some((r, angles));
    }
    match sample {
        Some((r, angles)) if finite_sample(&r) => Ok((r, angles)),
        _ => Err(ReferenceError::NonFinite),
    }
}

#[inline]
fn finite_sample(r: &ReferenceSample) -> bool {
    [r.q, r.qd, r.qdd]
        .iter()
        .all(|v| v[0].is_finite() && v[1].is_finite())
}

/// The reference at `q̄ = q_b − e`, `q̄' = q_b' + κ e`, `q̄'' = q_b'' − κ² e` (curvature mode),
/// and `q̄`'s [`SegmentAngles`].
#[inline(always)]
fn branch_sample(
    length: &[f64; 2],
    cfg: &ClikConfig,
    point: &BranchPoint,
    e: &Vector2<f64>,
) -> (ReferenceSample, SegmentAngles) {
    let b = &point.branch;
    let q = b.q - e;
    let r = ReferenceSample {
        q,
        qd: b.qd + e * cfg.kappa,
        qdd: b.qdd - e * (cfg.kappa * cfg.kappa),
        damping: 0.0,
        length: *length,
    };
    (r, SegmentAngles::new(length, &q))
}

/// Starts the reference at `q̄(t0) = q0` in the mode of `cfg` (curvature mode needs a path with
/// a branch; without one it starts in tip mode).
pub fn reference_start<P: TipPath + ?Sized>(
    length: &[f64; 2],
    cfg: &ClikConfig,
    path: &P,
    t0: f64,
    q0: &Vector2<f64>,
) -> (ClikState, ReferenceSample) {
    let point = match cfg.mode {
        ReferenceMode::Curvature => path.branch_point(t0),
        ReferenceMode::Tip => None,
    };
    match point {
        Some(point) => {
            let e = point.branch.q - q0;
            let (r, _) = branch_sample(length, cfg, &point, &e);
            (
                ClikState {
                    t: t0,
                    sample: r,
                    offset: e,
                },
                r,
            )
        }
        _ => clik_start(length, cfg, path, t0, q0),
    }
}

/// Below this the curvature-mode offset (1/m) is set to zero: it has long stopped changing
/// `q̄` (its share of `q̄'' = q_b'' − κ² e` is a hundred orders of magnitude below a
/// double's resolution of any curvature). Decaying on, it would pass through subnormal numbers
/// for about 3.6 s at `κ = 10`, and subnormal arithmetic is slow on many cores (a microcode
/// assist of ~100 cycles per operation on Intel's; ~1.5 cycles measured on the benchmarks' AMD
/// EPYC): a stretch of slow updates a real-time loop would have to budget for.
pub const NEGLIGIBLE_OFFSET: f64 = 1e-250;

/// `e e^{−κ Δt}` (`decay = κ Δt ≥ 0`), flushed to zero once [`NEGLIGIBLE_OFFSET`]: after the
/// start transient (about 57 s for a 1/m offset at the default `κ = 10`), or from the start
/// when the reference starts on the branch, the `exp` is skipped.
#[inline(always)]
fn decay_offset(offset: &Vector2<f64>, decay: f64) -> Vector2<f64> {
    if offset[0] == 0.0 && offset[1] == 0.0 {
        return Vector2::zeros();
    }
    let e = offset * exp(-decay);
    if e[0].abs() < NEGLIGIBLE_OFFSET && e[1].abs() < NEGLIGIBLE_OFFSET {
        Vector2::zeros()
    } else {
        e
    }
}

/// Advances the reference to time `t` in the mode of `cfg`. In curvature mode the offset
/// from the branch decays exactly, `e(t) = e(t0) e^{−κ (t − t0)}`: one path evaluation for any
/// interval (bounded work, no sub-steps).
#[inline]
pub fn reference_advance<P: TipPath + ?Sized>(
    length: &[f64; 2],
    cfg: &ClikConfig,
    path: &P,
    state: &mut ClikState,
    t: f64,
) -> Result<ReferenceSample, ReferenceError> {
    reference_advance_at(length, cfg, path, state, t).map(|(r, _)| r)
}

/// [`reference_advance`], with the [`SegmentAngles`] of the returned `q̄` (what the pressure
/// law's mass matrix at `q̄` shares).
#[inline(always)]
pub(crate) fn reference_advance_at<P: TipPath + ?Sized>(
    length: &[f64; 2],
    cfg: &ClikConfig,
    path: &P,
    state: &mut ClikState,
    t: f64,
) -> Result<(ReferenceSample, SegmentAngles), ReferenceError> {
    if cfg.mode == ReferenceMode::Tip {
        return clik_advance_at(length, cfg, path, state, t);
    }
    let Some(point) = path.branch_point(t) else {
        return clik_advance_at(length, cfg, path, state, t);
    };
    let span = t - state.t;
    if span.is_nan() || span < 0.0 {
        return Err(ReferenceError::TimeWentBackwards);
    }
    let e = decay_offset(&state.offset, cfg.kappa * span);
    let (r, angles) = branch_sample(length, cfg, &point, &e);
    if !finite_sample(&r) {
        return Err(ReferenceError::NonFinite);
    }
    *state = ClikState {
        t,
        sample: r,
        offset: e,
    };
    Ok((r, angles))
}
