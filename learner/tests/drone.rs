//! The drone DQN learns a small world in seconds, and a run is reproducible from its config and seed.

use hive_common::config::{self, Config};
use hive_learner::drone::{self, Policy, View};

fn config(file: &str, sets: &[&str]) -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../configs")
        .join(file);
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    config::load(&path, &sets).expect("the shipped config is valid")
}

/// One drone, one target, a fixed layout on 5x5 (the start 6 moves from the target): 60 training
/// episodes of 30 steps after 30 random ones. A random policy almost never ends an episode on the target;
/// the trained one must in at least 90% of the test episodes.
#[test]
fn single_drone_learns_a_fixed_layout() {
    let cfg = config(
        "drone-single.toml",
        &[
            "drone.grid=5",
            "drone.fixed_targets=[4, 4]",
            "drone.fixed_starts=[1, 1]",
            "drone.episode_steps=30",
            "drone_train.pretrain_episodes=30",
            "drone_train.train_episodes=60",
            "drone_train.eval_episodes=20",
            "dqn.target_update_interval=200",
        ],
    );
    let random = drone::evaluate(&cfg.drone_params(), View::Distributed, Policy::Random, 50, 3).unwrap();
    assert!(random.success_rate < 0.3, "random: {random:?}");
    let trained = drone::train_with_eval(&cfg, &mut |_| {}).unwrap();
    assert!(trained.eval.success_rate >= 0.9, "trained: {:?}", trained.eval);
    assert!(trained.eval.mean_reward_per_step > 0.5);
}

#[test]
fn the_same_seed_trains_the_same_swarm_model() {
    let sets = [
        "drone_train.pretrain_episodes=3",
        "drone_train.train_episodes=4",
        "drone_train.eval_episodes=3",
        "drone.episode_steps=20",
        "replay.kind=prioritized_bucketed",
    ];
    let a = drone::train_with_eval(&config("drone-swarm-distributed.toml", &sets), &mut |_| {}).unwrap();
    let b = drone::train_with_eval(&config("drone-swarm-distributed.toml", &sets), &mut |_| {}).unwrap();
    assert_eq!(a.outcome.final_params, b.outcome.final_params);
    assert_eq!(
        (a.eval.returns.clone(), a.eval.success_rate),
        (b.eval.returns.clone(), b.eval.success_rate)
    );
    // A distributed model trained with 2 drones runs with 3; a centralized one refuses another count.
    let mut three = config("drone-swarm-distributed.toml", &sets);
    three.drone.drones = 3;
    drone::evaluate_params(&three, &a.spec, &a.outcome.final_params, 2).unwrap();
    let c = drone::train_with_eval(&config("drone-swarm-centralized.toml", &sets), &mut |_| {}).unwrap();
    assert_eq!(c.spec.output_size(), 25);
    let mut three = config("drone-swarm-centralized.toml", &sets);
    three.drone.drones = 3;
    let e = drone::evaluate_params(&three, &c.spec, &c.outcome.final_params, 2).unwrap_err();
    assert!(e.to_string().contains("centralized model runs only"), "{e}");
}

#[test]
fn n_step_returns_train_the_swarm_and_a_zero_n_is_refused() {
    let sets = [
        "drone_train.pretrain_episodes=3",
        "drone_train.train_episodes=4",
        "drone_train.eval_episodes=3",
        "drone.episode_steps=20",
        "drone_train.n_step=3",
    ];
    let a = drone::train_with_eval(&config("drone-swarm-distributed.toml", &sets), &mut |_| {}).unwrap();
    let b = drone::train_with_eval(&config("drone-swarm-distributed.toml", &sets), &mut |_| {}).unwrap();
    assert_eq!(a.outcome.final_params, b.outcome.final_params);
    // The 3-step targets change what it learns from the same data.
    let one =
        drone::train_with_eval(&config("drone-swarm-distributed.toml", &sets[..4]), &mut |_| {}).unwrap();
    assert_ne!(a.outcome.final_params, one.outcome.final_params);

    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/drone-swarm-distributed.toml");
    let e = config::load(&path, &["drone_train.n_step=0".to_string()]).unwrap_err();
    assert!(e.to_string().contains("drone_train.n_step"), "{e}");
}

/// Stopped between episodes and resumed from the checkpoint (with its replay), a drone run ends with
/// exactly the weights and test of the run that was never stopped: the world, the generator, the
/// episode record and the replay all continue. A checkpoint without its world is refused.
#[test]
fn a_stopped_and_resumed_drone_run_ends_exactly_as_the_uninterrupted_one() {
    use hive_learner::LearnError;
    use hive_learner::checkpoint::{self, Saver};
    let sets = [
        "drone_train.pretrain_episodes=3",
        "drone_train.train_episodes=8",
        "drone_train.eval_episodes=3",
        "drone.episode_steps=20",
        "dqn.checkpoint_replay=true",
    ];
    let cfg = config("drone-swarm-distributed.toml", &sets);
    let whole = drone::train_with_eval(&cfg, &mut |_| {}).unwrap();
    let dir = std::env::temp_dir().join(format!("hive-drone-resume-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let calls = std::cell::Cell::new(0);
    let stop = || {
        calls.set(calls.get() + 1);
        calls.get() > 5 // before the 6th episode
    };
    let stopped = drone::train_from(&cfg, None, &mut Saver::new(&dir, 0.0), &stop, &mut |_| {});
    assert!(matches!(stopped, Err(LearnError::Stopped)), "{:?}", stopped.err());
    let mut ckpt = checkpoint::read(&checkpoint::latest(&dir).unwrap()).unwrap();
    assert_eq!(ckpt.env_steps, 5 * 20, "five finished episodes");
    let resumed =
        drone::train_from(&cfg, Some(&ckpt), &mut Saver::disabled(), &|| false, &mut |_| {}).unwrap();
    assert!(
        resumed.outcome.final_params == whole.outcome.final_params,
        "the weights went another way"
    );
    assert_eq!(resumed.eval.returns, whole.eval.returns);
    assert_eq!(resumed.outcome.env_steps, whole.outcome.env_steps);

    ckpt.actors.clear();
    let err = drone::train_from(&cfg, Some(&ckpt), &mut Saver::disabled(), &|| false, &mut |_| {})
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(err.contains("drone world state"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
