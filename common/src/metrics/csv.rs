//! `metrics.csv`: one row per training update, columns fixed by the first row.
//!
//! Plain comma-separated numbers with a header line. Names may not contain a comma, a quote or a line
//! break, so no quoting is ever needed and any spreadsheet or `pandas.read_csv` reads the file as it is.
//! A missing value (and NaN) is an empty cell.

use super::MetricsError;
use std::fmt::Write as _;
use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The two columns every row starts with.
pub const STEP_COLUMN: &str = "env_steps";
pub const WALL_COLUMN: &str = "wall_s";

/// Writes rows to one CSV file; the header is written with the first row.
pub struct CsvWriter {
    path: PathBuf,
    out: BufWriter<File>,
    /// The scalar columns after `env_steps, wall_s`, empty until the first row.
    columns: Vec<String>,
    // Reused per row: the value of each column, and the line being built.
    row: Vec<f64>,
    line: String,
}

impl CsvWriter {
    /// Creates `path`; refuses to overwrite an existing file (it would be a previous run's data).
    pub fn create(path: &Path) -> Result<CsvWriter, MetricsError> {
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(path)
            .map_err(|source| MetricsError::Io {
                path: path.to_path_buf(),
                action: "create",
                source,
            })?;
        Ok(CsvWriter {
            path: path.to_path_buf(),
            out: BufWriter::new(file),
            columns: Vec::new(),
            row: Vec::new(),
            line: String::new(),
        })
    }

    /// Continues the file a resumed run left: its header fixes the columns, a last line cut off
    /// mid-write is dropped, and so is every row past `up_to` env steps (the step of the checkpoint the
    /// run resumes from: a learner killed after its checkpoint logged updates the resumed run trains
    /// again), so new rows go after the old ones with no step twice. Returns the writer and the last
    /// kept row's `wall_s` (0 when there is none), so wall time can go on from there. A missing file
    /// is created.
    pub fn append(path: &Path, up_to: u64) -> Result<(CsvWriter, f64), MetricsError> {
        if !path.exists() {
            return Ok((CsvWriter::create(path)?, 0.0));
        }
        let io = |action: &'static str| {
            move |source| MetricsError::Io {
                path: path.to_path_buf(),
                action,
                source,
            }
        };
        let table = read_csv(path)?;
        if table.column_index(WALL_COLUMN) != Some(1) || table.column_index(STEP_COLUMN) != Some(0) {
            return Err(MetricsError::MalformedCsv {
                path: path.to_path_buf(),
                line: 1,
                reason: format!("the header does not start with {STEP_COLUMN},{WALL_COLUMN}"),
            });
        }
        let text = std::fs::read(path).map_err(io("read"))?;
        let (keep, last_wall) = kept_prefix(&text, up_to);
        let file = OpenOptions::new().write(true).open(path).map_err(io("open"))?;
        file.set_len(keep as u64).map_err(io("truncate"))?;
        let file = OpenOptions::new().append(true).open(path).map_err(io("open"))?;
        let columns = table.metric_names().map(str::to_string).collect();
        let w = CsvWriter {
            path: path.to_path_buf(),
            out: BufWriter::new(file),
            columns,
            row: Vec::new(),
            line: String::new(),
        };
        Ok((w, if last_wall.is_nan() { 0.0 } else { last_wall }))
    }

    /// The scalar columns (after `env_steps, wall_s`); empty before the first row.
    pub fn columns(&self) -> &[String] {
        &self.columns
    }

    /// Writes one row. The first call fixes the columns and writes the header; later calls write the
    /// value of each known column, leave the cell empty where a name is missing, and skip unknown names.
    pub fn write_row(&mut self, step: u64, wall_s: f64, scalars: &[(&str, f64)]) -> Result<(), MetricsError> {
        self.line.clear();
        if self.columns.is_empty() {
            self.set_columns(scalars)?;
            self.line.push_str(STEP_COLUMN);
            self.line.push(',');
            self.line.push_str(WALL_COLUMN);
            for name in &self.columns {
                self.line.push(',');
                self.line.push_str(name);
            }
            self.line.push('\n');
        }
        self.row.clear();
        self.row.resize(self.columns.len(), f64::NAN);
        for &(name, value) in scalars {
            // A linear scan: a few dozen columns, once per update.
            if let Some(i) = self.columns.iter().position(|c| c == name) {
                self.row[i] = value;
            }
        }
        let _ = write!(self.line, "{step}");
        self.line.push(',');
        push_value(&mut self.line, wall_s);
        for &value in &self.row {
            self.line.push(',');
            push_value(&mut self.line, value);
        }
        self.line.push('\n');
        self.out
            .write_all(self.line.as_bytes())
            .map_err(|source| MetricsError::Io {
                path: self.path.clone(),
                action: "write",
                source,
            })
    }

    pub fn flush(&mut self) -> Result<(), MetricsError> {
        self.out.flush().map_err(|source| MetricsError::Io {
            path: self.path.clone(),
            action: "write",
            source,
        })
    }

    fn set_columns(&mut self, scalars: &[(&str, f64)]) -> Result<(), MetricsError> {
        let mut columns: Vec<String> = Vec::with_capacity(scalars.len());
        for &(name, _) in scalars {
            let reason = if name.is_empty() {
                Some("is empty")
            } else if name.contains([',', '"', '\n', '\r']) {
                Some("contains a comma, a quote or a line break")
            } else if name == STEP_COLUMN || name == WALL_COLUMN {
                Some("is one of the two columns every row starts with (env_steps, wall_s)")
            } else if columns.iter().any(|c| c == name) {
                Some("appears twice in the first row")
            } else {
                None
            };
            if let Some(reason) = reason {
                return Err(MetricsError::BadName {
                    name: name.to_string(),
                    reason,
                });
            }
            columns.push(name.to_string());
        }
        self.columns = columns;
        Ok(())
    }
}

