//! Test fixtures: the embedded default ensemble and a fake [`Children`] that records what the
//! supervisor asked of it.

use aerograsp_config::{Ensemble, DEFAULT_ENSEMBLE};

use super::members::{Children, SpawnError};

/// The embedded default ensemble, parsed beside its embedded gains file.
/// A real-time supervisor of the default ensemble over fake children, every process spawned
/// (none ready yet).
pub fn spawned_supervisor() -> super::supervisor::Supervisor<FakeChildren> {
    let mut sup = super::supervisor::Supervisor::new(
        default_ensemble(),
        aerograsp_config::Mode::Realtime,
        "test",
        FakeChildren::default(),
        &[],
    );
    sup.spawn_all(0).unwrap();
    sup
}

pub fn default_ensemble() -> Ensemble {
    ensemble_with(DEFAULT_ENSEMBLE)
}

/// An ensemble file's text, parsed beside the embedded gains files.
pub fn ensemble_with(text: &str) -> Ensemble {
    use std::sync::atomic::{AtomicUsize, Ordering};
    static N: AtomicUsize = AtomicUsize::new(0);
    let dir = std::env::temp_dir().join(format!(
        "aerograsp-sup-test-{}-{}",
        std::process::id(),
        N.fetch_add(1, Ordering::SeqCst)
    ));
    aerograsp_config::write_embedded_gains(&dir).expect("gains written");
    let ens = Ensemble::parse(text, &dir.join("test.toml")).unwrap_or_else(|e| panic!("{e}"));
    let _ = std::fs::remove_dir_all(&dir);
    ens
}

/// What the supervisor did to its children.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Call {
    Spawn {
        slot: usize,
        generation: u32,
        variant: Option<String>,
    },
    Kill {
        slot: usize,
        generation: u32,
    },
    Signal {
        slot: usize,
        generation: u32,
        signal: i32,
    },
}

#[derive(Debug, Default)]
pub struct FakeChildren {
    pub calls: Vec<Call>,
    next_pid: u32,
    /// Spawns of these variants fail (a missing binary).
    pub failing_variants: Vec<String>,
    /// Spawns of these slots fail (a missing binary).
    pub failing_slots: Vec<usize>,
    /// (slot, generation) the OS would report stopped.
    pub stopped: Vec<(usize, u32)>,
}

impl Children for FakeChildren {
    fn spawn(
        &mut self,
        slot: usize,
        generation: u32,
        variant: Option<&str>,
    ) -> Result<u32, SpawnError> {
        if variant.is_some_and(|v| self.failing_variants.iter().any(|f| f == v))
            || self.failing_slots.contains(&slot)
        {
            return Err(SpawnError {
                name: format!("slot {slot}"),
                generation,
                source: std::io::Error::new(std::io::ErrorKind::NotFound, "no such binary"),
            });
        }
        self.calls.push(Call::Spawn {
            slot,
            generation,
            variant: variant.map(str::to_string),
        });
        self.next_pid += 1;
        Ok(1000 + self.next_pid)
    }

    fn kill(&mut self, slot: usize, generation: u32) {
        self.calls.push(Call::Kill { slot, generation });
    }

    fn signal(&mut self, slot: usize, generation: u32, signal: i32) {
        self.calls.push(Call::Signal {
            slot,
            generation,
            signal,
        });
    }

    fn is_stopped(&self, slot: usize, generation: u32) -> bool {
        self.stopped.contains(&(slot, generation))
    }
}
