//! The network library: a network is a [`Spec`] (input shape plus layers) and **one flat `f32` parameter
//! slice**. Gradients, Adam moments, target networks and checkpoints are flat vectors over the same spec, and
//! inference takes `&[f32]`, so an actor can run directly on a weights sample in shared memory.
//!
//! - Build: [`Spec::new`]`(shape).linear(64).tanh()….build()`, [`Spec::mlp`], or an [`ActorCritic`]
//!   (shared trunk + policy and value heads, or separate networks). Layers: Linear, Tanh, ReLU, ELU, Conv2d
//!   (stride, `Same`/`Valid` padding, im2col + GEMM) and Flatten ([`Layer`]).
//! - Initialise: [`Spec::init`]`(seed, `[`Gains`]`)` / [`ActorCritic::init`]: orthogonal, gain sqrt(2)
//!   hidden, 0.01 policy output, 1.0 value output, zero biases, deterministic given the seed.
//! - Run: a [`Workspace`] (or [`ActorCriticWorkspace`]) holds every buffer between calls: `forward(&spec,
//!   params, input, batch)`, then `backward(&spec, params, d_output, &mut grads)`, which *adds* to `grads`.
//!   Batches of at most 4 use a matrix-vector path (no GEMM packing), for actors.
//! - Train: [`clip_grad_norm`] (returns the norm before clipping), [`Adam::step`]`(params, grads, lr)` with
//!   the learning rate given per step, [`polyak`] for target networks.
//! - Distributions with gradients: [`categorical`] (logits) and [`gaussian`] (means and a learned,
//!   state-independent log-std clipped to [-20, 2]).
//!
//! Threads: the thread count is 1 and explicit — nothing here spawns a thread, and `matrixmultiply` is built
//! without its `threading` feature (if another crate ever turns that feature on, its GEMMs would use every
//! core unless `MATMUL_NUM_THREADS=1`). One thread per process is what the design asks for: oversubscribing
//! the cores made PyTorch 14x slower here. A caller that wants parallelism runs one [`Workspace`] per
//! thread.
//!
//! Performance, and what made it (each measured; numbers in BENCHMARKS.md): dense layers are
//! `matrixmultiply` GEMMs over strided views (transposes in the backward pass are free); batches of at most
//! 4 and heads of at most 4 outputs skip GEMM packing; elementwise loops (tanh and ELU approximations,
//! Adam, copies) run compiled for AVX-512/AVX2 chosen at run time (the `simd` module). Convolutions
//! split each sample into zero-padded stride-phase images so that im2col is contiguous copies, then run
//! one GEMM per L2-sized chunk of samples. With AVX-512 (detected at run time) the forward pass of
//! convolutions and of dense layers at batches 8–96 runs on `gather_gemm`, an implicit GEMM that reads
//! the phase images (or the transposed batch) in place instead of packing, and conv layers run sample by
//! sample through the whole conv stack so that each reads the previous one's output from L2. A run of
//! dense layers goes *feature-major* (`hᵀ = act(W·xᵀ + b)`, batch along the vector lanes, bias and
//! activation applied in the kernel's store) from one transpose in to one out, and an actor-critic's
//! heads read the trunk's features that way, in place; the inner buffers are transposed back only when
//! a backward pass reads them. Backward passes and CPUs without AVX-512 use the GEMM path above.
//!
//! Data layout: a batch is sample-major (`batch × features`); images are channel-major (`c × h × w`) per
//! sample, like PyTorch's NCHW. Linear weights are `out × in` and conv weights `out_c × in_c × k × k`, each
//! followed by the biases, in layer order.
//!
//! # A PPO-style update
//! ```
//! use hive_common::nn::{categorical, clip_grad_norm, Activation, ActorCritic, ActorCriticWorkspace, Adam,
//!                       PolicyHead};
//! # fn main() -> Result<(), hive_common::nn::NnError> {
//! let (obs_dim, n_act, batch) = (4, 2, 8);
//! let ac = ActorCritic::mlp(obs_dim, &[64, 64], Activation::Tanh, PolicyHead::Categorical { actions: n_act },
//!                           /* shared trunk */ false)?;
//! let mut params = ac.init(42);
//! let mut grads = vec![0.0; ac.num_params()];
//! let mut adam = Adam::new(ac.num_params(), Adam::DEFAULT_EPS);
//! let mut ws = ActorCriticWorkspace::new(&ac);
//! // A minibatch from the rollout.
//! let obs = vec![0.1f32; batch * obs_dim];
//! let actions = vec![1usize; batch];
//! let (old_logp, adv, returns) = (vec![-0.7f32; batch], vec![1.0f32; batch], vec![0.5f32; batch]);
//! let (clip, vf_coef, ent_coef) = (0.2, 0.5, 0.01);
//!
//! let (logits, values) = ws.forward(&ac, &params, &obs, batch)?;
//! let mut logp = vec![0.0; batch];
//! categorical::log_prob(logits, n_act, &actions, &mut logp)?;
//! // loss = mean(-min(r·A, clip(r)·A)) + vf_coef · mean(½(v - R)²) - ent_coef · mean(H)
//! let n = batch as f32;
//! let mut d_logp = vec![0.0; batch];
//! let mut d_value = vec![0.0; batch];
//! for i in 0..batch {
//!     let r = (logp[i] - old_logp[i]).exp();
//!     let unclipped = r * adv[i];
//!     // The gradient flows through r only where the unclipped term is the minimum.
//!     d_logp[i] = if unclipped <= r.clamp(1.0 - clip, 1.0 + clip) * adv[i] { -adv[i] * r / n } else { 0.0 };
//!     d_value[i] = vf_coef * (values[i] - returns[i]) / n;
//! }
//! let mut d_logits = vec![0.0; batch * n_act];
//! categorical::log_prob_backward(logits, n_act, &actions, &d_logp, &mut d_logits)?;
//! categorical::entropy_backward(logits, n_act, &vec![-ent_coef / n; batch], &mut d_logits)?;
//!
//! grads.fill(0.0);
//! ws.backward(&ac, &params, &d_logits, &d_value, &mut grads)?;
//! let _norm_before_clip = clip_grad_norm(&mut grads, 0.5);
//! let lr = 2.5e-4 * (1.0 - 0.0 / 100.0); // linear annealing: the caller's schedule
//! adam.step(&mut params, &grads, lr)?;
//! # Ok(()) }
//! ```
//!
//! # A Gaussian policy (continuous actions)
//! The log-std is part of the flat parameter vector; its gradient goes straight into its slice of `grads`.
//! ```
//! use hive_common::nn::{gaussian, Activation, ActorCritic, ActorCriticWorkspace, PolicyHead};
//! # fn main() -> Result<(), hive_common::nn::NnError> {
//! let (dims, batch) = (2, 4);
//! let ac = ActorCritic::mlp(3, &[64, 64], Activation::Tanh, PolicyHead::Gaussian { dims }, false)?;
//! let params = ac.init(7);
//! let mut grads = vec![0.0; ac.num_params()];
//! let mut ws = ActorCriticWorkspace::new(&ac);
//! let obs = vec![0.5f32; batch * 3];
//! let (mean, _values) = ws.forward(&ac, &params, &obs, batch)?;
//! let log_std = ac.log_std(&params);
//! // Actor side: sample actions (the deterministic action is `mean` itself).
//! let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
//! let mut actions = vec![0.0; batch * dims];
//! gaussian::sample(mean, log_std, &mut rng, &mut actions)?;
//! // Learner side: d(loss)/d(log-prob) from the surrogate, then into means and log-std.
//! let d_logp = vec![-0.25f32; batch];
//! let mut d_mean = vec![0.0; batch * dims];
//! let mut d_log_std = vec![0.0; dims];
//! gaussian::log_prob_backward(mean, log_std, &actions, &d_logp, &mut d_mean, &mut d_log_std)?;
//! gaussian::entropy_backward(log_std, -0.01, &mut d_log_std)?; // loss -= 0.01 · mean entropy
//! let d_value = vec![0.0; batch];
//! grads.fill(0.0);
//! ws.backward(&ac, &params, &d_mean, &d_value, &mut grads)?;
//! grads[ac.log_std_params()].iter_mut().zip(&d_log_std).for_each(|(g, d)| *g += d);
//! assert!(grads[ac.log_std_params()].iter().all(|g| *g != 0.0));
//! # Ok(()) }
//! ```
//!
//! # A DQN-style update
//! ```
//! use hive_common::nn::{polyak, Activation, Adam, Gains, Spec, Workspace};
//! # fn main() -> Result<(), hive_common::nn::NnError> {
//! let (batch, n_act, gamma) = (32, 2, 0.99f32);
//! let q = Spec::mlp(4, &[256, 256], n_act, Activation::Relu)?;
//! let mut online = q.init(1, Gains::VALUE);
//! let mut target = online.clone(); // the target network is just another flat vector over `q`
//! let mut grads = vec![0.0; q.num_params()];
//! let mut adam = Adam::new(q.num_params(), 1e-8);
//! let (mut ws, mut target_ws) = (Workspace::new(&q), Workspace::new(&q));
//! let (obs, next_obs) = (vec![0.1f32; batch * 4], vec![0.2f32; batch * 4]);
//! let (actions, rewards, dones) = (vec![0usize; batch], vec![1.0f32; batch], vec![false; batch]);
//!
//! let next_q = target_ws.forward(&q, &target, &next_obs, batch)?;
//! let y: Vec<f32> = (0..batch)
//!     .map(|i| {
//!         let best = next_q[i * n_act..(i + 1) * n_act].iter().copied().fold(f32::MIN, f32::max);
//!         rewards[i] + if dones[i] { 0.0 } else { gamma * best }
//!     })
//!     .collect();
//! let q_values = ws.forward(&q, &online, &obs, batch)?;
//! let mut d_q = vec![0.0; batch * n_act]; // MSE on the taken action only
//! for i in 0..batch {
//!     let j = i * n_act + actions[i];
//!     d_q[j] = 2.0 * (q_values[j] - y[i]) / batch as f32;
//! }
//! grads.fill(0.0);
//! ws.backward(&q, &online, &d_q, &mut grads)?;
//! adam.step(&mut online, &grads, 1e-4)?;
//! polyak(&mut target, &online, 1.0)?; // hard copy; tau < 1 for soft updates
//! # Ok(()) }
//! ```

