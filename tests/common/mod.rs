//! Shared helpers of the end-to-end tests: each ensemble gets its own iceoryx2 prefix and run
//! directory, and is torn down (processes killed, iceoryx2 leftovers removed) even when a test fails.
#![allow(dead_code)]

pub mod pty;
pub mod tmux;

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};

pub fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_aerograsp")
}

pub fn repo_root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
}

/// What the project needs from Debian (cyclictest), installed by its own `tools/install-deps`
/// on first use, so that the README's test command is all a fresh machine needs.
pub fn install_deps() {
    static DONE: std::sync::OnceLock<Result<(), String>> = std::sync::OnceLock::new();
    let r = DONE.get_or_init(|| {
        let out = Command::new(repo_root().join("tools/install-deps"))
            .output()
            .map_err(|e| format!("tools/install-deps: {e}"))?;
        if out.status.success() {
            Ok(())
        } else {
            Err(format!(
                "tools/install-deps failed ({}): {}",
                out.status,
                String::from_utf8_lossy(&out.stderr)
            ))
        }
    });
    if let Err(e) = r {
        panic!("{e}");
    }
}

/// The Python of a virtual environment under target/ with tests/requirements.txt installed
/// (tools we did not write: the `mcap` reader), made on first use. Test binaries run in
/// parallel: the first takes a lock and builds it, the others wait on the lock.
pub fn python() -> PathBuf {
    use std::os::fd::AsRawFd;
    static DONE: std::sync::OnceLock<Result<PathBuf, String>> = std::sync::OnceLock::new();
    let r = DONE.get_or_init(|| {
        let target = Path::new(env!("CARGO_TARGET_TMPDIR"))
            .parent()
            .expect("target/tmp has a parent")
            .to_path_buf();
        let requirements = repo_root().join("tests/requirements.txt");
        let wanted = std::fs::read_to_string(&requirements).map_err(|e| e.to_string())?;
        let env = target.join("pyenv");
        let stamp = env.join("requirements.txt");
        let lock = std::fs::File::create(target.join("pyenv.lock")).map_err(|e| e.to_string())?;
        // SAFETY: flock on a descriptor we own; released when `lock` is dropped.
        if unsafe { libc::flock(lock.as_raw_fd(), libc::LOCK_EX) } != 0 {
            return Err(format!(
                "locking pyenv.lock: {}",
                std::io::Error::last_os_error()
            ));
        }
        if std::fs::read_to_string(&stamp).ok().as_deref() != Some(wanted.as_str()) {
            let _ = std::fs::remove_dir_all(&env);
            let run = |cmd: &mut Command| -> Result<(), String> {
                let out = cmd.output().map_err(|e| format!("{cmd:?}: {e}"))?;
                if out.status.success() {
                    Ok(())
                } else {
                    Err(format!(
                        "{cmd:?} failed ({}): {}",
                        out.status,
                        String::from_utf8_lossy(&out.stderr)
                    ))
                }
            };
            run(Command::new("python3").arg("-m").arg("venv").arg(&env))?;
            run(Command::new(env.join("bin/python"))
                .args([
                    "-m",
                    "pip",
                    "install",
                    "--quiet",
                    "--disable-pip-version-check",
                    "-r",
                ])
                .arg(&requirements))?;
            std::fs::write(&stamp, &wanted).map_err(|e| e.to_string())?;
        }
        Ok(env.join("bin/python"))
    });
    match r {
        Ok(p) => p.clone(),
        Err(e) => panic!("setting up the Python test tools: {e}"),
    }
}

/// A unique prefix per test and process, so parallel tests never meet.
pub fn unique_prefix(tag: &str) -> String {
    format!("e2e-{tag}-{}", std::process::id())
}

/// One ensemble under test. Dropping it kills what is left and cleans iceoryx2.
pub struct Ensemble {
    pub prefix: String,
    pub run_dir: PathBuf,
    pub child: Option<Child>,
}

impl Ensemble {
    pub fn new(tag: &str) -> Self {
        let prefix = unique_prefix(tag);
        let run_dir = std::env::temp_dir().join("aerograsp-e2e").join(&prefix);
        let _ = std::fs::remove_dir_all(&run_dir);
        std::fs::create_dir_all(&run_dir).expect("run dir");
        Self {
            prefix,
            run_dir,
            child: None,
        }
    }

