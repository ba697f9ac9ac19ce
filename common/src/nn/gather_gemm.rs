//! An AVX-512 GEMM whose right operand is never packed: row `k` of `B` is read straight from
//! `src[off[k]..]`. A convolution's patch matrix is exactly such a matrix over the (phase) images — row
//! `(c, ki, kj)` is the image window of that tap, a contiguous run — so the convolution runs as an
//! *implicit GEMM*: no patch matrix is written and no GEMM packing happens (im2col and `matrixmultiply`'s
//! packing were 35% of the Nature CNN's forward). The left operand (the weights) is broadcast from its
//! rows in place, or from a copy laid out by [`pack_a`] (a convolution's weights, reused for every sample).
//!
//! The micro-kernel keeps an `8 × 48` tile of `C` in 24 registers: per `k` it loads three vectors of `B`
//! and broadcasts eight weights, 24 FMAs against 11 loads, so it is bound by the FMA units. Edges use
//! smaller instantiations (rows) and masked loads and stores (columns), so nothing is read or written
//! outside the `n` columns asked for. A dense layer at batch 49–64 gets a `6 × 64` tile instead. The
//! store adds the bias and applies the activation that follows (ReLU, tanh, ELU).
//!
//! Only for CPUs with AVX-512F; [`available`] says whether this one has it, and callers keep their
//! portable path for the others.

#[cfg(test)]
thread_local! {
    /// Tests set this to run the portable paths on a CPU that has AVX-512 (this thread only).
    pub(crate) static FORCE_PORTABLE: std::cell::Cell<bool> = const { std::cell::Cell::new(false) };
}

/// Whether this CPU can run [`gemm`] (the AVX-512 forward paths are taken exactly when it can).
pub(crate) fn available() -> bool {
    #[cfg(test)]
    if FORCE_PORTABLE.with(|f| f.get()) {
        return false;
    }
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx512f")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

use super::Activation;

/// Rows of `C` per micro-tile.
const MR: usize = 8;
/// Vectors of 16 columns per micro-tile.
const NV: usize = 3;
/// A product 49 to 64 columns wide with `a` in place (a dense layer at batch 64) runs as one column
/// tile of four vectors and `MR4` rows: 24 FMAs per 4 loads and 6 broadcasts, against 16 per 2 and 8.
const MR4: usize = 6;
/// Vectors per tile at most.
const NV_MAX: usize = 4;

/// What happens to a tile of `C` on its way out of the registers.
#[derive(Clone, Copy, Default)]
pub(crate) struct Store<'a> {
    /// Add `c`'s current values (instead of overwriting them). Not with `wide`.
    pub accumulate: bool,
    /// Add `bias[i]` to row `i`.
    pub bias: Option<&'a [f32]>,
    /// Then this activation (the same function as the activation layer: ReLU, or the tanh and ELU
    /// approximations of [`activation`](super::activation)).
    pub act: Option<Activation>,
    /// `Some((pw, ow))`: the columns are output rows `pw` wide of which the first `ow` are real (a
    /// convolution's positions over its phase images); only those are stored, packed, so row `i` of `c`
    /// gets `(j / pw)·ow + j % pw` for each real column `j`.
    pub wide: Option<(usize, usize)>,
    /// `a` is laid out by [`pack_a`] (and `lda` is ignored): the eight weights a tile broadcasts per `k`
    /// are then adjacent, one cache line and one pointer instead of eight rows.
    pub packed_a: bool,
}

/// Lays out `a` (`m × kk`, row stride `lda`) for [`Store::packed_a`] into `out` (`m·kk` values): per
/// group of 8 rows (fewer in the last), `k`-major with the group's rows adjacent.
pub(crate) fn pack_a(m: usize, kk: usize, a: &[f32], lda: usize, out: &mut [f32]) {
    for i0 in (0..m).step_by(MR) {
        let rows = (m - i0).min(MR);
        let panel = &mut out[i0 * kk..][..rows * kk];
        for r in 0..rows {
            let src = &a[(i0 + r) * lda..][..kk];
            for (k, &v) in src.iter().enumerate() {
                panel[k * rows + r] = v;
            }
        }
    }
}

