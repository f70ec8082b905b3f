//! `aerograsp experiment wind-grasp-rate`: the paper's claim as a rate. Two sweeps of the
//! wind-grasp experiment over seeds 1..=N, one per grasp policy (opportunistic, scheduled),
//! each flying AF off and on, with MODEL.md §8's imperfect vehicle (`--imperfect`) and the fan's
//! phase drawn from each seed (a trial meets the gust cycle wherever it is); then `rate.json`
//! (one entry per arm × policy), the table and `rate.png`.
//!
//! Layout of DIR: `opportunistic/` and `scheduled/` (each a sweep's directory: sweep.json,
//! sweep.csv, runs/), `rate.json`, `rate.png`.

use std::path::PathBuf;

use aerograsp_config::Ensemble;
use aerograsp_experiment::rate::{rate_entries, rate_table, RateEntry};
use aerograsp_experiment::Trace;
use anyhow::{Context, Result};
use serde_json::{json, Value};

use super::experiment::{AfChoice, ExperimentArgs, ExperimentName, IMPERFECTIONS};
use super::sweep::{Seeds, SweepArgs};

/// The policies compared, in table order.
pub const POLICIES: [&str; 2] = ["opportunistic", "scheduled"];

/// The edits every flight of the rate gets besides `--imperfect`: its policy and a seeded fan
/// phase.
fn policy_sets(policy: &str) -> Vec<(String, String)> {
    vec![
        ("arm_ctl.grasp_policy".into(), policy.into()),
        ("wind.fan.seeded_start_phase".into(), "true".into()),
    ]
}

pub fn rate(a: &ExperimentArgs) -> Result<i32> {
    if a.seeds == 0 {
        eprintln!("error: --seeds must be at least 1");
        return Ok(2);
    }
    if a.af != AfChoice::Both {
        eprintln!("error: wind-grasp-rate always flies both arms; drop --af");
        return Ok(2);
    }
    if a.record.is_some() {
        eprintln!(
            "error: wind-grasp-rate does not record (hundreds of flights); record one with \
             `experiment wind-grasp --imperfect --seed N --record FILE`"
        );
        return Ok(2);
    }
    let out = a.out.clone().unwrap_or_else(|| PathBuf::from("rate"));
    if let Err(e) = crate::ensemble::paths::probe_dir("--out", &out) {
        eprintln!("error: {e}");
        return Ok(2);
    }
    std::fs::create_dir_all(&out)?;
    let seeds: Vec<u64> = (1..=a.seeds).collect();
    let mut entries: Vec<RateEntry> = Vec::new();
    let mut worst = 0;
    for policy in POLICIES {
        eprintln!(
            "aerograsp experiment wind-grasp-rate: {policy} policy, {} seeds x AF off/on, {} s each",
            seeds.len(),
            a.duration
        );
        let mut set = policy_sets(policy);
        set.extend(a.set.iter().cloned());
        let dir = out.join(policy);
        let code = super::sweep::sweep(SweepArgs {
            experiment: Some(ExperimentName::WindGrasp),
            seeds: Some(Seeds(seeds.clone())),
            af: AfChoice::Both,
            duration: a.duration,
            latency_ms: Some(a.latency_ms),
            config: a.config.clone(),
            set,
            imperfect: true,
            without_q: a.without_q,
            jobs: a.jobs,
            out: dir.clone(),
            emit_jobs: None,
            collect: None,
            quiet: a.quiet,
        })?;
        if code == 2 {
            // Refused before anything flew (a typo in --set, an unusable --out).
            return Ok(2);
        }
        if super::sweep::interrupted_flag().load(std::sync::atomic::Ordering::SeqCst) {
            eprintln!(
                "aerograsp experiment wind-grasp-rate: interrupted in the {policy} sweep; no rate.json (what flew is in {})",
                dir.display()
            );
            return Ok(1);
        }
        // A failed run (1) outranks a lost flight (3), as in sweep itself.
        worst = match (worst, code) {
            (1, _) | (_, 1) => 1,
            (3, _) | (_, 3) => 3,
            _ => 0,
        };
        let path = dir.join("sweep.json");
        let sweep: Value = serde_json::from_str(
            &std::fs::read_to_string(&path)
                .with_context(|| format!("reading {}", path.display()))?,
        )
        .with_context(|| format!("parsing {}", path.display()))?;
        let runs = sweep["runs"].as_array().cloned().unwrap_or_default();
        let not_completed = sweep["failed_runs"].as_u64().unwrap_or(0) as usize;
        entries.extend(rate_entries(policy, &runs, not_completed));
    }
    let rate = json!({
        "experiment": "wind-grasp-rate",
        "seeds": seeds.len(),
        "duration_s": a.duration,
        "latency_ms": a.latency_ms,
        "imperfections": IMPERFECTIONS.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>(),
        "seeded_fan_phase": true,
        "low_pass_q": !a.without_q,
        "set": a.set.iter().map(|(k, v)| format!("{k}={v}")).collect::<Vec<_>>(),
        "window": "each run's grasp start to its catch (or the end of the flight): success, Ω fraction and position figures over the same stretch",
        "entries": entries,
    });
    std::fs::write(
        out.join("rate.json"),
        serde_json::to_string_pretty(&rate)? + "\n",
    )?;
    println!(
        "Grasp success per arm and policy: {} seeds, {} s per flight, imperfect vehicle, seeded fan phase{}",
        seeds.len(),
        a.duration,
        if a.without_q { ", without Q(s)" } else { "" }
    );
    print!("{}", rate_table(&entries));
    let title = format!(
        "Grasp success rate, {} seeds per bar (95 % Wilson intervals)",
        seeds.len()
    );
    aerograsp_experiment::plot_rate(&out, &entries, &title).map_err(|e| anyhow::anyhow!("{e}"))?;
    // Figure 11's analogue for the first seed's scheduled trial, both arms.
    let seed_dir = out
        .join("scheduled/runs")
        .join(format!("seed-{}", seeds[0]));
    let picture = (|| -> Result<PathBuf> {
        let traces =
            ["af-off", "af-on"].map(|arm| Trace::load(seed_dir.join(arm).join("trace.jsonl")));
        let traces: Vec<Trace> = traces
            .into_iter()
            .collect::<std::result::Result<_, _>>()
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let ens = Ensemble::load(&seed_dir.join("af-on").join("ensemble.toml"))
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let refs: Vec<&Trace> = traces.iter().collect();
        super::experiment::draw_grasp_moment(&out, &refs, &ens)
    })();
    match picture {
        Ok(_) => eprintln!(
            "aerograsp experiment wind-grasp-rate: wrote rate.json, rate.png and fig11_grasp_moment.png (seed {}, scheduled) in {}",
            seeds[0],
            out.display()
        ),
        // The rate stands without the picture (a seed that did not fly leaves no trace).
        Err(e) => eprintln!(
            "aerograsp experiment wind-grasp-rate: wrote rate.json and rate.png in {}; no fig11_grasp_moment.png: {e:#}",
            out.display()
        ),
    }
    Ok(worst)
}
