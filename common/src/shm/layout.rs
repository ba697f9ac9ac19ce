//! The rollout message: a `#[repr(C)]` header followed by flat column arrays in one `[u8]` payload.
//!
//! The header carries a small column table (kind, dtype, byte offset, rows used, row capacity, row
//! length), so the same message describes a PPO rollout (obs, actions, rewards, flags, log-probs,
//! values, final obs of truncated episodes, bootstrap obs), a batch of DQN transitions (obs, actions,
//! rewards, flags, next obs) or pixel observations stored as `u8`. The receiver never trusts the
//! table: [`RolloutView::new`] checks magic, layout version, lengths and bounds before any column is
//! read, so a foreign or corrupt sample is an error value naming what was expected.

use crate::normalize::RunningMeanStd;
use iceoryx2::prelude::ZeroCopySend;

/// `b"HVRL"` read as a little-endian `u32`: first word of every rollout header.
pub const ROLLOUT_MAGIC: u32 = u32::from_le_bytes(*b"HVRL");
/// Bumped whenever [`RolloutHeader`] or the column semantics change.
pub const ROLLOUT_LAYOUT_VERSION: u32 = 1;
/// Size of the column table in the header.
pub const MAX_COLUMNS: usize = 12;
/// Every column starts on a cache line, so two columns never share one and `f32`/`u32` casts are aligned.
pub const COLUMN_ALIGN: usize = 64;

/// What a column holds. Row `t * n_envs + k` is step `t` of env `k` (time-major), unless noted.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum ColumnKind {
    /// Observation before the step (`f32`, or `u8` for pixels), `row_len = obs_len`.
    Obs = 1,
    /// Action taken (`f32`; a discrete action is its index as `f32`), `row_len = act_len`.
    Actions = 2,
    Rewards = 3,
    /// `u8` 0/1: the episode ended in a terminal state (no bootstrap).
    Terminated = 4,
    /// `u8` 0/1: the episode was cut (time limit); bootstrap from [`ColumnKind::FinalObs`].
    Truncated = 5,
    LogProbs = 6,
    Values = 7,
    /// The true last observation of each truncated episode, in the order of their steps; `rows` says
    /// how many are used, [`ColumnKind::FinalObsIndex`] says which step each one belongs to.
    FinalObs = 8,
    /// `u32` row index (`t * n_envs + k`) of each [`ColumnKind::FinalObs`] row.
    FinalObsIndex = 9,
    /// Observation after the last step of the rollout, one row per env (GAE bootstrap).
    BootstrapObs = 10,
    /// DQN transitions: the observation after the step — the true final observation when the episode
    /// ended in it (terminated or truncated), not the reset observation that follows.
    NextObs = 11,
    /// `f64`, one row of `1 + 2 obs_len`: count, mean and variance of the actor's running observation
    /// statistics after the rollout (PPO with `norm_obs`; the learner evaluates and checkpoints with
    /// actor 0's, as the in-process run does).
    ObsStats = 12,
    /// `u8`: the actor's own state after the batch (its envs, generators and normaliser), opaque to
    /// the learner, which keeps the newest one per actor in its checkpoints so a resume continues
    /// every actor exactly; `rows` = bytes used.
    ActorState = 13,
    /// DQN transitions, `f32`, one per row: the absolute TD error the actor computed for the transition
    /// with its local weights (Ape-X initial priorities); see [`RolloutLayout::with_priorities`].
    Priorities = 14,
}

impl ColumnKind {
    pub const ALL: [ColumnKind; 14] = [
        ColumnKind::Obs,
        ColumnKind::Actions,
        ColumnKind::Rewards,
        ColumnKind::Terminated,
        ColumnKind::Truncated,
        ColumnKind::LogProbs,
        ColumnKind::Values,
        ColumnKind::FinalObs,
        ColumnKind::FinalObsIndex,
        ColumnKind::BootstrapObs,
        ColumnKind::NextObs,
        ColumnKind::ObsStats,
        ColumnKind::ActorState,
        ColumnKind::Priorities,
    ];

    pub fn from_u32(v: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u32 == v)
    }
}

/// Element type of a column.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
#[repr(u32)]
pub enum DType {
    F32 = 1,
    U8 = 2,
    U32 = 3,
    /// Read and written as little-endian bytes (no alignment needed beyond the column's).
    F64 = 4,
}

impl DType {
    pub fn size(self) -> usize {
        match self {
            DType::F32 | DType::U32 => 4,
            DType::U8 => 1,
            DType::F64 => 8,
        }
    }

    pub fn from_u32(v: u32) -> Option<Self> {
        [DType::F32, DType::U8, DType::U32, DType::F64]
            .into_iter()
            .find(|d| *d as u32 == v)
    }
}

