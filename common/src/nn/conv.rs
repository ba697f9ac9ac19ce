//! 2-D convolution as im2col + GEMM, one sample at a time, NCHW layout.
//!
//! The patch matrix of a sample is `P × K` (`P = out_h·out_w` output positions, `K = in_c·k·k` patch values)
//! so that each kernel row is one contiguous copy from the input row (copying element by element was 3x
//! slower on the Nature CNN's first layer). The GEMMs read it transposed through strides.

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
    /// Range of kernel columns `kj` that land inside the input for output column `ox`, and the input column
    /// of `kj = 0` (may be negative).
    #[inline]
    fn cols(&self, ox: usize) -> (usize, usize, isize) {
        let x0 = (ox * self.s) as isize - self.pl as isize;
        let lo = (-x0).max(0) as usize;
        let hi = ((self.w as isize - x0).max(0) as usize).min(self.k);
        (lo, hi.max(lo), x0)
    }
}

/// Fills the `P × K` patch matrix of one sample `x` (`c × h × w`).
pub(crate) fn im2col(g: &Geom, x: &[f32], col: &mut [f32]) {
    let kk = g.kk();
    for oy in 0..g.oh {
        let y0 = (oy * g.s) as isize - g.pt as isize;
        for ox in 0..g.ow {
            let row = &mut col[(oy * g.ow + ox) * kk..][..kk];
            let (lo, hi, x0) = g.cols(ox);
            for c in 0..g.c {
                for ki in 0..g.k {
                    let seg = &mut row[(c * g.k + ki) * g.k..][..g.k];
                    let iy = y0 + ki as isize;
                    if iy < 0 || iy >= g.h as isize || lo >= hi {
                        seg.fill(0.0);
                        continue;
                    }
                    let src = (c * g.h + iy as usize) * g.w;
                    let start = (src as isize + x0) as usize; // input index of kj = 0 (if it existed)
                    seg[..lo].fill(0.0);
                    seg[lo..hi].copy_from_slice(&x[start + lo..start + hi]);
                    seg[hi..].fill(0.0);
                }
            }
        }
    }
}

/// The transpose of [`im2col`]: adds every patch value back onto the input position it came from.
pub(crate) fn col2im_add(g: &Geom, col: &[f32], dx: &mut [f32]) {
    let kk = g.kk();
    for oy in 0..g.oh {
        let y0 = (oy * g.s) as isize - g.pt as isize;
        for ox in 0..g.ow {
            let row = &col[(oy * g.ow + ox) * kk..][..kk];
            let (lo, hi, x0) = g.cols(ox);
            if lo >= hi {
                continue;
            }
            for c in 0..g.c {
                for ki in 0..g.k {
                    let iy = y0 + ki as isize;
                    if iy < 0 || iy >= g.h as isize {
                        continue;
                    }
                    let seg = &row[(c * g.k + ki) * g.k..][..g.k];
                    let start = (((c * g.h + iy as usize) * g.w) as isize + x0) as usize;
                    dx[start + lo..start + hi]
                        .iter_mut()
                        .zip(&seg[lo..hi])
                        .for_each(|(d, v)| *d += v);
                }
            }
        }
    }
}

/// `y = conv(x)` for `batch` samples; keeps each sample's patch matrix in `cols` for the backward pass.
#[allow(clippy::too_many_arguments)]
pub(crate) fn forward(
    g: &Geom,
    x: &[f32],
    w: &[f32],
    b: &[f32],
    y: &mut [f32],
    cols: &mut [f32],
    batch: usize,
) {
    let (p, kk, insz, outsz) = (g.p(), g.kk(), g.c * g.h * g.w, g.oc * g.p());
    for s in 0..batch {
        let col = &mut cols[s * p * kk..][..p * kk];
        im2col(g, &x[s * insz..][..insz], col);
        let ys = &mut y[s * outsz..][..outsz];
        for (row, &bias) in ys.chunks_exact_mut(p).zip(b) {
            row.fill(bias);
        }
        gemm(
            g.oc,
            kk,
            p,
            1.0,
            Mat::rows(w, kk),
            Mat::rows_t(col, kk),
            1.0,
            ys,
            p,
        );
    }
}

/// Backward of [`forward`]: `dw += dy·col`, `db += Σ dy`, and if asked `dx = col2im(dyᵀ·w)`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn backward(
    g: &Geom,
    w: &[f32],
    dy: &[f32],
    dw: &mut [f32],
    db: &mut [f32],
    mut dx: Option<&mut [f32]>,
    cols: &[f32],
    dcol: &mut [f32],
    batch: usize,
) {
    let (p, kk, insz, outsz) = (g.p(), g.kk(), g.c * g.h * g.w, g.oc * g.p());
    for s in 0..batch {
        let col = &cols[s * p * kk..][..p * kk];
        let dys = &dy[s * outsz..][..outsz];
        gemm(
            g.oc,
            p,
            kk,
            1.0,
            Mat::rows(dys, p),
            Mat::rows(col, kk),
            1.0,
            dw,
            kk,
        );
        for (d, row) in db.iter_mut().zip(dys.chunks_exact(p)) {
            *d += row.iter().sum::<f32>();
        }
        if let Some(dx) = dx.as_deref_mut() {
            let dcol = &mut dcol[..p * kk];
            gemm(
                p,
                g.oc,
                kk,
                1.0,
                Mat::rows_t(dys, p),
                Mat::rows(w, kk),
                0.0,
                dcol,
                kk,
            );
            let dxs = &mut dx[s * insz..][..insz];
            dxs.fill(0.0);
            col2im_add(g, dcol, dxs);
        }
    }
}
