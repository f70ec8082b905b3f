//! Watchdogs that act: the generation in control of every role (and every process's heartbeat)
//! is judged continuously, not only during a swap. A fault is declared when the evidence for it
//! exists — the *detectable* instant — and acted on in the same pass:
//!
//! - **invalid outputs**: `invalid_limit` of the generation's last `invalid_window` outputs were
//!   invalid (NaN, out of range); detectable when the `invalid_limit`-th arrives. One stray
//!   sample is not a fault.
//! - **hung** (real time): its newest valid output is older than `output_timeout_periods` of its
//!   periods while its standby's is not. The standby reads the same inputs, so a fresh standby
//!   output says the inputs are there and the active one is not using them; with both stale the
//!   loop is starved of input (an upstream fault), and failing over would not help.
//! - **silent** (real time): its newest heartbeat is older than `heartbeat_timeout_ms` (every
//!   process but plant-sim, with or without a standby).
//! - **stalled lockstep clock**: the sim clock has not moved for `lockstep_stall_s` of wall time;
//!   members the OS reports stopped are the ones the clock waits for.
//!
//! Acting: with a healthy standby (alive, listed, not itself failing) the role fails over at
//! once, then the faulty process is killed; without one it is killed and its death is handled
//! like any other (restart per policy; meanwhile the plant's actuator fail-safe holds). A
//! process in control that hangs or publishes garbage is never trusted to recover by itself.

use std::collections::{BTreeMap, VecDeque};

use aerograsp_config::Mode;
use aerograsp_protocol::ProcessState;
use aerograsp_samples::{Reject, SampleHeader};

use super::events::Event;
use super::members::{Children, Part};
use super::supervisor::Supervisor;

/// What the watchdog knows of one generation's outputs.
#[derive(Debug, Clone, Default)]
pub struct OutputHealth {
    /// Ensemble clock of its newest valid output.
    pub newest_valid_ns: Option<u64>,
    /// Since when its valid outputs have come without a gap longer than the `gap_ns` given to
    /// [`Self::record`]: how long it has been fresh, not only whether it is.
    pub streak_since_ns: Option<u64>,
    /// Verdicts of its last `invalid_window` outputs (true: invalid), oldest first.
    recent: VecDeque<bool>,
    invalid: u32,
    /// When `invalid_limit` of the window were first invalid, and the last reason.
    pub burst: Option<(u64, Reject)>,
}

impl OutputHealth {
    /// One output published at `t_ns` with its content verdict; a valid one more than `gap_ns`
    /// after the previous valid one starts a new streak.
    pub fn record(
        &mut self,
        t_ns: u64,
        verdict: Result<(), Reject>,
        window: u32,
        limit: u32,
        gap_ns: u64,
    ) {
        if verdict.is_ok() {
            let continues = self
                .newest_valid_ns
                .is_some_and(|n| t_ns <= n.saturating_add(gap_ns));
            if !continues {
                self.streak_since_ns = Some(t_ns);
            }
            self.newest_valid_ns = Some(self.newest_valid_ns.map_or(t_ns, |n| n.max(t_ns)));
        }
        let bad = verdict.is_err();
        self.recent.push_back(bad);
        self.invalid += bad as u32;
        // Trim before judging: the burst is `limit` invalid among the last `window` outputs,
        // this one included, never among `window + 1`.
        while self.recent.len() > window as usize {
            if self.recent.pop_front() == Some(true) {
                self.invalid -= 1;
            }
        }
        if let Err(r) = verdict {
            if self.invalid >= limit && self.burst.is_none() {
                self.burst = Some((t_ns, r));
            }
        }
    }

    /// When its output became overdue by `timeout_ns` (the hang was detectable), if it is at
    /// `now_ns`. Before its first valid output nothing is overdue (heartbeats cover start-up).
    pub fn overdue_since(&self, now_ns: u64, timeout_ns: u64) -> Option<u64> {
        let due = self.newest_valid_ns? + timeout_ns;
        (now_ns > due).then_some(due)
    }