/// One entry of the column table. Sizes are in elements, the offset in bytes from the payload start.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq, ZeroCopySend)]
#[repr(C)]
pub struct Column {
    pub kind: u32,
    pub dtype: u32,
    pub offset: u64,
    /// Rows written (≤ `capacity_rows`); only these are exposed to the reader.
    pub rows: u32,
    pub capacity_rows: u32,
    pub row_len: u32,
    pub reserved: u32,
}

impl Column {
    fn capacity_bytes(&self) -> Option<u64> {
        let size = DType::from_u32(self.dtype)?.size() as u64;
        (self.capacity_rows as u64)
            .checked_mul(self.row_len as u64)?
            .checked_mul(size)
    }
}

/// The user header of every rollout sample.
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("hive.RolloutHeader.v1")]
pub struct RolloutHeader {
    pub magic: u32,
    pub layout_version: u32,
    pub actor_id: u32,
    pub n_columns: u32,
    /// Which start of the actor process sent it (0 first, +1 per restart); `seq` restarts at 0 with it.
    pub incarnation: u64,
    pub seq: u64,
    /// Weights version the actor acted with.
    pub policy_version: u64,
    /// `CLOCK_MONOTONIC` ns just before `send()`; comparable across processes on one host.
    pub t_send_ns: u64,
    pub n_steps: u32,
    pub n_envs: u32,
    /// Length of the payload the column table was laid out for.
    pub payload_bytes: u64,
    pub columns: [Column; MAX_COLUMNS],
}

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
        }
    }
}

impl std::error::Error for LayoutError {}

/// Where each column of a rollout lives: computed once per actor, stamped into every header.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutLayout {
    columns: [Column; MAX_COLUMNS],
    n_columns: usize,
    payload_bytes: usize,
    n_steps: u32,
    n_envs: u32,
}

/// The observation format of a layout.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ObsFormat {
    pub len: usize,
    /// `F32` for vectors, `U8` for pixels.
    pub dtype: DType,
}

impl RolloutLayout {
    fn empty(n_steps: usize, n_envs: usize) -> Self {
        RolloutLayout {
            columns: [Column::default(); MAX_COLUMNS],
            n_columns: 0,
            payload_bytes: 0,
            n_steps: n_steps as u32,
            n_envs: n_envs as u32,
        }
    }

    fn push(
        mut self,
        kind: ColumnKind,
        dtype: DType,
        capacity_rows: usize,
        row_len: usize,
        rows: usize,
    ) -> Self {
        let offset = self.payload_bytes.next_multiple_of(COLUMN_ALIGN);
        self.columns[self.n_columns] = Column {
            kind: kind as u32,
            dtype: dtype as u32,
            offset: offset as u64,
            rows: rows as u32,
            capacity_rows: capacity_rows as u32,
            row_len: row_len as u32,
            reserved: 0,
        };
        self.n_columns += 1;
        self.payload_bytes = offset + capacity_rows * row_len * dtype.size();
        self
    }

    /// A PPO rollout of `n_steps` steps of `n_envs` envs. `FinalObs`/`FinalObsIndex` have room for a
    /// truncation at every step (the untouched rows cost no memory: shared memory pages are only
    /// backed once written) and start with 0 rows used.
    pub fn ppo(n_steps: usize, n_envs: usize, obs: ObsFormat, act_len: usize) -> Self {
        let rows = n_steps * n_envs;
        Self::empty(n_steps, n_envs)
            .push(ColumnKind::Obs, obs.dtype, rows, obs.len, rows)
            .push(ColumnKind::Actions, DType::F32, rows, act_len, rows)
            .push(ColumnKind::Rewards, DType::F32, rows, 1, rows)
            .push(ColumnKind::Terminated, DType::U8, rows, 1, rows)
            .push(ColumnKind::Truncated, DType::U8, rows, 1, rows)
            .push(ColumnKind::LogProbs, DType::F32, rows, 1, rows)
            .push(ColumnKind::Values, DType::F32, rows, 1, rows)
            .push(ColumnKind::BootstrapObs, obs.dtype, n_envs, obs.len, n_envs)
            .push(ColumnKind::FinalObsIndex, DType::U32, rows, 1, 0)
            .push(ColumnKind::FinalObs, obs.dtype, rows, obs.len, 0)
    }

    /// The same layout with an [`ColumnKind::ObsStats`] row for observations of `obs_len` floats.
    pub fn with_obs_stats(self, obs_len: usize) -> Self {
        self.push(ColumnKind::ObsStats, DType::F64, 1, 1 + 2 * obs_len, 1)
    }

    /// The same layout with room for `capacity` bytes of [`ColumnKind::ActorState`].
    pub fn with_actor_state(self, capacity: usize) -> Self {
        self.push(ColumnKind::ActorState, DType::U8, capacity, 1, 0)
    }

