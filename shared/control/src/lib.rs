//! Pure-math control laws of the hex-rotor: Euler kinematics, position law with the corrected (12), attitude law
//! with the feedback linearisation (13) about the system CoM.
//!
//! Conventions as in `aerograsp-models`: world NED, body FRD, quaternion body → world, Euler Z-Y-X with
//! R = Rz(ψ)Ry(θ)Rx(φ); O is the controlled reference point, r_oc (body) points from O to the CoM C.
//! Gains are inputs (they come from the gains file); nothing here allocates.

pub mod attitude;
pub mod bumpless;
pub mod euler;
pub mod failsafe;
pub mod position;
pub mod stability;
pub mod trajectory;
pub use bumpless::{Bumpless, Tracked};
pub use trajectory::{Setpoint, TakeoffTrajectory};

pub use attitude::{
    achieved_nu2, attitude_error, attitude_law, cascade_attitude_gain, feedback_linearisation,
    limit_body_rate, rate_loop, rate_setpoint_from_attitude, rate_torque, AttitudeGains,
};
pub use euler::{
    body_rate_from_euler_rate, euler_from_quaternion, euler_from_rotation,
    euler_rate_from_body_rate, quaternion_from_euler, quaternion_from_wxyz, rotation_from_euler,
    t_matrix, w_matrix, w_matrix_dot, wrap_angle, wxyz_from_quaternion, EulerError,
};
pub use failsafe::{
    Failsafe, FailsafeConfig, FailsafeConfigError, FailsafeInput, FailsafeOutput, FailsafePhase,
};
pub use position::{
    com_acceleration_term, position_law, thrust_and_attitude, PositionGains, ThrustAttitude,
};
pub use stability::{check_pd_gains, UnstableAxis, ATTITUDE_AXES, POSITION_AXES};
