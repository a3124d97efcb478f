//! Robust scalar kernels of the piecewise-constant-curvature (PCC) model (DESIGN.md §3).
//!
//! Every PCC formula divides by the curvature: a segment of curvature `q` and length `L` ends at
//! `((1 − cos qL)/q, sin(qL)/q)`. Written naively these lose all precision as `q → 0` (the
//! naive `(1 − cos t)/t²` is already wrong at `t = 1e-7` and returns 0 at `t = 1e-8`), which is
//! the "numerical instability of the PCC model" the paper mentions in Sec. II-B. The kernels
//! below are entire functions of `t`; each is evaluated by its Taylor series for `|t| < 2` and by
//! the closed form otherwise. Both branches are accurate to a few ulps at the switch, so the
//! value and its first two derivatives are continuous across it to ~1e-15 (tested). Nothing
//! anywhere in the crate clamps `q` away from 0.
//!
//! On the Taylor branch the series give `sin t` and `cos t` too ([`AngleKernels`]), so a
//! configuration whose bends are all below 2 rad needs no `sin_cos` at all.

use crate::math::sin_cos;
use wide::f64x2;

/// Value and first two derivatives of a scalar function of one variable at one point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Jet {
    /// f(t)
    pub value: f64,
    /// f'(t)
    pub d1: f64,
    /// f''(t)
    pub d2: f64,
}

/// Below this `|t|` the Taylor branch is used.
///
/// Near `|t| = 2` the closed forms have lost about a digit to cancellation (their second
/// derivatives, up to 1e-14 relative; 1.6e-14 near 1 rad, and all digits as `t → 0`); the
/// series are converged there to better than 1e-17 and their downward recurrence does not
/// cancel (see [`AngleKernels`]). Below 2 rad the series are the more accurate branch, and they
/// spare the `sin_cos` of every bend in the shipped cilium's operating range.
pub const SERIES_SWITCH: f64 = 2.0;

/// Taylor terms of the two series that are summed ([`family`]).
const TERMS: usize = 10;

const fn factorial(n: usize) -> f64 {
    let mut f = 1.0;
    let mut k = 2;
    while k <= n {
        f *= k as f64;
        k += 1;
    }
    f
}

/// Coefficients of `A_m(t) = Σ_n (−1)^n u^n / (2n+m)!` as a polynomial in `u = t²`.
const fn coefficients(m: usize) -> [f64; TERMS] {
    let mut c = [0.0; TERMS];
    let mut n = 0;
    while n < TERMS {
        let sign = if n % 2 == 0 { 1.0 } else { -1.0 };
        c[n] = sign / factorial(2 * n + m);
        n += 1;
    }
    c
}

const A6: [f64; TERMS] = coefficients(6);
const A7: [f64; TERMS] = coefficients(7);

/// `[A_6, A_7]`'s coefficients side by side, for one two-lane sum.
const A67: [[f64; 2]; TERMS] = {
    let mut c = [[0.0; 2]; TERMS];
    let mut n = 0;
    while n < TERMS {
        c[n] = [A6[n], A7[n]];
        n += 1;
    }
    c
};

/// `Σ_n c(n) u^n` (`n < TERMS`) by Estrin's scheme: pairs, then pairs of pairs, with `u²` and
/// `u⁴`. It has about a third of Horner's dependency chain (four multiply-adds deep after `u⁴`
/// instead of ten), and the kernels' series are on every dynamics evaluation's critical path. The groups do not
/// cancel: the coefficients fall by at least `1/56` per term and `u < 4`.
#[inline(always)]
fn estrin<T: Lane>(u: T, u2: T, u4: T, c: impl Fn(usize) -> T) -> T {
    let pair = |k: usize| c(k) + c(k + 1) * u;
    let low = pair(0) + pair(2) * u2;
    let high = pair(4) + pair(6) * u2;
    low + (high + pair(8) * u4) * u4
}

