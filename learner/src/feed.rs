//! Where PPO's rollouts come from: one feed, [`BatchFeed`], over either end of the transport seam
//! ([`BatchSource`]): actor processes over shared memory ([`ShmFeed`]) or actor threads in this process
//! over channels ([`ThreadFeed`], spawned by the composer `hive_deploy::in_process`, so the learner
//! does not depend on the actor crate). Both hand the learner the same thing — one [`RolloutView`] per
//! actor slot of the batch — so the training loop in `ppo.rs` is one piece of code. In sync mode every
//! rollout is from the weights version the learner asked for, one per actor; in async mode the slots
//! fill with the oldest rollouts received so far that are at most `max_policy_lag` versions old, from
//! any actor.

use std::time::Duration;

use hive_common::shm::{RolloutView, TransportError};
use hive_common::transport::channels::ChannelSource;
use hive_common::transport::shm::RolloutSource;
use hive_common::transport::{BatchSource, Received};

use crate::LearnError;

/// Where a feed hands its batches: `Some(slot)` to train on in that slot of the update's batch, `None`
/// for one dropped unused as stale, whose episodes and rewards still count.
pub type Ingest<'a> = dyn FnMut(Option<usize>, &RolloutView<'_>) -> Result<(), LearnError> + 'a;

/// A source of one batch of rollouts (one per actor slot) per weights version.
pub trait RolloutFeed {
    /// Number of actors, and of rollouts in one update's batch.
    fn actors(&self) -> usize;
    /// Make `params` the weights of `version`, collect a batch's rollouts, and call
    /// `ingest(Some(slot), view)` for each (sync: slot = actor, in actor order, all of weights
    /// `version`), and `ingest(None, view)` for each rollout of a run's actor dropped as stale.
    fn collect(&mut self, params: &[f32], version: u64, ingest: &mut Ingest<'_>) -> Result<(), LearnError>;
    /// Rollouts lost on the way (sent, never received) and dropped as stale, so far.
    fn lost_and_stale(&self) -> (u64, u64);
    /// Rollouts refused as they arrived, so far.
    fn rejected(&self) -> u64;
    /// Actors alive now, as far as the learner can tell (threads: all of them while the run goes on).
    fn actors_alive(&self) -> usize {
        self.actors()
    }
    /// Stamp the weights of the collections to come with curriculum stage `stage`.
    fn set_stage(&mut self, stage: u32);
}

/// Rollouts over a transport: publish the weights, then wait (blocking in the source) until every
/// actor delivered a rollout of that version. Rollouts of an older version — from an actor restarted
/// mid-update, say — are released and counted as stale.
pub struct BatchFeed<'a, S: BatchSource> {
    pub source: S,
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
    pending: Vec<S::Batch>,
}

/// Actor processes over iceoryx2.
pub type ShmFeed<'a> = BatchFeed<'a, RolloutSource>;

/// Actor threads over channels; the buffers travel to the actor and back, so no rollout is copied.
pub type ThreadFeed<'a> = BatchFeed<'a, ChannelSource>;

impl<'a, S: BatchSource> BatchFeed<'a, S> {
    pub fn new(
        source: S,
        actors: usize,
        spec_hash: u64,
        timeout: Duration,
        stop: &'a dyn Fn() -> bool,
        async_max_lag: Option<u64>,
    ) -> BatchFeed<'a, S> {
        BatchFeed {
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

impl<S: BatchSource> RolloutFeed for BatchFeed<'_, S> {
    fn actors(&self) -> usize {
        self.actors
    }

    fn collect(&mut self, params: &[f32], version: u64, ingest: &mut Ingest<'_>) -> Result<(), LearnError> {
        let transport = |e: TransportError| LearnError::Transport(e.to_string());
        self.source
            .publish_weights_as(params, self.spec_hash, version)
            .map_err(transport)?;
        if let Some(max_lag) = self.async_max_lag {
            return self.collect_async(version, max_lag, ingest);
        }
        let mut got: Vec<Option<S::Batch>> = (0..self.actors).map(|_| None).collect();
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
                .map_err(transport)?
            else {
                continue;
            };
            let a = b.actor_id() as usize;
            if a >= self.actors || got[a].is_some() {
                self.stale += 1;
                continue; // dropping the batch returns the actor's credit
            }
            if b.policy_version() != version {
                // of another version (an actor restarted mid-update): its episodes still count
                self.stale += 1;
                ingest(
                    None,
                    &b.view().map_err(|e| LearnError::Rollout(a, e.to_string()))?,
                )?;
                continue;
            }
            got[a] = Some(b);
        }
        for (a, b) in got.iter().enumerate() {
            let b = b.as_ref().ok_or(LearnError::ActorGone(a))?;
            ingest(
                Some(a),
                &b.view().map_err(|e| LearnError::Rollout(a, e.to_string()))?,
            )?;
        }
        Ok(())
    }

