//! Grasp sequence of the arm controller: when to reach for the target (only while it is inside Ω), when to
//! close the gripper, lift and retreat, and when to give up.
//!
//! Phases: Approach (hold the pre-grasp posture until the hover has settled and the target has stayed
//! inside Ω for a dwell time) → Reach (servo the gripper onto the target; if the target leaves Ω, count a
//! workspace exit and retract to Approach) → Close (gripper closes once within the capture tolerance; the
//! gripper keeps following the target) → Lift (raise the held object by a fixed height, body frame, −z) →
//! Retreat (carry posture) → Done. Failed(reason) ends any phase that cannot complete; Refused ends an
//! Approach in which the target was never inside Ω long enough.
//!
//! All positions are body frame, relative to O. A non-finite target counts as outside Ω; a non-finite
//! end-effector position satisfies no tolerance; a non-finite time is ignored. Nothing allocates.

use crate::error::{non_negative, positive, ConfigError};
use crate::workspace::OperationalSpace;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Timings and tolerances of the sequence.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct GraspConfig {
    /// Least time from the first step before reaching (the hover settles meanwhile).
    pub hover_settle_s: f64,
    /// The target must be inside Ω this long without a break before a reach starts.
    pub dwell_inside_s: f64,
    /// An Approach longer than this ends the sequence (Refused if the target never qualified).
    pub approach_timeout_s: f64,
    /// The end-effector is "at" a posture when within this of the posture's tool point.
    pub posture_tolerance_m: f64,
    pub reach_timeout_s: f64,
    /// The gripper closes when the end-effector is this close to the target.
    pub capture_tolerance_m: f64,
    pub close_timeout_s: f64,
    /// Held this long counts as a firm grip even if the gripper is stopped by the object before closing.
    pub grip_settle_s: f64,
    /// Lift height, along −z body (up for a level body).
    pub lift_height_m: f64,
    pub lift_tolerance_m: f64,
    pub lift_timeout_s: f64,
    pub retreat_timeout_s: f64,
    /// More workspace exits than this fails the grasp.
    pub max_workspace_exits: u32,
    /// A sensed target (`target.sensed`) counts as held when the gripper has closed to this
    /// opening or less (the object's width, which the arm knows)...
    pub held_opening_m: f64,
    /// ...with the sensed target this close to the end-effector.
    pub held_distance_m: f64,
}

impl Default for GraspConfig {
    fn default() -> Self {
        Self {
            hover_settle_s: 3.0,
            dwell_inside_s: 1.0,
            approach_timeout_s: 20.0,
            posture_tolerance_m: 0.01,
            reach_timeout_s: 10.0,
            capture_tolerance_m: 0.015,
            close_timeout_s: 3.0,
            grip_settle_s: 0.3,
            lift_height_m: 0.05,
            lift_tolerance_m: 0.01,
            lift_timeout_s: 5.0,
            retreat_timeout_s: 8.0,
            max_workspace_exits: 3,
            held_opening_m: 0.05,
            held_distance_m: 0.03,
        }
    }
}

impl GraspConfig {
    pub fn validate(&self) -> Result<(), ConfigError> {
        non_negative("hover_settle_s", self.hover_settle_s)?;
        non_negative("dwell_inside_s", self.dwell_inside_s)?;
        positive("approach_timeout_s", self.approach_timeout_s)?;
        positive("posture_tolerance_m", self.posture_tolerance_m)?;
        positive("reach_timeout_s", self.reach_timeout_s)?;
        positive("capture_tolerance_m", self.capture_tolerance_m)?;
        positive("close_timeout_s", self.close_timeout_s)?;
        non_negative("grip_settle_s", self.grip_settle_s)?;
        non_negative("lift_height_m", self.lift_height_m)?;
        positive("lift_tolerance_m", self.lift_tolerance_m)?;
        positive("lift_timeout_s", self.lift_timeout_s)?;
        positive("retreat_timeout_s", self.retreat_timeout_s)?;
        positive("held_opening_m", self.held_opening_m)?;
        positive("held_distance_m", self.held_distance_m)?;
        Ok(())
    }

