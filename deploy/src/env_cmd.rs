//! `hive env list` and `hive env trace`: look at the environments, and print a step-by-step trace
//! that can be diffed against Gymnasium (`tests/fixtures/trace_vs_gym.py` does exactly that).
//! `hive env bench` ([`crate::env_bench`]) and `hive env render` ([`crate::env_render`]) measure and
//! show one env.
//!
//! Trace format: one JSON object per line, first the reset `{"t":0,"obs":[...]}`, then per step
//! `{"t":1,"action":...,"obs":[...],"reward":...,"terminated":false,"truncated":false}`. Floats are
//! printed in the shortest form that parses back to the same `f32` (observations, actions) or `f64`
//! (rewards); a non-finite value prints as `null`. The env is not reset after an episode ends: the
//! trace follows the actions given, as a plain Gymnasium loop would.

use std::fmt::Write as _;
use std::io::{self, Write};

use clap::Subcommand;
use hive_common::config::Config;
use hive_common::env::{Action, Space, UnknownEnv, make, registry};

/// `hive env ...`
#[derive(Debug, Subcommand)]
pub enum EnvCommand {
    /// List the environments with their observation and action spaces.
    List,
    /// Reset ENV with a seed, apply the actions, print one JSON line per step.
    Trace {
        /// Environment id, e.g. CartPole-v1 (see `hive env list`).
        env: String,
        /// Seed for `reset(seed=S)`, as in Gymnasium.
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Comma-separated actions: indices for discrete envs (`1,0,1`), numbers for continuous ones
        /// (`0.5,-1.25`; an env with an N-dimensional action takes N numbers per step).
        #[arg(long, default_value = "", allow_hyphen_values = true)]
        actions: String,
    },
    /// Step ENV with random actions on one core for a while; print steps (and, for pixel envs,
    /// rendered frames) per second.
    Bench {
        /// Environment id (see `hive env list`).
        env: String,
        /// Seconds to step.
        #[arg(long, default_value_t = 3.0)]
        seconds: f64,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Config overrides for the env's section, e.g. `--set fps.frame_skip=4` (repeatable).
        #[arg(long = "set")]
        sets: Vec<String>,
        /// Print one JSON line (`env`, `steps_per_s`, `frames_per_s` for pixel envs).
        #[arg(long)]
        json: bool,
    },
    /// Write what a person sees of an FPS level after reset(seed) (and --steps scripted steps) as a PNG.
    Render {
        /// An FPS level id, e.g. Fps-DeadlyCorridor-v0.
        env: String,
        #[arg(long, default_value_t = 0)]
        seed: u64,
        /// Steps of the level's scripted policy before the picture.
        #[arg(long, default_value_t = 0)]
        steps: usize,
        /// Config overrides, e.g. `--set fps.difficulty=easy` (repeatable).
        #[arg(long = "set")]
        sets: Vec<String>,
        /// The PNG to write.
        #[arg(long, default_value = "frame.png")]
        out: std::path::PathBuf,
    },
}

/// What can go wrong in `hive env`.
#[derive(Debug)]
pub enum EnvCmdError {
    UnknownEnv(UnknownEnv),
    /// Action number `index` (0-based) in `--actions` is not valid for the env's action space.
    BadAction {
        index: usize,
        text: String,
        expected: String,
    },
    Io(io::Error),
    /// `bench` or `render` could not build or draw the env (the message says why).
    Failed(String),
}

impl std::fmt::Display for EnvCmdError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            EnvCmdError::UnknownEnv(e) => write!(f, "{e}"),
            EnvCmdError::BadAction {
                index,
                text,
                expected,
            } => {
                write!(
                    f,
                    "--actions: item {} (`{text}`) is not a valid action: expected {expected}",
                    index + 1
                )
            }
            EnvCmdError::Io(e) => write!(f, "writing the output: {e}"),
            EnvCmdError::Failed(message) => write!(f, "{message}"),
        }
    }
}

impl std::error::Error for EnvCmdError {}

impl From<io::Error> for EnvCmdError {
    fn from(e: io::Error) -> Self {
        EnvCmdError::Io(e)
    }
}

