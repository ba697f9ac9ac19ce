//! Proximal Policy Optimisation (Schulman et al. 2017), read top to bottom like CleanRL's `ppo.py` and
//! `ppo_continuous_action.py`.
//!
//! Actor threads step their envs with the current weights and return one rollout each (sync mode:
//! every rollout comes from the current policy, so one actor or many give the same learning as one
//! big vector env). The learner computes GAE, then runs `epochs` passes of shuffled minibatches over the
//! clipped surrogate, the value loss and the entropy bonus, clips the global gradient norm, and steps
//! Adam. Every implementation detail is a config key (see `hive config keys`).

use std::time::Instant;

use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;

use hive_common::config::Config;
use hive_common::config::PpoConfig;
use hive_common::env::{EpisodeStats, Obs, ObsDtype, ObsVec, make};
use hive_common::network::forward;
use hive_common::nn::{
    ActorCritic, ActorCriticWorkspace, Adam, PolicyHead, categorical, clip_grad_norm, gaussian,
};
use hive_common::normalize::RewardScaler;
use hive_common::normalize::RunningMeanStd;
use hive_common::shm::{ColumnKind, RolloutView};
use hive_common::state::StateError;

use crate::LearnError;
use crate::algorithm::{Algorithm, Context, Learned, Update};
use crate::checkpoint::{ActorPart, Checkpoint, CheckpointError, NetworkId, Saver};
use crate::driver::{self, Rollouts};
use crate::eval::EvalOptions;
use crate::feed::RolloutFeed;
use crate::gae::{GaeInput, gae};
use crate::report::{EpisodeTracker, Outcome, UpdateReport, batch_episodes};
use crate::schedule::linear_decay;
use crate::vtrace::vtrace;

/// The network PPO trains for a config (see [`hive_common::network::actor_critic`]).
pub fn network(cfg: &Config) -> Result<ActorCritic, LearnError> {
    hive_common::network::actor_critic(cfg).map_err(LearnError::Unsupported)
}

/// The PPO loop over any rollout feed (actor threads or actor processes; `hive_deploy::in_process`
/// composes the threads). With `resume`, the weights,
/// Adam, the learner's generator, the reward scaler, the step and update counters and every actor's
/// stream continue from the checkpoint (the actors, built from the same checkpoint, continue their
/// episodes; see `PpoActor::for_run`). `saver` writes a checkpoint every
/// `checkpoint_every_s` and when a signal stops the run.
pub fn train_on(
    cfg: &Config,
    net: &ActorCritic,
    feed: &mut dyn RolloutFeed,
    resume: Option<&Checkpoint>,
    saver: &mut Saver,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<Outcome, LearnError> {
    let ppo = Ppo::new(cfg, net, feed.actors(), resume)?;
    driver::run(cfg, ppo, &mut Rollouts::new(feed), resume, saver, on_update)
}

/// PPO's learner: the parameters and Adam, the batch of one update and the minibatch buffers, and
/// what it keeps of each actor between updates.
struct Ppo<'a> {
    cfg: &'a Config,
    net: &'a ActorCritic,
    /// What the checkpoints say the weights belong to, and what a resume checks them against.
    network: NetworkId,
    n_actors: usize,
    /// Rows of one update's batch: actors x envs x `n_steps`.
    batch_size: usize,
    params: Vec<f32>,
    adam: Adam,
    grads: Vec<f32>,
    /// The learner's generator, for minibatch shuffling.
    rng: ChaCha8Rng,
    /// Updates done, and of the run (a resumed run's included).
    updates: u64,
    num_updates: u64,
    env_steps: u64,
    /// What the learner keeps per actor: its reward normaliser.
    streams: Vec<ActorStream>,
    /// The state each actor sent with its newest rollout taken, for the checkpoints (empty: none yet).
    actor_states: Vec<Vec<u8>>,
    ws: ActorCriticWorkspace,
    /// This update's learning rate and clip range (annealed, or kl-adapted).
    lr_now: f64,
    clip: f32,
    /// The whole batch of one update, flat, time-major per actor.
    batch: UpdateBatch,
    /// One minibatch, gathered from the batch, and the loss's scratch buffers.
    minibatch: Minibatch,
    scratch: LossScratch,
    coefs: LossCoefs,
    indices: Vec<usize>,
    tracker: EpisodeTracker,
    /// Actor 0's observation statistics as of its newest rollout (norm_obs).
    obs_norm: Option<RunningMeanStd>,
    /// `norm_value`: the running statistics of the value targets (skrl's value_preprocessor), and
    /// the batch's values and returns in their standardised units, which the loss fits.
    value_norm: Option<RunningMeanStd>,
    values_n: Vec<f32>,
    returns_n: Vec<f32>,
    /// Policy lag (min, max, sum) and ingest seconds of this update's rollouts.
    lag: (u64, u64, u64),
    ingest_s: f64,
}

impl<'a> Ppo<'a> {
    /// The learner for `n_actors` actors, fresh or continuing from `resume`.
    fn new(
        cfg: &'a Config,
        net: &'a ActorCritic,
        n_actors: usize,
        resume: Option<&Checkpoint>,
    ) -> Result<Ppo<'a>, LearnError> {
        let p = &cfg.ppo;
        let env = make(&cfg.run.env)?;
        let (threshold, obs_dtype) = (env.reward_threshold(), env.obs_dtype());
        let k = cfg.run.num_envs;
        let batch_size = n_actors * k * p.n_steps;
        let obs_dim = net.obs_size();
        let a_len = net.head().action_len();

        // Parameters (orthogonal init; log-std at log_std_init), Adam (eps 1e-5 as CleanRL), and the
        // learner's RNG for minibatch shuffling.
        let mut params = net.init(cfg.run.seed);
        params[net.log_std_params()].fill(p.log_std_init as f32);
        let mut adam = Adam::new(params.len(), p.adam_eps as f32);
        let grads = vec![0.0f32; params.len()];
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.run.seed.wrapping_add(0x9e37_79b9));
        let (mut updates, mut env_steps) = (0u64, 0u64);
        let mut streams: Vec<ActorStream> = (0..n_actors).map(|_| ActorStream::new(k, p)).collect();
        let mut actor_states: Vec<Vec<u8>> = vec![Vec::new(); n_actors];
        let network = NetworkId::actor_critic(net);
        if let Some(c) = resume {
            restore(
                cfg,
                c,
                &network,
                &mut params,
                &mut adam,
                &mut rng,
                &mut streams,
                &mut actor_states,
            )?;
            (updates, env_steps) = (c.updates, c.env_steps);
        }
        // Updates of this run's batch size that the remaining steps take; a resumed run with the same
        // actor count anneals exactly as the uninterrupted one.
        let num_updates = updates
            + cfg
                .run
                .total_steps
                .saturating_sub(env_steps)
                .div_ceil(batch_size as u64);
        let mb = p.minibatch_size;
        let mut tracker = EpisodeTracker::new(threshold);
        let mut lr_now = p.learning_rate;
        if let Some(c) = resume {
            tracker = EpisodeTracker::resumed(c, threshold)?;
            // With kl_adaptive_lr the rate carries over between updates (annealing sets it anew each one).
            lr_now = c.lr.unwrap_or(lr_now);
        }
        Ok(Ppo {
            network,
            cfg,
            net,
            n_actors,
            batch_size,
            params,
            adam,
            grads,
            rng,
            updates,
            num_updates,
            env_steps,
            streams,
            actor_states,
            ws: ActorCriticWorkspace::new(net),
            lr_now,
            clip: p.clip_coef as f32,
            batch: UpdateBatch::new(batch_size, obs_dim, obs_dtype, a_len),
            minibatch: Minibatch::with_capacity(mb, obs_dim, obs_dtype, a_len),
            scratch: LossScratch::new(net, mb),
            coefs: LossCoefs {
                clip: p.clip_coef as f32,
                ent_coef: p.ent_coef as f32,
                vf_coef: p.vf_coef as f32,
                clip_vloss: p.clip_vloss,
                vf_clip: p.vf_clip_coef as f32,
            },
            indices: (0..batch_size).collect(),
            tracker,
            obs_norm: resume.and_then(|c| c.obs_norm.clone()),
            value_norm: p.norm_value.then(|| {
                resume
                    .and_then(|c| c.value_norm.clone())
                    .unwrap_or_else(|| RunningMeanStd::new(1))
            }),
            values_n: Vec::new(),
            returns_n: Vec::new(),
            lag: (u64::MAX, 0, 0),
            ingest_s: 0.0,
        })
    }
}

impl Ppo<'_> {
    /// What a rollout carries of its actor, taken whether or not it is trained on: actor 0's
    /// observation statistics (norm_obs: evaluation and checkpoints use them, as of its newest
    /// rollout) and the actor's state for the checkpoints. Returns the actor's index, checked.
    fn take_actor_parts(&mut self, view: &RolloutView<'_>) -> Result<usize, LearnError> {
        let a = view.header().actor_id as usize;
        if a >= self.n_actors {
            let n_actors = self.n_actors;
            return Err(LearnError::Rollout(
                a,
                format!("actor id beyond the run's {n_actors}"),
            ));
        }
        let bad = |e: hive_common::shm::LayoutError| LearnError::Rollout(a, e.to_string());
        if a == 0
            && let Some(s) = view.obs_stats().map_err(bad)?
        {
            self.obs_norm = Some(s);
        }
        if let Some(state) = view.actor_state().map_err(bad)? {
            self.actor_states[a].clear();
            self.actor_states[a].extend_from_slice(state);
        }
        Ok(a)
    }
}

