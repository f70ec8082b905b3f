//! The arm controller of the arm-ctl process: grasp sequence → end-effector PID (world) → inverse velocity
//! kinematics (30)–(31) → joint velocity command, plus the CoM offset r_oc(q) the flight controller needs.
//!
//! Per step: the grasp sequence picks a setpoint. A posture setpoint is held in joint space
//! (q̇ = k_q(q_posture − q) within the joint limits). An end-effector setpoint is servoed by the PID on the
//! world-frame error R(ᴮp_sp − ᴮp_be), plus a velocity feed-forward: the target's world velocity (filtered
//! difference of `target_world`) while reaching for it, the body-fixed point's world velocity during Lift.
//! With the 6×7 task ([`crate::ik::TaskMode::PositionOrientation`]) the orientation is held gravity-aligned:
//! the tool keeps the pre-grasp posture's orientation relative to the yaw-only body frame Rz(ψ), so roll/pitch
//! wobble of the body is taken out by the wrist (ω_e,d = k_R·log(R_ref R_eᵀ), rate-limited); with the default
//! position-only task ω_e,d is not used. The twist then goes through (30) with the ESTIMATED body velocity
//! and rate. Nothing in `step` allocates.

use crate::error::{inconsistent, non_negative, positive, ConfigError};
use crate::grasp::{
    GraspConfig, GraspInput, GraspPhase, GraspPolicy, GraspSequence, GripperState, Setpoint,
};
use crate::ik::{
    inverse_velocity_kinematics, limit_joint_velocity, BodyMotion, IkConfig, IkSolution, TaskMode,
    WorldTwist,
};
use crate::pid::{EndEffectorPid, PidConfig};
use crate::workspace::OperationalSpace;
use aerograsp_models::arm::{jacobian_body, tool_pose_body};
use aerograsp_models::{com_offset, JointVector, VehicleParams, ARM_DOF};
use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Everything the arm controller is configured with.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmControllerConfig {
    pub workspace: OperationalSpace,
    pub ik: IkConfig,
    pub pid: PidConfig,
    pub grasp: GraspConfig,
    /// When the reach starts: `"opportunistic"` (the target has stayed inside Ω for
    /// `grasp.dwell_inside_s`) or `"scheduled"` (at `scenario.grasp_start_s`, the paper's trial).
    pub grasp_policy: GraspPolicy,
    /// Posture held in Approach (MODEL.md §6's grasp posture q_g by default); also the orientation reference.
    pub pregrasp_posture_rad: [f64; ARM_DOF],
    /// Posture for carrying the object: folded, tool ≈ (0.15, 0, 0.34) m, under the front of the body.
    pub carry_posture_rad: [f64; ARM_DOF],
    /// k_q of the joint-space posture hold (1/s).
    pub posture_gain_per_s: f64,
    /// k_R of the orientation hold (1/s; 6×7 task only).
    pub orientation_gain_per_s: f64,
    pub orientation_rate_max_radps: f64,
    /// Share (0–1) of the target's measured world velocity fed forward while reaching.
    pub target_feedforward_gain: f64,
    /// τ of the low-pass on the differenced target velocity.
    pub target_velocity_filter_s: f64,
    /// The feed-forward is capped at this speed (a motion-capture jump must not fling the arm).
    pub target_velocity_max_mps: f64,
}

impl Default for ArmControllerConfig {
    fn default() -> Self {
        Self {
            workspace: OperationalSpace::default(),
            ik: IkConfig::default(),
            pid: PidConfig::default(),
            grasp: GraspConfig::default(),
            grasp_policy: GraspPolicy::Opportunistic,
            pregrasp_posture_rad: [0.0, -0.3, 0.0, 1.5, 0.0, -0.6, 0.0],
            carry_posture_rad: [0.0, 0.4, 0.0, 1.6, 0.0, 0.9, 0.0],
            posture_gain_per_s: 2.0,
            orientation_gain_per_s: 2.0,
            orientation_rate_max_radps: 0.5,
            target_feedforward_gain: 1.0,
            target_velocity_filter_s: 0.1,
            target_velocity_max_mps: 0.5,
        }
    }
}

