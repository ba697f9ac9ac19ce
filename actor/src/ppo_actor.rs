//! A PPO actor: steps its K envs with the policy on a given weights slice and writes each step straight
//! into a rollout (a shared-memory sample or an in-process [`OwnedRollout`](hive_common::shm::OwnedRollout):
//! the same [`RolloutWriter`] either way).
//!
//! The actor writes what it saw and did: normalised observations (when the run normalises them), the
//! actions as sampled, their log-probabilities, V(s), raw rewards and the episode-end flags, the true
//! final observation of every truncated episode, the observation after the last step, and every
//! episode its envs finished (their own return and length). Reward processing, bootstrap values and
//! GAE are the learner's.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hive_common::actor_state::{PpoState, ppo_into};
use hive_common::config::Config;
use hive_common::env::{EnvError, Obs, ObsDtype, ObsElem, Space, UnknownEnv, VecEnv};
use hive_common::network::forward;
use hive_common::nn::{ActorCritic, ActorCriticWorkspace, PolicyHead, categorical, gaussian};
use hive_common::normalize::RunningMeanStd;
use hive_common::seed::actor_seed;
use hive_common::shm::{ColumnKind, EpisodeRecord, ObsFormat, RolloutLayout, RolloutWriter};
use hive_common::state::{self, StateError};
use hive_common::transport::Beat;

use crate::{ActorError, Resume};

/// K envs, a policy, and the running observation statistics of this actor.
pub struct PpoActor {
    pub envs: VecEnv,
    net: ActorCritic,
    ws: ActorCriticWorkspace,
    rng: ChaCha8Rng,
    /// Running mean/std of observations, when the run normalises them (clipped to +-10).
    pub obs_stats: Option<RunningMeanStd>,
    /// Action bounds the env's action is clipped to (Gaussian policies).
    bounds: Option<(Vec<f32>, Vec<f32>)>,
    /// Current `f32` observations, normalised as the policy sees them; empty for a pixel env, whose
    /// `u8` frames the policy reads from `envs` as they are.
    obs: Vec<f32>,
    env_actions: Vec<f32>,
    discrete_actions: Vec<usize>,
    logp: Vec<f32>,
    /// A variance network's log-stds of the current observations (PPO-CMA), per env (reused).
    log_std_rows: Vec<f32>,
    /// The state sent with each rollout, encoded into this buffer (reused: no allocation per rollout).
    state: Vec<u8>,
    /// The episodes finished in the rollout being written (reused).
    episodes: Vec<EpisodeRecord>,
    /// The curriculum stage its envs are built for (0 without a curriculum).
    stage: u32,
    /// Bytes its state may take in any stage of the run (its envs' state may grow with a stage's
    /// parameters, e.g. more enemies); 0: what it takes now.
    state_room: usize,
}

impl PpoActor {
    /// Env `i` is seeded with `seed + i`; the action sampler with `seed` as well (its own stream).
    /// `norm_obs` applies to `f32` observations only (the config refuses it for a pixel env).
    pub fn new(
        env_id: &str,
        num_envs: usize,
        seed: u64,
        net: ActorCritic,
        norm_obs: bool,
    ) -> Result<PpoActor, UnknownEnv> {
        Ok(Self::over(
            VecEnv::new(env_id, num_envs, seed)?,
            seed,
            net,
            norm_obs,
        ))
    }

