//! The run's summary (JSON contract read by later tools) and its terminal table.

use std::path::Path;

use aerograsp_config::{Ensemble, Mode};
use aerograsp_protocol::{DegradationRecord, FailoverRecord, Heartbeat, SwapRecord};
use aerograsp_runtime::FinalStats;
use anyhow::{Context, Result};
use serde_json::{json, Map, Value};

/// What the supervisor knows of one process (one generation of one slot) at the end.
pub struct ProcessRecord {
    pub name: String,
    pub slot: usize,
    pub generation: u32,
    /// active, standby, retiring, exited, ...
    pub part: String,
    pub variant: Option<String>,
    pub exit: Option<String>,
    pub last: Option<Heartbeat>,
    pub restarts: usize,
}

/// The run's swaps and fail-overs.
#[derive(Default)]
pub struct Changes<'a> {
    pub swaps: &'a [SwapRecord],
    pub failovers: &'a [FailoverRecord],
    /// Processes lost or not brought back, the run going on.
    pub degradations: &'a [DegradationRecord],
}

/// The counters a generation wrote on exit (deterministic in lockstep), if it exited cleanly.
pub(crate) fn final_stats(run_dir: &Path, p: &ProcessRecord) -> Option<FinalStats> {
    let path = aerograsp_runtime::service::stats_path(run_dir, &p.name, p.generation);
    std::fs::read_to_string(&path)
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok())
}

