//! Finite-difference gradient checks for every layer and distribution term, and a regression that trains.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::init::normal;
use super::*;
use super::{activation, conv, gather_gemm, linalg};

fn randn(rng: &mut ChaCha8Rng, n: usize, scale: f64) -> Vec<f32> {
    (0..n).map(|_| (normal(rng) * scale) as f32).collect()
}

/// Compares `analytic` with central differences of `loss` at `x` (perturbed in place). With `kinks`
/// (ReLU), an entry whose one-sided differences disagree straddles a kink and is skipped; at most 5% may be.
fn check(
    what: &str,
    x: &mut [f32],
    analytic: &[f32],
    eps: f32,
    kinks: bool,
    mut loss: impl FnMut(&[f32]) -> f64,
) {
    assert_eq!(x.len(), analytic.len());
    let (mut skipped, mut checked) = (0, 0);
    for i in 0..x.len() {
        let orig = x[i];
        let l0 = loss(x);
        x[i] = orig + eps;
        let lp = loss(x);
        x[i] = orig - eps;
        let lm = loss(x);
        x[i] = orig;
        let h = eps as f64;
        let (fwd, bwd) = ((lp - l0) / h, (l0 - lm) / h);
        // A ReLU network is piecewise linear: away from kinks both one-sided slopes agree to rounding.
        if kinks && (fwd - bwd).abs() > 2e-3 {
            skipped += 1;
            continue;
        }
        let numeric = (lp - lm) / (2.0 * h);
        let a = analytic[i] as f64;
        let tol = 2e-3 + 1e-2 * numeric.abs().max(a.abs());
        assert!(
            (a - numeric).abs() <= tol,
            "{what}[{i}]: analytic {a}, numeric {numeric}"
        );
        checked += 1;
    }
    assert!(
        skipped * 20 <= x.len(),
        "{what}: {skipped} of {} entries straddle a kink",
        x.len()
    );
    assert!(checked > 0);
}

/// d(Σ r·output)/d(params) and d/d(input) of `spec` against finite differences.
fn grad_check_spec(name: &str, spec: &Spec, batch: usize, kinks: bool) {
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let mut params = randn(&mut rng, spec.num_params(), 0.5);
    let mut input = randn(&mut rng, batch * spec.input_size(), 1.0);
    let r = randn(&mut rng, batch * spec.output_size(), 1.0);
    let mut ws = Workspace::new(spec);
    let mut grads = vec![0.0; spec.num_params()];
    ws.forward(spec, &params, &input, batch).unwrap();
    let d_input = ws.backward_input(spec, &params, &r, &mut grads).unwrap().to_vec();
    let mut loss_ws = Workspace::new(spec);
    let mut loss = |p: &[f32], x: &[f32]| -> f64 {
        let y = loss_ws.forward(spec, p, x, batch).unwrap();
        y.iter().zip(&r).map(|(&y, &r)| y as f64 * r as f64).sum()
    };
    let fixed_input = input.clone();
    check(&format!("{name} params"), &mut params, &grads, 3e-3, kinks, |p| {
        loss(p, &fixed_input)
    });
    let fixed_params = params.clone();
    check(&format!("{name} input"), &mut input, &d_input, 3e-3, kinks, |x| {
        loss(&fixed_params, x)
    });
    // backward() without the input gradient must give the same parameter gradients.
    let mut g2 = vec![0.0; spec.num_params()];
    ws.forward(spec, &params, &fixed_input, batch).unwrap();
    ws.backward(spec, &params, &r, &mut g2).unwrap();
    assert_eq!(grads, g2, "{name}: backward and backward_input disagree");
}

#[test]
fn grad_check_mlp_each_activation() {
    for (act, kinks) in [
        (Activation::Tanh, false),
        (Activation::Relu, true),
        (Activation::Elu, false),
    ] {
        // Batch 3 takes the matrix-vector path, batch 9 the GEMM path.
        for batch in [3, 9] {
            let spec = Spec::mlp(5, &[7, 6], 3, act).unwrap();
            grad_check_spec(&format!("{act:?} b{batch}"), &spec, batch, kinks);
        }
    }
}

