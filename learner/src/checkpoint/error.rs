//! Why a checkpoint could not be written, read or used: every variant names the file.

use std::fmt;
use std::path::{Path, PathBuf};

use super::EXTENSION;
use super::format::{MAGIC, VERSION};
use super::record::hash_text;

/// Why a checkpoint could not be written, read or used. Every variant names the file.
#[derive(Debug)]
pub enum CheckpointError {
    Io {
        path: PathBuf,
        action: &'static str,
        source: std::io::Error,
    },
    /// The file does not start with [`MAGIC`].
    NotACheckpoint {
        path: PathBuf,
        found: Vec<u8>,
    },
    UnsupportedVersion {
        path: PathBuf,
        found: u32,
    },
    /// Shorter than its header says (a copy or a write that was cut off).
    Truncated {
        path: PathBuf,
        expected: u64,
        got: u64,
    },
    /// Longer than its header says.
    TrailingBytes {
        path: PathBuf,
        expected: u64,
        got: u64,
    },
    /// The payload's CRC differs from the stored one: the bytes changed after writing.
    Corrupt {
        path: PathBuf,
        stored: u32,
        computed: u32,
    },
    /// The CRC is right but the sections are not what a Hive writer produces.
    Malformed {
        path: PathBuf,
        reason: String,
    },
    /// The config cannot build a network at all (unknown env, unsupported action space).
    Network {
        path: PathBuf,
        reason: String,
    },
    /// The weights belong to another network than the config builds.
    NetworkMismatch {
        path: PathBuf,
        checkpoint: String,
        checkpoint_params: usize,
        /// `None`: written before checkpoints stored the spec hash.
        checkpoint_hash: Option<u64>,
        expected: String,
        expected_params: usize,
        expected_hash: u64,
    },
    /// A run directory with no `checkpoints/*.ckpt`.
    NoCheckpoint {
        dir: PathBuf,
    },
}

impl CheckpointError {
    /// The same error, naming `path` (errors made away from the file get its name here).
    pub fn at(mut self, at: &Path) -> Self {
        match &mut self {
            CheckpointError::Io { path, .. }
            | CheckpointError::NotACheckpoint { path, .. }
            | CheckpointError::UnsupportedVersion { path, .. }
            | CheckpointError::Truncated { path, .. }
            | CheckpointError::TrailingBytes { path, .. }
            | CheckpointError::Corrupt { path, .. }
            | CheckpointError::Malformed { path, .. }
            | CheckpointError::Network { path, .. }
            | CheckpointError::NetworkMismatch { path, .. } => *path = at.to_path_buf(),
            CheckpointError::NoCheckpoint { .. } => {}
        }
        self
    }
}

impl fmt::Display for CheckpointError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CheckpointError::Io { path, action, source } => {
                write!(f, "cannot {action} checkpoint {}: {source}", path.display())
            }
            CheckpointError::NotACheckpoint { path, found } => write!(
                f,
                "{} is not a Hive checkpoint: it starts with {:?}, a checkpoint starts with {:?}",
                path.display(),
                String::from_utf8_lossy(found),
                String::from_utf8_lossy(&MAGIC)
            ),
            CheckpointError::UnsupportedVersion { path, found } => write!(
                f,
                "checkpoint {} has format version {found}; this hive reads version {VERSION}",
                path.display()
            ),
            CheckpointError::Truncated { path, expected, got } => write!(
                f,
                "checkpoint {} is truncated: expected {expected} bytes, got {got}",
                path.display()
            ),
            CheckpointError::TrailingBytes { path, expected, got } => write!(
                f,
                "checkpoint {} is corrupt: expected {expected} bytes, got {got} (extra bytes at the end)",
                path.display()
            ),
            CheckpointError::Corrupt {
                path,
                stored,
                computed,
            } => write!(
                f,
                "checkpoint {} is corrupt: its CRC-32C is {computed:08x}, the header says {stored:08x}",
                path.display()
            ),
            CheckpointError::Malformed { path, reason } => {
                write!(f, "checkpoint {} is malformed: {reason}", path.display())
            }
            CheckpointError::Network { path, reason } => {
                write!(
                    f,
                    "checkpoint {}: cannot build its network: {reason}",
                    path.display()
                )
            }
            CheckpointError::NetworkMismatch {
                path,
                checkpoint,
                checkpoint_params,
                checkpoint_hash,
                expected,
                expected_params,
                expected_hash,
            } => write!(
                f,
                "checkpoint {} holds another network than the config builds: checkpoint `{checkpoint}` \
                 ({checkpoint_params} parameters, {}), config `{expected}` ({expected_params} parameters, {})",
                path.display(),
                hash_text(*checkpoint_hash),
                hash_text(Some(*expected_hash))
            ),
            CheckpointError::NoCheckpoint { dir } => write!(
                f,
                "no checkpoint in {}: expected a run directory with checkpoints/*.{EXTENSION}, or a .{EXTENSION} file",
                dir.display()
            ),
        }
    }
}

impl std::error::Error for CheckpointError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            CheckpointError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}
