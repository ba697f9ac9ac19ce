//! PPO-CMA (Hämäläinen, Babadi, Ma, Lehtinen 2018, "PPO-CMA: Proximal Policy Optimization with
//! Covariance Matrix Adaptation", arXiv 1810.02541), read top to bottom like the paper's Algorithm 1
//! and the authors' code (github.com/ppocma/ppocma, its default mode PPO-CMA-m), whose defaults the
//! `[ppo_cma]` section takes (`hive config keys` names the source of each).
//!
//! The policy is N(μ(s), diag σ²(s)) with μ and σ separate networks (σ is the actor-critic's
//! [`VarianceNet`](hive_common::nn::VarianceNet), which PPO's actors sample with). Each iteration:
//!
//! 1. PPO's actors collect N = `ppo.n_steps` × `num_envs` × `actors` steps;
//! 2. advantages by GAE (PPO's batch ingest), divided by their std but not centred: the sign says
//!    which actions were better than the policy's average;
//! 3. the **variance first**: the iteration's (s, a, Â) joins the history of the last H iterations, and
//!    σ is fitted on minibatches drawn from all of it with the loss −mean(max(Â, 0) log N(a; μ(s), σ(s)))
//!    with μ held fixed — CMA-ES's rank-μ update: its minimiser is the advantage-weighted variance of
//!    the positive-advantage actions about the current mean;
//! 4. **then the mean**, on this iteration's samples only: −mean(max(Â, 0) log N(a; μ(s), σ(s))) with
//!    σ held fixed (advantage-weighted regression onto the better actions, not PPO's clipped ratio),
//!    and with `mirror` (PPO-CMA-m) each negative-advantage action mirrored through the old mean,
//!    ā = 2 μ_old(s) − a, into a positive one of weight max(−Â, 0) k(a), where
//!    k = mean_d exp(−(a_d − μ_old,d)² / (2 (w σ_d)²)) keeps only mirrors near the mean (linearity);
//! 5. the value network as PPO's: 0.5 (V − R)² on this iteration's GAE returns.
//!
//! Where Hive differs from the code, and why:
//! - the value network trains last, on GAE returns, as PPO's (the code trains it first, with an L1
//!   loss on Monte-Carlo returns and the time step as an extra input, because its episodes end at
//!   time limits); Hive's rollouts mark truncation and bootstrap it from V(final observation), so the
//!   value needs no clock;
//! - an iteration is N env steps across vector envs, not whole episodes (with `ppo.n_steps` a
//!   multiple of the episode length, as the Pendulum config has, they are whole episodes);
//! - the mean is not soft-clipped into the action bounds (the actor's samples are clipped to them
//!   for the env as with PPO, and the learner trains on those clipped actions, as the code does);
//! - ReLU for the code's leaky ReLU (slope 0.1), which Hive's networks lack;
//! - instead of pre-training the policy to output the initial Gaussian (the action range's centre,
//!   std `init_std` × range), the output layers start near zero (orthogonal gain 0.01) with their
//!   biases at that centre and std;
//! - the history keeps observations as the actors normalised them then (`ppo.norm_obs`); the code
//!   keeps raw ones and normalises them with the current statistics.

use std::collections::VecDeque;
use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hive_common::config::Config;
use hive_common::env::{Obs, ObsDtype, Space};
use hive_common::nn::{ActorCritic, ActorCriticWorkspace, Adam, Spec, VarianceNet, Workspace};
use hive_common::normalize::RunningMeanStd;
use hive_common::shm::RolloutView;

use crate::LearnError;
use crate::algorithm::{Algorithm, Context, Learned, Update};
use crate::checkpoint::{Checkpoint, CheckpointError, NetworkId, Saver};
use crate::driver::{self, Rollouts};
use crate::feed::RolloutFeed;
use crate::ppo::{ActorStream, UpdateBatch, actor_parts, evaluate_ppo, explained_variance};
use crate::report::{EpisodeTracker, Outcome, UpdateReport};

