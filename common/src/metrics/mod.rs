//! What a training run records, once per update, in its run directory.
//!
//! [`MetricsLog`] is the one object a run writes to: each [`MetricsLog::log`] call adds a row to
//! `metrics.csv` ([`csv`]) and an event to a TensorBoard event file ([`tensorboard`]), so a user can watch
//! the run live with `tensorboard --logdir runs` and compare finished runs with `hive plot`.
//! Scalars go under CleanRL's names ([`names`]) so curves line up with the ones users already know.

pub mod crc32c;
pub mod csv;
pub mod names;
pub mod tensorboard;

pub use self::csv::{MetricsTable, read_csv};

use std::path::{Path, PathBuf};
use std::time::{SystemTime, UNIX_EPOCH};

/// The CSV file's name inside a run directory.
pub const CSV_FILE: &str = "metrics.csv";

/// Writes `metrics.csv` and a TensorBoard event file in one run directory.
pub struct MetricsLog {
    csv: csv::CsvWriter,
    events: tensorboard::EventWriter,
    /// Unix time at `create`: event wall times are this plus the caller's `wall_s`, so both files agree.
    start_unix: f64,
}

impl MetricsLog {
    /// Creates `metrics.csv` and `events.out.tfevents.<unix_secs>.<hostname>` in `run_dir` (created if
    /// missing). Refuses a directory that already has a `metrics.csv`: that is another run's record.
    pub fn create(run_dir: &Path) -> Result<MetricsLog, MetricsError> {
        std::fs::create_dir_all(run_dir).map_err(|source| MetricsError::Io {
            path: run_dir.to_path_buf(),
            action: "create",
            source,
        })?;
        let start_unix = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0);
        let csv = csv::CsvWriter::create(&run_dir.join(CSV_FILE))?;
        let events = tensorboard::EventWriter::create(run_dir, start_unix)?;
        Ok(MetricsLog {
            csv,
            events,
            start_unix,
        })
    }

    /// Continues a run directory's `metrics.csv` (see [`csv::CsvWriter::append`]) and starts a new
    /// TensorBoard event file next to the old ones (TensorBoard reads them as one run). Both records are
    /// cut back to `up_to` env steps first, the step of the checkpoint the run resumes from, so no step
    /// is logged twice. Returns the log and the last kept `wall_s`.
    pub fn append(run_dir: &Path, up_to: u64) -> Result<(MetricsLog, f64), MetricsError> {
        let start_unix = SystemTime::now()
            .duration_since(UNIX_EPOCH)
            .map(|d| d.as_secs_f64())
            .unwrap_or(0.0);
        let (csv, last_wall) = csv::CsvWriter::append(&run_dir.join(CSV_FILE), up_to)?;
        for old in event_files(run_dir)? {
            tensorboard::truncate_after(&old, i64::try_from(up_to).unwrap_or(i64::MAX))?;
        }
        // Event wall times go on from the last one's, as the CSV's do.
        let events = tensorboard::EventWriter::create(run_dir, start_unix)?;
        Ok((
            MetricsLog {
                csv,
                events,
                start_unix: start_unix - last_wall,
            },
            last_wall,
        ))
    }

    /// One row: `step` = env steps so far, `wall_s` since start; `scalars` as (name, value).
    /// CSV columns are fixed by the first call (env_steps, wall_s, then the names in order); later rows
    /// write the value for each known column (empty cell when missing; NaN written as empty too);
    /// a name never seen in the first row is still written to TensorBoard but not to the CSV.
    /// NaN is left out of the TensorBoard event too. Both files are flushed, so a live TensorBoard or `tail -f` sees every update.
    pub fn log(&mut self, step: u64, wall_s: f64, scalars: &[(&str, f64)]) -> Result<(), MetricsError> {
        self.csv.write_row(step, wall_s, scalars)?;
        let step = i64::try_from(step).unwrap_or(i64::MAX);
        self.events
            .write_scalars(step, self.start_unix + wall_s, scalars)?;
        self.flush()
    }

    /// Pushes everything written so far to the files.
    pub fn flush(&mut self) -> Result<(), MetricsError> {
        self.csv.flush()?;
        self.events.flush()
    }

    /// The CSV's scalar columns, as fixed by the first `log` (empty before it).
    pub fn csv_columns(&self) -> &[String] {
        self.csv.columns()
    }

    /// The TensorBoard event file being written.
    pub fn events_path(&self) -> &Path {
        self.events.path()
    }
}

/// The TensorBoard event files in `run_dir`.
fn event_files(run_dir: &Path) -> Result<Vec<PathBuf>, MetricsError> {
    let rd = std::fs::read_dir(run_dir).map_err(|source| MetricsError::Io {
        path: run_dir.to_path_buf(),
        action: "list",
        source,
    })?;
    Ok(rd
        .flatten()
        .filter(|e| {
            e.file_name()
                .to_string_lossy()
                .starts_with("events.out.tfevents.")
        })
        .map(|e| e.path())
        .collect())
}

/// Everything that can go wrong writing or reading metrics, with the file it happened to.
#[derive(Debug)]
pub enum MetricsError {
    /// Creating, reading or writing a file failed.
    Io {
        path: PathBuf,
        action: &'static str,
        source: std::io::Error,
    },
    /// A line of a metrics CSV is not what `MetricsLog` writes.
    MalformedCsv {
        path: PathBuf,
        line: usize,
        reason: String,
    },
    /// An event file's record fails its CRC, is cut short, or holds an undecodable protobuf.
    CorruptEvents {
        path: PathBuf,
        offset: u64,
        reason: String,
    },
    /// A scalar name that cannot be a CSV column.
    BadName { name: String, reason: &'static str },
}

impl std::fmt::Display for MetricsError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            MetricsError::Io { path, action, source } => {
                write!(f, "cannot {action} {}: {source}", path.display())
            }
            MetricsError::MalformedCsv { path, line, reason } => {
                write!(f, "{}:{line}: {reason}", path.display())
            }
            MetricsError::CorruptEvents { path, offset, reason } => {
                write!(
                    f,
                    "{}: corrupt event record at byte {offset}: {reason}",
                    path.display()
                )
            }
            MetricsError::BadName { name, reason } => {
                write!(
                    f,
                    "metric name {name:?} {reason}; expected a name like \"losses/value_loss\""
                )
            }
        }
    }
}

impl std::error::Error for MetricsError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            MetricsError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}
