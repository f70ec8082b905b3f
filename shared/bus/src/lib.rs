//! Typed publish/subscribe and wake-up events over iceoryx2 `ipc::Service`.
//!
//! Every service name is `<ensemble>/<topic>`, so two ensembles (or two tests) on one machine
//! never meet. Nodes and ports are created at start-up only; the hot path is `publish` /
//! `latest` / `notify`, none of which allocates.

use aerograsp_alloc::InTransport;
use std::collections::BTreeMap;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::Duration;

use aerograsp_protocol::*;
use aerograsp_samples::*;
use iceoryx2::node::NodeView;
use iceoryx2::port::listener::Listener as IoxListener;
use iceoryx2::port::notifier::Notifier as IoxNotifier;
use iceoryx2::port::publisher::Publisher as IoxPublisher;
use iceoryx2::port::subscriber::Subscriber as IoxSubscriber;
use iceoryx2::prelude::*;

mod error;
pub mod root;
pub mod topics;
use error::{failed, BusOperation as Op};
pub use error::{BusError, BusErrorKind, BusOperation};
pub use topics::{output_watch, OutputWatch, Topic, CONTROLLER_OUTPUTS, RECORD_DEPTH};

pub type Result<T> = std::result::Result<T, BusError>;

/// The iceoryx2 configuration of ensemble `prefix`: its own owner-only root and shared-memory
/// namespace (see [`root`]).
pub fn iceoryx_config(prefix: &str) -> Config {
    root::config_for(prefix)
}

/// The configuration of ensemble `prefix` if it has a root on this machine: a listing of an
/// ensemble that never ran (or was cleaned up) finds nothing and creates nothing.
fn existing_config(prefix: &str) -> Option<Config> {
    root::ensemble_root(prefix)
        .is_dir()
        .then(|| iceoryx_config(prefix))
}

/// The one name rule: whether `name` (an ensemble prefix, or a process, role or variant name of an
/// ensemble file) can be part of iceoryx2 service and node names: 1–48 characters of
/// `[A-Za-z0-9._-]`, not dots alone (names become file and folder names: `.` and `..` would
/// name the folder itself or its parent).
pub fn name_ok(name: &str) -> bool {
    !name.is_empty()
        && !name.chars().all(|c| c == '.')
        && name.len() <= 48
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.')
}

/// iceoryx2's own log level: 0 trace, 1 debug, 2 info, 3 warn, 4 error, 5 nothing but fatal
/// (its messages then go through `tracing`, see `aerograsp_runtime::log::init`).
pub fn set_iceoryx_log_level(verbosity: u8) {
    set_log_level(match verbosity {
        0 => LogLevel::Trace,
        1 => LogLevel::Debug,
        2 => LogLevel::Info,
        3 => LogLevel::Warn,
        4 => LogLevel::Error,
        _ => LogLevel::Fatal,
    });
}

/// Check that an ensemble prefix can be part of iceoryx2 service and node names.
pub fn validate_prefix(prefix: &str) -> Result<()> {
    if name_ok(prefix) {
        Ok(())
    } else {
        Err(BusError::invalid_name(
            Op::CheckPrefix,
            prefix,
            "use 1–48 characters of [A-Za-z0-9._-], not dots alone",
        ))
    }
}

/// Largest event id: lockstep ids encode a process slot and its generation.
pub const MAX_EVENT_ID: usize = 255;

/// One process's (or thread's) connection to the ensemble.
pub struct Bus {
    node: Node<ipc::Service>,
    prefix: String,
    generation: u32,
    producer: u32,
}

