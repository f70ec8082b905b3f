//! plant-sim: the simulated vehicle. Reads rotor commands, integrates the 6-DoF rigid body of the
//! hex-rotor with its arm (RK4, 1 kHz), and publishes IMU, delayed motion capture, joint states and
//! ground truth. In lockstep it is the clock master. It also records the evaluation (ground truth
//! against setpoint and estimate) for the run's summary; nothing it evaluates feeds back.

mod actuators;
mod mavlink_face;
mod physics;

use aerograsp_bus::Publisher;
use aerograsp_control::{
    euler_from_quaternion, quaternion_from_wxyz, wrap_angle, wxyz_from_quaternion, FailsafePhase,
    TakeoffTrajectory,
};
use aerograsp_metrics::{ErrorPoint, ErrorRecorder, FlightEnvelope};
use aerograsp_runtime::{Counting, Cycle, Input, LoopExit, Service, ServiceArgs, ServiceContext};
use aerograsp_samples::*;
use anyhow::{Context, Result};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use physics::Truth;
pub use physics::{Plant, PlantConfig};

/// Evaluation points per second.
pub(crate) const EVAL_RATE_HZ: u64 = 100;

/// One trace point, kept compact (no allocation while flying; converted at the end).
#[derive(Clone, Copy, Default)]
struct TracePoint {
    t_s: f64,
    position_error_m: [f64; 3],
    yaw_error_rad: f64,
    wind_mps: [f64; 3],
    target_body_m: [f64; 3],
    target_in_workspace: bool,
    phase: u32,
    fail_reason: u32,
    held: bool,
    attitude_euler_rad: [f64; 3],
    joints_rad: [f64; 7],
}

/// Ground truth kept briefly so an estimate can be compared at its own sample time.
#[derive(Clone, Copy, Default)]
struct TruthAt {
    t_ns: u64,
    position: Vector3<f64>,
    velocity: Vector3<f64>,
    attitude: UnitQuaternion<f64>,
}

/// plant-sim's own entry: in lockstep it is the clock master, and after the loop it writes the
/// evaluation (and the trace) the supervisor's summary reads.
pub fn run(args: ServiceArgs) -> Result<()> {
    let mut ctx = ServiceContext::start(args)?;
    let mut sim = PlantSim::start(&mut ctx)?;
    let exit = match ctx.mode() {
        aerograsp_config::Mode::Lockstep => {
            ctx.run_lockstep_master(|ctx, cycle| sim.step(ctx, cycle))?
        }
        aerograsp_config::Mode::Realtime => {
            ctx.run_loop(|ctx, cycle| sim.step(ctx, cycle))?;
            LoopExit::Stopped
        }
    };
    sim.write_evaluation(&ctx)?;
    if exit == LoopExit::Finished {
        ctx.idle_until_stopped(sim.last_t_ns)?;
        ctx.finish()?;
    }
    Ok(())
}

pub struct PlantSim {
    plant: Plant,
    guard: actuators::ActuatorGuard,
    imu: Publisher<ImuSample>,
    mocap: Publisher<MocapPose>,
    joints: Publisher<JointState>,
    truth: Publisher<GroundTruth>,
    rotor_cmd: Input<RotorCommand>,
    joint_cmd: Input<JointCommand>,
    target: Publisher<TargetPose>,
    /// `target.sensed`: the target's pose goes through a motion-capture delay line, its noise
    /// from a stream of its own (switching it on leaves the vehicle's noise as it was).
    target_mocap: Option<(aerograsp_models::MocapModel, ChaCha8Rng)>,
    /// Read for the evaluation only (the estimate against ground truth, the grasp phase).
    /// Read for the evaluation only (never for control), but through the same identity checks:
    /// an impostor's estimate must not make the record look better or worse.
    state: Input<VehicleState>,
    arm_status: Input<ArmStatus>,
    rng: ChaCha8Rng,
    noise_on: bool,
    dt_ns: u64,
    imu_period_ns: u64,
    mocap_period_ns: u64,
    eval_period_ns: u64,
    next_imu_ns: u64,
    next_mocap_ns: u64,
    next_eval_ns: u64,
    trajectory: TakeoffTrajectory,
    hover_yaw_rad: f64,
    window_s: f64,
    recorder: ErrorRecorder,
    /// The flight's own verdict: position error and tilt from take-off on.
    envelope: FlightEnvelope,
    truth_ring: [TruthAt; 128],
    record_trace: bool,
    trace: Vec<TracePoint>,
    /// Mission epoch: the first cycle's scheduled time (the supervisor's go).
    epoch_ns: Option<u64>,
    /// Mission time of the newest cycle.
    last_t_ns: u64,
    /// `[mavlink_sim]`: the sensors and the rotors go over MAVLink instead of the bus.
    face: Option<mavlink_face::MavlinkFace>,
    /// `[mocap_udp_sim]`: the motion-capture poses go out as UDP datagrams.
    mocap_tx: Option<MocapSender>,
    /// A mocap-udp process supplies `mocap_pose`: plant-sim publishes none.
    mocap_from_udp: bool,
    /// A mavlink-bridge carries the vehicle's sensors: plant-sim publishes no IMU or poses on
    /// the bus (a simulated vehicle's samples beside a real autopilot's would be mixed).
    sensors_from_bridge: bool,
}

