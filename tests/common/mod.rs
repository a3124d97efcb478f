//! Independent numerical tools for the integration tests: finite differences, Simpson's rule,
//! kinematics by integrating the tangent angle, and a deterministic random source. None of
//! these use the crate's closed-form PCC formulas.
#![allow(dead_code)]

use nalgebra::{Matrix2, Vector2};

/// A small deterministic generator (xorshift64*), so tests need no extra crates.
pub struct Rng(u64);

impl Rng {
    pub fn new(seed: u64) -> Self {
        Self(seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1)
    }
    pub fn uniform(&mut self) -> f64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        let x = self.0.wrapping_mul(0x2545_F491_4F6C_DD1D);
        (x >> 11) as f64 / (1u64 << 53) as f64
    }
    pub fn range(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * self.uniform()
    }
}

/// Composite Simpson's rule with `n` (even) intervals.
pub fn simpson<F: Fn(f64) -> f64>(f: F, a: f64, b: f64, n: usize) -> f64 {
    assert!(n % 2 == 0);
    let h = (b - a) / n as f64;
    let mut s = f(a) + f(b);
    for k in 1..n {
        let w = if k % 2 == 1 { 4.0 } else { 2.0 };
        s += w * f(a + k as f64 * h);
    }
    s * h / 3.0
}

/// Simpson's rule for vector integrands.
pub fn simpson2<F: Fn(f64) -> Vector2<f64>>(f: F, a: f64, b: f64, n: usize) -> Vector2<f64> {
    Vector2::new(simpson(|x| f(x).x, a, b, n), simpson(|x| f(x).y, a, b, n))
}

/// Tangent angle from +y toward +x at arclength `s` (DESIGN.md §2).
pub fn tangent_angle(l: &[f64; 2], q: &Vector2<f64>, s: f64) -> f64 {
    if s <= l[0] {
        q[0] * s
    } else {
        q[0] * l[0] + q[1] * (s - l[0])
    }
}

/// Backbone point by integrating the unit tangent `[sin φ, cos φ]` from the base, piecewise so
/// that each piece has a smooth integrand.
pub fn point_by_integration(l: &[f64; 2], q: &Vector2<f64>, s: f64) -> Vector2<f64> {
    let n = 2000;
    let t = |u: f64| {
        let phi = tangent_angle(l, q, u);
        Vector2::new(phi.sin(), phi.cos())
    };
    if s <= l[0] {
        simpson2(t, 0.0, s, n)
    } else {
        simpson2(t, 0.0, l[0], n) + simpson2(t, l[0], s, n)
    }
}

/// Central-difference Jacobian of a map R² → R².
pub fn fd_jacobian<F: Fn(&Vector2<f64>) -> Vector2<f64>>(
    f: F,
    q: &Vector2<f64>,
    h: f64,
) -> Matrix2<f64> {
    let mut j = Matrix2::zeros();
    for k in 0..2 {
        let mut e = Vector2::zeros();
        e[k] = h;
        j.set_column(k, &((f(&(q + e)) - f(&(q - e))) / (2.0 * h)));
    }
    j
}

/// Central-difference derivative of a matrix-valued function along direction `k`.
pub fn fd_matrix<F: Fn(&Vector2<f64>) -> Matrix2<f64>>(
    f: F,
    q: &Vector2<f64>,
    k: usize,
    h: f64,
) -> Matrix2<f64> {
    let mut e = Vector2::zeros();
    e[k] = h;
    (f(&(q + e)) - f(&(q - e))) / (2.0 * h)
}

/// Relative difference `|a − b| / max(|a|, |b|, floor)` in the Frobenius norm.
pub fn rel(a: &Matrix2<f64>, b: &Matrix2<f64>, floor: f64) -> f64 {
    (a - b).norm() / a.norm().max(b.norm()).max(floor)
}

/// Random configurations covering both bending directions, near-zero curvature and the
/// Taylor/closed-form switch of the kernels (`|q L| = 1`).
pub fn configurations(l: &[f64; 2], n: usize, seed: u64) -> Vec<Vector2<f64>> {
    let mut rng = Rng::new(seed);
    let mut out = vec![
        Vector2::zeros(),
        Vector2::new(1e-9, -1e-9),
        Vector2::new(1.0 / l[0], 1.0 / l[1]),
        Vector2::new(-1.0 / l[0] * (1.0 + 1e-9), 1.0 / l[1] * (1.0 - 1e-9)),
        Vector2::new(2.0 / l[0], -2.5 / l[1]),
    ];
    for _ in 0..n {
        out.push(Vector2::new(
            rng.range(-2.5, 2.5) / l[0],
            rng.range(-2.5, 2.5) / l[1],
        ));
    }
    out
}
