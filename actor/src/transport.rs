//! The actor's end of the shared-memory transport, now in `hive_common::transport::shm::sink`
//! (re-exported here so existing paths keep working).

pub use hive_common::transport::Goodbye;
pub use hive_common::transport::shm::sink::*;
