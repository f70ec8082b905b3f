//! The paper's claim as a rate (`aerograsp experiment wind-grasp-rate`): from the entries of
//! the sweeps' `sweep.json` (one per seed and arm), per AF arm and grasp policy, the grasp
//! success rate with its Wilson 95 % interval, the time to grasp, and position, yaw and Ω
//! figures averaged over the runs, every one of them over the same window of each run (grasp
//! start → catch, or the end of the flight).

use std::collections::BTreeMap;

use serde::Serialize;
use serde_json::Value;

use crate::sweep::rate_stats;

/// p50 and p90 of the time from the grasp's start to the catch, over the successful runs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct TimeToGrasp {
    pub p50: Option<f64>,
    pub p90: Option<f64>,
}

/// One arm × policy of the rate table (`rate.json`'s entries).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RateEntry {
    pub af: bool,
    pub policy: String,
    /// Runs that flew and were judged.
    pub runs: usize,
    pub successes: usize,
    pub success_rate: f64,
    pub wilson95: [f64; 2],
    pub time_to_grasp_s: TimeToGrasp,
    /// Means over the runs of each run's grasp-window figure.
    pub along_wind_mean_abs_m: Option<f64>,
    pub along_wind_std_abs_m: Option<f64>,
    pub yaw_mean_abs_rad: Option<f64>,
    pub target_in_workspace_fraction: Option<f64>,
    /// Why the failed grasps failed (`grasp_fail_reason`, or the final phase when none).
    pub failures: BTreeMap<String, usize>,
    /// Runs of this policy that did not finish (no summary): kept out of the rate, never
    /// dropped from the count.
    pub runs_not_completed: usize,
}

