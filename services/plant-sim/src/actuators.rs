//! The plant's side of the actuator interface: which rotor commands arrive, the gaps between
//! them, the swaps and fail-overs that cause them, and the actuator fail-safe that takes over
//! when commands stop (hold the last one, then a level controlled descent, then idle).

use aerograsp_config::Ensemble;
use aerograsp_control::{
    euler_from_quaternion, euler_rate_from_body_rate, AttitudeGains, Failsafe, FailsafeInput,
    FailsafeOutput, FailsafePhase,
};
use aerograsp_metrics::TransitionMonitor;
use aerograsp_models::arm::{mass_properties, JointVector};
use aerograsp_models::mixer::omega_from_omega_sq;
use aerograsp_models::{Mixer, VehicleParams};
use aerograsp_protocol::{ActiveGenerations, MAX_SLOTS};
use aerograsp_samples::ROTORS;
use anyhow::{anyhow, Result};
use nalgebra::{Vector3, Vector4};

use crate::physics::Plant;

pub struct ActuatorGuard {
    failsafe: Failsafe,
    mixer: Mixer,
    params: VehicleParams,
    pub monitor: TransitionMonitor,
    /// Mission time (ns) of the newest valid command.
    last_valid_ns: Option<u64>,
    /// Commands older than this count as stopped (the fail-safe starts its hold).
    detect_ns: u64,
    /// Generation accepted per slot at the last table read, and the table's revision.
    active: [u32; MAX_SLOTS],
    revision: Option<u64>,
    plant_slot: usize,
    landed_at_s: Option<f64>,
    /// Times commands stopped and came back before a landing (the fail-safe let go again),
    /// and the longest such interruption, s.
    recovered: u64,
    longest_interruption_s: f64,
}

impl ActuatorGuard {
    pub fn new(ens: &Ensemble, plant_slot: usize) -> Result<Self> {
        let cfg = ens.failsafe;
        cfg.validate()?;
        let g = ens.gains().rotation;
        let gains = AttitudeGains {
            k_p: Vector3::from(g.k_p),
            k_d: Vector3::from(g.k_d),
        };
        let params = ens.vehicle.clone();
        // The actuator period: the fastest producer of rotor commands (the attitude loop), or
        // of the autopilot's setpoints when plant-sim speaks MAVLink (the position loop).
        let commander = if ens.mavlink_sim.is_some() {
            aerograsp_config::ServiceKind::PositionCtl
        } else {
            aerograsp_config::ServiceKind::AttitudeCtl
        };
        let actuator_hz = ens
            .processes
            .iter()
            .filter(|p| p.service == commander)
            .map(|p| p.timing.rate_hz)
            .fold(0.0, f64::max);
        let period_s = 1.0 / actuator_hz.max(1.0);
        Ok(Self {
            failsafe: Failsafe::new(cfg, gains, params.total_mass_kg(), params.gravity_mps2),
            mixer: Mixer::new(&params).map_err(|e| anyhow!("vehicle parameters: {e}"))?,
            params,
            monitor: TransitionMonitor::new(period_s, crate::EVAL_RATE_HZ as f64),
            last_valid_ns: None,
            detect_ns: (5.0 * period_s * 1e9) as u64,
            active: [0; MAX_SLOTS],
            revision: None,
            plant_slot,
            landed_at_s: None,
            recovered: 0,
            longest_interruption_s: 0.0,
        })
    }

    /// A valid rotor command was applied at mission time `t_ns`.
    pub fn command(&mut self, t_ns: u64) {
        self.last_valid_ns = Some(t_ns);
        self.monitor.command(t_ns as f64 * 1e-9);
    }

