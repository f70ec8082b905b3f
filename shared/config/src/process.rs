//! `[[process]]`: which service a process runs, and its timing, scheduling and supervision.
//!
//! The file keeps one flat table per process; [`ProcessConfig`] groups its fields. The grouping is
//! not `#[serde(flatten)]`: flatten cannot refuse unknown fields (`deny_unknown_fields` is ignored
//! under it) and buffers the values, so a type error would lose its line. Instead the flat
//! [`ProcessEntry`] is what serde reads, with `deny_unknown_fields`, and it becomes the grouped
//! [`ProcessConfig`] (`#[serde(from)]`).

use aerograsp_bus::Topic;
use aerograsp_samples::{
    AttitudeSetpoint, ImuSample, JointState, MocapPose, RotorCommand, VehicleState,
};
use serde::Deserialize;

use crate::check::{self, require};
use crate::{FieldError, Sched};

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
    /// The link to a real autopilot over MAVLink: stands where plant-sim's sensors stand.
    MavlinkBridge,
    /// Motion capture from a UDP pose stream, onto `mocap_pose`.
    MocapUdp,
}

impl ServiceKind {
    /// Every kind.
    pub const ALL: [ServiceKind; 8] = [
        ServiceKind::PlantSim,
        ServiceKind::StateEstimator,
        ServiceKind::AttitudeCtl,
        ServiceKind::PositionCtl,
        ServiceKind::WindObserver,
        ServiceKind::ArmCtl,
        ServiceKind::MavlinkBridge,
        ServiceKind::MocapUdp,
    ];

    pub fn as_str(&self) -> &'static str {
        match self {
            ServiceKind::PlantSim => "plant-sim",
            ServiceKind::StateEstimator => "state-estimator",
            ServiceKind::AttitudeCtl => "attitude-ctl",
            ServiceKind::PositionCtl => "position-ctl",
            ServiceKind::WindObserver => "wind-observer",
            ServiceKind::ArmCtl => "arm-ctl",
            ServiceKind::MavlinkBridge => "mavlink-bridge",
            ServiceKind::MocapUdp => "mocap-udp",
        }
    }
    /// The loop rates a service may run at, Hz (DESIGN.md's table: physics ≥ 1 kHz, estimator,
    /// observer and attitude loop 500 Hz, position loop 100 Hz, arm 100–200 Hz), with room either
    /// side; the gains check then judges the controllers' rates exactly. Below the minimum the
    /// loop cannot do its job (an attitude loop at 0.1 Hz), above the maximum it cannot keep its
    /// deadlines on the machines this runs on, or outruns its inputs.
    pub fn rate_bounds_hz(&self) -> (f64, f64) {
        match self {
            ServiceKind::PlantSim => (1000.0, 10_000.0),
            ServiceKind::StateEstimator => (100.0, 2000.0),
            ServiceKind::AttitudeCtl => (100.0, 2000.0),
            ServiceKind::PositionCtl => (20.0, 1000.0),
            ServiceKind::WindObserver => (50.0, 2000.0),
            ServiceKind::ArmCtl => (20.0, 1000.0),
            // It relays each IMU sample as it comes: at least the IMU's rate.
            ServiceKind::MavlinkBridge => (100.0, 4000.0),
            // Polls its socket; the kernel stamps arrivals, so the rate only bounds the age.
            ServiceKind::MocapUdp => (50.0, 2000.0),
        }
    }
    pub fn parse(s: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.as_str() == s)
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

/// Topics a loop can be triggered by.
pub const TRIGGER_TOPICS: &[&str] = &[
    <ImuSample as Topic>::NAME,
    <MocapPose as Topic>::NAME,
    <JointState as Topic>::NAME,
    <VehicleState as Topic>::NAME,
    <AttitudeSetpoint as Topic>::NAME,
    <RotorCommand as Topic>::NAME,
];

