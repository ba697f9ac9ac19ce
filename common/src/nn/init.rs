//! Orthogonal initialisation (as `torch.nn.init.orthogonal_`) with a gain per layer, zero biases, seeded.

use nalgebra::DMatrix;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::{NnError, Spec};

/// Gains for orthogonal initialisation: `hidden` for every parameterised layer but the last, `last` for the
/// last. PPO's usual choice: `sqrt(2)` hidden, `0.01` for the policy head, `1.0` for the value head.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gains {
    pub hidden: f32,
    pub last: f32,
}

impl Gains {
    /// `sqrt(2)` everywhere (a trunk, whose last layer is also hidden).
    pub const HIDDEN: Gains = Gains {
        hidden: std::f32::consts::SQRT_2,
        last: std::f32::consts::SQRT_2,
    };
    /// `sqrt(2)` hidden, `0.01` last: a policy network or head.
    pub const POLICY: Gains = Gains {
        hidden: std::f32::consts::SQRT_2,
        last: 0.01,
    };
    /// `sqrt(2)` hidden, `1.0` last: a value or Q network or head.
    pub const VALUE: Gains = Gains {
        hidden: std::f32::consts::SQRT_2,
        last: 1.0,
    };
}

impl Spec {
    /// A fresh parameter vector: orthogonal weights scaled by `gains`, zero biases. The same seed gives the
    /// same vector.
    pub fn init(&self, seed: u64, gains: Gains) -> Vec<f32> {
        let mut params = vec![0.0; self.num_params()];
        self.init_with(&mut ChaCha8Rng::seed_from_u64(seed), gains, &mut params);
        params
    }

    /// Initialises `params` in place (e.g. a part of a larger vector).
    pub fn init_into(&self, seed: u64, gains: Gains, params: &mut [f32]) -> Result<(), NnError> {
        NnError::check_len("params", self.num_params(), params.len())?;
        self.init_with(&mut ChaCha8Rng::seed_from_u64(seed), gains, params);
        Ok(())
    }

    /// PyTorch's default initialisation of `nn.Linear` / `nn.Conv2d` (what SB3's and CleanRL's DQN use):
    /// weights and biases uniform in `±1/sqrt(fan_in)` (kaiming_uniform with a = sqrt(5)). Seeded.
    pub fn init_torch_default(&self, seed: u64) -> Vec<f32> {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut params = vec![0.0; self.num_params()];
        for l in self.layers().iter().filter(|l| l.has_params()) {
            let fan_in = l.weights.len() / l.bias.len();
            let bound = 1.0 / (fan_in as f64).sqrt();
            for p in &mut params[l.params()] {
                *p = ((2.0 * uniform(&mut rng) - 1.0) * bound) as f32;
            }
        }
        params
    }

    pub(crate) fn init_with<R: Rng + ?Sized>(&self, rng: &mut R, gains: Gains, params: &mut [f32]) {
        let last = self.layers().iter().rposition(|l| l.has_params());
        for (i, l) in self.layers().iter().enumerate() {
            if !l.has_params() {
                continue;
            }
            let gain = if Some(i) == last { gains.last } else { gains.hidden };
            let rows = l.bias.len();
            let cols = l.weights.len() / rows;
            orthogonal(rng, rows, cols, gain, &mut params[l.weights.clone()]);
            params[l.bias.clone()].fill(0.0);
        }
    }
}

/// Writes a `rows × cols` row-major matrix with orthonormal rows (if `rows <= cols`) or columns, times `gain`:
/// the Q of the QR factorisation of a standard normal matrix whose R has a positive diagonal, as PyTorch
/// computes it (QR, then Q's columns times the signs of R's diagonal).
fn orthogonal<R: Rng + ?Sized>(rng: &mut R, rows: usize, cols: usize, gain: f32, out: &mut [f32]) {
    let (tall, wide) = (rows.max(cols), rows.min(cols));
    let a = DMatrix::<f64>::from_fn(tall, wide, |_, _| normal(rng));
    // Householder QR of the Nature CNN's 9216x512 layer took 4 s. A Gaussian matrix at least twice as tall
    // as wide has a condition number below about 6, so Cholesky QR (two GEMMs) loses no orthogonality.
    let q = if tall >= 2 * wide && tall * wide >= 1 << 16 {
        cholesky_qr(&a)
    } else {
        None
    };
    let q = q.unwrap_or_else(|| householder_q(a));
    for i in 0..rows {
        for j in 0..cols {
            let v = if rows >= cols { q[(i, j)] } else { q[(j, i)] };
            out[i * cols + j] = gain * v as f32;
        }
    }
}

/// Q of `a = QR` with R's diagonal made positive.
fn householder_q(a: DMatrix<f64>) -> DMatrix<f64> {
    let wide = a.ncols();
    let qr = a.qr();
    let (mut q, r) = (qr.q(), qr.r());
    for j in 0..wide {
        if r[(j, j)] < 0.0 {
            q.column_mut(j).neg_mut();
        }
    }
    q
}

