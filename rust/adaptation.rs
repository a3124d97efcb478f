//! Online adaptation of the controller's model (the paper's stated future work, "online
//! adaption to different fluid conditions"): recursive least squares with exponential
//! forgetting on the pressure regression of eq. (1) divided by `a_i` (DESIGN.md §6, §7).
//!
//! Identification (DESIGN.md §7) regresses `P_i` on the model's terms divided by `a_i`; the
//! controller needs only the ratios `k_i/a_i` and `d_i/a_i`. Here the same regression runs in the
//! loop, but on two *multipliers* per segment that scale the model's own terms:
//!
//! `P_i − [A⁻¹(C(q,q̇) q̇ + G(q))]_i = s_k,i [A⁻¹ K q]_i + s_d,i [A⁻¹ D(q) q̇]_i`,
//!
//! so `θ_i = (s_k,i, s_d,i)` is `(1, 1)` on a matched plant, and `(1.3, 1)` on a plant 30% stiffer
//! than the model. Scaling the terms (rather than regressing on `(q_i, q̇_i)`) works for both
//! damping models: with the full drag matrix, `s_d,i` scales row `i` of `A⁻¹ D(q) q̇`, coupling
//! included, and with the paper's polynomial `d_i(q_i)` it scales `d_i/a_i` as a whole.
//!
//! The sample of one update pairs the pressure commanded at the previous update (held over
//! the interval) with the state measured now, at the interval's end. The inertial term
//! `M q̈` is left out of the target: at the interval's end the model's fast mode
//! (`M/D ~ 1e-4 s`) has settled after the pressure step at its start, and `M q̈` is 1e-6 to
//! 1e-4 of `K q` on mm-size cilia (DESIGN.md §4, §6); a `q̈` differenced from two rates would
//! instead pick up the transient at the interval's start. `C q̇` and `G` are kept (they are
//! exact functions of the measured state). The regression is divided by each valve's pressure
//! span `P_max,i − P_min,i`, so that regressors and multipliers are both of order one and the
//! settings below are cilium-independent.
//!
//! By default both sides of the regression pass through the same low-pass filter
//! `F = 1/(τs + 1)` (`filter_time`), which leaves the linear relation intact (`θ` is constant),
//! and the damping regressor is `D(F[q]) · F[q̇]` with `F[q̇] = (q − F[q])/τ` computed from `q`
//! alone. On a rig `q̇` is never measured (DESIGN.md §10): regressing on an estimated rate,
//! whose errors enter the regressor, biases least squares towards zero ("errors in variables").
//! Measured on the built-in model, stiffness ×1.3, robust law at 1 kHz through the external loop
//! and its default estimator: the damping multipliers end at 0.97/0.94 (true 1) on the raw
//! samples and 0.999/1.001 filtered; with 0.5% sensor noise, 0.72/0.78 raw and 0.97/0.98
//! filtered. With the true state both are close: 0.9997/1.003 filtered (`D(F[q]) F[q̇]` is
//! not exactly `F[D(q) q̇]`), 0.997/0.995 raw. At camera rates the estimate between frames is
//! the estimator's model prediction, so the regression partly learns the estimator's own model
//! back; the filter does not cure that (100 fps, one frame late, 0.5% noise: damping
//! 0.87/0.50, stiffness 1.297/1.295).
//!
//! The regression sees the command, not the pressure that acts: behind a valve lag `τ_v` the
//! acting pressure is about `P − τ_v Ṗ`, which reads as extra damping. Measured (stiffness ×1.3,
//! 1 kHz): a 10-ms lag gives damping multipliers 1.17/1.34 and a 30-ms lag 1.51/2.02 (true 1);
//! the feed-forward then leads the valves with them, and tracking still improves (RMS tip
//! error 95 µm without adaptation, 2.2 µm with, at 10 ms).
//!
//! Safeguards, each a setting of [`AdaptationConfig`]:
//! - forgetting with a time constant (`λ = exp(−Δt/T)` per update), so the memory is the same
//!   at any control rate;
//! - the covariance's eigenvalues are capped (without excitation in some direction forgetting
//!   makes the covariance grow as `λ⁻ⁿ` there, "wind-up"), and it is reset if rounding makes it
//!   indefinite;
//! - multipliers are projected onto `[min, max]` after every update;
//! - no update when the regressor is small (nothing to learn from near the straight rest pose);
//! - no update of a segment whose valve was saturated over the interval (a real valve at its
//!   limit does not deliver the commanded pressure exactly) or after no interval at all.
//!
//! Everything here is allocation-free and panic-free.