/// The PPO-CMA loop over any rollout feed (PPO's actor threads or processes: the actors are PPO's,
/// sampling with the variance network). With `resume`, the weights, the three Adams, the generator,
/// the history and every actor's stream continue from the checkpoint, as PPO's do.
pub fn train_on(
    cfg: &Config,
    net: &ActorCritic,
    feed: &mut dyn RolloutFeed,
    resume: Option<&Checkpoint>,
    saver: &mut Saver,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<Outcome, LearnError> {
    let learner = PpoCma::new(cfg, net, feed.actors(), resume)?;
    driver::run(cfg, learner, &mut Rollouts::new(feed), resume, saver, on_update)
}

/// One iteration's samples as the variance network trains on them: observations (as the policy saw
/// them), actions as sampled, advantages divided by their std.
#[derive(Debug, Clone, PartialEq, bincode::Encode, bincode::Decode)]
pub struct Iteration {
    pub obs: Vec<f32>,
    pub actions: Vec<f32>,
    pub advantages: Vec<f32>,
}

/// The last H iterations, oldest first (policy.py's `history` deque).
pub type History = VecDeque<Iteration>;

/// PPO-CMA's learner: the three networks' parameters (one flat vector in the actor-critic's layout)
/// and an Adam for each, the history, one iteration's batch, and PPO's per-actor streams.
struct PpoCma<'a> {
    cfg: &'a Config,
    net: &'a ActorCritic,
    variance: &'a VarianceNet,
    network: NetworkId,
    n_actors: usize,
    /// Rows of one iteration: actors × envs × `ppo.n_steps`.
    batch_size: usize,
    dims: usize,
    /// The action bounds, which the env clips actions to.
    bounds: (Vec<f32>, Vec<f32>),
    params: Vec<f32>,
    /// One Adam per network (the code's separate optimizers): each phase steps its own network only.
    adam: Adams,
    rng: ChaCha8Rng,
    updates: u64,
    num_updates: u64,
    env_steps: u64,
    streams: Vec<ActorStream>,
    actor_states: Vec<Vec<u8>>,
    batch: UpdateBatch,
    history: History,
    ws: Workspaces,
    mb: Minibatch,
    /// μ_old(s) of every row of this iteration, before the mean phase moves it.
    old_mean: Vec<f32>,
    tracker: EpisodeTracker,
    obs_norm: Option<RunningMeanStd>,
    ingest_s: f64,
}

/// The mean, variance and value networks' workspaces, and the actor-critic's for the ingest's values.
struct Workspaces {
    mean: Workspace,
    variance: Workspace,
    value: Workspace,
    ingest: ActorCriticWorkspace,
}

/// The Adams of the mean, variance and value networks.
struct Adams {
    mean: Adam,
    variance: Adam,
    value: Adam,
}

impl Adams {
    /// The three as one Adam over the actor-critic's flat vector ([policy | value | variance]; the
    /// trunk and the state-independent log-std are empty), as a checkpoint keeps Adam. They take the
    /// same number of steps (`minibatches` each per iteration), so one step count serves.
    fn joined(&self, net: &ActorCritic) -> Adam {
        let mut all = Adam::new(net.num_params(), self.mean.eps);
        let (m, v) = self.in_layout(net);
        // The lengths are the network's by construction.
        let _ = all.restore(&m, &v, self.mean.steps());
        all
    }

    fn in_layout(&self, net: &ActorCritic) -> (Vec<f32>, Vec<f32>) {
        let (mut m, mut v) = (vec![0.0; net.num_params()], vec![0.0; net.num_params()]);
        for (adam, range) in self.with_ranges(net) {
            let (am, av) = adam.moments();
            m[range.clone()].copy_from_slice(am);
            v[range].copy_from_slice(av);
        }
        (m, v)
    }

    /// Take the three back out of a [`Self::joined`] one.
    fn split(&mut self, net: &ActorCritic, all: &Adam) -> Result<(), LearnError> {
        let (m, v) = all.moments();
        let steps = all.steps();
        for (adam, range) in self.with_ranges_mut(net) {
            adam.restore(&m[range.clone()], &v[range], steps)?;
        }
        Ok(())
    }

    fn with_ranges(&self, net: &ActorCritic) -> [(&Adam, std::ops::Range<usize>); 3] {
        [
            (&self.mean, net.policy_params()),
            (&self.value, net.value_params()),
            (&self.variance, net.variance_params()),
        ]
    }

    fn with_ranges_mut(&mut self, net: &ActorCritic) -> [(&mut Adam, std::ops::Range<usize>); 3] {
        [
            (&mut self.mean, net.policy_params()),
            (&mut self.value, net.value_params()),
            (&mut self.variance, net.variance_params()),
        ]
    }
}

/// One minibatch, drawn with replacement, and the gradients' buffers.
#[derive(Default)]
struct Minibatch {
    obs: Vec<f32>,
    actions: Vec<f32>,
    advantages: Vec<f32>,
    returns: Vec<f32>,
    /// μ held fixed (variance phase) or μ_old (mean phase), and log σ held fixed (mean phase).
    mean: Vec<f32>,
    log_std: Vec<f32>,
    /// d(loss)/d(log σ) and d(loss)/d(network output).
    d_log_std: Vec<f32>,
    d_out: Vec<f32>,
    grads: Vec<f32>,
}

impl Minibatch {
    fn clear(&mut self) {
        for buf in [
            &mut self.obs,
            &mut self.actions,
            &mut self.advantages,
            &mut self.returns,
            &mut self.mean,
        ] {
            buf.clear();
        }
    }
}

