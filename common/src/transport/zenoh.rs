//! Actors on other hosts, over Zenoh (the `zenoh` feature): the learner's [`ZenohSource`] and the
//! [`Relay`] a remote host runs between its local actor processes and the learner.
//!
//! Remote actor processes are unchanged: they talk shared memory to their host's relay, which is
//! their "learner" there (a local [`BatchSource`]). The relay holds the host's one Zenoh session and
//! forwards each batch as the same layout bytes (the [`RolloutHeader`], then the payload); the
//! learner validates them on arrival exactly like a shared-memory sample (never trusted). Weights go
//! to each host once per version (newest wins) and the relay publishes them into its shared memory.
//!
//! Nothing the learner acknowledged is lost or counted twice, even when the link drops: the learner
//! takes an actor's batches in sequence order only (a later one after a gap is dropped uncounted)
//! and acknowledges what it received and released; the relay keeps each batch (and the local
//! actor's credit for it) until the learner released it, and sends again, in order, what was not
//! received after [`RESEND_AFTER`] without progress. A repeat is counted as `duplicated`, never
//! used. The credits are thus end to end: a remote actor has as many batches in flight as a local one.
//!
//! Keys (one run's, all under `hive/<run>/`; the join queryable is `hive/join`):
//! - `rollout/<actor>`: host → learner, a batch; `control/<actor>`: hello, heartbeat (batches sent),
//!   goodbye; `ack/<actor>`: learner → host, a [`HostAck`]; `weights`: learner → hosts;
//! - `end`: the learner's run ended (a host's relay then ends too); liveliness `learner`: the
//!   learner's presence (a relay ends when it is gone for [`LEARNER_GONE_AFTER`]).
//!
//! Sessions: the learner is a router that listens; each host a client that connects to the one
//! address it was given (multicast scouting off). Puts use `CongestionControl::Block`: Zenoh's
//! default, `Drop`, drops megabyte batches under load (docs/research/zenoh.md).

use std::collections::VecDeque;
use std::rc::Rc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crossbeam::channel::{Receiver, Sender, TryRecvError, bounded};
use zenoh::Wait;
use zenoh::bytes::ZBytes;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::{CongestionControl, Priority};
use zenoh::query::Queryable;
use zenoh::sample::SampleKind;
use zenoh::{Config as ZConfig, Session};

use crate::shm::messages::ACK_HELLO;
use crate::shm::{
    Ack, ControlKind, ControlMsg, LayoutError, RolloutHeader, RolloutView, RunId, TransportError,
    WeightsHeader, now_ns,
};
use crate::transport::account::Account;
use crate::transport::{ActorStats, BatchSource, Received, TransportStats};

/// The port `hive train --listen` and `hive actors --connect` use unless told otherwise.
pub const DEFAULT_PORT: u16 = 7447;

/// How long a relay waits for progress on a batch it sent before sending it again.
pub const RESEND_AFTER: Duration = Duration::from_secs(2);

/// How often a relay reports each actor's progress (heartbeat with batches sent).
const BEAT_EVERY: Duration = Duration::from_millis(200);

/// An actor is alive (for `actors_alive`) while its host reported on it this recently.
const ALIVE_WITHIN: Duration = Duration::from_secs(5);

/// How long a relay goes on without the learner (a link cut, a learner restart) before it ends.
pub const LEARNER_GONE_AFTER: Duration = Duration::from_secs(15);

/// Fixed-layout messages sent as their bytes.
///
/// # Safety
/// Only for `#[repr(C)]` types of integer fields without padding, for which every byte pattern is a
/// valid value.
unsafe trait Plain: Copy {}

// SAFETY: each is `#[repr(C)]` of u32/u64 fields (and `Column`s, likewise) laid out without padding.
unsafe impl Plain for RolloutHeader {}
unsafe impl Plain for ControlMsg {}
unsafe impl Plain for WeightsHeader {}
unsafe impl Plain for HostAck {}

fn bytes_of<T: Plain>(t: &T) -> &[u8] {
    // SAFETY: `Plain` types have no padding, so all `size_of::<T>()` bytes are initialised.
    unsafe { std::slice::from_raw_parts((t as *const T).cast::<u8>(), size_of::<T>()) }
}

/// The `T` at the start of `bytes`, if there are enough of them.
fn read<T: Plain>(bytes: &[u8]) -> Option<T> {
    (bytes.len() >= size_of::<T>())
        // SAFETY: enough bytes, any bit pattern is a valid `T`, and the read is unaligned.
        .then(|| unsafe { std::ptr::read_unaligned(bytes.as_ptr().cast::<T>()) })
}

/// `T` then `rest`, as one message.
fn message<T: Plain>(t: &T, rest: &[u8]) -> Vec<u8> {
    let mut m = Vec::with_capacity(size_of::<T>() + rest.len());
    m.extend_from_slice(bytes_of(t));
    m.extend_from_slice(rest);
    m
}

/// The learner's acknowledgement to one remote actor: the shared-memory [`Ack`] (credits:
/// `consumed`) and how far its batches arrived in order (`received`: the next sequence number
/// expected), so the relay knows what to send again.
#[derive(Debug, Clone, Copy)]
#[repr(C)]
pub struct HostAck {
    pub ack: Ack,
    pub received: u64,
    pub actor_id: u32,
    pub reserved: u32,
}

/// A payload copied out of a Zenoh sample into 8-byte-aligned memory, as `RolloutView` needs.
struct Aligned {
    words: Vec<u64>,
    len: usize,
}

impl Aligned {
    fn copy(bytes: &[u8]) -> Aligned {
        let mut words = vec![0u64; bytes.len().div_ceil(8)];
        // SAFETY: `words` holds at least `bytes.len()` bytes; u64 memory may be written as bytes.
        let dst = unsafe { std::slice::from_raw_parts_mut(words.as_mut_ptr().cast::<u8>(), bytes.len()) };
        dst.copy_from_slice(bytes);
        Aligned {
            words,
            len: bytes.len(),
        }
    }

