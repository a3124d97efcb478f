//! The per-frame kernels of `cilia.vision` (`crate::vision_kernels`): float64 `(N, 2)` points,
//! C-contiguous, in; fresh arrays out. Called by `cilia.vision.segmentation`, `.centerline` and
//! `.fits`, which make their arguments contiguous; documented in `python/cilia/_cilia.pyi`.

use super::convert::value_error;
use crate::vision_kernels;
use numpy::ndarray::{Array1, Array2};
use numpy::{
    IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::prelude::*;

/// A C-contiguous array's data, or a `ValueError` naming it.
fn data<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    a: &'a numpy::PyReadonlyArray<'_, T, D>,
    name: &str,
) -> PyResult<&'a [T]> {
    a.as_slice()
        .map_err(|_| value_error(format!("{name} must be a C-contiguous array")))
}

/// `(N, 2)` points as a flat slice.
fn points<'a>(a: &'a PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<&'a [f64]> {
    if a.shape()[1] != 2 {
        return Err(value_error(format!(
            "{name} must have shape (N, 2), got {:?}",
            a.shape()
        )));
    }
    data(a, name)
}

fn pairs(py: Python<'_>, v: Vec<f64>) -> PyResult<Bound<'_, PyArray2<f64>>> {
    let n = v.len() / 2;
    Array2::from_shape_vec((n, 2), v)
        .map(|a| a.into_pyarray(py))
        .map_err(|e| value_error(e.to_string()))
}

fn odd_kernel(w: &[f64], name: &str) -> PyResult<()> {
    if w.len() % 2 == 1 {
        Ok(())
    } else {
        Err(value_error(format!("{name} must have an odd length")))
    }
}

type Normals<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f32>>,
    Bound<'py, PyArray2<f32>>,
);

/// The smoothed outline, its outward normals and the sampling maps of `refine_outline`.
///
/// See `vision_kernels::outline_normals` (`rust/vision_kernels.rs`).
///
/// Parameters
/// ----------
/// raw : ndarray, shape (N, 2) [px]
///     The pixel outline ``(u, v)``, closed, float64, C-contiguous.
/// smooth : ndarray, shape (2 r + 1,) or None [-]
///     The Gaussian kernel of the outline's smoothing (SciPy's weights, odd length), or
///     ``None`` for none.
/// tangent_weights : ndarray, shape (2 r + 1,) [-]
///     The kernel of the more strongly smoothed copy the tangents are taken from.
/// offsets : ndarray of float32, shape (K,) [px]
///     Offsets along the normal where the image is to be sampled.
///
/// Returns
/// -------
/// outline : ndarray, shape (N, 2) [px]
///     The smoothed outline.
/// normal : ndarray, shape (N, 2) [-]
///     Unit outward normals (out of the dark region).
/// map_u, map_v : ndarray of float32, shape (N, K) [px]
///     The sampling points' ``u`` and ``v``, as ``cv2.remap`` takes them.
///
/// Raises
/// ------
/// ValueError
///     If an array is not C-contiguous, ``raw`` not (N, 2) or a kernel of even length.
#[pyfunction]
#[pyo3(signature = (raw, smooth, tangent_weights, offsets))]
pub fn vision_outline_normals<'py>(
    py: Python<'py>,
    raw: PyReadonlyArray2<'py, f64>,
    smooth: Option<PyReadonlyArray1<'py, f64>>,
    tangent_weights: PyReadonlyArray1<'py, f64>,
    offsets: PyReadonlyArray1<'py, f32>,
) -> PyResult<Normals<'py>> {
    let raw_data = points(&raw, "raw")?;
    let smooth_data = smooth.as_ref().map(|w| data(w, "smooth")).transpose()?;
    if let Some(w) = smooth_data {
        odd_kernel(w, "smooth")?;
    }
    let tangent = data(&tangent_weights, "tangent_weights")?;
    odd_kernel(tangent, "tangent_weights")?;
    let offsets = data(&offsets, "offsets")?;
    let n = raw_data.len() / 2;
    let k = offsets.len();
    let mut outline = vec![0.0; 2 * n];
    let mut normal = vec![0.0; 2 * n];
    let mut map_u = vec![0.0f32; n * k];
    let mut map_v = vec![0.0f32; n * k];
    let mut scratch = vec![0.0; 2 * n];
    vision_kernels::outline_normals(
        raw_data,
        smooth_data,
        tangent,
        offsets,
        &mut outline,
        &mut normal,
        &mut map_u,
        &mut map_v,
        &mut scratch,
    );
    let maps = |v: Vec<f32>| {
        Array2::from_shape_vec((n, k), v)
            .map(|a| a.into_pyarray(py))
            .map_err(|e| value_error(e.to_string()))
    };
    Ok((
        pairs(py, outline)?,
        pairs(py, normal)?,
        maps(map_u)?,
        maps(map_v)?,
    ))
}

