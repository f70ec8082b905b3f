//! End-to-end hot swap and fail-over (issue "Hot-swap a controller process while it flies").
//!
//! Lockstep (deterministic): fifteen scheduled swaps in the gusty wind-grasp scenario all
//! commit with no missed actuator cycle, and each adds at most 5 mm of position deviation
//! within 2 s beyond the same run without that swap (the counterfactual run is the same
//! scenario with only the swaps before it, which is byte-identical up to the flip); kill -9 of
//! the active attitude controller with a standby leaves a gap of at most 3 attitude periods;
//! without a standby the plant's fail-safe holds, descends and lands as configured.
//! Real time: swaps from the CLI commit; bad variants (crash at start-up, never ready, NaN
//! output) are aborted with the old controller still in control; a real kill -9 fails over.

mod common;

use std::path::Path;
use std::process::Command;
use std::sync::Mutex;
use std::time::{Duration, Instant};

use common::{active_pid, deploy, ensemble_file, exe, spawn_until_ready, status, Ensemble};
use serde_json::Value;

/// Real-time tests (and the heaviest lockstep one) share this machine's two cores: one at a
/// time.
static REALTIME: Mutex<()> = Mutex::new(());

/// Attitude period of every ensemble here, s.
const ATTITUDE_PERIOD_S: f64 = 0.002;

/// `text` with `lines` added at the top of its `[scenario]` table.
fn with_scenario(text: &str, lines: &str) -> String {
    assert!(text.contains("[scenario]\n"));
    text.replacen("[scenario]\n", &format!("[scenario]\n{lines}\n"), 1)
}

/// (t, position error) of a plant trace.
fn trace(path: &Path) -> Vec<(f64, [f64; 3])> {
    std::fs::read_to_string(path)
        .expect("trace")
        .lines()
        .filter_map(|l| serde_json::from_str::<Value>(l).ok())
        .filter(|v| v.get("t_s").is_some())
        .map(|v| {
            let e = &v["position_error_m"];
            (
                v["t_s"].as_f64().unwrap(),
                [
                    e[0].as_f64().unwrap(),
                    e[1].as_f64().unwrap(),
                    e[2].as_f64().unwrap(),
                ],
            )
        })
        .collect()
}

/// max |e(t) − ē| over [t0, t0 + 2 s], ē the mean error over the 0.5 s before t0 — the
/// plant's `max_position_deviation_m`.
fn deviation(points: &[(f64, [f64; 3])], t0: f64) -> f64 {
    let before: Vec<&[f64; 3]> = points
        .iter()
        .filter(|(t, _)| *t >= t0 - 0.5 && *t < t0)
        .map(|(_, e)| e)
        .collect();
    let n = before.len() as f64;
    let mean: Vec<f64> = (0..3)
        .map(|k| before.iter().map(|e| e[k]).sum::<f64>() / n)
        .collect();
    points
        .iter()
        .filter(|(t, _)| *t >= t0 && *t <= t0 + 2.0)
        .map(|(_, e)| {
            ((e[0] - mean[0]).powi(2) + (e[1] - mean[1]).powi(2) + (e[2] - mean[2]).powi(2)).sqrt()
        })
        .fold(0.0, f64::max)
}

/// The fifteen swaps: ten of the attitude loop alternating AF off/on and the σ = 99 / σ = 60
/// gains files, five of the position loop alternating the two gains files (AF on).
fn schedule() -> Vec<(f64, &'static str, &'static str)> {
    let attitude = ["af-off", "s60-af-on", "s60-af-off", "af-on"];
    let position = ["s60-af-on", "af-on"];
    let (mut a, mut p) = (0, 0);
    (0..15)
        .map(|i| {
            let t = 8.0 + 2.5 * i as f64;
            if i % 3 == 2 {
                p += 1;
                (t, "position", position[(p - 1) % 2])
            } else {
                a += 1;
                (t, "attitude", attitude[(a - 1) % 4])
            }
        })
        .collect()
}

