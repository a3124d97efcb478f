//! A pressure schedule sampled on a uniform time grid (`std`): how an arbitrary open-loop input
//! (a Python function, a recorded valve log) enters the simulator.

use crate::control::{ControlError, ControlOutput, Controller};
use nalgebra::Vector2;

/// How a [`PressureSchedule`] is read between its samples.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Interpolation {
    /// Each sample holds until the next (what a valve driven at the sample rate does).
    Hold,
    /// Linear between samples.
    Linear,
}

/// Pressures `values[k]` at times `start + k·step`; before the first sample the first value
/// applies, after the last the last one.
#[derive(Clone, Debug, PartialEq)]
pub struct PressureSchedule {
    start: f64,
    step: f64,
    values: Vec<Vector2<f64>>,
    interpolation: Interpolation,
}

/// An invalid schedule: names the argument.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ScheduleError {
    /// The argument.
    pub field: &'static str,
    /// Its allowed range.
    pub requirement: &'static str,
}

impl core::fmt::Display for ScheduleError {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(
            f,
            "pressure schedule {} must be {}",
            self.field, self.requirement
        )
    }
}

impl std::error::Error for ScheduleError {}

impl PressureSchedule {
    /// A schedule; the values must be finite and there must be at least one.
    pub fn new(
        start: f64,
        step: f64,
        values: Vec<Vector2<f64>>,
        interpolation: Interpolation,
    ) -> Result<Self, ScheduleError> {
        if !start.is_finite() {
            return Err(ScheduleError {
                field: "start",
                requirement: "finite (s)",
            });
        }
        if !(step.is_finite() && step > 0.0) {
            return Err(ScheduleError {
                field: "step",
                requirement: "finite and > 0 (s)",
            });
        }
        if values.is_empty() {
            return Err(ScheduleError {
                field: "values",
                requirement: "at least one sample",
            });
        }
        if !values.iter().all(|v| v[0].is_finite() && v[1].is_finite()) {
            return Err(ScheduleError {
                field: "values",
                requirement: "finite (Pa)",
            });
        }
        Ok(Self {
            start,
            step,
            values,
            interpolation,
        })
    }

    /// The pressure at time `t`.
    ///
    /// # Example
    /// ```
    /// use cilia::schedule::{Interpolation, PressureSchedule};
    /// use nalgebra::Vector2;
    /// let v = vec![Vector2::new(0.0, 0.0), Vector2::new(10.0, 20.0)];
    /// let s = PressureSchedule::new(0.0, 1.0, v, Interpolation::Linear).unwrap();
    /// assert_eq!(s.sample(0.25), Vector2::new(2.5, 5.0));
    /// assert_eq!(s.sample(7.0), Vector2::new(10.0, 20.0));
    /// ```
    pub fn sample(&self, t: f64) -> Vector2<f64> {
        let x = (t - self.start) / self.step;
        let last = self.values.len() - 1;
        if x.is_nan() || x <= 0.0 {
            return self.values[0];
        }
        if x >= last as f64 {
            return self.values[last];
        }
        // Tolerate rounding in `t` so that sample times land on their own sample.
        let k = (x + 1e-9).floor() as usize;
        match self.interpolation {
            Interpolation::Hold => self.values[k.min(last)],
            Interpolation::Linear => {
                let k = x.floor() as usize;
                let w = x - k as f64;
                self.values[k] * (1.0 - w) + self.values[(k + 1).min(last)] * w
            }
        }
    }
}

impl Controller for PressureSchedule {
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
