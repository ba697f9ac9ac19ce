//! Matrix products over flat slices with explicit strides, so transposes in the backward pass are free.
//! Large products go to `matrixmultiply::sgemm` (what nalgebra's dynamic `gemm` calls); tiny batches use a
//! plain matrix-vector loop, because `sgemm` repacks the whole weight matrix on every call. With AVX-512,
//! dense layers at batches 8–96 run feature-major on [`linear_fm`] (the workspace chains them, see
//! [`feature_major`]).

use super::{Activation, gather_gemm, simd};

/// A read-only strided matrix view: element `(i, j)` is `data[i * rs + j * cs]`.
#[derive(Clone, Copy)]
pub(crate) struct Mat<'a> {
    pub data: &'a [f32],
    pub rs: usize,
    pub cs: usize,
}

impl<'a> Mat<'a> {
    /// Row-major with `cols` columns.
    pub fn rows(data: &'a [f32], cols: usize) -> Self {
        Mat {
            data,
            rs: cols,
            cs: 1,
        }
    }
    /// The transpose of a row-major matrix with `cols` columns.
    pub fn rows_t(data: &'a [f32], cols: usize) -> Self {
        Mat {
            data,
            rs: 1,
            cs: cols,
        }
    }
    fn fits(&self, r: usize, c: usize) -> bool {
        r == 0 || c == 0 || (r - 1) * self.rs + (c - 1) * self.cs < self.data.len()
    }
}

/// `c (m×n, row-major, row stride ldc) = alpha · a (m×k) · b (k×n) + beta · c`.
/// With `beta == 0`, `c` is overwritten and need not be initialised.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm(
    m: usize,
    k: usize,
    n: usize,
    alpha: f32,
    a: Mat,
    b: Mat,
    beta: f32,
    c: &mut [f32],
    ldc: usize,
) {
    assert!(a.fits(m, k) && b.fits(k, n), "gemm operand out of bounds");
    assert!(
        m == 0 || n == 0 || (m - 1) * ldc + n <= c.len(),
        "gemm output out of bounds"
    );
    if m == 0 || n == 0 {
        return;
    }
    // SAFETY: every index the kernel touches, (i*rs + j*cs) for i < rows, j < cols, was bounds-checked
    // above, and `c` is borrowed mutably so it cannot alias `a` or `b`.
    unsafe {
        matrixmultiply::sgemm(
            m,
            k,
            n,
            alpha,
            a.data.as_ptr(),
            a.rs as isize,
            a.cs as isize,
            b.data.as_ptr(),
            b.rs as isize,
            b.cs as isize,
            beta,
            c.as_mut_ptr(),
            ldc as isize,
            1,
        );
    }
}

/// Dot product with 32 independent accumulator lanes (two AVX-512 or four AVX2 registers), so that it is
/// limited by loads, not by the latency of one chain of adds; then 8 lanes, then scalar, for the tails.
#[inline(always)]
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut wide = [0.0f32; 32];
    let (a32, b32) = (a.chunks_exact(32), b.chunks_exact(32));
    let (a_rest, b_rest) = (a32.remainder(), b32.remainder());
    for (x, y) in a32.zip(b32) {
        for l in 0..32 {
            wide[l] += x[l] * y[l];
        }
    }
    let mut acc = [0.0f32; 8];
    for l in 0..8 {
        acc[l] = (wide[l] + wide[l + 8]) + (wide[l + 16] + wide[l + 24]);
    }
    let (a8, b8) = (a_rest.chunks_exact(8), b_rest.chunks_exact(8));
    let (a_tail, b_tail) = (a8.remainder(), b8.remainder());
    for (x, y) in a8.zip(b8) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (x, y) in a_tail.iter().zip(b_tail) {
        s += x * y;
    }
    s
}

