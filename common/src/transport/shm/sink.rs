//! The actor's end of the shared-memory transport.
//!
//! [`RolloutSink`] is the seam the actor loop writes through: [`RolloutSink::loan`] blocks (on an
//! iceoryx2 listener, never spinning) until a credit is free and hands out a [`LoanedRollout`] whose
//! columns live in shared memory; the loop fills them in place and [`RolloutSink::send`] publishes it.
//! The sink also sends heartbeats, keeps the newest weights sample ([`RolloutSink::weights`]) for
//! in-place inference, and says goodbye before the process exits.
//!
//! Start-up is lossless because the actor only produces after the learner answered its hello (the
//! learner's subscriber exists and is connected); shutdown is lossless because the actor keeps its
//! publisher alive until the learner acknowledged the goodbye after releasing every batch.
//!
//! A learner that died shows as its rollout subscriber gone (once the supervisor cleaned up its node):
//! the waits then end as they do on `stop()` and [`RolloutSink::learner_gone`] says why, so the actor
//! can connect to the learner the supervisor starts in its place (`hive_actor::reconnect`).

use crate::shm::messages::{ACK_GOODBYE, ACK_HELLO};
use crate::shm::ports::*;
use crate::shm::*;
use crate::transport::{BatchSink, Goodbye, Loaned};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use iceoryx2::sample_mut::SampleMut;
use std::cell::Cell;
use std::time::{Duration, Instant};

/// How an actor connects.
#[derive(Debug, Clone)]
pub struct SinkConfig {
    pub run: RunId,
    pub actor_id: u32,
    pub incarnation: u64,
    /// Batches in flight at most (the learner's service is sized for this many per actor).
    pub credits: usize,
    /// How long to wait for the learner's services and its answer to hello.
    pub connect_timeout: Duration,
    pub heartbeat_every: Duration,
    /// Network spec hash the weights must carry (0: accept any).
    pub spec_hash: u64,
}

/// One loaned rollout: fill it through [`LoanedRollout::writer`], then [`RolloutSink::send`] it.
pub struct LoanedRollout {
    sample: SampleMut<Srv, [u8], RolloutHeader>,
    header: RolloutHeader,
}

impl LoanedRollout {
    pub fn writer(&mut self) -> RolloutWriter<'_> {
        // The header is `RolloutLayout::header` of the layout the payload was loaned for, and only a
        // writer changes it after (its rows, within capacity, and the sender's identity).
        RolloutWriter::stamped(&mut self.header, self.sample.payload_mut())
            .expect("a rollout header stamped from its own layout is valid")
    }
}

pub struct RolloutSink {
    cfg: SinkConfig,
    layout: RolloutLayout,
    _node: IoxNode,
    _services: Services,
    _ack: AckChannel,
    publisher: RolloutPublisher,
    rollout_notifier: IoxNotifier,
    control: ControlPublisher,
    control_notifier: IoxNotifier,
    ack_sub: AckSubscriber,
    ack_listener: IoxListener,
    weights_sub: WeightsSubscriber,
    /// Woken by the learner's notify after each weights publish: actors block here, never spin.
    weights_listener: IoxListener,
    newest_weights: Option<Sample<Srv, [f32], WeightsHeader>>,
    sent: u64,
    consumed: u64,
    ack_flags: u32,
    /// `send()` returned 0 receivers: the sample was dropped by iceoryx2 (should stay 0).
    pub undelivered: u64,
    /// Weights samples refused (wrong magic / length / spec).
    pub weights_refused: u64,
    /// Why the newest refused weights sample was refused (e.g. another network's spec hash), so an
    /// actor that waits for weights in vain can say why.
    pub weights_refusal: Option<LayoutError>,
    /// A cell: heartbeats go out through `&self`, while the actor's policy reads the weights in place.
    last_beat: Cell<Instant>,
}

