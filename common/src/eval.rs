//! Evaluation episodes on a fresh env: the policy's action function (greedy, argmax or Gaussian mean, or
//! sampled) for a number of episodes, optionally shown step by step to an observer (rendering).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::env::{Action, Env, Space, UnknownEnv, make};
use crate::nn::{ActorCritic, ActorCriticWorkspace, categorical, gaussian};
use crate::normalize::RunningMeanStd;

/// Returns and lengths of the evaluation episodes.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalResult {
    pub returns: Vec<f64>,
    pub lengths: Vec<usize>,
}

impl EvalResult {
    pub fn mean(&self) -> f64 {
        if self.returns.is_empty() {
            return f64::NAN;
        }
        self.returns.iter().sum::<f64>() / self.returns.len() as f64
    }

    /// Population standard deviation (as SB3's `evaluate_policy` reports it).
    pub fn std(&self) -> f64 {
        let m = self.mean();
        let n = self.returns.len() as f64;
        (self.returns.iter().map(|r| (r - m).powi(2)).sum::<f64>() / n).sqrt()
    }

    pub fn mean_length(&self) -> f64 {
        self.lengths.iter().sum::<usize>() as f64 / self.lengths.len().max(1) as f64
    }
}

/// How the action is chosen from one (normalised) observation: usually greedy, but any function.
pub enum Greedy<'a> {
    /// `f(obs) -> action index`.
    Discrete(&'a mut dyn FnMut(&[f32]) -> usize),
    /// `f(obs, action_out)`; the action is clipped to the space by the caller's function.
    Continuous(&'a mut dyn FnMut(&[f32], &mut [f32])),
}

/// What an observer of [`evaluate_observed`] sees: the raw (unnormalised) observation after every
/// reset (`step` 0, no action) and after every step, with the action that led to it.
#[derive(Clone, Copy)]
pub struct EvalStep<'a> {
    /// The env after the step, for [`Env::scene`] and [`Env::success`].
    pub env: &'a dyn Env,
    pub episode: usize,
    pub step: usize,
    pub obs: &'a [f32],
    pub action: Option<Action<'a>>,
    pub reward: f64,
    /// The episode's return so far.
    pub episode_return: f64,
    /// This step ended the episode (terminated or truncated).
    pub done: bool,
}

/// Run `episodes` episodes on a fresh env seeded once with `seed`, normalising observations with
/// `obs_stats` (frozen) if given.
pub fn evaluate(
    env_id: &str,
    episodes: usize,
    seed: u64,
    obs_stats: Option<&RunningMeanStd>,
    policy: Greedy<'_>,
) -> Result<EvalResult, UnknownEnv> {
    evaluate_observed(env_id, episodes, seed, obs_stats, policy, &mut |_| {})
}

