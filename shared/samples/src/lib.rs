//! Fixed-layout samples of every topic in the ensemble, their common header, and validation.
//!
//! Every payload is `#[repr(C)]`, `ZeroCopySend`, fixed size and heap-free, and starts with
//! [`SampleHeader`]. Sizes and alignments are asserted at compile time so that a change in a
//! layout is a compile error here, not a silent mismatch between two processes.

use iceoryx2::prelude::ZeroCopySend;

mod validate;
pub use validate::{from_the_future, Reject, RejectCounters, Validate, FUTURE_TOLERANCE_NS};

/// Header every sample starts with (PX4's `timestamp` / `timestamp_sample`).
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::SampleHeader")]
pub struct SampleHeader {
    /// Per-publisher sequence number, starting at 1 (0 means "never written").
    pub sequence: u64,
    /// Generation of the producing process (bumped by the supervisor on restart or swap).
    pub generation: u32,
    /// Index of the producing process in the ensemble file.
    pub producer: u32,
    /// When the measurement this sample derives from was taken (ensemble clock, ns).
    pub t_sample_ns: u64,
    /// When this sample was published (ensemble clock, ns).
    pub t_publish_ns: u64,
}

/// Access to the common header, implemented by every payload.
pub trait HasHeader {
    fn header(&self) -> &SampleHeader;
    fn header_mut(&mut self) -> &mut SampleHeader;
}

/// Implements [`HasHeader`] for payloads whose first field is `header` (used by the protocol
/// crate too).
#[macro_export]
macro_rules! has_header {
    ($($t:ty),* $(,)?) => {$(
        impl $crate::HasHeader for $t {
            fn header(&self) -> &$crate::SampleHeader { &self.header }
            fn header_mut(&mut self) -> &mut $crate::SampleHeader { &mut self.header }
        }
    )*};
}

/// Lockstep simulation clock, published by plant-sim before it wakes the services due at a tick.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::SimClock")]
pub struct SimClock {
    pub header: SampleHeader,
    pub tick: u64,
    pub t_ns: u64,
    pub physics_dt_ns: u64,
}

/// IMU sample at the body reference point O (FRD body frame).
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::ImuSample")]
pub struct ImuSample {
    pub header: SampleHeader,
    /// Specific force f = Rᵀ(a − g), m/s² (reads (0, 0, −g) at rest, level).
    pub specific_force_mps2: [f64; 3],
    pub body_rate_radps: [f64; 3],
}

/// Motion-capture pose of the body reference point, stamped with the time it was taken.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::MocapPose")]
pub struct MocapPose {
    pub header: SampleHeader,
    /// NED position of O, m.
    pub position_m: [f64; 3],
    /// Attitude quaternion body → world, (w, x, y, z).
    pub attitude_wxyz: [f64; 4],
}

/// Number of arm joints.
pub const ARM_JOINTS: usize = 7;
/// Number of rotors.
pub const ROTORS: usize = 6;

/// Measured arm joint angles and gripper opening.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::JointState")]
pub struct JointState {
    pub header: SampleHeader,
    pub position_rad: [f64; ARM_JOINTS],
    pub velocity_radps: [f64; ARM_JOINTS],
    pub gripper_opening_m: f64,
}

/// Simulator ground truth. For evaluation only: controllers and estimators never read it.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::GroundTruth")]
pub struct GroundTruth {
    pub header: SampleHeader,
    pub position_m: [f64; 3],
    pub velocity_mps: [f64; 3],
    pub attitude_wxyz: [f64; 4],
    pub body_rate_radps: [f64; 3],
    pub rotor_speed_radps: [f64; ROTORS],
    pub com_offset_m: [f64; 3],
    pub wind_mps: [f64; 3],
}

/// Estimated vehicle state, published by state-estimator; what the controllers fly on.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::VehicleState")]
pub struct VehicleState {
    pub header: SampleHeader,
    pub position_m: [f64; 3],
    pub velocity_mps: [f64; 3],
    pub attitude_wxyz: [f64; 4],
    pub body_rate_radps: [f64; 3],
    /// Z-Y-X Euler angles (roll, pitch, yaw), rad.
    pub euler_rad: [f64; 3],
    /// Euler angle rates, rad/s.
    pub euler_rate_radps: [f64; 3],
    pub position_std_m: [f64; 3],
    /// Bias-corrected specific force, m/s² (body).
    pub specific_force_mps2: [f64; 3],
}

