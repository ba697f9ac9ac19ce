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
//! the network the weights belong to), `num_params`, `env_steps`, `updates`, `adam_steps` and the names
//! of the other sections, so `head -c 2000 final.ckpt | strings` shows what a file is. Then:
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
//! | `rng.<name>` | raw bytes the caller supplies, e.g. [`rng_bytes`] (optional)      |
//! | `replay`     | raw bytes of the replay buffer (optional)                         |
//! | `tracker`    | the last 100 training episodes and the threshold crossing (optional) |
//! | `lr`         | f64, PPO's learning rate as the KL-adaptive schedule left it (optional) |
//! | `actor.<i>.state` | actor i's own state as it sent it with the newest batch the learner took from it (`hive_actor`'s `save_state`: envs, generators, normaliser) (optional) |
//! | `actor.<i>.stream` | the learner's state of actor i's stream: its envs' running episodes and reward scaler (PPO; optional) |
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

use std::fmt;
use std::io::Write;
use std::path::{Path, PathBuf};

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use hive_common::config::{self, Config};
use hive_common::metrics::crc32c::crc32c;
use hive_common::nn::{ActorCritic, Adam, Layer, Spec};
use hive_common::normalize::RunningMeanStd;

use crate::Outcome;

/// The first eight bytes of every Hive checkpoint.
pub const MAGIC: [u8; 8] = *b"HIVECKPT";
/// The format version this code writes and reads.
pub const VERSION: u32 = 1;
/// Bytes before the payload: magic, version, CRC, payload length.
pub const PREFIX_LEN: usize = 24;
/// The file name `hive train` gives the checkpoint written at the end of a run.
pub const FINAL_NAME: &str = "final.ckpt";
/// The file name of the checkpoints written during a run (every `checkpoint_every_s`, and when a
/// signal stops it); each replaces the one before.
pub const LATEST_NAME: &str = "latest.ckpt";
/// Checkpoint files end in this.
pub const EXTENSION: &str = "ckpt";

/// Adam's state: both moment vectors and the step count (for bias correction).
#[derive(Debug, Clone, PartialEq)]
pub struct AdamState {
    pub m: Vec<f32>,
    pub v: Vec<f32>,
    pub steps: u64,
}

impl From<&Adam> for AdamState {
    fn from(a: &Adam) -> AdamState {
        let (m, v) = a.moments();
        AdamState {
            m: m.to_vec(),
            v: v.to_vec(),
            steps: a.steps(),
        }
    }
}

/// Everything a checkpoint holds.
#[derive(Debug, Clone, PartialEq)]
pub struct Checkpoint {
    /// `ppo` or `dqn` (the config's `algo`).
    pub algo: String,
    pub env: String,
    /// The network's layer list, as [`network_description`] writes it.
    pub network: String,
    /// The resolved config the run trained with, as TOML.
    pub config_toml: String,
    pub env_steps: u64,
    pub updates: u64,
    /// The online network's flat parameters.
    pub weights: Vec<f32>,
    pub adam: Option<AdamState>,
    /// DQN's target network.
    pub target: Option<Vec<f32>>,
    /// The observation normaliser the policy was trained behind.
    pub obs_norm: Option<RunningMeanStd>,
    /// The reward scaler's running statistics of the discounted return (PPO `norm_reward`); training
    /// only, evaluation does not use it.
    pub reward_norm: Option<RunningMeanStd>,
    /// Named generator states, as raw bytes the caller encodes (see [`rng_bytes`]).
    pub rngs: Vec<(String, Vec<u8>)>,
    /// The replay buffer, encoded by the caller.
    pub replay: Option<Vec<u8>>,
    /// Per actor, what continues it exactly (see the module documentation), in actor id order.
    pub actors: Vec<ActorPart>,
    /// The episode tracker (`EpisodeTracker::to_bytes`), so the episode columns continue.
    pub tracker: Option<Vec<u8>>,
    /// PPO's current learning rate (it carries over between updates with `kl_adaptive_lr`).
    pub lr: Option<f64>,
}

/// One actor's part of a checkpoint, both as opaque bytes: the state the actor sent with the newest
/// batch the learner took from it, and the learner's state of that actor's stream (empty if none).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ActorPart {
    pub id: u32,
    pub state: Vec<u8>,
    pub stream: Vec<u8>,
}

impl Checkpoint {
    /// Actor `id`'s part, if the checkpoint has one.
    pub fn actor(&self, id: u32) -> Option<&ActorPart> {
        self.actors.iter().find(|a| a.id == id)
    }
}

impl Checkpoint {
    /// A checkpoint of `weights` for `cfg`, with the network description and counters filled in;
    /// the optional parts are empty.
    pub fn new(
        cfg: &Config,
        weights: Vec<f32>,
        env_steps: u64,
        updates: u64,
    ) -> Result<Self, CheckpointError> {
        let (network, _) = network_description(cfg).map_err(|reason| CheckpointError::Network {
            path: PathBuf::new(),
            reason,
        })?;
        Ok(Checkpoint {
            algo: cfg.run.algo.clone(),
            env: cfg.run.env.clone(),
            network,
            config_toml: cfg.to_toml(),
            env_steps,
            updates,
            weights,
            adam: None,
            target: None,
            obs_norm: None,
            reward_norm: None,
            rngs: Vec::new(),
            replay: None,
            actors: Vec::new(),
            tracker: None,
            lr: None,
        })
    }

