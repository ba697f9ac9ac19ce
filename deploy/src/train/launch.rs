//! `hive train` with `transport = "processes"`: the shared memory planned before anything exists, one
//! learner and `actors` actor processes spawned (the same binary, in the roles `train-learner` /
//! `train-actor`) and supervised, a learner that died restarted from the newest checkpoint, and the
//! learner's summary line (with the supervisor's restart counts) as the run's result. `hive soak`
//! supervises the same processes with faults and a time limit ([`supervise_run`]).

use std::path::Path;
use std::time::Duration;

use hive_common::algorithm::Algorithm;
use hive_common::config::Config;
use hive_common::shm::RunId;
use hive_common::shm::resources::check_shm_space;
use hive_learner::checkpoint;

use super::exit::{resume_hint, stopped};
use super::{roles, summary};
use crate::supervisor::{LearnerRestart, Plan, RestartPolicy, StopReason, SupervisorReport, supervise_with};

/// An actor's or the learner's restarts: exponential back-off from 0.1 s to 5 s, up to 5 of them.
const RESTARTS: RestartPolicy = RestartPolicy {
    max_restarts: 5,
    initial_backoff: Duration::from_millis(100),
    max_backoff: Duration::from_secs(5),
};

/// How a launch is supervised beyond the defaults of `hive train`.
pub(crate) struct Options {
    /// Restarts of a learner that died (0: its death ends the run).
    pub max_learner_restarts: u32,
    /// Stop the run this long after every actor said hello (`None`: when the learner finishes).
    pub run_for: Option<Duration>,
    /// When to take the RSS mark that `hive soak` compares the end with.
    pub rss_mark: Duration,
    pub chaos: Option<crate::chaos::Schedule>,
    /// `--listen ADDR` with this many remote actors (the last of the run's ids; not spawned here).
    pub remote: Option<(String, usize)>,
}

impl Default for Options {
    fn default() -> Self {
        Options {
            max_learner_restarts: RESTARTS.max_restarts,
            run_for: None,
            rss_mark: Duration::from_secs(10),
            chaos: None,
            remote: None,
        }
    }
}

/// Run `cfg` (which runs `algorithm`) over processes in the run directory `dir` and return the
/// learner's summary line, with `learner_restarts` and `actor_restarts` added (also to
/// `summary.json`). `resume`: the checkpoint the learner continues from (the actors read its update
/// count, to seed their envs anew, and PPO actors its observation statistics). `remote`: where the
/// learner listens for how many remote actors (the last of the run's ids; not spawned here).
pub(super) fn launch(
    cfg: &Config,
    algorithm: Algorithm,
    dir: &Path,
    quiet: bool,
    resume: Option<&Path>,
    max_learner_restarts: u32,
    remote: Option<(&str, usize)>,
) -> Result<serde_json::Value, String> {
    let options = Options {
        max_learner_restarts,
        remote: remote.map(|(addr, n)| (addr.to_string(), n)),
        ..Options::default()
    };
    let report = supervise_run(cfg, algorithm, dir, quiet, resume, options, &mut |_| {})?;
    let summary = learner_line(&report);
    match (&report.reason, summary) {
        (StopReason::Finished, Some(mut s)) => {
            s["learner_restarts"] = report.learner_restarts.into();
            s["actor_restarts"] = report.restarts.into();
            summary::save(&s, dir)?;
            Ok(s)
        }
        (StopReason::Signal, _) => stopped("stopped by a signal; every process ended", dir),
        (StopReason::Fatal(e), _) => Err(format!("the run failed: {e}; {}", resume_hint(dir))),
        (StopReason::Finished, None) => Err("the learner finished without a summary line".into()),
    }
}

/// The last JSON line the (last) learner printed: its summary, or the totals of a stopped one.
pub(crate) fn learner_line(report: &SupervisorReport) -> Option<serde_json::Value> {
    report
        .learner_stdout
        .lines()
        .last()
        .and_then(|l| serde_json::from_str(l).ok())
}

