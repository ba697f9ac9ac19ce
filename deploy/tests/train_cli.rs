//! The real `hive train` and `hive config` binaries: the run directory, the summary line, config errors.

use std::process::Command;

fn hive(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hive"))
        .args(args)
        .output()
        .expect("run hive")
}

fn configs(file: &str) -> String {
    format!("{}/../configs/{file}", env!("CARGO_MANIFEST_DIR"))
}

fn tmp_dir(name: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("hive-test-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d
}

#[test]
fn train_writes_a_run_directory_and_one_json_summary() {
    let dir = tmp_dir("train");
    let out = hive(&[
        "train",
        &configs("cartpole-ppo.toml"),
        "--steps",
        "2048",
        "--seed",
        "3",
        "--run-dir",
        dir.to_str().unwrap(),
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let stdout = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 1, "stdout is exactly the summary line: {stdout}");
    let s: serde_json::Value = serde_json::from_str(lines[0]).unwrap();
    for key in [
        "env_steps",
        "wall_s",
        "steps_per_s",
        "eval_return_mean",
        "eval_return_std",
        "eval_episodes",
    ] {
        assert!(s[key].is_number(), "{key} in {s}");
    }
    assert!(s.get("first_step_mean100_at").is_some(), "{s}");
    assert_eq!(s["env_steps"], 2048);
    assert_eq!(s["seed"], 3);
    assert_eq!(s["eval_episodes"], 10);
    for f in ["config.toml", "metrics.csv", "summary.json"] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let events = std::fs::read_dir(&dir).unwrap().filter_map(|e| e.ok()).any(|e| {
        e.file_name()
            .to_string_lossy()
            .starts_with("events.out.tfevents.")
    });
    assert!(events, "no TensorBoard event file");
    // The resolved config holds every key, with the --seed override applied.
    let resolved = std::fs::read_to_string(dir.join("config.toml")).unwrap();
    assert!(
        resolved.contains("seed = 3") && resolved.contains("[dqn]"),
        "{resolved}"
    );
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    assert_eq!(
        csv.lines().count(),
        1 + 8,
        "a header and one row per update (2048 / 256)"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn config_errors_name_the_key_and_what_is_allowed() {
    let out = hive(&[
        "train",
        &configs("cartpole-ppo.toml"),
        "--set",
        "ppo.learnig_rate=0.1",
    ]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("unknown config key `ppo.learnig_rate`"), "{err}");
    assert!(err.contains("did you mean `ppo.learning_rate`"), "{err}");

    let out = hive(&["train", "--set", "ppo.gamma=2"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("`ppo.gamma` = 2 is out of range: expected a float in [0, 1]"),
        "{err}"
    );

    let out = hive(&["train", "--set", "num_envs=many"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("`num_envs` = \"many\": expected an integer"),
        "{err}"
    );

    let out = hive(&["train", "--set", "env=CartPole-v9", "--steps", "100"]);
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("unknown environment `CartPole-v9`") && err.contains("CartPole-v1"),
        "{err}"
    );

    let out = hive(&["train", "/nonexistent/x.toml"]);
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cannot read config `/nonexistent/x.toml`"));
}

#[test]
fn config_keys_and_show_print_every_key() {
    let out = hive(&["config", "keys"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for key in [
        "ppo.clip_coef",
        "ppo.kl_adaptive_lr",
        "dqn.target_update_interval",
        "total_steps",
    ] {
        assert!(text.contains(key), "{key} missing from `hive config keys`");
    }
    let out = hive(&[
        "config",
        "show",
        &configs("cartpole-dqn.toml"),
        "--set",
        "dqn.gamma=0.5",
    ]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.contains("algo = \"dqn\"") && text.contains("gamma = 0.5"),
        "{text}"
    );
}

/// The progress line of `hive train` (plain lines when stderr is not a terminal) carries the policy lag
/// and the actors alive, as the trainer reports them.
#[test]
fn train_progress_lines_show_steps_rate_return_lag_and_actors_alive() {
    let dir = tmp_dir("train-progress");
    let out = Command::new(env!("CARGO_BIN_EXE_hive"))
        .args(["train", &configs("cartpole-ppo.toml"), "--steps", "2048"])
        .args(["--run-dir", dir.to_str().unwrap()])
        .env("HIVE_PROGRESS_EVERY", "0.000001")
        .output()
        .expect("run hive");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let line = err
        .lines()
        .find(|l| l.starts_with("train: 2048/2048 (100%) "))
        .unwrap_or_else(|| panic!("no progress line at the last update: {err}"));
    for part in [
        " steps/s, return (last 100) ",
        ", policy lag 0.0",
        ", actors alive 1",
    ] {
        assert!(line.contains(part), "`{part}` missing: {line}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// DQN's metrics.csv has the columns PPO's has about the actors: policy lag (mean, min, max), lost and
/// stale batches, actors alive; in-process they are 0 and 1, and said so, not left empty.
#[test]
fn dqn_metrics_have_the_policy_lag_and_batch_columns() {
    let dir = tmp_dir("dqn-metrics");
    let out = hive(&[
        "train",
        &configs("cartpole-dqn.toml"),
        "--steps",
        "1536",
        "--set",
        "dqn.gradient_steps=4",
        "--set",
        "eval_episodes=1",
        "--run-dir",
        dir.to_str().unwrap(),
        "--quiet",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert!(!rows.is_empty(), "{csv}");
    for (name, value) in [
        ("charts/policy_lag", "0"),
        ("charts/policy_lag_min", "0"),
        ("charts/policy_lag_max", "0"),
        ("charts/lost_batches", "0"),
        ("charts/stale_batches", "0"),
        ("charts/actors_alive", "1"),
    ] {
        let i = header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("{name} missing from {header:?}"));
        assert!(rows.iter().all(|r| r[i] == value), "{name}: {csv}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

/// `hive train --resume` refuses what it cannot continue, naming the problem: a run directory without
/// checkpoints, a truncated checkpoint, another network shape, a finished budget.
#[test]
fn resume_refuses_what_it_cannot_continue() {
    let dir = tmp_dir("resume-bad");
    let d = dir.to_str().unwrap();
    let out = hive(&[
        "train",
        &configs("cartpole-ppo.toml"),
        "--steps",
        "1024",
        "-q",
        "--run-dir",
        d,
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let refused = |args: &[&str], needle: &str| {
        let out = hive(args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} was accepted");
        assert!(
            err.contains(needle),
            "{args:?}: stderr does not say `{needle}`:\n{err}"
        );
    };
    refused(&["train", "--resume", d], "already holds 1024 env steps");
    refused(
        &[
            "train",
            "--resume",
            d,
            "--steps",
            "4096",
            "--set",
            "ppo.hidden=[32]",
        ],
        "network",
    );
    let ckpt = dir.join("checkpoints/final.ckpt");
    let bytes = std::fs::read(&ckpt).unwrap();
    std::fs::write(&ckpt, &bytes[..bytes.len() / 2]).unwrap();
    refused(&["train", "--resume", d, "--steps", "4096"], "truncated");
    std::fs::remove_file(&ckpt).unwrap();
    refused(&["train", "--resume", d, "--steps", "4096"], "no checkpoint");
    refused(
        &["train", "--resume", "/nonexistent/run", "--steps", "4096"],
        "/nonexistent/run",
    );
    let _ = std::fs::remove_dir_all(&dir);
}

/// Issue 15: `--run-dir` naming a directory that holds a run is refused before anything in it is
/// written (its config.toml was overwritten before the refusal).
#[test]
fn a_run_dir_that_holds_a_run_is_refused_before_anything_is_written() {
    let dir = tmp_dir("taken");
    let d = dir.to_str().unwrap();
    let first = hive(&[
        "train",
        &configs("cartpole-ppo.toml"),
        "--steps",
        "512",
        "-q",
        "--run-dir",
        d,
    ]);
    assert!(
        first.status.success(),
        "{}",
        String::from_utf8_lossy(&first.stderr)
    );
    let snapshot = |dir: &std::path::Path| {
        let mut files: Vec<(String, Vec<u8>)> = std::fs::read_dir(dir)
            .unwrap()
            .flatten()
            .filter(|e| e.path().is_file())
            .map(|e| {
                (
                    e.file_name().to_string_lossy().into_owned(),
                    std::fs::read(e.path()).unwrap(),
                )
            })
            .collect();
        files.sort();
        files
    };
    let before = snapshot(&dir);
    let again = hive(&[
        "train",
        &configs("cartpole-ppo.toml"),
        "--steps",
        "512",
        "--seed",
        "9",
        "-q",
        "--run-dir",
        d,
    ]);
    let stderr = String::from_utf8_lossy(&again.stderr);
    assert!(!again.status.success());
    assert!(
        stderr.contains("holds a run already") && stderr.contains("--resume"),
        "{stderr}"
    );
    assert!(snapshot(&dir) == before, "the refused run changed the directory");
    let _ = std::fs::remove_dir_all(&dir);
}
