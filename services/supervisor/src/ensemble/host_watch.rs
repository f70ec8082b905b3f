//! The supervisor's readings of what the host took from a real-time flight
//! ([`aerograsp_metrics::host`]): `/proc/stat`'s steal and `/proc/pressure/cpu` once a window,
//! from the monitor loop. Not in lockstep, whose summary is the same byte for byte whatever
//! the host does.

use aerograsp_metrics::host::{
    parse_cpu_pressure, parse_proc_stat, HostCounters, HostReport, HostWatch,
};

/// The window the stalls are listed in, s: ten of the plant's fail-safe detections (10 ms each
/// at 500 Hz) wide, and ten ticks of `/proc/stat`'s 10 ms resolution.
pub const WINDOW_S: f64 = 0.1;

pub(crate) struct HostSampler {
    watch: HostWatch,
}

impl HostSampler {
    /// Where `/proc/stat` cannot be read or parsed (not Linux, no procfs), no reading is
    /// taken and there is no report.
    pub(crate) fn new() -> Self {
        // SAFETY: sysconf has no preconditions.
        let ticks = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
        Self {
            watch: HostWatch::new(WINDOW_S, if ticks > 0 { ticks as u64 } else { 100 }),
        }
    }

    /// A reading if a window has passed at mission time `t_s` (`None`: before the go).
    pub(crate) fn pass(&mut self, t_s: Option<f64>) {
        let Some(t) = t_s else { return };
        if self.watch.due(t) {
            if let Some(c) = read_counters() {
                self.watch.sample(t, c);
            }
        }
    }

    /// The last reading, at the end of the flight (a window shorter than the others; none if
    /// the last one was under 1 ms ago).
    pub(crate) fn finish(&mut self, t_s: Option<f64>) {
        let Some(t) = t_s.filter(|&t| self.watch.since_last(t).is_none_or(|d| d >= 1e-3)) else {
            return;
        };
        if let Some(c) = read_counters() {
            self.watch.sample(t, c);
        }
    }

    pub(crate) fn report(&self) -> Option<HostReport> {
        self.watch.report()
    }
}

fn read_counters() -> Option<HostCounters> {
    let (steal_ticks, total_ticks) = parse_proc_stat(&std::fs::read_to_string("/proc/stat").ok()?)?;
    let cpu_pressure_us = std::fs::read_to_string("/proc/pressure/cpu")
        .ok()
        .and_then(|t| parse_cpu_pressure(&t));
    Some(HostCounters {
        steal_ticks,
        total_ticks,
        cpu_pressure_us,
    })
}

/// The line printed after the verdict: what the host stole over the flight.
pub(crate) fn stolen_line(r: &HostReport) -> String {
    format!(
        "aerograsp: the host {} from this machine during the flight (summary: host)",
        r.describe()
    )
}
