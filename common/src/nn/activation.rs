//! The nonlinearities, in place over a batch. libm's `tanhf`/`expm1f` are scalar calls that cost more than
//! the matrix products of a small MLP (measured: 0.59 ms per tanh layer at batch 512), so both use
//! branch-free approximations that the compiler vectorises. Their error against f64 is tested below.

use super::{Activation, simd};

/// Applies `act` to every value of `x`.
pub(crate) fn forward(act: Activation, x: &mut [f32]) {
    if simd::has_fma() {
        simd::dispatch(
            #[inline(always)]
            || apply::<true>(act, x),
        )
    } else {
        simd::dispatch(
            #[inline(always)]
            || apply::<false>(act, x),
        )
    }
}

/// [`forward`]'s loop, for callers already compiled for a vector unit (the AVX-512 GEMM's store, with
/// `FMA`). `FMA`: the approximations' polynomial steps as fused multiply-adds (a third fewer
/// instructions for ELU; the results differ from the unfused ones by rounding only); only where the CPU
/// has FMA, since otherwise each is a libm call.
#[inline(always)]
pub(crate) fn apply<const FMA: bool>(act: Activation, x: &mut [f32]) {
    match act {
        Activation::Tanh => x.iter_mut().for_each(|v| *v = tanh::<FMA>(*v)),
        Activation::Relu => x.iter_mut().for_each(|v| *v = v.max(0.0)),
        Activation::Elu => x.iter_mut().for_each(|v| {
            let e = expm1::<FMA>(v.min(0.0));
            *v = if *v > 0.0 { *v } else { e };
        }),
    }
}

/// `a · b + c`, fused (one rounding) with `FMA`.
#[inline(always)]
fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
    if FMA { a.mul_add(b, c) } else { a * b + c }
}

/// Turns `dy` (gradient w.r.t. the outputs `y`) into the gradient w.r.t. the inputs. All three
/// derivatives are functions of the output, so the input need not be kept.
pub(crate) fn backward(act: Activation, y: &[f32], dy: &mut [f32]) {
    simd::dispatch(
        #[inline(always)]
        || {
            let pairs = dy.iter_mut().zip(y);
            match act {
                Activation::Tanh => pairs.for_each(|(d, &y)| *d *= 1.0 - y * y),
                Activation::Relu => pairs.for_each(|(d, &y)| *d = if y > 0.0 { *d } else { 0.0 }),
                // ELU: y' = 1 for x > 0, e^x = y + 1 otherwise.
                Activation::Elu => pairs.for_each(|(d, &y)| *d *= if y > 0.0 { 1.0 } else { y + 1.0 }),
            }
        },
    )
}

/// tanh as Eigen's rational approximation (odd degree-13 over even degree-6 polynomial), clamped to
/// [-9, 9] where f32 tanh is ±1. Absolute error below 1e-6 (tested).
#[inline(always)]
#[allow(clippy::excessive_precision)] // Eigen's coefficients, as published
pub(crate) fn tanh<const FMA: bool>(x: f32) -> f32 {
    let x = x.clamp(-9.0, 9.0);
    let x2 = x * x;
    let mut p = madd::<FMA>(x2, -2.760_768_5e-16, 2.000_187_9e-13);
    p = madd::<FMA>(x2, p, -8.604_671_5e-11);
    p = madd::<FMA>(x2, p, 5.122_297e-8);
    p = madd::<FMA>(x2, p, 1.485_722_4e-5);
    p = madd::<FMA>(x2, p, 6.372_619_3e-4);
    p = madd::<FMA>(x2, p, 4.893_524_6e-3);
    let p = x * p;
    let mut q = madd::<FMA>(x2, 1.198_258_4e-6, 1.185_347_1e-4);
    q = madd::<FMA>(x2, q, 2.268_434_7e-3);
    q = madd::<FMA>(x2, q, 4.893_525e-3);
    (p / q).clamp(-1.0, 1.0)
}

/// `e^x - 1` for `x <= 0` (ELU's negative side): Cephes' `expf` polynomial after range reduction
/// `x = k ln2 + r`, written as `2^k (e^r - 1) + (2^k - 1)` so that it stays accurate near 0.
/// Absolute error below 2e-7 (tested).
#[inline(always)]
pub(crate) fn expm1<const FMA: bool>(x: f32) -> f32 {
    const ROUND: f32 = 12_582_912.0; // 1.5 * 2^23: adding and subtracting it rounds to an integer
    let x = x.clamp(-87.0, 0.0);
    let k = madd::<FMA>(x, std::f32::consts::LOG2_E, ROUND) - ROUND;
    let r = madd::<FMA>(k, 2.121_944_4e-4, madd::<FMA>(k, -0.693_359_4, x)); // x - k ln2
    let mut p = 1.987_569_1e-4_f32;
    p = madd::<FMA>(p, r, 1.398_2e-3);
    p = madd::<FMA>(p, r, 8.333_452e-3);
    p = madd::<FMA>(p, r, 4.166_579_6e-2);
    p = madd::<FMA>(p, r, 0.166_666_65);
    p = madd::<FMA>(p, r, 0.5);
    let em1 = madd::<FMA>(p * r, r, r); // e^r - 1
    // 2^k from the exponent bits. `k as i32` would not vectorise (Rust's saturating float-to-int cast
    // compiles to scalar code); the integer k + 127 (in 1..=127) sits in the low mantissa bits of
    // k + 127 + ROUND instead.
    let two_k = f32::from_bits(((k + 127.0 + ROUND).to_bits() - ROUND.to_bits()) << 23);
    madd::<FMA>(two_k, em1, two_k - 1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tanh_error_is_below_1e6() {
        // Both variants (the FMA one is what AVX-512 and AVX2 machines run).
        for tanh in [tanh::<false>, tanh::<true>] {
            let mut worst = 0.0f64;
            for i in -200_000..=200_000 {
                let x = i as f32 * 1e-4; // [-20, 20]
                worst = worst.max((tanh(x) as f64 - (x as f64).tanh()).abs());
            }
            assert!(worst < 1e-6, "max |tanh error| = {worst:e}");
            assert_eq!(tanh(100.0), 1.0);
            assert_eq!(tanh(-100.0), -1.0);
        }
    }

    #[test]
    fn expm1_error_is_below_2e7() {
        for expm1 in [expm1::<false>, expm1::<true>] {
            let mut worst = 0.0f64;
            for i in 0..=400_000 {
                let x = -(i as f32) * 2.5e-4; // [-100, 0]
                let exact = (x as f64).exp_m1();
                worst = worst.max((expm1(x) as f64 - exact).abs());
            }
            assert!(worst < 2e-7, "max |expm1 error| = {worst:e}");
            // Near zero the relative error matters for ELU's slope: e^x - 1 ≈ x.
            assert!((expm1(-1e-6) as f64 / -1e-6 - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn elu_and_relu_values() {
        let mut x = [-1.0, 0.0, 2.0];
        forward(Activation::Elu, &mut x);
        assert!((x[0] - (-1.0f32).exp_m1()).abs() < 1e-7 && x[1] == 0.0 && x[2] == 2.0);
        let mut x = [-1.0, 0.5];
        forward(Activation::Relu, &mut x);
        assert_eq!(x, [0.0, 0.5]);
    }
}
