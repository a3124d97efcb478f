//! Performance measures of a beat (allocation-free, on slices and iterators).
//!
//! The swept area of the tip over one cycle quantifies the beat's asymmetry, and net flow
//! grows linearly with it (Khaderi et al., cited in the paper's introduction).

use nalgebra::Vector2;

/// Signed shoelace area of the closed polygon through `points` (m²): positive when traversed
/// counter-clockwise in the x-y plane. The polygon is closed from the last point to the first.
///
/// # Example
/// ```
/// use nalgebra::Vector2;
/// let square = [Vector2::new(0.0, 0.0), Vector2::new(1.0, 0.0), Vector2::new(1.0, 1.0), Vector2::new(0.0, 1.0)];
/// assert_eq!(cilia::metrics::swept_area(square.iter().copied()), 1.0);
/// assert_eq!(cilia::metrics::swept_area(square.iter().rev().copied()), -1.0);
/// ```
pub fn swept_area<I: IntoIterator<Item = Vector2<f64>>>(points: I) -> f64 {
    let mut iter = points.into_iter();
    let Some(first) = iter.next() else { return 0.0 };
    let mut prev = first;
    let mut twice = 0.0;
    for p in iter {
        twice += prev.x * p.y - p.x * prev.y;
        prev = p;
    }
    twice += prev.x * first.y - first.x * prev.y;
    0.5 * twice
}

/// Index of the first sample of the last full period: the first `i` with
/// `time[i] ≥ time[last] − period` (allowing for rounding), or `None` when the record is shorter
/// than one period.
pub fn last_cycle_start(time: &[f64], period: f64) -> Option<usize> {
    let last = *time.last()?;
    if last - time[0] < period * (1.0 - 1e-9) {
        return None;
    }
    let start = last - period;
    let tol = 1e-9 * period;
    // Times are increasing: binary search for the first time ≥ start.
    let i = time.partition_point(|&t| t < start - tol);
    Some(i)
}

/// Root-mean-square and maximum of a sequence of non-negative errors.
#[derive(Clone, Copy, Debug, PartialEq, Default)]
pub struct ErrorStats {
    /// Root mean square.
    pub rms: f64,
    /// Maximum.
    pub max: f64,
}

/// [`ErrorStats`] of `errors` (0 for an empty sequence).
pub fn error_stats<I: IntoIterator<Item = f64>>(errors: I) -> ErrorStats {
    let (mut sum, mut max, mut n) = (0.0, 0.0f64, 0usize);
    for e in errors {
        sum += e * e;
        max = max.max(e);
        n += 1;
    }
    if n == 0 {
        return ErrorStats::default();
    }
    ErrorStats {
        rms: crate::math::sqrt(sum / n as f64),
        max,
    }
}

/// Time after which `error` stays at or below `tolerance` until the end of the record
/// (`None` if the last sample is above it).
pub fn convergence_time(time: &[f64], error: &[f64], tolerance: f64) -> Option<f64> {
    let n = time.len().min(error.len());
    if n == 0 || error[n - 1].is_nan() || error[n - 1] > tolerance {
        return None;
    }
    let mut i = n - 1;
    while i > 0 && error[i - 1] <= tolerance {
        i -= 1;
    }
    Some(time[i] - time[0])
}
