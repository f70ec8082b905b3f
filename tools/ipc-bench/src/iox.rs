//! iceoryx2 ping-pong between the benchmark and its echo process, busy-polling or event-woken.
//!
//! Per (mode, payload) there are two publish/subscribe services, `<prefix>/<bytes>/<mode>/ping`
//! (benchmark → echo) and `.../pong` (echo → benchmark); in `wait` mode each is paired with an
//! event service (`.../ping_wake`, `.../pong_wake`) whose listener is attached to a WaitSet, as
//! the services of the product do. Every node, service and port is created before the first
//! round trip and dropped when the measurement ends, so nothing is left in shared memory.

use std::time::Duration;

use anyhow::{bail, Context, Result};
use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;

use ipc_bench::iox_util::{iox, wait_for_events, waitset};

use crate::bench::{measure, ParentWatch, Patience};
use crate::echo::{announce_ready, EchoProcess};
use crate::payload::{BenchPayload, STOP_SEQUENCE};

/// How the receiving side learns that a sample has arrived.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Mode {
    /// Spin on `Subscriber::receive` (one core per side stays busy).
    Poll,
    /// Block in a WaitSet on an event listener; the sender notifies after publishing.
    Wait,
}

impl Mode {
    fn tag(self) -> &'static str {
        match self {
            Mode::Poll => "poll",
            Mode::Wait => "wait",
        }
    }

    /// The transport name used in the report and on the echo command line.
    pub fn transport(self) -> &'static str {
        match self {
            Mode::Poll => crate::report::IOX_POLL,
            Mode::Wait => crate::report::IOX_WAIT,
        }
    }
}

/// Which end of the ping-pong this process is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Side {
    Bench,
    Echo,
}

/// How long one blocking wait lasts before the waiter re-checks its patience or its parent.
const WAKE_SLICE: Duration = Duration::from_millis(100);

fn node(prefix: &str, side: Side) -> Result<Node<ipc::Service>> {
    let full = match side {
        Side::Bench => format!("{prefix}/bench"),
        Side::Echo => format!("{prefix}/echo"),
    };
    let name = NodeName::new(&full)
        .map_err(iox)
        .with_context(|| format!("invalid iceoryx2 node name {full:?}"))?;
    aerograsp_bus::root::prepare(prefix)
        .with_context(|| format!("preparing the iceoryx2 root of {prefix:?}"))?;
    NodeBuilder::new()
        .name(&name)
        .config(&aerograsp_bus::iceoryx_config(prefix))
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(iox)
        .with_context(|| format!("creating iceoryx2 node {full:?}"))
}

fn service_name(full: &str) -> Result<ServiceName> {
    ServiceName::new(full)
        .map_err(iox)
        .with_context(|| format!("invalid iceoryx2 service name {full:?}"))
}

/// Both sides open the services with the same settings, so `open_or_create` never disagrees.
fn pubsub<P: BenchPayload>(
    node: &Node<ipc::Service>,
    full: &str,
) -> Result<PubSubFactory<ipc::Service, P, ()>> {
    node.service_builder(&service_name(full)?)
        .publish_subscribe::<P>()
        .max_publishers(1)
        .max_subscribers(1)
        .history_size(0)
        .subscriber_max_buffer_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(iox)
        .with_context(|| format!("opening iceoryx2 publish/subscribe service {full:?}"))
}

fn event(node: &Node<ipc::Service>, full: &str) -> Result<EventFactory<ipc::Service>> {
    node.service_builder(&service_name(full)?)
        .event()
        .max_notifiers(1)
        .max_listeners(1)
        .open_or_create()
        .map_err(iox)
        .with_context(|| format!("opening iceoryx2 event service {full:?}"))
}

/// Wake-up half of an end in `wait` mode.
struct Wake {
    notifier: Notifier<ipc::Service>,
    listener: Listener<ipc::Service>,
    _outgoing: EventFactory<ipc::Service>,
    _incoming: EventFactory<ipc::Service>,
    outgoing_name: String,
    incoming_name: String,
}

/// One end of the ping-pong. Fields drop in order: ports, then services, then the node.
struct Endpoint<P: BenchPayload> {
    publisher: Publisher<ipc::Service, P, ()>,
    subscriber: Subscriber<ipc::Service, P, ()>,
    wake: Option<Wake>,
    _outgoing: PubSubFactory<ipc::Service, P, ()>,
    _incoming: PubSubFactory<ipc::Service, P, ()>,
    outgoing_name: String,
    incoming_name: String,
    _node: Node<ipc::Service>,
}

impl<P: BenchPayload> Endpoint<P> {
    fn open(prefix: &str, mode: Mode, side: Side) -> Result<Self> {
        let node = node(prefix, side)?;
        let base = format!("{prefix}/{}/{}", P::BYTES, mode.tag());
        let (out_topic, in_topic) = match side {
            Side::Bench => ("ping", "pong"),
            Side::Echo => ("pong", "ping"),
        };
        let outgoing_name = format!("{base}/{out_topic}");
        let incoming_name = format!("{base}/{in_topic}");
        let outgoing = pubsub::<P>(&node, &outgoing_name)?;
        let incoming = pubsub::<P>(&node, &incoming_name)?;
        let publisher = outgoing
            .publisher_builder()
            .create()
            .map_err(iox)
            .with_context(|| format!("creating a publisher on {outgoing_name:?}"))?;
        let subscriber = incoming
            .subscriber_builder()
            .buffer_size(1)
            .create()
            .map_err(iox)
            .with_context(|| format!("creating a subscriber on {incoming_name:?}"))?;
        let wake = match mode {
            Mode::Poll => None,
            Mode::Wait => {
                let outgoing_name = format!("{base}/{out_topic}_wake");
                let incoming_name = format!("{base}/{in_topic}_wake");
                let outgoing = event(&node, &outgoing_name)?;
                let incoming = event(&node, &incoming_name)?;
                let notifier = outgoing
                    .notifier_builder()
                    .create()
                    .map_err(iox)
                    .with_context(|| format!("creating a notifier on {outgoing_name:?}"))?;
                let listener = incoming
                    .listener_builder()
                    .create()
                    .map_err(iox)
                    .with_context(|| format!("creating a listener on {incoming_name:?}"))?;
                Some(Wake {
                    notifier,
                    listener,
                    _outgoing: outgoing,
                    _incoming: incoming,
                    outgoing_name,
                    incoming_name,
                })
            }
        };
        Ok(Self {
            publisher,
            subscriber,
            wake,
            _outgoing: outgoing,
            _incoming: incoming,
            outgoing_name,
            incoming_name,
            _node: node,
        })
    }

