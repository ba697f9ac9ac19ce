//! Deep Q-Networks (Mnih et al. 2015) with double-DQN targets (van Hasselt et al. 2016), read top to
//! bottom like CleanRL's `dqn.py`.
//!
//! Transitions arrive in batches from a [`TransitionFeed`] (actor threads stepping epsilon-greedily
//! with the newest weights in lockstep, or actor processes over shared memory); the learner pushes them into the
//! replay and, once `learning_starts` steps are in, takes `gradient_steps` minibatch steps on the TD
//! loss per `train_freq` env steps received, copying the online network into the target network every
//! `target_update_interval` env steps (Polyak with `tau`, a hard copy at tau = 1), and publishes the
//! new weights after each round. With prioritized replay the actors compute each transition's |TD
//! error| with their local weights and the learner inserts it at that priority (Ape-X;
//! `replay.initial_priority = "max"`: at the largest priority so far, Schaul et al.).

use crate::checkpoint::{ActorPart, Checkpoint, CheckpointError, NetworkId, Saver};
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use hive_common::config::{Config, DqnConfig};
use hive_common::env::{EpisodeStats, make};
use hive_common::exploration::{round_steps, schedule};
use hive_common::nn::{Adam, Gains, Spec, Workspace, categorical, clip_grad_norm, polyak};
use hive_common::shm::{ColumnKind, RolloutView};

use crate::LearnError;
use crate::algorithm::{Algorithm, Context, Learned, Update};
use crate::dqn_feed::TransitionFeed;
use crate::driver::{self, Transitions};
use crate::eval::EvalOptions;
use crate::memory::Memory;
use crate::replay::{Batch, Transition};
use crate::report::{EpisodeTracker, Outcome, UpdateReport, batch_episodes};

/// The Q-network for a config (see [`hive_common::network::q_network`]) and the number of actions.
pub fn network(cfg: &Config) -> Result<(Spec, usize), LearnError> {
    hive_common::network::q_network(cfg).map_err(LearnError::Unsupported)
}

/// The DQN loop over any transition feed (actor threads, composed by `hive_deploy::in_process`, or
/// actor processes).
/// With `resume`, the online and target weights, Adam, the sampling generator, the counters and (if
/// the checkpoint holds it) the replay continue from the checkpoint; a replay not saved with it
/// (`dqn.checkpoint_replay = false`) refills to `learning_starts` transitions before training goes on.
pub fn train_on(
    cfg: &Config,
    feed: &mut dyn TransitionFeed,
    resume: Option<&Checkpoint>,
    saver: &mut Saver,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<Outcome, LearnError> {
    let dqn = Dqn::new(cfg, feed.actors().max(1), resume)?;
    driver::run(cfg, dqn, &mut Transitions(feed), resume, saver, on_update)
}

/// DQN's learner: online and target networks, Adam, the replay, and the counters that pace rounds
/// of gradient steps, target updates, publishes and reports by the env steps received.
struct Dqn<'a> {
    /// What the checkpoints say the weights belong to, and what a resume checks them against.
    network: NetworkId,
    cfg: &'a Config,
    spec: Spec,
    n_actions: usize,
    /// Online and target networks are two flat vectors over one spec.
    params: Vec<f32>,
    target: Vec<f32>,
    adam: Adam,
    replay: Memory,
    /// The sampling generator.
    rng: ChaCha8Rng,
    step: TdStep,
    /// Each actor's exploration rate by env step, for the reports.
    explore: Vec<Box<dyn Fn(u64) -> f64>>,
    tracker: EpisodeTracker,
    /// The episodes the batches of the collection under way carried.
    finished: Vec<EpisodeStats>,
    intake: Intake,
    /// The state each actor sent with its newest batch, for the checkpoints (empty: none yet).
    actor_states: Vec<Vec<u8>>,
    lag: Lag,
    env_steps: u64,
    last_target_update: u64,
    /// Rounds of gradient steps done.
    updates: u64,
    /// A round of gradient steps per `train_every` env steps received; `since_train` of them so far.
    train_every: u64,
    since_train: u64,
    /// Weights version 1 at the start, one more per publish; a resumed run goes on from about where
    /// the checkpoint's rounds left it (actor processes place themselves on the epsilon schedule by it).
    version: u64,
    /// Steps of this run before training may (re)start: learning_starts, or a refill of the replay.
    refill_until: u64,
    /// Losses summed over the rounds since the last report, and when the next report is due.
    td_loss: f64,
    q_mean: f64,
    n_losses: u64,
    report_every: u64,
    next_report_at: u64,
    rollout_s: f64,
    learn_s: f64,
    /// Transitions and ingest seconds of the collection under way.
    rows: usize,
    ingest_s: f64,
}

