//! State estimation for a real loop (DESIGN.md §10, "Sensing"): the controller's `q` and `q̇`
//! from curvature measurements that arrive at camera rate, late and noisy. `q̇` is never
//! measured on a rig; here it is the model's rate at the estimated state.
//!
//! **Prediction.** At Re ≪ 1 the cilium is overdamped: its inertial mode relaxes within
//! `M/D ≈ 25 µs` (DESIGN.md §4), far below any control period, so between measurements the
//! estimate follows the model's inertia-free dynamics (eq. 1 without `M q̈ + C q̇`) plus a slowly
//! varying rate disturbance `b` that absorbs model error:
//!
//! `q̇ = D(q)⁻¹ (A P − K q − G(q)) + b`.
//!
//! Unlike the full model this ODE is not stiff (its rates are `k/d`, 3–30 1/s for the default
//! cilium and models identified on the rod), so one RK4 step per millisecond is accurate.
//! With a modelled valve lag `τ` the pressure acting on the cilium is the first-order response
//! to the commands, evaluated in closed form inside each step.
//!
//! **Correction.** A measurement `y` of `q` taken at `t_m ≤ t` (the camera's exposure time; it
//! reaches the controller a latency later) corrects the estimate *at `t_m`*:
//! `q̂ ← q̂ + α (y − q̂)`, `b ← b + (β/Δ) (y − q̂)` with `Δ` the time since the previous
//! measurement, and the estimate is then predicted again from `t_m` to now over the recorded
//! commands. The record is a fixed ring of [`HISTORY`] updates: bounded work, no allocation, and
//! latencies up to `HISTORY` control periods.
//!
//! **Gains.** Per measurement, the estimation error of a slow plant obeys
//! `e' = (1 − α) e + Δ u`, `u' = u − β e` (`u` the unabsorbed model error). The defaults
//! `α = 0.5`, `β = 1/16` put both poles at `z = 0.75`: a critically damped error that settles in
//! about ten measurements, while white noise on `y` is passed on with a gain of
//! `α/√(1 − (1 − α)²) ≈ 0.58`.

use crate::dynamics::{damping_matrix, elastic_force};
use crate::inertia::inertial_terms;
use crate::params::CiliumParams;
use core::fmt;
use nalgebra::{Matrix2, Vector2};

/// Number of past updates the estimator keeps for delayed measurements.
pub const HISTORY: usize = 128;

/// Settings of the estimator (immutable): the model and the observer gains.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimator {
    /// The controller's model of the cilium.
    pub model: CiliumParams,
    /// `α` per segment, in `(0, 1]`: the fraction of a measurement's innovation taken into `q̂`.
    pub position_gain: [f64; 2],
    /// `β` per segment, `≥ 0`: the rate-disturbance gain per measurement (dimensionless).
    pub bias_gain: [f64; 2],
    /// Largest prediction step (s).
    pub max_step: f64,
    /// First-order valve time constant (s) between command and pressure; 0 for ideal valves.
    pub valve_time_constant: f64,
}

/// One past update: the estimate there and the command applied from then on.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
struct Entry {
    t: f64,
    q: Vector2<f64>,
    valve: Vector2<f64>,
    command: Vector2<f64>,
}

/// The estimator's memory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EstimatorState {
    now: f64,
    q: Vector2<f64>,
    bias: Vector2<f64>,
    valve: Vector2<f64>,
    command: Vector2<f64>,
    last_measurement: f64,
    history: [Entry; HISTORY],
    /// Index of the oldest entry.
    head: usize,
    len: usize,
}

/// What the estimator knows at one update.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Estimate {
    /// `q̂` (1/m).
    pub q: Vector2<f64>,
    /// `q̂'` (1/(m·s)): the model's rate at `q̂` plus the disturbance estimate.
    pub qd: Vector2<f64>,
    /// The rate disturbance `b` (1/(m·s)).
    pub bias: Vector2<f64>,
    /// The modelled pressure acting on the cilium (Pa).
    pub pressure: Vector2<f64>,
    /// `y − q̂(t_m)` of the measurement fused at this update, if any (1/m).
    pub innovation: Option<Vector2<f64>>,
}

