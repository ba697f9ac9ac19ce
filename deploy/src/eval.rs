//! `hive eval`: load a checkpoint, rebuild its network from the config stored in it, run evaluation
//! episodes and print one JSON summary line; with `--render DIR`, draw the episodes as PNG frames and
//! an animated GIF each.
//!
//! With `--env ID --policy random|scripted` it plays a policy that needs no checkpoint
//! ([`crate::eval_policy`]) and prints the same line (with `policy` named and no checkpoint).
//!
//! With `--record FILE` it also writes the episodes' actions (and what decides what they do:
//! [`crate::recording`]); `hive eval --replay FILE` plays such a file again, checks it ends as
//! recorded, and prints the same line (and draws it with `--render`).
//!
//! On an FPS level the line also has `kills` and `ammo_used` (means per episode) and, in Deadly
//! Corridor, `flag_reached` (the rate).
//!
//! With no options it repeats the training run's final evaluation: the same greedy policy, the same
//! number of episodes and the same env seed (`seed + 100000`), so the returns are identical to the
//! ones in the run's `summary.json`.

use std::path::{Path, PathBuf};

use hive_common::config::{self, Config};
use hive_common::env::fps::render::View;
use hive_common::env::scene::{self, Scene};
use hive_common::env::{Action, Env, UnknownEnv, registry};
use hive_common::eval::{EvalResult, EvalStep};
use hive_learner::eval::{EvalOptions, Loaded, evaluate_checkpoint, load_checkpoint};

use crate::eval_policy::{self, BuiltinPolicy, Counters};
use crate::progress::Progress;
use crate::recording::{self, ActionRecorder};
use crate::render::{Frame, GifWriter, rasterize, write_png};

/// Evaluate a saved policy, and watch it.
#[derive(clap::Args, Debug, Clone, Default)]
#[command(after_help = "Examples:
  hive eval runs/cartpole-ppo-20261215-051000          # the run's final evaluation, again
  hive eval runs/cartpole-ppo-20261215-051000/checkpoints/final.ckpt --episodes 100 --stochastic
  hive eval runs/cartpole-ppo-20261215-051000 --episodes 1 --render frames/   # frames/episode-1.gif
  hive eval --env Fps-Basic-v0 --policy scripted --episodes 20 --seed 1
  hive eval --env Fps-DeadlyCorridor-v0 --policy random --episodes 20 --set fps.difficulty=easy
  hive eval runs/fps-basic-fast-20261218-051000 --episodes 1 --record basic.json
  hive eval --replay basic.json --render frames/        # frames/episode-1.gif")]
pub struct EvalArgs {
    /// A run directory (its newest checkpoint is used) or a checkpoint file.
    #[arg(
        value_name = "RUN_DIR|CHECKPOINT",
        required_unless_present_any = ["env", "replay"],
        conflicts_with_all = ["env", "replay"]
    )]
    pub target: Option<PathBuf>,
    /// Play --policy on this env instead of a checkpoint's policy.
    #[arg(long, value_name = "ID", requires = "policy", conflicts_with = "replay")]
    pub env: Option<String>,
    /// With --env: uniform random actions (every env), or the level's scripted policy (the FPS levels).
    #[arg(long, value_enum, requires = "env")]
    pub policy: Option<BuiltinPolicy>,
    /// With --env: config overrides for the env's section, e.g. `--set fps.difficulty=easy` (repeatable).
    #[arg(long = "set", value_name = "KEY=VALUE", requires = "env")]
    pub sets: Vec<String>,
    /// Episodes to run [default: the run's eval_episodes; with --env, the default config's].
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Greedy actions (argmax, or the Gaussian mean): the default, as in training's final evaluation.
    #[arg(long, conflicts_with = "stochastic")]
    pub deterministic: bool,
    /// Sample actions from the policy (PPO), or act ε-greedily with dqn.exploration_final_eps (DQN).
    #[arg(long)]
    pub stochastic: bool,
    /// Seed of the evaluation env (and of the action sampler) [default: the run's seed + 100000,
    /// the episodes of its final evaluation; with --env, the default config's seed + 100000].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Draw the episodes into DIR: episode-<k>/frame-<nnnn>.png and episode-<k>.gif.
    #[arg(long, value_name = "DIR")]
    pub render: Option<PathBuf>,
    /// How many episodes, from the first, --render draws.
    #[arg(long, value_name = "K", default_value_t = 1)]
    pub render_episodes: usize,
    /// Write the episodes' actions (with the env, its config and the seed) to FILE, for --replay.
    #[arg(long, value_name = "FILE", conflicts_with = "replay")]
    pub record: Option<PathBuf>,
    /// Play the episodes recorded in FILE (by --record or `hive play --record`) again, checking that
    /// each ends with the recorded return and final state (the file says the env, seed and episodes).
    #[arg(long, value_name = "FILE", conflicts_with_all = ["episodes", "seed", "stochastic"])]
    pub replay: Option<PathBuf>,
    /// Print only the JSON line.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Draws episodes as they are evaluated; the first error stops the drawing and is reported at the end.
