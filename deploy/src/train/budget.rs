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

/// The env steps the progress display counts to: `total_steps`, but for an episode budget in one
/// process (the drone trainer) its training episodes' steps (what its updates report; pre-training is
/// not counted). Over processes the drone's config is already in transitions.
pub(super) fn progress_total(cfg: &Config, algorithm: Algorithm) -> u64 {
    match algorithm.budget() {
        Budget::Episodes if cfg.run.transport == "threads" => {
            cfg.drone_train.train_episodes as u64 * cfg.drone.episode_steps as u64
        }
        Budget::Episodes | Budget::EnvSteps => cfg.run.total_steps,
    }
}

/// The env steps a resumed run trains up to, and the config keys that set them (for the error when a
/// checkpoint already holds them all).
pub(super) fn resume_total(cfg: &Config, algorithm: Algorithm) -> (u64, &'static str) {
    match algorithm.budget() {
        // The drone trainer's budget is its training episodes (`drone_train.train_episodes`).
        Budget::Episodes => (
            progress_total(cfg, algorithm),
            "drone_train.train_episodes x drone.episode_steps",
        ),
        Budget::EnvSteps => (cfg.run.total_steps, "total_steps"),
    }
}
