//! Running a campaign's ensembles and injecting its faults: each run is `aerograsp up` (this
//! binary) with its own prefix and run directory; in real time the faults come from here, by
//! the wall clock, as a person with a shell would send them; in lockstep the supervisor sends
//! them at their sim tick (`up --fault-at`), since only the clock's owner can time them.

use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use aerograsp_config::{Ensemble, Mode};
use aerograsp_runtime::monotonic_ns;
use aerograsp_runtime::trust::{process_alive, processes_with_arg};
use anyhow::{Context, Result};
use serde::Serialize;

use super::measure::{Injection, RunRecord};
use super::plan::{Episode, Fault, FaultKind, SUPERVISOR};
use crate::ensemble::journal::{self, Entry, JOURNAL_FILE};

/// What a campaign's runs share.
pub struct Setup<'a> {
    pub exe: PathBuf,
    /// The ensemble file every run flies (trace recording on).
    pub config: PathBuf,
    pub ens: &'a Ensemble,
    pub mode: Mode,
    pub seed: u64,
    pub prefix: String,
    pub out: PathBuf,
    pub hang_ms: f64,
    pub rogue_seconds: f64,
    pub rogue_rate_hz: f64,
    pub stop: &'a AtomicBool,
}

/// What iceoryx2 and the OS still hold for a run after it ended.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct Leaks {
    pub nodes: usize,
    pub services: usize,
    /// The ensemble's files left in /dev/shm (their names carry the ensemble's prefix).
    pub shm: usize,
    pub processes: usize,
    /// 1 when the ensemble's iceoryx2 root directory was left behind.
    pub root: usize,
}

impl Leaks {
    pub fn is_clean(&self) -> bool {
        *self == Leaks::default()
    }

    pub fn add(&mut self, o: Leaks) {
        self.nodes += o.nodes;
        self.services += o.services;
        self.shm += o.shm;
        self.processes += o.processes;
        self.root += o.root;
    }
}

/// One sample of a soak: what the ensemble's processes and iceoryx2 hold. RSS, fds and
/// `processes` are the ensemble's own (supervisor and services); a tool that names the prefix
/// while it runs (`swap`, `rogue`) is counted apart in `tools`.
#[derive(Debug, Clone, Serialize)]
pub struct ResourceSample {
    pub t_s: f64,
    pub rss_kb: u64,
    pub fds: u64,
    /// The ensemble's iceoryx2 files in /dev/shm.
    pub shm_files: usize,
    pub processes: usize,
    /// RSS per process kind (`supervisor`, or the service), kB: which one grows. A kind with a
    /// standby sums both (`processes_by_kind` says how many were up).
    pub rss_kb_by_kind: std::collections::BTreeMap<String, u64>,
    pub processes_by_kind: std::collections::BTreeMap<String, usize>,
    /// Tools running against the ensemble at that moment (not in the figures above).
    pub tools: usize,
}

/// A run's outcome for the report.
pub struct RunResult {
    pub injections: Vec<Injection>,
    pub record: RunRecord,
    pub leaks: Leaks,
    pub dir: PathBuf,
    pub samples: Vec<ResourceSample>,
}

/// What a process of the ensemble is, from its command line: the service (`aerograsp service
/// KIND ...`), `supervisor` (`aerograsp up`, adopting or not), or the subcommand of a tool that
/// names the prefix (`swap`, `rogue`, `status`, ...) — a tool's memory is not the ensemble's.
fn process_kind(cmdline: &[u8]) -> String {
    let args: Vec<&[u8]> = cmdline.split(|b| *b == 0).collect();
    match args.get(1).copied() {
        Some(b"service") => args
            .get(2)
            .map(|k| String::from_utf8_lossy(k).into_owned())
            .unwrap_or_else(|| "service".into()),
        Some(b"up") => "supervisor".into(),
        Some(sub) => format!("tool:{}", String::from_utf8_lossy(sub)),
        None => "tool".into(),
    }
}