    fn bytes(&self) -> &[u8] {
        // SAFETY: the first `len` bytes of `words` were written in `copy`.
        unsafe { std::slice::from_raw_parts(self.words.as_ptr().cast::<u8>(), self.len) }
    }
}

fn zerr(what: &'static str) -> impl Fn(zenoh::Error) -> TransportError {
    move |e| TransportError(format!("zenoh: {what}: {e}"))
}

/// A Zenoh config: no multicast scouting (no LAN discovery, no multicast interface needed), and the
/// key `mode`, `listen/endpoints` or `connect/endpoints` from `entries`.
fn zconfig(entries: &[(&str, String)]) -> Result<ZConfig, TransportError> {
    let mut c = ZConfig::default();
    let mut set = |k: &str, v: &str| {
        c.insert_json5(k, v)
            .map_err(|e| TransportError(format!("zenoh config {k} = {v}: {e}")))
    };
    set("scouting/multicast/enabled", "false")?;
    set("scouting/gossip/enabled", "false")?;
    set("transport/unicast/open_timeout", "3000")?;
    for (k, v) in entries {
        set(k, v)?;
    }
    Ok(c)
}

/// An endpoint as Zenoh spells it: `tcp/HOST:PORT`; a bare `HOST:PORT` or `HOST` gets `tcp/` and the
/// default port.
pub fn endpoint(addr: &str) -> String {
    let rest = addr.strip_prefix("tcp/").unwrap_or(addr);
    if rest
        .rsplit_once(':')
        .is_some_and(|(_, p)| p.parse::<u16>().is_ok())
        && !rest.ends_with(']')
    {
        format!("tcp/{rest}")
    } else {
        format!("tcp/{rest}:{DEFAULT_PORT}")
    }
}

/// What a host asks when it joins.
#[derive(Debug, Clone, serde::Serialize, serde::Deserialize)]
struct JoinRequest {
    host: String,
    count: u32,
}

/// What the learner answers a host that joins: the run, its config, and the actor ids the host's
/// actors have in it.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Joined {
    pub run: String,
    /// The run's config (TOML), as the learner's actors read it.
    pub config: String,
    /// The host's actors are `first_actor..first_actor + count` in the run.
    pub first_actor: u32,
    pub count: u32,
    /// Added to the host's local incarnations, so a host that joins again starts new ones.
    pub incarnation_base: u64,
}

/// The learner's table of hosts and remote actor slots (shared with the join queryable).
#[derive(Debug, Default)]
struct Hosts {
    /// (host name, first actor, count, joins so far)
    joined: Vec<(String, u32, u32, u64)>,
}

/// The learner's end for remote hosts.
#[derive(Debug, Clone)]
pub struct ZenohSourceConfig {
    pub run: RunId,
    /// Where to listen, e.g. `tcp/0.0.0.0:7447`.
    pub listen: String,
    /// Remote actors take the ids `first_remote..first_remote + remote_actors`.
    pub first_remote: u32,
    pub remote_actors: u32,
    /// The run's config as TOML, handed to every host that joins.
    pub config_toml: String,
    /// Batches older than this many policy versions are dropped as stale (`None`: keep all).
    pub max_policy_lag: Option<u64>,
}

/// The per-actor ack publishers and accounts, shared with live batches (which release on drop).
struct Book {
    acks: Vec<Publisher<'static>>,
    accounts: std::cell::RefCell<Vec<Account>>,
    first: u32,
}

impl Book {
    fn ack(&self, idx: usize, incarnation: u64) {
        let accounts = self.accounts.borrow();
        let Some(inc) = accounts[idx].incarnations.get(&incarnation) else {
            return;
        };
        let a = HostAck {
            ack: Ack::new(incarnation, inc.consumed, ACK_HELLO),
            received: inc.next_seq,
            actor_id: self.first + idx as u32,
            reserved: 0,
        };
        // a host that is gone cannot take it; it asks again (sends again) when it is back
        let _ = self.acks[idx].put(bytes_of(&a).to_vec()).wait();
    }

    fn release(&self, idx: usize, incarnation: u64) {
        if let Some(inc) = self.accounts.borrow_mut()[idx].incarnations.get_mut(&incarnation) {
            inc.consumed += 1;
        }
        self.ack(idx, incarnation);
    }
}

/// One batch from a remote actor, in memory of the learner's; dropping it returns the credit.
pub struct RemoteBatch {
    header: RolloutHeader,
    payload: Aligned,
    book: Rc<Book>,
    /// Send → receive, by the two hosts' clocks (only meaningful where they agree).
    pub latency_ns: u64,
}

impl Drop for RemoteBatch {
    fn drop(&mut self) {
        self.book.release(
            (self.header.actor_id - self.book.first) as usize,
            self.header.incarnation,
        );
    }
}

impl Received for RemoteBatch {
    fn actor_id(&self) -> u32 {
        self.header.actor_id
    }
    fn incarnation(&self) -> u64 {
        self.header.incarnation
    }
    fn seq(&self) -> u64 {
        self.header.seq
    }
    fn policy_version(&self) -> u64 {
        self.header.policy_version
    }
    fn view(&self) -> Result<RolloutView<'_>, LayoutError> {
        RolloutView::new(&self.header, self.payload.bytes())
    }
}

enum Inbound {
    Rollout(Vec<u8>),
    Control(Vec<u8>),
}

/// The learner's source of remote actors' batches.
pub struct ZenohSource {
    cfg: ZenohSourceConfig,
    _session: Session,
    _rollouts: Subscriber<()>,
    _control: Subscriber<()>,
    _join: Queryable<()>,
    _presence: zenoh::liveliness::LivelinessToken,
    weights: Publisher<'static>,
    end: Publisher<'static>,
    /// The newest weights message, sent again to a host that joins after it was published.
    last_weights: Option<ZBytes>,
    weights_version: u64,
    stage: u32,
    inbox: Receiver<Inbound>,
    hosts: Arc<Mutex<Hosts>>,
    book: Rc<Book>,
    /// When each remote actor was last reported on.
    seen: Vec<Option<Instant>>,
    foreign: u64,
    /// Batches that arrived after a gap in their actor's sequence (dropped; their host sends again).
    pub out_of_order: u64,
    first_error: Option<String>,
}