impl<'a> Dqn<'a> {
    /// The learner for `actors` actors, fresh or continuing from `resume`.
    fn new(cfg: &'a Config, actors: usize, resume: Option<&Checkpoint>) -> Result<Dqn<'a>, LearnError> {
        let q = &cfg.dqn;
        let (spec, n_actions) = network(cfg)?;
        let threshold = make(&cfg.run.env)?.reward_threshold();
        let k = cfg.run.num_envs;
        let obs_dim = spec.input_size();

        let mut params = match q.init.as_str() {
            "orthogonal" => spec.init(cfg.run.seed, Gains::VALUE),
            _ => spec.init_torch_default(cfg.run.seed),
        };
        let mut target = params.clone();
        let mut adam = Adam::new(params.len(), q.adam_eps as f32);
        // `[replay]` picks the variant; uniform draws exactly as `Replay` does (same rng calls, same rows).
        if cfg.replay.priority == "maxq" && cfg.replay.kind.starts_with("prioritized") {
            return Err(LearnError::Unsupported(
                "replay.priority = \"maxq\" sweeps priorities every N episodes: only the drone trainer does that; use \"td\"".into(),
            ));
        }
        let mut replay = Memory::new(&cfg.replay, q.buffer_size, obs_dim);
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.run.seed.wrapping_add(0x9e37_79b9));
        let step = TdStep::new(&spec, q, q.gamma as f32);
        let explore = (0..actors)
            .map(|a| Box::new(schedule(cfg, a, actors)) as Box<dyn Fn(u64) -> f64>)
            .collect();

        let tracker = match resume {
            Some(c) => EpisodeTracker::resumed(c, threshold)?,
            None => EpisodeTracker::new(threshold),
        };
        let intake = Intake::new(actors, k, cfg.replay.actor_priorities());
        let mut actor_states: Vec<Vec<u8>> = vec![Vec::new(); actors];
        let (mut env_steps, mut updates, mut version) = (0u64, 0u64, 1u64);
        let mut last_target_update = 0u64;
        // What the checkpoints say the weights belong to, and what a resume checks them against.
        let network = NetworkId::q_network(&spec);
        if let Some(c) = resume {
            restore(
                c,
                cfg,
                &network,
                &mut params,
                &mut target,
                &mut adam,
                &mut rng,
                &mut replay,
            )?;
            for (a, state) in actor_states.iter_mut().enumerate() {
                // Until its first batch arrives, an actor's state is the one it continues from (its
                // running episodes included: a checkpoint's `actor.<i>.stream` from before the batches
                // carried their episodes held the same ones, and is not needed).
                if let Some(part) = c.actor(a as u32)
                    && actor_state_fits(cfg, &part.state)
                {
                    *state = part.state.clone();
                }
            }
            (env_steps, updates, version) = (c.env_steps, c.updates, c.updates + 1);
            last_target_update = env_steps - env_steps % q.target_update_interval.max(1);
        }
        let refill_until = match resume {
            Some(_) if replay.is_empty() => env_steps + q.learning_starts,
            _ => q.learning_starts,
        };
        Ok(Dqn {
            network,
            cfg,
            spec,
            n_actions,
            params,
            target,
            adam,
            replay,
            rng,
            step,
            explore,
            tracker,
            finished: Vec::new(),
            intake,
            actor_states,
            lag: Lag::default(),
            env_steps,
            last_target_update,
            updates,
            train_every: (round_steps(cfg) * k) as u64,
            since_train: 0,
            version,
            refill_until,
            td_loss: 0.0,
            q_mean: 0.0,
            n_losses: 0,
            report_every: (cfg.run.total_steps / 1000).max(1),
            next_report_at: env_steps,
            rollout_s: 0.0,
            learn_s: 0.0,
            rows: 0,
            ingest_s: 0.0,
        })
    }

    /// 3. Report: losses, exploration, policy lag and losses on the way, speed. At most about 1000
    ///    reports a run: with a small train_freq (the drone swarm's 2) one per round made 125k rows;
    ///    the rounds in between are averaged into the next report.
    fn report(&mut self, ctx: &Context<'_>) -> Vec<(&'static str, f64)> {
        let env_steps = self.env_steps;
        self.next_report_at = env_steps + self.report_every;
        let n = self.n_losses.max(1) as f64;
        let eps_now = self.explore.iter().map(|e| e(env_steps)).sum::<f64>() / self.explore.len() as f64;
        let (lost, stale) = ctx.feed.lost_and_stale();
        let (lag_min, lag_mean, lag_max) = self.lag.report();
        let mut scalars = vec![
            ("losses/td_loss", self.td_loss / n),
            ("losses/q_values", self.q_mean / n),
            ("charts/epsilon", eps_now),
            ("charts/learning_rate", self.cfg.dqn.learning_rate),
            ("charts/policy_lag", lag_mean),
            ("charts/policy_lag_min", lag_min),
            ("charts/policy_lag_max", lag_max),
            ("charts/lost_batches", lost as f64),
            ("charts/stale_batches", stale as f64),
            ("charts/rejected_batches", ctx.feed.rejected() as f64),
            ("charts/actors_alive", ctx.feed.actors_alive() as f64),
            ("charts/SPS", ctx.clock.steps_per_s(env_steps, ctx.clock.wall_s())),
            ("time/rollout_s", self.rollout_s),
            ("time/learn_s", self.learn_s),
        ];
        if self.replay.is_prioritized() {
            scalars.push(("replay/max_priority", self.replay.max_priority()));
        }
        if self.intake.actor_priorities {
            // NaN (an empty cell) for a round whose transitions an earlier round reported
            let p = self.intake.take_initial_priority().unwrap_or(f64::NAN);
            scalars.push(("replay/initial_priority", p));
        }
        (self.rollout_s, self.learn_s) = (0.0, 0.0);
        (self.td_loss, self.q_mean, self.n_losses) = (0.0, 0.0, 0);
        scalars
    }
}

