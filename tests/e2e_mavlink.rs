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

/// Fly `cfg` for `secs` through `relay`: the run must succeed and pymavlink's checks pass;
/// the relay's report and the summary.
fn fly_through(
    e: &Ensemble,
    relay: Relay,
    cfg: &std::path::Path,
    secs: &str,
) -> (serde_json::Value, serde_json::Value) {
    let out = e.run(
        &e.up_args(Some(cfg), secs, &[])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    let (report, relay_ok) = relay.finish();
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
    (report, e.summary())
}

#[test]
fn a_hover_flies_through_mavlink_and_pymavlink_decodes_both_sides() {
    let _one = realtime();
    let e = Ensemble::new("mavlink-hover");
    let sim = free_port();
    let relay_proc = Relay::start(sim, &[]);
    let cfg = loopback_file(&e, relay_proc.1, sim, |t| t);
    let (report, s) = fly_through(&e, relay_proc, &cfg, "20");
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

/// The file without its `[[process]]` named `name` (the block up to the next section).
fn without_process(text: &str, name: &str) -> String {
    let at = text
        .find(&format!("name = \"{name}\""))
        .unwrap_or_else(|| panic!("no process {name}"));
    let start = text[..at].rfind("[[process]]").unwrap();
    let end = text[at..].find("\n[").map_or(text.len(), |i| at + i + 1);
    format!("{}{}", &text[..start], &text[end..])
}

#[test]
fn body_rate_setpoints_fly_on_the_autopilots_own_estimate_without_a_state_estimator() {
    let _one = realtime();
    let e = Ensemble::new("mavlink-rates");
    let sim = free_port();
    let relay_proc = Relay::start(
        sim,
        &["--setpoint-kind", "body_rate", "--estimate-hz", "100"],
    );
    let cfg = loopback_file(&e, relay_proc.1, sim, |t| {
        let t = t
            .replace("setpoint = \"attitude\"", "setpoint = \"body_rate\"")
            .replace("use_autopilot_ekf = false", "use_autopilot_ekf = true")
            .replace("estimate_rate_hz = 50.0", "estimate_rate_hz = 100.0");
        assert!(t.contains("body_rate\"") && t.contains("use_autopilot_ekf = true"));
        without_process(&t, "state-estimator")
    });
    let (_, s) = fly_through(&e, relay_proc, &cfg, "16");
    assert_eq!(s["flight"]["outcome"], "nominal", "{:#}", s["flight"]);
    let max = max_abs_error(&s);
    assert!(max < 0.05, "hover max |e| {max} m on body rates");
    let bridge = &s["mavlink"]["bridge"][0];
    let autopilot = &s["mavlink"]["autopilot"];
    assert_eq!(bridge["setpoint"], "body_rate");
    assert_eq!(bridge["use_autopilot_ekf"], true);
    // Every estimate taken was published (100 Hz for about 15 s), none without its position.
    let states = bridge["states_out"].as_u64().unwrap();
    assert!(states > 1300, "{bridge:#}");
    assert_eq!(bridge["refused"], 0, "{bridge:#}");
    assert_eq!(bridge["states_without_position"], 0, "{bridge:#}");
    // The autopilot flew rate setpoints, but for the attitudes the bridge sent when its state
    // was stale (a loaded machine's late cycle: at most 1 %).
    let rates = autopilot["rate_setpoints_in"].as_u64().unwrap();
    assert!(rates > 1200, "{autopilot:#}");
    let fallback = bridge["setpoints_attitude_fallback"].as_u64().unwrap();
    assert!(fallback * 100 <= rates, "{bridge:#}");
    let attitudes = autopilot["setpoints_in"].as_u64().unwrap() - rates;
    assert!(
        attitudes <= fallback,
        "{attitudes} attitude setpoints, {fallback} sent"
    );
    assert_eq!(autopilot["setpoints_refused"], 0, "{autopilot:#}");
    // No estimator ran: the bridge's vehicle_state was the only one.
    let processes = s["processes"].as_object().expect("processes");
    assert!(processes.contains_key("mavlink-bridge"), "{processes:?}");
    assert!(!processes.contains_key("state-estimator"), "{processes:?}");
    common::assert_no_cycle_allocations(&s, 1000);
}

/// The paper's experiment through MAVLink (deploy/mavlink-wind-grasp.toml): the switched
/// fan's gusts, the arm reaching for the target, the position loop's AF, the autopilot flying
/// the attitude.
#[test]
fn the_wind_grasp_flight_holds_its_hover_through_mavlink() {
    let _one = realtime();
    let e = Ensemble::new("mavlink-wind");
    let sim = free_port();
    let text = deploy("mavlink-wind-grasp.toml")
        .replace(
            "url = \"udpout:127.0.0.1:14560\"",
            &format!("url = \"udpout:127.0.0.1:{sim}\""),
        )
        .replace(
            "url = \"udpin:127.0.0.1:14560\"",
            &format!("url = \"udpin:127.0.0.1:{sim}\""),
        )
        // 30 s: two fan cycles after the take-off, the grasp from 20 s; the window after the
        // take-off.
        .replace("hover_window_s = 40.0", "hover_window_s = 22.0")
        // The plant's trace, for the grasp's outcome.
        .replace(
            "grasp_start_s = 20.0",
            "record_trace = true\ngrasp_start_s = 20.0",
        );
    assert_eq!(text.matches(&format!(":{sim}\"")).count(), 2);
    assert!(text.contains("hover_window_s = 22.0") && text.contains("record_trace = true"));
    let cfg = ensemble_file(&e.run_dir.join("cfg"), "mavlink-wind.toml", &text);
    let out = e.run(
        &e.up_args(Some(&cfg), "30", &[])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = e.summary();
    // In the gusts, through the bridge: within 5 cm of the hover point, never in the
    // fail-safe's descent.
    let max = max_abs_error(&s);
    assert!(
        max < 0.05,
        "wind-grasp hover max |e| {max} m through MAVLink"
    );
    assert_ne!(s["flight"]["outcome"], "failed", "{:#}", s["flight"]);
    assert_eq!(s["failsafe"]["descent_started_s"], serde_json::Value::Null);
    let bridge = &s["mavlink"]["bridge"][0];
    assert_eq!(bridge["link_losses"], 0, "{bridge:#}");
    // About 2900 (100 Hz for 30 s, less the start): a loaded machine's late cycles allowed for.
    assert!(
        bridge["setpoints_out"].as_u64().unwrap() > 2000,
        "{bridge:#}"
    );
    // The fan blew: the along-wind error is the paper's kind, not zero.
    let along = s["hover"]["position_error_m"]["mean_abs"][0]
        .as_f64()
        .unwrap();
    assert!(along > 1e-4, "along-wind mean |e| {along} m: no wind?");
    // The arm caught the target (the plant's own flag, in its trace): measured at 24.7 s.
    let trace = std::fs::read_to_string(e.run_dir.join("trace.jsonl")).expect("trace.jsonl");
    let caught = trace
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|r| r["held"] == true)
        .and_then(|r| r["t_s"].as_f64());
    eprintln!(
        "wind-grasp through MAVLink: hover max {:.1} mm, along-wind mean |e| {:.1} mm, caught at {caught:?} s",
        max * 1e3,
        along * 1e3
    );
    assert!(caught.is_some(), "the target was never held");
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
    // A serial line that is not there: refused as a bad argument, naming it.
    let out = Command::new(exe())
        .args([
            "vehicle",
            "--url",
            "serial:/dev/aerograsp-no-such-tty:57600",
            "arm",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("cannot open the serial line") && err.contains("aerograsp-no-such-tty"),
        "{err}"
    );
}

/// The loopback rig over a serial line instead of UDP: the bridge and mavlink-sim on the two
/// ends of a null modem (two pty pairs and a relay, like `socat pty pty`), each opening its tty
/// as it would a flight controller's port (`serial:PATH:921600`, raw 8N1). A pty has no baud
/// limit, so this checks the framing of a byte stream, not the line's capacity: the bytes/s
/// each way are printed to compare with a real 921600 baud line's ~92 kB/s.
#[test]
fn a_hover_flies_over_a_serial_line_between_the_bridge_and_mavlink_sim() {
    let _one = realtime();
    let e = Ensemble::new("mavlink-serial");
    let modem = common::pty::NullModem::start();
    let (bridge_tty, sim_tty) = (modem.a.path.clone(), modem.b.path.clone());
    let text = deploy("mavlink-loopback.toml")
        .replace(
            "url = \"udpout:127.0.0.1:14560\"",
            &format!("url = \"serial:{bridge_tty}:921600\""),
        )
        .replace(
            "url = \"udpin:127.0.0.1:14560\"",
            &format!("url = \"serial:{sim_tty}:921600\""),
        )
        // 12 s: the hover window after the take-off (1 s + 5 s).
        .replace("hover_window_s = 10.0", "hover_window_s = 5.0");
    assert!(
        text.contains(&format!("serial:{bridge_tty}:"))
            && text.contains(&format!("serial:{sim_tty}:"))
    );
    let cfg = ensemble_file(&e.run_dir.join("cfg"), "mavlink.toml", &text);
    let out = e.run(
        &e.up_args(Some(&cfg), "12", &[])
            .iter()
            .map(String::as_str)
            .collect::<Vec<_>>(),
    );
    let (to_sim, to_bridge) = modem.stop();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = e.summary();
    let max = max_abs_error(&s);
    let rms = s["hover"]["position_error_m"]["rms"].as_f64().unwrap();
    let bridge = &s["mavlink"]["bridge"][0];
    let autopilot = &s["mavlink"]["autopilot"];
    let line = 921_600.0 / 10.0; // 8N1: 10 bits a byte
    eprintln!(
        "serial hover: position error rms {:.2} mm, max {:.2} mm; bridge frames {}, \
         mavlink-sim frames {}",
        rms * 1e3,
        max * 1e3,
        bridge["frames"],
        autopilot["frames"]
    );
    for (what, f) in [
        ("mavlink-sim → bridge", to_bridge),
        ("bridge → mavlink-sim", to_sim),
    ] {
        eprintln!(
            "serial line {what}: {} bytes in {:.1} s = {:.0} B/s ({:.0} % of a 921600 baud \
             line's {line:.0} B/s), {} dropped",
            f.bytes,
            f.span_s,
            f.bytes_per_s(),
            100.0 * f.bytes_per_s() / line,
            f.dropped
        );
    }
    assert!(max < 0.05, "hover max |e| {max} m over a serial line");
    assert_eq!(s["flight"]["outcome"], "nominal", "{:#}", s["flight"]);
    assert_eq!(bridge["url"], format!("serial:{bridge_tty}:921600"));
    assert_eq!(bridge["link_losses"], 0, "{bridge:#}");
    assert_eq!(bridge["refused"], 0, "{bridge:#}");
    assert_eq!(autopilot["setpoints_refused"], 0, "{autopilot:#}");
    // Every frame whole: a byte stream cut into frames loses none and mis-frames none (what
    // precedes the first good frame, a line joined mid-frame, is not counted).
    for side in [&bridge["frames"], &autopilot["frames"]] {
        assert!(side["malformed"].as_u64().unwrap() <= 2, "{side:#}");
        assert_eq!(side["send_errors"], 0, "{side:#}");
    }
    assert_eq!(to_sim.dropped + to_bridge.dropped, 0);
    let sent_sp = bridge["setpoints_out"].as_u64().unwrap();
    assert!(sent_sp > 800, "{sent_sp} setpoints in 12 s");
    let got_sp = autopilot["setpoints_in"].as_u64().unwrap();
    assert!(
        got_sp <= sent_sp && got_sp * 100 >= sent_sp * 99,
        "{got_sp} of {sent_sp} setpoints"
    );
    let imu = autopilot["imu_out"].as_u64().unwrap();
    let relayed = bridge["imu_in"].as_u64().unwrap();
    assert!(imu > 4000, "{imu} IMU samples in 12 s");
    assert!(
        relayed <= imu && relayed * 100 >= imu * 99,
        "bridge took {relayed} of {imu} IMU samples"
    );
    assert!(bridge["frames"]["received"].as_u64().unwrap() >= relayed);
    assert!(autopilot["frames"]["received"].as_u64().unwrap() >= got_sp);
    let est = s["estimation_error"]["position_rms_m"].as_f64().unwrap();
    assert!(est.is_finite() && est < 0.01, "estimation error {est}");
    common::assert_no_cycle_allocations(&s, 1000);
}
