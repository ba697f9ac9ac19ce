//! `hive train-actor`: a PPO actor process. It waits for each new weights version, loans a rollout in
//! shared memory, fills it in place with the policy running directly on the weights sample, and sends
//! it: exactly one rollout per version (sync mode), so the learner sees what the in-process run sees.
//! In async mode it never waits for new weights: each rollout uses the newest it has, and only the
//! credits (rollouts in flight) hold it back.

use std::time::Duration;

use hive_common::config::Config;
use hive_common::normalize::RunningMeanStd;

use crate::ppo_actor::{PpoActor, actor_seed, network};
use crate::transport::{RolloutSink, SinkConfig};

/// Run until `stop()` (the supervisor's SIGTERM), then say goodbye. A resumed run passes the updates
/// its checkpoint had done (0 for a new run: they seed the envs) and the checkpoint's observation
/// statistics (norm_obs), which this actor goes on from; otherwise they start afresh (a restarted
/// actor too, as a new VecNormalize would).
pub fn run(
    cfg: &Config,
    sink: SinkConfig,
    resumed_updates: u64,
    obs_norm: Option<RunningMeanStd>,
    stop: &dyn Fn() -> bool,
) -> Result<(), String> {
    let net = network(cfg).map_err(|e| e.to_string())?;
    let seed = actor_seed(cfg.run.seed, sink.actor_id, sink.incarnation, resumed_updates);
    let mut actor = PpoActor::new(&cfg.run.env, cfg.run.num_envs, seed, net, cfg.ppo.norm_obs)
        .map_err(|e| e.to_string())?;
    if let Some(s) = &obs_norm {
        actor.resume_obs_stats(s);
    }
    let layout = actor.layout(cfg.ppo.n_steps);
    let mut sink = RolloutSink::connect(sink, layout, stop).map_err(|e| e.to_string())?;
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
        let Some((v, params)) = sink.weights().map_err(|e| e.to_string())? else {
            break;
        };
        version = v;
        actor
            .collect(params, cfg.ppo.n_steps, &mut r.writer())
            .map_err(|e| e.to_string())?;
        sink.send(r, version).map_err(|e| e.to_string())?;
    }
    // The learner may already be gone (it ends the run): do not wait long for its answer.
    sink.goodbye(Duration::from_millis(300))
        .map_err(|e| e.to_string())?;
    Ok(())
}