fn sample_resources(prefix: &str, supervisor: Option<u32>, t_s: f64) -> ResourceSample {
    let mut pids = processes_with_arg(prefix);
    if let Some(s) = supervisor {
        if !pids.contains(&s) {
            pids.push(s);
        }
    }
    let mut sample = ResourceSample {
        t_s,
        rss_kb: 0,
        fds: 0,
        shm_files: aerograsp_bus::root::ensemble_shm_files(prefix).len(),
        processes: 0,
        rss_kb_by_kind: Default::default(),
        processes_by_kind: Default::default(),
        tools: 0,
    };
    for pid in &pids {
        let (Ok(status), Ok(cmdline)) = (
            std::fs::read_to_string(format!("/proc/{pid}/status")),
            std::fs::read(format!("/proc/{pid}/cmdline")),
        ) else {
            continue; // gone meanwhile
        };
        let kind = process_kind(&cmdline);
        if kind.starts_with("tool") {
            sample.tools += 1;
            continue;
        }
        let rss = status
            .lines()
            .find_map(|l| l.strip_prefix("VmRSS:"))
            .and_then(|v| v.split_whitespace().next()?.parse::<u64>().ok())
            .unwrap_or(0);
        sample.rss_kb += rss;
        sample.processes += 1;
        sample.fds += std::fs::read_dir(format!("/proc/{pid}/fd"))
            .map(|d| d.count() as u64)
            .unwrap_or(0);
        *sample.rss_kb_by_kind.entry(kind.clone()).or_insert(0) += rss;
        *sample.processes_by_kind.entry(kind).or_insert(0) += 1;
    }
    sample
}

fn signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a process of the ensemble under test.
    unsafe {
        libc::kill(pid as i32, sig);
    }
}

fn sleep_until_mono(t_ns: u64, stop: &AtomicBool) {
    loop {
        let now = monotonic_ns();
        if now >= t_ns || stop.load(Ordering::SeqCst) {
            return;
        }
        std::thread::sleep(Duration::from_nanos((t_ns - now).min(50_000_000)));
    }
}

/// The journal's entries so far (an absent or cut journal reads as what it has).
fn entries(run_dir: &Path) -> Vec<Entry> {
    journal::read(&run_dir.join(JOURNAL_FILE)).unwrap_or_default()
}

/// The pid of `process`'s member in `part` in the newest snapshot, if it lives.
fn victim_pid(run_dir: &Path, process: &str, standby: bool) -> Option<u32> {
    let part = if standby { "standby" } else { "active" };
    entries(run_dir).iter().rev().find_map(|e| match e {
        Entry::Snapshot(s) => Some(
            s.members
                .iter()
                .find(|m| m.name == process && m.part == part && m.alive)
                .map(|m| m.pid)
                .filter(|pid| process_alive(*pid)),
        ),
        _ => None,
    })?
}

/// The `up` (or `up --adopt`) in charge of a run, its stderr going to the run's log.
fn spawn_up(exe: &Path, args: &[String], log: &Path) -> Result<Child> {
    let err = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(log)
        .with_context(|| format!("opening {}", log.display()))?;
    Command::new(exe)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(err)
        .spawn()
        .with_context(|| format!("starting {}", exe.display()))
}

