//! Joint velocity servos and the gripper, and their settings.

use crate::arm::JointVector;
use crate::params::{positive, ArmParams, ParamsError, ARM_DOF};
use crate::rigid_body::DynamicsError;
use serde::{Deserialize, Serialize};

/// Servo and gripper settings (the arm's geometry and mass come from [`ArmParams`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MultibodyConfig {
    /// First-order time constant τ of each joint velocity's response to its command (*assumed*).
    pub joint_time_constant_s: f64,
    /// |q̇_i| limit (*assumed*).
    pub joint_velocity_limit_radps: [f64; ARM_DOF],
    /// Near a position limit the command is capped at k·(distance to the limit), so the joint brakes
    /// and stops at the limit without overshoot; needs k·τ ≤ 1/4 (critical damping).
    pub joint_limit_gain_per_s: f64,
    /// Largest gripper opening (MODEL.md §1: 12 cm).
    pub gripper_max_opening_m: f64,
    /// Gripper opening/closing speed (*assumed*).
    pub gripper_rate_mps: f64,
}

impl Default for MultibodyConfig {
    fn default() -> Self {
        Self {
            joint_time_constant_s: 0.05,
            joint_velocity_limit_radps: [1.5; ARM_DOF],
            joint_limit_gain_per_s: 4.0,
            gripper_max_opening_m: 0.12,
            gripper_rate_mps: 0.10,
        }
    }
}

impl MultibodyConfig {
    /// Checks every field; the first bad one is named in the error.
    pub fn validate(&self) -> Result<(), ParamsError> {
        positive("joint_time_constant_s", self.joint_time_constant_s)?;
        for (i, v) in self.joint_velocity_limit_radps.iter().enumerate() {
            positive(&format!("joint_velocity_limit_radps[{i}]"), *v)?;
        }
        positive("joint_limit_gain_per_s", self.joint_limit_gain_per_s)?;
        if self.joint_limit_gain_per_s * self.joint_time_constant_s > 0.25 {
            return Err(ParamsError::OutOfRange {
                field: "joint_limit_gain_per_s".into(),
                value: self.joint_limit_gain_per_s,
                expected: "k·joint_time_constant_s ≤ 0.25 (no overshoot at a joint limit)",
            });
        }
        positive("gripper_max_opening_m", self.gripper_max_opening_m)?;
        positive("gripper_rate_mps", self.gripper_rate_mps)?;
        Ok(())
    }
}

/// What the gripper is told to do.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GripperCommand {
    Open,
    Close,
}

/// Gripper opening in [0, max], moving towards its target at a limited rate. Its mass is part of link 7.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gripper {
    opening_m: f64,
    target_m: f64,
    max_opening_m: f64,
    rate_mps: f64,
}

impl Gripper {
    /// A fully open gripper.
    pub fn new(config: &MultibodyConfig) -> Self {
        Self {
            opening_m: config.gripper_max_opening_m,
            target_m: config.gripper_max_opening_m,
            max_opening_m: config.gripper_max_opening_m,
            rate_mps: config.gripper_rate_mps,
        }
    }

    /// Open fully or close fully.
    pub fn command(&mut self, command: GripperCommand) {
        self.target_m = match command {
            GripperCommand::Open => self.max_opening_m,
            GripperCommand::Close => 0.0,
        };
    }

    /// Move towards an opening, clamped into [0, max] (a non-finite target is ignored).
    pub fn set_target_opening(&mut self, opening_m: f64) {
        if opening_m.is_finite() {
            self.target_m = opening_m.clamp(0.0, self.max_opening_m);
        }
    }

    /// Advance by dt (≥ 0): the opening moves at most rate·dt towards the target.
    pub fn step(&mut self, dt: f64) {
        let max_move = self.rate_mps * dt.max(0.0);
        let delta = (self.target_m - self.opening_m).clamp(-max_move, max_move);
        self.opening_m = (self.opening_m + delta).clamp(0.0, self.max_opening_m);
    }