    /// Whether what the arm senses is a hold: the gripper closed to the object's width or
    /// less, and the sensed target (body frame, from motion capture and the state estimate) at
    /// the end-effector. A non-finite target is no hold.
    pub fn sensed_hold(
        &self,
        gripper_opening_m: f64,
        target_body_m: &Vector3<f64>,
        ee_body_m: &Vector3<f64>,
    ) -> bool {
        gripper_opening_m <= self.held_opening_m
            && (target_body_m - ee_body_m).norm() <= self.held_distance_m
    }
}

/// When the reach starts (`arm_ctl.grasp_policy`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum GraspPolicy {
    /// Wait (up to `approach_timeout_s`) for the target to stay inside Ω for `dwell_inside_s`,
    /// then reach; a target leaving Ω aborts the reach back to Approach, at most
    /// `max_workspace_exits` times.
    #[default]
    Opportunistic,
    /// The paper's trial: the reach starts when the sequence starts (`scenario.grasp_start_s`),
    /// wherever the target is, and the grasp fails the first time the target is outside Ω during
    /// Reach or Close.
    Scheduled,
}

impl GraspPolicy {
    /// The name as written in a file (`"opportunistic"`, `"scheduled"`).
    pub fn name(&self) -> &'static str {
        match self {
            GraspPolicy::Opportunistic => "opportunistic",
            GraspPolicy::Scheduled => "scheduled",
        }
    }

    /// A small stable code for telemetry (ArmStatus.grasp_policy).
    pub fn code(&self) -> u32 {
        match self {
            GraspPolicy::Opportunistic => 0,
            GraspPolicy::Scheduled => 1,
        }
    }
}

/// Why a grasp failed.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum FailReason {
    /// The target left Ω during Reach/Close more than `max_workspace_exits` times, or never came back.
    TargetLeftWorkspace,
    ReachTimeout,
    /// The gripper closed and the plant reports nothing held.
    GraspMissed,
    GripperTimeout,
    /// The object was lost during Lift or Retreat.
    ObjectDropped,
    LiftTimeout,
    RetreatTimeout,
}

impl FailReason {
    /// A small stable code for telemetry (ArmStatus.fail_reason; 0 means no failure).
    pub fn code(&self) -> u32 {
        match self {
            FailReason::TargetLeftWorkspace => 1,
            FailReason::ReachTimeout => 2,
            FailReason::GraspMissed => 3,
            FailReason::GripperTimeout => 4,
            FailReason::ObjectDropped => 5,
            FailReason::LiftTimeout => 6,
            FailReason::RetreatTimeout => 7,
        }
    }
}

/// Phase of the sequence.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum GraspPhase {
    Approach,
    Reach,
    Close,
    Lift,
    Retreat,
    Done,
    Failed(FailReason),
    Refused,
}

impl GraspPhase {
    /// Done, Failed or Refused.
    pub fn is_terminal(&self) -> bool {
        matches!(
            self,
            GraspPhase::Done | GraspPhase::Failed(_) | GraspPhase::Refused
        )
    }

    /// A small stable code for telemetry (0 Approach … 5 Done, 6 Failed, 7 Refused).
    pub fn code(&self) -> u8 {
        match self {
            GraspPhase::Approach => 0,
            GraspPhase::Reach => 1,
            GraspPhase::Close => 2,
            GraspPhase::Lift => 3,
            GraspPhase::Retreat => 4,
            GraspPhase::Done => 5,
            GraspPhase::Failed(_) => 6,
            GraspPhase::Refused => 7,
        }
    }
}

/// The gripper as measured.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GripperState {
    pub opening_m: f64,
    pub closed: bool,
}

/// One step's inputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspInput {
    pub time_s: f64,
    /// ᴮp_bt: target relative to O, body frame.
    pub target_body_m: Vector3<f64>,
    /// ᴮp_be: end-effector relative to O, body frame.
    pub ee_body_m: Vector3<f64>,
    pub gripper: GripperState,
    /// The plant's contact model says the object is in the gripper.
    pub held: bool,
}

