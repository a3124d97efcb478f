//! Desired tip paths: closed periodic loops `x̄(φ)`, `φ = 2π f t + φ0`, with analytic `x̄'` and
//! `x̄''` (what the CLIK reference generator of eq. (4) needs).
//!
//! Two shapes: a smooth periodic curve in curvature space mapped through the tip kinematics `h`
//! (reachable by construction: every point is the tip of some configuration), and a general
//! truncated Fourier loop in Cartesian space. Either can be scaled about its area centroid to a
//! requested area ratio — the paper's "approximately 10% larger" loop.

use crate::branch::{fit_branch, loop_size, BranchError};
use crate::kinematics::{tip, tip_position_from, SegmentAngles};
use crate::math::{sin_cos, sqrt};
use core::f64::consts::PI;
use core::fmt;
use nalgebra::Vector2;

/// Largest Fourier order of a [`FourierCurve`].
pub const MAX_HARMONICS: usize = 8;

/// Desired tip position, velocity and acceleration at one time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathSample {
    /// `x̄` (m).
    pub position: Vector2<f64>,
    /// `x̄'` (m/s).
    pub velocity: Vector2<f64>,
    /// `x̄''` (m/s²).
    pub acceleration: Vector2<f64>,
}

/// Curvatures of a path's reachable branch with two time derivatives (DESIGN.md §10).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BranchSample {
    /// `q_b` (1/m).
    pub q: Vector2<f64>,
    /// `q_b'` (1/(m·s)).
    pub qd: Vector2<f64>,
    /// `q_b''` (1/(m·s²)).
    pub qdd: Vector2<f64>,
}

/// A periodic path's phase at one time with its sine and cosine, so that every harmonic series
/// evaluated at that time (the branch, a learnt correction) shares one `sin_cos`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PhaseSample {
    /// `φ` (rad).
    pub phi: f64,
    /// `dφ/dt` (rad/s).
    pub rate: f64,
    /// `sin φ`.
    pub sin: f64,
    /// `cos φ`.
    pub cos: f64,
}

impl PhaseSample {
    /// The phase `phi` (rad) advancing at `rate` (rad/s).
    #[inline]
    pub fn new(phi: f64, rate: f64) -> Self {
        let (sin, cos) = sin_cos(phi);
        Self {
            phi,
            rate,
            sin,
            cos,
        }
    }
}

/// What the curvature-space reference needs from a path at one time, in one evaluation: the
/// branch and the phase it was evaluated at (which a learnt correction shares).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BranchPoint {
    /// The branch's curvatures and their rates.
    pub branch: BranchSample,
    /// The phase, for periodic paths (`None` otherwise).
    pub phase: Option<PhaseSample>,
}

/// Anything that gives a desired tip position with two time derivatives.
pub trait TipPath {
    /// The desired tip state at time `t` (s).
    fn sample(&self, t: f64) -> PathSample;

    /// The desired tip position alone at time `t` (what tracking errors are measured against);
    /// paths override it when the position is cheaper than the whole [`PathSample`].
    fn position(&self, t: f64) -> Vector2<f64> {
        self.sample(t).position
    }

    /// The branch at time `t` (`None` for paths without a branch); periodic paths override it
    /// to return their phase too.
    fn branch_point(&self, t: f64) -> Option<BranchPoint> {
        Some(BranchPoint {
            branch: self.curvature(t)?,
            phase: None,
        })
    }

    /// The curvatures that trace the path on its reachable branch, for paths that know them
    /// (see [`crate::branch`]); `None` otherwise.
    fn curvature(&self, _t: f64) -> Option<BranchSample> {
        None
    }

    /// The loop's phase `φ(t)` (rad) and angular frequency (rad/s), for periodic paths.
    fn phase(&self, _t: f64) -> Option<(f64, f64)> {
        None
    }
}

/// A loop's curvatures on its reachable branch, for segment lengths `length`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Branch {
    /// `q_b(φ)` (1/m).
    pub curve: FourierCurve,
    /// Segment lengths the branch was solved for (m).
    pub length: [f64; 2],
}

