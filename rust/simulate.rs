//! The recording simulator (`std`): a plant integrated by RK4 at `dt`, a controller either
//! sampled every `n` steps with the pressures held in between (zero-order hold, as hardware
//! runs it) or evaluated inside the integrator (continuous-time control, as an ODE-solver
//! simulation of the paper runs it), optional first-order valve dynamics, divergence detection,
//! and the metrics of a run.
//!
//! The two timings differ in kind here, not just in accuracy: the computed-torque law steers
//! only through `M v`, and with mg-scale masses in glycerol the plant's velocity relaxes within
//! `M/D ≈ 25 µs`, so a held pressure realizes only a fraction of the commanded acceleration
//! unless the law is re-evaluated far faster than that (DESIGN.md §6).
//!
//! The plant step is RK4 by default (the paper's reference) or, with [`Integrator::Ros2`], the
//! L-stable ROS2 step of [`crate::rosenbrock`], which takes the control period itself as its
//! step (sampled control and ideal valves only; RK4's step-limit checks do not apply to it).
//!
//! A diverging run stops with an error that carries the partial record and the step size that
//! the linearized dynamics say would be stable, instead of filling the record with NaNs.

use crate::control::{ControlError, ControlOutput, Controller};
use crate::dynamics::ModelError;
use crate::integrate::{
    rk4, stable_step, stable_step_with, state_derivative, step_is_stable, Axpy, State, StepLimit,
    MAX_BEND, MAX_BEND_RATE,
};
use crate::kinematics::tip;
use crate::metrics::{convergence_time, error_stats, last_cycle_start, swept_area};
use crate::params::{CiliumParams, ParamError};
use crate::reference::ReferenceSample;
use crate::rosenbrock::ros2_step;
use core::fmt;
use nalgebra::Vector2;
use std::sync::atomic::{AtomicBool, Ordering};

/// Default memory budget of an in-memory record (bytes): 2 GiB. A run whose record would need
/// more is refused before it starts ([`SimulationErrorKind::RecordTooLarge`]); record less
/// often, or stream the record with [`simulate_into`] and a [`Recorder`] that writes it out.
pub const DEFAULT_MEMORY_BUDGET: usize = 2 << 30;

/// Plant steps between two checks of RK4's stability along a run (besides the one at `t = 0`):
/// the stiffness of the linearized dynamics changes with the state, so a step that is stable
/// where a run starts may not be where it goes (DESIGN.md §4).
pub const STABILITY_CHECK_EVERY: usize = 256;

/// Longest a valve may stay saturated without a break before a closed-loop run is stopped
/// (s): a reference that needs pressures the valves cannot give is an error, not a result
/// (DESIGN.md §10, "Reach"). Transients (a start off the loop) saturate for a fraction of it.
pub const MAX_SATURATION: f64 = 1.0;

/// The observer of [`simulate_observed`] is called at least every this many plant steps, so
/// that a run can be cancelled promptly (1024 steps take well under a millisecond).
pub const OBSERVE_EVERY: usize = 1024;

/// When the controller acts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ControlTiming {
    /// Every `n ≥ 1` plant steps, the pressure held in between: a sampled-data controller at
    /// `1/(n·dt)` Hz, as a valve controller runs it.
    Sampled(usize),
    /// At every RK4 stage, i.e. continuous-time control: the law is part of the ODE (what an
    /// ODE-solver simulation such as the paper's does). The controller's memory advances once
    /// per plant step.
    Continuous,
}

/// Settings of a simulation run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SimulationConfig {
    /// Plant integration step (s).
    pub dt: f64,
    /// Simulated time (s).
    pub duration: f64,
    /// When the controller acts.
    pub control: ControlTiming,
    /// Recording period in plant steps (≥ 1).
    pub record_every: usize,
    /// Valve time constant (s): applied pressure follows the command as a first-order lag;
    /// 0 means ideal valves.
    pub valve_time_constant: f64,
    /// Divergence threshold on each bending angle `|q_i L_i|` (rad).
    pub max_bend: f64,
    /// Divergence threshold on each bending rate `|q̇_i L_i|` (rad/s).
    pub max_bend_rate: f64,
    /// Largest in-memory record (bytes) [`simulate`] accepts; see [`DEFAULT_MEMORY_BUDGET`].
    pub memory_budget: usize,
    /// Plant steps between stability checks along the run; 0 checks only at `t = 0`.
    pub stability_check_every: usize,
    /// Longest uninterrupted saturation of a valve before the run stops (s),
    /// [`MAX_SATURATION`] by default; `f64::INFINITY` never stops.
    pub max_saturation: f64,
    /// How the plant advances over one step; [`Integrator::Rk4`] by default.
    pub integrator: Integrator,
}

