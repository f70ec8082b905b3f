//! End-to-end in real time: SIGINT stops the ensemble cleanly (exit 0, no child, no iceoryx2
//! resource left), and a 20 s run accounts for every period at each process's rate. The two run one after
//! the other so they do not compete for this machine's two cores.

mod common;

use std::sync::Mutex;
use std::time::{Duration, Instant};

use common::{spawn_until_ready, Ensemble};

static SERIAL: Mutex<()> = Mutex::new(());

#[test]
fn sigint_stops_everything_cleanly() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut e = Ensemble::new("sigint");
    // The default ensemble asking the kernel to keep idle CPUs within 100 us of waking
    // (`realtime.cpu_dma_latency_us`): the supervisor holds the request while it runs.
    let text = common::deploy("default.toml").replacen(
        "lock_memory = false",
        "lock_memory = false\ncpu_dma_latency_us = 100",
        1,
    );
    let cfg = common::ensemble_file(&e.run_dir.join("cfg"), "idle.toml", &text);
    let cfg = cfg.to_str().expect("utf-8").to_string();
    let (mut log, rx) = spawn_until_ready(&mut e, &["--config", &cfg], Duration::from_secs(60));
    let pid = e.child.as_ref().expect("child").id();
    let deadline = Instant::now() + Duration::from_secs(60);
    std::thread::sleep(Duration::from_secs(2));
    assert!(
        e.live_children().len() >= 4,
        "children: {:?}",
        e.live_children()
    );
    // Root (CI) may write the PM QoS device; elsewhere the supervisor warns and flies on.
    let may_write = std::fs::OpenOptions::new()
        .write(true)
        .open("/dev/cpu_dma_latency")
        .is_ok();
    let holds = std::fs::read_dir(format!("/proc/{pid}/fd"))
        .expect("supervisor's fds")
        .filter_map(|f| std::fs::read_link(f.ok()?.path()).ok())
        .any(|target| target == std::path::Path::new("/dev/cpu_dma_latency"));
    assert_eq!(
        holds, may_write,
        "the supervisor holds /dev/cpu_dma_latency open while it runs (where writable)"
    );
    if !may_write {
        // Refused: said, and the flight goes on.
        assert!(
            log.iter()
                .any(|l| l.contains("realtime.cpu_dma_latency_us = 100") && l.contains("refused")),
            "{log:#?}"
        );
    }
    // SAFETY: SIGINT to the supervisor we spawned.
    unsafe {
        libc::kill(pid as i32, libc::SIGINT);
    }
    let status = loop {
        if let Some(s) = e.child.as_mut().expect("child").try_wait().expect("wait") {
            break s;
        }
        assert!(
            Instant::now() < deadline,
            "supervisor did not exit after SIGINT"
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    while let Ok(l) = rx.recv_timeout(Duration::from_millis(200)) {
        log.push(l);
    }
    assert_eq!(status.code(), Some(0), "exit status; log: {log:#?}");
    assert!(
        e.live_children().is_empty(),
        "children left: {:?}",
        e.live_children()
    );
    let (nodes, services) = e.resources();
    assert!(nodes.is_empty(), "nodes left: {nodes:?}");
    assert!(services.is_empty(), "services left: {services:?}");
    assert_eq!(
        e.files_left(),
        Vec::<String>::new(),
        "an ended run leaves no file"
    );
}

#[test]
fn realtime_run_counts_cycles_at_each_rate() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let e = Ensemble::new("rt20");
    let summary = e.summary_path();
    let out = e.run(&[
        "--duration",
        "20",
        "--summary",
        summary.to_str().expect("utf-8"),
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = e.summary();
    assert_eq!(s["mode"], "realtime");
    // What a noisy 2-core machine honestly holds in real time: no loop runs faster than its
    // rate; every period of the plant's timed loop is a cycle or a counted skip (its grid is the
    // wall clock, whatever the load); the input-triggered loops follow it, losing what it lost
    // and what their own starvation cost, which CI has seen reach 2.5 % in 20 s (a loop below 80 %
    // is broken, not loaded). Latency and jitter are measured by the profiler, not asserted here.
    for (name, rate, timed) in [
        ("plant-sim", 1000.0, true),
        ("state-estimator", 500.0, false),
        ("attitude-ctl", 500.0, false),
        ("position-ctl", 100.0, true),
    ] {
        let p = &s["processes"][name];
        let cycles = p["cycles"].as_f64().expect("cycles");
        let skipped = p["skipped_periods"].as_f64().expect("skipped_periods");
        let expected = rate * 20.0;
        println!(
            "{name}: {cycles} cycles + {skipped} skipped (expected {expected}), {} misses, {} overruns, {} slips",
            p["deadline_misses"], p["overruns"], p["slips"]
        );
        assert!(
            cycles <= 1.02 * expected,
            "{name}: {cycles} cycles, more than {expected} + 2 %"
        );
        assert!(
            cycles >= 0.8 * expected,
            "{name}: {cycles} cycles, under 80 % of {expected}"
        );
        if timed {
            assert!(
                (cycles + skipped - expected).abs() <= 0.02 * expected,
                "{name}: {cycles} cycles + {skipped} skipped periods, expected {expected} ± 2 %"
            );
        }
        // Reported, whatever they are.
        assert!(p["deadline_misses"].is_u64() && p["overruns"].is_u64());
    }
    assert!(e.live_children().is_empty());
}

/// PIDs of live processes of `e` running `process` (found by their command line).
fn pids_of(e: &Ensemble, process: &str) -> Vec<u32> {
    e.live_children()
        .into_iter()
        .filter(|pid| {
            std::fs::read(format!("/proc/{pid}/cmdline"))
                .map(|c| c.split(|b| *b == 0).any(|a| a == process.as_bytes()))
                .unwrap_or(false)
        })
        .collect()
}

fn sigkill(pid: u32) {
    // SAFETY: SIGKILL to a child of the ensemble we started.
    unsafe {
        libc::kill(pid as i32, libc::SIGKILL);
    }
}

/// A dying child is reported by name: the state estimator (essential, restart on failure) is
/// restarted and the run goes on; the plant's own death (critical) ends the run, exit 3 (no
/// flight envelope), and everything stops.
#[test]
fn a_dying_child_is_reported_by_name_and_only_the_plants_death_ends_the_run() {
    let _serial = SERIAL.lock().unwrap_or_else(|e| e.into_inner());
    let mut e = Ensemble::new("death");
    let (mut log, rx) = spawn_until_ready(&mut e, &[], Duration::from_secs(60));
    let deadline = Instant::now() + Duration::from_secs(60);
    std::thread::sleep(Duration::from_millis(500));
    let victims = pids_of(&e, "state-estimator");
    assert_eq!(victims.len(), 1, "state-estimator pid");
    sigkill(victims[0]);
    while !log.iter().any(|l| l.contains("restarted state-estimator")) {
        match rx.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
            Ok(l) => log.push(l),
            Err(_) => panic!("state-estimator not restarted: {log:#?}"),
        }
    }
    assert!(
        log.iter()
            .any(|l| l.contains("state-estimator (generation 1) exited (killed by signal 9)")),
        "{log:#?}"
    );
    assert!(
        e.child
            .as_mut()
            .expect("child")
            .try_wait()
            .expect("wait")
            .is_none(),
        "the run goes on without its estimator for a moment"
    );
    let plant = pids_of(&e, "plant-sim");
    assert_eq!(plant.len(), 1, "plant-sim pid");
    sigkill(plant[0]);
    let status = loop {
        if let Some(s) = e.child.as_mut().expect("child").try_wait().expect("wait") {
            break s;
        }
        assert!(Instant::now() < deadline, "supervisor kept running");
        std::thread::sleep(Duration::from_millis(20));
    };
    while let Ok(l) = rx.recv_timeout(Duration::from_millis(200)) {
        log.push(l);
    }
    // Exit 3: with the plant gone there is no flight envelope, and an unjudged flight is lost.
    assert_eq!(status.code(), Some(3), "{log:#?}");
    assert!(
        log.iter()
            .any(|l| l.contains("plant-sim (generation 1) exited")),
        "{log:#?}"
    );
    assert!(
        !log.iter().any(|l| l.contains("hung")),
        "an estimator's death starves the controllers; no controller is judged hung: {log:#?}"
    );
    assert!(e.live_children().is_empty(), "children left");
    let (nodes, services) = e.resources();
    assert!(
        nodes.is_empty() && services.is_empty(),
        "{nodes:?} {services:?}"
    );
}
