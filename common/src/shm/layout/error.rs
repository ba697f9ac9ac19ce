//! [`LayoutError`]: why a rollout, weights or control message was refused, naming what was expected.

use super::schema::{ColumnKind, DType, MAX_COLUMNS};

/// Why a rollout (or weights / control) message was refused.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum LayoutError {
    BadMagic {
        what: &'static str,
        expected: u32,
        found: u32,
    },
    BadVersion {
        what: &'static str,
        expected: u32,
        found: u32,
    },
    BadLength {
        what: &'static str,
        expected: u64,
        found: u64,
    },
    /// Weights of another network than the reader's (`Spec::spec_hash` / `ActorCritic::spec_hash`).
    SpecHash {
        expected: u64,
        found: u64,
    },
    TooManyColumns {
        found: u32,
    },
    UnknownColumnKind {
        index: usize,
        found: u32,
    },
    UnknownDType {
        index: usize,
        found: u32,
    },
    ColumnOutOfBounds {
        kind: ColumnKind,
        end: u64,
        payload_bytes: u64,
    },
    Misaligned {
        kind: ColumnKind,
        offset: u64,
    },
    RowsOverCapacity {
        kind: ColumnKind,
        rows: u32,
        capacity: u32,
    },
    MissingColumn {
        kind: ColumnKind,
    },
    WrongDType {
        kind: ColumnKind,
        expected: DType,
        found: DType,
    },
    /// The `index`-th record of the [`ColumnKind::Episodes`] column is not an episode of the batch.
    BadEpisode {
        index: usize,
        what: &'static str,
    },
    /// Two entries of the column table name the same kind.
    DuplicateColumn {
        kind: ColumnKind,
    },
    /// Two columns share bytes of the payload (a writer's slices of them would alias).
    ColumnsOverlap {
        first: ColumnKind,
        second: ColumnKind,
    },
    /// A NaN or infinity in a column the learner computes with (`row`: the first such row).
    NonFinite {
        kind: ColumnKind,
        row: usize,
    },
}

impl std::fmt::Display for LayoutError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        use LayoutError::*;
        match self {
            BadMagic {
                what,
                expected,
                found,
            } => write!(
                f,
                "{what}: bad magic {found:#010x}, expected {expected:#010x} (not a Hive message?)"
            ),
            BadVersion {
                what,
                expected,
                found,
            } => write!(
                f,
                "{what}: layout version {found}, expected {expected} (actor and learner built from different versions?)"
            ),
            BadLength {
                what,
                expected,
                found,
            } => {
                write!(f, "{what}: length {found}, expected {expected}")
            }
            SpecHash { expected, found } => write!(
                f,
                "weights: network spec hash {found:#018x}, expected {expected:#018x} (the learner publishes \
                 another network than this actor builds)"
            ),
            TooManyColumns { found } => {
                write!(f, "rollout: {found} columns, expected at most {MAX_COLUMNS}")
            }
            UnknownColumnKind { index, found } => {
                write!(f, "rollout: column {index} has unknown kind {found}")
            }
            UnknownDType { index, found } => write!(f, "rollout: column {index} has unknown dtype {found}"),
            ColumnOutOfBounds {
                kind,
                end,
                payload_bytes,
            } => write!(
                f,
                "rollout: column {kind:?} ends at byte {end}, expected within the {payload_bytes}-byte payload"
            ),
            Misaligned { kind, offset } => write!(
                f,
                "rollout: column {kind:?} starts at byte {offset}, expected a multiple of its element size"
            ),
            RowsOverCapacity { kind, rows, capacity } => {
                write!(
                    f,
                    "rollout: column {kind:?} uses {rows} rows, expected at most {capacity}"
                )
            }
            MissingColumn { kind } => write!(f, "rollout: no {kind:?} column"),
            WrongDType {
                kind,
                expected,
                found,
            } => {
                write!(f, "rollout: column {kind:?} is {found:?}, expected {expected:?}")
            }
            BadEpisode { index, what } => write!(
                f,
                "rollout: episode record {index}: {what} (expected [row, return, length >= 1, success 0/1/NaN])"
            ),
            DuplicateColumn { kind } => write!(f, "rollout: column {kind:?} appears twice, expected once"),
            ColumnsOverlap { first, second } => write!(
                f,
                "rollout: columns {first:?} and {second:?} share bytes, expected disjoint columns"
            ),
            NonFinite { kind, row } => write!(
                f,
                "rollout: column {kind:?} holds a NaN or infinity in row {row}, expected finite values"
            ),
        }
    }
}

impl std::error::Error for LayoutError {}