struct Recorder {
    /// An FPS level's copy, put into each step's state to draw the person's view (320x200 RGB),
    /// and the GIF's frames per second (35 tics a second, as ViZDoom's, over the frame skip).
    person: Option<(Box<dyn Env>, u32)>,
    dir: PathBuf,
    episodes: usize,
    gif: Option<GifWriter>,
    frames: usize,
    error: Option<String>,
}

impl Recorder {
    fn observe(&mut self, step: &EvalStep<'_>) {
        if self.error.is_some() || step.episode >= self.episodes {
            return;
        }
        if let Err(e) = self.draw(step) {
            self.error = Some(e);
        }
    }

    fn draw(&mut self, step: &EvalStep<'_>) -> Result<(), String> {
        let (frame, fps) = match &mut self.person {
            Some((level, fps)) => (person_view(&mut **level, step.env)?, *fps),
            None => {
                let Some(scene) = scene_of(step) else {
                    return Err(format!("{} stopped drawing itself mid-episode", step.env.id()));
                };
                let text = format!(
                    "{}   episode {}   step {}   return {:.2}\n{}",
                    step.env.id(),
                    step.episode + 1,
                    step.step,
                    step.episode_return,
                    scene.caption
                );
                (rasterize(&scene, &text)?, scene.fps)
            }
        };
        let ep_dir = self.dir.join(format!("episode-{}", step.episode + 1));
        if step.step == 0 {
            std::fs::create_dir_all(&ep_dir)
                .map_err(|e| format!("cannot create {}: {e}", ep_dir.display()))?;
            let gif = self.dir.join(format!("episode-{}.gif", step.episode + 1));
            self.gif = Some(GifWriter::create(&gif, frame.width, frame.height, fps)?);
        }
        write_png(&ep_dir.join(format!("frame-{:04}.png", step.step)), &frame)?;
        if let Some(gif) = &mut self.gif {
            gif.add(&frame)?;
        }
        self.frames += 1;
        if step.done {
            // Dropping the encoder writes the GIF trailer.
            self.gif = None;
        }
        Ok(())
    }
}

/// What a person sees of the FPS level `env` is in, drawn by `level` (a copy of it) put into its state.
fn person_view(level: &mut dyn Env, env: &dyn Env) -> Result<Frame, String> {
    let mut state = Vec::new();
    env.save_state(&mut state);
    level.load_state(&state).map_err(|e| e.to_string())?;
    let (width, height) = View::PERSON;
    let mut rgb = vec![0u8; width * height * 3];
    if let Some(g) = level.as_game_mut() {
        g.person_view(&mut rgb);
    }
    Ok(Frame {
        width: width as u32,
        height: height as u32,
        rgb,
    })
}

/// The env's own scene, or one drawn from its observation.
fn scene_of(step: &EvalStep<'_>) -> Option<Scene> {
    step.env.scene().or_else(|| {
        let action = match step.action {
            Some(Action::Continuous(a)) => Some(a),
            _ => None,
        };
        scene::from_observation(step.env.id(), step.obs, action)
    })
}

/// Refuse `--render` early for an env that cannot draw itself (the registry says which can; the FPS
/// levels draw the person's view).
fn check_drawable(env_id: &str) -> Result<(), String> {
    let levels = registry::game_ids();
    if levels.contains(&env_id) {
        return Ok(());
    }
    let entry = registry::entry(env_id).ok_or_else(|| {
        UnknownEnv {
            id: env_id.to_string(),
        }
        .to_string()
    })?;
    if entry.scene {
        return Ok(());
    }
    let drawable: Vec<&str> = registry::ENTRIES
        .iter()
        .filter(|e| e.scene)
        .map(|e| e.id)
        .chain(levels)
        .collect();
    Err(format!(
        "--render: {env_id} cannot draw itself; envs that can: {}",
        drawable.join(", ")
    ))
}

/// Population mean and standard deviation, computed as `hive train`'s summary does.
pub fn mean_std(xs: &[f64]) -> Option<(f64, f64)> {
    if xs.is_empty() {
        return None;
    }
    let n = xs.len() as f64;
    let mean = xs.iter().sum::<f64>() / n;
    let std = (xs.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n).sqrt();
    Some((mean, std))
}