    /// [`Self::new`] on envs built by the caller (with a config's parameters: [`Self::for_run`]).
    pub fn over(envs: VecEnv, seed: u64, net: ActorCritic, norm_obs: bool) -> PpoActor {
        let num_envs = envs.num_envs();
        let obs_dim = net.obs_size();
        let bounds = match envs.action_space() {
            Space::Box { low, high, .. } => Some((low.clone(), high.clone())),
            _ => None,
        };
        let vectors = envs.obs_dtype() == ObsDtype::F32;
        let mut actor = PpoActor {
            obs_stats: (norm_obs && vectors).then(|| RunningMeanStd::new(obs_dim)),
            envs,
            ws: ActorCriticWorkspace::new(&net),
            net,
            bounds,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x5eed_ac70),
            obs: if vectors {
                vec![0.0; num_envs * obs_dim]
            } else {
                Vec::new()
            },
            env_actions: Vec::new(),
            discrete_actions: vec![0; num_envs],
            logp: vec![0.0; num_envs],
            log_std_rows: Vec::new(),
            state: Vec::new(),
            episodes: Vec::new(),
            stage: 0,
            state_room: 0,
        };
        actor.observe_current();
        actor
    }

    /// Actor `id` (incarnation `incarnation`) of the run `cfg` configures. In a resumed run the first
    /// incarnation continues exactly from its saved state when the checkpoint has one that fits;
    /// otherwise (a restarted actor, an actor id the checkpoint did not have, another env count) its
    /// envs start new episodes from seeds of their own and it normalises from the checkpoint's
    /// statistics. The second value says why a saved state was not used.
    pub fn for_run(
        cfg: &Config,
        net: ActorCritic,
        id: u32,
        incarnation: u64,
        resume: Resume<'_>,
    ) -> Result<(PpoActor, Option<StateError>), EnvError> {
        let seed = actor_seed(cfg.run.seed, id, incarnation, resume.updates);
        let stage = resume.stage;
        let params = cfg.stage_env_params(stage as usize);
        let envs = VecEnv::with_params(&cfg.run.env, &params, cfg.run.num_envs, seed)?;
        let mut actor = PpoActor::over(envs, seed, net, cfg.ppo.norm_obs);
        actor.stage = stage;
        actor.state_room = actor.state_room_over_stages(cfg)?;
        let mut refused = None;
        if incarnation == 0
            && let Some(state) = resume.state
        {
            match actor.load_state(state) {
                Ok(()) => return Ok((actor, None)),
                Err(e) => refused = Some(e),
            }
        }
        if let Some(s) = resume.obs_norm {
            actor.resume_obs_stats(s);
        }
        Ok((actor, refused))
    }

    /// The curriculum stage its envs are built for.
    pub fn stage(&self) -> u32 {
        self.stage
    }

    /// Rebuild its envs for curriculum stage `stage` of the run `cfg` configures (the weights it
    /// acts with next were published for it): their episodes start anew, from a seed drawn from its
    /// own generator (which its saved state holds, so a resumed run rebuilds them alike). Everything
    /// else carries over: the action sampler, the observation statistics.
    pub fn enter_stage(&mut self, cfg: &Config, stage: u32) -> Result<(), EnvError> {
        let seed = self.rng.next_u64();
        let params = cfg.stage_env_params(stage as usize);
        self.envs = VecEnv::with_params(&cfg.run.env, &params, self.envs.num_envs(), seed)?;
        self.stage = stage;
        self.observe_current();
        Ok(())
    }

    /// The room its state needs in the largest stage of `cfg`'s curriculum (0 without one): its
    /// state now, with the envs' part as long as the longest stage's.
    fn state_room_over_stages(&self, cfg: &Config) -> Result<usize, EnvError> {
        let envs_len = |envs: &VecEnv| {
            let mut b = Vec::new();
            envs.save_state(&mut b);
            b.len()
        };
        let mut longest = 0;
        for s in 0..cfg.curriculum.len() {
            let params = cfg.stage_env_params(s);
            longest = longest.max(envs_len(&VecEnv::with_params(
                &cfg.run.env,
                &params,
                self.envs.num_envs(),
                0,
            )?));
        }
        if longest == 0 {
            return Ok(0);
        }
        let mut now = Vec::new();
        self.save_state(&mut now);
        Ok(now.len() + longest.saturating_sub(envs_len(&self.envs)))
    }

    /// Normalise from `stats` on (a resumed run's checkpoint) instead of fresh statistics, starting
    /// with the current observations; does nothing when the run does not normalise.
    pub fn resume_obs_stats(&mut self, stats: &RunningMeanStd) {
        if self.obs_stats.is_some() {
            self.obs_stats = Some(stats.clone());
            self.observe_current();
        }
    }

    /// Append this actor's whole state to `out`: its envs (physics, generators, running episodes),
    /// its action sampler, its observation statistics and current observations. Every rollout carries
    /// it, so the learner's checkpoint can continue this actor exactly (see [`Self::load_state`]). Its
    /// length is the same after every rollout.
    pub fn save_state(&self, out: &mut Vec<u8>) {
        state::append_bytes(|out| self.envs.save_state(out), out);
        let rng = state::chacha_bytes(&self.rng);
        state::append(&(rng, &self.obs_stats, &self.obs), out);
    }

    /// Continue from what [`Self::save_state`] wrote; refused, with nothing changed, for the state of
    /// an actor with other envs, another env count or another normalisation setting (the rule the
    /// learner checks with [`hive_common::actor_state::ppo_state_fits`]).
    pub fn load_state(&mut self, bytes: &[u8]) -> Result<(), StateError> {
        let into = ppo_into(&self.envs);
        let stats_dims = self.obs_stats.as_ref().map(|s| s.mean.len());
        let saved = PpoState::decode(&into, bytes, self.obs.len(), stats_dims)?;
        self.envs.load_state(saved.envs)?;
        (self.rng, self.obs_stats, self.obs) =
            (state::chacha_from_bytes(&saved.rng), saved.obs_stats, saved.obs);
        Ok(())
    }

    /// The rollout layout of `n_steps` steps of this actor's envs.
    pub fn layout(&self, n_steps: usize) -> RolloutLayout {
        let act_len = self.net.head().action_len();
        let obs = ObsFormat::of(&self.envs);
        let mut state = Vec::new();
        self.save_state(&mut state);
        let layout = RolloutLayout::ppo(n_steps, self.envs.num_envs(), obs, act_len);
        // With norm_obs the rollout carries the actor's statistics: the learner evaluates with them.
        let layout = match self.obs_stats {
            Some(_) => layout.with_obs_stats(self.net.obs_size()),
            None => layout,
        };
        layout
            .with_actor_state(state.len().max(self.state_room))
            .with_episodes()
    }

    /// Copy the envs' `f32` observations into `self.obs`, updating and applying normalisation (a pixel
    /// env's frames stay in `envs`).
    fn observe_current(&mut self) {
        if self.envs.obs_dtype() == ObsDtype::U8 {
            return;
        }
        self.obs.copy_from_slice(self.envs.obs());
        if let Some(stats) = &mut self.obs_stats {
            stats.update(&self.obs);
            stats.normalize(&mut self.obs, 10.0);
        }
    }

    /// The observations the policy sees now: `self.obs`, or a pixel env's frames.
    fn current<'a, O: ObsElem>(obs: &'a [f32], envs: &'a VecEnv) -> &'a [O] {
        let now = match envs.obs_dtype() {
            ObsDtype::F32 => Obs::F32(obs),
            ObsDtype::U8 => envs.observations(),
        };
        O::of(now).expect("collect_of is called with the envs' element type")
    }

    /// Step `n_steps` times with `params`, writing every step into `w` (a layout from [`Self::layout`]).
    pub fn collect(
        &mut self,
        params: &[f32],
        n_steps: usize,
        w: &mut RolloutWriter<'_>,
    ) -> Result<(), ActorError> {
        self.collect_beating(params, n_steps, w, &|| Ok(()))
    }

    /// [`Self::collect`], calling `beat` before every step: a pixel rollout can take longer than the
    /// supervisor's heartbeat deadline.
    pub fn collect_beating(
        &mut self,
        params: &[f32],
        n_steps: usize,
        w: &mut RolloutWriter<'_>,
        beat: Beat<'_>,
    ) -> Result<(), ActorError> {
        match self.envs.obs_dtype() {
            ObsDtype::F32 => self.collect_of::<f32>(params, n_steps, w, beat),
            ObsDtype::U8 => self.collect_of::<u8>(params, n_steps, w, beat),
        }
    }

    /// [`Self::collect_beating`] for envs whose observations are `O`.
    fn collect_of<O: ObsElem>(
        &mut self,
        params: &[f32],
        n_steps: usize,
        w: &mut RolloutWriter<'_>,
        beat: Beat<'_>,
    ) -> Result<(), ActorError> {
        let k = self.envs.num_envs();
        let d = self.net.obs_size();
        let head = self.net.head();
        let c = w.ppo_mut_of::<O>();
        let mut n_final = 0;
        for t in 0..n_steps {
            beat()?;
            let row = t * k;
            let obs = &mut c.obs[row * d..(row + k) * d];
            obs.copy_from_slice(Self::current(&self.obs, &self.envs));
            // A variance network (PPO-CMA) gives every observation its own std.
            if let (Some(_), Obs::F32(x)) = (self.net.variance(), O::obs(obs)) {
                self.log_std_rows.resize(k * head.action_len(), 0.0);
                self.ws
                    .log_std_rows(&self.net, params, x, k, &mut self.log_std_rows)?;
            }
            let (out, values) = forward(&mut self.ws, &self.net, params, O::obs(obs), k)?;
            c.values[row..row + k].copy_from_slice(values);
            // Sample actions and their log-probabilities.
            match head {
                PolicyHead::Categorical { actions: n } => {
                    categorical::sample(out, n, &mut self.rng, &mut self.discrete_actions)?;
                    categorical::log_prob(out, n, &self.discrete_actions, &mut self.logp)?;
                    for e in 0..k {
                        c.actions[row + e] = self.discrete_actions[e] as f32;
                    }
                }
                PolicyHead::Gaussian { dims } => {
                    let taken = &mut c.actions[row * dims..(row + k) * dims];
                    if self.net.variance().is_some() {
                        let log_std = &self.log_std_rows;
                        gaussian::sample_per_row(out, log_std, dims, &mut self.rng, taken)?;
                        gaussian::log_prob_per_row(out, log_std, dims, taken, &mut self.logp)?;
                    } else {
                        let log_std = self.net.log_std(params);
                        gaussian::sample(out, log_std, &mut self.rng, taken)?;
                        gaussian::log_prob(out, log_std, taken, &mut self.logp)?;
                    }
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
            c.log_probs[row..row + k].copy_from_slice(&self.logp);
            match head {
                PolicyHead::Categorical { .. } => self.envs.step_discrete(&self.discrete_actions)?,
                PolicyHead::Gaussian { .. } => self.envs.step_continuous(&self.env_actions)?,
            }
            for e in 0..k {
                let (term, trunc) = (self.envs.terminated()[e], self.envs.truncated()[e]);
                c.rewards[row + e] = self.envs.rewards()[e];
                c.terminated[row + e] = u8::from(term);
                c.truncated[row + e] = u8::from(trunc && !term);
                // A truncated episode bootstraps from V(true final observation): keep it.
                if trunc
                    && !term
                    && let Some(f) = self.envs.final_obs_of::<O>(e)
                {
                    let kept = &mut c.final_obs[n_final * d..(n_final + 1) * d];
                    kept.copy_from_slice(f);
                    if let Some(stats) = &self.obs_stats
                        && let Some(kept) = O::f32s_mut(kept)
                    {
                        stats.normalize(kept, 10.0);
                    }
                    c.final_obs_index[n_final] = (row + e) as u32;
                    n_final += 1;
                }
            }
            crate::note_episodes(&self.envs, row, &mut self.episodes);
            self.observe_current();
        }
        c.bootstrap_obs[..k * d].copy_from_slice(Self::current(&self.obs, &self.envs));
        w.set_rows(ColumnKind::FinalObs, n_final);
        w.set_rows(ColumnKind::FinalObsIndex, n_final);
        if let Some(stats) = &self.obs_stats {
            w.set_obs_stats(stats);
        }
        crate::write_episodes(&mut self.episodes, w)?;
        let mut state = std::mem::take(&mut self.state);
        let sent = crate::write_state(&mut state, |out| self.save_state(out), w);
        self.state = state;
        sent
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hive_common::config;
    use hive_common::env::ObsDtype;
    use hive_common::shm::{DType, OwnedRollout};

    /// A pixel env's rollout carries its frames as they are: u8 columns of one byte per pixel, which
    /// the actor's CNN read through the u8 input path.
    #[test]
    fn a_pixel_env_fills_u8_columns_of_one_byte_per_pixel() {
        let sets = ["ppo.network=\"nature_cnn\"".to_string(), "num_envs=3".to_string()];
        let cfg = config::from_str("env = \"DotCenter-v0\"", "test", &sets).unwrap();
        let net = hive_common::network::actor_critic(&cfg).unwrap();
        let frame = net.obs_size();
        assert_eq!(frame, 36 * 36);
        let (k, n_steps) = (cfg.run.num_envs, 50);
        let mut actor = PpoActor::new(&cfg.run.env, k, 1, net.clone(), false).unwrap();
        let layout = actor.layout(n_steps);
        let obs = layout
            .columns()
            .iter()
            .find(|c| c.kind == ColumnKind::Obs as u32)
            .unwrap();
        assert_eq!((obs.dtype, obs.row_len as usize), (DType::U8 as u32, frame));
        let mut r = OwnedRollout::new(&layout);
        let params = net.init(1);
        actor.collect(&params, n_steps, &mut r.writer(&layout)).unwrap();
        let view = r.view().unwrap();
        view.check_obs(ObsDtype::U8).unwrap();
        let frames = view.obs::<u8>(ColumnKind::Obs).unwrap();
        assert_eq!(frames.len(), n_steps * k * frame, "one byte per pixel");
        assert!(frames.contains(&255), "the dot is drawn");
        assert!(view.f32s(ColumnKind::Obs).is_err());
        // 50 steps of at most 40-step episodes: some were truncated, their final frames kept.
        assert!(!view.obs::<u8>(ColumnKind::FinalObs).unwrap().is_empty());
        assert_eq!(
            view.obs::<u8>(ColumnKind::BootstrapObs).unwrap(),
            actor.envs.obs_of::<u8>()
        );
        // The saved state continues the actor (a pixel actor keeps no f32 copy of its frames).
        let mut state = Vec::new();
        actor.save_state(&mut state);
        let mut again = PpoActor::new(&cfg.run.env, k, 7, net, false).unwrap();
        again.load_state(&state).unwrap();
        assert_eq!(again.envs.obs_of::<u8>(), actor.envs.obs_of::<u8>());
        assert!(hive_common::actor_state::ppo_state_fits(&cfg, 0, &state));
    }
}
