//! The ground link over Zenoh, checked by Zenoh's own Python client (eclipse-zenoh, pinned in
//! tests/requirements.txt): a ground station on loopback sees the flight's state stream at the
//! file's rate, its status, a swap it asks for with the run's token (and not with a wrong
//! one), and the summary at the end; `aerograsp top --zenoh` shows the flight in a terminal;
//! a bridge that cannot listen keeps the vehicle on the ground. Each test has its own prefix
//! and TCP port.

mod common;

use std::net::TcpListener;
use std::process::Command;
use std::time::Duration;

use common::tmux::{rate_in_row, Tmux};
use common::*;

/// The real-time flights of this file one at a time (2 cores).
static REALTIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn realtime() -> std::sync::MutexGuard<'static, ()> {
    REALTIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn free_tcp_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// deploy/zenoh.toml listening on `port`.
fn zenoh_file(e: &Ensemble, port: u16) -> std::path::PathBuf {
    let text = deploy("zenoh.toml").replace(
        "endpoint = \"tcp/127.0.0.1:7447\"",
        &format!("endpoint = \"tcp/127.0.0.1:{port}\""),
    );
    assert!(text.contains(&format!(":{port}\"")));
    ensemble_file(&e.run_dir.join("cfg"), "zenoh.toml", &text)
}

