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
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let bytes = encode(ckpt);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(io("create", &tmp))?;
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
