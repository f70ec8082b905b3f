//! Ensemble files: which processes run, at what rates and budgets, with what scheduling, scenario,
//! sensors, estimator and gains. Every error names the file, the line and the field; a file that
//! does not validate starts nothing.
//!
//! One file per section (group), its checks beside it: `ensemble.rs` (`[ensemble]`,
//! `[realtime]`), `process.rs` (`[[process]]`), `roles.rs` (`[[variant]]`, `[swap]`, the
//! swappable-role table), `scenario.rs` (`[scenario]`, `[target]`), `sensors.rs`, `wind.rs`
//! (`[wind]`, `[observer]`), `control.rs`, `failsafe.rs`; the shared rules in `check.rs`. This
//! file reads a whole ensemble and checks what spans sections.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

use serde::Deserialize;

mod check;
mod control;
mod ensemble;
mod error;
mod failsafe;
mod flight;
mod gains;
mod locate;
mod mavlink;
mod mocap;
mod placement;
mod process;
mod roles;
mod scenario;
mod sensors;
mod supervisor;
mod wind;
mod zenoh;

pub use aerograsp_disturbance::{
    AccelKalmanConfig, DragConfig, DrydenConfig, FanGustConfig, ObserverConfig,
};
pub use aerograsp_estimation::EskfConfig;
pub use aerograsp_hinf::GainsFile;
pub use aerograsp_manipulation::ArmControllerConfig;
pub use aerograsp_models::multibody::MultibodyConfig;
pub use aerograsp_models::{PlantMismatchConfig, VehicleParams};
/// The upper bound of every timeout, delay and ready/shutdown time of an ensemble file, s.
pub use check::MAX_TIMEOUT_S;
pub use control::ControlConfig;
pub use ensemble::{
    duration_limit_s, EnsembleSection, Mode, RealtimeConfig, Sched, MAX_DURATION_S,
    MAX_RECORDED_DURATION_S,
};
pub use error::{ConfigError, FieldError, UnknownVariant};
pub use failsafe::FailsafeConfig;
pub use flight::FlightConfig;
pub use mavlink::{MavlinkConfig, MavlinkSimConfig, MavlinkUrl, SetpointKind, SimMode};
pub use mocap::{MocapUdpConfig, MocapUdpSimConfig};
pub use placement::{
    cpu_list, LockstepPlacement, PlacementConfig, PlacementPlan, ProcessPlacement,
    RealtimePlacement, MAX_CPU,
};
pub use process::{
    OnMiss, ProcessConfig, RestartPolicy, Scheduling, ServiceKind, Supervision, Timing,
    TRIGGER_TOPICS,
};
pub use roles::{
    Criticality, Fault, ScheduledSwap, SwapConfig, SwappableRole, VariantConfig, MAX_PROCESSES,
    SWAPPABLE_ROLES,
};
pub use scenario::{ScenarioConfig, TargetConfig};
pub use sensors::SensorConfig;
pub use supervisor::SupervisorConfig;
pub use wind::{WindConfig, WindModel, WindObserverConfig};
pub use zenoh::{
    zenoh_endpoint_ok, zenoh_sample_topics, ZenohConfig, ZENOH_DEFAULT_RATE_HZ, ZENOH_EVENT_TOPICS,
    ZENOH_MAX_RATE_HZ,
};

