//! plant-sim: the simulated vehicle. Reads rotor commands, integrates the 6-DoF rigid body of the
//! hex-rotor with its arm (RK4, 1 kHz), and publishes IMU, delayed motion capture, joint states and
//! ground truth. In lockstep it is the clock master. It also records the evaluation (ground truth
//! against setpoint and estimate) for the run's summary; nothing it evaluates feeds back.

mod actuators;
mod physics;

use aerograsp_bus::Topic;
use aerograsp_bus::{Publisher, Subscriber};
use aerograsp_control::{
    euler_from_quaternion, quaternion_from_wxyz, wrap_angle, wxyz_from_quaternion,
};
use aerograsp_metrics::{ErrorPoint, ErrorRecorder};
use aerograsp_runtime::{Cycle, LoopExit, ServiceArgs, ServiceContext};
use aerograsp_samples::*;
use anyhow::{Context, Result};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

pub use physics::{Plant, PlantConfig};

/// Evaluation points per second.
pub(crate) const EVAL_RATE_HZ: u64 = 100;

struct Ports {
    imu: Publisher<ImuSample>,
    mocap: Publisher<MocapPose>,
    joints: Publisher<JointState>,
    truth: Publisher<GroundTruth>,
    rotor_cmd: Subscriber<RotorCommand>,
    joint_cmd: Subscriber<JointCommand>,
    target: Publisher<TargetPose>,
    state: Subscriber<VehicleState>,
    arm_status: Subscriber<ArmStatus>,
}

/// One trace point, kept compact (no allocation while flying; converted at the end).
#[derive(Clone, Copy)]
struct TracePoint {
    t_s: f64,
    position_error_m: [f64; 3],
    yaw_error_rad: f64,
    wind_mps: [f64; 3],
    target_body_m: [f64; 3],
    target_in_workspace: bool,
    phase: u32,
    held: bool,
}

/// Ground truth kept briefly so an estimate can be compared at its own sample time.
#[derive(Clone, Copy, Default)]
struct TruthAt {
    t_ns: u64,
    position: Vector3<f64>,
    velocity: Vector3<f64>,
    attitude: UnitQuaternion<f64>,
}