impl Algorithm for Dqn<'_> {
    /// The env steps up to the next round of gradient steps (or the budget's end).
    fn next_collection(&mut self) -> Option<u64> {
        let total = self.cfg.run.total_steps;
        if self.env_steps >= total {
            return None;
        }
        self.finished.clear();
        (self.rows, self.ingest_s) = (0, 0.0);
        Some((self.train_every - self.since_train).min(total - self.env_steps))
    }

    /// 1. A batch of transitions into the replay, with its policy lag and finished episodes.
    fn ingest(&mut self, _slot: usize, view: &RolloutView<'_>) -> Result<(), LearnError> {
        let t = Instant::now();
        self.lag
            .add(self.version.saturating_sub(view.header().policy_version));
        // its episodes first: a batch with a bad record puts nothing into the replay
        batch_episodes(view, &mut self.finished)?;
        self.rows += self
            .intake
            .ingest(view, &mut self.replay, self.n_actions, self.spec.input_size())?;
        let a = view.header().actor_id as usize; // checked by the ingest
        if let Some(state) = view
            .actor_state()
            .map_err(|e| LearnError::Rollout(a, e.to_string()))?
        {
            self.actor_states[a].clear();
            self.actor_states[a].extend_from_slice(state);
        }
        self.ingest_s += t.elapsed().as_secs_f64();
        Ok(())
    }

    fn update(&mut self, ctx: &Context<'_>) -> Result<Update, LearnError> {
        let cfg = self.cfg;
        let (q, total) = (&cfg.dqn, cfg.run.total_steps);
        self.rollout_s += ctx.collect_s - self.ingest_s;
        let t_learn = Instant::now();
        self.env_steps += self.rows as u64;
        self.since_train += self.rows as u64;
        let env_steps = self.env_steps;
        self.tracker.record(&self.finished, env_steps);
        self.last_target_update = update_target(
            q,
            &mut self.target,
            &self.params,
            self.last_target_update,
            env_steps,
        )?;
        // Rounds due: one per `train_every` steps received, and one for the last, shorter stretch.
        let mut rounds = self.since_train / self.train_every;
        self.since_train %= self.train_every;
        if env_steps >= total && self.since_train > 0 {
            (rounds, self.since_train) = (rounds + 1, 0);
        }
        self.learn_s += self.ingest_s + t_learn.elapsed().as_secs_f64();
        if env_steps < self.refill_until {
            // rounds before learning starts are skipped, not made up later (SB3)
            return Ok(Update {
                trained: false,
                report: None,
            });
        }

        // 2. Gradient steps on the TD loss.
        let mut report = None;
        for round in 0..rounds {
            let t_learn = Instant::now();
            for _ in 0..q.gradient_steps {
                let beta = cfg.replay.beta0 + (1.0 - cfg.replay.beta0) * (env_steps as f64 / total as f64);
                let (loss, q_sa) = self
                    .step
                    .run(
                        q,
                        &self.spec,
                        (&mut self.params, &self.target),
                        &mut self.adam,
                        &mut self.replay,
                        &mut self.rng,
                        beta,
                    )
                    .map_err(|e| e.at_update(self.updates + 1))?;
                (self.td_loss, self.q_mean, self.n_losses) =
                    (self.td_loss + loss, self.q_mean + q_sa, self.n_losses + 1);
            }
            self.updates += 1;
            self.learn_s += t_learn.elapsed().as_secs_f64();
            let last_round_of_batch = round + 1 == rounds;
            if last_round_of_batch && (env_steps >= self.next_report_at || env_steps >= total) {
                report = Some(self.report(ctx));
            }
        }
        if rounds > 0 && env_steps < total {
            self.version += 1; // the driver publishes it
        }
        Ok(Update {
            trained: rounds > 0,
            report,
        })
    }

    fn weights(&self) -> (&[f32], u64) {
        (&self.params, self.version)
    }

    fn env_steps(&self) -> u64 {
        self.env_steps
    }

    fn updates(&self) -> u64 {
        self.updates
    }

    fn tracker(&self) -> &EpisodeTracker {
        &self.tracker
    }

    fn checkpoint(&self) -> Result<Checkpoint, CheckpointError> {
        let run = (self.actor_states.as_slice(), &self.tracker);
        checkpoint(
            self.cfg,
            &self.network,
            &self.params,
            &self.target,
            &self.adam,
            &self.rng,
            &self.replay,
            run,
            self.env_steps,
            self.updates,
        )
    }

    fn finish(self) -> Result<Learned, LearnError> {
        let cfg = self.cfg;
        let eval = evaluate_dqn(cfg, &self.spec, &self.params, cfg.run.eval_episodes)?;
        let replay_bytes = cfg.dqn.checkpoint_replay.then(|| self.replay.to_bytes());
        Ok(Learned {
            eval_returns: eval.returns,
            eval_lengths: eval.lengths,
            params: self.params,
            obs_stats: None,
            adam: Some(self.adam),
            target_params: Some(self.target),
            rng: Some(self.rng),
            replay: replay_bytes.transpose().map_err(LearnError::Checkpoint)?,
            actors: actor_parts(&self.actor_states),
            lr: None,
        })
    }
}

/// The learner's state after `updates` rounds, as a checkpoint: online and target weights, Adam, the
/// sampling generator, the replay when `dqn.checkpoint_replay` says so, and of the run so far every
/// actor's state and the episode tracker.
#[allow(clippy::too_many_arguments)]
fn checkpoint(
    cfg: &Config,
    network: &NetworkId,
    params: &[f32],
    target: &[f32],
    adam: &Adam,
    rng: &ChaCha8Rng,
    replay: &Memory,
    (actor_states, tracker): (&[Vec<u8>], &EpisodeTracker),
    env_steps: u64,
    updates: u64,
) -> Result<Checkpoint, CheckpointError> {
    let mut c = learner_checkpoint(
        cfg, network, params, target, adam, rng, replay, env_steps, updates,
    )?;
    c.actors = actor_parts(actor_states);
    c.tracker = Some(tracker.to_bytes());
    Ok(c)
}

