//! The drone-swarm DQN of the thesis (chapters 3–5): double DQN on the thesis CNN, trained in *episodes*
//! (500 random-policy pre-training episodes, then 1000 epsilon-greedy ones, by default), with the replay
//! variants of [`crate::memory`] and the epsilon profiles of [`hive_common::exploration::EpsProfile`].
//!
//! - [`runner`] (in `hive_common`, as the actor processes step it too): steps a `DroneSwarm` in the
//!   distributed or centralized view and hands out transitions.
//! - [`pretrain`]: the random-policy pre-training set, stored to and reloaded from disk.
//! - [`train_on`]: the drone DQN as an [`crate::algorithm::Algorithm`] over any transition feed
//!   (`hive train` runs it for `env = "Drone-v0"` / `"DroneCentralized-v0"` with `algo = "dqn"`, over
//!   an actor thread or actor processes); it reads `[dqn]` for the learning rate, batch, gamma, target
//!   interval, train_freq, gradient_steps, buffer, loss and clip, `[drone]` for the world,
//!   `[drone_train]` for the episode budget, epsilon profile, n-step returns, validation and network,
//!   `[replay]` for the replay variant.
//! - [`eval`]: success rate and mean reward per step of a model (or of the look-ahead heuristic) over test
//!   episodes, on any world (a distributed model runs with any number of drones and targets).
//! - [`lookahead`]: the exhaustive look-ahead baseline.
//! - [`nstep`]: n-step returns into the replay (`drone_train.n_step`).
//!
//! It is an algorithm of its own, not [`crate::dqn`]'s, because the thesis's budget is episodes with a
//! schedule per episode, a pre-training set, n-step returns and (simultaneous mode) several
//! transitions per env step; the TD step, optimizer, target update and checkpoint sections are DQN's.

pub mod eval;
pub mod lookahead;
pub mod nstep;
pub mod pretrain;
mod train;

pub use eval::{DroneEval, Policy, evaluate, evaluate_params};
pub use hive_common::env::drone::runner;
pub use runner::{Runner, View};
pub use train::{TrainedDrone, train_on};

use hive_common::config::Config;
use hive_common::env::{DroneCentralized, DroneDistributed};
use hive_common::nn::Spec;

use crate::LearnError;

/// Whether `env` names a drone view (`Drone-v0`, `DroneCentralized-v0`).
pub fn is_drone_env(env: &str) -> bool {
    env == DroneDistributed::ID || env == DroneCentralized::ID
}

/// The view a config's `env` names.
pub fn view_of(cfg: &Config) -> Result<View, LearnError> {
    View::of_env(&cfg.run.env).ok_or_else(|| {
        LearnError::Unsupported(format!(
            "`{}` is not a drone env; expected {} or {}",
            cfg.run.env,
            DroneDistributed::ID,
            DroneCentralized::ID
        ))
    })
}

/// Transitions (rows of a batch) per env step of the world `cfg` describes: every drone's with
/// simultaneous moves, else the mover's.
pub fn rows_per_step(cfg: &Config) -> Result<usize, LearnError> {
    Ok(Runner::new(&cfg.drone_params(), view_of(cfg)?)?.rows_per_step())
}

/// The network a config trains (see [`hive_common::network::drone_cnn`]): 3 input channels and 5
/// actions (distributed), or 1 + N channels and 5^N actions (centralized).
pub fn network_for(cfg: &Config) -> Result<Spec, LearnError> {
    view_of(cfg)?;
    let (spec, _) = hive_common::network::drone_cnn(cfg).map_err(LearnError::Unsupported)?;
    Ok(spec)
}

impl From<hive_common::env::drone::DroneError> for LearnError {
    fn from(e: hive_common::env::drone::DroneError) -> Self {
        LearnError::Unsupported(e.to_string())
    }
}
