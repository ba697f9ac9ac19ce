//! The real `hive sweep`: trials as child processes, an overall progress display, the results table.

use std::process::Command;

#[test]
fn sweep_shows_trials_done_of_planned_and_writes_a_log_per_trial() {
    let dir = std::env::temp_dir().join(format!("hive-test-sweep-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let config = format!("{}/../configs/cartpole-ppo.toml", env!("CARGO_MANIFEST_DIR"));
    let out = Command::new(env!("CARGO_BIN_EXE_hive"))
        .args(["sweep", &config, "--param", "learning_rate=0.0001..0.001"])
        .args(["--rounds", "2", "--attempts", "3", "--set", "total_steps=4096"])
        .args(["--set", "eval_episodes=2", "--dir", dir.to_str().unwrap()])
        .env("HIVE_PROGRESS_EVERY", "0.05")
        .output()
        .expect("run hive");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    // 3 values in round 1, then 2 in the bracket around the best: 5 trials planned and run.
    let progress: Vec<&str> = stderr.lines().filter(|l| l.starts_with("sweep: ")).collect();
    assert!(
        progress
            .iter()
            .any(|l| l.contains("/5 (") && l.contains("round 1/2")),
        "{stderr}"
    );
    assert!(
        stderr.lines().any(|l| l.starts_with("sweep done: 5/5 (100%)")),
        "{stderr}"
    );
    let results = stderr
        .lines()
        .filter(|l| l.contains(" -> eval_return_mean "))
        .count();
    assert_eq!(results, 5, "{stderr}");
    for no in 1..=5 {
        let log = std::fs::read_to_string(dir.join(format!("trial-{no:03}.log"))).unwrap();
        assert!(log.contains("\"eval_return_mean\""), "trial {no}: {log}");
    }
    let table = String::from_utf8(out.stdout).unwrap();
    assert!(table.contains("| 2 | 5 | "), "{table}");
    let _ = std::fs::remove_dir_all(&dir);
}
