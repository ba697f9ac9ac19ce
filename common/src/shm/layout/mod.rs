//! The rollout message: a `#[repr(C)]` header followed by flat column arrays in one `[u8]` payload.
//!
//! The header carries a small column table (kind, dtype, byte offset, rows used, row capacity, row
//! length), so the same message describes a PPO rollout (obs, actions, rewards, flags, log-probs,
//! values, final obs of truncated episodes, bootstrap obs, the episodes that ended in it), a batch of DQN transitions (obs, actions,
//! rewards, flags, next obs) or pixel observations stored as `u8`. The receiver never trusts the
//! table: [`RolloutView::new`] checks magic, layout version, lengths and bounds before any column is
//! read, so a foreign or corrupt sample is an error value naming what was expected.
//!
//! - `schema`: column kinds, element types, the header and its column table, [`RolloutLayout`] with the
//!   PPO and DQN presets.
//! - `view`: [`RolloutView`], a received sample validated before any column is read.
//! - `writer`: [`RolloutWriter`] (columns of a loaned payload) and [`OwnedRollout`] (ordinary memory).
//! - `error`: [`LayoutError`], shared by the rollout, weights and control messages.

mod error;
mod schema;
mod view;
mod writer;

pub use error::LayoutError;
pub use schema::{
    COLUMN_ALIGN, Column, ColumnKind, DType, EPISODE_ROW_LEN, EpisodeRecord, MAX_COLUMNS, OBS_COLUMNS,
    ObsFormat, ROLLOUT_LAYOUT_VERSION, ROLLOUT_MAGIC, RolloutHeader, RolloutLayout,
};
pub use view::{RolloutView, validate};
pub use writer::{OwnedRollout, PpoColumnsMut, RolloutWriter, TransitionColumnsMut};
