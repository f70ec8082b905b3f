//! `aerograsp status`: a running ensemble's processes, generations, roles and their variants,
//! deadline figures, restarts, swaps and fail-overs (`--json`: the status report).

use std::time::Duration;

use aerograsp_protocol::{ControlReply, ControlRequest, CONTROL_STATUS};
use clap::Args;
use serde_json::Value;

use super::control_client::call;

#[derive(Args, Debug)]
pub struct StatusArgs {
    /// Print the status as JSON (`{"processes":[...],"roles":{...},"swaps":[...],...}`).
    #[arg(long)]
    pub json: bool,
    /// The ensemble's iceoryx2 prefix; needed when several ensembles run.
    #[arg(long, visible_alias = "ensemble")]
    pub prefix: Option<String>,
    /// The run's directory, where its control token is (default: found from the prefix).
    #[arg(long)]
    pub run_dir: Option<std::path::PathBuf>,
    /// Ask over Zenoh instead, from any machine that reaches ENDPOINT (the vehicle's
    /// `[zenoh] endpoint`, e.g. `tcp/192.168.1.20:7447`); the JSON then also has the
    /// bridge's `topic_rates`.
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh: Option<String>,
}

/// A ground station's Zenoh session to `--zenoh ENDPOINT` (status, top, swap): the endpoint
/// judged by the `[zenoh]` section's rule first.
pub fn ground_session(endpoint: &str) -> anyhow::Result<zenoh::Session> {
    aerograsp_config::zenoh_endpoint_ok(endpoint).map_err(|m| anyhow::anyhow!("--zenoh: {m}"))?;
    aerograsp_zenoh::open_client(endpoint)
}

/// The status of the ensemble at `endpoint` over Zenoh (one of `prefix`, or the only one).
pub fn status_over_zenoh(endpoint: &str, prefix: Option<&str>) -> Result<Value, String> {
    let session = ground_session(endpoint).map_err(|e| format!("{e:#}"))?;
    let (_, s) = aerograsp_zenoh::status_of(&session, endpoint, prefix, Duration::from_secs(3))
        .map_err(|e| format!("{e:#}"))?;
    if s.get("result").and_then(Value::as_str) == Some("refused") {
        return Err(format!(
            "the bridge refused: {}",
            s["reason"].as_str().unwrap_or("?")
        ));
    }
    Ok(s)
}

pub fn status(a: StatusArgs) -> i32 {
    let got = match &a.zenoh {
        Some(endpoint) => status_over_zenoh(endpoint, a.prefix.as_deref()),
        None => {
            let req = ControlRequest::new(CONTROL_STATUS, "", "").expect("empty names fit");
            match call(
                a.prefix.as_deref(),
                a.run_dir.as_deref(),
                req,
                Duration::from_secs(5),
            ) {
                Ok(ControlReply::Status(s)) => Ok(serde_json::to_value(&s).unwrap_or_default()),
                Ok(other) => Err(format!("unexpected reply {}", other.to_json())),
                Err(e) => Err(e),
            }
        }
    };
    let s = match got {
        Ok(s) => s,
        Err(e) => {
            eprintln!("error: {e}");
            return 1;
        }
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&s).unwrap_or_default());
        return 0;
    }
    println!(
        "ensemble {} (prefix {}, {}), mission time {:.1} s",
        s["ensemble"].as_str().unwrap_or("?"),
        s["prefix"].as_str().unwrap_or("?"),
        s["mode"].as_str().unwrap_or("?"),
        s["mission_time_s"].as_f64().unwrap_or(0.0)
    );
    println!(
        "  {:<16} {:<9} {:>4} {:>8} {:<9} {:<12} {:>7} {:>10} {:>7} {:>8} {:>9}",
        "process",
        "role",
        "gen",
        "pid",
        "state",
        "variant",
        "rate",
        "cycles",
        "misses",
        "overruns",
        "restarts"
    );
    // JSON values do not pad: format each as text first.
    let text = |v: &Value| match v {
        Value::String(s) => s.clone(),
        Value::Null => "-".into(),
        other => other.to_string(),
    };
    for p in s["processes"].as_array().into_iter().flatten() {
        println!(
            "  {:<16} {:<9} {:>4} {:>8} {:<9} {:<12} {:>7} {:>10} {:>7} {:>8} {:>9}",
            text(&p["name"]),
            text(&p["role"]),
            text(&p["generation"]),
            text(&p["pid"]),
            text(&p["state"]),
            text(&p["variant"]),
            text(&p["rate_hz"]),
            text(&p["cycles"]),
            text(&p["deadline_misses"]),
            text(&p["overruns"]),
            text(&p["restarts"]),
        );
    }
    if let Some(roles) = s["roles"].as_object() {
        for (role, r) in roles {
            let variants: Vec<&str> = r["variants"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(|v| v.as_str())
                .collect();
            println!(
                "  role {role:<9} active {} (generation {}), standby {}, variants: {}",
                r["active"].as_str().unwrap_or("none"),
                r["active_generation"],
                r["standby"],
                variants.join(", ")
            );
        }
    }
    for (key, label) in [("swaps", "swap"), ("failovers", "fail-over")] {
        for r in s[key].as_array().into_iter().flatten() {
            println!(
                "  {label} {} g{} → g{}: {} at {} s ({})",
                r["role"].as_str().unwrap_or("?"),
                r["from_generation"],
                r["to_generation"],
                r["result"].as_str().unwrap_or("committed"),
                r["committed_s"],
                r["reason"].as_str().or(r["cause"].as_str()).unwrap_or("ok")
            );
        }
    }
    0
}
