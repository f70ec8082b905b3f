//! mavlink-bridge: stands where plant-sim's sensors stand, so no controller can tell an
//! autopilot from the simulator. From the autopilot (MAVLink 2 over UDP or a serial line,
//! `[mavlink] url`):
//! HIGHRES_IMU → `imu`, ODOMETRY (local NED) → `mocap_pose`, each restamped on the ensemble's
//! clock ([`ClockOffset`] on the IMU's stamps); HEARTBEAT → the link watchdog. To the autopilot:
//! the position loop's `attitude_setpoint` as SET_ATTITUDE_TARGET (attitude + normalised
//! thrust; the autopilot's own attitude loop flies it, in PX4's OFFBOARD or ArduPilot's
//! GUIDED_NOGPS), and our HEARTBEAT at `heartbeat_rate_hz`.
//!
//! Two choices in `[mavlink]`: `setpoint = "body_rate"` sends body rates + thrust instead,
//! the outer attitude loop closed here on the newest `vehicle_state`
//! ([`rate_setpoint_from_attitude`]); `use_autopilot_ekf` publishes the autopilot's own
//! estimate (ATTITUDE_QUATERNION + LOCAL_POSITION_NED) as `vehicle_state`, in place of
//! state-estimator.
//!
//! It never arms, disarms or changes the autopilot's mode. When the autopilot's HEARTBEAT has
//! been missing for `link_timeout_s` the link is lost: reported, counted, and no setpoint is
//! sent until it is back, so the autopilot's own offboard-loss fail-safe takes over.
//! Setpoints also stop when the ensemble's own are stale or refused (the position loop died).

use aerograsp_bus::Publisher;
use aerograsp_config::{MavlinkConfig, SetpointKind};
use aerograsp_control::{
    cascade_attitude_gain, limit_body_rate, rate_setpoint_from_attitude, AttitudeGains,
};
use aerograsp_mavlink::mavlink::dialects::common::{
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA,
};
use aerograsp_mavlink::{
    attitude_target, highres_imu_has_inertial, odometry_pose, offboard_in_control, rate_target,
    ClockOffset, ControlGate, EstimatePairing, EstimateRefusal, Frame, Link, MAX_FRAMES_PER_DRAIN,
};
use aerograsp_runtime::{Cycle, Input, Service, ServiceArgs, ServiceContext};
use aerograsp_samples::*;
use anyhow::{anyhow, Result};
use nalgebra::Vector3;

pub fn run(args: ServiceArgs) -> Result<()> {
    let mut ctx = aerograsp_runtime::ServiceContext::start(args)?;
    let mut bridge = MavlinkBridge::start(&mut ctx)?;
    let result = ctx.run_loop(|ctx, cycle| bridge.step(ctx, cycle));
    bridge.write_report(&ctx)?;
    result
}

/// What the bridge saw and did, written to `RUN_DIR/mavlink.json` at the end.
#[derive(Debug, Default, Clone, Copy)]
struct Counts {
    imu_in: u64,
    odometry_in: u64,
    heartbeats_in: u64,
    /// Messages from systems or components other than the autopilot (a ground station):
    /// not acted on.
    other_sender: u64,
    /// Messages of the autopilot the bridge does not use.
    unused: u64,
    /// Samples refused before they reached the bus: missing axes, not finite, out of range,
    /// another frame, or (pose) before the clock offset was known.
    refused: u64,
    /// Datagrams that had queued before the first cycle: discarded, never published (their
    /// age could not be told from a clock offset).
    discarded_at_start: u64,
    /// IMU samples and poses received while the clock offset was warming up: not published.
    warm_up: u64,
    setpoints_out: u64,
    /// Setpoints not sent because the link was lost (or not yet heard).
    setpoints_withheld: u64,
    /// Setpoints not sent because the autopilot was first heard armed in offboard
    /// ([`ControlGate`]).
    setpoints_withheld_gate: u64,
    heartbeats_out: u64,
    link_losses: u64,
    sys_status_in: u64,
    /// The newest SYS_STATUS: battery voltage (mV) and load (per mille).
    battery_mv: Option<u16>,
    load_permille: Option<u16>,
    /// `use_autopilot_ekf`: the autopilot's estimate in, and published as vehicle_state.
    attitude_in: u64,
    local_position_in: u64,
    states_out: u64,
    /// Estimates not published: no LOCAL_POSITION_NED within `control.max_input_age_ms` of
    /// the attitude (also counted in `refused`).
    states_without_position: u64,
    /// Attitudes not newer than the last one published (reordered or repeated): dropped.
    states_not_newer: u64,
    /// `setpoint = "body_rate"`: no fresh vehicle_state to close the attitude loop on, so the
    /// attitude itself was sent (the autopilot's attitude loop holds it on its own estimate)
    /// rather than rates from an old attitude.
    setpoints_attitude_fallback: u64,
    /// `setpoint = "body_rate"`: rate setpoints scaled down to `max_body_rate_radps`.
    rates_limited: u64,
}

