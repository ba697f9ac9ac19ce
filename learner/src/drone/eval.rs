//! Test episodes: success rate and mean reward per step of a policy on a drone world.
//!
//! *Success* of an episode: at its last step, a single drone sits on a highest target's centre, or the
//! drones sit on min(N, K) distinct target centres with no two on one cell (the swarm reward's
//! condition). *Reached* counts an episode where that held at any step. The mean reward per step is the
//! team's (mean over drones) per step, over all test episodes, always on the thesis's reward (the
//! shaping term of training is switched off in tests).

use std::time::Instant;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hive_common::config::Config;
use hive_common::env::drone::{DroneParams, DroneSwarm, encode_joint_action};
use hive_common::nn::{Spec, Workspace, categorical};

use super::lookahead::lookahead_action;
use super::runner::{Runner, View};
use crate::LearnError;

/// What chooses the actions in a test.
#[derive(Debug, Clone, Copy)]
pub enum Policy<'a> {
    /// The greedy action of a Q-network.
    Greedy(&'a Spec, &'a [f32]),
    /// The greedy action, or with this probability a random one (the ε = 0.05 test of Mnih et al. 2015:
    /// it breaks the loops a deterministic policy can fall into).
    EpsGreedy(&'a Spec, &'a [f32], f64),
    /// The look-ahead heuristic over this many steps.
    Lookahead(usize),
    /// Uniformly random actions (seeded).
    Random,
}

/// The result of a test.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct DroneEval {
    pub episodes: usize,
    pub success_rate: f64,
    pub reached_rate: f64,
    pub mean_reward_per_step: f64,
    /// Team return of each episode.
    pub returns: Vec<f64>,
    /// Mean wall time of one decision (all acting rows of one step), in microseconds.
    pub us_per_decision: f64,
}

/// Run `episodes` test episodes of the world `params` in `view`, seeded once with `seed`.
pub fn evaluate(
    params: &DroneParams,
    view: View,
    policy: Policy<'_>,
    episodes: usize,
    seed: u64,
) -> Result<DroneEval, LearnError> {
    // Test on the thesis's reward: shaping is a training aid, and success does not depend on it.
    let mut unshaped = params.clone();
    unshaped.shaping = 0.0;
    let mut runner = Runner::new(&unshaped, view)?;
    let n_actions = runner.num_actions();
    let mut ws = None;
    if let Policy::Greedy(spec, p) | Policy::EpsGreedy(spec, p, _) = policy {
        if spec.input_size() != runner.row_len() || spec.output_size() != n_actions {
            return Err(LearnError::Unsupported(format!(
                "the model takes {} inputs and gives {} actions, but this world's {view:?} view has {} inputs \
                 and {n_actions} actions (a centralized model runs only with the drone count and grid it was \
                 trained on; a distributed one needs the same grid)",
                spec.input_size(),
                spec.output_size(),
                runner.row_len()
            )));
        }
        if p.len() != spec.num_params() {
            return Err(LearnError::Unsupported(format!(
                "the parameters have {} values; the network needs {}",
                p.len(),
                spec.num_params()
            )));
        }
        ws = Some(Workspace::new(spec));
    }
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0xe7a1);
    let mut per_drone = vec![0usize; params.drones];
    let mut choose = |world: &DroneSwarm, rows: &[f32], n: usize, out: &mut [usize]| match policy {
        Policy::Greedy(spec, p) | Policy::EpsGreedy(spec, p, _) => {
            let ok = ws
                .as_mut()
                .and_then(|w| w.forward(spec, p, rows, n).ok())
                .map(|qv| categorical::argmax(qv, n_actions, &mut out[..n]).is_ok())
                .unwrap_or(false);
            if !ok {
                out[..n].fill(0);
            }
            if let Policy::EpsGreedy(_, _, eps) = policy {
                for a in out[..n].iter_mut() {
                    if rng.random::<f64>() < eps {
                        *a = rng.random_range(0..n_actions);
                    }
                }
            }
        }
        Policy::Random => out[..n]
            .iter_mut()
            .for_each(|a| *a = rng.random_range(0..n_actions)),
        Policy::Lookahead(t) => match view {
            View::Distributed => {
                for (k, i) in world.movers().enumerate().take(n) {
                    out[k] = lookahead_action(world, i, t);
                }
            }
            View::Centralized => {
                for (i, a) in per_drone.iter_mut().enumerate() {
                    *a = if world.movers().contains(&i) {
                        lookahead_action(world, i, t)
                    } else {
                        0
                    };
                }
                out[0] = encode_joint_action(&per_drone);
            }
        },
    };
    let mut sink = |_: super::runner::Row<'_>| {};
    let (mut success, mut reached, mut reward, mut steps) = (0usize, 0usize, 0.0f64, 0u64);
    let mut returns = Vec::with_capacity(episodes);
    let mut decide_s = 0.0f64;
    for ep in 0..episodes {
        runner.reset(if ep == 0 { Some(seed) } else { None });
        let (mut ret, mut any) = (0.0, false);
        loop {
            let t0 = Instant::now();
            let (team, step) = runner.step(&mut choose, &mut sink)?;
            decide_s += t0.elapsed().as_secs_f64();
            ret += team;
            steps += 1;
            any |= step.success;
            if step.truncated {
                success += usize::from(step.success);
                break;
            }
        }
        reached += usize::from(any);
        reward += ret;
        returns.push(ret);
    }
    let n = episodes.max(1) as f64;
    Ok(DroneEval {
        episodes,
        success_rate: success as f64 / n,
        reached_rate: reached as f64 / n,
        mean_reward_per_step: reward / steps.max(1) as f64,
        returns,
        us_per_decision: decide_s * 1e6 / steps.max(1) as f64,
    })
}

/// Test a trained model on the world and view `cfg` describes (its `[drone]` may differ from the one
/// it was trained on: other drone or target counts), seeded `seed + 100_000` as training's own test.
pub fn evaluate_params(
    cfg: &Config,
    spec: &Spec,
    params: &[f32],
    episodes: usize,
) -> Result<DroneEval, LearnError> {
    evaluate(
        &cfg.drone_params(),
        super::view_of(cfg)?,
        Policy::Greedy(spec, params),
        episodes,
        cfg.run.seed + 100_000,
    )
}
