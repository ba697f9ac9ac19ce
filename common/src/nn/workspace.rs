//! Forward and backward passes over a [`Spec`] and a flat parameter slice, with every buffer kept between
//! calls: after the first call at the largest batch, a pass allocates nothing.

use std::ops::Range;

use super::conv::{self, Geom};
use super::input::Input;
use super::linalg::{self, ALIGN_SLACK, aligned, linear_backward, linear_forward, transpose};
use super::{Activation, Layer, NnError, Spec, activation, gather_gemm};

/// The buffers (the "tape") of one network: each layer's output from the last [`forward`](Self::forward),
/// which [`backward`](Self::backward) reads. Activations and `Flatten` work in place on the buffer before
/// them. One workspace per network and thread; it can be reused for any batch size.
#[derive(Clone, Debug)]
pub struct Workspace {
    spec: Spec,
    /// `bufs[0]` is the input; each Linear/Conv2d layer writes a buffer of its own.
    bufs: Vec<Vec<f32>>,
    /// Which buffer holds layer `i`'s output.
    buf_of: Vec<usize>,
    /// Scratch of the conv layers: patch matrix, its gradient, products (see `conv::Geom::scratch`).
    col: Vec<f32>,
    dcol: Vec<f32>,
    conv_t: Vec<f32>,
    phases: Vec<f32>,
    /// Where each row of an implicit GEMM's right operand starts (see `gather_gemm`); `col` and `conv_t`
    /// also hold a feature-major dense run's transposed input and output (see `dense_run`).
    taps: Vec<usize>,
    /// `Some((skip, features))` for a buffer that the last forward pass left feature-major (`features ×
    /// batch`, from `skip` on, cache-line aligned): the inner buffers of a dense run. `backward` turns them
    /// sample-major first.
    feature_major: Vec<Option<(usize, usize)>>,
    /// The last forward pass read its (feature-major) input in place instead of copying it into
    /// `bufs[0]`: [`restore_input`](Self::restore_input) must put it there before a backward pass.
    input_missing: bool,
    grad: [Vec<f32>; 2],
    /// Batch of the last forward pass; `None` before the first one.
    batch: Option<usize>,
}

/// Grows `v` to at least `n` values (never shrinks, so steady state allocates nothing) and returns `v[..n]`.
fn sized<T: Clone + Default>(v: &mut Vec<T>, n: usize) -> &mut [T] {
    if v.len() < n {
        v.resize(n, T::default());
    }
    &mut v[..n]
}

impl Workspace {
    pub fn new(spec: &Spec) -> Workspace {
        let mut buf_of = Vec::with_capacity(spec.layers().len());
        let mut n_bufs = 1;
        for l in spec.layers() {
            match l.layer {
                Layer::Linear { .. } | Layer::Conv2d { .. } => {
                    buf_of.push(n_bufs);
                    n_bufs += 1;
                }
                Layer::Act(_) | Layer::Flatten => buf_of.push(buf_of.last().copied().unwrap_or(0)),
            }
        }
        Workspace {
            spec: spec.clone(),
            bufs: vec![Vec::new(); n_bufs],
            buf_of,
            col: Vec::new(),
            dcol: Vec::new(),
            conv_t: Vec::new(),
            phases: Vec::new(),
            taps: Vec::new(),
            feature_major: vec![None; n_bufs],
            input_missing: false,
            grad: [Vec::new(), Vec::new()],
            batch: None,
        }
    }

    /// The spec this workspace was made for.
    pub fn spec(&self) -> &Spec {
        &self.spec
    }

    fn check_spec(&self, spec: &Spec) -> Result<(), NnError> {
        if *spec == self.spec {
            Ok(())
        } else {
            Err(NnError::WrongSpec)
        }
    }

    fn input_buf(&self, i: usize) -> usize {
        if i == 0 { 0 } else { self.buf_of[i - 1] }
    }

