//! End-to-end: the paper's experiment in lockstep (shorter than the README's full run), checked
//! against MODEL.md §7's criteria as far as this physics holds them (see the issue note for the
//! one it does not: without AF the grasp still succeeds in a fan lull).

mod common;

use std::path::Path;
use std::process::Command;

use common::{live_processes_with_arg, unique_prefix};
use serde_json::Value;

const MASS_KG: f64 = 4.5;
const K_P: f64 = 5.656854249492381;

fn run(out: &Path, prefix: &str, extra: &[&str]) -> Vec<Value> {
    let (arms, table) = common::wind_grasp(out, prefix, extra, 0);
    if extra.iter().all(|a| *a != "on" && *a != "off") {
        assert!(
            table.contains("x (mm)") && table.contains("ψ"),
            "table: {table}"
        );
    }
    for png in ["fig7_wind.png", "fig8_position.png", "fig10_workspace.png"] {
        let b = std::fs::read(out.join(png)).expect(png);
        assert!(b.starts_with(b"\x89PNG"), "{png}");
    }
    arms
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// Mean along-wind drag force over the window, from the wind the plant recorded (MODEL.md §5:
/// ½ρ·C_D·A·|v|v + k_lin·v, the vehicle nearly still).
fn mean_drag_x(trace: &Path, t0: f64) -> f64 {
    let text = std::fs::read_to_string(trace).expect("trace");
    let mut sum = 0.0;
    let mut n = 0.0;
    for line in text.lines().skip(1) {
        let v: Value = serde_json::from_str(line).expect("trace line");
        if f(&v["t_s"]) < t0 {
            continue;
        }
        let w = f(&v["wind_mps"][0]);
        sum += 0.5 * 1.225 * 0.11 * w.abs() * w + 0.2 * w;
        n += 1.0;
    }
    sum / n
}

fn check_criteria(arms: &[Value], out: &Path, label: &str) {
    let (no, af) = (&arms[0], &arms[1]);
    assert_eq!(no["af"], false);
    assert_eq!(af["af"], true);
    let keys = [
        "af",
        "seed",
        "wind_axis",
        "latency_ms",
        "position_error_m",
        "yaw_error_rad",
        "target_in_workspace_fraction",
        "workspace_exits",
        "fan_cycles",
        "grasp_succeeded",
        "wind_mean_mps",
        "wind_std_mps",
    ];
    for k in keys {
        assert!(af.get(k).is_some(), "{label}: key {k} missing");
    }
    let e = |a: &Value, stat: &str, axis: usize| f(&a["position_error_m"][stat][axis]);
    println!(
        "{label}: along-wind mean |e| {:.1} -> {:.1} mm, std {:.1} -> {:.1} mm, AF rms {:.1} mm, max {:.1} mm",
        e(no, "mean_abs", 0) * 1e3,
        e(af, "mean_abs", 0) * 1e3,
        e(no, "std_abs", 0) * 1e3,
        e(af, "std_abs", 0) * 1e3,
        e(af, "rms", 0) * 1e3,
        e(af, "max", 0) * 1e3
    );
    // 1. Along the wind (x): mean |e| with AF <= 1/3, std <= 1/2 of without.
    assert!(
        e(af, "mean_abs", 0) <= e(no, "mean_abs", 0) / 3.0,
        "{label}: mean ratio"
    );
    assert!(
        e(af, "std_abs", 0) <= e(no, "std_abs", 0) / 2.0,
        "{label}: std ratio"
    );
    // 2. With AF: RMS <= 3 cm, max <= 7 cm; without: mean offset within ±30 % of F/(m k_p).
    assert!(e(af, "rms", 0) <= 0.03, "{label}: AF rms");
    assert!(e(af, "max", 0) <= 0.07, "{label}: AF max");
    let t0 = f(&no["window_s"][0]);
    let force = mean_drag_x(&out.join("af-off").join("trace.jsonl"), t0);
    let expected = force / (MASS_KG * K_P);
    let mean = f(&no["position_error_m"]["mean"][0]);
    println!(
        "{label}: no-AF mean offset {:.1} mm, F/(m k_p) = {:.1} mm",
        mean * 1e3,
        expected * 1e3
    );
    assert!(
        (mean - expected).abs() <= 0.3 * expected.abs(),
        "{label}: offset {mean} vs {expected}"
    );
    // 3. With AF the target stays in Ω and the grasp succeeds; without, it leaves Ω in every
    //    fan cycle of the window.
    assert_eq!(
        f(&af["target_in_workspace_fraction"]),
        1.0,
        "{label}: AF Ω fraction"
    );
    assert_eq!(af["grasp_succeeded"], true, "{label}: AF grasp");
    let cycles = no["fan_cycles_detected_in_workspace_window"]
        .as_u64()
        .expect("fan cycles");
    assert!(cycles >= 1, "{label}: no fan cycle in the window");
    assert_eq!(
        no["fan_cycles_with_target_outside_in_workspace_window"].as_u64(),
        Some(cycles),
        "{label}: target outside Ω in every fan cycle without AF"
    );
    assert!(f(&no["target_in_workspace_fraction"]) < 1.0);
    // 4. Cross-wind and altitude no more than 20 % worse with AF.
    for axis in [1, 2] {
        assert!(
            e(af, "mean_abs", axis) <= 1.2 * e(no, "mean_abs", axis),
            "{label}: axis {axis} worse with AF"
        );
    }
}

#[test]
fn wind_grasp_meets_the_papers_criteria_at_10_and_30_ms() {
    for latency in ["10", "30"] {
        let prefix = unique_prefix(&format!("exp{latency}"));
        let out = std::env::temp_dir().join("aerograsp-e2e").join(&prefix);
        let _ = std::fs::remove_dir_all(&out);
        let arms = run(
            &out,
            &prefix,
            &["--duration", "40", "--latency-ms", latency],
        );
        assert_eq!(arms.len(), 2);
        assert_eq!(
            f(&arms[1]["latency_ms"]),
            latency.parse::<f64>().expect("number")
        );
        check_criteria(&arms, &out, &format!("latency {latency} ms"));
        let _ = std::fs::remove_dir_all(&out);
    }
}

#[test]
fn the_wind_has_the_scenarios_mean_and_deviation() {
    // 6. Over 300 s (30 fan cycles) the wind the plant produced matches the scenario within 5 %.
    let prefix = unique_prefix("exp-wind");
    let out = std::env::temp_dir().join("aerograsp-e2e").join(&prefix);
    let _ = std::fs::remove_dir_all(&out);
    let arms = run(&out, &prefix, &["--duration", "300", "--af", "on"]);
    let a = &arms[0];
    let (mean, std) = (f(&a["wind_mean_mps"]), f(&a["wind_std_mps"]));
    println!("wind over the window: {mean:.3} ± {std:.3} m/s");
    assert!((mean - 6.54).abs() <= 0.05 * 6.54, "mean {mean}");
    assert!((std - 1.5265).abs() <= 0.05 * 1.5265, "std {std}");
    // The same flight, 30 000 cycles of the slowest service (100 Hz) and of every other one
    // more: no service's code allocates in a cycle (iceoryx2's own allocations are counted
    // apart).
    let flight: Value = serde_json::from_str(
        &std::fs::read_to_string(out.join("af-on").join("flight-summary.json")).expect("summary"),
    )
    .expect("json");
    common::assert_no_cycle_allocations(&flight, 30_000);
    let _ = std::fs::remove_dir_all(&out);
}

/// Found in a 100-seed sweep (README, "Sweeps"): seed 59's AF-on flight was lost in its take-off
/// (the tilt passed control.tilt_max_rad at 4.22 s). The cause was the disturbance observer told
/// the ν2 the attitude loop asked for while the mixer gave up yaw: it read the shortfall as a
/// disturbance, and its AF term (yaw 350 rad/s² by 4.2 s, the translational one past 500 m/s²,
/// which both loops then refused every cycle) wound the vehicle over. The loops now report the ν
/// the rotors and guards actually give. Pinned: the AF-on flight holds like its AF-off twin
/// (degraded only by the estimator's 49 refusals, as both arms of every seed), and no loop
/// refuses an input.
#[test]
fn seed_59_holds_its_af_on_take_off_now_that_saturation_is_not_read_as_a_disturbance() {
    let prefix = unique_prefix("exp-seed59");
    let out = std::env::temp_dir().join("aerograsp-e2e").join(&prefix);
    let _ = std::fs::remove_dir_all(&out);
    let o = Command::new(common::exe())
        .args([
            "experiment",
            "wind-grasp",
            "--quiet",
            "--no-plots",
            "--seed",
            "59",
            "--duration",
            "25",
            "--prefix",
            &prefix,
            "--out",
        ])
        .arg(&out)
        .output()
        .expect("spawn");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(0), "{stderr}");
    let arm = |tag: &str| -> Value {
        serde_json::from_str(
            &std::fs::read_to_string(out.join(tag).join("flight-summary.json")).expect(tag),
        )
        .expect("json")
    };
    for tag in ["af-off", "af-on"] {
        let s = arm(tag);
        assert_eq!(s["flight"]["outcome"], "degraded", "{tag}: {}", s["flight"]);
        assert_eq!(
            s["flight"]["reasons"],
            serde_json::json!(["state-estimator rejected 49 sample(s)"]),
            "{tag}"
        );
        for (name, p) in s["processes"].as_object().unwrap() {
            if name != "state-estimator" {
                assert_eq!(p["rejected_samples"], 0, "{tag}: {name}: {p}");
            }
        }
    }
    assert!(live_processes_with_arg(&prefix).is_empty());
    let _ = std::fs::remove_dir_all(&out);
}