/// Run one `hive env` sub-command, writing to stdout.
pub fn run(cmd: &EnvCommand) -> Result<(), EnvCmdError> {
    let stdout = io::stdout();
    let mut out = io::BufWriter::new(stdout.lock());
    match cmd {
        EnvCommand::List => list(&mut out)?,
        EnvCommand::Trace { env, seed, actions } => trace(env, *seed, actions, &mut out)?,
        EnvCommand::Bench {
            env,
            seconds,
            seed,
            sets,
            json,
        } => {
            let b = crate::env_bench::bench(env, *seconds, *seed, sets).map_err(EnvCmdError::Failed)?;
            if *json {
                writeln!(out, "{}", b.json())?;
            } else {
                let frames = if b.pixels {
                    " (one rendered frame each)"
                } else {
                    ""
                };
                writeln!(
                    out,
                    "{}: {:.0} steps/s{frames}, {} steps and {} episodes in {:.2} s on one core",
                    b.env,
                    b.steps_per_s(),
                    b.steps,
                    b.episodes,
                    b.seconds
                )?;
            }
        }
        EnvCommand::Render {
            env,
            seed,
            steps,
            sets,
            out: path,
        } => {
            crate::env_render::render(env, *seed, *steps, sets, path).map_err(EnvCmdError::Failed)?;
            writeln!(out, "wrote {}", path.display())?;
        }
    }
    out.flush()?;
    Ok(())
}

/// Per registered environment: its id and summary, observation and action spaces with their kinds, time
/// limit and reward threshold (the spaces of the default config's env, e.g. the default `[drone]` world).
pub fn list(out: &mut impl Write) -> io::Result<()> {
    let cfg = Config::defaults();
    for entry in registry::ENTRIES {
        let env = registry::make(entry.id, &cfg.env_params()).map_err(io::Error::other)?;
        let threshold = env
            .reward_threshold()
            .map_or("none".to_string(), |t| t.to_string());
        let limit = env
            .max_episode_steps()
            .map_or("none".to_string(), |t| t.to_string());
        writeln!(out, "{}: {}", entry.id, entry.summary)?;
        writeln!(
            out,
            "  observation: {} ({})",
            env.observation_space(),
            entry.observation
        )?;
        writeln!(out, "  action:      {} ({})", env.action_space(), entry.action)?;
        writeln!(out, "  max_episode_steps: {limit}, reward_threshold: {threshold}")?;
    }
    Ok(())
}

/// An action parsed from the command line.
#[derive(Debug, Clone, PartialEq)]
pub enum ParsedAction {
    Discrete(usize),
    Continuous(Vec<f32>),
}

/// Parse `--actions` for an env with `space`.
pub fn parse_actions(space: &Space, text: &str) -> Result<Vec<ParsedAction>, EnvCmdError> {
    let items: Vec<&str> = text.split(',').map(str::trim).filter(|s| !s.is_empty()).collect();
    match space {
        Space::Discrete(n) => items
            .iter()
            .enumerate()
            .map(|(index, s)| match s.parse::<usize>() {
                Ok(a) if a < *n => Ok(ParsedAction::Discrete(a)),
                _ => Err(EnvCmdError::BadAction {
                    index,
                    text: s.to_string(),
                    expected: format!("an integer in 0..{n} for {space}"),
                }),
            })
            .collect(),
        Space::Box { .. } => {
            let dim = space.flat_len();
            let mut values = Vec::with_capacity(items.len());
            for (index, s) in items.iter().enumerate() {
                match s.parse::<f32>() {
                    Ok(v) if v.is_finite() => values.push(v),
                    _ => {
                        return Err(EnvCmdError::BadAction {
                            index,
                            text: s.to_string(),
                            expected: format!("a finite number for {space}"),
                        });
                    }
                }
            }
            if values.len() % dim != 0 {
                return Err(EnvCmdError::BadAction {
                    index: values.len(),
                    text: String::new(),
                    expected: format!("a multiple of {dim} numbers ({dim} per step) for {space}"),
                });
            }
            Ok(values
                .chunks(dim)
                .map(|c| ParsedAction::Continuous(c.to_vec()))
                .collect())
        }
        Space::MultiDiscrete(_) => Err(EnvCmdError::BadAction {
            index: 0,
            text: text.to_string(),
            expected: format!("{space}, which `hive env trace` does not parse yet"),
        }),
    }
}

/// A float as a JSON number that parses back to the same `f32`/`f64` (`null` if not finite).
fn push_num(s: &mut String, v: impl std::fmt::Display, finite: bool) {
    if finite {
        let _ = write!(s, "{v}");
    } else {
        s.push_str("null");
    }
}

