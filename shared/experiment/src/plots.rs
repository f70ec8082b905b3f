//! PNG versions of the paper's Figure 8 (position and yaw error over time), Figure 10 (the target's
//! distance, yaw and pitch seen from O against Ω's bounds) and Figure 7 (wind speed and its spectrum),
//! drawn with plotters and a bundled font.

use std::path::{Path, PathBuf};

use plotters::coord::Shift;
use plotters::prelude::*;

use crate::spectrum::power_spectrum;
use crate::stats::{wind_speed, Q_CUTOFF_HZ};
use crate::trace::Trace;
use crate::workspace::{OmegaBounds, TargetAngles};
use crate::{ExperimentError, Result};

pub const FIG8_FILE: &str = "fig8_position.png";
pub const FIG10_FILE: &str = "fig10_workspace.png";
pub const FIG7_FILE: &str = "fig7_wind.png";
pub const RATE_FILE: &str = "rate.png";

/// Points kept per series: min and max of this many time buckets, far more than the panel is wide,
/// so decimation never hides a peak.
const BUCKETS: usize = 1500;
/// Highest frequency shown in the wind spectrum, Hz (the paper's content is below 0.9 Hz).
const SPECTRUM_MAX_HZ: f64 = 5.0;

const WITHOUT_AF: RGBColor = RGBColor(214, 39, 40);
const WITH_AF: RGBColor = RGBColor(31, 119, 180);
const EXTRA: [RGBColor; 4] = [
    RGBColor(44, 160, 44),
    RGBColor(255, 127, 14),
    RGBColor(148, 103, 189),
    RGBColor(140, 86, 75),
];
const GUIDE: RGBColor = RGBColor(60, 60, 60);

type Area<'a> = DrawingArea<BitMapBackend<'a>, Shift>;
type DrawResult = std::result::Result<(), String>;

/// The bundled font, registered once (shared with the profiling plots).
fn ensure_font() -> DrawResult {
    aerograsp_profiling::ensure_font()
}

fn e2s(e: impl std::fmt::Display) -> String {
    e.to_string()
}

struct Line {
    label: String,
    color: RGBColor,
    pts: Vec<(f64, f64)>,
}

/// A dashed reference line: horizontal at y = `at`, or vertical at x = `at`.
struct Guide {
    vertical: bool,
    at: f64,
    label: String,
}

struct Panel<'a> {
    title: String,
    x_desc: &'a str,
    y_desc: &'a str,
    x_range: (f64, f64),
    lines: Vec<Line>,
    guides: Vec<Guide>,
}

/// Min and max of each of `BUCKETS` equal runs of points, in time order.
fn decimate(pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    if pts.len() <= 2 * BUCKETS {
        return pts;
    }
    let per = pts.len().div_ceil(BUCKETS);
    let mut out = Vec::with_capacity(2 * BUCKETS + 2);
    for chunk in pts.chunks(per) {
        let lo = chunk
            .iter()
            .copied()
            .reduce(|a, b| if b.1 < a.1 { b } else { a });
        let hi = chunk
            .iter()
            .copied()
            .reduce(|a, b| if b.1 > a.1 { b } else { a });
        if let (Some(lo), Some(hi)) = (lo, hi) {
            if lo.0 <= hi.0 {
                out.extend([lo, hi]);
            } else {
                out.extend([hi, lo]);
            }
        }
    }
    out
}

/// y range over the lines and horizontal guides, padded 8 % (and never empty).
fn y_range(lines: &[Line], guides: &[Guide]) -> (f64, f64) {
    let ys = lines
        .iter()
        .flat_map(|l| l.pts.iter().map(|p| p.1))
        .chain(guides.iter().filter(|g| !g.vertical).map(|g| g.at))
        .filter(|y| y.is_finite());
    let (lo, hi) = ys.fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), y| {
        (a.min(y), b.max(y))
    });
    if lo > hi {
        return (-1.0, 1.0);
    }
    let pad = ((hi - lo) * 0.08)
        .max(hi.abs().max(lo.abs()) * 0.05)
        .max(1e-6);
    (lo - pad, hi + pad)
}

