//! What an actor hands the learner: a PPO rollout or a chunk of DQN transitions, as flat arrays.
//!
//! These are the in-process forms; the shared-memory transport lays the same arrays out behind a
//! `#[repr(C)]` header. Buffers travel back to the actor after use (that is the credit), so steady
//! state allocates nothing.

use hive_common::env::EpisodeStats;

/// Who produced a batch and with which weights: the learner's accounting key.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct BatchId {
    pub actor: u32,
    pub seq: u64,
    pub policy_version: u64,
}

/// `n_steps` steps of `num_envs` envs, time-major (`t * num_envs + e`).
#[derive(Debug, Clone, Default)]
pub struct Rollout {
    pub id: BatchId,
    pub num_envs: usize,
    pub n_steps: usize,
    pub obs_dim: usize,
    pub action_len: usize,
    /// Observations the actions were taken on (normalised if the run normalises).
    pub obs: Vec<f32>,
    /// Actions as taken (a discrete index as `f32`; Gaussian samples unclipped).
    pub actions: Vec<f32>,
    pub logprobs: Vec<f32>,
    pub values: Vec<f32>,
    /// Rewards as trained on (scaled if the run scales them).
    pub rewards: Vec<f32>,
    pub terminated: Vec<bool>,
    pub truncated: Vec<bool>,
    /// V(true final observation) at truncated steps, 0 elsewhere.
    pub truncated_values: Vec<f32>,
    /// V(observation after the last step), per env.
    pub last_values: Vec<f32>,
    /// Episodes that finished during this rollout, with their raw (unscaled) returns.
    pub episodes: Vec<EpisodeStats>,
}

impl Rollout {
    /// Size every array for `n_steps` × `num_envs`, keeping allocations when the shape is unchanged.
    pub fn reshape(&mut self, num_envs: usize, n_steps: usize, obs_dim: usize, action_len: usize) {
        let n = num_envs * n_steps;
        self.num_envs = num_envs;
        self.n_steps = n_steps;
        self.obs_dim = obs_dim;
        self.action_len = action_len;
        self.obs.resize(n * obs_dim, 0.0);
        self.actions.resize(n * action_len, 0.0);
        self.logprobs.resize(n, 0.0);
        self.values.resize(n, 0.0);
        self.rewards.resize(n, 0.0);
        self.terminated.resize(n, false);
        self.truncated.resize(n, false);
        self.truncated_values.resize(n, 0.0);
        self.last_values.resize(num_envs, 0.0);
        self.episodes.clear();
    }

    pub fn len(&self) -> usize {
        self.num_envs * self.n_steps
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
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