impl Store<'_> {
    /// Where column `j` lands in a row of `c`: the number of real columns before it.
    fn packed(&self, j: usize) -> usize {
        match self.wide {
            Some((pw, ow)) => (j / pw) * ow + (j % pw).min(ow),
            None => j,
        }
    }
}

/// `c[i·ldc + j] = st(Σ_k a[i·lda + k] · src[off[k] + j])` for `i < m`, `j < n`, `k < off.len()`, where
/// `st` is what [`Store`] says (with `wide`, `j` is the packed column). Returns `false` (and touches
/// nothing) when the CPU lacks AVX-512F.
///
/// Panics if an operand is too short for these sizes.
#[allow(clippy::too_many_arguments)]
pub(crate) fn gemm(
    m: usize,
    n: usize,
    a: &[f32],
    lda: usize,
    src: &[f32],
    off: &[usize],
    c: &mut [f32],
    ldc: usize,
    st: Store,
) -> bool {
    if !available() {
        return false;
    }
    let kk = off.len();
    if m == 0 || n == 0 {
        return true;
    }
    let a_len = if st.packed_a { m * kk } else { (m - 1) * lda + kk };
    assert!(kk == 0 || a_len <= a.len(), "gather_gemm: a too short");
    assert!(
        off.iter().all(|&o| o + n <= src.len()),
        "gather_gemm: a row of b runs past src"
    );
    assert!(
        (m - 1) * ldc + st.packed(n) <= c.len(),
        "gather_gemm: c too short"
    );
    assert!(
        st.bias.is_none_or(|b| b.len() >= m),
        "gather_gemm: bias too short"
    );
    assert!(
        !(st.accumulate && st.wide.is_some()),
        "gather_gemm: accumulate with wide"
    );
    assert!(
        st.wide.is_none_or(|(pw, ow)| ow <= pw && ow > 0),
        "gather_gemm: bad wide"
    );
    #[cfg(target_arch = "x86_64")]
    // SAFETY: the CPU has AVX-512F (`available`), and every index the kernel touches was checked above:
    // a[i·lda + k] (or a[i·kk + k] packed) for i < m, k < kk; src[off[k] + j] for j < n, and c[i·ldc + j]
    // for the packed j < packed(n) (the tiles mask off columns past n).
    unsafe {
        x86::gemm(
            m,
            n,
            kk,
            a.as_ptr(),
            lda,
            src.as_ptr(),
            off.as_ptr(),
            c.as_mut_ptr(),
            ldc,
            &st,
        );
    }
    true
}

#[cfg(target_arch = "x86_64")]
mod x86 {
    use super::{Activation, MR, MR4, NV, NV_MAX, Store};
    use crate::nn::activation;
    use std::arch::x86_64::*;

    /// Operands of one call, shared by its tiles.
    struct Ops {
        kk: usize,
        a: *const f32,
        lda: usize,
        src: *const f32,
        off: *const usize,
        c: *mut f32,
        ldc: usize,
        accumulate: bool,
        bias: *const f32,
        act: Option<Activation>,
        packed_a: bool,
    }

    /// One column tile: which lanes of each vector are computed (`load`) and stored (`keep`), and where
    /// in a row of C each vector's first kept lane goes.
    struct Cols {
        j0: usize,
        /// Vectors that hold any of the tile's columns.
        nv: usize,
        load: [u16; NV_MAX],
        keep: [u16; NV_MAX],
        dst: [usize; NV_MAX],
    }

