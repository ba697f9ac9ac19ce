//! The in-process transport: actor threads and the learner in one process, over crossbeam channels.
//!
//! Batches are [`OwnedRollout`]s in ordinary memory, in the shared-memory layout. Each actor owns
//! `credits` of them: a buffer travels to the learner and comes back when the learner drops the batch
//! (that is the credit), so a rollout is written once and never copied. Weights are published once
//! per version as an `Arc` every actor reads in place.
//!
//! In lockstep ([`lockstep`]) the learner sets the pace: each actor waits for a [`Request`] (how many
//! vector steps, from which run step) besides its credit, so every batch is what the learner asked
//! for (in-process DQN, SB3's collect-then-train loop).
//!
//! A thread loses nothing and has no heartbeat; an actor that ends without saying goodbye (its thread
//! failed or panicked) is reported to the learner, whose next [`BatchSource::recv`] fails with it.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::time::{Duration, Instant};

use crossbeam::channel::{self, Receiver, RecvTimeoutError, Sender, TryRecvError};

use super::{ActorStats, BatchSink, BatchSource, Goodbye, Loaned, Received, Request, TransportStats};
use crate::shm::{
    LayoutError, OwnedRollout, RolloutLayout, RolloutView, RolloutWriter, TransportError, now_ns,
};

/// How often a blocked end looks at `stop()` and at whether the other end closed.
const POLL: Duration = Duration::from_millis(50);

/// What an actor sends up.
enum Up {
    Batch(Box<OwnedRollout>),
    /// The actor's loop failed with this message.
    Failed(u32, String),
    /// The actor's end was dropped without a goodbye (its thread ended early or panicked).
    Gone(u32),
}

/// The newest weights, shared by all actors.
#[derive(Default)]
struct Weights {
    version: u64,
    params: Option<Arc<Vec<f32>>>,
    /// The curriculum stage `params` are for.
    stage: u32,
    /// The learner's end was dropped: actors waiting for weights or credits stop.
    closed: bool,
}

#[derive(Default)]
struct Shared {
    weights: Mutex<Weights>,
    changed: Condvar,
}

