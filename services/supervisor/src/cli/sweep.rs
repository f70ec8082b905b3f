//! `aerograsp sweep`: one experiment over many seeds, as lockstep flights in parallel (one per
//! CPU by default; each run takes the least-shared CPU itself and has its own prefix), then
//! `sweep.json`, `sweep.csv` and a table of means, standard deviations and 95 % intervals per
//! arm. The same runs can go to a cluster: `--emit-jobs FILE` writes one self-contained shell
//! line per run, and `--collect DIR` merges what they left into the same `sweep.json`. A local
//! sweep is exactly that: plan, run each line's command, collect.
//!
//! Layout of DIR: `sweep-plan.json` (what was asked), `runs/seed-N/` (that run's experiment
//! output), `runs/seed-N.log` (its stdout and stderr), `runs/seed-N.exit` (its exit code).

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use aerograsp_experiment::sweep::{figure_stats, rate_stats};
use anyhow::{bail, Context, Result};
use clap::Args;
use serde::{Deserialize, Serialize};
use serde_json::{json, Map, Value};

use super::experiment::{parse_set, AfChoice, ExperimentName};

#[derive(Args, Debug)]
#[command(
    after_help = "Exit codes: 0 every run flew and was collected, 1 some run failed \
(it is kept in sweep.json with ok = false, its exit code and the end of its log), \
2 the arguments were refused (nothing ran), 3 every run was collected but some flight was lost \
(its arms are in sweep.json; runs_with_a_lost_flight counts them).

Examples:
  aerograsp sweep --experiment wind-grasp --seeds 1-100 --out sweep
  aerograsp sweep --experiment wind-grasp --seeds 1-20 --set wind.fan.mean_mps=4 --out strong
  aerograsp sweep --experiment wind-grasp --seeds 1-500 --out big --emit-jobs big/jobs.sh
  aerograsp sweep --collect big"
)]
pub struct SweepArgs {
    /// The experiment every run flies.
    #[arg(long, value_enum, required_unless_present = "collect")]
    pub experiment: Option<ExperimentName>,
    /// Seeds: `1-100`, `1,5,9`, or both (`1-10,50`).
    #[arg(long, value_parser = parse_seeds, required_unless_present = "collect")]
    pub seeds: Option<Seeds>,
    /// Which arm(s) of the comparison each run flies.
    #[arg(long, value_enum, default_value = "both")]
    pub af: AfChoice,
    /// Sim seconds per arm.
    #[arg(long, default_value_t = 60.0)]
    pub duration: f64,
    /// Motion-capture latency, ms (the experiment's default if not given).
    #[arg(long = "latency-ms")]
    pub latency_ms: Option<f64>,
    /// Ensemble file to use instead of the experiment's embedded one.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// A field of the ensemble file for every run, `KEY=VALUE` (as `experiment --set`);
    /// recorded in each entry of sweep.json. Repeatable.
    #[arg(long = "set", value_name = "KEY=VALUE", value_parser = parse_set)]
    pub set: Vec<(String, String)>,
    /// Every run flies MODEL.md §8's imperfect vehicle (`experiment --imperfect`).
    #[arg(long)]
    pub imperfect: bool,
    /// Every run feeds Δ̂ back without Q(s) (`experiment --without-q`).
    #[arg(long)]
    pub without_q: bool,
    /// Runs at once. Default: the CPUs this process may use.
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Output directory.
    #[arg(long, default_value = "sweep")]
    pub out: PathBuf,
    /// Write one shell line per run to FILE (to run anywhere: a Slurm job array, GNU parallel),
    /// plus DIR/sweep-plan.json; run nothing. `--collect DIR` merges their outputs afterwards.
    #[arg(long, value_name = "FILE")]
    pub emit_jobs: Option<PathBuf>,
    /// Merge the outputs of a sweep's runs in DIR (local or emitted) into DIR/sweep.json,
    /// DIR/sweep.csv and the table; run nothing.
    #[arg(long, value_name = "DIR", conflicts_with_all = ["experiment", "seeds", "emit_jobs"])]
    pub collect: Option<PathBuf>,
    /// No progress bar (one line per finished run instead).
    #[arg(long)]
    pub quiet: bool,
}

