//! The plant's state and one physics step: rotor lag, mixer wrench, rigid body about the CoM with
//! the arm's mass, ground contact, and the sensor models. Pure computation, no IPC.

use aerograsp_config::{
    Ensemble, MultibodyConfig, PlantMismatchConfig, TargetConfig, WindConfig, WindModel,
};
use aerograsp_disturbance::{ArmSegment, Drag, DragConfig, Dryden, FanGust};
use aerograsp_models::arm::JointVector;
use aerograsp_models::multibody::{
    BaseAccelerations, BaseState, BaseWrench, FloatingBase, GripperCommand, JointDrive,
};
use aerograsp_models::DrawnPlant;
use aerograsp_models::{
    ImuModel, ImuReading, Mixer, MocapModel, PoseReading, RotorLag, RotorSet, RotorVibration,
    VehicleParams, ARM_DOF, ROTOR_COUNT,
};
use anyhow::{anyhow, Result};
use nalgebra::{UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Everything the plant needs from the ensemble file.
#[derive(Debug, Clone)]
pub struct PlantConfig {
    pub params: VehicleParams,
    pub posture: JointVector,
    pub start_position_m: Vector3<f64>,
    pub imu: ImuModel,
    /// Rotor vibration on the IMU: (accel RMS, gyro RMS, fundamental share) at hover.
    pub vibration: Option<(f64, f64, f64)>,
    pub mocap_position_noise_std_m: f64,
    pub mocap_attitude_noise_std_rad: f64,
    pub mocap_latency_ns: u64,
    pub dt_ns: u64,
    /// A rotor command older than this is not acted on: the rotors spin down to idle. The
    /// plant's actuator fail-safe normally acts long before (it holds, then descends).
    pub command_timeout_ns: u64,
    pub arm: MultibodyConfig,
    pub wind: WindConfig,
    pub drag: DragConfig,
    pub target: TargetConfig,
    /// How far the simulated vehicle is drawn off `params` (the controllers' model).
    pub mismatch: PlantMismatchConfig,
    pub seed: u64,
}

impl PlantConfig {
    pub fn from_ensemble(e: &Ensemble) -> Result<Self> {
        let s = &e.sensors;
        Ok(Self {
            params: e.vehicle.clone(),
            posture: JointVector::from(e.scenario.arm_posture_rad),
            start_position_m: Vector3::from(e.scenario.start_position_m),
            imu: ImuModel {
                accel_bias: Vector3::from(s.accel_bias_mps2),
                gyro_bias: Vector3::from(s.gyro_bias_radps),
                accel_noise_std: s.accel_noise_std_mps2,
                gyro_noise_std: s.gyro_noise_std_radps,
            },
            vibration: s.rotor_vibration.then_some((
                s.vibration_accel_rms_mps2,
                s.vibration_gyro_rms_radps,
                s.vibration_fundamental_share,
            )),
            mocap_position_noise_std_m: s.mocap_position_noise_std_m,
            mocap_attitude_noise_std_rad: s.mocap_attitude_noise_std_rad,
            mocap_latency_ns: (s.mocap_latency_ms * 1e6).round() as u64,
            dt_ns: e.physics_dt_ns(),
            // Hold + a descent from any height the scenario flies.
            command_timeout_ns: ((e.failsafe.hold_s + 120.0) * 1e9) as u64,
            arm: e.arm_dynamics,
            wind: e.wind.clone(),
            drag: e.drag.clone(),
            target: e.target.clone(),
            mismatch: e.plant_mismatch,
            seed: 0,
        })
    }
}

/// Ground truth at the reference point O.
#[derive(Debug, Clone, Copy)]
pub struct Truth {
    pub position_o: Vector3<f64>,
    pub velocity_o: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
    pub body_rate: Vector3<f64>,
    pub rotor_speed: [f64; ROTOR_COUNT],
    pub r_oc: Vector3<f64>,
    pub wind: Vector3<f64>,
}

/// The wind the plant blows.
enum Wind {
    Calm,
    Fan(Box<FanGust>),
    Dryden(Box<Dryden>),
}

impl Wind {
    fn step(&mut self, dt: f64) -> Vector3<f64> {
        match self {
            Wind::Calm => Vector3::zeros(),
            Wind::Fan(f) => f.step(dt),
            Wind::Dryden(d) => d.step(dt),
        }
    }
    fn fan_cycles(&self) -> u64 {
        match self {
            Wind::Fan(f) => f.fan_cycles(),
            _ => 0,
        }
    }
}

/// The object to grasp: resting, or carried by the gripper once caught.
#[derive(Debug, Clone, Copy)]
pub struct Target {
    pub position_m: Vector3<f64>,
    pub held: bool,
}

/// The simulated vehicle.
pub struct Plant {
    /// Its `params` are the simulated vehicle's (drawn off the file's when mismatched).
    cfg: PlantConfig,
    drawn: DrawnPlant,
    vibration: Option<RotorVibration>,
    body: FloatingBase,
    rotors: RotorSet,
    mixer: Mixer,
    mass_kg: f64,
    gravity: Vector3<f64>,
    t_ns: u64,
    landed: bool,
    command: [f64; ROTOR_COUNT],
    command_t_ns: Option<u64>,
    joint_command: JointVector,
    accel: BaseAccelerations,
    mocap: MocapModel,
    wind: Wind,
    wind_now: Vector3<f64>,
    drag: Drag,
    target: Option<Target>,
}

fn still() -> BaseAccelerations {
    BaseAccelerations {
        linear_o_world_mps2: Vector3::zeros(),
        angular_body_radps2: Vector3::zeros(),
    }
}

impl Plant {
    pub fn new(mut cfg: PlantConfig) -> Result<Self> {
        // The vehicle that flies: the file's, or one drawn off it from the seed's own stream
        // (the controllers keep the file's).
        let mut rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x4D49_534D_4154_4348);
        let drawn = cfg
            .mismatch
            .draw(&cfg.params, || rng.random_range(-1.0..=1.0))
            .map_err(|e| anyhow!("plant_mismatch: {e}"))?;
        cfg.params = drawn.params.clone();
        let mut phase_rng = ChaCha8Rng::seed_from_u64(cfg.seed ^ 0x5649_4252);
        let hover = cfg.params.hover_rotor_speed_radps();
        let vibration = cfg.vibration.map(|(accel, gyro, share)| {
            RotorVibration::new(accel, gyro, share, hover, || phase_rng.random::<f64>())
        });
        let p = &cfg.params;
        let mixer = drawn
            .mixer()
            .map_err(|e| anyhow!("vehicle parameters: {e}"))?;
        let lag = RotorLag::new(p).map_err(|e| anyhow!("vehicle parameters: {e}"))?;
        let base = BaseState {
            position_o_m: cfg.start_position_m,
            ..BaseState::default()
        };
        let body = FloatingBase::new(p, &cfg.arm, &base, &cfg.posture)
            .map_err(|e| anyhow!("arm dynamics: {e}"))?;
        // Each random source has its own stream of the run's seed.
        let wind = match cfg.wind.model {
            WindModel::None => Wind::Calm,
            WindModel::Fan => Wind::Fan(Box::new(
                FanGust::new(&cfg.wind.fan, cfg.seed ^ 0x5749_4E44)
                    .map_err(|e| anyhow!("wind.fan: {e}"))?,
            )),
            WindModel::Dryden => Wind::Dryden(Box::new(
                Dryden::new(&cfg.wind.dryden, cfg.seed ^ 0x5749_4E44)
                    .map_err(|e| anyhow!("wind.dryden: {e}"))?,
            )),
        };
        let drag = Drag::new(&cfg.drag).map_err(|e| anyhow!("drag: {e}"))?;
        let target = cfg.target.enabled.then(|| Target {
            position_m: Vector3::from(cfg.target.position_m),
            held: false,
        });
        Ok(Self {
            rotors: RotorSet::new(lag, p.rotor_speed_min_radps),
            mixer,
            mass_kg: p.total_mass_kg(),
            gravity: Vector3::new(0.0, 0.0, p.gravity_mps2),
            t_ns: 0,
            landed: true,
            command: [p.rotor_speed_min_radps; ROTOR_COUNT],
            command_t_ns: None,
            joint_command: JointVector::zeros(),
            accel: still(),
            mocap: MocapModel::new(
                cfg.mocap_position_noise_std_m,
                cfg.mocap_attitude_noise_std_rad,
                cfg.mocap_latency_ns,
            ),
            wind,
            wind_now: Vector3::zeros(),
            drag,
            target,
            body,
            drawn,
            vibration,
            cfg,
        })
    }

    /// The simulated vehicle against the controllers' model (nominal without a mismatch).
    pub fn drawn(&self) -> &DrawnPlant {
        &self.drawn
    }

    /// The mass the multibody carries at the tool now.
    pub fn payload_kg(&self) -> f64 {
        self.body.payload_kg()
    }

    /// Accept validated joint velocity and gripper commands.
    pub fn set_joint_command(&mut self, velocity_radps: &[f64; ARM_DOF], close_gripper: bool) {
        self.joint_command = JointVector::from(*velocity_radps);
        let g = self.body.servo_mut().gripper_mut();
        let want = if close_gripper {
            GripperCommand::Close
        } else {
            GripperCommand::Open
        };
        g.command(want);
    }

    /// Accept a validated rotor-speed command received at plant time `t_ns`.
    pub fn set_rotor_command(&mut self, radps: &[f64; ROTOR_COUNT], t_ns: u64) {
        self.command = *radps;
        self.command_t_ns = Some(t_ns);
    }

    /// Integrate in physics steps up to `t_ns` (at most one second at a time).
    pub fn advance_to(&mut self, t_ns: u64) -> Result<()> {
        let dt_ns = self.cfg.dt_ns;
        let mut steps = 0;
        while self.t_ns + dt_ns <= t_ns && steps < 1000 {
            self.step(dt_ns as f64 * 1e-9)?;
            self.t_ns += dt_ns;
            steps += 1;
        }
        if self.t_ns + dt_ns <= t_ns {
            // Real time fell far behind (e.g. the process was stopped): resynchronise.
            self.t_ns = t_ns - t_ns % dt_ns;
        }
        Ok(())
    }

    fn effective_command(&self) -> [f64; ROTOR_COUNT] {
        match self.command_t_ns {
            Some(t) if self.t_ns.saturating_sub(t) <= self.cfg.command_timeout_ns => self.command,
            _ => [self.cfg.params.rotor_speed_min_radps; ROTOR_COUNT],
        }
    }

    fn step(&mut self, dt: f64) -> Result<()> {
        let cmd = self.effective_command();
        self.rotors.step(&cmd, dt);
        if let Some(v) = self.vibration.as_mut() {
            v.step(&self.rotors.speeds_radps, dt);
        }
        let w = self.mixer.wrench(&self.rotors.omega_sq());
        let mut wrench = BaseWrench {
            force_body_n: Vector3::new(0.0, 0.0, -w[0]),
            torque_about_o_nm: Vector3::new(w[1], w[2], w[3]),
        };
        // Wind: drag on the vehicle (centre-of-pressure moment) and on the arm, about O.
        self.wind_now = self.wind.step(dt);
        let att = self.body.attitude();
        let v_rel_body =
            att.inverse_transform_vector(&(self.wind_now - self.body.reference_point_velocity()));
        let drag = self
            .drag
            .wrench_body_with_arm(v_rel_body, &self.arm_segment());
        wrench.force_body_n += drag.force_n;
        wrench.torque_about_o_nm += drag.moment_nm;
        let force_world = att * wrench.force_body_n + self.mass_kg * self.gravity;
        if self.landed {
            // Resting on the ground until the thrust lifts the weight.
            if force_world.z < 0.0 {
                self.landed = false;
            } else {
                self.accel = still();
                self.step_gripper_and_target(dt);
                return Ok(());
            }
        }
        self.body
            .step(
                dt,
                &wrench,
                &JointDrive::Velocity(self.joint_command),
                true,
                &[Vector3::zeros(); ARM_DOF],
            )
            .map_err(|e| anyhow!("physics step failed: {e:?}"))?;
        self.accel = self.body.accelerations();
        let o = self.body.reference_point_position();
        if o.z > 0.0 {
            self.touch_down(o)?;
        }
        self.step_gripper_and_target(dt);
        Ok(())
    }

    /// The arm as a segment from its mount to the tool, for its drag.
    fn arm_segment(&self) -> ArmSegment {
        ArmSegment {
            base_m: self.cfg.params.arm.mount_position(),
            tip_m: self.body.tool_position_body(),
        }
    }

    /// Contact model of the object: caught when the gripper closes on it within the capture
    /// radius, then carried at the tool; released when the gripper opens.
    fn step_gripper_and_target(&mut self, _dt: f64) {
        let tool = self.body.tool_position_world();
        let closed = self.body.gripper().is_closed()
            || self.body.gripper().opening_m() <= self.cfg.target.width_m;
        let closing =
            self.body.gripper().target_opening_m() < self.body.gripper().opening_m() || closed;
        let radius = self.cfg.target.capture_radius_m;
        let Some(t) = self.target.as_mut() else {
            return;
        };
        let was_held = t.held;
        if t.held {
            if self.body.gripper().target_opening_m() > self.cfg.target.width_m {
                t.held = false;
            } else {
                t.position_m = tool;
            }
        } else if closing && closed && (tool - t.position_m).norm() <= radius {
            t.held = true;
            t.position_m = tool;
        }
        if t.held != was_held && self.cfg.target.mass_kg > 0.0 {
            // The object's mass rides at the tool while it is held (checked at load time).
            let kg = if t.held { self.cfg.target.mass_kg } else { 0.0 };
            if self.body.set_payload_kg(kg).is_ok() {
                self.mass_kg = self.body.params().total_mass_kg();
            }
        }
    }

    /// Ground contact: stop on the ground, level, keeping the heading and the arm's posture.
    fn touch_down(&mut self, o: Vector3<f64>) -> Result<()> {
        let yaw = self.body.attitude().euler_angles().2;
        let base = BaseState {
            position_o_m: Vector3::new(o.x, o.y, 0.0),
            velocity_o_mps: Vector3::zeros(),
            attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, yaw),
            body_rate_radps: Vector3::zeros(),
        };
        let q = self.body.joint_positions();
        self.body
            .restart_at(&self.cfg.arm, &base, &q)
            .map_err(|e| anyhow!("arm dynamics: {e}"))?;
        self.accel = still();
        self.landed = true;
        Ok(())
    }

    pub fn imu(&self, noise: &[f64; 6]) -> ImuReading {
        let mut r = self.cfg.imu.read(
            &self.body.attitude(),
            &self.accel.linear_o_world_mps2,
            &self.gravity,
            &self.body.body_rate(),
            noise,
        );
        if let Some(v) = &self.vibration {
            r.specific_force_mps2 += v.accel();
            r.body_rate_radps += v.gyro();
        }
        r
    }

    pub fn take_mocap(&mut self, now_ns: u64, noise: &[f64; 6]) {
        let p = self.body.reference_point_position();
        let att = self.body.attitude();
        self.mocap.take(now_ns, &p, &att, noise);
    }

    pub fn deliver_mocap(&mut self, now_ns: u64) -> Option<PoseReading> {
        self.mocap.deliver(now_ns)
    }

    pub fn truth(&self) -> Truth {
        Truth {
            position_o: self.body.reference_point_position(),
            velocity_o: self.body.reference_point_velocity(),
            attitude: self.body.attitude(),
            body_rate: self.body.body_rate(),
            rotor_speed: self.rotors.speeds_radps,
            r_oc: self.body.com_offset(),
            wind: self.wind_now,
        }
    }

    pub fn joint_angles(&self) -> [f64; 7] {
        self.body.joint_positions().into()
    }

    pub fn joint_velocities(&self) -> [f64; 7] {
        self.body.joint_velocities().into()
    }

    pub fn gripper_opening_m(&self) -> f64 {
        self.body.gripper().opening_m()
    }

    pub fn target(&self) -> Option<Target> {
        self.target
    }

    pub fn fan_cycles(&self) -> u64 {
        self.wind.fan_cycles()
    }

    pub fn is_landed(&self) -> bool {
        self.landed
    }
}
