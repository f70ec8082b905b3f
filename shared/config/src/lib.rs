//! Ensemble files: which processes run, at what rates and budgets, with what scheduling, scenario,
//! sensors, estimator and gains. Every error names the file, the line and the field; a file that
//! does not validate starts nothing.

use std::path::{Path, PathBuf};

use serde::Deserialize;

mod locate;
mod roles;
pub use aerograsp_disturbance::{
    AccelKalmanConfig, DragConfig, DrydenConfig, FanGustConfig, ObserverConfig,
};
pub use aerograsp_estimation::EskfConfig;
pub use aerograsp_hinf::GainsFile;
pub use aerograsp_manipulation::ArmControllerConfig;
pub use aerograsp_models::multibody::MultibodyConfig;
pub use aerograsp_models::VehicleParams;
pub use roles::{
    FailsafeSection, Fault, ScheduledSwap, SwapConfig, VariantConfig, MAX_PROCESSES, SWAPPABLE,
};

/// The default ensemble, embedded so that `aerograsp` runs with no argument.
pub const DEFAULT_ENSEMBLE: &str = include_str!("../../../deploy/default.toml");
/// The gains file the default ensemble names (`gains/hinf-s99-wp4.toml` beside it).
pub const DEFAULT_GAINS: &str = include_str!("../../../deploy/gains/hinf-s99-wp4.toml");
pub const DEFAULT_GAINS_NAME: &str = "gains/hinf-s99-wp4.toml";
/// Every gains file the embedded ensembles (and their variants) name, as (relative path, text).
pub const EMBEDDED_GAINS: &[(&str, &str)] = &[
    (DEFAULT_GAINS_NAME, DEFAULT_GAINS),
    (
        "gains/hinf-s25-wp4.toml",
        include_str!("../../../deploy/gains/hinf-s25-wp4.toml"),
    ),
    (
        "gains/hinf-s60-wp4.toml",
        include_str!("../../../deploy/gains/hinf-s60-wp4.toml"),
    ),
];

/// Write the embedded gains files under `dir` (beside an embedded ensemble written there).
pub fn write_embedded_gains(dir: &Path) -> std::io::Result<()> {
    for (rel, text) in EMBEDDED_GAINS {
        let path = dir.join(rel);
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent)?;
        }
        std::fs::write(path, text)?;
    }
    Ok(())
}
/// The paper's experiment (`aerograsp experiment wind-grasp`), embedded like the default.
pub const WIND_GRASP_ENSEMBLE: &str = include_str!("../../../deploy/wind-grasp.toml");

/// A configuration error, printed as one line: `file:line: field: problem`.
#[derive(Debug, thiserror::Error)]
#[error("{file}{}: {field}: {message}", line.map(|l| format!(":{l}")).unwrap_or_default())]
pub struct ConfigError {
    pub file: String,
    pub line: Option<usize>,
    pub field: String,
    pub message: String,
}

/// How the ensemble's clock runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// CLOCK_MONOTONIC, absolute deadlines.
    Realtime,
    /// plant-sim's sim clock drives every service; deterministic, as fast as the CPU allows.
    Lockstep,
}

impl Mode {
    pub fn as_str(&self) -> &'static str {
        match self {
            Mode::Realtime => "realtime",
            Mode::Lockstep => "lockstep",
        }
    }
}

/// Scheduling class requested for a process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum Sched {
    #[default]
    Other,
    Fifo,
}

impl Sched {
    pub fn as_str(&self) -> &'static str {
        match self {
            Sched::Other => "other",
            Sched::Fifo => "fifo",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        match s {
            "other" => Some(Sched::Other),
            "fifo" => Some(Sched::Fifo),
            _ => None,
        }
    }
}

/// What the supervisor does when a process misses deadlines.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum OnMiss {
    #[default]
    Log,
    /// Hand the role to its standby when the misses in one second exceed `miss_limit`.
    #[serde(rename = "fail-over")]
    FailOver,
}

/// Restart policy (dora-rs vocabulary).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "kebab-case")]
pub enum RestartPolicy {
    #[default]
    Never,
    OnFailure,
    Always,
}

/// The built-in services the supervisor binary can run as subcommands of itself.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ServiceKind {
    PlantSim,
    StateEstimator,
    AttitudeCtl,
    PositionCtl,
    WindObserver,
    ArmCtl,
}