/// Why an estimator update failed. The state is unchanged on error.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum EstimatorError {
    /// A setting is out of range.
    InvalidSettings {
        /// The setting.
        field: &'static str,
        /// Its allowed range.
        requirement: &'static str,
    },
    /// Time, a measurement or a command was NaN or infinite.
    NonFiniteInput,
    /// The update time is before the previous one.
    TimeWentBackwards,
    /// A measurement's time is after the update time.
    MeasurementFromFuture,
    /// A measurement is older than the recorded history (`HISTORY` updates).
    MeasurementTooOld {
        /// How old it is (s).
        age: f64,
        /// The oldest time still recorded, as an age (s).
        limit: f64,
    },
    /// The interval since the last update needs more prediction steps than allowed.
    IntervalTooLong,
    /// The prediction became non-finite (the model cannot be evaluated there).
    NonFiniteEstimate,
}

impl fmt::Display for EstimatorError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidSettings { field, requirement } => {
                write!(f, "estimator {field} must be {requirement}")
            }
            Self::NonFiniteInput => write!(f, "non-finite time, measurement or command"),
            Self::TimeWentBackwards => write!(f, "estimator time went backwards"),
            Self::MeasurementFromFuture => {
                write!(f, "measurement time is after the update time")
            }
            Self::MeasurementTooOld { age, limit } => write!(
                f,
                "measurement is {age:.4} s old but the estimator keeps only {limit:.4} s \
                 ({HISTORY} updates): lower the latency or lengthen the control period"
            ),
            Self::IntervalTooLong => write!(
                f,
                "interval since the last estimator update is longer than {MAX_SUBSTEPS} \
                 prediction steps: restart the estimator after a pause"
            ),
            Self::NonFiniteEstimate => write!(f, "estimate became non-finite"),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for EstimatorError {}

/// Most prediction steps one interval may take (bounded work per update).
pub const MAX_SUBSTEPS: usize = 64;

#[inline]
fn finite2(v: &Vector2<f64>) -> bool {
    v[0].is_finite() && v[1].is_finite()
}

impl Estimator {
    /// An estimator for `model` with the default gains (`α = 0.5`, `β = 1/16`), 1-ms prediction
    /// steps and ideal valves.
    pub fn new(model: CiliumParams) -> Self {
        Self {
            model,
            position_gain: [0.5; 2],
            bias_gain: [1.0 / 16.0; 2],
            max_step: 1e-3,
            valve_time_constant: 0.0,
        }
    }

    /// Checks the settings; the error names the first offender.
    pub fn validate(&self) -> Result<(), EstimatorError> {
        let bad = |field, requirement| Err(EstimatorError::InvalidSettings { field, requirement });
        if !self.position_gain.iter().all(|a| *a > 0.0 && *a <= 1.0) {
            return bad("position_gain", "in (0, 1]");
        }
        if !self.bias_gain.iter().all(|b| b.is_finite() && *b >= 0.0) {
            return bad("bias_gain", "finite and >= 0");
        }
        if !(self.max_step.is_finite() && self.max_step > 0.0) {
            return bad("max_step", "finite and > 0 (s)");
        }
        if !(self.valve_time_constant.is_finite() && self.valve_time_constant >= 0.0) {
            return bad("valve_time_constant", "finite and >= 0 (s)");
        }
        if self.model.validate().is_err() {
            return bad("model", "valid cilium parameters");
        }
        Ok(())
    }

    /// Memory for a run that starts at `t` from the measured `q`, with the valves at `pressure`.
    pub fn start(
        &self,
        t: f64,
        q: &Vector2<f64>,
        pressure: &Vector2<f64>,
    ) -> Result<EstimatorState, EstimatorError> {
        self.validate()?;
        if !(t.is_finite() && finite2(q) && finite2(pressure)) {
            return Err(EstimatorError::NonFiniteInput);
        }
        Ok(EstimatorState {
            now: t,
            q: *q,
            bias: Vector2::zeros(),
            valve: *pressure,
            command: *pressure,
            last_measurement: t,
            history: [Entry::default(); HISTORY],
            head: 0,
            len: 0,
        })
    }

    /// The pressure acting at `h` seconds into an interval that started with the valves at
    /// `valve` and the command `command` (exact first-order response).
    #[inline]
    fn valve_at(&self, valve: &Vector2<f64>, command: &Vector2<f64>, h: f64) -> Vector2<f64> {
        if self.valve_time_constant > 0.0 {
            let decay = libm::exp(-h / self.valve_time_constant);
            command + (valve - command) * decay
        } else {
            *command
        }
    }

