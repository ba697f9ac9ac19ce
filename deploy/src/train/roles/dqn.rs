//! The learner and actor roles of a multi-process DQN run.
//!
//! The launcher and supervisor are PPO's ([`crate::train::launch`]); only the roles differ. The
//! learner owns the replay and trains at `train_freq` / `gradient_steps` measured in env steps
//! *received*, publishing weights after every round; actor processes never wait for training (only
//! for credits) and pick up the newest weights every `dqn.actor_refresh_steps` of their env steps.
//!
//! The drone DQN runs the same actor (its world from `[drone]`, the thesis CNN, every acting drone's
//! transition a row, its episodes recorded in the batch) and its own algorithm over the same feed
//! ([`hive_learner::drone::train_on`]), ending with the drone test (success rate).

use std::time::Duration;

use hive_actor::dqn_actor::DqnActor;
use hive_actor::transport::SinkConfig;
use hive_common::algorithm::Algorithm;
use hive_common::config::Config;
use hive_common::shm::Qos;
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
pub(super) fn planned_shm(cfg: &Config) -> Result<(u64, String), String> {
    let (spec, _) = hive_common::network::q_network(cfg)?;
    let n_params = spec.num_params();
    let actor = DqnActor::for_config(cfg, 0)?;
    let payload = actor.layout(cfg.dqn.actor_batch_steps).payload_bytes();
    let what = format!(
        "{} actors x {} samples x {:.1} KiB transition batches, and weights",
        cfg.run.actors,
        qos(cfg).samples_per_actor(),
        payload as f64 / 1024.0
    );
    Ok((qos(cfg).planned_bytes(payload, n_params), what))
}

/// The learner process: replay, training, weights, evaluation, summary line (with the transport's
/// totals: `lost_batches`, `stale_batches`, `rejected_batches`, `duplicated_batches`) and final checkpoint, as the in-process run writes them.
pub(super) fn learner(a: &LearnerRoleArgs, cfg: Config, algorithm: Algorithm) -> Result<(), String> {
    let run = a.run_id()?;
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
    let mut drone_test = None;
    let trained = train_in(
        &cfg,
        algorithm,
        &a.run_dir,
        a.quiet,
        resume.as_ref(),
        a.generation,
        &mut |cfg, resume, saver, on_update| match algorithm {
            Algorithm::DroneDqn => {
                let t = hive_learner::drone::train_on(cfg, &mut feed, resume, saver, on_update)?;
                drone_test = Some((t.eval, t.outcome.final_params.clone()));
                Ok(t.outcome)
            }
            Algorithm::Dqn | Algorithm::Ppo | Algorithm::PpoCma | Algorithm::CmaEs => {
                hive_learner::dqn::train_on(cfg, &mut feed, resume, saver, on_update)
            }
        },
    );
    if trained.is_err() && !crate::signals::stop_requested() {
        return trained.map(drop);
    }
    let stats = feed.final_stats();
    let totals = serde_json::json!({
        "lost_batches": stats.lost(),
        "stale_batches": stats.stale(),
        "rejected_batches": stats.rejected(),
        "duplicated_batches": stats.duplicated(),
    });
    let mut summary = super::with_totals(trained, totals)?;
    if let Some((eval, params)) = drone_test {
        // env_steps counts steps of the drone world, each a transition per acting drone.
        let rows = hive_learner::drone::rows_per_step(&cfg).map_err(|e| e.to_string())? as u64;
        let steps = summary["env_steps"].as_u64().unwrap_or(0);
        summary["drone_env_steps"] = steps.into();
        summary["transitions"] = (steps * rows).into();
        summary::add_drone_test(&mut summary, &a.run_dir, &eval, &params)?;
    }
    summary::save(&summary, &a.run_dir)?;
    println!("{summary}");
    Ok(())
}

/// One actor process: epsilon-greedy (the run's schedule, or Ape-X's rate for this actor) on the
/// newest weights it picked up, transitions straight into loaned samples.
pub(super) fn actor(a: &ActorRoleArgs, cfg: Config) -> Result<(), String> {
    let (spec, _) = hive_common::network::q_network(&cfg)?;
    let sink = SinkConfig {
        run: a.run_id()?,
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
