//! Simulation entry points: built-in plant (single and batch, GIL released, rayon), external
//! Python plants, and metrics of recorded arrays.

use super::controller::PyController;
use super::convert::{params_from_dict, rows, value_error};
use super::SimulationError as PySimulationError;
use crate::control::{ControlError, ControlOutput, Controller, TrackingController, TrackingState};
use crate::integrate::State;
use crate::params::CiliumParams;
use crate::pressure::TrapezoidWave;
use crate::reference::ReferenceSample;
use crate::schedule::{Interpolation, PressureSchedule};
use crate::simulate::{
    simulate_batch_cancellable, simulate_batch_measured, simulate_into, simulate_observed,
    ControlTiming, Integrator, Recorder, Sample, SimulationConfig, SimulationError,
    SimulationErrorKind, Trajectory, MAX_SATURATION,
};
use crate::trajectory::TipLoop;
use nalgebra::Vector2;
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};
use std::sync::atomic::{AtomicBool, Ordering};

/// Where the pressures come from (one per run; the size difference between variants does not
/// matter here).
#[derive(Clone)]
#[allow(clippy::large_enum_variant)]
enum Source {
    Wave(TrapezoidWave),
    Schedule(PressureSchedule),
    Tracking(TrackingController<TipLoop>),
}

#[derive(Clone)]
#[allow(clippy::large_enum_variant)]
enum SourceState {
    Open,
    Tracking(TrackingState),
}

impl Controller for Source {
    type State = SourceState;

    fn start(
        &self,
        t: f64,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
    ) -> Result<SourceState, ControlError> {
        match self {
            Self::Tracking(c) => c.start(t, q, qd).map(SourceState::Tracking),
            _ => Ok(SourceState::Open),
        }
    }

    fn update(
        &self,
        s: &mut SourceState,
        t: f64,
        q: &Vector2<f64>,
        qd: &Vector2<f64>,
    ) -> Result<ControlOutput, ControlError> {
        match (self, s) {
            (Self::Wave(w), _) => w.update(&mut (), t, q, qd),
            (Self::Schedule(p), _) => p.update(&mut (), t, q, qd),
            (Self::Tracking(c), SourceState::Tracking(st)) => c.update(st, t, q, qd),
            (Self::Tracking(_), SourceState::Open) => Err(ControlError::NonFiniteMeasurement),
        }
    }

    fn desired_tip(&self, t: f64) -> Option<Vector2<f64>> {
        match self {
            Self::Tracking(c) => c.desired_tip(t),
            _ => None,
        }
    }
}

impl Source {
    /// The period over which cycle metrics are taken, and the desired loop's area.
    fn cycle(&self) -> (Option<f64>, Option<f64>) {
        match self {
            Self::Wave(w) => (Some(w.period), None),
            Self::Schedule(_) => (None, None),
            Self::Tracking(c) => (Some(c.path.period()), Some(c.path.area())),
        }
    }

    /// Whether the source adapts its model (its record then has the multipliers).
    fn adaptive(&self) -> bool {
        matches!(self, Self::Tracking(c) if c.adaptation.is_some())
    }
}

fn number<'py>(d: &Bound<'py, PyDict>, key: &str, what: &str) -> PyResult<f64> {
    d.get_item(key)?
        .ok_or_else(|| value_error(format!("{what} needs '{key}'")))?
        .extract::<f64>()
        .map_err(|_| value_error(format!("{what} '{key}' must be a number")))
}

/// The optional "cycles" key: missing or None for an endless wave, else an integer >= 1.
fn cycles_from_dict(d: &Bound<'_, PyDict>) -> PyResult<Option<u32>> {
    match d.get_item("cycles")? {
        None => Ok(None),
        Some(v) if v.is_none() => Ok(None),
        Some(v) => match v.extract::<u32>() {
            Ok(n) if n >= 1 => Ok(Some(n)),
            _ => Err(value_error(format!(
                "trapezoid cycles must be None or an integer >= 1, got {v}"
            ))),
        },
    }
}

fn wave_from_dict(d: &Bound<'_, PyDict>) -> PyResult<TrapezoidWave> {
    let pair = |k: &str| -> PyResult<[f64; 2]> {
        d.get_item(k)?
            .ok_or_else(|| value_error(format!("trapezoid needs '{k}'")))?
            .extract::<[f64; 2]>()
            .map_err(|_| {
                value_error(format!(
                    "trapezoid '{k}' must be two numbers (Pa, one per segment)"
                ))
            })
    };
    let w = TrapezoidWave {
        amplitude: pair("amplitude")?,
        baseline: pair("baseline")?,
        period: number(d, "period", "trapezoid")?,
        rise: number(d, "rise", "trapezoid")?,
        hold: number(d, "hold", "trapezoid")?,
        fall: number(d, "fall", "trapezoid")?,
        delay: number(d, "delay", "trapezoid")?,
        cycles: cycles_from_dict(d)?,
    };
    w.validate().map_err(|e| value_error(e.to_string()))?;
    Ok(w)
}

