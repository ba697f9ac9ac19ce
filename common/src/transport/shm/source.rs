//! The learner's end of the shared-memory transport.
//!
//! [`RolloutSource`] creates the run's services (it is the rollouts' only subscriber and the weights'
//! only publisher) and yields [`Batch`]es: a validated view of one rollout sample in shared memory,
//! with the sender's (actor id, incarnation, seq, policy version). Dropping a `Batch` releases the
//! sample and returns the actor's credit. Waiting blocks on an iceoryx2 listener that every actor
//! notifies after each rollout and control message, so the learner never spins.
//!
//! Accounting per actor and incarnation (an actor restarted by the supervisor starts a new
//! incarnation whose sequence numbers start at 0): received, lost (sequence gaps, and batches an
//! incarnation reported as sent that never arrived), duplicated, stale (older than the allowed policy
//! lag), refused (failed validation).

use crate::shm::messages::{ACK_GOODBYE, ACK_HELLO};
use crate::shm::ports::{self, *};
use crate::shm::*;
use crate::transport::account::Account;
use crate::transport::{BatchSource, Received, TransportStats};
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::PortFactory;
use iceoryx2::sample::Sample;
use std::cell::RefCell;
use std::rc::Rc;
use std::time::{Duration, Instant};

#[derive(Debug, Clone)]
pub struct SourceConfig {
    pub run: RunId,
    pub qos: Qos,
    /// Length of the weights vector published to actors.
    pub weights_params: usize,
    /// Batches older than this many policy versions are dropped as stale (`None`: keep all).
    pub max_policy_lag: Option<u64>,
}

struct AckPort {
    publisher: AckPublisher,
    notifier: IoxNotifier,
}

/// The per-actor ack ports and counters shared with live batches (which release credits on drop).
struct Book {
    ports: Vec<AckPort>,
    accounts: RefCell<Vec<Account>>,
    credits: u64,
}

impl Book {
    /// Publish the actor's ack (cheap: a sample, no syscall) and wake it only if it may be blocked.
    /// An actor blocks when `sent - consumed >= credits` for the newest ack it read; after a wake-up
    /// carrying `consumed = c` it re-reads, so it can only be asleep again once it has sent
    /// `c + credits` batches — and the learner learns that from the sequence numbers it received
    /// (batches still in transit wake the learner, which re-checks when it releases them). This saves
    /// a syscall per batch whenever the learner keeps up.
    fn ack(&self, actor: usize, incarnation: u64, force: bool) {
        let mut accounts = self.accounts.borrow_mut();
        let Some(inc) = accounts[actor].incarnations.get_mut(&incarnation) else {
            return;
        };
        let mut flags = ACK_HELLO;
        if inc
            .goodbye
            .is_some_and(|sent| inc.consumed >= sent && inc.next_seq >= sent)
        {
            flags |= ACK_GOODBYE;
            inc.goodbye_acked = true;
        }
        let p = &self.ports[actor];
        // an actor that already exited cannot receive it; nothing to do about a failed ack then
        let _ = p.publisher.send_copy(Ack::new(incarnation, inc.consumed, flags));
        if force || inc.goodbye.is_some() || inc.next_seq >= inc.notified_at + self.credits {
            inc.notified_at = inc.consumed;
            let _ = p.notifier.notify();
        }
    }

    fn release(&self, actor: usize, incarnation: u64) {
        {
            let mut accounts = self.accounts.borrow_mut();
            let current = accounts[actor].current();
            let Some(inc) = accounts[actor].incarnations.get_mut(&incarnation) else {
                return;
            };
            inc.consumed += 1;
            if current != Some(incarnation) {
                return; // a dead incarnation's leftover: nobody waits for its credit
            }
        }
        self.ack(actor, incarnation, false);
    }
}

/// One received rollout. Read it through [`Batch::view`]; drop it to release the sample and return
/// the actor's credit.
pub struct Batch {
    sample: Option<Sample<Srv, [u8], RolloutHeader>>,
    header: RolloutHeader,
    book: Rc<Book>,
    /// Send → receive latency.
    pub latency_ns: u64,
}

