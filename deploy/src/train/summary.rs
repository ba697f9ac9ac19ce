//! The summary of a run: the JSON line `hive train` prints last, also kept as `summary.json` in the
//! run directory.

use std::path::Path;

use hive_common::config::Config;
use hive_learner::Outcome;
use hive_learner::checkpoint::Checkpoint;

/// The test episodes' returns as `(episodes, mean, standard deviation)`; mean and deviation are 0
/// without any.
pub(super) fn eval_stats(returns: &[f64]) -> (f64, f64, f64) {
    let n = returns.len() as f64;
    let mean = returns.iter().sum::<f64>() / n.max(1.0);
    let std = (returns.iter().map(|r| (r - mean).powi(2)).sum::<f64>() / n.max(1.0)).sqrt();
    (n, mean, std)
}

/// The summary of a finished run in `dir` whose final checkpoint is `checkpoint`; `resume`: the
/// checkpoint it continued from.
pub(super) fn of(
    cfg: &Config,
    dir: &Path,
    outcome: &Outcome,
    checkpoint: &Path,
    resume: Option<&Checkpoint>,
) -> serde_json::Value {
    let (n, mean, std) = eval_stats(&outcome.eval_returns);
    let mut summary = serde_json::json!({
        "algo": cfg.run.algo,
        "env": cfg.run.env,
        "seed": cfg.run.seed,
        "actors": cfg.run.actors,
        "transport": cfg.run.transport,
        "env_steps": outcome.env_steps,
        "wall_s": round3(outcome.wall_s),
        "steps_per_s": outcome.steps_per_s.round(),
        "eval_return_mean": if n > 0.0 { serde_json::json!(mean) } else { serde_json::Value::Null },
        "eval_return_std": if n > 0.0 { serde_json::json!(std) } else { serde_json::Value::Null },
        "eval_episodes": outcome.eval_returns.len(),
        "first_step_mean100_at": outcome.first_step_mean100_at,
        "run_dir": dir.display().to_string(),
        "checkpoint": checkpoint.display().to_string(),
        "resumed_from_step": resume.map(|c| c.env_steps),
    });
    if let Some(p) = &outcome.curriculum {
        summary["curriculum"] = serde_json::json!({
            "stages": cfg.curriculum.iter().map(|s| s.label()).collect::<Vec<_>>(),
            // the env step at which each finished stage ended; the run ended in `final_stage` (from 1)
            "ended_at_step": p.ended_at,
            "final_stage": p.stage + 1,
        });
    }
    summary
}

/// A drone run's test in its summary (also rewritten to `summary.json`), and its model as `model.f32`
/// for `hive drone-eval`.
pub(super) fn add_drone_test(
    summary: &mut serde_json::Value,
    dir: &Path,
    e: &hive_learner::drone::DroneEval,
    params: &[f32],
) -> Result<(), String> {
    crate::drone_cmd::save_model(dir, params)?;
    summary["success_rate"] = serde_json::json!(e.success_rate);
    summary["reached_rate"] = serde_json::json!(e.reached_rate);
    summary["mean_reward_per_step"] = serde_json::json!(e.mean_reward_per_step);
    save(summary, dir)
}

/// Write `summary` as the run directory's `summary.json`.
pub(super) fn save(summary: &serde_json::Value, dir: &Path) -> Result<(), String> {
    write(&dir.join("summary.json"), &format!("{summary}\n"))
}

/// Write a file of the run directory, the error naming it.
pub(super) fn write(path: &Path, text: &str) -> Result<(), String> {
    std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}