/// How [`simulate`] advances the plant over one step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Integrator {
    /// Classical RK4 (the paper's reference): explicit, `dt` below the fast mode's limit
    /// ([`stable_step`]; ~6.8e-5 s on the default cilium).
    #[default]
    Rk4,
    /// ROS2 ([`crate::rosenbrock`]): L-stable, second order, takes the control period as its
    /// step. Needs [`ControlTiming::Sampled`] and ideal valves (`valve_time_constant = 0`).
    Ros2,
}

impl SimulationConfig {
    /// `duration` seconds at `dt`, controller sampled and recorder every step, ideal valves.
    pub fn new(dt: f64, duration: f64) -> Self {
        Self {
            dt,
            duration,
            control: ControlTiming::Sampled(1),
            record_every: 1,
            valve_time_constant: 0.0,
            max_bend: MAX_BEND,
            max_bend_rate: MAX_BEND_RATE,
            memory_budget: DEFAULT_MEMORY_BUDGET,
            stability_check_every: STABILITY_CHECK_EVERY,
            max_saturation: MAX_SATURATION,
            integrator: Integrator::Rk4,
        }
    }

    /// Samples an in-memory record of this run holds (every `record_every` steps, plus the
    /// first and the last).
    pub fn recorded_samples(&self) -> usize {
        self.steps() / self.record_every.max(1) + 2
    }

    /// Bytes of an in-memory record of this run ([`Sample`]s).
    pub fn record_bytes(&self) -> f64 {
        self.recorded_samples() as f64 * core::mem::size_of::<Sample>() as f64
    }

    /// Number of plant steps.
    pub fn steps(&self) -> usize {
        (self.duration / self.dt).round() as usize
    }

    fn validate(&self) -> Result<(), SimulationErrorKind> {
        let bad =
            |field, requirement| Err(SimulationErrorKind::InvalidConfig { field, requirement });
        if !(self.dt.is_finite() && self.dt > 0.0) {
            return bad("dt", "finite and > 0 (s)");
        }
        if !(self.duration.is_finite() && self.duration >= self.dt) {
            return bad("duration", "finite and >= dt (s)");
        }
        if self.duration / self.dt > 1e9 {
            return bad("duration", "at most 1e9 steps of dt");
        }
        if self.control == ControlTiming::Sampled(0) {
            return bad("control period", ">= 1 plant step");
        }
        if self.record_every == 0 {
            return bad("record_every", ">= 1 (plant steps)");
        }
        if !(self.valve_time_constant.is_finite() && self.valve_time_constant >= 0.0) {
            return bad("valve_time_constant", "finite and >= 0 (s)");
        }
        if !(self.max_bend > 0.0 && self.max_bend_rate > 0.0) {
            return bad("max_bend/max_bend_rate", "> 0");
        }
        if self.max_saturation.is_nan() || self.max_saturation <= 0.0 {
            return bad("max_saturation", "> 0 (s)");
        }
        let ideal_sampled =
            self.control != ControlTiming::Continuous && self.valve_time_constant == 0.0;
        if self.integrator == Integrator::Ros2 && !ideal_sampled {
            return bad(
                "integrator",
                "RK4 with continuous control or valve dynamics (ROS2 needs sampled control and \
                 valve_time_constant = 0)",
            );
        }
        Ok(())
    }
}

/// One recorded instant.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Sample {
    /// Time (s).
    pub t: f64,
    /// Plant state.
    pub state: State,
    /// Pressure acting on the plant (after valve dynamics) (Pa).
    pub pressure: Vector2<f64>,
    /// Controller's command in force (saturated) and what it asked for.
    pub command: ControlOutput,
    /// Tip position (m).
    pub tip: Vector2<f64>,
    /// Desired tip position at this instant, for path-tracking controllers (m).
    pub tip_desired: Option<Vector2<f64>>,
}

impl Sample {
    /// The reference, for closed-loop runs.
    pub fn reference(&self) -> Option<&ReferenceSample> {
        self.command.reference.as_ref()
    }
}

