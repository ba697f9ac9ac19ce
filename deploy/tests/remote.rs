//! Remote actors over Zenoh between real hosts: network namespaces joined by veth pairs, the learner
//! in one, `hive actors` in two others (the `zenoh` feature; needs root and `ip`). Each test makes
//! its namespaces under names of its own and removes them when it ends, failed or not.
#![cfg(feature = "zenoh")]

use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

/// Process trees on a 2-core host: one test at a time.
static SERIAL: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

fn configs(file: &str) -> String {
    format!("{}/../configs/{file}", env!("CARGO_MANIFEST_DIR"))
}

fn tmp_dir(name: &str) -> String {
    let d = std::env::temp_dir().join(format!("hive-test-remote-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    d.display().to_string()
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip {args:?}: {e}"))?;
    match out.status.success() {
        true => Ok(()),
        false => Err(format!("ip {args:?}: {}", String::from_utf8_lossy(&out.stderr))),
    }
}

/// A learner host and `hosts` actor hosts, each a network namespace; actor host `i` is joined to the
/// learner's by its own veth pair on 10.<subnet>.<i>.0/24 (the learner .1, the host .2). Removed on
/// drop.
struct Hosts {
    learner: String,
    actors: Vec<String>,
    /// The learner's veth ends, `learner_if[i]` towards actor host `i`.
    learner_if: Vec<String>,
    subnet: u8,
}

impl Hosts {
    fn new(tag: &str, hosts: usize) -> Hosts {
        let id = std::process::id() % 100_000;
        let mut h = Hosts {
            learner: format!("hv{tag}{id}l"),
            actors: (0..hosts).map(|i| format!("hv{tag}{id}a{i}")).collect(),
            learner_if: (0..hosts).map(|i| format!("hv{tag}{id}l{i}")).collect(),
            // a subnet per test run, inside the namespaces only
            subnet: 200 + (id % 50) as u8,
        };
        if let Err(e) = h.make() {
            drop(h);
            panic!("making the test hosts: {e}");
        }
        h
    }

    fn make(&mut self) -> Result<(), String> {
        ip(&["netns", "add", &self.learner])?;
        ip(&["-n", &self.learner, "link", "set", "lo", "up"])?;
        for (i, ns) in self.actors.iter().enumerate() {
            let (l, a) = (&self.learner_if[i], format!("{}x", self.learner_if[i]));
            ip(&["netns", "add", ns])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
            ip(&[
                "link",
                "add",
                l,
                "netns",
                &self.learner,
                "type",
                "veth",
                "peer",
                "name",
                &a,
                "netns",
                ns,
            ])?;
            let net = format!("10.{}.{i}", self.subnet);
            ip(&[
                "-n",
                &self.learner,
                "addr",
                "add",
                &format!("{net}.1/24"),
                "dev",
                l,
            ])?;
            ip(&["-n", ns, "addr", "add", &format!("{net}.2/24"), "dev", &a])?;
            ip(&["-n", &self.learner, "link", "set", l, "up"])?;
            ip(&["-n", ns, "link", "set", &a, "up"])?;
        }
        Ok(())
    }

    /// The learner's address as actor host `i` reaches it.
    fn learner_addr(&self, i: usize, port: u16) -> String {
        format!("tcp/10.{}.{i}.1:{port}", self.subnet)
    }

    /// `hive ARGS` in namespace `ns`.
    fn hive(&self, ns: &str, args: &[&str]) -> Child {
        Command::new("ip")
            .args(["netns", "exec", ns, env!("CARGO_BIN_EXE_hive")])
            .args(args)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn hive in a namespace")
    }

    /// Take the link to actor host `i` down or up.
    fn link(&self, i: usize, up: bool) {
        ip(&[
            "-n",
            &self.learner,
            "link",
            "set",
            &self.learner_if[i],
            if up { "up" } else { "down" },
        ])
        .expect("link state");
    }
}

impl Drop for Hosts {
    fn drop(&mut self) {
        // deleting a namespace deletes its veth ends, and their peers with them
        for ns in self.actors.iter().chain(std::iter::once(&self.learner)) {
            let _ = ip(&["netns", "delete", ns]);
        }
    }
}

/// Whether this machine can make network namespaces (root, `ip`); a test without them says so.
fn can_make_hosts() -> bool {
    let ok = Command::new("ip")
        .args(["netns", "list"])
        .output()
        .is_ok_and(|o| o.status.success())
        && unsafe_free_is_root();
    if !ok {
        eprintln!("skipped: needs root and `ip` (iproute2) to make network namespaces");
    }
    ok
}

fn unsafe_free_is_root() -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("Uid:"))
                .map(|l| l.split_whitespace().nth(1) == Some("0"))
        })
        .unwrap_or(false)
}

/// Wait for `child` to end by itself, killing it after `limit` (a hang fails the test, it does not
/// block the suite).
fn wait_output(mut child: Child, limit: Duration) -> Output {
    let t0 = Instant::now();
    while child.try_wait().ok().flatten().is_none() && t0.elapsed() < limit {
        std::thread::sleep(Duration::from_millis(100));
    }
    if child.try_wait().ok().flatten().is_none() {
        let _ = child.kill();
    }
    child.wait_with_output().expect("output")
}

fn last_json(stdout: &[u8]) -> Option<serde_json::Value> {
    String::from_utf8_lossy(stdout)
        .lines()
        .rev()
        .find_map(|l| serde_json::from_str(l).ok())
}

