//! `aerograsp up`: start an ensemble, wait until every process is ready, monitor deadlines and
//! deaths, and stop everything cleanly on Ctrl-C or at the end of `--duration`.

use std::collections::BTreeMap;
use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use aerograsp_bus::{Bus, Publisher, Subscriber};
use aerograsp_config::{Ensemble, Mode, Sched, DEFAULT_ENSEMBLE};
use aerograsp_runtime::{monotonic_ns, ServiceArgs};
use aerograsp_samples::*;
use anyhow::{Context, Result};
use clap::Args;

use super::service::parse_mode;
use super::summary;
use super::supervise::{Health, Part, Supervisor};

#[derive(Args, Debug, Default)]
pub struct UpArgs {
    /// Ensemble file (TOML). Default: the embedded default ensemble (deploy/default.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Clock: realtime (CLOCK_MONOTONIC) or lockstep (sim clock, deterministic, fast).
    #[arg(long, value_parser = parse_mode)]
    pub mode: Option<Mode>,
    /// Seconds to run (sim seconds in lockstep). Default: the file's; 0 = until Ctrl-C.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Seed of every random source (sensor noise).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Write the run's summary (JSON) here.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// iceoryx2 name prefix of this ensemble (default: the ensemble's name). Two ensembles with
    /// different prefixes never meet.
    #[arg(long)]
    pub prefix: Option<String>,
    /// Directory for the run's files (stats, evaluation). Default: $TMPDIR/aerograsp/PREFIX.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// No live status line.
    #[arg(long)]
    pub quiet: bool,
    /// Fault injection for fail-over tests: `SECONDS:PROCESS` sends SIGKILL to the process in
    /// control of that `[[process]]` at that mission time (sim time in lockstep). Repeatable.
    #[arg(long = "kill-at", value_parser = parse_kill_at, hide = true)]
    pub kill_at: Vec<(f64, String)>,
}

fn parse_kill_at(s: &str) -> Result<(f64, String), String> {
    let (t, name) = s
        .split_once(':')
        .ok_or_else(|| format!("{s:?}: expected SECONDS:PROCESS"))?;
    let t: f64 = t
        .parse()
        .map_err(|_| format!("{t:?}: not a number of seconds"))?;
    if !(t.is_finite() && t >= 0.0) || name.is_empty() {
        return Err(format!("{s:?}: expected SECONDS:PROCESS with SECONDS >= 0"));
    }
    Ok((t, name.to_string()))
}

pub fn run(a: UpArgs) -> i32 {
    match run_ensemble(a, &Extra::default()) {
        Ok(o) => o.code,
        Err(e) => {
            eprintln!("error: {e:#}");
            1
        }
    }
}

/// What `aerograsp profile` adds to a plain `up`.
#[derive(Debug, Default, Clone)]
pub struct Extra {
    /// Children record HDR histograms and write their profiles.
    pub profile: bool,
    /// Scheduling forced on every process (and probe), overriding the ensemble file.
    pub sched: Option<Sched>,
    /// Run a reference probe at each distinct loop rate beside the ensemble.
    pub probes: bool,
}

/// How a run ended.
pub struct Outcome {
    /// 0 clean, 1 a process failed, 2 configuration refused (nothing started).
    pub code: i32,
    pub summary: Option<serde_json::Value>,
    pub run_dir: Option<PathBuf>,
    pub ensemble: Option<Ensemble>,
}

impl Outcome {
    fn early(code: i32) -> Self {
        Self {
            code,
            summary: None,
            run_dir: None,
            ensemble: None,
        }
    }
}

