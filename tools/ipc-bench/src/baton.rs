//! The raw lockstep baton ring: the hand-off of `aerograsp_runtime::baton` (futex words in a
//! shared file) between processes whose cycles are empty, placed and scheduled as a lockstep
//! ensemble is (one CPU, SCHED_BATCH). What a tick costs here is the floor under the
//! ensemble's hand-offs on this machine: the ensemble can only add its work and bookkeeping.
//!
//! The master (this process) lays out a route of every node, hands the baton to the first and
//! waits until the last hands it back, `ticks` times; each node is this binary re-executed with
//! the hidden `baton-node` subcommand.

use std::io::{BufRead, BufReader};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::Ordering;
use std::time::Duration;

use aerograsp_runtime::baton::{Batons, MAX_ROUTE};
use aerograsp_runtime::clock::monotonic_ns;
use aerograsp_runtime::realtime::CpuMask;
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use hdrhistogram::Histogram;
use serde_json::{json, Value};

/// Scheduling class of the ring's processes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum RingSched {
    /// SCHED_BATCH, as the supervisor places a lockstep chain.
    Batch,
    /// SCHED_OTHER: a woken process may preempt its waker (two switches per hand-off).
    Other,
}

impl RingSched {
    pub fn as_str(self) -> &'static str {
        match self {
            RingSched::Batch => "batch",
            RingSched::Other => "other",
        }
    }
}

/// What a ring run is.
#[derive(Debug, Clone)]
pub struct RingConfig {
    /// Followers in the route (the master is one more process).
    pub processes: usize,
    /// Ticks recorded.
    pub ticks: u64,
    /// Ticks run before recording.
    pub warmup_ticks: u64,
    /// The one CPU of every process; `None`: not pinned.
    pub cpu: Option<usize>,
    pub sched: RingSched,
    /// How long the master sleeps on the cursor before it looks again (the ensemble's own
    /// `aerograsp_runtime::baton::MEMBER_POLL` unless told).
    pub master_poll: Duration,
}

/// The hidden `baton-node` subcommand's arguments.
#[derive(Debug, Args)]
pub struct BatonNodeArgs {
    /// Directory of the ring's baton file.
    #[arg(long)]
    pub dir: PathBuf,
    /// This node's baton id.
    #[arg(long)]
    pub id: usize,
}

/// One node: say ready once its go word is read, then hand on at every go, until its parent
/// (the master) is gone.
pub fn node_main(args: BatonNodeArgs) -> Result<()> {
    let batons = Batons::open(&args.dir)?;
    let go = batons.go(args.id);
    let mut seen = go.load(Ordering::Acquire);
    println!("ready");
    let parent = std::os::unix::process::parent_id();
    loop {
        let now = Batons::wait(go, seen, Duration::from_millis(100));
        if now == seen {
            if std::os::unix::process::parent_id() != parent {
                return Ok(());
            }
            continue;
        }
        seen = now;
        batons.hand_on(batons.ticket(args.id), monotonic_ns());
    }
}

struct Nodes(Vec<Child>);

impl Drop for Nodes {
    fn drop(&mut self) {
        for c in &mut self.0 {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn apply_placement(cpu: Option<usize>, sched: RingSched) -> Result<()> {
    if let Some(mask) = cpu.and_then(|c| CpuMask::of(&[c])) {
        mask.apply().context("pinning to the ring's CPU")?;
    }
    if sched == RingSched::Batch {
        aerograsp_runtime::realtime::set_sched_batch().context("SCHED_BATCH refused")?;
    }
    Ok(())
}

/// Run the ring; its report as JSON (µs).
pub fn run(cfg: &RingConfig, exe: &Path) -> Result<Value> {
    if cfg.processes == 0 || cfg.processes > MAX_ROUTE {
        bail!("--baton-processes must be 1 to {MAX_ROUTE}");
    }
    let dir = std::env::temp_dir().join(format!("ipc-bench-baton-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let result = run_in(cfg, exe, &dir);
    let _ = std::fs::remove_dir_all(&dir);
    result
}

fn run_in(cfg: &RingConfig, exe: &Path, dir: &Path) -> Result<Value> {
    let batons = Batons::open(dir)?;
    let mut nodes = Nodes(Vec::new());
    for id in 1..=cfg.processes {
        let (cpu, sched) = (cfg.cpu, cfg.sched);
        let mut cmd = Command::new(exe);
        cmd.arg("baton-node")
            .arg("--dir")
            .arg(dir)
            .arg("--id")
            .arg(id.to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::piped());
        // SAFETY: between fork and exec only system calls (affinity, scheduler, prctl).
        unsafe {
            cmd.pre_exec(move || {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGKILL);
                apply_placement(cpu, sched).map_err(std::io::Error::other)
            });
        }
        let child = cmd
            .spawn()
            .with_context(|| format!("starting baton node {id}"))?;
        nodes.0.push(child);
    }
    for (k, child) in nodes.0.iter_mut().enumerate() {
        let out = child.stdout.take().context("node stdout")?;
        let mut line = String::new();
        BufReader::new(out)
            .read_line(&mut line)
            .with_context(|| format!("waiting for baton node {}", k + 1))?;
        if line.trim() != "ready" {
            bail!("baton node {} did not start (said {line:?})", k + 1);
        }
    }
    apply_placement(cfg.cpu, cfg.sched)?;
    let route: Vec<u32> = (1..=cfg.processes as u32).collect();
    let mut hist = Histogram::<u64>::new_with_bounds(1, 10_000_000_000, 3)?;
    let cursor = batons.cursor();
    let t_start = monotonic_ns();
    for tick in 0..cfg.warmup_ticks + cfg.ticks {
        let t0 = monotonic_ns();
        let base = batons.start_tick(&route, 0, t0);
        let end = base.wrapping_add(route.len() as u32);
        loop {
            let at = cursor.load(Ordering::Acquire);
            if at == end {
                break;
            }
            Batons::wait(cursor, at, cfg.master_poll);
            if cursor.load(Ordering::Acquire) == at && monotonic_ns() - t0 > 5_000_000_000 {
                bail!("the ring stalled at position {}", at.wrapping_sub(base));
            }
        }
        if tick >= cfg.warmup_ticks {
            hist.record((monotonic_ns() - t0).max(1))?;
        }
    }
    let wall_s = (monotonic_ns() - t_start) as f64 * 1e-9;
    let us = |v: u64| v as f64 * 1e-3;
    let switches = cfg.processes + 1;
    Ok(json!({
        "mode": "baton-ring",
        "processes": cfg.processes + 1,
        "followers": cfg.processes,
        "cpu": cfg.cpu,
        "sched": cfg.sched.as_str(),
        "master_poll_ms": cfg.master_poll.as_secs_f64() * 1e3,
        "ticks": cfg.ticks,
        "warmup_ticks": cfg.warmup_ticks,
        "wall_s": wall_s,
        "hand_offs_per_tick": switches,
        "tick_us": {
            "p50": us(hist.value_at_quantile(0.5)),
            "p90": us(hist.value_at_quantile(0.9)),
            "p99": us(hist.value_at_quantile(0.99)),
            "max": us(hist.max()),
            "mean": hist.mean() * 1e-3,
        },
        "hand_off_us": {
            "p50": us(hist.value_at_quantile(0.5)) / switches as f64,
            "mean": hist.mean() * 1e-3 / switches as f64,
        },
    }))
}
