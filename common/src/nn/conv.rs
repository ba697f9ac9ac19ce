//! 2-D convolution as im2col + GEMM, a chunk of samples at a time, NCHW layout.
//!
//! Each sample is first split into zero-padded *phase images*: for stride `s`, phase `(pi, pj)` holds the
//! input pixels `(a·s + pi - pad_top, b·s + pj - pad_left)`. A kernel tap `(ki, kj)` then reads phase
//! `(ki % s, kj % s)` at `(oy + ki / s, ox + kj / s)`: a stride-1 window with no bounds checks, so every row
//! of the patch matrix is built from contiguous copies (gathering strided and bounds-checked elements
//! one by one was the im2col's main cost on the Nature CNN). Stride 1 without padding uses the input as is.
//!
//! The patch matrix is `K × N` (`K = in_c·k·k` rows in the weights' order, `N = samples · out_h ·
//! phase_width` columns: output rows as wide as a phase image, so that each kernel tap's row is one
//! contiguous run; the extra columns are computed and dropped). It is built and multiplied one chunk of
//! samples at a time, sized to stay in L2 between im2col and the GEMM's packing; the backward pass rebuilds
//! it instead of keeping a batch-sized copy. With 16 or more input channels the portable forward pass
//! skips the patch matrix: one GEMM per kernel tap reads the phase images through strides.
//!
//! With AVX-512 the forward pass writes no patch matrix at all ([`forward_gather`]): each of its rows is a
//! contiguous run of the phase images, which the implicit-GEMM kernel of `gather_gemm` reads in place,
//! storing only the real output positions (bias and a following ReLU applied) straight into the output.

use super::linalg::{Mat, gemm};
use super::{Activation, LayerInfo, activation, gather_gemm, simd};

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
    /// Columns per sample in the patch matrix: output rows `pw` wide instead of `ow`, so that each kernel
    /// tap's row is one contiguous run of a phase image. The `pw - ow` extra columns per row are computed and
    /// dropped (forward) or given zero gradient (backward).
    pub fn pwide(&self) -> usize {
        self.oh * self.pw
    }
    /// Length of a tap's contiguous run: up to the last real output position.
    fn run(&self) -> usize {
        (self.oh - 1) * self.pw + self.ow
    }
    /// Values per patch (the GEMM's inner dimension).
    pub fn kk(&self) -> usize {
        self.c * self.k * self.k
    }
    pub fn in_size(&self) -> usize {
        self.c * self.h * self.w
    }
    /// Whether the input itself serves as the (single) phase image.
    fn direct(&self) -> bool {
        self.s == 1 && self.pt == 0 && self.pl == 0 && self.ph == self.h && self.pw == self.w
    }
    /// Floats of one sample's phase images (0 when the input is used directly).
    pub fn phase_size(&self) -> usize {
        if self.direct() {
            0
        } else {
            self.c * self.s * self.s * self.ph * self.pw
        }
    }
    /// Samples per chunk.
    pub fn chunk(&self, batch: usize) -> usize {
        (CHUNK_FLOATS / (self.kk() * self.pwide()).max(1)).clamp(1, batch.max(1))
    }
    /// Scratch floats [`forward`]/[`backward`] need: (patch matrix or packed weights, products, phase
    /// images).
    pub fn scratch(&self, batch: usize) -> (usize, usize, usize) {
        let n = self.chunk(batch) * self.pwide();
        (self.kk() * n.max(self.oc), self.oc * n, self.phase_size())
    }
    /// With many input channels, the forward pass is a sum over kernel taps of `(out_c × in_c) · (in_c ×
    /// positions)` GEMMs whose right operand is a strided view of the phase images: no patch matrix is
    /// written (Nature CNN conv3 forward, batch 64: 9.1 -> 8.0 ms CPU time). With few channels the inner
    /// dimension would be too small for a GEMM, so im2col stays; the backward pass, where per-tap GEMMs
    /// measured slower, always uses im2col.
    fn by_taps(&self) -> bool {
        self.c >= 16
    }
    /// Whether every pixel of the phase images is an input pixel (no padding, no phase row or column past
    /// the input's edge), so that splitting overwrites all of them and they need no zeroing first (true
    /// for the Nature CNN's strided layers).
    fn phases_cover_input_only(&self) -> bool {
        self.pt == 0 && self.pl == 0 && self.ph * self.s <= self.h && self.pw * self.s <= self.w
    }
    /// Distance between two channels in the phase images (or the input).
    fn channel_stride(&self) -> usize {
        self.s * self.s * self.ph * self.pw
    }
    /// Where kernel tap `(ki, kj)`'s window starts in channel 0 of the phase images.
    fn tap_offset(&self, ki: usize, kj: usize) -> usize {
        let s = self.s;
        ((ki % s) * s + kj % s) * self.ph * self.pw + (ki / s) * self.pw + kj / s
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
        let src = &x[row * g.w + ix0..][..(dst.len() - 1) * s + 1];
        match s {
            1 => dst.copy_from_slice(src),
            2 => gather::<2>(dst, src),
            3 => gather::<3>(dst, src),
            4 => gather::<4>(dst, src),
            _ => dst
                .iter_mut()
                .zip(src.iter().step_by(s))
                .for_each(|(d, v)| *d = *v),
        }
    });
}