fn swaps_line(swaps: &[(f64, &str, &str)]) -> String {
    let items: Vec<String> = swaps
        .iter()
        .map(|(t, r, v)| format!("{{ at_s = {t:.1}, role = \"{r}\", to = \"{v}\" }}"))
        .collect();
    format!("swaps = [{}]", items.join(", "))
}

/// Run the wind-grasp scenario in lockstep with the first `n` scheduled swaps, for
/// `duration` s; returns the run directory (trace, summary).
fn wind_run(tag: &str, n: usize, duration: f64) -> (Ensemble, Value) {
    let e = Ensemble::new(tag);
    let text = with_scenario(
        &deploy("wind-grasp.toml"),
        &format!("record_trace = true\n{}", swaps_line(&schedule()[..n])),
    );
    let cfg = ensemble_file(&e.run_dir.join("cfg"), "wind-swaps.toml", &text);
    let out = run(&e, &cfg, &duration.to_string(), &["--mode", "lockstep"]);
    assert!(
        out.status.success(),
        "{tag}: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s = e.summary();
    (e, s)
}

#[test]
fn fifteen_scheduled_swaps_in_the_wind_commit_without_a_bump() {
    // Two lockstep ensembles at a time fill both cores: keep the real-time tests away.
    let _cores = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let swaps = schedule();
    let (full, s) = wind_run("swap15", swaps.len(), 46.0);
    let records = s["swaps"].as_array().expect("swaps");
    assert_eq!(records.len(), 15, "{records:#?}");
    for (r, (t, role, to)) in records.iter().zip(&swaps) {
        assert_eq!(r["result"], "committed", "{r}");
        assert_eq!(r["role"], *role);
        assert_eq!(r["to_variant"], *to);
        assert!((r["committed_s"].as_f64().unwrap() - t).abs() < 1e-9, "{r}");
        assert_eq!(r["missed_actuator_cycles"], 0, "{r}");
        assert_eq!(r["window_complete"], true, "{r}");
    }
    assert_eq!(s["actuator"]["missed_cycles"], 0, "{}", s["actuator"]);
    let full_trace = trace(&full.run_dir.join("trace.jsonl"));

    // The counterfactual of swap k: the same run with only the swaps before it, two at a time.
    let mut worst: f64 = 0.0;
    for pair in (0..swaps.len()).collect::<Vec<_>>().chunks(2) {
        let runs: Vec<_> = pair
            .iter()
            .map(|&k| {
                std::thread::spawn(move || {
                    let t = schedule()[k].0;
                    let (e, _) = wind_run(&format!("swap15-cf{k}"), k, t + 2.5);
                    let tr = trace(&e.run_dir.join("trace.jsonl"));
                    (k, tr)
                })
            })
            .collect();
        for h in runs {
            let (k, cf) = h.join().expect("counterfactual run");
            let (t, role, to) = swaps[k];
            // Deterministic and no effect before the flip: identical up to it.
            let before_full: Vec<_> = full_trace.iter().filter(|(x, _)| *x < t).collect();
            let before_cf: Vec<_> = cf.iter().filter(|(x, _)| *x < t).collect();
            if let Some(i) = (0..before_full.len().max(before_cf.len()))
                .find(|&i| before_full.get(i) != before_cf.get(i))
            {
                panic!(
                    "swap {k} changed the flight before its flip at {t} s: first difference at \
                     sample {i} of {}/{}: with it {:?}, without it {:?}",
                    before_full.len(),
                    before_cf.len(),
                    before_full.get(i),
                    before_cf.get(i)
                );
            }
            let with = deviation(&full_trace, t);
            let without = deviation(&cf, t);
            let plant = records[k]["max_position_deviation_m"].as_f64().unwrap();
            // The plant's own figure (its 0.5 s window may differ by one sample at the edge).
            assert!((plant - with).abs() < 5e-4, "plant {plant} vs trace {with}");
            let added = with - without;
            println!(
                "swap {k:2} {role:8} → {to:10} at {t:4.1} s: deviation {:6.2} mm, without the swap {:6.2} mm, added {:+5.2} mm",
                with * 1e3,
                without * 1e3,
                added * 1e3
            );
            worst = worst.max(added);
        }
    }
    println!("largest added deviation: {:.2} mm", worst * 1e3);
    assert!(worst <= 0.005, "a swap added {:.2} mm", worst * 1e3);
}

#[test]
fn the_wind_grasp_scenario_with_swaps_and_a_kill_is_deterministic() {
    // Two attitude swaps, a position swap and a kill -9 of the attitude controller with its
    // restart: every generation joins the clock at a tick fixed by the sim clock, so three runs
    // give the same summary, every generation's cycle count included.
    let _cores = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let runs: Vec<Value> = (0..3)
        .map(|k| {
            let e = Ensemble::new(&format!("det-wind-{k}"));
            let text = with_scenario(&deploy("wind-grasp.toml"), &swaps_line(&schedule()[..3]));
            let cfg = ensemble_file(&e.run_dir.join("cfg"), "wind-det.toml", &text);
            let out = run(
                &e,
                &cfg,
                "18",
                &["--mode", "lockstep", "--kill-at", "15.0:attitude-ctl"],
            );
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            e.summary()
        })
        .collect();
    let a = &runs[0];
    assert_eq!(
        a["swaps"].as_array().map(Vec::len),
        Some(3),
        "{}",
        a["swaps"]
    );
    assert_eq!(a["failovers"].as_array().map(Vec::len), Some(1));
    let f = &a["failovers"][0];
    // The kill lands at its tick: the fail-over is recorded there, in sim time.
    let requested = f["requested_s"].as_f64().expect("requested_s");
    assert!((requested - 15.0).abs() < 1e-9, "{f}");
    let gens = a["processes"]["attitude-ctl"]["generations"]
        .as_array()
        .expect("generations");
    println!(
        "attitude generations: {}",
        serde_json::to_string(gens).unwrap()
    );
    assert!(gens.len() >= 6, "{gens:?}");
    for (k, other) in runs.iter().enumerate().skip(1) {
        assert_eq!(
            common::without_wall_time(a.clone()),
            common::without_wall_time(other.clone()),
            "run {k} differs from run 0"
        );
    }
}

#[test]
fn kill_9_of_the_active_attitude_controller_fails_over_to_its_standby() {
    // Lockstep: the gap is measured in sim time, whatever the host did meanwhile.
    let e = Ensemble::new("killstandby");
    let text = deploy("default.toml").replace("mode = \"realtime\"", "mode = \"lockstep\"");
    let cfg = ensemble_file(&e.run_dir.join("cfg"), "default.toml", &text);
    let out = run(&e, &cfg, "16", &["--kill-at", "10:attitude-ctl"]);
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("standby generation 2 took over"), "{log}");
    let s = e.summary();
    let f = &s["failovers"].as_array().expect("failovers")[0];
    println!("fail-over: {f}");
    assert_eq!(f["role"], "attitude");
    assert_eq!(f["from_generation"], 1);
    assert_eq!(f["to_generation"], 2);
    let gap_s = f["max_command_gap_ms"].as_f64().unwrap() * 1e-3;
    assert!(
        gap_s <= 3.0 * ATTITUDE_PERIOD_S + 1e-9,
        "gap {gap_s} s > 3 attitude periods"
    );
    let dev = f["max_position_deviation_m"].as_f64().unwrap();
    assert!(dev < 0.05, "deviation {dev} m");
    assert!(s["hover"]["position_error_m"]["max"].as_f64().unwrap() < 0.05);
    // A new standby was started per the restart policy.
    assert_eq!(
        s["processes"]["attitude-ctl"]["restarts"], 1,
        "{}",
        s["processes"]
    );
    assert!(e.live_children().is_empty());
}

