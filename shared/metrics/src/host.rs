//! What the host took from the flight (`host` in a real-time summary): CPU time the hypervisor
//! stole from this machine's CPUs (`/proc/stat`, steal) and time tasks waited for a CPU
//! (`/proc/pressure/cpu`, "some"), sampled by the supervisor in windows of about 100 ms.
//!
//! A real-time flight on a virtual machine shares its physical CPUs with other tenants: when
//! the host deschedules a virtual CPU for 10–50 ms, every process on it wakes that much late,
//! and the plant's actuator fail-safe (five attitude periods without a valid command) takes a
//! hold. The flight is then `degraded`, and it was; this report says by whom, so a flight
//! degraded by the host is told from one degraded by the software. It never changes the
//! verdict (a held command is a held command, whoever caused it).

use serde::{Deserialize, Serialize};

/// At most this many stall windows are listed; the rest are counted (`stalls_truncated`).
pub const MAX_STALLS: usize = 500;

/// A host that stole this share of the CPU over a run is worth a word beside its figures
/// (`up` after the verdict, `profile` under its table).
pub const NOTABLE_STEAL_FRACTION: f64 = 0.01;

/// One window in which the host stole CPU time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct HostStall {
    /// Mission time of the window's start, s.
    pub from_s: f64,
    /// Mission time of the window's end, s.
    pub to_s: f64,
    /// CPU time stolen in the window, summed over the machine's CPUs, ms (10 ms resolution).
    pub steal_ms: f64,
    /// Time at least one task waited for a CPU in the window, ms (`None`: no PSI here).
    pub cpu_pressure_ms: Option<f64>,
}

/// The flight's host report.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HostReport {
    /// The sampling window the stalls are listed in, ms.
    pub window_ms: f64,
    /// Mission time covered, s.
    pub covered_s: f64,
    /// CPU time stolen over the flight, summed over CPUs, ms.
    pub steal_ms: f64,
    /// Stolen CPU time as a fraction of the machine's CPU time over the flight.
    pub steal_fraction: f64,
    /// PSI cpu "some" over the flight, ms (`None`: the kernel has no /proc/pressure).
    pub cpu_pressure_ms: Option<f64>,
    /// The window that lost the most to steal.
    pub worst: Option<HostStall>,
    /// Windows with any steal (at least one `/proc/stat` tick), in order.
    pub stalls: Vec<HostStall>,
    /// Stall windows past [`MAX_STALLS`], counted, not listed.
    pub stalls_truncated: u64,
}

impl HostReport {
    /// "stole N ms of CPU time (F %) in K window(s) of W ms; worst ..." (or "stole no CPU
    /// time"), for a line that says over what.
    pub fn describe(&self) -> String {
        if self.steal_ms <= 0.0 {
            return "stole no CPU time".into();
        }
        let worst = self
            .worst
            .map(|w| {
                format!(
                    "; worst {:.0} ms in {:.0} ms at t = {:.2} s",
                    w.steal_ms,
                    (w.to_s - w.from_s) * 1000.0,
                    w.from_s
                )
            })
            .unwrap_or_default();
        format!(
            "stole {:.0} ms of CPU time ({:.2} %) in {} window(s) of {:.0} ms{worst}",
            self.steal_ms,
            self.steal_fraction * 100.0,
            self.stalls.len() as u64 + self.stalls_truncated,
            self.window_ms
        )
    }

    /// Whether a stall window lies within `margin_s` of the interval `[from_s, to_s]`.
    pub fn stalled_near(&self, from_s: f64, to_s: f64, margin_s: f64) -> bool {
        self.stalls
            .iter()
            .any(|w| w.to_s >= from_s - margin_s && w.from_s <= to_s + margin_s)
    }
}

/// One reading of the host's counters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HostCounters {
    /// `/proc/stat`'s aggregate steal, ticks of 1/USER_HZ s.
    pub steal_ticks: u64,
    /// user + nice + system + idle + iowait + irq + softirq + steal, ticks (the machine's CPU
    /// time; guest time is already in user).
    pub total_ticks: u64,
    /// `/proc/pressure/cpu` "some" total, µs.
    pub cpu_pressure_us: Option<u64>,
}

