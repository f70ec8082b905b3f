//! `aerograsp experiment wind-grasp`: the paper's experiment. The same gusty wind and seed, the H∞
//! controller with and without the acceleration-feedback term, in lockstep; writes summary.json,
//! the Figure 9 table and the Figure 7, 8 and 10 plots.

use std::path::{Path, PathBuf};

use aerograsp_config::{Ensemble, Mode, WIND_GRASP_ENSEMBLE};
use aerograsp_experiment::{
    plot_position, plot_wind, plot_workspace, summarise, table, OmegaBounds, Trace, Window,
};
use anyhow::{bail, Context, Result};
use clap::{Args, ValueEnum};
use serde_json::Value;

use crate::ensemble::run::{run as run_ensemble, RunOptions};

#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum AfChoice {
    On,
    Off,
    Both,
}

/// The experiments there are.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum ExperimentName {
    /// The paper's comparison with and without AF in gusty fan wind (Figures 7-11).
    WindGrasp,
}

#[derive(Args, Debug)]
#[command(after_help = super::EXIT_CODES)]
pub struct ExperimentArgs {
    /// The experiment to run.
    #[arg(value_enum)]
    pub name: ExperimentName,
    /// Which arm(s) of the comparison to fly.
    #[arg(long, value_enum, default_value = "both")]
    pub af: AfChoice,
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Sim seconds per arm.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Motion-capture latency, ms.
    #[arg(long = "latency-ms", default_value_t = 10.0)]
    pub latency_ms: f64,
    /// Output directory.
    #[arg(long, default_value = "experiment")]
    pub out: PathBuf,
    /// Ensemble file to use instead of the embedded deploy/wind-grasp.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// iceoryx2 prefix stem (each arm adds -af-on / -af-off).
    #[arg(long, visible_alias = "ensemble")]
    pub prefix: Option<String>,
    #[arg(long)]
    pub quiet: bool,
}

pub fn run(a: ExperimentArgs) -> i32 {
    match experiment(a) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            1
        }
    }
}

/// The ensemble text of one arm: AF switch, latency, trace recording.
fn arm_ensemble(base: &str, af: bool, latency_ms: f64) -> Result<String> {
    let mut doc: toml_edit::DocumentMut = base.parse().context("parsing the ensemble file")?;
    doc["control"]["af"] = toml_edit::value(af);
    doc["sensors"]["mocap_latency_ms"] = toml_edit::value(latency_ms);
    doc["scenario"]["record_trace"] = toml_edit::value(true);
    Ok(doc.to_string())
}

fn experiment(a: ExperimentArgs) -> Result<i32> {
    if !(a.duration.is_finite() && a.duration > 0.0) {
        eprintln!("error: --duration must be positive");
        return Ok(2);
    }
    // Every arm records its trace in memory: refused here, before anything is allocated.
    let (max_s, why) = aerograsp_config::duration_limit_s(true);
    if a.duration > max_s {
        eprintln!("error: --duration {} s: {why} {max_s} s", a.duration);
        return Ok(2);
    }
    if let Err(e) = crate::ensemble::paths::probe_dir("--out", &a.out) {
        eprintln!("error: {e}");
        return Ok(2);
    }
    let (base, base_dir): (String, Option<PathBuf>) = match &a.config {
        Some(p) => (
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
            p.parent().map(Path::to_path_buf),
        ),
        None => (WIND_GRASP_ENSEMBLE.to_string(), None),
    };
    let arms: Vec<bool> = match a.af {
        AfChoice::On => vec![true],
        AfChoice::Off => vec![false],
        AfChoice::Both => vec![false, true],
    };
    let mut summaries = Vec::new();
    let mut traces = Vec::new();
    let mut workspace = aerograsp_manipulation::OperationalSpace::default();
    for af in arms {
        let tag = if af { "af-on" } else { "af-off" };
        let dir = a.out.join(tag);
        std::fs::create_dir_all(&dir)?;
        // The arm's ensemble file, beside a copy of its gains file.
        let text = arm_ensemble(&base, af, a.latency_ms)?;
        let cfg_path = super::write_ensemble_copy(&text, base_dir.as_deref(), &dir)?;
        let ens = match Ensemble::load(&cfg_path) {
            Ok(e) => e,
            Err(e) => {
                eprintln!("error: {e}");
                return Ok(2);
            }
        };
        eprintln!(
            "aerograsp experiment: AF {} — {} s in lockstep, seed {}, mocap latency {} ms",
            if af { "on" } else { "off" },
            a.duration,
            a.seed,
            a.latency_ms
        );
        let prefix = format!(
            "{}-{tag}",
            a.prefix
                .clone()
                .unwrap_or_else(|| ens.ensemble.name.clone())
        );
        let run_dir = dir.join("run");
        let outcome = run_ensemble(RunOptions {
            config: Some(cfg_path.clone()),
            mode: Some(Mode::Lockstep),
            duration: Some(a.duration),
            seed: Some(a.seed),
            summary: Some(dir.join("flight-summary.json")),
            prefix: Some(prefix),
            run_dir: Some(run_dir.clone()),
            quiet: a.quiet,
            ..Default::default()
        })?;
        let flight = outcome
            .summary
            .as_ref()
            .map(|s| s["flight"].clone())
            .unwrap_or(Value::Null);
        let verdict = flight["outcome"]
            .as_str()
            .unwrap_or("not judged")
            .to_string();
        eprintln!("aerograsp experiment: AF {tag}: flight {verdict}");
        if outcome.code != 0 {
            bail!(
                "the AF-{} flight failed (exit {}, flight {verdict})",
                if af { "on" } else { "off" },
                outcome.code
            );
        }
        let trace = Trace::load(run_dir.join("trace.jsonl"))
            .map_err(|e| anyhow::anyhow!("reading the trace: {e}"))?;
        let fan_cycles: Option<u32> = std::fs::read_to_string(run_dir.join("trace-meta.json"))
            .ok()
            .and_then(|t| serde_json::from_str::<Value>(&t).ok())
            .and_then(|v| v["fan_cycles"].as_u64())
            .map(|n| n as u32);
        let mut s = arm_summary(&trace, &ens, a.duration, fan_cycles)?;
        if let Some(o) = s.as_object_mut() {
            o.insert("flight".into(), flight);
        }
        workspace = ens.arm_ctl.workspace;
        std::fs::copy(run_dir.join("trace.jsonl"), dir.join("trace.jsonl"))?;
        summaries.push(s);
        traces.push(trace);
    }
    let json = Value::Array(summaries.clone());
    std::fs::write(
        a.out.join("summary.json"),
        serde_json::to_string_pretty(&json)? + "\n",
    )?;
    if summaries.len() == 2 {
        let without: aerograsp_experiment::ArmSummary =
            serde_json::from_value(summaries[0].clone())?;
        let with: aerograsp_experiment::ArmSummary = serde_json::from_value(summaries[1].clone())?;
        println!("{}", table(&without, &with));
    } else {
        println!("{}", serde_json::to_string_pretty(&summaries[0])?);
    }
    let refs: Vec<&Trace> = traces.iter().collect();
    let omega = omega_bounds(&workspace);
    plot_position(&a.out, &refs).map_err(|e| anyhow::anyhow!("{e}"))?;
    plot_workspace(&a.out, &refs, omega).map_err(|e| anyhow::anyhow!("{e}"))?;
    plot_wind(&a.out, &traces[0]).map_err(|e| anyhow::anyhow!("{e}"))?;
    eprintln!(
        "aerograsp experiment: wrote summary.json, fig7_wind.png, fig8_position.png, fig10_workspace.png in {}",
        a.out.display()
    );
    Ok(0)
}

