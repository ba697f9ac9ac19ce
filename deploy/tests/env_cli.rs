//! The real `hive env` binary: exit codes, error messages, and output that parses.

use std::process::Command;

fn hive(args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_hive"))
        .args(args)
        .output()
        .expect("run hive")
}

#[test]
fn env_list_names_all_envs() {
    let out = hive(&["env", "list"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    for id in hive_common::env::registry::ids() {
        assert!(text.contains(id), "{text}");
    }
}

#[test]
fn env_trace_prints_one_json_line_per_step() {
    let out = hive(&[
        "env",
        "trace",
        "MountainCarContinuous-v0",
        "--seed",
        "5",
        "--actions",
        "-0.5,1.25,0",
    ]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 4);
    assert_eq!(lines[1]["t"], 1);
    assert_eq!(lines[1]["action"].as_f64(), Some(-0.5));
    assert_eq!(lines[3]["obs"].as_array().map(Vec::len), Some(2));
}

#[test]
fn unknown_env_fails_cleanly_naming_the_known_ids() {
    let out = hive(&["env", "trace", "CartPole-v0", "--seed", "1", "--actions", "1"]);
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(
        err.contains("unknown environment `CartPole-v0`") && err.contains("CartPole-v1"),
        "{err}"
    );
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn bad_action_fails_cleanly() {
    let out = hive(&["env", "trace", "Acrobot-v1", "--actions", "0,1,3"]);
    assert!(!out.status.success());
    let err = String::from_utf8(out.stderr).unwrap();
    assert!(err.contains("item 3") && err.contains("0..3"), "{err}");
}
