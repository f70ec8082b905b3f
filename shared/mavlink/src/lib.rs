//! MAVLink for the ensemble: a [`Link`] over UDP or a serial line, the autopilot's clock
//! against ours ([`ClockOffset`]), and the conversions between MAVLink messages and the
//! ensemble's samples, used by mavlink-bridge (the ensemble's side) and by plant-sim's MAVLink
//! face (mavlink-sim, an autopilot's side) alike, so the two cannot disagree on a unit, a frame
//! or a sign.
//!
//! Frames: MAVLink's local frame is NED and its body frame FRD, as the ensemble's; quaternions
//! are `[w, x, y, z]`, body to local, as the ensemble's `attitude_wxyz`.

pub mod link;

pub use link::{Direction, Frame, Link, LinkCounters, Peer, MAX_FRAMES_PER_DRAIN};
pub use mavlink;

use aerograsp_control::{
    euler_from_quaternion, euler_rate_from_body_rate, quaternion_from_euler, wxyz_from_quaternion,
};
use aerograsp_samples::{Validate, VehicleState};
use mavlink::dialects::common::{
    AttitudeTargetTypemask, HighresImuUpdatedFlags, MavAutopilot, MavFrame,
    ATTITUDE_QUATERNION_DATA, HIGHRES_IMU_DATA, LOCAL_POSITION_NED_DATA, ODOMETRY_DATA,
    SET_ATTITUDE_TARGET_DATA,
};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// PX4's custom main modes (`custom_mode` bits 16–23 of HEARTBEAT, `px4_custom_mode.h`).
pub mod px4 {
    pub const MAIN_MODE_MANUAL: u32 = 1;
    pub const MAIN_MODE_OFFBOARD: u32 = 6;
    /// HEARTBEAT's `custom_mode` of a main mode.
    pub const fn custom_mode(main: u32) -> u32 {
        main << 16
    }
    pub const fn main_mode(custom_mode: u32) -> u32 {
        (custom_mode >> 16) & 0xFF
    }
}

/// Whether an autopilot's HEARTBEAT says its offboard computer is in control: PX4's OFFBOARD,
/// ArduPilot Copter's GUIDED or GUIDED_NOGPS.
pub fn offboard_in_control(autopilot: MavAutopilot, custom_mode: u32) -> bool {
    match autopilot {
        MavAutopilot::MAV_AUTOPILOT_PX4 => px4::main_mode(custom_mode) == px4::MAIN_MODE_OFFBOARD,
        MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA => matches!(custom_mode, 4 | 20),
        _ => false,
    }
}

/// When the bridge may take control: not at once from an autopilot it first hears already
/// armed and in offboard (a restarted ensemble must not take over a vehicle in the air with an
/// estimator that has just started), only once the autopilot has been out of offboard and a
/// pilot has switched it back. While the gate is open the setpoints stream whatever the mode
/// (PX4 wants them streaming before it accepts OFFBOARD).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControlGate {
    /// No HEARTBEAT yet.
    Unknown,
    /// First heard armed in offboard: setpoints withheld until it leaves offboard.
    WaitForModeChange,
    Open,
}

impl ControlGate {
    /// `at_once`: the file says the bridge may take control at once (the loopback rig).
    pub fn new(at_once: bool) -> Self {
        if at_once {
            ControlGate::Open
        } else {
            ControlGate::Unknown
        }
    }

    /// An autopilot HEARTBEAT: armed, and whether offboard is in control.
    pub fn heartbeat(&mut self, armed: bool, offboard: bool) {
        *self = match *self {
            ControlGate::Unknown if armed && offboard => ControlGate::WaitForModeChange,
            ControlGate::WaitForModeChange if offboard => ControlGate::WaitForModeChange,
            _ => ControlGate::Open,
        };
    }

    pub fn open(&self) -> bool {
        *self == ControlGate::Open
    }
}

/// The remote clock against ours: `ours ≈ remote + offset`, with `offset` the smallest
/// `received − stamped` seen over the current block of samples and the two before it, i.e. the
/// remote stamp plus the link's quickest delivery. A sample is never put after its own arrival
/// (it is taken in before it is used). A sample delivered late keeps its old offset, so it
/// looks as old as it is and the freshness checks downstream refuse it; only two whole blocks
/// delivered later than before (a slower link) move the estimate, since one-way stamps cannot
/// tell that from a clock change. When the remote clock goes back by more than [`CLOCK_JUMP_NS`] (an autopilot
/// reboot) the estimate starts over.
#[derive(Debug, Clone)]
pub struct ClockOffset {
    block: u32,
    in_block: u32,
    current_min: i128,
    /// The two completed blocks before the current one.
    previous_min: [i128; 2],
    started: bool,
    last_remote_ns: u64,
    observed: u64,
    pub resets: u64,
}