/// What every evaluation shows its steps to: the frames being drawn, the progress line, the success
/// rate and the FPS counters.
struct Watch {
    recorder: Option<Recorder>,
    /// `--record`: the file, and the episodes' actions so far.
    record: Option<(PathBuf, ActionRecorder)>,
    progress: Option<Progress>,
    successes: usize,
    judged: usize,
    counters: Counters,
}

impl Watch {
    /// For `episodes` episodes of `env_id`, built from `cfg` (as [`recording::make_env`] builds it).
    fn new(args: &EvalArgs, env_id: &str, cfg: &Config, episodes: usize) -> Result<Watch, String> {
        let recorder = match &args.render {
            Some(dir) => {
                check_drawable(env_id)?;
                std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
                let level = recording::make_env(env_id, cfg)?;
                let fps = (35 / cfg.fps.frame_skip).max(1);
                Some(Recorder {
                    person: level.as_game().is_some().then_some((level, fps)),
                    dir: dir.clone(),
                    episodes: args.render_episodes,
                    gif: None,
                    frames: 0,
                    error: None,
                })
            }
            None => None,
        };
        Ok(Watch {
            recorder,
            record: None,
            progress: (!args.quiet).then(|| Progress::new(episodes as u64, "eval")),
            successes: 0,
            judged: 0,
            counters: Counters::default(),
        })
    }

    /// With `--record`, note the actions of the episodes of `env_id` (built from `cfg`, the first
    /// reset seeded with `seed`).
    fn recording(mut self, args: &EvalArgs, env_id: &str, cfg: &Config, seed: u64) -> Watch {
        self.record = args
            .record
            .clone()
            .map(|path| (path, ActionRecorder::new(env_id, cfg, seed)));
        self
    }

    fn observe(&mut self, step: &EvalStep<'_>) {
        if let Some((_, r)) = &mut self.record {
            r.observe(step);
        }
        if let Some(r) = &mut self.recorder {
            r.observe(step);
            // Drawing takes milliseconds a frame: show where it is within the episode too.
            if let Some(p) = &mut self.progress
                && step.episode < r.episodes
            {
                let msg = format!("drawing episode {} step {}", step.episode + 1, step.step);
                p.set(step.episode as u64, &msg);
            }
        }
        self.counters.observe(step);
        if step.done {
            if let Some(s) = step.env.success() {
                self.judged += 1;
                self.successes += usize::from(s);
            }
            if let Some(p) = &mut self.progress {
                p.set(
                    step.episode as u64 + 1,
                    &format!("last return {:.2}", step.episode_return),
                );
            }
        }
    }

    /// The summary's keys about the episodes (`header`'s keys first), after the drawing's error if any.
    fn summary(
        self,
        header: serde_json::Value,
        args: &EvalArgs,
        result: &EvalResult,
    ) -> Result<serde_json::Value, String> {
        if let Some(p) = self.progress {
            p.finish("done");
        }
        if let Some(Recorder { error: Some(e), .. }) = &self.recorder {
            return Err(format!("rendering failed: {e}"));
        }
        if let Some((path, r)) = &self.record {
            r.write(path).map_err(|e| e.to_string())?;
        }
        let (mean, std) = mean_std(&result.returns).unwrap_or((f64::NAN, f64::NAN));
        let fold = |f: fn(f64, f64) -> f64, init| result.returns.iter().copied().fold(init, f);
        let mut summary = header;
        let episodes = serde_json::json!({
            "episodes": result.returns.len(),
            "return_mean": mean,
            "return_std": std,
            "return_min": fold(f64::min, f64::INFINITY),
            "return_max": fold(f64::max, f64::NEG_INFINITY),
            "length_mean": result.mean_length(),
            // Only envs that define success (Env::success) have a rate; classic control does not.
            "success_rate": (self.judged > 0).then(|| self.successes as f64 / self.judged as f64),
            "returns": result.returns,
            "lengths": result.lengths,
            "render_dir": args.render.as_deref().map(|d: &Path| d.display().to_string()),
            "frames": self.recorder.as_ref().map(|r| r.frames),
            "record": self.record.as_ref().map(|(p, _)| p.display().to_string()),
        });
        if let (Some(s), serde_json::Value::Object(e)) = (summary.as_object_mut(), episodes) {
            s.extend(e);
        }
        self.counters.add_to(&mut summary);
        Ok(summary)
    }
}

/// Run `hive eval`; returns the summary JSON line that was printed.
pub fn run(args: &EvalArgs) -> Result<serde_json::Value, String> {
    let summary = match (&args.target, &args.env, args.policy) {
        _ if args.replay.is_some() => run_replay(args)?,
        (Some(target), _, _) => run_checkpoint(args, target)?,
        (None, Some(env), Some(policy)) => run_policy(args, env, policy)?,
        _ => return Err("give a run directory or checkpoint, or --env ID --policy random|scripted".into()),
    };
    println!("{summary}");
    Ok(summary)
}

