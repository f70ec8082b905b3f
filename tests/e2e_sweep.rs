//! End-to-end: `aerograsp sweep` — a local sweep, and the same sweep emitted as shell lines,
//! run one by one and collected, give the same sweep.json entries; a --set typo is refused
//! before any run starts.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::live_processes_with_arg;
use serde_json::Value;

fn scratch(tag: &str) -> PathBuf {
    let d = std::env::temp_dir()
        .join("aerograsp-e2e")
        .join(format!("sweep-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("scratch dir");
    d
}

fn sweep(args: &[&str]) -> std::process::Output {
    Command::new(common::exe())
        .arg("sweep")
        .args(args)
        .output()
        .expect("spawn aerograsp sweep")
}

fn read_json(p: &Path) -> Value {
    serde_json::from_str(&std::fs::read_to_string(p).expect("file")).expect("JSON")
}

#[test]
fn a_local_sweep_equals_its_emitted_jobs_run_one_by_one_and_collected() {
    let base = scratch("emit");
    let local = base.join("local");
    let common_args = [
        "--experiment",
        "wind-grasp",
        "--seeds",
        "1-2",
        "--duration",
        "8",
        "--set",
        "sensors.mocap_rate_hz=100",
        "--quiet",
    ];
    let mut args: Vec<&str> = common_args.to_vec();
    let local_s = local.display().to_string();
    args.extend(["--jobs", "2", "--out", &local_s]);
    let o = sweep(&args);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "local sweep failed: {stderr}");
    let a = read_json(&local.join("sweep.json"));
    let runs = a["runs"].as_array().expect("runs");
    assert_eq!(runs.len(), 4, "two seeds, two arms each: {runs:?}");
    assert!(
        runs.iter().all(|r| r["ok"] == Value::Bool(true)),
        "{runs:?}"
    );
    assert_eq!(a["failed_runs"], 0);
    assert_eq!(runs[0]["set"]["sensors.mocap_rate_hz"], 100);
    for arm in ["af-off", "af-on"] {
        let rms = &a["stats"][arm]["along_wind.rms"];
        assert_eq!(rms["n"], 2, "{arm}: {rms}");
        let [lo, hi] = [
            rms["ci95"][0].as_f64().unwrap(),
            rms["ci95"][1].as_f64().unwrap(),
        ];
        let m = rms["mean"].as_f64().unwrap();
        assert!(lo <= m && m <= hi, "{arm}: {rms}");
        assert_eq!(a["stats"][arm]["grasp_succeeded"]["n"], 2, "{arm}");
    }
    let csv = std::fs::read_to_string(local.join("sweep.csv")).expect("sweep.csv");
    assert_eq!(csv.lines().count(), 5, "{csv}");
    assert!(csv.starts_with("seed,af,ok,"), "{csv}");
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("along-wind rms") && table.contains("af-on"),
        "{table}"
    );

    // The same sweep for a cluster: one line per run, each run on its own, then collected.
    let emitted = base.join("emitted");
    let jobs = base.join("jobs.sh");
    let (emitted_s, jobs_s) = (emitted.display().to_string(), jobs.display().to_string());
    let mut args: Vec<&str> = common_args.to_vec();
    args.extend(["--out", &emitted_s, "--emit-jobs", &jobs_s]);
    let o = sweep(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let lines: Vec<String> = std::fs::read_to_string(&jobs)
        .expect("jobs file")
        .lines()
        .map(str::to_string)
        .collect();
    assert_eq!(lines.len(), 2, "{lines:?}");
    assert!(
        !emitted.join("sweep.json").exists(),
        "emitting runs nothing"
    );
    for line in &lines {
        let st = Command::new("sh").arg("-c").arg(line).status().expect("sh");
        assert!(st.success(), "{line}");
    }
    let o = sweep(&["--collect", &emitted_s]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let b = read_json(&emitted.join("sweep.json"));
    assert_eq!(a["runs"], b["runs"], "local and emitted sweeps differ");
    assert_eq!(a["stats"], b["stats"]);

    for dir in [&local, &emitted] {
        let plan = read_json(&dir.join("sweep-plan.json"));
        let stem = plan["prefix_stem"]
            .as_str()
            .expect("prefix stem")
            .to_string();
        assert!(
            live_processes_with_arg(&stem).is_empty(),
            "{stem} left processes"
        );
    }
    let _ = std::fs::remove_dir_all(&base);
}

#[test]
fn a_set_typo_is_refused_with_its_field_before_any_run() {
    let base = scratch("typo");
    let out = base.join("s").display().to_string();
    let o = sweep(&[
        "--experiment",
        "wind-grasp",
        "--seeds",
        "1-50",
        "--set",
        "wind.fan.no_such_field=1",
        "--out",
        &out,
    ]);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("no_such_field"), "{stderr}");
    assert!(!base.join("s/runs/seed-1.log").exists(), "a run started");
    let _ = std::fs::remove_dir_all(&base);
}
