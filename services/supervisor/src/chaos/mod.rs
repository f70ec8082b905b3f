//! `aerograsp chaos`: a seeded fault campaign against flying ensembles. [`plan`] draws the
//! faults, [`campaign`] flies the runs and injects them, [`measure`] says what each did, and
//! this file writes `chaos.json` (after every run, so an interrupted campaign keeps what it
//! measured) and the totals.

pub mod campaign;
pub mod measure;
pub mod plan;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use aerograsp_config::{Ensemble, Mode};
use anyhow::Result;
use serde::Serialize;
use serde_json::json;

use campaign::{Leaks, ResourceSample, Setup};
use measure::FaultReport;
use plan::{Episode, Fault, FaultKind, Pacing};

/// p50 and max of some figures (None when there are none).
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct Spread {
    pub n: usize,
    pub p50: f64,
    pub max: f64,
}

impl Spread {
    pub fn of(mut v: Vec<f64>) -> Option<Self> {
        if v.is_empty() {
            return None;
        }
        v.sort_by(f64::total_cmp);
        Some(Self {
            n: v.len(),
            p50: v[(v.len() - 1) / 2],
            max: v[v.len() - 1],
        })
    }
}

/// The figures of one kind of fault (kind and target).
#[derive(Debug, Clone, Serialize)]
pub struct KindFigures {
    pub injected: usize,
    pub survived: usize,
    pub detected_ms: Option<Spread>,
    pub recovered_ms: Option<Spread>,
    pub max_position_deviation_m: Option<f64>,
    pub outcomes: BTreeMap<&'static str, usize>,
}

/// The totals of `chaos.json`.
#[derive(Debug, Clone, Serialize)]
pub struct Totals {
    pub injected: usize,
    pub survived: usize,
    pub lost_control: usize,
    /// Every outcome and how often.
    pub outcomes: BTreeMap<&'static str, usize>,
    pub leaks: Leaks,
}

pub fn totals(faults: &[FaultReport], leaks: Leaks) -> Totals {
    // A fault of a run that could not fly counts as injected and not survived.
    let injected: Vec<&FaultReport> = faults
        .iter()
        .filter(|f| f.outcome != "not_injected")
        .collect();
    let mut outcomes = BTreeMap::new();
    for f in faults {
        *outcomes.entry(f.outcome).or_insert(0) += 1;
    }
    Totals {
        injected: injected.len(),
        survived: injected.iter().filter(|f| f.survived()).count(),
        lost_control: injected
            .iter()
            .filter(|f| f.outcome == "lost_control")
            .count(),
        outcomes,
        leaks,
    }
}

/// Figures per `KIND TARGET` (e.g. `kill9 attitude-ctl`).
pub fn by_kind(faults: &[FaultReport]) -> BTreeMap<String, KindFigures> {
    let mut groups: BTreeMap<String, Vec<&FaultReport>> = BTreeMap::new();
    for f in faults {
        groups
            .entry(format!("{} {}", f.kind, f.target))
            .or_default()
            .push(f);
    }
    groups
        .into_iter()
        .map(|(k, v)| {
            let done: Vec<&&FaultReport> =
                v.iter().filter(|f| f.outcome != "not_injected").collect();
            let mut outcomes = BTreeMap::new();
            for f in &v {
                *outcomes.entry(f.outcome).or_insert(0) += 1;
            }
            let figures = KindFigures {
                injected: done.len(),
                survived: done.iter().filter(|f| f.survived()).count(),
                detected_ms: Spread::of(done.iter().filter_map(|f| f.detected_ms).collect()),
                recovered_ms: Spread::of(done.iter().filter_map(|f| f.recovered_ms).collect()),
                max_position_deviation_m: done
                    .iter()
                    .filter_map(|f| f.max_position_deviation_m)
                    .reduce(f64::max),
                outcomes,
            };
            (k, figures)
        })
        .collect()
}

/// Everything a campaign is asked for.
pub struct ChaosOptions {
    pub config: Option<PathBuf>,
    pub faults: usize,
    pub seed: u64,
    pub mode: Mode,
    pub out: PathBuf,
    pub pacing: Pacing,
    pub hang_ms: f64,
    pub rogue_seconds: f64,
    pub rogue_rate_hz: f64,
    pub prefix: String,
    pub soak_minutes: Option<f64>,
    /// Only these kinds (`kill9`, ...) and targets, when not empty.
    pub kinds: Vec<String>,
    pub targets: Vec<String>,
}

/// The (kind, target) pairs the campaign draws from: the mode's candidates, filtered.
pub fn drawable(o: &ChaosOptions, ens: &Ensemble) -> Vec<(FaultKind, String)> {
    plan::candidates(ens, o.mode)
        .into_iter()
        .filter(|(k, _)| o.kinds.is_empty() || o.kinds.iter().any(|x| x == k.name()))
        .filter(|(_, t)| o.targets.is_empty() || o.targets.iter().any(|x| x == t))
        .collect()
}

