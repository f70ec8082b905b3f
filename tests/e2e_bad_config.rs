//! End-to-end: each bad ensemble file of the corpus in tests/bad-configs/ is refused with one
//! line naming the problem, a non-zero exit, and no process started.

mod common;

use common::{live_processes_with_arg, repo_root, unique_prefix};
use std::process::Command;

/// (file, what the one-line error must contain)
const CORPUS: &[(&str, &[&str])] = &[
    ("syntax-error.toml", &["syntax-error.toml:9:"]),
    ("unknown-field.toml", &["unknown-field.toml:7:", "sede"]),
    (
        "unknown-placement.toml",
        &["unknown-placement.toml:34:", "realtime", "fastest"],
    ),
    (
        "negative-rate.toml",
        &["negative-rate.toml:21:", "process[1].rate_hz", "-500"],
    ),
    ("missing-process.toml", &["missing process", "attitude-ctl"]),
    (
        "unreadable-gains.toml",
        &["ensemble.gains_file", "no-such-gains.toml"],
    ),
    (
        "garbage-gains.toml",
        &["ensemble.gains_file", "garbage.toml"],
    ),
    (
        "bad-sensor-rate.toml",
        &["sensors.mocap_rate_hz", "bad-sensor-rate.toml:11:"],
    ),
    (
        "swap-unknown-variant.toml",
        &[
            "swap-unknown-variant.toml:32:",
            "scenario.swaps[0].to",
            "\"af-on\"",
        ],
    ),
    (
        "standby-without-role.toml",
        &["standby-without-role.toml:22:", "process[2].standby"],
    ),
    (
        "variant-missing-gains.toml",
        &[
            "variant-missing-gains.toml:34:",
            "variant[0].gains_file",
            "no-such-gains.toml",
        ],
    ),
    // The fault campaign's: each passed validation and failed later (or never).
    (
        "timeout-1e20.toml",
        &[
            "timeout-1e20.toml:7:",
            "ensemble.shutdown_timeout_s",
            "(0, 3600] s",
        ],
    ),
    (
        "restart-window-1e20.toml",
        &[
            "restart-window-1e20.toml:33:",
            "process[3].restart_window_s",
        ],
    ),
    (
        "slow-attitude.toml",
        &["slow-attitude.toml:31:", "process[3].rate_hz", "got 0.1"],
    ),
    (
        "gains-x1000.toml",
        &[
            "gains-x1000.toml:7:",
            "ensemble.gains_file",
            "gains/x1000.toml:23: translation.k_p/k_d[0] unstable",
            "spectral radius",
        ],
    ),
    (
        "mavlink-lockstep.toml",
        &[
            "mavlink-lockstep.toml:10:",
            "ensemble.mode",
            "real time only",
        ],
    ),
    (
        "mavlink-serial-url.toml",
        &[
            "mavlink-serial-url.toml:40:",
            "mavlink.url",
            "912600 is not a standard baud rate",
            "921600",
        ],
    ),
    (
        "mavlink-no-link.toml",
        &["mavlink-no-link.toml", "[mavlink] section"],
    ),
    (
        "mavlink-with-attitude-ctl.toml",
        &[
            "mavlink-with-attitude-ctl.toml:60:",
            "remove the attitude-ctl",
        ],
    ),
    (
        "mavlink-ekf-with-estimator.toml",
        &[
            "mavlink-ekf-with-estimator.toml:55:",
            "mavlink.use_autopilot_ekf",
            "remove the state-estimator",
        ],
    ),
    (
        "zenoh-udp-endpoint.toml",
        &["zenoh-udp-endpoint.toml:156:", "zenoh.endpoint", "only TCP"],
    ),
    (
        "huge-input-age.toml",
        &[
            "huge-input-age.toml:10:",
            "control.max_input_age_ms",
            "(0, 250] ms",
        ],
    ),
];

/// One refused command line: exit 2, one line starting `error: ` with every `must`, and no
/// process of `prefix` alive.
fn assert_refused(what: &str, out: &std::process::Output, prefix: &str, must: &[&str]) {
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{what}: {stderr}");
    let lines: Vec<&str> = stderr.lines().collect();
    assert_eq!(lines.len(), 1, "{what}: expected one line, got {lines:?}");
    assert!(lines[0].starts_with("error: "), "{what}: {}", lines[0]);
    for m in must {
        assert!(lines[0].contains(m), "{what}: {:?} lacks {m:?}", lines[0]);
    }
    assert!(
        live_processes_with_arg(prefix).is_empty(),
        "{what}: a process started"
    );
    println!("{what}: {}", lines[0]);
}

