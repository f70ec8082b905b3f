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
    /// The paper's claim as a rate: wind-grasp over many seeds, AF off and on, both grasp
    /// policies, MODEL.md §8's imperfect vehicle and seeded fan phases; writes rate.json,
    /// the table and rate.png.
    WindGraspRate,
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
    /// wind-grasp-rate: fly seeds 1..=N.
    #[arg(long, value_name = "N", default_value_t = 100)]
    pub seeds: u64,
    /// wind-grasp-rate: flights at once (default: the CPUs this process may use).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Sim seconds per arm.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Motion-capture latency, ms.
    #[arg(long = "latency-ms", default_value_t = 10.0)]
    pub latency_ms: f64,
    /// Output directory (default: `experiment`; `rate` for wind-grasp-rate).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Ensemble file to use instead of the embedded deploy/wind-grasp.toml.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// iceoryx2 prefix stem (each arm adds -af-on / -af-off).
    #[arg(long, visible_alias = "ensemble")]
    pub prefix: Option<String>,
    #[arg(long)]
    pub quiet: bool,
    /// Set a field of the ensemble file before flying, `KEY=VALUE` with KEY a dotted path
    /// (`wind.fan.mean_mps=3.5`, `process[3].rate_hz=250`) and VALUE a TOML value (a bare word
    /// is a string). Repeatable; applied in order, then the file is validated as usual.
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_set)]
    pub set: Vec<(String, String)>,
    /// Write no plots (the summary and traces only): what `aerograsp sweep` runs.
    #[arg(long)]
    pub no_plots: bool,
    /// Fly MODEL.md §8's imperfect vehicle: a plant drawn off the controllers' model, rotor
    /// vibration on the IMU, a 0.3 kg object, the fan 30° off the arm's plane, the target
    /// sensed through motion capture (the `--set` edits in IMPERFECTIONS, before yours).
    #[arg(long)]
    pub imperfect: bool,
    /// Feed the observers' Δ̂ back without Q(s) (`observer.*.low_pass = false`), to show what
    /// the low-pass is for.
    #[arg(long)]
    pub without_q: bool,
    /// Record each arm's flight into MCAP: FILE `wg.mcap` gives `wg-af-off.mcap` and
    /// `wg-af-on.mcap` (as `up --record`).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
}

/// MODEL.md §8's imperfections as `--set` edits of the experiment's file: what `--imperfect`
/// and `experiment wind-grasp-rate` fly.
pub const IMPERFECTIONS: [(&str, &str); 5] = [
    ("plant_mismatch.enabled", "true"),
    ("sensors.rotor_vibration", "true"),
    ("target.mass_kg", "0.3"),
    // axis_deg, the canonical name of azimuth_deg (a file may use either, not both).
    ("wind.fan.axis_deg", "30"),
    ("target.sensed", "true"),
];

/// The edits of `--without-q`.
pub const WITHOUT_Q: [(&str, &str); 2] = [
    ("observer.translational.low_pass", "false"),
    ("observer.rotational.low_pass", "false"),
];

/// The `--set` edits a run applies: `--imperfect`'s, `--without-q`'s, then the user's own.
pub fn run_sets(
    imperfect: bool,
    without_q: bool,
    user: &[(String, String)],
) -> Vec<(String, String)> {
    let own = |list: &[(&str, &str)]| -> Vec<(String, String)> {
        list.iter()
            .map(|(k, v)| (k.to_string(), v.to_string()))
            .collect()
    };
    let mut sets = Vec::new();
    if imperfect {
        sets.extend(own(&IMPERFECTIONS));
    }
    if without_q {
        sets.extend(own(&WITHOUT_Q));
    }
    sets.extend(user.iter().cloned());
    sets
}

/// The recording of arm `tag` for `--record FILE`: FILE's stem, `-TAG`, FILE's extension.
pub fn arm_recording(file: &Path, tag: &str) -> PathBuf {
    let stem = file
        .file_stem()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_else(|| "recording".into());
    let ext = file
        .extension()
        .map(|e| e.to_string_lossy().into_owned())
        .unwrap_or_else(|| "mcap".into());
    file.with_file_name(format!("{stem}-{tag}.{ext}"))
}

/// `KEY=VALUE` of `--set`.
pub fn parse_set(s: &str) -> Result<(String, String), String> {
    let (k, v) = s
        .split_once('=')
        .ok_or_else(|| format!("{s:?}: expected KEY=VALUE"))?;
    let k = k.trim();
    if k.is_empty() {
        return Err(format!("{s:?}: the key is empty"));
    }
    Ok((k.to_string(), v.trim().to_string()))
}

