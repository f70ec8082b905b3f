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
    /// Wake-up latency and execution time of the cycles of the current window, and the p99s
    /// of the last whole one (what heartbeats carry, for `aerograsp top`).
    pub window: Window,
}

/// Octaves of 8 buckets each above the first 16 ns: every value of a u64 has a bucket.
const BUCKETS: usize = 16 + 60 * 8;

/// A histogram with buckets ≤ 12.5 % wide, fixed size, allocation-free to fill and reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LogHistogram {
    counts: [u32; BUCKETS],
    total: u32,
}

impl Default for LogHistogram {
    fn default() -> Self {
        Self {
            counts: [0; BUCKETS],
            total: 0,
        }
    }
}

impl LogHistogram {
    fn bucket(v: u64) -> usize {
        if v < 16 {
            return v as usize;
        }
        let e = 63 - v.leading_zeros() as usize; // 4..=63
        16 + (e - 4) * 8 + ((v >> (e - 3)) & 7) as usize
    }

    /// The largest value bucket `i` holds.
    fn upper(i: usize) -> u64 {
        if i < 16 {
            return i as u64;
        }
        let (e, m) = ((i - 16) / 8 + 4, ((i - 16) % 8) as u64);
        let lower = (8 + m) << (e - 3);
        lower.saturating_add((1u64 << (e - 3)) - 1)
    }

    pub fn record(&mut self, v: u64) {
        let i = Self::bucket(v).min(BUCKETS - 1);
        self.counts[i] = self.counts[i].saturating_add(1);
        self.total = self.total.saturating_add(1);
    }

    pub fn count(&self) -> u32 {
        self.total
    }

    /// The smallest bucket bound at or below which `q` of the values lie (0 when empty): at
    /// most 12.5 % above the true quantile, never below it.
    pub fn quantile(&self, q: f64) -> u64 {
        if self.total == 0 {
            return 0;
        }
        let want = ((self.total as f64) * q).ceil().max(1.0) as u64;
        let mut seen = 0u64;
        for (i, c) in self.counts.iter().enumerate() {
            seen += *c as u64;
            if seen >= want {
                return Self::upper(i);
            }
        }
        Self::upper(BUCKETS - 1)
    }

    pub fn clear(&mut self) {
        *self = Self::default();
    }
}

/// One-second windows of a loop's wake-up latency and execution time.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct Window {
    wake: LogHistogram,
    exec: LogHistogram,
    started_ns: Option<u64>,
    /// p99 of the last whole window (0 before the first), ns.
    pub wake_p99_ns: u64,
    pub exec_p99_ns: u64,
    /// Cycles in the last whole window, and its length (≥ a second: it closes at the first
    /// heartbeat after a second), ns.
    pub cycles: u64,
    pub length_ns: u64,
}

/// How long a window lasts: "the last second" of `aerograsp top`.
pub const WINDOW_NS: u64 = 1_000_000_000;

impl Window {
    fn record(&mut self, wake_ns: Option<u64>, exec_ns: u64) {
        if let Some(w) = wake_ns {
            self.wake.record(w);
        }
        self.exec.record(exec_ns);
    }

    /// At a heartbeat at `clock_ns`: close the window if it is a second old.
    pub fn roll(&mut self, clock_ns: u64) {
        // A window opens with its first cycle, not with the heartbeats before the go (or
        // before a restart's first cycle): else it would close ≥ 1 s after it opened holding
        // only part of a second's cycles, and the rate would read low.
        if self.exec.count() == 0 {
            self.started_ns = Some(clock_ns);
        }
        let started = *self.started_ns.get_or_insert(clock_ns);
        if clock_ns >= started + WINDOW_NS {
            self.wake_p99_ns = self.wake.quantile(0.99);
            self.exec_p99_ns = self.exec.quantile(0.99);
            self.cycles = self.exec.count() as u64;
            self.length_ns = clock_ns - started;
            self.wake.clear();
            self.exec.clear();
            self.started_ns = Some(clock_ns);
        }
    }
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
        self.window.record(Some(wake), exec);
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
        self.window.record(None, exec_ns);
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
    /// Lockstep clock master only: wall time it waited for the recorder to catch up
    /// (`record_gate`), summed, ns: what recording cost the run's speed.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub lockstep_recorder_wait_ns: u64,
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

#[cfg(test)]
mod window_tests {
    use super::*;

    #[test]
    fn a_quantile_is_never_below_the_true_one_and_at_most_an_eighth_above() {
        let mut h = LogHistogram::default();
        for v in 1..=10_000u64 {
            h.record(v * 1_000);
        }
        for q in [0.5, 0.9, 0.99] {
            let truth = (10_000.0 * q) * 1_000.0;
            let got = h.quantile(q) as f64;
            assert!(
                got >= truth && got <= truth * 1.125,
                "q {q}: {got} vs {truth}"
            );
        }
        assert_eq!(LogHistogram::default().quantile(0.99), 0);
        // Every bucket's bound is in its own bucket and the next value starts the next one.
        for i in 0..BUCKETS - 1 {
            assert_eq!(LogHistogram::bucket(LogHistogram::upper(i)), i);
            assert_eq!(LogHistogram::bucket(LogHistogram::upper(i) + 1), i + 1);
        }
        h.record(u64::MAX);
    }

    #[test]
    fn a_window_reports_the_last_whole_second() {
        let mut s = CycleStats::default();
        // Heartbeats before the first cycle (waiting for the go) do not open the window.
        s.window.roll(0);
        s.window.roll(5_000_000_000);
        assert_eq!(s.window.cycles, 0);
        s.window.roll(0);
        for i in 0..500u64 {
            // One late wake-up in 500: below the p99.
            let wake = if i == 7 { 900_000 } else { 20_000 };
            s.record(
                i * 2_000_000,
                i * 2_000_000 + wake,
                i * 2_000_000 + wake + 50_000,
                2_000_000,
                400_000,
            );
        }
        s.window.roll(500_000_000);
        assert_eq!(s.window.cycles, 0, "half a second is not a window yet");
        s.window.roll(1_000_000_000);
        assert_eq!(s.window.cycles, 500);
        assert!(
            (20_000..=22_500).contains(&s.window.wake_p99_ns),
            "{}",
            s.window.wake_p99_ns
        );
        assert!((50_000..=56_250).contains(&s.window.exec_p99_ns));
        // An empty window stays open (nothing ran): the last figures stand until cycles come.
        s.window.roll(2_000_000_000);
        assert_eq!(s.window.cycles, 500);
    }
}