/// Batches up to this size use the matrix-vector path: `sgemm` would repack the whole weight matrix for a
/// handful of rows (for the Nature CNN's 9216x512 layer, on every actor step). Each weight row is read once
/// and multiplied with all the batch's rows while it is in registers.
pub(crate) const SMALL_BATCH: usize = 4;
/// With AVX-512 the matrix-vector path, blocked for L1, beats the GEMM up to batch 8 (the Nature CNN's
/// 9216x512 layer at batch 8: 1.6 ms against 3.0 ms CPU time).
const GEMV_BATCH_AVX512: usize = 8;
/// Layers with at most this many outputs (policy and value heads) use dot products and row updates too:
/// a GEMM panel would be mostly padding.
pub(crate) const SMALL_OUT: usize = 4;

/// Inputs per block of [`linear_fm`]: long enough runs of each weight row for the prefetchers (256:
/// 6.4 ms, 1024: 5.4 ms, 4096: 6.5 ms CPU time for the Nature CNN's 9216x512 layer at batch 64), short
/// enough that the block of `xᵀ` (1024 × 64) stays in L2.
const FM_KC: usize = 1024;

/// From this batch on, [`linear_fm`] beats the AVX-512 matrix-vector path on the Nature CNN's
/// 9216x512 layer (batch 8: 1.51 against 1.69 ms CPU time; batch 5: 1.58 against 1.38 ms).
const FM_MIN_BATCH: usize = 8;

/// Up to this batch (two column tiles of the kernel, which then reads each weight row once per block),
/// [`linear_fm`] beats `sgemm` on the 9216x512 layer (batch 96: 7.0 against 9.1 ms, 128: 10.7 against
/// 12.0 ms); at batch 256 it loses (37 against 23 ms: the weights are re-read per column tile).
const FM_MAX_BATCH: usize = 96;

/// Below batch 16, layers with fewer weights than this keep the matrix-vector path: a batch of 8 fills
/// half of each vector, and the kernel's tile is then bound by its loads. Per layer forward pass at
/// batch 8 (µs, thread CPU, best of 3): 128x128 4.97 on that path against 6.55 feature-major, 32x128
/// 2.15 against 2.53, the grid CNN's 2000x5 head 4.19 against 4.04; the Nature CNN's 9216x512 layer
/// 1.69 against 1.51 ms. (The tanh MLP's 8x64 and 64x64 layers were faster feature-major, 3.6 against
/// 2.8 µs per inference, but the ELU MLP's slower, 7.1–7.2 against 8.0.)
const FM_SMALL_BATCH_MIN_WEIGHTS: usize = 1 << 16;

/// Whether a dense layer `inp → out` at `batch` runs feature-major on [`linear_fm`] (AVX-512 only),
/// given whether its input already is (`input_fm`: then always, heads included, since the input need
/// not be transposed). `sgemm` packs both operands on every call (the Nature CNN's 9216x512 layer:
/// 19 MB of weights per call; for the benchmark's small MLPs packing and call overhead were most of the
/// time); heads of at most [`SMALL_OUT`] outputs over a sample-major input keep their dot products.
pub(crate) fn feature_major(batch: usize, inp: usize, out: usize, input_fm: bool) -> bool {
    (FM_MIN_BATCH..=FM_MAX_BATCH).contains(&batch)
        && gather_gemm::available()
        && (input_fm || out > SMALL_OUT && (batch >= 16 || inp * out >= FM_SMALL_BATCH_MIN_WEIGHTS))
}

/// Extra floats a scratch buffer needs for [`aligned`].
pub(crate) const ALIGN_SLACK: usize = 15;

/// `n` values of `buf` starting on a 64-byte boundary (a cache line): vector loads from rows of a
/// multiple of 16 floats then never straddle two lines (which made the AVX-512 kernel ~25% slower).
/// `buf` must hold `n + ALIGN_SLACK` values.
pub(crate) fn aligned(buf: &mut [f32], n: usize) -> &mut [f32] {
    let skip = buf.as_ptr().align_offset(64).min(ALIGN_SLACK);
    &mut buf[skip..][..n]
}