/// The bound of the learner's inbox: far above what credits let hosts have in flight, so a full
/// inbox means a host ignores its credits (what does not fit is dropped, uncounted, and sent again).
const INBOX: usize = 4096;

impl ZenohSource {
    /// Listen at `cfg.listen` and serve joins; fails at once if the address cannot be bound.
    pub fn listen(cfg: ZenohSourceConfig) -> Result<ZenohSource, TransportError> {
        let zc = zconfig(&[
            ("mode", "\"router\"".into()),
            ("listen/endpoints", format!("[\"{}\"]", endpoint(&cfg.listen))),
        ])?;
        let session = zenoh::open(zc)
            .wait()
            .map_err(|e| TransportError(format!("cannot listen at {}: {e}", cfg.listen)))?;
        let root = format!("hive/{}", cfg.run);
        let (tx, inbox) = bounded(INBOX);
        let inbound = |tx: Sender<Inbound>, wrap: fn(Vec<u8>) -> Inbound| {
            move |s: zenoh::sample::Sample| {
                let _ = tx.try_send(wrap(s.payload().to_bytes().into_owned()));
            }
        };
        let rollouts = session
            .declare_subscriber(format!("{root}/rollout/*"))
            .callback(inbound(tx.clone(), Inbound::Rollout))
            .wait()
            .map_err(zerr("rollout subscriber"))?;
        let control = session
            .declare_subscriber(format!("{root}/control/*"))
            .callback(inbound(tx, Inbound::Control))
            .wait()
            .map_err(zerr("control subscriber"))?;
        let hosts = Arc::new(Mutex::new(Hosts::default()));
        let join = {
            let hosts = hosts.clone();
            let (run, config, first, slots) = (
                cfg.run.to_string(),
                cfg.config_toml.clone(),
                cfg.first_remote,
                cfg.remote_actors,
            );
            session
                .declare_queryable("hive/join")
                .callback(move |q| {
                    let answer = q
                        .payload()
                        .and_then(|p| serde_json::from_slice::<JoinRequest>(&p.to_bytes()).ok())
                        .ok_or_else(|| "a join without a host name and actor count".to_string())
                        .and_then(|r| {
                            let mut h = hosts.lock().unwrap_or_else(|e| e.into_inner());
                            admit_host(&mut h, &r, first, slots).map(|(first_actor, incarnation_base)| {
                                Joined {
                                    run: run.clone(),
                                    config: config.clone(),
                                    first_actor,
                                    count: r.count,
                                    incarnation_base,
                                }
                            })
                        });
                    let body = match answer {
                        Ok(j) => serde_json::json!({ "joined": j }),
                        Err(e) => serde_json::json!({ "error": e }),
                    };
                    let _ = q.reply("hive/join", body.to_string()).wait();
                })
                .wait()
                .map_err(zerr("join queryable"))?
        };
        let presence = session
            .liveliness()
            .declare_token(format!("{root}/learner"))
            .wait()
            .map_err(zerr("learner presence"))?;
        let weights = session
            .declare_publisher(format!("{root}/weights"))
            .congestion_control(CongestionControl::Block)
            .priority(Priority::DataHigh)
            .wait()
            .map_err(zerr("weights publisher"))?;
        let end = session
            .declare_publisher(format!("{root}/end"))
            .congestion_control(CongestionControl::Block)
            .wait()
            .map_err(zerr("end publisher"))?;
        let acks = (0..cfg.remote_actors)
            .map(|i| {
                session
                    .declare_publisher(format!("{root}/ack/{}", cfg.first_remote + i))
                    .congestion_control(CongestionControl::Block)
                    .priority(Priority::InteractiveHigh)
                    .wait()
                    .map_err(zerr("ack publisher"))
            })
            .collect::<Result<Vec<_>, _>>()?;
        let n = cfg.remote_actors as usize;
        Ok(ZenohSource {
            book: Rc::new(Book {
                acks,
                accounts: std::cell::RefCell::new((0..n).map(|_| Account::default()).collect()),
                first: cfg.first_remote,
            }),
            seen: vec![None; n],
            _session: session,
            _rollouts: rollouts,
            _control: control,
            _join: join,
            _presence: presence,
            weights,
            end,
            last_weights: None,
            weights_version: 0,
            stage: 0,
            inbox,
            hosts,
            foreign: 0,
            out_of_order: 0,
            first_error: None,
            cfg,
        })
    }

    /// Hosts that joined the run so far, and the remote actor slots they took.
    pub fn joined(&self) -> (usize, u32) {
        let h = self.hosts.lock().unwrap_or_else(|e| e.into_inner());
        (h.joined.len(), h.joined.iter().map(|j| j.2).sum())
    }

    fn note_error(&mut self, e: String) {
        if self.first_error.is_none() {
            self.first_error = Some(e);
        }
    }

    /// The slot of actor id `a`, if it is one of this source's remote actors.
    fn slot(&self, a: u32) -> Option<usize> {
        let i = a.checked_sub(self.cfg.first_remote)?;
        (i < self.cfg.remote_actors).then_some(i as usize)
    }

    fn handle_control(&mut self, bytes: &[u8]) {
        let Some(m) = read::<ControlMsg>(bytes) else {
            self.foreign += 1;
            return;
        };
        let kind = match m.kind() {
            Ok(k) => k,
            Err(e) => return self.note_error(e.to_string()),
        };
        let Some(idx) = self.slot(m.actor_id) else {
            self.foreign += 1;
            return;
        };
        self.seen[idx] = Some(Instant::now());
        {
            let mut accounts = self.book.accounts.borrow_mut();
            let Some(inc) = accounts[idx].incarnation(m.incarnation) else {
                return; // from an incarnation long retired
            };
            inc.reported_sent = inc.reported_sent.max(m.sent);
            if kind == ControlKind::Goodbye {
                inc.goodbye = Some(m.sent);
            }
        }
        if kind == ControlKind::Hello {
            // a host that joined after the last publish starts from the current weights
            if let Some(w) = &self.last_weights {
                let _ = self.weights.put(w.clone()).wait();
            }
            self.book.ack(idx, m.incarnation);
        }
    }

