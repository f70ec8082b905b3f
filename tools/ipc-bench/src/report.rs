//! Turns round-trip histograms into the JSON report, the transport ratios and the human table.
//!
//! Everything here is pure (no clocks, no I/O), so it is unit-tested with known values.

use hdrhistogram::Histogram;
pub use ipc_bench::iox_util::new_histogram;
use serde::{Serialize, Serializer};
use serde_json::Value;

/// Transport names exactly as they appear in the report.
pub const IOX_POLL: &str = "iceoryx2-poll";
pub const IOX_WAIT: &str = "iceoryx2-wait";
pub const UDS: &str = "uds";
pub const CROSSBEAM: &str = "crossbeam";

/// Transports the other ones are compared with, in this order.
const BASELINES: [&str; 2] = [IOX_POLL, IOX_WAIT];

/// Percentiles of one (transport, payload) measurement, in nanoseconds.
#[derive(Debug, Clone, PartialEq)]
pub struct Summary {
    pub transport: String,
    pub payload_bytes: usize,
    pub count: u64,
    pub min_ns: u64,
    pub mean_ns: f64,
    pub p50_ns: u64,
    pub p90_ns: u64,
    pub p99_ns: u64,
    pub p999_ns: u64,
    pub max_ns: u64,
}

impl Summary {
    pub fn from_histogram(transport: &str, payload_bytes: usize, h: &Histogram<u64>) -> Self {
        Self {
            transport: transport.to_string(),
            payload_bytes,
            count: h.len(),
            min_ns: h.min(),
            mean_ns: h.mean(),
            p50_ns: h.value_at_quantile(0.50),
            p90_ns: h.value_at_quantile(0.90),
            p99_ns: h.value_at_quantile(0.99),
            p999_ns: h.value_at_quantile(0.999),
            max_ns: h.max(),
        }
    }
}

/// Nanoseconds as microseconds, rounded to the nanosecond.
fn us(ns: f64) -> f64 {
    ns.round() / 1000.0
}

fn round3(v: f64) -> f64 {
    (v * 1000.0).round() / 1000.0
}

/// A JSON object whose keys keep the order they were inserted in (serde_json's own map sorts).
#[derive(Debug, Clone, PartialEq)]
pub struct Ordered<V>(pub Vec<(String, V)>);

impl<V: Serialize> Serialize for Ordered<V> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.collect_map(self.0.iter().map(|(k, v)| (k, v)))
    }
}

/// Round-trip statistics in microseconds; `p50`, `p99`, `max`, `count` are the required keys.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RoundTripUs {
    pub p50: f64,
    pub p99: f64,
    pub max: f64,
    pub count: u64,
    pub min: f64,
    pub mean: f64,
    pub p90: f64,
    pub p999: f64,
}

/// One entry of `results`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ResultRow {
    pub transport: String,
    pub payload_bytes: usize,
    pub round_trip_us: RoundTripUs,
}

impl From<&Summary> for ResultRow {
    fn from(s: &Summary) -> Self {
        Self {
            transport: s.transport.clone(),
            payload_bytes: s.payload_bytes,
            round_trip_us: RoundTripUs {
                p50: us(s.p50_ns as f64),
                p99: us(s.p99_ns as f64),
                max: us(s.max_ns as f64),
                count: s.count,
                min: us(s.min_ns as f64),
                mean: us(s.mean_ns),
                p90: us(s.p90_ns as f64),
                p999: us(s.p999_ns as f64),
            },
        }
    }
}

/// The whole report: the required `results` and `ratios`, then run settings, machine facts and
/// the shared-memory clean-up check under `run`.
#[derive(Debug, Clone, Serialize)]
pub struct Report {
    pub results: Vec<ResultRow>,
    pub ratios: Ordered<Ordered<f64>>,
    pub run: Value,
}

/// Key-safe form of a transport name (`iceoryx2-poll` → `iceoryx2_poll`).
fn key(transport: &str) -> String {
    transport.replace('-', "_")
}

/// Per payload size (ascending), `<other>_p50_over_<baseline>_p50` and the same for p99, for
/// each baseline (`iceoryx2-poll`, then `iceoryx2-wait`) and each other transport measured at
/// that size. A ratio above 1 means the other transport is slower than the baseline.
pub fn ratios(summaries: &[Summary]) -> Ordered<Ordered<f64>> {
    let mut sizes: Vec<usize> = summaries.iter().map(|s| s.payload_bytes).collect();
    sizes.sort_unstable();
    sizes.dedup();
    let mut out = Vec::new();
    for size in sizes {
        let at_size: Vec<&Summary> = summaries
            .iter()
            .filter(|s| s.payload_bytes == size)
            .collect();
        let mut per_size = Vec::new();
        for (i, base_name) in BASELINES.iter().enumerate() {
            let Some(base) = at_size.iter().find(|s| s.transport == *base_name) else {
                continue;
            };
            for other in at_size
                .iter()
                .filter(|s| !BASELINES[..=i].contains(&s.transport.as_str()))
            {
                for (stat, o, b) in [
                    ("p50", other.p50_ns, base.p50_ns),
                    ("p99", other.p99_ns, base.p99_ns),
                ] {
                    if b > 0 {
                        per_size.push((
                            format!(
                                "{}_{stat}_over_{}_{stat}",
                                key(&other.transport),
                                key(base_name)
                            ),
                            round3(o as f64 / b as f64),
                        ));
                    }
                }
            }
        }
        out.push((size.to_string(), Ordered(per_size)));
    }
    Ordered(out)
}

