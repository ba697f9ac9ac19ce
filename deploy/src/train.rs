//! `hive train`: resolve the config, make a run directory, train, evaluate, print the summary line.

use std::path::{Path, PathBuf};

use hive_common::config::{self, Config};
use hive_common::metrics::MetricsLog;

use crate::progress::Progress;
use crate::run_dir;

/// The command line of `hive train`, already parsed.
#[derive(Debug, Clone, Default)]
pub struct TrainArgs {
    pub config: Option<PathBuf>,
    pub seed: Option<u64>,
    pub steps: Option<u64>,
    pub sets: Vec<String>,
    pub run_dir: Option<PathBuf>,
    /// Print nothing but the final JSON line.
    pub quiet: bool,
}

/// Resolve the config a `hive train` would run: the file (or the built-in default), then `--set`,
/// then `--seed` / `--steps`.
pub fn resolve(args: &TrainArgs) -> Result<Config, String> {
    let mut sets = args.sets.clone();
    if let Some(s) = args.seed {
        sets.push(format!("seed={s}"));
    }
    if let Some(n) = args.steps {
        sets.push(format!("total_steps={n}"));
    }
    let config = match &args.config {
        Some(path) => config::load(path, &sets),
        None => config::from_str("", "default", &sets),
    };
    config.map_err(|e| e.to_string())
}

/// Run `hive train`; returns the summary JSON line that was printed.
pub fn run(args: &TrainArgs) -> Result<serde_json::Value, String> {
    let cfg = resolve(args)?;
    let dir = run_dir::create(args.run_dir.as_deref(), &cfg.run.name)
        .map_err(|e| format!("cannot create the run directory: {e}"))?;
    write(&dir.join("config.toml"), &cfg.to_toml())?;
    if !args.quiet {
        eprintln!(
            "hive train: {} on {} for {} steps, seed {} -> {}",
            cfg.run.algo,
            cfg.run.env,
            cfg.run.total_steps,
            cfg.run.seed,
            dir.display()
        );
    }
    let mut metrics = MetricsLog::create(&dir).map_err(|e| e.to_string())?;
    let mut metrics_error = None;
    let mut progress = (!args.quiet).then(|| Progress::new(cfg.run.total_steps, "train"));
    let mut on_update = |r: &hive_learner::UpdateReport| {
        if let Err(e) = metrics.log(r.env_steps, r.wall_s, &r.scalars) {
            metrics_error.get_or_insert(e.to_string());
        }
        if let Some(p) = &mut progress {
            let sps = r.env_steps as f64 / r.wall_s.max(1e-9);
            let ret = r.mean100.map(|m| format!("{m:.1}")).unwrap_or_else(|| "-".into());
            p.set(
                r.env_steps.min(r.total_steps),
                &format!("{sps:.0} steps/s, return (last 100) {ret}"),
            );
        }
    };
    // Drone envs: the drone DQN, whose test reports success rates; the model is kept for `hive drone-eval`.
    let drone = if hive_learner::drone::is_drone_env(&cfg.run.env) && cfg.run.algo == "dqn" {
        Some(hive_learner::drone::train_with_eval(&cfg, &mut on_update).map_err(|e| e.to_string())?)
    } else {
        None
    };
    let outcome = match &drone {
        Some(d) => d.outcome.clone(),
        None => hive_learner::train(&cfg, &mut on_update).map_err(|e| e.to_string())?,
    };
    if let Some(p) = progress {
        p.finish("done");
    }
    if let Some(e) = metrics_error {
        return Err(format!("training finished but writing its metrics failed: {e}"));
    }
    let n = outcome.eval_returns.len() as f64;
    let mean = outcome.eval_returns.iter().sum::<f64>() / n.max(1.0);
    let std = (outcome
        .eval_returns
        .iter()
        .map(|r| (r - mean).powi(2))
        .sum::<f64>()
        / n.max(1.0))
    .sqrt();
    let summary = serde_json::json!({
        "algo": cfg.run.algo,
        "env": cfg.run.env,
        "seed": cfg.run.seed,
        "env_steps": outcome.env_steps,
        "wall_s": round3(outcome.wall_s),
        "steps_per_s": outcome.steps_per_s.round(),
        "eval_return_mean": if n > 0.0 { serde_json::json!(mean) } else { serde_json::Value::Null },
        "eval_return_std": if n > 0.0 { serde_json::json!(std) } else { serde_json::Value::Null },
        "eval_episodes": outcome.eval_returns.len(),
        "first_step_mean100_at": outcome.first_step_mean100_at,
        "run_dir": dir.display().to_string(),
    });
    let mut summary = summary;
    if let Some(d) = &drone {
        crate::drone_cmd::save_model(&dir, &outcome.final_params)?;
        summary["success_rate"] = serde_json::json!(d.eval.success_rate);
        summary["reached_rate"] = serde_json::json!(d.eval.reached_rate);
        summary["mean_reward_per_step"] = serde_json::json!(d.eval.mean_reward_per_step);
    }
    write(&dir.join("summary.json"), &format!("{summary}\n"))?;
    println!("{summary}");
    Ok(summary)
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

fn write(path: &Path, text: &str) -> Result<(), String> {
    std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))
}