    /// Account a batch's bytes; `Some(batch)` to use.
    fn admit(&mut self, bytes: &[u8]) -> Option<RemoteBatch> {
        let Some(header) = read::<RolloutHeader>(bytes) else {
            self.foreign += 1;
            self.note_error(format!(
                "a remote batch of {} bytes, shorter than a header",
                bytes.len()
            ));
            return None;
        };
        let Some(idx) = self.slot(header.actor_id) else {
            self.foreign += 1;
            self.note_error(format!(
                "remote rollout from actor id {} (expected {}..{})",
                header.actor_id,
                self.cfg.first_remote,
                self.cfg.first_remote + self.cfg.remote_actors
            ));
            return None;
        };
        self.seen[idx] = Some(Instant::now());
        let expected = {
            let mut accounts = self.book.accounts.borrow_mut();
            accounts[idx]
                .incarnation(header.incarnation)
                .map(|inc| inc.next_seq)
        };
        match expected {
            Some(next) if header.seq > next => {
                // after a gap: the host sends the missing one and this again, in order
                self.out_of_order += 1;
                return None;
            }
            Some(next) if header.seq < next => {
                // sent again after a link cut, already received: counted, acknowledged, not used
                if let Some(inc) = self.book.accounts.borrow_mut()[idx]
                    .incarnations
                    .get_mut(&header.incarnation)
                {
                    inc.duplicated += 1;
                }
                self.book.ack(idx, header.incarnation);
                return None;
            }
            _ => {}
        }
        let payload = Aligned::copy(&bytes[size_of::<RolloutHeader>()..]);
        let latency_ns = now_ns().saturating_sub(header.t_send_ns);
        // Nothing of a remote batch is trusted, exactly as a shared-memory sample.
        let checked = RolloutView::new(&header, payload.bytes())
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
        let deliver = checked.and_then(|()| {
            self.book.accounts.borrow_mut()[idx].receive(header.incarnation, header.seq, stale)
        });
        let deliver = match deliver {
            Ok(d) => d,
            Err(e) => {
                let first = {
                    let mut accounts = self.book.accounts.borrow_mut();
                    let acct = &mut accounts[idx];
                    acct.refused += 1;
                    if let Some(inc) = acct.incarnations.get_mut(&header.incarnation)
                        && header.seq != u64::MAX
                    {
                        inc.next_seq = inc.next_seq.max(header.seq + 1); // not asked for again
                    }
                    !std::mem::replace(&mut acct.warned, true)
                };
                if first {
                    eprintln!(
                        "warning: refused a batch from remote actor {} (later ones are counted): {e}",
                        header.actor_id
                    );
                }
                self.note_error(format!("actor {}: {e}", header.actor_id));
                self.book.release(idx, header.incarnation);
                return None;
            }
        };
        self.book.ack(idx, header.incarnation); // received: the host need not send it again
        let batch = RemoteBatch {
            header,
            payload,
            book: self.book.clone(),
            latency_ns,
        };
        deliver.then_some(batch) // a stale one is released right here
    }

    fn handle(&mut self, m: Inbound) -> Option<RemoteBatch> {
        match m {
            Inbound::Rollout(b) => self.admit(&b),
            Inbound::Control(b) => {
                self.handle_control(&b);
                None
            }
        }
    }
}

impl Drop for ZenohSource {
    /// The run ended: the hosts' relays end too (instead of waiting for a learner that is gone).
    fn drop(&mut self) {
        let _ = self.end.put(Vec::<u8>::new()).wait();
    }
}

/// Give host `r.host` its actor ids: the same as before if it joined already (with new
/// incarnations), else the next free ones; or why not.
fn admit_host(h: &mut Hosts, r: &JoinRequest, first: u32, slots: u32) -> Result<(u32, u64), String> {
    if let Some(j) = h.joined.iter_mut().find(|j| j.0 == r.host) {
        if j.2 != r.count {
            return Err(format!(
                "host {} joined before with {} actors; join again with --count {}",
                r.host, j.2, j.2
            ));
        }
        j.3 += 1;
        return Ok((j.1, j.3 << 32));
    }
    let taken: u32 = h.joined.iter().map(|j| j.2).sum();
    if r.count == 0 || taken + r.count > slots {
        return Err(format!(
            "the run has {slots} remote actor slots and {} are free; asked for {}",
            slots - taken,
            r.count
        ));
    }
    h.joined.push((r.host.clone(), first + taken, r.count, 0));
    Ok((first + taken, 0))
}

impl BatchSource for ZenohSource {
    type Batch = RemoteBatch;

    fn recv(
        &mut self,
        timeout: Duration,
        stop: &dyn Fn() -> bool,
    ) -> Result<Option<RemoteBatch>, TransportError> {
        let deadline = Instant::now() + timeout;
        loop {
            loop {
                match self.inbox.try_recv() {
                    Ok(m) => {
                        if let Some(b) = self.handle(m) {
                            return Ok(Some(b));
                        }
                    }
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => {
                        return Err(TransportError("the Zenoh session closed".into()));
                    }
                }
            }
            let now = Instant::now();
            if now >= deadline || stop() {
                return Ok(None);
            }
            let wait = (deadline - now).min(Duration::from_millis(50));
            if let Ok(m) = self.inbox.recv_timeout(wait)
                && let Some(b) = self.handle(m)
            {
                return Ok(Some(b));
            }
        }
    }

