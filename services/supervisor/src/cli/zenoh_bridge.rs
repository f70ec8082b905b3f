//! `aerograsp zenoh-bridge`: the ground link. A process off the real-time path (SCHED_OTHER,
//! nice, on CPUs the control chain does not use) that publishes a chosen set of an ensemble's
//! topics over Zenoh on `aerograsp/<prefix>/<topic>` in JSON, downsampled on sample time, and
//! answers `status` and token-checked `swap` queries (aerograsp-zenoh has the keys).
//!
//! Two ways to run it, as the recorder:
//! - a `[zenoh]` section in the ensemble file: the supervisor starts it before the processes
//!   (`--supervised`; it says `ready` once it listens). At the end the supervisor sends
//!   `release` (the bridge lets go of the ensemble's ports before their clean-up and answers
//!   `released`), then `summary FILE` (it publishes the run's summary, answers `done COUNTS`
//!   and exits). EOF on stdin (a supervisor gone): it exits.
//! - `aerograsp zenoh-bridge --prefix P [--config FILE]` attaches to a running ensemble (as an
//!   observer, with the run's control token) until Ctrl-C or the run's end.
//!
//! What it does never reaches a control loop: it only reads the bus, and a swap it forwards is
//! judged by the supervisor like one from `aerograsp swap`. A bridge that dies or stalls costs
//! the ground its view, never the vehicle its flight.

use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Receiver, Sender, TryRecvError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use aerograsp_bus::{Bus, Subscriber, Topic};
use aerograsp_config::{Ensemble, ZenohConfig};
use aerograsp_protocol::{ControlReply, ControlRequest, CONTROL_STATUS, CONTROL_SWAP};
use aerograsp_recording::rates::{TopicRate, TopicRates};
use aerograsp_samples::*;
use aerograsp_zenoh::{
    check_swap, control_key, topic_key, Downsampler, SwapQuery, SwapRefusal, SwapToken,
};
use anyhow::{bail, Context, Result};
use clap::Args;
use serde::Serialize;
use zenoh::Wait;

use super::control_client::Session;
use super::record::{say, stdin_lines};

#[derive(Args, Debug)]
#[command(
    after_help = "Keys: aerograsp/PREFIX/TOPIC (JSON), queryables aerograsp/PREFIX/control/status \
                  and aerograsp/PREFIX/control/swap (payload {\"role\",\"to\",\"token\"}). \
                  Exit codes: 0 ended cleanly, 1 could not start or failed."
)]
pub struct ZenohBridgeArgs {
    /// The ensemble's iceoryx2 prefix; needed when several ensembles run.
    #[arg(long, visible_alias = "ensemble")]
    pub prefix: Option<String>,
    /// The run's directory (its control token; default: found from the prefix).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// An ensemble file whose `[zenoh]` section says what to publish (default: the section's
    /// defaults: status, vehicle_state at 50 Hz, swaps, fail-overs, summary).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Listen here instead of the file's `zenoh.endpoint` (`tcp/HOST:PORT`).
    #[arg(long)]
    pub endpoint: Option<String>,
    /// Started by the supervisor of the run: commands on stdin, answers on stdout.
    #[arg(long, hide = true)]
    pub supervised: bool,
    /// Keep trying to listen for this long, s (a supervisor that adopts a run starts its bridge
    /// while the old one may still hold the port).
    #[arg(long, hide = true, default_value_t = 0.0)]
    pub listen_retry_s: f64,
}

pub fn run(a: ZenohBridgeArgs) -> i32 {
    match bridge(a) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: zenoh-bridge: {e:#}");
            1
        }
    }
}

/// One bus topic streamed: its subscriber, downsampler and counts.
trait Stream {
    fn topic(&self) -> &'static str;
    /// Drain the queue; each sample kept goes out through `put`.
    fn pass(&mut self, put: &mut dyn FnMut(&[u8]) -> bool) -> Result<usize>;
    fn counts(&self) -> StreamCounts;
    /// Samples received since the last call, and by how many publishers (the status's
    /// `topic_rates` for a streamed topic: the bridge's one subscriber counts them).
    fn received_since(&mut self) -> (u64, usize);
}