fn schedule_from_parts(
    start: f64,
    step: f64,
    values: &PyReadonlyArray2<'_, f64>,
    interpolation: &str,
) -> PyResult<PressureSchedule> {
    let interp = match interpolation {
        "hold" => Interpolation::Hold,
        "linear" => Interpolation::Linear,
        other => {
            return Err(value_error(format!(
                "interpolation must be 'hold' or 'linear', not '{other}'"
            )))
        }
    };
    let v = rows(values, "pressure")?;
    PressureSchedule::new(start, step, v, interp).map_err(|e| value_error(e.to_string()))
}

#[allow(clippy::too_many_arguments)]
/// The longest saturation a closed-loop run accepts (s): > 0, `inf` for no limit.
fn saturation_limit(value: f64) -> PyResult<f64> {
    if value > 0.0 {
        Ok(value)
    } else {
        Err(value_error(format!(
            "max_saturation must be > 0 (s; inf for no limit), got {value}"
        )))
    }
}

/// `"rk4"` or `"ros2"` (the Python wrapper resolves `"auto"` to one of them).
fn integrator_from_name(name: &str) -> PyResult<Integrator> {
    match name {
        "rk4" => Ok(Integrator::Rk4),
        "ros2" => Ok(Integrator::Ros2),
        other => Err(value_error(format!(
            "integrator must be 'rk4' or 'ros2', not '{other}'"
        ))),
    }
}

fn integrator_name(integrator: Integrator) -> &'static str {
    match integrator {
        Integrator::Rk4 => "rk4",
        Integrator::Ros2 => "ros2",
    }
}

#[allow(clippy::too_many_arguments)]
fn config(
    duration: f64,
    dt: f64,
    timing: &str,
    control_every: usize,
    record_every: usize,
    valve_time_constant: f64,
    integrator: &str,
) -> PyResult<SimulationConfig> {
    let mut cfg = SimulationConfig::new(dt, duration);
    cfg.integrator = integrator_from_name(integrator)?;
    cfg.control = match timing {
        "sampled" => ControlTiming::Sampled(control_every),
        "continuous" => ControlTiming::Continuous,
        other => {
            return Err(value_error(format!(
                "timing must be 'sampled' or 'continuous', not '{other}'"
            )))
        }
    };
    cfg.record_every = record_every;
    cfg.valve_time_constant = valve_time_constant;
    if !(dt.is_finite() && dt > 0.0) {
        return Err(value_error(format!(
            "dt must be finite and > 0 (s), got {dt}"
        )));
    }
    if !(duration.is_finite() && duration >= dt) {
        return Err(value_error(format!(
            "duration must be finite and >= dt (s), got {duration}"
        )));
    }
    if duration / dt > 1e9 {
        return Err(value_error("duration / dt must be at most 1e9 steps"));
    }
    if control_every == 0 || record_every == 0 {
        return Err(value_error(
            "control_every and record_every must be >= 1 (plant steps)",
        ));
    }
    if !(valve_time_constant.is_finite() && valve_time_constant >= 0.0) {
        return Err(value_error(
            "valve_time_constant must be finite and >= 0 (s)",
        ));
    }
    // ROS2's own conditions (sampled control, ideal valves) are the core's to refuse
    // (SimulationConfig::validate), before any step.
    Ok(cfg)
}

fn initial_state(x0: Option<&Bound<'_, PyAny>>) -> PyResult<State> {
    let Some(o) = x0 else {
        return Ok(State::default());
    };
    let v: [f64; 4] = o
        .extract()
        .map_err(|_| value_error("x0 must be four numbers (q1, q2, qd1, qd2)"))?;
    if !v.iter().all(|x| x.is_finite()) {
        return Err(value_error("x0 must be finite (no NaN or inf)"));
    }
    Ok(State {
        q: Vector2::new(v[0], v[1]),
        qd: Vector2::new(v[2], v[3]),
    })
}

fn vectors<'py>(
    py: Python<'py>,
    s: &[Sample],
    f: impl Fn(&Sample) -> Vector2<f64>,
) -> Bound<'py, numpy::PyArray2<f64>> {
    Array2::from_shape_fn((s.len(), 2), |(i, j)| f(&s[i])[j]).into_pyarray(py)
}

fn reference_vectors<'py>(
    py: Python<'py>,
    s: &[Sample],
    f: impl Fn(&ReferenceSample) -> Vector2<f64>,
) -> Bound<'py, numpy::PyArray2<f64>> {
    Array2::from_shape_fn((s.len(), 2), |(i, j)| {
        s[i].reference().map_or(f64::NAN, |r| f(r)[j])
    })
    .into_pyarray(py)
}

