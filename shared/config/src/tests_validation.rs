//! Validation before anything starts: bounded rates, times and ages, stable gains, a bounded
//! duration and `[flight]`; each refusal names its field and line.

use super::*;

fn dir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aerograsp-validation-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("mkdir");
    write_embedded_gains(&d).expect("gains");
    d
}

fn refusal(text: &str, tag: &str) -> ConfigError {
    Ensemble::parse(text, &dir(tag).join("e.toml")).expect_err("must be refused")
}

/// 1-based line of the first line of `text` starting with `start`.
fn line_of(text: &str, start: &str) -> usize {
    text.lines()
        .position(|l| l.starts_with(start))
        .expect(start)
        + 1
}

/// `from` → `to` in the default ensemble is refused at `field`, on the line starting `to`.
fn refused_at(from: &str, to: &str, field: &str, says: &str) {
    assert!(DEFAULT_ENSEMBLE.contains(from), "{from}");
    let text = DEFAULT_ENSEMBLE.replacen(from, to, 1);
    let e = refusal(&text, field);
    assert_eq!(e.field, field, "{e}");
    assert_eq!(
        e.line,
        Some(line_of(&text, to.lines().last().unwrap())),
        "{e}"
    );
    assert!(e.message.contains(says), "{e}");
}

#[test]
fn timeouts_delays_and_windows_are_finite_and_bounded() {
    for (from, to, field) in [
        (
            "shutdown_timeout_s = 3.0",
            "shutdown_timeout_s = 1e20",
            "ensemble.shutdown_timeout_s",
        ),
        (
            "ready_timeout_s = 10.0",
            "ready_timeout_s = 3601.0",
            "ensemble.ready_timeout_s",
        ),
        (
            "restart_window_s = 60.0",
            "restart_window_s = 1e20",
            "process[4].restart_window_s",
        ),
        (
            "restart_delay_s = 0.2",
            "restart_delay_s = inf",
            "process[4].restart_delay_s",
        ),
        (
            "ready_timeout_s = 5.0",
            "ready_timeout_s = 1e20",
            "swap.ready_timeout_s",
        ),
        (
            "retire_after_ms = 200.0",
            "retire_after_ms = 1e20",
            "swap.retire_after_ms",
        ),
        ("hold_s = 0.2", "hold_s = 60.0", "failsafe.hold_s"),
        (
            "hover_window_s = 20.0",
            "hover_window_s = 1e9",
            "scenario.hover_window_s",
        ),
    ] {
        refused_at(from, to, field, "must be in");
    }
    // At the bound is accepted.
    let text =
        DEFAULT_ENSEMBLE.replacen("shutdown_timeout_s = 3.0", "shutdown_timeout_s = 3600.0", 1);
    Ensemble::parse(&text, &dir("at-bound").join("e.toml")).expect("3600 s is allowed");
}

#[test]
fn input_age_and_blends_are_bounded() {
    let text = format!("{DEFAULT_ENSEMBLE}\n[control]\nmax_input_age_ms = 1e12\n");
    let e = refusal(&text, "age");
    assert_eq!(e.field, "control.max_input_age_ms", "{e}");
    assert_eq!(e.line, Some(line_of(&text, "max_input_age_ms")), "{e}");
    assert!(e.message.contains("(0, 250]"), "{e}");
    let text = format!("{DEFAULT_ENSEMBLE}\n[control]\naf_ramp_s = 1e9\n");
    assert_eq!(refusal(&text, "ramp").field, "control.af_ramp_s");
}

