//! Recorded episodes: `hive eval --record FILE` and `hive play --record FILE` write them, `hive eval
//! --replay FILE` plays them again.
//!
//! A recording holds the actions of every episode and what decides what they do: the env id, the
//! resolved config that built the env (its options, the FPS frame skip among them; [`Recording::frame_skip`]
//! repeats it to be read at a glance) and the seed of the first reset (later episodes go on with the
//! env's generator, as evaluation does). Each episode also keeps its return and a fingerprint of the
//! env's final state ([`Env::save_state`]), so a replay checks that it ended exactly where the
//! recording did, not only that it ran.
//!
//! The file is JSON (f64 returns and f32 actions round-trip exactly), tagged with [`FORMAT`] and
//! [`VERSION`]; reading it checks every field against the env, so a wrong or damaged file is refused
//! with what is wrong (a [`RecordingError`]), before anything is stepped.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use hive_common::config::{self, Config};
use hive_common::env::{Action, Env, Space, registry};
use hive_common::eval::{EvalResult, EvalStep};

/// What the file says it is.
pub const FORMAT: &str = "hive-episodes";
/// The layout version this build writes and reads.
pub const VERSION: u32 = 1;
/// Larger files are refused before they are read (a recording of a million steps is ~10 MB).
const MAX_BYTES: u64 = 1 << 30;

/// Episodes as recorded.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Recording {
    pub format: String,
    pub version: u32,
    /// The registered env id.
    pub env: String,
    /// The resolved config (TOML, every key) whose final env parameters built the env.
    pub config: String,
    /// The FPS levels' action repeat (`fps.frame_skip` of `config`); `None` for other envs.
    pub frame_skip: Option<u32>,
    /// The seed of the first episode's reset.
    pub seed: u64,
    pub episodes: Vec<Episode>,
}

/// One episode: its actions, and what it came to.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Episode {
    pub actions: Actions,
    #[serde(rename = "return")]
    pub ret: f64,
    /// FNV-1a (64 bits) of the env's saved state after the last step.
    pub final_state: u64,
}

/// The actions of one episode, as the env's action space takes them.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Actions {
    Discrete(Vec<usize>),
    Continuous(Vec<Vec<f32>>),
}

impl Actions {
    pub fn len(&self) -> usize {
        match self {
            Actions::Discrete(a) => a.len(),
            Actions::Continuous(a) => a.len(),
        }
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    fn get(&self, i: usize) -> Option<Action<'_>> {
        match self {
            Actions::Discrete(a) => a.get(i).map(|&a| Action::Discrete(a)),
            Actions::Continuous(a) => a.get(i).map(|a| Action::Continuous(a)),
        }
    }
}

/// Why a recording could not be written, read or replayed.
#[derive(Debug)]
pub enum RecordingError {
    Io {
        path: PathBuf,
        error: String,
    },
    /// Not a recording, or damaged: what the JSON reader or a check said.
    Invalid {
        path: PathBuf,
        message: String,
    },
    /// The replay did not do what the recording says it did (another build of the env, or a file
    /// edited by hand).
    Diverged {
        episode: usize,
        message: String,
    },
}

impl std::fmt::Display for RecordingError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RecordingError::Io { path, error } => write!(f, "{}: {error}", path.display()),
            RecordingError::Invalid { path, message } => {
                write!(
                    f,
                    "{}: not a usable {FORMAT} recording: {message}",
                    path.display()
                )
            }
            RecordingError::Diverged { episode, message } => write!(
                f,
                "the replay diverged from the recording in episode {}: {message}",
                episode + 1
            ),
        }
    }
}

impl std::error::Error for RecordingError {}

/// FNV-1a over the env's saved state: equal states, equal fingerprints.
pub fn state_fingerprint(env: &dyn Env) -> u64 {
    let mut bytes = Vec::new();
    env.save_state(&mut bytes);
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0000_0100_0000_01b3)
    })
}

/// The env a recording (or a run about to be recorded) steps: `env` built from `cfg`'s final env
/// parameters (the last curriculum stage's, as evaluation uses).
pub fn make_env(env: &str, cfg: &Config) -> Result<Box<dyn Env>, String> {
    registry::make(env, &cfg.final_env_params()).map_err(|e| e.to_string())
}

/// Builds a [`Recording`] from the steps an evaluation (or `hive play`) shows its observer.
pub struct ActionRecorder {
    recording: Recording,
    /// The config's `fps.frame_skip`, recorded if the env turns out to be an FPS level.
    frame_skip: u32,
    /// The last episode has ended.
    sealed: bool,
    /// The first step that could not be recorded (an action space recordings do not hold).
    error: Option<String>,
}

