//! `--record FILE`: the recorder child (`aerograsp record --supervised`, cli/record.rs), started
//! before anything else of the run so it hears every sample from the first, and the summary's
//! `recording` section: per channel what it recorded against what the processes published.

use std::collections::BTreeMap;
use std::io::{BufRead, BufReader, Write};
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdin, Command, Stdio};
use std::sync::mpsc::{channel, Receiver, RecvTimeoutError};
use std::time::Duration;

use aerograsp_config::{Mode, PlacementPlan};
use aerograsp_recording::ChannelCounts;
use aerograsp_runtime::realtime::CpuMask;
use aerograsp_runtime::record_gate::RecordGate;
use anyhow::{bail, Context, Result};
use serde_json::json;

use super::summary::{final_stats, ProcessRecord};
use crate::cli::record::FinishSpec;

/// How long the recorder may take to open every topic, and to drain at the end.
const ANSWER_TIMEOUT: Duration = Duration::from_secs(30);

/// The running recorder.
pub struct RecorderChild {
    child: Child,
    /// None once closed: the recorder then finishes the file with what it has and exits.
    stdin: Option<ChildStdin>,
    lines: Receiver<String>,
    pub path: PathBuf,
    /// Reaped (its exit status read).
    reaped: bool,
}

/// The CPUs the recorder runs on: every CPU the control chain does not use (lockstep: all but
/// the chain's; real time: all but those of plant-sim and attitude-ctl as planned), or every
/// CPU when that leaves none.
pub fn recorder_cpus(plan: &PlacementPlan) -> Vec<usize> {
    let busy: Vec<usize> = match (plan.mode, plan.chain_cpu()) {
        (Mode::Lockstep, Some(cpu)) => vec![cpu],
        _ => ["plant-sim", "attitude-ctl"]
            .iter()
            .filter_map(|n| plan.process(n))
            .flat_map(|p| p.cpus.iter().copied())
            .collect(),
    };
    let free: Vec<usize> = plan
        .machine_cpus
        .iter()
        .copied()
        .filter(|c| !busy.contains(c))
        .collect();
    if free.is_empty() {
        plan.machine_cpus.clone()
    } else {
        free
    }
}

/// Start `cmd` as a supervised observer child (the recorder, the Zenoh bridge): commands on its
/// stdin, one answer a line on its stdout (read on a thread of its own), stderr shared. It runs
/// on [`recorder_cpus`], at `nice` (0: as the supervisor), in a process group of its own: a
/// Ctrl-C in the terminal reaches the supervisor, which ends the child in order, not mid-write.
pub(crate) fn spawn_line_child(
    mut cmd: Command,
    plan: &PlacementPlan,
    nice: i32,
    what: &str,
) -> Result<(Child, ChildStdin, Receiver<String>)> {
    cmd.stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit());
    let mask = CpuMask::of(&recorder_cpus(plan));
    // SAFETY: the closure makes only async-signal-safe system calls (setpgid,
    // sched_setaffinity, setpriority).
    unsafe {
        cmd.pre_exec(move || {
            libc::setpgid(0, 0);
            if let Some(m) = &mask {
                let _ = m.apply();
            }
            if nice != 0 {
                libc::setpriority(libc::PRIO_PROCESS, 0, nice);
            }
            Ok(())
        });
    }
    let mut child = cmd
        .spawn()
        .with_context(|| format!("starting {what} ({:?})", cmd.get_program()))?;
    let stdin = child
        .stdin
        .take()
        .with_context(|| format!("{what}'s stdin"))?;
    let stdout = child
        .stdout
        .take()
        .with_context(|| format!("{what}'s stdout"))?;
    let (tx, lines) = channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stdout).lines() {
            let Ok(l) = line else { return };
            if tx.send(l).is_err() {
                return;
            }
        }
    });
    Ok((child, stdin, lines))
}

