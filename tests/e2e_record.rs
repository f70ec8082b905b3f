//! Recordings (`--record`, `aerograsp record`), read back by the Python `mcap` reader, a tool we
//! did not write (tests/requirements.txt, installed under target/ on first use).

mod common;

use common::*;
use std::path::Path;
use std::process::Command;

/// What tests/python/check_recording.py reads from a recording.
fn read_back(mcap: &Path, summary: &Path) -> serde_json::Value {
    let out = Command::new(python())
        .arg(repo_root().join("tests/python/check_recording.py"))
        .arg(mcap)
        .arg(summary)
        .output()
        .expect("run the Python checker");
    assert!(
        out.status.success(),
        "the mcap reader failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    serde_json::from_slice(&out.stdout).expect("checker prints JSON")
}

#[test]
fn a_lockstep_recording_holds_every_published_sample_and_leaves_the_flight_unchanged() {
    let e = Ensemble::new("record-ls");
    let mcap = e.run_dir.join("flight.mcap");
    let mcap_arg = mcap.display().to_string();
    e.fly("30", &["--mode", "lockstep", "--record", &mcap_arg]);
    let recorded = e.summary();
    let rec = &recorded["recording"];
    assert_eq!(rec["complete"], true, "{rec:#}");
    assert_eq!(rec["lost"], 0);
    // How long the clock waited for the recorder is reported (how long is the machine's
    // business: record-bench measures it).
    let waited = recorded["lockstep"]["recorder_wait_us_per_sim_s"]
        .as_f64()
        .expect("lockstep.recorder_wait_us_per_sim_s");
    assert!(
        (0.0..recorded["lockstep"]["wall_us_per_sim_s"].as_f64().unwrap()).contains(&waited),
        "{waited}"
    );

    let back = read_back(&mcap, &e.summary_path());
    // Every channel: JSON messages with a JSON Schema, named after its sample type.
    let channels = back["channels"].as_object().expect("channels");
    // The topics, plus the recorder's view channels for viewers (Foxglove's pose and frames,
    // the evaluation figures), which are no topic and no process's.
    let (views, topics): (Vec<_>, Vec<_>) =
        channels.iter().partition(|(t, _)| t.starts_with("/view/"));
    assert_eq!(topics.len(), rec["channels"].as_object().unwrap().len());
    assert_eq!(views.len(), 5, "{views:?}");
    for (topic, ch) in channels {
        assert_eq!(ch["schema_encoding"], "jsonschema", "{topic}");
        assert_eq!(ch["message_encoding"], "json", "{topic}");
        let name = ch["schema_name"].as_str().unwrap();
        if topic.starts_with("/view/") {
            assert!(
                name.starts_with("foxglove.") || name.starts_with("aerograsp.view."),
                "{topic}: {name}"
            );
        } else {
            assert!(name.starts_with("aerograsp."), "{topic}: {name}");
        }
    }
    // Per channel, what the reader counts is what the processes say they published.
    for (topic, c) in rec["channels"].as_object().unwrap() {
        let published = c["published"]
            .as_u64()
            .expect("every process left counters");
        assert_eq!(
            back["counts"][format!("/{topic}")].as_u64(),
            Some(published),
            "/{topic}"
        );
    }
    for busy in [
        "imu",
        "vehicle_state",
        "rotor_command",
        "ground_truth",
        "heartbeat",
    ] {
        assert!(
            rec["channels"][busy]["published"].as_u64().unwrap() > 100,
            "{busy}"
        );
    }
    // The hover figure recomputed from the recorded ground truth and the attached file.
    let rms = recorded["hover"]["position_error_m"]["rms"]
        .as_f64()
        .unwrap();
    let again = back["hover_rms_m"].as_f64().unwrap();
    assert!(
        (rms - again).abs() < 1e-9,
        "summary {rms}, recording {again}"
    );
    assert!(back["hover_points"].as_u64().unwrap() > 1000);
    assert_eq!(
        back["attachments"],
        // The ensemble file with the gains files it names (as it names them): a recording
        // is a flight `aerograsp replay` can fly again by itself.
        serde_json::json!([
            "ensemble.toml",
            "gains/hinf-s60-wp4.toml",
            "gains/hinf-s99-wp4.toml",
            "journal.jsonl",
            "summary.json"
        ])
    );
    assert_eq!(back["attached_summary_equal"], true);
    // The file's timeline is the flight's, 0-30 s of sim time, on every channel: a viewer's
    // time bar shows the flight. The supervisor stamps its table and commands with
    // CLOCK_MONOTONIC; logged at that, the file spanned the machine's uptime (Lichtblick showed
    // the flight in the first pixel of its time bar).
    for (topic, span) in back["log_time_span_s"].as_object().unwrap() {
        let (lo, hi) = (span[0].as_f64().unwrap(), span[1].as_f64().unwrap());
        assert!(lo >= 0.0 && hi <= 30.0 + 1e-9, "{topic}: {lo}..{hi} s");
    }
    assert!(back["log_time_span_s"]["/active_generations"].is_array());
    assert_eq!(back["metadata"]["aerograsp.run"]["mode"], "lockstep");
    assert_eq!(back["metadata"]["aerograsp.run"]["planned_faults"], "0");

    // The same flight without the recorder: the recorder only ever delays the clock.
    let plain = Ensemble::new("record-plain");
    plain.fly("30", &["--mode", "lockstep"]);
    let mut recorded = without_wall_time(recorded);
    recorded.as_object_mut().unwrap().remove("recording");
    assert_eq!(recorded, without_wall_time(plain.summary()));
}

#[test]
fn a_real_time_recording_counts_what_it_lost() {
    let e = Ensemble::new("record-rt");
    let mcap = e.run_dir.join("rt.mcap");
    let mcap_arg = mcap.display().to_string();
    e.fly("4", &["--record", &mcap_arg]);
    let s = e.summary();
    let back = read_back(&mcap, &e.summary_path());
    // A loaded 2-core machine may drop samples; whatever is missing is counted, never silent.
    // (Counters of a process killed by a fail-over are missing: `published` is then null and
    // the recording is not called complete.)
    let mut missing = 0;
    for (topic, c) in s["recording"]["channels"].as_object().unwrap() {
        let in_file = back["counts"][format!("/{topic}")].as_u64().unwrap();
        assert_eq!(in_file, c["recorded"].as_u64().unwrap(), "/{topic}");
        match c["published"].as_u64() {
            Some(published) => {
                assert!(in_file <= published, "/{topic}: {in_file} > {published}");
                assert!(
                    in_file + c["lost"].as_u64().unwrap() <= published,
                    "/{topic}"
                );
                missing += published - in_file;
            }
            None => missing += 1,
        }
    }
    assert_eq!(s["recording"]["complete"], missing == 0);
    assert!(back["counts"]["/imu"].as_u64().unwrap() > 1000);
    // One clock, CLOCK_MONOTONIC, on every channel: the file spans the run (start-up included),
    // not the machine's uptime. The processes' first heartbeats were stamped 0 before.
    let spans = back["log_time_span_s"].as_object().unwrap();
    let first = spans
        .values()
        .map(|s| s[0].as_f64().unwrap())
        .fold(f64::MAX, f64::min);
    let last = spans
        .values()
        .map(|s| s[1].as_f64().unwrap())
        .fold(0.0, f64::max);
    assert!(
        last - first < 120.0,
        "the file spans {first}..{last} s: {spans:?}"
    );
}

#[test]
fn record_attaches_to_a_running_ensemble_as_an_observer_not_an_intruder() {
    let mut e = Ensemble::new("record-attach");
    let args = e.up_args(None, "12", &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (_log, _rx) = spawn_until_ready(&mut e, &args, std::time::Duration::from_secs(60));
    let mcap = e.run_dir.join("attached.mcap");
    let out = Command::new(exe())
        .args(["record", "--prefix", &e.prefix, "--duration", "2", "--out"])
        .arg(&mcap)
        .arg("--run-dir")
        .arg(&e.run_dir)
        .output()
        .expect("run record");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // It stopped at its --duration, while the ensemble flies on.
    assert!(
        e.child.as_mut().unwrap().try_wait().expect("up").is_none(),
        "record ran until the end of the run, not for its 2 s"
    );
    let status = e.child.as_mut().unwrap().wait().expect("up ends");
    assert!(status.success());
    let s = e.summary();
    assert_eq!(s["supervisor"]["intruders"], serde_json::json!([]), "{s:#}");
    let back = read_back(&mcap, &e.summary_path());
    // Two seconds of a 500 Hz IMU, give or take the machine.
    assert!(back["counts"]["/imu"].as_u64().unwrap() > 300, "{back:#}");
    assert!(back["attachments"]
        .as_array()
        .unwrap()
        .iter()
        .any(|a| a == "ensemble.toml"));
}

/// deploy/foxglove-layout.json opens a recording of the paper's experiment: every path its plots
/// draw (Figures 8 and 10, the wind, the AF term) is a numeric field of a recorded channel, its
/// 3-D panel shows channels in Foxglove's own schemas and follows a recorded frame. Checked by
/// tests/python/check_layout.py with the Python `mcap` reader, and those channels' messages by
/// Foxglove's own Python SDK (tests/python/check_foxglove.py).
#[test]
fn the_foxglove_layout_plots_fields_a_wind_grasp_recording_has() {
    let e = Ensemble::new("record-layout");
    let mcap = e.run_dir.join("wg.mcap");
    let out = Command::new(exe())
        .args(["experiment", "wind-grasp", "--duration", "8", "--out"])
        .arg(e.run_dir.join("experiment"))
        .arg("--record")
        .arg(&mcap)
        .output()
        .expect("run the experiment");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    // A checker of tests/python run on `args`: it must succeed, and prints JSON.
    let check = |script: &str, args: &[&std::path::Path], arm: &str| -> serde_json::Value {
        let out = Command::new(python())
            .arg(repo_root().join("tests/python").join(script))
            .args(args)
            .output()
            .expect(script);
        assert!(
            out.status.success(),
            "{script} {arm}: {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        serde_json::from_slice(&out.stdout).expect("the checker's JSON")
    };
    let layout = repo_root().join("deploy/foxglove-layout.json");
    for arm in ["wg-af-off.mcap", "wg-af-on.mcap"] {
        let file = e.run_dir.join(arm);
        let v = check("check_layout.py", &[&layout, &file], arm);
        assert_eq!(v["plots"], 6);
        assert!(v["paths"].as_u64().unwrap() >= 15);
        // The 3-D panel's channels are messages Foxglove's own SDK builds, field by field.
        let v = check("check_foxglove.py", &[&file], arm);
        for (topic, schema) in [
            ("/view/tf", "foxglove.FrameTransforms"),
            ("/view/pose", "foxglove.PoseInFrame"),
            ("/view/target", "foxglove.PoseInFrame"),
        ] {
            assert_eq!(v["channels"][topic]["schema"], schema, "{arm}: {v}");
            assert!(
                v["channels"][topic]["messages"].as_u64().unwrap() > 0,
                "{arm}: {v}"
            );
        }
    }
}