    /// The checkpoint of a finished run: weights, Adam, DQN's target, the observation normaliser, the
    /// learner's generator (`rng.learner`) and each actor's part.
    pub fn from_outcome(cfg: &Config, outcome: &Outcome) -> Result<Self, CheckpointError> {
        let mut c = Checkpoint::new(
            cfg,
            outcome.final_params.clone(),
            outcome.env_steps,
            outcome.updates,
        )?;
        c.adam = outcome.adam.as_ref().map(AdamState::from);
        c.target = outcome.target_params.clone();
        c.obs_norm = outcome.obs_stats.clone();
        if let Some(rng) = &outcome.rng {
            c.rngs.push(("learner".into(), rng_bytes(rng)));
        }
        c.replay = outcome.replay.clone();
        c.actors = outcome.actors.clone();
        (c.tracker, c.lr) = (outcome.tracker.clone(), outcome.lr);
        Ok(c)
    }

    /// A checkpoint of the state every learner keeps: its weights, Adam and its generator
    /// (`rng.learner`), after `updates` updates and `env_steps` steps. The caller adds the rest.
    pub fn of_learner(
        cfg: &Config,
        params: &[f32],
        adam: &Adam,
        rng: &ChaCha8Rng,
        env_steps: u64,
        updates: u64,
    ) -> Result<Self, CheckpointError> {
        let mut c = Checkpoint::new(cfg, params.to_vec(), env_steps, updates)?;
        c.adam = Some(AdamState::from(adam));
        c.rngs.push(("learner".into(), rng_bytes(rng)));
        Ok(c)
    }

    /// Put back what [`Checkpoint::of_learner`] saved, into a run of `algo` with these buffers;
    /// refused (with why) for another algorithm, another parameter count, or a missing part.
    pub fn restore_learner(
        &self,
        algo: &str,
        params: &mut [f32],
        adam: &mut Adam,
        rng: &mut ChaCha8Rng,
    ) -> Result<(), String> {
        if self.algo != algo {
            return Err(format!("it is a {} checkpoint, this run is {algo}", self.algo));
        }
        if self.weights.len() != params.len() {
            return Err(format!(
                "it holds {} weights, the network has {}",
                self.weights.len(),
                params.len()
            ));
        }
        params.copy_from_slice(&self.weights);
        let a = self.adam.as_ref().ok_or("it has no Adam state")?;
        adam.restore(&a.m, &a.v, a.steps).map_err(|e| e.to_string())?;
        let r = self.rng("learner").ok_or("it has no learner generator")?;
        *rng = rng_from_bytes(r).map_err(|e| e.to_string())?;
        Ok(())
    }

    /// The config stored in the checkpoint, parsed and checked.
    pub fn config(&self) -> Result<Config, CheckpointError> {
        config::from_str(&self.config_toml, "checkpoint config", &[]).map_err(|e| {
            CheckpointError::Malformed {
                path: PathBuf::new(),
                reason: format!("its config does not load: {e}"),
            }
        })
    }

    /// The generator state saved under `name`, if any.
    pub fn rng(&self, name: &str) -> Option<&[u8]> {
        self.rngs
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, b)| b.as_slice())
    }

    /// Refuse unless `cfg` builds exactly the network these weights belong to (same layer list and
    /// parameter count), e.g. before resuming with another config.
    pub fn check_network(&self, cfg: &Config) -> Result<(), CheckpointError> {
        let (expected, expected_params) =
            network_description(cfg).map_err(|reason| CheckpointError::Network {
                path: PathBuf::new(),
                reason,
            })?;
        if let Some(s) = &self.obs_norm
            && hive_common::algorithm::Algorithm::of(cfg) == Ok(hive_common::algorithm::Algorithm::Ppo)
            && let Ok(net) = crate::ppo::network(cfg)
            && s.mean.len() != net.obs_size()
        {
            return Err(CheckpointError::Malformed {
                path: PathBuf::new(),
                reason: format!(
                    "its observation normaliser has {} dimensions, the network takes {}",
                    s.mean.len(),
                    net.obs_size()
                ),
            });
        }
        if self.network != expected || self.weights.len() != expected_params {
            return Err(CheckpointError::NetworkMismatch {
                path: PathBuf::new(),
                checkpoint: self.network.clone(),
                checkpoint_params: self.weights.len(),
                expected,
                expected_params,
            });
        }
        Ok(())
    }
}

/// Why a checkpoint could not be written or read. Every variant names the file.
#[derive(Debug)]
pub enum CheckpointError {
    Io {
        path: PathBuf,
        action: &'static str,
        source: std::io::Error,
    },
    /// The file does not start with [`MAGIC`].
    NotACheckpoint {
        path: PathBuf,
        found: Vec<u8>,
    },
    UnsupportedVersion {
        path: PathBuf,
        found: u32,
    },
    /// Shorter than its header says (a copy or a write that was cut off).
    Truncated {
        path: PathBuf,
        expected: u64,
        got: u64,
    },
    /// Longer than its header says.
    TrailingBytes {
        path: PathBuf,
        expected: u64,
        got: u64,
    },
    /// The payload's CRC differs from the stored one: the bytes changed after writing.
    Corrupt {
        path: PathBuf,
        stored: u32,
        computed: u32,
    },
    /// The CRC is right but the sections are not what a Hive writer produces.
    Malformed {
        path: PathBuf,
        reason: String,
    },
    /// The config cannot build a network at all (unknown env, unsupported action space).
    Network {
        path: PathBuf,
        reason: String,
    },
    /// The weights belong to another network than the config builds.
    NetworkMismatch {
        path: PathBuf,
        checkpoint: String,
        checkpoint_params: usize,
        expected: String,
        expected_params: usize,
    },
    /// A run directory with no `checkpoints/*.ckpt`.
    NoCheckpoint {
        dir: PathBuf,
    },
}

