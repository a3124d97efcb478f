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
mod vision;

use pyo3::prelude::*;

pyo3::create_exception!(
    cilia._cilia,
    SimulationError,
    pyo3::exceptions::PyRuntimeError,
    concat!(
        "A simulation stopped early.\n",
        "\n",
        "Raised by :func:`cilia.simulate` and :func:`cilia.simulate_external` when a run cannot\n",
        "go on (divergence, a step too large, a controller failure, ...), and by\n",
        "``cilia._cilia.Model.advance`` when the state diverges. A subclass of\n",
        "``RuntimeError``, built from a message like it. Bad arguments raise ``ValueError``\n",
        "instead.\n",
        "\n",
        "The two runners set the three attributes below; an error raised elsewhere (by\n",
        ":func:`cilia.simulate_batch` with ``on_error='raise'``, or by ``Model.advance``)\n",
        "carries only its message. When Ctrl-C or an exception in the ``progress`` callback\n",
        "stops :func:`cilia.simulate`, that original exception is raised instead, with the same\n",
        "attributes and ``kind`` ``'cancelled'``.\n",
        "\n",
        "Attributes\n",
        "----------\n",
        "partial : SimulationResult or dict\n",
        "    The record up to the failure: a :class:`cilia.SimulationResult` from\n",
        "    :func:`cilia.simulate` and :func:`cilia.simulate_external`, the raw record dict\n",
        "    from the extension's ``simulate``.\n",
        "kind : str\n",
        "    Why the run stopped: ``'step_too_large'`` (``dt`` beyond the integrator's\n",
        "    stability limit), ``'diverged'`` (the state became non-finite or left the\n",
        "    divergence thresholds), ``'unstable'`` (diverged where the linearized closed loop\n",
        "    has a growing mode: the system itself, not the step, is unstable),\n",
        "    ``'controller'`` (the controller failed), ``'saturated'`` (a valve stayed\n",
        "    saturated longer than ``max_saturation``), ``'model'`` (the dynamics could not be\n",
        "    evaluated) or ``'cancelled'``; :func:`cilia.simulate_external` also uses\n",
        "    ``'estimator'``, ``'plant'`` and ``'measurement'``.\n",
        "recommended_dt : float or None [s]\n",
        "    A stable step, 80% of the RK4 stability boundary at the failing state, where the\n",
        "    step was the cause (``'step_too_large'``) or could be estimated (``'diverged'``,\n",
        "    ``'unstable'``); ``None`` otherwise."
    )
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
    m.add_function(wrap_pyfunction!(vision::vision_outline_normals, m)?)?;
    m.add_function(wrap_pyfunction!(vision::vision_edge_crossings, m)?)?;
    m.add_function(wrap_pyfunction!(vision::vision_pair_edges, m)?)?;
    m.add_function(wrap_pyfunction!(vision::vision_fit_two_arcs, m)?)?;
    m.add_function(wrap_pyfunction!(vision::vision_refine_two_arcs, m)?)?;
    m.add_function(wrap_pyfunction!(vision::vision_otsu_of_values, m)?)?;
    m.add_function(wrap_pyfunction!(vision::vision_fit_backlight, m)?)?;
    m.add_function(wrap_pyfunction!(vision::vision_backlight_threshold, m)?)?;
    m.add_function(wrap_pyfunction!(vision::vision_dark_run_centroids, m)?)?;
    m.add("SimulationError", m.py().get_type::<SimulationError>())?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    // Load NumPy's C API now: loaded lazily, a Ctrl-C pending at the first array a call makes
    // (e.g. after the first batch) would fail the import and panic inside rust-numpy.
    let _ = numpy::PyArray1::<f64>::zeros(m.py(), 0, false);
    Ok(())
}