/// A recorded run.
#[derive(Clone, Debug, PartialEq, Default)]
pub struct Trajectory {
    /// Samples, every `record_every` plant steps, including `t = 0` and the last step.
    pub samples: Vec<Sample>,
}

/// Why a run stopped.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum SimulationErrorKind {
    /// A setting is out of range.
    InvalidConfig {
        /// The field.
        field: &'static str,
        /// Its allowed range.
        requirement: &'static str,
    },
    /// The plant's parameters are invalid.
    InvalidParams(ParamError),
    /// The in-memory record would exceed the memory budget.
    RecordTooLarge {
        /// Samples it would hold.
        samples: usize,
        /// Bytes it would need.
        bytes: f64,
        /// The budget (bytes).
        budget: usize,
    },
    /// The initial state is not finite.
    NonFiniteInitialState,
    /// `dt` is beyond RK4's stability limit at the initial state or, checked along the run,
    /// at a later one.
    StepTooLarge {
        /// Time of the state where the step is unstable (s); 0 for the initial state.
        time: f64,
        /// The requested step (s).
        dt: f64,
        /// The stability estimate.
        limit: StepLimit,
    },
    /// The state became non-finite or exceeded the divergence thresholds.
    Diverged {
        /// Time of the last finite, in-range state (s).
        time: f64,
        /// The step used (s).
        dt: f64,
        /// Stability estimate at the last good state (if it could be computed).
        limit: Option<StepLimit>,
    },
    /// The dynamics could not be evaluated.
    Model(ModelError),
    /// The observer asked to stop (e.g. the user pressed Ctrl-C).
    Cancelled {
        /// Time reached (s).
        time: f64,
    },
    /// The controller failed.
    Control {
        /// Time of the failed update (s).
        time: f64,
        /// The error.
        error: ControlError,
    },
    /// A valve stayed saturated for longer than [`SimulationConfig::max_saturation`].
    Saturated {
        /// Segment (0 = base).
        segment: usize,
        /// When the saturation began (s).
        since: f64,
        /// When the run stopped (s).
        time: f64,
        /// What the controller asked for when it stopped (Pa).
        asked: f64,
    },
}

/// A failed run: what went wrong and everything recorded up to then.
#[derive(Clone, Debug, PartialEq)]
pub struct SimulationError {
    /// What went wrong.
    pub kind: SimulationErrorKind,
    /// The record up to the failure.
    pub partial: Trajectory,
}

impl fmt::Display for SimulationErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::InvalidConfig { field, requirement } => {
                write!(f, "{field} must be {requirement}")
            }
            Self::InvalidParams(e) => write!(f, "invalid plant parameters: {e}"),
            Self::RecordTooLarge {
                samples,
                bytes,
                budget,
            } => write!(
                f,
                "the record of this run would hold {samples} samples, {:.3} GB, beyond the \
                 memory budget of {:.3} GB: record less often (a longer record period), stream \
                 the record to a file, or raise the budget",
                bytes / 1e9,
                *budget as f64 / 1e9
            ),
            Self::NonFiniteInitialState => write!(f, "initial state must be finite"),
            Self::StepTooLarge { time, dt, limit } => {
                write!(
                    f,
                    "dt = {dt:.3e} s exceeds RK4's stability limit {:.3e} s ",
                    limit.boundary
                )?;
                if *time == 0.0 {
                    write!(f, "at the initial state")?;
                } else {
                    write!(f, "at the state reached at t = {time:.6} s")?;
                }
                write!(
                    f,
                    " (stiffest mode {:.3e} 1/s); use dt <= {:.3e} s",
                    limit.fastest_rate, limit.recommended
                )
            }
            Self::Diverged { time, dt, limit } => {
                write!(
                    f,
                    "simulation diverged after t = {time:.6} s with dt = {dt:.3e} s"
                )?;
                match limit {
                    Some(l) if l.has_growing_mode => write!(
                        f,
                        "; the linearized closed loop has a growing mode, so the system itself is \
                         unstable there (RK4 would be stable for dt <= {:.3e} s)",
                        l.recommended
                    ),
                    Some(l) => write!(
                        f,
                        "; RK4 is stable there only for dt < {:.3e} s (stiffest mode {:.3e} 1/s): \
                         use dt <= {:.3e} s",
                        l.boundary, l.fastest_rate, l.recommended
                    ),
                    None => Ok(()),
                }
            }
            Self::Model(e) => write!(f, "dynamics: {e}"),
            Self::Cancelled { time } => write!(f, "simulation cancelled at t = {time:.6} s"),
            Self::Control { time, error } => {
                write!(f, "controller failed at t = {time:.6} s: {error}")
            }
            Self::Saturated {
                segment,
                since,
                time,
                asked,
            } => write!(
                f,
                "valve {} stayed saturated from t = {since:.3} s to {time:.3} s (asking for \
                 {:.1} kPa at the end): the reference needs pressures the valves cannot give; \
                 design the loop inside the cilium's reach (TipLoop.design with the cilium, \
                 cilia.reach)",
                segment + 1,
                asked / 1e3
            ),
        }
    }
}