/// The outline moved along its normals to the edge crossings, and the edge contrast.
///
/// See `vision_kernels::edge_crossings` (`rust/vision_kernels.rs`).
///
/// Parameters
/// ----------
/// samples : ndarray of float32, shape (N, K) [grey level]
///     The grey levels sampled at ``offsets`` along each normal, dark inside first.
/// offsets : ndarray of float32, shape (K,) [px]
///     The offsets, evenly spaced, K >= 2.
/// outline : ndarray, shape (N, 2) [px]
///     The smoothed outline.
/// normal : ndarray, shape (N, 2) [-]
///     Its unit outward normals.
/// level : float [grey level]
///     The global threshold; the edge level is ``level + 0.5`` where no local level applies.
/// local_weights : ndarray, shape (2 r + 1,) or None [-]
///     The kernel that smooths the local half levels and contrasts along the outline, or
///     ``None`` for the global level everywhere.
/// min_contrast : float [grey level]
///     Below this smoothed local contrast a point keeps the global level.
///
/// Returns
/// -------
/// refined : ndarray, shape (N, 2) [px]
///     The outline at the crossings (a point without one stays).
/// contrast : float [grey level]
///     The upper quartile of the last sample minus the first.
///
/// Raises
/// ------
/// ValueError
///     On arrays of other shapes, not C-contiguous, or a kernel of even length.
#[pyfunction]
#[pyo3(signature = (samples, offsets, outline, normal, level, local_weights, min_contrast))]
#[allow(clippy::too_many_arguments)]
pub fn vision_edge_crossings<'py>(
    py: Python<'py>,
    samples: PyReadonlyArray2<'py, f32>,
    offsets: PyReadonlyArray1<'py, f32>,
    outline: PyReadonlyArray2<'py, f64>,
    normal: PyReadonlyArray2<'py, f64>,
    level: f64,
    local_weights: Option<PyReadonlyArray1<'py, f64>>,
    min_contrast: f64,
) -> PyResult<(Bound<'py, PyArray2<f64>>, f64)> {
    let offsets_data = data(&offsets, "offsets")?;
    let outline_data = points(&outline, "outline")?;
    let normal_data = points(&normal, "normal")?;
    let n = outline_data.len() / 2;
    let k = offsets_data.len();
    if n == 0 || k < 2 || samples.shape() != [n, k] || normal_data.len() != 2 * n {
        return Err(value_error(format!(
            "samples must have shape (N, K) = ({n}, {k}) with N >= 1 and K >= 2, and normal \
             shape (N, 2)"
        )));
    }
    let samples_data = data(&samples, "samples")?;
    let weights = local_weights
        .as_ref()
        .map(|w| data(w, "local_weights"))
        .transpose()?;
    if let Some(w) = weights {
        odd_kernel(w, "local_weights")?;
    }
    let local = weights.map(|weights| vision_kernels::LocalLevel {
        weights,
        min_contrast,
    });
    let mut refined = vec![0.0; 2 * n];
    let mut scratch = vec![0.0f32; 4 * n];
    let contrast = vision_kernels::edge_crossings(
        samples_data,
        offsets_data,
        outline_data,
        normal_data,
        level,
        local,
        &mut refined,
        &mut scratch,
    );
    Ok((pairs(py, refined)?, contrast))
}

type Paired<'py> = (
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
);