impl ArmControllerConfig {
    /// Checks every section and that both postures lie inside the joint limits less the IK margin.
    pub fn validate(&self, params: &VehicleParams) -> Result<(), ConfigError> {
        self.workspace
            .validate()
            .map_err(|e| e.prefixed("workspace"))?;
        self.ik
            .validate_for(&params.arm)
            .map_err(|e| e.prefixed("ik"))?;
        self.pid.validate().map_err(|e| e.prefixed("pid"))?;
        self.grasp.validate().map_err(|e| e.prefixed("grasp"))?;
        let m = self.ik.joint_limit_margin_rad;
        for (name, posture) in [
            ("pregrasp_posture_rad", &self.pregrasp_posture_rad),
            ("carry_posture_rad", &self.carry_posture_rad),
        ] {
            for (i, &q) in posture.iter().enumerate() {
                let field = format!("{name}[{i}]");
                crate::error::finite(&field, q)?;
                if q < params.arm.joint_min_rad[i] + m || q > params.arm.joint_max_rad[i] - m {
                    return Err(inconsistent(
                        &field,
                        format!("{q} rad is not inside joint {i}'s limits less the IK margin"),
                    ));
                }
            }
        }
        positive("posture_gain_per_s", self.posture_gain_per_s)?;
        positive("orientation_gain_per_s", self.orientation_gain_per_s)?;
        positive(
            "orientation_rate_max_radps",
            self.orientation_rate_max_radps,
        )?;
        non_negative("target_feedforward_gain", self.target_feedforward_gain)?;
        if self.target_feedforward_gain > 1.0 {
            return Err(inconsistent("target_feedforward_gain", "must be ≤ 1"));
        }
        positive("target_velocity_filter_s", self.target_velocity_filter_s)?;
        non_negative("target_velocity_max_mps", self.target_velocity_max_mps)?;
        Ok(())
    }
}

/// One step's measurements and estimates.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmInput {
    /// Measured joint angles.
    pub q: JointVector,
    /// Measured joint rates.
    pub q_dot_meas: JointVector,
    /// Estimated v_b (world).
    pub body_velocity_world: Vector3<f64>,
    /// Estimated ᴮω_b (body).
    pub body_rate_body: Vector3<f64>,
    /// Estimated attitude, body → world.
    pub attitude: UnitQuaternion<f64>,
    /// Target position, world (for its velocity).
    pub target_world: Vector3<f64>,
    /// ᴮp_bt: target relative to O, body frame.
    pub target_body: Vector3<f64>,
    pub gripper: GripperState,
    /// Contact model: object in the gripper.
    pub held: bool,
}

/// What arm-ctl publishes.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmCommand {
    pub joint_velocity_radps: [f64; ARM_DOF],
    pub gripper_close: bool,
    pub phase: GraspPhase,
    /// r_oc(q) = com_offset(q): O → system CoM, body frame.
    pub r_oc_body: Vector3<f64>,
    /// The target was inside Ω at this step.
    pub target_inside: bool,
    /// False if q, the attitude or dt was unusable (zero joint command) or the body motion estimate was not
    /// finite (no body-motion compensation this step).
    pub inputs_valid: bool,
}

/// The controller's state.
#[derive(Debug, Clone, PartialEq)]
pub struct ArmController {
    config: ArmControllerConfig,
    params: VehicleParams,
    grasp: GraspSequence,
    pid: EndEffectorPid,
    pregrasp: JointVector,
    carry: JointVector,
    /// ᴮR_E at the pre-grasp posture: the orientation held relative to Rz(ψ).
    tool_rotation_ref: Matrix3<f64>,
    time_s: f64,
    last_target_world: Option<Vector3<f64>>,
    target_velocity_world: Vector3<f64>,
    last_ik: Option<IkSolution>,
    last_command: ArmCommand,
}

/// Rz(ψ) of a body → world attitude (Z-Y-X Euler yaw).
fn yaw_frame(attitude: &UnitQuaternion<f64>) -> Matrix3<f64> {
    let r = attitude.to_rotation_matrix();
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    Rotation3::from_axis_angle(&Vector3::z_axis(), yaw).into_inner()
}

