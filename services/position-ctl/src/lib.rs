//! position-ctl (100 Hz): the paper's outer loop. Setpoint trajectory → error → ν1 = p̈_d − K x
//! (H∞ gains from the gains file) → collective thrust and desired roll/pitch by the corrected (12),
//! including the CoM-offset term c of the arm measured through its joint angles.
//!
//! A generation not in control tracks the active one's handover (mission epoch, AF weight, ν)
//! so that a swap or fail-over continues the trajectory and the output without a bump.

use aerograsp_bus::Topic;
use aerograsp_config::Fault;
use aerograsp_control::{
    com_acceleration_term, position_law, quaternion_from_wxyz, thrust_and_attitude, PositionGains,
};
use aerograsp_models::arm::{com_offset, JointVector};
use aerograsp_runtime::{Cycle, Handover, ServiceArgs, ServiceContext};
use aerograsp_samples::*;
use anyhow::Result;
use nalgebra::Vector3;

pub fn run(args: ServiceArgs) -> Result<()> {
    let mut ctx = ServiceContext::start(args)?;
    let ens = ctx.ensemble.clone();
    let g = ens.gains().translation;
    let gains = PositionGains {
        k_p: Vector3::from(g.k_p),
        k_d: Vector3::from(g.k_d),
    };
    let params = ens.vehicle.clone();
    let mass = params.total_mass_kg();
    let gravity = params.gravity_mps2;
    let trajectory = ens.scenario.takeoff();
    let yaw_d = ens.scenario.hover_yaw_rad;
    let tilt_max = ens.control.tilt_max_rad;
    let max_age = (ens.control.max_input_age_ms * 1e6) as u64;
    let mut state_sub = ctx.bus.subscriber::<VehicleState>()?;
    let mut joints_sub = ctx.bus.subscriber::<JointState>()?;
    let mut out = ctx.bus.publisher::<AttitudeSetpoint>()?;
    let hop_state = ctx.register_hop(VehicleState::NAME);
    let mut arm_sub = ctx.bus.subscriber::<ArmStatus>()?;
    let hop_arm = ctx.register_hop(ArmStatus::NAME);
    let af = ens.control.af;
    let mut af_sub = ctx.bus.subscriber::<DisturbanceEstimate>()?;
    let hop_af = ctx.register_hop(DisturbanceEstimate::NAME);
    let hop_joints = ctx.register_hop(JointState::NAME);
    // Until a joint state arrives, the arm is assumed at the scenario posture.
    let mut r_oc = com_offset(&JointVector::from(ens.scenario.arm_posture_rad), &params);
    let mut rejects = RejectCounters::default();
    let mut epoch: Option<u64> = None;
    let mut handover = Handover::new(&mut ctx, af)?;

    ctx.run_loop(|ctx, cycle: &Cycle| {
        let now = cycle.now_ns;
        let active = ctx.is_active(now);
        let fault_nan = ctx.inject_fault(now) == Some(Fault::NanOutput);
        let tracking = handover.begin(ctx, now, active, max_age)?;
        if let Some(h) = &tracking {
            if h.has_epoch != 0 {
                epoch = Some(h.mission_epoch_ns);
            }
        }
        // The first generation starts the mission; a later one without a handover (a restart)
        // continues it from the supervisor's go.
        let t0 = match epoch {
            Some(t) => t,
            None => {
                let t = if ctx.generation() == 1 {
                    now
                } else {
                    ctx.go_epoch_ns()
                };
                *epoch.insert(t)
            }
        };
        let t_s = (now - t0) as f64 * 1e-9;
        if let Some(js) = ctx.latest(&mut joints_sub, hop_joints)? {
            match js.validate(now, 10 * max_age) {
                Ok(()) => r_oc = com_offset(&JointVector::from(js.position_rad), &params),
                Err(r) => rejects.count(r),
            }
        }
        // arm-ctl's r_oc(q) when it runs and is fresh; otherwise r_oc from the joint angles.
        if let Some(a) = ctx.latest(&mut arm_sub, hop_arm)? {
            match a.validate(now, max_age) {
                Ok(()) => r_oc = Vector3::from(a.com_offset_m),
                Err(r) => rejects.count(r),
            }
        }
        let Some(st) = ctx.latest(&mut state_sub, hop_state)? else {
            return Ok(());
        };
        if let Err(r) = st.validate(now, max_age) {
            rejects.count(r);
            ctx.rejected_samples = rejects.total();
            return Ok(());
        }
        let sp = trajectory.at(t_s);
        let p = Vector3::from(st.position_m);
        let v = Vector3::from(st.velocity_mps);
        let (thrust, euler_d, nu1) = if trajectory.armed(t_s) {
            let mut raw = position_law(
                &(p - sp.position_m),
                &(v - sp.velocity_mps),
                &sp.accel_mps2,
                &gains,
            );
            // Acceleration feedback (the paper's AF): add Q(s)·Δ̂ when it is on and fresh,
            // weighted (it ramps after a swap that switches it).
            let af_weight = handover.bumpless.af_weight;
            if af_weight > 0.0 {
                match ctx.latest(&mut af_sub, hop_af)? {
                    Some(d) => match d.validate(now, max_age) {
                        Ok(()) => raw += af_weight * Vector3::from(d.nu1_af_mps2),
                        Err(r) => rejects.count(r),
                    },
                    None => rejects.count(Reject::NeverWritten),
                }
            }
            let nu1 = handover.apply(tracking.as_ref(), &raw, st.header.t_sample_ns);
            let att = quaternion_from_wxyz(&st.attitude_wxyz);
            // ω̇ is not measured; at hover the term is dominated by ω×(ω×r).
            let c = com_acceleration_term(
                &r_oc,
                &att,
                &Vector3::from(st.body_rate_radps),
                &Vector3::zeros(),
            );
            let ta = thrust_and_attitude(&nu1, yaw_d, &c, mass, gravity, tilt_max);
            (ta.thrust_n, [ta.roll_d, ta.pitch_d, yaw_d], nu1)
        } else {
            // Disarmed on the ground: zero thrust, level.
            (0.0, [0.0, 0.0, yaw_d], Vector3::zeros())
        };
        let thrust = if fault_nan { f64::NAN } else { thrust };
        let msg = AttitudeSetpoint {
            thrust_n: thrust,
            euler_d_rad: euler_d,
            nu1_mps2: nu1.into(),
            position_setpoint_m: sp.position_m.into(),
            velocity_setpoint_mps: sp.velocity_mps.into(),
            ..Default::default()
        };
        out.publish(msg, st.header.t_sample_ns, ctx.now_ns())?;
        if active {
            let state = ControllerHandover {
                mission_epoch_ns: t0,
                has_epoch: 1,
                last_output: [thrust, euler_d[0], euler_d[1], euler_d[2], 0.0, 0.0],
                ..Default::default()
            };
            // On the ground (disarmed) the ramps wait for the flight.
            let armed = trajectory.armed(t_s);
            handover.publish(ctx, state, &nu1, st.header.t_sample_ns, armed)?;
        }
        ctx.rejected_samples = rejects.total();
        Ok(())
    })
}