use crate::dynamics::{actuation_force, damping_matrix, elastic_force};
use crate::inertia::inertial_terms;
use crate::math::{exp, hypot};
use crate::params::CiliumParams;
use core::fmt;
use nalgebra::{Matrix2, Vector2};

/// Settings of the online adaptation (dimensionless except the two times).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptationConfig {
    /// Forgetting time constant `T` (s), > 0: a sample `T` old weighs `e⁻¹`. The default, 1 s,
    /// is half a beat at 0.5 cycle/s: short enough to follow a change of fluid within a few
    /// beats, long enough to average over the beat's excitation.
    pub forgetting_time: f64,
    /// Initial covariance of each multiplier (multiplier², on the regression normalized by the
    /// valve's pressure span), > 0: how far from 1 the first samples may move it.
    pub initial_covariance: f64,
    /// Largest eigenvalue of a segment's 2×2 covariance, ≥ `initial_covariance`: the wind-up
    /// limit on the direction that lacks excitation.
    pub max_covariance: f64,
    /// Range `[min, max]` of every multiplier, `0 < min ≤ 1 ≤ max`.
    pub bounds: [f64; 2],
    /// No update while `|φ_i|` (the regressor over the pressure span) is below this, ≥ 0.
    pub min_excitation: f64,
    /// Time constant `τ` of the regression filter (s), ≥ 0; 0 regresses the raw samples with
    /// the measured `q̇`. The default, 30 ms, passes the beat (≤ 1 cycle/s) and its first
    /// harmonics and averages a 100-fps camera's frames three at a time. After a saturated
    /// interval a segment waits `3τ` before it updates again.
    pub filter_time: f64,
}

impl Default for AdaptationConfig {
    fn default() -> Self {
        Self {
            forgetting_time: 1.0,
            initial_covariance: 1.0,
            max_covariance: 100.0,
            bounds: [0.3, 3.0],
            min_excitation: 0.02,
            filter_time: 0.03,
        }
    }
}

/// An invalid [`AdaptationConfig`] field: names it and the rule.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptationError {
    /// Field name as in [`AdaptationConfig`].
    pub field: &'static str,
    /// The offending value.
    pub value: f64,
    /// The allowed range, in words.
    pub requirement: &'static str,
}

impl fmt::Display for AdaptationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "adaptation {} = {}: must be {}",
            self.field, self.value, self.requirement
        )
    }
}

#[cfg(feature = "std")]
impl std::error::Error for AdaptationError {}

/// Multipliers on the model's elastic and damping terms, per segment (1 = the model as given).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Multipliers {
    /// `s_k,i`: the adapted `k_i/a_i` is `s_k,i · k_i/a_i` of the model.
    pub stiffness: [f64; 2],
    /// `s_d,i`: scales row `i` of the model's `A⁻¹ D(q) q̇`.
    pub damping: [f64; 2],
}

impl Multipliers {
    /// All ones: the model unchanged.
    pub const NOMINAL: Self = Self {
        stiffness: [1.0; 2],
        damping: [1.0; 2],
    };

    /// `diag(s_k) K q + diag(s_d) D(q) q̇` of `model`: the model's elastic and damping forces
    /// scaled (N·m²).
    #[inline]
    pub fn elastic_and_damping(
        &self,
        model: &CiliumParams,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
    ) -> Vector2<f64> {
        let k = elastic_force(model, q);
        let d = damping_matrix(model, q) * qd;
        Vector2::new(
            self.stiffness[0] * k[0] + self.damping[0] * d[0],
            self.stiffness[1] * k[1] + self.damping[1] * d[1],
        )
    }
}

