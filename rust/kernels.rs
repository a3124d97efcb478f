//! Robust scalar kernels of the piecewise-constant-curvature (PCC) model (DESIGN.md §3).
//!
//! Every PCC formula divides by the curvature: a segment of curvature `q` and length `L` ends at
//! `((1 − cos qL)/q, sin(qL)/q)`. Written naively these lose all precision as `q → 0` (the
//! naive `(1 − cos t)/t²` is already wrong at `t = 1e-7` and returns 0 at `t = 1e-8`), which is
//! the "numerical instability of the PCC model" the paper mentions in Sec. II-B. The kernels
//! below are entire functions of `t`; each is evaluated by its Taylor series for `|t| < 1` and by
//! the closed form otherwise. Both branches are accurate to a few ulps at the switch, so the
//! value and its first two derivatives are continuous across it to ~1e-15 (tested). Nothing
//! anywhere in the crate clamps `q` away from 0.

use crate::math::sin_cos;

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
/// At `|t| = 1` the closed forms have lost at most ~2 digits to cancellation (worst: the second
/// derivative of `(t − sin t)/t²`, ~1e-14 relative) and the 9-term series are converged to
/// better than 1e-17 (the first term left out is below 1e-17 of every value and derivative).
pub const SERIES_SWITCH: f64 = 1.0;

/// Number of Taylor terms (powers `t^(2n+p)`, `n < TERMS`).
const TERMS: usize = 9;

const fn factorial(n: usize) -> f64 {
    let mut f = 1.0;
    let mut k = 2;
    while k <= n {
        f *= k as f64;
        k += 1;
    }
    f
}

/// Horner-ready coefficients of `f(t) = Σ_n (−1)^n t^(2n+p) / (2n+m)!` and its derivatives,
/// each as a polynomial in `u = t²` (the leftover odd power of `t` is applied by the caller).
struct Series {
    value: [f64; TERMS],
    d1: [f64; TERMS],
    d2: [f64; TERMS],
}

/// `c_n = (−1)^n / (2n+m)!`.
const fn coefficient(n: usize, m: usize) -> f64 {
    let sign = if n % 2 == 0 { 1.0 } else { -1.0 };
    sign / factorial(2 * n + m)
}

const fn series(p: usize, m: usize) -> Series {
    let mut value = [0.0; TERMS];
    let mut d1 = [0.0; TERMS];
    let mut d2 = [0.0; TERMS];
    let mut n = 0;
    while n < TERMS {
        let c = coefficient(n, m);
        let c_next = coefficient(n + 1, m);
        value[n] = c;
        if p == 0 {
            // f = Σ c_n u^n;  f' = t Σ c_{n+1} 2(n+1) u^n;  f'' = Σ c_{n+1} 2(n+1)(2n+1) u^n.
            let k = 2.0 * (n as f64 + 1.0);
            d1[n] = c_next * k;
            d2[n] = c_next * k * (k - 1.0);
        } else {
            // f = t Σ c_n u^n;  f' = Σ c_n (2n+1) u^n;  f'' = t Σ c_{n+1} (2n+3)(2n+2) u^n.
            let k = 2.0 * n as f64 + 1.0;
            d1[n] = c * k;
            d2[n] = c_next * (k + 2.0) * (k + 1.0);
        }
        n += 1;
    }
    Series { value, d1, d2 }
}

const ONE_MINUS_COS_OVER_T2: Series = series(0, 2);
const T_MINUS_SIN_OVER_T2: Series = series(1, 3);

#[inline(always)]
fn horner(u: f64, c: &[f64; TERMS]) -> f64 {
    let mut acc = 0.0;
    let mut i = TERMS;
    while i > 0 {
        i -= 1;
        acc = acc * u + c[i];
    }
    acc
}

#[inline(always)]
fn even_series(t: f64, s: &Series) -> Jet {
    let u = t * t;
    Jet {
        value: horner(u, &s.value),
        d1: t * horner(u, &s.d1),
        d2: horner(u, &s.d2),
    }
}

#[inline(always)]
fn odd_series(t: f64, s: &Series) -> Jet {
    let u = t * t;
    Jet {
        value: t * horner(u, &s.value),
        d1: horner(u, &s.d1),
        d2: t * horner(u, &s.d2),
    }
}