/// [`to_phases`] with AVX-512 for the strided rows: two- and four-way de-interleaving by permutes (the
/// compiler's code for these copies, and the gather instruction after it, each took a sixth of the Nature
/// CNN's conv2 forward), gathers for other strides.
///
/// # Safety
/// The CPU must have AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn to_phases_avx512(g: &Geom, x: &[f32], xp: &mut [f32]) {
    use std::arch::x86_64::*;
    if g.s == 1 {
        return to_phases(g, x, xp);
    }
    if !g.phases_cover_input_only() {
        xp.fill(0.0);
    }
    let (s, pp) = (g.s, g.ph * g.pw);
    let lane = _mm512_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
    let by_s = _mm512_mullo_epi32(lane, _mm512_set1_epi32(s as i32));
    // Stride 2: lanes 0, 2, …, 30 of a 32-value pair; stride 4: lanes 0, 4, …, 28 into the low half.
    let (even, quad) = (by_s, by_s);
    g.for_each_phase_row(|plane, a, row, b_lo, b_hi, ix0| {
        let dst = &mut xp[plane * pp + a * g.pw..][b_lo..b_hi];
        let src = &x[row * g.w + ix0..][..(dst.len() - 1) * s + 1];
        let (sp, dp) = (src.as_ptr(), dst.as_mut_ptr());
        // Source values still available from `i·s` on, as a load mask for the vector at `i·s + 16·v`.
        let avail = |i: usize, v: usize| {
            let left = src.len().saturating_sub(i * s + 16 * v).min(16);
            ((1u32 << left) - 1) as u16
        };
        for i in (0..dst.len()).step_by(16) {
            let lanes = (dst.len() - i).min(16);
            let m = ((1u32 << lanes) - 1) as u16;
            // SAFETY: every load is masked to the values of `src` from i·s on (`avail`), every store to
            // dst[i..i + lanes]; masked-off lanes touch no memory.
            unsafe {
                let p = sp.add(i * s);
                let ld = |v: usize| _mm512_maskz_loadu_ps(avail(i, v), p.add(16 * v));
                let out = match s {
                    2 => _mm512_permutex2var_ps(ld(0), even, ld(1)),
                    4 => {
                        let lo = _mm512_permutex2var_ps(ld(0), quad, ld(1));
                        let hi = _mm512_permutex2var_ps(ld(2), quad, ld(3));
                        _mm512_shuffle_f32x4::<0b01_00_01_00>(lo, hi)
                    }
                    _ => _mm512_mask_i32gather_ps::<4>(_mm512_setzero_ps(), m, by_s, p),
                };
                _mm512_mask_storeu_ps(dp.add(i), m, out);
            }
        }
    });
}

