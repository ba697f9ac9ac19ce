//! `hive train --actors N`: PPO with real actor processes over shared memory, real signals.

use hive_tests::*;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Real process trees on a 2-core host: one test at a time, so a restart is never starved.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn config(file: &str) -> String {
    format!("{}/../configs/{file}", env!("CARGO_MANIFEST_DIR"))
}

fn tmp(name: &str) -> TempDir {
    tmp_dir("train", name)
}

fn train(args: &[&str]) -> Command {
    let mut c = Command::new(hive_bin());
    c.arg("train")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

/// The in-process run the two-actor-process runs are checked against: 2 actor threads x 4 envs.
fn two_threads(cfg: &str, dir: &str) -> serde_json::Value {
    let out = train(&[
        cfg,
        "--set",
        "actors=2",
        "--set",
        "num_envs=4",
        "-q",
        "--run-dir",
        dir,
    ])
    .output()
    .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    last_json(&out.stdout).expect("summary line")
}

/// Issue 4, test 1: two actor processes reach eval >= 475, lose nothing — and, in sync mode, train
/// exactly like two actor threads with the same seed.
#[test]
fn two_actor_processes_reach_475_and_match_two_threads() {
    let _serial = serial();
    let (dp, dt) = (tmp("processes"), tmp("threads"));
    let cfg = config("cartpole-ppo.toml");
    let out = train(&[
        &cfg,
        "--actors",
        "2",
        "--envs-per-actor",
        "4",
        "-q",
        "--run-dir",
        &dp,
    ])
    .output()
    .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let p = last_json(&out.stdout).expect("summary line");
    assert_eq!(p["transport"], "processes");
    assert!(p["eval_return_mean"].as_f64().unwrap() >= 475.0, "{p}");
    assert_eq!(p["lost_batches"], 0, "{p}");
    assert_eq!(p["stale_batches"], 0, "{p}");
    // summary.json is the line, accounting included.
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(format!("{dp}/summary.json")).unwrap()).unwrap();
    assert_eq!(saved, p, "summary.json and the summary line");

    let t = two_threads(&cfg, &dt);
    assert_eq!(t["transport"], "threads");
    assert_eq!(p["eval_return_mean"], t["eval_return_mean"]);
    assert_eq!(p["first_step_mean100_at"], t["first_step_mean100_at"]);
    assert_eq!(
        metrics(&dp),
        metrics(&dt),
        "processes and threads trained differently"
    );
}

/// SIGTERM to `hive train` mid-run: every process gone within 5 s, exit status 0, nothing of the run
/// left in /dev/shm.
#[test]
fn sigterm_mid_training_stops_every_process() {
    let _serial = serial();
    let dir = tmp("sigterm");
    let child = train(&[
        &config("cartpole-ppo.toml"),
        "--actors",
        "2",
        "--steps",
        "100000000",
        "-q",
        "--run-dir",
        &dir,
    ])
    .spawn()
    .unwrap();
    let parent = child.id();
    let mut pids = wait_children(parent, "train-actor", 2);
    pids.extend(wait_children(parent, "train-learner", 1));
    assert_eq!(pids.len(), 3, "learner + 2 actors");
    let run = cmdline(pids[0])
        .split_whitespace()
        .skip_while(|w| *w != "--run")
        .nth(1)
        .unwrap()
        .to_string();
    std::thread::sleep(Duration::from_millis(2000));
    assert!(
        !shm_files(&run).is_empty(),
        "the run's shared memory exists while it trains"
    );
    // The supervisor ends every child within its own deadlines (3 s for the actors, then the
    // learner's grace, SIGKILL after each); the test's limit only allows for a loaded host.
    let t0 = Instant::now();
    send_signal(parent, libc::SIGTERM);
    let out =
        wait_output(child, Duration::from_secs(30)).expect("hive train still running 30 s after SIGTERM");
    while pids.iter().any(|&p| alive(p)) && t0.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        pids.iter().all(|&p| !alive(p)),
        "children outlived the supervisor"
    );
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        shm_files(&run).is_empty(),
        "files of the run left in /dev/shm: {:?}",
        shm_files(&run)
    );

    // The learner checkpointed the last finished update, and says how to continue.
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains(&format!("hive train --resume {dir}")), "{stderr}");
    assert!(std::path::Path::new(&format!("{dir}/checkpoints/latest.ckpt")).exists());
    let rows = metrics(&dir);
    let saved: u64 = rows.last().unwrap().split(',').next().unwrap().parse().unwrap();
    assert!(saved > 0, "at least one update before the signal");

    // --resume, with another actor count: continues from the saved step and finishes.
    let total = saved + 2560;
    let out = train(&[
        "--resume",
        &dir,
        "--actors",
        "1",
        "--envs-per-actor",
        "8",
        "--steps",
        &total.to_string(),
        "-q",
    ])
    .output()
    .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = last_json(&out.stdout).expect("a summary line");
    assert_eq!(s["resumed_from_step"], saved);
    assert!(s["env_steps"].as_u64().unwrap() >= total, "{s}");
    assert_eq!(s["lost_batches"], 0);
    assert_eq!(s["actors"], 1);
    let rows = metrics(&dir);
    let steps: Vec<u64> = rows
        .iter()
        .map(|r| r.split(',').next().unwrap().parse().unwrap())
        .collect();
    let first_new = steps.iter().position(|&n| n > saved).unwrap();
    assert_eq!(
        steps[first_new],
        saved + 256,
        "one update of 1 actor x 8 envs x 32 steps after the checkpoint"
    );
    assert!(
        steps.windows(2).all(|w| w[0] < w[1]),
        "metrics.csv continues, steps increasing"
    );
}

