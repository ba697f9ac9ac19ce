//! Writing checkpoints: atomically (temp file, fsync, rename, fsync of the directory), and the
//! [`Saver`] that decides when a running trainer writes one.

use std::io::Write;
use std::path::{Path, PathBuf};

use super::record::encode;
use super::{Checkpoint, CheckpointError, LATEST_NAME};

/// Write `ckpt` to `path` atomically (temp file in the same directory, fsync, rename, fsync the directory).
pub fn write(path: &Path, ckpt: &Checkpoint) -> Result<(), CheckpointError> {
    let io = |action: &'static str, p: &Path| {
        let p = p.to_path_buf();
        move |source| CheckpointError::Io {
            path: p,
            action,
            source,
        }
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "checkpoint".into());
    let bytes = encode(ckpt);
    let (tmp, mut f) = create_temp(&dir, &name).map_err(|(p, e)| io("create", &p)(e))?;
    let result = (|| {
        f.write_all(&bytes).map_err(io("write", &tmp))?;
        f.sync_all().map_err(io("fsync", &tmp))?;
        std::fs::rename(&tmp, path).map_err(io("rename into place", path))?;
        // The rename is durable once the directory entry is; a directory that cannot be opened for
        // syncing (some filesystems) still has the file, so this is best effort.
        if let Ok(d) = std::fs::File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// A new temp file `.<name>.tmp-<pid>-<random>` in `dir`, created with `create_new` (`O_CREAT |
/// O_EXCL`): never an existing file, never followed through a symlink someone put at a guessed name,
/// owner-only. The random part is a fresh `RandomState` hash (keyed from the OS's generator).
fn create_temp(dir: &Path, name: &str) -> Result<(PathBuf, std::fs::File), (PathBuf, std::io::Error)> {
    use std::hash::{BuildHasher, Hasher};
    use std::os::unix::fs::OpenOptionsExt;
    let mut last = None;
    for attempt in 0..16u32 {
        let mut h = std::collections::hash_map::RandomState::new().build_hasher();
        h.write_u32(attempt);
        let tmp = dir.join(format!(".{name}.tmp-{}-{:016x}", std::process::id(), h.finish()));
        match std::fs::OpenOptions::new()
            .write(true)
            .create_new(true)
            .mode(0o600)
            .open(&tmp)
        {
            Ok(f) => return Ok((tmp, f)),
            Err(e) if e.kind() == std::io::ErrorKind::AlreadyExists => last = Some((tmp, e)),
            Err(e) => return Err((tmp, e)),
        }
    }
    Err(last.unwrap_or_else(|| (dir.to_path_buf(), std::io::ErrorKind::AlreadyExists.into())))
}

/// Writes a run's checkpoints during training: `checkpoints/latest.ckpt`, at most every `every`
/// (none when `every` is `None`), and whenever the trainer is stopped early.
pub struct Saver {
    path: Option<PathBuf>,
    every: Option<std::time::Duration>,
    last: std::time::Instant,
}

impl Saver {
    /// Checkpoints into `run_dir/checkpoints/`, every `every_s` seconds (0: only when stopped).
    pub fn new(run_dir: &Path, every_s: f64) -> Saver {
        Saver {
            path: Some(run_dir.join("checkpoints").join(LATEST_NAME)),
            every: (every_s > 0.0).then(|| std::time::Duration::from_secs_f64(every_s)),
            last: std::time::Instant::now(),
        }
    }

    /// Writes nothing (tests, benchmarks, sweeps that keep only the final checkpoint).
    pub fn disabled() -> Saver {
        Saver {
            path: None,
            every: None,
            last: std::time::Instant::now(),
        }
    }

    /// Whether the periodic checkpoint is due.
    pub fn due(&self) -> bool {
        self.path.is_some() && self.every.is_some_and(|e| self.last.elapsed() >= e)
    }

    /// Writes `ckpt` (made only if there is somewhere to write it); returns the path written.
    pub fn save(
        &mut self,
        ckpt: impl FnOnce() -> Result<Checkpoint, CheckpointError>,
    ) -> Result<Option<PathBuf>, CheckpointError> {
        let Some(path) = &self.path else {
            return Ok(None);
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|source| CheckpointError::Io {
                path: dir.to_path_buf(),
                action: "create",
                source,
            })?;
        }
        write(path, &ckpt().map_err(|e| e.at(path))?)?;
        self.last = std::time::Instant::now();
        Ok(Some(path.clone()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::FINAL_NAME;
    use crate::checkpoint::test_support::{cartpole, cfg, full, temp_dir};
    use hive_common::nn::Activation;

    #[test]
    fn round_trip_keeps_every_section() {
        let dir = temp_dir("roundtrip");
        let cfg = cfg(&[]);
        let c = full(&cfg, &cartpole(&[64, 64], Activation::Tanh));
        let path = dir.join("checkpoints").join(FINAL_NAME);
        write(&path, &c).unwrap();
        let back = crate::checkpoint::read(&path).unwrap();
        assert_eq!(back, c);
        assert_eq!(back.config().unwrap(), cfg);
        // No temp file is left behind.
        let names: Vec<_> = std::fs::read_dir(dir.join("checkpoints"))
            .unwrap()
            .flatten()
            .collect();
        assert_eq!(names.len(), 1);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn the_temp_file_is_never_one_someone_else_put_there() {
        let dir = temp_dir("symlink");
        std::fs::create_dir_all(dir.join("checkpoints")).unwrap();
        let c = full(&cfg(&[]), &cartpole(&[16], Activation::Tanh));
        // The names the old writer used (pid-based, predictable), planted as symlinks to a victim.
        let victim = dir.join("victim");
        std::fs::write(&victim, b"keep").unwrap();
        let path = dir.join("checkpoints").join(FINAL_NAME);
        let planted = dir
            .join("checkpoints")
            .join(format!(".{FINAL_NAME}.tmp-{}", std::process::id()));
        std::os::unix::fs::symlink(&victim, &planted).unwrap();
        write(&path, &c).unwrap();
        assert_eq!(
            std::fs::read(&victim).unwrap(),
            b"keep",
            "written through a symlink"
        );
        assert_eq!(crate::checkpoint::read(&path).unwrap(), c);
        // Two writes take two different temp names.
        let (a, _) = create_temp(&dir, "x").unwrap();
        let (b, _) = create_temp(&dir, "x").unwrap();
        assert_ne!(a, b);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn saver_writes_latest_when_asked_and_nothing_when_disabled() {
        let dir = temp_dir("saver");
        let c = full(&cfg(&[]), &cartpole(&[16], Activation::Tanh));
        let mut saver = Saver::new(&dir, 0.0);
        assert!(!saver.due(), "every_s = 0: only when stopped");
        let path = saver.save(|| Ok(c.clone())).unwrap().unwrap();
        assert_eq!(path, dir.join("checkpoints").join(LATEST_NAME));
        assert_eq!(crate::checkpoint::read(&path).unwrap(), c);
        let mut off = Saver::disabled();
        assert!(!off.due());
        assert_eq!(off.save(|| Ok(c.clone())).unwrap(), None);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
