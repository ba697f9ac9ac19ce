//! How a DQN actor explores: the run's epsilon schedule ([`hive_common::exploration::schedule`]) for
//! this actor, and where on it the actor stands. The actor owns this; the learner only reports the same
//! scheduled rate (it computes it from the config, see `hive_common::exploration`).

use hive_common::config::Config;
use hive_common::exploration::{env_steps_per_vector_step, learning_starts, round_steps, schedule};

/// The exploration of actor `actor` of `actors`: its rate at every env step of the run.
pub struct Exploration {
    rate: Box<dyn Fn(u64) -> f64 + Send>,
}

impl Exploration {
    pub fn for_actor(cfg: &Config, actor: usize, actors: usize) -> Exploration {
        Exploration {
            rate: Box::new(schedule(cfg, actor, actors)),
        }
    }

    /// The exploration rate at the run's env step `step`.
    pub fn epsilon(&self, step: u64) -> f64 {
        (self.rate)(step)
    }

    /// The rate of each vector step `i` of a batch whose first step is the run's env step `start`, when
    /// the run advances `stride` env steps per vector step of this actor.
    pub fn over_batch(&self, start: u64, stride: u64) -> impl Fn(usize) -> f64 + '_ {
        move |i| self.epsilon(start + i as u64 * stride)
    }
}

/// The run's env step, at the earliest, at which the learner publishes weights `version`: version 1
/// before any step, then one more after each round, and rounds of `train_freq` steps (rounded up to
/// whole vector steps, as the learner counts them: [`round_steps`]) train from `learning_starts` on
/// (a drone run's from its first step: [`learning_starts`]). An
/// actor process places itself on the epsilon schedule with it, so a restarted actor does not explore
/// as at the start.
pub fn steps_at_version(cfg: &Config, version: u64) -> u64 {
    let train_every = (round_steps(cfg) * env_steps_per_vector_step(cfg)) as u64;
    match version {
        0 | 1 => 0,
        v => learning_starts(cfg).next_multiple_of(train_every) + (v - 2) * train_every,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn steps_at_version_follows_the_rounds() {
        let mut cfg = Config::defaults();
        (cfg.run.num_envs, cfg.dqn.train_freq, cfg.dqn.learning_starts) = (1, 256, 1000);
        assert_eq!(steps_at_version(&cfg, 1), 0, "the initial weights");
        assert_eq!(
            steps_at_version(&cfg, 2),
            1024,
            "after the first round that trains"
        );
        assert_eq!(steps_at_version(&cfg, 5), 1024 + 3 * 256);
        cfg.run.num_envs = 3; // rounds of ceil(256 / 3) * 3 = 258 steps
        assert_eq!(steps_at_version(&cfg, 3), 1032 + 258);
    }
}