    /// # Safety
    /// AVX-512F; the bounds of [`super::gemm`] hold.
    #[allow(clippy::too_many_arguments)]
    #[target_feature(enable = "avx512f")]
    pub(super) unsafe fn gemm(
        m: usize,
        n: usize,
        kk: usize,
        a: *const f32,
        lda: usize,
        src: *const f32,
        off: *const usize,
        c: *mut f32,
        ldc: usize,
        st: &Store,
    ) {
        let ops = Ops {
            kk,
            a,
            lda,
            src,
            off,
            c,
            ldc,
            accumulate: st.accumulate,
            bias: st.bias.map_or(std::ptr::null(), |b| b.as_ptr()),
            act: st.act,
            packed_a: st.packed_a,
        };
        // Normally column tiles outside, row tiles inside: the tile's rows of B (a convolution's image
        // windows) stay in L1 while every group of 8 weight rows passes over them. With at most two column
        // tiles (a dense layer's batch), rows outside: each weight row is then read once per call, from
        // L1 for the second tile, instead of once per column tile from L3.
        // Column tiles as even as they can be (a 64-wide batch as 32 + 32, not 48 + 16: a one-vector
        // tile does 8 FMAs per 9 loads and is bound by the loads).
        let vecs = n.div_ceil(16);
        if vecs == NV_MAX && !st.packed_a {
            let t = Cols::new(st, n, 0, n);
            for i0 in (0..m).step_by(MR4) {
                // SAFETY: forwarded; the tile covers rows i0..min(i0 + MR4, m) and its columns < n.
                unsafe { tile_dispatch((m - i0).min(MR4), t.nv, &ops, i0, &t) };
            }
            return;
        }
        let tiles = vecs.div_ceil(NV);
        let (per, wider) = (vecs / tiles, vecs % tiles);
        // Tile t starts at column 16·start(t) and is `per` vectors wide, plus one for the first `wider`.
        let start = |t: usize| 16 * (t * per + t.min(wider));
        if tiles <= 2 {
            for i0 in (0..m).step_by(MR) {
                for tile in 0..tiles {
                    let t = Cols::new(st, n, start(tile), start(tile + 1));
                    // SAFETY: forwarded; the tile covers rows i0..min(i0 + MR, m) and its columns < n.
                    unsafe { tile_dispatch((m - i0).min(MR), t.nv, &ops, i0, &t) };
                }
            }
        } else {
            for tile in 0..tiles {
                let t = Cols::new(st, n, start(tile), start(tile + 1));
                for i0 in (0..m).step_by(MR) {
                    // SAFETY: as above.
                    unsafe { tile_dispatch((m - i0).min(MR), t.nv, &ops, i0, &t) };
                }
            }
        }
    }

    impl Cols {
        /// Columns `j0..min(j1, n)` (at most `16·NV_MAX`) of a product `n` columns wide.
        fn new(st: &Store, n: usize, j0: usize, j1: usize) -> Cols {
            let cols = (n.min(j1) - j0).min(16 * NV_MAX);
            let mut t = Cols {
                j0,
                nv: cols.div_ceil(16),
                load: [0; NV_MAX],
                keep: [0; NV_MAX],
                dst: [0; NV_MAX],
            };
            for v in 0..NV_MAX {
                let lanes = cols.saturating_sub(16 * v).min(16);
                t.load[v] = ((1u32 << lanes) - 1) as u16;
                let first = j0 + 16 * v;
                t.keep[v] = t.load[v];
                if let Some((pw, ow)) = st.wide {
                    // One division per vector, not per lane (this ran once per column tile, for every
                    // tile of conv1's 64-step products).
                    let mut x = first % pw;
                    for l in 0..lanes {
                        if x >= ow {
                            t.keep[v] &= !(1 << l);
                        }
                        x = if x + 1 == pw { 0 } else { x + 1 };
                    }
                }
                t.dst[v] = st.packed(first);
            }
            t
        }
    }

