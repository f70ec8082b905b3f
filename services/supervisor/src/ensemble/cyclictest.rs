//! cyclictest beside a profiled ensemble (`aerograsp profile`): the machine's own wake-up
//! latency, measured by a tool we did not write, at the attitude loop's rate and CPU, once at
//! the attitude loop's own scheduling and once at the top FIFO priority. Our probe shares its
//! priority and CPU with the services and waits behind them; cyclictest at the top priority
//! does not, so it is the honest floor to compare the attitude wake-up against.

use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use aerograsp_config::{Ensemble, PlacementPlan, Sched, ServiceKind};
use serde::Serialize;

use super::probes::Beside;

/// The highest SCHED_FIFO priority (`sched_get_priority_max(SCHED_FIFO)` on Linux).
const TOP_PRIORITY: i32 = 99;
/// The histogram's range (µs): a wake-up later than this is counted as an overflow.
const HISTOGRAM_US: u32 = 20_000;

/// The two runs, by their report keys.
pub const RUNS: [&str; 2] = ["top", "at_attitude_priority"];

/// Where cyclictest run `key` writes its histogram.
pub fn histogram_path(run_dir: &Path, key: &str) -> PathBuf {
    run_dir.join(format!("cyclictest-{key}.hist"))
}

/// What each run was started with (beside its histogram: the report shows it).
pub fn settings_path(run_dir: &Path, key: &str) -> PathBuf {
    run_dir.join(format!("cyclictest-{key}.json"))
}

#[derive(Debug, Clone, PartialEq, Serialize, serde::Deserialize)]
pub struct Settings {
    pub cpus: Vec<usize>,
    pub policy: String,
    pub priority: i32,
    pub interval_us: u64,
    pub command: String,
}

/// Start both cyclictest runs at the attitude loop's rate and CPU, each ending by itself after
/// `bound_s` at the latest (it is stopped with the probes long before). cyclictest missing or
/// not startable is a warning, not a failed profile: the report then has `cyclictest: null`.
pub fn spawn_beside(
    ens: &Ensemble,
    plan: &PlacementPlan,
    run_dir: &Path,
    bound_s: Option<f64>,
) -> Vec<Beside> {
    let Some(att) = ens
        .processes
        .iter()
        .find(|p| p.service == ServiceKind::AttitudeCtl)
    else {
        return Vec::new();
    };
    let placed = plan.process(&att.name);
    let cpus = placed.map(|p| p.cpus.clone()).unwrap_or_default();
    let interval_us = (1e6 / att.timing.rate_hz).round().max(1.0) as u64;
    let own = match placed.map(|p| (p.sched, p.priority)) {
        Some((Sched::Fifo, Some(prio))) => ("fifo", prio),
        _ => ("other", 0),
    };
    let mut children = Vec::new();
    for (key, (policy, priority)) in RUNS.into_iter().zip([("fifo", TOP_PRIORITY), own]) {
        let hist = histogram_path(run_dir, key);
        let args = command_line(policy, priority, interval_us, &hist, &cpus, bound_s);
        let settings = Settings {
            cpus: cpus.clone(),
            policy: policy.into(),
            priority,
            interval_us,
            command: format!("cyclictest {}", args.join(" ")),
        };
        let mut cmd = Command::new("cyclictest");
        cmd.args(&args)
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped());
        // SAFETY: one prctl call between fork and exec (async-signal-safe): a FIFO-99 loop
        // must not outlive a supervisor that was killed.
        unsafe {
            cmd.pre_exec(|| {
                libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM);
                Ok(())
            });
        }
        let spawned = cmd.spawn();
        match spawned {
            Ok(child) => {
                if let Ok(text) = serde_json::to_string_pretty(&settings) {
                    let _ = std::fs::write(settings_path(run_dir, key), text + "\n");
                }
                children.push(Beside {
                    name: format!("cyclictest ({key})"),
                    child,
                    required: false,
                });
            }
            Err(e) => {
                eprintln!(
                    "aerograsp: warning: cyclictest not started ({e}); report.json's cyclictest \
                     will be null. It is Debian's rt-tests: `tools/install-deps` installs it."
                );
                break;
            }
        }
    }
    children
}

