//! The second stage of the controller: pressures from the reference (DESIGN.md §6), and the
//! [`Controller`] interface the simulator and a valve controller's main loop drive.
//!
//! [`PressureLaw::ComputedTorque`] is the paper's eq. (5), corrected:
//! `P = A⁻¹( C(q,q̇) q̇ + K q + D(q) q̇ + M(q)(q̄'' + κ_D(q̄' − q̇) + κ_P(q̄ − q)) )`
//! (the printed `κ_D(q̇ − q̇)` and `M(q, q̇)` are typos). It cancels the plant's elastic and
//! damping forces using the measured state, so its closed loop is
//! `M q̈ = (K̂ − K) q + (D̂ − D) q̇ + M̂ v`: exact on a matched plant, but an overestimated damping
//! acts as negative damping growing at `(D̂ − D)/M` (1e3–1e4 s⁻¹ here).
//!
//! [`PressureLaw::FeedforwardPid`] is the robust variant: the model's inverse dynamics along the
//! *reference* (which has no such failure mode) plus per-segment PID feedback in pressure units,
//! with conditional integration as anti-windup.
//!
//! Either law can adapt its model in the loop ([`TrackingController::adaptation`]): multipliers
//! on the model's elastic and damping terms, learnt by recursive least squares from the
//! applied pressure and the measured state ([`crate::adaptation`]), scale `K` and `D(q)` wherever
//! the law uses them (the robust law's feed-forward along the reference, the paper's
//! cancellation at the measured state). The robust law's feedback gains are in pressure units,
//! designed as a loop gain times the model's static gain `k_i/a_i` (`cilia.gains`); an adaptive
//! robust law multiplies them by the learnt stiffness multiplier `s_k,i`, so that the loop gain
//! stays the designed one as `k_i/a_i` is learnt. Without it a model 30% too stiff keeps gains
//! 30% too high, beyond a continuum cilium's margin for its unmodelled fast response: measured
//! on the Cosserat rod at 1 cycle/s, segment 2's valve then chatters at its limit 13–17% of the
//! time and the swept area falls to 34–74% although the multipliers have converged (0.77, the
//! true 1/1.3); scheduled, the loop is within 4% of the area from the fifth cycle.

use crate::adaptation::{AdaptationConfig, AdaptationError, AdaptationState, Multipliers};
use crate::inertia::{inertial_terms, inertial_terms_from};
use crate::kinematics::SegmentAngles;
use crate::params::CiliumParams;
use crate::pressure::TrapezoidWave;
use crate::reference::{
    reference_advance_at, reference_start, ClikConfig, ClikState, ReferenceError, ReferenceSample,
};
use crate::tip_learning::{Corrected, TipCorrection, TipLearning, TipLearningError};
use crate::trajectory::TipPath;
use core::fmt;
use nalgebra::Vector2;

/// What a controller commands at one update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlOutput {
    /// Pressures sent to the valves, after saturation (Pa).
    pub pressure: Vector2<f64>,
    /// Pressures the law asked for before saturation (Pa).
    pub unsaturated: Vector2<f64>,
    /// Which segments hit a pressure limit.
    pub saturated: [bool; 2],
    /// The reference at this update (`None` for open-loop inputs).
    pub reference: Option<ReferenceSample>,
    /// The model multipliers the law used, for adaptive controllers (`None` otherwise).
    pub adaptation: Option<Multipliers>,
}

impl ControlOutput {
    /// The output of an open-loop input: the pressure as given, no reference, no saturation.
    #[inline]
    pub fn open_loop(pressure: Vector2<f64>) -> Self {
        Self {
            pressure,
            unsaturated: pressure,
            saturated: [false; 2],
            reference: None,
            adaptation: None,
        }
    }
}

/// Why a controller update failed. Nothing is commanded on error: the caller keeps the last
/// safe pressure.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum ControlError {
    /// A measured curvature or rate (or the time) was NaN or infinite.
    NonFiniteMeasurement,
    /// The reference generator could not advance.
    Reference(ReferenceError),
    /// The pressure law produced a non-finite pressure.
    NonFinitePressure,
    /// The adaptation's settings are invalid (reported when the controller starts).
    Adaptation(AdaptationError),
}

