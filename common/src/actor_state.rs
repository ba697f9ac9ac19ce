//! The state an actor sends with every batch, decoded, and whether a saved one fits a run. The actors
//! load their state through these decoders, and the learner (which must not build an actor) asks
//! [`ppo_state_fits`] / [`dqn_state_fits`] whether an actor will continue from a checkpoint's state:
//! one rule for both, so a resumed run continues exactly the episodes its actors continue.

use crate::config::Config;
use crate::env::drone::{Runner, View};
use crate::env::{ObsDtype, VecEnv};
use crate::normalize::RunningMeanStd;
use crate::seed::actor_seed;
use crate::state::{self, StateError};

/// A PPO actor's saved state (as `PpoActor::save_state` writes it): its envs' bytes, its action
/// sampler, its observation statistics and its current (normalised) observations.
pub struct PpoState<'a> {
    pub envs: &'a [u8],
    pub rng: [u8; 56],
    pub obs_stats: Option<RunningMeanStd>,
    pub obs: Vec<f32>,
}

impl<'a> PpoState<'a> {
    /// Decode `bytes` for an actor `into` names, whose observations are `obs_len` values and whose
    /// normaliser (if it has one) has `stats_dims` dimensions; refused for other sizes. The envs' bytes
    /// are only split off: the actor's [`VecEnv::load_state`] checks them.
    pub fn decode(
        into: &str,
        bytes: &'a [u8],
        obs_len: usize,
        stats_dims: Option<usize>,
    ) -> Result<PpoState<'a>, StateError> {
        let (envs, rest) = state::split_bytes(into, bytes)?;
        let (rng, obs_stats, obs): ([u8; 56], Option<RunningMeanStd>, Vec<f32>) = state::read(into, rest)?;
        if obs.len() != obs_len || obs_stats.as_ref().map(|s| s.mean.len()) != stats_dims {
            return Err(StateError {
                into: into.to_string(),
                reason: "its observations or normaliser have other sizes".into(),
            });
        }
        Ok(PpoState {
            envs,
            rng,
            obs_stats,
            obs,
        })
    }
}

/// What a PPO actor's saved state is loaded into, for its error messages.
pub fn ppo_into(envs: &VecEnv) -> String {
    format!("a PPO actor of {} {} envs", envs.num_envs(), envs.id())
}

/// Whether PPO actor `id` of the run `cfg` configures (its first incarnation) would continue from
/// `bytes`: the decoding of [`PpoState::decode`] and its envs' own check, on envs built as the actor's
/// (with `cfg`'s env parameters: in a curriculum, the config of the stage the state's envs are in).
pub fn ppo_state_fits(cfg: &Config, id: u32, bytes: &[u8]) -> bool {
    let seed = actor_seed(cfg.run.seed, id, 0, 0);
    let Ok(mut envs) = VecEnv::with_params(&cfg.run.env, &cfg.env_params(), cfg.run.num_envs, seed) else {
        return false;
    };
    let d = envs.obs_dim();
    // A pixel actor keeps no f32 copy of its frames (its envs' state has them) nor statistics.
    let (obs_len, stats_dims) = match envs.obs_dtype() {
        ObsDtype::F32 => (envs.num_envs() * d, cfg.ppo.norm_obs.then_some(d)),
        ObsDtype::U8 => (0, None),
    };
    PpoState::decode(&ppo_into(&envs), bytes, obs_len, stats_dims)
        .and_then(|s| envs.load_state(s.envs))
        .is_ok()
}

/// A DQN actor's saved state (as `DqnActor::save_state` writes it): its envs' (or drone world's) bytes
/// and its exploration generator.
pub struct DqnState<'a> {
    pub envs: &'a [u8],
    pub rng: [u8; 56],
}

/// What a DQN actor's saved state is loaded into, for its error messages.
pub const DQN_INTO: &str = "a DQN actor";

impl<'a> DqnState<'a> {
    pub fn decode(bytes: &'a [u8]) -> Result<DqnState<'a>, StateError> {
        let (envs, rest) = state::split_bytes(DQN_INTO, bytes)?;
        let rng: [u8; 56] = state::read(DQN_INTO, rest)?;
        Ok(DqnState { envs, rng })
    }
}

/// The episode a drone actor is in the middle of: it counts the team's return, the steps and whether
/// the success condition held at any step, and records the episode in its batch when it ends.
#[derive(Debug, Clone, Copy, Default, PartialEq, bincode::Encode, bincode::Decode)]
pub struct DroneEpisode {
    pub ret: f64,
    pub len: u64,
    pub success: bool,
}

/// A drone actor's part of [`DqnState::envs`]: its world's bytes, then its running episode.
pub fn drone_envs(bytes: &[u8]) -> Result<(&[u8], DroneEpisode), StateError> {
    let (world, rest) = state::split_bytes(DQN_INTO, bytes)?;
    Ok((world, state::read(DQN_INTO, rest)?))
}

/// Whether a DQN actor of the run `cfg` configures would continue from `bytes`: [`DqnState::decode`]
/// and the envs' (or the drone world's) own check, on envs built as the actor builds them.
pub fn dqn_state_fits(cfg: &Config, bytes: &[u8]) -> bool {
    let Ok(s) = DqnState::decode(bytes) else {
        return false;
    };
    match View::of_env(&cfg.run.env) {
        None => {
            VecEnv::new(&cfg.run.env, cfg.run.num_envs, 0).is_ok_and(|mut v| v.load_state(s.envs).is_ok())
        }
        Some(view) => Runner::new(&cfg.drone_params(), view).is_ok_and(|mut r| {
            r.reset(Some(0));
            drone_envs(s.envs).is_ok_and(|(world, _)| r.load_state(world).is_ok())
        }),
    }
}
