//! What a run trains for, in what its algorithm's budget counts ([`Budget`]): the words of the first
//! line of `hive train`, the progress display's total, and how far `--resume` may continue.

use hive_common::algorithm::{Algorithm, Budget};
use hive_common::config::Config;

/// The first line's words for it: env steps, or for an episode budget (the drone DQN's; `total_steps`
/// only sizes the progress display) its pre-training and training episodes.
pub(super) fn describe(cfg: &Config, algorithm: Algorithm) -> String {
    match algorithm.budget() {
        Budget::Episodes => {
            let dt = &cfg.drone_train;
            format!(
                "{} pre-training + {} training episodes of {} steps",
                dt.pretrain_episodes, dt.train_episodes, cfg.drone.episode_steps
            )
        }
        Budget::EnvSteps => format!("{} steps", cfg.run.total_steps),
    }
}

/// The env steps the progress display counts to: `total_steps`, but for an episode budget (the drone
/// DQN, in one process or over processes) its training episodes' steps of the world (what its updates
/// report; the pre-training set is the learner's and not counted).
pub(super) fn progress_total(cfg: &Config, algorithm: Algorithm) -> u64 {
    match algorithm.budget() {
        Budget::Episodes => cfg.drone_train.train_episodes as u64 * cfg.drone.episode_steps as u64,
        Budget::EnvSteps => cfg.run.total_steps,
    }
}

/// The env steps a resumed run trains up to, and the config keys that set them (for the error when a
/// checkpoint already holds them all).
pub(super) fn resume_total(cfg: &Config, algorithm: Algorithm) -> (u64, &'static str) {
    match algorithm.budget() {
        // The drone DQN's budget is its training episodes (`drone_train.train_episodes`).
        Budget::Episodes => (
            progress_total(cfg, algorithm),
            "drone_train.train_episodes x drone.episode_steps",
        ),
        Budget::EnvSteps => (cfg.run.total_steps, "total_steps"),
    }
}
