//! The learner and actor roles of a multi-process DQN run.
//!
//! The launcher and supervisor are PPO's ([`crate::train::launch`]); only the roles differ. The
//! learner owns the replay and trains at `train_freq` / `gradient_steps` measured in env steps
//! *received*, publishing weights after every round; actor processes never wait for training (only
//! for credits) and pick up the newest weights every `dqn.actor_refresh_steps` of their env steps.
//!
//! The drone DQN runs the same loop and actor: both roles read the run's config as
//! [`hive_learner::drone::as_transitions`] turns it into transitions (its world from `[drone]`, the
//! thesis CNN, every drone's transition a row), and the learner ends with the drone test (success rate).

use std::time::Duration;

use hive_actor::dqn_actor::DqnActor;
use hive_actor::transport::SinkConfig;
use hive_common::algorithm::Algorithm;
use hive_common::config::Config;
use hive_common::shm::{Qos, RunId};
use hive_learner::dqn_feed::ShmTransitions;
use hive_learner::transport::{RolloutSource, SourceConfig};

use super::{ActorRoleArgs, LearnerRoleArgs};
use crate::train::learn::train_in;
use crate::train::summary;

/// Shared-memory sizes of a multi-process DQN run: two batches in flight per actor, and the learner
/// may hold all of them at once (it takes every queued batch before releasing any, for fairness).
fn qos(cfg: &Config) -> Qos {
    Qos {
        actors: cfg.run.actors,
        credits: 2,
        max_held: 2,
    }
}

/// The shared memory a run plans to map and what it is, for the `/dev/shm` check before anything is
/// created.
pub(super) fn planned_shm(cfg: &Config, algorithm: Algorithm) -> Result<(u64, String), String> {
    let cfg = &as_run(cfg.clone(), algorithm)?;
    let (spec, _) = hive_common::network::q_network(cfg)?;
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

/// The config as both roles run it: the drone DQN's budget in transitions, plain DQN's as it is.
fn as_run(cfg: Config, algorithm: Algorithm) -> Result<Config, String> {
    match algorithm {
        Algorithm::DroneDqn => hive_learner::drone::as_transitions(&cfg).map_err(|e| e.to_string()),
        Algorithm::Dqn | Algorithm::Ppo => Ok(cfg),
    }
}

/// The learner process: replay, training, weights, evaluation, summary line (with `lost_batches` and
/// `stale_batches`) and final checkpoint, as the in-process run writes them.
pub(super) fn learner(a: &LearnerRoleArgs, cfg: Config, algorithm: Algorithm) -> Result<(), String> {
    let cfg = as_run(cfg, algorithm)?;
    let run = RunId::new(&a.run).map_err(|e| e.to_string())?;
    let (spec, _) = hive_common::network::q_network(&cfg)?;
    let source = RolloutSource::create(SourceConfig {
        run,
        qos: qos(&cfg),
        weights_params: spec.num_params(),
        max_policy_lag: None,
    })
    .map_err(|e| e.to_string())?;
    let stop = &crate::signals::stop_requested;
    let mut feed = ShmTransitions::new(source, spec.spec_hash(), Duration::from_secs(60), stop);
    let resume = a.checkpoint()?;
    let mut trained = None;
    let mut summary = train_in(
        &cfg,
        algorithm,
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
    if let (Algorithm::DroneDqn, Some(params)) = (algorithm, trained) {
        // env_steps counts transitions here; the drone world's own steps are that / rows.
        let rows = cfg.run.num_envs as u64;
        summary["transitions"] = summary["env_steps"].clone();
        summary["drone_env_steps"] = (summary["env_steps"].as_u64().unwrap_or(0) / rows).into();
        let eval = hive_learner::drone::evaluate_params(&cfg, &spec, &params, cfg.drone_train.eval_episodes)
            .map_err(|e| e.to_string())?;
        summary::add_drone_test(&mut summary, &a.run_dir, &eval, &params)?;
    }
    summary::save(&summary, &a.run_dir)?;
    println!("{summary}");
    Ok(())
}

/// One actor process: epsilon-greedy (the run's schedule, or Ape-X's rate for this actor) on the
/// newest weights it picked up, transitions straight into loaned samples.
pub(super) fn actor(a: &ActorRoleArgs, cfg: Config, algorithm: Algorithm) -> Result<(), String> {
    let cfg = as_run(cfg, algorithm)?;
    let (spec, _) = hive_common::network::q_network(&cfg)?;
    let sink = SinkConfig {
        run: RunId::new(&a.run).map_err(|e| e.to_string())?,
        actor_id: a.id,
        incarnation: a.incarnation,
        credits: qos(&cfg).credits,
        connect_timeout: Duration::from_secs(10),
        heartbeat_every: Duration::from_millis(100),
        spec_hash: spec.spec_hash(),
    };
    let ckpt = a.checkpoint()?;
    let resume = crate::in_process::resume_of(ckpt.as_ref(), a.id as usize);
    hive_actor::dqn_process::run(&cfg, sink, resume, &crate::signals::stop_requested)
}
