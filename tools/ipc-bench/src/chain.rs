//! A raw iceoryx2 baseline of the ensemble's sensing-to-actuation chain: three processes with
//! empty cycles and no framework code, placed and scheduled like the product's services.
//!
//! ```text
//! plant (timed, tick_hz, imu every imu_every-th tick)
//!   --imu + imu_wake-->  estimator (triggered)
//!   --vehicle_state + vehicle_state_wake-->  attitude (triggered)  --rotor_command--> (nobody)
//! ```
//!
//! Each hop is measured in its consumer as `CLOCK_MONOTONIC right after the receive -
//! sample.t_publish_ns`; the end-to-end figure is `rotor_command.t_publish_ns - imu.t_sample_ns`
//! (the IMU sample time is carried down the chain), exactly as `aerograsp profile` measures the
//! ensemble, so that `framework_overhead = ensemble hop / raw hop`.
//!
//! [`run`] spawns the three nodes as child processes (`exe node_args… --role … --prefix …`), in
//! the order estimator, attitude, plant: each consumer creates its ports and prints `ready`
//! before the next process starts, so no sample is lost at the start. The plant's timed loop
//! runs for `duration_s`; the first `warmup_s` of it are marked in every sample as not recorded.
//! Then the plant publishes a stop sample (`seq == u64::MAX`) that travels down the chain; each
//! node prints its figures as one JSON line on stdout and keeps its ports until the parent closes
//! its stdin (so the stop sample is never lost with a port that goes away), then exits 0.
//! A node also exits if its parent dies; the parent kills every node on any failure or time-out.
//!
//! All services and nodes are named `{prefix}/raw-chain/…` and use the ensemble's iceoryx2
//! root and configuration (`aerograsp_bus::iceoryx_config(prefix)`), like the rest of
//! `ipc-bench`; at the end [`run`] checks that none of them is left.

use std::io::{BufRead, BufReader, Read, Write};
use std::path::Path;
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{anyhow, bail, ensure, Context, Result};
use hdrhistogram::Histogram;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::event::PortFactory as EventFactory;
use iceoryx2::service::port_factory::publish_subscribe::PortFactory as PubSubFactory;
use serde::{Deserialize, Serialize};

use crate::iox_util::{iox, new_histogram, wait_for_events, waitset};

/// The transport name in the report (the same as `ipc-bench`'s event-woken iceoryx2 mode).
pub const TRANSPORT: &str = "iceoryx2-wait";

/// The service-name segment under the prefix: everything of the chain is `{prefix}/raw-chain/…`.
pub const CHAIN_SEGMENT: &str = "raw-chain";

/// Sequence number of the stop sample that ends the chain.
pub const STOP_SEQ: u64 = u64::MAX;

/// What a node prints on stdout once its ports exist.
const READY: &str = "ready";

/// Samples a subscriber can hold before the oldest is overwritten (a blocked consumer on a busy
/// machine catches up instead of losing samples).
const BUFFER: usize = 256;

/// How long one blocking wait lasts before a consumer checks that its parent is still there.
const WAKE_SLICE: Duration = Duration::from_millis(100);

/// How long a node gets to create its ports and say `ready`.
const START_TIMEOUT: Duration = Duration::from_secs(20);

/// How long after the end of the plant's loop the parent waits for the reports.
const REPORT_GRACE: Duration = Duration::from_secs(15);

/// How long a node gets to exit after its stdin was closed.
const EXIT_TIMEOUT: Duration = Duration::from_secs(5);

/// How the three nodes are scheduled.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ChainSched {
    /// SCHED_OTHER (set explicitly, so nodes never inherit a real-time policy by accident).
    Other,
    /// SCHED_FIFO at each node's priority; an error if the process may not use it.
    Fifo,
}

impl ChainSched {
    pub fn name(self) -> &'static str {
        match self {
            ChainSched::Other => "other",
            ChainSched::Fifo => "fifo",
        }
    }
}

/// Placement of one node.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ChainNode {
    /// CPUs the node is pinned to; empty means no pinning.
    pub cpus: Vec<usize>,
    /// SCHED_FIFO priority (1–99); used only with [`ChainSched::Fifo`].
    pub priority: i32,
}

/// One run of the chain.
#[derive(Debug, Clone, PartialEq)]
pub struct ChainConfig {
    /// Length of the plant's timed loop, warm-up included, seconds.
    pub duration_s: f64,
    /// Rate of the plant's timed loop, Hz (the ensemble: 1000).
    pub tick_hz: f64,
    /// The plant publishes an IMU sample every `imu_every`-th tick (the ensemble: 2).
    pub imu_every: u32,
    pub sched: ChainSched,
    /// `mlockall(MCL_CURRENT | MCL_FUTURE)` in every node (an error if refused).
    pub lock_memory: bool,
    /// Hold `/dev/cpu_dma_latency` at this many µs while the chain runs (an error if
    /// refused), as the supervisor does for an ensemble's `realtime.cpu_dma_latency_us`.
    pub cpu_dma_latency_us: Option<u32>,
    pub plant: ChainNode,
    pub estimator: ChainNode,
    pub attitude: ChainNode,
    /// iceoryx2 prefix (an ensemble prefix: 1–48 characters of `[A-Za-z0-9._-]`).
    pub prefix: String,
    /// The first `warmup_s` seconds of the plant's loop are not recorded anywhere.
    pub warmup_s: f64,
}

impl Default for ChainConfig {
    /// The ensemble's chain: 1 kHz plant on CPU 0 at FIFO 90, estimator and attitude on CPU 1 at
    /// 85 and 80 (priorities apply only with `sched = Fifo`; the default is `Other`).
    fn default() -> Self {
        Self {
            duration_s: 10.0,
            tick_hz: 1000.0,
            imu_every: 2,
            sched: ChainSched::Other,
            lock_memory: false,
            cpu_dma_latency_us: None,
            plant: ChainNode {
                cpus: vec![0],
                priority: 90,
            },
            estimator: ChainNode {
                cpus: vec![1],
                priority: 85,
            },
            attitude: ChainNode {
                cpus: vec![1],
                priority: 80,
            },
            prefix: format!("ipc-bench-{}", std::process::id()),
            warmup_s: 0.5,
        }
    }
}

impl ChainConfig {
    /// IMU samples per second.
    pub fn imu_rate_hz(&self) -> f64 {
        self.tick_hz / f64::from(self.imu_every.max(1))
    }

