//! The command line of `hive train` and the config it resolves to.

use std::path::PathBuf;

use hive_common::config::{self, Config};

/// What `hive train` runs with no config: PPO on CartPole-v1 at rl-zoo's hyper-parameters, with two
/// actor processes of 4 envs each (the same 8 envs as the file's single actor).
pub const DEFAULT_CONFIG: &str = include_str!("../../../configs/cartpole-ppo.toml");

/// The command line of `hive train`, already parsed.
#[derive(Debug, Clone, Default)]
pub struct TrainArgs {
    pub config: Option<PathBuf>,
    pub seed: Option<u64>,
    pub steps: Option<u64>,
    pub sets: Vec<String>,
    pub run_dir: Option<PathBuf>,
    /// Print nothing but the final JSON line.
    pub quiet: bool,
    /// Actor processes (`--actors N`): sets `actors` and `transport = "processes"`.
    pub actor_processes: Option<usize>,
    /// Envs per actor (`--envs-per-actor K`): sets `num_envs`.
    pub envs_per_actor: Option<usize>,
    /// `--resume RUN_DIR`: continue that run from its newest checkpoint.
    pub resume: Option<PathBuf>,
    /// `--max-learner-restarts N` (over processes; default [`MAX_LEARNER_RESTARTS`], 0: a learner that
    /// dies ends the run).
    pub max_learner_restarts: Option<u32>,
    /// `--listen ADDR`: remote actors (`hive actors --connect ADDR`) join the run there.
    pub listen: Option<String>,
    /// `--remote-actors N`: how many; they are the run's actors beside the `--actors` local ones.
    pub remote_actors: usize,
}

/// How often a multi-process run's supervisor restarts a learner that died, as it does an actor.
pub const MAX_LEARNER_RESTARTS: u32 = 5;

/// Resolve the config a `hive train` would run: the file (or the built-in default), then `--set`,
/// then `--seed` / `--steps`.
pub fn resolve(args: &TrainArgs) -> Result<Config, String> {
    let sets = overrides(args);
    let config = match &args.config {
        Some(path) => config::load(path, &sets),
        None => {
            // The built-in default shows the whole system: two actor processes of 4 envs each.
            let mut all: Vec<String> = ["actors=2", "num_envs=4", "transport=\"processes\""]
                .iter()
                .map(|s| s.to_string())
                .collect();
            all.extend(sets);
            config::from_str(DEFAULT_CONFIG, "cartpole-ppo", &all)
        }
    };
    config.map_err(|e| e.to_string())
}

/// The command line's changes to a config, as `key=value` overrides: `--set`, `--seed`, `--steps`,
/// `--actors` (with `--remote-actors`: the run's actors are both), `--envs-per-actor`.
pub(super) fn overrides(args: &TrainArgs) -> Vec<String> {
    let mut sets = args.sets.clone();
    if let Some(s) = args.seed {
        sets.push(format!("seed={s}"));
    }
    if let Some(n) = args.steps {
        sets.push(format!("total_steps={n}"));
    }
    if let Some(n) = args.actor_processes {
        sets.push(format!("actors={}", n + args.remote_actors));
        sets.push("transport=\"processes\"".into());
    }
    if let Some(k) = args.envs_per_actor {
        sets.push(format!("num_envs={k}"));
    }
    sets
}
