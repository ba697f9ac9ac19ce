//! The algorithm registry: which learning algorithm a config runs, and the facts about it that the
//! launcher, the progress display and the checkpoints need.
//!
//! [`Algorithm::of`] is the only place that reads the `algo` string; everything else matches on the
//! enum, so a new algorithm is a new variant here and the compiler lists every place that must say
//! what it does.

use crate::config::schema::{Check, ConfigError, KeyDoc};
use crate::config::{ALGOS, Config};
use crate::env::DRONE_ENV_IDS;

/// A learning algorithm, as a config chooses it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Algorithm {
    /// PPO (sync or async), on any env.
    Ppo,
    /// DQN on a single-agent env.
    Dqn,
    /// The drone-swarm DQN of the thesis: `algo = "dqn"` on a drone env, trained in episodes.
    DroneDqn,
    /// PPO-CMA (Hämäläinen et al. 2018) on a continuous-action env: PPO's actors, with a variance
    /// network beside the policy's mean.
    PpoCma,
    /// CMA-ES on the parameters of a deterministic policy: the learner publishes each generation's
    /// candidates, the actors score them in evaluation episodes.
    CmaEs,
}

/// What a run's budget counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Budget {
    /// `total_steps` env steps.
    EnvSteps,
    /// `drone_train.train_episodes` episodes of `drone.episode_steps` env steps of the world each
    /// (the `drone_train.pretrain_episodes` before them are the learner's pre-training set);
    /// `total_steps` does not apply.
    Episodes,
}

impl Algorithm {
    /// The algorithm `cfg` runs; an `algo` other than [`ALGOS`] is refused as the config key would be.
    pub fn of(cfg: &Config) -> Result<Algorithm, ConfigError> {
        match cfg.run.algo.as_str() {
            "ppo" => Ok(Algorithm::Ppo),
            "dqn" if DRONE_ENV_IDS.contains(&cfg.run.env.as_str()) => Ok(Algorithm::DroneDqn),
            "dqn" => Ok(Algorithm::Dqn),
            "ppo_cma" => Ok(Algorithm::PpoCma),
            "cmaes" => Ok(Algorithm::CmaEs),
            other => Err(ConfigError::OutOfRange {
                key: "algo".into(),
                value: toml::Value::String(other.into()).to_string(),
                allowed: KeyDoc {
                    name: "algo".into(),
                    kind: "string",
                    default: toml::Value::String(ALGOS[0].into()),
                    check: Check::OneOf(ALGOS),
                    doc: "",
                }
                .allowed(),
            }),
        }
    }

    /// The `algo` value that chooses it, as run summaries and the first line of `hive train` show it;
    /// it also names the config section of its hyper-parameters (`[ppo]`, `[dqn]`).
    pub fn name(self) -> &'static str {
        match self {
            Algorithm::Ppo => "ppo",
            Algorithm::Dqn | Algorithm::DroneDqn => "dqn",
            Algorithm::PpoCma => "ppo_cma",
            Algorithm::CmaEs => "cmaes",
        }
    }

    /// What its budget counts.
    pub fn budget(self) -> Budget {
        match self {
            Algorithm::Ppo | Algorithm::Dqn | Algorithm::PpoCma | Algorithm::CmaEs => Budget::EnvSteps,
            Algorithm::DroneDqn => Budget::Episodes,
        }
    }

    /// Whether it also runs with `transport = "processes"` (a learner process and actor processes).
    pub fn runs_over_processes(self) -> bool {
        match self {
            Algorithm::Ppo | Algorithm::Dqn | Algorithm::DroneDqn | Algorithm::PpoCma | Algorithm::CmaEs => {
                true
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn config(algo: &str, env: &str) -> Config {
        let mut cfg = crate::config::from_str("", "c.toml", &[]).unwrap();
        cfg.run.algo = algo.into();
        cfg.run.env = env.into();
        cfg
    }

    #[test]
    fn algo_and_env_choose_the_algorithm() {
        assert_eq!(Algorithm::of(&config("ppo", "CartPole-v1")), Ok(Algorithm::Ppo));
        assert_eq!(Algorithm::of(&config("ppo", "Drone-v0")), Ok(Algorithm::Ppo));
        assert_eq!(Algorithm::of(&config("dqn", "CartPole-v1")), Ok(Algorithm::Dqn));
        for env in DRONE_ENV_IDS {
            assert_eq!(Algorithm::of(&config("dqn", env)), Ok(Algorithm::DroneDqn));
        }
        for &name in ALGOS {
            let algorithm = Algorithm::of(&config(name, "CartPole-v1")).unwrap();
            assert_eq!(algorithm.name(), name);
        }
        assert_eq!(Algorithm::DroneDqn.name(), "dqn");
        assert_eq!(Algorithm::DroneDqn.budget(), Budget::Episodes);
    }

    #[test]
    fn an_unknown_algo_is_refused_with_the_allowed_values() {
        let e = Algorithm::of(&config("sac", "CartPole-v1")).unwrap_err();
        let text = e.to_string();
        assert!(
            text.contains("`algo` = \"sac\"") && text.contains("one of ppo, dqn"),
            "{text}"
        );
    }
}
