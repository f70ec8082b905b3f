//! Synthetic traces with known statistics through the whole library: trace files, summaries, the
//! Figure 9 table and the PNG plots.

use std::collections::BTreeSet;
use std::f64::consts::PI;
use std::path::PathBuf;

use aerograsp_experiment::{
    plot_position, plot_wind, plot_workspace, summarise, table, ExperimentError, OmegaBounds,
    Trace, TraceInfo, TraceSample, TraceWriter, Window, FIG10_FILE, FIG7_FILE, FIG8_FILE,
};

const FS: f64 = 100.0;
const GRASP_POSE: [f64; 3] = [0.521, 0.0, 0.278];

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol * (1.0 + b.abs())
}

macro_rules! assert_close {
    ($a:expr, $b:expr, $tol:expr) => {{
        let (a, b) = ($a, $b);
        assert!(close(a, b, $tol), "{} = {a}, expected {b}", stringify!($a));
    }};
}

/// A scratch directory unique to this process and test, removed on drop.
struct Scratch(PathBuf);

impl Scratch {
    fn new(name: &str) -> Self {
        let dir = std::env::temp_dir().join(format!(
            "aerograsp-experiment-{}-{name}",
            std::process::id()
        ));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).expect("create scratch dir");
        Scratch(dir)
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// `n` samples at 100 Hz from t = 0, built by `f(k, t, sample)`.
fn trace(af: bool, n: usize, f: impl Fn(usize, f64, &mut TraceSample)) -> Trace {
    let samples = (0..n)
        .map(|k| {
            let t = k as f64 / FS;
            let mut s = TraceSample {
                t_s: t,
                position_error_m: [0.0; 3],
                yaw_error_rad: 0.0,
                wind_mps: [6.54, 0.0, 0.0],
                target_body_m: GRASP_POSE,
                target_in_workspace: true,
                grasp_phase: "approach".to_owned(),
                grasp_fail_reason: String::new(),
                held: false,
                attitude_euler_rad: None,
                joints_rad: None,
            };
            f(k, t, &mut s);
            s
        })
        .collect();
    Trace {
        af,
        seed: 7,
        latency_ms: 30.0,
        wind_axis: [1.0, 0.0, 0.0],
        samples,
    }
}

/// x: 0.2 + 0.05 sin (never crosses 0), y: 0.05 sin (crosses 0), z: −0.03, yaw: 0.01 sin, 0.5 Hz.
fn sinusoid_trace() -> Trace {
    trace(false, 10_000, |_, t, s| {
        let sn = (2.0 * PI * 0.5 * t).sin();
        s.position_error_m = [0.2 + 0.05 * sn, 0.05 * sn, -0.03];
        s.yaw_error_rad = 0.01 * sn;
    })
}

/// 40 whole periods of 0.5 Hz: samples 1000..=8999.
const SINE_WINDOW: Window = Window {
    t0_s: 10.0,
    t1_s: 89.99,
};

#[test]
fn sinusoid_plus_offset_gives_known_error_statistics() {
    let s = summarise(&sinusoid_trace(), SINE_WINDOW, None, false).expect("summary");
    assert_eq!(s.samples, 8000);
    let p = &s.position_error_m;
    // x = c + A sin with c > A: |e| = e.
    assert_close!(p.mean_abs[0], 0.2, 1e-9);
    assert_close!(p.std_abs[0], 0.05 / 2f64.sqrt(), 1e-6);
    assert_close!(p.rms[0], (0.04f64 + 0.05 * 0.05 / 2.0).sqrt(), 1e-6);
    assert_close!(p.max[0], 0.25, 1e-9);
    assert_close!(p.mean[0], 0.2, 1e-9);
    // y = A sin: mean |e| = 2A/π, std |e| = A √(1/2 − 4/π²).
    let a = 0.05;
    assert_close!(p.mean_abs[1], 2.0 * a / PI, 1e-4);
    assert_close!(p.std_abs[1], a * (0.5 - 4.0 / (PI * PI)).sqrt(), 1e-3);
    assert_close!(p.rms[1], a / 2f64.sqrt(), 1e-6);
    assert!(p.mean[1].abs() < 1e-12);
    // z constant.
    assert_close!(p.mean_abs[2], 0.03, 1e-12);
    assert!(p.std_abs[2] < 1e-12);
    assert_close!(p.max[2], 0.03, 1e-12);
    assert_close!(p.mean[2], -0.03, 1e-12);
    assert_close!(s.yaw_error_rad.mean_abs, 2.0 * 0.01 / PI, 1e-4);
    assert_close!(
        s.yaw_error_rad.std_abs,
        0.01 * (0.5 - 4.0 / (PI * PI)).sqrt(),
        1e-3
    );
    // Wind axis north: along = x, cross = y.
    let along = s.along_wind.expect("along");
    let cross = s.cross_wind.expect("cross");
    assert_close!(along.mean_abs, p.mean_abs[0], 1e-12);
    assert_close!(cross.mean_abs, p.mean_abs[1], 1e-12);
    // |e_xy| ≥ 0.15 m always.
    assert_eq!(s.horizontal_within_0p1m_fraction, 0.0);
    // Constant wind.
    assert_close!(s.wind_mean_mps, 6.54, 1e-12);
    assert!(s.wind_std_mps < 1e-9);
    assert_eq!(s.fan_cycles_detected, 0);
}

#[test]
fn along_and_cross_wind_follow_the_wind_axis() {
    let mut t = sinusoid_trace();
    // Wind blowing east: along = e_y, cross (right of downwind, i.e. south) = −e_x.
    t.wind_axis = [0.0, 3.0, 0.5];
    let s = summarise(&t, SINE_WINDOW, None, false).expect("summary");
    let (along, cross) = (s.along_wind.expect("along"), s.cross_wind.expect("cross"));
    assert_close!(along.mean_abs, s.position_error_m.mean_abs[1], 1e-12);
    assert_close!(cross.mean, -s.position_error_m.mean[0], 1e-12);
    assert_close!(cross.rms, s.position_error_m.rms[0], 1e-12);
    // A vertical wind axis has no horizontal split.
    t.wind_axis = [0.0, 0.0, 1.0];
    let s = summarise(&t, SINE_WINDOW, None, false).expect("summary");
    assert!(s.along_wind.is_none() && s.cross_wind.is_none());
}

#[test]
fn square_wave_inside_outside_gives_fraction_and_exits() {
    // 2 s inside, 1 s outside, 10 periods.
    let t = trace(false, 3000, |k, _, s| {
        s.target_in_workspace = k % 300 < 200;
    });
    let s = summarise(&t, Window::new(0.0, 29.99), None, false).expect("summary");
    assert_eq!(s.samples, 3000);
    assert_close!(s.target_in_workspace_fraction, 2.0 / 3.0, 1e-12);
    assert_eq!(s.workspace_exits, 10);
    // Starting outside: 2 s outside, 1 s inside: exits at the end of each inside phase but the last.
    let t = trace(false, 3000, |k, _, s| {
        s.target_in_workspace = k % 300 >= 200;
    });
    let s = summarise(&t, Window::new(0.0, 29.99), None, false).expect("summary");
    assert_close!(s.target_in_workspace_fraction, 1.0 / 3.0, 1e-12);
    assert_eq!(s.workspace_exits, 9);
}

/// Wind m − A sin(2π t/10) over 100 s: rises through the mean at 5, 15, ..., 95 s. The target is
/// outside Ω for 1 s after each rise in odd cycles only.
fn fan_trace() -> Trace {
    trace(true, 10_000, |_, t, s| {
        s.wind_mps = [6.54 - 1.5 * (2.0 * PI * t / 10.0).sin(), 0.0, 0.0];
        let cycle = ((t - 5.0) / 10.0).floor();
        let phase = t - 5.0 - 10.0 * cycle;
        s.target_in_workspace = !(cycle >= 0.0 && cycle as i64 % 2 == 1 && phase < 1.0);
    })
}

#[test]
fn fan_cycles_are_counted_or_taken_as_given() {
    let t = fan_trace();
    let w = Window::new(0.0, 99.99);
    let s = summarise(&t, w, None, true).expect("summary");
    assert_eq!(s.fan_cycles_detected, 10);
    assert_eq!(s.fan_cycles, 10);
    assert_eq!(s.fan_cycles_with_target_outside, 5);
    assert_eq!(s.workspace_exits, 5);
    assert!(s.grasp_succeeded);
    let s = summarise(&t, w, Some(7), true).expect("summary");
    assert_eq!(s.fan_cycles, 7);
    assert_eq!(s.fan_cycles_detected, 10);
    let rises = aerograsp_experiment::fan_rising_crossings(
        &t.samples.iter().map(|s| s.t_s).collect::<Vec<_>>(),
        &aerograsp_experiment::wind_speed(&t.samples),
    );
    for (i, r) in rises.iter().enumerate() {
        assert!(
            (r - (5.0 + 10.0 * i as f64)).abs() <= 0.011,
            "rise {i} at {r}"
        );
    }
    // Turbulence well inside the hysteresis band on a steady level is not a cycle.
    let t = trace(true, 2000, |k, _, s| {
        let level = if k < 1000 { 5.0 } else { 8.0 };
        s.wind_mps = [level + 0.2 * ((k * 37 % 11) as f64 - 5.0) / 5.0, 0.0, 0.0];
    });
    let s = summarise(&t, Window::new(0.0, 20.0), None, true).expect("summary");
    assert_eq!(s.fan_cycles_detected, 1);
}

#[test]
fn sine_wind_at_0p3_hz_lies_below_0p9_hz() {
    // 30 whole periods over 10 000 samples (not a power of two: the Bluestein path).
    let t = trace(true, 10_000, |_, t, s| {
        s.wind_mps = [6.54 + 1.5 * (2.0 * PI * 0.3 * t).sin(), 0.0, 0.0];
    });
    let s = summarise(&t, Window::new(0.0, 100.0), None, true).expect("summary");
    assert!(
        s.wind_variance_below_0p9hz > 0.999,
        "{}",
        s.wind_variance_below_0p9hz
    );
    assert_close!(s.wind_spectrum_peak_hz, 0.3, 1e-9);
    assert_close!(s.wind_mean_mps, 6.54, 1e-9);
    assert_close!(s.wind_std_mps, 1.5 / 2f64.sqrt(), 1e-6);
    // And a 3 Hz wind has almost none of its variance below 0.9 Hz.
    let t = trace(true, 10_000, |_, t, s| {
        s.wind_mps = [0.0, 6.54 + 1.5 * (2.0 * PI * 3.0 * t).sin(), 0.0];
    });
    let s = summarise(&t, Window::new(0.0, 100.0), None, true).expect("summary");
    assert!(s.wind_variance_below_0p9hz < 1e-6);
    assert_close!(s.wind_spectrum_peak_hz, 3.0, 1e-9);
}

#[test]
fn summary_json_has_exactly_the_documented_keys() {
    let s = summarise(&sinusoid_trace(), SINE_WINDOW, Some(30), false).expect("summary");
    let v = serde_json::to_value(&s).expect("json");
    let keys = |v: &serde_json::Value| -> BTreeSet<String> {
        v.as_object()
            .expect("object")
            .keys()
            .cloned()
            .collect::<BTreeSet<_>>()
    };
    let required = [
        "af",
        "seed",
        "wind_axis",
        "latency_ms",
        "position_error_m",
        "yaw_error_rad",
        "target_in_workspace_fraction",
        "workspace_exits",
        "fan_cycles",
        "grasp_succeeded",
        "wind_mean_mps",
        "wind_std_mps",
    ];
    let extra = [
        "window_s",
        "samples",
        "along_wind",
        "cross_wind",
        "horizontal_within_0p1m_fraction",
        "fan_cycles_detected",
        "fan_cycles_with_target_outside",
        "wind_variance_below_0p9hz",
        "wind_spectrum_peak_hz",
    ];
    let expected: BTreeSet<String> = required
        .iter()
        .chain(&extra)
        .map(|k| k.to_string())
        .collect();
    assert_eq!(keys(&v), expected);
    let stat_keys: BTreeSet<String> = ["mean_abs", "std_abs", "rms", "max", "mean"]
        .iter()
        .map(|k| k.to_string())
        .collect();
    assert_eq!(keys(&v["position_error_m"]), stat_keys);
    for k in ["mean_abs", "std_abs", "rms", "max"] {
        let arr = v["position_error_m"][k].as_array().expect("array");
        assert_eq!(arr.len(), 3);
        assert!(arr.iter().all(|x| x.is_f64()));
    }
    assert_eq!(keys(&v["yaw_error_rad"]), stat_keys);
    assert_eq!(keys(&v["along_wind"]), stat_keys);
    assert_eq!(v["fan_cycles"], 30);
    assert_eq!(v["af"], false);
    assert_eq!(v["seed"], 7);
    // And back.
    let back: aerograsp_experiment::ArmSummary = serde_json::from_value(v).expect("parse back");
    assert_eq!(back.fan_cycles, 30);
}

#[test]
fn table_has_the_figure_9_rows_and_ratios() {
    let without = summarise(&sinusoid_trace(), SINE_WINDOW, None, false).expect("summary");
    let mut t = sinusoid_trace();
    t.af = true;
    for s in &mut t.samples {
        for e in &mut s.position_error_m {
            *e *= 0.1;
        }
        s.yaw_error_rad *= 0.5;
    }
    let with = summarise(&t, SINE_WINDOW, None, true).expect("summary");
    let text = table(&without, &with);
    let row = |name: &str| {
        text.lines()
            .find(|l| l.starts_with(name))
            .unwrap_or_else(|| panic!("no row {name} in\n{text}"))
            .to_owned()
    };
    for name in [
        "x (mm)",
        "y (mm)",
        "z (mm)",
        "ψ (deg)",
        "along-wind",
        "cross-wind",
    ] {
        row(name);
    }
    // x: 200 mm → 20 mm, ratio 0.100 on both mean and std.
    let x = row("x (mm)");
    assert!(x.contains("200.00") && x.contains("20.00"), "{x}");
    assert_eq!(x.matches("0.100").count(), 2, "{x}");
    assert_eq!(row("ψ (deg)").matches("0.500").count(), 2);
    assert!(text.contains("mean|e| noAF") && text.contains("std|e| AF"));
    assert!(text.contains("failed → succeeded"), "{text}");
}

fn png_size(path: &std::path::Path) -> (u32, u32) {
    let bytes = std::fs::read(path).expect("read png");
    assert_eq!(
        bytes.get(..8),
        Some(&[0x89, b'P', b'N', b'G', 0x0D, 0x0A, 0x1A, 0x0A][..]),
        "{} is not a PNG",
        path.display()
    );
    assert_eq!(bytes.get(12..16), Some(&b"IHDR"[..]));
    let be = |r: std::ops::Range<usize>| u32::from_be_bytes(bytes[r].try_into().expect("4 bytes"));
    (be(16..20), be(20..24))
}

#[test]
fn plots_are_valid_pngs() {
    let dir = Scratch::new("plots");
    let without = trace(false, 3000, |_, t, s| {
        let sn = (2.0 * PI * 0.1 * t).sin();
        s.position_error_m = [0.19 + 0.06 * sn, 0.02 * sn, -0.01 * sn];
        s.yaw_error_rad = 0.03 * sn;
        s.wind_mps = [6.54 + 1.5 * sn + 0.2 * (2.0 * PI * 2.0 * t).sin(), 0.3, 0.0];
        s.target_body_m = [0.521 - 0.19 - 0.06 * sn, 0.0, 0.278];
        s.target_in_workspace = OmegaBounds::paper().contains(s.target_body_m);
    });
    let with = trace(true, 3000, |_, t, s| {
        let sn = (2.0 * PI * 0.1 * t).sin();
        s.position_error_m = [0.011 + 0.01 * sn, 0.02 * sn, -0.01 * sn];
        s.yaw_error_rad = 0.015 * sn;
        s.target_body_m = [0.521 - 0.011 - 0.01 * sn, 0.0, 0.278];
    });
    let p8 = plot_position(&dir.0, &[&without, &with]).expect("fig 8");
    let p10 = plot_workspace(&dir.0, &[&without, &with], OmegaBounds::paper()).expect("fig 10");
    let p7 = plot_wind(&dir.0, &without).expect("fig 7");
    assert_eq!(p8, dir.0.join(FIG8_FILE));
    assert_eq!(p10, dir.0.join(FIG10_FILE));
    assert_eq!(p7, dir.0.join(FIG7_FILE));
    for p in [&p8, &p10, &p7] {
        let (w, h) = png_size(p);
        assert!(w >= 800 && h >= 600, "{}: {w}x{h}", p.display());
    }
    // Nothing to plot is an error, not an empty picture.
    let empty = trace(true, 0, |_, _, _| {});
    assert!(matches!(
        plot_position(&dir.0, &[&empty]),
        Err(ExperimentError::Plot { .. })
    ));
}

#[test]
fn trace_files_round_trip_and_bad_files_are_reported() {
    let dir = Scratch::new("files");
    let mut t = fan_trace();
    t.samples.truncate(500);
    t.samples[100].grasp_phase = "close".to_owned();
    t.samples[100].held = true;
    let path = dir.0.join("run.jsonl");
    t.save(&path).expect("save");
    let back = Trace::load(&path).expect("load");
    assert_eq!(back.info(), t.info());
    assert_eq!(back.samples.len(), t.samples.len());
    for (a, b) in back.samples.iter().zip(&t.samples) {
        assert!(close(a.t_s, b.t_s, 1e-15) && close(a.wind_mps[0], b.wind_mps[0], 1e-15));
        assert_eq!(
            (&a.grasp_phase, a.held, a.target_in_workspace),
            (&b.grasp_phase, b.held, b.target_in_workspace)
        );
    }

    // A whole JSON document is accepted too.
    let doc = dir.0.join("run.json");
    std::fs::write(&doc, serde_json::to_string_pretty(&t).expect("json")).expect("write");
    assert_eq!(Trace::load(&doc).expect("load doc").samples.len(), 500);

    // A run cut short mid-line: the line is named.
    let text = std::fs::read_to_string(&path).expect("read");
    let cut = dir.0.join("cut.jsonl");
    std::fs::write(&cut, &text[..text.len() - 40]).expect("write");
    let err = Trace::load(&cut).expect_err("truncated");
    assert!(
        matches!(err, ExperimentError::Parse { line: 501, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("line 501"), "{err}");

    // Time going backwards.
    let mut lines: Vec<&str> = text.lines().collect();
    lines.swap(10, 11);
    let back = dir.0.join("back.jsonl");
    std::fs::write(&back, lines.join("\n")).expect("write");
    let err = Trace::load(&back).expect_err("backwards");
    assert!(err.to_string().contains("line 12"), "{err}");

    // Wrong format tag, not JSON at all, empty, missing.
    let wrong = dir.0.join("wrong.jsonl");
    std::fs::write(&wrong, "{\"format\":\"other/2\"}\n").expect("write");
    assert!(Trace::load(&wrong)
        .expect_err("format")
        .to_string()
        .contains("other/2"));
    std::fs::write(&wrong, "t,x,y\n0,1,2\n").expect("write");
    let err = Trace::load(&wrong).expect_err("csv");
    assert!(err.to_string().contains("neither a trace file"), "{err}");
    std::fs::write(&wrong, "").expect("write");
    assert!(Trace::load(&wrong)
        .expect_err("empty")
        .to_string()
        .contains("empty"));
    assert!(matches!(
        Trace::load(dir.0.join("missing.jsonl")),
        Err(ExperimentError::Io { .. })
    ));

    // Non-finite values are refused when written.
    let mut bad = t.clone();
    bad.samples[3].position_error_m[1] = f64::NAN;
    let err = bad.save(dir.0.join("nan.jsonl")).expect_err("nan");
    assert!(err.to_string().contains("sample 3"), "{err}");

    // The incremental writer produces the same file format.
    let inc = dir.0.join("inc.jsonl");
    let mut w = TraceWriter::create(
        &inc,
        TraceInfo {
            af: false,
            ..t.info()
        },
    )
    .expect("create");
    for s in &t.samples[..50] {
        w.push(s).expect("push");
    }
    assert!(w.push(&t.samples[10]).is_err(), "time must increase");
    w.finish().expect("finish");
    let got = Trace::load(&inc).expect("load inc");
    assert!(!got.af);
    assert_eq!(got.samples.len(), 50);
}

#[test]
fn windows_without_samples_are_errors() {
    let t = sinusoid_trace();
    let err = summarise(&t, Window::new(200.0, 300.0), None, false).expect_err("empty");
    assert!(matches!(
        err,
        ExperimentError::EmptyWindow { samples: 0, .. }
    ));
    let err = summarise(&t, Window::new(5.0, 5.0), None, false).expect_err("single");
    assert!(matches!(
        err,
        ExperimentError::EmptyWindow { samples: 1, .. }
    ));
}

#[test]
fn omega_contains_the_grasp_posture() {
    let omega = OmegaBounds::paper();
    assert!(omega.contains(GRASP_POSE));
    assert!(!omega.contains([0.3, 0.0, 0.2]), "too close");
    assert!(!omega.contains([0.6, 0.0, 0.0]), "pitch below β_min");
    assert!(!omega.contains([0.45, 0.3, 0.2]), "yaw beyond α/2");
    let a = aerograsp_experiment::TargetAngles::of(GRASP_POSE);
    assert_close!(a.pitch_rad.to_degrees(), 28.08, 1e-3);
}
