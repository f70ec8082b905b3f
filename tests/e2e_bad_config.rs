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
];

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
