//! `aerograsp record`: the recorder, a process off the real-time path (SCHED_OTHER, on a CPU the
//! control chain does not use when the machine has one) that subscribes to every topic of an
//! ensemble and writes MCAP (aerograsp-recording).
//!
//! Two ways to run it:
//! - `up --record FILE` (and `experiment`, `profile`) starts it before anything else of the run
//!   (`--supervised`): it says `ready` on stdout once every subscriber is open, so it hears
//!   every sample from the first; at the end the supervisor sends `drain` (it answers with the
//!   counts per channel) and `finish SPEC` (attachments and metadata to add; it answers `done
//!   BYTES` and exits). A supervisor that dies closes its stdin: the recorder drains, closes the
//!   file and exits, so nothing recorded is lost. In lockstep it holds the run's gate
//!   (aerograsp_runtime::record_gate), so the recording is complete.
//! - `aerograsp record --prefix P --out FILE` attaches to a running ensemble: it first asks the
//!   supervisor (with the run's control token) to count it as an observer, so the census does
//!   not take it for an intruder, then records until Ctrl-C, `--duration` or the run's end.
//!   Samples published before it attached are counted as `before_start`.

use std::collections::BTreeMap;
use std::io::{BufRead, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{channel, Receiver, TryRecvError};
use std::sync::Arc;
use std::time::{Duration, Instant};

use aerograsp_bus::Bus;
use aerograsp_recording::{Attachment, ChannelCounts, Recorder};
use aerograsp_runtime::record_gate::RecordGate;
use anyhow::{bail, Context, Result};
use clap::Args;
use serde::{Deserialize, Serialize};

#[derive(Args, Debug)]
#[command(
    after_help = "Exit codes: 0 the recording was written and closed, 1 it could not be made. \
                  The counts per channel are printed at the end (recorded, lost)."
)]
pub struct RecordArgs {
    /// The ensemble's iceoryx2 prefix; needed when several ensembles run.
    #[arg(long, visible_alias = "ensemble")]
    pub prefix: Option<String>,
    /// The MCAP file to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Stop after this many seconds (wall). Default: at Ctrl-C or when the run ends.
    #[arg(long)]
    pub duration: Option<f64>,
    /// The run's directory (its control token; default: found from the prefix).
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// Started by the supervisor of the run: commands on stdin, answers on stdout.
    #[arg(long, hide = true)]
    pub supervised: bool,
    /// Drain every this many µs when nothing new came (default: 200 in lockstep, 2000 in real
    /// time).
    #[arg(long, hide = true)]
    pub idle_us: Option<u64>,
}

/// What the supervisor asks the recorder to add at the end (`finish SPEC`, SPEC a JSON file).
#[derive(Debug, Default, Serialize, Deserialize)]
pub struct FinishSpec {
    /// (name in the recording, media type, file to read).
    pub attachments: Vec<(String, String, PathBuf)>,
    /// Metadata records: name → string map.
    pub metadata: BTreeMap<String, BTreeMap<String, String>>,
}

pub fn run(a: RecordArgs) -> i32 {
    match record(a) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("error: record: {e:#}");
            1
        }
    }
}

/// Lines from stdin, read on their own thread (EOF: the supervisor is gone).
pub(crate) fn stdin_lines() -> Receiver<Option<String>> {
    let (tx, rx) = channel();
    std::thread::spawn(move || {
        let stdin = std::io::stdin();
        for line in stdin.lock().lines() {
            match line {
                Ok(l) => {
                    if tx.send(Some(l)).is_err() {
                        return;
                    }
                }
                Err(_) => break,
            }
        }
        let _ = tx.send(None);
    });
    rx
}

pub(crate) fn say(line: &str) -> Result<()> {
    let mut out = std::io::stdout().lock();
    writeln!(out, "{line}")?;
    out.flush()?;
    Ok(())
}

/// Drain until two passes in a row find nothing (samples still in flight come in between):
/// for the end of a run, when nothing publishes any more. A recording of an ensemble that goes
/// on flying ends with one last pass instead.
/// Bounded (2 s) in case something still publishes after all.
fn drain_all(rec: &mut Recorder, gate: Option<&RecordGate>) -> Result<()> {
    let mut quiet = 0;
    let until = Instant::now() + Duration::from_secs(2);
    while quiet < 2 && Instant::now() < until {
        let started = gate.map(RecordGate::started);
        if rec.pass()? == 0 {
            quiet += 1;
            std::thread::sleep(Duration::from_millis(2));
        } else {
            quiet = 0;
        }
        if let (Some(g), Some(t)) = (gate, started) {
            g.drained(t);
        }
    }
    Ok(())
}