impl RolloutSink {
    /// Open the learner's services, announce this incarnation and wait until the learner answers.
    /// `stop()` is polled while waiting (signal flags).
    pub fn connect(
        cfg: SinkConfig,
        layout: RolloutLayout,
        stop: &dyn Fn() -> bool,
    ) -> Result<Self, TransportError> {
        let names = ServiceNames::new(&cfg.run);
        let node = node(&cfg.run, &format!("actor-{}-{}", cfg.actor_id, cfg.incarnation))?;
        let services = Services::open(&node, &names, cfg.connect_timeout, stop)?;
        let ack = AckChannel::open(&node, &names, cfg.actor_id, cfg.connect_timeout, stop)?;
        let publisher = services
            .rollouts
            .publisher_builder()
            .initial_max_slice_len(layout.payload_bytes())
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(1)
            .create()
            .map_err(ctx("creating the rollout publisher"))?;
        let mut sink = RolloutSink {
            rollout_notifier: services
                .rollouts_event
                .notifier_builder()
                .create()
                .map_err(ctx("rollout notifier"))?,
            control: services
                .control
                .publisher_builder()
                .create()
                .map_err(ctx("control publisher"))?,
            control_notifier: services
                .control_event
                .notifier_builder()
                .create()
                .map_err(ctx("control notifier"))?,
            ack_sub: ack
                .service
                .subscriber_builder()
                .create()
                .map_err(ctx("ack subscriber"))?,
            ack_listener: ack
                .event
                .listener_builder()
                .create()
                .map_err(ctx("ack listener"))?,
            weights_sub: services
                .weights
                .subscriber_builder()
                .create()
                .map_err(ctx("weights subscriber"))?,
            weights_listener: services
                .weights_event
                .listener_builder()
                .create()
                .map_err(ctx("weights listener"))?,
            publisher,
            newest_weights: None,
            _node: node,
            _services: services,
            _ack: ack,
            layout,
            sent: 0,
            consumed: 0,
            ack_flags: 0,
            undelivered: 0,
            weights_refused: 0,
            weights_refusal: None,
            last_beat: Cell::new(Instant::now()),
            cfg,
        };
        sink.handshake(stop)?;
        Ok(sink)
    }