impl Batch {
    pub fn actor_id(&self) -> u32 {
        self.header.actor_id
    }

    pub fn incarnation(&self) -> u64 {
        self.header.incarnation
    }

    pub fn seq(&self) -> u64 {
        self.header.seq
    }

    pub fn policy_version(&self) -> u64 {
        self.header.policy_version
    }

    /// The validated rollout, read in place (the header is a copy taken at validation, so a sender
    /// scribbling on it afterwards cannot move columns out of bounds).
    pub fn view(&self) -> Result<RolloutView<'_>, LayoutError> {
        let payload: &[u8] = self.sample.as_ref().map_or(&[], |s| s.payload());
        RolloutView::new(&self.header, payload)
    }
}

impl Drop for Batch {
    fn drop(&mut self) {
        drop(self.sample.take()); // release the shared memory before granting the credit
        self.book
            .release(self.header.actor_id as usize, self.header.incarnation);
    }
}

pub struct RolloutSource {
    cfg: SourceConfig,
    _node: IoxNode,
    services: Services,
    _acks: Vec<AckChannel>,
    subscriber: RolloutSubscriber,
    listener: IoxListener,
    control: ControlSubscriber,
    weights: WeightsPublisher,
    weights_notifier: IoxNotifier,
    weights_version: u64,
    /// The curriculum stage stamped on the weights published from now on.
    stage: u32,
    book: Rc<Book>,
    foreign: u64,
    first_error: Option<String>,
    last_update: Instant,
}

impl RolloutSource {
    pub fn create(cfg: SourceConfig) -> Result<Self, TransportError> {
        let names = ServiceNames::new(&cfg.run);
        let node = node(&cfg.run, "learner")?;
        let services = Services::create(&node, &names, &cfg.qos)?;
        let acks = (0..cfg.qos.actors as u32)
            .map(|i| AckChannel::create(&node, &names, i))
            .collect::<Result<Vec<_>, _>>()?;
        let ports = acks
            .iter()
            .map(|a| {
                Ok(AckPort {
                    publisher: a
                        .service
                        .publisher_builder()
                        .create()
                        .map_err(ctx("ack publisher"))?,
                    notifier: a.event.notifier_builder().create().map_err(ctx("ack notifier"))?,
                })
            })
            .collect::<Result<Vec<_>, TransportError>>()?;
        let n = cfg.qos.actors;
        Ok(RolloutSource {
            subscriber: services
                .rollouts
                .subscriber_builder()
                .buffer_size(cfg.qos.credits)
                .create()
                .map_err(ctx("rollout subscriber"))?,
            listener: services
                .rollouts_event
                .listener_builder()
                .create()
                .map_err(ctx("rollout listener"))?,
            control: services
                .control
                .subscriber_builder()
                .create()
                .map_err(ctx("control subscriber"))?,
            weights: services
                .weights
                .publisher_builder()
                .initial_max_slice_len(cfg.weights_params.max(1))
                .max_loaned_samples(1)
                .create()
                .map_err(ctx("weights publisher"))?,
            weights_notifier: services
                .weights_event
                .notifier_builder()
                .create()
                .map_err(ctx("weights notifier"))?,
            weights_version: 0,
            stage: 0,
            book: Rc::new(Book {
                ports,
                accounts: RefCell::new((0..n).map(|_| Account::default()).collect()),
                credits: cfg.qos.credits as u64,
            }),
            _node: node,
            services,
            _acks: acks,
            foreign: 0,
            first_error: None,
            last_update: Instant::now(),
            cfg,
        })
    }

    /// Publish a new weights version (copied once into shared memory; actors read it in place).
    pub fn publish_weights(&mut self, params: &[f32], spec_hash: u64) -> Result<u64, TransportError> {
        self.publish_weights_as(params, spec_hash, self.weights_version + 1)
    }

