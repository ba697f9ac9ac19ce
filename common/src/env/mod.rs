//! Environments in Gymnasium's terms.
//!
//! An [`Env`] is reset with an optional seed and stepped with one action; it writes its observation
//! into a caller-owned `f32` slice so that a vector of envs (and later an actor writing straight into
//! shared memory) never allocates per step. [`VecEnv`] steps K envs together with auto-reset and keeps
//! the true final observation of every finished episode, so PPO can bootstrap truncated episodes.

mod space;
mod vec_env;

pub use space::Space;
pub use vec_env::{EpisodeStats, VecEnv};

/// One action, borrowed: a discrete index, a continuous vector, or one index per sub-space.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Action<'a> {
    Discrete(usize),
    Continuous(&'a [f32]),
    MultiDiscrete(&'a [usize]),
}

/// What one step returns besides the observation. The reward is `f64` because Gymnasium's rewards are
/// Python floats (or float32 values widened to them); traces compare it exactly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Step {
    pub reward: f64,
    pub terminated: bool,
    pub truncated: bool,
}

/// A single environment. `reset`/`step` write the observation into `obs`, whose length is
/// `observation_space().flat_len()`.
pub trait Env: Send {
    /// The registered id, e.g. `CartPole-v1`.
    fn id(&self) -> &'static str;
    fn observation_space(&self) -> Space;
    fn action_space(&self) -> Space;
    /// Gymnasium's `max_episode_steps` for this id (the `TimeLimit` wrapper's truncation), if any.
    fn max_episode_steps(&self) -> Option<usize>;
    /// `Some(seed)` re-seeds the env's generator exactly as Gymnasium's `reset(seed=...)` does;
    /// `None` continues with the current generator.
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]);
    /// Apply `action`; `truncated` includes the time limit.
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) -> Step;
    /// The reward at which Gymnasium / rl-zoo consider the env solved (CartPole 475), if it has one.
    fn reward_threshold(&self) -> Option<f64> {
        None
    }
}

/// Every environment id that [`make`] knows, in the order `hive env list` prints them.
pub const ENV_IDS: &[&str] = &[];

/// Build an environment by its Gymnasium id.
pub fn make(id: &str) -> Result<Box<dyn Env>, UnknownEnv> {
    Err(UnknownEnv { id: id.to_string() })
}

/// An id that [`make`] does not know.
#[derive(Debug, Clone, PartialEq)]
pub struct UnknownEnv {
    pub id: String,
}

impl std::fmt::Display for UnknownEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "unknown environment `{}`; known: {}",
            self.id,
            ENV_IDS.join(", ")
        )
    }
}

impl std::error::Error for UnknownEnv {}