#[test]
fn without_a_standby_the_plant_fail_safe_holds_then_lands() {
    let e = Ensemble::new("failsafe");
    let text = deploy("default.toml")
        .replace("mode = \"realtime\"", "mode = \"lockstep\"")
        .replace(
            "standby = true                         # a hot standby takes over at once if it dies",
            "standby = false",
        )
        .replace(
            "restart = \"on-failure\"                 # ... and a new standby",
            "restart = \"never\"                 # ... and a new standby",
        );
    assert!(text.contains("standby = false") && text.contains("restart = \"never\""));
    let cfg = ensemble_file(&e.run_dir.join("cfg"), "nostandby.toml", &text);
    let out = run(&e, &cfg, "20", &["--kill-at", "10:attitude-ctl"]);
    let log = String::from_utf8_lossy(&out.stderr);
    // The role was lost and the fail-safe landed the vehicle: the run's verdict is
    // failsafe_landed, exit 3 (under control, but not a flight that did its job).
    assert_eq!(out.status.code(), Some(3), "{log}");
    assert!(
        log.contains("the plant's actuator fail-safe is in control"),
        "{log}"
    );
    let s = e.summary();
    let fs = &s["failsafe"];
    println!("fail-safe: {fs}");
    assert_eq!(fs["phase"], "landed");
    let stopped = fs["commands_stopped_s"].as_f64().unwrap();
    let descent = fs["descent_started_s"].as_f64().unwrap();
    let landed = fs["landed_s"].as_f64().unwrap();
    let hold = fs["hold_s"].as_f64().unwrap();
    // The supervisor kills on the plant's heartbeat clock (10 Hz of sim time): a little late.
    assert!((10.0..10.5).contains(&stopped), "{fs}");
    assert!((descent - stopped - hold).abs() < 0.002, "{fs}");
    // 1.5 m at 0.5 m/s after the hold: about 3 s, plus the vertical loop settling.
    assert!((2.5..5.0).contains(&(landed - descent)), "{fs}");
    assert!(e.live_children().is_empty());
}

