//! One thin file per verb of the CLI; what they share (the ensemble run, the control channel)
//! lives in [`crate::ensemble`] and [`control_client`].

pub mod chaos;
pub mod control_client;
pub mod experiment;
pub mod profile;
pub mod rate;
pub mod record;
pub mod replay;
pub mod resources;
pub mod service;
pub mod status;
pub mod stop;
pub mod swap;
pub mod sweep;
pub mod top;
pub mod up;
pub mod vehicle;
pub mod zenoh_bridge;

use std::path::{Path, PathBuf};

use aerograsp_config::{Mode, Sched, DEFAULT_GAINS_NAME};
use anyhow::{Context, Result};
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

/// Write ensemble `text` to `dir/ensemble.toml` beside the gains files it names, copied from
/// `base_dir` (the folder of the file it came from; None: the embedded gains): what a verb that
/// flies an edited copy of an ensemble file (`experiment`, `chaos`) needs. Returns its path.
pub(crate) fn write_ensemble_copy(
    text: &str,
    base_dir: Option<&Path>,
    dir: &Path,
) -> Result<PathBuf> {
    match base_dir {
        Some(d) => {
            for gains in gains_files_of(text)? {
                let dst = dir.join(&gains);
                if let Some(parent) = dst.parent() {
                    std::fs::create_dir_all(parent)?;
                }
                std::fs::copy(d.join(&gains), &dst)
                    .with_context(|| format!("copying the gains file {gains}"))?;
            }
        }
        None => aerograsp_config::write_embedded_gains(dir)?,
    }
    let path = dir.join("ensemble.toml");
    std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
    Ok(path)
}

/// The gains files an ensemble file names: `ensemble.gains_file` and each variant's.
pub(crate) fn gains_files_of(text: &str) -> Result<Vec<String>> {
    let doc = text.parse::<toml_edit::DocumentMut>()?;
    let mut files: Vec<String> = doc
        .get("ensemble")
        .and_then(|e| e.get("gains_file"))
        .and_then(|g| g.as_str())
        .map(|g| vec![g.to_string()])
        .unwrap_or_else(|| vec![DEFAULT_GAINS_NAME.to_string()]);
    if let Some(variants) = doc.get("variant").and_then(|v| v.as_array_of_tables()) {
        for v in variants.iter() {
            if let Some(g) = v.get("gains_file").and_then(|g| g.as_str()) {
                files.push(g.to_string());
            }
        }
    }
    files.sort();
    files.dedup();
    Ok(files)
}
