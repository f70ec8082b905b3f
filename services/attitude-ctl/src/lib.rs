//! attitude-ctl (500 Hz): the paper's inner loop. Attitude error → ν2 = Φ̈_d − K x (H∞ gains) →
//! body torque by feedback linearisation (13) with the arm's CoM offset → rotor speeds through
//! the mixer's pseudo-inverse with saturation handling (yaw given up first).
//!
//! Every generation publishes its rotor command; consumers use the one in control. A generation
//! not in control (a standby, or a swap's incoming one) tracks the active one's handover so that
//! its first command after a flip continues the old one's (bumpless).

use aerograsp_bus::Topic;
use aerograsp_config::Fault;
use aerograsp_control::{attitude_law, feedback_linearisation, AttitudeGains};
use aerograsp_models::arm::{mass_properties, JointVector};
use aerograsp_models::mixer::omega_from_omega_sq;
use aerograsp_models::Mixer;
use aerograsp_runtime::{Cycle, Handover, ServiceArgs, ServiceContext};
use aerograsp_samples::*;
use anyhow::{anyhow, Result};
use nalgebra::{Vector3, Vector4};

pub fn run(args: ServiceArgs) -> Result<()> {
    let mut ctx = ServiceContext::start(args)?;
    let ens = ctx.ensemble.clone();
    let g = ens.gains().rotation;
    let gains = AttitudeGains {
        k_p: Vector3::from(g.k_p),
        k_d: Vector3::from(g.k_d),
    };
    let params = ens.vehicle.clone();
    let mixer = Mixer::new(&params).map_err(|e| anyhow!("vehicle parameters: {e}"))?;
    let idle = [params.rotor_speed_min_radps; ROTORS];
    let max_age = (ens.control.max_input_age_ms * 1e6) as u64;
    let mut state_sub = ctx.bus.subscriber::<VehicleState>()?;
    let mut setpoint_sub = ctx.bus.subscriber::<AttitudeSetpoint>()?;
    let mut joints_sub = ctx.bus.subscriber::<JointState>()?;
    let mut out = ctx.bus.publisher::<RotorCommand>()?;
    let hop_state = ctx.register_hop(VehicleState::NAME);
    let mut arm_sub = ctx.bus.subscriber::<ArmStatus>()?;
    let hop_arm = ctx.register_hop(ArmStatus::NAME);
    let af = ens.control.af;
    let mut af_sub = ctx.bus.subscriber::<DisturbanceEstimate>()?;
    let hop_af = ctx.register_hop(DisturbanceEstimate::NAME);
    let hop_setpoint = ctx.register_hop(AttitudeSetpoint::NAME);
    let hop_joints = ctx.register_hop(JointState::NAME);
    let posture = JointVector::from(ens.scenario.arm_posture_rad);
    let mut mp = mass_properties(&posture, &params);
    let mut last_q = posture;
    let mut rejects = RejectCounters::default();
    let mut handover = Handover::new(&mut ctx, af)?;

    ctx.run_loop(|ctx, cycle: &Cycle| {
        let now = cycle.now_ns;
        let active = ctx.is_active(now);
        let fault_nan = ctx.inject_fault(now) == Some(Fault::NanOutput);
        let tracking = handover.begin(ctx, now, active, max_age)?;
        if let Some(js) = ctx.latest(&mut joints_sub, hop_joints)? {
            match js.validate(now, 10 * max_age) {
                Ok(()) => {
                    let q = JointVector::from(js.position_rad);
                    // Mass properties change only when the arm moves.
                    if (q - last_q).amax() > 1e-3 {
                        mp = mass_properties(&q, &params);
                        last_q = q;
                    }
                }
                Err(r) => rejects.count(r),
            }
        }
        // arm-ctl's r_oc(q) when it runs and is fresh; the inertia comes from the joint angles.
        let mut r_oc = mp.r_oc_body_m;
        if let Some(a) = ctx.latest(&mut arm_sub, hop_arm)? {
            match a.validate(now, max_age) {
                Ok(()) => r_oc = Vector3::from(a.com_offset_m),
                Err(r) => rejects.count(r),
            }
        }
        let Some(st) = ctx.latest(&mut state_sub, hop_state)? else {
            return Ok(());
        };
        let Some(sp) = ctx.latest(&mut setpoint_sub, hop_setpoint)? else {
            return Ok(());
        };
        if let Err(r) = st.validate(now, max_age) {
            rejects.count(r);
            ctx.rejected_samples = rejects.total();
            return Ok(());
        }
        if let Err(r) = sp.validate(now, max_age) {
            rejects.count(r);
            ctx.rejected_samples = rejects.total();
            return Ok(());
        }
        let euler = Vector3::from(st.euler_rad);
        let euler_rate = Vector3::from(st.euler_rate_radps);
        let (rotors, nu2, torque, saturated) = if sp.thrust_n <= 0.0 {
            (idle, Vector3::zeros(), Vector3::zeros(), false)
        } else {
            let mut raw = attitude_law(
                &euler,
                &euler_rate,
                &Vector3::from(sp.euler_d_rad),
                &Vector3::zeros(),
                &Vector3::zeros(),
                &gains,
            );
            // AF weighted: 1 when on, ramping after a swap that switches it.
            let af_weight = handover.bumpless.af_weight;
            if af_weight > 0.0 {
                match ctx.latest(&mut af_sub, hop_af)? {
                    Some(d) => match d.validate(now, max_age) {
                        Ok(()) => raw += af_weight * Vector3::from(d.nu2_af_radps2),
                        Err(r) => rejects.count(r),
                    },
                    None => rejects.count(Reject::NeverWritten),
                }
            }
            let nu2 = handover.apply(tracking.as_ref(), &raw, st.header.t_sample_ns);
            let torque = feedback_linearisation(
                &nu2,
                &euler,
                &euler_rate,
                &Vector3::from(st.body_rate_radps),
                &mp.inertia_about_c_kgm2,
                &r_oc,
                sp.thrust_n,
            );
            let alloc = mixer.allocate(&Vector4::new(sp.thrust_n, torque.x, torque.y, torque.z));
            (
                omega_from_omega_sq(&alloc.omega_sq),
                nu2,
                torque,
                alloc.saturated,
            )
        };
        let rotors = if fault_nan {
            [f64::NAN; ROTORS]
        } else {
            rotors
        };
        let msg = RotorCommand {
            rotor_speed_radps: rotors,
            nu2_radps2: nu2.into(),
            thrust_n: sp.thrust_n,
            torque_nm: torque.into(),
            saturated: saturated as u32,
            ..Default::default()
        };
        out.publish(msg, st.header.t_sample_ns, ctx.now_ns())?;
        if active {
            let mut last_output = [0.0; 6];
            last_output.copy_from_slice(&rotors[..6]);
            let state = ControllerHandover {
                last_output,
                ..Default::default()
            };
            handover.publish(ctx, state, &nu2, st.header.t_sample_ns, true)?;
        }
        ctx.rejected_samples = rejects.total();
        Ok(())
    })
}