    /// DQN transitions `(obs, action, reward, terminated, truncated, next_obs)` of `n_steps` steps of
    /// `n_envs` envs, time-major like a PPO rollout (so the learner can follow each env's episodes).
    /// A batch may use fewer steps than it has room for: every column's `rows` (and the header's
    /// `n_steps`) then say how many are used.
    pub fn transitions(n_steps: usize, n_envs: usize, obs: ObsFormat, act_len: usize) -> Self {
        let n = n_steps * n_envs;
        Self::empty(n_steps, n_envs)
            .push(ColumnKind::Obs, obs.dtype, n, obs.len, n)
            .push(ColumnKind::Actions, DType::F32, n, act_len, n)
            .push(ColumnKind::Rewards, DType::F32, n, 1, n)
            .push(ColumnKind::Terminated, DType::U8, n, 1, n)
            .push(ColumnKind::Truncated, DType::U8, n, 1, n)
            .push(ColumnKind::NextObs, obs.dtype, n, obs.len, n)
    }

    /// A [`Self::transitions`] layout with a [`ColumnKind::Priorities`] column (one `f32` per row).
    pub fn with_priorities(self) -> Self {
        let n = self.n_steps as usize * self.n_envs as usize;
        self.push(ColumnKind::Priorities, DType::F32, n, 1, n)
    }

    /// Bytes to loan for one message of this layout.
    pub fn payload_bytes(&self) -> usize {
        self.payload_bytes
    }

    pub fn columns(&self) -> &[Column] {
        &self.columns[..self.n_columns]
    }

    /// Bytes a full message really carries (used rows only; what "MB/s through shared memory" counts).
    pub fn used_bytes(columns: &[Column]) -> u64 {
        columns
            .iter()
            .map(|c| {
                let size = DType::from_u32(c.dtype).map_or(0, |d| d.size()) as u64;
                c.rows as u64 * c.row_len as u64 * size
            })
            .sum()
    }

    /// A header for this layout with the identity fields left at zero.
    pub fn header(&self) -> RolloutHeader {
        RolloutHeader {
            magic: ROLLOUT_MAGIC,
            layout_version: ROLLOUT_LAYOUT_VERSION,
            n_columns: self.n_columns as u32,
            n_steps: self.n_steps,
            n_envs: self.n_envs,
            payload_bytes: self.payload_bytes as u64,
            columns: self.columns,
            ..RolloutHeader::default()
        }
    }
}

fn find(header: &RolloutHeader, kind: ColumnKind) -> Option<usize> {
    header.columns[..(header.n_columns as usize).min(MAX_COLUMNS)]
        .iter()
        .position(|c| c.kind == kind as u32)
}

/// A validated, read-only rollout: the learner's view of a received sample.
#[derive(Debug, Clone, Copy)]
pub struct RolloutView<'a> {
    header: &'a RolloutHeader,
    payload: &'a [u8],
}

impl<'a> RolloutView<'a> {
    /// Check everything a corrupt or foreign sender could get wrong before exposing any column.
    pub fn new(header: &'a RolloutHeader, payload: &'a [u8]) -> Result<Self, LayoutError> {
        validate(header, payload.len())?;
        if !(payload.as_ptr() as usize).is_multiple_of(4) {
            // the service is created with 64-byte payload alignment; this only fires for a foreign buffer
            return Err(LayoutError::Misaligned {
                kind: ColumnKind::Obs,
                offset: payload.as_ptr() as u64 % 4,
            });
        }
        Ok(RolloutView { header, payload })
    }