    /// Runs the network on `batch` samples (`input` is `batch × spec.input_size()`, sample-major) and
    /// returns the output, `batch × spec.output_size()`.
    pub fn forward(
        &mut self,
        spec: &Spec,
        params: &[f32],
        input: &[f32],
        batch: usize,
    ) -> Result<&[f32], NnError> {
        self.forward_input(spec, params, Input::F32(input), batch, false)?;
        Ok(self.output())
    }

    /// [`forward`](Self::forward) on `u8` pixels (`batch × spec.input_size()`, sample-major), which the
    /// network reads as `x / 255`: they are scaled as they are packed into its input buffer, so the
    /// caller's frames (a rollout in shared memory) are read in place and never copied to `f32`. The
    /// result, and a [`backward`](Self::backward) after it, equal those of `forward` on `x as f32 / 255.0`
    /// bit for bit.
    pub fn forward_u8(
        &mut self,
        spec: &Spec,
        params: &[f32],
        input: &[u8],
        batch: usize,
    ) -> Result<&[f32], NnError> {
        self.forward_input(spec, params, Input::U8(input), batch, false)?;
        Ok(self.output())
    }

    /// [`forward`](Self::forward) for any [`Input`], and for a network feeding or fed by another one (an
    /// actor-critic's trunk and heads): the input may be feature-major (`input_size × batch`), and with
    /// `keep_fm` an output that a feature-major dense run computed stays so (`output_size × batch`)
    /// instead of being transposed back. Returns the output and whether it is feature-major;
    /// [`output`](Self::output) is sample-major only after a call that returned `false`. A feature-major
    /// input that a dense run reads is not copied: a backward pass then needs
    /// [`restore_input`](Self::restore_input) first.
    pub(crate) fn forward_input(
        &mut self,
        spec: &Spec,
        params: &[f32],
        input: Input<'_>,
        batch: usize,
        keep_fm: bool,
    ) -> Result<(&[f32], bool), NnError> {
        self.check_spec(spec)?;
        NnError::check_len("params", spec.num_params(), params.len())?;
        NnError::check_len("input", batch * spec.input_size(), input.len())?;
        self.batch = None;
        let layers = spec.layers();
        // With the AVX-512 convolution, each run of conv layers goes through all its layers one sample
        // at a time (`conv_run`), and copies its input sample by sample too.
        let depth_first = gather_gemm::available();
        let run_end = |i: usize| {
            let mut j = i;
            while depth_first
                && layers
                    .get(j)
                    .is_some_and(|l| matches!(l.layer, Layer::Conv2d { .. }))
            {
                j += 1;
                if layers.get(j).is_some_and(|l| matches!(l.layer, Layer::Act(_))) {
                    j += 1;
                }
            }
            j
        };
        // With AVX-512, a run of dense layers (each optionally followed by an activation) at batches of 8
        // to 96 goes feature-major through all of them (`dense_run`); `fm` says whether the run's input
        // is feature-major already.
        let dense_end = |i: usize, mut fm: bool| {
            let mut j = i;
            while layers.get(j).is_some_and(|l| {
                matches!(l.layer, Layer::Linear { .. })
                    && linalg::feature_major(batch, l.input.c, l.output.c, fm)
            }) {
                (j, fm) = (j + 1, true);
                if layers.get(j).is_some_and(|l| matches!(l.layer, Layer::Act(_))) {
                    j += 1;
                }
            }
            j
        };
        self.feature_major.fill(None);
        let in_size = spec.input_size();
        // Read in place by the first dense run (an actor-critic's head over the trunk's features).
        let input_fm = input.feature_major();
        let in_place = input_fm.is_some() && dense_end(0, true) > 0;
        self.input_missing = in_place;
        match input_fm {
            Some(x) if !in_place => transpose(x, in_size, batch, sized(&mut self.bufs[0], x.len())),
            Some(_) => {}
            None => {
                let buf0 = sized(&mut self.bufs[0], input.len());
                if run_end(0) == 0 {
                    input.pack(0, buf0, spec.input());
                }
            }
        }
        // A conv layer applies the ReLU that follows it as it stores its output (one pass over the
        // output less); that ReLU layer is then skipped. Backward reads the same buffer either way.
        let mut fused = false;
        let mut skip_to = 0;
        for (i, l) in layers.iter().enumerate() {
            if std::mem::take(&mut fused) || i < skip_to {
                continue;
            }
            let end = run_end(i);
            if end > i {
                self.conv_run(spec, params, input, i..end, batch);
                skip_to = end;
                continue;
            }
            let fm_in = (in_place && i == 0) || self.feature_major[self.input_buf(i)].is_some();
            let end = dense_end(i, fm_in);
            if end > i {
                let keep = keep_fm && end == layers.len();
                let outer = input_fm.filter(|_| in_place && i == 0);
                self.dense_run(spec, params, i..end, batch, outer, keep);
                skip_to = end;
                continue;
            }
            let (src, dst) = (self.input_buf(i), self.buf_of[i]);
            let out_len = batch * l.output.size();
            match l.layer {
                Layer::Linear { .. } => {
                    let (x, y) = two(&mut self.bufs, src, dst);
                    let (w, b) = (&params[l.weights.clone()], &params[l.bias.clone()]);
                    let x = &x[..batch * l.input.size()];
                    linear_forward(x, w, b, sized(y, out_len), batch, l.input.c);
                }
                Layer::Conv2d { .. } => {
                    let g = Geom::of(l);
                    let (x, y) = two(&mut self.bufs, src, dst);
                    let (w, b) = (&params[l.weights.clone()], &params[l.bias.clone()]);
                    let (nc, nt, np) = g.scratch(batch);
                    let (col, t) = (sized(&mut self.col, nc), sized(&mut self.conv_t, nt));
                    let (xp, taps) = (sized(&mut self.phases, np), sized(&mut self.taps, g.kk()));
                    let next = spec.layers().get(i + 1).map(|n| n.layer);
                    fused = next == Some(Layer::Act(Activation::Relu));
                    conv::forward(&g, x, w, b, sized(y, out_len), col, t, xp, taps, fused, batch);
                }
                Layer::Act(a) => activation::forward(a, &mut self.bufs[dst][..out_len]),
                Layer::Flatten => {}
            }
        }
        self.batch = Some(batch);
        Ok(self.last_output())
    }