impl Shared {
    fn lock(&self) -> MutexGuard<'_, Weights> {
        // a panicking thread cannot leave `Weights` half-written (every write is one assignment)
        self.weights.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Create the two ends for actors `0..layouts.len()` (actor `a` writes batches of `layouts[a]`),
/// each with `credits` buffers. Batches older than `max_policy_lag` versions are dropped as stale
/// (`None`: keep all).
pub fn connect(
    layouts: &[RolloutLayout],
    credits: usize,
    max_policy_lag: Option<u64>,
) -> (ChannelSource, Vec<ChannelSink>) {
    open(layouts, credits, max_policy_lag, false)
}

/// The two ends in lockstep: one buffer per actor, and an actor loans it only once the learner
/// asked for its next batch ([`ChannelSource::request`]; the loan carries the [`Request`]).
pub fn lockstep(layouts: &[RolloutLayout]) -> (ChannelSource, Vec<ChannelSink>) {
    open(layouts, 1, None, true)
}

fn open(
    layouts: &[RolloutLayout],
    credits: usize,
    max_policy_lag: Option<u64>,
    lockstep: bool,
) -> (ChannelSource, Vec<ChannelSink>) {
    let shared = Arc::new(Shared::default());
    let (up_tx, up) = channel::unbounded();
    let credits = credits.max(1);
    let mut returns = Vec::new();
    let mut requests = Vec::new();
    let sinks = layouts
        .iter()
        .enumerate()
        .map(|(a, layout)| {
            let (tx, rx) = channel::bounded(credits);
            for _ in 0..credits {
                // the channel has room for exactly these
                let _ = tx.send(Box::new(OwnedRollout::new(layout)));
            }
            returns.push(tx);
            let orders = lockstep.then(|| {
                let (tx, rx) = channel::bounded(1);
                requests.push(tx);
                rx
            });
            ChannelSink {
                actor_id: a as u32,
                layout: Arc::new(layout.clone()),
                up: up_tx.clone(),
                credits: rx,
                credits_total: credits as u64,
                requests: orders,
                shared: shared.clone(),
                newest: None,
                sent: 0,
                said_goodbye: false,
            }
        })
        .collect();
    let source = ChannelSource {
        up,
        returns,
        requests,
        shared,
        max_policy_lag,
        stats: (0..layouts.len())
            .map(|a| ActorStats {
                actor_id: a as u32,
                incarnations: 1,
                ..Default::default()
            })
            .collect(),
        gone: vec![false; layouts.len()],
        stage: 0,
    };
    (source, sinks)
}

/// The learner's end.
pub struct ChannelSource {
    up: Receiver<Up>,
    /// Per actor: where its buffers go back to.
    returns: Vec<Sender<Box<OwnedRollout>>>,
    /// Lockstep: per actor, where its next batch's request goes (empty otherwise).
    requests: Vec<Sender<Request>>,
    shared: Arc<Shared>,
    max_policy_lag: Option<u64>,
    stats: Vec<ActorStats>,
    gone: Vec<bool>,
    /// The curriculum stage stamped on the weights published from now on.
    stage: u32,
}

/// One received batch; dropping it hands the buffer back to its actor.
pub struct ChannelBatch {
    buffer: Option<Box<OwnedRollout>>,
    back: Sender<Box<OwnedRollout>>,
    actor_id: u32,
    incarnation: u64,
    seq: u64,
    policy_version: u64,
}

impl ChannelBatch {
    fn rollout(&self) -> &OwnedRollout {
        self.buffer
            .as_deref()
            .expect("a batch holds its buffer until dropped")
    }
}

impl Drop for ChannelBatch {
    fn drop(&mut self) {
        if let Some(b) = self.buffer.take() {
            let _ = self.back.send(b); // an actor that already ended needs no credit
        }
    }
}

impl Received for ChannelBatch {
    fn actor_id(&self) -> u32 {
        self.actor_id
    }

    fn incarnation(&self) -> u64 {
        self.incarnation
    }

    fn seq(&self) -> u64 {
        self.seq
    }

    fn policy_version(&self) -> u64 {
        self.policy_version
    }

    fn view(&self) -> Result<RolloutView<'_>, LayoutError> {
        self.rollout().view()
    }
}

impl ChannelSource {
    /// Account one message; `Some(batch)` if the learner should use it.
    fn admit(&mut self, m: Up) -> Result<Option<ChannelBatch>, TransportError> {
        let buffer = match m {
            Up::Batch(b) => b,
            Up::Failed(a, e) => {
                self.note_gone(a);
                return Err(TransportError(format!("actor {a}: {e}")));
            }
            Up::Gone(a) => {
                self.note_gone(a);
                return Err(TransportError(format!("actor {a} stopped unexpectedly")));
            }
        };
        let h = *buffer.view().map_err(|e| TransportError(e.to_string()))?.header();
        let a = h.actor_id as usize;
        let back = self
            .returns
            .get(a)
            .ok_or_else(|| {
                TransportError(format!(
                    "batch from actor id {a} (expected 0..{})",
                    self.returns.len()
                ))
            })?
            .clone();
        let version = self.shared.lock().version;
        let stale = self
            .max_policy_lag
            .is_some_and(|lag| version.saturating_sub(h.policy_version) > lag);
        // An env of this process can still blow up (NaN observations or rewards): refused like a
        // foreign sample, before anything is folded into the learner's normalisers or Adam.
        let refused = match buffer.view().and_then(|v| v.check_finite()) {
            Err(e) => Some(e.to_string()),
            Ok(()) if h.policy_version > version => Some(format!(
                "rollout: policy version {}, expected at most {version} (the newest weights published)",
                h.policy_version
            )),
            Ok(()) => None,
        };
        let batch = ChannelBatch {
            buffer: Some(buffer),
            back,
            actor_id: h.actor_id,
            incarnation: h.incarnation,
            seq: h.seq,
            policy_version: h.policy_version,
        };
        if let Some(why) = refused {
            if self.stats[a].refused == 0 {
                eprintln!("warning: refused a batch from actor {a} (later ones are counted): {why}");
            }
            self.stats[a].refused += 1;
            return Ok(None); // dropping the batch returns its buffer (the credit)
        }
        self.stats[a].received += 1;
        self.stats[a].stale += u64::from(stale);
        Ok((!stale).then_some(batch)) // a dropped batch returns its credit right here
    }