impl RecorderChild {
    /// Start the recorder of `prefix` writing `out`, and wait until it listens on every topic.
    /// In lockstep the run's gate is created first, so the clock master waits for it.
    pub fn start(
        exe: &Path,
        prefix: &str,
        run_dir: &Path,
        out: &Path,
        plan: &PlacementPlan,
    ) -> Result<Self> {
        if plan.mode == Mode::Lockstep {
            RecordGate::create(run_dir)?;
        }
        let mut cmd = Command::new(exe);
        cmd.args(["record", "--supervised", "--prefix", prefix, "--run-dir"])
            .arg(run_dir)
            .arg("--out")
            .arg(out);
        let (child, stdin, lines) = spawn_line_child(cmd, plan, 0, "the recorder")?;
        let mut me = Self {
            child,
            stdin: Some(stdin),
            lines,
            path: out.to_path_buf(),
            reaped: false,
        };
        let first = me.answer("ready")?;
        if first != "ready" {
            bail!("the recorder said {first:?} instead of ready");
        }
        Ok(me)
    }

    /// The recorder's process id (a process the supervisor started: never an intruder).
    pub fn pid(&self) -> u32 {
        self.child.id()
    }

    fn answer(&mut self, what: &str) -> Result<String> {
        match self.lines.recv_timeout(ANSWER_TIMEOUT) {
            Ok(l) => Ok(l),
            Err(RecvTimeoutError::Timeout) => bail!(
                "the recorder did not answer ({what}) within {} s",
                ANSWER_TIMEOUT.as_secs()
            ),
            Err(RecvTimeoutError::Disconnected) => {
                let status = self.child.wait().ok();
                self.reaped = true;
                bail!("the recorder ended before it answered ({what}): {status:?}")
            }
        }
    }

    fn send(&mut self, line: &str) -> Result<()> {
        let stdin = self
            .stdin
            .as_mut()
            .context("the recorder's stdin is closed")?;
        writeln!(stdin, "{line}")?;
        stdin.flush()?;
        Ok(())
    }

    /// Record what is still queued and return the counts per channel.
    pub fn drain(&mut self) -> Result<BTreeMap<String, ChannelCounts>> {
        self.send("drain")?;
        let line = self.answer("drain")?;
        let json = line
            .strip_prefix("counts ")
            .with_context(|| format!("the recorder said {line:?} instead of its counts"))?;
        Ok(serde_json::from_str(json)?)
    }

    /// Add `spec`'s attachments and metadata, close the file; returns its size, bytes.
    pub fn finish(mut self, spec: &FinishSpec, run_dir: &Path) -> Result<u64> {
        let spec_path = run_dir.join("recording-finish.json");
        std::fs::write(&spec_path, serde_json::to_vec(spec)?)?;
        self.send(&format!("finish {}", spec_path.display()))?;
        let line = self.answer("finish")?;
        let bytes = line
            .strip_prefix("done ")
            .and_then(|b| b.parse().ok())
            .with_context(|| format!("the recorder said {line:?} instead of done"))?;
        let status = self.child.wait()?;
        self.reaped = true;
        if !status.success() {
            bail!("the recorder exited with {status}");
        }
        let _ = std::fs::remove_file(&spec_path);
        Ok(bytes)
    }

    /// End it without attachments (a run that did not start, a failed drain): it closes the
    /// file with what it recorded and exits.
    pub fn abandon(self) {
        drop(self);
    }
}

impl Drop for RecorderChild {
    fn drop(&mut self) {
        if self.reaped {
            return;
        }
        // EOF on its stdin: one last pass, the file closed, exit. Killed only if it hangs.
        self.stdin = None;
        let deadline = std::time::Instant::now() + ANSWER_TIMEOUT;
        loop {
            match self.child.try_wait() {
                Ok(Some(_)) | Err(_) => return,
                Ok(None) if std::time::Instant::now() >= deadline => {
                    let _ = self.child.kill();
                    let _ = self.child.wait();
                    return;
                }
                Ok(None) => std::thread::sleep(Duration::from_millis(10)),
            }
        }
    }
}

/// The samples each process of the run published per topic, from the counters every process
/// writes when it exits (`published` of its stats, read as the summary reads them), plus the
/// supervisor's own. The second value is false when one of `procs` left no readable counters
/// (killed).
pub fn published_by_topic(
    run_dir: &Path,
    supervisor: &BTreeMap<String, u64>,
    procs: &[ProcessRecord],
) -> (BTreeMap<String, u64>, bool) {
    let mut counts = supervisor.clone();
    let mut all = true;
    for p in procs {
        let Some(stats) = final_stats(run_dir, p) else {
            all = false;
            continue;
        };
        for (topic, n) in stats.published {
            *counts.entry(topic).or_insert(0) += n;
        }
    }
    (counts, all)
}