/// Output of position-ctl: collective thrust and attitude setpoint, and the ν1 it applied.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::AttitudeSetpoint")]
pub struct AttitudeSetpoint {
    pub header: SampleHeader,
    pub thrust_n: f64,
    /// Desired (roll, pitch, yaw), rad.
    pub euler_d_rad: [f64; 3],
    /// Virtual translational input ν1 actually applied, m/s² (NED): after the tilt and vertical
    /// guards of (12), which the disturbance observer must not read as a disturbance.
    pub nu1_mps2: [f64; 3],
    /// The position setpoint of this cycle (trajectory), m.
    pub position_setpoint_m: [f64; 3],
    pub velocity_setpoint_mps: [f64; 3],
}

/// Output of attitude-ctl: rotor speed commands, and the ν2 and torque it applied.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::RotorCommand")]
pub struct RotorCommand {
    pub header: SampleHeader,
    pub rotor_speed_radps: [f64; ROTORS],
    /// Virtual rotational input ν2 actually applied, rad/s² (Euler accelerations): what the
    /// mixer's clamped rotor speeds give when it saturated (`achieved_nu2`), not what was asked.
    pub nu2_radps2: [f64; 3],
    /// The thrust and the torque about O asked of the mixer (before any saturation), N, N·m.
    pub thrust_n: f64,
    pub torque_nm: [f64; 3],
    /// 1 when the allocation saturated.
    pub saturated: u32,
    pub _pad: u32,
}

/// Output of arm-ctl: joint velocity and gripper commands.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::JointCommand")]
pub struct JointCommand {
    pub header: SampleHeader,
    pub velocity_radps: [f64; ARM_JOINTS],
    /// 1: close the gripper; 0: open it.
    pub gripper_close: u32,
    pub _pad: u32,
}

/// Motion-capture position of the target object (a marker on it), and whether the plant's
/// contact model says the gripper holds it.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::TargetPose")]
pub struct TargetPose {
    pub header: SampleHeader,
    pub position_m: [f64; 3],
    pub held: u32,
    pub _pad: u32,
}

/// arm-ctl's state for the hex-rotor controllers and the evaluation: the CoM offset r_oc(q),
/// the grasp phase and the operational-space check.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::ArmStatus")]
pub struct ArmStatus {
    pub header: SampleHeader,
    pub com_offset_m: [f64; 3],
    pub phase: u32,
    pub target_in_workspace: u32,
    pub workspace_exits: u64,
    /// Why the grasp failed (`arm_fail` codes; 0 while it has not).
    pub fail_reason: u32,
    /// The grasp policy arm-ctl runs (0 opportunistic, 1 scheduled).
    pub grasp_policy: u32,
}

/// ArmStatus.phase codes, in grasp-sequence order.
pub mod arm_phase {
    pub const APPROACH: u32 = 0;
    pub const REACH: u32 = 1;
    pub const CLOSE: u32 = 2;
    pub const LIFT: u32 = 3;
    pub const RETREAT: u32 = 4;
    pub const DONE: u32 = 5;
    pub const FAILED: u32 = 6;
    pub const REFUSED: u32 = 7;
    /// Before the grasp sequence starts (posture held during take-off).
    pub const IDLE: u32 = 99;

    /// Name of a phase code (traces, reports).
    pub fn name(code: u32) -> &'static str {
        match code {
            APPROACH => "approach",
            REACH => "reach",
            CLOSE => "close",
            LIFT => "lift",
            RETREAT => "retreat",
            DONE => "done",
            FAILED => "failed",
            REFUSED => "refused",
            _ => "idle",
        }
    }
}

/// ArmStatus.fail_reason codes.
pub mod arm_fail {
    pub const NONE: u32 = 0;
    pub const TARGET_LEFT_WORKSPACE: u32 = 1;
    pub const REACH_TIMEOUT: u32 = 2;
    pub const GRASP_MISSED: u32 = 3;
    pub const GRIPPER_TIMEOUT: u32 = 4;
    pub const OBJECT_DROPPED: u32 = 5;
    pub const LIFT_TIMEOUT: u32 = 6;
    pub const RETREAT_TIMEOUT: u32 = 7;

