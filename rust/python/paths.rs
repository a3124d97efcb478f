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

/// A closed desired tip loop traversed at a fixed frequency.
///
/// The desired tip position is ``x̄(t) = c(φ)`` at the phase ``φ = 2π f t + φ0``, where ``c`` is
/// a smooth periodic curve given in one of two ways: in curvature space and mapped to the tip by
/// the kinematics ``h`` (:meth:`~cilia.TipLoop.design`, :meth:`~cilia.TipLoop.curvature`; every
/// point is then the tip of some configuration), or as a truncated Fourier series of tip
/// positions (:meth:`~cilia.TipLoop.cartesian`). Position, velocity and acceleration are
/// analytic: what the CLIK reference of eq. (4) needs. A loop can be scaled about its area
/// centroid to a requested area ratio (the paper's "approximately 10% larger" loop,
/// :meth:`~cilia.TipLoop.with_area_ratio`).
///
/// A loop may carry its curvature branch ``q_b(φ)``: the curvatures that trace it on the
/// reachable side of the singular line, which a curvature-space reference follows so that it
/// cannot settle on the branch that needs ``q < 0`` (negative pressure). A loop drawn in
/// curvature space is its own branch; a Cartesian loop gets one from
/// :meth:`~cilia.TipLoop.with_branch`.
///
/// Loops are immutable: the ``with_*`` methods return a new loop. There is no constructor:
/// build a loop with :meth:`~cilia.TipLoop.design`, :meth:`~cilia.TipLoop.curvature` or
/// :meth:`~cilia.TipLoop.cartesian`. Invalid arguments raise ``ValueError`` naming the argument.
///
/// Notes
/// -----
/// The default design loop is an assumption (DESIGN.md §9: the paper does not give the loop
/// "originally considered in the design of the cilia"); the curvature branch is DESIGN.md §10,
/// "Inverse-kinematics branch".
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
    /// The default design loop, fitted to a cilium or for two segment lengths.
    ///
    /// A smooth loop in bending-angle space (``θ_i = q_i L_i``) that mimics a biological beat: for
    /// ``φ`` in ``(0, π)`` the base segment unbends with the tip segment nearly straight (effective
    /// stroke), for ``φ`` in ``(π, 2π)`` it bends back with the tip segment curled (recovery
    /// stroke). The loop starts at phase 0 and carries its curvature branch.
    ///
    /// For a cilium (a :class:`cilia.CiliumParams`, or anything whose ``to_dict()`` gives its
    /// parameter dict), the shape is fitted inside that cilium's reach: an ellipse
    /// ``θ1 = c1 + r1 cos φ``, ``θ2 = c2 − r2 sin φ`` centred in each segment's quasi-static range
    /// ``[a_i P_min,i, a_i P_max,i] L_i / k_i`` shrunk by ``margin`` on both sides, with its radii
    /// reduced by bisection until the inverse dynamics at ``frequency`` needs pressures within the
    /// valve limits shrunk by ``margin``. The loop is then reachable at ``frequency`` and,
    /// since the damping pressure only grows with the frequency, at every slower one. It
    /// remembers the cilium: :meth:`~cilia.TipLoop.with_area_ratio` and
    /// :meth:`~cilia.TipLoop.with_frequency` check their results against its reach.
    ///
    /// For two segment lengths ``(L1, L2)`` the shape is fixed,
    /// ``θ1 = 0.8 + 0.55 cos φ``, ``θ2 = 0.8 − 0.55 sin φ`` (rad), ``q_i = θ_i / L_i``: both angles
    /// stay in ``[0.25, 1.35]`` rad, bent one way (``q > 0``) and clear of the straight pose, and
    /// within the ~110° that the valves' full pressure reaches on the default cilium. ``margin``
    /// is not used.
    ///
    /// Parameters
    /// ----------
    /// cilium : CiliumParams or sequence of float [m]
    ///     The cilium to fit the loop to, or its segment lengths ``(L1, L2)`` (finite, > 0).
    /// frequency : float [Hz]
    ///     Cycles per second (finite, > 0).
    /// margin : float, optional [-]
    ///     Fraction of each segment's range (curvature and valve pressure) kept free on both sides,
    ///     in ``[0, 0.45)``; used only with a cilium. Default 0.1.
    ///
    /// Returns
    /// -------
    /// TipLoop
    ///     The design loop.
    ///
    /// Raises
    /// ------
    /// ValueError
    ///     If an argument is out of range, the parameters are invalid, or ``frequency`` is so high
    ///     that the damping pressure leaves no loop of useful size within the valves' range.
    ///
    /// Notes
    /// -----
    /// DESIGN.md §9 (the default loop is an assumption) and §10 ("Reach").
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

    /// A loop drawn in curvature space, mapped to the tip.
    ///
    /// The curvatures ``q(φ) = mean + Σ_k cos[k] cos((k+1)φ) + sin[k] sin((k+1)φ)`` are mapped to
    /// the tip of a cilium with segment lengths ``length`` by the kinematics ``h``, so every point
    /// of the loop is reachable by some configuration (not necessarily within the valves' range).
    /// The curvature curve is the loop's branch.
    ///
    /// Parameters
    /// ----------
    /// mean : sequence of float, shape (2,) [1/m]
    ///     Mean curvatures ``(q1, q2)``.
    /// cos : sequence of float, shape (K, 2) [1/m]
    ///     Cosine coefficients ``[q1, q2]`` of harmonics 1 to ``K``, ``K`` from 1 to 8.
    /// sin : sequence of float, shape (K, 2) [1/m]
    ///     Sine coefficients, as many as ``cos``.
    /// length : sequence of float, shape (2,) [m]
    ///     Segment lengths ``(L1, L2)`` (finite, > 0).
    /// frequency : float [Hz]
    ///     Cycles per second (finite, > 0).
    /// phase : float, optional [rad]
    ///     Phase ``φ0`` at ``t = 0``. Default 0.
    ///
    /// Returns
    /// -------
    /// TipLoop
    ///     The loop, with its curvature branch for ``length``.
    ///
    /// Raises
    /// ------
    /// ValueError
    ///     If an argument is out of range or not finite, or the loop encloses no area.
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

    /// A loop of tip positions given as a truncated Fourier series.
    ///
    /// ``x(φ) = mean + Σ_k cos[k] cos((k+1)φ) + sin[k] sin((k+1)φ)``. The loop has no curvature
    /// branch: :meth:`~cilia.TipLoop.with_branch` solves one (:class:`cilia.Controller` does so
    /// itself for its model's segment lengths).
    ///
    /// Parameters
    /// ----------
    /// mean : sequence of float, shape (2,) [m]
    ///     Mean tip position ``(x, y)``.
    /// cos : sequence of float, shape (K, 2) [m]
    ///     Cosine coefficients ``[x, y]`` of harmonics 1 to ``K``, ``K`` from 1 to 8.
    /// sin : sequence of float, shape (K, 2) [m]
    ///     Sine coefficients, as many as ``cos``.
    /// frequency : float [Hz]
    ///     Cycles per second (finite, > 0).
    /// phase : float, optional [rad]
    ///     Phase ``φ0`` at ``t = 0``. Default 0.
    ///
    /// Returns
    /// -------
    /// TipLoop
    ///     The loop, without a curvature branch.
    ///
    /// Raises
    /// ------
    /// ValueError
    ///     If an argument is out of range or not finite, or the loop encloses no area.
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

    /// The loop scaled about its area centroid to a multiple of its unscaled area.
    ///
    /// The ratio is relative to the unscaled loop, not to this one: ``with_area_ratio(1.1)`` twice
    /// gives a ratio of 1.1. The paper's larger loop is ``ratio ≈ 1.1``. A loop with a curvature
    /// branch gets the scaled loop's branch, solved from the unscaled one. A loop designed for a
    /// cilium (:meth:`~cilia.TipLoop.design` with parameters) refuses a ratio beyond that cilium's
    /// reach at the loop's frequency (pressures outside the valve limits), naming the largest ratio
    /// that fits.
    ///
    /// Parameters
    /// ----------
    /// ratio : float [-]
    ///     Area of the new loop over that of the unscaled loop (finite, > 0). The linear
    ///     :attr:`~cilia.TipLoop.scale` becomes ``sqrt(ratio)``.
    ///
    /// Returns
    /// -------
    /// TipLoop
    ///     The scaled loop (same frequency, phase and cilium).
    ///
    /// Raises
    /// ------
    /// ValueError
    ///     If ``ratio`` is not finite and > 0, the scaled loop has no single curvature branch, or
    ///     the designed-for cilium cannot follow it.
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

    /// The same loop at another frequency.
    ///
    /// Shape, scale, phase and branch are kept. A loop designed for a cilium refuses a frequency at
    /// which that cilium's valves cannot drive it (the damping pressure grows with the frequency),
    /// naming the largest area ratio that would fit, as :meth:`~cilia.TipLoop.with_area_ratio`
    /// does.
    ///
    /// Parameters
    /// ----------
    /// frequency : float [Hz]
    ///     Cycles per second (finite, > 0).
    ///
    /// Returns
    /// -------
    /// TipLoop
    ///     The loop at ``frequency``.
    ///
    /// Raises
    /// ------
    /// ValueError
    ///     If ``frequency`` is not finite and > 0, or the designed-for cilium cannot follow the
    ///     loop at that frequency.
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

    /// The loop with its curvature branch solved for given segment lengths.
    ///
    /// The inverse kinematics is solved by Newton's method at 128 phases around the loop, by
    /// continuation from ``seed`` at phase 0 of the curve; the solutions must stay on one side of
    /// the singular line (``det J`` keeps its sign) and are fitted by a Fourier series of 8
    /// harmonics, whose tip error is checked against the loop's size. This is what a Cartesian
    /// loop needs for a curvature-space reference. The seed chooses the branch: near the
    /// straight pose two curvature solutions reach nearly the same tip, and one of them may need
    /// ``q < 0``. The branch replaces any the loop had.
    ///
    /// Parameters
    /// ----------
    /// length : sequence of float, shape (2,) [m]
    ///     Segment lengths ``(L1, L2)`` the branch is for.
    /// seed : sequence of float, shape (2,) [1/m]
    ///     Curvatures ``(q1, q2)`` on the wanted branch whose tip is near the loop's point at
    ///     phase 0.
    ///
    /// Returns
    /// -------
    /// TipLoop
    ///     The loop with the branch (same shape, scale, frequency and phase).
    ///
    /// Raises
    /// ------
    /// ValueError
    ///     If no curvatures reach the loop at some phase, the solutions cross the singular line, or
    ///     the branch needs more than 8 harmonics.
    ///
    /// Notes
    /// -----
    /// DESIGN.md §10, "Inverse-kinematics branch".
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

    /// The curvatures of the loop's branch and their rates at given times.
    ///
    /// Parameters
    /// ----------
    /// t : ndarray, shape (T,) [s]
    ///     Times, a one-dimensional float64 array of finite values.
    ///
    /// Returns
    /// -------
    /// q : ndarray, shape (T, 2) [1/m]
    ///     Branch curvatures ``q_b(t)``.
    /// qd : ndarray, shape (T, 2) [1/(m s)]
    ///     Their first time derivatives ``q_b'(t)``.
    /// qdd : ndarray, shape (T, 2) [1/(m s^2)]
    ///     Their second time derivatives ``q_b''(t)``.
    ///
    /// Raises
    /// ------
    /// ValueError
    ///     If ``t`` is not finite, or the loop has no curvature branch (a Cartesian loop before
    ///     :meth:`~cilia.TipLoop.with_branch`).
    /// TypeError
    ///     If ``t`` is not a float64 ndarray.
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

    /// The curvatures where the loop starts.
    ///
    /// ``[q1, q2]``, a list of two floats [1/m]: the branch at ``t = 0``, so that a cilium at rest
    /// there starts on the loop. ``None`` when the loop has no curvature branch.
    #[getter]
    fn start_curvature(&self) -> Option<[f64; 2]> {
        self.inner.curvature(0.0).map(|b| [b.q[0], b.q[1]])
    }

    /// The segment lengths the loop's curvature branch is for.
    ///
    /// ``[L1, L2]``, a list of two floats [m], or ``None`` when the loop has no curvature branch.
    #[getter]
    fn branch_length(&self) -> Option<[f64; 2]> {
        self.inner.branch().map(|b| b.length)
    }

    /// The desired tip position, velocity and acceleration at given times.
    ///
    /// Parameters
    /// ----------
    /// t : ndarray, shape (T,) [s]
    ///     Times, a one-dimensional float64 array of finite values.
    ///
    /// Returns
    /// -------
    /// x : ndarray, shape (T, 2) [m]
    ///     Desired tip positions ``x̄(t)``.
    /// xd : ndarray, shape (T, 2) [m/s]
    ///     Their first time derivatives ``x̄'(t)``.
    /// xdd : ndarray, shape (T, 2) [m/s^2]
    ///     Their second time derivatives ``x̄''(t)``.
    ///
    /// Raises
    /// ------
    /// ValueError
    ///     If ``t`` is not finite.
    /// TypeError
    ///     If ``t`` is not a float64 ndarray.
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

    /// Points of the loop evenly spaced in phase over one cycle, for plots.
    ///
    /// The phases are ``φ = 2π k / n``, ``k = 0, ..., n − 1``, of the curve itself (the loop's
    /// start phase does not enter); the first point is not repeated at the end.
    ///
    /// Parameters
    /// ----------
    /// n : int
    ///     Number of points, 3 to 10 000 000.
    ///
    /// Returns
    /// -------
    /// ndarray, shape (n, 2) [m]
    ///     Tip positions ``(x, y)``.
    ///
    /// Raises
    /// ------
    /// ValueError
    ///     If ``n`` is out of range.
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

    /// The signed area the loop encloses.
    ///
    /// A float [m^2], positive when the loop runs counter-clockwise in the x-y plane; it includes
    /// the scaling of :meth:`~cilia.TipLoop.with_area_ratio`.
    #[getter]
    fn area(&self) -> f64 {
        self.inner.area()
    }

    /// The loop's area centroid.
    ///
    /// ``[x, y]``, a list of two floats [m]: the fixed point of the scaling in
    /// :meth:`~cilia.TipLoop.with_area_ratio`.
    #[getter]
    fn centroid(&self) -> [f64; 2] {
        let c = self.inner.centroid();
        [c.x, c.y]
    }

    /// The frequency at which the loop is traversed.
    ///
    /// A float [Hz] (cycles per second).
    #[getter]
    fn frequency(&self) -> f64 {
        self.inner.frequency()
    }

    /// The period of one cycle.
    ///
    /// A float [s], ``1 / frequency``.
    #[getter]
    fn period(&self) -> f64 {
        self.inner.period()
    }

    /// The linear scale factor about the centroid.
    ///
    /// A float [-], ``sqrt(ratio)`` for the area ratio of :meth:`~cilia.TipLoop.with_area_ratio`
    /// (1 for an unscaled loop).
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
