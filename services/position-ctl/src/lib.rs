//! position-ctl (100 Hz): the paper's outer loop. Setpoint trajectory → error → ν1 = p̈_d − K x
//! (H∞ gains from the gains file) → collective thrust and desired roll/pitch by the corrected (12),
//! including the CoM-offset term c of the arm measured through its joint angles.
//!
//! A generation not in control tracks the active one's handover (mission epoch, AF weight, ν)
//! so that a swap or fail-over continues the trajectory and the output without a bump.

use aerograsp_bus::Publisher;
use aerograsp_config::Fault;
use aerograsp_control::{
    com_acceleration_term, position_law, quaternion_from_wxyz, thrust_and_attitude, PositionGains,
    TakeoffTrajectory,
};
use aerograsp_models::arm::{com_offset, JointVector};
use aerograsp_models::VehicleParams;
use aerograsp_runtime::af::Feedback;
use aerograsp_runtime::{Cycle, Handover, Input, Service, ServiceArgs, ServiceContext};
use aerograsp_samples::*;
use anyhow::Result;
use nalgebra::Vector3;

pub fn run(args: ServiceArgs) -> Result<()> {
    aerograsp_runtime::run::<PositionCtl>(args)
}

pub struct PositionCtl {
    state: Input<VehicleState>,
    /// arm-ctl's r_oc(q), preferred while it runs and is fresh.
    arm: Input<ArmStatus>,
    /// The wind-observer's ν1af (acceleration feedback).
    af: Feedback,
    /// Joint angles, for r_oc(q) when arm-ctl's is not there.
    joints: Input<JointState>,
    out: Publisher<AttitudeSetpoint>,
    handover: Handover,
    gains: PositionGains,
    params: VehicleParams,
    mass_kg: f64,
    gravity_mps2: f64,
    trajectory: TakeoffTrajectory,
    yaw_d_rad: f64,
    tilt_max_rad: f64,
    /// The arm's CoM offset; until a joint state arrives, the scenario posture's.
    r_oc_m: Vector3<f64>,
    /// Mission epoch (ensemble clock): the first cycle's, or the one the handover carries.
    epoch_ns: Option<u64>,
}

impl Service for PositionCtl {
    fn start(ctx: &mut ServiceContext) -> Result<Self> {
        let ens = ctx.ensemble.clone();
        let g = ens.gains().translation;
        let gains = PositionGains {
            k_p: Vector3::from(g.k_p),
            k_d: Vector3::from(g.k_d),
        };
        let max_age = ctx.max_input_age_ns();
        let params = ens.vehicle.clone();
        let r_oc_m = com_offset(&JointVector::from(ens.scenario.arm_posture_rad), &params);
        Ok(Self {
            state: Input::new(ctx, max_age)?,
            arm: Input::new(ctx, max_age)?,
            af: Feedback::translational(ctx)?,
            // Joint angles move slowly: an older sample still gives the CoM offset.
            joints: Input::new(ctx, 10 * max_age)?,
            out: ctx.bus.publisher()?,
            handover: Handover::new(ctx, ens.control.af)?,
            gains,
            mass_kg: params.total_mass_kg(),
            gravity_mps2: params.gravity_mps2,
            params,
            trajectory: ens.scenario.takeoff(),
            yaw_d_rad: ens.scenario.hover_yaw_rad,
            tilt_max_rad: ens.control.tilt_max_rad,
            r_oc_m,
            epoch_ns: None,
        })
    }

    fn step(&mut self, ctx: &mut ServiceContext, cycle: &Cycle) -> Result<()> {
        let now = cycle.now_ns;
        let active = ctx.is_active(now);
        let fault_nan = ctx.inject_fault(now) == Some(Fault::NanOutput);
        let tracking = self.handover.begin(ctx, now, active)?;
        if let Some(h) = &tracking {
            if h.has_epoch != 0 {
                self.epoch_ns = Some(h.mission_epoch_ns);
            }
        }
        // The first generation starts the mission; a later one without a handover (a restart)
        // continues it from the supervisor's go.
        let t0 = match self.epoch_ns {
            Some(t) => t,
            None => {
                let t = if ctx.generation() == 1 {
                    now
                } else {
                    ctx.go_epoch_ns()
                };
                *self.epoch_ns.insert(t)
            }
        };
        let t_s = (now - t0) as f64 * 1e-9;
        if let Some(js) = ctx.fresh(&mut self.joints, now)? {
            self.r_oc_m = com_offset(&JointVector::from(js.position_rad), &self.params);
        }
        // arm-ctl's r_oc(q) when it runs and is fresh; otherwise r_oc from the joint angles.
        if let Some(a) = ctx.fresh(&mut self.arm, now)? {
            self.r_oc_m = Vector3::from(a.com_offset_m);
        }
        let Some(st) = ctx.fresh(&mut self.state, now)? else {
            return Ok(());
        };
        let sp = self.trajectory.at(t_s);
        let p = Vector3::from(st.position_m);
        let v = Vector3::from(st.velocity_mps);
        let yaw_d = self.yaw_d_rad;
        let armed = self.trajectory.armed(t_s);
        let (thrust, euler_d, nu1, nu1_applied) = if armed {
            let raw = position_law(
                &(p - sp.position_m),
                &(v - sp.velocity_mps),
                &sp.accel_mps2,
                &self.gains,
            );
            // Acceleration feedback (the paper's AF): Q(s)·Δ̂ when it is on and fresh.
            let nu1 =
                self.handover
                    .apply_with_af(ctx, &mut self.af, now, raw, st.header.t_sample_ns)?;
            let att = quaternion_from_wxyz(&st.attitude_wxyz);
            // ω̇ is not measured; at hover the term is dominated by ω×(ω×r).
            let c = com_acceleration_term(
                &self.r_oc_m,
                &att,
                &Vector3::from(st.body_rate_radps),
                &Vector3::zeros(),
            );
            let ta = thrust_and_attitude(
                &nu1,
                yaw_d,
                &c,
                self.mass_kg,
                self.gravity_mps2,
                self.tilt_max_rad,
            );
            // The ν1 reported as applied is the one the guards let through (the observer must
            // not wind up on a tilt or vertical limit).
            (
                ta.thrust_n,
                [ta.roll_d, ta.pitch_d, yaw_d],
                nu1,
                ta.nu1_achieved,
            )
        } else {
            // Disarmed on the ground: zero thrust, level.
            (0.0, [0.0, 0.0, yaw_d], Vector3::zeros(), Vector3::zeros())
        };
        let thrust = if fault_nan { f64::NAN } else { thrust };
        let msg = AttitudeSetpoint {
            thrust_n: thrust,
            euler_d_rad: euler_d,
            nu1_mps2: nu1_applied.into(),
            position_setpoint_m: sp.position_m.into(),
            velocity_setpoint_mps: sp.velocity_mps.into(),
            ..Default::default()
        };
        self.out.publish(msg, st.header.t_sample_ns, ctx.now_ns())?;
        if active {
            let state = ControllerHandover {
                mission_epoch_ns: t0,
                has_epoch: 1,
                last_output: [thrust, euler_d[0], euler_d[1], euler_d[2], 0.0, 0.0],
                ..Default::default()
            };
            // On the ground (disarmed) the ramps wait for the flight.
            self.handover
                .publish(ctx, state, &nu1, st.header.t_sample_ns, armed)?;
        }
        Ok(())
    }
}
