//! 2-D convolution as im2col + GEMM over the whole batch, NCHW layout.
//!
//! The patch matrix is `K × N` (`K = in_c·k·k` patch values, `N = batch·P` output positions, `P =
//! out_h·out_w` per sample): row `(c, ki, kj)` holds, for every output position, the input value under that
//! kernel tap. For stride 1 each output row of it is one contiguous copy of an input row (copying element by
//! element, or in runs of the kernel width, was several times slower), and each pass is one large GEMM over
//! the batch instead of one small GEMM per sample. The products come out as `out_c × N`; moving them to and
//! from NCHW is a copy of `P`-long runs.

use super::LayerInfo;
use super::linalg::{Mat, gemm};

/// Sizes of one conv layer, derived from its [`LayerInfo`].
#[derive(Clone, Copy)]
pub(crate) struct Geom {
    pub c: usize,
    pub h: usize,
    pub w: usize,
    pub k: usize,
    pub s: usize,
    pub pt: usize,
    pub pl: usize,
    pub oc: usize,
    pub oh: usize,
    pub ow: usize,
}

impl Geom {
    pub fn of(l: &LayerInfo) -> Geom {
        let (k, s) = match l.layer {
            super::Layer::Conv2d { kernel, stride, .. } => (kernel, stride),
            _ => unreachable!("Geom::of on a non-conv layer"),
        };
        Geom {
            c: l.input.c,
            h: l.input.h,
            w: l.input.w,
            k,
            s,
            pt: l.pad_top,
            pl: l.pad_left,
            oc: l.output.c,
            oh: l.output.h,
            ow: l.output.w,
        }
    }
    /// Output positions per sample.
    pub fn p(&self) -> usize {
        self.oh * self.ow
    }
    /// Values per patch (the GEMM's inner dimension).
    pub fn kk(&self) -> usize {
        self.c * self.k * self.k
    }
    fn in_size(&self) -> usize {
        self.c * self.h * self.w
    }
    /// The output columns `lo..hi` whose input column `ox·s + kj - pl` is inside the image.
    #[inline]
    fn valid_cols(&self, kj: usize) -> (usize, usize) {
        let lo = self.pl.saturating_sub(kj).div_ceil(self.s);
        let hi = if self.w + self.pl > kj {
            ((self.w - 1 + self.pl - kj) / self.s + 1).min(self.ow)
        } else {
            0
        };
        (lo.min(hi), hi)
    }

    /// Calls `f(patch row, output row oy, input row slice, lo, hi, input column of ox = 0)` for every kernel tap
    /// and output row whose input row is inside the image; `None` for the input row when it is padding.
    #[inline]
    fn for_each_tap(&self, mut f: impl FnMut(usize, usize, Option<usize>, usize, usize, isize)) {
        for c in 0..self.c {
            for ki in 0..self.k {
                for kj in 0..self.k {
                    let r = (c * self.k + ki) * self.k + kj;
                    let (lo, hi) = self.valid_cols(kj);
                    for oy in 0..self.oh {
                        let iy = (oy * self.s + ki) as isize - self.pt as isize;
                        let row =
                            (iy >= 0 && iy < self.h as isize).then(|| (c * self.h + iy as usize) * self.w);
                        f(r, oy, row, lo, hi, kj as isize - self.pl as isize);
                    }
                }
            }
        }
    }
}

/// Fills columns `off..off + P` of the `K × n` patch matrix `col` from one sample `x` (`c × h × w`).
pub(crate) fn im2col(g: &Geom, x: &[f32], col: &mut [f32], n: usize, off: usize) {
    let (ow, s) = (g.ow, g.s);
    g.for_each_tap(|r, oy, row, lo, hi, x0| {
        let dst = &mut col[r * n + off + oy * ow..][..ow];
        let Some(row) = row else {
            dst.fill(0.0);
            return;
        };
        dst[..lo].fill(0.0);
        dst[hi..].fill(0.0);
        let first = (row as isize + (lo * s) as isize + x0) as usize;
        if s == 1 {
            dst[lo..hi].copy_from_slice(&x[first..first + (hi - lo)]);
        } else {
            let src = &x[first..];
            dst[lo..hi]
                .iter_mut()
                .enumerate()
                .for_each(|(i, d)| *d = src[i * s]);
        }
    });
}

