//! `cilia._cilia.TipLoop`: desired closed tip loops.

use super::convert::{finite_vector, params_from_dict, value_error};
use crate::params::CiliumParams;
use crate::reach::{design_loop, largest_area_ratio, loop_pressure};
use crate::trajectory::{FourierCurve, LoopShape, TipLoop, TipPath, MAX_HARMONICS};
use nalgebra::Vector2;
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// A closed desired tip loop traversed at a frequency (immutable).
#[pyclass(frozen, name = "TipLoop", module = "cilia._cilia")]
#[derive(Clone, Copy)]
pub struct PyTipLoop {
    pub inner: TipLoop,
    /// The cilium a loop was designed for (`TipLoop.design` with parameters): scaling it or
    /// changing its frequency is checked against that cilium's reach.
    pub cilium: Option<CiliumParams>,
}

impl PyTipLoop {
    pub fn new(inner: TipLoop) -> Self {
        Self {
            inner,
            cilium: None,
        }
    }

    /// Refuses a loop the designed-for cilium cannot follow, naming the largest ratio that fits.
    fn checked(self, ratio: f64) -> PyResult<Self> {
        let Some(model) = self.cilium else {
            return Ok(self);
        };
        match loop_pressure(&model, &self.inner) {
            Some(lp) if lp.within(&model, 0.0) => Ok(self),
            Some(lp) => {
                let unscaled = self
                    .inner
                    .with_area_ratio(1.0)
                    .map_err(|e| value_error(e.to_string()))?;
                let best = largest_area_ratio(&model, &unscaled, 0.0, ratio.max(1.0));
                Err(value_error(format!(
                    "area ratio {ratio} at {} cycle/s needs {:.1}..{:.1} kPa (base) and \
                     {:.1}..{:.1} kPa (tip) where the valves give {:.0}..{:.0} and {:.0}..{:.0} kPa: \
                     the largest feasible area ratio is {best:.3}",
                    self.inner.frequency(),
                    lp.min[0] / 1e3,
                    lp.max[0] / 1e3,
                    lp.min[1] / 1e3,
                    lp.max[1] / 1e3,
                    model.pressure_min[0] / 1e3,
                    model.pressure_max[0] / 1e3,
                    model.pressure_min[1] / 1e3,
                    model.pressure_max[1] / 1e3,
                )))
            }
            None => Ok(self),
        }
    }
}

fn curve(mean: [f64; 2], cos: Vec<[f64; 2]>, sin: Vec<[f64; 2]>) -> PyResult<FourierCurve> {
    if cos.len() != sin.len() || cos.is_empty() || cos.len() > MAX_HARMONICS {
        return Err(value_error(format!(
            "cos and sin must both hold 1 to {MAX_HARMONICS} harmonic coefficients [x, y], got {} and {}",
            cos.len(),
            sin.len()
        )));
    }
    let mut c = FourierCurve::ellipse(mean, cos[0], sin[0]);
    c.order = cos.len();
    c.cos[..cos.len()].copy_from_slice(&cos);
    c.sin[..sin.len()].copy_from_slice(&sin);
    Ok(c)
}

type Columns<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
);

/// Three `(T, 2)` arrays (a value and its two derivatives) from `T` samples.
fn three_columns<'py, S>(
    py: Python<'py>,
    samples: &[S],
    parts: impl Fn(&S) -> (Vector2<f64>, Vector2<f64>, Vector2<f64>),
) -> Columns<'py> {
    let rows: Vec<_> = samples.iter().map(parts).collect();
    let n = rows.len();
    let a = Array2::from_shape_fn((n, 2), |(i, j)| rows[i].0[j]);
    let b = Array2::from_shape_fn((n, 2), |(i, j)| rows[i].1[j]);
    let c = Array2::from_shape_fn((n, 2), |(i, j)| rows[i].2[j]);
    (a.into_pyarray(py), b.into_pyarray(py), c.into_pyarray(py))
}

fn wrap(r: Result<TipLoop, crate::trajectory::LoopError>) -> PyResult<PyTipLoop> {
    r.map(PyTipLoop::new)
        .map_err(|e| value_error(e.to_string()))
}

