//! Where PPO's rollouts come from: actor threads in this process, or actor processes over shared
//! memory. The threads' transport (job and done channels, buffers as credits) is here; what runs in
//! them, the actor itself, is plugged in by the composer (`hive_deploy::in_process`) as a
//! [`ThreadActor`], so the learner does not depend on the actor crate. Both hand the learner the same thing — one [`RolloutView`] per actor slot of the batch — so
//! the training loop in `ppo.rs` is one piece of code. In sync mode every rollout is from the weights
//! version the learner asked for, one per actor; in async mode (processes only) the slots fill with the
//! oldest rollouts received so far that are at most `max_policy_lag` versions old, from any actor.

use std::sync::Arc;
use std::time::Duration;

use crossbeam::channel;

use hive_common::shm::{OwnedRollout, RolloutLayout, RolloutView, RolloutWriter};

use crate::LearnError;
use crate::transport::{Batch, RolloutSource};

/// A source of one batch of rollouts (one per actor slot) per weights version.
pub trait RolloutFeed {
    /// Number of actors, and of rollouts in one update's batch.
    fn actors(&self) -> usize;
    /// Make `params` the weights of `version`, collect a batch's rollouts, and call
    /// `ingest(slot, view)` for each (sync: slot = actor, in actor order, all of weights `version`).
    fn collect(
        &mut self,
        params: &[f32],
        version: u64,
        ingest: &mut dyn FnMut(usize, &RolloutView<'_>) -> Result<(), LearnError>,
    ) -> Result<(), LearnError>;
    /// Rollouts lost on the way (sent, never received) and dropped as stale, so far.
    fn lost_and_stale(&self) -> (u64, u64);
    /// Actors alive now, as far as the learner can tell (threads: all of them while the run goes on).
    fn actors_alive(&self) -> usize {
        self.actors()
    }
}

/// What the learner sends an actor thread.
enum Job {
    /// Collect one rollout with these weights into this (recycled) buffer.
    Collect {
        params: Arc<Vec<f32>>,
        version: u64,
        buffer: Box<OwnedRollout>,
    },
}

type Done = (usize, Result<Box<OwnedRollout>, String>);

/// Fill one rollout with the given weights (the header is stamped by the feed); an error ends the
/// actor with its message.
pub type CollectRollout<'env> =
    Box<dyn FnMut(&[f32], &mut RolloutWriter<'_>) -> Result<(), String> + Send + 'env>;

/// What one actor thread runs: the layout of its rollouts and the body that fills one.
pub struct ThreadActor<'env> {
    pub layout: RolloutLayout,
    pub collect: CollectRollout<'env>,
}

/// Actor threads writing into ordinary memory in the shared-memory layout. Buffers go to the actor and
/// come back: that is the credit.
pub struct ThreadFeed<'a> {
    jobs: Vec<channel::Sender<Job>>,
    done: channel::Receiver<Done>,
    buffers: Vec<Option<Box<OwnedRollout>>>,
    /// Checked before each update's rollouts: a signal ends the run between updates.
    stop: &'a dyn Fn() -> bool,
}

impl<'a> ThreadFeed<'a> {
    /// Start one thread per actor in `scope` (actor `a` is `actors[a]`); they end when the feed is
    /// dropped.
    pub fn spawn<'env>(
        scope: &crossbeam::thread::Scope<'env>,
        actors: Vec<ThreadActor<'env>>,
        stop: &'a dyn Fn() -> bool,
    ) -> ThreadFeed<'a> {
        let (done_tx, done) = channel::unbounded::<Done>();
        let (mut jobs, mut buffers) = (Vec::new(), Vec::new());
        for (a, actor) in actors.into_iter().enumerate() {
            let (tx, rx) = channel::bounded::<Job>(1);
            jobs.push(tx);
            let ThreadActor { layout, mut collect } = actor;
            buffers.push(Some(Box::new(OwnedRollout::new(&layout))));
            let done_tx = done_tx.clone();
            scope.spawn(move |_| {
                let mut seq = 0;
                while let Ok(Job::Collect {
                    params,
                    version,
                    mut buffer,
                }) = rx.recv()
                {
                    let mut w = buffer.writer(&layout);
                    let h = w.header_mut();
                    (h.actor_id, h.seq, h.policy_version) = (a as u32, seq, version);
                    seq += 1;
                    let result = collect(&params, &mut w).map(|_| buffer);
                    let failed = result.is_err();
                    if done_tx.send((a, result)).is_err() || failed {
                        break;
                    }
                }
            });
        }
        ThreadFeed {
            jobs,
            done,
            buffers,
            stop,
        }
    }
}