impl ActionRecorder {
    /// For episodes of `env`, built from `cfg`, the first reset seeded with `seed`.
    pub fn new(env: &str, cfg: &Config, seed: u64) -> ActionRecorder {
        ActionRecorder {
            frame_skip: cfg.fps.frame_skip,
            sealed: true,
            recording: Recording {
                format: FORMAT.into(),
                version: VERSION,
                env: env.into(),
                config: cfg.to_toml(),
                frame_skip: None,
                seed,
                episodes: Vec::new(),
            },
            error: None,
        }
    }

    /// Note `step`: a reset opens an episode, an action is appended, the end seals the episode.
    pub fn observe(&mut self, step: &EvalStep<'_>) {
        let episodes = &mut self.recording.episodes;
        if step.step == 0 {
            self.recording.frame_skip = step.env.as_game().map(|_| self.frame_skip);
            let actions = match step.env.action_space() {
                Space::Box { .. } => Actions::Continuous(Vec::new()),
                _ => Actions::Discrete(Vec::new()),
            };
            episodes.push(Episode {
                actions,
                ret: 0.0,
                final_state: 0,
            });
            self.sealed = false;
        }
        let Some(ep) = episodes.last_mut() else {
            return;
        };
        match (&mut ep.actions, step.action) {
            (_, None) => {}
            (Actions::Discrete(a), Some(Action::Discrete(x))) => a.push(x),
            (Actions::Continuous(a), Some(Action::Continuous(x))) => a.push(x.to_vec()),
            (_, Some(other)) => {
                self.error
                    .get_or_insert_with(|| format!("{other:?} cannot be recorded"));
            }
        }
        if step.done {
            ep.ret = step.episode_return;
            ep.final_state = state_fingerprint(step.env);
            self.sealed = true;
        }
    }

    /// Forget the last episode if it has not ended (`hive play`'s window closed during it): a
    /// replay could not check where it ends.
    pub fn drop_unfinished(&mut self) {
        if !self.sealed {
            self.recording.episodes.pop();
            self.sealed = true;
        }
    }

    /// The recording of the episodes seen, written to `path`.
    pub fn write(&self, path: &Path) -> Result<(), RecordingError> {
        if let Some(message) = &self.error {
            return Err(RecordingError::Invalid {
                path: path.into(),
                message: message.clone(),
            });
        }
        let io = |e: std::io::Error| RecordingError::Io {
            path: path.into(),
            error: e.to_string(),
        };
        let text = serde_json::to_string(&self.recording).map_err(|e| RecordingError::Io {
            path: path.into(),
            error: e.to_string(),
        })?;
        std::fs::write(path, text + "\n").map_err(io)
    }

    pub fn recording(&self) -> &Recording {
        &self.recording
    }
}

/// Read and check the recording at `path` (see [`Recording::check`]).
pub fn read(path: &Path) -> Result<Recording, RecordingError> {
    let io = |e: std::io::Error| RecordingError::Io {
        path: path.into(),
        error: e.to_string(),
    };
    let invalid = |message: String| RecordingError::Invalid {
        path: path.into(),
        message,
    };
    let size = std::fs::metadata(path).map_err(io)?.len();
    if size > MAX_BYTES {
        return Err(invalid(format!(
            "{size} bytes, more than the {MAX_BYTES} a recording may have"
        )));
    }
    let text = std::fs::read_to_string(path).map_err(io)?;
    // The tag first, so another file (or a newer version) is named as such, not as a missing field.
    let tag: serde_json::Value = serde_json::from_str(&text).map_err(|e| invalid(e.to_string()))?;
    if tag.get("format").and_then(|f| f.as_str()) != Some(FORMAT) {
        return Err(invalid(format!("its \"format\" is not \"{FORMAT}\"")));
    }
    match tag.get("version").and_then(|v| v.as_u64()) {
        Some(v) if v == u64::from(VERSION) => {}
        Some(v) => {
            return Err(invalid(format!(
                "version {v}; this build reads version {VERSION}"
            )));
        }
        None => return Err(invalid("it has no \"version\" number".into())),
    }
    // From the text again (not the value): serde's message then says where in the file.
    let rec: Recording = serde_json::from_str(&text).map_err(|e| invalid(e.to_string()))?;
    rec.check().map_err(invalid)?;
    Ok(rec)
}