    /// The output of the last forward pass and whether it is feature-major (empty before the first).
    pub(crate) fn last_output(&self) -> (&[f32], bool) {
        let last = self.buf_of.last().copied().unwrap_or(0);
        let n = self.batch.unwrap_or(0) * self.spec.output_size();
        match self.feature_major[last] {
            Some((skip, _)) => (&self.bufs[last][skip..][..n], true),
            None => (&self.bufs[last][..n], false),
        }
    }

    /// Gives a workspace whose last forward pass read its feature-major input in place (see
    /// [`forward_input`](Self::forward_input)) that input again, for the backward pass; otherwise (or if
    /// `input` is not of that pass's length) does nothing.
    pub(crate) fn restore_input(&mut self, input: &[f32]) {
        let n = self.batch.unwrap_or(0) * self.spec.input_size();
        if self.input_missing && input.len() == n {
            sized(&mut self.bufs[0], n).copy_from_slice(input);
            self.feature_major[0] = Some((0, self.spec.input_size()));
            self.input_missing = false;
        }
    }

    /// Layers `run` (conv layers, each optionally followed by an activation; AVX-512 only) of a forward
    /// pass, sample by sample through all of them: each layer then reads the previous one's output for
    /// that sample from L2, not a batch-sized buffer from memory (the Nature CNN's conv1 output is 7.7 MB
    /// at batch 64). A run that starts at the input also copies the input sample by sample.
    fn conv_run(&mut self, spec: &Spec, params: &[f32], input: Input<'_>, run: Range<usize>, batch: usize) {
        let layers = &spec.layers()[run.clone()];
        let (mut n_taps, mut n_phases, mut n_weights) = (0, 0, 0);
        for l in layers.iter().filter(|l| matches!(l.layer, Layer::Conv2d { .. })) {
            let g = Geom::of(l);
            n_taps += g.kk();
            n_phases = n_phases.max(g.phase_size());
            n_weights += l.weights.len();
        }
        // Each layer's tap offsets and packed weights, made once for the whole batch.
        let (taps, wp) = (sized(&mut self.taps, n_taps), sized(&mut self.col, n_weights));
        let (mut t0, mut w0) = (0, 0);
        for l in layers.iter().filter(|l| matches!(l.layer, Layer::Conv2d { .. })) {
            let g = Geom::of(l);
            conv::tap_offsets(&g, &mut taps[t0..t0 + g.kk()]);
            let n = l.weights.len();
            gather_gemm::pack_a(
                g.oc,
                g.kk(),
                &params[l.weights.clone()],
                g.kk(),
                &mut wp[w0..w0 + n],
            );
            (t0, w0) = (t0 + g.kk(), w0 + n);
        }
        let xp = sized(&mut self.phases, n_phases);
        for (i, l) in layers.iter().enumerate() {
            sized(
                &mut self.bufs[self.buf_of[run.start + i]],
                batch * l.output.size(),
            );
        }
        let in_size = spec.input_size();
        for s in 0..batch {
            if run.start == 0 {
                input.pack(
                    s * in_size,
                    &mut self.bufs[0][s * in_size..][..in_size],
                    spec.input(),
                );
            }
            let (mut t0, mut w0) = (0, 0);
            let mut fused = false;
            for (k, l) in layers.iter().enumerate() {
                let i = run.start + k;
                // `input_buf(i)`, spelled out: `taps` and `xp` borrow other fields of `self`.
                let src = if i == 0 { 0 } else { self.buf_of[i - 1] };
                let dst = self.buf_of[i];
                let out = l.output.size();
                match l.layer {
                    Layer::Conv2d { .. } => {
                        let g = Geom::of(l);
                        let (x, y) = two(&mut self.bufs, src, dst);
                        let (w, b) = (&wp[w0..w0 + l.weights.len()], &params[l.bias.clone()]);
                        let next = layers.get(k + 1).map(|n| n.layer);
                        fused = next == Some(Layer::Act(Activation::Relu));
                        let (xs, ys) = (&x[s * g.in_size()..][..g.in_size()], &mut y[s * out..][..out]);
                        conv::forward_gather_sample(&g, xs, w, b, ys, xp, &taps[t0..t0 + g.kk()], fused);
                        (t0, w0) = (t0 + g.kk(), w0 + l.weights.len());
                    }
                    Layer::Act(a) if !std::mem::take(&mut fused) => {
                        activation::forward(a, &mut self.bufs[dst][s * out..][..out])
                    }
                    _ => {}
                }
            }
        }
    }