/// plant-sim as a motion-capture host: each pose as aerograsp's datagram, with the latency
/// since it was taken.
struct MocapSender {
    socket: std::net::UdpSocket,
    to: std::net::SocketAddr,
    body_id: u16,
    sequence: u64,
    sent: u64,
    send_errors: u64,
}

impl MocapSender {
    fn new(ens: &aerograsp_config::Ensemble) -> Result<Option<Self>> {
        let Some(cfg) = &ens.mocap_udp_sim else {
            return Ok(None);
        };
        let to = cfg.send_addr().map_err(|e| anyhow::anyhow!("{e}"))?;
        let any = if to.is_ipv4() { "0.0.0.0:0" } else { "[::]:0" };
        let socket = std::net::UdpSocket::bind(any).context("mocap_udp_sim: a UDP socket")?;
        socket.set_nonblocking(true)?;
        Ok(Some(Self {
            socket,
            to,
            body_id: cfg.body_id,
            sequence: 0,
            sent: 0,
            send_errors: 0,
        }))
    }

    fn send(&mut self, p: &aerograsp_models::PoseReading) {
        self.sequence += 1;
        let now = aerograsp_runtime::monotonic_ns();
        let d = aerograsp_mocap::PoseDatagram {
            body_id: self.body_id,
            sequence: self.sequence,
            latency_us: (now.saturating_sub(p.t_sample_ns) / 1000) as u32,
            position_m: p.position_m.into(),
            attitude_wxyz: wxyz_from_quaternion(&p.attitude),
        };
        match self.socket.send_to(&d.encode(), self.to) {
            Ok(_) => self.sent += 1,
            // Nobody listening yet, or a full buffer: lost as UDP loses it, counted.
            Err(_) => self.send_errors += 1,
        }
    }
}