/// The aggregate `cpu` line of `/proc/stat`: (steal, total) in ticks. Fields: user nice system
/// idle iowait irq softirq steal [guest guest_nice]; guest time is already in user, so the
/// total stops at steal.
pub fn parse_proc_stat(text: &str) -> Option<(u64, u64)> {
    let line = text.lines().find(|l| l.starts_with("cpu "))?;
    let fields: Vec<u64> = line
        .split_whitespace()
        .skip(1)
        .map(|f| f.parse().ok())
        .collect::<Option<_>>()?;
    let steal = *fields.get(7)?;
    Some((steal, fields.iter().take(8).sum()))
}

/// `/proc/pressure/cpu`'s "some" total, µs.
pub fn parse_cpu_pressure(text: &str) -> Option<u64> {
    let line = text.lines().find(|l| l.starts_with("some "))?;
    line.split_whitespace()
        .find_map(|f| f.strip_prefix("total="))?
        .parse()
        .ok()
}

/// The running report: fed a reading at each window's end.
#[derive(Debug, Clone)]
pub struct HostWatch {
    window_s: f64,
    ms_per_tick: f64,
    first: Option<(f64, HostCounters)>,
    last: Option<(f64, HostCounters)>,
    worst: Option<HostStall>,
    stalls: Vec<HostStall>,
    stalls_truncated: u64,
}

impl HostWatch {
    /// `ticks_per_s`: USER_HZ (`sysconf(_SC_CLK_TCK)`).
    pub fn new(window_s: f64, ticks_per_s: u64) -> Self {
        Self {
            window_s,
            ms_per_tick: 1000.0 / ticks_per_s.max(1) as f64,
            first: None,
            last: None,
            worst: None,
            stalls: Vec::new(),
            stalls_truncated: 0,
        }
    }

    /// Whether a window has passed since the last reading (or none was taken yet).
    pub fn due(&self, t_s: f64) -> bool {
        self.since_last(t_s).is_none_or(|d| d >= self.window_s)
    }

    /// Seconds since the last reading (`None`: none yet).
    pub fn since_last(&self, t_s: f64) -> Option<f64> {
        self.last.map(|(t, _)| t_s - t)
    }

    /// A reading at mission time `t_s`; closes the window since the previous one.
    pub fn sample(&mut self, t_s: f64, now: HostCounters) {
        if let Some((t0, before)) = self.last {
            let ticks = now.steal_ticks.saturating_sub(before.steal_ticks);
            let steal_ms = ticks as f64 * self.ms_per_tick;
            let cpu_pressure_ms = match (before.cpu_pressure_us, now.cpu_pressure_us) {
                (Some(a), Some(b)) => Some(b.saturating_sub(a) as f64 / 1000.0),
                _ => None,
            };
            let w = HostStall {
                from_s: t0,
                to_s: t_s,
                steal_ms,
                cpu_pressure_ms,
            };
            if steal_ms > 0.0 && self.worst.is_none_or(|x| steal_ms > x.steal_ms) {
                self.worst = Some(w);
            }
            if ticks > 0 {
                if self.stalls.len() < MAX_STALLS {
                    self.stalls.push(w);
                } else {
                    self.stalls_truncated += 1;
                }
            }
        } else {
            self.first = Some((t_s, now));
        }
        self.last = Some((t_s, now));
    }

