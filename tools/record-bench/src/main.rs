//! `record-bench`: what `--record` (or, `--beside zenoh`, the Zenoh ground link) costs a
//! flight, measured the only way this shared, noisy machine allows: pairs of the same flight
//! without and with it, interleaved in one run, compared by their medians.
//!
//! `--beside zenoh`: the "with" flights use `--zenoh-config` (deploy/zenoh.toml: the default
//! ensemble plus `[zenoh]`), the "without" flights `--config` (default: the embedded default
//! ensemble, which is what deploy/zenoh.toml is without its `[zenoh]`; a `--config` of your own
//! must be `--zenoh-config` without it, or the pairs compare two ensembles). The bridge listens
//! where the file says (7447 in deploy/zenoh.toml: nothing else may hold it). During each real-time "with" flight this tool subscribes to everything the bridge
//! publishes, as a ground station would, and reports the vehicle_state stream's rate and
//! latency (receipt minus the sample's `t_publish_ns`, one CLOCK_MONOTONIC on one machine).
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
    /// What the "with" flights have beside the ensemble.
    #[arg(long, value_enum, default_value_t = Beside::Recorder)]
    beside: Beside,
    /// `--beside zenoh`: the ensemble file of the "with" flights.
    #[arg(long, default_value = "deploy/zenoh.toml")]
    zenoh_config: PathBuf,
}

#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
enum Beside {
    /// `--record FILE`.
    Recorder,
    /// The `[zenoh]` bridge, with a subscriber on everything it publishes.
    Zenoh,
}

/// What the ground station heard during one flight.
#[derive(Debug, Default, Clone)]
struct Heard {
    vehicle_state: u64,
    first_ns: Option<u64>,
    last_ns: u64,
    latency_ms: Vec<f64>,
    other: u64,
}

/// A ground station subscribed to `aerograsp/**` at `endpoint` until `stop`; it connects as
/// soon as the bridge listens.
fn listen(
    endpoint: String,
    stop: std::sync::Arc<std::sync::atomic::AtomicBool>,
) -> std::thread::JoinHandle<Heard> {
    use std::sync::atomic::Ordering;
    use zenoh::Wait;
    std::thread::spawn(move || {
        let heard = std::sync::Arc::new(std::sync::Mutex::new(Heard::default()));
        let session = loop {
            if stop.load(Ordering::SeqCst) {
                return Heard::default();
            }
            match aerograsp_zenoh::open_client(&endpoint) {
                Ok(s) => break s,
                Err(_) => std::thread::sleep(std::time::Duration::from_millis(100)),
            }
        };
        let h = heard.clone();
        let sub = session
            .declare_subscriber("aerograsp/**")
            .callback(move |sample| {
                let now = aerograsp_runtime::clock::monotonic_ns();
                let mut h = h.lock().unwrap_or_else(|e| e.into_inner());
                if !sample.key_expr().as_str().ends_with("/vehicle_state") {
                    h.other += 1;
                    return;
                }
                let text = sample.payload().try_to_string().unwrap_or_default();
                let t_pub = serde_json::from_str::<Value>(&text)
                    .ok()
                    .and_then(|v| v.pointer("/header/t_publish_ns").and_then(Value::as_u64));
                h.vehicle_state += 1;
                h.first_ns.get_or_insert(now);
                h.last_ns = now;
                if let Some(t) = t_pub {
                    h.latency_ms.push(now.saturating_sub(t) as f64 * 1e-6);
                }
            })
            .wait();
        while !stop.load(Ordering::SeqCst) {
            std::thread::sleep(std::time::Duration::from_millis(50));
        }
        drop(sub);
        let _ = session.close().wait();
        let h = heard.lock().unwrap_or_else(|e| e.into_inner()).clone();
        h
    })
}