impl Algorithm for Ppo<'_> {
    /// The next update's batch, one rollout per actor; anneals the learning rate and clip range for it.
    fn next_collection(&mut self) -> Option<u64> {
        if self.updates >= self.num_updates {
            return None;
        }
        let p = &self.cfg.ppo;
        // Annealing: CleanRL's frac = 1 - (update - 1) / num_updates, for the lr and (SB3) the clip.
        let progress = self.updates as f64 / self.num_updates as f64;
        if p.anneal_lr {
            self.lr_now = linear_decay(p.learning_rate, progress);
        }
        self.clip = if p.anneal_clip {
            linear_decay(p.clip_coef, progress)
        } else {
            p.clip_coef
        } as f32;
        (self.lag, self.ingest_s) = ((u64::MAX, 0, 0), 0.0);
        Some(self.batch_size as u64)
    }

    /// 1. A rollout, all from the current weights in sync mode, into the batch in slot order
    ///    (deterministic): rewards, the episodes it carries, bootstrap values, GAE.
    fn ingest(&mut self, slot: usize, view: &RolloutView<'_>) -> Result<(), LearnError> {
        let t = Instant::now();
        let p = &self.cfg.ppo;
        // Policy lag: how many versions behind the current weights this rollout was collected.
        let lag = (self.updates + 1).saturating_sub(view.header().policy_version);
        let (lag_min, lag_max, lag_sum) = self.lag;
        self.lag = (lag_min.min(lag), lag_max.max(lag), lag_sum + lag);
        // Episodes run on across an actor's rollouts: its stream, whichever slot the rollout fills.
        let a = self.take_actor_parts(view)?;
        let at = slot * self.cfg.run.num_envs * p.n_steps;
        let finished = self.batch.ingest(
            at,
            view,
            &mut self.streams[a],
            (self.net, &self.params, self.value_norm.as_ref()),
            &mut self.ws,
            p,
        )?;
        self.tracker
            .record(finished, self.env_steps + self.batch_size as u64);
        self.ingest_s += t.elapsed().as_secs_f64();
        Ok(())
    }

    /// A rollout dropped as stale still ends its episodes in the run's statistics and moves its
    /// stream's reward normaliser on (and its actor state and statistics are the newest), so
    /// `episodic_return` and the reward scale do not depend on which rollouts were trained on.
    fn account_dropped(&mut self, view: &RolloutView<'_>) -> Result<(), LearnError> {
        let a = self.take_actor_parts(view)?;
        let finished = self
            .batch
            .account(view, &mut self.streams[a], self.net.head(), &self.cfg.ppo)?;
        self.tracker
            .record(finished, self.env_steps + self.batch_size as u64);
        Ok(())
    }

    fn update(&mut self, ctx: &Context<'_>) -> Result<Update, LearnError> {
        let (cfg, net) = (self.cfg, self.net);
        let p = &cfg.ppo;
        self.env_steps += self.batch_size as u64;
        let rollout_s = ctx.collect_s - self.ingest_s;
        let t_learn = Instant::now();
        // 2. norm_value (skrl's value_preprocessor): fold the batch's values, then its returns, into
        // the running statistics, and fit the value head to both in those standardised units.
        if let Some(s) = &mut self.value_norm {
            for (out, raw) in [
                (&mut self.values_n, &self.batch.values),
                (&mut self.returns_n, &self.batch.returns),
            ] {
                s.update(raw);
                out.clear();
                out.extend_from_slice(raw);
                s.normalize(out, VALUE_CLIP);
            }
        }
        let batch = &self.batch;
        let (fit_values, fit_returns) = match self.value_norm {
            Some(_) => (&self.values_n, &self.returns_n),
            None => (&batch.values, &batch.returns),
        };
        let (b_obs, b_actions, b_logprobs, b_values, b_advantages, b_returns) = (
            batch.obs.as_obs(),
            &batch.actions,
            &batch.logprobs,
            &batch.values,
            &batch.advantages,
            &batch.returns,
        );

        // 3. Optimise the policy and value network: epochs of shuffled minibatches.
        let mut stats = LossStats::default();
        // CleanRL's `b_inds = np.arange(batch_size)` each update, shuffled in place every epoch: each
        // update's minibatches depend on the generator alone (so a resumed run makes the same ones).
        self.indices.iter_mut().enumerate().for_each(|(i, x)| *x = i);
        'epochs: for _epoch in 0..p.epochs {
            self.indices.shuffle(&mut self.rng);
            let mut epoch_kl = 0.0;
            let mut epoch_mbs = 0;
            for mb_idx in self.indices.chunks(p.minibatch_size) {
                self.minibatch.gather(
                    mb_idx,
                    b_obs,
                    b_actions,
                    b_logprobs,
                    b_advantages,
                    fit_returns,
                    fit_values,
                );
                if p.norm_adv {
                    self.minibatch.normalize_advantages();
                }
                self.grads.fill(0.0);
                let coefs = LossCoefs {
                    clip: self.clip,
                    ..self.coefs
                };
                let parts = loss_and_grad(
                    net,
                    &mut self.ws,
                    &self.params,
                    &self.minibatch,
                    &coefs,
                    &mut self.scratch,
                    &mut self.grads,
                )?;
                // Global gradient-norm clip, then Adam; a NaN loss or gradient never reaches it.
                let diverged = |what| LearnError::NonFinite {
                    update: self.updates + 1,
                    what,
                };
                if !parts.loss.is_finite() {
                    return Err(diverged("loss"));
                }
                let grad_norm = clip_grad_norm(&mut self.grads, p.max_grad_norm as f32);
                if !grad_norm.is_finite() {
                    return Err(diverged("gradient"));
                }
                stats.grad_norm += grad_norm as f64;
                self.adam
                    .step(&mut self.params, &self.grads, self.lr_now as f32)?;
                stats.add(&parts);
                epoch_kl += parts.approx_kl;
                epoch_mbs += 1;
            }
            let epoch_kl = epoch_kl / epoch_mbs.max(1) as f64;
            // skrl's KLAdaptiveLR, stepped once per epoch on the epoch's mean KL.
            if p.kl_adaptive_lr {
                if epoch_kl > p.kl_threshold * 2.0 {
                    self.lr_now = (self.lr_now / 1.5).max(1e-6);
                } else if epoch_kl < p.kl_threshold / 2.0 {
                    self.lr_now = (self.lr_now * 1.5).min(1e-2);
                }
            }
            // CleanRL's target_kl: stop this update's epochs once the policy moved too far.
            if p.target_kl > 0.0 && epoch_kl > p.target_kl {
                break 'epochs;
            }
        }
        if !hive_common::nn::all_finite(&self.params) {
            return Err(LearnError::NonFinite {
                update: self.updates + 1,
                what: "parameters",
            });
        }
        self.updates += 1;
        let learn_s = t_learn.elapsed().as_secs_f64();

        // 4. Report: losses, diagnostics, explained variance, speed.
        let explained_variance = explained_variance(b_values, b_returns);
        let n = stats.minibatches.max(1) as f64;
        let (lag_min, lag_max, lag_sum) = self.lag;
        let (lost, stale) = ctx.feed.lost_and_stale();
        let mut scalars = vec![
            ("charts/learning_rate", self.lr_now),
            ("charts/clip_range", self.clip as f64),
            ("charts/policy_lag", lag_sum as f64 / self.n_actors as f64),
            ("charts/policy_lag_min", lag_min as f64),
            ("charts/policy_lag_max", lag_max as f64),
            ("charts/lost_batches", lost as f64),
            ("charts/stale_batches", stale as f64),
            ("charts/rejected_batches", ctx.feed.rejected() as f64),
            ("charts/actors_alive", ctx.feed.actors_alive() as f64),
            (
                "charts/SPS",
                ctx.clock.steps_per_s(self.env_steps, ctx.clock.wall_s()),
            ),
            ("losses/policy_loss", stats.pg_loss / n),
            ("losses/value_loss", stats.v_loss / n),
            ("losses/entropy", stats.entropy / n),
            ("losses/old_approx_kl", stats.old_approx_kl / n),
            ("losses/approx_kl", stats.approx_kl / n),
            ("losses/clipfrac", stats.clipfrac / n),
            ("losses/explained_variance", explained_variance),
            ("losses/grad_norm", stats.grad_norm / n),
            ("time/rollout_s", rollout_s),
            ("time/learn_s", learn_s),
        ];
        if let PolicyHead::Gaussian { .. } = net.head() {
            let ls = net.log_std(&self.params);
            scalars.push((
                "charts/action_std",
                (ls.iter().sum::<f32>() / ls.len() as f32).exp() as f64,
            ));
        }
        Ok(Update {
            trained: true,
            report: Some(scalars),
        })
    }

    /// Version `u` is the weights update `u` collects with: the next update's number.
    fn weights(&self) -> (&[f32], u64) {
        (&self.params, self.updates + 1)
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
        let run = (
            &self.streams[..],
            &self.actor_states[..],
            &self.tracker,
            self.lr_now,
        );
        Ok(checkpoint(
            self.cfg,
            &self.network,
            &self.params,
            &self.adam,
            &self.rng,
            (self.obs_norm.clone(), self.value_norm.clone()),
            run,
            self.env_steps,
            self.updates,
        ))
    }

    fn finish(self) -> Result<Learned, LearnError> {
        let (cfg, obs_stats) = (self.cfg, self.obs_norm);
        let eval = evaluate_ppo(
            cfg,
            self.net,
            &self.params,
            obs_stats.as_ref(),
            cfg.run.eval_episodes,
        )?;
        Ok(Learned {
            eval_returns: eval.returns,
            eval_lengths: eval.lengths,
            params: self.params,
            obs_stats,
            adam: Some(self.adam),
            target_params: None,
            rng: Some(self.rng),
            replay: None,
            actors: actor_parts(&self.streams, &self.actor_states),
            lr: Some(self.lr_now),
        })
    }
}