/// Run `e` to completion with `cfg`, `duration` and `extra` arguments.
fn run(e: &Ensemble, cfg: &Path, duration: &str, extra: &[&str]) -> std::process::Output {
    let args = e.up_args(Some(cfg), duration, extra);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    e.run(&args)
}

/// Start `e` in the background and wait until every process is ready.
/// The receiver has the rest of the supervisor's stderr; its reader keeps draining after the
/// receiver is dropped.
fn start(
    e: &mut Ensemble,
    cfg: Option<&Path>,
    duration: &str,
) -> std::sync::mpsc::Receiver<String> {
    let args = e.up_args(cfg, duration, &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    spawn_until_ready(e, &args, Duration::from_secs(60)).1
}

/// `aerograsp swap ROLE --to VARIANT --json` against `prefix`: (exit code, reply, stderr).
fn swap(prefix: &str, role: &str, to: &str) -> (i32, Value, String) {
    let out = Command::new(exe())
        .args(["swap", role, "--to", to, "--json", "--ensemble", prefix])
        .output()
        .expect("swap");
    let reply = serde_json::from_slice(&out.stdout).unwrap_or(Value::Null);
    (
        out.status.code().unwrap_or(-1),
        reply,
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

fn wait_for_exit(e: &mut Ensemble, limit: Duration) -> i32 {
    let deadline = Instant::now() + limit;
    loop {
        if let Some(st) = e.child.as_mut().unwrap().try_wait().expect("wait") {
            return st.code().unwrap_or(-1);
        }
        assert!(Instant::now() < deadline, "supervisor kept running");
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn swaps_from_the_cli_commit_in_real_time_and_status_reports_them() {
    let _rt = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut e = Ensemble::new("cliswap");
    start(&mut e, None, "26");
    std::thread::sleep(Duration::from_secs(7));
    let s = status(&e.prefix);
    // The contract of `status --json`.
    for p in s["processes"].as_array().unwrap() {
        for k in ["name", "role", "generation", "pid", "active"] {
            assert!(p.get(k).is_some(), "{k} missing in {p}");
        }
    }
    for role in ["attitude", "position"] {
        let r = &s["roles"][role];
        assert_eq!(r["active"], "hinf", "{r}");
        assert!(r["variants"].as_array().unwrap().len() >= 2, "{r}");
    }
    assert_eq!(
        s["roles"]["attitude"]["standby"].as_array().unwrap().len(),
        1
    );
    for (role, to) in [
        ("attitude", "hinf-af"),
        ("position", "hinf-af"),
        ("attitude", "hinf-s60"),
        ("position", "hinf"),
        ("attitude", "hinf"),
    ] {
        let (code, reply, err) = swap(&e.prefix, role, to);
        assert_eq!(code, 0, "{role} → {to}: {err} {reply}");
        assert_eq!(reply["result"], "committed");
        let now = status(&e.prefix);
        assert_eq!(now["roles"][role]["active"], to, "{now}");
        std::thread::sleep(Duration::from_millis(700));
    }
    let code = wait_for_exit(&mut e, Duration::from_secs(60));
    assert_eq!(code, 0);
    let s = e.summary();
    let swaps = s["swaps"].as_array().unwrap();
    assert_eq!(swaps.len(), 5);
    for r in swaps {
        println!(
            "{} → {}: handover {:.1} ms, missed actuator cycles {}, max gap {} ms, max deviation {:.2} mm",
            r["role"],
            r["to_variant"],
            r["handover_ms"].as_f64().unwrap(),
            r["missed_actuator_cycles"],
            r["max_command_gap_ms"],
            r["max_position_deviation_m"].as_f64().unwrap() * 1e3
        );
        assert_eq!(r["result"], "committed");
        // Real time on a shared 2-core machine: bounded, not zero (see the issue note).
        assert!(
            r["max_position_deviation_m"].as_f64().unwrap() < 0.05,
            "{r}"
        );
    }
    println!(
        "whole run: {} missed actuator cycles, longest gap {} ms",
        s["actuator"]["missed_cycles"], s["actuator"]["max_command_gap_ms"]
    );
    assert!(e.live_children().is_empty());
}

#[test]
fn bad_variants_are_aborted_and_the_old_controller_keeps_flying() {
    let _rt = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut e = Ensemble::new("badswap");
    let text = deploy("default.toml").replace("ready_timeout_s = 5.0", "ready_timeout_s = 2.0")
        + r#"
[[variant]]
role = "attitude"
name = "crashes"
command = ["sh", "-c", "echo 'this controller crashes at start-up' >&2; exit 3"]

[[variant]]
role = "attitude"
name = "never-ready"
command = ["sh", "-c", "exec sleep 3600"]

[[variant]]
role = "attitude"
name = "nan"
fault = "nan-output"
"#;
    let cfg = ensemble_file(&e.run_dir.join("cfg"), "bad.toml", &text);
    let log = start(&mut e, Some(&cfg), "22");
    std::thread::sleep(Duration::from_secs(7));
    let pid_before = active_pid(&status(&e.prefix), "attitude");
    for (to, why) in [
        ("crashes", "exited during start-up"),
        ("never-ready", "not ready within 2 s"),
        ("nan", "invalid output"),
    ] {
        let (code, reply, err) = swap(&e.prefix, "attitude", to);
        println!("swap to {to}: exit {code}, {}", reply["reason"]);
        assert_eq!(code, 1, "{to}: {err}");
        assert_eq!(reply["result"], "aborted");
        assert!(reply["reason"].as_str().unwrap().contains(why), "{reply}");
        let s = status(&e.prefix);
        assert_eq!(active_pid(&s, "attitude"), pid_before, "{s}");
        assert_eq!(s["roles"]["attitude"]["active_generation"], 1);
    }
    // Unknown names are refused without starting anything.
    let (code, reply, _) = swap(&e.prefix, "attitude", "no-such-variant");
    assert_eq!((code, reply["result"].as_str()), (1, Some("refused")));
    let (code, _, _) = swap(&e.prefix, "no-such-role", "hinf");
    assert_eq!(code, 1);
    let code = wait_for_exit(&mut e, Duration::from_secs(60));
    let lines: Vec<String> = log
        .try_iter()
        .filter(|l| l.starts_with("aerograsp"))
        .collect();
    assert_eq!(code, 0, "{lines:#?}");
    let s = e.summary();
    let max = s["hover"]["position_error_m"]["max"].as_f64().unwrap();
    println!("hover max error over the run's window: {:.2} mm", max * 1e3);
    assert!(max < 0.05, "{}", s["hover"]);
    assert_eq!(s["processes"]["attitude-ctl"]["generation"], 1);
    // Nothing of the aborted ones is left (the `sleep` included).
    assert!(e.live_children().is_empty(), "{:?}", e.live_children());
}

#[test]
fn a_real_kill_9_in_real_time_fails_over() {
    let _rt = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut e = Ensemble::new("rtkill");
    start(&mut e, None, "16");
    std::thread::sleep(Duration::from_secs(8));
    let victim = active_pid(&status(&e.prefix), "attitude");
    // SAFETY: SIGKILL to a child of the ensemble we started.
    unsafe {
        libc::kill(victim as i32, libc::SIGKILL);
    }
    std::thread::sleep(Duration::from_secs(1));
    let s = status(&e.prefix);
    assert_ne!(active_pid(&s, "attitude"), victim);
    assert_eq!(wait_for_exit(&mut e, Duration::from_secs(60)), 0);
    let s = e.summary();
    let f = &s["failovers"][0];
    let gap_ms = f["max_command_gap_ms"].as_f64().unwrap();
    println!(
        "real-time fail-over: detected → flipped {:.3} ms, longest actuator gap {gap_ms} ms ({} missed cycles in the window), max deviation {:.2} mm",
        f["handover_ms"].as_f64().unwrap(),
        f["missed_actuator_cycles"],
        f["max_position_deviation_m"].as_f64().unwrap() * 1e3
    );
    // The bound a shared 2-core VM holds (its own wake-ups reach several ms); lockstep above
    // checks the protocol's 3 periods.
    assert!(gap_ms < 50.0, "{f}");
    assert!(
        f["max_position_deviation_m"].as_f64().unwrap() < 0.05,
        "{f}"
    );
    assert!(e.live_children().is_empty());
}

#[test]
fn a_controller_missing_its_deadlines_is_replaced_by_its_fallback_standby() {
    let _rt = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut e = Ensemble::new("misses");
    // SCHED_FIFO, as a deadline policy wants: under SCHED_OTHER on a loaded 2-core machine (the
    // lockstep tests of this file run beside it) a healthy controller misses 50 deadlines in a
    // second too, and is failed over as well (README, "Faults").
    let text = deploy("default.toml")
        .replace(
            "standby = true                         # a hot standby takes over at once if it dies",
            "standby = true\nstandby_variant = \"hinf\"\non_miss = \"fail-over\"\nmiss_limit = 50",
        )
        .replace(
            "sched = \"other\"                        #",
            "sched = \"fifo\" #",
        )
        + r#"
[supervisor]
sched = "fifo"
priority = 88
[[variant]]
role = "attitude"
name = "overruns"
fault = "overrun"
fault_at_s = 10.0
"#;
    assert!(text.contains("standby_variant = \"hinf\""));
    assert!(text.contains("sched = \"fifo\" #"));
    let cfg = ensemble_file(&e.run_dir.join("cfg"), "misses.toml", &text);
    start(&mut e, Some(&cfg), "16");
    std::thread::sleep(Duration::from_secs(6));
    let (code, reply, err) = swap(&e.prefix, "attitude", "overruns");
    assert_eq!(code, 0, "{err} {reply}");
    // The fixed fallback standby was not replaced by the swap.
    let s = status(&e.prefix);
    let standby: Vec<&Value> = s["processes"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|p| p["role"] == "attitude" && p["state"] == "standby")
        .collect();
    assert_eq!(standby.len(), 1, "{s}");
    assert_eq!(standby[0]["variant"], "hinf");
    assert_eq!(wait_for_exit(&mut e, Duration::from_secs(60)), 0);
    let s = e.summary();
    // The generation the swap put in control is the one that overruns from 10 s. On a loaded
    // 2-core machine the nominal controller (before the swap, or the standby after it) can
    // also miss 50 deadlines in a second and be failed over by the same policy: those are
    // printed, not failures.
    let overrunning = s["swaps"][0]["to_generation"]
        .as_u64()
        .expect("swap committed");
    let failovers = s["failovers"].as_array().expect("failovers");
    for f in failovers {
        println!("deadline fail-over: {f}");
    }
    let f = failovers
        .iter()
        .find(|f| f["from_generation"].as_u64() == Some(overrunning))
        .unwrap_or_else(|| panic!("no fail-over of generation {overrunning}: {failovers:?}"));
    assert!(
        f["cause"]
            .as_str()
            .unwrap()
            .contains("missed more than 50 deadlines"),
        "{f}"
    );
    let t = f["committed_s"].as_f64().unwrap();
    assert!((10.0..13.0).contains(&t), "{f}");
    assert!(
        f["max_position_deviation_m"].as_f64().unwrap() < 0.05,
        "{f}"
    );
    assert_eq!(s["processes"]["attitude-ctl"]["variant"], "hinf");
    assert!(e.live_children().is_empty());
}

#[test]
fn the_fifteen_swaps_from_the_cli_commit_in_real_time_in_the_wind() {
    let _rt = REALTIME.lock().unwrap_or_else(|e| e.into_inner());
    let mut e = Ensemble::new("cliwind");
    let cfg = ensemble_file(
        &e.run_dir.join("cfg"),
        "wind-grasp.toml",
        &deploy("wind-grasp.toml"),
    );
    start(&mut e, Some(&cfg), "46");
    // After take-off, one swap about every 2.5 s (each waits for its commit), so that the
    // [−0.5 s, +2 s] windows of the summary do not overlap.
    std::thread::sleep(Duration::from_secs(7));
    for (_, role, to) in schedule() {
        let (code, reply, err) = swap(&e.prefix, role, to);
        assert_eq!(code, 0, "{role} → {to}: {err} {reply}");
        std::thread::sleep(Duration::from_millis(2400));
    }
    assert_eq!(wait_for_exit(&mut e, Duration::from_secs(90)), 0);
    let s = e.summary();
    let swaps = s["swaps"].as_array().unwrap();
    assert_eq!(swaps.len(), 15);
    let mut missed = 0;
    for r in swaps {
        assert_eq!(r["result"], "committed", "{r}");
        missed += r["missed_actuator_cycles"].as_u64().unwrap_or(0);
        println!(
            "{:8} → {:10} at {:6.2} s: handover {:6.1} ms, missed {}, max gap {:.0} ms",
            r["role"].as_str().unwrap(),
            r["to_variant"].as_str().unwrap(),
            r["committed_s"].as_f64().unwrap(),
            r["handover_ms"].as_f64().unwrap(),
            r["missed_actuator_cycles"],
            r["max_command_gap_ms"].as_f64().unwrap_or(0.0)
        );
        // The gusts move it by up to ~6 cm within 2 s anyway (lockstep test above).
        assert!(r["max_position_deviation_m"].as_f64().unwrap() < 0.1, "{r}");
    }
    // Not asserted (a shared 2-core VM): the note compares them with a run without swaps.
    println!(
        "missed actuator cycles within the swap windows: {missed}; whole run: {} (longest gap {} ms)",
        s["actuator"]["missed_cycles"], s["actuator"]["max_command_gap_ms"]
    );
    assert!(e.live_children().is_empty());
}