/// Tick labels with as many decimals as an axis spanning `span` needs for about 8 ticks, and no
/// "-0.0".
fn tick(v: f64, span: f64) -> String {
    let decimals = if span > 0.0 && span.is_finite() {
        (-(span / 8.0).log10()).ceil().clamp(0.0, 6.0) as usize
    } else {
        2
    };
    let s = format!("{v:.decimals$}");
    if s.trim_start_matches('-')
        .chars()
        .all(|c| c == '0' || c == '.')
    {
        s.trim_start_matches('-').to_owned()
    } else {
        s
    }
}

fn draw_panel(area: &Area, p: &Panel) -> DrawResult {
    let (y0, y1) = y_range(&p.lines, &p.guides);
    let (x0, x1) = p.x_range;
    let mut chart = ChartBuilder::on(area)
        .caption(&p.title, ("sans-serif", 18))
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(70)
        .build_cartesian_2d(x0..x1, y0..y1)
        .map_err(e2s)?;
    chart
        .configure_mesh()
        .x_desc(p.x_desc)
        .y_desc(p.y_desc)
        .x_label_formatter(&|v| tick(*v, x1 - x0))
        .y_label_formatter(&|v| tick(*v, y1 - y0))
        .label_style(("sans-serif", 14))
        .axis_desc_style(("sans-serif", 15))
        .draw()
        .map_err(e2s)?;
    for l in &p.lines {
        let color = l.color;
        chart
            .draw_series(LineSeries::new(
                l.pts.iter().copied(),
                color.stroke_width(1),
            ))
            .map_err(e2s)?
            .label(l.label.clone())
            .legend(move |(x, y)| PathElement::new([(x, y), (x + 18, y)], color.stroke_width(2)));
    }
    for g in &p.guides {
        let ends = if g.vertical {
            [(g.at, y0), (g.at, y1)]
        } else {
            [(x0, g.at), (x1, g.at)]
        };
        let series = chart
            .draw_series(DashedLineSeries::new(ends, 8, 5, GUIDE.stroke_width(2)))
            .map_err(e2s)?;
        if !g.label.is_empty() {
            series
                .label(g.label.clone())
                .legend(|(x, y)| PathElement::new([(x, y), (x + 18, y)], GUIDE.stroke_width(2)));
        }
    }
    chart
        .configure_series_labels()
        .position(SeriesLabelPosition::UpperRight)
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font(("sans-serif", 13))
        .draw()
        .map_err(e2s)
}

/// A white `size` PNG at `path`, drawn by `draw` (the bundled font registered first); a drawing
/// error names the file.
fn render_png(path: &Path, size: (u32, u32), draw: impl FnOnce(&Area) -> DrawResult) -> Result<()> {
    let run = || -> DrawResult {
        let root = BitMapBackend::new(path, size).into_drawing_area();
        root.fill(&WHITE).map_err(e2s)?;
        draw(&root)?;
        root.present().map_err(e2s)
    };
    ensure_font()
        .and_then(|()| run())
        .map_err(|message| ExperimentError::Plot {
            path: path.to_owned(),
            message,
        })
}

/// Draws `panels` stacked under `title` into `path`.
fn stacked_png(path: &Path, size: (u32, u32), title: &str, panels: &[Panel]) -> Result<()> {
    render_png(path, size, |root| {
        let body = root.titled(title, ("sans-serif", 24)).map_err(e2s)?;
        for (area, panel) in body.split_evenly((panels.len(), 1)).iter().zip(panels) {
            draw_panel(area, panel)?;
        }
        Ok(())
    })
}

fn prepare(dir: &Path, file: &str) -> Result<PathBuf> {
    std::fs::create_dir_all(dir).map_err(|source| ExperimentError::Io {
        path: dir.to_owned(),
        source,
    })?;
    Ok(dir.join(file))
}

