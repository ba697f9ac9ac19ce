//! What the actor and the learner share.
//!
//! - [`env`]: the [`env::Env`] trait in Gymnasium's terms, spaces, the vector of envs with auto-reset,
//!   and every environment (classic control first).
//! - [`nn`]: networks as a spec plus one flat `f32` parameter slice; forward, backward, Adam,
//!   orthogonal initialisation, action distributions.
//! - [`metrics`]: what a run records per update: `metrics.csv` and TensorBoard event files.
//! - [`shm`]: the shared-memory message layouts (rollouts, weights, control) and their ports.
//! - [`transport`]: the transport seam (batches up, weights down, credits) and its two ends over
//!   iceoryx2 and over in-process channels.
//! - [`algorithm`]: the algorithm registry, the only reader of the `algo` key.
//! - [`config`]: the TOML config with every key's default; [`normalize`]: running statistics.
//! - [`spelling`]: "did you mean" for config keys and env ids.
//! - [`state`]: the encoding of saved env and actor state that checkpoints carry; [`actor_state`]: an
//!   actor's saved state decoded, and whether it fits a run (so the learner decides without an actor).
//! - [`network`]: the networks a config trains (`network_for`), built the same by actor and learner.
//! - [`exploration`]: the epsilon schedules as functions of the config; [`seed`]: how actors are seeded.
//! - [`eval`]: deterministic evaluation episodes, for the learner's final evaluation and `hive eval`.

pub mod actor_state;
pub mod algorithm;
pub mod config;
pub mod env;
pub mod eval;
pub mod exploration;
pub mod metrics;
pub mod network;
pub mod nn;
pub mod normalize;
pub mod seed;
pub mod shm;
pub mod spelling;
pub mod state;
pub mod transport;