pub fn assemble(summaries: &[Summary], run: Value) -> Report {
    Report {
        results: summaries.iter().map(ResultRow::from).collect(),
        ratios: ratios(summaries),
        run,
    }
}

/// A short table for people, in microseconds.
pub fn table(summaries: &[Summary]) -> String {
    let mut out = format!(
        "{:<14} {:>7} {:>9} {:>9} {:>9} {:>10} {:>10} {:>8}\n",
        "transport", "bytes", "p50 µs", "p90 µs", "p99 µs", "p99.9 µs", "max µs", "count"
    );
    for s in summaries {
        out.push_str(&format!(
            "{:<14} {:>7} {:>9.2} {:>9.2} {:>9.2} {:>10.2} {:>10.2} {:>8}\n",
            s.transport,
            s.payload_bytes,
            s.p50_ns as f64 / 1000.0,
            s.p90_ns as f64 / 1000.0,
            s.p99_ns as f64 / 1000.0,
            s.p999_ns as f64 / 1000.0,
            s.max_ns as f64 / 1000.0,
            s.count
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    fn summary(transport: &str, payload_bytes: usize, p50_ns: u64, p99_ns: u64) -> Summary {
        Summary {
            transport: transport.into(),
            payload_bytes,
            count: 100,
            min_ns: p50_ns / 2,
            mean_ns: p50_ns as f64,
            p50_ns,
            p90_ns: p50_ns,
            p99_ns,
            p999_ns: p99_ns,
            max_ns: p99_ns * 2,
        }
    }

    #[test]
    fn percentiles_of_known_values() {
        let mut h = new_histogram();
        // 1 µs .. 1000 µs, one sample each.
        for v in 1..=1000u64 {
            h.record(v * 1000).unwrap();
        }
        let s = Summary::from_histogram(UDS, 80, &h);
        assert_eq!(s.count, 1000);
        let close = |got: u64, want: u64| (got as f64 - want as f64).abs() <= want as f64 * 1e-3;
        assert!(close(s.p50_ns, 500_000), "p50 {}", s.p50_ns);
        assert!(close(s.p99_ns, 990_000), "p99 {}", s.p99_ns);
        assert!(close(s.max_ns, 1_000_000), "max {}", s.max_ns);
        assert!(close(s.min_ns, 1_000), "min {}", s.min_ns);
        assert!((s.mean_ns - 500_500.0).abs() < 500_500.0 * 1e-3);
    }

    #[test]
    fn ratios_per_payload_against_both_baselines() {
        let all = [
            summary(IOX_POLL, 80, 1_000, 2_000),
            summary(IOX_WAIT, 80, 50_000, 100_000),
            summary(UDS, 80, 10_000, 40_000),
            summary(CROSSBEAM, 80, 500, 1_000),
            summary(IOX_POLL, 4096, 2_000, 4_000),
            summary(UDS, 4096, 12_000, 20_000),
        ];
        let text = serde_json::to_string(&ratios(&all)).unwrap();
        assert!(text.find(r#""80""#).unwrap() < text.find(r#""4096""#).unwrap());
        let r = serde_json::to_value(ratios(&all)).unwrap();
        let small = r["80"].as_object().unwrap();
        assert_eq!(small["uds_p50_over_iceoryx2_poll_p50"], json!(10.0));
        assert_eq!(small["uds_p99_over_iceoryx2_poll_p99"], json!(20.0));
        assert_eq!(
            small["iceoryx2_wait_p50_over_iceoryx2_poll_p50"],
            json!(50.0)
        );
        assert_eq!(small["crossbeam_p50_over_iceoryx2_poll_p50"], json!(0.5));
        assert_eq!(small["uds_p50_over_iceoryx2_wait_p50"], json!(0.2));
        assert!(!small.contains_key("iceoryx2_poll_p50_over_iceoryx2_wait_p50"));
        assert_eq!(small.len(), 10);
        let big = r["4096"].as_object().unwrap();
        assert_eq!(big["uds_p50_over_iceoryx2_poll_p50"], json!(6.0));
        assert_eq!(big.len(), 2);
    }

    #[test]
    fn report_has_the_required_shape() {
        let all = [
            summary(IOX_POLL, 80, 1_234, 2_000),
            summary(UDS, 80, 9_876, 20_000),
        ];
        let report = assemble(&all, json!({"clean": true}));
        let text = serde_json::to_string(&report).unwrap();
        // Required keys come first, in the documented order.
        assert!(text.starts_with(r#"{"results":[{"transport":"iceoryx2-poll","payload_bytes":80,"round_trip_us":{"p50":1.234,"p99":2.0,"max":4.0,"count":100,"#));
        assert!(text.find(r#""ratios""#).unwrap() < text.find(r#""run""#).unwrap());
        let v = serde_json::to_value(&report).unwrap();
        let results = v["results"].as_array().unwrap();
        assert_eq!(results.len(), 2);
        assert_eq!(results[0]["transport"], json!("iceoryx2-poll"));
        assert_eq!(results[0]["payload_bytes"], json!(80));
        let rt = &results[0]["round_trip_us"];
        assert_eq!(rt["p50"], json!(1.234));
        assert_eq!(rt["p99"], json!(2.0));
        assert_eq!(rt["max"], json!(4.0));
        assert_eq!(rt["count"], json!(100));
        assert_eq!(
            v["ratios"]["80"]["uds_p50_over_iceoryx2_poll_p50"],
            json!(8.003)
        );
        assert_eq!(v["run"]["clean"], json!(true));
        let t = table(&all);
        assert_eq!(t.lines().count(), 3);
        assert!(t.contains("iceoryx2-poll"));
    }
}