#[test]
fn each_service_runs_within_its_rate_bounds() {
    // The attitude loop at 0.1 Hz (its period is still a whole number of physics ticks).
    refused_at(
        "trigger = \"vehicle_state\"              # runs on each new state estimate (real time)\nrate_hz = 500.0",
        "trigger = \"vehicle_state\"              # runs on each new state estimate (real time)\nrate_hz = 0.1",
        "process[4].rate_hz",
        "attitude-ctl runs at 100–2000 Hz, got 0.1",
    );
    refused_at(
        // The position loop's own line (not `mocap_rate_hz = 100.0`).
        "\nrate_hz = 100.0",
        "\nrate_hz = 10.0",
        "process[3].rate_hz",
        "position-ctl runs at 20–1000 Hz",
    );
    for kind in ServiceKind::ALL {
        let (lo, hi) = kind.rate_bounds_hz();
        assert!(lo > 0.0 && lo < hi && hi <= 10_000.0, "{kind:?}");
    }
}

#[test]
fn a_budget_is_at_most_one_period() {
    refused_at(
        "budget_us = 1000.0",
        "budget_us = 20000.0",
        "process[3].budget_us",
        "one period",
    );
}

/// The default gains file with every gain ×`k` (K and the per-axis gains agree, as the gains
/// file's own check requires), written as `name` beside the ensemble.
fn scaled_gains(d: &Path, name: &str, k: f64) {
    let mut g: toml::Value = toml::from_str(DEFAULT_GAINS).expect("gains");
    let scale = |v: &mut toml::Value| {
        if let Some(x) = v.as_float() {
            *v = toml::Value::Float(x * k);
        }
    };
    for row in g["K"].as_array_mut().expect("K") {
        row.as_array_mut().expect("row").iter_mut().for_each(scale);
    }
    for group in ["translation", "rotation"] {
        for key in ["k_p", "k_d"] {
            g[group][key]
                .as_array_mut()
                .expect("gains")
                .iter_mut()
                .for_each(scale);
        }
    }
    std::fs::write(d.join(name), toml::to_string(&g).expect("toml")).expect("write");
}

#[test]
fn gains_whose_discrete_loop_is_unstable_are_refused_naming_the_file_and_field() {
    let d = dir("x1000");
    scaled_gains(&d, "x1000.toml", 1000.0);
    let text = DEFAULT_ENSEMBLE.replace("gains/hinf-s99-wp4.toml\"", "x1000.toml\"");
    let e = Ensemble::parse(&text, &d.join("e.toml")).expect_err("×1000 gains");
    assert_eq!(e.field, "ensemble.gains_file", "{e}");
    assert_eq!(e.line, Some(line_of(&text, "gains_file")), "{e}");
    let gains_text = std::fs::read_to_string(d.join("x1000.toml")).unwrap();
    let k_p_line = locate::line_of_path(&gains_text, "translation.k_p").unwrap();
    assert!(
        e.message.starts_with(&format!(
            "x1000.toml:{k_p_line}: translation.k_p/k_d[0] unstable in position-ctl"
        )),
        "{e}"
    );
    assert!(e.message.contains("spectral radius"), "{e}");
    // A variant's gains file is judged by its role's law and rate only.
    let text = DEFAULT_ENSEMBLE.replacen(
        "gains_file = \"gains/hinf-s60-wp4.toml\"",
        "gains_file = \"x1000.toml\"",
        1,
    );
    let e = Ensemble::parse(&text, &d.join("e.toml")).expect_err("variant ×1000");
    assert_eq!(e.field, "variant[2].gains_file", "{e}");
    assert!(
        e.message
            .contains("rotation.k_p/k_d[0] unstable in attitude-ctl"),
        "{e}"
    );
    // ×2 is still stable at these rates.
    scaled_gains(&d, "x2.toml", 2.0);
    let text = DEFAULT_ENSEMBLE.replace("gains/hinf-s99-wp4.toml\"", "x2.toml\"");
    Ensemble::parse(&text, &d.join("e.toml")).expect("×2 gains are stable");
}