/// Pairs every point of ``edge`` with its nearest point on the polyline ``other``.
///
/// See `vision_kernels::pair_edges` (`rust/vision_kernels.rs`).
///
/// Parameters
/// ----------
/// edge : ndarray, shape (M, 2) [px]
///     Points of one edge, C-contiguous.
/// edge_length : ndarray, shape (M,) [px]
///     Their arclengths along their edge.
/// other : ndarray, shape (P, 2) [px]
///     The other edge's points, a polyline, P >= 1.
/// other_length : ndarray, shape (P,) [px]
///     Their arclengths.
///
/// Returns
/// -------
/// mid : ndarray, shape (M, 2) [px]
///     The pairs' midpoints.
/// s : ndarray, shape (M,) [px]
///     Centreline arclengths ``(s_edge + s_other) / 2``.
/// width : ndarray, shape (M,) [px]
///     The pairs' distances.
///
/// Raises
/// ------
/// ValueError
///     On arrays of other shapes or not C-contiguous, or an empty ``other``.
#[pyfunction]
pub fn vision_pair_edges<'py>(
    py: Python<'py>,
    edge: PyReadonlyArray2<'py, f64>,
    edge_length: PyReadonlyArray1<'py, f64>,
    other: PyReadonlyArray2<'py, f64>,
    other_length: PyReadonlyArray1<'py, f64>,
) -> PyResult<Paired<'py>> {
    let edge_data = points(&edge, "edge")?;
    let other_data = points(&other, "other")?;
    let edge_length = data(&edge_length, "edge_length")?;
    let other_length = data(&other_length, "other_length")?;
    let m = edge_length.len();
    let p = other_length.len();
    if edge_data.len() != 2 * m || other_data.len() != 2 * p || p == 0 {
        return Err(value_error(
            "edge and other must have one row per arclength, other at least one",
        ));
    }
    let mut order = vec![0usize; p];
    let mut mid = vec![0.0; 2 * m];
    let mut s = vec![0.0; m];
    let mut width = vec![0.0; m];
    vision_kernels::pair_edges(
        edge_data,
        edge_length,
        other_data,
        other_length,
        &mut order,
        &mut mid,
        &mut s,
        &mut width,
    );
    Ok((
        pairs(py, mid)?,
        Array1::from_vec(s).into_pyarray(py),
        Array1::from_vec(width).into_pyarray(py),
    ))
}

/// The two-arc pose fit of a centreline, optionally refined jointly.
///
/// See `vision_kernels::fit_two_arcs` (`rust/vision_kernels.rs`).
///
/// Parameters
/// ----------
/// first : ndarray, shape (N1, 2) [m]
///     Segment 1's centreline points, model frame (base at the origin, base tangent +y).
/// second : ndarray, shape (N2, 2) [m]
///     Segment 2's.
/// length1 : float [m]
///     Segment 1's length.
/// joint : bool
///     Refine both curvatures together after the sequential fit.
/// iterations : int, optional
///     Gauss-Newton steps of the joint refinement. Default 2.
///
/// Returns
/// -------
/// q : tuple of float [1/m]
///     ``(q1, q2)``; NaN where a fit is not defined.
/// rms : tuple of float [m]
///     The RMS residuals of both fits.
///
/// Raises
/// ------
/// ValueError
///     If an array is not (N, 2) float64 C-contiguous.
#[pyfunction]
#[pyo3(signature = (first, second, length1, joint, iterations = 2))]
pub fn vision_fit_two_arcs(
    first: PyReadonlyArray2<'_, f64>,
    second: PyReadonlyArray2<'_, f64>,
    length1: f64,
    joint: bool,
    iterations: usize,
) -> PyResult<([f64; 2], [f64; 2])> {
    let first = points(&first, "first")?;
    let second = points(&second, "second")?;
    Ok(vision_kernels::fit_two_arcs(
        first, second, length1, joint, iterations,
    ))
}