impl RolloutFeed for ThreadFeed<'_> {
    fn actors(&self) -> usize {
        self.jobs.len()
    }

    fn collect(
        &mut self,
        params: &[f32],
        version: u64,
        ingest: &mut dyn FnMut(usize, &RolloutView<'_>) -> Result<(), LearnError>,
    ) -> Result<(), LearnError> {
        if (self.stop)() {
            return Err(LearnError::Stopped);
        }
        let shared = Arc::new(params.to_vec());
        for (a, tx) in self.jobs.iter().enumerate() {
            let buffer = self.buffers[a].take().ok_or(LearnError::ActorGone(a))?;
            tx.send(Job::Collect {
                params: shared.clone(),
                version,
                buffer,
            })
            .map_err(|_| LearnError::ActorGone(a))?;
        }
        for _ in 0..self.jobs.len() {
            let (a, r) = self.done.recv().map_err(|_| LearnError::ActorPanicked)?;
            self.buffers[a] = Some(r.map_err(|e| LearnError::Actor(a, e))?);
        }
        for (a, r) in self.buffers.iter().enumerate() {
            let r = r.as_ref().ok_or(LearnError::ActorGone(a))?;
            ingest(a, &r.view().map_err(|e| LearnError::Rollout(a, e.to_string()))?)?;
        }
        Ok(())
    }

    fn lost_and_stale(&self) -> (u64, u64) {
        (0, 0) // a channel loses nothing, and every rollout is of the version asked for
    }
}

/// Actor processes over iceoryx2: publish the weights, then wait (blocking on the source's listener)
/// until every actor delivered a rollout of that version. Rollouts of an older version — from an actor
/// restarted mid-update, say — are released and counted as stale.
pub struct ShmFeed<'a> {
    pub source: RolloutSource,
    pub actors: usize,
    pub spec_hash: u64,
    /// Give up when an update waits longer than this for its rollouts.
    pub timeout: Duration,
    pub stop: &'a dyn Fn() -> bool,
    /// Async mode with this `max_policy_lag` (`None`: sync). An update takes, from every rollout
    /// received so far, the oldest ones (any actors), and keeps the rest for the next update; those
    /// that grow older than the limit while they wait are dropped as stale.
    pub async_max_lag: Option<u64>,
    /// Rollouts released unused: of another version than asked for (sync), grown too old while
    /// waiting (async), or from an actor id beyond the run's. The source counts its own drops.
    stale: u64,
    /// Async mode: rollouts received and not yet trained on.
    pending: Vec<Batch>,
}

impl<'a> ShmFeed<'a> {
    pub fn new(
        source: RolloutSource,
        actors: usize,
        spec_hash: u64,
        timeout: Duration,
        stop: &'a dyn Fn() -> bool,
        async_max_lag: Option<u64>,
    ) -> ShmFeed<'a> {
        ShmFeed {
            source,
            actors,
            spec_hash,
            timeout,
            stop,
            async_max_lag,
            stale: 0,
            pending: Vec::new(),
        }
    }
}

