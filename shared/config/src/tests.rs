use super::*;

fn with_gains(dir: &Path) {
    write_embedded_gains(dir).expect("write gains");
}

fn tmpdir(tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("aerograsp-config-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).expect("mkdir");
    with_gains(&d);
    d
}

#[test]
fn default_ensemble_validates() {
    let d = tmpdir("default");
    let e = Ensemble::parse(DEFAULT_ENSEMBLE, &d.join("default.toml")).expect("valid");
    assert_eq!(e.plant().timing.rate_hz, 1000.0);
    assert_eq!(e.physics_dt_ns(), 1_000_000);
    assert_eq!(e.processes.len(), 5);
    // At least two variants (AF off and on) for each swappable role; a standby for attitude.
    for role in ["attitude", "position"] {
        let afs: Vec<Option<bool>> = e.variants_of(role).map(|v| v.af).collect();
        assert!(afs.len() >= 2, "{role}: {afs:?}");
        assert!(afs.contains(&Some(true)), "{role}: no AF variant");
        assert!(e.role(role).is_some());
    }
    assert!(e.role("attitude").unwrap().1.standby);
}

#[test]
fn a_variant_changes_af_and_gains_of_the_child_copy_only() {
    let d = tmpdir("variant");
    let mut e = Ensemble::parse(DEFAULT_ENSEMBLE, &d.join("default.toml")).expect("valid");
    let k_before = e.gains().rotation.k_p[0];
    assert!(!e.control.af);
    e.apply_variant("attitude", "hinf-s60-af").expect("variant");
    assert!(e.control.af);
    assert!((e.gains().rotation.k_p[0] - 138.564).abs() < 1e-3);
    assert!((k_before - 228.631).abs() < 1e-3);
    let unknown = e
        .apply_variant("attitude", "nope")
        .expect_err("no such variant");
    assert_eq!(
        unknown,
        UnknownVariant {
            role: "attitude".into(),
            name: "nope".into()
        }
    );
    assert_eq!(
        unknown.to_string(),
        "no variant \"nope\" of role \"attitude\""
    );
}

#[test]
fn role_and_swap_mistakes_name_their_field() {
    let e = error_of(
        &DEFAULT_ENSEMBLE.replace(
            "hover_window_s = 20.0",
            "hover_window_s = 20.0\nswaps = [{ at_s = 5.0, role = \"attitude\", to = \"nope\" }]",
        ),
        "swap-to",
    );
    assert_eq!(e.field, "scenario.swaps[0].to", "{e}");
    let e = error_of(
        &DEFAULT_ENSEMBLE.replace(
            "hover_window_s = 20.0",
            "hover_window_s = 20.0\nswaps = [{ at_s = 5.0, role = \"yaw\", to = \"hinf\" }]",
        ),
        "swap-role",
    );
    assert_eq!(e.field, "scenario.swaps[0].role", "{e}");
    let e = error_of(
        &DEFAULT_ENSEMBLE.replace("role = \"position\"", "role = \"attitude\""),
        "role-twice",
    );
    assert!(e.message.contains("filled twice"), "{e}");
    let e = error_of(
        &DEFAULT_ENSEMBLE.replace("lead_s = 0.1", "lead_s = 0.05").replace(
            "hover_window_s = 20.0",
            "hover_window_s = 20.0\nswaps = [{ at_s = 8.0, role = \"position\", to = \"hinf-af\" }]",
        ),
        "lead",
    );
    assert_eq!(e.field, "swap.lead_s", "{e}");
}

fn error_of(text: &str, tag: &str) -> ConfigError {
    let d = tmpdir(tag);
    Ensemble::parse(text, &d.join("bad.toml")).expect_err("must be refused")
}

#[test]
fn unknown_field_names_line_and_field() {
    let text = DEFAULT_ENSEMBLE.replace("noise = true", "noise = true\nnoize_level = 3");
    let e = error_of(&text, "unknown");
    assert_eq!(e.field, "noize_level");
    let line = text
        .lines()
        .position(|l| l.starts_with("noize_level"))
        .expect("line")
        + 1;
    assert_eq!(e.line, Some(line), "{e}");
}

#[test]
fn negative_rate_names_process_field() {
    let text = DEFAULT_ENSEMBLE.replacen("\nrate_hz = 500.0", "\nrate_hz = -500.0", 1);
    let e = error_of(&text, "neg");
    assert_eq!(e.field, "process[1].rate_hz", "{e}");
    let line = text
        .lines()
        .position(|l| l.starts_with("rate_hz = -500.0"))
        .expect("line")
        + 1;
    assert_eq!(e.line, Some(line), "{e}");
}

#[test]
fn missing_process_is_named() {
    let cut = DEFAULT_ENSEMBLE
        .find("[[process]]\nname = \"attitude-ctl\"")
        .expect("present");
    let e = error_of(&DEFAULT_ENSEMBLE[..cut], "missing");
    assert!(e.message.contains("attitude-ctl"), "{e}");
}

#[test]
fn syntax_error_has_a_line() {
    let text = DEFAULT_ENSEMBLE.replace("seed = 1", "seed = = 1");
    let e = error_of(&text, "syntax");
    let line = text
        .lines()
        .position(|l| l.starts_with("seed = = 1"))
        .expect("line")
        + 1;
    assert_eq!(e.line, Some(line), "{e}");
}

#[test]
fn unreadable_gains_file_is_refused() {
    let text = DEFAULT_ENSEMBLE.replace("gains/hinf-s99-wp4.toml", "gains/nope.toml");
    let e = error_of(&text, "gains");
    assert_eq!(e.field, "ensemble.gains_file");
    assert!(e.line.is_some());
}

#[test]
fn lockstep_requires_whole_ticks() {
    let text = DEFAULT_ENSEMBLE.replacen("\nrate_hz = 100.0", "\nrate_hz = 300.0", 1);
    let e = error_of(&text, "ticks");
    assert!(e.field.ends_with("rate_hz"), "{e}");
}

#[test]
fn every_shipped_ensemble_file_validates() {
    let deploy = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../deploy");
    let mut n = 0;
    for entry in std::fs::read_dir(&deploy).expect("deploy/") {
        let path = entry.expect("entry").path();
        if path.extension().is_some_and(|e| e == "toml") {
            Ensemble::load(&path).unwrap_or_else(|e| panic!("{e}"));
            n += 1;
        }
    }
    assert!(
        n >= 2,
        "expected the default and the fifo profile, found {n}"
    );
}

/// The line (1-based) of the first line of `text` that starts with `prefix`.
fn line_starting(text: &str, prefix: &str) -> usize {
    text.lines()
        .position(|l| l.starts_with(prefix))
        .expect("line")
        + 1
}

#[test]
fn unknown_field_in_a_process_is_refused_with_its_line() {
    // The grouped ProcessConfig is read through the flat ProcessEntry so that this still fails.
    let text = DEFAULT_ENSEMBLE.replace("priority = 85", "priority = 85\nrate_hzz = 3");
    let e = error_of(&text, "unknown-process-field");
    assert_eq!(e.field, "rate_hzz", "{e}");
    assert_eq!(e.line, Some(line_starting(&text, "rate_hzz")), "{e}");
    assert!(e.message.starts_with("unknown field `rate_hzz`"), "{e}");
}

#[test]
fn a_bad_value_in_a_process_keeps_its_line() {
    let text = DEFAULT_ENSEMBLE.replace("priority = 85", "priority = \"high\"");
    let e = error_of(&text, "process-type");
    assert_eq!(e.field, "priority", "{e}");
    assert_eq!(
        e.line,
        Some(line_starting(&text, "priority = \"high\"")),
        "{e}"
    );
}

#[test]
fn process_fields_land_in_their_groups() {
    let d = tmpdir("groups");
    let e = Ensemble::parse(DEFAULT_ENSEMBLE, &d.join("default.toml")).expect("valid");
    let (_, att) = e.role("attitude").expect("attitude");
    assert_eq!(att.timing.trigger.as_deref(), Some("vehicle_state"));
    assert_eq!(att.timing.rate_hz, 500.0);
    assert_eq!(att.timing.budget_ns(), 400_000);
    assert_eq!(att.scheduling.priority, 80);
    assert_eq!(att.supervision.restart, RestartPolicy::OnFailure);
    assert_eq!(att.supervision.max_restarts, 5);
    let (_, pos) = e.role("position").expect("position");
    assert_eq!(pos.timing.phase_ns(), 300_000);
    // Defaults of the groups.
    assert_eq!(pos.supervision.miss_limit, 50);
    assert_eq!(pos.supervision.restart_window_s, 60.0);
    assert_eq!(e.plant().timing.catch_up_cycles, 5);
}

#[test]
fn one_name_rule_for_every_name() {
    for (from, to, field) in [
        (
            "name = \"aerograsp\"",
            "name = \"aero grasp\"",
            "ensemble.name",
        ),
        (
            "name = \"wind-observer\"",
            "name = \"wind/observer\"",
            "process[2].name",
        ),
        ("role = \"position\"", "role = \"\"", "process[3].role"),
        (
            "name = \"hinf-af\"",
            "name = \"hinf:af\"",
            "variant[1].name",
        ),
    ] {
        let e = error_of(&DEFAULT_ENSEMBLE.replacen(from, to, 1), "names");
        assert_eq!(e.field, field, "{e}");
    }
    let long = "x".repeat(49);
    let e = error_of(
        &DEFAULT_ENSEMBLE.replace("name = \"aerograsp\"", &format!("name = \"{long}\"")),
        "long-name",
    );
    assert_eq!(e.field, "ensemble.name", "{e}");
}

#[test]
fn failsafe_section_is_the_control_crates_config() {
    let d = tmpdir("failsafe");
    let text = DEFAULT_ENSEMBLE.replace("hold_s = 0.2", "hold_s = 0.4");
    let e = Ensemble::parse(&text, &d.join("default.toml")).expect("valid");
    let want = aerograsp_control::FailsafeConfig {
        hold_s: 0.4,
        ..Default::default()
    };
    assert_eq!(e.failsafe, want);
    let e = error_of(
        &DEFAULT_ENSEMBLE.replace("descent_rate_mps = 0.5", "descent_rate_mps = 3.5"),
        "failsafe-rate",
    );
    assert_eq!(
        e.to_string().split_once(": ").map(|(_, m)| m),
        Some("failsafe.descent_rate_mps: must be in (0, 3] m/s, got 3.5"),
        "{e}"
    );
}

#[test]
fn field_error_is_one_line() {
    let e = FieldError::new("swap.lead_s", "must be positive, got 0");
    assert_eq!(e.to_string(), "swap.lead_s: must be positive, got 0");
}