impl Bus {
    /// Create the node `<prefix>/<process>`; signals are left to the caller (ctrlc), so
    /// iceoryx2 waits never swallow SIGINT/SIGTERM.
    pub fn new(prefix: &str, process: &str, producer: u32, generation: u32) -> Result<Self> {
        validate_prefix(prefix)?;
        let node_name = format!("{prefix}/{process}");
        let name = NodeName::new(&node_name).map_err(failed(Op::CheckName, &node_name))?;
        root::prepare(prefix).map_err(|e| BusError::io(Op::PrepareRoot, prefix, e))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&iceoryx_config(prefix))
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(failed(Op::CreateNode, &node_name))?;
        // iceoryx2 creates its global segment 0666; narrowed before anything is published.
        root::restrict_global_segment(prefix)
            .map_err(|e| BusError::io(Op::PrepareRoot, prefix, e))?;
        Ok(Self {
            node,
            prefix: prefix.to_string(),
            generation,
            producer,
        })
    }

    pub fn prefix(&self) -> &str {
        &self.prefix
    }

    pub fn node(&self) -> &Node<ipc::Service> {
        &self.node
    }

    /// The process id iceoryx2 put into this node's id, which stamps every sample this process
    /// publishes: what consumers compare with the supervisor's table (see [`Origin`]).
    pub fn pid(&self) -> u32 {
        node_pid(self.node.id())
    }

    /// Full service name of a topic in this ensemble.
    pub fn service_name(&self, topic: &str) -> String {
        format!("{}/{}", self.prefix, topic)
    }

    fn service_name_checked(&self, topic: &str) -> Result<(String, ServiceName)> {
        let full = self.service_name(topic);
        let name = ServiceName::new(&full).map_err(failed(Op::CheckName, &full))?;
        Ok((full, name))
    }

    /// A publisher of topic `T` (service created if it does not exist).
    pub fn publisher<T: Topic>(&self) -> Result<Publisher<T>> {
        self.publisher_on::<T>(T::NAME)
    }

    /// A publisher of `T` on an explicitly named topic (e.g. per-process services).
    pub fn publisher_on<T: Topic>(&self, topic: &str) -> Result<Publisher<T>> {
        let (full, name) = self.service_name_checked(topic)?;
        let service = self.open_pubsub::<T>(&full, &name)?;
        let inner = service
            .publisher_builder()
            .create()
            .map_err(failed(Op::CreatePublisher, &full))?;
        // Every publish also rings `<topic>.wake`, so a consumer can run on new data (an
        // input-triggered loop) instead of polling on a timer.
        let wake = self.notifier(&format!("{topic}.wake"))?;
        Ok(Publisher {
            inner,
            wake,
            sent: register_published(&full),
            service: full,
            sequence: 0,
            generation: self.generation,
            producer: self.producer,
        })
    }

    /// A subscriber of topic `T`; with the service's history it gets the last sample at once.
    pub fn subscriber<T: Topic>(&self) -> Result<Subscriber<T>> {
        self.subscriber_on::<T>(T::NAME)
    }

    pub fn subscriber_on<T: Topic>(&self, topic: &str) -> Result<Subscriber<T>> {
        self.subscriber_sized::<T>(topic, T::SUBSCRIBER_BUFFER)
    }

    /// The recorder's subscriber of topic `T`: a queue of [`topics::RECORD_DEPTH`].
    pub fn subscriber_recording<T: Topic>(&self) -> Result<Subscriber<T>> {
        self.subscriber_sized::<T>(T::NAME, topics::RECORD_DEPTH)
    }

    /// A subscriber with a deeper queue (up to the topic's `SERVICE_MAX_BUFFER`), for a
    /// monitor that reads in bursts (the supervisor checking a swap's trial outputs).
    pub fn subscriber_deep<T: Topic>(&self) -> Result<Subscriber<T>> {
        self.subscriber_sized::<T>(T::NAME, T::SERVICE_MAX_BUFFER)
    }

    fn subscriber_sized<T: Topic>(&self, topic: &str, buffer: usize) -> Result<Subscriber<T>> {
        let (full, name) = self.service_name_checked(topic)?;
        let service = self.open_pubsub::<T>(&full, &name)?;
        let inner = service
            .subscriber_builder()
            .buffer_size(buffer.min(T::SERVICE_MAX_BUFFER))
            .create()
            .map_err(failed(Op::CreateSubscriber, &full))?;
        Ok(Subscriber {
            inner,
            service: full,
            latest: None,
            received: 0,
        })
    }

    fn open_pubsub<T: Topic>(
        &self,
        full: &str,
        name: &ServiceName,
    ) -> Result<iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>>
    {
        retry_while_in_use(|| {
            self.node
                .service_builder(name)
                .publish_subscribe::<T>()
                .max_publishers(T::MAX_PUBLISHERS)
                .max_subscribers(T::MAX_SUBSCRIBERS)
                .history_size(T::HISTORY)
                .subscriber_max_buffer_size(T::SERVICE_MAX_BUFFER)
                .enable_safe_overflow(true)
                .open_or_create()
                .map_err(failed(Op::OpenService, full))
        })
    }

    fn open_event(
        &self,
        topic: &str,
    ) -> Result<(
        String,
        iceoryx2::service::port_factory::event::PortFactory<ipc::Service>,
    )> {
        let (full, name) = self.service_name_checked(topic)?;
        let factory = retry_while_in_use(|| {
            self.node
                .service_builder(&name)
                .event()
                .max_notifiers(32)
                .max_listeners(8)
                // Lockstep `done` ids carry slot and generation (see aerograsp-runtime).
                .event_id_max_value(MAX_EVENT_ID)
                .open_or_create()
                .map_err(failed(Op::OpenService, &full))
        })?;
        Ok((full, factory))
    }

    /// Notifier on the event service `<prefix>/<topic>`.
    pub fn notifier(&self, topic: &str) -> Result<Notifier> {
        let (full, factory) = self.open_event(topic)?;
        let inner = factory
            .notifier_builder()
            .create()
            .map_err(failed(Op::CreateNotifier, &full))?;
        Ok(Notifier {
            inner,
            service: full,
        })
    }

    /// Listener on the event service `<prefix>/<topic>`.
    pub fn listener(&self, topic: &str) -> Result<Listener> {
        let (full, factory) = self.open_event(topic)?;
        let inner = factory
            .listener_builder()
            .create()
            .map_err(failed(Op::CreateListener, &full))?;
        Ok(Listener {
            inner,
            service: full,
        })
    }
}