/// Start, monitor and stop one ensemble.
pub fn run_ensemble(a: UpArgs, extra: &Extra) -> Result<Outcome> {
    let t_wall = Instant::now();
    // Configuration first: nothing starts unless it validates.
    let (ens, config_path, embedded) = match load_config(&a) {
        Ok(v) => v,
        Err(msg) => {
            eprintln!("error: {msg}");
            return Ok(Outcome::early(2));
        }
    };
    let mode = a.mode.unwrap_or(ens.ensemble.mode);
    let duration_s = a.duration.unwrap_or(ens.ensemble.duration_s);
    if !(duration_s.is_finite() && duration_s >= 0.0) {
        eprintln!("error: --duration must be >= 0, got {duration_s}");
        return Ok(Outcome::early(2));
    }
    if mode == Mode::Lockstep && duration_s == 0.0 {
        eprintln!(
            "error: lockstep needs a duration (--duration SECONDS): it runs faster than real time"
        );
        return Ok(Outcome::early(2));
    }
    let seed = a.seed.unwrap_or(ens.ensemble.seed);
    let prefix = a
        .prefix
        .clone()
        .unwrap_or_else(|| ens.ensemble.name.clone());
    if let Err(e) = aerograsp_bus::validate_prefix(&prefix) {
        eprintln!("error: --prefix: {e}");
        return Ok(Outcome::early(2));
    }
    // Leftovers of a crashed earlier run with this prefix go first; a live one is refused.
    aerograsp_bus::cleanup_dead_nodes(&prefix).context("cleaning dead iceoryx2 nodes")?;
    let alive: Vec<String> = aerograsp_bus::ensemble_nodes(&prefix)?
        .into_iter()
        .filter(|(_, alive)| *alive)
        .map(|(n, _)| n)
        .collect();
    if !alive.is_empty() {
        eprintln!(
            "error: an ensemble with prefix {prefix:?} is already running ({}); stop it or pass --prefix",
            alive.join(", ")
        );
        return Ok(Outcome::early(2));
    }
    let run_dir = a
        .run_dir
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join("aerograsp").join(&prefix));
    prepare_run_dir(&run_dir)?;
    let config_path = if embedded {
        // The embedded default and its gains file, written beside each other for the children.
        aerograsp_config::write_embedded_gains(&run_dir)?;
        let p = run_dir.join("ensemble.toml");
        std::fs::write(&p, DEFAULT_ENSEMBLE)?;
        p
    } else {
        config_path
    };

    let stop = stop_flag()?;
    // A new run starts un-stopped (experiments run several ensembles one after another).
    stop.store(false, Ordering::SeqCst);
    let bus = Bus::new(&prefix, "supervisor", u32::MAX, 0)?;
    let mut heartbeats: Subscriber<Heartbeat> = bus.subscriber()?;
    let mut command: Publisher<SupervisorCommand> = bus.publisher()?;
    command.publish(
        SupervisorCommand {
            run_state: RUN_STATE_WAIT,
            ..Default::default()
        },
        0,
        0,
    )?;

    let exe = std::env::current_exe().context("locating the aerograsp executable")?;
    eprintln!(
        "aerograsp: ensemble {:?} ({} processes, {}, seed {seed}, prefix {prefix:?})",
        ens.ensemble.name,
        ens.processes.len(),
        mode.as_str()
    );
    let base_args = ServiceArgs {
        config: config_path.clone(),
        process: String::new(),
        prefix: prefix.clone(),
        mode,
        seed,
        duration_s,
        generation: 1,
        run_dir: run_dir.clone(),
        profile: extra.profile,
        sched: extra.sched,
        variant: None,
    };
    let mut sup = Supervisor::new(ens.clone(), mode, exe.clone(), base_args, &bus)?;
    for (t, name) in &a.kill_at {
        if ens.process(name).is_none() {
            eprintln!("error: --kill-at: no process {name:?} in the ensemble");
            return Ok(Outcome::early(2));
        }
        sup.kill_plan.push((*t, name.clone()));
    }
    if let Err(e) = sup.spawn_all() {
        eprintln!("error: {e:#}");
        sup.stop_all(&mut command, ens.ensemble.shutdown_timeout_s);
        return Ok(Outcome::early(1));
    }

    let mut probes = if extra.probes {
        spawn_probes(&exe, &prefix, &ens, extra.sched, &run_dir)?
    } else {
        Vec::new()
    };

    // Wait until every process reports ready.
    let deadline = Instant::now() + Duration::from_secs_f64(ens.ensemble.ready_timeout_s);
    let mut failure: Option<String> = None;
    loop {
        sup.read_heartbeats(&mut heartbeats)?;
        if let Some(dead) = sup.startup_death() {
            failure = Some(format!("{dead} during start-up"));
            break;
        }
        let waiting = sup.not_ready();
        if waiting.is_empty() {
            break;
        }
        if stop.load(Ordering::SeqCst) {
            failure = Some("interrupted during start-up".into());
            break;
        }
        if Instant::now() > deadline {
            failure = Some(format!(
                "not ready within {} s: {}",
                ens.ensemble.ready_timeout_s,
                waiting.join(", ")
            ));
            break;
        }
        sup.wait(Duration::from_millis(5));
    }
    if let Some(f) = failure {
        eprintln!("error: {f}");
        sup.stop_all(&mut command, ens.ensemble.shutdown_timeout_s);
        stop_probes(&mut probes);
        drop(sup);
        finish_cleanup(bus, heartbeats, command, &prefix);
        return Ok(Outcome::early(1));
    }
    let epoch = monotonic_ns();
    sup.epoch_ns = epoch;
    let go = SupervisorCommand {
        run_state: RUN_STATE_GO,
        ..Default::default()
    };
    command.publish(go, epoch, epoch)?;
    let t_go = Instant::now();
    eprintln!(
        "aerograsp: all {} processes ready; running",
        sup.members.len()
    );

    // Monitor.
    let tty = std::io::stderr().is_terminal() && !a.quiet;
    let mut last_status = Instant::now();
    let mut exit_code = 0;
    let mut last_misses: BTreeMap<String, u64> = BTreeMap::new();
    let mut last_decile = 0u32;
    loop {
        if let Health::Fatal(dead) = sup.tick(&mut heartbeats, &command)? {
            eprintln!("\naerograsp: {dead}; stopping the ensemble");
            exit_code = 1;
            break;
        }
        if stop.load(Ordering::SeqCst) {
            eprintln!("\naerograsp: Ctrl-C; stopping");
            break;
        }
        let plant_state = sup
            .plant_last()
            .and_then(|h| ProcessState::from_u32(h.state));
        if mode == Mode::Lockstep && plant_state == Some(ProcessState::Finished) {
            break;
        }
        if mode == Mode::Realtime && duration_s > 0.0 && t_go.elapsed().as_secs_f64() >= duration_s
        {
            break;
        }
        if last_status.elapsed() >= Duration::from_secs(1) {
            last_status = Instant::now();
            let line = status_line(&sup, epoch, mode, duration_s);
            if tty {
                eprint!("\r{line}\x1b[K");
            } else if !a.quiet {
                // Not a terminal: progress every 10 % of a lockstep run.
                if mode == Mode::Lockstep {
                    let t = sup.plant_last().map(|h| h.clock_ns).unwrap_or(0) as f64 * 1e-9;
                    let decile = (10.0 * t / duration_s).floor() as u32;
                    if decile > last_decile {
                        last_decile = decile;
                        eprintln!("aerograsp: {}", progress_bar(t, duration_s));
                    }
                }
                // One line a second, only when deadline misses grew.
                let mut grew = Vec::new();
                for m in sup.members.iter().filter(|m| m.alive()) {
                    if let Some(h) = m.last {
                        let key = format!("{}.g{}", m.name, m.generation);
                        let prev = last_misses.insert(key, h.deadline_misses);
                        if prev.is_some_and(|p| h.deadline_misses > p) {
                            grew.push(format!(
                                "{} {} ({} overruns, {} slips)",
                                m.name, h.deadline_misses, h.overruns, h.slips
                            ));
                        }
                    }
                }
                if !grew.is_empty() {
                    eprintln!("aerograsp: deadline misses so far: {}", grew.join("; "));
                }
            }
        }
        sup.wait(Duration::from_millis(5));
    }
    if tty {
        eprintln!();
    }
    let wall_run = t_go.elapsed().as_secs_f64();
    let deaths = sup.stop_all(&mut command, ens.ensemble.shutdown_timeout_s);
    if deaths > 0 || sup.degraded {
        exit_code = 1;
    }
    if stop_probes(&mut probes) > 0 {
        exit_code = 1;
    }
    sup.attach_transitions(&run_dir);
    let records = sup.records();
    let swaps = sup.swap_records.clone();
    let failovers = sup.failover_records.clone();
    drop(sup);
    finish_cleanup(bus, heartbeats, command, &prefix);

    // Summary.
    let s = summary::build(
        &ens,
        mode,
        seed,
        &run_dir,
        &records,
        t_wall.elapsed().as_secs_f64(),
        wall_run,
        &summary::Changes {
            swaps: &swaps,
            failovers: &failovers,
        },
    )?;
    summary::print_table(&s);
    if let Some(path) = &a.summary {
        std::fs::write(path, serde_json::to_string_pretty(&s)? + "\n")
            .with_context(|| format!("writing the summary {}", path.display()))?;
        eprintln!("aerograsp: summary written to {}", path.display());
    }
    Ok(Outcome {
        code: exit_code,
        summary: Some(s),
        run_dir: Some(run_dir),
        ensemble: Some(ens),
    })
}

