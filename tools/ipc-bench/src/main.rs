//! `ipc-bench`: round-trip times of one fixed-layout sample over iceoryx2, a Unix socket and a
//! crossbeam channel, written as JSON on stdout (see README.md).
//!
//! The benchmark process sends a sample, an echo process (this binary re-executed with the
//! hidden `echo` subcommand) or, for crossbeam, an echo thread returns it, and the benchmark
//! records the round trip. All iceoryx2 services live under `ipc-bench-<pid>/`, and the run
//! ends by checking that none of them is left.
//!
//! `--chain` instead runs the raw iceoryx2 three-process chain baseline of the library module
//! [`ipc_bench::chain`] (plant → estimator → attitude, placed and scheduled like the ensemble);
//! its nodes are this binary re-executed with the hidden `chain-node` subcommand.

mod bench;
mod channel;
mod echo;
mod iox;
mod payload;
mod report;
mod uds;

use std::ffi::CStr;
use std::time::{Duration, Instant};

use aerograsp_samples::ImuSample;
use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use hdrhistogram::Histogram;
use serde_json::json;

use ipc_bench::baton::{self, BatonNodeArgs};
use ipc_bench::chain::{self, ChainConfig, ChainNode, ChainSched, NodeArgs};

use crate::payload::{BenchPayload, Payload4k};
use crate::report::Summary;

#[derive(Debug, Parser)]
#[command(
    name = "ipc-bench",
    about = "Round-trip times of one fixed-layout sample over iceoryx2 (polling and wake-up), \
             a Unix domain socket and a crossbeam channel; JSON on stdout, a table on stderr. \
             With --chain: hop latencies of a raw iceoryx2 plant → estimator → attitude chain \
             of three processes instead",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    bench: BenchArgs,
    #[command(flatten)]
    chain: ChainArgs,
    #[command(flatten)]
    baton: BatonArgs,
}

/// The `--baton` mode: the raw lockstep hand-off ring.
#[derive(Debug, Args)]
struct BatonArgs {
    /// Instead of the round trips, run the raw lockstep baton ring: this process and
    /// --baton-processes others hand the lockstep baton (aerograsp_runtime::baton, futex words
    /// in a shared file) round a ring with empty cycles, --baton-ticks times, all on one CPU
    /// under SCHED_BATCH as the supervisor places a lockstep chain. Reports the tick's wall time
    /// and the cost of one hand-off as JSON on stdout: the floor under a lockstep tick.
    #[arg(long, conflicts_with_all = ["iterations", "warmup", "transports", "payloads", "chain"])]
    baton: bool,
    /// Baton: followers in the ring (the default ensemble's busy tick wakes 4: estimator,
    /// wind-observer, attitude-ctl and its standby).
    #[arg(long, requires = "baton", default_value_t = 4,
          value_parser = clap::value_parser!(u64).range(1..=64))]
    baton_processes: u64,
    /// Baton: ticks recorded (after 1000 not recorded).
    #[arg(long, requires = "baton", default_value_t = 20_000,
          value_parser = clap::value_parser!(u64).range(1..=100_000_000))]
    baton_ticks: u64,
    /// Baton: the CPU of every process of the ring (`any`: not pinned).
    #[arg(long, requires = "baton", default_value = "0", value_parser = parse_ring_cpu)]
    baton_cpu: RingCpu,
    /// Baton: scheduling class of the ring.
    #[arg(long, requires = "baton", value_enum, default_value = "batch")]
    baton_sched: baton::RingSched,
    /// Baton: how long the master's timed wait on the ring lasts before it looks again, in ms
    /// (default: the ensemble's lockstep clock master's). A wait due before the kernel's next
    /// tick reprograms the timer device when armed and when cancelled: compare 2 with 20.
    #[arg(long, requires = "baton",
          value_parser = clap::value_parser!(u64).range(1..=10_000))]
    baton_master_poll_ms: Option<u64>,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct RingCpu(Option<usize>);

fn parse_ring_cpu(s: &str) -> Result<RingCpu, String> {
    match s.trim() {
        "any" => Ok(RingCpu(None)),
        t => t
            .parse()
            .map(|c| RingCpu(Some(c)))
            .map_err(|e| format!("{s:?} is neither a CPU number nor `any`: {e}")),
    }
}