impl fmt::Display for ControlError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NonFiniteMeasurement => write!(f, "non-finite measurement"),
            Self::Reference(e) => write!(f, "reference generator: {e}"),
            Self::NonFinitePressure => write!(f, "pressure law produced a non-finite pressure"),
            Self::Adaptation(e) => write!(f, "{e}"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for ControlError {}

impl From<ReferenceError> for ControlError {
    fn from(e: ReferenceError) -> Self {
        Self::Reference(e)
    }
}

/// A controller split into immutable settings (`self`) and mutable memory (`State`), so that
/// many runs can share one controller and a firmware loop owns its state explicitly.
pub trait Controller {
    /// The controller's memory between updates.
    type State: Clone;
    /// Memory for a run that starts at time `t` with measured `(q, q̇)`.
    fn start(
        &self,
        t: f64,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
    ) -> Result<Self::State, ControlError>;
    /// One update at time `t` with the measured `(q, q̇)`. Allocation-free and panic-free.
    fn update(
        &self,
        state: &mut Self::State,
        t: f64,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
    ) -> Result<ControlOutput, ControlError>;

    /// The desired tip position at time `t`, for controllers that track a path (what tracking
    /// errors are measured against between updates, where the last reference is stale).
    fn desired_tip(&self, _t: f64) -> Option<Vector2<f64>> {
        None
    }
}

/// Clamps to `[P_min, P_max]` per segment and says which were clamped.
#[inline]
pub fn saturate(params: &CiliumParams, p: &Vector2<f64>) -> (Vector2<f64>, [bool; 2]) {
    let mut out = *p;
    let mut sat = [false; 2];
    for i in 0..2 {
        if p[i] > params.pressure_max[i] {
            out[i] = params.pressure_max[i];
            sat[i] = true;
        } else if p[i] < params.pressure_min[i] {
            out[i] = params.pressure_min[i];
            sat[i] = true;
        }
    }
    (out, sat)
}

/// The paper's open-loop input as a controller (ignores the measurements).
impl Controller for TrapezoidWave {
    type State = ();

    fn start(&self, _: f64, _: &Vector2<f64>, _: &Vector2<f64>) -> Result<(), ControlError> {
        Ok(())
    }

    fn update(
        &self,
        _: &mut (),
        t: f64,
        _: &Vector2<f64>,
        _: &Vector2<f64>,
    ) -> Result<ControlOutput, ControlError> {
        Ok(ControlOutput::open_loop(self.sample(t)))
    }
}

/// How reference curvatures become pressures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum PressureLaw {
    /// The paper's computed-torque law, eq. (5) corrected; the paper uses `κ_P = κ_D = 100`.
    ComputedTorque {
        /// `κ_P` (1/s²).
        kp: f64,
        /// `κ_D` (1/s).
        kd: f64,
    },
    /// Inverse dynamics of the model along the reference plus PID on `q̄ − q` in pressure units.
    /// The gains are for the model as given; an adaptive controller multiplies segment `i`'s by
    /// its learnt stiffness multiplier `s_k,i` (module notes).
    FeedforwardPid {
        /// Proportional gain per segment (Pa per 1/m).
        kp: [f64; 2],
        /// Integral gain per segment (Pa per (1/m)·s).
        ki: [f64; 2],
        /// Derivative gain per segment (Pa per 1/(m·s)).
        kd: [f64; 2],
    },
}

impl PressureLaw {
    /// The paper's gains, `κ_P = κ_D = 100`.
    pub const fn paper() -> Self {
        Self::ComputedTorque {
            kp: 100.0,
            kd: 100.0,
        }
    }

    /// The robust default: feed-forward + PI with loop gain 1.5 and integral rate 15 1/s
    /// ([`Self::feedforward_pid`]): what the sampled-loop design of the Python package
    /// (`cilia.gains`) gives a 1-kHz loop on the default cilium with a margin for a continuum
    /// cilium's unmodelled fast response (a feedthrough of 30% of the static gain within one
    /// period may not get a loop gain above 1/2: `β L ≤ 0.5`). A loop gain of 10 tracks the
    /// model itself tighter but chatters at the Nyquist rate on a Cosserat rod (DESIGN.md §10).
    pub fn robust(model: &CiliumParams) -> Self {
        Self::feedforward_pid(model, 1.5, 15.0, 0.0)
    }

    /// Feed-forward + PID with gains relative to the model's static gain `k_i/a_i` (the
    /// pressure per unit curvature): `kp = loop_gain·k/a`, `ki = kp·integral_rate`,
    /// `kd = kp·derivative_time`.
    pub fn feedforward_pid(
        model: &CiliumParams,
        loop_gain: f64,
        integral_rate: f64,
        derivative_time: f64,
    ) -> Self {
        let kp = [
            loop_gain * model.stiffness[0] / model.area[0],
            loop_gain * model.stiffness[1] / model.area[1],
        ];
        Self::FeedforwardPid {
            kp,
            ki: [kp[0] * integral_rate, kp[1] * integral_rate],
            kd: [kp[0] * derivative_time, kp[1] * derivative_time],
        }
    }
}