/// Checkpoints continue exactly: two actor processes stopped by SIGTERM mid-run and resumed with the
/// same actors train, update for update, like two actor threads that never stopped (every actor's
/// envs, sampler and episodes go on from the checkpoint; so do the learner's counters and columns).
#[test]
fn a_sigterm_stopped_and_resumed_run_trains_exactly_like_an_uninterrupted_one() {
    let _serial = serial();
    let (dp, dt) = (tmp("exact-processes"), tmp("exact-threads"));
    let cfg = config("cartpole-ppo.toml");
    let mut child = train(&[
        &cfg,
        "--actors",
        "2",
        "--envs-per-actor",
        "4",
        "-q",
        "--run-dir",
        &dp,
    ])
    .spawn()
    .unwrap();
    // Signal once a few updates are in (the budget is 390 updates: seconds more to go).
    let t0 = Instant::now();
    let rows = || std::fs::read_to_string(format!("{dp}/metrics.csv")).map_or(0, |m| m.lines().count());
    while rows() < 6 && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(20));
    }
    send_signal(child.id(), libc::SIGTERM);
    let status = child.wait().unwrap();
    assert_eq!(status.code(), Some(0));
    let stopped_at = metrics(&dp).len();
    assert!(
        (5..390).contains(&stopped_at),
        "stopped mid-run, after {stopped_at} updates"
    );

    let out = train(&["--resume", &dp, "-q"]).output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    assert!(
        !stderr.contains("new episodes"),
        "every actor continued from its state: {stderr}"
    );
    let p = last_json(&out.stdout).expect("summary line");

    let t = two_threads(&cfg, &dt);
    // Every column but the time ones and actors_alive: the last update before the signal may report
    // the actors already gone (they exit on the same SIGTERM), which is what that column is for.
    let training = |dir: &str| -> Vec<String> {
        let header = std::fs::read_to_string(format!("{dir}/metrics.csv")).unwrap();
        let header: Vec<&str> = header
            .lines()
            .next()
            .unwrap()
            .split(',')
            .filter(|h| !(h.starts_with("time/") || *h == "wall_s" || *h == "charts/SPS"))
            .collect();
        let alive = header.iter().position(|h| *h == "charts/actors_alive").unwrap();
        metrics(dir)
            .iter()
            .map(|r| {
                r.split(',')
                    .enumerate()
                    .filter(|(i, _)| *i != alive)
                    .map(|(_, c)| c)
                    .collect::<Vec<_>>()
                    .join(",")
            })
            .collect()
    };
    assert_eq!(
        training(&dp),
        training(&dt),
        "the resumed run trained differently"
    );
    assert_eq!(p["eval_return_mean"], t["eval_return_mean"]);
    assert_eq!(p["first_step_mean100_at"], t["first_step_mean100_at"]);
}