/// What every DQN learner (this one and the drone's, `crate::drone`) checkpoints: [`Checkpoint::of_learner`],
/// the target network and, with `dqn.checkpoint_replay`, the replay. [`restore`] puts it back.
#[allow(clippy::too_many_arguments)]
pub(crate) fn learner_checkpoint(
    cfg: &Config,
    network: &NetworkId,
    params: &[f32],
    target: &[f32],
    adam: &Adam,
    rng: &ChaCha8Rng,
    replay: &Memory,
    env_steps: u64,
    updates: u64,
) -> Result<Checkpoint, CheckpointError> {
    let mut c = Checkpoint::of_learner(cfg, network, params, adam, rng, env_steps, updates);
    c.target = Some(target.to_vec());
    if cfg.dqn.checkpoint_replay {
        c.replay = Some(replay.to_bytes().map_err(|reason| CheckpointError::Malformed {
            path: Default::default(),
            reason,
        })?);
    }
    Ok(c)
}

/// Put a checkpoint's learner state back (see [`learner_checkpoint`]); its replay if it holds one.
/// Refused unless its weights belong to `network`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn restore(
    c: &Checkpoint,
    cfg: &Config,
    network: &NetworkId,
    params: &mut [f32],
    target: &mut [f32],
    adam: &mut Adam,
    rng: &mut ChaCha8Rng,
    replay: &mut Memory,
) -> Result<(), LearnError> {
    let bad = |what: String| LearnError::Checkpoint(format!("cannot resume from it: {what}"));
    c.restore_learner("dqn", network, params, adam, rng)
        .map_err(bad)?;
    let t = c
        .target
        .as_ref()
        .ok_or_else(|| bad("it has no target network".into()))?;
    if t.len() != target.len() {
        return Err(bad(format!(
            "its target network has {} weights, expected {}",
            t.len(),
            target.len()
        )));
    }
    target.copy_from_slice(t);
    if let Some(bytes) = &c.replay {
        let fresh = Memory::new(&cfg.replay, cfg.dqn.buffer_size, replay.obs_dim());
        *replay = Memory::from_bytes(bytes, &fresh).map_err(bad)?;
    }
    Ok(())
}

/// Policy lag (learner version minus the batch's version) of the batches ingested before a round.
/// When one ingest brings enough steps for several rounds, they all report its batches.
#[derive(Debug, Default)]
pub(crate) struct Lag {
    min: u64,
    max: u64,
    sum: u64,
    n: u64,
    /// The window was reported: the next batch starts a new one.
    reported: bool,
}

impl Lag {
    pub(crate) fn add(&mut self, lag: u64) {
        if self.reported || self.n == 0 {
            *self = Lag {
                min: lag,
                max: lag,
                ..Lag::default()
            };
        }
        (self.min, self.max) = (self.min.min(lag), self.max.max(lag));
        (self.sum, self.n) = (self.sum + lag, self.n + 1);
    }

    /// (min, mean, max) of the window; NaN before the first batch.
    pub(crate) fn report(&mut self) -> (f64, f64, f64) {
        self.reported = true;
        if self.n == 0 {
            return (f64::NAN, f64::NAN, f64::NAN);
        }
        let mean = self.sum as f64 / self.n as f64;
        (self.min as f64, mean, self.max as f64)
    }
}

/// What the learner keeps to take in batches: the run's shape and, with actor priorities, their
/// bookkeeping for the reports. (The episodes come in the batches: [`batch_episodes`].)
struct Intake {
    actors: usize,
    num_envs: usize,
    /// Batches carry each transition's |TD error| from its actor (Ape-X initial priorities).
    actor_priorities: bool,
    /// Sum and count of the initial priorities given since the last [`Self::take_initial_priority`].
    priority_sum: f64,
    priority_n: u64,
}

/// The target updates due from env step `last` to `env_steps` (one per `target_update_interval`), as
/// one; returns the env step they are made up to. The online net does not change while a batch is
/// collected, so the n target updates SB3 makes in it are one update now: a hard copy (tau = 1) once,
/// Polyak's n steps towards the same weights as one of 1 - (1 - tau)^n.
pub(crate) fn update_target(
    q: &DqnConfig,
    target: &mut [f32],
    params: &[f32],
    last: u64,
    env_steps: u64,
) -> Result<u64, LearnError> {
    let interval = q.target_update_interval.max(1);
    let updates_due = env_steps / interval - last / interval;
    if updates_due == 0 {
        return Ok(last);
    }
    polyak(target, params, combined_tau(q.tau, updates_due) as f32)?;
    Ok(env_steps - env_steps % interval)
}

/// The one Polyak step that equals `n` steps of `tau` towards the same (unchanging) online weights.
fn combined_tau(tau: f64, n: u64) -> f64 {
    1.0 - (1.0 - tau).powi(n.min(i32::MAX as u64) as i32)
}

/// Whether an actor of this run would continue from `state` (the rule the actor loads by).
fn actor_state_fits(cfg: &Config, state: &[u8]) -> bool {
    !state.is_empty() && hive_common::actor_state::dqn_state_fits(cfg, state)
}

/// Every actor's checkpoint part: the state it sent with its newest batch (its envs' running episodes
/// included, so the learner keeps no stream of its own).
fn actor_parts(states: &[Vec<u8>]) -> Vec<ActorPart> {
    (0..states.len())
        .map(|a| ActorPart {
            id: a as u32,
            state: states[a].clone(),
            stream: Vec::new(),
        })
        .collect()
}

impl Intake {
    fn new(actors: usize, num_envs: usize, actor_priorities: bool) -> Intake {
        Intake {
            actors,
            num_envs,
            actor_priorities,
            priority_sum: 0.0,
            priority_n: 0,
        }
    }

    /// The mean initial priority `(|δ| + ε)^α` of the transitions ingested since the last call, if any
    /// came with actor priorities.
    fn take_initial_priority(&mut self) -> Option<f64> {
        let n = std::mem::take(&mut self.priority_n);
        let sum = std::mem::take(&mut self.priority_sum);
        (n > 0).then(|| sum / n as f64)
    }