/// The `q`-quantile (0–1) of `x` by linear interpolation between order statistics.
pub fn quantile(x: &[f64], q: f64) -> Option<f64> {
    let mut v: Vec<f64> = x.iter().copied().filter(|v| v.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let pos = q.clamp(0.0, 1.0) * (v.len() - 1) as f64;
    let (lo, hi) = (pos.floor() as usize, pos.ceil() as usize);
    Some(v[lo] + (v[hi] - v[lo]) * (pos - lo as f64))
}

fn mean(x: &[f64]) -> Option<f64> {
    let v: Vec<f64> = x.iter().copied().filter(|v| v.is_finite()).collect();
    (!v.is_empty()).then(|| v.iter().sum::<f64>() / v.len() as f64)
}

/// The entries of one policy's sweep (`runs` of its sweep.json): one per AF arm present, AF
/// off first. `not_completed` is the sweep's count of runs that left no summary.
pub fn rate_entries(policy: &str, runs: &[Value], not_completed: usize) -> Vec<RateEntry> {
    let mut out = Vec::new();
    for af in [false, true] {
        let arm: Vec<&Value> = runs
            .iter()
            .filter(|r| r["ok"] == Value::Bool(true) && r["af"] == Value::Bool(af))
            .collect();
        if arm.is_empty() && not_completed == 0 {
            continue;
        }
        let succeeded = |r: &&&Value| r["grasp_succeeded"] == Value::Bool(true);
        let successes = arm.iter().filter(succeeded).count();
        let times: Vec<f64> = arm
            .iter()
            .filter(succeeded)
            .filter_map(|r| r["time_to_grasp_s"].as_f64())
            .collect();
        let window = |key: &str| -> Option<f64> {
            let v: Vec<f64> = arm
                .iter()
                .filter_map(|r| r["grasp_window"][key].as_f64())
                .collect();
            mean(&v)
        };
        let mut failures = BTreeMap::new();
        for r in arm.iter().filter(|r| !succeeded(r)) {
            let why = r["grasp_fail_reason"]
                .as_str()
                .or_else(|| r["final_grasp_phase"].as_str())
                .unwrap_or("unknown")
                .to_string();
            *failures.entry(why).or_insert(0) += 1;
        }
        let stats = rate_stats(successes, arm.len());
        out.push(RateEntry {
            af,
            policy: policy.to_string(),
            runs: arm.len(),
            successes,
            success_rate: stats.map_or(f64::NAN, |s| s.rate),
            wilson95: stats.map_or([0.0, 1.0], |s| s.ci95),
            time_to_grasp_s: TimeToGrasp {
                p50: quantile(&times, 0.5),
                p90: quantile(&times, 0.9),
            },
            along_wind_mean_abs_m: window("along_wind_mean_abs_m"),
            along_wind_std_abs_m: window("along_wind_std_abs_m"),
            yaw_mean_abs_rad: window("yaw_mean_abs_rad"),
            target_in_workspace_fraction: window("target_in_workspace_fraction"),
            failures,
            runs_not_completed: not_completed,
        });
    }
    out
}

/// The rate table as printed: one row per entry.
pub fn rate_table(entries: &[RateEntry]) -> String {
    let mut s = format!(
        "{:<7} {:<14} {:>26} {:>17} {:>16} {:>16} {:>11} {:>9}\n",
        "AF",
        "policy",
        "grasp success [95 % CI]",
        "to grasp p50/p90",
        "along-wind mean",
        "along-wind std",
        "yaw mean",
        "in Ω"
    );
    let opt = |v: Option<f64>, scale: f64, unit: &str| {
        v.map_or("-".to_string(), |x| format!("{:.1} {unit}", x * scale))
    };
    for e in entries {
        let rate = format!(
            "{}/{} = {:.2} [{:.2}, {:.2}]",
            e.successes, e.runs, e.success_rate, e.wilson95[0], e.wilson95[1]
        );
        let ttg = match (e.time_to_grasp_s.p50, e.time_to_grasp_s.p90) {
            (Some(a), Some(b)) => format!("{a:.1} / {b:.1} s"),
            _ => "-".into(),
        };
        s += &format!(
            "{:<7} {:<14} {:>26} {:>17} {:>16} {:>16} {:>11} {:>9}\n",
            if e.af { "on" } else { "off" },
            e.policy,
            rate,
            ttg,
            opt(e.along_wind_mean_abs_m, 1e3, "mm"),
            opt(e.along_wind_std_abs_m, 1e3, "mm"),
            opt(e.yaw_mean_abs_rad, 1e3, "mrad"),
            e.target_in_workspace_fraction
                .map_or("-".to_string(), |f| format!("{:.1} %", 100.0 * f)),
        );
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde_json::json;

    #[test]
    fn quantiles_interpolate_between_order_statistics() {
        let x = [4.0, 1.0, 3.0, 2.0, f64::NAN];
        assert_eq!(quantile(&x, 0.5), Some(2.5));
        assert_eq!(quantile(&x, 0.0), Some(1.0));
        assert_eq!(quantile(&x, 1.0), Some(4.0));
        assert!((quantile(&x, 0.9).unwrap() - 3.7).abs() < 1e-12);
        assert_eq!(quantile(&[], 0.5), None);
    }

    #[test]
    fn entries_count_successes_per_arm_and_average_the_window_figures() {
        let run = |af: bool, ok: bool, t: f64, along: f64, why: Option<&str>| {
            json!({"ok": true, "af": af, "grasp_succeeded": ok,
                   "time_to_grasp_s": if ok { json!(t) } else { json!(null) },
                   "grasp_fail_reason": why, "final_grasp_phase": if ok { "done" } else { "failed" },
                   "grasp_window": {"along_wind_mean_abs_m": along, "along_wind_std_abs_m": along / 2.0,
                                    "yaw_mean_abs_rad": 0.01, "target_in_workspace_fraction": if ok { 1.0 } else { 0.5 }}})
        };
        let runs = vec![
            run(false, false, 0.0, 0.2, Some("target_left_workspace")),
            run(false, true, 3.0, 0.1, None),
            run(false, false, 0.0, 0.3, Some("target_left_workspace")),
            run(true, true, 1.0, 0.01, None),
            run(true, true, 2.0, 0.03, None),
            run(true, true, 3.0, 0.02, None),
            json!({"ok": false, "seed": 9}),
        ];
        let e = rate_entries("scheduled", &runs, 1);
        assert_eq!(e.len(), 2);
        let (off, on) = (&e[0], &e[1]);
        assert!(!off.af && on.af);
        assert_eq!((off.runs, off.successes), (3, 1));
        assert_eq!((on.runs, on.successes), (3, 3));
        assert!((off.success_rate - 1.0 / 3.0).abs() < 1e-12);
        // Wilson at 3/3 is honest: not [1, 1].
        assert!(on.wilson95[0] < 0.5 && on.wilson95[1] == 1.0);
        assert_eq!(on.time_to_grasp_s.p50, Some(2.0));
        assert_eq!(off.time_to_grasp_s.p50, Some(3.0), "successes only");
        assert!((off.along_wind_mean_abs_m.unwrap() - 0.2).abs() < 1e-12);
        assert!((off.target_in_workspace_fraction.unwrap() - 2.0 / 3.0).abs() < 1e-12);
        assert_eq!(off.failures["target_left_workspace"], 2);
        assert!(on.failures.is_empty());
        assert_eq!(off.runs_not_completed, 1);
        let table = rate_table(&e);
        assert!(table.contains("1/3 = 0.33"), "{table}");
        assert!(table.contains("scheduled"));
    }
}
