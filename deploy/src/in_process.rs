//! Actor and learner in one process: the actors (`hive_actor`) run their loop (the same as an actor
//! process's: [`ppo_process::collect_loop`], [`dqn_process::collect_loop`]) on threads over the
//! channel transport (`hive_common::transport::channels`; DQN's in lockstep, SB3's pacing), the
//! learner reads them through `hive_learner::feed::ThreadFeed` and
//! `hive_learner::dqn_feed::ThreadTransitions`. Composing them here keeps the learner independent of
//! the actor crate. `hive train` in one process trains through here.

use std::time::Duration;

use hive_actor::Resume;
use hive_actor::dqn_actor::DqnActor;
use hive_actor::exploration::Exploration;
use hive_actor::ppo_actor::PpoActor;
use hive_actor::{cmaes_actor, dqn_process, ppo_process};
use hive_common::algorithm::Algorithm;
use hive_common::config::Config;
use hive_common::exploration::{env_steps_per_vector_step, round_steps};
use hive_common::nn::ActorCritic;
use hive_common::shm::RolloutLayout;
use hive_common::transport::BatchSink;
use hive_common::transport::channels::{self, ChannelSink};
use hive_learner::checkpoint::{Checkpoint, Saver};
use hive_learner::curriculum::Progress;
use hive_learner::dqn_feed::{ThreadTransitions, TransitionFeed};
use hive_learner::feed::{RolloutFeed, ThreadFeed};
use hive_learner::population_feed::PopulationFeed;
use hive_learner::{LearnError, Outcome, UpdateReport, cmaes_policy, dqn, drone, ppo, ppo_cma};

/// Train with the algorithm `cfg.run.algo` names, in one process with no checkpoints: PPO, DQN, the
/// drone DQN and CMA-ES with `cfg.run.actors` actor threads.
pub fn train(cfg: &Config, on_update: &mut dyn FnMut(&UpdateReport)) -> Result<Outcome, LearnError> {
    match Algorithm::of(cfg).map_err(|e| LearnError::Unsupported(e.to_string()))? {
        Algorithm::DroneDqn => {
            train_drone(cfg, None, &mut Saver::disabled(), &|| false, on_update).map(|t| t.outcome)
        }
        Algorithm::Dqn => train_dqn(cfg, None, &mut Saver::disabled(), &|| false, on_update),
        Algorithm::Ppo | Algorithm::PpoCma => {
            train_ppo(cfg, None, &mut Saver::disabled(), &|| false, on_update)
        }
        Algorithm::CmaEs => train_cmaes(cfg, None, &mut Saver::disabled(), &|| false, on_update),
    }
}

/// PPO (or PPO-CMA, on the same actors: [`learn_from_rollouts`]) with `cfg.run.actors` actor threads, continuing from `resume` if given, with checkpoints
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
    // the feed drops stale rollouts itself (the source would drop them unseen), so that their
    // episodes and rewards still count
    let (source, sinks) = channels::connect(&layouts, credits, None);
    crossbeam::scope(|scope| {
        for (mut actor, sink) in actors.into_iter().zip(sinks) {
            scope.spawn(move |_| run_ppo_actor(cfg, &mut actor, sink));
        }
        // a thread cannot be lost and reports its failure: no reason to give up waiting for it
        let mut feed = ThreadFeed::new(source, cfg.run.actors, net.spec_hash(), Duration::MAX, stop, lag);
        learn_from_rollouts(cfg, &net, &mut feed, resume, saver, on_update)
        // dropping the feed closes the transport: the actor threads end
    })
    .map_err(|_| LearnError::ActorPanicked)?
}

