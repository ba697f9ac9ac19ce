//! The learner and actor roles of a multi-process PPO run (sync or async): rollouts from the actor
//! processes over shared memory, weights back after every update.

use std::time::Duration;

use hive_actor::ppo_actor::PpoActor;
use hive_actor::transport::SinkConfig;
use hive_common::algorithm::Algorithm;
use hive_common::config::Config;
use hive_common::shm::Qos;
use hive_common::transport::BatchSource;
use hive_learner::feed::{BatchFeed, RolloutFeed};
use hive_learner::transport::{RolloutSource, SourceConfig};

use super::{ActorRoleArgs, LearnerRoleArgs};
use crate::train::learn::train_in;

/// Shared-memory sizes of a multi-process PPO run: credits per actor, samples the learner holds.
fn qos(cfg: &Config) -> Qos {
    qos_of(cfg, cfg.run.actors)
}

/// [`qos`] for `actors` actor processes on this host (a run with remote actors has fewer here).
pub(crate) fn qos_of(_cfg: &Config, actors: usize) -> Qos {
    Qos {
        actors,
        credits: 2,
        // Sync holds one rollout per actor; async may hold every credit's rollout of one actor.
        max_held: actors.max(2),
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

/// The learner process: PPO over the shared-memory feed (and, with `--listen`, remote actors over
/// Zenoh beside it); its summary line adds the transport's totals (`lost_batches`, `stale_batches`,
/// `rejected_batches`, `duplicated_batches`), and with remote actors `remote_actors` and `remote_hosts`.
pub(super) fn learner(a: &LearnerRoleArgs, cfg: &Config, algorithm: Algorithm) -> Result<(), String> {
    let run = a.run_id()?;
    let net = hive_learner::ppo::network(cfg).map_err(|e| e.to_string())?;
    let local = cfg
        .run
        .actors
        .checked_sub(a.remote_actors)
        .filter(|&n| n > 0)
        .ok_or_else(|| {
            format!(
                "{} remote actors leave none of the run's {} actors on the learner's host",
                a.remote_actors, cfg.run.actors
            )
        })?;
    let source = RolloutSource::create(SourceConfig {
        run: run.clone(),
        qos: qos_of(cfg, local),
        weights_params: net.num_params(),
        // the feed drops stale rollouts itself (the source would drop them unseen), so that their
        // episodes and rewards still count
        max_policy_lag: None,
    })
    .map_err(|e| e.to_string())?;
    let summary = match &a.listen {
        None => learn_over(a, cfg, algorithm, &net, source, |_, _| {})?,
        #[cfg(feature = "zenoh")]
        Some(addr) => {
            let remote = remote_source(addr, &run, local, a.remote_actors, cfg)?;
            let merged = hive_common::transport::merge::Merged::new(source, remote);
            learn_over(a, cfg, algorithm, &net, merged, |m, summary| {
                let (hosts, actors) = m.second.joined();
                summary["remote_hosts"] = hosts.into();
                summary["remote_actors"] = actors.into();
            })?
        }
        #[cfg(not(feature = "zenoh"))]
        Some(_) => return Err(crate::train::NO_ZENOH.into()),
    };
    // summary.json says what the line says.
    crate::train::summary::save(&summary, &a.run_dir)?;
    println!("{summary}");
    Ok(())
}

/// The learner's source of remote actors: ids `local..local + remote`, listening at `listen`.
#[cfg(feature = "zenoh")]
fn remote_source(
    listen: &str,
    run: &hive_common::shm::RunId,
    local: usize,
    remote: usize,
    cfg: &Config,
) -> Result<hive_common::transport::zenoh::ZenohSource, String> {
    hive_common::transport::zenoh::ZenohSource::listen(hive_common::transport::zenoh::ZenohSourceConfig {
        run: run.clone(),
        listen: listen.to_string(),
        first_remote: local as u32,
        remote_actors: remote as u32,
        config_toml: cfg.to_toml(),
        max_policy_lag: None,
    })
    .map_err(|e| e.to_string())
}

/// Train over `source` (ids `0..cfg.run.actors`); the summary with the transport's counts, and what
/// `extra` adds from the source.
fn learn_over<S: BatchSource>(
    a: &LearnerRoleArgs,
    cfg: &Config,
    algorithm: Algorithm,
    net: &hive_common::nn::ActorCritic,
    source: S,
    extra: impl FnOnce(&S, &mut serde_json::Value),
) -> Result<serde_json::Value, String> {
    let mut feed = BatchFeed::new(
        source,
        cfg.run.actors,
        net.spec_hash(),
        Duration::from_secs(60),
        &crate::signals::stop_requested,
        (cfg.ppo.mode == "async").then_some(cfg.ppo.max_policy_lag),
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
            crate::in_process::learn_from_rollouts(cfg, net, &mut feed, resume, saver, on_update)
        },
    );
    if trained.is_err() && !crate::signals::stop_requested() {
        return trained;
    }
    let (lost, stale) = feed.final_lost_and_stale();
    let mut totals = serde_json::json!({
        "lost_batches": lost,
        "stale_batches": stale,
        "rejected_batches": feed.rejected(),
        "duplicated_batches": feed.duplicated(),
    });
    extra(&feed.source, &mut totals);
    super::with_totals(trained, totals)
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