/// The summary's `recording` section. `complete`: on every channel the file holds exactly the
/// samples the processes say they published, once each, and no gap (what lockstep guarantees).
/// Samples no process of the run accounts for (a foreign publisher's, replays) make a channel
/// not match: the recording is then not called complete, whatever else it holds.
pub fn summary_section(
    file: &Path,
    counts: &BTreeMap<String, ChannelCounts>,
    published: &BTreeMap<String, u64>,
    counters_complete: bool,
    detached: bool,
) -> serde_json::Value {
    let mut channels = serde_json::Map::new();
    let mut complete = counters_complete && !detached;
    let mut lost_total = 0;
    // A topic a process published that the recorder has no channel for is a topic missed.
    let mut all = counts.clone();
    for topic in published.keys() {
        all.entry(topic.clone()).or_default();
    }
    for (topic, c) in &all {
        let sent = published.get(topic).copied().unwrap_or(0);
        let distinct = c.recorded.saturating_sub(c.out_of_order);
        let missing = sent.saturating_sub(distinct);
        complete &= distinct == sent && c.lost == 0;
        lost_total += missing.max(c.lost);
        channels.insert(
            topic.clone(),
            json!({
                "recorded": c.recorded,
                "published": counters_complete.then_some(sent),
                "lost": c.lost,
                "before_start": c.before_start,
                "out_of_order": c.out_of_order,
            }),
        );
    }
    json!({
        "file": file.display().to_string(),
        "complete": complete,
        "lost": lost_total,
        "recorder_detached": detached,
        "channels": channels,
    })
}

/// A run being recorded: the recorder, and what the recording's end needs.
pub(crate) struct Recording {
    pub child: RecorderChild,
    /// The ensemble file, attached to the recording.
    pub config: PathBuf,
    /// What this process had published on the prefix before the run (an experiment runs
    /// several ensembles from one process).
    pub supervisor_published_before: BTreeMap<String, u64>,
    /// The gains files the ensemble file names (as it names them, and where they are), attached
    /// too: a recording is a flight `aerograsp replay` can run again by itself.
    pub gains: Vec<(String, PathBuf)>,
    /// Faults planned on the command line (`--kill-at`, `--fault-at`): a replay cannot plan
    /// them again (they are not in the ensemble file).
    pub planned_faults: usize,
}

/// The gains files the ensemble file `config` names: each as the file names it, and its path.
pub(crate) fn gains_files(config: &Path) -> Vec<(String, PathBuf)> {
    let base = config.parent().unwrap_or(Path::new("."));
    std::fs::read_to_string(config)
        .ok()
        .and_then(|text| crate::cli::gains_files_of(&text).ok())
        .unwrap_or_default()
        .into_iter()
        .map(|n| {
            let path = base.join(&n);
            (n, path)
        })
        .collect()
}

