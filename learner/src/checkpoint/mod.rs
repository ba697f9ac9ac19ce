//! Checkpoints: everything a run needs to be evaluated, or continued, in one self-describing file.
//!
//! # File layout (version 1, all integers little-endian)
//!
//! ```text
//! offset  size  what
//!      0     8  magic  b"HIVECKPT"
//!      8     4  u32    format version (1)
//!     12     4  u32    CRC-32C (Castagnoli) of the payload
//!     16     8  u64    payload length in bytes
//!     24     …  payload: sections, each
//!                 u32 name length, name (UTF-8), u64 data length, data
//! ```
//!
//! The first section is always `header`: a JSON object with `algo`, `env`, `network` (the layer list of
//! the network the weights belong to), `spec_hash` (that network's `Spec::spec_hash` /
//! `ActorCritic::spec_hash`; absent in files written before it was stored), `num_params`, `env_steps`,
//! `updates`, `adam_steps` and the names of the other sections, so `head -c 2000 final.ckpt | strings`
//! shows what a file is. Then:
//!
//! | section      | data                                                              |
//! |--------------|-------------------------------------------------------------------|
//! | `config`     | the resolved config TOML (`Config::to_toml`)                      |
//! | `weights`    | `num_params` × f32                                                |
//! | `adam.m`     | `num_params` × f32, Adam's first moment (optional)                |
//! | `adam.v`     | `num_params` × f32, Adam's second moment (optional)               |
//! | `target`     | `num_params` × f32, DQN's target network (optional)               |
//! | `obs_norm`   | u64 dim, f64 count, dim × f64 mean, dim × f64 var (optional)       |
//! | `reward_norm`| the same, for the reward scaler's return statistics (optional)    |
//! | `value_norm` | the same, for the value targets' statistics (PPO `norm_value`, optional) |
//! | `rng.<name>` | raw bytes the caller supplies, e.g. [`rng_bytes`] (optional)      |
//! | `replay`     | raw bytes of the replay buffer (optional)                         |
//! | `tracker`    | the last 100 training episodes and the threshold crossing (optional) |
//! | `lr`         | f64, PPO's learning rate as the KL-adaptive schedule left it (optional) |
//! | `actor.<i>.state` | actor i's own state as it sent it with the newest batch the learner took from it (`hive_actor`'s `save_state`: envs, generators, normaliser) (optional) |
//! | `actor.<i>.stream` | the learner's state of actor i's stream: PPO's reward scaler and the actor incarnation it follows (optional). The running episodes are in `actor.<i>.state`; a stream written before the rollouts carried their episodes also held them, and is still read (its episodes dropped) |
//!
//! The actor sections are what lets a resume continue every actor's episodes exactly instead of
//! starting new ones; they are consistent with the learner's state because every batch carries its
//! actor's state after the batch's last step.
//!
//! A hand-written layout rather than bincode: the errors can say exactly what is wrong (the header
//! gives the expected length, so a truncated file is "expected N bytes, got M"), the file is readable
//! from Python with `struct` and `numpy.frombuffer` without knowing bincode's varint rules, and unknown
//! sections are skipped, so a later writer can add sections without a version bump.
//!
//! Files are written atomically: a temp file in the same directory, fsync, rename, fsync of the
//! directory. A reader sees the old checkpoint or the new one, never half of one.

//!
//! A restore or an evaluation checks the weights against the network the config builds
//! ([`Checkpoint::check_network`], [`Checkpoint::restore_learner`]) by spec hash and parameter count, so
//! another network of the same size is refused; a file without a `spec_hash` is checked as before, by
//! its `network` line and parameter count. This module takes built networks ([`NetworkId`]) and
//! imports no algorithm: `crate::network::id_for` names the network a config builds.
//!
//! The parts: `format` (the bytes: prefix, CRC-32C, sections), `record` (the [`Checkpoint`] and its
//! sections), `network` ([`NetworkId`]), `saver` (the atomic write and the [`Saver`]'s timer), `lookup`
//! ([`read`], [`latest`], [`resolve`], [`read_summary`]) and `error` ([`CheckpointError`]).

mod error;
mod format;
mod lookup;
mod network;
mod record;
mod saver;
#[cfg(test)]
mod test_support;

pub use error::CheckpointError;
pub use format::{MAGIC, PREFIX_LEN, VERSION};
pub use lookup::{Summary, latest, read, read_summary, resolve};
pub use network::NetworkId;
pub use record::{ActorPart, AdamState, Checkpoint, decode, encode, rng_bytes, rng_from_bytes};
pub use saver::{Saver, write};

/// The file name `hive train` gives the checkpoint written at the end of a run.
pub const FINAL_NAME: &str = "final.ckpt";
/// The file name of the checkpoints written during a run (every `checkpoint_every_s`, and when a
/// signal stops it); each replaces the one before.
pub const LATEST_NAME: &str = "latest.ckpt";
/// Checkpoint files end in this.
pub const EXTENSION: &str = "ckpt";