/// Issue 4, test 2: `kill -9` one actor mid-run: the supervisor restarts it and training finishes.
#[test]
fn killed_actor_is_restarted_and_training_finishes() {
    let _serial = serial();
    let dir = tmp("kill9");
    let child = train(&[
        &config("cartpole-ppo.toml"),
        "--actors",
        "2",
        "--envs-per-actor",
        "4",
        "--steps",
        "150000",
        "-q",
        "--run-dir",
        &dir,
    ])
    .spawn()
    .unwrap();
    let parent = child.id();
    let actors = wait_children(parent, "train-actor", 2);
    assert_eq!(actors.len(), 2);
    // Kill it once episodes are long, so a restarted actor's episodes could add onto the killed
    // one's partial episodes (they must not).
    let t0 = Instant::now();
    let metrics_csv = format!("{dir}/metrics.csv");
    while t0.elapsed() < Duration::from_secs(60)
        && !(std::path::Path::new(&metrics_csv).exists()
            && column(&dir, "charts/episodic_return").iter().any(|&m| m >= 450.0))
    {
        std::thread::sleep(Duration::from_millis(50));
    }
    let victim = *actors
        .iter()
        .find(|&&p| cmdline(p).contains("--id 0 "))
        .expect("actor 0");
    send_signal(victim, libc::SIGKILL);
    let out = wait_output(child, Duration::from_secs(120)).expect("training finished");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("actor 0 exited unexpectedly (signal 9)"), "{err}");
    assert!(err.contains("restarting actor 0"), "{err}");
    let s = last_json(&out.stdout).expect("summary");
    assert_eq!(s["env_steps"], 150016, "{s}");
    // Where the kill falls depends on the timing, so the run is not reproducible: it must learn well
    // above random play (~22), not reach the 475 a fixed-seed run does.
    assert!(s["eval_return_mean"].as_f64().unwrap() >= 200.0, "{s}");
    // Only the killed actor's in-flight rollouts (its 2 credits) can be lost.
    assert!(s["lost_batches"].as_u64().unwrap() <= 2, "{s}");
    // The restarted actor's episodes start afresh: none adds onto the killed one's (CartPole caps at 500).
    let max = column(&dir, "charts/episodic_return_max");
    let highest = max.iter().copied().filter(|m| !m.is_nan()).fold(0.0, f64::max);
    assert!(highest <= 500.0, "an episode of return {highest} > 500");
}

/// A learner that dies (here SIGKILL) and may not be restarted (`--max-learner-restarts 0`; by
/// default the supervisor restarts it, deploy/tests/faults.rs) ends the run with a non-zero status and
/// a message naming the checkpoint to resume from; nothing of the run stays in /dev/shm.
#[test]
fn a_learner_crash_names_the_checkpoint_to_resume_from() {
    let _serial = serial();
    let dir = tmp("learner-crash");
    let child = train(&[
        &config("cartpole-ppo.toml"),
        "--actors",
        "2",
        "--max-learner-restarts",
        "0",
        "--steps",
        "100000000",
        "--set",
        "checkpoint_every_s=0.3",
        "-q",
        "--run-dir",
        &dir,
    ])
    .spawn()
    .unwrap();
    let learner = wait_children(child.id(), "train-learner", 1)[0];
    let run = cmdline(learner)
        .split_whitespace()
        .skip_while(|w| *w != "--run")
        .nth(1)
        .unwrap()
        .to_string();
    let ckpt = format!("{dir}/checkpoints/latest.ckpt");
    let t0 = Instant::now();
    while !std::path::Path::new(&ckpt).exists() && t0.elapsed() < Duration::from_secs(30) {
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        std::path::Path::new(&ckpt).exists(),
        "a periodic checkpoint within 30 s"
    );
    send_signal(learner, libc::SIGKILL);
    let out = wait_output(child, Duration::from_secs(10)).expect("hive train ends after its learner died");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_ne!(out.status.code(), Some(0), "{stderr}");
    assert!(stderr.contains(&ckpt), "names the checkpoint: {stderr}");
    assert!(stderr.contains(&format!("hive train --resume {dir}")), "{stderr}");
    assert!(
        shm_files(&run).is_empty(),
        "left in /dev/shm: {:?}",
        shm_files(&run)
    );
}

