//! Evaluation episodes on a fresh env: the policy's action function (greedy, argmax or Gaussian mean, or
//! sampled) for a number of episodes, optionally shown step by step to an observer (rendering).

use crate::env::{Action, Env, UnknownEnv, make};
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