impl CheckpointError {
    /// The same error, naming `path` (errors made away from the file get its name here).
    pub fn at(mut self, at: &Path) -> Self {
        match &mut self {
            CheckpointError::Io { path, .. }
            | CheckpointError::NotACheckpoint { path, .. }
            | CheckpointError::UnsupportedVersion { path, .. }
            | CheckpointError::Truncated { path, .. }
            | CheckpointError::TrailingBytes { path, .. }
            | CheckpointError::Corrupt { path, .. }
            | CheckpointError::Malformed { path, .. }
            | CheckpointError::Network { path, .. }
            | CheckpointError::NetworkMismatch { path, .. } => *path = at.to_path_buf(),
            CheckpointError::NoCheckpoint { .. } => {}
        }
        self
    }
}

impl fmt::Display for CheckpointError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CheckpointError::Io { path, action, source } => {
                write!(f, "cannot {action} checkpoint {}: {source}", path.display())
            }
            CheckpointError::NotACheckpoint { path, found } => write!(
                f,
                "{} is not a Hive checkpoint: it starts with {:?}, a checkpoint starts with {:?}",
                path.display(),
                String::from_utf8_lossy(found),
                String::from_utf8_lossy(&MAGIC)
            ),
            CheckpointError::UnsupportedVersion { path, found } => write!(
                f,
                "checkpoint {} has format version {found}; this hive reads version {VERSION}",
                path.display()
            ),
            CheckpointError::Truncated { path, expected, got } => write!(
                f,
                "checkpoint {} is truncated: expected {expected} bytes, got {got}",
                path.display()
            ),
            CheckpointError::TrailingBytes { path, expected, got } => write!(
                f,
                "checkpoint {} is corrupt: expected {expected} bytes, got {got} (extra bytes at the end)",
                path.display()
            ),
            CheckpointError::Corrupt {
                path,
                stored,
                computed,
            } => write!(
                f,
                "checkpoint {} is corrupt: its CRC-32C is {computed:08x}, the header says {stored:08x}",
                path.display()
            ),
            CheckpointError::Malformed { path, reason } => {
                write!(f, "checkpoint {} is malformed: {reason}", path.display())
            }
            CheckpointError::Network { path, reason } => {
                write!(
                    f,
                    "checkpoint {}: cannot build its network: {reason}",
                    path.display()
                )
            }
            CheckpointError::NetworkMismatch {
                path,
                checkpoint,
                checkpoint_params,
                expected,
                expected_params,
            } => write!(
                f,
                "checkpoint {} holds another network than the config builds: checkpoint `{checkpoint}` \
                 ({checkpoint_params} parameters), config `{expected}` ({expected_params} parameters)",
                path.display()
            ),
            CheckpointError::NoCheckpoint { dir } => write!(
                f,
                "no checkpoint in {}: expected a run directory with checkpoints/*.{EXTENSION}, or a .{EXTENSION} file",
                dir.display()
            ),
        }
    }
}

impl std::error::Error for CheckpointError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            CheckpointError::Io { source, .. } => Some(source),
            _ => None,
        }
    }
}

/// The header section, as JSON.
#[derive(Debug, Serialize, Deserialize)]
struct Header {
    algo: String,
    env: String,
    network: String,
    num_params: usize,
    env_steps: u64,
    updates: u64,
    adam_steps: Option<u64>,
    sections: Vec<String>,
}

/// The network a config trains, as one line (`ppo actor-critic obs 4: policy [linear 64, tanh, …] …`),
/// and its parameter count. Two configs with the same line have interchangeable weights.
pub fn network_description(cfg: &Config) -> Result<(String, usize), String> {
    use hive_common::algorithm::Algorithm;
    match Algorithm::of(cfg).map_err(|e| e.to_string())? {
        Algorithm::DroneDqn => {
            let spec = crate::drone::network_for(cfg).map_err(|e| e.to_string())?;
            Ok((
                format!("drone dqn q-network {}", describe_spec(&spec)),
                spec.num_params(),
            ))
        }
        Algorithm::Dqn => {
            let (spec, _) = crate::dqn::network(cfg).map_err(|e| e.to_string())?;
            Ok((
                format!("dqn q-network {}", describe_spec(&spec)),
                spec.num_params(),
            ))
        }
        Algorithm::Ppo => {
            let net = crate::ppo::network(cfg).map_err(|e| e.to_string())?;
            Ok((describe_actor_critic(&net), net.num_params()))
        }
    }
}

fn describe_actor_critic(net: &ActorCritic) -> String {
    format!(
        "ppo actor-critic obs {}: trunk {} policy {} value {} head {:?}",
        net.obs_size(),
        describe_spec(net.trunk()),
        describe_spec(net.policy()),
        describe_spec(net.value()),
        net.head()
    )
}

fn describe_spec(spec: &Spec) -> String {
    let s = spec.input();
    let layers: Vec<String> = spec
        .layers()
        .iter()
        .map(|l| match l.layer {
            Layer::Linear { out } => format!("linear {out}"),
            Layer::Conv2d {
                out_channels,
                kernel,
                stride,
                padding,
            } => format!("conv {out_channels} k{kernel} s{stride} {padding:?}"),
            Layer::Act(a) => format!("{a:?}").to_lowercase(),
            Layer::Flatten => "flatten".into(),
        })
        .collect();
    format!("{}x{}x{} [{}]", s.c, s.h, s.w, layers.join(", "))
}

/// ChaCha8Rng's full state as 56 bytes: seed (32), stream (8), word position (16).
pub fn rng_bytes(rng: &ChaCha8Rng) -> Vec<u8> {
    hive_common::state::chacha_bytes(rng).to_vec()
}

