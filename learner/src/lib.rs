//! The learner: PPO, DQN, GAE, replay, checkpoints.
//!
//! - [`gae`]: advantages with bootstrap on truncation, none on termination.
//! - [`replay`]: DQN's replay buffer.
//! - [`schedule`]: learning-rate, clip-range and epsilon schedules.

pub mod gae;
pub mod replay;
pub mod schedule;