/// Plan the run's shared memory, then spawn and supervise its processes until the learner finishes,
/// `options.run_for` passes, a signal comes or the run fails; `on_tick` as in
/// [`supervise_with`].
pub(crate) fn supervise_run(
    cfg: &Config,
    algorithm: Algorithm,
    dir: &Path,
    quiet: bool,
    resume: Option<&Path>,
    options: Options,
    on_tick: &mut dyn FnMut(&crate::supervisor::Tick),
) -> Result<SupervisorReport, String> {
    if !algorithm.runs_over_processes() {
        return Err(format!(
            "transport = \"processes\" does not run algo `{}` yet; run it with transport = \"threads\"",
            algorithm.name()
        ));
    }
    crate::signals::install().map_err(|e| format!("installing signal handlers: {e}"))?;

    let run = RunId::generate();
    let remote = options.remote.clone();
    let learner_args = learner_args(&run, dir, quiet, resume, remote.as_ref());
    let local = cfg
        .run
        .actors
        .saturating_sub(remote.as_ref().map_or(0, |(_, n)| *n));
    let plan = Plan {
        learner_args,
        actor_args: actor_args(&run, dir, resume),
        learner_restart: (options.max_learner_restarts > 0).then(|| LearnerRestart {
            policy: RestartPolicy {
                max_restarts: options.max_learner_restarts,
                ..RESTARTS
            },
            args: restarted_learner_args(&run, dir, quiet, remote),
        }),
        run,
        actors: local as u32,
        restart: RESTARTS,
        heartbeat_timeout: Duration::from_secs(5),
        connect_timeout: Duration::from_secs(10),
        run_for: options.run_for.unwrap_or(Duration::from_secs(365 * 86_400)),
        learner_finishes: true,
        rss_mark: options.rss_mark,
        cpu_from: Duration::ZERO,
        learner_grace: learner_grace(cfg, algorithm),
        chaos: options.chaos,
    };
    supervise_with(plan, &crate::signals::stop_requested, on_tick)
}

/// The shared memory `cfg` plans to map (bytes, what they are) when it runs over processes; `None`
/// when it maps none (over threads, or an algorithm that runs only there). `hive config shm` prints
/// what the check asks of it, and the deploy files size `/dev/shm` by that.
pub fn planned_shm(cfg: &Config) -> Result<Option<(u64, String)>, String> {
    let algorithm = Algorithm::of(cfg).map_err(|e| e.to_string())?;
    if cfg.run.transport != "processes" || !algorithm.runs_over_processes() {
        return Ok(None);
    }
    roles::planned_shm(cfg, algorithm).map(Some)
}

/// Refuse a run whose shared memory does not fit into free `/dev/shm`, before anything of it exists
/// (run directory, processes, shared memory): a full `/dev/shm` kills with SIGBUS instead of an error.
pub(super) fn check_shm(cfg: &Config) -> Result<(), String> {
    match planned_shm(cfg)? {
        Some((planned, what)) => check_shm_space(planned, &what).map_err(|e| e.to_string()),
        None => Ok(()),
    }
}

/// The learner process's arguments (`hive train-learner …`).
fn learner_args(
    run: &RunId,
    dir: &Path,
    quiet: bool,
    resume: Option<&Path>,
    remote: Option<&(String, usize)>,
) -> Vec<String> {
    let mut args: Vec<String> = vec![
        "train-learner".into(),
        "--run-dir".into(),
        dir.display().to_string(),
        "--run".into(),
        run.to_string(),
    ];
    if quiet {
        args.push("--quiet".into());
    }
    if let Some(path) = resume {
        args.extend(["--resume".into(), path.display().to_string()]);
    }
    if let Some((listen, n)) = remote {
        args.extend([
            "--listen".into(),
            listen.clone(),
            "--remote-actors".into(),
            n.to_string(),
        ]);
    }
    args
}