/// A record as a dict of arrays (reference arrays only for closed-loop runs, the model
/// multipliers only for adaptive controllers).
fn record_to_dict<'py>(
    py: Python<'py>,
    s: &[Sample],
    closed_loop: bool,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item(
        "time",
        Array1::from_iter(s.iter().map(|x| x.t)).into_pyarray(py),
    )?;
    d.set_item("q", vectors(py, s, |x| x.state.q))?;
    d.set_item("qd", vectors(py, s, |x| x.state.qd))?;
    d.set_item("pressure", vectors(py, s, |x| x.pressure))?;
    d.set_item("command", vectors(py, s, |x| x.command.pressure))?;
    d.set_item("unsaturated", vectors(py, s, |x| x.command.unsaturated))?;
    d.set_item(
        "saturated",
        Array2::from_shape_fn((s.len(), 2), |(i, j)| s[i].command.saturated[j]).into_pyarray(py),
    )?;
    d.set_item("tip", vectors(py, s, |x| x.tip))?;
    if closed_loop {
        d.set_item("q_ref", reference_vectors(py, s, |r| r.q))?;
        d.set_item("qd_ref", reference_vectors(py, s, |r| r.qd))?;
        d.set_item("qdd_ref", reference_vectors(py, s, |r| r.qdd))?;
        d.set_item(
            "tip_ref",
            Array2::from_shape_fn((s.len(), 2), |(i, j)| {
                s[i].tip_desired.map_or(f64::NAN, |x| x[j])
            })
            .into_pyarray(py),
        )?;
        d.set_item("tip_of_q_ref", reference_vectors(py, s, |r| r.tip()))?;
        d.set_item(
            "condition",
            Array1::from_iter(
                s.iter()
                    .map(|x| x.reference().map_or(f64::NAN, |r| r.condition())),
            )
            .into_pyarray(py),
        )?;
        d.set_item(
            "damping",
            Array1::from_iter(
                s.iter()
                    .map(|x| x.reference().map_or(f64::NAN, |r| r.damping)),
            )
            .into_pyarray(py),
        )?;
    }
    if s.first().is_some_and(|x| x.command.adaptation.is_some()) {
        let scale = |f: fn(&crate::adaptation::Multipliers) -> [f64; 2]| {
            Array2::from_shape_fn((s.len(), 2), |(i, j)| {
                s[i].command.adaptation.map_or(f64::NAN, |m| f(&m)[j])
            })
            .into_pyarray(py)
        };
        d.set_item("stiffness_scale", scale(|m| m.stiffness))?;
        d.set_item("damping_scale", scale(|m| m.damping))?;
    }
    Ok(d)
}

fn metrics_to_dict<'py>(
    py: Python<'py>,
    m: &crate::simulate::Metrics,
) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("swept_area", m.swept_area)?;
    d.set_item("desired_area", m.desired_area)?;
    d.set_item("area_ratio", m.area_ratio)?;
    d.set_item("tracking_rms", m.tracking_rms)?;
    d.set_item("tracking_max", m.tracking_max)?;
    d.set_item("convergence_time", m.convergence_time)?;
    d.set_item("mean_pressure", m.mean_pressure)?;
    d.set_item("rms_pressure", m.rms_pressure)?;
    d.set_item("peak_pressure", m.peak_pressure)?;
    d.set_item("saturation_fraction", m.saturation_fraction)?;
    d.set_item("full_cycle", m.full_cycle)?;
    Ok(d)
}

/// Convergence tolerance for the metrics: 2% of the diameter of a disc of the loop's area.
fn tolerance(area: Option<f64>) -> f64 {
    area.map_or(0.0, |a| {
        0.02 * 2.0 * (a.abs() / core::f64::consts::PI).sqrt()
    })
}

fn result_dict<'py>(
    py: Python<'py>,
    tr: &Trajectory,
    source: &Source,
    period: Option<f64>,
    cfg: &SimulationConfig,
) -> PyResult<Bound<'py, PyDict>> {
    let closed = matches!(source, Source::Tracking(_));
    let d = record_to_dict(py, &tr.samples, closed)?;
    let (period, metrics) = run_metrics(tr, source, period);
    if !tr.samples.is_empty() {
        d.set_item("metrics", metrics_to_dict(py, &metrics)?)?;
    }
    d.set_item("period", period)?;
    set_method(&d, cfg)?;
    Ok(d)
}

/// The metrics period (given, else the source's cycle, else the whole run) and the metrics
/// over it, with the source's desired area and convergence tolerance.
fn run_metrics(
    tr: &Trajectory,
    source: &Source,
    period: Option<f64>,
) -> (f64, crate::simulate::Metrics) {
    let (p, area) = source.cycle();
    let period = period
        .or(p)
        .unwrap_or_else(|| tr.samples.last().map_or(0.0, |s| s.t));
    (period, tr.metrics(period, area, tolerance(area)))
}

