//! The transport seam: batches go up from actors to the learner, weights come down, with credits as
//! flow control and accounting per actor.
//!
//! - [`BatchSource`] is the learner's end: receive the next batch ([`Received`]: a validated
//!   [`RolloutView`] with its sender's actor id, incarnation, seq and policy version; dropping it
//!   returns the credit), publish weights (params, spec hash, version), and say what was lost, stale
//!   or is alive.
//! - [`BatchSink`] is the actor's end: loan a batch buffer ([`Loaned`]), send it, read the newest
//!   weights, heartbeat, say goodbye.
//! - A lockstep learner (in-process DQN, SB3's pacing) also says with each credit what to collect
//!   ([`Request`]); actors that run free (every other case) get none and choose for themselves.
//!
//! Three implementations: [`shm`] (iceoryx2 between processes), [`channels`] (crossbeam channels
//! between threads of one process) and, with the `zenoh` feature, `zenoh` (actors on other hosts:
//! the learner's source, and the bridge a remote host runs between its local actors and the learner).
//! The learner's feeds and the actor loops are written once over the two traits; [`merge`] makes one
//! source of two (local shared memory and remote Zenoh batches together).

pub(crate) mod account;
pub mod channels;
pub mod merge;
pub mod shm;
#[cfg(feature = "zenoh")]
pub mod zenoh;

use std::time::Duration;

use crate::shm::{LayoutError, RolloutView, RolloutWriter, TransportError};

/// One batch received by the learner. Dropping it releases the buffer and returns the actor's credit.
pub trait Received {
    fn actor_id(&self) -> u32;
    fn incarnation(&self) -> u64;
    fn seq(&self) -> u64;
    /// The weights version the actor acted with.
    fn policy_version(&self) -> u64;
    /// The validated rollout, read in place.
    fn view(&self) -> Result<RolloutView<'_>, LayoutError>;
}

/// The learner's end of a transport.
pub trait BatchSource {
    type Batch: Received;
    /// The next batch, blocking up to `timeout`; `None` on timeout or when `stop()` turns true.
    fn recv(
        &mut self,
        timeout: Duration,
        stop: &dyn Fn() -> bool,
    ) -> Result<Option<Self::Batch>, TransportError>;
    /// Publish `params` as weights `version`, which must be above every version published before (a
    /// resumed learner goes on numbering from its checkpoint's updates).
    fn publish_weights_as(
        &mut self,
        params: &[f32],
        spec_hash: u64,
        version: u64,
    ) -> Result<u64, TransportError>;
    fn weights_version(&self) -> u64;
    /// Stamp the weights published from now on with curriculum stage `stage` (0 until this is
    /// called): actors rebuild their envs for the stage of the weights they act with.
    fn set_stage(&mut self, stage: u32);
    /// Current totals; `closing` also counts batches reported sent that never arrived as lost (use it
    /// at the end of a run, when nothing is in flight any more).
    fn stats(&self, closing: bool) -> TransportStats;
    /// Actors alive now, as far as the learner can tell.
    fn actors_alive(&self) -> usize;

    /// The run's totals at its end, complete: the batches still queued are taken and held (so no
    /// credit goes back and no actor sends more) until none arrives for `quiet`, and then a batch an
    /// actor reported sent (heartbeat, goodbye) that never arrived counts as lost, beside the gaps in
    /// the sequence numbers. `hive train` and `hive bench` both end with this count. If taking a batch
    /// fails, the gaps alone are counted (a batch still queued is never called lost).
    fn final_stats(&mut self, quiet: Duration) -> TransportStats
    where
        Self: Sized,
    {
        let mut held = Vec::new();
        let complete = loop {
            match self.recv(quiet, &|| false) {
                Ok(Some(b)) => held.push(b),
                Ok(None) => break true,
                Err(_) => break false,
            }
        };
        let stats = self.stats(complete);
        drop(held);
        stats
    }
}

/// One loaned batch buffer: fill it through its writer, then [`BatchSink::send`] it.
pub trait Loaned {
    fn writer(&mut self) -> RolloutWriter<'_>;
    /// What the learner asked this batch to hold, when it sets the pace (lockstep); `None`: the actor
    /// runs free and decides.
    fn request(&self) -> Option<Request> {
        None
    }
}

/// A lockstep learner's order for one batch: `steps` vector steps, the first at the run's env step
/// `at_step` (where the actor stands on the exploration schedule).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Request {
    pub steps: usize,
    pub at_step: u64,
}

/// The actor's end of a transport.
pub trait BatchSink {
    type Loan: Loaned;
    /// Wait for a credit, then loan a batch buffer; `None` when `stop()` became true (or the learner
    /// closed the transport) while waiting.
    fn loan(&mut self, stop: &dyn Fn() -> bool) -> Result<Option<Self::Loan>, TransportError>;
    /// Send a filled batch, stamped with this actor's identity, the next sequence number and the
    /// weights version it acted with.
    fn send(&mut self, r: Self::Loan, policy_version: u64) -> Result<(), TransportError>;
    /// Receive the newest weights (version, flat parameters), if any were published.
    fn weights(&mut self) -> Result<Option<(u64, &[f32])>, TransportError>;
    /// The weights last picked up by [`BatchSink::weights`], without receiving newer ones.
    fn current_weights(&self) -> Option<(u64, &[f32])>;
    /// The curriculum stage the current weights were published for (0 before any).
    fn stage(&self) -> u32;
    /// Wait until weights newer than `after` arrive and return their version; `None` when `stop()`
    /// became true (or the learner closed the transport) first.
    fn wait_weights(&mut self, after: u64, stop: &dyn Fn() -> bool) -> Result<Option<u64>, TransportError>;
    /// Send a heartbeat if one is due. Rate-limited by time inside the sink, so an actor calls it
    /// freely (every step of a long rollout: a [`Beat`]); `&self`, so it can while the policy reads
    /// the weights the sink lends ([`BatchSink::current_weights`]).
    fn beat_if_due(&self) -> Result<(), TransportError>;
    /// Tell the learner this actor stops and wait (up to `timeout`) until it released every batch.
    fn goodbye(self, timeout: Duration) -> Result<Goodbye, TransportError>
    where
        Self: Sized;
}

