//! Matrix products over flat slices with explicit strides, so transposes in the backward pass are free.
//! Large products go to `matrixmultiply::sgemm` (what nalgebra's dynamic `gemm` calls); tiny batches use a
//! plain matrix-vector loop, because `sgemm` repacks the whole weight matrix on every call.

use super::simd;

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

/// Dot product with eight independent accumulators, so the compiler can vectorise it.
#[inline]
pub(crate) fn dot(a: &[f32], b: &[f32]) -> f32 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f32; 8];
    let (ac, bc) = (a.chunks_exact(8), b.chunks_exact(8));
    let (ar, br) = (ac.remainder(), bc.remainder());
    for (x, y) in ac.zip(bc) {
        for l in 0..8 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (x, y) in ar.iter().zip(br) {
        s += x * y;
    }
    s
}

/// Batches up to this size use the matrix-vector path: `sgemm` would repack the whole weight matrix for a
/// handful of rows (for the Nature CNN's 9216x512 layer, on every actor step).
pub(crate) const SMALL_BATCH: usize = 4;
/// Layers with at most this many outputs (policy and value heads) use dot products and row updates too:
/// a GEMM panel would be mostly padding.
pub(crate) const SMALL_OUT: usize = 4;

/// `y (batch × out) = x (batch × inp) · Wᵀ + b` with `W` row-major `out × inp`.
pub(crate) fn linear_forward(x: &[f32], w: &[f32], b: &[f32], y: &mut [f32], batch: usize, inp: usize) {
    let out = b.len();
    if batch <= SMALL_BATCH || out <= SMALL_OUT {
        simd::dispatch(
            #[inline(always)]
            || {
                for (xr, yr) in x.chunks_exact(inp).zip(y.chunks_exact_mut(out)).take(batch) {
                    for ((yo, wr), bo) in yr.iter_mut().zip(w.chunks_exact(inp)).zip(b) {
                        *yo = bo + dot(wr, xr);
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