/// The process-wide Ctrl-C flag (the handler can be installed once only).
fn stop_flag() -> Result<Arc<AtomicBool>> {
    static FLAG: std::sync::OnceLock<Arc<AtomicBool>> = std::sync::OnceLock::new();
    if let Some(f) = FLAG.get() {
        return Ok(f.clone());
    }
    let flag = Arc::new(AtomicBool::new(false));
    let handler_flag = flag.clone();
    ctrlc::set_handler(move || handler_flag.store(true, Ordering::SeqCst))
        .context("installing the Ctrl-C handler")?;
    Ok(FLAG.get_or_init(|| flag).clone())
}

/// One reference probe per distinct loop rate, with the scheduling of the highest-priority
/// process at that rate (or the forced one).
fn spawn_probes(
    exe: &Path,
    prefix: &str,
    ens: &Ensemble,
    sched: Option<Sched>,
    run_dir: &Path,
) -> Result<Vec<(String, Child)>> {
    let mut by_rate: BTreeMap<u64, &aerograsp_config::ProcessConfig> = BTreeMap::new();
    for p in &ens.processes {
        let key = p.rate_hz.round() as u64;
        match by_rate.get(&key) {
            Some(q) if q.priority >= p.priority => {}
            _ => {
                by_rate.insert(key, p);
            }
        }
    }
    let mut probes = Vec::new();
    for p in by_rate.values() {
        let args = aerograsp_runtime::probe::ProbeArgs {
            rate_hz: p.rate_hz,
            sched: sched.unwrap_or(ens.sched_of(p)),
            priority: p.priority,
            cpus: p.cpus.clone(),
            lock_memory: ens.lock_memory_of(p),
            catch_up_cycles: p.catch_up_cycles as u64,
            out: probe_path(run_dir, p.rate_hz),
        };
        let mut cmd = Command::new(exe);
        cmd.arg("probe")
            .arg("--rate-hz")
            .arg(args.rate_hz.to_string())
            .arg("--sched")
            .arg(args.sched.as_str())
            .arg("--priority")
            .arg(args.priority.to_string())
            .arg("--out")
            .arg(&args.out)
            .arg("--prefix")
            .arg(prefix)
            .stdin(Stdio::null());
        for c in &args.cpus {
            cmd.arg("--cpu").arg(c.to_string());
        }
        if args.lock_memory {
            cmd.arg("--lock-memory");
        }
        cmd.arg("--catch-up").arg(args.catch_up_cycles.to_string());
        let child = cmd
            .spawn()
            .with_context(|| format!("starting {}", args.name()))?;
        probes.push((args.name(), child));
    }
    Ok(probes)
}

