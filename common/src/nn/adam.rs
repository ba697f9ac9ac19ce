//! Adam (PyTorch's formulation), gradient-norm clipping and target-network updates, all over flat vectors.

use super::{NnError, simd};

/// Adam moments below this are set to zero (see [`Adam::step`]).
const FLUSH_BELOW: f32 = 1e-30;

/// Adam with its two moment vectors over a flat parameter vector. The learning rate is given to every
/// [`step`](Self::step), so any schedule (linear annealing, KL-adaptive) is the caller's loop.
#[derive(Clone, Debug)]
pub struct Adam {
    pub beta1: f32,
    pub beta2: f32,
    pub eps: f32,
    m: Vec<f32>,
    v: Vec<f32>,
    t: u64,
}

impl Adam {
    /// Adam for `n` parameters with betas (0.9, 0.999) and the given epsilon (PPO implementations use 1e-5;
    /// [`Adam::DEFAULT_EPS`]).
    pub fn new(n: usize, eps: f32) -> Adam {
        Adam {
            beta1: 0.9,
            beta2: 0.999,
            eps,
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
        }
    }

    pub const DEFAULT_EPS: f32 = 1e-5;

    pub fn with_betas(mut self, beta1: f32, beta2: f32) -> Adam {
        self.beta1 = beta1;
        self.beta2 = beta2;
        self
    }

    /// One update `params -= lr · m̂ / (sqrt(v̂) + eps)` from `grads`.
    pub fn step(&mut self, params: &mut [f32], grads: &[f32], lr: f32) -> Result<(), NnError> {
        NnError::check_len("params", self.m.len(), params.len())?;
        NnError::check_len("grads", self.m.len(), grads.len())?;
        self.t += 1;
        let (b1, b2, eps) = (self.beta1, self.beta2, self.eps);
        let bc1 = 1.0 - (b1 as f64).powf(self.t as f64);
        let bc2 = 1.0 - (b2 as f64).powf(self.t as f64);
        let step = (lr as f64 / bc1) as f32;
        let inv_sqrt_bc2 = (1.0 / bc2.sqrt()) as f32;
        simd::dispatch(
            #[inline(always)]
            || {
                for (((p, &g), m), v) in params.iter_mut().zip(grads).zip(&mut self.m).zip(&mut self.v) {
                    // A moment whose gradient stays 0 (a dead ReLU unit) decays into subnormal floats
                    // within a few hundred steps, and subnormal arithmetic is ~100x slower on x86: it made
                    // Adam 55% of a DQN run. Flush such moments to zero; nothing below 1e-30 matters next
                    // to eps.
                    let m_new = b1 * *m + (1.0 - b1) * g;
                    let v_new = b2 * *v + (1.0 - b2) * g * g;
                    *m = if m_new.abs() < FLUSH_BELOW { 0.0 } else { m_new };
                    *v = if v_new < FLUSH_BELOW { 0.0 } else { v_new };
                    *p -= step * *m / (v.sqrt() * inv_sqrt_bc2 + eps);
                }
            },
        );
        Ok(())
    }

    /// Steps taken so far.
    pub fn steps(&self) -> u64 {
        self.t
    }

    /// The first and second moment vectors (for checkpoints).
    pub fn moments(&self) -> (&[f32], &[f32]) {
        (&self.m, &self.v)
    }

    /// Restores a checkpointed state.
    pub fn restore(&mut self, m: &[f32], v: &[f32], steps: u64) -> Result<(), NnError> {
        NnError::check_len("Adam first moment", self.m.len(), m.len())?;
        NnError::check_len("Adam second moment", self.v.len(), v.len())?;
        self.m.copy_from_slice(m);
        self.v.copy_from_slice(v);
        self.t = steps;
        Ok(())
    }
}

/// Scales `grads` so that their global L2 norm is at most `max_norm` (as `torch.nn.utils.clip_grad_norm_`)
/// and returns the norm before clipping.
pub fn clip_grad_norm(grads: &mut [f32], max_norm: f32) -> f32 {
    let norm = grads.iter().map(|&g| g as f64 * g as f64).sum::<f64>().sqrt() as f32;
    let scale = max_norm / (norm + 1e-6);
    if scale < 1.0 {
        grads.iter_mut().for_each(|g| *g *= scale);
    }
    norm
}

/// Polyak averaging of a target network: `target = tau · online + (1 - tau) · target` (`tau = 1` copies).
pub fn polyak(target: &mut [f32], online: &[f32], tau: f32) -> Result<(), NnError> {
    NnError::check_len("online params", target.len(), online.len())?;
    if tau == 1.0 {
        target.copy_from_slice(online);
    } else {
        target
            .iter_mut()
            .zip(online)
            .for_each(|(t, &o)| *t += tau * (o - *t));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn adam_matches_hand_computed_first_steps() {
        // First Adam step moves each parameter by ~lr·sign(g) (m̂ = g, v̂ = g²).
        let mut adam = Adam::new(2, 1e-8);
        let mut p = [1.0, -1.0];
        adam.step(&mut p, &[0.5, -2.0], 0.1).unwrap();
        assert!((p[0] - 0.9).abs() < 1e-6 && (p[1] + 0.9).abs() < 1e-6, "{p:?}");
        assert_eq!(adam.steps(), 1);
        assert!(adam.step(&mut p, &[0.0], 0.1).is_err());
    }

    #[test]
    fn clipping_returns_pre_clip_norm() {
        let mut g = [3.0, 4.0];
        assert!((clip_grad_norm(&mut g, 1.0) - 5.0).abs() < 1e-6);
        assert!((g[0] - 0.6).abs() < 1e-5 && (g[1] - 0.8).abs() < 1e-5);
        let mut g = [0.3, 0.4];
        clip_grad_norm(&mut g, 1.0);
        assert_eq!(g, [0.3, 0.4]);
    }

    #[test]
    fn polyak_blends_and_copies() {
        let mut t = [0.0, 1.0];
        polyak(&mut t, &[1.0, 1.0], 0.25).unwrap();
        assert_eq!(t, [0.25, 1.0]);
        polyak(&mut t, &[2.0, 3.0], 1.0).unwrap();
        assert_eq!(t, [2.0, 3.0]);
    }
}
