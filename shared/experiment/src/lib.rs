//! Evaluation of the paper's hover-in-gusty-wind experiment (Figures 7–11): the plant's 100 Hz trace
//! of a run, statistics over the hover window ([`summarise`] → [`ArmSummary`]), the with/without-AF
//! comparison table of Figure 9 ([`table`]) and the PNG plots of Figures 7, 8 and 10.
//!
//! No IPC: traces come from files ([`Trace::load`]) or from memory.

mod plots;
pub mod rate;
mod spectrum;
mod stats;
pub mod sweep;
mod table;
mod trace;
mod workspace;

use std::path::PathBuf;

pub use plots::{
    grasp_moment, plot_grasp_moment, plot_position, plot_rate, plot_wind, plot_workspace,
    VehicleOutline, FIG10_FILE, FIG11_FILE, FIG7_FILE, FIG8_FILE, RATE_FILE,
};
pub use spectrum::{dft, power_spectrum, Complex, Spectrum};
pub use stats::{
    fan_rising_crossings, horizontal_wind_direction, summarise, wind_speed, ArmSummary,
    PositionStats, ScalarStats, Window, Q_CUTOFF_HZ,
};
pub use table::table;
pub use trace::{Trace, TraceInfo, TraceSample, TraceWriter, TRACE_FORMAT};
pub use workspace::{OmegaBounds, TargetAngles};

/// Everything that can go wrong reading, writing, evaluating or plotting a trace.
#[derive(Debug, thiserror::Error)]
pub enum ExperimentError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    /// A trace file that cannot be read as a trace; `line` is 1-based, 0 when it does not apply.
    #[error("{}{}: {message}", path.display(), if *line > 0 { format!(" line {line}") } else { String::new() })]
    Parse {
        path: PathBuf,
        line: usize,
        message: String,
    },
    /// A trace whose content is unusable (non-finite values, time going backwards, ...).
    #[error("invalid trace: {0}")]
    Invalid(String),
    /// The hover window holds too few samples to evaluate.
    #[error("hover window [{t0_s} s, {t1_s} s] holds {samples} samples; at least 2 are needed")]
    EmptyWindow {
        t0_s: f64,
        t1_s: f64,
        samples: usize,
    },
    #[error("plot {}: {message}", path.display())]
    Plot { path: PathBuf, message: String },
}

pub type Result<T> = std::result::Result<T, ExperimentError>;