/// The `--chain` mode: the raw iceoryx2 baseline of the ensemble's sensing-to-actuation chain.
#[derive(Debug, Args)]
struct ChainArgs {
    /// Instead of the round trips, run the raw iceoryx2 3-process chain baseline: plant (timed,
    /// publishes imu every --imu-every-th tick) → estimator → attitude, each woken by an event,
    /// with empty cycles. Reports per-hop latency (consumer's receive time − publish time),
    /// end-to-end latency (rotor command publish − imu sample time) and the plant's timer
    /// lateness, as JSON on stdout and a table on stderr. The flags below apply to it only.
    #[arg(long, conflicts_with_all = ["iterations", "warmup", "transports", "payloads"])]
    chain: bool,
    /// Chain: seconds of the plant's timed loop, warm-up included.
    #[arg(long, requires = "chain", default_value_t = 10.0, value_parser = parse_seconds)]
    duration: f64,
    /// Chain: seconds at the start of the loop that are not recorded.
    #[arg(long, requires = "chain", default_value_t = 0.5, value_parser = parse_seconds)]
    warmup_s: f64,
    /// Chain: scheduling of the three processes (fifo: SCHED_FIFO at --priorities; needs root
    /// or CAP_SYS_NICE).
    #[arg(long, requires = "chain", value_enum, default_value = "other")]
    sched: ChainSched,
    /// Chain: CPU of plant, estimator, attitude (`any`: not pinned; `any` alone: none pinned).
    #[arg(long, requires = "chain", default_value = "0,1,1", value_parser = parse_cpus)]
    cpus: Cpus,
    /// Chain: SCHED_FIFO priorities of plant, estimator, attitude (used with --sched fifo).
    #[arg(long, requires = "chain", default_value = "90,85,80", value_parser = parse_priorities)]
    priorities: Priorities,
    /// Chain: mlockall(MCL_CURRENT | MCL_FUTURE) in every process.
    #[arg(long, requires = "chain")]
    lock_memory: bool,
    /// Chain: hold /dev/cpu_dma_latency at this many µs while it runs (0: idle CPUs poll), as
    /// an ensemble's `realtime.cpu_dma_latency_us` does; needs root. Default: the machine's own
    /// idle policy.
    #[arg(long, requires = "chain",
          value_parser = clap::value_parser!(u32).range(0..=1_000_000))]
    cpu_dma_latency_us: Option<u32>,
    /// Chain: rate of the plant's timed loop, Hz.
    #[arg(long, requires = "chain", default_value_t = 1000.0, value_parser = parse_hz)]
    tick_hz: f64,
    /// Chain: the plant publishes an imu sample every N-th tick.
    #[arg(long, requires = "chain", default_value_t = 2,
          value_parser = clap::value_parser!(u32).range(1..=1_000_000))]
    imu_every: u32,
    /// Chain: iceoryx2 service prefix (default `ipc-bench-<pid>`); services are
    /// `<prefix>/raw-chain/…`.
    #[arg(long, requires = "chain")]
    prefix: Option<String>,
}

/// CPUs of plant, estimator and attitude; an empty list is "not pinned".
#[derive(Debug, Clone, PartialEq, Eq)]
struct Cpus([Vec<usize>; 3]);

/// SCHED_FIFO priorities of plant, estimator and attitude.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct Priorities([i32; 3]);

fn parse_seconds(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|e| format!("{s:?} is not a number of seconds: {e}"))?;
    if v.is_finite() && (0.0..=86_400.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{s}: must be between 0 and 86400 seconds"))
    }
}

fn parse_hz(s: &str) -> Result<f64, String> {
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|e| format!("{s:?} is not a rate in Hz: {e}"))?;
    if v.is_finite() && (1.0..=100_000.0).contains(&v) {
        Ok(v)
    } else {
        Err(format!("{s}: must be between 1 and 100000 Hz"))
    }
}

