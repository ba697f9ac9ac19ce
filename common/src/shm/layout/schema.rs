//! What a rollout message is: the column kinds and element types, the `#[repr(C)]` header with its
//! column table, and [`RolloutLayout`], the description an actor computes once (with the PPO and DQN
//! presets) and stamps into every header.

use crate::env::{ObsDtype, VecEnv};
use iceoryx2::prelude::ZeroCopySend;

/// `b"HVRL"` read as a little-endian `u32`: first word of every rollout header.
pub const ROLLOUT_MAGIC: u32 = u32::from_le_bytes(*b"HVRL");
/// Bumped whenever [`RolloutHeader`] or the column semantics change (2: a 16-column table and
/// [`ColumnKind::Episodes`]).
pub const ROLLOUT_LAYOUT_VERSION: u32 = 2;
/// Size of the column table in the header.
pub const MAX_COLUMNS: usize = 16;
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
    /// `f64`, one row of [`EPISODE_ROW_LEN`] per episode that ended in the batch, in the order of
    /// their rows: `[row, return, length, success]` ([`EpisodeRecord`]). The actor's `VecEnv` counts
    /// them from the env's own (`f64`) rewards, so the learner reports episodes without rebuilding
    /// them from the reward column; `rows` = episodes used.
    Episodes = 15,
    /// `u32`, one row per candidate the batch scores (CMA-ES): its index in the generation the
    /// batch's weights version published; [`ColumnKind::Episodes`] holds its episodes, one per row.
    Candidate = 16,
}

/// Values per row of the [`ColumnKind::Episodes`] column.
pub const EPISODE_ROW_LEN: usize = 4;

/// One finished episode as a batch carries it ([`ColumnKind::Episodes`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EpisodeRecord {
    /// The row (`t * n_envs + k`) of the step the episode ended in.
    pub row: u32,
    /// The undiscounted sum of the env's rewards (before any normalisation).
    pub ret: f64,
    /// Steps of the episode.
    pub len: u64,
    /// Whether the episode met its env's success condition, for envs that have one (the drone world).
    pub success: Option<bool>,
}

impl EpisodeRecord {
    /// The row of values the column stores (`success`: 1, 0, or NaN for none).
    pub fn to_row(&self) -> [f64; EPISODE_ROW_LEN] {
        let success = self.success.map_or(f64::NAN, |s| if s { 1.0 } else { 0.0 });
        [self.row as f64, self.ret, self.len as f64, success]
    }
}

impl ColumnKind {
    pub const ALL: [ColumnKind; 16] = [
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
        ColumnKind::Episodes,
        ColumnKind::Candidate,
    ];

    pub fn from_u32(v: u32) -> Option<Self> {
        Self::ALL.into_iter().find(|k| *k as u32 == v)
    }
}

/// The columns that hold observations: all of one element type, the env's ([`ObsFormat::dtype`]).
pub const OBS_COLUMNS: [ColumnKind; 4] = [
    ColumnKind::Obs,
    ColumnKind::BootstrapObs,
    ColumnKind::FinalObs,
    ColumnKind::NextObs,
];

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

impl From<ObsDtype> for DType {
    fn from(d: ObsDtype) -> DType {
        match d {
            ObsDtype::F32 => DType::F32,
            ObsDtype::U8 => DType::U8,
        }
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
    pub(super) fn capacity_bytes(&self) -> Option<u64> {
        let size = DType::from_u32(self.dtype)?.size() as u64;
        (self.capacity_rows as u64)
            .checked_mul(self.row_len as u64)?
            .checked_mul(size)
    }
}

/// The user header of every rollout sample.
#[derive(Debug, Default, Clone, Copy, ZeroCopySend)]
#[repr(C)]
#[type_name("hive.RolloutHeader.v2")]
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

impl ObsFormat {
    /// The format of `envs`' observations: the layout follows the env's element type.
    pub fn of(envs: &VecEnv) -> ObsFormat {
        ObsFormat {
            len: envs.obs_dim(),
            dtype: envs.obs_dtype().into(),
        }
    }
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

    /// The same layout with room for an [`ColumnKind::Episodes`] row per step of every env (at most
    /// one episode ends per env step); a batch starts with none used.
    pub fn with_episodes(self) -> Self {
        let n = self.n_steps as usize * self.n_envs as usize;
        self.push(ColumnKind::Episodes, DType::F64, n, EPISODE_ROW_LEN, 0)
    }

    /// One candidate's score (CMA-ES): its index ([`ColumnKind::Candidate`]) and its `episodes`
    /// evaluation episodes ([`ColumnKind::Episodes`], episode k on row k; none used yet).
    pub fn fitness(episodes: usize) -> Self {
        Self::empty(episodes, 1)
            .push(ColumnKind::Candidate, DType::U32, 1, 1, 1)
            .push(ColumnKind::Episodes, DType::F64, episodes, EPISODE_ROW_LEN, 0)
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

/// Index of the `kind` column in `header`'s table (only its first `n_columns` entries count).
pub(super) fn find(header: &RolloutHeader, kind: ColumnKind) -> Option<usize> {
    header.columns[..(header.n_columns as usize).min(MAX_COLUMNS)]
        .iter()
        .position(|c| c.kind == kind as u32)
}

#[cfg(test)]
pub(super) mod tests {
    use super::*;

    /// A PPO layout of 8 steps of 3 envs with 4 `f32` observations, shared by the layout tests.
    pub(in crate::shm) fn layout() -> RolloutLayout {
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
}