/// The paper's two-stage tracking controller: CLIK reference (eq. 4) + pressure law, using a
/// `model` that may differ from the plant it drives.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackingController<P: TipPath> {
    /// Desired tip path.
    pub path: P,
    /// Reference generator settings.
    pub clik: ClikConfig,
    /// The controller's model of the cilium (identified parameters, in practice).
    pub model: CiliumParams,
    /// Pressure law.
    pub law: PressureLaw,
    /// Online adaptation of the model's `k_i/a_i` and `d_i/a_i` (`None`: the model as given).
    pub adaptation: Option<AdaptationConfig>,
    /// Learning of the reference's curvature branch from measured tips
    /// ([`TrackingController::learn_tip`]); `None` for none (the paper).
    pub tip_learning: Option<TipLearning>,
}

/// Memory of a [`TrackingController`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TrackingState {
    /// The reference generator's state.
    pub reference: ClikState,
    /// Integral of `q̄ − q` (for the PID law).
    pub integral: Vector2<f64>,
    /// Sign of the last update's unsaturated-minus-saturated pressure per segment: 0 when the
    /// valve was within its limits (for anti-windup). The last update's time is the
    /// reference's, `reference.t`.
    pub saturation_sign: [f64; 2],
    /// The adaptation's memory (`None` when the controller does not adapt).
    pub adaptation: Option<AdaptationState>,
    /// The branch correction learned from tips (zero without tip learning).
    pub correction: TipCorrection,
}

impl<P: TipPath> TrackingController<P> {
    /// A controller with the paper's settings (`κ = 10`, `κ_P = κ_D = 100`).
    pub fn paper(path: P, model: CiliumParams) -> Self {
        Self {
            path,
            clik: ClikConfig::default(),
            model,
            law: PressureLaw::paper(),
            adaptation: None,
            tip_learning: None,
        }
    }

    /// Learns from the tip `measured` (m) at time `t` (a camera frame's exposure time) when tip
    /// learning is on, no valve was saturated at the last update and the reference has
    /// converged to the loop (its offset below 2% of each curvature range); otherwise does
    /// nothing.
    /// Allocation-free, bounded work.
    pub fn learn_tip(
        &self,
        state: &mut TrackingState,
        t: f64,
        measured: &Vector2<f64>,
    ) -> Result<(), TipLearningError> {
        let Some(learning) = self.tip_learning else {
            return Ok(());
        };
        if state.saturation_sign.iter().any(|s| *s != 0.0) {
            return Ok(());
        }
        let m = &self.model;
        let range = Vector2::new(
            m.area[0] * (m.pressure_max[0] - m.pressure_min[0]) / m.stiffness[0],
            m.area[1] * (m.pressure_max[1] - m.pressure_min[1]) / m.stiffness[1],
        );
        // Nor while the reference is still converging to the loop (a start off it): the tip
        // error then is the transient's, not the kinematics'.
        let offset = state.reference.offset;
        if (0..2).any(|i| offset[i].abs() > 0.02 * range[i].abs()) {
            return Ok(());
        }
        learning.learn(
            &mut state.correction,
            &self.path,
            &m.length,
            &range,
            t,
            measured,
        )
    }

    /// Hook of `start`: a fresh adaptation memory, or the settings' error.
    fn start_adaptation(&self) -> Result<Option<AdaptationState>, ControlError> {
        self.adaptation
            .map(|cfg| cfg.start())
            .transpose()
            .map_err(ControlError::Adaptation)
    }

    /// Hook of `update`: the adaptation memory after learning from the interval of `dt` that
    /// ends now, pairing the command held over it with the state measured at its end. A
    /// segment whose valve was saturated over the interval is not updated.
    #[inline]
    fn adapt(
        &self,
        state: &TrackingState,
        dt: f64,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
    ) -> Option<AdaptationState> {
        // Checked before touching the memory: without adaptation nothing is copied.
        let cfg = self.adaptation.as_ref()?;
        let mut memory = state.adaptation?;
        let frozen = state.saturation_sign.map(|s| s != 0.0);
        cfg.learn(&self.model, &mut memory, q, qd, dt, frozen);
        Some(memory)
    }