    /// Check the configuration before anything is started.
    pub fn validate(&self) -> Result<()> {
        aerograsp_bus::validate_prefix(&self.prefix)
            .with_context(|| format!("chain prefix {:?}", self.prefix))?;
        ensure!(
            self.duration_s.is_finite() && self.duration_s > 0.0 && self.duration_s <= 86_400.0,
            "duration {} s: must be in (0, 86400]",
            self.duration_s
        );
        ensure!(
            self.warmup_s.is_finite() && self.warmup_s >= 0.0 && self.warmup_s < self.duration_s,
            "warm-up {} s: must be at least 0 and shorter than the duration ({} s)",
            self.warmup_s,
            self.duration_s
        );
        ensure!(
            self.tick_hz.is_finite() && self.tick_hz >= 1.0 && self.tick_hz <= 100_000.0,
            "tick rate {} Hz: must be in [1, 100000]",
            self.tick_hz
        );
        ensure!(self.imu_every >= 1, "imu_every must be at least 1");
        for (role, node) in self.nodes() {
            if self.sched == ChainSched::Fifo {
                ensure!(
                    (1..=99).contains(&node.priority),
                    "{} priority {}: SCHED_FIFO priorities are 1–99",
                    role.name(),
                    node.priority
                );
            }
            ensure!(
                node.cpus.iter().all(|&c| c < libc::CPU_SETSIZE as usize),
                "{} CPUs {:?}: beyond CPU_SETSIZE",
                role.name(),
                node.cpus
            );
        }
        Ok(())
    }

    fn nodes(&self) -> [(ChainRole, &ChainNode); 3] {
        [
            (ChainRole::Plant, &self.plant),
            (ChainRole::Estimator, &self.estimator),
            (ChainRole::Attitude, &self.attitude),
        ]
    }

    fn node(&self, role: ChainRole) -> &ChainNode {
        match role {
            ChainRole::Plant => &self.plant,
            ChainRole::Estimator => &self.estimator,
            ChainRole::Attitude => &self.attitude,
        }
    }
}

/// Which of the three processes a node is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
#[serde(rename_all = "lowercase")]
pub enum ChainRole {
    Plant,
    Estimator,
    Attitude,
}

impl ChainRole {
    pub fn name(self) -> &'static str {
        match self {
            ChainRole::Plant => "plant",
            ChainRole::Estimator => "estimator",
            ChainRole::Attitude => "attitude",
        }
    }
}

/// The flags of one node process, as [`run`] passes them. Flatten into a (hidden) subcommand
/// and hand the value to [`node_main`].
#[derive(Debug, Clone, PartialEq, clap::Args)]
pub struct NodeArgs {
    #[arg(long, value_enum)]
    pub role: ChainRole,
    /// iceoryx2 prefix; the node's services are `{prefix}/raw-chain/…`.
    #[arg(long)]
    pub prefix: String,
    #[arg(long, value_enum, default_value = "other")]
    pub sched: ChainSched,
    /// SCHED_FIFO priority (only with `--sched fifo`).
    #[arg(long, default_value_t = 0)]
    pub priority: i32,
    /// CPUs to pin to, comma-separated; none: no pinning.
    #[arg(long, value_delimiter = ',')]
    pub cpus: Vec<usize>,
    #[arg(long)]
    pub lock_memory: bool,
    /// Plant only: length of the timed loop, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub duration_s: f64,
    /// Plant only: rate of the timed loop, Hz.
    #[arg(long, default_value_t = 1000.0)]
    pub tick_hz: f64,
    /// Plant only: publish an IMU sample every N-th tick.
    #[arg(long, default_value_t = 2)]
    pub imu_every: u32,
    /// Plant only: samples of the first S seconds are marked as not recorded.
    #[arg(long, default_value_t = 0.5)]
    pub warmup_s: f64,
}

impl NodeArgs {
    /// The command-line flags that reproduce `self` (what [`run`] passes to a node).
    pub fn to_flags(&self) -> Vec<String> {
        let mut v = vec![
            "--role".to_string(),
            self.role.name().to_string(),
            "--prefix".to_string(),
            self.prefix.clone(),
            "--sched".to_string(),
            self.sched.name().to_string(),
            "--priority".to_string(),
            self.priority.to_string(),
            "--duration-s".to_string(),
            self.duration_s.to_string(),
            "--tick-hz".to_string(),
            self.tick_hz.to_string(),
            "--imu-every".to_string(),
            self.imu_every.to_string(),
            "--warmup-s".to_string(),
            self.warmup_s.to_string(),
        ];
        if !self.cpus.is_empty() {
            let cpus: Vec<String> = self.cpus.iter().map(|c| c.to_string()).collect();
            v.push("--cpus".to_string());
            v.push(cpus.join(","));
        }
        if self.lock_memory {
            v.push("--lock-memory".to_string());
        }
        v
    }

    fn of(cfg: &ChainConfig, role: ChainRole) -> Self {
        let node = cfg.node(role);
        Self {
            role,
            prefix: cfg.prefix.clone(),
            sched: cfg.sched,
            priority: node.priority,
            cpus: node.cpus.clone(),
            lock_memory: cfg.lock_memory,
            duration_s: cfg.duration_s,
            tick_hz: cfg.tick_hz,
            imu_every: cfg.imu_every,
            warmup_s: cfg.warmup_s,
        }
    }
}

// ---------------------------------------------------------------------------------------------
// The report
// ---------------------------------------------------------------------------------------------

/// A latency distribution in microseconds.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct LatencyUs {
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    pub mean: f64,
    pub count: u64,
}

impl LatencyUs {
    /// From a histogram recorded in nanoseconds.
    pub fn from_histogram_ns(h: &Histogram<u64>) -> Self {
        let us = |ns: u64| ns as f64 / 1000.0;
        Self {
            p50: us(h.value_at_quantile(0.50)),
            p90: us(h.value_at_quantile(0.90)),
            p99: us(h.value_at_quantile(0.99)),
            p999: us(h.value_at_quantile(0.999)),
            max: us(h.max()),
            mean: (h.mean() / 1000.0 * 1000.0).round() / 1000.0,
            count: h.len(),
        }
    }
}

/// Placement of one node as reported; `priority` is `null` unless the run was SCHED_FIFO.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct NodePlacement {
    pub cpus: Vec<usize>,
    pub priority: Option<i32>,
}

#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Placement {
    pub plant: NodePlacement,
    pub estimator: NodePlacement,
    pub attitude: NodePlacement,
}

/// Recorded samples each consumer received (stop sample and warm-up excluded).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Received {
    pub estimator: u64,
    pub attitude: u64,
}

/// One hop of the chain, measured in its consumer.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Hop {
    pub topic: String,
    pub from: String,
    pub to: String,
    pub latency_us: LatencyUs,
}

/// Timer lateness (actual wake − deadline) of the timed node(s).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct WakeLatency {
    pub plant: LatencyUs,
}