/// [`evaluate`], showing every observation to `observer` (for rendering and recording).
pub fn evaluate_observed(
    env_id: &str,
    episodes: usize,
    seed: u64,
    obs_stats: Option<&RunningMeanStd>,
    policy: Greedy<'_>,
    observer: &mut dyn FnMut(&EvalStep<'_>),
) -> Result<EvalResult, UnknownEnv> {
    Ok(evaluate_env(
        make(env_id)?,
        episodes,
        seed,
        obs_stats,
        policy,
        observer,
    ))
}

/// [`evaluate_observed`] on an env built by the caller (e.g. a drone world from a run's `[drone]`).
pub fn evaluate_env(
    mut env: Box<dyn Env>,
    episodes: usize,
    seed: u64,
    obs_stats: Option<&RunningMeanStd>,
    mut policy: Greedy<'_>,
    observer: &mut dyn FnMut(&EvalStep<'_>),
) -> EvalResult {
    let d = env.observation_space().flat_len();
    let a_len = env.action_space().flat_len();
    let mut obs = vec![0.0f32; d];
    let mut seen = vec![0.0f32; d];
    let mut action = vec![0.0f32; a_len];
    let mut result = EvalResult {
        returns: Vec::new(),
        lengths: Vec::new(),
    };
    for ep in 0..episodes {
        env.reset(if ep == 0 { Some(seed) } else { None }, &mut obs);
        let (mut ret, mut len) = (0.0, 0);
        observer(&EvalStep {
            env: &*env,
            episode: ep,
            step: 0,
            obs: &obs,
            action: None,
            reward: 0.0,
            episode_return: 0.0,
            done: false,
        });
        loop {
            seen.copy_from_slice(&obs);
            if let Some(s) = obs_stats {
                s.normalize(&mut seen, 10.0);
            }
            let (step, taken) = match &mut policy {
                Greedy::Discrete(f) => {
                    let a = f(&seen);
                    (env.step(Action::Discrete(a), &mut obs), Action::Discrete(a))
                }
                Greedy::Continuous(f) => {
                    f(&seen, &mut action);
                    (
                        env.step(Action::Continuous(&action), &mut obs),
                        Action::Continuous(&action),
                    )
                }
            };
            ret += step.reward;
            len += 1;
            let done = step.terminated || step.truncated;
            observer(&EvalStep {
                env: &*env,
                episode: ep,
                step: len,
                obs: &obs,
                action: Some(taken),
                reward: step.reward,
                episode_return: ret,
                done,
            });
            if done {
                break;
            }
        }
        result.returns.push(ret);
        result.lengths.push(len);
    }
    result
}

/// [`evaluate_env`] of an actor-critic's policy (PPO's, PPO-CMA's, a CMA-ES candidate's): greedy
/// (argmax, or the Gaussian mean) or, with `stochastic`, sampled from a generator seeded with `seed`;
/// continuous actions are clipped to the action bounds. The learner's evaluations and the CMA-ES
/// actors' fitness episodes are this one function, so a candidate scores as its evaluation would.
#[allow(clippy::too_many_arguments)]
pub fn evaluate_actor_critic(
    env: Box<dyn Env>,
    net: &ActorCritic,
    params: &[f32],
    obs_stats: Option<&RunningMeanStd>,
    episodes: usize,
    seed: u64,
    stochastic: bool,
    observer: &mut dyn FnMut(&EvalStep<'_>),
) -> EvalResult {
    let mut ws = ActorCriticWorkspace::new(net);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    match env.action_space() {
        Space::Box { low, high, .. } => {
            let log_std = net.log_std(params);
            // A variance network (PPO-CMA) gives each observation its own std.
            let mut rows = vec![0.0; low.len()];
            let mut f = |obs: &[f32], out: &mut [f32]| {
                let per_row = stochastic
                    && net.variance().is_some()
                    && ws.log_std_rows(net, params, obs, 1, &mut rows).is_ok();
                if let Ok((mean, _)) = ws.forward(net, params, obs, 1) {
                    out.copy_from_slice(mean);
                    if per_row {
                        let _ = gaussian::sample_per_row(mean, &rows, rows.len(), &mut rng, out);
                    } else if stochastic {
                        let _ = gaussian::sample(mean, log_std, &mut rng, out);
                    }
                    for j in 0..out.len() {
                        out[j] = out[j].clamp(low[j], high[j]);
                    }
                }
            };
            evaluate_env(
                env,
                episodes,
                seed,
                obs_stats,
                Greedy::Continuous(&mut f),
                observer,
            )
        }
        _ => {
            let (n, mut best) = (net.head().size(), [0usize]);
            let mut f = |obs: &[f32]| {
                let Ok((logits, _)) = ws.forward(net, params, obs, 1) else {
                    return 0;
                };
                let chosen = if stochastic {
                    categorical::sample(logits, n, &mut rng, &mut best)
                } else {
                    categorical::argmax(logits, n, &mut best)
                };
                if chosen.is_ok() { best[0] } else { 0 }
            };
            evaluate_env(env, episodes, seed, obs_stats, Greedy::Discrete(&mut f), observer)
        }
    }
}