/// What the arm should do.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Setpoint {
    /// Joint-space hold of the pre-grasp posture.
    PreGraspPosture,
    /// Joint-space hold of the carry posture.
    CarryPosture,
    /// Drive the end-effector to this body-frame point.
    EndEffector { position_body_m: Vector3<f64> },
}

/// One step's outputs.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspOutput {
    pub phase: GraspPhase,
    pub setpoint: Setpoint,
    pub gripper_close: bool,
    /// The target was inside Ω at this step.
    pub target_inside: bool,
    /// The phase changed at this step (the arm controller resets its PID on it).
    pub phase_changed: bool,
}

/// The state machine.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GraspSequence {
    config: GraspConfig,
    policy: GraspPolicy,
    omega: OperationalSpace,
    pregrasp_tool_body_m: Vector3<f64>,
    carry_tool_body_m: Vector3<f64>,
    phase: GraspPhase,
    start_s: Option<f64>,
    last_s: Option<f64>,
    phase_start_s: f64,
    inside_since_s: Option<f64>,
    held_since_s: Option<f64>,
    lift_goal_body_m: Vector3<f64>,
    workspace_exits: u32,
    time_inside_s: f64,
    time_total_s: f64,
    last_output: GraspOutput,
}

impl GraspSequence {
    /// A sequence in Approach. `pregrasp_tool_body_m` / `carry_tool_body_m` are the tool points of the two
    /// postures (tool_pose_body of each), used to tell when a posture has been reached.
    pub fn new(
        config: GraspConfig,
        omega: OperationalSpace,
        pregrasp_tool_body_m: Vector3<f64>,
        carry_tool_body_m: Vector3<f64>,
    ) -> Self {
        Self {
            config,
            policy: GraspPolicy::Opportunistic,
            omega,
            pregrasp_tool_body_m,
            carry_tool_body_m,
            phase: GraspPhase::Approach,
            start_s: None,
            last_s: None,
            phase_start_s: 0.0,
            inside_since_s: None,
            held_since_s: None,
            lift_goal_body_m: Vector3::zeros(),
            workspace_exits: 0,
            time_inside_s: 0.0,
            time_total_s: 0.0,
            last_output: GraspOutput {
                phase: GraspPhase::Approach,
                setpoint: Setpoint::PreGraspPosture,
                gripper_close: false,
                target_inside: false,
                phase_changed: false,
            },
        }
    }

    /// The same sequence under `policy` (opportunistic unless told).
    pub fn with_policy(mut self, policy: GraspPolicy) -> Self {
        self.policy = policy;
        self
    }

    pub fn policy(&self) -> GraspPolicy {
        self.policy
    }

    pub fn phase(&self) -> GraspPhase {
        self.phase
    }

    /// Reaches aborted because the target left Ω.
    pub fn workspace_exits(&self) -> u32 {
        self.workspace_exits
    }

    /// Time with the target inside Ω, summed over the non-terminal steps.
    pub fn time_inside_s(&self) -> f64 {
        self.time_inside_s
    }

    /// Time stepped before reaching a terminal phase.
    pub fn time_total_s(&self) -> f64 {
        self.time_total_s
    }

    pub fn omega(&self) -> &OperationalSpace {
        &self.omega
    }

    fn enter(&mut self, phase: GraspPhase, t: f64) {
        self.phase = phase;
        self.phase_start_s = t;
        self.held_since_s = None;
    }

    /// Abort a reach/close because the target left Ω: back to Approach, or failed (scheduled:
    /// at once; opportunistic: after `max_workspace_exits` retries).
    fn workspace_exit(&mut self, t: f64) {
        self.workspace_exits += 1;
        if self.policy == GraspPolicy::Scheduled
            || self.workspace_exits > self.config.max_workspace_exits
        {
            self.enter(GraspPhase::Failed(FailReason::TargetLeftWorkspace), t);
        } else {
            self.enter(GraspPhase::Approach, t);
        }
    }