#[test]
fn grad_check_conv_strides_and_paddings() {
    let specs = [
        (
            "same s1 + valid",
            Spec::new(Shape::image(2, 7, 6))
                .conv2d(3, 3, 1, Padding::Same)
                .tanh()
                .conv2d(4, 2, 1, Padding::Valid),
        ),
        (
            "same s2 + elu",
            Spec::new(Shape::image(2, 7, 6))
                .conv2d(3, 3, 2, Padding::Same)
                .elu()
                .conv2d(2, 2, 1, Padding::Same),
        ),
        (
            "valid s2 + relu",
            Spec::new(Shape::image(1, 9, 8))
                .conv2d(3, 4, 2, Padding::Valid)
                .relu()
                .conv2d(2, 3, 1, Padding::Valid),
        ),
        // Strides 3, 4 and 5 take the other phase-gather paths; k5 s3 `same` pads 1 top, 2 left.
        (
            "same k5 s3",
            Spec::new(Shape::image(2, 8, 7))
                .conv2d(2, 5, 3, Padding::Same)
                .tanh(),
        ),
        (
            "valid k4 s4",
            Spec::new(Shape::image(1, 13, 12))
                .conv2d(2, 4, 4, Padding::Valid)
                .tanh(),
        ),
        (
            "valid k5 s5",
            Spec::new(Shape::image(1, 11, 11))
                .conv2d(2, 5, 5, Padding::Valid)
                .elu(),
        ),
        // 16+ input channels take the per-tap GEMM forward path (checked against the im2col backward pass):
        // strided with padding, direct, strided valid.
        (
            "taps same k3 s2",
            Spec::new(Shape::image(16, 5, 6))
                .conv2d(3, 3, 2, Padding::Same)
                .tanh(),
        ),
        (
            "taps direct k2",
            Spec::new(Shape::image(16, 4, 5))
                .conv2d(2, 2, 1, Padding::Valid)
                .tanh(),
        ),
        (
            "taps valid k4 s2 relu",
            Spec::new(Shape::image(16, 7, 6))
                .conv2d(2, 4, 2, Padding::Valid)
                .relu(),
        ),
    ];
    for (name, b) in specs {
        let spec = b.flatten().linear(3).build().unwrap();
        let kinks = name.contains("relu");
        grad_check_spec(name, &spec, 2, kinks);
        // The portable forward path too, as on a CPU without AVX-512 (the same path when this one lacks it).
        portable(|| grad_check_spec(name, &spec, 2, kinks));
    }
}

/// At batch 4 and at batch 17, where (with AVX-512) the trunk and heads run feature-major.
#[test]
fn grad_check_actor_critic_shared_and_separate() {
    for (shared, batch) in [(true, 4), (false, 4), (true, 17), (false, 17)] {
        let head = PolicyHead::Gaussian { dims: 2 };
        let ac = ActorCritic::mlp(3, &[6, 5], Activation::Tanh, head, shared).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let mut params = randn(&mut rng, ac.num_params(), 0.5);
        let obs = randn(&mut rng, batch * 3, 1.0);
        let (rp, rv) = (randn(&mut rng, batch * 2, 1.0), randn(&mut rng, batch, 1.0));
        let mut ws = ActorCriticWorkspace::new(&ac);
        let mut grads = vec![0.0; ac.num_params()];
        ws.forward(&ac, &params, &obs, batch).unwrap();
        ws.backward(&ac, &params, &rp, &rv, &mut grads).unwrap();
        assert!(grads[ac.log_std_params()].iter().all(|&g| g == 0.0));
        let mut loss_ws = ActorCriticWorkspace::new(&ac);
        check(
            &format!("actor-critic shared={shared} b{batch}"),
            &mut params,
            &grads,
            3e-3,
            false,
            |p| {
                let (pol, val) = loss_ws.forward(&ac, p, &obs, batch).unwrap();
                let a: f64 = pol.iter().zip(&rp).map(|(&y, &r)| y as f64 * r as f64).sum();
                a + val
                    .iter()
                    .zip(&rv)
                    .map(|(&y, &r)| y as f64 * r as f64)
                    .sum::<f64>()
            },
        );
    }
}

#[test]
fn grad_check_categorical_log_prob_and_entropy() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (batch, n) = (3, 4);
    let mut logits = randn(&mut rng, batch * n, 2.0);
    let actions = [0usize, 3, 2];
    let c = randn(&mut rng, batch, 1.0);
    let mut d = vec![0.0; batch * n];
    categorical::log_prob_backward(&logits, n, &actions, &c, &mut d).unwrap();
    check("categorical log_prob", &mut logits, &d, 1e-3, false, |z| {
        let mut out = vec![0.0; batch];
        categorical::log_prob(z, n, &actions, &mut out).unwrap();
        out.iter().zip(&c).map(|(&o, &c)| o as f64 * c as f64).sum()
    });
    let mut d = vec![0.0; batch * n];
    categorical::entropy_backward(&logits, n, &c, &mut d).unwrap();
    check("categorical entropy", &mut logits, &d, 1e-3, false, |z| {
        let mut out = vec![0.0; batch];
        categorical::entropy(z, n, &mut out).unwrap();
        out.iter().zip(&c).map(|(&o, &c)| o as f64 * c as f64).sum()
    });
}

#[test]
fn categorical_values_sampling_and_errors() {
    let logits = [0.0, (3.0f32).ln(), 5.0, 0.0];
    let mut lp = [0.0; 2];
    categorical::log_prob(&logits, 2, &[1, 0], &mut lp).unwrap();
    assert!((lp[0] - 0.75f32.ln()).abs() < 1e-6);
    let mut h = [0.0; 2];
    categorical::entropy(&logits, 2, &mut h).unwrap();
    let want = -(0.25f32 * 0.25f32.ln() + 0.75 * 0.75f32.ln());
    assert!((h[0] - want).abs() < 1e-6);
    let mut a = [0; 2];
    categorical::argmax(&logits, 2, &mut a).unwrap();
    assert_eq!(a, [1, 0]);
    // Sampling frequencies follow the probabilities (0.25 / 0.75).
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let mut ones = 0;
    let mut one = [0usize];
    for _ in 0..20_000 {
        categorical::sample(&logits[..2], 2, &mut rng, &mut one).unwrap();
        ones += one[0];
    }
    assert!((ones as f64 / 20_000.0 - 0.75).abs() < 0.015, "{ones}");
    let e = categorical::log_prob(&logits, 2, &[2, 0], &mut lp).unwrap_err();
    assert_eq!(
        e,
        NnError::BadAction {
            row: 0,
            action: 2,
            num_actions: 2
        }
    );
}