impl fmt::Display for SimulationError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} ({} samples kept)",
            self.kind,
            self.partial.samples.len()
        )
    }
}

impl std::error::Error for SimulationError {}

fn in_range(x: &State, params: &CiliumParams, cfg: &SimulationConfig) -> bool {
    x.is_finite()
        && (0..2).all(|i| {
            (x.q[i] * params.length[i]).abs() <= cfg.max_bend
                && (x.qd[i] * params.length[i]).abs() <= cfg.max_bend_rate
        })
}

/// Plant state plus the valves' applied pressure (a state only with valve dynamics).
#[derive(Clone, Copy, Debug)]
struct Extended {
    x: State,
    valve: Vector2<f64>,
}

impl Axpy for Extended {
    #[inline]
    fn axpy(&self, k: &Self, h: f64) -> Self {
        Extended {
            x: self.x.axpy(&k.x, h),
            valve: self.valve + k.valve * h,
        }
    }
}

enum StepError {
    Model,
    Control(f64, ControlError),
}

/// Where a run's samples go: [`Trajectory`] keeps them in memory; a recorder that writes them
/// to a file keeps a long run's memory constant.
pub trait Recorder {
    /// Takes the next sample; returning `false` stops the run with
    /// [`SimulationErrorKind::Cancelled`] (e.g. the file could not be written).
    fn record(&mut self, sample: Sample) -> bool;
}

impl Recorder for Trajectory {
    #[inline]
    fn record(&mut self, sample: Sample) -> bool {
        self.samples.push(sample);
        true
    }
}

/// Runs `controller` on `plant` from `x0` at `t = 0`.
///
/// # Example
/// ```
/// use cilia::{simulate::{simulate, SimulationConfig}, integrate::State, CiliumParams, TrapezoidWave};
/// let plant = CiliumParams::nominal();
/// let mut cfg = SimulationConfig::new(5e-5, 8.0);
/// cfg.record_every = 200;
/// let run = simulate(&plant, &TrapezoidWave::paper(8.0), State::default(), &cfg).unwrap();
/// assert_eq!(run.samples.len(), 801);
/// // Open loop: the same trapezoid on both segments gives only a thin crescent (DESIGN.md §9).
/// let design = cilia::TipLoop::design(plant.length, 0.125).unwrap();
/// let m = run.metrics(8.0, Some(design.area()), 0.0);
/// assert!(m.area_ratio.unwrap() < 0.5);
/// ```
pub fn simulate<C: Controller>(
    plant: &CiliumParams,
    controller: &C,
    x0: State,
    cfg: &SimulationConfig,
) -> Result<Trajectory, Box<SimulationError>> {
    simulate_observed(plant, controller, x0, cfg, |_| true)
}

/// [`simulate`] with an observer called with the completed fraction at least every
/// [`OBSERVE_EVERY`] plant steps and about a hundred times per run (for progress bars and
/// cancellation); when it returns `false` the run stops with [`SimulationErrorKind::Cancelled`]
/// and keeps its record.
///
/// The record is sized before the run starts: one beyond `cfg.memory_budget` is refused with
/// [`SimulationErrorKind::RecordTooLarge`] (nothing is allocated).
pub fn simulate_observed<C: Controller>(
    plant: &CiliumParams,
    controller: &C,
    x0: State,
    cfg: &SimulationConfig,
    observer: impl FnMut(f64) -> bool,
) -> Result<Trajectory, Box<SimulationError>> {
    let mut record = Trajectory::default();
    match simulate_reusing(plant, controller, x0, cfg, &mut record, observer) {
        Ok(()) => Ok(record),
        Err(mut e) => {
            e.partial = record;
            Err(e)
        }
    }
}

