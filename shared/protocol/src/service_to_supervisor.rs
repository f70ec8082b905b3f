//! Service → supervisor: life-cycle state and deadline counters (heartbeats).

use aerograsp_samples::{has_header, RejectCounters, SampleHeader};
use iceoryx2::prelude::ZeroCopySend;

/// Life-cycle state reported in heartbeats.
#[repr(u32)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ProcessState {
    Starting = 0,
    Ready = 1,
    Running = 2,
    /// plant-sim only: lockstep duration reached, the simulation is halted.
    Finished = 3,
    Stopped = 4,
}

impl ProcessState {
    pub fn from_u32(v: u32) -> Option<Self> {
        Some(match v {
            0 => Self::Starting,
            1 => Self::Ready,
            2 => Self::Running,
            3 => Self::Finished,
            4 => Self::Stopped,
            _ => return None,
        })
    }
}

/// Per-process deadline and health counters, published ~10 Hz and once more on exit.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
// v2: the window figures were added; a binary of another layout is refused by name.
#[type_name("aerograsp::Heartbeat.v2")]
pub struct Heartbeat {
    pub header: SampleHeader,
    pub state: u32,
    pub _pad: u32,
    pub cycles: u64,
    /// Cycles that started after their deadline (one period after the scheduled start).
    pub deadline_misses: u64,
    /// Cycles whose execution exceeded the budget.
    pub overruns: u64,
    /// Cycles that started two or more periods late.
    pub slips: u64,
    /// Cycles longer than 120 % of the period.
    pub long_cycles: u64,
    /// Input samples rejected (non-finite, out of range, stale, wrong generation).
    pub rejected_samples: u64,
    pub max_exec_ns: u64,
    pub max_wake_latency_ns: u64,
    /// Ensemble clock at the last cycle, ns.
    pub clock_ns: u64,
    /// The input refusals in `rejected_samples`, by reason (a law's own refusals are not here).
    pub rejects: RejectCounters,
    /// p99 wake-up latency and execution time over the last whole second of cycles (0 before
    /// the first second; wake-up 0 in lockstep, where every cycle starts on time), ns, at most
    /// 12.5 % above the true figure.
    pub window_wake_p99_ns: u64,
    pub window_exec_p99_ns: u64,
    /// Cycles in that second, and its length (≥ 1 s), ns: the measured rate.
    pub window_cycles: u64,
    pub window_ns: u64,
}

has_header!(Heartbeat);
