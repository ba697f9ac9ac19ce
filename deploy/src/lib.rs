//! The `hive` command's library: every sub-command is a function here; `main.rs` only parses arguments.
//!
//! - [`train`]: `hive train` — config, run directory, training, evaluation, summary line.
//! - [`config_cmd`]: `hive config show|keys`.
//! - [`plot`]: `hive plot` — learning curves of run directories as a PNG.
//! - [`progress`]: progress bars on a terminal, plain periodic lines elsewhere.
//! - [`run_dir`]: where a run's files go.
//! - [`sweep`]: `hive sweep` — the thesis's iterative adaptive hyper-parameter search over `hive train` runs.
//! - [`drone_cmd`]: `hive drone-eval` — success rates of drone models, generalisation grids, look-ahead.

pub mod config_cmd;
pub mod drone_cmd;
pub mod plot;
pub mod progress;
pub mod run_dir;
pub mod sweep;
pub mod train;
