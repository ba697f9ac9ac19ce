//! `hive train`: resolve the config, make a run directory, train, evaluate, save the final checkpoint
//! (`checkpoints/final.ckpt`), print the summary line.
//!
//! The story, one file a step:
//! - [`args`]: the command line, and the config it resolves to (a file or the built-in default, then
//!   the overrides).
//! - here: [`run`] makes the run directory and writes its `config.toml`; `--resume` continues a run
//!   directory instead; `start` trains in one process, or hands the run to [`launch`].
//! - [`launch`]: over processes, the learner and actor processes spawned and supervised (a learner
//!   that died restarted from the newest checkpoint);
//!   [`roles`] are those processes (`hive train-learner` / `hive train-actor`), one file per algorithm.
//! - [`learn`]: the learner's side of any run: metrics, progress, training, the final checkpoint.
//! - [`summary`]: the summary line and `summary.json`; [`budget`]: what a run trains for;
//!   [`exit`]: exit statuses and the resume hint of a run that did not finish.
//!
//! Which algorithm a run trains is [`Algorithm::of`] its config, read once per process.

mod args;
mod budget;
mod exit;
mod launch;
mod learn;
mod roles;
mod summary;

use std::path::Path;

use hive_common::algorithm::Algorithm;
use hive_common::config::{self, Config};
use hive_learner::checkpoint::{self, Checkpoint};

pub use args::{DEFAULT_CONFIG, MAX_LEARNER_RESTARTS, TrainArgs, resolve};
pub use launch::planned_shm;
pub(crate) use launch::{Options as LaunchOptions, learner_line, supervise_run};
#[cfg(feature = "zenoh")]
pub(crate) use roles::ppo_qos;
pub use roles::{ActorRoleArgs, LearnerRoleArgs, actor_role, learner_role};

/// What `--listen` says in a `hive` built without the `zenoh` feature.
pub const NO_ZENOH: &str =
    "remote actors need a hive built with the zenoh feature: cargo build --release --features zenoh";

use crate::run_dir;

/// Run `hive train`; returns the summary JSON line that was printed.
pub fn run(args: &TrainArgs) -> Result<serde_json::Value, String> {
    if let Some(dir) = &args.resume {
        let summary = resume(args, dir)?;
        println!("{summary}");
        return Ok(summary);
    }
    if args.listen.is_some() && !cfg!(feature = "zenoh") {
        return Err(NO_ZENOH.into());
    }
    let cfg = resolve(args)?;
    let algorithm = Algorithm::of(&cfg).map_err(|e| e.to_string())?;
    // Refuse an unknown env before a run directory exists for it.
    // (Only the id: a drone world the single-agent views refuse, e.g. simultaneous moves, is the swarm's.)
    if hive_common::env::registry::entry(&cfg.run.env).is_none() {
        return Err(hive_common::env::UnknownEnv {
            id: cfg.run.env.clone(),
        }
        .to_string());
    }
    launch::check_shm(&cfg)?;
    let dir = run_dir::create(args.run_dir.as_deref(), &cfg.run.name)
        .map_err(|e| format!("cannot create the run directory: {e}"))?;
    summary::write(&dir.join("config.toml"), &cfg.to_toml())?;
    if !args.quiet {
        eprintln!(
            "hive train: {} on {} for {}, seed {}, {} actor {} -> {}",
            algorithm.name(),
            cfg.run.env,
            budget::describe(&cfg, algorithm),
            cfg.run.seed,
            cfg.run.actors,
            match (cfg.run.transport == "processes", cfg.run.actors == 1) {
                (true, true) => "process",
                (true, false) => "processes",
                (false, true) => "thread",
                (false, false) => "threads",
            },
            dir.display()
        );
        // Seed 000's checklist on a short random rollout of its own (it draws nothing the run draws).
        match crate::doctor::rollout(&cfg, crate::doctor::TRAIN_STEPS) {
            Ok(r) => eprintln!(
                "{}",
                crate::doctor::summary_line(&crate::doctor::findings(&cfg, &r))
            ),
            Err(e) => eprintln!("doctor: not checked ({e})"),
        }
    }
    let summary = start(&cfg, algorithm, &dir, args, None)?;
    println!("{summary}");
    Ok(summary)
}