/// `A_m(t) = Σ_n (−1)^n t^(2n) / (2n+m)!` for `m = 2..7` at one `t` (`|t| < SERIES_SWITCH`),
/// with `B_m = m A_(m+2) − A_(m+1)`, for which `A_m' = t B_m` (differentiate the series term by
/// term and split `2n/(2n+m)! = 1/(2n+m−1)! − m/(2n+m)!`). `A_0 = cos t`, `A_1 = sin t / t`,
/// `A_2 = (1 − cos t)/t²` and `A_3 = (t − sin t)/t³`.
///
/// Only `A_6` and `A_7` are summed (10 terms: the first left out is below 2e-18 of them at
/// `|t| = 2`); the rest follow downward from `A_m = 1/m! − t² A_(m+2)`, where
/// `t² A_(m+2) ≤ A_m / 3` for `|t| < 2`, so no step cancels. The `B_m` cancel mildly (by
/// `m + 1`). Against 40-digit references on `|t| < 2` (`tests/data/kernels_reference.csv`) the
/// kernels' values and first derivatives are within 8.3e-16 relative, and their second
/// derivatives within 2.0e-15 of `max(|f''|, 0.05)` (the worst next to the zero of
/// `(sin t / t)''` near 2.08 rad). The closed forms, used on 1–2 rad until the switch moved from
/// 1 to 2 rad, were within 1.6e-14 there (the worst near 1 rad).
#[derive(Clone, Copy)]
struct Family<T> {
    u2: T,
    a2: T,
    a3: T,
    b2: T,
    b3: T,
    b4: T,
    b5: T,
    a6: T,
    a7: T,
}

/// The arithmetic of the series for one angle (`f64`) or for both segments' angles side by side
/// (`f64x2`, one angle per lane). Both do the same IEEE operations in the same order on each
/// value, so a lane has the bits of the same angle computed alone (tested).
trait Lane:
    Copy
    + core::ops::Add<Output = Self>
    + core::ops::Sub<Output = Self>
    + core::ops::Mul<Output = Self>
    + core::ops::Neg<Output = Self>
{
    fn splat(x: f64) -> Self;
    /// `(A_6, A_7)`, each by [`estrin`]'s sum.
    fn a67(u: Self, u2: Self, u4: Self) -> (Self, Self);
}

impl Lane for f64 {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        x
    }
    #[inline(always)]
    fn a67(u: f64, u2: f64, u4: f64) -> (f64, f64) {
        // A_6 and A_7 in the two lanes of one SIMD register: one sum for both. Lane arithmetic
        // is elementwise IEEE, so each lane has the bits of the same sum in `f64`.
        let splat = f64x2::splat;
        let [a6, a7] = estrin(splat(u), splat(u2), splat(u4), |k| f64x2::from(A67[k])).to_array();
        (a6, a7)
    }
}

impl Lane for f64x2 {
    #[inline(always)]
    fn splat(x: f64) -> Self {
        f64x2::splat(x)
    }
    #[inline(always)]
    fn a67(u: f64x2, u2: f64x2, u4: f64x2) -> (f64x2, f64x2) {
        // One polynomial at a time, for both angles.
        let sum = |p: usize| estrin(u, u2, u4, |k| f64x2::splat(A67[k][p]));
        (sum(0), sum(1))
    }
}

#[inline(always)]
fn family<T: Lane>(u: T) -> Family<T> {
    let k = T::splat;
    let u2 = u * u;
    let u4 = u2 * u2;
    let (a6, a7) = T::a67(u, u2, u4);
    // A_m = 1/m! − u A_(m+2), two steps at once where the chain would be two deep.
    let a5 = k(1.0 / 120.0) - u * a7;
    let a4 = k(1.0 / 24.0) - u * a6;
    let a3 = (k(1.0 / 6.0) - u * k(1.0 / 120.0)) + u2 * a7;
    let a2 = (k(0.5) - u * k(1.0 / 24.0)) + u2 * a6;
    Family {
        u2,
        a2,
        a3,
        a6,
        a7,
        b2: k(2.0) * a4 - a3,
        b3: k(3.0) * a5 - a4,
        b4: k(4.0) * a6 - a5,
        b5: k(5.0) * a7 - a6,
    }
}

