//! Host resources around iceoryx2: quiet logging, the monotonic clock, stale-resource cleanup after a
//! SIGKILL, the `/dev/shm` free-space check and finding a run's files.

use super::names::{RunId, iox_config, user_prefix};
use iceoryx2::prelude::*;
use std::path::{Path, PathBuf};

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";
/// iceoryx2's root for node and service metadata (its compiled-in default).
pub const IOX_ROOT: &str = "/tmp/iceoryx2";

/// Users see Hive's output, not iceoryx2's: errors only, unless `IOX2_LOG_LEVEL` says otherwise.
pub fn quiet_iceoryx2_logging() {
    set_log_level_from_env_or(LogLevel::Error);
}

/// `CLOCK_MONOTONIC` in ns: one clock for every process on the host, so send → receive latency can be
/// measured across processes.
pub fn now_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: valid out-pointer; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// The files of this user's Hive runs in `/dev/shm` and under iceoryx2's root; another user's (or
/// another program's) are never listed, so nothing here can remove them.
fn hive_entries() -> Vec<PathBuf> {
    fn walk(dir: &Path, prefix: &str, depth: usize, out: &mut Vec<PathBuf>) {
        let Ok(rd) = std::fs::read_dir(dir) else { return };
        for e in rd.flatten() {
            let p = e.path();
            if e.file_name().to_string_lossy().starts_with(prefix) {
                out.push(p.clone());
            }
            if depth > 0 && p.is_dir() {
                walk(&p, prefix, depth - 1, out);
            }
        }
    }
    let prefix = user_prefix();
    let mut out = vec![];
    walk(Path::new(SHM_DIR), &prefix, 0, &mut out);
    walk(Path::new(IOX_ROOT), &prefix, 3, &mut out);
    out
}

/// Every file of `run` in `/dev/shm` and under iceoryx2's root (empty once the run is cleanly gone).
pub fn run_files(run: &RunId) -> Vec<PathBuf> {
    let prefix = run.file_prefix();
    hive_entries()
        .into_iter()
        .filter(|p| {
            p.file_name()
                .is_some_and(|n| n.to_string_lossy().starts_with(&prefix))
        })
        .collect()
}

/// Run ids that have files on this host.
pub fn runs_with_files() -> Vec<RunId> {
    let user = user_prefix();
    let mut runs: Vec<RunId> = hive_entries()
        .iter()
        .filter_map(|p| {
            let n = p.file_name()?.to_string_lossy().into_owned();
            let rest = n.strip_prefix(&user)?;
            RunId::new(rest.split('_').next()?).ok()
        })
        .collect();
    runs.sort_by(|a, b| a.as_str().cmp(b.as_str()));
    runs.dedup();
    runs
}

/// What [`cleanup_stale`] did.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct Cleanup {
    pub dead_nodes_removed: usize,
    pub failed: usize,
    /// Leftover files (e.g. the per-prefix management segment) of runs with no live node.
    pub files_removed: usize,
}

/// (alive, dead) nodes of `run`.
pub fn node_counts(run: &RunId) -> (usize, usize) {
    let (mut alive, mut dead) = (0, 0);
    if let Ok(cfg) = iox_config(run) {
        let _ = Node::<ipc::Service>::list(&cfg, |state| {
            match state {
                NodeState::Dead(_) => dead += 1,
                _ => alive += 1, // alive, or not inspectable: never touch it
            }
            CallbackProgression::Continue
        });
    }
    (alive, dead)
}

/// Remove every remaining file of `run` once no node of it is alive (iceoryx2 keeps a per-prefix
/// management segment after the last node is gone). Returns how many files were removed.
pub fn remove_run_files(run: &RunId) -> usize {
    if node_counts(run).0 > 0 {
        return 0;
    }
    let mut n = 0;
    for f in run_files(run) {
        let removed = if f.is_dir() {
            std::fs::remove_dir_all(&f)
        } else {
            std::fs::remove_file(&f)
        };
        n += usize::from(removed.is_ok());
    }
    n
}

/// Remove the resources of dead nodes (processes that were SIGKILLed) of every Hive run on this host,
/// then the leftover files of runs that had dead nodes and now have no live one (a whole killed run).
/// Nodes of live processes are left alone, so parallel runs are safe. A killed child that has not
/// been reaped yet (a zombie) still counts as alive.
pub fn cleanup_stale() -> Cleanup {
    let mut c = Cleanup::default();
    for run in runs_with_files() {
        let Ok(cfg) = iox_config(&run) else { continue };
        let (mut removed, mut alive) = (0, 0);
        let _ = Node::<ipc::Service>::list(&cfg, |state| {
            match state {
                NodeState::Dead(d) => match d.try_remove_stale_resources() {
                    Ok(()) => removed += 1,
                    Err(_) => c.failed += 1,
                },
                _ => alive += 1,
            }
            CallbackProgression::Continue
        });
        c.dead_nodes_removed += removed;
        if removed > 0 && alive == 0 {
            c.files_removed += remove_run_files(&run);
        }
    }
    c
}