/// A streamed topic's counts (the report's `streams`).
#[derive(Debug, Clone, Copy, Default, Serialize)]
pub struct StreamCounts {
    pub rate_hz: f64,
    /// Samples read off the bus.
    pub received: u64,
    /// Put on Zenoh.
    pub published: u64,
    /// Left out by the downsampling.
    pub skipped: u64,
    /// Refused (never written, or content out of range): not relayed.
    pub rejected: u64,
    /// Zenoh refused the put.
    pub put_errors: u64,
}

/// A publisher as its samples name it: (process id, producer slot, generation).
type PublisherKey = (u32, u32, u32);

/// At most this many publishers of one topic keep their own slot grid (a swap's two
/// generations, a standby, a restart); beyond it the grids start over.
const MAX_GRIDS: usize = 8;

struct Tap<T: Topic> {
    subscriber: Subscriber<T>,
    rate_hz: f64,
    /// One grid per publisher: two publishers' stamps interleaved would reset one shared grid
    /// at every switch and let more than the rate through.
    down: BTreeMap<PublisherKey, Downsampler>,
    counts: StreamCounts,
    buf: Vec<u8>,
    /// `received` at the last `received_since`.
    received_at_poll: u64,
}

impl<T: Topic + Serialize + Validate> Stream for Tap<T> {
    fn topic(&self) -> &'static str {
        T::NAME
    }

    fn pass(&mut self, put: &mut dyn FnMut(&[u8]) -> bool) -> Result<usize> {
        let Self {
            subscriber,
            rate_hz,
            down,
            counts,
            buf,
            ..
        } = self;
        Ok(subscriber.drain_from(|s, origin| {
            counts.received += 1;
            let h = s.header();
            if h.sequence == 0 || s.check_content().is_err() {
                counts.rejected += 1;
                return;
            }
            let key = (origin.pid, h.producer, h.generation);
            if !down.contains_key(&key) && down.len() >= MAX_GRIDS {
                down.clear();
            }
            let grid = down
                .entry(key)
                .or_insert_with(|| Downsampler::new(*rate_hz));
            if !grid.offer(h.t_sample_ns) {
                counts.skipped += 1;
                return;
            }
            buf.clear();
            if serde_json::to_writer(&mut *buf, s).is_err() || buf.last() != Some(&b'}') {
                counts.put_errors += 1;
                return;
            }
            buf.pop();
            let _ = write!(
                buf,
                ",\"publisher_pid\":{},\"bridge_put_ns\":{}}}",
                origin.pid,
                aerograsp_runtime::clock::monotonic_ns()
            );
            if put(buf) {
                counts.published += 1;
            } else {
                counts.put_errors += 1;
            }
        })?)
    }

    fn counts(&self) -> StreamCounts {
        self.counts
    }

    fn received_since(&mut self) -> (u64, usize) {
        let n = self.counts.received - self.received_at_poll;
        self.received_at_poll = self.counts.received;
        (n, self.down.len())
    }
}

fn tap<T: Topic + Serialize + Validate>(bus: &Bus, rate_hz: f64) -> Result<Box<dyn Stream>> {
    Ok(Box::new(Tap::<T> {
        // The recorder's depth: a bridge that stalls for a while still sees every slot.
        subscriber: bus.subscriber_recording::<T>()?,
        rate_hz,
        down: BTreeMap::new(),
        counts: StreamCounts {
            rate_hz,
            ..Default::default()
        },
        buf: Vec::with_capacity(1024),
        received_at_poll: 0,
    }))
}