/// [`simulate_observed`] into `record`, a buffer the caller keeps between runs (cleared first;
/// its allocation is reused): what a batch of many runs does to allocate once per thread,
/// not once per run. On failure `record` holds the samples up to it and the error's `partial`
/// is empty.
pub fn simulate_reusing<C: Controller>(
    plant: &CiliumParams,
    controller: &C,
    x0: State,
    cfg: &SimulationConfig,
    record: &mut Trajectory,
    observer: impl FnMut(f64) -> bool,
) -> Result<(), Box<SimulationError>> {
    record.samples.clear();
    let fail = |kind| {
        Box::new(SimulationError {
            kind,
            partial: Trajectory::default(),
        })
    };
    if let Err(kind) = cfg.validate() {
        return Err(fail(kind));
    }
    let samples = cfg.recorded_samples();
    let too_large = SimulationErrorKind::RecordTooLarge {
        samples,
        bytes: cfg.record_bytes(),
        budget: cfg.memory_budget,
    };
    if cfg.record_bytes() > cfg.memory_budget as f64
        || record.samples.try_reserve_exact(samples).is_err()
    {
        return Err(fail(too_large));
    }
    simulate_into(plant, controller, x0, cfg, record, observer)
}

/// Runs `controller` on `plant` from `x0` at `t = 0`, handing every recorded sample to
/// `recorder` (memory is then whatever the recorder keeps). `observer` as in
/// [`simulate_observed`]. On failure the error's `partial` is empty: the recorder has the
/// samples up to the failure.
pub fn simulate_into<C: Controller, R: Recorder + ?Sized>(
    plant: &CiliumParams,
    controller: &C,
    x0: State,
    cfg: &SimulationConfig,
    recorder: &mut R,
    mut observer: impl FnMut(f64) -> bool,
) -> Result<(), Box<SimulationError>> {
    let fail = |kind| {
        Box::new(SimulationError {
            kind,
            partial: Trajectory::default(),
        })
    };
    if let Err(kind) = cfg.validate() {
        return Err(fail(kind));
    }
    if let Err(e) = plant.validate() {
        return Err(fail(SimulationErrorKind::InvalidParams(e)));
    }
    if !x0.is_finite() {
        return Err(fail(SimulationErrorKind::NonFiniteInitialState));
    }
    let n = cfg.steps();
    let control_error = |time, error| SimulationErrorKind::Control { time, error };
    let tau = cfg.valve_time_constant;

    let mut state = match controller.start(0.0, &x0.q, &x0.qd) {
        Ok(s) => s,
        Err(e) => return Err(fail(control_error(0.0, e))),
    };
    let mut command = match controller.update(&mut state, 0.0, &x0.q, &x0.qd) {
        Ok(c) => c,
        Err(e) => return Err(fail(control_error(0.0, e))),
    };
    // Stability of the integration at time t from state x: with the pressure held (sampled
    // control), or with the law inside the dynamics (continuous control).
    let law = |state: &C::State, t: f64, s: &State| {
        let mut copy = state.clone();
        controller
            .update(&mut copy, t, &s.q, &s.qd)
            .ok()
            .map(|o| o.pressure)
    };
    let step_limit = |state: &C::State, t: f64, x: &State, held: &Vector2<f64>| match cfg.control {
        ControlTiming::Sampled(_) => stable_step(plant, x, held),
        ControlTiming::Continuous => stable_step_with(plant, x, |s| law(state, t, s)),
    };
    let stable_here = |state: &C::State, t: f64, x: &State, held: &Vector2<f64>| match cfg.control {
        ControlTiming::Sampled(_) => step_is_stable(plant, x, cfg.dt, |_| Some(*held)),
        ControlTiming::Continuous => step_is_stable(plant, x, cfg.dt, |s| law(state, t, s)),
    };
    let mut ext = Extended {
        x: x0,
        valve: if tau > 0.0 {
            Vector2::zeros()
        } else {
            command.pressure
        },
    };
    let explicit = cfg.integrator == Integrator::Rk4;
    match step_limit(&state, 0.0, &x0, &ext.valve) {
        Ok(limit) if explicit && cfg.dt > limit.boundary => {
            return Err(fail(SimulationErrorKind::StepTooLarge {
                time: 0.0,
                dt: cfg.dt,
                limit,
            }));
        }
        Ok(_) => {}
        Err(e) => return Err(fail(SimulationErrorKind::Model(e))),
    }

    let sample = |t: f64, ext: &Extended, command: ControlOutput| Sample {
        t,
        state: ext.x,
        pressure: if tau > 0.0 {
            ext.valve
        } else {
            command.pressure
        },
        command,
        tip: tip(&plant.length, &ext.x.q).position,
        tip_desired: controller.desired_tip(t),
    };
    let stopped = |time| SimulationErrorKind::Cancelled { time };
    if !recorder.record(sample(0.0, &ext, command)) {
        return Err(fail(stopped(0.0)));
    }
    let report_every = (n / 100).clamp(1, OBSERVE_EVERY);
    let mut saturated_since: [Option<f64>; 2] = [None; 2];
    for k in 1..=n {
        if k % report_every == 0 && !observer(k as f64 / n as f64) {
            return Err(fail(stopped((k - 1) as f64 * cfg.dt)));
        }
        let t_prev = (k - 1) as f64 * cfg.dt;
        if explicit
            && cfg.stability_check_every > 0
            && k % cfg.stability_check_every == 0
            && stable_here(&state, t_prev, &ext.x, &ext.valve) == Ok(false)
        {
            if let Ok(limit) = step_limit(&state, t_prev, &ext.x, &ext.valve) {
                if cfg.dt > limit.boundary {
                    return Err(fail(SimulationErrorKind::StepTooLarge {
                        time: t_prev,
                        dt: cfg.dt,
                        limit,
                    }));
                }
            }
        }
        let committed = command.pressure;
        let mut stage = 0;
        // Continuous control: the stages run the law on a working copy of the controller's
        // memory that moves forward with the stage times (t + h/2 twice, then t + h), so the
        // reference is computed twice per step, not at every stage; the copy becomes the
        // memory once the step succeeds.
        let continuous = cfg.control == ControlTiming::Continuous;
        let mut working = if continuous {
            Some(state.clone())
        } else {
            None
        };
        let t_next = k as f64 * cfg.dt;
        let stepped = if !explicit {
            // Sampled control, ideal valves (validated): the committed pressure is held over
            // the step.
            ros2_step(plant, &ext.x, &committed, &committed, cfg.dt)
                .map(|x| Extended {
                    x,
                    valve: ext.valve,
                })
                .map_err(|_| StepError::Model)
        } else {
            // The command at one RK4 stage: the committed pressure (sampled control, and the first
            // stage of continuous control), or the law on the working copy at the stage's time.
            let mut stage_command = |ts: f64, x: &State| -> Result<Vector2<f64>, StepError> {
                // The last stage is at the step's end: use the same time as the commit below, so
                // that rounding in t_prev + dt can never make time run backwards.
                let ts = if stage == 3 { t_next } else { ts };
                let cmd = match working.as_mut() {
                    Some(memory) if stage > 0 => {
                        controller
                            .update(memory, ts, &x.q, &x.qd)
                            .map_err(|err| StepError::Control(ts, err))?
                            .pressure
                    }
                    _ => committed,
                };
                stage += 1;
                Ok(cmd)
            };
            if tau > 0.0 {
                rk4(&ext, t_prev, cfg.dt, |ts, e: &Extended| {
                    let cmd = stage_command(ts, &e.x)?;
                    let dx =
                        state_derivative(plant, &e.x, &e.valve).map_err(|_| StepError::Model)?;
                    Ok(Extended {
                        x: dx,
                        valve: (cmd - e.valve) / tau,
                    })
                })
            } else if !continuous {
                // Sampled control, ideal valves: the plant state alone, the committed pressure
                // held over the step (no per-stage command to choose). Its own closure: choosing
                // `committed` inside the one below measured 8% more instructions per loop.
                rk4(&ext.x, t_prev, cfg.dt, |_, x: &State| {
                    state_derivative(plant, x, &committed).map_err(|_| StepError::Model)
                })
                .map(|x| Extended {
                    x,
                    valve: ext.valve,
                })
            } else {
                // Ideal valves: the plant state alone, with the command applied as it is.
                rk4(&ext.x, t_prev, cfg.dt, |ts, x: &State| {
                    let cmd = stage_command(ts, x)?;
                    state_derivative(plant, x, &cmd).map_err(|_| StepError::Model)
                })
                .map(|x| Extended {
                    x,
                    valve: ext.valve,
                })
            }
        };
        let next = match stepped {
            Ok(next) if in_range(&next.x, plant, cfg) => next,
            Err(StepError::Control(time, error)) => return Err(fail(control_error(time, error))),
            _ => {
                // RK4's stable step says which dt would work; ROS2 has no such limit.
                let limit = if explicit {
                    step_limit(&state, t_prev, &ext.x, &ext.valve).ok()
                } else {
                    None
                };
                let kind = SimulationErrorKind::Diverged {
                    time: t_prev,
                    dt: cfg.dt,
                    limit,
                };
                return Err(fail(kind));
            }
        };
        ext = next;
        if let Some(memory) = working {
            state = memory;
        }
        let t = t_next;
        let due = match cfg.control {
            ControlTiming::Sampled(every) => k % every == 0,
            ControlTiming::Continuous => true,
        };
        if due {
            command = match controller.update(&mut state, t, &ext.x.q, &ext.x.qd) {
                Ok(c) => c,
                Err(e) => return Err(fail(control_error(t, e))),
            };
            if tau == 0.0 {
                ext.valve = command.pressure;
            }
            for i in 0..2 {
                match (command.saturated[i], saturated_since[i]) {
                    (false, _) => saturated_since[i] = None,
                    (true, None) => saturated_since[i] = Some(t),
                    (true, Some(since)) if t - since > cfg.max_saturation => {
                        return Err(fail(SimulationErrorKind::Saturated {
                            segment: i,
                            since,
                            time: t,
                            asked: command.unsaturated[i],
                        }));
                    }
                    _ => {}
                }
            }
        }
        if (k % cfg.record_every == 0 || k == n) && !recorder.record(sample(t, &ext, command)) {
            return Err(fail(stopped(t)));
        }
    }
    Ok(())
}

