//! Runs the elementwise loops (activations, Adam, bias and layout copies, dot products) compiled for the
//! widest vector unit the CPU has. The crate is built for baseline x86-64 (SSE2), which made the tanh of
//! a 512x64 layer cost as much as its matrix product; `matrixmultiply` does the same runtime detection for
//! the GEMMs. Without fast-math, vectorising changes no result: the same operations run in the same order.

/// Calls `f` inside a function compiled with AVX-512 (or AVX2 + FMA) enabled when the CPU has it, so that
/// `f`, inlined there, is vectorised for it. Mark `f` `#[inline(always)]`.
#[inline(always)]
pub(crate) fn dispatch<R>(f: impl FnOnce() -> R) -> R {
    #[cfg(target_arch = "x86_64")]
    {
        if has_avx512() {
            // SAFETY: the CPU has AVX-512F, AVX2 and FMA, every feature `avx512` enables (`has_avx512`).
            return unsafe { avx512(f) };
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma") {
            // SAFETY: the CPU has AVX2 and FMA (checked just above).
            return unsafe { avx2(f) };
        }
    }
    f()
}

/// Whether the CPU has every feature [`avx512`] is compiled with. AVX-512F does not imply the other two
/// by definition (every CPU shipped with it has them), so each is detected.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
fn has_avx512() -> bool {
    std::arch::is_x86_feature_detected!("avx512f")
        && std::arch::is_x86_feature_detected!("avx2")
        && std::arch::is_x86_feature_detected!("fma")
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
unsafe fn avx512<R>(f: impl FnOnce() -> R) -> R {
    f()
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn avx2<R>(f: impl FnOnce() -> R) -> R {
    f()
}

/// Whether [`dispatch`] runs `f` compiled with FMA (AVX-512, or AVX2 + FMA): then `f32::mul_add` is one
/// instruction, otherwise a libm call.
pub(crate) fn has_fma() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        has_avx512()
            || std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}