/// The arguments of the learner the supervisor starts in `generation` after one died: the run's
/// newest checkpoint resumed, in that generation's services.
fn restarted_learner_args(
    run: &RunId,
    dir: &Path,
    quiet: bool,
    remote: Option<(String, usize)>,
) -> Box<dyn Fn(u32) -> Result<Vec<String>, String>> {
    let (run, dir) = (run.clone(), dir.to_path_buf());
    Box::new(move |generation: u32| {
        let newest = checkpoint::latest(&dir).map_err(|e| format!("no checkpoint to restart from: {e}"))?;
        let mut args = learner_args(&run, &dir, quiet, Some(&newest), remote.as_ref());
        args.extend(["--generation".into(), generation.to_string()]);
        Ok(args)
    })
}

/// The arguments of actor `id`'s `incarnation` (`hive train-actor …`) connecting to the learner's
/// `generation`, as the supervisor asks for them at every (re)start.
fn actor_args(run: &RunId, dir: &Path, resume: Option<&Path>) -> Box<dyn Fn(u32, u64, u32) -> Vec<String>> {
    let d = dir.display().to_string();
    let run = run.to_string();
    let resumed_from = resume.map(|p| p.display().to_string());
    Box::new(move |id: u32, incarnation: u64, generation: u32| {
        let mut v: Vec<String> = [
            "train-actor",
            "--run-dir",
            &d,
            "--run",
            &run,
            "--id",
            &id.to_string(),
        ]
        .iter()
        .map(|s| s.to_string())
        .collect();
        v.extend(["--incarnation".into(), incarnation.to_string()]);
        if generation > 0 {
            v.extend(["--generation".into(), generation.to_string()]);
        }
        if let Some(p) = &resumed_from {
            v.extend(["--resume".into(), p.clone()]);
        }
        v
    })
}

/// The learner's time from SIGTERM to SIGKILL: 1.5 s for the update under way, plus its stop
/// checkpoint at a pessimistic 5 MB/s (bincode's two passes, the section copies, CRC-32C, write and
/// fsync on a loaded host: 20 MB/s, 8.5 s for a 3M-transition replay, was too little on 2 busy cores). The
/// checkpoint is the network's four vectors (weights, Adam's two moments, DQN's target) and, with
/// `dqn.checkpoint_replay`, the replay, which for a large buffer is nearly all of it: 1M CartPole
/// transitions are 45 MB, 9 s more. Measured (issue 15): a 3M-transition CartPole replay's 115 MB stop
/// checkpoint took 4.1-5.3 s from SIGTERM to the exit at load 12 on 2 cores, against the 29 s given
/// (tests/tests/train_processes.rs checks it). A config that does not build is refused later; 1.5 s then.
pub(super) fn learner_grace(cfg: &Config, algorithm: Algorithm) -> Duration {
    let net = hive_learner::network::id_for(cfg).map_or(0, |n| n.num_params as u64 * 16);
    let replay = match algorithm {
        Algorithm::Dqn | Algorithm::DroneDqn if cfg.dqn.checkpoint_replay => {
            let obs = hive_learner::dqn::network(cfg).map_or(0, |(spec, _)| spec.input_size() as u64);
            let prioritized = cfg.replay.kind.starts_with("prioritized");
            let buffers: u64 = if cfg.replay.kind.ends_with("bucketed") {
                3
            } else {
                1
            };
            // Two f32 observations, a varint action (at most 9 bytes), an f32 reward, a flag; a
            // prioritized slot adds its sum-tree leaf and inner node (2 × f64) and a greedy action.
            let row = 8 * obs + 9 + 4 + 1 + if prioritized { 16 + 5 } else { 0 };
            buffers * cfg.dqn.buffer_size as u64 * row
        }
        _ => 0,
    };
    Duration::from_millis(1500) + Duration::from_secs_f64((net + replay) as f64 / 5e6)
}
