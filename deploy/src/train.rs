//! `hive train`: resolve the config, make a run directory, train, evaluate, save the final checkpoint
//! (`checkpoints/final.ckpt`), print the summary line.

use std::path::{Path, PathBuf};

use std::time::Duration;

use hive_actor::ppo_actor::PpoActor;
use hive_actor::transport::SinkConfig;
use hive_common::config::{self, Config};
use hive_common::metrics::MetricsLog;
use hive_common::shm::resources::check_shm_space;
use hive_common::shm::{Qos, RunId};
use hive_learner::checkpoint::{self, Checkpoint, Saver};
use hive_learner::feed::{RolloutFeed, ShmFeed};
use hive_learner::transport::{RolloutSource, SourceConfig};
use hive_learner::{LearnError, Outcome, UpdateReport};

use crate::supervisor::{Plan, RestartPolicy, StopReason, supervise};

use crate::progress::Progress;
use crate::run_dir;

/// What `hive train` runs with no config: PPO on CartPole-v1 at rl-zoo's hyper-parameters, with two
/// actor processes of 4 envs each (the same 8 envs as the file's single actor).
pub const DEFAULT_CONFIG: &str = include_str!("../../configs/cartpole-ppo.toml");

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
    /// Actor processes (`--actors N`): sets `actors` and `transport = "processes"`.
    pub actor_processes: Option<usize>,
    /// Envs per actor (`--envs-per-actor K`): sets `num_envs`.
    pub envs_per_actor: Option<usize>,
    /// `--resume RUN_DIR`: continue that run from its newest checkpoint.
    pub resume: Option<PathBuf>,
}

/// Resolve the config a `hive train` would run: the file (or the built-in default), then `--set`,
/// then `--seed` / `--steps`.
pub fn resolve(args: &TrainArgs) -> Result<Config, String> {
    let sets = overrides(args);
    let config = match &args.config {
        Some(path) => config::load(path, &sets),
        None => {
            // The built-in default shows the whole system: two actor processes of 4 envs each.
            let mut all: Vec<String> = ["actors=2", "num_envs=4", "transport=\"processes\""]
                .iter()
                .map(|s| s.to_string())
                .collect();
            all.extend(sets);
            config::from_str(DEFAULT_CONFIG, "cartpole-ppo", &all)
        }
    };
    config.map_err(|e| e.to_string())
}

/// The command line's changes to a config, as `key=value` overrides: `--set`, `--seed`, `--steps`,
/// `--actors`, `--envs-per-actor`.
fn overrides(args: &TrainArgs) -> Vec<String> {
    let mut sets = args.sets.clone();
    if let Some(s) = args.seed {
        sets.push(format!("seed={s}"));
    }
    if let Some(n) = args.steps {
        sets.push(format!("total_steps={n}"));
    }
    if let Some(n) = args.actor_processes {
        sets.push(format!("actors={n}"));
        sets.push("transport=\"processes\"".into());
    }
    if let Some(k) = args.envs_per_actor {
        sets.push(format!("num_envs={k}"));
    }
    sets
}

