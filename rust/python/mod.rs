//! Python bindings (`python` feature only): thin wrappers with one-line conversions over the
//! core, in the style of tokenizers' `PyTokenizer`. The core never mentions pyo3; everything
//! here converts, validates, releases the GIL and calls the core. Documented for Python users
//! in `python/cilia/_cilia.pyi`.

mod controller;
mod convert;
mod estimator;
mod fast_path;
mod model;
mod paths;
mod simulation;

use pyo3::prelude::*;

pyo3::create_exception!(
    _cilia,
    SimulationError,
    pyo3::exceptions::PyRuntimeError,
    "A simulation stopped early (divergence, step too large, controller failure); `.partial` holds the record up to then."
);

#[pymodule]
fn _cilia(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<model::Model>()?;
    m.add_class::<paths::PyTipLoop>()?;
    m.add_class::<controller::PyController>()?;
    m.add_class::<estimator::PyEstimator>()?;
    m.add_function(wrap_pyfunction!(convert::nominal_params, m)?)?;
    m.add_function(wrap_pyfunction!(convert::validate_params, m)?)?;
    m.add_function(wrap_pyfunction!(convert::fit_diagonal_damping, m)?)?;
    m.add_function(wrap_pyfunction!(convert::slender_body_coefficient, m)?)?;
    m.add_function(wrap_pyfunction!(simulation::simulate, m)?)?;
    m.add_function(wrap_pyfunction!(paths::loop_pressure_range, m)?)?;
    m.add_function(wrap_pyfunction!(paths::loop_largest_area_ratio, m)?)?;
    m.add_function(wrap_pyfunction!(simulation::simulate_batch, m)?)?;
    m.add_function(wrap_pyfunction!(simulation::metrics, m)?)?;
    m.add_function(wrap_pyfunction!(simulation::trapezoid_sample, m)?)?;
    m.add_function(wrap_pyfunction!(simulation::trapezoid_level, m)?)?;
    m.add_function(wrap_pyfunction!(simulation::trapezoid_phase, m)?)?;
    m.add_function(wrap_pyfunction!(simulation::trapezoid_switch_offsets, m)?)?;
    m.add_function(wrap_pyfunction!(simulation::trapezoid_switch_times, m)?)?;
    m.add("SimulationError", m.py().get_type::<SimulationError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // Load NumPy's C API now: loaded lazily, a Ctrl-C pending at the first array a call makes
    // (e.g. after the first batch) would fail the import and panic inside rust-numpy.
    let _ = numpy::PyArray1::<f64>::zeros(m.py(), 0, false);
    Ok(())
}
