//! What a controller swap or fail-over did to the flight: actuator-command gaps at the plant and
//! the position deviation in the seconds after it, against the hover error just before it.

/// How long after a transition its effect is measured, s.
pub const AFTER_S: f64 = 2.0;
/// The hover error before a transition: mean error vector over this long before it, s.
pub const BEFORE_S: f64 = 0.5;
/// Gaps kept for the evaluation (`actuator.gaps`; `aerograsp chaos` attributes them to its
/// faults); later ones are only counted. Allocated once, at the start.
pub const MAX_GAPS: usize = 4096;

pub use aerograsp_protocol::TransitionReport;

#[derive(Debug, Clone)]
struct Open {
    report: TransitionReport,
    before: [f64; 3],
}

/// Collects transitions, command gaps and position errors; allocation happens only when a
/// transition begins (rare), never per sample.
#[derive(Debug, Clone)]
pub struct TransitionMonitor {
    actuator_period_s: f64,
    /// Recent (t, e) at the evaluation rate, for ē_before.
    recent: Vec<(f64, [f64; 3])>,
    recent_len: usize,
    recent_head: usize,
    open: Vec<Open>,
    done: Vec<TransitionReport>,
    /// Gaps seen so far: (start, end, missed).
    gaps: Vec<(f64, f64, u64)>,
    last_command_s: Option<f64>,
    pub missed_total: u64,
    pub max_gap_s: f64,
}

impl TransitionMonitor {
    /// `eval_rate_hz`: how often `position_error` is called.
    pub fn new(actuator_period_s: f64, eval_rate_hz: f64) -> Self {
        let n = ((BEFORE_S * eval_rate_hz).ceil() as usize).max(1);
        Self {
            actuator_period_s,
            recent: vec![(f64::NEG_INFINITY, [0.0; 3]); n],
            recent_len: 0,
            recent_head: 0,
            open: Vec::with_capacity(8),
            done: Vec::with_capacity(32),
            gaps: Vec::with_capacity(MAX_GAPS),
            last_command_s: None,
            missed_total: 0,
            max_gap_s: 0.0,
        }
    }

    /// Periods missed in a gap between two valid commands: a command up to 3/4 of a period
    /// late is jitter, not a missed cycle.
    pub fn missed_in_gap(gap_s: f64, period_s: f64) -> u64 {
        (gap_s / period_s - 0.75).floor().max(0.0) as u64
    }

    /// A valid actuator command arrived at mission time `t_s`.
    pub fn command(&mut self, t_s: f64) {
        if let Some(last) = self.last_command_s {
            let gap = t_s - last;
            self.max_gap_s = self.max_gap_s.max(gap);
            let missed = Self::missed_in_gap(gap, self.actuator_period_s);
            if missed > 0 {
                self.missed_total += missed;
                if self.gaps.len() < MAX_GAPS {
                    self.gaps.push((last, t_s, missed));
                }
            }
            for o in &mut self.open {
                if last >= o.report.effective_s - BEFORE_S || t_s >= o.report.effective_s - BEFORE_S
                {
                    o.report.max_command_gap_ms = o.report.max_command_gap_ms.max(gap * 1e3);
                    o.report.missed_actuator_cycles += missed;
                }
            }
        }
        self.last_command_s = Some(t_s);
    }

    /// The position error (truth − setpoint) at mission time `t_s`.
    pub fn position_error(&mut self, t_s: f64, e: [f64; 3]) {
        let n = self.recent.len();
        self.recent[self.recent_head] = (t_s, e);
        self.recent_head = (self.recent_head + 1) % n;
        self.recent_len = (self.recent_len + 1).min(n);
        let mut i = 0;
        while i < self.open.len() {
            let o = &mut self.open[i];
            if t_s >= o.report.effective_s {
                let d = ((e[0] - o.before[0]).powi(2)
                    + (e[1] - o.before[1]).powi(2)
                    + (e[2] - o.before[2]).powi(2))
                .sqrt();
                o.report.max_position_deviation_m = o.report.max_position_deviation_m.max(d);
            }
            if t_s >= o.report.effective_s + AFTER_S {
                let mut r = self.open.swap_remove(i).report;
                r.complete = true;
                self.done.push(r);
            } else {
                i += 1;
            }
        }
    }

    /// The generation in control of `slot` changes at mission time `effective_s` (now or a
    /// little later). Gaps already seen within BEFORE_S before it are attributed to it.
    pub fn transition(&mut self, slot: u32, from: u32, to: u32, effective_s: f64) {
        let (mut sum, mut count) = ([0.0; 3], 0);
        for (t, e) in &self.recent[..] {
            if *t >= effective_s - BEFORE_S && *t < effective_s {
                for k in 0..3 {
                    sum[k] += e[k];
                }
                count += 1;
            }
        }
        let before = if count > 0 {
            [
                sum[0] / count as f64,
                sum[1] / count as f64,
                sum[2] / count as f64,
            ]
        } else {
            // Nothing recorded yet in the window: the newest error.
            self.recent[(self.recent_head + self.recent.len() - 1) % self.recent.len()].1
        };
        let mut report = TransitionReport {
            slot,
            from_generation: from,
            to_generation: to,
            effective_s,
            missed_actuator_cycles: 0,
            max_command_gap_ms: 0.0,
            max_position_deviation_m: 0.0,
            hover_error_before_m: (before[0].powi(2) + before[1].powi(2) + before[2].powi(2))
                .sqrt(),
            complete: false,
        };
        for (start, end, missed) in &self.gaps {
            if *end >= effective_s - BEFORE_S {
                report.missed_actuator_cycles += missed;
                report.max_command_gap_ms = report.max_command_gap_ms.max((end - start) * 1e3);
            }
        }
        self.open.push(Open { report, before });
    }