/// A [`Jet`] per lane.
#[derive(Clone, Copy)]
struct LaneJet<T> {
    value: T,
    d1: T,
    d2: T,
}

/// [`AngleKernels`]' fields per lane.
#[derive(Clone, Copy)]
struct LaneKernels<T> {
    angle: T,
    sin: T,
    cos: T,
    sin_over_t: LaneJet<T>,
    one_minus_cos_over_t: LaneJet<T>,
    one_minus_cos_over_t2: LaneJet<T>,
    t_minus_sin_over_t2: LaneJet<T>,
}

/// The Taylor branch of [`AngleKernels`], from [`Family`].
#[inline(always)]
fn series_kernels<T: Lane>(t: T) -> LaneKernels<T> {
    let k = T::splat;
    let u = t * t;
    let a = family(u);
    // (1 − cos t)/t² = A_2: A_2' = t B_2, A_2'' = B_2 + t² (2 B_4 − B_3).
    let f = LaneJet {
        value: a.a2,
        d1: t * a.b2,
        d2: a.b2 + u * (k(2.0) * a.b4 - a.b3),
    };
    // (t − sin t)/t² = t A_3: derivatives A_3 + t² B_3 and t (3 B_3 + t² (3 B_5 − B_4)).
    let g = LaneJet {
        value: t * a.a3,
        d1: a.a3 + u * a.b3,
        d2: t * (k(3.0) * a.b3 + u * (k(3.0) * a.b5 - a.b4)),
    };
    // sin t / t = 1 − t·g. No cancellation: t·g ≤ 0.55 here, and the derivatives' two terms
    // have the same sign.
    let sin_over_t = LaneJet {
        value: k(1.0) - t * g.value,
        d1: -(g.value + t * g.d1),
        d2: -(k(2.0) * g.d1 + t * g.d2),
    };
    // sin t and cos t as 1 − u A_3 and 1 − u A_2 with A_3, A_2 expanded once more: the same
    // sums, one multiply-add less deep (the rotation they give is on the critical path).
    let u3 = u * a.u2;
    let sin = t * (((k(1.0) - u * k(1.0 / 6.0)) + a.u2 * k(1.0 / 120.0)) - u3 * a.a7);
    let cos = ((k(1.0) - u * k(0.5)) + a.u2 * k(1.0 / 24.0)) - u3 * a.a6;
    LaneKernels {
        angle: t,
        sin,
        cos,
        sin_over_t,
        one_minus_cos_over_t: times_t(t, &f),
        one_minus_cos_over_t2: f,
        t_minus_sin_over_t2: g,
    }
}

/// `t · f` with derivatives (product rule, so `(1 − cos t)/t` inherits the smoothness of
/// `(1 − cos t)/t²`).
#[inline(always)]
fn times_t<T: Lane>(t: T, f: &LaneJet<T>) -> LaneJet<T> {
    LaneJet {
        value: t * f.value,
        d1: f.value + t * f.d1,
        d2: T::splat(2.0) * f.d1 + t * f.d2,
    }
}

impl LaneKernels<f64> {
    #[inline(always)]
    fn into_kernels(self) -> AngleKernels {
        let jet = |j: LaneJet<f64>| Jet {
            value: j.value,
            d1: j.d1,
            d2: j.d2,
        };
        AngleKernels {
            angle: self.angle,
            sin: self.sin,
            cos: self.cos,
            sin_over_t: jet(self.sin_over_t),
            one_minus_cos_over_t: jet(self.one_minus_cos_over_t),
            one_minus_cos_over_t2: jet(self.one_minus_cos_over_t2),
            t_minus_sin_over_t2: jet(self.t_minus_sin_over_t2),
        }
    }
}