/// Run `open` (a service's open-or-create) again while another process is half-way through
/// creating or removing the same service, up to 0.5 s: processes of one ensemble open their
/// shared services at the same moment, and on one CPU (lockstep's placement) one of them is
/// often preempted mid-creation. Start-up only.
fn retry_while_in_use<T>(mut open: impl FnMut() -> Result<T>) -> Result<T> {
    let deadline = std::time::Instant::now() + Duration::from_millis(500);
    loop {
        match open() {
            Err(e)
                if e.kind() == BusErrorKind::ServiceInUse
                    && std::time::Instant::now() < deadline =>
            {
                std::thread::sleep(Duration::from_millis(1));
            }
            other => return other,
        }
    }
}

fn sample_origin<T: Topic>(sample: &iceoryx2::sample::Sample<ipc::Service, T, ()>) -> Origin {
    use iceoryx2::service::header::payload_header::PayloadHeader;
    Origin {
        pid: node_pid(&sample.header().node_id()),
    }
}

/// Typed publisher that stamps the common header.
pub struct Publisher<T: Topic> {
    inner: IoxPublisher<ipc::Service, T, ()>,
    wake: Notifier,
    /// Samples sent, shared with [`published_counts`].
    sent: Arc<AtomicU64>,
    service: String,
    sequence: u64,
    generation: u32,
    producer: u32,
}

impl<T: Topic> Publisher<T> {
    /// Publish `payload`, overwriting its header with sequence, generation, producer and times.
    pub fn publish(&mut self, mut payload: T, t_sample_ns: u64, t_publish_ns: u64) -> Result<()> {
        self.sequence += 1;
        *payload.header_mut() = SampleHeader {
            sequence: self.sequence,
            generation: self.generation,
            producer: self.producer,
            t_sample_ns,
            t_publish_ns,
        };
        self.publish_as_is(payload)
    }

    /// Publish `payload` with the header it carries, whatever it claims (sequence, producer,
    /// generation, times): for the fault-injection tool (`aerograsp-rogue`), which forges
    /// headers to show that consumers refuse them. Gains a process nothing: the publisher's
    /// identity comes from its iceoryx2 node, not from the header.
    pub fn publish_as_is(&mut self, payload: T) -> Result<()> {
        let _transport = InTransport::enter();
        let sample = self
            .inner
            .loan_uninit()
            .map_err(failed(Op::Send, &self.service))?;
        sample
            .write_payload(payload)
            .send()
            .map_err(failed(Op::Send, &self.service))?;
        self.sent.fetch_add(1, Ordering::Relaxed);
        self.wake.notify(0)?;
        Ok(())
    }

    pub fn published(&self) -> u64 {
        self.sequence
    }

    /// Connect subscribers that appeared since the last publish and hand them the history: a
    /// publisher that sends rarely (the supervisor's commands and tables) calls this
    /// periodically so that a process started later still reads the newest sample at once.
    pub fn update_connections(&self) -> Result<()> {
        use iceoryx2::port::update_connections::UpdateConnections;
        let _transport = InTransport::enter();
        self.inner
            .update_connections()
            .map_err(failed(Op::UpdateConnections, &self.service))
    }
}

/// Every publisher this process made: its topic and its count of samples sent.
static PUBLISHED: Mutex<Vec<(String, Arc<AtomicU64>)>> = Mutex::new(Vec::new());

fn register_published(topic: &str) -> Arc<AtomicU64> {
    let sent = Arc::new(AtomicU64::new(0));
    if let Ok(mut all) = PUBLISHED.lock() {
        all.push((topic.to_string(), sent.clone()));
    }
    sent
}

/// Samples this process has sent on each topic of ensemble `prefix`, over every publisher it
/// ever made there (dropped ones too), by topic name: what a process reports when it exits, so
/// a recording's message counts can be checked against the counts of those who published.
/// Allocates; never call it in a cycle.
pub fn published_counts(prefix: &str) -> BTreeMap<String, u64> {
    let want = format!("{prefix}/");
    let mut counts = BTreeMap::new();
    if let Ok(all) = PUBLISHED.lock() {
        for (service, sent) in all.iter() {
            if let Some(topic) = service.strip_prefix(&want) {
                *counts.entry(topic.to_string()).or_insert(0) += sent.load(Ordering::Relaxed);
            }
        }
    }
    counts
}

