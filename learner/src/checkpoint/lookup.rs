//! Finding and reading checkpoints: a file, or a run directory's newest one; the header alone for
//! choosing among them.

use std::path::{Path, PathBuf};

use super::format::sections_of;
use super::record::{Header, decode};
use super::{Checkpoint, CheckpointError, EXTENSION};

/// Read and check a checkpoint: magic, version, length, CRC, sections, and that its config loads.
/// Whether its weights fit a network is for the code that builds one to check
/// ([`Checkpoint::check_network`], [`Checkpoint::restore_learner`]); `crate::network::id_for` names
/// the network a config builds.
pub fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        action: "read",
        source,
    })?;
    let ckpt = decode(&bytes, path)?;
    ckpt.config().map_err(|e| e.at(path))?;
    Ok(ckpt)
}

/// What the header says, from the first bytes of the file only (no CRC check): for choosing among
/// checkpoints without reading their weights and replay buffers.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub algo: String,
    pub env: String,
    pub env_steps: u64,
    pub updates: u64,
}

pub fn read_summary(path: &Path) -> Result<Summary, CheckpointError> {
    use std::io::Read;
    let io = |action, source| CheckpointError::Io {
        path: path.to_path_buf(),
        action,
        source,
    };
    let mut f = std::fs::File::open(path).map_err(|e| io("open", e))?;
    let mut head = Vec::new();
    // The header section is small JSON; 64 KiB holds it with room for long network descriptions.
    Read::by_ref(&mut f)
        .take(64 * 1024)
        .read_to_end(&mut head)
        .map_err(|e| io("read", e))?;
    let sections = sections_of(&head, path, false)?;
    let malformed = |reason: String| CheckpointError::Malformed {
        path: path.to_path_buf(),
        reason,
    };
    let Some(("header", header)) = sections.first().copied() else {
        return Err(malformed("the first section is not a complete `header`".into()));
    };
    let h: Header = serde_json::from_slice(header)
        .map_err(|e| malformed(format!("its header is not valid JSON: {e}")))?;
    Ok(Summary {
        algo: h.algo,
        env: h.env,
        env_steps: h.env_steps,
        updates: h.updates,
    })
}

/// The newest checkpoint of a run directory: among `run_dir/checkpoints/*.ckpt`, the one with the most
/// env steps (then updates, then the later modification time). Files whose header cannot be read are
/// passed over; if every file is unreadable, the first one's error is returned.
pub fn latest(run_dir: &Path) -> Result<PathBuf, CheckpointError> {
    let dir = run_dir.join("checkpoints");
    let entries = match std::fs::read_dir(&dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(CheckpointError::NoCheckpoint {
                dir: run_dir.to_path_buf(),
            });
        }
        Err(source) => {
            return Err(CheckpointError::Io {
                path: dir,
                action: "list",
                source,
            });
        }
    };
    let mut best: Option<((u64, u64, std::time::SystemTime), PathBuf)> = None;
    let mut first_error = None;
    for entry in entries.flatten() {
        let path = entry.path();
        let hidden = path
            .file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with('.'));
        if hidden || path.extension().is_none_or(|e| e != EXTENSION) {
            continue;
        }
        match read_summary(&path) {
            Ok(s) => {
                let mtime = entry
                    .metadata()
                    .and_then(|m| m.modified())
                    .unwrap_or(std::time::UNIX_EPOCH);
                let key = (s.env_steps, s.updates, mtime);
                if best.as_ref().is_none_or(|(k, _)| key > *k) {
                    best = Some((key, path));
                }
            }
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    match (best, first_error) {
        (Some((_, p)), _) => Ok(p),
        (None, Some(e)) => Err(e),
        (None, None) => Err(CheckpointError::NoCheckpoint {
            dir: run_dir.to_path_buf(),
        }),
    }
}

/// A `.ckpt` file as it is, or a run directory's [`latest`] checkpoint.
pub fn resolve(path: &Path) -> Result<PathBuf, CheckpointError> {
    if path.is_dir() {
        latest(path)
    } else {
        Ok(path.to_path_buf())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::test_support::{cartpole, cfg, full, temp_dir};
    use crate::checkpoint::write;
    use hive_common::nn::Activation;

    #[test]
    fn latest_picks_the_most_steps() {
        let dir = temp_dir("latest");
        assert!(matches!(latest(&dir), Err(CheckpointError::NoCheckpoint { .. })));
        let mut c = full(&cfg(&[]), &cartpole(&[16], Activation::Tanh));
        for (name, steps) in [
            ("step-2000.ckpt", 2000),
            ("step-10000.ckpt", 10_000),
            ("step-9000.ckpt", 9000),
        ] {
            c.env_steps = steps;
            write(&dir.join("checkpoints").join(name), &c).unwrap();
        }
        // Not checkpoints: another extension, a temp file, a broken file.
        std::fs::write(dir.join("checkpoints").join("notes.txt"), "x").unwrap();
        std::fs::write(dir.join("checkpoints").join(".final.ckpt.tmp-1"), "x").unwrap();
        std::fs::write(dir.join("checkpoints").join("broken.ckpt"), "HIVE").unwrap();
        assert_eq!(
            latest(&dir).unwrap(),
            dir.join("checkpoints").join("step-10000.ckpt")
        );
        assert_eq!(
            resolve(&dir).unwrap(),
            dir.join("checkpoints").join("step-10000.ckpt")
        );
        assert_eq!(read_summary(&latest(&dir).unwrap()).unwrap().env_steps, 10_000);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn read_refuses_a_config_that_does_not_load() {
        let dir = temp_dir("badconfig");
        let mut c = full(&cfg(&[]), &cartpole(&[16], Activation::Tanh));
        c.config_toml = "algo = 3".into();
        let path = dir.join("checkpoints").join("a.ckpt");
        write(&path, &c).unwrap();
        let msg = read(&path).unwrap_err().to_string();
        assert!(
            msg.contains("a.ckpt") && msg.contains("its config does not load"),
            "{msg}"
        );
        let _ = std::fs::remove_dir_all(&dir);
    }
}
