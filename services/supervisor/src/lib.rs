//! The aerograsp supervisor as a library: [`ensemble`] runs and supervises an ensemble (what
//! `up`, `profile` and `experiment` share), [`cli`] has one thin file per verb. `main.rs` only
//! parses the command line and dispatches.

pub mod chaos;
pub mod cli;
pub mod ensemble;
pub mod rogue;
