//! The topic table: each payload type's service name and quality of service, defined once.

use aerograsp_protocol::*;
use aerograsp_samples::*;
use iceoryx2::prelude::ZeroCopySend;

/// A payload type bound to its topic name and QoS. Both sides use these constants, so opening an
/// existing service never disagrees on its settings.
pub trait Topic: ZeroCopySend + HasHeader + Copy + Default + core::fmt::Debug + 'static {
    const NAME: &'static str;
    /// Old + new generation during a swap, plus a standby.
    const MAX_PUBLISHERS: usize = 4;
    const MAX_SUBSCRIBERS: usize = 12;
    /// A newly started subscriber gets the last sample at once.
    const HISTORY: usize = 1;
    const SUBSCRIBER_BUFFER: usize = 4;
    /// Deepest queue a subscriber may ask for (`Bus::subscriber_deep`).
    const SERVICE_MAX_BUFFER: usize = Self::SUBSCRIBER_BUFFER;
}

macro_rules! topic {
    ($t:ty, $name:expr) => {
        impl Topic for $t {
            const NAME: &'static str = $name;
        }
    };
    ($t:ty, $name:expr, publishers = $p:expr, buffer = $b:expr) => {
        impl Topic for $t {
            const NAME: &'static str = $name;
            const MAX_PUBLISHERS: usize = $p;
            const SUBSCRIBER_BUFFER: usize = $b;
        }
    };
    ($t:ty, $name:expr, publishers = $p:expr, buffer = $b:expr, deep = $d:expr) => {
        impl Topic for $t {
            const NAME: &'static str = $name;
            const MAX_PUBLISHERS: usize = $p;
            const SUBSCRIBER_BUFFER: usize = $b;
            const SERVICE_MAX_BUFFER: usize = $d;
        }
    };
}

topic!(SimClock, "sim_clock");
// The estimator fuses every IMU and mocap sample: a deeper queue so none is lost.
topic!(ImuSample, "imu", publishers = 2, buffer = 16);
topic!(MocapPose, "mocap_pose", publishers = 2, buffer = 16);
topic!(JointState, "joint_state");
topic!(GroundTruth, "ground_truth", publishers = 2, buffer = 16);
topic!(VehicleState, "vehicle_state");
// Controller outputs: old + new generation during a swap, a standby, and a dead one's ports
// until its node is cleaned up.
// The supervisor reads them deep to check a swap's trial outputs (a lockstep run produces
// them ~15× faster than real time).
topic!(
    AttitudeSetpoint,
    "attitude_setpoint",
    publishers = 8,
    buffer = 8,
    deep = 512
);
topic!(
    RotorCommand,
    "rotor_command",
    publishers = 8,
    buffer = 8,
    deep = 512
);
topic!(
    ControllerHandover,
    "controller_handover",
    publishers = 16,
    buffer = 16
);
topic!(ActiveGenerations, "active_generations");
// Every process publishes heartbeats; the supervisor reads them all.
topic!(Heartbeat, "heartbeat", publishers = 24, buffer = 64);
topic!(SupervisorCommand, "supervisor_command");
topic!(JointCommand, "joint_command");
topic!(TargetPose, "target_pose");
topic!(ArmStatus, "arm_status");
topic!(DisturbanceEstimate, "disturbance_estimate");
