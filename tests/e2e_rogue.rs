//! End-to-end: a foreign process on a flying ensemble's bus (`aerograsp-rogue`) sends every
//! forgery it can through the iceoryx2 API — rotor commands of zero speed and NaN under the
//! header of the attitude controller in control, IMU samples from the future under the
//! plant's, replayed rotor commands, the supervisor's STOP, a table retiring the controller,
//! heartbeats with runaway misses, a control-request flood — and the vehicle flies on: nothing
//! stops, nothing fails over, the hover stays within 5 cm, and every forgery is refused and
//! counted as a foreign publisher where it arrived.

mod common;

use std::os::unix::process::CommandExt;
use std::process::Command;
use std::sync::Mutex;
use std::time::Duration;

use common::{spawn_until_ready, wait_for_line, Ensemble};

const ROGUE: &str = env!("CARGO_BIN_EXE_aerograsp-rogue");

/// One real-time ensemble at a time: both share this machine's two cores.
static SERIAL: Mutex<()> = Mutex::new(());

fn foreign(s: &serde_json::Value, process: &str) -> u64 {
    s["processes"][process]["rejects"]["foreign_publisher"]
        .as_u64()
        .unwrap_or_else(|| panic!("{process}: no foreign_publisher count in {s:#}"))
}

#[test]
fn every_forgery_of_a_foreign_process_is_refused_and_the_vehicle_flies_on() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut e = Ensemble::new("rogue");
    // The census would kill the rogue within a fraction of a second (the next test): here every
    // forgery path is to be exercised, so it is left running.
    let cfg = common::ensemble_file(
        &e.run_dir,
        "no-evict.toml",
        &format!(
            "{}\n[supervisor]\nevict_foreign = false\n",
            common::deploy("default.toml")
        ),
    );
    let args = e.up_args(Some(&cfg), "14", &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (mut log, rx) = spawn_until_ready(&mut e, &args, Duration::from_secs(60));
    std::thread::sleep(Duration::from_millis(1500));
    // 8 attacks of 1 s each, 500 samples (or requests) per second.
    let out = Command::new(ROGUE)
        .args(["--prefix", &e.prefix, "--run-dir"])
        .arg(&e.run_dir)
        .args(["--attack", "all", "--seconds", "1", "--rate-hz", "500"])
        .output()
        .expect("run aerograsp-rogue");
    let report = String::from_utf8_lossy(&out.stdout).into_owned();
    assert!(
        out.status.success(),
        "rogue failed: {}\n{report}",
        String::from_utf8_lossy(&out.stderr)
    );
    let attacks: Vec<serde_json::Value> = report
        .lines()
        .map(|l| serde_json::from_str(l).expect("one JSON object per attack"))
        .collect();
    assert_eq!(attacks.len(), 8, "{report}");
    for a in &attacks {
        if a["attack"] != "flood" {
            assert!(a["sent"].as_u64().unwrap_or(0) > 100, "{a}");
        }
    }
    assert_clean_exit(&mut e, &mut log, &rx);
    let s = e.summary();
    // Nothing stopped early, nothing was replaced.
    assert!(
        s["failovers"].as_array().is_some_and(|f| f.is_empty()),
        "a forgery caused a fail-over: {:#}",
        s["failovers"]
    );
    assert!(
        s["degradations"].as_array().is_some_and(|d| d.is_empty()),
        "{:#}",
        s["degradations"]
    );
    assert_eq!(s["failsafe"]["landed_s"], serde_json::Value::Null);
    for (name, p) in s["processes"].as_object().expect("processes") {
        assert_eq!(p["restarts"], 0, "{name} restarted");
    }
    let plant_cycles = s["processes"]["plant-sim"]["cycles"].as_f64().unwrap();
    assert!(
        plant_cycles >= 0.8 * 14_000.0,
        "plant stopped early: {plant_cycles}"
    );
    let hover_max = s["hover"]["position_error_m"]["max"].as_f64().unwrap();
    assert!(hover_max < 0.05, "hover max error {hover_max} m");
    assert_ne!(s["flight"]["outcome"], "lost_control");
    // Each forgery refused where it arrived: rotor commands at the plant, IMU at the
    // estimator, STOP and table at every process, heartbeats at the supervisor.
    assert!(
        foreign(&s, "plant-sim") > 1000,
        "{:#}",
        s["processes"]["plant-sim"]
    );
    assert!(foreign(&s, "state-estimator") > 100);
    for name in ["attitude-ctl", "position-ctl", "wind-observer"] {
        assert!(
            foreign(&s, name) > 100,
            "{name}: {:#}",
            s["processes"][name]
        );
    }
    assert!(
        s["supervisor"]["rejects"]["foreign_publisher"]
            .as_u64()
            .unwrap_or(0)
            > 100,
        "{:#}",
        s["supervisor"]
    );
    assert!(e.live_children().is_empty());
}