/// The `env_steps` a checkpoint file's JSON header states.
fn checkpoint_step(path: &str) -> u64 {
    let bytes = std::fs::read(path).expect("checkpoint");
    let head = String::from_utf8_lossy(&bytes[..bytes.len().min(4000)]).into_owned();
    let at = head.find("\"env_steps\":").expect("env_steps in the header") + 12;
    head[at..]
        .chars()
        .take_while(char::is_ascii_digit)
        .collect::<String>()
        .parse()
        .expect("a step count")
}

/// Issue 15: a learner killed after a periodic checkpoint, while metrics.csv (and TensorBoard) already
/// hold updates past it, then `--resume`d: the record goes on from the checkpoint's step, every step
/// once, in order (the rows after the checkpoint are the ones the resumed run trains again). The
/// supervisor may not restart the learner here (`--max-learner-restarts 0`): the resume is by hand.
#[test]
fn a_run_resumed_after_a_learner_crash_logs_every_step_once() {
    let _serial = serial();
    let dir = tmp("crash-resume");
    let child = train(&[
        &config("cartpole-ppo.toml"),
        "--actors",
        "2",
        "--max-learner-restarts",
        "0",
        "--steps",
        "100000000",
        "--set",
        "checkpoint_every_s=2",
        "-q",
        "--run-dir",
        &dir,
    ])
    .spawn()
    .unwrap();
    let learner = wait_children(child.id(), "train-learner", 1)[0];
    let ckpt = format!("{dir}/checkpoints/latest.ckpt");
    let t0 = Instant::now();
    while !std::path::Path::new(&ckpt).exists() && t0.elapsed() < Duration::from_secs(60) {
        std::thread::sleep(Duration::from_millis(20));
    }
    // Kill as soon as an update past the checkpoint is logged (the next checkpoint is 2 s away).
    let saved = checkpoint_step(&ckpt);
    while column(&dir, "env_steps")
        .last()
        .is_none_or(|&s| s as u64 <= saved)
        && t0.elapsed() < Duration::from_secs(60)
    {
        std::thread::sleep(Duration::from_millis(5));
    }
    send_signal(learner, libc::SIGKILL);
    let out = wait_output(child, Duration::from_secs(10)).expect("hive train ends after its learner died");
    assert_ne!(out.status.code(), Some(0));
    let saved = checkpoint_step(&ckpt);

    let total = saved + 2560;
    let out = train(&["--resume", &dir, "--steps", &total.to_string(), "-q"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = last_json(&out.stdout).expect("a summary line");
    assert_eq!(s["resumed_from_step"], saved, "{s}");
    let steps = column(&dir, "env_steps");
    assert!(
        steps.windows(2).all(|w| w[0] < w[1]),
        "metrics.csv: env_steps strictly increasing, no step twice: {steps:?}"
    );
    assert!(steps.iter().any(|&n| n as u64 == saved) || saved == 0);
    // TensorBoard's files, in the order they were written, say the same.
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .flatten()
        .map(|e| e.path())
        .filter(|p| p.to_string_lossy().contains("tfevents"))
        .collect();
    files.sort();
    let mut events = Vec::new();
    for f in &files {
        let read = hive_common::metrics::tensorboard::read_events(f);
        let read = read.unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        events.extend(read.into_iter().filter(|e| !e.scalars.is_empty()).map(|e| e.step));
    }
    assert!(
        events.windows(2).all(|w| w[0] < w[1]),
        "TensorBoard: steps strictly increasing over {} files: {events:?}",
        files.len()
    );
}

/// Issue 15: the learner's time between SIGTERM and SIGKILL is sized from its checkpoint. A DQN run
/// with a 3M-transition replay (115 MB checkpointed) stopped by SIGTERM leaves a complete stop
/// checkpoint (before, a fixed 1.5 s killed the learner mid-write and left none). The grace assumes
/// 5 MB/s (29 s here); measured at load 12 on 2 cores, the 115 MB stop checkpoint took 4.1-5.3 s
/// from SIGTERM to the exit: a 5x margin.
#[test]
fn sigterm_leaves_a_complete_checkpoint_of_a_big_replay() {
    let _serial = serial();
    let dir = tmp("big-replay");
    let child = train(&[
        &config("cartpole-dqn.toml"),
        "--actors",
        "2",
        "--steps",
        "100000000",
        "--set",
        "dqn.buffer_size=3000000",
        "--set",
        "dqn.checkpoint_replay=true",
        "--set",
        "checkpoint_every_s=0",
        "-q",
        "--run-dir",
        &dir,
    ])
    .spawn()
    .unwrap();
    let t0 = Instant::now();
    let csv = format!("{dir}/metrics.csv");
    while (!std::path::Path::new(&csv).exists() || column(&dir, "env_steps").is_empty())
        && t0.elapsed() < Duration::from_secs(120)
    {
        std::thread::sleep(Duration::from_millis(50));
    }
    send_signal(child.id(), libc::SIGTERM);
    let out = wait_output(child, Duration::from_secs(120)).expect("hive train stops after SIGTERM");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{stderr}");
    assert!(!stderr.contains("killing it"), "{stderr}");
    let bytes = std::fs::read(format!("{dir}/checkpoints/latest.ckpt")).expect("a stop checkpoint");
    assert_eq!(&bytes[..8], b"HIVECKPT");
    let len = u64::from_le_bytes(bytes[16..24].try_into().unwrap()) as usize;
    assert_eq!(bytes.len(), 24 + len, "the whole file");
    let crc = u32::from_le_bytes(bytes[12..16].try_into().unwrap());
    assert_eq!(
        crc,
        hive_common::metrics::crc32c::crc32c(&bytes[24..]),
        "its CRC holds"
    );
    assert!(
        bytes.len() > 100_000_000,
        "the replay is in it: {} bytes",
        bytes.len()
    );
    drop(bytes);
}

/// One column of a run's metrics.csv, empty cells (NaN) and a row still being written left out;
/// empty while the file has no header yet.
fn column(dir: &str, name: &str) -> Vec<f64> {
    let csv = std::fs::read_to_string(format!("{dir}/metrics.csv")).expect("metrics.csv");
    let mut lines = csv.lines();
    let Some(header) = lines.next() else {
        return Vec::new();
    };
    let Some(i) = header.split(',').position(|h| h == name) else {
        return Vec::new();
    };
    lines
        .filter_map(|l| l.split(',').nth(i).and_then(|c| c.parse().ok()))
        .collect()
}

/// A drone run over actor processes continues from its checkpoint: extended from its final checkpoint
/// with more training episodes, the learner goes on from its step, replay, n-step streams and episode
/// record, the actors from their worlds, and the run ends with the drone test.
#[test]
fn a_drone_run_over_processes_resumes_from_its_checkpoint() {
    let _serial = serial();
    let dir = tmp("drone-resume");
    let sets = [
        "drone.grid=5",
        "drone.episode_steps=20",
        "drone_train.pretrain_episodes=3",
        "drone_train.train_episodes=5",
        "drone_train.eval_episodes=3",
        "drone_train.n_step=2",
        "dqn.checkpoint_replay=true",
        "dqn.actor_batch_steps=8",
        "dqn.actor_refresh_steps=8",
    ];
    let mut args = vec![config("drone-single.toml"), "--actors".into(), "2".into()];
    for s in sets {
        args.extend(["--set".into(), s.into()]);
    }
    args.extend(["-q".into(), "--run-dir".into(), dir.to_string()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = train(&args).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let first = last_json(&out.stdout).expect("summary line");
    let saved = first["env_steps"].as_u64().unwrap();
    assert!(saved >= 5 * 20, "{first}");
    let before = *column(&dir, "charts/episodes").last().unwrap();

    // Actor processes run ahead by the batches in flight: extend past what the first run took.
    let episodes = saved / 20 + 4;
    let more = format!("drone_train.train_episodes={episodes}");
    let out = train(&["--resume", &dir, "--set", &more, "-q"]).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = last_json(&out.stdout).expect("summary line");
    assert_eq!(s["resumed_from_step"], saved, "{s}");
    assert!(s["drone_env_steps"].as_u64().unwrap() >= episodes * 20, "{s}");
    assert!((0.0..=1.0).contains(&s["success_rate"].as_f64().unwrap()), "{s}");
    assert_eq!(s["lost_batches"], 0, "{s}");
    let counted = column(&dir, "charts/episodes");
    assert!(
        counted.windows(2).all(|w| w[0] <= w[1]) && *counted.last().unwrap() > before,
        "the episode count goes on from {before}: {counted:?}"
    );
}

/// Async PPO: actors never wait for new weights, so rollouts arrive one version behind while the
/// learner trains; V-trace corrects them and the run still solves CartPole. With max_policy_lag = 0
/// the lagged rollouts are dropped (counted stale), never trained on.
#[test]
fn async_ppo_with_vtrace_learns_and_max_policy_lag_drops_older_rollouts() {
    let _serial = serial();
    let dir = tmp("async");
    let out = train(&[
        &config("cartpole-ppo.toml"),
        "--actors",
        "2",
        "--envs-per-actor",
        "4",
        "--set",
        "ppo.mode=\"async\"",
        "--set",
        "ppo.vtrace=true",
        "-q",
        "--run-dir",
        &dir,
    ])
    .output()
    .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = last_json(&out.stdout).expect("summary line");
    // Which version each rollout is of depends on the timing (a loaded host gave eval 422.7): the
    // run must learn well above random play (~22); 475 is for the reproducible (sync) paths.
    assert!(s["eval_return_mean"].as_f64().unwrap() >= 200.0, "{s}");
    assert_eq!(s["lost_batches"], 0, "{s}");
    let lag_max = column(&dir, "charts/policy_lag_max");
    assert!(
        lag_max.iter().all(|&l| l <= 4.0),
        "max_policy_lag = 4 holds: {lag_max:?}"
    );
    assert!(
        lag_max.iter().any(|&l| l >= 1.0),
        "actors ran ahead of the learner (async): {lag_max:?}"
    );

    let dir = tmp("async-lag0");
    let out = train(&[
        &config("cartpole-ppo.toml"),
        "--actors",
        "2",
        "--envs-per-actor",
        "4",
        "--steps",
        "20000",
        "--set",
        "ppo.mode=\"async\"",
        "--set",
        "ppo.max_policy_lag=0",
        "-q",
        "--run-dir",
        &dir,
    ])
    .output()
    .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = last_json(&out.stdout).expect("summary line");
    assert_eq!(s["lost_batches"], 0, "{s}");
    assert!(
        s["stale_batches"].as_u64().unwrap() > 0,
        "lagged rollouts were dropped: {s}"
    );
    let lag_max = column(&dir, "charts/policy_lag_max");
    assert!(
        lag_max.iter().all(|&l| l == 0.0),
        "only current rollouts trained on: {lag_max:?}"
    );
}

/// DQN with two actor processes that never wait for training: every batch arrives, the budget is
/// met, the actors' batches lag about one version behind, and it learns. It asserts the best mean of
/// the last 100 training episodes, not the final evaluation: this config's greedy policy at exactly
/// 50k steps swings between ~15 and 500 from seed to seed in-process too (BENCHMARKS.md), while the
/// training return peaked at 175-235 in every run measured (random play: ~22).
#[test]
fn dqn_with_two_actor_processes_loses_nothing_and_learns() {
    let _serial = serial();
    let dir = tmp("dqn");
    let out = train(&[
        &config("cartpole-dqn.toml"),
        "--actors",
        "2",
        "-q",
        "--run-dir",
        &dir,
    ])
    .output()
    .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = last_json(&out.stdout).expect("summary line");
    assert_eq!(
        (s["algo"].as_str(), s["transport"].as_str()),
        (Some("dqn"), Some("processes")),
        "{s}"
    );
    assert_eq!(s["lost_batches"], 0, "{s}");
    assert!(s["env_steps"].as_u64().unwrap() >= 50_000, "{s}");
    assert!(s["eval_return_mean"].is_f64(), "{s}");
    assert!(
        std::path::Path::new(s["checkpoint"].as_str().unwrap()).is_file(),
        "{s}"
    );
    let peak = column(&dir, "charts/episodic_return")
        .into_iter()
        .fold(f64::MIN, f64::max);
    assert!(
        peak >= 100.0,
        "best mean-100 training return {peak}: it did not learn"
    );
    // How far behind the actors act depends on the timing; that they act while the learner trains
    // (some batch of an older version) does not.
    let lag = column(&dir, "charts/policy_lag");
    assert!(
        lag.iter().all(|l| l.is_finite() && *l >= 0.0) && lag.iter().any(|&l| l >= 0.5),
        "policy lag {lag:?}: expected batches of older versions (actors act while the learner trains)"
    );
    assert!(column(&dir, "charts/lost_batches").iter().all(|&x| x == 0.0));
}

/// Ape-X initial priorities over processes: with prioritized replay each actor process computes its
/// transitions' |TD error| with its local weights and sends it along, and the learner inserts them at
/// `(|δ| + ε)^α` — on average below the largest priority, where the old scheme put every new one.
#[test]
fn prioritized_dqn_over_processes_inserts_the_actors_priorities() {
    let _serial = serial();
    let dir = tmp("dqn-apex");
    let out = train(&[
        &config("cartpole-dqn.toml"),
        "--actors",
        "2",
        "--steps",
        "4000",
        "--set",
        "replay.kind=prioritized",
        "-q",
        "--run-dir",
        &dir,
    ])
    .output()
    .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = last_json(&out.stdout).expect("summary line");
    assert_eq!(s["transport"], "processes", "{s}");
    assert_eq!(s["lost_batches"], 0, "{s}");
    // Row by row: the mean initial priority of the transitions a round received, and the max then.
    let csv = std::fs::read_to_string(format!("{dir}/metrics.csv")).expect("metrics.csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let at = |name| {
        header
            .iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no {name} column"))
    };
    let (ip, mp) = (at("replay/initial_priority"), at("replay/max_priority"));
    let rows: Vec<(f64, f64)> = lines
        .filter_map(|l| {
            let c: Vec<&str> = l.split(',').collect();
            Some((c[ip].parse().ok()?, c[mp].parse().ok()?))
        })
        .collect();
    assert!(rows.len() >= 3, "{rows:?}");
    for &(initial, max) in &rows {
        assert!(
            initial > 0.0 && initial < max,
            "mean initial priority {initial}, max {max}: {rows:?}"
        );
    }
    assert!(rows.iter().any(|r| r.0 != rows[0].0), "{rows:?}");
}

/// `kill -9` one DQN actor mid-run: the supervisor restarts it, the learner carries on with the other
/// actor meanwhile, and only the killed actor's batches in flight (at most its 2 credits) can be lost.
#[test]
fn killed_dqn_actor_is_restarted_and_training_finishes() {
    let _serial = serial();
    let dir = tmp("dqn-kill9");
    let child = train(&[
        &config("cartpole-dqn.toml"),
        "--actors",
        "2",
        "--steps",
        "20000",
        "-q",
        "--run-dir",
        &dir,
    ])
    .spawn()
    .unwrap();
    let parent = child.id();
    let actors = wait_children(parent, "train-actor", 2);
    assert_eq!(actors.len(), 2);
    std::thread::sleep(Duration::from_millis(3000));
    let victim = *actors
        .iter()
        .find(|&&p| cmdline(p).contains("--id 0 "))
        .expect("actor 0");
    send_signal(victim, libc::SIGKILL);
    let out = wait_output(child, Duration::from_secs(120)).expect("training finished");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("restarting actor 0"), "{err}");
    let s = last_json(&out.stdout).expect("summary");
    assert!(s["env_steps"].as_u64().unwrap() >= 20_000, "{s}");
    assert!(s["lost_batches"].as_u64().unwrap() <= 2, "{s}");
}

/// Observation and reward normalisation across processes: each actor process normalises with its
/// own running statistics and sends them with every rollout, so the learner evaluates and checkpoints
/// with actor 0's — the very run two actor threads make (Acrobot's config has norm_obs and
/// norm_reward on).
#[test]
fn normalised_observations_train_the_same_over_processes_as_threads() {
    let _serial = serial();
    let (dp, dt) = (tmp("norm-processes"), tmp("norm-threads"));
    let cfg = config("acrobot-ppo.toml");
    let run = |args: &[&str]| {
        let out = train(args).output().unwrap();
        assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
        last_json(&out.stdout).expect("summary line")
    };
    let p = run(&[
        &cfg,
        "--steps",
        "16384",
        "--actors",
        "2",
        "--envs-per-actor",
        "8",
        "-q",
        "--run-dir",
        &dp,
    ]);
    let t = run(&[
        &cfg,
        "--steps",
        "16384",
        "--set",
        "actors=2",
        "--set",
        "num_envs=8",
        "-q",
        "--run-dir",
        &dt,
    ]);
    assert_eq!(
        (p["transport"].as_str(), t["transport"].as_str()),
        (Some("processes"), Some("threads"))
    );
    assert_eq!(
        metrics(&dp),
        metrics(&dt),
        "processes and threads trained differently"
    );
    assert_eq!(p["eval_return_mean"], t["eval_return_mean"], "{p}\n{t}");
    assert_eq!(p["eval_return_std"], t["eval_return_std"], "{p}\n{t}");
    assert_eq!(p["lost_batches"], 0);
}

/// Issue 5's scale run in small: the drone swarm config (4 drones moving at once on 8×8 here) over two
/// DQN actor processes. Every drone's transition reaches the learner's replay (4 rows per env step),
/// nothing is lost, the budget is the drone config's training episodes (the pre-training set is the
/// learner's), epsilon follows the drone profile to eps_final, the episodes and their success come
/// from the actors' records, and the run ends with the drone test. n-step returns, the max-Q sweep
/// and validations run over processes as in one process.
#[test]
fn drone_swarm_trains_over_two_actor_processes() {
    let _serial = serial();
    let dir = tmp("drone");
    let sets = [
        "drone.grid=8",
        "drone.drones=4",
        "drone.targets=4",
        "drone.reveal_radius=1",
        "drone.episode_steps=50",
        "drone_train.pretrain_episodes=4",
        "drone_train.train_episodes=16",
        "drone_train.eval_episodes=5",
        "dqn.buffer_size=5000",
        "drone_train.n_step=2",
        "drone_train.validate_every=8",
        "drone_train.validate_episodes=2",
        "replay.kind=prioritized",
        "replay.priority=maxq",
        "replay.maxq_interval_episodes=4",
    ];
    let mut args = vec![config("drone-swarm-16.toml"), "--actors".into(), "2".into()];
    for s in sets {
        args.extend(["--set".into(), s.into()]);
    }
    args.extend(["-q".into(), "--run-dir".into(), dir.to_string()]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = train(&args).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let s = last_json(&out.stdout).expect("summary line");
    assert_eq!(
        (s["env"].as_str(), s["transport"].as_str()),
        (Some("Drone-v0"), Some("processes")),
        "{s}"
    );
    assert_eq!(s["lost_batches"], 0, "{s}");
    // 16 training episodes x 50 steps, 4 transitions (one per drone) each.
    let steps = s["drone_env_steps"].as_u64().unwrap();
    assert!(steps >= 16 * 50, "{s}");
    assert_eq!(s["transitions"].as_u64(), Some(4 * steps), "{s}");
    assert!((0.0..=1.0).contains(&s["success_rate"].as_f64().unwrap()), "{s}");
    assert!(std::path::Path::new(&format!("{dir}/model.f32")).is_file());

    let loss = column(&dir, "losses/td_loss");
    assert!(!loss.is_empty() && loss.iter().all(|l| l.is_finite()), "{loss:?}");
    let eps = column(&dir, "charts/epsilon");
    assert!(eps.windows(2).all(|w| w[1] <= w[0]), "epsilon rises: {eps:?}");
    let last = *eps.last().unwrap();
    assert!(
        (0.05..0.15).contains(&last),
        "epsilon ends at {last}, expected about eps_final 0.05"
    );
    assert!(column(&dir, "charts/episodic_length").iter().all(|&l| l == 50.0));
    assert!(column(&dir, "charts/lost_batches").iter().all(|&x| x == 0.0));
    // Each actor's episode under way at the end is not counted (at most one per actor).
    let episodes = column(&dir, "charts/episodes");
    assert!(
        *episodes.last().unwrap() >= (steps / 50 - 2) as f64,
        "{episodes:?}"
    );
    let success = column(&dir, "charts/success_rate_100");
    assert!(
        !success.is_empty() && success.iter().all(|x| (0.0..=1.0).contains(x)),
        "{success:?}"
    );
}