impl LaneKernels<f64x2> {
    /// The two lanes' [`AngleKernels`].
    #[inline(always)]
    fn split(self) -> [AngleKernels; 2] {
        let jets = |j: LaneJet<f64x2>| {
            let (v, d1, d2) = (j.value.to_array(), j.d1.to_array(), j.d2.to_array());
            [
                Jet {
                    value: v[0],
                    d1: d1[0],
                    d2: d2[0],
                },
                Jet {
                    value: v[1],
                    d1: d1[1],
                    d2: d2[1],
                },
            ]
        };
        let (angle, sin, cos) = (
            self.angle.to_array(),
            self.sin.to_array(),
            self.cos.to_array(),
        );
        let sin_over_t = jets(self.sin_over_t);
        let one_minus_cos_over_t = jets(self.one_minus_cos_over_t);
        let one_minus_cos_over_t2 = jets(self.one_minus_cos_over_t2);
        let t_minus_sin_over_t2 = jets(self.t_minus_sin_over_t2);
        let lane = |i: usize| AngleKernels {
            angle: angle[i],
            sin: sin[i],
            cos: cos[i],
            sin_over_t: sin_over_t[i],
            one_minus_cos_over_t: one_minus_cos_over_t[i],
            one_minus_cos_over_t2: one_minus_cos_over_t2[i],
            t_minus_sin_over_t2: t_minus_sin_over_t2[i],
        };
        [lane(0), lane(1)]
    }
}

/// Everything the kinematics of one segment needs from its bending angle `t = q σ`: the four
/// kernels with their first two derivatives, and `(sin t, cos t)`, the rotation to the next
/// segment's frame.
///
/// One branch per angle. On the Taylor branch (`|t| < SERIES_SWITCH`) all of it comes from one
/// family of series `A_m(t) = Σ_n (−1)^n t^(2n) / (2n+m)!`, of which only `A_6` and `A_7`
/// are summed (the rest follow by a downward recurrence that does not cancel): two sums, no
/// `sin_cos`; `sin t = t (1 − t² A_3)` and `cos t = 1 − t² A_2` are within 4e-16 of the exact
/// values there (tested; `libm`'s `sincos` is within 0.5 ulp). Beyond it, one `sin_cos` and the
/// closed forms.
///
/// # Example
/// ```
/// use approx::assert_relative_eq;
/// let k = cilia::kernels::AngleKernels::new(0.7);
/// assert_relative_eq!(k.sin, 0.7f64.sin(), epsilon = 4e-16);
/// assert_relative_eq!(k.sin_over_t.value * 0.7, k.sin, max_relative = 1e-15);
/// // The segment's end point, σ·[(1 − cos t)/t, sin t/t], is on a circle through its base.
/// let (x, y) = (k.one_minus_cos_over_t.value, k.sin_over_t.value);
/// assert_relative_eq!(x * x + y * y, (2.0 - 2.0 * k.cos) / 0.49, max_relative = 1e-14);
/// ```
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct AngleKernels {
    /// The angle `t` (rad).
    pub angle: f64,
    /// `sin t`.
    pub sin: f64,
    /// `cos t`.
    pub cos: f64,
    /// `sin(t)/t`.
    pub sin_over_t: Jet,
    /// `(1 − cos t)/t`.
    pub one_minus_cos_over_t: Jet,
    /// `(1 − cos t)/t²`.
    pub one_minus_cos_over_t2: Jet,
    /// `(t − sin t)/t²`.
    pub t_minus_sin_over_t2: Jet,
}

impl AngleKernels {
    /// The kernels at angle `t` (rad).
    #[inline(always)]
    pub fn new(t: f64) -> Self {
        if t.abs() < SERIES_SWITCH {
            series_kernels(t).into_kernels()
        } else {
            let (s, c) = sin_cos(t);
            Self::closed_form(t, s, c)
        }
    }

