//! deploy/systemd: the unit verifies with systemd's own `systemd-analyze verify`, and the
//! supervisor speaks systemd's notification protocol as a `Type=notify` unit needs: READY=1
//! only once every process is ready, WATCHDOG=1 while it monitors, STOPPING=1 when it stops.

mod common;

use std::os::unix::net::UnixDatagram;
use std::process::Command;
use std::time::Duration;

use common::{exe, install_deps, repo_root, Ensemble};

#[test]
fn the_unit_file_passes_systemd_analyze_verify() {
    install_deps();
    let unit = std::fs::read_to_string(repo_root().join("deploy/systemd/aerograsp.service"))
        .expect("deploy/systemd/aerograsp.service");
    for key in [
        "Type=notify",
        "LimitRTPRIO=",
        "LimitMEMLOCK=",
        "CPUAffinity=",
        "Restart=",
        "RemoveIPC=no",
        "WatchdogSec=",
    ] {
        assert!(unit.contains(key), "the unit lacks {key}");
    }
    // verify checks that ExecStart's program exists: point it at the binary under test.
    let dir = std::env::temp_dir().join(format!("e2e-systemd-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("aerograsp.service");
    std::fs::write(&path, unit.replace("/usr/local/bin/aerograsp", exe())).unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&path)
        .output()
        .expect("systemd-analyze");
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "systemd-analyze verify: {err}");
    // Warnings (an unknown key, a key in the wrong section) are failures too.
    assert!(
        err.trim().is_empty(),
        "systemd-analyze verify warned: {err}"
    );
    let bad = dir.join("bad.service");
    std::fs::write(
        &bad,
        unit.replace("KillMode=mixed", "KillMode=mixed\nBogusKey=1"),
    )
    .unwrap();
    let out = Command::new("systemd-analyze")
        .arg("verify")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("BogusKey"),
        "verify must be able to fail"
    );
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn the_supervisor_notifies_systemd_ready_watchdog_and_stopping_in_order() {
    let e = Ensemble::new("systemd-notify");
    let socket_path = e.run_dir.join("notify.sock");
    let socket = UnixDatagram::bind(&socket_path).expect("notify socket");
    socket
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    // Long enough in wall time for several pings however fast lockstep runs: 30 s at the
    // issue's x50 target would still be 0.6 s (3 s at x40 was 75 ms: two pings, and a failure).
    let mut cmd = e.command(&["--mode", "lockstep", "--duration", "30"]);
    cmd.env("NOTIFY_SOCKET", &socket_path)
        .env("WATCHDOG_USEC", "100000")
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped());
    let child = cmd.spawn().expect("up");
    let reader = std::thread::spawn(move || {
        let mut got = Vec::new();
        let mut buf = [0u8; 512];
        let deadline = std::time::Instant::now() + Duration::from_secs(60);
        while std::time::Instant::now() < deadline {
            if let Ok(n) = socket.recv(&mut buf) {
                let text = String::from_utf8_lossy(&buf[..n]).to_string();
                let stop = text.contains("STOPPING=1");
                got.push(text);
                if stop {
                    break;
                }
            }
        }
        got
    });
    let out = child.wait_with_output().expect("wait");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let got = reader.join().unwrap();
    let ready = got
        .iter()
        .position(|m| m.starts_with("READY=1"))
        .expect("READY=1");
    assert!(got[ready].contains("STATUS=flying: 6 processes"), "{got:?}");
    let stopping = got
        .iter()
        .position(|m| m.starts_with("STOPPING=1"))
        .expect("STOPPING=1");
    assert!(ready < stopping, "{got:?}");
    // Pings at half of WATCHDOG_USEC (50 ms) all through the flight, not only once.
    let pings = got[ready..stopping]
        .iter()
        .filter(|m| *m == "WATCHDOG=1")
        .count();
    assert!(pings >= 3, "{pings} watchdog pings while flying: {got:?}");
    // Nothing before READY: systemd must not think the ensemble up while a process is not.
    assert_eq!(ready, 0, "{got:?}");
}