/// Each node's cycle with nothing in it, from its wake-up (the timer's return, or the WaitSet's)
/// to the end of its publish: what a service's `exec` is measured over, without the service.
/// The plant's counts the ticks that publish (plant-sim publishes on every tick: ground truth and
/// joints, the IMU on every `imu_every`-th; an empty tick that publishes nothing would only put
/// the median on the border between two groups); a consumer's, every recorded sample (a second
/// sample drained in the same wake-up starts where the first one's publish ended).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ExecUs {
    pub plant: LatencyUs,
    pub estimator: LatencyUs,
    pub attitude: LatencyUs,
}

/// What was left of the chain in iceoryx2 after the run.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct Cleanup {
    pub leftover_services: Vec<String>,
    pub leftover_nodes: Vec<String>,
    pub dead_nodes_cleaned: usize,
    pub clean: bool,
}

/// The result of [`run`]; serialises to the JSON documented in the crate's README.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ChainReport {
    pub transport: String,
    pub duration_s: f64,
    pub tick_hz: f64,
    pub imu_rate_hz: f64,
    pub sched: ChainSched,
    pub lock_memory: bool,
    /// The idle-state request held while it ran (`null`: none; absent from older reports).
    #[serde(default)]
    pub cpu_dma_latency_us: Option<u32>,
    pub warmup_s: f64,
    pub prefix: String,
    pub placement: Placement,
    /// Recorded IMU samples the plant published (warm-up and stop sample excluded).
    pub published: u64,
    pub received: Received,
    /// `imu` (plant → estimator), then `vehicle_state` (estimator → attitude).
    pub hops: Vec<Hop>,
    pub end_to_end_us: LatencyUs,
    pub wake_latency_us: WakeLatency,
    /// Absent from reports written before it existed.
    #[serde(default)]
    pub exec_us: ExecUs,
    pub cleanup: Cleanup,
}

impl ChainReport {
    /// The hop of `topic`, if measured.
    pub fn hop(&self, topic: &str) -> Option<&Hop> {
        self.hops.iter().find(|h| h.topic == topic)
    }

    /// A short human-readable table (for stderr).
    pub fn table(&self) -> String {
        let mut s = format!(
            "raw iceoryx2 chain ({}, sched {}, {} s incl. {} s warm-up, {} Hz ticks, imu {} Hz{}{}): \
             published {}, received estimator {} / attitude {}\n",
            self.transport,
            self.sched.name(),
            self.duration_s,
            self.warmup_s,
            self.tick_hz,
            self.imu_rate_hz,
            if self.lock_memory { ", mlockall" } else { "" },
            self.cpu_dma_latency_us
                .map(|us| format!(", cpu_dma_latency {us} us"))
                .unwrap_or_default(),
            self.published,
            self.received.estimator,
            self.received.attitude
        );
        s += &format!(
            "  {:<42} {:>8} {:>8} {:>8} {:>8} {:>9} {:>8} {:>7}\n",
            "µs", "p50", "p90", "p99", "p99.9", "max", "mean", "count"
        );
        let mut row = |name: String, l: &LatencyUs| {
            s += &format!(
                "  {:<42} {:>8.2} {:>8.2} {:>8.2} {:>8.2} {:>9.2} {:>8.2} {:>7}\n",
                name, l.p50, l.p90, l.p99, l.p999, l.max, l.mean, l.count
            );
        };
        for h in &self.hops {
            row(
                format!("hop {} ({} → {})", h.topic, h.from, h.to),
                &h.latency_us,
            );
        }
        row(
            "end to end (imu sample → rotor cmd)".into(),
            &self.end_to_end_us,
        );
        row("plant timer lateness".into(), &self.wake_latency_us.plant);
        row("plant cycle (wake → imu sent)".into(), &self.exec_us.plant);
        row(
            "estimator cycle (wake → vehicle_state sent)".into(),
            &self.exec_us.estimator,
        );
        row(
            "attitude cycle (wake → rotor_command sent)".into(),
            &self.exec_us.attitude,
        );
        s
    }
}

/// What one node prints on stdout at the end (one JSON line).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
struct NodeReport {
    role: ChainRole,
    /// plant: recorded samples published; consumers: recorded samples received.
    count: u64,
    /// plant: `wake`; estimator: `imu`; attitude: `vehicle_state`, `end_to_end`; each `exec`.
    latencies: Vec<(String, LatencyUs)>,
}

impl NodeReport {
    fn latency(&self, name: &str) -> Result<LatencyUs> {
        self.latencies
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, l)| *l)
            .ok_or_else(|| anyhow!("the {} report has no {name:?} figures", self.role.name()))
    }
}

fn assemble(
    cfg: &ChainConfig,
    plant: &NodeReport,
    estimator: &NodeReport,
    attitude: &NodeReport,
    cleanup: Cleanup,
) -> Result<ChainReport> {
    let placement = |n: &ChainNode| NodePlacement {
        cpus: n.cpus.clone(),
        priority: (cfg.sched == ChainSched::Fifo).then_some(n.priority),
    };
    Ok(ChainReport {
        transport: TRANSPORT.to_string(),
        duration_s: cfg.duration_s,
        tick_hz: cfg.tick_hz,
        imu_rate_hz: cfg.imu_rate_hz(),
        sched: cfg.sched,
        lock_memory: cfg.lock_memory,
        cpu_dma_latency_us: cfg.cpu_dma_latency_us,
        warmup_s: cfg.warmup_s,
        prefix: cfg.prefix.clone(),
        placement: Placement {
            plant: placement(&cfg.plant),
            estimator: placement(&cfg.estimator),
            attitude: placement(&cfg.attitude),
        },
        published: plant.count,
        received: Received {
            estimator: estimator.count,
            attitude: attitude.count,
        },
        hops: vec![
            Hop {
                topic: "imu".into(),
                from: "plant".into(),
                to: "estimator".into(),
                latency_us: estimator.latency("imu")?,
            },
            Hop {
                topic: "vehicle_state".into(),
                from: "estimator".into(),
                to: "attitude".into(),
                latency_us: attitude.latency("vehicle_state")?,
            },
        ],
        end_to_end_us: attitude.latency("end_to_end")?,
        wake_latency_us: WakeLatency {
            plant: plant.latency("wake")?,
        },
        exec_us: ExecUs {
            plant: plant.latency("exec")?,
            estimator: estimator.latency("exec")?,
            attitude: attitude.latency("exec")?,
        },
        cleanup,
    })
}

// ---------------------------------------------------------------------------------------------
// The parent: spawning, supervising, collecting
// ---------------------------------------------------------------------------------------------

/// What a reader thread reports about one child's stdout.
enum Line {
    Text(ChainRole, String),
    Eof(ChainRole),
}

/// The three children. Dropped while any is still owned (an error, a time-out), it kills them.
struct Children {
    procs: Vec<(ChainRole, Child)>,
    stdins: Vec<ChildStdin>,
}