#[test]
fn a_recorded_run_is_bounded_by_the_trace_it_keeps_in_memory() {
    // 1e6 s: within the 30-day bound of any run, beyond what a recorded trace may hold.
    let text = DEFAULT_ENSEMBLE
        .replacen("duration_s = 0.0", "duration_s = 1e6", 1)
        .replacen("[scenario]\n", "[scenario]\nrecord_trace = true\n", 1);
    let e = refusal(&text, "trace");
    assert_eq!(e.field, "ensemble.duration_s", "{e}");
    assert!(e.message.contains("at most 10800 s"), "{e}");
    let e = Ensemble::parse(
        &text.replacen("duration_s = 1e6", "duration_s = 60.0", 1),
        &dir("t60").join("e.toml"),
    )
    .expect("60 s");
    assert!(e.check_duration(10_800.0).is_ok() && e.check_duration(1e7).is_err());
    assert!(e.check_duration(f64::NAN).is_err());
    refused_at(
        "duration_s = 0.0",
        "duration_s = 1e20",
        "ensemble.duration_s",
        "must be in",
    );
}

#[test]
fn the_flight_section_defaults_and_refuses_a_nonsense_bound() {
    let e = Ensemble::parse(DEFAULT_ENSEMBLE, &dir("flight").join("e.toml")).expect("valid");
    assert_eq!(e.flight.max_error_m, 0.5);
    let text = format!("{DEFAULT_ENSEMBLE}\n[flight]\nmax_error_m = -1.0\n");
    let err = refusal(&text, "flight-neg");
    assert_eq!(err.field, "flight.max_error_m", "{err}");
    assert_eq!(err.line, Some(line_of(&text, "max_error_m")), "{err}");
}

/// The MAVLink loopback file with `from` → `to` is refused at `field`, saying `says`.
fn mavlink_refused(from: &str, to: &str, field: &str, says: &str) {
    let base = include_str!("../../../deploy/mavlink-loopback.toml");
    assert!(base.contains(from), "{from}");
    let text = base.replacen(from, to, 1);
    let e = refusal(&text, "mavlink");
    assert_eq!(e.field, field, "{e}");
    assert!(e.message.contains(says), "{e}");
}

#[test]
fn the_shipped_mavlink_loopback_file_validates() {
    let text = include_str!("../../../deploy/mavlink-loopback.toml");
    let ens = Ensemble::parse(text, &dir("mavlink-ok").join("e.toml")).expect("valid");
    assert!(ens.sensors_from_bridge());
    assert!(
        ens.check_mode(Mode::Lockstep).is_err(),
        "--mode lockstep is refused too"
    );
}

#[test]
fn the_two_ends_of_a_mavlink_loopback_must_be_able_to_talk() {
    mavlink_refused(
        "url = \"udpout:127.0.0.1:14560\"",
        "url = \"udpin:127.0.0.1:14561\"",
        "mavlink.url",
        "udpout",
    );
    mavlink_refused(
        "target_system = 1 ",
        "target_system = 2 ",
        "mavlink.target_system",
        "expects autopilot 2/1",
    );
    mavlink_refused(
        "thrust_full_n = 0.0                    # 0: the vehicle's",
        "thrust_full_n = 150.0 # 0: the vehicle's",
        "mavlink.thrust_full_n",
        "scale thrust differently",
    );
    mavlink_refused(
        "heartbeat_rate_hz = 5.0 ",
        "heartbeat_rate_hz = 1.0 ",
        "mavlink.link_timeout_s",
        "fewer than two",
    );
    mavlink_refused(
        "component_id = 191 ",
        "component_id = 1 ",
        "mavlink.target_component",
        "the bridge's own",
    );
    mavlink_refused(
        "rate_hz = 1000.0                       # polls the link",
        "rate_hz = 250.0 # polls the link",
        "process",
        "cannot relay the IMU",
    );
}

/// The loopback file with the bridge on `bridge` and mavlink-sim on `sim`.
fn mavlink_on(bridge: &str, sim: &str) -> String {
    include_str!("../../../deploy/mavlink-loopback.toml")
        .replacen(
            "url = \"udpout:127.0.0.1:14560\"",
            &format!("url = \"{bridge}\""),
            1,
        )
        .replacen(
            "url = \"udpin:127.0.0.1:14560\"",
            &format!("url = \"{sim}\""),
            1,
        )
}