impl ServiceKind {
    pub fn as_str(&self) -> &'static str {
        match self {
            ServiceKind::PlantSim => "plant-sim",
            ServiceKind::StateEstimator => "state-estimator",
            ServiceKind::AttitudeCtl => "attitude-ctl",
            ServiceKind::PositionCtl => "position-ctl",
            ServiceKind::WindObserver => "wind-observer",
            ServiceKind::ArmCtl => "arm-ctl",
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        Some(match s {
            "plant-sim" => Self::PlantSim,
            "state-estimator" => Self::StateEstimator,
            "attitude-ctl" => Self::AttitudeCtl,
            "position-ctl" => Self::PositionCtl,
            "wind-observer" => Self::WindObserver,
            "arm-ctl" => Self::ArmCtl,
            _ => return None,
        })
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EnsembleSection {
    /// Name; also the default iceoryx2 prefix of every service name.
    pub name: String,
    #[serde(default = "default_mode")]
    pub mode: Mode,
    /// Seconds to run (sim seconds in lockstep); 0 runs until Ctrl-C (real time only).
    #[serde(default)]
    pub duration_s: f64,
    #[serde(default = "default_seed")]
    pub seed: u64,
    /// How long every process has to report ready.
    #[serde(default = "default_ready_timeout")]
    pub ready_timeout_s: f64,
    /// How long processes have to exit after the stop request before they are killed.
    #[serde(default = "default_shutdown_timeout")]
    pub shutdown_timeout_s: f64,
    /// Gains file written by `hinf-design`, relative to this file.
    pub gains_file: String,
}

fn default_mode() -> Mode {
    Mode::Realtime
}
fn default_seed() -> u64 {
    1
}
fn default_ready_timeout() -> f64 {
    10.0
}
fn default_shutdown_timeout() -> f64 {
    3.0
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessConfig {
    /// Unique name; used in the summary and in node names.
    pub name: String,
    /// Built-in service to run (`plant-sim`, `state-estimator`, `attitude-ctl`, `position-ctl`,
    /// `wind-observer`, `arm-ctl`).
    pub service: ServiceKind,
    /// Another executable speaking the same samples, run instead of the built-in one.
    #[serde(default)]
    pub command: Vec<String>,
    /// Loop rate; for plant-sim the physics rate.
    pub rate_hz: f64,
    /// Real time: run each cycle when a new sample of this topic is published (an input-triggered
    /// loop, like PX4's rate controller on gyro updates) instead of on the timer; the period then
    /// bounds how long it waits. One of TRIGGER_TOPICS.
    #[serde(default)]
    pub trigger: Option<String>,
    /// Real time: start offset of each cycle within its period, µs, so that a consumer runs
    /// just after its producer (plant → estimator → controllers) instead of racing it.
    #[serde(default)]
    pub phase_us: f64,
    /// Real time, timed loops: how many missed period boundaries are still run late (back to
    /// back) before the loop skips ahead. 0 = always skip (ArduPilot/PX4 behaviour).
    #[serde(default)]
    pub catch_up_cycles: u32,
    /// Execution-time budget per cycle, µs (defaults to half the period).
    #[serde(default)]
    pub budget_us: Option<f64>,
    #[serde(default)]
    pub sched: Option<Sched>,
    /// SCHED_FIFO priority 1–99 when `sched = "fifo"`.
    #[serde(default = "default_priority")]
    pub priority: i32,
    /// CPUs to pin the process to.
    #[serde(default)]
    pub cpus: Vec<usize>,
    #[serde(default)]
    pub lock_memory: Option<bool>,
    #[serde(default)]
    pub on_miss: OnMiss,
    #[serde(default)]
    pub restart: RestartPolicy,
    /// Deadline misses within one second that count as failing (`on_miss = "fail-over"`).
    #[serde(default = "default_miss_limit")]
    pub miss_limit: u64,
    /// At most this many restarts within `restart_window_s`; then the role stays down.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    /// First restart delay; doubled after each restart up to `restart_delay_max_s`.
    #[serde(default = "default_restart_delay")]
    pub restart_delay_s: f64,
    #[serde(default = "default_restart_delay_max")]
    pub restart_delay_max_s: f64,
    #[serde(default = "default_restart_window")]
    pub restart_window_s: f64,
    /// The role this process fills (`attitude`, `position`): what `aerograsp swap` names.
    #[serde(default)]
    pub role: Option<String>,
    /// The variant it starts as (a `[[variant]]` of its role); default: the process as written.
    #[serde(default)]
    pub variant: Option<String>,
    /// Keep a hot standby running beside it (takes over when it dies).
    #[serde(default)]
    pub standby: bool,
    /// The standby's variant: a fixed fallback controller (ros2_control's fallback). Default:
    /// the variant in control, so a swap replaces the standby too.
    #[serde(default)]
    pub standby_variant: Option<String>,
}

fn default_miss_limit() -> u64 {
    50
}
fn default_max_restarts() -> u32 {
    5
}
fn default_restart_delay() -> f64 {
    0.2
}
fn default_restart_delay_max() -> f64 {
    5.0
}
fn default_restart_window() -> f64 {
    60.0
}

/// Topics a loop can be triggered by.
pub const TRIGGER_TOPICS: &[&str] = &[
    "imu",
    "mocap_pose",
    "joint_state",
    "vehicle_state",
    "attitude_setpoint",
    "rotor_command",
];

fn default_priority() -> i32 {
    50
}

impl ProcessConfig {
    pub fn period_ns(&self) -> u64 {
        (1.0e9 / self.rate_hz).round() as u64
    }
    pub fn phase_ns(&self) -> u64 {
        (self.phase_us * 1e3).round() as u64
    }
    pub fn budget_ns(&self) -> u64 {
        match self.budget_us {
            Some(b) => (b * 1e3).round() as u64,
            None => self.period_ns() / 2,
        }
    }
}

/// Ensemble-wide real-time defaults; a process's own fields override them.
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields)]
pub struct RealtimeConfig {
    #[serde(default)]
    pub sched: Sched,
    #[serde(default)]
    pub lock_memory: bool,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ScenarioConfig {
    /// Where the vehicle starts (NED, m; z = 0 is the ground).
    pub start_position_m: [f64; 3],
    /// The hover point (NED, m).
    pub hover_point_m: [f64; 3],
    pub hover_yaw_rad: f64,
    /// When take-off begins and how long the climb to the hover point takes.
    pub takeoff_start_s: f64,
    pub takeoff_duration_s: f64,
    /// The summary's hover window: the last this-many seconds of the run.
    pub hover_window_s: f64,
    /// Initial arm posture (rad).
    pub arm_posture_rad: [f64; 7],
    /// When arm-ctl starts the grasp sequence (mission time, s); default: 2 s after take-off.
    pub grasp_start_s: Option<f64>,
    /// plant-sim records a 100 Hz trace (errors, wind, target in Ω, grasp phase) to
    /// `<run-dir>/trace.jsonl` for `aerograsp experiment`.
    pub record_trace: bool,
    /// Controller swaps at fixed mission times: `swaps = [{ at_s = 10.0, role = "attitude",
    /// to = "af-on" }]`.
    pub swaps: Vec<ScheduledSwap>,
}

impl ScenarioConfig {
    /// The mission's take-off trajectory: the one setpoint plant-sim evaluates against and
    /// position-ctl flies.
    pub fn takeoff(&self) -> aerograsp_control::TakeoffTrajectory {
        aerograsp_control::TakeoffTrajectory {
            start_m: nalgebra::Vector3::from(self.start_position_m),
            hover_m: nalgebra::Vector3::from(self.hover_point_m),
            t_start_s: self.takeoff_start_s,
            duration_s: self.takeoff_duration_s,
        }
    }
}

impl Default for ScenarioConfig {
    fn default() -> Self {
        Self {
            start_position_m: [0.0, 0.0, 0.0],
            hover_point_m: [0.0, 0.0, -1.5],
            hover_yaw_rad: 0.0,
            takeoff_start_s: 1.0,
            takeoff_duration_s: 5.0,
            hover_window_s: 20.0,
            arm_posture_rad: [0.0, -0.3, 0.0, 1.5, 0.0, -0.6, 0.0],
            record_trace: false,
            grasp_start_s: None,
            swaps: Vec::new(),
        }
    }
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    pub imu_rate_hz: f64,
    pub mocap_rate_hz: f64,
    pub mocap_latency_ms: f64,
    pub noise: bool,
    pub accel_noise_std_mps2: f64,
    pub gyro_noise_std_radps: f64,
    pub accel_bias_mps2: [f64; 3],
    pub gyro_bias_radps: [f64; 3],
    pub mocap_position_noise_std_m: f64,
    pub mocap_attitude_noise_std_rad: f64,
    pub joint_noise_std_rad: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            imu_rate_hz: 500.0,
            mocap_rate_hz: 100.0,
            mocap_latency_ms: 10.0,
            noise: true,
            accel_noise_std_mps2: 0.05,
            gyro_noise_std_radps: 0.003,
            accel_bias_mps2: [0.05, -0.03, 0.02],
            gyro_bias_radps: [0.002, -0.001, 0.0015],
            mocap_position_noise_std_m: 0.002,
            mocap_attitude_noise_std_rad: 0.005,
            joint_noise_std_rad: 0.001,
        }
    }
}