impl Default for Multipliers {
    fn default() -> Self {
        Self::NOMINAL
    }
}

/// What one update did to one segment's estimate.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum UpdateOutcome {
    /// The estimate moved (or was confirmed) by the sample.
    Updated,
    /// The valve was saturated over the interval (or there was no interval): no update.
    Frozen,
    /// The regressor was below `min_excitation`: no update.
    NotExcited,
    /// The sample or the step was not finite (extreme state): no update.
    Rejected,
}

/// One sample of the regression, per segment, divided by the valve's pressure span: target
/// `y_i` and regressor `φ_i = (elastic_i, damping_i)`, with `y_i ≈ s_k,i elastic_i + s_d,i damping_i`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RegressionSample {
    /// Applied pressure minus the model's Coriolis and gravity terms, `/a_i`, over the span.
    pub target: Vector2<f64>,
    /// The model's `[A⁻¹ K q]_i` over the span.
    pub elastic: Vector2<f64>,
    /// The model's `[A⁻¹ D(q) q̇]_i` over the span.
    pub damping: Vector2<f64>,
}

impl RegressionSample {
    /// All zeros.
    pub const ZERO: Self = Self {
        target: Vector2::new(0.0, 0.0),
        elastic: Vector2::new(0.0, 0.0),
        damping: Vector2::new(0.0, 0.0),
    };

    /// The sample of `model` for the pressure `pressure` held up to the measured `(q, q̇)`.
    ///
    /// # Example
    /// ```
    /// use approx::assert_relative_eq;
    /// use cilia::adaptation::RegressionSample;
    /// use nalgebra::Vector2;
    /// let model = cilia::CiliumParams::nominal();
    /// // At a static equilibrium of a plant 30% stiffer than the model, the pressure is
    /// // 1.3 times the model's elastic term.
    /// let q = Vector2::new(300.0, 150.0);
    /// let p = Vector2::new(1.3 * model.stiffness[0] * q[0] / model.area[0],
    ///                      1.3 * model.stiffness[1] * q[1] / model.area[1]);
    /// let s = RegressionSample::new(&model, &q, &Vector2::zeros(), &p);
    /// assert_relative_eq!(s.target[0], 1.3 * s.elastic[0], max_relative = 1e-12);
    /// assert_eq!(s.damping, Vector2::zeros());
    /// ```
    #[inline]
    pub fn new(
        model: &CiliumParams,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
        pressure: &Vector2<f64>,
    ) -> Self {
        let inertial = inertial_terms(model, q, qd);
        let bias = inertial.coriolis_force + inertial.gravity;
        Self::from_forces(
            model,
            &(actuation_force(model, pressure) - bias),
            &elastic_force(model, q),
            &(damping_matrix(model, q) * qd),
        )
    }

    /// The sample from generalized forces (N·m²): each divided by `a_i` and the valve's span.
    #[inline]
    fn from_forces(
        model: &CiliumParams,
        target: &Vector2<f64>,
        elastic: &Vector2<f64>,
        damping: &Vector2<f64>,
    ) -> Self {
        let mut s = Self::ZERO;
        for i in 0..2 {
            // a_i > 0 and P_max > P_min for valid parameters; an invalid model gives non-finite
            // samples, which the update rejects.
            let inverse = 1.0 / (model.area[i] * (model.pressure_max[i] - model.pressure_min[i]));
            s.target[i] = target[i] * inverse;
            s.elastic[i] = elastic[i] * inverse;
            s.damping[i] = damping[i] * inverse;
        }
        s
    }

    /// Segment `i`'s regressor `φ_i`.
    #[inline]
    pub fn regressor(&self, i: usize) -> Vector2<f64> {
        Vector2::new(self.elastic[i], self.damping[i])
    }
}