/// A list of seeds, in order, without repeats.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Seeds(pub Vec<u64>);

/// `1-100`, `3,7,9`, `1-10,50`: at most 100 000 seeds.
pub fn parse_seeds(s: &str) -> Result<Seeds, String> {
    let mut out: Vec<u64> = Vec::new();
    for part in s.split(',').map(str::trim).filter(|p| !p.is_empty()) {
        let (a, b) = match part.split_once('-') {
            Some((a, b)) => (a.trim(), b.trim()),
            None => (part, part),
        };
        let a: u64 = a
            .parse()
            .map_err(|_| format!("{part:?}: not a seed or a range A-B"))?;
        let b: u64 = b
            .parse()
            .map_err(|_| format!("{part:?}: not a seed or a range A-B"))?;
        if b < a {
            return Err(format!("{part:?}: the range runs backwards"));
        }
        if b - a >= 100_000 || out.len() as u64 + (b - a) >= 100_000 {
            return Err(format!("{s:?}: at most 100000 seeds"));
        }
        for seed in a..=b {
            if !out.contains(&seed) {
                out.push(seed);
            }
        }
    }
    if out.is_empty() {
        return Err(format!("{s:?}: no seeds"));
    }
    Ok(Seeds(out))
}

/// What a sweep was asked for: written first, read by `--collect` (so a run that never left
/// anything is still reported).
#[derive(Debug, Clone, Serialize, Deserialize, PartialEq)]
pub struct Plan {
    pub experiment: String,
    pub seeds: Vec<u64>,
    pub af: String,
    pub duration_s: f64,
    pub latency_ms: Option<f64>,
    /// Absolute path of the ensemble file, if not the experiment's own.
    pub config: Option<PathBuf>,
    pub set: Vec<(String, String)>,
    /// `--imperfect` and `--without-q` of every run (false in plans written before them).
    #[serde(default)]
    pub imperfect: bool,
    #[serde(default)]
    pub without_q: bool,
    /// The aerograsp executable the jobs run.
    pub exe: PathBuf,
    /// Stem of each run's iceoryx2 prefix (`STEM-SEED`).
    pub prefix_stem: String,
}

impl Plan {
    fn run_dir(dir: &Path, seed: u64) -> PathBuf {
        dir.join("runs").join(format!("seed-{seed}"))
    }
    fn log_path(dir: &Path, seed: u64) -> PathBuf {
        dir.join("runs").join(format!("seed-{seed}.log"))
    }
    fn exit_path(dir: &Path, seed: u64) -> PathBuf {
        dir.join("runs").join(format!("seed-{seed}.exit"))
    }

    /// The command of one run (program and arguments).
    pub fn command(&self, dir: &Path, seed: u64) -> Vec<String> {
        let mut v: Vec<String> = vec![
            self.exe.display().to_string(),
            "experiment".into(),
            self.experiment.clone(),
            "--seed".into(),
            seed.to_string(),
            "--af".into(),
            self.af.clone(),
            "--duration".into(),
            self.duration_s.to_string(),
        ];
        if let Some(l) = self.latency_ms {
            v.extend(["--latency-ms".into(), l.to_string()]);
        }
        if let Some(c) = &self.config {
            v.extend(["--config".into(), c.display().to_string()]);
        }
        if self.imperfect {
            v.push("--imperfect".into());
        }
        if self.without_q {
            v.push("--without-q".into());
        }
        for (k, val) in &self.set {
            v.extend(["--set".into(), format!("{k}={val}")]);
        }
        v.extend([
            "--out".into(),
            Self::run_dir(dir, seed).display().to_string(),
            "--prefix".into(),
            format!("{}-{seed}", self.prefix_stem),
            "--quiet".into(),
            "--no-plots".into(),
        ]);
        v
    }

    /// One self-contained `sh` line: the run, its log and its exit code beside its output, and
    /// the run's own exit status (so a scheduler sees a failure).
    pub fn shell_line(&self, dir: &Path, seed: u64) -> String {
        let cmd: Vec<String> = self
            .command(dir, seed)
            .iter()
            .map(|a| sh_quote(a))
            .collect();
        format!(
            "{} > {} 2>&1; code=$?; echo $code > {}; exit $code",
            cmd.join(" "),
            sh_quote(&Self::log_path(dir, seed).display().to_string()),
            sh_quote(&Self::exit_path(dir, seed).display().to_string())
        )
    }
}

