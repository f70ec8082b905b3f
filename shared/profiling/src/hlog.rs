//! The profile's histograms in the HdrHistogram interval log format (V2, compressed): what the
//! HdrHistogram tools (HistogramLogProcessor, HdrHistogram's Python and Java readers, the
//! plotters at hdrhistogram.github.io) read. One interval per histogram, tagged
//! `PROCESS/KIND` (`attitude-ctl/wake_latency`, `state-estimator/hop/imu`, `probe-500hz/...`),
//! values in ns; `MaxValueDivisor 1000` makes the tools print µs.

use std::io::Write;
use std::path::Path;
use std::time::{Duration, SystemTime};

use hdrhistogram::serialization::interval_log::{IntervalLogWriterBuilder, Tag};
use hdrhistogram::serialization::V2DeflateSerializer;

use crate::{ProcessProfile, ProfileError, Result};

/// Every non-empty histogram of `profiles`, as (tag, histogram).
fn tagged(profiles: &[ProcessProfile]) -> Vec<(String, &crate::LatencyHistogram)> {
    let mut out = Vec::new();
    for p in profiles {
        for (kind, h) in p.histograms() {
            if !h.is_empty() {
                out.push((format!("{}/{kind}", p.name()), h));
            }
        }
    }
    out
}

/// Write `profiles`' histograms to `path` as an HdrHistogram V2 interval log covering
/// `duration` from `start` (wall clock).
pub fn write_hdr_log(
    path: &Path,
    profiles: &[ProcessProfile],
    start: SystemTime,
    duration: Duration,
) -> Result<usize> {
    let io = |source| ProfileError::Io {
        path: path.to_owned(),
        source,
    };
    let mut file = std::io::BufWriter::new(std::fs::File::create(path).map_err(io)?);
    let mut serializer = V2DeflateSerializer::new();
    let entries = tagged(profiles);
    {
        let mut log = IntervalLogWriterBuilder::new()
            .add_comment(
                "aerograsp profile: one interval per histogram, tag PROCESS/KIND, values ns",
            )
            .with_start_time(start)
            .with_base_time(start)
            .with_max_value_divisor(1000.0)
            .begin_log_with(&mut file, &mut serializer)
            .map_err(io)?;
        for (tag, h) in &entries {
            // Tags may not hold spaces, commas or colons.
            let clean: String = tag
                .chars()
                .map(|c| {
                    if c.is_whitespace() || c == ',' || c == ':' {
                        '_'
                    } else {
                        c
                    }
                })
                .collect();
            log.write_histogram(h.hdr(), Duration::ZERO, duration, Tag::new(&clean))
                .map_err(|e| io(std::io::Error::other(format!("histogram {clean}: {e:?}"))))?;
        }
    }
    file.flush().map_err(io)?;
    Ok(entries.len())
}