    /// [`publish_weights`](Self::publish_weights) as version `version`, which must be above every
    /// version published before (a resumed learner goes on numbering from its checkpoint's updates).
    pub fn publish_weights_as(
        &mut self,
        params: &[f32],
        spec_hash: u64,
        version: u64,
    ) -> Result<u64, TransportError> {
        if version <= self.weights_version {
            return Err(TransportError(format!(
                "publishing weights: version {version} is not above the last one published, {}",
                self.weights_version
            )));
        }
        let s = self
            .weights
            .loan_slice_uninit(params.len())
            .map_err(ctx("loaning a weights sample"))?;
        let mut s = s.write_from_slice(params);
        self.weights_version = version;
        *s.user_header_mut() = WeightsHeader {
            stage: self.stage,
            ..WeightsHeader::new(self.weights_version, params.len(), spec_hash, now_ns())
        };
        s.send().map_err(ctx("sending weights"))?;
        self.weights_notifier.notify().map_err(ctx("notifying weights"))?;
        Ok(self.weights_version)
    }

    pub fn weights_version(&self) -> u64 {
        self.weights_version
    }

    fn note_error(&mut self, e: String) {
        if self.first_error.is_none() {
            self.first_error = Some(e);
        }
    }

    fn handle_control(&mut self) -> Result<(), TransportError> {
        while let Some(s) = self.control.receive().map_err(ctx("receiving control"))? {
            let m = *s.payload();
            drop(s);
            let kind = match m.kind() {
                Ok(k) => k,
                Err(e) => {
                    self.note_error(e.to_string());
                    continue;
                }
            };
            let a = m.actor_id as usize;
            if a >= self.cfg.qos.actors {
                self.foreign += 1;
                continue;
            }
            {
                let mut accounts = self.book.accounts.borrow_mut();
                let Some(inc) = accounts[a].incarnation(m.incarnation) else {
                    continue; // from an incarnation long retired
                };
                inc.reported_sent = inc.reported_sent.max(m.sent);
                if kind == ControlKind::Goodbye {
                    inc.goodbye = Some(m.sent);
                }
            }
            if kind == ControlKind::Hello {
                // make sure this subscriber is connected to the new publisher before the actor starts
                self.subscriber
                    .update_connections()
                    .map_err(ctx("connecting the rollout subscriber"))?;
                // and hand it the current weights (history) before it acts: late joiners start current
                self.weights
                    .update_connections()
                    .map_err(ctx("updating weights connections"))?;
            }
            // hello and goodbye are answered at once; heartbeats need no answer
            let current = self.book.accounts.borrow()[a].current();
            if current == Some(m.incarnation) && kind != ControlKind::Heartbeat {
                self.book.ack(a, m.incarnation, true);
            }
        }
        Ok(())
    }

    /// Account a received sample; `Some(batch)` if the learner should use it.
    fn admit(&mut self, sample: Sample<Srv, [u8], RolloutHeader>) -> Option<Batch> {
        let header = *sample.user_header();
        let latency_ns = now_ns().saturating_sub(header.t_send_ns);
        let a = header.actor_id as usize;
        if a >= self.cfg.qos.actors {
            self.foreign += 1;
            self.note_error(format!(
                "rollout from actor id {} (expected 0..{})",
                header.actor_id, self.cfg.qos.actors
            ));
            return None;
        }
        // Nothing of a sample is trusted: its layout, its values (a NaN would poison the normalisers
        // and Adam), its policy version (one the learner never published would never turn stale).
        let checked = RolloutView::new(&header, sample.payload())
            .and_then(|v| v.check_finite())
            .map_err(|e| e.to_string())
            .and_then(|()| match header.policy_version > self.weights_version {
                true => Err(format!(
                    "rollout: policy version {}, expected at most {} (the newest weights published)",
                    header.policy_version, self.weights_version
                )),
                false => Ok(()),
            });
        let stale = self
            .cfg
            .max_policy_lag
            .is_some_and(|lag| self.weights_version.saturating_sub(header.policy_version) > lag);
        let deliver = checked
            .and_then(|()| self.book.accounts.borrow_mut()[a].receive(header.incarnation, header.seq, stale));
        let deliver = match deliver {
            Ok(deliver) => deliver,
            Err(e) => {
                self.refuse(a, &e);
                // the actor still needs its credit back (if its incarnation is one kept)
                self.book.accounts.borrow_mut()[a].incarnation(header.incarnation);
                drop(sample);
                self.book.release(a, header.incarnation);
                return None;
            }
        };
        let batch = Batch {
            sample: Some(sample),
            header,
            book: self.book.clone(),
            latency_ns,
        };
        deliver.then_some(batch) // a dropped batch releases its credit right here
    }