/// The stream of topic `name` (a name from `aerograsp_config::zenoh_sample_topics`).
fn stream_of(bus: &Bus, name: &str, rate_hz: f64) -> Result<Box<dyn Stream>> {
    macro_rules! by_name {
        ($($t:ty),+) => {
            $(if name == <$t as Topic>::NAME {
                return tap::<$t>(bus, rate_hz);
            })+
        };
    }
    by_name!(
        ImuSample,
        MocapPose,
        JointState,
        GroundTruth,
        VehicleState,
        AttitudeSetpoint,
        RotorCommand,
        JointCommand,
        TargetPose,
        ArmStatus,
        DisturbanceEstimate
    );
    bail!("{name:?} is not a topic the bridge streams")
}

/// Queries answered a pass at most.
const MAX_QUERIES_PER_PASS: usize = 16;
/// Unanswered status polls in a row after which an attached bridge lets go of the run.
const GIVE_UP_AFTER: u32 = 3;

/// The queries' counts (the report's `queries`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct QueryCounts {
    pub status: u64,
    pub swap_forwarded: u64,
    pub swap_refused: BTreeMap<String, u64>,
    pub unknown: u64,
}

/// What the bridge did (RUN_DIR/zenoh-bridge.json, the summary's `zenoh`).
#[derive(Debug, Clone, Default, Serialize)]
pub struct BridgeReport {
    pub endpoint: String,
    pub streams: BTreeMap<String, StreamCounts>,
    pub status_published: u64,
    /// Status polls the supervisor did not answer in time.
    pub status_unanswered: u64,
    pub swaps_published: u64,
    pub failovers_published: u64,
    pub summary_published: bool,
    pub queries: QueryCounts,
}

/// The `[zenoh]` section to use: the file's (its defaults when it has none), `--endpoint` over it.
fn section(a: &ZenohBridgeArgs) -> Result<ZenohConfig> {
    let mut z = match &a.config {
        Some(p) => Ensemble::load(p)
            .map_err(|e| anyhow::anyhow!("{e}"))?
            .zenoh
            .unwrap_or_default(),
        None => ZenohConfig::default(),
    };
    if let Some(e) = &a.endpoint {
        z.endpoint = e.clone();
    }
    // The file's rules hold for what the command line changed too (the control token never
    // beyond loopback, above all).
    z.validate()
        .map_err(|e| anyhow::anyhow!("{}: {}", e.field, e.message))?;
    Ok(z)
}

/// The status poller: its own control session, so a slow supervisor never stalls the streams.
fn spawn_status_poller(
    prefix: String,
    run_dir: PathBuf,
    period: Duration,
    stop: Arc<AtomicBool>,
    out: Sender<Option<serde_json::Value>>,
) -> Result<std::thread::JoinHandle<()>> {
    let (opened_tx, opened) = channel();
    let handle = std::thread::Builder::new()
        .name("status".into())
        .spawn(move || {
            let Some(session) = open_here(&prefix, &run_dir, &opened_tx) else {
                return;
            };
            let req = ControlRequest::new(CONTROL_STATUS, "", "").expect("empty names fit");
            let mut next = Instant::now();
            while !stop.load(Ordering::SeqCst) {
                if Instant::now() >= next {
                    next += period;
                    let got = match session.call(req, Duration::from_secs(1)) {
                        Ok(ControlReply::Status(s)) => serde_json::to_value(&s).ok(),
                        _ => None,
                    };
                    if out.send(got).is_err() {
                        return;
                    }
                }
                std::thread::sleep(Duration::from_millis(10));
            }
        })?;
    opened_on(opened, "the status poller")?;
    Ok(handle)
}

/// A control session opened on the calling thread (iceoryx2 ports stay on the thread that made
/// them), its opening told to `opened`.
fn open_here(
    prefix: &str,
    run_dir: &Path,
    opened: &Sender<std::result::Result<(), String>>,
) -> Option<Session> {
    match Session::open(Some(prefix), Some(run_dir)) {
        Ok(s) => {
            let _ = opened.send(Ok(()));
            Some(s)
        }
        Err(e) => {
            let _ = opened.send(Err(e));
            None
        }
    }
}

