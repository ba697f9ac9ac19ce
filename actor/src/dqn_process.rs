//! `hive train-actor` for DQN: an actor process that never waits for the learner's training. It steps
//! its K envs epsilon-greedily on the newest weights it has, writes `actor_batch_steps` steps of
//! transitions straight into a loaned shared-memory sample and sends it, as long as it has a credit
//! (flow control: at most `credits` batches in flight). Every `actor_refresh_steps` of its env steps
//! it picks up the newest weights (pub/sub with history 1, read in place).

use std::time::Duration;

use hive_common::config::Config;
use hive_common::seed::actor_seed;

use crate::Resume;
use crate::dqn_actor::DqnActor;
use crate::exploration::{Exploration, steps_at_version};
use crate::transport::{RolloutSink, SinkConfig};

/// Run until `stop()` (the supervisor's SIGTERM), then say goodbye; a resumed run passes what its
/// checkpoint holds for this actor (a new run the default). The actor places itself on the
/// epsilon schedule ([`Exploration`]) at the run's env step, estimated as its own env steps times the number of actors
/// (credits keep actors at about the same pace), or what the weights version it acts with says if
/// that is later (a restarted actor's own count starts again at 0).
pub fn run(
    cfg: &Config,
    sink: SinkConfig,
    resume: Resume<'_>,
    stop: &dyn Fn() -> bool,
) -> Result<(), String> {
    let seed = actor_seed(cfg.run.seed, sink.actor_id, sink.incarnation, resume.updates);
    // Env steps per vector step: K envs, or 1 for a drone world (however many of its drones act).
    let k = hive_common::exploration::env_steps_per_vector_step(cfg);
    let explore = Exploration::for_actor(cfg, sink.actor_id as usize, cfg.run.actors);
    // The first incarnation of a resumed run's actor continues from its saved state, if it fits.
    let saved = resume.state.filter(|_| sink.incarnation == 0);
    let (mut actor, refused) = DqnActor::for_run(cfg, seed, saved)?;
    if let Some(e) = refused {
        eprintln!(
            "hive train-actor {}: {e}; its envs start new episodes",
            sink.actor_id
        );
    }
    let steps = cfg.dqn.actor_batch_steps;
    let layout = actor.layout(steps);
    let mut sink = RolloutSink::connect(sink, layout, stop).map_err(|e| e.to_string())?;
    let actors = cfg.run.actors.max(1) as u64;
    let (mut own_steps, mut since_refresh) = (0u64, 0u64);
    // The learner publishes its first weights before it answers hello, so this returns at once.
    if sink.wait_weights(0, stop).map_err(|e| e.to_string())?.is_some() {
        while let Some(mut r) = sink.loan(stop).map_err(|e| e.to_string())? {
            if since_refresh >= cfg.dqn.actor_refresh_steps {
                sink.weights().map_err(|e| e.to_string())?;
                since_refresh = 0;
            }
            let Some((version, params)) = sink.current_weights() else {
                break;
            };
            let at = (own_steps * actors).max(steps_at_version(cfg, version));
            let eps = explore.over_batch(at, k as u64 * actors);
            actor
                .collect(params, steps, eps, &mut r.writer())
                .map_err(|e| e.to_string())?;
            sink.send(r, version).map_err(|e| e.to_string())?;
            own_steps += (steps * k) as u64;
            since_refresh += (steps * k) as u64;
        }
    }
    // The learner may already be gone (it ends the run): do not wait long for its answer.
    sink.goodbye(Duration::from_millis(300))
        .map_err(|e| e.to_string())?;
    Ok(())
}