impl Service for PlantSim {
    fn start(ctx: &mut ServiceContext) -> Result<Self> {
        let ens = ctx.ensemble.clone();
        let mut cfg = PlantConfig::from_ensemble(&ens)?;
        cfg.seed = ctx.args.seed;
        let plant = Plant::new(cfg)?;
        let max_cmd_age = ctx.max_input_age_ns();
        let record_trace = ens.scenario.record_trace;
        let trace = if record_trace {
            let points = (ctx.args.duration_s.max(1.0) * EVAL_RATE_HZ as f64) as usize + 16;
            let mut trace = Vec::with_capacity(points);
            // Written once now, so the loop never takes a page fault to grow into it and the
            // process's RSS is what it will be at the end (a soak sees it flat).
            trace.resize(points, TracePoint::default());
            trace.clear();
            trace
        } else {
            Vec::new()
        };
        let window_s = ens.scenario.hover_window_s;
        Ok(Self {
            plant,
            imu: ctx.bus.publisher()?,
            mocap: ctx.bus.publisher()?,
            joints: ctx.bus.publisher()?,
            truth: ctx.bus.publisher()?,
            rotor_cmd: Input::new(ctx, max_cmd_age)?,
            joint_cmd: Input::new(ctx, max_cmd_age)?,
            target: ctx.bus.publisher()?,
            target_mocap: ens.target.sensed.then(|| {
                let mut rng = ChaCha8Rng::seed_from_u64(ctx.args.seed);
                rng.set_stream(0x5441_5247);
                let seen = aerograsp_models::MocapModel::new(
                    ens.sensors.mocap_position_noise_std_m,
                    0.0,
                    (ens.sensors.mocap_latency_ms * 1e6).round() as u64,
                );
                (seen, rng)
            }),
            state: Input::new(ctx, u64::MAX)?.counting(Counting::Never),
            arm_status: Input::new(ctx, u64::MAX)?.counting(Counting::Never),
            rng: ChaCha8Rng::seed_from_u64(ctx.args.seed),
            noise_on: ens.sensors.noise,
            dt_ns: ens.physics_dt_ns(),
            imu_period_ns: (1e9 / ens.sensors.imu_rate_hz).round() as u64,
            mocap_period_ns: (1e9 / ens.sensors.mocap_rate_hz).round() as u64,
            eval_period_ns: 1_000_000_000 / EVAL_RATE_HZ,
            next_imu_ns: 0,
            next_mocap_ns: 0,
            next_eval_ns: 0,
            trajectory: ens.scenario.takeoff(),
            hover_yaw_rad: ens.scenario.hover_yaw_rad,
            window_s,
            recorder: ErrorRecorder::new((window_s * EVAL_RATE_HZ as f64) as usize + 1),
            envelope: FlightEnvelope::new(
                ens.scenario.takeoff_start_s,
                ens.flight.max_error_m,
                ens.control.tilt_max_rad,
            ),
            truth_ring: [TruthAt::default(); 128],
            record_trace,
            trace,
            epoch_ns: None,
            last_t_ns: 0,
            guard: actuators::ActuatorGuard::new(&ens, ctx.index)?,
            face: mavlink_face::MavlinkFace::new(&ens)?,
            mocap_tx: MocapSender::new(&ens)?,
            mocap_from_udp: ens.mocap_from_udp(),
            sensors_from_bridge: ens.sensors_from_bridge(),
        })
    }

    fn step(&mut self, ctx: &mut ServiceContext, cycle: &Cycle) -> Result<()> {
        // Mission time starts at the first cycle (the supervisor's go).
        // Physics and sensor stamps run on the scheduled grid: a sample represents the instant the
        // physics was advanced to, whenever the host got round to publishing it (equals the
        // sim time in lockstep).
        let t0 = *self.epoch_ns.get_or_insert(cycle.scheduled_ns);
        let t = cycle.scheduled_ns - t0;
        self.last_t_ns = t;
        // 1. The commands (from the previous tick in lockstep).
        self.apply_commands(ctx, cycle.now_ns, t, t0)?;
        // 2. Physics up to now.
        self.plant.advance_to(t)?;
        // 3. Sensors due now, on the shared clock's grid (not on mission time), so that in real
        // time the consumers' phase offsets put them just after the samples they read.
        self.publish_sensors(ctx, cycle.scheduled_ns, t)?;
        Ok(())
    }
}

