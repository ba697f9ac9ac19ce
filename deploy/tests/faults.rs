//! Faults over real processes (issue 15): a learner killed with SIGKILL after its first periodic
//! checkpoint is restarted by the supervisor from the newest checkpoint and the run finishes by
//! itself, its record whole; `hive soak` kills on a schedule and reports what held. Every assertion
//! holds whatever the timing (where the kill falls, how loaded the host is).

use std::io::Read;
use std::path::Path;
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Real process trees on a 2-core host: one test at a time, so a restart is never starved.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn configs(file: &str) -> String {
    format!("{}/../configs/{file}", env!("CARGO_MANIFEST_DIR"))
}

/// A run directory in the temp dir, removed when dropped (pass or fail).
struct TempDir(String);

impl TempDir {
    fn new(name: &str) -> Self {
        let d = std::env::temp_dir().join(format!("hive-faults-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        TempDir(d.display().to_string())
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn hive(args: &[&str]) -> Child {
    Command::new(env!("CARGO_BIN_EXE_hive"))
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run hive")
}

/// The child's output once it exited, or `None` (and the child killed) after `limit`; its pipes are
/// read meanwhile, so a chatty child never blocks on a full one.
fn wait_output(mut child: Child, limit: Duration) -> Option<Output> {
    fn drain(mut pipe: impl Read + Send + 'static) -> std::thread::JoinHandle<Vec<u8>> {
        std::thread::spawn(move || {
            let mut v = Vec::new();
            let _ = pipe.read_to_end(&mut v);
            v
        })
    }
    let out = drain(child.stdout.take().expect("piped stdout"));
    let err = drain(child.stderr.take().expect("piped stderr"));
    let t0 = Instant::now();
    let status = loop {
        if let Some(st) = child.try_wait().expect("waiting for hive") {
            break Some(st);
        }
        if t0.elapsed() > limit {
            let _ = child.kill();
            let _ = child.wait();
            break None;
        }
        std::thread::sleep(Duration::from_millis(50));
    };
    let (stdout, stderr) = (out.join().unwrap_or_default(), err.join().unwrap_or_default());
    status.map(|status| Output {
        status,
        stdout,
        stderr,
    })
}

/// `/proc/<pid>/cmdline` with spaces between the arguments.
fn cmdline(pid: u32) -> String {
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .map(|b| String::from_utf8_lossy(&b).replace('\0', " "))
        .unwrap_or_default()
}

/// The pid of `parent`'s child in `role` (e.g. `train-learner`), waiting up to 60 s for it.
fn child_in_role(parent: u32, role: &str) -> u32 {
    let t0 = Instant::now();
    loop {
        let found = std::fs::read_dir("/proc").ok().and_then(|rd| {
            rd.flatten().find_map(|e| {
                let pid: u32 = e.file_name().to_str()?.parse().ok()?;
                let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
                let ppid: u32 = stat.rsplit_once(')')?.1.split_whitespace().nth(1)?.parse().ok()?;
                (ppid == parent && cmdline(pid).split_whitespace().nth(1) == Some(role)).then_some(pid)
            })
        });
        if let Some(pid) = found {
            return pid;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(60),
            "no {role} process within 60 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Wait (up to 120 s) until `path` exists: the first periodic checkpoint, written whole and renamed
/// into place.
fn wait_for_file(path: &str) {
    let t0 = Instant::now();
    while !Path::new(path).exists() {
        assert!(t0.elapsed() < Duration::from_secs(120), "{path} within 120 s");
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn kill9(pid: u32) {
    // SAFETY: kill(2) on a child of the hive process this test started.
    unsafe { libc::kill(pid as i32, libc::SIGKILL) };
}

/// The run id a learner process was given (`--run`).
fn run_of(learner: u32) -> String {
    cmdline(learner)
        .split_whitespace()
        .skip_while(|w| *w != "--run")
        .nth(1)
        .expect("the learner's --run")
        .to_string()
}

/// The files of `run` left in /dev/shm.
fn shm_left(run: &str) -> Vec<String> {
    // SAFETY: getuid(2) has no preconditions.
    let prefix = format!("hive_u{}_{run}_", unsafe { libc::getuid() });
    std::fs::read_dir("/dev/shm")
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// The `env_steps` column of a run's metrics.csv.
fn logged_steps(dir: &str) -> Vec<u64> {
    let csv = std::fs::read_to_string(format!("{dir}/metrics.csv")).expect("metrics.csv");
    let mut lines = csv.lines();
    let header = lines.next().expect("a header");
    let i = header
        .split(',')
        .position(|h| h == "env_steps")
        .expect("env_steps");
    lines
        .filter_map(|l| l.split(',').nth(i)?.parse::<f64>().ok())
        .map(|s| s as u64)
        .collect()
}

fn last_json(stdout: &[u8]) -> serde_json::Value {
    String::from_utf8_lossy(stdout)
        .lines()
        .rev()
        .find_map(|l| serde_json::from_str(l).ok())
        .expect("a JSON line")
}

/// Train `config` (with `extra` arguments) over 2 actor processes for `steps`, SIGKILL the learner
/// once the first periodic checkpoint is there, and return the summary of the run, which must finish
/// by itself, its restart named on stderr and nothing of it left in /dev/shm.
fn train_through_a_learner_kill(config: &str, steps: u64, extra: &[&str], dir: &str) -> serde_json::Value {
    let steps = steps.to_string();
    let mut args = vec![
        "train",
        config,
        "--actors",
        "2",
        "--steps",
        &steps,
        "--set",
        "checkpoint_every_s=0.2",
        "-q",
        "--run-dir",
        dir,
    ];
    args.extend(extra);
    let child = hive(&args);
    let learner = child_in_role(child.id(), "train-learner");
    let run = run_of(learner);
    wait_for_file(&format!("{dir}/checkpoints/latest.ckpt"));
    kill9(learner);
    let out = wait_output(child, Duration::from_secs(600)).expect("the run finishes by itself");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        stderr.contains("restarting the learner from the newest checkpoint"),
        "{stderr}"
    );
    assert!(
        shm_left(&run).is_empty(),
        "left in /dev/shm: {:?}",
        shm_left(&run)
    );
    let s = last_json(&out.stdout);
    assert_eq!(s["learner_restarts"], 1, "{s}");
    // the actors were never killed: nothing was lost or came twice at the learner that finished
    for key in ["lost_batches", "duplicated_batches", "rejected_batches"] {
        assert_eq!(s[key], 0, "{key}: {s}");
    }
    let resumed = s["resumed_from_step"]
        .as_u64()
        .expect("resumed from a checkpoint");
    assert!(resumed > 0, "{s}");
    s
}

/// PPO (sync, 2 actors x 4 envs x 32 steps = 256 env steps an update): the restarted learner goes
/// on from the newest checkpoint to the budget, and metrics.csv holds every update exactly once, in
/// order (the rows past the checkpoint were cut back and trained again).
#[test]
fn a_killed_ppo_learner_is_restarted_from_its_checkpoint_and_the_run_finishes() {
    let _serial = serial();
    let dir = TempDir::new("ppo-learner");
    let s = train_through_a_learner_kill(
        &configs("cartpole-ppo.toml"),
        30_000,
        &["--envs-per-actor", "4"],
        &dir.0,
    );
    assert_eq!(s["env_steps"], 30_208, "the budget in whole updates: {s}");
    let resumed = s["resumed_from_step"].as_u64().unwrap_or(0);
    assert!(resumed.is_multiple_of(256) && resumed < 30_208, "{s}");
    let every_update: Vec<u64> = (1..=30_208 / 256).map(|k| k * 256).collect();
    assert_eq!(
        logged_steps(&dir.0),
        every_update,
        "metrics.csv: each update once, in order"
    );
}

/// DQN (actors running free): the same, the record strictly increasing up to the budget.
#[test]
fn a_killed_dqn_learner_is_restarted_from_its_checkpoint_and_the_run_finishes() {
    let _serial = serial();
    let dir = TempDir::new("dqn-learner");
    let s = train_through_a_learner_kill(&configs("cartpole-dqn.toml"), 10_000, &[], &dir.0);
    let steps = logged_steps(&dir.0);
    assert!(s["env_steps"].as_u64().unwrap_or(0) >= 10_000, "{s}");
    assert!(
        steps.windows(2).all(|w| w[0] < w[1]),
        "metrics.csv: strictly increasing, no step twice: {steps:?}"
    );
    assert_eq!(steps.last().copied(), s["env_steps"].as_u64(), "{s}");
}

/// `hive soak` for 20 s over 2 actor processes, an actor killed every 6 s and the learner at 9 s:
/// the keys of its JSON line, and what holds whatever the timing. The first actor kill (at 6 s,
/// every actor connected) always falls, and the learner's; a killed actor's batches in transit die
/// with it (at most its 2 credits), and nothing comes twice or is refused.
#[test]
fn a_soak_kills_actors_and_the_learner_and_reports_what_held() {
    let _serial = serial();
    let dir = TempDir::new("soak");
    let child = hive(&[
        "soak",
        &configs("cartpole-ppo.toml"),
        // an actor killed every 1.5 s: about 6 kills each, more than the restart limit (5) often,
        // which counts failures, not the soak's own kills
        "--actors",
        "2",
        "--set",
        "num_envs=4",
        "--set",
        "total_steps=100000000",
        "--set",
        "checkpoint_every_s=0.5",
        "--duration",
        "20",
        "--kill-actor-every",
        "1.5",
        "--kill-learner-at",
        "9",
        "--json",
        "--run-dir",
        &dir.0,
    ]);
    let out = wait_output(child, Duration::from_secs(600)).expect("the soak ends");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert_eq!(stdout.lines().count(), 1, "one JSON line: {stdout}");
    let s = last_json(&out.stdout);
    for key in [
        "env_steps",
        "actor_restarts",
        "learner_restarts",
        "lost_batches",
        "duplicated_batches",
        "rejected_batches",
        "rss_start_kb",
        "rss_end_kb",
        "shm_bytes_start",
        "shm_bytes_end",
        "final_eval_return_mean",
    ] {
        assert!(s.get(key).is_some(), "{key} missing: {s}");
    }
    for role in ["learner", "actors"] {
        assert!(s["rss_start_kb"][role].as_u64().unwrap_or(0) > 0, "{s}");
        assert!(s["rss_end_kb"][role].as_u64().unwrap_or(0) > 0, "{s}");
    }
    assert!(s["shm_bytes_start"].as_u64().unwrap_or(0) > 0, "{s}");
    assert!(s["shm_bytes_end"].as_u64().unwrap_or(0) > 0, "{s}");
    assert_eq!(s["ended_by"], "duration", "{s}");
    assert_eq!(s["learner_restarts"], 1, "{s}");
    let actor_restarts = s["actor_restarts"].as_u64().unwrap_or(0);
    assert!(actor_restarts >= 1, "{s}");
    assert!(
        s["lost_batches"].as_u64().unwrap_or(u64::MAX) <= 2 * actor_restarts,
        "{s}"
    );
    assert_eq!(s["duplicated_batches"], 0, "{s}");
    assert_eq!(s["rejected_batches"], 0, "{s}");
    assert!(s["env_steps"].as_u64().unwrap_or(0) > 0, "{s}");
    assert!(s["final_eval_return_mean"].is_number(), "{s}");
}