    pub fn header(&self) -> &'a RolloutHeader {
        self.header
    }

    pub fn column(&self, kind: ColumnKind) -> Option<&'a Column> {
        find(self.header, kind).map(|i| &self.header.columns[i])
    }

    fn bytes(&self, kind: ColumnKind, dtype: DType) -> Result<(&'a [u8], &'a Column), LayoutError> {
        let c = self.column(kind).ok_or(LayoutError::MissingColumn { kind })?;
        let found = DType::from_u32(c.dtype).ok_or(LayoutError::UnknownDType {
            index: 0,
            found: c.dtype,
        })?;
        if found != dtype {
            return Err(LayoutError::WrongDType {
                kind,
                expected: dtype,
                found,
            });
        }
        let start = c.offset as usize;
        let len = c.rows as usize * c.row_len as usize * dtype.size();
        Ok((&self.payload[start..start + len], c))
    }

    pub fn f32s(&self, kind: ColumnKind) -> Result<&'a [f32], LayoutError> {
        let (b, _) = self.bytes(kind, DType::F32)?;
        Ok(cast_f32(b))
    }

    pub fn u8s(&self, kind: ColumnKind) -> Result<&'a [u8], LayoutError> {
        Ok(self.bytes(kind, DType::U8)?.0)
    }

    pub fn u32s(&self, kind: ColumnKind) -> Result<&'a [u32], LayoutError> {
        let (b, _) = self.bytes(kind, DType::U32)?;
        // SAFETY: validated in-bounds, offset aligned to 4 (checked in `validate` and `new`), every bit
        // pattern is a valid u32.
        let (pre, mid, _) = unsafe { b.align_to::<u32>() };
        debug_assert!(pre.is_empty());
        Ok(mid)
    }

    /// Bytes of used rows, over all columns.
    pub fn used_bytes(&self) -> u64 {
        RolloutLayout::used_bytes(&self.header.columns[..self.header.n_columns as usize])
    }

    /// The actor's state it sent with the batch ([`ColumnKind::ActorState`]), if the layout has one.
    pub fn actor_state(&self) -> Result<Option<&'a [u8]>, LayoutError> {
        match self.column(ColumnKind::ActorState) {
            None => Ok(None),
            Some(_) => self.u8s(ColumnKind::ActorState).map(Some),
        }
    }

    /// The observation statistics the actor sent ([`ColumnKind::ObsStats`]), if it sent any.
    pub fn obs_stats(&self) -> Result<Option<RunningMeanStd>, LayoutError> {
        if self.column(ColumnKind::ObsStats).is_none() {
            return Ok(None);
        }
        let (b, c) = self.bytes(ColumnKind::ObsStats, DType::F64)?;
        let dim = (c.row_len as usize).saturating_sub(1) / 2;
        if c.rows != 1 || c.row_len as usize != 1 + 2 * dim {
            return Err(LayoutError::BadLength {
                what: "observation statistics (rows x row length)",
                expected: 1 + 2 * dim as u64,
                found: c.rows as u64 * c.row_len as u64,
            });
        }
        let values: Vec<f64> = b
            .chunks_exact(8)
            .map(|x| f64::from_le_bytes(x.try_into().unwrap_or([0; 8])))
            .collect();
        Ok(Some(RunningMeanStd {
            count: values[0],
            mean: values[1..1 + dim].to_vec(),
            var: values[1 + dim..].to_vec(),
        }))
    }
}

fn cast_f32(b: &[u8]) -> &[f32] {
    // SAFETY: callers pass validated, 4-aligned, in-bounds column bytes; every bit pattern is a valid f32.
    let (pre, mid, _) = unsafe { b.align_to::<f32>() };
    debug_assert!(pre.is_empty());
    mid
}

fn cast_f32_mut(b: &mut [u8]) -> &mut [f32] {
    // SAFETY: as `cast_f32`.
    let (pre, mid, _) = unsafe { b.align_to_mut::<f32>() };
    debug_assert!(pre.is_empty());
    mid
}

/// Validate a header against the length of the payload it came with.
pub fn validate(h: &RolloutHeader, payload_len: usize) -> Result<(), LayoutError> {
    if h.magic != ROLLOUT_MAGIC {
        return Err(LayoutError::BadMagic {
            what: "rollout",
            expected: ROLLOUT_MAGIC,
            found: h.magic,
        });
    }
    if h.layout_version != ROLLOUT_LAYOUT_VERSION {
        return Err(LayoutError::BadVersion {
            what: "rollout",
            expected: ROLLOUT_LAYOUT_VERSION,
            found: h.layout_version,
        });
    }
    if h.payload_bytes != payload_len as u64 {
        return Err(LayoutError::BadLength {
            what: "rollout payload",
            expected: h.payload_bytes,
            found: payload_len as u64,
        });
    }
    if h.n_columns as usize > MAX_COLUMNS {
        return Err(LayoutError::TooManyColumns { found: h.n_columns });
    }
    for (index, c) in h.columns[..h.n_columns as usize].iter().enumerate() {
        let kind =
            ColumnKind::from_u32(c.kind).ok_or(LayoutError::UnknownColumnKind { index, found: c.kind })?;
        let dtype = DType::from_u32(c.dtype).ok_or(LayoutError::UnknownDType {
            index,
            found: c.dtype,
        })?;
        if !c.offset.is_multiple_of(dtype.size() as u64) {
            return Err(LayoutError::Misaligned {
                kind,
                offset: c.offset,
            });
        }
        if c.rows > c.capacity_rows {
            return Err(LayoutError::RowsOverCapacity {
                kind,
                rows: c.rows,
                capacity: c.capacity_rows,
            });
        }
        let end = c
            .capacity_bytes()
            .and_then(|b| b.checked_add(c.offset))
            .unwrap_or(u64::MAX);
        if end > payload_len as u64 {
            return Err(LayoutError::ColumnOutOfBounds {
                kind,
                end,
                payload_bytes: payload_len as u64,
            });
        }
    }
    Ok(())
}

/// The actor's side: mutable column slices over a loaned payload, laid out by a [`RolloutLayout`].
pub struct RolloutWriter<'a> {
    header: &'a mut RolloutHeader,
    payload: &'a mut [u8],
}