#[test]
fn unwritable_outputs_and_unallocatable_durations_are_refused_before_anything_starts() {
    let scratch = std::env::temp_dir().join(unique_prefix("bad-flags"));
    std::fs::create_dir_all(&scratch).expect("scratch");
    // A path under a regular file can be created by nobody, root included.
    let file = scratch.join("a-file");
    std::fs::write(&file, "").expect("file");
    let under_file = file.join("summary.json");
    let prefix = unique_prefix("bad-summary");
    let out = Command::new(common::exe())
        .args([
            "up",
            "--prefix",
            &prefix,
            "--mode",
            "lockstep",
            "--duration",
            "1",
        ])
        .arg("--summary")
        .arg(&under_file)
        .output()
        .expect("spawn");
    assert_refused(
        "--summary",
        &out,
        &prefix,
        &["--summary", "a-file/summary.json", "os error"],
    );
    let prefix = unique_prefix("bad-run-dir");
    let out = Command::new(common::exe())
        .args([
            "up",
            "--prefix",
            &prefix,
            "--mode",
            "lockstep",
            "--duration",
            "1",
        ])
        .arg("--run-dir")
        .arg(file.join("run"))
        .output()
        .expect("spawn");
    assert_refused("--run-dir", &out, &prefix, &["--run-dir", "os error"]);
    // 1e7 s of trace would be ~96 GB: refused, nothing written.
    let prefix = unique_prefix("bad-exp-duration");
    let exp_out = scratch.join("exp");
    let out = Command::new(common::exe())
        .args([
            "experiment",
            "wind-grasp",
            "--duration",
            "1e7",
            "--prefix",
            &prefix,
        ])
        .arg("--out")
        .arg(&exp_out)
        .output()
        .expect("spawn");
    assert_refused(
        "experiment --duration",
        &out,
        &prefix,
        &["--duration", "at most 10800 s"],
    );
    assert!(
        !exp_out.exists(),
        "the experiment wrote {}",
        exp_out.display()
    );
    let _ = std::fs::remove_dir_all(&scratch);
}

#[test]
fn every_bad_file_is_refused_with_one_line_and_nothing_starts() {
    let dir = repo_root().join("tests/bad-configs");
    for (file, must) in CORPUS {
        let prefix = unique_prefix(&format!("bad-{}", file.trim_end_matches(".toml")));
        let path = dir.join(file);
        let out = Command::new(common::exe())
            .args([
                "up",
                "--prefix",
                &prefix,
                "--mode",
                "lockstep",
                "--duration",
                "1",
            ])
            .arg("--config")
            .arg(&path)
            .output()
            .expect("spawn");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{file}: {stderr}");
        let lines: Vec<&str> = stderr.lines().collect();
        assert_eq!(lines.len(), 1, "{file}: expected one line, got {lines:?}");
        for m in *must {
            assert!(lines[0].contains(m), "{file}: {:?} lacks {m:?}", lines[0]);
        }
        assert!(lines[0].starts_with("error: "), "{file}: {}", lines[0]);
        assert!(
            live_processes_with_arg(&prefix).is_empty(),
            "{file}: a process started"
        );
        println!("{file}: {}", lines[0]);
    }
}

/// `aerograsp completions` and `aerograsp man`, checked by the tools that read them: bash parses
/// the completion script, and man (groff) renders every page without a warning.
#[test]
fn completions_parse_in_bash_and_every_man_page_renders() {
    let out = Command::new(common::exe())
        .args(["completions", "bash"])
        .output()
        .expect("completions");
    assert!(out.status.success());
    let script =
        std::env::temp_dir().join(format!("aerograsp-completion-{}.bash", std::process::id()));
    std::fs::write(&script, &out.stdout).expect("write script");
    let bash = Command::new("bash")
        .arg("-n")
        .arg(&script)
        .output()
        .expect("bash -n");
    assert!(
        bash.status.success(),
        "{}",
        String::from_utf8_lossy(&bash.stderr)
    );
    assert!(String::from_utf8_lossy(&out.stdout).contains("record"));
    let _ = std::fs::remove_file(&script);

    let dir = std::env::temp_dir().join(format!("aerograsp-man-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let out = Command::new(common::exe())
        .args(["man", "--out"])
        .arg(&dir)
        .output()
        .expect("man");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let pages: Vec<_> = std::fs::read_dir(&dir)
        .expect("pages")
        .flatten()
        .map(|e| e.path())
        .collect();
    for verb in [
        "up",
        "record",
        "profile",
        "experiment",
        "sweep",
        "status",
        "swap",
        "stop",
    ] {
        assert!(
            pages
                .iter()
                .any(|p| p.ends_with(format!("aerograsp-{verb}.1"))),
            "no page for {verb}: {pages:?}"
        );
    }
    // The hidden commands (service, probe, rogue) get none.
    assert!(!pages.iter().any(|p| p.ends_with("aerograsp-service.1")));
    for page in &pages {
        let r = Command::new("groff")
            // -k: through preconv, as man does (the help texts are UTF-8: µ, →, —).
            .args(["-k", "-man", "-Tutf8", "-ww", "-z"])
            .arg(page)
            .output()
            .expect("groff");
        assert!(
            r.status.success() && r.stderr.is_empty(),
            "{}: {}",
            page.display(),
            String::from_utf8_lossy(&r.stderr)
        );
    }
    let _ = std::fs::remove_dir_all(&dir);
}
