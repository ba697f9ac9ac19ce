//! End-to-end tests of the shared-memory transport: the real `hive` binary, real processes, real
//! signals. Each run uses its own run id, so these run in parallel with each other and other tests.

use hive_tests::*;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// These tests start, kill and restart real process trees on a 2-core host; run one at a time so a
/// restart is not starved by nine other benches (in parallel they failed about one run in two).
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn bench(args: &[&str]) -> Command {
    let mut c = Command::new(hive_bin());
    c.arg("bench")
        .arg("--json")
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped());
    c
}

fn per_actor(j: &serde_json::Value, key: &str) -> Vec<u64> {
    j["per_actor"]
        .as_array()
        .expect("per_actor")
        .iter()
        .map(|a| a[key].as_u64().expect(key))
        .collect()
}

/// (a) two actors, clean start and stop: every batch arrives, nothing is left behind.
#[test]
fn bench_two_actors_is_lossless() {
    let _serial = serial();
    let out = bench(&["--actors", "2", "--duration", "2", "--envs-per-actor", "4"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j = last_json(&out.stdout).expect("json line");
    assert_eq!(j["lost_batches"], 0, "{j}");
    assert!(per_actor(&j, "received").iter().all(|&r| r > 10), "{j}");
    assert!(per_actor(&j, "duplicated").iter().all(|&r| r == 0), "{j}");
    assert_eq!(per_actor(&j, "goodbyes"), vec![1, 1], "{j}");
    for k in [
        "env_steps_per_s",
        "batches_per_s",
        "mb_per_s",
        "latency_p50_us",
        "latency_p99_us",
    ] {
        assert!(j[k].as_f64().unwrap() > 0.0, "{k}: {j}");
    }
    assert!(j["latency_p99_us"].as_f64() >= j["latency_p50_us"].as_f64());
    assert!(
        j["rss_start_kb"].as_u64().unwrap() > 0 && j["rss_end_kb"].as_u64().unwrap() > 0,
        "{j}"
    );
    assert_eq!(j["files_left"], 0);
    assert!(shm_files(j["run"].as_str().unwrap()).is_empty());
}

/// Progress without a terminal: plain periodic lines on stderr, drawn from the supervisor's loop
/// (no thread), while stdout stays exactly the one JSON line of `--json`.
#[test]
fn bench_progress_is_periodic_lines_on_stderr_and_stdout_is_one_json_line() {
    let _serial = serial();
    let out = bench(&["--actors", "1", "--duration", "2", "--envs-per-actor", "2"])
        .env("HIVE_PROGRESS_EVERY", "0.3")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let stdout = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = stdout.lines().collect();
    assert_eq!(lines.len(), 1, "stdout: {stdout}");
    assert!(serde_json::from_str::<serde_json::Value>(lines[0]).is_ok_and(|j| j.is_object()));
    // 2 s streamed at one line per 0.3 s: several lines, at growing positions, then the final one.
    let ticks: Vec<u64> = stderr
        .lines()
        .filter_map(|l| l.strip_prefix("bench: "))
        .filter(|l| l.contains("actors alive") || l.contains("actors ready"))
        .map(|l| l.split('/').next().unwrap().parse().unwrap())
        .collect();
    assert!(ticks.len() >= 3, "{stderr}");
    assert!(ticks.windows(2).all(|w| w[0] <= w[1]), "{ticks:?}");
    assert!(
        stderr
            .lines()
            .any(|l| l.starts_with("bench done: 2000/2000 (100%)")),
        "{stderr}"
    );
}

/// (b) `kill -9` one actor mid-run: the supervisor restarts it, the run completes, and only the
/// killed actor can have lost batches (at most its credits' worth in flight).
#[test]
fn killed_actor_is_restarted_and_only_its_in_flight_batches_can_be_lost() {
    let _serial = serial();
    // 10 s: on a loaded 2-core CI host (ten of these tests run at once) the restart and the new
    // incarnation's hello can take seconds.
    let child = bench(&[
        "--actors",
        "2",
        "--duration",
        "10",
        "--envs-per-actor",
        "4",
        "--credits",
        "4",
    ])
    .spawn()
    .unwrap();
    let parent = child.id();
    let actors = wait_children(parent, "actor", 2);
    assert_eq!(actors.len(), 2);
    std::thread::sleep(Duration::from_millis(2500)); // mid-run
    let victim = *actors
        .iter()
        .find(|&&p| cmdline(p).contains("--id 0 "))
        .expect("actor 0");
    send_signal(victim, libc::SIGKILL);
    // the restarted actor is spawned by a parent that holds iceoryx2 descriptors: it must not inherit them
    let t0 = Instant::now();
    let restarted = loop {
        let r = children_of(parent)
            .into_iter()
            .find(|&p| cmdline(p).contains("--incarnation 1 "));
        if r.is_some() || t0.elapsed() > Duration::from_secs(7) {
            let seen: Vec<String> = children_of(parent).into_iter().map(cmdline).collect();
            break r.unwrap_or_else(|| panic!("no restarted actor among the children: {seen:?}"));
        }
        std::thread::sleep(Duration::from_millis(20));
    };
    std::thread::sleep(Duration::from_millis(300)); // let it open its own node
    let monitors: Vec<String> = std::fs::read_dir(format!("/proc/{restarted}/fd"))
        .unwrap()
        .flatten()
        .filter_map(|e| std::fs::read_link(e.path()).ok())
        .map(|l| l.to_string_lossy().into_owned())
        .filter(|l| l.contains(".node_monitor"))
        .collect();
    let owners: std::collections::BTreeSet<&str> = monitors
        .iter()
        .map(|m| m.rsplit('/').next().unwrap().split('.').next().unwrap())
        .collect();
    assert_eq!(
        owners.len(),
        1,
        "restarted actor holds other nodes' monitor files: {monitors:?}"
    );
    let out = wait_output(child, Duration::from_secs(60)).expect("bench finished");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("actor 0 exited unexpectedly (signal 9)"), "{err}");
    let j = last_json(&out.stdout).expect("json");
    assert!(
        j["restarts"].as_u64().unwrap() >= 1 && j["crashed"].as_u64().unwrap() >= 1,
        "{j}"
    );
    let lost = per_actor(&j, "lost");
    assert_eq!(lost[1], 0, "the other actor lost batches: {j}");
    assert!(lost[0] <= 4, "more than the killed actor's credits lost: {j}");
    assert_eq!(j["lost_batches"].as_u64().unwrap(), lost[0]);
    assert_eq!(per_actor(&j, "incarnations"), vec![2, 1], "{j}");
    // the restarted incarnation streamed and said goodbye
    assert_eq!(per_actor(&j, "goodbyes"), vec![1, 1], "{j}");
    assert!(shm_files(j["run"].as_str().unwrap()).is_empty());
}

/// (c) SIGTERM / SIGINT mid-run: everything is gone within 5 s, exit 0 / 130, no files of the run left.
fn signal_mid_run(sig: i32, expect_code: i32) {
    let child = bench(&["--actors", "2", "--duration", "60", "--envs-per-actor", "2"])
        .spawn()
        .unwrap();
    let parent = child.id();
    let mut pids = wait_children(parent, "actor", 2);
    pids.extend(wait_children(parent, "learner", 1));
    assert_eq!(pids.len(), 3, "learner + 2 actors");
    std::thread::sleep(Duration::from_millis(2000));
    let t0 = Instant::now();
    send_signal(parent, sig);
    let out =
        wait_output(child, Duration::from_secs(5)).expect("hive bench still running 5 s after the signal");
    while pids.iter().any(|&p| alive(p)) && t0.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        t0.elapsed() < Duration::from_secs(5),
        "children outlived the 5 s limit"
    );
    assert!(pids.iter().all(|&p| !alive(p)));
    assert_eq!(
        out.status.code(),
        Some(expect_code),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let j = last_json(&out.stdout).expect("json");
    assert_eq!(j["stop"], "signal");
    assert_eq!(j["lost_batches"], 0, "{j}");
    assert!(
        shm_files(j["run"].as_str().unwrap()).is_empty(),
        "files of the run left in /dev/shm"
    );
}

#[test]
fn sigterm_stops_everything_cleanly_with_status_0() {
    let _serial = serial();
    signal_mid_run(libc::SIGTERM, 0);
}

#[test]
fn sigint_stops_everything_cleanly_with_status_130() {
    let _serial = serial();
    signal_mid_run(libc::SIGINT, 130);
}

/// (e) SIGKILL of the whole tree leaves stale resources; the next start removes them and works.
#[test]
fn after_sigkill_of_the_whole_tree_the_next_start_cleans_up_and_works() {
    let _serial = serial();
    let child = bench(&["--actors", "2", "--duration", "60", "--envs-per-actor", "2"])
        .spawn()
        .unwrap();
    let parent = child.id();
    let mut pids = wait_children(parent, "actor", 2);
    pids.extend(wait_children(parent, "learner", 1));
    std::thread::sleep(Duration::from_millis(2000));
    let run = cmdline(pids[0])
        .split_whitespace()
        .skip_while(|w| *w != "--run")
        .nth(1)
        .expect("--run")
        .to_string();
    for &p in pids.iter().chain([&parent]) {
        send_signal(p, libc::SIGKILL);
    }
    let _ = wait_output(child, Duration::from_secs(5));
    let t0 = Instant::now();
    while pids.iter().any(|&p| alive(p)) && t0.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(20)); // orphans are reaped by init
    }
    assert!(
        !shm_files(&run).is_empty(),
        "a SIGKILLed run should leave files behind"
    );
    let out = bench(&["--actors", "1", "--duration", "1", "--envs-per-actor", "2"])
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j = last_json(&out.stdout).expect("json");
    assert_eq!(j["lost_batches"], 0);
    assert!(
        shm_files(&run).is_empty(),
        "stale files of the killed run remain: {:?}",
        shm_files(&run)
    );
}

