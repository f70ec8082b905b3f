//! The run's profiling report: every process's figures beside the probe loop at its rate, per-hop and
//! end-to-end latency; as a serialisable `Report` (report.json) and a terminal table.

use std::collections::BTreeMap;
use std::fmt::Write as _;

use serde::{Deserialize, Serialize};

use crate::{Distribution, LatencyHistogram, ProcessProfile};

/// One process's line of the report.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ProcessReport {
    pub rate_hz: f64,
    pub cycles: u64,
    pub wake_latency_us: Distribution,
    /// Wall time of each cycle, start to end: time others ran meanwhile (preemption) included.
    pub exec_us: Distribution,
    /// The thread's own CPU time in each cycle (`CLOCK_THREAD_CPUTIME_ID`): the work, without
    /// preemption. Real-time loops only (count 0 elsewhere); absent from older reports.
    #[serde(default)]
    pub exec_cpu_us: Distribution,
    pub period_us: Distribution,
    pub input_age_us: Distribution,
    /// Wake latency of the probe loop(s) at the same rate, if one ran.
    pub probe_wake_latency_us: Option<Distribution>,
    /// Service wake p99 / probe wake p99: near 1 means the machine, not the ensemble, set the figure.
    pub wake_p99_over_probe_p99: Option<f64>,
    /// Exact mean of the periods (sum / count), not the histogram's.
    pub mean_period_us: Option<f64>,
    /// (mean period − nominal period) / nominal period × 100.
    pub mean_period_error_pct: Option<f64>,
    /// Periods that did not fit in the delta-t series (the histograms still hold them).
    pub period_series_dropped: u64,
    /// Values above 60 s, recorded as 60 s.
    pub saturated: u64,
}

/// Latency of one topic from its producer to one consumer.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct HopReport {
    /// Producer process of the topic; "unknown" when `producers` does not name it.
    pub from: String,
    /// The consumer process that measured it.
    pub to: String,
    pub topic: String,
    pub latency_us: Distribution,
}

/// The machine's own limit at one rate: the probe loops' wake-up latency.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct ProbeReport {
    pub wake_latency_us: Distribution,
    pub cycles: u64,
    /// Probe processes merged into this line.
    pub probes: Vec<String>,
}

/// The whole report, serialised as report.json.
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Report {
    pub processes: BTreeMap<String, ProcessReport>,
    pub hops: Vec<HopReport>,
    /// Merged over every process that recorded end-to-end latency.
    pub end_to_end_us: Distribution,
    pub end_to_end_sources: Vec<String>,
    /// Keyed by [`probe_key`] of the rate, e.g. "500".
    pub probe: BTreeMap<String, ProbeReport>,
    /// The supervisor's per-process deadline figures, copied in unchanged.
    pub deadlines: serde_json::Value,
}

/// The key of a rate in `Report::probe`: the rate in Hz rounded to 3 decimals without trailing zeros,
/// so "500" for 500.0 and "333.333" for 1000/3. Processes and probes match on equal keys.
pub fn probe_key(rate_hz: f64) -> String {
    let s = format!("{rate_hz:.3}");
    let s = s.trim_end_matches('0').trim_end_matches('.');
    if s == "-0" {
        "0".to_owned()
    } else {
        s.to_owned()
    }
}

/// Name under which the topic's producer is reported.
pub(crate) fn producer_of<'a>(producers: &'a BTreeMap<String, String>, topic: &str) -> &'a str {
    producers.get(topic).map_or("unknown", String::as_str)
}

/// Probe wake-latency histograms merged per rate key, with the names and cycles behind each.
pub(crate) fn probes_by_rate(
    probes: &[ProcessProfile],
) -> BTreeMap<String, (LatencyHistogram, u64, Vec<String>)> {
    let mut by_rate: BTreeMap<String, (LatencyHistogram, u64, Vec<String>)> = BTreeMap::new();
    for p in probes {
        let e = by_rate
            .entry(probe_key(p.rate_hz()))
            .or_insert_with(|| (LatencyHistogram::new(), 0, Vec::new()));
        e.0.merge(p.wake_latency());
        e.1 += p.cycles();
        e.2.push(p.name().to_owned());
    }
    by_rate
}