/// The remote clock going back by more than this is a new remote clock (a reboot).
pub const CLOCK_JUMP_NS: u64 = 1_000_000_000;
/// Samples taken in before the estimate is trusted ([`ClockOffset::settled`]).
pub const CLOCK_WARM_UP: u64 = 16;

impl ClockOffset {
    /// `block`: samples per block (the IMU's rate gives about a second).
    pub fn new(block: u32) -> Self {
        Self {
            block: block.max(1),
            in_block: 0,
            current_min: i128::MAX,
            previous_min: [i128::MAX; 2],
            started: false,
            last_remote_ns: 0,
            observed: 0,
            resets: 0,
        }
    }

    /// Take in a sample stamped `remote_ns` by the remote clock and received at `local_ns`;
    /// returns its time on our clock (never after `local_ns`).
    pub fn observe(&mut self, remote_ns: u64, local_ns: u64) -> u64 {
        let d = local_ns as i128 - remote_ns as i128;
        if self.started && remote_ns.saturating_add(CLOCK_JUMP_NS) < self.last_remote_ns {
            self.resets += 1;
            self.started = false;
        }
        if !self.started {
            self.started = true;
            self.in_block = 0;
            self.observed = 0;
            self.current_min = d;
            self.previous_min = [d; 2];
        }
        self.last_remote_ns = remote_ns;
        self.observed += 1;
        self.current_min = self.current_min.min(d);
        self.in_block += 1;
        if self.in_block >= self.block {
            self.previous_min = [self.previous_min[1], self.current_min];
            self.current_min = i128::MAX;
            self.in_block = 0;
        }
        self.place(remote_ns, local_ns)
    }

    /// `remote_ns` on our clock by the estimate, never after `local_ns`.
    fn place(&self, remote_ns: u64, local_ns: u64) -> u64 {
        (remote_ns as i128 + self.offset_ns()).clamp(0, local_ns as i128) as u64
    }

    /// The estimate now, ns (ours − remote); `i128::MAX` before the first sample.
    pub fn offset_ns(&self) -> i128 {
        self.current_min
            .min(self.previous_min[0])
            .min(self.previous_min[1])
    }

    /// Whether [`CLOCK_WARM_UP`] samples have been taken in since the estimate (re)started.
    pub fn settled(&self) -> bool {
        self.started && self.observed >= CLOCK_WARM_UP
    }

    /// A remote stamp on our clock by the estimate (`None` before it is settled).
    pub fn to_local(&self, remote_ns: u64, local_now_ns: u64) -> Option<u64> {
        self.settled().then(|| self.place(remote_ns, local_now_ns))
    }
}

/// HIGHRES_IMU's accelerometer and gyro axes: all six or the sample is refused.
const INERTIAL: HighresImuUpdatedFlags = HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XACC
    .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YACC)
    .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZACC)
    .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XGYRO)
    .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_YGYRO)
    .union(HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_ZGYRO);

/// Whether HIGHRES_IMU carries all of the accelerometer and gyro axes.
pub fn highres_imu_has_inertial(m: &HIGHRES_IMU_DATA) -> bool {
    m.fields_updated.contains(INERTIAL)
}

/// HIGHRES_IMU of a specific force (m/s², FRD) and body rate (rad/s) stamped `time_usec`.
pub fn highres_imu(
    time_usec: u64,
    specific_force: [f64; 3],
    body_rate: [f64; 3],
) -> HIGHRES_IMU_DATA {
    HIGHRES_IMU_DATA {
        time_usec,
        xacc: specific_force[0] as f32,
        yacc: specific_force[1] as f32,
        zacc: specific_force[2] as f32,
        xgyro: body_rate[0] as f32,
        ygyro: body_rate[1] as f32,
        zgyro: body_rate[2] as f32,
        fields_updated: INERTIAL,
        ..Default::default()
    }
}