/// Run `hive train`; returns the summary JSON line that was printed.
pub fn run(args: &TrainArgs) -> Result<serde_json::Value, String> {
    if let Some(dir) = &args.resume {
        let summary = resume(args, dir)?;
        println!("{summary}");
        return Ok(summary);
    }
    let cfg = resolve(args)?;
    // Refuse an unknown env before a run directory exists for it.
    hive_common::env::make(&cfg.run.env).map_err(|e| e.to_string())?;
    let dir = run_dir::create(args.run_dir.as_deref(), &cfg.run.name)
        .map_err(|e| format!("cannot create the run directory: {e}"))?;
    write(&dir.join("config.toml"), &cfg.to_toml())?;
    if !args.quiet {
        eprintln!(
            "hive train: {} on {} for {}, seed {}, {} actor {} -> {}",
            cfg.run.algo,
            cfg.run.env,
            budget(&cfg),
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
    }
    let summary = start(&cfg, &dir, args.quiet, None)?;
    println!("{summary}");
    Ok(summary)
}

/// What a run trains for, as its first line says it: env steps, or for the drone DQN (whose budget is
/// in episodes; `total_steps` only sizes the progress display) its pre-training and training episodes.
fn budget(cfg: &Config) -> String {
    if hive_learner::drone::is_drone_env(&cfg.run.env) && cfg.run.algo == "dqn" {
        let dt = &cfg.drone_train;
        format!(
            "{} pre-training + {} training episodes of {} steps",
            dt.pretrain_episodes, dt.train_episodes, cfg.drone.episode_steps
        )
    } else {
        format!("{} steps", cfg.run.total_steps)
    }
}

/// The env steps the progress display counts to: `total_steps`, but for the in-process drone trainer
/// its training episodes' steps (what its updates report; pre-training is not counted).
fn progress_total(cfg: &Config) -> u64 {
    if hive_learner::drone::is_drone_env(&cfg.run.env)
        && cfg.run.algo == "dqn"
        && cfg.run.transport == "threads"
    {
        cfg.drone_train.train_episodes as u64 * cfg.drone.episode_steps as u64
    } else {
        cfg.run.total_steps
    }
}

/// `hive train --resume RUN_DIR`: the run's newest checkpoint, its config with the command line's
/// overrides (e.g. another actor count), trained on in the same directory up to `total_steps`.
fn resume(args: &TrainArgs, dir: &Path) -> Result<serde_json::Value, String> {
    let path = checkpoint::latest(dir).map_err(|e| e.to_string())?;
    let ckpt = checkpoint::read(&path).map_err(|e| e.to_string())?;
    let cfg = config::from_str(&ckpt.config_toml, &path.display().to_string(), &overrides(args))
        .map_err(|e| e.to_string())?;
    if hive_learner::drone::is_drone_env(&ckpt.env) && cfg.run.transport == "processes" {
        return Err(format!(
            "--resume continues drone runs in one process only; {} is from a run over actor processes \
             (resume it with --set transport=threads, or start it again)",
            path.display()
        ));
    }
    hive_learner::network::id_for(&cfg)
        .and_then(|net| ckpt.check_network(&net))
        .map_err(|e| e.at(&path).to_string())?;
    // The drone trainer's budget is its training episodes (`drone_train.train_episodes`).
    let (total, key) = if hive_learner::drone::is_drone_env(&cfg.run.env) {
        (
            progress_total(&cfg),
            "drone_train.train_episodes x drone.episode_steps",
        )
    } else {
        (cfg.run.total_steps, "total_steps")
    };
    if ckpt.env_steps >= total {
        return Err(format!(
            "{} already holds {} env steps of the run's {key} = {total}: nothing to resume \
             (give a larger budget with --steps N, or --set drone_train.train_episodes=N for a drone run)",
            path.display(),
            ckpt.env_steps,
        ));
    }
    write(&dir.join("config.toml"), &cfg.to_toml())?;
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
    start(&cfg, dir, args.quiet, Some((&path, &ckpt)))
}

/// Train `cfg` in the run directory `dir`, fresh or from `resume` (a checkpoint's path and contents).
fn start(
    cfg: &Config,
    dir: &Path,
    quiet: bool,
    resume: Option<(&Path, &Checkpoint)>,
) -> Result<serde_json::Value, String> {
    if cfg.run.transport == "processes" {
        return launch(cfg, dir, quiet, resume.map(|(p, _)| p));
    }
    // In one process a signal stops the run between updates (or drone episodes), after a checkpoint.
    crate::signals::install().map_err(|e| format!("installing signal handlers: {e}"))?;
    let stop = &crate::signals::stop_requested;
    let drone = hive_learner::drone::is_drone_env(&cfg.run.env) && cfg.run.algo == "dqn";
    // Drone envs: the drone DQN, whose test reports success rates; the model is also kept as
    // model.f32 for `hive drone-eval`.
    let mut drone_test = None;
    let trained = train_in(
        cfg,
        dir,
        quiet,
        resume.map(|r| r.1),
        &mut |cfg, resume, saver, on_update| {
            if drone {
                let t = hive_learner::drone::train_from(cfg, resume, saver, stop, on_update)?;
                drone_test = Some((t.eval, t.outcome.final_params.clone()));
                Ok(t.outcome)
            } else if cfg.run.algo == "dqn" {
                hive_learner::dqn::train_from(cfg, resume, saver, stop, on_update)
            } else {
                hive_learner::ppo::train_from(cfg, resume, saver, stop, on_update)
            }
        },
    );
    let mut summary = match trained {
        Err(e) if crate::signals::stop_requested() => {
            eprintln!("hive train: {e}; {}", resume_hint(dir));
            std::process::exit(crate::signals::exit_code());
        }
        other => other?,
    };
    if let Some((e, params)) = drone_test {
        add_drone_test(&mut summary, dir, &e, &params)?;
    }
    Ok(summary)
}

/// A drone run's test in its summary (also rewritten to `summary.json`), and its model as `model.f32`
/// for `hive drone-eval`.
pub(crate) fn add_drone_test(
    summary: &mut serde_json::Value,
    dir: &Path,
    e: &hive_learner::drone::DroneEval,
    params: &[f32],
) -> Result<(), String> {
    crate::drone_cmd::save_model(dir, params)?;
    summary["success_rate"] = serde_json::json!(e.success_rate);
    summary["reached_rate"] = serde_json::json!(e.reached_rate);
    summary["mean_reward_per_step"] = serde_json::json!(e.mean_reward_per_step);
    write(&dir.join("summary.json"), &format!("{summary}\n"))
}

/// What a stopped or failed run tells the user about continuing it.
fn resume_hint(dir: &Path) -> String {
    match checkpoint::latest(dir).and_then(|p| Ok((checkpoint::read_summary(&p)?, p))) {
        Ok((s, p)) => format!(
            "newest checkpoint {} (step {}); continue with: hive train --resume {}",
            p.display(),
            s.env_steps,
            dir.display()
        ),
        Err(_) => format!("no checkpoint was written in {}", dir.display()),
    }
}

/// A training function: the in-process one, or PPO over the shared-memory feed. It gets the
/// checkpoint to continue from, if any, and the saver for checkpoints during the run.
pub(crate) type Trainer<'a> = dyn FnMut(
        &Config,
        Option<&Checkpoint>,
        &mut Saver,
        &mut dyn FnMut(&UpdateReport),
    ) -> Result<Outcome, LearnError>
    + 'a;

