//! `[mavlink]` (the mavlink-bridge's link to an autopilot) and `[mavlink_sim]` (plant-sim
//! speaking MAVLink the way an autopilot would, to test the bridge end to end).

use serde::Deserialize;

use crate::check::{self, require};
use crate::FieldError;

/// Where a MAVLink link goes: `udpin:HOST:PORT` (bind there; answer whoever sends),
/// `udpout:HOST:PORT` (send there from an ephemeral port), or `serial:PATH:BAUD` (a tty, e.g.
/// `serial:/dev/ttyACM0:921600`: the baud after the last colon). The same spelling as MAVProxy,
/// mavlink-router and the `mavlink` crate.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum MavlinkUrl {
    UdpIn(std::net::SocketAddr),
    UdpOut(std::net::SocketAddr),
    Serial { path: String, baud: u32 },
}

/// The baud rates a serial link may use: the standard termios rates (Linux's `B9600` ..
/// `B3000000` from 9600 up). aerograsp_mavlink's link maps the same list to termios speeds.
pub const SERIAL_BAUDS: [u32; 14] = [
    9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 576000, 921600, 1000000, 1500000,
    2000000, 3000000,
];

const EXPECTED: &str = "udpin:HOST:PORT, udpout:HOST:PORT or serial:PATH:BAUD";

impl MavlinkUrl {
    pub fn parse(s: &str) -> Result<Self, String> {
        let (scheme, addr) = s
            .split_once(':')
            .ok_or_else(|| format!("{s:?}: expected {EXPECTED}"))?;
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
            "serial" => {
                let (path, baud) = parse_serial(addr).map_err(|e| format!("{s:?}: {e}"))?;
                Ok(Self::Serial { path, baud })
            }
            "tcpin" | "tcpout" => Err(format!(
                "{s:?}: {scheme} links are not supported (udpin, udpout or serial; a TCP \
                 autopilot can be reached through mavlink-router or MAVProxy)"
            )),
            other => Err(format!("{s:?}: unknown scheme {other:?} ({EXPECTED})")),
        }
    }
}

/// `PATH:BAUD` of a `serial:` URL (the baud after the last colon).
fn parse_serial(rest: &str) -> Result<(String, u32), String> {
    let (path, baud) = rest
        .rsplit_once(':')
        .ok_or_else(|| "expected serial:PATH:BAUD, e.g. serial:/dev/ttyACM0:921600".to_string())?;
    if !path.starts_with('/') {
        return Err(format!(
            "the serial device {path:?} must be an absolute path (e.g. /dev/ttyACM0 or \
             /dev/serial/by-id/...)"
        ));
    }
    let standard = || {
        SERIAL_BAUDS
            .iter()
            .map(u32::to_string)
            .collect::<Vec<_>>()
            .join(", ")
    };
    let baud: u32 = baud
        .parse()
        .map_err(|_| format!("the baud {baud:?} is not a number (one of {})", standard()))?;
    if !SERIAL_BAUDS.contains(&baud) {
        return Err(format!(
            "{baud} is not a standard baud rate (one of {})",
            standard()
        ));
    }
    Ok((path.to_string(), baud))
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
    /// What the bridge sends: `"attitude"` (SET_ATTITUDE_TARGET's attitude + thrust; the
    /// autopilot's attitude loop flies it) or `"body_rate"` (body rates + thrust; the
    /// bridge closes the outer attitude loop on the ensemble's estimate, the autopilot's rate
    /// loop flies the rates).
    pub setpoint: SetpointKind,
    /// `"body_rate"` only: the outer loop's gain per axis (roll, pitch, yaw), rad/s per rad of
    /// attitude error. 0 takes k_p/k_d of the ensemble's rotation gains, with which the
    /// cascade is the attitude PD law near hover (the autopilot's rate gain then stands for
    /// k_d: mavlink-sim's is).
    pub attitude_gain_per_s: [f64; 3],
    /// `"body_rate"` only: the largest rate asked for per axis (roll, pitch, yaw), rad/s; a
    /// larger one is scaled down whole, its direction kept, and counted. PX4's MC_*RATE_MAX
    /// are 3.8 rad/s roll/pitch, 3.5 yaw; lower here, for a vehicle carrying an arm.
    pub max_body_rate_radps: [f64; 3],
    /// Take the autopilot's own estimate (ATTITUDE_QUATERNION + LOCAL_POSITION_NED) as the
    /// ensemble's `vehicle_state`, instead of running state-estimator on its IMU and poses.
    /// The file then has no state-estimator process.
    pub use_autopilot_ekf: bool,
}