#[test]
fn mavlink_sim_on_a_serial_port_wants_the_bridge_on_the_other_end_of_the_line() {
    let text = mavlink_on("serial:/dev/pts/7:921600", "serial:/dev/pts/8:921600");
    Ensemble::parse(&text, &dir("mavlink-serial-ok").join("e.toml")).expect("valid");
    for (bridge, sim) in [
        // The same tty is not a line between two ends.
        ("serial:/dev/pts/7:921600", "serial:/dev/pts/7:921600"),
        ("udpout:127.0.0.1:14560", "serial:/dev/pts/8:921600"),
        ("serial:/dev/pts/7:921600", "udpin:127.0.0.1:14560"),
    ] {
        let e = refusal(&mavlink_on(bridge, sim), "mavlink-serial");
        assert_eq!(e.field, "mavlink.url", "{bridge} {sim}: {e}");
    }
    let e = refusal(
        &mavlink_on("udpin:127.0.0.1:14561", "udpout:127.0.0.1:14560"),
        "mavlink-serial",
    );
    assert_eq!(e.field, "mavlink_sim.url", "{e}");
    assert!(e.message.contains("serial:PATH:BAUD"), "{e}");
    let e = refusal(
        &mavlink_on("serial:/dev/pts/7:921600", "serial:/dev/pts/8:1234"),
        "mavlink-serial",
    );
    assert_eq!(e.field, "mavlink_sim.url", "{e}");
    assert!(e.message.contains("not a standard baud rate"), "{e}");
}

const ZENOH_ENSEMBLE: &str = include_str!("../../../deploy/zenoh.toml");

/// deploy/zenoh.toml with `from` → `to` is refused at `field`, on the line starting `to`,
/// saying `says`.
fn zenoh_refused(from: &str, to: &str, field: &str, says: &str) {
    assert!(ZENOH_ENSEMBLE.contains(from), "{from}");
    let text = ZENOH_ENSEMBLE.replacen(from, to, 1);
    let e = refusal(&text, "zenoh");
    assert_eq!(e.field, field, "{e}");
    assert!(e.message.contains(says), "{e}");
    assert_eq!(e.line, Some(line_of(&text, to)), "{e}");
}

#[test]
fn the_shipped_zenoh_file_is_the_default_ensemble_plus_the_ground_link() {
    let d = dir("zenoh-ok");
    let z = Ensemble::parse(ZENOH_ENSEMBLE, &d.join("z.toml")).expect("valid");
    let base = Ensemble::parse(DEFAULT_ENSEMBLE, &d.join("d.toml")).expect("valid");
    let zc = z.zenoh.as_ref().expect("[zenoh]");
    assert!(base.zenoh.is_none());
    assert_eq!(zc.endpoint, "tcp/127.0.0.1:7447");
    assert_eq!(zc.streams(), vec![("vehicle_state".to_string(), 50.0)]);
    for t in ["status", "swaps", "failovers", "summary"] {
        assert!(zc.publishes(t), "{t}");
    }
    // Everything above [zenoh] is deploy/default.toml as it is, but the name.
    let above = ZENOH_ENSEMBLE.split("\n[zenoh]").next().unwrap();
    let body = |t: &str| {
        t.lines()
            .filter(|l| !l.starts_with('#'))
            .map(|l| l.replace("name = \"aerograsp-zenoh\"", "name = \"aerograsp\""))
            .collect::<Vec<_>>()
            .join("\n")
            .trim()
            .to_string()
    };
    assert_eq!(body(above), body(DEFAULT_ENSEMBLE));
}