impl<'a> RolloutWriter<'a> {
    /// Stamp `layout` into `header` and wrap the payload. Panics only on a programming error (a payload
    /// of another length than the layout was made for, or an unaligned buffer).
    pub fn new(layout: &RolloutLayout, header: &'a mut RolloutHeader, payload: &'a mut [u8]) -> Self {
        assert_eq!(
            payload.len(),
            layout.payload_bytes(),
            "payload loaned for another layout"
        );
        assert!(
            (payload.as_ptr() as usize).is_multiple_of(4),
            "payload must be 4-byte aligned"
        );
        let id = (
            header.actor_id,
            header.incarnation,
            header.seq,
            header.policy_version,
        );
        *header = layout.header();
        (
            header.actor_id,
            header.incarnation,
            header.seq,
            header.policy_version,
        ) = id;
        RolloutWriter { header, payload }
    }

    /// Wrap a header that was already stamped with a layout (e.g. by [`RolloutLayout::header`]).
    pub fn stamped(header: &'a mut RolloutHeader, payload: &'a mut [u8]) -> Self {
        assert_eq!(
            header.payload_bytes,
            payload.len() as u64,
            "payload loaned for another layout"
        );
        assert!(
            (payload.as_ptr() as usize).is_multiple_of(4),
            "payload must be 4-byte aligned"
        );
        RolloutWriter { header, payload }
    }

    pub fn header_mut(&mut self) -> &mut RolloutHeader {
        self.header
    }

    fn range(&self, kind: ColumnKind, dtype: DType) -> std::ops::Range<usize> {
        let i = find(self.header, kind).unwrap_or_else(|| panic!("layout has no {kind:?} column"));
        let c = &self.header.columns[i];
        assert_eq!(c.dtype, dtype as u32, "column {kind:?} is not {dtype:?}");
        let start = c.offset as usize;
        start..start + c.capacity_rows as usize * c.row_len as usize * dtype.size()
    }

    /// The whole capacity of an `f32` column (panics if the layout has no such column: the actor chose
    /// the layout, so that is a programming error, not input).
    pub fn f32_mut(&mut self, kind: ColumnKind) -> &mut [f32] {
        let r = self.range(kind, DType::F32);
        cast_f32_mut(&mut self.payload[r])
    }

    /// Writes `stats` into the [`ColumnKind::ObsStats`] row (the layout must have one of its size).
    pub fn set_obs_stats(&mut self, stats: &RunningMeanStd) {
        let r = self.range(ColumnKind::ObsStats, DType::F64);
        let values = std::iter::once(stats.count)
            .chain(stats.mean.iter().copied())
            .chain(stats.var.iter().copied());
        let out = &mut self.payload[r];
        assert_eq!(
            out.len(),
            8 * (1 + 2 * stats.mean.len()),
            "ObsStats column of another size"
        );
        for (o, v) in out.chunks_exact_mut(8).zip(values) {
            o.copy_from_slice(&v.to_le_bytes());
        }
    }

    /// Writes the actor's state into the [`ColumnKind::ActorState`] column; refused when it is longer
    /// than the room the layout has for it.
    pub fn set_actor_state(&mut self, state: &[u8]) -> Result<(), LayoutError> {
        let room = self.range(ColumnKind::ActorState, DType::U8);
        if state.len() > room.len() {
            return Err(LayoutError::BadLength {
                what: "actor state (bytes, at most)",
                expected: room.len() as u64,
                found: state.len() as u64,
            });
        }
        self.payload[room.start..room.start + state.len()].copy_from_slice(state);
        self.set_rows(ColumnKind::ActorState, state.len());
        Ok(())
    }

    pub fn u8_mut(&mut self, kind: ColumnKind) -> &mut [u8] {
        let r = self.range(kind, DType::U8);
        &mut self.payload[r]
    }

    pub fn u32_mut(&mut self, kind: ColumnKind) -> &mut [u32] {
        let r = self.range(kind, DType::U32);
        // SAFETY: in-bounds, 4-aligned (COLUMN_ALIGN offsets on a 4-aligned payload), any bits valid.
        let (pre, mid, _) = unsafe { self.payload[r].align_to_mut::<u32>() };
        debug_assert!(pre.is_empty());
        mid
    }

    /// Several `f32` columns at once (they never overlap), e.g. obs and actions while stepping.
    pub fn f32_many<const N: usize>(&mut self, kinds: [ColumnKind; N]) -> [&mut [f32]; N] {
        let ranges = kinds.map(|k| self.range(k, DType::F32));
        let mut out: [&mut [f32]; N] = std::array::from_fn(|_| <&mut [f32]>::default());
        let base = self.payload.as_mut_ptr();
        for (o, r) in out.iter_mut().zip(ranges.iter()) {
            // SAFETY: layout columns are disjoint and in bounds (built by `RolloutLayout::push`),
            // and `kinds` are distinct columns (checked below), so the slices do not alias.
            *o = cast_f32_mut(unsafe { std::slice::from_raw_parts_mut(base.add(r.start), r.len()) });
        }
        for i in 0..N {
            for j in i + 1..N {
                assert!(kinds[i] != kinds[j], "f32_many: {:?} requested twice", kinds[i]);
            }
        }
        out
    }

