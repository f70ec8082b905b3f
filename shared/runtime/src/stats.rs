//! Per-cycle deadline counters (ArduPilot's words): misses, overruns, slips, long cycles.
//! Fixed-size and allocation-free; updated once per cycle.

use serde::{Deserialize, Serialize};

/// Counters of one process's loop.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CycleStats {
    pub cycles: u64,
    /// Cycles that ended after the next cycle's scheduled start.
    pub deadline_misses: u64,
    /// Cycles whose execution time exceeded the budget.
    pub overruns: u64,
    /// Cycles that started two or more periods late (the loop skipped ahead).
    pub slips: u64,
    /// Cycles whose start-to-start time exceeded 120 % of the period.
    pub long_cycles: u64,
    /// Periods in which no cycle ran: boundaries a timed loop skipped when it fell behind, or
    /// whole periods of an input-triggered loop's stall. Cycles plus these cover the run.
    pub skipped_periods: u64,
    pub max_exec_ns: u64,
    pub max_wake_latency_ns: u64,
    pub sum_exec_ns: u64,
    last_start_ns: Option<u64>,
}

impl CycleStats {
    /// Record one real-time cycle: scheduled start, actual start, end (ns).
    pub fn record(
        &mut self,
        scheduled_ns: u64,
        start_ns: u64,
        end_ns: u64,
        period_ns: u64,
        budget_ns: u64,
    ) {
        self.cycles += 1;
        let exec = end_ns.saturating_sub(start_ns);
        let wake = start_ns.saturating_sub(scheduled_ns);
        self.sum_exec_ns += exec;
        self.max_exec_ns = self.max_exec_ns.max(exec);
        self.max_wake_latency_ns = self.max_wake_latency_ns.max(wake);
        if end_ns > scheduled_ns + period_ns {
            self.deadline_misses += 1;
        }
        if exec > budget_ns {
            self.overruns += 1;
        }
        if wake >= 2 * period_ns {
            self.slips += 1;
        }
        if let Some(last) = self.last_start_ns {
            if (start_ns - last) * 10 > period_ns * 12 {
                self.long_cycles += 1;
            }
        }
        self.last_start_ns = Some(start_ns);
    }

    /// Record one lockstep cycle that took `exec_ns` of wall time: on the sim clock every cycle
    /// starts on time, so no deadline counter moves; the execution time is only summed, for the
    /// lockstep cost figures (wall-clock figures stay out of the deterministic counters).
    pub fn record_lockstep(&mut self, exec_ns: u64) {
        self.cycles += 1;
        self.sum_exec_ns += exec_ns;
    }
}

/// What a process writes to `<run-dir>/<name>.g<generation>.stats.json` when it exits.
#[derive(Debug, Clone, Default, Serialize, Deserialize, PartialEq)]
pub struct FinalStats {
    pub name: String,
    pub generation: u32,
    pub cycles: u64,
    pub deadline_misses: u64,
    pub overruns: u64,
    pub slips: u64,
    pub long_cycles: u64,
    /// See [`CycleStats::skipped_periods`] (absent from counters written before it existed).
    #[serde(default)]
    pub skipped_periods: u64,
    pub rejected_samples: u64,
    /// The input refusals among `rejected_samples`, by reason (`RejectCounters::by_reason`).
    #[serde(default)]
    pub rejects: std::collections::BTreeMap<String, u64>,
    pub max_exec_us: f64,
    pub mean_exec_us: f64,
    pub max_wake_latency_us: f64,
    /// Wall time spent in the cycle's step, summed, ns (both clocks).
    #[serde(default)]
    pub sum_exec_ns: u64,
    /// Lockstep clock master only: wall time from its first tick to its last, ns.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub lockstep_wall_ns: u64,
    /// Lockstep followers only: wall time from each hand-off that woke this process to its own
    /// hand-on, summed, ns: its step plus the hand-off's and its bookkeeping's cost.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub lockstep_held_ns: u64,
    /// Heap allocations this project's code made inside cycles (`aerograsp_alloc`); absent
    /// when the process's allocator does not count them (not the `aerograsp` binary).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cycle_allocations: Option<u64>,
    /// Heap allocations iceoryx2 made inside cycles (one per loaned sample in 0.10).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub transport_allocations: Option<u64>,
    /// Samples this process sent per topic (`aerograsp_bus::published_counts`), over all its
    /// publishers: what a recording's message counts are checked against.
    #[serde(default, skip_serializing_if = "std::collections::BTreeMap::is_empty")]
    pub published: std::collections::BTreeMap<String, u64>,
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_each_kind_of_lateness() {
        let mut s = CycleStats::default();
        let p = 2_000_000; // 500 Hz
        let b = 500_000;
        s.record(0, 10_000, 100_000, p, b); // on time
        s.record(p, p + 50_000, p + 700_000, p, b); // overrun, no miss
        s.record(2 * p, 2 * p + 1_900_000, 2 * p + 2_100_000, p, b); // miss (ends after next start); long cycle
        s.record(5 * p, 7 * p, 7 * p + 10_000, p, b); // slip (two periods late)
        assert_eq!(s.cycles, 4);
        assert_eq!(s.overruns, 1);
        assert_eq!(s.deadline_misses, 2);
        assert_eq!(s.slips, 1);
        assert_eq!(s.long_cycles, 2);
        assert_eq!(s.max_exec_ns, 650_000);
    }

    #[test]
    fn lockstep_counts_cycles_only() {
        let mut s = CycleStats::default();
        for _ in 0..10 {
            s.record_lockstep(1_000);
        }
        assert_eq!(s.cycles, 10);
        assert_eq!(s.sum_exec_ns, 10_000);
        assert_eq!(s.deadline_misses + s.overruns + s.slips + s.long_cycles, 0);
    }
}