    pub fn summary_path(&self) -> PathBuf {
        self.run_dir.join("summary.json")
    }

    /// `[--config CFG] --duration D --summary SUMMARY` and `extra`: the arguments of a run
    /// whose summary this ensemble reads.
    pub fn up_args(&self, cfg: Option<&Path>, duration: &str, extra: &[&str]) -> Vec<String> {
        let mut v = Vec::new();
        if let Some(c) = cfg {
            v.extend(["--config".to_string(), c.display().to_string()]);
        }
        v.extend([
            "--duration".to_string(),
            duration.to_string(),
            "--summary".to_string(),
            self.summary_path().display().to_string(),
        ]);
        v.extend(extra.iter().map(|a| a.to_string()));
        v
    }

    /// Fly the default ensemble for `duration` with `extra`, to the
    /// end, and insist the run succeeded: the summary is then there to read.
    pub fn fly(&self, duration: &str, extra: &[&str]) -> Output {
        self.fly_with(None, duration, extra)
    }

    /// [`Ensemble::fly`] with ensemble file `cfg` (None: the embedded default).
    pub fn fly_with(&self, cfg: Option<&Path>, duration: &str, extra: &[&str]) -> Output {
        let args = self.up_args(cfg, duration, extra);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        let out = self.run(&args);
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        out
    }

    /// `aerograsp up` with this ensemble's prefix and run dir, plus `args`.
    pub fn command(&self, args: &[&str]) -> Command {
        let mut c = Command::new(exe());
        c.arg("up")
            .arg("--prefix")
            .arg(&self.prefix)
            .arg("--run-dir")
            .arg(&self.run_dir)
            .arg("--quiet")
            .args(args);
        c
    }

    /// Run to completion and return the output.
    pub fn run(&self, args: &[&str]) -> Output {
        self.command(args).output().expect("spawn aerograsp")
    }

    /// Start in the background with piped stderr.
    pub fn spawn(&mut self, args: &[&str]) -> &mut Child {
        let child = self
            .command(args)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("spawn aerograsp");
        self.child = Some(child);
        self.child.as_mut().expect("just set")
    }

    pub fn summary(&self) -> serde_json::Value {
        let text = std::fs::read_to_string(self.summary_path()).expect("summary written");
        serde_json::from_str(&text).expect("summary is JSON")
    }

    /// PIDs of live processes started for this ensemble (their command line names the prefix).
    pub fn live_children(&self) -> Vec<u32> {
        live_processes_with_arg(&self.prefix)
    }

    fn resources_json(&self) -> serde_json::Value {
        let out = Command::new(exe())
            .args(["resources", "--prefix", &self.prefix, "--json"])
            .output()
            .expect("resources");
        assert!(out.status.success(), "resources failed: {out:?}");
        serde_json::from_slice(&out.stdout).expect("json")
    }

    /// What iceoryx2 still holds for this prefix: (nodes, services).
    pub fn resources(&self) -> (Vec<serde_json::Value>, Vec<serde_json::Value>) {
        let v = self.resources_json();
        (
            v["nodes"].as_array().cloned().unwrap_or_default(),
            v["services"].as_array().cloned().unwrap_or_default(),
        )
    }

    /// The ensemble's iceoryx2 root directory (if still there) and its files in /dev/shm.
    pub fn files_left(&self) -> Vec<String> {
        let v = self.resources_json();
        let mut left: Vec<String> = v["root"].as_str().map(String::from).into_iter().collect();
        left.extend(
            v["shm"]
                .as_array()
                .into_iter()
                .flatten()
                .filter_map(|f| f.as_str().map(|f| format!("/dev/shm/{f}"))),
        );
        left
    }
}

