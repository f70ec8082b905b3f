//! CLOCK_MONOTONIC time and absolute-deadline sleeping (never `sleep(period)`).

/// CPU time the calling thread has run, ns (`CLOCK_THREAD_CPUTIME_ID`): unlike the monotonic
/// clock it does not advance while the thread is preempted or asleep. A system call (no vDSO
/// path), so read only where it is asked for (profiling).
pub fn thread_cpu_ns() -> u64 {
    clock_ns(libc::CLOCK_THREAD_CPUTIME_ID)
}

/// Nanoseconds of CLOCK_MONOTONIC, the real-time ensemble clock shared by every process.
pub fn monotonic_ns() -> u64 {
    clock_ns(libc::CLOCK_MONOTONIC)
}

fn clock_ns(clock: libc::clockid_t) -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the valid timespec we pass.
    unsafe {
        libc::clock_gettime(clock, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Sleep until the absolute CLOCK_MONOTONIC time `t_ns` (restarts after signals).
pub fn sleep_until_ns(t_ns: u64) {
    let ts = libc::timespec {
        tv_sec: (t_ns / 1_000_000_000) as libc::time_t,
        tv_nsec: (t_ns % 1_000_000_000) as libc::c_long,
    };
    loop {
        // SAFETY: a valid timespec; a null remainder is allowed with TIMER_ABSTIME.
        let rc = unsafe {
            libc::clock_nanosleep(
                libc::CLOCK_MONOTONIC,
                libc::TIMER_ABSTIME,
                &ts,
                std::ptr::null_mut(),
            )
        };
        if rc != libc::EINTR {
            return;
        }
        if monotonic_ns() >= t_ns {
            return;
        }
    }
}

/// One cycle of a periodic service.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Cycle {
    /// Cycle number, from 0.
    pub index: u64,
    /// Ensemble time of this cycle (sim time in lockstep), ns.
    pub now_ns: u64,
    /// When the cycle was scheduled to start, ns (equals `now_ns` in lockstep).
    pub scheduled_ns: u64,
    /// Elapsed ensemble time since the loop started, ns.
    pub since_start_ns: u64,
}

/// Absolute-deadline periodic timer on CLOCK_MONOTONIC, phase-aligned to whole periods of the
/// shared clock. Services and the reference probe use this one timer, so the probe measures
/// exactly what the services' loops can get from the machine.
#[derive(Debug, Clone, Copy)]
pub struct PeriodicTimer {
    period_ns: u64,
    start_ns: u64,
    scheduled_ns: u64,
}

impl PeriodicTimer {
    /// First deadline: the next whole period of the shared clock, plus `phase_ns`.
    pub fn start(period_ns: u64, phase_ns: u64) -> Self {
        let start_ns = (monotonic_ns() / period_ns + 1) * period_ns + phase_ns % period_ns;
        Self {
            period_ns,
            start_ns,
            scheduled_ns: start_ns,
        }
    }

    /// Sleep until the next deadline; returns (scheduled, actual) start in ns.
    pub fn wait(&self) -> (u64, u64) {
        sleep_until_ns(self.scheduled_ns);
        (self.scheduled_ns, monotonic_ns())
    }

    pub fn start_ns(&self) -> u64 {
        self.start_ns
    }

    /// Move to the next deadline after a cycle that ended at `end_ns`. Up to `catch_up` missed
    /// boundaries are still run, late and back to back (a simulated sensor must not lose samples
    /// because the host was busy); beyond that the loop skips to the first boundary after the end
    /// of the cycle rather than bursting. Returns the number of boundaries skipped (no cycle
    /// will run for them), so every period of the run is either a cycle or counted.
    pub fn advance(&mut self, end_ns: u64, catch_up: u64) -> u64 {
        self.scheduled_ns += self.period_ns;
        let limit = self.scheduled_ns + (catch_up + 1) * self.period_ns;
        if end_ns >= limit {
            // The first boundary strictly after the end of the cycle.
            let behind = (end_ns - self.scheduled_ns) / self.period_ns + 1;
            self.scheduled_ns += behind * self.period_ns;
            behind
        } else {
            0
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timer_skips_missed_boundaries_instead_of_bursting() {
        let mut t = PeriodicTimer {
            period_ns: 10,
            start_ns: 100,
            scheduled_ns: 100,
        };
        assert_eq!(t.advance(105, 0), 0); // on time
        assert_eq!(t.scheduled_ns, 110);
        // Ended 2.5 periods late: next deadline in the future, on the grid; 120 and 130 skipped.
        assert_eq!(t.advance(135, 0), 2);
        assert_eq!(t.scheduled_ns, 140);
        assert!(t.scheduled_ns > 135 && (t.scheduled_ns - 100).is_multiple_of(10));
    }

    #[test]
    fn timer_catches_up_a_bounded_number_of_boundaries() {
        let mut t = PeriodicTimer {
            period_ns: 10,
            start_ns: 100,
            scheduled_ns: 100,
        };
        // Ended 2.5 periods late with catch-up 3: the missed boundaries 110, 120, 130 still run.
        assert_eq!(t.advance(125, 3), 0);
        assert_eq!(t.scheduled_ns, 110);
        assert_eq!(t.advance(126, 3), 0);
        assert_eq!(t.scheduled_ns, 120);
        // Far too late: skip past the end like catch-up 0 (130 ... 500 are not run).
        assert_eq!(t.advance(500, 3), 38);
        assert_eq!(t.scheduled_ns, 510);
    }
}
