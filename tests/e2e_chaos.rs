//! `aerograsp chaos` end to end: a lockstep campaign that deals every process fault class
//! once (kill -9, hang, SIGTERM of each process and the standby) and is the same campaign
//! twice; a real-time one of hangs and SIGTERMs, the supervisor's included. Each campaign has
//! its own prefix and output directory; what a failed one leaves is removed on drop.

mod common;

use std::path::PathBuf;
use std::process::Command;
use std::sync::Mutex;

use common::{exe, live_processes_with_arg, unique_prefix};
use serde_json::Value;

/// One campaign at a time: a lockstep campaign takes both cores, and a real-time one beside it
/// would measure the load (a restart slowed past the fail-safe's hold), not the ensemble.
static ONE_AT_A_TIME: Mutex<()> = Mutex::new(());

struct Campaign {
    prefix: String,
    out: PathBuf,
}

impl Campaign {
    fn new(tag: &str) -> Self {
        let prefix = unique_prefix(tag);
        let out = std::env::temp_dir().join("aerograsp-e2e").join(&prefix);
        let _ = std::fs::remove_dir_all(&out);
        Self { prefix, out }
    }

    /// Run `aerograsp chaos` with `args`; its exit code and chaos.json.
    fn run(&self, args: &[&str]) -> (i32, Value) {
        let out = Command::new(exe())
            .arg("chaos")
            .args(["--prefix", &self.prefix, "--out"])
            .arg(&self.out)
            .args(args)
            .output()
            .expect("spawn aerograsp chaos");
        let log = String::from_utf8_lossy(&out.stderr).to_string();
        println!("{log}");
        let text = std::fs::read_to_string(self.out.join("chaos.json"))
            .unwrap_or_else(|e| panic!("chaos.json: {e}; stderr: {log}"));
        (
            out.status.code().unwrap_or(-1),
            serde_json::from_str(&text).expect("chaos.json is JSON"),
        )
    }
}

impl Drop for Campaign {
    fn drop(&mut self) {
        for k in 0..32 {
            let p = format!("{}-{k}", self.prefix);
            for pid in live_processes_with_arg(&p) {
                // SAFETY: kill(2) on a process of our own campaign.
                unsafe {
                    libc::kill(pid as i32, libc::SIGKILL);
                }
            }
            let _ = Command::new(exe())
                .args(["resources", "--prefix", &p, "--clean"])
                .output();
        }
        let _ = std::fs::remove_dir_all(&self.out);
    }
}

/// Every fault has the contract's keys; every injected one survived; nothing leaked.
fn check_campaign(v: &Value, injected: usize) {
    for f in v["faults"].as_array().unwrap() {
        for key in [
            "kind",
            "target",
            "at_s",
            "detected_ms",
            "recovered_ms",
            "max_position_deviation_m",
            "missed_actuator_cycles",
            "outcome",
        ] {
            assert!(f.get(key).is_some(), "{key} missing in {f}");
        }
        let ok = ["survived", "ended_clean"].contains(&f["outcome"].as_str().unwrap());
        assert!(ok, "{f:#}");
    }
    let t = &v["totals"];
    assert_eq!(t["injected"], injected, "{t}");
    assert_eq!(t["survived"], injected, "{t}");
    assert_eq!(t["lost_control"], 0, "{t}");
    // Counted per ensemble (its files in /dev/shm carry its prefix), so exact beside other tests.
    for k in ["nodes", "services", "processes", "shm", "root"] {
        assert_eq!(t["leaks"][k], 0, "{t}");
    }
}

/// What is identical between two lockstep campaigns of one seed: each fault, when it was
/// detected and recovered (sim time), the largest deviation, the missed actuator cycles and
/// its outcome (before a restart's join tick went out with the exit, a hung estimator's
/// restart joined 100–600 sim ms late, wall-time dependent: 31, 81 or 671 missed cycles).
fn sim_figures(v: &Value) -> Vec<Value> {
    v["faults"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| {
            serde_json::json!([
                f["kind"],
                f["target"],
                f["at_s"],
                f["detected_ms"],
                f["recovered_ms"],
                f["max_position_deviation_m"],
                f["missed_actuator_cycles"],
                f["outcome"],
            ])
        })
        .collect()
}

