//! Reach: which loops the valves can drive the cilium around (DESIGN.md §10, "Reach").
//!
//! A pneumatic segment bends one way and its valve gives `P_min ≤ P ≤ P_max`. Along a loop
//! traversed at frequency `f` on its curvature branch `q_b(t)`, the model's inverse dynamics
//! `P = A⁻¹(M q̈_b + C q̇_b + K q_b + D(q_b) q̇_b + G(q_b))` is the pressure the loop needs; the
//! damping term grows with `f`, so a loop reachable at 0.1 cycle/s may need twice the valve's
//! pressure at 1 cycle/s. [`loop_pressure`] evaluates that need, [`largest_area_ratio`] the
//! largest scaling of a loop (about its area centroid, as `with_area_ratio`) that stays within
//! the limits, and [`design_loop`] fits the default beat shape inside the reach of a cilium.

use crate::dynamics::inverse_dynamics;
use crate::params::CiliumParams;
use crate::trajectory::{FourierCurve, LoopError, LoopShape, TipLoop, TipPath};

/// Samples per period at which the pressure a loop needs is evaluated.
pub const REACH_SAMPLES: usize = 256;

/// The pressures a loop needs over one period.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopPressure {
    /// Smallest pressure per segment (Pa).
    pub min: [f64; 2],
    /// Largest pressure per segment (Pa).
    pub max: [f64; 2],
}

impl LoopPressure {
    /// Whether the pressures stay within the model's valve limits, shrunk by `margin` (a
    /// fraction of each valve's range) on both sides.
    pub fn within(&self, model: &CiliumParams, margin: f64) -> bool {
        (0..2).all(|i| {
            let span = model.pressure_max[i] - model.pressure_min[i];
            self.min[i] >= model.pressure_min[i] + margin * span
                && self.max[i] <= model.pressure_max[i] - margin * span
        })
    }

    /// Largest excess over the limits (shrunk by `margin`) as a fraction of the valve range
    /// (0 when within).
    pub fn excess(&self, model: &CiliumParams, margin: f64) -> f64 {
        let mut worst: f64 = 0.0;
        for i in 0..2 {
            let span = model.pressure_max[i] - model.pressure_min[i];
            let low = model.pressure_min[i] + margin * span - self.min[i];
            let high = self.max[i] - (model.pressure_max[i] - margin * span);
            worst = worst.max(low / span).max(high / span);
        }
        worst
    }
}

/// The pressures `model` needs to follow `path`'s curvature branch over one period, or `None`
/// when the path has no branch (a Cartesian loop before `with_branch`) or the model cannot be
/// evaluated there.
pub fn loop_pressure(model: &CiliumParams, path: &TipLoop) -> Option<LoopPressure> {
    let period = path.period();
    let mut out = LoopPressure {
        min: [f64::INFINITY; 2],
        max: [f64::NEG_INFINITY; 2],
    };
    for k in 0..REACH_SAMPLES {
        let t = period * k as f64 / REACH_SAMPLES as f64;
        let b = path.curvature(t)?;
        let force = inverse_dynamics(model, &b.q, &b.qd, &b.qdd);
        for i in 0..2 {
            let p = force[i] / model.area[i];
            if !p.is_finite() {
                return None;
            }
            out.min[i] = out.min[i].min(p);
            out.max[i] = out.max[i].max(p);
        }
    }
    Some(out)
}

/// The largest `ratio ≤ upper` such that `path.with_area_ratio(ratio)` stays within the limits
/// shrunk by `margin` (bisection to 0.1% of the ratio); 0 when even a small loop does not.
pub fn largest_area_ratio(model: &CiliumParams, path: &TipLoop, margin: f64, upper: f64) -> f64 {
    let fits = |ratio: f64| {
        path.with_area_ratio(ratio)
            .ok()
            .and_then(|p| loop_pressure(model, &p))
            .is_some_and(|lp| lp.within(model, margin))
    };
    largest_fitting(fits, 1e-4 * upper, upper, 1e-3 * upper).unwrap_or(0.0)
}

/// The largest `x` in `[low, high]` with `fits(x)`, by bisection to `tolerance`, assuming
/// `fits` holds below some threshold and fails above it; `None` when even `low` fails.
fn largest_fitting(fits: impl Fn(f64) -> bool, low: f64, high: f64, tolerance: f64) -> Option<f64> {
    if fits(high) {
        return Some(high);
    }
    if !fits(low) {
        return None;
    }
    let (mut lo, mut hi) = (low, high);
    while hi - lo > tolerance {
        let mid = 0.5 * (lo + hi);
        if fits(mid) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(lo)
}

/// The default beat shape (DESIGN.md §9; [`TipLoop::design`]) fitted inside `model`'s reach.
///
/// In bending angles `θ_i = q_i L_i`: the quasi-static reach of each segment is
/// `[a_i P_min,i, a_i P_max,i] L_i / k_i`; shrunk by `margin` (a fraction of that range) on both
/// sides it bounds an ellipse `θ1 = c1 + r1 cos φ`, `θ2 = c2 − r2 sin φ` (the effective stroke
/// with the tip segment straight, the recovery with it curled). The radii are then scaled down,
/// by bisection, until the inverse dynamics at `frequency` needs pressures within the valve
/// limits shrunk by `margin`. The loop is reachable at `frequency` and, since the damping
/// pressure only grows with the frequency, at every slower one.
pub fn design_loop(
    model: &CiliumParams,
    frequency: f64,
    margin: f64,
) -> Result<TipLoop, LoopError> {
    if !(margin.is_finite() && (0.0..0.45).contains(&margin)) {
        return Err(LoopError {
            field: "margin",
            requirement: "in [0, 0.45) (a fraction of each valve's range)",
        });
    }
    if model.validate().is_err() {
        return Err(LoopError {
            field: "model",
            requirement: "valid cilium parameters",
        });
    }
    let l = model.length;
    let mut centre = [0.0; 2];
    let mut radius = [0.0; 2];
    for i in 0..2 {
        let g = model.area[i] * l[i] / model.stiffness[i];
        let (lo, hi) = (g * model.pressure_min[i], g * model.pressure_max[i]);
        let span = hi - lo;
        centre[i] = 0.5 * (lo + hi);
        radius[i] = 0.5 * span * (1.0 - 2.0 * margin);
    }
    let shape = |s: f64| {
        let curve = FourierCurve::ellipse(
            [centre[0] / l[0], centre[1] / l[1]],
            [s * radius[0] / l[0], 0.0],
            [0.0, -s * radius[1] / l[1]],
        );
        TipLoop::new(LoopShape::Curvature { curve, length: l }, frequency, 0.0)
    };
    let fits = |s: f64| {
        shape(s)
            .ok()
            .and_then(|p| loop_pressure(model, &p))
            .is_some_and(|lp| lp.within(model, margin))
    };
    shape(1.0)?; // an invalid shape is reported as such, not as out of reach
    match largest_fitting(fits, 0.05, 1.0, 1e-4) {
        Some(s) => shape(s),
        None => Err(LoopError {
            field: "frequency",
            requirement: "low enough that the valves can drive a loop of useful size \
                          (the damping pressure exceeds their range)",
        }),
    }
}
