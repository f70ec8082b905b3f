//! mavlink-sim: plant-sim seen over MAVLink as a PX4-like autopilot would be (`[mavlink_sim]`).
//! It streams HIGHRES_IMU (the IMU samples), ODOMETRY (the motion-capture poses, with their
//! latency: stamped when taken), ATTITUDE_QUATERNION and LOCAL_POSITION_NED (for a ground
//! station, or the ensemble's state with `mavlink.use_autopilot_ekf`), HEARTBEAT and SYS_STATUS
//! to every peer that talks to it, and flies SET_ATTITUDE_TARGET when armed in OFFBOARD: an
//! attitude with its attitude loop, body rates with its rate loop. It arms, disarms and
//! changes mode only on a COMMAND_LONG (or starts armed when the file says so, standing in for
//! the pilot). Its attitude loop is the ensemble's own law (the paper's, with its gains) on the
//! plant's true state at [`AUTOPILOT_RATE_HZ`], its rate loop ω̇_d = k_d∘(ω_d − ω) with the
//! same gains' k_d: an ideal autopilot, so that a test through it measures the bridge, not an
//! autopilot.

use aerograsp_config::{Ensemble, MavlinkSimConfig, SimMode};
use aerograsp_control::{
    attitude_law, euler_from_quaternion, euler_rate_from_body_rate, feedback_linearisation,
    rate_loop, rate_torque, wxyz_from_quaternion, AttitudeGains,
};
use aerograsp_mavlink::mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult, MavState, MavType,
    ATTITUDE_QUATERNION_DATA, COMMAND_ACK_DATA, HEARTBEAT_DATA, LOCAL_POSITION_NED_DATA,
    SYS_STATUS_DATA,
};
use aerograsp_mavlink::{
    highres_imu, odometry, px4, target_of, Frame, Link, Target, MAX_FRAMES_PER_DRAIN,
};
use aerograsp_models::arm::{mass_properties, JointVector, MassProperties};
use aerograsp_models::mixer::omega_from_omega_sq;
use aerograsp_models::{Mixer, VehicleParams};
use aerograsp_samples::ROTORS;
use anyhow::{anyhow, Result};
use nalgebra::{Vector3, Vector4};

use aerograsp_models::PoseReading;

use crate::physics::{Plant, Truth};

/// MAV_CMD_COMPONENT_ARM_DISARM's param2 that forces a disarm in the air (PX4's value).
pub const FORCE_DISARM: f32 = 21196.0;

/// The emulated autopilot's attitude loop rate.
pub const AUTOPILOT_RATE_HZ: f64 = 500.0;
/// The emulated autopilot was powered up this long before plant-sim: its own clock (time since
/// its boot, as PX4's) is not the host's, so the bridge's clock offset has real work to do and
/// a sign or unit error in it shows.
const BOOTED_BEFORE_NS: u64 = 12_345_000_000;

#[derive(Debug, Default, Clone, Copy)]
struct Counts {
    setpoints_in: u64,
    /// Of which body rates.
    rate_setpoints_in: u64,
    /// SET_ATTITUDE_TARGETs refused (attitude ignored, not a unit quaternion, thrust outside
    /// 0..1) or for another system: never flown.
    setpoints_refused: u64,
    /// Setpoints received while disarmed or not in OFFBOARD: not flown.
    setpoints_ignored: u64,
    commands_in: u64,
    commands_refused: u64,
    imu_out: u64,
    odometry_out: u64,
    heartbeats_in: u64,
}

pub struct MavlinkFace {
    cfg: MavlinkSimConfig,
    link: Link,
    armed: bool,
    mode: SimMode,
    gains: AttitudeGains,
    mixer: Mixer,
    params: VehicleParams,
    thrust_full_n: f64,
    /// Newest accepted setpoint.
    setpoint: Option<Target>,
    /// Whether a setpoint arrived since the last tick (the fail-safe's "command").
    fresh: bool,
    attitude_period_ns: u64,
    next_attitude_ns: u64,
    heartbeat_period_ns: u64,
    next_heartbeat_ns: u64,
    gcs_period_ns: u64,
    next_gcs_ns: u64,
    mp: MassProperties,
    last_q: JointVector,
    counts: Counts,
    /// IMU sample → setpoint flown here, µs, per setpoint (the first [`LATENCY_SAMPLES`]).
    latency_us: Vec<u32>,
    /// CLOCK_MONOTONIC of this autopilot's boot: its stamps are time since then.
    boot_ns: u64,
    warned_failure: bool,
}

