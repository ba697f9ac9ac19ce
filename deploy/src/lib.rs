//! The `hive` command's library: every sub-command is a function here; `main.rs` only parses arguments.
//!
//! - [`train`]: `hive train` — config, run directory, training, evaluation, summary line, and the
//!   learner and actor roles of a multi-process run.
//! - [`in_process`]: actor threads plugged into the learner's feeds, for `hive train` in one process.
//! - [`config_cmd`]: `hive config show|keys`.
//! - [`doctor`]: `hive doctor` — seed 000's checklist of RL pitfalls on a short random rollout.
//! - [`env_cmd`]: `hive env list|trace|bench|render`; [`env_bench`]: one env's speed on one core;
//!   [`env_render`]: an FPS level's person view as a PNG.
//! - [`eval`]: `hive eval` — evaluate a checkpoint, print a JSON summary, draw frames with `--render`;
//!   [`eval_policy`]: the random and scripted policies it plays with `--env ID --policy`.
//! - [`play`]: `hive play` — a person plays an FPS level in a window (minifb), `--record` for replays.
//! - [`recording`]: recorded episodes (`--record FILE`, `hive eval --replay FILE`), checked on read.
//! - [`render`]: scenes rasterised into PNG frames and animated GIFs.
//! - [`plot`]: `hive plot` — learning curves of run directories as a PNG.
//! - [`typeset`]: text in plots and frames, glyphs placed where the font says.
//! - [`bench`]: `hive bench`, the transport benchmark, and its in-process baseline.
//! - [`roles`]: `hive actor …` / `hive learner …`, the processes the launcher spawns.
//! - `remote` (the `zenoh` feature): `hive actors --connect`, a remote host's actors and relay, and
//!   the learner's source of remote actors.
//! - [`supervisor`]: spawning children (before any iceoryx2 object exists in the parent, and with
//!   inherited descriptors closed), restarts with back-off, heartbeat deadlines, orderly shutdown.
//! - [`soak`]: `hive soak` — train for a while killing actors and the learner, report what held;
//!   [`chaos`]: its schedule of kills.
//! - [`signals`]: SIGINT / SIGTERM flags.
//! - [`progress`]: progress bars on a terminal, plain periodic lines elsewhere.
//! - [`run_dir`]: where a run's files go.
//! - [`sweep`]: `hive sweep` — the thesis's iterative adaptive hyper-parameter search over `hive train` runs.
//! - [`cmaes_cmd`]: `hive cmaes` — CMA-ES on a test function, the check against pycma.
//! - [`drone_cmd`]: `hive drone-eval` — success rates of drone models, generalisation grids, look-ahead.

pub mod bench;
pub mod chaos;
pub mod cmaes_cmd;
pub mod config_cmd;
pub mod doctor;
pub mod drone_cmd;
pub mod env_bench;
pub mod env_cmd;
pub mod env_render;
pub mod eval;
pub mod eval_policy;
pub mod in_process;
pub mod play;
pub mod plot;
pub mod progress;
pub mod recording;
#[cfg(feature = "zenoh")]
pub mod remote;
pub mod render;
pub mod roles;
pub mod run_dir;
pub mod signals;
pub mod soak;
pub mod supervisor;
pub mod sweep;
pub mod train;
pub mod typeset;
