//! The learner's end of the shared-memory transport, now in `hive_common::transport::shm::source`
//! (re-exported here so existing paths keep working).

pub use hive_common::transport::shm::source::*;
pub use hive_common::transport::{ActorStats, TransportStats};
