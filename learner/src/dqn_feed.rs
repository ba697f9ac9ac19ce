//! Where DQN's transitions come from: an actor thread in this process, or actor processes over shared
//! memory (the thread's body, the actor, is plugged in by `hive_deploy::in_process` as a
//! [`TransitionActor`]). Both hand the learner the same thing — batches of transitions in the transitions layout
//! ([`RolloutView`]), each stamped with the weights version it was collected with — so the update loop
//! in `dqn.rs` is one piece of code.
//!
//! The difference is who sets the pace. The actor thread collects exactly the steps the learner asks
//! for, with the newest weights (the in-process run is SB3's loop: collect `train_freq`, train). Actor
//! processes never wait for training: they send whatever they collected while they have credits, and
//! pick up new weights every `dqn.actor_refresh_steps`, so their batches lag behind by some versions.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam::channel;

use hive_common::shm::{OwnedRollout, RolloutLayout, RolloutView, RolloutWriter};

use hive_common::shm::TransportError;
use hive_common::transport::shm::RolloutSource;
use hive_common::transport::{BatchSource, Received};

use crate::LearnError;

/// A source of DQN transitions.
pub trait TransitionFeed {
    /// Number of actors (each explores with its own epsilon under Ape-X).
    fn actors(&self) -> usize;
    /// Make `params` the newest weights, as `version` (above every earlier one).
    fn publish(&mut self, params: &[f32], version: u64) -> Result<(), LearnError>;
    /// Hand the next batches to `ingest`, one call each (at least one batch). The run is at
    /// `env_steps`, and the learner needs `want` more env steps before its next training round: an
    /// actor thread collects that many (rounded up to whole vector steps) in one batch; from actor
    /// processes it is every batch that has arrived.
    fn next(
        &mut self,
        env_steps: u64,
        want: u64,
        ingest: &mut dyn FnMut(&RolloutView<'_>) -> Result<(), LearnError>,
    ) -> Result<(), LearnError>;
    /// Batches lost on the way (sent, never received) and dropped as stale, so far.
    fn lost_and_stale(&self) -> (u64, u64);
    /// Actors alive now, as far as the learner can tell (a thread: alive while the run goes on).
    fn actors_alive(&self) -> usize {
        self.actors()
    }
}

/// What the learner sends the actor thread.
struct Job {
    params: Arc<Vec<f32>>,
    version: u64,
    steps: usize,
    env_steps: u64,
    buffer: Box<OwnedRollout>,
}

/// Fill one batch with `steps` vector steps on the given weights, the run being at env step
/// `env_steps` when it starts (the header is stamped by the feed); an error ends the actor.
pub type CollectTransitions<'env> =
    Box<dyn FnMut(&[f32], usize, u64, &mut RolloutWriter<'_>) -> Result<(), String> + Send + 'env>;

/// What the actor thread runs: the layout of its batches (room for the feed's `max_steps`) and the
/// body that fills one.
pub struct TransitionActor<'env> {
    pub layout: RolloutLayout,
    pub collect: CollectTransitions<'env>,
}

/// One actor thread with `num_envs` envs writing into ordinary memory in the shared-memory layout; the
/// buffer goes to the thread and comes back.
pub struct ThreadTransitions<'a> {
    jobs: channel::Sender<Job>,
    done: channel::Receiver<Result<Box<OwnedRollout>, String>>,
    buffer: Option<Box<OwnedRollout>>,
    params: Arc<Vec<f32>>,
    version: u64,
    num_envs: usize,
    max_steps: usize,
    /// Checked before each batch: a signal ends the run between rounds.
    stop: &'a dyn Fn() -> bool,
}

impl<'a> ThreadTransitions<'a> {
    /// Start the thread of `actor` (`num_envs` rows per vector step, room for `max_steps` vector steps
    /// per batch) in `scope`; it ends when the feed is dropped.
    pub fn spawn<'env>(
        scope: &crossbeam::thread::Scope<'env>,
        actor: TransitionActor<'env>,
        num_envs: usize,
        max_steps: usize,
        stop: &'a dyn Fn() -> bool,
    ) -> ThreadTransitions<'a> {
        let TransitionActor { layout, mut collect } = actor;
        let buffer = Some(Box::new(OwnedRollout::new(&layout)));
        let (jobs, job_rx) = channel::bounded::<Job>(1);
        let (done_tx, done) = channel::bounded(1);
        scope.spawn(move |_| {
            let mut seq = 0;
            while let Ok(mut job) = job_rx.recv() {
                let mut w = job.buffer.writer(&layout);
                let h = w.header_mut();
                (h.actor_id, h.seq, h.policy_version) = (0, seq, job.version);
                seq += 1;
                let result = collect(&job.params, job.steps, job.env_steps, &mut w).map(|_| job.buffer);
                let failed = result.is_err();
                if done_tx.send(result).is_err() || failed {
                    break;
                }
            }
        });
        ThreadTransitions {
            jobs,
            done,
            buffer,
            params: Arc::new(Vec::new()),
            version: 0,
            num_envs,
            max_steps,
            stop,
        }
    }
}

impl TransitionFeed for ThreadTransitions<'_> {
    fn actors(&self) -> usize {
        1
    }

    fn publish(&mut self, params: &[f32], version: u64) -> Result<(), LearnError> {
        self.params = Arc::new(params.to_vec());
        self.version = version;
        Ok(())
    }

    fn next(
        &mut self,
        env_steps: u64,
        want: u64,
        ingest: &mut dyn FnMut(&RolloutView<'_>) -> Result<(), LearnError>,
    ) -> Result<(), LearnError> {
        if (self.stop)() {
            return Err(LearnError::Stopped);
        }
        let steps = (want as usize).div_ceil(self.num_envs).clamp(1, self.max_steps);
        let buffer = self.buffer.take().ok_or(LearnError::ActorGone(0))?;
        let job = Job {
            params: self.params.clone(),
            version: self.version,
            steps,
            env_steps,
            buffer,
        };
        self.jobs.send(job).map_err(|_| LearnError::ActorGone(0))?;
        let buffer = self
            .done
            .recv()
            .map_err(|_| LearnError::ActorPanicked)?
            .map_err(|e| LearnError::Actor(0, e))?;
        let result = buffer
            .view()
            .map_err(|e| LearnError::Rollout(0, e.to_string()))
            .and_then(|v| ingest(&v));
        self.buffer = Some(buffer);
        result
    }

    fn lost_and_stale(&self) -> (u64, u64) {
        (0, 0) // a channel loses nothing, and every batch is of the newest version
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

    fn actors_alive(&self) -> usize {
        self.source.actors_alive()
    }
}
