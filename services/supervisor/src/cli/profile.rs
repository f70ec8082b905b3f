//! `aerograsp profile`: run the ensemble in real time with every loop and hop instrumented and a
//! reference probe at each loop rate beside it; write `report.json`, a terminal table and PNG plots.

use std::collections::BTreeMap;
use std::path::PathBuf;

use aerograsp_config::{Sched, ServiceKind};
use aerograsp_profiling::{build_report, table, write_plots, ProcessProfile};
use anyhow::{Context, Result};
use clap::Args;

use super::SchedArg;
use crate::ensemble::cyclictest;
use crate::ensemble::probes::probe_path;
use crate::ensemble::run::{run as run_ensemble, RunOptions};

#[derive(Args, Debug)]
#[command(after_help = super::EXIT_CODES)]
pub struct ProfileArgs {
    /// Ensemble file (default: the embedded default ensemble).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Seconds of real-time flight to profile.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Output directory for report.json, summary.json and the plots.
    #[arg(long, default_value = "profile")]
    pub out: PathBuf,
    /// Scheduling for every process and probe: fifo (SCHED_FIFO at each process's priority) or
    /// other. Default: what the ensemble file says.
    #[arg(long, value_enum)]
    pub rt: Option<SchedArg>,
    /// Run without the per-cycle histograms (probes and deadline counters only), to show that
    /// profiling does not disturb what it measures.
    #[arg(long)]
    pub no_histograms: bool,
    /// iceoryx2 name prefix (default: the ensemble's name).
    #[arg(long, visible_alias = "ensemble")]
    pub prefix: Option<String>,
    /// Seconds of the raw iceoryx2 chain (plant → estimator → attitude, empty cycles, the
    /// ensemble's placement and scheduling) run right after the ensemble: the baseline of
    /// report.json's framework_overhead. Default: the profile's duration, at most 30 s; 0 skips it.
    #[arg(long)]
    pub raw_chain_s: Option<f64>,
    #[arg(long)]
    pub seed: Option<u64>,
    #[arg(long)]
    pub quiet: bool,
    /// Record every topic into this MCAP file while profiling (as `up --record`): what the
    /// recorder costs the loops shows in the report itself.
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
}

pub fn run(a: ProfileArgs) -> i32 {
    match profile(a) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            1
        }
    }
}