impl Drop for Ensemble {
    fn drop(&mut self) {
        if let Some(c) = self.child.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
        for pid in self.live_children() {
            // SAFETY: plain kill(2) on a pid we found for our own ensemble.
            unsafe {
                libc::kill(pid as i32, libc::SIGKILL);
            }
        }
        let _ = Command::new(exe())
            .args(["resources", "--prefix", &self.prefix, "--clean"])
            .output();
        if std::thread::panicking() {
            // A failed test keeps its run dir (logs, summary, journal) for whoever reads the
            // failure, out of /tmp, under the target dir.
            let kept = Path::new(env!("CARGO_TARGET_TMPDIR"))
                .join("failed")
                .join(&self.prefix);
            let _ = std::fs::create_dir_all(kept.parent().expect("has a parent"));
            let _ = std::fs::remove_dir_all(&kept);
            let dir = match std::fs::rename(&self.run_dir, &kept) {
                Ok(()) => kept,
                Err(_) => self.run_dir.clone(),
            };
            eprintln!("the failed run's files are kept in {}", dir.display());
        } else {
            let _ = std::fs::remove_dir_all(&self.run_dir);
        }
    }
}

/// Live processes whose command line contains `arg` exactly (zombies and this test excepted).
pub fn live_processes_with_arg(arg: &str) -> Vec<u32> {
    aerograsp_runtime::trust::processes_with_arg(arg)
}

/// Start the ensemble in the background and wait (up to `timeout`) until the supervisor says
/// every process is ready. Returns the stderr lines so far and a receiver for the rest.
pub fn spawn_until_ready(
    e: &mut Ensemble,
    args: &[&str],
    timeout: std::time::Duration,
) -> (Vec<String>, std::sync::mpsc::Receiver<String>) {
    use std::io::{BufRead, BufReader};
    let child = e.spawn(args);
    let stderr = child.stderr.take().expect("stderr piped");
    let (tx, rx) = std::sync::mpsc::channel();
    std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines().map_while(Result::ok) {
            let _ = tx.send(line);
        }
    });
    let mut log: Vec<String> = Vec::new();
    if !wait_for_line(&mut log, &rx, timeout, |l| l.contains("ready; running")) {
        panic!("ensemble never became ready; stderr: {log:#?}");
    }
    (log, rx)
}

/// Read the supervisor's stderr lines from `rx` into `log` until one (already there or new)
/// satisfies `found`; false if none did within `timeout`.
pub fn wait_for_line(
    log: &mut Vec<String>,
    rx: &std::sync::mpsc::Receiver<String>,
    timeout: std::time::Duration,
    found: impl Fn(&str) -> bool,
) -> bool {
    let deadline = std::time::Instant::now() + timeout;
    while !log.iter().any(|l| found(l)) {
        match rx.recv_timeout(deadline.saturating_duration_since(std::time::Instant::now())) {
            Ok(l) => log.push(l),
            Err(_) => return false,
        }
    }
    true
}

/// A summary without its wall-clock measurements (`wall_seconds`, a swap's `ready_ms`, the
/// `lockstep` section: cost figures and iceoryx2's `transport_allocations`; the `zenoh`
/// section: the ground link's counts, polls on the wall clock): what must be byte-identical
/// between two lockstep runs of one file and seed.
pub fn without_wall_time(mut v: serde_json::Value) -> serde_json::Value {
    fn strip(v: &mut serde_json::Value) {
        match v {
            serde_json::Value::Object(m) => {
                m.remove("wall_seconds");
                m.remove("lockstep");
                m.remove("ready_ms");
                m.remove("zenoh");
                m.values_mut().for_each(strip);
            }
            serde_json::Value::Array(a) => a.iter_mut().for_each(strip),
            _ => {}
        }
    }
    strip(&mut v);
    v
}

