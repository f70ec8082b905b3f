//! `[ensemble]` (name, clock, seed, timeouts, gains file) and `[realtime]` (the ensemble-wide
//! scheduling defaults).

use serde::Deserialize;

use crate::check;
use crate::FieldError;

/// How the ensemble's clock runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// CLOCK_MONOTONIC, absolute deadlines.
    Realtime,
    /// plant-sim's sim clock drives every service; deterministic, as fast as the CPU allows.
    Lockstep,
}

impl Mode {
    pub fn as_str(&self) -> &'static str {
        match self {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        }
    }
}

/// Scheduling class requested for a process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Sched {
    #[default]
    Other,
    Fifo,
}

impl Sched {
    pub fn as_str(&self) -> &'static str {
        match self {
            Sched::Other => "other",
            Sched::Fifo => "fifo",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "other" => Some(Sched::Other),
            "fifo" => Some(Sched::Fifo),
            _ => None,
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnsembleSection {
    /// Name; also the default iceoryx2 prefix of every service name.
    pub name: String,
    #[serde(default = "default_mode")]
    pub mode: Mode,
    /// Seconds to run (sim seconds in lockstep); 0 runs until Ctrl-C (real time only).
    #[serde(default)]
    pub duration_s: f64,
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// How long every process has to report ready.
    #[serde(default = "default_ready_timeout")]
    pub ready_timeout_s: f64,
    /// How long processes have to exit after the stop request before they are killed.
    #[serde(default = "default_shutdown_timeout")]
    pub shutdown_timeout_s: f64,
    /// Gains file written by `hinf-design`, relative to this file.
    pub gains_file: String,
}

fn default_mode() -> Mode {
    Mode::Realtime
}
fn default_seed() -> u64 {
    1
}
fn default_ready_timeout() -> f64 {
    10.0
}
fn default_shutdown_timeout() -> f64 {
    3.0
}

impl EnsembleSection {
    pub(crate) fn validate(&self) -> Result<(), FieldError> {
        check::name(
            "ensemble.name",
            &self.name,
            "use 1–48 characters of [A-Za-z0-9._-]",
        )?;
        check::non_negative("ensemble.duration_s", self.duration_s)?;
        check::positive("ensemble.ready_timeout_s", self.ready_timeout_s)?;
        check::positive("ensemble.shutdown_timeout_s", self.shutdown_timeout_s)
    }
}

/// Ensemble-wide real-time defaults; a process's own fields override them.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RealtimeConfig {
    #[serde(default)]
    pub sched: Sched,
    #[serde(default)]
    pub lock_memory: bool,
}
