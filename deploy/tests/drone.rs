//! The drone DQN (its algorithm over the DQN actor thread) learns a small world in seconds, and a run
//! is reproducible from its config and seed.

use hive_common::config::{self, Config};
use hive_deploy::in_process;
use hive_learner::checkpoint::Saver;
use hive_learner::drone::{self, Policy, TrainedDrone, View};
use hive_learner::{LearnError, UpdateReport};

/// Train `cfg` in one process with no checkpoints.
fn train_with_eval(
    cfg: &Config,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<TrainedDrone, LearnError> {
    in_process::train_drone(cfg, None, &mut Saver::disabled(), &|| false, on_update)
}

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
    let mut reports = Vec::new();
    let trained = train_with_eval(&cfg, &mut |r| reports.push(r.clone())).unwrap();
    assert!(trained.eval.success_rate >= 0.9, "trained: {:?}", trained.eval);
    assert!(trained.eval.mean_reward_per_step > 0.5);
    // The training part only (the pre-training set is the learner's), a report every 10 episodes,
    // the episodes and their success counted from the records the actor sent.
    assert_eq!(trained.outcome.env_steps, 60 * 30);
    assert_eq!(reports.len(), 6);
    let get = |r: &UpdateReport, k: &str| r.scalars.iter().find(|s| s.0 == k).map(|s| s.1);
    let last = reports.last().unwrap();
    assert_eq!(get(last, "charts/episodes"), Some(60.0));
    assert_eq!(get(last, "charts/episodic_length"), Some(30.0));
    let success = get(last, "charts/success_rate_100").unwrap();
    assert!(success > 0.5, "training success (last 60 episodes) {success}");
    assert!((get(last, "charts/epsilon").unwrap() - cfg.drone_train.eps_final).abs() < 1e-12);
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
    let a = train_with_eval(&config("drone-swarm-distributed.toml", &sets), &mut |_| {}).unwrap();
    let b = train_with_eval(&config("drone-swarm-distributed.toml", &sets), &mut |_| {}).unwrap();
    assert_eq!(a.outcome.final_params, b.outcome.final_params);
    assert_eq!(
        (a.eval.returns.clone(), a.eval.success_rate),
        (b.eval.returns.clone(), b.eval.success_rate)
    );
    // A distributed model trained with 2 drones runs with 3; a centralized one refuses another count.
    let mut three = config("drone-swarm-distributed.toml", &sets);
    three.drone.drones = 3;
    drone::evaluate_params(&three, &a.spec, &a.outcome.final_params, 2).unwrap();
    let c = train_with_eval(&config("drone-swarm-centralized.toml", &sets), &mut |_| {}).unwrap();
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
    let a = train_with_eval(&config("drone-swarm-distributed.toml", &sets), &mut |_| {}).unwrap();
    let b = train_with_eval(&config("drone-swarm-distributed.toml", &sets), &mut |_| {}).unwrap();
    assert_eq!(a.outcome.final_params, b.outcome.final_params);
    // The 3-step targets change what it learns from the same data.
    let one = train_with_eval(&config("drone-swarm-distributed.toml", &sets[..4]), &mut |_| {}).unwrap();
    assert_ne!(a.outcome.final_params, one.outcome.final_params);

    let path =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/drone-swarm-distributed.toml");
    let e = config::load(&path, &["drone_train.n_step=0".to_string()]).unwrap_err();
    assert!(e.to_string().contains("drone_train.n_step"), "{e}");
}

/// Stopped between episodes, or in the middle of one with 3-step returns, and resumed from the
/// checkpoint (with its replay), a drone run ends with exactly the weights, test and metrics of the
/// run that was never stopped: the actor's world and generator, the learner's n-step streams, the
/// episode record and the replay all continue. A checkpoint without its world is refused.
#[test]
fn a_stopped_and_resumed_drone_run_ends_exactly_as_the_uninterrupted_one() {
    // The feed asks before every collection (of train_freq = 2 env steps): 50 are five episodes.
    resumed_as_uninterrupted(50, "drone_train.n_step=1");
    resumed_as_uninterrupted(47, "drone_train.n_step=3");
}

fn resumed_as_uninterrupted(collections: usize, n_step: &str) {
    use hive_learner::checkpoint;
    let sets = [
        "drone_train.pretrain_episodes=3",
        "drone_train.train_episodes=8",
        "drone_train.eval_episodes=3",
        "drone.episode_steps=20",
        "dqn.checkpoint_replay=true",
        n_step,
    ];
    let cfg = config("drone-swarm-distributed.toml", &sets);
    let scalars = |r: &UpdateReport| {
        let kept = r.scalars.iter().filter(|s| !s.0.contains("SPS"));
        (
            r.env_steps,
            kept.map(|s| (s.0, s.1.to_bits())).collect::<Vec<_>>(),
        )
    };
    let mut whole_reports = Vec::new();
    let whole = train_with_eval(&cfg, &mut |r| whole_reports.push(scalars(r))).unwrap();
    let dir = std::env::temp_dir().join(format!("hive-drone-resume-{}-{collections}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let calls = std::cell::Cell::new(0);
    let stop = || {
        calls.set(calls.get() + 1);
        calls.get() > collections
    };
    let mut reports = Vec::new();
    let stopped = in_process::train_drone(&cfg, None, &mut Saver::new(&dir, 0.0), &stop, &mut |r| {
        reports.push(scalars(r))
    });
    assert!(matches!(stopped, Err(LearnError::Stopped)), "{:?}", stopped.err());
    let mut ckpt = checkpoint::read(&checkpoint::latest(&dir).unwrap()).unwrap();
    assert_eq!(
        ckpt.env_steps,
        2 * collections as u64,
        "the collections before the stop"
    );
    let resumed = in_process::train_drone(&cfg, Some(&ckpt), &mut Saver::disabled(), &|| false, &mut |r| {
        reports.push(scalars(r))
    })
    .unwrap();
    assert!(
        resumed.outcome.final_params == whole.outcome.final_params,
        "{n_step}: the weights went another way"
    );
    assert_eq!(resumed.eval.returns, whole.eval.returns);
    assert_eq!(resumed.outcome.env_steps, whole.outcome.env_steps);
    assert_eq!(reports, whole_reports, "{n_step}: the reports differ");

    ckpt.actors.clear();
    let err = in_process::train_drone(&cfg, Some(&ckpt), &mut Saver::disabled(), &|| false, &mut |_| {})
        .err()
        .map(|e| e.to_string())
        .unwrap_or_default();
    assert!(err.contains("drone world state"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}