/// ODOMETRY of a pose (NED position, body-to-NED `[w, x, y, z]`) and velocity, stamped
/// `time_usec`; covariances unknown (NaN in their first element, as MAVLink asks).
pub fn odometry(
    time_usec: u64,
    position_m: [f64; 3],
    attitude_wxyz: [f64; 4],
    velocity_mps: [f64; 3],
    body_rate_radps: [f64; 3],
) -> ODOMETRY_DATA {
    let mut pose_covariance = [0.0f32; 21];
    pose_covariance[0] = f32::NAN;
    let mut velocity_covariance = [0.0f32; 21];
    velocity_covariance[0] = f32::NAN;
    // The update fills MAVLink 2's extension fields (reset_counter, estimator_type, quality)
    // should another crate turn the `mav2-message-extensions` feature on.
    #[allow(clippy::needless_update)]
    ODOMETRY_DATA {
        time_usec,
        x: position_m[0] as f32,
        y: position_m[1] as f32,
        z: position_m[2] as f32,
        q: attitude_wxyz.map(|v| v as f32),
        vx: velocity_mps[0] as f32,
        vy: velocity_mps[1] as f32,
        vz: velocity_mps[2] as f32,
        rollspeed: body_rate_radps[0] as f32,
        pitchspeed: body_rate_radps[1] as f32,
        yawspeed: body_rate_radps[2] as f32,
        pose_covariance,
        velocity_covariance,
        frame_id: MavFrame::MAV_FRAME_LOCAL_NED,
        child_frame_id: MavFrame::MAV_FRAME_BODY_FRD,
        ..Default::default()
    }
}

/// The pose of an ODOMETRY in the local NED frame (`None`: another frame, or not finite).
pub fn odometry_pose(m: &ODOMETRY_DATA) -> Option<([f64; 3], [f64; 4])> {
    if m.frame_id != MavFrame::MAV_FRAME_LOCAL_NED {
        return None;
    }
    let p = [m.x as f64, m.y as f64, m.z as f64];
    let q = m.q.map(|v| v as f64);
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    if !p.iter().chain(q.iter()).all(|v| v.is_finite()) || !(0.5..1.5).contains(&norm) {
        return None;
    }
    Some((p, q.map(|v| v / norm)))
}

/// Thrust in N as SET_ATTITUDE_TARGET's normalised 0..1, linear in force (clamped).
pub fn normalised_thrust(thrust_n: f64, full_n: f64) -> f32 {
    (thrust_n / full_n).clamp(0.0, 1.0) as f32
}

/// SET_ATTITUDE_TARGET: attitude (Z-Y-X Euler angles, as the ensemble's setpoints) and thrust;
/// the body rates are ignored (`type_mask`), so the autopilot's attitude loop flies it.
pub fn attitude_target(
    time_boot_ms: u32,
    target: (u8, u8),
    euler_d_rad: [f64; 3],
    thrust_n: f64,
    full_n: f64,
) -> SET_ATTITUDE_TARGET_DATA {
    let q = quaternion_from_euler(&Vector3::from(euler_d_rad));
    SET_ATTITUDE_TARGET_DATA {
        time_boot_ms,
        target_system: target.0,
        target_component: target.1,
        type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
        q: [q.w as f32, q.i as f32, q.j as f32, q.k as f32],
        thrust: normalised_thrust(thrust_n, full_n),
        ..Default::default()
    }
}

/// The three body-rate bits of SET_ATTITUDE_TARGET's type mask.
const BODY_RATES_IGNORED: AttitudeTargetTypemask =
    AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
        .union(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE)
        .union(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE);

/// Largest body rate a setpoint may ask for, rad/s (about 570 °/s, PX4's MC_*RATE_MAX is
/// 220–720 °/s): a larger one is refused as corrupt, not flown.
pub const MAX_RATE_SETPOINT_RADPS: f64 = 10.0;