/// Which wind the plant blows.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum WindModel {
    /// Calm air.
    #[default]
    None,
    /// The paper's switched axial fan (MODEL.md §5).
    Fan,
    /// MIL-F-8785C Dryden turbulence on a mean wind, for open air.
    Dryden,
}

/// Wind in plant-sim (`[wind]`, with `[wind.fan]` / `[wind.dryden]`).
#[derive(Debug, Clone, Deserialize, Default)]
#[serde(deny_unknown_fields, default)]
pub struct WindConfig {
    pub model: WindModel,
    pub fan: FanGustConfig,
    pub dryden: DrydenConfig,
}

/// wind-observer: the Kalman acceleration estimate (27) and Δ̂ (28) with Q(s) (29) for each loop.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WindObserverConfig {
    /// Translational loop, on the 100 Hz data (MODEL.md §4 first row).
    pub translational: ObserverConfig,
    /// Rotational loop, at 500 Hz on Euler rates (MODEL.md §4 second row).
    pub rotational: ObserverConfig,
}

impl Default for WindObserverConfig {
    fn default() -> Self {
        Self {
            translational: ObserverConfig::default(),
            rotational: ObserverConfig {
                kalman: AccelKalmanConfig {
                    dt_s: 0.002,
                    meas_std: 0.02,
                    q_jerk: 12.0,
                },
                ..ObserverConfig::default()
            },
        }
    }
}