fn omega_bounds(w: &aerograsp_manipulation::OperationalSpace) -> OmegaBounds {
    OmegaBounds {
        l_min: w.l_min_m,
        l_max: w.l_max_m,
        yaw_half_range: (w.yaw_range_deg / 2.0).to_radians(),
        pitch_min: w.pitch_min_deg.to_radians(),
        pitch_max: w.pitch_max_deg.to_radians(),
    }
}

/// One arm's summary: errors over the hover window; Ω figures from the start of the grasp
/// sequence to the moment the object is caught (a carried object is no longer a target to keep
/// in Ω); wind statistics over the whole flight after take-off (many fan cycles).
fn arm_summary(
    trace: &Trace,
    ens: &Ensemble,
    duration: f64,
    fan_cycles: Option<u32>,
) -> Result<Value> {
    let sc = &ens.scenario;
    let airborne = sc.takeoff_start_s + sc.takeoff_duration_s;
    let t0 = (duration - sc.hover_window_s).max(airborne);
    let end = duration + 1e-9;
    let succeeded = trace
        .samples
        .last()
        .map(|s| s.grasp_phase == "done" && s.held)
        .unwrap_or(false);
    let err = |e: aerograsp_experiment::ExperimentError| anyhow::anyhow!("{e}");
    let full = summarise(trace, Window::new(t0, end), fan_cycles, succeeded).map_err(err)?;
    let grasp_start = sc
        .grasp_start_s
        .unwrap_or(airborne + 2.0)
        .min(duration - 0.05);
    let caught = trace
        .samples
        .iter()
        .find(|s| s.held && s.t_s >= grasp_start)
        .map(|s| s.t_s)
        .unwrap_or(end);
    let omega = summarise(
        trace,
        Window::new(grasp_start, caught.max(grasp_start + 0.05)),
        fan_cycles,
        succeeded,
    )
    .map_err(err)?;
    let wind = summarise(trace, Window::new(airborne, end), fan_cycles, succeeded).map_err(err)?;
    let mut v = serde_json::to_value(&full)?;
    let wind_v = serde_json::to_value(&wind)?;
    if let Some(o) = v.as_object_mut() {
        o.insert(
            "target_in_workspace_fraction".into(),
            serde_json::json!(omega.target_in_workspace_fraction),
        );
        o.insert(
            "workspace_exits".into(),
            serde_json::json!(omega.workspace_exits),
        );
        let omega_v = serde_json::to_value(&omega)?;
        for k in ["fan_cycles_detected", "fan_cycles_with_target_outside"] {
            if let Some(x) = omega_v.get(k) {
                o.insert(format!("{k}_in_workspace_window"), x.clone());
            }
        }
        o.insert(
            "workspace_window_s".into(),
            serde_json::json!([grasp_start, caught.min(duration)]),
        );
        for k in ["wind_mean_mps", "wind_std_mps", "wind_variance_below_0p9hz"] {
            if let Some(x) = wind_v.get(k) {
                o.insert(k.into(), x.clone());
            }
        }
        o.insert(
            "wind_window_s".into(),
            serde_json::json!([airborne, duration]),
        );
        let phase = trace.samples.last().map(|s| s.grasp_phase.clone());
        o.insert("final_grasp_phase".into(), serde_json::json!(phase));
    }
    Ok(v)
}
