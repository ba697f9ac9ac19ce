//! 2-D convolution as im2col + GEMM, a chunk of samples at a time, NCHW layout.
//!
//! Each sample is first split into zero-padded *phase images*: for stride `s`, phase `(pi, pj)` holds the
//! input pixels `(a·s + pi - pad_top, b·s + pj - pad_left)`. A kernel tap `(ki, kj)` then reads phase
//! `(ki % s, kj % s)` at `(oy + ki / s, ox + kj / s)`: a stride-1 window with no bounds checks, so every row
//! of the patch matrix is built from contiguous copies (gathering strided and bounds-checked elements
//! one by one was the im2col's main cost on the Nature CNN). Stride 1 without padding uses the input as is.
//!
//! The patch matrix is `K × N` (`K = in_c·k·k` rows in the weights' order, `N = samples·P` columns, `P =
//! out_h·out_w`), one GEMM per chunk of samples sized to stay in L2 between im2col and the GEMM's packing;
//! the backward pass rebuilds it instead of keeping a batch-sized copy. Products come out as
//! `out_c × N`; moving them to and from NCHW copies `P`-long runs.

use super::linalg::{Mat, gemm};
use super::{LayerInfo, simd};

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
    /// Rows and columns of one phase image.
    pub ph: usize,
    pub pw: usize,
}

/// Patch-matrix floats per chunk of samples (256 KiB; 128 KiB to 4 MiB measured, smaller was faster).
const CHUNK_FLOATS: usize = 1 << 16;