/// Who published a received sample: the process id in the publishing node's iceoryx2 id,
/// written by iceoryx2 itself (not a payload field a producer fills in), so a process cannot
/// claim another's samples through the bus API. 0 when the id carries no process id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Origin {
    pub pid: u32,
}

fn node_pid(id: &iceoryx2::identifiers::UniqueNodeId) -> u32 {
    id.pid::<ipc::Service>()
        .map(|p| u32::try_from(p.value()).unwrap_or(0))
        .unwrap_or(0)
}

/// The process id iceoryx2 records for process `pid` (as this process sees it): the first
/// `NSpid` entry of `/proc/PID/status` (the host's id when the process runs in a pid namespace),
/// else `pid`. The supervisor lists its children in the table by this number.
pub fn iceoryx_pid(pid: u32) -> u32 {
    std::fs::read_to_string(format!("/proc/{pid}/status"))
        .ok()
        .and_then(|s| {
            s.lines()
                .find_map(|l| l.strip_prefix("NSpid:"))
                .and_then(|v| v.split_whitespace().next())
                .and_then(|v| v.parse().ok())
        })
        .unwrap_or(pid)
}

/// Typed subscriber that keeps the newest sample.
pub struct Subscriber<T: Topic> {
    inner: IoxSubscriber<ipc::Service, T, ()>,
    service: String,
    latest: Option<T>,
    received: u64,
}

impl<T: Topic> Subscriber<T> {
    /// Drain the queue, calling `f` on each sample in arrival order, and keep the newest.
    pub fn drain(&mut self, mut f: impl FnMut(&T)) -> Result<usize> {
        self.drain_from(|s, _| f(s))
    }

    /// Like `drain`, with each sample's publisher.
    pub fn drain_from(&mut self, mut f: impl FnMut(&T, Origin)) -> Result<usize> {
        let mut n = 0;
        loop {
            let received = {
                let _transport = InTransport::enter();
                self.inner.receive()
            };
            match received {
                Ok(Some(sample)) => {
                    let origin = sample_origin(&sample);
                    let value: T = *sample.payload();
                    f(&value, origin);
                    self.latest = Some(value);
                    self.received += 1;
                    n += 1;
                }
                Ok(None) => return Ok(n),
                Err(e) => return Err(BusError::iceoryx(Op::Receive, &self.service, e)),
            }
        }
    }

    /// Like `drain`, but only samples for which `accept` holds (given the sample and its
    /// publisher) are handed to `f` and kept as the newest (a foreign publisher's, or those of a
    /// generation not in control, are skipped). Returns (accepted, skipped).
    pub fn drain_accepted(
        &mut self,
        mut accept: impl FnMut(&T, Origin) -> bool,
        mut f: impl FnMut(&T),
    ) -> Result<(usize, usize)> {
        let (mut n, mut skipped) = (0, 0);
        loop {
            let received = {
                let _transport = InTransport::enter();
                self.inner.receive()
            };
            match received {
                Ok(Some(sample)) => {
                    let origin = sample_origin(&sample);
                    let value: T = *sample.payload();
                    self.received += 1;
                    if accept(&value, origin) {
                        f(&value);
                        self.latest = Some(value);
                        n += 1;
                    } else {
                        skipped += 1;
                    }
                }
                Ok(None) => return Ok((n, skipped)),
                Err(e) => return Err(BusError::iceoryx(Op::Receive, &self.service, e)),
            }
        }
    }

    /// Drain the queue keeping as the newest only samples `accept` holds for; returns that
    /// newest (possibly from an earlier call). For the supervisor's topics, which a child takes
    /// only from its supervisor's process.
    pub fn latest_accepted(
        &mut self,
        accept: impl FnMut(&T, Origin) -> bool,
    ) -> Result<Option<&T>> {
        self.drain_accepted(accept, |_| {})?;
        Ok(self.latest.as_ref())
    }

    /// Forget the newest sample (e.g. when the generation in control changes, so that an
    /// old generation's last sample is not used again).
    pub fn forget(&mut self) {
        self.latest = None;
    }

    /// Drain the queue and return the newest sample seen so far (possibly from an earlier call).
    pub fn latest(&mut self) -> Result<Option<&T>> {
        self.drain(|_| {})?;
        Ok(self.latest.as_ref())
    }

    /// The newest sample seen so far, without reading the queue.
    pub fn last_seen(&self) -> Option<&T> {
        self.latest.as_ref()
    }

