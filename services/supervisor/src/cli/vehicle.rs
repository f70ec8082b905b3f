//! `aerograsp vehicle arm|disarm|mode MODE`: the only way aerograsp arms, disarms or changes an
//! autopilot's mode (mavlink-bridge never does). It speaks to the autopilot directly, as a
//! ground station would (its own system id, 255 by default), sends the COMMAND_LONG until the
//! autopilot's COMMAND_ACK for it arrives, and exits 0 only when the command was accepted.

use std::time::{Duration, Instant};

use aerograsp_mavlink::mavlink::dialects::common::{
    MavAutopilot, MavCmd, MavMessage, MavModeFlag, MavResult, MavState, MavType, COMMAND_LONG_DATA,
    HEARTBEAT_DATA,
};
use aerograsp_mavlink::{px4, Link};
use aerograsp_runtime::monotonic_ns;
use clap::{Args, Subcommand, ValueEnum};

#[derive(Args, Debug)]
#[command(
    after_help = "Examples:\n  aerograsp vehicle --url udpout:127.0.0.1:14560 mode offboard\n  \
     aerograsp vehicle --url udpout:127.0.0.1:14560 arm\n\nExit codes: 0 the autopilot accepted \
     the command, 1 it refused it or did not answer, 2 bad arguments."
)]
pub struct VehicleArgs {
    /// The autopilot's MAVLink endpoint (a ground-station port: PX4 SITL `udpout:127.0.0.1:18570`,
    /// mavlink-sim its `[mavlink_sim] url` as udpout; or a serial line,
    /// `serial:/dev/ttyUSB0:57600`, that the bridge is not holding).
    #[arg(long)]
    pub url: String,
    /// The autopilot's system id.
    #[arg(long, default_value_t = 1)]
    pub target_system: u8,
    /// The autopilot's component id.
    #[arg(long, default_value_t = 1)]
    pub target_component: u8,
    /// Our system id (255: a ground station's).
    #[arg(long, default_value_t = 255)]
    pub system_id: u8,
    /// Seconds to wait for the COMMAND_ACK.
    #[arg(long, default_value_t = 3.0)]
    pub timeout: f64,
    #[command(subcommand)]
    pub action: VehicleAction,
}

#[derive(Subcommand, Debug, Clone, Copy)]
pub enum VehicleAction {
    /// MAV_CMD_COMPONENT_ARM_DISARM 1.
    Arm,
    /// MAV_CMD_COMPONENT_ARM_DISARM 0. An autopilot refuses it in the air (the rotors would
    /// stop) unless --force is given.
    Disarm {
        /// Disarm in the air too (param2 = 21196): the vehicle falls.
        #[arg(long)]
        force: bool,
    },
    /// MAV_CMD_DO_SET_MODE with PX4's custom main mode.
    Mode {
        #[arg(value_enum)]
        mode: FlightMode,
    },
}

#[derive(ValueEnum, Debug, Clone, Copy)]
pub enum FlightMode {
    /// PX4 OFFBOARD: the offboard computer's setpoints fly the vehicle.
    Offboard,
    /// PX4 MANUAL.
    Manual,
}

pub fn run(a: VehicleArgs) -> i32 {
    if !(a.timeout.is_finite() && a.timeout > 0.0) {
        eprintln!("error: --timeout must be a positive number of seconds");
        return 2;
    }
    let mut link = match Link::from_url(&a.url, a.system_id, 190) {
        Ok(l) => l,
        Err(e) => {
            eprintln!("error: --url: {e}");
            return 2;
        }
    };
    let (command, param1, param2, what) = match a.action {
        VehicleAction::Arm => (
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            1.0,
            0.0,
            "arm".to_string(),
        ),
        VehicleAction::Disarm { force } => (
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            0.0,
            // PX4's magic value that forces a disarm in the air.
            if force { 21196.0 } else { 0.0 },
            "disarm".into(),
        ),
        VehicleAction::Mode { mode } => {
            let main = match mode {
                FlightMode::Offboard => px4::MAIN_MODE_OFFBOARD,
                FlightMode::Manual => px4::MAIN_MODE_MANUAL,
            };
            (
                MavCmd::MAV_CMD_DO_SET_MODE,
                MavModeFlag::MAV_MODE_FLAG_CUSTOM_MODE_ENABLED.bits() as f32,
                main as f32,
                format!("mode {mode:?}").to_lowercase(),
            )
        }
    };
    let heartbeat = MavMessage::HEARTBEAT(HEARTBEAT_DATA {
        custom_mode: 0,
        mavtype: MavType::MAV_TYPE_GCS,
        autopilot: MavAutopilot::MAV_AUTOPILOT_INVALID,
        base_mode: MavModeFlag::empty(),
        system_status: MavState::MAV_STATE_ACTIVE,
        mavlink_version: 3,
    });
    let start = Instant::now();
    let deadline = start + Duration::from_secs_f64(a.timeout);
    let mut next_send = start;
    let mut confirmation = 0u8;
    while Instant::now() < deadline {
        let now = Instant::now();
        if now >= next_send {
            next_send = now + Duration::from_millis(200);
            let cmd = COMMAND_LONG_DATA {
                target_system: a.target_system,
                target_component: a.target_component,
                command,
                confirmation,
                param1,
                param2,
                ..Default::default()
            };
            link.send(&heartbeat, monotonic_ns());
            link.send(&MavMessage::COMMAND_LONG(cmd), monotonic_ns());
            confirmation = confirmation.saturating_add(1);
        }
        while let Some(frame) = link.recv() {
            let (h, MavMessage::COMMAND_ACK(ack)) = (frame.header, frame.message) else {
                continue;
            };
            if h.system_id != a.target_system as u32 || ack.command != command {
                continue;
            }
            return if ack.result == MavResult::MAV_RESULT_ACCEPTED {
                eprintln!("aerograsp: {what}: accepted by system {}", h.system_id);
                0
            } else {
                eprintln!("error: {what}: the autopilot answered {:?}", ack.result);
                1
            };
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    eprintln!(
        "error: {what}: no COMMAND_ACK from system {} within {} s at {} ({} frames sent)",
        a.target_system, a.timeout, a.url, link.counters.sent
    );
    1
}