    /// Fresh at `now_ns` and not failing.
    pub fn healthy(&self, now_ns: u64, timeout_ns: u64, judge_age: bool) -> bool {
        self.burst.is_none()
            && (!judge_age
                || self
                    .newest_valid_ns
                    .is_some_and(|t| now_ns <= t + timeout_ns))
    }
}

/// The watchdogs' state across passes.
#[derive(Debug, Default)]
pub struct Watchdog {
    /// Per (slot, generation) of every role member judged.
    pub outputs: BTreeMap<(usize, u32), OutputHealth>,
    /// Lockstep: the plant clock last seen and the wall time it was first seen at.
    clock_seen: Option<(u64, u64)>,
}

/// A fault found by a watchdog.
struct Finding {
    slot: usize,
    generation: u32,
    why: String,
    /// Ensemble clock at which it was detectable.
    detectable_ns: u64,
}

impl<C: Children> Supervisor<C> {
    /// Any output of a role's topic (every generation publishes; consumers use one), with its
    /// content verdict, seen at `wall_ns`.
    pub fn on_output(&mut self, h: &SampleHeader, verdict: Result<(), Reject>, wall_ns: u64) {
        let slot = h.producer as usize;
        let judged = self.members.iter().any(|m| {
            m.slot == slot
                && m.generation == h.generation
                && m.alive()
                && matches!(m.part, Part::Active | Part::Standby)
        });
        if !judged {
            return;
        }
        // Real time: a publish stamp from the future (a wrong clock) counts as now.
        let t = match self.mode {
            Mode::Realtime => h.t_publish_ns.min(wall_ns),
            Mode::Lockstep => h.t_publish_ns,
        };
        let s = &self.ens.supervisor;
        let (window, limit) = (s.invalid_window, s.invalid_limit);
        // A streak breaks at a gap of half the output timeout: what the hung rule asks of the
        // standby it compares with.
        let gap = self.output_timeout_ns(slot) / 2;
        self.watch
            .outputs
            .entry((slot, h.generation))
            .or_default()
            .record(t, verdict, window, limit, gap);
    }

    /// Judge every watched generation; act on what fails.
    pub(crate) fn watchdogs(&mut self, wall_ns: u64) {
        if self.epoch_ns == 0 {
            return;
        }
        let mut found = self.invalid_outputs();
        if self.mode == Mode::Realtime {
            found.extend(self.hung_outputs(wall_ns));
            found.extend(self.silent_heartbeats(wall_ns));
        } else {
            found.extend(self.stalled_clock(wall_ns));
        }
        for f in found {
            self.condemn(f, wall_ns);
        }
    }

    /// Members still to be judged: alive, in control or standing by, not already condemned.
    fn judged(&self) -> impl Iterator<Item = &super::members::Member> {
        self.members.iter().filter(|m| {
            m.alive()
                && m.ready
                && m.kill_reason.is_none()
                && matches!(m.part, Part::Active | Part::Standby)
                && m.slot != self.plant_slot
        })
    }

    fn invalid_outputs(&self) -> Vec<Finding> {
        self.judged()
            .filter(|m| m.part == Part::Active)
            .filter_map(|m| {
                let (at, reject) = self.watch.outputs.get(&(m.slot, m.generation))?.burst?;
                let s = &self.ens.supervisor;
                Some(Finding {
                    slot: m.slot,
                    generation: m.generation,
                    why: format!(
                        "{} (generation {}) published {} invalid outputs within {} ({reject:?})",
                        m.name, m.generation, s.invalid_limit, s.invalid_window
                    ),
                    detectable_ns: at,
                })
            })
            .collect()
    }

    fn output_timeout_ns(&self, slot: usize) -> u64 {
        let period = self.ens.processes[slot].timing.period_ns();
        self.ens.supervisor.output_timeout_ns(period)
    }