pub fn run(args: ServiceArgs) -> Result<()> {
    let mut ctx = ServiceContext::start(args)?;
    let ens = ctx.ensemble.clone();
    let mut cfg = PlantConfig::from_ensemble(&ens)?;
    cfg.seed = ctx.args.seed;
    let mut plant = Plant::new(cfg.clone())?;
    let mut ports = Ports {
        imu: ctx.bus.publisher()?,
        mocap: ctx.bus.publisher()?,
        joints: ctx.bus.publisher()?,
        truth: ctx.bus.publisher()?,
        rotor_cmd: ctx.bus.subscriber()?,
        joint_cmd: ctx.bus.subscriber()?,
        target: ctx.bus.publisher()?,
        state: ctx.bus.subscriber()?,
        arm_status: ctx.bus.subscriber()?,
    };
    let record_trace = ens.scenario.record_trace;
    let omega = ens.arm_ctl.workspace;
    let mut trace: Vec<TracePoint> = if record_trace {
        Vec::with_capacity((ctx.args.duration_s.max(1.0) * EVAL_RATE_HZ as f64) as usize + 16)
    } else {
        Vec::new()
    };
    let hop_cmd = ctx.register_hop(RotorCommand::NAME);
    let hop_joint_cmd = ctx.register_hop(JointCommand::NAME);
    let mut rng = ChaCha8Rng::seed_from_u64(ctx.args.seed);
    let noise6 = |rng: &mut ChaCha8Rng, on: bool| -> [f64; 6] {
        let mut n = [0.0; 6];
        if on {
            for v in &mut n {
                *v = rng.sample(StandardNormal);
            }
        }
        n
    };
    let noise_on = ens.sensors.noise;
    let dt_ns = ens.physics_dt_ns();
    let imu_period = (1e9 / ens.sensors.imu_rate_hz).round() as u64;
    let mocap_period = (1e9 / ens.sensors.mocap_rate_hz).round() as u64;
    let eval_period = 1_000_000_000 / EVAL_RATE_HZ;
    let max_cmd_age = (ens.control.max_input_age_ms * 1e6) as u64;
    let window_s = ens.scenario.hover_window_s;
    let mut recorder = ErrorRecorder::new((window_s * EVAL_RATE_HZ as f64) as usize + 1);
    let trajectory = ens.scenario.takeoff();
    let hover_yaw = ens.scenario.hover_yaw_rad;
    let mut truth_ring = [TruthAt::default(); 128];
    let mut rejects = RejectCounters::default();
    let mut epoch: Option<u64> = None;
    let mut next_imu = 0u64;
    let mut next_mocap = 0u64;
    let mut next_eval = 0u64;
    let mut last_now = 0u64;
    let mut guard = actuators::ActuatorGuard::new(&ens, ctx.index)?;

    let mut step = |ctx: &mut ServiceContext, cycle: &Cycle| -> Result<()> {
        // Mission time starts at the first cycle (the supervisor's go).
        // Physics and sensor stamps run on the scheduled grid: a sample represents the instant the
        // physics was advanced to, whenever the host got round to publishing it (equals the
        // sim time in lockstep).
        let t0 = *epoch.get_or_insert(cycle.scheduled_ns);
        let t = cycle.scheduled_ns - t0;
        last_now = t;
        // 1. The newest valid rotor command (from the previous tick in lockstep).
        let mut newest = None;
        let mut fresh = [0u64; 8];
        let mut n_fresh = 0;
        ctx.drain(&mut ports.rotor_cmd, hop_cmd, |c| {
            newest = Some(*c);
            if n_fresh < fresh.len() {
                // Sensor sample (IMU t_sample, carried down the chain) to actuator command.
                fresh[n_fresh] = c.header.t_publish_ns.saturating_sub(c.header.t_sample_ns);
                n_fresh += 1;
            }
        })?;
        for latency in &fresh[..n_fresh] {
            ctx.record_end_to_end(*latency);
        }
        if let Some(table) = ctx.roster() {
            guard.observe(table, t, t0);
        }
        if let Some(cmd) = newest {
            match cmd.validate(cycle.now_ns, max_cmd_age) {
                Ok(()) if guard.phase() != aerograsp_control::FailsafePhase::Landed => {
                    plant.set_rotor_command(&cmd.rotor_speed_radps, t);
                    guard.command(t);
                }
                Ok(()) => {} // Landed by the fail-safe: stays disarmed.
                Err(r) => rejects.count(r),
            }
        }
        guard.failsafe(&mut plant, t);
        if let Some(jc) = ctx.latest(&mut ports.joint_cmd, hop_joint_cmd)? {
            match jc.validate(cycle.now_ns, max_cmd_age) {
                Ok(()) => plant.set_joint_command(&jc.velocity_radps, jc.gripper_close != 0),
                // A stale or bad arm command stops the joints (and keeps the gripper as it is).
                Err(r) => {
                    rejects.count(r);
                    plant.set_joint_command(&[0.0; 7], plant.gripper_opening_m() < 0.1);
                }
            }
        }
        // 2. Physics up to now.
        plant.advance_to(t)?;
        // 3. Sensors due now.
        let now = cycle.scheduled_ns;
        // Sensors are due on the shared clock's grid (not on mission time), so that in real time
        // the consumers' phase offsets put them just after the samples they read.
        let grid = cycle.scheduled_ns;
        if grid >= next_imu {
            let r = plant.imu(&noise6(&mut rng, noise_on));
            let s = ImuSample {
                specific_force_mps2: r.specific_force_mps2.into(),
                body_rate_radps: r.body_rate_radps.into(),
                ..Default::default()
            };
            ports.imu.publish(s, now, ctx.now_ns())?;
            next_imu = (grid / imu_period + 1) * imu_period;
        }
        if grid >= next_mocap {
            let n = noise6(&mut rng, noise_on);
            plant.take_mocap(now, &n);
            next_mocap = (grid / mocap_period + 1) * mocap_period;
        }
        while let Some(p) = plant.deliver_mocap(now) {
            let s = MocapPose {
                position_m: p.position_m.into(),
                attitude_wxyz: wxyz_from_quaternion(&p.attitude),
                ..Default::default()
            };
            ports.mocap.publish(s, p.t_sample_ns, ctx.now_ns())?;
        }
        // Ground truth at O, kept for the estimate comparison.
        let truth = plant.truth();
        truth_ring[((t / dt_ns) % truth_ring.len() as u64) as usize] = TruthAt {
            t_ns: now,
            position: truth.position_o,
            velocity: truth.velocity_o,
            attitude: truth.attitude,
        };
        if grid >= next_eval {
            next_eval = (grid / eval_period + 1) * eval_period;
            let gt = GroundTruth {
                position_m: truth.position_o.into(),
                velocity_mps: truth.velocity_o.into(),
                attitude_wxyz: wxyz_from_quaternion(&truth.attitude),
                body_rate_radps: truth.body_rate.into(),
                rotor_speed_radps: truth.rotor_speed,
                com_offset_m: truth.r_oc.into(),
                wind_mps: truth.wind.into(),
                ..Default::default()
            };
            ports.truth.publish(gt, now, ctx.now_ns())?;
            let mut js = JointState {
                position_rad: plant.joint_angles(),
                velocity_radps: plant.joint_velocities(),
                gripper_opening_m: plant.gripper_opening_m(),
                ..Default::default()
            };
            let jn = noise6(&mut rng, noise_on);
            for (i, q) in js.position_rad.iter_mut().enumerate() {
                *q += jn[i % 6] * ens.sensors.joint_noise_std_rad;
            }
            ports.joints.publish(js, now, ctx.now_ns())?;
            if let Some(target) = plant.target() {
                let tp = TargetPose {
                    position_m: target.position_m.into(),
                    held: target.held as u32,
                    ..Default::default()
                };
                ports.target.publish(tp, now, ctx.now_ns())?;
            }
            // Evaluation point.
            let t_s = t as f64 / 1e9;
            let sp = trajectory.at(t_s);
            let e = truth.position_o - sp.position_m;
            let yaw = euler_from_quaternion(&truth.attitude)[2];
            let mut point = ErrorPoint {
                t_s,
                position_error_m: e.into(),
                yaw_error_rad: wrap_angle(yaw - hover_yaw),
                ..Default::default()
            };
            if let Some(st) = ports.state.latest()?.copied() {
                let ts = st.header.t_sample_ns;
                let slot = truth_ring
                    [((ts.saturating_sub(t0) / dt_ns) % truth_ring.len() as u64) as usize];
                if slot.t_ns == ts && st.validate(now, 100_000_000).is_ok() {
                    let qe = quaternion_from_wxyz(&st.attitude_wxyz);
                    point.est_position_error_m =
                        (Vector3::from(st.position_m) - slot.position).into();
                    point.est_velocity_error_mps =
                        (Vector3::from(st.velocity_mps) - slot.velocity).into();
                    point.est_attitude_error_rad = (qe * slot.attitude.inverse()).angle();
                    point.has_estimate = true;
                }
            }
            guard.monitor.position_error(t_s, e.into());
            recorder.push(point);
            if record_trace && trace.len() < trace.capacity() {
                let (target_body, inside, held) = match plant.target() {
                    Some(tg) => {
                        let b = truth
                            .attitude
                            .inverse_transform_vector(&(tg.position_m - truth.position_o));
                        (b, omega.contains(&b), tg.held)
                    }
                    None => (Vector3::zeros(), false, false),
                };
                let phase = ports
                    .arm_status
                    .latest()?
                    .map(|a| a.phase)
                    .unwrap_or(arm_phase::IDLE);
                trace.push(TracePoint {
                    t_s,
                    position_error_m: e.into(),
                    yaw_error_rad: wrap_angle(yaw - hover_yaw),
                    wind_mps: truth.wind.into(),
                    target_body_m: target_body.into(),
                    target_in_workspace: inside,
                    phase,
                    held,
                });
            }
        }
        ctx.rejected_samples = rejects.total();
        Ok(())
    };

    let exit = match ctx.mode() {
        aerograsp_config::Mode::Lockstep => ctx.run_lockstep_master(&mut step)?,
        aerograsp_config::Mode::Realtime => {
            ctx.run_loop(&mut step)?;
            LoopExit::Stopped
        }
    };
    let end_s = last_now as f64 / 1e9;
    guard.monitor.finish(end_s);
    let summary = recorder.summary(end_s - window_s);
    let eval = serde_json::json!({
        "sim_seconds": end_s,
        "hover": summary,
        "rotor_commands_rejected": rejects.total(),
        "transitions": guard.monitor.reports(),
        "actuator": {
            "missed_cycles": guard.monitor.missed_total,
            "max_command_gap_ms": guard.monitor.max_gap_s * 1e3,
        },
        "failsafe": guard.failsafe_report(),
    });
    let path = ctx.args.run_dir.join("evaluation.json");
    std::fs::write(&path, serde_json::to_string_pretty(&eval)?)
        .with_context(|| format!("writing {}", path.display()))?;
    if record_trace {
        write_trace(&ctx, &trace, plant.fan_cycles())?;
    }
    if exit == LoopExit::Finished {
        ctx.idle_until_stopped(last_now)?;
        ctx.finish()?;
    }
    Ok(())
}