    pub fn received(&self) -> u64 {
        self.received
    }

    pub fn service(&self) -> &str {
        &self.service
    }
}

/// Event notifier (wake-ups).
pub struct Notifier {
    inner: IoxNotifier<ipc::Service>,
    service: String,
}

impl Notifier {
    pub fn notify(&self, id: usize) -> Result<()> {
        let _transport = InTransport::enter();
        self.inner
            .notify_with_custom_event_id(EventId::new(id))
            .map(|_| ())
            .map_err(failed(Op::Notify, &self.service))
    }
}

/// Event listener (wake-ups).
pub struct Listener {
    inner: IoxListener<ipc::Service>,
    service: String,
}

impl Listener {
    /// Wait up to `timeout` for events; calls `f` with each event id received. A signal that
    /// interrupts the wait returns `Ok(0)`: the caller's stop flag decides what happens next.
    pub fn wait(&self, timeout: Duration, mut f: impl FnMut(usize)) -> Result<u64> {
        let _transport = InTransport::enter();
        match self.inner.timed_wait(|a| f(a.id.as_value()), timeout) {
            Ok(n) => Ok(n),
            Err(iceoryx2::port::listener::ListenerWaitError::InterruptSignal) => Ok(0),
            Err(e) => Err(BusError::iceoryx(Op::WaitForEvents, &self.service, e)),
        }
    }

    /// Collect pending events without blocking.
    pub fn try_wait(&self, mut f: impl FnMut(usize)) -> Result<u64> {
        let _transport = InTransport::enter();
        self.inner
            .try_wait(|a| f(a.id.as_value()))
            .map_err(failed(Op::WaitForEvents, &self.service))
    }
}

/// A WaitSet to block on listeners (event services) without spinning. Create it once at
/// start-up, attach listeners, then `wait` on the returned [`Wakeup`] in the loop.
pub struct WakeSet {
    inner: iceoryx2::waitset::WaitSet<ipc::Service>,
}

impl WakeSet {
    pub fn new() -> Result<Self> {
        let inner = WaitSetBuilder::new()
            // Signals are the caller's (ctrlc); an interrupted wait just returns.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(failed(Op::CreateWaitSet, ""))?;
        Ok(Self { inner })
    }

    /// Attach `listener`; its events wake `Wakeup::wait`.
    pub fn attach<'w, 'l>(&'w self, listener: &'l Listener) -> Result<Wakeup<'w, 'l>> {
        let guard = self
            .inner
            .attach_notification(&listener.inner)
            .map_err(failed(Op::AttachToWaitSet, &listener.service))?;
        Ok(Wakeup {
            set: self,
            listener,
            guard,
        })
    }
}

/// One listener attached to a [`WakeSet`].
pub struct Wakeup<'w, 'l> {
    set: &'w WakeSet,
    listener: &'l Listener,
    guard: iceoryx2::waitset::WaitSetGuard<'w, 'l, ipc::Service>,
}

impl Wakeup<'_, '_> {
    /// Block until the listener has events or `timeout` passes; every pending event id is
    /// consumed (so the WaitSet does not spin) and handed to `f`. Returns how many arrived.
    pub fn wait(&self, timeout: Duration, mut f: impl FnMut(usize)) -> Result<u64> {
        let _transport = InTransport::enter();
        let mut count = 0u64;
        let mut failure = None;
        self.set
            .inner
            .wait_and_process_once_with_timeout(
                |id| {
                    if id.has_event_from(&self.guard) {
                        match self.listener.try_wait(|e| {
                            count += 1;
                            f(e)
                        }) {
                            Ok(_) => {}
                            Err(e) => failure = Some(e),
                        }
                    }
                    CallbackProgression::Continue
                },
                timeout,
            )
            .map_err(failed(Op::WaitForEvents, &self.listener.service))?;
        match failure {
            Some(e) => Err(e),
            None => Ok(count),
        }
    }
}

/// Nodes of an ensemble known to iceoryx2 on this machine: `(name, alive)`.
pub fn ensemble_nodes(prefix: &str) -> Result<Vec<(String, bool)>> {
    let mut nodes = Vec::new();
    let Some(config) = existing_config(prefix) else {
        return Ok(nodes);
    };
    let want = format!("{prefix}/");
    Node::<ipc::Service>::list(&config, |state| {
        let (name, alive) = match &state {
            NodeState::Alive(v) => (v.details().as_ref().map(|d| d.name().to_string()), true),
            NodeState::Dead(v) => (v.details().as_ref().map(|d| d.name().to_string()), false),
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => (None, false),
        };
        if let Some(name) = name {
            if name.starts_with(&want) {
                nodes.push((name, alive));
            }
        }
        CallbackProgression::Continue
    })
    .map_err(failed(Op::ListNodes, prefix))?;
    Ok(nodes)
}