    fn publish_weights_as(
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
        let header = WeightsHeader {
            stage: self.stage,
            ..WeightsHeader::new(version, params.len(), spec_hash, now_ns())
        };
        let mut body = Vec::with_capacity(params.len() * 4);
        for p in params {
            body.extend_from_slice(&p.to_le_bytes());
        }
        let w = ZBytes::from(message(&header, &body));
        self.weights
            .put(w.clone())
            .wait()
            .map_err(zerr("publishing weights"))?;
        self.last_weights = Some(w);
        self.weights_version = version;
        Ok(version)
    }

    fn weights_version(&self) -> u64 {
        self.weights_version
    }

    fn set_stage(&mut self, stage: u32) {
        self.stage = stage;
    }

    fn stats(&self, closing: bool) -> TransportStats {
        let accounts = self.book.accounts.borrow();
        TransportStats {
            actors: accounts
                .iter()
                .enumerate()
                .map(|(i, a)| a.stats(self.cfg.first_remote + i as u32, closing))
                .collect(),
            foreign: self.foreign,
            first_error: self.first_error.clone(),
        }
    }

    fn actors_alive(&self) -> usize {
        self.seen
            .iter()
            .filter(|s| s.is_some_and(|t| t.elapsed() < ALIVE_WITHIN))
            .count()
    }
}

/// A host's end: one client session to the learner, joined to its run.
pub struct HostLink {
    pub joined: Joined,
    /// The address it connected to, for messages.
    pub addr: String,
    _session: Session,
    rollouts: Publisher<'static>,
    control: Publisher<'static>,
    _acks: Subscriber<()>,
    _weights: Subscriber<()>,
    _learner: Subscriber<()>,
    _end: Subscriber<()>,
    ended: Arc<AtomicBool>,
    acks: Receiver<HostAck>,
    /// The newest weights message not yet taken (newest wins).
    newest_weights: Arc<Mutex<Option<Vec<u8>>>>,
    learner_present: Arc<AtomicBool>,
}

/// How long [`join`] keeps trying to reach the learner.
pub const JOIN_PATIENCE: Duration = Duration::from_secs(10);

/// Connect to the learner at `addr` and join its run with `count` actors as host `host`: the run's id,
/// config and this host's actor ids. A wrong address or a run that ended fails within seconds,
/// saying which.
pub fn join(addr: &str, host: &str, count: u32) -> Result<HostLink, TransportError> {
    let ep = endpoint(addr);
    let zc = zconfig(&[
        ("mode", "\"client\"".into()),
        ("connect/endpoints", format!("[\"{ep}\"]")),
    ])?;
    // A learner host and its actor hosts are often started together (systemd, a test, k8s): keep
    // trying for a few seconds before saying nobody listens there.
    let t0 = Instant::now();
    let session = loop {
        match zenoh::open(zc.clone()).wait() {
            Ok(s) => break s,
            Err(_) if t0.elapsed() < JOIN_PATIENCE => std::thread::sleep(Duration::from_millis(250)),
            Err(e) => {
                return Err(TransportError(format!(
                    "no learner answers at {ep} within {} s (is `hive train --listen` running there, and the address right?): {e}",
                    JOIN_PATIENCE.as_secs()
                )));
            }
        }
    };
    let request = serde_json::json!({ "host": host, "count": count }).to_string();
    let no_run = || {
        TransportError(format!(
            "{ep} answers but no run takes actors there (the run may have ended)"
        ))
    };
    // The learner listens before it answers joins (it declares that once its run is set up): ask
    // again until the patience is spent. A join asked twice is answered with the same actor ids.
    let reply = loop {
        let replies = session
            .get("hive/join")
            .payload(request.clone())
            .timeout(Duration::from_secs(3))
            .wait()
            .map_err(zerr("asking to join"))?;
        match replies.recv_timeout(Duration::from_secs(4)) {
            Ok(Some(reply)) => break reply,
            _ if t0.elapsed() < JOIN_PATIENCE => std::thread::sleep(Duration::from_millis(250)),
            Ok(None) => return Err(no_run()),
            Err(e) => return Err(TransportError(format!("zenoh: waiting for the join answer: {e}"))),
        }
    };
    let sample = reply.result().map_err(|_| no_run())?;
    let answer: serde_json::Value = serde_json::from_slice(&sample.payload().to_bytes())
        .map_err(|e| TransportError(format!("the learner's join answer is not JSON: {e}")))?;
    if let Some(e) = answer.get("error").and_then(|e| e.as_str()) {
        return Err(TransportError(format!(
            "the learner at {ep} refused this host: {e}"
        )));
    }
    let joined: Joined = answer
        .get("joined")
        .cloned()
        .ok_or_else(|| TransportError("the learner's join answer has neither `joined` nor `error`".into()))
        .and_then(|j| {
            serde_json::from_value(j).map_err(|e| TransportError(format!("the learner's join answer: {e}")))
        })?;
    let root = format!("hive/{}", joined.run);
    let rollouts = session
        .declare_publisher(format!("{root}/rollout/{}", joined.first_actor))
        .congestion_control(CongestionControl::Block)
        .priority(Priority::Data)
        .wait()
        .map_err(zerr("rollout publisher"))?;
    let control = session
        .declare_publisher(format!("{root}/control/{}", joined.first_actor))
        .congestion_control(CongestionControl::Block)
        .priority(Priority::InteractiveHigh)
        .wait()
        .map_err(zerr("control publisher"))?;
    let (tx, acks) = bounded(INBOX);
    let (first, n) = (joined.first_actor, joined.count);
    let ack_sub = session
        .declare_subscriber(format!("{root}/ack/*"))
        .callback(move |s| {
            if let Some(a) = read::<HostAck>(&s.payload().to_bytes())
                && a.ack.validate().is_ok()
                && (first..first + n).contains(&a.actor_id)
            {
                let _ = tx.try_send(a);
            }
        })
        .wait()
        .map_err(zerr("ack subscriber"))?;
    let newest_weights = Arc::new(Mutex::new(None));
    let weights_sub = {
        let slot = newest_weights.clone();
        session
            .declare_subscriber(format!("{root}/weights"))
            .callback(move |s| {
                *slot.lock().unwrap_or_else(|e| e.into_inner()) = Some(s.payload().to_bytes().into_owned());
            })
            .wait()
            .map_err(zerr("weights subscriber"))?
    };
    let learner_present = Arc::new(AtomicBool::new(false));
    let learner = {
        let present = learner_present.clone();
        session
            .liveliness()
            .declare_subscriber(format!("{root}/learner"))
            .history(true)
            .callback(move |s| present.store(s.kind() == SampleKind::Put, Ordering::Relaxed))
            .wait()
            .map_err(zerr("learner presence"))?
    };
    let ended = Arc::new(AtomicBool::new(false));
    let end = {
        let ended = ended.clone();
        session
            .declare_subscriber(format!("{root}/end"))
            .callback(move |_| ended.store(true, Ordering::Relaxed))
            .wait()
            .map_err(zerr("end subscriber"))?
    };
    Ok(HostLink {
        joined,
        _end: end,
        ended,
        addr: ep,
        _session: session,
        rollouts,
        control,
        _acks: ack_sub,
        _weights: weights_sub,
        _learner: learner,
        acks,
        newest_weights,
        learner_present,
    })
}

