//! `hive soak CONFIG --duration S [--kill-actor-every S] [--kill-learner-at S] [--json]`: a multi-process
//! training run, supervised as `hive train` supervises one, that SIGKILLs a random actor every so often
//! and the learner once, and stops after the duration (or when the run's budget is trained, if that
//! comes first). It reports what held: the env steps trained, the restarts, the batches lost,
//! duplicated and rejected (the last learner's counts: a restarted learner counts afresh), the
//! processes' memory and the run's shared memory after a warm-up and at the end, and the greedy
//! evaluation of the newest checkpoint.

use std::path::PathBuf;
use std::time::Duration;

use hive_common::algorithm::Algorithm;
use hive_learner::checkpoint;
use hive_learner::eval::{EvalOptions, evaluate_checkpoint};

use crate::chaos::Schedule;
use crate::progress::Progress;
use crate::supervisor::{StopReason, SupervisorReport, Tick, Usage};
use crate::train::{LaunchOptions, TrainArgs};

/// `hive soak`.
#[derive(clap::Args, Debug, Clone)]
#[command(
    after_help = "Example (BENCHMARKS.md): hive soak configs/cartpole-ppo.toml --actors 2 \
    --set total_steps=3000000 --duration 600 --kill-actor-every 15 --kill-learner-at 300 --json"
)]
pub struct SoakArgs {
    /// Experiment file (TOML); trained over actor processes whatever its `transport`.
    pub config: PathBuf,
    /// Train this many seconds after every actor connected.
    #[arg(long)]
    pub duration: f64,
    /// SIGKILL a random live actor every S seconds.
    #[arg(long, value_name = "S")]
    pub kill_actor_every: Option<f64>,
    /// SIGKILL the learner once, S seconds in (it is restarted from its newest checkpoint).
    #[arg(long, value_name = "S")]
    pub kill_learner_at: Option<f64>,
    /// Print only the JSON line (no progress, no report).
    #[arg(long)]
    pub json: bool,
    /// Actor processes (default: the config's `actors`).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=256))]
    pub actors: Option<u64>,
    /// Override a config key (repeatable), e.g. `--set total_steps=3000000`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Write the run here instead of runs/<name>-<timestamp>.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
}

/// A command-line number of seconds, refused (naming the option) if negative or not finite.
fn seconds(what: &str, s: f64) -> Result<Duration, String> {
    Duration::try_from_secs_f64(s).map_err(|_| format!("{what} {s}: expected a number of seconds >= 0"))
}

