//! Actor and learner in one process: PPO's actors (`hive_actor`) run their loop
//! ([`ppo_process::collect_loop`], the same as an actor process's) on threads over the channel
//! transport (`hive_common::transport::channels`), the learner reads them through
//! `hive_learner::feed::ThreadFeed`; DQN's actor runs on the thread of
//! `hive_learner::dqn_feed::ThreadTransitions`. Composing them here keeps the learner independent of
//! the actor crate. `hive train` in one process trains through here.

use std::time::Duration;

use hive_actor::Resume;
use hive_actor::dqn_actor::DqnActor;
use hive_actor::exploration::Exploration;
use hive_actor::ppo_actor::PpoActor;
use hive_actor::ppo_process;
use hive_common::algorithm::Algorithm;
use hive_common::config::Config;
use hive_common::exploration::{env_steps_per_vector_step, round_steps};
use hive_common::nn::ActorCritic;
use hive_common::seed::actor_seed;
use hive_common::transport::BatchSink;
use hive_common::transport::channels::{self, ChannelSink};
use hive_learner::checkpoint::{Checkpoint, Saver};
use hive_learner::dqn_feed::{ThreadTransitions, TransitionActor, TransitionFeed};
use hive_learner::feed::ThreadFeed;
use hive_learner::{LearnError, Outcome, UpdateReport, dqn, drone, ppo};

/// Train with the algorithm `cfg.run.algo` names, in one process with no checkpoints: PPO with
/// `cfg.run.actors` actor threads, DQN and the drone DQN with one.
pub fn train(cfg: &Config, on_update: &mut dyn FnMut(&UpdateReport)) -> Result<Outcome, LearnError> {
    match Algorithm::of(cfg).map_err(|e| LearnError::Unsupported(e.to_string()))? {
        Algorithm::DroneDqn => {
            train_drone(cfg, None, &mut Saver::disabled(), &|| false, on_update).map(|t| t.outcome)
        }
        Algorithm::Dqn => train_dqn(cfg, None, &mut Saver::disabled(), &|| false, on_update),
        Algorithm::Ppo => train_ppo(cfg, None, &mut Saver::disabled(), &|| false, on_update),
    }
}