/// Where the probe at `rate_hz` writes its profile.
pub fn probe_path(run_dir: &Path, rate_hz: f64) -> PathBuf {
    run_dir.join(format!("probe-{rate_hz}.profile.json"))
}

/// SIGTERM every probe and wait; returns how many failed.
fn stop_probes(probes: &mut Vec<(String, Child)>) -> usize {
    for (_, c) in probes.iter() {
        // SAFETY: SIGTERM to our own child.
        unsafe {
            libc::kill(c.id() as i32, libc::SIGTERM);
        }
    }
    let mut failed = 0;
    for (name, mut c) in probes.drain(..) {
        let deadline = Instant::now() + Duration::from_secs(3);
        let status = loop {
            match c.try_wait() {
                Ok(Some(s)) => break Some(s),
                Ok(None) if Instant::now() < deadline => {
                    std::thread::sleep(Duration::from_millis(5))
                }
                _ => {
                    let _ = c.kill();
                    break c.wait().ok();
                }
            }
        };
        if !status.is_some_and(|s| s.success()) {
            eprintln!(
                "aerograsp: {name} ended badly ({:?})",
                status.map(describe_exit)
            );
            failed += 1;
        }
    }
    failed
}

fn load_config(a: &UpArgs) -> Result<(Ensemble, PathBuf, bool), String> {
    match &a.config {
        Some(p) => Ensemble::load(p)
            .map(|e| (e, p.clone(), false))
            .map_err(|e| e.to_string()),
        None => {
            // Validate the embedded default against its embedded gains in a scratch directory.
            let dir =
                std::env::temp_dir().join(format!("aerograsp-default-{}", std::process::id()));
            let r = (|| {
                aerograsp_config::write_embedded_gains(&dir).map_err(|e| e.to_string())?;
                Ensemble::parse(DEFAULT_ENSEMBLE, &dir.join("default.toml"))
                    .map_err(|e| e.to_string())
            })();
            let _ = std::fs::remove_dir_all(&dir);
            r.map(|e| (e, PathBuf::from("(embedded default)"), true))
        }
    }
}

