//! `aerograsp chaos`: inject seeded faults into flying ensembles and write what each did to
//! `OUT/chaos.json` (the campaign itself is in [`crate::chaos`]).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use aerograsp_config::Mode;
use anyhow::{Context, Result};
use clap::Args;

use super::ModeArg;
use crate::chaos::{self, plan::Pacing, ChaosOptions};
use crate::ensemble::run::load_config;

#[derive(Args, Debug)]
#[command(
    after_help = "Exit codes: 0 every injected fault survived (the vehicle within 5 cm of its hover \
point, or a run-ending fault — the plant's death, the supervisor's SIGTERM — ended its run cleanly) \
and nothing leaked, 1 otherwise, 2 the arguments or the ensemble file were refused.\n\n\
Faults: kill9 (SIGKILL), hang (SIGSTOP, SIGCONT --hang-ms later), sigterm, of every process \
(in control and standby) and, in real time, of the supervisor (a new one adopts the run); rogue \
attacks on the bus (impostor, nan, future, replay, stop, table, heartbeat, flood)."
)]
pub struct ChaosArgs {
    /// Ensemble file (TOML). Default: the embedded default ensemble.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// How many faults to inject.
    #[arg(long, default_value_t = 20)]
    pub faults: usize,
    /// Seed of the fault plan (and, plus the run's index, of each run's noise and wind).
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// realtime: faults sent from here by the wall clock; lockstep: by the supervisor at
    /// their sim tick (deterministic; no supervisor or rogue faults).
    #[arg(long, value_enum, default_value = "realtime")]
    pub mode: ModeArg,
    /// Directory for chaos.json and each run's files.
    #[arg(long, default_value = "chaos")]
    pub out: PathBuf,
    /// Mission time of each run's first fault, s (after take-off).
    #[arg(long, default_value_t = 8.0)]
    pub first_at_s: f64,
    /// Seconds between two faults of a run (each is measured until the next).
    #[arg(long, default_value_t = 3.0)]
    pub spacing_s: f64,
    /// Faults per run at most. Default 10 in real time, 8 in lockstep (at most 8 there: the
    /// table carries 8 clock holds, one per planned fault).
    #[arg(long)]
    pub per_run: Option<usize>,
    /// How long a hang lasts, ms. Default: 300 in real time; 2500 in lockstep (beyond the
    /// 2 s stall rule, which a shorter hang never meets: the sim clock just waits).
    #[arg(long)]
    pub hang_ms: Option<f64>,
    /// How long each rogue attack lasts, s.
    #[arg(long, default_value_t = 0.5)]
    pub rogue_seconds: f64,
    /// Forged samples (or requests) per second of a rogue attack.
    #[arg(long, default_value_t = 500.0)]
    pub rogue_rate_hz: f64,
    /// iceoryx2 name prefix of the runs (each adds `-N`). Default: chaos-PID.
    #[arg(long)]
    pub prefix: Option<String>,
    /// Draw only faults of this kind (kill9, hang, sigterm, rogue). Repeatable.
    #[arg(long = "kind", value_name = "KIND")]
    pub kinds: Vec<String>,
    /// Draw only faults aimed at this target (a process name, NAME/standby, supervisor, or a
    /// rogue attack). Repeatable.
    #[arg(long = "target", value_name = "TARGET")]
    pub targets: Vec<String>,
    /// Soak: one real-time run of MINUTES with a fault or a swap every --spacing-s (none that
    /// ends the run), sampling RSS, fds and /dev/shm of the ensemble each minute.
    #[arg(long, value_name = "MINUTES")]
    pub soak: Option<f64>,
}

pub fn run(a: ChaosArgs) -> i32 {
    match chaos_main(a) {
        Ok(code) => code,
        Err(e) => {
            eprintln!("error: {e:#}");
            1
        }
    }
}

fn refuse(msg: String) -> Result<i32> {
    eprintln!("error: {msg}");
    Ok(2)
}