/// One local actor's batches on their way to the learner.
struct Forwarded<B> {
    /// The run's incarnation of the local actor (the host's base added).
    incarnation: u64,
    /// Sent to the learner and not yet released by it: (seq, the local batch, its message).
    held: VecDeque<(u64, B, ZBytes)>,
    /// Batches of this incarnation forwarded, and released (popped from `held`).
    forwarded: u64,
    released: u64,
    /// The learner's newest ack: batches received in order.
    received: u64,
    progress_at: Instant,
    beat_at: Option<Instant>,
}

/// What a relay did, for its report.
#[derive(Debug, Default, Clone, Copy, PartialEq, Eq)]
pub struct RelayStats {
    pub forwarded: u64,
    pub resent: u64,
    pub weights: u64,
}

/// A host's bridge: batches from its local actors (a local [`BatchSource`]) to the learner, the
/// learner's weights into the local source, credits end to end.
pub struct Relay<S: BatchSource> {
    pub link: HostLink,
    pub local: S,
    actors: Vec<Option<Forwarded<S::Batch>>>,
    pub stats: RelayStats,
    learner_gone_since: Option<Instant>,
    /// When the relay last asked for the current weights (while it has none).
    asked_at: Option<Instant>,
}

impl<S: BatchSource> Relay<S> {
    /// `local` serves local actor ids `0..link.joined.count`.
    pub fn new(link: HostLink, local: S) -> Self {
        let n = link.joined.count as usize;
        Relay {
            link,
            local,
            actors: (0..n).map(|_| None).collect(),
            stats: RelayStats::default(),
            learner_gone_since: None,
            asked_at: None,
        }
    }

    /// Forward until `stop()` or the run ended, or until the learner is gone for
    /// [`LEARNER_GONE_AFTER`] (an error saying so).
    pub fn run(&mut self, stop: &dyn Fn() -> bool) -> Result<(), TransportError> {
        while !stop() && !self.run_ended() {
            self.step(Duration::from_millis(20))?;
        }
        self.goodbye();
        Ok(())
    }

    /// One round: a local batch (waiting up to `wait`), acks, weights, resends, progress reports.
    pub fn step(&mut self, wait: Duration) -> Result<(), TransportError> {
        if let Some(b) = self.local.recv(wait, &|| false)? {
            self.forward(b)?;
        }
        while let Ok(a) = self.link.acks.try_recv() {
            self.on_ack(a);
        }
        let newest = self
            .link
            .newest_weights
            .lock()
            .unwrap_or_else(|e| e.into_inner())
            .take();
        if let Some(w) = newest {
            self.on_weights(&w)?;
        }
        let now = Instant::now();
        if self.local.weights_version() == 0
            && self
                .asked_at
                .is_none_or(|t| now.duration_since(t) > BEAT_EVERY * 5)
        {
            // a hello makes the learner send its current weights again: its first put may have come
            // before this host's subscriber reached it
            let j = &self.link.joined;
            let m = ControlMsg::new(ControlKind::Hello, j.first_actor, j.incarnation_base, 0, now_ns());
            self.link
                .control
                .put(bytes_of(&m).to_vec())
                .wait()
                .map_err(zerr("asking for weights"))?;
            self.asked_at = Some(now);
        }
        for i in 0..self.actors.len() {
            self.resend_and_beat(i, now)?;
        }
        if self.link.learner_present.load(Ordering::Relaxed) {
            self.learner_gone_since = None;
        } else if self.learner_gone_since.get_or_insert(now).elapsed() > LEARNER_GONE_AFTER {
            return Err(TransportError(format!(
                "the learner at {} is gone (the run ended, or the link is down) for {:.0} s",
                self.link.addr,
                LEARNER_GONE_AFTER.as_secs_f64()
            )));
        }
        Ok(())
    }

    /// The learner said its run ended.
    pub fn run_ended(&self) -> bool {
        self.link.ended.load(Ordering::Relaxed)
    }

    fn forward(&mut self, b: S::Batch) -> Result<(), TransportError> {
        let i = b.actor_id() as usize;
        if i >= self.actors.len() {
            return Ok(()); // the local source only serves our ids; dropping returns the credit
        }
        let incarnation = self.link.joined.incarnation_base + b.incarnation();
        if self.actors[i]
            .as_ref()
            .is_none_or(|f| f.incarnation != incarnation)
        {
            // a new local incarnation: the old one's batches died with its process
            self.actors[i] = Some(Forwarded {
                incarnation,
                held: VecDeque::new(),
                forwarded: 0,
                released: 0,
                received: 0,
                progress_at: Instant::now(),
                beat_at: None,
            });
        }
        let Some(f) = self.actors[i].as_mut() else {
            return Ok(());
        };
        let view = b
            .view()
            .map_err(|e| TransportError(format!("a local batch of actor {i}: {e}")))?;
        let mut header = *view.header();
        header.actor_id = self.link.joined.first_actor + i as u32;
        header.incarnation = incarnation;
        header.seq = f.forwarded; // numbered by what this relay forwarded of the incarnation
        let payload = view
            .payload()
            .get(..header.payload_bytes as usize)
            .unwrap_or(view.payload());
        let m = ZBytes::from(message(&header, payload));
        if f.held.is_empty() {
            f.progress_at = Instant::now();
        }
        f.held.push_back((header.seq, b, m.clone()));
        f.forwarded += 1;
        self.stats.forwarded += 1;
        self.link.rollouts.put(m).wait().map_err(zerr("sending a batch"))
    }