/// `hive eval RUN_DIR|CHECKPOINT`: the checkpoint's policy on the env it was trained on.
fn run_checkpoint(args: &EvalArgs, target: &Path) -> Result<serde_json::Value, String> {
    let Loaded {
        path,
        checkpoint: ckpt,
        config: cfg,
    } = load_checkpoint(target).map_err(|e| e.to_string())?;
    let opts = EvalOptions {
        episodes: args.episodes.unwrap_or(cfg.run.eval_episodes),
        seed: args.seed.unwrap_or(cfg.run.seed + 100_000),
        stochastic: args.stochastic,
    };
    if opts.episodes == 0 {
        return Err("--episodes must be at least 1".into());
    }
    let mut watch =
        Watch::new(args, &cfg.run.env, &cfg, opts.episodes)?.recording(args, &cfg.run.env, &cfg, opts.seed);
    if !args.quiet {
        eprintln!(
            "hive eval: {} on {} ({} env steps trained), {} {} episodes from seed {}",
            cfg.run.algo,
            cfg.run.env,
            ckpt.env_steps,
            opts.episodes,
            if opts.stochastic { "sampled" } else { "greedy" },
            opts.seed
        );
    }
    let result: EvalResult =
        evaluate_checkpoint(&cfg, &ckpt, &opts, &mut |s| watch.observe(s)).map_err(|e| e.to_string())?;
    let header = serde_json::json!({
        "checkpoint": path.display().to_string(),
        "algo": cfg.run.algo,
        "env": cfg.run.env,
        "trained_env_steps": ckpt.env_steps,
        "seed": opts.seed,
        "deterministic": !opts.stochastic,
    });
    watch.summary(header, args, &result)
}

/// `hive eval --env ID --policy random|scripted`: a policy without weights on the env the default
/// config (with `--set`) builds.
fn run_policy(args: &EvalArgs, env_id: &str, policy: BuiltinPolicy) -> Result<serde_json::Value, String> {
    let cfg = config::from_str("", "--set", &args.sets).map_err(|e| e.to_string())?;
    let env = registry::make(env_id, &cfg.env_params()).map_err(|e| e.to_string())?;
    eval_policy::check(policy, &*env)?;
    let episodes = args.episodes.unwrap_or(cfg.run.eval_episodes);
    let seed = args.seed.unwrap_or(cfg.run.seed + 100_000);
    if episodes == 0 {
        return Err("--episodes must be at least 1".into());
    }
    let mut watch = Watch::new(args, env_id, &cfg, episodes)?.recording(args, env_id, &cfg, seed);
    if !args.quiet {
        eprintln!(
            "hive eval: the {} policy on {env_id}, {episodes} episodes from seed {seed}",
            policy.name()
        );
    }
    let result = eval_policy::evaluate(env, policy, episodes, seed, &mut |s| watch.observe(s))?;
    let header = serde_json::json!({
        "policy": policy.name(),
        "checkpoint": null,
        "algo": null,
        "env": env_id,
        "trained_env_steps": null,
        "seed": seed,
        // The script is a function of the state; the random policy draws its actions.
        "deterministic": policy == BuiltinPolicy::Scripted,
    });
    watch.summary(header, args, &result)
}

/// `hive eval --replay FILE`: the recorded episodes again, on the env the recording names.
fn run_replay(args: &EvalArgs) -> Result<serde_json::Value, String> {
    let Some(path) = &args.replay else {
        return Err("--replay needs a FILE".into());
    };
    let rec = recording::read(path).map_err(|e| e.to_string())?;
    let (cfg, _) = rec.check().map_err(|e| e.to_string())?;
    let mut watch = Watch::new(args, &rec.env, &cfg, rec.episodes.len())?;
    if !args.quiet {
        eprintln!(
            "hive eval: replaying {} episodes of {} from {} (seed {})",
            rec.episodes.len(),
            rec.env,
            path.display(),
            rec.seed
        );
    }
    let result = recording::replay(&rec, path, &mut |s| watch.observe(s)).map_err(|e| e.to_string())?;
    let header = serde_json::json!({
        "replay": path.display().to_string(),
        "checkpoint": null,
        "algo": null,
        "env": rec.env,
        "trained_env_steps": null,
        "seed": rec.seed,
        "frame_skip": rec.frame_skip,
        "deterministic": true,
    });
    watch.summary(header, args, &result)
}
