//! The learner: PPO, DQN, GAE, replay, checkpoints.
//!
//! - [`transport`]: the shared-memory end ([`transport::RolloutSource`]): batches with their
//!   (actor, seq, policy version), credits returned on drop, per-actor accounting, weights publishing.
//! - [`bench`]: `hive learner` for the bench (consume batches, publish weights, report).
//! - [`latency`]: a fixed-size latency histogram (p50 / p99 without storing samples).

pub mod bench;
pub mod latency;
pub mod transport;
