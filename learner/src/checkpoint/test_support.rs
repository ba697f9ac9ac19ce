//! Fixtures of the checkpoint tests: a temp run directory, configs, networks, and a checkpoint with
//! every section filled.

use std::path::PathBuf;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use hive_common::config::{self, Config};
use hive_common::nn::{Activation, ActorCritic, PolicyHead};
use hive_common::normalize::RunningMeanStd;

use super::{AdamState, Checkpoint, NetworkId, rng_bytes};

pub(super) fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hive-ckpt-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(dir.join("checkpoints")).unwrap();
    dir
}

pub(super) fn cfg(sets: &[&str]) -> Config {
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    config::from_str("", "test", &sets).unwrap()
}

/// A CartPole actor-critic (4 observations, 2 actions) with `hidden` tanh layers in each network.
pub(super) fn cartpole(hidden: &[usize], act: Activation) -> NetworkId {
    let head = PolicyHead::Categorical { actions: 2 };
    NetworkId::actor_critic(&ActorCritic::mlp(4, hidden, act, head, false).unwrap())
}

/// A checkpoint of `net` with every section filled, values that differ from position to position.
pub(super) fn full(cfg: &Config, net: &NetworkId) -> Checkpoint {
    let n = net.num_params;
    let ramp = |k: f32| (0..n).map(|i| (i as f32 * 0.001 + k).sin()).collect::<Vec<f32>>();
    let mut c = Checkpoint::new(cfg, net, ramp(0.0), 12_345, 67);
    c.adam = Some(AdamState {
        m: ramp(1.0),
        v: ramp(2.0).iter().map(|x| x * x).collect(),
        steps: 670,
    });
    c.target = Some(ramp(3.0));
    let mut stats = RunningMeanStd::new(4);
    stats.update(&[0.1, -2.0, 3.0, 0.5, 0.2, 1.0, -1.0, 0.25]);
    c.obs_norm = Some(stats);
    let mut returns = RunningMeanStd::new(1);
    returns.update(&[3.0, 4.5]);
    c.reward_norm = Some(returns.clone());
    returns.update(&[-1.0]);
    c.value_norm = Some(returns);
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let _: u64 = rng.random();
    c.rngs.push(("learner".into(), rng_bytes(&rng)));
    c.replay = Some((0..=255u8).collect());
    c
}