    /// Check a batch against the run (another process wrote it) and push its transitions into the
    /// replay in row order; returns the number of transitions.
    fn ingest(
        &mut self,
        view: &RolloutView<'_>,
        replay: &mut Memory,
        n_actions: usize,
        d: usize,
    ) -> Result<usize, LearnError> {
        let h = view.header();
        let a = h.actor_id as usize;
        let bad = |m: String| LearnError::Rollout(a, m);
        let col = |e: hive_common::shm::LayoutError| bad(e.to_string());
        if a >= self.actors {
            return Err(bad(format!("actor id {a}, expected 0..{}", self.actors)));
        }
        let k = self.num_envs;
        let (steps, n_envs) = (h.n_steps as usize, h.n_envs as usize);
        let n = steps * n_envs;
        let obs = view.f32s(ColumnKind::Obs).map_err(col)?;
        let next_obs = view.f32s(ColumnKind::NextObs).map_err(col)?;
        let actions = view.f32s(ColumnKind::Actions).map_err(col)?;
        let rewards = view.f32s(ColumnKind::Rewards).map_err(col)?;
        let terminated = view.u8s(ColumnKind::Terminated).map_err(col)?;
        let truncated = view.u8s(ColumnKind::Truncated).map_err(col)?;
        let priorities = if self.actor_priorities {
            let p = view.f32s(ColumnKind::Priorities).map_err(|e| {
                bad(format!(
                    "{e}: replay.initial_priority = \"actor\" expects each transition's |TD error| from its actor"
                ))
            })?;
            if p.len() != n {
                return Err(bad(format!(
                    "{} priorities for {n} transitions, expected one each",
                    p.len()
                )));
            }
            if let Some(x) = p.iter().find(|x| !(x.is_finite() && **x >= 0.0)) {
                return Err(bad(format!(
                    "priority {x}, expected a finite |TD error| >= 0 (did the actor's Q-values diverge?)"
                )));
            }
            Some(p)
        } else {
            None
        };
        if n_envs != k
            || obs.len() != n * d
            || next_obs.len() != n * d
            || [actions.len(), rewards.len(), terminated.len(), truncated.len()] != [n; 4]
        {
            return Err(bad(format!(
                "a batch of {steps} steps x {n_envs} envs with {} obs, {} next obs, {} actions, {} rewards \
                 does not fit this run ({k} envs, {d} values per observation, one action per step)",
                obs.len(),
                next_obs.len(),
                actions.len(),
                rewards.len()
            )));
        }
        if let Some(x) = actions
            .iter()
            .find(|&&x| !(x >= 0.0 && x < n_actions as f32 && x.fract() == 0.0))
        {
            return Err(bad(format!("action {x}, expected an integer in 0..{n_actions}")));
        }
        for i in 0..n {
            let t = Transition {
                obs: &obs[i * d..(i + 1) * d],
                action: actions[i] as usize,
                reward: rewards[i],
                next_obs: &next_obs[i * d..(i + 1) * d],
                terminated: terminated[i] != 0,
            };
            match priorities {
                Some(p) => {
                    replay.push_with_td(t, p[i]);
                    self.priority_sum += replay.td_priority(p[i]);
                }
                None => replay.push(t),
            }
            self.priority_n += u64::from(priorities.is_some());
        }
        Ok(n)
    }
}

/// Greedy evaluation of a Q-network, seeded `seed + 100_000`.
pub fn evaluate_dqn(
    cfg: &Config,
    spec: &Spec,
    params: &[f32],
    episodes: usize,
) -> Result<hive_common::eval::EvalResult, LearnError> {
    let opts = EvalOptions {
        episodes,
        ..EvalOptions::final_eval(cfg)
    };
    crate::eval::evaluate_dqn_with(cfg, spec, params, &opts, &mut |_| {})
}

/// One gradient step of DQN on a minibatch of the replay, with the buffers it reuses: what every DQN
/// learner (this loop and the drone's, `crate::drone`) trains with.
pub(crate) struct TdStep {
    td: TdLoss,
    /// One sampled minibatch and its importance weights (prioritized replay).
    minibatch: Batch,
    weights: Vec<f32>,
    grads: Vec<f32>,
}

impl TdStep {
    /// The step for `spec` under `q`, bootstrapping with `discount` (γ, or γ^n for n-step returns).
    pub(crate) fn new(spec: &Spec, q: &DqnConfig, discount: f32) -> TdStep {
        TdStep {
            td: TdLoss::new(spec, q.batch_size, discount, q.double, q.loss == "huber"),
            minibatch: Batch::default(),
            weights: Vec::new(),
            grads: vec![0.0; spec.num_params()],
        }
    }

    /// Sample `batch_size` transitions (prioritized replay: importance-weighted at `beta`, capped at
    /// 1), give the replay their TD errors, and take one clipped Adam step of the online network
    /// (`nets`: online, target) on their loss. Returns the loss and the mean Q(s, a).
    #[allow(clippy::too_many_arguments)]
    pub(crate) fn run(
        &mut self,
        q: &DqnConfig,
        spec: &Spec,
        (params, target): (&mut [f32], &[f32]),
        adam: &mut Adam,
        replay: &mut Memory,
        rng: &mut ChaCha8Rng,
        beta: f64,
    ) -> Result<(f64, f64), LearnError> {
        let (batch, weights) = (&mut self.minibatch, &mut self.weights);
        replay.sample(q.batch_size, beta.min(1.0), rng, batch, weights);
        self.grads.fill(0.0);
        let w: &[f32] = if replay.is_prioritized() { weights } else { &[] };
        let (loss, q_sa) = self
            .td
            .weighted_loss_and_grad(spec, params, target, batch, w, &mut self.grads)?;
        // A NaN loss reaches neither the replay's priorities nor Adam; the caller names the update.
        let diverged = |what| LearnError::NonFinite { update: 0, what };
        if !loss.is_finite() {
            return Err(diverged("TD loss"));
        }
        replay.update_td(&batch.indices, self.td.td_errors());
        if !clip_grad_norm(&mut self.grads, q.max_grad_norm as f32).is_finite() {
            return Err(diverged("gradient"));
        }
        adam.step(params, &self.grads, q.learning_rate as f32)?;
        if !hive_common::nn::all_finite(params) {
            return Err(diverged("parameters"));
        }
        Ok((loss, q_sa))
    }
}

