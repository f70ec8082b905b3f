//! Reference probes (`aerograsp profile`): an empty loop per distinct loop rate with the same
//! timer and scheduling as the services, i.e. what the machine itself can do at that moment.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use aerograsp_config::{Ensemble, Sched};
use anyhow::{Context, Result};

use super::members::describe_exit;

/// A measuring process run beside the ensemble: a probe (ours: its failure fails the run) or
/// cyclictest (a tool we did not write, refused FIFO 99 without real-time rights: its failure
/// leaves its report out and is a warning).
pub struct Beside {
    pub name: String,
    pub child: Child,
    pub required: bool,
}

/// One reference probe per distinct loop rate, with the scheduling of the highest-priority
/// process at that rate (or the forced one).
pub fn spawn_probes(
    exe: &Path,
    prefix: &str,
    ens: &Ensemble,
    sched: Option<Sched>,
    run_dir: &Path,
) -> Result<Vec<Beside>> {
    let mut by_rate: BTreeMap<u64, &aerograsp_config::ProcessConfig> = BTreeMap::new();
    for p in &ens.processes {
        let key = p.timing.rate_hz.round() as u64;
        match by_rate.get(&key) {
            Some(q) if q.scheduling.priority >= p.scheduling.priority => {}
            _ => {
                by_rate.insert(key, p);
            }
        }
    }
    let mut probes = Vec::new();
    for p in by_rate.values() {
        let args = aerograsp_runtime::probe::ProbeArgs {
            rate_hz: p.timing.rate_hz,
            sched: sched.unwrap_or(ens.sched_of(p)),
            priority: p.scheduling.priority,
            cpus: p.scheduling.cpus.clone(),
            lock_memory: ens.lock_memory_of(p),
            catch_up_cycles: p.timing.catch_up_cycles as u64,
            out: probe_path(run_dir, p.timing.rate_hz),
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
        probes.push(Beside {
            name: args.name(),
            child,
            required: true,
        });
    }
    Ok(probes)
}

/// Where the probe at `rate_hz` writes its profile.
pub fn probe_path(run_dir: &Path, rate_hz: f64) -> PathBuf {
    run_dir.join(format!("probe-{rate_hz}.profile.json"))
}

/// SIGTERM every probe and wait; returns how many required ones failed.
pub fn stop_probes(probes: &mut Vec<Beside>) -> usize {
    for Beside { child: c, .. } in probes.iter() {
        // SAFETY: SIGTERM to our own child.
        unsafe {
            libc::kill(c.id() as i32, libc::SIGTERM);
        }
    }
    let mut failed = 0;
    for Beside {
        name,
        child: mut c,
        required,
    } in probes.drain(..)
    {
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
            if !required {
                let why = c.stderr.take().and_then(|mut e| {
                    let mut text = String::new();
                    std::io::Read::read_to_string(&mut e, &mut text).ok()?;
                    Some(text.trim().to_string())
                });
                eprintln!(
                    "aerograsp: warning: {name} ended badly ({:?}){}; its report is left out",
                    status.map(describe_exit),
                    why.filter(|w| !w.is_empty())
                        .map(|w| format!(": {w}"))
                        .unwrap_or_default()
                );
                continue;
            }
            eprintln!(
                "aerograsp: {name} ended badly ({:?})",
                status.map(describe_exit)
            );
            failed += 1;
        }
    }
    failed
}