/// Setpoint latencies kept (preallocated: 10 min at 100 Hz).
const LATENCY_SAMPLES: usize = 60_000;

impl MavlinkFace {
    pub fn new(ens: &Ensemble) -> Result<Option<Self>> {
        let Some(cfg) = ens.mavlink_sim.clone() else {
            return Ok(None);
        };
        let link = Link::from_url(&cfg.url, cfg.system_id, cfg.component_id)
            .map_err(|e| anyhow!("mavlink_sim.url: {e}"))?;
        let g = ens.gains().rotation;
        let params = ens.vehicle.clone();
        let posture = JointVector::from(ens.scenario.arm_posture_rad);
        let thrust_full_n = if cfg.thrust_full_n > 0.0 {
            cfg.thrust_full_n
        } else {
            ROTORS as f64 * params.max_rotor_thrust_n()
        };
        tracing::info!(
            "mavlink-sim: listening on {} as system {} component {} ({}, {:?})",
            cfg.url,
            cfg.system_id,
            cfg.component_id,
            if cfg.start_armed { "armed" } else { "disarmed" },
            cfg.start_mode
        );
        let cfg_estimate_rate_hz = cfg.estimate_rate_hz;
        Ok(Some(Self {
            armed: cfg.start_armed,
            mode: cfg.start_mode,
            heartbeat_period_ns: (1e9 / cfg.heartbeat_rate_hz) as u64,
            cfg,
            link,
            gains: AttitudeGains {
                k_p: Vector3::from(g.k_p),
                k_d: Vector3::from(g.k_d),
            },
            mixer: Mixer::new(&params).map_err(|e| anyhow!("vehicle parameters: {e}"))?,
            mp: mass_properties(&posture, &params),
            last_q: posture,
            params,
            thrust_full_n,
            setpoint: None,
            fresh: false,
            attitude_period_ns: (1e9 / AUTOPILOT_RATE_HZ) as u64,
            next_attitude_ns: 0,
            next_heartbeat_ns: 0,
            gcs_period_ns: (1e9 / cfg_estimate_rate_hz) as u64,
            next_gcs_ns: 0,
            counts: Counts::default(),
            latency_us: Vec::with_capacity(LATENCY_SAMPLES),
            // On a whole ms of ours, so that time_boot_ms (whole ms) of a sample taken on the
            // ms grid is exact.
            boot_ns: (aerograsp_runtime::monotonic_ns() / 1_000_000 * 1_000_000)
                .saturating_sub(BOOTED_BEFORE_NS),
            warned_failure: false,
        }))
    }

    /// Setpoints refused, for the process's rejected-sample count.
    pub fn refused(&self) -> u64 {
        self.counts.setpoints_refused + self.counts.commands_refused
    }

    fn flying(&self) -> bool {
        self.armed && self.mode == SimMode::Offboard
    }

    pub fn armed(&self) -> bool {
        self.armed
    }

    /// As PX4 does after a landing: the fail-safe landed the vehicle, it disarms.
    pub fn disarm(&mut self) {
        self.armed = false;
        self.setpoint = None;
    }

    /// Our time as this autopilot's (µs since its boot).
    fn autopilot_us(&self, t_ns: u64) -> u64 {
        t_ns.saturating_sub(self.boot_ns) / 1000
    }