/// The TD loss of DQN and its gradient, with the buffers it reuses.
///
/// y = r + gamma (1 - terminated) Q_target(s', a*), with a* = argmax_a Q_online(s', a) (double DQN)
/// or argmax_a Q_target(s', a); loss = mean(huber(Q(s, a) - y)) (SB3) or mean((Q(s, a) - y)^2) (CleanRL).
pub struct TdLoss {
    gamma: f32,
    double: bool,
    huber: bool,
    /// Three workspaces, so the three forward outputs can be read side by side without copies.
    online: Workspace,
    next: Workspace,
    target: Workspace,
    a_star: Vec<usize>,
    d_q: Vec<f32>,
    td: Vec<f32>,
}

impl TdLoss {
    pub fn new(spec: &Spec, batch: usize, gamma: f32, double: bool, huber: bool) -> TdLoss {
        TdLoss {
            gamma,
            double,
            huber,
            online: Workspace::new(spec),
            next: Workspace::new(spec),
            target: Workspace::new(spec),
            a_star: vec![0; batch],
            d_q: vec![0.0; batch * spec.output_size()],
            td: vec![0.0; batch],
        }
    }

    /// Mean loss and mean Q(s, a) over the batch; the gradient is added into `grads`.
    pub fn loss_and_grad(
        &mut self,
        spec: &Spec,
        params: &[f32],
        target: &[f32],
        batch: &Batch,
        grads: &mut [f32],
    ) -> Result<(f64, f64), LearnError> {
        self.weighted_loss_and_grad(spec, params, target, batch, &[], grads)
    }

    /// The TD errors `Q(s, a) - y` of the last call's rows (for prioritized replay).
    pub fn td_errors(&self) -> &[f32] {
        &self.td
    }

