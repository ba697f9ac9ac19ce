//! A DQN actor: epsilon-greedy on the Q-network, writing transitions straight into a batch in the
//! transitions layout (a shared-memory sample or an in-process
//! [`OwnedRollout`](hive_common::shm::OwnedRollout): the same [`RolloutWriter`] either way).
//!
//! It steps either K envs of the registry or, for a drone env (`Drone-v0`, `DroneCentralized-v0`), one
//! drone world built from the config's `[drone]` section, whose every acting drone is a row of the
//! batch (one shared network, every drone's transition into the learner's replay). A drone actor
//! also records each episode that ends in the batch's episodes column (team return, steps, whether
//! the success condition held at some step): the learner's success rate comes from those records.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hive_common::actor_state::{DqnState, DroneEpisode, drone_envs};
use hive_common::config::Config;
use hive_common::env::drone::{Row, Runner, View};
use hive_common::env::{UnknownEnv, VecEnv};
use hive_common::network::q_network;
use hive_common::nn::{Spec, Workspace, categorical};
use hive_common::seed::actor_seed;
use hive_common::shm::{DType, EpisodeRecord, ObsFormat, RolloutLayout, RolloutWriter};
use hive_common::state::{self, StateError};
use hive_common::transport::Beat;

use crate::{ActorError, Resume};

/// What an actor steps.
enum Envs {
    /// K envs of the registry.
    Registry(VecEnv),
    /// One drone world; its rows per step are the batch's "envs". The episode under way is counted
    /// here, as the world does not keep its return.
    Drone(Runner, DroneEpisode),
}

/// K envs (or one drone world) and the Q-network's spec.
pub struct DqnActor {
    envs: Envs,
    /// Rows of one vector step: K envs, or the drone world's acting drones.
    rows: usize,
    q: Spec,
    ws: Workspace,
    rng: ChaCha8Rng,
    actions: Vec<usize>,
    greedy: Vec<usize>,
    /// Q-values of the rows of the current vector step (`rows x n_actions`).
    q_now: Vec<f32>,
    n_actions: usize,
    /// The state sent with each batch, encoded into this buffer (reused).
    state: Vec<u8>,
    /// Ape-X: the discount of the |TD error| each transition carries as its initial priority (None: the
    /// batches have no priorities column).
    priority_gamma: Option<f32>,
    /// The episodes finished in the batch being written (reused).
    episodes: Vec<EpisodeRecord>,
}

impl DqnActor {
    pub fn new(
        env_id: &str,
        num_envs: usize,
        seed: u64,
        q: Spec,
        n_actions: usize,
    ) -> Result<DqnActor, UnknownEnv> {
        let envs = VecEnv::new(env_id, num_envs, seed)?;
        Ok(Self::over(Envs::Registry(envs), num_envs, seed, q, n_actions))
    }

    /// The actor a config runs, seeded `seed`: [`Self::new`] on `num_envs` envs of the registry, or for a
    /// drone env its world from `[drone]` with [`q_network`]'s CNN (`num_envs` does not apply: a batch
    /// has a row per acting drone). With prioritized replay and
    /// `replay.initial_priority = "actor"` it sends priorities ([`Self::with_priorities`]).
    pub fn for_config(cfg: &Config, seed: u64) -> Result<DqnActor, String> {
        let (q, n_actions) = q_network(cfg)?;
        let actor = match View::of_env(&cfg.run.env) {
            None => {
                let envs = VecEnv::with_params(&cfg.run.env, &cfg.env_params(), cfg.run.num_envs, seed)
                    .map_err(|e| e.to_string())?;
                Self::over(Envs::Registry(envs), cfg.run.num_envs, seed, q, n_actions)
            }
            Some(view) => {
                let mut runner = Runner::new(&cfg.drone_params(), view).map_err(|e| e.to_string())?;
                let rows = runner.rows_per_step();
                runner.reset(Some(seed));
                let envs = Envs::Drone(runner, DroneEpisode::default());
                Self::over(envs, rows, seed, q, n_actions)
            }
        };
        Ok(if cfg.replay.actor_priorities() {
            actor.with_priorities(cfg.dqn.gamma as f32)
        } else {
            actor
        })
    }