    /// Read what the peers sent; true if a setpoint that flies arrived (the fail-safe's
    /// command). `on_ground`: whether a disarm is allowed without being forced.
    pub fn receive(&mut self, now_ns: u64, on_ground: bool) -> bool {
        self.fresh = false;
        // A hung-up line: said once; the setpoints stop, and the actuator fail-safe lands.
        if let (Some(why), false) = (self.link.failure(), self.warned_failure) {
            self.warned_failure = true;
            tracing::error!("mavlink-sim: {}: {why}", self.cfg.url);
        }
        for _ in 0..MAX_FRAMES_PER_DRAIN {
            let Some(Frame { message, from, .. }) = self.link.recv() else {
                break;
            };
            // An autopilot answers whoever speaks to it (a companion computer, ground stations).
            self.link.admit(from, now_ns);
            match message {
                MavMessage::SET_ATTITUDE_TARGET(m) => {
                    if !self.addressed(m.target_system) {
                        self.counts.setpoints_refused += 1;
                        continue;
                    }
                    match target_of(&m, self.thrust_full_n) {
                        Some(target) => {
                            self.counts.setpoints_in += 1;
                            if matches!(target, Target::BodyRate { .. }) {
                                self.counts.rate_setpoints_in += 1;
                            }
                            // The bridge stamps the setpoint with its IMU sample's time, ms
                            // on this autopilot's clock.
                            let sampled = m.time_boot_ms as u64 * 1_000_000 + self.boot_ns;
                            if m.time_boot_ms > 0
                                && sampled <= now_ns
                                && self.latency_us.len() < LATENCY_SAMPLES
                            {
                                self.latency_us.push(((now_ns - sampled) / 1000) as u32);
                            }
                            if self.flying() {
                                self.setpoint = Some(target);
                                self.fresh = true;
                            } else {
                                self.counts.setpoints_ignored += 1;
                            }
                        }
                        None => self.counts.setpoints_refused += 1,
                    }
                }
                MavMessage::COMMAND_LONG(c) => {
                    if !self.addressed(c.target_system) {
                        continue;
                    }
                    self.counts.commands_in += 1;
                    let result = self.command(c.command, c.param1, c.param2, on_ground);
                    if result != MavResult::MAV_RESULT_ACCEPTED {
                        self.counts.commands_refused += 1;
                    }
                    // The update fills MAVLink 2's extension fields, should a crate turn the
                    // `mav2-message-extensions` feature on.
                    #[allow(clippy::needless_update)]
                    let ack = COMMAND_ACK_DATA {
                        command: c.command,
                        result,
                        ..Default::default()
                    };
                    self.link.send(&MavMessage::COMMAND_ACK(ack), now_ns);
                }
                MavMessage::HEARTBEAT(_) => self.counts.heartbeats_in += 1,
                _ => {}
            }
        }
        self.fresh
    }

    fn addressed(&self, target_system: u8) -> bool {
        target_system == self.cfg.system_id || target_system == 0
    }