fn parse_cpus(s: &str) -> Result<Cpus, String> {
    let s = s.trim();
    if s == "any" {
        return Ok(Cpus([vec![], vec![], vec![]]));
    }
    let parts: Vec<&str> = s.split(',').map(str::trim).collect();
    let [p, e, a] = parts[..] else {
        return Err(format!(
            "{s:?}: give three CPUs, of plant, estimator and attitude (e.g. 0,1,1), or `any`"
        ));
    };
    let one = |c: &str| -> Result<Vec<usize>, String> {
        if c == "any" {
            return Ok(vec![]);
        }
        let n: usize = c
            .parse()
            .map_err(|e| format!("{c:?} is not a CPU number: {e}"))?;
        if n >= libc::CPU_SETSIZE as usize {
            return Err(format!("CPU {n} is beyond CPU_SETSIZE"));
        }
        Ok(vec![n])
    };
    Ok(Cpus([one(p)?, one(e)?, one(a)?]))
}

fn parse_priorities(s: &str) -> Result<Priorities, String> {
    let parts: Vec<&str> = s.trim().split(',').map(str::trim).collect();
    let [p, e, a] = parts[..] else {
        return Err(format!(
            "{s:?}: give three priorities, of plant, estimator and attitude (e.g. 90,85,80)"
        ));
    };
    let one = |c: &str| -> Result<i32, String> {
        let n: i32 = c
            .parse()
            .map_err(|e| format!("{c:?} is not a priority: {e}"))?;
        if (1..=99).contains(&n) {
            Ok(n)
        } else {
            Err(format!("priority {n}: SCHED_FIFO priorities are 1–99"))
        }
    };
    Ok(Priorities([one(p)?, one(e)?, one(a)?]))
}

#[derive(Debug, Args)]
struct BenchArgs {
    /// Round trips recorded per transport and payload.
    #[arg(long, default_value_t = 20_000, value_parser = clap::value_parser!(u64).range(1..=1_000_000_000))]
    iterations: u64,
    /// Round trips done first and not recorded (page faults, caches, connection set-up).
    #[arg(long, default_value_t = 1_000, value_parser = clap::value_parser!(u64).range(0..=1_000_000_000))]
    warmup: u64,
    /// Transports to measure, comma-separated, in this order.
    #[arg(
        long,
        value_enum,
        value_delimiter = ',',
        default_value = "iceoryx2-poll,iceoryx2-wait,uds,crossbeam"
    )]
    transports: Vec<Transport>,
    /// Payload sizes in bytes, comma-separated: 80 (`ImuSample`) and/or 4096 (4 KiB sample).
    #[arg(long, value_delimiter = ',', default_value = "80,4096", value_parser = parse_payload)]
    payloads: Vec<usize>,
    /// Write the report as JSON on stdout. This is also the default; the flag is accepted so
    /// scripts can say so explicitly.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Internal: the echo side of a process transport, started by the benchmark itself.
    #[command(hide = true)]
    Echo(EchoArgs),
    /// Internal: one process of the `--chain` baseline, started by the chain run itself.
    #[command(hide = true)]
    ChainNode(NodeArgs),
    /// Internal: one process of the `--baton` ring, started by the ring run itself.
    #[command(hide = true)]
    BatonNode(BatonNodeArgs),
}

#[derive(Debug, Args)]
struct EchoArgs {
    #[arg(long, value_enum)]
    transport: Transport,
    #[arg(long, value_parser = parse_payload)]
    payload_bytes: usize,
    /// Prefix of the iceoryx2 services and of the socket name (`ipc-bench-<benchmark pid>`).
    #[arg(long)]
    prefix: String,
}

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
enum Transport {
    #[value(name = "iceoryx2-poll")]
    IceoryxPoll,
    #[value(name = "iceoryx2-wait")]
    IceoryxWait,
    #[value(name = "uds")]
    Uds,
    #[value(name = "crossbeam")]
    Crossbeam,
}

impl Transport {
    fn name(self) -> &'static str {
        match self {
            Transport::IceoryxPoll => report::IOX_POLL,
            Transport::IceoryxWait => report::IOX_WAIT,
            Transport::Uds => report::UDS,
            Transport::Crossbeam => report::CROSSBEAM,
        }
    }

    fn between(self) -> &'static str {
        match self {
            Transport::Crossbeam => "threads",
            _ => "processes",
        }
    }
}

const PAYLOAD_SIZES: [usize; 2] = [ImuSample::BYTES, Payload4k::BYTES];

fn parse_payload(s: &str) -> Result<usize, String> {
    let n: usize = s
        .trim()
        .parse()
        .map_err(|e| format!("{s:?} is not a byte count: {e}"))?;
    if PAYLOAD_SIZES.contains(&n) {
        Ok(n)
    } else {
        Err(format!(
            "no sample of {n} bytes; use {} (ImuSample) or {} (4 KiB sample)",
            PAYLOAD_SIZES[0], PAYLOAD_SIZES[1]
        ))
    }
}

