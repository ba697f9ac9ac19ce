//! The actor: steps K envs, runs batched inference on the newest weights, fills rollouts.
//!
//! - [`rollout`]: the batches an actor hands the learner (PPO rollouts, DQN transitions).
//! - [`ppo_actor`]: sample from the policy, record log-probs and values, bootstrap truncations.
//! - [`dqn_actor`]: epsilon-greedy on the Q-network, record transitions.
//! - [`eval`]: deterministic evaluation episodes.

pub mod dqn_actor;
pub mod eval;
pub mod ppo_actor;
pub mod rollout;
