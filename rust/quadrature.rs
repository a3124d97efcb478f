//! Gauss–Legendre quadrature rules computed at compile time (no tables to mistype).
//!
//! The drag integral `∫ J_sᵀ J_s ds` (DESIGN.md §5) has an entire integrand on each segment, so
//! Gauss–Legendre converges geometrically; the rule is a `const`, built by Newton's method on
//! the Legendre polynomial in a `const fn`.

/// An `N`-point Gauss–Legendre rule on `[-1, 1]`.
#[derive(Clone, Copy, Debug)]
pub struct GaussLegendre<const N: usize> {
    /// Nodes in increasing order.
    pub nodes: [f64; N],
    /// Weights (sum to 2).
    pub weights: [f64; N],
}

const fn abs(x: f64) -> f64 {
    if x < 0.0 {
        -x
    } else {
        x
    }
}

/// `cos x` for `0 ≤ x ≤ π` by its Taylor series (only used for Newton's starting points).
const fn cos_const(x: f64) -> f64 {
    let u = x * x;
    let mut term = 1.0;
    let mut sum = 1.0;
    let mut k = 1;
    while k < 30 {
        term *= -u / ((2 * k - 1) as f64 * (2 * k) as f64);
        sum += term;
        k += 1;
    }
    sum
}

/// `(P_n(x), P_n'(x))` by the three-term recurrence.
const fn legendre(n: usize, x: f64) -> (f64, f64) {
    let mut p0 = 1.0;
    let mut p1 = x;
    let mut k = 2;
    while k <= n {
        let kf = k as f64;
        let p2 = ((2.0 * kf - 1.0) * x * p1 - (kf - 1.0) * p0) / kf;
        p0 = p1;
        p1 = p2;
        k += 1;
    }
    if n == 0 {
        return (1.0, 0.0);
    }
    let dp = n as f64 * (x * p1 - p0) / (x * x - 1.0);
    (p1, dp)
}

/// Builds the `N`-point rule (`N ≥ 1`).
pub const fn gauss_legendre<const N: usize>() -> GaussLegendre<N> {
    let mut nodes = [0.0; N];
    let mut weights = [0.0; N];
    let pi = core::f64::consts::PI;
    let mut i = 0;
    while i < N.div_ceil(2) {
        // Tricomi's initial guess for the i-th largest root.
        let mut x = cos_const(pi * (i as f64 + 0.75) / (N as f64 + 0.5));
        let mut iter = 0;
        while iter < 100 {
            let (p, dp) = legendre(N, x);
            let dx = p / dp;
            x -= dx;
            iter += 1;
            if abs(dx) < 1e-17 {
                break;
            }
        }
        let (_, dp) = legendre(N, x);
        let w = 2.0 / ((1.0 - x * x) * dp * dp);
        nodes[N - 1 - i] = x;
        nodes[i] = -x;
        weights[N - 1 - i] = w;
        weights[i] = w;
        i += 1;
    }
    if N % 2 == 1 {
        nodes[N / 2] = 0.0;
    }
    GaussLegendre { nodes, weights }
}

impl<const N: usize> GaussLegendre<N> {
    /// `∫_a^b f` with this rule.
    ///
    /// # Example
    /// ```
    /// use approx::assert_relative_eq;
    /// const RULE: cilia::quadrature::GaussLegendre<5> = cilia::quadrature::gauss_legendre();
    /// // Exact for polynomials of degree ≤ 2N − 1 = 9.
    /// assert_relative_eq!(RULE.integrate(0.0, 2.0, |x| x.powi(9)), 102.4, max_relative = 1e-14);
    /// ```
    #[inline]
    pub fn integrate<F: FnMut(f64) -> f64>(&self, a: f64, b: f64, mut f: F) -> f64 {
        let half = 0.5 * (b - a);
        let mid = 0.5 * (a + b);
        let mut sum = 0.0;
        for k in 0..N {
            sum += self.weights[k] * f(mid + half * self.nodes[k]);
        }
        sum * half
    }
}