fn chaos_main(a: ChaosArgs) -> Result<i32> {
    let mode: Mode = a.mode.into();
    if a.soak.is_some() && mode != Mode::Realtime {
        return refuse("--soak runs in real time (--mode realtime)".into());
    }
    if let Some(m) = a.soak {
        if !(m.is_finite() && m > 0.0 && m <= 24.0 * 60.0) {
            return refuse(format!("--soak {m}: minutes in (0, 1440]"));
        }
    }
    if a.faults == 0 && a.soak.is_none() {
        return refuse("--faults must be at least 1".into());
    }
    if a.faults > 10_000 {
        return refuse(format!("--faults {}: at most 10000", a.faults));
    }
    if !(a.first_at_s.is_finite() && (0.0..=3600.0).contains(&a.first_at_s)) {
        return refuse("--first-at-s must be in [0, 3600]".into());
    }
    if !(a.spacing_s.is_finite() && (0.5..=600.0).contains(&a.spacing_s)) {
        return refuse("--spacing-s must be in [0.5, 600]".into());
    }
    let per_run = a.per_run.unwrap_or(match mode {
        Mode::Realtime => 10,
        Mode::Lockstep => aerograsp_protocol::MAX_HOLDS,
    });
    if per_run == 0 || (mode == Mode::Lockstep && per_run > aerograsp_protocol::MAX_HOLDS) {
        return refuse(format!(
            "--per-run {}: at least 1{}",
            per_run,
            if mode == Mode::Lockstep {
                format!(", at most {} in lockstep", aerograsp_protocol::MAX_HOLDS)
            } else {
                String::new()
            }
        ));
    }
    let hang_ms = a.hang_ms.unwrap_or(match mode {
        Mode::Realtime => 300.0,
        Mode::Lockstep => 2500.0,
    });
    if !(hang_ms.is_finite() && hang_ms > 0.0 && hang_ms <= 60_000.0) {
        return refuse("--hang-ms must be in (0, 60000]".into());
    }
    if !(a.rogue_seconds.is_finite() && a.rogue_seconds > 0.0 && a.rogue_seconds < a.spacing_s) {
        return refuse("--rogue-seconds must be positive and shorter than --spacing-s".into());
    }
    if !(a.rogue_rate_hz.is_finite() && a.rogue_rate_hz > 0.0 && a.rogue_rate_hz <= 100_000.0) {
        return refuse("--rogue-rate-hz must be in (0, 100000]".into());
    }
    let prefix = a
        .prefix
        .clone()
        .unwrap_or_else(|| format!("chaos-{}", std::process::id()));
    // Each run adds `-N`: the longest name must still be valid.
    if let Err(e) = aerograsp_bus::validate_prefix(&format!("{prefix}-{}", a.faults.max(1))) {
        return refuse(format!("--prefix {prefix:?}: {e:#} (with the run's -N)"));
    }
    for k in &a.kinds {
        if !["kill9", "hang", "sigterm", "rogue"].contains(&k.as_str()) {
            return refuse(format!("--kind {k:?}: one of kill9, hang, sigterm, rogue"));
        }
    }
    let (ens, _, _) = match load_config(a.config.as_deref()) {
        Ok(x) => x,
        Err(e) => return refuse(e),
    };
    if let Err(e) = crate::ensemble::paths::probe_dir("--out", &a.out) {
        return refuse(e);
    }
    let config = campaign_config(a.config.as_deref(), &a.out)?;
    let stop = Arc::new(AtomicBool::new(false));
    {
        let stop = stop.clone();
        ctrlc::set_handler(move || stop.store(true, Ordering::SeqCst))
            .context("installing the SIGINT handler")?;
    }
    let opts = ChaosOptions {
        config: a.config.clone(),
        faults: a.faults,
        seed: a.seed,
        mode,
        out: a.out.clone(),
        pacing: Pacing {
            first_at_s: a.first_at_s,
            spacing_s: a.spacing_s,
            per_run,
        },
        hang_ms,
        rogue_seconds: a.rogue_seconds,
        rogue_rate_hz: a.rogue_rate_hz,
        prefix,
        soak_minutes: a.soak,
        kinds: a.kinds.clone(),
        targets: a.targets.clone(),
    };
    let all = chaos::plan::candidates(&ens, mode);
    if let Some(t) = a.targets.iter().find(|t| !all.iter().any(|(_, c)| c == *t)) {
        let mut names: Vec<&str> = all.iter().map(|(_, c)| c.as_str()).collect();
        names.sort();
        names.dedup();
        return refuse(format!(
            "--target {t:?}: not a target here (one of {})",
            names.join(", ")
        ));
    }
    let drawable = chaos::drawable(&opts, &ens);
    if drawable.is_empty() {
        return refuse(format!(
            "--kind {:?} --target {:?}: no fault of the {} campaign matches",
            a.kinds,
            a.targets,
            if mode == Mode::Realtime {
                "real-time"
            } else {
                "lockstep"
            }
        ));
    }
    chaos::run(opts, &ens, config, &stop)
}

/// The ensemble file every run flies: the given one (or the embedded default) with the
/// plant's ground-truth trace on, beside its gains files, in OUT.
fn campaign_config(config: Option<&Path>, out: &Path) -> Result<PathBuf> {
    let (text, dir) = match config {
        Some(p) => (
            std::fs::read_to_string(p).with_context(|| format!("reading {}", p.display()))?,
            p.parent().map(Path::to_path_buf),
        ),
        None => (aerograsp_config::DEFAULT_ENSEMBLE.to_string(), None),
    };
    let mut doc: toml_edit::DocumentMut = text.parse().context("parsing the ensemble file")?;
    doc["scenario"]["record_trace"] = toml_edit::value(true);
    super::write_ensemble_copy(&doc.to_string(), dir.as_deref(), out)
}