/// Every generation of every process of `summary` counted its allocations (the counting
/// allocator was there) and made none in its cycles, over at least `min_cycles` cycles each.
/// iceoryx2's own (`transport_allocations`, one per loaned sample in 0.10) are not ours and
/// are only required to have been counted.
pub fn assert_no_cycle_allocations(summary: &serde_json::Value, min_cycles: u64) {
    let processes = summary["processes"].as_object().expect("processes");
    assert!(!processes.is_empty());
    let lockstep = summary["mode"] == "lockstep";
    for (name, p) in processes {
        let generations = p["generations"].as_array().expect("generations");
        if lockstep {
            // In lockstep they are wall-clock figures, in the `lockstep` section, one per
            // generation.
            let counted = summary["lockstep"]["transport_allocations"][name]
                .as_array()
                .unwrap_or_else(|| panic!("{name}: no lockstep.transport_allocations"));
            assert_eq!(counted.len(), generations.len(), "{name}: {counted:?}");
            assert!(
                counted.iter().all(|n| n.as_u64().is_some()),
                "{name}: iceoryx2's allocations not counted: {counted:?}"
            );
        }
        for g in generations {
            let cycles = g["cycles"].as_u64().unwrap_or(0);
            assert!(cycles >= min_cycles, "{name}: {cycles} cycles, {g}");
            assert_eq!(
                g["cycle_allocations"].as_u64(),
                Some(0),
                "{name}: allocations in its cycles: {g}"
            );
            if !lockstep {
                assert!(
                    g["transport_allocations"].as_u64().is_some(),
                    "{name}: iceoryx2's allocations not counted: {g}"
                );
            }
        }
        if lockstep {
            // The mean step is the step time per sim second spread over every generation's
            // cycles (each wrote its counters: its cycle_allocations are there, above).
            let cost = &summary["lockstep"]["per_process_us_per_sim_s"][name];
            let per_cycle = cost["exec_us_per_cycle"].as_f64();
            let cycles: u64 = generations
                .iter()
                .map(|g| g["cycles"].as_u64().unwrap_or(0))
                .sum();
            let sim_s = summary["sim_seconds"].as_f64().expect("sim_seconds");
            let exec = cost["exec"].as_f64().expect("lockstep exec");
            assert!(
                per_cycle
                    .is_some_and(|c| c > 0.0
                        && (c * cycles as f64 / sim_s - exec).abs() <= 1e-6 * exec.max(1.0)),
                "{name}: exec_us_per_cycle {per_cycle:?} over {cycles} cycles against {cost}"
            );
        }
    }
}

/// A host that stole this share of the machine's CPU time over a flight stalls its loops so
/// often that no count of holds is the software's (seen here: 25-45 % for minutes at a time).
pub const HOST_STEAL_UNJUDGEABLE: f64 = 0.05;

/// A real-time flight's verdict on this shared 2-core virtual machine: `nominal`, or
/// `degraded` only by what a stalled machine does to a flight that keeps control. The plant
/// holds the last command when none arrives for five attitude periods (10 ms at 500 Hz); the
/// hypervisor takes the virtual CPUs away for 10-50 ms at times (the summary's `host`), and the
/// machine stalls now and then with no steal to show for it (README "The host's share"). So
/// the reasons allowed are recovered holds and samples rejected as stale, and at most one hold
/// with no steal within 100 ms of its gap (a hold at every swap, or a loop that stalls every
/// second, fails) unless the host stole [`HOST_STEAL_UNJUDGEABLE`] or more. A fail-over, a
/// restart, an aborted swap, a process failed with nothing in its place, a sample rejected for
/// anything else, a descent or a lost flight fail.
pub fn assert_nominal_but_for_stalls(s: &serde_json::Value) {
    let flight = &s["flight"];
    if flight["outcome"] == "nominal" {
        return;
    }
    assert_eq!(flight["outcome"], "degraded", "{flight:#}");
    let reasons: Vec<&str> = flight["reasons"]
        .as_array()
        .map(|r| r.iter().filter_map(|x| x.as_str()).collect())
        .unwrap_or_default();
    assert!(!reasons.is_empty(), "{flight:#}");
    for r in &reasons {
        // "NAME rejected N sample(s)" where all N are stale (a stalled producer's, late).
        let stale_only = r
            .strip_suffix(" sample(s)")
            .and_then(|r| r.split_once(" rejected "))
            .is_some_and(|(name, n)| {
                let rejects = &s["processes"][name]["rejects"];
                rejects.as_object().is_some_and(|m| {
                    m.iter().all(|(k, v)| k == "stale" || v == 0)
                        && rejects["stale"].as_u64().map(|x| x.to_string()) == Some(n.to_string())
                })
            });
        assert!(
            r.ends_with(" fail-safe hold(s) recovered") || stale_only,
            "{flight:#}: {r:?} is not a stall's"
        );
    }
    let host: aerograsp_metrics::host::HostReport = serde_json::from_value(s["host"].clone())
        .unwrap_or_else(|e| panic!("{flight:#}: a real-time flight has a host report ({e})"));
    let detect_s = s["failsafe"]["detect_s"]
        .as_f64()
        .expect("failsafe.detect_s");
    // Gap times are plant-sim's and windows the supervisor's, both from the mission epoch
    // (a few ms apart at most, well inside the 100 ms margin).
    let long: Vec<(f64, f64, bool)> = s["actuator"]["gaps"]
        .as_array()
        .expect("actuator.gaps")
        .iter()
        .map(|g| (g[0].as_f64().unwrap(), g[1].as_f64().unwrap()))
        .filter(|(a, b)| b - a > detect_s + 1e-6)
        .map(|(a, b)| (a, b, host.stalled_near(a, b, 0.1)))
        .collect();
    eprintln!(
        "flight degraded by stalls: {reasons:?}; gaps past {:.0} ms (start, end, host steal within 100 ms): {long:?}; the host stole {:.0} ms ({:.2} %)",
        detect_s * 1e3,
        host.steal_ms,
        host.steal_fraction * 100.0
    );
    let unexplained = long.iter().filter(|g| !g.2).count();
    assert!(
        unexplained <= 1 || host.steal_fraction >= HOST_STEAL_UNJUDGEABLE,
        "{flight:#}: {unexplained} holds with no host steal near them: {long:?}"
    );
}