/// Wait for the supervisor and require exit 0, with its log on failure.
fn assert_clean_exit(
    e: &mut Ensemble,
    log: &mut Vec<String>,
    rx: &std::sync::mpsc::Receiver<String>,
) {
    let exit = e
        .child
        .as_mut()
        .expect("started")
        .wait()
        .expect("supervisor exit");
    log.extend(rx.try_iter());
    assert_eq!(exit.code(), Some(0), "exit; log: {log:#?}");
}

/// A foreign process that takes every publisher port of the rotor commands and the vehicle
/// state is found by the supervisor's census and killed, its ports freed, so a controller
/// restarted afterwards still starts.
#[test]
fn a_foreign_process_holding_ports_is_killed_and_a_restart_still_starts() {
    use std::os::unix::process::ExitStatusExt;
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut e = Ensemble::new("hoard");
    let args = e.up_args(None, "12", &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (mut log, rx) = spawn_until_ready(&mut e, &args, Duration::from_secs(60));
    std::thread::sleep(Duration::from_millis(1000));
    let started = std::time::Instant::now();
    let out = Command::new(ROGUE)
        .args(["--prefix", &e.prefix, "--run-dir"])
        .arg(&e.run_dir)
        .args(["--attack", "ports", "--seconds", "8"])
        .output()
        .expect("run aerograsp-rogue");
    let held = started.elapsed();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.signal(),
        Some(libc::SIGKILL),
        "{:?}: {err}",
        out.status
    );
    // The census lists every 200 ms; 4 s is what a loaded 2-core machine can honestly hold.
    assert!(held < Duration::from_secs(4), "killed after {held:?}");
    let said = wait_for_line(&mut log, &rx, Duration::from_secs(5), |l| {
        l.contains("not of the ensemble")
    });
    assert!(said, "the supervisor said nothing of it: {log:#?}");
    // Its ports are free again: a standby restarted now gets a rotor_command publisher.
    let s = common::status(&e.prefix);
    let standby = s["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["role"] == "attitude" && p["active"] == false && p["ready"] == true)
        .and_then(|p| p["pid"].as_u64())
        .expect("a ready attitude standby") as i32;
    // SAFETY: kill(2) of this ensemble's own standby.
    unsafe {
        libc::kill(standby, libc::SIGKILL);
    }
    let back = wait_for_line(&mut log, &rx, Duration::from_secs(5), |l| {
        l.contains("attitude-ctl") && l.contains("ready and listed again")
    });
    assert!(back, "the restarted standby never came back: {log:#?}");
    assert_clean_exit(&mut e, &mut log, &rx);
    let summary = e.summary();
    let intruders = summary["supervisor"]["intruders"]
        .as_array()
        .expect("intruders");
    assert_eq!(intruders.len(), 1, "{intruders:#?}");
    assert_eq!(intruders[0]["killed"], true);
    assert!(intruders[0]["command"]
        .as_str()
        .unwrap()
        .contains("--attack ports"));
    // The services it held when the census saw it: the census may catch it before it opened
    // all of them (seen once in CI: only `rotor_command.wake`, killed at 1.1 s), which is the
    // eviction working early, not a miss.
    let rotor_command = format!("{}/rotor_command", e.prefix);
    assert!(
        intruders[0]["services"]
            .as_array()
            .unwrap()
            .iter()
            .any(|s| s.as_str().unwrap().starts_with(&rotor_command)),
        "{intruders:#?}"
    );
    assert!(
        summary["hover"]["position_error_m"]["max"]
            .as_f64()
            .unwrap()
            < 0.05,
        "{}",
        summary["hover"]
    );
}

/// The variable that points a process at another base of iceoryx2 roots (the bus's
/// `root::ROOT_ENV`).
const ROOT_ENV: &str = "AEROGRASP_IOX2_ROOT";

/// The ensemble's iceoryx2 root and its files in /dev/shm, as `aerograsp resources` reports them.
fn ensemble_files(prefix: &str) -> (std::path::PathBuf, Vec<String>) {
    let out = Command::new(common::exe())
        .args(["resources", "--prefix", prefix, "--json"])
        .output()
        .expect("resources");
    assert!(out.status.success(), "{out:?}");
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("json");
    let root = v["root"].as_str().expect("a root while it runs").into();
    let shm = v["shm"]
        .as_array()
        .expect("shm")
        .iter()
        .map(|f| f.as_str().expect("name").to_string())
        .collect();
    (root, shm)
}

/// The uid the other-user test runs as: `nobody`.
const NOBODY: u32 = 65534;

/// A process of another user cannot reach the ensemble at all: its iceoryx2 root is 0700 and
/// every file it has in /dev/shm 0600 (iceoryx2's global segment included, narrowed from 0666),
/// so `nobody` can neither list the root nor open a segment; the rogue (run as `nobody`, from a
/// copy it may execute, pointed at this user's roots) cannot even create its node, `status`
/// cannot send a request, and the run is untouched. Needs root to switch uid; as another user
/// it says so and checks nothing.
#[test]
fn a_process_of_another_user_cannot_open_a_service_or_send_a_request() {
    if unsafe { libc::geteuid() } != 0 {
        eprintln!("skipped: switching to another uid needs root (CI runs as root)");
        return;
    }
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut e = Ensemble::new("otheruid");
    let args = e.up_args(None, "6", &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (mut log, rx) = spawn_until_ready(&mut e, &args, Duration::from_secs(60));
    // Copies `nobody` can execute (the build tree may sit in a directory it cannot enter).
    let dir = e.run_dir.join("other-uid");
    std::fs::create_dir_all(&dir).expect("dir");
    let copy = |from: &str, name: &str| {
        let to = dir.join(name);
        std::fs::copy(from, &to).expect("copy binary");
        to
    };
    let rogue = copy(ROGUE, "aerograsp-rogue");
    let cli = copy(common::exe(), "aerograsp");
    use std::os::unix::fs::PermissionsExt;
    for p in [&dir, &e.run_dir] {
        std::fs::set_permissions(p, std::fs::Permissions::from_mode(0o755)).expect("chmod");
    }
    // The copy runs for nobody: proof that a refusal below is the bus's, not exec's.
    let version = Command::new(&cli)
        .arg("--version")
        .uid(NOBODY)
        .gid(NOBODY)
        .output()
        .expect("run the copy as nobody");
    assert!(
        version.status.success(),
        "nobody cannot run the copy: {version:?}"
    );

    // The ensemble's own files: a 0700 root, and nothing in /dev/shm others may open.
    let (root, shm) = ensemble_files(&e.prefix);
    let mode =
        |p: &std::path::Path| std::fs::metadata(p).expect("stat").permissions().mode() & 0o777;
    assert_eq!(mode(&root), 0o700, "{}", root.display());
    let base = root.parent().expect("base").to_path_buf();
    assert_eq!(mode(&base), 0o700, "{}", base.display());
    assert!(
        shm.iter().any(|f| f.ends_with(".global_mgmt")),
        "no global segment of its own: {shm:?}"
    );
    for f in &shm {
        let path = std::path::Path::new("/dev/shm").join(f);
        assert_eq!(mode(&path) & 0o077, 0, "{f}: mode {:o}", mode(&path));
    }
    let as_nobody = |program: &str, args: &[&str]| {
        Command::new(program)
            .args(args)
            .uid(NOBODY)
            .gid(NOBODY)
            .output()
            .expect("run as nobody")
    };
    let listed = as_nobody("ls", &[root.to_str().expect("utf-8")]);
    assert!(
        !listed.status.success(),
        "nobody listed the root: {listed:?}"
    );
    let segment = format!("/dev/shm/{}", shm[0]);
    let opened = as_nobody("cat", &[&segment]);
    assert!(!opened.status.success(), "nobody opened {segment}");
    assert!(
        String::from_utf8_lossy(&opened.stderr).contains("Permission denied"),
        "{opened:?}"
    );

    let attack = Command::new(&rogue)
        .env(ROOT_ENV, &base)
        .args(["--prefix", &e.prefix, "--run-dir"])
        .arg(&e.run_dir)
        .args(["--attack", "stop", "--seconds", "1"])
        .uid(NOBODY)
        .gid(NOBODY)
        .output()
        .expect("run the rogue as nobody");
    let err = String::from_utf8_lossy(&attack.stderr);
    assert!(
        !attack.status.success(),
        "the rogue reached the bus as nobody: {err}"
    );
    assert!(
        attack.stdout.is_empty(),
        "it sent something: {:?}",
        attack.stdout
    );
    let status = Command::new(&cli)
        .env(ROOT_ENV, &base)
        .args(["status", "--prefix", &e.prefix, "--run-dir"])
        .arg(&e.run_dir)
        .uid(NOBODY)
        .gid(NOBODY)
        .output()
        .expect("run status as nobody");
    assert!(
        !status.status.success(),
        "status answered nobody: {}",
        String::from_utf8_lossy(&status.stdout)
    );
    assert_clean_exit(&mut e, &mut log, &rx);
    let s = e.summary();
    assert!(s["processes"]["plant-sim"]["cycles"].as_f64().unwrap() >= 0.8 * 6000.0);
    for (name, p) in s["processes"].as_object().expect("processes") {
        assert_eq!(
            p["rejects"]["foreign_publisher"], 0,
            "{name}: something arrived"
        );
    }
}
