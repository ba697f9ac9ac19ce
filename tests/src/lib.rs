//! Helpers for the end-to-end tests: find (and build) the real `hive` binary, run it, read its JSON.

use std::path::PathBuf;
use std::process::Command;
use std::sync::OnceLock;

/// The `target/<profile>` directory this test executable was built into.
fn profile_dir() -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let deps = exe.parent().expect("deps dir");
    deps.parent().expect("profile dir").to_path_buf()
}

/// The `hive` binary, built (or confirmed up to date) once per test process. Cargo sets
/// `CARGO_BIN_EXE_*` only for the package owning a binary, and `cargo test --workspace` does not
/// build other packages' binaries, so this builds it with the same cargo, profile and target dir.
/// `HIVE_BIN` overrides.
pub fn hive_bin() -> PathBuf {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| {
        if let Ok(p) = std::env::var("HIVE_BIN") {
            return PathBuf::from(p);
        }
        let dir = profile_dir();
        let profile = dir
            .file_name()
            .and_then(|s| s.to_str())
            .unwrap_or("debug")
            .to_string();
        let target = dir.parent().expect("target dir").to_path_buf();
        let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
        let mut c = Command::new(cargo);
        c.args([
            "build",
            "-q",
            "-p",
            "hive-deploy",
            "--bin",
            "hive",
            "--target-dir",
        ])
        .arg(&target);
        if profile == "release" {
            c.arg("--release");
        } else if profile != "debug" {
            c.args(["--profile", &profile]);
        }
        c.current_dir(env!("CARGO_MANIFEST_DIR"));
        let st = c.status().expect("running cargo build for the hive binary");
        assert!(st.success(), "building the hive binary failed");
        let bin = dir.join("hive");
        assert!(bin.exists(), "{} missing after build", bin.display());
        bin
    })
    .clone()
}

/// The last line of `stdout` that parses as a JSON object.
pub fn last_json(stdout: &[u8]) -> Option<serde_json::Value> {
    String::from_utf8_lossy(stdout).lines().rev().find_map(|l| {
        serde_json::from_str::<serde_json::Value>(l)
            .ok()
            .filter(|v| v.is_object())
    })
}

/// Pids of the direct children of `pid` (from /proc).
pub fn children_of(pid: u32) -> Vec<u32> {
    let mut out = vec![];
    let Ok(rd) = std::fs::read_dir("/proc") else {
        return out;
    };
    for e in rd.flatten() {
        let Ok(p) = e.file_name().to_string_lossy().parse::<u32>() else {
            continue;
        };
        let Ok(stat) = std::fs::read_to_string(format!("/proc/{p}/stat")) else {
            continue;
        };
        // fields after the ")" of the command name: state ppid ...
        let Some(rest) = stat.rsplit_once(')').map(|(_, r)| r) else {
            continue;
        };
        let mut it = rest.split_whitespace();
        let (_state, ppid) = (it.next(), it.next().and_then(|s| s.parse::<u32>().ok()));
        if ppid == Some(pid) {
            out.push(p);
        }
    }
    out
}

/// The process's command line, space separated.
pub fn cmdline(pid: u32) -> String {
    std::fs::read(format!("/proc/{pid}/cmdline"))
        .map(|b| String::from_utf8_lossy(&b).replace('\0', " "))
        .unwrap_or_default()
}

/// Whether `pid` still exists and is not a zombie.
pub fn alive(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => !s
            .rsplit_once(')')
            .is_some_and(|(_, r)| r.trim_start().starts_with('Z')),
        Err(_) => false,
    }
}

/// Files of run `run` in /dev/shm.
pub fn shm_files(run: &str) -> Vec<String> {
    let prefix =
        hive_common::shm::RunId::new(run).map_or_else(|_| format!("hive_{run}_"), |r| r.file_prefix());
    std::fs::read_dir("/dev/shm")
        .map(|rd| {
            rd.flatten()
                .map(|e| e.file_name().to_string_lossy().into_owned())
                .filter(|n| n.starts_with(&prefix))
                .collect()
        })
        .unwrap_or_default()
}

/// Wait for `child` to finish, at most `limit`; `None` if it is still running.
pub fn wait_output(child: std::process::Child, limit: std::time::Duration) -> Option<std::process::Output> {
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        let _ = tx.send(child.wait_with_output());
    });
    rx.recv_timeout(limit).ok().and_then(Result::ok)
}

/// Children of `parent` whose command line names `role`, waiting (up to 10 s) until `want` exist.
pub fn wait_children(parent: u32, role: &str, want: usize) -> Vec<u32> {
    let t0 = std::time::Instant::now();
    loop {
        let c: Vec<u32> = children_of(parent)
            .into_iter()
            .filter(|&p| cmdline(p).contains(&format!(" {role} ")))
            .collect();
        if c.len() >= want || t0.elapsed() > std::time::Duration::from_secs(10) {
            return c;
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}

/// Send `sig` to `pid`.
pub fn send_signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a pid the test started (or one of its children).
    unsafe { libc::kill(pid as i32, sig) };
}

/// A fresh temporary directory path for a test's run, `hive-<prefix>-<name>-<pid>` (removed if left
/// over from an earlier run), removed again when the guard drops, so a test leaves nothing in /tmp
/// whether it passes or fails. It reads as the path's text (`&dir`, `format!("{dir}/…")`).
pub fn tmp_dir(prefix: &str, name: &str) -> TempDir {
    let d = std::env::temp_dir().join(format!("hive-{prefix}-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    TempDir(d.display().to_string())
}

/// A run directory removed on drop (see [`tmp_dir`]).
#[derive(Debug)]
pub struct TempDir(String);

impl std::ops::Deref for TempDir {
    type Target = str;
    fn deref(&self) -> &str {
        &self.0
    }
}

impl AsRef<std::path::Path> for TempDir {
    fn as_ref(&self) -> &std::path::Path {
        std::path::Path::new(&self.0)
    }
}

impl std::fmt::Display for TempDir {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The rows of a run's `metrics.csv` without the columns that measure time.
pub fn metrics(dir: &str) -> Vec<String> {
    let csv = std::fs::read_to_string(format!("{dir}/metrics.csv")).expect("metrics.csv");
    let mut lines = csv.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let keep: Vec<usize> = (0..header.len())
        .filter(|&i| !(header[i].starts_with("time/") || header[i] == "wall_s" || header[i] == "charts/SPS"))
        .collect();
    lines
        .map(|l| {
            let cells: Vec<&str> = l.split(',').collect();
            keep.iter().map(|&i| cells[i]).collect::<Vec<_>>().join(",")
        })
        .collect()
}
