//! `hive train` with `transport = "processes"`: the shared memory planned before anything exists, one
//! learner and `actors` actor processes spawned (the same binary, in the roles `train-learner` /
//! `train-actor`) and supervised, and the learner's summary line as the run's result.

use std::path::Path;
use std::time::Duration;

use hive_common::algorithm::Algorithm;
use hive_common::config::Config;
use hive_common::shm::RunId;
use hive_common::shm::resources::check_shm_space;

use super::exit::{resume_hint, stopped};
use super::roles;
use crate::supervisor::{Plan, RestartPolicy, StopReason, supervise};

/// Run `cfg` (which runs `algorithm`) over processes in the run directory `dir` and return the
/// learner's summary line. `resume`: the checkpoint the learner continues from (the actors read its
/// update count, to seed their envs anew, and PPO actors its observation statistics). `remote`:
/// where the learner listens for how many remote actors (the last of the run's ids; not spawned here).
pub(super) fn launch(
    cfg: &Config,
    algorithm: Algorithm,
    dir: &Path,
    quiet: bool,
    resume: Option<&Path>,
    remote: Option<(&str, usize)>,
) -> Result<serde_json::Value, String> {
    if !algorithm.runs_over_processes() {
        return Err(format!(
            "transport = \"processes\" does not run algo `{}` yet; run it with transport = \"threads\"",
            algorithm.name()
        ));
    }
    // Size check before anything is created: a full /dev/shm kills with SIGBUS instead of an error.
    let (planned, what) = roles::planned_shm(cfg, algorithm)?;
    check_shm_space(planned, &what).map_err(|e| e.to_string())?;
    crate::signals::install().map_err(|e| format!("installing signal handlers: {e}"))?;

    let run = RunId::generate();
    let mut learner_args = learner_args(&run, dir, quiet, resume);
    let mut local = cfg.run.actors;
    if let Some((listen, n)) = remote {
        learner_args.extend([
            "--listen".into(),
            listen.into(),
            "--remote-actors".into(),
            n.to_string(),
        ]);
        local = local.saturating_sub(n);
    }
    let plan = Plan {
        learner_args,
        actor_args: actor_args(&run, dir, resume),
        run,
        actors: local as u32,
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
        learner_grace: learner_grace(cfg, algorithm),
    };
    let report = supervise(plan, &crate::signals::stop_requested)?;
    let summary = report
        .learner_stdout
        .lines()
        .last()
        .and_then(|l| serde_json::from_str(l).ok());
    match (&report.reason, summary) {
        (StopReason::Finished, Some(s)) => Ok(s),
        (StopReason::Signal, _) => stopped("stopped by a signal; every process ended", dir),
        (StopReason::Fatal(e), _) => Err(format!("the run failed: {e}; {}", resume_hint(dir))),
        (StopReason::Finished, None) => Err("the learner finished without a summary line".into()),
    }
}

/// The learner process's arguments (`hive train-learner …`).
fn learner_args(run: &RunId, dir: &Path, quiet: bool, resume: Option<&Path>) -> Vec<String> {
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
    args
}

/// The arguments of actor `id`'s `incarnation` (`hive train-actor …`), as the supervisor asks for them
/// at every (re)start.
fn actor_args(run: &RunId, dir: &Path, resume: Option<&Path>) -> Box<dyn Fn(u32, u64) -> Vec<String>> {
    let d = dir.display().to_string();
    let run = run.to_string();
    let resumed_from = resume.map(|p| p.display().to_string());
    Box::new(move |id: u32, incarnation: u64| {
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
/// transitions are 45 MB, 9 s more. A config that does not build is refused later; 1.5 s then.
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