/// The learner of a run over PPO's actors and rollout feed: PPO, or PPO-CMA, whose actors are PPO's
/// sampling with its variance network (the actor-critic [`ppo::network`] builds for it).
pub fn learn_from_rollouts(
    cfg: &Config,
    net: &ActorCritic,
    feed: &mut dyn RolloutFeed,
    resume: Option<&Checkpoint>,
    saver: &mut Saver,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<Outcome, LearnError> {
    match Algorithm::of(cfg) {
        Ok(Algorithm::PpoCma) => ppo_cma::train_on(cfg, net, feed, resume, saver, on_update),
        _ => ppo::train_on(cfg, net, feed, resume, saver, on_update),
    }
}

/// One PPO actor thread: the actor process's loop over a channel sink, ended by the learner closing the
/// transport; a failure reaches the learner through the transport.
fn run_ppo_actor(cfg: &Config, actor: &mut PpoActor, mut sink: ChannelSink) {
    match ppo_process::collect_loop(cfg, actor, &mut sink, &|| false) {
        Ok(()) => drop(sink.goodbye(Duration::ZERO)),
        Err(e) => sink.fail(e),
    }
}

/// CMA-ES with `cfg.run.actors` actor threads scoring each generation's candidates (the actor
/// process's loop, [`cmaes_actor::score_loop`], over channel sinks), otherwise as [`train_ppo`]. The
/// strategy sees every candidate's score once, in candidate order, whichever thread scored it: the run
/// is the same as over actor processes.
pub fn train_cmaes(
    cfg: &Config,
    resume: Option<&Checkpoint>,
    saver: &mut Saver,
    stop: &dyn Fn() -> bool,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<Outcome, LearnError> {
    let net = cmaes_policy::network(cfg)?;
    let layouts = vec![RolloutLayout::fitness(cfg.cmaes.episodes); cfg.run.actors];
    let (source, sinks) = channels::connect(&layouts, 2, None);
    let net = &net;
    crossbeam::scope(|scope| {
        for mut sink in sinks {
            scope.spawn(move |_| {
                let (id, actors) = (sink.actor_id(), cfg.run.actors);
                match cmaes_actor::score_loop(cfg, net, id, actors, &mut sink, &|| false) {
                    Ok(()) => drop(sink.goodbye(Duration::ZERO)),
                    Err(e) => sink.fail(e),
                }
            });
        }
        let dim = net.policy_params().len();
        let mut feed = PopulationFeed::new(source, cfg.run.actors, net.spec_hash(), dim, Duration::MAX, stop);
        cmaes_policy::train_on(cfg, net, &mut feed, resume, saver, on_update)
        // dropping the feed closes the transport: the actor threads end
    })
    .map_err(|_| LearnError::ActorPanicked)?
}

/// DQN with `cfg.run.actors` actor threads in lockstep (SB3's loop: collect `train_freq` env steps,
/// shared out among the actors, then train), otherwise as [`train_ppo`]. Each actor is seeded and
/// explores as the actor process of its id would; the learner ingests their batches in actor order,
/// so the same seed gives the same run.
pub fn train_dqn(
    cfg: &Config,
    resume: Option<&Checkpoint>,
    saver: &mut Saver,
    stop: &dyn Fn() -> bool,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<Outcome, LearnError> {
    over_dqn_actors(cfg, resume, stop, &mut |feed| {
        dqn::train_on(cfg, feed, resume, saver, on_update)
    })
}

/// The drone DQN over actor threads stepping the drone world, as [`train_dqn`]; ends with the drone
/// test (success rate) of the final (or best validated) weights.
pub fn train_drone(
    cfg: &Config,
    resume: Option<&Checkpoint>,
    saver: &mut Saver,
    stop: &dyn Fn() -> bool,
    on_update: &mut dyn FnMut(&UpdateReport),
) -> Result<drone::TrainedDrone, LearnError> {
    over_dqn_actors(cfg, resume, stop, &mut |feed| {
        drone::train_on(cfg, feed, resume, saver, on_update)
    })
}

/// Run `learn` over the feed of `cfg.run.actors` DQN actor threads in lockstep with the learner (each
/// round's vector steps shared out among them); the threads end when it returns.
fn over_dqn_actors<T>(
    cfg: &Config,
    resume: Option<&Checkpoint>,
    stop: &dyn Fn() -> bool,
    learn: &mut dyn FnMut(&mut dyn TransitionFeed) -> Result<T, LearnError>,
) -> Result<T, LearnError> {
    // a round's vector steps, shared out: room for the largest share
    let max_steps = round_steps(cfg).div_ceil(cfg.run.actors.max(1));
    let actors = dqn_actors(cfg, resume)?;
    let layouts: Vec<_> = actors.iter().map(|a| a.layout(max_steps)).collect();
    let (source, sinks) = channels::lockstep(&layouts);
    // Env steps per vector step: K envs, or 1 for a drone world.
    let width = env_steps_per_vector_step(cfg);
    crossbeam::scope(|scope| {
        for (mut actor, sink) in actors.into_iter().zip(sinks) {
            scope.spawn(move |_| run_dqn_actor(cfg, &mut actor, sink));
        }
        let mut feed = ThreadTransitions::new(source, cfg.run.actors, width, max_steps, stop);
        learn(&mut feed)
        // dropping the feed closes the transport: the actor threads end
    })
    .map_err(|_| LearnError::ActorPanicked)?
}

/// One DQN actor thread: the actor process's loop over a lockstep channel sink, exploring as the
/// actor process of its id would; otherwise as [`run_ppo_actor`].
fn run_dqn_actor(cfg: &Config, actor: &mut DqnActor, mut sink: ChannelSink) {
    let explore = Exploration::for_actor(cfg, sink.actor_id() as usize, cfg.run.actors);
    match dqn_process::collect_loop(cfg, actor, &explore, &mut sink, &|| false) {
        Ok(()) => drop(sink.goodbye(Duration::ZERO)),
        Err(e) => sink.fail(e),
    }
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

/// The DQN actors of a run, as [`ppo_actors`] (see [`DqnActor::for_run`]).
pub fn dqn_actors(cfg: &Config, resume: Option<&Checkpoint>) -> Result<Vec<DqnActor>, LearnError> {
    (0..cfg.run.actors)
        .map(|a| {
            let (actor, refused) =
                DqnActor::for_run(cfg, a as u32, 0, resume_of(resume, a)).map_err(LearnError::Unsupported)?;
            if let Some(e) = refused {
                eprintln!("hive: actor {a}: {e}; its envs start new episodes");
            }
            Ok(actor)
        })
        .collect()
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
        // a checkpoint whose curriculum does not decode is refused by the learner
        stage: Progress::saved(c)
            .ok()
            .flatten()
            .and_then(|p| p.actors.get(a).copied())
            .unwrap_or(0),
    })
}