/// Apply `--set KEY=VALUE` edits to an ensemble file's text. A KEY names a table path with
/// optional array indices (`process[2].rate_hz`); a missing table is created, a missing index
/// is an error. VALUE is read as TOML (`3.5`, `true`, `"x"`, `[1, 2]`), else taken as a string.
/// What the edits mean is checked afterwards, by loading the file like any other.
pub fn apply_sets(text: &str, sets: &[(String, String)]) -> Result<String> {
    let mut doc: toml_edit::DocumentMut = text.parse().context("parsing the ensemble file")?;
    for (key, raw) in sets {
        let value = set_value(raw);
        let parts: Vec<&str> = key.split('.').collect();
        set_path(doc.as_table_mut(), key, &parts, value)?;
    }
    Ok(doc.to_string())
}

/// A `--set` VALUE as the file gets it: TOML if it reads as TOML, else the text as a string.
pub fn set_value(raw: &str) -> toml_edit::Value {
    raw.parse().unwrap_or_else(|_| toml_edit::Value::from(raw))
}

/// The text of the experiment's ensemble file (`--config`, else the embedded one) and the
/// folder its gains files are read from (None: the embedded gains).
pub fn base_text(config: Option<&Path>) -> Result<(String, Option<PathBuf>)> {
    Ok(match config {
        Some(p) => (
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
            p.parent().map(Path::to_path_buf),
        ),
        None => (WIND_GRASP_ENSEMBLE.to_string(), None),
    })
}

