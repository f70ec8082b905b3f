//! Flights through MAVLink on UDP loopback: ensemble → mavlink-bridge → (pymavlink's relay) →
//! mavlink-sim → the plant, in real time. pymavlink, MAVLink's own Python implementation,
//! decodes every frame of both sides and attaches as a ground station
//! (tests/python/check_mavlink.py). Each test has its own prefix and UDP ports.

mod common;

use std::net::UdpSocket;
use std::path::PathBuf;
use std::process::{Child, Command, Stdio};

use common::{deploy, ensemble_file, exe, python, repo_root, Ensemble};

/// A UDP port free now (for mavlink-sim, which binds it a moment later).
fn free_port() -> u16 {
    let a = UdpSocket::bind("127.0.0.1:0").unwrap();
    a.local_addr().unwrap().port()
}

/// The real-time flights of this file one at a time: on 2 cores, three at once with their
/// relays would measure the machine, not the link.
static REALTIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn realtime() -> std::sync::MutexGuard<'static, ()> {
    REALTIME.lock().unwrap_or_else(|e| e.into_inner())
}

/// deploy/mavlink-loopback.toml with the bridge sending to `relay` and mavlink-sim on `sim`,
/// edited by `edit`.
fn loopback_file(e: &Ensemble, relay: u16, sim: u16, edit: impl Fn(String) -> String) -> PathBuf {
    let text = deploy("mavlink-loopback.toml")
        .replace(
            "url = \"udpout:127.0.0.1:14560\"",
            &format!("url = \"udpout:127.0.0.1:{relay}\""),
        )
        .replace(
            "url = \"udpin:127.0.0.1:14560\"",
            &format!("url = \"udpin:127.0.0.1:{sim}\""),
        );
    assert!(text.contains(&format!(":{relay}\"")) && text.contains(&format!(":{sim}\"")));
    ensemble_file(&e.run_dir.join("cfg"), "mavlink.toml", &edit(text))
}

/// pymavlink's relay between the bridge and mavlink-sim, on a port it chose (`.1`); killed
/// with the test if it fails.
struct Relay(Option<Child>, u16);

impl Relay {
    fn start(sim: u16, extra: &[&str]) -> Self {
        let mut child = Command::new(python())
            .arg(repo_root().join("tests/python/check_mavlink.py"))
            .args(["--listen", "0", "--to", &sim.to_string()])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("start the pymavlink relay");
        // Ready once it says so (its sockets are bound), with its port.
        use std::io::{BufRead, BufReader};
        let stderr = child.stderr.take().unwrap();
        let mut lines = BufReader::new(stderr).lines();
        let port = match lines.next() {
            Some(Ok(l)) if l.starts_with("relay ready ") => l["relay ready ".len()..]
                .trim()
                .parse()
                .expect("the relay's port"),
            other => panic!("the relay did not start: {other:?}"),
        };
        std::thread::spawn(move || for _ in lines {});
        Self(Some(child), port)
    }

    /// SIGTERM it, and its report and exit status.
    fn finish(mut self) -> (serde_json::Value, bool) {
        let child = self.0.take().unwrap();
        // SAFETY: a signal to our own child.
        unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
        let out = child.wait_with_output().expect("relay output");
        let report = serde_json::from_slice(&out.stdout).unwrap_or_else(|e| {
            panic!(
                "relay report: {e}: {}",
                String::from_utf8_lossy(&out.stdout)
            )
        });
        (report, out.status.success())
    }
}