impl<'a> PpoCma<'a> {
    fn new(
        cfg: &'a Config,
        net: &'a ActorCritic,
        n_actors: usize,
        resume: Option<&Checkpoint>,
    ) -> Result<PpoCma<'a>, LearnError> {
        let (p, c) = (&cfg.ppo, &cfg.ppo_cma);
        let env = hive_common::env::registry::make(&cfg.run.env, &cfg.env_params())?;
        let Some(variance) = net.variance() else {
            return Err(LearnError::Unsupported(
                "PPO-CMA needs an actor-critic with a variance network (algo = \"ppo_cma\")".into(),
            ));
        };
        let Space::Box { low, high, .. } = env.action_space() else {
            return Err(LearnError::Unsupported(format!(
                "PPO-CMA needs a continuous action space; {} has {}",
                cfg.run.env,
                env.action_space()
            )));
        };
        if env.obs_dtype() != ObsDtype::F32 {
            return Err(LearnError::Unsupported(format!(
                "PPO-CMA trains MLPs on f32 observations; {} has u8 ones",
                cfg.run.env
            )));
        }
        let batch_size = n_actors * cfg.run.num_envs * p.n_steps;
        let dims = low.len();

        // Parameters: orthogonal init, then the policy's initial Gaussian (Agent.py: the mean at the
        // centre of the action range, the std init_std × its width) as the output layers' biases.
        let mut params = net.init(cfg.run.seed);
        let mean_bias = output_bias(net.policy(), net.policy_params().start);
        let var_bias = output_bias(&variance.spec, net.variance_params().start);
        for d in 0..dims {
            params[mean_bias.start + d] = 0.5 * (low[d] + high[d]);
            let log_std = ((high[d] - low[d]) as f64 * c.init_std).ln() as f32;
            params[var_bias.start + d] = variance.raw_for(d, log_std);
        }
        let eps = c.adam_eps as f32;
        let mut adam = Adams {
            mean: Adam::new(net.policy_params().len(), eps),
            variance: Adam::new(net.variance_params().len(), eps),
            value: Adam::new(net.value_params().len(), eps),
        };
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.run.seed.wrapping_add(0x9e37_79b9));
        let k = cfg.run.num_envs;
        let mut streams: Vec<ActorStream> = (0..n_actors).map(|_| ActorStream::new(k, p)).collect();
        let mut actor_states = vec![Vec::new(); n_actors];
        let network = NetworkId::actor_critic(net);
        let (mut updates, mut env_steps, mut history) = (0, 0, History::new());
        let threshold = env.reward_threshold();
        let mut tracker = EpisodeTracker::new(threshold);
        if let Some(ck) = resume {
            let mut all = adam.joined(net);
            crate::ppo::restore(
                cfg,
                ck,
                &network,
                &mut params,
                &mut all,
                &mut rng,
                &mut streams,
                &mut actor_states,
            )?;
            adam.split(net, &all)?;
            history = restore_history(ck, net.obs_size(), dims)?;
            (updates, env_steps) = (ck.updates, ck.env_steps);
            tracker = EpisodeTracker::resumed(ck, threshold)?;
        }
        let num_updates = updates
            + cfg
                .run
                .total_steps
                .saturating_sub(env_steps)
                .div_ceil(batch_size as u64);
        Ok(PpoCma {
            cfg,
            net,
            variance,
            network,
            n_actors,
            batch_size,
            dims,
            bounds: (low.clone(), high.clone()),
            params,
            adam,
            rng,
            updates,
            num_updates,
            env_steps,
            streams,
            actor_states,
            batch: UpdateBatch::new(batch_size, net.obs_size(), ObsDtype::F32, dims),
            history,
            ws: Workspaces {
                mean: Workspace::new(net.policy()),
                variance: Workspace::new(&variance.spec),
                value: Workspace::new(net.value()),
                ingest: ActorCriticWorkspace::new(net),
            },
            mb: Minibatch::default(),
            old_mean: Vec::new(),
            tracker,
            obs_norm: resume.and_then(|c| c.obs_norm.clone()),
            ingest_s: 0.0,
        })
    }

    /// This iteration's observations (f32: the constructor refuses other envs).
    fn batch_obs(batch: &UpdateBatch) -> &[f32] {
        match batch.obs.as_obs() {
            Obs::F32(x) => x,
            Obs::U8(_) => &[],
        }
    }

    /// 3. The variance phase: `minibatches` Adam steps on σ, each on `m` samples of the history (an
    ///    iteration uniformly, then a row of it: policy.py's sampling), μ held fixed. Returns the mean loss.
    fn fit_variance(&mut self, m: usize) -> Result<f64, LearnError> {
        let c = &self.cfg.ppo_cma;
        let (d, a) = (self.net.obs_size(), self.dims);
        let (pr, vr) = (self.net.policy_params(), self.net.variance_params());
        let mut loss = 0.0;
        for _ in 0..c.minibatches {
            let mb = &mut self.mb;
            mb.clear();
            for _ in 0..m {
                let it = &self.history[self.rng.random_range(0..self.history.len())];
                let row = self.rng.random_range(0..it.advantages.len());
                mb.obs.extend_from_slice(&it.obs[row * d..(row + 1) * d]);
                mb.actions.extend_from_slice(&it.actions[row * a..(row + 1) * a]);
                mb.advantages.push(it.advantages[row]);
            }
            let mean = self
                .ws
                .mean
                .forward(self.net.policy(), &self.params[pr.clone()], &mb.obs, m)?;
            mb.mean.extend_from_slice(mean);
            let z = self
                .ws
                .variance
                .forward(&self.variance.spec, &self.params[vr.clone()], &mb.obs, m)?;
            mb.log_std.resize(m * a, 0.0);
            self.variance.log_std(z, &mut mb.log_std);
            mb.d_log_std.resize(m * a, 0.0);
            loss += variance_loss(
                &mb.actions,
                &mb.mean,
                &mb.log_std,
                &mb.advantages,
                &mut mb.d_log_std,
            );
            mb.d_out.resize(m * a, 0.0);
            self.variance
                .log_std_backward(self.ws.variance.output(), &mb.d_log_std, &mut mb.d_out);
            mb.grads.clear();
            mb.grads.resize(vr.len(), 0.0);
            let spec = &self.variance.spec;
            self.ws
                .variance
                .backward(spec, &self.params[vr.clone()], &mb.d_out, &mut mb.grads)?;
            self.adam
                .variance
                .step(&mut self.params[vr.clone()], &mb.grads, c.learning_rate as f32)?;
        }
        Ok(loss / c.minibatches as f64)
    }

    /// 4. The mean phase: `minibatches` Adam steps on μ, each on `m` rows of this iteration, σ held
    ///    fixed (as just adapted). Returns the mean loss.
    fn fit_mean(&mut self, m: usize, advantages: &[f32]) -> Result<f64, LearnError> {
        let c = &self.cfg.ppo_cma;
        let (d, a) = (self.net.obs_size(), self.dims);
        let (pr, vr) = (self.net.policy_params(), self.net.variance_params());
        let kernel = c.mirror.then_some(c.mirror_kernel as f32);
        let obs = Self::batch_obs(&self.batch);
        let mut loss = 0.0;
        for _ in 0..c.minibatches {
            let mb = &mut self.mb;
            mb.clear();
            for _ in 0..m {
                let row = self.rng.random_range(0..self.batch_size);
                mb.obs.extend_from_slice(&obs[row * d..(row + 1) * d]);
                mb.actions
                    .extend_from_slice(&self.batch.actions[row * a..(row + 1) * a]);
                mb.advantages.push(advantages[row]);
                mb.mean.extend_from_slice(&self.old_mean[row * a..(row + 1) * a]);
            }
            let z = self
                .ws
                .variance
                .forward(&self.variance.spec, &self.params[vr.clone()], &mb.obs, m)?;
            mb.log_std.resize(m * a, 0.0);
            self.variance.log_std(z, &mut mb.log_std);
            let mean = self
                .ws
                .mean
                .forward(self.net.policy(), &self.params[pr.clone()], &mb.obs, m)?;
            mb.d_out.resize(m * a, 0.0);
            loss += mean_loss(
                &MeanInput {
                    actions: &mb.actions,
                    mean,
                    old_mean: &mb.mean,
                    log_std: &mb.log_std,
                    advantages: &mb.advantages,
                    kernel,
                },
                &mut mb.d_out,
            );
            mb.grads.clear();
            mb.grads.resize(pr.len(), 0.0);
            let spec = self.net.policy();
            self.ws
                .mean
                .backward(spec, &self.params[pr.clone()], &mb.d_out, &mut mb.grads)?;
            self.adam
                .mean
                .step(&mut self.params[pr.clone()], &mb.grads, c.learning_rate as f32)?;
        }
        Ok(loss / c.minibatches as f64)
    }

    /// 5. The value phase: `minibatches` Adam steps on 0.5 (V − R)², each on `m` rows of this
    ///    iteration. Returns the mean loss.
    fn fit_value(&mut self, m: usize) -> Result<f64, LearnError> {
        let c = &self.cfg.ppo_cma;
        let d = self.net.obs_size();
        let r = self.net.value_params();
        let obs = Self::batch_obs(&self.batch);
        let mut loss = 0.0;
        for _ in 0..c.minibatches {
            let mb = &mut self.mb;
            mb.clear();
            for _ in 0..m {
                let row = self.rng.random_range(0..self.batch_size);
                mb.obs.extend_from_slice(&obs[row * d..(row + 1) * d]);
                mb.returns.push(self.batch.returns[row]);
            }
            let v = self
                .ws
                .value
                .forward(self.net.value(), &self.params[r.clone()], &mb.obs, m)?;
            mb.d_out.clear();
            for (&v, &ret) in v.iter().zip(&mb.returns) {
                loss += 0.5 * ((v - ret) as f64).powi(2) / m as f64;
                mb.d_out.push((v - ret) / m as f32);
            }
            mb.grads.clear();
            mb.grads.resize(r.len(), 0.0);
            let spec = self.net.value();
            self.ws
                .value
                .backward(spec, &self.params[r.clone()], &mb.d_out, &mut mb.grads)?;
            self.adam
                .value
                .step(&mut self.params[r.clone()], &mb.grads, c.learning_rate as f32)?;
        }
        Ok(loss / c.minibatches as f64)
    }
}