#[pymethods]
impl PyTipLoop {
    /// The default design loop at `frequency` (cycles/s): for a cilium (`CiliumParams`), the
    /// beat shape fitted inside its reach with `margin` (`reach::design_loop`); for segment
    /// lengths `(L1, L2)` (m), the fixed shape of `TipLoop::design`.
    #[staticmethod]
    #[pyo3(signature = (cilium, frequency, margin = 0.1))]
    fn design(cilium: &Bound<'_, PyAny>, frequency: f64, margin: f64) -> PyResult<Self> {
        if cilium.hasattr("to_dict")? {
            let d = cilium.call_method0("to_dict")?;
            let model = params_from_dict(d.cast::<PyDict>()?)?;
            let inner =
                design_loop(&model, frequency, margin).map_err(|e| value_error(e.to_string()))?;
            return Ok(Self {
                inner,
                cilium: Some(model),
            });
        }
        let length: [f64; 2] = cilium.extract().map_err(|_| {
            value_error("design takes a cilia.CiliumParams or two segment lengths (m)")
        })?;
        if !length.iter().all(|l| l.is_finite() && *l > 0.0) {
            return Err(value_error("length must be two finite numbers > 0 (m)"));
        }
        wrap(TipLoop::design(length, frequency))
    }

    /// A loop of curvatures `q(φ) = mean + Σ cos[k] cos((k+1)φ) + sin[k] sin((k+1)φ)` (1/m) mapped
    /// to the tip of a cilium with segment lengths `length`.
    #[staticmethod]
    #[pyo3(signature = (mean, cos, sin, length, frequency, phase = 0.0))]
    fn curvature(
        mean: [f64; 2],
        cos: Vec<[f64; 2]>,
        sin: Vec<[f64; 2]>,
        length: [f64; 2],
        frequency: f64,
        phase: f64,
    ) -> PyResult<Self> {
        wrap(TipLoop::new(
            LoopShape::Curvature {
                curve: curve(mean, cos, sin)?,
                length,
            },
            frequency,
            phase,
        ))
    }

    /// A loop of tip positions `x(φ) = mean + Σ cos[k] cos((k+1)φ) + sin[k] sin((k+1)φ)` (m).
    #[staticmethod]
    #[pyo3(signature = (mean, cos, sin, frequency, phase = 0.0))]
    fn cartesian(
        mean: [f64; 2],
        cos: Vec<[f64; 2]>,
        sin: Vec<[f64; 2]>,
        frequency: f64,
        phase: f64,
    ) -> PyResult<Self> {
        wrap(TipLoop::new(
            LoopShape::Cartesian(curve(mean, cos, sin)?),
            frequency,
            phase,
        ))
    }

    /// The loop scaled about its area centroid to `ratio` times its area. A loop designed for
    /// a cilium refuses a ratio beyond that cilium's reach, naming the largest that fits.
    fn with_area_ratio(&self, ratio: f64) -> PyResult<Self> {
        let inner = match (self.inner.with_area_ratio(ratio), self.cilium) {
            (Ok(inner), _) => inner,
            (Err(_), Some(model)) if ratio.is_finite() && ratio > 0.0 => {
                // The scaled loop leaves the curvatures the cilium can take: say how far it
                // may go instead.
                let unscaled = self
                    .inner
                    .with_area_ratio(1.0)
                    .map_err(|e| value_error(e.to_string()))?;
                let best = largest_area_ratio(&model, &unscaled, 0.0, ratio.max(1.0));
                return Err(value_error(format!(
                    "area ratio {ratio} takes the loop beyond the curvatures the cilium can \
                     take on one branch: the largest feasible area ratio is {best:.3}"
                )));
            }
            (Err(e), None) => return Err(value_error(e.to_string())),
            (Err(e), Some(_)) => return Err(value_error(e.to_string())),
        };
        Self {
            inner,
            cilium: self.cilium,
        }
        .checked(ratio)
    }

    /// The loop at another frequency (cycles/s), checked like `with_area_ratio`.
    fn with_frequency(&self, frequency: f64) -> PyResult<Self> {
        let inner = self
            .inner
            .with_frequency(frequency)
            .map_err(|e| value_error(e.to_string()))?;
        let ratio = inner.scale() * inner.scale();
        Self {
            inner,
            cilium: self.cilium,
        }
        .checked(ratio)
    }

    /// The loop with its curvature branch solved for segment lengths `length` (m), by
    /// continuation from curvatures `seed` (1/m) near phase 0 on the wanted branch.
    fn with_branch(&self, length: [f64; 2], seed: [f64; 2]) -> PyResult<Self> {
        let inner = self
            .inner
            .with_branch(length, Vector2::from(seed))
            .map_err(|e| value_error(e.to_string()))?;
        Ok(Self {
            inner,
            cilium: self.cilium,
        })
    }

