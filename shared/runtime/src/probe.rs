//! The reference probe: an empty loop at a given rate with the services' own timer and
//! scheduling settings. What it measures is what this machine can do at that moment (what
//! cyclictest measures), so every service figure can be set beside it.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use aerograsp_config::Sched;
use aerograsp_profiling::ProcessProfile;
use anyhow::{Context, Result};

use crate::clock::{monotonic_ns, PeriodicTimer};

/// Settings of one probe.
#[derive(Debug, Clone)]
pub struct ProbeArgs {
    pub rate_hz: f64,
    pub sched: Sched,
    pub priority: i32,
    pub cpus: Vec<usize>,
    pub lock_memory: bool,
    /// As the process it stands beside (see `PeriodicTimer::advance`).
    pub catch_up_cycles: u64,
    /// Where the profile is written on SIGINT/SIGTERM.
    pub out: PathBuf,
}

impl ProbeArgs {
    /// Name used in reports, e.g. `probe-500`.
    pub fn name(&self) -> String {
        format!("probe-{}", self.rate_hz)
    }
}

/// The probe's phase in its period: 500 µs before the period's end, i.e. 500 µs after a whole
/// millisecond, where the services' loops (on the millisecond grid, done within ≈ 400 µs) are not
/// running. At phase 0 it woke with the loops of its rate and measured how long it waited behind
/// them (p99 2.0x cyclictest's at the same priority, README "Profiling"), not what the machine
/// can do. cyclictest beside it is aligned to the same phase (`--secaligned`), so the two
/// measure the same moment.
pub fn phase_ns(period_ns: u64) -> u64 {
    const BEFORE_END_NS: u64 = 500_000;
    if period_ns > 2 * BEFORE_END_NS {
        period_ns - BEFORE_END_NS
    } else {
        period_ns / 2
    }
}

/// Run until SIGINT/SIGTERM, then write the profile.
pub fn run(a: ProbeArgs) -> Result<()> {
    crate::realtime::die_with_parent();
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the signal handler")?;
    }
    let name = a.name();
    for w in crate::realtime::apply(a.sched, a.priority, &a.cpus, a.lock_memory) {
        tracing::warn!("{name}: {w}");
    }
    let period_ns = (1e9 / a.rate_hz).round() as u64;
    let mut profile = ProcessProfile::new(&name, a.rate_hz, (a.rate_hz * 600.0) as usize);
    let mut timer = PeriodicTimer::start(period_ns, phase_ns(period_ns));
    while !stop.load(Ordering::SeqCst) {
        let (scheduled, t0) = timer.wait();
        // The services' loops check their stop flag here too; the probe's body is otherwise empty.
        let t1 = monotonic_ns();
        profile.record_cycle(t0, t0.saturating_sub(scheduled), t1 - t0);
        timer.advance(t1, a.catch_up_cycles);
    }
    profile
        .save(&a.out)
        .map_err(|e| anyhow::anyhow!("writing {}: {e}", a.out.display()))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::phase_ns;

    #[test]
    fn the_probe_wakes_half_a_millisecond_after_a_whole_millisecond() {
        assert_eq!(phase_ns(1_000_000), 500_000); // 1 kHz
        assert_eq!(phase_ns(2_000_000), 1_500_000); // 500 Hz
        assert_eq!(phase_ns(10_000_000), 9_500_000); // 100 Hz
        assert_eq!(phase_ns(500_000), 250_000); // 2 kHz: mid-period
    }
}