impl Algorithm for PpoCma<'_> {
    /// The next iteration's N steps, one rollout per actor.
    fn next_collection(&mut self) -> Option<u64> {
        if self.updates >= self.num_updates {
            return None;
        }
        self.ingest_s = 0.0;
        Some(self.batch_size as u64)
    }

    /// 1. A rollout, from the current weights, into the batch in slot order: rewards, the episodes
    ///    it carries, values, GAE (PPO's ingest).
    fn ingest(&mut self, slot: usize, view: &RolloutView<'_>) -> Result<(), LearnError> {
        let t = Instant::now();
        let a = view.header().actor_id as usize;
        let bad = |e: hive_common::shm::LayoutError| LearnError::Rollout(a, e.to_string());
        if a == 0
            && let Some(s) = view.obs_stats().map_err(bad)?
        {
            self.obs_norm = Some(s);
        }
        let n_actors = self.n_actors;
        let stream = self
            .streams
            .get_mut(a)
            .ok_or_else(|| LearnError::Rollout(a, format!("actor id beyond the run's {n_actors}")))?;
        if let Some(state) = view.actor_state().map_err(bad)? {
            self.actor_states[a].clear();
            self.actor_states[a].extend_from_slice(state);
        }
        let at = slot * self.cfg.run.num_envs * self.cfg.ppo.n_steps;
        let finished = self.batch.ingest(
            at,
            view,
            stream,
            (self.net, &self.params, None),
            &mut self.ws.ingest,
            &self.cfg.ppo,
        )?;
        self.tracker
            .record(finished, self.env_steps + self.batch_size as u64);
        self.ingest_s += t.elapsed().as_secs_f64();
        Ok(())
    }

    fn update(&mut self, ctx: &Context<'_>) -> Result<Update, LearnError> {
        let c = &self.cfg.ppo_cma;
        self.env_steps += self.batch_size as u64;
        let rollout_s = ctx.collect_s - self.ingest_s;
        let t_learn = Instant::now();
        let (n, a) = (self.batch_size, self.dims);
        let m = c.minibatch_size.min(n);

        // The actions as the env got them, clipped to its bounds: the code's agent clips what it
        // samples and trains on that (a sample beyond a bound acts as the bound, and would widen σ).
        let (low, high) = &self.bounds;
        for (i, x) in self.batch.actions.iter_mut().enumerate() {
            *x = x.clamp(low[i % a], high[i % a]);
        }

        // 2. Advantages divided by their (population) std, not centred (Agent.py).
        let adv = &self.batch.advantages;
        let mean_adv = adv.iter().map(|&x| x as f64).sum::<f64>() / n as f64;
        let var = adv.iter().map(|&x| (x as f64 - mean_adv).powi(2)).sum::<f64>() / n as f64;
        let scale = (1.0 / (1e-10 + var.sqrt())) as f32;
        let advantages: Vec<f32> = adv.iter().map(|&x| x * scale).collect();
        let positive = advantages.iter().filter(|&&x| x > 0.0).count() as f64 / n as f64;

        // The policy that collected: μ_old of every row (the mean phase mirrors through it) and its
        // std, averaged over the iteration's states (the code's "Average policy std").
        let obs = Self::batch_obs(&self.batch);
        let (pr, vr) = (self.net.policy_params(), self.net.variance_params());
        let old_mean = self
            .ws
            .mean
            .forward(self.net.policy(), &self.params[pr], obs, n)?;
        self.old_mean.clear();
        self.old_mean.extend_from_slice(old_mean);
        let z = self
            .ws
            .variance
            .forward(&self.variance.spec, &self.params[vr], obs, n)?;
        self.mb.log_std.resize(n * a, 0.0);
        self.variance.log_std(z, &mut self.mb.log_std);
        let action_std = self.mb.log_std.iter().map(|&l| (l as f64).exp()).sum::<f64>() / (n * a) as f64;

        // 3. The variance first, on the history of the last H iterations, this one included.
        self.history.push_back(Iteration {
            obs: obs.to_vec(),
            actions: self.batch.actions.clone(),
            advantages: advantages.clone(),
        });
        while self.history.len() > c.history {
            self.history.pop_front();
        }
        let variance_loss = self.fit_variance(m)?;
        // 4. Then the mean, on this iteration alone.
        let mean_loss = self.fit_mean(m, &advantages)?;
        // 5. The value network.
        let value_loss = self.fit_value(m)?;
        self.updates += 1;
        let learn_s = t_learn.elapsed().as_secs_f64();

        let (lost, stale) = ctx.feed.lost_and_stale();
        let scalars = vec![
            ("charts/learning_rate", c.learning_rate),
            ("charts/action_std", action_std),
            ("charts/positive_advantages", positive),
            ("charts/history", self.history.len() as f64),
            ("charts/lost_batches", lost as f64),
            ("charts/stale_batches", stale as f64),
            ("charts/actors_alive", ctx.feed.actors_alive() as f64),
            (
                "charts/SPS",
                ctx.clock.steps_per_s(self.env_steps, ctx.clock.wall_s()),
            ),
            ("losses/variance_loss", variance_loss),
            ("losses/mean_loss", mean_loss),
            ("losses/value_loss", value_loss),
            (
                "losses/explained_variance",
                explained_variance(&self.batch.values, &self.batch.returns),
            ),
            ("time/rollout_s", rollout_s),
            ("time/learn_s", learn_s),
        ];
        Ok(Update {
            trained: true,
            report: Some(scalars),
        })
    }

    /// Version `u` is the weights iteration `u` collects with.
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

    /// PPO's checkpoint (weights, Adam as one over the flat vector, generator, streams, tracker) with
    /// the history in the record's replay section.
    fn checkpoint(&self) -> Result<Checkpoint, CheckpointError> {
        let run = (
            &self.streams[..],
            &self.actor_states[..],
            &self.tracker,
            self.cfg.ppo_cma.learning_rate,
        );
        let mut c = crate::ppo::checkpoint(
            self.cfg,
            &self.network,
            &self.params,
            &self.adam.joined(self.net),
            &self.rng,
            (self.obs_norm.clone(), None),
            run,
            self.env_steps,
            self.updates,
        );
        c.replay = Some(history_bytes(&self.history));
        Ok(c)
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
            adam: Some(self.adam.joined(self.net)),
            params: self.params,
            obs_stats,
            target_params: None,
            rng: Some(self.rng),
            // The final checkpoint keeps the history too: a longer run continues from it.
            replay: Some(history_bytes(&self.history)),
            actors: actor_parts(&self.streams, &self.actor_states),
            lr: Some(cfg.ppo_cma.learning_rate),
        })
    }
}