/// Every node in ensemble `prefix`'s iceoryx2 root, whatever its name or state, as sorted
/// ids: the census's cheap look (about a tenth of [`service_holders`]). A process must make a
/// node before it can take a port, so an unchanged set says no newcomer has come.
pub fn node_fingerprint(prefix: &str) -> Result<Vec<u128>> {
    let mut ids = Vec::new();
    let Some(config) = existing_config(prefix) else {
        return Ok(ids);
    };
    Node::<ipc::Service>::list(&config, |state| {
        let id = match &state {
            NodeState::Alive(v) => Some(v.id().value()),
            NodeState::Dead(v) => Some(v.id().value()),
            NodeState::Inaccessible(id) | NodeState::Undefined(id) => Some(id.value()),
        };
        ids.extend(id);
        CallbackProgression::Continue
    })
    .map_err(failed(Op::ListNodes, prefix))?;
    ids.sort_unstable();
    Ok(ids)
}

/// Services of an ensemble that still exist on this machine.
pub fn ensemble_services(prefix: &str) -> Result<Vec<String>> {
    let mut services = Vec::new();
    let Some(config) = existing_config(prefix) else {
        return Ok(services);
    };
    let want = format!("{prefix}/");
    ipc::Service::list(&config, |s| {
        let name = s.static_details.name().to_string();
        if name.starts_with(&want) {
            services.push(name);
        }
        CallbackProgression::Continue
    })
    .map_err(failed(Op::ListServices, prefix))?;
    services.sort();
    services.dedup();
    Ok(services)
}

/// Which live processes are attached to which of ensemble `prefix`'s services: `(pid,
/// service)` for every alive node registered at a service (a port, or a factory about to make
/// one). How the supervisor finds a process that is not of the ensemble holding its ports.
pub fn service_holders(prefix: &str) -> Result<Vec<(u32, String)>> {
    let mut holders = Vec::new();
    let Some(config) = existing_config(prefix) else {
        return Ok(holders);
    };
    let want = format!("{prefix}/");
    ipc::Service::list(&config, |s| {
        let name = s.static_details.name().to_string();
        if name.starts_with(&want) {
            for node in s.dynamic_details.iter().flat_map(|d| d.nodes.iter()) {
                if let NodeState::Alive(v) = node {
                    holders.push((node_pid(v.id()), name.clone()));
                }
            }
        }
        CallbackProgression::Continue
    })
    .map_err(failed(Op::ListServices, prefix))?;
    holders.sort();
    holders.dedup();
    Ok(holders)
}

/// Longest the supervisor waits for iceoryx2's clean-up of dead nodes.
pub const CLEANUP_TIMEOUT: Duration = Duration::from_secs(3);
/// A zero-size segment older than this is an orphan: a segment is sized microseconds after it
/// is created.
const ORPHAN_AGE: Duration = Duration::from_millis(500);
/// How often a waiting caller looks for orphans again.
const CLEANUP_SLICE: Duration = Duration::from_millis(50);

/// A clean-up thread is running: no second one is started beside it.
static CLEANUP_RUNNING: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Remove what dead nodes (e.g. SIGKILLed children) left behind. Returns how many were cleaned.
///
/// Never blocks its caller (the supervisor) for longer than [`CLEANUP_TIMEOUT`]. Found in CI
/// (the rogue test, once): a process SIGKILLed between creating a port's shared memory and
/// sizing it leaves a zero-size segment, and iceoryx2 0.10's open of it
/// (`posix_shared_memory::Builder::open_impl`, its `MappingSizeIsZero` case) retries every
/// millisecond with no timeout: the supervisor hung for good in the middle of a flight. Such
/// orphans of this ensemble are unlinked (before, and again every 50 ms while it waits: an
/// orphan made by a kill a moment ago is old enough after 0.5 s, and the spinning open then
/// finds it gone and returns); and the removal runs on a thread of its own, waited for at most
/// the timeout. While one is still running no second one starts beside it.
pub fn cleanup_dead_nodes(prefix: &str) -> Result<usize> {
    use std::sync::atomic::Ordering as O;
    remove_orphaned_segments(prefix);
    if CLEANUP_RUNNING.swap(true, O::AcqRel) {
        return Err(BusError::io(
            Op::CleanDeadNodes,
            prefix,
            std::io::Error::other("an earlier clean-up is still running"),
        ));
    }
    let (tx, rx) = std::sync::mpsc::channel();
    let owned = prefix.to_string();
    let spawned = std::thread::Builder::new()
        .name("iox-cleanup".into())
        .spawn(move || {
            let result = cleanup_dead_nodes_blocking(&owned);
            CLEANUP_RUNNING.store(false, O::Release);
            let _ = tx.send(result);
        });
    if let Err(e) = spawned {
        CLEANUP_RUNNING.store(false, O::Release);
        return Err(BusError::io(Op::CleanDeadNodes, prefix, e));
    }
    let start = std::time::Instant::now();
    loop {
        match rx.recv_timeout(CLEANUP_SLICE) {
            Ok(result) => return result,
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                return Err(BusError::io(
                    Op::CleanDeadNodes,
                    prefix,
                    std::io::Error::other("the clean-up thread died"),
                ))
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
        }
        if start.elapsed() >= CLEANUP_TIMEOUT {
            break;
        }
        remove_orphaned_segments(prefix);
    }
    // The thread goes on (and clears CLEANUP_RUNNING if it ever returns); the caller does not
    // wait for it.
    Err(BusError::io(
        Op::CleanDeadNodes,
        prefix,
        std::io::Error::new(
            std::io::ErrorKind::TimedOut,
            format!("iceoryx2 did not return in {CLEANUP_TIMEOUT:?}; given up"),
        ),
    ))
}