fn finite3(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

impl ArmController {
    /// A controller in Approach, clock at 0.
    pub fn new(config: ArmControllerConfig, params: VehicleParams) -> Result<Self, ConfigError> {
        params
            .validate()
            .map_err(|e| inconsistent("vehicle", e.to_string()))?;
        config.validate(&params)?;
        let pregrasp = JointVector::from(config.pregrasp_posture_rad);
        let carry = JointVector::from(config.carry_posture_rad);
        let pre_tool = tool_pose_body(&pregrasp, &params.arm);
        let carry_tool = tool_pose_body(&carry, &params.arm);
        let r_oc = com_offset(&pregrasp, &params);
        Ok(Self {
            grasp: GraspSequence::new(
                config.grasp,
                config.workspace,
                pre_tool.position_body_m,
                carry_tool.position_body_m,
            )
            .with_policy(config.grasp_policy),
            pid: EndEffectorPid::new(config.pid),
            pregrasp,
            carry,
            tool_rotation_ref: pre_tool.rotation_body,
            time_s: 0.0,
            last_target_world: None,
            target_velocity_world: Vector3::zeros(),
            last_ik: None,
            last_command: ArmCommand {
                joint_velocity_radps: [0.0; ARM_DOF],
                gripper_close: false,
                phase: GraspPhase::Approach,
                r_oc_body: r_oc,
                target_inside: false,
                inputs_valid: false,
            },
            config,
            params,
        })
    }

    pub fn config(&self) -> &ArmControllerConfig {
        &self.config
    }

    /// The grasp sequence (phase, workspace exits, time inside Ω).
    pub fn grasp(&self) -> &GraspSequence {
        &self.grasp
    }

    /// The IK result of the last end-effector step (None while holding a posture).
    pub fn last_ik(&self) -> Option<&IkSolution> {
        self.last_ik.as_ref()
    }

    /// Controller clock (sum of the accepted dt).
    pub fn time_s(&self) -> f64 {
        self.time_s
    }

    /// Joint-space hold of a posture.
    fn posture_hold(&self, q: &JointVector, posture: &JointVector, dt: f64) -> JointVector {
        let cmd = (posture - q) * self.config.posture_gain_per_s;
        limit_joint_velocity(&cmd, q, &self.params.arm, &self.config.ik, dt)
    }

    /// One control period of length `dt` (s).
    pub fn step(&mut self, dt: f64, input: &ArmInput) -> ArmCommand {
        let arm = &self.params.arm;
        let q = input.q;
        let usable = dt.is_finite()
            && dt > 0.0
            && q.iter().all(|v| v.is_finite())
            && input.attitude.coords.iter().all(|v| v.is_finite());
        if !usable {
            self.last_ik = None;
            self.last_command = ArmCommand {
                joint_velocity_radps: [0.0; ARM_DOF],
                inputs_valid: false,
                ..self.last_command
            };
            return self.last_command;
        }
        self.time_s += dt;
        let r = input.attitude;
        let tool = tool_pose_body(&q, arm);
        let p_be = tool.position_body_m;

        let out = self.grasp.step(&GraspInput {
            time_s: self.time_s,
            target_body_m: input.target_body,
            ee_body_m: p_be,
            gripper: input.gripper,
            held: input.held,
        });
        if out.phase_changed {
            self.pid.reset();
        }

        // Target velocity by filtered differences (reset on a gap in the data).
        if finite3(&input.target_world) {
            if let Some(last) = self.last_target_world {
                let raw = (input.target_world - last) / dt;
                let a = dt / (self.config.target_velocity_filter_s + dt);
                self.target_velocity_world += (raw - self.target_velocity_world) * a;
            }
            self.last_target_world = Some(input.target_world);
        } else {
            self.last_target_world = None;
            self.target_velocity_world = Vector3::zeros();
        }

        let body_ok = finite3(&input.body_velocity_world) && finite3(&input.body_rate_body);
        let body = if body_ok {
            BodyMotion {
                velocity_world_mps: input.body_velocity_world,
                rate_body_radps: input.body_rate_body,
                attitude: r,
            }
        } else {
            BodyMotion {
                attitude: r,
                ..BodyMotion::at_rest()
            }
        };

        let q_dot = match out.setpoint {
            Setpoint::PreGraspPosture => {
                self.last_ik = None;
                self.posture_hold(&q, &self.pregrasp, dt)
            }
            Setpoint::CarryPosture => {
                self.last_ik = None;
                self.posture_hold(&q, &self.carry, dt)
            }
            Setpoint::EndEffector { position_body_m } => {
                let sol = self.servo_end_effector(dt, input, &body, &position_body_m, out.phase);
                self.last_ik = Some(sol);
                sol.joint_velocity_radps
            }
        };
        let r_oc_body = com_offset(&q, &self.params);
        self.last_command = ArmCommand {
            joint_velocity_radps: q_dot.into(),
            gripper_close: out.gripper_close,
            phase: out.phase,
            r_oc_body,
            target_inside: out.target_inside,
            inputs_valid: body_ok,
        };
        self.last_command
    }

    /// PID on the world-frame error to a body-frame setpoint, orientation hold, then (30)–(31).
    fn servo_end_effector(
        &mut self,
        dt: f64,
        input: &ArmInput,
        body: &BodyMotion,
        setpoint_body: &Vector3<f64>,
        phase: GraspPhase,
    ) -> IkSolution {
        let arm = &self.params.arm;
        let q = input.q;
        let r = body.attitude;
        let tool = tool_pose_body(&q, arm);
        let p_be = tool.position_body_m;

        // Measured world velocity of the end-effector (forward form of (30)).
        let q_dot_meas = if input.q_dot_meas.iter().all(|v| v.is_finite()) {
            input.q_dot_meas
        } else {
            JointVector::zeros()
        };
        let j = jacobian_body(&q, arm);
        let v_rel = (j * q_dot_meas).fixed_rows::<3>(0).into_owned();
        let v_ee_world = body.velocity_world_mps + r * (body.rate_body_radps.cross(&p_be) + v_rel);

        // World velocity of the setpoint itself.
        let v_sp_world = match phase {
            GraspPhase::Reach | GraspPhase::Close => {
                let v = self.target_velocity_world * self.config.target_feedforward_gain;
                let cap = self.config.target_velocity_max_mps;
                let n = v.norm();
                if n > cap {
                    v * (cap / n)
                } else {
                    v
                }
            }
            // A body-fixed goal moves with the body.
            _ => body.velocity_world_mps + r * body.rate_body_radps.cross(setpoint_body),
        };

        let error_world = r * (setpoint_body - p_be);
        let u = self.pid.step(dt, &error_world, &(v_sp_world - v_ee_world));
        let linear = v_sp_world + u;

        // Gravity-aligned orientation hold (only a task with the 6×7 Jacobian).
        let angular = match self.config.ik.task {
            TaskMode::Position => Vector3::zeros(),
            TaskMode::PositionOrientation => {
                let r_ref = yaw_frame(&r) * self.tool_rotation_ref;
                let r_e = r.to_rotation_matrix().into_inner() * tool.rotation_body;
                let err = Rotation3::from_matrix_unchecked(r_ref * r_e.transpose()).scaled_axis();
                let w = err * self.config.orientation_gain_per_s;
                let n = w.norm();
                if n > self.config.orientation_rate_max_radps {
                    w * (self.config.orientation_rate_max_radps / n)
                } else {
                    w
                }
            }
        };

        inverse_velocity_kinematics(
            &q,
            &WorldTwist {
                linear_mps: linear,
                angular_radps: angular,
            },
            body,
            arm,
            &self.config.ik,
            dt,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn input(q: JointVector) -> ArmInput {
        ArmInput {
            q,
            q_dot_meas: JointVector::zeros(),
            body_velocity_world: Vector3::zeros(),
            body_rate_body: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            target_world: Vector3::new(0.56, 0.04, 0.25),
            target_body: Vector3::new(0.56, 0.04, 0.25),
            gripper: GripperState {
                opening_m: 0.12,
                closed: false,
            },
            held: false,
        }
    }

    #[test]
    fn config_defaults_nesting_and_errors() {
        let params = VehicleParams::default();
        ArmControllerConfig::default()
            .validate(&params)
            .expect("defaults are valid");
        let c: ArmControllerConfig = serde_json::from_str(
            r#"{"ik": {"task": "position_orientation"}, "grasp": {"lift_height_m": 0.08}}"#,
        )
        .expect("partial config");
        assert_eq!(c.ik.task, TaskMode::PositionOrientation);
        assert_eq!(c.grasp.lift_height_m, 0.08);
        assert_eq!(c.workspace, OperationalSpace::default());
        assert!(serde_json::from_str::<ArmControllerConfig>(r#"{"ik": {"alpha": 1}}"#).is_err());
        let mut bad = ArmControllerConfig::default();
        bad.carry_posture_rad[3] = 1.99;
        assert_eq!(
            bad.validate(&params).unwrap_err().field(),
            "carry_posture_rad[3]"
        );
        let mut bad = ArmControllerConfig::default();
        bad.workspace.l_min_m = -1.0;
        assert_eq!(
            bad.validate(&params).unwrap_err().field(),
            "workspace.l_min_m"
        );
        assert!(ArmController::new(bad, params).is_err());
    }

    #[test]
    fn bad_measurements_give_a_zero_command() {
        let params = VehicleParams::default();
        let mut ctl =
            ArmController::new(ArmControllerConfig::default(), params.clone()).expect("valid");
        let q_g = JointVector::from(ctl.config().pregrasp_posture_rad);
        let ok = ctl.step(0.01, &input(q_g));
        assert!(ok.inputs_valid);
        assert!((ok.r_oc_body - com_offset(&q_g, &params)).norm() < 1e-15);
        let mut q = q_g;
        q[4] = f64::NAN;
        let cmd = ctl.step(0.01, &input(q));
        assert!(!cmd.inputs_valid);
        assert_eq!(cmd.joint_velocity_radps, [0.0; ARM_DOF]);
        assert!(cmd.r_oc_body.iter().all(|v| v.is_finite()));
        let cmd = ctl.step(f64::NAN, &input(q_g));
        assert!(!cmd.inputs_valid && cmd.joint_velocity_radps == [0.0; ARM_DOF]);
        // A bad body estimate still commands the arm, without compensation, and says so.
        let mut i = input(q_g);
        i.body_velocity_world.x = f64::INFINITY;
        let cmd = ctl.step(0.01, &i);
        assert!(!cmd.inputs_valid);
        assert!(cmd.joint_velocity_radps.iter().all(|v| v.is_finite()));
    }
}
