//! End-to-end: a lockstep ensemble takes off, hovers, and the summary meets issue 2's criteria;
//! three runs with one seed give identical whole summaries (but for wall-clock measurements),
//! the standby's and every generation's cycle counts included; another seed differs.

mod common;

use common::Ensemble;
use serde_json::Value;

use common::without_wall_time;

fn fly(tag: &str, seed: &str) -> Value {
    let e = Ensemble::new(tag);
    let out = e.run(&[
        "--mode",
        "lockstep",
        "--duration",
        "30",
        "--seed",
        seed,
        "--summary",
        e.summary_path().to_str().expect("utf-8"),
    ]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "aerograsp failed: {stderr}");
    let s = e.summary();
    let (nodes, services) = e.resources();
    assert!(
        nodes.is_empty() && services.is_empty(),
        "left behind: {nodes:?} {services:?}"
    );
    assert_eq!(
        e.files_left(),
        Vec::<String>::new(),
        "an ended run leaves no file"
    );
    assert!(e.live_children().is_empty(), "children still running");
    // 3 001 cycles of position-ctl, 30 001 of plant-sim per run; four runs make 12 004 and up.
    common::assert_no_cycle_allocations(&s, 3_001);
    s
}

#[test]
fn lockstep_flight_hovers_within_spec_and_is_deterministic() {
    let a = fly("ls-a", "7");
    let b = fly("ls-b", "7");
    let b2 = fly("ls-b2", "7");
    let c = fly("ls-c", "8");

    assert_eq!(a["mode"], "lockstep");
    assert_eq!(a["seed"], 7);
    let sim = a["sim_seconds"].as_f64().expect("sim_seconds");
    assert!((sim - 30.0).abs() < 1e-6, "sim_seconds {sim}");
    let wall = a["wall_seconds"].as_f64().expect("wall_seconds");
    println!(
        "lockstep: 30 s of flight in {wall:.2} s wall (x{:.1})",
        sim / wall
    );
    assert!(
        wall < sim,
        "lockstep must beat real time: {wall} s wall for {sim} s"
    );

    // Every loop ran exactly its rate's number of cycles (both ends of [0, 30] s included).
    for (name, rate) in [
        ("plant-sim", 1000.0),
        ("state-estimator", 500.0),
        ("attitude-ctl", 500.0),
        ("position-ctl", 100.0),
    ] {
        let p = &a["processes"][name];
        assert_eq!(p["cycles"].as_f64(), Some(rate * 30.0 + 1.0), "{name}: {p}");
        assert_eq!(p["deadline_misses"], 0, "{name}");
        assert_eq!(p["overruns"], 0, "{name}");
        assert_eq!(p["restarts"], 0, "{name}");
    }

    // Hover over the last 20 s: position RMS <= 1 cm, yaw mean |e| <= 0.5 deg.
    let w = &a["hover"]["window_s"];
    assert!(
        (w[0].as_f64().expect("t0") - 10.0).abs() < 0.02,
        "window {w}"
    );
    let rms = a["hover"]["position_error_m"]["rms"].as_f64().expect("rms");
    let yaw = a["hover"]["yaw_error_rad"]["mean_abs"]
        .as_f64()
        .expect("yaw");
    println!(
        "hover rms {:.2} mm, yaw mean |e| {:.3} deg",
        rms * 1e3,
        yaw.to_degrees()
    );
    assert!(rms <= 0.01, "position RMS {rms} m");
    assert!(
        yaw.to_degrees() <= 0.5,
        "yaw mean |e| {} deg",
        yaw.to_degrees()
    );
    // It really climbed: the error is against the hover point 1.5 m up, so an error this small
    // means it is there.
    let max = a["hover"]["position_error_m"]["max"].as_f64().expect("max");
    assert!(max < 0.05, "max {max}");

    // The estimate is better than the 2 mm mocap noise it fuses.
    let est = a["estimation_error"]["position_rms_m"]
        .as_f64()
        .expect("est");
    println!("estimator position rms {:.2} mm", est * 1e3);
    assert!(est < 0.002, "estimator position RMS {est} m");

    // The standby flew too, every cycle of it (it joins at tick 0: the go waits for it).
    let generations = a["processes"]["attitude-ctl"]["generations"]
        .as_array()
        .expect("generations");
    assert_eq!(generations.len(), 2, "{generations:?}");
    for g in generations {
        assert_eq!(g["cycles"].as_f64(), Some(500.0 * 30.0 + 1.0), "{g}");
    }
    for (other, run) in [(b, "second"), (b2, "third")] {
        assert_eq!(
            without_wall_time(a.clone()),
            without_wall_time(other),
            "same seed, different summaries (the {run} run)"
        );
    }
    assert_ne!(
        without_wall_time(a)["hover"],
        without_wall_time(c)["hover"],
        "the seed had no effect"
    );
}