    /// The report so far (`None` before two readings).
    pub fn report(&self) -> Option<HostReport> {
        let ((t0, a), (t1, b)) = (self.first?, self.last?);
        if t1 <= t0 {
            return None;
        }
        let steal_ticks = b.steal_ticks.saturating_sub(a.steal_ticks);
        let total_ticks = b.total_ticks.saturating_sub(a.total_ticks);
        Some(HostReport {
            window_ms: self.window_s * 1000.0,
            covered_s: t1 - t0,
            steal_ms: steal_ticks as f64 * self.ms_per_tick,
            steal_fraction: if total_ticks == 0 {
                0.0
            } else {
                steal_ticks as f64 / total_ticks as f64
            },
            cpu_pressure_ms: match (a.cpu_pressure_us, b.cpu_pressure_us) {
                (Some(x), Some(y)) => Some(y.saturating_sub(x) as f64 / 1000.0),
                _ => None,
            },
            worst: self.worst,
            stalls: self.stalls.clone(),
            stalls_truncated: self.stalls_truncated,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const STAT: &str = "cpu  2710396 14114 265059 1685291 5116 0 1722 55134 0 0\n\
                        cpu0 1342054 6417 133540 855815 1438 0 154 27592 0 0\nintr 1 2\n";

    #[test]
    fn proc_stat_gives_the_aggregate_steal_and_total() {
        let (steal, total) = parse_proc_stat(STAT).unwrap();
        assert_eq!(steal, 55134);
        assert_eq!(
            total,
            2710396 + 14114 + 265059 + 1685291 + 5116 + 1722 + 55134
        );
        assert_eq!(parse_proc_stat("cpu0 1 2 3\n"), None);
        assert_eq!(parse_proc_stat("cpu  1 2 3 4\n"), None, "no steal field");
        assert_eq!(parse_proc_stat("cpu  1 x 3 4 5 6 7 8\n"), None);
    }

    #[test]
    fn pressure_gives_the_some_total() {
        let psi = "some avg10=0.22 avg60=2.27 avg300=3.07 total=2379104881\n\
                   full avg10=0.00 avg60=0.00 avg300=0.00 total=0\n";
        assert_eq!(parse_cpu_pressure(psi), Some(2379104881));
        assert_eq!(parse_cpu_pressure("full total=3\n"), None);
    }

    fn at(steal_ticks: u64, total_ticks: u64, psi_us: u64) -> HostCounters {
        HostCounters {
            steal_ticks,
            total_ticks,
            cpu_pressure_us: Some(psi_us),
        }
    }

    #[test]
    fn windows_with_steal_are_listed_and_the_totals_cover_the_flight() {
        let mut w = HostWatch::new(0.1, 100);
        assert!(w.due(0.0));
        w.sample(0.0, at(100, 1000, 0));
        assert!(!w.due(0.05) && w.due(0.1));
        assert_eq!(w.report(), None, "one reading covers nothing");
        w.sample(0.1, at(100, 1020, 2_000));
        w.sample(0.2, at(103, 1040, 40_000));
        w.sample(0.3, at(104, 1060, 41_000));
        let r = w.report().unwrap();
        assert_eq!(r.steal_ms, 40.0);
        assert!((r.steal_fraction - 4.0 / 60.0).abs() < 1e-12);
        assert_eq!(r.cpu_pressure_ms, Some(41.0));
        assert_eq!(r.stalls.len(), 2);
        assert_eq!((r.stalls[0].from_s, r.stalls[0].to_s), (0.1, 0.2));
        assert_eq!(r.stalls[0].steal_ms, 30.0);
        assert_eq!(r.stalls[0].cpu_pressure_ms, Some(38.0));
        assert_eq!(r.worst, Some(r.stalls[0]));
        assert!(r.stalled_near(0.25, 0.26, 0.05));
        assert!(!r.stalled_near(0.45, 0.5, 0.1));
        assert!(r.stalled_near(0.45, 0.5, 0.16));
        assert_eq!(
            r.describe(),
            "stole 40 ms of CPU time (6.67 %) in 2 window(s) of 100 ms; worst 30 ms in 100 ms at t = 0.10 s"
        );
    }

    #[test]
    fn the_list_is_bounded_and_the_rest_counted() {
        let mut w = HostWatch::new(0.1, 100);
        for i in 0..(MAX_STALLS as u64 + 7) {
            w.sample(i as f64 * 0.1, at(i, 20 * i, 0));
        }
        let r = w.report().unwrap();
        assert_eq!(r.stalls.len(), MAX_STALLS);
        assert_eq!(r.stalls_truncated, 6, "the first reading opens no window");
    }

    #[test]
    fn a_report_round_trips_through_json() {
        let mut w = HostWatch::new(0.1, 100);
        w.sample(1.0, at(0, 0, 0));
        w.sample(1.1, at(2, 20, 5));
        let r = w.report().unwrap();
        let back: HostReport = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
        assert_eq!(back, r);
    }
}
