//! `record-bench`: what `--record` costs a flight, measured the only way this shared, noisy
//! machine allows: pairs of the same flight without and with the recorder, interleaved in one
//! run, compared by their medians.
//!
//! Lockstep: `aerograsp up --mode lockstep --duration D` pairs; the figure is the summary's
//! `lockstep.sim_per_wall` (the clock master's own first-to-last tick, start-up excluded) and
//! `lockstep.recorder_wait_us_per_sim_s` (how long the clock waited for the recorder).
//! Real time (`--realtime-pairs N`): `aerograsp profile --rt fifo` pairs; the figure is
//! attitude-ctl's wake-up p50 / p99. Prints one JSON document on stdout; progress on stderr.

use std::ffi::OsString;
use std::path::{Path, PathBuf};
use std::process::Command;

use aerograsp_experiment::sweep::figure_stats;
use anyhow::{bail, Context, Result};
use clap::Parser;
use serde_json::{json, Value};

#[derive(Parser, Debug)]
#[command(about, version)]
struct Args {
    /// The aerograsp binary (default: the one beside this tool).
    #[arg(long)]
    aerograsp: Option<PathBuf>,
    /// Ensemble file (default: the embedded default ensemble).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Lockstep pairs (without, with) to run.
    #[arg(long, default_value_t = 6)]
    pairs: usize,
    /// Sim seconds of each lockstep flight.
    #[arg(long, default_value_t = 30.0)]
    duration: f64,
    /// Real-time `profile --rt fifo` pairs to run (0: none).
    #[arg(long, default_value_t = 0)]
    realtime_pairs: usize,
    /// Seconds of each real-time flight.
    #[arg(long, default_value_t = 15.0)]
    realtime_duration: f64,
    /// Where the flights' files go (kept: the recordings and summaries behind each figure).
    #[arg(long, default_value = "record-bench")]
    out: PathBuf,
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    let n = v.len();
    if n == 0 {
        return f64::NAN;
    }
    if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    }
}

fn run(cmd: &mut Command, what: &str) -> Result<()> {
    let out = cmd.output().with_context(|| format!("starting {what}"))?;
    if !out.status.success() {
        bail!(
            "{what} failed ({}):\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
                .lines()
                .rev()
                .take(20)
                .collect::<Vec<_>>()
                .into_iter()
                .rev()
                .collect::<Vec<_>>()
                .join("\n")
        );
    }
    Ok(())
}

fn read_json(path: &Path) -> Result<Value> {
    let text =
        std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str(&text).with_context(|| format!("parsing {}", path.display()))
}

fn number(v: &Value, pointer: &str, file: &Path) -> Result<f64> {
    v.pointer(pointer)
        .and_then(Value::as_f64)
        .with_context(|| format!("{} has no number at {pointer}", file.display()))
}

struct Lockstep {
    sim_per_wall: f64,
    recorder_wait_us_per_sim_s: f64,
    file_bytes: Option<u64>,
}

/// The flags every flight of the benchmark takes after its subcommand's own: a prefix of its
/// own, the ensemble file, and `--record FILE` when it is recorded.
fn common_flags(a: &Args, kind: &str, k: usize, tag: &str, record: Option<&Path>) -> Vec<OsString> {
    let mut flags: Vec<OsString> = vec![
        "--prefix".into(),
        format!("recbench-{kind}-{}-{k}-{tag}", std::process::id()).into(),
    ];
    if let Some(c) = &a.config {
        flags.extend(["--config".into(), c.into()]);
    }
    if let Some(f) = record {
        flags.extend(["--record".into(), f.into()]);
    }
    flags
}

fn tag(record: bool) -> &'static str {
    if record {
        "with"
    } else {
        "without"
    }
}

fn lockstep(a: &Args, bin: &Path, k: usize, record: bool) -> Result<Lockstep> {
    let tag = tag(record);
    let summary = a.out.join(format!("lockstep-{k}-{tag}.json"));
    let mcap = a.out.join(format!("lockstep-{k}.mcap"));
    let mut cmd = Command::new(bin);
    cmd.args(["up", "--mode", "lockstep", "--duration"])
        .arg(a.duration.to_string())
        .arg("--summary")
        .arg(&summary)
        .args(common_flags(
            a,
            "ls",
            k,
            tag,
            record.then_some(mcap.as_path()),
        ));
    run(&mut cmd, &format!("lockstep flight {k} {tag} the recorder"))?;
    let s = read_json(&summary)?;
    Ok(Lockstep {
        sim_per_wall: number(&s, "/lockstep/sim_per_wall", &summary)?,
        recorder_wait_us_per_sim_s: s
            .pointer("/lockstep/recorder_wait_us_per_sim_s")
            .and_then(Value::as_f64)
            .unwrap_or(0.0),
        file_bytes: record
            .then(|| std::fs::metadata(&mcap).map(|m| m.len()).ok())
            .flatten(),
    })
}