/// Keep the first occurrence of each item, in order.
fn dedup_in_order<T: PartialEq + Copy>(items: &[T]) -> Vec<T> {
    let mut out = Vec::with_capacity(items.len());
    for &item in items {
        if !out.contains(&item) {
            out.push(item);
        }
    }
    out
}

fn main() -> Result<()> {
    // Levels from RUST_LOG, iceoryx2's messages included (its console logger is off).
    aerograsp_runtime::log::init();
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Echo(args)) => echo(&args),
        Some(Command::ChainNode(args)) => chain::node_main(args),
        Some(Command::BatonNode(args)) => baton::node_main(args),
        None if cli.chain.chain => run_chain(&cli.chain),
        None if cli.baton.baton => run_baton(&cli.baton),
        None => run(&cli.bench),
    }
}

fn run_baton(args: &BatonArgs) -> Result<()> {
    let exe = std::env::current_exe().context("finding this executable")?;
    let cfg = baton::RingConfig {
        processes: args.baton_processes as usize,
        ticks: args.baton_ticks,
        warmup_ticks: 1000,
        cpu: args.baton_cpu.0,
        sched: args.baton_sched,
        master_poll: args
            .baton_master_poll_ms
            .map(Duration::from_millis)
            .unwrap_or(aerograsp_runtime::baton::MEMBER_POLL),
    };
    let report = baton::run(&cfg, &exe)?;
    eprintln!(
        "baton ring: {} processes on CPU {}, {}: tick p50 {:.1} us, p99 {:.1} us; one hand-off {:.2} us (p50 / {})",
        report["processes"],
        args.baton_cpu.0.map(|c| c.to_string()).unwrap_or("any".into()),
        cfg.sched.as_str(),
        report["tick_us"]["p50"].as_f64().unwrap_or(0.0),
        report["tick_us"]["p99"].as_f64().unwrap_or(0.0),
        report["hand_off_us"]["p50"].as_f64().unwrap_or(0.0),
        report["hand_offs_per_tick"],
    );
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}

fn echo(args: &EchoArgs) -> Result<()> {
    aerograsp_bus::validate_prefix(&args.prefix)
        .with_context(|| format!("echo prefix {:?}", args.prefix))?;
    match args.payload_bytes {
        n if n == ImuSample::BYTES => echo_typed::<ImuSample>(args),
        n if n == Payload4k::BYTES => echo_typed::<Payload4k>(args),
        n => bail!("no sample of {n} bytes"),
    }
    .with_context(|| {
        format!(
            "ipc-bench echo ({}, {} B, prefix {})",
            args.transport.name(),
            args.payload_bytes,
            args.prefix
        )
    })
}

fn echo_typed<P: BenchPayload>(args: &EchoArgs) -> Result<()> {
    match args.transport {
        Transport::IceoryxPoll => iox::serve::<P>(&args.prefix, iox::Mode::Poll),
        Transport::IceoryxWait => iox::serve::<P>(&args.prefix, iox::Mode::Wait),
        Transport::Uds => uds::serve::<P>(&args.prefix),
        Transport::Crossbeam => bail!("crossbeam runs between two threads; it has no echo process"),
    }
}

fn measure_one(
    transport: Transport,
    payload_bytes: usize,
    args: &BenchArgs,
    prefix: &str,
) -> Result<Histogram<u64>> {
    match payload_bytes {
        n if n == ImuSample::BYTES => measure_typed::<ImuSample>(transport, args, prefix),
        n if n == Payload4k::BYTES => measure_typed::<Payload4k>(transport, args, prefix),
        n => bail!("no sample of {n} bytes"),
    }
}

fn measure_typed<P: BenchPayload>(
    transport: Transport,
    args: &BenchArgs,
    prefix: &str,
) -> Result<Histogram<u64>> {
    let (w, n) = (args.warmup, args.iterations);
    match transport {
        Transport::IceoryxPoll => iox::bench::<P>(prefix, iox::Mode::Poll, w, n),
        Transport::IceoryxWait => iox::bench::<P>(prefix, iox::Mode::Wait, w, n),
        Transport::Uds => uds::bench::<P>(prefix, w, n),
        Transport::Crossbeam => channel::bench::<P>(w, n),
    }
}

