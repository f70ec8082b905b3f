//! `[ensemble]` (name, clock, seed, timeouts, gains file) and `[realtime]` (the ensemble-wide
//! scheduling defaults).

use serde::Deserialize;

use crate::check;
use crate::FieldError;

/// How the ensemble's clock runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// CLOCK_MONOTONIC, absolute deadlines.
    Realtime,
    /// plant-sim's sim clock drives every service; deterministic, as fast as the CPU allows.
    Lockstep,
}

impl Mode {
    pub fn as_str(&self) -> &'static str {
        match self {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        }
    }
}

/// Scheduling class requested for a process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Sched {
    #[default]
    Other,
    Fifo,
    /// SCHED_BATCH: what the supervisor gives a lockstep chain (a process it wakes does not
    /// preempt the waker, so a hand-off is one context switch, not two). Not a file setting.
    #[serde(skip)]
    Batch,
}

impl Sched {
    pub fn as_str(&self) -> &'static str {
        match self {
            Sched::Other => "other",
            Sched::Fifo => "fifo",
            Sched::Batch => "batch",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "other" => Some(Sched::Other),
            "fifo" => Some(Sched::Fifo),
            _ => None,
        }
    }
}

/// Longest run, s (30 days): nothing is allocated from the duration then, but mission times in
/// ns stay far inside u64.
pub const MAX_DURATION_S: f64 = 30.0 * 86_400.0;
/// Longest run that records a trace (`scenario.record_trace`, every `aerograsp experiment`), s
/// (3 h): plant-sim allocates the trace up front at 100 Hz (≈ 100 B a point, ≈ 100 MB for 3 h;
/// the experiment then reads it back whole), so the bound is what memory allows, checked before
/// anything starts rather than found by the allocator (1e7 s would be 96 GB).
pub const MAX_RECORDED_DURATION_S: f64 = 3.0 * 3600.0;

/// The longest duration a run may ask for, and why: the trace's memory when it records one.
pub fn duration_limit_s(record_trace: bool) -> (f64, &'static str) {
    if record_trace {
        (
            MAX_RECORDED_DURATION_S,
            "a recorded trace (100 Hz, kept in memory) allows at most",
        )
    } else {
        (MAX_DURATION_S, "at most")
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnsembleSection {
    /// Name; also the default iceoryx2 prefix of every service name.
    pub name: String,
    #[serde(default = "default_mode")]
    pub mode: Mode,
    /// Seconds to run (sim seconds in lockstep); 0 runs until Ctrl-C (real time only).
    #[serde(default)]
    pub duration_s: f64,
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// How long every process has to report ready.
    #[serde(default = "default_ready_timeout")]
    pub ready_timeout_s: f64,
    /// How long processes have to exit after the stop request before they are killed.
    #[serde(default = "default_shutdown_timeout")]
    pub shutdown_timeout_s: f64,
    /// Gains file written by `hinf-design`, relative to this file.
    pub gains_file: String,
}

fn default_mode() -> Mode {
    Mode::Realtime
}
fn default_seed() -> u64 {
    1
}
fn default_ready_timeout() -> f64 {
    10.0
}
fn default_shutdown_timeout() -> f64 {
    3.0
}

impl EnsembleSection {
    pub(crate) fn validate(&self) -> Result<(), FieldError> {
        check::name(
            "ensemble.name",
            &self.name,
            "use 1–48 characters of [A-Za-z0-9._-], not dots alone",
        )?;
        check::non_negative_at_most("ensemble.duration_s", self.duration_s, MAX_DURATION_S, " s")?;
        for (k, v) in [
            ("ensemble.ready_timeout_s", self.ready_timeout_s),
            ("ensemble.shutdown_timeout_s", self.shutdown_timeout_s),
        ] {
            check::positive_at_most(k, v, check::MAX_TIMEOUT_S, " s")?;
        }
        Ok(())
    }
}

/// Ensemble-wide real-time defaults; a process's own fields override them.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RealtimeConfig {
    #[serde(default)]
    pub sched: Sched,
    #[serde(default)]
    pub lock_memory: bool,
    /// Real time: the supervisor holds `/dev/cpu_dma_latency` at this many µs while the
    /// ensemble runs (and `profile` while it measures), so idle CPUs do not sleep deeper than a
    /// wake-up can afford. Unset: the machine's own idle policy. 0 keeps idle CPUs polling —
    /// the fastest wake-ups, at the price of a busy CPU (power, a host's shared cores).
    #[serde(default)]
    pub cpu_dma_latency_us: Option<u32>,
}

/// The largest `cpu_dma_latency_us` accepted: a second; past that the request means nothing.
pub const MAX_CPU_DMA_LATENCY_US: u32 = 1_000_000;

impl RealtimeConfig {
    pub(crate) fn validate(&self) -> Result<(), FieldError> {
        if let Some(us) = self.cpu_dma_latency_us {
            check::require(
                us <= MAX_CPU_DMA_LATENCY_US,
                "realtime.cpu_dma_latency_us",
                || {
                    format!("{us} µs is above the {MAX_CPU_DMA_LATENCY_US} µs accepted (0 keeps idle CPUs polling)")
                },
            )?;
        }
        Ok(())
    }
}
