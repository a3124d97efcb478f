//! The curvature branch of a tip loop (DESIGN.md §10, "Inverse-kinematics branch").
//!
//! Near the straight pose two curvature solutions reach nearly the same tip (the singular line
//! of DESIGN.md §3); a tip-space CLIK reference (eq. 4) started or passing there can settle on
//! the branch that needs `q < 0` (negative pressure), and the tip then stands still with the
//! valves saturated. A loop whose curvatures are known as a smooth periodic curve `q_b(φ)` on
//! the reachable branch avoids that by construction: the reference can converge to `q_b(t)`
//! in curvature space ([`crate::reference::reference_advance`]), where there is no singularity.
//!
//! A loop defined in curvature space *is* its branch. For a loop scaled in tip space (the
//! paper's larger loop) or a Cartesian loop, [`fit_branch`] solves the inverse kinematics at
//! [`BRANCH_SAMPLES`] phases by Newton's method, each from a seed on the wanted branch, checks
//! that the solutions stay on one side of the singular line (`det J` keeps its sign), and fits
//! a Fourier series of [`MAX_HARMONICS`] harmonics to them; the fit's tip error is checked
//! against the loop's size. Design-time work, allocation-free (fixed arrays).

use crate::kinematics::tip;
use crate::math::{sin_cos, sqrt};
use crate::trajectory::{FourierCurve, MAX_HARMONICS};
use core::f64::consts::PI;
use core::fmt;
use nalgebra::{Matrix2, Vector2};

/// Phases at which the inverse kinematics is solved.
pub const BRANCH_SAMPLES: usize = 128;

/// Why a loop has no single reachable curvature branch.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BranchError {
    /// Newton's method did not reach the tip at a phase (the loop leaves the workspace).
    Unreachable {
        /// The phase (rad).
        phase: f64,
    },
    /// The solutions cross the singular line (`det J` changes sign) at a phase.
    CrossesSingularLine {
        /// The phase (rad).
        phase: f64,
    },
    /// The curvatures need more than [`MAX_HARMONICS`] harmonics to reproduce the loop.
    NotSmooth {
        /// Largest tip error of the fit relative to the loop's size.
        relative_error: f64,
    },
}

impl fmt::Display for BranchError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Unreachable { phase } => write!(
                f,
                "no curvatures reach the loop at phase {phase:.3} rad (outside the workspace)"
            ),
            Self::CrossesSingularLine { phase } => write!(
                f,
                "the loop's curvatures cross the singular line at phase {phase:.3} rad: no single \
                 curvature branch traces it"
            ),
            Self::NotSmooth { relative_error } => write!(
                f,
                "the loop's curvatures need more than {MAX_HARMONICS} harmonics (fit error \
                 {relative_error:.2e} of its size)"
            ),
        }
    }
}

#[cfg(feature = "std")]
impl std::error::Error for BranchError {}

/// Curvatures reaching `target` by damped Newton iterations from `seed`.
fn solve_ik(length: &[f64; 2], target: &Vector2<f64>, seed: &Vector2<f64>) -> Option<Vector2<f64>> {
    let size = length[0] + length[1];
    let tolerance = 1e-12 * size;
    // A tiny Levenberg damping keeps the step finite at a singular J; it does not change the
    // converged solution.
    let lambda2 = (1e-9 * size * size) * (1e-9 * size * size);
    let mut q = *seed;
    let mut err = target - tip(length, &q).position;
    for _ in 0..80 {
        if err.norm() < tolerance {
            return Some(q);
        }
        let j = tip(length, &q).jacobian;
        let g = j.transpose() * j + Matrix2::identity() * lambda2;
        let step = g.lu().solve(&(j.transpose() * err))?;
        // Backtracking: never accept a step that increases the tip error.
        let mut alpha = 1.0;
        let mut accepted = false;
        for _ in 0..30 {
            let trial = q + step * alpha;
            let e = target - tip(length, &trial).position;
            if e.norm() < err.norm() {
                q = trial;
                err = e;
                accepted = true;
                break;
            }
            alpha *= 0.5;
        }
        if !accepted {
            break;
        }
    }
    (err.norm() < 1e-9 * size).then_some(q)
}

/// Fits the curvature branch of a closed tip curve `x̄(φ)` (`target`), each phase solved from
/// `seed(φ)`; `size` is the loop's size (m) for the fit check.
pub fn fit_branch(
    length: &[f64; 2],
    target: impl Fn(f64) -> Vector2<f64>,
    seed: impl Fn(f64, Option<&Vector2<f64>>) -> Vector2<f64>,
    size: f64,
) -> Result<FourierCurve, BranchError> {
    let mut q = [Vector2::zeros(); BRANCH_SAMPLES];
    let dphi = 2.0 * PI / BRANCH_SAMPLES as f64;
    let mut side = 0.0;
    for k in 0..BRANCH_SAMPLES {
        let phase = k as f64 * dphi;
        let previous = if k > 0 { Some(&q[k - 1]) } else { None };
        let start = seed(phase, previous);
        let solution =
            solve_ik(length, &target(phase), &start).ok_or(BranchError::Unreachable { phase })?;
        let det = tip(length, &solution).jacobian.determinant();
        if k == 0 {
            side = det;
        } else if det * side <= 0.0 {
            return Err(BranchError::CrossesSingularLine { phase });
        }
        q[k] = solution;
    }
    let curve = fourier_fit(&q);
    let mut worst: f64 = 0.0;
    for (k, _) in q.iter().enumerate() {
        let phase = k as f64 * dphi;
        let e = (tip(length, &curve.eval(phase).value).position - target(phase)).norm();
        worst = worst.max(e);
    }
    let relative_error = worst / size;
    if relative_error.is_nan() || relative_error > 1e-3 {
        return Err(BranchError::NotSmooth { relative_error });
    }
    Ok(curve)
}

/// Least-squares Fourier coefficients (exact DFT on the uniform grid) of periodic samples.
fn fourier_fit(q: &[Vector2<f64>; BRANCH_SAMPLES]) -> FourierCurve {
    let n = BRANCH_SAMPLES as f64;
    let mut mean = Vector2::zeros();
    for v in q.iter() {
        mean += v;
    }
    mean /= n;
    let mut cos = [[0.0; 2]; MAX_HARMONICS];
    let mut sin = [[0.0; 2]; MAX_HARMONICS];
    for h in 0..MAX_HARMONICS {
        let mut a = Vector2::zeros();
        let mut b = Vector2::zeros();
        for (k, v) in q.iter().enumerate() {
            let (s, c) = sin_cos((h + 1) as f64 * 2.0 * PI * k as f64 / n);
            a += v * c;
            b += v * s;
        }
        a *= 2.0 / n;
        b *= 2.0 / n;
        cos[h] = [a[0], a[1]];
        sin[h] = [b[0], b[1]];
    }
    FourierCurve {
        mean: [mean[0], mean[1]],
        cos,
        sin,
        order: MAX_HARMONICS,
    }
}

/// Diameter of a disc with the given area (m): the scale of a loop.
#[inline]
pub fn loop_size(area: f64) -> f64 {
    2.0 * sqrt(area.abs() / PI)
}