fn run(args: &BenchArgs) -> Result<()> {
    let started = Instant::now();
    let prefix = format!("ipc-bench-{}", std::process::id());
    aerograsp_bus::validate_prefix(&prefix)
        .with_context(|| format!("service prefix {prefix:?}"))?;
    let transports = dedup_in_order(&args.transports);
    let payloads = dedup_in_order(&args.payloads);
    let machine = machine_info();

    let mut summaries = Vec::new();
    let mut failure = None;
    'outer: for &transport in &transports {
        for &payload_bytes in &payloads {
            eprintln!(
                "ipc-bench: {:<13} {:>4} B between {}: {} warm-up + {} round trips …",
                transport.name(),
                payload_bytes,
                transport.between(),
                args.warmup,
                args.iterations
            );
            let t0 = Instant::now();
            match measure_one(transport, payload_bytes, args, &prefix)
                .with_context(|| format!("measuring {} with {payload_bytes} B", transport.name()))
            {
                Ok(hist) => {
                    let s = Summary::from_histogram(transport.name(), payload_bytes, &hist);
                    eprintln!(
                        "ipc-bench: {:<13} {:>4} B: p50 {:.2} µs, p99 {:.2} µs, max {:.2} µs ({:.1} s)",
                        transport.name(),
                        payload_bytes,
                        s.p50_ns as f64 / 1000.0,
                        s.p99_ns as f64 / 1000.0,
                        s.max_ns as f64 / 1000.0,
                        t0.elapsed().as_secs_f64()
                    );
                    summaries.push(s);
                }
                Err(e) => {
                    failure = Some(e);
                    break 'outer;
                }
            }
        }
    }

    // Whatever happened, leave no shared memory behind: clean what a killed echo left, then check.
    let dead_cleaned = aerograsp_bus::cleanup_dead_nodes(&prefix)
        .with_context(|| format!("cleaning up dead iceoryx2 nodes of {prefix}"))?;
    let leftover_services = aerograsp_bus::ensemble_services(&prefix)
        .with_context(|| format!("listing iceoryx2 services of {prefix}"))?;
    let leftover_nodes: Vec<String> = aerograsp_bus::ensemble_nodes(&prefix)
        .with_context(|| format!("listing iceoryx2 nodes of {prefix}"))?
        .into_iter()
        .map(|(name, _alive)| name)
        .collect();
    let clean = leftover_services.is_empty() && leftover_nodes.is_empty();
    if clean {
        // The ensemble's root directory and its global segment go too.
        let _ = aerograsp_bus::root::remove_ensemble_files(&prefix);
    }
    eprintln!(
        "ipc-bench: shared memory {}: {} iceoryx2 services and {} nodes under {prefix}/ remain",
        if clean { "clean" } else { "NOT clean" },
        leftover_services.len(),
        leftover_nodes.len()
    );
    if let Some(e) = failure {
        return Err(e);
    }

    let run_info = json!({
        "iterations": args.iterations,
        "warmup": args.warmup,
        "unit": "microseconds per round trip (send, echo, receive), CLOCK_MONOTONIC",
        "elapsed_s": (started.elapsed().as_secs_f64() * 10.0).round() / 10.0,
        "machine": machine,
        "cleanup": {
            "prefix": prefix,
            "leftover_services": leftover_services,
            "leftover_nodes": leftover_nodes,
            "dead_nodes_cleaned": dead_cleaned,
            "clean": clean,
        },
    });
    let report = report::assemble(&summaries, run_info);
    println!(
        "{}",
        serde_json::to_string_pretty(&report).context("serialising the report")?
    );
    eprint!("{}", report::table(&summaries));
    if !clean {
        bail!("iceoryx2 resources under {prefix}/ were left behind (see run.cleanup)");
    }
    Ok(())
}