    /// Count a refused batch of actor `a`; the first of each actor's is also printed, naming it.
    fn refuse(&mut self, a: usize, why: &str) {
        let first = {
            let mut accounts = self.book.accounts.borrow_mut();
            accounts[a].refused += 1;
            !std::mem::replace(&mut accounts[a].warned, true)
        };
        if first {
            eprintln!("warning: refused a batch from actor {a} (later ones are counted): {why}");
        }
        self.note_error(format!("actor {a}: {why}"));
    }

    /// The next batch, blocking up to `timeout`; `None` on timeout or when `stop()` turns true.
    pub fn recv(
        &mut self,
        timeout: Duration,
        stop: &dyn Fn() -> bool,
    ) -> Result<Option<Batch>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            self.handle_control()?;
            if self.last_update.elapsed() > Duration::from_millis(100) {
                // history is only pushed by the publisher: this is what hands late joiners the weights
                self.weights
                    .update_connections()
                    .map_err(ctx("updating weights connections"))?;
                self.last_update = Instant::now();
            }
            while let Some(s) = self.subscriber.receive().map_err(ctx("receiving a rollout"))? {
                if let Some(b) = self.admit(s) {
                    return Ok(Some(b));
                }
            }
            let now = Instant::now();
            if now >= deadline || stop() {
                return Ok(None);
            }
            let wait = (deadline - now).min(Duration::from_millis(50));
            ports::wait(&self.listener, wait)?;
        }
    }

    /// Publishers currently connected (actors alive, including a dead one not yet cleaned up).
    pub fn publishers(&self) -> usize {
        self.services.rollouts.dynamic_config().number_of_publishers()
    }

    /// Current totals; `closing` also counts batches reported sent that never arrived as lost (use it
    /// at the end of a run, when nothing is in flight any more).
    pub fn stats(&self, closing: bool) -> TransportStats {
        let accounts = self.book.accounts.borrow();
        TransportStats {
            actors: accounts
                .iter()
                .enumerate()
                .map(|(i, a)| a.stats(i as u32, closing))
                .collect(),
            foreign: self.foreign,
            first_error: self.first_error.clone(),
        }
    }
}

impl Received for Batch {
    fn actor_id(&self) -> u32 {
        Batch::actor_id(self)
    }

    fn incarnation(&self) -> u64 {
        Batch::incarnation(self)
    }

    fn seq(&self) -> u64 {
        Batch::seq(self)
    }

    fn policy_version(&self) -> u64 {
        Batch::policy_version(self)
    }

    fn view(&self) -> Result<RolloutView<'_>, LayoutError> {
        Batch::view(self)
    }
}

impl BatchSource for RolloutSource {
    type Batch = Batch;

    fn recv(&mut self, timeout: Duration, stop: &dyn Fn() -> bool) -> Result<Option<Batch>, TransportError> {
        RolloutSource::recv(self, timeout, stop)
    }

    fn publish_weights_as(
        &mut self,
        params: &[f32],
        spec_hash: u64,
        version: u64,
    ) -> Result<u64, TransportError> {
        RolloutSource::publish_weights_as(self, params, spec_hash, version)
    }

    fn weights_version(&self) -> u64 {
        RolloutSource::weights_version(self)
    }

    fn set_stage(&mut self, stage: u32) {
        self.stage = stage;
    }

    fn stats(&self, closing: bool) -> TransportStats {
        RolloutSource::stats(self, closing)
    }

    fn actors_alive(&self) -> usize {
        // connected publishers: a crashed actor counts until the supervisor cleaned up its node
        self.publishers()
    }
}
