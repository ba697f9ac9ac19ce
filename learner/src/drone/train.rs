//! The drone DQN as an [`Algorithm`], run by the one driver over any transition feed (the actor
//! thread in one process, actor processes over shared memory): the same learner either way.
//!
//! 1. Before the first collection the pre-training set ([`pretrain::load_or_generate`]) goes into the
//!    replay, through the n-step returns; the actors never make it.
//! 2. The actors step the drone world epsilon-greedily (the thesis's profile per training episode,
//!    `hive_common::exploration::drone_epsilon`) and send every acting drone's transition as a row, and
//!    each finished episode as a record (team return, steps, success).
//! 3. Each batch goes into the replay through [`NStep`], one stream per actor and row, cut at the
//!    episode ends the batch's flags mark.
//! 4. Every `train_freq` env steps of the world, `gradient_steps` steps of DQN's TD loss
//!    ([`crate::dqn::TdStep`]); the target network every `target_update_interval` env steps.
//! 5. Per finished episode: the success window; every `replay.maxq_interval_episodes` the thesis's
//!    max-Q priority sweep, every `drone_train.validate_every` a validation of the current weights
//!    (the best is kept), every 10 a report.
//!
//! The budget is `drone_train.train_episodes` episodes of `drone.episode_steps` env steps of the world
//! (each `rows` transitions: every drone's with simultaneous moves, else the mover's).

use std::collections::VecDeque;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use hive_common::config::Config;
use hive_common::env::EpisodeStats;
use hive_common::env::drone::DroneParams;
use hive_common::exploration::drone_epsilon;
use hive_common::nn::{Adam, Gains, Spec, Workspace, categorical};
use hive_common::shm::{ColumnKind, EpisodeRecord, RolloutView};

use super::eval::{DroneEval, Policy, evaluate};
use super::nstep::NStep;
use super::runner::{Runner, View};
use super::{network_for, pretrain, view_of};
use crate::LearnError;
use crate::algorithm::{Algorithm, Context, Learned, Update};
use crate::checkpoint::{ActorPart, Checkpoint, CheckpointError, NetworkId, Saver};
use crate::dqn::{Lag, TdStep, learner_checkpoint, restore, update_target};
use crate::dqn_feed::TransitionFeed;
use crate::driver::{self, Transitions};
use crate::memory::Memory;
use crate::replay::Transition;
use crate::report::{EpisodeTracker, Outcome, UpdateReport};

/// A trained drone model and its test.
#[derive(Debug, Clone)]
pub struct TrainedDrone {
    pub outcome: Outcome,
    pub spec: Spec,
    pub eval: DroneEval,
}

