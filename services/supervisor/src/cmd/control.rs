//! `aerograsp status` and `aerograsp swap`: the CLI's side of the supervisor's control channel
//! (iceoryx2 request-response `<prefix>/control`).

use std::time::Duration;

use aerograsp_bus::{Bus, ControlClient};
use aerograsp_samples::{ControlRequest, CONTROL_STATUS, CONTROL_SWAP};
use clap::Args;
use serde_json::Value;

#[derive(Args, Debug)]
pub struct StatusArgs {
    /// Print the status as JSON (`{"processes":[...],"roles":{...},"swaps":[...],...}`).
    #[arg(long)]
    pub json: bool,
    /// The ensemble's iceoryx2 prefix; needed when several ensembles run.
    #[arg(long)]
    pub ensemble: Option<String>,
}

#[derive(Args, Debug)]
pub struct SwapArgs {
    /// The role to swap (an ensemble process's `role`, e.g. `attitude` or `position`).
    pub role: String,
    /// The variant to swap to (a `[[variant]]` of that role in the ensemble file).
    #[arg(long)]
    pub to: String,
    /// The ensemble's iceoryx2 prefix; needed when several ensembles run.
    #[arg(long)]
    pub ensemble: Option<String>,
    /// How long to wait for the swap to commit or abort, s.
    #[arg(long, default_value_t = 30.0)]
    pub timeout: f64,
    /// Print the supervisor's swap record as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Find the ensemble to talk to: the one named, or the only one running.
fn pick_ensemble(named: Option<&str>) -> Result<String, String> {
    let running = aerograsp_bus::running_ensembles().map_err(|e| e.to_string())?;
    match named {
        Some(n) if running.iter().any(|r| r == n) => Ok(n.to_string()),
        Some(n) => Err(format!(
            "no running ensemble {n:?}{}",
            if running.is_empty() {
                String::new()
            } else {
                format!(" (running: {})", running.join(", "))
            }
        )),
        None => match running.len() {
            0 => Err("no ensemble is running (start one with `aerograsp up`)".into()),
            1 => Ok(running[0].clone()),
            _ => Err(format!(
                "{} ensembles are running ({}); pick one with --ensemble NAME",
                running.len(),
                running.join(", ")
            )),
        },
    }
}

fn call(ensemble: Option<&str>, req: ControlRequest, timeout: Duration) -> Result<Value, String> {
    let prefix = pick_ensemble(ensemble)?;
    let bus = Bus::new(&prefix, &format!("cli-{}", std::process::id()), u32::MAX, 0)
        .map_err(|e| e.to_string())?;
    let client = ControlClient::new(&bus).map_err(|e| e.to_string())?;
    let reply = client
        .call(req, timeout)
        .map_err(|e| e.to_string())?
        .ok_or_else(|| {
            format!(
                "no answer from the supervisor of {prefix:?} within {:.0} s",
                timeout.as_secs_f64()
            )
        })?;
    serde_json::from_str(&reply).map_err(|e| format!("unreadable reply: {e}"))
}

pub fn status(a: StatusArgs) -> i32 {
    let req = ControlRequest::new(CONTROL_STATUS, "", "").expect("empty names fit");
    let s = match call(a.ensemble.as_deref(), req, Duration::from_secs(5)) {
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

pub fn swap(a: SwapArgs) -> i32 {
    let Some(req) = ControlRequest::new(CONTROL_SWAP, &a.role, &a.to) else {
        eprintln!("error: role and variant names are at most 64 bytes");
        return 2;
    };
    if !(a.timeout.is_finite() && a.timeout > 0.0) {
        eprintln!("error: --timeout must be positive");
        return 2;
    }
    eprintln!("aerograsp: swapping role {:?} to {:?} ...", a.role, a.to);
    let r = match call(
        a.ensemble.as_deref(),
        req,
        Duration::from_secs_f64(a.timeout),
    ) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("error: {e}");
            return 1;
        }
    };
    if a.json {
        println!("{}", serde_json::to_string_pretty(&r).unwrap_or_default());
    }
    match r["result"].as_str() {
        Some("committed") => {
            eprintln!(
                "aerograsp: committed: role {:?} is generation {} ({}) from t = {:.3} s; handover {:.1} ms",
                a.role,
                r["to_generation"],
                a.to,
                r["committed_s"].as_f64().unwrap_or(0.0),
                r["handover_ms"].as_f64().unwrap_or(0.0)
            );
            0
        }
        Some(result) => {
            eprintln!(
                "error: swap {result}: {}; generation {} stays in control",
                r["reason"].as_str().unwrap_or("?"),
                r["from_generation"]
            );
            1
        }
        None => {
            eprintln!("error: unexpected reply {r}");
            1
        }
    }
}