/// The history as a checkpoint's replay section keeps it.
fn history_bytes(history: &History) -> Vec<u8> {
    let mut out = Vec::new();
    hive_common::state::append(&history.iter().collect::<Vec<_>>(), &mut out);
    out
}

/// The history a checkpoint keeps in its replay section, refused unless every iteration's rows fit
/// the network (`obs` values per observation, `dims` per action).
fn restore_history(c: &Checkpoint, obs: usize, dims: usize) -> Result<History, LearnError> {
    let refuse = |why: String| LearnError::Checkpoint(format!("cannot resume from it: {why}"));
    let bytes = c
        .replay
        .as_deref()
        .ok_or_else(|| refuse("it has no PPO-CMA history".into()))?;
    let its: Vec<Iteration> =
        hive_common::state::read("a PPO-CMA history", bytes).map_err(|e| refuse(e.to_string()))?;
    for (i, it) in its.iter().enumerate() {
        let rows = it.advantages.len();
        if rows == 0 || it.obs.len() != rows * obs || it.actions.len() != rows * dims {
            return Err(refuse(format!(
                "history iteration {i} has {rows} advantages, {} observation and {} action values",
                it.obs.len(),
                it.actions.len()
            )));
        }
    }
    Ok(its.into())
}

/// The bias of a spec's last layer with parameters, as a range of the actor-critic's flat vector.
fn output_bias(spec: &Spec, at: usize) -> std::ops::Range<usize> {
    let last = spec.layers().iter().rev().find(|l| l.has_params());
    last.map_or(at..at, |l| at + l.bias.start..at + l.bias.end)
}

