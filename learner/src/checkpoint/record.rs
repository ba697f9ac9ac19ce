//! The [`Checkpoint`] record: what a run saves, how each part becomes a section and back, and the checks
//! that it belongs to the run that restores or evaluates it.

use std::path::{Path, PathBuf};

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use hive_common::config::{self, Config};
use hive_common::nn::Adam;
use hive_common::normalize::RunningMeanStd;

use super::format::{frame, sections_of};
use super::{CheckpointError, NetworkId};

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
    /// The network's one-line description ([`NetworkId::description`]).
    pub network: String,
    /// The network's spec hash ([`NetworkId::spec_hash`]); `None` in checkpoints written before
    /// checkpoints stored it, which are checked by `network` and the parameter count instead.
    pub spec_hash: Option<u64>,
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
    /// The value targets' running statistics (PPO `norm_value`); training only.
    pub value_norm: Option<RunningMeanStd>,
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
    /// The curriculum's progress (`curriculum::Progress::to_bytes`), so a resumed run goes on in its stage.
    pub curriculum: Option<Vec<u8>>,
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
    /// A checkpoint of `weights` of `network` for `cfg`, with the counters filled in; the optional
    /// parts are empty.
    pub fn new(cfg: &Config, network: &NetworkId, weights: Vec<f32>, env_steps: u64, updates: u64) -> Self {
        Checkpoint {
            algo: cfg.run.algo.clone(),
            env: cfg.run.env.clone(),
            network: network.description.clone(),
            spec_hash: Some(network.spec_hash),
            config_toml: cfg.to_toml(),
            env_steps,
            updates,
            weights,
            adam: None,
            target: None,
            obs_norm: None,
            reward_norm: None,
            value_norm: None,
            rngs: Vec::new(),
            replay: None,
            actors: Vec::new(),
            tracker: None,
            lr: None,
            curriculum: None,
        }
    }

    /// A checkpoint of the state every learner keeps: the weights of `network`, Adam and its generator
    /// (`rng.learner`), after `updates` updates and `env_steps` steps. The caller adds the rest.
    pub fn of_learner(
        cfg: &Config,
        network: &NetworkId,
        params: &[f32],
        adam: &Adam,
        rng: &ChaCha8Rng,
        env_steps: u64,
        updates: u64,
    ) -> Self {
        let mut c = Checkpoint::new(cfg, network, params.to_vec(), env_steps, updates);
        c.adam = Some(AdamState::from(adam));
        c.rngs.push(("learner".into(), rng_bytes(rng)));
        c
    }

    /// Put back what [`Checkpoint::of_learner`] saved, into a run of `algo` training `network` with
    /// these buffers; refused (with why) for another algorithm, another network, or a missing part.
    pub fn restore_learner(
        &self,
        algo: &str,
        network: &NetworkId,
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
        if !self.holds(network) {
            return Err(format!(
                "it holds another network: `{}` ({}), this run trains `{}` ({})",
                self.network,
                hash_text(self.spec_hash),
                network.description,
                hash_text(Some(network.spec_hash))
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

    /// Whether the weights belong to `network`: the same spec hash and parameter count; for a
    /// checkpoint written before checkpoints stored the hash, the same description (today's check
    /// then) and parameter count.
    fn holds(&self, network: &NetworkId) -> bool {
        let same = match self.spec_hash {
            Some(h) => h == network.spec_hash,
            None => self.network == network.description,
        };
        same && self.weights.len() == network.num_params
    }

    /// Refuse unless the weights belong to `network`, the network the config to restore or evaluate
    /// them with builds (same spec hash, or for older files same layer list, and parameter count), and
    /// a saved observation normaliser fits its input.
    pub fn check_network(&self, network: &NetworkId) -> Result<(), CheckpointError> {
        if let (Some(s), Some(width)) = (&self.obs_norm, network.obs_size)
            && s.mean.len() != width
        {
            return Err(CheckpointError::Malformed {
                path: PathBuf::new(),
                reason: format!(
                    "its observation normaliser has {} dimensions, the network takes {width}",
                    s.mean.len(),
                ),
            });
        }
        if !self.holds(network) {
            return Err(CheckpointError::NetworkMismatch {
                path: PathBuf::new(),
                checkpoint: self.network.clone(),
                checkpoint_params: self.weights.len(),
                checkpoint_hash: self.spec_hash,
                expected: network.description.clone(),
                expected_params: network.num_params,
                expected_hash: network.spec_hash,
            });
        }
        Ok(())
    }
}

/// A spec hash for messages: hex, or that the checkpoint predates them.
pub(super) fn hash_text(h: Option<u64>) -> String {
    match h {
        Some(h) => format!("spec hash {h:#018x}"),
        None => "no spec hash: written before checkpoints stored it".into(),
    }
}

/// The header section, as JSON.
#[derive(Debug, Serialize, Deserialize)]
pub(super) struct Header {
    pub(super) algo: String,
    pub(super) env: String,
    pub(super) network: String,
    /// Absent in checkpoints written before the spec hash was stored.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub(super) spec_hash: Option<u64>,
    pub(super) num_params: usize,
    pub(super) env_steps: u64,
    pub(super) updates: u64,
    pub(super) adam_steps: Option<u64>,
    pub(super) sections: Vec<String>,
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
    if let Some(s) = &ckpt.value_norm {
        sections.push(("value_norm".into(), stats_bytes(s)));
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
    if let Some(c) = &ckpt.curriculum {
        sections.push(("curriculum".into(), c.clone()));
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
        spec_hash: ckpt.spec_hash,
        num_params: ckpt.weights.len(),
        env_steps: ckpt.env_steps,
        updates: ckpt.updates,
        adam_steps: ckpt.adam.as_ref().map(|a| a.steps),
        sections: sections.iter().map(|(n, _)| n.clone()).collect(),
    };
    // Serialising a struct of strings and integers cannot fail.
    let header = serde_json::to_vec(&header).unwrap_or_default();
    frame(
        std::iter::once(("header", header.as_slice()))
            .chain(sections.iter().map(|(n, d)| (n.as_str(), d.as_slice()))),
    )
}

/// Parse a checkpoint's bytes; `path` is only for the messages.
pub fn decode(bytes: &[u8], path: &Path) -> Result<Checkpoint, CheckpointError> {
    let sections = sections_of(bytes, path, true)?;
    let malformed = |reason: String| CheckpointError::Malformed {
        path: path.to_path_buf(),
        reason,
    };
    let Some(("header", header)) = sections.first().copied() else {
        return Err(malformed("the first section is not `header`".into()));
    };
    let header: Header = serde_json::from_slice(header)
        .map_err(|e| malformed(format!("its header is not valid JSON: {e}")))?;
    let find = |name: &str| sections.iter().find(|(n, _)| *n == name).map(|(_, d)| *d);
    let n = header.num_params;
    let floats = |name: &str| -> Result<Option<Vec<f32>>, CheckpointError> {
        let Some(d) = find(name) else { return Ok(None) };
        // `num_params` comes from the file: 4 × it may not fit, and is then no section's length.
        if n.checked_mul(4) != Some(d.len()) {
            return Err(malformed(format!(
                "section `{name}` has {} bytes, expected {n} parameters × 4",
                d.len(),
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
    let value_norm = stats("value_norm")?;
    let rngs = sections
        .iter()
        .filter_map(|(name, d)| name.strip_prefix("rng.").map(|n| (n.to_string(), d.to_vec())))
        .collect();
    Ok(Checkpoint {
        algo: header.algo,
        env: header.env,
        network: header.network,
        spec_hash: header.spec_hash,
        config_toml,
        env_steps: header.env_steps,
        updates: header.updates,
        weights,
        adam,
        target,
        obs_norm,
        reward_norm,
        value_norm,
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
        curriculum: find("curriculum").map(<[u8]>::to_vec),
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

fn f32_bytes(xs: &[f32]) -> Vec<u8> {
    xs.iter().flat_map(|x| x.to_le_bytes()).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::checkpoint::test_support::{cartpole, cfg, full};
    use hive_common::nn::{Activation, Spec};
    use rand::{RngExt, SeedableRng};

    #[test]
    fn minimal_checkpoint_round_trips() {
        let cfg = cfg(&["algo=dqn"]);
        let net = NetworkId::q_network(&Spec::mlp(4, &[64], 2, Activation::Relu).unwrap());
        let c = Checkpoint::new(&cfg, &net, vec![0.5; net.num_params], 1, 0);
        let back = decode(&encode(&c), Path::new("x")).unwrap();
        assert_eq!(back, c);
        assert!(back.network.starts_with("dqn q-network 4x1x1 [linear"));
        assert_eq!(back.spec_hash, Some(net.spec_hash));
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

    #[test]
    fn refuses_weights_of_another_network() {
        let c = full(&cfg(&["ppo.hidden=[16]"]), &cartpole(&[16], Activation::Tanh));
        assert!(c.check_network(&cartpole(&[16], Activation::Tanh)).is_ok());
        // Another hidden size is refused, naming both networks and both hashes.
        let other = cartpole(&[64, 64], Activation::Tanh);
        let msg = c
            .check_network(&other)
            .unwrap_err()
            .at(Path::new("a.ckpt"))
            .to_string();
        assert!(msg.contains("another network") && msg.contains("a.ckpt"), "{msg}");
        assert!(msg.contains("linear 16") && msg.contains("linear 64"), "{msg}");
        assert!(
            msg.contains(&format!("spec hash {:#018x}", c.spec_hash.unwrap()))
                && msg.contains(&format!("spec hash {:#018x}", other.spec_hash)),
            "{msg}"
        );
    }

    #[test]
    fn refuses_another_network_with_as_many_parameters_by_its_hash() {
        let (tanh, relu) = (
            cartpole(&[16], Activation::Tanh),
            cartpole(&[16], Activation::Relu),
        );
        assert_eq!(tanh.num_params, relu.num_params);
        let c = full(&cfg(&[]), &tanh);
        let msg = c.check_network(&relu).unwrap_err().to_string();
        assert!(msg.contains("another network") && msg.contains("relu"), "{msg}");
        // A restore refuses it too, before touching the run's buffers.
        let mut params = vec![0.0; relu.num_params];
        let mut adam = Adam::new(relu.num_params, 1e-5);
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let msg = c
            .restore_learner("ppo", &relu, &mut params, &mut adam, &mut rng)
            .unwrap_err();
        assert!(
            msg.contains("another network") && msg.contains("spec hash 0x"),
            "{msg}"
        );
        assert!(params.iter().all(|&x| x == 0.0));
        assert!(
            c.restore_learner("ppo", &tanh, &mut params, &mut adam, &mut rng)
                .is_ok()
        );
        assert_eq!(params, c.weights);
    }

    #[test]
    fn a_checkpoint_without_a_spec_hash_is_checked_by_its_layer_list() {
        // What checkpoints written before the hash look like: no `spec_hash` in the header.
        let tanh = cartpole(&[16], Activation::Tanh);
        let mut c = full(&cfg(&[]), &tanh);
        c.spec_hash = None;
        let bytes = encode(&c);
        let header = String::from_utf8_lossy(&bytes[..400]).into_owned();
        assert!(!header.contains("spec_hash"), "{header}");
        let back = decode(&bytes, Path::new("old.ckpt")).unwrap();
        assert_eq!(back.spec_hash, None);
        assert!(back.check_network(&tanh).is_ok());
        let msg = back
            .check_network(&cartpole(&[16], Activation::Relu))
            .unwrap_err()
            .to_string();
        assert!(
            msg.contains("another network") && msg.contains("written before"),
            "{msg}"
        );
    }

    #[test]
    fn refuses_a_normaliser_of_another_width() {
        let net = cartpole(&[64, 64], Activation::Tanh);
        let mut c = full(&cfg(&[]), &net);
        c.obs_norm = Some(RunningMeanStd::new(3));
        let msg = c.check_network(&net).unwrap_err().to_string();
        assert!(
            msg.contains("normaliser has 3 dimensions, the network takes 4"),
            "{msg}"
        );
    }
}