/// Wait for a thread's control session to be open (or its error).
fn opened_on(rx: Receiver<std::result::Result<(), String>>, what: &str) -> Result<()> {
    match rx.recv_timeout(Duration::from_secs(10)) {
        Ok(Ok(())) => Ok(()),
        Ok(Err(e)) => bail!("{what}: {e}"),
        Err(_) => bail!("{what} did not open its control session"),
    }
}

/// The longest a swap asked over Zenoh is waited for, s (the supervisor's swap timeouts are
/// far shorter; a bound keeps the worker, and its control port, from outliving the run).
const MAX_SWAP_WAIT_S: f64 = 60.0;

/// A swap asked over Zenoh, forwarded to the supervisor on this thread (a swap takes up to its
/// timeout; the streams go on meanwhile). One at a time.
struct SwapWorker {
    jobs: Sender<(zenoh::query::Query, SwapQuery)>,
    busy: Arc<AtomicBool>,
    /// Set when the thread has ended (its control session dropped).
    ended: Arc<AtomicBool>,
}

fn spawn_swap_worker(prefix: String, run_dir: PathBuf) -> Result<SwapWorker> {
    let (jobs, rx) = channel::<(zenoh::query::Query, SwapQuery)>();
    let busy = Arc::new(AtomicBool::new(false));
    let b = busy.clone();
    let ended = Arc::new(AtomicBool::new(false));
    let e = ended.clone();
    let (opened_tx, opened) = channel();
    std::thread::Builder::new()
        .name("swap".into())
        .spawn(move || {
            let _ended = SetOnDrop(e);
            let Some(session) = open_here(&prefix, &run_dir, &opened_tx) else {
                return;
            };
            for (query, q) in rx {
                let timeout = q
                    .timeout_s
                    .filter(|t| *t > 0.0)
                    .unwrap_or(30.0)
                    .min(MAX_SWAP_WAIT_S);
                let reply = match ControlRequest::new(CONTROL_SWAP, &q.role, &q.to) {
                    None => serde_json::json!({"result": "refused", "reason": "role and variant names are at most 64 bytes"}).to_string(),
                    Some(req) => match session.call(req, Duration::from_secs_f64(timeout)) {
                        Ok(r) => r.to_json(),
                        Err(e) => serde_json::json!({"result": "refused", "reason": e}).to_string(),
                    },
                };
                eprintln!(
                    "aerograsp zenoh-bridge: swap {} → {} asked over Zenoh: {reply}",
                    q.role, q.to
                );
                let key = query.key_expr().as_str().to_string();
                reply_json(&query, &key, reply);
                b.store(false, Ordering::SeqCst);
            }
        })?;
    opened_on(opened, "the swap worker")?;
    Ok(SwapWorker { jobs, busy, ended })
}

/// Sets its flag when dropped (a thread's end, however it ends).
struct SetOnDrop(Arc<AtomicBool>);

impl Drop for SetOnDrop {
    fn drop(&mut self) {
        self.0.store(true, Ordering::SeqCst);
    }
}

/// What the bridge holds of the ensemble (its ports and control sessions): let go of at
/// `release`, before the supervisor cleans the ensemble's services up.
struct OnBus {
    streams: Vec<Box<dyn Stream>>,
    rates: Option<TopicRates>,
    status_rx: Receiver<Option<serde_json::Value>>,
    poller_stop: Arc<AtomicBool>,
    poller: std::thread::JoinHandle<()>,
    swap: SwapWorker,
    _bus: Bus,
}