    /// Arm/disarm and PX4's DO_SET_MODE (MANUAL, OFFBOARD); anything else is unsupported. A
    /// disarm in the air is refused unless forced (param2 = 21196, as PX4 asks): it stops the
    /// rotors.
    fn command(&mut self, cmd: MavCmd, param1: f32, param2: f32, on_ground: bool) -> MavResult {
        match cmd {
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM => {
                let arm = param1 >= 0.5;
                if !arm && self.armed && !on_ground && param2 != FORCE_DISARM {
                    return MavResult::MAV_RESULT_DENIED;
                }
                self.armed = arm;
                if !self.armed {
                    self.setpoint = None;
                }
                MavResult::MAV_RESULT_ACCEPTED
            }
            MavCmd::MAV_CMD_DO_SET_MODE => {
                let custom =
                    (param1 as u32) & MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as u32;
                match (custom != 0, param2 as u32) {
                    (true, px4::MAIN_MODE_OFFBOARD) => {
                        self.mode = SimMode::Offboard;
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    (true, px4::MAIN_MODE_MANUAL) => {
                        self.mode = SimMode::Manual;
                        self.setpoint = None;
                        MavResult::MAV_RESULT_ACCEPTED
                    }
                    _ => MavResult::MAV_RESULT_UNSUPPORTED,
                }
            }
            _ => MavResult::MAV_RESULT_UNSUPPORTED,
        }
    }

    /// The autopilot's attitude loop, when due: flies the newest setpoint while armed in
    /// OFFBOARD; disarmed, the rotors stop. The fail-safe (plant-sim's actuator guard) acts on
    /// the setpoints' gaps after this.
    pub fn fly(&mut self, plant: &mut Plant, grid_ns: u64, t: u64, landed: bool) {
        if grid_ns < self.next_attitude_ns {
            return;
        }
        self.next_attitude_ns = (grid_ns / self.attitude_period_ns + 1) * self.attitude_period_ns;
        if !self.armed {
            plant.set_rotor_command(&[0.0; ROTORS], t);
            return;
        }
        if landed {
            return;
        }
        let Some(target) = self.setpoint.filter(|_| self.flying()) else {
            return;
        };
        let thrust_n = match target {
            Target::Attitude { thrust_n, .. } | Target::BodyRate { thrust_n, .. } => thrust_n,
        };
        let q = JointVector::from(plant.joint_angles());
        if (q - self.last_q).amax() > 1e-3 {
            self.mp = mass_properties(&q, &self.params);
            self.last_q = q;
        }
        let truth = plant.truth();
        let rotors = if thrust_n <= 0.0 {
            [self.params.rotor_speed_min_radps; ROTORS]
        } else {
            let torque = match target {
                Target::Attitude { euler_rad, .. } => {
                    let euler = euler_from_quaternion(&truth.attitude);
                    let Ok(euler_rate) = euler_rate_from_body_rate(&euler, &truth.body_rate) else {
                        return;
                    };
                    let nu2 = attitude_law(
                        &euler,
                        &euler_rate,
                        &Vector3::from(euler_rad),
                        &Vector3::zeros(),
                        &Vector3::zeros(),
                        &self.gains,
                    );
                    feedback_linearisation(
                        &nu2,
                        &euler,
                        &euler_rate,
                        &truth.body_rate,
                        &self.mp.inertia_about_c_kgm2,
                        &truth.r_oc,
                        thrust_n,
                    )
                }
                Target::BodyRate {
                    body_rate_radps, ..
                } => {
                    let omega_dot = rate_loop(
                        &truth.body_rate,
                        &Vector3::from(body_rate_radps),
                        &self.gains.k_d,
                    );
                    rate_torque(
                        &omega_dot,
                        &truth.body_rate,
                        &self.mp.inertia_about_c_kgm2,
                        &truth.r_oc,
                        thrust_n,
                    )
                }
            };
            let alloc = self
                .mixer
                .allocate(&Vector4::new(thrust_n, torque.x, torque.y, torque.z));
            omega_from_omega_sq(&alloc.omega_sq)
        };
        plant.set_rotor_command(&rotors, t);
    }

    /// HIGHRES_IMU of an IMU sample taken at `grid_ns`.
    pub fn send_imu(&mut self, grid_ns: u64, specific_force: [f64; 3], body_rate: [f64; 3]) {
        let m = highres_imu(self.autopilot_us(grid_ns), specific_force, body_rate);
        self.link.send(&MavMessage::HIGHRES_IMU(m), grid_ns);
        self.counts.imu_out += 1;
    }

    /// ODOMETRY of a motion-capture pose, stamped when it was taken.
    pub fn send_pose(&mut self, now_ns: u64, p: &PoseReading) {
        let nan3 = [f64::NAN; 3];
        let m = odometry(
            self.autopilot_us(p.t_sample_ns),
            p.position_m.into(),
            wxyz_from_quaternion(&p.attitude),
            nan3,
            nan3,
        );
        self.link.send(&MavMessage::ODOMETRY(m), now_ns);
        self.counts.odometry_out += 1;
    }

    /// HEARTBEAT, SYS_STATUS and the ground station's streams, when due.
    pub fn send_status(&mut self, grid_ns: u64, truth: &Truth) {
        if grid_ns >= self.next_heartbeat_ns {
            self.next_heartbeat_ns = grid_ns + self.heartbeat_period_ns;
            let mut base_mode = MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED;
            if self.armed {
                base_mode |= MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED;
            }
            let main = match self.mode {
                SimMode::Manual => px4::MAIN_MODE_MANUAL,
                SimMode::Offboard => px4::MAIN_MODE_OFFBOARD,
            };
            let hb = HEARTBEAT_DATA {
                custom_mode: px4::custom_mode(main),
                mavtype: MavType::MAV_TYPE_HEXAROTOR,
                autopilot: MavAutopilot::MAV_AUTOPILOT_PX4,
                base_mode,
                system_status: if self.armed {
                    MavState::MAV_STATE_ACTIVE
                } else {
                    MavState::MAV_STATE_STANDBY
                },
                mavlink_version: 3,
            };
            self.link.send(&MavMessage::HEARTBEAT(hb), grid_ns);
            let status = SYS_STATUS_DATA {
                voltage_battery: 16_800,
                current_battery: -1,
                battery_remaining: -1,
                ..Default::default()
            };
            self.link.send(&MavMessage::SYS_STATUS(status), grid_ns);
        }
        if grid_ns >= self.next_gcs_ns {
            self.next_gcs_ns = (grid_ns / self.gcs_period_ns + 1) * self.gcs_period_ns;
            let boot_ms = (self.autopilot_us(grid_ns) / 1000) as u32;
            let q = truth.attitude;
            let rate = truth.body_rate;
            // The position first: a bridge that takes the two as one state
            // (`use_autopilot_ekf`) then has both of this tick when the attitude arrives.
            let (p, v) = (truth.position_o, truth.velocity_o);
            let pos = LOCAL_POSITION_NED_DATA {
                time_boot_ms: boot_ms,
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                vx: v.x as f32,
                vy: v.y as f32,
                vz: v.z as f32,
            };
            self.link
                .send(&MavMessage::LOCAL_POSITION_NED(pos), grid_ns);
            #[allow(clippy::needless_update)] // extension fields, as above
            let att = ATTITUDE_QUATERNION_DATA {
                time_boot_ms: boot_ms,
                q1: q.w as f32,
                q2: q.i as f32,
                q3: q.j as f32,
                q4: q.k as f32,
                rollspeed: rate.x as f32,
                pitchspeed: rate.y as f32,
                yawspeed: rate.z as f32,
                ..Default::default()
            };
            self.link
                .send(&MavMessage::ATTITUDE_QUATERNION(att), grid_ns);
        }
    }

    /// IMU sample → setpoint flown, µs: {p50, p90, p99, max, count}.
    fn latency_report(&self) -> serde_json::Value {
        let mut v = self.latency_us.clone();
        if v.is_empty() {
            return serde_json::Value::Null;
        }
        v.sort_unstable();
        let q = |p: f64| v[((v.len() - 1) as f64 * p).round() as usize];
        serde_json::json!({
            "p50": q(0.5), "p90": q(0.9), "p99": q(0.99), "max": v[v.len() - 1], "count": v.len(),
        })
    }

    /// Its part of the evaluation.
    pub fn report(&self) -> serde_json::Value {
        let c = &self.counts;
        let l = &self.link.counters;
        serde_json::json!({
            "url": self.cfg.url,
            "armed_at_end": self.armed,
            "mode_at_end": match self.mode { SimMode::Manual => "manual", SimMode::Offboard => "offboard" },
            "setpoints_in": c.setpoints_in,
            "rate_setpoints_in": c.rate_setpoints_in,
            "setpoints_refused": c.setpoints_refused,
            "setpoints_ignored": c.setpoints_ignored,
            "commands_in": c.commands_in,
            "commands_refused": c.commands_refused,
            "imu_out": c.imu_out,
            "odometry_out": c.odometry_out,
            "heartbeats_in": c.heartbeats_in,
            "imu_to_setpoint_us": self.latency_report(),
            "frames": {
                "received": l.received,
                "malformed": l.malformed,
                "sent": l.sent,
                "send_errors": l.send_errors,
                "unknown": l.unknown,
                "line_backlog": l.line_backlog,
                "failure": self.link.failure(),
            },
        })
    }
}