#[test]
fn grad_check_gaussian_log_prob_and_entropy() {
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let (batch, dims) = (4, 3);
    let mut mean = randn(&mut rng, batch * dims, 1.0);
    let mut log_std = vec![-0.5, 0.3, 1.0];
    let actions = randn(&mut rng, batch * dims, 1.5);
    let c = randn(&mut rng, batch, 1.0);
    let (mut dm, mut ds) = (vec![0.0; batch * dims], vec![0.0; dims]);
    gaussian::log_prob_backward(&mean, &log_std, &actions, &c, &mut dm, &mut ds).unwrap();
    let lp = |m: &[f32], s: &[f32]| -> f64 {
        let mut out = vec![0.0; batch];
        gaussian::log_prob(m, s, &actions, &mut out).unwrap();
        out.iter().zip(&c).map(|(&o, &c)| o as f64 * c as f64).sum()
    };
    let fixed_std = log_std.clone();
    check("gaussian log_prob d_mean", &mut mean, &dm, 1e-3, false, |m| {
        lp(m, &fixed_std)
    });
    let fixed_mean = mean.clone();
    check(
        "gaussian log_prob d_log_std",
        &mut log_std,
        &ds,
        1e-3,
        false,
        |s| lp(&fixed_mean, s),
    );
    let mut de = vec![0.0; dims];
    gaussian::entropy_backward(&log_std, 0.7, &mut de).unwrap();
    check("gaussian entropy", &mut log_std, &de, 1e-3, false, |s| {
        0.7 * gaussian::entropy(s) as f64
    });
}

#[test]
fn gaussian_clips_log_std_and_samples_with_its_std() {
    // Outside [-20, 2] the clipped value is used and no gradient passes.
    let (mut dm, mut ds) = ([0.0; 2], [0.0; 2]);
    gaussian::log_prob_backward(&[0.0, 0.0], &[3.0, -25.0], &[1.0, 1e-9], &[1.0], &mut dm, &mut ds).unwrap();
    assert_eq!(ds, [0.0, 0.0]);
    let mut de = [0.0; 2];
    gaussian::entropy_backward(&[3.0, 0.0], 1.0, &mut de).unwrap();
    assert_eq!(de, [0.0, 1.0]);
    assert!((gaussian::entropy(&[3.0]) - gaussian::entropy(&[2.0])).abs() < 1e-6);
    let mut lp = [0.0];
    gaussian::log_prob(&[0.0], &[0.0], &[0.0], &mut lp).unwrap();
    assert!((lp[0] + 0.918_938_5).abs() < 1e-6);
    // Sample mean and std match.
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let n = 20_000;
    let mut a = vec![0.0; n];
    gaussian::sample(&vec![1.0; n], &[0.5f32.ln()], &mut rng, &mut a).unwrap();
    let m = a.iter().map(|&v| v as f64).sum::<f64>() / n as f64;
    let sd = (a.iter().map(|&v| (v as f64 - m).powi(2)).sum::<f64>() / n as f64).sqrt();
    assert!((m - 1.0).abs() < 0.02 && (sd - 0.5).abs() < 0.02, "{m} {sd}");
}

/// Batches up to 8 take the matrix-vector path (blocked over 1024 inputs: 1500 has a block, a remainder
/// and a masked tail), batch 16 the GEMM path; every row agrees.
#[test]
fn small_batch_path_matches_gemm_path() {
    let spec = Spec::mlp(1500, &[33], 5, Activation::Tanh).unwrap();
    let params = spec.init(4, Gains::VALUE);
    let mut rng = ChaCha8Rng::seed_from_u64(4);
    let input = randn(&mut rng, 16 * 1500, 1.0);
    let mut ws = Workspace::new(&spec);
    let big = ws.forward(&spec, &params, &input, 16).unwrap().to_vec();
    for batch in [1, 2, 3, 4, 5, 8] {
        let small = ws.forward(&spec, &params, &input[..batch * 1500], batch).unwrap();
        for (a, b) in small.iter().zip(&big) {
            assert!(
                (a - b).abs() < 1e-4 * (1.0 + b.abs()),
                "batch {batch}: {a} vs {b}"
            );
        }
    }
}

#[test]
fn wrong_inputs_are_errors() {
    let spec = Spec::mlp(2, &[3], 1, Activation::Relu).unwrap();
    let other = Spec::mlp(2, &[4], 1, Activation::Relu).unwrap();
    let p = spec.init(0, Gains::VALUE);
    let mut ws = Workspace::new(&spec);
    let mut g = vec![0.0; spec.num_params()];
    assert_eq!(ws.backward(&spec, &p, &[0.0], &mut g), Err(NnError::NoForward));
    assert!(matches!(
        ws.forward(&spec, &p[1..], &[0.0; 2], 1),
        Err(NnError::Len { what: "params", .. })
    ));
    assert!(matches!(
        ws.forward(&spec, &p, &[0.0; 3], 1),
        Err(NnError::Len { what: "input", .. })
    ));
    assert_eq!(
        ws.forward(&other, &p, &[0.0; 2], 1).unwrap_err(),
        NnError::WrongSpec
    );
    // An empty batch is no error and gives no output (conv layers too).
    assert!(ws.forward(&spec, &p, &[], 0).unwrap().is_empty());
    let conv = Spec::new(Shape::image(16, 5, 5))
        .conv2d(2, 3, 1, Padding::Same)
        .flatten()
        .linear(2)
        .build();
    let conv = conv.unwrap();
    let pc = conv.init(0, Gains::VALUE);
    assert!(
        Workspace::new(&conv)
            .forward(&conv, &pc, &[], 0)
            .unwrap()
            .is_empty()
    );
    ws.forward(&spec, &p, &[0.0; 4], 2).unwrap();
    assert!(matches!(
        ws.backward(&spec, &p, &[0.0], &mut g),
        Err(NnError::Len { what: "grad_out", .. })
    ));
}

