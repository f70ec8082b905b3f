//! `[mavlink]` (the mavlink-bridge's link to an autopilot) and `[mavlink_sim]` (plant-sim
//! speaking MAVLink the way an autopilot would, to test the bridge end to end).

use serde::Deserialize;

use crate::check::{self, require};
use crate::FieldError;

/// Where a MAVLink link goes: `udpin:HOST:PORT` (bind there; answer whoever sends), or
/// `udpout:HOST:PORT` (send there from an ephemeral port). The same spelling as MAVProxy,
/// mavlink-router and the `mavlink` crate.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MavlinkUrl {
    UdpIn(std::net::SocketAddr),
    UdpOut(std::net::SocketAddr),
}

impl MavlinkUrl {
    pub fn parse(s: &str) -> Result<Self, String> {
        let (scheme, addr) = s
            .split_once(':')
            .ok_or_else(|| format!("{s:?}: expected udpin:HOST:PORT or udpout:HOST:PORT"))?;
        let parse_addr = || {
            use std::net::ToSocketAddrs;
            addr.to_socket_addrs()
                .map_err(|e| format!("{s:?}: {addr:?} is not HOST:PORT ({e})"))?
                .next()
                .ok_or_else(|| format!("{s:?}: {addr:?} resolves to no address"))
        };
        match scheme {
            "udpin" => Ok(Self::UdpIn(parse_addr()?)),
            "udpout" | "udp" => Ok(Self::UdpOut(parse_addr()?)),
            "serial" | "tcpin" | "tcpout" => Err(format!(
                "{s:?}: {scheme} links are not supported yet (udpin or udpout; a serial \
                 autopilot can be reached through mavlink-router or MAVProxy)"
            )),
            other => Err(format!(
                "{s:?}: unknown scheme {other:?} (udpin:HOST:PORT or udpout:HOST:PORT)"
            )),
        }
    }
}

/// `[mavlink]`: the bridge's side of the link.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MavlinkConfig {
    /// The autopilot: `udpout:127.0.0.1:14580` (PX4 SITL's offboard port) or `udpin:0.0.0.0:14540`.
    pub url: String,
    /// Our system and component ids (191: MAV_COMP_ID_ONBOARD_COMPUTER).
    pub system_id: u8,
    pub component_id: u8,
    /// The autopilot's.
    pub target_system: u8,
    pub target_component: u8,
    /// Our HEARTBEAT rate (PX4 and ArduPilot want at least 1 Hz from an offboard computer).
    pub heartbeat_rate_hz: f64,
    /// No autopilot HEARTBEAT for this long: the link is lost, reported, and no setpoint is sent
    /// until it is back (the autopilot's own offboard-loss fail-safe takes over). It must hold
    /// at least two of the autopilot's HEARTBEAT periods or the link flaps: PX4 and ArduPilot
    /// send 1 Hz, so use 3 s with them (the bridge warns when it sees a period too long for it).
    pub link_timeout_s: f64,
    /// Total thrust, N, that SET_ATTITUDE_TARGET's normalised thrust 1.0 stands for; 0 takes the
    /// vehicle's (6 rotors at `vehicle.rotor_speed_max_radps`). A real vehicle needs its own
    /// calibration: PX4 and ArduPilot map 0..1 to throttle, not to newtons.
    pub thrust_full_n: f64,
    /// Send setpoints to an autopilot first heard already armed in offboard. Off (the
    /// default): a restarted ensemble waits until the autopilot has left offboard and been put
    /// back, so it never takes over a vehicle in the air with a filter that has just started.
    /// The loopback rig, which starts armed in OFFBOARD, turns it on.
    pub take_control_at_once: bool,
}

impl Default for MavlinkConfig {
    fn default() -> Self {
        Self {
            url: "udpout:127.0.0.1:14560".into(),
            system_id: 1,
            component_id: 191,
            target_system: 1,
            target_component: 1,
            heartbeat_rate_hz: 2.0,
            link_timeout_s: 0.5,
            thrust_full_n: 0.0,
            take_control_at_once: false,
        }
    }
}

/// The flight mode mavlink-sim starts in.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum SimMode {
    /// Offboard setpoints are ignored (PX4's MANUAL; the vehicle stays on the ground).
    #[default]
    Manual,
    /// Offboard setpoints fly the vehicle (PX4's OFFBOARD).
    Offboard,
}