    /// Layers `run` (dense layers, each optionally followed by an activation; AVX-512 only) of a forward
    /// pass, feature-major: `hᵀ = act(W · xᵀ + b)` per layer with the batch along the vector lanes, so
    /// that the whole run costs at most one transpose in (into `col`, unless its input buffer is
    /// feature-major already) and one out (from `conv_t`; none with `keep_fm`). The bias and the
    /// activation are applied as the kernel stores its tile; the weights are read in place. The layers'
    /// feature-major outputs stay in their buffers, and `feature_major` says where.
    /// `outer`: the run's feature-major input when it is read in place (not from a buffer).
    fn dense_run(
        &mut self,
        spec: &Spec,
        params: &[f32],
        run: Range<usize>,
        batch: usize,
        mut outer: Option<&[f32]>,
        keep_fm: bool,
    ) {
        let layers = &spec.layers()[run.clone()];
        let widest = layers.iter().map(|l| l.input.c).max().unwrap_or(0);
        let src = self.input_buf(run.start);
        let off = sized(&mut self.taps, widest);
        // The feature-major input of the next layer: `None` for the transposed run input in `col`.
        let mut prev = None;
        if outer.is_none() && self.feature_major[src].is_some() {
            prev = Some(src);
        } else if outer.is_none() {
            let inp = layers[0].input.c;
            let xt = aligned(sized(&mut self.col, inp * batch + ALIGN_SLACK), inp * batch);
            transpose(&self.bufs[src][..batch * inp], batch, inp, xt);
        }
        let last = layers
            .iter()
            .rposition(|l| matches!(l.layer, Layer::Linear { .. }))
            .unwrap_or(0);
        for (k, l) in layers.iter().enumerate() {
            if !matches!(l.layer, Layer::Linear { .. }) {
                continue;
            }
            let (inp, out) = (l.input.c, l.output.c);
            let act = match layers.get(k + 1).map(|n| n.layer) {
                Some(Layer::Act(a)) => Some(a),
                _ => None,
            };
            let (w, b) = (&params[l.weights.clone()], &params[l.bias.clone()]);
            let dst = self.buf_of[run.start + k];
            let n = out * batch;
            // Split borrows: the input is `col` or an earlier buffer, the output a later buffer or `conv_t`.
            let (lo, hi) = self.bufs.split_at_mut(dst);
            let xt: &[f32] = match (outer.take(), prev) {
                (Some(x), _) => x,
                (None, None) => {
                    let skip = self.col.as_ptr().align_offset(64).min(ALIGN_SLACK);
                    &self.col[skip..][..inp * batch]
                }
                (None, Some(p)) => {
                    let (skip, _) = self.feature_major[p].expect("a dense run's buffers are feature-major");
                    &lo[p][skip..][..inp * batch]
                }
            };
            if k == last && !keep_fm {
                let yt = aligned(sized(&mut self.conv_t, n + ALIGN_SLACK), n);
                linalg::linear_fm(xt, w, b, yt, batch, inp, off, act);
                transpose(yt, out, batch, sized(&mut hi[0], n));
            } else {
                let y = sized(&mut hi[0], n + ALIGN_SLACK);
                let skip = y.as_ptr().align_offset(64).min(ALIGN_SLACK);
                linalg::linear_fm(xt, w, b, &mut y[skip..][..n], batch, inp, off, act);
                self.feature_major[dst] = Some((skip, out));
                prev = Some(dst);
            }
        }
    }