/// A 1-32-32-1 tanh MLP fits sin(x) on [-3, 3]: forward, backward and Adam together reach near-zero loss.
#[test]
fn regression_trains_to_near_zero_loss() {
    let spec = Spec::mlp(1, &[32, 32], 1, Activation::Tanh).unwrap();
    let mut params = spec.init(0, Gains::VALUE);
    let mut grads = vec![0.0; spec.num_params()];
    let mut adam = Adam::new(spec.num_params(), Adam::DEFAULT_EPS);
    let mut ws = Workspace::new(&spec);
    let n = 64;
    let x: Vec<f32> = (0..n).map(|i| -3.0 + 6.0 * i as f32 / (n - 1) as f32).collect();
    let y: Vec<f32> = x.iter().map(|v| v.sin()).collect();
    let mut d = vec![0.0; n];
    let mut mse = f32::MAX;
    let mut first = None;
    for step in 0..3000 {
        let out = ws.forward(&spec, &params, &x, n).unwrap();
        mse = out.iter().zip(&y).map(|(o, t)| (o - t) * (o - t)).sum::<f32>() / n as f32;
        first.get_or_insert(mse);
        d.iter_mut()
            .zip(out.iter().zip(&y))
            .for_each(|(d, (o, t))| *d = 2.0 * (o - t) / n as f32);
        grads.fill(0.0);
        ws.backward(&spec, &params, &d, &mut grads).unwrap();
        clip_grad_norm(&mut grads, 10.0);
        let lr = 1e-2 * (1.0 - step as f32 / 3000.0);
        adam.step(&mut params, &grads, lr).unwrap();
    }
    let first = first.unwrap();
    assert!(mse < 1e-3 && mse < first / 100.0, "mse {first} -> {mse}");
}

/// A conv layer big enough to be processed in chunks of 2 samples (K·out_h·in_w = 32·27·30; the last holds 1,
/// which takes the one-sample path) gives the same outputs and gradients as the samples run one at a time.
/// The small layers of the gradient checks take the several-samples path.
#[test]
fn chunked_conv_batch_matches_single_samples() {
    let spec = Spec::new(Shape::image(2, 30, 30))
        .conv2d(3, 4, 1, Padding::Valid)
        .tanh()
        .build()
        .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let params = randn(&mut rng, spec.num_params(), 0.3);
    let (batch, n_in, n_out) = (3, spec.input_size(), spec.output_size());
    let x = randn(&mut rng, batch * n_in, 1.0);
    let dy = randn(&mut rng, batch * n_out, 1.0);
    let mut ws = Workspace::new(&spec);
    let mut g = vec![0.0; spec.num_params()];
    let y = ws.forward(&spec, &params, &x, batch).unwrap().to_vec();
    let dx = ws.backward_input(&spec, &params, &dy, &mut g).unwrap().to_vec();
    let mut g1 = vec![0.0; spec.num_params()];
    for s in 0..batch {
        let ys = ws.forward(&spec, &params, &x[s * n_in..][..n_in], 1).unwrap();
        assert!(ys.iter().zip(&y[s * n_out..]).all(|(a, b)| (a - b).abs() < 1e-5));
        let dxs = ws
            .backward_input(&spec, &params, &dy[s * n_out..][..n_out], &mut g1)
            .unwrap();
        assert!(dxs.iter().zip(&dx[s * n_in..]).all(|(a, b)| (a - b).abs() < 1e-5));
    }
    assert!(
        g.iter()
            .zip(&g1)
            .all(|(a, b)| (a - b).abs() < 1e-3 * (1.0 + a.abs()))
    );
}

/// A convolution by its definition, in f64: `(output, Σ |w·x| per output)` for NCHW `x`, the second as the
/// scale of the rounding error a float32 sum may make.
fn naive_conv(l: &LayerInfo, x: &[f32], w: &[f32], b: &[f32], batch: usize) -> (Vec<f64>, Vec<f64>) {
    let Layer::Conv2d {
        kernel: k, stride: s, ..
    } = l.layer
    else {
        panic!("not a conv layer")
    };
    let (i, o) = (l.input, l.output);
    let (mut y, mut scale) = (Vec::new(), Vec::new());
    for n in 0..batch {
        for oc in 0..o.c {
            for oy in 0..o.h {
                for ox in 0..o.w {
                    let (mut acc, mut abs) = (b[oc] as f64, b[oc].abs() as f64);
                    for c in 0..i.c {
                        for ki in 0..k {
                            for kj in 0..k {
                                let iy = (oy * s + ki) as isize - l.pad_top as isize;
                                let ix = (ox * s + kj) as isize - l.pad_left as isize;
                                if iy < 0 || ix < 0 || iy as usize >= i.h || ix as usize >= i.w {
                                    continue;
                                }
                                let xv = x[((n * i.c + c) * i.h + iy as usize) * i.w + ix as usize];
                                let t = w[((oc * i.c + c) * k + ki) * k + kj] as f64 * xv as f64;
                                acc += t;
                                abs += t.abs();
                            }
                        }
                    }
                    y.push(acc);
                    scale.push(abs);
                }
            }
        }
    }
    (y, scale)
}