/// Every actor's part of a checkpoint: the state it sent with its newest rollout taken and the
/// learner's stream of it (see [`ActorStream`]).
pub(crate) fn actor_parts(streams: &[ActorStream], states: &[Vec<u8>]) -> Vec<ActorPart> {
    streams
        .iter()
        .zip(states)
        .enumerate()
        .map(|(a, (stream, state))| ActorPart {
            id: a as u32,
            state: state.clone(),
            stream: stream.to_bytes(),
        })
        .collect()
}

/// The learner's state after `updates` updates, as a checkpoint: weights, Adam, the shuffling
/// generator, the observation normaliser, the value targets' statistics and the reward scaler (actor 0's, which every actor of a
/// resumed run starts from).
#[allow(clippy::too_many_arguments)]
pub(crate) fn checkpoint(
    cfg: &Config,
    network: &NetworkId,
    params: &[f32],
    adam: &Adam,
    rng: &ChaCha8Rng,
    (obs_norm, value_norm): (Option<RunningMeanStd>, Option<RunningMeanStd>),
    (streams, actor_states, tracker, lr): (&[ActorStream], &[Vec<u8>], &EpisodeTracker, f64),
    env_steps: u64,
    updates: u64,
) -> Checkpoint {
    let mut c = Checkpoint::of_learner(cfg, network, params, adam, rng, env_steps, updates);
    (c.obs_norm, c.value_norm) = (obs_norm, value_norm);
    c.actors = actor_parts(streams, actor_states);
    (c.tracker, c.lr) = (Some(tracker.to_bytes()), Some(lr));
    c.reward_norm = streams[0].scaler.as_ref().map(|s| s.stats.clone());
    c
}

/// Put a checkpoint's learner state back (see [`checkpoint`]), refused unless its weights belong to
/// `network`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn restore(
    cfg: &Config,
    c: &Checkpoint,
    network: &NetworkId,
    params: &mut [f32],
    adam: &mut Adam,
    rng: &mut ChaCha8Rng,
    streams: &mut [ActorStream],
    actor_states: &mut [Vec<u8>],
) -> Result<(), LearnError> {
    c.restore_learner(&cfg.run.algo, network, params, adam, rng)
        .map_err(|e| LearnError::Checkpoint(format!("cannot resume from it: {e}")))?;
    for (a, s) in streams.iter_mut().enumerate() {
        // An actor that continues from its saved state continues its stream too; any other (a new
        // actor id, or another env count) starts new episodes, with the reward scaler's statistics.
        // (its saved envs are of the curriculum stage it was in)
        let actor_cfg = crate::curriculum::actor_config(cfg, c, a as u32)?;
        if let Some(part) = c.actor(a as u32)
            && let Some(saved) = s.resumable(part, &actor_cfg)
        {
            // Until its first rollout arrives, the actor's state is the one it continues from.
            (*s, actor_states[a]) = (saved, part.state.clone());
            continue;
        }
        if let (Some(scaler), Some(stats)) = (&mut s.scaler, &c.reward_norm) {
            scaler.stats = stats.clone();
        }
    }
    Ok(())
}

/// Deterministic evaluation of a PPO policy: argmax of the logits, or the Gaussian mean clipped to
/// the action bounds. Seeded with `seed + 100_000` so it never shares episodes with training.
pub fn evaluate_ppo(
    cfg: &Config,
    net: &ActorCritic,
    params: &[f32],
    obs_stats: Option<&RunningMeanStd>,
    episodes: usize,
) -> Result<hive_common::eval::EvalResult, LearnError> {
    let opts = EvalOptions {
        episodes,
        ..EvalOptions::final_eval(cfg)
    };
    crate::eval::evaluate_ppo_with(cfg, net, params, obs_stats, &opts, &mut |_| {})
}

/// What the learner keeps for each actor between its rollouts: with `norm_reward`, the
/// discounted-return statistics VecNormalize scales rewards by. Episode statistics are not kept here:
/// the actor's `VecEnv` counts them and every rollout carries them ([`batch_episodes`]).
pub struct ActorStream {
    num_envs: usize,
    scaler: Option<RewardScaler>,
    /// The actor process incarnation the scaler's discounted returns belong to: a restarted actor's
    /// envs start new episodes.
    incarnation: u64,
}

/// First word of an actor stream in a checkpoint. A stream written before the rollouts carried their
/// episodes began with its env count (a `u64` far below this), then the learner's running episodes.
const STREAM_TAG: u64 = u64::from_le_bytes(*b"HVstrm02");

/// The encoding of an actor stream before the rollouts carried their episodes: running returns,
/// lengths and end flags per env, the reward scaler, the incarnation.
type StreamBefore = (Vec<f64>, Vec<usize>, Vec<bool>, Option<RewardScaler>, u64);

impl ActorStream {
    pub fn new(num_envs: usize, p: &PpoConfig) -> ActorStream {
        ActorStream {
            num_envs,
            scaler: p.norm_reward.then(|| RewardScaler::new(num_envs, p.gamma)),
            incarnation: 0,
        }
    }

    /// The stream as a checkpoint keeps it: [`STREAM_TAG`], the reward scaler, the incarnation.
    fn to_bytes(&self) -> Vec<u8> {
        let mut out = Vec::new();
        hive_common::state::append(&(STREAM_TAG, &self.scaler, self.incarnation), &mut out);
        out
    }

    /// The reward scaler of a stream [`Self::to_bytes`] wrote, or of one written before the rollouts
    /// carried their episodes: its running episodes are dropped, as the actor's saved `VecEnv` holds
    /// the same ones and continues them.
    fn saved_scaler(bytes: &[u8]) -> Result<Option<RewardScaler>, StateError> {
        let into = "an actor stream";
        let (tag, _) = hive_common::state::read_prefix::<u64>(into, bytes)?;
        if tag == STREAM_TAG {
            let (_, scaler, _): (u64, Option<RewardScaler>, u64) = hive_common::state::read(into, bytes)?;
            return Ok(scaler);
        }
        let (_, _, _, scaler, _): StreamBefore = hive_common::state::read(
            "an actor stream of a checkpoint before episodes came in the rollout",
            bytes,
        )?;
        Ok(scaler)
    }

    /// The stream a checkpoint saved for this actor, if the actor itself will continue from its saved
    /// state (checked by the rule the actor loads by, [`hive_common::actor_state::ppo_state_fits`]). A
    /// resumed run's actors are incarnation 0.
    fn resumable(&self, part: &ActorPart, cfg: &Config) -> Option<ActorStream> {
        if part.state.is_empty() || !hive_common::actor_state::ppo_state_fits(cfg, part.id, &part.state) {
            return None;
        }
        let scaler = Self::saved_scaler(&part.stream).ok()?;
        let same_shape = match (&scaler, &self.scaler) {
            (Some(saved), Some(_)) => saved.returns.len() == self.num_envs,
            (None, None) => true,
            _ => false,
        };
        same_shape.then_some(ActorStream {
            num_envs: self.num_envs,
            scaler,
            incarnation: 0,
        })
    }

    /// A rollout from another incarnation of the actor (restarted after a crash): its envs began new
    /// episodes, so the killed one's discounted returns end here.
    fn follow(&mut self, incarnation: u64) {
        if incarnation != self.incarnation {
            self.incarnation = incarnation;
            if let Some(s) = &mut self.scaler {
                s.returns.fill(0.0);
            }
        }
    }
}

/// One update's batch: every actor's rollout, side by side (`at` = the actor's first row).
pub struct UpdateBatch {
    obs_dim: usize,
    a_len: usize,
    /// Of the run's element type: a pixel env's frames stay `u8`.
    pub obs: ObsVec,
    pub actions: Vec<f32>,
    pub logprobs: Vec<f32>,
    pub values: Vec<f32>,
    pub advantages: Vec<f32>,
    pub returns: Vec<f32>,
    rewards: Vec<f32>,
    truncated_values: Vec<f32>,
    /// V(observation after the rollout's last step) of each env, for the bootstrap.
    last_values: Vec<f32>,
    /// V-trace: log π(a|x) − log μ(a|x) per row, and discrete actions as indices.
    log_rhos: Vec<f32>,
    discrete: Vec<usize>,
    /// Per env of the step being scaled: whether its episode ended (norm_reward).
    done: Vec<bool>,
    finished: Vec<EpisodeStats>,
}

