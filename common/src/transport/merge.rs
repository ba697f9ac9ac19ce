//! Two sources as one: [`Merged`] receives from both (local actors over shared memory and remote ones
//! over Zenoh, say), publishes every weights version to both, and adds their accounting up. The two
//! must serve disjoint actor ids: each reports only its own actors' totals.

use std::time::{Duration, Instant};

use crate::shm::{LayoutError, RolloutView, TransportError};
use crate::transport::{ActorStats, BatchSource, Received, TransportStats};

/// How long one side is waited on before the other gets its turn: short, so neither waits on an
/// idle partner while batches queue on the other side.
const TURN: Duration = Duration::from_millis(5);

/// A batch of a [`Merged`] source.
pub type MergedBatch<A, B> = Either<<A as BatchSource>::Batch, <B as BatchSource>::Batch>;

pub struct Merged<A, B> {
    pub first: A,
    pub second: B,
    /// Which side is asked first next time, so a busy side cannot starve the other.
    second_first: bool,
}

impl<A: BatchSource, B: BatchSource> Merged<A, B> {
    pub fn new(first: A, second: B) -> Self {
        Merged {
            first,
            second,
            second_first: false,
        }
    }

    fn try_side(
        &mut self,
        second: bool,
        wait: Duration,
        stop: &dyn Fn() -> bool,
    ) -> Result<Option<MergedBatch<A, B>>, TransportError> {
        Ok(if second {
            self.second.recv(wait, stop)?.map(Either::Second)
        } else {
            self.first.recv(wait, stop)?.map(Either::First)
        })
    }
}

/// A batch from one side or the other.
pub enum Either<X, Y> {
    First(X),
    Second(Y),
}

impl<X: Received, Y: Received> Received for Either<X, Y> {
    fn actor_id(&self) -> u32 {
        match self {
            Either::First(b) => b.actor_id(),
            Either::Second(b) => b.actor_id(),
        }
    }
    fn incarnation(&self) -> u64 {
        match self {
            Either::First(b) => b.incarnation(),
            Either::Second(b) => b.incarnation(),
        }
    }
    fn seq(&self) -> u64 {
        match self {
            Either::First(b) => b.seq(),
            Either::Second(b) => b.seq(),
        }
    }
    fn policy_version(&self) -> u64 {
        match self {
            Either::First(b) => b.policy_version(),
            Either::Second(b) => b.policy_version(),
        }
    }
    fn view(&self) -> Result<RolloutView<'_>, LayoutError> {
        match self {
            Either::First(b) => b.view(),
            Either::Second(b) => b.view(),
        }
    }
}

impl<A: BatchSource, B: BatchSource> BatchSource for Merged<A, B> {
    type Batch = MergedBatch<A, B>;

    fn recv(
        &mut self,
        timeout: Duration,
        stop: &dyn Fn() -> bool,
    ) -> Result<Option<Self::Batch>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            let order = [self.second_first, !self.second_first];
            for side in order {
                let left = deadline.saturating_duration_since(Instant::now());
                if let Some(b) = self.try_side(side, left.min(TURN), stop)? {
                    self.second_first = !side;
                    return Ok(Some(b));
                }
            }
            if Instant::now() >= deadline || stop() {
                return Ok(None);
            }
        }
    }

    fn publish_weights_as(
        &mut self,
        params: &[f32],
        spec_hash: u64,
        version: u64,
    ) -> Result<u64, TransportError> {
        self.first.publish_weights_as(params, spec_hash, version)?;
        self.second.publish_weights_as(params, spec_hash, version)
    }

    fn weights_version(&self) -> u64 {
        self.first.weights_version().max(self.second.weights_version())
    }

    fn set_stage(&mut self, stage: u32) {
        self.first.set_stage(stage);
        self.second.set_stage(stage);
    }

    fn stats(&self, closing: bool) -> TransportStats {
        merge_stats(self.first.stats(closing), self.second.stats(closing))
    }

    fn actors_alive(&self) -> usize {
        self.first.actors_alive() + self.second.actors_alive()
    }

    fn final_stats(&mut self, quiet: Duration) -> TransportStats {
        merge_stats(self.first.final_stats(quiet), self.second.final_stats(quiet))
    }
}

/// Both sides' totals, in actor id order (an id both sides report, with nothing from one of them,
/// is added up).
fn merge_stats(a: TransportStats, b: TransportStats) -> TransportStats {
    let mut by_id = std::collections::BTreeMap::<u32, ActorStats>::new();
    for s in a.actors.into_iter().chain(b.actors) {
        let t = by_id.entry(s.actor_id).or_insert(ActorStats {
            actor_id: s.actor_id,
            ..ActorStats::default()
        });
        t.received += s.received;
        t.lost += s.lost;
        t.duplicated += s.duplicated;
        t.stale += s.stale;
        t.refused += s.refused;
        t.incarnations += s.incarnations;
        t.goodbyes += s.goodbyes;
    }
    TransportStats {
        actors: by_id.into_values().collect(),
        foreign: a.foreign + b.foreign,
        first_error: a.first_error.or(b.first_error),
    }
}
