//! Conversions between Python values and core types, with errors that name the argument.

use crate::drag;
use crate::params::{CiliumParams, DampingModel};
use nalgebra::Vector2;
use numpy::{PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

/// The fields of a parameter dictionary, in the order of [`CiliumParams`].
pub const PARAM_FIELDS: [&str; 15] = [
    "length",
    "mass",
    "added_mass",
    "inertia",
    "stiffness",
    "area",
    "damping",
    "damping_model",
    "drag_coefficient",
    "pressure_min",
    "pressure_max",
    "gravity",
    "body_density",
    "fluid_density",
    "name",
];

pub fn value_error(msg: impl Into<String>) -> PyErr {
    PyValueError::new_err(msg.into())
}

fn field<'py>(d: &Bound<'py, PyDict>, name: &str) -> PyResult<Bound<'py, PyAny>> {
    d.get_item(name)?
        .ok_or_else(|| value_error(format!("cilium parameter '{name}' is missing")))
}

fn pair(d: &Bound<'_, PyDict>, name: &str) -> PyResult<[f64; 2]> {
    field(d, name)?.extract::<[f64; 2]>().map_err(|_| {
        value_error(format!(
            "cilium parameter '{name}' must be two numbers (one per segment)"
        ))
    })
}

fn scalar(d: &Bound<'_, PyDict>, name: &str) -> PyResult<f64> {
    field(d, name)?
        .extract::<f64>()
        .map_err(|_| value_error(format!("cilium parameter '{name}' must be a number")))
}

/// A parameter dictionary (as written by `cilia.CiliumParams.to_dict()`) to validated core
/// parameters. Unknown keys are an error, so that a typo in a TOML file cannot pass silently.
pub fn params_from_dict(d: &Bound<'_, PyDict>) -> PyResult<CiliumParams> {
    for key in d.keys() {
        let k: String = key
            .extract()
            .map_err(|_| value_error("cilium parameter names must be strings"))?;
        if !PARAM_FIELDS.contains(&k.as_str()) {
            return Err(value_error(format!(
                "unknown cilium parameter '{k}' (known: {})",
                PARAM_FIELDS.join(", ")
            )));
        }
    }
    let damping: [[f64; 3]; 2] = field(d, "damping")?.extract().map_err(|_| {
        value_error("cilium parameter 'damping' must be two rows [d0, d2, d4] (one per segment)")
    })?;
    let model: String = field(d, "damping_model")?.extract().map_err(|_| {
        value_error("cilium parameter 'damping_model' must be 'diagonal' or 'full_drag'")
    })?;
    let damping_model = match model.as_str() {
        "diagonal" => DampingModel::Diagonal,
        "full_drag" => DampingModel::FullDrag,
        other => {
            return Err(value_error(format!(
                "cilium parameter 'damping_model' must be 'diagonal' or 'full_drag', not '{other}'"
            )))
        }
    };
    let p = CiliumParams {
        length: pair(d, "length")?,
        mass: pair(d, "mass")?,
        added_mass: pair(d, "added_mass")?,
        inertia: pair(d, "inertia")?,
        stiffness: pair(d, "stiffness")?,
        area: pair(d, "area")?,
        damping,
        damping_model,
        drag_coefficient: scalar(d, "drag_coefficient")?,
        pressure_min: pair(d, "pressure_min")?,
        pressure_max: pair(d, "pressure_max")?,
        gravity: pair(d, "gravity")?,
        body_density: scalar(d, "body_density")?,
        fluid_density: scalar(d, "fluid_density")?,
    };
    p.validate()
        .map_err(|e| value_error(format!("invalid cilium parameter {e}")))?;
    Ok(p)
}

