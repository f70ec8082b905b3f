//! wind-observer: estimates the wind disturbance of both loops from the vehicle state and the
//! virtual inputs ν the controllers applied, and publishes the acceleration-feedback terms
//! ν1af = Q(s)·Δ̂_t and ν2af = Q(s)·Δ̂_r (paper eqs. 27–29, latency-matched form of MODEL.md §3).
//! The translational observer steps on the 100 Hz grid, the rotational one every cycle.

use aerograsp_bus::Publisher;
use aerograsp_disturbance::DisturbanceObserver;
use aerograsp_runtime::{Cycle, Input, Service, ServiceArgs, ServiceContext};
use aerograsp_samples::*;
use anyhow::{anyhow, Result};
use nalgebra::Vector3;

pub fn run(args: ServiceArgs) -> Result<()> {
    aerograsp_runtime::run::<WindObserver>(args)
}

pub struct WindObserver {
    state: Input<VehicleState>,
    /// The ν1 the position loop applied (AF included).
    setpoint: Input<AttitudeSetpoint>,
    /// The ν2 the attitude loop applied (AF included).
    rotor: Input<RotorCommand>,
    out: Publisher<DisturbanceEstimate>,
    translational: DisturbanceObserver,
    rotational: DisturbanceObserver,
    trans_period_ns: u64,
    next_translational_ns: u64,
    /// The translational term, held between its 100 Hz steps.
    nu1_af: Vector3<f64>,
}

impl Service for WindObserver {
    fn start(ctx: &mut ServiceContext) -> Result<Self> {
        let cfg = ctx.ensemble.observer.clone();
        let translational = DisturbanceObserver::new(&cfg.translational)
            .map_err(|e| anyhow!("observer.translational: {e}"))?;
        let rotational = DisturbanceObserver::new(&cfg.rotational)
            .map_err(|e| anyhow!("observer.rotational: {e}"))?;
        let max_age = ctx.max_input_age_ns();
        Ok(Self {
            state: Input::new(ctx, max_age)?,
            setpoint: Input::new(ctx, max_age)?,
            rotor: Input::new(ctx, max_age)?,
            out: ctx.bus.publisher()?,
            translational,
            rotational,
            trans_period_ns: (cfg.translational.kalman.dt_s * 1e9).round() as u64,
            next_translational_ns: 0,
            nu1_af: Vector3::zeros(),
        })
    }

    fn step(&mut self, ctx: &mut ServiceContext, cycle: &Cycle) -> Result<()> {
        let now = cycle.now_ns;
        let Some(st) = ctx.fresh(&mut self.state, now)? else {
            return Ok(());
        };
        // The ν actually applied (AF included); zero until the controllers run (on the ground)
        // or while theirs is refused.
        let nu1 = ctx
            .fresh(&mut self.setpoint, now)?
            .map_or(Vector3::zeros(), |sp| Vector3::from(sp.nu1_mps2));
        let nu2 = ctx
            .fresh(&mut self.rotor, now)?
            .map_or(Vector3::zeros(), |rc| Vector3::from(rc.nu2_radps2));
        if cycle.scheduled_ns >= self.next_translational_ns {
            let p = self.trans_period_ns;
            self.next_translational_ns = (cycle.scheduled_ns / p + 1) * p;
            self.nu1_af = self.translational.step(Vector3::from(st.velocity_mps), nu1);
        }
        let nu2_af = self
            .rotational
            .step(Vector3::from(st.euler_rate_radps), nu2);
        let msg = DisturbanceEstimate {
            nu1_af_mps2: self.nu1_af.into(),
            nu2_af_radps2: nu2_af.into(),
            ..Default::default()
        };
        self.out.publish(msg, st.header.t_sample_ns, ctx.now_ns())?;
        Ok(())
    }
}