/// Quote for POSIX sh when needed.
fn sh_quote(s: &str) -> String {
    if !s.is_empty()
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || "-_./=:,+@%".contains(c))
    {
        s.to_string()
    } else {
        format!("'{}'", s.replace('\'', "'\\''"))
    }
}

pub fn run(a: SweepArgs) -> i32 {
    match sweep(a) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            1
        }
    }
}

fn refuse(msg: impl std::fmt::Display) -> Result<i32> {
    eprintln!("error: {msg}");
    Ok(2)
}

pub(crate) fn sweep(a: SweepArgs) -> Result<i32> {
    if let Some(dir) = &a.collect {
        return collect_and_report(dir);
    }
    let (Some(experiment), Some(Seeds(seeds))) = (a.experiment, a.seeds.clone()) else {
        return refuse("--experiment and --seeds are needed (or --collect DIR)");
    };
    if experiment == ExperimentName::WindGraspRate {
        return refuse(
            "wind-grasp-rate is itself a sweep: run `aerograsp experiment wind-grasp-rate`",
        );
    }
    if !(a.duration.is_finite() && a.duration > 0.0) {
        return refuse("--duration must be positive");
    }
    if a.jobs == Some(0) {
        return refuse("--jobs must be at least 1");
    }
    if let Err(e) = crate::ensemble::paths::probe_dir("--out", &a.out) {
        return refuse(e);
    }
    let config = match &a.config {
        Some(c) => {
            Some(std::fs::canonicalize(c).with_context(|| format!("--config {}", c.display()))?)
        }
        None => None,
    };
    let exe = std::env::current_exe().context("locating the aerograsp executable")?;
    let plan = Plan {
        experiment: value_name(experiment),
        seeds,
        af: value_name(a.af),
        duration_s: a.duration,
        latency_ms: a.latency_ms,
        config,
        set: a.set.clone(),
        imperfect: a.imperfect,
        without_q: a.without_q,
        exe,
        prefix_stem: format!("sw{}", std::process::id()),
    };
    // Absolute, so emitted lines run from any directory.
    std::fs::create_dir_all(a.out.join("runs"))?;
    let dir = std::fs::canonicalize(&a.out)?;
    // A typo in --set or --config is refused here, before a hundred runs each refuse it.
    if let Err(e) = check_runs_would_start(&plan, &dir) {
        return refuse(format!("{e:#}"));
    }
    std::fs::write(
        dir.join("sweep-plan.json"),
        serde_json::to_string_pretty(&plan)? + "\n",
    )?;
    if let Some(file) = &a.emit_jobs {
        let mut text = String::new();
        for &seed in &plan.seeds {
            text += &plan.shell_line(&dir, seed);
            text.push('\n');
        }
        std::fs::write(file, text).with_context(|| format!("writing {}", file.display()))?;
        eprintln!(
            "aerograsp sweep: {} run lines in {}; run them anywhere that sees {}, then `aerograsp sweep --collect {}`",
            plan.seeds.len(),
            file.display(),
            dir.display(),
            dir.display()
        );
        return Ok(0);
    }
    let jobs = a
        .jobs
        .unwrap_or_else(|| aerograsp_runtime::realtime::allowed_cpus().len().max(1));
    let t0 = Instant::now();
    let interrupted = run_locally(&plan, &dir, jobs, a.quiet)?;
    let wall = t0.elapsed().as_secs_f64();
    let code = collect_and_report(&dir)?;
    eprintln!(
        "aerograsp sweep: {} runs in {wall:.1} s wall with {jobs} at once",
        plan.seeds.len()
    );
    if interrupted {
        eprintln!("aerograsp sweep: interrupted; runs that did not finish are reported as failed");
        return Ok(1);
    }
    Ok(code)
}

