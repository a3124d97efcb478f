//! Elementary functions that work with and without `std`.
//!
//! With `std` the platform's libm (through the inherent `f64` methods) is used for most; without
//! it the pure-Rust `libm` crate. `sin_cos`, the controller's most frequent call, is the `libm`
//! crate's in both builds. Everything else in the crate calls these, never `f64::sin` directly,
//! so that the `no_std` build stays a build of the same code.

/// `(sin x, cos x)`, with and without `std` from the `libm` crate (fdlibm, < 1 ulp): the host
/// and a firmware build compute the same bits, and it measured 5–10% faster per controller
/// update than the platform's `sincos` on the benchmark machine (inlined, no PLT call).
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    libm::sincos(x)
}

/// Square root.
#[inline]
pub fn sqrt(x: f64) -> f64 {
    #[cfg(feature = "std")]
    {
        x.sqrt()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::sqrt(x)
    }
}

/// Natural logarithm.
#[inline]
pub fn ln(x: f64) -> f64 {
    #[cfg(feature = "std")]
    {
        x.ln()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::log(x)
    }
}

/// `hypot(x, y)` without overflow.
#[inline]
pub fn hypot(x: f64, y: f64) -> f64 {
    #[cfg(feature = "std")]
    {
        x.hypot(y)
    }
    #[cfg(not(feature = "std"))]
    {
        libm::hypot(x, y)
    }
}

/// `e^x`.
#[inline]
pub fn exp(x: f64) -> f64 {
    #[cfg(feature = "std")]
    {
        x.exp()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::exp(x)
    }
}