/// The soak's plan: one long real-time run, a fault or a swap every `spacing_s`, never one
/// that ends the run.
fn soak_plan(
    ens: &Ensemble,
    drawable: Vec<(FaultKind, String)>,
    minutes: f64,
    seed: u64,
    pacing: Pacing,
) -> Episode {
    let duration_s = minutes * 60.0 + pacing.first_at_s;
    let candidates: Vec<(FaultKind, String)> = drawable
        .into_iter()
        .filter(|(k, t)| {
            !Fault {
                kind: *k,
                target: t.clone(),
                at_s: 0.0,
            }
            .ends_run(ens)
        })
        .collect();
    let n = ((duration_s - pacing.first_at_s - pacing.spacing_s) / pacing.spacing_s)
        .floor()
        .max(1.0) as usize;
    let unpaced = Pacing {
        per_run: usize::MAX,
        ..pacing
    };
    let mut faults: Vec<Fault> = plan::plan(ens, &candidates, n, seed, unpaced)
        .into_iter()
        .flat_map(|e| e.faults)
        .collect();
    // Every 5th slot a swap, each role back and forth between its first two variants.
    let mut swaps = Vec::new();
    for row in aerograsp_config::SWAPPABLE_ROLES {
        let role = row.role;
        let variants: Vec<&str> = ens
            .variants
            .iter()
            .filter(|v| v.role == role)
            .map(|v| v.name.as_str())
            .take(2)
            .collect();
        if let [a, b] = variants[..] {
            swaps.push(format!("{role}:{b}"));
            swaps.push(format!("{role}:{a}"));
        }
    }
    if !swaps.is_empty() {
        let mut k = 0;
        for (j, f) in faults.iter_mut().enumerate() {
            if j % 5 == 4 {
                *f = Fault {
                    kind: FaultKind::Swap,
                    target: swaps[k % swaps.len()].clone(),
                    at_s: f.at_s,
                };
                k += 1;
            }
        }
    }
    Episode { faults, duration_s }
}

fn describe(f: &FaultReport) -> String {
    let ms = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{v:.1} ms"));
    format!(
        "{:>7} {:<26} at {:>6.2} s: detected {:>9}, recovered {:>9}, max {:>8}, {:>4} missed: {}",
        f.kind,
        f.target,
        f.at_s,
        ms(f.detected_ms),
        ms(f.recovered_ms),
        f.max_position_deviation_m
            .map_or("-".to_string(), |d| format!("{:.1} mm", d * 1e3)),
        f.missed_actuator_cycles
            .map_or("?".to_string(), |m| m.to_string()),
        f.outcome
    )
}

