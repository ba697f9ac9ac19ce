//! The run's iceoryx2 services, created by the learner and opened by actors and the supervisor with
//! the same types and the QoS defined once here.
//!
//! Nodes and WaitSets are built with `SignalHandlingMode::Disabled`: Hive handles SIGINT/SIGTERM itself
//! (signal-hook flags, checked in every loop), because iceoryx2's own handling swallows Ctrl-C once a
//! process blocks in a WaitSet.

use super::layout::RolloutHeader;
use super::messages::{Ack, ControlMsg, WeightsHeader};
use super::names::{RunId, ServiceNames, iox_config};
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use std::time::{Duration, Instant};

pub type Srv = ipc::Service;
pub type RolloutService = publish_subscribe::PortFactory<Srv, [u8], RolloutHeader>;
pub type RolloutPublisher = Publisher<Srv, [u8], RolloutHeader>;
pub type RolloutSubscriber = Subscriber<Srv, [u8], RolloutHeader>;
pub type WeightsService = publish_subscribe::PortFactory<Srv, [f32], WeightsHeader>;
pub type WeightsPublisher = Publisher<Srv, [f32], WeightsHeader>;
pub type WeightsSubscriber = Subscriber<Srv, [f32], WeightsHeader>;
pub type ControlService = publish_subscribe::PortFactory<Srv, ControlMsg, ()>;
pub type ControlPublisher = Publisher<Srv, ControlMsg, ()>;
pub type ControlSubscriber = Subscriber<Srv, ControlMsg, ()>;
pub type AckService = publish_subscribe::PortFactory<Srv, Ack, ()>;
pub type AckPublisher = Publisher<Srv, Ack, ()>;
pub type AckSubscriber = Subscriber<Srv, Ack, ()>;
pub type EventService = event::PortFactory<Srv>;
pub type IoxNode = Node<Srv>;
pub type IoxListener = Listener<Srv>;
pub type IoxNotifier = Notifier<Srv>;

/// A transport failure, with what was being done.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct TransportError(pub String);

impl std::fmt::Display for TransportError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for TransportError {}

/// `map_err(ctx("creating the rollout service"))`.
pub fn ctx<E: std::fmt::Debug>(what: &str) -> impl FnOnce(E) -> TransportError + '_ {
    move |e| TransportError(format!("{what}: {e:?}"))
}

/// Block on `listener` up to `timeout` (consuming its wake-ups). A signal interrupting the wait is not
/// an error: the caller's loop checks its signal flags next.
pub fn wait(listener: &IoxListener, timeout: Duration) -> Result<(), TransportError> {
    match listener.timed_wait(|_| {}, timeout) {
        Ok(_) => Ok(()),
        Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(()),
        Err(e) => Err(TransportError(format!("waiting on a listener: {e:?}"))),
    }
}

/// The sizes every participant must agree on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Qos {
    pub actors: usize,
    /// Batches one actor may have in flight (sent, not yet released by the learner).
    pub credits: usize,
    /// Rollout samples the learner may hold at once (PPO sync holds one per actor).
    pub max_held: usize,
}

impl Qos {
    /// Publisher slots: a restarted actor may open its publisher before its dead predecessor's slot is
    /// cleaned up.
    fn ports(&self) -> usize {
        2 * self.actors + 2
    }

    fn nodes(&self) -> usize {
        2 * self.actors + 4
    }

    /// Rollout samples each actor's publisher preallocates: its credits, those the learner may hold,
    /// and the one it has on loan.
    pub fn samples_per_actor(&self) -> usize {
        self.credits + self.max_held + 1
    }

    /// Shared memory a run with these sizes maps, for the `/dev/shm` check (iceoryx2 preallocates
    /// `subscribers × (buffer + borrowed) + history + loaned` samples per publisher).
    pub fn planned_bytes(&self, rollout_payload_bytes: usize, weights_params: usize) -> u64 {
        let per_actor = self.samples_per_actor() as u64 * rollout_payload_bytes as u64;
        let weights = (self.ports() * 3 + 2) as u64 * (weights_params as u64 * 4);
        per_actor * self.actors as u64 + weights + (1 << 20)
    }
}

