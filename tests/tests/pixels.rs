//! Pixels end to end through `hive train`: PPO with the Nature CNN (`ppo.network = "nature_cnn"`) on
//! the test env DotCenter-v0, whose u8 frames go from the env through the rollout's u8 columns to the
//! network's input packing. Two actor threads and two actor processes (sync mode) train exactly alike,
//! learn the task, and the final checkpoint evaluates. (That the columns are one byte per pixel is
//! checked where the layout is built: `hive_actor::ppo_actor`'s tests.)

use hive_tests::*;
use std::process::Command;

fn tmp(name: &str) -> TempDir {
    tmp_dir("pixels", name)
}

/// `hive <args>`, which must succeed; its JSON summary line.
fn hive(args: &[&str]) -> serde_json::Value {
    let out = Command::new(hive_bin()).args(args).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    last_json(&out.stdout).expect("summary line")
}

#[test]
fn ppo_learns_from_u8_frames_with_the_nature_cnn_in_process_and_over_two_actor_processes() {
    let cfg = format!("{}/../configs/dot-center-ppo.toml", env!("CARGO_MANIFEST_DIR"));
    let (dt, dp) = (tmp("threads"), tmp("processes"));
    let t = hive(&[
        "train",
        &cfg,
        "--set",
        "actors=2",
        "--set",
        "num_envs=4",
        "-q",
        "--run-dir",
        &dt,
    ]);
    let p = hive(&[
        "train",
        &cfg,
        "--actors",
        "2",
        "--envs-per-actor",
        "4",
        "-q",
        "--run-dir",
        &dp,
    ]);
    assert_eq!(
        (t["transport"].as_str(), p["transport"].as_str()),
        (Some("threads"), Some("processes"))
    );
    assert_eq!(metrics(&dt).len(), 4, "4096 steps of 2 x 4 envs x 128: 4 updates");
    assert_eq!(
        metrics(&dp),
        metrics(&dt),
        "processes and threads trained differently"
    );
    assert_eq!(p["eval_return_mean"], t["eval_return_mean"], "{p}\n{t}");
    assert_eq!(p["lost_batches"], 0, "{p}");
    // A random walk scores about 0.1-0.3 (and often never arrives); walking straight to the centre
    // scores 1 + 0.1 per cell of the start's distance (1.66 on the evaluation's starts).
    let learnt = t["eval_return_mean"].as_f64().unwrap();
    assert!(learnt >= 1.5, "the dot task is not learnt in 4096 steps: {t}");

    let ckpt = p["checkpoint"].as_str().expect("a final checkpoint");
    let e = hive(&["eval", ckpt, "--episodes", "10", "-q"]);
    assert_eq!(e["env"], "DotCenter-v0");
    assert_eq!(e["return_mean"], p["eval_return_mean"], "{e}");
    assert_eq!(e["success_rate"], 1.0, "{e}");
    for d in [dt, dp] {
        let _ = std::fs::remove_dir_all(d);
    }
}

/// A short PPO run on an FPS level (configs/fps-basic.toml, two frames stacked, frame skip 4) in-process
/// and over two actor processes: the (100, 160, 2) u8 frames go through the rollout columns and the
/// Nature CNN's packing, both transports train alike, nothing is lost, and the numbers are Basic's.
/// Not a learning threshold: 512 steps are far too few. (Rollouts of 32 steps keep it short; the
/// actors beat their heartbeat during a rollout too, so a longer one would not be taken for hung.)
#[test]
fn ppo_runs_on_an_fps_level_with_a_frame_stack_in_process_and_over_two_actor_processes() {
    let cfg = format!("{}/../configs/fps-basic.toml", env!("CARGO_MANIFEST_DIR"));
    let (dt, dp) = (tmp("fps-threads"), tmp("fps-processes"));
    let sets = [
        "total_steps=512",
        "eval_episodes=3",
        "fps.frame_stack=2",
        "fps.frame_skip=4",
        "ppo.n_steps=32",
        "ppo.epochs=1",
    ];
    let run = |extra: &[&str], dir: &str| {
        let mut a = vec!["train", &cfg];
        for s in &sets {
            a.extend(["--set", s]);
        }
        a.extend(extra);
        a.extend(["-q", "--run-dir", dir]);
        hive(&a)
    };
    let t = run(&["--set", "actors=2", "--set", "num_envs=2"], &dt);
    let p = run(&["--actors", "2", "--envs-per-actor", "2"], &dp);
    assert_eq!(
        (t["transport"].as_str(), p["transport"].as_str()),
        (Some("threads"), Some("processes"))
    );
    assert_eq!(metrics(&dt).len(), 4, "512 steps of 2 x 2 envs x 32: 4 updates");
    assert_eq!(
        metrics(&dp),
        metrics(&dt),
        "processes and threads trained differently"
    );
    assert_eq!(p["lost_batches"], 0, "{p}");
    assert_eq!(p["eval_return_mean"], t["eval_return_mean"], "{p}\n{t}");
    // Basic's returns lie between 75 steps of -4 with a miss every 2 (about -500) and a kill at once (+99).
    let r = t["eval_return_mean"].as_f64().unwrap();
    assert!((-600.0..=100.0).contains(&r), "{t}");
    let e = hive(&["eval", p["checkpoint"].as_str().unwrap(), "-q"]);
    assert_eq!(e["return_mean"], p["eval_return_mean"], "{e}");
    assert!(
        e["kills"].as_f64().is_some_and(|k| (0.0..=1.0).contains(&k)),
        "{e}"
    );
    for d in [dt, dp] {
        let _ = std::fs::remove_dir_all(d);
    }
}