/// `dst (cols × rows) = srcᵀ` for row-major `src` (`rows × cols`), in 16 × 16 blocks so that both sides
/// stay in cache; with AVX-512, full blocks are transposed in registers (the scalar loop was 7% of the
/// Nature CNN's 9216x512 layer at batch 64).
pub(crate) fn transpose(src: &[f32], rows: usize, cols: usize, dst: &mut [f32]) {
    let (src, dst) = (&src[..rows * cols], &mut dst[..rows * cols]);
    // AVX-512F exactly when `gather_gemm` runs (checked in the block's SAFETY below).
    let fast = gather_gemm::available();
    simd::dispatch(
        #[inline(always)]
        || {
            for i0 in (0..rows).step_by(16) {
                for j0 in (0..cols).step_by(16) {
                    if fast && i0 + 16 <= rows && j0 + 16 <= cols {
                        #[cfg(target_arch = "x86_64")]
                        // SAFETY: the CPU has AVX-512F (`fast`); the block's 16 rows of 16 values lie inside
                        // `src` and its 16 columns inside `dst` (checked just above).
                        unsafe {
                            transpose16(
                                src.as_ptr().add(i0 * cols + j0),
                                cols,
                                dst.as_mut_ptr().add(j0 * rows + i0),
                                rows,
                            )
                        };
                        continue;
                    }
                    for i in i0..(i0 + 16).min(rows) {
                        let s = &src[i * cols..][j0..(j0 + 16).min(cols)];
                        for (dj, &v) in s.iter().enumerate() {
                            dst[(j0 + dj) * rows + i] = v;
                        }
                    }
                }
            }
        },
    );
}

/// Transposes the 16 × 16 block at `src` (row stride `ls`) into `dst` (row stride `ld`): unpack pairs of
/// rows, then shuffle 64-bit, 128-bit and 256-bit pieces (64 shuffles for 256 values).
///
/// # Safety
/// AVX-512F; `src + i·ls + j` and `dst + i·ld + j` valid for `i, j < 16`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn transpose16(src: *const f32, ls: usize, dst: *mut f32, ld: usize) {
    use std::arch::x86_64::*;
    // SAFETY: forwarded from the caller.
    unsafe {
        let r: [__m512; 16] = std::array::from_fn(|i| _mm512_loadu_ps(src.add(i * ls)));
        let mut t = [_mm512_setzero_ps(); 16];
        for i in 0..8 {
            t[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
            t[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
        }
        // u[4g + c], 128-bit lane L: column 4L + c of rows 4g..4g + 4.
        let mut u = [_mm512_setzero_ps(); 16];
        for b in (0..16).step_by(4) {
            u[b] = _mm512_shuffle_ps::<0x44>(t[b], t[b + 2]);
            u[b + 1] = _mm512_shuffle_ps::<0xEE>(t[b], t[b + 2]);
            u[b + 2] = _mm512_shuffle_ps::<0x44>(t[b + 1], t[b + 3]);
            u[b + 3] = _mm512_shuffle_ps::<0xEE>(t[b + 1], t[b + 3]);
        }
        let mut v = [_mm512_setzero_ps(); 16];
        for b in [0, 8] {
            for j in 0..4 {
                v[b + j] = _mm512_shuffle_f32x4::<0x88>(u[b + j], u[b + 4 + j]);
                v[b + 4 + j] = _mm512_shuffle_f32x4::<0xDD>(u[b + j], u[b + 4 + j]);
            }
        }
        // Column j of the block, for j < 8 and 8 + j.
        for j in 0..8 {
            _mm512_storeu_ps(dst.add(j * ld), _mm512_shuffle_f32x4::<0x88>(v[j], v[8 + j]));
            _mm512_storeu_ps(
                dst.add((8 + j) * ld),
                _mm512_shuffle_f32x4::<0xDD>(v[j], v[8 + j]),
            );
        }
    }
}

/// A dense layer feature-major: `yt (out × batch) = act(W · xt + b)` for `xt` (`inp × batch`), batch
/// along the vector lanes, on the AVX-512 kernel of [`gather_gemm`] with the bias and the activation
/// applied in its store. `W` (`out × inp`, row-major) is read in place, each weight once per block of
/// [`FM_KC`] inputs; `off` is scratch of at least `inp` values. Panics without AVX-512F.
#[allow(clippy::too_many_arguments)]
pub(crate) fn linear_fm(
    xt: &[f32],
    w: &[f32],
    b: &[f32],
    yt: &mut [f32],
    batch: usize,
    inp: usize,
    off: &mut [usize],
    act: Option<Activation>,
) {
    let out = b.len();
    for (i, o) in off[..inp].iter_mut().enumerate() {
        *o = i * batch;
    }
    for k0 in (0..inp).step_by(FM_KC) {
        let kc = FM_KC.min(inp - k0);
        let st = gather_gemm::Store {
            accumulate: k0 > 0,
            bias: (k0 == 0).then_some(b),
            act: if k0 + kc == inp { act } else { None },
            ..Default::default()
        };
        let done = gather_gemm::gemm(out, batch, &w[k0..], inp, xt, &off[k0..k0 + kc], yt, batch, st);
        assert!(done, "linear_fm needs AVX-512F");
    }
}

/// `y (batch × out) = x (batch × inp) · Wᵀ + b` with `W` row-major `out × inp`: matrix-vector loops for
/// small batches and heads, `sgemm` otherwise. (With AVX-512 the workspace runs most dense layers on
/// [`linear_fm`] instead.)
pub(crate) fn linear_forward(x: &[f32], w: &[f32], b: &[f32], y: &mut [f32], batch: usize, inp: usize) {
    let out = b.len();
    assert!(x.len() >= batch * inp && w.len() >= out * inp && y.len() >= batch * out);
    if batch == 0 {
        return;
    }
    if batch <= GEMV_BATCH_AVX512 {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx512f") {
            // SAFETY: the CPU has AVX-512F; the lengths were checked above.
            unsafe { gemv_avx512(x, w, b, y, batch, inp) };
            return;
        }
    }
    if batch <= SMALL_BATCH || out <= SMALL_OUT {
        simd::dispatch(
            #[inline(always)]
            || {
                for (o, (wr, bo)) in w.chunks_exact(inp).zip(b).enumerate() {
                    for (r, xr) in x.chunks_exact(inp).take(batch).enumerate() {
                        y[r * out + o] = bo + dot(wr, xr);
                    }
                }
            },
        );
        return;
    }
    for yr in y[..batch * out].chunks_exact_mut(out) {
        yr.copy_from_slice(b);
    }
    gemm(
        batch,
        inp,
        out,
        1.0,
        Mat::rows(x, inp),
        Mat::rows_t(w, inp),
        1.0,
        y,
        out,
    );
}