impl Children {
    fn kill_all(&mut self) {
        self.stdins.clear();
        for (_, child) in &mut self.procs {
            let _ = child.kill();
        }
        for (_, child) in &mut self.procs {
            let _ = child.wait();
        }
        self.procs.clear();
    }
}

impl Drop for Children {
    fn drop(&mut self) {
        self.kill_all();
    }
}

/// Spawns the three nodes as child processes — `exe`, then `node_args`, then the node's own
/// flags ([`NodeArgs::to_flags`], e.g. `--role plant --prefix P …`) — waits for them and returns
/// the report. Errors if a node fails, a time-out passes, or resources of `{prefix}/raw-chain`
/// are left in iceoryx2; every child still running is then killed.
pub fn run(exe: &Path, node_args: &[&str], cfg: &ChainConfig) -> Result<ChainReport> {
    run_until(exe, node_args, cfg, &AtomicBool::new(false))
}

/// [`run`], ended early (nodes killed, an error returned) once `stop` is set: a caller's Ctrl-C.
pub fn run_until(
    exe: &Path,
    node_args: &[&str],
    cfg: &ChainConfig,
    stop: &AtomicBool,
) -> Result<ChainReport> {
    use std::os::unix::process::CommandExt;

    cfg.validate()?;
    let prefix = cfg.prefix.as_str();
    let chain_prefix = format!("{prefix}/{CHAIN_SEGMENT}/");
    // Left-overs of an earlier, killed run are cleaned; a live chain under this prefix is not ours.
    aerograsp_bus::cleanup_dead_nodes(prefix)
        .with_context(|| format!("cleaning up dead iceoryx2 nodes of {prefix}"))?;
    let (services, nodes) = chain_leftovers(prefix, &chain_prefix)?;
    if !services.is_empty() || !nodes.is_empty() {
        bail!(
            "iceoryx2 resources of {chain_prefix} already exist (services {services:?}, nodes \
             {nodes:?}): another chain runs under prefix {prefix:?}"
        );
    }

    // Held until the nodes are done (dropped with this function's frame).
    let _cpu_dma_latency = cfg
        .cpu_dma_latency_us
        .map(|us| {
            aerograsp_runtime::realtime::hold_cpu_dma_latency(us).with_context(|| {
                format!(
                    "holding {} at {us} us",
                    aerograsp_runtime::realtime::CPU_DMA_LATENCY
                )
            })
        })
        .transpose()?;
    let (tx, rx) = mpsc::channel::<Line>();
    let mut children = Children {
        procs: Vec::new(),
        stdins: Vec::new(),
    };
    let result = (|| -> Result<[NodeReport; 3]> {
        // Consumers first, one after the other (no two processes create a service at once).
        for role in [ChainRole::Estimator, ChainRole::Attitude, ChainRole::Plant] {
            let flags = NodeArgs::of(cfg, role).to_flags();
            let mut child = Command::new(exe)
                .args(node_args)
                .args(&flags)
                .stdin(Stdio::piped())
                .stdout(Stdio::piped())
                .stderr(Stdio::inherit())
                // Own process group: a Ctrl-C reaches the parent only; the nodes then notice
                // that their parent is gone and drop their ports cleanly.
                .process_group(0)
                .spawn()
                .with_context(|| {
                    format!("starting the {} node from {}", role.name(), exe.display())
                })?;
            let stdout = child.stdout.take();
            if let Some(stdin) = child.stdin.take() {
                children.stdins.push(stdin);
            }
            children.procs.push((role, child));
            let stdout = stdout.ok_or_else(|| anyhow!("the {} node has no stdout", role.name()))?;
            let tx = tx.clone();
            std::thread::Builder::new()
                .name(format!("chain-{}", role.name()))
                .spawn(move || {
                    for line in BufReader::new(stdout).lines() {
                        match line {
                            Ok(l) => {
                                if tx.send(Line::Text(role, l)).is_err() {
                                    return;
                                }
                            }
                            Err(_) => break,
                        }
                    }
                    let _ = tx.send(Line::Eof(role));
                })
                .context("starting a reader thread")?;
            let line = next_line(&rx, Instant::now() + START_TIMEOUT, "to be ready", stop)?;
            match line {
                (r, text) if r == role && text.trim() == READY => {}
                (r, text) => bail!(
                    "the {} node printed {text:?} while the {} node was starting",
                    r.name(),
                    role.name()
                ),
            }
        }

        let deadline = Instant::now() + Duration::from_secs_f64(cfg.duration_s) + REPORT_GRACE;
        let mut reports: [Option<NodeReport>; 3] = [None, None, None];
        while reports.iter().any(Option::is_none) {
            let (role, text) = next_line(&rx, deadline, "to report", stop)?;
            let report: NodeReport = serde_json::from_str(&text).with_context(|| {
                format!("the {} node printed {text:?}, not its report", role.name())
            })?;
            ensure!(
                report.role == role,
                "the {} node reported as {}",
                role.name(),
                report.role.name()
            );
            reports[role as usize] = Some(report);
        }
        // All reports are in: close the stdins, the nodes drop their ports and exit.
        children.stdins.clear();
        let exit_deadline = Instant::now() + EXIT_TIMEOUT;
        for (role, child) in &mut children.procs {
            loop {
                if let Some(status) = child
                    .try_wait()
                    .with_context(|| format!("waiting for the {} node", role.name()))?
                {
                    ensure!(
                        status.success(),
                        "the {} node exited with {status}",
                        role.name()
                    );
                    break;
                }
                if Instant::now() > exit_deadline {
                    bail!(
                        "the {} node did not exit within {EXIT_TIMEOUT:?} after its stdin was closed",
                        role.name()
                    );
                }
                std::thread::sleep(Duration::from_millis(2));
            }
        }
        children.procs.clear();
        let [p, e, a] = reports;
        let missing = || anyhow!("a report is missing");
        Ok([
            p.ok_or_else(missing)?,
            e.ok_or_else(missing)?,
            a.ok_or_else(missing)?,
        ])
    })();
    children.kill_all();
    drop(tx);

    // Whatever happened: clean what a killed node left, then check that nothing of ours remains.
    let dead_nodes_cleaned = aerograsp_bus::cleanup_dead_nodes(prefix)
        .with_context(|| format!("cleaning up dead iceoryx2 nodes of {prefix}"))?;
    let (leftover_services, leftover_nodes) = chain_leftovers(prefix, &chain_prefix)?;
    let clean = leftover_services.is_empty() && leftover_nodes.is_empty();
    let [plant, estimator, attitude] = result?;
    if !clean {
        bail!(
            "iceoryx2 resources of {chain_prefix} were left behind: services \
             {leftover_services:?}, nodes {leftover_nodes:?}"
        );
    }
    assemble(
        cfg,
        &plant,
        &estimator,
        &attitude,
        Cleanup {
            leftover_services,
            leftover_nodes,
            dead_nodes_cleaned,
            clean,
        },
    )
}