    /// Turns the buffers the last forward pass left feature-major (see `dense_run`) sample-major, as
    /// the backward pass reads them.
    fn tape_sample_major(&mut self, batch: usize) {
        for (buf, fm) in self.bufs.iter_mut().zip(&mut self.feature_major) {
            if let Some((skip, features)) = fm.take() {
                let n = features * batch;
                let t = sized(&mut self.dcol, n);
                transpose(&buf[skip..][..n], features, batch, t);
                buf[..n].copy_from_slice(t);
            }
        }
    }

    /// The output of the last forward pass (empty before the first).
    pub fn output(&self) -> &[f32] {
        let n = self.batch.unwrap_or(0) * self.spec.output_size();
        let last = self.buf_of.last().copied().unwrap_or(0);
        &self.bufs[last][..n]
    }

    /// Adds d(loss)/d(params) to `grads`, given `grad_out` = d(loss)/d(output) of the last forward pass
    /// (same length as its output). `grads` is accumulated into, not overwritten: zero it per step.
    pub fn backward(
        &mut self,
        spec: &Spec,
        params: &[f32],
        grad_out: &[f32],
        grads: &mut [f32],
    ) -> Result<(), NnError> {
        self.backward_impl(spec, params, grad_out, grads, false)
            .map(|_| ())
    }