/// `/dev/shm` cannot hold what a run plans (a full `/dev/shm` kills with SIGBUS, not an error).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ShmSpaceError {
    pub free_bytes: u64,
    pub planned_bytes: u64,
    pub what: String,
}

impl ShmSpaceError {
    /// What the check asks to be free: [`shm_needed`] of the plan.
    pub fn needed_bytes(&self) -> u64 {
        shm_needed(self.planned_bytes)
    }
}

impl std::fmt::Display for ShmSpaceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let mib = |b: u64| b as f64 / 1048576.0;
        write!(
            f,
            "{SHM_DIR} has {} bytes ({:.1} MiB) free but this run needs {} bytes ({:.1} MiB): it plans \
             {:.1} MiB of shared memory ({}) and 10% for iceoryx2's management; enlarge {SHM_DIR} \
             (`docker run --shm-size={}`, a Kubernetes emptyDir with medium Memory and that sizeLimit; \
             `hive config shm CONFIG` prints it) or plan smaller batches / fewer actors",
            self.free_bytes,
            mib(self.free_bytes),
            self.needed_bytes(),
            mib(self.needed_bytes()),
            mib(self.planned_bytes),
            self.what,
            self.needed_bytes()
        )
    }
}

impl std::error::Error for ShmSpaceError {}

/// Free bytes in `dir` (statvfs).
pub fn free_bytes(dir: &str) -> Option<u64> {
    let path = std::ffi::CString::new(dir).ok()?;
    let mut st: libc::statvfs = unsafe { std::mem::zeroed() };
    // SAFETY: valid C string and out-pointer.
    let rc = unsafe { libc::statvfs(path.as_ptr(), &mut st) };
    (rc == 0).then_some(st.f_bavail as u64 * st.f_frsize as u64)
}

/// The free `/dev/shm` a plan of `planned_bytes` needs: the plan and 10% head-room for iceoryx2's own
/// management segments. The one number both the check and `hive config shm` (deploy files) use.
pub fn shm_needed(planned_bytes: u64) -> u64 {
    planned_bytes.saturating_add(planned_bytes / 10)
}

/// Refuse a plan that does not fit into free `/dev/shm` ([`shm_needed`]). Where `/dev/shm` cannot be
/// read the check passes: there is nothing better to say.
pub fn check_shm_space(planned_bytes: u64, what: &str) -> Result<(), ShmSpaceError> {
    let Some(free) = free_bytes(SHM_DIR) else {
        return Ok(());
    };
    if shm_needed(planned_bytes) > free {
        return Err(ShmSpaceError {
            free_bytes: free,
            planned_bytes,
            what: what.to_string(),
        });
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shm_check_refuses_an_impossible_plan_with_numbers() {
        assert!(check_shm_space(1, "one byte").is_ok());
        if free_bytes(SHM_DIR).is_some() {
            let e = check_shm_space(u64::MAX / 2, "a test plan").unwrap_err();
            let s = e.to_string();
            assert!(
                s.contains("MiB) free")
                    && s.contains(&format!("needs {} bytes", shm_needed(u64::MAX / 2)))
                    && s.contains("a test plan")
                    && s.contains("--shm-size"),
                "{s}"
            );
        }
    }

    #[test]
    fn cleanup_never_touches_another_users_or_another_prefixs_files() {
        // SAFETY: getuid(2) has no preconditions.
        let other = unsafe { libc::getuid() }.wrapping_add(1);
        let tag = format!("{:x}", std::process::id());
        let foreign = [
            format!("hive_u{other}_z{tag}_x"), // another user's run
            format!("hive_z{tag}_x"),          // the unscoped names before the uid
            format!("other_hive_u0_z{tag}_x"), // another program's
        ];
        let paths: Vec<_> = foreign.iter().map(|n| Path::new(SHM_DIR).join(n)).collect();
        for p in &paths {
            std::fs::write(p, b"x").unwrap();
        }
        let listed = runs_with_files();
        let _ = cleanup_stale();
        let kept: Vec<bool> = paths.iter().map(|p| p.exists()).collect();
        for p in &paths {
            let _ = std::fs::remove_file(p);
        }
        assert!(
            listed.iter().all(|r| !r.as_str().contains(&tag)),
            "another prefix's run listed: {listed:?}"
        );
        assert_eq!(kept, [true; 3], "cleanup removed a file that is not this user's");
        let mine = RunId::new(&format!("z{tag}")).unwrap();
        assert!(mine.file_prefix().starts_with(&user_prefix()));
    }

    #[test]
    fn clock_is_monotonic() {
        let a = now_ns();
        assert!(now_ns() >= a);
    }
}
