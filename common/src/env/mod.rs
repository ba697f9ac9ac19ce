//! Environments in Gymnasium's terms.
//!
//! An [`Env`] is reset with an optional seed and stepped with one action; it writes its observation
//! into a caller-owned slice so that a vector of envs (and later an actor writing straight into
//! shared memory) never allocates per step: `f32`, or `u8` for pixels ([`Env::obs_dtype`], [`ObsElem`]).
//! [`VecEnv`] steps K envs together with auto-reset and keeps the true final observation of every
//! finished episode, so PPO can bootstrap truncated episodes.
//!
//! The classic-control envs ([`CartPole`], [`Acrobot`], [`Pendulum`], [`MountainCarContinuous`]) are
//! transcriptions of Gymnasium 1.x that match it bit for bit (including its `TimeLimit`), checked
//! against recorded fixtures in `tests/tests/gymnasium_exact.rs`. What that takes lives in two
//! modules: [`numpy_rng`] (NumPy's `SeedSequence` + `PCG64` + `uniform`, as `reset(seed)` uses them)
//! and [`numpy_math`] (the NumPy 2 scalar operations whose results differ from the obvious Rust).
//! A `step` with an action outside the action space panics, as Gymnasium asserts; untrusted actions
//! go through [`Space::check_action`] (the [`VecEnv`] step methods and `hive env trace` do that).
//!
//! Every env is built through [`registry`]: `registry::make(id, &cfg.env_params())` (or [`make`] with
//! the default parameters), so an env with parameters reads them from its own config section.
//! **To add an env**: write `common/src/env/<name>.rs` implementing [`Env`], and add one line to the
//! table in `registry.rs` (id, summary, observation and action kinds, whether it draws, constructor).

mod acrobot;
pub mod cart_double_pendulum;
mod cartpole;
mod dot_center;
pub mod drone;
pub mod fps;
mod mountain_car_continuous;
pub mod numpy_math;
pub mod numpy_rng;
mod obs;
mod pendulum;
pub mod registry;
pub mod scene;
mod space;
mod vec_env;

pub use acrobot::Acrobot;
pub use cart_double_pendulum::{CartDoublePendulum, DoublePendulumParams};
pub use cartpole::CartPole;
pub use dot_center::DotCenter;
pub use drone::{Centralized as DroneCentralized, Distributed as DroneDistributed, DroneParams};
pub use mountain_car_continuous::MountainCarContinuous;
pub use obs::{Obs, ObsDtype, ObsElem, ObsVec};
pub use pendulum::Pendulum;
pub use registry::{EnvError, EnvParams, UnknownEnv};
pub use space::{ActionError, Space};
pub use vec_env::{Autoreset, EpisodeStats, VecEnv, VecStepError};