/// Unlink this ensemble's zero-size shared-memory segments older than [`ORPHAN_AGE`]; how many.
fn remove_orphaned_segments(prefix: &str) -> usize {
    let mut removed = 0;
    for name in root::ensemble_shm_files(prefix) {
        let path = std::path::Path::new(root::SHM_DIR).join(name);
        let Ok(meta) = std::fs::symlink_metadata(&path) else {
            continue;
        };
        let old = meta
            .modified()
            .ok()
            .and_then(|m| m.elapsed().ok())
            .is_some_and(|age| age >= ORPHAN_AGE);
        if meta.is_file() && meta.len() == 0 && old && std::fs::remove_file(&path).is_ok() {
            removed += 1;
        }
    }
    removed
}

fn cleanup_dead_nodes_blocking(prefix: &str) -> Result<usize> {
    let mut dead = Vec::new();
    let Some(config) = existing_config(prefix) else {
        return Ok(0);
    };
    let want = format!("{prefix}/");
    Node::<ipc::Service>::list(&config, |state| {
        if let NodeState::Dead(v) = state {
            if v.details()
                .as_ref()
                .map(|d| d.name().to_string().starts_with(&want))
                .unwrap_or(false)
            {
                dead.push(v);
            }
        }
        CallbackProgression::Continue
    })
    .map_err(failed(Op::ListNodes, prefix))?;
    let mut cleaned = 0;
    for v in dead {
        if v.blocking_remove_stale_resources(Duration::from_secs(1))
            .is_ok()
        {
            cleaned += 1;
        }
    }
    Ok(cleaned)
}

/// The supervisor's control channel `<prefix>/control` (request-response): the CLI sends a
/// [`ControlRequest`], the supervisor answers with JSON text.
pub const CONTROL_SERVICE: &str = "control";
/// Largest reply, bytes.
pub const CONTROL_REPLY_MAX: usize = 1 << 20;

type ControlPort = iceoryx2::service::port_factory::request_response::PortFactory<
    ipc::Service,
    ControlRequest,
    (),
    [u8],
    (),
>;

fn open_control(bus: &Bus) -> Result<(String, ControlPort)> {
    let (full, name) = bus.service_name_checked(CONTROL_SERVICE)?;
    let factory = bus
        .node
        .service_builder(&name)
        .request_response::<ControlRequest, [u8]>()
        .max_clients(8)
        .max_servers(1)
        .max_active_requests_per_client(2)
        .open_or_create()
        .map_err(failed(Op::OpenService, &full))?;
    Ok((full, factory))
}

/// An accepted request the server still has to answer.
pub type ControlCall =
    iceoryx2::active_request::ActiveRequest<ipc::Service, ControlRequest, (), [u8], ()>;

/// The supervisor's end of the control channel.
pub struct ControlServer {
    inner: iceoryx2::port::server::Server<ipc::Service, ControlRequest, (), [u8], ()>,
    service: String,
}

impl ControlServer {
    pub fn new(bus: &Bus) -> Result<Self> {
        let (service, factory) = open_control(bus)?;
        let inner = factory
            .server_builder()
            .initial_max_slice_len(CONTROL_REPLY_MAX)
            .create()
            .map_err(failed(Op::CreateServer, &service))?;
        Ok(Self { inner, service })
    }

    /// The next pending request, if any.
    pub fn receive(&self) -> Result<Option<ControlCall>> {
        self.inner
            .receive()
            .map_err(failed(Op::Receive, &self.service))
    }