/// The object to grasp.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TargetConfig {
    /// Whether there is a target in the scenario.
    pub enabled: bool,
    /// Where it rests, world NED, m.
    pub position_m: [f64; 3],
    /// The gripper catches it when it closes with the tool within this distance, m.
    pub capture_radius_m: f64,
    /// Object width; a gripper closing on it stops at this opening, m (≤ 0.12).
    pub width_m: f64,
}

impl Default for TargetConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            // In front of and below the hover point: at the grasp posture's tool point.
            position_m: [0.52, 0.0, -1.22],
            capture_radius_m: 0.02,
            width_m: 0.05,
        }
    }
}

/// Controller settings beyond the gains file.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ControlConfig {
    /// Largest commanded tilt, rad.
    pub tilt_max_rad: f64,
    /// Inputs older than this are stale and rejected, ms.
    pub max_input_age_ms: f64,
    /// Add the acceleration-feedback terms ν1af, ν2af of wind-observer (the paper's AF).
    pub af: bool,
    /// When AF is switched on or off by a swap, its weight ramps over this long (bumpless).
    pub af_ramp_s: f64,
    /// Bumpless transfer: the difference between the old controller's last ν and the new one's
    /// first decays with this time constant, s.
    pub bumpless_tau_s: f64,
}

impl Default for ControlConfig {
    fn default() -> Self {
        Self {
            tilt_max_rad: 0.6,
            max_input_age_ms: 50.0,
            af: false,
            af_ramp_s: 1.0,
            bumpless_tau_s: 0.3,
        }
    }
}

/// A whole ensemble file, validated.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Ensemble {
    pub ensemble: EnsembleSection,
    #[serde(default)]
    pub realtime: RealtimeConfig,
    #[serde(default)]
    pub vehicle: VehicleParams,
    #[serde(default)]
    pub scenario: ScenarioConfig,
    #[serde(default)]
    pub sensors: SensorConfig,
    #[serde(default)]
    pub estimator: EskfConfig,
    #[serde(default)]
    pub control: ControlConfig,
    #[serde(default)]
    pub wind: WindConfig,
    #[serde(default)]
    pub drag: DragConfig,
    #[serde(default)]
    pub target: TargetConfig,
    /// Arm joint servos and gripper (plant-sim).
    #[serde(default)]
    pub arm_dynamics: MultibodyConfig,
    #[serde(default)]
    pub observer: WindObserverConfig,
    /// arm-ctl: operational space Ω, IK, end-effector PID, grasp sequence.
    #[serde(default)]
    pub arm_ctl: ArmControllerConfig,
    #[serde(rename = "process")]
    pub processes: Vec<ProcessConfig>,
    /// Interchangeable implementations of roles (`aerograsp swap ROLE --to VARIANT`).
    #[serde(default, rename = "variant")]
    pub variants: Vec<VariantConfig>,
    #[serde(default)]
    pub swap: SwapConfig,
    #[serde(default)]
    pub failsafe: FailsafeSection,
    /// Resolved path of the gains file.
    #[serde(skip)]
    pub gains_path: PathBuf,
    #[serde(skip)]
    pub gains: Option<GainsFile>,
    /// The file this was read from.
    #[serde(skip)]
    pub source: PathBuf,
}

impl Ensemble {
    /// Read, parse and validate an ensemble file, and load the gains file it names.
    pub fn load(path: &Path) -> Result<Self, ConfigError> {
        let text = std::fs::read_to_string(path).map_err(|e| ConfigError {
            file: path.display().to_string(),
            line: None,
            field: "(file)".into(),
            message: format!("cannot read: {e}"),
        })?;
        Self::parse(&text, path)
    }