fn profile(a: ProfileArgs) -> Result<i32> {
    if !(a.duration.is_finite() && a.duration > 0.0) {
        eprintln!("error: --duration must be positive, got {}", a.duration);
        return Ok(2);
    }
    if let Err(e) = crate::ensemble::paths::probe_dir("--out", &a.out) {
        eprintln!("error: {e}");
        return Ok(2);
    }
    let raw_chain_s = a.raw_chain_s.unwrap_or(a.duration.min(30.0));
    if !(raw_chain_s.is_finite() && raw_chain_s >= 0.0) {
        eprintln!("error: --raw-chain-s must be >= 0, got {raw_chain_s}");
        return Ok(2);
    }
    let summary_path = a.out.join("summary.json");
    eprintln!(
        "aerograsp profile: {} s in real time{}, probes and cyclictest beside it; output in {}",
        a.duration,
        a.rt.map(|s| format!(" ({})", Sched::from(s).as_str()))
            .unwrap_or_default(),
        a.out.display()
    );
    let rt: Option<Sched> = a.rt.map(Into::into);
    let outcome = run_ensemble(RunOptions {
        config: a.config.clone(),
        mode: Some(aerograsp_config::Mode::Realtime),
        duration: Some(a.duration),
        seed: a.seed,
        summary: Some(summary_path),
        prefix: a.prefix.clone(),
        quiet: a.quiet,
        profile: !a.no_histograms,
        sched: rt,
        probes: true,
        record: a.record.clone(),
        play_back: None,
        ..Default::default()
    })?;
    let (Some(ens), Some(run_dir), Some(summary)) =
        (outcome.ensemble, outcome.run_dir, outcome.summary)
    else {
        return Ok(outcome.code);
    };
    let mut processes = Vec::new();
    if !a.no_histograms {
        for p in &ens.processes {
            let path = aerograsp_runtime::service::profile_path(&run_dir, &p.name, 1);
            let prof = ProcessProfile::load(&path)
                .map_err(|e| anyhow::anyhow!("reading {}: {e}", path.display()))?;
            processes.push(prof);
        }
    }
    let mut probes = Vec::new();
    let mut rates: Vec<f64> = ens.processes.iter().map(|p| p.timing.rate_hz).collect();
    rates.sort_by(f64::total_cmp);
    rates.dedup();
    for r in rates {
        let path = probe_path(&run_dir, r);
        probes.push(
            ProcessProfile::load(&path)
                .map_err(|e| anyhow::anyhow!("reading {}: {e}", path.display()))?,
        );
    }
    let producers = producers(&ens);
    let report = build_report(
        &processes,
        &probes,
        &producers,
        summary["processes"].clone(),
    );
    let mut json = serde_json::to_value(&report)?;
    if let Some(obj) = json.as_object_mut() {
        obj.insert("cyclictest".into(), cyclictest::report(&run_dir));
        // What the hypervisor took while the ensemble ran: a wake-up figure from a run the
        // host stole from says as much of the host as of the ensemble (README "The host's share").
        obj.insert("host".into(), summary["host"].clone());
    }
    // What the idle CPUs were held at (null: the machine's own policy, by the file or because
    // the request was refused): it moves every wake-up figure here (README "Idle CPUs"). This
    // hold, taken as the ensemble's ended, is also the raw chain's: a refusal warns, as the
    // ensemble's did, and the baseline runs without it rather than not at all.
    let idle_request = crate::ensemble::run::hold_cpu_dma_latency_or_warn(
        &ens,
        aerograsp_config::Mode::Realtime,
        "aerograsp profile",
    );
    let held_us = idle_request.as_ref().map(|h| h.requested_us);
    if let Some(obj) = json.as_object_mut() {
        obj.insert("cpu_dma_latency_us".into(), serde_json::json!(held_us));
    }
    // Right after the ensemble, on the same CPUs at the same priorities: what the transport
    // alone costs on this machine now.
    let stop = crate::ensemble::run::stop_flag()?;
    if raw_chain_s > 0.0 && outcome.code == 0 && !stop.load(std::sync::atomic::Ordering::SeqCst) {
        let prefix = a
            .prefix
            .clone()
            .unwrap_or_else(|| ens.ensemble.name.clone());
        match raw_chain(&ens, &run_dir, &prefix, raw_chain_s, held_us, &stop) {
            Ok(raw) => {
                let overhead = framework_overhead(&json, &ens, &raw);
                if let Some(obj) = json.as_object_mut() {
                    obj.insert("framework_overhead".into(), overhead);
                    obj.insert("raw_chain".into(), serde_json::to_value(&raw)?);
                }
            }
            Err(e) => {
                eprintln!("aerograsp profile: warning: the raw chain failed, no framework_overhead: {e:#}");
            }
        }
    }
    let crit = criteria(&json, &ens);
    if let Some(obj) = json.as_object_mut() {
        obj.insert("criteria".into(), crit.clone());
    }
    let report_path = a.out.join("report.json");
    std::fs::write(&report_path, serde_json::to_string_pretty(&json)? + "\n")
        .with_context(|| format!("writing {}", report_path.display()))?;
    println!("{}", table(&report));
    println!("{}", cyclictest_line(&json["cyclictest"]));
    println!("{}", host_line(&json["host"]));
    println!("{}", overhead_line(&json["framework_overhead"]));
    println!(
        "criteria (this run): {}",
        serde_json::to_string_pretty(&crit)?
    );
    // The same histograms for the standard HdrHistogram tools.
    let hlog_path = a.out.join("histograms.hlog");
    let everything: Vec<ProcessProfile> = processes.iter().chain(&probes).cloned().collect();
    let started = std::time::SystemTime::now()
        - std::time::Duration::from_secs_f64(summary["wall_seconds"].as_f64().unwrap_or(0.0));
    match aerograsp_profiling::write_hdr_log(
        &hlog_path,
        &everything,
        started,
        std::time::Duration::from_secs_f64(a.duration),
    ) {
        Ok(n) => eprintln!(
            "aerograsp profile: {n} histograms in HdrHistogram log format: {}",
            hlog_path.display()
        ),
        Err(e) => eprintln!("aerograsp profile: warning: {e}"),
    }
    let plots = write_plots(&a.out, &processes, &probes, &producers)
        .map_err(|e| anyhow::anyhow!("writing plots: {e}"))?;
    eprintln!(
        "aerograsp profile: wrote {} and {} plot(s) in {}",
        report_path.display(),
        plots.len(),
        a.out.display()
    );
    Ok(outcome.code)
}