    /// Name of a failure code (traces, reports); "" for none.
    pub fn name(code: u32) -> &'static str {
        match code {
            TARGET_LEFT_WORKSPACE => "target_left_workspace",
            REACH_TIMEOUT => "reach_timeout",
            GRASP_MISSED => "grasp_missed",
            GRIPPER_TIMEOUT => "gripper_timeout",
            OBJECT_DROPPED => "object_dropped",
            LIFT_TIMEOUT => "lift_timeout",
            RETREAT_TIMEOUT => "retreat_timeout",
            _ => "",
        }
    }
}

/// Output of wind-observer: the acceleration-feedback terms (Q(s)·Δ̂) for both loops.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::DisturbanceEstimate")]
pub struct DisturbanceEstimate {
    pub header: SampleHeader,
    /// Added to ν1 by position-ctl, m/s² (NED).
    pub nu1_af_mps2: [f64; 3],
    /// Added to ν2 by attitude-ctl, rad/s² (Euler accelerations).
    pub nu2_af_radps2: [f64; 3],
}

/// A controller's state for the one that replaces it (bumpless transfer), published by the
/// active generation of a role every cycle and tracked by its standby or successor.
#[repr(C)]
#[derive(
    Debug,
    Clone,
    Copy,
    Default,
    PartialEq,
    ZeroCopySend,
    serde::Serialize,
    serde::Deserialize,
    schemars::JsonSchema,
)]
#[type_name("aerograsp::ControllerHandover")]
pub struct ControllerHandover {
    pub header: SampleHeader,
    /// Mission time origin (ensemble clock, ns) of the take-off trajectory.
    pub mission_epoch_ns: u64,
    /// Weight of the acceleration feedback now applied, 0..1 (ramps on a swap).
    pub af_weight: f64,
    /// Bumpless-transfer offset still being applied to ν, and ν as applied this cycle.
    pub nu_offset: [f64; 3],
    pub nu_applied: [f64; 3],
    /// The last output: thrust + Euler setpoint (position) or rotor speeds (attitude).
    pub last_output: [f64; 6],
    /// Vehicle-state sample (t_sample) this cycle's output was computed from.
    pub state_t_sample_ns: u64,
    pub has_epoch: u32,
    pub _pad: u32,
}

has_header!(
    SimClock,
    ImuSample,
    MocapPose,
    JointState,
    GroundTruth,
    VehicleState,
    AttitudeSetpoint,
    RotorCommand,
    JointCommand,
    TargetPose,
    ArmStatus,
    DisturbanceEstimate,
    ControllerHandover,
);

// Layouts are part of the inter-process contract: pin them.
const _: () = {
    use core::mem::{align_of, size_of};
    assert!(size_of::<SampleHeader>() == 32);
    assert!(size_of::<SimClock>() == 32 + 24);
    assert!(size_of::<ImuSample>() == 32 + 48);
    assert!(size_of::<MocapPose>() == 32 + 56);
    assert!(size_of::<JointState>() == 32 + 120);
    assert!(size_of::<GroundTruth>() == 32 + 8 * 25);
    assert!(size_of::<VehicleState>() == 32 + 8 * 25);
    assert!(size_of::<AttitudeSetpoint>() == 32 + 8 * 13);
    assert!(size_of::<RotorCommand>() == 32 + 8 * 13 + 8);
    assert!(size_of::<JointCommand>() == 32 + 56 + 8);
    assert!(size_of::<TargetPose>() == 32 + 24 + 8);
    assert!(size_of::<ArmStatus>() == 32 + 24 + 8 + 8 + 8);
    assert!(size_of::<DisturbanceEstimate>() == 32 + 48);
    assert!(size_of::<ControllerHandover>() == 32 + 16 + 48 + 48 + 16);
    assert!(align_of::<ImuSample>() == 8);
};

/// Helpers for the quaternion layout used in samples.
pub fn quat_is_unit(wxyz: &[f64; 4]) -> bool {
    let n2: f64 = wxyz.iter().map(|v| v * v).sum();
    (n2 - 1.0).abs() < 1e-3
}
