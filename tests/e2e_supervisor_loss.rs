//! Losing the supervisor is not losing the vehicle: a real-time ensemble whose supervisor is
//! killed keeps flying, a new supervisor adopts it (`up --adopt`) and ends it cleanly; orphans
//! stop themselves after the run's duration; SIGHUP does not end a flight. Real time on a
//! noisy 2-core machine: only what it honestly holds is asserted (processes alive, exits,
//! records), not latencies.

mod common;

use std::process::Command;
use std::time::{Duration, Instant};

use common::{exe, spawn_until_ready, Ensemble};

fn kill(pid: u32, sig: i32) {
    // SAFETY: a signal to a process this test started.
    unsafe {
        libc::kill(pid as i32, sig);
    }
}

/// Wait up to `timeout` for `cond`.
fn wait_for(timeout: Duration, mut cond: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if cond() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    cond()
}

fn journal(e: &Ensemble) -> Vec<serde_json::Value> {
    std::fs::read_to_string(e.run_dir.join("journal.jsonl"))
        .expect("journal written")
        .lines()
        .map(|l| serde_json::from_str(l).expect("journal line is JSON"))
        .collect()
}

#[test]
fn a_killed_supervisor_leaves_the_vehicle_flying_and_a_new_one_adopts_it() {
    let mut e = Ensemble::new("adopt");
    let (_log, rx) = spawn_until_ready(
        &mut e,
        &["--mode", "realtime", "--duration", "0"],
        Duration::from_secs(60),
    );
    std::thread::sleep(Duration::from_secs(3));
    let supervisor = e.child.as_ref().expect("started").id();
    // The supervisor's command line names the prefix too.
    let children: Vec<u32> = e
        .live_children()
        .into_iter()
        .filter(|p| *p != supervisor)
        .collect();
    assert!(
        children.len() >= 6,
        "the default ensemble's processes: {children:?}"
    );
    kill(supervisor, libc::SIGKILL);
    let _ = e.child.as_mut().expect("started").wait();

    // Every child outlives its supervisor and notices, within its 1 s bound, that it is gone:
    // it says so in its own log file (RUN_DIR/logs), which no dead supervisor has to relay.
    let _ = &rx;
    let logs = e.run_dir.join("logs");
    let mut lost = Vec::new();
    let noticed = wait_for(Duration::from_secs(10), || {
        lost = std::fs::read_dir(&logs)
            .into_iter()
            .flatten()
            .flatten()
            .filter(|f| {
                std::fs::read_to_string(f.path()).is_ok_and(|t| t.contains("supervisor lost"))
            })
            .map(|f| f.file_name().to_string_lossy().into_owned())
            .collect();
        lost.len() >= children.len()
    });
    assert!(
        noticed,
        "children reported the loss in their logs: {lost:#?}"
    );
    let mut after = e.live_children();
    after.sort();
    let mut before = children.clone();
    before.sort();
    assert_eq!(
        after, before,
        "every child still flies without its supervisor"
    );

    let summary = e.run_dir.join("adopted-summary.json");
    let out = Command::new(exe())
        .args(["up", "--adopt", &e.prefix, "--run-dir"])
        .arg(&e.run_dir)
        .args(["--duration", "3", "--quiet", "--summary"])
        .arg(&summary)
        .output()
        .expect("aerograsp up --adopt");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(
        out.status.code(),
        Some(0),
        "adopt stops the run cleanly: {stderr}"
    );
    assert!(stderr.contains("adopted ensemble"), "{stderr}");
    assert!(
        wait_for(Duration::from_secs(5), || e.live_children().is_empty()),
        "every process stopped"
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&summary).expect("summary")).unwrap();
    let processes = s["processes"].as_object().expect("processes");
    assert!(processes.len() >= 5, "{s:#}");
    let kinds: Vec<String> = journal(&e)
        .iter()
        .map(|j| j["kind"].as_str().unwrap_or("").to_string())
        .collect();
    for kind in ["start", "go", "snapshot", "adopted", "counters", "end"] {
        assert!(
            kinds.iter().any(|k| k == kind),
            "journal has {kind}: {kinds:?}"
        );
    }
    let (nodes, _) = e.resources();
    assert!(nodes.is_empty(), "no iceoryx2 node left: {nodes:?}");
}

#[test]
fn adopt_refuses_a_run_whose_supervisor_lives() {
    let mut e = Ensemble::new("adopt-live");
    let _ready = spawn_until_ready(
        &mut e,
        &["--mode", "realtime", "--duration", "0"],
        Duration::from_secs(60),
    );
    let before = e.live_children().len();
    let out = Command::new(exe())
        .args(["up", "--adopt", &e.prefix, "--run-dir"])
        .arg(&e.run_dir)
        .output()
        .expect("aerograsp up --adopt");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(stderr.contains("still running"), "{stderr}");
    assert!(before >= 7, "supervisor and its processes: {before}");
    std::thread::sleep(Duration::from_millis(500));
    assert_eq!(e.live_children().len(), before, "the live run is untouched");
}