/// The host's share of the run, one line.
fn host_line(host: &serde_json::Value) -> String {
    use aerograsp_metrics::host::{HostReport, NOTABLE_STEAL_FRACTION};
    match serde_json::from_value::<HostReport>(host.clone()) {
        Ok(r) => format!(
            "host: {} during the ensemble's run{}",
            r.describe(),
            if r.steal_fraction >= NOTABLE_STEAL_FRACTION {
                "; the wake-up figures are the host's as much as the ensemble's"
            } else {
                ""
            }
        ),
        Err(_) => "host: no report (no /proc/stat, or under two readings)".to_string(),
    }
}

/// Which process publishes each topic, by the services the ensemble runs.
fn producers(ens: &aerograsp_config::Ensemble) -> BTreeMap<String, String> {
    use aerograsp_bus::Topic;
    use aerograsp_samples::*;
    let name_of = |kind: ServiceKind| {
        ens.processes
            .iter()
            .find(|p| p.service == kind)
            .map(|p| p.name.clone())
            .unwrap_or_else(|| kind.as_str().to_string())
    };
    let mut m = BTreeMap::new();
    for t in [
        ImuSample::NAME,
        MocapPose::NAME,
        JointState::NAME,
        GroundTruth::NAME,
    ] {
        m.insert(t.to_string(), name_of(ServiceKind::PlantSim));
    }
    m.insert(
        VehicleState::NAME.to_string(),
        name_of(ServiceKind::StateEstimator),
    );
    m.insert(
        AttitudeSetpoint::NAME.to_string(),
        name_of(ServiceKind::PositionCtl),
    );
    m.insert(
        RotorCommand::NAME.to_string(),
        name_of(ServiceKind::AttitudeCtl),
    );
    m.insert(TargetPose::NAME.to_string(), name_of(ServiceKind::PlantSim));
    // Each controller reads the handover of its own role's generation in control.
    m.insert(
        ControllerHandover::NAME.to_string(),
        "generation in control".to_string(),
    );
    for t in [JointCommand::NAME, ArmStatus::NAME] {
        m.insert(t.to_string(), name_of(ServiceKind::ArmCtl));
    }
    m.insert(
        DisturbanceEstimate::NAME.to_string(),
        name_of(ServiceKind::WindObserver),
    );
    m
}

