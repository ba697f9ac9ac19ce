//! The `hive` command's library: every sub-command is a function here; `main.rs` only parses arguments.

pub mod env_cmd;