fn set_path(
    table: &mut dyn toml_edit::TableLike,
    key: &str,
    parts: &[&str],
    value: toml_edit::Value,
) -> Result<()> {
    let Some((part, rest)) = parts.split_first() else {
        bail!("--set {key}: empty key");
    };
    let (name, index) = match part.split_once('[') {
        Some((n, tail)) => {
            let idx: usize = tail
                .strip_suffix(']')
                .and_then(|x| x.parse().ok())
                .with_context(|| format!("--set {key}: bad index in {part:?}"))?;
            (n, Some(idx))
        }
        None => (*part, None),
    };
    if name.is_empty() {
        bail!("--set {key}: an empty name in the key");
    }
    match (index, rest.is_empty()) {
        (None, true) => {
            table.insert(name, toml_edit::Item::Value(value));
            Ok(())
        }
        (None, false) => {
            if table.get(name).is_none() {
                table.insert(name, toml_edit::Item::Table(toml_edit::Table::new()));
            }
            let next = table
                .get_mut(name)
                .and_then(|i| i.as_table_like_mut())
                .with_context(|| format!("--set {key}: {name:?} is not a table"))?;
            set_path(next, key, rest, value)
        }
        (Some(_), true) => {
            bail!("--set {key}: a whole table cannot be set; name one of its fields")
        }
        (Some(idx), false) => {
            let arr = table
                .get_mut(name)
                .and_then(|i| i.as_array_of_tables_mut())
                .with_context(|| {
                    format!("--set {key}: the file has no array of tables {name:?}")
                })?;
            let len = arr.len();
            let t = arr
                .get_mut(idx)
                .with_context(|| format!("--set {key}: {name:?} has {len} entries, no [{idx}]"))?;
            set_path(t, key, rest, value)
        }
    }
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
    if a.name == ExperimentName::WindGraspRate {
        return super::rate::rate(&a);
    }
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("experiment"));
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
    if let Err(e) = crate::ensemble::paths::probe_dir("--out", &out) {
        eprintln!("error: {e}");
        return Ok(2);
    }
    let (base, base_dir) = base_text(a.config.as_deref())?;
    let sets = run_sets(a.imperfect, a.without_q, &a.set);
    let base = match apply_sets(&base, &sets) {
        Ok(t) => t,
        Err(e) => {
            eprintln!("error: {e:#}");
            return Ok(2);
        }
    };
    let arms: Vec<bool> = match a.af {
        AfChoice::On => vec![true],
        AfChoice::Off => vec![false],
        AfChoice::Both => vec![false, true],
    };
    // A summary left by an earlier run in this folder must not pass for this one's.
    let _ = std::fs::remove_file(out.join("summary.json"));
    let mut lost = false;
    let mut summaries = Vec::new();
    let mut traces = Vec::new();
    let mut workspace = aerograsp_manipulation::OperationalSpace::default();
    let mut last_ensemble: Option<Ensemble> = None;
    for af in arms {
        let tag = if af { "af-on" } else { "af-off" };
        let dir = out.join(tag);
        std::fs::create_dir_all(&dir)?;
        // The arm's ensemble file, beside a copy of its gains file.
        let text = arm_ensemble(&base, af, a.latency_ms)?;
        let cfg_path = super::write_ensemble_copy(&text, base_dir.as_deref(), &dir)?;
        let ens = match Ensemble::load(&cfg_path) {
            Ok(e) => e,
            Err(e) => {
                eprintln!("error: {e}");
                if !sets.is_empty() {
                    eprintln!("(the file is the experiment's with --set applied)");
                }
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
            record: a.record.as_deref().map(|f| arm_recording(f, tag)),
            play_back: None,
            no_ground_link: true,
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
        // A lost flight (exit 3) is a result: its arm is judged like the other (its grasp
        // failed with it) and the experiment exits 3 at the end. Anything else stops it.
        // A flight lost because a process failed is a software failure, not a result.
        let judged = outcome.code == 0 || (outcome.code == 3 && !outcome.software_failed);
        lost |= judged && outcome.code == 3;
        if !judged {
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
        if outcome.code == 3 {
            s["grasp_succeeded"] = false.into();
            if s["grasp_fail_reason"].is_null() {
                s["grasp_fail_reason"] = format!("flight_{verdict}").into();
            }
        }
        if let Some(o) = s.as_object_mut() {
            o.insert("flight".into(), flight);
            let plant = outcome.summary.as_ref().map(|s| s["plant"].clone());
            o.insert("plant".into(), plant.unwrap_or(Value::Null));
            o.insert("imperfect".into(), a.imperfect.into());
            o.insert("low_pass_q".into(), (!a.without_q).into());
        }
        workspace = ens.arm_ctl.workspace;
        last_ensemble = Some(ens.clone());
        std::fs::copy(run_dir.join("trace.jsonl"), dir.join("trace.jsonl"))?;
        summaries.push(s);
        traces.push(trace);
    }
    let json = Value::Array(summaries.clone());
    std::fs::write(
        out.join("summary.json"),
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
    if a.no_plots {
        eprintln!(
            "aerograsp experiment: wrote summary.json in {}",
            out.display()
        );
        return Ok(if lost { 3 } else { 0 });
    }
    let refs: Vec<&Trace> = traces.iter().collect();
    let omega = omega_bounds(&workspace);
    plot_position(&out, &refs).map_err(|e| anyhow::anyhow!("{e}"))?;
    plot_workspace(&out, &refs, omega).map_err(|e| anyhow::anyhow!("{e}"))?;
    plot_wind(&out, &traces[0]).map_err(|e| anyhow::anyhow!("{e}"))?;
    let ens_of_last = last_ensemble.context("no arm flew")?;
    draw_grasp_moment(&out, &refs, &ens_of_last)?;
    eprintln!(
        "aerograsp experiment: wrote summary.json, fig7_wind.png, fig8_position.png, fig10_workspace.png, fig11_grasp_moment.png in {}",
        out.display()
    );
    if lost {
        eprintln!("aerograsp experiment: a flight was lost (exit 3); its arm is in summary.json");
        return Ok(3);
    }
    Ok(0)
}

/// Figure 11's analogue for `traces` (flown with `ens`'s vehicle, arm and Ω) into
/// `dir/fig11_grasp_moment.png`.
pub fn draw_grasp_moment(dir: &Path, traces: &[&Trace], ens: &Ensemble) -> Result<PathBuf> {
    let params = &ens.vehicle;
    let arm_points = |q: &[f64; 7]| -> Vec<[f64; 3]> {
        let q = aerograsp_models::JointVector::from(*q);
        aerograsp_models::arm::forward_kinematics(&q, &params.arm)
            .to_body(&params.arm)
            .origins
            .iter()
            .map(|o| [o.x, o.y, o.z])
            .collect()
    };
    let outline = aerograsp_experiment::VehicleOutline {
        arm_points: &arm_points,
        rotors_body: aerograsp_models::mixer::rotor_positions(params.rotor_distance_m)
            .iter()
            .map(|r| [r.x, r.y, r.z])
            .collect(),
        omega: omega_bounds(&ens.arm_ctl.workspace),
    };
    aerograsp_experiment::plot_grasp_moment(dir, traces, ens.scenario.grasp_start_s(), &outline)
        .map_err(|e| anyhow::anyhow!("{e}"))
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
    let grasp_start = sc.grasp_start_s().min(duration - 0.05);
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
        o.insert(
            "grasp_policy".into(),
            serde_json::json!(ens.arm_ctl.grasp_policy.name()),
        );
        let reason = trace
            .samples
            .last()
            .map(|s| s.grasp_fail_reason.clone())
            .filter(|r| !r.is_empty());
        o.insert("grasp_fail_reason".into(), serde_json::json!(reason));
        let time_to_grasp = (caught <= duration).then_some(caught - grasp_start);
        o.insert("time_to_grasp_s".into(), serde_json::json!(time_to_grasp));
        // Position and Ω over one window (grasp start → catch, or the end): what the rate
        // experiment compares, so that an arm is not judged on two different stretches.
        o.insert(
            "grasp_window".into(),
            serde_json::json!({
                "window_s": [grasp_start, caught.min(duration)],
                "along_wind_mean_abs_m": omega.along_wind.map(|a| a.mean_abs),
                "along_wind_std_abs_m": omega.along_wind.map(|a| a.std_abs),
                "yaw_mean_abs_rad": omega.yaw_error_rad.mean_abs,
                "target_in_workspace_fraction": omega.target_in_workspace_fraction,
            }),
        );
        o.insert("lift".into(), lift_figures(trace));
    }
    Ok(v)
}

/// The position error while the arm lifts the caught object (`null` if it never lifted): its
/// mass is the step the flight controllers do not know of.
fn lift_figures(trace: &Trace) -> Value {
    let e: Vec<f64> = trace
        .samples
        .iter()
        .filter(|s| s.grasp_phase == "lift" || s.grasp_phase == "retreat")
        .map(|s| {
            let [x, y, z] = s.position_error_m;
            (x * x + y * y + z * z).sqrt()
        })
        .collect();
    if e.is_empty() {
        return Value::Null;
    }
    let rms = (e.iter().map(|v| v * v).sum::<f64>() / e.len() as f64).sqrt();
    let max = e.iter().copied().fold(0.0, f64::max);
    serde_json::json!({ "samples": e.len(), "position_error_rms_m": rms, "position_error_max_m": max })
}

#[cfg(test)]
mod set_tests {
    use super::*;

    fn sets(kv: &[&str]) -> Vec<(String, String)> {
        kv.iter().map(|s| parse_set(s).unwrap()).collect()
    }

    #[test]
    fn set_edits_fields_tables_and_indexed_entries() {
        let text =
            "[ensemble]\nname = \"a\"\n\n[[process]]\nname = \"p\"\n\n[[process]]\nname = \"q\"\n";
        let out = apply_sets(
            text,
            &sets(&[
                "ensemble.seed=7",
                "wind.fan.mean_mps=3.5",
                "process[1].rate_hz=250",
                "arm_ctl.grasp_policy=scheduled",
            ]),
        )
        .unwrap();
        let v: toml_edit::DocumentMut = out.parse().unwrap();
        assert_eq!(v["ensemble"]["seed"].as_integer(), Some(7));
        assert_eq!(v["ensemble"]["name"].as_str(), Some("a"));
        assert_eq!(v["wind"]["fan"]["mean_mps"].as_float(), Some(3.5));
        assert_eq!(v["process"][1]["rate_hz"].as_integer(), Some(250));
        assert!(v["process"][0].get("rate_hz").is_none());
        assert_eq!(v["arm_ctl"]["grasp_policy"].as_str(), Some("scheduled"));
    }

    #[test]
    fn set_refuses_what_it_cannot_place() {
        let text = "[ensemble]\nname = \"a\"\n[[process]]\nname = \"p\"\n";
        for (kv, says) in [
            ("process[3].rate_hz=1", "has 1 entries"),
            ("ensemble.name.x=1", "is not a table"),
            ("process[0]=1", "whole table"),
            ("variant[0].af=true", "no array of tables"),
        ] {
            let e = apply_sets(text, &sets(&[kv])).unwrap_err().to_string();
            assert!(e.contains(says), "{kv}: {e}");
        }
        assert!(parse_set("novalue").is_err());
        assert!(parse_set("=3").is_err());
    }
}
