//! Pure-math models of the aerial manipulator: parameters, mixer (8), rotor lag, 7-DoF arm, rigid-body dynamics,
//! floating-base hex-rotor + arm dynamics.
//!
//! Conventions: world NED (gravity (0, 0, +g)), body FRD, quaternion body → world, Euler Z-Y-X.
//! O is the hex-rotor's geometric centre (the controlled point); r_oc (body) points from O to the
//! system CoM C. Thrust F_t ≥ 0 acts along −z_body.

pub mod arm;
pub mod bounds;
pub mod mismatch;
pub mod mixer;
pub mod multibody;
pub mod params;
pub mod rigid_body;
pub mod rotor;
pub mod sensors;

pub use arm::{
    com_offset, mass_properties, ArmFrames, ArmJacobian, JointVector, MassProperties, ToolPose,
};
pub use mismatch::{DrawnPlant, PlantMismatchConfig};
pub use mixer::{AllocationResult, Mixer, Spin};
pub use multibody::{
    ArmServo, BaseAccelerations, BaseState, BaseWrench, FloatingBase, Gripper, GripperCommand,
    JointDrive, MultibodyConfig, SystemMomentum,
};
pub use params::{ArmParams, ParamsError, VehicleParams, ARM_DOF, ROTOR_COUNT};
pub use rigid_body::{
    thrust_torque_about_c, Accelerations, BodyWrench, DynamicsError, RigidBodyState,
};
pub use rotor::{RotorLag, RotorSet};
pub use sensors::{ImuModel, ImuReading, MocapModel, PoseReading, RotorVibration};
