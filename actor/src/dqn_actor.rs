//! A DQN actor: epsilon-greedy on the Q-network, writing transitions straight into a batch in the
//! transitions layout (a shared-memory sample or an in-process
//! [`OwnedRollout`](hive_common::shm::OwnedRollout): the same [`RolloutWriter`] either way).

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hive_common::config::Config;
use hive_common::env::{Space, UnknownEnv, VecEnv, make};
use hive_common::nn::{Spec, Workspace, categorical};
use hive_common::shm::{DType, ObsFormat, RolloutLayout, RolloutWriter};

use crate::ActorError;
use crate::ppo_actor::activation;

/// The Q-network for a config (obs -> hidden... -> one value per action) and the number of actions.
/// Actor and learner build it from the same config.
pub fn network(cfg: &Config) -> Result<(Spec, usize), String> {
    let env = make(&cfg.run.env).map_err(|e| e.to_string())?;
    let Space::Discrete(n_actions) = env.action_space() else {
        return Err(format!(
            "DQN needs a Discrete action space; {} has {}",
            cfg.run.env,
            env.action_space()
        ));
    };
    let obs_dim = env.observation_space().flat_len();
    let spec = Spec::mlp(
        obs_dim,
        &cfg.dqn.hidden,
        n_actions,
        activation(&cfg.dqn.activation),
    )
    .map_err(|e| e.to_string())?;
    Ok((spec, n_actions))
}

/// K envs and the Q-network's spec.
pub struct DqnActor {
    pub envs: VecEnv,
    q: Spec,
    ws: Workspace,
    rng: ChaCha8Rng,
    actions: Vec<usize>,
    greedy: Vec<usize>,
    n_actions: usize,
}

impl DqnActor {
    pub fn new(
        env_id: &str,
        num_envs: usize,
        seed: u64,
        q: Spec,
        n_actions: usize,
    ) -> Result<DqnActor, UnknownEnv> {
        Ok(DqnActor {
            envs: VecEnv::new(env_id, num_envs, seed)?,
            ws: Workspace::new(&q),
            q,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xd9e_ac70),
            actions: vec![0; num_envs],
            greedy: vec![0; num_envs],
            n_actions,
        })
    }

    /// The layout of a batch of `n_steps` vector steps of this actor's envs.
    pub fn layout(&self, n_steps: usize) -> RolloutLayout {
        let obs = ObsFormat {
            len: self.q.input_size(),
            dtype: DType::F32,
        };
        RolloutLayout::transitions(n_steps, self.envs.num_envs(), obs, 1)
    }

    /// Take `steps` vector steps (`steps * K` transitions, at most the layout's room) and write them
    /// into `w`, a layout from [`Self::layout`]. `epsilon(i)` is the exploration rate for the i-th
    /// vector step of this call; 1.0 means uniformly random (SB3 does that before learning starts).
    pub fn collect(
        &mut self,
        params: &[f32],
        steps: usize,
        epsilon: impl Fn(usize) -> f64,
        w: &mut RolloutWriter<'_>,
    ) -> Result<(), ActorError> {
        let k = self.envs.num_envs();
        let d = self.q.input_size();
        w.set_steps(steps);
        let c = w.transitions_mut();
        for i in 0..steps {
            let eps = epsilon(i);
            // At eps = 1 (before learning starts) every action is random: skip the network.
            if eps < 1.0 {
                let q = self.ws.forward(&self.q, params, self.envs.obs(), k)?;
                categorical::argmax(q, self.n_actions, &mut self.greedy)?;
            }
            for e in 0..k {
                self.actions[e] = if self.rng.random::<f64>() < eps {
                    self.rng.random_range(0..self.n_actions)
                } else {
                    self.greedy[e]
                };
            }
            let rows = i * k..(i + 1) * k;
            c.obs[rows.start * d..rows.end * d].copy_from_slice(self.envs.obs());
            self.envs.step_discrete(&self.actions)?;
            for e in 0..k {
                let row = i * k + e;
                c.actions[row] = self.actions[e] as f32;
                c.rewards[row] = self.envs.rewards()[e];
                c.terminated[row] = u8::from(self.envs.terminated()[e]);
                c.truncated[row] = u8::from(self.envs.truncated()[e]);
                // The true final observation when the episode ended, not the reset one after it.
                let next = match self.envs.final_obs(e) {
                    Some(f) => f,
                    None => &self.envs.obs()[e * d..(e + 1) * d],
                };
                c.next_obs[row * d..(row + 1) * d].copy_from_slice(next);
            }
        }
        Ok(())
    }
}