    /// Parse and validate `text` as if read from `path` (relative paths resolve beside it).
    pub fn parse(text: &str, path: &Path) -> Result<Self, ConfigError> {
        let file = path.display().to_string();
        let mut ens: Ensemble = toml::from_str(text).map_err(|e| {
            let line = e.span().map(|s| locate::line_of(text, s.start));
            ConfigError {
                file: file.clone(),
                line,
                field: locate::field_of_toml_error(text, &e),
                message: e.message().trim().replace('\n', " "),
            }
        })?;
        ens.source = path.to_path_buf();
        let err = |field: &str, message: String| ConfigError {
            file: file.clone(),
            line: locate::line_of_path(text, field),
            field: field.to_string(),
            message,
        };
        ens.validate().map_err(|(field, msg)| err(&field, msg))?;
        let base = path.parent().unwrap_or(Path::new("."));
        ens.gains_path = base.join(&ens.ensemble.gains_file);
        let gains = GainsFile::load(&ens.gains_path)
            .map_err(|e| err("ensemble.gains_file", format!("{e}").replace('\n', " ")))?;
        ens.gains = Some(gains);
        for i in 0..ens.variants.len() {
            if let Some(g) = ens.variants[i].gains_file.clone() {
                let loaded = GainsFile::load(base.join(&g)).map_err(|e| {
                    err(
                        &format!("variant[{i}].gains_file"),
                        format!("{e}").replace('\n', " "),
                    )
                })?;
                ens.variants[i].gains = Some(loaded);
            }
        }
        Ok(ens)
    }

