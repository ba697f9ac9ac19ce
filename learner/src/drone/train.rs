//! The training loop: pre-training set into the replay, then epsilon-greedy episodes, training every
//! `train_freq` env steps, the target network copied every `target_update_interval` env steps.

use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hive_common::config::Config;
use hive_common::nn::{Adam, Gains, Spec, Workspace, categorical, clip_grad_norm, polyak};

use super::eval::{DroneEval, Policy, evaluate};
use super::nstep::NStep;
use super::runner::{Row, Runner};
use super::{network_for, pretrain, view_of};
use crate::LearnError;
use crate::checkpoint::{ActorPart, Checkpoint, CheckpointError, NetworkId, Saver};
use crate::dqn::TdLoss;
use crate::memory::Memory;
use crate::replay::{Batch, Transition};
use crate::report::{Outcome, UpdateReport};
use hive_common::exploration::EpsProfile;

/// A trained drone model and its test.
#[derive(Debug, Clone)]
pub struct TrainedDrone {
    pub outcome: Outcome,
    pub spec: Spec,
    pub eval: DroneEval,
}

/// Train as `cfg` says (the [`crate::train`] entry); the evaluation's returns are in the outcome.
pub fn train(cfg: &Config, on_update: &mut dyn FnMut(&UpdateReport)) -> Result<Outcome, LearnError> {
    train_with_eval(cfg, on_update).map(|t| t.outcome)
}