    fn on_ack(&mut self, a: HostAck) {
        let i = (a.actor_id - self.link.joined.first_actor) as usize;
        let Some(f) = self.actors.get_mut(i).and_then(Option::as_mut) else {
            return;
        };
        if a.ack.incarnation != f.incarnation {
            return;
        }
        if a.received > f.received {
            f.received = a.received;
            f.progress_at = Instant::now();
        }
        // the learner released `consumed` batches: give their local credits back, oldest first
        while f.released < a.ack.consumed && f.held.front().is_some_and(|h| h.0 < f.received) {
            f.held.pop_front();
            f.released += 1;
        }
    }

    fn on_weights(&mut self, w: &[u8]) -> Result<(), TransportError> {
        let Some(h) = read::<WeightsHeader>(w) else {
            return Ok(());
        };
        let body = &w[size_of::<WeightsHeader>()..];
        if h.validate(body.len() / 4, 0).is_err()
            || !body.len().is_multiple_of(4)
            || h.version <= self.local.weights_version()
        {
            return Ok(()); // not weights, or not newer: the local actors keep theirs
        }
        let params: Vec<f32> = body
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        self.local.set_stage(h.stage);
        self.local.publish_weights_as(&params, h.spec_hash, h.version)?;
        self.stats.weights += 1;
        Ok(())
    }

    fn resend_and_beat(&mut self, i: usize, now: Instant) -> Result<(), TransportError> {
        let first = self.link.joined.first_actor;
        let Some(f) = self.actors[i].as_mut() else {
            return Ok(());
        };
        let unreceived = f.held.iter().filter(|h| h.0 >= f.received);
        if f.held.back().is_some_and(|h| h.0 >= f.received)
            && now.duration_since(f.progress_at) > RESEND_AFTER
        {
            for (_, _, m) in unreceived {
                self.link
                    .rollouts
                    .put(m.clone())
                    .wait()
                    .map_err(zerr("sending a batch again"))?;
                self.stats.resent += 1;
            }
            f.progress_at = now;
        }
        if f.beat_at.is_none_or(|t| now.duration_since(t) >= BEAT_EVERY) {
            let kind = if f.beat_at.is_none() {
                ControlKind::Hello
            } else {
                ControlKind::Heartbeat
            };
            let m = ControlMsg::new(kind, first + i as u32, f.incarnation, f.forwarded, now_ns());
            self.link
                .control
                .put(bytes_of(&m).to_vec())
                .wait()
                .map_err(zerr("sending progress"))?;
            f.beat_at = Some(now);
        }
        Ok(())
    }

    /// Tell the learner every actor of this host stops, with what it sent.
    pub fn goodbye(&mut self) {
        let first = self.link.joined.first_actor;
        for (i, f) in self.actors.iter().enumerate() {
            if let Some(f) = f {
                let m = ControlMsg::new(
                    ControlKind::Goodbye,
                    first + i as u32,
                    f.incarnation,
                    f.forwarded,
                    now_ns(),
                );
                let _ = self.link.control.put(bytes_of(&m).to_vec()).wait();
            }
        }
    }

