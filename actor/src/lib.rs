//! The actor: steps K envs, runs batched inference on the newest weights, fills rollouts.
//!
//! - [`ppo_actor`]: sample from the policy, record log-probs and values, bootstrap truncations.
//! - [`ppo_process`]: `hive train-actor`, a PPO actor process over the shared-memory sink; its loop
//!   also runs actor threads.
//! - [`dqn_actor`]: epsilon-greedy on the Q-network, record transitions; [`exploration`]: the epsilon
//!   an actor acts with and where on the run's schedule it stands.
//! - [`dqn_process`]: `hive train-actor` for DQN: transitions over the shared-memory sink, weights
//!   refreshed every M steps, never waiting for training; its loop also runs actor threads in
//!   lockstep (what the learner asks for, on the newest weights).
//! - [`reconnect`]: an actor process that outlives its learner connects to the restarted one.
//! - [`cmaes_actor`]: `hive train-actor` for CMA-ES: score each generation's candidates in
//!   evaluation episodes, its share first, then the others' (so a killed actor's are not missing).
//! - [`transport`]: the shared-memory end ([`transport::RolloutSink`]): credits, heartbeats, weights,
//!   goodbye.
//! - [`bench`]: `hive actor` for the bench (random policy over the sink).
//! - [`random_policy`]: the bench's actor loop body, a fixed random policy filling PPO-layout rollouts.
//!
//! It depends on `hive_common` only: the networks, the seeds, the schedule math, the saved-state
//! decoding and the evaluation episodes it shares with the learner live there. The in-process
//! composition of actor threads with the learner is `hive_deploy::in_process`.

pub mod bench;
pub mod cmaes_actor;
pub mod dqn_actor;
pub mod dqn_process;
pub mod exploration;
pub mod ppo_actor;
pub mod ppo_process;
pub mod random_policy;
pub mod reconnect;
#[cfg(test)]
mod test_sink;
pub mod transport;

use hive_common::env::{VecEnv, VecStepError};
use hive_common::nn::NnError;
use hive_common::shm::{EpisodeRecord, RolloutWriter, TransportError};

/// Why an actor could not step: a network shape mismatch or an action the env refused.
#[derive(Debug)]
pub enum ActorError {
    Network(NnError),
    Step(VecStepError),
    /// A drone world refused a step (see `hive_common::env::drone::DroneError`).
    Drone(String),
    /// The actor's state did not fit the room its batch layout has for it.
    State(String),
    /// The batch had no room for the episodes that ended in it (a layout without
    /// `RolloutLayout::with_episodes`).
    Episodes(String),
    /// A heartbeat during the rollout failed (the transport is gone).
    Heartbeat(TransportError),
}

/// What an actor of a resumed run starts from, out of the run's checkpoint.
#[derive(Debug, Clone, Copy, Default)]
pub struct Resume<'a> {
    /// Updates the checkpoint had done (they seed the envs of an actor that starts anew).
    pub updates: u64,
    /// The learner's observation statistics (for an actor that starts anew).
    pub obs_norm: Option<&'a hive_common::normalize::RunningMeanStd>,
    /// The state this actor sent with its last rollout before the checkpoint, if the checkpoint has it.
    pub state: Option<&'a [u8]>,
    /// The curriculum stage that state's envs are in (0 without a curriculum, and in a new run).
    pub stage: u32,
}

/// Put the actor's state (`save` appends it) into the batch's `ActorState` column, encoded through the
/// actor's reused buffer `buf`.
pub(crate) fn write_state(
    buf: &mut Vec<u8>,
    save: impl FnOnce(&mut Vec<u8>),
    w: &mut RolloutWriter<'_>,
) -> Result<(), ActorError> {
    buf.clear();
    save(buf);
    w.set_actor_state(buf)
        .map_err(|e| ActorError::State(e.to_string()))
}

/// Note the episodes `envs` finished in its last step, whose first row in the batch is `row`: one
/// record per env that ended one (the `VecEnv` lists them in env order), with the env's own return.
pub(crate) fn note_episodes(envs: &VecEnv, row: usize, out: &mut Vec<EpisodeRecord>) {
    let ended = (0..envs.num_envs()).filter(|&e| envs.terminated()[e] || envs.truncated()[e]);
    let episodes = envs.finished_episodes().iter().zip(envs.finished_successes());
    for (e, (ep, &success)) in ended.zip(episodes) {
        out.push(EpisodeRecord {
            row: (row + e) as u32,
            ret: ep.ret,
            len: ep.len as u64,
            success,
        });
    }
}

/// Put the batch's episodes (noted while it was written) into its `Episodes` column, replacing any a
/// reused buffer still held, and forget them.
pub(crate) fn write_episodes(
    episodes: &mut Vec<EpisodeRecord>,
    w: &mut RolloutWriter<'_>,
) -> Result<(), ActorError> {
    w.clear_episodes();
    for e in episodes.drain(..) {
        w.push_episode(&e)
            .map_err(|e| ActorError::Episodes(e.to_string()))?;
    }
    Ok(())
}

impl std::fmt::Display for ActorError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            ActorError::Network(e) => write!(f, "actor network: {e}"),
            ActorError::Step(e) => write!(f, "actor step: {e}"),
            ActorError::Drone(e) => write!(f, "actor drone step: {e}"),
            ActorError::State(e) => write!(f, "actor state: {e}"),
            ActorError::Episodes(e) => write!(f, "actor episodes: {e}"),
            ActorError::Heartbeat(e) => write!(f, "actor heartbeat: {e}"),
        }
    }
}

impl std::error::Error for ActorError {}

impl From<NnError> for ActorError {
    fn from(e: NnError) -> Self {
        ActorError::Network(e)
    }
}

impl From<TransportError> for ActorError {
    fn from(e: TransportError) -> Self {
        ActorError::Heartbeat(e)
    }
}

impl From<VecStepError> for ActorError {
    fn from(e: VecStepError) -> Self {
        ActorError::Step(e)
    }
}