/// What a run's result says of how it was computed.
fn set_method(d: &Bound<'_, PyDict>, cfg: &SimulationConfig) -> PyResult<()> {
    d.set_item("integrator", integrator_name(cfg.integrator))?;
    d.set_item("dt", cfg.dt)
}

/// A `SimulationError` (or the original Python error, e.g. `KeyboardInterrupt`) carrying the
/// partial record as `.partial`.
fn simulation_error(
    py: Python<'_>,
    e: &SimulationError,
    source: &Source,
    interrupt: Option<PyErr>,
) -> PyErr {
    let partial = record_to_dict(
        py,
        &e.partial.samples,
        matches!(source, Source::Tracking(_)),
    );
    let err = interrupt.unwrap_or_else(|| match e.kind {
        SimulationErrorKind::InvalidConfig { .. }
        | SimulationErrorKind::InvalidParams(_)
        | SimulationErrorKind::RecordTooLarge { .. }
        | SimulationErrorKind::NonFiniteInitialState => value_error(e.kind.to_string()),
        _ => PySimulationError::new_err(e.to_string()),
    });
    let value = err.value(py);
    if let Ok(p) = partial {
        let _ = value.setattr("partial", p);
    }
    let (kind, recommended) = match e.kind {
        SimulationErrorKind::StepTooLarge { limit, .. } => {
            ("step_too_large", Some(limit.recommended))
        }
        SimulationErrorKind::Diverged { limit, .. } => (
            if limit.is_some_and(|l| l.has_growing_mode) {
                "unstable"
            } else {
                "diverged"
            },
            limit.map(|l| l.recommended),
        ),
        SimulationErrorKind::Cancelled { .. } => ("cancelled", None),
        SimulationErrorKind::Control { .. } => ("controller", None),
        SimulationErrorKind::Saturated { .. } => ("saturated", None),
        SimulationErrorKind::Model(_) => ("model", None),
        _ => ("invalid", None),
    };
    let _ = value.setattr("kind", kind);
    let _ = value.setattr("recommended_dt", recommended);
    err
}

/// Bytes per recorded sample in NumPy arrays (what `record_to_dict` makes of a [`Sample`]).
fn array_bytes_per_sample(closed_loop: bool, adaptive: bool) -> usize {
    // time, q, qd, pressure, command, unsaturated, tip (f64) + saturated (bool)
    let open = 8 + 6 * 16 + 2;
    // q_ref, qd_ref, qdd_ref, tip_ref, tip_of_q_ref, condition, damping
    let closed = if closed_loop { 5 * 16 + 2 * 8 } else { 0 };
    // stiffness_scale, damping_scale
    open + closed + if adaptive { 2 * 16 } else { 0 }
}

/// Refuses a run whose records would not fit in `budget` bytes, before it starts: `runs`
/// records of `samples` samples, each held once in Rust and `copies` times as NumPy arrays.
fn check_memory(
    samples: usize,
    runs: usize,
    copies: usize,
    closed_loop: bool,
    adaptive: bool,
    budget: usize,
    record_period: f64,
) -> PyResult<()> {
    let per =
        core::mem::size_of::<Sample>() + copies * array_bytes_per_sample(closed_loop, adaptive);
    let bytes = samples as f64 * runs as f64 * per as f64;
    if bytes <= budget as f64 {
        return Ok(());
    }
    let fits = record_period * bytes / budget as f64;
    Err(value_error(format!(
        "the record would hold {samples} samples{}, {:.3} GB, beyond the memory budget of \
         {:.3} GB: use record_period >= {fits:.3e} s, stream the record to a file \
         (stream_to=PATH), or raise memory_budget (or CILIA_MEMORY_BUDGET, bytes)",
        if runs > 1 {
            format!(" x {runs} runs")
        } else {
            String::new()
        },
        bytes / 1e9,
        budget as f64 / 1e9
    )))
}

/// The observer of a run driven from Python: checks for signals (Ctrl-C, SIGTERM) at every
/// call, i.e. at least every `OBSERVE_EVERY` steps, and reports progress every 1%.
fn python_observer<'a>(
    progress: &'a Option<Py<PyAny>>,
    interrupt: &'a mut Option<PyErr>,
) -> impl FnMut(f64) -> bool + 'a {
    let mut reported = -1.0;
    move |fraction| {
        Python::attach(|py| {
            if let Some(cb) = progress {
                if fraction - reported >= 0.01 || fraction >= 1.0 {
                    reported = fraction;
                    if let Err(e) = cb.call1(py, (fraction,)) {
                        *interrupt = Some(e);
                        return false;
                    }
                }
            }
            match py.check_signals() {
                Ok(()) => true,
                Err(e) => {
                    *interrupt = Some(e);
                    false
                }
            }
        })
    }
}

