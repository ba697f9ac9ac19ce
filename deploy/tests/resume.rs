//! Stop and resume of PPO: the checkpoint a signal leaves holds exactly the learner's state after the
//! last finished update, and a resumed run continues from it (counters, weights, Adam, generator).

use std::cell::Cell;

use hive_common::config::{self, Config};
use hive_deploy::in_process;
use hive_learner::LearnError;
use hive_learner::checkpoint::{self, Saver};
use hive_learner::network;

fn config(sets: &[&str]) -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/cartpole-ppo.toml");
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    config::load(&path, &sets).expect("the shipped config is valid")
}

fn tmp(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("hive-resume-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// One update of cartpole-ppo is 8 envs x 32 steps = 256 env steps. Annealing is off, so the first
/// three updates of any run are the same three updates.
const BATCH: u64 = 256;

#[test]
fn a_stop_checkpoints_the_state_after_the_last_update_and_resume_goes_on_from_it() {
    let sets = ["ppo.anneal_lr=false", "ppo.anneal_clip=false", "eval_episodes=3"];
    let dir = tmp("stop");
    // A "signal" arrives while the 4th update's rollouts are being collected.
    let calls = Cell::new(0);
    let stop = || {
        calls.set(calls.get() + 1);
        calls.get() > 3
    };
    let cfg = config(&[&sets[..], &["total_steps=25600"]].concat());
    let mut saver = Saver::new(&dir, 0.0);
    let stopped = in_process::train_ppo(&cfg, None, &mut saver, &stop, &mut |_| {});
    assert!(matches!(stopped, Err(LearnError::Stopped)), "{stopped:?}");
    let ckpt = checkpoint::read(&checkpoint::latest(&dir).unwrap()).unwrap();
    assert_eq!((ckpt.updates, ckpt.env_steps), (3, 3 * BATCH));

    // The same three updates, run to completion, end with exactly these weights and optimiser.
    let three = in_process::train(&config(&[&sets[..], &["total_steps=768"]].concat()), &mut |_| {}).unwrap();
    assert_eq!(ckpt.weights, three.final_params, "weights after update 3");
    let adam = three.adam.as_ref().unwrap();
    assert_eq!(
        ckpt.adam.as_ref().unwrap().m,
        adam.moments().0,
        "Adam's first moment"
    );
    assert_eq!(ckpt.adam.as_ref().unwrap().steps, adam.steps());

    // Resumed, the run does the remaining updates only and counts from the checkpoint.
    let mut updates = Vec::new();
    let resumed = in_process::train_ppo(&cfg, Some(&ckpt), &mut Saver::disabled(), &|| false, &mut |r| {
        updates.push((r.update, r.env_steps))
    })
    .unwrap();
    assert_eq!(updates.first(), Some(&(4, 4 * BATCH)));
    assert_eq!(updates.last(), Some(&(100, 25_600)));
    assert_eq!(resumed.env_steps, 25_600);
    assert_eq!(resumed.updates, 100);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn resuming_a_finished_run_changes_nothing_and_evaluates_the_same() {
    let cfg = config(&["total_steps=2048", "eval_episodes=4"]);
    let done = in_process::train(&cfg, &mut |_| {}).unwrap();
    let ckpt = checkpoint::Checkpoint::from_outcome(&cfg, &network::id_for(&cfg).unwrap(), &done);
    // The final checkpoint is as complete as the ones a run writes on the way (a longer --steps
    // extends the run from it).
    assert!(ckpt.tracker.is_some() && ckpt.lr.is_some());
    assert_eq!(ckpt.actors.len(), 1);
    assert!(!ckpt.actors[0].state.is_empty());
    let again = in_process::train_ppo(&cfg, Some(&ckpt), &mut Saver::disabled(), &|| false, &mut |_| {
        panic!("no update is left to do")
    })
    .unwrap();
    assert_eq!(again.final_params, done.final_params);
    assert_eq!(again.eval_returns, done.eval_returns);
}

#[test]
fn a_checkpoint_of_another_algorithm_or_network_is_refused() {
    let cfg = config(&["total_steps=512"]);
    let done = in_process::train(&cfg, &mut |_| {}).unwrap();
    let mut ckpt = checkpoint::Checkpoint::from_outcome(&cfg, &network::id_for(&cfg).unwrap(), &done);
    ckpt.weights.pop();
    let err = in_process::train_ppo(&cfg, Some(&ckpt), &mut Saver::disabled(), &|| false, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("weights") && err.contains(&done.final_params.len().to_string()),
        "{err}"
    );
    ckpt.algo = "dqn".into();
    let err = in_process::train_ppo(&cfg, Some(&ckpt), &mut Saver::disabled(), &|| false, &mut |_| {})
        .unwrap_err()
        .to_string();
    assert!(err.contains("dqn"), "{err}");
}

fn dqn_config(sets: &[&str]) -> Config {
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/cartpole-dqn.toml");
    let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
    config::load(&path, &sets).expect("the shipped config is valid")
}

/// DQN: a stop checkpoints exactly the state after the finished rounds — weights, target, Adam and the
/// replay itself — and resume goes on from it. A constant epsilon makes the first part of a longer run
/// the same as a shorter run (the schedule otherwise scales with total_steps).
#[test]
fn dqn_stop_checkpoints_weights_target_and_replay_and_resume_goes_on() {
    let sets = [
        "dqn.exploration_initial_eps=0.2",
        "dqn.exploration_final_eps=0.2",
        "dqn.learning_starts=512",
        "dqn.gradient_steps=8",
        "dqn.checkpoint_replay=true",
        "eval_episodes=2",
    ];
    let dir = tmp("dqn-stop");
    // One batch of 256 env steps per call of stop(); the 7th call stops the run at 1536 steps.
    let calls = Cell::new(0);
    let stop = || {
        calls.set(calls.get() + 1);
        calls.get() > 6
    };
    let cfg = dqn_config(&[&sets[..], &["total_steps=4096"]].concat());
    let stopped = in_process::train_dqn(&cfg, None, &mut Saver::new(&dir, 0.0), &stop, &mut |_| {});
    assert!(matches!(stopped, Err(LearnError::Stopped)), "{stopped:?}");
    let ckpt = checkpoint::read(&checkpoint::latest(&dir).unwrap()).unwrap();
    assert_eq!(ckpt.env_steps, 1536);

    let short = in_process::train(
        &dqn_config(&[&sets[..], &["total_steps=1536"]].concat()),
        &mut |_| {},
    )
    .unwrap();
    assert_eq!(ckpt.updates, short.updates);
    assert_eq!(ckpt.weights, short.final_params, "online weights");
    assert_eq!(ckpt.target, short.target_params, "target network");
    assert_eq!(
        ckpt.adam.as_ref().unwrap().v,
        short.adam.as_ref().unwrap().moments().1
    );
    assert_eq!(ckpt.replay, short.replay, "the replay, transition for transition");
    assert!(
        ckpt.replay.as_ref().is_some_and(|r| r.len() > 1536 * 4 * 4),
        "it holds the transitions"
    );

    let mut steps = Vec::new();
    let resumed = in_process::train_dqn(&cfg, Some(&ckpt), &mut Saver::disabled(), &|| false, &mut |r| {
        steps.push((r.update, r.env_steps))
    })
    .unwrap();
    assert_eq!(
        steps.first(),
        Some(&(ckpt.updates + 1, 1792)),
        "the next round after the checkpoint's"
    );
    assert_eq!(resumed.env_steps, 4096);
    // A PPO checkpoint does not resume DQN.
    let ppo = in_process::train(&config(&["total_steps=512"]), &mut |_| {}).unwrap();
    let ppo_cfg = config(&["total_steps=512"]);
    let ppo_ckpt = checkpoint::Checkpoint::from_outcome(&ppo_cfg, &network::id_for(&ppo_cfg).unwrap(), &ppo);
    let err = in_process::train_dqn(
        &cfg,
        Some(&ppo_ckpt),
        &mut Saver::disabled(),
        &|| false,
        &mut |_| {},
    )
    .unwrap_err()
    .to_string();
    assert!(err.contains("ppo"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// The whole point of the actor parts of a checkpoint: stopped anywhere and resumed, a run ends with
/// exactly the weights (and evaluation) of the run that was never stopped — every actor's episodes,
/// sampler and normaliser and the learner's streams go on as if nothing happened. With annealing (the
/// default); then two actors with normalised observations and rewards and the KL-adaptive rate.
#[test]
fn a_stopped_and_resumed_run_ends_exactly_as_the_uninterrupted_one() {
    let variants: [&[&str]; 2] = [
        &["total_steps=5120", "eval_episodes=3"],
        &[
            "total_steps=5120",
            "eval_episodes=3",
            "actors=2",
            "ppo.norm_obs=true",
            "ppo.norm_reward=true",
            "ppo.anneal_lr=false",
            "ppo.kl_adaptive_lr=true",
        ],
    ];
    for sets in variants {
        let cfg = config(sets);
        // What every update reports about the training episodes (the last 100, how many so far).
        let episodes = |r: &hive_learner::UpdateReport| {
            let ep: Vec<String> = r
                .scalars
                .iter()
                .filter(|(k, _)| k.starts_with("charts/episod"))
                .map(|(k, v)| format!("{k}={v}"))
                .collect();
            (r.update, ep)
        };
        let mut whole_reports = Vec::new();
        let whole = in_process::train(&cfg, &mut |r| whole_reports.push(episodes(r))).unwrap();
        let dir = tmp("exact");
        let calls = Cell::new(0);
        let stop = || {
            calls.set(calls.get() + 1);
            calls.get() > 5
        };
        let stopped = in_process::train_ppo(&cfg, None, &mut Saver::new(&dir, 0.0), &stop, &mut |_| {});
        assert!(matches!(stopped, Err(LearnError::Stopped)), "{stopped:?}");
        let ckpt = checkpoint::read(&checkpoint::latest(&dir).unwrap()).unwrap();
        assert!(
            ckpt.updates > 0 && ckpt.updates < whole.updates,
            "{sets:?}: stopped mid-run"
        );
        assert_eq!(ckpt.actors.len(), cfg.run.actors, "{sets:?}: every actor's part");
        assert!(
            ckpt.actors
                .iter()
                .all(|a| !a.state.is_empty() && !a.stream.is_empty())
        );
        let mut reports = Vec::new();
        let resumed = in_process::train_ppo(&cfg, Some(&ckpt), &mut Saver::disabled(), &|| false, &mut |r| {
            reports.push(episodes(r))
        })
        .unwrap();
        assert_eq!(resumed.updates, whole.updates);
        assert_eq!(
            reports[..],
            whole_reports[ckpt.updates as usize..],
            "{sets:?}: the episode columns continue"
        );
        assert_eq!(resumed.first_step_mean100_at, whole.first_step_mean100_at);
        assert!(
            resumed.final_params == whole.final_params,
            "{sets:?}: the weights went another way"
        );
        assert_eq!(resumed.obs_stats, whole.obs_stats, "{sets:?}");
        assert_eq!(resumed.eval_returns, whole.eval_returns, "{sets:?}");
        let _ = std::fs::remove_dir_all(&dir);
    }
}

/// DQN too: with the replay in the checkpoint, a stopped and resumed run ends with exactly the
/// uninterrupted run's weights (every actor's envs and exploration generator continue): with one
/// actor thread, and with two in lockstep (Ape-X's per-actor rates, so the two explore apart).
#[test]
fn a_stopped_and_resumed_dqn_run_ends_exactly_as_the_uninterrupted_one() {
    let sets = [
        "dqn.learning_starts=512",
        "dqn.gradient_steps=8",
        "dqn.checkpoint_replay=true",
        "eval_episodes=2",
        "total_steps=4096",
    ];
    let variants: [&[&str]; 2] = [&[], &["actors=2", "dqn.apex_eps=true"]];
    for extra in variants {
        let cfg = dqn_config(&[&sets[..], extra].concat());
        let whole = in_process::train(&cfg, &mut |_| {}).unwrap();
        let dir = tmp("dqn-exact");
        let calls = Cell::new(0);
        let stop = || {
            calls.set(calls.get() + 1);
            calls.get() > 6
        };
        let stopped = in_process::train_dqn(&cfg, None, &mut Saver::new(&dir, 0.0), &stop, &mut |_| {});
        assert!(
            matches!(stopped, Err(LearnError::Stopped)),
            "{extra:?}: {stopped:?}"
        );
        let ckpt = checkpoint::read(&checkpoint::latest(&dir).unwrap()).unwrap();
        assert!(
            ckpt.updates > 0 && ckpt.updates < whole.updates,
            "{extra:?}: stopped mid-run"
        );
        assert_eq!(ckpt.actors.len(), cfg.run.actors, "{extra:?}: every actor's part");
        // The actors' states hold their envs' running episodes: DQN's learner keeps no stream of its own.
        assert!(
            ckpt.actors
                .iter()
                .all(|a| !a.state.is_empty() && a.stream.is_empty()),
            "{extra:?}"
        );
        let resumed =
            in_process::train_dqn(&cfg, Some(&ckpt), &mut Saver::disabled(), &|| false, &mut |_| {}).unwrap();
        assert_eq!(resumed.updates, whole.updates, "{extra:?}");
        assert!(
            resumed.final_params == whole.final_params,
            "{extra:?}: the weights went another way"
        );
        assert_eq!(resumed.target_params, whole.target_params, "{extra:?}");
        assert_eq!(resumed.eval_returns, whole.eval_returns, "{extra:?}");
        assert_eq!(
            resumed.tracker, whole.tracker,
            "{extra:?}: the episodes went another way"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
