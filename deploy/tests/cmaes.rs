//! `algo = "cmaes"` end to end: configs/pendulum-cmaes.toml made small (8 candidates of a 3-4-1
//! policy, 2 episodes each: 3200 env steps a generation). Whichever actors score the candidates —
//! one thread, three threads, two actor processes — the strategy sees the same fitnesses in the same
//! order, so the runs are one run; a run stopped by a signal or extended from its final checkpoint
//! continues it bit for bit; `hive eval` of the result reproduces the training's evaluation.

use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::process::Command;

use hive_common::config::{self, Config};
use hive_deploy::in_process;
use hive_learner::checkpoint::{self, Saver};
use hive_learner::{LearnError, UpdateReport};

const SMALL: &[&str] = &[
    "cmaes.popsize=8",
    "cmaes.episodes=2",
    "cmaes.hidden=[4]",
    "eval_episodes=3",
];

fn file() -> String {
    format!("{}/../configs/pendulum-cmaes.toml", env!("CARGO_MANIFEST_DIR"))
}

fn sets(more: &[&str]) -> Vec<String> {
    SMALL.iter().chain(more).map(|s| s.to_string()).collect()
}

fn config(more: &[&str]) -> Config {
    config::load(Path::new(&file()), &sets(more)).expect("the shipped config is valid")
}

fn tmp(name: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hive-cmaes-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

/// A report's scalars that the strategy decides (not the clock, nor which actor's score came first).
fn learned(r: &UpdateReport) -> Vec<(&'static str, f64)> {
    let timed = |k: &str| {
        k == "charts/SPS"
            || k == "charts/stale_batches"
            || k == "charts/actors_alive"
            || k.starts_with("time/")
    };
    r.scalars.iter().copied().filter(|(k, _)| !timed(k)).collect()
}

fn hive(args: &[&str]) -> serde_json::Value {
    let out = Command::new(env!("CARGO_BIN_EXE_hive"))
        .args(args)
        .output()
        .expect("run hive");
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8_lossy(&out.stdout);
    serde_json::from_str(stdout.lines().last().expect("a JSON line")).expect("the summary line")
}

fn train_args<'a>(dir: &'a Path, sets: &'a [String], extra: &[&'a str]) -> Vec<&'a str> {
    let file: &'static str = Box::leak(file().into_boxed_str());
    let mut args = vec!["train", file, "-q", "--run-dir", dir.to_str().unwrap()];
    args.extend(extra);
    for s in sets {
        args.extend(["--set", s.as_str()]);
    }
    args
}

/// `metrics.csv`'s columns the strategy decides, as text (see [`learned`]).
fn learned_columns(dir: &Path) -> Vec<String> {
    let text = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<bool> = header
        .iter()
        .map(|h| {
            !(*h == "wall_s"
                || *h == "charts/SPS"
                || *h == "charts/stale_batches"
                || *h == "charts/actors_alive"
                || h.starts_with("time/"))
        })
        .collect();
    std::iter::once(lines.clone().count().to_string())
        .chain(lines.map(|l| {
            l.split(',')
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(c, _)| c)
                .collect::<Vec<_>>()
                .join(",")
        }))
        .collect()
}

fn final_weights(dir: &Path) -> Vec<f32> {
    checkpoint::read(&dir.join("checkpoints").join(checkpoint::FINAL_NAME))
        .unwrap()
        .weights
}