/// Run the campaign; the exit code (0: every injected fault survived and nothing leaked).
pub fn run(o: ChaosOptions, ens: &Ensemble, config: PathBuf, stop: &AtomicBool) -> Result<i32> {
    let t0 = Instant::now();
    let exe = std::env::current_exe()?;
    let setup = Setup {
        exe,
        config,
        ens,
        mode: o.mode,
        seed: o.seed,
        prefix: o.prefix.clone(),
        out: o.out.clone(),
        hang_ms: o.hang_ms,
        rogue_seconds: o.rogue_seconds,
        rogue_rate_hz: o.rogue_rate_hz,
        stop,
    };
    let c = drawable(&o, ens);
    let episodes = match o.soak_minutes {
        Some(m) => vec![soak_plan(ens, c, m, o.seed, o.pacing)],
        None => plan::plan(ens, &c, o.faults, o.seed, o.pacing),
    };
    let total: usize = episodes.iter().map(|e| e.faults.len()).sum();
    let flight_s: f64 = episodes.iter().map(|e| e.duration_s).sum();
    eprintln!(
        "aerograsp chaos: {total} faults in {} run(s), {:.0} s of flight ({}), seed {}, results in {}",
        episodes.len(),
        flight_s,
        match o.mode {
            Mode::Realtime => "real time",
            Mode::Lockstep => "lockstep sim time",
        },
        o.seed,
        o.out.display()
    );
    let mut reports: Vec<FaultReport> = Vec::new();
    let mut leaks = Leaks::default();
    let mut runs = Vec::new();
    let mut samples: Vec<ResourceSample> = Vec::new();
    let mut failed_runs = 0usize;
    let mut interrupted = false;
    for (k, ep) in episodes.iter().enumerate() {
        if stop.load(std::sync::atomic::Ordering::SeqCst) {
            eprintln!("aerograsp chaos: interrupted; the runs so far are in chaos.json");
            interrupted = true;
            break;
        }
        eprintln!(
            "run {}/{}: {} fault(s), {:.0} s",
            k + 1,
            episodes.len(),
            ep.faults.len(),
            ep.duration_s
        );
        let r = match campaign::run_episode(&setup, k, ep, o.soak_minutes) {
            Ok(r) => r,
            Err(e) => {
                // Its faults are reported, not dropped: a campaign whose runs cannot fly
                // proves nothing, and says so in its totals and exit code.
                eprintln!("  run {k} failed: {e:#}");
                runs.push(json!({"run": k, "error": format!("{e:#}")}));
                failed_runs += 1;
                reports.extend(ep.faults.iter().map(|f| {
                    FaultReport::unmeasured(f, f.at_s, k, "run_failed", Some(format!("{e:#}")))
                }));
                write_report(&o, &reports, leaks, &runs, &samples, t0)?;
                continue;
            }
        };
        let measured = measure::measure(
            &r.injections,
            &r.record,
            k,
            |n| ens.process(n).is_some_and(|(_, p)| p.standby),
            |f| f.ends_run(ens),
        );
        for m in &measured {
            eprintln!("  {}", describe(m));
        }
        if !r.leaks.is_clean() {
            eprintln!("  LEAK after run {k}: {:?}", r.leaks);
        }
        leaks.add(r.leaks);
        runs.push(json!({
            "run": k,
            "dir": r.dir,
            "exit_code": r.record.exit_code,
            "sim_seconds": r.record.end_s,
            "leaks": r.leaks,
        }));
        samples.extend(r.samples);
        reports.extend(measured);
        write_report(&o, &reports, leaks, &runs, &samples, t0)?;
    }
    let t = totals(&reports, leaks);
    write_report(&o, &reports, leaks, &runs, &samples, t0)?;
    eprintln!(
        "aerograsp chaos: injected {}, survived {}, lost control {}, outcomes {:?}, leaks {:?}; {}",
        t.injected,
        t.survived,
        t.lost_control,
        t.outcomes,
        t.leaks,
        o.out.join("chaos.json").display()
    );
    if let (Some(a), Some(b)) = (samples.first(), samples.last()) {
        eprintln!(
            "soak: RSS {} → {} kB, fds {} → {}, /dev/shm iceoryx2 files {} → {}, processes {} → {}",
            a.rss_kb, b.rss_kb, a.fds, b.fds, a.shm_files, b.shm_files, a.processes, b.processes
        );
    }
    // Exit 0 only for a campaign that flew every run, injected something, and lost nothing.
    let passed = t.survived == t.injected
        && t.injected > 0
        && t.leaks.is_clean()
        && failed_runs == 0
        && !interrupted
        && !stop.load(std::sync::atomic::Ordering::SeqCst);
    Ok(if passed { 0 } else { 1 })
}

fn write_report(
    o: &ChaosOptions,
    faults: &[FaultReport],
    leaks: Leaks,
    runs: &[serde_json::Value],
    samples: &[ResourceSample],
    t0: Instant,
) -> Result<()> {
    let mut doc = json!({
        "mode": match o.mode { Mode::Realtime => "realtime", Mode::Lockstep => "lockstep" },
        "seed": o.seed,
        "config": o.config.as_ref().map(|p| p.display().to_string()).unwrap_or_else(|| "(embedded default)".into()),
        "faults_asked": if o.soak_minutes.is_some() { faults.len() } else { o.faults },
        "hang_ms": o.hang_ms,
        "spacing_s": o.pacing.spacing_s,
        "survive_within_m": measure::SURVIVE_M,
        "wall_seconds": t0.elapsed().as_secs_f64(),
        "faults": faults,
        "totals": totals(faults, leaks),
        "by_kind": by_kind(faults),
        "runs": runs,
    });
    if let Some(m) = o.soak_minutes {
        doc["soak"] = json!({
            "minutes": m,
            "samples": samples,
            "start": samples.first(),
            "end": samples.last(),
        });
    }
    let path = o.out.join("chaos.json");
    let tmp = o.out.join("chaos.json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(&doc)?)?;
    std::fs::rename(&tmp, &path)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn spreads_take_the_lower_median() {
        assert_eq!(Spread::of(vec![]), None);
        let s = Spread::of(vec![3.0, 1.0, 2.0, 10.0]).unwrap();
        assert_eq!((s.n, s.p50, s.max), (4, 2.0, 10.0));
    }

    #[test]
    fn a_soak_never_ends_its_run_and_swaps_every_fifth_slot() {
        let ens = crate::ensemble::testing::default_ensemble();
        let p = Pacing {
            first_at_s: 8.0,
            spacing_s: 3.0,
            per_run: 10,
        };
        let e = soak_plan(&ens, plan::candidates(&ens, Mode::Realtime), 2.0, 1, p);
        assert!(e.faults.iter().all(|f| !f.ends_run(&ens)));
        assert!(e
            .faults
            .iter()
            .skip(4)
            .step_by(5)
            .all(|f| f.kind == FaultKind::Swap));
        assert!(e.faults.last().unwrap().at_s < e.duration_s - 3.0 + 1e-9);
        assert_eq!(e.duration_s, 128.0);
    }
}