/// What a long rollout calls every step so the supervisor does not take a busy actor for a hung
/// one: usually `&|| sink.beat_if_due()`; `&|| Ok(())` where nothing watches (tests, evaluation).
pub type Beat<'a> = &'a dyn Fn() -> Result<(), TransportError>;

/// What the goodbye handshake achieved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Goodbye {
    pub sent: u64,
    pub consumed: u64,
    /// The learner confirmed it released every batch (false: it did not answer in time).
    pub acked: bool,
}

/// Per-actor totals over all incarnations.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct ActorStats {
    pub actor_id: u32,
    pub received: u64,
    pub lost: u64,
    pub duplicated: u64,
    pub stale: u64,
    pub refused: u64,
    pub incarnations: u64,
    pub goodbyes: u64,
}

/// Totals of a run, as reported at the end.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct TransportStats {
    pub actors: Vec<ActorStats>,
    /// Samples whose header names no known actor (counted, dropped).
    pub foreign: u64,
    /// First validation error seen, for the report.
    pub first_error: Option<String>,
}

impl TransportStats {
    pub fn lost(&self) -> u64 {
        self.actors.iter().map(|a| a.lost).sum()
    }

    /// Batches received again (a sequence number already seen).
    pub fn duplicated(&self) -> u64 {
        self.actors.iter().map(|a| a.duplicated).sum()
    }

    /// Batches dropped for being older than `max_policy_lag`.
    pub fn stale(&self) -> u64 {
        self.actors.iter().map(|a| a.stale).sum()
    }

    /// Batches refused as they arrived (failed validation, non-finite values, a policy version or
    /// sequence number no actor could have sent), and those naming no actor of the run.
    pub fn rejected(&self) -> u64 {
        self.actors.iter().map(|a| a.refused).sum::<u64>() + self.foreign
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::cell::Cell;
    use std::rc::Rc;

    /// A source of one actor that reported `reported` batches sent, of which `queued` still wait to be
    /// taken; the rest never arrived. Each batch held keeps a credit: the actor sends one more per
    /// batch released, as a real one would while credits come back.
    struct Fake {
        received: u64,
        queued: u64,
        reported: u64,
        released: Rc<Cell<u64>>,
    }

    struct FakeBatch(Rc<Cell<u64>>);

    impl Drop for FakeBatch {
        fn drop(&mut self) {
            self.0.set(self.0.get() + 1);
        }
    }

    impl Received for FakeBatch {
        fn actor_id(&self) -> u32 {
            0
        }
        fn incarnation(&self) -> u64 {
            0
        }
        fn seq(&self) -> u64 {
            0
        }
        fn policy_version(&self) -> u64 {
            0
        }
        fn view(&self) -> Result<RolloutView<'_>, LayoutError> {
            Err(LayoutError::TooManyColumns { found: 0 })
        }
    }

    impl BatchSource for Fake {
        type Batch = FakeBatch;
        fn recv(&mut self, _: Duration, _: &dyn Fn() -> bool) -> Result<Option<FakeBatch>, TransportError> {
            // Released credits let the actor send more: one batch each, arriving (and reported).
            let more = self.released.replace(0);
            self.queued += more;
            self.reported += more;
            if self.queued == 0 {
                return Ok(None);
            }
            self.queued -= 1;
            self.received += 1;
            Ok(Some(FakeBatch(self.released.clone())))
        }
        fn publish_weights_as(&mut self, _: &[f32], _: u64, v: u64) -> Result<u64, TransportError> {
            Ok(v)
        }
        fn weights_version(&self) -> u64 {
            0
        }
        fn set_stage(&mut self, _: u32) {}
        fn stats(&self, closing: bool) -> TransportStats {
            let lost = if closing { self.reported - self.received } else { 0 };
            TransportStats {
                actors: vec![ActorStats {
                    lost,
                    received: self.received,
                    ..ActorStats::default()
                }],
                ..TransportStats::default()
            }
        }
        fn actors_alive(&self) -> usize {
            1
        }
    }

    #[test]
    fn final_stats_takes_what_is_queued_then_counts_what_never_arrived() {
        // 10 reported, 7 received, 2 queued: 1 never arrived. The count by gaps alone says 0.
        let released = Rc::new(Cell::new(0));
        let mut s = Fake {
            received: 7,
            queued: 2,
            reported: 10,
            released: released.clone(),
        };
        assert_eq!(s.stats(false).lost(), 0);
        let stats = s.final_stats(Duration::ZERO);
        assert_eq!(stats.lost(), 1, "{stats:?}");
        assert_eq!(stats.actors[0].received, 9);
        assert_eq!(
            released.get(),
            2,
            "the queued batches are released after the count"
        );
    }
}