impl RolloutFeed for ShmFeed<'_> {
    fn actors(&self) -> usize {
        self.actors
    }

    fn collect(
        &mut self,
        params: &[f32],
        version: u64,
        ingest: &mut dyn FnMut(usize, &RolloutView<'_>) -> Result<(), LearnError>,
    ) -> Result<(), LearnError> {
        let shm = |e: hive_common::shm::ports::TransportError| LearnError::Transport(e.to_string());
        self.source
            .publish_weights_as(params, self.spec_hash, version)
            .map_err(shm)?;
        if let Some(max_lag) = self.async_max_lag {
            return self.collect_async(version, max_lag, ingest);
        }
        let mut got: Vec<Option<Batch>> = (0..self.actors).map(|_| None).collect();
        let started = std::time::Instant::now();
        while got.iter().any(Option::is_none) {
            if (self.stop)() {
                return Err(LearnError::Stopped);
            }
            if started.elapsed() > self.timeout {
                let missing: Vec<usize> = (0..self.actors).filter(|&a| got[a].is_none()).collect();
                return Err(LearnError::Transport(format!(
                    "no rollout of weights version {version} from actors {missing:?} within {:.0} s",
                    self.timeout.as_secs_f64()
                )));
            }
            let Some(b) = self
                .source
                .recv(Duration::from_millis(100), self.stop)
                .map_err(shm)?
            else {
                continue;
            };
            let a = b.actor_id() as usize;
            if b.policy_version() != version || a >= self.actors || got[a].is_some() {
                self.stale += 1;
                continue; // dropping the batch returns the actor's credit
            }
            got[a] = Some(b);
        }
        for (a, b) in got.iter().enumerate() {
            let b = b.as_ref().ok_or(LearnError::ActorGone(a))?;
            ingest(a, &b.view().map_err(|e| LearnError::Rollout(a, e.to_string()))?)?;
        }
        Ok(())
    }

    fn lost_and_stale(&self) -> (u64, u64) {
        let stats = self.source.stats(false);
        (stats.lost(), self.stale + stats.stale())
    }

    fn actors_alive(&self) -> usize {
        // connected publishers: a crashed actor counts until the supervisor cleaned up its node
        self.source.publishers()
    }
}

impl ShmFeed<'_> {
    /// Why everything queued is taken before any is trained on: iceoryx2 serves a subscriber's
    /// publishers in a fixed order, so taking the first rollout to arrive would always favour the same
    /// actors and let the others' rollouts grow stale in their queues. Oldest first instead (which also
    /// keeps each actor's rollouts in their order).
    fn collect_async(
        &mut self,
        version: u64,
        max_lag: u64,
        ingest: &mut dyn FnMut(usize, &RolloutView<'_>) -> Result<(), LearnError>,
    ) -> Result<(), LearnError> {
        let shm = |e: hive_common::shm::ports::TransportError| LearnError::Transport(e.to_string());
        let started = std::time::Instant::now();
        let mut slot = 0;
        while slot < self.actors {
            while let Some(b) = self.source.recv(Duration::ZERO, self.stop).map_err(shm)? {
                self.hold(b);
            }
            let before = self.pending.len();
            self.pending
                .retain(|b| version.saturating_sub(b.policy_version()) <= max_lag);
            self.stale += (before - self.pending.len()) as u64;
            if let Some(i) = (0..self.pending.len())
                .min_by_key(|&i| (self.pending[i].policy_version(), self.pending[i].seq()))
            {
                let b = self.pending.swap_remove(i);
                let a = b.actor_id() as usize;
                ingest(
                    slot,
                    &b.view().map_err(|e| LearnError::Rollout(a, e.to_string()))?,
                )?;
                slot += 1;
                continue;
            }
            if (self.stop)() {
                return Err(LearnError::Stopped);
            }
            if started.elapsed() > self.timeout {
                return Err(LearnError::Transport(format!(
                    "only {slot} of {} rollouts for weights version {version} within {:.0} s",
                    self.actors,
                    self.timeout.as_secs_f64()
                )));
            }
            // Nothing usable queued: block until the next rollout arrives (taken at the loop's top).
            if let Some(b) = self
                .source
                .recv(Duration::from_millis(100), self.stop)
                .map_err(shm)?
            {
                self.hold(b);
            }
        }
        Ok(())
    }

    /// Keep a received rollout for async training, or release it if no actor of this run sent it.
    fn hold(&mut self, b: Batch) {
        if (b.actor_id() as usize) < self.actors {
            self.pending.push(b);
        } else {
            self.stale += 1;
        }
    }
}