/// A planar periodic curve `c(φ) = c0 + Σ_{k=1}^{order} (a_k cos kφ + b_k sin kφ)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FourierCurve {
    /// `c0`.
    pub mean: [f64; 2],
    /// `a_k`, `k = 1..=order` (entries past `order` are ignored).
    pub cos: [[f64; 2]; MAX_HARMONICS],
    /// `b_k`.
    pub sin: [[f64; 2]; MAX_HARMONICS],
    /// Number of harmonics used, `1..=MAX_HARMONICS`.
    pub order: usize,
}

/// A point of a curve with its first two derivatives in the phase.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurvePoint {
    /// `c(φ)`.
    pub value: Vector2<f64>,
    /// `dc/dφ`.
    pub d1: Vector2<f64>,
    /// `d²c/dφ²`.
    pub d2: Vector2<f64>,
}

impl FourierCurve {
    /// An ellipse `c0 + a cos φ + b sin φ`.
    pub const fn ellipse(mean: [f64; 2], a: [f64; 2], b: [f64; 2]) -> Self {
        let mut cos = [[0.0; 2]; MAX_HARMONICS];
        let mut sin = [[0.0; 2]; MAX_HARMONICS];
        cos[0] = a;
        sin[0] = b;
        Self {
            mean,
            cos,
            sin,
            order: 1,
        }
    }

    /// `c`, `c'`, `c''` at phase `φ` (harmonics by the angle-addition recurrence: one `sin_cos`).
    #[inline]
    pub fn eval(&self, phi: f64) -> CurvePoint {
        let (s1, c1) = sin_cos(phi);
        self.eval_sc(s1, c1)
    }

    /// `c(φ)` alone, given `(sin φ, cos φ)`.
    #[inline]
    pub fn value_sc(&self, s1: f64, c1: f64) -> Vector2<f64> {
        let (mut sk, mut ck) = (s1, c1);
        let mut value = Vector2::new(self.mean[0], self.mean[1]);
        for k in 0..self.order.min(MAX_HARMONICS) {
            value += Vector2::new(self.cos[k][0], self.cos[k][1]) * ck
                + Vector2::new(self.sin[k][0], self.sin[k][1]) * sk;
            let next_s = sk * c1 + ck * s1;
            ck = ck * c1 - sk * s1;
            sk = next_s;
        }
        value
    }

    /// [`FourierCurve::eval`] given `(sin φ, cos φ)`.
    #[inline]
    pub fn eval_sc(&self, s1: f64, c1: f64) -> CurvePoint {
        let (mut sk, mut ck) = (s1, c1);
        let mut value = Vector2::new(self.mean[0], self.mean[1]);
        let mut d1 = Vector2::zeros();
        let mut d2 = Vector2::zeros();
        let order = self.order.min(MAX_HARMONICS);
        for k in 0..order {
            let kf = (k + 1) as f64;
            let a = Vector2::new(self.cos[k][0], self.cos[k][1]);
            let b = Vector2::new(self.sin[k][0], self.sin[k][1]);
            value += a * ck + b * sk;
            d1 += (b * ck - a * sk) * kf;
            d2 -= (a * ck + b * sk) * (kf * kf);
            let next_s = sk * c1 + ck * s1;
            ck = ck * c1 - sk * s1;
            sk = next_s;
        }
        CurvePoint { value, d1, d2 }
    }
}

/// What a [`TipLoop`] is made of.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum LoopShape {
    /// A loop of curvatures `q(φ)` (1/m) mapped to the tip by `h` for segment lengths `length`.
    Curvature {
        /// `q(φ)`.
        curve: FourierCurve,
        /// Segment lengths used by `h` (m).
        length: [f64; 2],
    },
    /// A loop of tip positions (m).
    Cartesian(FourierCurve),
}