impl PlantSim {
    /// The newest valid rotor command drives the rotors (unless the fail-safe landed); the
    /// fail-safe acts on the gap since; the newest joint command drives the arm.
    fn apply_commands(
        &mut self,
        ctx: &mut ServiceContext,
        now_ns: u64,
        t: u64,
        t0: u64,
    ) -> Result<()> {
        if let Some(face) = self.face.as_mut() {
            if let Some(table) = ctx.roster() {
                self.guard.observe(table, t, t0);
            }
            // An autopilot's side: its setpoints are the commands the fail-safe watches.
            if face.receive(now_ns, self.plant.is_landed()) {
                self.guard.command(t);
            }
            let landed = self.guard.phase() == FailsafePhase::Landed;
            if landed && face.armed() {
                face.disarm();
            }
            face.fly(&mut self.plant, t, t, landed);
            // Disarmed, the rotors stay stopped: the fail-safe flies only an armed vehicle.
            if face.armed() {
                self.guard.failsafe(&mut self.plant, t);
            }
            ctx.set_law_rejects(face.refused());
            return self.apply_joint_command(ctx, now_ns);
        }
        let mut newest = None;
        let mut fresh = [0u64; 8];
        let mut n_fresh = 0;
        ctx.drain(&mut self.rotor_cmd, |c| {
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
            self.guard.observe(table, t, t0);
        }
        if let Some(cmd) = newest {
            // Landed by the fail-safe: stays disarmed.
            if ctx.check(&self.rotor_cmd, &cmd, now_ns)
                && self.guard.phase() != FailsafePhase::Landed
            {
                self.plant.set_rotor_command(&cmd.rotor_speed_radps, t);
                self.guard.command(t);
            }
        }
        self.guard.failsafe(&mut self.plant, t);
        self.apply_joint_command(ctx, now_ns)
    }

    /// The newest joint command drives the arm; a stale or bad one stops it.
    fn apply_joint_command(&mut self, ctx: &mut ServiceContext, now_ns: u64) -> Result<()> {
        if let Some(jc) = ctx.latest(&mut self.joint_cmd)? {
            if ctx.check(&self.joint_cmd, &jc, now_ns) {
                self.plant
                    .set_joint_command(&jc.velocity_radps, jc.gripper_close != 0);
            } else {
                // A stale or bad arm command stops the joints (and keeps the gripper as it is).
                let keep_closed = self.plant.gripper_opening_m() < 0.1;
                self.plant.set_joint_command(&[0.0; 7], keep_closed);
            }
        }
        Ok(())
    }

    fn publish_sensors(&mut self, ctx: &mut ServiceContext, now: u64, t: u64) -> Result<()> {
        let grid = now;
        // The IMU sample is taken first (its noise drawn in the same order as ever) but
        // published last: it triggers the estimator, which then finds this tick's motion
        // capture already out, and on a CPU shared with the chain (`placement.realtime =
        // "chain"`) the plant's tick has nothing left to do when the estimator is woken.
        let mut imu_due = None;
        if grid >= self.next_imu_ns {
            let r = self.plant.imu(&noise6(&mut self.rng, self.noise_on));
            imu_due = Some(ImuSample {
                specific_force_mps2: r.specific_force_mps2.into(),
                body_rate_radps: r.body_rate_radps.into(),
                ..Default::default()
            });
            self.next_imu_ns = (grid / self.imu_period_ns + 1) * self.imu_period_ns;
            if let Some(face) = self.face.as_mut() {
                face.send_imu(grid, r.specific_force_mps2.into(), r.body_rate_radps.into());
                imu_due = None;
            }
        }
        if grid >= self.next_mocap_ns {
            let n = noise6(&mut self.rng, self.noise_on);
            self.plant.take_mocap(now, &n);
            self.next_mocap_ns = (grid / self.mocap_period_ns + 1) * self.mocap_period_ns;
        }
        while let Some(p) = self.plant.deliver_mocap(now) {
            if let Some(face) = self.face.as_mut() {
                face.send_pose(now, &p);
                continue;
            }
            if let Some(tx) = self.mocap_tx.as_mut() {
                tx.send(&p);
                continue;
            }
            if self.mocap_from_udp || self.sensors_from_bridge {
                continue;
            }
            let s = MocapPose {
                position_m: p.position_m.into(),
                attitude_wxyz: wxyz_from_quaternion(&p.attitude),
                ..Default::default()
            };
            self.mocap.publish(s, p.t_sample_ns, ctx.now_ns())?;
        }
        // Ground truth at O, kept for the estimate comparison.
        let truth = self.plant.truth();
        if let Some(face) = self.face.as_mut() {
            face.send_status(grid, &truth);
        }
        let ring = self.truth_ring.len() as u64;
        self.truth_ring[((t / self.dt_ns) % ring) as usize] = TruthAt {
            t_ns: now,
            position: truth.position_o,
            velocity: truth.velocity_o,
            attitude: truth.attitude,
        };
        if grid >= self.next_eval_ns {
            self.next_eval_ns = (grid / self.eval_period_ns + 1) * self.eval_period_ns;
            self.publish_slow(ctx, &truth, now)?;
            self.evaluate(ctx, &truth, now, t)?;
        }
        if let Some(s) = imu_due.filter(|_| !self.sensors_from_bridge) {
            self.imu.publish(s, now, ctx.now_ns())?;
        }
        Ok(())
    }

    /// Ground truth, joint states and the target, at the evaluation rate.
    fn publish_slow(&mut self, ctx: &mut ServiceContext, truth: &Truth, now: u64) -> Result<()> {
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
        self.truth.publish(gt, now, ctx.now_ns())?;
        let mut js = JointState {
            position_rad: self.plant.joint_angles(),
            velocity_radps: self.plant.joint_velocities(),
            gripper_opening_m: self.plant.gripper_opening_m(),
            ..Default::default()
        };
        let jn = noise6(&mut self.rng, self.noise_on);
        let joint_noise = ctx.ensemble.sensors.joint_noise_std_rad;
        for (i, q) in js.position_rad.iter_mut().enumerate() {
            *q += jn[i % 6] * joint_noise;
        }
        self.joints.publish(js, now, ctx.now_ns())?;
        if let Some(target) = self.plant.target() {
            // The plant's flag goes with every pose, for recordings; a sensing arm-ctl ignores it.
            let publisher = &mut self.target;
            let mut publish = |position: Vector3<f64>, t_sample_ns: u64| {
                let tp = TargetPose {
                    position_m: position.into(),
                    held: target.held as u32,
                    ..Default::default()
                };
                publisher.publish(tp, t_sample_ns, ctx.now_ns())
            };
            match self.target_mocap.as_mut() {
                // Sensed: seen as the vehicle is, late and noisy, stamped when it was seen.
                Some((seen, rng)) => {
                    let n = noise6(rng, self.noise_on);
                    seen.take(now, &target.position_m, &UnitQuaternion::identity(), &n);
                    while let Some(r) = seen.deliver(now) {
                        publish(r.position_m, r.t_sample_ns)?;
                    }
                }
                None => publish(target.position_m, now)?,
            }
        }
        Ok(())
    }

    /// One evaluation point: ground truth against the setpoint and (at its own sample time)
    /// the estimate; and a trace point when the scenario records one.
    fn evaluate(
        &mut self,
        ctx: &mut ServiceContext,
        truth: &Truth,
        now: u64,
        t: u64,
    ) -> Result<()> {
        let t0 = self.epoch_ns.unwrap_or(0);
        let t_s = t as f64 / 1e9;
        let sp = self.trajectory.at(t_s);
        let e = truth.position_o - sp.position_m;
        let yaw = euler_from_quaternion(&truth.attitude)[2];
        let mut point = ErrorPoint {
            t_s,
            position_error_m: e.into(),
            yaw_error_rad: wrap_angle(yaw - self.hover_yaw_rad),
            ..Default::default()
        };
        if let Some(st) = ctx.latest(&mut self.state)? {
            let ts = st.header.t_sample_ns;
            let ring = self.truth_ring.len() as u64;
            // The physics tick nearest the estimate's sample time: the same tick when the
            // sample came from this plant, within half a tick when a link restamped it
            // (mavlink-bridge puts the autopilot's stamps on the ensemble's clock).
            let tick = (ts.saturating_sub(t0) + self.dt_ns / 2) / self.dt_ns;
            let slot = self.truth_ring[(tick % ring) as usize];
            if slot.t_ns.abs_diff(ts) <= self.dt_ns / 2 && st.validate(now, 100_000_000).is_ok() {
                let qe = quaternion_from_wxyz(&st.attitude_wxyz);
                point.est_position_error_m = (Vector3::from(st.position_m) - slot.position).into();
                point.est_velocity_error_mps =
                    (Vector3::from(st.velocity_mps) - slot.velocity).into();
                point.est_attitude_error_rad = (qe * slot.attitude.inverse()).angle();
                point.has_estimate = true;
            }
        }
        self.guard.monitor.position_error(t_s, e.into());
        let tilt = (truth.attitude * Vector3::z()).z.clamp(-1.0, 1.0).acos();
        let flying = self.guard.phase() == FailsafePhase::Inactive;
        self.envelope.observe(t_s, e.into(), tilt, flying);
        self.recorder.push(point);
        if self.record_trace && self.trace.len() < self.trace.capacity() {
            let (target_body, inside, held) = match self.plant.target() {
                Some(tg) => {
                    let b = truth
                        .attitude
                        .inverse_transform_vector(&(tg.position_m - truth.position_o));
                    (b, ctx.ensemble.arm_ctl.workspace.contains(&b), tg.held)
                }
                None => (Vector3::zeros(), false, false),
            };
            let (phase, fail_reason) = ctx
                .latest(&mut self.arm_status)?
                .map(|a| (a.phase, a.fail_reason))
                .unwrap_or((arm_phase::IDLE, arm_fail::NONE));
            self.trace.push(TracePoint {
                t_s,
                position_error_m: e.into(),
                yaw_error_rad: wrap_angle(yaw - self.hover_yaw_rad),
                wind_mps: truth.wind.into(),
                target_body_m: target_body.into(),
                target_in_workspace: inside,
                phase,
                fail_reason,
                held,
                attitude_euler_rad: euler_from_quaternion(&truth.attitude).into(),
                joints_rad: self.plant.joint_angles(),
            });
        }
        Ok(())
    }

    /// The evaluation the summary reads (and the trace when recorded).
    fn write_evaluation(&mut self, ctx: &ServiceContext) -> Result<()> {
        let end_s = self.last_t_ns as f64 / 1e9;
        self.guard.monitor.finish(end_s);
        let summary = self.recorder.summary(end_s - self.window_s);
        let mut eval = serde_json::json!({
            "sim_seconds": end_s,
            "hover": summary,
            "rotor_commands_rejected": ctx.rejects().total(),
            "transitions": self.guard.monitor.reports(),
            "actuator": {
                "missed_cycles": self.guard.monitor.missed_total,
                "max_command_gap_ms": self.guard.monitor.max_gap_s * 1e3,
                // [start s, end s, missed] of every gap with a missed cycle (the first
                // MAX_GAPS): what `aerograsp chaos` attributes to its faults.
                "gaps": self.guard.monitor.gaps(),
                "gaps_truncated_cycles": self.guard.monitor.gaps_truncated_cycles(),
            },
            "failsafe": self.guard.failsafe_report(),
            "envelope": self.envelope.report(),
        });
        if let Some(face) = &self.face {
            eval["mavlink_sim"] = face.report();
        }
        eval["plant"] = plant_report(&ctx.ensemble, &self.plant);
        if let Some(tx) = &self.mocap_tx {
            eval["mocap_udp_sim"] = serde_json::json!({
                "send_to": tx.to.to_string(),
                "sent": tx.sent,
                "send_errors": tx.send_errors,
            });
        }
        let path = ctx.args.run_dir.join("evaluation.json");
        std::fs::write(&path, serde_json::to_string_pretty(&eval)?)
            .with_context(|| format!("writing {}", path.display()))?;
        if self.record_trace {
            write_trace(ctx, &self.trace, self.plant.fan_cycles())?;
        }
        Ok(())
    }
}

/// The vehicle that flew against the controllers' model: the drawn mismatch (`null` when the
/// plant is the model) and the carried object's mass.
fn plant_report(ens: &aerograsp_config::Ensemble, plant: &Plant) -> serde_json::Value {
    let d = plant.drawn();
    let nominal = &ens.vehicle;
    let mismatch = ens.plant_mismatch.enabled.then(|| {
        let inertia_ratio: [f64; 3] =
            std::array::from_fn(|i| d.params.hex_inertia_kgm2[i] / nominal.hex_inertia_kgm2[i]);
        serde_json::json!({
            "hex_mass_kg": d.params.hex_mass_kg,
            "hex_mass_ratio": d.params.hex_mass_kg / nominal.hex_mass_kg,
            "hex_inertia_kgm2": d.params.hex_inertia_kgm2,
            "hex_inertia_ratio": inertia_ratio,
            "hex_com_offset_m": d.params.hex_com_offset_m,
            "motor_time_constant_s": d.params.motor_time_constant_s,
            "thrust_scale": d.thrust_scale,
            "torque_scale": d.torque_scale,
            "bounds": ens.plant_mismatch,
        })
    });
    serde_json::json!({
        "mismatch": mismatch,
        "object_mass_kg": ens.target.mass_kg,
        "payload_at_end_kg": plant.payload_kg(),
    })
}

/// Six standard-normal draws (zeros, drawing nothing, when noise is off).
fn noise6(rng: &mut ChaCha8Rng, on: bool) -> [f64; 6] {
    let mut n = [0.0; 6];
    if on {
        for v in &mut n {
            *v = rng.sample(StandardNormal);
        }
    }
    n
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
            grasp_fail_reason: arm_fail::name(p.fail_reason).to_string(),
            held: p.held,
            attitude_euler_rad: Some(p.attitude_euler_rad),
            joints_rad: Some(p.joints_rad),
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
