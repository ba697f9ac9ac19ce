//! Scalar names, as CleanRL logs them (`charts/...` for the run, `losses/...` for the optimiser), so Hive's
//! TensorBoard curves sit next to CleanRL's under the same tags. The last group has no CleanRL counterpart:
//! what a distributed run measures about itself.

/// Mean undiscounted return of the episodes that finished since the last update.
pub const EPISODIC_RETURN: &str = "charts/episodic_return";
pub const EPISODIC_LENGTH: &str = "charts/episodic_length";
pub const LEARNING_RATE: &str = "charts/learning_rate";
/// Env steps per second of wall time.
pub const SPS: &str = "charts/SPS";

// PPO, as in CleanRL's ppo.py.
pub const VALUE_LOSS: &str = "losses/value_loss";
pub const POLICY_LOSS: &str = "losses/policy_loss";
pub const ENTROPY: &str = "losses/entropy";
pub const OLD_APPROX_KL: &str = "losses/old_approx_kl";
pub const APPROX_KL: &str = "losses/approx_kl";
pub const CLIPFRAC: &str = "losses/clipfrac";
pub const EXPLAINED_VARIANCE: &str = "losses/explained_variance";

// DQN, as in CleanRL's dqn.py.
pub const TD_LOSS: &str = "losses/td_loss";
pub const Q_VALUES: &str = "losses/q_values";
pub const EPSILON: &str = "charts/epsilon";

// Hive's own: the spread of returns, and how far the actors' experience lags the learner.
pub const EPISODIC_RETURN_MIN: &str = "charts/episodic_return_min";
pub const EPISODIC_RETURN_MAX: &str = "charts/episodic_return_max";
/// Policy versions between the weights an actor used and the learner's current ones (mean over a batch).
pub const POLICY_LAG: &str = "charts/policy_lag";
pub const LOST_BATCHES: &str = "charts/lost_batches";
pub const STALE_BATCHES: &str = "charts/stale_batches";
/// Batches refused as they arrived: a layout, values (NaN, infinity), policy version or sequence
/// number that no actor of this run could have sent.
pub const REJECTED_BATCHES: &str = "charts/rejected_batches";
/// Actors alive as the learner sees them (connected publishers, or actor threads in-process).
pub const ACTORS_ALIVE: &str = "charts/actors_alive";

// A run with a curriculum (`[[curriculum.stage]]`).
/// The stage the update's batches were collected in, from 1.
pub const CURRICULUM_STAGE: &str = "charts/curriculum_stage";
/// Mean return of the current stage's newest episodes (at most its `over_episodes`): what its
/// `until_return` is measured on.
pub const CURRICULUM_RETURN: &str = "charts/curriculum_return";