#[test]
fn a_ground_link_that_could_not_work_is_refused_where_it_is_written() {
    zenoh_refused(
        "endpoint = \"tcp/127.0.0.1:7447\"",
        "endpoint = \"udp/127.0.0.1:7447\"",
        "zenoh.endpoint",
        "only TCP",
    );
    zenoh_refused(
        "endpoint = \"tcp/127.0.0.1:7447\"",
        "endpoint = \"tcp/127.0.0.1:74470\"",
        "zenoh.endpoint",
        "not a port",
    );
    zenoh_refused(
        "connect = []",
        "connect = [\"tcp/10.0.0.1\"]",
        "zenoh.connect[0]",
        "no :PORT",
    );
    zenoh_refused(
        "topics = [\"status\", \"vehicle_state\", \"swaps\", \"failovers\", \"summary\"]",
        "topics = [\"status\", \"vehicle_stat\"]",
        "zenoh.topics[1]",
        "not a topic the bridge publishes",
    );
    zenoh_refused(
        "topics = [\"status\", \"vehicle_state\", \"swaps\", \"failovers\", \"summary\"]",
        "topics = [\"status\", \"vehicle_state\", \"status\"]",
        "zenoh.topics[2]",
        "listed twice",
    );
    zenoh_refused(
        "rate_hz = { vehicle_state = 50.0 }",
        "rate_hz = { vehicle_state = 5000.0 }",
        "zenoh.rate_hz.vehicle_state",
        "(0, 1000] Hz",
    );
    zenoh_refused(
        "rate_hz = { vehicle_state = 50.0 }",
        "rate_hz = { vehicle_state = 50.0, imu = 100.0 }",
        "zenoh.rate_hz.imu",
        "not in zenoh.topics",
    );
    zenoh_refused(
        "status_period_s = 0.5",
        "status_period_s = 0.0",
        "zenoh.status_period_s",
        "[0.2, 60] s",
    );
    // The run's own control token never travels beyond loopback.
    let text = ZENOH_ENSEMBLE.replacen("tcp/127.0.0.1:7447\"", "tcp/0.0.0.0:7447\"", 1);
    let e = refusal(&text, "zenoh-open");
    assert_eq!(e.field, "zenoh.token_file", "{e}");
    assert!(e.message.contains("not loopback"), "{e}");
    assert_eq!(e.line, Some(line_of(&text, "token_file")), "{e}");
    let text = ZENOH_ENSEMBLE
        .replacen("tcp/127.0.0.1:7447\"", "tcp/0.0.0.0:7447\"", 1)
        .replacen("allow_swap = true", "allow_swap = false", 1);
    Ensemble::parse(&text, &dir("zenoh-noswap").join("e.toml")).expect("no swaps: fine");
    // A minimal section: topics without rates get 50 Hz each.
    let text = ZENOH_ENSEMBLE
        .replacen("rate_hz = { vehicle_state = 50.0 }", "", 1)
        .replacen(
            "topics = [\"status\", \"vehicle_state\", \"swaps\", \"failovers\", \"summary\"]",
            "topics = [\"status\", \"imu\"]",
            1,
        );
    let ens = Ensemble::parse(&text, &dir("zenoh-min").join("e.toml")).expect("minimal: fine");
    assert_eq!(
        ens.zenoh.unwrap().streams(),
        vec![("imu".to_string(), 50.0)]
    );
    // A typo is an unknown field.
    let text = ZENOH_ENSEMBLE.replacen("allow_swap = true", "alow_swap = true", 1);
    let e = refusal(&text, "zenoh-typo");
    assert!(e.message.contains("alow_swap"), "{e}");
}

/// The MAVLink loopback file without its state-estimator, flying on the autopilot's estimate.
fn on_the_autopilots_estimate(estimate_rate_hz: &str) -> String {
    let base = include_str!("../../../deploy/mavlink-loopback.toml")
        .replace("use_autopilot_ekf = false", "use_autopilot_ekf = true")
        .replace(
            "estimate_rate_hz = 50.0",
            &format!("estimate_rate_hz = {estimate_rate_hz}"),
        );
    let at = base.find("name = \"state-estimator\"").unwrap();
    let start = base[..at].rfind("[[process]]").unwrap();
    let end = at + base[at..].find("\n[").unwrap() + 1;
    format!("{}{}", &base[..start], &base[end..])
}