    /// Answer `call` with `text` (truncated at CONTROL_REPLY_MAX, which JSON never reaches).
    pub fn reply(&self, call: &ControlCall, text: &str) -> Result<()> {
        let bytes = &text.as_bytes()[..text.len().min(CONTROL_REPLY_MAX)];
        let response = call
            .loan_slice_uninit(bytes.len())
            .map_err(failed(Op::Send, &self.service))?;
        response
            .write_from_slice(bytes)
            .send()
            .map_err(failed(Op::Send, &self.service))
    }
}

/// The CLI's end of the control channel.
pub struct ControlClient {
    inner: iceoryx2::port::client::Client<ipc::Service, ControlRequest, (), [u8], ()>,
    service: String,
}

impl ControlClient {
    pub fn new(bus: &Bus) -> Result<Self> {
        let (service, factory) = open_control(bus)?;
        let inner = factory
            .client_builder()
            .create()
            .map_err(failed(Op::CreateClient, &service))?;
        Ok(Self { inner, service })
    }

    /// Send `request` and wait up to `timeout` for the reply text. `Ok(None)`: no reply in
    /// time (or no supervisor listening).
    pub fn call(&self, request: ControlRequest, timeout: Duration) -> Result<Option<String>> {
        let pending = self
            .inner
            .send_copy(request)
            .map_err(failed(Op::Send, &self.service))?;
        let deadline = std::time::Instant::now() + timeout;
        loop {
            match pending.receive() {
                Ok(Some(r)) => return Ok(Some(String::from_utf8_lossy(r.payload()).into_owned())),
                Ok(None) => {}
                Err(e) => return Err(BusError::iceoryx(Op::Receive, &self.service, e)),
            }
            if std::time::Instant::now() > deadline {
                return Ok(None);
            }
            std::thread::sleep(Duration::from_millis(2));
        }
    }
}

/// Prefixes of this user's ensembles whose supervisor is alive on this machine (each in its
/// own root under [`root::base_dir`]).
pub fn running_ensembles() -> Result<Vec<String>> {
    let mut found = Vec::new();
    for root in root::ensemble_roots() {
        let tag = root
            .file_name()
            .map(|t| t.to_string_lossy().into_owned())
            .unwrap_or_default();
        Node::<ipc::Service>::list(&root::config_of_root(&root, &tag), |state| {
            if let NodeState::Alive(v) = &state {
                if let Some(d) = v.details() {
                    let name = d.name().to_string();
                    match name.strip_suffix("/supervisor") {
                        // The root is this prefix's (not another's that hashes alike).
                        Some(prefix) if root::tag(prefix) == tag => found.push(prefix.to_string()),
                        _ => {}
                    }
                }
            }
            CallbackProgression::Continue
        })
        .map_err(failed(Op::ListEnsembles, &tag))?;
    }
    found.sort();
    found.dedup();
    Ok(found)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_this_ensembles_old_zero_size_segments_are_orphans() {
        let prefix = format!("orphan-test-{}", std::process::id());
        let start = root::shm_prefix(&prefix);
        let at =
            |name: &str| std::path::PathBuf::from(root::SHM_DIR).join(format!("{start}{name}"));
        let ago = std::time::SystemTime::now() - Duration::from_secs(10);
        // A fresh one is stamped ahead of now, so that a slow machine cannot age it past
        // ORPHAN_AGE before the call.
        let ahead = std::time::SystemTime::now() + Duration::from_secs(30);
        let make = |path: &std::path::Path, bytes: &[u8], old: bool| {
            std::fs::write(path, bytes).unwrap();
            let f = std::fs::File::options().write(true).open(path).unwrap();
            f.set_modified(if old { ago } else { ahead }).unwrap();
        };
        let orphan = at("a.connection");
        let fresh = at("b.connection");
        let sized = at("c.connection");
        // Removed whatever the test's outcome.
        struct Remove(Vec<std::path::PathBuf>);
        impl Drop for Remove {
            fn drop(&mut self) {
                for p in &self.0 {
                    let _ = std::fs::remove_file(p);
                }
            }
        }
        // Another ensemble's orphan is not ours to remove.
        let other = std::path::PathBuf::from(root::SHM_DIR).join(format!(
            "{}a.connection",
            root::shm_prefix(&format!("{prefix}-other"))
        ));
        let _remove = Remove(vec![
            orphan.clone(),
            fresh.clone(),
            sized.clone(),
            other.clone(),
        ]);
        make(&orphan, b"", true);
        make(&fresh, b"", false);
        make(&sized, b"x", true);
        make(&other, b"", true);
        assert_eq!(remove_orphaned_segments(&prefix), 1);
        assert!(!orphan.exists());
        assert!(fresh.exists() && sized.exists() && other.exists());
    }
}