    /// Batches refused so far (non-finite values, a policy version never published), all actors.
    pub fn refused(&self) -> u64 {
        self.stats.iter().map(|s| s.refused).sum()
    }

    /// Lockstep: ask actor `actor` for its next batch. An actor that is gone takes no request; the next
    /// [`BatchSource::recv`] says why it went.
    pub fn request(&mut self, actor: usize, r: Request) -> Result<(), TransportError> {
        let to = self.requests.get(actor).ok_or_else(|| {
            TransportError(format!(
                "request to actor {actor}: {}",
                if self.requests.is_empty() {
                    "the transport is not in lockstep".to_string()
                } else {
                    format!("expected 0..{}", self.requests.len())
                }
            ))
        })?;
        let _ = to.send(r);
        Ok(())
    }

    fn note_gone(&mut self, a: u32) {
        if let Some(g) = self.gone.get_mut(a as usize) {
            *g = true;
        }
    }
}

impl BatchSource for ChannelSource {
    type Batch = ChannelBatch;

    fn recv(
        &mut self,
        timeout: Duration,
        stop: &dyn Fn() -> bool,
    ) -> Result<Option<ChannelBatch>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            let m = if timeout.is_zero() {
                match self.up.try_recv() {
                    Ok(m) => Some(m),
                    Err(TryRecvError::Empty) => None,
                    Err(TryRecvError::Disconnected) => return Err(every_actor_gone()),
                }
            } else {
                let wait = deadline.saturating_duration_since(Instant::now()).min(POLL);
                match self.up.recv_timeout(wait) {
                    Ok(m) => Some(m),
                    Err(RecvTimeoutError::Timeout) => None,
                    Err(RecvTimeoutError::Disconnected) => return Err(every_actor_gone()),
                }
            };
            match m {
                Some(m) => {
                    if let Some(b) = self.admit(m)? {
                        return Ok(Some(b));
                    }
                }
                None if Instant::now() >= deadline || stop() => return Ok(None),
                None => {}
            }
        }
    }

    fn publish_weights_as(
        &mut self,
        params: &[f32],
        _spec_hash: u64,
        version: u64,
    ) -> Result<u64, TransportError> {
        let mut w = self.shared.lock();
        if version <= w.version {
            return Err(TransportError(format!(
                "publishing weights: version {version} is not above the last one published, {}",
                w.version
            )));
        }
        // the one copy of a version: every actor reads this `Arc` in place
        (w.version, w.params, w.stage) = (version, Some(Arc::new(params.to_vec())), self.stage);
        drop(w);
        self.shared.changed.notify_all();
        Ok(version)
    }

    fn weights_version(&self) -> u64 {
        self.shared.lock().version
    }

    fn set_stage(&mut self, stage: u32) {
        self.stage = stage;
    }

    fn stats(&self, _closing: bool) -> TransportStats {
        TransportStats {
            actors: self.stats.clone(),
            ..Default::default()
        }
    }

    fn actors_alive(&self) -> usize {
        self.gone.iter().filter(|g| !**g).count()
    }
}

fn every_actor_gone() -> TransportError {
    TransportError("every actor stopped".into())
}

impl Drop for ChannelSource {
    fn drop(&mut self) {
        self.shared.lock().closed = true;
        self.shared.changed.notify_all();
    }
}