/// Run the soak; returns the JSON line (printed by the caller), or the report with it.
pub fn run(args: &SoakArgs) -> Result<String, String> {
    let duration = seconds("--duration", args.duration)?;
    if duration.is_zero() {
        return Err("--duration must be above 0 s".into());
    }
    let kill_actor_every = args
        .kill_actor_every
        .map(|s| seconds("--kill-actor-every", s))
        .transpose()?;
    let kill_learner_at = args
        .kill_learner_at
        .map(|s| seconds("--kill-learner-at", s))
        .transpose()?;
    let mut sets = args.sets.clone();
    sets.push("transport=\"processes\"".into());
    let cfg = crate::train::resolve(&TrainArgs {
        config: Some(args.config.clone()),
        sets,
        actor_processes: args.actors.map(|n| n as usize),
        ..TrainArgs::default()
    })?;
    let algorithm = Algorithm::of(&cfg).map_err(|e| e.to_string())?;
    let dir = crate::run_dir::create(args.run_dir.as_deref(), &cfg.run.name)
        .map_err(|e| format!("cannot create the run directory: {e}"))?;
    std::fs::write(dir.join("config.toml"), cfg.to_toml())
        .map_err(|e| format!("cannot write {}: {e}", dir.join("config.toml").display()))?;
    if !args.json {
        eprintln!(
            "hive soak: {} on {} over {} actor processes for {:.0} s -> {}",
            algorithm.name(),
            cfg.run.env,
            cfg.run.actors,
            duration.as_secs_f64(),
            dir.display()
        );
    }
    let options = LaunchOptions {
        run_for: Some(duration),
        // after the warm-up (the first rollouts, the allocator's first growth), what the end is compared with
        rss_mark: (duration / 10).min(Duration::from_secs(60)),
        chaos: Some(Schedule::new(kill_actor_every, kill_learner_at, cfg.run.seed)),
        ..LaunchOptions::default()
    };
    let total_ms = duration.as_millis() as u64;
    // polled: the supervisor forks restarted processes, so no ticker thread (see `hive bench`)
    let mut progress = (!args.json).then(|| Progress::polled(total_ms, "soak"));
    let report = crate::train::supervise_run(&cfg, algorithm, &dir, true, None, options, &mut |t| {
        if let Some(p) = &mut progress {
            let (pos, msg) = progress_message(t);
            p.set(pos, &msg);
        }
    })?;
    if let Some(p) = progress {
        p.finish(&format!(
            "{:.0} s, {} actor restarts, {} learner restarts",
            report.run_s, report.restarts, report.learner_restarts
        ));
    }
    match &report.reason {
        StopReason::Finished => {}
        StopReason::Signal => return Err("the soak was stopped by a signal".into()),
        StopReason::Fatal(e) => {
            return Err(format!("the soak failed: {e} (run directory {})", dir.display()));
        }
    }
    let totals = crate::train::learner_line(&report)
        .ok_or("the learner printed no totals at its end (see its errors above)")?;
    // stopped at the duration (its totals line), or finished its budget (its summary)
    let ended_by = if totals["stopped"] == true {
        "duration"
    } else {
        "budget"
    };
    let newest = checkpoint::latest(&dir).map_err(|e| e.to_string())?;
    let ckpt = checkpoint::read(&newest).map_err(|e| e.to_string())?;
    let opts = EvalOptions {
        episodes: cfg.run.eval_episodes,
        seed: cfg.run.seed + 100_000,
        stochastic: false,
    };
    let eval = evaluate_checkpoint(&cfg, &ckpt, &opts, &mut |_| {}).map_err(|e| e.to_string())?;
    let line = serde_json::json!({
        "config": args.config.display().to_string(),
        "algo": cfg.run.algo,
        "env": cfg.run.env,
        "actors": cfg.run.actors,
        "duration_s": duration.as_secs_f64(),
        "ended_by": ended_by,
        "run_s": (report.run_s * 10.0).round() / 10.0,
        "env_steps": ckpt.env_steps,
        "actor_restarts": report.restarts,
        "learner_restarts": report.learner_restarts,
        "lost_batches": totals["lost_batches"],
        "duplicated_batches": totals["duplicated_batches"],
        "rejected_batches": totals["rejected_batches"],
        "stale_batches": totals["stale_batches"],
        "rss_start_kb": rss_by_role(report.usage_mark),
        "rss_end_kb": rss_by_role(report.usage_end),
        "shm_bytes_start": report.usage_mark.map(|u| u.shm_bytes),
        "shm_bytes_end": report.usage_end.map(|u| u.shm_bytes),
        "final_eval_return_mean": eval.mean(),
        "final_eval_episodes": eval.returns.len(),
        "checkpoint": newest.display().to_string(),
        "run_dir": dir.display().to_string(),
    });
    if args.json {
        return Ok(line.to_string());
    }
    Ok(format!("{}\n{line}", describe(&report, &line)))
}

fn rss_by_role(u: Option<Usage>) -> serde_json::Value {
    u.map_or(
        serde_json::Value::Null,
        |u| serde_json::json!({ "learner": u.learner_rss_kb, "actors": u.actors_rss_kb }),
    )
}

/// The report's words, for a terminal.
fn describe(report: &SupervisorReport, line: &serde_json::Value) -> String {
    let change = |a: Option<u64>, b: Option<u64>| match (a, b) {
        (Some(a), Some(b)) if a > 0 => format!("{a} -> {b} ({:+.1}%)", (b as f64 / a as f64 - 1.0) * 100.0),
        _ => "not measured (the run ended before the mark)".into(),
    };
    let (m, e) = (report.usage_mark, report.usage_end);
    format!(
        "soak: {} env steps in {} s, {} actor restarts, {} learner restarts\n\
         batches: {} lost, {} duplicated, {} rejected\n\
         learner RSS kB: {}\nactors RSS kB: {}\nshared memory bytes: {}\n\
         final eval (greedy, {} episodes): {}",
        line["env_steps"],
        line["run_s"],
        report.restarts,
        report.learner_restarts,
        line["lost_batches"],
        line["duplicated_batches"],
        line["rejected_batches"],
        change(m.map(|u| u.learner_rss_kb), e.map(|u| u.learner_rss_kb)),
        change(m.map(|u| u.actors_rss_kb), e.map(|u| u.actors_rss_kb)),
        change(m.map(|u| u.shm_bytes), e.map(|u| u.shm_bytes)),
        line["final_eval_episodes"],
        line["final_eval_return_mean"],
    )
}

/// Position (ms trained) and status text at a supervisor tick.
fn progress_message(t: &Tick) -> (u64, String) {
    let faults = format!(
        "{} actor restarts, {} learner restarts",
        t.restarts, t.learner_restarts
    );
    match t.running {
        None => (
            0,
            format!("connecting: {}/{} actors ready, {faults}", t.ready, t.actors),
        ),
        Some(r) => {
            let r = r.min(t.run_for);
            (
                r.as_millis() as u64,
                format!(
                    "{:.0} of {:.0} s, {}/{} actors alive, {faults}",
                    r.as_secs_f64(),
                    t.run_for.as_secs_f64(),
                    t.alive,
                    t.actors
                ),
            )
        }
    }
}