/// `dst[i] = src[i·S]` (`src` holds exactly `(dst.len() - 1)·S + 1` values); a constant stride lets the
/// compiler turn it into vector shuffles.
#[inline(always)]
fn gather<const S: usize>(dst: &mut [f32], src: &[f32]) {
    let (last, head) = dst.split_last_mut().expect("phase rows are not empty");
    head.iter_mut()
        .zip(src.chunks_exact(S))
        .for_each(|(d, c)| *d = c[0]);
    *last = src[src.len() - 1];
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

/// Fills columns `off..off + pwide` of the `K × n` patch matrix `col` from one sample's phase images `xp`.
#[inline(always)]
fn im2col(g: &Geom, xp: &[f32], col: &mut [f32], n: usize, off: usize) {
    let run = g.run();
    for_each_tap(g, |r, start| {
        let dst = &mut col[r * n + off..][..g.pwide()];
        dst[..run].copy_from_slice(&xp[start..start + run]);
        dst[run..].fill(0.0);
    });
}

/// The transpose of [`im2col`]: adds columns `off..off + pwide` of `col` onto the phase gradients `dxp`
/// (the extra columns carry zero gradient, so adding them changes nothing).
#[inline(always)]
fn col2im_add(g: &Geom, col: &[f32], n: usize, off: usize, dxp: &mut [f32]) {
    let run = g.run();
    for_each_tap(g, |r, start| {
        let src = &col[r * n + off..][..run];
        dxp[start..start + run]
            .iter_mut()
            .zip(src)
            .for_each(|(d, v)| *d += v);
    });
}

/// Builds the patch matrix of samples `s0..s0 + m` into `col` (`K × m·pwide`).
fn patches(g: &Geom, x: &[f32], s0: usize, m: usize, col: &mut [f32], xp: &mut [f32]) {
    let (insz, n, pwd) = (g.in_size(), m * g.pwide(), g.pwide());
    simd::dispatch(
        #[inline(always)]
        || {
            for s in 0..m {
                let xs = &x[(s0 + s) * insz..][..insz];
                if g.direct() {
                    im2col(g, xs, col, n, s * pwd);
                } else {
                    to_phases(g, xs, xp);
                    im2col(g, xp, col, n, s * pwd);
                }
            }
        },
    );
}

/// `y = conv(x)` for `batch` samples, then `max(0, y)` if `relu`; `col`, `t` and `xp` are scratch of the
/// sizes [`Geom::scratch`] gives, `taps` holds [`Geom::kk`] values. With AVX-512 this is
/// [`forward_gather`], otherwise [`forward_portable`].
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
    taps: &mut [usize],
    relu: bool,
    batch: usize,
) {
    if gather_gemm::available() {
        forward_gather(g, x, w, b, y, xp, taps, col, relu, batch);
        return;
    }
    forward_portable(g, x, w, b, y, col, t, xp, batch);
    if relu {
        activation::forward(Activation::Relu, y);
    }
}

/// [`forward`] as an implicit GEMM (see [`gather_gemm`]), one sample at a time: the patch matrix's row for
/// tap `(c, ki, kj)` is the run of the phase images at that tap's window, so the kernel reads the phase
/// images (or the input) directly, and stores only the real output positions, with the bias (and the
/// ReLU) applied, straight into `y`. `taps` gets each row's offset, `wp` (`out_c · K` values) the packed
/// weights. Needs AVX-512F (panics without).
#[allow(clippy::too_many_arguments)]
pub(crate) fn forward_gather(
    g: &Geom,
    x: &[f32],
    w: &[f32],
    b: &[f32],
    y: &mut [f32],
    xp: &mut [f32],
    taps: &mut [usize],
    wp: &mut [f32],
    relu: bool,
    batch: usize,
) {
    let (kk, insz, outsz) = (g.kk(), g.in_size(), g.oc * g.p());
    tap_offsets(g, &mut taps[..kk]);
    gather_gemm::pack_a(g.oc, kk, w, kk, &mut wp[..g.oc * kk]);
    for s in 0..batch {
        let (xs, ys) = (&x[s * insz..][..insz], &mut y[s * outsz..][..outsz]);
        forward_gather_sample(g, xs, &wp[..g.oc * kk], b, ys, xp, &taps[..kk], relu);
    }
}

/// The offsets [`forward_gather_sample`] takes: where each patch-matrix row starts in the phase images.
pub(crate) fn tap_offsets(g: &Geom, taps: &mut [usize]) {
    for_each_tap(g, |r, start| taps[r] = start);
}

/// [`forward_gather`] of one sample `xs` into `ys`, with `taps` from [`tap_offsets`] and the weights `wp`
/// laid out by [`gather_gemm::pack_a`].
#[allow(clippy::too_many_arguments)]
pub(crate) fn forward_gather_sample(
    g: &Geom,
    xs: &[f32],
    w: &[f32],
    b: &[f32],
    ys: &mut [f32],
    xp: &mut [f32],
    taps: &[usize],
    relu: bool,
) {
    let st = gather_gemm::Store {
        bias: Some(b),
        act: relu.then_some(Activation::Relu),
        wide: Some((g.pw, g.ow)),
        packed_a: true,
        ..Default::default()
    };
    let src = phases_of(g, xs, xp);
    let done = gather_gemm::gemm(g.oc, g.run(), w, g.kk(), src, taps, ys, g.p(), st);
    assert!(done, "forward_gather needs AVX-512F");
}

/// [`forward`] without AVX-512: im2col + `matrixmultiply`, or per-tap GEMMs (see [`Geom::by_taps`]).
#[allow(clippy::too_many_arguments)]
pub(crate) fn forward_portable(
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
    let (kk, outsz, pwd) = (g.kk(), g.oc * g.p(), g.pwide());
    if g.by_taps() {
        return forward_taps(g, x, w, b, y, t, xp, batch);
    }
    let chunk = g.chunk(batch);
    for s0 in (0..batch).step_by(chunk) {
        let m = chunk.min(batch - s0);
        let n = m * pwd;
        patches(g, x, s0, m, col, xp);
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
        unwiden(g, t, n, b, &mut y[s0 * outsz..][..m * outsz]);
    }
}