/// Build `{"mode","seed","sim_seconds","wall_seconds","processes",...,"hover","estimation_error",
/// "swaps","failovers"}`. `processes` has one entry per `[[process]]`: the counters of the
/// generation in control at the end (or the last one), with every generation under
/// `"generations"`.
#[allow(clippy::too_many_arguments)]
pub fn build(
    ens: &Ensemble,
    mode: Mode,
    seed: u64,
    run_dir: &Path,
    procs: &[ProcessRecord],
    wall_seconds: f64,
    wall_run_seconds: f64,
    changes: &Changes,
) -> Result<Value> {
    let mut processes = Map::new();
    let mut generations: std::collections::BTreeMap<String, Vec<Value>> = Default::default();
    // Every generation's exit counters, read once.
    let records: Vec<(&ProcessRecord, Option<FinalStats>)> =
        procs.iter().map(|p| (p, final_stats(run_dir, p))).collect();
    for (p, fin) in &records {
        // The exit counters where written: the last heartbeat may be up to 100 ms old, and
        // which one the supervisor read last depends on timing.
        let cycles = fin.as_ref().map(|f| f.cycles).or(p.last.map(|h| h.cycles));
        let mut g = json!({
            "generation": p.generation,
            "part": p.part,
            "variant": p.variant,
            "exit": p.exit,
            "cycles": cycles,
            "cycle_allocations": fin.as_ref().and_then(|f| f.cycle_allocations),
        });
        if mode == Mode::Realtime {
            g["transport_allocations"] = json!(fin.as_ref().and_then(|f| f.transport_allocations));
        }
        generations.entry(p.name.clone()).or_default().push(g);
    }
    // Per name: the generation in control at the end, else the newest.
    let mut chosen: std::collections::BTreeMap<String, &(&ProcessRecord, Option<FinalStats>)> =
        Default::default();
    for r in &records {
        let p = r.0;
        let better = match chosen.get(&p.name) {
            None => true,
            Some((q, _)) => (p.part == "active", p.generation) > (q.part == "active", q.generation),
        };
        if better {
            chosen.insert(p.name.clone(), r);
        }
    }
    let mut ordered: Vec<&(&ProcessRecord, Option<FinalStats>)> = chosen.into_values().collect();
    ordered.sort_by_key(|(p, _)| p.slot);
    for (p, fin) in ordered {
        // The counters file is written on a clean exit; fall back to the last heartbeat.
        let cfg = ens.process(&p.name).map(|(_, c)| c);
        let mut entry = match (&fin, &p.last) {
            (Some(f), _) => json!({
                "cycles": f.cycles,
                "deadline_misses": f.deadline_misses,
                "overruns": f.overruns,
                "restarts": 0,
                "slips": f.slips,
                "long_cycles": f.long_cycles,
                "skipped_periods": f.skipped_periods,
                "rejected_samples": f.rejected_samples,
                "rejects": f.rejects,
                "cycle_allocations": f.cycle_allocations,
            }),
            (None, Some(h)) => json!({
                "cycles": h.cycles,
                "deadline_misses": h.deadline_misses,
                "overruns": h.overruns,
                "restarts": 0,
                "slips": h.slips,
                "long_cycles": h.long_cycles,
                "rejected_samples": h.rejected_samples,
                "rejects": h.rejects.to_map(),
                "counters_from": "last heartbeat",
            }),
            (None, None) => json!({
                "cycles": 0, "deadline_misses": 0, "overruns": 0, "restarts": 0, "rejects": {},
            }),
        };
        if let (Some(obj), Some(c)) = (entry.as_object_mut(), cfg) {
            obj.insert("rate_hz".into(), json!(c.timing.rate_hz));
            obj.insert(
                "budget_us".into(),
                json!(c.timing.budget_ns() as f64 * 1e-3),
            );
            if mode == Mode::Realtime {
                if let Some(f) = &fin {
                    obj.insert(
                        "transport_allocations".into(),
                        json!(f.transport_allocations),
                    );
                    obj.insert("max_exec_us".into(), json!(f.max_exec_us));
                    obj.insert("mean_exec_us".into(), json!(f.mean_exec_us));
                    obj.insert("max_wake_latency_us".into(), json!(f.max_wake_latency_us));
                    // Cycles against what the rate and the run's length imply.
                    obj.insert(
                        "expected_cycles".into(),
                        json!((c.timing.rate_hz * wall_run_seconds).round()),
                    );
                }
            }
            if let Some(e) = &p.exit {
                obj.insert("exit".into(), json!(e));
            }
            obj.insert("restarts".into(), json!(p.restarts));
            obj.insert("generation".into(), json!(p.generation));
            if let Some(v) = &p.variant {
                obj.insert("variant".into(), json!(v));
            }
            if let Some(r) = &c.role {
                obj.insert("role".into(), json!(r));
            }
            obj.insert(
                "generations".into(),
                json!(generations.get(&p.name).cloned().unwrap_or_default()),
            );
        }
        processes.insert(p.name.clone(), entry);
    }
    let eval_path = run_dir.join("evaluation.json");
    let eval: Value = std::fs::read_to_string(&eval_path)
        .with_context(|| format!("reading {} (plant-sim's evaluation)", eval_path.display()))
        .and_then(|t| serde_json::from_str(&t).context("parsing evaluation.json"))
        .unwrap_or_else(|e| {
            eprintln!("aerograsp: warning: {e:#}");
            Value::Null
        });
    let hover = &eval["hover"];
    let lockstep = match (mode, eval["sim_seconds"].as_f64()) {
        (Mode::Lockstep, Some(sim_s)) => lockstep_costs(&records, sim_s),
        _ => Value::Null,
    };
    let mut s = json!({
        "ensemble": ens.ensemble.name,
        "mode": mode.as_str(),
        "seed": seed,
        "sim_seconds": eval["sim_seconds"],
        "wall_seconds": wall_seconds,
        "processes": processes,
        "hover": {
            "window_s": hover["window_s"],
            "position_error_m": hover["position_error_m"],
            "yaw_error_rad": hover["yaw_error_rad"],
        },
        "estimation_error": {
            "position_rms_m": hover["estimation_error"]["position_rms_m"],
            "velocity_rms_mps": hover["estimation_error"]["velocity_rms_mps"],
            "attitude_rms_rad": hover["estimation_error"]["attitude_rms_rad"],
        },
        "swaps": changes.swaps,
        "failovers": changes.failovers,
        "degradations": changes.degradations,
        "actuator": eval["actuator"],
        "failsafe": eval["failsafe"],
    });
    if !lockstep.is_null() {
        s["lockstep"] = lockstep;
    }
    if !eval["plant"].is_null() {
        s["plant"] = eval["plant"].clone();
    }
    if let Some(m) = mavlink_section(run_dir, &eval) {
        s["mavlink"] = m;
    }
    let mocap = generation_reports(run_dir, "mocap-udp");
    if !mocap.is_empty() || !eval["mocap_udp_sim"].is_null() {
        s["mocap_udp"] = json!({ "receiver": mocap, "sender": eval["mocap_udp_sim"] });
    }
    Ok(s)
}

/// What went over MAVLink, when the run had a link: `autopilot` (mavlink-sim's counts, in its
/// evaluation) and `bridge` (each mavlink-bridge generation's `mavlink-bridge.gN.json`, in
/// generation order).
fn mavlink_section(run_dir: &std::path::Path, eval: &Value) -> Option<Value> {
    let bridge = generation_reports(run_dir, "mavlink-bridge");
    let autopilot = &eval["mavlink_sim"];
    if bridge.is_empty() && autopilot.is_null() {
        return None;
    }
    Some(json!({ "autopilot": autopilot, "bridge": bridge }))
}

