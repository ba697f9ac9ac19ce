//! Where DQN's transitions come from: actor threads in this process over lockstep channels
//! ([`ThreadTransitions`]), or actor processes over shared memory ([`ShmTransitions`]). The actors run
//! one loop either way (`hive_actor::dqn_process::collect_loop`), and both feeds hand the learner the
//! same thing — batches of transitions in the transitions layout ([`RolloutView`]), each stamped with
//! the weights version it was collected with — so the update loop in `dqn.rs` is one piece of code.
//!
//! The difference is who sets the pace. Actor threads collect exactly the steps the learner asks for,
//! with the newest weights (the in-process run is SB3's loop: collect `train_freq`, train). Actor
//! processes never wait for training: they send whatever they collected while they have credits, and
//! pick up new weights every `dqn.actor_refresh_steps`, so their batches lag behind by some versions.

use std::time::{Duration, Instant};

use hive_common::shm::{RolloutView, TransportError};
use hive_common::transport::channels::{ChannelBatch, ChannelSource};
use hive_common::transport::shm::RolloutSource;
use hive_common::transport::{BatchSource, Received, Request};

use crate::LearnError;

/// A source of DQN transitions.
pub trait TransitionFeed {
    /// Number of actors (each explores with its own epsilon under Ape-X).
    fn actors(&self) -> usize;
    /// Make `params` the newest weights, as `version` (above every earlier one).
    fn publish(&mut self, params: &[f32], version: u64) -> Result<(), LearnError>;
    /// Hand the next batches to `ingest`, one call each (at least one batch). The run is at
    /// `env_steps`, and the learner needs `want` more env steps before its next training round: actor
    /// threads collect that many (rounded up to whole vector steps) in one batch each, ingested in
    /// actor order; from actor processes it is every batch that has arrived.
    fn next(
        &mut self,
        env_steps: u64,
        want: u64,
        ingest: &mut dyn FnMut(&RolloutView<'_>) -> Result<(), LearnError>,
    ) -> Result<(), LearnError>;
    /// Batches lost on the way (sent, never received) and dropped as stale, so far.
    fn lost_and_stale(&self) -> (u64, u64);
    /// Batches refused as they arrived, so far.
    fn rejected(&self) -> u64;
    /// Actors alive now, as far as the learner can tell (threads: alive while the run goes on).
    fn actors_alive(&self) -> usize {
        self.actors()
    }
    /// Stamp the weights published from now on with curriculum stage `stage` (DQN's actors keep
    /// their envs: the config refuses a curriculum for DQN).
    fn set_stage(&mut self, stage: u32);
}

/// Actor threads in lockstep over channels (spawned by the composer `hive_deploy::in_process`, so the
/// learner does not depend on the actor crate): each [`TransitionFeed::next`] asks every actor for its
/// share of the steps wanted, from the run's env step, with the newest weights, and ingests the
/// batches in actor order, so a run with any number of actor threads is reproducible. The buffers go
/// to the actors and come back, so no transition is copied.
pub struct ThreadTransitions<'a> {
    source: ChannelSource,
    actors: usize,
    num_envs: usize,
    /// Vector steps an actor's batch has room for.
    max_steps: usize,
    /// Checked once before each collection: a signal ends the run between rounds.
    stop: &'a dyn Fn() -> bool,
    got: Vec<Option<ChannelBatch>>,
}

impl<'a> ThreadTransitions<'a> {
    /// A feed over the learner's end of
    /// [`channels::lockstep`](hive_common::transport::channels::lockstep) with `actors` actors of
    /// `num_envs` rows per vector step and room for `max_steps` vector steps per batch.
    pub fn new(
        source: ChannelSource,
        actors: usize,
        num_envs: usize,
        max_steps: usize,
        stop: &'a dyn Fn() -> bool,
    ) -> ThreadTransitions<'a> {
        ThreadTransitions {
            source,
            actors: actors.max(1),
            num_envs: num_envs.max(1),
            max_steps: max_steps.max(1),
            stop,
            got: Vec::new(),
        }
    }

    /// Vector steps of actor `a` out of `total`: an even share, the first `total % actors` one more.
    fn share(&self, a: usize, total: usize) -> usize {
        (total / self.actors + usize::from(a < total % self.actors)).min(self.max_steps)
    }
}