    /// A healthy standby of `slot` (member index): listed, ready, not failing, and (real time)
    /// its own output fresh.
    pub(crate) fn healthy_standby(&self, slot: usize, now_ns: u64) -> Option<usize> {
        self.standby_fresh_within(slot, now_ns, self.output_timeout_ns(slot))
    }

    /// As [`Self::healthy_standby`], its output no older than `timeout`.
    fn standby_fresh_within(&self, slot: usize, now_ns: u64, timeout: u64) -> Option<usize> {
        let judge_age = self.mode == Mode::Realtime;
        self.members.iter().position(|m| {
            m.slot == slot
                && m.part == Part::Standby
                && m.alive()
                && m.in_table
                && m.ready
                && m.kill_reason.is_none()
                // Lockstep judges no ages: a standby with no output seen yet is not failing.
                && self
                    .watch
                    .outputs
                    .get(&(slot, m.generation))
                    .map_or(!judge_age, |h| h.healthy(now_ns, timeout, judge_age))
        })
    }

    fn hung_outputs(&self, now_ns: u64) -> Vec<Finding> {
        self.judged()
            .filter(|m| m.part == Part::Active)
            .filter_map(|m| {
                let timeout = self.output_timeout_ns(m.slot);
                let health = self.watch.outputs.get(&(m.slot, m.generation))?;
                let due = health.overdue_since(now_ns, timeout)?;
                // Starved of input (the standby is stale too): not this process's fault. The
                // standby must have published within half the timeout, i.e. well after the
                // active went silent: when both stop together (an upstream death) the standby's
                // last output is only a cycle younger, and that is no evidence of a hang.
                let sb = self.standby_fresh_within(m.slot, now_ns, timeout / 2)?;
                // ... and have been publishing for half a timeout already: when both starve and
                // their input comes back (an upstream hang ends), the standby's first output can
                // beat the active's by a cycle. Seen in a soak: the estimator hung 300 ms and the
                // healthy attitude controller in control was failed over as it resumed.
                let since = self.watch.outputs.get(&(m.slot, self.members[sb].generation))?;
                if self.mode == Mode::Realtime
                    && since
                        .streak_since_ns
                        .is_none_or(|t| now_ns < t.saturating_add(timeout / 2))
                {
                    return None;
                }
                Some(Finding {
                    slot: m.slot,
                    generation: m.generation,
                    why: format!(
                        "{} (generation {}) hung: no valid output for {:.1} ms ({} periods) while its standby's are fresh",
                        m.name,
                        m.generation,
                        (now_ns - due + timeout) as f64 * 1e-6,
                        self.ens.supervisor.output_timeout_periods
                    ),
                    detectable_ns: due,
                })
            })
            .collect()
    }

    fn silent_heartbeats(&self, now_ns: u64) -> Vec<Finding> {
        let timeout = self.ens.supervisor.heartbeat_timeout_ns();
        self.judged()
            .filter_map(|m| {
                // Only a loop that has been cycling: `Ready` heartbeats carry no time, and a
                // start-up that never gets going is the ready timeouts' business.
                let h = m.last?;
                if ProcessState::from_u32(h.state) != Some(ProcessState::Running) {
                    return None;
                }
                let due = h.header.t_publish_ns.min(now_ns) + timeout;
                (now_ns > due).then(|| Finding {
                    slot: m.slot,
                    generation: m.generation,
                    why: format!(
                        "{} (generation {}) silent: no heartbeat for {:.0} ms",
                        m.label(),
                        m.generation,
                        (now_ns - due + timeout) as f64 * 1e-6
                    ),
                    detectable_ns: due,
                })
            })
            .collect()
    }