#[test]
fn the_bridges_loops_must_be_able_to_close() {
    // The autopilot's estimate must come at least as often as the position loop runs.
    let ok = on_the_autopilots_estimate("100.0");
    Ensemble::parse(&ok, &dir("ekf-ok").join("e.toml")).expect("valid");
    let slow = on_the_autopilots_estimate("50.0");
    let e = refusal(&slow, "ekf-slow");
    assert_eq!(e.field, "mavlink_sim.estimate_rate_hz", "{e}");
    assert!(e.message.contains("at least at 100 Hz"), "{e}");
    // With the estimator still there, the flag names the conflict.
    let both = include_str!("../../../deploy/mavlink-loopback.toml")
        .replace("use_autopilot_ekf = false", "use_autopilot_ekf = true");
    let e = refusal(&both, "ekf-both");
    assert_eq!(e.field, "mavlink.use_autopilot_ekf", "{e}");
    // The body-rate outer loop: the gains file's k_p/k_d (about 9 rad/s per rad) at 100 Hz is
    // fine; 40 rad/s per rad is 0.4 per period, refused, and so is a gain from a file that
    // would give it.
    let rates = include_str!("../../../deploy/mavlink-loopback.toml")
        .replace("setpoint = \"attitude\"", "setpoint = \"body_rate\"");
    Ensemble::parse(&rates, &dir("rates-ok").join("e.toml")).expect("valid");
    let fast = rates.replace(
        "attitude_gain_per_s = [0.0, 0.0, 0.0]",
        "attitude_gain_per_s = [40.0, 0.0, 0.0]",
    );
    let e = refusal(&fast, "rates-fast");
    assert_eq!(e.field, "mavlink.attitude_gain_per_s", "{e}");
    assert!(e.message.contains("0.40 per period"), "{e}");
    let slow_loop = rates.replace(
        "rate_hz = 100.0\nbudget_us = 1000.0",
        "rate_hz = 25.0\nbudget_us = 1000.0",
    );
    assert_ne!(slow_loop, rates, "the position loop's rate");
    let e = refusal(&slow_loop, "rates-slow-loop");
    assert_eq!(e.field, "mavlink.attitude_gain_per_s", "{e}");
}

#[test]
fn the_idle_state_request_is_bounded_and_the_realtime_files_hold_it_at_zero() {
    refused_at(
        "lock_memory = false",
        "lock_memory = false\ncpu_dma_latency_us = 1000001",
        "realtime.cpu_dma_latency_us",
        "above the 1000000",
    );
    // Not a number of µs at all: the parser's refusal, on its line.
    let text = DEFAULT_ENSEMBLE.replacen(
        "lock_memory = false",
        "lock_memory = false\ncpu_dma_latency_us = -1",
        1,
    );
    let e = refusal(&text, "dma-negative");
    assert_eq!(e.line, Some(line_of(&text, "cpu_dma_latency_us")), "{e}");
    let text = DEFAULT_ENSEMBLE.replacen(
        "lock_memory = false",
        "lock_memory = false\ncpu_dma_latency_us = 1000000",
        1,
    );
    let ens = Ensemble::parse(&text, &dir("dma-bound").join("e.toml")).expect("at the bound");
    assert_eq!(ens.realtime.cpu_dma_latency_us, Some(1_000_000));
    // The default ensemble leaves the machine's idle policy alone; the SCHED_FIFO files ask
    // for polling idle CPUs.
    assert_eq!(
        Ensemble::parse(DEFAULT_ENSEMBLE, &dir("dma-default").join("e.toml"))
            .unwrap()
            .realtime
            .cpu_dma_latency_us,
        None
    );
    for file in ["realtime-fifo.toml", "realtime-chain.toml"] {
        let path = Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../../deploy")
            .join(file);
        let ens = Ensemble::load(&path).unwrap_or_else(|e| panic!("{file}: {e}"));
        assert_eq!(ens.realtime.cpu_dma_latency_us, Some(0), "{file}");
    }
}