/// An actor's end.
pub struct ChannelSink {
    actor_id: u32,
    layout: Arc<RolloutLayout>,
    up: Sender<Up>,
    /// This actor's free buffers (its credits).
    credits: Receiver<Box<OwnedRollout>>,
    credits_total: u64,
    /// Lockstep: the learner's requests, one per batch.
    requests: Option<Receiver<Request>>,
    shared: Arc<Shared>,
    /// The newest weights taken: version, parameters, curriculum stage.
    newest: Option<(u64, Arc<Vec<f32>>, u32)>,
    sent: u64,
    said_goodbye: bool,
}

/// A loaned buffer of a [`ChannelSink`].
pub struct ChannelLoan {
    buffer: Box<OwnedRollout>,
    layout: Arc<RolloutLayout>,
    request: Option<Request>,
}

impl Loaned for ChannelLoan {
    fn writer(&mut self) -> RolloutWriter<'_> {
        self.buffer.writer(&self.layout)
    }

    fn request(&self) -> Option<Request> {
        self.request
    }
}

impl ChannelSink {
    pub fn actor_id(&self) -> u32 {
        self.actor_id
    }

    /// End this actor with `error`: the learner's next receive fails with it.
    pub fn fail(mut self, error: String) {
        self.said_goodbye = true;
        let _ = self.up.send(Up::Failed(self.actor_id, error)); // a learner that is gone needs no word
    }

    fn closed(&self) -> bool {
        self.shared.lock().closed
    }

    /// The next message on `rx`; `None` when `stop()` turns true, the learner closed the transport or
    /// the channel's other end is gone.
    fn next_of<T>(&self, rx: &Receiver<T>, stop: &dyn Fn() -> bool) -> Option<T> {
        loop {
            match rx.recv_timeout(POLL) {
                Ok(m) => return Some(m),
                Err(RecvTimeoutError::Disconnected) => return None,
                Err(RecvTimeoutError::Timeout) if stop() || self.closed() => return None,
                Err(RecvTimeoutError::Timeout) => {}
            }
        }
    }
}

impl BatchSink for ChannelSink {
    type Loan = ChannelLoan;

    /// Lockstep: also waits for the learner's request, which the loan carries.
    fn loan(&mut self, stop: &dyn Fn() -> bool) -> Result<Option<ChannelLoan>, TransportError> {
        let request = match &self.requests {
            Some(rx) => match self.next_of(rx, stop) {
                Some(r) => Some(r),
                None => return Ok(None),
            },
            None => None,
        };
        Ok(self.next_of(&self.credits, stop).map(|buffer| ChannelLoan {
            buffer,
            layout: self.layout.clone(),
            request,
        }))
    }

    fn send(&mut self, mut r: ChannelLoan, policy_version: u64) -> Result<(), TransportError> {
        let h = r.buffer.header_mut();
        (h.actor_id, h.incarnation, h.seq) = (self.actor_id, 0, self.sent);
        (h.policy_version, h.t_send_ns) = (policy_version, now_ns());
        self.sent += 1;
        // a learner that is gone ended the run: the batch has nobody to go to, which is no error
        let _ = self.up.send(Up::Batch(r.buffer));
        Ok(())
    }

    fn weights(&mut self) -> Result<Option<(u64, &[f32])>, TransportError> {
        let w = self.shared.lock();
        if let Some(p) = &w.params
            && self.newest.as_ref().is_none_or(|(v, _, _)| *v < w.version)
        {
            self.newest = Some((w.version, p.clone(), w.stage));
        }
        drop(w);
        Ok(self.current_weights())
    }

    fn current_weights(&self) -> Option<(u64, &[f32])> {
        self.newest.as_ref().map(|(v, p, _)| (*v, p.as_slice()))
    }

    fn stage(&self) -> u32 {
        self.newest.as_ref().map_or(0, |(_, _, s)| *s)
    }