pub struct MavlinkBridge {
    cfg: MavlinkConfig,
    link: Link,
    imu: Publisher<ImuSample>,
    mocap: Publisher<MocapPose>,
    setpoint: Input<AttitudeSetpoint>,
    /// `use_autopilot_ekf`: the autopilot's estimate as the ensemble's vehicle_state.
    state_out: Option<Publisher<VehicleState>>,
    /// The newest LOCAL_POSITION_NED, paired with each attitude.
    pairing: EstimatePairing,
    /// The newest IMU sample's specific force and its time (the estimate's; NaN once older
    /// than the input age, or with no IMU stream at all).
    last_specific_force: [f64; 3],
    last_imu_ns: Option<u64>,
    /// `setpoint = "body_rate"`: the estimate the outer attitude loop is closed on, and its
    /// gain per axis.
    state_in: Option<Input<VehicleState>>,
    attitude_gain: Vector3<f64>,
    max_body_rate: Vector3<f64>,
    max_input_age_ns: u64,
    clock: ClockOffset,
    thrust_full_n: f64,
    heartbeat_period_ns: u64,
    next_heartbeat_ns: u64,
    link_timeout_ns: u64,
    last_autopilot_heartbeat_ns: Option<u64>,
    /// Longest gap between two autopilot HEARTBEATs seen, and whether it was warned about.
    longest_heartbeat_gap_ns: u64,
    warned_slow_heartbeat: bool,
    link_up: bool,
    gate: ControlGate,
    autopilot_armed: bool,
    autopilot_custom_mode: u32,
    /// The newest setpoint judged (its sequence), so each is judged and sent once.
    last_sent_sequence: u64,
    started: bool,
    counts: Counts,
}

impl Service for MavlinkBridge {
    fn start(ctx: &mut ServiceContext) -> Result<Self> {
        let ens = ctx.ensemble.clone();
        let cfg = ens
            .mavlink
            .clone()
            .ok_or_else(|| anyhow!("mavlink-bridge needs a [mavlink] section"))?;
        let link = Link::from_url(&cfg.url, cfg.system_id, cfg.component_id)
            .map_err(|e| anyhow!("mavlink.url: {e}"))?;
        let thrust_full_n = if cfg.thrust_full_n > 0.0 {
            cfg.thrust_full_n
        } else {
            ROTORS as f64 * ens.vehicle.max_rotor_thrust_n()
        };
        let max_age = ctx.max_input_age_ns();
        let imu_rate = ens.sensors.imu_rate_hz.max(1.0);
        tracing::info!(
            "mavlink-bridge: {} (system {} component {}) to autopilot {}/{}; local {}",
            cfg.url,
            cfg.system_id,
            cfg.component_id,
            cfg.target_system,
            cfg.target_component,
            link.local_addr().map(|a| a.to_string()).unwrap_or_default()
        );
        let cfg_take_control_at_once = cfg.take_control_at_once;
        let g = ens.gains().rotation;
        let from_gains = cascade_attitude_gain(&AttitudeGains {
            k_p: Vector3::from(g.k_p),
            k_d: Vector3::from(g.k_d),
        });
        let attitude_gain = Vector3::from_fn(|i, _| match cfg.attitude_gain_per_s[i] {
            k if k > 0.0 => k,
            _ => from_gains[i],
        });
        let body_rate = cfg.setpoint == SetpointKind::BodyRate;
        if body_rate {
            tracing::info!(
                "mavlink-bridge: body-rate setpoints, outer attitude gain {:.2}/{:.2}/{:.2} rad/s per rad",
                attitude_gain.x,
                attitude_gain.y,
                attitude_gain.z
            );
        }
        if cfg.use_autopilot_ekf {
            tracing::info!(
                "mavlink-bridge: the autopilot's estimate (ATTITUDE_QUATERNION + \
                 LOCAL_POSITION_NED) is the ensemble's vehicle_state"
            );
        }
        Ok(Self {
            state_out: if cfg.use_autopilot_ekf {
                Some(ctx.bus.publisher()?)
            } else {
                None
            },
            pairing: EstimatePairing::default(),
            last_specific_force: [f64::NAN; 3],
            last_imu_ns: None,
            max_body_rate: Vector3::from(cfg.max_body_rate_radps),
            state_in: if body_rate {
                Some(Input::new(ctx, max_age)?)
            } else {
                None
            },
            attitude_gain,
            max_input_age_ns: max_age,
            heartbeat_period_ns: (1e9 / cfg.heartbeat_rate_hz) as u64,
            link_timeout_ns: (cfg.link_timeout_s * 1e9) as u64,
            cfg,
            link,
            imu: ctx.bus.publisher()?,
            mocap: ctx.bus.publisher()?,
            setpoint: Input::new(ctx, max_age)?,
            // A block of about a second of IMU samples.
            clock: ClockOffset::new(imu_rate as u32),
            thrust_full_n,
            next_heartbeat_ns: 0,
            last_autopilot_heartbeat_ns: None,
            longest_heartbeat_gap_ns: 0,
            warned_slow_heartbeat: false,
            link_up: false,
            gate: ControlGate::new(cfg_take_control_at_once),
            autopilot_armed: false,
            autopilot_custom_mode: 0,
            last_sent_sequence: 0,
            started: false,
            counts: Counts::default(),
        })
    }

