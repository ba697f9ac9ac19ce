//! PPO-CMA end to end in one process: a short fixed-seed run is reproducible, and a run stopped by a
//! signal and resumed from its checkpoint (weights, the three Adams, the generator, the history, the
//! actors' streams) ends exactly where the uninterrupted run ends.

use std::cell::Cell;

use hive_common::config::{self, Config};
use hive_deploy::in_process;
use hive_learner::checkpoint::{self, Saver};
use hive_learner::{LearnError, UpdateReport};

/// configs/pendulum-ppo-cma.toml made small: iterations of 2 envs x 200 steps, 4 minibatches of 64
/// per network, 16-unit networks, a history of 2 (so the resumed run's history is full).
fn config(sets: &[&str]) -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/pendulum-ppo-cma.toml");
    let small = [
        "num_envs=2",
        "ppo.n_steps=200",
        "ppo_cma.minibatches=4",
        "ppo_cma.minibatch_size=64",
        "ppo_cma.hidden=[16]",
        "ppo_cma.history=2",
        "eval_episodes=1",
    ];
    let sets: Vec<String> = small.iter().chain(sets).map(|s| s.to_string()).collect();
    config::load(&path, &sets).expect("the shipped config is valid")
}

/// A report's scalars without the ones that measure time.
fn learned(r: &UpdateReport) -> Vec<(&'static str, f64)> {
    let timed = |k: &str| k == "charts/SPS" || k.starts_with("time/");
    r.scalars.iter().copied().filter(|(k, _)| !timed(k)).collect()
}

#[test]
fn a_short_fixed_seed_run_is_reproducible() {
    let cfg = config(&["total_steps=1600"]);
    let run = || {
        let mut reports = Vec::new();
        let outcome = in_process::train(&cfg, &mut |r| reports.push(learned(r))).unwrap();
        (reports, outcome.final_params, outcome.eval_returns)
    };
    let (first, again) = (run(), run());
    assert_eq!(first.0.len(), 4, "four iterations of 400 steps");
    let std0 = first.0[0]
        .iter()
        .find(|(k, _)| *k == "charts/action_std")
        .unwrap()
        .1;
    assert!(
        (std0 - 2.0).abs() < 0.05,
        "initial std {std0}, init_std 0.5 of the range 4"
    );
    assert_eq!(first, again);
}

#[test]
fn a_stopped_run_resumed_from_its_checkpoint_ends_as_the_uninterrupted_one() {
    let cfg = config(&["total_steps=2000"]);
    let whole = in_process::train(&cfg, &mut |_| {}).unwrap();

    let dir = std::env::temp_dir().join(format!("hive-ppo-cma-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    // A "signal" arrives while the 4th iteration's rollout is being collected.
    let calls = Cell::new(0);
    let stop = || {
        calls.set(calls.get() + 1);
        calls.get() > 3
    };
    let stopped = in_process::train_ppo(&cfg, None, &mut Saver::new(&dir, 0.0), &stop, &mut |_| {});
    assert!(matches!(stopped, Err(LearnError::Stopped)), "{stopped:?}");
    let ckpt = checkpoint::read(&checkpoint::latest(&dir).unwrap()).unwrap();
    assert_eq!((ckpt.updates, ckpt.env_steps), (3, 1200));
    assert!(ckpt.replay.is_some(), "the history is checkpointed");

    let mut updates = Vec::new();
    let resumed = in_process::train_ppo(&cfg, Some(&ckpt), &mut Saver::disabled(), &|| false, &mut |r| {
        updates.push(r.update)
    })
    .unwrap();
    assert_eq!(updates, [4, 5]);
    assert_eq!(resumed.final_params, whole.final_params);
    assert_eq!(resumed.eval_returns, whole.eval_returns);
    let _ = std::fs::remove_dir_all(&dir);
}
