//! `cilia._cilia.Model`: the cilium's kinematics and dynamics over batches of configurations.

use super::convert::{
    finite_vector, params_from_dict, params_to_dict, rows, rows_like, value_error,
};
use super::fast_path::{evaluate, put_matrix, put_vector};
use crate::drag::unit_drag_matrix;
use crate::dynamics::{
    coriolis_from, damping_matrix, forward_dynamics, inverse_dynamics, kinetic_energy, mass_matrix,
    potential_energy,
};
use crate::integrate::{rk4_step, stable_step, State};
use crate::kinematics::{centers_of_mass, point, tip};
use crate::params::CiliumParams;
use nalgebra::{Matrix2, Vector2};
use numpy::ndarray::{Array1, Array2, Array3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArray3, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

fn vectors(py: Python<'_>, v: Vec<Vector2<f64>>) -> Bound<'_, PyArray2<f64>> {
    Array2::from_shape_fn((v.len(), 2), |(i, j)| v[i][j]).into_pyarray(py)
}

fn matrices(py: Python<'_>, m: Vec<Matrix2<f64>>) -> Bound<'_, PyArray3<f64>> {
    Array3::from_shape_fn((m.len(), 2, 2), |(i, r, c)| m[i][(r, c)]).into_pyarray(py)
}

fn scalars(py: Python<'_>, v: Vec<f64>) -> Bound<'_, PyArray1<f64>> {
    Array1::from_vec(v).into_pyarray(py)
}

/// The model of one cilium (immutable). Every method takes configurations as `(N, 2)` float64
/// arrays and returns arrays with a leading `N` axis; the Python class `cilia.Cilium` adds the
/// single-configuration `(2,)` form.
#[pyclass(frozen, module = "cilia._cilia")]
pub struct Model {
    params: CiliumParams,
}

impl Model {
    pub fn params(&self) -> &CiliumParams {
        &self.params
    }
}

#[pymethods]
impl Model {
    #[new]
    fn new(params: &Bound<'_, PyDict>) -> PyResult<Self> {
        Ok(Self {
            params: params_from_dict(params)?,
        })
    }

    /// The parameters as a dictionary.
    fn params_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        params_to_dict(py, &self.params)
    }

    /// Tip positions `h(q)`, `(N, 2)`.
    fn tip<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = rows(&q, "q")?;
        let l = self.params.length;
        Ok(vectors(
            py,
            py.detach(|| q.iter().map(|q| tip(&l, q).position).collect()),
        ))
    }

    /// Tip Jacobians `∂h/∂q`, `(N, 2, 2)`.
    fn jacobian<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let q = rows(&q, "q")?;
        let l = self.params.length;
        Ok(matrices(
            py,
            q.iter().map(|q| tip(&l, q).jacobian).collect(),
        ))
    }

    /// `J̇_tip = Σ_k ∂J/∂q_k q̇_k`, `(N, 2, 2)`.
    fn jacobian_derivative<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
        qd: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let q = rows(&q, "q")?;
        let qd = rows_like(&qd, "qd", q.len(), "q")?;
        let l = self.params.length;
        Ok(matrices(
            py,
            q.iter()
                .zip(&qd)
                .map(|(q, qd)| tip(&l, q).jacobian_derivative(qd))
                .collect(),
        ))
    }

    /// Tip angles `θ1 + θ2`, `(N,)`.
    fn tip_angle<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = rows(&q, "q")?;
        let l = self.params.length;
        Ok(scalars(
            py,
            q.iter()
                .map(|q| crate::kinematics::tip_angle(&l, q))
                .collect(),
        ))
    }

    /// Backbone points at arclengths `s` for each configuration, `(N, S, 2)`.
    fn point<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
        s: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let q = rows(&q, "q")?;
        let s = finite_vector(&s, "s")?;
        let total = self.params.total_length();
        if let Some(bad) = s.iter().find(|v| **v < 0.0 || **v > total * (1.0 + 1e-12)) {
            return Err(value_error(format!(
                "s must be in [0, L1 + L2] = [0, {total}] m, got {bad}"
            )));
        }
        let l = self.params.length;
        let out = Array3::from_shape_fn((q.len(), s.len(), 2), |(i, k, j)| {
            point(&l, &q[i], s[k]).position[j]
        });
        Ok(out.into_pyarray(py))
    }

    /// Jacobians `∂p(s)/∂q` of the backbone point at arclength `s`, `(N, 2, 2)`.
    fn point_jacobian<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
        s: f64,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let q = rows(&q, "q")?;
        let total = self.params.total_length();
        if !(s.is_finite() && (0.0..=total * (1.0 + 1e-12)).contains(&s)) {
            return Err(value_error(format!(
                "s must be in [0, L1 + L2] = [0, {total}] m, got {s}"
            )));
        }
        let l = self.params.length;
        Ok(matrices(
            py,
            q.iter().map(|q| point(&l, q, s).jacobian).collect(),
        ))
    }

    /// Centres of mass of the two arcs, `(N, 2, 2)` (configuration, segment, xy).
    fn centers_of_mass<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let q = rows(&q, "q")?;
        let l = self.params.length;
        let c: Vec<[Vector2<f64>; 2]> = q
            .iter()
            .map(|q| centers_of_mass(&l, q).map(|k| k.position))
            .collect();
        Ok(Array3::from_shape_fn((c.len(), 2, 2), |(i, s, j)| c[i][s][j]).into_pyarray(py))
    }

    /// Mass matrices `M(q)`, `(N, 2, 2)`.
    fn mass_matrix<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let q = rows(&q, "q")?;
        let p = &self.params;
        Ok(matrices(
            py,
            q.iter().map(|q| mass_matrix(p, q).m).collect(),
        ))
    }

    /// Coriolis/centrifugal matrices `C(q, q̇)`, `(N, 2, 2)`.
    fn coriolis<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
        qd: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let q = rows(&q, "q")?;
        let qd = rows_like(&qd, "qd", q.len(), "q")?;
        let p = &self.params;
        Ok(matrices(
            py,
            q.iter()
                .zip(&qd)
                .map(|(q, qd)| coriolis_from(&mass_matrix(p, q), qd))
                .collect(),
        ))
    }

    /// The damping matrices of the configured damping model, `(N, 2, 2)`.
    fn damping_matrix<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let q = rows(&q, "q")?;
        let p = &self.params;
        Ok(matrices(
            py,
            q.iter().map(|q| damping_matrix(p, q)).collect(),
        ))
    }

    /// The full drag matrices `d ∫ J_sᵀ J_s ds`, whatever the damping model, `(N, 2, 2)`.
    fn drag_matrix<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray3<f64>>> {
        let q = rows(&q, "q")?;
        let p = &self.params;
        Ok(matrices(
            py,
            q.iter()
                .map(|q| unit_drag_matrix(&p.length, q) * p.drag_coefficient)
                .collect(),
        ))
    }

    /// Generalized gravity forces `G(q)`, `(N, 2)` (zero unless gravity is set).
    fn gravity_force<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = rows(&q, "q")?;
        let p = &self.params;
        Ok(vectors(
            py,
            q.iter().map(|q| mass_matrix(p, q).gravity).collect(),
        ))
    }

    /// Accelerations `q̈` for states `(q, q̇)` and pressures `P` (Pa), `(N, 2)`.
    fn forward_dynamics<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
        qd: PyReadonlyArray2<'py, f64>,
        pressure: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = rows(&q, "q")?;
        let qd = rows_like(&qd, "qd", q.len(), "q")?;
        let pr = rows_like(&pressure, "pressure", q.len(), "q")?;
        let p = self.params;
        let out: Result<Vec<_>, _> = py.detach(|| {
            q.iter()
                .zip(&qd)
                .zip(&pr)
                .map(|((q, qd), pr)| forward_dynamics(&p, q, qd, pr))
                .collect()
        });
        Ok(vectors(
            py,
            out.map_err(|e| value_error(format!("forward dynamics: {e}")))?,
        ))
    }

    /// Generalized forces `A P = M q̈ + C q̇ + K q + D q̇ + G` (N·m²), `(N, 2)`.
    fn inverse_dynamics<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
        qd: PyReadonlyArray2<'py, f64>,
        qdd: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let q = rows(&q, "q")?;
        let qd = rows_like(&qd, "qd", q.len(), "q")?;
        let qdd = rows_like(&qdd, "qdd", q.len(), "q")?;
        let p = &self.params;
        Ok(vectors(
            py,
            q.iter()
                .zip(&qd)
                .zip(&qdd)
                .map(|((q, qd), qdd)| inverse_dynamics(p, q, qd, qdd))
                .collect(),
        ))
    }

    /// Kinetic energies (J), `(N,)`.
    fn kinetic_energy<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
        qd: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = rows(&q, "q")?;
        let qd = rows_like(&qd, "qd", q.len(), "q")?;
        let p = &self.params;
        Ok(scalars(
            py,
            q.iter()
                .zip(&qd)
                .map(|(q, qd)| kinetic_energy(p, q, qd))
                .collect(),
        ))
    }

    /// Potential energies, elastic plus buoyant gravity (J), `(N,)`.
    fn potential_energy<'py>(
        &self,
        py: Python<'py>,
        q: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let q = rows(&q, "q")?;
        let p = &self.params;
        Ok(scalars(
            py,
            q.iter().map(|q| potential_energy(p, q)).collect(),
        ))
    }

    /// RK4 stability estimate at one state with the pressure held: a dict with `boundary`,
    /// `recommended`, `fastest_rate` and `has_growing_mode`.
    fn stable_step<'py>(
        &self,
        py: Python<'py>,
        q: [f64; 2],
        qd: [f64; 2],
        pressure: [f64; 2],
    ) -> PyResult<Bound<'py, PyDict>> {
        let x = State {
            q: Vector2::from(q),
            qd: Vector2::from(qd),
        };
        let limit = stable_step(&self.params, &x, &Vector2::from(pressure))
            .map_err(|e| value_error(format!("stable_step: {e}")))?;
        let d = PyDict::new(py);
        d.set_item("boundary", limit.boundary)?;
        d.set_item("recommended", limit.recommended)?;
        d.set_item("fastest_rate", limit.fastest_rate)?;
        d.set_item("has_growing_mode", limit.has_growing_mode)?;
        Ok(d)
    }

    /// Integrates the model over `duration` seconds from `state = (q1, q2, qd1, qd2)` with the
    /// pressure held, in RK4 steps of at most `dt` (the last one shortened to land on
    /// `duration`); returns the final state. A non-finite or exploded state is an error naming
    /// the time, never a NaN result.
    fn advance(
        &self,
        py: Python<'_>,
        state: [f64; 4],
        pressure: [f64; 2],
        duration: f64,
        dt: f64,
    ) -> PyResult<(f64, f64, f64, f64)> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(value_error(format!(
                "dt must be finite and > 0 (s), got {dt}"
            )));
        }
        if !(duration.is_finite() && duration >= 0.0) {
            return Err(value_error(format!(
                "duration must be finite and >= 0 (s), got {duration}"
            )));
        }
        let steps_f = (duration / dt).ceil();
        if steps_f > 1e7 {
            return Err(value_error(format!(
                "duration / dt = {steps_f:.3e} steps: at most 1e7 per call"
            )));
        }
        if !state.iter().chain(pressure.iter()).all(|v| v.is_finite()) {
            return Err(value_error("state and pressure must be finite"));
        }
        let steps = steps_f as usize;
        let p = Vector2::from(pressure);
        let params = self.params;
        let out = py.detach(|| {
            let mut x = State {
                q: Vector2::new(state[0], state[1]),
                qd: Vector2::new(state[2], state[3]),
            };
            let h = if steps > 0 {
                duration / steps as f64
            } else {
                0.0
            };
            for k in 0..steps {
                match rk4_step(&params, &x, &p, h) {
                    Ok(next)
                        if next.is_finite()
                            && (0..2).all(|i| (next.q[i] * params.length[i]).abs() < 1e3) =>
                    {
                        x = next
                    }
                    _ => return Err(k as f64 * h),
                }
            }
            Ok(x)
        });
        match out {
            Ok(x) => Ok((x.q[0], x.q[1], x.qd[0], x.qd[1])),
            Err(t) => Err(super::SimulationError::new_err(format!(
                "the model diverged {t:.6} s into the interval with dt = {dt:.3e} s: \
                 use a smaller dt (Model.stable_step gives the limit)"
            ))),
        }
    }

    // The fast path of `cilia.Cilium` (`fast_path.rs`): each `try_` method takes one `(2,)` or
    // a batch `(N, 2)` of float64 configurations and returns the result in `cilia.Cilium`'s
    // shapes, or `None` where the general path must convert the input or raise its error.

    fn try_tip<'py>(&self, q: &Bound<'py, PyAny>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let l = self.params.length;
        evaluate(q.py(), [q], &[2], |[q], o| {
            put_vector(&tip(&l, q).position, o)
        })
    }

    fn try_jacobian<'py>(&self, q: &Bound<'py, PyAny>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let l = self.params.length;
        evaluate(q.py(), [q], &[2, 2], |[q], o| {
            put_matrix(&tip(&l, q).jacobian, o)
        })
    }

    fn try_tip_angle<'py>(&self, q: &Bound<'py, PyAny>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let l = self.params.length;
        evaluate(q.py(), [q], &[], |[q], o| {
            o[0] = crate::kinematics::tip_angle(&l, q);
            true
        })
    }

    fn try_mass_matrix<'py>(&self, q: &Bound<'py, PyAny>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let p = &self.params;
        evaluate(q.py(), [q], &[2, 2], |[q], o| {
            put_matrix(&mass_matrix(p, q).m, o)
        })
    }

    fn try_coriolis<'py>(
        &self,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        let p = &self.params;
        evaluate(q.py(), [q, qd], &[2, 2], |[q, qd], o| {
            put_matrix(&coriolis_from(&mass_matrix(p, q), qd), o)
        })
    }

    /// `M(q)` and `C(q, q̇)` from one evaluation of `M` and its gradient: `(2, 2, 2)` or
    /// `(N, 2, 2, 2)`, `M` first.
    fn try_mass_and_coriolis<'py>(
        &self,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        let p = &self.params;
        evaluate(q.py(), [q, qd], &[2, 2, 2], |[q, qd], o| {
            let mass = mass_matrix(p, q);
            let (m, c) = o.split_at_mut(4);
            put_matrix(&mass.m, m) && put_matrix(&coriolis_from(&mass, qd), c)
        })
    }

    fn try_damping_matrix<'py>(
        &self,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        let p = &self.params;
        evaluate(q.py(), [q], &[2, 2], |[q], o| {
            put_matrix(&damping_matrix(p, q), o)
        })
    }

    fn try_drag_matrix<'py>(&self, q: &Bound<'py, PyAny>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let p = &self.params;
        evaluate(q.py(), [q], &[2, 2], |[q], o| {
            put_matrix(&(unit_drag_matrix(&p.length, q) * p.drag_coefficient), o)
        })
    }

    fn try_gravity_force<'py>(&self, q: &Bound<'py, PyAny>) -> PyResult<Option<Bound<'py, PyAny>>> {
        let p = &self.params;
        evaluate(q.py(), [q], &[2], |[q], o| {
            put_vector(&mass_matrix(p, q).gravity, o)
        })
    }

    fn try_forward_dynamics<'py>(
        &self,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
        pressure: &Bound<'py, PyAny>,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        let p = &self.params;
        evaluate(q.py(), [q, qd, pressure], &[2], |[q, qd, pr], o| {
            forward_dynamics(p, q, qd, pr).is_ok_and(|a| put_vector(&a, o))
        })
    }

    fn try_inverse_dynamics<'py>(
        &self,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
        qdd: &Bound<'py, PyAny>,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        let p = &self.params;
        evaluate(q.py(), [q, qd, qdd], &[2], |[q, qd, qdd], o| {
            put_vector(&inverse_dynamics(p, q, qd, qdd), o)
        })
    }

    fn try_kinetic_energy<'py>(
        &self,
        q: &Bound<'py, PyAny>,
        qd: &Bound<'py, PyAny>,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        let p = &self.params;
        evaluate(q.py(), [q, qd], &[], |[q, qd], o| {
            o[0] = kinetic_energy(p, q, qd);
            true
        })
    }

    fn try_potential_energy<'py>(
        &self,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Option<Bound<'py, PyAny>>> {
        let p = &self.params;
        evaluate(q.py(), [q], &[], |[q], o| {
            o[0] = potential_energy(p, q);
            true
        })
    }
}