impl Geom {
    pub fn of(l: &LayerInfo) -> Geom {
        let (k, s) = match l.layer {
            super::Layer::Conv2d { kernel, stride, .. } => (kernel, stride),
            _ => unreachable!("Geom::of on a non-conv layer"),
        };
        let (oh, ow) = (l.output.h, l.output.w);
        Geom {
            c: l.input.c,
            h: l.input.h,
            w: l.input.w,
            k,
            s,
            pt: l.pad_top,
            pl: l.pad_left,
            oc: l.output.c,
            oh,
            ow,
            ph: oh + (k - 1) / s,
            pw: ow + (k - 1) / s,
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
    /// Whether the input itself serves as the (single) phase image.
    fn direct(&self) -> bool {
        self.s == 1 && self.pt == 0 && self.pl == 0 && self.ph == self.h && self.pw == self.w
    }
    /// Floats of one sample's phase images (0 when the input is used directly).
    fn phase_size(&self) -> usize {
        if self.direct() {
            0
        } else {
            self.c * self.s * self.s * self.ph * self.pw
        }
    }
    /// Samples per chunk.
    pub fn chunk(&self, batch: usize) -> usize {
        (CHUNK_FLOATS / (self.kk() * self.p()).max(1)).clamp(1, batch.max(1))
    }
    /// Scratch floats [`forward`]/[`backward`] need: (patch matrix, products, phase images).
    pub fn scratch(&self, batch: usize) -> (usize, usize, usize) {
        let n = self.chunk(batch) * self.p();
        (self.kk() * n, self.oc * n, self.phase_size())
    }

    /// Calls `f(phase index, a, input row, b range → input columns)` for every phase row `a` whose input row
    /// is inside the image: `f(plane, a, iy, b_lo, b_hi, ix0)` where columns `b_lo..b_hi` map to input
    /// columns `ix0 + (b - b_lo)·s`.
    #[inline(always)]
    fn for_each_phase_row(&self, mut f: impl FnMut(usize, usize, usize, usize, usize, usize)) {
        let s = self.s;
        for c in 0..self.c {
            for pi in 0..s {
                for pj in 0..s {
                    let plane = (c * s + pi) * s + pj;
                    // Input column of b is b·s + pj - pl: find the b with 0 <= it < w.
                    let b_lo = self.pl.saturating_sub(pj).div_ceil(s);
                    let b_hi = if self.w + self.pl > pj {
                        ((self.w + self.pl - pj - 1) / s + 1).min(self.pw)
                    } else {
                        0
                    };
                    if b_lo >= b_hi {
                        continue;
                    }
                    let ix0 = b_lo * s + pj - self.pl;
                    for a in 0..self.ph {
                        let iy = (a * s + pi) as isize - self.pt as isize;
                        if iy >= 0 && (iy as usize) < self.h {
                            f(plane, a, c * self.h + iy as usize, b_lo, b_hi, ix0);
                        }
                    }
                }
            }
        }
    }
}

/// Splits one sample `x` into its zero-padded phase images.
#[inline(always)]
fn to_phases(g: &Geom, x: &[f32], xp: &mut [f32]) {
    xp.fill(0.0);
    let (s, pp) = (g.s, g.ph * g.pw);
    g.for_each_phase_row(|plane, a, row, b_lo, b_hi, ix0| {
        let dst = &mut xp[plane * pp + a * g.pw..][b_lo..b_hi];
        let src = &x[row * g.w + ix0..];
        if s == 1 {
            dst.copy_from_slice(&src[..dst.len()]);
        } else {
            dst.iter_mut().enumerate().for_each(|(i, d)| *d = src[i * s]);
        }
    });
}

/// The transpose of [`to_phases`]: writes the phase images' gradients back onto the input pixels (each
/// pixel is in at most one phase; pixels no window covers get 0).
#[inline(always)]
fn from_phases(g: &Geom, dxp: &[f32], dx: &mut [f32]) {
    dx.fill(0.0);
    let (s, pp) = (g.s, g.ph * g.pw);
    g.for_each_phase_row(|plane, a, row, b_lo, b_hi, ix0| {
        let src = &dxp[plane * pp + a * g.pw..][b_lo..b_hi];
        let dst = &mut dx[row * g.w + ix0..];
        if s == 1 {
            dst[..src.len()].copy_from_slice(src);
        } else {
            src.iter().enumerate().for_each(|(i, &v)| dst[i * s] = v);
        }
    });
}

/// `dst.copy_from_slice(src)` for the short runs (a kernel window's width, an output row) that im2col copies:
/// fixed 16- and 4-float blocks become single vector moves, where `copy_from_slice` calls `memcpy`.
#[inline(always)]
fn copy_short(dst: &mut [f32], src: &[f32]) {
    let (mut d16, mut s16) = (dst.chunks_exact_mut(16), src.chunks_exact(16));
    for (d, s) in (&mut d16).zip(&mut s16) {
        let s: &[f32; 16] = s.try_into().expect("16-float chunk");
        d.copy_from_slice(s);
    }
    let (mut d4, mut s4) = (
        d16.into_remainder().chunks_exact_mut(4),
        s16.remainder().chunks_exact(4),
    );
    for (d, s) in (&mut d4).zip(&mut s4) {
        let s: &[f32; 4] = s.try_into().expect("4-float chunk");
        d.copy_from_slice(s);
    }
    for (d, s) in d4.into_remainder().iter_mut().zip(s4.remainder()) {
        *d = *s;
    }
}

/// Calls `f(patch row, phase plane offset + window start)` for every kernel tap.
#[inline(always)]
fn for_each_tap(g: &Geom, mut f: impl FnMut(usize, usize)) {
    let (k, s, pp) = (g.k, g.s, g.ph * g.pw);
    for c in 0..g.c {
        for ki in 0..k {
            for kj in 0..k {
                let plane = (c * s + ki % s) * s + kj % s;
                f((c * k + ki) * k + kj, plane * pp + (ki / s) * g.pw + kj / s);
            }
        }
    }
}

/// Fills columns `off..off + P` of the `K × n` patch matrix `col` from one sample's phase images `xp`.
#[inline(always)]
fn im2col(g: &Geom, xp: &[f32], col: &mut [f32], n: usize, off: usize) {
    let (ow, pw) = (g.ow, g.pw);
    for_each_tap(g, |r, start| {
        let dst = &mut col[r * n + off..][..g.p()];
        for (oy, d) in dst.chunks_exact_mut(ow).enumerate() {
            copy_short(d, &xp[start + oy * pw..][..ow]);
        }
    });
}

/// The transpose of [`im2col`]: adds columns `off..off + P` of `col` onto the phase gradients `dxp`.
#[inline(always)]
fn col2im_add(g: &Geom, col: &[f32], n: usize, off: usize, dxp: &mut [f32]) {
    let (ow, pw) = (g.ow, g.pw);
    for_each_tap(g, |r, start| {
        let src = &col[r * n + off..][..g.p()];
        for (oy, v) in src.chunks_exact(ow).enumerate() {
            dxp[start + oy * pw..][..ow]
                .iter_mut()
                .zip(v)
                .for_each(|(d, v)| *d += v);
        }
    });
}

/// Builds the patch matrix of samples `s0..s0 + m` into `col` (`K × m·P`).
fn patches(g: &Geom, x: &[f32], s0: usize, m: usize, col: &mut [f32], xp: &mut [f32]) {
    let (insz, n) = (g.in_size(), m * g.p());
    simd::dispatch(
        #[inline(always)]
        || {
            for s in 0..m {
                let xs = &x[(s0 + s) * insz..][..insz];
                if g.direct() {
                    im2col(g, xs, col, n, s * g.p());
                } else {
                    to_phases(g, xs, xp);
                    im2col(g, xp, col, n, s * g.p());
                }
            }
        },
    );
}

/// `y = conv(x)` for `batch` samples; `col`, `t` and `xp` are scratch of the sizes [`Geom::scratch`] gives.
#[allow(clippy::too_many_arguments)]
pub(crate) fn forward(
    g: &Geom,
    x: &[f32],
    w: &[f32],
    b: &[f32],
    y: &mut [f32],
    col: &mut [f32],
    t: &mut [f32],
    xp: &mut [f32],
    batch: usize,
) {
    let (p, kk, outsz) = (g.p(), g.kk(), g.oc * g.p());
    let chunk = g.chunk(batch);
    for s0 in (0..batch).step_by(chunk) {
        let m = chunk.min(batch - s0);
        let n = m * p;
        patches(g, x, s0, m, col, xp);
        let cols = Mat::rows(&col[..kk * n], n);
        if m == 1 {
            // One sample: the product is already that sample's NCHW output.
            let ys = &mut y[s0 * outsz..][..outsz];
            for (yrow, &bias) in ys.chunks_exact_mut(p).zip(b) {
                yrow.fill(bias);
            }
            gemm(g.oc, kk, n, 1.0, Mat::rows(w, kk), cols, 1.0, ys, n);
            continue;
        }
        gemm(g.oc, kk, n, 1.0, Mat::rows(w, kk), cols, 0.0, t, n);
        for (s, ys) in y[s0 * outsz..].chunks_exact_mut(outsz).take(m).enumerate() {
            for (o, (yrow, &bias)) in ys.chunks_exact_mut(p).zip(b).enumerate() {
                let trow = &t[o * n + s * p..][..p];
                yrow.iter_mut().zip(trow).for_each(|(y, &v)| *y = v + bias);
            }
        }
    }
}

/// Backward of [`forward`]: `dw += dy·colᵀ`, `db += Σ dy`, and if asked `dx = col2im(wᵀ·dy)`. `x` is the
/// forward input; `col`, `t`, `xp` and `dcol` (as large as `col`) are scratch.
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
    xp: &mut [f32],
    dcol: &mut [f32],
    batch: usize,
) {
    let (p, kk, insz, outsz) = (g.p(), g.kk(), g.in_size(), g.oc * g.p());
    let chunk = g.chunk(batch);
    for s0 in (0..batch).step_by(chunk) {
        let m = chunk.min(batch - s0);
        let n = m * p;
        patches(g, x, s0, m, col, xp);
        let dys = &dy[s0 * outsz..][..m * outsz];
        for (s, ds) in dys.chunks_exact(outsz).enumerate() {
            for (o, (drow, dbo)) in ds.chunks_exact(p).zip(db.iter_mut()).enumerate() {
                if m > 1 {
                    t[o * n + s * p..][..p].copy_from_slice(drow);
                }
                *dbo += drow.iter().sum::<f32>();
            }
        }
        // One sample: its NCHW gradient is already the `out_c × P` matrix.
        let tm = if m == 1 {
            Mat::rows(dys, n)
        } else {
            Mat::rows(&t[..g.oc * n], n)
        };
        gemm(g.oc, n, kk, 1.0, tm, Mat::rows_t(&col[..kk * n], n), 1.0, dw, kk);
        if let Some(dx) = dx.as_deref_mut() {
            gemm(kk, g.oc, n, 1.0, Mat::rows_t(w, kk), tm, 0.0, dcol, n);
            simd::dispatch(
                #[inline(always)]
                || {
                    for s in 0..m {
                        let dxs = &mut dx[(s0 + s) * insz..][..insz];
                        if g.direct() {
                            dxs.fill(0.0);
                            col2im_add(g, dcol, n, s * p, dxs);
                        } else {
                            xp.fill(0.0);
                            col2im_add(g, dcol, n, s * p, xp);
                            from_phases(g, xp, dxs);
                        }
                    }
                },
            );
        }
    }
}