/// Train as `cfg` says over `feed`, continuing from `resume` if given, with checkpoints through
/// `saver`; then test the final weights (the best validated ones with `drone_train.validate_every`)
/// greedily on `drone_train.eval_episodes` episodes of the same world. A checkpoint holds the networks,
/// Adam, the generator, every actor's state (its world) and n-step streams, the episode record and,
/// with `dqn.checkpoint_replay`, the replay; resumed from one with the replay, a run ends exactly as
/// the uninterrupted one (without it, the replay starts again from the pre-training set).
pub fn train_on(
    cfg: &Config,
    feed: &mut dyn TransitionFeed,
    resume: Option<&Checkpoint>,
    saver: &mut Saver,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<TrainedDrone, LearnError> {
    let mut finished = None;
    let drone = Drone::new(cfg, feed.actors().max(1), resume, &mut finished)?;
    // The reports count towards the drone's budget, not `total_steps` (which does not apply).
    let total = drone.total;
    let mut report = |r: &UpdateReport| {
        on_update(&UpdateReport {
            total_steps: total,
            ..r.clone()
        })
    };
    let mut outcome = driver::run(cfg, drone, &mut Transitions(feed), resume, saver, &mut report)?;
    let Finished { spec, eval, record } =
        finished.ok_or_else(|| LearnError::Unsupported("the drone run ended without its test".into()))?;
    // The drone's record (with its success window), so a run extended from the final checkpoint goes on.
    outcome.tracker = Some(record);
    Ok(TrainedDrone { outcome, spec, eval })
}

/// What [`Algorithm::finish`] hands back besides the [`Learned`] state.
struct Finished {
    spec: Spec,
    eval: DroneEval,
    /// The encoded [`Record`].
    record: Vec<u8>,
}

/// The run's episodes and losses as a checkpoint keeps them: the last 100 episodes (returns in the
/// tracker, successes here), the losses since the last report and the best validated weights.
#[derive(Debug, Clone, Default, bincode::Encode, bincode::Decode)]
struct Record {
    tracker: EpisodeTracker,
    successes: VecDeque<bool>,
    losses: (f64, f64, u64),
    /// (success rate, mean reward per step, weights) of the best validation so far: DQN's last
    /// snapshot can be a bad one, but short checks are noisy too (docs/drone-swarm.md).
    best: Option<(f64, f64, Vec<f32>)>,
}

impl Record {
    /// The share of the last 100 episodes that succeeded (NaN before the first).
    fn success_rate(&self) -> f64 {
        self.successes.iter().filter(|&&s| s).count() as f64 / self.successes.len() as f64
    }

    /// Fold in one finished episode at `env_steps`; success held for 100 episodes (95% of them) marks
    /// the run's `first_step_mean100_at`.
    fn add(&mut self, e: &EpisodeRecord, env_steps: u64) {
        let stats = EpisodeStats {
            ret: e.ret,
            len: e.len as usize,
        };
        self.tracker.record(&[stats], env_steps);
        if self.successes.len() == 100 {
            self.successes.pop_front();
        }
        self.successes.push_back(e.success.unwrap_or(false));
        if self.tracker.first_step_mean100_at.is_none()
            && self.successes.len() == 100
            && self.success_rate() >= 0.95
        {
            self.tracker.first_step_mean100_at = Some(env_steps);
        }
    }
}

/// The drone DQN's learner: DQN's networks, Adam and TD step, the thesis's replay variants and
/// n-step streams, and the episode-driven schedule (sweeps, validations, reports).
struct Drone<'a> {
    cfg: &'a Config,
    network: NetworkId,
    world: DroneParams,
    view: View,
    spec: Spec,
    n_actions: usize,
    /// Values per row, and rows (transitions) per env step of the world.
    d: usize,
    rows: usize,
    params: Vec<f32>,
    target: Vec<f32>,
    adam: Adam,
    replay: Memory,
    rng: ChaCha8Rng,
    step: TdStep,
    /// One stream per actor and row: actor a's row r is stream `a * rows + r`.
    nstep: NStep,
    sweep_ws: Workspace,
    /// Per actor: the incarnation its streams belong to, and the state it sent with its newest batch.
    incarnation: Vec<u64>,
    actor_states: Vec<Vec<u8>>,
    record: Record,
    lag: Lag,
    /// Env steps of the world so far, and the budget's.
    env_steps: u64,
    total: u64,
    /// Rounds of gradient steps done; weights version (1 at the start, one more per round).
    updates: u64,
    version: u64,
    since_train: u64,
    last_target_update: u64,
    /// The collection under way: env steps and finished episodes ingested.
    steps_in: u64,
    ended: Vec<EpisodeRecord>,
    /// Where [`Algorithm::finish`] leaves the test and the record.
    finished: &'a mut Option<Finished>,
}