/// `--chain`: run the three chain processes, print the report and the table.
fn run_chain(args: &ChainArgs) -> Result<()> {
    let prefix = args
        .prefix
        .clone()
        .unwrap_or_else(|| format!("ipc-bench-{}", std::process::id()));
    let [p_cpus, e_cpus, a_cpus] = args.cpus.0.clone();
    let [p_prio, e_prio, a_prio] = args.priorities.0;
    let cfg = ChainConfig {
        duration_s: args.duration,
        tick_hz: args.tick_hz,
        imu_every: args.imu_every,
        sched: args.sched,
        lock_memory: args.lock_memory,
        cpu_dma_latency_us: args.cpu_dma_latency_us,
        plant: ChainNode {
            cpus: p_cpus,
            priority: p_prio,
        },
        estimator: ChainNode {
            cpus: e_cpus,
            priority: e_prio,
        },
        attitude: ChainNode {
            cpus: a_cpus,
            priority: a_prio,
        },
        prefix: prefix.clone(),
        warmup_s: args.warmup_s,
    };
    let exe = std::env::current_exe().context("locating the ipc-bench binary to re-execute")?;
    eprintln!(
        "ipc-bench: raw iceoryx2 chain plant → estimator → attitude, sched {}, {} s …",
        cfg.sched.name(),
        cfg.duration_s
    );
    let result = chain::run(&exe, &["chain-node"], &cfg);
    // Nothing else of this prefix left (the usual case: the prefix is ours): its root goes too.
    let unused = aerograsp_bus::ensemble_services(&prefix).is_ok_and(|s| s.is_empty())
        && aerograsp_bus::ensemble_nodes(&prefix).is_ok_and(|n| n.is_empty());
    if unused {
        let _ = aerograsp_bus::root::remove_ensemble_files(&prefix);
    }
    let report = result?;
    println!(
        "{}",
        serde_json::to_string_pretty(&report).context("serialising the chain report")?
    );
    eprint!("{}", report.table());
    Ok(())
}

/// Facts about the machine that explain the numbers: cores, kernel, CPU and load at the start.
fn machine_info() -> serde_json::Value {
    let nproc = std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(0);
    let (kernel, arch) = uname().unwrap_or_default();
    let cpu_model = std::fs::read_to_string("/proc/cpuinfo")
        .ok()
        .and_then(|s| {
            s.lines()
                .find(|l| l.starts_with("model name"))
                .and_then(|l| l.split_once(':'))
                .map(|(_, v)| v.trim().to_string())
        })
        .unwrap_or_default();
    let loadavg_1m = std::fs::read_to_string("/proc/loadavg").ok().and_then(|s| {
        s.split_whitespace()
            .next()
            .and_then(|v| v.parse::<f64>().ok())
    });
    json!({
        "nproc": nproc,
        "kernel": kernel,
        "arch": arch,
        "cpu_model": cpu_model,
        "loadavg_1m_at_start": loadavg_1m,
    })
}

