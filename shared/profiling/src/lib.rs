//! Real-time profiling for the ensemble: allocation-free HDR recording of wake-up latency, execution
//! time, period, input age, per-hop and end-to-end latency in each process, and the report (table,
//! JSON, PNG plots) that sets them beside an empty probe loop at the same rate.

mod histogram;
mod hlog;
mod plots;
mod profile;
mod report;

use std::path::{Path, PathBuf};

pub use histogram::{Distribution, LatencyHistogram, HIGHEST_NS, LOWEST_NS, SIGNIFICANT_DIGITS};
pub use hlog::write_hdr_log;
pub use plots::{ensure_font, write_plots};
pub use profile::{Hop, ProcessProfile, PROFILE_FORMAT};
pub use report::{build_report, probe_key, table, HopReport, ProbeReport, ProcessReport, Report};

#[derive(Debug, thiserror::Error)]
pub enum ProfileError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("cannot encode profile as JSON: {0}")]
    Encode(serde_json::Error),
    #[error("not a valid profile: {0}")]
    Decode(serde_json::Error),
    #[error("profile format {found} is not the supported {expected}")]
    Format { found: u32, expected: u32 },
    #[error("{path}: {source}")]
    At {
        path: PathBuf,
        source: Box<ProfileError>,
    },
    #[error("plot {path}: {message}")]
    Plot { path: PathBuf, message: String },
}

impl ProfileError {
    /// Names the file an error came from.
    fn at(self, path: &Path) -> Self {
        ProfileError::At {
            path: path.to_owned(),
            source: Box::new(self),
        }
    }
}

pub type Result<T, E = ProfileError> = std::result::Result<T, E>;