/// Write the flight trace (`aerograsp experiment` reads it) and the fan-cycle count.
fn write_trace(ctx: &ServiceContext, points: &[TracePoint], fan_cycles: u64) -> Result<()> {
    use aerograsp_experiment::{Trace, TraceInfo, TraceSample};
    let ens = &ctx.ensemble;
    let axis = ens.wind.fan.axis_deg.to_radians();
    let info = TraceInfo {
        af: ens.control.af,
        seed: ctx.args.seed,
        latency_ms: ens.sensors.mocap_latency_ms,
        wind_axis: [axis.cos(), axis.sin(), 0.0],
    };
    let mut trace = Trace::new(info);
    trace.samples = points
        .iter()
        .map(|p| TraceSample {
            t_s: p.t_s,
            position_error_m: p.position_error_m,
            yaw_error_rad: p.yaw_error_rad,
            wind_mps: p.wind_mps,
            target_body_m: p.target_body_m,
            target_in_workspace: p.target_in_workspace,
            grasp_phase: arm_phase::name(p.phase).to_string(),
            held: p.held,
        })
        .collect();
    let path = ctx.args.run_dir.join("trace.jsonl");
    trace
        .save(&path)
        .map_err(|e| anyhow::anyhow!("writing {}: {e}", path.display()))?;
    let meta = serde_json::json!({ "fan_cycles": fan_cycles });
    std::fs::write(ctx.args.run_dir.join("trace-meta.json"), meta.to_string())?;
    Ok(())
}