/// A file of the repository's `deploy/` directory.
pub fn deploy(name: &str) -> String {
    std::fs::read_to_string(repo_root().join("deploy").join(name)).expect("deploy file")
}

/// A scratch directory with the gains files and `text` as `name`.
pub fn ensemble_file(dir: &Path, name: &str, text: &str) -> PathBuf {
    std::fs::create_dir_all(dir.join("gains")).expect("mkdir");
    for entry in std::fs::read_dir(repo_root().join("deploy/gains")).expect("gains dir") {
        let p = entry.expect("entry").path();
        if p.extension().is_some_and(|e| e == "toml") {
            std::fs::copy(&p, dir.join("gains").join(p.file_name().unwrap())).expect("copy");
        }
    }
    let path = dir.join(name);
    std::fs::write(&path, text).expect("write ensemble");
    path
}

/// `aerograsp status --json` against `prefix`.
pub fn status(prefix: &str) -> serde_json::Value {
    let out = Command::new(exe())
        .args(["status", "--json", "--prefix", prefix])
        .output()
        .expect("status");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("status json")
}

/// The pid of the process in control of `role` in a `status --json` report.
pub fn active_pid(s: &serde_json::Value, role: &str) -> u32 {
    s["processes"]
        .as_array()
        .unwrap()
        .iter()
        .find(|p| p["role"] == role && p["active"] == true)
        .and_then(|p| p["pid"].as_u64())
        .expect("active process") as u32
}

/// `aerograsp experiment wind-grasp --quiet --prefix PREFIX --out OUT ARGS`, which must exit
/// with `code` and leave no process of either arm behind; its arms' summaries (summary.json)
/// and its standard output (the table).
pub fn wind_grasp(
    out: &Path,
    prefix: &str,
    args: &[&str],
    code: i32,
) -> (Vec<serde_json::Value>, String) {
    let o = Command::new(exe())
        .args([
            "experiment",
            "wind-grasp",
            "--quiet",
            "--prefix",
            prefix,
            "--out",
        ])
        .arg(out)
        .args(args)
        .output()
        .expect("spawn");
    assert_eq!(
        o.status.code(),
        Some(code),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    for p in [format!("{prefix}-af-on"), format!("{prefix}-af-off")] {
        assert!(live_processes_with_arg(&p).is_empty(), "{p} left processes");
    }
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("summary.json")).expect("summary"))
            .expect("JSON");
    let arms = s.as_array().expect("one entry per arm").clone();
    (arms, String::from_utf8_lossy(&o.stdout).into_owned())
}