/// The generator [`rng_bytes`] saved, at the same position in the same stream.
pub fn rng_from_bytes(bytes: &[u8]) -> Result<ChaCha8Rng, CheckpointError> {
    let b: &[u8; 56] = bytes.try_into().map_err(|_| CheckpointError::Malformed {
        path: PathBuf::new(),
        reason: format!(
            "a ChaCha8 generator state is 56 bytes, this one is {}",
            bytes.len()
        ),
    })?;
    Ok(hive_common::state::chacha_from_bytes(b))
}

/// The file's bytes: prefix, then the sections.
pub fn encode(ckpt: &Checkpoint) -> Vec<u8> {
    let mut sections: Vec<(String, Vec<u8>)> = Vec::new();
    sections.push(("config".into(), ckpt.config_toml.as_bytes().to_vec()));
    sections.push(("weights".into(), f32_bytes(&ckpt.weights)));
    if let Some(a) = &ckpt.adam {
        sections.push(("adam.m".into(), f32_bytes(&a.m)));
        sections.push(("adam.v".into(), f32_bytes(&a.v)));
    }
    if let Some(t) = &ckpt.target {
        sections.push(("target".into(), f32_bytes(t)));
    }
    if let Some(s) = &ckpt.obs_norm {
        sections.push(("obs_norm".into(), stats_bytes(s)));
    }
    if let Some(s) = &ckpt.reward_norm {
        sections.push(("reward_norm".into(), stats_bytes(s)));
    }
    for (name, bytes) in &ckpt.rngs {
        sections.push((format!("rng.{name}"), bytes.clone()));
    }
    if let Some(r) = &ckpt.replay {
        sections.push(("replay".into(), r.clone()));
    }
    if let Some(t) = &ckpt.tracker {
        sections.push(("tracker".into(), t.clone()));
    }
    if let Some(lr) = ckpt.lr {
        sections.push(("lr".into(), lr.to_le_bytes().to_vec()));
    }
    for a in &ckpt.actors {
        if !a.state.is_empty() {
            sections.push((format!("actor.{}.state", a.id), a.state.clone()));
        }
        if !a.stream.is_empty() {
            sections.push((format!("actor.{}.stream", a.id), a.stream.clone()));
        }
    }
    let header = Header {
        algo: ckpt.algo.clone(),
        env: ckpt.env.clone(),
        network: ckpt.network.clone(),
        num_params: ckpt.weights.len(),
        env_steps: ckpt.env_steps,
        updates: ckpt.updates,
        adam_steps: ckpt.adam.as_ref().map(|a| a.steps),
        sections: sections.iter().map(|(n, _)| n.clone()).collect(),
    };
    // Serialising a struct of strings and integers cannot fail.
    let header = serde_json::to_vec(&header).unwrap_or_default();

    let mut payload = Vec::new();
    for (name, data) in std::iter::once(("header", header.as_slice()))
        .chain(sections.iter().map(|(n, d)| (n.as_str(), d.as_slice())))
    {
        payload.extend_from_slice(&(name.len() as u32).to_le_bytes());
        payload.extend_from_slice(name.as_bytes());
        payload.extend_from_slice(&(data.len() as u64).to_le_bytes());
        payload.extend_from_slice(data);
    }
    let mut out = Vec::with_capacity(PREFIX_LEN + payload.len());
    out.extend_from_slice(&MAGIC);
    out.extend_from_slice(&VERSION.to_le_bytes());
    out.extend_from_slice(&crc32c(&payload).to_le_bytes());
    out.extend_from_slice(&(payload.len() as u64).to_le_bytes());
    out.extend_from_slice(&payload);
    out
}

/// Parse a checkpoint's bytes; `path` is only for the messages.
pub fn decode(bytes: &[u8], path: &Path) -> Result<Checkpoint, CheckpointError> {
    let payload = check_prefix(bytes, path, true)?;
    let malformed = |reason: String| CheckpointError::Malformed {
        path: path.to_path_buf(),
        reason,
    };
    let sections = sections(payload, true).map_err(malformed)?;
    let Some(("header", header)) = sections.first().copied() else {
        return Err(malformed("the first section is not `header`".into()));
    };
    let header: Header = serde_json::from_slice(header)
        .map_err(|e| malformed(format!("its header is not valid JSON: {e}")))?;
    let find = |name: &str| sections.iter().find(|(n, _)| *n == name).map(|(_, d)| *d);
    let n = header.num_params;
    let floats = |name: &str| -> Result<Option<Vec<f32>>, CheckpointError> {
        let Some(d) = find(name) else { return Ok(None) };
        if d.len() != 4 * n {
            return Err(malformed(format!(
                "section `{name}` has {} bytes, expected {} ({n} parameters × 4)",
                d.len(),
                4 * n
            )));
        }
        Ok(Some(
            d.chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect(),
        ))
    };
    let config_toml = String::from_utf8(
        find("config")
            .ok_or_else(|| malformed("it has no `config` section".into()))?
            .to_vec(),
    )
    .map_err(|_| malformed("its config is not UTF-8".into()))?;
    let weights = floats("weights")?.ok_or_else(|| malformed("it has no `weights` section".into()))?;
    let adam = match (floats("adam.m")?, floats("adam.v")?, header.adam_steps) {
        (Some(m), Some(v), Some(steps)) => Some(AdamState { m, v, steps }),
        (None, None, _) => None,
        _ => {
            return Err(malformed(
                "Adam's state is incomplete (needs adam.m, adam.v and adam_steps)".into(),
            ));
        }
    };
    let target = floats("target")?;
    let stats = |name: &str| match find(name) {
        None => Ok(None),
        Some(d) => decode_stats(name, d).map(Some).map_err(malformed),
    };
    let obs_norm = stats("obs_norm")?;
    let reward_norm = stats("reward_norm")?;
    let rngs = sections
        .iter()
        .filter_map(|(name, d)| name.strip_prefix("rng.").map(|n| (n.to_string(), d.to_vec())))
        .collect();
    Ok(Checkpoint {
        algo: header.algo,
        env: header.env,
        network: header.network,
        config_toml,
        env_steps: header.env_steps,
        updates: header.updates,
        weights,
        adam,
        target,
        obs_norm,
        reward_norm,
        rngs,
        replay: find("replay").map(<[u8]>::to_vec),
        actors: actor_parts(&sections).map_err(malformed)?,
        tracker: find("tracker").map(<[u8]>::to_vec),
        lr: match find("lr") {
            None => None,
            Some(b) => Some(f64::from_le_bytes(b.try_into().map_err(|_| {
                malformed(format!("section `lr` has {} bytes, expected 8", b.len()))
            })?)),
        },
    })
}