/// The joint Gauss-Newton refinement of two-arc curvatures.
///
/// See `vision_kernels::refine_two_arcs` (`rust/vision_kernels.rs`).
///
/// Parameters
/// ----------
/// first : ndarray, shape (N1, 2) [m]
///     Segment 1's centreline points, model frame.
/// second : ndarray, shape (N2, 2) [m]
///     Segment 2's.
/// q : tuple of float [1/m]
///     The starting curvatures ``(q1, q2)``.
/// length1 : float [m]
///     Segment 1's length.
/// iterations : int, optional
///     Gauss-Newton steps (a singular step ends them). Default 2.
///
/// Returns
/// -------
/// q : tuple of float [1/m]
///     The refined ``(q1, q2)``.
/// rms : tuple of float [m]
///     Both segments' RMS residuals at them.
///
/// Raises
/// ------
/// ValueError
///     If an array is not (N, 2) float64 C-contiguous.
#[pyfunction]
#[pyo3(signature = (first, second, q, length1, iterations = 2))]
pub fn vision_refine_two_arcs(
    first: PyReadonlyArray2<'_, f64>,
    second: PyReadonlyArray2<'_, f64>,
    q: [f64; 2],
    length1: f64,
    iterations: usize,
) -> PyResult<([f64; 2], [f64; 2])> {
    let first = points(&first, "first")?;
    let second = points(&second, "second")?;
    Ok(vision_kernels::refine_two_arcs(
        first, second, q, length1, iterations,
    ))
}

/// The two-class threshold of sparse grey levels (Otsu, then Ridler-Calvard steps).
///
/// See `vision_kernels::otsu_of_values` (`rust/vision_kernels.rs`).
///
/// Parameters
/// ----------
/// values : ndarray, shape (M,) [grey level]
///     The samples, finite, C-contiguous.
///
/// Returns
/// -------
/// float [grey level]
///     The threshold.
///
/// Raises
/// ------
/// ValueError
///     If ``values`` is not finite or not C-contiguous.
#[pyfunction]
pub fn vision_otsu_of_values(values: PyReadonlyArray1<'_, f64>) -> PyResult<f64> {
    let values = data(&values, "values")?;
    if !values.iter().all(|v| v.is_finite()) {
        return Err(value_error("values must be finite (no NaN or inf)"));
    }
    Ok(vision_kernels::otsu_of_values(values))
}

/// The quadratic backlight through the bright samples, refitted on those near the fit.
///
/// See `vision_kernels::fit_backlight` (`rust/vision_kernels.rs`).
///
/// Parameters
/// ----------
/// values : ndarray, shape (M,) [grey level]
///     The samples, C-contiguous.
/// design : ndarray, shape (M, 6) [-]
///     Their quadratic terms ``1, x, y, x^2, x y, y^2`` (coordinates scaled to [-1, 1]).
/// bright : ndarray of bool, shape (M,)
///     The samples of the first fit.
/// iterations : int
///     Fits in all (each later one on the samples within ``[0.8, upper]`` times the last).
/// upper : float [-]
///     The upper bound of a refit's samples over the fit (``inf`` for none).
///
/// Returns
/// -------
/// ndarray, shape (6,) or None [grey level]
///     The coefficients; ``None`` when fewer than 12 samples are bright or the first fit is
///     singular.
///
/// Raises
/// ------
/// ValueError
///     On arrays of other shapes or not C-contiguous.
#[pyfunction]
pub fn vision_fit_backlight<'py>(
    py: Python<'py>,
    values: PyReadonlyArray1<'py, f64>,
    design: PyReadonlyArray2<'py, f64>,
    bright: PyReadonlyArray1<'py, bool>,
    iterations: usize,
    upper: f64,
) -> PyResult<Option<Bound<'py, PyArray1<f64>>>> {
    let values = data(&values, "values")?;
    let design_data = backlight_design(&design, values.len())?;
    let mut mask = data(&bright, "bright")?.to_vec();
    if mask.len() != values.len() {
        return Err(value_error("bright must have one entry per value"));
    }
    let mut coefficients = [0.0; vision_kernels::BACKLIGHT_TERMS];
    let fitted = vision_kernels::fit_backlight(
        values,
        design_data,
        &mut mask,
        iterations,
        upper,
        &mut coefficients,
    );
    Ok(fitted.then(|| Array1::from_vec(coefficients.to_vec()).into_pyarray(py)))
}