/// A recorder that hands the samples to a Python callable in chunks of dicts of arrays (for a
/// record streamed to disk: constant memory whatever the run's length).
struct Chunks<'a> {
    buffer: Vec<Sample>,
    size: usize,
    sink: &'a Py<PyAny>,
    closed_loop: bool,
    error: Option<PyErr>,
}

impl Chunks<'_> {
    fn flush(&mut self) -> bool {
        if self.buffer.is_empty() || self.error.is_some() {
            return self.error.is_none();
        }
        let done = Python::attach(|py| {
            let d = record_to_dict(py, &self.buffer, self.closed_loop)?;
            self.sink.call1(py, (d,)).map(|_| ())
        });
        self.buffer.clear();
        match done {
            Ok(()) => true,
            Err(e) => {
                self.error = Some(e);
                false
            }
        }
    }
}

impl Recorder for Chunks<'_> {
    fn record(&mut self, sample: Sample) -> bool {
        self.buffer.push(sample);
        self.buffer.len() < self.size || self.flush()
    }
}

#[allow(clippy::too_many_arguments)]
fn source_from_args(
    controller: Option<PyRef<'_, PyController>>,
    trapezoid: Option<&Bound<'_, PyDict>>,
    schedule: Option<(f64, f64, PyReadonlyArray2<'_, f64>, String)>,
) -> PyResult<Source> {
    match (controller, trapezoid, schedule) {
        (Some(c), None, None) => Ok(Source::Tracking(c.inner)),
        (None, Some(w), None) => Ok(Source::Wave(wave_from_dict(w)?)),
        (None, None, Some((start, step, values, interp))) => Ok(Source::Schedule(
            schedule_from_parts(start, step, &values, &interp)?,
        )),
        (None, None, None) => Err(value_error(
            "give one pressure source: controller, trapezoid or schedule",
        )),
        _ => Err(value_error(
            "give only one pressure source: controller, trapezoid or schedule",
        )),
    }
}

/// Runs the built-in plant with one pressure source; returns a dict of arrays plus `metrics`.
/// With `chunk = (size, sink)` the record goes to `sink(dict)` every `size` samples instead
/// (the returned dict then has only `period`).
#[pyfunction]
#[pyo3(signature = (plant, duration, dt, *, controller = None, trapezoid = None, schedule = None, timing = "sampled",
                    control_every = 1, record_every = 1, valve_time_constant = 0.0, x0 = None, period = None, progress = None,
                    memory_budget = DEFAULT_BUDGET, chunk = None, max_saturation = MAX_SATURATION, integrator = "rk4"))]
#[allow(clippy::too_many_arguments)]
pub fn simulate<'py>(
    py: Python<'py>,
    plant: &Bound<'py, PyDict>,
    duration: f64,
    dt: f64,
    controller: Option<PyRef<'py, PyController>>,
    trapezoid: Option<&Bound<'py, PyDict>>,
    schedule: Option<(f64, f64, PyReadonlyArray2<'py, f64>, String)>,
    timing: &str,
    control_every: usize,
    record_every: usize,
    valve_time_constant: f64,
    x0: Option<&Bound<'py, PyAny>>,
    period: Option<f64>,
    progress: Option<Py<PyAny>>,
    memory_budget: usize,
    chunk: Option<(usize, Py<PyAny>)>,
    max_saturation: f64,
    integrator: &str,
) -> PyResult<Bound<'py, PyDict>> {
    let plant = params_from_dict(plant)?;
    let source = source_from_args(controller, trapezoid, schedule)?;
    let mut cfg = config(
        duration,
        dt,
        timing,
        control_every,
        record_every,
        valve_time_constant,
        integrator,
    )?;
    cfg.max_saturation = saturation_limit(max_saturation)?;
    check_period(period)?;
    check_control_period(&source, &cfg)?;
    let x0 = initial_state(x0)?;
    let closed = matches!(source, Source::Tracking(_));
    let mut interrupt: Option<PyErr> = None;
    if let Some((size, sink)) = chunk {
        if size == 0 {
            return Err(value_error("chunk size must be >= 1 samples"));
        }
        let mut chunks = Chunks {
            buffer: Vec::with_capacity(size.min(1 << 20)),
            size,
            sink: &sink,
            closed_loop: closed,
            error: None,
        };
        let outcome = py.detach(|| {
            let observer = python_observer(&progress, &mut interrupt);
            simulate_into(&plant, &source, x0, &cfg, &mut chunks, observer)
        });
        // Whatever happened, what was recorded reaches the sink.
        chunks.flush();
        let interrupt = interrupt.or(chunks.error.take());
        return match outcome {
            Ok(()) => {
                let d = PyDict::new(py);
                d.set_item("period", period.or(source.cycle().0).unwrap_or(duration))?;
                set_method(&d, &cfg)?;
                Ok(d)
            }
            Err(e) => Err(simulation_error(py, &e, &source, interrupt)),
        };
    }
    check_memory(
        cfg.recorded_samples(),
        1,
        1,
        closed,
        source.adaptive(),
        memory_budget,
        dt * record_every as f64,
    )?;
    let outcome = py.detach(|| {
        let observer = python_observer(&progress, &mut interrupt);
        simulate_observed(&plant, &source, x0, &cfg, observer)
    });
    match outcome {
        Ok(tr) => result_dict(py, &tr, &source, period, &cfg),
        Err(e) => Err(simulation_error(py, &e, &source, interrupt)),
    }
}