/// `[mavlink_sim]`: plant-sim exposed over MAVLink as a PX4-like autopilot. It streams
/// HIGHRES_IMU, ODOMETRY, ATTITUDE_QUATERNION, LOCAL_POSITION_NED, HEARTBEAT and SYS_STATUS
/// and flies SET_ATTITUDE_TARGET with its own attitude loop; imu, mocap_pose and rotor_command
/// then no longer go over the bus.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct MavlinkSimConfig {
    /// Where it listens (every peer that sends to it gets the streams).
    pub url: String,
    pub system_id: u8,
    pub component_id: u8,
    /// Armed at start, standing in for the pilot who arms a real vehicle; otherwise it waits
    /// for `MAV_CMD_COMPONENT_ARM_DISARM` (`aerograsp vehicle arm`).
    pub start_armed: bool,
    pub start_mode: SimMode,
    pub heartbeat_rate_hz: f64,
    /// Total thrust, N, of normalised thrust 1.0; 0 takes the vehicle's.
    pub thrust_full_n: f64,
}

impl Default for MavlinkSimConfig {
    fn default() -> Self {
        Self {
            url: "udpin:127.0.0.1:14560".into(),
            system_id: 1,
            component_id: 1,
            start_armed: false,
            start_mode: SimMode::Manual,
            // Faster than PX4's 1 Hz, so that the bridge's default 0.5 s link timeout holds
            // 2.5 periods and does not flap.
            heartbeat_rate_hz: 5.0,
            thrust_full_n: 0.0,
        }
    }
}

fn validate_url(field: &str, url: &str) -> Result<(), FieldError> {
    MavlinkUrl::parse(url)
        .map(|_| ())
        .map_err(|m| FieldError::new(field, m))
}

impl MavlinkConfig {
    pub(crate) fn validate(&self) -> Result<(), FieldError> {
        validate_url("mavlink.url", &self.url)?;
        check::positive_at_most(
            "mavlink.heartbeat_rate_hz",
            self.heartbeat_rate_hz,
            50.0,
            " Hz",
        )?;
        require(
            self.heartbeat_rate_hz >= 1.0,
            "mavlink.heartbeat_rate_hz",
            || {
                format!(
                    "at least 1 Hz (autopilots drop an offboard link below it), got {}",
                    self.heartbeat_rate_hz
                )
            },
        )?;
        check::positive_at_most("mavlink.link_timeout_s", self.link_timeout_s, 10.0, " s")?;
        check::non_negative("mavlink.thrust_full_n", self.thrust_full_n)?;
        require(self.system_id != 0, "mavlink.system_id", || {
            "0 is MAVLink's broadcast id".into()
        })?;
        require(self.target_system != 0, "mavlink.target_system", || {
            "0 is MAVLink's broadcast id".into()
        })
    }
}

impl MavlinkSimConfig {
    pub(crate) fn validate(&self) -> Result<(), FieldError> {
        validate_url("mavlink_sim.url", &self.url)?;
        require(
            matches!(MavlinkUrl::parse(&self.url), Ok(MavlinkUrl::UdpIn(_))),
            "mavlink_sim.url",
            || "an autopilot listens: udpin:HOST:PORT".into(),
        )?;
        check::positive_at_most(
            "mavlink_sim.heartbeat_rate_hz",
            self.heartbeat_rate_hz,
            50.0,
            " Hz",
        )?;
        check::non_negative("mavlink_sim.thrust_full_n", self.thrust_full_n)?;
        require(self.system_id != 0, "mavlink_sim.system_id", || {
            "0 is MAVLink's broadcast id".into()
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn urls_parse_as_mavproxy_spells_them_and_unsupported_ones_say_so() {
        assert_eq!(
            MavlinkUrl::parse("udpin:0.0.0.0:14540"),
            Ok(MavlinkUrl::UdpIn("0.0.0.0:14540".parse().unwrap()))
        );
        assert_eq!(
            MavlinkUrl::parse("udpout:127.0.0.1:14580"),
            Ok(MavlinkUrl::UdpOut("127.0.0.1:14580".parse().unwrap()))
        );
        let e = MavlinkUrl::parse("serial:/dev/ttyACM0:921600").unwrap_err();
        assert!(e.contains("not supported yet"), "{e}");
        let e = MavlinkUrl::parse("udpin:14540").unwrap_err();
        assert!(e.contains("HOST:PORT"), "{e}");
        assert!(MavlinkUrl::parse("tcp://x").is_err());
    }
}
