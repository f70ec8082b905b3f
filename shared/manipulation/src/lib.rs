//! Pure-math arm control for aerial grasping (paper §3.3, MODEL.md §6): the operational space Ω (32), the
//! inverse velocity kinematics (30) with the redundancy law (31), the end-effector PID, the grasp sequence,
//! and the [`ArmController`] that the arm-ctl process wraps.
//!
//! Conventions as in `aerograsp-models`: world NED, body FRD, quaternion body → world, O the hex centre;
//! body-frame positions are relative to O. The arm kinematics are `aerograsp_models::arm`'s. No IPC; the
//! step functions do not allocate.

pub mod controller;
pub mod error;
pub mod grasp;
pub mod ik;
pub mod pid;
pub mod workspace;

pub use controller::{ArmCommand, ArmController, ArmControllerConfig, ArmInput};
pub use error::ConfigError;
pub use grasp::{
    FailReason, GraspConfig, GraspInput, GraspOutput, GraspPhase, GraspPolicy, GraspSequence,
    GripperState, Setpoint,
};
pub use ik::{
    body_twist_from_world, inverse_velocity_kinematics, joint_limit_cost, joint_limit_gradient,
    limit_joint_velocity, redundancy_resolution, world_twist_of, BodyMotion, IkConfig, IkSolution,
    TaskMode, WorldTwist,
};
pub use pid::{EndEffectorPid, PidConfig};
pub use workspace::{Margins, OmegaCoordinates, OperationalSpace};