    /// [`TdLoss::loss_and_grad`] with a weight per row (prioritized replay's importance weights):
    /// loss = mean(w_j · loss_j). Empty `weights` means every weight is 1.
    pub fn weighted_loss_and_grad(
        &mut self,
        spec: &Spec,
        params: &[f32],
        target: &[f32],
        batch: &Batch,
        weights: &[f32],
        grads: &mut [f32],
    ) -> Result<(f64, f64), LearnError> {
        let bs = batch.actions.len();
        let n_actions = spec.output_size();
        self.a_star.resize(bs, 0);
        self.d_q.resize(bs * n_actions, 0.0);
        let q_next_target = self.target.forward(spec, target, &batch.next_obs, bs)?;
        if self.double {
            let q_next_online = self.next.forward(spec, params, &batch.next_obs, bs)?;
            categorical::argmax(q_next_online, n_actions, &mut self.a_star)?;
        } else {
            categorical::argmax(q_next_target, n_actions, &mut self.a_star)?;
        }
        let q_now = self.online.forward(spec, params, &batch.obs, bs)?;
        self.d_q.fill(0.0);
        self.td.resize(bs, 0.0);
        let (mut total, mut q_mean) = (0.0f64, 0.0f64);
        for j in 0..bs {
            let not_done = if batch.terminated[j] { 0.0 } else { 1.0 };
            let y = batch.rewards[j] + self.gamma * not_done * q_next_target[j * n_actions + self.a_star[j]];
            let q_sa = q_now[j * n_actions + batch.actions[j]];
            let diff = q_sa - y;
            self.td[j] = diff;
            let w = weights.get(j).copied().unwrap_or(1.0);
            q_mean += q_sa as f64;
            let (loss, d) = if !self.huber {
                (diff * diff, 2.0 * diff)
            } else if diff.abs() <= 1.0 {
                (0.5 * diff * diff, diff)
            } else {
                (diff.abs() - 0.5, diff.signum())
            };
            total += (w * loss) as f64;
            self.d_q[j * n_actions + batch.actions[j]] = w * d / bs as f32;
        }
        self.online.backward(spec, params, &self.d_q, grads)?;
        Ok((total / bs as f64, q_mean / bs as f64))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hive_common::config::ReplayConfig;
    use hive_common::nn::Activation;
    use hive_common::shm::{DType, EpisodeRecord, ObsFormat, OwnedRollout, RolloutLayout};

    fn check(double: bool, huber: bool) {
        let spec = Spec::mlp(3, &[6], 2, Activation::Relu).unwrap();
        let params: Vec<f32> = spec
            .init(3, Gains::VALUE)
            .iter()
            .enumerate()
            .map(|(i, p)| p + (i % 5) as f32 * 0.05)
            .collect();
        let target: Vec<f32> = spec.init(4, Gains::VALUE);
        let bs = 6;
        let batch = Batch {
            obs: (0..bs * 3).map(|i| ((i * 31 % 13) as f32 - 6.0) * 0.25).collect(),
            next_obs: (0..bs * 3).map(|i| ((i * 17 % 11) as f32 - 5.0) * 0.3).collect(),
            actions: (0..bs).map(|j| j % 2).collect(),
            // Rewards far apart so some TD errors are beyond Huber's delta and some inside it.
            rewards: vec![0.0, 3.0, -2.5, 0.2, 1.0, -0.3],
            terminated: vec![false, true, false, false, true, false],
            indices: (0..bs).collect(),
        };
        let mut td = TdLoss::new(&spec, bs, 0.9, double, huber);
        let mut grads = vec![0.0; params.len()];
        td.loss_and_grad(&spec, &params, &target, &batch, &mut grads)
            .unwrap();
        let mut g2 = vec![0.0; params.len()];
        let h = 1e-3f32;
        for i in 0..params.len() {
            let mut p = params.clone();
            p[i] += h;
            let up = td.loss_and_grad(&spec, &p, &target, &batch, &mut g2).unwrap().0;
            p[i] -= 2.0 * h;
            let down = td.loss_and_grad(&spec, &p, &target, &batch, &mut g2).unwrap().0;
            let fd = (up - down) / (2.0 * h as f64);
            let err = (fd - grads[i] as f64).abs() / (1e-2 + fd.abs().max(grads[i].abs() as f64));
            assert!(
                err < 2e-2,
                "param {i}: analytic {} vs finite difference {fd}",
                grads[i]
            );
        }
        assert!(grads.iter().any(|g| g.abs() > 1e-3));
    }

    #[test]
    fn one_combined_polyak_step_equals_n_steps_towards_fixed_weights() {
        let online = vec![1.0f32, -2.0, 0.5];
        for (tau, n) in [(0.005, 16u64), (0.1, 3), (1.0, 5), (0.3, 1)] {
            let mut stepwise = vec![0.0f32, 1.0, 4.0];
            let mut once = stepwise.clone();
            for _ in 0..n {
                polyak(&mut stepwise, &online, tau as f32).unwrap();
            }
            polyak(&mut once, &online, combined_tau(tau, n) as f32).unwrap();
            for (a, b) in stepwise.iter().zip(&once) {
                assert!((a - b).abs() < 1e-5, "tau {tau} x {n}: {a} vs {b}");
            }
        }
        assert_eq!(combined_tau(1.0, 7), 1.0, "a hard copy stays a hard copy");
    }

    #[test]
    fn lag_window_restarts_after_a_report() {
        let mut lag = Lag::default();
        assert!(lag.report().0.is_nan(), "no batch yet");
        lag.add(2);
        lag.add(0);
        lag.add(4);
        assert_eq!(lag.report(), (0.0, 2.0, 4.0));
        assert_eq!(
            lag.report(),
            (0.0, 2.0, 4.0),
            "a second round on the same batches"
        );
        lag.add(1);
        assert_eq!(lag.report(), (1.0, 1.0, 1.0));
    }

    /// A batch of 2 envs whose episode truncated at row `truncated_at` carries `episodes`.
    fn batch_with(actions: &[f32], truncated_at: usize, episodes: &[EpisodeRecord]) -> OwnedRollout {
        let obs = ObsFormat {
            len: 2,
            dtype: DType::F32,
        };
        let layout = RolloutLayout::transitions(actions.len() / 2, 2, obs, 1).with_episodes();
        let mut r = OwnedRollout::new(&layout);
        {
            let mut w = r.writer(&layout);
            w.set_identity(0, 3, 0, 0);
            let c = w.transitions_mut();
            c.actions.copy_from_slice(actions);
            c.rewards.fill(1.0);
            c.truncated[truncated_at] = 1;
            for e in episodes {
                w.push_episode(e).unwrap();
            }
        }
        r
    }

    fn batch(actions: &[f32], truncated_at: usize) -> OwnedRollout {
        batch_with(actions, truncated_at, &[])
    }

    #[test]
    fn ingest_takes_the_batchs_episodes_and_refuses_foreign_actions() {
        let mut intake = Intake::new(1, 2, false);
        let mut replay = Memory::uniform(100, 2);
        // 3 steps x 2 envs, env 1's episode (of 7 steps, begun in an earlier batch) truncated at step 2
        // (row 5).
        let ended = EpisodeRecord {
            row: 5,
            ret: 7.0,
            len: 7,
            success: None,
        };
        let r = batch_with(&[0.0, 1.0, 1.0, 0.0, 0.0, 1.0], 5, &[ended]);
        let rows = intake.ingest(&r.view().unwrap(), &mut replay, 2, 2).unwrap();
        assert_eq!((rows, replay.len()), (6, 6));
        let mut finished = Vec::new();
        batch_episodes(&r.view().unwrap(), &mut finished).unwrap();
        assert_eq!(finished, vec![EpisodeStats { ret: 7.0, len: 7 }]);

        let r = batch(&[0.0, 2.0], 0);
        let e = intake.ingest(&r.view().unwrap(), &mut replay, 2, 2).unwrap_err();
        assert!(e.to_string().contains("expected an integer in 0..2"), "{e}");
        let r = batch(&[0.0, 1.0], 0);
        let e = intake.ingest(&r.view().unwrap(), &mut replay, 2, 3).unwrap_err();
        assert!(e.to_string().contains("does not fit this run"), "{e}");
        assert_eq!(replay.len(), 6, "refused batches add nothing");
    }

    /// Through the learner's ingest, as batches from actor processes arrive: the episodes a batch
    /// carries are the run's, and a forged record is refused, named, with nothing taken from its batch.
    #[test]
    fn a_batch_with_a_forged_episode_record_is_refused_naming_the_record() {
        let mut cfg = Config::defaults();
        (cfg.run.env, cfg.run.num_envs) = ("CartPole-v1".into(), 2);
        let mut dqn = Dqn::new(&cfg, 1, None).unwrap();
        let obs = ObsFormat {
            len: 4,
            dtype: DType::F32,
        };
        let layout = RolloutLayout::transitions(3, 2, obs, 1).with_episodes();
        let carrying = |e: EpisodeRecord| {
            let mut r = OwnedRollout::new(&layout);
            let mut w = r.writer(&layout);
            w.transitions_mut().truncated[5] = 1;
            w.push_episode(&e).unwrap();
            r
        };
        let ended = EpisodeRecord {
            row: 5,
            ret: 7.0,
            len: 7,
            success: None,
        };
        dqn.next_collection();
        dqn.ingest(0, &carrying(ended).view().unwrap()).unwrap();
        assert_eq!(dqn.finished, vec![EpisodeStats { ret: 7.0, len: 7 }]);
        assert_eq!(dqn.replay.len(), 6);
        let forged = [
            (
                EpisodeRecord {
                    ret: f64::NAN,
                    ..ended
                },
                "episode record 0: its return is not finite",
            ),
            (
                EpisodeRecord { row: 4, ..ended },
                "episode record 0: its row 4 ends no episode",
            ),
            (EpisodeRecord { len: 0, ..ended }, "episode record 0: its length"),
        ];
        for (record, why) in forged {
            let e = dqn.ingest(0, &carrying(record).view().unwrap()).unwrap_err();
            assert!(
                matches!(&e, LearnError::Rollout(0, m) if m.contains(why)),
                "{record:?}: {e}"
            );
        }
        assert_eq!(dqn.finished.len(), 1, "no episode taken from a refused batch");
        assert_eq!(dqn.replay.len(), 6, "no transition taken from a refused batch");
    }

    #[test]
    fn td_loss_gradient_matches_finite_differences() {
        check(true, true);
        check(false, false);
    }

    /// A TD loss gone NaN (here: a NaN weight) stops the step before the replay's priorities or Adam
    /// take it, and the error names what went non-finite; the parameters are left as they were.
    #[test]
    fn a_non_finite_td_loss_stops_before_adam_naming_it() {
        let mut cfg = Config::defaults();
        (cfg.run.env, cfg.dqn.batch_size) = ("CartPole-v1".into(), 4);
        let spec = Spec::mlp(2, &[4], 2, Activation::Relu).unwrap();
        let mut params = spec.init(1, Gains::VALUE);
        let n = params.len();
        params[n - 2..].fill(f32::NAN); // the output biases: every Q-value is NaN
        let (before, target) = (params.clone(), spec.init(2, Gains::VALUE));
        let mut replay = Memory::uniform(100, 2);
        let mut intake = Intake::new(1, 2, false);
        intake
            .ingest(
                &batch(&[0.0, 1.0, 1.0, 0.0, 0.0, 1.0], 5).view().unwrap(),
                &mut replay,
                2,
                2,
            )
            .unwrap();
        let mut adam = Adam::new(params.len(), 1e-8);
        let mut step = TdStep::new(&spec, &cfg.dqn, 0.99);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let e = step
            .run(
                &cfg.dqn,
                &spec,
                (&mut params, &target),
                &mut adam,
                &mut replay,
                &mut rng,
                1.0,
            )
            .map_err(|e| e.at_update(7))
            .unwrap_err();
        assert!(e.to_string().contains("update 7: the learner's TD loss"), "{e}");
        assert_eq!(params[..n - 2], before[..n - 2], "Adam did not step");
    }

    /// Batches of transitions another process could send — every header field, column entry, the
    /// payload's length and bytes forged, NaNs and infinities put in — through the real validators
    /// (`RolloutView`, then DQN's ingest, actor priorities included): never a panic, and every refusal
    /// names what it refused.
    #[test]
    fn mutated_batches_never_panic_the_ingest_and_every_refusal_names_the_field() {
        use crate::mutate::{Sample, config, mutations, names_the_field};
        use proptest::prelude::*;
        let mut cfg = Config::defaults();
        (cfg.run.env, cfg.run.num_envs, cfg.dqn.buffer_size) = ("CartPole-v1".into(), 2, 64);
        (cfg.replay.kind, cfg.replay.initial_priority) = ("prioritized".into(), "actor".into());
        let obs = ObsFormat {
            len: 4,
            dtype: DType::F32,
        };
        let layout = RolloutLayout::transitions(3, 2, obs, 1)
            .with_priorities()
            .with_episodes();
        let good = || {
            Sample::new(&layout, |w| {
                let c = w.transitions_mut();
                c.actions
                    .iter_mut()
                    .enumerate()
                    .for_each(|(i, x)| *x = (i % 2) as f32);
                c.priorities.fill(0.5);
                c.truncated[5] = 1;
                let e = EpisodeRecord {
                    row: 5,
                    ret: 7.0,
                    len: 7,
                    success: None,
                };
                w.push_episode(&e).expect("room for an episode per row");
            })
        };
        let ingest = |s: &Sample| {
            let mut dqn = Dqn::new(&cfg, 1, None).map_err(|e| e.to_string())?;
            dqn.next_collection();
            let view = s.view()?;
            dqn.ingest(0, &view).map_err(|e| e.to_string())
        };
        assert_eq!(ingest(&good()), Ok(()), "the actor's own batch is taken");
        proptest!(config(2000), |(ms in mutations())| {
            let mut s = good();
            ms.iter().for_each(|m| s.mutate(m));
            if let Err(why) = ingest(&s) {
                prop_assert!(names_the_field(&why), "{why} (after {ms:?})");
            }
        });
    }

    #[test]
    fn a_batch_without_the_priorities_the_config_expects_is_refused() {
        let mut intake = Intake::new(1, 2, true);
        let c = ReplayConfig {
            kind: "prioritized".into(),
            ..ReplayConfig::default()
        };
        let mut replay = Memory::new(&c, 100, 2);
        let r = batch(&[0.0, 1.0], 0);
        let e = intake.ingest(&r.view().unwrap(), &mut replay, 2, 2).unwrap_err();
        assert!(e.to_string().contains("initial_priority"), "{e}");
        assert!(replay.is_empty());
    }
}
