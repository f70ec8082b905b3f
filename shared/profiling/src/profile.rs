//! One process's profile: per-cycle timing histograms, per-hop and end-to-end latencies, a bounded
//! delta-t series; recorded allocation-free and saved as JSON at exit.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::{LatencyHistogram, ProfileError};

/// Version of the on-disk JSON layout, checked on load.
pub const PROFILE_FORMAT: u32 = 1;

/// Latency histogram of one subscribed topic (receive time − producer's `t_publish`).
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct Hop {
    pub topic: String,
    pub latency: LatencyHistogram,
}

/// Everything one process measured about itself during a run.
#[derive(Debug, Clone, Serialize, Deserialize)]
pub struct ProcessProfile {
    format: u32,
    name: String,
    rate_hz: f64,
    cycles: u64,
    /// Actual − scheduled start of each cycle.
    wake_latency: LatencyHistogram,
    /// Work time of each cycle (wall time, from start to end: preemption included).
    exec: LatencyHistogram,
    /// The thread's CPU time in each cycle (preemption excluded; real-time loops only).
    #[serde(default)]
    exec_cpu: LatencyHistogram,
    /// Start-to-start delta-t, from the second cycle on.
    period: LatencyHistogram,
    /// Exact sum of all periods, for a mean unaffected by histogram bucketing.
    period_sum_ns: u128,
    /// Age of the newest input when a cycle used it.
    input_age: LatencyHistogram,
    hops: Vec<Hop>,
    /// Rotor command `t_publish` − IMU `t_sample` it derives from (plant-sim only).
    end_to_end: LatencyHistogram,
    first_start_ns: Option<u64>,
    last_start_ns: Option<u64>,
    /// (ns since the first start, period ns) for the delta-t-over-time plot.
    period_series: Vec<(u64, u64)>,
    series_capacity: usize,
    /// Periods not appended to the series because it was full.
    series_dropped: u64,
    /// `record_hop` calls with an index never handed out by `register_hop`.
    unknown_hop_records: u64,
}

impl ProcessProfile {
    /// Takes all memory the hot path will use: histograms and `series_capacity` series points.
    pub fn new(name: &str, rate_hz: f64, series_capacity: usize) -> Self {
        Self {
            format: PROFILE_FORMAT,
            name: name.to_owned(),
            rate_hz,
            cycles: 0,
            wake_latency: LatencyHistogram::new(),
            exec: LatencyHistogram::new(),
            exec_cpu: LatencyHistogram::new(),
            period: LatencyHistogram::new(),
            period_sum_ns: 0,
            input_age: LatencyHistogram::new(),
            hops: Vec::new(),
            end_to_end: LatencyHistogram::new(),
            first_start_ns: None,
            last_start_ns: None,
            period_series: Vec::with_capacity(series_capacity),
            series_capacity,
            series_dropped: 0,
            unknown_hop_records: 0,
        }
    }

    /// Records one cycle that started at `start_ns` (monotonic clock). From the second cycle on the
    /// period (start − previous start) goes into its histogram and, while there is room, the series.
    pub fn record_cycle(&mut self, start_ns: u64, wake_latency_ns: u64, exec_ns: u64) {
        self.cycles += 1;
        self.wake_latency.record(wake_latency_ns);
        self.exec.record(exec_ns);
        let first = *self.first_start_ns.get_or_insert(start_ns);
        if let Some(prev) = self.last_start_ns {
            // A start before the previous one can only be a caller's clock mix-up: count it as 0.
            let period = start_ns.saturating_sub(prev);
            self.period.record(period);
            self.period_sum_ns += u128::from(period);
            if self.period_series.len() < self.series_capacity {
                self.period_series
                    .push((start_ns.saturating_sub(first), period));
            } else {
                self.series_dropped += 1;
            }
        }
        self.last_start_ns = Some(start_ns);
    }

    /// The CPU time the process's thread ran in one cycle (what [`record_cycle`](Self::record_cycle)'s
    /// exec spans, less the time others ran meanwhile).
    pub fn record_exec_cpu(&mut self, cpu_ns: u64) {
        self.exec_cpu.record(cpu_ns);
    }

    pub fn record_input_age(&mut self, age_ns: u64) {
        self.input_age.record(age_ns);
    }

    /// Adds a hop histogram for `topic` (or returns the existing one's index). Allocates: start-up only.
    pub fn register_hop(&mut self, topic: &str) -> usize {
        if let Some(i) = self.hops.iter().position(|h| h.topic == topic) {
            return i;
        }
        self.hops.push(Hop {
            topic: topic.to_owned(),
            latency: LatencyHistogram::new(),
        });
        self.hops.len() - 1
    }