    /// Note every change of the generation in control of a slot. `mission_epoch_ns` converts
    /// the table's ensemble-clock times to mission time.
    pub fn observe(&mut self, table: &ActiveGenerations, t_ns: u64, mission_epoch_ns: u64) {
        if self.revision == Some(table.revision) {
            return;
        }
        let first = self.revision.is_none();
        self.revision = Some(table.revision);
        for slot in 0..MAX_SLOTS {
            let to = table.active[slot];
            let from = self.active[slot];
            self.active[slot] = to;
            if first || slot == self.plant_slot || to == from || to == 0 {
                continue;
            }
            let eff = table.effective_ns[slot];
            let effective_ns = if eff == 0 {
                t_ns
            } else {
                eff.saturating_sub(mission_epoch_ns)
            };
            self.monitor
                .transition(slot as u32, from, to, effective_ns as f64 * 1e-9);
        }
    }

    /// Run the fail-safe for this tick; when it flies, it sets the rotor command itself.
    pub fn failsafe(&mut self, plant: &mut Plant, t_ns: u64) {
        let Some(last) = self.last_valid_ns else {
            return; // Never commanded: still on the ground, disarmed.
        };
        let t_s = t_ns as f64 * 1e-9;
        let valid = t_ns.saturating_sub(last) <= self.detect_ns;
        let input = if valid {
            FailsafeInput {
                euler_rad: Vector3::zeros(),
                euler_rate_radps: Vector3::zeros(),
                body_rate_radps: Vector3::zeros(),
                velocity_ned_mps: Vector3::zeros(),
                altitude_m: 0.0,
                inertia_kgm2: nalgebra::Matrix3::identity(),
                com_offset_body_m: Vector3::zeros(),
            }
        } else {
            // The vehicle's own attitude and vertical-speed estimate (a flight controller's).
            let truth = plant.truth();
            let euler = euler_from_quaternion(&truth.attitude);
            let mp = mass_properties(&JointVector::from(plant.joint_angles()), &self.params);
            FailsafeInput {
                euler_rad: euler,
                euler_rate_radps: euler_rate_from_body_rate(&euler, &truth.body_rate)
                    .unwrap_or_else(|_| Vector3::zeros()),
                body_rate_radps: truth.body_rate,
                velocity_ned_mps: truth.velocity_o,
                altitude_m: -truth.position_o.z,
                inertia_kgm2: mp.inertia_about_c_kgm2,
                com_offset_body_m: truth.r_oc,
            }
        };
        let before = (self.failsafe.phase(), self.failsafe.started_at_s());
        let output = self.failsafe.step(t_s, valid, &input);
        if let (FailsafePhase::Hold | FailsafePhase::Descend, Some(t0)) = before {
            if self.failsafe.phase() == FailsafePhase::Inactive {
                self.recovered += 1;
                self.longest_interruption_s = self.longest_interruption_s.max(t_s - t0);
            }
        }
        match output {
            FailsafeOutput::PassThrough => {}
            FailsafeOutput::Wrench {
                thrust_n,
                torque_nm,
            } => {
                let alloc = self.mixer.allocate(&Vector4::new(
                    thrust_n,
                    torque_nm.x,
                    torque_nm.y,
                    torque_nm.z,
                ));
                plant.set_rotor_command(&omega_from_omega_sq(&alloc.omega_sq), t_ns);
            }
            FailsafeOutput::Idle => {
                if self.landed_at_s.is_none() {
                    self.landed_at_s = Some(t_s);
                }
                plant.set_rotor_command(&[self.params.rotor_speed_min_radps; ROTORS], t_ns);
            }
        }
    }

    pub fn phase(&self) -> FailsafePhase {
        self.failsafe.phase()
    }

    /// The fail-safe's part of the evaluation.
    pub fn failsafe_report(&self) -> serde_json::Value {
        serde_json::json!({
            "phase": self.failsafe.phase().as_str(),
            "commands_stopped_s": self.failsafe.started_at_s(),
            "descent_started_s": self.failsafe.descent_started_at_s(),
            "landed_s": self.landed_at_s,
            "recovered": self.recovered,
            "longest_interruption_s": self.longest_interruption_s,
            "hold_s": self.failsafe.config().hold_s,
            // How long without a valid command before it holds (five actuator periods).
            "detect_s": self.detect_ns as f64 * 1e-9,
            "descent_rate_mps": self.failsafe.config().descent_rate_mps,
        })
    }
}
