//! End-to-end faults the watchdogs and the degradation rules handle, in real time on the
//! default ensemble (each run with its own prefix, one at a time): a hung (SIGSTOP) and a
//! NaN-emitting active attitude controller fail over to the standby and are killed; kill -9 of
//! wind-observer and of arm-ctl mid-flight leaves the run going, the process restarted and the
//! degradation in the summary.

mod common;

use std::sync::Mutex;
use std::time::{Duration, Instant};

use common::{active_pid, deploy, ensemble_file, spawn_until_ready, status, Ensemble};
use serde_json::Value;

/// These real-time runs share the machine's two cores: one at a time.
static REALTIME: Mutex<()> = Mutex::new(());

/// What a noisy shared 2-core machine honestly holds for the vehicle after a fault, m.
const MAX_DEVIATION_M: f64 = 0.05;

/// Wait for the supervisor to end; the rest of its stderr.
fn wait_for_exit(e: &mut Ensemble, rx: &std::sync::mpsc::Receiver<String>) -> Vec<String> {
    let deadline = Instant::now() + Duration::from_secs(90);
    loop {
        if e.child
            .as_mut()
            .unwrap()
            .try_wait()
            .expect("wait")
            .is_some()
        {
            std::thread::sleep(Duration::from_millis(200));
            return rx.try_iter().collect();
        }
        assert!(Instant::now() < deadline, "supervisor kept running");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// The one fail-over of the run: printed (the README's figures come from these lines) and
/// checked against the bound.
fn check_failover(s: &Value, what: &str, cause: &str) {
    let f = &s["failovers"][0];
    assert_eq!(s["failovers"].as_array().map(Vec::len), Some(1), "{s}");
    assert!(f["cause"].as_str().unwrap().contains(cause), "{f}");
    let dev = f["max_position_deviation_m"].as_f64().unwrap();
    println!(
        "{what}: detectable → flipped {:.3} ms, longest actuator gap {} ms, max deviation {:.2} mm; cause: {}",
        f["handover_ms"].as_f64().unwrap(),
        f["max_command_gap_ms"],
        dev * 1e3,
        f["cause"].as_str().unwrap()
    );
    // Within 3 attitude periods (6 ms) of being detectable, with room for this machine's own
    // wake-ups of the supervisor.
    assert!(f["handover_ms"].as_f64().unwrap() < 6.0, "{f}");
    assert!(dev < MAX_DEVIATION_M, "{f}");
}

#[test]
fn a_hung_active_attitude_controller_fails_over_and_is_killed() {
    let _rt = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut e = Ensemble::new("hwhang");
    let args = e.up_args(None, "16", &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (_, rx) = spawn_until_ready(&mut e, &args, Duration::from_secs(60));
    std::thread::sleep(Duration::from_secs(8));
    let victim = active_pid(&status(&e.prefix), "attitude");
    // SAFETY: SIGSTOP to a child of the ensemble we started (a hung loop).
    unsafe {
        libc::kill(victim as i32, libc::SIGSTOP);
    }
    std::thread::sleep(Duration::from_millis(500));
    let s = status(&e.prefix);
    assert_ne!(active_pid(&s, "attitude"), victim);
    assert!(
        !e.live_children().contains(&victim),
        "the hung process was killed"
    );
    let log = wait_for_exit(&mut e, &rx);
    let s = e.summary();
    check_failover(&s, "SIGSTOP of the active attitude-ctl", "hung");
    assert!(log.iter().any(|l| l.contains("watchdog:")), "{log:#?}");
    assert!(e.live_children().is_empty());
}

#[test]
fn a_nan_emitting_active_attitude_controller_fails_over_and_is_killed() {
    let _rt = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut e = Ensemble::new("hwnan");
    // The test hook: a variant that publishes NaN from 9 s (`fault`, never on a vehicle) in
    // control, the clean variant as the fixed standby.
    let text = deploy("default.toml")
        .replace(
            "variant = \"hinf\"\nstandby = true ",
            "variant = \"nan-at-9\"\nstandby = true\nstandby_variant = \"hinf\" ",
        )
        .replace(
            "# Variants a role can be swapped to",
            "[[variant]]\nrole = \"attitude\"\nname = \"nan-at-9\"\nfault = \"nan-output\"\nfault_at_s = 9.0\n\n# Variants a role can be swapped to",
        );
    assert!(text.contains("standby_variant = \"hinf\""));
    let cfg = ensemble_file(&e.run_dir.join("cfg"), "nan.toml", &text);
    let args = e.up_args(Some(&cfg), "14", &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (_, rx) = spawn_until_ready(&mut e, &args, Duration::from_secs(60));
    let log = wait_for_exit(&mut e, &rx);
    let s = e.summary();
    check_failover(&s, "NaN from the active attitude-ctl", "invalid outputs");
    let at = s["failovers"][0]["requested_s"].as_f64().unwrap();
    assert!((9.0..9.1).contains(&at), "detectable at {at} s");
    assert!(log.iter().any(|l| l.contains("watchdog:")), "{log:#?}");
    assert!(e.live_children().is_empty());
}

#[test]
fn kill_9_of_wind_observer_and_arm_ctl_mid_flight_degrades_and_restarts_them() {
    let _rt = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut e = Ensemble::new("hwdegrade");
    // The wind-grasp ensemble (it has arm-ctl) in calm air, with AF on in both loops.
    let text = deploy("wind-grasp.toml").replacen("model = \"fan\"", "model = \"none\"", 1);
    let cfg = ensemble_file(&e.run_dir.join("cfg"), "calm-grasp.toml", &text);
    let args = e.up_args(
        Some(&cfg),
        "18",
        &["--kill-at", "9:wind-observer", "--kill-at", "11:arm-ctl"],
    );
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (_, rx) = spawn_until_ready(&mut e, &args, Duration::from_secs(60));
    let log = wait_for_exit(&mut e, &rx);
    let s = e.summary();
    // The run went on to its end.
    assert!(s["sim_seconds"].as_f64().unwrap() > 17.0, "{s}");
    let names: Vec<&str> = s["degradations"]
        .as_array()
        .unwrap()
        .iter()
        .map(|d| d["process"].as_str().unwrap())
        .collect();
    assert_eq!(
        names,
        ["wind-observer", "arm-ctl"],
        "{:#?}",
        s["degradations"]
    );
    for name in ["wind-observer", "arm-ctl"] {
        let gens = s["processes"][name]["generations"].as_array().unwrap();
        assert!(gens.len() >= 2, "{name} restarted: {gens:?}");
        assert!(
            log.iter().any(|l| l.contains(&format!("restarted {name}"))),
            "{log:#?}"
        );
    }
    let max = s["hover"]["position_error_m"]["max"].as_f64().unwrap();
    println!(
        "kill -9 of wind-observer (9 s) and arm-ctl (11 s): hover max error {:.2} mm",
        max * 1e3
    );
    assert!(max < MAX_DEVIATION_M, "{}", s["hover"]);
    assert!(e.live_children().is_empty());
}
