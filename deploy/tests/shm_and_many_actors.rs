//! `hive train` at the edges of one host: a `/dev/shm` too small for 64 actors (a small tmpfs in a
//! mount namespace of its own) is refused before anything starts, with the bytes needed and free; 64
//! actor processes on this 2-core machine finish a short run.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const HIVE: &str = env!("CARGO_BIN_EXE_hive");

fn repo() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn hive(args: &[&str]) -> Output {
    Command::new(HIVE)
        .current_dir(repo())
        .args(args)
        .output()
        .expect("run hive")
}

/// A fresh directory for this test's run, removed by `drop`.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!("hive-test-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("scratch dir");
        Scratch(dir)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// Whether this process may make a mount namespace with its own tmpfs (root, or CAP_SYS_ADMIN).
fn can_mount_tmpfs() -> bool {
    Command::new("unshare")
        .args([
            "--mount",
            "sh",
            "-c",
            "mount -t tmpfs -o size=1m hive-probe /dev/shm",
        ])
        .output()
        .is_ok_and(|o| o.status.success())
}

/// `/dev/shm` a 4 MiB tmpfs for this child only (`unshare --mount` makes the mounts private): the
/// default PPO run with 64 actor processes is refused before it starts, naming the bytes it needs (the
/// same number `hive config shm` prints) and those free; no run directory and nothing in /dev/shm.
#[test]
fn a_dev_shm_too_small_for_64_actors_is_refused_before_anything_starts() {
    if !can_mount_tmpfs() {
        eprintln!("not run: no mount namespace with a tmpfs here (needs root or CAP_SYS_ADMIN)");
        return;
    }
    let config = "configs/cartpole-ppo.toml";
    let out = hive(&["config", "shm", config, "--actors", "64"]);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let needed: u64 = String::from_utf8_lossy(&out.stdout).trim().parse().unwrap();
    let free: u64 = 4 << 20;
    assert!(
        needed > free,
        "64 actors need only {needed} bytes: make the tmpfs smaller"
    );

    let scratch = Scratch::new("small-shm");
    let run_dir = scratch.0.join("run");
    let out = Command::new("unshare")
        .current_dir(repo())
        .args([
            "--mount",
            "sh",
            "-c",
            // hive's status, then what is left in the tmpfs (on stdout, after hive's)
            &format!(
                "mount -t tmpfs -o size={free} hive-test /dev/shm || exit 99; \
                 \"$0\" \"$@\"; rc=$?; ls -A /dev/shm; exit $rc"
            ),
            HIVE,
            "train",
            config,
            "--actors",
            "64",
            "--run-dir",
        ])
        .arg(&run_dir)
        .output()
        .expect("run unshare");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains(&format!("/dev/shm has {free} bytes (4.0 MiB) free"))
            && err.contains(&format!("this run needs {needed} bytes"))
            && err.contains("64 actors x")
            && err.contains(&format!("--shm-size={needed}")),
        "{err}"
    );
    // Refused before the banner, the doctor's rollout, the run directory or any process.
    assert!(!err.contains("hive train:"), "{err}");
    assert!(!run_dir.exists(), "a run directory was made");
    assert!(
        out.stdout.is_empty(),
        "stdout or /dev/shm: {}",
        String::from_utf8_lossy(&out.stdout)
    );
}

/// 64 actor processes and the learner on this machine's 2 cores: they all connect and the run ends
/// with its budget trained and nothing lost. Tiny rollouts (64 × 1 env × 16 steps an update, 4 updates)
/// keep it short; only what holds whatever the load is asserted (no return threshold).
#[test]
fn sixty_four_actor_processes_finish_a_short_run() {
    let scratch = Scratch::new("64-actors");
    let run_dir = scratch.0.join("run");
    let out = hive(&[
        "train",
        "configs/cartpole-ppo.toml",
        "--actors",
        "64",
        "--envs-per-actor",
        "1",
        "--set",
        "ppo.n_steps=16",
        "--steps",
        "4096",
        "--quiet",
        "--run-dir",
        &run_dir.display().to_string(),
    ]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    let line = String::from_utf8_lossy(&out.stdout);
    let summary: serde_json::Value = serde_json::from_str(line.lines().last().unwrap_or(""))
        .unwrap_or_else(|e| panic!("summary line: {e}: {line}"));
    assert_eq!(summary["actors"], 64, "{summary}");
    assert_eq!(summary["transport"], "processes", "{summary}");
    assert!(summary["env_steps"].as_u64().unwrap() >= 4096, "{summary}");
    assert_eq!(summary["lost_batches"], 0, "{summary}");
}