    /// Every column of a [`RolloutLayout::ppo`] layout with `f32` observations at once, for the loop
    /// that fills a rollout step by step.
    pub fn ppo_mut(&mut self) -> PpoColumnsMut<'_> {
        let f = [
            ColumnKind::Obs,
            ColumnKind::Actions,
            ColumnKind::Rewards,
            ColumnKind::LogProbs,
            ColumnKind::Values,
            ColumnKind::BootstrapObs,
            ColumnKind::FinalObs,
        ]
        .map(|k| self.range(k, DType::F32));
        let b = [ColumnKind::Terminated, ColumnKind::Truncated].map(|k| self.range(k, DType::U8));
        let idx = self.range(ColumnKind::FinalObsIndex, DType::U32);
        let base = self.payload.as_mut_ptr();
        // SAFETY: the ten columns of a ppo layout are distinct, disjoint and in bounds (RolloutLayout::push
        // or, for a stamped header, checked when it was stamped by the same layout code), so the slices
        // never alias; alignment as in `f32_mut`.
        unsafe {
            let fs = |r: &std::ops::Range<usize>| {
                cast_f32_mut(std::slice::from_raw_parts_mut(base.add(r.start), r.len()))
            };
            let (pre, final_obs_index, _) =
                std::slice::from_raw_parts_mut(base.add(idx.start), idx.len()).align_to_mut::<u32>();
            debug_assert!(pre.is_empty());
            PpoColumnsMut {
                obs: fs(&f[0]),
                actions: fs(&f[1]),
                rewards: fs(&f[2]),
                log_probs: fs(&f[3]),
                values: fs(&f[4]),
                bootstrap_obs: fs(&f[5]),
                final_obs: fs(&f[6]),
                terminated: std::slice::from_raw_parts_mut(base.add(b[0].start), b[0].len()),
                truncated: std::slice::from_raw_parts_mut(base.add(b[1].start), b[1].len()),
                final_obs_index,
            }
        }
    }

    /// Every column of a [`RolloutLayout::transitions`] layout with `f32` observations at once.
    pub fn transitions_mut(&mut self) -> TransitionColumnsMut<'_> {
        let f = [
            ColumnKind::Obs,
            ColumnKind::Actions,
            ColumnKind::Rewards,
            ColumnKind::NextObs,
        ]
        .map(|k| self.range(k, DType::F32));
        let b = [ColumnKind::Terminated, ColumnKind::Truncated].map(|k| self.range(k, DType::U8));
        let p =
            find(self.header, ColumnKind::Priorities).map(|_| self.range(ColumnKind::Priorities, DType::F32));
        let base = self.payload.as_mut_ptr();
        // SAFETY: as `ppo_mut`: six (seven with priorities) distinct, disjoint, in-bounds columns, so the
        // slices never alias.
        unsafe {
            let fs = |r: &std::ops::Range<usize>| {
                cast_f32_mut(std::slice::from_raw_parts_mut(base.add(r.start), r.len()))
            };
            TransitionColumnsMut {
                obs: fs(&f[0]),
                actions: fs(&f[1]),
                rewards: fs(&f[2]),
                next_obs: fs(&f[3]),
                terminated: std::slice::from_raw_parts_mut(base.add(b[0].start), b[0].len()),
                truncated: std::slice::from_raw_parts_mut(base.add(b[1].start), b[1].len()),
                priorities: p.map_or(&mut [][..], |r| fs(&r)),
            }
        }
    }

    /// Mark the first `steps` steps (of `n_envs` each) of a transitions batch as used.
    pub fn set_steps(&mut self, steps: usize) {
        let rows = steps * self.header.n_envs as usize;
        for kind in [
            ColumnKind::Obs,
            ColumnKind::Actions,
            ColumnKind::Rewards,
            ColumnKind::Terminated,
            ColumnKind::Truncated,
            ColumnKind::NextObs,
        ] {
            self.set_rows(kind, rows);
        }
        if find(self.header, ColumnKind::Priorities).is_some() {
            self.set_rows(ColumnKind::Priorities, rows);
        }
        self.header.n_steps = steps as u32;
    }

    /// Set how many rows of a variable-length column (FinalObs, FinalObsIndex) are used.
    pub fn set_rows(&mut self, kind: ColumnKind, rows: usize) {
        let i = find(self.header, kind).unwrap_or_else(|| panic!("layout has no {kind:?} column"));
        let c = &mut self.header.columns[i];
        assert!(
            rows <= c.capacity_rows as usize,
            "{kind:?}: {rows} rows over capacity"
        );
        c.rows = rows as u32;
    }
}

