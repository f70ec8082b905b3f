//! The `--chain` mode end to end: three real processes over iceoryx2 under SCHED_OTHER.
//! No timing thresholds are asserted (the machine is shared); counts, shapes and clean-up are.

use std::process::Command;

use serde_json::Value;

const EXE: &str = env!("CARGO_BIN_EXE_ipc-bench");

/// Pids of live processes whose command line mentions `needle` (the run's unique prefix).
fn processes_with(needle: &str) -> Vec<u32> {
    let me = std::process::id();
    let mut found = Vec::new();
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Some(pid) = entry
            .file_name()
            .to_str()
            .and_then(|s| s.parse::<u32>().ok())
        else {
            continue;
        };
        if pid == me {
            continue;
        }
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        let cmdline = String::from_utf8_lossy(&cmdline).replace('\0', " ");
        if cmdline.contains(needle) {
            found.push(pid);
        }
    }
    found
}

/// `0,1,1` as the ensemble places the chain, or no pinning on a machine with a single CPU.
fn cpus() -> &'static str {
    if std::thread::available_parallelism().map_or(1, |n| n.get()) >= 2 {
        "0,1,1"
    } else {
        "any"
    }
}

fn check_distribution(name: &str, d: &Value) {
    let count = d["count"]
        .as_u64()
        .unwrap_or_else(|| panic!("{name}: no count in {d}"));
    assert!(count > 0, "{name}: empty distribution {d}");
    let p50 = d["p50"].as_f64().unwrap();
    let p99 = d["p99"].as_f64().unwrap();
    let max = d["max"].as_f64().unwrap();
    for k in ["p90", "p999", "mean"] {
        assert!(d[k].is_number(), "{name}: no {k} in {d}");
    }
    assert!(
        p50 <= p99 && p99 <= max,
        "{name}: p50 {p50} p99 {p99} max {max}"
    );
}

#[test]
fn chain_runs_loses_nothing_and_leaves_nothing() {
    let prefix = format!("ipc-bench-chain-test-{}", std::process::id());
    let out = Command::new(EXE)
        .args([
            "--chain",
            "--duration",
            "1.5",
            "--sched",
            "other",
            "--cpus",
            cpus(),
            "--prefix",
            &prefix,
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "ipc-bench --chain failed: {stderr}");
    let v: Value = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
        panic!(
            "stdout is not JSON ({e}): {}",
            String::from_utf8_lossy(&out.stdout)
        )
    });

    assert_eq!(v["transport"], "iceoryx2-wait");
    assert_eq!(v["sched"], "other");
    assert_eq!(v["imu_rate_hz"], 500.0);
    // 1.5 s at 500 Hz minus the 0.5 s warm-up.
    let expected = 1.5 * 500.0 - 0.5 * 500.0;
    let published = v["published"].as_u64().unwrap();
    assert!(
        (published as f64 - expected).abs() <= 0.25 * expected,
        "published {published}, expected about {expected}"
    );
    // A chain of blocking waits with 16-sample subscriber buffers loses nothing, even when a
    // consumer is descheduled for a while: it catches up from its buffer.
    assert_eq!(v["received"]["estimator"].as_u64(), Some(published), "{v}");
    assert_eq!(v["received"]["attitude"].as_u64(), Some(published), "{v}");

    let hops = v["hops"].as_array().unwrap();
    assert_eq!(hops.len(), 2);
    assert_eq!(
        (&hops[0]["topic"], &hops[0]["from"], &hops[0]["to"]),
        (&"imu".into(), &"plant".into(), &"estimator".into())
    );
    assert_eq!(
        (&hops[1]["topic"], &hops[1]["from"], &hops[1]["to"]),
        (
            &"vehicle_state".into(),
            &"estimator".into(),
            &"attitude".into()
        )
    );
    for h in hops {
        check_distribution(h["topic"].as_str().unwrap(), &h["latency_us"]);
        assert_eq!(h["latency_us"]["count"].as_u64(), Some(published));
    }
    check_distribution("end_to_end", &v["end_to_end_us"]);
    check_distribution("plant wake", &v["wake_latency_us"]["plant"]);
    assert_eq!(v["cleanup"]["clean"], true, "{v}");
    assert!(stderr.contains("hop imu"), "no table on stderr: {stderr}");

    assert_eq!(
        processes_with(&prefix),
        Vec::<u32>::new(),
        "chain processes left"
    );
}

#[test]
fn a_failing_node_fails_the_run_and_leaves_nothing() {
    let prefix = format!("ipc-bench-chain-fail-{}", std::process::id());
    // CPU 1000 is below CPU_SETSIZE but exists on no test machine: the attitude node's
    // sched_setaffinity fails while the estimator is already running.
    let out = Command::new(EXE)
        .args([
            "--chain",
            "--duration",
            "1",
            "--cpus",
            "any,any,1000",
            "--prefix",
            &prefix,
        ])
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "the run should fail: {stderr}");
    assert!(stderr.contains("sched_setaffinity"), "{stderr}");
    assert!(out.stdout.is_empty());
    assert_eq!(
        processes_with(&prefix),
        Vec::<u32>::new(),
        "chain processes left"
    );
}

#[test]
fn bad_chain_flags_are_clap_errors() {
    for args in [
        &["--chain", "--sched", "rr"][..],
        &["--chain", "--cpus", "0,1"],
        &["--duration", "3"],
    ] {
        let out = Command::new(EXE).args(args).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{args:?}");
    }
}