/// The variance phase's loss on one minibatch, −mean_i(max(Â_i, 0) log N(a_i; μ_i, σ_i)) with μ held
/// fixed, and its gradient d(loss)/d(log σ) into `d_log_std` (rows × dims, as `actions`). Only the
/// positive-advantage rows count (policy.py's `posAdvantages`); its minimiser over a free σ is
/// σ_d² = Σ Â⁺ (a_d − μ_d)² / Σ Â⁺, CMA-ES's rank-μ estimate.
pub fn variance_loss(
    actions: &[f32],
    mean: &[f32],
    log_std: &[f32],
    advantages: &[f32],
    d_log_std: &mut [f32],
) -> f64 {
    let m = advantages.len();
    let dims = actions.len() / m.max(1);
    let mut loss = 0.0;
    for (i, &adv) in advantages.iter().enumerate() {
        let w = adv.max(0.0) / m as f32;
        for j in i * dims..(i + 1) * dims {
            let (diff, ls) = (actions[j] - mean[j], log_std[j]);
            let z2 = diff * diff * (-2.0 * ls).exp();
            loss -= (w * (-0.5 * z2 - ls - HALF_LOG_2PI)) as f64;
            // d/d(log σ) of log N = z² − 1.
            d_log_std[j] = -w * (z2 - 1.0);
        }
    }
    loss
}

/// What the mean phase's loss reads of one minibatch (rows × dims, advantages per row).
pub struct MeanInput<'a> {
    pub actions: &'a [f32],
    /// μ(s) now, which the loss moves, and μ_old(s), the policy that collected.
    pub mean: &'a [f32],
    pub old_mean: &'a [f32],
    pub log_std: &'a [f32],
    pub advantages: &'a [f32],
    /// PPO-CMA-m: mirror negative-advantage actions, with this kernel width in stds; `None`: skip them.
    pub kernel: Option<f32>,
}