    /// Publish `value` and, in `wait` mode, wake the other side.
    fn send(&self, value: &P) -> Result<()> {
        let delivered = self
            .publisher
            .loan_uninit()
            .map_err(iox)
            .with_context(|| format!("loaning a sample on {:?}", self.outgoing_name))?
            .write_payload(*value)
            .send()
            .map_err(iox)
            .with_context(|| format!("sending on {:?}", self.outgoing_name))?;
        if delivered == 0 {
            bail!(
                "the sample on {:?} reached no subscriber: the other side is gone",
                self.outgoing_name
            );
        }
        if let Some(wake) = &self.wake {
            wake.notifier
                .notify()
                .map_err(iox)
                .with_context(|| format!("notifying on {:?}", wake.outgoing_name))?;
        }
        Ok(())
    }

    /// Take one sample if there is one.
    fn try_receive(&self, into: &mut P) -> Result<bool> {
        match self
            .subscriber
            .receive()
            .map_err(iox)
            .with_context(|| format!("receiving on {:?}", self.incoming_name))?
        {
            Some(sample) => {
                *into = *sample.payload();
                Ok(true)
            }
            None => Ok(false),
        }
    }
}

/// One round trip from the benchmark side: publish `out`, then poll or wait for the echo.
fn round_trip<P: BenchPayload>(
    ep: &Endpoint<P>,
    ws: Option<&WaitSet<ipc::Service>>,
    out: &P,
    back: &mut P,
) -> Result<()> {
    ep.send(out)?;
    let mut patience = Patience::new("the iceoryx2 echo");
    let mut spins: u32 = 0;
    loop {
        if ep.try_receive(back)? {
            return Ok(());
        }
        match (ws, &ep.wake) {
            (Some(ws), Some(wake)) => {
                wait_for_events(ws, &wake.listener, WAKE_SLICE, &wake.incoming_name)?;
                patience.check()?;
            }
            _ => {
                spins = spins.wrapping_add(1);
                if spins.is_multiple_of(4096) {
                    patience.check()?;
                }
            }
        }
    }
}

/// Measure round trips of `P` over iceoryx2 in `mode` against a freshly started echo process.
pub fn bench<P: BenchPayload>(
    prefix: &str,
    mode: Mode,
    warmup: u64,
    iterations: u64,
) -> Result<Histogram<u64>> {
    let ep = Endpoint::<P>::open(prefix, mode, Side::Bench)?;
    let ws = match mode {
        Mode::Poll => None,
        Mode::Wait => Some(waitset()?),
    };
    let _guard = match (&ws, &ep.wake) {
        (Some(ws), Some(wake)) => Some(
            ws.attach_notification(&wake.listener)
                .map_err(iox)
                .context("attaching the pong listener to the WaitSet")?,
        ),
        _ => None,
    };
    let echo = EchoProcess::spawn(mode.transport(), P::BYTES, prefix)?;
    let hist = measure::<P>(warmup, iterations, |out, back| {
        round_trip(&ep, ws.as_ref(), out, back)
    })?;
    let mut stop = P::filled();
    stop.set_sequence(STOP_SEQUENCE);
    let mut ack = P::default();
    round_trip(&ep, ws.as_ref(), &stop, &mut ack).context("stopping the echo process")?;
    if ack.sequence() != STOP_SEQUENCE {
        bail!(
            "the echo process answered the stop sample with sequence {}",
            ack.sequence()
        );
    }
    echo.finish()?;
    Ok(hist)
}

/// Echo side: return every sample unchanged until the stop sample (or until the benchmark
/// process is gone), then drop all ports, services and the node.
pub fn serve<P: BenchPayload>(prefix: &str, mode: Mode) -> Result<()> {
    let ep = Endpoint::<P>::open(prefix, mode, Side::Echo)?;
    let ws = match mode {
        Mode::Poll => None,
        Mode::Wait => Some(waitset()?),
    };
    let _guard = match (&ws, &ep.wake) {
        (Some(ws), Some(wake)) => Some(
            ws.attach_notification(&wake.listener)
                .map_err(iox)
                .context("attaching the ping listener to the WaitSet")?,
        ),
        _ => None,
    };
    let parent = ParentWatch::new();
    announce_ready()?;
    let mut sample = P::default();
    let mut idle: u32 = 0;
    loop {
        if ep.try_receive(&mut sample)? {
            ep.send(&sample)?;
            if sample.sequence() == STOP_SEQUENCE {
                return Ok(());
            }
            idle = 0;
            continue;
        }
        match (&ws, &ep.wake) {
            (Some(ws), Some(wake)) => {
                if !wait_for_events(ws, &wake.listener, WAKE_SLICE, &wake.incoming_name)? {
                    parent.check()?;
                }
            }
            _ => {
                idle = idle.wrapping_add(1);
                if idle.is_multiple_of(65_536) {
                    parent.check()?;
                }
            }
        }
    }
}