/// `name`, or `name#2`, `name#3`… if already taken (e.g. an old and a new controller after a swap).
fn unique_name<V>(map: &BTreeMap<String, V>, name: &str) -> String {
    if !map.contains_key(name) {
        return name.to_owned();
    }
    (2..)
        .map(|i| format!("{name}#{i}"))
        .find(|n| !map.contains_key(n))
        .unwrap_or_else(|| name.to_owned())
}

pub fn build_report(
    processes: &[ProcessProfile],
    probes: &[ProcessProfile],
    producers: &BTreeMap<String, String>,
    deadlines: serde_json::Value,
) -> Report {
    let probe_hists = probes_by_rate(probes);
    let probe: BTreeMap<String, ProbeReport> = probe_hists
        .iter()
        .map(|(k, (h, cycles, names))| {
            (
                k.clone(),
                ProbeReport {
                    wake_latency_us: h.distribution_us(),
                    cycles: *cycles,
                    probes: names.clone(),
                },
            )
        })
        .collect();

    let mut out = BTreeMap::new();
    let mut hops = Vec::new();
    let mut e2e = LatencyHistogram::new();
    let mut e2e_sources = Vec::new();
    for p in processes {
        let wake = p.wake_latency().distribution_us();
        let probe_wake = probe
            .get(&probe_key(p.rate_hz()))
            .map(|r| r.wake_latency_us);
        let ratio = probe_wake
            .filter(|pw| pw.p99 > 0.0 && wake.count > 0)
            .map(|pw| wake.p99 / pw.p99);
        let mean = p.mean_period_us();
        let nominal_us = (p.rate_hz() > 0.0).then(|| 1e6 / p.rate_hz());
        let error_pct = mean.zip(nominal_us).map(|(m, n)| (m - n) / n * 100.0);
        let name = unique_name(&out, p.name());
        // A registered input that never arrived (e.g. arm-ctl not in this ensemble) is no hop.
        for h in p.hops().iter().filter(|h| !h.latency.is_empty()) {
            hops.push(HopReport {
                from: producer_of(producers, &h.topic).to_owned(),
                to: name.clone(),
                topic: h.topic.clone(),
                latency_us: h.latency.distribution_us(),
            });
        }
        if !p.end_to_end().is_empty() {
            e2e.merge(p.end_to_end());
            e2e_sources.push(name.clone());
        }
        out.insert(
            name,
            ProcessReport {
                rate_hz: p.rate_hz(),
                cycles: p.cycles(),
                wake_latency_us: wake,
                exec_us: p.exec().distribution_us(),
                exec_cpu_us: p.exec_cpu().distribution_us(),
                period_us: p.period().distribution_us(),
                input_age_us: p.input_age().distribution_us(),
                probe_wake_latency_us: probe_wake,
                wake_p99_over_probe_p99: ratio,
                mean_period_us: mean,
                mean_period_error_pct: error_pct,
                period_series_dropped: p.series_dropped(),
                saturated: p.saturated(),
            },
        );
    }
    Report {
        processes: out,
        hops,
        end_to_end_us: e2e.distribution_us(),
        end_to_end_sources: e2e_sources,
        probe,
        deadlines,
    }
}

/// Microseconds with precision that suits their size, right-aligned by the caller.
fn us(v: f64) -> String {
    if v >= 10_000.0 {
        format!("{v:.0}")
    } else if v >= 10.0 {
        format!("{v:.1}")
    } else {
        format!("{v:.2}")
    }
}

fn dist_cells(d: &Distribution) -> String {
    format!(
        "{:>10} {:>10} {:>10} {:>10} {:>9}",
        us(d.p50),
        us(d.p99),
        us(d.p999),
        us(d.max),
        d.count
    )
}