impl<'a> Drone<'a> {
    /// The learner for `actors` actors, fresh or continuing from `resume`, its replay holding the
    /// pre-training set (or the checkpoint's replay).
    fn new(
        cfg: &'a Config,
        actors: usize,
        resume: Option<&Checkpoint>,
        finished: &'a mut Option<Finished>,
    ) -> Result<Drone<'a>, LearnError> {
        let (q, dt) = (&cfg.dqn, &cfg.drone_train);
        let world = cfg.drone_params();
        let view = view_of(cfg)?;
        let spec = network_for(cfg)?;
        let runner = Runner::new(&world, view)?;
        let (d, rows, n_actions) = (runner.row_len(), runner.rows_per_step(), runner.num_actions());
        let mut params = spec.init(cfg.run.seed, Gains::VALUE);
        let mut target = params.clone();
        let mut adam = Adam::new(params.len(), q.adam_eps as f32);
        let mut replay = Memory::new(&cfg.replay, q.buffer_size, d);
        let mut nstep =
            NStep::new(dt.n_step, q.gamma as f32, d, actors * rows).map_err(LearnError::Unsupported)?;
        let step = TdStep::new(&spec, q, nstep.discount());
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.run.seed.wrapping_add(0x9e37_79b9));

        // The pre-training set, from its own seed so that it does not depend on the training seed's
        // envs: whole episodes in order, `rows` transitions per env step.
        let set = pretrain::load_or_generate(
            &world,
            view,
            dt.pretrain_episodes,
            cfg.run.seed.wrapping_add(7_000_000),
            &dt.pretrain_file,
        )
        .map_err(LearnError::Unsupported)?;
        let per_episode = world.episode_steps * rows;
        for i in 0..set.len() {
            if i % per_episode == 0 {
                nstep.clear();
            }
            nstep.push(i % rows, set.get(i), &mut |t| replay.push(t));
        }
        nstep.clear();
        drop(set);

        let network = NetworkId::drone_q_network(&spec);
        let mut record = Record::default();
        let mut actor_states = vec![Vec::new(); actors];
        let (mut env_steps, mut updates) = (0, 0);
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
            let bad = |what: String| LearnError::Checkpoint(format!("cannot resume from it: {what}"));
            if c.actors.iter().all(|a| a.state.is_empty()) {
                return Err(bad("it has no drone world state".into()));
            }
            record = hive_common::state::read(
                "the drone trainer's record",
                c.tracker.as_deref().unwrap_or_default(),
            )
            .map_err(|e| bad(e.to_string()))?;
            for (a, state) in actor_states.iter_mut().enumerate() {
                // An actor that continues its world continues its n-step streams here too.
                if let Some(part) = c.actor(a as u32)
                    && hive_common::actor_state::dqn_state_fits(cfg, &part.state)
                    && nstep.load(a * rows..(a + 1) * rows, &part.stream)
                {
                    *state = part.state.clone();
                }
            }
            (env_steps, updates) = (c.env_steps, c.updates);
        }
        let interval = q.target_update_interval.max(1);
        let mut drone = Drone {
            cfg,
            network,
            world,
            view,
            spec: spec.clone(),
            n_actions,
            d,
            rows,
            params,
            target,
            adam,
            replay,
            rng,
            step,
            nstep,
            sweep_ws: Workspace::new(&spec),
            incarnation: vec![0; actors],
            actor_states,
            record,
            lag: Lag::default(),
            env_steps,
            total: dt.train_episodes as u64 * cfg.drone.episode_steps as u64,
            updates,
            version: updates + 1,
            since_train: 0,
            last_target_update: env_steps - env_steps % interval,
            steps_in: 0,
            ended: Vec::new(),
            finished,
        };
        if resume.is_none() {
            drone.sweep_maxq(); // before the first training episode, as before every maxq interval
        }
        Ok(drone)
    }

    /// The thesis's max-Q sweep of the replay's priorities with the current weights (prioritized by
    /// `maxq` only).
    fn sweep_maxq(&mut self) {
        let Drone {
            spec,
            params,
            sweep_ws,
            n_actions,
            ..
        } = self;
        let mut argmax = |rows: &[f32], out: &mut [usize]| {
            let n = out.len();
            match sweep_ws.forward(spec, params, rows, n) {
                Ok(qv) => {
                    let _ = categorical::argmax(qv, *n_actions, out);
                }
                Err(_) => out.fill(0),
            }
        };
        self.replay.refresh_maxq(self.d, 256, &mut argmax);
    }

    /// Actor `a`'s checkpoint parts: the state of its newest batch and its n-step streams.
    fn parts(&self) -> Vec<ActorPart> {
        (0..self.actor_states.len())
            .map(|a| {
                let mut stream = Vec::new();
                self.nstep.save(a * self.rows..(a + 1) * self.rows, &mut stream);
                ActorPart {
                    id: a as u32,
                    state: self.actor_states[a].clone(),
                    stream,
                }
            })
            .collect()
    }

    /// The finished episodes of this collection into the record, with what is due at their ends:
    /// sweeps and validations; returns whether a report is due (every 10 episodes).
    fn episodes_ended(&mut self) -> Result<bool, LearnError> {
        let (cfg, dt) = (self.cfg, &self.cfg.drone_train);
        let mut report = false;
        for e in std::mem::take(&mut self.ended) {
            self.record.add(&e, self.env_steps);
            let done = self.record.tracker.episodes;
            report |= done.is_multiple_of(10);
            if dt.validate_every > 0 && done.is_multiple_of(dt.validate_every as u64) {
                let v = evaluate(
                    &self.world,
                    self.view,
                    Policy::Greedy(&self.spec, &self.params),
                    dt.validate_episodes,
                    cfg.run.seed + 200_000 + done - 1,
                )?;
                let key = (v.success_rate, v.mean_reward_per_step);
                if self.record.best.as_ref().is_none_or(|b| key >= (b.0, b.1)) {
                    self.record.best = Some((key.0, key.1, self.params.clone()));
                }
            }
            if self.replay.uses_maxq() && done.is_multiple_of(cfg.replay.maxq_interval_episodes as u64) {
                self.sweep_maxq();
            }
        }
        Ok(report)
    }

    /// The report: losses since the last one, exploration, the last 100 episodes' success and reward
    /// per step, policy lag and losses on the way, speed (the driver adds the episode columns).
    fn report(&mut self, ctx: &Context<'_>) -> Vec<(&'static str, f64)> {
        let (loss, q, n) = std::mem::take(&mut self.record.losses);
        let n = n.max(1) as f64;
        let per_step = self.cfg.drone.episode_steps as f64;
        let mean_reward = self.record.tracker.mean_return().unwrap_or(f64::NAN) / per_step;
        let (lost, stale) = ctx.feed.lost_and_stale();
        let (_, lag, _) = self.lag.report();
        vec![
            ("losses/td_loss", loss / n),
            ("losses/q_values", q / n),
            (
                "charts/epsilon",
                drone_epsilon(self.cfg, self.env_steps.saturating_sub(1)),
            ),
            ("charts/mean_reward_per_step_100", mean_reward),
            ("charts/success_rate_100", self.record.success_rate()),
            ("charts/policy_lag", lag),
            ("charts/lost_batches", lost as f64),
            ("charts/stale_batches", stale as f64),
            ("charts/rejected_batches", ctx.feed.rejected() as f64),
            ("charts/actors_alive", ctx.feed.actors_alive() as f64),
            (
                "charts/SPS",
                ctx.clock.steps_per_s(self.env_steps, ctx.clock.wall_s()),
            ),
        ]
    }

    /// Check a batch against the run (another process wrote it) and push its transitions through the
    /// n-step streams into the replay in row order; its episodes are kept for the update.
    fn take(&mut self, view: &RolloutView<'_>) -> Result<(), LearnError> {
        let h = view.header();
        let a = h.actor_id as usize;
        let bad = |m: String| LearnError::Rollout(a, m);
        let col = |e: hive_common::shm::LayoutError| bad(e.to_string());
        if a >= self.incarnation.len() {
            return Err(bad(format!(
                "actor id {a}, expected 0..{}",
                self.incarnation.len()
            )));
        }
        let (steps, width, d) = (h.n_steps as usize, h.n_envs as usize, self.d);
        let n = steps * width;
        let obs = view.f32s(ColumnKind::Obs).map_err(col)?;
        let next_obs = view.f32s(ColumnKind::NextObs).map_err(col)?;
        let actions = view.f32s(ColumnKind::Actions).map_err(col)?;
        let rewards = view.f32s(ColumnKind::Rewards).map_err(col)?;
        let truncated = view.u8s(ColumnKind::Truncated).map_err(col)?;
        if width != self.rows
            || obs.len() != n * d
            || next_obs.len() != n * d
            || [actions.len(), rewards.len(), truncated.len()] != [n; 3]
        {
            return Err(bad(format!(
                "a batch of {steps} steps x {width} rows with {} obs, {} next obs, {} actions, {} rewards \
                 does not fit this drone run ({} rows per env step, {d} values per row)",
                obs.len(),
                next_obs.len(),
                actions.len(),
                rewards.len(),
                self.rows
            )));
        }
        let na = self.n_actions as f32;
        if let Some(x) = actions
            .iter()
            .find(|&&x| !(x >= 0.0 && x < na && x.fract() == 0.0))
        {
            return Err(bad(format!("action {x}, expected an integer in 0..{na}")));
        }
        // Ape-X initial priorities are the actor's one-step TD errors: they fit one-step returns only
        // (n-step transitions enter at the largest priority so far).
        let priorities = match self.cfg.replay.actor_priorities() && self.cfg.drone_train.n_step == 1 {
            true => Some(view.f32s(ColumnKind::Priorities).map_err(col)?),
            false => None,
        };
        if let Some(p) = priorities
            && (p.len() != n || p.iter().any(|x| !(x.is_finite() && *x >= 0.0)))
        {
            return Err(bad(format!(
                "{} priorities for {n} transitions, expected one finite |TD error| >= 0 each",
                p.len()
            )));
        }
        let episodes = view.episodes().map_err(col)?;
        let streams = a * self.rows..(a + 1) * self.rows;
        if h.incarnation != self.incarnation[a] {
            // A restarted actor starts new episodes.
            self.incarnation[a] = h.incarnation;
            streams.clone().for_each(|k| self.nstep.end(k));
        }
        let replay = &mut self.replay;
        for i in 0..n {
            let t = Transition {
                obs: &obs[i * d..(i + 1) * d],
                action: actions[i] as usize,
                reward: rewards[i],
                next_obs: &next_obs[i * d..(i + 1) * d],
                terminated: false, // drone episodes only truncate
            };
            let k = streams.start + i % self.rows;
            self.nstep.push(k, t, &mut |t| match priorities {
                Some(p) => replay.push_with_td(t, p[i]),
                None => replay.push(t),
            });
            if truncated[i] != 0 {
                self.nstep.end(k);
            }
        }
        self.ended.extend(episodes);
        self.steps_in += steps as u64;
        if let Some(state) = view.actor_state().map_err(col)? {
            self.actor_states[a].clear();
            self.actor_states[a].extend_from_slice(state);
        }
        Ok(())
    }
}

