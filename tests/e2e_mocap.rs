//! Motion capture as a real sensor: mocap-udp reads aerograsp's pose datagrams from UDP and
//! publishes them stamped by their arrival minus their reported latency. A hover flown on
//! plant-sim's poses sent over UDP, and a sender written in Python from the README alone whose
//! good and bad datagrams are counted as sent. Each test has its own prefix and port.

mod common;

use std::net::UdpSocket;
use std::process::Command;

use common::{deploy, ensemble_file, python, repo_root, Ensemble};

/// The real-time flights of this file one at a time (2 cores).
static REALTIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn realtime() -> std::sync::MutexGuard<'static, ()> {
    REALTIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn free_port() -> u16 {
    UdpSocket::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// deploy/default.toml with a mocap-udp process on `port` and `extra` appended.
fn with_mocap_udp(
    e: &Ensemble,
    port: u16,
    edit: impl Fn(String) -> String,
    extra: &str,
) -> std::path::PathBuf {
    let text = deploy("default.toml").replace(
        "[[process]]\nname = \"state-estimator\"",
        "[[process]]\nname = \"mocap-udp\"\nservice = \"mocap-udp\"\nrestart = \"on-failure\"\n\
         rate_hz = 500.0\nbudget_us = 300.0\npriority = 84\n\n[[process]]\nname = \"state-estimator\"",
    );
    assert!(text.contains("service = \"mocap-udp\""));
    let text = format!(
        "{}\n[mocap_udp]\nlisten = \"127.0.0.1:{port}\"\nbody_id = 1\n{extra}\n",
        edit(text)
    );
    ensemble_file(&e.run_dir.join("cfg"), "mocap.toml", &text)
}

#[test]
fn a_hover_flies_on_motion_capture_received_over_udp() {
    let _one = realtime();
    let e = Ensemble::new("mocap-hover");
    let port = free_port();
    let cfg = with_mocap_udp(
        &e,
        port,
        |t| t.replace("hover_window_s = 20.0", "hover_window_s = 10.0"),
        &format!("[mocap_udp_sim]\nsend_to = \"127.0.0.1:{port}\"\nbody_id = 1\n"),
    );
    e.fly_with(Some(&cfg), "20", &[]);
    let s = e.summary();
    let max = s["hover"]["position_error_m"]["max"].as_f64().unwrap();
    assert!(max < 0.05, "hover max |e| {max} m on UDP motion capture");
    let rx = &s["mocap_udp"]["receiver"][0];
    let tx = &s["mocap_udp"]["sender"];
    let sent = tx["sent"].as_u64().unwrap();
    assert!(sent > 1900, "{tx:#}");
    // All of it arrived and was used (loopback; a 1 % allowance for a full socket buffer).
    let published = rx["published"].as_u64().unwrap();
    assert!(published * 100 >= sent * 98 && published <= sent, "{rx:#}");
    for (k, v) in rx["refused"].as_object().unwrap() {
        // A scheduler stall of the plant can make a pose too old: at most 1 %.
        let allowed = if k == "too_old" { sent / 100 } else { 0 };
        assert!(v.as_u64().unwrap() <= allowed, "refused {k}: {rx:#}");
    }
    assert_eq!(rx["unstamped"], 0, "the kernel stamped every arrival");
    // Stamped when taken: the mocap's 10 ms latency, plus at most a few ms of this machine.
    let age = rx["age_at_publish_ms"]["mean"].as_f64().unwrap();
    assert!((10.0..25.0).contains(&age), "mean age at publish {age} ms");
    let est = s["estimation_error"]["position_rms_m"].as_f64().unwrap();
    assert!(est < 0.01, "estimation error {est} m");
    common::assert_no_cycle_allocations(&s, 1000);
}

#[test]
fn a_python_senders_poses_are_stamped_by_their_latency_and_its_bad_datagrams_counted() {
    let _one = realtime();
    let mut e = Ensemble::new("mocap-python");
    let port = free_port();
    // The vehicle stays on the ground (at the origin, level: what the sender says).
    let cfg = with_mocap_udp(
        &e,
        port,
        |t| {
            t.replace("takeoff_start_s = 1.0", "takeoff_start_s = 100.0")
                .replace("hover_window_s = 20.0", "hover_window_s = 2.0")
        },
        "from = \"127.0.0.1\"\n",
    );
    let args = e.up_args(Some(&cfg), "8", &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (_log, _rx) = common::spawn_until_ready(&mut e, &args, std::time::Duration::from_secs(20));
    let out = Command::new(python())
        .arg(repo_root().join("tests/python/send_mocap.py"))
        .args(["--to", &port.to_string(), "--count", "300", "--rate", "100"])
        .output()
        .expect("send_mocap.py");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let sent: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let status = e.child.as_mut().unwrap().wait().unwrap();
    assert!(status.success(), "{status}");
    let s = e.summary();
    let rx = &s["mocap_udp"]["receiver"][0];
    assert_eq!(rx["published"], sent["good"], "{rx:#} vs {sent}");
    for kind in [
        "length",
        "magic",
        "version",
        "values",
        "other_body",
        "other_sender",
        "sequence_regress",
        "too_old",
    ] {
        assert_eq!(rx["refused"][kind], sent[kind], "{kind}: {rx:#} vs {sent}");
    }
    let age = rx["age_at_publish_ms"]["mean"].as_f64().unwrap();
    assert!((10.0..25.0).contains(&age), "mean age at publish {age} ms");
    assert!(s["mocap_udp"]["sender"].is_null());
}