/// Services and nodes whose names start with `chain_prefix` (`{prefix}/raw-chain/`).
fn chain_leftovers(prefix: &str, chain_prefix: &str) -> Result<(Vec<String>, Vec<String>)> {
    let services = aerograsp_bus::ensemble_services(prefix)
        .with_context(|| format!("listing iceoryx2 services of {prefix}"))?
        .into_iter()
        .filter(|s| s.starts_with(chain_prefix))
        .collect();
    let nodes = aerograsp_bus::ensemble_nodes(prefix)
        .with_context(|| format!("listing iceoryx2 nodes of {prefix}"))?
        .into_iter()
        .map(|(name, _alive)| name)
        .filter(|n| n.starts_with(chain_prefix))
        .collect();
    Ok((services, nodes))
}

/// The next stdout line of any node, or an error at `deadline` or when a node's stdout ends.
fn next_line(
    rx: &mpsc::Receiver<Line>,
    deadline: Instant,
    waiting_for: &str,
    stop: &AtomicBool,
) -> Result<(ChainRole, String)> {
    loop {
        if stop.load(Ordering::SeqCst) {
            bail!("stopped (Ctrl-C) while waiting for the chain's nodes {waiting_for}");
        }
        let left = deadline.saturating_duration_since(Instant::now());
        // In slices, so that a stop request ends the chain within one.
        match rx.recv_timeout(left.min(STOP_SLICE)) {
            Ok(Line::Text(role, text)) => return Ok((role, text)),
            Ok(Line::Eof(role)) => bail!(
                "the {} node ended (closed its stdout) while waiting for the nodes {waiting_for}",
                role.name()
            ),
            Err(mpsc::RecvTimeoutError::Timeout) if left > STOP_SLICE => {}
            Err(mpsc::RecvTimeoutError::Timeout) => {
                bail!("timed out waiting for the chain's nodes {waiting_for}")
            }
            Err(mpsc::RecvTimeoutError::Disconnected) => bail!("all chain nodes are gone"),
        }
    }
}

/// How often a waiting [`run_until`] looks at its stop flag.
const STOP_SLICE: Duration = Duration::from_millis(100);

// ---------------------------------------------------------------------------------------------
// A node
// ---------------------------------------------------------------------------------------------

/// The sample every hop carries: 80 bytes, like the ensemble's `ImuSample`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("aerograsp::ipc_bench::ChainSample")]
pub struct ChainSample {
    pub seq: u64,
    /// CLOCK_MONOTONIC time the IMU sample was taken (carried down the chain), ns.
    pub t_sample_ns: u64,
    /// CLOCK_MONOTONIC time just before this sample was sent, ns.
    pub t_publish_ns: u64,
    /// [`RECORDED`] once the warm-up is over.
    pub flags: u64,
    /// Stand-in for the content (not touched by the chain).
    pub data: [f64; 6],
}

/// `ChainSample::flags` bit: the sample counts (it was taken after the warm-up).
pub const RECORDED: u64 = 1;

const _: () = assert!(core::mem::size_of::<ChainSample>() == 80);

/// The ensemble's own clock and timer (CLOCK_MONOTONIC; an absolute `clock_nanosleep`), so the
/// raw chain times its loop exactly as the services do.
pub use aerograsp_runtime::clock::monotonic_ns;
use aerograsp_runtime::clock::sleep_until_ns;

/// Pin, lock and schedule the calling process as `args` says; any refusal is an error.
fn apply_placement(args: &NodeArgs) -> Result<()> {
    if !args.cpus.is_empty() {
        // SAFETY: cpu_set_t is a plain bit array; all-zero is the empty set.
        let mut set: libc::cpu_set_t = unsafe { std::mem::zeroed() };
        for &cpu in &args.cpus {
            ensure!(
                cpu < libc::CPU_SETSIZE as usize,
                "CPU {cpu} is beyond CPU_SETSIZE"
            );
            // SAFETY: `cpu` is within the set's size (checked above).
            unsafe { libc::CPU_SET(cpu, &mut set) };
        }
        // SAFETY: a valid cpu_set_t of the size passed, for the calling thread.
        if unsafe { libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) } != 0
        {
            bail!(
                "sched_setaffinity to CPUs {:?} refused: {}",
                args.cpus,
                std::io::Error::last_os_error()
            );
        }
    }
    if args.lock_memory {
        // SAFETY: mlockall takes flags only.
        if unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) } != 0 {
            bail!(
                "mlockall(MCL_CURRENT | MCL_FUTURE) refused: {} (needs root, CAP_IPC_LOCK or a \
                 large enough memlock limit)",
                std::io::Error::last_os_error()
            );
        }
    }
    let (policy, priority) = match args.sched {
        ChainSched::Fifo => (libc::SCHED_FIFO, args.priority),
        ChainSched::Other => (libc::SCHED_OTHER, 0),
    };
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: a valid sched_param for the calling process.
    if unsafe { libc::sched_setscheduler(0, policy, &param) } != 0 {
        bail!(
            "{} priority {priority} refused: {} (SCHED_FIFO needs root, CAP_SYS_NICE or an \
             rtprio limit; under cgroup v1 also an RT runtime budget)",
            if policy == libc::SCHED_FIFO {
                "SCHED_FIFO"
            } else {
                "SCHED_OTHER"
            },
            std::io::Error::last_os_error()
        );
    }
    Ok(())
}

/// Lets a node notice that the process that started it is gone.
struct ParentWatch(u32);

impl ParentWatch {
    fn new() -> Self {
        Self(std::os::unix::process::parent_id())
    }

    fn orphaned_at_start(&self) -> bool {
        self.0 == 1
    }

    fn check(&self) -> Result<()> {
        if self.orphaned_at_start() || std::os::unix::process::parent_id() != self.0 {
            bail!(
                "the parent process (pid {}) is gone; the node stops",
                self.0
            );
        }
        Ok(())
    }
}

/// The iceoryx2 node and services of one chain process. Fields drop in declaration order: the
/// ports (held by the role's loop) go first, then these factories, then the node.
struct ChainNodeIox {
    node: Node<ipc::Service>,
    base: String,
}

impl ChainNodeIox {
    fn open(prefix: &str, role: ChainRole) -> Result<Self> {
        let base = format!("{prefix}/{CHAIN_SEGMENT}");
        let full = format!("{base}/{}", role.name());
        let name = NodeName::new(&full)
            .map_err(iox)
            .with_context(|| format!("invalid iceoryx2 node name {full:?}"))?;
        aerograsp_bus::root::prepare(prefix)
            .with_context(|| format!("preparing the iceoryx2 root of {prefix:?}"))?;
        let node = NodeBuilder::new()
            .name(&name)
            .config(&aerograsp_bus::iceoryx_config(prefix))
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(iox)
            .with_context(|| format!("creating iceoryx2 node {full:?}"))?;
        Ok(Self { node, base })
    }