/// The implicit-GEMM (AVX-512) convolution forward and the portable one (im2col / per-tap GEMMs) against
/// [`naive_conv`] on shapes that hit every edge: strides 1 to 4, both paddings, channel counts that are
/// not multiples of 8 or 16 (partial row tiles), output widths that leave partial column vectors and
/// padding columns inside a vector, 16+ input channels, batch 1 and 3, with and without the fused ReLU.
#[test]
fn conv_forward_paths_match_naive_convolution() {
    let shapes = [
        // (in c, h, w, out c, k, stride, padding)
        (3, 13, 17, 5, 3, 2, Padding::Same),
        (1, 20, 23, 9, 5, 3, Padding::Valid),
        (17, 9, 11, 19, 2, 1, Padding::Same),
        (2, 30, 37, 13, 4, 4, Padding::Valid),
        (20, 7, 40, 33, 3, 1, Padding::Valid),
        (1, 100, 160, 32, 8, 4, Padding::Valid),
        (32, 12, 19, 64, 4, 2, Padding::Valid),
        (5, 3, 3, 1, 3, 1, Padding::Same),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let mut checked_gather = false;
    for (c, h, w, oc, k, s, pad) in shapes {
        let spec = Spec::new(Shape::image(c, h, w))
            .conv2d(oc, k, s, pad)
            .build()
            .unwrap();
        let l = &spec.layers()[0];
        let g = conv::Geom::of(l);
        let p = randn(&mut rng, spec.num_params(), 0.5);
        let (wt, b) = (&p[l.weights.clone()], &p[l.bias.clone()]);
        for batch in [1, 3] {
            let x = randn(&mut rng, batch * spec.input_size(), 1.0);
            let (want, scale) = naive_conv(l, &x, wt, b, batch);
            let (nc, nt, np) = g.scratch(batch);
            // NaN scratch: a value that should have been written (or zeroed) but was not shows up.
            let (mut col, mut t, mut xp) = (vec![f32::NAN; nc], vec![f32::NAN; nt], vec![f32::NAN; np]);
            let mut taps = vec![0; g.kk()];
            let n_out = batch * spec.output_size();
            for relu in [false, true] {
                let same = |what: &str, y: &[f32]| {
                    assert_eq!(y.len(), want.len());
                    for (j, (&got, (&r, &sc))) in y.iter().zip(want.iter().zip(&scale)).enumerate() {
                        let r = if relu { r.max(0.0) } else { r };
                        assert!(
                            (got as f64 - r).abs() <= 1e-5 * sc + 1e-7,
                            "{what} {c}x{h}x{w} -> {oc} k{k} s{s} {pad:?} b{batch} relu {relu}: \
                             y[{j}] = {got}, want {r}"
                        );
                    }
                };
                let mut y = vec![f32::NAN; n_out];
                xp.fill(f32::NAN);
                conv::forward_portable(&g, &x, wt, b, &mut y, &mut col, &mut t, &mut xp, batch);
                if relu {
                    activation::forward(Activation::Relu, &mut y);
                }
                same("portable", &y);
                if gather_gemm::available() {
                    let mut y = vec![f32::NAN; n_out];
                    xp.fill(f32::NAN);
                    conv::forward_gather(&g, &x, wt, b, &mut y, &mut xp, &mut taps, &mut col, relu, batch);
                    same("implicit GEMM", &y);
                    checked_gather = true;
                }
                // What the workspace runs on this CPU, with the ReLU fused when one follows.
                let mut y = vec![f32::NAN; n_out];
                xp.fill(f32::NAN);
                conv::forward(
                    &g, &x, wt, b, &mut y, &mut col, &mut t, &mut xp, &mut taps, relu, batch,
                );
                same("dispatched", &y);
            }
        }
    }
    // Without AVX-512F (CI machines may lack it) only the portable path exists and was checked.
    assert_eq!(checked_gather, gather_gemm::available());
}

/// The dense layer's AVX-512 path (`yᵀ = W·xᵀ` on the implicit-GEMM kernel, blocked over the inputs) and
/// its portable path against an f64 product, on layers large enough for the AVX-512 path: input counts
/// with a remainder block and a tail that is not a multiple of 16, output counts that leave partial row
/// tiles, and batches that give one, two and three column tiles with masked lanes.
#[test]
fn linear_forward_paths_match_f64_product() {
    let mut rng = ChaCha8Rng::seed_from_u64(12);
    let mut checked_gather = false;
    for (inp, out) in [(1500, 67), (2100, 40), (9216, 13)] {
        let w = randn(&mut rng, inp * out, 0.05);
        let b = randn(&mut rng, out, 0.5);
        for batch in [8, 13, 64, 100] {
            let x = randn(&mut rng, batch * inp, 1.0);
            let same = |what: &str, y: &[f32]| {
                for r in 0..batch {
                    for o in 0..out {
                        let (xr, wo) = (&x[r * inp..][..inp], &w[o * inp..][..inp]);
                        let want =
                            b[o] as f64 + xr.iter().zip(wo).map(|(&a, &c)| a as f64 * c as f64).sum::<f64>();
                        let scale = b[o].abs() as f64
                            + xr.iter()
                                .zip(wo)
                                .map(|(&a, &c)| (a * c).abs() as f64)
                                .sum::<f64>();
                        let got = y[r * out + o] as f64;
                        assert!(
                            (got - want).abs() <= 1e-5 * scale + 1e-7,
                            "{what} {inp}->{out} b{batch}: y[{r}][{o}] = {got}, want {want}"
                        );
                    }
                }
            };
            let mut y = vec![f32::NAN; batch * out];
            linalg::linear_forward(&x, &w, &b, &mut y, batch, inp);
            same("portable", &y);
            if linalg::feature_major(batch, inp, out, false) {
                let (mut xt, mut yt, mut off) =
                    (vec![0.0; inp * batch], vec![0.0; out * batch], vec![0; inp]);
                linalg::transpose(&x, batch, inp, &mut xt);
                linalg::linear_fm(&xt, &w, &b, &mut yt, batch, inp, &mut off, None);
                let mut y = vec![f32::NAN; batch * out];
                linalg::transpose(&yt, out, batch, &mut y);
                same("feature-major", &y);
                checked_gather = true;
            }
        }
    }
    assert_eq!(
        checked_gather,
        gather_gemm::available(),
        "these layers take the AVX-512 path exactly when the CPU has it"
    );
}

/// Runs `f` with the AVX-512 paths switched off on this thread, as on a CPU without AVX-512.
fn portable<R>(f: impl FnOnce() -> R) -> R {
    gather_gemm::FORCE_PORTABLE.with(|p| p.set(true));
    let r = f();
    gather_gemm::FORCE_PORTABLE.with(|p| p.set(false));
    r
}

/// The workspace's forward pass (with AVX-512: conv layers sample by sample through the whole conv run,
/// ReLU fused into the conv store, a tanh applied per sample) against the layers run one by one over the
/// batch on the portable paths.
#[test]
fn workspace_forward_matches_portable_layers() {
    let spec = Spec::new(Shape::image(3, 23, 21))
        .conv2d(17, 4, 2, Padding::Valid)
        .relu()
        .conv2d(9, 3, 1, Padding::Same)
        .tanh()
        .conv2d(18, 2, 1, Padding::Valid)
        .flatten()
        .linear(7)
        .relu()
        .build()
        .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(13);
    let params = randn(&mut rng, spec.num_params(), 0.3);
    let mut ws = Workspace::new(&spec);
    for (batch, force_portable) in [(1, false), (3, false), (1, true), (3, true)] {
        let x = randn(&mut rng, batch * spec.input_size(), 1.0);
        let got = if force_portable {
            portable(|| ws.forward(&spec, &params, &x, batch).unwrap().to_vec())
        } else {
            ws.forward(&spec, &params, &x, batch).unwrap().to_vec()
        };
        let mut cur = x.clone();
        for l in spec.layers() {
            let (w, b) = (&params[l.weights.clone()], &params[l.bias.clone()]);
            let mut next = vec![0.0; batch * l.output.size()];
            match l.layer {
                Layer::Conv2d { .. } => {
                    let g = conv::Geom::of(l);
                    let (nc, nt, np) = g.scratch(batch);
                    let (mut col, mut t, mut xp) = (vec![0.0; nc], vec![0.0; nt], vec![0.0; np]);
                    conv::forward_portable(&g, &cur, w, b, &mut next, &mut col, &mut t, &mut xp, batch);
                }
                Layer::Linear { .. } => linalg::linear_forward(&cur, w, b, &mut next, batch, l.input.c),
                Layer::Act(a) => {
                    next.copy_from_slice(&cur);
                    activation::forward(a, &mut next);
                }
                Layer::Flatten => next.copy_from_slice(&cur),
            }
            cur = next;
        }
        assert_eq!(got.len(), cur.len());
        for (j, (a, b)) in got.iter().zip(&cur).enumerate() {
            assert!(
                (a - b).abs() <= 1e-5 * (1.0 + b.abs()),
                "b{batch} portable {force_portable}: y[{j}] = {a}, want {b}"
            );
        }
    }
}

/// Asserts `got` and `want` agree to float rounding: relative to each value, and to the largest one (a
/// sum over the batch can cancel to far below its terms, which were rounded in a different order).
fn assert_close(what: &str, got: &[f32], want: &[f32]) {
    assert_eq!(got.len(), want.len(), "{what}: lengths");
    let largest = want.iter().fold(0.0f32, |m, v| m.max(v.abs()));
    for (j, (a, b)) in got.iter().zip(want).enumerate() {
        assert!(
            (a - b).abs() <= 1e-5 * (1.0 + b.abs()) + 1e-6 * largest,
            "{what}[{j}] = {a}, want {b} (largest {largest})"
        );
    }
}

/// Dense runs feature-major (with AVX-512: `hᵀ = W·xᵀ` through the whole run, bias and activation in
/// the kernel's store, the inner buffers transposed back only for the backward pass) against the
/// portable path: outputs, parameter gradients and input gradients, for feature counts that are not
/// multiples of 16, heads of 1 to 3 outputs, odd batches (partial vectors) up to the largest
/// feature-major batch and one past it, and a layer large enough to be blocked over its inputs at
/// batch 8.
#[test]
fn dense_runs_match_portable_forward_and_backward() {
    let specs = [
        Spec::mlp(13, &[37, 70], 3, Activation::Tanh).unwrap(),
        Spec::mlp(5, &[16, 33], 1, Activation::Elu).unwrap(),
        Spec::new(Shape::flat(20))
            .linear(64)
            .relu()
            .linear(6)
            .build()
            .unwrap(),
        Spec::new(Shape::flat(1100))
            .linear(60)
            .relu()
            .linear(2)
            .build()
            .unwrap(),
    ];
    let mut rng = ChaCha8Rng::seed_from_u64(15);
    let mut took_fm = false;
    for spec in &specs {
        let params = randn(&mut rng, spec.num_params(), 0.3);
        let (mut ws, mut ws_portable) = (Workspace::new(spec), Workspace::new(spec));
        for batch in [8, 13, 16, 17, 64, 95, 96, 97, 5] {
            let l0 = &spec.layers()[0];
            took_fm |= linalg::feature_major(batch, l0.input.c, l0.output.c, false);
            let what = format!("{}->{} b{batch}", spec.input_size(), spec.output_size());
            let x = randn(&mut rng, batch * spec.input_size(), 1.0);
            let dy = randn(&mut rng, batch * spec.output_size(), 1.0);
            let y = ws.forward(spec, &params, &x, batch).unwrap().to_vec();
            let want = portable(|| ws_portable.forward(spec, &params, &x, batch).unwrap().to_vec());
            assert_close(&format!("{what} y"), &y, &want);
            let (mut g, mut g_portable) = (vec![0.0; params.len()], vec![0.0; params.len()]);
            let dx = ws.backward_input(spec, &params, &dy, &mut g).unwrap().to_vec();
            let dx_portable = portable(|| {
                ws_portable
                    .backward_input(spec, &params, &dy, &mut g_portable)
                    .unwrap()
                    .to_vec()
            });
            assert_close(&format!("{what} dx"), &dx, &dx_portable);
            assert_close(&format!("{what} grads"), &g, &g_portable);
        }
    }
    assert_eq!(took_fm, gather_gemm::available());
}

/// An actor-critic whose trunk hands its features to the heads feature-major (with AVX-512), against the
/// portable path, forward and backward, with heads of 1, 3 and 5 outputs (5: a head on the GEMM path).
#[test]
fn actor_critic_feature_major_trunk_matches_portable() {
    let mut rng = ChaCha8Rng::seed_from_u64(16);
    for (act, actions) in [(Activation::Elu, 1), (Activation::Tanh, 3), (Activation::Relu, 5)] {
        let head = PolicyHead::Categorical { actions };
        let ac = ActorCritic::mlp(11, &[40, 24], act, head, true).unwrap();
        let params = randn(&mut rng, ac.num_params(), 0.3);
        let (mut ws, mut ws_portable) = (ActorCriticWorkspace::new(&ac), ActorCriticWorkspace::new(&ac));
        for batch in [64, 8, 29, 96] {
            let what = format!("{act:?} heads {actions}+1 b{batch}");
            let obs = randn(&mut rng, batch * 11, 1.0);
            let (dp, dv) = (randn(&mut rng, batch * actions, 1.0), randn(&mut rng, batch, 1.0));
            let (p, v) = ws.forward(&ac, &params, &obs, batch).unwrap();
            let (p, v) = (p.to_vec(), v.to_vec());
            let (pw, vw) = portable(|| {
                let (p, v) = ws_portable.forward(&ac, &params, &obs, batch).unwrap();
                (p.to_vec(), v.to_vec())
            });
            assert_close(&format!("{what} policy"), &p, &pw);
            assert_close(&format!("{what} value"), &v, &vw);
            let (mut g, mut gw) = (vec![0.0; params.len()], vec![0.0; params.len()]);
            ws.backward(&ac, &params, &dp, &dv, &mut g).unwrap();
            portable(|| ws_portable.backward(&ac, &params, &dp, &dv, &mut gw).unwrap());
            assert_close(&format!("{what} grads"), &g, &gw);
        }
    }
}

/// The blocked transpose (16 x 16 blocks in registers with AVX-512, scalar edges) on shapes with and
/// without partial blocks.
#[test]
fn transpose_matches_definition() {
    let mut rng = ChaCha8Rng::seed_from_u64(14);
    for (rows, cols) in [(16, 16), (64, 48), (17, 33), (1, 5), (5, 1), (32, 100)] {
        let src = randn(&mut rng, rows * cols, 1.0);
        let mut dst = vec![f32::NAN; rows * cols];
        linalg::transpose(&src, rows, cols, &mut dst);
        for i in 0..rows {
            for j in 0..cols {
                assert_eq!(
                    dst[j * rows + i],
                    src[i * cols + j],
                    "{rows}x{cols} at ({i}, {j})"
                );
            }
        }
    }
}

/// Pixels and the `f32` values `x / 255` the network reads them as.
fn pixels(rng: &mut ChaCha8Rng, n: usize) -> (Vec<u8>, Vec<f32>) {
    let x: Vec<u8> = randn(rng, n, 100.0)
        .iter()
        .map(|v| (v.abs() as u32 % 256) as u8)
        .collect();
    let f = x.iter().map(|&v| v as f32 / 255.0).collect();
    (x, f)
}

/// A `u8` forward pass (scaled while the first layer packs its input) and the backward pass after it
/// equal the `f32` ones on `x / 255` bit for bit: the network's input buffer holds the same floats, and
/// everything after it is the same code. (That the `f32` path's gradients are right is what the
/// finite-difference checks above show.) Both the conv stack (sample by sample with AVX-512, im2col
/// without) and a dense first layer (matrix-vector, GEMM and feature-major batches) are covered.
#[test]
fn u8_input_forward_and_backward_equal_f32_on_scaled_values() {
    let conv = Spec::new(Shape::image(1, 10, 16))
        .conv2d(4, 4, 2, Padding::Valid)
        .relu()
        .conv2d(3, 3, 1, Padding::Same)
        .relu()
        .flatten()
        .linear(5)
        .tanh()
        .linear(3)
        .build()
        .unwrap();
    let mlp = Spec::mlp(20, &[8], 3, Activation::Tanh).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(21);
    for (name, spec) in [("conv", &conv), ("mlp", &mlp)] {
        let params = randn(&mut rng, spec.num_params(), 0.3);
        for batch in [1, 3, 9, 40] {
            for force_portable in [false, true] {
                let run = || {
                    let (x, xf) = pixels(
                        &mut ChaCha8Rng::seed_from_u64(batch as u64),
                        batch * spec.input_size(),
                    );
                    let r = randn(&mut ChaCha8Rng::seed_from_u64(7), batch * spec.output_size(), 1.0);
                    let mut ws = Workspace::new(spec);
                    let mut g8 = vec![0.0; spec.num_params()];
                    let y8 = ws.forward_u8(spec, &params, &x, batch).unwrap().to_vec();
                    ws.backward(spec, &params, &r, &mut g8).unwrap();
                    let mut gf = vec![0.0; spec.num_params()];
                    let yf = ws.forward(spec, &params, &xf, batch).unwrap().to_vec();
                    ws.backward(spec, &params, &r, &mut gf).unwrap();
                    (y8, yf, g8, gf)
                };
                let (y8, yf, g8, gf) = if force_portable { portable(run) } else { run() };
                let what = format!("{name} b{batch} portable {force_portable}");
                assert!(y8.iter().any(|&y| y != 0.0), "{what}: a trivial output");
                assert_eq!(y8, yf, "{what}: outputs");
                assert_eq!(g8, gf, "{what}: parameter gradients");
            }
        }
    }
}

/// Frames of several channels come as `(H, W, C)` (a frame stack) and are read as the `(C, H, W)`
/// image the convolutions take: the `u8` pass equals the `f32` one on the reordered, scaled values.
#[test]
fn u8_frames_of_several_channels_are_read_channel_major() {
    let (c, h, w) = (3, 10, 16);
    let spec = Spec::new(Shape::image(c, h, w))
        .conv2d(4, 4, 2, Padding::Valid)
        .relu()
        .flatten()
        .linear(3)
        .build()
        .unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(22);
    let params = randn(&mut rng, spec.num_params(), 0.3);
    for batch in [1, 5] {
        let (x, hwc) = pixels(&mut rng, batch * spec.input_size());
        let mut chw = vec![0.0; hwc.len()];
        for s in 0..batch {
            for p in 0..h * w {
                for ch in 0..c {
                    chw[(s * c + ch) * h * w + p] = hwc[(s * h * w + p) * c + ch];
                }
            }
        }
        for force_portable in [false, true] {
            let run = || {
                let mut ws = Workspace::new(&spec);
                let y8 = ws.forward_u8(&spec, &params, &x, batch).unwrap().to_vec();
                let yf = ws.forward(&spec, &params, &chw, batch).unwrap().to_vec();
                (y8, yf)
            };
            let (y8, yf) = if force_portable { portable(run) } else { run() };
            assert_eq!(y8, yf, "b{batch} portable {force_portable}");
        }
    }
}

#[test]
fn actor_critic_u8_forward_equals_f32_on_scaled_values() {
    for (shared, batch) in [(true, 4), (false, 4), (true, 17), (false, 17)] {
        let head = PolicyHead::Categorical { actions: 3 };
        let ac = ActorCritic::mlp(12, &[6, 5], Activation::Tanh, head, shared).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let params = randn(&mut rng, ac.num_params(), 0.5);
        let (x, xf) = pixels(&mut rng, batch * 12);
        let (rp, rv) = (randn(&mut rng, batch * 3, 1.0), randn(&mut rng, batch, 1.0));
        let mut ws = ActorCriticWorkspace::new(&ac);
        let mut outs = Vec::new();
        for u8_input in [true, false] {
            let mut grads = vec![0.0; ac.num_params()];
            let (p, v) = if u8_input {
                ws.forward_u8(&ac, &params, &x, batch).unwrap()
            } else {
                ws.forward(&ac, &params, &xf, batch).unwrap()
            };
            let (p, v) = (p.to_vec(), v.to_vec());
            ws.backward(&ac, &params, &rp, &rv, &mut grads).unwrap();
            outs.push((p, v, grads));
        }
        assert_eq!(outs[0], outs[1], "shared={shared} b{batch}");
    }
}