/// Put the recording's counts into the summary `s` (`recording`), attach the run's file,
/// summary and journal and its swaps and fail-overs, and close the file. False when the
/// recording failed or lacks samples (said on the terminal; the summary says which).
#[allow(clippy::too_many_arguments)]
pub(crate) fn finish_recording(
    rec: Recording,
    counts: Option<&BTreeMap<String, aerograsp_recording::ChannelCounts>>,
    s: &mut serde_json::Value,
    procs: &[ProcessRecord],
    run_dir: &Path,
    journal: &Path,
    prefix: &str,
    mode: Mode,
    seed: u64,
    duration_s: f64,
) -> bool {
    let path = rec.child.path.clone();
    let Some(counts) = counts else {
        rec.child.abandon();
        return false;
    };
    let mut supervisor = aerograsp_bus::published_counts(prefix);
    for (topic, before) in &rec.supervisor_published_before {
        if let Some(n) = supervisor.get_mut(topic) {
            *n = n.saturating_sub(*before);
        }
    }
    let (published, counters_complete) = published_by_topic(run_dir, &supervisor, procs);
    let detached = aerograsp_runtime::record_gate::RecordGate::open_if_recorded(run_dir)
        .ok()
        .flatten()
        .is_some_and(|g| g.detached());
    let section = summary_section(&path, counts, &published, counters_complete, detached);
    let complete = section["complete"] == true;
    let lost = section["lost"].as_u64().unwrap_or(0);
    s["recording"] = section;
    let summary_copy = run_dir.join("summary.json");
    let _ = std::fs::write(
        &summary_copy,
        serde_json::to_string_pretty(s).unwrap_or_default() + "\n",
    );
    let text = |v: &serde_json::Value| serde_json::to_string(v).unwrap_or_default();
    let spec = crate::cli::record::FinishSpec {
        attachments: vec![
            (
                "ensemble.toml".into(),
                "application/toml".into(),
                rec.config.clone(),
            ),
            (
                "summary.json".into(),
                "application/json".into(),
                summary_copy,
            ),
            (
                "journal.jsonl".into(),
                "application/x-ndjson".into(),
                journal.to_path_buf(),
            ),
        ]
        .into_iter()
        .chain(
            rec.gains
                .iter()
                .map(|(name, path)| (name.clone(), "application/toml".into(), path.clone())),
        )
        .collect(),
        metadata: BTreeMap::from([
            (
                "aerograsp.run".to_string(),
                BTreeMap::from([
                    ("prefix".to_string(), prefix.to_string()),
                    ("mode".to_string(), mode.as_str().to_string()),
                    ("seed".to_string(), seed.to_string()),
                    ("duration_s".to_string(), duration_s.to_string()),
                    ("planned_faults".to_string(), rec.planned_faults.to_string()),
                    ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
                ]),
            ),
            (
                "aerograsp.transitions".to_string(),
                BTreeMap::from([
                    ("swaps".to_string(), text(&s["swaps"])),
                    ("failovers".to_string(), text(&s["failovers"])),
                    ("flight".to_string(), text(&s["flight"])),
                ]),
            ),
        ]),
    };
    match rec.child.finish(&spec, run_dir) {
        Ok(bytes) => {
            let recorded: u64 = counts.values().map(|c| c.recorded).sum();
            eprintln!(
                "aerograsp: recorded {recorded} messages on {} channels into {} ({:.1} MB){}",
                counts.len(),
                path.display(),
                bytes as f64 / 1e6,
                if complete {
                    ", every published sample".to_string()
                } else {
                    format!(", {lost} sample(s) missing (summary: recording.channels)")
                }
            );
            complete || mode == Mode::Realtime
        }
        Err(e) => {
            eprintln!(
                "aerograsp: warning: the recording {}: {e:#}",
                path.display()
            );
            false
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn counts(recorded: u64, lost: u64) -> ChannelCounts {
        ChannelCounts {
            recorded,
            lost,
            ..Default::default()
        }
    }

    #[test]
    fn a_recording_is_complete_only_when_every_published_sample_is_in_it() {
        let file = Path::new("f.mcap");
        let c = BTreeMap::from([("imu".to_string(), counts(10, 0))]);
        let all = BTreeMap::from([("imu".to_string(), 10)]);
        let s = summary_section(file, &c, &all, true, false);
        assert_eq!(s["complete"], true);
        assert_eq!(s["channels"]["imu"]["published"], 10);
        // One published sample the recorder never saw (a loss the sequences cannot show:
        // the last one).
        let more = BTreeMap::from([("imu".to_string(), 11)]);
        let s = summary_section(file, &c, &more, true, false);
        assert_eq!(s["complete"], false);
        assert_eq!(s["lost"], 1);
        // A topic published that has no channel.
        let other = BTreeMap::from([("imu".to_string(), 10), ("new_topic".to_string(), 3)]);
        let s = summary_section(file, &c, &other, true, false);
        assert_eq!(s["complete"], false);
        assert_eq!(s["channels"]["new_topic"]["recorded"], 0);
        // More in the file than the processes sent (a foreign publisher): not complete.
        let extra = BTreeMap::from([("imu".to_string(), counts(11, 0))]);
        assert_eq!(
            summary_section(file, &extra, &all, true, false)["complete"],
            false
        );
        // A gap, a process without counters, a detached recorder: never complete.
        let gap = BTreeMap::from([("imu".to_string(), counts(10, 2))]);
        assert_eq!(
            summary_section(file, &gap, &all, true, false)["complete"],
            false
        );
        let s = summary_section(file, &c, &all, false, false);
        assert_eq!(s["complete"], false);
        assert!(s["channels"]["imu"]["published"].is_null());
        assert_eq!(
            summary_section(file, &c, &all, true, true)["complete"],
            false
        );
    }
}