    fn service_name(&self, topic: &str) -> Result<(String, ServiceName)> {
        let full = format!("{}/{topic}", self.base);
        let name = ServiceName::new(&full)
            .map_err(iox)
            .with_context(|| format!("invalid iceoryx2 service name {full:?}"))?;
        Ok((full, name))
    }

    /// Every process opens a topic with the same settings, so `open_or_create` never disagrees.
    fn pubsub(
        &self,
        topic: &str,
    ) -> Result<(String, PubSubFactory<ipc::Service, ChainSample, ()>)> {
        let (full, name) = self.service_name(topic)?;
        let f = self
            .node
            .service_builder(&name)
            .publish_subscribe::<ChainSample>()
            .max_publishers(1)
            .max_subscribers(1)
            .history_size(0)
            .subscriber_max_buffer_size(BUFFER)
            .enable_safe_overflow(true)
            .open_or_create()
            .map_err(iox)
            .with_context(|| format!("opening iceoryx2 publish/subscribe service {full:?}"))?;
        Ok((full, f))
    }

    fn event(&self, topic: &str) -> Result<(String, EventFactory<ipc::Service>)> {
        let (full, name) = self.service_name(topic)?;
        let f = self
            .node
            .service_builder(&name)
            .event()
            .max_notifiers(1)
            .max_listeners(1)
            .open_or_create()
            .map_err(iox)
            .with_context(|| format!("opening iceoryx2 event service {full:?}"))?;
        Ok((full, f))
    }

    fn publisher(&self, topic: &str) -> Result<Out> {
        let (name, service) = self.pubsub(topic)?;
        let publisher = service
            .publisher_builder()
            .create()
            .map_err(iox)
            .with_context(|| format!("creating a publisher on {name:?}"))?;
        Ok(Out {
            publisher,
            notifier: None,
            _service: service,
            _event: None,
            name,
        })
    }

    /// A publisher on `topic` and a notifier on `{topic}_wake`.
    fn publisher_with_wake(&self, topic: &str) -> Result<Out> {
        let mut out = self.publisher(topic)?;
        let (wake_name, event) = self.event(&format!("{topic}_wake"))?;
        out.notifier = Some(
            event
                .notifier_builder()
                .create()
                .map_err(iox)
                .with_context(|| format!("creating a notifier on {wake_name:?}"))?,
        );
        out._event = Some(event);
        Ok(out)
    }

    /// A subscriber on `topic` and a listener on `{topic}_wake`.
    fn subscriber_with_wake(&self, topic: &str) -> Result<In> {
        let (name, service) = self.pubsub(topic)?;
        let subscriber = service
            .subscriber_builder()
            .buffer_size(BUFFER)
            .create()
            .map_err(iox)
            .with_context(|| format!("creating a subscriber on {name:?}"))?;
        let (wake_name, event) = self.event(&format!("{topic}_wake"))?;
        let listener = event
            .listener_builder()
            .create()
            .map_err(iox)
            .with_context(|| format!("creating a listener on {wake_name:?}"))?;
        Ok(In {
            subscriber,
            listener,
            _service: service,
            _event: event,
            wake_name: format!("{name}_wake"),
            name,
        })
    }
}

/// An outgoing topic. Fields drop in order: ports, then services.
struct Out {
    publisher: Publisher<ipc::Service, ChainSample, ()>,
    notifier: Option<Notifier<ipc::Service>>,
    _service: PubSubFactory<ipc::Service, ChainSample, ()>,
    _event: Option<EventFactory<ipc::Service>>,
    name: String,
}

impl Out {
    /// Publish `value` with `t_publish_ns` set right before the send, then notify (if there is a
    /// wake service). Returns the publish time and how many subscribers got the sample.
    #[inline]
    fn send(&self, value: ChainSample) -> Result<(u64, usize)> {
        let mut sample = self
            .publisher
            .loan_uninit()
            .map_err(iox)
            .with_context(|| format!("loaning a sample on {:?}", self.name))?
            .write_payload(value);
        let t_publish = monotonic_ns();
        sample.payload_mut().t_publish_ns = t_publish;
        let delivered = sample
            .send()
            .map_err(iox)
            .with_context(|| format!("sending on {:?}", self.name))?;
        if let Some(n) = &self.notifier {
            n.notify()
                .map_err(iox)
                .with_context(|| format!("notifying on {:?}_wake", self.name))?;
        }
        Ok((t_publish, delivered))
    }
}

/// An incoming topic with its wake-up listener. Fields drop in order: ports, then services.
struct In {
    subscriber: Subscriber<ipc::Service, ChainSample, ()>,
    listener: Listener<ipc::Service>,
    _service: PubSubFactory<ipc::Service, ChainSample, ()>,
    _event: EventFactory<ipc::Service>,
    name: String,
    /// The event service's name, made once (errors name it; the wait must not allocate).
    wake_name: String,
}

impl In {
    /// Block in `ws` until the listener fires or `WAKE_SLICE` passes; drain the listener's
    /// events. Returns whether it fired.
    fn wait(&self, ws: &WaitSet<ipc::Service>) -> Result<bool> {
        wait_for_events(ws, &self.listener, WAKE_SLICE, &self.wake_name)
    }

    /// Take the next sample if there is one; `now` is read right after the receive.
    #[inline]
    fn receive(&self) -> Result<Option<(ChainSample, u64)>> {
        let sample = self
            .subscriber
            .receive()
            .map_err(iox)
            .with_context(|| format!("receiving on {:?}", self.name))?;
        Ok(sample.map(|s| {
            let now = monotonic_ns();
            (*s.payload(), now)
        }))
    }
}

fn print_line(text: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "{text}")
        .and_then(|()| out.flush())
        .context("writing to the parent process")
}

/// The body of one node process (see the module documentation): apply the placement, open the
/// ports, say `ready`, run the role's loop until the stop sample, print the report as one JSON
/// line on stdout, then keep the ports until stdin is closed (by the parent, or by its death).
pub fn node_main(args: NodeArgs) -> Result<()> {
    let role = args.role;
    node_body(&args).with_context(|| format!("raw chain {} node", role.name()))
}