/// A node of this run, with iceoryx2's signal handling off (see the module comment).
pub fn node(run: &RunId, name: &str) -> Result<IoxNode, TransportError> {
    let cfg = iox_config(run).map_err(|e| TransportError(e.0))?;
    let node_name = NodeName::new(name).map_err(ctx("node name"))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(&cfg)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Srv>()
        .map_err(ctx("creating an iceoryx2 node"))
}

pub fn waitset() -> Result<WaitSet<Srv>, TransportError> {
    WaitSetBuilder::new()
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<Srv>()
        .map_err(ctx("creating a WaitSet"))
}

/// Retry `f` (an `open()`) until the learner has created the service or `timeout` passed.
pub fn open_retry<T, E: std::fmt::Debug>(
    what: &str,
    timeout: Duration,
    stop: &dyn Fn() -> bool,
    mut f: impl FnMut() -> Result<T, E>,
) -> Result<T, TransportError> {
    let t0 = Instant::now();
    loop {
        match f() {
            Ok(v) => return Ok(v),
            Err(e) if t0.elapsed() >= timeout || stop() => {
                return Err(TransportError(format!(
                    "opening {what}: not available after {:.1} s (is the learner running?): {e:?}",
                    t0.elapsed().as_secs_f64()
                )));
            }
            Err(_) => std::thread::sleep(Duration::from_millis(10)),
        }
    }
}

/// All services of a run, from one side's node.
pub struct Services {
    pub rollouts: RolloutService,
    pub rollouts_event: EventService,
    pub control: ControlService,
    pub control_event: EventService,
    pub weights: WeightsService,
    pub weights_event: EventService,
}

impl Services {
    /// The learner creates everything (it is the subscriber of rollouts and the owner of weights).
    pub fn create(node: &IoxNode, names: &ServiceNames, q: &Qos) -> Result<Self, TransportError> {
        let (ports, nodes) = (q.ports(), q.nodes());
        let rn = names.rollouts().map_err(|e| TransportError(e.0))?;
        let cn = names.control().map_err(|e| TransportError(e.0))?;
        let wn = names.weights().map_err(|e| TransportError(e.0))?;
        Ok(Services {
            rollouts: node
                .service_builder(&rn)
                .publish_subscribe::<[u8]>()
                .user_header::<RolloutHeader>()
                .payload_alignment(Alignment::new(64).ok_or(TransportError("alignment".into()))?)
                .max_publishers(ports)
                .max_subscribers(1)
                .max_nodes(nodes)
                .history_size(0)
                .subscriber_max_buffer_size(q.credits)
                .subscriber_max_borrowed_samples(q.max_held)
                .enable_safe_overflow(false)
                .create()
                .map_err(ctx("creating the rollout service"))?,
            rollouts_event: event_builder(node, &rn)
                .max_notifiers(ports)
                .max_listeners(1)
                .max_nodes(nodes)
                .create()
                .map_err(ctx("creating the rollout event"))?,
            control: node
                .service_builder(&cn)
                .publish_subscribe::<ControlMsg>()
                .max_publishers(ports)
                .max_subscribers(2)
                .max_nodes(nodes)
                .history_size(0)
                .subscriber_max_buffer_size(16)
                .subscriber_max_borrowed_samples(2)
                .enable_safe_overflow(true)
                .create()
                .map_err(ctx("creating the control service"))?,
            control_event: event_builder(node, &cn)
                .max_notifiers(ports)
                .max_listeners(2)
                .max_nodes(nodes)
                .create()
                .map_err(ctx("creating the control event"))?,
            weights: node
                .service_builder(&wn)
                .publish_subscribe::<[f32]>()
                .user_header::<WeightsHeader>()
                .payload_alignment(Alignment::new(64).ok_or(TransportError("alignment".into()))?)
                .max_publishers(1)
                .max_subscribers(ports)
                .max_nodes(nodes)
                .history_size(1)
                .subscriber_max_buffer_size(1)
                .subscriber_max_borrowed_samples(2)
                .enable_safe_overflow(true)
                .create()
                .map_err(ctx("creating the weights service"))?,
            weights_event: event_builder(node, &wn)
                .max_notifiers(1)
                .max_listeners(ports)
                .max_nodes(nodes)
                .create()
                .map_err(ctx("creating the weights event"))?,
        })
    }