/// The `actor.<i>.state` and `actor.<i>.stream` sections, gathered per actor id in id order.
fn actor_parts(sections: &[(&str, &[u8])]) -> Result<Vec<ActorPart>, String> {
    let mut parts: Vec<ActorPart> = Vec::new();
    for (name, data) in sections {
        let Some(rest) = name.strip_prefix("actor.") else {
            continue;
        };
        let (id, what) = rest
            .split_once('.')
            .and_then(|(id, what)| Some((id.parse::<u32>().ok()?, what)))
            .ok_or_else(|| format!("section `{name}` is not `actor.<id>.state` or `actor.<id>.stream`"))?;
        let i = match parts.iter().position(|p| p.id == id) {
            Some(i) => i,
            None => {
                parts.push(ActorPart {
                    id,
                    ..ActorPart::default()
                });
                parts.len() - 1
            }
        };
        match what {
            "state" => parts[i].state = data.to_vec(),
            "stream" => parts[i].stream = data.to_vec(),
            _ => {
                return Err(format!(
                    "section `{name}`: expected `state` or `stream` after the actor id"
                ));
            }
        }
    }
    parts.sort_by_key(|p| p.id);
    Ok(parts)
}

/// u64 dim, f64 count, dim × f64 mean, dim × f64 var.
fn stats_bytes(s: &RunningMeanStd) -> Vec<u8> {
    let mut b = Vec::with_capacity(16 + 16 * s.mean.len());
    b.extend_from_slice(&(s.mean.len() as u64).to_le_bytes());
    b.extend_from_slice(&s.count.to_le_bytes());
    for x in s.mean.iter().chain(&s.var) {
        b.extend_from_slice(&x.to_le_bytes());
    }
    b
}

fn decode_stats(name: &str, d: &[u8]) -> Result<RunningMeanStd, String> {
    let f64_at = |i: usize| f64::from_le_bytes(d[i..i + 8].try_into().unwrap_or_default());
    if d.len() < 16 {
        return Err(format!(
            "section `{name}` has {} bytes, expected at least 16",
            d.len()
        ));
    }
    let dim = u64::from_le_bytes(d[..8].try_into().unwrap_or_default()) as usize;
    let expected = dim.checked_mul(16).and_then(|x| x.checked_add(16));
    if expected != Some(d.len()) {
        return Err(format!(
            "section `{name}` has {} bytes, expected 16 + 16 × {dim}",
            d.len()
        ));
    }
    Ok(RunningMeanStd {
        count: f64_at(8),
        mean: (0..dim).map(|i| f64_at(16 + 8 * i)).collect(),
        var: (0..dim).map(|i| f64_at(16 + 8 * (dim + i))).collect(),
    })
}

/// Checks magic, version and length; with `crc`, the checksum too. Returns the payload.
fn check_prefix<'a>(bytes: &'a [u8], path: &Path, crc: bool) -> Result<&'a [u8], CheckpointError> {
    let path = path.to_path_buf();
    let got = bytes.len() as u64;
    if bytes.len() < MAGIC.len() || bytes[..MAGIC.len()] != MAGIC {
        // A prefix of the magic is a truncated checkpoint; anything else is another kind of file.
        if bytes.len() < MAGIC.len() && MAGIC.starts_with(bytes) {
            return Err(CheckpointError::Truncated {
                path,
                expected: PREFIX_LEN as u64,
                got,
            });
        }
        let found = bytes[..bytes.len().min(MAGIC.len())].to_vec();
        return Err(CheckpointError::NotACheckpoint { path, found });
    }
    if bytes.len() < 12 {
        return Err(CheckpointError::Truncated {
            path,
            expected: PREFIX_LEN as u64,
            got,
        });
    }
    let version = u32::from_le_bytes(bytes[8..12].try_into().unwrap_or_default());
    if version != VERSION {
        return Err(CheckpointError::UnsupportedVersion { path, found: version });
    }
    if bytes.len() < PREFIX_LEN {
        return Err(CheckpointError::Truncated {
            path,
            expected: PREFIX_LEN as u64,
            got,
        });
    }
    let stored = u32::from_le_bytes(bytes[12..16].try_into().unwrap_or_default());
    let len = u64::from_le_bytes(bytes[16..24].try_into().unwrap_or_default());
    let expected = len.saturating_add(PREFIX_LEN as u64);
    if got < expected {
        // Reading only the header: a truncated tail does not matter yet.
        if !crc {
            return Ok(&bytes[PREFIX_LEN..]);
        }
        return Err(CheckpointError::Truncated { path, expected, got });
    }
    if got > expected {
        return Err(CheckpointError::TrailingBytes { path, expected, got });
    }
    let payload = &bytes[PREFIX_LEN..];
    if crc {
        let computed = crc32c(payload);
        if computed != stored {
            return Err(CheckpointError::Corrupt {
                path,
                stored,
                computed,
            });
        }
    }
    Ok(payload)
}

