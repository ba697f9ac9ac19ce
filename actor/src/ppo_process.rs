//! `hive train-actor`: a PPO actor process. It waits for each new weights version, loans a rollout in
//! shared memory, fills it in place with the policy running directly on the weights sample, and sends
//! it: exactly one rollout per version (sync mode), so the learner sees what the in-process run sees.
//! In async mode it never waits for new weights: each rollout uses the newest it has, and only the
//! credits (rollouts in flight) hold it back. Weights of another curriculum stage than its envs' make
//! it rebuild its envs for that stage first ([`PpoActor::enter_stage`]).
//!
//! [`collect_loop`] is that loop over any transport: the process runs it over the shared-memory sink,
//! an in-process run (`hive_deploy::in_process`) on threads over channel sinks.

use hive_common::config::Config;
use hive_common::network::actor_critic;
use hive_common::transport::shm::SinkConfig;
use hive_common::transport::{BatchSink, Loaned};

use crate::Resume;
use crate::ppo_actor::PpoActor;

/// Run until `stop()` (the supervisor's SIGTERM), then say goodbye; a learner that died is followed
/// to the one restarted in its place ([`crate::reconnect`]). A resumed run passes what its
/// checkpoint holds for this actor (see [`PpoActor::for_run`]; a new run passes the default).
pub fn run(
    cfg: &Config,
    sink: SinkConfig,
    resume: Resume<'_>,
    stop: &dyn Fn() -> bool,
) -> Result<(), String> {
    let net = actor_critic(cfg)?;
    let (mut actor, refused) =
        PpoActor::for_run(cfg, net, sink.actor_id, sink.incarnation, resume).map_err(|e| e.to_string())?;
    if let Some(e) = refused {
        eprintln!(
            "hive train-actor {}: {e}; its envs start new episodes",
            sink.actor_id
        );
    }
    let layout = actor.layout(cfg.ppo.n_steps);
    crate::reconnect::serve(sink, &layout, stop, &mut |sink| {
        collect_loop(cfg, &mut actor, sink, stop)
    })
}

/// The actor loop: one rollout per weights version (sync), or one per credit on the newest weights
/// (async, `ppo.mode = "async"`), until `stop()` or the learner closes the transport. The caller says
/// goodbye.
pub fn collect_loop<S: BatchSink>(
    cfg: &Config,
    actor: &mut PpoActor,
    sink: &mut S,
    stop: &dyn Fn() -> bool,
) -> Result<(), String> {
    let asynchronous = cfg.ppo.mode == "async";
    let mut version = 0;
    // Sync: wait for a version newer than the last rollout's. Async: only for the first weights.
    while sink
        .wait_weights(if asynchronous { 0 } else { version }, stop)
        .map_err(|e| e.to_string())?
        .is_some()
    {
        let Some(mut r) = sink.loan(stop).map_err(|e| e.to_string())? else {
            break;
        };
        let Some((v, _)) = sink.weights().map_err(|e| e.to_string())? else {
            break;
        };
        // Weights of another curriculum stage: first the envs of that stage.
        if sink.stage() != actor.stage() {
            actor.enter_stage(cfg, sink.stage()).map_err(|e| e.to_string())?;
        }
        let Some((_, params)) = sink.current_weights() else {
            break;
        };
        version = v;
        // The sink lends the weights and beats meanwhile: a rollout may outlast the heartbeat deadline.
        actor
            .collect_beating(params, cfg.ppo.n_steps, &mut r.writer(), &|| sink.beat_if_due())
            .map_err(|e| e.to_string())?;
        sink.send(r, version).map_err(|e| e.to_string())?;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::test_sink::CountingSink;
    use hive_common::config;

    /// A rollout beats at every step: the sink (here counting, in a process rate-limited by time)
    /// keeps the supervisor's deadline however long the rollout takes.
    #[test]
    fn a_rollout_calls_the_heartbeat_at_every_step() {
        let sets = ["ppo.n_steps=16", "num_envs=2", "ppo.minibatch_size=8"].map(String::from);
        let cfg = config::from_str("env = \"CartPole-v1\"", "test", &sets).unwrap();
        let net = actor_critic(&cfg).unwrap();
        let params = net.init(1);
        let (mut actor, _) = PpoActor::for_run(&cfg, net, 0, 0, Resume::default()).unwrap();
        let mut sink = CountingSink::new(actor.layout(cfg.ppo.n_steps), params, 1);
        collect_loop(&cfg, &mut actor, &mut sink, &|| false).unwrap();
        assert_eq!(sink.beats_per_batch, vec![16]);
    }
}
