//! The `--baton` ring end to end: real processes handing the lockstep baton round. No timing
//! threshold is asserted (the machine is shared); the report's shape and that every node is
//! gone afterwards are.

use std::process::Command;

use serde_json::Value;

const EXE: &str = env!("CARGO_BIN_EXE_ipc-bench");

fn baton_nodes_of(parent: u32) -> usize {
    let mut n = 0;
    for entry in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(stat) = std::fs::read_to_string(entry.path().join("stat")) else {
            continue;
        };
        let Ok(cmdline) = std::fs::read(entry.path().join("cmdline")) else {
            continue;
        };
        // Field 4 of stat is the parent pid (after the parenthesised command name).
        let ppid = stat
            .rsplit_once(')')
            .and_then(|(_, rest)| rest.split_whitespace().nth(1))
            .and_then(|p| p.parse::<u32>().ok());
        if ppid == Some(parent) && String::from_utf8_lossy(&cmdline).contains("baton-node") {
            n += 1;
        }
    }
    n
}

#[test]
fn a_ring_of_three_hands_the_baton_round_and_leaves_no_node_behind() {
    let child = Command::new(EXE)
        .args([
            "--baton",
            "--baton-processes",
            "3",
            "--baton-ticks",
            "500",
            "--baton-cpu",
            "0",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id();
    let out = child.wait_with_output().unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "ipc-bench --baton failed: {stderr}");
    let r: Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(r["mode"], "baton-ring");
    assert_eq!(r["processes"], 4);
    assert_eq!(r["hand_offs_per_tick"], 4);
    assert_eq!(r["sched"], "batch");
    assert_eq!(r["ticks"], 500);
    let tick = &r["tick_us"];
    let (p50, p99, max) = (
        tick["p50"].as_f64().unwrap(),
        tick["p99"].as_f64().unwrap(),
        tick["max"].as_f64().unwrap(),
    );
    assert!(p50 > 0.0 && p50 <= p99 && p99 <= max, "{tick}");
    let per = r["hand_off_us"]["p50"].as_f64().unwrap();
    assert!((per * 4.0 - p50).abs() < 1e-6, "{r}");
    assert!(stderr.contains("one hand-off"), "{stderr}");
    assert_eq!(baton_nodes_of(pid), 0, "a baton node outlived its ring");
}

#[test]
fn a_bad_ring_size_is_refused_before_anything_starts() {
    let out = Command::new(EXE)
        .args(["--baton", "--baton-processes", "0"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--baton-processes"));
}