/// The transpose of [`im2col`]: adds columns `off..off + P` of `col` back onto the input positions of `dx`.
pub(crate) fn col2im_add(g: &Geom, col: &[f32], n: usize, off: usize, dx: &mut [f32]) {
    let (ow, s) = (g.ow, g.s);
    g.for_each_tap(|r, oy, row, lo, hi, x0| {
        let Some(row) = row else { return };
        let src = &col[r * n + off + oy * ow..][..ow];
        let first = (row as isize + (lo * s) as isize + x0) as usize;
        if s == 1 {
            dx[first..first + (hi - lo)]
                .iter_mut()
                .zip(&src[lo..hi])
                .for_each(|(d, v)| *d += v);
        } else {
            let dst = &mut dx[first..];
            src[lo..hi].iter().enumerate().for_each(|(i, v)| dst[i * s] += v);
        }
    });
}

/// Patch-matrix floats per chunk of samples: the batch is processed a few samples at a time so that the
/// patch matrix is still in L2 when the GEMM packs it (and the backward pass rebuilds it rather than
/// keeping a batch-sized copy in memory).
const CHUNK_FLOATS: usize = 1 << 17;

impl Geom {
    /// Samples per chunk.
    pub fn chunk(&self, batch: usize) -> usize {
        (CHUNK_FLOATS / (self.kk() * self.p()).max(1)).clamp(1, batch.max(1))
    }
    /// Scratch floats [`forward`]/[`backward`] need: (patch matrix, products).
    pub fn scratch(&self, batch: usize) -> (usize, usize) {
        let n = self.chunk(batch) * self.p();
        (self.kk() * n, self.oc * n)
    }
}

/// `y = conv(x)` for `batch` samples; `col` and `t` are scratch of the sizes [`Geom::scratch`] gives.
#[allow(clippy::too_many_arguments)]
pub(crate) fn forward(
    g: &Geom,
    x: &[f32],
    w: &[f32],
    b: &[f32],
    y: &mut [f32],
    col: &mut [f32],
    t: &mut [f32],
    batch: usize,
) {
    let (p, kk, insz, outsz) = (g.p(), g.kk(), g.in_size(), g.oc * g.p());
    let chunk = g.chunk(batch);
    for s0 in (0..batch).step_by(chunk) {
        let m = chunk.min(batch - s0);
        let n = m * p;
        for s in 0..m {
            im2col(g, &x[(s0 + s) * insz..][..insz], col, n, s * p);
        }
        gemm(
            g.oc,
            kk,
            n,
            1.0,
            Mat::rows(w, kk),
            Mat::rows(&col[..kk * n], n),
            0.0,
            t,
            n,
        );
        for (s, ys) in y[s0 * outsz..].chunks_exact_mut(outsz).take(m).enumerate() {
            for (o, (yrow, &bias)) in ys.chunks_exact_mut(p).zip(b).enumerate() {
                let trow = &t[o * n + s * p..][..p];
                yrow.iter_mut().zip(trow).for_each(|(y, &v)| *y = v + bias);
            }
        }
    }
}

/// Backward of [`forward`]: `dw += dy·colᵀ`, `db += Σ dy`, and if asked `dx = col2im(wᵀ·dy)`. `x` is the
/// forward input; `col`, `t` and `dcol` (as large as `col`) are scratch.
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward(
    g: &Geom,
    x: &[f32],
    w: &[f32],
    dy: &[f32],
    dw: &mut [f32],
    db: &mut [f32],
    mut dx: Option<&mut [f32]>,
    col: &mut [f32],
    t: &mut [f32],
    dcol: &mut [f32],
    batch: usize,
) {
    let (p, kk, insz, outsz) = (g.p(), g.kk(), g.in_size(), g.oc * g.p());
    let chunk = g.chunk(batch);
    for s0 in (0..batch).step_by(chunk) {
        let m = chunk.min(batch - s0);
        let n = m * p;
        for s in 0..m {
            im2col(g, &x[(s0 + s) * insz..][..insz], col, n, s * p);
        }
        for (s, ds) in dy[s0 * outsz..].chunks_exact(outsz).take(m).enumerate() {
            for (o, (drow, dbo)) in ds.chunks_exact(p).zip(db.iter_mut()).enumerate() {
                t[o * n + s * p..][..p].copy_from_slice(drow);
                *dbo += drow.iter().sum::<f32>();
            }
        }
        let tm = Mat::rows(&t[..g.oc * n], n);
        gemm(g.oc, n, kk, 1.0, tm, Mat::rows_t(&col[..kk * n], n), 1.0, dw, kk);
        if let Some(dx) = dx.as_deref_mut() {
            gemm(kk, g.oc, n, 1.0, Mat::rows_t(w, kk), tm, 0.0, dcol, n);
            for s in 0..m {
                let dxs = &mut dx[(s0 + s) * insz..][..insz];
                dxs.fill(0.0);
                col2im_add(g, dcol, n, s * p, dxs);
            }
        }
    }
}