    /// Semantic checks; the error is (field path, message).
    fn validate(&self) -> Result<(), (String, String)> {
        let e = &self.ensemble;
        if aerograsp_name_ok(&e.name).is_err() {
            return Err((
                "ensemble.name".into(),
                format!("{:?}: use 1–48 characters of [A-Za-z0-9._-]", e.name),
            ));
        }
        pos_or_zero("ensemble.duration_s", e.duration_s)?;
        positive("ensemble.ready_timeout_s", e.ready_timeout_s)?;
        positive("ensemble.shutdown_timeout_s", e.shutdown_timeout_s)?;
        if self.processes.is_empty() {
            return Err(("process".into(), "no [[process]] entries".into()));
        }
        let mut names = std::collections::BTreeSet::new();
        for (i, p) in self.processes.iter().enumerate() {
            let f = |k: &str| format!("process[{i}].{k}");
            if p.name.is_empty() || aerograsp_name_ok(&p.name).is_err() {
                return Err((f("name"), format!("{:?}: use [A-Za-z0-9._-]", p.name)));
            }
            if !names.insert(p.name.clone()) {
                return Err((f("name"), format!("duplicate process name {:?}", p.name)));
            }
            if !(p.rate_hz.is_finite() && p.rate_hz > 0.0 && p.rate_hz <= 10_000.0) {
                return Err((
                    f("rate_hz"),
                    format!("must be in (0, 10000] Hz, got {}", p.rate_hz),
                ));
            }
            if !(p.phase_us.is_finite()
                && p.phase_us >= 0.0
                && p.phase_us * 1e3 < p.period_ns() as f64)
            {
                return Err((
                    f("phase_us"),
                    format!("must be in [0, period), got {}", p.phase_us),
                ));
            }
            if p.catch_up_cycles > 100 {
                return Err((
                    f("catch_up_cycles"),
                    format!("at most 100, got {}", p.catch_up_cycles),
                ));
            }
            if let Some(t) = &p.trigger {
                if !TRIGGER_TOPICS.contains(&t.as_str()) {
                    return Err((
                        f("trigger"),
                        format!("unknown topic {t:?}; one of {}", TRIGGER_TOPICS.join(", ")),
                    ));
                }
                if p.service == ServiceKind::PlantSim {
                    return Err((f("trigger"), "plant-sim runs on its own clock".into()));
                }
            }
            if let Some(b) = p.budget_us {
                if !(b.is_finite() && b > 0.0) {
                    return Err((f("budget_us"), format!("must be positive, got {b}")));
                }
            }
            if !(1..=99).contains(&p.priority) {
                return Err((f("priority"), format!("must be 1–99, got {}", p.priority)));
            }
        }
        // The ensemble needs each of these roles exactly once.
        for kind in [
            ServiceKind::PlantSim,
            ServiceKind::StateEstimator,
            ServiceKind::AttitudeCtl,
            ServiceKind::PositionCtl,
        ] {
            let n = self.processes.iter().filter(|p| p.service == kind).count();
            if n == 0 {
                return Err((
                    "process".into(),
                    format!(
                        "missing process: no [[process]] runs service {:?}",
                        kind.as_str()
                    ),
                ));
            }
            if n > 1 {
                return Err((
                    "process".into(),
                    format!("service {:?} appears {n} times", kind.as_str()),
                ));
            }
        }
        for kind in [ServiceKind::WindObserver, ServiceKind::ArmCtl] {
            if self.processes.iter().filter(|p| p.service == kind).count() > 1 {
                return Err((
                    "process".into(),
                    format!("service {:?} appears more than once", kind.as_str()),
                ));
            }
        }
        if self.control.af
            && !self
                .processes
                .iter()
                .any(|p| p.service == ServiceKind::WindObserver)
        {
            return Err((
                "control.af".into(),
                "acceleration feedback needs a wind-observer process".into(),
            ));
        }
        self.validate_roles()?;
        let plant = self.plant();
        let physics_ns = plant.period_ns();
        if (1.0e9 / plant.rate_hz - physics_ns as f64).abs() > 0.5 {
            return Err((
                self.field_of(ServiceKind::PlantSim, "rate_hz"),
                "physics period must be a whole number of ns".into(),
            ));
        }
        if plant.rate_hz < 1000.0 {
            return Err((
                self.field_of(ServiceKind::PlantSim, "rate_hz"),
                format!("physics must run at >= 1000 Hz, got {}", plant.rate_hz),
            ));
        }
        // Lockstep needs every loop (and sensor) period to be a whole number of physics ticks.
        for (i, p) in self.processes.iter().enumerate() {
            if !p.period_ns().is_multiple_of(physics_ns) {
                return Err((
                    format!("process[{i}].rate_hz"),
                    format!(
                        "period {} ns is not a multiple of the physics period {} ns",
                        p.period_ns(),
                        physics_ns
                    ),
                ));
            }
        }
        let s = &self.sensors;
        for (k, v) in [
            ("sensors.imu_rate_hz", s.imu_rate_hz),
            ("sensors.mocap_rate_hz", s.mocap_rate_hz),
        ] {
            positive(k, v)?;
            let period = (1e9 / v).round() as u64;
            if !period.is_multiple_of(physics_ns) {
                return Err((
                    k.into(),
                    format!("period {period} ns is not a multiple of the physics period"),
                ));
            }
        }
        pos_or_zero("sensors.mocap_latency_ms", s.mocap_latency_ms)?;
        if s.mocap_latency_ms > 100.0 {
            return Err((
                "sensors.mocap_latency_ms".into(),
                format!("at most 100 ms, got {}", s.mocap_latency_ms),
            ));
        }
        for (k, v) in [
            ("sensors.accel_noise_std_mps2", s.accel_noise_std_mps2),
            ("sensors.gyro_noise_std_radps", s.gyro_noise_std_radps),
            (
                "sensors.mocap_position_noise_std_m",
                s.mocap_position_noise_std_m,
            ),
            (
                "sensors.mocap_attitude_noise_std_rad",
                s.mocap_attitude_noise_std_rad,
            ),
            ("sensors.joint_noise_std_rad", s.joint_noise_std_rad),
        ] {
            pos_or_zero(k, v)?;
        }
        let sc = &self.scenario;
        positive("scenario.takeoff_duration_s", sc.takeoff_duration_s)?;
        pos_or_zero("scenario.takeoff_start_s", sc.takeoff_start_s)?;
        positive("scenario.hover_window_s", sc.hover_window_s)?;
        if sc.hover_point_m[2] > 0.0 {
            return Err((
                "scenario.hover_point_m".into(),
                "z is NED (down): a hover point above ground has z < 0".into(),
            ));
        }
        let c = &self.control;
        if !(c.tilt_max_rad > 0.0 && c.tilt_max_rad < 1.2) {
            return Err((
                "control.tilt_max_rad".into(),
                format!("must be in (0, 1.2), got {}", c.tilt_max_rad),
            ));
        }
        positive("control.max_input_age_ms", c.max_input_age_ms)?;
        self.vehicle
            .validate()
            .map_err(|e| (format!("vehicle.{}", e.field()), e.to_string()))?;
        self.arm_dynamics
            .validate()
            .map_err(|e| (format!("arm_dynamics.{}", e.field()), e.to_string()))?;
        self.arm_ctl
            .validate(&self.vehicle)
            .map_err(|e| (format!("arm_ctl.{}", e.field()), e.to_string()))?;
        let t = &self.target;
        if !(t.capture_radius_m > 0.0 && t.capture_radius_m < 0.2) {
            return Err((
                "target.capture_radius_m".into(),
                format!("must be in (0, 0.2) m, got {}", t.capture_radius_m),
            ));
        }
        if !(t.width_m > 0.0 && t.width_m <= 0.12) {
            return Err((
                "target.width_m".into(),
                format!(
                    "must be in (0, 0.12] m (the gripper's opening), got {}",
                    t.width_m
                ),
            ));
        }
        Ok(())
    }