impl OnBus {
    fn release(self, report: &mut BridgeReport) {
        for s in &self.streams {
            report.streams.insert(s.topic().to_string(), s.counts());
        }
        self.poller_stop.store(true, Ordering::SeqCst);
        let _ = self.poller.join();
        // An idle worker ends at once; one waiting on a swap is given 2 s, then left: the
        // clean-up then names its port as still present (its wait is bounded by
        // MAX_SWAP_WAIT_S).
        drop(self.swap.jobs);
        let until = Instant::now() + Duration::from_secs(2);
        while !self.swap.ended.load(Ordering::SeqCst) && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(5));
        }
        if !self.swap.ended.load(Ordering::SeqCst) {
            eprintln!("aerograsp zenoh-bridge: warning: a swap asked over Zenoh is still waiting for the supervisor at the end of the run");
        }
    }
}

fn bridge(a: ZenohBridgeArgs) -> Result<()> {
    // Never above a control loop, whatever the parent's policy was.
    aerograsp_runtime::realtime::set_sched_other();
    let z = section(&a)?;
    let (prefix, run_dir) = if a.supervised {
        (
            a.prefix.clone().context("--supervised needs --prefix")?,
            a.run_dir.clone().context("--supervised needs --run-dir")?,
        )
    } else {
        let prefix = super::control_client::pick_ensemble(a.prefix.as_deref())
            .map_err(anyhow::Error::msg)?;
        let dir = a
            .run_dir
            .clone()
            .unwrap_or_else(|| crate::ensemble::control_server::locate_run_dir(&prefix));
        (prefix, dir)
    };
    let token = if z.token_file.is_empty() {
        let t =
            crate::ensemble::control_server::read_token(&run_dir).map_err(anyhow::Error::msg)?;
        SwapToken::new(t.to_vec())?
    } else {
        let path = match &a.config {
            Some(c) => c.parent().unwrap_or(Path::new(".")).join(&z.token_file),
            None => PathBuf::from(&z.token_file),
        };
        SwapToken::load(&path)?
    };
    // Before any port is open: the census evicts processes it does not know (one the
    // supervisor started is known by its ancestry).
    if !a.supervised {
        super::control_client::observe(&prefix, Some(&run_dir))
            .context("registering as an observer")?;
    }
    let stop = Arc::new(AtomicBool::new(false));
    {
        let s = stop.clone();
        ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))
            .context("installing the Ctrl-C handler")?;
    }

    let zenoh = {
        let until = Instant::now() + Duration::from_secs_f64(a.listen_retry_s.clamp(0.0, 30.0));
        loop {
            match aerograsp_zenoh::open_listening(&z.endpoint, &z.connect) {
                Ok(s) => break s,
                Err(_) if Instant::now() < until => std::thread::sleep(Duration::from_millis(200)),
                Err(e) => return Err(e),
            }
        }
    };
    let json = zenoh::bytes::Encoding::APPLICATION_JSON;
    let publisher = |topic: &str| {
        zenoh
            .declare_publisher(topic_key(&prefix, topic))
            .encoding(json.clone())
            // The ground gets the newest; a slow link never holds the bridge.
            .congestion_control(zenoh::qos::CongestionControl::Drop)
            .wait()
            .map_err(|e| anyhow::anyhow!("declaring the publisher of {topic}: {e}"))
    };
    let queryable = zenoh
        .declare_queryable(format!(
            "{}/**",
            control_key(&prefix, "").trim_end_matches('/')
        ))
        .wait()
        .map_err(|e| anyhow::anyhow!("declaring the control queryable: {e}"))?;

    let bus = Bus::new(
        &prefix,
        &format!("zenoh-bridge-{}", std::process::id()),
        u32::MAX,
        0,
    )?;
    let mut streams = Vec::new();
    let mut stream_pubs = Vec::new();
    for (topic, hz) in z.streams() {
        streams.push(stream_of(&bus, &topic, hz)?);
        stream_pubs.push(publisher(&topic)?);
    }
    let status_pub = z
        .publishes("status")
        .then(|| publisher("status"))
        .transpose()?;
    let swaps_pub = z
        .publishes("swaps")
        .then(|| publisher("swaps"))
        .transpose()?;
    let failovers_pub = z
        .publishes("failovers")
        .then(|| publisher("failovers"))
        .transpose()?;
    let rates = if z.publishes("status") {
        let streamed: Vec<&str> = streams.iter().map(|s| s.topic()).collect();
        Some(TopicRates::new_except(&bus, &streamed)?)
    } else {
        None
    };
    let (status_tx, status_rx) = channel();
    let poller_stop = Arc::new(AtomicBool::new(false));
    let poller = spawn_status_poller(
        prefix.clone(),
        run_dir.clone(),
        Duration::from_secs_f64(z.status_period_s),
        poller_stop.clone(),
        status_tx,
    )?;
    let swap = spawn_swap_worker(prefix.clone(), run_dir.clone())?;
    let mut on_bus = Some(OnBus {
        streams,
        rates,
        status_rx,
        poller_stop,
        poller,
        swap,
        _bus: bus,
    });

    let mut report = BridgeReport {
        endpoint: z.endpoint.clone(),
        ..Default::default()
    };
    let mut last_status: Option<serde_json::Value> = None;
    // What the first status already lists is history (a bridge attached late, or started by a
    // supervisor that adopted the run): only records after it are published, each once.
    let (mut swaps_seen, mut failovers_seen) = (None::<usize>, None::<usize>);
    // Status polls in a row without an answer: an attached bridge takes that as the run's end.
    let mut silent = 0u32;
    // Refused swaps said on stderr: the first few, then every hundredth (a flood of queries
    // must not become a flood of lines in the operator's terminal).
    let mut refusals_said = 0u64;
    // When the topic rates were last polled.
    let mut rates_polled_ns: Option<u64> = None;
    // A pass well inside the fastest stream's period: the lag it adds is at most a pass.
    let fastest = z.streams().iter().map(|(_, hz)| *hz).fold(0.0, f64::max);
    let pass = if fastest > 0.0 {
        Duration::from_secs_f64((0.25 / fastest).clamp(0.001, 0.01))
    } else {
        Duration::from_millis(10)
    };
    let commands = a.supervised.then(stdin_lines);
    if a.supervised {
        say("ready")?;
    } else {
        eprintln!(
            "aerograsp zenoh-bridge: {prefix:?} on {} (aerograsp/{prefix}/...; Ctrl-C ends it)",
            z.endpoint
        );
    }
    let supervisor_pid = std::fs::read_to_string(run_dir.join("supervisor.pid"))
        .ok()
        .and_then(|t| t.trim().parse::<u32>().ok());
    let mut next_liveness = Instant::now();
    let mut summary_file: Option<PathBuf> = None;
    loop {
        if let Some(b) = on_bus.as_mut() {
            for (s, p) in b.streams.iter_mut().zip(&stream_pubs) {
                s.pass(&mut |bytes| p.put(bytes.to_vec()).wait().is_ok())?;
            }
            while let Ok(got) = b.status_rx.try_recv() {
                let Some(mut status) = got else {
                    report.status_unanswered += 1;
                    silent += 1;
                    continue;
                };
                silent = 0;
                if let Some(r) = b.rates.as_mut() {
                    let now = aerograsp_runtime::clock::monotonic_ns();
                    let since = rates_polled_ns.replace(now);
                    if let Ok(Some(mut t)) = r.poll(now) {
                        // The streamed topics from their own subscriber.
                        let dt = since.map_or(0.0, |t0| now.saturating_sub(t0) as f64 * 1e-9);
                        for st in b.streams.iter_mut() {
                            let (n, publishers) = st.received_since();
                            if dt > 0.0 {
                                t.insert(
                                    st.topic().to_string(),
                                    TopicRate {
                                        rate_hz: n as f64 / dt,
                                        publishers,
                                    },
                                );
                            }
                        }
                        status["topic_rates"] = serde_json::to_value(t).unwrap_or_default();
                    }
                }
                status["bridge_put_ns"] = aerograsp_runtime::clock::monotonic_ns().into();
                if let Some(p) = &status_pub {
                    if p.put(status.to_string()).wait().is_ok() {
                        report.status_published += 1;
                    }
                }
                for (key, seen, publisher, count) in [
                    (
                        "swaps",
                        &mut swaps_seen,
                        &swaps_pub,
                        &mut report.swaps_published,
                    ),
                    (
                        "failovers",
                        &mut failovers_seen,
                        &failovers_pub,
                        &mut report.failovers_published,
                    ),
                ] {
                    let records = status[key].as_array().cloned().unwrap_or_default();
                    let from = *seen.get_or_insert(records.len());
                    for r in records.iter().skip(from) {
                        if let Some(p) = publisher {
                            if p.put(r.to_string()).wait().is_ok() {
                                *count += 1;
                            }
                        }
                    }
                    *seen = Some(from.max(records.len()));
                }
                last_status = Some(status);
            }
        }
        if let Some(rx) = &commands {
            match rx.try_recv() {
                Ok(Some(line)) => {
                    let line = line.trim();
                    if line == "release" {
                        if let Some(mut b) = on_bus.take() {
                            // The last samples of the run, then the ports go.
                            for (s, p) in b.streams.iter_mut().zip(&stream_pubs) {
                                s.pass(&mut |bytes| p.put(bytes.to_vec()).wait().is_ok())?;
                            }
                            b.release(&mut report);
                        }
                        say("released")?;
                    } else if let Some(f) = line.strip_prefix("summary ") {
                        summary_file = Some(PathBuf::from(f));
                        break;
                    } else {
                        bail!("unknown command {line:?} on stdin");
                    }
                }
                Ok(None) | Err(TryRecvError::Disconnected) => break,
                Err(TryRecvError::Empty) => {}
            }
        } else {
            if stop.load(Ordering::SeqCst) {
                break;
            }
            if Instant::now() >= next_liveness {
                next_liveness = Instant::now() + Duration::from_millis(200);
                if supervisor_pid.is_some_and(|p| !aerograsp_runtime::trust::process_alive(p)) {
                    eprintln!("aerograsp zenoh-bridge: the run ended");
                    break;
                }
            }
            // As `top`: a supervisor that stopped answering is a run that ended; the ports go
            // before its clean-up would find them.
            if silent >= GIVE_UP_AFTER {
                eprintln!(
                    "aerograsp zenoh-bridge: the supervisor stopped answering; the run ended"
                );
                break;
            }
        }
        // A bounded number a pass, after the supervisor's commands: a flood of queries can
        // slow the ground's answers, never the run's end.
        for _ in 0..MAX_QUERIES_PER_PASS {
            let Ok(Some(query)) = queryable.try_recv() else {
                break;
            };
            if let Some(refusal) = answer(
                query,
                &prefix,
                &z,
                &token,
                last_status.as_ref(),
                on_bus.as_ref().map(|b| &b.swap),
                &mut report.queries,
            ) {
                refusals_said += 1;
                if refusals_said <= 5 || refusals_said.is_multiple_of(100) {
                    eprintln!(
                        "aerograsp zenoh-bridge: a swap query refused ({refusals_said} so far): {}",
                        refusal.reason()
                    );
                }
            }
        }
        std::thread::sleep(pass);
    }
    if let Some(b) = on_bus.take() {
        b.release(&mut report);
    }
    if let Some(f) = &summary_file {
        if z.publishes("summary") {
            let text =
                std::fs::read_to_string(f).with_context(|| format!("reading {}", f.display()))?;
            // Blocking, unlike the streams: the summary is the one message that must arrive.
            zenoh
                .put(topic_key(&prefix, "summary"), text)
                .encoding(json)
                .congestion_control(zenoh::qos::CongestionControl::Block)
                .wait()
                .map_err(|e| anyhow::anyhow!("publishing the summary: {e}"))?;
            report.summary_published = true;
        }
    }
    let text = serde_json::to_string(&report)?;
    if let Err(e) = std::fs::write(run_dir.join("zenoh-bridge.json"), format!("{text}\n")) {
        eprintln!("aerograsp zenoh-bridge: warning: writing its report: {e}");
    }
    if a.supervised {
        // Before the close: the supervisor waits for this, not for the network.
        say(&format!("done {text}"))?;
    } else {
        eprintln!("aerograsp zenoh-bridge: {text}");
    }
    // Whatever is still queued for the ground goes out before the session closes. Zenoh bounds
    // the close at 10 s; a supervised bridge that takes longer is killed after 5 (it has said
    // everything by then).
    std::thread::sleep(Duration::from_millis(300));
    let _ = zenoh.close().wait();
    Ok(())
}