/// The default memory budget (bytes) of the Python entry points.
const DEFAULT_BUDGET: usize = crate::simulate::DEFAULT_MEMORY_BUDGET;

fn check_period(period: Option<f64>) -> PyResult<()> {
    match period {
        Some(p) if !(p.is_finite() && p > 0.0) => Err(value_error(format!(
            "period must be finite and > 0 (s), got {p}"
        ))),
        _ => Ok(()),
    }
}

/// A sampled tracking controller must update within the interval its reference integrates.
fn check_control_period(source: &Source, cfg: &SimulationConfig) -> PyResult<()> {
    if let (Source::Tracking(c), ControlTiming::Sampled(every)) = (source, cfg.control) {
        let period = every as f64 * cfg.dt;
        let limit = c.clik.max_interval();
        if period > limit {
            return Err(value_error(format!(
                "control_period must be <= {limit} s (the reference integrates at most that \
                 between two updates), got {period} s"
            )));
        }
    }
    Ok(())
}

/// Runs many plants in parallel (rayon, GIL released). Each entry of the returned list is a
/// result dict, or `{"error": message, "kind": ..., "partial": record}` for a failed run.
#[pyfunction]
#[pyo3(signature = (plants, duration, dt, *, controllers = None, trapezoid = None, timing = "sampled", control_every = 1,
                    record_every = 1, valve_time_constant = 0.0, x0 = None, period = None, memory_budget = DEFAULT_BUDGET,
                    max_saturation = MAX_SATURATION, integrator = "rk4", records = true))]
#[allow(clippy::too_many_arguments)]
pub fn simulate_batch<'py>(
    py: Python<'py>,
    plants: Vec<Bound<'py, PyDict>>,
    duration: f64,
    dt: f64,
    controllers: Option<Vec<PyRef<'py, PyController>>>,
    trapezoid: Option<&Bound<'py, PyDict>>,
    timing: &str,
    control_every: usize,
    record_every: usize,
    valve_time_constant: f64,
    x0: Option<&Bound<'py, PyAny>>,
    period: Option<f64>,
    memory_budget: usize,
    max_saturation: f64,
    integrator: &str,
    records: bool,
) -> PyResult<Bound<'py, PyList>> {
    let plants: Vec<CiliumParams> = plants
        .iter()
        .enumerate()
        .map(|(i, d)| params_from_dict(d).map_err(|e| value_error(format!("plants[{i}]: {e}"))))
        .collect::<PyResult<_>>()?;
    let sources: Vec<Source> = match (controllers, trapezoid) {
        (Some(cs), None) => {
            if cs.len() != plants.len() {
                return Err(value_error(format!(
                    "controllers must be one per plant: {} controllers for {} plants",
                    cs.len(),
                    plants.len()
                )));
            }
            cs.iter().map(|c| Source::Tracking(c.inner)).collect()
        }
        (None, Some(w)) => vec![Source::Wave(wave_from_dict(w)?); plants.len()],
        _ => {
            return Err(value_error(
                "give exactly one of controllers (a list) or trapezoid",
            ))
        }
    };
    let mut cfg = config(
        duration,
        dt,
        timing,
        control_every,
        record_every,
        valve_time_constant,
        integrator,
    )?;
    cfg.max_saturation = saturation_limit(max_saturation)?;
    check_period(period)?;
    for source in &sources {
        check_control_period(source, &cfg)?;
    }
    let closed = matches!(sources.first(), Some(Source::Tracking(_)));
    if records {
        // Each record is held in Rust, converted, and stacked by the Python wrapper.
        check_memory(
            cfg.recorded_samples(),
            plants.len(),
            2,
            closed,
            sources.iter().any(Source::adaptive),
            memory_budget,
            dt * record_every as f64,
        )?;
    } else {
        // Metrics only: one record per thread at a time, none converted.
        let threads = batch_threads().min(plants.len());
        let bytes = cfg.record_bytes() * threads as f64;
        if bytes > memory_budget as f64 {
            return Err(value_error(format!(
                "one record per thread ({threads} threads) would take {:.3} GB, beyond the \
                 memory budget of {:.3} GB: use a longer record_period",
                bytes / 1e9,
                memory_budget as f64 / 1e9
            )));
        }
    }
    let x0 = initial_state(x0)?;
    let jobs: Vec<(CiliumParams, Source, State)> = plants
        .into_iter()
        .zip(sources)
        .map(|(p, s)| (p, s, x0))
        .collect();
    // The batch runs on its own thread (and rayon's) while this one, holding the GIL only
    // briefly, polls for Ctrl-C/SIGTERM every 10 ms and cancels every run when one arrives.
    let cancel = AtomicBool::new(false);
    if !records {
        return measured_batch(py, &jobs, &cfg, period);
    }
    let results = run_interruptible(py, &cancel, || {
        simulate_batch_cancellable(&jobs, &cfg, &cancel)
    })?;
    let out = PyList::empty(py);
    for ((_, source, _), r) in jobs.iter().zip(results) {
        match r {
            Ok(tr) => out.append(result_dict(py, &tr, source, period, &cfg)?)?,
            Err(e) => {
                let d = PyDict::new(py);
                let err = simulation_error(py, &e, source, None);
                d.set_item("error", e.to_string())?;
                d.set_item("kind", err.value(py).getattr("kind")?)?;
                d.set_item(
                    "partial",
                    record_to_dict(
                        py,
                        &e.partial.samples,
                        matches!(source, Source::Tracking(_)),
                    )?,
                )?;
                out.append(d)?;
            }
        }
    }
    Ok(out)
}

