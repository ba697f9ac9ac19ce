//! Deep Q-Networks (Mnih et al. 2015) with double-DQN targets (van Hasselt et al. 2016), read top to
//! bottom like CleanRL's `dqn.py`.
//!
//! An actor thread steps its envs epsilon-greedily and hands over `train_freq` steps of transitions;
//! the learner pushes them into the replay and, once `learning_starts` steps are in, takes
//! `gradient_steps` minibatch steps on the TD loss, copying the online network into the target
//! network every `target_update_interval` env steps (Polyak with `tau`, a hard copy at tau = 1).

use std::sync::Arc;
use std::time::Instant;

use crossbeam::channel;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use hive_actor::dqn_actor::DqnActor;
use hive_actor::rollout::Transitions;
use hive_common::config::Config;
use hive_common::env::{Space, make};
use hive_common::nn::{Adam, Gains, Spec, Workspace, categorical, clip_grad_norm, polyak};

use crate::LearnError;
use crate::eval::EvalOptions;
use crate::memory::Memory;
use crate::ppo::activation;
use crate::replay::{Batch, Transition};
use crate::report::{EpisodeTracker, Outcome, UpdateReport};
use crate::schedule::{EpsShape, epsilon};

enum Job {
    /// Take `steps` vector steps with these weights; the run is at `env_steps` when it starts.
    Collect {
        params: Arc<Vec<f32>>,
        steps: usize,
        env_steps: u64,
        buffer: Box<Transitions>,
    },
    Stop,
}

/// The Q-network for a config: obs -> hidden... -> one value per action.
pub fn network(cfg: &Config) -> Result<(Spec, usize), LearnError> {
    let env = make(&cfg.run.env)?;
    let Space::Discrete(n_actions) = env.action_space() else {
        return Err(LearnError::Unsupported(format!(
            "DQN needs a Discrete action space; {} has {}",
            cfg.run.env,
            env.action_space()
        )));
    };
    let obs_dim = env.observation_space().flat_len();
    Ok((
        Spec::mlp(
            obs_dim,
            &cfg.dqn.hidden,
            n_actions,
            activation(&cfg.dqn.activation),
        )?,
        n_actions,
    ))
}