fn node_body(args: &NodeArgs) -> Result<()> {
    // Before anything that can block: a node whose parent died while it set up must not wait
    // forever holding its ports (the kernel signals it; the watch covers a death before prctl).
    let parent = ParentWatch::new();
    // SAFETY: prctl with PR_SET_PDEATHSIG takes a signal number.
    unsafe {
        libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
    }
    parent.check()?;
    aerograsp_bus::validate_prefix(&args.prefix)
        .with_context(|| format!("prefix {:?}", args.prefix))?;
    apply_placement(args)?;
    let iox_node = ChainNodeIox::open(&args.prefix, args.role)?;
    // Each arm's ports live until its loop returned, i.e. until after `finish`.
    let _report = match args.role {
        ChainRole::Plant => {
            let imu = iox_node.publisher_with_wake("imu")?;
            print_line(READY)?;
            plant_loop(args, &imu, &parent)?
        }
        ChainRole::Estimator => {
            let imu = iox_node.subscriber_with_wake("imu")?;
            let vehicle_state = iox_node.publisher_with_wake("vehicle_state")?;
            let ws = waitset()?;
            let _guard = ws
                .attach_notification(&imu.listener)
                .map_err(iox)
                .context("attaching the imu_wake listener to the WaitSet")?;
            print_line(READY)?;
            estimator_loop(&ws, &imu, &vehicle_state, &parent)?
        }
        ChainRole::Attitude => {
            let vehicle_state = iox_node.subscriber_with_wake("vehicle_state")?;
            let rotor_command = iox_node.publisher("rotor_command")?;
            let ws = waitset()?;
            let _guard = ws
                .attach_notification(&vehicle_state.listener)
                .map_err(iox)
                .context("attaching the vehicle_state_wake listener to the WaitSet")?;
            print_line(READY)?;
            attitude_loop(&ws, &vehicle_state, &rotor_command, &parent)?
        }
    };
    drop(iox_node);
    Ok(())
}

/// Print the report, then wait until the parent closes stdin (or dies).
fn finish(report: &NodeReport) -> Result<()> {
    print_line(&serde_json::to_string(report).context("serialising the node report")?)?;
    let mut sink = Vec::new();
    let _ = std::io::stdin().lock().read_to_end(&mut sink);
    Ok(())
}

fn plant_loop(args: &NodeArgs, imu: &Out, parent: &ParentWatch) -> Result<NodeReport> {
    ensure!(
        args.tick_hz.is_finite() && args.tick_hz >= 1.0,
        "tick rate {} Hz",
        args.tick_hz
    );
    ensure!(args.imu_every >= 1, "imu_every must be at least 1");
    let period_ns = (1e9 / args.tick_hz).round().max(1.0) as u64;
    let ticks = (args.duration_s * args.tick_hz).round().max(1.0) as u64;
    let warmup_ticks = (args.warmup_s * args.tick_hz).round().max(0.0) as u64;
    let imu_every = u64::from(args.imu_every);
    let mut wake = new_histogram();
    let mut exec = new_histogram();
    let mut published: u64 = 0;
    let mut sample = ChainSample::default();

    // The first deadline one period from now; the loop's duration counts from here.
    let mut deadline = monotonic_ns() + period_ns;
    for tick in 0..ticks {
        sleep_until_ns(deadline);
        let woke = monotonic_ns();
        let recorded = tick >= warmup_ticks;
        if recorded {
            wake.saturating_record(woke.saturating_sub(deadline));
        }
        if tick % imu_every == 0 {
            sample.seq = tick / imu_every;
            // The deadline, as plant-sim stamps its IMU samples (the cycle's scheduled start):
            // both end-to-end figures then include the plant's own wake-up.
            sample.t_sample_ns = deadline;
            sample.flags = if recorded { RECORDED } else { 0 };
            let (_, delivered) = imu.send(sample)?;
            if delivered == 0 {
                bail!(
                    "imu sample {} reached no subscriber: the estimator is gone",
                    sample.seq
                );
            }
            if recorded {
                exec.saturating_record(monotonic_ns().saturating_sub(woke));
                published += 1;
            }
        }
        if tick % 128 == 0 {
            parent.check()?;
        }
        deadline += period_ns;
    }
    let stop = ChainSample {
        seq: STOP_SEQ,
        t_sample_ns: monotonic_ns(),
        ..ChainSample::default()
    };
    let (_, delivered) = imu.send(stop)?;
    ensure!(
        delivered > 0,
        "the stop sample reached no subscriber: the estimator is gone"
    );
    let report = NodeReport {
        role: ChainRole::Plant,
        count: published,
        latencies: vec![
            ("wake".into(), LatencyUs::from_histogram_ns(&wake)),
            ("exec".into(), LatencyUs::from_histogram_ns(&exec)),
        ],
    };
    finish(&report)?;
    Ok(report)
}

fn estimator_loop(
    ws: &WaitSet<ipc::Service>,
    imu: &In,
    vehicle_state: &Out,
    parent: &ParentWatch,
) -> Result<NodeReport> {
    let mut hop = new_histogram();
    let mut exec = new_histogram();
    let mut received: u64 = 0;
    'run: loop {
        if !imu.wait(ws)? {
            parent.check()?;
        }
        let mut cycle_start = monotonic_ns();
        while let Some((s, now)) = imu.receive()? {
            if s.seq == STOP_SEQ {
                let (_, delivered) = vehicle_state.send(s)?;
                ensure!(
                    delivered > 0,
                    "the stop sample reached no subscriber: the attitude node is gone"
                );
                break 'run;
            }
            if s.flags & RECORDED != 0 {
                hop.saturating_record(now.saturating_sub(s.t_publish_ns));
                received += 1;
            }
            // The empty cycle: carry the IMU sample time on, with our own publish time.
            let out = ChainSample {
                seq: s.seq,
                t_sample_ns: s.t_sample_ns,
                t_publish_ns: 0,
                flags: s.flags,
                data: s.data,
            };
            let (_, delivered) = vehicle_state.send(out)?;
            let done = monotonic_ns();
            if s.flags & RECORDED != 0 {
                exec.saturating_record(done.saturating_sub(cycle_start));
            }
            cycle_start = done;
            if delivered == 0 {
                bail!(
                    "vehicle_state {} reached no subscriber: the attitude node is gone",
                    s.seq
                );
            }
        }
    }
    let report = NodeReport {
        role: ChainRole::Estimator,
        count: received,
        latencies: vec![
            ("imu".into(), LatencyUs::from_histogram_ns(&hop)),
            ("exec".into(), LatencyUs::from_histogram_ns(&exec)),
        ],
    };
    finish(&report)?;
    Ok(report)
}

