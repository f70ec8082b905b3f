//! attitude-ctl (500 Hz): the paper's inner loop. Attitude error → ν2 = Φ̈_d − K x (H∞ gains) →
//! body torque by feedback linearisation (13) with the arm's CoM offset → rotor speeds through
//! the mixer's pseudo-inverse with saturation handling (yaw given up first).
//!
//! Every generation publishes its rotor command; consumers use the one in control. A generation
//! not in control (a standby, or a swap's incoming one) tracks the active one's handover so that
//! its first command after a flip continues the old one's (bumpless).

use aerograsp_bus::Publisher;
use aerograsp_config::Fault;
use aerograsp_control::{achieved_nu2, attitude_law, feedback_linearisation, AttitudeGains};
use aerograsp_models::arm::{mass_properties, JointVector, MassProperties};
use aerograsp_models::mixer::omega_from_omega_sq;
use aerograsp_models::{Mixer, VehicleParams};
use aerograsp_runtime::af::Feedback;
use aerograsp_runtime::{Cycle, Handover, Input, Service, ServiceArgs, ServiceContext};
use aerograsp_samples::*;
use anyhow::{anyhow, Result};
use nalgebra::{Vector3, Vector4};

pub fn run(args: ServiceArgs) -> Result<()> {
    aerograsp_runtime::run::<AttitudeCtl>(args)
}

pub struct AttitudeCtl {
    state: Input<VehicleState>,
    /// arm-ctl's r_oc(q), preferred while it runs and is fresh.
    arm: Input<ArmStatus>,
    /// The wind-observer's ν2af (acceleration feedback).
    af: Feedback,
    setpoint: Input<AttitudeSetpoint>,
    /// Joint angles, for the inertia (and r_oc when arm-ctl's is not there).
    joints: Input<JointState>,
    out: Publisher<RotorCommand>,
    handover: Handover,
    gains: AttitudeGains,
    params: VehicleParams,
    mixer: Mixer,
    /// Rotor command while the thrust setpoint is zero (on the ground).
    idle: [f64; ROTORS],
    /// Mass properties at `last_q`, recomputed only when the arm moves.
    mp: MassProperties,
    last_q: JointVector,
}

impl Service for AttitudeCtl {
    fn start(ctx: &mut ServiceContext) -> Result<Self> {
        let ens = ctx.ensemble.clone();
        let g = ens.gains().rotation;
        let params = ens.vehicle.clone();
        let mixer = Mixer::new(&params).map_err(|e| anyhow!("vehicle parameters: {e}"))?;
        let gains = AttitudeGains {
            k_p: Vector3::from(g.k_p),
            k_d: Vector3::from(g.k_d),
        };
        let max_age = ctx.max_input_age_ns();
        let posture = JointVector::from(ens.scenario.arm_posture_rad);
        Ok(Self {
            state: Input::new(ctx, max_age)?,
            arm: Input::new(ctx, max_age)?,
            af: Feedback::rotational(ctx)?,
            setpoint: Input::new(ctx, max_age)?,
            // Joint angles move slowly: an older sample still gives the inertia.
            joints: Input::new(ctx, 10 * max_age)?,
            out: ctx.bus.publisher()?,
            handover: Handover::new(ctx, ens.control.af)?,
            gains,
            idle: [params.rotor_speed_min_radps; ROTORS],
            mp: mass_properties(&posture, &params),
            last_q: posture,
            params,
            mixer,
        })
    }

    fn step(&mut self, ctx: &mut ServiceContext, cycle: &Cycle) -> Result<()> {
        let now = cycle.now_ns;
        let active = ctx.is_active(now);
        let fault_nan = ctx.inject_fault(now) == Some(Fault::NanOutput);
        self.handover.begin(ctx, now, active)?;
        if let Some(js) = ctx.fresh(&mut self.joints, now)? {
            let q = JointVector::from(js.position_rad);
            // Mass properties change only when the arm moves.
            if (q - self.last_q).amax() > 1e-3 {
                self.mp = mass_properties(&q, &self.params);
                self.last_q = q;
            }
        }
        // arm-ctl's r_oc(q) when it runs and is fresh; the inertia comes from the joint angles.
        let mut r_oc = self.mp.r_oc_body_m;
        if let Some(a) = ctx.fresh(&mut self.arm, now)? {
            r_oc = Vector3::from(a.com_offset_m);
        }
        // State and setpoint are both read before either is judged; a refused state leaves the
        // setpoint unjudged, so a cycle counts at most one of them.
        let Some(st) = ctx.latest(&mut self.state)? else {
            return Ok(());
        };
        let Some(sp) = ctx.latest(&mut self.setpoint)? else {
            return Ok(());
        };
        if !ctx.check(&self.state, &st, now) || !ctx.check(&self.setpoint, &sp, now) {
            return Ok(());
        }
        let euler = Vector3::from(st.euler_rad);
        let euler_rate = Vector3::from(st.euler_rate_radps);
        // `nu2` the law's (the handover carries it, as position-ctl's its ν1), `nu2_applied`
        // what the rotors give (the observer's).
        let (rotors, nu2, nu2_applied, torque, saturated) = if sp.thrust_n <= 0.0 {
            (
                self.idle,
                Vector3::zeros(),
                Vector3::zeros(),
                Vector3::zeros(),
                false,
            )
        } else {
            let raw = attitude_law(
                &euler,
                &euler_rate,
                &Vector3::from(sp.euler_d_rad),
                &Vector3::zeros(),
                &Vector3::zeros(),
                &self.gains,
            );
            let nu2 =
                self.handover
                    .apply_with_af(ctx, &mut self.af, now, raw, st.header.t_sample_ns)?;
            let torque = feedback_linearisation(
                &nu2,
                &euler,
                &euler_rate,
                &Vector3::from(st.body_rate_radps),
                &self.mp.inertia_about_c_kgm2,
                &r_oc,
                sp.thrust_n,
            );
            let asked = Vector4::new(sp.thrust_n, torque.x, torque.y, torque.z);
            let alloc = self.mixer.allocate(&asked);
            // The ν2 reported as applied is the one the clamped rotors give: the disturbance
            // observer must not read the mixer's saturation as a disturbance (it winds up).
            let applied = if alloc.saturated {
                achieved_nu2(
                    &nu2,
                    &asked,
                    &self.mixer.wrench(&alloc.omega_sq),
                    &euler,
                    &self.mp.inertia_about_c_kgm2,
                    &r_oc,
                )
            } else {
                nu2
            };
            (
                omega_from_omega_sq(&alloc.omega_sq),
                nu2,
                applied,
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
            nu2_radps2: nu2_applied.into(),
            thrust_n: sp.thrust_n,
            torque_nm: torque.into(),
            saturated: saturated as u32,
            ..Default::default()
        };
        self.out.publish(msg, st.header.t_sample_ns, ctx.now_ns())?;
        if active {
            let mut last_output = [0.0; 6];
            last_output.copy_from_slice(&rotors[..6]);
            let state = ControllerHandover {
                last_output,
                ..Default::default()
            };
            self.handover
                .publish(ctx, state, &nu2, st.header.t_sample_ns, true)?;
        }
        Ok(())
    }
}
