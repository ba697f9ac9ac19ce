//! The learner and actor roles of a multi-process CMA-ES run: each generation's candidates published
//! as the weights, their scores back from the actor processes over shared memory.

use std::time::Duration;

use hive_actor::transport::SinkConfig;
use hive_common::algorithm::Algorithm;
use hive_common::config::Config;
use hive_common::shm::{Qos, RolloutLayout};
use hive_learner::cmaes_policy::{self, popsize};
use hive_learner::population_feed::PopulationFeed;
use hive_learner::transport::{RolloutSource, SourceConfig};

use super::{ActorRoleArgs, LearnerRoleArgs};
use crate::train::learn::train_in;

/// Shared-memory sizes of a multi-process CMA-ES run: credits per actor (one score each), samples
/// the learner holds (one at a time).
fn qos(cfg: &Config) -> Qos {
    Qos {
        actors: cfg.run.actors,
        credits: 2,
        max_held: 2,
    }
}

/// The shared memory a multi-process CMA-ES run plans to map and what it is: the scores, and a
/// generation's candidates as the weights.
pub(super) fn planned_shm(cfg: &Config) -> Result<(u64, String), String> {
    let net = cmaes_policy::network(cfg).map_err(|e| e.to_string())?;
    let block = popsize(cfg, &net) * net.policy_params().len();
    let payload = RolloutLayout::fitness(cfg.cmaes.episodes).payload_bytes();
    let what = format!(
        "{} actors, candidates {:.1} MiB",
        cfg.run.actors,
        (block * 4) as f64 / 1048576.0
    );
    Ok((qos(cfg).planned_bytes(payload, block), what))
}

/// The learner process: CMA-ES over the shared-memory feed; its summary line adds `lost_batches`,
/// `stale_batches` (scores dropped: a candidate scored twice, or after its generation was told) and
/// `rejected_batches`.
pub(super) fn learner(a: &LearnerRoleArgs, cfg: &Config, algorithm: Algorithm) -> Result<(), String> {
    let run = a.run_id()?;
    let net = cmaes_policy::network(cfg).map_err(|e| e.to_string())?;
    let dim = net.policy_params().len();
    let source = RolloutSource::create(SourceConfig {
        run,
        qos: qos(cfg),
        weights_params: popsize(cfg, &net) * dim,
        max_policy_lag: None,
    })
    .map_err(|e| e.to_string())?;
    let stop = &crate::signals::stop_requested;
    let mut feed = PopulationFeed::new(
        source,
        cfg.run.actors,
        net.spec_hash(),
        dim,
        Duration::from_secs(60),
        stop,
    );
    let resume = a.checkpoint()?;
    let mut summary = train_in(
        cfg,
        algorithm,
        &a.run_dir,
        a.quiet,
        resume.as_ref(),
        a.generation,
        &mut |cfg, resume, saver, on_update| {
            cmaes_policy::train_on(cfg, &net, &mut feed, resume, saver, on_update)
        },
    )?;
    let (lost, dropped) = feed.final_lost_and_dropped();
    summary["lost_batches"] = lost.into();
    summary["stale_batches"] = dropped.into();
    summary["rejected_batches"] = hive_learner::algorithm::FeedStats::rejected(&feed).into();
    // summary.json says what the line says.
    crate::train::summary::save(&summary, &a.run_dir)?;
    println!("{summary}");
    Ok(())
}

/// One actor process: scores candidates, each into a loaned sample.
pub(super) fn actor(a: &ActorRoleArgs, cfg: &Config) -> Result<(), String> {
    let net = cmaes_policy::network(cfg).map_err(|e| e.to_string())?;
    let sink = SinkConfig {
        run: a.run_id()?,
        actor_id: a.id,
        incarnation: a.incarnation,
        credits: qos(cfg).credits,
        connect_timeout: Duration::from_secs(10),
        heartbeat_every: Duration::from_millis(100),
        spec_hash: net.spec_hash(),
    };
    hive_actor::cmaes_actor::run(cfg, sink, &crate::signals::stop_requested)
}
