//! Deterministic evaluation: the greedy action (argmax or Gaussian mean) for a number of episodes.

use hive_common::env::{Action, UnknownEnv, make};
use hive_common::normalize::RunningMeanStd;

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

/// How the greedy action is chosen from one observation.
pub enum Greedy<'a> {
    /// `f(obs) -> action index`.
    Discrete(&'a mut dyn FnMut(&[f32]) -> usize),
    /// `f(obs, action_out)`; the action is clipped to the space by the caller's function.
    Continuous(&'a mut dyn FnMut(&[f32], &mut [f32])),
}

/// Run `episodes` episodes on a fresh env seeded once with `seed`, normalising observations with
/// `obs_stats` (frozen) if given.
pub fn evaluate(
    env_id: &str,
    episodes: usize,
    seed: u64,
    obs_stats: Option<&RunningMeanStd>,
    mut policy: Greedy<'_>,
) -> Result<EvalResult, UnknownEnv> {
    let mut env = make(env_id)?;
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
        loop {
            seen.copy_from_slice(&obs);
            if let Some(s) = obs_stats {
                s.normalize(&mut seen, 10.0);
            }
            let step = match &mut policy {
                Greedy::Discrete(f) => {
                    let a = f(&seen);
                    env.step(Action::Discrete(a), &mut obs)
                }
                Greedy::Continuous(f) => {
                    f(&seen, &mut action);
                    env.step(Action::Continuous(&action), &mut obs)
                }
            };
            ret += step.reward;
            len += 1;
            if step.terminated || step.truncated {
                break;
            }
        }
        result.returns.push(ret);
        result.lengths.push(len);
    }
    Ok(result)
}