fn record(a: RecordArgs) -> Result<()> {
    // Never above a control loop, whatever the parent's policy was.
    aerograsp_runtime::realtime::set_sched_other();
    let (prefix, run_dir) = if a.supervised {
        let prefix = a.prefix.clone().context("--supervised needs --prefix")?;
        let dir = a.run_dir.clone().context("--supervised needs --run-dir")?;
        (prefix, dir)
    } else {
        let prefix = super::control_client::pick_ensemble(a.prefix.as_deref())
            .map_err(anyhow::Error::msg)?;
        let dir = a
            .run_dir
            .clone()
            .unwrap_or_else(|| crate::ensemble::control_server::locate_run_dir(&prefix));
        super::control_client::observe(&prefix, Some(&dir))?;
        (prefix, dir)
    };
    let bus = Bus::new(
        &prefix,
        &format!("recorder-{}", std::process::id()),
        u32::MAX,
        0,
    )?;
    // The supervisor creates the gate for a lockstep run only.
    let gate = if a.supervised {
        RecordGate::open_if_recorded(&run_dir)?
    } else {
        None
    };
    let mut rec = Recorder::create(&bus, &a.out, gate.is_some())?;
    if let Some(g) = &gate {
        g.attach(std::process::id());
    }
    let idle = Duration::from_micros(
        a.idle_us
            .unwrap_or(if gate.is_some() { 200 } else { 2_000 }),
    );
    // Ctrl-C or SIGTERM: close the file with what was recorded (the supervisor starts its
    // recorder in a process group of its own, so a Ctrl-C in the terminal reaches only the
    // supervisor, which then ends the recording itself, attachments and all).
    let stop = Arc::new(AtomicBool::new(false));
    {
        let s = stop.clone();
        ctrlc::set_handler(move || s.store(true, Ordering::SeqCst))
            .context("installing the Ctrl-C handler")?;
    }
    if !a.supervised {
        eprintln!(
            "aerograsp record: recording {prefix:?} into {} (Ctrl-C ends it)",
            a.out.display()
        );
    }
    let commands = a.supervised.then(stdin_lines);
    if a.supervised {
        say("ready")?;
    }
    let t0 = Instant::now();
    let supervisor_pid = std::fs::read_to_string(run_dir.join("supervisor.pid"))
        .ok()
        .and_then(|t| t.trim().parse::<u32>().ok());
    let mut next_liveness = Instant::now();
    let mut finish_spec = FinishSpec::default();
    loop {
        let started = gate.as_ref().map(RecordGate::started);
        let n = rec.pass()?;
        if let (Some(g), Some(t)) = (&gate, started) {
            g.drained(t);
        }
        if let Some(rx) = &commands {
            match rx.try_recv() {
                Ok(Some(line)) => {
                    let line = line.trim();
                    if line == "drain" {
                        drain_all(&mut rec, gate.as_ref())?;
                        // The counts the summary judges completeness by are of samples in
                        // the file, not merely taken: a writer's error fails here.
                        rec.sync()?;
                        say(&format!("counts {}", serde_json::to_string(&rec.counts())?))?;
                    } else if let Some(spec) = line.strip_prefix("finish ") {
                        drain_all(&mut rec, gate.as_ref())?;
                        let text = std::fs::read_to_string(spec)
                            .with_context(|| format!("reading {spec}"))?;
                        finish_spec = serde_json::from_str(&text)
                            .with_context(|| format!("parsing {spec}"))?;
                        break;
                    } else {
                        bail!("unknown command {line:?} on stdin");
                    }
                }
                Ok(None) | Err(TryRecvError::Disconnected) => {
                    eprintln!("aerograsp record: the supervisor is gone; closing the recording");
                    rec.pass()?;
                    break;
                }
                Err(TryRecvError::Empty) => {}
            }
            if stop.load(Ordering::SeqCst) {
                eprintln!("aerograsp record: stopped by a signal; closing the recording");
                rec.pass()?;
                break;
            }
        } else {
            if stop.load(Ordering::SeqCst)
                || a.duration.is_some_and(|d| t0.elapsed().as_secs_f64() >= d)
            {
                rec.pass()?;
                break;
            }
            if Instant::now() >= next_liveness {
                next_liveness = Instant::now() + Duration::from_millis(200);
                if supervisor_pid.is_some_and(|p| !aerograsp_runtime::trust::process_alive(p)) {
                    eprintln!("aerograsp record: the run ended");
                    drain_all(&mut rec, None)?;
                    break;
                }
            }
        }
        if n == 0 {
            std::thread::sleep(idle);
        }
    }
    let counts = rec.counts();
    let mut attachments = Vec::new();
    if !a.supervised {
        // What a recording made by attaching can still carry: the run's file and journal.
        for (name, media) in [
            ("ensemble.toml", "application/toml"),
            ("journal.jsonl", "application/x-ndjson"),
        ] {
            finish_spec
                .attachments
                .push((name.into(), media.into(), run_dir.join(name)));
        }
    }
    for (name, media_type, path) in &finish_spec.attachments {
        match std::fs::read(path) {
            Ok(data) => attachments.push(Attachment {
                name: name.clone(),
                media_type: media_type.clone(),
                data,
            }),
            Err(e) => eprintln!(
                "aerograsp record: warning: not attaching {}: {e}",
                path.display()
            ),
        }
    }
    let metadata: Vec<(String, BTreeMap<String, String>)> =
        finish_spec.metadata.into_iter().collect();
    let bytes = rec.finish(&attachments, &metadata)?;
    if a.supervised {
        say(&format!("done {bytes}"))?;
    } else {
        print_counts(&a.out, bytes, &counts);
    }
    Ok(())
}

/// The end-of-recording table (standalone runs; the supervisor prints its own).
pub fn print_counts(path: &Path, bytes: u64, counts: &BTreeMap<String, ChannelCounts>) {
    let recorded: u64 = counts.values().map(|c| c.recorded).sum();
    let lost: u64 = counts.values().map(|c| c.lost).sum();
    eprintln!(
        "aerograsp record: {} messages on {} channels, {lost} lost, {:.1} MB in {}",
        recorded,
        counts.len(),
        bytes as f64 / 1e6,
        path.display()
    );
    for (topic, c) in counts {
        if c.lost + c.before_start + c.out_of_order > 0 {
            eprintln!(
                "  /{topic}: {} recorded, {} lost, {} before the recorder attached, {} out of order",
                c.recorded, c.lost, c.before_start, c.out_of_order
            );
        }
    }
}