    /// Actors open what the learner created (types must match; QoS is the creator's).
    pub fn open(
        node: &IoxNode,
        names: &ServiceNames,
        timeout: Duration,
        stop: &dyn Fn() -> bool,
    ) -> Result<Self, TransportError> {
        let rn = names.rollouts().map_err(|e| TransportError(e.0))?;
        let cn = names.control().map_err(|e| TransportError(e.0))?;
        let wn = names.weights().map_err(|e| TransportError(e.0))?;
        Ok(Services {
            rollouts: open_retry("the rollout service", timeout, stop, || {
                node.service_builder(&rn)
                    .publish_subscribe::<[u8]>()
                    .user_header::<RolloutHeader>()
                    .open()
            })?,
            rollouts_event: open_retry("the rollout event", timeout, stop, || {
                node.service_builder(&rn).event().open()
            })?,
            control: open_retry("the control service", timeout, stop, || {
                node.service_builder(&cn).publish_subscribe::<ControlMsg>().open()
            })?,
            control_event: open_retry("the control event", timeout, stop, || {
                node.service_builder(&cn).event().open()
            })?,
            weights: open_retry("the weights service", timeout, stop, || {
                node.service_builder(&wn)
                    .publish_subscribe::<[f32]>()
                    .user_header::<WeightsHeader>()
                    .open()
            })?,
            weights_event: open_retry("the weights event", timeout, stop, || {
                node.service_builder(&wn).event().open()
            })?,
        })
    }
}

fn event_builder(node: &IoxNode, name: &ServiceName) -> iceoryx2::service::builder::event::Builder<Srv> {
    node.service_builder(name).event()
}

/// The control channel only (what the supervisor needs: it reads heartbeats).
pub fn open_control(
    node: &IoxNode,
    names: &ServiceNames,
    timeout: Duration,
    stop: &dyn Fn() -> bool,
) -> Result<(ControlService, EventService), TransportError> {
    let cn = names.control().map_err(|e| TransportError(e.0))?;
    Ok((
        open_retry("the control service", timeout, stop, || {
            node.service_builder(&cn).publish_subscribe::<ControlMsg>().open()
        })?,
        open_retry("the control event", timeout, stop, || {
            node.service_builder(&cn).event().open()
        })?,
    ))
}

/// One actor's ack channel (learner → actor).
pub struct AckChannel {
    pub service: AckService,
    pub event: EventService,
}

impl AckChannel {
    pub fn create(node: &IoxNode, names: &ServiceNames, actor_id: u32) -> Result<Self, TransportError> {
        let n = names.ack(actor_id).map_err(|e| TransportError(e.0))?;
        Ok(AckChannel {
            service: node
                .service_builder(&n)
                .publish_subscribe::<Ack>()
                .max_publishers(1)
                .max_subscribers(2)
                .max_nodes(4)
                .history_size(1)
                .subscriber_max_buffer_size(1)
                .subscriber_max_borrowed_samples(1)
                .enable_safe_overflow(true)
                .create()
                .map_err(ctx("creating an ack service"))?,
            event: event_builder(node, &n)
                .max_notifiers(1)
                .max_listeners(2)
                .max_nodes(4)
                .create()
                .map_err(ctx("creating an ack event"))?,
        })
    }

    pub fn open(
        node: &IoxNode,
        names: &ServiceNames,
        actor_id: u32,
        timeout: Duration,
        stop: &dyn Fn() -> bool,
    ) -> Result<Self, TransportError> {
        let n = names.ack(actor_id).map_err(|e| TransportError(e.0))?;
        Ok(AckChannel {
            service: open_retry("an ack service", timeout, stop, || {
                node.service_builder(&n).publish_subscribe::<Ack>().open()
            })?,
            event: open_retry("an ack event", timeout, stop, || {
                node.service_builder(&n).event().open()
            })?,
        })
    }
}