    fn step(&mut self, ctx: &mut ServiceContext, cycle: &Cycle) -> Result<()> {
        let now = cycle.now_ns;
        if !self.started {
            self.started = true;
            self.counts.discarded_at_start = self.link.discard_waiting();
        }
        self.receive(ctx, now)?;
        // A serial line that hung up (an adapter unplugged) never comes back on its own: the
        // process exits, and the supervisor's restart reopens it (restart = "on-failure").
        // Meanwhile no setpoint goes out and the autopilot's fail-safe holds.
        if let Some(why) = self.link.failure() {
            return Err(anyhow!("mavlink.url {}: {why}", self.cfg.url));
        }
        self.watch_link(now);
        self.send_setpoint(ctx, now)?;
        if now >= self.next_heartbeat_ns {
            self.next_heartbeat_ns = now + self.heartbeat_period_ns;
            self.send_heartbeat(now);
        }
        ctx.set_law_rejects(self.counts.refused);
        Ok(())
    }
}

impl MavlinkBridge {
    fn is_autopilot(&self, system: u32, component: u8) -> bool {
        system == self.cfg.target_system as u32 && component == self.cfg.target_component
    }

    fn receive(&mut self, ctx: &mut ServiceContext, now: u64) -> Result<()> {
        for _ in 0..MAX_FRAMES_PER_DRAIN {
            let Some(Frame {
                header: h,
                message,
                from,
            }) = self.link.recv()
            else {
                break;
            };
            if !self.is_autopilot(h.system_id, h.component_id) {
                // Never answered either: a udpin link sends only to the autopilot.
                self.counts.other_sender += 1;
                continue;
            }
            self.link.admit(from, now);
            match message {
                MavMessage::HEARTBEAT(hb) => {
                    self.counts.heartbeats_in += 1;
                    if let Some(last) = self.last_autopilot_heartbeat_ns {
                        self.check_heartbeat_period(now - last);
                    }
                    self.last_autopilot_heartbeat_ns = Some(now);
                    self.autopilot_armed = hb
                        .base_mode
                        .contains(MavModeFlag::MAV_MODE_FLAG_SAFETY_ARMED);
                    self.autopilot_custom_mode = hb.custom_mode;
                    let before = self.gate;
                    self.gate.heartbeat(
                        self.autopilot_armed,
                        offboard_in_control(hb.autopilot, hb.custom_mode),
                    );
                    // Transitions only, at most twice a run.
                    match (before, self.gate) {
                        (ControlGate::Unknown, ControlGate::WaitForModeChange) => tracing::warn!(
                            "mavlink-bridge: the autopilot is already armed in offboard: no \
                             setpoint until it has left offboard and been switched back \
                             (mavlink.take_control_at_once)"
                        ),
                        (ControlGate::WaitForModeChange, ControlGate::Open) => tracing::info!(
                            "mavlink-bridge: the autopilot left offboard: setpoints stream \
                             again, and fly once it is switched back to offboard"
                        ),
                        _ => {}
                    }
                }
                MavMessage::HIGHRES_IMU(m) => {
                    self.counts.imu_in += 1;
                    let s = ImuSample {
                        specific_force_mps2: [m.xacc as f64, m.yacc as f64, m.zacc as f64],
                        body_rate_radps: [m.xgyro as f64, m.ygyro as f64, m.zgyro as f64],
                        ..Default::default()
                    };
                    // Judged before its stamp moves the clock estimate.
                    let remote_ns = m.time_usec.checked_mul(1000);
                    let (Some(remote_ns), true, Ok(())) =
                        (remote_ns, highres_imu_has_inertial(&m), s.check_content())
                    else {
                        self.counts.refused += 1;
                        continue;
                    };
                    let stamped = self.clock.observe(remote_ns, now);
                    if !self.clock.settled() {
                        self.counts.warm_up += 1;
                        continue;
                    }
                    self.last_specific_force = s.specific_force_mps2;
                    self.last_imu_ns = Some(stamped);
                    self.imu.publish(s, stamped, ctx.now_ns())?;
                }
                MavMessage::LOCAL_POSITION_NED(m) if self.state_out.is_some() => {
                    self.counts.local_position_in += 1;
                    match self.clock.to_local(m.time_boot_ms as u64 * 1_000_000, now) {
                        Some(t) => self.pairing.position(m, t),
                        None => self.counts.warm_up += 1,
                    }
                }
                MavMessage::ATTITUDE_QUATERNION(m) if self.state_out.is_some() => {
                    self.counts.attitude_in += 1;
                    // Its stamp feeds the clock estimate too, so an autopilot that streams no
                    // HIGHRES_IMU (ArduPilot) still gets one. Whole ms, truncated: a stamp
                    // only ever looks older, so the quickest-delivery estimate is not pulled
                    // below the IMU's when both stream.
                    let t = self.clock.observe(m.time_boot_ms as u64 * 1_000_000, now);
                    if !self.clock.settled() {
                        self.counts.warm_up += 1;
                        continue;
                    }
                    // The state is of the attitude's time, its position brought there with its
                    // velocity (back, when it is the newer); one further than the ensemble's
                    // input age from it is not (a stale one would look fresh downstream).
                    let fresh_imu = self
                        .last_imu_ns
                        .is_some_and(|ti| t.abs_diff(ti) <= self.max_input_age_ns);
                    let force = if fresh_imu {
                        self.last_specific_force
                    } else {
                        [f64::NAN; 3]
                    };
                    let state = match self.pairing.attitude(&m, t, self.max_input_age_ns, force) {
                        Ok(state) => state,
                        // None yet (the two streams start apart): not a refusal.
                        Err(EstimateRefusal::NoPositionYet) => {
                            self.counts.warm_up += 1;
                            continue;
                        }
                        Err(why) => {
                            match why {
                                EstimateRefusal::PositionTooFar => {
                                    self.counts.states_without_position += 1
                                }
                                EstimateRefusal::NotNewer => self.counts.states_not_newer += 1,
                                _ => {}
                            }
                            self.counts.refused += 1;
                            continue;
                        }
                    };
                    if let Some(out) = self.state_out.as_mut() {
                        out.publish(state, t, ctx.now_ns())?;
                        self.counts.states_out += 1;
                    }
                }
                MavMessage::SYS_STATUS(m) => {
                    // Read out in the report; nothing in the loop acts on it.
                    self.counts.sys_status_in += 1;
                    self.counts.battery_mv = Some(m.voltage_battery);
                    self.counts.load_permille = Some(m.load);
                }
                MavMessage::ODOMETRY(m) => {
                    self.counts.odometry_in += 1;
                    // The pose is stamped when it was taken, on the autopilot's clock: the IMU's
                    // offset puts it on ours (an offset of its own would hide its latency).
                    if !self.clock.settled() {
                        self.counts.warm_up += 1;
                        continue;
                    }
                    let t = m
                        .time_usec
                        .checked_mul(1000)
                        .and_then(|remote| self.clock.to_local(remote, now));
                    let (Some((position_m, attitude_wxyz)), Some(t)) = (odometry_pose(&m), t)
                    else {
                        self.counts.refused += 1;
                        continue;
                    };
                    let s = MocapPose {
                        position_m,
                        attitude_wxyz,
                        ..Default::default()
                    };
                    if s.check_content().is_err() {
                        self.counts.refused += 1;
                        continue;
                    }
                    self.mocap.publish(s, t, ctx.now_ns())?;
                }
                _ => self.counts.unused += 1,
            }
        }
        Ok(())
    }