    /// Records one latency of hop `hop` (an index from [`register_hop`](Self::register_hop)); an
    /// unknown index is counted, not panicked on.
    pub fn record_hop(&mut self, hop: usize, latency_ns: u64) {
        match self.hops.get_mut(hop) {
            Some(h) => h.latency.record(latency_ns),
            None => self.unknown_hop_records += 1,
        }
    }

    pub fn record_end_to_end(&mut self, latency_ns: u64) {
        self.end_to_end.record(latency_ns);
    }

    pub fn name(&self) -> &str {
        &self.name
    }

    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }

    pub fn cycles(&self) -> u64 {
        self.cycles
    }

    pub fn wake_latency(&self) -> &LatencyHistogram {
        &self.wake_latency
    }

    pub fn exec(&self) -> &LatencyHistogram {
        &self.exec
    }

    pub fn exec_cpu(&self) -> &LatencyHistogram {
        &self.exec_cpu
    }

    pub fn period(&self) -> &LatencyHistogram {
        &self.period
    }

    pub fn input_age(&self) -> &LatencyHistogram {
        &self.input_age
    }

    pub fn hops(&self) -> &[Hop] {
        &self.hops
    }

    pub fn end_to_end(&self) -> &LatencyHistogram {
        &self.end_to_end
    }

    /// Every histogram with its kind: `wake_latency`, `exec`, `exec_cpu`, `period`, `input_age`,
    /// `end_to_end`, and `hop/TOPIC` per hop.
    pub fn histograms(&self) -> Vec<(String, &LatencyHistogram)> {
        let mut v: Vec<(String, &LatencyHistogram)> = vec![
            ("wake_latency".into(), &self.wake_latency),
            ("exec".into(), &self.exec),
            ("exec_cpu".into(), &self.exec_cpu),
            ("period".into(), &self.period),
            ("input_age".into(), &self.input_age),
            ("end_to_end".into(), &self.end_to_end),
        ];
        v.extend(
            self.hops
                .iter()
                .map(|h| (format!("hop/{}", h.topic), &h.latency)),
        );
        v
    }

    /// Exact mean period, µs; `None` before the second cycle.
    pub fn mean_period_us(&self) -> Option<f64> {
        let n = self.period.count();
        (n > 0).then(|| self.period_sum_ns as f64 / n as f64 / 1e3)
    }

    /// (ns since the first start, period ns) of the first periods, as many as the series holds.
    pub fn period_series(&self) -> &[(u64, u64)] {
        &self.period_series
    }

    pub fn series_dropped(&self) -> u64 {
        self.series_dropped
    }

    pub fn unknown_hop_records(&self) -> u64 {
        self.unknown_hop_records
    }

    /// Values above 60 s, clamped, over all of this profile's histograms.
    pub fn saturated(&self) -> u64 {
        [
            &self.wake_latency,
            &self.exec,
            &self.exec_cpu,
            &self.period,
            &self.input_age,
            &self.end_to_end,
        ]
        .into_iter()
        .chain(self.hops.iter().map(|h| &h.latency))
        .map(LatencyHistogram::saturated)
        .sum()
    }

    pub fn to_json(&self) -> Result<String, ProfileError> {
        serde_json::to_string(self).map_err(ProfileError::Encode)
    }

    /// Parses and checks a profile written by [`to_json`](Self::to_json) or [`save`](Self::save).
    pub fn from_json(text: &str) -> Result<Self, ProfileError> {
        let p: Self = serde_json::from_str(text).map_err(ProfileError::Decode)?;
        if p.format != PROFILE_FORMAT {
            return Err(ProfileError::Format {
                found: p.format,
                expected: PROFILE_FORMAT,
            });
        }
        Ok(p)
    }

    /// Writes the profile as JSON, through a temporary file so a reader never sees half of one.
    pub fn save(&self, path: &Path) -> Result<(), ProfileError> {
        let io = |source| ProfileError::Io {
            path: path.to_owned(),
            source,
        };
        let json = self.to_json()?;
        let mut tmp = path.as_os_str().to_owned();
        tmp.push(".tmp");
        std::fs::write(&tmp, json).map_err(io)?;
        std::fs::rename(&tmp, path).map_err(io)
    }

    pub fn load(path: &Path) -> Result<Self, ProfileError> {
        let text = std::fs::read_to_string(path).map_err(|source| ProfileError::Io {
            path: path.to_owned(),
            source,
        })?;
        Self::from_json(&text).map_err(|e| e.at(path))
    }
}