impl UpdateBatch {
    pub fn new(rows: usize, obs_dim: usize, obs_dtype: ObsDtype, a_len: usize) -> UpdateBatch {
        UpdateBatch {
            obs_dim,
            a_len,
            obs: ObsVec::zeros(obs_dtype, rows * obs_dim),
            actions: vec![0.0; rows * a_len],
            logprobs: vec![0.0; rows],
            values: vec![0.0; rows],
            advantages: vec![0.0; rows],
            returns: vec![0.0; rows],
            rewards: vec![0.0; rows],
            truncated_values: vec![0.0; rows],
            last_values: Vec::new(),
            log_rhos: vec![0.0; rows],
            discrete: vec![0; rows],
            done: Vec::new(),
            finished: Vec::new(),
        }
    }

    /// A rollout's columns, each checked against the run before any is read by index: `n_steps` x
    /// the actor's envs rows, the observation and action widths, the final-observation rows inside
    /// the rollout, and (categorical head) every action an integer of the action space.
    fn columns<'v>(
        &self,
        view: &RolloutView<'v>,
        stream: &ActorStream,
        head: PolicyHead,
        p: &PpoConfig,
    ) -> Result<Columns<'v>, LearnError> {
        let actor = view.header().actor_id as usize;
        let bad = |e: hive_common::shm::LayoutError| LearnError::Rollout(actor, e.to_string());
        let (k, steps) = (view.header().n_envs as usize, view.header().n_steps as usize);
        let (d, a_len, dtype) = (self.obs_dim, self.a_len, self.obs.dtype());
        if k != stream.num_envs || steps != p.n_steps {
            return Err(LearnError::Rollout(
                actor,
                format!(
                    "a rollout of {steps} steps x {k} envs, expected {} x {} (n_steps x envs per actor)",
                    p.n_steps, stream.num_envs
                ),
            ));
        }
        let n = k * steps;
        view.check_obs(dtype).map_err(bad)?;
        let c = Columns {
            k,
            steps,
            obs: view.observations(ColumnKind::Obs, dtype).map_err(bad)?,
            actions: view.f32s(ColumnKind::Actions).map_err(bad)?,
            logprobs: view.f32s(ColumnKind::LogProbs).map_err(bad)?,
            values: view.f32s(ColumnKind::Values).map_err(bad)?,
            rewards: view.f32s(ColumnKind::Rewards).map_err(bad)?,
            terminated: view.u8s(ColumnKind::Terminated).map_err(bad)?,
            truncated: view.u8s(ColumnKind::Truncated).map_err(bad)?,
            final_obs: view.observations(ColumnKind::FinalObs, dtype).map_err(bad)?,
            final_index: view.u32s(ColumnKind::FinalObsIndex).map_err(bad)?,
            bootstrap: view.observations(ColumnKind::BootstrapObs, dtype).map_err(bad)?,
        };
        for (column, got, want) in [
            ("Obs", c.obs.len(), n * d),
            ("Actions", c.actions.len(), n * a_len),
            ("LogProbs", c.logprobs.len(), n),
            ("Values", c.values.len(), n),
            ("Rewards", c.rewards.len(), n),
            ("Terminated", c.terminated.len(), n),
            ("Truncated", c.truncated.len(), n),
            ("BootstrapObs", c.bootstrap.len(), k * d),
            ("FinalObs", c.final_obs.len(), c.final_index.len() * d),
        ] {
            if got != want {
                return Err(LearnError::Rollout(
                    actor,
                    format!("column {column} holds {got} values, expected {want} ({steps} steps x {k} envs)"),
                ));
            }
        }
        if let Some(&i) = c.final_index.iter().find(|&&i| i as usize >= n) {
            return Err(LearnError::Rollout(
                actor,
                format!("column FinalObsIndex names row {i}, expected a row below {n}"),
            ));
        }
        if let PolicyHead::Categorical { actions: num } = head
            && let Some(x) = c
                .actions
                .iter()
                .find(|&&x| !(x >= 0.0 && x < num as f32 && x.fract() == 0.0))
        {
            return Err(LearnError::Rollout(
                actor,
                format!("column Actions holds action {x}, expected an integer in 0..{num}"),
            ));
        }
        Ok(c)
    }

    /// Rows `out` of the training rewards: the rollout's raw rewards times the constant reward_scale,
    /// then (norm_reward) divided by the running std of the stream's discounted return.
    fn train_rewards(
        &mut self,
        c: &Columns<'_>,
        stream: &mut ActorStream,
        out: std::ops::Range<usize>,
        p: &PpoConfig,
    ) {
        let k = c.k;
        self.done.resize(k, false);
        for t in 0..c.steps {
            let step = out.start + t * k..out.start + (t + 1) * k;
            for (r, &x) in self.rewards[step.clone()]
                .iter_mut()
                .zip(&c.rewards[t * k..(t + 1) * k])
            {
                *r = x * p.reward_scale as f32;
            }
            if let Some(scaler) = &mut stream.scaler {
                for (e, d) in self.done.iter_mut().enumerate() {
                    *d = c.terminated[t * k + e] != 0 || c.truncated[t * k + e] != 0;
                }
                scaler.scale(&mut self.rewards[step], &self.done);
            }
        }
    }

    /// A rollout dropped as stale: checked as [`Self::ingest`] checks, its rewards folded into the
    /// stream's reward normaliser (so the discounted returns it follows have no hole) and its
    /// episodes returned; nothing of it enters the batch. The batch's reward rows past the update's
    /// (a spare rollout's worth) are the scratch its rewards are scaled in.
    pub fn account(
        &mut self,
        view: &RolloutView<'_>,
        stream: &mut ActorStream,
        head: PolicyHead,
        p: &PpoConfig,
    ) -> Result<&[EpisodeStats], LearnError> {
        let c = self.columns(view, stream, head, p)?;
        self.finished.clear();
        batch_episodes(view, &mut self.finished)?;
        stream.follow(view.header().incarnation);
        let n = c.k * c.steps;
        let spare = self.values.len();
        if self.rewards.len() < spare + n {
            self.rewards.resize(spare + n, 0.0);
        }
        self.train_rewards(&c, stream, spare..spare + n, p);
        Ok(&self.finished)
    }

    /// Copy one actor's rollout into rows `at..`, turn its raw rewards into training rewards, value its
    /// truncated episodes' final observations and its bootstrap observations with `params`, and run
    /// GAE — or, with `vtrace`, value every observation with `params` and run V-trace. Returns the
    /// episodes that finished in it (as it carries them).
    #[allow(clippy::too_many_arguments)]
    pub fn ingest(
        &mut self,
        at: usize,
        view: &RolloutView<'_>,
        stream: &mut ActorStream,
        (net, params, value_norm): (&ActorCritic, &[f32], Option<&RunningMeanStd>),
        ws: &mut ActorCriticWorkspace,
        p: &PpoConfig,
    ) -> Result<&[EpisodeStats], LearnError> {
        let actor = view.header().actor_id as usize;
        let c = self.columns(view, stream, net.head(), p)?;
        let (k, d, a_len) = (c.k, self.obs_dim, self.a_len);
        let n = k * c.steps;
        if at + n > self.values.len() {
            return Err(LearnError::Rollout(
                actor,
                format!(
                    "a rollout of {n} rows at row {at} of a batch of {}",
                    self.values.len()
                ),
            ));
        }
        let Columns {
            obs,
            actions,
            logprobs,
            values,
            terminated,
            truncated,
            final_obs,
            final_index,
            bootstrap,
            ..
        } = c;
        stream.follow(view.header().incarnation);
        let rows = at..at + n;
        // The one copy of the rollout on the learner side: the batch holds every actor's rows at once,
        // so each shared-memory sample (and its actor's credit) is released right after ingest, and the
        // epochs' shuffled minibatches read across actors.
        self.obs.copy_at(at * d, obs);
        self.actions[at * a_len..(at + n) * a_len].copy_from_slice(actions);
        self.logprobs[rows.clone()].copy_from_slice(logprobs);
        self.values[rows.clone()].copy_from_slice(values);

        self.finished.clear();
        batch_episodes(view, &mut self.finished)?;
        // Rewards as trained on: the constant reward_scale, then (norm_reward) division by the running
        // std of the discounted return.
        self.train_rewards(&c, stream, rows.clone(), p);

        // Truncated episodes bootstrap from V(true final observation); the rollout bootstraps from
        // V(observation after its last step).
        self.truncated_values[rows.clone()].fill(0.0);
        if !final_index.is_empty() {
            let (_, v) = forward(ws, net, params, final_obs, final_index.len())?;
            for (&i, &v) in final_index.iter().zip(v) {
                self.truncated_values[at + i as usize] = v;
            }
        }
        if p.vtrace {
            // The rollout's policy μ may be older than `params` (π): V-trace needs π's log-probabilities
            // of the actions taken and the current V of every observation (which replaces the actor's).
            let (out, v) = forward(ws, net, params, obs, n)?;
            self.values[rows.clone()].copy_from_slice(v);
            let log_rhos = &mut self.log_rhos[rows.clone()];
            match net.head() {
                PolicyHead::Categorical { actions: num } => {
                    let discrete = &mut self.discrete[rows.clone()];
                    for (d, &a) in discrete.iter_mut().zip(actions) {
                        *d = a as usize;
                    }
                    categorical::log_prob(out, num, discrete, log_rhos)?;
                }
                PolicyHead::Gaussian { .. } => {
                    gaussian::log_prob(out, net.log_std(params), actions, log_rhos)?
                }
            }
            for (l, &mu) in log_rhos.iter_mut().zip(&self.logprobs[rows.clone()]) {
                *l -= mu;
            }
        }
        let (_, last_values) = forward(ws, net, params, bootstrap, k)?;
        self.last_values.clear();
        self.last_values.extend_from_slice(last_values);
        // norm_value: the network predicts values in the targets' standardised units; GAE (and
        // V-trace) work on returns, so every value goes back to them first.
        if let Some(s) = value_norm {
            s.denormalize(&mut self.values[rows.clone()], VALUE_CLIP);
            s.denormalize(&mut self.truncated_values[rows.clone()], VALUE_CLIP);
            s.denormalize(&mut self.last_values, VALUE_CLIP);
        }
        let input = GaeInput {
            num_envs: k,
            rewards: &self.rewards[rows.clone()],
            values: &self.values[rows.clone()],
            terminated,
            truncated,
            truncated_values: &self.truncated_values[rows.clone()],
            last_values: &self.last_values,
            gamma: p.gamma as f32,
            lambda: p.gae_lambda as f32,
        };
        if p.vtrace {
            vtrace(
                &input,
                &self.log_rhos[rows.clone()],
                p.vtrace_rho_bar as f32,
                p.vtrace_c_bar as f32,
                &mut self.advantages[rows.clone()],
                &mut self.returns[rows],
            );
        } else {
            gae(
                &input,
                &mut self.advantages[rows.clone()],
                &mut self.returns[rows],
            );
        }
        Ok(&self.finished)
    }
}