impl LoopShape {
    /// Unscaled tip point with derivatives in the phase.
    #[inline]
    fn eval(&self, phi: f64) -> CurvePoint {
        match self {
            Self::Cartesian(c) => c.eval(phi),
            Self::Curvature { curve, length } => {
                let q = curve.eval(phi);
                let k = tip(length, &q.value);
                let jdot = k.jacobian_gradient[0] * q.d1[0] + k.jacobian_gradient[1] * q.d1[1];
                CurvePoint {
                    value: k.position,
                    d1: k.jacobian * q.d1,
                    d2: k.jacobian * q.d2 + jdot * q.d1,
                }
            }
        }
    }
}

impl LoopShape {
    /// Unscaled tip position alone at the phase whose `(sin, cos)` is given.
    #[inline]
    fn position_sc(&self, s1: f64, c1: f64) -> Vector2<f64> {
        match self {
            Self::Cartesian(c) => c.value_sc(s1, c1),
            Self::Curvature { curve, length } => {
                let q = curve.value_sc(s1, c1);
                tip_position_from(length, &SegmentAngles::new(length, &q))
            }
        }
    }
}

/// An invalid loop description.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopError {
    /// The offending argument.
    pub field: &'static str,
    /// The allowed range.
    pub requirement: &'static str,
}

impl fmt::Display for LoopError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "loop {} must be {}", self.field, self.requirement)
    }
}

#[cfg(feature = "std")]
impl std::error::Error for LoopError {}

/// A closed desired tip loop traversed at a fixed frequency, optionally scaled about its area
/// centroid.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TipLoop {
    shape: LoopShape,
    frequency: f64,
    phase: f64,
    scale: f64,
    centroid: Vector2<f64>,
    base_area: f64,
    branch: Option<Branch>,
}

/// Samples per loop for the area and centroid integrals. The integrands are smooth and periodic,
/// so the trapezoid rule converges geometrically; 2048 points are exact to rounding.
const AREA_SAMPLES: usize = 2048;

impl TipLoop {
    /// A loop of the given shape at `frequency` (cycles/s) starting at phase `phase` (rad).
    pub fn new(shape: LoopShape, frequency: f64, phase: f64) -> Result<Self, LoopError> {
        if !(frequency.is_finite() && frequency > 0.0) {
            return Err(LoopError {
                field: "frequency",
                requirement: "finite and > 0 (cycles/s)",
            });
        }
        if !phase.is_finite() {
            return Err(LoopError {
                field: "phase",
                requirement: "finite",
            });
        }
        let curve = match &shape {
            LoopShape::Cartesian(c) => c,
            LoopShape::Curvature { curve, length } => {
                if !length.iter().all(|l| l.is_finite() && *l > 0.0) {
                    return Err(LoopError {
                        field: "length",
                        requirement: "finite and > 0",
                    });
                }
                curve
            }
        };
        if curve.order == 0 || curve.order > MAX_HARMONICS {
            return Err(LoopError {
                field: "order",
                requirement: "between 1 and 8",
            });
        }
        let finite = curve.mean.iter().all(|v| v.is_finite())
            && curve
                .cos
                .iter()
                .chain(curve.sin.iter())
                .flatten()
                .all(|v| v.is_finite());
        if !finite {
            return Err(LoopError {
                field: "coefficients",
                requirement: "finite",
            });
        }
        // Green's theorem: A = ½∮(x dy − y dx), C_x = (1/2A)∮x² dy, C_y = −(1/2A)∮y² dx.
        let (mut a2, mut mx, mut my) = (0.0, 0.0, 0.0);
        let dphi = 2.0 * PI / AREA_SAMPLES as f64;
        for k in 0..AREA_SAMPLES {
            let c = shape.eval(k as f64 * dphi);
            let (x, y, dx, dy) = (c.value.x, c.value.y, c.d1.x, c.d1.y);
            a2 += x * dy - y * dx;
            mx += x * x * dy;
            my -= y * y * dx;
        }
        let area = 0.5 * a2 * dphi;
        if area.is_nan() || area == 0.0 {
            return Err(LoopError {
                field: "shape",
                requirement: "a loop that encloses a non-zero area",
            });
        }
        let centroid = Vector2::new(mx * dphi / (2.0 * area), my * dphi / (2.0 * area));
        // A loop drawn in curvature space is its own branch.
        let branch = match shape {
            LoopShape::Curvature { curve, length } => Some(Branch { curve, length }),
            LoopShape::Cartesian(_) => None,
        };
        Ok(Self {
            shape,
            frequency,
            phase,
            scale: 1.0,
            centroid,
            base_area: area,
            branch,
        })
    }

