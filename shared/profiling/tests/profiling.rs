//! Known inputs with known percentiles, lossless save/load, report.json's shape and PNG output.

use std::collections::BTreeMap;
use std::path::PathBuf;

use aerograsp_profiling::{
    build_report, probe_key, table, write_plots, LatencyHistogram, ProcessProfile, HIGHEST_NS,
};
use serde_json::Value;

/// A fresh directory under the system temp dir, removed on drop.
struct TempDir(PathBuf);

impl TempDir {
    fn new(tag: &str) -> Self {
        let p =
            std::env::temp_dir().join(format!("aerograsp-profiling-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&p);
        std::fs::create_dir_all(&p).expect("create temp dir");
        TempDir(p)
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= b.abs() * rel
}

#[test]
fn uniform_1_to_1000_us_gives_known_percentiles() {
    let mut h = LatencyHistogram::new();
    for us in 1..=1000u64 {
        h.record(us * 1000);
    }
    let d = h.distribution_us();
    assert_eq!(d.count, 1000);
    assert_eq!(h.count(), 1000);
    // HDR with 3 significant digits: within 0.1 % (plus the one-sample step of the quantile).
    assert!(close(d.p50, 500.0, 2e-3), "p50 {}", d.p50);
    assert!(close(d.p90, 900.0, 2e-3), "p90 {}", d.p90);
    assert!(close(d.p99, 990.0, 2e-3), "p99 {}", d.p99);
    assert!(close(d.p999, 999.0, 2e-3), "p999 {}", d.p999);
    assert_eq!(d.max, 1000.0, "max is exact");
    assert!(d.p50 <= d.p90 && d.p90 <= d.p99 && d.p99 <= d.p999 && d.p999 <= d.max);
}

#[test]
fn record_takes_zero_and_huge_values_without_panicking() {
    let mut h = LatencyHistogram::new();
    h.record(0);
    h.record(HIGHEST_NS);
    h.record(HIGHEST_NS + 1);
    h.record(u64::MAX);
    assert_eq!(h.count(), 4);
    assert_eq!(h.saturated(), 2);
    assert_eq!(h.min_ns(), 0);
    assert_eq!(h.max_ns(), u64::MAX);
    let d = h.distribution_us();
    assert_eq!(d.count, 4);
    assert!(d.p50 >= 0.0 && d.p999 <= d.max);

    let empty = LatencyHistogram::new().distribution_us();
    assert_eq!(empty.count, 0);
    assert_eq!(empty.max, 0.0);
}

#[test]
fn merge_equals_recording_everything_in_one() {
    let (mut a, mut b, mut all) = (
        LatencyHistogram::new(),
        LatencyHistogram::new(),
        LatencyHistogram::new(),
    );
    for v in (0..5000u64).map(|i| i * 997 + 13) {
        if v % 2 == 0 { &mut a } else { &mut b }.record(v);
        all.record(v);
    }
    a.merge(&b);
    assert_eq!(a.distribution_us(), all.distribution_us());
    assert_eq!(a.min_ns(), all.min_ns());
    assert_eq!(
        a.buckets().collect::<Vec<_>>(),
        all.buckets().collect::<Vec<_>>()
    );
}

/// A loop at `rate_hz` whose start times jitter deterministically, with `wake` ns wake latency.
fn synthetic(name: &str, rate_hz: f64, cycles: u64, wake: impl Fn(u64) -> u64) -> ProcessProfile {
    let period = (1e9 / rate_hz) as u64;
    let mut p = ProcessProfile::new(name, rate_hz, 10_000);
    for i in 0..cycles {
        let w = wake(i);
        p.record_cycle(1_000_000_000 + i * period + w, w, 40_000 + (i % 7) * 1000);
    }
    p
}

#[test]
fn save_load_round_trip_is_lossless() {
    let dir = TempDir::new("roundtrip");
    let mut p = synthetic("attitude-ctl", 500.0, 2000, |i| {
        20_000 + (i * 7919) % 50_000
    });
    let imu = p.register_hop("imu");
    let est = p.register_hop("state/estimate");
    assert_eq!(
        p.register_hop("imu"),
        imu,
        "registering twice returns the same hop"
    );
    for i in 0..2000u64 {
        p.record_hop(imu, 5_000 + i * 3);
        p.record_hop(est, 70_000 + i);
        p.record_input_age(100_000 + i * 11);
        p.record_end_to_end(300_000 + i * 101);
        if i % 17 == 0 {
            p.record_exec_cpu(30_000 + i * 5);
        }
    }
    p.record_hop(99, 1); // unknown index: counted, not a panic
    p.record_input_age(u64::MAX);

    let path = dir.0.join("attitude-ctl.json");
    p.save(&path).expect("save");
    let q = ProcessProfile::load(&path).expect("load");

    assert_eq!(q.to_json().unwrap(), p.to_json().unwrap());
    assert_eq!(q.name(), "attitude-ctl");
    assert_eq!(q.rate_hz(), 500.0);
    assert_eq!(q.cycles(), 2000);
    assert_eq!(q.mean_period_us(), p.mean_period_us());
    assert_eq!(q.unknown_hop_records(), 1);
    assert_eq!(q.input_age().saturated(), 1);
    for (a, b) in [
        (p.wake_latency(), q.wake_latency()),
        (p.exec(), q.exec()),
        (p.exec_cpu(), q.exec_cpu()),
        (p.period(), q.period()),
        (p.input_age(), q.input_age()),
        (p.end_to_end(), q.end_to_end()),
        (&p.hops()[0].latency, &q.hops()[0].latency),
        (&p.hops()[1].latency, &q.hops()[1].latency),
    ] {
        assert_eq!(a.distribution_us(), b.distribution_us());
        assert_eq!(
            a.buckets().collect::<Vec<_>>(),
            b.buckets().collect::<Vec<_>>()
        );
    }
    assert_eq!(q.period_series(), p.period_series());

    assert_eq!(q.exec_cpu().count(), 118);
    assert!(q
        .histograms()
        .iter()
        .any(|(k, h)| k == "exec_cpu" && h.count() == 118));

    // A profile written before the CPU time was recorded loads with an empty one.
    let mut old: serde_json::Value = serde_json::from_str(&p.to_json().unwrap()).unwrap();
    old.as_object_mut()
        .unwrap()
        .remove("exec_cpu")
        .expect("the key it had");
    let older = ProcessProfile::from_json(&old.to_string()).expect("an older profile loads");
    assert!(older.exec_cpu().is_empty());
    assert_eq!(older.exec().count(), 2000);

    // A loaded profile keeps recording like the original.
    let mut q = q;
    q.record_hop(est, 1);
    assert_eq!(q.hops()[est].latency.count(), 2001);
}

#[test]
fn load_rejects_bad_input_with_errors() {
    let dir = TempDir::new("bad");
    assert!(ProcessProfile::load(&dir.0.join("missing.json")).is_err());
    let bad = dir.0.join("bad.json");
    std::fs::write(&bad, "{not json").unwrap();
    assert!(ProcessProfile::load(&bad).is_err());

    let mut text: Value =
        serde_json::from_str(&ProcessProfile::new("x", 100.0, 4).to_json().unwrap()).unwrap();
    text["wake_latency"]["buckets"] = serde_json::json!([[1000, 2]]);
    text["wake_latency"]["count"] = serde_json::json!(3);
    assert!(
        ProcessProfile::from_json(&text.to_string()).is_err(),
        "count mismatch"
    );
    text["wake_latency"]["count"] = serde_json::json!(2);
    text["wake_latency"]["max_ns"] = serde_json::json!(1000);
    text["wake_latency"]["min_ns"] = serde_json::json!(1000);
    assert!(ProcessProfile::from_json(&text.to_string()).is_ok());
    text["wake_latency"]["buckets"] = serde_json::json!([[u64::MAX, 2]]);
    assert!(
        ProcessProfile::from_json(&text.to_string()).is_err(),
        "out of range"
    );
    text["wake_latency"]["buckets"] = serde_json::json!([[1000, 2]]);
    text["format"] = serde_json::json!(99);
    assert!(
        ProcessProfile::from_json(&text.to_string()).is_err(),
        "format"
    );
}

#[test]
fn period_series_is_bounded_and_counts_drops() {
    let mut p = ProcessProfile::new("probe", 1000.0, 5);
    for i in 0..10u64 {
        p.record_cycle(i * 1_000_000, 0, 0);
    }
    assert_eq!(p.cycles(), 10);
    assert_eq!(p.period().count(), 9, "period from the second cycle on");
    assert_eq!(p.period_series().len(), 5);
    assert_eq!(p.series_dropped(), 4);
    assert_eq!(p.period_series()[0], (1_000_000, 1_000_000));
    assert_eq!(p.period_series()[4], (5_000_000, 1_000_000));
}

#[test]
fn mean_period_is_exact_not_from_buckets() {
    let mut p = ProcessProfile::new("x", 500.0, 16);
    // Periods 2_000_001 and 2_000_002 ns: both land in one HDR bucket, the mean must not.
    for s in [0u64, 2_000_001, 4_000_003] {
        p.record_cycle(s, 0, 0);
    }
    assert_eq!(p.mean_period_us(), Some(2000.0015));
    let r = build_report(&[p], &[], &BTreeMap::new(), Value::Null);
    let x = &r.processes["x"];
    assert_eq!(x.mean_period_us, Some(2000.0015));
    let err = x.mean_period_error_pct.unwrap();
    assert!((err - 0.000075).abs() < 1e-9, "error pct {err}");
}

fn ensemble() -> (
    Vec<ProcessProfile>,
    Vec<ProcessProfile>,
    BTreeMap<String, String>,
) {
    let mut plant = synthetic("plant-sim", 1000.0, 3000, |i| 10_000 + (i * 31) % 20_000);
    let cmd = plant.register_hop("rotor_cmd");
    for i in 0..3000u64 {
        plant.record_hop(cmd, 8_000 + (i * 13) % 9_000);
        plant.record_end_to_end(400_000 + (i * 977) % 600_000);
    }
    let mut att = synthetic("attitude-ctl", 500.0, 1500, |i| {
        if i % 500 == 7 {
            2_000_000
        } else {
            30_000 + (i * 17) % 40_000
        }
    });
    let imu = att.register_hop("imu");
    let est = att.register_hop("estimate");
    for i in 0..1500u64 {
        att.record_hop(imu, 6_000 + i);
        att.record_hop(est, 9_000 + i);
        att.record_input_age(200_000 + i * 10);
    }
    let probes = vec![
        synthetic("probe-500", 500.0, 1500, |i| 25_000 + (i * 13) % 20_000),
        synthetic("probe-1000", 1000.0, 3000, |i| 20_000 + (i * 7) % 10_000),
    ];
    let producers = BTreeMap::from([
        ("imu".to_owned(), "plant-sim".to_owned()),
        ("estimate".to_owned(), "state-estimator".to_owned()),
        ("rotor_cmd".to_owned(), "attitude-ctl".to_owned()),
    ]);
    (vec![plant, att], probes, producers)
}

fn keys(v: &Value) -> Vec<&str> {
    v.as_object()
        .expect("an object")
        .keys()
        .map(String::as_str)
        .collect()
}

fn assert_distribution(v: &Value) {
    for k in ["p50", "p90", "p99", "p999", "max", "count"] {
        assert!(v.get(k).is_some_and(Value::is_number), "{k} in {v}");
    }
}

#[test]
fn report_json_has_the_required_keys_mapping_and_ratio() {
    let (procs, probes, producers) = ensemble();
    let deadlines = serde_json::json!({"attitude-ctl": {"misses": 3}});
    let report = build_report(&procs, &probes, &producers, deadlines.clone());
    let v = serde_json::to_value(&report).unwrap();

    for k in ["processes", "hops", "end_to_end_us", "probe", "deadlines"] {
        assert!(keys(&v).contains(&k), "top-level {k}");
    }
    assert_eq!(v["deadlines"], deadlines);
    assert_eq!(keys(&v["processes"]), ["attitude-ctl", "plant-sim"]);
    for (_, p) in v["processes"].as_object().unwrap() {
        for k in [
            "rate_hz",
            "cycles",
            "wake_latency_us",
            "exec_us",
            "exec_cpu_us",
            "period_us",
            "input_age_us",
            "probe_wake_latency_us",
            "wake_p99_over_probe_p99",
            "mean_period_us",
            "mean_period_error_pct",
        ] {
            assert!(p.get(k).is_some(), "process key {k}");
        }
        for k in [
            "wake_latency_us",
            "exec_us",
            "exec_cpu_us",
            "period_us",
            "input_age_us",
            "probe_wake_latency_us",
        ] {
            assert_distribution(&p[k]);
        }
    }
    assert_eq!(v["processes"]["attitude-ctl"]["cycles"], 1500);
    assert_eq!(v["processes"]["attitude-ctl"]["rate_hz"], 500.0);

    // Hops: from = producer of the topic, to = the consumer that measured it.
    let hops: Vec<(String, String, String)> = v["hops"]
        .as_array()
        .unwrap()
        .iter()
        .map(|h| {
            assert_distribution(&h["latency_us"]);
            let s = |k: &str| h[k].as_str().unwrap().to_owned();
            (s("from"), s("to"), s("topic"))
        })
        .collect();
    let t = |a: &str, b: &str, c: &str| (a.to_owned(), b.to_owned(), c.to_owned());
    assert_eq!(
        hops,
        [
            t("attitude-ctl", "plant-sim", "rotor_cmd"),
            t("plant-sim", "attitude-ctl", "imu"),
            t("state-estimator", "attitude-ctl", "estimate"),
        ]
    );

    assert_distribution(&v["end_to_end_us"]);
    assert_eq!(v["end_to_end_us"]["count"], 3000);
    assert_eq!(keys(&v["probe"]), ["1000", "500"]);
    assert_distribution(&v["probe"]["500"]["wake_latency_us"]);

    // Ratio: the service's wake p99 over the probe's at the same rate.
    let att = &report.processes["attitude-ctl"];
    let probe = report.probe["500"].wake_latency_us;
    assert_eq!(att.probe_wake_latency_us, Some(probe));
    let ratio = att.wake_p99_over_probe_p99.unwrap();
    assert!((ratio - att.wake_latency_us.p99 / probe.p99).abs() < 1e-12);
    assert!(
        ratio > 1.0,
        "the service wakes later than the probe: {ratio}"
    );
    let plant = &report.processes["plant-sim"];
    assert_eq!(
        plant.probe_wake_latency_us,
        Some(report.probe["1000"].wake_latency_us)
    );

    // The JSON reads back into the same report.
    let back: aerograsp_profiling::Report = serde_json::from_value(v).unwrap();
    assert_eq!(back, report);

    let text = table(&report);
    println!("{text}");
    for needle in [
        "attitude-ctl @ 500 Hz",
        "probe wake",
        "x probe p99",
        "rotor_cmd",
        "End to end",
    ] {
        assert!(text.contains(needle), "table lacks {needle:?}:\n{text}");
    }
}

#[test]
fn report_without_probe_or_producer_says_so() {
    let mut p = synthetic("lonely", 250.0, 10, |_| 1000);
    let hop = p.register_hop("mystery");
    p.record_hop(hop, 5_000);
    // A registered input that never arrived is not reported as a hop.
    p.register_hop("never-arrived");
    let r = build_report(&[p], &[], &BTreeMap::new(), Value::Null);
    assert_eq!(r.hops.len(), 1, "{:?}", r.hops);
    let x = &r.processes["lonely"];
    assert_eq!(x.probe_wake_latency_us, None);
    assert_eq!(x.wake_p99_over_probe_p99, None);
    assert_eq!(r.hops[0].from, "unknown");
    assert_eq!(r.end_to_end_us.count, 0);
    assert!(table(&r).contains("(no probe)"));
}

#[test]
fn probe_keys_are_short_rate_strings() {
    assert_eq!(probe_key(500.0), "500");
    assert_eq!(probe_key(1000.0 / 3.0), "333.333");
    assert_eq!(probe_key(62.5), "62.5");
}

#[test]
fn write_plots_produces_png_files() {
    let dir = TempDir::new("plots");
    let (procs, probes, producers) = ensemble();
    let files = write_plots(&dir.0.join("report"), &procs, &probes, &producers).expect("plots");
    let names: Vec<String> = files
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for expected in [
        "wake_latency_plant-sim.png",
        "wake_latency_attitude-ctl.png",
        "wake_latency_probe-500.png",
        "hop_plant-sim_to_attitude-ctl_imu.png",
        "hop_state-estimator_to_attitude-ctl_estimate.png",
        "hop_attitude-ctl_to_plant-sim_rotor_cmd.png",
        "period_attitude-ctl.png",
        "period_probe-1000.png",
        "end_to_end.png",
    ] {
        assert!(
            names.iter().any(|n| n == expected),
            "{expected} in {names:?}"
        );
    }
    for f in &files {
        let bytes = std::fs::read(f).unwrap();
        assert!(
            bytes.len() > 1000,
            "{} is {} bytes",
            f.display(),
            bytes.len()
        );
        assert_eq!(
            &bytes[..8],
            b"\x89PNG\r\n\x1a\n",
            "{} is a PNG",
            f.display()
        );
    }
    if let Ok(keep) = std::env::var("AEROGRASP_KEEP_PLOTS") {
        for f in &files {
            let _ = std::fs::copy(f, PathBuf::from(&keep).join(f.file_name().unwrap()));
        }
    }
}