    fn lost_and_stale(&self) -> (u64, u64) {
        let stats = self.source.stats(false);
        (stats.lost(), self.stale + stats.stale())
    }

    fn rejected(&self) -> u64 {
        self.source.stats(false).rejected()
    }

    fn actors_alive(&self) -> usize {
        self.source.actors_alive()
    }

    fn set_stage(&mut self, stage: u32) {
        self.source.set_stage(stage);
    }
}

impl<S: BatchSource> BatchFeed<'_, S> {
    /// Lost and stale rollouts at the run's end, complete ([`BatchSource::final_stats`]): what the
    /// summary reports.
    pub fn final_lost_and_stale(&mut self) -> (u64, u64) {
        let stats = self.source.final_stats(Duration::from_millis(200));
        (stats.lost(), self.stale + stats.stale())
    }

    /// Rollouts received twice (counted, dropped).
    pub fn duplicated(&self) -> u64 {
        self.source.stats(false).duplicated()
    }

    /// Why everything queued is taken before any is trained on: iceoryx2 serves a subscriber's
    /// publishers in a fixed order, so taking the first rollout to arrive would always favour the same
    /// actors and let the others' rollouts grow stale in their queues. Oldest first instead (which also
    /// keeps each actor's rollouts in their order).
    fn collect_async(
        &mut self,
        version: u64,
        max_lag: u64,
        ingest: &mut Ingest<'_>,
    ) -> Result<(), LearnError> {
        let transport = |e: TransportError| LearnError::Transport(e.to_string());
        let started = std::time::Instant::now();
        let mut slot = 0;
        while slot < self.actors {
            while let Some(b) = self.source.recv(Duration::ZERO, self.stop).map_err(transport)? {
                self.hold(b);
            }
            // Too old to train on: dropped, oldest first (each actor's in its order), after their
            // episodes and rewards are counted.
            while let Some(i) = (0..self.pending.len())
                .filter(|&i| version.saturating_sub(self.pending[i].policy_version()) > max_lag)
                .min_by_key(|&i| (self.pending[i].policy_version(), self.pending[i].seq()))
            {
                let b = self.pending.swap_remove(i);
                self.stale += 1;
                let a = b.actor_id() as usize;
                ingest(
                    None,
                    &b.view().map_err(|e| LearnError::Rollout(a, e.to_string()))?,
                )?;
            }
            if let Some(i) = (0..self.pending.len())
                .min_by_key(|&i| (self.pending[i].policy_version(), self.pending[i].seq()))
            {
                let b = self.pending.swap_remove(i);
                let a = b.actor_id() as usize;
                ingest(
                    Some(slot),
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
                .map_err(transport)?
            {
                self.hold(b);
            }
        }
        Ok(())
    }

    /// Keep a received rollout for async training, or release it if no actor of this run sent it.
    fn hold(&mut self, b: S::Batch) {
        if (b.actor_id() as usize) < self.actors {
            self.pending.push(b);
        } else {
            self.stale += 1;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hive_common::shm::{ColumnKind, DType, ObsFormat, RolloutLayout};
    use hive_common::transport::BatchSink;
    use hive_common::transport::Loaned;
    use hive_common::transport::channels;

    /// Async: a rollout grown older than max_policy_lag is not trained on, but handed over as dropped
    /// (its episodes and rewards count), before the fresh one fills the slot; both are counted.
    #[test]
    fn a_stale_rollout_is_handed_over_as_dropped_before_the_fresh_one_is_trained_on() {
        let obs = ObsFormat {
            len: 4,
            dtype: DType::F32,
        };
        let (mut source, mut sinks) = channels::connect(&[RolloutLayout::ppo(2, 1, obs, 1)], 2, None);
        source.publish_weights_as(&[0.0], 0, 1).unwrap();
        let sink = &mut sinks[0];
        let never = &|| false;
        for (version, reward) in [(1, 7.0), (3, 1.0)] {
            let mut r = sink.loan(never).unwrap().expect("a credit");
            r.writer().ppo_mut().rewards.fill(reward);
            sink.send(r, version).unwrap();
        }
        let mut feed = ThreadFeed::new(source, 1, 0, Duration::from_secs(5), never, Some(1));
        let mut handed = Vec::new();
        feed.collect(&[0.0], 3, &mut |slot, view| {
            handed.push((slot, view.f32s(ColumnKind::Rewards).unwrap()[0]));
            Ok(())
        })
        .unwrap();
        assert_eq!(handed, vec![(None, 7.0), (Some(0), 1.0)]);
        assert_eq!(feed.lost_and_stale(), (0, 1));
    }
}
