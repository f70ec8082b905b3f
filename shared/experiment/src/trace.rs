//! The plant's 100 Hz record of a hover-and-grasp run, and its file format: JSON Lines, a header
//! object (with `"format": "aerograsp-trace/1"`) on line 1 and one sample object per following line,
//! so a run can be appended while it flies ([`TraceWriter`]) and a bad line is reported by number.

use std::fs::File;
use std::io::{BufRead, BufReader, BufWriter, Write};
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use crate::{ExperimentError, Result};

/// Value of the header's `format` field; bumped if the sample layout changes incompatibly.
pub const TRACE_FORMAT: &str = "aerograsp-trace/1";

/// One 100 Hz sample of the plant's ground truth.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TraceSample {
    /// Simulation time, s.
    pub t_s: f64,
    /// Ground-truth position minus setpoint, m, NED.
    pub position_error_m: [f64; 3],
    /// Ground-truth yaw minus setpoint yaw, wrapped, rad.
    pub yaw_error_rad: f64,
    /// Wind velocity at the vehicle, m/s, NED.
    pub wind_mps: [f64; 3],
    /// Target position relative to O (the body origin), m, body frame (x forward, y right, z down).
    pub target_body_m: [f64; 3],
    /// Whether the target is inside the operational space Ω (32), as judged by the plant.
    pub target_in_workspace: bool,
    /// Grasp state machine phase (e.g. "approach", "close", "hold").
    pub grasp_phase: String,
    /// Why the grasp failed (e.g. "target_left_workspace"), "" while it has not (and in traces
    /// written before the field existed).
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub grasp_fail_reason: String,
    /// Whether the gripper holds the target.
    pub held: bool,
    /// Ground-truth roll, pitch, yaw, rad (Z-Y-X); absent in traces written before it.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub attitude_euler_rad: Option<[f64; 3]>,
    /// The arm's joint angles, rad; absent in traces written before them.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub joints_rad: Option<[f64; 7]>,
}

/// A run's description and samples.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Trace {
    /// Whether the acceleration-feedback term was on.
    pub af: bool,
    /// Seed of the run's random processes (the same for both arms of a comparison).
    pub seed: u64,
    /// Position-measurement latency, ms.
    pub latency_ms: f64,
    /// Direction the fan's wind blows towards, NED (need not be normalised).
    pub wind_axis: [f64; 3],
    /// Samples in time order.
    pub samples: Vec<TraceSample>,
}

/// A trace without its samples: the header line of a trace file.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TraceInfo {
    pub af: bool,
    pub seed: u64,
    pub latency_ms: f64,
    pub wind_axis: [f64; 3],
}

#[derive(Serialize, Deserialize)]
struct Header {
    format: String,
    #[serde(flatten)]
    info: TraceInfo,
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> ExperimentError + '_ {
    move |source| ExperimentError::Io {
        path: path.to_owned(),
        source,
    }
}

fn check_info(info: &TraceInfo) -> std::result::Result<(), String> {
    if !info.latency_ms.is_finite() || info.latency_ms < 0.0 {
        return Err(format!(
            "latency_ms {} is not a finite non-negative number",
            info.latency_ms
        ));
    }
    if info.wind_axis.iter().any(|v| !v.is_finite()) {
        return Err(format!("wind_axis {:?} is not finite", info.wind_axis));
    }
    Ok(())
}

/// Checks one sample, `prev_t` being the previous sample's time.
fn check_sample(s: &TraceSample, prev_t: Option<f64>) -> std::result::Result<(), String> {
    let fields: [(&str, &[f64]); 5] = [
        ("t_s", std::slice::from_ref(&s.t_s)),
        ("position_error_m", &s.position_error_m),
        ("yaw_error_rad", std::slice::from_ref(&s.yaw_error_rad)),
        ("wind_mps", &s.wind_mps),
        ("target_body_m", &s.target_body_m),
    ];
    for (name, values) in fields {
        if values.iter().any(|v| !v.is_finite()) {
            return Err(format!(
                "at t = {} s, {name} {values:?} is not finite",
                s.t_s
            ));
        }
    }
    if let Some(p) = prev_t {
        if s.t_s <= p {
            return Err(format!(
                "t_s {} s does not follow the previous sample's {p} s",
                s.t_s
            ));
        }
    }
    Ok(())
}

impl Trace {
    /// The trace's header fields.
    pub fn info(&self) -> TraceInfo {
        TraceInfo {
            af: self.af,
            seed: self.seed,
            latency_ms: self.latency_ms,
            wind_axis: self.wind_axis,
        }
    }

    /// An empty trace with `info`'s description.
    pub fn new(info: TraceInfo) -> Self {
        Trace {
            af: info.af,
            seed: info.seed,
            latency_ms: info.latency_ms,
            wind_axis: info.wind_axis,
            samples: Vec::new(),
        }
    }

    /// Checks that every number is finite, latency is non-negative and time strictly increases.
    pub fn validate(&self) -> Result<()> {
        check_info(&self.info()).map_err(ExperimentError::Invalid)?;
        let mut prev = None;
        for (i, s) in self.samples.iter().enumerate() {
            check_sample(s, prev)
                .map_err(|m| ExperimentError::Invalid(format!("sample {i}: {m}")))?;
            prev = Some(s.t_s);
        }
        Ok(())
    }