/// Answer one query on `aerograsp/PREFIX/control/**`.
fn answer(
    query: zenoh::query::Query,
    prefix: &str,
    z: &ZenohConfig,
    token: &SwapToken,
    status: Option<&serde_json::Value>,
    swap: Option<&SwapWorker>,
    counts: &mut QueryCounts,
) -> Option<SwapRefusal> {
    let key = query.key_expr().as_str().to_string();
    let status_key = control_key(prefix, "status");
    let reply = |text: String| reply_json(&query, &status_key, text);
    // A status is answered for any query it falls under (`aerograsp/*/control/status`: every
    // vehicle says who it is); a swap only for its exact key, never for a wildcard that would
    // swap every vehicle that hears it.
    let wants_status = zenoh::key_expr::KeyExpr::new(status_key.as_str())
        .is_ok_and(|k| query.key_expr().intersects(&k));
    if wants_status {
        counts.status += 1;
        match status {
            Some(s) => reply(s.to_string()),
            None => reply(
                serde_json::json!({"result": "refused", "reason": "no status from the supervisor yet"})
                    .to_string(),
            ),
        }
    } else if key == control_key(prefix, "swap") {
        let reply = |text: String| reply_json(&query, &key, text);
        let payload = query.payload().map(|p| p.to_bytes().into_owned());
        let Some(worker) = swap else {
            *counts.swap_refused.entry("ending".into()).or_default() += 1;
            reply(
                serde_json::json!({"result": "refused", "reason": "the run is ending"}).to_string(),
            );
            return None;
        };
        match check_swap(
            payload.as_deref(),
            token,
            z.allow_swap,
            worker.busy.load(Ordering::SeqCst),
        ) {
            Ok(q) => {
                counts.swap_forwarded += 1;
                worker.busy.store(true, Ordering::SeqCst);
                if let Err(e) = worker.jobs.send((query, q)) {
                    worker.busy.store(false, Ordering::SeqCst);
                    reply_json(
                        &e.0 .0,
                        &key,
                        serde_json::json!({"result": "refused", "reason": "the run is ending"})
                            .to_string(),
                    );
                }
            }
            Err(r) => {
                let name = match r {
                    SwapRefusal::Disabled => "disabled",
                    SwapRefusal::Unreadable => "unreadable",
                    SwapRefusal::BadToken => "bad_token",
                    SwapRefusal::Busy => "busy",
                };
                *counts.swap_refused.entry(name.into()).or_default() += 1;
                reply(r.json());
                return Some(r);
            }
        }
    } else {
        counts.unknown += 1;
        let _ = query
            .reply_err(serde_json::json!({"error": format!("no such key {key:?}")}).to_string())
            .wait();
    }
    None
}

/// Reply on `key` (a concrete key under the query's expression) with JSON `text`.
fn reply_json(query: &zenoh::query::Query, key: &str, text: String) {
    let _ = query
        .reply(key.to_string(), text)
        .encoding(zenoh::bytes::Encoding::APPLICATION_JSON)
        .wait();
}
