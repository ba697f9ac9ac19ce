//! `hive train` of a DQN config with `transport = "processes"`: the learner and actor roles.
//!
//! The launcher and supervisor are PPO's (`train::launch`); only the roles differ. The learner owns the
//! replay and trains at `train_freq` / `gradient_steps` measured in env steps *received*, publishing
//! weights after every round; actor processes never wait for training (only for credits) and pick up
//! the newest weights every `dqn.actor_refresh_steps` of their env steps.
//!
//! A drone env runs the same loop and actor: both roles read the run's config as
//! [`hive_learner::drone::as_transitions`] turns it into transitions (its world from `[drone]`, the
//! thesis CNN, every drone's transition a row), and the learner ends with the drone test (success rate).

use std::path::Path;
use std::time::Duration;

use hive_actor::dqn_actor::DqnActor;
use hive_actor::dqn_process::Exploration;
use hive_actor::transport::SinkConfig;
use hive_common::config::{self, Config};
use hive_common::shm::{Qos, RunId};
use hive_learner::dqn_feed::ShmTransitions;
use hive_learner::transport::{RolloutSource, SourceConfig};

use crate::train::{ActorRoleArgs, LearnerRoleArgs};

/// Whether the run in `dir` is a DQN run (its resolved config says so).
pub fn is_dqn(dir: &Path) -> bool {
    config::load(&dir.join("config.toml"), &[]).is_ok_and(|c| c.run.algo == "dqn")
}

/// Shared-memory sizes of a multi-process DQN run: two batches in flight per actor, and the learner
/// may hold all of them at once (it takes every queued batch before releasing any, for fairness).
pub fn qos(cfg: &Config) -> Qos {
    Qos {
        actors: cfg.run.actors,
        credits: 2,
        max_held: 2,
    }
}

/// The shared memory a run plans to map and what it is, for the `/dev/shm` check before anything is
/// created.
pub fn planned_shm(cfg: &Config) -> Result<(u64, String), String> {
    let cfg = &as_run(cfg.clone())?;
    let (spec, _) = hive_actor::dqn_actor::network(cfg)?;
    let n_params = spec.num_params();
    let actor = DqnActor::for_config(cfg, 0)?;
    let payload = actor.layout(cfg.dqn.actor_batch_steps).payload_bytes();
    let what = format!(
        "{} actors x {:.2} MiB transition batches",
        cfg.run.actors,
        payload as f64 / 1048576.0
    );
    Ok((qos(cfg).planned_bytes(payload, n_params), what))
}

fn run_config(dir: &Path) -> Result<Config, String> {
    as_run(config::load(&dir.join("config.toml"), &[]).map_err(|e| e.to_string())?)
}

/// The config as both roles run it: a drone config's budget in transitions, others as they are.
fn as_run(cfg: Config) -> Result<Config, String> {
    if hive_learner::drone::is_drone_env(&cfg.run.env) {
        hive_learner::drone::as_transitions(&cfg).map_err(|e| e.to_string())
    } else {
        Ok(cfg)
    }
}

/// The learner process: replay, training, weights, evaluation, summary line (with `lost_batches` and
/// `stale_batches`) and final checkpoint, as the in-process run writes them.
pub fn learner_role(a: &LearnerRoleArgs) -> i32 {
    let res = (|| -> Result<(), String> {
        crate::roles::prologue()?;
        let cfg = run_config(&a.run_dir)?;
        let run = RunId::new(&a.run).map_err(|e| e.to_string())?;
        let (spec, _) = hive_actor::dqn_actor::network(&cfg)?;
        let source = RolloutSource::create(SourceConfig {
            run,
            qos: qos(&cfg),
            weights_params: spec.num_params(),
            max_policy_lag: None,
        })
        .map_err(|e| e.to_string())?;
        let stop = &crate::signals::stop_requested;
        let mut feed = ShmTransitions::new(source, spec.spec_hash(), Duration::from_secs(60), stop);
        let resume = match &a.resume {
            Some(p) => Some(hive_learner::checkpoint::read(p).map_err(|e| e.to_string())?),
            None => None,
        };
        let mut trained = None;
        let mut summary = crate::train::train_in(
            &cfg,
            &a.run_dir,
            a.quiet,
            resume.as_ref(),
            &mut |cfg, resume, saver, on_update| {
                let outcome = hive_learner::dqn::train_on(cfg, &mut feed, resume, saver, on_update)?;
                trained = Some(outcome.final_params.clone());
                Ok(outcome)
            },
        )?;
        let stats = feed.source().stats(false);
        summary["lost_batches"] = stats.lost().into();
        summary["stale_batches"] = stats.stale().into();
        if let (true, Some(params)) = (hive_learner::drone::is_drone_env(&cfg.run.env), trained) {
            // env_steps counts transitions here; the drone world's own steps are that / rows.
            let rows = cfg.run.num_envs as u64;
            summary["transitions"] = summary["env_steps"].clone();
            summary["drone_env_steps"] = (summary["env_steps"].as_u64().unwrap_or(0) / rows).into();
            let eval =
                hive_learner::drone::evaluate_params(&cfg, &spec, &params, cfg.drone_train.eval_episodes)
                    .map_err(|e| e.to_string())?;
            crate::train::add_drone_test(&mut summary, &a.run_dir, &eval, &params)?;
        }
        let path = a.run_dir.join("summary.json");
        std::fs::write(&path, format!("{summary}\n"))
            .map_err(|e| format!("cannot write {}: {e}", path.display()))?;
        println!("{summary}");
        Ok(())
    })();
    crate::train::learner_exit(res)
}

/// One actor process: epsilon-greedy (the run's schedule, or Ape-X's rate for this actor) on the
/// newest weights it picked up, transitions straight into loaned samples.
pub fn actor_role(a: &ActorRoleArgs) -> i32 {
    let res = (|| -> Result<(), String> {
        crate::roles::prologue()?;
        let cfg = run_config(&a.run_dir)?;
        let (spec, _) = hive_actor::dqn_actor::network(&cfg)?;
        let sink = SinkConfig {
            run: RunId::new(&a.run).map_err(|e| e.to_string())?,
            actor_id: a.id,
            incarnation: a.incarnation,
            credits: qos(&cfg).credits,
            connect_timeout: Duration::from_secs(10),
            heartbeat_every: Duration::from_millis(100),
            spec_hash: spec.spec_hash(),
        };
        let epsilon = hive_learner::dqn::exploration(&cfg, a.id as usize, cfg.run.actors);
        let explore = Exploration {
            epsilon: &epsilon,
            steps_at_version: &|v| hive_learner::dqn::steps_at_version(&cfg, v),
        };
        let ckpt = a.checkpoint()?;
        let resume = hive_learner::feed::resume_of(ckpt.as_ref(), a.id as usize);
        hive_actor::dqn_process::run(&cfg, sink, &explore, resume, &crate::signals::stop_requested)
    })();
    crate::train::actor_exit(a.id, res)
}