/// Runs many independent simulations (one per job), results in job order: in parallel on all
/// cores with the `parallel` feature, one after another without it.
pub fn simulate_batch<C: Controller + Sync>(
    jobs: &[(CiliumParams, C, State)],
    cfg: &SimulationConfig,
) -> Vec<Result<Trajectory, Box<SimulationError>>> {
    simulate_batch_cancellable(jobs, cfg, &AtomicBool::new(false))
}

/// [`simulate_batch`] that stops every run (with [`SimulationErrorKind::Cancelled`]) within
/// [`OBSERVE_EVERY`] plant steps once `cancel` is set, e.g. by another thread on Ctrl-C.
pub fn simulate_batch_cancellable<C: Controller + Sync>(
    jobs: &[(CiliumParams, C, State)],
    cfg: &SimulationConfig,
    cancel: &AtomicBool,
) -> Vec<Result<Trajectory, Box<SimulationError>>> {
    let run = |(plant, controller, x0): &(CiliumParams, C, State)| {
        simulate_observed(plant, controller, *x0, cfg, |_| {
            !cancel.load(Ordering::Relaxed)
        })
    };
    #[cfg(feature = "parallel")]
    {
        use rayon::prelude::*;
        jobs.par_iter().map(run).collect()
    }
    #[cfg(not(feature = "parallel"))]
    {
        jobs.iter().map(run).collect()
    }
}

