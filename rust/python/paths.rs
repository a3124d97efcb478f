//! `cilia._cilia.TipLoop`: desired closed tip loops.

use super::convert::{finite_vector, value_error};
use crate::trajectory::{FourierCurve, LoopShape, TipLoop, TipPath, MAX_HARMONICS};
use numpy::ndarray::Array2;
use numpy::{IntoPyArray, PyArray2, PyReadonlyArray1};
use pyo3::prelude::*;

/// A closed desired tip loop traversed at a frequency (immutable).
#[pyclass(frozen, name = "TipLoop", module = "cilia._cilia")]
#[derive(Clone, Copy)]
pub struct PyTipLoop {
    pub inner: TipLoop,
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

fn wrap(r: Result<TipLoop, crate::trajectory::LoopError>) -> PyResult<PyTipLoop> {
    r.map(|inner| PyTipLoop { inner })
        .map_err(|e| value_error(e.to_string()))
}

#[pymethods]
impl PyTipLoop {
    /// The default design loop for segment lengths `length` (m) at `frequency` (cycles/s).
    #[staticmethod]
    fn design(length: [f64; 2], frequency: f64) -> PyResult<Self> {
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

    /// The loop scaled about its area centroid to `ratio` times its area.
    fn with_area_ratio(&self, ratio: f64) -> PyResult<Self> {
        wrap(self.inner.with_area_ratio(ratio))
    }

    /// The loop at another frequency (cycles/s).
    fn with_frequency(&self, frequency: f64) -> PyResult<Self> {
        wrap(self.inner.with_frequency(frequency))
    }

    /// `(x̄, x̄', x̄'')` at times `t`, each `(T, 2)`.
    #[allow(clippy::type_complexity)]
    fn sample<'py>(
        &self,
        py: Python<'py>,
        t: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray2<f64>>,
    )> {
        let t = finite_vector(&t, "t")?;
        let s: Vec<_> = t.iter().map(|&t| self.inner.sample(t)).collect();
        let n = s.len();
        let pos = Array2::from_shape_fn((n, 2), |(i, j)| s[i].position[j]);
        let vel = Array2::from_shape_fn((n, 2), |(i, j)| s[i].velocity[j]);
        let acc = Array2::from_shape_fn((n, 2), |(i, j)| s[i].acceleration[j]);
        Ok((
            pos.into_pyarray(py),
            vel.into_pyarray(py),
            acc.into_pyarray(py),
        ))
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
