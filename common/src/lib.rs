//! What the actor and the learner share.
//!
//! - [`env`]: the [`env::Env`] trait in Gymnasium's terms, spaces, the vector of envs with auto-reset,
//!   and every environment (classic control first).
//! - [`nn`]: networks as a spec plus one flat `f32` parameter slice; forward, backward, Adam,
//!   orthogonal initialisation, action distributions.
//! - [`metrics`]: what a run records per update: `metrics.csv` and TensorBoard event files.
//! - [`shm`]: the shared-memory message layouts (rollouts, weights, control) and their ports.
//! - [`algorithm`]: the algorithm registry, the only reader of the `algo` key.
//! - [`config`]: the TOML config with every key's default; [`normalize`]: running statistics.
//! - [`state`]: the encoding of saved env and actor state that checkpoints carry.

pub mod algorithm;
pub mod config;
pub mod env;
pub mod metrics;
pub mod nn;
pub mod normalize;
pub mod shm;
pub mod state;
