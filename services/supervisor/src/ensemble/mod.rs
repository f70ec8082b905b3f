//! Running an ensemble, in rooms:
//!
//! - [`adopt`]: `up --adopt`, a new supervisor for an ensemble whose supervisor died;
//! - [`run`]: one run from file to summary (`RunOptions`), the loop feeding the supervisor;
//! - [`members`]: spawned processes (`Member`, `Part`), the `Children` trait and the real
//!   `Processes` (spawn, pidfd wait, reap, stop);
//! - [`table`]: the active-generation table and how generations are numbered;
//! - [`supervisor`]: the state and the pass that moves it on, with [`swap`] (hot swap) and
//!   [`recovery`] (fail-over, restart back-off, deadline policy, planned faults) as its rooms,
//!   [`watchdog`] (the generation in control judged continuously: hung, silent, invalid
//!   outputs) as its rooms, all taking explicit times and returning [`events::Event`]s instead of printing;
//! - [`control_server`]: the control channel's server side;
//! - [`cpu_claim`]: the least-shared CPU for a lockstep ensemble;
//! - [`probes`]: reference probes for `profile`, and [`cyclictest`] beside them;
//! - [`summary`]: the run's summary JSON and table;
//! - [`journal`]: `journal.jsonl`, what happened as it happened (records, events, snapshots),
//!   the summary's source of records and what `up --adopt` resumes from;
//! - [`verdict`]: the flight's own outcome (`flight` in the summary) and its exit code;
//! - [`paths`]: output paths probed writable before anything starts.

pub mod adopt;
pub mod census;
pub mod control_server;
pub mod cpu_claim;
pub mod cyclictest;
pub mod events;
pub mod ground_link;
pub mod host_watch;
pub mod journal;
pub mod logs;
pub mod members;
pub mod paths;
pub mod probes;
pub mod recording;
pub mod recovery;
pub mod run;
pub mod sd_notify;
pub mod stop_signal;
pub mod summary;
pub mod supervisor;
pub mod swap;
pub mod table;
pub mod verdict;
pub mod watchdog;

#[cfg(test)]
pub(crate) mod testing;
#[cfg(test)]
mod tests;