/// The payload's sections as (name, data), in file order. With `complete`, the sections must fill the
/// payload exactly; without (a header-only read of the file's first bytes), the complete ones are returned.
fn sections(payload: &[u8], complete: bool) -> Result<Vec<(&str, &[u8])>, String> {
    let mut out = Vec::new();
    let mut at = 0usize;
    while at < payload.len() {
        let take = |at: usize, n: usize| -> Option<&[u8]> { payload.get(at..at.checked_add(n)?) };
        let Some(name_len) = take(at, 4) else { break };
        let name_len = u32::from_le_bytes(name_len.try_into().unwrap_or_default()) as usize;
        let Some(name) = take(at + 4, name_len) else { break };
        let name =
            std::str::from_utf8(name).map_err(|_| format!("a section name at byte {at} is not UTF-8"))?;
        let Some(len) = take(at + 4 + name_len, 8) else {
            break;
        };
        let len = u64::from_le_bytes(len.try_into().unwrap_or_default()) as usize;
        let start = at + 12 + name_len;
        let Some(data) = take(start, len) else { break };
        out.push((name, data));
        at = start + len;
    }
    if complete && at != payload.len() {
        return Err(format!(
            "the section at payload byte {at} runs past the payload's end ({} bytes)",
            payload.len()
        ));
    }
    Ok(out)
}

/// Write `ckpt` to `path` atomically (temp file in the same directory, fsync, rename, fsync the directory).
pub fn write(path: &Path, ckpt: &Checkpoint) -> Result<(), CheckpointError> {
    let io = |action: &'static str, p: &Path| {
        let p = p.to_path_buf();
        move |source| CheckpointError::Io {
            path: p,
            action,
            source,
        }
    };
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
        _ => PathBuf::from("."),
    };
    let name = path
        .file_name()
        .map(|n| n.to_string_lossy().into_owned())
        .unwrap_or_else(|| "checkpoint".into());
    let tmp = dir.join(format!(".{name}.tmp-{}", std::process::id()));
    let bytes = encode(ckpt);
    let result = (|| {
        let mut f = std::fs::File::create(&tmp).map_err(io("create", &tmp))?;
        f.write_all(&bytes).map_err(io("write", &tmp))?;
        f.sync_all().map_err(io("fsync", &tmp))?;
        std::fs::rename(&tmp, path).map_err(io("rename into place", path))?;
        // The rename is durable once the directory entry is; a directory that cannot be opened for
        // syncing (some filesystems) still has the file, so this is best effort.
        if let Ok(d) = std::fs::File::open(&dir) {
            let _ = d.sync_all();
        }
        Ok(())
    })();
    if result.is_err() {
        let _ = std::fs::remove_file(&tmp);
    }
    result
}

/// Writes a run's checkpoints during training: `checkpoints/latest.ckpt`, at most every `every`
/// (none when `every` is `None`), and whenever the trainer is stopped early.
pub struct Saver {
    path: Option<PathBuf>,
    every: Option<std::time::Duration>,
    last: std::time::Instant,
}

impl Saver {
    /// Checkpoints into `run_dir/checkpoints/`, every `every_s` seconds (0: only when stopped).
    pub fn new(run_dir: &Path, every_s: f64) -> Saver {
        Saver {
            path: Some(run_dir.join("checkpoints").join(LATEST_NAME)),
            every: (every_s > 0.0).then(|| std::time::Duration::from_secs_f64(every_s)),
            last: std::time::Instant::now(),
        }
    }

    /// Writes nothing (tests, benchmarks, sweeps that keep only the final checkpoint).
    pub fn disabled() -> Saver {
        Saver {
            path: None,
            every: None,
            last: std::time::Instant::now(),
        }
    }

    /// Whether the periodic checkpoint is due.
    pub fn due(&self) -> bool {
        self.path.is_some() && self.every.is_some_and(|e| self.last.elapsed() >= e)
    }

    /// Writes `ckpt` (made only if there is somewhere to write it); returns the path written.
    pub fn save(
        &mut self,
        ckpt: impl FnOnce() -> Result<Checkpoint, CheckpointError>,
    ) -> Result<Option<PathBuf>, CheckpointError> {
        let Some(path) = &self.path else {
            return Ok(None);
        };
        if let Some(dir) = path.parent() {
            std::fs::create_dir_all(dir).map_err(|source| CheckpointError::Io {
                path: dir.to_path_buf(),
                action: "create",
                source,
            })?;
        }
        write(path, &ckpt().map_err(|e| e.at(path))?)?;
        self.last = std::time::Instant::now();
        Ok(Some(path.clone()))
    }
}

/// Read and check a checkpoint: magic, version, length, CRC, sections, and that its config builds the
/// network its weights belong to.
pub fn read(path: &Path) -> Result<Checkpoint, CheckpointError> {
    let bytes = std::fs::read(path).map_err(|source| CheckpointError::Io {
        path: path.to_path_buf(),
        action: "read",
        source,
    })?;
    let ckpt = decode(&bytes, path)?;
    let cfg = ckpt.config().map_err(|e| e.at(path))?;
    ckpt.check_network(&cfg).map_err(|e| e.at(path))?;
    Ok(ckpt)
}

/// What the header says, from the first bytes of the file only (no CRC check): for choosing among
/// checkpoints without reading their weights and replay buffers.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub algo: String,
    pub env: String,
    pub env_steps: u64,
    pub updates: u64,
}

