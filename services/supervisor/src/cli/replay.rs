//! `aerograsp replay FILE`: fly a recorded lockstep flight again through the processes under
//! test, fed the recorded sensors (and the recorded outputs of every other process), and
//! compare what they publish with what they published then, message by message.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Component, Path, PathBuf};

use aerograsp_config::{Ensemble, Mode, ServiceKind};
use aerograsp_recording::compare::{compare, Comparison};
use aerograsp_recording::RecordingFile;
use anyhow::{bail, Context, Result};
use clap::Args;

use crate::ensemble::run::{run as run_ensemble, RunOptions};

#[derive(Args, Debug)]
#[command(
    after_help = "Exit codes: 0 every compared message is identical, 1 they differ or \
the replay could not run, 2 the recording or the arguments were refused (nothing started)."
)]
pub struct ReplayArgs {
    /// A recording of a lockstep flight (`aerograsp up --mode lockstep --record FILE`).
    pub file: PathBuf,
    /// The processes to run and test, comma-separated (default: every process but
    /// plant-sim). Every other process plays its recorded outputs back in its place.
    #[arg(long, value_delimiter = ',', value_name = "NAME,...")]
    pub processes: Vec<String>,
    /// Run the processes under test from this ensemble file instead of the recorded one (the
    /// same processes in the same order): what a changed gain or variant does with the
    /// recorded inputs.
    #[arg(long, value_name = "FILE")]
    pub config: Option<PathBuf>,
    /// Print `{"identical", "compared", "first_difference", ...}` as JSON on stdout.
    #[arg(long)]
    pub json: bool,
    /// Where the replay's own recording goes (default: REPLAY_DIR/replay.mcap).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Working folder: the recorded ensemble file and gains, the run folder, the replay's
    /// recording (default: $TMPDIR/aerograsp-replay/PREFIX).
    #[arg(long, value_name = "DIR")]
    pub dir: Option<PathBuf>,
    /// iceoryx2 name prefix of the replay's ensemble (default: replay-PID).
    #[arg(long)]
    pub prefix: Option<String>,
    /// No status line while the replay flies.
    #[arg(long)]
    pub quiet: bool,
}

/// A refusal (exit 2) rather than a failure (exit 1).
#[derive(Debug)]
struct Refused(String);

impl std::fmt::Display for Refused {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.0)
    }
}

impl std::error::Error for Refused {}

fn refuse<T>(msg: impl Into<String>) -> Result<T> {
    Err(Refused(msg.into()).into())
}

pub fn run(a: ReplayArgs) -> i32 {
    match replay(&a) {
        Ok(c) => {
            if a.json {
                println!("{}", serde_json::to_string_pretty(&c).unwrap_or_default());
            }
            print_verdict(&c);
            if c.identical {
                0
            } else {
                1
            }
        }
        Err(e) => {
            eprintln!("error: replay: {e:#}");
            if e.downcast_ref::<Refused>().is_some() {
                2
            } else {
                1
            }
        }
    }
}

fn print_verdict(c: &Comparison) {
    let topics: Vec<&str> = c.topics.keys().map(String::as_str).collect();
    match &c.first_difference {
        None => eprintln!(
            "aerograsp: replay identical: {} messages compared on {}",
            c.compared,
            topics.join(", ")
        ),
        Some(d) => eprintln!(
            "aerograsp: replay differs ({} messages compared): first at t = {:.3} s, {} of {} g{} \
             sequence {}: {}",
            c.compared,
            d.t_publish_ns as f64 / 1e9,
            d.topic,
            d.process,
            d.generation,
            d.sequence,
            match d.kind {
                "value" => format!(
                    "{} recorded {} replayed {}",
                    d.field, d.recorded, d.replayed
                ),
                "missing" => "recorded, never published by the replay".into(),
                _ => "published by the replay only".into(),
            }
        ),
    }
}

/// The flight a recording says it was.
struct RecordedRun {
    seed: u64,
    duration_s: f64,
}

fn recorded_run(rec: &RecordingFile) -> Result<RecordedRun> {
    let Some(run) = rec.metadata("aerograsp.run")? else {
        return refuse(format!(
            "{}: no aerograsp.run metadata (not a recording `aerograsp up --record` made)",
            rec.path.display()
        ));
    };
    let get = |k: &str| run.get(k).map(String::as_str).unwrap_or("");
    if get("mode") != Mode::Lockstep.as_str() {
        return refuse(format!(
            "{}: a {} recording; replay needs a lockstep one (its samples' times are the sim \
             clock's ticks, which a replay can feed again exactly)",
            rec.path.display(),
            if get("mode").is_empty() {
                "mode-less"
            } else {
                get("mode")
            }
        ));
    }
    if get("planned_faults").parse::<usize>().unwrap_or(0) > 0 {
        return refuse(format!(
            "{}: the flight had faults planned on the command line (--kill-at/--fault-at), \
             which a replay does not plan again",
            rec.path.display()
        ));
    }
    let seed = get("seed").parse().ok();
    let duration_s = get("duration_s").parse::<f64>().ok();
    let (Some(seed), Some(duration_s)) = (seed, duration_s) else {
        return refuse(format!(
            "{}: aerograsp.run lacks seed or duration_s",
            rec.path.display()
        ));
    };
    if let Some(summary) = rec.attachment("summary.json")? {
        let s: serde_json::Value = serde_json::from_slice(&summary).unwrap_or_default();
        if s["recording"]["complete"] == false {
            return refuse(format!(
                "{}: the recording is incomplete ({} samples missing): a replay of it cannot \
                 be identical",
                rec.path.display(),
                s["recording"]["lost"]
            ));
        }
    }
    Ok(RecordedRun { seed, duration_s })
}