/// The adaptation's memory: per segment, the multipliers `θ_i = (s_k,i, s_d,i)` and their 2×2
/// covariance, plus the command held since the last update and counts of what updates did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AdaptationState {
    /// `θ_i` per segment.
    pub theta: [Vector2<f64>; 2],
    /// Covariance of `θ_i` per segment (symmetric positive definite).
    pub covariance: [Matrix2<f64>; 2],
    /// The pressure commanded at the last update (Pa), held since; `None` before the first.
    pub command: Option<Vector2<f64>>,
    /// Per segment: updates that used their sample, and those skipped as frozen (saturated),
    /// not excited or rejected (in that order).
    pub counts: [[u64; 4]; 2],
    /// The regression filter's memory (with `filter_time > 0`, after the first sample).
    pub filter: Option<RegressionFilter>,
}

/// Memory of the regression filter `F = 1/(τs + 1)` applied to both sides of the regression.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RegressionFilter {
    /// `F[q]` (1/m).
    pub q: Vector2<f64>,
    /// `q` at the last update (1/m).
    pub previous: Vector2<f64>,
    /// `F[y]`: the filtered target (over the pressure span).
    pub target: Vector2<f64>,
    /// Time each segment has been filtered without saturation (s).
    pub clean: [f64; 2],
}

impl AdaptationState {
    /// The current multipliers.
    #[inline]
    pub fn multipliers(&self) -> Multipliers {
        Multipliers {
            stiffness: [self.theta[0][0], self.theta[1][0]],
            damping: [self.theta[0][1], self.theta[1][1]],
        }
    }
}