/// Each generation's report in the run dir (`aerograsp_runtime::service::report_path`:
/// `NAME.gN.json`), in generation order.
fn generation_reports(run_dir: &std::path::Path, name: &str) -> Vec<Value> {
    let Ok(dir) = std::fs::read_dir(run_dir) else {
        return Vec::new();
    };
    let mut reports: Vec<(u32, Value)> = dir
        .filter_map(|e| {
            let file = e.ok()?.file_name().into_string().ok()?;
            let g = file
                .strip_prefix(name)?
                .strip_prefix(".g")?
                .strip_suffix(".json")?
                .parse()
                .ok()?;
            let text = std::fs::read_to_string(run_dir.join(&file)).ok()?;
            Some((g, serde_json::from_str(&text).ok()?))
        })
        .collect();
    reports.sort_by_key(|r| r.0);
    reports.into_iter().map(|r| r.1).collect()
}

/// Where a lockstep run's wall time went, per sim second (wall-clock figures: they differ from
/// run to run, unlike the rest of a lockstep summary). Per process: `exec`, the µs its steps took
/// (every generation: a standby costs a tick too), and `wait`, the µs it held the tick beyond
/// that, from the hand-off that woke it to its own hand-on (the wake-up, its per-cycle
/// bookkeeping). plant-sim's `wait` is the rest of the wall time: the clock master's own
/// overhead (publishing the clock, reading the table, holds) and that of followers which did
/// not write their counters (killed). `exec` and `wait` add up to `wall_us_per_sim_s`. Beside
/// them, `exec_us_per_cycle` is not per sim second but the mean step in µs, over the cycles of
/// the generations that wrote their counters.
fn lockstep_costs(records: &[(&ProcessRecord, Option<FinalStats>)], sim_s: f64) -> Value {
    if sim_s <= 0.0 {
        return Value::Null;
    }
    let mut exec: std::collections::BTreeMap<&str, u64> = Default::default();
    let mut cycles: std::collections::BTreeMap<&str, u64> = Default::default();
    let mut held: std::collections::BTreeMap<&str, u64> = Default::default();
    let mut master: Option<&FinalStats> = None;
    // iceoryx2's own allocations depend on when its connections were made, i.e. on wall time:
    // here, not beside the deterministic counters (per generation, in record order).
    let mut transport: std::collections::BTreeMap<&str, Vec<Option<u64>>> = Default::default();
    for (p, fin) in records {
        transport
            .entry(p.name.as_str())
            .or_default()
            .push(fin.as_ref().and_then(|f| f.transport_allocations));
        let Some(f) = fin else {
            continue;
        };
        *exec.entry(p.name.as_str()).or_default() += f.sum_exec_ns;
        *cycles.entry(p.name.as_str()).or_default() += f.cycles;
        *held.entry(p.name.as_str()).or_default() += f.lockstep_held_ns;
        if f.lockstep_wall_ns > 0 {
            master = Some(f);
        }
    }
    let Some(master) = master else {
        return Value::Null;
    };
    let us = |ns: u64| ns as f64 * 1e-3 / sim_s;
    let handed: u64 = held.values().sum();
    let mut per = Map::new();
    for (name, ns) in exec {
        let spent = if name == master.name {
            master.lockstep_wall_ns.saturating_sub(handed)
        } else {
            held.get(name).copied().unwrap_or(0)
        };
        // The mean step, every generation's cycles together: the same step as in real time,
        // run back to back on a CPU that never idles.
        let n = cycles.get(name).copied().unwrap_or(0);
        let per_cycle = (n > 0).then(|| ns as f64 * 1e-3 / n as f64);
        per.insert(
            name.to_string(),
            json!({"exec": us(ns), "wait": us(spent.saturating_sub(ns)), "exec_us_per_cycle": per_cycle}),
        );
    }
    json!({
        "sim_per_wall": sim_s / (master.lockstep_wall_ns as f64 * 1e-9),
        "wall_us_per_sim_s": us(master.lockstep_wall_ns),
        "recorder_wait_us_per_sim_s": us(master.lockstep_recorder_wait_ns),
        "per_process_us_per_sim_s": per,
        "transport_allocations": transport,
    })
}

/// The placement plan as the summary's `placement`: `{mode, machine_cpus, supervisor, processes:
/// {NAME: {cpus, sched, priority, why}}}` (`cpus` empty: any the supervisor may use).
pub fn placement_json(plan: &aerograsp_config::PlacementPlan) -> Value {
    let entry = |p: &aerograsp_config::ProcessPlacement| json!({"cpus": p.cpus, "sched": p.sched.as_str(), "priority": p.priority, "why": p.why});
    let processes: Map<String, Value> = plan
        .processes
        .iter()
        .map(|p| (p.name.clone(), entry(p)))
        .collect();
    json!({
        "mode": plan.mode.as_str(),
        "machine_cpus": plan.machine_cpus,
        "supervisor": entry(&plan.supervisor),
        "processes": processes,
    })
}

