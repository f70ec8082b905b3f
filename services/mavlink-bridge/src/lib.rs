//! mavlink-bridge: stands where plant-sim's sensors stand, so no controller can tell an
//! autopilot from the simulator. From the autopilot (MAVLink 2 over UDP, `[mavlink] url`):
//! HIGHRES_IMU → `imu`, ODOMETRY (local NED) → `mocap_pose`, each restamped on the ensemble's
//! clock ([`ClockOffset`] on the IMU's stamps); HEARTBEAT → the link watchdog. To the autopilot:
//! the position loop's `attitude_setpoint` as SET_ATTITUDE_TARGET (attitude + normalised
//! thrust; the autopilot's own attitude loop flies it, in PX4's OFFBOARD or ArduPilot's
//! GUIDED_NOGPS), and our HEARTBEAT at `heartbeat_rate_hz`.
//!
//! It never arms, disarms or changes the autopilot's mode. When the autopilot's HEARTBEAT has
//! been missing for `link_timeout_s` the link is lost: reported, counted, and no setpoint is
//! sent until it is back, so the autopilot's own offboard-loss fail-safe takes over.
//! Setpoints also stop when the ensemble's own are stale or refused (the position loop died).

use aerograsp_bus::Publisher;
use aerograsp_config::MavlinkConfig;
use aerograsp_mavlink::mavlink::dialects::common::{
    MavAutopilot, MavMessage, MavModeFlag, MavState, MavType, HEARTBEAT_DATA,
};
use aerograsp_mavlink::{
    attitude_target, highres_imu_has_inertial, odometry_pose, ClockOffset, Link,
};
use aerograsp_runtime::{Cycle, Input, Service, ServiceArgs, ServiceContext};
use aerograsp_samples::*;
use anyhow::{anyhow, Context, Result};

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
    setpoints_out: u64,
    /// Setpoints not sent because the link was lost.
    setpoints_withheld: u64,
    heartbeats_out: u64,
    link_losses: u64,
}

pub struct MavlinkBridge {
    cfg: MavlinkConfig,
    link: Link,
    imu: Publisher<ImuSample>,
    mocap: Publisher<MocapPose>,
    setpoint: Input<AttitudeSetpoint>,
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
    autopilot_armed: bool,
    autopilot_custom_mode: u32,
    /// The newest setpoint sent (its sequence), so each goes out once.
    last_sent_sequence: u64,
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
        Ok(Self {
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
            autopilot_armed: false,
            autopilot_custom_mode: 0,
            last_sent_sequence: 0,
            counts: Counts::default(),
        })
    }

    fn step(&mut self, ctx: &mut ServiceContext, cycle: &Cycle) -> Result<()> {
        let now = cycle.now_ns;
        self.receive(ctx, now)?;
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
        while let Some((h, msg, _)) = self.link.recv(now) {
            if !self.is_autopilot(h.system_id, h.component_id) {
                self.counts.other_sender += 1;
                continue;
            }
            match msg {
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
                }
                MavMessage::HIGHRES_IMU(m) => {
                    self.counts.imu_in += 1;
                    let stamped = self.clock.observe(m.time_usec * 1000, now);
                    let s = ImuSample {
                        specific_force_mps2: [m.xacc as f64, m.yacc as f64, m.zacc as f64],
                        body_rate_radps: [m.xgyro as f64, m.ygyro as f64, m.zgyro as f64],
                        ..Default::default()
                    };
                    if !highres_imu_has_inertial(&m) || s.check_content().is_err() {
                        self.counts.refused += 1;
                        continue;
                    }
                    self.imu.publish(s, stamped, ctx.now_ns())?;
                }
                MavMessage::ODOMETRY(m) => {
                    self.counts.odometry_in += 1;
                    // The pose is stamped when it was taken, on the autopilot's clock: the IMU's
                    // offset puts it on ours (an offset of its own would hide its latency).
                    let (Some((position_m, attitude_wxyz)), true) =
                        (odometry_pose(&m), self.clock.offset_ns() != i128::MAX)
                    else {
                        self.counts.refused += 1;
                        continue;
                    };
                    let t = (m.time_usec as i128 * 1000 + self.clock.offset_ns())
                        .clamp(0, now as i128) as u64;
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
    /// the first such gap that was not itself a loss.
    fn check_heartbeat_period(&mut self, gap_ns: u64) {
        if gap_ns <= self.link_timeout_ns {
            self.longest_heartbeat_gap_ns = self.longest_heartbeat_gap_ns.max(gap_ns);
        }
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
        if sp.header.sequence == self.last_sent_sequence || !ctx.check(&self.setpoint, &sp, now) {
            return Ok(());
        }
        self.last_sent_sequence = sp.header.sequence;
        if !self.link_up {
            self.counts.setpoints_withheld += 1;
            return Ok(());
        }
        // time_boot_ms: when the IMU sample this setpoint was computed from was taken, on the
        // autopilot's clock (the restamp undone), so the autopilot can tell the setpoint's age
        // (mavlink-sim reports it as its end-to-end latency).
        let sample_ms = match self.clock.offset_ns() {
            i128::MAX => 0,
            offset => ((sp.header.t_sample_ns as i128 - offset) / 1_000_000)
                .clamp(0, u32::MAX as i128) as u32,
        };
        let m = attitude_target(
            sample_ms,
            (self.cfg.target_system, self.cfg.target_component),
            sp.euler_d_rad,
            sp.thrust_n,
            self.thrust_full_n,
        );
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
            "imu_in": c.imu_in,
            "odometry_in": c.odometry_in,
            "heartbeats_in": c.heartbeats_in,
            "other_sender": c.other_sender,
            "unused": c.unused,
            "refused": c.refused,
            "setpoints_out": c.setpoints_out,
            "setpoints_withheld": c.setpoints_withheld,
            "heartbeats_out": c.heartbeats_out,
            "link_losses": c.link_losses,
            "longest_heartbeat_gap_ms": self.longest_heartbeat_gap_ns as f64 * 1e-6,
            "link_up_at_end": self.link_up,
            "autopilot_armed_at_end": self.autopilot_armed,
            "clock_offset_resets": self.clock.resets,
            "frames": {
                "received": l.received,
                "malformed": l.malformed,
                "sent": l.sent,
                "send_errors": l.send_errors,
            },
        });
        let path = ctx
            .args
            .run_dir
            .join(format!("mavlink-bridge.g{}.json", ctx.generation()));
        std::fs::write(&path, serde_json::to_string_pretty(&report)?)
            .with_context(|| format!("writing {}", path.display()))
    }
}