/// Copies the real output positions of the samples' wide products `t` (`out_c × n`) into NCHW `y`, adding
/// the bias.
fn unwiden(g: &Geom, t: &[f32], n: usize, b: &[f32], y: &mut [f32]) {
    let (outsz, pwd) = (g.oc * g.p(), g.pwide());
    simd::dispatch(
        #[inline(always)]
        || {
            for (s, ys) in y.chunks_exact_mut(outsz).enumerate() {
                for (o, (yc, &bias)) in ys.chunks_exact_mut(g.p()).zip(b).enumerate() {
                    let tc = &t[o * n + s * pwd..];
                    for (oy, yrow) in yc.chunks_exact_mut(g.ow).enumerate() {
                        let trow = &tc[oy * g.pw..][..g.ow];
                        yrow.iter_mut().zip(trow).for_each(|(y, &v)| *y = v + bias);
                    }
                }
            }
        },
    );
}

/// NCHW `dy` to the wide layout `t` (`out_c × n`) with zeros on the extra columns; adds the bias gradient
/// on the way.
fn widen(g: &Geom, dy: &[f32], n: usize, t: &mut [f32], db: &mut [f32]) {
    let (outsz, pwd) = (g.oc * g.p(), g.pwide());
    for (s, ds) in dy.chunks_exact(outsz).enumerate() {
        for (o, (dc, dbo)) in ds.chunks_exact(g.p()).zip(db.iter_mut()).enumerate() {
            let tc = &mut t[o * n + s * pwd..][..pwd];
            for (trow, drow) in tc.chunks_exact_mut(g.pw).zip(dc.chunks_exact(g.ow)) {
                trow[..g.ow].copy_from_slice(drow);
                trow[g.ow..].fill(0.0);
            }
            *dbo += dc.iter().sum::<f32>();
        }
    }
}

/// The phase images of one sample (the input itself when it serves as its own).
fn phases_of<'a>(g: &Geom, xs: &'a [f32], xp: &'a mut [f32]) -> &'a [f32] {
    if g.direct() {
        return xs;
    }
    #[cfg(target_arch = "x86_64")]
    if gather_gemm::available() {
        // SAFETY: the CPU has AVX-512F (that is what `available` says).
        unsafe { to_phases_avx512(g, xs, xp) };
        return xp;
    }
    simd::dispatch(
        #[inline(always)]
        || to_phases(g, xs, xp),
    );
    xp
}

/// [`forward`] as a sum of per-tap GEMMs (see [`Geom::by_taps`]), one sample at a time.
#[allow(clippy::too_many_arguments)]
fn forward_taps(
    g: &Geom,
    x: &[f32],
    w: &[f32],
    b: &[f32],
    y: &mut [f32],
    t: &mut [f32],
    xp: &mut [f32],
    batch: usize,
) {
    let (insz, outsz, pwd, run, kk, k2) = (g.in_size(), g.oc * g.p(), g.pwide(), g.run(), g.kk(), g.k * g.k);
    let cs = g.channel_stride();
    for s in 0..batch {
        let src = phases_of(g, &x[s * insz..][..insz], xp);
        for ki in 0..g.k {
            for kj in 0..g.k {
                let tap = ki * g.k + kj;
                // This tap's weights: (out_c × in_c) with strides (K, k²).
                let wt = Mat {
                    data: &w[tap..],
                    rs: kk,
                    cs: k2,
                };
                let xt = Mat {
                    data: &src[g.tap_offset(ki, kj)..],
                    rs: cs,
                    cs: 1,
                };
                gemm(
                    g.oc,
                    g.c,
                    run,
                    1.0,
                    wt,
                    xt,
                    if tap == 0 { 0.0 } else { 1.0 },
                    t,
                    pwd,
                );
            }
        }
        unwiden(g, t, pwd, b, &mut y[s * outsz..][..outsz]);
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
    let (kk, insz, outsz, pwd) = (g.kk(), g.in_size(), g.oc * g.p(), g.pwide());
    let chunk = g.chunk(batch);
    for s0 in (0..batch).step_by(chunk) {
        let m = chunk.min(batch - s0);
        let n = m * pwd;
        patches(g, x, s0, m, col, xp);
        widen(g, &dy[s0 * outsz..][..m * outsz], n, t, db);
        let tm = Mat::rows(&t[..g.oc * n], n);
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
                            col2im_add(g, dcol, n, s * pwd, dxs);
                        } else {
                            xp.fill(0.0);
                            col2im_add(g, dcol, n, s * pwd, xp);
                            from_phases(g, xp, dxs);
                        }
                    }
                },
            );
        }
    }
}