/// "with AF" / "without AF", with seed and latency added where they tell the traces apart.
fn labels(traces: &[&Trace]) -> Vec<String> {
    let differ = |f: &dyn Fn(&Trace) -> String| {
        traces
            .iter()
            .any(|t| traces.first().is_some_and(|a| f(a) != f(t)))
    };
    let seeds = differ(&|t| t.seed.to_string());
    let latency = differ(&|t| t.latency_ms.to_string());
    let dup_af =
        traces.iter().filter(|t| t.af).count() > 1 || traces.iter().filter(|t| !t.af).count() > 1;
    traces
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let mut s = if t.af { "with AF" } else { "without AF" }.to_owned();
            if seeds {
                s.push_str(&format!(", seed {}", t.seed));
            }
            if latency {
                s.push_str(&format!(", {} ms", t.latency_ms));
            }
            if dup_af && !seeds && !latency {
                s.push_str(&format!(" #{}", i + 1));
            }
            s
        })
        .collect()
}

/// Red for the first trace without AF, blue for the first with AF, other colours for the rest.
fn colors(traces: &[&Trace]) -> Vec<RGBColor> {
    let (mut seen_af, mut seen_no, mut extra) = (false, false, 0usize);
    traces
        .iter()
        .map(|t| {
            let first = if t.af { &mut seen_af } else { &mut seen_no };
            if *first {
                let c = EXTRA[extra % EXTRA.len()];
                extra += 1;
                c
            } else {
                *first = true;
                if t.af {
                    WITH_AF
                } else {
                    WITHOUT_AF
                }
            }
        })
        .collect()
}

fn time_range(traces: &[&Trace]) -> Option<(f64, f64)> {
    let t0 = traces
        .iter()
        .filter_map(|t| t.samples.first())
        .map(|s| s.t_s)
        .reduce(f64::min)?;
    let t1 = traces
        .iter()
        .filter_map(|t| t.samples.last())
        .map(|s| s.t_s)
        .reduce(f64::max)?;
    Some((t0, if t1 > t0 { t1 } else { t0 + 1.0 }))
}

fn no_samples(path: &Path) -> ExperimentError {
    ExperimentError::Plot {
        path: path.to_owned(),
        message: "no samples to plot".to_owned(),
    }
}

/// One line per trace of `f(sample)` over time.
fn lines_of(
    traces: &[&Trace],
    labels: &[String],
    colors: &[RGBColor],
    f: impl Fn(&crate::TraceSample) -> f64,
) -> Vec<Line> {
    traces
        .iter()
        .zip(labels)
        .zip(colors)
        .map(|((t, label), &color)| Line {
            label: label.clone(),
            color,
            pts: decimate(t.samples.iter().map(|s| (s.t_s, f(s))).collect()),
        })
        .collect()
}

/// Figure 8: x, y, z position error (cm) and yaw error (deg) over time, one line per trace, written
/// to `dir/fig8_position.png`.
pub fn plot_position(dir: impl AsRef<Path>, traces: &[&Trace]) -> Result<PathBuf> {
    let path = prepare(dir.as_ref(), FIG8_FILE)?;
    let x_range = time_range(traces).ok_or_else(|| no_samples(&path))?;
    let (labels, colors) = (labels(traces), colors(traces));
    let names = ["x (north)", "y (east)", "z (down)"];
    let mut panels: Vec<Panel> = names
        .iter()
        .enumerate()
        .map(|(i, name)| Panel {
            title: format!("position error {name}"),
            x_desc: "time (s)",
            y_desc: "error (cm)",
            x_range,
            lines: lines_of(traces, &labels, &colors, |s| 100.0 * s.position_error_m[i]),
            guides: Vec::new(),
        })
        .collect();
    panels.push(Panel {
        title: "yaw error ψ".to_owned(),
        x_desc: "time (s)",
        y_desc: "error (deg)",
        x_range,
        lines: lines_of(traces, &labels, &colors, |s| s.yaw_error_rad.to_degrees()),
        guides: Vec::new(),
    });
    stacked_png(
        &path,
        (1200, 1200),
        "Hover in gusty wind: position and yaw error (ground truth − setpoint, NED)",
        &panels,
    )?;
    Ok(path)
}

