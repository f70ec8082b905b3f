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
    /// Run the `command`s the recording's ensemble file names for the processes under test
    /// (another executable than the built-in service). Without it such a recording is refused:
    /// a recording from elsewhere would otherwise run whatever it names.
    #[arg(long)]
    pub trust_commands: bool,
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
        Ok((c, run_failed)) => {
            if a.json {
                println!("{}", serde_json::to_string_pretty(&c).unwrap_or_default());
            }
            print_verdict(&c);
            if run_failed {
                eprintln!("aerograsp: the replay's run itself failed (above): exit 1");
            }
            if c.identical && !run_failed {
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
    match get("planned_faults").parse::<usize>() {
        Ok(0) => {}
        Ok(_) => {
            return refuse(format!(
                "{}: the flight had faults planned on the command line (--kill-at/--fault-at), \
                 which a replay does not plan again",
                rec.path.display()
            ))
        }
        Err(_) => {
            return refuse(format!(
                "{}: made by an aerograsp without replay (no planned_faults in aerograsp.run, \
                 no gains files attached)",
                rec.path.display()
            ))
        }
    }
    let seed = get("seed").parse().ok();
    let duration_s = get("duration_s").parse::<f64>().ok();
    let (Some(seed), Some(duration_s)) = (seed, duration_s) else {
        return refuse(format!(
            "{}: aerograsp.run lacks seed or duration_s",
            rec.path.display()
        ));
    };
    // Swaps asked for over the control channel (`aerograsp swap`) are not in the ensemble
    // file: a replay would not make them.
    let transitions = rec.metadata("aerograsp.transitions")?.unwrap_or_default();
    let swaps: serde_json::Value = transitions
        .get("swaps")
        .and_then(|t| serde_json::from_str(t).ok())
        .unwrap_or_default();
    if swaps
        .as_array()
        .into_iter()
        .flatten()
        .any(|w| w["scheduled"] == false)
    {
        return refuse(format!(
            "{}: the flight had a swap asked for while it flew (`aerograsp swap`), which the \
             ensemble file does not hold and a replay would not make",
            rec.path.display()
        ));
    }
    let Some(summary) = rec.attachment("summary.json")? else {
        return refuse(format!(
            "{}: no summary.json attachment: whether the recording is complete is unknown",
            rec.path.display()
        ));
    };
    let s: serde_json::Value = serde_json::from_slice(&summary).unwrap_or_default();
    if s["recording"]["complete"] != true {
        return refuse(format!(
            "{}: the recording is not complete ({} samples missing, or a process left no \
             counters): a replay of it cannot be identical",
            rec.path.display(),
            s["recording"]["lost"]
        ));
    }
    let out_of_order: u64 = s["recording"]["channels"]
        .as_object()
        .into_iter()
        .flatten()
        .map(|(_, c)| c["out_of_order"].as_u64().unwrap_or(0))
        .sum();
    if out_of_order > 0 {
        return refuse(format!(
            "{}: {out_of_order} recorded samples came out of their publisher's order (a \
             forgery on the bus): a playback would republish them as the genuine process's",
            rec.path.display()
        ));
    }
    Ok(RecordedRun { seed, duration_s })
}

/// A relative path that stays inside the folder it is joined to.
fn stays_inside(name: &str) -> bool {
    let p = Path::new(name);
    !name.is_empty() && p.components().all(|c| matches!(c, Component::Normal(_)))
}

/// Write the recorded ensemble file and the gains files it names into `dir` (made afresh);
/// its path.
fn extract_ensemble(rec: &RecordingFile, dir: &Path) -> Result<PathBuf> {
    if dir.exists() {
        std::fs::remove_dir_all(dir).with_context(|| format!("emptying {}", dir.display()))?;
    }
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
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
    let Some(config) = config else {
        return refuse(format!(
            "{}: no ensemble.toml attachment",
            rec.path.display()
        ));
    };
    let text = std::fs::read_to_string(&config)?;
    for name in super::gains_files_of(&text).unwrap_or_default() {
        if !stays_inside(&name) {
            return refuse(format!(
                "{}: its ensemble file names the gains file {name:?}, outside its own folder: \
                 the recorded copy cannot be put in its place (replay with --config)",
                rec.path.display()
            ));
        }
    }
    Ok(config)
}

/// The first thing outside the processes under test in which ensemble text `other` differs
/// from `recorded` (the played-back processes, the plant's clock, the scenario's swaps must be
/// the recorded flight's, or the recorded samples would go out at other ticks).
fn differs_outside(recorded: &str, other: &str, tested: &[String]) -> Result<Option<String>> {
    let strip = |text: &str| -> Result<toml::Table> {
        let mut t: toml::Table = text.parse()?;
        t.remove("variant");
        // Not part of the flight: the replay never starts the ground link.
        t.remove("zenoh");
        if let Some(toml::Value::Table(e)) = t.get_mut("ensemble") {
            e.remove("gains_file");
        }
        if let Some(toml::Value::Array(ps)) = t.get_mut("process") {
            ps.retain(|p| {
                !p.get("name")
                    .and_then(|n| n.as_str())
                    .is_some_and(|n| tested.iter().any(|t| t == n))
            });
        }
        Ok(t)
    };
    let (a, b) = (strip(recorded)?, strip(other)?);
    let keys: std::collections::BTreeSet<&String> = a.keys().chain(b.keys()).collect();
    let found = keys
        .into_iter()
        .find(|k| a.get(*k) != b.get(*k))
        .map(|k| match k.as_str() {
            "process" => "a [[process]] not under test".to_string(),
            other => format!("[{other}]"),
        });
    Ok(found)
}

/// The `command`s (other executables) the processes `tested` would run, as `NAME: CMD`.
fn commands_of(ens: &Ensemble, tested: &[String]) -> Vec<String> {
    let mut out = Vec::new();
    for p in ens.processes.iter().filter(|p| tested.contains(&p.name)) {
        if !p.command.is_empty() {
            out.push(format!("{}: {}", p.name, p.command.join(" ")));
        }
        for v in ens
            .variants
            .iter()
            .filter(|v| Some(&v.role) == p.role.as_ref() && !v.command.is_empty())
        {
            out.push(format!("{} ({}): {}", p.name, v.name, v.command.join(" ")));
        }
    }
    out
}

/// The replay's folder: made with mode 0700, or one an earlier replay made (its marker file);
/// never any other folder, whose files the replay would overwrite.
fn working_dir(dir: &Path) -> Result<()> {
    use std::os::unix::fs::DirBuilderExt;
    let marker = dir.join(".aerograsp-replay");
    if dir.exists() {
        let empty = std::fs::read_dir(dir)
            .with_context(|| format!("reading {}", dir.display()))?
            .next()
            .is_none();
        if !empty && !marker.exists() {
            return refuse(format!(
                "--dir {}: a folder with other files in it (a replay writes recorded/, run/, \
                 tracks/ and replay.mcap there): give an empty or new one",
                dir.display()
            ));
        }
    } else {
        std::fs::DirBuilder::new()
            .recursive(true)
            .mode(0o700)
            .create(dir)
            .with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(&marker, "made by aerograsp replay\n")
        .with_context(|| format!("writing {}", marker.display()))?;
    Ok(())
}

/// Whether `a` and `b` are the same file (either may not exist yet).
fn same_file(a: &Path, b: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    match (std::fs::metadata(a), std::fs::metadata(b)) {
        (Ok(x), Ok(y)) => x.dev() == y.dev() && x.ino() == y.ino(),
        _ => false,
    }
}

fn load(path: &Path) -> Result<Ensemble> {
    match Ensemble::load(path) {
        Ok(e) => Ok(e),
        Err(e) => refuse(format!("{e}")),
    }
}

fn replay(a: &ReplayArgs) -> Result<(Comparison, bool)> {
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
    let out = a.out.clone().unwrap_or_else(|| dir.join("replay.mcap"));
    // The recorder truncates its file: never the recording being replayed.
    if same_file(&out, &file) {
        return refuse(format!(
            "--out {}: that is the recording being replayed",
            out.display()
        ));
    }
    working_dir(&dir)?;
    let recorded_dir = dir.join("recorded");
    if let Some(c) = &a.config {
        if std::fs::canonicalize(c).is_ok_and(|c| c.starts_with(&recorded_dir)) {
            return refuse(format!(
                "--config {}: inside {}, which the replay writes afresh from the recording: \
                 copy it elsewhere first",
                c.display(),
                recorded_dir.display()
            ));
        }
    }
    let recorded_config = extract_ensemble(&rec, &recorded_dir)?;
    let recorded = load(&recorded_config)?;
    let (config, ens) = match &a.config {
        Some(c) => (c.clone(), load(c)?),
        None => (recorded_config.clone(), recorded.clone()),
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
    if a.config.is_some() {
        let text = |p: &Path| {
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))
        };
        if let Some(what) = differs_outside(&text(&recorded_config)?, &text(&config)?, &under_test)?
        {
            return refuse(format!(
                "--config {}: {what} differs from the recorded flight's; only the processes \
                 under test (their [[process]] entries, the variants and gains) may change",
                config.display()
            ));
        }
    } else if !a.trust_commands {
        let commands = commands_of(&ens, &under_test);
        if !commands.is_empty() {
            return refuse(format!(
                "the recording's ensemble file runs other executables for the processes under \
                 test ({}); pass --trust-commands to run them, or --config with a file of \
                 your own",
                commands.join("; ")
            ));
        }
    }
    let played_back: BTreeSet<String> = names(&ens)
        .into_iter()
        .filter(|n| !under_test.contains(n))
        .collect();
    // Split once here, so that each playback (a swap's new generation too, which the clock
    // waits for) reads only its own samples and is ready at once.
    let tracks = dir.join("tracks");
    if tracks.exists() {
        std::fs::remove_dir_all(&tracks)
            .with_context(|| format!("emptying {}", tracks.display()))?;
    }
    aerograsp_recording::read::write_tracks(&rec, &tracks)?;
    if out.exists() {
        std::fs::remove_file(&out)
            .with_context(|| format!("removing the old {}", out.display()))?;
    }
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
        no_ground_link: true,
        ..Default::default()
    })?;
    if outcome.code == 2 {
        return refuse("the replay's ensemble was refused (above)");
    }
    if outcome.summary.is_none() || !out.exists() {
        bail!("the replay could not run (above): nothing to compare");
    }
    let run_failed = !matches!(outcome.code, 0 | crate::ensemble::verdict::EXIT_FLIGHT_LOST);
    let replayed = RecordingFile::open(&out)
        .with_context(|| format!("the replay's recording {}", out.display()))?;
    let c = compare(&rec, &replayed, &producers)?;
    let recorded_total: u64 = c.topics.values().map(|t| t.recorded).sum();
    if recorded_total == 0 {
        bail!(
            "nothing to compare: the recording has no messages of {}",
            under_test.join(", ")
        );
    }
    Ok((c, run_failed))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_the_processes_under_test_may_differ_from_the_recorded_file() {
        let base = "[ensemble]\nname = \"a\"\ngains_file = \"g.toml\"\n\
                    [[process]]\nname = \"plant-sim\"\nrate_hz = 1000.0\n\
                    [[process]]\nname = \"attitude-ctl\"\nvariant = \"hinf\"\n\
                    [[variant]]\nrole = \"attitude\"\nname = \"hinf\"\n";
        let tested = ["attitude-ctl".to_string()];
        assert_eq!(differs_outside(base, base, &tested).unwrap(), None);
        let variant = base.replace("variant = \"hinf\"", "variant = \"s60\"");
        assert_eq!(differs_outside(base, &variant, &tested).unwrap(), None);
        let gains = base.replace("g.toml", "h.toml");
        assert_eq!(differs_outside(base, &gains, &tested).unwrap(), None);
        let plant = base.replace("1000.0", "500.0");
        assert_eq!(
            differs_outside(base, &plant, &tested).unwrap().as_deref(),
            Some("a [[process]] not under test")
        );
        let name = base.replace("name = \"a\"", "name = \"b\"");
        assert_eq!(
            differs_outside(base, &name, &tested).unwrap().as_deref(),
            Some("[ensemble]")
        );
    }

    #[test]
    fn names_from_a_recording_stay_inside_their_folder() {
        assert!(stays_inside("gains/hinf.toml"));
        for bad in [
            "",
            "/etc/passwd",
            "../x.toml",
            "gains/../../x.toml",
            "./x.toml",
        ] {
            assert!(!stays_inside(bad), "{bad}");
        }
    }
}