fn backlight_design<'a>(design: &'a PyReadonlyArray2<'_, f64>, m: usize) -> PyResult<&'a [f64]> {
    if design.shape() != [m, vision_kernels::BACKLIGHT_TERMS] {
        return Err(value_error(format!(
            "design must have shape ({m}, 6), got {:?}",
            design.shape()
        )));
    }
    data(design, "design")
}

/// The backlight's coefficients and the dark-to-bright ratio of the threshold surface.
///
/// See `vision_kernels::backlight_threshold` (`rust/vision_kernels.rs`).
///
/// Parameters
/// ----------
/// values : ndarray, shape (M,) [grey level]
///     The backlight samples, finite, C-contiguous.
/// design : ndarray, shape (M, 6) [-]
///     Their quadratic terms.
///
/// Returns
/// -------
/// tuple of (ndarray, float) or None [grey level, -]
///     The surface's 6 coefficients and the ratio the threshold is of it; ``None`` when the fit
///     fails or the surface is not positive at every sample.
///
/// Raises
/// ------
/// ValueError
///     On arrays of other shapes, not C-contiguous, or values not finite.
#[pyfunction]
pub fn vision_backlight_threshold<'py>(
    py: Python<'py>,
    values: PyReadonlyArray1<'py, f64>,
    design: PyReadonlyArray2<'py, f64>,
) -> PyResult<Option<(Bound<'py, PyArray1<f64>>, f64)>> {
    let values = data(&values, "values")?;
    if !values.iter().all(|v| v.is_finite()) {
        return Err(value_error("values must be finite (no NaN or inf)"));
    }
    let design_data = backlight_design(&design, values.len())?;
    let mut bright = vec![false; values.len()];
    let mut ratio = vec![0.0; values.len()];
    let result = vision_kernels::backlight_threshold(values, design_data, &mut bright, &mut ratio);
    Ok(result.map(|(c, cut)| (Array1::from_vec(c.to_vec()).into_pyarray(py), cut)))
}

/// The dark run of each darkness section across a motion-blurred cilium.
///
/// See `vision_kernels::dark_run_centroid` (`rust/vision_kernels.rs`).
///
/// Parameters
/// ----------
/// rows : ndarray, shape (M, T) [-]
///     Darkness along M sections at ``t_j = t0 + j step``, C-contiguous (NaN off the image).
/// t0 : float [px]
///     The sections' first offset.
/// step : float [px]
///     Their sample spacing, > 0.
/// predicted : float [px]
///     Where each section's run is expected.
/// level : float [-]
///     Darkness above which a sample is in a run.
/// margin : int
///     Samples the run is widened by on each side.
///
/// Returns
/// -------
/// ndarray, shape (M, 3)
///     Per section: centroid [px], summed darkness [px] and half the run's extent [px]
///     (NaN where there is none; see the kernel).
///
/// Raises
/// ------
/// ValueError
///     If ``rows`` is not C-contiguous or ``step`` is not > 0.
#[pyfunction]
pub fn vision_dark_run_centroids<'py>(
    py: Python<'py>,
    rows: PyReadonlyArray2<'py, f64>,
    t0: f64,
    step: f64,
    predicted: f64,
    level: f64,
    margin: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    if !(step > 0.0 && step.is_finite()) {
        return Err(value_error(format!(
            "step must be finite and > 0 (px), got {step}"
        )));
    }
    let width = rows.shape()[1];
    let values = data(&rows, "rows")?;
    let count = rows.shape()[0];
    let mut out = Array2::<f64>::zeros((count, 3));
    if width > 0 {
        for (row, mut result) in values.chunks_exact(width).zip(out.rows_mut()) {
            let found = vision_kernels::dark_run_centroid(row, t0, step, predicted, level, margin);
            for (slot, value) in result.iter_mut().zip(found) {
                *slot = value;
            }
        }
    } else {
        out.fill(f64::NAN);
        out.column_mut(1).fill(0.0);
    }
    Ok(out.into_pyarray(py))
}