/// What SET_ATTITUDE_TARGET carries from the bridge.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum SetpointKind {
    #[default]
    Attitude,
    BodyRate,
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
            setpoint: SetpointKind::Attitude,
            attitude_gain_per_s: [0.0; 3],
            max_body_rate_radps: [3.0, 3.0, 1.5],
            use_autopilot_ekf: false,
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
    /// ATTITUDE_QUATERNION and LOCAL_POSITION_NED, its estimate (the plant's true state: an
    /// ideal EKF), Hz: what a ground station sees, and the ensemble's state with
    /// `mavlink.use_autopilot_ekf`. Like PX4's `mavlink stream -r`.
    pub estimate_rate_hz: f64,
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
            estimate_rate_hz: 50.0,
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
        for (i, &k) in self.attitude_gain_per_s.iter().enumerate() {
            require(
                k.is_finite() && (0.0..=50.0).contains(&k),
                "mavlink.attitude_gain_per_s",
                || {
                    format!(
                        "axis {i}: 0 (from the gains) or a gain up to 50 rad/s per rad, got {k}"
                    )
                },
            )?;
        }
        for (i, &w) in self.max_body_rate_radps.iter().enumerate() {
            // Up to what mavlink-sim (and a sane autopilot) accepts at all.
            require(
                w.is_finite() && w > 0.0 && w <= 10.0,
                "mavlink.max_body_rate_radps",
                || format!("axis {i}: in (0, 10] rad/s, got {w}"),
            )?;
        }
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
            matches!(
                MavlinkUrl::parse(&self.url),
                Ok(MavlinkUrl::UdpIn(_) | MavlinkUrl::Serial { .. })
            ),
            "mavlink_sim.url",
            || {
                "an autopilot listens on UDP (udpin:HOST:PORT) or sits on a serial port \
                 (serial:PATH:BAUD); udpout is the bridge's side"
                    .into()
            },
        )?;
        check::positive_at_most(
            "mavlink_sim.heartbeat_rate_hz",
            self.heartbeat_rate_hz,
            50.0,
            " Hz",
        )?;
        check::non_negative("mavlink_sim.thrust_full_n", self.thrust_full_n)?;
        check::positive_at_most(
            "mavlink_sim.estimate_rate_hz",
            self.estimate_rate_hz,
            500.0,
            " Hz",
        )?;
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
        assert_eq!(
            MavlinkUrl::parse("serial:/dev/ttyACM0:921600"),
            Ok(MavlinkUrl::Serial {
                path: "/dev/ttyACM0".into(),
                baud: 921600
            })
        );
        // The baud is after the last colon: a path may hold colons (by-path names do).
        assert_eq!(
            MavlinkUrl::parse("serial:/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0:57600"),
            Ok(MavlinkUrl::Serial {
                path: "/dev/serial/by-path/pci-0000:00:14.0-usb-0:1:1.0".into(),
                baud: 57600
            })
        );
        let e = MavlinkUrl::parse("serial:/dev/ttyACM0:921601").unwrap_err();
        assert!(
            e.contains("not a standard baud rate") && e.contains("921600"),
            "{e}"
        );
        let e = MavlinkUrl::parse("serial:/dev/ttyACM0:fast").unwrap_err();
        assert!(e.contains("not a number"), "{e}");
        let e = MavlinkUrl::parse("serial:ttyACM0:921600").unwrap_err();
        assert!(e.contains("absolute path"), "{e}");
        let e = MavlinkUrl::parse("serial:/dev/ttyACM0").unwrap_err();
        assert!(e.contains("serial:PATH:BAUD"), "{e}");
        let e = MavlinkUrl::parse("tcpout:127.0.0.1:5760").unwrap_err();
        assert!(e.contains("not supported"), "{e}");
        let e = MavlinkUrl::parse("udpin:14540").unwrap_err();
        assert!(e.contains("HOST:PORT"), "{e}");
        assert!(MavlinkUrl::parse("tcp://x").is_err());
    }

    #[test]
    fn body_rate_gains_and_the_estimate_rate_are_bounded() {
        let ok = MavlinkConfig {
            setpoint: SetpointKind::BodyRate,
            attitude_gain_per_s: [0.0, 9.0, 50.0],
            ..Default::default()
        };
        assert!(ok.validate().is_ok());
        for bad in [[-1.0, 0.0, 0.0], [0.0, f64::NAN, 0.0], [0.0, 0.0, 51.0]] {
            let c = MavlinkConfig {
                attitude_gain_per_s: bad,
                ..ok.clone()
            };
            let e = c.validate().unwrap_err();
            assert_eq!(e.field, "mavlink.attitude_gain_per_s", "{bad:?}");
        }
        let sim = MavlinkSimConfig {
            estimate_rate_hz: 0.0,
            ..Default::default()
        };
        assert_eq!(
            sim.validate().unwrap_err().field,
            "mavlink_sim.estimate_rate_hz"
        );
    }
}