    fn wait_weights(&mut self, after: u64, stop: &dyn Fn() -> bool) -> Result<Option<u64>, TransportError> {
        let mut w = self.shared.lock();
        loop {
            if let Some(p) = &w.params
                && w.version > after
            {
                self.newest = Some((w.version, p.clone(), w.stage));
                return Ok(Some(w.version));
            }
            if w.closed || stop() {
                return Ok(None);
            }
            w = match self.shared.changed.wait_timeout(w, POLL) {
                Ok((w, _)) => w,
                Err(e) => e.into_inner().0,
            };
        }
    }

    fn beat_if_due(&self) -> Result<(), TransportError> {
        Ok(()) // a thread's liveness is its channel
    }

    fn goodbye(mut self, _timeout: Duration) -> Result<Goodbye, TransportError> {
        self.said_goodbye = true;
        let in_flight = self.credits_total - self.credits.len() as u64;
        Ok(Goodbye {
            sent: self.sent,
            consumed: self.sent.saturating_sub(in_flight),
            acked: true,
        })
    }
}

impl Drop for ChannelSink {
    fn drop(&mut self) {
        if !self.said_goodbye {
            let _ = self.up.send(Up::Gone(self.actor_id));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shm::{DType, ObsFormat};

    fn layout() -> RolloutLayout {
        let obs = ObsFormat {
            len: 4,
            dtype: DType::F32,
        };
        RolloutLayout::ppo(8, 1, obs, 1)
    }

    const NEVER: &dyn Fn() -> bool = &|| false;

    #[test]
    fn a_batch_goes_up_stamped_and_its_buffer_comes_back_on_drop() {
        let (mut source, mut sinks) = connect(&[layout(), layout()], 1, None);
        let mut sink = sinks.pop().expect("two sinks");
        source.publish_weights_as(&[1.0, 2.0], 0, 3).unwrap();
        assert_eq!(sink.wait_weights(0, NEVER).unwrap(), Some(3));
        assert_eq!(sink.current_weights(), Some((3, &[1.0, 2.0][..])));
        let r = sink.loan(NEVER).unwrap().expect("a credit");
        sink.send(r, 3).unwrap();
        let b = source
            .recv(Duration::from_secs(5), NEVER)
            .unwrap()
            .expect("a batch");
        assert_eq!((b.actor_id(), b.seq(), b.policy_version()), (1, 0, 3));
        assert_eq!(b.view().unwrap().header().actor_id, 1);
        // the only credit is out: no loan until the learner drops the batch
        assert!(sink.credits.is_empty());
        drop(b);
        assert!(sink.loan(NEVER).unwrap().is_some());
        assert_eq!(source.stats(true).actors[1].received, 1);
    }

    #[test]
    fn weights_carry_the_curriculum_stage_they_were_published_for() {
        let (mut source, mut sinks) = connect(&[layout()], 1, None);
        let sink = &mut sinks[0];
        assert_eq!(sink.stage(), 0, "no weights yet");
        source.publish_weights_as(&[0.0], 0, 1).unwrap();
        source.set_stage(2);
        assert_eq!(sink.wait_weights(0, NEVER).unwrap(), Some(1));
        assert_eq!(sink.stage(), 0, "published before the stage changed");
        source.publish_weights_as(&[0.0], 0, 2).unwrap();
        assert_eq!(sink.wait_weights(1, NEVER).unwrap(), Some(2));
        assert_eq!(sink.stage(), 2);
    }

    #[test]
    fn weights_versions_must_rise() {
        let (mut source, _sinks) = connect(&[layout()], 1, None);
        source.publish_weights_as(&[0.0], 0, 2).unwrap();
        assert!(source.publish_weights_as(&[0.0], 0, 2).is_err());
        assert_eq!(source.weights_version(), 2);
    }

    #[test]
    fn batches_older_than_the_lag_are_stale() {
        let (mut source, mut sinks) = connect(&[layout()], 2, Some(1));
        source.publish_weights_as(&[0.0], 0, 5).unwrap();
        let sink = &mut sinks[0];
        for version in [3, 4] {
            let r = sink.loan(NEVER).unwrap().expect("a credit");
            sink.send(r, version).unwrap();
        }
        let b = source
            .recv(Duration::from_secs(5), NEVER)
            .unwrap()
            .expect("the fresh one");
        assert_eq!(b.policy_version(), 4);
        assert_eq!(source.stats(false).stale(), 1);
    }

    /// A batch with a NaN (an env that blew up) or acted with weights never published is refused and
    /// counted, its buffer comes back as the credit, and the actor's next good batch goes through.
    #[test]
    fn a_non_finite_or_future_batch_is_refused_counted_and_its_credit_returned() {
        let (mut source, mut sinks) = connect(&[layout()], 1, None);
        source.publish_weights_as(&[0.0], 0, 2).unwrap();
        let sink = &mut sinks[0];
        let mut send = |reward: f32, version: u64| {
            let mut r = sink.loan(NEVER).unwrap().expect("the credit came back");
            r.writer().ppo_mut().rewards[3] = reward;
            sink.send(r, version).unwrap();
        };
        for (reward, version) in [(f32::NAN, 2), (f32::INFINITY, 2), (1.0, 3), (1.0, u64::MAX)] {
            send(reward, version);
            assert!(source.recv(Duration::ZERO, NEVER).unwrap().is_none());
        }
        assert_eq!(source.refused(), 4);
        send(1.0, 2);
        let b = source.recv(Duration::ZERO, NEVER).unwrap().expect("a good batch");
        assert_eq!(b.seq(), 4);
        let stats = source.stats(false).actors[0];
        assert_eq!((stats.received, stats.refused), (1, 4));
    }

    #[test]
    fn a_failed_or_vanished_actor_reaches_the_learner() {
        let (mut source, mut sinks) = connect(&[layout(), layout()], 1, None);
        sinks.pop().expect("two sinks").fail("env exploded".into());
        let e = source
            .recv(Duration::from_secs(5), NEVER)
            .err()
            .expect("an error");
        assert_eq!(e.0, "actor 1: env exploded");
        drop(sinks.pop());
        let e = source
            .recv(Duration::from_secs(5), NEVER)
            .err()
            .expect("an error");
        assert_eq!(e.0, "actor 0 stopped unexpectedly");
        assert_eq!(source.actors_alive(), 0);
    }

    #[test]
    fn in_lockstep_an_actor_loans_only_what_the_learner_asked_for() {
        let (mut source, mut sinks) = lockstep(&[layout(), layout()]);
        let none = &|| true; // give up at the first poll instead of waiting
        assert!(
            sinks[0].loan(none).unwrap().is_none(),
            "a credit alone is no loan"
        );
        let asked = Request {
            steps: 5,
            at_step: 300,
        };
        source.request(1, asked).unwrap();
        source.publish_weights_as(&[0.0], 0, 1).unwrap();
        let r = sinks[1].loan(NEVER).unwrap().expect("asked");
        assert_eq!(r.request(), Some(asked));
        sinks[1].send(r, 1).unwrap();
        let b = source
            .recv(Duration::from_secs(5), NEVER)
            .unwrap()
            .expect("the batch");
        assert_eq!(b.actor_id(), 1);
        assert!(source.request(2, asked).is_err(), "no actor 2");
        let (mut free, _sinks) = connect(&[layout()], 1, None);
        assert!(free.request(0, asked).is_err(), "not in lockstep");
    }

    #[test]
    fn closing_the_learner_end_releases_waiting_actors() {
        let (source, mut sinks) = connect(&[layout()], 1, None);
        let sink = &mut sinks[0];
        let held = sink.loan(NEVER).unwrap().expect("a credit");
        drop(source);
        assert_eq!(sink.wait_weights(0, NEVER).unwrap(), None);
        assert!(sink.loan(NEVER).unwrap().is_none());
        drop(held);
        let g = sinks.pop().expect("one sink").goodbye(Duration::ZERO).unwrap();
        assert!(g.acked);
    }
}