/// The learner's side of a run, whatever the transport: metrics, progress, training, evaluation, and
/// the summary (also written to `summary.json`). A resumed run appends to the run's metrics.
pub(crate) fn train_in(
    cfg: &Config,
    dir: &Path,
    quiet: bool,
    resume: Option<&Checkpoint>,
    train: &mut Trainer<'_>,
) -> Result<serde_json::Value, String> {
    let (mut metrics, wall_offset) = if resume.is_some() {
        MetricsLog::append(dir)
    } else {
        MetricsLog::create(dir).map(|m| (m, 0.0))
    }
    .map_err(|e| e.to_string())?;
    let mut metrics_error = None;
    let mut progress = (!quiet).then(|| Progress::new(progress_total(cfg), "train"));
    let mut on_update = |r: &UpdateReport| {
        if let Err(e) = metrics.log(r.env_steps, wall_offset + r.wall_s, &r.scalars) {
            metrics_error.get_or_insert(e.to_string());
        }
        if let Some(p) = &mut progress {
            use hive_common::metrics::names;
            let sps = r.env_steps as f64 / r.wall_s.max(1e-9);
            let ret = r.mean100.map(|m| format!("{m:.1}")).unwrap_or_else(|| "-".into());
            let mut msg = format!("{sps:.0} steps/s, return (last 100) {ret}");
            // What the trainer reports of the actors (every PPO and DQN update does; other trainers may not).
            let scalar = |name: &str| r.scalars.iter().find(|s| s.0 == name).map(|s| s.1);
            if let Some(lag) = scalar(names::POLICY_LAG) {
                msg.push_str(&format!(", policy lag {lag:.1}"));
            }
            if let Some(alive) = scalar(names::ACTORS_ALIVE) {
                msg.push_str(&format!(", actors alive {alive:.0}"));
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
    let n = outcome.eval_returns.len() as f64;
    let mean = outcome.eval_returns.iter().sum::<f64>() / n.max(1.0);
    let std = (outcome
        .eval_returns
        .iter()
        .map(|r| (r - mean).powi(2))
        .sum::<f64>()
        / n.max(1.0))
    .sqrt();
    if let Some(p) = progress {
        p.finish(&format!("eval return {mean:.1} +- {std:.1} over {n} episodes"));
    }
    let summary = serde_json::json!({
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
        "checkpoint": ckpt_path.display().to_string(),
        "resumed_from_step": resume.map(|c| c.env_steps),
    });
    write(&dir.join("summary.json"), &format!("{summary}\n"))?;
    Ok(summary)
}

/// Shared-memory sizes of a multi-process PPO run: credits per actor, samples the learner holds.
fn qos(cfg: &Config) -> Qos {
    Qos {
        actors: cfg.run.actors,
        credits: 2,
        // Sync holds one rollout per actor; async may hold every credit's rollout of one actor.
        max_held: cfg.run.actors.max(2),
    }
}

/// The shared memory a multi-process PPO run plans to map and what it is.
fn planned_ppo_shm(cfg: &Config) -> Result<(u64, String), String> {
    let net = hive_learner::ppo::network(cfg).map_err(|e| e.to_string())?;
    let actor =
        PpoActor::new(&cfg.run.env, cfg.run.num_envs, 0, net.clone(), false).map_err(|e| e.to_string())?;
    let payload = actor.layout(cfg.ppo.n_steps).payload_bytes();
    let what = format!(
        "{} actors x {:.1} MiB rollouts",
        cfg.run.actors,
        payload as f64 / 1048576.0
    );
    Ok((qos(cfg).planned_bytes(payload, net.num_params()), what))
}

/// `hive train` with `transport = "processes"`: spawn one learner and `actors` actor processes (the
/// same binary, in the roles `train-learner` / `train-actor`), supervise them, and return the
/// learner's summary line. `resume`: the checkpoint the learner continues from (the actors read its
/// update count, to seed their envs anew, and PPO actors its observation statistics).
fn launch(cfg: &Config, dir: &Path, quiet: bool, resume: Option<&Path>) -> Result<serde_json::Value, String> {
    if cfg.run.algo != "ppo" && cfg.run.algo != "dqn" {
        return Err(format!(
            "transport = \"processes\" runs PPO and DQN only so far; algo `{}` runs with transport = \"threads\"",
            cfg.run.algo
        ));
    }
    // Size check before anything is created: a full /dev/shm kills with SIGBUS instead of an error.
    let (planned, what) = if cfg.run.algo == "dqn" {
        crate::train_dqn::planned_shm(cfg)?
    } else {
        planned_ppo_shm(cfg)?
    };
    check_shm_space(planned, &what).map_err(|e| e.to_string())?;
    crate::signals::install().map_err(|e| format!("installing signal handlers: {e}"))?;

    let run = RunId::generate();
    let d = dir.display().to_string();
    let mut learner_args: Vec<String> = vec![
        "train-learner".into(),
        "--run-dir".into(),
        d.clone(),
        "--run".into(),
        run.to_string(),
    ];
    if quiet {
        learner_args.push("--quiet".into());
    }
    if let Some(path) = resume {
        learner_args.extend(["--resume".into(), path.display().to_string()]);
    }
    let resumed_from = resume.map(|p| p.display().to_string());
    let run2 = run.clone();
    let actor_args = Box::new(move |id: u32, incarnation: u64| {
        let v = [
            "train-actor",
            "--run-dir",
            &d,
            "--run",
            &run2.to_string(),
            "--id",
            &id.to_string(),
        ];
        let mut v: Vec<String> = v.iter().map(|s| s.to_string()).collect();
        v.extend(["--incarnation".into(), incarnation.to_string()]);
        if let Some(p) = &resumed_from {
            v.extend(["--resume".into(), p.clone()]);
        }
        v
    });
    let plan = Plan {
        run,
        learner_args,
        actor_args,
        actors: cfg.run.actors as u32,
        restart: RestartPolicy {
            max_restarts: 5,
            initial_backoff: Duration::from_millis(100),
            max_backoff: Duration::from_secs(5),
        },
        heartbeat_timeout: Duration::from_secs(5),
        connect_timeout: Duration::from_secs(10),
        run_for: Duration::from_secs(365 * 86_400),
        learner_finishes: true,
        rss_mark: Duration::from_secs(10),
        cpu_from: Duration::ZERO,
    };
    let report = supervise(plan, &crate::signals::stop_requested)?;
    let summary = report
        .learner_stdout
        .lines()
        .last()
        .and_then(|l| serde_json::from_str(l).ok());
    match (&report.reason, summary) {
        (StopReason::Finished, Some(s)) => Ok(s),
        (StopReason::Signal, _) => {
            eprintln!(
                "hive train: stopped by a signal; every process ended; {}",
                resume_hint(dir)
            );
            std::process::exit(crate::signals::exit_code());
        }
        (StopReason::Fatal(e), _) => Err(format!("the run failed: {e}; {}", resume_hint(dir))),
        (StopReason::Finished, None) => Err("the learner finished without a summary line".into()),
    }
}

/// `hive train-learner`: the learner process of a multi-process run.
#[derive(clap::Args, Debug, Clone)]
pub struct LearnerRoleArgs {
    #[arg(long)]
    pub run_dir: PathBuf,
    #[arg(long)]
    pub run: String,
    /// No progress output.
    #[arg(long)]
    pub quiet: bool,
    /// Continue from this checkpoint.
    #[arg(long)]
    pub resume: Option<PathBuf>,
}

/// `hive train-actor`: one actor process of a multi-process run.
#[derive(clap::Args, Debug, Clone)]
pub struct ActorRoleArgs {
    #[arg(long)]
    pub run_dir: PathBuf,
    #[arg(long)]
    pub run: String,
    #[arg(long)]
    pub id: u32,
    #[arg(long, default_value_t = 0)]
    pub incarnation: u64,
    /// The checkpoint a resumed run continues from: the actor continues from its saved state there,
    /// or (without one) seeds its envs anew by the checkpoint's update count.
    #[arg(long)]
    pub resume: Option<PathBuf>,
}

impl ActorRoleArgs {
    /// The resumed run's checkpoint, if this is one.
    pub(crate) fn checkpoint(&self) -> Result<Option<checkpoint::Checkpoint>, String> {
        self.resume
            .as_ref()
            .map(|p| checkpoint::read(p).map_err(|e| e.to_string()))
            .transpose()
    }
}

fn run_config(dir: &Path) -> Result<Config, String> {
    config::load(&dir.join("config.toml"), &[]).map_err(|e| e.to_string())
}

/// Run the learner role; returns the exit status.
pub fn learner_role(a: &LearnerRoleArgs) -> i32 {
    if crate::train_dqn::is_dqn(&a.run_dir) {
        return crate::train_dqn::learner_role(a);
    }
    let res = (|| -> Result<(), String> {
        crate::roles::prologue()?;
        let cfg = run_config(&a.run_dir)?;
        let run = RunId::new(&a.run).map_err(|e| e.to_string())?;
        let net = hive_learner::ppo::network(&cfg).map_err(|e| e.to_string())?;
        let asynchronous = cfg.ppo.mode == "async";
        let source = RolloutSource::create(SourceConfig {
            run,
            qos: qos(&cfg),
            weights_params: net.num_params(),
            max_policy_lag: asynchronous.then_some(cfg.ppo.max_policy_lag),
        })
        .map_err(|e| e.to_string())?;
        let mut feed = ShmFeed::new(
            source,
            cfg.run.actors,
            net.spec_hash(),
            Duration::from_secs(60),
            &crate::signals::stop_requested,
            asynchronous.then_some(cfg.ppo.max_policy_lag),
        );
        let resume = match &a.resume {
            Some(p) => Some(checkpoint::read(p).map_err(|e| e.to_string())?),
            None => None,
        };
        let summary = train_in(
            &cfg,
            &a.run_dir,
            a.quiet,
            resume.as_ref(),
            &mut |cfg, resume, saver, on_update| {
                hive_learner::ppo::train_on(cfg, &net, &mut feed, resume, saver, on_update)
            },
        )?;
        let (lost, stale) = feed.lost_and_stale();
        let mut summary = summary;
        summary["lost_batches"] = lost.into();
        summary["stale_batches"] = stale.into();
        println!("{summary}");
        Ok(())
    })();
    learner_exit(res)
}

/// Run an actor role; returns the exit status.
pub fn actor_role(a: &ActorRoleArgs) -> i32 {
    if crate::train_dqn::is_dqn(&a.run_dir) {
        return crate::train_dqn::actor_role(a);
    }
    let res = (|| -> Result<(), String> {
        crate::roles::prologue()?;
        let cfg = run_config(&a.run_dir)?;
        let net = hive_learner::ppo::network(&cfg).map_err(|e| e.to_string())?;
        let sink = SinkConfig {
            run: RunId::new(&a.run).map_err(|e| e.to_string())?,
            actor_id: a.id,
            incarnation: a.incarnation,
            credits: qos(&cfg).credits,
            connect_timeout: Duration::from_secs(10),
            heartbeat_every: Duration::from_millis(100),
            spec_hash: net.spec_hash(),
        };
        let ckpt = a.checkpoint()?;
        let resume = hive_learner::feed::resume_of(ckpt.as_ref(), a.id as usize);
        hive_actor::ppo_process::run(&cfg, sink, resume, &crate::signals::stop_requested)
    })();
    actor_exit(a.id, res)
}

/// A learner role's exit status: the signal's after a stop (130 for SIGINT, 0 for SIGTERM), else 0 or 1
/// with the error on stderr.
pub(crate) fn learner_exit(res: Result<(), String>) -> i32 {
    match res {
        Ok(()) => 0,
        Err(e) if crate::signals::stop_requested() => {
            eprintln!("hive train-learner: stopped ({e})");
            crate::signals::exit_code()
        }
        Err(e) => {
            eprintln!("hive train-learner: error: {e}");
            1
        }
    }
}

/// An actor role's exit status: 0, or 1 with the error on stderr.
pub(crate) fn actor_exit(id: u32, res: Result<(), String>) -> i32 {
    res.map_or_else(
        |e| {
            eprintln!("hive train-actor {id}: error: {e}");
            1
        },
        |()| 0,
    )
}

fn round3(x: f64) -> f64 {
    (x * 1000.0).round() / 1000.0
}

fn write(path: &Path, text: &str) -> Result<(), String> {
    std::fs::write(path, text).map_err(|e| format!("cannot write {}: {e}", path.display()))
}
