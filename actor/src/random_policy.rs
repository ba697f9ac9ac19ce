//! The bench's actor body: K envs stepped with a fixed random policy, written into PPO-layout rollouts.
//! The same code fills a shared-memory sample (`hive actor`) or an [`hive_common::shm::OwnedRollout`]
//! (the bench's in-process baseline), so the two measure the same work.

use hive_common::env::{Action, Env, ObsDtype, ObsElem, ObsVec, Space, UnknownEnv, make};
use hive_common::shm::{ObsFormat, RolloutLayout, RolloutWriter};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Steps (of all envs) between two calls of `fill_with`'s callback.
pub const BETWEEN_EVERY: usize = 256;

enum Policy {
    Discrete {
        n: usize,
        log_prob: f32,
    },
    Uniform {
        low: Vec<f32>,
        high: Vec<f32>,
        log_prob: f32,
    },
}

pub struct RandomPolicyActor {
    envs: Vec<Box<dyn Env>>,
    obs_len: usize,
    act_len: usize,
    policy: Policy,
    rng: ChaCha8Rng,
    /// Current observation of every env (row k), carried from one rollout to the next, of the envs'
    /// element type.
    cur_obs: ObsVec,
    act_buf: Vec<f32>,
    pub episodes: u64,
    pub steps: u64,
}

impl RandomPolicyActor {
    pub fn new(env_id: &str, n_envs: usize, seed: u64) -> Result<Self, UnknownEnv> {
        let mut envs = (0..n_envs).map(|_| make(env_id)).collect::<Result<Vec<_>, _>>()?;
        let obs_len = envs[0].observation_space().flat_len();
        let (policy, act_len) = match envs[0].action_space() {
            Space::Discrete(n) => (
                Policy::Discrete {
                    n,
                    log_prob: -(n as f32).ln(),
                },
                1,
            ),
            Space::Box { low, high, .. } => {
                let clamp = |v: f32, d: f32| if v.is_finite() { v } else { d };
                let low: Vec<f32> = low.iter().map(|&l| clamp(l, -1.0)).collect();
                let high: Vec<f32> = high.iter().map(|&h| clamp(h, 1.0)).collect();
                let log_prob = -low.iter().zip(&high).map(|(l, h)| (h - l).ln()).sum::<f32>();
                let n = low.len();
                (Policy::Uniform { low, high, log_prob }, n)
            }
            Space::MultiDiscrete(nv) => {
                let n = nv.len();
                let log_prob = -nv.iter().map(|&k| (k as f32).ln()).sum::<f32>();
                // sample each sub-action uniformly in [0, k) and floor it
                let low = vec![0.0; n];
                let high = nv.iter().map(|&k| k as f32).collect();
                (Policy::Uniform { low, high, log_prob }, n)
            }
        };
        let mut cur_obs = ObsVec::zeros(envs[0].obs_dtype(), n_envs * obs_len);
        match &mut cur_obs {
            ObsVec::F32(obs) => reset_all(&mut envs, seed, obs),
            ObsVec::U8(obs) => reset_all(&mut envs, seed, obs),
        }
        Ok(RandomPolicyActor {
            envs,
            obs_len,
            act_len,
            policy,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5eed),
            cur_obs,
            act_buf: vec![0.0; act_len],
            episodes: 0,
            steps: 0,
        })
    }

    /// The layout of this actor's rollouts of `n_steps` steps.
    pub fn layout(&self, n_steps: usize) -> RolloutLayout {
        RolloutLayout::ppo(
            n_steps,
            self.envs.len(),
            ObsFormat {
                len: self.obs_len,
                dtype: self.cur_obs.dtype().into(),
            },
            self.act_len,
        )
    }

    /// Step every env `n_steps` times, writing each step into the rollout in place.
    pub fn fill(&mut self, w: &mut RolloutWriter<'_>, n_steps: usize) {
        self.fill_with(w, n_steps, &mut || {});
    }

    /// [`Self::fill`], calling `between()` every [`BETWEEN_EVERY`] steps (the actor keeps its
    /// heartbeats going through a long rollout).
    pub fn fill_with(&mut self, w: &mut RolloutWriter<'_>, n_steps: usize, between: &mut dyn FnMut()) {
        match self.cur_obs.dtype() {
            ObsDtype::F32 => self.fill_of::<f32>(w, n_steps, between),
            ObsDtype::U8 => self.fill_of::<u8>(w, n_steps, between),
        }
    }

    /// [`Self::fill_with`] for envs whose observations are `O`.
    fn fill_of<O: ObsElem>(&mut self, w: &mut RolloutWriter<'_>, n_steps: usize, between: &mut dyn FnMut()) {
        let (k_envs, ol, al) = (self.envs.len(), self.obs_len, self.act_len);
        let c = w.ppo_mut_of::<O>();
        let cur_obs = self.cur_obs.of_mut::<O>();
        let mut n_final = 0;
        for t in 0..n_steps {
            if t % BETWEEN_EVERY == BETWEEN_EVERY - 1 {
                between();
            }
            for k in 0..k_envs {
                let row = t * k_envs + k;
                let obs_k = &mut cur_obs[k * ol..(k + 1) * ol];
                c.obs[row * ol..(row + 1) * ol].copy_from_slice(obs_k);
                let (action, log_prob) = match &self.policy {
                    Policy::Discrete { n, log_prob } => {
                        let a = self.rng.random_range(0..*n);
                        c.actions[row] = a as f32;
                        (Action::Discrete(a), *log_prob)
                    }
                    Policy::Uniform { low, high, log_prob } => {
                        for (j, a) in self.act_buf.iter_mut().enumerate() {
                            *a = self.rng.random_range(low[j]..high[j]);
                        }
                        c.actions[row * al..(row + 1) * al].copy_from_slice(&self.act_buf);
                        (Action::Continuous(&self.act_buf), *log_prob)
                    }
                };
                let step = O::step(self.envs[k].as_mut(), action, obs_k);
                c.rewards[row] = step.reward as f32;
                c.terminated[row] = step.terminated as u8;
                c.truncated[row] = step.truncated as u8;
                c.log_probs[row] = log_prob;
                c.values[row] = 0.0;
                if step.terminated || step.truncated {
                    if step.truncated {
                        c.final_obs[n_final * ol..(n_final + 1) * ol].copy_from_slice(obs_k);
                        c.final_obs_index[n_final] = row as u32;
                        n_final += 1;
                    }
                    O::reset(self.envs[k].as_mut(), None, obs_k);
                    self.episodes += 1;
                }
            }
        }
        c.bootstrap_obs[..k_envs * ol].copy_from_slice(cur_obs);
        self.steps += (n_steps * k_envs) as u64;
        w.set_rows(hive_common::shm::ColumnKind::FinalObs, n_final);
        w.set_rows(hive_common::shm::ColumnKind::FinalObsIndex, n_final);
    }
}