    /// The inertia-free rate `D(q)⁻¹ (A P − K q − G(q)) + b`.
    #[inline]
    fn rate(&self, q: &Vector2<f64>, pressure: &Vector2<f64>, bias: &Vector2<f64>) -> Vector2<f64> {
        let m = &self.model;
        let mut force =
            Vector2::new(m.area[0] * pressure[0], m.area[1] * pressure[1]) - elastic_force(m, q);
        if m.has_gravity() {
            force -= inertial_terms(m, q, &Vector2::zeros()).gravity;
        }
        solve2(&damping_matrix(m, q), &force) + bias
    }

    /// `q` after `span` seconds from `q` with the valves starting at `valve` under `command`.
    fn predict(
        &self,
        q: &Vector2<f64>,
        valve: &Vector2<f64>,
        command: &Vector2<f64>,
        bias: &Vector2<f64>,
        span: f64,
    ) -> Result<Vector2<f64>, EstimatorError> {
        if span <= 0.0 {
            return Ok(*q);
        }
        // A hair of tolerance: a 1-ms interval computed from large times is 1 ms ± 1 ulp.
        let steps_f = libm::ceil(span / self.max_step - 1e-9);
        if steps_f.is_nan() || steps_f > MAX_SUBSTEPS as f64 {
            return Err(EstimatorError::IntervalTooLong);
        }
        let steps = (steps_f as usize).max(1);
        let h = span / steps as f64;
        let mut x = *q;
        for n in 0..steps {
            let t0 = n as f64 * h;
            let p0 = self.valve_at(valve, command, t0);
            let pm = self.valve_at(valve, command, t0 + 0.5 * h);
            let p1 = self.valve_at(valve, command, t0 + h);
            let k1 = self.rate(&x, &p0, bias);
            let k2 = self.rate(&(x + k1 * (0.5 * h)), &pm, bias);
            let k3 = self.rate(&(x + k2 * (0.5 * h)), &pm, bias);
            let k4 = self.rate(&(x + k3 * h), &p1, bias);
            x += (k1 + (k2 + k3) * 2.0 + k4) * (h / 6.0);
        }
        if finite2(&x) {
            Ok(x)
        } else {
            Err(EstimatorError::NonFiniteEstimate)
        }
    }

    /// Advances the estimate to time `t` (the last command acted since the previous update) and
    /// fuses `measurement = (t_m, y)` if given: `y` is `q` as measured at time `t_m ≤ t`.
    ///
    /// Allocation-free and panic-free; at most `HISTORY · MAX_SUBSTEPS` prediction steps.
    pub fn update(
        &self,
        state: &mut EstimatorState,
        t: f64,
        measurement: Option<(f64, Vector2<f64>)>,
    ) -> Result<Estimate, EstimatorError> {
        if !t.is_finite() {
            return Err(EstimatorError::NonFiniteInput);
        }
        if t < state.now {
            return Err(EstimatorError::TimeWentBackwards);
        }
        if let Some((tm, y)) = measurement {
            if !(tm.is_finite() && finite2(&y)) {
                return Err(EstimatorError::NonFiniteInput);
            }
            if tm > t {
                return Err(EstimatorError::MeasurementFromFuture);
            }
        }
        if measurement.is_none() {
            // Prediction only (most updates at camera rate): nothing recorded is rewritten, so
            // compute first and commit in place, without copying the history.
            let (q, valve) = if t > state.now {
                let span = t - state.now;
                let q = self.predict(&state.q, &state.valve, &state.command, &state.bias, span)?;
                (q, self.valve_at(&state.valve, &state.command, span))
            } else {
                (state.q, state.valve)
            };
            let qd = self.rate(&q, &valve, &state.bias);
            if !finite2(&qd) {
                return Err(EstimatorError::NonFiniteEstimate);
            }
            if t > state.now {
                let entry = Entry {
                    t: state.now,
                    q: state.q,
                    valve: state.valve,
                    command: state.command,
                };
                state.push(entry);
                state.q = q;
                state.valve = valve;
                state.now = t;
            }
            return Ok(Estimate {
                q,
                qd,
                bias: state.bias,
                pressure: valve,
                innovation: None,
            });
        }
        // A measurement rewrites the recorded past: work on a copy, commit on success.
        let mut s = *state;
        if t > s.now {
            let span = t - s.now;
            let q = self.predict(&s.q, &s.valve, &s.command, &s.bias, span)?;
            s.push(Entry {
                t: s.now,
                q: s.q,
                valve: s.valve,
                command: s.command,
            });
            s.valve = self.valve_at(&s.valve, &s.command, span);
            s.q = q;
            s.now = t;
        }
        let innovation = match measurement {
            Some((tm, y)) => Some(self.fuse(&mut s, tm, &y)?),
            None => None,
        };
        let estimate = Estimate {
            q: s.q,
            qd: self.rate(&s.q, &s.valve, &s.bias),
            bias: s.bias,
            pressure: s.valve,
            innovation,
        };
        if !finite2(&estimate.qd) {
            return Err(EstimatorError::NonFiniteEstimate);
        }
        *state = s;
        Ok(estimate)
    }

