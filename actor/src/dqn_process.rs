//! `hive train-actor` for DQN, and the DQN actor loop ([`collect_loop`]) over any transport: the
//! process runs it over the shared-memory sink, an in-process run (`hive_deploy::in_process`) on
//! threads over lockstep channel sinks.
//!
//! An actor process never waits for the learner's training. It steps its K envs epsilon-greedily on
//! the newest weights it has, writes `actor_batch_steps` steps of transitions straight into a loaned
//! shared-memory sample and sends it, as long as it has a credit (flow control: at most `credits`
//! batches in flight). Every `actor_refresh_steps` of its env steps it picks up the newest weights
//! (pub/sub with history 1, read in place). An actor thread in lockstep collects what the learner's
//! request says instead, on the newest weights (SB3's loop: collect `train_freq` steps, train).

use hive_common::config::Config;
use hive_common::transport::{BatchSink, Loaned};

use crate::Resume;
use crate::dqn_actor::DqnActor;
use crate::exploration::{Exploration, steps_at_version};
use crate::transport::SinkConfig;

/// Run until `stop()` (the supervisor's SIGTERM), then say goodbye (following a learner that died to
/// the one restarted in its place, [`crate::reconnect`]); a resumed run passes what its
/// checkpoint holds for this actor (a new run the default, see [`DqnActor::for_run`]).
pub fn run(
    cfg: &Config,
    sink: SinkConfig,
    resume: Resume<'_>,
    stop: &dyn Fn() -> bool,
) -> Result<(), String> {
    let id = sink.actor_id;
    let (mut actor, refused) = DqnActor::for_run(cfg, id, sink.incarnation, resume)?;
    if let Some(e) = refused {
        eprintln!("hive train-actor {id}: {e}; its envs start new episodes");
    }
    let explore = Exploration::for_actor(cfg, id as usize, cfg.run.actors);
    let layout = actor.layout(cfg.dqn.actor_batch_steps);
    crate::reconnect::serve(sink, &layout, stop, &mut |sink| {
        collect_loop(cfg, &mut actor, &explore, sink, stop)
    })
}

/// The actor loop: one batch per credit until `stop()` or the learner closes the transport; the
/// caller says goodbye. The run advances `K x actors` env steps per vector step of this actor (the
/// actors step side by side), which is how its exploration (`explore`, this actor's) reads a batch.
///
/// - A loan with a [`Request`](hive_common::transport::Request) (lockstep): that many vector steps on
///   the newest weights, the first at the run step the request names.
/// - A loan without one (running free): `actor_batch_steps` vector steps on the weights picked up
///   every `actor_refresh_steps` env steps, placed on the schedule at its own env steps times the
///   number of actors (credits keep actors at about the same pace), or what the weights version it
///   acts with says if that is later (a restarted actor's own count starts again at 0).
pub fn collect_loop<S: BatchSink>(
    cfg: &Config,
    actor: &mut DqnActor,
    explore: &Exploration,
    sink: &mut S,
    stop: &dyn Fn() -> bool,
) -> Result<(), String> {
    // Env steps per vector step: K envs, or 1 for a drone world (however many of its drones act).
    let k = hive_common::exploration::env_steps_per_vector_step(cfg) as u64;
    let actors = cfg.run.actors.max(1) as u64;
    let (mut own_steps, mut since_refresh) = (0u64, 0u64);
    // The learner publishes its first weights before it asks for (or answers) anything.
    if sink.wait_weights(0, stop).map_err(|e| e.to_string())?.is_none() {
        return Ok(());
    }
    while let Some(mut r) = sink.loan(stop).map_err(|e| e.to_string())? {
        let request = r.request();
        if request.is_some() || since_refresh >= cfg.dqn.actor_refresh_steps {
            sink.weights().map_err(|e| e.to_string())?;
            since_refresh = 0;
        }
        let Some((version, params)) = sink.current_weights() else {
            break;
        };
        let (steps, at) = match request {
            Some(q) => (q.steps, q.at_step),
            None => (
                cfg.dqn.actor_batch_steps,
                (own_steps * actors).max(steps_at_version(cfg, version)),
            ),
        };
        let epsilon = explore.over_batch(at, k * actors);
        actor
            .collect_beating(params, steps, epsilon, &mut r.writer(), &|| sink.beat_if_due())
            .map_err(|e| e.to_string())?;
        sink.send(r, version).map_err(|e| e.to_string())?;
        own_steps += steps as u64 * k;
        since_refresh += steps as u64 * k;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_sink::CountingSink;
    use hive_common::config;
    use hive_common::network::q_network;
    use hive_common::nn::Gains;

    /// Every vector step of a batch beats, as a PPO rollout's does (a drone world's batch is long).
    #[test]
    fn a_batch_calls_the_heartbeat_at_every_vector_step() {
        let sets = [
            "algo=\"dqn\"".to_string(),
            "dqn.actor_batch_steps=8".to_string(),
            "dqn.actor_refresh_steps=4".to_string(),
        ];
        let cfg = config::from_str("env = \"CartPole-v1\"", "test", &sets).unwrap();
        let (spec, _) = q_network(&cfg).unwrap();
        let (mut actor, _) = DqnActor::for_run(&cfg, 0, 0, Resume::default()).unwrap();
        let explore = Exploration::for_actor(&cfg, 0, 1);
        let layout = actor.layout(cfg.dqn.actor_batch_steps);
        let mut sink = CountingSink::new(layout, spec.init(1, Gains::VALUE), 2);
        collect_loop(&cfg, &mut actor, &explore, &mut sink, &|| false).unwrap();
        assert_eq!(sink.beats_per_batch, vec![8, 8]);
    }
}