    /// Picks the instantiation for a `rows × nv` tile.
    #[target_feature(enable = "avx512f")]
    unsafe fn tile_dispatch(rows: usize, nv: usize, ops: &Ops, i0: usize, t: &Cols) {
        macro_rules! by_rows {
            ($v:literal) => {
                // SAFETY (every arm): forwarded from the caller.
                unsafe {
                    match rows {
                        8 => tile::<8, $v>(ops, i0, t),
                        7 => tile::<7, $v>(ops, i0, t),
                        6 => tile::<6, $v>(ops, i0, t),
                        5 => tile::<5, $v>(ops, i0, t),
                        4 => tile::<4, $v>(ops, i0, t),
                        3 => tile::<3, $v>(ops, i0, t),
                        2 => tile::<2, $v>(ops, i0, t),
                        1 => tile::<1, $v>(ops, i0, t),
                        _ => unreachable!("tiles have 1 to {MR} rows"),
                    }
                }
            };
        }
        match nv {
            // SAFETY: forwarded from the caller.
            4 => unsafe {
                match rows {
                    6 => tile::<6, 4>(ops, i0, t),
                    5 => tile::<5, 4>(ops, i0, t),
                    4 => tile::<4, 4>(ops, i0, t),
                    3 => tile::<3, 4>(ops, i0, t),
                    2 => tile::<2, 4>(ops, i0, t),
                    1 => tile::<1, 4>(ops, i0, t),
                    _ => unreachable!("four-vector tiles have 1 to {MR4} rows"),
                }
            },
            3 => by_rows!(3),
            2 => by_rows!(2),
            1 => by_rows!(1),
            _ => unreachable!("tiles have 1 to {NV_MAX} vectors"),
        }
    }

    /// The k loop of [`tile`]: `acc += a[.., k] ⊗ b[k, ..]` for every k; `FULL` when every lane is loaded.
    #[inline(always)]
    unsafe fn inner<const R: usize, const V: usize, const FULL: bool>(
        mut acc: [[__m512; V]; R],
        kk: usize,
        bp: *const f32,
        off: *const usize,
        ap: &[*const f32; R],
        masks: &[u16; NV_MAX],
    ) -> [[__m512; V]; R] {
        // SAFETY: as in `tile`, whose body this is.
        unsafe {
            for k in 0..kk {
                let b = bp.add(*off.add(k));
                let mut bv = [_mm512_setzero_ps(); V];
                for (v, x) in bv.iter_mut().enumerate() {
                    *x = if FULL {
                        _mm512_loadu_ps(b.add(16 * v))
                    } else {
                        _mm512_maskz_loadu_ps(masks[v], b.add(16 * v))
                    };
                }
                for r in 0..R {
                    let w = _mm512_set1_ps(*ap[r].add(k));
                    for v in 0..V {
                        acc[r][v] = _mm512_fmadd_ps(w, bv[v], acc[r][v]);
                    }
                }
            }
        }
        acc
    }

    /// [`inner`] with `a` packed: the `R` weights of step `k` at `pa[k·R..]`.
    #[inline(always)]
    unsafe fn inner_packed<const R: usize, const V: usize, const FULL: bool>(
        mut acc: [[__m512; V]; R],
        kk: usize,
        bp: *const f32,
        off: *const usize,
        pa: *const f32,
        masks: &[u16; NV_MAX],
    ) -> [[__m512; V]; R] {
        // SAFETY: as in `tile`, whose body this is; the panel holds kk·R values.
        unsafe {
            for k in 0..kk {
                let b = bp.add(*off.add(k));
                let mut bv = [_mm512_setzero_ps(); V];
                for (v, x) in bv.iter_mut().enumerate() {
                    *x = if FULL {
                        _mm512_loadu_ps(b.add(16 * v))
                    } else {
                        _mm512_maskz_loadu_ps(masks[v], b.add(16 * v))
                    };
                }
                let wk = pa.add(k * R);
                for (r, row) in acc.iter_mut().enumerate() {
                    let w = _mm512_set1_ps(*wk.add(r));
                    for (x, &b) in row.iter_mut().zip(&bv) {
                        *x = _mm512_fmadd_ps(w, b, *x);
                    }
                }
            }
        }
        acc
    }