/// SET_ATTITUDE_TARGET: body rates (FRD, rad/s) and thrust, the attitude ignored (`type_mask`),
/// so the autopilot's rate loop flies it (PX4's offboard body-rate control).
pub fn rate_target(
    time_boot_ms: u32,
    target: (u8, u8),
    body_rate_radps: [f64; 3],
    thrust_n: f64,
    full_n: f64,
) -> SET_ATTITUDE_TARGET_DATA {
    // The update fills MAVLink 2's extension fields (thrust_body), should another crate turn
    // the `mav2-message-extensions` feature on.
    #[allow(clippy::needless_update)]
    SET_ATTITUDE_TARGET_DATA {
        time_boot_ms,
        target_system: target.0,
        target_component: target.1,
        type_mask: AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE,
        // Ignored by the mask; a unit quaternion all the same, for a reader that looks.
        q: [1.0, 0.0, 0.0, 0.0],
        body_roll_rate: body_rate_radps[0] as f32,
        body_pitch_rate: body_rate_radps[1] as f32,
        body_yaw_rate: body_rate_radps[2] as f32,
        thrust: normalised_thrust(thrust_n, full_n),
        ..Default::default()
    }
}

/// What a SET_ATTITUDE_TARGET asks an autopilot to fly.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Target {
    /// Z-Y-X Euler angles, rad, and thrust, N: its attitude loop flies them.
    Attitude { euler_rad: [f64; 3], thrust_n: f64 },
    /// Body rates (FRD), rad/s, and thrust, N: its rate loop flies them.
    BodyRate {
        body_rate_radps: [f64; 3],
        thrust_n: f64,
    },
}

/// What an autopilot takes from a SET_ATTITUDE_TARGET (`None`: refused). The attitude when the
/// type mask gives it (a unit quaternion); otherwise the body rates when it gives all three
/// (finite, within [`MAX_RATE_SETPOINT_RADPS`]); the thrust within 0..1 either way. A mask
/// that gives neither, only some rates, ignores the throttle or sets the thrust as a body
/// vector (`thrust_body`, not read here) is refused: half a command is not flown.
pub fn target_of(m: &SET_ATTITUDE_TARGET_DATA, full_n: f64) -> Option<Target> {
    if m.type_mask.intersects(
        AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
            | AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET,
    ) {
        return None;
    }
    let thrust = m.thrust as f64;
    if !(0.0..=1.0).contains(&thrust) {
        return None;
    }
    let thrust_n = thrust * full_n;
    if !m
        .type_mask
        .contains(AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE)
    {
        let q = m.q.map(|v| v as f64);
        let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
        if !q.iter().all(|v| v.is_finite()) || !(0.99..1.01).contains(&norm) {
            return None;
        }
        let uq = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
        return Some(Target::Attitude {
            euler_rad: euler_from_quaternion(&uq).into(),
            thrust_n,
        });
    }
    if m.type_mask.intersects(BODY_RATES_IGNORED) {
        return None;
    }
    let rates = [m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate].map(|v| v as f64);
    if !rates
        .iter()
        .all(|v| v.is_finite() && v.abs() <= MAX_RATE_SETPOINT_RADPS)
    {
        return None;
    }
    Some(Target::BodyRate {
        body_rate_radps: rates,
        thrust_n,
    })
}

/// Euler angles and thrust in N of an attitude SET_ATTITUDE_TARGET (`None`: refused, or body
/// rates).
pub fn attitude_of_target(m: &SET_ATTITUDE_TARGET_DATA, full_n: f64) -> Option<([f64; 3], f64)> {
    match target_of(m, full_n)? {
        Target::Attitude {
            euler_rad,
            thrust_n,
        } => Some((euler_rad, thrust_n)),
        Target::BodyRate { .. } => None,
    }
}

/// Why an autopilot estimate was not published ([`EstimatePairing`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EstimateRefusal {
    /// No LOCAL_POSITION_NED yet (the two streams start apart): not a fault.
    NoPositionYet,
    /// The newest position is further than the input age from the attitude.
    PositionTooFar,
    /// The attitude is not newer than the last one published (reordered or repeated).
    NotNewer,
    /// A value not finite, a quaternion not unit, or the Euler singularity.
    Invalid,
}

/// The autopilot's two estimate streams paired into one state per attitude
/// (`use_autopilot_ekf`), every time on our clock, ns.
#[derive(Debug, Clone, Default)]
pub struct EstimatePairing {
    position: Option<(LOCAL_POSITION_NED_DATA, u64)>,
    /// The newest attitude's own stamp (`time_boot_ms`): order is judged on the autopilot's
    /// clock, since two arrivals in one drain can map to the same time on ours.
    last_attitude_ms: Option<u32>,
}

impl EstimatePairing {
    /// The newest LOCAL_POSITION_NED, taken at `t_ns`.
    pub fn position(&mut self, m: LOCAL_POSITION_NED_DATA, t_ns: u64) {
        self.position = Some((m, t_ns));
    }

