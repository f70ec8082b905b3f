//! state-estimator: fuses every IMU sample and every (late) motion-capture pose in an error-state
//! Kalman filter and publishes the vehicle state the controllers fly on. Never reads ground truth.

use aerograsp_bus::Publisher;
use aerograsp_control::{
    euler_from_quaternion, euler_rate_from_body_rate, quaternion_from_wxyz, wxyz_from_quaternion,
};
use aerograsp_estimation::Eskf;
use aerograsp_runtime::{Cycle, Input, Service, ServiceArgs, ServiceContext};
use aerograsp_samples::*;
use anyhow::{anyhow, Result};
use nalgebra::Vector3;

/// A motion-capture pose may legitimately be 100 ms late.
const MAX_AGE_NS: u64 = 200_000_000;
/// Samples of one topic taken per cycle (more arrive only after a stall; the rest are dropped).
const BURST: usize = 16;

pub fn run(args: ServiceArgs) -> Result<()> {
    aerograsp_runtime::run::<StateEstimator>(args)
}

pub struct StateEstimator {
    imu: Input<ImuSample>,
    mocap: Input<MocapPose>,
    state_pub: Publisher<VehicleState>,
    eskf: Eskf,
    /// The newest IMU sample fused (its specific force goes into the published state).
    last_imu: Option<ImuSample>,
}

impl Service for StateEstimator {
    fn start(ctx: &mut ServiceContext) -> Result<Self> {
        Ok(Self {
            imu: Input::new(ctx, MAX_AGE_NS)?,
            mocap: Input::new(ctx, MAX_AGE_NS)?,
            state_pub: ctx.bus.publisher()?,
            eskf: Eskf::new(ctx.ensemble.estimator.clone()).map_err(|e| anyhow!("{e}"))?,
            last_imu: None,
        })
    }

    fn step(&mut self, ctx: &mut ServiceContext, cycle: &Cycle) -> Result<()> {
        let now = cycle.now_ns;
        // Poses first so that a pose taken before the newest IMU sample is fused in order.
        let poses = take_burst(ctx, &mut self.mocap)?;
        let imus = take_burst(ctx, &mut self.imu)?;
        for s in imus.samples() {
            if !ctx.check(&self.imu, s, now) {
                continue;
            }
            // Before initialisation the filter keeps the samples and replays them on initialise.
            self.eskf.predict(
                s.header.t_sample_ns,
                Vector3::from(s.specific_force_mps2),
                Vector3::from(s.body_rate_radps),
            );
            self.last_imu = Some(*s);
        }
        for p in poses.samples() {
            if !ctx.check(&self.mocap, p, now) {
                continue;
            }
            let q = quaternion_from_wxyz(&p.attitude_wxyz);
            let pos = Vector3::from(p.position_m);
            if !self.eskf.is_initialised() {
                // Start from the first pose at the time it was taken; the filter replays the
                // IMU samples since, so the next pose fuses in order.
                self.eskf.initialise(p.header.t_sample_ns, pos, q);
                continue;
            }
            // A pose the filter does not fuse is counted by the filter (rejected_count).
            self.eskf.fuse_pose(p.header.t_sample_ns, pos, q);
        }
        ctx.set_law_rejects(self.eskf.rejected_count());
        if !self.eskf.is_initialised() {
            return Ok(());
        }
        let st = self.eskf.state();
        let euler = euler_from_quaternion(&st.attitude);
        let euler_rate =
            euler_rate_from_body_rate(&euler, &st.body_rate_radps).unwrap_or(Vector3::zeros());
        let f = self
            .last_imu
            .map(|s| Vector3::from(s.specific_force_mps2) - st.accel_bias)
            .unwrap_or(Vector3::zeros());
        let out = VehicleState {
            position_m: st.position_m.into(),
            velocity_mps: st.velocity_mps.into(),
            attitude_wxyz: wxyz_from_quaternion(&st.attitude),
            body_rate_radps: st.body_rate_radps.into(),
            euler_rad: euler.into(),
            euler_rate_radps: euler_rate.into(),
            position_std_m: st.position_std_m.into(),
            specific_force_mps2: f.into(),
            ..Default::default()
        };
        // t_sample is the IMU time the state refers to, carried down the chain.
        self.state_pub.publish(out, st.t_ns, ctx.now_ns())?;
        Ok(())
    }
}

/// The new samples of one cycle, in arrival order, in a fixed array (no allocation per cycle).
struct Burst<T> {
    items: [T; BURST],
    len: usize,
}

impl<T> Burst<T> {
    fn samples(&self) -> &[T] {
        &self.items[..self.len]
    }
}

fn take_burst<T: aerograsp_bus::Topic + Validate>(
    ctx: &mut ServiceContext,
    input: &mut Input<T>,
) -> Result<Burst<T>> {
    let mut burst = Burst {
        items: [T::default(); BURST],
        len: 0,
    };
    ctx.drain(input, |s| {
        if burst.len < BURST {
            burst.items[burst.len] = *s;
            burst.len += 1;
        }
    })?;
    Ok(burst)
}