#[test]
fn one_thread_three_threads_and_two_actor_processes_give_the_same_run() {
    let cfg = config(&["total_steps=16000"]);
    let run = |actors: &str| {
        let cfg = config(&["total_steps=16000", actors]);
        let mut reports = Vec::new();
        let outcome = in_process::train(&cfg, &mut |r| reports.push(learned(r))).unwrap();
        (reports, outcome.final_params, outcome.eval_returns)
    };
    let (one, three) = (run("actors=1"), run("actors=3"));
    assert_eq!(one.0.len(), 5, "five generations of 3200 steps");
    let sigma = |r: &Vec<(&str, f64)>| r.iter().find(|s| s.0 == "cmaes/sigma").unwrap().1;
    assert_ne!(sigma(&one.0[0]), sigma(&one.0[4]), "the step size adapts");
    assert_eq!(one, three, "three actor threads ran another run than one");
    assert_eq!(cfg.run.actors, 2);

    // Two actor processes, and one thread, through `hive train`.
    let (procs, thread) = (tmp("processes"), tmp("thread"));
    let s = sets(&["total_steps=16000"]);
    let p = hive(&train_args(&procs, &s, &["--actors", "2"]));
    assert_eq!(p["transport"], "processes");
    assert_eq!(p["lost_batches"], 0, "{p}");
    let one_thread = sets(&["total_steps=16000", "actors=1"]);
    let t = hive(&train_args(&thread, &one_thread, &[]));
    assert_eq!(learned_columns(&procs), learned_columns(&thread));
    assert_eq!(final_weights(&procs), final_weights(&thread));
    assert_eq!(
        final_weights(&thread)[..],
        one.1[..],
        "the binary runs what the library runs"
    );
    assert_eq!(p["eval_return_mean"], t["eval_return_mean"]);

    // `hive eval` of the run is its training's final evaluation.
    let eval = hive(&["eval", procs.to_str().unwrap(), "--quiet"]);
    assert_eq!(eval["return_mean"], p["eval_return_mean"]);
    for d in [procs, thread] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn a_stopped_run_resumed_from_its_checkpoint_ends_as_the_uninterrupted_one() {
    let cfg = config(&["total_steps=19200"]);
    let whole = in_process::train(&cfg, &mut |_| {}).unwrap();

    let dir = tmp("resume");
    // A "signal" arrives after the third generation was told, while the fourth is being scored.
    let stop_now = Cell::new(false);
    let stopped = in_process::train_cmaes(
        &cfg,
        None,
        &mut Saver::new(&dir, 0.0),
        &|| stop_now.get(),
        &mut |r| stop_now.set(r.update == 3),
    );
    assert!(matches!(stopped, Err(LearnError::Stopped)), "{stopped:?}");
    let ckpt = checkpoint::read(&checkpoint::latest(&dir).unwrap()).unwrap();
    assert_eq!((ckpt.updates, ckpt.env_steps), (3, 9600));
    assert!(ckpt.replay.is_some(), "the strategy is checkpointed");

    let mut updates = Vec::new();
    let resumed = in_process::train_cmaes(&cfg, Some(&ckpt), &mut Saver::disabled(), &|| false, &mut |r| {
        updates.push(r.update)
    })
    .unwrap();
    assert_eq!(updates, [4, 5, 6]);
    assert_eq!(resumed.final_params, whole.final_params);
    assert_eq!(resumed.eval_returns, whole.eval_returns);
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn a_run_over_processes_extended_from_its_final_checkpoint_ends_as_the_longer_run() {
    let (short, long) = (tmp("short"), tmp("long"));
    let s = sets(&["total_steps=9600"]);
    hive(&train_args(&short, &s, &["--actors", "2"]));
    let extended = hive(&[
        "train",
        "-q",
        "--resume",
        short.to_str().unwrap(),
        "--steps",
        "19200",
    ]);
    assert_eq!(extended["resumed_from_step"], 9600, "{extended}");
    let l = sets(&["total_steps=19200"]);
    let whole = hive(&train_args(&long, &l, &["--actors", "2"]));
    assert_eq!(final_weights(&short), final_weights(&long));
    assert_eq!(learned_columns(&short), learned_columns(&long));
    assert_eq!(extended["eval_return_mean"], whole["eval_return_mean"]);
    for d in [short, long] {
        let _ = std::fs::remove_dir_all(d);
    }
}

#[test]
fn the_cmaes_section_refuses_unknown_keys_naming_the_allowed_ones() {
    let e = config::load(Path::new(&file()), &["cmaes.sigma=0.3".to_string()]).unwrap_err();
    let text = e.to_string();
    assert!(text.contains("cmaes.sigma0"), "{text}");
    assert!(
        text.contains("cmaes.popsize") && text.contains("cmaes.episodes"),
        "{text}"
    );
    let doubled = format!(
        "{}/../configs/double-pendulum-cmaes.toml",
        env!("CARGO_MANIFEST_DIR")
    );
    let cfg = config::load(Path::new(&doubled), &[]).expect("the shipped config is valid");
    assert_eq!(cfg.run.algo, "cmaes");
    assert!(hive_learner::cmaes_policy::network(&cfg).is_ok());
}