/// Train DQN as `cfg` says; `on_update` sees the metrics after every round of gradient steps.
pub fn train(cfg: &Config, on_update: &mut dyn FnMut(&UpdateReport)) -> Result<Outcome, LearnError> {
    let q = &cfg.dqn;
    let (spec, n_actions) = network(cfg)?;
    let threshold = make(&cfg.run.env)?.reward_threshold();
    let k = cfg.run.num_envs;
    let obs_dim = spec.input_size();
    let total = cfg.run.total_steps;
    let shape = EpsShape::parse(&q.eps_schedule).unwrap_or(EpsShape::Linear);

    // Online and target networks are two flat vectors over one spec.
    let mut params = match q.init.as_str() {
        "orthogonal" => spec.init(cfg.run.seed, Gains::VALUE),
        _ => spec.init_torch_default(cfg.run.seed),
    };
    let mut target = params.clone();
    let mut adam = Adam::new(params.len(), q.adam_eps as f32);
    let mut grads = vec![0.0f32; params.len()];
    // `[replay]` picks the variant; uniform draws exactly as `Replay` does (same rng calls, same rows).
    if cfg.replay.priority == "maxq" && cfg.replay.kind.starts_with("prioritized") {
        return Err(LearnError::Unsupported(
            "replay.priority = \"maxq\" sweeps priorities every N episodes: only the drone trainer does that; use \"td\"".into(),
        ));
    }
    let mut replay = Memory::new(&cfg.replay, q.buffer_size, obs_dim);
    let mut weights = Vec::new();
    let mut batch = Batch::default();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.run.seed.wrapping_add(0x9e37_79b9));
    let mut td = TdLoss::new(&spec, q.batch_size, q.gamma as f32, q.double, q.loss == "huber");

    let mut tracker = EpisodeTracker::new(threshold);
    let start = Instant::now();
    let mut env_steps = 0u64;
    let mut last_target_update = 0u64;
    let mut update = 0u64;
    // Vector steps per round: train_freq counts env steps (all envs together), as SB3 does.
    let steps_per_round = (q.train_freq as usize).div_ceil(k).max(1);

    crossbeam::scope(|scope| -> Result<(), LearnError> {
        let (job_tx, job_rx) = channel::bounded::<Job>(1);
        let (done_tx, done_rx) = channel::bounded::<Box<Transitions>>(1);
        let mut actor = DqnActor::new(&cfg.run.env, k, cfg.run.seed, spec.clone(), n_actions)?;
        let (eps0, eps1, frac) = (
            q.exploration_initial_eps,
            q.exploration_final_eps,
            q.exploration_fraction,
        );
        let learning_starts = q.learning_starts;
        scope.spawn(move |_| {
            while let Ok(Job::Collect {
                params,
                steps,
                env_steps,
                mut buffer,
            }) = job_rx.recv()
            {
                let eps = |i: usize| {
                    let at = env_steps + (i * k) as u64;
                    if at < learning_starts {
                        1.0
                    } else {
                        epsilon(shape, eps0, eps1, frac, at as f64 / total as f64)
                    }
                };
                if actor.collect(&params, steps, eps, &mut buffer).is_err() {
                    break;
                }
                if done_tx.send(buffer).is_err() {
                    break;
                }
            }
        });
        let mut buffer = Some(Box::<Transitions>::default());

        while env_steps < total {
            let steps = steps_per_round.min(((total - env_steps) as usize).div_ceil(k));
            let t_rollout = Instant::now();
            let job = Job::Collect {
                params: Arc::new(params.clone()),
                steps,
                env_steps,
                buffer: buffer.take().unwrap_or_default(),
            };
            job_tx.send(job).map_err(|_| LearnError::ActorGone(0))?;
            let chunk = done_rx.recv().map_err(|_| LearnError::ActorGone(0))?;
            let rollout_s = t_rollout.elapsed().as_secs_f64();

            // Store the transitions, stepping the target-update clock per env step as SB3 does.
            let t_learn = Instant::now();
            for i in 0..chunk.len() {
                replay.push(Transition {
                    obs: &chunk.obs[i * obs_dim..(i + 1) * obs_dim],
                    action: chunk.actions[i],
                    reward: chunk.rewards[i],
                    next_obs: &chunk.next_obs[i * obs_dim..(i + 1) * obs_dim],
                    terminated: chunk.terminated[i],
                });
            }
            env_steps += chunk.len() as u64;
            tracker.record(&chunk.episodes, env_steps);
            buffer = Some(chunk);
            // The online net does not change during collection, so the copies SB3 makes there all
            // equal one copy now, if the interval elapsed.
            if env_steps - last_target_update >= q.target_update_interval {
                polyak(&mut target, &params, q.tau as f32)?;
                last_target_update = env_steps - env_steps % q.target_update_interval;
            }
            if env_steps < q.learning_starts {
                continue;
            }

            // Gradient steps on the TD loss.
            let (mut td_loss, mut q_mean) = (0.0f64, 0.0f64);
            let bs = q.batch_size;
            for _ in 0..q.gradient_steps {
                let beta = cfg.replay.beta0 + (1.0 - cfg.replay.beta0) * (env_steps as f64 / total as f64);
                replay.sample(bs, beta.min(1.0), &mut rng, &mut batch, &mut weights);
                grads.fill(0.0);
                let w: &[f32] = if replay.is_prioritized() { &weights } else { &[] };
                let (loss, q_sa) =
                    td.weighted_loss_and_grad(&spec, &params, &target, &batch, w, &mut grads)?;
                replay.update_td(&batch.indices, td.td_errors());
                td_loss += loss;
                q_mean += q_sa;
                clip_grad_norm(&mut grads, q.max_grad_norm as f32);
                adam.step(&mut params, &grads, q.learning_rate as f32)?;
            }
            update += 1;
            let learn_s = t_learn.elapsed().as_secs_f64();
            let n = q.gradient_steps as f64;
            let wall_s = start.elapsed().as_secs_f64();
            let eps_now = epsilon(
                shape,
                q.exploration_initial_eps,
                q.exploration_final_eps,
                q.exploration_fraction,
                env_steps as f64 / total as f64,
            );
            let mut scalars = vec![
                ("losses/td_loss", td_loss / n),
                ("losses/q_values", q_mean / n),
                ("charts/epsilon", eps_now),
                ("charts/learning_rate", q.learning_rate),
                // In-process, the actor thread acts with a copy of the current weights and hands every
                // transition over a channel: no lag, nothing lost or dropped, one actor.
                ("charts/policy_lag", 0.0),
                ("charts/policy_lag_min", 0.0),
                ("charts/policy_lag_max", 0.0),
                ("charts/lost_batches", 0.0),
                ("charts/stale_batches", 0.0),
                ("charts/actors_alive", 1.0),
                ("charts/SPS", env_steps as f64 / wall_s),
                ("time/rollout_s", rollout_s),
                ("time/learn_s", learn_s),
            ];
            tracker.scalars(&mut scalars);
            on_update(&UpdateReport {
                update,
                env_steps,
                total_steps: total,
                wall_s,
                mean100: tracker.mean_return(),
                scalars,
            });
        }
        let _ = job_tx.send(Job::Stop);
        Ok(())
    })
    .map_err(|_| LearnError::ActorPanicked)??;

    let wall_s = start.elapsed().as_secs_f64();
    let eval = evaluate_dqn(cfg, &spec, &params, cfg.run.eval_episodes)?;
    Ok(Outcome {
        env_steps,
        wall_s,
        steps_per_s: env_steps as f64 / wall_s,
        first_step_mean100_at: tracker.first_step_mean100_at,
        eval_returns: eval.returns,
        eval_lengths: eval.lengths,
        final_params: params,
        obs_stats: None,
        updates: update,
        adam: Some(adam),
        target_params: Some(target),
        rng: Some(rng),
    })
}

/// Greedy evaluation of a Q-network, seeded `seed + 100_000`.
pub fn evaluate_dqn(
    cfg: &Config,
    spec: &Spec,
    params: &[f32],
    episodes: usize,
) -> Result<hive_actor::eval::EvalResult, LearnError> {
    let opts = EvalOptions {
        episodes,
        ..EvalOptions::final_eval(cfg)
    };
    crate::eval::evaluate_dqn_with(cfg, spec, params, &opts, &mut |_| {})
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
    use hive_common::nn::Activation;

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
    fn td_loss_gradient_matches_finite_differences() {
        check(true, true);
        check(false, false);
    }
}