/// A short table on stderr.
pub fn print_table(s: &Value) {
    eprintln!(
        "aerograsp: {} run, {:.2} sim s in {:.2} wall s",
        s["mode"].as_str().unwrap_or("?"),
        s["sim_seconds"].as_f64().unwrap_or(0.0),
        s["wall_seconds"].as_f64().unwrap_or(0.0)
    );
    eprintln!(
        "  {:<18} {:>9} {:>8} {:>9} {:>8} {:>9}",
        "process", "cycles", "misses", "overruns", "slips", "rejected"
    );
    if let Some(ps) = s["processes"].as_object() {
        for (name, p) in ps {
            eprintln!(
                "  {:<18} {:>9} {:>8} {:>9} {:>8} {:>9}",
                name,
                p["cycles"].to_string(),
                p["deadline_misses"].to_string(),
                p["overruns"].to_string(),
                p.get("slips").unwrap_or(&Value::Null).to_string(),
                p.get("rejected_samples")
                    .unwrap_or(&Value::Null)
                    .to_string()
            );
            // Refusals that tell of a misbehaving producer, named (none in a nominal run).
            if let Some(r) = p["rejects"].as_object() {
                for key in ["foreign_publisher", "future_timestamp", "sequence_regress"] {
                    match r.get(key).and_then(Value::as_u64) {
                        Some(n) if n > 0 => eprintln!("  {:<18} {n} {key}", ""),
                        _ => {}
                    }
                }
            }
        }
    }
    for (key, label) in [("swaps", "swap"), ("failovers", "fail-over")] {
        if let Some(list) = s[key].as_array() {
            for r in list {
                eprintln!(
                    "  {label} {:<9} g{} → g{} {:<10} at {:>7} s  handover {:>8} ms  missed {:>3}  max dev {} mm",
                    r["role"].as_str().unwrap_or("?"),
                    r["from_generation"],
                    r["to_generation"],
                    r["result"].as_str().unwrap_or("committed"),
                    r["committed_s"].as_f64().map(|v| format!("{v:.3}")).unwrap_or("-".into()),
                    r["handover_ms"].as_f64().map(|v| format!("{v:.1}")).unwrap_or("-".into()),
                    r["missed_actuator_cycles"],
                    r["max_position_deviation_m"]
                        .as_f64()
                        .map(|v| format!("{:.2}", v * 1e3))
                        .unwrap_or("-".into()),
                );
            }
        }
    }
    if let Some(r) = s["supervisor"]["rejects"].as_object() {
        for (key, n) in r {
            match n.as_u64() {
                Some(n) if n > 0 => eprintln!("  {:<18} {n} {key}", "supervisor"),
                _ => {}
            }
        }
    }
    for d in s["degradations"].as_array().into_iter().flatten() {
        eprintln!(
            "  degraded {} ({}) at {:.3} s: {}",
            d["process"].as_str().unwrap_or("?"),
            d["criticality"].as_str().unwrap_or("?"),
            d["at_s"].as_f64().unwrap_or(f64::NAN),
            d["reason"].as_str().unwrap_or("?")
        );
    }
    if let Some(l) = s.get("lockstep") {
        let parts: Vec<String> = l["per_process_us_per_sim_s"]
            .as_object()
            .into_iter()
            .flatten()
            .map(|(n, v)| {
                let step = v["exec_us_per_cycle"]
                    .as_f64()
                    .map_or("?".to_string(), |us| format!("{us:.1}"));
                format!(
                    "{n} {:.0}+{:.0} ({step} us a step)",
                    v["exec"].as_f64().unwrap_or(0.0) / 1e3,
                    v["wait"].as_f64().unwrap_or(0.0) / 1e3,
                )
            })
            .collect();
        eprintln!(
            "  lockstep x{:.1} real time; ms of wall per sim s, exec+wait: {}",
            l["sim_per_wall"].as_f64().unwrap_or(0.0),
            parts.join(", ")
        );
    }
    let h = &s["hover"]["position_error_m"];
    if let Some(rms) = h["rms"].as_f64() {
        eprintln!(
            "  hover window {}: position error rms {:.2} mm, max {:.2} mm; yaw mean |e| {:.3} deg",
            s["hover"]["window_s"],
            rms * 1e3,
            h["max"].as_f64().unwrap_or(0.0) * 1e3,
            s["hover"]["yaw_error_rad"]["mean_abs"]
                .as_f64()
                .unwrap_or(0.0)
                .to_degrees()
        );
        let e = &s["estimation_error"];
        eprintln!(
            "  estimator vs truth: position rms {:.2} mm, velocity rms {:.1} mm/s, attitude rms {:.2} mrad",
            e["position_rms_m"].as_f64().unwrap_or(0.0) * 1e3,
            e["velocity_rms_mps"].as_f64().unwrap_or(0.0) * 1e3,
            e["attitude_rms_rad"].as_f64().unwrap_or(0.0) * 1e3
        );
    }
}