/// PPO with `cfg.run.actors` actor threads, continuing from `resume` if given, with checkpoints
/// through `saver`; when `stop()` turns true (a signal) the run saves a checkpoint and ends with
/// [`LearnError::Stopped`] between updates.
pub fn train_ppo(
    cfg: &Config,
    resume: Option<&Checkpoint>,
    saver: &mut Saver,
    stop: &dyn Fn() -> bool,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<Outcome, LearnError> {
    let net = ppo::network(cfg)?;
    let actors = ppo_actors(cfg, &net, resume)?;
    let layouts: Vec<_> = actors.iter().map(|a| a.layout(cfg.ppo.n_steps)).collect();
    let lag = (cfg.ppo.mode == "async").then_some(cfg.ppo.max_policy_lag);
    // sync: one rollout per actor per version, so one buffer each; async: as over processes
    let credits = if lag.is_some() { 2 } else { 1 };
    let (source, sinks) = channels::connect(&layouts, credits, lag);
    crossbeam::scope(|scope| {
        for (mut actor, sink) in actors.into_iter().zip(sinks) {
            scope.spawn(move |_| run_ppo_actor(cfg, &mut actor, sink));
        }
        // a thread cannot be lost and reports its failure: no reason to give up waiting for it
        let mut feed = ThreadFeed::new(source, cfg.run.actors, net.spec_hash(), Duration::MAX, stop, lag);
        ppo::train_on(cfg, &net, &mut feed, resume, saver, on_update)
        // dropping the feed closes the transport: the actor threads end
    })
    .map_err(|_| LearnError::ActorPanicked)?
}

/// One PPO actor thread: the actor process's loop over a channel sink, ended by the learner closing the
/// transport; a failure reaches the learner through the transport.
fn run_ppo_actor(cfg: &Config, actor: &mut PpoActor, mut sink: ChannelSink) {
    match ppo_process::collect_loop(cfg, actor, &mut sink, &|| false) {
        Ok(()) => drop(sink.goodbye(Duration::ZERO)),
        Err(e) => sink.fail(e),
    }
}

/// DQN with one actor thread (SB3's loop: collect `train_freq` env steps, train), otherwise as
/// [`train_ppo`].
pub fn train_dqn(
    cfg: &Config,
    resume: Option<&Checkpoint>,
    saver: &mut Saver,
    stop: &dyn Fn() -> bool,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<Outcome, LearnError> {
    over_dqn_actor(cfg, resume, stop, &mut |feed| {
        dqn::train_on(cfg, feed, resume, saver, on_update)
    })
}

/// The drone DQN over one actor thread stepping the drone world, as [`train_dqn`]; ends with the
/// drone test (success rate) of the final (or best validated) weights.
pub fn train_drone(
    cfg: &Config,
    resume: Option<&Checkpoint>,
    saver: &mut Saver,
    stop: &dyn Fn() -> bool,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<drone::TrainedDrone, LearnError> {
    over_dqn_actor(cfg, resume, stop, &mut |feed| {
        drone::train_on(cfg, feed, resume, saver, on_update)
    })
}

/// Run `learn` over the feed of one DQN actor thread (lockstep with the learner); the thread ends
/// when it returns.
fn over_dqn_actor<T>(
    cfg: &Config,
    resume: Option<&Checkpoint>,
    stop: &dyn Fn() -> bool,
    learn: &mut dyn FnMut(&mut dyn TransitionFeed) -> Result<T, LearnError>,
) -> Result<T, LearnError> {
    let max_steps = round_steps(cfg);
    let actor = dqn_actor(cfg, max_steps, resume)?;
    let width = env_steps_per_vector_step(cfg);
    crossbeam::scope(|scope| {
        let mut feed = ThreadTransitions::spawn(scope, actor, width, max_steps, stop);
        learn(&mut feed)
        // dropping the feed closes the job channel: the actor thread ends
    })
    .map_err(|_| LearnError::ActorPanicked)?
}

/// The PPO actors of a run, each owning K envs (seeded `seed + 1000 a + i`). In a run resumed from
/// `resume`, each continues from its saved state (see [`PpoActor::for_run`]).
pub fn ppo_actors(
    cfg: &Config,
    net: &ActorCritic,
    resume: Option<&Checkpoint>,
) -> Result<Vec<PpoActor>, LearnError> {
    (0..cfg.run.actors)
        .map(|a| {
            let (actor, refused) = PpoActor::for_run(cfg, net.clone(), a as u32, 0, resume_of(resume, a))?;
            if let Some(e) = refused {
                eprintln!("hive: actor {a}: {e}; its envs start new episodes");
            }
            Ok(actor)
        })
        .collect()
}

/// The DQN actor of an in-process run, with room for `max_steps` vector steps per batch: actor 0 of 1,
/// exploring by the run's schedule at the env step the learner says each batch starts at.
pub fn dqn_actor(
    cfg: &Config,
    max_steps: usize,
    resume: Option<&Checkpoint>,
) -> Result<TransitionActor<'static>, LearnError> {
    let r = resume_of(resume, 0);
    let seed = actor_seed(cfg.run.seed, 0, 0, r.updates);
    let (mut actor, refused) = DqnActor::for_run(cfg, seed, r.state).map_err(LearnError::Unsupported)?;
    if let Some(e) = refused {
        eprintln!("hive: actor 0: {e}; its envs start new episodes");
    }
    let explore = Exploration::for_actor(cfg, 0, 1);
    let k = env_steps_per_vector_step(cfg) as u64;
    Ok(TransitionActor {
        layout: actor.layout(max_steps),
        collect: Box::new(move |params, steps, env_steps, w| {
            actor
                .collect(params, steps, explore.over_batch(env_steps, k), w)
                .map_err(|e| e.to_string())
        }),
    })
}

/// What a checkpoint holds for actor `a` of a resumed run.
pub fn resume_of(c: Option<&Checkpoint>, a: usize) -> Resume<'_> {
    c.map_or_else(Resume::default, |c| Resume {
        updates: c.updates,
        obs_norm: c.obs_norm.as_ref(),
        state: c
            .actor(a as u32)
            .map(|p| p.state.as_slice())
            .filter(|s| !s.is_empty()),
    })
}
