//! The policies `hive eval --env ID --policy random|scripted` plays without a checkpoint: the floor
//! and the bar a trained policy is measured against.
//!
//! - `random`: uniform actions (a `Discrete` index, or each `Box` component uniform in its bounds) from
//!   a generator seeded with the evaluation's seed; every env has it.
//! - `scripted`: the level's script ([`fps::Game::scripted_action`]), which reads the world, not the
//!   pixels; only the FPS levels have one.

use std::cell::Cell;

use hive_common::env::{Env, Space, fps, registry};
use hive_common::eval::{EvalResult, EvalStep, Greedy, evaluate_env};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// A policy that needs no weights.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum BuiltinPolicy {
    Random,
    Scripted,
}

impl BuiltinPolicy {
    pub fn name(self) -> &'static str {
        match self {
            BuiltinPolicy::Random => "random",
            BuiltinPolicy::Scripted => "scripted",
        }
    }
}

/// Refuse `scripted` on an env without a script, naming the envs that have one.
pub fn check(policy: BuiltinPolicy, env: &dyn Env) -> Result<(), String> {
    if policy == BuiltinPolicy::Scripted && env.as_game().is_none() {
        return Err(format!(
            "--policy scripted: {} has no scripted policy; envs that have one: {} (--policy random plays any env)",
            env.id(),
            registry::game_ids().join(", ")
        ));
    }
    Ok(())
}

/// Run `episodes` episodes of `policy` on `env` (seeded once with `seed`), every step shown to
/// `observer`. Refused as [`check`] refuses.
pub fn evaluate(
    env: Box<dyn Env>,
    policy: BuiltinPolicy,
    episodes: usize,
    seed: u64,
    observer: &mut dyn FnMut(&EvalStep<'_>),
) -> Result<EvalResult, String> {
    check(policy, &*env)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let space = env.action_space();
    Ok(match (policy, &space) {
        (BuiltinPolicy::Scripted, _) => {
            // The script reads the world, which the policy function (given only the observation)
            // cannot: the observer, shown the env after every reset and step, asks it for the next action.
            let next = Cell::new(0usize);
            let mut watch = |step: &EvalStep<'_>| {
                if let Some(g) = step.env.as_game() {
                    next.set(g.scripted_action());
                }
                observer(step);
            };
            let mut act = |_: &[f32]| next.get();
            evaluate_env(env, episodes, seed, None, Greedy::Discrete(&mut act), &mut watch)
        }
        (BuiltinPolicy::Random, Space::Discrete(n)) => {
            let n = *n;
            let mut act = |_: &[f32]| rng.random_range(0..n);
            evaluate_env(env, episodes, seed, None, Greedy::Discrete(&mut act), observer)
        }
        (BuiltinPolicy::Random, Space::Box { low, high, .. }) => {
            let mut act = |_: &[f32], out: &mut [f32]| {
                for ((a, l), h) in out.iter_mut().zip(low).zip(high) {
                    *a = rng.random_range(l.max(-1e6)..=h.min(1e6));
                }
            };
            evaluate_env(env, episodes, seed, None, Greedy::Continuous(&mut act), observer)
        }
        (BuiltinPolicy::Random, other) => {
            return Err(format!(
                "--policy random: evaluation does not step the action space {other} of {}",
                env.id()
            ));
        }
    })
}

/// The FPS counters over evaluation episodes, read from the env at each episode's end.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Counters {
    episodes: usize,
    kills: u64,
    shots: u64,
    flags: usize,
    has_flag: bool,
}

impl Counters {
    /// Count `step`'s episode if it just ended on an FPS level.
    pub fn observe(&mut self, step: &EvalStep<'_>) {
        let Some(game) = step.env.as_game().filter(|_| step.done) else {
            return;
        };
        let s: fps::world::Stats = game.stats();
        self.episodes += 1;
        self.kills += u64::from(s.kills);
        self.shots += u64::from(s.shots);
        self.flags += usize::from(s.flag_reached);
        self.has_flag = game.has_flag();
    }

    /// `kills` and `ammo_used` (means per episode) and, on a level with a flag, `flag_reached` (the
    /// rate), added to `summary`; nothing for an env that is not an FPS level.
    pub fn add_to(&self, summary: &mut serde_json::Value) {
        if self.episodes == 0 {
            return;
        }
        let n = self.episodes as f64;
        summary["kills"] = (self.kills as f64 / n).into();
        summary["ammo_used"] = (self.shots as f64 / n).into();
        if self.has_flag {
            summary["flag_reached"] = (self.flags as f64 / n).into();
        }
    }
}