/// [`simulate_batch_cancellable`] keeping only what `measure` makes of each run's record (its
/// [`Metrics`], in practice): a record lives only while it is measured, so a batch holds one
/// record per thread however many runs it has (Monte Carlo studies), reused from run to run
/// ([`simulate_reusing`]). A failed run's error keeps its kind and message but not its partial
/// record.
pub fn simulate_batch_measured<C, M, F>(
    jobs: &[(CiliumParams, C, State)],
    cfg: &SimulationConfig,
    cancel: &AtomicBool,
    measure: F,
) -> Vec<Result<M, Box<SimulationError>>>
where
    C: Controller + Sync,
    M: Send,
    F: Fn(&C, &Trajectory) -> M + Sync,
{
    std::thread_local! {
        // One record per thread, reused run after run: a fresh multi-megabyte record per run
        // costs its page faults every time where the allocator returns freed memory to the
        // system eagerly (Dask workers set MALLOC_TRIM_THRESHOLD_; measured 15-20% slower).
        static RECORD: core::cell::RefCell<Trajectory> = core::cell::RefCell::new(Trajectory::default());
    }
    let run = |(plant, controller, x0): &(CiliumParams, C, State)| {
        let observer = |_| !cancel.load(Ordering::Relaxed);
        RECORD.with(|cell| match cell.try_borrow_mut() {
            Ok(mut record) => simulate_reusing(plant, controller, *x0, cfg, &mut record, observer)
                .map(|()| measure(controller, &record)),
            // Never taken (a run does not start another on its thread); a fresh buffer if so.
            Err(_) => {
                let mut record = Trajectory::default();
                simulate_reusing(plant, controller, *x0, cfg, &mut record, observer)
                    .map(|()| measure(controller, &record))
            }
        })
    };
    #[cfg(feature = "parallel")]
    {
        use rayon::prelude::*;
        jobs.par_iter().map(run).collect()
    }
    #[cfg(not(feature = "parallel"))]
    {
        jobs.iter().map(run).collect()
    }
}