    /// The state of an ATTITUDE_QUATERNION taken at `t_ns`, with the newest position brought
    /// to its time (at most `max_gap_ns` away), and the specific force given.
    pub fn attitude(
        &mut self,
        m: &ATTITUDE_QUATERNION_DATA,
        t_ns: u64,
        max_gap_ns: u64,
        specific_force_mps2: [f64; 3],
    ) -> Result<VehicleState, EstimateRefusal> {
        // Not newer by its own stamp, unless it went back by more than a second (the
        // autopilot rebooted: its clock started over).
        if self
            .last_attitude_ms
            .is_some_and(|last| m.time_boot_ms <= last && last - m.time_boot_ms < 1000)
        {
            return Err(EstimateRefusal::NotNewer);
        }
        let Some((position, t_position)) = self.position.clone() else {
            return Err(EstimateRefusal::NoPositionYet);
        };
        if t_ns.abs_diff(t_position) > max_gap_ns {
            return Err(EstimateRefusal::PositionTooFar);
        }
        let age_s = (t_ns as i128 - t_position as i128) as f64 * 1e-9;
        let state = estimate_state(m, &position, age_s, specific_force_mps2)
            .ok_or(EstimateRefusal::Invalid)?;
        self.last_attitude_ms = Some(m.time_boot_ms);
        Ok(state)
    }
}