impl Algorithm for Drone<'_> {
    /// The env steps up to the next round of gradient steps (or the budget's end).
    fn next_collection(&mut self) -> Option<u64> {
        if self.env_steps >= self.total {
            return None;
        }
        self.steps_in = 0;
        let train_every = self.cfg.dqn.train_freq.max(1);
        Some((train_every - self.since_train).min(self.total - self.env_steps))
    }

    fn ingest(&mut self, _slot: usize, view: &RolloutView<'_>) -> Result<(), LearnError> {
        self.lag
            .add(self.version.saturating_sub(view.header().policy_version));
        self.take(view)
    }

    fn update(&mut self, ctx: &Context<'_>) -> Result<Update, LearnError> {
        let cfg = self.cfg;
        let q = &cfg.dqn;
        self.env_steps += self.steps_in;
        self.since_train += self.steps_in;
        let env_steps = self.env_steps;
        self.last_target_update = update_target(
            q,
            &mut self.target,
            &self.params,
            self.last_target_update,
            env_steps,
        )?;
        // A round per `train_freq` env steps, and one for the last, shorter stretch.
        let train_every = q.train_freq.max(1);
        let mut rounds = self.since_train / train_every;
        self.since_train %= train_every;
        if env_steps >= self.total && self.since_train > 0 {
            (rounds, self.since_train) = (rounds + 1, 0);
        }
        if self.replay.len() < q.batch_size {
            rounds = 0; // too few transitions to sample yet (a pre-training set smaller than a batch)
        }
        for _ in 0..rounds {
            for _ in 0..q.gradient_steps {
                let beta =
                    cfg.replay.beta0 + (1.0 - cfg.replay.beta0) * (env_steps as f64 / self.total as f64);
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
                let (l, v, n) = &mut self.record.losses;
                (*l, *v, *n) = (*l + loss, *v + q_sa, *n + 1);
            }
            self.updates += 1;
        }
        if rounds > 0 && env_steps < self.total {
            self.version += 1; // the driver publishes it
        }
        let report = self.episodes_ended()? || env_steps >= self.total;
        Ok(Update {
            trained: rounds > 0,
            report: report.then(|| self.report(ctx)),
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
        &self.record.tracker
    }

    fn checkpoint(&self) -> Result<Checkpoint, CheckpointError> {
        let mut c = learner_checkpoint(
            self.cfg,
            &self.network,
            &self.params,
            &self.target,
            &self.adam,
            &self.rng,
            &self.replay,
            self.env_steps,
            self.updates,
        )?;
        c.actors = self.parts();
        let mut record = Vec::new();
        hive_common::state::append(&self.record, &mut record);
        c.tracker = Some(record);
        Ok(c)
    }

    /// The test of the final weights, or of the best validated ones.
    fn finish(self) -> Result<Learned, LearnError> {
        let (cfg, dt) = (self.cfg, &self.cfg.drone_train);
        let actors = self.parts();
        let Drone {
            spec,
            mut params,
            mut record,
            world,
            view,
            adam,
            target,
            rng,
            replay,
            finished,
            ..
        } = self;
        if let Some((_, _, best)) = record.best.take() {
            params = best;
        }
        let eval = evaluate(
            &world,
            view,
            Policy::Greedy(&spec, &params),
            dt.eval_episodes,
            cfg.run.seed + 100_000,
        )?;
        let replay_bytes = cfg.dqn.checkpoint_replay.then(|| replay.to_bytes());
        let mut bytes = Vec::new();
        hive_common::state::append(&record, &mut bytes);
        let learned = Learned {
            eval_returns: eval.returns.clone(),
            eval_lengths: vec![world.episode_steps; eval.returns.len()],
            params,
            obs_stats: None,
            adam: Some(adam),
            target_params: Some(target),
            rng: Some(rng),
            replay: replay_bytes.transpose().map_err(LearnError::Checkpoint)?,
            actors,
            lr: None,
        };
        *finished = Some(Finished {
            spec,
            eval,
            record: bytes,
        });
        Ok(learned)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_budget_is_the_training_episodes_in_env_steps_of_the_world() {
        let mut cfg = Config::defaults();
        (cfg.run.algo, cfg.run.env) = ("dqn".into(), "Drone-v0".into());
        (cfg.drone.grid, cfg.drone.drones, cfg.drone.targets) = (6, 3, 2);
        (cfg.drone.simultaneous, cfg.drone.episode_steps) = (true, 50);
        (cfg.drone_train.pretrain_episodes, cfg.drone_train.train_episodes) = (2, 8);
        let mut finished = None;
        let d = Drone::new(&cfg, 2, None, &mut finished).unwrap();
        assert_eq!(
            d.total,
            8 * 50,
            "num_envs does not apply, nor the pre-training episodes"
        );
        assert_eq!(d.rows, 3, "a row per drone moving at once");
        assert_eq!(
            d.replay.len(),
            2 * 50 * 3,
            "the pre-training set is in the replay"
        );
        assert_eq!(d.actor_states.len(), 2);
    }
}