fn attitude_loop(
    ws: &WaitSet<ipc::Service>,
    vehicle_state: &In,
    rotor_command: &Out,
    parent: &ParentWatch,
) -> Result<NodeReport> {
    let mut hop = new_histogram();
    let mut end_to_end = new_histogram();
    let mut exec = new_histogram();
    let mut received: u64 = 0;
    'run: loop {
        if !vehicle_state.wait(ws)? {
            parent.check()?;
        }
        let mut cycle_start = monotonic_ns();
        while let Some((s, now)) = vehicle_state.receive()? {
            if s.seq == STOP_SEQ {
                break 'run;
            }
            // The empty cycle ends with a real rotor command, published on
            // `{prefix}/raw-chain/rotor_command` to no subscriber (as the ensemble's attitude
            // controller publishes to the plant); its `t_publish_ns`, read right before the
            // send, is the end of the end-to-end span.
            let (t_publish, _delivered_to_nobody) = rotor_command.send(ChainSample {
                seq: s.seq,
                t_sample_ns: s.t_sample_ns,
                t_publish_ns: 0,
                flags: s.flags,
                data: s.data,
            })?;
            let done = monotonic_ns();
            if s.flags & RECORDED != 0 {
                hop.saturating_record(now.saturating_sub(s.t_publish_ns));
                end_to_end.saturating_record(t_publish.saturating_sub(s.t_sample_ns));
                exec.saturating_record(done.saturating_sub(cycle_start));
                received += 1;
            }
            cycle_start = done;
        }
    }
    let report = NodeReport {
        role: ChainRole::Attitude,
        count: received,
        latencies: vec![
            ("vehicle_state".into(), LatencyUs::from_histogram_ns(&hop)),
            (
                "end_to_end".into(),
                LatencyUs::from_histogram_ns(&end_to_end),
            ),
            ("exec".into(), LatencyUs::from_histogram_ns(&exec)),
        ],
    };
    finish(&report)?;
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lat(base: f64, count: u64) -> LatencyUs {
        LatencyUs {
            p50: base,
            p90: base * 1.5,
            p99: base * 2.0,
            p999: base * 3.0,
            max: base * 4.0,
            mean: base * 1.1,
            count,
        }
    }

    #[test]
    fn report_json_shape() {
        let cfg = ChainConfig {
            sched: ChainSched::Fifo,
            prefix: "t".into(),
            ..ChainConfig::default()
        };
        cfg.validate().unwrap();
        let plant = NodeReport {
            role: ChainRole::Plant,
            count: 4750,
            latencies: vec![
                ("wake".into(), lat(50.0, 9500)),
                ("exec".into(), lat(3.0, 4750)),
            ],
        };
        let est = NodeReport {
            role: ChainRole::Estimator,
            count: 4750,
            latencies: vec![
                ("imu".into(), lat(10.0, 4750)),
                ("exec".into(), lat(4.0, 4750)),
            ],
        };
        let att = NodeReport {
            role: ChainRole::Attitude,
            count: 4750,
            latencies: vec![
                ("vehicle_state".into(), lat(8.0, 4750)),
                ("end_to_end".into(), lat(20.0, 4750)),
                ("exec".into(), lat(5.0, 4750)),
            ],
        };
        let cleanup = Cleanup {
            leftover_services: vec![],
            leftover_nodes: vec![],
            dead_nodes_cleaned: 0,
            clean: true,
        };
        let r = assemble(&cfg, &plant, &est, &att, cleanup).unwrap();
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["transport"], "iceoryx2-wait");
        assert_eq!(v["sched"], "fifo");
        assert_eq!(v["imu_rate_hz"], 500.0);
        assert_eq!(v["duration_s"], 10.0);
        assert_eq!(v["tick_hz"], 1000.0);
        assert_eq!(v["placement"]["plant"]["cpus"], serde_json::json!([0]));
        assert_eq!(v["placement"]["plant"]["priority"], 90);
        assert_eq!(v["placement"]["attitude"]["priority"], 80);
        assert_eq!(v["published"], 4750);
        assert_eq!(v["received"]["estimator"], 4750);
        assert_eq!(v["received"]["attitude"], 4750);
        let hops = v["hops"].as_array().unwrap();
        assert_eq!(hops.len(), 2);
        assert_eq!(hops[0]["topic"], "imu");
        assert_eq!(hops[0]["from"], "plant");
        assert_eq!(hops[0]["to"], "estimator");
        assert_eq!(hops[1]["topic"], "vehicle_state");
        for l in [
            &hops[0]["latency_us"],
            &hops[1]["latency_us"],
            &v["end_to_end_us"],
            &v["wake_latency_us"]["plant"],
            &v["exec_us"]["plant"],
            &v["exec_us"]["estimator"],
            &v["exec_us"]["attitude"],
        ] {
            for k in ["p50", "p90", "p99", "p999", "max", "mean", "count"] {
                assert!(l[k].is_number(), "{k} missing in {l}");
            }
        }
        assert_eq!(v["end_to_end_us"]["p50"], 20.0);
        assert_eq!(v["exec_us"]["plant"]["p50"], 3.0);
        assert_eq!(v["exec_us"]["estimator"]["p50"], 4.0);
        assert_eq!(v["exec_us"]["attitude"]["p50"], 5.0);
        let back: ChainReport = serde_json::from_value(v).unwrap();
        assert_eq!(back, r);
        assert!(r.table().contains("hop imu (plant → estimator)"));
        assert!(r
            .table()
            .contains("attitude cycle (wake → rotor_command sent)"));

        let other = ChainConfig {
            prefix: "t".into(),
            ..ChainConfig::default()
        };
        let r = assemble(&other, &plant, &est, &att, r.cleanup.clone()).unwrap();
        let v = serde_json::to_value(&r).unwrap();
        assert_eq!(v["sched"], "other");
        assert!(v["placement"]["estimator"]["priority"].is_null());
    }

    #[test]
    fn node_flags_round_trip() {
        #[derive(clap::Parser)]
        struct P {
            #[command(flatten)]
            node: NodeArgs,
        }
        let cfg = ChainConfig {
            sched: ChainSched::Fifo,
            lock_memory: true,
            prefix: "x-1".into(),
            duration_s: 1.25,
            ..ChainConfig::default()
        };
        let args = NodeArgs::of(&cfg, ChainRole::Estimator);
        let mut argv = vec!["node".to_string()];
        argv.extend(args.to_flags());
        let parsed = <P as clap::Parser>::try_parse_from(argv).unwrap().node;
        assert_eq!(parsed, args);
        assert_eq!(parsed.cpus, [1]);
        assert_eq!(parsed.priority, 85);
    }

    #[test]
    fn config_validation() {
        let ok = ChainConfig {
            prefix: "p".into(),
            ..ChainConfig::default()
        };
        ok.validate().unwrap();
        for bad in [
            ChainConfig {
                warmup_s: 20.0,
                ..ok.clone()
            },
            ChainConfig {
                imu_every: 0,
                ..ok.clone()
            },
            ChainConfig {
                prefix: "a/b".into(),
                ..ok.clone()
            },
            ChainConfig {
                sched: ChainSched::Fifo,
                plant: ChainNode {
                    cpus: vec![0],
                    priority: 0,
                },
                ..ok.clone()
            },
        ] {
            assert!(bad.validate().is_err(), "{bad:?}");
        }
    }
}
