//! Lockstep and the recorder: a recording of a lockstep run is complete, every sample of every
//! topic, without the recorder being a member of the baton chain (a hand-off a tick would cost
//! the chain 5–6 µs, 15 % of a tick).
//!
//! The recorder drains its queues (each [`aerograsp_bus::RECORD_DEPTH`] deep) on its own CPU
//! while the chain runs. The clock master stamps each tick it starts in `started`; the recorder
//! reads `started` before a pass over every queue, and after the pass it has every sample of
//! the ticks before that value (they were published before the master moved on, and the
//! master's store publishes them to whoever reads it), so it stores that value as `drained`.
//! The master does not start tick `k` while `k − drained > SLACK_TICKS`: no queue ever holds
//! more than `SLACK_TICKS + 1` ticks of samples, 3 at most a tick, fewer than its depth. A
//! recorder that keeps up never holds the chain; one that falls behind slows it to its own
//! pace, and the flight stays the same flight (sim time is untouched).
//!
//! A recorder that dies would hold the clock for ever: the master checks every
//! [`LIVENESS_CHECK`] of waiting that the recorder's process is still there (a zombie its
//! parent has not reaped yet counts as gone), and when it is not it stops waiting for it for
//! the rest of the run (`detached`); the recording then lacks samples, and the summary's counts
//! say so. A recorder that lives but is stopped (SIGSTOP) holds the clock until it goes on.
//!
//! The bound is per publisher: iceoryx2 keeps one queue per publisher and subscriber, and a
//! process runs at most once a tick, so no queue holds more than `SLACK_TICKS + 1` samples of
//! the chain. Samples published outside ticks (heartbeats, the supervisor's beat and table, at
//! about 10 Hz a publisher) are not gated; they would overflow only behind a recorder stalled
//! for seconds, and then show as `lost`.
//!
//! The file `RUN_DIR/recorder.gate` exists only when the run is recorded: the supervisor
//! creates it, empty, before it starts any process.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU32, AtomicU64, Ordering};
use std::time::Duration;

use anyhow::Result;

use crate::baton::{futex_wait, futex_wake, map_words};

/// How many ticks the recorder may be behind the tick the master starts.
pub const SLACK_TICKS: u64 = 224;
const _: () = assert!(
    (SLACK_TICKS as usize + 1) < aerograsp_bus::RECORD_DEPTH,
    "the recorder's queues must hold every sample of the slack"
);
/// How long the master waits for the recorder before it checks the recorder is alive.
pub const LIVENESS_CHECK: Duration = Duration::from_millis(50);

// Words: the recorder's pid, the pass counter (the futex word the master waits on), whether
// the master stopped waiting, then `drained` and `started` (u64, 8-aligned).
const PID: usize = 0;
const PASSES: usize = 1;
const DETACHED: usize = 2;
const DRAINED: usize = 4;
const STARTED: usize = 6;
const WORDS: usize = 8;
const BYTES: usize = WORDS * 4;

/// The gate file of a run.
pub fn gate_path(run_dir: &Path) -> PathBuf {
    run_dir.join("recorder.gate")
}

/// The mapped gate.
pub struct RecordGate {
    base: *mut AtomicU32,
}

// Plain shared memory of atomics; the pointer is never handed out.
unsafe impl Send for RecordGate {}

impl RecordGate {
    /// Create (or empty) the run's gate: the run is recorded.
    pub fn create(run_dir: &Path) -> Result<Self> {
        let path = gate_path(run_dir);
        let _ = std::fs::remove_file(&path);
        Self::map(&path)
    }

    /// The run's gate if the run is recorded.
    pub fn open_if_recorded(run_dir: &Path) -> Result<Option<Self>> {
        let path = gate_path(run_dir);
        if !path.exists() {
            return Ok(None);
        }
        Self::map(&path).map(Some)
    }

    fn map(path: &Path) -> Result<Self> {
        let base = map_words(path, BYTES, "the recorder's gate")?;
        Ok(Self { base })
    }

    fn word(&self, index: usize) -> &AtomicU32 {
        assert!(index < WORDS);
        // SAFETY: within the mapping; u32 words are naturally aligned (page-aligned base).
        unsafe { &*self.base.add(index) }
    }

    fn wide(&self, index: usize) -> &AtomicU64 {
        assert!(index + 1 < WORDS && index.is_multiple_of(2));
        // SAFETY: within the mapping and 8-aligned (even word of a page-aligned base).
        unsafe { &*self.base.add(index).cast::<AtomicU64>() }
    }

    /// Recorder: it is `pid` and listening; from now on the master waits for it.
    pub fn attach(&self, pid: u32) {
        self.word(PID).store(pid, Ordering::Release);
    }

    /// Recorder: the tick the master has started (read before a pass over every queue).
    pub fn started(&self) -> u64 {
        self.wide(STARTED).load(Ordering::Acquire)
    }

