//! `aerograsp replay`: a recorded lockstep flight flown again through the processes under test,
//! fed what was recorded, compared message by message with what they published then.

mod common;

use common::*;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

/// A default ensemble file with two swaps scheduled (attitude to AF at 2 s, position to the
/// sigma = 60 gains at 3 s): generations come and go during the recorded flight.
fn swapping_ensemble(dir: &Path) -> PathBuf {
    let text = deploy("default.toml").replacen(
        "[scenario]\n",
        "[scenario]\nswaps = [{ at_s = 2.0, role = \"attitude\", to = \"hinf-af\" }, \
         { at_s = 3.0, role = \"position\", to = \"hinf-s60\" }]\n",
        1,
    );
    ensemble_file(dir, "swapping.toml", &text)
}

/// Record `seconds` of a lockstep flight of `cfg` (None: the embedded default).
fn record(e: &Ensemble, cfg: Option<&Path>, seconds: &str) -> PathBuf {
    let mcap = e.run_dir.join("flight.mcap");
    let mcap_arg = mcap.display().to_string();
    e.fly_with(cfg, seconds, &["--mode", "lockstep", "--record", &mcap_arg]);
    mcap
}

/// `aerograsp replay FILE --json ARGS` with the prefix and folder of `r` (an ensemble object
/// only for its prefix, run dir and clean-up).
fn replay(r: &Ensemble, file: &Path, args: &[&str]) -> (Output, serde_json::Value) {
    let out = Command::new(exe())
        .arg("replay")
        .arg(file)
        .args(["--json", "--quiet", "--prefix", &r.prefix, "--dir"])
        .arg(r.run_dir.join("replay"))
        .args(args)
        .output()
        .expect("run replay");
    let json = serde_json::from_slice(&out.stdout).unwrap_or(serde_json::Value::Null);
    (out, json)
}