#[test]
fn a_lockstep_campaign_survives_every_process_fault_class_and_is_reproducible() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let a = Campaign::new("chaos-ls-a");
    let b = Campaign::new("chaos-ls-b");
    // 18 faults: one deck of the lockstep classes (3 kinds x 5 processes and the standby).
    let args = ["--mode", "lockstep", "--faults", "18", "--seed", "4"];
    let (code, va) = a.run(&args);
    check_campaign(&va, 18);
    assert_eq!(code, 0);
    let mut classes: Vec<String> = va["faults"]
        .as_array()
        .unwrap()
        .iter()
        .map(|f| format!("{} {}", f["kind"], f["target"]))
        .collect();
    classes.sort();
    classes.dedup();
    assert_eq!(classes.len(), 18, "{classes:#?}");
    let plant: Vec<&Value> = va["faults"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|f| f["target"] == "plant-sim" && f["kind"] != "hang")
        .collect();
    assert!(
        plant.iter().all(|f| f["outcome"] == "ended_clean"),
        "{plant:?}"
    );
    let (_, vb) = b.run(&args);
    assert_eq!(sim_figures(&va), sim_figures(&vb));
}

#[test]
fn a_real_time_campaign_of_hangs_and_sigterms_survives_them_supervisor_included() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let c = Campaign::new("chaos-rt");
    let args = [
        "--mode",
        "realtime",
        "--faults",
        "8",
        "--seed",
        "2",
        "--kind",
        "hang",
        "--kind",
        "sigterm",
        "--target",
        "supervisor",
        "--target",
        "position-ctl",
        "--target",
        "state-estimator",
        "--target",
        "plant-sim",
    ];
    let (code, v) = c.run(&args);
    check_campaign(&v, 8);
    assert_eq!(code, 0);
    // A SIGTERM of position-ctl (exit 0) is a failure like any other: restarted.
    let term = v["faults"]
        .as_array()
        .unwrap()
        .iter()
        .find(|f| f["kind"] == "sigterm" && f["target"] == "position-ctl")
        .expect("drawn");
    assert!(term["recovered_ms"].as_f64().is_some(), "{term}");
}

#[test]
fn a_state_estimator_standby_takes_over_with_the_vehicle_within_5_cm() {
    let _one = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    use common::{deploy, ensemble_file, Ensemble};
    let e = Ensemble::new("est-standby");
    let plain = "name = \"state-estimator\"\nservice = \"state-estimator\"\n";
    let text = deploy("default.toml").replace(
        plain,
        &format!(
            "{plain}standby = true                         # a hot standby runs the same filter\n"
        ),
    );
    assert!(text
        .contains("standby = true                         # a hot standby runs the same filter"));
    let cfg = ensemble_file(&e.run_dir.join("cfg"), "estimator-standby.toml", &text);
    let args = e.up_args(
        Some(&cfg),
        "16",
        &["--mode", "lockstep", "--kill-at", "9:state-estimator"],
    );
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = e.run(&args);
    let log = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(0), "{log}");
    let s = e.summary();
    let f = &s["failovers"][0];
    assert_eq!(s["failovers"].as_array().map(Vec::len), Some(1), "{s}");
    assert_eq!(f["process"], "state-estimator", "{f}");
    let dev = f["max_position_deviation_m"].as_f64().unwrap();
    println!(
        "kill -9 of the state-estimator with a standby (lockstep): handover {} ms, missed {}, max deviation {:.2} mm",
        f["handover_ms"], f["missed_actuator_cycles"], dev * 1e3
    );
    assert!(dev < 0.05, "{f}");
    assert_eq!(f["missed_actuator_cycles"], 0, "{f}");
    assert!(
        log.contains("state-estimator generation 3 is ready and listed again (standby)"),
        "{log}"
    );
    assert!(e.live_children().is_empty());
}
