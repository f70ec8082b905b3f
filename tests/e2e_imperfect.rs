//! End-to-end, at small scale: the rate experiment's imperfect vehicle (MODEL.md §8) and its
//! two grasp policies. Each test flies the experiment in lockstep (deterministic for a seed), so
//! the outcomes pinned here are what these seeds do, not what a noisy machine allows.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;

use common::unique_prefix;
use serde_json::Value;

/// A fresh output folder for a test, removed when the test ends (also when it fails).
struct Out(PathBuf);

impl Out {
    fn new(prefix: &str) -> Self {
        let p = std::env::temp_dir().join("aerograsp-e2e").join(prefix);
        let _ = std::fs::remove_dir_all(&p);
        Self(p)
    }
}

impl Drop for Out {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `experiment wind-grasp ARGS` into `out`; its arms' summaries.
fn experiment(out: &Path, prefix: &str, args: &[&str], code: i32) -> Vec<Value> {
    common::wind_grasp(out, prefix, args, code).0
}

fn f(v: &Value) -> f64 {
    v.as_f64().unwrap_or_else(|| panic!("not a number: {v}"))
}

/// The paper's trial on the imperfect vehicle (seed 17, the fan's phase drawn from the seed):
/// without AF the target leaves Ω during the reach and the trial fails with that cause; with AF
/// the object is caught within 2 s of the scheduled start and carried. Both arms fly the same
/// drawn plant, inside MODEL.md §8's bounds, and carry the 0.3 kg object from the catch on.
#[test]
fn a_scheduled_trial_fails_without_af_and_succeeds_with_it_on_the_imperfect_vehicle() {
    let prefix = unique_prefix("imp-sched");
    let out = Out::new(&prefix);
    let arms = experiment(
        &out.0,
        &prefix,
        &[
            "--imperfect",
            "--seed",
            "17",
            "--duration",
            "30",
            "--set",
            "arm_ctl.grasp_policy=scheduled",
            "--set",
            "wind.fan.seeded_start_phase=true",
        ],
        0,
    );
    let (off, on) = (&arms[0], &arms[1]);
    assert_eq!(
        (off["af"].as_bool(), on["af"].as_bool()),
        (Some(false), Some(true))
    );
    for a in [off, on] {
        assert_eq!(a["grasp_policy"], "scheduled");
        assert_eq!(a["imperfect"], true);
    }
    assert_eq!(off["grasp_succeeded"], false, "{off}");
    assert_eq!(off["grasp_fail_reason"], "target_left_workspace");
    assert!(off["time_to_grasp_s"].is_null());
    assert!(f(&off["grasp_window"]["target_in_workspace_fraction"]) < 1.0);
    assert_eq!(on["grasp_succeeded"], true, "{on}");
    assert!(on["grasp_fail_reason"].is_null());
    let t = f(&on["time_to_grasp_s"]);
    assert!(t > 0.0 && t < 2.0, "time to grasp {t}");
    assert_eq!(f(&on["grasp_window"]["target_in_workspace_fraction"]), 1.0);
    // Position and Ω over one window per arm: grasp start → catch (with AF), → the end of the
    // flight (the failed trial without it).
    let window = |a: &Value| {
        [
            f(&a["grasp_window"]["window_s"][0]),
            f(&a["grasp_window"]["window_s"][1]),
        ]
    };
    assert_eq!(window(off), [20.0, 30.0]);
    let [start, end] = window(on);
    assert_eq!(start, 20.0);
    assert!(
        (end - (20.0 + t)).abs() < 1e-9,
        "window ends at the catch: {end}"
    );
    // The drawn plant: inside the bounds, the same for both arms of the seed.
    let m = &off["plant"]["mismatch"];
    assert_eq!(*m, on["plant"]["mismatch"]);
    assert!((0.9..=1.1).contains(&f(&m["hex_mass_ratio"])), "{m}");
    for i in 0..3 {
        assert!((0.8..=1.2).contains(&f(&m["hex_inertia_ratio"][i])));
        assert!(f(&m["hex_com_offset_m"][i]).abs() <= 0.02);
    }
    for k in ["thrust_scale", "torque_scale"] {
        let v = m[k].as_array().unwrap();
        assert_eq!(v.len(), 6);
        assert!(
            v.iter().all(|s| (0.95..=1.05).contains(&f(s))),
            "{k}: {v:?}"
        );
        assert!(v.iter().any(|s| f(s) != 1.0), "{k} drawn");
    }
    assert!((0.03..=0.06).contains(&f(&m["motor_time_constant_s"])));
    // The object rides at the tool after the catch.
    assert_eq!(f(&on["plant"]["object_mass_kg"]), 0.3);
    assert_eq!(f(&on["plant"]["payload_at_end_kg"]), 0.3);
    assert_eq!(f(&off["plant"]["payload_at_end_kg"]), 0.0);
    assert!(f(&on["lift"]["position_error_rms_m"]) > 0.0);
    // Figure 11's analogue is drawn for both arms.
    let png = std::fs::read(out.0.join("fig11_grasp_moment.png")).expect("fig11");
    assert!(png.starts_with(b"\x89PNG"));
}

/// The fan 30° off the arm's plane (nominal plant): the arm's drag gives a yaw moment, a yaw
/// error that grows against the in-plane fan, and AF at least halves it (MODEL.md §7.4). The
/// nominal plant reports no mismatch and no object.
#[test]
fn the_fan_off_the_arm_s_plane_gives_a_yaw_error_af_halves() {
    let prefix = unique_prefix("imp-yaw");
    let out = Out::new(&prefix);
    let base = ["--seed", "1", "--duration", "30", "--no-plots"];
    let off_plane = experiment(
        &out.0.join("30"),
        &prefix,
        &[&base[..], &["--set", "wind.fan.azimuth_deg=30"]].concat(),
        0,
    );
    let in_plane = experiment(
        &out.0.join("0"),
        &prefix,
        &[&base[..], &["--af", "off"]].concat(),
        0,
    );
    let yaw = |a: &Value| f(&a["yaw_error_rad"]["mean_abs"]);
    let (off, on) = (&off_plane[0], &off_plane[1]);
    assert!(
        yaw(on) <= 0.5 * yaw(off),
        "yaw mean |e| {} (AF) against {} (no AF)",
        yaw(on),
        yaw(off)
    );
    assert!(
        yaw(off) > 2.0 * yaw(&in_plane[0]),
        "off-plane {} against in-plane {}",
        yaw(off),
        yaw(&in_plane[0])
    );
    assert!(off["plant"]["mismatch"].is_null());
    assert_eq!(f(&off["plant"]["object_mass_kg"]), 0.0);
    assert_eq!(off["grasp_policy"], "opportunistic");
}

/// A sensed target: arm-ctl sees it through the motion-capture path and judges the hold from
/// what it senses. With the default tolerances the grasp succeeds; with a hold tolerance
/// nothing sensed can meet, arm-ctl never believes it holds the object, even though the plant
/// caught it, and the grasp fails as missed: the plant's flag is not what arm-ctl acts on.
#[test]
fn a_sensed_target_is_held_only_when_arm_ctl_senses_the_hold() {
    let prefix = unique_prefix("imp-sensed");
    let out = Out::new(&prefix);
    let base = [
        "--seed",
        "1",
        "--af",
        "on",
        "--duration",
        "30",
        "--no-plots",
        "--set",
        "target.sensed=true",
    ];
    let sensed = experiment(&out.0.join("a"), &prefix, &base, 0);
    assert_eq!(sensed[0]["grasp_succeeded"], true, "{}", sensed[0]);
    let strict = experiment(
        &out.0.join("b"),
        &prefix,
        &[
            &base[..],
            &["--set", "arm_ctl.grasp.held_distance_m=0.00001"],
        ]
        .concat(),
        0,
    );
    assert_eq!(strict[0]["grasp_succeeded"], false);
    assert_eq!(
        strict[0]["grasp_fail_reason"], "grasp_missed",
        "{}",
        strict[0]
    );
}

/// The rate experiment at small scale: two seeds, both policies, both arms. Its rate.json is
/// recomputed from its two sweeps by scipy (Wilson) and numpy (percentiles, means).
#[test]
fn wind_grasp_rate_is_what_its_sweeps_say() {
    let prefix = unique_prefix("imp-rate");
    let out = Out::new(&prefix);
    let o = Command::new(common::exe())
        .args([
            "experiment",
            "wind-grasp-rate",
            "--seeds",
            "2",
            "--duration",
            "25",
            "--jobs",
            "2",
            "--quiet",
            "--out",
        ])
        .arg(&out.0)
        .output()
        .expect("spawn");
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(matches!(o.status.code(), Some(0) | Some(3)), "{stderr}");
    let table = String::from_utf8_lossy(&o.stdout);
    assert!(
        table.contains("grasp success") && table.contains("scheduled"),
        "{table}"
    );
    let rate: Value =
        serde_json::from_str(&std::fs::read_to_string(out.0.join("rate.json")).unwrap()).unwrap();
    let entries = rate["entries"].as_array().unwrap();
    assert_eq!(entries.len(), 4, "{rate}");
    for (e, (policy, af)) in entries.iter().zip([
        ("opportunistic", false),
        ("opportunistic", true),
        ("scheduled", false),
        ("scheduled", true),
    ]) {
        assert_eq!(
            (e["policy"].as_str(), e["af"].as_bool()),
            (Some(policy), Some(af))
        );
        assert_eq!(e["runs"], 2, "{e}");
    }
    let check = Command::new(common::python())
        .arg(common::repo_root().join("tests/python/check_rate.py"))
        .arg(&out.0)
        .output()
        .expect("python");
    let report = String::from_utf8_lossy(&check.stdout);
    assert!(
        check.status.success(),
        "{report}{}",
        String::from_utf8_lossy(&check.stderr)
    );
    assert!(report.contains("\"problems\": []"), "{report}");
    for file in ["rate.png", "fig11_grasp_moment.png"] {
        let png = std::fs::read(out.0.join(file)).expect(file);
        assert!(png.starts_with(b"\x89PNG"), "{file}");
    }
}
