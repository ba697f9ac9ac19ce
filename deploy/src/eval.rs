//! `hive eval`: load a checkpoint, rebuild its network from the config stored in it, run evaluation
//! episodes and print one JSON summary line; with `--render DIR`, draw the episodes as PNG frames and
//! an animated GIF each.
//!
//! With no options it repeats the training run's final evaluation: the same greedy policy, the same
//! number of episodes and the same env seed (`seed + 100000`), so the returns are identical to the
//! ones in the run's `summary.json`.

use std::path::{Path, PathBuf};

use hive_common::env::scene::{self, Scene};
use hive_common::env::{Action, UnknownEnv, registry};
use hive_common::eval::{EvalResult, EvalStep};
use hive_learner::checkpoint;
use hive_learner::eval::{EvalOptions, evaluate_checkpoint};

use crate::progress::Progress;
use crate::render::{Frame, GifWriter, rasterize, write_png};

/// Evaluate a saved policy, and watch it.
#[derive(clap::Args, Debug, Clone, Default)]
#[command(after_help = "Examples:
  hive eval runs/cartpole-ppo-20261215-051000          # the run's final evaluation, again
  hive eval runs/cartpole-ppo-20261215-051000/checkpoints/final.ckpt --episodes 100 --stochastic
  hive eval runs/cartpole-ppo-20261215-051000 --episodes 1 --render frames/   # frames/episode-1.gif")]
pub struct EvalArgs {
    /// A run directory (its newest checkpoint is used) or a checkpoint file.
    #[arg(value_name = "RUN_DIR|CHECKPOINT")]
    pub target: PathBuf,
    /// Episodes to run [default: the run's eval_episodes].
    #[arg(long)]
    pub episodes: Option<usize>,
    /// Greedy actions (argmax, or the Gaussian mean): the default, as in training's final evaluation.
    #[arg(long, conflicts_with = "stochastic")]
    pub deterministic: bool,
    /// Sample actions from the policy (PPO), or act ε-greedily with dqn.exploration_final_eps (DQN).
    #[arg(long)]
    pub stochastic: bool,
    /// Seed of the evaluation env (and of the action sampler) [default: the run's seed + 100000,
    /// the episodes of its final evaluation].
    #[arg(long)]
    pub seed: Option<u64>,
    /// Draw the episodes into DIR: episode-<k>/frame-<nnnn>.png and episode-<k>.gif.
    #[arg(long, value_name = "DIR")]
    pub render: Option<PathBuf>,
    /// How many episodes, from the first, --render draws.
    #[arg(long, value_name = "K", default_value_t = 1)]
    pub render_episodes: usize,
    /// Print only the JSON line.
    #[arg(long, short)]
    pub quiet: bool,
}

/// Draws episodes as they are evaluated; the first error stops the drawing and is reported at the end.
struct Recorder {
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
        let frame: Frame = rasterize(&scene, &text)?;
        let ep_dir = self.dir.join(format!("episode-{}", step.episode + 1));
        if step.step == 0 {
            std::fs::create_dir_all(&ep_dir)
                .map_err(|e| format!("cannot create {}: {e}", ep_dir.display()))?;
            let gif = self.dir.join(format!("episode-{}.gif", step.episode + 1));
            self.gif = Some(GifWriter::create(&gif, frame.width, frame.height, scene.fps)?);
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

/// Refuse `--render` early for an env that cannot draw itself (the registry says which can).
fn check_drawable(env_id: &str) -> Result<(), String> {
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

/// Run `hive eval`; returns the summary JSON line that was printed.
pub fn run(args: &EvalArgs) -> Result<serde_json::Value, String> {
    let path = checkpoint::resolve(&args.target).map_err(|e| e.to_string())?;
    let ckpt = checkpoint::read(&path).map_err(|e| e.to_string())?;
    let cfg = ckpt.config().map_err(|e| e.at(&path).to_string())?;
    hive_learner::network::id_for(&cfg)
        .and_then(|net| ckpt.check_network(&net))
        .map_err(|e| e.at(&path).to_string())?;
    let opts = EvalOptions {
        episodes: args.episodes.unwrap_or(cfg.run.eval_episodes),
        seed: args.seed.unwrap_or(cfg.run.seed + 100_000),
        stochastic: args.stochastic,
    };
    if opts.episodes == 0 {
        return Err("--episodes must be at least 1".into());
    }
    let mut recorder = match &args.render {
        Some(dir) => {
            check_drawable(&cfg.run.env)?;
            std::fs::create_dir_all(dir).map_err(|e| format!("cannot create {}: {e}", dir.display()))?;
            Some(Recorder {
                dir: dir.clone(),
                episodes: args.render_episodes,
                gif: None,
                frames: 0,
                error: None,
            })
        }
        None => None,
    };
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
    let mut progress = (!args.quiet).then(|| Progress::new(opts.episodes as u64, "eval"));
    let (mut successes, mut judged) = (0usize, 0usize);
    let mut observer = |step: &EvalStep<'_>| {
        if let Some(r) = &mut recorder {
            r.observe(step);
            // Drawing takes milliseconds a frame: show where it is within the episode too.
            if let Some(p) = &mut progress
                && step.episode < r.episodes
            {
                let msg = format!("drawing episode {} step {}", step.episode + 1, step.step);
                p.set(step.episode as u64, &msg);
            }
        }
        if step.done {
            if let Some(s) = step.env.success() {
                judged += 1;
                successes += usize::from(s);
            }
            if let Some(p) = &mut progress {
                p.set(
                    step.episode as u64 + 1,
                    &format!("last return {:.2}", step.episode_return),
                );
            }
        }
    };
    let result: EvalResult =
        evaluate_checkpoint(&cfg, &ckpt, &opts, &mut observer).map_err(|e| e.to_string())?;
    if let Some(p) = progress {
        p.finish("done");
    }
    if let Some(Recorder { error: Some(e), .. }) = &recorder {
        return Err(format!("rendering failed: {e}"));
    }
    let (mean, std) = mean_std(&result.returns).unwrap_or((f64::NAN, f64::NAN));
    let fold = |f: fn(f64, f64) -> f64, init| result.returns.iter().copied().fold(init, f);
    let summary = serde_json::json!({
        "checkpoint": path.display().to_string(),
        "algo": cfg.run.algo,
        "env": cfg.run.env,
        "trained_env_steps": ckpt.env_steps,
        "episodes": result.returns.len(),
        "seed": opts.seed,
        "deterministic": !opts.stochastic,
        "return_mean": mean,
        "return_std": std,
        "return_min": fold(f64::min, f64::INFINITY),
        "return_max": fold(f64::max, f64::NEG_INFINITY),
        "length_mean": result.mean_length(),
        // Only envs that define success (Env::success) have a rate; classic control does not.
        "success_rate": (judged > 0).then(|| successes as f64 / judged as f64),
        "returns": result.returns,
        "lengths": result.lengths,
        "render_dir": args.render.as_deref().map(|d: &Path| d.display().to_string()),
        "frames": recorder.as_ref().map(|r| r.frames),
    });
    println!("{summary}");
    Ok(summary)
}
