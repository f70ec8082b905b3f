//! `aerograsp top`, tested as a person uses it: in a terminal (tmux, installed by
//! tools/install-deps), against a running ensemble, reading the screen with `capture-pane` and
//! pressing its keys with `send-keys`.

mod common;

use common::tmux::{rate_in_row, Tmux};
use common::*;
use std::time::Duration;

#[test]
fn top_shows_a_flying_ensemble_sorts_on_s_and_quits_on_q() {
    install_deps();
    let mut e = Ensemble::new("top");
    let args = e.up_args(None, "14", &[]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let (_log, _rx) = spawn_until_ready(&mut e, &args, Duration::from_secs(60));
    let command = format!(
        "{} top --prefix {} --run-dir {} --interval-ms 250; echo top-exited:$?; sleep 30",
        exe(),
        e.prefix,
        e.run_dir.display()
    );
    let tmux = Tmux::start(&e.prefix, &command);

    // Rates a loaded 2-core machine still holds to within a factor of two, once every loop
    // has had a whole second of cycles (the first seconds after the go may read low).
    let processes = [
        ("plant-sim", 500.0..=1500.0),
        ("state-estimator", 250.0..=750.0),
        ("wind-observer", 250.0..=750.0),
        ("position-ctl", 50.0..=150.0),
        ("attitude-ctl", 250.0..=750.0),
    ];
    let (ok, screen) = tmux.wait_for(Duration::from_secs(30), |s| {
        rate_in_row(s, "/imu").is_some_and(|r| (250.0..=750.0).contains(&r))
            && processes
                .iter()
                .all(|(p, ok)| rate_in_row(s, p).is_some_and(|r| ok.contains(&r)))
    });
    assert!(ok, "top never showed every rate in bounds:\n{screen}");
    assert!(screen.contains(&format!("prefix {}", e.prefix)), "{screen}");
    // The hot standby is there as such, beside the active attitude loop.
    assert!(
        screen.contains("standby") && screen.contains("active"),
        "{screen}"
    );
    assert!(screen.contains("µs"), "p99 figures:\n{screen}");
    assert!(screen.contains("swaps and fail-overs"), "{screen}");
    assert!(
        screen.contains("process▼"),
        "sorted by process at first:\n{screen}"
    );

    tmux.keys("s");
    // Sorted by rate: plant-sim's 1 kHz first (read from one whole frame).
    let (ok, screen) = tmux.wait_for(Duration::from_secs(5), |s| {
        s.lines()
            .skip_while(|l| !l.contains("rate▼"))
            .nth(1)
            .is_some_and(|row| row.contains("plant-sim"))
    });
    assert!(ok, "s did not sort by rate, plant-sim first:\n{screen}");

    tmux.keys("q");
    let (ok, screen) = tmux.wait_for(Duration::from_secs(5), |s| s.contains("top-exited:"));
    assert!(ok, "q did not quit:\n{screen}");
    assert!(screen.contains("top-exited:0"), "{screen}");

    // top was an observer: the ensemble flew on and counted nobody as an intruder.
    let status = e.child.as_mut().unwrap().wait().expect("up ends");
    assert!(status.success());
    let s = e.summary();
    assert_eq!(s["supervisor"]["intruders"], serde_json::json!([]), "{s:#}");
}
