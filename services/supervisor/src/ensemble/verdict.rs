//! The run judges its own flight: the summary's `flight` key from plant-sim's envelope and the
//! run's events (the rules are `aerograsp_metrics::flight`'s), and what `up` exits with.

use std::path::Path;

use aerograsp_metrics::{judge, EnvelopeReport, FlightEvidence, FlightOutcome};
use serde_json::{json, Value};

/// `up`'s exit code when the vehicle was not kept under control (`lost_control`,
/// `failsafe_landed`), whatever else happened.
pub const EXIT_FLIGHT_LOST: i32 = 3;

/// Judge the flight of the summary `s` (its processes, swaps, fail-overs and fail-safe) with the
/// envelope plant-sim wrote in `run_dir`; add `flight: {outcome, reasons}` to `s`.
pub fn attach(s: &mut Value, run_dir: &Path, process_failed: bool) -> FlightOutcome {
    let evaluation: Value = std::fs::read_to_string(run_dir.join("evaluation.json"))
        .ok()
        .and_then(|t| serde_json::from_str::<Value>(&t).ok())
        .unwrap_or_default();
    // `aerograsp replay`: no vehicle flew, plant-sim played a recording back; the recorded
    // flight's verdict is in that recording's summary. Not judged, and not counted as lost.
    if let Some(file) = evaluation["played_back"].as_str() {
        if let Some(o) = s.as_object_mut() {
            o.insert(
                "flight".into(),
                json!({"outcome": "not_judged", "reasons": [format!("plant-sim played back {file}")]}),
            );
        }
        return FlightOutcome::Nominal;
    }
    let envelope: Option<EnvelopeReport> =
        serde_json::from_value(evaluation["envelope"].clone()).ok();
    let count = |v: &Value| v.as_array().map_or(0, Vec::len);
    let processes = s["processes"].as_object().cloned().unwrap_or_default();
    let ev = FlightEvidence {
        envelope,
        failsafe_descent_s: s["failsafe"]["descent_started_s"].as_f64(),
        failsafe_recovered: s["failsafe"]["recovered"].as_u64().unwrap_or(0),
        failovers: count(&s["failovers"]),
        swaps_aborted: s["swaps"].as_array().map_or(0, |a| {
            a.iter()
                .filter(|r| r["result"].as_str().is_some_and(|x| x != "committed"))
                .count()
        }),
        restarts: processes
            .values()
            .map(|p| p["restarts"].as_u64().unwrap_or(0) as usize)
            .sum(),
        process_failed,
        rejected: processes
            .iter()
            .filter_map(|(name, p)| {
                let n = p["rejected_samples"].as_u64().unwrap_or(0);
                (n > 0).then(|| (name.clone(), n))
            })
            .collect(),
    };
    let (outcome, reasons) = judge(&ev);
    if let Some(o) = s.as_object_mut() {
        o.insert(
            "flight".into(),
            json!({"outcome": outcome, "reasons": reasons}),
        );
    }
    outcome
}