/// The targets, measured in this run: attitude-loop wake-up p99 against the probe at
/// its rate, end-to-end p99, and each loop's mean period against nominal.
fn criteria(report: &serde_json::Value, ens: &aerograsp_config::Ensemble) -> serde_json::Value {
    use serde_json::json;
    let attitude = ens
        .processes
        .iter()
        .find(|p| p.service == ServiceKind::AttitudeCtl);
    let mut out = serde_json::Map::new();
    if let Some(att) = attitude {
        let svc = report["processes"][&att.name]["wake_latency_us"]["p99"].as_f64();
        let key = format!("{}", att.timing.rate_hz);
        let probe = report["probe"][&key]["wake_latency_us"]["p99"].as_f64();
        let counted = report["processes"][&att.name]["wake_latency_us"]["count"]
            .as_u64()
            .unwrap_or(0)
            > 0;
        if let (Some(s), Some(p), true) = (svc, probe, counted) {
            let ratio = s / p.max(1e-3);
            out.insert(
                "attitude_wake_p99_over_probe_p99".into(),
                json!({"value": ratio, "target": "<= 1.2", "met": ratio <= 1.2,
                       "attitude_p99_us": s, "probe_p99_us": p}),
            );
        }
        // The machine's floor by a tool we did not write, in the same run.
        let top = report["cyclictest"]["top"]["p99"].as_f64();
        if let (Some(s), Some(c), true) = (svc, top, counted) {
            let ratio = s / c.max(1.0);
            out.insert(
                "attitude_wake_p99_over_cyclictest_top_p99".into(),
                json!({"value": ratio, "target": "<= 1.5", "met": ratio <= 1.5,
                       "attitude_p99_us": s, "cyclictest_top_p99_us": c}),
            );
        }
        // Is our probe honest? It should read what cyclictest reads at the same priority.
        let same = report["cyclictest"]["at_attitude_priority"]["p99"].as_f64();
        if let (Some(p), Some(c)) = (probe, same) {
            let ratio = p / c.max(1.0);
            out.insert(
                "probe_p99_over_cyclictest_p99".into(),
                json!({"value": ratio, "target": "<= 1.3 (and >= 1/1.3)",
                       "met": (1.0 / 1.3..=1.3).contains(&ratio),
                       "probe_p99_us": p, "cyclictest_at_attitude_priority_p99_us": c}),
            );
        }
    }
    let e2e_count = report["end_to_end_us"]["count"].as_u64().unwrap_or(0);
    if let Some(e2e) = report["end_to_end_us"]["p99"]
        .as_f64()
        .filter(|_| e2e_count > 0)
    {
        out.insert(
            "end_to_end_p99_us".into(),
            json!({"value": e2e, "target": "<= 150", "met": e2e <= 150.0}),
        );
    }
    if let Some(e2e) = report["end_to_end_us"]["p50"]
        .as_f64()
        .filter(|_| e2e_count > 0)
    {
        out.insert(
            "end_to_end_p50_us".into(),
            json!({"value": e2e, "target": "<= 60", "met": e2e <= 60.0}),
        );
    }
    // The chain's hops: absolute (8x faster than dora-rs's one way here) and against the raw
    // iceoryx2 chain of the same run.
    if let Some(hops) = report["framework_overhead"]["hops"].as_object() {
        let mut absolute = serde_json::Map::new();
        let mut relative = serde_json::Map::new();
        for (topic, h) in hops {
            if let Some(v) = h["ensemble_p50_us"].as_f64() {
                absolute.insert(
                    topic.clone(),
                    json!({"value": v, "target": "<= 25", "met": v <= 25.0}),
                );
            }
            if let Some(r) = h["p50"].as_f64() {
                relative.insert(
                    topic.clone(),
                    json!({"value": r, "target": "<= 1.2", "met": r <= 1.2}),
                );
            }
        }
        out.insert("hop_p50_us".into(), serde_json::Value::Object(absolute));
        out.insert(
            "hop_p50_over_raw_p50".into(),
            serde_json::Value::Object(relative),
        );
    }
    // Every service's cycle (plant-sim's is a 1 kHz physics tick with its publishing): its wall
    // time (`exec_us`, preemption included) and its thread's CPU time (`exec_cpu_us`).
    for (key, figure) in [
        ("exec_p50_us", "exec_us"),
        ("exec_cpu_p50_us", "exec_cpu_us"),
    ] {
        let mut exec = serde_json::Map::new();
        for p in &ens.processes {
            let e = &report["processes"][&p.name][figure];
            let counted = e["count"].as_u64().unwrap_or(0) > 0;
            if let Some(v) = e["p50"].as_f64().filter(|_| counted) {
                let limit = if p.service == ServiceKind::PlantSim {
                    15.0
                } else {
                    10.0
                };
                exec.insert(
                    p.name.clone(),
                    json!({"value": v, "target": format!("<= {limit}"), "met": v <= limit}),
                );
            }
        }
        if !exec.is_empty() {
            out.insert(key.into(), serde_json::Value::Object(exec));
        }
    }
    let mut periods = serde_json::Map::new();
    for p in &ens.processes {
        if let Some(err) = report["processes"][&p.name]["mean_period_error_pct"].as_f64() {
            periods.insert(
                p.name.clone(),
                json!({"value_pct": err, "target": "|e| <= 0.1 %", "met": err.abs() <= 0.1}),
            );
        }
    }
    if !periods.is_empty() {
        out.insert(
            "mean_period_error".into(),
            serde_json::Value::Object(periods),
        );
    }
    serde_json::Value::Object(out)
}

