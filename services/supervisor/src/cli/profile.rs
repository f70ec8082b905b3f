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
    #[arg(long)]
    pub seed: Option<u64>,
    #[arg(long)]
    pub quiet: bool,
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
    println!(
        "criteria (this run): {}",
        serde_json::to_string_pretty(&crit)?
    );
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