    /// An autopilot whose HEARTBEAT period is more than 60 % of the link timeout makes the link
    /// flap on ordinary jitter (lost between two heartbeats, setpoints stopped): said once, at
    /// the first such gap (a real outage says it too: the warning names the gap it saw).
    fn check_heartbeat_period(&mut self, gap_ns: u64) {
        self.longest_heartbeat_gap_ns = self.longest_heartbeat_gap_ns.max(gap_ns);
        let slow = self.longest_heartbeat_gap_ns * 10 > self.link_timeout_ns * 6;
        if slow && !self.warned_slow_heartbeat {
            self.warned_slow_heartbeat = true;
            tracing::warn!(
                "mavlink-bridge: the autopilot's HEARTBEATs come {:.0} ms apart, too close to \
                 mavlink.link_timeout_s ({:.0} ms): the link will be declared lost on jitter; \
                 set link_timeout_s to at least 3 heartbeat periods",
                self.longest_heartbeat_gap_ns as f64 * 1e-6,
                self.link_timeout_ns as f64 * 1e-6
            );
        }
    }

    fn watch_link(&mut self, now: u64) {
        let alive = self
            .last_autopilot_heartbeat_ns
            .is_some_and(|t| now.saturating_sub(t) <= self.link_timeout_ns);
        if alive != self.link_up {
            self.link_up = alive;
            // A transition, not a per-cycle line: at most one per timeout.
            if alive {
                tracing::info!(
                    "mavlink-bridge: autopilot {}/{} heard (armed: {}, custom mode {:#x})",
                    self.cfg.target_system,
                    self.cfg.target_component,
                    self.autopilot_armed,
                    self.autopilot_custom_mode
                );
            } else {
                self.counts.link_losses += 1;
                tracing::warn!(
                    "mavlink-bridge: no HEARTBEAT from the autopilot for {:.0} ms: link lost, \
                     setpoints stop (the autopilot's offboard-loss fail-safe takes over)",
                    self.link_timeout_ns as f64 * 1e-6
                );
            }
        }
    }