/// The autopilot's own estimate as the ensemble's [`VehicleState`] (`use_autopilot_ekf`):
/// attitude and body rates from ATTITUDE_QUATERNION, position and velocity from
/// LOCAL_POSITION_NED (both local NED, body FRD, as the ensemble's), the specific force from
/// the newest IMU sample. An autopilot streams the two at their own rates and times, so the
/// position is brought to the attitude's time with its velocity: `position_age_s` is how much
/// older the position is (the state is then of the attitude's time). `None` when a value is
/// not finite, the quaternion is far from unit, or the attitude is at the Euler singularity
/// (pitch ±90°). The header is left to the publisher; `position_std_m` is NaN: neither message
/// carries a covariance.
pub fn estimate_state(
    attitude: &ATTITUDE_QUATERNION_DATA,
    position: &LOCAL_POSITION_NED_DATA,
    position_age_s: f64,
    specific_force_mps2: [f64; 3],
) -> Option<VehicleState> {
    let q = [attitude.q1, attitude.q2, attitude.q3, attitude.q4].map(|v| v as f64);
    let norm = q.iter().map(|v| v * v).sum::<f64>().sqrt();
    // An autopilot sends unit quaternions (f32): one far from unit is corrupt, not to be
    // normalised into something that looks right.
    if !q.iter().all(|v| v.is_finite()) || !(0.99..1.01).contains(&norm) {
        return None;
    }
    let uq = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
    let body_rate = Vector3::new(
        attitude.rollspeed as f64,
        attitude.pitchspeed as f64,
        attitude.yawspeed as f64,
    );
    let euler = euler_from_quaternion(&uq);
    let euler_rate = euler_rate_from_body_rate(&euler, &body_rate).ok()?;
    let velocity = [position.vx, position.vy, position.vz].map(|v| v as f64);
    let p = [position.x, position.y, position.z].map(|v| v as f64);
    let state = VehicleState {
        position_m: [0, 1, 2].map(|i| p[i] + velocity[i] * position_age_s),
        velocity_mps: velocity,
        attitude_wxyz: wxyz_from_quaternion(&uq),
        body_rate_radps: body_rate.into(),
        euler_rad: euler.into(),
        euler_rate_radps: euler_rate.into(),
        position_std_m: [f64::NAN; 3],
        specific_force_mps2,
        ..Default::default()
    };
    state.check_content().is_ok().then_some(state)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_offset_is_the_quickest_delivery_and_never_puts_a_sample_after_its_arrival() {
        let mut c = ClockOffset::new(100);
        let base = 5_000_000_000_000u64; // ours − remote, 5000 s
        for k in 0..1000u64 {
            let remote = 1_000_000 + k * 2_000_000;
            // 40 µs delivery, plus jitter up to 300 µs.
            let delay = 40_000 + (k * 7919 % 300) * 1000;
            let local = remote + base + delay;
            let ours = c.observe(remote, local);
            assert!(ours <= local);
            if k > 10 {
                // Within the jitter of the true time of sampling.
                let truth = remote + base;
                assert!(
                    ours >= truth && ours - truth <= 40_000 + 300_000,
                    "{k}: {}",
                    ours - truth
                );
            }
        }
        let offset = c.offset_ns() - base as i128;
        assert!((40_000..=41_000).contains(&offset), "{offset}");
    }

    #[test]
    fn a_remote_reboot_starts_the_estimate_over() {
        let mut c = ClockOffset::new(10);
        // The autopilot has been up 100 s, we 10 s longer.
        for k in 0..50u64 {
            let remote = 100_000_000_000 + k * 1_000_000;
            c.observe(remote, remote + 10_000_000_000 + 50_000);
        }
        assert!(c.settled());
        // The autopilot rebooted: its clock starts at 0 again.
        let local = 110_000_000_000 + 60_000_000;
        let ours = c.observe(1_000, local + 50_000);
        assert_eq!(c.resets, 1);
        assert_eq!(ours, local + 50_000);
        assert!(!c.settled(), "a new estimate is not trusted at once");
    }

    #[test]
    fn a_burst_delivered_late_is_stamped_as_old_as_it_is() {
        let mut c = ClockOffset::new(500);
        let base = 7_000_000_000u64;
        let mut remote = 0;
        for k in 0..1000u64 {
            remote = 1_000_000 + k * 2_000_000;
            c.observe(remote, remote + base + 50_000);
        }
        // The link stalls for 1.5 s, then delivers its backlog (the samples of the first
        // 1.4 s of the stall) at once.
        let arrival = remote + base + 1_500_000_000;
        for k in 1..=700u64 {
            let r = remote + k * 2_000_000;
            let ours = c.observe(r, arrival);
            assert_eq!(ours, r + base + 50_000, "sample {k} must keep its age");
        }
        assert_eq!(c.resets, 0, "a delay is not a reboot");
    }

    #[test]
    fn attitude_targets_round_trip_within_f32_and_refuse_what_an_autopilot_would() {
        let full = 180.0;
        let euler = [0.1, -0.2, 0.7];
        let m = attitude_target(5, (1, 1), euler, 45.0, full);
        assert_eq!(m.thrust, 0.25);
        let (e, t) = attitude_of_target(&m, full).unwrap();
        for i in 0..3 {
            assert!((e[i] - euler[i]).abs() < 1e-6, "{e:?}");
        }
        assert!((t - 45.0).abs() < 1e-5);
        // Thrust clamps to 0..1 on the way out.
        assert_eq!(attitude_target(0, (1, 1), euler, 500.0, full).thrust, 1.0);
        assert_eq!(attitude_target(0, (1, 1), euler, -5.0, full).thrust, 0.0);
        let mut bad = m.clone();
        bad.q = [2.0, 0.0, 0.0, 0.0];
        assert!(attitude_of_target(&bad, full).is_none());
        let mut bad = m.clone();
        bad.q[0] = f32::NAN;
        assert!(attitude_of_target(&bad, full).is_none());
        let mut bad = m.clone();
        bad.thrust = 1.5;
        assert!(attitude_of_target(&bad, full).is_none());
        let mut ignored = m;
        ignored.type_mask |= AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE;
        assert!(attitude_of_target(&ignored, full).is_none());
    }

    #[test]
    fn rate_targets_round_trip_and_half_a_command_is_refused() {
        let full = 180.0;
        let m = rate_target(9, (1, 1), [0.3, -0.2, 0.1], 90.0, full);
        assert_eq!(
            target_of(&m, full),
            Some(Target::BodyRate {
                body_rate_radps: [0.3f32 as f64, -0.2f32 as f64, 0.1f32 as f64],
                thrust_n: 90.0
            })
        );
        assert!(attitude_of_target(&m, full).is_none());
        // One rate ignored: neither an attitude nor all three rates.
        let mut half = m.clone();
        half.type_mask |= AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE;
        assert!(target_of(&half, full).is_none());
        let mut fast = m.clone();
        fast.body_roll_rate = 50.0;
        assert!(target_of(&fast, full).is_none());
        let mut nan = m.clone();
        nan.body_yaw_rate = f32::NAN;
        assert!(target_of(&nan, full).is_none());
        let mut over = m.clone();
        over.thrust = 1.2;
        assert!(target_of(&over, full).is_none());
        // Throttle ignored, or the thrust as a body vector: half a command.
        for bit in [
            AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE,
            AttitudeTargetTypemask::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET,
        ] {
            let mut half = m.clone();
            half.type_mask |= bit;
            assert!(target_of(&half, full).is_none(), "{bit:?}");
        }
        // An attitude target is still an attitude.
        let a = attitude_target(1, (1, 1), [0.1, 0.0, 0.0], 45.0, full);
        assert!(matches!(target_of(&a, full), Some(Target::Attitude { .. })));
    }

    #[test]
    fn the_autopilots_estimate_is_a_vehicle_state_in_the_ensembles_frames() {
        let uq = UnitQuaternion::from_euler_angles(0.1, -0.05, 0.4);
        #[allow(clippy::needless_update)]
        let att = ATTITUDE_QUATERNION_DATA {
            time_boot_ms: 10,
            q1: uq.w as f32,
            q2: uq.i as f32,
            q3: uq.j as f32,
            q4: uq.k as f32,
            rollspeed: 0.2,
            pitchspeed: -0.1,
            yawspeed: 0.05,
            ..Default::default()
        };
        let pos = LOCAL_POSITION_NED_DATA {
            time_boot_ms: 10,
            x: 1.0,
            y: -2.0,
            z: -1.5,
            vx: 0.1,
            vy: 0.2,
            vz: -0.3,
        };
        let s = estimate_state(&att, &pos, 0.0, [0.0, 0.0, -9.81]).unwrap();
        assert_eq!(s.position_m, [1.0, -2.0, -1.5]);
        // A position 20 ms older than the attitude is moved on by its velocity.
        let later = estimate_state(&att, &pos, 0.02, [0.0; 3]).unwrap();
        for i in 0..3 {
            let want = s.position_m[i] + s.velocity_mps[i] * 0.02;
            assert!((later.position_m[i] - want).abs() < 1e-12, "{i}");
        }
        assert_eq!(
            s.velocity_mps,
            [0.1f32 as f64, 0.2f32 as f64, -0.3f32 as f64]
        );
        assert!((s.euler_rad[0] - 0.1).abs() < 1e-6 && (s.euler_rad[2] - 0.4).abs() < 1e-6);
        let back = euler_rate_from_body_rate(
            &Vector3::from(s.euler_rad),
            &Vector3::from(s.body_rate_radps),
        )
        .unwrap();
        assert!((back - Vector3::from(s.euler_rate_radps)).norm() < 1e-12);
        assert!(s.position_std_m.iter().all(|v| v.is_nan()));
        let mut bad = att.clone();
        bad.q1 = f32::NAN;
        assert!(estimate_state(&bad, &pos, 0.0, [0.0; 3]).is_none());
        let mut far = pos;
        far.x = 1e9;
        assert!(estimate_state(&att, &far, 0.0, [0.0; 3]).is_none());
    }

    #[test]
    fn the_pairing_brings_the_position_to_the_attitudes_time_and_refuses_what_it_cannot_trust() {
        // An attitude stamped `ms` on the autopilot's clock (here the same as ours).
        #[allow(clippy::needless_update)]
        let att = |ms: u32| ATTITUDE_QUATERNION_DATA {
            time_boot_ms: ms,
            q1: 1.0,
            ..Default::default()
        };
        let pos = LOCAL_POSITION_NED_DATA {
            x: 1.0,
            vx: 2.0,
            ..Default::default()
        };
        let ms = 1_000_000u64;
        let mut p = EstimatePairing::default();
        let f = [0.0, 0.0, -9.81];
        assert_eq!(
            p.attitude(&att(10), 10 * ms, 50 * ms, f).unwrap_err(),
            EstimateRefusal::NoPositionYet
        );
        p.position(pos.clone(), 10 * ms);
        // 20 ms after the position: moved on by 2 m/s × 20 ms.
        let s = p.attitude(&att(30), 30 * ms, 50 * ms, f).unwrap();
        assert!((s.position_m[0] - 1.04).abs() < 1e-9, "{:?}", s.position_m);
        // A position newer than the attitude is brought back.
        p.position(pos.clone(), 45 * ms);
        let s = p.attitude(&att(40), 40 * ms, 50 * ms, f).unwrap();
        assert!((s.position_m[0] - (1.0 - 2.0 * 0.005)).abs() < 1e-6);
        // Reordered or repeated attitudes are not published again, judged on their own
        // stamps (two arrivals can map to the same time on ours).
        assert_eq!(
            p.attitude(&att(40), 41 * ms, 50 * ms, f).unwrap_err(),
            EstimateRefusal::NotNewer
        );
        assert_eq!(
            p.attitude(&att(35), 42 * ms, 50 * ms, f).unwrap_err(),
            EstimateRefusal::NotNewer
        );
        // A position further than the gap is not used.
        assert_eq!(
            p.attitude(&att(100), 100 * ms, 50 * ms, f).unwrap_err(),
            EstimateRefusal::PositionTooFar
        );
        // A quaternion far from unit is corrupt: refused, not normalised.
        let mut bad = att(60);
        bad.q1 = 0.9;
        assert_eq!(
            p.attitude(&bad, 60 * ms, 50 * ms, f).unwrap_err(),
            EstimateRefusal::Invalid
        );
        // An autopilot that rebooted (its stamps back by more than a second) is heard again.
        p.position(pos.clone(), 2000 * ms);
        assert!(p.attitude(&att(2000), 2000 * ms, 50 * ms, f).is_ok());
        p.position(pos, 2010 * ms);
        assert!(p.attitude(&att(5), 2010 * ms, 50 * ms, f).is_ok());
    }

    #[test]
    fn odometry_carries_the_pose_in_ned_and_refuses_other_frames_and_non_finite_values() {
        let q = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let wxyz = [q.w, q.i, q.j, q.k];
        let m = odometry(7, [1.0, 2.0, -1.5], wxyz, [0.0; 3], [0.0; 3]);
        let (p, back) = odometry_pose(&m).unwrap();
        assert_eq!(p, [1.0, 2.0, -1.5]);
        for i in 0..4 {
            assert!((back[i] - wxyz[i]).abs() < 1e-6);
        }
        let mut other = m.clone();
        other.frame_id = MavFrame::MAV_FRAME_LOCAL_FRD;
        assert!(odometry_pose(&other).is_none());
        let mut nan = m;
        nan.x = f32::NAN;
        assert!(odometry_pose(&nan).is_none());
    }

    #[test]
    fn highres_imu_must_carry_every_inertial_axis() {
        let mut m = highres_imu(1, [0.0, 0.0, -9.81], [0.0; 3]);
        assert!(highres_imu_has_inertial(&m));
        m.fields_updated = HighresImuUpdatedFlags::HIGHRES_IMU_UPDATED_XACC;
        assert!(!highres_imu_has_inertial(&m));
    }

    #[test]
    fn a_restarted_bridge_does_not_take_over_an_autopilot_already_flying_offboard() {
        // First heard armed in OFFBOARD: withheld, through any number of such heartbeats.
        let mut g = ControlGate::new(false);
        g.heartbeat(true, true);
        g.heartbeat(true, true);
        assert!(!g.open());
        // The pilot (or the autopilot's fail-safe) takes it out of offboard: open; setpoints
        // stream, and fly once the pilot switches back.
        g.heartbeat(true, false);
        assert!(g.open());
        g.heartbeat(true, true);
        assert!(g.open());
        // On the ground (disarmed) at first: open at once.
        let mut g = ControlGate::new(false);
        g.heartbeat(false, true);
        assert!(g.open());
        // A file may say so for a test rig.
        assert!(ControlGate::new(true).open());
        assert!(offboard_in_control(
            MavAutopilot::MAV_AUTOPILOT_PX4,
            px4::custom_mode(px4::MAIN_MODE_OFFBOARD)
        ));
        assert!(!offboard_in_control(
            MavAutopilot::MAV_AUTOPILOT_PX4,
            px4::custom_mode(px4::MAIN_MODE_MANUAL)
        ));
        assert!(offboard_in_control(
            MavAutopilot::MAV_AUTOPILOT_ARDUPILOTMEGA,
            20
        ));
        assert!(!offboard_in_control(MavAutopilot::MAV_AUTOPILOT_GENERIC, 0));
    }

    #[test]
    fn px4_modes_sit_in_bits_16_to_23() {
        assert_eq!(px4::custom_mode(px4::MAIN_MODE_OFFBOARD), 393_216);
        assert_eq!(px4::main_mode(393_216), px4::MAIN_MODE_OFFBOARD);
    }
}
