//! Tip learning: a periodic correction of the curvature reference from measured tips
//! (DESIGN.md §10, "Metrics on the plant's own tip").
//!
//! A continuum cilium is not piecewise constant in curvature: while it moves, drag bends each
//! segment unevenly, so its real tip sits off the PCC tip of its (camera-fitted) curvatures —
//! on the Cosserat-rod plant by 3% of the loop's size at 0.5 cycle/s and 6% at 1 cycle/s,
//! while the curvatures themselves track to 0.4%. No curvature feedback can see that error; a
//! camera that sees the tip can. Since the loop repeats, the error does too: the controller
//! learns a correction `Δq(φ)` of the reference's curvature branch as a truncated Fourier
//! series in the loop's phase (repetitive control / adaptive feed-forward cancellation):
//!
//! `Δq(φ) = A_0 + Σ_{j=1}^{J} (A_j cos jφ + B_j sin jφ)`,
//! and for each tip measured at phase `φ_m` with error `e = x̄ − x_m`,
//! `δq = J_b(φ_m)⁻¹ e`, `A_0 += γ Δt δq`, `A_j += 2γ Δt cos(jφ_m) δq`, `B_j += 2γ Δt sin(jφ_m) δq`,
//!
//! with `J_b` the tip Jacobian on the branch (regular there), `γ` the learning rate (1/s) and
//! `Δt` the time since the previous tip. Each harmonic of the error then decays as `e^{−γt}`
//! where the curvature loop follows its reference without lag; learning pauses while a valve is
//! saturated (the error is then the valve's, not the kinematics'), and every coefficient is
//! bounded. Allocation-free, bounded work per measurement.

use crate::kinematics::tip;
use crate::math::sin_cos;
use crate::trajectory::{BranchPoint, BranchSample, PathSample, PhaseSample, TipPath};
use nalgebra::Vector2;

/// Most harmonics a correction can hold (besides its mean).
pub const MAX_TIP_HARMONICS: usize = 4;

/// Settings of tip learning.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TipLearning {
    /// Harmonics learned besides the mean, `0..=MAX_TIP_HARMONICS`.
    pub harmonics: usize,
    /// Learning rate in cycles⁻¹ of the loop: each harmonic of the tip error falls by `e` in
    /// `1/rate` cycles (γ = rate · f).
    pub rate: f64,
    /// Bound on each coefficient, as a fraction of each segment's curvature range (the `range`
    /// given to [`TipLearning::learn`]: the controller passes the model's quasi-static reach).
    pub limit: f64,
}

impl Default for TipLearning {
    fn default() -> Self {
        Self {
            harmonics: 3,
            rate: 0.5,
            limit: 0.3,
        }
    }
}

/// The learned correction (part of the controller's memory).
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct TipCorrection {
    /// `A_0 .. A_J` (1/m); index 0 is the mean.
    pub cos: [Vector2<f64>; MAX_TIP_HARMONICS + 1],
    /// `B_1 .. B_J` at indices 1.. (index 0 unused).
    pub sin: [Vector2<f64>; MAX_TIP_HARMONICS + 1],
    /// Time of the last tip learned from (s).
    pub last: Option<f64>,
}

impl TipCorrection {
    /// `(Δq, Δq', Δq'')` at phase `phi` of a loop at angular frequency `w` (rad/s).
    #[inline]
    pub fn eval(
        &self,
        harmonics: usize,
        phi: f64,
        w: f64,
    ) -> (Vector2<f64>, Vector2<f64>, Vector2<f64>) {
        let (s1, c1) = sin_cos(phi);
        self.eval_sc(harmonics, s1, c1, w)
    }

    /// [`TipCorrection::eval`] given `(sin φ, cos φ)` (shared with the branch's series).
    #[inline]
    pub fn eval_sc(
        &self,
        harmonics: usize,
        s1: f64,
        c1: f64,
        w: f64,
    ) -> (Vector2<f64>, Vector2<f64>, Vector2<f64>) {
        let mut q = self.cos[0];
        let mut qd = Vector2::zeros();
        let mut qdd = Vector2::zeros();
        let (mut sk, mut ck) = (s1, c1);
        for j in 1..=harmonics.min(MAX_TIP_HARMONICS) {
            let jw = j as f64 * w;
            let (a, b) = (self.cos[j], self.sin[j]);
            q += a * ck + b * sk;
            qd += (b * ck - a * sk) * jw;
            qdd -= (a * ck + b * sk) * (jw * jw);
            let next_s = sk * c1 + ck * s1;
            ck = ck * c1 - sk * s1;
            sk = next_s;
        }
        (q, qd, qdd)
    }
}

/// Why a tip could not be learned from. The correction is unchanged.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum TipLearningError {
    /// The measured tip or its time is not finite.
    NonFinite,
    /// The path has no curvature branch or phase to learn on.
    NoBranch,
}