/// Threads a batch runs on (rayon's pool with the `parallel` feature).
fn batch_threads() -> usize {
    #[cfg(feature = "parallel")]
    {
        rayon::current_num_threads()
    }
    #[cfg(not(feature = "parallel"))]
    {
        1
    }
}

/// Polls for Ctrl-C/SIGTERM every 10 ms while `work` runs on its own thread (and rayon's),
/// setting `cancel` when one arrives; returns the work's result or the interrupt.
fn run_interruptible<T: Send>(
    py: Python<'_>,
    cancel: &AtomicBool,
    work: impl FnOnce() -> T + Send,
) -> PyResult<T> {
    let mut interrupt: Option<PyErr> = None;
    let joined = std::thread::scope(|scope| {
        let worker = scope.spawn(work);
        while !worker.is_finished() {
            py.detach(|| std::thread::sleep(std::time::Duration::from_millis(10)));
            if interrupt.is_none() {
                if let Err(e) = py.check_signals() {
                    interrupt = Some(e);
                    cancel.store(true, Ordering::Relaxed);
                }
            }
        }
        worker.join()
    });
    if let Some(e) = interrupt {
        return Err(e);
    }
    let out = joined.map_err(|_| {
        pyo3::exceptions::PyRuntimeError::new_err("a batch simulation thread panicked")
    })?;
    py.check_signals()?;
    Ok(out)
}

/// A batch that keeps each run's metrics only (`records=False`): `{"metrics", "period",
/// "integrator", "dt"}` per run, or `{"error", "kind"}`.
fn measured_batch<'py>(
    py: Python<'py>,
    jobs: &[(CiliumParams, Source, State)],
    cfg: &SimulationConfig,
    period: Option<f64>,
) -> PyResult<Bound<'py, PyList>> {
    let cancel = AtomicBool::new(false);
    let measure = |source: &Source, tr: &Trajectory| run_metrics(tr, source, period);
    let results = run_interruptible(py, &cancel, || {
        simulate_batch_measured(jobs, cfg, &cancel, measure)
    })?;
    let out = PyList::empty(py);
    for ((_, source, _), r) in jobs.iter().zip(results) {
        let d = PyDict::new(py);
        match r {
            Ok((period, m)) => {
                d.set_item("metrics", metrics_to_dict(py, &m)?)?;
                d.set_item("period", period)?;
                set_method(&d, cfg)?;
            }
            Err(e) => {
                let err = simulation_error(py, &e, source, None);
                d.set_item("error", e.to_string())?;
                d.set_item("kind", err.value(py).getattr("kind")?)?;
            }
        }
        out.append(d)?;
    }
    Ok(out)
}