/// A negative-advantage action mirrored through the old mean, 2 μ_old − a: if the advantage is
/// locally linear in the action, the mirror's advantage is the negative of a's.
pub fn mirror(action: f32, old_mean: f32) -> f32 {
    old_mean - (action - old_mean)
}

/// The mean phase's loss on one minibatch with σ held fixed (policy.py's `policyMeanLoss`):
/// −mean_i(Â⁺_i log N(a_i; μ_i, σ_i)) − mean_i(Â⁻_i k_i log N(ā_i; μ_i, σ_i)), Â⁻ = max(−Â, 0),
/// ā = [`mirror`]ed action, k_i = mean_d exp(−(a_d − μ_old,d)² / (2 (w σ_d)²)); its gradient
/// d(loss)/dμ into `d_mean`. Constant terms of log N are left out of the value.
pub fn mean_loss(x: &MeanInput<'_>, d_mean: &mut [f32]) -> f64 {
    let m = x.advantages.len();
    let dims = x.actions.len() / m.max(1);
    let mut loss = 0.0;
    for (i, &adv) in x.advantages.iter().enumerate() {
        let row = i * dims..(i + 1) * dims;
        // The target this row pulls the mean toward, and how hard: a itself for a positive
        // advantage, its mirror (near the old mean only) for a negative one.
        let (weight, mirrored) = match x.kernel {
            _ if adv > 0.0 => (adv, false),
            Some(w) if adv < 0.0 => {
                let k = row.clone().map(|j| {
                    let diff = x.actions[j] - x.old_mean[j];
                    let width = w * x.log_std[j].exp();
                    (-0.5 * diff * diff / (width * width)).exp()
                });
                (-adv * k.sum::<f32>() / dims as f32, true)
            }
            _ => (0.0, false),
        };
        let w = weight / m as f32;
        for j in row {
            let target = if mirrored {
                mirror(x.actions[j], x.old_mean[j])
            } else {
                x.actions[j]
            };
            let inv_var = (-2.0 * x.log_std[j]).exp();
            let diff = target - x.mean[j];
            loss += (w * 0.5 * diff * diff * inv_var) as f64;
            d_mean[j] = -w * diff * inv_var;
        }
    }
    loss
}

/// ½ ln 2π, the Gaussian log-density's constant.
const HALF_LOG_2PI: f32 = 0.918_938_5;

#[cfg(test)]
mod tests {
    use super::*;
    use hive_common::nn::{Activation, PolicyHead};

    #[test]
    fn a_negative_advantage_action_is_mirrored_through_the_old_mean() {
        assert_eq!(mirror(0.75, 0.25), -0.25);
        assert_eq!(mirror(-1.0, 0.5), 2.0);
        assert_eq!(mirror(0.3, 0.3), 0.3);
    }

    /// Two rows of one dimension at μ = μ_old = 0, σ = 1: a positive-advantage action at 0.5 and a
    /// negative-advantage one at 0.4 (m = 2, so each row's weight is halved).
    fn two_rows(kernel: Option<f32>, d_mean: &mut [f32]) -> f64 {
        let x = MeanInput {
            actions: &[0.5, 0.4],
            mean: &[0.0, 0.0],
            old_mean: &[0.0, 0.0],
            log_std: &[0.0, 0.0],
            advantages: &[2.0, -1.0],
            kernel,
        };
        mean_loss(&x, d_mean)
    }

    #[test]
    fn only_positive_advantages_fit_the_mean_unless_negatives_are_mirrored() {
        // PPO-CMA: the negative row is left out; the positive pulls μ toward 0.5 (gradient −Â a / m).
        let mut d = [9.0; 2];
        let loss = two_rows(None, &mut d);
        assert_eq!(d, [-0.5, 0.0]);
        assert!((loss - 0.5 * 2.0 * 0.5 * 0.25).abs() < 1e-7, "{loss}");
        // PPO-CMA-m: the negative row pulls μ toward its mirror −0.4, weighted by the kernel
        // exp(−0.4² / 2) at width 1 σ, and less at a narrower kernel.
        let k = (-0.5f32 * 0.16).exp();
        two_rows(Some(1.0), &mut d);
        assert_eq!(d[0], -0.5);
        assert!(
            (d[1] - 0.5 * k * 0.4).abs() < 1e-7,
            "{} vs {}",
            d[1],
            0.5 * k * 0.4
        );
        let wide = d[1];
        two_rows(Some(0.5), &mut d);
        assert!(d[1] > 0.0 && d[1] < wide, "{} against {wide}", d[1]);
    }