    /// Roles, variants, scheduled swaps, restart and fail-safe settings.
    fn validate_roles(&self) -> Result<(), (String, String)> {
        if self.processes.len() > MAX_PROCESSES {
            return Err((
                "process".into(),
                format!(
                    "at most {MAX_PROCESSES} processes, got {}",
                    self.processes.len()
                ),
            ));
        }
        let mut roles = std::collections::BTreeSet::new();
        for (i, p) in self.processes.iter().enumerate() {
            let f = |k: &str| format!("process[{i}].{k}");
            for (k, v) in [
                ("restart_delay_s", p.restart_delay_s),
                ("restart_delay_max_s", p.restart_delay_max_s),
                ("restart_window_s", p.restart_window_s),
            ] {
                positive(&f(k), v)?;
            }
            if p.restart_delay_max_s < p.restart_delay_s {
                return Err((
                    f("restart_delay_max_s"),
                    "must be >= restart_delay_s".into(),
                ));
            }
            if p.miss_limit == 0 {
                return Err((f("miss_limit"), "must be at least 1".into()));
            }
            match &p.role {
                Some(r) => {
                    if aerograsp_name_ok(r).is_err() {
                        return Err((f("role"), format!("{r:?}: use [A-Za-z0-9._-]")));
                    }
                    if !roles.insert(r.clone()) {
                        return Err((f("role"), format!("role {r:?} is filled twice")));
                    }
                    if !SWAPPABLE.contains(&p.service) {
                        return Err((
                            f("role"),
                            format!(
                                "service {:?} cannot fill a swappable role (only {})",
                                p.service.as_str(),
                                SWAPPABLE
                                    .iter()
                                    .map(|k| k.as_str())
                                    .collect::<Vec<_>>()
                                    .join(", ")
                            ),
                        ));
                    }
                    for (key, v) in [
                        ("variant", &p.variant),
                        ("standby_variant", &p.standby_variant),
                    ] {
                        if let Some(v) = v {
                            if self.variant(r, v).is_none() {
                                return Err((
                                    f(key),
                                    format!("no [[variant]] {v:?} for role {r:?}"),
                                ));
                            }
                        }
                    }
                    if p.standby_variant.is_some() && !p.standby {
                        return Err((f("standby_variant"), "needs `standby = true`".into()));
                    }
                }
                None => {
                    if p.standby {
                        return Err((f("standby"), "a standby needs a role".into()));
                    }
                    if p.variant.is_some() {
                        return Err((f("variant"), "a variant needs a role".into()));
                    }
                    if p.on_miss == OnMiss::FailOver {
                        return Err((f("on_miss"), "fail-over needs a role with a standby".into()));
                    }
                }
            }
            if p.on_miss == OnMiss::FailOver && !p.standby {
                return Err((f("on_miss"), "fail-over needs `standby = true`".into()));
            }
        }
        let has_observer = self
            .processes
            .iter()
            .any(|p| p.service == ServiceKind::WindObserver);
        let mut seen = std::collections::BTreeSet::new();
        for (i, v) in self.variants.iter().enumerate() {
            let f = |k: &str| format!("variant[{i}].{k}");
            if aerograsp_name_ok(&v.name).is_err() {
                return Err((f("name"), format!("{:?}: use [A-Za-z0-9._-]", v.name)));
            }
            if !roles.contains(&v.role) {
                return Err((f("role"), format!("no [[process]] fills role {:?}", v.role)));
            }
            if !seen.insert((v.role.clone(), v.name.clone())) {
                return Err((
                    f("name"),
                    format!("duplicate variant {:?} of role {:?}", v.name, v.role),
                ));
            }
            if v.af == Some(true) && !has_observer {
                return Err((
                    f("af"),
                    "acceleration feedback needs a wind-observer process".into(),
                ));
            }
            pos_or_zero(&f("fault_at_s"), v.fault_at_s)?;
            if v.command.first().is_some_and(|c| c.is_empty()) {
                return Err((f("command"), "empty program name".into()));
            }
        }
        let mut last = 0.0;
        for (i, s) in self.scenario.swaps.iter().enumerate() {
            let f = |k: &str| format!("scenario.swaps[{i}].{k}");
            if !(s.at_s.is_finite() && s.at_s > 0.0) {
                return Err((f("at_s"), format!("must be positive, got {}", s.at_s)));
            }
            if s.at_s <= last {
                return Err((f("at_s"), "swaps must be in increasing time order".into()));
            }
            if s.at_s - last < 4.0 * self.swap.lead_s && i > 0 {
                return Err((
                    f("at_s"),
                    format!(
                        "less than 4 × swap.lead_s ({} s) after the previous swap",
                        self.swap.lead_s
                    ),
                ));
            }
            last = s.at_s;
            if !roles.contains(&s.role) {
                return Err((f("role"), format!("no [[process]] fills role {:?}", s.role)));
            }
            if self.variant(&s.role, &s.to).is_none() {
                return Err((
                    f("to"),
                    format!("no [[variant]] {:?} for role {:?}", s.to, s.role),
                ));
            }
        }
        let w = &self.swap;
        positive("swap.ready_timeout_s", w.ready_timeout_s)?;
        positive("swap.commit_margin_ms", w.commit_margin_ms)?;
        pos_or_zero("swap.retire_after_ms", w.retire_after_ms)?;
        positive("swap.lead_s", w.lead_s)?;
        if w.trial_cycles == 0 {
            return Err(("swap.trial_cycles".into(), "must be at least 1".into()));
        }
        // Lockstep: the trial runs between the join and the flip tick, lead_s long.
        for s in &self.scenario.swaps {
            if let Some((_, p)) = self.role(&s.role) {
                let cycles = (w.lead_s * p.rate_hz).floor() as u32;
                if cycles < w.trial_cycles {
                    return Err((
                        "swap.lead_s".into(),
                        format!(
                            "{} s is only {cycles} cycles of role {:?} at {} Hz; a trial needs swap.trial_cycles = {}",
                            w.lead_s, s.role, p.rate_hz, w.trial_cycles
                        ),
                    ));
                }
            }
        }
        let fs = &self.failsafe;
        pos_or_zero("failsafe.hold_s", fs.hold_s)?;
        if !(fs.descent_rate_mps > 0.0 && fs.descent_rate_mps <= 3.0) {
            return Err((
                "failsafe.descent_rate_mps".into(),
                format!("must be in (0, 3] m/s, got {}", fs.descent_rate_mps),
            ));
        }
        positive("failsafe.descent_accel_gain", fs.descent_accel_gain)?;
        if !(fs.max_tilt_rad > 0.0 && fs.max_tilt_rad <= 1.0) {
            return Err((
                "failsafe.max_tilt_rad".into(),
                format!("must be in (0, 1] rad, got {}", fs.max_tilt_rad),
            ));
        }
        positive("failsafe.ground_altitude_m", fs.ground_altitude_m)?;
        Ok(())
    }