/// All columns of a PPO rollout (full capacity), see [`RolloutWriter::ppo_mut`].
pub struct PpoColumnsMut<'a> {
    pub obs: &'a mut [f32],
    pub actions: &'a mut [f32],
    pub rewards: &'a mut [f32],
    pub terminated: &'a mut [u8],
    pub truncated: &'a mut [u8],
    pub log_probs: &'a mut [f32],
    pub values: &'a mut [f32],
    pub bootstrap_obs: &'a mut [f32],
    pub final_obs: &'a mut [f32],
    pub final_obs_index: &'a mut [u32],
}

/// All columns of a DQN transitions batch (full capacity), see [`RolloutWriter::transitions_mut`].
pub struct TransitionColumnsMut<'a> {
    pub obs: &'a mut [f32],
    pub actions: &'a mut [f32],
    pub rewards: &'a mut [f32],
    pub terminated: &'a mut [u8],
    pub truncated: &'a mut [u8],
    pub next_obs: &'a mut [f32],
    /// [`ColumnKind::Priorities`]; empty when the layout has none.
    pub priorities: &'a mut [f32],
}

/// A rollout in ordinary memory with the same layout: the in-process transport and the bench's
/// no-IPC baseline use it, so the learning code reads one format through either transport.
pub struct OwnedRollout {
    header: RolloutHeader,
    words: Vec<u64>, // u64 storage keeps the byte buffer 8-aligned
    bytes: usize,
}

impl OwnedRollout {
    pub fn new(layout: &RolloutLayout) -> Self {
        let bytes = layout.payload_bytes();
        OwnedRollout {
            header: layout.header(),
            words: vec![0; bytes.div_ceil(8)],
            bytes,
        }
    }

    fn payload_mut(&mut self) -> (&mut RolloutHeader, &mut [u8]) {
        // SAFETY: u64 storage reinterpreted as bytes; length within the allocation.
        let b = unsafe { std::slice::from_raw_parts_mut(self.words.as_mut_ptr().cast::<u8>(), self.bytes) };
        (&mut self.header, b)
    }

