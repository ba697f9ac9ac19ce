//! DQN's chunk of transitions, as the in-process actor thread hands it over. (PPO rollouts use the
//! shared-memory layout in both transports: `hive_common::shm::RolloutLayout`.) Buffers travel back
//! to the actor after use, so steady state allocates nothing.

use hive_common::env::EpisodeStats;

/// Who produced a batch and with which weights: the learner's accounting key.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BatchId {
    pub actor: u32,
    pub seq: u64,
    pub policy_version: u64,
}

/// DQN transitions from `num_envs` envs over some steps: row `i` is (obs, action, reward, next_obs,
/// terminated), `next_obs` being the true final observation when the episode ended.
#[derive(Debug, Clone, Default)]
pub struct Transitions {
    pub id: BatchId,
    pub obs_dim: usize,
    pub obs: Vec<f32>,
    pub actions: Vec<usize>,
    pub rewards: Vec<f32>,
    pub next_obs: Vec<f32>,
    pub terminated: Vec<bool>,
    pub episodes: Vec<EpisodeStats>,
}

impl Transitions {
    pub fn clear(&mut self, obs_dim: usize) {
        self.obs_dim = obs_dim;
        self.obs.clear();
        self.actions.clear();
        self.rewards.clear();
        self.next_obs.clear();
        self.terminated.clear();
        self.episodes.clear();
    }

    pub fn len(&self) -> usize {
        self.actions.len()
    }

    pub fn is_empty(&self) -> bool {
        self.actions.is_empty()
    }
}