/// Wait for `child` up to `timeout` (or until the campaign is interrupted); then SIGINT, and
/// SIGKILL 10 s later. Its exit code (None if it was killed by a signal).
fn wait_child(child: &mut Child, timeout: Duration, stop: &AtomicBool) -> Option<i32> {
    let mut deadline = Instant::now() + timeout;
    let mut interrupted = false;
    loop {
        if let Ok(Some(s)) = child.try_wait() {
            return s.code();
        }
        if interrupted && Instant::now() >= deadline {
            let _ = child.kill();
            return child.wait().ok().and_then(|s| s.code());
        }
        if !interrupted && (Instant::now() >= deadline || stop.load(Ordering::SeqCst)) {
            signal(child.id(), libc::SIGINT);
            interrupted = true;
            deadline = Instant::now() + Duration::from_secs(10);
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// Run one episode of the campaign.
pub fn run_episode(s: &Setup, index: usize, ep: &Episode, soak: Option<f64>) -> Result<RunResult> {
    let dir = s.out.join(format!("run-{index:03}"));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
    let run_dir = dir.join("run");
    let prefix = format!("{}-{index}", s.prefix);
    let log = dir.join("up.log");
    let mut args: Vec<String> = vec![
        "up".into(),
        "--config".into(),
        s.config.display().to_string(),
        "--mode".into(),
        match s.mode {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        }
        .into(),
        "--duration".into(),
        format!("{}", ep.duration_s),
        "--seed".into(),
        format!("{}", s.seed + index as u64),
        "--prefix".into(),
        prefix.clone(),
        "--run-dir".into(),
        run_dir.display().to_string(),
        "--summary".into(),
        dir.join("summary.json").display().to_string(),
        "--quiet".into(),
    ];
    let mut injections = Vec::new();
    let mut samples = Vec::new();
    let exit_code;
    let ended_at_s;
    match s.mode {
        Mode::Lockstep => {
            for f in &ep.faults {
                args.push("--fault-at".into());
                args.push(lockstep_fault_arg(f, s.hang_ms));
            }
            let mut child = spawn_up(&s.exe, &args, &log)?;
            let budget = Duration::from_secs_f64(
                120.0 + ep.duration_s * 2.0 + ep.faults.len() as f64 * (s.hang_ms / 1e3 + 5.0),
            );
            exit_code = wait_child(&mut child, budget, s.stop);
            // Sim time of the run's last word (its stop): where it ended.
            ended_at_s = entries(&run_dir)
                .iter()
                .filter_map(|e| match e {
                    Entry::Event { t_s, .. } => *t_s,
                    _ => None,
                })
                .reduce(f64::max);
            let lines: Vec<(f64, String)> = entries(&run_dir)
                .into_iter()
                .filter_map(|e| match e {
                    Entry::Event {
                        t_s: Some(t), text, ..
                    } => Some((t, text)),
                    _ => None,
                })
                .filter(|(_, t)| t.starts_with("--kill-at:") || t.starts_with("--fault-at:"))
                .collect();
            for f in &ep.faults {
                // The supervisor's own line says whether it was carried out: the one at the
                // fault's tick (the physics grid, 1 ms) naming its signal and process.
                let signal = match f.kind {
                    FaultKind::Kill9 => "SIGKILL",
                    FaultKind::Sigterm => "SIGTERM",
                    _ => "SIGSTOP",
                };
                let victim = format!(" to {} (", f.process());
                let hit = lines.iter().find(|(t, text)| {
                    (t - f.at_s).abs() < 1.5e-3 && text.contains(signal) && text.contains(&victim)
                });
                let (injected, at_s, note) = match hit {
                    Some((t, _)) => (true, *t, None),
                    None => (
                        false,
                        f.at_s,
                        Some("nothing to aim at when it was due".into()),
                    ),
                };
                injections.push(Injection {
                    fault: f.clone(),
                    at_s,
                    injected,
                    hang_ms: (f.kind == FaultKind::Hang).then_some(s.hang_ms),
                    note,
                });
            }
        }
        Mode::Realtime => {
            let mut sup = spawn_up(&s.exe, &args, &log)?;
            let epoch = wait_for_go(&run_dir, &mut sup)?;
            let mut rogues: Vec<(usize, Child)> = Vec::new();
            let sample_every = 60.0;
            let mut next_sample = 0.0;
            let mission = |ns: u64| ns.saturating_sub(epoch) as f64 * 1e-9;
            for f in &ep.faults {
                if s.stop.load(Ordering::SeqCst) {
                    break;
                }
                let due = epoch + (f.at_s * 1e9) as u64;
                if soak.is_some() {
                    while mission(monotonic_ns()) < f.at_s && !s.stop.load(Ordering::SeqCst) {
                        let t = mission(monotonic_ns());
                        if t >= next_sample {
                            let r = sample_resources(&prefix, Some(sup.id()), t);
                            eprintln!(
                                "  soak {:>6.0} s: RSS {} kB, {} fds, {} iceoryx2 files in /dev/shm, {} processes",
                                r.t_s, r.rss_kb, r.fds, r.shm_files, r.processes
                            );
                            samples.push(r);
                            next_sample += sample_every;
                        }
                        sleep_until_mono(due.min(monotonic_ns() + 1_000_000_000), s.stop);
                    }
                }
                sleep_until_mono(due, s.stop);
                if s.stop.load(Ordering::SeqCst) {
                    break;
                }
                let injected = inject_realtime(
                    s,
                    f,
                    &prefix,
                    &run_dir,
                    &log,
                    &mut sup,
                    &mut rogues,
                    injections.len(),
                    mission,
                );
                // A fault that could not be sent is reported as such; the run flies on and is
                // stopped and checked as any other.
                let inj = injected.unwrap_or_else(|e| Injection {
                    fault: f.clone(),
                    at_s: mission(monotonic_ns()),
                    injected: false,
                    hang_ms: None,
                    note: Some(format!("could not inject: {e:#}")),
                });
                if soak.is_some() {
                    // A soak's figures come at its end: say what it does meanwhile.
                    eprintln!(
                        "  {:>7.2} s: {} {}{}",
                        inj.at_s,
                        f.kind.name(),
                        f.target,
                        if inj.injected {
                            ""
                        } else {
                            " (nothing to aim at)"
                        }
                    );
                }
                injections.push(inj);
            }
            if soak.is_some() {
                samples.push(sample_resources(
                    &prefix,
                    Some(sup.id()),
                    mission(monotonic_ns()),
                ));
            }
            let left = ep.duration_s - mission(monotonic_ns());
            exit_code = wait_child(
                &mut sup,
                Duration::from_secs_f64(left.max(0.0) + 60.0),
                s.stop,
            );
            ended_at_s = Some(mission(monotonic_ns()));
            for (k, mut r) in rogues {
                let _ = wait_child(&mut r, Duration::from_secs(30), s.stop);
                let mut out = String::new();
                if let Some(mut o) = r.stdout.take() {
                    let _ = o.read_to_string(&mut out);
                }
                let line = out.lines().last().unwrap_or("").to_string();
                injections[k].note = Some(line);
            }
        }
    }
    std::thread::sleep(Duration::from_millis(300));
    let leaks = Leaks {
        nodes: aerograsp_bus::ensemble_nodes(&prefix)
            .map(|v| v.len())
            .unwrap_or(0),
        services: aerograsp_bus::ensemble_services(&prefix)
            .map(|v| v.len())
            .unwrap_or(0),
        shm: aerograsp_bus::root::ensemble_shm_files(&prefix).len(),
        processes: processes_with_arg(&prefix).len(),
        root: aerograsp_bus::root::ensemble_root(&prefix).exists() as usize,
    };
    if !leaks.is_clean() {
        // Counted above; removed so the next run starts clean.
        for pid in processes_with_arg(&prefix) {
            signal(pid, libc::SIGKILL);
        }
        let _ = Command::new(&s.exe)
            .args(["resources", "--prefix", &prefix, "--clean"])
            .output();
    }
    let mut record = read_record(s, &run_dir, exit_code, leaks.is_clean());
    record.planned_end_s = ep.duration_s;
    record.ended_at_s = ended_at_s;
    Ok(RunResult {
        injections,
        record,
        leaks,
        dir,
        samples,
    })
}

fn lockstep_fault_arg(f: &Fault, hang_ms: f64) -> String {
    let action = match f.kind {
        FaultKind::Kill9 => "kill".to_string(),
        FaultKind::Sigterm => "term".to_string(),
        FaultKind::Hang => format!("hang-{hang_ms}"),
        FaultKind::Rogue | FaultKind::Swap => unreachable!("not drawn in lockstep"),
    };
    format!("{}:{action}:{}", f.at_s, f.target)
}

/// The mission epoch (CLOCK_MONOTONIC) from the run's journal, once every process is ready.
fn wait_for_go(run_dir: &Path, sup: &mut Child) -> Result<u64> {
    let deadline = Instant::now() + Duration::from_secs(90);
    loop {
        if let Some(epoch) = entries(run_dir).iter().find_map(|e| match e {
            Entry::Go { epoch_ns } => Some(*epoch_ns),
            _ => None,
        }) {
            return Ok(epoch);
        }
        if let Ok(Some(st)) = sup.try_wait() {
            anyhow::bail!("the run ended before it flew ({st}); see its log");
        }
        if Instant::now() > deadline {
            let _ = sup.kill();
            anyhow::bail!("the run was not ready within 90 s");
        }
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[allow(clippy::too_many_arguments)]
fn inject_realtime(
    s: &Setup,
    f: &Fault,
    prefix: &str,
    run_dir: &Path,
    log: &Path,
    sup: &mut Child,
    rogues: &mut Vec<(usize, Child)>,
    index: usize,
    mission: impl Fn(u64) -> f64,
) -> Result<Injection> {
    let mut inj = Injection {
        fault: f.clone(),
        at_s: mission(monotonic_ns()),
        injected: false,
        hang_ms: None,
        note: None,
    };
    match f.kind {
        FaultKind::Rogue => {
            let child = Command::new(&s.exe)
                .args(["rogue", "--prefix", prefix, "--run-dir"])
                .arg(run_dir)
                .args(["--attack", &f.target])
                .args(["--seconds", &format!("{}", s.rogue_seconds)])
                .args(["--rate-hz", &format!("{}", s.rogue_rate_hz)])
                .stdin(Stdio::null())
                .stdout(Stdio::piped())
                .stderr(Stdio::null())
                .spawn()
                .context("starting the rogue")?;
            inj.at_s = mission(monotonic_ns());
            inj.injected = true;
            rogues.push((index, child));
        }
        FaultKind::Swap => {
            let (role, variant) = f.target.split_once(':').unwrap_or((&f.target, ""));
            inj.at_s = mission(monotonic_ns());
            let out = Command::new(&s.exe)
                .args([
                    "swap",
                    role,
                    "--to",
                    variant,
                    "--prefix",
                    prefix,
                    "--run-dir",
                ])
                .arg(run_dir)
                .args(["--timeout", "20"])
                .output()
                .context("running swap")?;
            inj.injected = true;
            inj.note = Some(format!(
                "swap exit {}",
                out.status
                    .code()
                    .map_or("by signal".into(), |c| c.to_string())
            ));
        }
        FaultKind::Kill9 | FaultKind::Hang | FaultKind::Sigterm => {
            let pid = if f.target == SUPERVISOR {
                // Not a zombie of a run that already ended (and nothing to adopt then).
                match sup.try_wait() {
                    Ok(None) => Some(sup.id()),
                    _ => None,
                }
            } else {
                // A standby or a restarted process may be on its way back: wait up to 1 s.
                let deadline = Instant::now() + Duration::from_secs(1);
                loop {
                    let p = victim_pid(run_dir, f.process(), f.at_standby());
                    if p.is_some() || Instant::now() > deadline {
                        break p;
                    }
                    std::thread::sleep(Duration::from_millis(20));
                }
            };
            let Some(pid) = pid else {
                inj.note = Some(format!("no live {} to aim at", f.target));
                return Ok(inj);
            };
            let sig = match f.kind {
                FaultKind::Kill9 => libc::SIGKILL,
                FaultKind::Hang => libc::SIGSTOP,
                _ => libc::SIGTERM,
            };
            inj.at_s = mission(monotonic_ns());
            signal(pid, sig);
            inj.injected = true;
            if f.kind == FaultKind::Hang {
                inj.hang_ms = Some(s.hang_ms);
                std::thread::sleep(Duration::from_secs_f64(s.hang_ms / 1e3));
                if process_alive(pid) {
                    signal(pid, libc::SIGCONT);
                }
            }
            if f.target == SUPERVISOR && f.kind == FaultKind::Kill9 {
                let _ = sup.wait();
                // A new supervisor takes the run over, as a person would after a crash.
                let args: Vec<String> = vec![
                    "up".into(),
                    "--adopt".into(),
                    prefix.to_string(),
                    "--run-dir".into(),
                    run_dir.display().to_string(),
                    "--summary".into(),
                    run_dir
                        .parent()
                        .unwrap_or(run_dir)
                        .join("summary.json")
                        .display()
                        .to_string(),
                    "--quiet".into(),
                ];
                *sup = spawn_up(&s.exe, &args, log)?;
            }
        }
    }
    Ok(inj)
}

/// What the run left behind, read back.
fn read_record(s: &Setup, run_dir: &Path, exit_code: Option<i32>, clean: bool) -> RunRecord {
    let journal = entries(run_dir);
    let epoch = journal.iter().find_map(|e| match e {
        Entry::Go { epoch_ns } => Some(*epoch_ns),
        _ => None,
    });
    let to_mission = |wall_ns: u64| epoch.map(|e| wall_ns.saturating_sub(e) as f64 * 1e-9);
    let mut rec = RunRecord {
        exit_code,
        clean,
        max_error_m: s.ens.flight.max_error_m,
        ..Default::default()
    };
    for e in &journal {
        match e {
            Entry::Event { t_s, text, wall_ns } => {
                let t = t_s.or_else(|| {
                    (s.mode == Mode::Realtime)
                        .then(|| to_mission(*wall_ns))
                        .flatten()
                });
                if let Some(t) = t {
                    rec.events.push((t, text.clone()));
                }
            }
            Entry::Adopted { wall_ns, .. } if s.mode == Mode::Realtime => {
                rec.adopted_at_s.extend(to_mission(*wall_ns));
            }
            Entry::Counters { wall_ns, processes } if s.mode == Mode::Realtime => {
                if let Some(t) = to_mission(*wall_ns) {
                    rec.rejected
                        .push((t, processes.iter().map(|p| p.rejected_samples).sum()));
                }
            }
            _ => {}
        }
    }
    if let Ok(trace) = aerograsp_experiment::Trace::load(run_dir.join("trace.jsonl")) {
        rec.trace = Some(
            trace
                .samples
                .iter()
                .map(|p| (p.t_s, p.position_error_m))
                .collect(),
        );
    }
    let eval: Option<serde_json::Value> = std::fs::read_to_string(run_dir.join("evaluation.json"))
        .ok()
        .and_then(|t| serde_json::from_str(&t).ok());
    if let Some(ev) = &eval {
        rec.end_s = ev["sim_seconds"].as_f64();
        rec.gaps_complete = ev["actuator"]["gaps_truncated_cycles"].as_u64() == Some(0);
        if let Some(gaps) = ev["actuator"]["gaps"].as_array() {
            rec.gaps = gaps
                .iter()
                .filter_map(|g| Some((g[0].as_f64()?, g[1].as_f64()?, g[2].as_u64()?)))
                .collect();
        }
    }
    rec
}

#[cfg(test)]
mod tests {
    use super::process_kind;

    #[test]
    fn a_soak_counts_the_ensemble_apart_from_the_tools_that_name_its_prefix() {
        let cmd = |args: &[&str]| args.join("\0").into_bytes();
        let kind = |args: &[&str]| process_kind(&cmd(args));
        assert_eq!(
            kind(&["aerograsp", "service", "plant-sim", "--prefix", "p"]),
            "plant-sim"
        );
        assert_eq!(kind(&["aerograsp", "up", "--prefix", "p"]), "supervisor");
        assert_eq!(kind(&["aerograsp", "up", "--adopt", "p"]), "supervisor");
        assert_eq!(
            kind(&["aerograsp", "swap", "attitude", "--prefix", "p"]),
            "tool:swap"
        );
        assert_eq!(kind(&["aerograsp", "rogue", "--prefix", "p"]), "tool:rogue");
        assert_eq!(kind(&["aerograsp"]), "tool");
    }
}