/// How a value of a clap enum is spelled on the command line (what the run lines pass back).
fn value_name(v: impl clap::ValueEnum) -> String {
    v.to_possible_value()
        .map(|p| p.get_name().to_string())
        .unwrap_or_default()
}

/// The experiment's ensemble file with the sweep's `--set` applied loads (names the file, line
/// and field if not), so a typo costs nothing.
fn check_runs_would_start(plan: &Plan, dir: &Path) -> Result<()> {
    let (base, base_dir) = super::experiment::base_text(plan.config.as_deref())?;
    let sets = super::experiment::run_sets(plan.imperfect, plan.without_q, &plan.set);
    let text = super::experiment::apply_sets(&base, &sets)?;
    let check_dir = dir.join("runs").join(".check");
    std::fs::create_dir_all(&check_dir)?;
    let path = super::write_ensemble_copy(&text, base_dir.as_deref(), &check_dir)?;
    let loaded = aerograsp_config::Ensemble::load(&path);
    let _ = std::fs::remove_dir_all(&check_dir);
    match loaded {
        Ok(_) => Ok(()),
        Err(e) => bail!("{e} (the experiment's file with --set applied)"),
    }
}

/// Whether Ctrl-C was pressed, for every sweep of this process: a handler can be set once per
/// process, and `experiment wind-grasp-rate` runs two sweeps (its second must stop too).
pub(crate) fn interrupted_flag() -> Arc<AtomicBool> {
    static STOP: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    STOP.get_or_init(|| {
        let stop = Arc::new(AtomicBool::new(false));
        let flag = stop.clone();
        // Ctrl-C reaches the runs too (same process group): they stop their ensembles.
        let _ = ctrlc::set_handler(move || flag.store(true, Ordering::SeqCst));
        stop
    })
    .clone()
}

