//! Evaluating trained weights: the greedy policy (what `hive train` reports at the end) or a sampled
//! one, for any number of episodes from any seed, with every step shown to an observer (`hive eval
//! --render` draws frames from it).
//!
//! [`crate::ppo::evaluate_ppo`] and [`crate::dqn::evaluate_dqn`] are [`EvalOptions::final_eval`] of
//! these, so evaluating a checkpoint with the training run's seed and episode count reproduces the
//! run's final evaluation exactly. The episodes themselves are `hive_common::eval`'s, and the networks
//! `hive_common::network`'s: this module uses nothing of `ppo`, `dqn` or `drone`, which use it.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hive_common::config::Config;
use hive_common::env::drone::View;
use hive_common::env::registry;
use hive_common::eval::{EvalResult, EvalStep, Greedy, evaluate_actor_critic, evaluate_env};
use hive_common::network::{actor_critic, drone_cnn, q_network};
use hive_common::nn::{ActorCritic, Spec, Workspace, categorical};
use hive_common::normalize::RunningMeanStd;

use crate::LearnError;
use crate::checkpoint::Checkpoint;

/// How many episodes, from which seed, and whether actions are sampled.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EvalOptions {
    pub episodes: usize,
    /// The evaluation env is reset with this seed once, before the first episode.
    pub seed: u64,
    /// Sample actions from the policy (PPO) or act ε-greedily with the final exploration ε (DQN),
    /// drawing from a generator seeded with `seed`; otherwise greedy.
    pub stochastic: bool,
}

impl EvalOptions {
    /// The evaluation at the end of `hive train`: `eval_episodes` greedy episodes seeded
    /// `seed + 100_000`, so they never share episodes with training.
    pub fn final_eval(cfg: &Config) -> EvalOptions {
        EvalOptions {
            episodes: cfg.run.eval_episodes,
            seed: cfg.run.seed + 100_000,
            stochastic: false,
        }
    }
}

/// Evaluate PPO weights; the Gaussian policy's actions are clipped to the action bounds
/// ([`evaluate_actor_critic`]).
pub fn evaluate_ppo_with(
    cfg: &Config,
    net: &ActorCritic,
    params: &[f32],
    obs_stats: Option<&RunningMeanStd>,
    opts: &EvalOptions,
    observer: &mut dyn FnMut(&EvalStep<'_>),
) -> Result<EvalResult, LearnError> {
    Ok(evaluate_actor_critic(
        env_of(cfg)?,
        net,
        params,
        obs_stats,
        opts.episodes,
        opts.seed,
        opts.stochastic,
        observer,
    ))
}

/// Evaluate a Q-network: argmax, or ε-greedy with `dqn.exploration_final_eps` when stochastic.
pub fn evaluate_dqn_with(
    cfg: &Config,
    spec: &Spec,
    params: &[f32],
    opts: &EvalOptions,
    observer: &mut dyn FnMut(&EvalStep<'_>),
) -> Result<EvalResult, LearnError> {
    let mut ws = Workspace::new(spec);
    let mut best = [0usize];
    let n = spec.output_size();
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed);
    let eps = if opts.stochastic {
        cfg.dqn.exploration_final_eps
    } else {
        0.0
    };
    let mut f = |obs: &[f32]| {
        if eps > 0.0 && rng.random::<f64>() < eps {
            return rng.random_range(0..n);
        }
        match ws.forward(spec, params, obs, 1) {
            Ok(q) if categorical::argmax(q, n, &mut best).is_ok() => best[0],
            _ => 0,
        }
    };
    Ok(evaluate_env(
        env_of(cfg)?,
        opts.episodes,
        opts.seed,
        None,
        Greedy::Discrete(&mut f),
        observer,
    ))
}

/// A checkpoint ready to act: where it was found, the record, and the config it was trained with.
#[derive(Debug, Clone)]
pub struct Loaded {
    pub path: std::path::PathBuf,
    pub checkpoint: Checkpoint,
    pub config: Config,
}

/// The checkpoint of a run directory (its newest) or a checkpoint file, read, its config parsed and its
/// weights checked against the network that config builds: what `hive eval RUN` and the Python
/// bindings' `hive_rl.load` act with. Every refusal names the file.
pub fn load_checkpoint(target: &std::path::Path) -> Result<Loaded, crate::checkpoint::CheckpointError> {
    let path = crate::checkpoint::resolve(target)?;
    let checkpoint = crate::checkpoint::read(&path)?;
    let config = checkpoint.config().map_err(|e| e.at(&path))?;
    crate::network::id_for(&config)
        .and_then(|net| checkpoint.check_network(&net))
        .map_err(|e| e.at(&path))?;
    Ok(Loaded {
        path,
        checkpoint,
        config,
    })
}

/// Evaluate a checkpoint's weights (and observation normaliser) with the network `cfg` builds
/// (normally [`Checkpoint::config`]); refused unless the weights belong to that network
/// ([`Checkpoint::check_network`]).
pub fn evaluate_checkpoint(
    cfg: &Config,
    ckpt: &Checkpoint,
    opts: &EvalOptions,
    observer: &mut dyn FnMut(&EvalStep<'_>),
) -> Result<EvalResult, LearnError> {
    crate::network::id_for(cfg)
        .and_then(|net| ckpt.check_network(&net))
        .map_err(|e| LearnError::Checkpoint(e.to_string()))?;
    if View::of_env(&cfg.run.env).is_some() {
        evaluate_drone_with(cfg, &ckpt.weights, opts, observer)
    } else if hive_common::algorithm::Algorithm::of(cfg) == Ok(hive_common::algorithm::Algorithm::Dqn) {
        let (spec, _) = q_network(cfg).map_err(LearnError::Unsupported)?;
        evaluate_dqn_with(cfg, &spec, &ckpt.weights, opts, observer)
    } else {
        let net = actor_critic(cfg).map_err(LearnError::Unsupported)?;
        evaluate_ppo_with(cfg, &net, &ckpt.weights, ckpt.obs_norm.as_ref(), opts, observer)
    }
}

/// Evaluate a drone Q-network (the thesis CNN of `[drone_train]`) greedily on the world of the run's
/// `[drone]` section, so `hive eval` scores, and can draw, the world the model was trained on.
pub fn evaluate_drone_with(
    cfg: &Config,
    params: &[f32],
    opts: &EvalOptions,
    observer: &mut dyn FnMut(&EvalStep<'_>),
) -> Result<EvalResult, LearnError> {
    let (spec, _) = drone_cnn(cfg).map_err(LearnError::Unsupported)?;
    let env = env_of(cfg)?;
    let mut ws = Workspace::new(&spec);
    let mut best = [0usize];
    let n = spec.output_size();
    let mut f = |obs: &[f32]| match ws.forward(&spec, params, obs, 1) {
        Ok(q) if categorical::argmax(q, n, &mut best).is_ok() => best[0],
        _ => 0,
    };
    Ok(evaluate_env(
        env,
        opts.episodes,
        opts.seed,
        None,
        Greedy::Discrete(&mut f),
        observer,
    ))
}

/// The env a config evaluates on, built with its parameters (`[drone]`, `[double_pendulum]`, ...;
/// with a curriculum, its last stage's: the task it leads to).
fn env_of(cfg: &Config) -> Result<Box<dyn hive_common::env::Env>, LearnError> {
    registry::make(&cfg.run.env, &cfg.final_env_params()).map_err(|e| LearnError::Unsupported(e.to_string()))
}