    /// The samples with `t0_s <= t_s <= t1_s` (1 ns of slack each side for rounded sample times).
    /// Assumes time order, as [`Trace::validate`] checks.
    pub fn window(&self, t0_s: f64, t1_s: f64) -> &[TraceSample] {
        const SLACK: f64 = 1e-9;
        let a = self.samples.partition_point(|s| s.t_s < t0_s - SLACK);
        let b = self.samples.partition_point(|s| s.t_s <= t1_s + SLACK);
        self.samples.get(a..b.max(a)).unwrap_or(&[])
    }

    /// Writes the trace as JSON Lines (see the module docs), after [`Trace::validate`].
    pub fn save(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        self.validate()?;
        let mut w = TraceWriter::create(path, self.info())?;
        for s in &self.samples {
            w.push(s)?;
        }
        w.finish()
    }

    /// Reads a trace written by [`Trace::save`] or [`TraceWriter`]; also accepts a single JSON
    /// document holding a whole serialised [`Trace`]. The result is validated.
    pub fn load(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let file = File::open(path).map_err(io_err(path))?;
        let mut lines = BufReader::new(file).lines();
        let parse = |line: usize, message: String| ExperimentError::Parse {
            path: path.to_owned(),
            line,
            message,
        };
        let first = match lines.next() {
            None => return Err(parse(0, "the file is empty".to_owned())),
            Some(l) => l.map_err(io_err(path))?,
        };
        let head: Option<serde_json::Map<String, serde_json::Value>> =
            serde_json::from_str(&first).ok();
        let Some(head) = head.filter(|h| h.contains_key("format")) else {
            // Not a JSON Lines trace: perhaps one JSON document holding a whole `Trace`.
            let mut text = first;
            for l in lines {
                text.push('\n');
                text.push_str(&l.map_err(io_err(path))?);
            }
            let trace: Trace = serde_json::from_str(&text).map_err(|e| {
                parse(
                    0,
                    format!(
                        "neither a trace file (line 1 is not a header object with \"format\": \
                         \"{TRACE_FORMAT}\") nor a JSON trace document ({e})"
                    ),
                )
            })?;
            trace.validate()?;
            return Ok(trace);
        };
        let format = head.get("format").and_then(|v| v.as_str()).unwrap_or("");
        if format != TRACE_FORMAT {
            return Err(parse(
                1,
                format!("format {format:?} is not the supported \"{TRACE_FORMAT}\""),
            ));
        }
        let header: Header = serde_json::from_value(serde_json::Value::Object(head))
            .map_err(|e| parse(1, format!("bad header: {e}")))?;
        check_info(&header.info).map_err(|m| parse(1, m))?;
        let mut trace = Trace::new(header.info);
        let mut prev = None;
        for (i, l) in lines.enumerate() {
            let n = i + 2;
            let l = l.map_err(io_err(path))?;
            if l.trim().is_empty() {
                continue;
            }
            let s: TraceSample = serde_json::from_str(&l).map_err(|e| {
                let hint = if e.is_eof() {
                    " (truncated line: was the run cut short?)"
                } else {
                    ""
                };
                parse(n, format!("bad sample: {e}{hint}"))
            })?;
            check_sample(&s, prev).map_err(|m| parse(n, m))?;
            prev = Some(s.t_s);
            trace.samples.push(s);
        }
        Ok(trace)
    }
}

/// Appends a trace to a file sample by sample, so a long run need not be held in memory and a run
/// that dies leaves a readable file up to its last whole line.
pub struct TraceWriter {
    path: PathBuf,
    out: BufWriter<File>,
    last_t: Option<f64>,
}

impl TraceWriter {
    /// Creates (or truncates) `path` and writes the header line.
    pub fn create(path: impl AsRef<Path>, info: TraceInfo) -> Result<Self> {
        let path = path.as_ref().to_owned();
        check_info(&info).map_err(ExperimentError::Invalid)?;
        let file = File::create(&path).map_err(io_err(&path))?;
        let mut w = TraceWriter {
            out: BufWriter::new(file),
            path,
            last_t: None,
        };
        let header = Header {
            format: TRACE_FORMAT.to_owned(),
            info,
        };
        w.line(&header)?;
        Ok(w)
    }

    fn line(&mut self, value: &impl Serialize) -> Result<()> {
        serde_json::to_writer(&mut self.out, value).map_err(|e| ExperimentError::Io {
            path: self.path.clone(),
            source: e.into(),
        })?;
        self.out.write_all(b"\n").map_err(io_err(&self.path))
    }

    /// Appends a sample; refuses non-finite values and time that does not increase.
    pub fn push(&mut self, sample: &TraceSample) -> Result<()> {
        check_sample(sample, self.last_t).map_err(ExperimentError::Invalid)?;
        self.last_t = Some(sample.t_s);
        self.line(sample)
    }

    /// Flushes the file.
    pub fn finish(mut self) -> Result<()> {
        self.out.flush().map_err(io_err(&self.path))
    }
}