    /// Corrects the estimate at `tm` and predicts it again up to `s.now`; returns the
    /// innovation.
    fn fuse(
        &self,
        s: &mut EstimatorState,
        tm: f64,
        y: &Vector2<f64>,
    ) -> Result<Vector2<f64>, EstimatorError> {
        // The newest recorded point at or before tm: an entry, or the present itself.
        let mut start = s.len; // s.len means "the present"
        if tm < s.now {
            start = match (0..s.len).rev().find(|&k| s.entry(k).t <= tm) {
                Some(k) => k,
                None => {
                    let oldest = if s.len > 0 { s.entry(0).t } else { s.now };
                    return Err(EstimatorError::MeasurementTooOld {
                        age: s.now - tm,
                        limit: s.now - oldest,
                    });
                }
            };
        }
        let (base, until) = if start == s.len {
            (
                Entry {
                    t: s.now,
                    q: s.q,
                    valve: s.valve,
                    command: s.command,
                },
                s.now,
            )
        } else {
            let next = if start + 1 < s.len {
                s.entry(start + 1).t
            } else {
                s.now
            };
            (s.entry(start), next)
        };
        let offset = tm - base.t;
        let at_tm = self.predict(&base.q, &base.valve, &base.command, &s.bias, offset)?;
        let innovation = y - at_tm;
        // The disturbance learns only from measurements newer than the last one (a repeated or
        // out-of-order frame carries no new rate information).
        let interval = tm - s.last_measurement;
        let mut corrected = at_tm;
        for i in 0..2 {
            corrected[i] += self.position_gain[i] * innovation[i];
            if interval > 0.0 {
                s.bias[i] += self.bias_gain[i] / interval.max(self.max_step) * innovation[i];
            }
        }
        s.last_measurement = s.last_measurement.max(tm);
        // Predict forward again over the recorded commands, rewriting the recorded estimates so
        // that a later, older-stamped measurement sees the corrected past.
        let valve_tm = self.valve_at(&base.valve, &base.command, offset);
        let mut q = self.predict(&corrected, &valve_tm, &base.command, &s.bias, until - tm)?;
        for k in start + 1..s.len {
            let e = s.entry(k);
            s.set_entry_q(k, q);
            let next = if k + 1 < s.len {
                s.entry(k + 1).t
            } else {
                s.now
            };
            q = self.predict(&q, &e.valve, &e.command, &s.bias, next - e.t)?;
        }
        s.q = q;
        Ok(innovation)
    }

    /// Records the command applied from now on (call after the controller's update).
    pub fn command(&self, state: &mut EstimatorState, pressure: &Vector2<f64>) {
        if finite2(pressure) {
            state.command = *pressure;
        }
    }
}

impl EstimatorState {
    /// Time of the current estimate (s).
    pub fn time(&self) -> f64 {
        self.now
    }

    /// The current estimate `q̂` (1/m).
    pub fn q(&self) -> Vector2<f64> {
        self.q
    }

    fn entry(&self, k: usize) -> Entry {
        self.history[(self.head + k) % HISTORY]
    }

    fn set_entry_q(&mut self, k: usize, q: Vector2<f64>) {
        self.history[(self.head + k) % HISTORY].q = q;
    }

    fn push(&mut self, e: Entry) {
        if self.len < HISTORY {
            self.history[(self.head + self.len) % HISTORY] = e;
            self.len += 1;
        } else {
            self.history[self.head] = e;
            self.head = (self.head + 1) % HISTORY;
        }
    }
}

/// `D⁻¹ f` for the 2×2 damping matrix (symmetric positive definite for valid parameters); a
/// singular `D` gives zeros rather than a panic.
#[inline]
fn solve2(d: &Matrix2<f64>, f: &Vector2<f64>) -> Vector2<f64> {
    let det = d[(0, 0)] * d[(1, 1)] - d[(0, 1)] * d[(1, 0)];
    if det == 0.0 || !det.is_finite() {
        return Vector2::zeros();
    }
    Vector2::new(
        (d[(1, 1)] * f[0] - d[(0, 1)] * f[1]) / det,
        (d[(0, 0)] * f[1] - d[(1, 0)] * f[0]) / det,
    )
}
