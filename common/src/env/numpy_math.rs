//! The few NumPy 2 scalar operations whose results differ from the obvious Rust expression.
//!
//! - `np.float64(x) ** 2` (a NumPy *scalar*) calls the C library's `pow(x, 2.0)`, which on glibc is
//!   not always the correctly rounded `x * x` (about 7 in 10 000 random arguments differ by one ulp),
//!   and `np.float32(u) ** 2` calls `powf`. LLVM rewrites `powf(x, 2.0)` into `x * x`, so the exponent
//!   goes through [`std::hint::black_box`] to keep the real library call. (Arrays, and `np.square`,
//!   do compute `x * x`.)
//! - `np.sin`/`np.cos` on `float32` use NumPy's own vectorised kernel (Cody-Waite reduction plus
//!   fused-multiply-add polynomials, `simd_sincos_f32` in `loops_trigonometric.dispatch.cpp`) on CPUs
//!   with FMA; its results are up to 1.49 ulp off and differ from `cosf`. On `float64` NumPy calls the
//!   C library, like Rust's `f64::sin`/`f64::cos`.
//! - `a % b` on floats is Python's floored remainder, not C's `fmod`.
//!
//! Every result here is therefore tied to the platform's libm the fixtures were generated with
//! (glibc on x86-64); the Gymnasium fixture tests check that.

use std::hint::black_box;

/// `np.float64(x) ** y` for a NumPy scalar: the C library's `pow`.
#[inline]
pub fn pow_f64(x: f64, y: f64) -> f64 {
    x.powf(black_box(y))
}

/// `np.float32(x) ** y` for a NumPy scalar: the C library's `powf`.
#[inline]
pub fn pow_f32(x: f32, y: f32) -> f32 {
    x.powf(black_box(y))
}

// Fast paths for `** 2`, exact under glibc's documented accuracy. glibc's `pow` is within 0.52 ulp
// of the true square (and `powf`, which works in double, much closer), so whenever the correctly
// rounded `x * x` is closer than 0.47 ulp to the true square, no other float is within 0.52 ulp and
// the library must return `x * x`. Only the ~6% of arguments near a rounding midpoint pay for the
// call. (Measured against glibc 2.36 over 500k arguments each: every `pow(x, 2) != x * x` case had the
// exact square 0.4937 ulp or more away from `x * x`; for `powf`, 0.4985 ulp or more.)

/// `np.float64(x) ** 2`, bit-identical to [`pow_f64`]`(x, 2.0)`.
#[inline]
pub fn square_f64(x: f64) -> f64 {
    let p = x * x;
    // The exact rounding error x² - p by Dekker's product (no FMA: without `target-feature=+fma`,
    // `mul_add` is a library call that costs as much as the fast path saves). Valid for |x| < 2^500.
    let c = 134_217_729.0 * x; // 2^27 + 1
    let hi = c - (c - x);
    let lo = x - hi;
    let err = ((hi * hi - p) + 2.0 * hi * lo) + lo * lo;
    let ulp = f64::from_bits(p.to_bits() & 0x7ff0_0000_0000_0000) * f64::EPSILON;
    if p.is_normal() && x.abs() < 1e150 && err.abs() < 0.47 * ulp {
        p
    } else {
        pow_f64(x, 2.0)
    }
}

/// `np.float32(x) ** 2`, bit-identical to [`pow_f32`]`(x, 2.0)`.
#[inline]
pub fn square_f32(x: f32) -> f32 {
    let exact = x as f64 * x as f64; // exact: 48 significant bits
    let p = exact as f32;
    let ulp = f32::from_bits(p.to_bits() & 0x7f80_0000) as f64 * f32::EPSILON as f64;
    if p.is_normal() && (exact - p as f64).abs() < 0.47 * ulp {
        p
    } else {
        pow_f32(x, 2.0)
    }
}

/// NumPy's (and Python's) floored `a % b`: `fmod`, moved onto the sign of `b`.
#[inline]
pub fn remainder(a: f64, b: f64) -> f64 {
    let m = a % b;
    if b == 0.0 {
        m
    } else if m != 0.0 {
        if (b < 0.0) != (m < 0.0) { m + b } else { m }
    } else {
        0.0f64.copysign(b)
    }
}