    /// `act` of every lane of `x`. Tanh and ELU run the activation layer's own loop over the 16 lanes,
    /// which compiles to vector code here (AVX-512 enabled, trip count known): one definition of each
    /// approximation, so this path and the activation layer give the same values.
    #[inline(always)]
    unsafe fn activate(x: __m512, act: Option<Activation>) -> __m512 {
        // SAFETY: AVX-512F (the caller's target feature); `v` is 16 floats.
        unsafe {
            match act {
                None => x,
                Some(Activation::Relu) => _mm512_max_ps(x, _mm512_setzero_ps()),
                Some(a) => {
                    let mut v = [0.0f32; 16];
                    _mm512_storeu_ps(v.as_mut_ptr(), x);
                    activation::apply::<true>(a, &mut v);
                    _mm512_loadu_ps(v.as_ptr())
                }
            }
        }
    }

    /// One `R × 16·V` tile of C at rows `i0..` and the columns of `t`; lanes outside its masks are neither
    /// read nor written.
    #[inline]
    #[target_feature(enable = "avx512f")]
    unsafe fn tile<const R: usize, const V: usize>(ops: &Ops, i0: usize, t: &Cols) {
        // SAFETY: the caller guarantees the bounds of `super::gemm` for rows i0..i0+R and the masked
        // columns; masked-off lanes of loads and stores touch no memory.
        unsafe {
            let mut acc = [[_mm512_setzero_ps(); V]; R];
            if ops.accumulate {
                // Not `wide`, so `dst[v]` is the vector's own column.
                for (r, row) in acc.iter_mut().enumerate() {
                    let cp = ops.c.add((i0 + r) * ops.ldc);
                    for (v, x) in row.iter_mut().enumerate() {
                        *x = _mm512_maskz_loadu_ps(t.load[v], cp.add(t.dst[v]));
                    }
                }
            }
            let (j0, masks) = (t.j0, &t.load);
            let mut ap = [std::ptr::null::<f32>(); R];
            for (r, p) in ap.iter_mut().enumerate() {
                *p = ops.a.add((i0 + r) * ops.lda);
            }
            let bp = ops.src.add(j0);
            // Masked loads take an ALU port that the FMAs need: only the last tile of a row uses them.
            let full = masks[V - 1] == u16::MAX;
            if ops.packed_a {
                let pa = ops.a.add(i0 * ops.kk);
                acc = if full {
                    inner_packed::<R, V, true>(acc, ops.kk, bp, ops.off, pa, masks)
                } else {
                    inner_packed::<R, V, false>(acc, ops.kk, bp, ops.off, pa, masks)
                };
            } else if full {
                acc = inner::<R, V, true>(acc, ops.kk, bp, ops.off, &ap, masks);
            } else {
                acc = inner::<R, V, false>(acc, ops.kk, bp, ops.off, &ap, masks);
            }
            for (r, row) in acc.iter().enumerate() {
                let cp = ops.c.add((i0 + r) * ops.ldc);
                let bias = if ops.bias.is_null() {
                    _mm512_setzero_ps()
                } else {
                    _mm512_set1_ps(*ops.bias.add(i0 + r))
                };
                for (v, &x) in row.iter().enumerate() {
                    let x = activate(_mm512_add_ps(x, bias), ops.act);
                    let keep = t.keep[v];
                    if keep == t.load[v] {
                        _mm512_mask_storeu_ps(cp.add(t.dst[v]), keep, x);
                    } else {
                        // Drop the padding columns: pack the kept lanes to the front, store that many.
                        let packed = _mm512_maskz_compress_ps(keep, x);
                        let lanes = keep.count_ones();
                        _mm512_mask_storeu_ps(cp.add(t.dst[v]), ((1u32 << lanes) - 1) as u16, packed);
                    }
                }
            }
        }
    }
}