    /// The same loop scaled about its area centroid so that its area is `ratio` times the
    /// unscaled one (the paper's larger loop is `ratio ≈ 1.1`). A loop with a curvature branch
    /// gets the scaled loop's branch, solved from the unscaled one (see [`crate::branch`]).
    pub fn with_area_ratio(mut self, ratio: f64) -> Result<Self, LoopError> {
        if !(ratio.is_finite() && ratio > 0.0) {
            return Err(LoopError {
                field: "area ratio",
                requirement: "finite and > 0",
            });
        }
        let previous = self.branch;
        self.scale = sqrt(ratio);
        self.branch = match (previous, self.shape) {
            (_, LoopShape::Curvature { curve, length }) if self.scale == 1.0 => {
                Some(Branch { curve, length })
            }
            (Some(b), _) => {
                let seed = match self.shape {
                    LoopShape::Curvature { curve, .. } => curve,
                    LoopShape::Cartesian(_) => b.curve,
                };
                let fitted = self
                    .solve_branch(b.length, |phase, _| seed.eval(phase).value)
                    .map_err(|_| LoopError {
                        field: "area ratio",
                        requirement: "one the cilium reaches on one curvature branch \
                                      (TipLoop::with_branch says why not)",
                    })?;
                Some(Branch {
                    curve: fitted,
                    length: b.length,
                })
            }
            (None, _) => None,
        };
        Ok(self)
    }

    /// The loop's curvature branch for segment lengths `length`, solved by continuation around
    /// the loop from `seed` (curvatures near the tip at phase 0 on the wanted branch): what a
    /// Cartesian loop needs for a curvature-space reference.
    pub fn with_branch(
        mut self,
        length: [f64; 2],
        seed: Vector2<f64>,
    ) -> Result<Self, BranchError> {
        let curve = self.solve_branch(length, |_, previous| previous.copied().unwrap_or(seed))?;
        self.branch = Some(Branch { curve, length });
        Ok(self)
    }

    fn solve_branch(
        &self,
        length: [f64; 2],
        seed: impl Fn(f64, Option<&Vector2<f64>>) -> Vector2<f64>,
    ) -> Result<FourierCurve, BranchError> {
        fit_branch(
            &length,
            |phase| self.point_at_phase(phase),
            seed,
            loop_size(self.area()),
        )
    }

    /// The loop's curvature branch, if it has one.
    pub fn branch(&self) -> Option<&Branch> {
        self.branch.as_ref()
    }

    /// The same loop at another frequency.
    pub fn with_frequency(mut self, frequency: f64) -> Result<Self, LoopError> {
        if !(frequency.is_finite() && frequency > 0.0) {
            return Err(LoopError {
                field: "frequency",
                requirement: "finite and > 0 (cycles/s)",
            });
        }
        self.frequency = frequency;
        Ok(self)
    }