pub fn read_summary(path: &Path) -> Result<Summary, CheckpointError> {
    use std::io::Read;
    let io = |action, source| CheckpointError::Io {
        path: path.to_path_buf(),
        action,
        source,
    };
    let mut f = std::fs::File::open(path).map_err(|e| io("open", e))?;
    let mut head = Vec::new();
    // The header section is small JSON; 64 KiB holds it with room for long network descriptions.
    Read::by_ref(&mut f)
        .take(64 * 1024)
        .read_to_end(&mut head)
        .map_err(|e| io("read", e))?;
    let payload = check_prefix(&head, path, false)?;
    let malformed = |reason: String| CheckpointError::Malformed {
        path: path.to_path_buf(),
        reason,
    };
    let sections = sections(payload, false).map_err(malformed)?;
    let Some(("header", header)) = sections.first().copied() else {
        return Err(malformed("the first section is not a complete `header`".into()));
    };
    let h: Header = serde_json::from_slice(header)
        .map_err(|e| malformed(format!("its header is not valid JSON: {e}")))?;
    Ok(Summary {
        algo: h.algo,
        env: h.env,
        env_steps: h.env_steps,
        updates: h.updates,
    })
}

/// The newest checkpoint of a run directory: among `run_dir/checkpoints/*.ckpt`, the one with the most
/// env steps (then updates, then the later modification time). Files whose header cannot be read are
/// passed over; if every file is unreadable, the first one's error is returned.
pub fn latest(run_dir: &Path) -> Result<PathBuf, CheckpointError> {
    let dir = run_dir.join("checkpoints");
    let entries = match std::fs::read_dir(&dir) {
        Ok(e) => e,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {
            return Err(CheckpointError::NoCheckpoint {
                dir: run_dir.to_path_buf(),
            });
        }
        Err(source) => {
            return Err(CheckpointError::Io {
                path: dir,
                action: "list",
                source,
            });
        }
    };
    let mut best: Option<((u64, u64, std::time::SystemTime), PathBuf)> = None;
    let mut first_error = None;
    for entry in entries.flatten() {
        let path = entry.path();
        let hidden = path
            .file_name()
            .is_some_and(|n| n.to_string_lossy().starts_with('.'));
        if hidden || path.extension().is_none_or(|e| e != EXTENSION) {
            continue;
        }
        match read_summary(&path) {
            Ok(s) => {
                let mtime = entry
                    .metadata()
                    .and_then(|m| m.modified())
                    .unwrap_or(std::time::UNIX_EPOCH);
                let key = (s.env_steps, s.updates, mtime);
                if best.as_ref().is_none_or(|(k, _)| key > *k) {
                    best = Some((key, path));
                }
            }
            Err(e) => {
                first_error.get_or_insert(e);
            }
        }
    }
    match (best, first_error) {
        (Some((_, p)), _) => Ok(p),
        (None, Some(e)) => Err(e),
        (None, None) => Err(CheckpointError::NoCheckpoint {
            dir: run_dir.to_path_buf(),
        }),
    }
}

/// A `.ckpt` file as it is, or a run directory's [`latest`] checkpoint.
pub fn resolve(path: &Path) -> Result<PathBuf, CheckpointError> {
    if path.is_dir() {
        latest(path)
    } else {
        Ok(path.to_path_buf())
    }
}