/// One line of the terminal report: what cyclictest read beside the ensemble.
fn cyclictest_line(c: &serde_json::Value) -> String {
    if c.is_null() {
        return "cyclictest: not run (install Debian's rt-tests: tools/install-deps)".into();
    }
    let mut parts = Vec::new();
    for key in cyclictest::RUNS {
        let r = &c[key];
        if r.is_null() {
            continue;
        }
        let f = |k: &str| r[k].as_f64().map_or("?".into(), |v| format!("{v:.0}"));
        parts.push(format!(
            "{key} ({} {}, CPU {}): p50 {} / p99 {} / max {} us",
            r["settings"]["policy"].as_str().unwrap_or("?"),
            r["settings"]["priority"],
            r["settings"]["cpus"],
            f("p50"),
            f("p99"),
            f("max")
        ));
    }
    format!("cyclictest beside the ensemble: {}", parts.join("; "))
}

/// The chain's three processes in the ensemble, by service.
fn chain_names(ens: &aerograsp_config::Ensemble) -> Option<[String; 3]> {
    let name = |kind: ServiceKind| {
        ens.processes
            .iter()
            .find(|p| p.service == kind)
            .map(|p| p.name.clone())
    };
    Some([
        name(ServiceKind::PlantSim)?,
        name(ServiceKind::StateEstimator)?,
        name(ServiceKind::AttitudeCtl)?,
    ])
}

/// Run the raw iceoryx2 chain with the placement the ensemble ran with (RUN_DIR/placement.json).
fn raw_chain(
    ens: &aerograsp_config::Ensemble,
    run_dir: &std::path::Path,
    prefix: &str,
    duration_s: f64,
    cpu_dma_latency_us: Option<u32>,
    stop: &std::sync::atomic::AtomicBool,
) -> Result<ipc_bench::chain::ChainReport> {
    use ipc_bench::chain::{ChainConfig, ChainNode, ChainSched};
    let names =
        chain_names(ens).context("the ensemble has no plant → estimator → attitude chain")?;
    let path = run_dir.join("placement.json");
    let placement: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(&path).with_context(|| format!("reading {}", path.display()))?,
    )
    .with_context(|| format!("parsing {}", path.display()))?;
    let node = |name: &str| -> (ChainNode, bool) {
        let p = &placement["processes"][name];
        let cpus = p["cpus"]
            .as_array()
            .map(|a| {
                a.iter()
                    .filter_map(|c| c.as_u64().map(|c| c as usize))
                    .collect()
            })
            .unwrap_or_default();
        let fifo = p["sched"] == "fifo";
        let priority = p["priority"].as_i64().unwrap_or(0) as i32;
        (ChainNode { cpus, priority }, fifo)
    };
    let (plant, f0) = node(&names[0]);
    let (estimator, f1) = node(&names[1]);
    let (attitude, f2) = node(&names[2]);
    let plant_cfg = ens.processes.iter().find(|p| p.name == names[0]);
    let tick_hz = plant_cfg.map_or(1000.0, |p| p.timing.rate_hz);
    let imu_every = (tick_hz / ens.sensors.imu_rate_hz).round().max(1.0) as u32;
    let lock_memory = ens
        .processes
        .iter()
        .find(|p| p.name == names[2])
        .is_some_and(|p| ens.lock_memory_of(p));
    let cfg = ChainConfig {
        duration_s,
        tick_hz,
        imu_every,
        // One class for the chain: FIFO only where the ensemble's whole chain ran FIFO.
        sched: if f0 && f1 && f2 {
            ChainSched::Fifo
        } else {
            ChainSched::Other
        },
        lock_memory,
        // The same idle-state request the ensemble ran under, where it could be held.
        cpu_dma_latency_us,
        plant,
        estimator,
        attitude,
        prefix: format!("{prefix}-raw"),
        warmup_s: 0.5,
    };
    eprintln!(
        "aerograsp profile: raw iceoryx2 chain for {duration_s} s ({}; the baseline of framework_overhead)",
        cfg.sched.name()
    );
    let exe = std::env::current_exe().context("finding this executable")?;
    let report = ipc_bench::chain::run_until(&exe, &["raw-chain-node"], &cfg, stop);
    // Whether it succeeded or not: its nodes are gone by now (killed on any error).
    if let Err(e) = aerograsp_bus::root::remove_ensemble_files(&cfg.prefix) {
        eprintln!("aerograsp profile: warning: cleaning up the raw chain's iceoryx2 root: {e}");
    }
    report
}