fn port() -> u16 {
    7447 + (std::process::id() % 1000) as u16
}

/// The learner: `hive train` with `local` actor processes and `remote` remote slots.
fn learner(h: &Hosts, dir: &str, local: &str, remote: &str, extra: &[&str]) -> Child {
    let listen = format!("tcp/0.0.0.0:{}", port());
    let config = configs("cartpole-ppo.toml");
    let mut args = vec![
        "train",
        &config,
        "--actors",
        local,
        "--listen",
        &listen,
        "--remote-actors",
        remote,
        "-q",
        "--run-dir",
        dir,
    ];
    args.extend_from_slice(extra);
    let args: Vec<String> = args.iter().map(|s| s.to_string()).collect();
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    h.hive(&h.learner, &args)
}

/// `hive actors` on actor host `i`, named `name`, with `count` actors.
fn actors(h: &Hosts, i: usize, name: &str, count: &str) -> Child {
    let addr = h.learner_addr(i, port());
    h.hive(
        &h.actors[i],
        &["actors", "--connect", &addr, "--count", count, "--host", name],
    )
}

/// Issue 14: 1 local and 2 x 2 remote actors train CartPole to the end with nothing lost, every
/// remote actor and host counted; once the run ended, `hive actors` at its address fails, saying so.
#[test]
fn one_local_and_two_by_two_remote_actors_train_cartpole_with_nothing_lost() {
    let _serial = serial();
    if !can_make_hosts() {
        return;
    }
    let h = Hosts::new("t", 2);
    let dir = tmp_dir("train");
    let l = learner(&h, &dir, "1", "4", &["--steps", "100000"]);
    let a = actors(&h, 0, "a", "2");
    let b = actors(&h, 1, "b", "2");
    let out = wait_output(l, Duration::from_secs(600));
    let err = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() {
        let hosts: Vec<String> = [a, b]
            .into_iter()
            .map(|h| String::from_utf8_lossy(&wait_output(h, Duration::from_secs(5)).stderr).into_owned())
            .collect();
        panic!("{err}\nthe actor hosts said:\n{}", hosts.join("\n"));
    }
    let s = last_json(&out.stdout).expect("summary");
    for host in [a, b] {
        let o = wait_output(host, Duration::from_secs(60));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert_eq!(s["lost_batches"], 0, "{s}");
    assert_eq!(s["remote_actors"], 4, "{s}");
    assert_eq!(s["remote_hosts"], 2, "{s}");
    assert_eq!(s["actors"], 5, "{s}");
    // Five actors whose pace depends on the links: learning well above random play (~22) is
    // asserted, not the 475 a one-host run with a fixed seed reaches (BENCHMARKS.md).
    assert!(s["eval_return_mean"].as_f64().unwrap() >= 200.0, "{s}");
    let late = wait_output(actors(&h, 0, "late", "1"), Duration::from_secs(60));
    let err = String::from_utf8_lossy(&late.stderr);
    assert!(!late.status.success());
    assert!(err.contains("no learner answers at"), "{err}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A `hive actors` given an address where no learner listens ends with a clear message.
#[test]
fn a_wrong_address_fails_with_a_clear_message() {
    let _serial = serial();
    if !can_make_hosts() {
        return;
    }
    let h = Hosts::new("w", 1);
    let out = wait_output(actors(&h, 0, "a", "2"), Duration::from_secs(60));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("no learner answers at tcp/10."), "{err}");
}

/// A link down for 3 s mid-run, then up: the remote actors carry on, nothing the learner
/// acknowledged is lost and no batch is counted twice (repeats are counted apart, never used).
#[test]
fn a_link_down_for_three_seconds_loses_nothing() {
    let _serial = serial();
    if !can_make_hosts() {
        return;
    }
    let h = Hosts::new("c", 2);
    let dir = tmp_dir("cut");
    let l = learner(&h, &dir, "1", "4", &["--steps", "60000"]);
    let a = actors(&h, 0, "a", "2");
    let b = actors(&h, 1, "b", "2");
    // cut once the run trains (its metrics have rows)
    let csv = format!("{dir}/metrics.csv");
    let t0 = Instant::now();
    while std::fs::read_to_string(&csv).map_or(0, |s| s.lines().count()) < 3
        && t0.elapsed() < Duration::from_secs(300)
    {
        std::thread::sleep(Duration::from_millis(100));
    }
    h.link(0, false);
    std::thread::sleep(Duration::from_secs(3));
    h.link(0, true);
    let out = wait_output(l, Duration::from_secs(600));
    let err = String::from_utf8_lossy(&out.stderr);
    if !out.status.success() {
        let hosts: Vec<String> = [a, b]
            .into_iter()
            .map(|h| String::from_utf8_lossy(&wait_output(h, Duration::from_secs(5)).stderr).into_owned())
            .collect();
        panic!("{err}\nthe actor hosts said:\n{}", hosts.join("\n"));
    }
    let s = last_json(&out.stdout).expect("summary");
    for host in [a, b] {
        let o = wait_output(host, Duration::from_secs(60));
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    }
    assert_eq!(s["lost_batches"], 0, "{s}");
    assert_eq!(s["remote_actors"], 4, "{s}");
    let _ = std::fs::remove_dir_all(&dir);
}