/// The report as a terminal table (µs): per process wake latency, exec and period with the probe at
/// the same rate beside them, then hops, end-to-end and the probes.
pub fn table(report: &Report) -> String {
    let mut s = String::new();
    let head = format!(
        "{:<24} {:<14} {:>10} {:>10} {:>10} {:>10} {:>9}",
        "", "µs", "p50", "p99", "p99.9", "max", "count"
    );
    let rule = "-".repeat(head.chars().count());
    let row = |s: &mut String, a: &str, b: &str, d: &Distribution| {
        let _ = writeln!(s, "{a:<24} {b:<14} {}", dist_cells(d));
    };

    let _ = writeln!(s, "Processes");
    let _ = writeln!(s, "{head}");
    let _ = writeln!(s, "{rule}");
    for (name, p) in &report.processes {
        let title = format!("{name} @ {} Hz", probe_key(p.rate_hz));
        row(&mut s, &title, "wake latency", &p.wake_latency_us);
        let probe_label = match p.wake_p99_over_probe_p99 {
            Some(r) => format!("  {r:.2}x probe p99"),
            None => String::new(),
        };
        match &p.probe_wake_latency_us {
            Some(d) => row(&mut s, &probe_label, "probe wake", d),
            None => {
                let _ = writeln!(s, "{:<24} {:<14} {:>10}", "", "probe wake", "(no probe)");
            }
        }
        row(
            &mut s,
            &format!("  cycles {}", p.cycles),
            "exec",
            &p.exec_us,
        );
        if p.exec_cpu_us.count > 0 {
            row(&mut s, "", "exec (cpu)", &p.exec_cpu_us);
        }
        let mean = match (p.mean_period_us, p.mean_period_error_pct) {
            (Some(m), Some(e)) => format!("  mean {m:.2} ({e:+.3}%)"),
            (Some(m), None) => format!("  mean {m:.2}"),
            _ => String::new(),
        };
        row(&mut s, &mean, "period", &p.period_us);
        if p.input_age_us.count > 0 {
            row(&mut s, "", "input age", &p.input_age_us);
        }
        if p.period_series_dropped > 0 || p.saturated > 0 {
            let _ = writeln!(
                s,
                "{:<24} series dropped {}, values over 60 s {}",
                "", p.period_series_dropped, p.saturated
            );
        }
        let _ = writeln!(s);
    }

    if !report.hops.is_empty() {
        let _ = writeln!(s, "Hops (receive − t_publish)");
        let _ = writeln!(
            s,
            "{:<39} {:>10} {:>10} {:>10} {:>10} {:>9}",
            "from → to (topic)", "p50", "p99", "p99.9", "max", "count"
        );
        let _ = writeln!(s, "{rule}");
        for h in &report.hops {
            let label = format!("{} → {} ({})", h.from, h.to, h.topic);
            if label.chars().count() <= 39 {
                let _ = writeln!(s, "{label:<39} {}", dist_cells(&h.latency_us));
            } else {
                let _ = writeln!(s, "{label}");
                let _ = writeln!(s, "{:<39} {}", "", dist_cells(&h.latency_us));
            }
        }
        let _ = writeln!(s);
    }

    let _ = writeln!(s, "End to end (rotor command t_publish − IMU t_sample)");
    if report.end_to_end_us.count > 0 {
        row(
            &mut s,
            &report.end_to_end_sources.join(", "),
            "latency",
            &report.end_to_end_us,
        );
    } else {
        let _ = writeln!(s, "  (not recorded)");
    }
    let _ = writeln!(s);

    let _ = writeln!(s, "Probe loops (the machine's own limit)");
    if report.probe.is_empty() {
        let _ = writeln!(s, "  (no probe ran)");
    }
    for (rate, p) in &report.probe {
        row(
            &mut s,
            &format!("{rate} Hz"),
            "wake latency",
            &p.wake_latency_us,
        );
    }
    s
}