    /// The remote actors of this host as the learner counts them (for a report): the local source's
    /// totals, ids moved to the run's.
    pub fn local_stats(&self) -> Vec<ActorStats> {
        let first = self.link.joined.first_actor;
        self.local
            .stats(false)
            .actors
            .into_iter()
            .map(|s| ActorStats {
                actor_id: first + s.actor_id,
                ..s
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shm::{DType, ObsFormat, RolloutLayout};
    use crate::transport::channels;
    use crate::transport::{BatchSink, Loaned};
    use std::sync::atomic::AtomicBool;

    const NEVER: &dyn Fn() -> bool = &|| false;

    fn layout() -> RolloutLayout {
        let obs = ObsFormat {
            len: 4,
            dtype: DType::F32,
        };
        RolloutLayout::ppo(8, 1, obs, 1)
    }

    /// A port on 127.0.0.1 nothing listens on right now.
    fn free_port() -> u16 {
        std::net::TcpListener::bind("127.0.0.1:0")
            .and_then(|l| l.local_addr())
            .map(|a| a.port())
            .expect("a free port")
    }

    fn source(port: u16, first_remote: u32, remote_actors: u32) -> ZenohSource {
        ZenohSource::listen(ZenohSourceConfig {
            run: RunId::generate(),
            listen: format!("tcp/127.0.0.1:{port}"),
            first_remote,
            remote_actors,
            config_toml: "[run]\n".into(),
            max_policy_lag: None,
        })
        .expect("listening on loopback")
    }

    /// A valid batch's bytes from actor `actor`, `incarnation`, `seq`, as a relay sends them.
    fn batch(actor: u32, incarnation: u64, seq: u64) -> Vec<u8> {
        let l = layout();
        let mut h = l.header();
        h.actor_id = actor;
        h.incarnation = incarnation;
        h.seq = seq;
        message(&h, &vec![0u8; l.payload_bytes()])
    }

    #[test]
    fn endpoints_get_tcp_and_the_default_port() {
        assert_eq!(endpoint("10.0.0.1"), "tcp/10.0.0.1:7447");
        assert_eq!(endpoint("10.0.0.1:9000"), "tcp/10.0.0.1:9000");
        assert_eq!(endpoint("tcp/0.0.0.0:7447"), "tcp/0.0.0.0:7447");
    }

    #[test]
    fn messages_round_trip_and_short_ones_are_refused() {
        let m = ControlMsg::new(ControlKind::Goodbye, 3, 4, 5, 6);
        let back = read::<ControlMsg>(&message(&m, &[])).expect("long enough");
        assert_eq!((back.actor_id, back.incarnation, back.sent), (3, 4, 5));
        assert!(read::<ControlMsg>(&bytes_of(&m)[..10]).is_none());
        assert!(read::<RolloutHeader>(&[0u8; 7]).is_none());
    }

    /// The learner takes an actor's batches in order only: one after a gap is dropped uncounted (its
    /// host sends it again), one received before is counted a duplicate and not used; a forged one
    /// is refused; nothing is lost.
    #[test]
    fn batches_are_taken_in_order_once_and_forged_ones_refused() {
        let mut s = source(free_port(), 2, 1);
        assert!(s.admit(&batch(2, 0, 1)).is_none(), "after a gap");
        assert_eq!(s.out_of_order, 1);
        let b0 = s.admit(&batch(2, 0, 0)).expect("in order");
        assert_eq!((b0.actor_id(), b0.seq()), (2, 0));
        assert!(b0.view().is_ok());
        let b1 = s.admit(&batch(2, 0, 1)).expect("sent again, now in order");
        assert!(s.admit(&batch(2, 0, 0)).is_none(), "a repeat");
        assert!(
            s.admit(&batch(7, 0, 0)).is_none(),
            "not a remote actor of this run"
        );
        let mut forged = batch(2, 0, 2);
        forged[0] ^= 0xff; // the magic
        assert!(s.admit(&forged).is_none());
        assert!(s.admit(&forged[..100]).is_none(), "shorter than a header");
        drop((b0, b1));
        let st = s.stats(true);
        let a = st.actors[0];
        assert_eq!(
            (a.actor_id, a.received, a.lost, a.duplicated, a.refused),
            (2, 2, 0, 1, 1)
        );
        assert_eq!(st.foreign, 2);
    }

    #[test]
    fn joining_where_nothing_listens_fails_naming_the_address() {
        let port = free_port();
        let e = join(&format!("tcp/127.0.0.1:{port}"), "h", 1)
            .err()
            .expect("nothing listens");
        assert!(
            e.0.contains(&format!("no learner answers at tcp/127.0.0.1:{port}")),
            "{e}"
        );
    }

    #[test]
    fn a_host_asking_for_more_actors_than_the_run_has_slots_is_refused() {
        let port = free_port();
        let _s = source(port, 1, 2);
        let e = join(&format!("127.0.0.1:{port}"), "h", 3)
            .err()
            .expect("too many");
        assert!(
            e.0.contains("2 remote actor slots and 2 are free; asked for 3"),
            "{e}"
        );
        let mut h = Hosts::default();
        let r = |host: &str, count| JoinRequest {
            host: host.into(),
            count,
        };
        assert_eq!(admit_host(&mut h, &r("a", 1), 1, 2), Ok((1, 0)));
        assert_eq!(admit_host(&mut h, &r("b", 1), 1, 2), Ok((2, 0)));
        assert_eq!(
            admit_host(&mut h, &r("a", 1), 1, 2),
            Ok((1, 1 << 32)),
            "a again: new incarnations"
        );
        assert!(admit_host(&mut h, &r("c", 1), 1, 2).is_err());
    }

    /// End to end over loopback: a host of two actors joins, gets the config and the weights, its
    /// actors' batches arrive validated under their run ids, and the credits come back from the
    /// learner to the actors.
    #[test]
    fn a_host_joins_gets_weights_and_its_batches_arrive_with_credits_end_to_end() {
        let port = free_port();
        let mut s = source(port, 1, 2);
        s.publish_weights_as(&[0.5, 1.5], 9, 1).expect("weights");
        let link = join(&format!("tcp/127.0.0.1:{port}"), "host-a", 2).expect("joined");
        assert_eq!((link.joined.first_actor, link.joined.count), (1, 2));
        assert_eq!(link.joined.config, "[run]\n");
        let (local, mut sinks) = channels::connect(&[layout(), layout()], 1, None);
        let mut relay = Relay::new(link, local);
        let stop = AtomicBool::new(false);
        std::thread::scope(|t| {
            let relaying = t.spawn(|| relay.run(&|| stop.load(Ordering::Relaxed)));
            let deadline = Instant::now() + Duration::from_secs(60);
            // the learner answers the host's hello with the current weights
            while sinks[1].weights().expect("weights").is_none() {
                assert!(Instant::now() < deadline, "no weights reached the host");
                let _ = s.recv(Duration::from_millis(20), NEVER).expect("recv");
            }
            assert_eq!(sinks[1].current_weights(), Some((1, &[0.5, 1.5][..])));
            for round in 0..3u64 {
                for sink in sinks.iter_mut() {
                    let mut l = sink.loan(NEVER).expect("loan").expect("a credit");
                    let _ = l.writer();
                    sink.send(l, 1).expect("send");
                }
                let mut got = Vec::new();
                while got.len() < 2 {
                    assert!(Instant::now() < deadline, "batches did not arrive");
                    if let Some(b) = s.recv(Duration::from_millis(50), NEVER).expect("recv") {
                        assert!(b.view().is_ok());
                        got.push((b.actor_id(), b.seq()));
                    }
                }
                got.sort();
                assert_eq!(got, vec![(1, round), (2, round)]);
            }
            stop.store(true, Ordering::Relaxed);
            relaying.join().expect("relay thread").expect("relay");
        });
        let st = s.final_stats(Duration::from_millis(500));
        assert_eq!(st.lost(), 0, "{st:?}");
        assert_eq!(st.actors.iter().map(|a| a.received).sum::<u64>(), 6);
        assert_eq!(s.joined(), (1, 2));
        assert_eq!(relay.stats.weights, 1);
    }
}