/// Q of `a = QR` by Cholesky QR: `aᵀa = LLᵀ`, `Q = a L⁻ᵀ` (R = Lᵀ has a positive diagonal by construction).
/// Its loss of orthogonality grows with cond(a)²: only for well-conditioned `a` (tested). `None` if the
/// Cholesky factorisation fails.
fn cholesky_qr(a: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    // `transpose() * a` runs as one GEMM; `tr_mul` computed column dot products and was 4x slower.
    let l = nalgebra::Cholesky::new(a.transpose() * a)?.unpack();
    let l_inv = l.solve_lower_triangular(&DMatrix::identity(a.ncols(), a.ncols()))?;
    Some(a * l_inv.transpose())
}

/// A uniform draw in `[0, 1)` with 53 random bits.
pub(crate) fn uniform<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    (rng.next_u64() >> 11) as f64 * (1.0 / (1u64 << 53) as f64)
}

/// A standard normal draw (Box–Muller; one of the pair is discarded, which keeps the code stateless).
pub fn normal<R: Rng + ?Sized>(rng: &mut R) -> f64 {
    let u1 = 1.0 - uniform(rng); // (0, 1]: ln is finite
    let u2 = uniform(rng);
    (-2.0 * u1.ln()).sqrt() * (std::f64::consts::TAU * u2).cos()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::nn::{Activation, Padding, Shape};
    use rand::SeedableRng;

    fn gram(w: &[f32], rows: usize, cols: usize, by_rows: bool) -> Vec<f64> {
        let n = if by_rows { rows } else { cols };
        let at = |i: usize, k: usize| if by_rows { w[i * cols + k] } else { w[k * cols + i] } as f64;
        let len = if by_rows { cols } else { rows };
        let mut g = vec![0.0; n * n];
        for i in 0..n {
            for j in 0..n {
                g[i * n + j] = (0..len).map(|k| at(i, k) * at(j, k)).sum();
            }
        }
        g
    }

    #[test]
    fn orthogonal_with_gains_zero_biases_deterministic() {
        let spec = Spec::mlp(8, &[64, 64], 3, Activation::Tanh).unwrap();
        let p = spec.init(7, Gains::POLICY);
        assert_eq!(p, spec.init(7, Gains::POLICY));
        assert_ne!(p, spec.init(8, Gains::POLICY));
        let l = spec.layers();
        // Layer 0 is 64x8 (tall): columns orthonormal * 2. Last is 3x64 (wide): rows orthonormal * 1e-4.
        for (info, by_rows, g2) in [(&l[0], false, 2.0), (&l[2], true, 2.0), (&l[4], true, 1e-4)] {
            let rows = info.bias.len();
            let cols = info.weights.len() / rows;
            let g = gram(&p[info.weights.clone()], rows, cols, by_rows);
            let n = if by_rows { rows } else { cols };
            for i in 0..n {
                for j in 0..n {
                    let want = if i == j { g2 } else { 0.0 };
                    assert!(
                        (g[i * n + j] - want).abs() < 1e-5 * g2.max(1.0),
                        "{i},{j}: {}",
                        g[i * n + j]
                    );
                }
            }
            assert!(p[info.bias.clone()].iter().all(|&b| b == 0.0));
        }
    }

    /// The fast path for big tall matrices gives the same Q as the Householder path, orthonormal.
    #[test]
    fn cholesky_qr_matches_householder() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        // 512x256 is the least tall shape that takes the fast path.
        for (m, n) in [(2048, 64), (512, 256)] {
            let a = DMatrix::<f64>::from_fn(m, n, |_, _| normal(&mut rng));
            let fast = cholesky_qr(&a).unwrap();
            let slow = householder_q(a);
            assert!(
                (&fast - &slow).abs().max() < 1e-9,
                "{m}x{n}: {}",
                (&fast - &slow).abs().max()
            );
            let eye = fast.tr_mul(&fast);
            assert!(
                (eye - DMatrix::<f64>::identity(n, n)).abs().max() < 1e-12,
                "{m}x{n}"
            );
        }
        // And the layer that needed it: rows orthonormal.
        let spec = Spec::new(Shape::flat(2048)).linear(64).build().unwrap();
        let p = spec.init(5, Gains::VALUE);
        let g = gram(&p[spec.layers()[0].weights.clone()], 64, 2048, true);
        for i in 0..64 {
            for j in 0..64 {
                assert!((g[i * 64 + j] - if i == j { 1.0 } else { 0.0 }).abs() < 1e-5);
            }
        }
    }

    #[test]
    fn conv_weights_are_orthogonal_over_fan_in() {
        let spec = Spec::new(Shape::image(3, 6, 6))
            .conv2d(4, 3, 1, Padding::Same)
            .build()
            .unwrap();
        let p = spec.init(1, Gains::VALUE);
        let g = gram(&p[spec.layers()[0].weights.clone()], 4, 27, true);
        for i in 0..4 {
            for j in 0..4 {
                assert!((g[i * 4 + j] - if i == j { 1.0 } else { 0.0 }).abs() < 1e-5);
            }
        }
    }
}