/// The run judges its own flight: the default ensemble with a `[flight] max_error_m` tighter
/// than its nominal hover (≈ 4 mm max) is `lost_control`, with the reason, and `up` exits 3;
/// with the default bound the same flight is `nominal` and exits 0.
#[test]
fn a_flight_beyond_its_envelope_is_lost_control_and_exits_3() {
    let e = Ensemble::new("lost-control");
    let deploy = common::repo_root().join("deploy");
    let text = std::fs::read_to_string(deploy.join("default.toml")).expect("default.toml");
    let gains = e.run_dir.join("gains");
    std::fs::create_dir_all(&gains).expect("gains dir");
    for f in ["hinf-s99-wp4.toml", "hinf-s60-wp4.toml"] {
        std::fs::copy(deploy.join("gains").join(f), gains.join(f)).expect("gains");
    }
    let fly = |bound: &str| {
        let cfg = e.run_dir.join(format!("flight-{bound}.toml"));
        std::fs::write(&cfg, format!("{text}\n[flight]\nmax_error_m = {bound}\n")).expect("cfg");
        let out = e.run(&[
            "--config",
            cfg.to_str().expect("utf-8"),
            "--mode",
            "lockstep",
            "--duration",
            "8",
            "--summary",
            e.summary_path().to_str().expect("utf-8"),
        ]);
        assert!(
            e.summary_path().exists(),
            "no summary: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        (out, e.summary())
    };
    let (out, s) = fly("0.001");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{stderr}");
    assert_eq!(s["flight"]["outcome"], "lost_control", "{}", s["flight"]);
    let reason = s["flight"]["reasons"][0].as_str().unwrap_or_default();
    assert!(
        reason.starts_with("position error beyond max_error_m = 0.001 m"),
        "{reason}"
    );
    assert!(
        stderr.contains("flight lost_control: position error"),
        "{stderr}"
    );
    let (out, s) = fly("0.5");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(s["flight"]["outcome"], "nominal", "{}", s["flight"]);
    assert_eq!(s["flight"]["reasons"], serde_json::json!([]));
    assert!(e.live_children().is_empty(), "children still running");
}

/// `--print-placement` prints the plan and starts nothing: a lockstep chain on one CPU under
/// SCHED_BATCH, and the real-time chain plan of deploy/realtime-chain.toml (plant-sim above
/// the estimator and attitude loop on one CPU, the attitude loop above the estimator).
#[test]
fn the_placement_plans_are_printed_and_nothing_starts() {
    let prefix = common::unique_prefix("print-placement");
    let print = |args: &[&str]| {
        let out = std::process::Command::new(common::exe())
            .args(["up", "--prefix", &prefix, "--print-placement"])
            .args(args)
            .output()
            .expect("spawn");
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    let row = |table: &str, name: &str| -> Vec<String> {
        table
            .lines()
            .find(|l| l.trim_start().starts_with(&format!("{name} ")))
            .unwrap_or_else(|| panic!("no {name} in {table}"))
            .split_whitespace()
            .map(str::to_string)
            .collect()
    };
    let lockstep = print(&["--mode", "lockstep"]);
    for name in [
        "plant-sim",
        "state-estimator",
        "attitude-ctl",
        "position-ctl",
    ] {
        let r = row(&lockstep, name);
        assert_eq!(r[2], "batch", "{lockstep}");
    }
    assert_eq!(row(&lockstep, "supervisor")[2], "other", "{lockstep}");
    let cfg = common::repo_root().join("deploy/realtime-chain.toml");
    let chain = print(&["--config", cfg.to_str().expect("utf-8")]);
    let (plant, est, att) = (
        row(&chain, "plant-sim"),
        row(&chain, "state-estimator"),
        row(&chain, "attitude-ctl"),
    );
    assert!(plant[1] == est[1] && est[1] == att[1], "{chain}");
    let prio = |r: &[String]| r[3].parse::<i32>().expect("a priority");
    assert!(
        prio(&plant) > prio(&att) && prio(&att) > prio(&est),
        "{chain}"
    );
    assert!(chain.contains("chain plan"), "{chain}");
    assert!(common::live_processes_with_arg(&prefix).is_empty());
}

/// RUST_LOG sets every process's level, iceoryx2's messages included; a bad one is said.
#[test]
fn rust_log_sets_the_level_of_every_process_and_of_iceoryx2() {
    let lines_of = |e: &Ensemble, level: &str| -> usize {
        std::fs::read_dir(e.run_dir.join("logs"))
            .expect("logs/")
            .map(|f| std::fs::read_to_string(f.unwrap().path()).unwrap())
            .map(|t| t.lines().filter(|l| l.contains(level)).count())
            .sum()
    };
    let fly = |e: &Ensemble, rust_log: &str| {
        let args = e.up_args(None, "1", &["--mode", "lockstep"]);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = e.command(&args).env("RUST_LOG", rust_log).output().unwrap();
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        out
    };
    let debug = Ensemble::new("log-debug");
    fly(&debug, "debug");
    // iceoryx2 says at debug level what it opens and creates, in each process's own file.
    let state = std::fs::read_to_string(debug.run_dir.join("logs/state-estimator.g1.log")).unwrap();
    assert!(state.lines().any(|l| l.contains(" DEBUG ")), "{state}");
    assert!(lines_of(&debug, " DEBUG ") > 20);

    let quiet = Ensemble::new("log-error");
    fly(&quiet, "error");
    assert_eq!(lines_of(&quiet, " DEBUG ") + lines_of(&quiet, " INFO "), 0);

    let bad = Ensemble::new("log-bad");
    let out = fly(&bad, "x===");
    assert!(String::from_utf8_lossy(&out.stderr).contains("RUST_LOG=\"x===\""));
}