pub fn params_to_dict<'py>(py: Python<'py>, p: &CiliumParams) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("length", p.length)?;
    d.set_item("mass", p.mass)?;
    d.set_item("added_mass", p.added_mass)?;
    d.set_item("inertia", p.inertia)?;
    d.set_item("stiffness", p.stiffness)?;
    d.set_item("area", p.area)?;
    d.set_item("damping", p.damping)?;
    d.set_item(
        "damping_model",
        match p.damping_model {
            DampingModel::Diagonal => "diagonal",
            DampingModel::FullDrag => "full_drag",
        },
    )?;
    d.set_item("drag_coefficient", p.drag_coefficient)?;
    d.set_item("pressure_min", p.pressure_min)?;
    d.set_item("pressure_max", p.pressure_max)?;
    d.set_item("gravity", p.gravity)?;
    d.set_item("body_density", p.body_density)?;
    d.set_item("fluid_density", p.fluid_density)?;
    Ok(d)
}

/// The core's nominal default cilium as a dictionary (the shipped TOML must equal it).
#[pyfunction]
pub fn nominal_params(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    params_to_dict(py, &CiliumParams::nominal())
}

/// Validates a parameter dictionary; raises `ValueError` naming the first bad field.
#[pyfunction]
pub fn validate_params(params: &Bound<'_, PyDict>) -> PyResult<()> {
    params_from_dict(params).map(|_| ())
}

/// The paper's diagonal damping polynomials fitted to the full drag matrix (DESIGN.md §5).
#[pyfunction]
pub fn fit_diagonal_damping(
    length: [f64; 2],
    drag_coefficient: f64,
    q_max: [f64; 2],
) -> PyResult<[[f64; 3]; 2]> {
    if !length.iter().all(|l| l.is_finite() && *l > 0.0) {
        return Err(value_error("length must be two finite numbers > 0 (m)"));
    }
    if !(drag_coefficient.is_finite() && drag_coefficient >= 0.0) {
        return Err(value_error(
            "drag_coefficient must be finite and >= 0 (N s/m^2)",
        ));
    }
    if !q_max.iter().all(|q| q.is_finite() && *q > 0.0) {
        return Err(value_error("q_max must be two finite numbers > 0 (1/m)"));
    }
    Ok(drag::fit_diagonal_damping(&length, drag_coefficient, q_max))
}

/// Slender-body drag coefficient per unit length (N·s/m²).
#[pyfunction]
pub fn slender_body_coefficient(viscosity: f64, length: f64, radius: f64) -> PyResult<f64> {
    if !(viscosity.is_finite() && viscosity > 0.0) {
        return Err(value_error("viscosity must be finite and > 0 (Pa s)"));
    }
    if !(radius.is_finite() && radius > 0.0 && length.is_finite() && length > radius) {
        return Err(value_error(
            "length and radius must be finite with length > radius > 0 (m)",
        ));
    }
    Ok(drag::slender_body_coefficient(viscosity, length, radius))
}

/// Rows of an `(N, 2)` float64 array as vectors; all entries must be finite.
pub fn rows(a: &PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<Vec<Vector2<f64>>> {
    let v = a.as_array();
    if v.ncols() != 2 {
        return Err(value_error(format!(
            "{name} must have shape (N, 2), got {:?}",
            v.shape()
        )));
    }
    let mut out = Vec::with_capacity(v.nrows());
    for r in v.rows() {
        if !(r[0].is_finite() && r[1].is_finite()) {
            return Err(value_error(format!(
                "{name} must be finite (no NaN or inf)"
            )));
        }
        out.push(Vector2::new(r[0], r[1]));
    }
    Ok(out)
}

/// Like [`rows`], requiring `n` rows to match another argument.
pub fn rows_like(
    a: &PyReadonlyArray2<'_, f64>,
    name: &str,
    n: usize,
    other: &str,
) -> PyResult<Vec<Vector2<f64>>> {
    let r = rows(a, name)?;
    if r.len() != n {
        return Err(value_error(format!(
            "{name} must have as many rows as {other} ({n}), got {}",
            r.len()
        )));
    }
    Ok(r)
}

/// A finite float64 vector.
pub fn finite_vector(a: &PyReadonlyArray1<'_, f64>, name: &str) -> PyResult<Vec<f64>> {
    let v: Vec<f64> = a.as_array().iter().copied().collect();
    if !v.iter().all(|x| x.is_finite()) {
        return Err(value_error(format!(
            "{name} must be finite (no NaN or inf)"
        )));
    }
    Ok(v)
}