    /// The process filling `role`, with its index.
    pub fn role(&self, role: &str) -> Option<(usize, &ProcessConfig)> {
        self.processes
            .iter()
            .enumerate()
            .find(|(_, p)| p.role.as_deref() == Some(role))
    }

    /// The variant `name` of `role`.
    pub fn variant(&self, role: &str, name: &str) -> Option<&VariantConfig> {
        self.variants
            .iter()
            .find(|v| v.role == role && v.name == name)
    }

    /// Every variant of `role`, in file order.
    pub fn variants_of<'a>(&'a self, role: &'a str) -> impl Iterator<Item = &'a VariantConfig> {
        self.variants.iter().filter(move |v| v.role == role)
    }

    /// Make this (child's) copy of the ensemble what variant `name` of `role` says: AF and
    /// gains. The command is the supervisor's business.
    pub fn apply_variant(&mut self, role: &str, name: &str) -> Result<(), String> {
        let v = self
            .variant(role, name)
            .ok_or_else(|| format!("no variant {name:?} of role {role:?}"))?
            .clone();
        if let Some(af) = v.af {
            self.control.af = af;
        }
        if let Some(g) = v.gains {
            self.gains = Some(g);
        }
        Ok(())
    }

    fn field_of(&self, kind: ServiceKind, key: &str) -> String {
        let i = self
            .processes
            .iter()
            .position(|p| p.service == kind)
            .unwrap_or(0);
        format!("process[{i}].{key}")
    }

    /// The plant-sim process (validation guarantees exactly one).
    pub fn plant(&self) -> &ProcessConfig {
        self.processes
            .iter()
            .find(|p| p.service == ServiceKind::PlantSim)
            .expect("validated: exactly one plant-sim")
    }

    pub fn process(&self, name: &str) -> Option<(usize, &ProcessConfig)> {
        self.processes
            .iter()
            .enumerate()
            .find(|(_, p)| p.name == name)
    }

    pub fn physics_dt_ns(&self) -> u64 {
        self.plant().period_ns()
    }

    pub fn gains(&self) -> &GainsFile {
        self.gains.as_ref().expect("validated: gains loaded")
    }

    /// Effective scheduling of a process (its own setting, else the ensemble's).
    pub fn sched_of(&self, p: &ProcessConfig) -> Sched {
        p.sched.unwrap_or(self.realtime.sched)
    }

    pub fn lock_memory_of(&self, p: &ProcessConfig) -> bool {
        p.lock_memory.unwrap_or(self.realtime.lock_memory)
    }
}

fn aerograsp_name_ok(s: &str) -> Result<(), ()> {
    let ok = !s.is_empty()
        && s.len() <= 48
        && s.chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_' || c == '.');
    if ok {
        Ok(())
    } else {
        Err(())
    }
}

fn positive(field: &str, v: f64) -> Result<(), (String, String)> {
    if v.is_finite() && v > 0.0 {
        Ok(())
    } else {
        Err((field.into(), format!("must be positive, got {v}")))
    }
}

fn pos_or_zero(field: &str, v: f64) -> Result<(), (String, String)> {
    if v.is_finite() && v >= 0.0 {
        Ok(())
    } else {
        Err((field.into(), format!("must be >= 0, got {v}")))
    }
}

#[cfg(test)]
mod tests;
