//! Whether the supervisor is still there, as a child sees it. Children do not die with the
//! supervisor (a vehicle must not fall because its supervisor crashed): they keep flying on the
//! last table and say, once, in their log that the supervisor went silent, and again when one
//! (a restarted supervisor that adopted the ensemble) speaks again.
//!
//! The supervisor republishes its run-state command every [`SUPERVISOR_BEAT_NS`] with a fresh
//! `t_publish` (CLOCK_MONOTONIC in both modes); a child calls [`SupervisorLiveness::observe`]
//! at its heartbeats with that stamp and the wall clock.

/// How often the supervisor republishes its command.
pub const SUPERVISOR_BEAT_NS: u64 = 100_000_000;
/// Silence after which a child reports the supervisor lost: ten missed beats, so a supervisor
/// descheduled for a few hundred milliseconds on a loaded machine is not reported.
pub const SUPERVISOR_LOST_NS: u64 = 10 * SUPERVISOR_BEAT_NS;

/// A change in what a child knows of its supervisor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SupervisorChange {
    /// No beat for `silent_s` seconds.
    Lost { silent_s: f64 },
    /// Beats again after a loss.
    Back,
}

#[derive(Debug, Default)]
pub struct SupervisorLiveness {
    lost: bool,
    /// Newest beat stamp seen, to tell a new beat from the old one read again.
    last_beat_ns: u64,
    /// Wall clock when that beat was first seen.
    seen_at_ns: u64,
}

impl SupervisorLiveness {
    /// `beat_ns`: `t_publish` of the newest command read (None before any); `now_ns`:
    /// CLOCK_MONOTONIC. Returns a change at most once per loss and once per return.
    pub fn observe(&mut self, beat_ns: Option<u64>, now_ns: u64) -> Option<SupervisorChange> {
        let beat = beat_ns?;
        if beat != self.last_beat_ns {
            self.last_beat_ns = beat;
            self.seen_at_ns = now_ns;
            if self.lost {
                self.lost = false;
                return Some(SupervisorChange::Back);
            }
            return None;
        }
        let silent = now_ns.saturating_sub(self.seen_at_ns);
        if !self.lost && silent > SUPERVISOR_LOST_NS {
            self.lost = true;
            return Some(SupervisorChange::Lost {
                silent_s: silent as f64 * 1e-9,
            });
        }
        None
    }

    pub fn lost(&self) -> bool {
        self.lost
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn silence_is_reported_once_and_a_new_beat_once() {
        let mut l = SupervisorLiveness::default();
        assert_eq!(l.observe(None, 0), None, "no command yet: nothing to judge");
        assert_eq!(l.observe(Some(5), 10 * MS), None);
        // The same beat read again and again: silent, but not yet for long.
        assert_eq!(l.observe(Some(5), 900 * MS), None);
        assert_eq!(l.observe(Some(5), 1_000 * MS), None);
        let lost = l.observe(Some(5), 1_011 * MS);
        assert!(matches!(lost, Some(SupervisorChange::Lost { silent_s }) if silent_s > 1.0));
        assert!(l.lost());
        assert_eq!(l.observe(Some(5), 5_000 * MS), None, "reported once");
        assert_eq!(l.observe(Some(7), 5_100 * MS), Some(SupervisorChange::Back));
        assert!(!l.lost());
        assert_eq!(l.observe(Some(8), 5_200 * MS), None);
    }

    #[test]
    fn regular_beats_are_never_a_loss() {
        let mut l = SupervisorLiveness::default();
        for k in 0..1000u64 {
            // A beat every 100 ms, observed every 100 ms a little later.
            assert_eq!(l.observe(Some(k * 100 * MS), k * 100 * MS + 3 * MS), None);
        }
    }
}