    /// The kernels at two angles, `[new(t[0]), new(t[1])]` to the bit. Where both are on the
    /// Taylor branch (both segments bent less than 2 rad: the common case) they are computed
    /// side by side, one angle per SIMD lane, for about the instructions of one.
    #[inline(always)]
    pub fn pair(t: [f64; 2]) -> [Self; 2] {
        if t[0].abs() < SERIES_SWITCH && t[1].abs() < SERIES_SWITCH {
            series_kernels(f64x2::from(t)).split()
        } else {
            [Self::new(t[0]), Self::new(t[1])]
        }
    }

    /// The closed forms, given `(sin t, cos t)`; only for `|t| ≥ SERIES_SWITCH`, where they
    /// have lost at most one digit.
    #[inline(always)]
    fn closed_form(t: f64, sin_t: f64, cos_t: f64) -> Self {
        // t h = sin t  ⇒  h + t h' = cos t  ⇒  2 h' + t h'' = −sin t.
        let inv = 1.0 / t;
        let value = sin_t * inv;
        let d1 = (cos_t - value) * inv;
        let sin_over_t = LaneJet {
            value,
            d1,
            d2: (-sin_t - 2.0 * d1) * inv,
        };
        let inv2 = inv * inv;
        // t² f = 1 − cos t  ⇒  2t f + t² f' = sin t  ⇒  2f + 4t f' + t² f'' = cos t.
        let value = (1.0 - cos_t) * inv2;
        let d1 = (sin_t - 2.0 * t * value) * inv2;
        let f = LaneJet {
            value,
            d1,
            d2: (cos_t - 2.0 * value - 4.0 * t * d1) * inv2,
        };
        // t² g = t − sin t  ⇒  2t g + t² g' = 1 − cos t  ⇒  2g + 4t g' + t² g'' = sin t.
        let value = (t - sin_t) * inv2;
        let d1 = (1.0 - cos_t - 2.0 * t * value) * inv2;
        let g = LaneJet {
            value,
            d1,
            d2: (sin_t - 2.0 * value - 4.0 * t * d1) * inv2,
        };
        LaneKernels {
            angle: t,
            sin: sin_t,
            cos: cos_t,
            sin_over_t,
            one_minus_cos_over_t: times_t(t, &f),
            one_minus_cos_over_t2: f,
            t_minus_sin_over_t2: g,
        }
        .into_kernels()
    }
}

/// `sin(t)/t` and its first two derivatives.
///
/// # Example
/// ```
/// use approx::assert_relative_eq;
/// let j = cilia::kernels::sin_over_t(1e-9);
/// assert_relative_eq!(j.value, 1.0, max_relative = 1e-15);
/// assert_relative_eq!(j.d2, -1.0 / 3.0, max_relative = 1e-12);
/// ```
#[inline]
pub fn sin_over_t(t: f64) -> Jet {
    AngleKernels::new(t).sin_over_t
}

/// `(1 − cos t)/t²` and its first two derivatives.
///
/// # Example
/// ```
/// use approx::assert_relative_eq;
/// // The naive formula returns 0 here; the kernel returns 1/2.
/// assert_relative_eq!(cilia::kernels::one_minus_cos_over_t2(1e-8).value, 0.5, max_relative = 1e-15);
/// ```
#[inline]
pub fn one_minus_cos_over_t2(t: f64) -> Jet {
    AngleKernels::new(t).one_minus_cos_over_t2
}

/// `(t − sin t)/t²` and its first two derivatives.
#[inline]
pub fn t_minus_sin_over_t2(t: f64) -> Jet {
    AngleKernels::new(t).t_minus_sin_over_t2
}

/// `(1 − cos t)/t` and its first two derivatives.
#[inline]
pub fn one_minus_cos_over_t(t: f64) -> Jet {
    AngleKernels::new(t).one_minus_cos_over_t
}