#[test]
fn orphans_stop_themselves_after_the_run_duration() {
    let mut e = Ensemble::new("orphans");
    let _ready = spawn_until_ready(
        &mut e,
        &["--mode", "realtime", "--duration", "2"],
        Duration::from_secs(60),
    );
    let supervisor = e.child.as_ref().expect("started").id();
    kill(supervisor, libc::SIGKILL);
    let _ = e.child.as_mut().expect("started").wait();
    assert!(
        !e.live_children().is_empty(),
        "children outlive the supervisor"
    );
    // Duration 2 s + the 5 s margin + the 1 s loss bound, with room for a loaded machine.
    assert!(
        wait_for(Duration::from_secs(30), || e.live_children().is_empty()),
        "orphans stopped by themselves: {:?}",
        e.live_children()
    );
}

#[test]
fn sighup_does_not_end_a_flight() {
    let mut e = Ensemble::new("hup");
    let summary = e.summary_path();
    let _ready = spawn_until_ready(
        &mut e,
        &[
            "--mode",
            "realtime",
            "--duration",
            "3",
            "--summary",
            summary.to_str().unwrap(),
        ],
        Duration::from_secs(60),
    );
    let t0 = Instant::now();
    let supervisor = e.child.as_ref().expect("started").id();
    kill(supervisor, libc::SIGHUP);
    for pid in e.live_children() {
        kill(pid, libc::SIGHUP);
    }
    let status = e.child.as_mut().expect("started").wait().expect("wait");
    assert!(status.success(), "{status:?}");
    assert!(
        t0.elapsed() >= Duration::from_millis(2500),
        "ran its duration, not stopped by SIGHUP ({:?})",
        t0.elapsed()
    );
    let s = e.summary();
    let processes = s["processes"].as_object().expect("processes");
    assert!(processes.len() >= 5, "{s:#}");
}

/// The control channel: `aerograsp stop` ends a run cleanly; a request with another token is
/// refused; a client flooding requests is rate-limited while `status` still answers.
#[test]
fn stop_ends_a_run_and_the_control_channel_admits_only_its_owner() {
    use aerograsp_bus::{Bus, ControlClient};
    use aerograsp_protocol::{ControlRequest, CONTROL_STATUS};

    let mut e = Ensemble::new("control");
    let _ready = spawn_until_ready(
        &mut e,
        &["--mode", "realtime", "--duration", "0"],
        Duration::from_secs(60),
    );
    let token = std::fs::read_to_string(e.run_dir.join("control.token")).expect("token");
    // Another directory with a wrong token: refused, nothing else happens.
    let forged = e.run_dir.join("forged");
    std::fs::create_dir_all(&forged).unwrap();
    std::fs::write(forged.join("control.token"), "00".repeat(16)).unwrap();
    let out = Command::new(exe())
        .args(["status", "--prefix", &e.prefix, "--run-dir"])
        .arg(&forged)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("bad control token"));

    // A flood from one client: most refused as rate-limited, none left unanswered.
    let bus = Bus::new(&e.prefix, "flooder", u32::MAX, 0).unwrap();
    let client = ControlClient::new(&bus).unwrap();
    let mut t = [0u8; 16];
    for (i, b) in t.iter_mut().enumerate() {
        *b = u8::from_str_radix(&token.trim()[2 * i..2 * i + 2], 16).unwrap();
    }
    let req = ControlRequest::new(CONTROL_STATUS, "", "")
        .unwrap()
        .with_token(t);
    let mut limited = 0;
    for _ in 0..200 {
        let reply = client
            .call(req, Duration::from_secs(5))
            .unwrap()
            .expect("answered");
        limited += usize::from(reply.contains("rate limited"));
    }
    assert!(limited >= 100, "rate-limited {limited} of 200");
    // Meanwhile a legitimate status (its own client) is answered.
    let out = Command::new(exe())
        .args(["status", "--json", "--prefix", &e.prefix])
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");

    let out = Command::new(exe())
        .args(["stop", "--prefix", &e.prefix])
        .output()
        .unwrap();
    assert!(out.status.success(), "{out:?}");
    let status = e.child.as_mut().unwrap().wait().unwrap();
    assert_eq!(status.code(), Some(0));
    assert!(
        wait_for(Duration::from_secs(5), || e.live_children().is_empty()),
        "every process stopped"
    );
}