/// Figure 10: the target's distance l, yaw and pitch angle seen from O (body frame) over time, with
/// Ω's bounds dashed, one line per trace, written to `dir/fig10_workspace.png`.
pub fn plot_workspace(
    dir: impl AsRef<Path>,
    traces: &[&Trace],
    omega_bounds: OmegaBounds,
) -> Result<PathBuf> {
    let path = prepare(dir.as_ref(), FIG10_FILE)?;
    let x_range = time_range(traces).ok_or_else(|| no_samples(&path))?;
    let (mut labels, colors) = (labels(traces), colors(traces));
    for (label, t) in labels.iter_mut().zip(traces) {
        let n = t.samples.len().max(1) as f64;
        let inside = t.samples.iter().filter(|s| s.target_in_workspace).count() as f64;
        label.push_str(&format!(" ({:.1} % in Ω)", 100.0 * inside / n));
    }
    let b = omega_bounds;
    let guide = |at: f64, label: String| Guide {
        vertical: false,
        at,
        label,
    };
    let angles = |s: &crate::TraceSample| TargetAngles::of(s.target_body_m);
    let panels = [
        Panel {
            title: "target distance l = |p_bt|".to_owned(),
            x_desc: "time (s)",
            y_desc: "l (m)",
            x_range,
            lines: lines_of(traces, &labels, &colors, |s| angles(s).l_m),
            guides: vec![
                guide(b.l_max, format!("l_max {:.2} m", b.l_max)),
                guide(b.l_min, format!("l_min {:.2} m", b.l_min)),
            ],
        },
        Panel {
            title: "target yaw angle (x-y projection from body x, + right)".to_owned(),
            x_desc: "time (s)",
            y_desc: "yaw (deg)",
            x_range,
            lines: lines_of(traces, &labels, &colors, |s| angles(s).yaw_rad.to_degrees()),
            guides: vec![
                guide(
                    b.yaw_half_range.to_degrees(),
                    format!("±α/2 = {:.0}°", b.yaw_half_range.to_degrees()),
                ),
                guide(-b.yaw_half_range.to_degrees(), String::new()),
            ],
        },
        Panel {
            title: "target pitch angle (x-z projection below body x)".to_owned(),
            x_desc: "time (s)",
            y_desc: "pitch (deg)",
            x_range,
            lines: lines_of(traces, &labels, &colors, |s| {
                angles(s).pitch_rad.to_degrees()
            }),
            guides: vec![
                guide(
                    b.pitch_max.to_degrees(),
                    format!("β_max {:.0}°", b.pitch_max.to_degrees()),
                ),
                guide(
                    b.pitch_min.to_degrees(),
                    format!("β_min {:.0}°", b.pitch_min.to_degrees()),
                ),
            ],
        },
    ];
    stacked_png(
        &path,
        (1200, 1000),
        "Target relative to O in the operational space Ω",
        &panels,
    )?;
    Ok(path)
}

/// Figure 7: wind speed |wind| at the vehicle over time with its mean, and its one-sided amplitude
/// spectrum up to 5 Hz with the 0.9 Hz cut-off marked, written to `dir/fig7_wind.png`.
pub fn plot_wind(dir: impl AsRef<Path>, trace: &Trace) -> Result<PathBuf> {
    let path = prepare(dir.as_ref(), FIG7_FILE)?;
    let (t0, t1) = time_range(&[trace]).ok_or_else(|| no_samples(&path))?;
    let speed = wind_speed(&trace.samples);
    let n = speed.len();
    let mean = speed.iter().sum::<f64>() / n.max(1) as f64;
    let std = (speed.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n.max(1) as f64).sqrt();
    let fs = if n > 1 && t1 > t0 {
        (n - 1) as f64 / (t1 - t0)
    } else {
        1.0
    };
    let spectrum = power_spectrum(&speed, fs);
    let f_max = SPECTRUM_MAX_HZ.min(fs / 2.0).max(Q_CUTOFF_HZ * 1.1);
    let spec_pts: Vec<(f64, f64)> = spectrum
        .freq_hz
        .iter()
        .zip(spectrum.amplitude())
        .filter(|(&f, _)| f <= f_max)
        .map(|(&f, a)| (f, a))
        .collect();
    let label = format!("|wind|, {}", labels(&[trace]).remove(0));
    let color = colors(&[trace]).remove(0);
    let panels = [
        Panel {
            title: format!("wind speed at the vehicle: mean {mean:.2} m/s, std {std:.2} m/s"),
            x_desc: "time (s)",
            y_desc: "|wind| (m/s)",
            x_range: (t0, t1),
            lines: vec![Line {
                label: label.clone(),
                color,
                pts: decimate(trace.samples.iter().map(|s| s.t_s).zip(speed.iter().copied()).collect()),
            }],
            guides: vec![Guide {
                vertical: false,
                at: mean,
                label: format!("mean {mean:.2} m/s"),
            }],
        },
        Panel {
            title: format!(
                "wind speed spectrum: {:.1} % of the variance at or below {Q_CUTOFF_HZ} Hz, peak {:.3} Hz",
                100.0 * spectrum.fraction_below(Q_CUTOFF_HZ),
                spectrum.peak_hz()
            ),
            x_desc: "frequency (Hz)",
            y_desc: "amplitude (m/s)",
            x_range: (0.0, f_max),
            lines: vec![Line {
                label,
                color,
                pts: spec_pts,
            }],
            guides: vec![Guide {
                vertical: true,
                at: Q_CUTOFF_HZ,
                label: format!("{Q_CUTOFF_HZ} Hz (Q(s) cut-off)"),
            }],
        },
    ];
    stacked_png(
        &path,
        (1200, 800),
        "Gusty wind from the switched axial fan",
        &panels,
    )?;
    Ok(path)
}