/// One `[[process]]`.
#[derive(Debug, Clone, Deserialize)]
#[serde(from = "ProcessEntry")]
pub struct ProcessConfig {
    /// Unique name; used in the summary and in node names.
    pub name: String,
    /// Built-in service to run (`plant-sim`, `state-estimator`, `attitude-ctl`, `position-ctl`,
    /// `wind-observer`, `arm-ctl`).
    pub service: ServiceKind,
    /// Another executable speaking the same samples, run instead of the built-in one.
    pub command: Vec<String>,
    /// When each cycle runs and how long it may take.
    pub timing: Timing,
    /// How the operating system schedules the process (real time).
    pub scheduling: Scheduling,
    /// What the supervisor does when the process misses deadlines or exits.
    pub supervision: Supervision,
    /// The role this process fills (`attitude`, `position`): what `aerograsp swap` names.
    pub role: Option<String>,
    /// The variant it starts as (a `[[variant]]` of its role); default: the process as written.
    pub variant: Option<String>,
    /// Keep a hot standby running beside it (takes over when it dies).
    pub standby: bool,
    /// The standby's variant: a fixed fallback controller (ros2_control's fallback). Default:
    /// the variant in control, so a swap replaces the standby too.
    pub standby_variant: Option<String>,
}

/// When a process's cycles run.
#[derive(Debug, Clone, PartialEq)]
pub struct Timing {
    /// Loop rate; for plant-sim the physics rate.
    pub rate_hz: f64,
    /// Real time: run each cycle when a new sample of this topic is published (an input-triggered
    /// loop, like PX4's rate controller on gyro updates) instead of on the timer; the period then
    /// bounds how long it waits. One of TRIGGER_TOPICS.
    pub trigger: Option<String>,
    /// Real time: start offset of each cycle within its period, µs, so that a consumer runs
    /// just after its producer (plant → estimator → controllers) instead of racing it.
    pub phase_us: f64,
    /// Real time, timed loops: how many missed period boundaries are still run late (back to
    /// back) before the loop skips ahead. 0 = always skip (ArduPilot/PX4 behaviour).
    pub catch_up_cycles: u32,
    /// Execution-time budget per cycle, µs (defaults to half the period).
    pub budget_us: Option<f64>,
}

/// How the operating system schedules a process; unset fields take `[realtime]`'s.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Scheduling {
    pub sched: Option<Sched>,
    /// SCHED_FIFO priority 1–99 when `sched = "fifo"`.
    pub priority: i32,
    /// CPUs to pin the process to.
    pub cpus: Vec<usize>,
    pub lock_memory: Option<bool>,
}

/// What the supervisor does about a process that misses deadlines or exits.
#[derive(Debug, Clone, PartialEq)]
pub struct Supervision {
    pub on_miss: OnMiss,
    pub restart: RestartPolicy,
    /// Deadline misses within one second that count as failing (`on_miss = "fail-over"`).
    pub miss_limit: u64,
    /// At most this many restarts within `restart_window_s`; then the role stays down.
    pub max_restarts: u32,
    /// First restart delay; doubled after each restart up to `restart_delay_max_s`.
    pub restart_delay_s: f64,
    pub restart_delay_max_s: f64,
    pub restart_window_s: f64,
}

impl Timing {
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

    /// `f` makes the field path of a key (`process[i].key`).
    fn validate(&self, service: ServiceKind, f: impl Fn(&str) -> String) -> Result<(), FieldError> {
        let rate = self.rate_hz;
        check::in_range(&f("rate_hz"), rate, check::Upper::Closed(10_000.0), " Hz")?;
        let (min, max) = service.rate_bounds_hz();
        require((min..=max).contains(&rate), &f("rate_hz"), || {
            format!("{} runs at {min}–{max} Hz, got {rate}", service.as_str())
        })?;
        require(
            self.phase_us.is_finite()
                && self.phase_us >= 0.0
                && self.phase_us * 1e3 < self.period_ns() as f64,
            &f("phase_us"),
            || format!("must be in [0, period), got {}", self.phase_us),
        )?;
        require(self.catch_up_cycles <= 100, &f("catch_up_cycles"), || {
            format!("at most 100, got {}", self.catch_up_cycles)
        })?;
        if let Some(t) = &self.trigger {
            require(TRIGGER_TOPICS.contains(&t.as_str()), &f("trigger"), || {
                format!("unknown topic {t:?}; one of {}", TRIGGER_TOPICS.join(", "))
            })?;
            require(service != ServiceKind::PlantSim, &f("trigger"), || {
                "plant-sim runs on its own clock".into()
            })?;
        }
        if let Some(b) = self.budget_us {
            let period_us = 1e6 / rate;
            check::positive_at_most(&f("budget_us"), b, period_us, " µs (one period)")?;
        }
        Ok(())
    }
}

