//! A PPO actor: steps its K envs with the policy on a given weights slice and fills a [`Rollout`].

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use hive_common::env::{Space, UnknownEnv, VecEnv};
use hive_common::nn::{ActorCritic, ActorCriticWorkspace, PolicyHead, categorical, gaussian};
use hive_common::normalize::{RewardScaler, RunningMeanStd};

use crate::ActorError;
use crate::rollout::Rollout;

/// Options an actor applies to what it sees before the learner does.
#[derive(Debug, Clone)]
pub struct PpoActorOptions {
    pub norm_obs: bool,
    pub norm_reward: bool,
    pub reward_scale: f32,
    pub gamma: f64,
}

/// K envs, a policy, and the running statistics of this actor.
pub struct PpoActor {
    pub envs: VecEnv,
    net: ActorCritic,
    ws: ActorCriticWorkspace,
    /// Action bounds the env's action is clipped to (Gaussian policies).
    bounds: Option<(Vec<f32>, Vec<f32>)>,
    rng: ChaCha8Rng,
    opts: PpoActorOptions,
    pub obs_stats: Option<RunningMeanStd>,
    reward_scaler: Option<RewardScaler>,
    /// Current observations, normalised as the policy sees them.
    obs: Vec<f32>,
    env_actions: Vec<f32>,
    discrete_actions: Vec<usize>,
    final_obs: Vec<f32>,
    final_rows: Vec<usize>,
    logp: Vec<f32>,
    rewards: Vec<f32>,
    done: Vec<bool>,
}

impl PpoActor {
    /// Env `i` is seeded with `seed + i`; the action sampler with `seed` as well (its own stream).
    pub fn new(
        env_id: &str,
        num_envs: usize,
        seed: u64,
        net: ActorCritic,
        opts: PpoActorOptions,
    ) -> Result<PpoActor, UnknownEnv> {
        let envs = VecEnv::new(env_id, num_envs, seed)?;
        let obs_dim = net.obs_size();
        let bounds = match envs.action_space() {
            Space::Box { low, high, .. } => Some((low.clone(), high.clone())),
            _ => None,
        };
        let mut actor = PpoActor {
            obs_stats: opts.norm_obs.then(|| RunningMeanStd::new(obs_dim)),
            reward_scaler: opts.norm_reward.then(|| RewardScaler::new(num_envs, opts.gamma)),
            envs,
            ws: ActorCriticWorkspace::new(&net),
            net,
            bounds,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_ac70),
            opts,
            obs: vec![0.0; num_envs * obs_dim],
            env_actions: Vec::new(),
            discrete_actions: vec![0; num_envs],
            logp: vec![0.0; num_envs],
            final_obs: Vec::new(),
            final_rows: Vec::new(),
            rewards: vec![0.0; num_envs],
            done: vec![false; num_envs],
        };
        actor.observe_current();
        Ok(actor)
    }

    /// Copy the envs' observations into `self.obs`, updating and applying normalisation.
    fn observe_current(&mut self) {
        self.obs.copy_from_slice(self.envs.obs());
        if let Some(stats) = &mut self.obs_stats {
            stats.update(&self.obs);
            stats.normalize(&mut self.obs, 10.0);
        }
    }

    /// Step `rollout.n_steps` times with `params`, writing everything PPO needs into `rollout`.
    pub fn collect(&mut self, params: &[f32], rollout: &mut Rollout) -> Result<(), ActorError> {
        let k = self.envs.num_envs();
        let d = self.net.obs_size();
        let head = self.net.head();
        let a_len = match head {
            PolicyHead::Categorical { .. } => 1,
            PolicyHead::Gaussian { dims } => dims,
        };
        let n_steps = rollout.n_steps;
        rollout.reshape(k, n_steps, d, a_len);
        for t in 0..n_steps {
            let row = t * k;
            rollout.obs[row * d..(row + k) * d].copy_from_slice(&self.obs);
            let (out, values) = self.ws.forward(&self.net, params, &self.obs, k)?;
            rollout.values[row..row + k].copy_from_slice(values);
            // Sample actions and their log-probabilities.
            match head {
                PolicyHead::Categorical { actions: n } => {
                    categorical::sample(out, n, &mut self.rng, &mut self.discrete_actions)?;
                    categorical::log_prob(out, n, &self.discrete_actions, &mut self.logp)?;
                    for e in 0..k {
                        rollout.actions[row + e] = self.discrete_actions[e] as f32;
                    }
                }
                PolicyHead::Gaussian { dims } => {
                    let log_std = self.net.log_std(params);
                    let taken = &mut rollout.actions[row * dims..(row + k) * dims];
                    gaussian::sample(out, log_std, &mut self.rng, taken)?;
                    gaussian::log_prob(out, log_std, taken, &mut self.logp)?;
                    // The env gets the action clipped to its bounds (CleanRL's ClipAction); the
                    // rollout keeps the sample itself, whose log-prob PPO's ratio needs.
                    self.env_actions.resize(k * dims, 0.0);
                    if let Some((low, high)) = &self.bounds {
                        for (i, (&a, e)) in taken.iter().zip(self.env_actions.iter_mut()).enumerate() {
                            *e = a.clamp(low[i % dims], high[i % dims]);
                        }
                    }
                }
            }
            rollout.logprobs[row..row + k].copy_from_slice(&self.logp);
            match head {
                PolicyHead::Categorical { .. } => self.envs.step_discrete(&self.discrete_actions)?,
                PolicyHead::Gaussian { .. } => self.envs.step_continuous(&self.env_actions)?,
            }
            rollout.episodes.extend_from_slice(self.envs.finished_episodes());
            for e in 0..k {
                let (term, trunc) = (self.envs.terminated()[e], self.envs.truncated()[e]);
                self.rewards[e] = self.envs.rewards()[e] * self.opts.reward_scale;
                self.done[e] = term || trunc;
                rollout.terminated[row + e] = term;
                rollout.truncated[row + e] = trunc && !term;
                rollout.truncated_values[row + e] = 0.0;
            }
            if let Some(scaler) = &mut self.reward_scaler {
                scaler.scale(&mut self.rewards, &self.done);
            }
            rollout.rewards[row..row + k].copy_from_slice(&self.rewards);
            // Truncated episodes bootstrap from V(true final observation): evaluate them in one batch.
            self.final_rows.clear();
            self.final_obs.clear();
            for e in 0..k {
                if rollout.truncated[row + e]
                    && let Some(f) = self.envs.final_obs(e)
                {
                    self.final_rows.push(e);
                    self.final_obs.extend_from_slice(f);
                }
            }
            if !self.final_rows.is_empty() {
                if let Some(stats) = &self.obs_stats {
                    stats.normalize(&mut self.final_obs, 10.0);
                }
                let (_, fv) = self
                    .ws
                    .forward(&self.net, params, &self.final_obs, self.final_rows.len())?;
                for (j, &e) in self.final_rows.iter().enumerate() {
                    rollout.truncated_values[row + e] = fv[j];
                }
            }
            self.observe_current();
        }
        let (_, last) = self.ws.forward(&self.net, params, &self.obs, k)?;
        rollout.last_values.copy_from_slice(last);
        Ok(())
    }
}