/// report.json's framework_overhead: each chain hop and the end-to-end latency in the ensemble
/// over the same in the raw chain (p50 and p99), with both figures beside the ratio.
fn framework_overhead(
    report: &serde_json::Value,
    ens: &aerograsp_config::Ensemble,
    raw: &ipc_bench::chain::ChainReport,
) -> serde_json::Value {
    use serde_json::json;
    let Some(names) = chain_names(ens) else {
        return serde_json::Value::Null;
    };
    let ratio = |ens_us: Option<f64>, raw_us: f64| ens_us.map(|e| e / raw_us.max(1e-3));
    let entry = |ensemble: &serde_json::Value, raw: &ipc_bench::chain::LatencyUs| {
        let (e50, e99) = (ensemble["p50"].as_f64(), ensemble["p99"].as_f64());
        json!({
            "p50": ratio(e50, raw.p50), "p99": ratio(e99, raw.p99),
            "ensemble_p50_us": e50, "ensemble_p99_us": e99,
            "raw_p50_us": raw.p50, "raw_p99_us": raw.p99,
        })
    };
    let mut hops = serde_json::Map::new();
    for (topic, from, to) in [
        ("imu", &names[0], &names[1]),
        ("vehicle_state", &names[1], &names[2]),
    ] {
        let in_ensemble = report["hops"]
            .as_array()
            .and_then(|hs| {
                hs.iter()
                    .find(|h| h["topic"] == topic && h["from"] == **from && h["to"] == **to)
            })
            .map(|h| h["latency_us"].clone())
            .unwrap_or_default();
        if let Some(r) = raw.hop(topic) {
            let mut e = entry(&in_ensemble, &r.latency_us);
            if let Some(o) = e.as_object_mut() {
                o.insert("from".into(), json!(from));
                o.insert("to".into(), json!(to));
            }
            hops.insert(topic.to_string(), e);
        }
    }
    // Each chain process's cycle against the raw node's empty one: what the service does
    // between its wake-up and the end of its publish, over what waking and publishing cost.
    let mut exec = serde_json::Map::new();
    for (name, node, raw_exec) in [
        (&names[0], "plant", &raw.exec_us.plant),
        (&names[1], "estimator", &raw.exec_us.estimator),
        (&names[2], "attitude", &raw.exec_us.attitude),
    ] {
        if raw_exec.count == 0 {
            continue;
        }
        let mut e = entry(&report["processes"][name.as_str()]["exec_us"], raw_exec);
        if let Some(o) = e.as_object_mut() {
            o.insert("raw_node".into(), json!(node));
        }
        exec.insert(name.clone(), e);
    }
    json!({
        "hops": hops,
        "end_to_end": entry(&report["end_to_end_us"], &raw.end_to_end_us),
        "exec": exec,
        "raw_chain_sched": raw.sched,
    })
}

/// One line of the terminal report: the ensemble over the raw chain.
fn overhead_line(o: &serde_json::Value) -> String {
    if o.is_null() {
        return "framework overhead: not measured (no raw chain run)".into();
    }
    let f = |v: &serde_json::Value| v.as_f64().map_or("?".into(), |x| format!("{x:.2}"));
    let mut parts = Vec::new();
    if let Some(hops) = o["hops"].as_object() {
        for (topic, h) in hops {
            parts.push(format!("{topic} hop {}x / {}x", f(&h["p50"]), f(&h["p99"])));
        }
    }
    parts.push(format!(
        "end-to-end {}x / {}x",
        f(&o["end_to_end"]["p50"]),
        f(&o["end_to_end"]["p99"])
    ));
    if let Some(exec) = o["exec"].as_object() {
        for (name, e) in exec {
            parts.push(format!(
                "{name} cycle p50 {} us over the empty {} us ({}x)",
                f(&e["ensemble_p50_us"]),
                f(&e["raw_p50_us"]),
                f(&e["p50"])
            ));
        }
    }
    format!(
        "framework overhead (ensemble / raw iceoryx2 chain, p50 / p99): {}",
        parts.join(", ")
    )
}