impl Drop for Relay {
    fn drop(&mut self) {
        if let Some(c) = self.0.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

fn max_abs_error(summary: &serde_json::Value) -> f64 {
    summary["hover"]["position_error_m"]["max"]
        .as_f64()
        .expect("hover.position_error_m.max")
}

#[test]
fn a_hover_flies_through_mavlink_and_pymavlink_decodes_both_sides() {
    let _one = realtime();
    let e = Ensemble::new("mavlink-hover");
    let sim = free_port();
    let relay_proc = Relay::start(sim, &[]);
    let cfg = loopback_file(&e, relay_proc.1, sim, |t| t);
    let out = e.run(
        &e.up_args(Some(&cfg), "20", &[])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    let (report, relay_ok) = relay_proc.finish();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(
        relay_ok,
        "pymavlink's checks failed: {:#}",
        report["failures"]
    );
    let s = e.summary();
    // The hover through the bridge: within 5 cm over the last 10 s.
    let max = max_abs_error(&s);
    assert!(max < 0.05, "hover max |e| {max} m through MAVLink");
    assert_eq!(s["flight"]["outcome"], "nominal", "{:#}", s["flight"]);
    let bridge = &s["mavlink"]["bridge"][0];
    let autopilot = &s["mavlink"]["autopilot"];
    assert_eq!(bridge["link_losses"], 0, "{bridge:#}");
    assert_eq!(bridge["refused"], 0, "{bridge:#}");
    assert_eq!(bridge["frames"]["malformed"], 0);
    assert_eq!(autopilot["setpoints_refused"], 0, "{autopilot:#}");
    // What pymavlink counted is what each side says it sent (UDP on loopback loses nothing
    // unless a socket buffer overflows: allowed, 1 %).
    let counted = |side: &str, kind: &str| {
        report[side]["messages"][kind]["count"]
            .as_u64()
            .unwrap_or(0)
    };
    let sent_sp = bridge["setpoints_out"].as_u64().unwrap();
    assert!(sent_sp > 1500, "{sent_sp} setpoints in 20 s");
    let got_sp = counted("bridge_to_autopilot", "SET_ATTITUDE_TARGET");
    assert!(
        got_sp <= sent_sp && got_sp * 100 >= sent_sp * 99,
        "{got_sp} of {sent_sp}"
    );
    let imu = autopilot["imu_out"].as_u64().unwrap();
    let got_imu = counted("autopilot_to_bridge", "HIGHRES_IMU");
    assert!(
        got_imu <= imu && got_imu * 100 >= imu * 99,
        "{got_imu} of {imu}"
    );
    let relayed = bridge["imu_in"].as_u64().unwrap();
    assert!(
        relayed * 100 >= got_imu * 99,
        "bridge took {relayed} of {got_imu} IMU samples"
    );
    // The estimator took the bridge's restamped samples: it compared against the plant's truth.
    let est = s["estimation_error"]["position_rms_m"].as_f64().unwrap();
    assert!(est.is_finite() && est < 0.01, "estimation error {est}");
    common::assert_no_cycle_allocations(&s, 1000);
}

#[test]
fn without_the_autopilots_heartbeat_the_bridge_withholds_setpoints_and_the_fail_safe_lands() {
    let _one = realtime();
    let e = Ensemble::new("mavlink-watchdog");
    let sim = free_port();
    // Everything but the autopilot's HEARTBEAT still flows after 9 s: the IMU, the poses, the
    // estimate and the position loop carry on, and only the bridge's watchdog can stop the
    // setpoints.
    let relay_proc = Relay::start(
        sim,
        &["--drop-heartbeats-after", "9", "--expect-disarmed-at-end"],
    );
    let cfg = loopback_file(&e, relay_proc.1, sim, |t| t);
    let out = e.run(
        &e.up_args(Some(&cfg), "16", &[])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    let (report, relay_ok) = relay_proc.finish();
    assert!(
        relay_ok,
        "pymavlink's checks failed: {:#}",
        report["failures"]
    );
    // The flight ended in the fail-safe's landing: exit 3, as `up --help` says.
    assert_eq!(
        out.status.code(),
        Some(3),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = e.summary();
    let bridge = &s["mavlink"]["bridge"][0];
    assert_eq!(bridge["link_losses"], 1, "{bridge:#}");
    assert!(
        bridge["setpoints_withheld"].as_u64().unwrap() > 300,
        "{bridge:#}"
    );
    assert_eq!(bridge["link_up_at_end"], false);
    // The last setpoint went out within the link timeout (0.5 s) and a heartbeat period
    // (0.5 s) of the cut, as pymavlink saw it on the wire.
    let span = report["setpoints_span_s"]
        .as_array()
        .expect("setpoints seen");
    let last = span[1].as_f64().unwrap();
    assert!((8.9..10.2).contains(&last), "last setpoint at {last} s");
    assert_eq!(s["failsafe"]["phase"], "landed", "{:#}", s["failsafe"]);
    // Landed, the autopilot disarmed (as PX4 does): its rotors stopped, not idling.
    assert_eq!(s["mavlink"]["autopilot"]["armed_at_end"], false);
    assert!(
        report["heartbeats_dropped"].as_u64().unwrap() >= 10,
        "{}",
        report["heartbeats_dropped"]
    );
}

#[test]
fn a_vehicle_waits_on_the_ground_until_aerograsp_vehicle_arms_it_in_offboard() {
    let _one = realtime();
    let mut e = Ensemble::new("mavlink-arm");
    let (relay, sim) = (free_port(), free_port());
    let cfg = loopback_file(&e, relay, sim, |t| {
        t.replace("start_armed = true", "start_armed = false")
            .replace("start_mode = \"offboard\"", "start_mode = \"manual\"")
            .replace("takeoff_start_s = 1.0", "takeoff_start_s = 4.0")
            .replace("hover_window_s = 10.0", "hover_window_s = 4.0")
    });
    // No relay here: the bridge talks to mavlink-sim directly, the CLI as a ground station.
    let text = std::fs::read_to_string(&cfg).unwrap().replace(
        &format!("udpout:127.0.0.1:{relay}"),
        &format!("udpout:127.0.0.1:{sim}"),
    );
    std::fs::write(&cfg, text).unwrap();
    let args = e.up_args(Some(&cfg), "14", &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (_log, _rx) = common::spawn_until_ready(&mut e, &args, std::time::Duration::from_secs(20));
    std::thread::sleep(std::time::Duration::from_millis(1500));
    let vehicle = |action: &[&str]| {
        Command::new(exe())
            .args(["vehicle", "--url", &format!("udpout:127.0.0.1:{sim}")])
            .args(action)
            .output()
            .expect("aerograsp vehicle")
    };
    // An unknown mode is refused by clap; the two the sim knows are accepted.
    let bad = vehicle(&["mode", "acro"]);
    assert_eq!(bad.status.code(), Some(2));
    for action in [&["mode", "offboard"][..], &["arm"][..]] {
        let out = vehicle(action);
        assert!(
            out.status.success(),
            "vehicle {action:?}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        assert!(String::from_utf8_lossy(&out.stderr).contains("accepted"));
    }
    // In the air (take-off from mission time 4 s), a disarm would stop the rotors: refused
    // unless forced, as PX4 does.
    std::thread::sleep(std::time::Duration::from_millis(5000));
    let out = vehicle(&["disarm"]);
    assert_eq!(
        out.status.code(),
        Some(1),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stderr).contains("DENIED"));
    let status = e.child.as_mut().unwrap().wait().expect("wait");
    assert!(status.success(), "{status}");
    let s = e.summary();
    let autopilot = &s["mavlink"]["autopilot"];
    // Before the arm the bridge's setpoints were ignored, never flown.
    assert!(
        autopilot["setpoints_ignored"].as_u64().unwrap() > 50,
        "{autopilot:#}"
    );
    assert_eq!(autopilot["armed_at_end"], true);
    assert_eq!(autopilot["mode_at_end"], "offboard");
    assert_eq!(
        autopilot["commands_refused"], 1,
        "the disarm in the air: {autopilot:#}"
    );
    let max = max_abs_error(&s);
    assert!(max < 0.05, "hover max |e| {max} m after the arm");
}

/// A "vehicle" command to a port nobody answers fails, naming what it waited for.
#[test]
fn aerograsp_vehicle_reports_an_autopilot_that_does_not_answer() {
    let port = free_port();
    let out = Command::new(exe())
        .args([
            "vehicle",
            "--url",
            &format!("udpout:127.0.0.1:{port}"),
            "--timeout",
            "0.5",
            "arm",
        ])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no COMMAND_ACK from system 1"), "{err}");
    let out = Command::new(exe())
        .args(["vehicle", "--url", "serial:/dev/ttyACM0:57600", "arm"])
        .output()
        .unwrap();
    assert_eq!(
        out.status.code(),
        Some(2),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}