/// The matrix-vector path with AVX-512 for `batch <= 8`, one const-generic body per batch size so that the
/// accumulators stay in registers.
///
/// # Safety
/// The CPU must have AVX-512F, `x` must hold `batch * inp`, `w` `b.len() * inp`, `y` `batch * b.len()` values.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn gemv_avx512(x: &[f32], w: &[f32], b: &[f32], y: &mut [f32], batch: usize, inp: usize) {
    // SAFETY (all arms): forwarded from the caller.
    unsafe {
        match batch {
            1 => gemv_avx512_b::<1>(x, w, b, y, inp),
            2 => gemv_avx512_b::<2>(x, w, b, y, inp),
            3 => gemv_avx512_b::<3>(x, w, b, y, inp),
            4 => gemv_avx512_b::<4>(x, w, b, y, inp),
            5 => gemv_avx512_b::<5>(x, w, b, y, inp),
            6 => gemv_avx512_b::<6>(x, w, b, y, inp),
            7 => gemv_avx512_b::<7>(x, w, b, y, inp),
            8 => gemv_avx512_b::<8>(x, w, b, y, inp),
            _ => unreachable!("gemv_avx512 takes batches of 1 to 8"),
        }
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn gemv_avx512_b<const B: usize>(x: &[f32], w: &[f32], b: &[f32], y: &mut [f32], inp: usize) {
    use std::arch::x86_64::*;
    // The inputs are taken in blocks of 1024 values so that the B input rows' block stays in L1 while every
    // weight row passes over it (8 rows of 9216 values would only fit in L2, whose bandwidth then limited
    // the batch-8 product to a third of the FMA rate).
    const BLOCK: usize = 1024;
    let out = b.len();
    let (xp, wp) = (x.as_ptr(), w.as_ptr());
    for r in 0..B {
        y[r * out..][..out].copy_from_slice(b);
    }
    for i0 in (0..inp).step_by(BLOCK) {
        let end = (i0 + BLOCK).min(inp);
        let full = i0 + (end - i0) / 32 * 32;
        for o in 0..out {
            // SAFETY: every offset is below o*inp + inp <= w.len() or r*inp + inp <= x.len() (checked by
            // the caller); the tail uses masked loads that touch only the `end - i` valid lanes.
            unsafe {
                let wr = wp.add(o * inp);
                // Two accumulators per row: a single chain would wait on the FMA latency.
                let mut acc = [[_mm512_setzero_ps(); 2]; B];
                let mut i = i0;
                while i < full {
                    let w0 = _mm512_loadu_ps(wr.add(i));
                    let w1 = _mm512_loadu_ps(wr.add(i + 16));
                    for (r, a) in acc.iter_mut().enumerate() {
                        let xr = xp.add(r * inp + i);
                        a[0] = _mm512_fmadd_ps(w0, _mm512_loadu_ps(xr), a[0]);
                        a[1] = _mm512_fmadd_ps(w1, _mm512_loadu_ps(xr.add(16)), a[1]);
                    }
                    i += 32;
                }
                while i < end {
                    let lanes = (end - i).min(16);
                    let m: __mmask16 = if lanes == 16 { 0xffff } else { (1u16 << lanes) - 1 };
                    let wv = _mm512_maskz_loadu_ps(m, wr.add(i));
                    for (r, a) in acc.iter_mut().enumerate() {
                        a[0] = _mm512_fmadd_ps(wv, _mm512_maskz_loadu_ps(m, xp.add(r * inp + i)), a[0]);
                    }
                    i += lanes;
                }
                for (r, a) in acc.iter().enumerate() {
                    y[r * out + o] += _mm512_reduce_add_ps(_mm512_add_ps(a[0], a[1]));
                }
            }
        }
    }
}

/// `y += a · x`.
#[inline(always)]
fn axpy(y: &mut [f32], a: f32, x: &[f32]) {
    y.iter_mut().zip(x).for_each(|(y, &x)| *y += a * x);
}

/// Backward of [`linear_forward`]: `dW += dyᵀ x`, `db += Σ_rows dy`, and if asked `dx = dy · W`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn linear_backward(
    x: &[f32],
    w: &[f32],
    dy: &[f32],
    dw: &mut [f32],
    db: &mut [f32],
    dx: Option<&mut [f32]>,
    batch: usize,
    inp: usize,
) {
    let out = db.len();
    for r in dy[..batch * out].chunks_exact(out) {
        db.iter_mut().zip(r).for_each(|(d, g)| *d += g);
    }
    if out <= SMALL_OUT {
        simd::dispatch(
            #[inline(always)]
            || {
                let rows = x.chunks_exact(inp).zip(dy.chunks_exact(out)).take(batch);
                for (xr, dyr) in rows.clone() {
                    for (dwr, &g) in dw.chunks_exact_mut(inp).zip(dyr) {
                        axpy(dwr, g, xr);
                    }
                }
                if let Some(dx) = dx {
                    for (dxr, dyr) in dx.chunks_exact_mut(inp).zip(dy.chunks_exact(out)).take(batch) {
                        dxr.fill(0.0);
                        for (wr, &g) in w.chunks_exact(inp).zip(dyr) {
                            axpy(dxr, g, wr);
                        }
                    }
                }
            },
        );
        return;
    }
    gemm(
        out,
        batch,
        inp,
        1.0,
        Mat::rows_t(dy, out),
        Mat::rows(x, inp),
        1.0,
        dw,
        inp,
    );
    if let Some(dx) = dx {
        gemm(
            batch,
            out,
            inp,
            1.0,
            Mat::rows(dy, out),
            Mat::rows(w, inp),
            0.0,
            dx,
            inp,
        );
    }
}