/// Train, then test greedily on `drone_train.eval_episodes` episodes of the same world.
pub fn train_with_eval(
    cfg: &Config,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<TrainedDrone, LearnError> {
    train_from(cfg, None, &mut Saver::disabled(), &|| false, on_update)
}

/// What the loop keeps about its episodes besides the networks: the last 100 returns and successes,
/// when success first held for 100 episodes, the losses since the last report, the best validation.
type Record = (
    Vec<f64>,
    Vec<bool>,
    Option<u64>,
    (f64, f64, u64),
    Option<(f64, f64, Vec<f32>)>,
);

/// [`train_with_eval`], continuing from `resume` if given, with checkpoints through `saver` between
/// episodes; when `stop()` turns true (a signal) the run saves a checkpoint at the end of the last
/// finished episode and ends with [`LearnError::Stopped`]. A checkpoint holds the networks, Adam, the
/// generator, the world (as actor 0's state), the episode record and, with `dqn.checkpoint_replay`, the
/// replay; resumed from one with the replay, a run ends exactly as the uninterrupted one (without it,
/// the replay starts again from the pre-training set).
pub fn train_from(
    cfg: &Config,
    resume: Option<&Checkpoint>,
    saver: &mut Saver,
    stop: &dyn Fn() -> bool,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<TrainedDrone, LearnError> {
    let q = &cfg.dqn;
    let dt = &cfg.drone_train;
    let params_world = cfg.drone_params();
    let view = view_of(cfg)?;
    let spec = network_for(cfg)?;
    let mut runner = Runner::new(&params_world, view)?;
    let d = runner.row_len();
    let n_actions = runner.num_actions();
    let profile = EpsProfile::parse(&dt.eps_profile).unwrap_or(EpsProfile::Linear);
    let steps_per_episode = params_world.episode_steps as u64;
    let total = dt.train_episodes as u64 * steps_per_episode;

    let mut params = spec.init(cfg.run.seed, Gains::VALUE);
    let mut target = params.clone();
    let mut adam = Adam::new(params.len(), q.adam_eps as f32);
    let mut grads = vec![0.0f32; params.len()];
    let mut memory = Memory::new(&cfg.replay, q.buffer_size, d);
    // One n-step stream per row of a step (the team's movers in turn; each drone when simultaneous).
    let mut nstep =
        NStep::new(dt.n_step, q.gamma as f32, d, runner.rows_per_step()).map_err(LearnError::Unsupported)?;
    let mut td = TdLoss::new(&spec, q.batch_size, nstep.discount(), q.double, q.loss == "huber");
    let mut batch = Batch::default();
    let mut weights = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(cfg.run.seed.wrapping_add(0x9e37_79b9));
    let mut act_ws = Workspace::new(&spec);
    let mut sweep_ws = Workspace::new(&spec);
    let start = Instant::now();

    // The pre-training set, from its own seed so that it does not depend on the training seed's envs.
    let set = pretrain::load_or_generate(
        &params_world,
        view,
        dt.pretrain_episodes,
        cfg.run.seed.wrapping_add(7_000_000),
        &dt.pretrain_file,
    )
    .map_err(LearnError::Unsupported)?;
    // The set is whole episodes in order, `rows` transitions per env step.
    let rows = runner.rows_per_step();
    let per_episode = params_world.episode_steps * rows;
    for i in 0..set.len() {
        if i % per_episode == 0 {
            nstep.clear();
        }
        nstep.push(i % rows, set.get(i), &mut |t| memory.push(t));
    }
    nstep.clear();
    drop(set);

    let mut env_steps = 0u64;
    let mut update = 0u64;
    let (mut recent_returns, mut recent_success) = (Vec::<f64>::new(), Vec::<bool>::new());
    let mut first_at = None;
    let (mut loss_sum, mut q_sum, mut n_grad) = (0.0f64, 0.0f64, 0usize);
    let mut greedy = vec![0usize; params_world.drones.max(1)];
    // The best validated network so far (with drone_train.validate_every > 0): DQN's last snapshot can be
    // a bad one, but short checks are noisy too (docs/drone-swarm.md has one case each way).
    let mut best: Option<(f64, f64, Vec<f32>)> = None;
    runner.reset(Some(cfg.run.seed));
    let mut first_ep = 0;
    let network = NetworkId::drone_q_network(&spec);
    if let Some(c) = resume {
        let (p, t) = (&mut params, &mut target);
        crate::dqn::restore(c, cfg, &network, p, t, &mut adam, &mut rng, &mut memory)?;
        let bad = |what: String| LearnError::Checkpoint(format!("cannot resume from it: {what}"));
        let world = c
            .actor(0)
            .filter(|a| !a.state.is_empty())
            .ok_or_else(|| bad("it has no drone world state".into()))?;
        runner.load_state(&world.state).map_err(|e| bad(e.to_string()))?;
        let record: Record = hive_common::state::read(
            "the drone trainer's record",
            c.tracker.as_deref().unwrap_or_default(),
        )
        .map_err(|e| bad(e.to_string()))?;
        (recent_returns, recent_success, first_at, best) = (record.0, record.1, record.2, record.4);
        (loss_sum, q_sum, n_grad) = (record.3.0, record.3.1, record.3.2 as usize);
        (env_steps, update) = (c.env_steps, c.updates);
        first_ep = (env_steps / steps_per_episode) as usize;
    }
    // The state after the episodes so far, as a checkpoint (see [`train_from`]).
    let snapshot = |params: &[f32],
                    target: &[f32],
                    adam: &Adam,
                    rng: &ChaCha8Rng,
                    memory: &Memory,
                    runner: &Runner,
                    record: &Record,
                    env_steps: u64,
                    update: u64|
     -> Result<Checkpoint, CheckpointError> {
        let mut c = crate::dqn::learner_checkpoint(
            cfg, &network, params, target, adam, rng, memory, env_steps, update,
        )?;
        let mut state = Vec::new();
        runner.save_state(&mut state);
        c.actors = vec![ActorPart {
            id: 0,
            state,
            stream: Vec::new(),
        }];
        let mut bytes = Vec::new();
        hive_common::state::append(record, &mut bytes);
        c.tracker = Some(bytes);
        Ok(c)
    };
    for ep in first_ep..dt.train_episodes {
        if stop() {
            let record = (
                recent_returns,
                recent_success,
                first_at,
                (loss_sum, q_sum, n_grad as u64),
                best,
            );
            saver
                .save(|| {
                    snapshot(
                        &params, &target, &adam, &rng, &memory, &runner, &record, env_steps, update,
                    )
                })
                .map_err(|e| LearnError::Checkpoint(e.to_string()))?;
            return Err(LearnError::Stopped);
        }
        let progress = ep as f64 / (dt.train_episodes.max(2) - 1) as f64;
        let eps = profile.epsilon(dt.eps_final, progress);
        if memory.uses_maxq() && ep % cfg.replay.maxq_interval_episodes == 0 {
            let mut argmax = |rows: &[f32], out: &mut [usize]| {
                let n = out.len();
                match sweep_ws.forward(&spec, &params, rows, n) {
                    Ok(qv) => {
                        let _ = categorical::argmax(qv, n_actions, out);
                    }
                    Err(_) => out.fill(0),
                }
            };
            memory.refresh_maxq(d, 256, &mut argmax);
        }
        let (mut ep_return, mut ep_success) = (0.0f64, false);
        loop {
            let mut choose = |_: &_, rows: &[f32], n: usize, out: &mut [usize]| {
                if let Ok(qv) = act_ws.forward(&spec, &params, rows, n) {
                    let _ = categorical::argmax(qv, n_actions, &mut greedy[..n]);
                }
                for k in 0..n {
                    out[k] = if rng.random::<f64>() < eps {
                        rng.random_range(0..n_actions)
                    } else {
                        greedy[k]
                    };
                }
            };
            // The runner hands out a step's rows in order: the k-th is stream k.
            let mut k = 0;
            let mut sink = |r: Row<'_>| {
                let t = Transition {
                    obs: r.obs,
                    action: r.action,
                    reward: r.reward,
                    next_obs: r.next_obs,
                    terminated: false,
                };
                nstep.push(k, t, &mut |t| memory.push(t));
                k += 1;
            };
            let (team, step) = runner.step(&mut choose, &mut sink)?;
            ep_return += team;
            ep_success |= step.success;
            env_steps += 1;

            if env_steps.is_multiple_of(q.train_freq) && memory.len() >= q.batch_size {
                let beta =
                    cfg.replay.beta0 + (1.0 - cfg.replay.beta0) * (env_steps as f64 / total.max(1) as f64);
                for _ in 0..q.gradient_steps {
                    memory.sample(q.batch_size, beta.min(1.0), &mut rng, &mut batch, &mut weights);
                    grads.fill(0.0);
                    let w: &[f32] = if memory.is_prioritized() { &weights } else { &[] };
                    let (loss, q_sa) =
                        td.weighted_loss_and_grad(&spec, &params, &target, &batch, w, &mut grads)?;
                    memory.update_td(&batch.indices, td.td_errors());
                    clip_grad_norm(&mut grads, q.max_grad_norm as f32);
                    adam.step(&mut params, &grads, q.learning_rate as f32)?;
                    loss_sum += loss;
                    q_sum += q_sa;
                    n_grad += 1;
                }
            }
            if env_steps.is_multiple_of(q.target_update_interval) {
                polyak(&mut target, &params, q.tau as f32)?;
            }
            if step.truncated {
                break;
            }
        }
        runner.reset(None);
        nstep.clear();
        if dt.validate_every > 0 && (ep + 1) % dt.validate_every == 0 {
            let v = evaluate(
                &params_world,
                view,
                Policy::Greedy(&spec, &params),
                dt.validate_episodes,
                cfg.run.seed + 200_000 + ep as u64,
            )?;
            let key = (v.success_rate, v.mean_reward_per_step);
            if best.as_ref().is_none_or(|b| key >= (b.0, b.1)) {
                best = Some((key.0, key.1, params.clone()));
            }
        }
        recent_returns.push(ep_return);
        recent_success.push(ep_success);
        if recent_returns.len() > 100 {
            recent_returns.remove(0);
            recent_success.remove(0);
        }
        let mean100 = recent_returns.iter().sum::<f64>() / recent_returns.len() as f64;
        let success100 = recent_success.iter().filter(|&&s| s).count() as f64 / recent_success.len() as f64;
        if first_at.is_none() && recent_success.len() == 100 && success100 >= 0.95 {
            first_at = Some(env_steps);
        }
        // One report per 10 episodes (and the last): metrics.csv stays small.
        if (ep + 1) % 10 == 0 || ep + 1 == dt.train_episodes {
            update += 1;
            let wall_s = start.elapsed().as_secs_f64();
            let n = n_grad.max(1) as f64;
            on_update(&UpdateReport {
                update,
                env_steps,
                total_steps: total,
                wall_s,
                mean100: Some(mean100),
                scalars: vec![
                    ("losses/td_loss", loss_sum / n),
                    ("losses/q_values", q_sum / n),
                    ("charts/epsilon", eps),
                    ("charts/episodic_return", ep_return),
                    (
                        "charts/mean_reward_per_step_100",
                        mean100 / steps_per_episode as f64,
                    ),
                    ("charts/success_rate_100", success100),
                    ("charts/SPS", env_steps as f64 / wall_s.max(1e-9)),
                ],
            });
            (loss_sum, q_sum, n_grad) = (0.0, 0.0, 0);
        }
        if saver.due() {
            let record = (
                recent_returns.clone(),
                recent_success.clone(),
                first_at,
                (loss_sum, q_sum, n_grad as u64),
                best.clone(),
            );
            saver
                .save(|| {
                    snapshot(
                        &params, &target, &adam, &rng, &memory, &runner, &record, env_steps, update,
                    )
                })
                .map_err(|e| LearnError::Checkpoint(e.to_string()))?;
        }
    }
    if let Some((_, _, p)) = best {
        params = p;
    }
    let wall_s = start.elapsed().as_secs_f64();
    let eval = evaluate(
        &params_world,
        view,
        Policy::Greedy(&spec, &params),
        dt.eval_episodes,
        cfg.run.seed + 100_000,
    )?;
    Ok(TrainedDrone {
        outcome: Outcome {
            env_steps,
            wall_s,
            steps_per_s: env_steps as f64 / wall_s.max(1e-9),
            first_step_mean100_at: first_at,
            eval_returns: eval.returns.clone(),
            eval_lengths: vec![params_world.episode_steps; eval.returns.len()],
            final_params: params,
            obs_stats: None,
            updates: update,
            adam: Some(adam),
            target_params: Some(target),
            rng: Some(rng),
            replay: None,
            actors: Vec::new(),
            tracker: None,
            lr: None,
        },
        spec,
        eval,
    })
}