    /// Recorder: every sample of the ticks before `tick` is recorded.
    pub fn drained(&self, tick: u64) {
        self.wide(DRAINED).store(tick, Ordering::Release);
        self.word(PASSES).fetch_add(1, Ordering::Release);
        futex_wake(self.word(PASSES));
    }

    /// Whether the master stopped waiting for a recorder it found gone.
    pub fn detached(&self) -> bool {
        self.word(DETACHED).load(Ordering::Acquire) != 0
    }

    /// Master: tick `tick` is about to start. Waits while the recorder is more than
    /// [`SLACK_TICKS`] behind, unless `stop` is raised or the recorder is gone. Returns the
    /// wall time it waited, ns.
    pub fn before_tick(&self, tick: u64, stop: &AtomicBool) -> u64 {
        self.wide(STARTED).store(tick, Ordering::Release);
        let pid = self.word(PID).load(Ordering::Acquire);
        if pid == 0 || self.detached() {
            return 0;
        }
        let mut t0 = None;
        loop {
            let passes = self.word(PASSES).load(Ordering::Acquire);
            if tick.saturating_sub(self.wide(DRAINED).load(Ordering::Acquire)) <= SLACK_TICKS
                || stop.load(Ordering::Relaxed)
            {
                break;
            }
            let start = *t0.get_or_insert_with(crate::monotonic_ns);
            futex_wait(self.word(PASSES), passes, LIVENESS_CHECK);
            if self.word(PASSES).load(Ordering::Acquire) == passes
                && crate::monotonic_ns() - start >= LIVENESS_CHECK.as_nanos() as u64
                && !crate::trust::process_alive(pid)
            {
                self.word(DETACHED).store(1, Ordering::Release);
                break;
            }
        }
        t0.map_or(0, |t| crate::monotonic_ns() - t)
    }
}

impl Drop for RecordGate {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `map`, of BYTES, unmapped once.
        unsafe {
            libc::munmap(self.base.cast(), BYTES);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;

    fn scratch(name: &str) -> PathBuf {
        let dir =
            std::env::temp_dir().join(format!("aerograsp-gate-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        dir
    }

    #[test]
    fn an_unrecorded_run_has_no_gate_and_an_unattached_gate_never_waits() {
        let dir = scratch("absent");
        assert!(RecordGate::open_if_recorded(&dir).unwrap().is_none());
        let gate = RecordGate::create(&dir).unwrap();
        let stop = AtomicBool::new(false);
        assert_eq!(gate.before_tick(1_000, &stop), 0);
        assert_eq!(gate.started(), 1_000);
    }

    #[test]
    fn the_master_waits_for_a_recorder_behind_by_more_than_the_slack() {
        let dir = scratch("wait");
        let master = RecordGate::create(&dir).unwrap();
        let recorder = RecordGate::open_if_recorded(&dir).unwrap().unwrap();
        recorder.attach(std::process::id());
        let stop = AtomicBool::new(false);
        // Within the slack: no wait.
        for tick in 0..=SLACK_TICKS {
            assert_eq!(master.before_tick(tick, &stop), 0);
        }
        // One beyond: the master waits until the recorder reports a pass.
        let done = Arc::new(AtomicBool::new(false));
        let t = {
            let done = done.clone();
            let dir = dir.clone();
            std::thread::spawn(move || {
                let recorder = RecordGate::open_if_recorded(&dir).unwrap().unwrap();
                std::thread::sleep(Duration::from_millis(30));
                assert!(
                    !done.load(Ordering::SeqCst),
                    "the master went on without waiting"
                );
                recorder.drained(recorder.started());
            })
        };
        let waited = master.before_tick(SLACK_TICKS + 1, &stop);
        done.store(true, Ordering::SeqCst);
        t.join().unwrap();
        assert!(waited > 0);
        assert!(!master.detached());
    }

    #[test]
    fn a_dead_recorder_is_detached_and_never_waited_for_again() {
        let dir = scratch("dead");
        let master = RecordGate::create(&dir).unwrap();
        // A recorder that exited but was not reaped yet (a zombie): gone all the same.
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        while crate::trust::process_alive(pid) {
            std::thread::sleep(Duration::from_millis(1));
        }
        master.attach(pid);
        let stop = AtomicBool::new(false);
        assert!(master.before_tick(SLACK_TICKS + 5, &stop) >= LIVENESS_CHECK.as_nanos() as u64);
        assert!(master.detached());
        assert_eq!(master.before_tick(SLACK_TICKS + 500, &stop), 0);
        child.wait().unwrap();
    }

    #[test]
    fn stop_ends_the_wait() {
        let dir = scratch("stop");
        let master = RecordGate::create(&dir).unwrap();
        master.attach(std::process::id());
        let stop = AtomicBool::new(true);
        master.before_tick(SLACK_TICKS + 5, &stop);
        assert!(!master.detached());
    }
}