/// cyclictest's arguments for one run: one thread, memory locked, at `interval_us`, its
/// histogram to `hist`.
fn command_line(
    policy: &str,
    priority: i32,
    interval_us: u64,
    hist: &Path,
    cpus: &[usize],
    bound_s: Option<f64>,
) -> Vec<String> {
    let mut args: Vec<String> = vec![
        "-q".into(),
        "-m".into(),
        "-t".into(),
        "1".into(),
        format!("--policy={policy}"),
        "-i".into(),
        interval_us.to_string(),
        "-h".into(),
        HISTOGRAM_US.to_string(),
        format!("--histfile={}", hist.display()),
        // Leave power management as the ensemble has it (`realtime.cpu_dma_latency_us`, held
        // by the supervisor or not at all): cyclictest would otherwise hold
        // /dev/cpu_dma_latency at 0 while it runs and flatter an ensemble that asked for none.
        "--default-system".into(),
    ];
    // At the attitude loop's priority, the probe's phase on the whole-second grid
    // (CLOCK_MONOTONIC, as the probe's): the two wake at one instant, so they measure the same
    // moment of the period (either may wait a few µs for the other; 200 µs apart they read
    // 2.2x and 0.64x in two runs, README "Profiling"). The top-priority run keeps cyclictest's
    // own phase: it preempts the services anyway.
    if policy != "fifo" || priority != TOP_PRIORITY {
        let probe_us = aerograsp_runtime::probe::phase_ns(interval_us * 1000) / 1000;
        args.push(format!("--secaligned={probe_us}"));
    }
    // Only for FIFO: cyclictest's -p switches any other policy to SCHED_FIFO (and a priority
    // of 0 to 2), which would run the SCHED_OTHER baseline above the services.
    if policy == "fifo" {
        args.push("-p".into());
        args.push(priority.to_string());
    }
    if let Some(b) = bound_s {
        args.push(format!("--duration={}", b.ceil() as u64));
    }
    if !cpus.is_empty() {
        args.push("-a".into());
        args.push(aerograsp_config::cpu_list(cpus));
    }
    args
}

/// One run's wake-up latency (µs), from its histogram.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Latency {
    pub p50: f64,
    pub p90: f64,
    pub p99: f64,
    pub p999: f64,
    pub max: f64,
    pub mean: f64,
    pub count: u64,
    /// Wake-ups later than the histogram's range (counted, at the range's end, in the
    /// percentiles; `max` is cyclictest's own).
    pub overflows: u64,
}

/// Parse cyclictest's `--histfile` output (one thread): `LATENCY_US COUNT` lines, then
/// `# Total:`, `# Max Latencies:`, `# Histogram Overflows:`.
pub fn parse_histogram(text: &str) -> Result<Latency, String> {
    let mut buckets: Vec<(u64, u64)> = Vec::new();
    let mut max = None;
    let mut overflows = 0u64;
    let mut total = None;
    for line in text.lines() {
        let line = line.trim();
        if let Some(rest) = line.strip_prefix('#') {
            let rest = rest.trim();
            let number = |label: &str| -> Option<u64> {
                rest.strip_prefix(label)?
                    .split_whitespace()
                    .next()?
                    .parse()
                    .ok()
            };
            if let Some(v) = number("Max Latencies:") {
                max = Some(v);
            } else if let Some(v) = number("Histogram Overflows:") {
                overflows = v;
            } else if let Some(v) = number("Total:") {
                total = Some(v);
            }
            continue;
        }
        let mut cols = line.split_whitespace();
        if let (Some(us), Some(n)) = (cols.next(), cols.next()) {
            let us: u64 = us
                .parse()
                .map_err(|_| format!("bad bucket line {line:?}"))?;
            let n: u64 = n.parse().map_err(|_| format!("bad bucket line {line:?}"))?;
            if n > 0 {
                buckets.push((us, n));
            }
        }
    }
    let in_range: u64 = buckets.iter().map(|b| b.1).sum();
    let count = in_range + overflows;
    if count == 0 {
        return Err("no samples (the run ended before its first cycle?)".into());
    }
    if let Some(t) = total {
        // cyclictest's total counts the in-range samples.
        if t != in_range && t != count {
            return Err(format!("buckets sum to {in_range}, but # Total says {t}"));
        }
    }
    let max = max.ok_or("no '# Max Latencies' line")? as f64;
    let percentile = |q: f64| -> f64 {
        let rank = (q * count as f64).ceil().max(1.0) as u64;
        let mut seen = 0;
        for &(us, n) in &buckets {
            seen += n;
            if seen >= rank {
                return us as f64;
            }
        }
        // In the overflow: beyond the range, so at cyclictest's own max.
        max
    };
    let mean = buckets
        .iter()
        .map(|&(us, n)| us as f64 * n as f64)
        .sum::<f64>()
        / in_range.max(1) as f64;
    Ok(Latency {
        p50: percentile(0.50),
        p90: percentile(0.90),
        p99: percentile(0.99),
        p999: percentile(0.999),
        max,
        mean,
        count,
        overflows,
    })
}