fn percentile(mut v: Vec<f64>, q: f64) -> f64 {
    if v.is_empty() {
        return f64::NAN;
    }
    v.sort_by(f64::total_cmp);
    v[((q / 100.0) * (v.len() - 1) as f64).round() as usize]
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
    let with = record.is_some();
    let config = match a.beside {
        Beside::Zenoh if with => Some(&a.zenoh_config),
        _ => a.config.as_ref(),
    };
    if let Some(c) = config {
        flags.extend(["--config".into(), c.into()]);
    }
    if let (Beside::Recorder, Some(f)) = (a.beside, record) {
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
    run(&mut cmd, &format!("lockstep flight {k} {tag} it"))?;
    let s = read_json(&summary)?;
    Ok(Lockstep {
        sim_per_wall: number(&s, "/lockstep/sim_per_wall", &summary)?,
        recorder_wait_us_per_sim_s: s
            .pointer("/lockstep/recorder_wait_us_per_sim_s")
            .and_then(Value::as_f64)
            .unwrap_or(0.0),
        file_bytes: record
            .then(|| std::fs::metadata(&mcap).map(|m| m.len()).ok())
            .filter(|_| a.beside == Beside::Recorder)
            .flatten(),
    })
}

fn realtime(a: &Args, bin: &Path, k: usize, record: bool) -> Result<([f64; 2], Option<Heard>)> {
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
    let ground = match (a.beside, record) {
        (Beside::Zenoh, true) => {
            let stop = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
            Some((stop.clone(), listen(zenoh_endpoint(a)?, stop)))
        }
        _ => None,
    };
    let flown = run(&mut cmd, &format!("real-time profile {k} {tag} it"));
    let heard = ground.map(|(stop, h)| {
        stop.store(true, std::sync::atomic::Ordering::SeqCst);
        h.join().unwrap_or_default()
    });
    flown?;
    let report = dir.join("report.json");
    let r = read_json(&report)?;
    Ok((
        [
            number(&r, "/processes/attitude-ctl/wake_latency_us/p50", &report)?,
            number(&r, "/processes/attitude-ctl/wake_latency_us/p99", &report)?,
        ],
        heard,
    ))
}

/// The endpoint the "with" flights' bridge listens on.
fn zenoh_endpoint(a: &Args) -> Result<String> {
    let ens =
        aerograsp_config::Ensemble::load(&a.zenoh_config).map_err(|e| anyhow::anyhow!("{e}"))?;
    Ok(ens
        .zenoh
        .with_context(|| format!("{} has no [zenoh] section", a.zenoh_config.display()))?
        .endpoint)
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
                "record-bench: {what} pair {}/{pairs}, {} it",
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
        "beside": format!("{:?}", a.beside).to_lowercase(),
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
    let heard: Vec<Heard> = profiles.iter().filter_map(|p| p[1].1.clone()).collect();
    let profiles: Vec<[[f64; 2]; 2]> = profiles.into_iter().map(|[p, q]| [p.0, q.0]).collect();
    if !heard.is_empty() {
        let rates: Vec<f64> = heard
            .iter()
            .filter_map(|h| {
                let span = h.last_ns.saturating_sub(h.first_ns?) as f64 * 1e-9;
                (span > 0.0).then(|| (h.vehicle_state - 1) as f64 / span)
            })
            .collect();
        let lat: Vec<f64> = heard.iter().flat_map(|h| h.latency_ms.clone()).collect();
        report["zenoh_ground_station"] = json!({
            "vehicle_state_messages": heard.iter().map(|h| h.vehicle_state).collect::<Vec<_>>(),
            "other_messages": heard.iter().map(|h| h.other).collect::<Vec<_>>(),
            "median_vehicle_state_rate_hz": median(rates),
            "vehicle_state_latency_ms": {
                "p50": percentile(lat.clone(), 50.0),
                "p99": percentile(lat.clone(), 99.0),
                "max": lat.iter().copied().fold(f64::NAN, f64::max),
            },
        });
    }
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