use check::{require, NAME_HINT};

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
    /// The simulated vehicle drawn off the controllers' model (plant-sim only).
    #[serde(default)]
    pub plant_mismatch: PlantMismatchConfig,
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
    pub failsafe: FailsafeConfig,
    /// The supervisor's own scheduling and its watchdogs' thresholds.
    #[serde(default)]
    pub supervisor: SupervisorConfig,
    /// How the run judges its own flight.
    #[serde(default)]
    pub flight: FlightConfig,
    /// Which CPU each process runs on (the supervisor's plan).
    #[serde(default)]
    pub placement: PlacementConfig,
    /// mavlink-bridge's link to an autopilot (needed when a mavlink-bridge process runs).
    #[serde(default)]
    pub mavlink: Option<MavlinkConfig>,
    /// plant-sim speaking MAVLink as an autopilot would (the bridge's test rig).
    #[serde(default)]
    pub mavlink_sim: Option<MavlinkSimConfig>,
    /// mocap-udp: motion capture from a UDP pose stream (needed when a mocap-udp process runs).
    #[serde(default)]
    pub mocap_udp: Option<MocapUdpConfig>,
    /// plant-sim sending its motion-capture poses over UDP (mocap-udp's test rig).
    #[serde(default)]
    pub mocap_udp_sim: Option<MocapUdpSimConfig>,
    /// The ground link: with it the supervisor starts `aerograsp zenoh-bridge` beside the run.
    #[serde(default)]
    pub zenoh: Option<ZenohConfig>,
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
        ens.validate().map_err(|e| err(&e.field, e.message))?;
        let base = path.parent().unwrap_or(Path::new("."));
        ens.gains_path = base.join(&ens.ensemble.gains_file);
        let gains = GainsFile::load(&ens.gains_path)
            .map_err(|e| err("ensemble.gains_file", format!("{e}").replace('\n', " ")))?;
        let all_loops = [ServiceKind::PositionCtl, ServiceKind::AttitudeCtl];
        let rel = ens.ensemble.gains_file.clone();
        ens.check_gains_stability(
            "ensemble.gains_file",
            &rel,
            &ens.gains_path,
            &gains,
            &all_loops,
        )
        .map_err(|e| err(&e.field, e.message))?;
        ens.gains = Some(gains);
        // Again with the gains loaded: a body-rate outer gain taken from them.
        if let Some(m) = ens.mavlink.clone() {
            ens.validate_bridge_loops(&m)
                .map_err(|e| err(&e.field, e.message))?;
        }
        for i in 0..ens.variants.len() {
            if let Some(g) = ens.variants[i].gains_file.clone() {
                let field = format!("variant[{i}].gains_file");
                let loaded = GainsFile::load(base.join(&g))
                    .map_err(|e| err(&field, format!("{e}").replace('\n', " ")))?;
                let loops = ens.services_of_role(&ens.variants[i].role);
                ens.check_gains_stability(&field, &g, &base.join(&g), &loaded, &loops)
                    .map_err(|e| err(&e.field, e.message))?;
                ens.variants[i].gains = Some(loaded);
            }
        }
        Ok(ens)
    }

    /// Semantic checks, section by section, then what spans sections; the first failure.
    fn validate(&self) -> Result<(), FieldError> {
        self.ensemble.validate()?;
        self.realtime.validate()?;
        require(!self.processes.is_empty(), "process", || {
            "no [[process]] entries".into()
        })?;
        let mut names = BTreeSet::new();
        for (i, p) in self.processes.iter().enumerate() {
            let f = |k: &str| format!("process[{i}].{k}");
            check::name(&f("name"), &p.name, NAME_HINT)?;
            require(names.insert(p.name.clone()), &f("name"), || {
                format!("duplicate process name {:?}", p.name)
            })?;
            p.validate(i)?;
        }
        self.validate_services()?;
        self.validate_roles()?;
        failsafe::validate(&self.failsafe)?;
        self.validate_supervisor()?;
        self.flight.validate()?;
        self.placement.validate()?;
        self.validate_physics_ticks()?;
        self.sensors.validate(self.physics_dt_ns())?;
        self.scenario.validate()?;
        if let Err(message) = self.check_duration(self.ensemble.duration_s) {
            return Err(FieldError::new("ensemble.duration_s", message));
        }
        self.control.validate()?;
        self.vehicle
            .validate()
            .map_err(|e| FieldError::new(format!("vehicle.{}", e.field()), e.to_string()))?;
        self.arm_dynamics
            .validate()
            .map_err(|e| FieldError::new(format!("arm_dynamics.{}", e.field()), e.to_string()))?;
        self.arm_ctl
            .validate(&self.vehicle)
            .map_err(|e| FieldError::new(format!("arm_ctl.{}", e.field()), e.to_string()))?;
        self.target.validate()?;
        let held = self.arm_ctl.grasp.held_opening_m;
        require(
            !self.target.sensed || held <= self.target.width_m,
            "arm_ctl.grasp.held_opening_m",
            || {
                format!(
                    "{held} m is wider than the object (target.width_m = {} m): a sensing arm-ctl would believe it holds the object before the gripper has closed on it",
                    self.target.width_m
                )
            },
        )?;
        self.plant_mismatch
            .validate()
            .map_err(|e| FieldError::new(format!("plant_mismatch.{}", e.field()), e.to_string()))?;
        if let Some(z) = &self.zenoh {
            z.validate()?;
        }
        self.validate_mavlink()
    }

    /// MAVLink runs in real time only (a UDP peer cannot be stepped by the sim clock); a bridge
    /// needs its `[mavlink]` link, and the autopilot then flies the attitude loop. With
    /// mavlink-sim in the same file the two ends must be able to talk: ids, thrust scale, a
    /// link timeout the sim's heartbeat can keep alive, and the bridge sending to the sim.
    fn validate_mavlink(&self) -> Result<(), FieldError> {
        let bridge = self
            .processes
            .iter()
            .find(|p| p.service == ServiceKind::MavlinkBridge);
        if let Some(m) = &self.mavlink {
            m.validate()?;
            require(
                (m.system_id, m.component_id) != (m.target_system, m.target_component),
                "mavlink.target_component",
                || {
                    "the autopilot's ids are the bridge's own: its own HEARTBEAT, echoed by a router, would keep the link alive".into()
                },
            )?;
        }
        if let Some(p) = bridge {
            require(self.mavlink.is_some(), "mavlink", || {
                "a mavlink-bridge process needs a [mavlink] section (its url)".into()
            })?;
            require(
                p.timing.rate_hz >= self.sensors.imu_rate_hz,
                "process",
                || {
                    format!(
                    "mavlink-bridge at {} Hz cannot relay the IMU's {} Hz (sensors.imu_rate_hz)",
                    p.timing.rate_hz, self.sensors.imu_rate_hz
                )
                },
            )?;
        }
        if let Some(m) = &self.mavlink {
            self.validate_bridge_loops(m)?;
        }
        if let Some(sim) = &self.mavlink_sim {
            sim.validate()?;
            require(bridge.is_some(), "mavlink_sim", || {
                "plant-sim speaking MAVLink needs a mavlink-bridge process to fly it".into()
            })?;
            let m = self.mavlink.as_ref().expect("checked above");
            match (MavlinkUrl::parse(&sim.url), MavlinkUrl::parse(&m.url)) {
                (Ok(MavlinkUrl::Serial { path: sim_path, .. }), bridge_url) => {
                    let ok = match &bridge_url {
                        Ok(MavlinkUrl::Serial { path, .. }) => *path != sim_path,
                        _ => false,
                    };
                    require(ok, "mavlink.url", || {
                        format!(
                            "mavlink-sim is on the serial port {sim_path}, so the bridge must be \
                             on the other end of its null modem: serial:PATH:BAUD with another \
                             tty than mavlink-sim's"
                        )
                    })?;
                }
                (_, bridge_url) => require(
                    matches!(bridge_url, Ok(MavlinkUrl::UdpOut(_))),
                    "mavlink.url",
                    || {
                        "mavlink-sim listens (udpin), so the bridge must send to it: \
                         udpout:HOST:PORT"
                            .into()
                    },
                )?,
            }
            require(
                (m.target_system, m.target_component) == (sim.system_id, sim.component_id),
                "mavlink.target_system",
                || {
                    format!(
                        "the bridge expects autopilot {}/{}, mavlink-sim is {}/{}",
                        m.target_system, m.target_component, sim.system_id, sim.component_id
                    )
                },
            )?;
            require(
                m.thrust_full_n == sim.thrust_full_n,
                "mavlink.thrust_full_n",
                || {
                    format!(
                    "{} N here, {} N in [mavlink_sim]: the two ends would scale thrust differently",
                    m.thrust_full_n, sim.thrust_full_n
                )
                },
            )?;
            require(
                m.link_timeout_s * sim.heartbeat_rate_hz >= 2.0,
                "mavlink.link_timeout_s",
                || {
                    format!(
                        "{} s holds fewer than two of mavlink-sim's heartbeats ({} Hz): the link would flap",
                        m.link_timeout_s, sim.heartbeat_rate_hz
                    )
                },
            )?;
        }
        self.check_mode(self.ensemble.mode)?;
        self.validate_mocap_udp(bridge.is_some() as usize)
    }

    /// The loops a bridge closes or feeds: the body-rate outer loop runs once per position-loop
    /// period, so its gain times that period must stay small (0.3: a discrete P loop with a
    /// period's delay keeps its phase margin); with the autopilot's estimate and mavlink-sim
    /// in the file, the estimate must come at least as often as the position loop runs, and
    /// as often as the wind observer's translational step assumes (it steps on each state).
    fn validate_bridge_loops(&self, m: &MavlinkConfig) -> Result<(), FieldError> {
        let position_hz = self
            .processes
            .iter()
            .find(|p| p.service == ServiceKind::PositionCtl)
            .map(|p| p.timing.rate_hz);
        if m.setpoint == SetpointKind::BodyRate {
            if let (Some(hz), Some(g)) = (position_hz, self.gains.as_ref()) {
                let r = g.rotation;
                for i in 0..3 {
                    let k = match m.attitude_gain_per_s[i] {
                        k if k > 0.0 => k,
                        _ => r.k_p[i] / r.k_d[i],
                    };
                    require(k / hz <= 0.3, "mavlink.attitude_gain_per_s", || {
                        format!(
                            "axis {i}: {k:.2} rad/s per rad at the position loop's {hz} Hz is \
                             {:.2} per period, above 0.3: the outer loop would ring or diverge",
                            k / hz
                        )
                    })?;
                }
            }
        }
        if let (true, Some(sim)) = (m.use_autopilot_ekf, &self.mavlink_sim) {
            let observer_hz = self
                .processes
                .iter()
                .any(|p| p.service == ServiceKind::WindObserver)
                .then(|| 1.0 / self.observer.translational.kalman.dt_s);
            let need = position_hz
                .into_iter()
                .chain(observer_hz)
                .fold(0.0, f64::max);
            require(
                sim.estimate_rate_hz >= need - 1e-9,
                "mavlink_sim.estimate_rate_hz",
                || {
                    format!(
                        "{} Hz: with use_autopilot_ekf the estimate is the vehicle_state and must \
                         come at least at {need} Hz (the position loop's rate, and the wind \
                         observer's translational step)",
                        sim.estimate_rate_hz
                    )
                },
            )?;
        }
        Ok(())
    }

    /// What a run in `mode` cannot have (checked for the file's mode and for `--mode`): the
    /// UDP links run in real time only, a UDP peer is not stepped by the sim clock.
    pub fn check_mode(&self, mode: Mode) -> Result<(), FieldError> {
        if mode == Mode::Realtime {
            return Ok(());
        }
        let udp = self.processes.iter().any(|p| {
            matches!(
                p.service,
                ServiceKind::MavlinkBridge | ServiceKind::MocapUdp
            )
        }) || self.mavlink_sim.is_some()
            || self.mocap_udp_sim.is_some();
        require(!udp, "ensemble.mode", || {
            "MAVLink and UDP motion capture run in real time only: a UDP peer is not stepped by \
             the sim clock"
                .into()
        })
    }

    /// mocap-udp: one at most, with its `[mocap_udp]`, and the only source of motion capture
    /// (plant-sim then publishes none; a mavlink-bridge would be a second).
    fn validate_mocap_udp(&self, bridges: usize) -> Result<(), FieldError> {
        let n = self
            .processes
            .iter()
            .filter(|p| p.service == ServiceKind::MocapUdp)
            .count();
        mocap::validate_pair(self.mocap_udp.as_ref(), self.mocap_udp_sim.as_ref(), n)?;
        require(n == 0 || bridges == 0, "process", || {
            "mocap-udp and mavlink-bridge would both publish mocap_pose: use one".into()
        })
    }

    /// Whether a mavlink-bridge carries the vehicle's sensors: plant-sim then publishes no IMU
    /// or motion capture of its own on the bus, whatever else the file says.
    pub fn sensors_from_bridge(&self) -> bool {
        self.processes
            .iter()
            .any(|p| p.service == ServiceKind::MavlinkBridge)
    }

    /// Whether a mocap-udp process supplies the motion capture (plant-sim then publishes none).
    pub fn mocap_from_udp(&self) -> bool {
        self.processes
            .iter()
            .any(|p| p.service == ServiceKind::MocapUdp)
    }

    /// The services the ensemble needs exactly once, those it may have once, and AF's observer.
    fn validate_services(&self) -> Result<(), FieldError> {
        let count = |kind| self.processes.iter().filter(|p| p.service == kind).count();
        // With a mavlink-bridge the autopilot's own attitude loop flies the setpoints: an
        // attitude-ctl beside it would command rotors nobody drives.
        let bridged = count(ServiceKind::MavlinkBridge) > 0;
        require(
            !bridged || count(ServiceKind::AttitudeCtl) == 0,
            "process",
            || {
                "a mavlink-bridge sends attitude setpoints to the autopilot, whose attitude loop \
             flies them: remove the attitude-ctl process"
                    .into()
            },
        )?;
        let attitude = (!bridged).then_some(ServiceKind::AttitudeCtl);
        // The autopilot's estimate is the vehicle_state: a state-estimator would be a second.
        let autopilot_ekf = bridged && self.mavlink.as_ref().is_some_and(|m| m.use_autopilot_ekf);
        require(
            !autopilot_ekf || count(ServiceKind::StateEstimator) == 0,
            "mavlink.use_autopilot_ekf",
            || {
                "the bridge publishes the autopilot's estimate as vehicle_state: remove the \
                 state-estimator process (or set use_autopilot_ekf = false)"
                    .into()
            },
        )?;
        let estimator = (!autopilot_ekf).then_some(ServiceKind::StateEstimator);
        for kind in [
            Some(ServiceKind::PlantSim),
            estimator,
            attitude,
            Some(ServiceKind::PositionCtl),
        ]
        .into_iter()
        .flatten()
        {
            let n = count(kind);
            require(n != 0, "process", || {
                format!(
                    "missing process: no [[process]] runs service {:?}",
                    kind.as_str()
                )
            })?;
            require(n == 1, "process", || {
                format!("service {:?} appears {n} times", kind.as_str())
            })?;
        }
        for kind in [
            ServiceKind::WindObserver,
            ServiceKind::ArmCtl,
            ServiceKind::MavlinkBridge,
        ] {
            require(count(kind) <= 1, "process", || {
                format!("service {:?} appears more than once", kind.as_str())
            })?;
        }
        require(
            !self.control.af || count(ServiceKind::WindObserver) > 0,
            "control.af",
            || "acceleration feedback needs a wind-observer process".into(),
        )
    }

    /// The physics period is a whole number of ns, at least 1 kHz, and (lockstep) every loop's
    /// period is a whole number of physics ticks.
    fn validate_physics_ticks(&self) -> Result<(), FieldError> {
        let plant = &self.plant().timing;
        let physics_ns = plant.period_ns();
        let plant_rate = self.field_of(ServiceKind::PlantSim, "rate_hz");
        require(
            (1.0e9 / plant.rate_hz - physics_ns as f64).abs() <= 0.5,
            &plant_rate,
            || "physics period must be a whole number of ns".into(),
        )?;
        require(plant.rate_hz >= 1000.0, &plant_rate, || {
            format!("physics must run at >= 1000 Hz, got {}", plant.rate_hz)
        })?;
        for (i, p) in self.processes.iter().enumerate() {
            let period_ns = p.timing.period_ns();
            require(
                period_ns.is_multiple_of(physics_ns),
                &format!("process[{i}].rate_hz"),
                || {
                    format!(
                        "period {period_ns} ns is not a multiple of the physics period {physics_ns} ns"
                    )
                },
            )?;
        }
        Ok(())
    }

    /// A run of `duration_s` fits what this ensemble allocates from it (its trace, if recorded);
    /// else the one-line reason.
    pub fn check_duration(&self, duration_s: f64) -> Result<(), String> {
        let (max, why) = duration_limit_s(self.scenario.record_trace);
        if duration_s.is_finite() && (0.0..=max).contains(&duration_s) {
            Ok(())
        } else {
            Err(format!("{duration_s} s: {why} {max} s"))
        }
    }

    /// A check that failed after loading (one that depends on the machine, such as a CPU it
    /// lacks) as the file's error: its file, line and field.
    pub fn field_error(&self, e: FieldError) -> ConfigError {
        let line = std::fs::read_to_string(&self.source)
            .ok()
            .and_then(|text| locate::line_of_path(&text, &e.field));
        ConfigError {
            file: self.source.display().to_string(),
            line,
            field: e.field,
            message: e.message,
        }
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
    pub fn apply_variant(&mut self, role: &str, name: &str) -> Result<(), UnknownVariant> {
        let v = self
            .variant(role, name)
            .ok_or_else(|| UnknownVariant {
                role: role.into(),
                name: name.into(),
            })?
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
        self.plant().timing.period_ns()
    }

    pub fn gains(&self) -> &GainsFile {
        self.gains.as_ref().expect("validated: gains loaded")
    }

    /// Effective scheduling of a process (its own setting, else the ensemble's).
    pub fn sched_of(&self, p: &ProcessConfig) -> Sched {
        p.scheduling.sched.unwrap_or(self.realtime.sched)
    }

    pub fn lock_memory_of(&self, p: &ProcessConfig) -> bool {
        p.scheduling
            .lock_memory
            .unwrap_or(self.realtime.lock_memory)
    }
}

#[cfg(test)]
mod tests;
#[cfg(test)]
mod tests_validation;