    /// Pressures (unsaturated) for reference `r` (whose `q̄` has the [`SegmentAngles`]
    /// `reference_angles`) and measurement `(q, q̇)`, with the model's elastic and damping terms
    /// scaled by `scale`.
    #[inline]
    fn law_pressure(
        &self,
        state: &TrackingState,
        scale: &Multipliers,
        dt: f64,
        (r, reference_angles): (&ReferenceSample, &SegmentAngles),
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
    ) -> (Vector2<f64>, Vector2<f64>) {
        let m = &self.model;
        let e = r.q - q;
        match self.law {
            PressureLaw::ComputedTorque { kp, kd } => {
                let inertial = inertial_terms(m, q, qd);
                let v = r.qdd + (r.qd - qd) * kd + e * kp;
                let tau = inertial.coriolis_force
                    + scale.elastic_and_damping(m, q, qd)
                    + inertial.gravity
                    + inertial.m * v;
                (divide_by_area(m, &tau), state.integral)
            }
            PressureLaw::FeedforwardPid { kp, ki, kd } => {
                // The reference generator evaluated the tip at q̄ with the model's lengths:
                // its segment angles are the mass matrix's too.
                let inertial = inertial_terms_from(m, &r.qd, reference_angles);
                let tau = inertial.m * r.qdd
                    + inertial.coriolis_force
                    + scale.elastic_and_damping(m, &r.q, &r.qd)
                    + inertial.gravity;
                let mut integral = state.integral;
                for i in 0..2 {
                    // Conditional integration: hold the integral while it would push further
                    // into the limit that is already active.
                    let winding = e[i] * state.saturation_sign[i] > 0.0;
                    if !winding {
                        integral[i] += e[i] * dt;
                    }
                }
                let ed = r.qd - qd;
                let mut p = divide_by_area(m, &tau);
                for i in 0..2 {
                    // Gains scheduled on the learnt k_i/a_i (module notes); 1 without adaptation.
                    let feedback = kp[i] * e[i] + ki[i] * integral[i] + kd[i] * ed[i];
                    p[i] += scale.stiffness[i] * feedback;
                }
                (p, integral)
            }
        }
    }
}

#[inline]
fn divide_by_area(m: &CiliumParams, tau: &Vector2<f64>) -> Vector2<f64> {
    Vector2::new(tau[0] / m.area[0], tau[1] / m.area[1])
}

#[inline]
fn finite2(v: &Vector2<f64>) -> bool {
    v[0].is_finite() && v[1].is_finite()
}

impl<P: TipPath> Controller for TrackingController<P> {
    type State = TrackingState;

    fn desired_tip(&self, t: f64) -> Option<Vector2<f64>> {
        Some(self.path.position(t))
    }

    /// The reference starts at the measured configuration, `q̄(t0) = q0`, and converges to the
    /// path at the CLIK rate `κ`.
    fn start(
        &self,
        t: f64,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
    ) -> Result<TrackingState, ControlError> {
        if !(t.is_finite() && finite2(q) && finite2(qd)) {
            return Err(ControlError::NonFiniteMeasurement);
        }
        let (reference, _) = reference_start(&self.model.length, &self.clik, &self.path, t, q);
        Ok(TrackingState {
            reference,
            integral: Vector2::zeros(),
            saturation_sign: [0.0; 2],
            adaptation: self.start_adaptation()?,
            correction: TipCorrection::default(),
        })
    }

    #[inline]
    fn update(
        &self,
        state: &mut TrackingState,
        t: f64,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
    ) -> Result<ControlOutput, ControlError> {
        if !(t.is_finite() && finite2(q) && finite2(qd)) {
            return Err(ControlError::NonFiniteMeasurement);
        }
        let mut reference = state.reference;
        let (r, reference_angles) = match self.tip_learning {
            Some(learning) => {
                let corrected = Corrected {
                    path: &self.path,
                    correction: &state.correction,
                    harmonics: learning.harmonics,
                };
                reference_advance_at(
                    &self.model.length,
                    &self.clik,
                    &corrected,
                    &mut reference,
                    t,
                )?
            }
            None => reference_advance_at(
                &self.model.length,
                &self.clik,
                &self.path,
                &mut reference,
                t,
            )?,
        };
        let dt = t - state.reference.t;
        let adaptation = self.adapt(state, dt, q, qd);
        let scale = adaptation.map_or(Multipliers::NOMINAL, |a| a.multipliers());
        let (unsaturated, integral) =
            self.law_pressure(state, &scale, dt, (&r, &reference_angles), q, qd);
        if !finite2(&unsaturated) {
            return Err(ControlError::NonFinitePressure);
        }
        let (pressure, saturated) = saturate(&self.model, &unsaturated);
        // Commit the new memory only once everything succeeded.
        state.reference = reference;
        state.integral = integral;
        if let Some(a) = adaptation {
            state.adaptation = Some(AdaptationState {
                command: Some(pressure),
                ..a
            });
        }
        for i in 0..2 {
            state.saturation_sign[i] = if unsaturated[i] > pressure[i] {
                1.0
            } else if unsaturated[i] < pressure[i] {
                -1.0
            } else {
                0.0
            };
        }
        Ok(ControlOutput {
            pressure,
            unsaturated,
            saturated,
            reference: Some(r),
            adaptation: adaptation.map(|_| scale),
        })
    }
}