    /// Curvatures of the loop's branch `(q_b, q_b', q_b'')` at times `t`, each `(T, 2)`; raises
    /// when the loop has none (a Cartesian loop before `with_branch`).
    fn branch<'py>(
        &self,
        py: Python<'py>,
        t: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Columns<'py>> {
        let t = finite_vector(&t, "t")?;
        let s: Vec<_> = t
            .iter()
            .map(|&t| self.inner.curvature(t))
            .collect::<Option<_>>()
            .ok_or_else(|| value_error("the loop has no curvature branch: call with_branch"))?;
        Ok(three_columns(py, &s, |b| (b.q, b.qd, b.qdd)))
    }

    /// Curvatures `(q1, q2)` (1/m) where the loop starts (its branch at `t = 0`), or `None`
    /// without a branch: a rest state there is a start on the loop.
    #[getter]
    fn start_curvature(&self) -> Option<[f64; 2]> {
        self.inner.curvature(0.0).map(|b| [b.q[0], b.q[1]])
    }

    /// Segment lengths the loop's curvature branch is for (m), or `None`.
    #[getter]
    fn branch_length(&self) -> Option<[f64; 2]> {
        self.inner.branch().map(|b| b.length)
    }

    /// `(x̄, x̄', x̄'')` at times `t`, each `(T, 2)`.
    fn sample<'py>(
        &self,
        py: Python<'py>,
        t: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Columns<'py>> {
        let t = finite_vector(&t, "t")?;
        let s: Vec<_> = t.iter().map(|&t| self.inner.sample(t)).collect();
        Ok(three_columns(py, &s, |p| {
            (p.position, p.velocity, p.acceleration)
        }))
    }

    /// `n` points evenly spaced in phase over one cycle, `(n, 2)` (for plots).
    fn points<'py>(&self, py: Python<'py>, n: usize) -> PyResult<Bound<'py, PyArray2<f64>>> {
        if !(3..=10_000_000).contains(&n) {
            return Err(value_error("n must be between 3 and 1e7"));
        }
        let pts: Vec<_> = (0..n)
            .map(|k| {
                self.inner
                    .point_at_phase(2.0 * core::f64::consts::PI * k as f64 / n as f64)
            })
            .collect();
        Ok(Array2::from_shape_fn((n, 2), |(i, j)| pts[i][j]).into_pyarray(py))
    }

    /// Signed area (m²), positive counter-clockwise.
    #[getter]
    fn area(&self) -> f64 {
        self.inner.area()
    }

    /// Area centroid (m).
    #[getter]
    fn centroid(&self) -> [f64; 2] {
        let c = self.inner.centroid();
        [c.x, c.y]
    }

    /// Frequency (cycles/s).
    #[getter]
    fn frequency(&self) -> f64 {
        self.inner.frequency()
    }

    /// Period (s).
    #[getter]
    fn period(&self) -> f64 {
        self.inner.period()
    }

    /// Linear scale about the centroid.
    #[getter]
    fn scale(&self) -> f64 {
        self.inner.scale()
    }

    pub fn __repr__(&self) -> String {
        format!(
            "TipLoop(area={:.4e} m^2, frequency={} Hz, scale={:.4})",
            self.inner.area(),
            self.inner.frequency(),
            self.inner.scale()
        )
    }
}

/// The pressures `(min, max)` per segment (Pa) the model needs along the loop's branch over one
/// period, or `None` without a branch.
#[pyfunction]
pub fn loop_pressure_range(
    params: &Bound<'_, PyDict>,
    path: &PyTipLoop,
) -> PyResult<Option<([f64; 2], [f64; 2])>> {
    let model = params_from_dict(params)?;
    Ok(loop_pressure(&model, &path.inner).map(|lp| (lp.min, lp.max)))
}

/// The largest `ratio <= upper` for which `path.with_area_ratio(ratio)` stays within the
/// model's valve limits shrunk by `margin` (a fraction of each range).
#[pyfunction]
pub fn loop_largest_area_ratio(
    params: &Bound<'_, PyDict>,
    path: &PyTipLoop,
    margin: f64,
    upper: f64,
) -> PyResult<f64> {
    let model = params_from_dict(params)?;
    if !(margin.is_finite() && (0.0..0.5).contains(&margin)) {
        return Err(value_error(format!(
            "margin must be in [0, 0.5), got {margin}"
        )));
    }
    if !(upper.is_finite() && upper > 0.0) {
        return Err(value_error(format!(
            "upper must be finite and > 0, got {upper}"
        )));
    }
    let unscaled = path
        .inner
        .with_area_ratio(1.0)
        .map_err(|e| value_error(e.to_string()))?;
    Ok(largest_area_ratio(&model, &unscaled, margin, upper))
}