const TWO_OVER_PI: f32 = f32::from_bits(0x3f22_f983); // 0x1.45f306p-1
const CODYW_PIO2_HIGH: f32 = f32::from_bits(0xbfc9_0fd8); // -0x1.921fb0p+00
const CODYW_PIO2_MED: f32 = f32::from_bits(0xb4a8_885a); // -0x1.5110b4p-22
const CODYW_PIO2_LOW: f32 = f32::from_bits(0xa7c2_34c4); // -0x1.846988p-48
const RINT_CVT_MAGIC: f32 = f32::from_bits(0x4b40_0000); // 0x1.8p+23

/// `simd_cosine_poly_f32`: cos on [-pi/4, pi/4] as a polynomial in x².
#[inline]
fn cosine_poly(x2: f32) -> f32 {
    let r = f32::from_bits(0x37cc_730b).mul_add(x2, f32::from_bits(0xbab6_036e)); // 0x1.98e616p-16, -0x1.6c06dcp-10
    let r = r.mul_add(x2, f32::from_bits(0x3d2a_aa9e)); // 0x1.55553cp-05
    let r = r.mul_add(x2, -0.5);
    r.mul_add(x2, 1.0)
}

/// `simd_sine_poly_f32`: sin on [-pi/4, pi/4].
#[inline]
fn sine_poly(x: f32, x2: f32) -> f32 {
    let r = f32::from_bits(0x363e_9dde).mul_add(x2, f32::from_bits(0xb950_35dd)); // 0x1.7d3bbcp-19, -0x1.a06bbap-13
    let r = r.mul_add(x2, f32::from_bits(0x3c08_88cd)); // 0x1.11119ap-07
    let r = r.mul_add(x2, f32::from_bits(0xbe2a_aaab)); // -0x1.555556p-03
    let r = r.mul_add(x2, 0.0);
    r.mul_add(x, x)
}

/// One lane of NumPy's `simd_sincos_f32`.
#[inline]
fn sincos_f32(x: f32, cos: bool) -> f32 {
    if x.is_nan() {
        return f32::NAN;
    }
    // 71476.0625f and 117435.992f, NumPy's Cody-Waite limits for cos and sin.
    let max_cody = f32::from_bits(if cos { 0x478b_9a08 } else { 0x47e5_5dff });
    if x.abs() > max_cody {
        // NumPy falls back to the C library where Cody-Waite reduction would cancel.
        return if cos { x.cos() } else { x.sin() };
    }
    let quadrant = x * TWO_OVER_PI + RINT_CVT_MAGIC - RINT_CVT_MAGIC;
    let mut r = quadrant.mul_add(CODYW_PIO2_HIGH, x);
    r = quadrant.mul_add(CODYW_PIO2_MED, r);
    r = quadrant.mul_add(CODYW_PIO2_LOW, r);
    let r2 = r * r;
    let mut q = quadrant as i32;
    if cos {
        q += 1;
    }
    let v = if q & 1 == 0 {
        sine_poly(r, r2)
    } else {
        cosine_poly(r2)
    };
    if q & 2 == 2 { 0.0 - v } else { v }
}

/// `np.cos` on a `float32`.
#[inline]
pub fn cos_f32(x: f32) -> f32 {
    sincos_f32(x, true)
}