impl AdaptationConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), AdaptationError> {
        let bad = |field, value, requirement| {
            Err(AdaptationError {
                field,
                value,
                requirement,
            })
        };
        if !(self.forgetting_time.is_finite() && self.forgetting_time > 0.0) {
            return bad(
                "forgetting_time",
                self.forgetting_time,
                "finite and > 0 (s)",
            );
        }
        if !(self.initial_covariance.is_finite() && self.initial_covariance > 0.0) {
            return bad(
                "initial_covariance",
                self.initial_covariance,
                "finite and > 0",
            );
        }
        if !(self.max_covariance.is_finite() && self.max_covariance >= self.initial_covariance) {
            return bad(
                "max_covariance",
                self.max_covariance,
                "finite and >= initial_covariance",
            );
        }
        let [lo, hi] = self.bounds;
        if !(lo.is_finite() && lo > 0.0 && lo <= 1.0) {
            return bad("bounds[0]", lo, "finite, > 0 and <= 1");
        }
        if !(hi.is_finite() && hi >= 1.0) {
            return bad("bounds[1]", hi, "finite and >= 1");
        }
        if !(self.min_excitation.is_finite() && self.min_excitation >= 0.0) {
            return bad("min_excitation", self.min_excitation, "finite and >= 0");
        }
        if !(self.filter_time.is_finite() && self.filter_time >= 0.0) {
            return bad("filter_time", self.filter_time, "finite and >= 0 (s)");
        }
        Ok(())
    }

    /// The memory of a fresh adaptation: multipliers 1, covariance `initial_covariance · I`,
    /// no command yet.
    pub fn start(&self) -> Result<AdaptationState, AdaptationError> {
        self.validate()?;
        Ok(AdaptationState {
            theta: [Vector2::new(1.0, 1.0); 2],
            covariance: [Matrix2::identity() * self.initial_covariance; 2],
            command: None,
            counts: [[0; 4]; 2],
            filter: None,
        })
    }

    /// Learns from the interval of `dt` seconds that ends now: the command held over it
    /// (`state.command`) and the state `(q, q̇)` of `model` measured at its end; `frozen[i]`:
    /// segment `i`'s valve was saturated. With `filter_time > 0` both sides of the regression
    /// are low-pass filtered, and the damping regressor uses the filter's derivative of `q`
    /// instead of the measured `q̇`.
    pub fn learn(
        &self,
        model: &CiliumParams,
        state: &mut AdaptationState,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
        dt: f64,
        frozen: [bool; 2],
    ) -> [UpdateOutcome; 2] {
        let Some(pressure) = state.command.filter(|_| dt > 0.0) else {
            return self.update(state, &RegressionSample::ZERO, 0.0, [true; 2]);
        };
        if self.filter_time.is_nan() || self.filter_time <= 0.0 {
            let sample = RegressionSample::new(model, q, qd, &pressure);
            return self.update(state, &sample, dt, frozen);
        }
        let tau = self.filter_time;
        // The target's own terms: the Coriolis term needs q̇ and is 1e-4 of K q or less (like the
        // inertial term left out, DESIGN.md §6); gravity, when on, is a function of q.
        let mut force = actuation_force(model, &pressure);
        if model.has_gravity() {
            force -= inertial_terms(model, q, &Vector2::zeros()).gravity;
        }
        let raw =
            RegressionSample::from_forces(model, &force, &Vector2::zeros(), &Vector2::zeros());
        // Started consistent with the sample of this instant (F[y] = y, F[q̇] = q̇), the filtered
        // relation has no start-up transient: its residual starts at the raw sample's and
        // decays as e^(−t/τ). No wait is needed, unlike after a saturated interval.
        let mut f = match state.filter {
            Some(mut f) => {
                // Exact discretizations of F over the interval: the pressure was held
                // (zero-order hold), `q` moved continuously (first-order hold between samples).
                let decay = exp(-dt / tau);
                let slope = (q - f.previous) * (tau / dt);
                f.q = q - slope + (f.q - f.previous + slope) * decay;
                f.previous = *q;
                f.target = raw.target + (f.target - raw.target) * decay;
                f
            }
            None => RegressionFilter {
                q: q - qd * tau,
                previous: *q,
                target: raw.target,
                clean: [3.0 * tau; 2],
            },
        };
        // F[q̇] = (q − F[q])/τ, exactly.
        let rate = (q - f.q) / tau;
        let mut sample = RegressionSample::from_forces(
            model,
            &Vector2::zeros(),
            &elastic_force(model, &f.q),
            &(damping_matrix(model, &f.q) * rate),
        );
        sample.target = f.target;
        let mut hold = frozen;
        for i in 0..2 {
            f.clean[i] = if frozen[i] { 0.0 } else { f.clean[i] + dt };
            // The filter remembers the saturated interval (and its start) for a few τ.
            hold[i] = frozen[i] || f.clean[i] < 3.0 * tau;
        }
        let finite =
            f.q.iter()
                .chain(f.target.iter())
                .chain(f.previous.iter())
                .all(|v| v.is_finite());
        state.filter = if finite { Some(f) } else { None };
        self.update(state, &sample, dt, hold)
    }

    /// One recursive-least-squares step per segment with the sample of an interval of `dt`
    /// seconds; `frozen[i]` skips segment `i` (its valve was saturated). Returns what happened
    /// to each segment; the state's `command` is not touched.
    ///
    /// # Example
    /// ```
    /// use approx::assert_relative_eq;
    /// use cilia::adaptation::{AdaptationConfig, RegressionSample};
    /// use nalgebra::Vector2;
    /// let cfg = AdaptationConfig::default();
    /// let mut state = cfg.start().unwrap();
    /// // Noise-free samples of s_k = 1.3, s_d = 0.8 on both segments, in quadrature, every
    /// // 10 ms for 30 s: the initial guess (1, 1) is forgotten as e^(−t/T), T = 1 s.
    /// for k in 0..3000 {
    ///     let (s, c) = (k as f64 * 0.03).sin_cos();
    ///     let (e, d) = (Vector2::new(0.5 + 0.3 * s, 0.4 + 0.2 * s), Vector2::new(0.2 * c, 0.3 * c));
    ///     let target = e * 1.3 + d * 0.8;
    ///     cfg.update(&mut state, &RegressionSample { target, elastic: e, damping: d }, 0.01, [false; 2]);
    /// }
    /// let m = state.multipliers();
    /// assert_relative_eq!(m.stiffness[1], 1.3, max_relative = 1e-9);
    /// assert_relative_eq!(m.damping[0], 0.8, max_relative = 1e-9);
    /// ```
    pub fn update(
        &self,
        state: &mut AdaptationState,
        sample: &RegressionSample,
        dt: f64,
        frozen: [bool; 2],
    ) -> [UpdateOutcome; 2] {
        let mut outcome = [UpdateOutcome::Frozen; 2];
        let lambda = exp(-dt / self.forgetting_time);
        for i in 0..2 {
            outcome[i] = if frozen[i] || dt.is_nan() || dt <= 0.0 {
                UpdateOutcome::Frozen
            } else {
                self.segment_step(
                    &mut state.theta[i],
                    &mut state.covariance[i],
                    &sample.regressor(i),
                    sample.target[i],
                    lambda,
                )
            };
            let slot = match outcome[i] {
                UpdateOutcome::Updated => 0,
                UpdateOutcome::Frozen => 1,
                UpdateOutcome::NotExcited => 2,
                UpdateOutcome::Rejected => 3,
            };
            state.counts[i][slot] = state.counts[i][slot].saturating_add(1);
        }
        outcome
    }

    /// The RLS step of one segment; commits only finite results.
    #[inline]
    fn segment_step(
        &self,
        theta: &mut Vector2<f64>,
        covariance: &mut Matrix2<f64>,
        phi: &Vector2<f64>,
        y: f64,
        lambda: f64,
    ) -> UpdateOutcome {
        if !(phi[0].is_finite() && phi[1].is_finite() && y.is_finite()) {
            return UpdateOutcome::Rejected;
        }
        let excitation = phi.norm_squared();
        if excitation == 0.0 || excitation < self.min_excitation * self.min_excitation {
            return UpdateOutcome::NotExcited;
        }
        let p = *covariance;
        let p_phi = p * phi;
        let s = lambda + phi.dot(&p_phi);
        let gain = p_phi / s;
        let error = y - theta.dot(phi);
        let mut next_theta = *theta + gain * error;
        let next_p = (p - gain * p_phi.transpose()) / lambda;
        let finite = next_theta
            .iter()
            .chain(next_p.iter())
            .all(|v| v.is_finite());
        if !(finite && s.is_finite() && s > 0.0) {
            return UpdateOutcome::Rejected;
        }
        let [lo, hi] = self.bounds;
        for v in next_theta.iter_mut() {
            // Not f64::clamp: it panics on lo > hi (settings are public fields).
            *v = v.max(lo).min(hi);
        }
        *theta = next_theta;
        *covariance = bound_covariance(&next_p, self.initial_covariance, self.max_covariance);
        UpdateOutcome::Updated
    }
}