    /// The run ended at `t_s`: a gap still open (commands stopped) counts as missed cycles.
    pub fn finish(&mut self, t_s: f64) {
        let Some(last) = self.last_command_s else {
            return;
        };
        let gap = t_s - last;
        let missed = Self::missed_in_gap(gap, self.actuator_period_s);
        if missed > 0 {
            self.missed_total += missed;
            self.max_gap_s = self.max_gap_s.max(gap);
            if self.gaps.len() < MAX_GAPS {
                self.gaps.push((last, t_s, missed));
            }
            for o in &mut self.open {
                o.report.missed_actuator_cycles += missed;
                o.report.max_command_gap_ms = o.report.max_command_gap_ms.max(gap * 1e3);
            }
        }
        self.last_command_s = None;
    }

    /// Every transition, finished or not (at the end of a run), in time order.
    pub fn reports(&self) -> Vec<TransitionReport> {
        let mut v = self.done.clone();
        v.extend(self.open.iter().map(|o| o.report.clone()));
        v.sort_by(|a, b| a.effective_s.total_cmp(&b.effective_s));
        v
    }

    /// The gaps with missed cycles so far, (start s, end s, missed), in time order (the first
    /// [`MAX_GAPS`]).
    pub fn gaps(&self) -> &[(f64, f64, u64)] {
        &self.gaps
    }

    /// Missed cycles in gaps beyond the first [`MAX_GAPS`] (not in [`Self::gaps`]).
    pub fn gaps_truncated_cycles(&self) -> u64 {
        self.missed_total - self.gaps.iter().map(|g| g.2).sum::<u64>()
    }

    /// The current gap since the last valid command, s (0 before the first).
    pub fn gap_now(&self, t_s: f64) -> f64 {
        self.last_command_s.map(|l| t_s - l).unwrap_or(0.0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn jitter_is_not_a_missed_cycle_but_a_lost_command_is() {
        let p = 0.002;
        assert_eq!(TransitionMonitor::missed_in_gap(0.002, p), 0);
        assert_eq!(TransitionMonitor::missed_in_gap(0.003, p), 0);
        assert_eq!(TransitionMonitor::missed_in_gap(0.004, p), 1);
        assert_eq!(TransitionMonitor::missed_in_gap(0.006, p), 2);
        assert_eq!(TransitionMonitor::missed_in_gap(0.1, p), 49);
    }

    #[test]
    fn a_gap_around_a_failover_is_attributed_to_it() {
        let mut m = TransitionMonitor::new(0.002, 100.0);
        for i in 0..=500 {
            let t = i as f64 * 0.002;
            m.command(t);
            if i % 5 == 0 {
                m.position_error(t, [0.001, 0.0, 0.0]);
            }
        }
        // The active one dies at 1.0; the standby's commands reach the plant from 1.006.
        m.transition(3, 1, 2, 1.004);
        for i in 503..1750 {
            let t = i as f64 * 0.002;
            m.command(t);
            m.position_error(t, [0.001, 0.0, 0.01]);
        }
        let r = m.reports();
        assert_eq!(r.len(), 1);
        // 1.0 → 1.006 is 3 periods: 2 commands missing.
        assert_eq!(r[0].missed_actuator_cycles, 2, "{r:?}");
        assert!((r[0].max_command_gap_ms - 6.0).abs() < 0.01, "{r:?}");
        assert!((r[0].max_position_deviation_m - 0.01).abs() < 1e-9, "{r:?}");
        assert!((r[0].hover_error_before_m - 0.001).abs() < 1e-9);
        assert!(r[0].complete);
        assert_eq!(m.missed_total, 2);
    }

    #[test]
    fn a_transition_without_gaps_reports_none() {
        let mut m = TransitionMonitor::new(0.002, 100.0);
        for i in 0..2000 {
            let t = i as f64 * 0.002;
            if i == 500 {
                m.transition(4, 1, 2, t);
            }
            m.command(t);
            if i % 5 == 0 {
                m.position_error(t, [0.0, 0.0, if t > 1.0 { 0.003 } else { 0.0 }]);
            }
        }
        let r = &m.reports()[0];
        assert_eq!(r.missed_actuator_cycles, 0);
        assert!((r.max_command_gap_ms - 2.0).abs() < 1e-6);
        assert!((r.max_position_deviation_m - 0.003).abs() < 1e-12);
    }

    #[test]
    fn commands_that_never_come_back_count_to_the_end() {
        let mut m = TransitionMonitor::new(0.002, 100.0);
        m.command(1.0);
        m.finish(2.0);
        assert_eq!(m.missed_total, 499);
        assert!((m.max_gap_s - 1.0).abs() < 1e-12);
    }

    #[test]
    fn an_unfinished_window_is_reported_incomplete() {
        let mut m = TransitionMonitor::new(0.002, 100.0);
        m.position_error(0.0, [0.0; 3]);
        m.transition(1, 1, 2, 0.5);
        m.position_error(1.0, [0.0, 0.02, 0.0]);
        let r = &m.reports()[0];
        assert!(!r.complete);
        assert!((r.max_position_deviation_m - 0.02).abs() < 1e-12);
    }
}
