//! A stop that wakes a periodic thread at once. A background thread that sleeps its whole
//! period before it looks at a stop flag holds up whoever joins it by up to that period: the
//! census's 200 ms was the largest single cost of a short lockstep run's wall time (a sweep
//! flies hundreds of them).

use std::sync::{Arc, Condvar, Mutex};
use std::time::{Duration, Instant};

/// Shared between a periodic thread and its owner; cloning shares the same stop.
#[derive(Clone, Default)]
pub struct StopSignal {
    inner: Arc<(Mutex<bool>, Condvar)>,
}

impl StopSignal {
    pub fn new() -> Self {
        Self::default()
    }

    /// Ask the thread to stop, waking it if it waits.
    pub fn stop(&self) {
        let (stopped, wake) = &*self.inner;
        *stopped.lock().unwrap_or_else(|e| e.into_inner()) = true;
        wake.notify_all();
    }

    pub fn is_stopped(&self) -> bool {
        *self.inner.0.lock().unwrap_or_else(|e| e.into_inner())
    }

    /// Wait `period` or until stopped, whichever comes first; true if stopped. Spurious
    /// wake-ups wait on to the end of the period.
    pub fn wait(&self, period: Duration) -> bool {
        let (stopped, wake) = &*self.inner;
        let deadline = Instant::now() + period;
        let mut guard = stopped.lock().unwrap_or_else(|e| e.into_inner());
        while !*guard {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return false;
            }
            guard = wake
                .wait_timeout(guard, left)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
        true
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_stop_wakes_a_thread_waiting_out_an_hour() {
        let signal = StopSignal::new();
        let waiter = {
            let signal = signal.clone();
            std::thread::spawn(move || signal.wait(Duration::from_secs(3600)))
        };
        std::thread::sleep(Duration::from_millis(20));
        signal.stop();
        // Without the wake this join would wait out the hour.
        assert!(waiter.join().unwrap());
        assert!(signal.is_stopped());
        assert!(
            signal.wait(Duration::from_secs(3600)),
            "stopped stays stopped"
        );
    }

    #[test]
    fn an_unstopped_wait_lasts_its_period() {
        let signal = StopSignal::new();
        let t0 = Instant::now();
        assert!(!signal.wait(Duration::from_millis(30)));
        assert!(t0.elapsed() >= Duration::from_millis(30));
    }
}