impl Scheduling {
    fn validate(&self, f: impl Fn(&str) -> String) -> Result<(), FieldError> {
        require((1..=99).contains(&self.priority), &f("priority"), || {
            format!("must be 1–99, got {}", self.priority)
        })
    }
}

impl Supervision {
    pub(crate) fn validate(&self, f: impl Fn(&str) -> String) -> Result<(), FieldError> {
        for (k, v, max) in [
            (
                "restart_delay_s",
                self.restart_delay_s,
                check::MAX_TIMEOUT_S,
            ),
            (
                "restart_delay_max_s",
                self.restart_delay_max_s,
                check::MAX_TIMEOUT_S,
            ),
            (
                "restart_window_s",
                self.restart_window_s,
                check::MAX_RESTART_WINDOW_S,
            ),
        ] {
            check::positive_at_most(&f(k), v, max, " s")?;
        }
        require(
            self.restart_delay_max_s >= self.restart_delay_s,
            &f("restart_delay_max_s"),
            || "must be >= restart_delay_s".into(),
        )?;
        require(self.miss_limit != 0, &f("miss_limit"), || {
            "must be at least 1".into()
        })
    }
}

impl ProcessConfig {
    /// The checks of process `i` that need nothing but itself: timing and scheduling.
    pub(crate) fn validate(&self, i: usize) -> Result<(), FieldError> {
        let f = |k: &str| format!("process[{i}].{k}");
        self.timing.validate(self.service, f)?;
        self.scheduling.validate(f)
    }
}

/// A `[[process]]` table as written: flat, every key known (see the module's note).
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ProcessEntry {
    name: String,
    service: ServiceKind,
    #[serde(default)]
    command: Vec<String>,
    rate_hz: f64,
    #[serde(default)]
    trigger: Option<String>,
    #[serde(default)]
    phase_us: f64,
    #[serde(default)]
    catch_up_cycles: u32,
    #[serde(default)]
    budget_us: Option<f64>,
    #[serde(default)]
    sched: Option<Sched>,
    #[serde(default = "default_priority")]
    priority: i32,
    #[serde(default)]
    cpus: Vec<usize>,
    #[serde(default)]
    lock_memory: Option<bool>,
    #[serde(default)]
    on_miss: OnMiss,
    /// Default by criticality: critical kinds are never restarted, the others on failure.
    #[serde(default)]
    restart: Option<RestartPolicy>,
    #[serde(default = "default_miss_limit")]
    miss_limit: u64,
    #[serde(default = "default_max_restarts")]
    max_restarts: u32,
    #[serde(default = "default_restart_delay")]
    restart_delay_s: f64,
    #[serde(default = "default_restart_delay_max")]
    restart_delay_max_s: f64,
    #[serde(default = "default_restart_window")]
    restart_window_s: f64,
    #[serde(default)]
    role: Option<String>,
    #[serde(default)]
    variant: Option<String>,
    #[serde(default)]
    standby: bool,
    #[serde(default)]
    standby_variant: Option<String>,
}

fn default_priority() -> i32 {
    50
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

impl From<ProcessEntry> for ProcessConfig {
    fn from(e: ProcessEntry) -> Self {
        Self {
            name: e.name,
            service: e.service,
            command: e.command,
            timing: Timing {
                rate_hz: e.rate_hz,
                trigger: e.trigger,
                phase_us: e.phase_us,
                catch_up_cycles: e.catch_up_cycles,
                budget_us: e.budget_us,
            },
            scheduling: Scheduling {
                sched: e.sched,
                priority: e.priority,
                cpus: e.cpus,
                lock_memory: e.lock_memory,
            },
            supervision: Supervision {
                on_miss: e.on_miss,
                restart: e.restart.unwrap_or(match e.service.criticality() {
                    crate::Criticality::Critical => RestartPolicy::Never,
                    _ => RestartPolicy::OnFailure,
                }),
                miss_limit: e.miss_limit,
                max_restarts: e.max_restarts,
                restart_delay_s: e.restart_delay_s,
                restart_delay_max_s: e.restart_delay_max_s,
                restart_window_s: e.restart_window_s,
            },
            role: e.role,
            variant: e.variant,
            standby: e.standby,
            standby_variant: e.standby_variant,
        }
    }
}