/// `sin(t)/t` with derivatives, given `sin t` and `cos t` (so callers share one `sin_cos`).
#[inline(always)]
pub fn sin_over_t_sc(t: f64, sin_t: f64, cos_t: f64) -> Jet {
    if t.abs() < SERIES_SWITCH {
        // sin t / t = 1 − t·g with g = (t − sin t)/t²: g's series, which a segment's end point
        // and centre of mass at the same t share, so one series serves both. No cancellation:
        // t·g ≤ 1/6 here, and the derivatives' two terms have the same sign.
        let g = odd_series(t, &T_MINUS_SIN_OVER_T2);
        return Jet {
            value: 1.0 - t * g.value,
            d1: -(g.value + t * g.d1),
            d2: -(2.0 * g.d1 + t * g.d2),
        };
    }
    // t f = sin t  ⇒  f + t f' = cos t  ⇒  2 f' + t f'' = −sin t.
    let inv = 1.0 / t;
    let value = sin_t * inv;
    let d1 = (cos_t - value) * inv;
    let d2 = (-sin_t - 2.0 * d1) * inv;
    Jet { value, d1, d2 }
}

/// `(1 − cos t)/t²` with derivatives, given `sin t` and `cos t`.
#[inline(always)]
pub fn one_minus_cos_over_t2_sc(t: f64, sin_t: f64, cos_t: f64) -> Jet {
    if t.abs() < SERIES_SWITCH {
        return even_series(t, &ONE_MINUS_COS_OVER_T2);
    }
    // t² f = 1 − cos t  ⇒  2t f + t² f' = sin t  ⇒  2f + 4t f' + t² f'' = cos t.
    let inv = 1.0 / (t * t);
    let value = (1.0 - cos_t) * inv;
    let d1 = (sin_t - 2.0 * t * value) * inv;
    let d2 = (cos_t - 2.0 * value - 4.0 * t * d1) * inv;
    Jet { value, d1, d2 }
}

/// `(t − sin t)/t²` with derivatives, given `sin t` and `cos t`.
#[inline(always)]
pub fn t_minus_sin_over_t2_sc(t: f64, sin_t: f64, cos_t: f64) -> Jet {
    if t.abs() < SERIES_SWITCH {
        return odd_series(t, &T_MINUS_SIN_OVER_T2);
    }
    // t² f = t − sin t  ⇒  2t f + t² f' = 1 − cos t  ⇒  2f + 4t f' + t² f'' = sin t.
    let inv = 1.0 / (t * t);
    let value = (t - sin_t) * inv;
    let d1 = (1.0 - cos_t - 2.0 * t * value) * inv;
    let d2 = (sin_t - 2.0 * value - 4.0 * t * d1) * inv;
    Jet { value, d1, d2 }
}

/// `(1 − cos t)/t = t · (1 − cos t)/t²` with derivatives (product rule, so it inherits the
/// smoothness of [`one_minus_cos_over_t2_sc`]).
#[inline(always)]
pub fn one_minus_cos_over_t_sc(t: f64, sin_t: f64, cos_t: f64) -> Jet {
    let c = one_minus_cos_over_t2_sc(t, sin_t, cos_t);
    Jet {
        value: t * c.value,
        d1: c.value + t * c.d1,
        d2: 2.0 * c.d1 + t * c.d2,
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
    let (s, c) = sin_cos(t);
    sin_over_t_sc(t, s, c)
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
    let (s, c) = sin_cos(t);
    one_minus_cos_over_t2_sc(t, s, c)
}

/// `(t − sin t)/t²` and its first two derivatives.
#[inline]
pub fn t_minus_sin_over_t2(t: f64) -> Jet {
    let (s, c) = sin_cos(t);
    t_minus_sin_over_t2_sc(t, s, c)
}

/// `(1 − cos t)/t` and its first two derivatives.
#[inline]
pub fn one_minus_cos_over_t(t: f64) -> Jet {
    let (s, c) = sin_cos(t);
    one_minus_cos_over_t_sc(t, s, c)
}