/// A relative path that stays inside the folder it is joined to.
fn stays_inside(name: &str) -> bool {
    let p = Path::new(name);
    !name.is_empty() && p.components().all(|c| matches!(c, Component::Normal(_)))
}

/// Write the recorded ensemble file and the gains files it names into `dir`; its path.
fn extract_ensemble(rec: &RecordingFile, dir: &Path) -> Result<PathBuf> {
    let mut config = None;
    for (name, data) in rec.attachments()? {
        if name == "ensemble.toml" {
            let p = dir.join("ensemble.toml");
            std::fs::write(&p, &data).with_context(|| format!("writing {}", p.display()))?;
            config = Some(p);
        } else if name.ends_with(".toml") && stays_inside(&name) {
            let p = dir.join(&name);
            if let Some(parent) = p.parent() {
                std::fs::create_dir_all(parent)?;
            }
            std::fs::write(&p, &data).with_context(|| format!("writing {}", p.display()))?;
        }
    }
    match config {
        Some(p) => Ok(p),
        None => refuse(format!(
            "{}: no ensemble.toml attachment",
            rec.path.display()
        )),
    }
}

fn load(path: &Path) -> Result<Ensemble> {
    match Ensemble::load(path) {
        Ok(e) => Ok(e),
        Err(e) => refuse(format!("{e}")),
    }
}

fn replay(a: &ReplayArgs) -> Result<Comparison> {
    let file = std::fs::canonicalize(&a.file)
        .map_err(|e| Refused(format!("{}: {e}", a.file.display())))?;
    let rec = match RecordingFile::open(&file) {
        Ok(r) => r,
        Err(e) => return refuse(format!("{e:#}")),
    };
    let run = recorded_run(&rec)?;
    let prefix = a
        .prefix
        .clone()
        .unwrap_or_else(|| format!("replay-{}", std::process::id()));
    if let Err(e) = aerograsp_bus::validate_prefix(&prefix) {
        return refuse(format!("--prefix: {e}"));
    }
    let dir = a
        .dir
        .clone()
        .unwrap_or_else(|| std::env::temp_dir().join("aerograsp-replay").join(&prefix));
    let recorded_dir = dir.join("recorded");
    std::fs::create_dir_all(&recorded_dir)
        .with_context(|| format!("creating {}", recorded_dir.display()))?;
    let recorded_config = extract_ensemble(&rec, &recorded_dir)?;
    let recorded = load(&recorded_config)?;
    let (config, ens) = match &a.config {
        Some(c) => (c.clone(), load(c)?),
        None => (recorded_config, recorded.clone()),
    };
    let names = |e: &Ensemble| {
        e.processes
            .iter()
            .map(|p| p.name.clone())
            .collect::<Vec<_>>()
    };
    if names(&ens) != names(&recorded) {
        return refuse(format!(
            "--config {}: its processes ({}) are not the recorded flight's ({}), in the same \
             order: the recorded samples name their publishers by place in the file",
            config.display(),
            names(&ens).join(", "),
            names(&recorded).join(", ")
        ));
    }
    let under_test: Vec<String> = if a.processes.is_empty() {
        ens.processes
            .iter()
            .filter(|p| p.service != ServiceKind::PlantSim)
            .map(|p| p.name.clone())
            .collect()
    } else {
        a.processes.clone()
    };
    let mut producers = BTreeMap::new();
    for name in &under_test {
        let Some((slot, p)) = ens.process(name) else {
            return refuse(format!(
                "--processes: no process {name:?} in the ensemble ({})",
                names(&ens).join(", ")
            ));
        };
        if p.service == ServiceKind::PlantSim {
            return refuse(format!(
                "--processes: {name:?} is the plant: the recording is its flight, what the \
                 others are fed"
            ));
        }
        producers.insert(slot as u32, name.clone());
    }
    let played_back: BTreeSet<String> = names(&ens)
        .into_iter()
        .filter(|n| !under_test.contains(n))
        .collect();
    let out = a.out.clone().unwrap_or_else(|| dir.join("replay.mcap"));
    // Split once here, so that each playback (a swap's new generation too, which the clock
    // waits for) reads only its own samples and is ready at once.
    let tracks = dir.join("tracks");
    let _ = std::fs::remove_dir_all(&tracks);
    aerograsp_recording::read::write_tracks(&rec, &tracks)?;
    eprintln!(
        "aerograsp: replaying {} ({:.1} s, seed {}): testing {}; played back: {}",
        file.display(),
        run.duration_s,
        run.seed,
        under_test.join(", "),
        played_back.iter().cloned().collect::<Vec<_>>().join(", ")
    );
    let outcome = run_ensemble(RunOptions {
        config: Some(config),
        mode: Some(Mode::Lockstep),
        duration: Some(run.duration_s),
        seed: Some(run.seed),
        prefix: Some(prefix),
        run_dir: Some(dir.join("run")),
        quiet: a.quiet,
        record: Some(out.clone()),
        play_back: Some((tracks, played_back)),
        ..Default::default()
    })?;
    match outcome.code {
        2 => return refuse("the replay's ensemble was refused (above)"),
        0 | crate::ensemble::verdict::EXIT_FLIGHT_LOST => {}
        code => eprintln!(
            "aerograsp: warning: the replay run ended with code {code}; comparing what it recorded"
        ),
    }
    let replayed = RecordingFile::open(&out)
        .with_context(|| format!("the replay's recording {}", out.display()))?;
    let c = compare(&rec, &replayed, &producers)?;
    if c.compared == 0 {
        bail!(
            "nothing to compare: the recording has no messages of {}",
            under_test.join(", ")
        );
    }
    Ok(c)
}