use numpy_rng::NumpyRng;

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
    /// `None` continues with the current generator, or, on an env never seeded, starts one from OS
    /// entropy (as Gymnasium does), so that episode is not reproducible.
    fn reset(&mut self, seed: Option<u64>, obs: &mut [f32]);
    /// Apply `action`; `truncated` includes the time limit.
    fn step(&mut self, action: Action<'_>, obs: &mut [f32]) -> Step;
    /// The element type this env's observations are natively: `F32` (the default) or `U8` for pixels,
    /// which such an env writes through [`Env::reset_u8`] and [`Env::step_u8`] (its `f32` methods write
    /// the same frame scaled by 1/255, as the network sees it, for tools that read `f32`).
    fn obs_dtype(&self) -> ObsDtype {
        ObsDtype::F32
    }
    /// [`Env::reset`] writing `u8` observations; only an env whose [`Env::obs_dtype`] is `U8` has it
    /// (asking another is a programming error, hence a panic).
    fn reset_u8(&mut self, seed: Option<u64>, obs: &mut [u8]) {
        let _ = (seed, obs);
        panic!("{} has f32 observations, not u8", self.id())
    }
    /// [`Env::step`] writing `u8` observations; see [`Env::reset_u8`].
    fn step_u8(&mut self, action: Action<'_>, obs: &mut [u8]) -> Step {
        let _ = (action, obs);
        panic!("{} has f32 observations, not u8", self.id())
    }
    /// The reward at which Gymnasium / rl-zoo consider the env solved (CartPole 475), if it has one.
    fn reward_threshold(&self) -> Option<f64> {
        None
    }
    /// A picture of the current state, for `hive eval --render`. `None` (the default) for an env that
    /// cannot draw itself or is drawn from its observation ([`scene::from_observation`]).
    fn scene(&self) -> Option<scene::Scene> {
        None
    }
    /// Whether the episode so far counts as a success, for an env that defines one (evaluation reports
    /// the success rate); `None` (the default) where there is no such notion, as in classic control.
    fn success(&self) -> Option<bool> {
        None
    }
    /// The FPS level behind this env, with what it offers beyond an env (its scripted policy, the
    /// episode's counters, the person's view); `None` (the default) for every other env.
    fn as_game(&self) -> Option<&dyn fps::Game> {
        None
    }
    /// [`Env::as_game`], mutable (the person's view draws into buffers the level keeps).
    fn as_game_mut(&mut self) -> Option<&mut dyn fps::Game> {
        None
    }
    /// Append everything that decides this env's future (physics state, generator, step counter) to
    /// `out`, in the fixed-length encoding of [`crate::state`], so a checkpoint continues its episode exactly.
    fn save_state(&self, out: &mut Vec<u8>);
    /// Put back what [`Env::save_state`] wrote. Refused, leaving the env as it was, for the state of
    /// another env (or of a drone world with other parameters).
    fn load_state(&mut self, bytes: &[u8]) -> Result<(), crate::state::StateError>;
}

/// The Gymnasium ids of the registry, in its order (each has a Gymnasium fixture; the drone ids,
/// which Gymnasium does not have, are in [`DRONE_ENV_IDS`]). A test checks both are registered.
pub const ENV_IDS: &[&str] = &[CartPole::ID, Acrobot::ID, Pendulum::ID, MountainCarContinuous::ID];

/// Hive's own control envs (no Gymnasium counterpart; their parameters are their config section's,
/// here `[double_pendulum]`).
pub const CONTROL_ENV_IDS: &[&str] = &[CartDoublePendulum::ID];

/// The drone views of the registry (their world is the config's `[drone]` section).
pub const DRONE_ENV_IDS: &[&str] = &[DroneDistributed::ID, DroneCentralized::ID];

/// Test envs the registry also builds: not Gymnasium's ([`DotCenter`]: u8
/// pixel frames, for the pixel path end to end).
pub const TEST_ENV_IDS: &[&str] = &[DotCenter::ID];

/// [`registry::make`] with the default parameters (for the drone ids: `DroneParams::default()`, one
/// drone on 6x6), for callers without a config at hand. It needs a `reset` before the first `step`.
pub fn make(id: &str) -> Result<Box<dyn Env>, UnknownEnv> {
    registry::make(id, &registry::EnvParams::default()).map_err(|e| match e {
        EnvError::Unknown(e) => e,
        // The default parameters build every registered env (a registry test checks it).
        EnvError::Invalid { .. } => UnknownEnv { id: id.to_string() },
    })
}

/// Gymnasium's `Env.reset(seed)` seeding rule: `Some(seed)` starts a fresh NumPy generator from
/// `SeedSequence(seed)`; `None` keeps the current one, or, on an env never seeded, starts one from OS
/// entropy (NumPy's `SeedSequence(None)`), so that first episode is not reproducible.
fn seeded(rng: &mut Option<NumpyRng>, seed: Option<u64>) -> &mut NumpyRng {
    if let Some(seed) = seed {
        *rng = Some(NumpyRng::from_seed(seed));
    }
    rng.get_or_insert_with(NumpyRng::from_entropy)
}