    /// Advance to `input.time_s` (seconds, any origin, non-decreasing).
    pub fn step(&mut self, input: &GraspInput) -> GraspOutput {
        let t = input.time_s;
        if !t.is_finite() {
            return GraspOutput {
                phase_changed: false,
                ..self.last_output
            };
        }
        let start = *self.start_s.get_or_insert_with(|| {
            self.phase_start_s = t;
            t
        });
        let dt = self.last_s.map_or(0.0, |last| (t - last).max(0.0));
        self.last_s = Some(t);

        let inside = self.omega.contains(&input.target_body_m);
        if !self.phase.is_terminal() {
            self.time_total_s += dt;
            if inside {
                self.time_inside_s += dt;
            }
        }
        if inside {
            self.inside_since_s.get_or_insert(t);
        } else {
            self.inside_since_s = None;
        }

        let c = self.config;
        let before = self.phase;
        let in_phase = t - self.phase_start_s;
        let to_target = (input.target_body_m - input.ee_body_m).norm();
        match self.phase {
            GraspPhase::Approach if self.policy == GraspPolicy::Scheduled => {
                // The trial's reach starts at its scheduled time, wherever the target is.
                self.enter(GraspPhase::Reach, t);
            }
            GraspPhase::Approach => {
                let settled = t - start >= c.hover_settle_s
                    && (input.ee_body_m - self.pregrasp_tool_body_m).norm()
                        <= c.posture_tolerance_m;
                let dwelt = self
                    .inside_since_s
                    .is_some_and(|since| t - since >= c.dwell_inside_s);
                if settled && dwelt {
                    self.enter(GraspPhase::Reach, t);
                } else if in_phase > c.approach_timeout_s {
                    let end = if self.workspace_exits == 0 {
                        GraspPhase::Refused
                    } else {
                        GraspPhase::Failed(FailReason::TargetLeftWorkspace)
                    };
                    self.enter(end, t);
                }
            }
            GraspPhase::Reach => {
                if !inside {
                    self.workspace_exit(t);
                } else if to_target <= c.capture_tolerance_m {
                    self.enter(GraspPhase::Close, t);
                } else if in_phase > c.reach_timeout_s {
                    self.enter(GraspPhase::Failed(FailReason::ReachTimeout), t);
                }
            }
            GraspPhase::Close => {
                if input.held {
                    let since = *self.held_since_s.get_or_insert(t);
                    if input.gripper.closed || t - since >= c.grip_settle_s {
                        self.lift_goal_body_m =
                            input.ee_body_m - Vector3::new(0.0, 0.0, c.lift_height_m);
                        self.enter(GraspPhase::Lift, t);
                    }
                } else {
                    self.held_since_s = None;
                    if !inside {
                        self.workspace_exit(t);
                    } else if input.gripper.closed {
                        self.enter(GraspPhase::Failed(FailReason::GraspMissed), t);
                    } else if in_phase > c.close_timeout_s {
                        self.enter(GraspPhase::Failed(FailReason::GripperTimeout), t);
                    }
                }
            }
            GraspPhase::Lift => {
                if !input.held {
                    self.enter(GraspPhase::Failed(FailReason::ObjectDropped), t);
                } else if (input.ee_body_m - self.lift_goal_body_m).norm() <= c.lift_tolerance_m {
                    self.enter(GraspPhase::Retreat, t);
                } else if in_phase > c.lift_timeout_s {
                    self.enter(GraspPhase::Failed(FailReason::LiftTimeout), t);
                }
            }
            GraspPhase::Retreat => {
                if !input.held {
                    self.enter(GraspPhase::Failed(FailReason::ObjectDropped), t);
                } else if (input.ee_body_m - self.carry_tool_body_m).norm() <= c.posture_tolerance_m
                {
                    self.enter(GraspPhase::Done, t);
                } else if in_phase > c.retreat_timeout_s {
                    self.enter(GraspPhase::Failed(FailReason::RetreatTimeout), t);
                }
            }
            GraspPhase::Done | GraspPhase::Failed(_) | GraspPhase::Refused => {}
        }

        let (setpoint, gripper_close) = match self.phase {
            GraspPhase::Approach => (Setpoint::PreGraspPosture, false),
            GraspPhase::Reach => (
                Setpoint::EndEffector {
                    position_body_m: input.target_body_m,
                },
                false,
            ),
            GraspPhase::Close => (
                Setpoint::EndEffector {
                    position_body_m: input.target_body_m,
                },
                true,
            ),
            GraspPhase::Lift => (
                Setpoint::EndEffector {
                    position_body_m: self.lift_goal_body_m,
                },
                true,
            ),
            GraspPhase::Retreat | GraspPhase::Done => (Setpoint::CarryPosture, true),
            GraspPhase::Failed(_) | GraspPhase::Refused => (Setpoint::CarryPosture, false),
        };
        // A target lost mid-Close would leave a NaN setpoint: hold the end-effector where it is instead.
        let setpoint = match setpoint {
            Setpoint::EndEffector { position_body_m }
                if !position_body_m.iter().all(|v| v.is_finite()) =>
            {
                Setpoint::EndEffector {
                    position_body_m: input.ee_body_m,
                }
            }
            s => s,
        };
        self.last_output = GraspOutput {
            phase: self.phase,
            setpoint,
            gripper_close,
            target_inside: inside,
            phase_changed: self.phase != before,
        };
        self.last_output
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.01;

    /// A scripted plant: the end-effector moves straight at ≤ 0.2 m/s towards whatever point the setpoint
    /// means, the gripper closes at 0.1 m/s, and the object counts as held once the gripper has closed to the
    /// object's 4 cm width within 2 cm of it (then it moves with the gripper).
    struct Script {
        seq: GraspSequence,
        t: f64,
        ee: Vector3<f64>,
        opening: f64,
        held: bool,
        pregrasp: Vector3<f64>,
        carry: Vector3<f64>,
        phases: Vec<GraspPhase>,
    }

    impl Script {
        fn new(config: GraspConfig) -> Self {
            let pregrasp = Vector3::new(0.521, 0.0, 0.278);
            let carry = Vector3::new(0.35, 0.0, 0.30);
            Self {
                seq: GraspSequence::new(config, OperationalSpace::default(), pregrasp, carry),
                t: 0.0,
                ee: pregrasp + Vector3::new(0.0, 0.0, 0.03),
                opening: 0.12,
                held: false,
                pregrasp,
                carry,
                phases: vec![GraspPhase::Approach],
            }
        }

        fn step(&mut self, target: Vector3<f64>) -> GraspOutput {
            let out = self.seq.step(&GraspInput {
                time_s: self.t,
                target_body_m: if self.held { self.ee } else { target },
                ee_body_m: self.ee,
                gripper: GripperState {
                    opening_m: self.opening,
                    closed: self.opening <= 0.0,
                },
                held: self.held,
            });
            if out.phase_changed {
                self.phases.push(out.phase);
            }
            let goal = match out.setpoint {
                Setpoint::PreGraspPosture => self.pregrasp,
                Setpoint::CarryPosture => self.carry,
                Setpoint::EndEffector { position_body_m } => position_body_m,
            };
            let d = goal - self.ee;
            let step = 0.2 * DT;
            self.ee += if d.norm() > step {
                d * (step / d.norm())
            } else {
                d
            };
            let width = if self.held || (self.ee - target).norm() < 0.02 {
                0.04
            } else {
                0.0
            };
            let want = if out.gripper_close { width } else { 0.12 };
            self.opening += (want - self.opening).clamp(-0.1 * DT, 0.1 * DT);
            if out.gripper_close && !self.held && width > 0.0 && self.opening <= width + 1e-12 {
                self.held = true;
            }
            if !out.gripper_close {
                self.held = false;
            }
            self.t += DT;
            out
        }
    }

    #[test]
    fn target_inside_reaches_closes_lifts_retreats_done() {
        let mut s = Script::new(GraspConfig::default());
        let target = Vector3::new(0.56, 0.04, 0.25);
        assert!(OperationalSpace::default().contains(&target));
        let mut first_reach = None;
        while !s.seq.phase().is_terminal() && s.t < 60.0 {
            let out = s.step(target);
            if out.phase == GraspPhase::Reach && first_reach.is_none() {
                first_reach = Some(s.t);
            }
        }
        assert_eq!(s.seq.phase(), GraspPhase::Done, "{:?}", s.phases);
        assert_eq!(
            s.phases,
            [
                GraspPhase::Approach,
                GraspPhase::Reach,
                GraspPhase::Close,
                GraspPhase::Lift,
                GraspPhase::Retreat,
                GraspPhase::Done
            ]
        );
        // The reach waited for the hover settle time.
        assert!(first_reach.is_some_and(|t| t >= 3.0));
        assert_eq!(s.seq.workspace_exits(), 0);
        assert!((s.seq.time_inside_s() - s.seq.time_total_s()).abs() < 1e-9);
        assert!(s.held);
    }

    #[test]
    fn scheduled_reaches_at_once_and_completes_with_the_target_inside() {
        let mut s = Script::new(GraspConfig::default());
        s.seq = s.seq.with_policy(GraspPolicy::Scheduled);
        let target = Vector3::new(0.56, 0.04, 0.25);
        let first = s.step(target);
        // No hover settle, no dwell: the trial's reach starts at its scheduled time.
        assert_eq!(first.phase, GraspPhase::Reach);
        while !s.seq.phase().is_terminal() && s.t < 60.0 {
            s.step(target);
        }
        assert_eq!(s.seq.phase(), GraspPhase::Done, "{:?}", s.phases);
        assert_eq!(s.seq.policy(), GraspPolicy::Scheduled);
    }

    #[test]
    fn scheduled_fails_the_first_time_the_target_leaves_mid_reach() {
        let mut s = Script::new(GraspConfig::default());
        s.seq = s.seq.with_policy(GraspPolicy::Scheduled);
        let inside = Vector3::new(0.60, 0.10, 0.20);
        let outside = OperationalSpace::point_at(0.58, 40f64.to_radians(), 0.4);
        for _ in 0..20 {
            s.step(inside);
        }
        assert_eq!(s.seq.phase(), GraspPhase::Reach);
        let out = s.step(outside);
        // Opportunistic retracts and waits (the test above); the trial has failed.
        assert_eq!(
            out.phase,
            GraspPhase::Failed(FailReason::TargetLeftWorkspace)
        );
        assert_eq!(s.seq.workspace_exits(), 1);
        for _ in 0..500 {
            assert!(s.step(inside).phase.is_terminal(), "no second chance");
        }
        // A target outside Ω at the scheduled time fails at the next step.
        let mut late = Script::new(GraspConfig::default());
        late.seq = late.seq.with_policy(GraspPolicy::Scheduled);
        late.step(outside);
        assert_eq!(
            late.step(outside).phase,
            GraspPhase::Failed(FailReason::TargetLeftWorkspace)
        );
    }

    #[test]
    fn a_sensed_hold_needs_a_closed_gripper_with_the_target_in_it() {
        let c = GraspConfig::default();
        let ee = Vector3::new(0.5, 0.0, 0.3);
        let near = ee + Vector3::new(0.01, -0.01, 0.005);
        assert!(c.sensed_hold(0.04, &near, &ee));
        assert!(!c.sensed_hold(0.08, &near, &ee), "still open");
        assert!(
            !c.sensed_hold(0.0, &(ee + Vector3::new(0.05, 0.0, 0.0)), &ee),
            "missed"
        );
        assert!(!c.sensed_hold(0.0, &Vector3::new(f64::NAN, 0.0, 0.0), &ee));
    }

    #[test]
    fn policies_read_as_written_in_a_file() {
        #[derive(Deserialize)]
        struct F {
            p: GraspPolicy,
        }
        let read = |t: &str| serde_json::from_str::<F>(t).map(|f| f.p);
        assert_eq!(
            read(r#"{"p": "scheduled"}"#).unwrap(),
            GraspPolicy::Scheduled
        );
        assert_eq!(
            read(r#"{"p": "opportunistic"}"#).unwrap(),
            GraspPolicy::Opportunistic
        );
        assert!(read(r#"{"p": "sometimes"}"#).is_err());
        assert_eq!(GraspPolicy::default(), GraspPolicy::Opportunistic);
        assert_eq!(GraspPolicy::Scheduled.name(), "scheduled");
    }

    #[test]
    fn target_leaving_mid_reach_stops_and_counts_an_exit() {
        let mut s = Script::new(GraspConfig::default());
        let inside = Vector3::new(0.60, 0.10, 0.20);
        // Blown out to 40° yaw — outside the ±30° wedge.
        let outside = OperationalSpace::point_at(0.58, 40f64.to_radians(), 0.4);
        while s.seq.phase() != GraspPhase::Reach {
            s.step(inside);
            assert!(s.t < 10.0);
        }
        for _ in 0..20 {
            s.step(inside);
        }
        let out = s.step(outside);
        assert!(out.phase_changed && out.phase == GraspPhase::Approach);
        assert_eq!(
            out.setpoint,
            Setpoint::PreGraspPosture,
            "retracts, does not chase"
        );
        assert!(!out.gripper_close);
        assert_eq!(s.seq.workspace_exits(), 1);
        // Stays out: no new reach, and after the approach timeout the grasp has failed.
        while !s.seq.phase().is_terminal() {
            let o = s.step(outside);
            assert_ne!(o.phase, GraspPhase::Reach);
            assert!(!o.target_inside);
        }
        assert_eq!(
            s.seq.phase(),
            GraspPhase::Failed(FailReason::TargetLeftWorkspace)
        );
        assert!(s.seq.time_inside_s() > 3.0 && s.seq.time_inside_s() < 4.0);
    }

    #[test]
    fn target_back_inside_after_an_exit_is_grasped() {
        let mut s = Script::new(GraspConfig::default());
        let inside = Vector3::new(0.56, 0.04, 0.25);
        let outside = Vector3::new(0.70, 0.0, 0.25);
        while s.seq.phase() != GraspPhase::Reach {
            s.step(inside);
        }
        s.step(inside);
        for _ in 0..50 {
            s.step(outside);
        }
        assert_eq!(s.seq.workspace_exits(), 1);
        while !s.seq.phase().is_terminal() && s.t < 60.0 {
            s.step(inside);
        }
        assert_eq!(s.seq.phase(), GraspPhase::Done, "{:?}", s.phases);
        assert_eq!(s.seq.workspace_exits(), 1);
    }

    #[test]
    fn too_many_exits_fail() {
        let config = GraspConfig {
            max_workspace_exits: 1,
            ..GraspConfig::default()
        };
        let mut s = Script::new(config);
        let inside = Vector3::new(0.56, 0.04, 0.25);
        let outside = Vector3::new(0.30, 0.0, 0.25); // 0.39 m: nearer than l_min
        for _ in 0..2 {
            while s.seq.phase() != GraspPhase::Reach {
                s.step(inside);
                assert!(s.t < 30.0);
            }
            s.step(outside);
        }
        assert_eq!(s.seq.workspace_exits(), 2);
        assert_eq!(
            s.seq.phase(),
            GraspPhase::Failed(FailReason::TargetLeftWorkspace)
        );
    }

    #[test]
    fn target_never_inside_is_refused() {
        let mut s = Script::new(GraspConfig::default());
        // Flickering in and out faster than the 1 s dwell: never long enough.
        let mut k = 0u32;
        while !s.seq.phase().is_terminal() {
            let target = if (k / 50).is_multiple_of(2) {
                Vector3::new(0.56, 0.04, 0.25)
            } else {
                Vector3::new(0.56, 0.04, 0.05)
            };
            let out = s.step(target);
            if !out.phase.is_terminal() {
                assert_eq!(out.setpoint, Setpoint::PreGraspPosture);
            }
            k += 1;
            assert!(s.t < 25.0);
        }
        assert_eq!(s.seq.phase(), GraspPhase::Refused);
        assert_eq!(s.seq.workspace_exits(), 0);
        assert!((s.seq.time_inside_s() - 0.5 * s.seq.time_total_s()).abs() < 0.1);
    }

    #[test]
    fn missed_grasp_and_dropped_object_fail() {
        // Gripper closes with nothing in it: the target is not where the script's object is.
        let mut seq = GraspSequence::new(
            GraspConfig::default(),
            OperationalSpace::default(),
            Vector3::new(0.521, 0.0, 0.278),
            Vector3::new(0.35, 0.0, 0.3),
        );
        let target = Vector3::new(0.56, 0.04, 0.25);
        let mut t = 0.0;
        let input = |t: f64, ee: Vector3<f64>, closed: bool, held: bool| GraspInput {
            time_s: t,
            target_body_m: target,
            ee_body_m: ee,
            gripper: GripperState {
                opening_m: if closed { 0.0 } else { 0.12 },
                closed,
            },
            held,
        };
        while seq.phase() == GraspPhase::Approach {
            seq.step(&input(t, Vector3::new(0.521, 0.0, 0.278), false, false));
            t += DT;
        }
        assert_eq!(
            seq.step(&input(t, target, false, false)).phase,
            GraspPhase::Close
        );
        let out = seq.step(&input(t + DT, target, true, false));
        assert_eq!(out.phase, GraspPhase::Failed(FailReason::GraspMissed));
        assert!(!out.gripper_close);

        // Held, lifted, then lost.
        let mut seq2 = GraspSequence::new(
            GraspConfig::default(),
            OperationalSpace::default(),
            Vector3::new(0.521, 0.0, 0.278),
            Vector3::new(0.35, 0.0, 0.3),
        );
        t = 0.0;
        while seq2.phase() == GraspPhase::Approach {
            seq2.step(&input(t, Vector3::new(0.521, 0.0, 0.278), false, false));
            t += DT;
        }
        seq2.step(&input(t, target, false, false));
        assert_eq!(
            seq2.step(&input(t + DT, target, true, true)).phase,
            GraspPhase::Lift
        );
        let out = seq2.step(&input(t + 2.0 * DT, target, true, false));
        assert_eq!(out.phase, GraspPhase::Failed(FailReason::ObjectDropped));
    }

    #[test]
    fn garbage_inputs_do_not_advance() {
        let mut seq = GraspSequence::new(
            GraspConfig::default(),
            OperationalSpace::default(),
            Vector3::new(0.521, 0.0, 0.278),
            Vector3::new(0.35, 0.0, 0.3),
        );
        for k in 0..500 {
            let out = seq.step(&GraspInput {
                time_s: k as f64 * DT,
                target_body_m: Vector3::new(f64::NAN, 0.0, 0.0),
                ee_body_m: Vector3::new(0.521, 0.0, 0.278),
                gripper: GripperState {
                    opening_m: 0.12,
                    closed: false,
                },
                held: false,
            });
            assert!(!out.target_inside && out.phase == GraspPhase::Approach);
        }
        let out = seq.step(&GraspInput {
            time_s: f64::NAN,
            target_body_m: Vector3::new(0.56, 0.0, 0.25),
            ee_body_m: Vector3::new(0.521, 0.0, 0.278),
            gripper: GripperState {
                opening_m: 0.12,
                closed: false,
            },
            held: false,
        });
        assert_eq!(out.phase, GraspPhase::Approach);
        assert!(GraspConfig::default().validate().is_ok());
        assert!(serde_json::from_str::<GraspConfig>(r#"{"lift_height": 0.1}"#).is_err());
    }
}