/// Metrics of recorded arrays (`time (T,)`, `tip (T, 2)`, `pressure (T, 2)`, `saturated (T, 2)`,
/// optional `tip_ref (T, 2)`), over the last `period`.
#[pyfunction]
#[pyo3(signature = (time, tip, pressure, saturated, period, *, tip_ref = None, desired_area = None, tolerance = None))]
#[allow(clippy::too_many_arguments)]
pub fn metrics<'py>(
    py: Python<'py>,
    time: PyReadonlyArray1<'py, f64>,
    tip: PyReadonlyArray2<'py, f64>,
    pressure: PyReadonlyArray2<'py, f64>,
    saturated: PyReadonlyArray2<'py, bool>,
    period: f64,
    tip_ref: Option<PyReadonlyArray2<'py, f64>>,
    desired_area: Option<f64>,
    tolerance: Option<f64>,
) -> PyResult<Bound<'py, PyDict>> {
    let t: Vec<f64> = time.as_array().to_vec();
    if t.windows(2).any(|w| w[1].is_nan() || w[1] <= w[0]) || t.iter().any(|v| !v.is_finite()) {
        return Err(value_error("time must be finite and strictly increasing"));
    }
    if !(period.is_finite() && period > 0.0) {
        return Err(value_error("period must be finite and > 0 (s)"));
    }
    let n = t.len();
    if n < 2 {
        return Err(value_error(format!(
            "metrics need a record of at least 2 samples, got {n}"
        )));
    }
    let tips = super::convert::rows_like(&tip, "tip", n, "time")?;
    let pr = super::convert::rows_like(&pressure, "pressure", n, "time")?;
    let sat = saturated.as_array();
    if sat.shape() != [n, 2] {
        return Err(value_error(format!("saturated must have shape ({n}, 2)")));
    }
    let refs = tip_ref
        .map(|r| super::convert::rows_like(&r, "tip_ref", n, "time"))
        .transpose()?;
    let samples = (0..n)
        .map(|i| {
            let command = ControlOutput {
                saturated: [sat[[i, 0]], sat[[i, 1]]],
                ..ControlOutput::open_loop(pr[i])
            };
            Sample {
                t: t[i],
                state: State::default(),
                pressure: pr[i],
                command,
                tip: tips[i],
                tip_desired: refs.as_ref().map(|r| r[i]),
            }
        })
        .collect();
    let tr = Trajectory { samples };
    let tol = tolerance.unwrap_or_else(|| self::tolerance(desired_area));
    metrics_to_dict(py, &tr.metrics(period, desired_area, tol))
}

/// The trapezoid's pressures at times `t`, `(T, 2)` (Pa).
#[pyfunction]
pub fn trapezoid_sample<'py>(
    py: Python<'py>,
    trapezoid: &Bound<'py, PyDict>,
    t: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
    let w = wave_from_dict(trapezoid)?;
    let t = super::convert::finite_vector(&t, "t")?;
    Ok(Array2::from_shape_fn((t.len(), 2), |(i, j)| w.sample(t[i])[j]).into_pyarray(py))
}

/// The trapezoid's normalized wave in `[0, 1]` at times `t` (`TrapezoidWave::level`), `(T,)`.
#[pyfunction]
pub fn trapezoid_level<'py>(
    py: Python<'py>,
    trapezoid: &Bound<'py, PyDict>,
    t: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, numpy::PyArray1<f64>>> {
    let w = wave_from_dict(trapezoid)?;
    let t = super::convert::finite_vector(&t, "t")?;
    Ok(t.iter()
        .map(|&t| w.level(t))
        .collect::<Array1<f64>>()
        .into_pyarray(py))
}

/// The trapezoid's phase in `[0, 1)` at times `t`, 0 at a rise start, `(T,)`.
#[pyfunction]
pub fn trapezoid_phase<'py>(
    py: Python<'py>,
    trapezoid: &Bound<'py, PyDict>,
    t: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, numpy::PyArray1<f64>>> {
    let w = wave_from_dict(trapezoid)?;
    let t = super::convert::finite_vector(&t, "t")?;
    Ok(t.iter()
        .map(|&t| w.phase(t))
        .collect::<Array1<f64>>()
        .into_pyarray(py))
}

/// The four switch offsets within a period (s): start of rise, hold, fall and rest.
#[pyfunction]
pub fn trapezoid_switch_offsets(trapezoid: &Bound<'_, PyDict>) -> PyResult<[f64; 4]> {
    Ok(wave_from_dict(trapezoid)?.switch_offsets())
}

/// All valve switching times in `[start, stop)` (s), strictly increasing.
#[pyfunction]
pub fn trapezoid_switch_times<'py>(
    py: Python<'py>,
    trapezoid: &Bound<'py, PyDict>,
    start: f64,
    stop: f64,
) -> PyResult<Bound<'py, numpy::PyArray1<f64>>> {
    let w = wave_from_dict(trapezoid)?;
    if !(start.is_finite() && stop.is_finite() && start <= stop) {
        return Err(value_error(format!(
            "need finite start <= stop, got start={start}, stop={stop}"
        )));
    }
    Ok(w.switch_times(start, stop)
        .collect::<Array1<f64>>()
        .into_pyarray(py))
}