/// Measures of one run (DESIGN.md; the paper's Figs. 5–6).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Metrics {
    /// Signed swept area of the tip over the last full cycle (m²).
    pub swept_area: f64,
    /// Signed area of the desired loop (m²), when known.
    pub desired_area: Option<f64>,
    /// `swept_area / desired_area`.
    pub area_ratio: Option<f64>,
    /// RMS tip tracking error `|x̄(t) − x(t)|` over the last cycle (m), closed loop only.
    pub tracking_rms: Option<f64>,
    /// Maximum tip tracking error over the last cycle (m), closed loop only.
    pub tracking_max: Option<f64>,
    /// Time after which the tip error stays below the tolerance (s), closed loop only.
    pub convergence_time: Option<f64>,
    /// Mean applied pressure per segment over the last cycle (Pa).
    pub mean_pressure: [f64; 2],
    /// Root-mean-square applied pressure per segment over the last cycle (Pa). Unlike the mean,
    /// it grows with frequency: the damping term `D(q) q̇` averages to zero over a cycle.
    pub rms_pressure: [f64; 2],
    /// Peak applied pressure per segment over the last cycle (Pa).
    pub peak_pressure: [f64; 2],
    /// Fraction of the run's samples in which each valve was saturated.
    pub saturation_fraction: [f64; 2],
    /// Whether the record covered a full cycle (otherwise the cycle measures use all samples).
    pub full_cycle: bool,
}

impl Trajectory {
    /// Metrics over the last full `period`, with the desired loop's area if known and the
    /// convergence tolerance on the tip error (m).
    pub fn metrics(&self, period: f64, desired_area: Option<f64>, tolerance: f64) -> Metrics {
        let time: Vec<f64> = self.samples.iter().map(|s| s.t).collect();
        let start = last_cycle_start(&time, period);
        let cycle = &self.samples[start.unwrap_or(0)..];
        // The last sample of a full cycle repeats the first one's phase; leave it out so the
        // shoelace closes the polygon once.
        let polygon = if start.is_some() && cycle.len() > 1 {
            &cycle[..cycle.len() - 1]
        } else {
            cycle
        };
        let swept = swept_area(polygon.iter().map(|s| s.tip));
        let errors: Vec<f64> = self
            .samples
            .iter()
            .filter_map(|s| s.tip_desired.map(|x| (x - s.tip).norm()))
            .collect();
        let closed = errors.len() == self.samples.len() && !errors.is_empty();
        let stats = error_stats(
            cycle
                .iter()
                .filter_map(|s| s.tip_desired.map(|x| (x - s.tip).norm())),
        );
        let mut mean = [0.0; 2];
        let mut square = [0.0; 2];
        let mut peak = [f64::NEG_INFINITY; 2];
        let count = polygon.len().max(1) as f64;
        for s in polygon {
            for i in 0..2 {
                mean[i] += s.pressure[i] / count;
                square[i] += s.pressure[i] * s.pressure[i] / count;
                peak[i] = peak[i].max(s.pressure[i]);
            }
        }
        let mut sat = [0.0; 2];
        for s in &self.samples {
            for (i, v) in sat.iter_mut().enumerate() {
                if s.command.saturated[i] {
                    *v += 1.0 / self.samples.len() as f64;
                }
            }
        }
        Metrics {
            swept_area: swept,
            desired_area,
            area_ratio: desired_area.map(|a| swept / a),
            tracking_rms: closed.then_some(stats.rms),
            tracking_max: closed.then_some(stats.max),
            convergence_time: if closed {
                convergence_time(&time, &errors, tolerance)
            } else {
                None
            },
            mean_pressure: mean,
            rms_pressure: square.map(f64::sqrt),
            peak_pressure: peak,
            saturation_fraction: sat,
            full_cycle: start.is_some(),
        }
    }
}
