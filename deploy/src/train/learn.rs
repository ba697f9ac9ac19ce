//! The learner's side of a run, whatever the transport: metrics, progress, the trainer, the final
//! checkpoint and the summary.

use std::path::Path;

use hive_common::algorithm::Algorithm;
use hive_common::config::Config;
use hive_common::metrics::MetricsLog;
use hive_learner::checkpoint::{self, Checkpoint, Saver};
use hive_learner::{LearnError, Outcome, UpdateReport};

use super::{budget, summary};
use crate::progress::Progress;

/// A training function: the in-process one, or PPO over the shared-memory feed. It gets the
/// checkpoint to continue from, if any, and the saver for checkpoints during the run.
pub(super) type Trainer<'a> = dyn FnMut(
        &Config,
        Option<&Checkpoint>,
        &mut Saver,
        &mut dyn FnMut(&UpdateReport),
    ) -> Result<Outcome, LearnError>
    + 'a;

/// Train `cfg` (which runs `algorithm`) with `train` in the run directory `dir`: metrics, progress,
/// training, evaluation, and the summary (also written to `summary.json`). A resumed run appends to
/// the run's metrics, cut back to the checkpoint's step. `learner_restarts`: how often the supervisor
/// restarted this run's learner process before this one (0 in one process), shown in the progress.
pub(super) fn train_in(
    cfg: &Config,
    algorithm: Algorithm,
    dir: &Path,
    quiet: bool,
    resume: Option<&Checkpoint>,
    learner_restarts: u32,
    train: &mut Trainer<'_>,
) -> Result<serde_json::Value, String> {
    let (mut metrics, wall_offset) = if let Some(c) = resume {
        MetricsLog::append(dir, c.env_steps)
    } else {
        MetricsLog::create(dir).map(|m| (m, 0.0))
    }
    .map_err(|e| e.to_string())?;
    let mut metrics_error = None;
    let mut progress = (!quiet).then(|| Progress::new(budget::progress_total(cfg, algorithm), "train"));
    let mut on_update = |r: &UpdateReport| {
        if let Err(e) = metrics.log(r.env_steps, wall_offset + r.wall_s, &r.scalars) {
            metrics_error.get_or_insert(e.to_string());
        }
        if let Some(p) = &mut progress {
            use hive_common::metrics::names;
            let sps = r.env_steps as f64 / r.wall_s.max(1e-9);
            let ret = r.mean100.map(|m| format!("{m:.1}")).unwrap_or_else(|| "-".into());
            let mut msg = format!("{sps:.0} steps/s, return (last 100) {ret}");
            if let Some(s) = &r.stage {
                msg = format!("stage {}/{}: {}, {msg}", s.index + 1, s.of, s.label);
            }
            // What the trainer reports of the actors (every PPO and DQN update does; other trainers may not).
            let scalar = |name: &str| r.scalars.iter().find(|s| s.0 == name).map(|s| s.1);
            if let Some(lag) = scalar(names::POLICY_LAG) {
                msg.push_str(&format!(", policy lag {lag:.1}"));
            }
            if let Some(alive) = scalar(names::ACTORS_ALIVE) {
                msg.push_str(&format!(", actors alive {alive:.0}"));
            }
            if let Some(rejected) = scalar(names::REJECTED_BATCHES).filter(|&r| r > 0.0) {
                msg.push_str(&format!(", rejected batches {rejected:.0}"));
            }
            if learner_restarts > 0 {
                msg.push_str(&format!(", learner restarts {learner_restarts}"));
            }
            p.set(r.env_steps.min(r.total_steps), &msg);
        }
    };
    let mut saver = Saver::new(dir, cfg.run.checkpoint_every_s);
    let outcome = train(cfg, resume, &mut saver, &mut on_update).map_err(|e| e.to_string())?;
    if let Some(e) = metrics_error {
        return Err(format!("training finished but writing its metrics failed: {e}"));
    }
    let ckpt_path = dir.join("checkpoints").join(checkpoint::FINAL_NAME);
    hive_learner::network::id_for(cfg)
        .map(|net| Checkpoint::from_outcome(cfg, &net, &outcome))
        .map_err(|e| e.at(&ckpt_path))
        .and_then(|c| checkpoint::write(&ckpt_path, &c))
        .map_err(|e| format!("training finished but its checkpoint was not saved: {e}"))?;
    if let Some(p) = progress {
        let (n, mean, std) = summary::eval_stats(&outcome.eval_returns);
        p.finish(&format!("eval return {mean:.1} +- {std:.1} over {n} episodes"));
    }
    let summary = summary::of(cfg, dir, &outcome, &ckpt_path, resume);
    summary::save(&summary, dir)?;
    Ok(summary)
}
