//! The actor: steps K envs, runs batched inference on the newest weights, fills rollouts.
//!
//! - [`transport`]: the shared-memory end ([`transport::RolloutSink`]): credits, heartbeats, weights,
//!   goodbye.
//! - [`bench`]: `hive actor` for the bench (random policy over the sink).
//! - [`random_policy`]: the bench's actor loop body, a fixed random policy filling PPO-layout rollouts.

pub mod bench;
pub mod random_policy;
pub mod transport;