    pub fn writer(&mut self, layout: &RolloutLayout) -> RolloutWriter<'_> {
        let (h, p) = self.payload_mut();
        RolloutWriter::new(layout, h, p)
    }

    pub fn view(&self) -> Result<RolloutView<'_>, LayoutError> {
        // SAFETY: as `payload_mut`.
        let b = unsafe { std::slice::from_raw_parts(self.words.as_ptr().cast::<u8>(), self.bytes) };
        RolloutView::new(&self.header, b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layout() -> RolloutLayout {
        RolloutLayout::ppo(
            8,
            3,
            ObsFormat {
                len: 4,
                dtype: DType::F32,
            },
            1,
        )
    }

    #[test]
    fn columns_are_aligned_disjoint_and_in_bounds() {
        let l = layout();
        let cols = l.columns();
        assert_eq!(cols.len(), 10);
        let mut end = 0;
        for c in cols {
            assert_eq!(c.offset % COLUMN_ALIGN as u64, 0);
            assert!(c.offset >= end, "overlap at {c:?}");
            end = c.offset + c.capacity_bytes().unwrap();
        }
        assert_eq!(end, l.payload_bytes() as u64);
    }

    #[test]
    fn written_rollout_reads_back() {
        let l = layout();
        let mut r = OwnedRollout::new(&l);
        {
            let mut w = r.writer(&l);
            w.header_mut().seq = 7;
            let [obs, rew] = w.f32_many([ColumnKind::Obs, ColumnKind::Rewards]);
            obs.iter_mut().enumerate().for_each(|(i, x)| *x = i as f32);
            rew.fill(1.5);
            w.u8_mut(ColumnKind::Truncated)[5] = 1;
            w.u32_mut(ColumnKind::FinalObsIndex)[0] = 5;
            w.f32_mut(ColumnKind::FinalObs)[..4].copy_from_slice(&[9.0; 4]);
            w.set_rows(ColumnKind::FinalObs, 1);
            w.set_rows(ColumnKind::FinalObsIndex, 1);
        }
        let v = r.view().unwrap();
        assert_eq!(v.header().seq, 7);
        assert_eq!(v.f32s(ColumnKind::Obs).unwrap().len(), 8 * 3 * 4);
        assert_eq!(v.f32s(ColumnKind::Obs).unwrap()[13], 13.0);
        assert!(v.f32s(ColumnKind::Rewards).unwrap().iter().all(|&x| x == 1.5));
        assert_eq!(v.u8s(ColumnKind::Truncated).unwrap()[5], 1);
        assert_eq!(v.u32s(ColumnKind::FinalObsIndex).unwrap(), &[5]);
        assert_eq!(v.f32s(ColumnKind::FinalObs).unwrap(), &[9.0; 4]);
        assert!(matches!(
            v.f32s(ColumnKind::NextObs),
            Err(LayoutError::MissingColumn { .. })
        ));
        assert!(matches!(
            v.f32s(ColumnKind::Terminated),
            Err(LayoutError::WrongDType { .. })
        ));
    }

    #[test]
    fn foreign_or_corrupt_headers_are_refused_with_what_was_expected() {
        let l = layout();
        let good = l.header();
        let n = l.payload_bytes();
        assert!(validate(&good, n).is_ok());

        let mut h = good;
        h.magic = 0xdead_beef;
        let e = validate(&h, n).unwrap_err();
        assert!(e.to_string().contains("expected 0x"), "{e}");

        let mut h = good;
        h.layout_version = 99;
        assert_eq!(
            validate(&h, n).unwrap_err(),
            LayoutError::BadVersion {
                what: "rollout",
                expected: 1,
                found: 99
            }
        );

        let e = validate(&good, n - 1).unwrap_err();
        assert!(matches!(e, LayoutError::BadLength { .. }));
        assert!(e.to_string().contains(&format!("expected {n}")), "{e}");

        let mut h = good;
        h.columns[2].offset = n as u64; // past the end
        h.payload_bytes = n as u64;
        assert!(matches!(
            validate(&h, n),
            Err(LayoutError::ColumnOutOfBounds { .. })
        ));

        let mut h = good;
        h.columns[0].rows = h.columns[0].capacity_rows + 1;
        assert!(matches!(
            validate(&h, n),
            Err(LayoutError::RowsOverCapacity { .. })
        ));

        let mut h = good;
        h.n_columns = 200;
        assert!(matches!(validate(&h, n), Err(LayoutError::TooManyColumns { .. })));

        let mut h = good;
        h.columns[1].kind = 77;
        assert!(matches!(
            validate(&h, n),
            Err(LayoutError::UnknownColumnKind { index: 1, found: 77 })
        ));

        let mut h = good;
        h.columns[1].capacity_rows = u32::MAX;
        h.columns[1].row_len = u32::MAX;
        assert!(matches!(
            validate(&h, n),
            Err(LayoutError::ColumnOutOfBounds { .. })
        ));
    }

    #[test]
    fn transitions_and_pixels() {
        let l = RolloutLayout::transitions(
            16,
            2,
            ObsFormat {
                len: 84 * 84,
                dtype: DType::U8,
            },
            1,
        );
        let mut r = OwnedRollout::new(&l);
        r.writer(&l).u8_mut(ColumnKind::NextObs)[0] = 255;
        let v = r.view().unwrap();
        assert_eq!(v.u8s(ColumnKind::Obs).unwrap().len(), 32 * 84 * 84);
        assert_eq!(v.u8s(ColumnKind::NextObs).unwrap()[0], 255);
        assert_eq!(v.header().n_envs, 2);
    }

    #[test]
    fn transitions_batch_uses_only_the_steps_written() {
        let l = RolloutLayout::transitions(
            8,
            3,
            ObsFormat {
                len: 4,
                dtype: DType::F32,
            },
            1,
        );
        let mut r = OwnedRollout::new(&l);
        {
            let mut w = r.writer(&l);
            let c = w.transitions_mut();
            assert_eq!((c.obs.len(), c.next_obs.len(), c.terminated.len()), (96, 96, 24));
            c.actions[5] = 1.0;
            c.next_obs[5 * 4] = 2.5;
            c.truncated[5] = 1;
            w.set_steps(2);
        }
        let v = r.view().unwrap();
        assert_eq!(v.header().n_steps, 2);
        assert_eq!(
            v.f32s(ColumnKind::Actions).unwrap(),
            &[0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
        );
        assert_eq!(v.f32s(ColumnKind::NextObs).unwrap().len(), 6 * 4);
        assert_eq!(v.f32s(ColumnKind::NextObs).unwrap()[20], 2.5);
        assert_eq!(v.u8s(ColumnKind::Truncated).unwrap()[5], 1);
    }

    #[test]
    fn transitions_with_priorities_carry_one_per_used_row() {
        let obs = ObsFormat {
            len: 4,
            dtype: DType::F32,
        };
        let l = RolloutLayout::transitions(8, 3, obs, 1).with_priorities();
        let mut r = OwnedRollout::new(&l);
        {
            let mut w = r.writer(&l);
            let c = w.transitions_mut();
            assert_eq!(c.priorities.len(), 24);
            c.priorities[4] = 0.75;
            w.set_steps(2);
        }
        let v = r.view().unwrap();
        let p = v.f32s(ColumnKind::Priorities).unwrap();
        assert_eq!(p.len(), 6, "only the steps written");
        assert_eq!(p[4], 0.75);
        let mut plain = OwnedRollout::new(&RolloutLayout::transitions(8, 3, obs, 1));
        assert!(
            plain
                .writer(&RolloutLayout::transitions(8, 3, obs, 1))
                .transitions_mut()
                .priorities
                .is_empty()
        );
        assert!(matches!(
            plain.view().unwrap().f32s(ColumnKind::Priorities),
            Err(LayoutError::MissingColumn { .. })
        ));
    }
}