/// Resets env `k` with its seed of the actor's `seed`.
fn reset_all<O: ObsElem>(envs: &mut [Box<dyn Env>], seed: u64, obs: &mut [O]) {
    let obs_len = obs.len() / envs.len();
    for (k, (env, obs)) in envs.iter_mut().zip(obs.chunks_mut(obs_len)).enumerate() {
        O::reset(
            env.as_mut(),
            Some(seed.wrapping_mul(1_000_003).wrapping_add(k as u64)),
            obs,
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hive_common::shm::{ColumnKind, OwnedRollout};

    #[test]
    fn fills_a_consistent_rollout() {
        let mut a = RandomPolicyActor::new("CartPole-v1", 3, 1).unwrap();
        let l = a.layout(600);
        let mut r = OwnedRollout::new(&l);
        a.fill(&mut r.writer(&l), 600);
        let v = r.view().unwrap();
        assert_eq!(v.f32s(ColumnKind::Obs).unwrap().len(), 600 * 3 * 4);
        let acts = v.f32s(ColumnKind::Actions).unwrap();
        assert!(acts.iter().all(|&x| x == 0.0 || x == 1.0));
        assert!(acts.contains(&1.0) && acts.contains(&0.0));
        // random CartPole episodes end within ~20-30 steps: many terminations
        let term = v
            .u8s(ColumnKind::Terminated)
            .unwrap()
            .iter()
            .filter(|&&x| x == 1)
            .count();
        assert!(term > 30, "{term}");
        assert_eq!(a.steps, 1800);
        let idx = v.u32s(ColumnKind::FinalObsIndex).unwrap();
        let trunc = v.u8s(ColumnKind::Truncated).unwrap();
        assert!(idx.iter().all(|&i| trunc[i as usize] == 1));
        assert!(RandomPolicyActor::new("NoSuchEnv-v0", 1, 0).is_err());
    }
}