/// Run every seed's command, `jobs` at a time, with a progress bar (or a line per run).
/// Returns whether Ctrl-C cut the sweep short (the running ones are stopped cleanly).
fn run_locally(plan: &Plan, dir: &Path, jobs: usize, quiet: bool) -> Result<bool> {
    let stop = interrupted_flag();
    let tty = std::io::stderr().is_terminal() && !quiet;
    let bar = if tty {
        let b = indicatif::ProgressBar::new(plan.seeds.len() as u64);
        b.set_style(
            indicatif::ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} runs, ETA {eta} {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        b.enable_steady_tick(Duration::from_millis(250));
        Some(b)
    } else {
        None
    };
    let mut pending: std::collections::VecDeque<u64> = plan.seeds.iter().copied().collect();
    let mut running: Vec<(u64, Child, Instant)> = Vec::new();
    let (mut done, mut failed) = (0usize, 0usize);
    let t0 = Instant::now();
    while !pending.is_empty() || !running.is_empty() {
        if stop.load(Ordering::SeqCst) {
            for (_, c, _) in &running {
                // SAFETY: kill(2) with a pid we spawned and have not reaped.
                unsafe {
                    libc::kill(c.id() as i32, libc::SIGINT);
                }
            }
            for (seed, mut c, _) in running.drain(..) {
                let status = c.wait()?;
                let _ = std::fs::write(
                    Plan::exit_path(dir, seed),
                    format!("{}\n", status.code().unwrap_or(130)),
                );
            }
            if let Some(b) = &bar {
                b.abandon_with_message("interrupted");
            }
            return Ok(true);
        }
        while running.len() < jobs {
            let Some(seed) = pending.pop_front() else {
                break;
            };
            let argv = plan.command(dir, seed);
            let log = std::fs::File::create(Plan::log_path(dir, seed))?;
            let child = Command::new(&argv[0])
                .args(&argv[1..])
                .stdin(Stdio::null())
                .stdout(log.try_clone()?)
                .stderr(log)
                .spawn()
                .with_context(|| format!("starting the run of seed {seed}"))?;
            running.push((seed, child, Instant::now()));
        }
        let mut k = 0;
        while k < running.len() {
            if let Some(status) = running[k].1.try_wait()? {
                let (seed, _, started) = running.swap_remove(k);
                let code = status.code().unwrap_or(128 + 9);
                std::fs::write(Plan::exit_path(dir, seed), format!("{code}\n"))?;
                done += 1;
                // Exit 3 (a flight lost) is a result the collection keeps, not a failed run.
                if code != 0 && code != 3 {
                    failed += 1;
                }
                let line = format!(
                    "seed {seed} {} in {:.1} s",
                    if code == 0 {
                        "ok".to_string()
                    } else if code == 3 {
                        "ok (a flight was lost)".to_string()
                    } else {
                        format!(
                            "FAILED (exit {code}, {})",
                            Plan::log_path(dir, seed).display()
                        )
                    },
                    started.elapsed().as_secs_f64()
                );
                match &bar {
                    Some(b) => {
                        b.inc(1);
                        b.set_message(format!("({failed} failed)"));
                        if code != 0 && code != 3 {
                            b.println(line);
                        }
                    }
                    None => {
                        let per = t0.elapsed().as_secs_f64() / done as f64;
                        let left = (plan.seeds.len() - done) as f64 * per;
                        eprintln!(
                            "aerograsp sweep: [{done}/{}] {line}; ETA {left:.0} s",
                            plan.seeds.len()
                        );
                    }
                }
            } else {
                k += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    if let Some(b) = &bar {
        b.finish_with_message(format!("({failed} failed)"));
    }
    Ok(false)
}

/// Build sweep.json and sweep.csv from DIR, print the table; 0 if every planned run flew.
fn collect_and_report(dir: &Path) -> Result<i32> {
    let plan_path = dir.join("sweep-plan.json");
    let plan: Plan =
        serde_json::from_str(&std::fs::read_to_string(&plan_path).with_context(|| {
            format!(
                "reading {} (is this a sweep's directory?)",
                plan_path.display()
            )
        })?)
        .with_context(|| format!("parsing {}", plan_path.display()))?;
    let sweep = collect(&plan, dir)?;
    std::fs::write(
        dir.join("sweep.json"),
        serde_json::to_string_pretty(&sweep)? + "\n",
    )?;
    write_csv(
        &dir.join("sweep.csv"),
        sweep["runs"].as_array().map(Vec::as_slice).unwrap_or(&[]),
    )?;
    print_table(&sweep);
    let failed = sweep["failed_runs"].as_u64().unwrap_or(0);
    let lost = sweep["runs_with_a_lost_flight"].as_u64().unwrap_or(0);
    eprintln!(
        "aerograsp sweep: wrote sweep.json and sweep.csv in {} ({} entries, {failed} failed run(s), {lost} with a lost flight)",
        dir.display(),
        sweep["runs"].as_array().map_or(0, Vec::len)
    );
    Ok(if failed > 0 {
        1
    } else if lost > 0 {
        3
    } else {
        0
    })
}

/// The sweep's JSON: `{experiment, af, duration_s, latency_ms, set, seeds, runs: [...],
/// failed_runs, stats: {ARM: {KEY: {n, mean, std, ci95}}}}`. `runs` has one entry per arm of
/// each run that flew (the experiment summary's keys + `seed` + `set` + `ok: true`) and one per
/// run that did not (`seed`, `set`, `ok: false`, `exit`, `error`).
pub fn collect(plan: &Plan, dir: &Path) -> Result<Value> {
    let set: Map<String, Value> = plan
        .set
        .iter()
        .map(|(k, v)| (k.clone(), set_value(v)))
        .collect();
    let mut runs = Vec::new();
    let mut failed = 0u64;
    let mut lost = 0u64;
    for &seed in &plan.seeds {
        let summary_path = Plan::run_dir(dir, seed).join("summary.json");
        let exit: Option<i64> = std::fs::read_to_string(Plan::exit_path(dir, seed))
            .ok()
            .and_then(|t| t.trim().parse().ok());
        let arms: Option<Vec<Value>> = std::fs::read_to_string(&summary_path)
            .ok()
            .and_then(|t| serde_json::from_str::<Value>(&t).ok())
            .and_then(|v| v.as_array().cloned());
        match (arms, exit) {
            // Exit 3: a flight was lost; the experiment judged both arms all the same.
            (Some(arms), None | Some(0) | Some(3)) => {
                if exit == Some(3) {
                    lost += 1;
                }
                for arm in arms {
                    let mut e = arm.as_object().cloned().unwrap_or_default();
                    e.insert("seed".into(), json!(seed));
                    e.insert("set".into(), Value::Object(set.clone()));
                    e.insert("ok".into(), json!(true));
                    runs.push(Value::Object(e));
                }
            }
            (_, exit) => {
                failed += 1;
                let error = match exit {
                    None => "no summary and no exit code: the run did not run or did not finish"
                        .to_string(),
                    Some(c) => format!("exit {c}: {}", log_error(&Plan::log_path(dir, seed))),
                };
                runs.push(json!({
                    "seed": seed,
                    "set": set.clone(),
                    "ok": false,
                    "exit": exit,
                    "error": error,
                    "log": Plan::log_path(dir, seed),
                }));
            }
        }
    }
    let stats = arm_stats(&runs);
    Ok(json!({
        "experiment": plan.experiment,
        "af": plan.af,
        "duration_s": plan.duration_s,
        "latency_ms": plan.latency_ms,
        "config": plan.config,
        "set": set,
        "imperfect": plan.imperfect,
        "without_q": plan.without_q,
        "seeds": plan.seeds,
        "runs": runs,
        "failed_runs": failed,
        "runs_with_a_lost_flight": lost,
        "stats": stats,
    }))
}

/// A `--set` value as JSON, read as the file reads it (`experiment::set_value`): a TOML
/// number or boolean as such, a string as its text, anything else (an array) as written.
fn set_value(raw: &str) -> Value {
    match super::experiment::set_value(raw) {
        toml_edit::Value::Integer(i) => json!(*i.value()),
        toml_edit::Value::Float(f) => json!(*f.value()),
        toml_edit::Value::Boolean(b) => json!(*b.value()),
        toml_edit::Value::String(t) => json!(t.value()),
        other => json!(other.to_string().trim()),
    }
}

/// The line of a run's log that says why it failed (the last `error:` line), else its last line.
fn log_error(path: &Path) -> String {
    let text = std::fs::read_to_string(path).unwrap_or_default();
    text.lines()
        .rev()
        .find(|l| l.contains("error"))
        .or_else(|| text.lines().last())
        .unwrap_or("no log")
        .trim()
        .to_string()
}

/// Every numeric and boolean leaf of an entry, by dotted key (`position_error_m.rms`,
/// `window_s.0`); what the CSV's columns and the statistics are made of.
pub fn flatten(v: &Value, prefix: &str, out: &mut BTreeMap<String, Value>) {
    match v {
        Value::Object(m) => {
            for (k, x) in m {
                let key = if prefix.is_empty() {
                    k.clone()
                } else {
                    format!("{prefix}.{k}")
                };
                flatten(x, &key, out);
            }
        }
        Value::Array(a) => {
            for (i, x) in a.iter().enumerate() {
                flatten(x, &format!("{prefix}.{i}"), out);
            }
        }
        _ => {
            out.insert(prefix.to_string(), v.clone());
        }
    }
}

/// Per arm (`af-off`, `af-on`), over the runs that flew: every numeric figure's mean, std and
/// 95 % interval, every yes/no outcome's rate and Wilson interval.
fn arm_stats(runs: &[Value]) -> Value {
    let mut per_arm: BTreeMap<String, BTreeMap<String, Vec<Value>>> = BTreeMap::new();
    for r in runs.iter().filter(|r| r["ok"] == json!(true)) {
        let arm = if r["af"] == json!(true) {
            "af-on"
        } else {
            "af-off"
        };
        let mut flat = BTreeMap::new();
        flatten(r, "", &mut flat);
        for (k, v) in flat {
            if k == "seed" || k == "af" || k == "ok" || k.starts_with("set.") {
                continue;
            }
            per_arm
                .entry(arm.to_string())
                .or_default()
                .entry(k)
                .or_default()
                .push(v);
        }
    }
    let mut out = Map::new();
    for (arm, keys) in per_arm {
        let mut m = Map::new();
        for (k, vals) in keys {
            if vals.iter().all(Value::is_boolean) {
                let yes = vals.iter().filter(|v| **v == json!(true)).count();
                if let Some(r) = rate_stats(yes, vals.len()) {
                    m.insert(k, json!(r));
                }
            } else {
                let nums: Vec<f64> = vals.iter().filter_map(Value::as_f64).collect();
                if nums.len() == vals.len() {
                    if let Some(s) = figure_stats(&nums) {
                        m.insert(k, json!(s));
                    }
                }
            }
        }
        out.insert(arm, Value::Object(m));
    }
    Value::Object(out)
}

/// sweep.csv: one row per entry, a column per flattened key (seed, af, ok first).
fn write_csv(path: &Path, runs: &[Value]) -> Result<()> {
    let flats: Vec<BTreeMap<String, Value>> = runs
        .iter()
        .map(|r| {
            let mut f = BTreeMap::new();
            flatten(r, "", &mut f);
            f
        })
        .collect();
    let first = ["seed", "af", "ok"];
    let mut columns: Vec<String> = first.iter().map(|s| s.to_string()).collect();
    let mut rest: std::collections::BTreeSet<String> = Default::default();
    for f in &flats {
        rest.extend(f.keys().filter(|k| !first.contains(&k.as_str())).cloned());
    }
    columns.extend(rest);
    let mut w =
        csv::Writer::from_path(path).with_context(|| format!("writing {}", path.display()))?;
    w.write_record(&columns)?;
    for f in &flats {
        let row: Vec<String> = columns
            .iter()
            .map(|c| match f.get(c) {
                None | Some(Value::Null) => String::new(),
                Some(Value::String(s)) => s.clone(),
                Some(v) => v.to_string(),
            })
            .collect();
        w.write_record(&row)?;
    }
    w.flush()?;
    Ok(())
}

/// The figures people compare, per arm: mean ± std [95 % interval].
fn print_table(sweep: &Value) {
    let rows: [(&str, &str, f64); 9] = [
        ("along_wind.mean_abs", "along-wind mean |e|, mm", 1e3),
        ("along_wind.std_abs", "along-wind std |e|, mm", 1e3),
        ("along_wind.rms", "along-wind rms, mm", 1e3),
        ("cross_wind.rms", "cross-wind rms, mm", 1e3),
        ("position_error_m.rms.2", "vertical rms, mm", 1e3),
        ("yaw_error_rad.mean_abs", "yaw mean |e|, mrad", 1e3),
        ("target_in_workspace_fraction", "target in Ω, fraction", 1.0),
        ("workspace_exits", "Ω exits", 1.0),
        ("grasp_succeeded", "grasp succeeded, rate", 1.0),
    ];
    let Some(stats) = sweep["stats"].as_object() else {
        return;
    };
    println!(
        "{} seeds, {} s per arm{}",
        sweep["seeds"].as_array().map_or(0, Vec::len),
        sweep["duration_s"],
        if sweep["set"].as_object().is_some_and(|m| !m.is_empty()) {
            format!(", set {}", sweep["set"])
        } else {
            String::new()
        }
    );
    let arms: Vec<&String> = stats.keys().collect();
    print!("{:<28}", "figure");
    for a in &arms {
        print!(" {:>34}", a);
    }
    println!();
    for (key, label, scale) in rows {
        print!("{label:<28}");
        for a in &arms {
            let s = &stats[a.as_str()][key];
            let cell = if let Some(rate) = s["rate"].as_f64() {
                format!(
                    "{}/{} = {:.2} [{:.2}, {:.2}]",
                    s["successes"],
                    s["n"],
                    rate,
                    s["ci95"][0].as_f64().unwrap_or(f64::NAN),
                    s["ci95"][1].as_f64().unwrap_or(f64::NAN)
                )
            } else if let Some(m) = s["mean"].as_f64() {
                let sd = s["std"].as_f64().unwrap_or(0.0);
                match (s["ci95"][0].as_f64(), s["ci95"][1].as_f64()) {
                    (Some(lo), Some(hi)) => format!(
                        "{:.2} ± {:.2} [{:.2}, {:.2}]",
                        m * scale,
                        sd * scale,
                        lo * scale,
                        hi * scale
                    ),
                    _ => format!("{:.2}", m * scale),
                }
            } else {
                "-".into()
            };
            print!(" {cell:>34}");
        }
        println!();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn seeds_read_as_lists_and_ranges_in_order_without_repeats() {
        assert_eq!(parse_seeds("1-3").unwrap(), Seeds(vec![1, 2, 3]));
        assert_eq!(parse_seeds("5,1-2,2").unwrap(), Seeds(vec![5, 1, 2]));
        assert!(parse_seeds("3-1").is_err());
        assert!(parse_seeds("x").is_err());
        assert!(parse_seeds("").is_err());
        assert!(parse_seeds("0-100000").is_err());
    }

    #[test]
    fn shell_lines_quote_what_sh_would_split() {
        assert_eq!(sh_quote("a-b/c=1"), "a-b/c=1");
        assert_eq!(sh_quote("two words"), "'two words'");
        assert_eq!(sh_quote("it's"), "'it'\\''s'");
        let plan = Plan {
            experiment: "wind-grasp".into(),
            seeds: vec![4],
            af: "both".into(),
            duration_s: 2.5,
            latency_ms: None,
            config: None,
            set: vec![("wind.fan.label".into(), "a b".into())],
            imperfect: false,
            without_q: false,
            exe: "/x/aerograsp".into(),
            prefix_stem: "sw1".into(),
        };
        let line = plan.shell_line(Path::new("/d"), 4);
        assert!(line.starts_with("/x/aerograsp experiment wind-grasp --seed 4 --af both --duration 2.5 --set 'wind.fan.label=a b' --out /d/runs/seed-4 --prefix sw1-4"), "{line}");
        assert!(
            line.ends_with(
                "> /d/runs/seed-4.log 2>&1; code=$?; echo $code > /d/runs/seed-4.exit; exit $code"
            ),
            "{line}"
        );
    }

    #[test]
    fn a_run_that_left_nothing_is_kept_as_failed_and_stats_skip_it() {
        let dir = std::env::temp_dir().join(format!("aerograsp-sweep-test-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(dir.join("runs/seed-1")).unwrap();
        let arm = |af: bool, rms: f64, ok: bool| json!({"af": af, "seed": 1, "position_error_m": {"rms": rms}, "grasp_succeeded": ok});
        std::fs::write(
            dir.join("runs/seed-1/summary.json"),
            json!([arm(false, 0.2, true), arm(true, 0.02, true)]).to_string(),
        )
        .unwrap();
        std::fs::write(dir.join("runs/seed-1.exit"), "0\n").unwrap();
        std::fs::write(dir.join("runs/seed-2.exit"), "1\n").unwrap();
        std::fs::write(
            dir.join("runs/seed-2.log"),
            "x\nerror: the AF-off flight failed\n",
        )
        .unwrap();
        let plan = Plan {
            experiment: "wind-grasp".into(),
            seeds: vec![1, 2, 3],
            af: "both".into(),
            duration_s: 1.0,
            latency_ms: None,
            config: None,
            set: vec![("wind.fan.mean_mps".into(), "4".into())],
            imperfect: false,
            without_q: false,
            exe: "aerograsp".into(),
            prefix_stem: "t".into(),
        };
        let s = collect(&plan, &dir).unwrap();
        let runs = s["runs"].as_array().unwrap();
        assert_eq!(runs.len(), 4, "{runs:?}");
        assert_eq!(s["failed_runs"], 2);
        assert_eq!(runs[0]["set"]["wind.fan.mean_mps"], 4);
        assert_eq!(runs[2]["ok"], false);
        assert!(runs[2]["error"]
            .as_str()
            .unwrap()
            .contains("AF-off flight failed"));
        assert!(runs[3]["error"].as_str().unwrap().contains("did not run"));
        assert_eq!(s["stats"]["af-on"]["position_error_m.rms"]["n"], 1);
        assert_eq!(s["stats"]["af-off"]["grasp_succeeded"]["successes"], 1);
        write_csv(&dir.join("sweep.csv"), runs).unwrap();
        let csv = std::fs::read_to_string(dir.join("sweep.csv")).unwrap();
        assert!(csv.starts_with("seed,af,ok,"), "{csv}");
        assert_eq!(csv.lines().count(), 5);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
