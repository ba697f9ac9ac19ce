//! The `hive` command's library: every sub-command is a function here; `main.rs` only parses arguments.
//!
//! - [`train`]: `hive train` — config, run directory, training, evaluation, summary line.
//! - [`config_cmd`]: `hive config show|keys`.
//! - [`eval`]: `hive eval` — evaluate a checkpoint, print a JSON summary, draw frames with `--render`.
//! - [`render`]: scenes rasterised into PNG frames and animated GIFs.
//! - [`plot`]: `hive plot` — learning curves of run directories as a PNG.
//! - [`progress`]: progress bars on a terminal, plain periodic lines elsewhere.
//! - [`run_dir`]: where a run's files go.

pub mod config_cmd;
pub mod eval;
pub mod plot;
pub mod progress;
pub mod render;
pub mod run_dir;
pub mod train;
