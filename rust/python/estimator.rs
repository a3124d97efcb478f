//! `cilia._cilia.Estimator`: the model-based state estimator with its memory, for loops driven
//! from Python (external plants, real rigs).

use super::controller::pair_arg;
use super::convert::{params_from_dict, value_error};
use crate::estimator::{Estimate, Estimator, EstimatorState, HISTORY};
use nalgebra::Vector2;
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn gain_pair(obj: &Bound<'_, PyAny>, name: &str) -> PyResult<[f64; 2]> {
    if let Ok(x) = obj.extract::<f64>() {
        return Ok([x, x]);
    }
    obj.extract::<[f64; 2]>().map_err(|_| {
        value_error(format!(
            "{name} must be a number or two numbers (one per segment)"
        ))
    })
}

/// The estimator of `q` and `q̇` from delayed, camera-rate measurements (see the core's
/// `estimator` module).
#[pyclass(module = "cilia._cilia", name = "Estimator")]
pub struct PyEstimator {
    inner: Estimator,
    state: Option<EstimatorState>,
    last: Option<Estimate>,
}

impl PyEstimator {
    fn state(&mut self) -> PyResult<&mut EstimatorState> {
        self.state
            .as_mut()
            .ok_or_else(|| value_error("call start(t, q) before update()"))
    }
}

#[pymethods]
impl PyEstimator {
    #[new]
    #[pyo3(signature = (model, *, position_gain = None, bias_gain = None, max_step = 1e-3, valve_time_constant = 0.0))]
    fn new(
        model: &Bound<'_, PyDict>,
        position_gain: Option<&Bound<'_, PyAny>>,
        bias_gain: Option<&Bound<'_, PyAny>>,
        max_step: f64,
        valve_time_constant: f64,
    ) -> PyResult<Self> {
        let mut inner = Estimator::new(params_from_dict(model)?);
        if let Some(g) = position_gain {
            inner.position_gain = gain_pair(g, "position_gain")?;
        }
        if let Some(g) = bias_gain {
            inner.bias_gain = gain_pair(g, "bias_gain")?;
        }
        inner.max_step = max_step;
        inner.valve_time_constant = valve_time_constant;
        inner.validate().map_err(|e| value_error(e.to_string()))?;
        Ok(Self {
            inner,
            state: None,
            last: None,
        })
    }

    /// Starts the estimate at the measured `q` at time `t`, with the valves at `pressure`
    /// (default zero).
    #[pyo3(signature = (t, q, pressure = None))]
    fn start(
        &mut self,
        t: f64,
        q: &Bound<'_, PyAny>,
        pressure: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let q = pair_arg(q, "q")?;
        let p = pressure
            .map(|p| pair_arg(p, "pressure"))
            .transpose()?
            .unwrap_or_else(Vector2::zeros);
        self.state = Some(
            self.inner
                .start(t, &q, &p)
                .map_err(|e| value_error(e.to_string()))?,
        );
        self.last = None;
        Ok(())
    }

    /// Advances to time `t` and fuses a measurement `q` taken at `measured_at` (both or
    /// neither). Returns `(q1, q2, qd1, qd2)` of the estimate.
    #[pyo3(signature = (t, measured_at = None, q = None))]
    fn update(
        &mut self,
        t: f64,
        measured_at: Option<f64>,
        q: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<(f64, f64, f64, f64)> {
        let measurement = match (measured_at, q) {
            (Some(tm), Some(q)) => Some((tm, pair_arg(q, "q")?)),
            (None, None) => None,
            _ => return Err(value_error("give both measured_at and q, or neither")),
        };
        let inner = self.inner;
        let state = self.state()?;
        let e = inner
            .update(state, t, measurement)
            .map_err(|e| value_error(format!("estimator update at t = {t}: {e}")))?;
        self.last = Some(e);
        Ok((e.q[0], e.q[1], e.qd[0], e.qd[1]))
    }

    /// Records the pressure commanded from now on (Pa).
    fn command(&mut self, pressure: &Bound<'_, PyAny>) -> PyResult<()> {
        let p = pair_arg(pressure, "pressure")?;
        let inner = self.inner;
        inner.command(self.state()?, &p);
        Ok(())
    }

    /// [`command`] with two scalars.
    fn command_values(&mut self, p1: f64, p2: f64) -> PyResult<()> {
        if !(p1.is_finite() && p2.is_finite()) {
            return Err(value_error("p1, p2 must be finite (Pa)"));
        }
        let inner = self.inner;
        inner.command(self.state()?, &Vector2::new(p1, p2));
        Ok(())
    }

    /// The last update's details (`q`, `qd`, `bias`, `pressure`, `innovation`), or `None`.
    #[getter]
    fn last<'py>(&self, py: Python<'py>) -> PyResult<Option<Bound<'py, PyDict>>> {
        let Some(e) = self.last else { return Ok(None) };
        let d = PyDict::new(py);
        d.set_item("q", [e.q[0], e.q[1]])?;
        d.set_item("qd", [e.qd[0], e.qd[1]])?;
        d.set_item("bias", [e.bias[0], e.bias[1]])?;
        d.set_item("pressure", [e.pressure[0], e.pressure[1]])?;
        d.set_item("innovation", e.innovation.map(|v| [v[0], v[1]]))?;
        Ok(Some(d))
    }

    /// The settings as a dict.
    #[getter]
    fn settings<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("position_gain", self.inner.position_gain)?;
        d.set_item("bias_gain", self.inner.bias_gain)?;
        d.set_item("max_step", self.inner.max_step)?;
        d.set_item("valve_time_constant", self.inner.valve_time_constant)?;
        d.set_item("history", HISTORY)?;
        Ok(d)
    }

    fn __repr__(&self) -> String {
        format!(
            "Estimator(position_gain={:?}, bias_gain={:?}, valve_time_constant={})",
            self.inner.position_gain, self.inner.bias_gain, self.inner.valve_time_constant
        )
    }
}
