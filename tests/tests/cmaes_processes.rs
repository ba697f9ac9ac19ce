//! CMA-ES over actor processes, with an actor killed (`kill -9`) mid-run: the supervisor restarts it,
//! the others score its candidates meanwhile, and every generation is told exactly once with all its
//! fitnesses, so the run is the very run one actor thread makes.

use hive_tests::*;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// 8 candidates of a 3-4-1 policy, 8 episodes each: 12,800 env steps a generation, ~230 generations.
const SETS: &[&str] = &[
    "cmaes.popsize=8",
    "cmaes.episodes=8",
    "cmaes.hidden=[4]",
    "eval_episodes=3",
    "total_steps=3000000",
];

fn train(dir: &str, extra: &[&str]) -> Command {
    let mut c = Command::new(hive_bin());
    c.arg("train")
        .arg(format!(
            "{}/../configs/pendulum-cmaes.toml",
            env!("CARGO_MANIFEST_DIR")
        ))
        .args(["-q", "--run-dir", dir])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    for s in SETS {
        c.args(["--set", s]);
    }
    c
}

/// `metrics.csv` without the columns that depend on timing: the clock, which actor's score came
/// first (`stale_batches`: scores dropped), how many actors were alive, what the kill lost in flight.
fn learned(dir: &str) -> Vec<String> {
    let csv = std::fs::read_to_string(format!("{dir}/metrics.csv")).expect("metrics.csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let timing = [
        "wall_s",
        "charts/SPS",
        "charts/stale_batches",
        "charts/actors_alive",
        "charts/lost_batches",
    ];
    let keep: Vec<bool> = header
        .iter()
        .map(|h| !(timing.contains(h) || h.starts_with("time/")))
        .collect();
    lines
        .map(|l| {
            l.split(',')
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(c, _)| c)
                .collect::<Vec<_>>()
                .join(",")
        })
        .collect()
}

#[test]
fn a_killed_actors_candidates_are_scored_by_the_others_and_the_run_is_unchanged() {
    let (dp, dt) = (tmp_dir("cmaes", "kill9"), tmp_dir("cmaes", "thread"));
    let child = train(&dp, &["--actors", "3"]).spawn().unwrap();
    let actors = wait_children(child.id(), "train-actor", 3);
    assert_eq!(actors.len(), 3);
    // Kill once a few generations are told, with most of the run to go.
    let t0 = Instant::now();
    let rows = || std::fs::read_to_string(format!("{dp}/metrics.csv")).map_or(0, |m| m.lines().count());
    while rows() < 10 && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(20));
    }
    let victim = *actors
        .iter()
        .find(|&&p| cmdline(p).contains("--id 0 "))
        .expect("actor 0");
    send_signal(victim, libc::SIGKILL);
    let out = wait_output(child, Duration::from_secs(300)).expect("training finished");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("actor 0 exited unexpectedly (signal 9)"), "{err}");
    let p = last_json(&out.stdout).expect("summary");
    // At most the killed actor's scores in flight (its 2 credits) are lost on the way; its
    // candidates are scored again, so no generation misses one.
    assert!(p["lost_batches"].as_u64().unwrap() <= 2, "{p}");

    let out = train(&dt, &["--set", "actors=1"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let t = last_json(&out.stdout).expect("summary");
    assert_eq!(learned(&dp), learned(&dt), "the killed actor changed the run");
    assert_eq!(p["eval_return_mean"], t["eval_return_mean"]);
    assert_eq!(p["env_steps"], t["env_steps"]);
}
