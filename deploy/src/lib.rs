//! The `hive` command's library: every sub-command is a function here; `main.rs` only parses arguments.
//!
//! - [`env_cmd`]: `hive env list / trace`.
//! - [`roles`]: `hive actor …` / `hive learner …`, the processes the launcher spawns.
//! - [`supervisor`]: spawning children (before any iceoryx2 object exists in the parent, and with
//!   inherited descriptors closed), restarts with back-off, heartbeat deadlines, orderly shutdown.
//! - [`bench`]: `hive bench`, the transport benchmark, and its in-process baseline.
//! - [`signals`]: SIGINT / SIGTERM flags.

pub mod bench;
pub mod env_cmd;
pub mod roles;
pub mod signals;
pub mod supervisor;