    fn send_setpoint(&mut self, ctx: &mut ServiceContext, now: u64) -> Result<()> {
        let Some(sp) = ctx.latest(&mut self.setpoint)? else {
            return Ok(());
        };
        if sp.header.sequence == self.last_sent_sequence {
            return Ok(());
        }
        // Judged once: a stale setpoint is refused (and counted) once, not every cycle.
        self.last_sent_sequence = sp.header.sequence;
        if !ctx.check(&self.setpoint, &sp, now) {
            return Ok(());
        }
        if !self.link_up {
            self.counts.setpoints_withheld += 1;
            return Ok(());
        }
        if !self.gate.open() {
            self.counts.setpoints_withheld_gate += 1;
            return Ok(());
        }
        // time_boot_ms: when the IMU sample this setpoint was computed from was taken, on the
        // autopilot's clock (the restamp undone), so the autopilot can tell the setpoint's age
        // (mavlink-sim reports it as its end-to-end latency).
        let sample_ms = match self.clock.offset_ns() {
            i128::MAX => 0,
            // Rounded: the estimate moves by µs between the IMU's restamp and now.
            offset => ((sp.header.t_sample_ns as i128 - offset + 500_000) / 1_000_000)
                .clamp(0, u32::MAX as i128) as u32,
        };
        let target = (self.cfg.target_system, self.cfg.target_component);
        let m = match self.state_in.as_mut() {
            None => attitude_target(
                sample_ms,
                target,
                sp.euler_d_rad,
                sp.thrust_n,
                self.thrust_full_n,
            ),
            Some(state_in) => {
                // The outer attitude loop, on the newest estimate. None fresh: the attitude
                // itself, which the autopilot's attitude loop holds on its own estimate.
                // Sending nothing would leave the autopilot flying the last rate until its
                // offboard-loss timeout; rates from an old attitude would be worse.
                let state = ctx.latest(state_in)?;
                match state.filter(|st| ctx.check(state_in, st, now)) {
                    None => {
                        self.counts.setpoints_attitude_fallback += 1;
                        attitude_target(
                            sample_ms,
                            target,
                            sp.euler_d_rad,
                            sp.thrust_n,
                            self.thrust_full_n,
                        )
                    }
                    Some(state) => {
                        let rates = rate_setpoint_from_attitude(
                            &Vector3::from(state.euler_rad),
                            &Vector3::from(sp.euler_d_rad),
                            &self.attitude_gain,
                        );
                        let (rates, limited) = limit_body_rate(&rates, &self.max_body_rate);
                        self.counts.rates_limited += limited as u64;
                        rate_target(
                            sample_ms,
                            target,
                            rates.into(),
                            sp.thrust_n,
                            self.thrust_full_n,
                        )
                    }
                }
            }
        };
        self.link.send(&MavMessage::SET_ATTITUDE_TARGET(m), now);
        self.counts.setpoints_out += 1;
        Ok(())
    }