    /// The default design loop (an assumption, DESIGN.md §9: the paper's "area originally
    /// considered in the design of the cilia" is not given). A smooth loop in bending-angle
    /// space that mimics a biological beat:
    /// `θ1 = 0.8 + 0.55 cos φ`, `θ2 = 0.8 − 0.55 sin φ` (rad), `q_i = θ_i / L_i`.
    /// For `φ ∈ (0, π)` the base unbends with the tip segment nearly straight (effective
    /// stroke); for `φ ∈ (π, 2π)` it bends back with the tip segment curled (recovery stroke).
    /// Both angles stay in `[0.25, 1.35]` rad: bent one way (`q > 0`, where a pneumatic segment
    /// can go and `J_tip` is regular), clear of the straight pose, and within the ~110° that the
    /// valves' full pressure reaches quasi-statically on the default cilium.
    ///
    /// # Example
    /// ```
    /// let l = cilia::CiliumParams::nominal().length;
    /// let lp = cilia::TipLoop::design(l, 0.5).unwrap();
    /// // Traversed counter-clockwise in the x-y plane: positive signed area, about 3.9 mm².
    /// assert!((lp.area() - 3.89e-6).abs() < 0.01e-6);
    /// ```
    pub fn design(length: [f64; 2], frequency: f64) -> Result<Self, LoopError> {
        let (c, a) = (0.8, 0.55);
        let curve = FourierCurve::ellipse(
            [c / length[0], c / length[1]],
            [a / length[0], 0.0],
            [0.0, -a / length[1]],
        );
        Self::new(LoopShape::Curvature { curve, length }, frequency, 0.0)
    }

    /// Signed area of the (scaled) loop (m²): positive counter-clockwise.
    pub fn area(&self) -> f64 {
        self.base_area * self.scale * self.scale
    }

    /// Area centroid (m), the fixed point of the scaling.
    pub fn centroid(&self) -> Vector2<f64> {
        self.centroid
    }

    /// Frequency (cycles/s).
    pub fn frequency(&self) -> f64 {
        self.frequency
    }

    /// Period (s).
    pub fn period(&self) -> f64 {
        1.0 / self.frequency
    }

    /// Linear scale factor about the centroid (`√ratio`).
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// The shape.
    pub fn shape(&self) -> &LoopShape {
        &self.shape
    }

    /// An unscaled tip position scaled about the centroid.
    #[inline]
    fn scaled(&self, x: Vector2<f64>) -> Vector2<f64> {
        self.centroid + (x - self.centroid) * self.scale
    }

    /// Tip position at phase `φ` (no time dependence), for plotting and metrics.
    pub fn point_at_phase(&self, phi: f64) -> Vector2<f64> {
        let c = self.shape.eval(phi);
        self.centroid + (c.value - self.centroid) * self.scale
    }
}

impl TipPath for TipLoop {
    #[inline]
    fn sample(&self, t: f64) -> PathSample {
        let w = 2.0 * PI * self.frequency;
        let c = self.shape.eval(w * t + self.phase);
        PathSample {
            position: self.centroid + (c.value - self.centroid) * self.scale,
            velocity: c.d1 * (self.scale * w),
            acceleration: c.d2 * (self.scale * w * w),
        }
    }

    #[inline]
    fn position(&self, t: f64) -> Vector2<f64> {
        let w = 2.0 * PI * self.frequency;
        let (s, c) = sin_cos(w * t + self.phase);
        self.scaled(self.shape.position_sc(s, c))
    }

    /// One `sin_cos` of the phase, shared with a learnt correction's series.
    #[inline]
    fn branch_point(&self, t: f64) -> Option<BranchPoint> {
        let b = self.branch.as_ref()?;
        let w = 2.0 * PI * self.frequency;
        let phase = PhaseSample::new(w * t + self.phase, w);
        let c = b.curve.eval_sc(phase.sin, phase.cos);
        Some(BranchPoint {
            branch: BranchSample {
                q: c.value,
                qd: c.d1 * w,
                qdd: c.d2 * (w * w),
            },
            phase: Some(phase),
        })
    }

    #[inline]
    fn phase(&self, t: f64) -> Option<(f64, f64)> {
        let w = 2.0 * PI * self.frequency;
        Some((w * t + self.phase, w))
    }

    #[inline]
    fn curvature(&self, t: f64) -> Option<BranchSample> {
        let b = self.branch.as_ref()?;
        let w = 2.0 * PI * self.frequency;
        let c = b.curve.eval(w * t + self.phase);
        Some(BranchSample {
            q: c.value,
            qd: c.d1 * w,
            qdd: c.d2 * (w * w),
        })
    }
}