    /// [`backward`](Self::backward), and also returns d(loss)/d(input) (`batch × input_size`): what a
    /// head passes back into a shared trunk.
    pub fn backward_input(
        &mut self,
        spec: &Spec,
        params: &[f32],
        grad_out: &[f32],
        grads: &mut [f32],
    ) -> Result<&[f32], NnError> {
        let cur = self.backward_impl(spec, params, grad_out, grads, true)?;
        let n = self.batch.unwrap_or(0) * spec.input_size();
        Ok(&self.grad[cur][..n])
    }

    /// Returns which `grad` buffer holds the input gradient (when `want_dx`).
    fn backward_impl(
        &mut self,
        spec: &Spec,
        params: &[f32],
        grad_out: &[f32],
        grads: &mut [f32],
        want_dx: bool,
    ) -> Result<usize, NnError> {
        self.check_spec(spec)?;
        let batch = self.batch.ok_or(NnError::NoForward)?;
        NnError::check_len("params", spec.num_params(), params.len())?;
        NnError::check_len("grads", spec.num_params(), grads.len())?;
        NnError::check_len("grad_out", batch * spec.output_size(), grad_out.len())?;
        if self.input_missing {
            return Err(NnError::NoForward);
        }
        self.tape_sample_major(batch);
        let mut cur = 0;
        sized(&mut self.grad[0], grad_out.len()).copy_from_slice(grad_out);
        // Below the first parameterised layer, gradients are only needed if the caller wants d(input).
        let first_param = spec.layers().iter().position(|l| l.has_params());
        for (i, l) in spec.layers().iter().enumerate().rev() {
            if !want_dx && first_param.is_none_or(|f| i < f) {
                break;
            }
            let need_dx = want_dx || first_param.is_some_and(|f| f < i);
            let out_len = batch * l.output.size();
            let in_len = batch * l.input.size();
            match l.layer {
                Layer::Act(a) => {
                    activation::backward(
                        a,
                        &self.bufs[self.buf_of[i]][..out_len],
                        &mut self.grad[cur][..out_len],
                    );
                }
                Layer::Flatten => {}
                Layer::Linear { .. } | Layer::Conv2d { .. } => {
                    let x = &self.bufs[self.input_buf(i)][..in_len];
                    let w = &params[l.weights.clone()];
                    let (gw, gb) = grads[l.weights.start..l.bias.end].split_at_mut(l.weights.len());
                    let [g0, g1] = &mut self.grad;
                    let (dy, dx) = if cur == 0 { (g0, g1) } else { (g1, g0) };
                    let dx = if need_dx { Some(sized(dx, in_len)) } else { None };
                    if matches!(l.layer, Layer::Linear { .. }) {
                        linear_backward(x, w, &dy[..out_len], gw, gb, dx, batch, l.input.c);
                    } else {
                        let g = Geom::of(l);
                        let (nc, nt, np) = g.scratch(batch);
                        let (col, t) = (sized(&mut self.col, nc), sized(&mut self.conv_t, nt));
                        let (xp, dcol) = (sized(&mut self.phases, np), sized(&mut self.dcol, nc));
                        conv::backward(&g, x, w, &dy[..out_len], gw, gb, dx, col, t, xp, dcol, batch);
                    }
                    if need_dx {
                        cur = 1 - cur;
                    }
                }
            }
        }
        Ok(cur)
    }
}

/// Two distinct buffers of `bufs`, the first shared and the second mutable.
fn two(bufs: &mut [Vec<f32>], src: usize, dst: usize) -> (&[f32], &mut Vec<f32>) {
    assert!(src < dst, "layer buffers are written in order");
    let (lo, hi) = bufs.split_at_mut(dst);
    (&lo[src], &mut hi[0])
}
