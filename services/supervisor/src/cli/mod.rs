//! One thin file per verb of the CLI; what they share (the ensemble run, the control channel)
//! lives in [`crate::ensemble`] and [`control_client`].

pub mod chaos;
pub mod control_client;
pub mod experiment;
pub mod profile;
pub mod resources;
pub mod service;
pub mod status;
pub mod stop;
pub mod swap;
pub mod up;

use aerograsp_config::{Mode, Sched};
use clap::ValueEnum;

/// The exit codes every verb that runs an ensemble uses (shown in `--help`).
pub const EXIT_CODES: &str =
    "Exit codes: 0 clean run (a fail-over to a standby counts as handled), \
1 a process failed with nothing to stand in for it, a scheduled swap was aborted or the run \
could not start, 2 the configuration or the arguments were refused (nothing started), 3 the flight was lost: \
the summary's flight.outcome is lost_control or failsafe_landed.";

/// `--mode`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ModeArg {
    /// CLOCK_MONOTONIC, absolute deadlines.
    Realtime,
    /// The plant's sim clock: deterministic, as fast as the CPU allows.
    Lockstep,
}

impl From<ModeArg> for Mode {
    fn from(m: ModeArg) -> Self {
        match m {
            ModeArg::Realtime => Mode::Realtime,
            ModeArg::Lockstep => Mode::Lockstep,
        }
    }
}

/// `--rt` / `--sched`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SchedArg {
    /// SCHED_FIFO at each process's priority (a warning where refused).
    Fifo,
    /// SCHED_OTHER.
    Other,
}

impl From<SchedArg> for Sched {
    fn from(s: SchedArg) -> Self {
        match s {
            SchedArg::Fifo => Sched::Fifo,
            SchedArg::Other => Sched::Other,
        }
    }
}
