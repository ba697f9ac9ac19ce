//! A DQN actor: epsilon-greedy on the Q-network, recording transitions for the replay.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hive_common::env::{UnknownEnv, VecEnv};
use hive_common::nn::{Spec, Workspace, categorical};

use crate::ActorError;
use crate::rollout::Transitions;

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

    /// Take `steps` vector steps (`steps * K` transitions). `epsilon(i)` is the exploration rate for the
    /// i-th vector step of this call; 1.0 means uniformly random (SB3 does that before learning starts).
    pub fn collect(
        &mut self,
        params: &[f32],
        steps: usize,
        epsilon: impl Fn(usize) -> f64,
        out: &mut Transitions,
    ) -> Result<(), ActorError> {
        let k = self.envs.num_envs();
        let d = self.q.input_size();
        out.clear(d);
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
            out.obs.extend_from_slice(self.envs.obs());
            self.envs.step_discrete(&self.actions)?;
            for e in 0..k {
                out.actions.push(self.actions[e]);
                out.rewards.push(self.envs.rewards()[e]);
                out.terminated.push(self.envs.terminated()[e]);
                match self.envs.final_obs(e) {
                    Some(f) => out.next_obs.extend_from_slice(f),
                    None => out
                        .next_obs
                        .extend_from_slice(&self.envs.obs()[e * d..(e + 1) * d]),
                }
            }
            out.episodes.extend_from_slice(self.envs.finished_episodes());
        }
        Ok(())
    }
}