    pub fn opening_m(&self) -> f64 {
        self.opening_m
    }

    pub fn target_opening_m(&self) -> f64 {
        self.target_m
    }

    pub fn max_opening_m(&self) -> f64 {
        self.max_opening_m
    }

    /// True once the opening has reached 0.
    pub fn is_closed(&self) -> bool {
        self.opening_m <= 0.0
    }

    /// True once the opening has reached its maximum.
    pub fn is_fully_open(&self) -> bool {
        self.opening_m >= self.max_opening_m
    }
}

/// Joint velocity servos plus the gripper.
///
/// Each joint velocity follows its command with a first-order lag τ, discretised exactly over a step
/// (q̇⁺ = v + (q̇ − v)e^{−dt/τ}, so |q̇| never exceeds the velocity limit), where v is the command clamped to
/// the velocity limit and capped near a position limit at k·(q_max − q) resp. k·(q_min − q): at a limit
/// the velocity into the limit is zero. A last one-step guard keeps q inside the limits whatever the state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmServo {
    time_constant_s: f64,
    velocity_limit_radps: [f64; ARM_DOF],
    limit_gain_per_s: f64,
    joint_min_rad: [f64; ARM_DOF],
    joint_max_rad: [f64; ARM_DOF],
    command_radps: JointVector,
    gripper: Gripper,
}

impl ArmServo {
    /// Servos with zero command; position limits from `arm`.
    pub fn new(config: &MultibodyConfig, arm: &ArmParams) -> Self {
        Self {
            time_constant_s: config.joint_time_constant_s,
            velocity_limit_radps: config.joint_velocity_limit_radps,
            limit_gain_per_s: config.joint_limit_gain_per_s,
            joint_min_rad: arm.joint_min_rad,
            joint_max_rad: arm.joint_max_rad,
            command_radps: JointVector::zeros(),
            gripper: Gripper::new(config),
        }
    }

    /// Set the commanded joint velocities (a non-finite entry is refused and the command kept).
    pub fn set_velocity_command(
        &mut self,
        command_radps: &JointVector,
    ) -> Result<(), DynamicsError> {
        if !command_radps.iter().all(|v| v.is_finite()) {
            return Err(DynamicsError::NonFiniteInput);
        }
        self.command_radps = *command_radps;
        Ok(())
    }

    pub fn velocity_command(&self) -> JointVector {
        self.command_radps
    }

    /// The constant q̈ to apply over the next step of length dt from (q, q̇).
    pub fn joint_acceleration(&self, dt: f64, q: &JointVector, q_dot: &JointVector) -> JointVector {
        let decay = (-dt / self.time_constant_s).exp();
        let k = self.limit_gain_per_s;
        JointVector::from_fn(|i, _| {
            let v_max = self.velocity_limit_radps[i];
            let (lo, hi) = (self.joint_min_rad[i], self.joint_max_rad[i]);
            let target = self.command_radps[i]
                .clamp(-v_max, v_max)
                .min(k * (hi - q[i]))
                .max(k * (lo - q[i]))
                .clamp(-v_max, v_max);
            let mut next = target + (q_dot[i] - target) * decay;
            // q⁺ = q + dt(q̇ + q̇⁺)/2 for a constant q̈: keep it inside [lo, hi].
            let next_hi = 2.0 * (hi - q[i]) / dt - q_dot[i];
            let next_lo = 2.0 * (lo - q[i]) / dt - q_dot[i];
            next = next.min(next_hi).max(next_lo);
            (next - q_dot[i]) / dt
        })
    }

    pub fn gripper(&self) -> &Gripper {
        &self.gripper
    }

    pub fn gripper_mut(&mut self) -> &mut Gripper {
        &mut self.gripper
    }
}

/// How the joints move during a step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum JointDrive {
    /// Commanded joint velocities, through the servo model (limits enforced).
    Velocity(JointVector),
    /// Prescribed q̈, bypassing the servo (the caller keeps the joints within their limits).
    Acceleration(JointVector),
}