    /// Lockstep: the clock waits for every member, so one hung member stops it. After
    /// `lockstep_stall_s` of wall time on one tick, the members the OS reports stopped are it.
    fn stalled_clock(&mut self, wall_ns: u64) -> Vec<Finding> {
        let clock = self.plant_clock_ns();
        let finished = self
            .plant_last()
            .and_then(|h| ProcessState::from_u32(h.state))
            .is_some_and(|s| s != ProcessState::Running);
        let since = match self.watch.clock_seen {
            Some((c, since)) if c == clock && !finished => since,
            _ => {
                self.watch.clock_seen = Some((clock, wall_ns));
                return Vec::new();
            }
        };
        let stall = self.ens.supervisor.lockstep_stall_ns();
        if wall_ns.saturating_sub(since) < stall {
            return Vec::new();
        }
        self.judged()
            .filter(|m| self.children.is_stopped(m.slot, m.generation))
            .map(|m| Finding {
                slot: m.slot,
                generation: m.generation,
                why: format!(
                    "{} (generation {}) stopped: the lockstep clock has waited for it at t = {:.3} s for {:.1} s",
                    m.label(),
                    m.generation,
                    clock as f64 * 1e-9,
                    wall_ns.saturating_sub(since) as f64 * 1e-9
                ),
                detectable_ns: clock,
            })
            .collect()
    }

    /// Act on a fault: fail over to a healthy standby at once (the faulty one is then killed
    /// and its slot restarted per policy), else kill it and let its death be handled.
    fn condemn(&mut self, f: Finding, wall_ns: u64) {
        let Some(i) = self.member_index(f.slot, f.generation) else {
            return;
        };
        if self.members[i].kill_reason.is_some() || !self.members[i].alive() {
            return;
        }
        let active = self.members[i].part == Part::Active;
        let standby = if active {
            self.healthy_standby(f.slot, self.clock_ns(wall_ns))
        } else {
            None
        };
        self.event(Event::WatchdogKill { why: f.why.clone() });
        match standby {
            Some(sb) => {
                self.fail_over(f.slot, f.generation, sb, &f.why, f.detectable_ns, wall_ns);
                self.members[i].part = Part::Killed;
                self.kill_member(i, f.why);
                self.plan_restart(f.slot, wall_ns);
            }
            None => self.kill_member(i, f.why),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn bad() -> Result<(), Reject> {
        Err(Reject::NotFinite)
    }

    #[test]
    fn a_streak_of_valid_outputs_restarts_after_a_gap() {
        let mut h = OutputHealth::default();
        h.record(100, Ok(()), 10, 3, 10);
        h.record(105, Ok(()), 10, 3, 10);
        h.record(110, bad(), 10, 3, 10);
        h.record(115, Ok(()), 10, 3, 10);
        assert_eq!(
            h.streak_since_ns,
            Some(100),
            "no gap longer than 10 between valid ones"
        );
        // 40 without a valid output (an upstream hang): the next one starts a new streak.
        h.record(155, Ok(()), 10, 3, 10);
        assert_eq!(h.streak_since_ns, Some(155));
    }

    #[test]
    fn a_burst_is_limit_invalid_within_the_window_and_no_wider() {
        // Window 3, limit 2: bad, good, good, bad spans four outputs, so no burst.
        let mut h = OutputHealth::default();
        h.record(1, bad(), 3, 2, 10);
        h.record(2, Ok(()), 3, 2, 10);
        h.record(3, Ok(()), 3, 2, 10);
        h.record(4, bad(), 3, 2, 10);
        assert!(h.burst.is_none(), "{:?}", h.burst);
        assert_eq!(h.newest_valid_ns, Some(3));
        // good, bad, bad: two of the last three.
        h.record(5, bad(), 3, 2, 10);
        assert_eq!(h.burst, Some((5, Reject::NotFinite)));
        // The first burst is kept.
        h.record(6, bad(), 3, 2, 10);
        assert_eq!(h.burst.map(|b| b.0), Some(5));
    }

    #[test]
    fn a_limit_of_one_fails_on_the_first_invalid_output() {
        let mut h = OutputHealth::default();
        h.record(1, Ok(()), 4, 1, 10);
        assert!(h.burst.is_none());
        h.record(2, bad(), 4, 1, 10);
        assert_eq!(h.burst.map(|b| b.0), Some(2));
    }
}
