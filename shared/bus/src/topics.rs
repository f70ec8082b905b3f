//! The topic table: each payload type's service name and quality of service, defined once.

use aerograsp_protocol::*;
use aerograsp_samples::*;
use iceoryx2::prelude::ZeroCopySend;

use crate::{Bus, Origin, Result, Subscriber};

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
    /// Deepest queue a subscriber may ask for (`Bus::subscriber_deep`): at least
    /// [`RECORD_DEPTH`], the recorder's.
    const SERVICE_MAX_BUFFER: usize = if Self::SUBSCRIBER_BUFFER > RECORD_DEPTH {
        Self::SUBSCRIBER_BUFFER
    } else {
        RECORD_DEPTH
    };
}

/// The recorder's queue on every topic (iceoryx2 keeps one per publisher). In lockstep the
/// clock master lets the recorder fall at most `aerograsp_runtime::record_gate::SLACK_TICKS`
/// (224) ticks behind, and a process publishes a topic at most once a tick, so none is lost.
/// 224 ticks are about 10 ms of a lockstep flight at ×23: the recorder's CPU is shared with
/// the supervisor's census, whose listings hold a CPU for 1–5 ms at a time on a kernel that
/// preempts SCHED_OTHER work only at its ticks (preempt=none, 250 Hz); with 16 ticks the clock
/// waited for the recorder 10–30 times a 20 s flight (README "Recordings"). Every publisher's
/// segment grows with it (12 subscribers × (depth + 2) samples: 4.7 MB for the largest sample
/// type, `ActiveGenerations` at 1.5 kB, 0.7 MB for a 230-byte state), but only the pages its
/// queues reach are touched: 1.4 MB of /dev/shm for a whole recorded default ensemble.
pub const RECORD_DEPTH: usize = 256;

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

/// The topics a swappable role's output can go to: each gets the controller-output QoS, and
/// [`CONTROLLER_OUTPUTS`] / [`output_watch`] know it by name, so a role table row naming the topic
/// is all the supervisor needs to judge a swap's trial outputs on it.
macro_rules! controller_outputs {
    ($($t:ty => $name:expr),+ $(,)?) => {
        $(topic!($t, $name, publishers = 8, buffer = 8, deep = 512);)+

        /// Names of the controller-output topics (the outputs of swappable roles).
        pub const CONTROLLER_OUTPUTS: &[&str] = &[$(<$t as Topic>::NAME),+];

        /// A deep subscriber to the controller-output topic `topic`, reduced to what a swap trial
        /// judges; `None` if `topic` is not a controller output.
        pub fn output_watch(bus: &Bus, topic: &str) -> Result<Option<Box<dyn OutputWatch>>> {
            $(
                if topic == <$t as Topic>::NAME {
                    return Ok(Some(Box::new(bus.subscriber_deep::<$t>()?)));
                }
            )+
            Ok(None)
        }
    };
}

/// What an [`OutputWatch`] hands over per sample: its header, its content verdict and its
/// publisher.
pub type OutputVisitor<'a> = dyn FnMut(&SampleHeader, std::result::Result<(), Reject>, Origin) + 'a;

/// A controller-output subscriber seen through what a swap trial needs of each sample: its
/// header and its content verdict (the payload type stays behind the box).
pub trait OutputWatch {
    /// The topic watched.
    fn topic(&self) -> &'static str;
    /// Drain the queue in arrival order, calling `f` with each sample's header, its
    /// `check_content` verdict and its publisher; returns how many.
    fn drain_verdicts(&mut self, f: &mut OutputVisitor<'_>) -> Result<usize>;
}

impl<T: Topic + Validate> OutputWatch for Subscriber<T> {
    fn topic(&self) -> &'static str {
        T::NAME
    }

    fn drain_verdicts(&mut self, f: &mut OutputVisitor<'_>) -> Result<usize> {
        self.drain_from(|s, origin| f(s.header(), s.check_content(), origin))
    }
}

topic!(SimClock, "sim_clock");
// The estimator fuses every IMU and mocap sample: a deeper queue so none is lost.
topic!(ImuSample, "imu", publishers = 2, buffer = 16);
topic!(MocapPose, "mocap_pose", publishers = 2, buffer = 16);
topic!(JointState, "joint_state");
topic!(GroundTruth, "ground_truth", publishers = 2, buffer = 16);
topic!(VehicleState, "vehicle_state");
// Controller outputs: old + new generation during a swap, a standby, and a dead one's ports
// until its node is cleaned up. The supervisor reads them deep to check a swap's trial outputs
// (a lockstep run produces them ~15× faster than real time).
controller_outputs! {
    AttitudeSetpoint => "attitude_setpoint",
    RotorCommand => "rotor_command",
}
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
