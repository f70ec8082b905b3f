//! `ipc-bench`: round-trip times of one fixed-layout sample over iceoryx2, a Unix socket and a
//! crossbeam channel, written as JSON on stdout (see README.md).
//!
//! The benchmark process sends a sample, an echo process (this binary re-executed with the
//! hidden `echo` subcommand) or, for crossbeam, an echo thread returns it, and the benchmark
//! records the round trip. All iceoryx2 services live under `ipc-bench-<pid>/`, and the run
//! ends by checking that none of them is left.

mod bench;
mod channel;
mod echo;
mod iox;
mod payload;
mod report;
mod uds;

use std::ffi::CStr;
use std::time::Instant;

use aerograsp_samples::ImuSample;
use anyhow::{bail, Context, Result};
use clap::{Args, Parser, Subcommand, ValueEnum};
use hdrhistogram::Histogram;
use serde_json::json;

use crate::payload::{BenchPayload, Payload4k};
use crate::report::Summary;

#[derive(Debug, Parser)]
#[command(
    name = "ipc-bench",
    about = "Round-trip times of one fixed-layout sample over iceoryx2 (polling and wake-up), \
             a Unix domain socket and a crossbeam channel; JSON on stdout, a table on stderr",
    args_conflicts_with_subcommands = true
)]
struct Cli {
    #[command(subcommand)]
    command: Option<Command>,
    #[command(flatten)]
    bench: BenchArgs,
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
    let cli = Cli::parse();
    match cli.command {
        Some(Command::Echo(args)) => echo(&args),
        None => run(&cli.bench),
    }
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
            None => panic!("echo subcommand not parsed"),
        }
    }

    #[test]
    fn duplicates_are_dropped_in_order() {
        assert_eq!(dedup_in_order(&[3, 1, 3, 2, 1]), [3, 1, 2]);
    }
}