/// The columns of one rollout, checked against the run ([`UpdateBatch::columns`]).
struct Columns<'v> {
    k: usize,
    steps: usize,
    obs: Obs<'v>,
    actions: &'v [f32],
    logprobs: &'v [f32],
    values: &'v [f32],
    rewards: &'v [f32],
    terminated: &'v [u8],
    truncated: &'v [u8],
    final_obs: Obs<'v>,
    final_index: &'v [u32],
    bootstrap: Obs<'v>,
}

/// skrl's `RunningStandardScaler` clip: standardised values stay within ±5.
const VALUE_CLIP: f64 = 5.0;

/// One minibatch gathered out of the update's batch.
pub struct Minibatch {
    pub m: usize,
    pub obs_dim: usize,
    pub a_len: usize,
    /// Of the run's element type, as the batch.
    pub obs: ObsVec,
    /// Actions as stored (a discrete index as `f32`), and discrete ones as indices.
    pub actions: Vec<f32>,
    pub discrete: Vec<usize>,
    pub old_logp: Vec<f32>,
    pub advantages: Vec<f32>,
    pub returns: Vec<f32>,
    pub old_values: Vec<f32>,
}

impl Minibatch {
    pub fn with_capacity(m: usize, obs_dim: usize, obs_dtype: ObsDtype, a_len: usize) -> Minibatch {
        Minibatch {
            m: 0,
            obs_dim,
            a_len,
            obs: ObsVec::with_capacity(obs_dtype, m * obs_dim),
            actions: Vec::with_capacity(m * a_len),
            discrete: Vec::with_capacity(m),
            old_logp: Vec::with_capacity(m),
            advantages: Vec::with_capacity(m),
            returns: Vec::with_capacity(m),
            old_values: Vec::with_capacity(m),
        }
    }

    /// Copy rows `idx` of the batch arrays.
    #[allow(clippy::too_many_arguments)]
    pub fn gather(
        &mut self,
        idx: &[usize],
        obs: Obs<'_>,
        actions: &[f32],
        logp: &[f32],
        adv: &[f32],
        ret: &[f32],
        values: &[f32],
    ) {
        let (d, a) = (self.obs_dim, self.a_len);
        self.m = idx.len();
        self.obs.clear();
        self.actions.clear();
        self.discrete.clear();
        self.old_logp.clear();
        self.advantages.clear();
        self.returns.clear();
        self.old_values.clear();
        for &i in idx {
            self.obs.extend_from(obs.slice(i * d..(i + 1) * d));
            self.actions.extend_from_slice(&actions[i * a..(i + 1) * a]);
            self.discrete.push(actions[i * a] as usize);
            self.old_logp.push(logp[i]);
            self.advantages.push(adv[i]);
            self.returns.push(ret[i]);
            self.old_values.push(values[i]);
        }
    }

    /// Advantage normalisation per minibatch, as CleanRL and SB3: torch's unbiased std, + 1e-8.
    pub fn normalize_advantages(&mut self) {
        let m = self.m;
        if m < 2 {
            return;
        }
        let mean = self.advantages.iter().sum::<f32>() / m as f32;
        let var = self.advantages.iter().map(|x| (x - mean).powi(2)).sum::<f32>() / (m - 1) as f32;
        let std = var.sqrt();
        for x in &mut self.advantages {
            *x = (*x - mean) / (std + 1e-8);
        }
    }
}

/// The coefficients of PPO's loss.
#[derive(Debug, Clone, Copy)]
pub struct LossCoefs {
    pub clip: f32,
    pub ent_coef: f32,
    pub vf_coef: f32,
    pub clip_vloss: bool,
    pub vf_clip: f32,
}

/// Buffers the loss reuses between minibatches.
pub struct LossScratch {
    logp: Vec<f32>,
    entropy: Vec<f32>,
    d_logp: Vec<f32>,
    d_entropy: Vec<f32>,
    d_head: Vec<f32>,
    d_values: Vec<f32>,
}

impl LossScratch {
    pub fn new(net: &ActorCritic, m: usize) -> LossScratch {
        LossScratch {
            logp: vec![0.0; m],
            entropy: vec![0.0; m],
            d_logp: vec![0.0; m],
            d_entropy: vec![0.0; m],
            d_head: vec![0.0; m * net.head().size()],
            d_values: vec![0.0; m],
        }
    }
}

/// One minibatch's loss terms (means over its samples) and diagnostics.
#[derive(Debug, Clone, Copy, Default)]
pub struct LossParts {
    /// pg_loss - ent_coef * entropy + vf_coef * v_loss: what the gradient is of.
    pub loss: f64,
    pub pg_loss: f64,
    pub v_loss: f64,
    pub entropy: f64,
    pub old_approx_kl: f64,
    pub approx_kl: f64,
    pub clipfrac: f64,
}

/// PPO's loss on one minibatch, and its gradient added into `grads` (log-std included).
///
/// loss = mean(max(-A r, -A clip(r, 1-e, 1+e))) - ent_coef mean(H) + vf_coef mean(0.5 (V - R)^2),
/// r = exp(log pi(a|s) - log pi_old(a|s)); with clip_vloss the value term is
/// 0.5 max((V - R)^2, (V_old + clip(V - V_old, -c, c) - R)^2).
pub fn loss_and_grad(
    net: &ActorCritic,
    ws: &mut ActorCriticWorkspace,
    params: &[f32],
    mb: &Minibatch,
    k: &LossCoefs,
    s: &mut LossScratch,
    grads: &mut [f32],
) -> Result<LossParts, LearnError> {
    let m = mb.m;
    let head = net.head();
    let w = head.size();
    let (out, values) = forward(ws, net, params, mb.obs.as_obs(), m)?;
    let log_std = net.log_std(params);
    // New log-probabilities and entropies under the current parameters.
    match head {
        PolicyHead::Categorical { actions: n } => {
            categorical::log_prob(out, n, &mb.discrete, &mut s.logp[..m])?;
            categorical::entropy(out, n, &mut s.entropy[..m])?;
        }
        PolicyHead::Gaussian { .. } => {
            gaussian::log_prob(out, log_std, &mb.actions, &mut s.logp[..m])?;
            s.entropy[..m].fill(gaussian::entropy(log_std));
        }
    }
    let mut parts = LossParts::default();
    let inv_m = 1.0 / m as f32;
    // `j` indexes nine parallel arrays: a range reads better than a nine-way zip.
    #[allow(clippy::needless_range_loop)]
    for j in 0..m {
        // Ratio and the clipped surrogate.
        let log_ratio = s.logp[j] - mb.old_logp[j];
        let ratio = log_ratio.exp();
        let adv = mb.advantages[j];
        let pg1 = -adv * ratio;
        let pg2 = -adv * ratio.clamp(1.0 - k.clip, 1.0 + k.clip);
        parts.pg_loss += pg1.max(pg2) as f64;
        // d/d(new log-prob) = d/d(ratio) * ratio, through the unclipped branch only.
        s.d_logp[j] = if pg1 >= pg2 { pg1 * inv_m } else { 0.0 };
        // Entropy bonus.
        s.d_entropy[j] = -k.ent_coef * inv_m;
        parts.entropy += s.entropy[j] as f64;
        // Diagnostics: both KL estimators (http://joschu.net/blog/kl-approx.html), clip fraction.
        parts.old_approx_kl += -log_ratio as f64;
        parts.approx_kl += ((ratio - 1.0) - log_ratio) as f64;
        parts.clipfrac += f64::from(u8::from((ratio - 1.0).abs() > k.clip));
        // Value loss.
        let (v, ret, old_v) = (values[j], mb.returns[j], mb.old_values[j]);
        if k.clip_vloss {
            let v_clipped = old_v + (v - old_v).clamp(-k.vf_clip, k.vf_clip);
            let (l1, l2) = ((v - ret).powi(2), (v_clipped - ret).powi(2));
            parts.v_loss += 0.5 * l1.max(l2) as f64;
            s.d_values[j] = if l1 >= l2 {
                k.vf_coef * (v - ret) * inv_m
            } else if (v - old_v).abs() < k.vf_clip {
                k.vf_coef * (v_clipped - ret) * inv_m
            } else {
                0.0
            };
        } else {
            parts.v_loss += 0.5 * ((v - ret).powi(2)) as f64;
            s.d_values[j] = k.vf_coef * (v - ret) * inv_m;
        }
    }
    let n = m as f64;
    for x in [
        &mut parts.pg_loss,
        &mut parts.v_loss,
        &mut parts.entropy,
        &mut parts.old_approx_kl,
        &mut parts.approx_kl,
        &mut parts.clipfrac,
    ] {
        *x /= n;
    }
    parts.loss = parts.pg_loss - k.ent_coef as f64 * parts.entropy + k.vf_coef as f64 * parts.v_loss;

    // d(loss)/d(logits or means, log-std) through the distribution, then through the network.
    let d_head = &mut s.d_head[..m * w];
    d_head.fill(0.0);
    let ls = net.log_std_params();
    match head {
        PolicyHead::Categorical { actions: n } => {
            categorical::log_prob_backward(out, n, &mb.discrete, &s.d_logp[..m], d_head)?;
            categorical::entropy_backward(out, n, &s.d_entropy[..m], d_head)?;
        }
        PolicyHead::Gaussian { .. } => {
            let d_log_std = &mut grads[ls];
            gaussian::log_prob_backward(out, log_std, &mb.actions, &s.d_logp[..m], d_head, d_log_std)?;
            gaussian::entropy_backward(log_std, -k.ent_coef, d_log_std)?;
        }
    }
    ws.backward(net, params, &s.d_head[..m * w], &s.d_values[..m], grads)?;
    Ok(parts)
}