/// The grasp success rate per AF arm and policy, a bar each with its Wilson 95 % interval,
/// written to `dir/rate.png`.
pub fn plot_rate(
    dir: impl AsRef<Path>,
    entries: &[crate::rate::RateEntry],
    title: &str,
) -> Result<PathBuf> {
    let path = prepare(dir.as_ref(), RATE_FILE)?;
    if entries.is_empty() {
        return Err(no_samples(&path));
    }
    render_png(&path, (1000, 600), |root| {
        let n = entries.len();
        let mut chart = ChartBuilder::on(root)
            .caption(title, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(50)
            .y_label_area_size(70)
            .build_cartesian_2d(0.0..n as f64, -0.1..1.08)
            .map_err(e2s)?;
        let names: Vec<String> = entries
            .iter()
            .map(|e| format!("{}, AF {}", e.policy, if e.af { "on" } else { "off" }))
            .collect();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(0)
            .y_desc("grasp success rate")
            .y_label_formatter(&|v| format!("{v:.1}"))
            .label_style(("sans-serif", 14))
            .axis_desc_style(("sans-serif", 15))
            .draw()
            .map_err(e2s)?;
        for (i, e) in entries.iter().enumerate() {
            let x = i as f64;
            let color = if e.af { WITH_AF } else { WITHOUT_AF };
            let rate = if e.success_rate.is_finite() {
                e.success_rate
            } else {
                0.0
            };
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [(x + 0.2, 0.0), (x + 0.8, rate)],
                    color.mix(0.8).filled(),
                )))
                .map_err(e2s)?;
            let [lo, hi] = e.wilson95;
            chart
                .draw_series(std::iter::once(PathElement::new(
                    [(x + 0.5, lo), (x + 0.5, hi)],
                    GUIDE.stroke_width(2),
                )))
                .map_err(e2s)?;
            for y in [lo, hi] {
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        [(x + 0.42, y), (x + 0.58, y)],
                        GUIDE.stroke_width(2),
                    )))
                    .map_err(e2s)?;
            }
            chart
                .draw_series(std::iter::once(Text::new(
                    names[i].clone(),
                    (x + 0.12, -0.05),
                    ("sans-serif", 15),
                )))
                .map_err(e2s)?;
            chart
                .draw_series(std::iter::once(Text::new(
                    format!("{}/{}", e.successes, e.runs),
                    (x + 0.22, rate + 0.05),
                    ("sans-serif", 15),
                )))
                .map_err(e2s)?;
        }
        Ok(())
    })?;
    Ok(path)
}

pub const FIG11_FILE: &str = "fig11_grasp_moment.png";

/// What the grasp-moment picture needs to draw the vehicle: the arm's joint origins (base to
/// tool, body frame) for joint angles q, the rotor centres (body frame), and Ω's bounds.
pub struct VehicleOutline<'a> {
    pub arm_points: &'a dyn Fn(&[f64; 7]) -> Vec<[f64; 3]>,
    pub rotors_body: Vec<[f64; 3]>,
    pub omega: OmegaBounds,
}