/// Kernel name and release, and the machine architecture, from uname(2).
fn uname() -> Option<(String, String)> {
    // SAFETY: `utsname` is a struct of C char arrays, for which all-zero bytes are valid.
    let mut u: libc::utsname = unsafe { std::mem::zeroed() };
    // SAFETY: `u` is a valid, writable `utsname` for the duration of the call.
    if unsafe { libc::uname(&mut u) } != 0 {
        return None;
    }
    let field = |chars: &[libc::c_char]| {
        // SAFETY: uname(2) NUL-terminates every field within its array, and the array outlives
        // the borrow.
        unsafe { CStr::from_ptr(chars.as_ptr()) }
            .to_string_lossy()
            .into_owned()
    };
    Some((
        format!("{} {}", field(&u.sysname), field(&u.release)),
        field(&u.machine),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cli_defaults_and_lists() {
        let cli = Cli::try_parse_from(["ipc-bench"]).unwrap();
        assert!(cli.command.is_none());
        assert_eq!(cli.bench.iterations, 20_000);
        assert_eq!(cli.bench.warmup, 1_000);
        assert_eq!(
            cli.bench.transports,
            [
                Transport::IceoryxPoll,
                Transport::IceoryxWait,
                Transport::Uds,
                Transport::Crossbeam
            ]
        );
        assert_eq!(cli.bench.payloads, [80, 4096]);

        let cli = Cli::try_parse_from([
            "ipc-bench",
            "--transports",
            "uds,iceoryx2-poll",
            "--payloads",
            "4096",
            "--iterations",
            "10",
            "--json",
        ])
        .unwrap();
        assert_eq!(
            cli.bench.transports,
            [Transport::Uds, Transport::IceoryxPoll]
        );
        assert_eq!(cli.bench.payloads, [4096]);
        assert!(cli.bench.json);

        assert!(Cli::try_parse_from(["ipc-bench", "--payloads", "100"]).is_err());
        assert!(Cli::try_parse_from(["ipc-bench", "--transports", "tcp"]).is_err());
        assert!(Cli::try_parse_from(["ipc-bench", "--iterations", "0"]).is_err());
    }

    #[test]
    fn echo_subcommand_parses() {
        let cli = Cli::try_parse_from([
            "ipc-bench",
            "echo",
            "--transport",
            "iceoryx2-wait",
            "--payload-bytes",
            "80",
            "--prefix",
            "ipc-bench-1",
        ])
        .unwrap();
        match cli.command {
            Some(Command::Echo(a)) => {
                assert_eq!(a.transport, Transport::IceoryxWait);
                assert_eq!(a.payload_bytes, 80);
                assert_eq!(a.prefix, "ipc-bench-1");
            }
            _ => panic!("echo subcommand not parsed"),
        }
    }

    #[test]
    fn chain_flags_parse() {
        let cli = Cli::try_parse_from(["ipc-bench", "--chain"]).unwrap();
        assert!(cli.chain.chain);
        assert_eq!(cli.chain.duration, 10.0);
        assert_eq!(cli.chain.sched, ChainSched::Other);
        assert_eq!(cli.chain.cpus, Cpus([vec![0], vec![1], vec![1]]));
        assert_eq!(cli.chain.priorities, Priorities([90, 85, 80]));
        assert_eq!(cli.chain.tick_hz, 1000.0);
        assert_eq!(cli.chain.imu_every, 2);
        assert!(!cli.chain.lock_memory);

        let cli = Cli::try_parse_from([
            "ipc-bench",
            "--chain",
            "--duration",
            "5",
            "--sched",
            "fifo",
            "--cpus",
            "1,any,0",
            "--priorities",
            "50,40,30",
            "--lock-memory",
            "--imu-every",
            "4",
        ])
        .unwrap();
        assert_eq!(cli.chain.sched, ChainSched::Fifo);
        assert_eq!(cli.chain.cpus, Cpus([vec![1], vec![], vec![0]]));
        assert_eq!(cli.chain.priorities, Priorities([50, 40, 30]));
        assert!(cli.chain.lock_memory);
        assert_eq!(cli.chain.cpu_dma_latency_us, None);

        let cli =
            Cli::try_parse_from(["ipc-bench", "--chain", "--cpu-dma-latency-us", "0"]).unwrap();
        assert_eq!(cli.chain.cpu_dma_latency_us, Some(0));

        let cli = Cli::try_parse_from(["ipc-bench", "--chain", "--cpus", "any"]).unwrap();
        assert_eq!(cli.chain.cpus, Cpus([vec![], vec![], vec![]]));

        for bad in [
            &["ipc-bench", "--duration", "5"][..],
            &["ipc-bench", "--chain", "--iterations", "5"],
            &["ipc-bench", "--chain", "--sched", "rr"],
            &["ipc-bench", "--chain", "--cpus", "0,1"],
            &["ipc-bench", "--chain", "--priorities", "90,85,0"],
            &["ipc-bench", "--chain", "--imu-every", "0"],
            &["ipc-bench", "--chain", "--duration", "-1"],
            &["ipc-bench", "--chain", "--cpu-dma-latency-us", "1000001"],
            &["ipc-bench", "--cpu-dma-latency-us", "0"],
        ] {
            assert!(Cli::try_parse_from(bad).is_err(), "{bad:?}");
        }
    }

    #[test]
    fn chain_node_subcommand_parses() {
        let cli = Cli::try_parse_from([
            "ipc-bench",
            "chain-node",
            "--role",
            "plant",
            "--prefix",
            "p",
            "--cpus",
            "0",
        ])
        .unwrap();
        match cli.command {
            Some(Command::ChainNode(a)) => {
                assert_eq!(a.role, chain::ChainRole::Plant);
                assert_eq!(a.cpus, [0]);
            }
            _ => panic!("chain-node subcommand not parsed"),
        }
    }

    #[test]
    fn duplicates_are_dropped_in_order() {
        assert_eq!(dedup_in_order(&[3, 1, 3, 2, 1]), [3, 1, 2]);
    }
}
