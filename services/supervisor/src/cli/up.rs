//! `aerograsp up`: start an ensemble, wait until every process is ready, monitor deadlines and
//! deaths, and stop everything cleanly on Ctrl-C or at the end of `--duration`.

use std::path::PathBuf;

use clap::Args;

use super::{ModeArg, EXIT_CODES};
use crate::ensemble::adopt::{adopt, AdoptOptions};
use crate::ensemble::recovery::FaultSpec;
use crate::ensemble::run::{run as run_ensemble, RunOptions};

#[derive(Args, Debug, Default)]
#[command(after_help = EXIT_CODES)]
pub struct UpArgs {
    /// Ensemble file (TOML). Default: the embedded default ensemble (deploy/default.toml).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Clock: realtime (CLOCK_MONOTONIC) or lockstep (sim clock, deterministic, fast).
    /// Default: the file's.
    #[arg(long, value_enum)]
    pub mode: Option<ModeArg>,
    /// Seconds to run (sim seconds in lockstep). Default: the file's; 0 = until Ctrl-C.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Seed of every random source (sensor noise, wind).
    #[arg(long)]
    pub seed: Option<u64>,
    /// Write the run's summary (JSON) here.
    #[arg(long)]
    pub summary: Option<PathBuf>,
    /// iceoryx2 name prefix of this ensemble (default: the ensemble's name). Two ensembles with
    /// different prefixes never meet.
    #[arg(long, visible_alias = "ensemble")]
    pub prefix: Option<String>,
    /// Directory for the run's files (stats, evaluation). Default: $TMPDIR/aerograsp/PREFIX.
    #[arg(long)]
    pub run_dir: Option<PathBuf>,
    /// No live status line.
    #[arg(long)]
    pub quiet: bool,
    /// Fault injection for fail-over tests: `SECONDS:PROCESS` sends SIGKILL to the process in
    /// control of that `[[process]]` at that mission time (sim time in lockstep, where the
    /// clock waits at that tick until the fault is handled). Repeatable.
    #[arg(long = "kill-at", value_parser = parse_kill_at, hide = true)]
    pub kill_at: Vec<FaultSpec>,
    /// Fault injection (what `aerograsp chaos` uses in lockstep): `SECONDS:ACTION:PROCESS`,
    /// ACTION `kill` (SIGKILL), `term` (SIGTERM) or `hang-MS` (SIGSTOP, SIGCONT MS ms of wall
    /// time later if it still lives); `PROCESS/standby` aims at its standby. Repeatable.
    #[arg(long = "fault-at", value_parser = FaultSpec::parse, hide = true)]
    pub fault_at: Vec<FaultSpec>,
    /// Let SIGHUP stop the run like Ctrl-C. Default: SIGHUP is ignored, so a closed terminal,
    /// a dropped ssh session or `nohup` never ends a flight.
    #[arg(long)]
    pub stop_on_hup: bool,
    /// Print where each process would run (CPUs, scheduling class, priority, and why) for the
    /// file, --mode and this machine, and start nothing.
    #[arg(long)]
    pub print_placement: bool,
    /// Record every topic into this MCAP file (Foxglove, PlotJuggler, the Python `mcap`
    /// reader): one channel per topic, JSON with its schema, the ensemble file, summary and
    /// journal attached. Complete in lockstep; in real time losses are counted (summary:
    /// `recording`).
    #[arg(long, value_name = "FILE")]
    pub record: Option<PathBuf>,
    /// Attach to the running real-time ensemble with this prefix whose supervisor died: its
    /// processes kept flying; this supervisor carries on watching, swapping, failing over and
    /// restarting them (state from RUN_DIR/journal.jsonl). With --duration, stops it cleanly
    /// that many seconds later; without, at the end of the run's own duration.
    #[arg(long, value_name = "PREFIX", conflicts_with_all = ["config", "mode", "seed", "prefix", "kill_at", "fault_at", "record"])]
    pub adopt: Option<String>,
}

fn parse_kill_at(s: &str) -> Result<FaultSpec, String> {
    let (t, name) = s
        .split_once(':')
        .ok_or_else(|| format!("{s:?}: expected SECONDS:PROCESS"))?;
    let t: f64 = t
        .parse()
        .map_err(|_| format!("{t:?}: not a number of seconds"))?;
    if !(t.is_finite() && t >= 0.0) || name.is_empty() {
        return Err(format!("{s:?}: expected SECONDS:PROCESS with SECONDS >= 0"));
    }
    Ok(FaultSpec::kill(t, name))
}

pub fn run(a: UpArgs) -> i32 {
    if let Some(prefix) = a.adopt {
        let opts = AdoptOptions {
            prefix,
            run_dir: a.run_dir,
            duration: a.duration,
            summary: a.summary,
            quiet: a.quiet,
        };
        return match adopt(opts) {
            Ok(o) => o.code,
            Err(e) => {
                eprintln!("error: {e:#}");
                1
            }
        };
    }
    let opts = RunOptions {
        config: a.config,
        mode: a.mode.map(Into::into),
        duration: a.duration,
        seed: a.seed,
        summary: a.summary,
        prefix: a.prefix,
        run_dir: a.run_dir,
        quiet: a.quiet,
        kill_at: a.kill_at.into_iter().chain(a.fault_at).collect(),
        stop_on_hup: a.stop_on_hup,
        print_placement: a.print_placement,
        record: a.record,
        play_back: None,
        ..Default::default()
    };
    match run_ensemble(opts) {
        Ok(o) => o.code,
        Err(e) => {
            eprintln!("error: {e:#}");
            1
        }
    }
}