/// `report.json`'s `cyclictest`: each run's latency and settings, or null when none ran.
pub fn report(run_dir: &Path) -> serde_json::Value {
    let mut out = serde_json::Map::new();
    for key in RUNS {
        let Ok(settings) = std::fs::read_to_string(settings_path(run_dir, key)) else {
            continue;
        };
        let hist_path = histogram_path(run_dir, key);
        let entry = match std::fs::read_to_string(&hist_path)
            .map_err(|e| e.to_string())
            .and_then(|t| parse_histogram(&t))
        {
            Ok(l) => {
                let mut v = serde_json::to_value(l).unwrap_or_default();
                if let (Some(obj), Ok(s)) = (
                    v.as_object_mut(),
                    serde_json::from_str::<serde_json::Value>(&settings),
                ) {
                    obj.insert("settings".into(), s);
                }
                v
            }
            Err(e) => {
                eprintln!(
                    "aerograsp: warning: cyclictest ({key}): {}: {e}",
                    hist_path.display()
                );
                continue;
            }
        };
        out.insert(key.into(), entry);
    }
    if out.is_empty() {
        serde_json::Value::Null
    } else {
        serde_json::Value::Object(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = "# Histogram\n000013 000001\n000014 000002\n000020 000090\n\
                          000030 000006\n000058 000001\n# Total: 000000100\n\
                          # Min Latencies: 00013\n# Avg Latencies: 00020\n\
                          # Max Latencies: 00058\n# Histogram Overflows: 00000\n\
                          # Histogram Overflow at cycle number:\n# Thread 0:\n";

    #[test]
    fn percentiles_come_from_the_buckets_and_max_from_cyclictest() {
        let l = parse_histogram(SAMPLE).unwrap();
        assert_eq!(l.count, 100);
        assert_eq!(l.p50, 20.0);
        assert_eq!(l.p90, 20.0);
        assert_eq!(l.p99, 30.0);
        assert_eq!(l.max, 58.0);
        assert_eq!(l.overflows, 0);
        // (13 + 2·14 + 90·20 + 6·30 + 58) / 100
        assert!((l.mean - 20.79).abs() < 1e-9, "{}", l.mean);
    }

    #[test]
    fn overflows_count_and_push_the_tail_to_the_max() {
        let text = "000010 000098\n# Total: 000000098\n# Max Latencies: 25000\n\
                    # Histogram Overflows: 00002\n";
        let l = parse_histogram(text).unwrap();
        assert_eq!(l.count, 100);
        assert_eq!(l.p50, 10.0);
        assert_eq!(l.p99, 25_000.0);
        assert_eq!(l.overflows, 2);
    }

    #[test]
    fn a_sched_other_run_has_no_priority_flag_and_a_fifo_run_has_its_own() {
        let hist = Path::new("/tmp/h");
        let other = command_line("other", 0, 2000, hist, &[], Some(12.2));
        assert!(other.contains(&"--policy=other".to_string()));
        // 500 µs before the end of the 2 ms period, as the probe.
        assert!(
            other.contains(&"--secaligned=1500".to_string()),
            "{other:?}"
        );
        assert!(!other.iter().any(|a| a == "-p"), "{other:?}");
        assert!(other.contains(&"--duration=13".to_string()));
        assert!(!other.iter().any(|a| a == "-a"));
        let fifo = command_line("fifo", 99, 2000, hist, &[1], None);
        let p = fifo.iter().position(|a| a == "-p").expect("-p");
        assert_eq!(fifo[p + 1], "99");
        let a = fifo.iter().position(|a| a == "-a").expect("-a");
        assert_eq!(fifo[a + 1], "1");
        assert!(!fifo.iter().any(|a| a.starts_with("--duration")));
        // The top priority keeps cyclictest's own phase; the attitude loop's FIFO priority not.
        assert!(!fifo.iter().any(|a| a.starts_with("--secaligned")));
        let own = command_line("fifo", 80, 2000, hist, &[1], None);
        assert!(own.contains(&"--secaligned=1500".to_string()), "{own:?}");
    }

    #[test]
    fn an_empty_or_inconsistent_histogram_is_refused() {
        assert!(parse_histogram("# Total: 0\n# Max Latencies: 0\n").is_err());
        assert!(
            parse_histogram("000010 000005\n# Total: 000000009\n# Max Latencies: 10\n").is_err()
        );
        assert!(parse_histogram("000010 000005\n# Total: 000000005\n").is_err());
        assert!(parse_histogram("000010 x\n").is_err());
    }
}
