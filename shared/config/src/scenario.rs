//! `[scenario]` (take-off, hover point and window, arm posture, grasp start, scheduled swaps)
//! and `[target]` (the object to grasp): the mission.

use serde::Deserialize;

use crate::check::{self, Upper};
use crate::{FieldError, ScheduledSwap};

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

    /// When arm-ctl's grasp sequence starts, mission time: `grasp_start_s`, else two seconds
    /// after the take-off trajectory has ended.
    pub fn grasp_start_s(&self) -> f64 {
        self.grasp_start_s
            .unwrap_or(self.takeoff_start_s + self.takeoff_duration_s + 2.0)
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

impl ScenarioConfig {
    pub(crate) fn validate(&self) -> Result<(), FieldError> {
        let max = check::MAX_TIMEOUT_S;
        check::positive_at_most(
            "scenario.takeoff_duration_s",
            self.takeoff_duration_s,
            max,
            " s",
        )?;
        check::non_negative_at_most("scenario.takeoff_start_s", self.takeoff_start_s, max, " s")?;
        // The hover window is a ring buffer allocated at start (100 Hz): at most an hour.
        check::positive_at_most("scenario.hover_window_s", self.hover_window_s, max, " s")?;
        if self.hover_point_m[2] > 0.0 {
            return Err(FieldError::new(
                "scenario.hover_point_m",
                "z is NED (down): a hover point above ground has z < 0",
            ));
        }
        Ok(())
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
    /// The object's mass, carried at the tool from the catch on (the flight controllers do not
    /// know it); 0 = massless, as before (MODEL.md §8 assumes 0.3 kg).
    pub mass_kg: f64,
    /// arm-ctl sees the target through the motion-capture path (the sensors' latency and
    /// position noise) and decides the hold from what it senses (gripper closed to the object's
    /// width with the target at the tool), not from the plant's flag, which stays the judge.
    pub sensed: bool,
}

impl Default for TargetConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            // In front of and below the hover point: at the grasp posture's tool point.
            position_m: [0.52, 0.0, -1.22],
            capture_radius_m: 0.02,
            width_m: 0.05,
            mass_kg: 0.0,
            sensed: false,
        }
    }
}

impl TargetConfig {
    pub(crate) fn validate(&self) -> Result<(), FieldError> {
        let r = self.capture_radius_m;
        check::in_range("target.capture_radius_m", r, Upper::Open(0.2), " m")?;
        check::in_range(
            "target.width_m",
            self.width_m,
            Upper::Closed(0.12),
            " m (the gripper's opening)",
        )?;
        check::non_negative_at_most(
            "target.mass_kg",
            self.mass_kg,
            1.0,
            " kg (what the arm can lift)",
        )
    }
}