/// NaN is written as an empty cell; every other value in Rust's shortest form that reads back exactly.
fn push_value(line: &mut String, value: f64) {
    if !value.is_nan() {
        let _ = write!(line, "{value}");
    }
}

/// A whole `metrics.csv`: column names, and rows of numbers (NaN for an empty cell).
#[derive(Debug, Clone, PartialEq)]
pub struct MetricsTable {
    /// All columns, `env_steps` and `wall_s` first.
    pub columns: Vec<String>,
    /// One entry per row, each as long as `columns`.
    pub rows: Vec<Vec<f64>>,
}

impl MetricsTable {
    /// The index of a column by name.
    pub fn column_index(&self, name: &str) -> Option<usize> {
        self.columns.iter().position(|c| c == name)
    }

    /// One column's values, top to bottom; `None` if there is no such column.
    pub fn column(&self, name: &str) -> Option<Vec<f64>> {
        let i = self.column_index(name)?;
        Some(self.rows.iter().map(|row| row[i]).collect())
    }

    /// The scalar metrics (every column but `env_steps` and `wall_s`).
    pub fn metric_names(&self) -> impl Iterator<Item = &str> {
        self.columns
            .iter()
            .map(String::as_str)
            .filter(|c| *c != STEP_COLUMN && *c != WALL_COLUMN)
    }
}

/// How many bytes of a CSV's `text` to keep to end on the last complete row at or before `up_to` env
/// steps (rows are in step order: the first past it ends the prefix), and that row's `wall_s` (NaN for
/// none). The header line is always kept.
fn kept_prefix(text: &[u8], up_to: u64) -> (usize, f64) {
    let mut keep = 0;
    let mut last_wall = f64::NAN;
    for (n, line) in text.split_inclusive(|&b| b == b'\n').enumerate() {
        if line.last() != Some(&b'\n') {
            break;
        }
        if n > 0 {
            let row = String::from_utf8_lossy(line);
            let mut cells = row.trim_end().split(',');
            let step = cells.next().and_then(|c| c.trim().parse::<f64>().ok());
            if step.is_none_or(|s| s > up_to as f64) {
                break;
            }
            last_wall = cells
                .next()
                .and_then(|c| c.trim().parse().ok())
                .unwrap_or(f64::NAN);
        }
        keep += line.len();
    }
    (keep, last_wall)
}

/// Reads a metrics CSV. Empty lines are skipped; a row whose cell count differs from the header's, or a
/// cell that is not a number, is refused with its line number — except a last line with no line break
/// yet that does not parse: a run still writing it, so it is left for the next read.
pub fn read_csv(path: &Path) -> Result<MetricsTable, MetricsError> {
    let text = std::fs::read_to_string(path).map_err(|source| MetricsError::Io {
        path: path.to_path_buf(),
        action: "read",
        source,
    })?;
    let malformed = |line: usize, reason: String| MetricsError::MalformedCsv {
        path: path.to_path_buf(),
        line,
        reason,
    };
    let lines: Vec<&str> = text.lines().map(|l| l.trim_end_matches('\r')).collect();
    let Some(header_at) = lines.iter().position(|l| !l.trim().is_empty()) else {
        return Err(malformed(1, "the file is empty; expected a header line".into()));
    };
    let columns: Vec<String> = lines[header_at]
        .split(',')
        .map(|c| c.trim().to_string())
        .collect();
    let unterminated_last = !text.ends_with('\n');
    let mut rows = Vec::new();
    for (i, line) in lines.iter().enumerate().skip(header_at + 1) {
        if line.trim().is_empty() {
            continue;
        }
        match parse_row(line, &columns) {
            Ok(row) => rows.push(row),
            Err(_) if unterminated_last && i == lines.len() - 1 => {}
            Err(reason) => return Err(malformed(i + 1, reason)),
        }
    }
    Ok(MetricsTable { columns, rows })
}

fn parse_row(line: &str, columns: &[String]) -> Result<Vec<f64>, String> {
    let mut row = Vec::with_capacity(columns.len());
    for (i, cell) in line.split(',').enumerate() {
        let cell = cell.trim();
        let value = if cell.is_empty() {
            f64::NAN
        } else {
            cell.parse::<f64>().map_err(|_| {
                let column = columns.get(i).map_or("(past the last column)", String::as_str);
                format!("cell {cell:?} in column {column} is not a number")
            })?
        };
        row.push(value);
    }
    if row.len() != columns.len() {
        return Err(format!(
            "{} cells, but the header has {} columns",
            row.len(),
            columns.len()
        ));
    }
    Ok(row)
}