fn push_f32s(s: &mut String, v: &[f32]) {
    s.push('[');
    for (i, x) in v.iter().enumerate() {
        if i > 0 {
            s.push(',');
        }
        push_num(s, x, x.is_finite());
    }
    s.push(']');
}

/// Reset `id` with `seed`, step through `actions`, print the JSON lines.
pub fn trace(id: &str, seed: u64, actions: &str, out: &mut impl Write) -> Result<(), EnvCmdError> {
    let mut env = make(id).map_err(EnvCmdError::UnknownEnv)?;
    let actions = parse_actions(&env.action_space(), actions)?;
    let mut obs = vec![0.0f32; env.observation_space().flat_len()];
    env.reset(Some(seed), &mut obs);
    let mut line = String::from("{\"t\":0,\"obs\":");
    push_f32s(&mut line, &obs);
    line.push('}');
    writeln!(out, "{line}")?;
    for (t, a) in actions.iter().enumerate() {
        line.clear();
        let _ = write!(line, "{{\"t\":{},\"action\":", t + 1);
        let step = match a {
            ParsedAction::Discrete(a) => {
                let _ = write!(line, "{a}");
                env.step(Action::Discrete(*a), &mut obs)
            }
            ParsedAction::Continuous(v) => {
                if let [x] = v[..] {
                    push_num(&mut line, x, true);
                } else {
                    push_f32s(&mut line, v);
                }
                env.step(Action::Continuous(v), &mut obs)
            }
        };
        line.push_str(",\"obs\":");
        push_f32s(&mut line, &obs);
        line.push_str(",\"reward\":");
        push_num(&mut line, step.reward, step.reward.is_finite());
        let _ = write!(
            line,
            ",\"terminated\":{},\"truncated\":{}}}",
            step.terminated, step.truncated
        );
        writeln!(out, "{line}")?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn trace_text(id: &str, seed: u64, actions: &str) -> Result<String, EnvCmdError> {
        let mut out = Vec::new();
        trace(id, seed, actions, &mut out)?;
        Ok(String::from_utf8(out).unwrap())
    }

    #[test]
    fn trace_lines_are_json_with_exact_floats() {
        let text = trace_text("Pendulum-v1", 3, "0.5,-1.25,3").unwrap();
        let lines: Vec<serde_json::Value> = text.lines().map(|l| serde_json::from_str(l).unwrap()).collect();
        assert_eq!(lines.len(), 4);
        assert_eq!(lines[0]["t"], 0);
        assert_eq!(lines[2]["action"].as_f64(), Some(-1.25));
        // The printed obs parse back to the env's own f32 values.
        let mut env = make("Pendulum-v1").unwrap();
        let mut obs = [0.0f32; 3];
        env.reset(Some(3), &mut obs);
        let printed: Vec<f32> = lines[0]["obs"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| {
                v.as_str()
                    .map_or_else(|| v.to_string(), String::from)
                    .parse()
                    .unwrap()
            })
            .collect();
        assert_eq!(printed, obs);
        let r = env.step(Action::Continuous(&[0.5]), &mut obs).reward;
        assert_eq!(lines[1]["reward"].to_string().parse::<f64>().unwrap(), r);
        assert_eq!(lines[3]["terminated"], false);
    }

    #[test]
    fn bad_inputs_are_errors_naming_the_fix() {
        let e = trace_text("CartPole-v9", 0, "").unwrap_err();
        assert!(e.to_string().contains("CartPole-v1"), "{e}");
        let e = trace_text("CartPole-v1", 0, "1,2").unwrap_err();
        assert!(matches!(e, EnvCmdError::BadAction { index: 1, .. }), "{e}");
        assert!(e.to_string().contains("0..2"), "{e}");
        assert!(trace_text("Pendulum-v1", 0, "0.5,abc").is_err());
        assert!(trace_text("Acrobot-v1", 0, "0.5").is_err());
    }

    #[test]
    fn list_names_every_env_and_its_spaces() {
        let mut out = Vec::new();
        list(&mut out).unwrap();
        let text = String::from_utf8(out).unwrap();
        for id in registry::ids() {
            assert!(text.contains(id), "{text}");
        }
        assert!(
            text.contains("Discrete(3)") && text.contains("Box(-2, 2, [1], float32)"),
            "{text}"
        );
    }
}