    #[test]
    fn only_positive_advantages_shape_the_variance() {
        // Row 0 (Â > 0) at 2σ: σ must grow (d/d log σ < 0); rows 1 and 2 (Â ≤ 0) count for nothing.
        let mut d = [9.0; 3];
        let loss = variance_loss(&[2.0, 5.0, 0.1], &[0.0; 3], &[0.0; 3], &[1.5, -2.0, 0.0], &mut d);
        assert_eq!(d, [-(1.5 / 3.0) * 3.0, 0.0, 0.0]);
        let log_n = -0.5 * 4.0 - HALF_LOG_2PI;
        assert!((loss - (-(1.5 / 3.0) * log_n) as f64).abs() < 1e-6, "{loss}");
    }

    /// The rank-μ update: fitted on a fixed set of samples with μ = 0, the variance network's σ goes
    /// from its start (1) to the positive-advantage-weighted spread of the actions (0.3), whatever
    /// the negative-advantage actions (spread 2) do.
    #[test]
    fn the_variance_update_moves_the_std_to_the_positive_advantage_actions_spread() {
        let (n, d) = (256, 2);
        let variance = VarianceNet {
            spec: Spec::mlp(d, &[8], 1, Activation::Tanh).unwrap(),
            log_std_min: vec![0.01f32.ln()],
            log_std_max: vec![4.0f32.ln()],
        };
        let net = ActorCritic::mlp(d, &[8], Activation::Tanh, PolicyHead::Gaussian { dims: 1 }, false)
            .unwrap()
            .with_variance(variance.clone())
            .unwrap();
        let mut params = net.init(3)[net.variance_params()].to_vec();
        let bias = output_bias(&variance.spec, 0);
        params[bias.start] = variance.raw_for(0, 0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let obs: Vec<f32> = (0..n * d)
            .map(|_| hive_common::nn::normal(&mut rng) as f32)
            .collect();
        // Even rows: positive advantages, actions of std 0.3; odd rows: negative, std 2.
        let actions: Vec<f32> = (0..n)
            .map(|i| (hive_common::nn::normal(&mut rng) * if i % 2 == 0 { 0.3 } else { 2.0 }) as f32)
            .collect();
        let adv: Vec<f32> = (0..n).map(|i| if i % 2 == 0 { 1.0 } else { -1.0 }).collect();
        let spread = {
            let pos = actions.iter().step_by(2);
            (pos.map(|&a| (a * a) as f64).sum::<f64>() / (n / 2) as f64).sqrt()
        };
        let (mut ws, mut adam) = (Workspace::new(&variance.spec), Adam::new(params.len(), 1e-8));
        let (mut ls, mut d_ls, mut d_z) = (vec![0.0; n], vec![0.0; n], vec![0.0; n]);
        let mean = vec![0.0; n];
        let std_now = |ws: &mut Workspace, params: &[f32], ls: &mut [f32]| {
            variance.log_std(ws.forward(&variance.spec, params, &obs, n).unwrap(), ls);
            (
                ls.iter().map(|&l| l.exp() as f64).sum::<f64>() / n as f64,
                ls.to_vec(),
            )
        };
        assert!((std_now(&mut ws, &params, &mut ls).0 - 1.0).abs() < 0.05);
        for _ in 0..1500 {
            std_now(&mut ws, &params, &mut ls);
            variance_loss(&actions, &mean, &ls, &adv, &mut d_ls);
            variance.log_std_backward(ws.output(), &d_ls, &mut d_z);
            let mut grads = vec![0.0; params.len()];
            ws.backward(&variance.spec, &params, &d_z, &mut grads).unwrap();
            adam.step(&mut params, &grads, 3e-3).unwrap();
        }
        let (std, _) = std_now(&mut ws, &params, &mut ls);
        assert!(
            (std / spread - 1.0).abs() < 0.15,
            "std {std} after the update, the positive actions' spread {spread}"
        );
    }

    #[test]
    fn the_variance_soft_clip_is_inverted_by_raw_for_and_its_gradient_matches() {
        let v = VarianceNet {
            spec: Spec::mlp(1, &[], 2, Activation::Tanh).unwrap(),
            log_std_min: vec![-4.0, -1.0],
            log_std_max: vec![1.0, 2.0],
        };
        let (z, mut ls) = ([v.raw_for(0, -0.5), v.raw_for(1, 1.5)], [0.0; 2]);
        v.log_std(&z, &mut ls);
        assert!((ls[0] + 0.5).abs() < 1e-5 && (ls[1] - 1.5).abs() < 1e-5, "{ls:?}");
        let (mut dz, h) = ([0.0; 2], 1e-3);
        v.log_std_backward(&z, &[1.0, 1.0], &mut dz);
        for j in 0..2 {
            let (mut up, mut down) = (z, z);
            up[j] += h;
            down[j] -= h;
            let (mut a, mut b) = ([0.0; 2], [0.0; 2]);
            v.log_std(&up, &mut a);
            v.log_std(&down, &mut b);
            let fd = (a[j] - b[j]) / (2.0 * h);
            assert!((fd - dz[j]).abs() < 1e-2, "dim {j}: {fd} vs {}", dz[j]);
        }
    }
}