#[test]
fn a_recorded_flight_with_swaps_replays_bit_for_bit() {
    let e = Ensemble::new("replay-rec");
    let cfg = swapping_ensemble(&e.run_dir);
    let mcap = record(&e, Some(&cfg), "5");

    // Every process but the plant under test, fed the recorded sensors.
    let r = Ensemble::new("replay-all");
    let (out, c) = replay(&r, &mcap, &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}\n{c:#}");
    assert_eq!(c["identical"], true, "{c:#}");
    assert_eq!(c["first_difference"], serde_json::Value::Null);
    assert!(c["compared"].as_u64().unwrap() > 10_000, "{c:#}");
    for topic in [
        "/vehicle_state",
        "/attitude_setpoint",
        "/rotor_command",
        "/disturbance_estimate",
        "/controller_handover",
    ] {
        let t = &c["topics"][topic];
        assert_eq!(t["identical"], true, "{topic}: {c:#}");
        assert!(t["compared"].as_u64().unwrap() > 100, "{topic}: {c:#}");
        assert_eq!(t["compared"], t["recorded"], "{topic}");
        assert_eq!(t["compared"], t["replayed"], "{topic}");
    }
    // The swaps happened again: the new generations' outputs were compared too (the attitude
    // role's swap starts g3 beside g1 and its standby g2).
    assert!(stderr.contains("replay identical"), "{stderr}");

    // One process under test, every other one played back from the recording (across the
    // swaps of both roles).
    let r = Ensemble::new("replay-pos");
    let (out, c) = replay(&r, &mcap, &["--processes", "position-ctl"]);
    assert!(out.status.success(), "{c:#}");
    assert_eq!(c["identical"], true, "{c:#}");
    let topics: Vec<&String> = c["topics"].as_object().unwrap().keys().collect();
    assert_eq!(topics, ["/attitude_setpoint", "/controller_handover"]);
}

#[test]
fn a_changed_gain_is_found_where_it_first_acts() {
    let e = Ensemble::new("replay-gain");
    let mcap = record(&e, None, "3");
    // The attitude loop from the sigma = 60 gains instead of sigma = 99, on the same inputs.
    let softer = deploy("default.toml").replace(
        "role = \"attitude\"\nvariant = \"hinf\"\n",
        "role = \"attitude\"\nvariant = \"hinf-s60\"\n",
    );
    assert_ne!(softer, deploy("default.toml"));
    let cfg = ensemble_file(&e.run_dir, "softer.toml", &softer);
    let r = Ensemble::new("replay-soft");
    let cfg_arg = cfg.display().to_string();
    let (out, c) = replay(
        &r,
        &mcap,
        &["--processes", "attitude-ctl", "--config", &cfg_arg],
    );
    assert_eq!(out.status.code(), Some(1), "{c:#}");
    assert_eq!(c["identical"], false);
    let d = &c["first_difference"];
    assert_eq!(d["process"], "attitude-ctl", "{d:#}");
    assert_eq!(d["kind"], "value", "{d:#}");
    assert!(
        ["/rotor_command", "/controller_handover"].contains(&d["topic"].as_str().unwrap()),
        "{d:#}"
    );
    assert_ne!(d["recorded"], d["replayed"]);
    // Before take-off (1 s) the vehicle sits on the ground at idle whatever the gains; the
    // first difference is the take-off's first attitude cycle.
    let t = d["t_publish_ns"].as_u64().unwrap();
    assert!((1_000_000_000..1_010_000_000).contains(&t), "{d:#}");
    // Nothing but attitude-ctl's own outputs is compared.
    for topic in c["topics"].as_object().unwrap().keys() {
        assert!(
            ["/rotor_command", "/controller_handover"].contains(&topic.as_str()),
            "{topic}"
        );
    }
}

#[test]
fn replay_refuses_what_it_cannot_replay_bit_for_bit() {
    let e = Ensemble::new("replay-rt");
    let mcap = e.run_dir.join("rt.mcap");
    let mcap_arg = mcap.display().to_string();
    e.fly("1", &["--record", &mcap_arg]);
    let r = Ensemble::new("replay-refuse");
    let (out, _) = replay(&r, &mcap, &[]);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("realtime recording") && err.contains("lockstep"),
        "{err}"
    );

    let ls = Ensemble::new("replay-ls");
    let mcap = record(&ls, None, "1");
    for (args, says) in [
        (vec!["--processes", "plant-sim"], "is the plant"),
        (vec!["--processes", "no-such"], "no process \"no-such\""),
    ] {
        let (out, _) = replay(&r, &mcap, &args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{args:?}: {err}");
        assert!(err.contains(says), "{args:?}: {err}");
    }
    // Another file's processes: the recorded samples name their publishers by place.
    let cfg = ensemble_file(&ls.run_dir, "grasp.toml", &deploy("wind-grasp.toml"));
    let cfg_arg = cfg.display().to_string();
    let (out, _) = replay(&r, &mcap, &["--config", &cfg_arg]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("not the recorded flight's"), "{err}");
    // Anything but the processes under test changed: the recorded samples would not fit.
    let other_rate = deploy("default.toml").replace("\nrate_hz = 100.0", "\nrate_hz = 50.0");
    let cfg = ensemble_file(&ls.run_dir, "rate.toml", &other_rate);
    let cfg_arg = cfg.display().to_string();
    let (out, _) = replay(
        &r,
        &mcap,
        &["--config", &cfg_arg, "--processes", "attitude-ctl"],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("a [[process]] not under test differs"),
        "{err}"
    );
    // The replay's own recording may not be the one replayed (it would be truncated).
    let mcap_arg = mcap.display().to_string();
    let (out, _) = replay(&r, &mcap, &["--out", &mcap_arg]);
    assert_eq!(out.status.code(), Some(2));
    assert!(
        std::fs::metadata(&mcap).unwrap().len() > 10_000,
        "the recording survived"
    );
    // A folder the replay did not make, with files in it, is not written into.
    let foreign = ls.run_dir.join("foreign");
    std::fs::create_dir_all(&foreign).unwrap();
    std::fs::write(foreign.join("notes.txt"), "mine").unwrap();
    let out = Command::new(exe())
        .arg("replay")
        .arg(&mcap)
        .args(["--quiet", "--prefix", &r.prefix, "--dir"])
        .arg(&foreign)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("other files"));
    assert_eq!(
        std::fs::read_to_string(foreign.join("notes.txt")).unwrap(),
        "mine"
    );
    // A file cut short (its recorder killed) is named as such.
    let cut = ls.run_dir.join("cut.mcap");
    let bytes = std::fs::read(&mcap).unwrap();
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let (out, _) = replay(&r, &cut, &[]);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("cut.mcap"));
}