    fn send_heartbeat(&mut self, now: u64) {
        let hb = HEARTBEAT_DATA {
            custom_mode: 0,
            mavtype: MavType::MAV_TYPE_ONBOARD_CONTROLLER,
            autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
            base_mode: MavModeFlag::empty(),
            system_status: MavState::MAV_STATE_ACTIVE,
            mavlink_version: 3,
        };
        self.link.send(&MavMessage::HEARTBEAT(hb), now);
        self.counts.heartbeats_out += 1;
    }

    fn write_report(&self, ctx: &ServiceContext) -> Result<()> {
        let c = &self.counts;
        let l = &self.link.counters;
        let report = serde_json::json!({
            "url": self.cfg.url,
            "setpoint": match self.cfg.setpoint {
                SetpointKind::Attitude => "attitude",
                SetpointKind::BodyRate => "body_rate",
            },
            "use_autopilot_ekf": self.cfg.use_autopilot_ekf,
            "attitude_in": c.attitude_in,
            "local_position_in": c.local_position_in,
            "states_out": c.states_out,
            "states_without_position": c.states_without_position,
            "states_not_newer": c.states_not_newer,
            "setpoints_attitude_fallback": c.setpoints_attitude_fallback,
            "rates_limited": c.rates_limited,
            "imu_in": c.imu_in,
            "odometry_in": c.odometry_in,
            "heartbeats_in": c.heartbeats_in,
            "other_sender": c.other_sender,
            "unused": c.unused,
            "refused": c.refused,
            "setpoints_out": c.setpoints_out,
            "setpoints_withheld": c.setpoints_withheld,
            "setpoints_withheld_gate": c.setpoints_withheld_gate,
            "gate_open_at_end": self.gate.open(),
            "heartbeats_out": c.heartbeats_out,
            "link_losses": c.link_losses,
            "sys_status_in": c.sys_status_in,
            "battery_mv_at_end": c.battery_mv,
            "load_permille_at_end": c.load_permille,
            "longest_heartbeat_gap_ms": self.longest_heartbeat_gap_ns as f64 * 1e-6,
            "link_up_at_end": self.link_up,
            "autopilot_armed_at_end": self.autopilot_armed,
            "clock_offset_resets": self.clock.resets,
            "discarded_at_start": c.discarded_at_start,
            "warm_up": c.warm_up,
            "frames": {
                "received": l.received,
                "malformed": l.malformed,
                "sent": l.sent,
                "send_errors": l.send_errors,
                "peers_refused": l.peers_refused,
                "unknown": l.unknown,
                "line_backlog": l.line_backlog,
                "failure": self.link.failure(),
            },
        });
        ctx.write_report("mavlink-bridge", &report)
    }
}
