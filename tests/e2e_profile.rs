//! End-to-end: a short `aerograsp profile` run writes a well-formed report.json (the keys other
//! tools read), a table, and PNG plots, and leaves nothing behind. Timing thresholds are not
//! asserted here: they belong to the profile run itself (see README, "Profiling").

mod common;

use std::process::Command;

use common::{live_processes_with_arg, unique_prefix};

fn is_distribution(v: &serde_json::Value) -> bool {
    ["p50", "p90", "p99", "p999", "max", "count"]
        .iter()
        .all(|k| v.get(k).is_some_and(|x| x.is_number()))
}

#[test]
fn short_profile_run_writes_a_well_formed_report_and_plots() {
    common::install_deps();
    let prefix = unique_prefix("profile");
    let out = std::env::temp_dir().join("aerograsp-e2e").join(&prefix);
    let _ = std::fs::remove_dir_all(&out);
    let run = Command::new(common::exe())
        .args([
            "profile",
            "--duration",
            "3",
            "--quiet",
            "--prefix",
            &prefix,
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("spawn");
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stderr}");
    let stdout = String::from_utf8_lossy(&run.stdout);
    assert!(stdout.contains("attitude-ctl"), "table: {stdout}");

    let report: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("report.json")).expect("report.json"),
    )
    .expect("JSON");
    for (name, rate) in [
        ("plant-sim", 1000.0),
        ("state-estimator", 500.0),
        ("position-ctl", 100.0),
        ("attitude-ctl", 500.0),
    ] {
        let p = &report["processes"][name];
        assert_eq!(p["rate_hz"].as_f64(), Some(rate), "{name}: {p}");
        assert!(p["cycles"].as_u64().is_some_and(|c| c > 0), "{name}");
        for k in ["wake_latency_us", "exec_us", "exec_cpu_us", "period_us"] {
            assert!(is_distribution(&p[k]), "{name}.{k}: {}", p[k]);
        }
        // The thread's CPU time on one cycle in CPU_TIME_EVERY, read inside the cycle's
        // wall-time span: never more than the longest cycle.
        let cycles = p["cycles"].as_u64().unwrap();
        assert_eq!(
            p["exec_cpu_us"]["count"].as_u64(),
            Some(cycles.div_ceil(aerograsp_runtime::service::CPU_TIME_EVERY)),
            "{name}: {}",
            p["exec_cpu_us"]
        );
        let (cpu_max, wall_max) = (
            p["exec_cpu_us"]["max"].as_f64().unwrap(),
            p["exec_us"]["max"].as_f64().unwrap(),
        );
        assert!(
            cpu_max > 0.0 && cpu_max <= wall_max * 1.002,
            "{name}: CPU time max {cpu_max} us, wall max {wall_max} us"
        );
    }
    // The same histograms in the HdrHistogram log format, read by the Python `hdrhistogram`
    // package (a reader we did not write): counts equal, percentiles within the buckets' 0.1 %.
    let hlog = std::process::Command::new(common::python())
        .arg(common::repo_root().join("tests/python/check_hlog.py"))
        .arg(out.join("histograms.hlog"))
        .output()
        .expect("run the hdrh reader");
    assert!(
        hlog.status.success(),
        "{}",
        String::from_utf8_lossy(&hlog.stderr)
    );
    let hlog: serde_json::Value = serde_json::from_slice(&hlog.stdout).expect("json");
    let wake = &hlog["attitude-ctl/wake_latency"];
    let ours = &report["processes"]["attitude-ctl"]["wake_latency_us"];
    assert_eq!(wake["count"], ours["count"], "{wake} vs {ours}");
    let close = |ns: &serde_json::Value, us: &serde_json::Value| {
        let (a, b) = (ns.as_f64().unwrap() / 1e3, us.as_f64().unwrap());
        (a - b).abs() <= 0.002 * b.max(1.0)
    };
    // The median and the maximum agree to the bucket; at p99 of ~1500 samples the two readers
    // round the rank differently (nearest vs ceiling), which on a sparse tail is a neighbouring
    // sample, so only that it lies between our p90 and p99.9 is asserted.
    assert!(close(&wake["p50"], &ours["p50"]), "{wake} vs {ours}");
    assert!(close(&wake["max"], &ours["max"]), "{wake} vs {ours}");
    let p99 = wake["p99"].as_f64().unwrap() / 1e3;
    assert!(
        p99 >= ours["p90"].as_f64().unwrap() * 0.998
            && p99 <= ours["p999"].as_f64().unwrap() * 1.002,
        "{wake} vs {ours}"
    );
    assert!(hlog
        .as_object()
        .unwrap()
        .keys()
        .any(|k| k.starts_with("state-estimator/hop/")));
    let hops = report["hops"].as_array().expect("hops");
    assert!(
        hops.iter()
            .any(|h| h["from"] == "state-estimator" && h["to"] == "attitude-ctl"),
        "{hops:?}"
    );
    assert!(hops.iter().all(|h| is_distribution(&h["latency_us"])));
    assert!(is_distribution(&report["end_to_end_us"]));
    assert!(report["end_to_end_us"]["count"]
        .as_u64()
        .is_some_and(|c| c > 0));
    for rate in ["500", "100", "1000"] {
        assert!(
            is_distribution(&report["probe"][rate]["wake_latency_us"]),
            "probe {rate}: {}",
            report["probe"]
        );
    }
    assert!(report["deadlines"]["attitude-ctl"]["deadline_misses"].is_u64());
    // The default ensemble leaves the idle CPUs to the machine, and says so.
    assert!(
        report["cpu_dma_latency_us"].is_null(),
        "{}",
        report["cpu_dma_latency_us"]
    );

    // The host's share of the run: the supervisor's /proc/stat readings, every ~100 ms over
    // the ensemble's run (README "The host's share").
    let host = &report["host"];
    let covered = host["covered_s"].as_f64().unwrap_or(0.0);
    assert!(covered > 2.4, "a 3 s run: {host:#}");
    assert!(stdout.contains("host: "), "{stdout}");
    assert!(
        host["steal_fraction"]
            .as_f64()
            .is_some_and(|f| (0.0..=1.0).contains(&f)),
        "{host:#}"
    );
    assert!(
        host["stalls"].is_array() && host["window_ms"] == 100.0,
        "{host:#}"
    );

    // cyclictest ran beside the ensemble, at the attitude loop's rate: at the top FIFO
    // priority and at the attitude loop's own scheduling (SCHED_OTHER in the default file).
    let ct = &report["cyclictest"];
    for key in ["top", "at_attitude_priority"] {
        assert!(is_distribution(&ct[key]), "cyclictest.{key}: {ct}");
        let n = ct[key]["count"].as_u64().unwrap();
        // 3 s at 500 Hz from the go: 1 500 wake-ups, fewer where a loaded machine makes a
        // SCHED_OTHER cyclictest skip some.
        assert!(n > 500, "cyclictest.{key}: {n} wake-ups");
        assert!(ct[key]["p50"].as_f64() <= ct[key]["p99"].as_f64());
        assert_eq!(ct[key]["settings"]["interval_us"], 2000, "{ct}");
    }
    assert_eq!(ct["top"]["settings"]["policy"], "fifo");
    assert_eq!(ct["top"]["settings"]["priority"], 99);
    assert_eq!(ct["at_attitude_priority"]["settings"]["policy"], "other");
    for k in [
        "attitude_wake_p99_over_cyclictest_top_p99",
        "probe_p99_over_cyclictest_p99",
        "end_to_end_p50_us",
    ] {
        assert!(
            report["criteria"][k]["met"].is_boolean(),
            "criteria.{k}: {}",
            report["criteria"]
        );
    }
    assert!(
        stdout.contains("cyclictest beside the ensemble"),
        "{stdout}"
    );

    // The raw iceoryx2 chain ran right after, and each chain hop has its overhead ratio.
    let raw = &report["raw_chain"];
    let published = raw["published"].as_u64().expect("raw_chain.published");
    assert!(
        published > 500,
        "raw chain: {published} samples in 3 s at 500 Hz"
    );
    // A chain of blocking waits with 256-sample buffers (0.5 s) loses nothing.
    assert_eq!(
        raw["received"]["estimator"].as_u64(),
        Some(published),
        "{raw}"
    );
    assert_eq!(
        raw["received"]["attitude"].as_u64(),
        Some(published),
        "{raw}"
    );
    let fo = &report["framework_overhead"];
    for (topic, from, to) in [
        ("imu", "plant-sim", "state-estimator"),
        ("vehicle_state", "state-estimator", "attitude-ctl"),
    ] {
        let h = &fo["hops"][topic];
        assert_eq!(
            (h["from"].as_str(), h["to"].as_str()),
            (Some(from), Some(to)),
            "{fo}"
        );
        for k in ["p50", "p99", "ensemble_p50_us", "raw_p50_us", "raw_p99_us"] {
            assert!(
                h[k].as_f64().is_some_and(|v| v > 0.0),
                "framework_overhead.hops.{topic}.{k}: {fo}"
            );
        }
        let ratio = h["p50"].as_f64().unwrap();
        let quotient = h["ensemble_p50_us"].as_f64().unwrap() / h["raw_p50_us"].as_f64().unwrap();
        assert!((ratio - quotient).abs() < 1e-9, "{fo}");
    }
    assert!(
        fo["end_to_end"]["p99"].as_f64().is_some_and(|v| v > 0.0),
        "{fo}"
    );
    // Each chain process's cycle beside the raw node's empty one, and every service's exec
    // against its target.
    for (name, node) in [
        ("plant-sim", "plant"),
        ("state-estimator", "estimator"),
        ("attitude-ctl", "attitude"),
    ] {
        let e = &fo["exec"][name];
        assert_eq!(e["raw_node"], node, "{fo}");
        for k in ["p50", "p99", "ensemble_p50_us", "raw_p50_us"] {
            assert!(
                e[k].as_f64().is_some_and(|v| v > 0.0),
                "framework_overhead.exec.{name}.{k}: {fo}"
            );
        }
        // A consumer's cycle per sample, the plant's per tick that publishes.
        assert_eq!(
            raw["exec_us"][node]["count"].as_u64(),
            Some(published),
            "{raw}"
        );
    }
    for key in ["exec_p50_us", "exec_cpu_p50_us"] {
        let crit = &report["criteria"][key];
        for name in [
            "plant-sim",
            "state-estimator",
            "attitude-ctl",
            "position-ctl",
        ] {
            assert!(
                crit[name]["value"].as_f64().is_some_and(|v| v > 0.0),
                "{key}: {crit}"
            );
            assert!(crit[name]["met"].is_boolean(), "{key}: {crit}");
        }
        assert_eq!(crit["plant-sim"]["target"], "<= 15", "{key}: {crit}");
        assert_eq!(crit["attitude-ctl"]["target"], "<= 10", "{key}: {crit}");
    }
    assert!(stdout.contains("framework overhead"), "{stdout}");
    let raw_prefix = format!("{prefix}-raw");
    assert!(
        live_processes_with_arg(&raw_prefix).is_empty(),
        "raw chain nodes left"
    );
    // Nor anything of the raw chain in iceoryx2 or /dev/shm.
    for p in [prefix.as_str(), raw_prefix.as_str()] {
        let out = Command::new(common::exe())
            .args(["resources", "--prefix", p, "--json"])
            .output()
            .expect("resources");
        let left: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
        assert_eq!(
            left,
            serde_json::json!({"nodes": [], "root": null, "services": [], "shm": []}),
            "left behind for {p}"
        );
    }

    let pngs: Vec<_> = std::fs::read_dir(&out)
        .expect("out dir")
        .flatten()
        .filter(|e| e.path().extension().is_some_and(|x| x == "png"))
        .collect();
    assert!(pngs.len() >= 6, "plots: {pngs:?}");
    for e in &pngs {
        let bytes = std::fs::read(e.path()).expect("png");
        assert!(
            bytes.starts_with(b"\x89PNG\r\n\x1a\n"),
            "{:?} is not a PNG",
            e.path()
        );
    }
    assert!(
        live_processes_with_arg(&prefix).is_empty(),
        "processes left"
    );
    let _ = std::fs::remove_dir_all(&out);
}