impl Recording {
    /// The config and the env it builds, after checking that every field fits them: a known env,
    /// a config that parses, the frame skip it has, at least one episode, each with at least one
    /// action, every action one the env's action space holds.
    pub fn check(&self) -> Result<(Config, Box<dyn Env>), String> {
        let cfg = config::from_str(&self.config, "its \"config\"", &[]).map_err(|e| e.to_string())?;
        let env = make_env(&self.env, &cfg)?;
        let fps = env.as_game().is_some();
        let frame_skip = fps.then_some(cfg.fps.frame_skip);
        if self.frame_skip != frame_skip {
            return Err(format!(
                "\"frame_skip\" is {:?} but its config gives {frame_skip:?}",
                self.frame_skip
            ));
        }
        if self.episodes.is_empty() {
            return Err("it has no episodes".into());
        }
        let space = env.action_space();
        for (i, ep) in self.episodes.iter().enumerate() {
            let at = |step: usize, what: String| format!("episode {} step {}: {what}", i + 1, step + 1);
            if ep.actions.is_empty() {
                return Err(format!("episode {} has no actions", i + 1));
            }
            if !ep.ret.is_finite() {
                return Err(format!("episode {}: its return is not finite", i + 1));
            }
            match (&ep.actions, &space) {
                (Actions::Discrete(a), Space::Discrete(n)) => {
                    if let Some(s) = a.iter().position(|&x| x >= *n) {
                        return Err(at(s, format!("action {} is not below {n}", a[s])));
                    }
                }
                (Actions::Continuous(a), Space::Box { low, .. }) => {
                    for (s, x) in a.iter().enumerate() {
                        if x.len() != low.len() {
                            return Err(at(
                                s,
                                format!("{} numbers, the action has {}", x.len(), low.len()),
                            ));
                        }
                        if x.iter().any(|v| !v.is_finite()) {
                            return Err(at(s, "an action that is not finite".into()));
                        }
                    }
                }
                (a, s) => {
                    let kind = match a {
                        Actions::Discrete(_) => "discrete",
                        Actions::Continuous(_) => "continuous",
                    };
                    return Err(format!(
                        "episode {} has {kind} actions; {} takes {s}",
                        i + 1,
                        self.env
                    ));
                }
            }
        }
        Ok((cfg, env))
    }
}

/// Play `rec` (read from `from`, which errors name) again, every step shown to `observer` (as
/// evaluation shows its steps), and check that each episode ends at its last action with the
/// recorded return and final state.
pub fn replay(
    rec: &Recording,
    from: &Path,
    observer: &mut dyn FnMut(&EvalStep<'_>),
) -> Result<EvalResult, RecordingError> {
    let (_, mut env) = rec.check().map_err(|message| RecordingError::Invalid {
        path: from.into(),
        message,
    })?;
    let mut obs = vec![0.0f32; env.observation_space().flat_len()];
    let mut result = EvalResult {
        returns: Vec::new(),
        lengths: Vec::new(),
    };
    for (ep, recorded) in rec.episodes.iter().enumerate() {
        let diverged = |message: String| RecordingError::Diverged { episode: ep, message };
        env.reset((ep == 0).then_some(rec.seed), &mut obs);
        observer(&EvalStep {
            env: &*env,
            episode: ep,
            step: 0,
            obs: &obs,
            action: None,
            reward: 0.0,
            episode_return: 0.0,
            done: false,
        });
        let (n, mut ret) = (recorded.actions.len(), 0.0);
        for i in 0..n {
            let Some(action) = recorded.actions.get(i) else {
                break;
            };
            let step = env.step(action, &mut obs);
            ret += step.reward;
            let done = step.terminated || step.truncated;
            observer(&EvalStep {
                env: &*env,
                episode: ep,
                step: i + 1,
                obs: &obs,
                action: Some(action),
                reward: step.reward,
                episode_return: ret,
                done,
            });
            if done != (i + 1 == n) {
                return Err(diverged(match done {
                    true => format!("it ended after {} steps; the recording has {n}", i + 1),
                    false => format!("it goes on after the recording's {n} steps"),
                }));
            }
        }
        if ret.to_bits() != recorded.ret.to_bits() {
            return Err(diverged(format!("return {ret}, recorded {}", recorded.ret)));
        }
        if state_fingerprint(&*env) != recorded.final_state {
            return Err(diverged("the final state differs from the recorded one".into()));
        }
        result.returns.push(ret);
        result.lengths.push(n);
    }
    Ok(result)
}
