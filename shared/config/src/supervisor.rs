//! `[supervisor]`: how the supervisor itself is scheduled (fail-over goes through it, so it must
//! be able to run while a controller misbehaves) and the thresholds of its watchdogs on the
//! generation in control of each role.

use serde::Deserialize;

use crate::check::{self, require};
use crate::{Ensemble, FieldError, Sched, ServiceKind};

/// The supervisor's scheduling and watchdog thresholds.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SupervisorConfig {
    /// Scheduling class (real time); default `[realtime].sched`.
    pub sched: Option<Sched>,
    /// SCHED_FIFO priority 1–99 when `sched = "fifo"`. It must be above every process it
    /// watches except plant-sim: a runaway FIFO controller would otherwise starve the one
    /// process that can fail it over.
    pub priority: i32,
    /// CPUs to pin the supervisor to (default: any).
    pub cpus: Vec<usize>,
    /// The generation in control of a role is hung when its newest output is older than this
    /// many of its periods (real time).
    pub output_timeout_periods: f64,
    /// ... and in any case when its newest heartbeat is older than this (every process but
    /// plant-sim; heartbeats come every 100 ms), real time.
    pub heartbeat_timeout_ms: f64,
    /// The generation in control fails when `invalid_limit` of its last `invalid_window`
    /// outputs were invalid (NaN, out of range): one stray sample is not a fault.
    pub invalid_limit: u32,
    pub invalid_window: u32,
    /// Lockstep: the sim clock standing still this long (wall time) means a member it waits for
    /// is hung; members the OS reports stopped are then killed.
    pub lockstep_stall_s: f64,
    /// A process that is not of the ensemble (not a member, not the supervisor, not a client
    /// of the control channel only) attached to its data services is killed and its ports
    /// freed: every topic admits a fixed number of publishers and subscribers, and a process
    /// holding them would keep a restarted controller from starting. `false` only to study
    /// forgeries, which are refused one by one either way.
    pub evict_foreign: bool,
}

impl Default for SupervisorConfig {
    fn default() -> Self {
        Self {
            sched: None,
            priority: 89,
            cpus: Vec::new(),
            // 25 periods (50 ms at 500 Hz): in CI, with tests loading both cores, a healthy
            // attitude-ctl went 20.5 ms without an output (wake latencies up to 14 ms) and 10
            // periods failed it over. 50 ms is still well inside the plant's 200 ms hold.
            output_timeout_periods: 25.0,
            // 2 s: a process that silent is hung, not descheduled on a loaded machine. Killing
            // one without a standby costs a restart and a fail-safe hold, so a false alarm is
            // worse than a slower verdict (a hung controller with a standby is caught by its
            // outputs in 25 periods).
            heartbeat_timeout_ms: 2000.0,
            invalid_limit: 3,
            invalid_window: 10,
            lockstep_stall_s: 2.0,
            evict_foreign: true,
        }
    }
}

impl SupervisorConfig {
    /// Output timeout of a loop of `period_ns`, ns.
    pub fn output_timeout_ns(&self, period_ns: u64) -> u64 {
        (self.output_timeout_periods * period_ns as f64).round() as u64
    }

    pub fn heartbeat_timeout_ns(&self) -> u64 {
        (self.heartbeat_timeout_ms * 1e6).round() as u64
    }

    pub fn lockstep_stall_ns(&self) -> u64 {
        (self.lockstep_stall_s * 1e9).round() as u64
    }
}

/// The longest timeout accepted, s: a watchdog slower than the plant's fail-safe hold plus a
/// descent is no watchdog.
const MAX_WATCHDOG_S: f64 = 60.0;

impl Ensemble {
    /// The supervisor's section, checked against the processes it watches.
    pub(crate) fn validate_supervisor(&self) -> Result<(), FieldError> {
        let s = &self.supervisor;
        require(
            (1..=99).contains(&s.priority),
            "supervisor.priority",
            || format!("must be 1–99, got {}", s.priority),
        )?;
        require(
            s.output_timeout_periods.is_finite()
                && (2.0..=1000.0).contains(&s.output_timeout_periods),
            "supervisor.output_timeout_periods",
            || {
                format!(
                    "must be in [2, 1000] periods (below 2 a healthy loop's jitter is a hang), got {}",
                    s.output_timeout_periods
                )
            },
        )?;
        check::in_range(
            "supervisor.heartbeat_timeout_ms",
            s.heartbeat_timeout_ms,
            check::Upper::Closed(MAX_WATCHDOG_S * 1e3),
            " ms",
        )?;
        require(
            s.heartbeat_timeout_ms >= 200.0,
            "supervisor.heartbeat_timeout_ms",
            || "at least 200 ms: heartbeats come every 100 ms".into(),
        )?;
        check::in_range(
            "supervisor.lockstep_stall_s",
            s.lockstep_stall_s,
            check::Upper::Closed(MAX_WATCHDOG_S),
            " s",
        )?;
        require(
            s.invalid_limit >= 1 && s.invalid_limit <= s.invalid_window,
            "supervisor.invalid_limit",
            || {
                format!(
                    "must be in [1, invalid_window = {}], got {}",
                    s.invalid_window, s.invalid_limit
                )
            },
        )?;
        require(
            s.invalid_window <= 1000,
            "supervisor.invalid_window",
            || format!("at most 1000, got {}", s.invalid_window),
        )?;
        if s.sched.unwrap_or(self.realtime.sched) == Sched::Fifo {
            for (i, p) in self.processes.iter().enumerate() {
                let watched = p.service != ServiceKind::PlantSim;
                let fifo = self.sched_of(p) == Sched::Fifo;
                require(
                    !(watched && fifo) || p.scheduling.priority < s.priority,
                    "supervisor.priority",
                    || {
                        format!(
                            "{} must be above process[{i}] {:?}'s priority {}: fail-over goes through the supervisor",
                            s.priority, p.name, p.scheduling.priority
                        )
                    },
                )?;
            }
        }
        Ok(())
    }
}