/// The moment Figure 11 shows for a trace: the catch (first sample holding the object), else
/// the first sample after `grasp_start_s` with the target outside Ω, else the last sample.
/// Returns the sample's index and what it is.
pub fn grasp_moment(trace: &Trace, grasp_start_s: f64) -> Option<(usize, &'static str)> {
    let s = &trace.samples;
    s.iter()
        .position(|x| x.held)
        .map(|i| (i, "the catch"))
        .or_else(|| {
            s.iter()
                .position(|x| x.t_s >= grasp_start_s && !x.target_in_workspace)
                .map(|i| (i, "the target leaves Ω"))
        })
        .or_else(|| s.len().checked_sub(1).map(|i| (i, "the end of the flight")))
}

/// Body → hover-frame (NED, relative to the hover setpoint) for a sample: O at the position
/// error, rotated by roll, pitch, yaw (Z-Y-X).
fn to_hover_frame(euler: [f64; 3], origin: [f64; 3], p: [f64; 3]) -> [f64; 3] {
    let [r, pch, y] = euler;
    let (sr, cr, sp, cp, sy, cy) = (r.sin(), r.cos(), pch.sin(), pch.cos(), y.sin(), y.cos());
    let m = [
        [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
        [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
        [-sp, cp * sr, cp * cr],
    ];
    core::array::from_fn(|i| origin[i] + m[i][0] * p[0] + m[i][1] * p[1] + m[i][2] * p[2])
}

/// Figure 11's analogue: the vehicle, its arm and the target at each trace's grasp moment
/// ([`grasp_moment`]), seen from the side (x, up) and from above (x, y), in the hover frame
/// (m from the hover setpoint), with Ω's outline in the body frame; `dir/fig11_grasp_moment.png`.
pub fn plot_grasp_moment(
    dir: impl AsRef<Path>,
    traces: &[&Trace],
    grasp_start_s: f64,
    outline: &VehicleOutline,
) -> Result<PathBuf> {
    let path = prepare(dir.as_ref(), FIG11_FILE)?;
    let moments: Vec<(usize, &str)> = traces
        .iter()
        .map(|t| grasp_moment(t, grasp_start_s).ok_or_else(|| no_samples(&path)))
        .collect::<Result<_>>()?;
    let names = labels(traces);
    let colours = colors(traces);
    render_png(&path, (600 * traces.len() as u32, 1000), |root| {
        let body = root
            .titled(
                "Vehicle, arm and target at the grasp moment",
                ("sans-serif", 24),
            )
            .map_err(e2s)?;
        let columns = body.split_evenly((1, traces.len()));
        for (k, col) in columns.iter().enumerate() {
            let t = traces[k];
            let (i, what) = moments[k];
            let s = &t.samples[i];
            let euler = s.attitude_euler_rad.unwrap_or([0.0, 0.0, s.yaw_error_rad]);
            let e = s.position_error_m;
            let at = |p: [f64; 3]| to_hover_frame(euler, e, p);
            let arm: Vec<[f64; 3]> = s
                .joints_rad
                .map(|q| (outline.arm_points)(&q).into_iter().map(at).collect())
                .unwrap_or_default();
            let rotors: Vec<[f64; 3]> = outline.rotors_body.iter().map(|r| at(*r)).collect();
            let target = at(s.target_body_m);
            let w = &outline.omega;
            // Ω's outline in the body x-z plane (pitch below body x) and x-y plane (yaw).
            let arc = |l: f64, from: f64, to: f64, side: bool| -> Vec<[f64; 3]> {
                (0..=24)
                    .map(|j| {
                        let a = from + (to - from) * j as f64 / 24.0;
                        if side {
                            [l * a.cos(), 0.0, l * a.sin()]
                        } else {
                            [l * a.cos(), l * a.sin(), 0.0]
                        }
                    })
                    .collect()
            };
            let mut side_omega = arc(w.l_min, w.pitch_min, w.pitch_max, true);
            side_omega.extend(arc(w.l_max, w.pitch_max, w.pitch_min, true));
            side_omega.push(side_omega[0]);
            let (r_in, r_out) = (w.l_min * w.pitch_max.cos(), w.l_max * w.pitch_min.cos());
            let mut top_omega = arc(r_in, -w.yaw_half_range, w.yaw_half_range, false);
            top_omega.extend(arc(r_out, w.yaw_half_range, -w.yaw_half_range, false));
            top_omega.push(top_omega[0]);
            let inside = s.target_in_workspace;
            let target_colour = if inside {
                RGBColor(44, 160, 44)
            } else {
                WITHOUT_AF
            };
            let caption = format!(
                "{}: {what}, t = {:.2} s, target {} Ω",
                names[k],
                s.t_s,
                if inside { "inside" } else { "outside" }
            );
            let panels = col.split_evenly((2, 1));
            for (p, area) in panels.iter().enumerate() {
                let side = p == 0;
                // Side: x against up (−z); top: x against y (east).
                let proj = |v: [f64; 3]| if side { (v[0], -v[2]) } else { (v[1], v[0]) };
                let (x_desc, y_desc) = if side {
                    ("x north (m)", "up (m)")
                } else {
                    ("y east (m)", "x north (m)")
                };
                let centre = proj(e);
                let (hx, hy) = (0.75, 0.75);
                let mut chart = ChartBuilder::on(area)
                    .caption(
                        if side {
                            caption.clone()
                        } else {
                            "seen from above".into()
                        },
                        ("sans-serif", 16),
                    )
                    .margin(10)
                    .x_label_area_size(35)
                    .y_label_area_size(50)
                    .build_cartesian_2d(
                        (centre.0 - hx)..(centre.0 + hx),
                        (centre.1 - hy)..(centre.1 + hy),
                    )
                    .map_err(e2s)?;
                chart
                    .configure_mesh()
                    .x_desc(x_desc)
                    .y_desc(y_desc)
                    .label_style(("sans-serif", 12))
                    .draw()
                    .map_err(e2s)?;
                let omega_pts: Vec<(f64, f64)> = if side { &side_omega } else { &top_omega }
                    .iter()
                    .map(|b| proj(at(*b)))
                    .collect();
                chart
                    .draw_series(std::iter::once(PathElement::new(
                        omega_pts,
                        GUIDE.stroke_width(1),
                    )))
                    .map_err(e2s)?
                    .label("Ω (32)")
                    .legend(|(x, y)| {
                        PathElement::new([(x, y), (x + 18, y)], GUIDE.stroke_width(1))
                    });
                let c = colours[k];
                for r in &rotors {
                    chart
                        .draw_series(std::iter::once(PathElement::new(
                            [proj(e), proj(*r)],
                            c.stroke_width(3),
                        )))
                        .map_err(e2s)?;
                    chart
                        .draw_series(std::iter::once(Circle::new(proj(*r), 6, c.stroke_width(2))))
                        .map_err(e2s)?;
                }
                if !arm.is_empty() {
                    chart
                        .draw_series(std::iter::once(PathElement::new(
                            arm.iter().map(|a| proj(*a)).collect::<Vec<_>>(),
                            BLACK.stroke_width(3),
                        )))
                        .map_err(e2s)?
                        .label("arm")
                        .legend(|(x, y)| {
                            PathElement::new([(x, y), (x + 18, y)], BLACK.stroke_width(3))
                        });
                }
                chart
                    .draw_series(std::iter::once(Circle::new(
                        proj(target),
                        7,
                        target_colour.filled(),
                    )))
                    .map_err(e2s)?
                    .label("target")
                    .legend(move |(x, y)| Circle::new((x + 9, y), 5, target_colour.filled()));
                chart
                    .draw_series(std::iter::once(Cross::new(
                        (0.0, 0.0),
                        6,
                        GUIDE.stroke_width(1),
                    )))
                    .map_err(e2s)?
                    .label("hover setpoint")
                    .legend(|(x, y)| Cross::new((x + 9, y), 5, GUIDE.stroke_width(1)));
                chart
                    .configure_series_labels()
                    .position(SeriesLabelPosition::UpperRight)
                    .background_style(WHITE.mix(0.85))
                    .border_style(BLACK)
                    .label_font(("sans-serif", 12))
                    .draw()
                    .map_err(e2s)?;
            }
        }
        Ok(())
    })?;
    Ok(path)
}