/// Sums over one update's minibatches, for the report.
#[derive(Default)]
struct LossStats {
    pg_loss: f64,
    v_loss: f64,
    entropy: f64,
    old_approx_kl: f64,
    approx_kl: f64,
    clipfrac: f64,
    grad_norm: f64,
    minibatches: usize,
}

impl LossStats {
    fn add(&mut self, p: &LossParts) {
        self.pg_loss += p.pg_loss;
        self.v_loss += p.v_loss;
        self.entropy += p.entropy;
        self.old_approx_kl += p.old_approx_kl;
        self.approx_kl += p.approx_kl;
        self.clipfrac += p.clipfrac;
        self.minibatches += 1;
    }
}

/// 1 - Var(returns - values) / Var(returns): how much of the return the value function explains.
pub fn explained_variance(values: &[f32], returns: &[f32]) -> f64 {
    let n = returns.len() as f64;
    let mean = |xs: &mut dyn Iterator<Item = f64>| xs.sum::<f64>() / n;
    let mr = mean(&mut returns.iter().map(|&x| x as f64));
    let var_r = mean(&mut returns.iter().map(|&x| (x as f64 - mr).powi(2)));
    let md = mean(&mut returns.iter().zip(values).map(|(&r, &v)| (r - v) as f64));
    let var_d = mean(
        &mut returns
            .iter()
            .zip(values)
            .map(|(&r, &v)| ((r - v) as f64 - md).powi(2)),
    );
    if var_r == 0.0 {
        f64::NAN
    } else {
        1.0 - var_d / var_r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hive_common::nn::Activation;

    /// A tiny minibatch whose ratios sit on both sides of the clip range, away from its kinks.
    fn minibatch(net: &ActorCritic, params: &[f32], m: usize) -> Minibatch {
        let d = net.obs_size();
        let a_len = net.head().action_len();
        let mut mb = Minibatch::with_capacity(m, d, ObsDtype::F32, a_len);
        mb.m = m;
        mb.obs = ObsVec::F32((0..m * d).map(|i| ((i * 37 % 11) as f32 - 5.0) * 0.3).collect());
        mb.actions = (0..m * a_len)
            .map(|i| match net.head() {
                PolicyHead::Categorical { actions } => (i % actions) as f32,
                PolicyHead::Gaussian { .. } => ((i * 13 % 7) as f32 - 3.0) * 0.4,
            })
            .collect();
        mb.discrete = (0..m).map(|j| mb.actions[j * a_len] as usize).collect();
        mb.advantages = (0..m)
            .map(|j| if j % 2 == 0 { 1.3 } else { -0.7 } * (1.0 + j as f32 * 0.1))
            .collect();
        mb.returns = (0..m).map(|j| j as f32 * 0.5 - 1.0).collect();
        // Old log-probs: the current ones shifted by offsets away from ln(0.8) and ln(1.2).
        let mut ws = ActorCriticWorkspace::new(net);
        let (out, values) = forward(&mut ws, net, params, mb.obs.as_obs(), m).unwrap();
        let mut logp = vec![0.0; m];
        match net.head() {
            PolicyHead::Categorical { actions } => {
                categorical::log_prob(out, actions, &mb.discrete, &mut logp).unwrap()
            }
            PolicyHead::Gaussian { .. } => {
                gaussian::log_prob(out, net.log_std(params), &mb.actions, &mut logp).unwrap()
            }
        }
        let offsets = [0.0, 0.5, -0.5, 0.1, -0.1, 0.3, -0.4, 0.05];
        mb.old_logp = (0..m).map(|j| logp[j] - offsets[j % offsets.len()]).collect();
        let v_offsets = [0.05, 0.6, -0.6, -0.1];
        mb.old_values = (0..m)
            .map(|j| values[j] - v_offsets[j % v_offsets.len()])
            .collect();
        mb
    }

    fn check_gradient(head: PolicyHead, shared: bool, clip_vloss: bool) {
        let net = ActorCritic::mlp(3, &[5], Activation::Tanh, head, shared).unwrap();
        let mut params = net.init(7);
        // Move off the tiny-policy-output init so every term has a sizeable gradient.
        for (i, p) in params.iter_mut().enumerate() {
            *p += ((i * 7919 % 101) as f32 / 101.0 - 0.5) * 0.6;
        }
        let mb = minibatch(&net, &params, 8);
        let k = LossCoefs {
            clip: 0.2,
            ent_coef: 0.05,
            vf_coef: 0.5,
            clip_vloss,
            vf_clip: 0.2,
        };
        let mut ws = ActorCriticWorkspace::new(&net);
        let mut s = LossScratch::new(&net, 8);
        let mut grads = vec![0.0; params.len()];
        loss_and_grad(&net, &mut ws, &params, &mb, &k, &mut s, &mut grads).unwrap();
        let mut scratch_grads = vec![0.0; params.len()];
        let mut loss_at = |p: &[f32]| {
            loss_and_grad(&net, &mut ws, p, &mb, &k, &mut s, &mut scratch_grads)
                .unwrap()
                .loss
        };
        let h = 1e-3f32;
        let mut worst = 0.0f64;
        for i in 0..params.len() {
            let mut p = params.clone();
            p[i] += h;
            let up = loss_at(&p);
            p[i] -= 2.0 * h;
            let down = loss_at(&p);
            let fd = (up - down) / (2.0 * h as f64);
            let err = (fd - grads[i] as f64).abs() / (1e-2 + fd.abs().max(grads[i].abs() as f64));
            worst = worst.max(err);
            assert!(
                err < 2e-2,
                "param {i}: analytic {} vs finite difference {fd}",
                grads[i]
            );
        }
        assert!(
            grads.iter().any(|g| g.abs() > 1e-3),
            "gradient is not trivially zero"
        );
        eprintln!("worst relative error {worst:.2e}");
    }

    #[test]
    fn categorical_loss_gradient_matches_finite_differences() {
        check_gradient(PolicyHead::Categorical { actions: 3 }, false, false);
        check_gradient(PolicyHead::Categorical { actions: 3 }, true, true);
    }

    #[test]
    fn gaussian_loss_gradient_matches_finite_differences() {
        check_gradient(PolicyHead::Gaussian { dims: 2 }, false, true);
        check_gradient(PolicyHead::Gaussian { dims: 2 }, true, false);
    }

    /// A pixel run keeps its frames as u8 in the batch and its minibatches (no f32 copy), takes values
    /// from the u8 input path equal to the f32 one on the scaled frames, and refuses a rollout of the
    /// other element type.
    #[test]
    fn u8_rollouts_stay_u8_in_the_batch_and_other_dtypes_are_refused() {
        use hive_common::shm::{ObsFormat, OwnedRollout, RolloutLayout};
        let (steps, k, d) = (4, 2, 6);
        let net = ActorCritic::mlp(
            d,
            &[5],
            Activation::Relu,
            PolicyHead::Categorical { actions: 2 },
            true,
        )
        .unwrap();
        let params = net.init(3);
        let mut ws = ActorCriticWorkspace::new(&net);
        let p = PpoConfig {
            n_steps: steps,
            ..PpoConfig::default()
        };
        let rollout = |dtype| {
            let layout = RolloutLayout::ppo(steps, k, ObsFormat { len: d, dtype }, 1);
            let mut r = OwnedRollout::new(&layout);
            {
                let mut w = r.writer(&layout);
                match dtype {
                    hive_common::shm::DType::U8 => {
                        let c = w.ppo_mut_of::<u8>();
                        c.obs
                            .iter_mut()
                            .enumerate()
                            .for_each(|(i, o)| *o = (i * 37 % 256) as u8);
                        c.bootstrap_obs.fill(200);
                    }
                    _ => {
                        let c = w.ppo_mut();
                        c.obs
                            .iter_mut()
                            .enumerate()
                            .for_each(|(i, o)| *o = (i * 37 % 256) as f32 / 255.0);
                        c.bootstrap_obs.fill(200.0 / 255.0);
                    }
                }
            }
            r
        };
        let (pixels, vectors) = (
            rollout(hive_common::shm::DType::U8),
            rollout(hive_common::shm::DType::F32),
        );
        let ingest = |batch: &mut UpdateBatch, r: &OwnedRollout, ws: &mut ActorCriticWorkspace| {
            let mut stream = ActorStream::new(k, &p);
            batch
                .ingest(0, &r.view().unwrap(), &mut stream, (&net, &params, None), ws, &p)
                .map(|_| ())
        };
        let mut u8_batch = UpdateBatch::new(steps * k, d, ObsDtype::U8, 1);
        ingest(&mut u8_batch, &pixels, &mut ws).unwrap();
        assert!(matches!(&u8_batch.obs, ObsVec::U8(o) if o.len() == steps * k * d));
        let mut f32_batch = UpdateBatch::new(steps * k, d, ObsDtype::F32, 1);
        ingest(&mut f32_batch, &vectors, &mut ws).unwrap();
        // The same GAE from frames and from their scaled values: the u8 path is the f32 one on x / 255.
        assert_eq!(u8_batch.returns, f32_batch.returns);
        let mut mb = Minibatch::with_capacity(3, d, ObsDtype::U8, 1);
        let acts = vec![0.0; steps * k];
        let rows = vec![0.0; steps * k];
        mb.gather(
            &[5, 0, 2],
            u8_batch.obs.as_obs(),
            &acts,
            &rows,
            &rows,
            &rows,
            &rows,
        );
        assert!(matches!(&mb.obs, ObsVec::U8(o) if o.len() == 3 * d));
        for (batch, other) in [(&mut f32_batch, &pixels), (&mut u8_batch, &vectors)] {
            match ingest(batch, other, &mut ws) {
                Err(LearnError::Rollout(_, why)) => assert!(why.contains("column Obs is"), "{why}"),
                other => panic!("a rollout of the other dtype was taken: {other:?}"),
            }
        }
    }

    /// A checkpoint's actor stream gives back its reward scaler, whether this version wrote it or one
    /// from before the rollouts carried their episodes (whose running episodes the actor's own saved
    /// envs hold); a damaged one is refused, not decoded into something else.
    #[test]
    fn a_stream_written_before_episodes_came_in_the_rollout_still_gives_its_reward_scaler() {
        let p = PpoConfig {
            norm_reward: true,
            ..PpoConfig::default()
        };
        let mut stream = ActorStream::new(3, &p);
        let scaler = stream.scaler.as_mut().unwrap();
        scaler.returns = vec![1.5, -2.0, 0.25];
        scaler.stats.update(&[0.5, 3.0]);
        let mut before = Vec::new();
        let old: StreamBefore = (vec![4.0; 3], vec![4; 3], vec![false; 3], stream.scaler.clone(), 2);
        hive_common::state::append(&old, &mut before);
        let want = stream.scaler.as_ref().unwrap();
        for bytes in [stream.to_bytes(), before.clone()] {
            let got = ActorStream::saved_scaler(&bytes).unwrap().unwrap();
            assert_eq!((&got.returns, &got.stats), (&want.returns, &want.stats));
        }
        assert!(ActorStream::saved_scaler(&before[..before.len() - 1]).is_err());
        assert!(ActorStream::saved_scaler(&[]).is_err());
        let without = ActorStream::new(3, &PpoConfig::default()).to_bytes();
        assert!(ActorStream::saved_scaler(&without).unwrap().is_none());
    }

    /// The learner's ingest takes a rollout's episodes as the actor recorded them, and refuses a rollout
    /// from another process whose record is forged, naming the record.
    #[test]
    fn a_rollout_with_a_forged_episode_record_is_refused_naming_the_record() {
        use hive_common::shm::{DType, EpisodeRecord, ObsFormat, OwnedRollout, RolloutLayout};
        let (steps, k, d) = (3, 2, 4);
        let net = ActorCritic::mlp(
            d,
            &[5],
            Activation::Tanh,
            PolicyHead::Categorical { actions: 2 },
            false,
        )
        .unwrap();
        let p = PpoConfig {
            n_steps: steps,
            ..PpoConfig::default()
        };
        let params = net.init(1);
        let mut ws = ActorCriticWorkspace::new(&net);
        let obs = ObsFormat {
            len: d,
            dtype: DType::F32,
        };
        let layout = RolloutLayout::ppo(steps, k, obs, 1).with_episodes();
        let carrying = |records: &[EpisodeRecord]| {
            let mut r = OwnedRollout::new(&layout);
            let mut w = r.writer(&layout);
            w.ppo_mut().terminated[3] = 1;
            for e in records {
                w.push_episode(e).unwrap();
            }
            r
        };
        let ended = EpisodeRecord {
            row: 3,
            ret: 12.0,
            len: 12,
            success: None,
        };
        let mut batch = UpdateBatch::new(steps * k, d, ObsDtype::F32, 1);
        let mut ingest = |r: &OwnedRollout| {
            let mut stream = ActorStream::new(k, &p);
            let view = r.view().unwrap();
            batch
                .ingest(0, &view, &mut stream, (&net, &params, None), &mut ws, &p)
                .map(|e| e.to_vec())
        };
        assert_eq!(
            ingest(&carrying(&[ended])).unwrap(),
            vec![EpisodeStats { ret: 12.0, len: 12 }]
        );
        assert!(ingest(&carrying(&[])).unwrap().is_empty());
        for (records, why) in [
            (
                vec![EpisodeRecord { row: 1, ..ended }],
                "episode record 0: its row 1 ends no episode",
            ),
            (
                vec![ended, EpisodeRecord { row: 4, ..ended }],
                "episode record 1: its row 4 ends no episode",
            ),
            (
                vec![EpisodeRecord {
                    success: Some(true),
                    ret: f64::INFINITY,
                    ..ended
                }],
                "episode record 0: its return is not finite",
            ),
        ] {
            match ingest(&carrying(&records)) {
                Err(LearnError::Rollout(0, m)) => assert!(m.contains(why), "{m}"),
                other => panic!("{records:?} was taken: {other:?}"),
            }
        }
    }

    /// Every column of a rollout is checked against the run before the learner reads it by index: a
    /// rollout of another n_steps, a column shorter than n_steps x envs (a forged row count), a final
    /// observation for a row outside the rollout, a discrete action outside the action space, are each
    /// refused naming the column, expected against found, and nothing panics.
    #[test]
    fn a_rollout_whose_columns_do_not_fit_the_run_is_refused_naming_the_column() {
        use hive_common::shm::{DType, ObsFormat, OwnedRollout, RolloutLayout};
        let (steps, k, d) = (3, 2, 4);
        let net = ActorCritic::mlp(
            d,
            &[5],
            Activation::Tanh,
            PolicyHead::Categorical { actions: 2 },
            false,
        )
        .unwrap();
        let p = PpoConfig {
            n_steps: steps,
            ..PpoConfig::default()
        };
        let params = net.init(1);
        let mut ws = ActorCriticWorkspace::new(&net);
        let obs = ObsFormat {
            len: d,
            dtype: DType::F32,
        };
        let rollout = |steps: usize| OwnedRollout::new(&RolloutLayout::ppo(steps, k, obs, 1));
        let mut batch = UpdateBatch::new(2 * steps * k, d, ObsDtype::F32, 1);
        let mut ingest = |r: &OwnedRollout| {
            let mut stream = ActorStream::new(k, &p);
            let view = r.view().unwrap();
            batch
                .ingest(0, &view, &mut stream, (&net, &params, None), &mut ws, &p)
                .map(|_| ())
        };
        ingest(&rollout(steps)).unwrap();
        let rows = |kind: ColumnKind, rows: u32| {
            let mut r = rollout(steps);
            let h = r.header_mut();
            let i = (0..h.n_columns as usize)
                .find(|&i| h.columns[i].kind == kind as u32)
                .unwrap();
            h.columns[i].rows = rows;
            r
        };
        let forged_action = |x: f32| {
            let layout = RolloutLayout::ppo(steps, k, obs, 1);
            let mut r = OwnedRollout::new(&layout);
            r.writer(&layout).ppo_mut().actions[4] = x;
            r
        };
        let final_at = |row: u32| {
            let layout = RolloutLayout::ppo(steps, k, obs, 1);
            let mut r = OwnedRollout::new(&layout);
            let mut w = r.writer(&layout);
            w.ppo_mut().final_obs_index[0] = row;
            w.set_rows(ColumnKind::FinalObs, 1);
            w.set_rows(ColumnKind::FinalObsIndex, 1);
            r
        };
        for (r, why) in [
            (rollout(steps - 1), "2 steps x 2 envs, expected 3 x 2"),
            (rollout(steps + 1), "4 steps x 2 envs, expected 3 x 2"),
            (
                rows(ColumnKind::LogProbs, 5),
                "column LogProbs holds 5 values, expected 6",
            ),
            (
                rows(ColumnKind::Values, 0),
                "column Values holds 0 values, expected 6",
            ),
            (
                rows(ColumnKind::Rewards, 1),
                "column Rewards holds 1 values, expected 6",
            ),
            (
                rows(ColumnKind::Terminated, 2),
                "column Terminated holds 2 values, expected 6",
            ),
            (
                rows(ColumnKind::Truncated, 3),
                "column Truncated holds 3 values, expected 6",
            ),
            (
                rows(ColumnKind::BootstrapObs, 1),
                "column BootstrapObs holds 4 values, expected 8",
            ),
            (
                rows(ColumnKind::FinalObsIndex, 1),
                "column FinalObs holds 0 values, expected 4",
            ),
            (
                final_at(6),
                "column FinalObsIndex names row 6, expected a row below 6",
            ),
            (forged_action(2.0), "action 2, expected an integer in 0..2"),
            (forged_action(-1.0), "action -1, expected an integer in 0..2"),
            (forged_action(0.5), "action 0.5, expected an integer in 0..2"),
        ] {
            match ingest(&r) {
                Err(LearnError::Rollout(0, m)) => assert!(m.contains(why), "{m}"),
                other => panic!("taken ({why}): {other:?}"),
            }
        }
    }

    /// Weights gone NaN (or a NaN anywhere in the learner's own numbers) stop the update before Adam
    /// steps, naming the update and what went non-finite, so the driver neither publishes nor
    /// checkpoints them.
    #[test]
    fn a_non_finite_loss_stops_the_update_naming_it() {
        use crate::algorithm::{Clock, FeedStats};
        use hive_common::shm::{DType, ObsFormat, OwnedRollout, RolloutLayout};
        struct NoFeed;
        impl FeedStats for NoFeed {
            fn lost_and_stale(&self) -> (u64, u64) {
                (0, 0)
            }
            fn rejected(&self) -> u64 {
                0
            }
            fn actors_alive(&self) -> usize {
                1
            }
        }
        let mut cfg = Config::defaults();
        (cfg.run.num_envs, cfg.ppo.n_steps, cfg.ppo.minibatch_size) = (2, 4, 4);
        let net = network(&cfg).unwrap();
        let mut ppo = Ppo::new(&cfg, &net, 1, None).unwrap();
        let obs = ObsFormat {
            len: net.obs_size(),
            dtype: DType::F32,
        };
        let layout = RolloutLayout::ppo(4, 2, obs, 1);
        let r = OwnedRollout::new(&layout);
        ppo.params[0] = f32::NAN;
        ppo.next_collection().unwrap();
        ppo.ingest(0, &r.view().unwrap()).unwrap();
        let clock = Clock::start(0);
        let ctx = Context {
            collect_s: 0.0,
            clock: &clock,
            feed: &NoFeed,
        };
        match ppo.update(&ctx) {
            Err(e @ LearnError::NonFinite { update: 1, .. }) => {
                assert!(e.to_string().contains("update 1: the learner's loss"), "{e}")
            }
            Err(e) => panic!("another error: {e}"),
            Ok(_) => panic!("a NaN loss was trained on"),
        }
        assert_eq!(ppo.updates, 0, "no update counted");
    }

    /// A rollout dropped as stale moves its stream's reward normaliser exactly as training on it
    /// would, and gives its episodes, so the run's statistics do not depend on which rollouts were
    /// trained on; a forged one is refused as ingest refuses it.
    #[test]
    fn a_dropped_rollout_moves_the_reward_normaliser_and_gives_its_episodes() {
        use hive_common::shm::{DType, EpisodeRecord, ObsFormat, OwnedRollout, RolloutLayout};
        let (steps, k, d) = (3, 2, 4);
        let net = ActorCritic::mlp(
            d,
            &[5],
            Activation::Tanh,
            PolicyHead::Categorical { actions: 2 },
            false,
        )
        .unwrap();
        let p = PpoConfig {
            n_steps: steps,
            norm_reward: true,
            ..PpoConfig::default()
        };
        let params = net.init(1);
        let mut ws = ActorCriticWorkspace::new(&net);
        let obs = ObsFormat {
            len: d,
            dtype: DType::F32,
        };
        let layout = RolloutLayout::ppo(steps, k, obs, 1).with_episodes();
        let mut r = OwnedRollout::new(&layout);
        {
            let mut w = r.writer(&layout);
            let c = w.ppo_mut();
            c.rewards
                .iter_mut()
                .enumerate()
                .for_each(|(i, x)| *x = i as f32 - 2.5);
            c.terminated[3] = 1;
            w.push_episode(&EpisodeRecord {
                row: 3,
                ret: 4.0,
                len: 9,
                success: None,
            })
            .unwrap();
        }
        let view = r.view().unwrap();
        let mut batch = UpdateBatch::new(steps * k, d, ObsDtype::F32, 1);
        let (mut trained, mut dropped) = (ActorStream::new(k, &p), ActorStream::new(k, &p));
        batch
            .ingest(0, &view, &mut trained, (&net, &params, None), &mut ws, &p)
            .unwrap();
        let episodes = batch.account(&view, &mut dropped, net.head(), &p).unwrap();
        assert_eq!(episodes, &[EpisodeStats { ret: 4.0, len: 9 }]);
        let (t, s) = (trained.scaler.unwrap(), dropped.scaler.unwrap());
        assert_eq!((t.returns, t.stats), (s.returns, s.stats));
        let forged = OwnedRollout::new(&RolloutLayout::ppo(steps + 1, k, obs, 1));
        let mut stream = ActorStream::new(k, &p);
        assert!(matches!(
            batch.account(&forged.view().unwrap(), &mut stream, net.head(), &p),
            Err(LearnError::Rollout(0, _))
        ));
    }

    /// A PPO rollout as the actor writes it (3 steps x 2 envs of CartPole, an episode terminated and
    /// one truncated), for the property tests.
    fn good_sample(layout: &hive_common::shm::RolloutLayout) -> crate::mutate::Sample {
        use hive_common::shm::EpisodeRecord;
        crate::mutate::Sample::new(layout, |w| {
            let c = w.ppo_mut();
            c.obs
                .iter_mut()
                .enumerate()
                .for_each(|(i, x)| *x = (i % 7) as f32 * 0.1);
            c.actions
                .iter_mut()
                .enumerate()
                .for_each(|(i, x)| *x = (i % 2) as f32);
            c.rewards.fill(1.0);
            (c.terminated[3], c.truncated[4], c.final_obs_index[0]) = (1, 1, 4);
            w.set_rows(ColumnKind::FinalObs, 1);
            w.set_rows(ColumnKind::FinalObsIndex, 1);
            for (row, len) in [(3, 4), (4, 5)] {
                let e = EpisodeRecord {
                    row,
                    ret: len as f64,
                    len,
                    success: None,
                };
                w.push_episode(&e).expect("room for an episode per row");
            }
        })
    }

    /// Rollouts another process could send — every header field, column entry, the payload's length
    /// and bytes forged, NaNs and infinities put in — through the real validators (`RolloutView`,
    /// then PPO's ingest): never a panic, and every refusal names what it refused.
    #[test]
    fn mutated_rollouts_never_panic_the_ingest_and_every_refusal_names_the_field() {
        use crate::mutate::{Mutation, config, mutations, names_the_field};
        use hive_common::shm::{DType, ObsFormat, RolloutLayout};
        use proptest::prelude::*;
        let mut cfg = Config::defaults();
        (cfg.run.num_envs, cfg.ppo.n_steps, cfg.ppo.minibatch_size) = (2, 3, 6);
        let net = network(&cfg).unwrap();
        let obs = ObsFormat {
            len: net.obs_size(),
            dtype: DType::F32,
        };
        let layout = RolloutLayout::ppo(3, 2, obs, 1).with_episodes();
        let ingest = |s: &crate::mutate::Sample| {
            let mut ppo = Ppo::new(&cfg, &net, 1, None).map_err(|e| e.to_string())?;
            ppo.next_collection();
            let view = s.view()?;
            ppo.ingest(0, &view).map_err(|e| e.to_string())
        };
        assert_eq!(
            ingest(&good_sample(&layout)),
            Ok(()),
            "the actor's own rollout is taken"
        );
        proptest!(config(2000), |(ms in mutations())| {
            let mut s = good_sample(&layout);
            ms.iter().for_each(|m| s.mutate(m));
            if let Err(why) = ingest(&s) {
                prop_assert!(names_the_field(&why), "{why} (after {ms:?})");
            }
        });
        // A NaN or infinity in any used value of any f32 column is refused, naming the column.
        let columns = layout.columns().len();
        proptest!(config(500), |(column in 0..columns, at in any::<usize>(), which in 0usize..3)| {
            let c = layout.columns()[column];
            let mut s = good_sample(&layout);
            s.mutate(&Mutation::NonFinite { column, at, which });
            let used = s.header.columns[column].rows * c.row_len;
            let kind = format!("{:?}", ColumnKind::from_u32(c.kind).unwrap());
            match ingest(&s) {
                Err(why) => prop_assert!(why.contains("NaN or infinity") && why.contains(&kind), "{why}"),
                Ok(()) => prop_assert!(c.dtype != DType::F32 as u32 || used == 0, "{kind}[{at}] taken"),
            }
        });
    }

    #[test]
    fn explained_variance_is_one_for_perfect_values() {
        let r = [1.0, 2.0, 3.0];
        assert!((explained_variance(&r, &r) - 1.0).abs() < 1e-12);
        assert!(explained_variance(&[2.0, 2.0, 2.0], &r).abs() < 1e-12);
    }
}
