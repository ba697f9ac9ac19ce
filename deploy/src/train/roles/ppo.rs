//! The learner and actor roles of a multi-process PPO run (sync or async): rollouts from the actor
//! processes over shared memory, weights back after every update.

use std::time::Duration;

use hive_actor::ppo_actor::PpoActor;
use hive_actor::transport::SinkConfig;
use hive_common::algorithm::Algorithm;
use hive_common::config::Config;
use hive_common::shm::Qos;
use hive_learner::feed::{RolloutFeed, ShmFeed};
use hive_learner::transport::{RolloutSource, SourceConfig};

use super::{ActorRoleArgs, LearnerRoleArgs};
use crate::train::learn::train_in;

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
pub(super) fn planned_shm(cfg: &Config) -> Result<(u64, String), String> {
    let net = hive_learner::ppo::network(cfg).map_err(|e| e.to_string())?;
    // built as the run's actors are: its layout has room for the largest curriculum stage's state
    let (actor, _) = PpoActor::for_run(cfg, net.clone(), 0, 0, hive_actor::Resume::default())
        .map_err(|e| e.to_string())?;
    let payload = actor.layout(cfg.ppo.n_steps).payload_bytes();
    let what = format!(
        "{} actors x {} samples x {:.1} KiB rollouts, and weights",
        cfg.run.actors,
        qos(cfg).samples_per_actor(),
        payload as f64 / 1024.0
    );
    Ok((qos(cfg).planned_bytes(payload, net.num_params()), what))
}

/// The learner process: PPO over the shared-memory feed; its summary line adds the transport's totals
/// (`lost_batches`, `stale_batches`, `rejected_batches`, `duplicated_batches`).
pub(super) fn learner(a: &LearnerRoleArgs, cfg: &Config, algorithm: Algorithm) -> Result<(), String> {
    let run = a.run_id()?;
    let net = hive_learner::ppo::network(cfg).map_err(|e| e.to_string())?;
    let asynchronous = cfg.ppo.mode == "async";
    let source = RolloutSource::create(SourceConfig {
        run,
        qos: qos(cfg),
        weights_params: net.num_params(),
        // the feed drops stale rollouts itself (the source would drop them unseen), so that their
        // episodes and rewards still count
        max_policy_lag: None,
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
    let resume = a.checkpoint()?;
    let trained = train_in(
        cfg,
        algorithm,
        &a.run_dir,
        a.quiet,
        resume.as_ref(),
        a.generation,
        &mut |cfg, resume, saver, on_update| {
            crate::in_process::learn_from_rollouts(cfg, &net, &mut feed, resume, saver, on_update)
        },
    );
    if trained.is_err() && !crate::signals::stop_requested() {
        return trained.map(drop);
    }
    let (lost, stale) = feed.final_lost_and_stale();
    let totals = serde_json::json!({
        "lost_batches": lost,
        "stale_batches": stale,
        "rejected_batches": feed.rejected(),
        "duplicated_batches": feed.duplicated(),
    });
    let summary = super::with_totals(trained, totals)?;
    // summary.json says what the line says.
    crate::train::summary::save(&summary, &a.run_dir)?;
    println!("{summary}");
    Ok(())
}

/// One actor process: the PPO actor on the newest weights, rollouts straight into loaned samples.
pub(super) fn actor(a: &ActorRoleArgs, cfg: &Config) -> Result<(), String> {
    let net = hive_learner::ppo::network(cfg).map_err(|e| e.to_string())?;
    let sink = SinkConfig {
        run: a.run_id()?,
        actor_id: a.id,
        incarnation: a.incarnation,
        credits: qos(cfg).credits,
        connect_timeout: Duration::from_secs(10),
        heartbeat_every: Duration::from_millis(100),
        spec_hash: net.spec_hash(),
    };
    let ckpt = a.checkpoint()?;
    let resume = crate::in_process::resume_of(ckpt.as_ref(), a.id as usize);
    hive_actor::ppo_process::run(cfg, sink, resume, &crate::signals::stop_requested)
}