#[test]
fn a_python_ground_station_sees_the_flight_swaps_a_controller_and_gets_the_summary() {
    let _one = realtime();
    // The Python tools first (a first use installs them): the flight does not wait.
    let python = python();
    let mut e = Ensemble::new("zenoh-ground");
    let port = free_tcp_port();
    let cfg = zenoh_file(&e, port);
    let args = e.up_args(Some(&cfg), "16", &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (mut log, rx) = spawn_until_ready(&mut e, &args, Duration::from_secs(60));
    let out = Command::new(python)
        .arg(repo_root().join("tests/python/check_zenoh.py"))
        .args(["--endpoint", &format!("tcp/127.0.0.1:{port}")])
        .args(["--prefix", &e.prefix])
        .arg("--token-file")
        .arg(e.run_dir.join("control.token"))
        .args([
            "--listen-s",
            "4",
            "--swap-role",
            "attitude",
            "--swap-to",
            "hinf-s60",
        ])
        .output()
        .expect("check_zenoh.py");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let status = e.child.as_mut().unwrap().wait().unwrap();
    assert!(status.success(), "{status}");
    log.extend(rx.try_iter());
    let s = e.summary();
    // The bridge let go of the ensemble's ports before the clean-up: nothing left behind.
    assert!(
        !log.iter()
            .any(|l| l.contains("still present") || l.contains("warning: the Zenoh bridge")),
        "{log:#?}"
    );

    // The state stream: the file's 50 Hz (on sample time; a loaded machine delays, never
    // thins it), JSON, every sample's header and who published it, in order.
    let vs = &r["topics"]["vehicle_state"];
    let hz = vs["rate_hz"].as_f64().unwrap();
    assert!(
        (45.0..=55.0).contains(&hz),
        "vehicle_state at {hz} Hz: {vs:#}"
    );
    assert_eq!(vs["encodings"], serde_json::json!(["application/json"]));
    assert_eq!(vs["sequence_increasing"], true, "{vs:#}");
    for f in ["header", "publisher_pid", "bridge_put_ns"] {
        assert!(
            vs["fields"].as_array().unwrap().iter().any(|x| x == f),
            "{f} missing: {vs:#}"
        );
    }
    // Loopback: well inside a ground station's needs (the bridge's pass is 5 ms).
    let p99 = vs["latency_ms"]["p99"].as_f64().unwrap();
    assert!(p99 < 100.0, "publish → Python p99 {p99} ms");
    println!(
        "vehicle_state over Zenoh: {hz:.1} Hz, latency {}",
        vs["latency_ms"]
    );

    // Status: the same processes the supervisor reports, with the bridge's topic rates; also
    // found by a wildcard query over every prefix.
    let st = &r["status_replies"][0]["ok"];
    assert_eq!(st["prefix"], e.prefix.as_str(), "{r:#}");
    let names: Vec<&str> = st["processes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    for p in [
        "plant-sim",
        "state-estimator",
        "position-ctl",
        "attitude-ctl",
    ] {
        assert!(names.contains(&p), "{p} missing from {names:?}");
    }
    assert!(st["topic_rates"]["imu"]["rate_hz"].as_f64().unwrap() > 250.0);
    // The streamed topic's rate from the bridge's own subscriber (one place, not two).
    let vs_rate = st["topic_rates"]["vehicle_state"]["rate_hz"]
        .as_f64()
        .unwrap();
    assert!(
        (250.0..=750.0).contains(&vs_rate),
        "{:#}",
        st["topic_rates"]
    );
    assert!(
        r["any_status"]
            .as_array()
            .unwrap()
            .iter()
            .any(|x| x["ok"]["prefix"] == e.prefix.as_str()),
        "{:#}",
        r["any_status"]
    );
    assert!(r["topics"]["status"]["count"].as_u64().unwrap() >= 4);

    // A wrong token never reaches the supervisor; the right one swaps, and the record is
    // published on swaps as well.
    assert_eq!(r["bad_swap"][0]["ok"]["result"], "refused", "{r:#}");
    assert_eq!(r["bad_swap"][0]["ok"]["reason"], "bad token", "{r:#}");
    let good = &r["good_swap"][0]["ok"];
    assert_eq!(good["result"], "committed", "{good:#}");
    assert_eq!(good["to_variant"], "hinf-s60");
    let published: Vec<&serde_json::Value> = r["topics"]["swaps"]["messages"]
        .as_array()
        .unwrap()
        .iter()
        .collect();
    assert!(
        published
            .iter()
            .any(|m| m["to_variant"] == "hinf-s60" && m["result"] == "committed"),
        "{published:?}"
    );
    assert_eq!(s["swaps"].as_array().unwrap().len(), 1, "{:#}", s["swaps"]);

    // The summary as the ground got it: the file's, but for the bridge's own counts (which
    // come back after it is published).
    assert_eq!(r["summary_received"], true);
    let mut file = s.clone();
    let bridge = file.as_object_mut().unwrap().remove("zenoh").unwrap();
    assert_eq!(r["topics"]["summary"]["messages"][0], file);
    let b = &bridge["bridge"];
    assert_eq!(bridge["died_in_flight"], false);
    assert_eq!(b["queries"]["swap_refused"]["bad_token"], 1, "{b:#}");
    assert_eq!(b["queries"]["swap_forwarded"], 1, "{b:#}");
    assert!(b["queries"]["status"].as_u64().unwrap() >= 2, "{b:#}");
    assert_eq!(b["summary_published"], true);
    let stream = &b["streams"]["vehicle_state"];
    assert_eq!(stream["rejected"], 0);
    assert_eq!(stream["put_errors"], 0);
    // Python heard what the bridge put after it connected: no more than that, and most of it.
    let heard = vs["count"].as_u64().unwrap();
    let put = stream["published"].as_u64().unwrap();
    assert!(heard <= put && heard * 2 >= put, "heard {heard} of {put}");
    // The bridge was the supervisor's own child: nobody taken for an intruder.
    assert_eq!(s["supervisor"]["intruders"], serde_json::json!([]), "{s:#}");
    assert_nominal_but_for_stalls(&s);
}

#[test]
fn top_over_zenoh_shows_the_flight_from_the_bridge() {
    let _one = realtime();
    install_deps();
    let mut e = Ensemble::new("zenoh-top");
    let port = free_tcp_port();
    let cfg = zenoh_file(&e, port);
    let args = e.up_args(Some(&cfg), "12", &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (_log, _rx) = spawn_until_ready(&mut e, &args, Duration::from_secs(60));
    // No --prefix and no run dir: all a ground station has is the endpoint.
    let command = format!(
        "{} top --zenoh tcp/127.0.0.1:{port} --interval-ms 250; echo top-exited:$?; sleep 30",
        exe()
    );
    let tmux = Tmux::start(&e.prefix, &command);
    let (ok, screen) = tmux.wait_for(Duration::from_secs(30), |s| {
        rate_in_row(s, "/imu").is_some_and(|r| (250.0..=750.0).contains(&r))
            && rate_in_row(s, "attitude-ctl").is_some_and(|r| (250.0..=750.0).contains(&r))
    });
    assert!(ok, "top --zenoh never showed the rates:\n{screen}");
    assert!(screen.contains(&format!("prefix {}", e.prefix)), "{screen}");
    tmux.keys("q");
    let (ok, screen) = tmux.wait_for(Duration::from_secs(5), |s| s.contains("top-exited:"));
    assert!(ok && screen.contains("top-exited:0"), "{screen}");
    // status --zenoh from the same place: the JSON a script reads.
    let out = Command::new(exe())
        .args([
            "status",
            "--json",
            "--zenoh",
            &format!("tcp/127.0.0.1:{port}"),
        ])
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let st: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(st["prefix"], e.prefix.as_str());
    assert!(st["topic_rates"].is_object());
    let status = e.child.as_mut().unwrap().wait().expect("up ends");
    assert!(status.success());
}

#[test]
fn a_bridge_that_cannot_listen_keeps_the_vehicle_on_the_ground() {
    let _one = realtime();
    let e = Ensemble::new("zenoh-busy");
    // The port is taken: the bridge cannot listen, and nothing else starts.
    let taken = TcpListener::bind("127.0.0.1:0").unwrap();
    let port = taken.local_addr().unwrap().port();
    let cfg = zenoh_file(&e, port);
    let args = e.up_args(Some(&cfg), "5", &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let out = e.run(&args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("[zenoh]") && err.contains("nothing started"),
        "{err}"
    );
    assert!(!err.contains("ready; running"), "{err}");
    assert!(e.live_children().is_empty());
    // An attached bridge may not put the run's control token on a network either.
    let out = Command::new(exe())
        .args([
            "zenoh-bridge",
            "--prefix",
            &e.prefix,
            "--endpoint",
            "tcp/0.0.0.0:1",
        ])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(
        err.contains("zenoh.token_file") && err.contains("not loopback"),
        "{err}"
    );
    // A ground station's typo is named as such.
    let out = Command::new(exe())
        .args(["status", "--zenoh", "udp/127.0.0.1:1"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("tcp/HOST:PORT"), "{err}");
}

#[test]
fn a_bridge_killed_in_flight_costs_the_ground_its_view_not_the_vehicle_its_flight() {
    let _one = realtime();
    let mut e = Ensemble::new("zenoh-kill");
    let port = free_tcp_port();
    let cfg = zenoh_file(&e, port);
    let args = e.up_args(Some(&cfg), "8", &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (mut log, rx) = spawn_until_ready(&mut e, &args, Duration::from_secs(60));
    let bridge: Vec<u32> = e
        .live_children()
        .into_iter()
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .is_ok_and(|c| c.split(|b| *b == 0).any(|a| a == b"zenoh-bridge"))
        })
        .collect();
    assert_eq!(bridge.len(), 1, "one bridge: {bridge:?}");
    std::thread::sleep(Duration::from_secs(2));
    // SAFETY: kill(2) on a pid of this test's own ensemble.
    assert_eq!(unsafe { libc::kill(bridge[0] as i32, libc::SIGKILL) }, 0);
    let status = e.child.as_mut().unwrap().wait().unwrap();
    log.extend(rx.try_iter());
    assert!(status.success(), "{status}: {log:#?}");
    assert!(
        log.iter().any(|l| l.contains("the Zenoh bridge ended")),
        "{log:#?}"
    );
    let s = e.summary();
    assert_eq!(s["zenoh"]["died_in_flight"], true, "{:#}", s["zenoh"]);
    assert_nominal_but_for_stalls(&s);
    assert!(s["hover"]["position_error_m"]["max"].as_f64().unwrap() < 0.05);
    assert!(
        !log.iter().any(|l| l.contains("still present")),
        "the killed bridge's ports were reclaimed: {log:#?}"
    );
}