/// `np.sin` on a `float32`.
#[inline]
pub fn sin_f32(x: f32) -> f32 {
    sincos_f32(x, false)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn remainder_is_floored_like_python() {
        assert_eq!(remainder(-1.0, 3.0), 2.0);
        assert_eq!(remainder(1.0, -3.0), -2.0);
        assert_eq!(remainder(7.5, 2.0), 1.5);
        assert_eq!(remainder(-6.0, 3.0).to_bits(), 0.0f64.to_bits());
    }

    #[test]
    fn float32_trig_matches_numpy_samples() {
        // (x, np.cos(x), np.sin(x)) as float32 bits, printed by NumPy 2.4.6 on an AVX-512 CPU; the first
        // ones chosen where NumPy's kernel differs from the correctly rounded value.
        let cases: &[(u32, u32, u32)] = &[
            (0x3da80b7f, 0x3f7f2382, 0x3da7db3d),
            (0xbd947bd3, 0x3f7f53d4, 0xbd945a88),
            (0xbdaff3ba, 0x3f7f0e48, 0xbdafbc55),
            (0xbdba80b5, 0x3f7ef071, 0xbdba3ebe),
            (0x3dc38739, 0x3f7ed58c, 0x3dc33b37),
            (0xbd6651bd, 0x3f7f986b, 0xbd6632ac),
            (0xc0ea43aa, 0x3f0220a4, 0xbf5c75e4),
            (0xc115c5d4, 0xbf7f79e9, 0xbd82f11c),
            (0x3f94562e, 0x3eccfcca, 0x3f6a9642),
            (0x4116d937, 0xbf7fffa7, 0xbb55304d),
            (0xc108aff5, 0xbf22c05b, 0xbf459b0b),
            (0xc018193e, 0xbf38aa27, 0xbf314c90),
            (0xc70c612e, 0xbf607fa1, 0x3ef60f67),
            (0x46b42589, 0x3f5dd7d6, 0xbeff8325),
            (0xc76951fe, 0xbee427a7, 0xbf652d72),
            (0x3b48e00d, 0x3f7fffb1, 0x3b48dff8),
            // Signed zeros, tiny and subnormal inputs, multiples of pi/2, the Cody-Waite limits
            // (71476.0625 for cos, 117435.992 for sin) and beyond them, where NumPy calls the C library.
            (0x00000000, 0x3f800000, 0x00000000),
            (0x80000000, 0x3f800000, 0x80000000),
            (0x0da24260, 0x3f800000, 0x0da24260),
            (0x806ce3ee, 0x3f800000, 0x806ce3ee),
            (0x3fc90fdb, 0xb33bbd2e, 0x3f800000),
            (0x40490fdb, 0xbf800000, 0xb3bbbd2e),
            (0xc0490fdb, 0xbf800000, 0x33bbbd2e),
            (0x42c80000, 0x3f5cc0ee, 0xbf01a12e),
            (0x478b9a08, 0x3def8fc6, 0xbf7e3e19),
            (0x478b9a09, 0x3dff71be, 0xbf7e0039),
            (0x47e55dff, 0xbf7e3e64, 0xbdef7be3),
            (0x47e55e00, 0xbf7e0089, 0xbdff5de0),
            (0x48927c00, 0xbf7e874f, 0x3ddb4430),
            (0x501502f9, 0x3f5f84c5, 0xbef99a64),
            (0xd01502f9, 0x3f5f84c5, 0x3ef99a64),
            (0xbd2f78b5, 0x3f7fc3df, 0xbd2f6af8),
        ];
        for &(x, c, s) in cases {
            let x = f32::from_bits(x);
            assert_eq!(cos_f32(x).to_bits(), c, "cos({x})");
            assert_eq!(sin_f32(x).to_bits(), s, "sin({x})");
        }
    }

    #[test]
    fn squares_match_the_library_pow() {
        // A deterministic sweep over many magnitudes, including the arguments near rounding midpoints
        // where glibc's pow(x, 2) and x * x differ.
        let mut s = 0x2545_f491_4f6c_dd1du64;
        let mut differ = 0;
        for i in 0..400_000 {
            s ^= s << 13;
            s ^= s >> 7;
            s ^= s << 17;
            let x = f64::from_bits((s >> 12) | 0x3ff0_0000_0000_0000) * 2f64.powi((i % 60) - 30);
            let x = if i % 2 == 0 { x } else { -x };
            assert_eq!(square_f64(x).to_bits(), pow_f64(x, 2.0).to_bits(), "{x:e}");
            differ += (pow_f64(x, 2.0) != x * x) as usize;
            let u = x as f32;
            assert_eq!(square_f32(u).to_bits(), pow_f32(u, 2.0).to_bits(), "{u:e}");
        }
        assert!(
            differ > 50,
            "the sweep should include arguments where pow(x, 2) != x * x ({differ})"
        );
        for x in [
            0.0,
            -0.0,
            1e-200,
            1e200,
            f64::MIN_POSITIVE,
            5e-324,
            f64::INFINITY,
            f64::NAN,
        ] {
            assert_eq!(square_f64(x).to_bits(), pow_f64(x, 2.0).to_bits(), "{x:e}");
            let u = x as f32;
            assert_eq!(square_f32(u).to_bits(), pow_f32(u, 2.0).to_bits(), "{u:e}");
        }
    }

    #[test]
    fn pow_is_the_library_call() {
        // glibc's pow(x, 2) is not x*x for this argument (found by comparing NumPy with Python's x*x).
        let x = f64::from_bits(0x401c_e64d_ce37_5c0c); // 0x1.ce64dce375c0cp+2
        assert_eq!(pow_f64(x, 2.0).to_bits(), 0x404a_1981_a812_6a7b);
        assert_eq!((x * x).to_bits(), 0x404a_1981_a812_6a7c);
    }
}