impl TransitionFeed for ThreadTransitions<'_> {
    fn actors(&self) -> usize {
        self.actors
    }

    fn publish(&mut self, params: &[f32], version: u64) -> Result<(), LearnError> {
        // threads of one process share one network: no spec hash to check
        self.source
            .publish_weights_as(params, 0, version)
            .map(|_| ())
            .map_err(|e| LearnError::Transport(e.to_string()))
    }

    fn set_stage(&mut self, stage: u32) {
        self.source.set_stage(stage);
    }

    /// `want` rounded up to whole vector steps (at least one), shared out among the actors; the
    /// actors step side by side, so each starts at `env_steps`.
    fn next(
        &mut self,
        env_steps: u64,
        want: u64,
        ingest: &mut dyn FnMut(&RolloutView<'_>) -> Result<(), LearnError>,
    ) -> Result<(), LearnError> {
        if (self.stop)() {
            return Err(LearnError::Stopped);
        }
        let transport = |e: TransportError| LearnError::Transport(e.to_string());
        let total = (want as usize).div_ceil(self.num_envs).max(1);
        let mut asked = 0;
        for a in 0..self.actors {
            let steps = self.share(a, total);
            if steps > 0 {
                let r = Request {
                    steps,
                    at_step: env_steps,
                };
                self.source.request(a, r).map_err(transport)?;
                asked += 1;
            }
        }
        self.got.clear();
        self.got.resize_with(self.actors, || None);
        // A thread is never lost and reports its failure: wait as long as it takes (the stop is
        // checked between collections only, so a run stops after whole rounds).
        let mut refused = self.source.refused();
        while asked > 0 {
            let b = self
                .source
                .recv(Duration::from_millis(100), &|| false)
                .map_err(transport)?;
            // a refused batch (counted by the source) answers its request with nothing
            let now_refused = self.source.refused();
            asked -= (now_refused - refused).min(asked as u64) as usize;
            refused = now_refused;
            let Some(b) = b else {
                continue;
            };
            let a = b.actor_id() as usize;
            match self.got.get_mut(a) {
                Some(slot @ None) => {
                    *slot = Some(b);
                    asked = asked.saturating_sub(1);
                }
                _ => return Err(LearnError::Rollout(a, "a batch nobody asked for".into())),
            }
        }
        // Dropping a batch hands its buffer back to its actor.
        for (a, b) in self.got.drain(..).enumerate() {
            if let Some(b) = b {
                ingest(&b.view().map_err(|e| LearnError::Rollout(a, e.to_string()))?)?;
            }
        }
        Ok(())
    }

    fn lost_and_stale(&self) -> (u64, u64) {
        (0, 0) // a channel loses nothing, and every batch is of the newest version
    }

    fn rejected(&self) -> u64 {
        self.source.refused()
    }
}

/// Actors that set their own pace, over a transport (processes over iceoryx2: [`ShmTransitions`]):
/// weights go out to every actor (history 1); [`Self::next`] waits for a batch, then also takes every other batch queued at that moment, and only then ingests
/// and releases them (returning the actors' credits).
///
/// Taking what is queued, not just the first batch, matters because the subscriber serves its
/// publishers in a fixed order: an actor that refilled its queue while the learner trained was served
/// first every time, and another actor's batches grew 20-45 versions old (measured). Holding them
/// until all are taken bounds one call to `actors x credits` batches, as no credit comes back before.
pub struct SourceTransitions<'a, S: BatchSource> {
    source: S,
    spec_hash: u64,
    timeout: Duration,
    stop: &'a dyn Fn() -> bool,
    held: Vec<S::Batch>,
}

/// Actor processes over iceoryx2.
pub type ShmTransitions<'a> = SourceTransitions<'a, RolloutSource>;

impl<'a, S: BatchSource> SourceTransitions<'a, S> {
    /// A feed over `source` (sized with `max_held` >= credits, so every queued batch can be held);
    /// `next` gives up when no batch arrives for `timeout`, or returns [`LearnError::Stopped`] once
    /// `stop()` is true.
    pub fn new(
        source: S,
        spec_hash: u64,
        timeout: Duration,
        stop: &'a dyn Fn() -> bool,
    ) -> SourceTransitions<'a, S> {
        SourceTransitions {
            source,
            spec_hash,
            timeout,
            stop,
            held: Vec::new(),
        }
    }

    pub fn source(&self) -> &S {
        &self.source
    }

    /// The transport's totals at the run's end, complete ([`BatchSource::final_stats`]).
    pub fn final_stats(&mut self) -> hive_common::transport::TransportStats {
        self.source.final_stats(Duration::from_millis(200))
    }
}

impl<S: BatchSource> TransitionFeed for SourceTransitions<'_, S> {
    fn actors(&self) -> usize {
        self.source.stats(false).actors.len()
    }

    fn publish(&mut self, params: &[f32], version: u64) -> Result<(), LearnError> {
        self.source
            .publish_weights_as(params, self.spec_hash, version)
            .map(|_| ())
            .map_err(|e| LearnError::Transport(e.to_string()))
    }

    fn set_stage(&mut self, stage: u32) {
        self.source.set_stage(stage);
    }

    fn next(
        &mut self,
        _env_steps: u64,
        _want: u64,
        ingest: &mut dyn FnMut(&RolloutView<'_>) -> Result<(), LearnError>,
    ) -> Result<(), LearnError> {
        let transport = |e: TransportError| LearnError::Transport(e.to_string());
        let started = Instant::now();
        while self.held.is_empty() {
            if (self.stop)() {
                return Err(LearnError::Stopped);
            }
            if started.elapsed() > self.timeout {
                return Err(LearnError::Transport(format!(
                    "no batch of transitions from any actor within {:.0} s",
                    self.timeout.as_secs_f64()
                )));
            }
            if let Some(b) = self
                .source
                .recv(Duration::from_millis(100), self.stop)
                .map_err(transport)?
            {
                self.held.push(b);
            }
        }
        while let Some(b) = self.source.recv(Duration::ZERO, self.stop).map_err(transport)? {
            self.held.push(b);
        }
        // Dropping a batch releases its sample and returns its actor's credit.
        for b in self.held.drain(..) {
            let a = b.actor_id() as usize;
            ingest(&b.view().map_err(|e| LearnError::Rollout(a, e.to_string()))?)?;
        }
        Ok(())
    }

    fn lost_and_stale(&self) -> (u64, u64) {
        let s = self.source.stats(false);
        (s.lost(), s.stale())
    }

    fn rejected(&self) -> u64 {
        self.source.stats(false).rejected()
    }

    fn actors_alive(&self) -> usize {
        self.source.actors_alive()
    }
}