/// `hive train --resume RUN_DIR`: the run's newest checkpoint, its config with the command line's
/// overrides (e.g. another actor count), trained on in the same directory up to `total_steps`.
fn resume(args: &TrainArgs, dir: &Path) -> Result<serde_json::Value, String> {
    let path = checkpoint::latest(dir).map_err(|e| e.to_string())?;
    let ckpt = checkpoint::read(&path).map_err(|e| e.to_string())?;
    let cfg = config::from_str(
        &ckpt.config_toml,
        &path.display().to_string(),
        &args::overrides(args),
    )
    .map_err(|e| e.to_string())?;
    let algorithm = Algorithm::of(&cfg).map_err(|e| e.to_string())?;
    hive_learner::network::id_for(&cfg)
        .and_then(|net| ckpt.check_network(&net))
        .map_err(|e| e.at(&path).to_string())?;
    let (total, key) = budget::resume_total(&cfg, algorithm);
    if ckpt.env_steps >= total {
        return Err(format!(
            "{} already holds {} env steps of the run's {key} = {total}: nothing to resume \
             (give a larger budget with --steps N, or --set drone_train.train_episodes=N for a drone run)",
            path.display(),
            ckpt.env_steps,
        ));
    }
    launch::check_shm(&cfg)?;
    summary::write(&dir.join("config.toml"), &cfg.to_toml())?;
    if !args.quiet {
        eprintln!(
            "hive train: resuming {} from {} at step {} of {}, {} actor {}",
            dir.display(),
            path.display(),
            ckpt.env_steps,
            total,
            cfg.run.actors,
            cfg.run.transport
        );
    }
    start(&cfg, algorithm, dir, args, Some((&path, &ckpt)))
}

/// Train `cfg` (which runs `algorithm`) in the run directory `dir`, fresh or from `resume` (a
/// checkpoint's path and contents); `args` say whether quietly and whether remote actors join.
fn start(
    cfg: &Config,
    algorithm: Algorithm,
    dir: &Path,
    args: &TrainArgs,
    resume: Option<(&Path, &Checkpoint)>,
) -> Result<serde_json::Value, String> {
    let quiet = args.quiet;
    if cfg.run.transport == "processes" {
        let restarts = args.max_learner_restarts.unwrap_or(MAX_LEARNER_RESTARTS);
        let remote = args.listen.as_ref().map(|l| (l.as_str(), args.remote_actors));
        return launch::launch(
            cfg,
            algorithm,
            dir,
            quiet,
            resume.map(|(p, _)| p),
            restarts,
            remote,
        );
    }
    // In one process a signal stops the run between updates (or drone episodes), after a checkpoint.
    crate::signals::install().map_err(|e| format!("installing signal handlers: {e}"))?;
    let stop = &crate::signals::stop_requested;
    // The drone DQN's test reports success rates; the model is also kept as model.f32 for
    // `hive drone-eval`.
    let mut drone_test = None;
    let trained = learn::train_in(
        cfg,
        algorithm,
        dir,
        quiet,
        resume.map(|r| r.1),
        0,
        &mut |cfg, resume, saver, on_update| match algorithm {
            Algorithm::DroneDqn => {
                let t = crate::in_process::train_drone(cfg, resume, saver, stop, on_update)?;
                drone_test = Some((t.eval, t.outcome.final_params.clone()));
                Ok(t.outcome)
            }
            Algorithm::Dqn => crate::in_process::train_dqn(cfg, resume, saver, stop, on_update),
            Algorithm::CmaEs => crate::in_process::train_cmaes(cfg, resume, saver, stop, on_update),
            Algorithm::Ppo | Algorithm::PpoCma => {
                crate::in_process::train_ppo(cfg, resume, saver, stop, on_update)
            }
        },
    );
    let mut summary = match trained {
        Err(e) if crate::signals::stop_requested() => exit::stopped(&e, dir),
        other => other?,
    };
    if let Some((e, params)) = drone_test {
        summary::add_drone_test(&mut summary, dir, &e, &params)?;
    }
    Ok(summary)
}