mod activation;
mod actor_critic;
mod adam;
pub mod categorical;
mod conv;
mod error;
mod fnv;
mod gather_gemm;
pub mod gaussian;
mod init;
mod input;
mod linalg;
mod simd;
mod spec;
mod workspace;

#[cfg(test)]
mod tests;

pub use actor_critic::{ActorCritic, ActorCriticWorkspace, PolicyHead, VarianceNet};
pub use adam::{Adam, clip_grad_norm, polyak};
pub use error::NnError;
pub use init::{Gains, normal};
pub use spec::{Activation, Layer, LayerInfo, Padding, Shape, Spec, SpecBuilder};
pub use workspace::Workspace;

/// Whether every value is finite (no NaN, no infinity): the exponent bits of each are tested and the
/// results and-ed without an early exit, so the loop compiles to vector compares (one read of the
/// slice). For what another process sent and for the learner's own parameters and losses.
pub fn all_finite(values: &[f32]) -> bool {
    const EXP: u32 = 0x7f80_0000;
    let mut chunks = values.chunks_exact(16);
    let mut ok = true;
    for c in &mut chunks {
        ok &= c.iter().fold(true, |a, x| a & (x.to_bits() & EXP != EXP));
    }
    ok & chunks.remainder().iter().all(|x| x.to_bits() & EXP != EXP)
}
