//! The learner: PPO, DQN, GAE, replay, checkpoints.
//!
//! - [`algorithm`]: the seam every algorithm implements; [`driver`]: the one training loop over it
//!   (collect, ingest, update, report, publish, checkpoint / stop) and the feeds it runs on.
//! - [`ppo`]: PPO, one readable file, every CleanRL detail a config key.
//! - [`dqn`]: double DQN with a target network and replay.
//! - [`cmaes`]: CMA-ES (ask / tell over a flat parameter vector, IPOP restarts, exact resume) and the
//!   test functions of `hive cmaes`.
//! - [`cmaes_policy`]: `algo = "cmaes"`, CMA-ES on a policy's parameters; [`population_feed`]: where
//!   its fitnesses come from (each generation's candidates published, scored by actor threads or
//!   processes, every candidate once).
//! - [`feed`]: where PPO's rollouts come from: actor threads or actor processes over shared memory.
//! - [`dqn_feed`]: where DQN's transitions come from: actor threads in lockstep, or actor processes
//!   over shared memory that never wait for training.
//!
//!   The feeds carry the transport only: what runs on an actor thread is plugged in by
//!   `hive_deploy::in_process`, which composes actor and learner in one process. This crate depends on
//!   `hive_common` alone (networks, seeds, schedules, evaluation episodes and the saved-state rule are
//!   there), never on `hive_actor`.
//! - [`gae`]: advantages with bootstrap on truncation, none on termination; [`vtrace`]: IMPALA's
//!   off-policy correction of lagged rollouts (async PPO).
//! - [`replay`]: DQN's replay buffer; [`memory`]: the thesis's replay variants over it (prioritized with
//!   a [`sum_tree`], reward-bucketed, both).
//! - [`drone`]: the drone-swarm DQN of the thesis (episodes, pre-training, CNN), its evaluation and the
//!   look-ahead baseline.
//! - [`curriculum`]: where a run stands in its `[[curriculum.stage]]`s: the stage, its episodes, when it
//!   ends (the driver keeps one and stamps its stage on the weights).
//! - [`schedule`]: learning-rate and clip-range schedules (epsilon: `hive_common::exploration`).
//! - [`report`]: per-update metrics and the run's outcome.
//! - [`checkpoint`]: the checkpoint file (weights, optimiser, normaliser, RNGs, config), written atomically;
//!   [`network`]: the network a config builds, as a checkpoint names it (description, spec hash).
//! - [`eval`]: evaluation of trained weights or a checkpoint, greedy or sampled, with a per-step observer.
//! - [`transport`]: the shared-memory end ([`transport::RolloutSource`]): batches with their
//!   (actor, seq, policy version), credits returned on drop, per-actor accounting, weights publishing.
//! - [`bench`]: `hive learner` for the bench (consume batches, publish weights, report).
//! - [`latency`]: a fixed-size latency histogram (p50 / p99 without storing samples).
//!
//! The training entries (`ppo::train_on`, `dqn::train_on`, `drone::train_on`) take a feed; `hive_deploy::in_process::train`
//! picks the algorithm a config names and composes it with actor threads.

pub mod algorithm;
pub mod bench;
pub mod checkpoint;
pub mod cmaes;
pub mod cmaes_policy;
pub mod curriculum;
pub mod dqn;
pub mod dqn_feed;
pub mod driver;
pub mod drone;
pub mod eval;
pub mod feed;
pub mod gae;
pub mod latency;
pub mod memory;
#[cfg(test)]
mod mutate;
pub mod network;
pub mod population_feed;
pub mod ppo;
pub mod ppo_cma;
pub mod replay;
pub mod report;
pub mod schedule;
pub mod sum_tree;
pub mod transport;
pub mod vtrace;

use hive_common::env::UnknownEnv;
use hive_common::nn::NnError;
pub use report::{Outcome, UpdateReport};

/// Why a training run could not go on.
#[derive(Debug)]
pub enum LearnError {
    Env(UnknownEnv),
    Network(NnError),
    /// The config asks for something this algorithm cannot do (e.g. DQN on continuous actions).
    Unsupported(String),
    /// An actor thread's channel closed: it ended before the learner asked it to.
    ActorGone(usize),
    /// An actor failed with this message.
    Actor(usize, String),
    /// A rollout from this actor does not fit the run (foreign or corrupt).
    Rollout(usize, String),
    /// The shared-memory transport failed.
    Transport(String),
    /// A signal asked the run to stop.
    Stopped,
    /// A checkpoint could not be written, or one to resume from does not fit.
    Checkpoint(String),
    ActorPanicked,
    /// The learner's own loss, gradient or parameters became NaN or infinite in update `update`; the
    /// run stops before those weights are published or checkpointed.
    NonFinite {
        update: u64,
        what: &'static str,
    },
}

impl LearnError {
    /// A [`LearnError::NonFinite`] found inside a step that does not know its update's number, told it.
    pub fn at_update(self, update: u64) -> LearnError {
        match self {
            LearnError::NonFinite { what, .. } => LearnError::NonFinite { update, what },
            e => e,
        }
    }
}

impl std::fmt::Display for LearnError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            LearnError::Env(e) => write!(f, "{e}"),
            LearnError::Network(e) => write!(f, "network: {e}"),
            LearnError::Unsupported(m) => write!(f, "{m}"),
            LearnError::ActorGone(a) => write!(f, "actor {a} stopped unexpectedly"),
            LearnError::Actor(a, m) => write!(f, "actor {a}: {m}"),
            LearnError::Rollout(a, m) => write!(f, "rollout from actor {a} refused: {m}"),
            LearnError::Transport(m) => write!(f, "shared-memory transport: {m}"),
            LearnError::Stopped => write!(f, "stopped by a signal"),
            LearnError::Checkpoint(m) => write!(f, "checkpoint: {m}"),
            LearnError::ActorPanicked => write!(f, "an actor thread panicked"),
            LearnError::NonFinite { update, what } => write!(
                f,
                "update {update}: the learner's {what} became NaN or infinite; stopped without publishing \
                 or checkpointing these weights (the newest checkpoint is the last good one; try a lower \
                 learning rate or max_grad_norm)"
            ),
        }
    }
}

impl std::error::Error for LearnError {}

impl From<UnknownEnv> for LearnError {
    fn from(e: UnknownEnv) -> Self {
        LearnError::Env(e)
    }
}

impl From<hive_common::env::EnvError> for LearnError {
    fn from(e: hive_common::env::EnvError) -> Self {
        match e {
            hive_common::env::EnvError::Unknown(e) => LearnError::Env(e),
            invalid => LearnError::Unsupported(invalid.to_string()),
        }
    }
}

impl From<NnError> for LearnError {
    fn from(e: NnError) -> Self {
        LearnError::Network(e)
    }
}
