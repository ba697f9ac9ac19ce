//! Shared-memory transport: message layouts, service names and QoS, host resources.
//!
//! - [`layout`]: the rollout message — a `#[repr(C)]` [`RolloutHeader`] with a column table, then flat
//!   arrays in one `[u8]` payload — written in place by an actor ([`RolloutWriter`]) and validated by
//!   the learner before reading ([`RolloutView`]). [`OwnedRollout`] is the same format in ordinary
//!   memory for the in-process transport.
//! - [`messages`]: weights (version + flat `f32`), control (hello / heartbeat / goodbye) and acks.
//! - [`names`]: run ids, service names that carry them, the per-run iceoryx2 config (file prefix).
//! - [`ports`]: the services, created by the learner and opened by actors, with the QoS in one place.
//! - [`resources`]: logging, clock, stale-resource cleanup, the `/dev/shm` free-space check.

pub mod layout;
pub mod messages;
pub mod names;
pub mod ports;
pub mod resources;

pub use layout::{
    Column, ColumnKind, DType, EpisodeRecord, LayoutError, ObsFormat, OwnedRollout, PpoColumnsMut,
    RolloutHeader, RolloutLayout, RolloutView, RolloutWriter, TransitionColumnsMut,
};
pub use messages::{Ack, ControlKind, ControlMsg, WeightsHeader};
pub use names::{RunId, ServiceNames};
pub use ports::{Qos, TransportError};
pub use resources::now_ns;
