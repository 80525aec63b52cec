//! Scalar maths that works with `std` or, on `no_std` targets, with `libm`.

#[cfg(not(any(feature = "std", feature = "libm")))]
compile_error!(
    "rmp-model needs either the `std` or the `libm` feature for its floating-point maths"
);

macro_rules! unary {
    ($($name:ident),*) => {$(
        #[inline(always)]
        pub(crate) fn $name(x: f64) -> f64 {
            #[cfg(feature = "std")]
            {
                x.$name()
            }
            #[cfg(not(feature = "std"))]
            {
                libm::$name(x)
            }
        }
    )*};
}

unary!(sin, cos, sqrt, tanh, asin);

/// `(sin x, cos x)` in one call.
#[inline(always)]
pub(crate) fn sin_cos(x: f64) -> (f64, f64) {
    #[cfg(feature = "std")]
    {
        x.sin_cos()
    }
    #[cfg(not(feature = "std"))]
    {
        libm::sincos(x)
    }
}

/// Two-argument arctangent.
#[inline(always)]
pub(crate) fn atan2(y: f64, x: f64) -> f64 {
    #[cfg(feature = "std")]
    {
        y.atan2(x)
    }
    #[cfg(not(feature = "std"))]
    {
        libm::atan2(y, x)
    }
}

/// Euclidean remainder, result in `[0, m)` for `m > 0`.
#[inline(always)]
pub(crate) fn rem_euclid(x: f64, m: f64) -> f64 {
    let r = x % m;
    if r < 0.0 { r + m } else { r }
}

/// `sin(u)/u`, accurate near `u = 0` (used by the exact arc integration).
#[inline]
pub(crate) fn sinc(u: f64) -> f64 {
    if u.abs() < 1e-4 {
        let u2 = u * u;
        1.0 - u2 / 6.0 + u2 * u2 / 120.0
    } else {
        sin(u) / u
    }
}

/// Wraps an angle to `(-π, π]`.
#[inline]
pub(crate) fn wrap_angle(a: f64) -> f64 {
    use core::f64::consts::{PI, TAU};
    let w = rem_euclid(a + PI, TAU) - PI;
    if w <= -PI { w + TAU } else { w }
}