    fn handshake(&mut self, stop: &dyn Fn() -> bool) -> Result<(), TransportError> {
        let t0 = Instant::now();
        // pitfall: samples sent before the learner's subscriber is connected are dropped
        while self._services.rollouts.dynamic_config().number_of_subscribers() == 0 {
            if t0.elapsed() > self.cfg.connect_timeout || stop() {
                return Err(TransportError(
                    "the learner's rollout subscriber never appeared".into(),
                ));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        self.publisher
            .update_connections()
            .map_err(ctx("connecting the rollout publisher"))?;
        let mut last_hello: Option<Instant> = None;
        while self.ack_flags & ACK_HELLO == 0 {
            if t0.elapsed() > self.cfg.connect_timeout || stop() {
                return Err(TransportError(format!(
                    "the learner did not answer hello within {:.1} s",
                    self.cfg.connect_timeout.as_secs_f64()
                )));
            }
            if last_hello.is_none_or(|t| t.elapsed() > Duration::from_millis(200)) {
                self.control_msg(ControlKind::Hello)?;
                last_hello = Some(Instant::now());
            }
            self.wait_ack(Duration::from_millis(50))?;
        }
        self.publisher
            .update_connections()
            .map_err(ctx("connecting the rollout publisher"))?;
        Ok(())
    }

    fn control_msg(&self, kind: ControlKind) -> Result<(), TransportError> {
        let m = ControlMsg::new(kind, self.cfg.actor_id, self.cfg.incarnation, self.sent, now_ns());
        self.control
            .send_copy(m)
            .map_err(ctx("sending a control message"))?;
        self.control_notifier.notify().map_err(ctx("notifying control"))?;
        // the learner waits on the rollout event only, so wake it too
        self.rollout_notifier
            .notify()
            .map_err(ctx("notifying the learner"))?;
        if kind == ControlKind::Heartbeat || kind == ControlKind::Hello {
            self.last_beat.set(Instant::now());
        }
        Ok(())
    }

    /// Block up to `timeout` for an ack wake-up, then read the newest ack.
    fn wait_ack(&mut self, timeout: Duration) -> Result<(), TransportError> {
        wait(&self.ack_listener, timeout)?;
        self.read_acks()
    }

    fn read_acks(&mut self) -> Result<(), TransportError> {
        while let Some(s) = self.ack_sub.receive().map_err(ctx("receiving acks"))? {
            let a = *s.payload();
            if a.validate().is_ok() && a.incarnation == self.cfg.incarnation {
                self.consumed = self.consumed.max(a.consumed);
                self.ack_flags |= a.flags;
            }
        }
        Ok(())
    }

    /// Send a heartbeat if one is due (the supervisor kills an actor whose heartbeats stop). It is
    /// rate-limited here, by time, so a rollout may call it every step (one clock read when not due).
    pub fn beat_if_due(&self) -> Result<(), TransportError> {
        if self.last_beat.get().elapsed() >= self.cfg.heartbeat_every {
            self.control_msg(ControlKind::Heartbeat)?;
        }
        Ok(())
    }

    /// Whether the learner's rollout subscriber is gone: it exited, or died and its node was cleaned up.
    pub fn learner_gone(&self) -> bool {
        self._services.rollouts.dynamic_config().number_of_subscribers() == 0
    }

    /// Batches sent but not yet released by the learner.
    pub fn in_flight(&self) -> u64 {
        self.sent - self.consumed
    }

    /// Wait for a credit, then loan a rollout buffer in shared memory. `None` when `stop()` became
    /// true (or the learner went) while waiting.
    pub fn loan(&mut self, stop: &dyn Fn() -> bool) -> Result<Option<LoanedRollout>, TransportError> {
        self.read_acks()?;
        while self.in_flight() >= self.cfg.credits as u64 {
            if stop() || self.learner_gone() {
                return Ok(None);
            }
            self.beat_if_due()?;
            self.wait_ack(Duration::from_millis(50))?;
        }
        let sample = self
            .publisher
            .loan_slice_uninit(self.layout.payload_bytes())
            .map_err(ctx("loaning a rollout sample"))?;
        // SAFETY: the payload lies in an mmap'd shared-memory segment that the kernel zero-filled and
        // that only ever holds bytes written by actors, so every byte is initialised; iceoryx2 types it
        // `MaybeUninit` because it cannot know that. Columns are fully rewritten before sending.
        let sample = unsafe { sample.assume_init() };
        Ok(Some(LoanedRollout {
            sample,
            header: self.layout.header(),
        }))
    }

    /// Publish a filled rollout, stamped with this actor's identity, the next sequence number and the
    /// weights version it acted with.
    pub fn send(&mut self, mut r: LoanedRollout, policy_version: u64) -> Result<(), TransportError> {
        r.header.actor_id = self.cfg.actor_id;
        r.header.incarnation = self.cfg.incarnation;
        r.header.seq = self.sent;
        r.header.policy_version = policy_version;
        r.header.t_send_ns = now_ns();
        *r.sample.user_header_mut() = r.header;
        let receivers = r.sample.send().map_err(ctx("sending a rollout"))?;
        // the sequence number is used either way: a dropped sample shows as a gap (lost) at the learner
        self.sent += 1;
        if receivers == 0 {
            self.undelivered += 1;
        }
        // progress without a wake-up (no syscall): if this process dies, the learner still knows how
        // many batches it sent, so any that never arrive count as lost
        let m = ControlMsg::new(
            ControlKind::Heartbeat,
            self.cfg.actor_id,
            self.cfg.incarnation,
            self.sent,
            now_ns(),
        );
        self.control.send_copy(m).map_err(ctx("sending progress"))?;
        self.rollout_notifier
            .notify()
            .map_err(ctx("notifying the learner"))?;
        self.beat_if_due()
    }

    /// The newest weights (version, flat parameters), read in place in shared memory. Call between
    /// batches; older samples are released as newer ones arrive.
    pub fn weights(&mut self) -> Result<Option<(u64, &[f32])>, TransportError> {
        while let Some(s) = self.weights_sub.receive().map_err(ctx("receiving weights"))? {
            match s.user_header().validate(s.payload().len(), self.cfg.spec_hash) {
                Ok(()) => self.newest_weights = Some(s),
                Err(e) => {
                    self.weights_refused += 1;
                    self.weights_refusal = Some(e);
                }
            }
        }
        Ok(self.current_weights())
    }

    /// The weights last picked up by [`RolloutSink::weights`], without receiving newer ones (a DQN
    /// actor refreshes only every so many steps and acts on these in between).
    pub fn current_weights(&self) -> Option<(u64, &[f32])> {
        self.newest_weights
            .as_ref()
            .map(|s| (s.user_header().version, s.payload()))
    }

    /// Wait until weights newer than `after` arrive (sync PPO: one rollout per weights version) and
    /// return their version; `None` when `stop()` became true (or the learner went) first. Heartbeats
    /// continue meanwhile.
    pub fn wait_weights(
        &mut self,
        after: u64,
        stop: &dyn Fn() -> bool,
    ) -> Result<Option<u64>, TransportError> {
        loop {
            if let Some((v, _)) = self.weights()?
                && v > after
            {
                return Ok(Some(v));
            }
            if stop() || self.learner_gone() {
                return Ok(None);
            }
            self.beat_if_due()?;
            // Block until the learner's weights event, the next heartbeat, or 50 ms at most: a late
            // joiner's history sample arrives without an event, and the signal flags need a look.
            let until_beat = self
                .cfg
                .heartbeat_every
                .saturating_sub(self.last_beat.get().elapsed());
            wait(
                &self.weights_listener,
                until_beat.clamp(Duration::from_millis(1), Duration::from_millis(50)),
            )?;
        }
    }

    pub fn sent(&self) -> u64 {
        self.sent
    }

    /// Tell the learner this incarnation stops after `sent` batches and wait (up to `timeout`) until it
    /// released all of them, so no queued sample dies with this process.
    pub fn goodbye(mut self, timeout: Duration) -> Result<Goodbye, TransportError> {
        let t0 = Instant::now();
        let mut last: Option<Instant> = None;
        self.read_acks()?;
        while self.ack_flags & ACK_GOODBYE == 0 && t0.elapsed() < timeout {
            if last.is_none_or(|t| t.elapsed() > Duration::from_millis(100)) {
                self.control_msg(ControlKind::Goodbye)?;
                last = Some(Instant::now());
            }
            self.wait_ack(Duration::from_millis(20))?;
        }
        Ok(Goodbye {
            sent: self.sent,
            consumed: self.consumed,
            acked: self.ack_flags & ACK_GOODBYE != 0,
        })
    }
}

impl Loaned for LoanedRollout {
    fn writer(&mut self) -> RolloutWriter<'_> {
        LoanedRollout::writer(self)
    }
}

impl BatchSink for RolloutSink {
    type Loan = LoanedRollout;

    fn loan(&mut self, stop: &dyn Fn() -> bool) -> Result<Option<LoanedRollout>, TransportError> {
        RolloutSink::loan(self, stop)
    }

    fn send(&mut self, r: LoanedRollout, policy_version: u64) -> Result<(), TransportError> {
        RolloutSink::send(self, r, policy_version)
    }

    fn weights(&mut self) -> Result<Option<(u64, &[f32])>, TransportError> {
        RolloutSink::weights(self)
    }

    fn current_weights(&self) -> Option<(u64, &[f32])> {
        RolloutSink::current_weights(self)
    }

    fn stage(&self) -> u32 {
        self.newest_weights.as_ref().map_or(0, |s| s.user_header().stage)
    }

    fn wait_weights(&mut self, after: u64, stop: &dyn Fn() -> bool) -> Result<Option<u64>, TransportError> {
        RolloutSink::wait_weights(self, after, stop)
    }

    fn beat_if_due(&self) -> Result<(), TransportError> {
        RolloutSink::beat_if_due(self)
    }

    fn goodbye(self, timeout: Duration) -> Result<Goodbye, TransportError> {
        RolloutSink::goodbye(self, timeout)
    }
}