/// `P` made exactly symmetric with its eigenvalues capped at `max`: only the direction that
/// lacks excitation is limited (scaling the whole matrix would also starve the direction that
/// is being learnt). A `P` that rounding made indefinite restarts at `initial · I`.
fn bound_covariance(p: &Matrix2<f64>, initial: f64, max: f64) -> Matrix2<f64> {
    let (a, b, c) = (p[(0, 0)], 0.5 * (p[(0, 1)] + p[(1, 0)]), p[(1, 1)]);
    let sym = Matrix2::new(a, b, b, c);
    let det = a * c - b * b;
    // Both eigenvalues positive and their sum within the cap: nothing to do (the usual case).
    if a > 0.0 && det > 0.0 && a + c <= max {
        return sym;
    }
    let mean = 0.5 * (a + c);
    let radius = hypot(0.5 * (a - c), b);
    let high = mean + radius;
    // det/high rather than mean − radius, which cancels when one direction has wound up.
    let low = if high > 0.0 { det / high } else { high };
    if low.is_nan() || low <= 0.0 {
        return Matrix2::identity() * initial;
    }
    if high <= max {
        return sym;
    }
    if low >= max {
        return Matrix2::identity() * max;
    }
    // The unit eigenvector of `high`: the larger of its two equivalent forms (radius > 0 here).
    let v1 = Vector2::new(b, high - a);
    let v2 = Vector2::new(high - c, b);
    let v = if v1.norm_squared() >= v2.norm_squared() {
        v1
    } else {
        v2
    };
    let v = v / v.norm();
    sym - v * v.transpose() * (high - max)
}
