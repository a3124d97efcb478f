//! The fast path of `cilia.Cilium`: one `(2,)` or a batch `(N, 2)` of float64 configurations
//! read where NumPy holds them, evaluated, and written into one fresh array in one pass.
//!
//! `cilia.Cilium`'s general path converts its arguments in Python (`as_configurations`: any
//! array-like, dtype and shape checks, finiteness, the single-configuration form) and then calls
//! the batch methods of `Model`, which collect rows and results into vectors before copying them
//! out: ~10 µs per single-configuration call for ~0.1 µs of model. Here the arguments are read
//! in place and the results written straight into the output array. Whatever this path does not
//! take — lists, other dtypes or shapes, non-contiguous or non-finite input, arguments of
//! different forms, a non-finite result or a model error — returns `None`, and the Python class
//! takes its general path, which converts or raises the error naming the argument. Both paths
//! therefore give the same results and the same errors.

use nalgebra::{Matrix2, Vector2};
use numpy::ndarray::IxDyn;
use numpy::{PyArrayDyn, PyArrayMethods, PyReadonlyArrayDyn, PyUntypedArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyFloat;

/// Batches at least this large are evaluated with the GIL released.
const DETACH_ROWS: usize = 256;

/// `obj` as a read-only float64 array of shape `(2,)` (`None` rows) or `(N, 2)`.
fn configurations<'py>(
    obj: &Bound<'py, PyAny>,
) -> Option<(PyReadonlyArrayDyn<'py, f64>, Option<usize>)> {
    let array = obj.cast::<PyArrayDyn<f64>>().ok()?;
    // Rows are read as consecutive pairs: C order only (a Fortran-ordered `(N, 2)` array is
    // contiguous too, column after column).
    if !array.is_c_contiguous() {
        return None;
    }
    let rows = match array.shape() {
        [2] => None,
        [n, 2] => Some(*n),
        _ => return None,
    };
    Some((array.try_readonly().ok()?, rows))
}

/// Evaluates `f` on each configuration of the `A` arguments (all `(2,)` or all `(N, 2)` with
/// the same `N`) into an array of shape `shape` (with a leading `N` axis for batches; a Python
/// float for a single scalar). `f` writes `shape.iter().product()` values and returns `false`
/// when the general path must take over (a model error). `None`: not taken (module notes).
pub(super) fn evaluate<'py, const A: usize, F>(
    py: Python<'py>,
    args: [&Bound<'py, PyAny>; A],
    shape: &[usize],
    f: F,
) -> PyResult<Option<Bound<'py, PyAny>>>
where
    F: Fn(&[Vector2<f64>; A], &mut [f64]) -> bool + Sync,
{
    let views = args.map(configurations);
    let mut rows: Option<Option<usize>> = None;
    let mut data: [&[f64]; A] = [&[]; A];
    for (slot, view) in data.iter_mut().zip(&views) {
        let Some((array, r)) = view else {
            return Ok(None);
        };
        if rows.is_some_and(|known| known != *r) {
            return Ok(None);
        }
        rows = Some(*r);
        let Ok(values) = array.as_slice() else {
            return Ok(None);
        };
        if !values.iter().all(|v| v.is_finite()) {
            return Ok(None);
        }
        *slot = values;
    }
    let batch = rows.flatten();
    let n = batch.unwrap_or(1);
    let width: usize = shape.iter().product();
    let run = |out: &mut [f64]| -> bool {
        for (i, chunk) in out.chunks_exact_mut(width).enumerate() {
            let x = data.map(|d| Vector2::new(d[2 * i], d[2 * i + 1]));
            if !f(&x, chunk) || !chunk.iter().all(|v| v.is_finite()) {
                return false;
            }
        }
        true
    };
    if batch.is_none() && shape.is_empty() {
        let mut value = [0.0];
        return Ok(run(&mut value).then(|| PyFloat::new(py, value[0]).into_any()));
    }
    let mut dims = [0usize; 4];
    let mut ndim = 0;
    if let Some(n) = batch {
        dims[0] = n;
        ndim = 1;
    }
    for &d in shape {
        dims[ndim] = d;
        ndim += 1;
    }
    let out = PyArrayDyn::<f64>::zeros(py, IxDyn(&dims[..ndim]), false);
    let done = {
        let Ok(mut writer) = out.try_readwrite() else {
            return Ok(None);
        };
        let Ok(values) = writer.as_slice_mut() else {
            return Ok(None);
        };
        if n >= DETACH_ROWS {
            py.detach(|| run(values))
        } else {
            run(values)
        }
    };
    Ok(done.then(|| out.into_any()))
}

/// A vector into two output values.
#[inline]
pub(super) fn put_vector(v: &Vector2<f64>, out: &mut [f64]) -> bool {
    out.copy_from_slice(v.as_slice());
    true
}

/// A matrix into four output values, row-major like the `(…, 2, 2)` arrays of `Model`.
#[inline]
pub(super) fn put_matrix(m: &Matrix2<f64>, out: &mut [f64]) -> bool {
    out.copy_from_slice(&[m[(0, 0)], m[(0, 1)], m[(1, 0)], m[(1, 1)]]);
    true
}