fn prepare_run_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    // Stale files of an earlier run must not leak into this run's summary.
    for entry in std::fs::read_dir(dir)? {
        let entry = entry?;
        let name = entry.file_name();
        let name = name.to_string_lossy();
        if name.ends_with(".stats.json") || name == "evaluation.json" {
            std::fs::remove_file(entry.path())?;
        }
    }
    Ok(())
}

pub fn describe_exit(s: ExitStatus) -> String {
    use std::os::unix::process::ExitStatusExt;
    if let Some(code) = s.code() {
        format!("exit code {code}")
    } else if let Some(sig) = s.signal() {
        format!("killed by signal {sig}")
    } else {
        "unknown status".into()
    }
}

/// Drop the supervisor's own ports and remove whatever killed children left in iceoryx2.
fn finish_cleanup(
    bus: Bus,
    heartbeats: Subscriber<Heartbeat>,
    command: Publisher<SupervisorCommand>,
    prefix: &str,
) {
    drop(heartbeats);
    drop(command);
    drop(bus);
    match aerograsp_bus::cleanup_dead_nodes(prefix) {
        Ok(0) => {}
        Ok(n) => eprintln!("aerograsp: removed the iceoryx2 resources of {n} dead process(es)"),
        Err(e) => eprintln!("aerograsp: warning: iceoryx2 cleanup: {e}"),
    }
    if let Ok(left) = aerograsp_bus::ensemble_services(prefix) {
        if !left.is_empty() {
            eprintln!(
                "aerograsp: warning: iceoryx2 services still present for {prefix:?}: {}",
                left.join(", ")
            );
        }
    }
}

/// `[#####.....]  45 %  27.0 / 60.0 s`: how far a run of known length is.
pub fn progress_bar(t_s: f64, duration_s: f64) -> String {
    const WIDTH: usize = 24;
    let frac = (t_s / duration_s).clamp(0.0, 1.0);
    let filled = (frac * WIDTH as f64).round() as usize;
    format!(
        "[{}{}] {:3.0} % {:6.1} / {:.1} s",
        "#".repeat(filled),
        ".".repeat(WIDTH - filled),
        frac * 100.0,
        t_s,
        duration_s
    )
}

fn status_line(sup: &Supervisor, epoch: u64, mode: Mode, duration_s: f64) -> String {
    let t = match mode {
        Mode::Lockstep => sup.plant_last().map(|h| h.clock_ns).unwrap_or(0) as f64 * 1e-9,
        Mode::Realtime => monotonic_ns().saturating_sub(epoch) as f64 * 1e-9,
    };
    let mut s = if duration_s > 0.0 {
        progress_bar(t, duration_s)
    } else {
        format!("t={t:7.1}s")
    };
    for m in sup.members.iter().filter(|m| m.alive()) {
        if let Some(h) = m.last {
            let tag = match m.part {
                Part::Active => String::new(),
                other => format!("[{}]", other.as_str()),
            };
            s.push_str(&format!(
                " | {}{tag} {}cyc {}miss {}ovr",
                m.name, h.cycles, h.deadline_misses, h.overruns
            ));
        }
    }
    s
}