impl core::fmt::Display for TipLearningError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::NonFinite => write!(f, "non-finite tip measurement"),
            Self::NoBranch => write!(f, "tip learning needs a loop with a curvature branch"),
        }
    }
}

impl TipLearning {
    /// Learns from the tip `measured` (m) at time `t` of a cilium tracking `path` (segment
    /// lengths `length`, curvature ranges `range` in 1/m for the bounds).
    pub fn learn<P: TipPath + ?Sized>(
        &self,
        correction: &mut TipCorrection,
        path: &P,
        length: &[f64; 2],
        range: &Vector2<f64>,
        t: f64,
        measured: &Vector2<f64>,
    ) -> Result<(), TipLearningError> {
        if !(t.is_finite() && measured[0].is_finite() && measured[1].is_finite()) {
            return Err(TipLearningError::NonFinite);
        }
        let (phi, w) = path.phase(t).ok_or(TipLearningError::NoBranch)?;
        let b = path.curvature(t).ok_or(TipLearningError::NoBranch)?;
        let period = 2.0 * core::f64::consts::PI / w;
        let dt = match correction.last {
            Some(last) if t > last => (t - last).min(0.125 * period),
            Some(_) => return Ok(()), // not newer than the last one: nothing to learn
            None => 0.0,
        };
        correction.last = Some(t);
        if dt == 0.0 {
            return Ok(());
        }
        let (dq, _, _) = correction.eval(self.harmonics, phi, w);
        let k = tip(length, &(b.q + dq));
        let error = path.sample(t).position - measured;
        let j = k.jacobian;
        let det = j.determinant();
        if det == 0.0 || !det.is_finite() {
            return Ok(());
        }
        let dq_tip = Vector2::new(
            (j[(1, 1)] * error[0] - j[(0, 1)] * error[1]) / det,
            (j[(0, 0)] * error[1] - j[(1, 0)] * error[0]) / det,
        );
        let gamma = self.rate * w / (2.0 * core::f64::consts::PI);
        let gain = gamma * dt;
        let bound = range.abs() * self.limit;
        let clamp = |v: Vector2<f64>| {
            Vector2::new(
                v[0].clamp(-bound[0], bound[0]),
                v[1].clamp(-bound[1], bound[1]),
            )
        };
        correction.cos[0] = clamp(correction.cos[0] + dq_tip * gain);
        let (s1, c1) = sin_cos(phi);
        let (mut sk, mut ck) = (s1, c1);
        for j in 1..=self.harmonics.min(MAX_TIP_HARMONICS) {
            correction.cos[j] = clamp(correction.cos[j] + dq_tip * (2.0 * gain * ck));
            correction.sin[j] = clamp(correction.sin[j] + dq_tip * (2.0 * gain * sk));
            let next_s = sk * c1 + ck * s1;
            ck = ck * c1 - sk * s1;
            sk = next_s;
        }
        Ok(())
    }
}

/// A path whose curvature branch carries a learned correction (the desired tip is unchanged).
pub struct Corrected<'a, P: TipPath + ?Sized> {
    /// The path.
    pub path: &'a P,
    /// The correction.
    pub correction: &'a TipCorrection,
    /// Harmonics of the correction in use.
    pub harmonics: usize,
}

impl<P: TipPath + ?Sized> TipPath for Corrected<'_, P> {
    #[inline]
    fn sample(&self, t: f64) -> PathSample {
        self.path.sample(t)
    }

    #[inline]
    fn curvature(&self, t: f64) -> Option<BranchSample> {
        let b = self.path.curvature(t)?;
        let (phi, w) = self.path.phase(t)?;
        let (dq, dqd, dqdd) = self.correction.eval(self.harmonics, phi, w);
        Some(BranchSample {
            q: b.q + dq,
            qd: b.qd + dqd,
            qdd: b.qdd + dqdd,
        })
    }

    #[inline]
    fn position(&self, t: f64) -> Vector2<f64> {
        self.path.position(t)
    }

    /// The path's branch point with the correction added, sharing the path's phase `sin_cos`.
    #[inline]
    fn branch_point(&self, t: f64) -> Option<BranchPoint> {
        let mut p = self.path.branch_point(t)?;
        let phase = match p.phase {
            Some(phase) => phase,
            None => {
                let (phi, w) = self.path.phase(t)?;
                PhaseSample::new(phi, w)
            }
        };
        let (dq, dqd, dqdd) =
            self.correction
                .eval_sc(self.harmonics, phase.sin, phase.cos, phase.rate);
        p.branch.q += dq;
        p.branch.qd += dqd;
        p.branch.qdd += dqdd;
        p.phase = Some(phase);
        Some(p)
    }

    #[inline]
    fn phase(&self, t: f64) -> Option<(f64, f64)> {
        self.path.phase(t)
    }
}