    fn over(envs: Envs, rows: usize, seed: u64, q: Spec, n_actions: usize) -> DqnActor {
        DqnActor {
            envs,
            rows,
            ws: Workspace::new(&q),
            q,
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0xd9e_ac70),
            actions: vec![0; rows],
            greedy: vec![0; rows],
            q_now: vec![0.0; rows * n_actions],
            n_actions,
            state: Vec::new(),
            priority_gamma: None,
            episodes: Vec::new(),
        }
    }

    /// Ape-X's initial priorities (Horgan et al. 2018): every transition also carries its absolute TD
    /// error `|r + gamma (1 - terminated) max_a' Q(s', a') - Q(s, a)|` in a
    /// [`ColumnKind::Priorities`](hive_common::shm::ColumnKind::Priorities) column. As in Ape-X, both
    /// terms come from the actor's local copy of the online weights (no target network, no double-DQN
    /// argmax): the learner's own priority updates use its TD loss, these only seed them.
    pub fn with_priorities(mut self, gamma: f32) -> DqnActor {
        self.priority_gamma = Some(gamma);
        self
    }

    /// Whether the batches carry priorities ([`Self::with_priorities`]).
    pub fn sends_priorities(&self) -> bool {
        self.priority_gamma.is_some()
    }

    /// Actor `id` (its `incarnation`) of a run, resumed from `resume` or not: [`Self::for_config`]
    /// seeded as a new actor would be, then, for the first incarnation of a resumed run's actor whose
    /// saved state fits (the same envs or drone world), exactly where it was. One rule for actor
    /// threads and processes; the second value says why a saved state was not used.
    pub fn for_run(
        cfg: &Config,
        id: u32,
        incarnation: u64,
        resume: Resume<'_>,
    ) -> Result<(DqnActor, Option<StateError>), String> {
        let seed = actor_seed(cfg.run.seed, id, incarnation, resume.updates);
        let mut actor = Self::for_config(cfg, seed)?;
        let saved = resume.state.filter(|_| incarnation == 0);
        let refused = saved.and_then(|s| actor.load_state(s).err());
        Ok((actor, refused))
    }

    /// Append this actor's whole state to `out`: its envs (or drone world) and its exploration
    /// generator. Every batch carries it, like a PPO actor's (see `PpoActor::save_state`).
    pub fn save_state(&self, out: &mut Vec<u8>) {
        state::append_bytes(
            |out| match &self.envs {
                Envs::Registry(v) => v.save_state(out),
                Envs::Drone(r, episode) => {
                    state::append_bytes(|out| r.save_state(out), out);
                    state::append(episode, out);
                }
            },
            out,
        );
        state::append(&state::chacha_bytes(&self.rng), out);
    }

    /// Continue from what [`Self::save_state`] wrote; refused, with nothing changed, for the state of
    /// other envs (the rule the learner checks with [`hive_common::actor_state::dqn_state_fits`]).
    pub fn load_state(&mut self, bytes: &[u8]) -> Result<(), StateError> {
        let saved = DqnState::decode(bytes)?;
        match &mut self.envs {
            Envs::Registry(v) => v.load_state(saved.envs)?,
            Envs::Drone(r, episode) => {
                let (world, running) = drone_envs(saved.envs)?;
                r.load_state(world)?;
                *episode = running;
            }
        }
        self.rng = state::chacha_from_bytes(&saved.rng);
        Ok(())
    }

    /// The layout of a batch of `n_steps` vector steps of this actor's envs.
    pub fn layout(&self, n_steps: usize) -> RolloutLayout {
        let obs = ObsFormat {
            len: self.q.input_size(),
            dtype: DType::F32,
        };
        let mut state = Vec::new();
        self.save_state(&mut state);
        let layout = RolloutLayout::transitions(n_steps, self.rows, obs, 1);
        let layout = if self.sends_priorities() {
            layout.with_priorities()
        } else {
            layout
        };
        layout.with_actor_state(state.len()).with_episodes()
    }

    /// Take `steps` vector steps (`steps * K` transitions, at most the layout's room) and write them
    /// into `w`, a layout from [`Self::layout`]. `epsilon(i)` is the exploration rate for the i-th
    /// vector step of this call; 1.0 means uniformly random (SB3 does that before learning starts).
    /// The episodes the envs (or the drone world) finished go into the batch's `Episodes` column.
    ///
    /// With priorities, Q(s') of a step's row is Q(s) of the next step's, which the action choice
    /// computes anyway: the only extra forward passes are one per batch (the last step's next
    /// observations) and one per truncated episode (its true final observation; a terminated one needs
    /// none). A drone world's next row is another drone's view in turn mode, so there every step's next
    /// observations get their own forward pass.
    pub fn collect(
        &mut self,
        params: &[f32],
        steps: usize,
        epsilon: impl Fn(usize) -> f64,
        w: &mut RolloutWriter<'_>,
    ) -> Result<(), ActorError> {
        self.collect_beating(params, steps, epsilon, w, &|| Ok(()))
    }

    /// [`Self::collect`], calling `beat` before every vector step (a long batch, e.g. of a drone
    /// world, must not outlast the supervisor's heartbeat deadline).
    pub fn collect_beating(
        &mut self,
        params: &[f32],
        steps: usize,
        epsilon: impl Fn(usize) -> f64,
        w: &mut RolloutWriter<'_>,
        beat: Beat<'_>,
    ) -> Result<(), ActorError> {
        let k = self.rows;
        let d = self.q.input_size();
        w.set_steps(steps);
        let c = w.transitions_mut();
        let Self {
            envs,
            q,
            ws,
            rng,
            actions,
            greedy,
            q_now,
            n_actions,
            priority_gamma,
            episodes,
            ..
        } = self;
        let na = *n_actions;
        let gamma = *priority_gamma;
        // A programming error, not input: the caller laid the batch out with another actor's layout.
        assert!(
            gamma.is_none() || c.priorities.len() >= steps * k,
            "collect: this actor sends priorities; lay its batches out with DqnActor::layout"
        );
        let mut net = Net { spec: q, params, ws };
        // Epsilon-greedy on a vector step's rows: the network only when some action may be greedy or
        // the priorities need Q(s, a); its Q-values stay in `q_out`.
        let mut choose = |net: &mut Net<'_>,
                          eps: f64,
                          rows: &[f32],
                          out: &mut [usize],
                          q_out: &mut [f32]|
         -> Result<(), ActorError> {
            let n = out.len();
            if eps < 1.0 || gamma.is_some() {
                net.q_values(rows, n, &mut q_out[..n * na])?;
                categorical::argmax(&q_out[..n * na], na, &mut greedy[..n])?;
            }
            for (a, g) in out.iter_mut().zip(greedy.iter()) {
                *a = if rng.random::<f64>() < eps {
                    rng.random_range(0..na)
                } else {
                    *g
                };
            }
            Ok(())
        };
        // |r + gamma max_a' Q(s', a') - Q(s, a)|, with Q(s, a) held in the priority slot until now.
        let td = |q_sa: f32, r: f32, bootstrap: f32| (r + bootstrap - q_sa).abs();
        for i in 0..steps {
            beat()?;
            let eps = epsilon(i);
            let rows = i * k..(i + 1) * k;
            match envs {
                Envs::Registry(envs) => {
                    choose(&mut net, eps, envs.obs(), actions, q_now)?;
                    if let Some(g) = gamma {
                        // Q(s) of this step is Q(s') of the previous step's rows that went on.
                        if i > 0 {
                            for e in 0..k {
                                let prev = rows.start - k + e;
                                if c.terminated[prev] == 0 && c.truncated[prev] == 0 {
                                    let next = g * max(&q_now[e * na..(e + 1) * na]);
                                    c.priorities[prev] = td(c.priorities[prev], c.rewards[prev], next);
                                }
                            }
                        }
                        for (e, &a) in actions.iter().enumerate() {
                            c.priorities[rows.start + e] = q_now[e * na + a];
                        }
                    }
                    c.obs[rows.start * d..rows.end * d].copy_from_slice(envs.obs());
                    envs.step_discrete(actions)?;
                    for (e, &a) in actions.iter().enumerate() {
                        let row = i * k + e;
                        c.actions[row] = a as f32;
                        c.rewards[row] = envs.rewards()[e];
                        c.terminated[row] = u8::from(envs.terminated()[e]);
                        c.truncated[row] = u8::from(envs.truncated()[e]);
                        // The true final observation when the episode ended, not the reset one after it.
                        let next = match envs.final_obs(e) {
                            Some(f) => f,
                            None => &envs.obs()[e * d..(e + 1) * d],
                        };
                        c.next_obs[row * d..(row + 1) * d].copy_from_slice(next);
                        if let Some(g) = gamma {
                            // An episode that ended cannot wait for the next step's Q(s).
                            if envs.terminated()[e] {
                                c.priorities[row] = td(c.priorities[row], c.rewards[row], 0.0);
                            } else if envs.truncated()[e] {
                                net.q_values(next, 1, &mut q_now[..na])?;
                                let next = g * max(&q_now[..na]);
                                c.priorities[row] = td(c.priorities[row], c.rewards[row], next);
                            }
                        }
                    }
                    crate::note_episodes(envs, rows.start, episodes);
                }
                Envs::Drone(runner, episode) => {
                    let mut failed = None;
                    let priorities = &mut *c.priorities;
                    let start = rows.start;
                    let mut pick = |_: &_, obs: &[f32], n: usize, out: &mut [usize]| {
                        if let Err(e) = choose(&mut net, eps, obs, &mut out[..n], q_now) {
                            failed.get_or_insert(e);
                        } else if gamma.is_some() {
                            // Q(s, a) of the acting rows, in the order the sink gets them.
                            for (j, &a) in out[..n.min(k)].iter().enumerate() {
                                priorities[start + j] = q_now[j * na + a];
                            }
                        }
                    };
                    let mut row = rows.start;
                    let mut sink = |r: Row<'_>| {
                        // The runner hands out exactly `k` rows per step (checked in `for_config`).
                        if row < rows.end {
                            c.obs[row * d..(row + 1) * d].copy_from_slice(r.obs);
                            c.next_obs[row * d..(row + 1) * d].copy_from_slice(r.next_obs);
                            c.actions[row] = r.action as f32;
                            c.rewards[row] = r.reward;
                            row += 1;
                        }
                    };
                    let (team, step) = runner
                        .step(&mut pick, &mut sink)
                        .map_err(|e| ActorError::Drone(e.to_string()))?;
                    if let Some(e) = failed {
                        return Err(e);
                    }
                    episode.ret += team;
                    episode.len += 1;
                    episode.success |= step.success;
                    // Drone episodes are truncated, never terminated; a new one starts at once.
                    c.terminated[rows.clone()].fill(0);
                    c.truncated[rows.clone()].fill(u8::from(step.truncated));
                    if let Some(g) = gamma {
                        // Never terminated: every row bootstraps from its next view.
                        net.q_values(&c.next_obs[rows.start * d..rows.end * d], k, q_now)?;
                        for (j, row) in rows.clone().enumerate() {
                            let next = g * max(&q_now[j * na..(j + 1) * na]);
                            c.priorities[row] = td(c.priorities[row], c.rewards[row], next);
                        }
                    }
                    if step.truncated {
                        episodes.push(EpisodeRecord {
                            row: rows.start as u32,
                            ret: episode.ret,
                            len: episode.len,
                            success: Some(episode.success),
                        });
                        *episode = DroneEpisode::default();
                        runner.reset(None);
                    }
                }
            }
        }
        // The last step's rows that went on bootstrap from the observations the next batch starts with.
        if let (Some(g), Envs::Registry(envs), true) = (gamma, &*envs, steps > 0) {
            net.q_values(envs.obs(), k, q_now)?;
            for e in 0..k {
                let row = (steps - 1) * k + e;
                if c.terminated[row] == 0 && c.truncated[row] == 0 {
                    let next = g * max(&q_now[e * na..(e + 1) * na]);
                    c.priorities[row] = td(c.priorities[row], c.rewards[row], next);
                }
            }
        }
        crate::write_episodes(&mut self.episodes, w)?;
        let mut state = std::mem::take(&mut self.state);
        let sent = crate::write_state(&mut state, |out| self.save_state(out), w);
        self.state = state;
        sent
    }
}

/// The network an actor acts with: spec, weights and buffers.
struct Net<'a> {
    spec: &'a Spec,
    params: &'a [f32],
    ws: &'a mut Workspace,
}

impl Net<'_> {
    /// Q-values of `n` rows into `out` (`n x actions`).
    fn q_values(&mut self, rows: &[f32], n: usize, out: &mut [f32]) -> Result<(), ActorError> {
        let q = self.ws.forward(self.spec, self.params, rows, n)?;
        out[..q.len()].copy_from_slice(q);
        Ok(())
    }
}

fn max(q: &[f32]) -> f32 {
    q.iter().copied().fold(f32::NEG_INFINITY, f32::max)
}