fn realtime(a: &Args, bin: &Path, k: usize, record: bool) -> Result<[f64; 2]> {
    let tag = tag(record);
    let dir = a.out.join(format!("realtime-{k}-{tag}"));
    let mcap = a.out.join(format!("realtime-{k}.mcap"));
    let mut cmd = Command::new(bin);
    cmd.args(["profile", "--rt", "fifo", "--duration"])
        .arg(a.realtime_duration.to_string())
        .arg("--out")
        .arg(&dir)
        .args(common_flags(
            a,
            "rt",
            k,
            tag,
            record.then_some(mcap.as_path()),
        ));
    run(
        &mut cmd,
        &format!("real-time profile {k} {tag} the recorder"),
    )?;
    let report = dir.join("report.json");
    let r = read_json(&report)?;
    Ok([
        number(&r, "/processes/attitude-ctl/wake_latency_us/p50", &report)?,
        number(&r, "/processes/attitude-ctl/wake_latency_us/p99", &report)?,
    ])
}

/// `pairs` pairs of flights, `[without, with]` the recorder each, interleaved and alternating
/// which goes first, so that a drift in the machine's load falls on both.
fn interleaved<T>(
    what: &str,
    pairs: usize,
    mut fly: impl FnMut(usize, bool) -> Result<T>,
) -> Result<Vec<[T; 2]>> {
    let mut out = Vec::with_capacity(pairs);
    for k in 0..pairs {
        let order = if k % 2 == 0 {
            [false, true]
        } else {
            [true, false]
        };
        let mut got = [None, None];
        for record in order {
            eprintln!(
                "record-bench: {what} pair {}/{pairs}, {} the recorder",
                k + 1,
                tag(record)
            );
            got[record as usize] = Some(fly(k, record)?);
        }
        let [Some(plain), Some(rec)] = got else {
            unreachable!("both flights of a pair ran");
        };
        out.push([plain, rec]);
    }
    Ok(out)
}

fn main() -> Result<()> {
    let a = Args::parse();
    if a.pairs == 0 && a.realtime_pairs == 0 {
        bail!("nothing to measure: --pairs and --realtime-pairs are both 0");
    }
    let bin = match &a.aerograsp {
        Some(b) => b.clone(),
        None => std::env::current_exe()?
            .parent()
            .context("this tool's folder")?
            .join("aerograsp"),
    };
    if !bin.exists() {
        bail!(
            "{} not found: build it (cargo build --release) or pass --aerograsp",
            bin.display()
        );
    }
    std::fs::create_dir_all(&a.out).with_context(|| format!("creating {}", a.out.display()))?;

    let flights = interleaved("lockstep", a.pairs, |k, record| {
        lockstep(&a, &bin, k, record)
    })?;
    let mut report = json!({
        "duration_s": a.duration,
        "pairs": flights.iter().map(|[plain, rec]| json!({
            "without": {"sim_per_wall": plain.sim_per_wall},
            "with": {"sim_per_wall": rec.sim_per_wall,
                     "recorder_wait_us_per_sim_s": rec.recorder_wait_us_per_sim_s,
                     "file_bytes": rec.file_bytes},
        })).collect::<Vec<_>>(),
    });
    if !flights.is_empty() {
        let speed = |i: usize| {
            flights
                .iter()
                .map(|f| f[i].sim_per_wall)
                .collect::<Vec<_>>()
        };
        let (m0, m1) = (median(speed(0)), median(speed(1)));
        // Per pair, 1 − with/without: drift in the machine's speed between pairs cancels.
        let paired: Vec<f64> = flights
            .iter()
            .map(|[plain, rec]| 1.0 - rec.sim_per_wall / plain.sim_per_wall)
            .collect();
        let waits: Vec<f64> = flights
            .iter()
            .map(|[_, rec]| rec.recorder_wait_us_per_sim_s)
            .collect();
        let sizes: Vec<f64> = flights
            .iter()
            .filter_map(|[_, rec]| rec.file_bytes)
            .map(|b| b as f64 / (a.duration / 60.0) / 1e6)
            .collect();
        report["lockstep"] = json!({
            "median_sim_per_wall_without": m0,
            "median_sim_per_wall_with": m1,
            // Slower by this fraction of the unrecorded speed (the ≤ 5 % target).
            "slower_fraction": 1.0 - m1 / m0,
            "median_paired_slower_fraction": median(paired.clone()),
            // {n, mean, std, ci95}: the sweep's own statistics (Student's t interval of the mean).
            "paired_slower_fraction": figure_stats(&paired),
            "flights_the_clock_waited_for_the_recorder": waits.iter().filter(|w| **w > 0.0).count(),
            "median_recorder_wait_us_per_sim_s": median(waits),
            "median_file_mb_per_min": median(sizes),
        });
    }
    let profiles = interleaved("real-time", a.realtime_pairs, |k, record| {
        realtime(&a, &bin, k, record)
    })?;
    if !profiles.is_empty() {
        let figure = |i: usize, j: usize| median(profiles.iter().map(|p| p[i][j]).collect());
        report["realtime"] = json!({
            "duration_s": a.realtime_duration,
            "pairs": profiles.iter().map(|p| json!({
                "without": {"attitude_wake_p50_us": p[0][0], "attitude_wake_p99_us": p[0][1]},
                "with": {"attitude_wake_p50_us": p[1][0], "attitude_wake_p99_us": p[1][1]},
            })).collect::<Vec<_>>(),
            "median_attitude_wake_p50_us_without": figure(0, 0),
            "median_attitude_wake_p50_us_with": figure(1, 0),
            "median_attitude_wake_p99_us_without": figure(0, 1),
            "median_attitude_wake_p99_us_with": figure(1, 1),
        });
    }
    println!("{}", serde_json::to_string_pretty(&report)?);
    Ok(())
}