/// A hung actor (alive, silent) misses its heartbeat deadline, is killed and restarted.
#[test]
fn hung_actor_is_killed_and_restarted() {
    let _serial = serial();
    let out = bench(&[
        "--actors",
        "2",
        // long enough for the restarted incarnation to connect and stream on a loaded host
        "--duration",
        "8",
        "--envs-per-actor",
        "2",
        "--hang-actor",
        "1",
        "--hang-after-ms",
        "500",
        "--heartbeat-timeout-ms",
        "1200",
    ])
    .output()
    .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert!(err.contains("actor 1 missed its heartbeat deadline"), "{err}");
    let j = last_json(&out.stdout).expect("json");
    assert!(
        j["hung_killed"].as_u64().unwrap() >= 1 && j["restarts"].as_u64().unwrap() >= 1,
        "{j}"
    );
    assert_eq!(per_actor(&j, "lost")[0], 0, "{j}");
    assert!(per_actor(&j, "incarnations")[1] >= 2, "{j}");
}

/// (f) bad input is refused with a message naming the problem and a non-zero status.
#[test]
fn bad_input_is_refused_clearly() {
    let _serial = serial();
    let cases: &[(&[&str], &str)] = &[
        (&["--actors", "0"], "--actors"),
        (&["--actors", "-1"], "invalid value '-1' for '--actors"),
        (
            &["--envs-per-actor", "-3"],
            "invalid value '-3' for '--envs-per-actor",
        ),
        (&["--duration", "-2"], "--duration -2: expected a positive number"),
        (&["--actors", "two"], "--actors"),
        (&["--env", "NoSuchEnv-v0"], "unknown environment `NoSuchEnv-v0`"),
        (&["--duration", "0"], "--duration 0: expected a positive number"),
        (
            &["--envs-per-actor", "4096", "--steps-per-batch", "100000000"],
            "/dev/shm has",
        ),
    ];
    for (args, needle) in cases {
        let out = bench(args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{args:?} was accepted");
        assert!(
            err.contains(needle),
            "{args:?}: stderr does not say `{needle}`:\n{err}"
        );
    }
}

/// (d) soak: 4 actors for 60 s at a low, steady rate (so the suite stays light): nothing lost and no
/// process grows by 5% or more between 10 s and the end.
#[test]
fn soak_four_actors_sixty_seconds_no_loss_no_growth() {
    let _serial = serial();
    let out = bench(&[
        "--actors",
        "4",
        "--duration",
        "60",
        "--envs-per-actor",
        "2",
        "--steps-per-batch",
        "32",
        "--batch-interval-ms",
        "5",
        "--rss-mark-s",
        "10",
    ])
    .output()
    .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let j = last_json(&out.stdout).expect("json");
    assert_eq!(j["lost_batches"], 0, "{j}");
    assert_eq!(j["restarts"], 0, "{j}");
    assert!(j["duration_s"].as_f64().unwrap() >= 59.0, "{j}");
    assert!(per_actor(&j, "received").iter().all(|&r| r > 1000), "{j}");
    let procs = j["processes"].as_array().unwrap();
    assert_eq!(procs.len(), 5);
    for p in procs {
        let (mark, end) = (
            p["rss_mark_kb"].as_f64().unwrap(),
            p["rss_end_kb"].as_f64().unwrap(),
        );
        assert!(mark > 0.0, "no RSS sample at 10 s: {p}");
        assert!(
            end < mark * 1.05,
            "RSS grew {:.1}% between 10 s and the end: {p}",
            100.0 * (end / mark - 1.0)
        );
    }
}

/// A learner crash ends the run with a message naming it; the actors are stopped and nothing of the
/// run is left.
#[test]
fn learner_crash_stops_the_run_with_a_message() {
    let _serial = serial();
    let child = bench(&["--actors", "2", "--duration", "60", "--envs-per-actor", "2"])
        .spawn()
        .unwrap();
    let parent = child.id();
    let mut pids = wait_children(parent, "learner", 1);
    pids.extend(wait_children(parent, "actor", 2));
    std::thread::sleep(Duration::from_millis(2000));
    send_signal(pids[0], libc::SIGKILL);
    let t0 = Instant::now();
    let out =
        wait_output(child, Duration::from_secs(10)).expect("hive bench did not stop after the learner died");
    assert!(t0.elapsed() < Duration::from_secs(6), "took {:?}", t0.elapsed());
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("the learner exited unexpectedly (signal 9)"),
        "{err}"
    );
    assert!(pids.iter().all(|&p| !alive(p)));
    let j = last_json(&out.stdout).expect("json");
    assert!(shm_files(j["run"].as_str().unwrap()).is_empty());
}

/// The restart limit: an actor that keeps failing ends the run (here: limit 0, one crash).
#[test]
fn restart_limit_gives_up_with_a_message() {
    let _serial = serial();
    let child = bench(&[
        "--actors",
        "1",
        "--duration",
        "60",
        "--envs-per-actor",
        "2",
        "--max-restarts",
        "0",
    ])
    .spawn()
    .unwrap();
    let parent = child.id();
    let actors = wait_children(parent, "actor", 1);
    std::thread::sleep(Duration::from_millis(1500));
    send_signal(actors[0], libc::SIGKILL);
    let out = wait_output(child, Duration::from_secs(10)).expect("hive bench did not give up");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("actor 0 failed 1 times (limit 0); giving up"),
        "{err}"
    );
}