fn f32_bytes(xs: &[f32]) -> Vec<u8> {
    xs.iter().flat_map(|x| x.to_le_bytes()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{RngExt, SeedableRng};

    fn temp_dir(name: &str) -> PathBuf {
        let dir = std::env::temp_dir().join(format!("hive-ckpt-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("checkpoints")).unwrap();
        dir
    }

    fn cfg(sets: &[&str]) -> Config {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        config::from_str("", "test", &sets).unwrap()
    }

    /// A checkpoint with every section filled, values that differ from position to position.
    fn full(cfg: &Config) -> Checkpoint {
        let (_, n) = network_description(cfg).unwrap();
        let ramp = |k: f32| (0..n).map(|i| (i as f32 * 0.001 + k).sin()).collect::<Vec<f32>>();
        let mut c = Checkpoint::new(cfg, ramp(0.0), 12_345, 67).unwrap();
        c.adam = Some(AdamState {
            m: ramp(1.0),
            v: ramp(2.0).iter().map(|x| x * x).collect(),
            steps: 670,
        });
        c.target = Some(ramp(3.0));
        let mut stats = RunningMeanStd::new(4);
        stats.update(&[0.1, -2.0, 3.0, 0.5, 0.2, 1.0, -1.0, 0.25]);
        c.obs_norm = Some(stats);
        let mut returns = RunningMeanStd::new(1);
        returns.update(&[3.0, 4.5]);
        c.reward_norm = Some(returns);
        let mut rng = ChaCha8Rng::seed_from_u64(9);
        let _: u64 = rng.random();
        c.rngs.push(("learner".into(), rng_bytes(&rng)));
        c.replay = Some((0..=255u8).collect());
        c
    }

    #[test]
    fn round_trip_keeps_every_section() {
        let dir = temp_dir("roundtrip");
        let cfg = cfg(&[]);
        let c = full(&cfg);
        let path = dir.join("checkpoints").join(FINAL_NAME);
        write(&path, &c).unwrap();
        let back = read(&path).unwrap();
        assert_eq!(back, c);
        assert_eq!(back.config().unwrap(), cfg);
        // No temp file is left behind.
        let names: Vec<_> = std::fs::read_dir(dir.join("checkpoints"))
            .unwrap()
            .flatten()
            .collect();
        assert_eq!(names.len(), 1);
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn minimal_checkpoint_round_trips() {
        let cfg = cfg(&["algo=dqn"]);
        let (_, n) = network_description(&cfg).unwrap();
        let c = Checkpoint::new(&cfg, vec![0.5; n], 1, 0).unwrap();
        let back = decode(&encode(&c), Path::new("x")).unwrap();
        assert_eq!(back, c);
        assert!(back.network.starts_with("dqn q-network 4x1x1 [linear"));
    }

    #[test]
    fn rng_state_continues_the_same_stream() {
        let mut a = ChaCha8Rng::seed_from_u64(3);
        a.set_stream(5);
        for _ in 0..37 {
            let _: u32 = a.random();
        }
        let mut b = rng_from_bytes(&rng_bytes(&a)).unwrap();
        let xs: Vec<u64> = (0..10).map(|_| a.random()).collect();
        let ys: Vec<u64> = (0..10).map(|_| b.random()).collect();
        assert_eq!(xs, ys);
        assert!(rng_from_bytes(&[0; 10]).is_err());
    }

    fn refusal(bytes: &[u8]) -> String {
        let e = decode(bytes, Path::new("run/checkpoints/x.ckpt")).unwrap_err();
        e.to_string()
    }

    #[test]
    fn refuses_another_kind_of_file() {
        let msg = refusal(b"algo = \"ppo\"\nenv = \"CartPole-v1\"\n");
        assert!(msg.contains("is not a Hive checkpoint"), "{msg}");
        assert!(msg.contains("HIVECKPT"), "{msg}");
        assert!(refusal(b"").contains("is not a Hive checkpoint") || refusal(b"").contains("truncated"));
    }

    #[test]
    fn refuses_an_unsupported_version() {
        let mut b = encode(&full(&cfg(&[])));
        b[8..12].copy_from_slice(&7u32.to_le_bytes());
        let msg = refusal(&b);
        assert!(
            msg.contains("format version 7") && msg.contains("reads version 1"),
            "{msg}"
        );
    }

    #[test]
    fn refuses_a_truncated_file_with_both_lengths() {
        let b = encode(&full(&cfg(&[])));
        let cut = b.len() - 100;
        let msg = refusal(&b[..cut]);
        assert!(
            msg.contains(&format!("truncated: expected {} bytes, got {cut}", b.len())),
            "{msg}"
        );
        let msg = refusal(&b[..10]);
        assert!(msg.contains("truncated: expected 24 bytes, got 10"), "{msg}");
        let mut longer = b.clone();
        longer.push(0);
        assert!(refusal(&longer).contains("extra bytes"));
    }

    #[test]
    fn refuses_a_flipped_bit() {
        let mut b = encode(&full(&cfg(&[])));
        let at = b.len() / 2;
        b[at] ^= 0x10;
        let msg = refusal(&b);
        assert!(msg.contains("is corrupt") && msg.contains("CRC-32C"), "{msg}");
    }

    #[test]
    fn refuses_weights_of_another_network() {
        let dir = temp_dir("shape");
        let small = cfg(&["ppo.hidden=[16]"]);
        let c = full(&small);
        // The file's own config builds its network: it reads.
        let path = dir.join("checkpoints").join("a.ckpt");
        write(&path, &c).unwrap();
        assert!(read(&path).is_ok());
        // A config with another hidden size is refused, naming both networks.
        let msg = c.check_network(&cfg(&[])).unwrap_err().at(&path).to_string();
        assert!(msg.contains("another network"), "{msg}");
        assert!(msg.contains("linear 16") && msg.contains("linear 64"), "{msg}");
        // A file whose weights do not fit its own config is refused on read.
        let mut bad = c.clone();
        bad.config_toml = cfg(&[]).to_toml();
        write(&path, &bad).unwrap();
        let msg = read(&path).unwrap_err().to_string();
        assert!(msg.contains("another network") && msg.contains("a.ckpt"), "{msg}");
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn refuses_a_normaliser_of_another_width() {
        let mut c = full(&cfg(&[]));
        c.obs_norm = Some(RunningMeanStd::new(3));
        let msg = c.check_network(&cfg(&[])).unwrap_err().to_string();
        assert!(
            msg.contains("normaliser has 3 dimensions, the network takes 4"),
            "{msg}"
        );
    }

    #[test]
    fn latest_picks_the_most_steps() {
        let dir = temp_dir("latest");
        assert!(matches!(latest(&dir), Err(CheckpointError::NoCheckpoint { .. })));
        let cfg = cfg(&[]);
        let mut c = full(&cfg);
        for (name, steps) in [
            ("step-2000.ckpt", 2000),
            ("step-10000.ckpt", 10_000),
            ("step-9000.ckpt", 9000),
        ] {
            c.env_steps = steps;
            write(&dir.join("checkpoints").join(name), &c).unwrap();
        }
        // Not checkpoints: another extension, a temp file, a broken file.
        std::fs::write(dir.join("checkpoints").join("notes.txt"), "x").unwrap();
        std::fs::write(dir.join("checkpoints").join(".final.ckpt.tmp-1"), "x").unwrap();
        std::fs::write(dir.join("checkpoints").join("broken.ckpt"), "HIVE").unwrap();
        assert_eq!(
            latest(&dir).unwrap(),
            dir.join("checkpoints").join("step-10000.ckpt")
        );
        assert_eq!(
            resolve(&dir).unwrap(),
            dir.join("checkpoints").join("step-10000.ckpt")
        );
        assert_eq!(read_summary(&latest(&dir).unwrap()).unwrap().env_steps, 10_000);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
