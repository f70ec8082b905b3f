//! The floating base: state, RK4 step and what can be read off the system (momentum, CoM, link motion).

use super::newton_euler::{
    base_accelerations, com_offset, link_pass, Inputs, LinkState, Posture, PostureCache,
};
use super::servo::{ArmServo, Gripper, JointDrive, MultibodyConfig};
use crate::arm::{parallel_axis, ArmFrames, JointVector, MassProperties};
use crate::params::{ParamsError, VehicleParams, ARM_DOF};
use crate::rigid_body::DynamicsError;
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

/// Rotor wrench at O, body frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct BaseWrench {
    pub force_body_n: Vector3<f64>,
    pub torque_about_o_nm: Vector3<f64>,
}

/// Base (hex-rotor) pose and twist at the reference point O.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseState {
    /// Position of O, world NED.
    pub position_o_m: Vector3<f64>,
    /// Velocity of O, world NED.
    pub velocity_o_mps: Vector3<f64>,
    /// Body → world.
    pub attitude: UnitQuaternion<f64>,
    /// ω, body FRD.
    pub body_rate_radps: Vector3<f64>,
}

impl Default for BaseState {
    fn default() -> Self {
        Self {
            position_o_m: Vector3::zeros(),
            velocity_o_mps: Vector3::zeros(),
            attitude: UnitQuaternion::identity(),
            body_rate_radps: Vector3::zeros(),
        }
    }
}

/// Base accelerations (what an IMU at O would see, before gravity is removed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaseAccelerations {
    /// Acceleration of O, world NED.
    pub linear_o_world_mps2: Vector3<f64>,
    /// ω̇, body FRD.
    pub angular_body_radps2: Vector3<f64>,
}

/// Total momentum of the system, world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SystemMomentum {
    /// Σ m v = m_s v_C.
    pub linear_world_kgmps: Vector3<f64>,
    /// Angular momentum about the system CoM C.
    pub angular_about_com_world_kgm2ps: Vector3<f64>,
}

/// The integrated state; also used for its time derivative in RK4.
#[derive(Debug, Clone, Copy, PartialEq)]
struct State {
    p: Vector3<f64>,
    v: Vector3<f64>,
    quat: Quaternion<f64>,
    w: Vector3<f64>,
    q: JointVector,
    qd: JointVector,
}

impl State {
    fn plus(&self, d: &State, h: f64) -> State {
        State {
            p: self.p + d.p * h,
            v: self.v + d.v * h,
            quat: self.quat + d.quat * h,
            w: self.w + d.w * h,
            q: self.q + d.q * h,
            qd: self.qd + d.qd * h,
        }
    }
}

/// The hex-rotor and arm as one floating-base multibody system (see the module doc).
#[derive(Debug, Clone, PartialEq)]
pub struct FloatingBase {
    params: VehicleParams,
    /// A carried object at the tool, lumped into the last link (see [`Self::set_payload_kg`]).
    payload_kg: f64,
    /// The last link's own mass and CoM fraction, without the payload.
    last_link_mass_kg: f64,
    last_link_com_fraction: f64,
    servo: ArmServo,
    state: State,
    /// The arm's frames at `state.q`, in the body frame: kept with the state (set wherever
    /// `state` is), so that the tool, the CoM and the arm's drag segment, asked for at every
    /// physics tick, need no forward kinematics of their own.
    frames: ArmFrames,
    q_ddot: JointVector,
    accelerations: BaseAccelerations,
}

impl FloatingBase {
    /// System at `base` with joint angles `q0` (clamped into the limits) and the joints at rest.
    pub fn new(
        params: &VehicleParams,
        config: &MultibodyConfig,
        base: &BaseState,
        q0: &JointVector,
    ) -> Result<Self, ParamsError> {
        params.validate()?;
        config.validate()?;
        Self::assemble(params.clone(), config, base, q0)
    }

    /// Start again from `base` and joint angles `q0`, as [`Self::new`] would with the same
    /// parameters, without checking them again (they were at `new`): what ground contact does
    /// on every step the vehicle rests, which must not allocate.
    pub fn restart_at(
        &mut self,
        config: &MultibodyConfig,
        base: &BaseState,
        q0: &JointVector,
    ) -> Result<(), ParamsError> {
        let (payload, mass, fraction) = (
            self.payload_kg,
            self.last_link_mass_kg,
            self.last_link_com_fraction,
        );
        *self = Self::assemble(self.params.clone(), config, base, q0)?;
        (
            self.payload_kg,
            self.last_link_mass_kg,
            self.last_link_com_fraction,
        ) = (payload, mass, fraction);
        Ok(())
    }

    /// Carry an object of `kg` at the tool (0 puts it down): a point mass at the last link's
    /// end, lumped into that link (its mass, and its CoM moved towards the tool: the system's
    /// mass and CoM are exact; the link's own inertia is the combined mass's rod, within 0.5 %
    /// of the system's for a 0.3 kg object). The object takes the tool's velocity: right for a
    /// catch of a resting object by a slow gripper, where the tool is nearly still. A negative
    /// or non-finite mass is refused and nothing changes.
    pub fn set_payload_kg(&mut self, kg: f64) -> Result<(), ParamsError> {
        if !(kg.is_finite() && kg >= 0.0) {
            return Err(ParamsError::Negative {
                field: "payload_kg".into(),
                value: kg,
            });
        }
        let (m, f) = (self.last_link_mass_kg, self.last_link_com_fraction);
        let last = ARM_DOF - 1;
        // Nothing carried is the link exactly as it was (not (m·f)/m, which can differ in the
        // last bit).
        (
            self.params.arm.link_mass_kg[last],
            self.params.arm.link_com_fraction[last],
        ) = if kg > 0.0 {
            (m + kg, (m * f + kg) / (m + kg))
        } else {
            (m, f)
        };
        self.payload_kg = kg;
        Ok(())
    }

    /// The carried object's mass (0 when none).
    pub fn payload_kg(&self) -> f64 {
        self.payload_kg
    }

    fn assemble(
        params: VehicleParams,
        config: &MultibodyConfig,
        base: &BaseState,
        q0: &JointVector,
    ) -> Result<Self, ParamsError> {
        let finite = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
        if !(finite(&base.position_o_m)
            && finite(&base.velocity_o_mps)
            && finite(&base.body_rate_radps)
            && base.attitude.coords.iter().all(|x| x.is_finite()))
        {
            return Err(ParamsError::Inconsistent {
                field: "base".into(),
                reason: "initial base state must be finite".into(),
            });
        }
        let q = crate::arm::clamp_to_limits(q0, &params.arm);
        let mut postures = PostureCache::default();
        let frames = *postures.get(&params.arm, &q).frames();
        let mut s = Self {
            payload_kg: 0.0,
            last_link_mass_kg: params.arm.link_mass_kg[ARM_DOF - 1],
            last_link_com_fraction: params.arm.link_com_fraction[ARM_DOF - 1],
            servo: ArmServo::new(config, &params.arm),
            state: State {
                p: base.position_o_m,
                v: base.velocity_o_mps,
                quat: *base.attitude.quaternion(),
                w: base.body_rate_radps,
                q,
                qd: JointVector::zeros(),
            },
            frames,
            q_ddot: JointVector::zeros(),
            accelerations: BaseAccelerations {
                linear_o_world_mps2: Vector3::zeros(),
                angular_body_radps2: Vector3::zeros(),
            },
            params,
        };
        // Free fall with the arm still until the first step says otherwise.
        let zero_forces = [Vector3::zeros(); ARM_DOF];
        let inputs = Inputs {
            wrench: &BaseWrench::default(),
            gravity_world: Vector3::new(0.0, 0.0, s.params.gravity_mps2),
            link_forces_world: &zero_forces,
            q_ddot: JointVector::zeros(),
        };
        if let Ok(d) = s.derivative(&s.state, &inputs, &mut postures) {
            s.accelerations = BaseAccelerations {
                linear_o_world_mps2: d.v,
                angular_body_radps2: d.w,
            };
        }
        Ok(s)
    }

    fn derivative(
        &self,
        s: &State,
        inputs: &Inputs,
        postures: &mut PostureCache,
    ) -> Result<State, DynamicsError> {
        let rot = UnitQuaternion::new_normalize(s.quat)
            .to_rotation_matrix()
            .into_inner();
        let posture = postures.get(&self.params.arm, &s.q);
        let (a_body, w_dot) = base_accelerations(&self.params, &rot, &s.w, posture, &s.qd, inputs)?;
        Ok(State {
            p: s.v,
            v: rot * a_body,
            quat: s.quat * Quaternion::from_imag(s.w) * 0.5,
            w: w_dot,
            q: s.qd,
            qd: inputs.q_ddot,
        })
    }

    fn check_inputs(
        wrench: &BaseWrench,
        link_forces_world: &[Vector3<f64>; ARM_DOF],
        q_ddot: &JointVector,
    ) -> Result<(), DynamicsError> {
        let finite = |v: &Vector3<f64>| v.iter().all(|x| x.is_finite());
        if finite(&wrench.force_body_n)
            && finite(&wrench.torque_about_o_nm)
            && link_forces_world.iter().all(finite)
            && q_ddot.iter().all(|x| x.is_finite())
        {
            Ok(())
        } else {
            Err(DynamicsError::NonFiniteInput)
        }
    }

    fn gravity(&self, gravity_on: bool) -> Vector3<f64> {
        if gravity_on {
            Vector3::new(0.0, 0.0, self.params.gravity_mps2)
        } else {
            Vector3::zeros()
        }
    }

    /// Base accelerations at the current state for these inputs, without stepping.
    pub fn evaluate_accelerations(
        &self,
        wrench_at_o: &BaseWrench,
        q_ddot: &JointVector,
        gravity_on: bool,
        link_forces_world: &[Vector3<f64>; ARM_DOF],
    ) -> Result<BaseAccelerations, DynamicsError> {
        Self::check_inputs(wrench_at_o, link_forces_world, q_ddot)?;
        let inputs = Inputs {
            wrench: wrench_at_o,
            gravity_world: self.gravity(gravity_on),
            link_forces_world,
            q_ddot: *q_ddot,
        };
        let d = self.derivative(&self.state, &inputs, &mut PostureCache::default())?;
        Ok(BaseAccelerations {
            linear_o_world_mps2: d.v,
            angular_body_radps2: d.w,
        })
    }

    /// Advances by dt (RK4) with the rotor wrench at O (body frame, held over the step), gravity if
    /// `gravity_on`, and world forces at the link CoMs (e.g. wind drag on the arm). The gripper moves too.
    /// On error the state is left unchanged.
    pub fn step(
        &mut self,
        dt: f64,
        wrench_at_o: &BaseWrench,
        drive: &JointDrive,
        gravity_on: bool,
        link_forces_world: &[Vector3<f64>; ARM_DOF],
    ) -> Result<(), DynamicsError> {
        if !(dt.is_finite() && dt > 0.0) {
            return Err(DynamicsError::InvalidTimeStep(dt));
        }
        let mut servo = self.servo;
        let q_ddot = match drive {
            JointDrive::Velocity(cmd) => {
                servo.set_velocity_command(cmd)?;
                servo.joint_acceleration(dt, &self.state.q, &self.state.qd)
            }
            JointDrive::Acceleration(a) => *a,
        };
        Self::check_inputs(wrench_at_o, link_forces_world, &q_ddot)?;
        let inputs = Inputs {
            wrench: wrench_at_o,
            gravity_world: self.gravity(gravity_on),
            link_forces_world,
            q_ddot,
        };
        let s0 = self.state;
        let pc = &mut PostureCache::default();
        let k1 = self.derivative(&s0, &inputs, pc)?;
        let k2 = self.derivative(&s0.plus(&k1, 0.5 * dt), &inputs, pc)?;
        let k3 = self.derivative(&s0.plus(&k2, 0.5 * dt), &inputs, pc)?;
        let k4 = self.derivative(&s0.plus(&k3, dt), &inputs, pc)?;
        let mut s1 = s0
            .plus(&k1, dt / 6.0)
            .plus(&k2, dt / 3.0)
            .plus(&k3, dt / 3.0)
            .plus(&k4, dt / 6.0);
        s1.quat = *UnitQuaternion::new_normalize(s1.quat).quaternion();
        let d1 = self.derivative(&s1, &inputs, pc)?;
        // The last evaluation's posture is s1's (the cache holds q's bits).
        self.frames = *pc.get(&self.params.arm, &s1.q).frames();
        self.state = s1;
        self.q_ddot = q_ddot;
        self.accelerations = BaseAccelerations {
            linear_o_world_mps2: d1.v,
            angular_body_radps2: d1.w,
        };
        servo.gripper_mut().step(dt);
        self.servo = servo;
        Ok(())
    }

    /// Position of O, world NED.
    pub fn reference_point_position(&self) -> Vector3<f64> {
        self.state.p
    }

    /// Velocity of O, world NED.
    pub fn reference_point_velocity(&self) -> Vector3<f64> {
        self.state.v
    }

    /// Body → world.
    pub fn attitude(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::new_unchecked(self.state.quat)
    }

    /// ω, body FRD.
    pub fn body_rate(&self) -> Vector3<f64> {
        self.state.w
    }

    /// The base's pose and twist.
    pub fn base_state(&self) -> BaseState {
        BaseState {
            position_o_m: self.state.p,
            velocity_o_mps: self.state.v,
            attitude: self.attitude(),
            body_rate_radps: self.state.w,
        }
    }

    /// Base accelerations at the current state with the last step's inputs (for the IMU).
    pub fn accelerations(&self) -> BaseAccelerations {
        self.accelerations
    }

    pub fn joint_positions(&self) -> JointVector {
        self.state.q
    }

    pub fn joint_velocities(&self) -> JointVector {
        self.state.qd
    }

    /// q̈ applied over the last step.
    pub fn joint_accelerations(&self) -> JointVector {
        self.q_ddot
    }

    pub fn servo(&self) -> &ArmServo {
        &self.servo
    }

    pub fn servo_mut(&mut self) -> &mut ArmServo {
        &mut self.servo
    }

    pub fn gripper(&self) -> &Gripper {
        self.servo.gripper()
    }

    pub fn params(&self) -> &VehicleParams {
        &self.params
    }

    fn rotation(&self) -> Matrix3<f64> {
        self.attitude().to_rotation_matrix().into_inner()
    }

    fn links(&self) -> [LinkState; ARM_DOF] {
        link_pass(
            &self.params.arm,
            &Posture::of(&self.params.arm, &self.state.q),
            &self.state.qd,
            &JointVector::zeros(),
            &self.state.w,
        )
    }

    /// m_s, r_oc and the inertia about C at the current posture, from the multibody's link model.
    pub fn mass_properties(&self) -> MassProperties {
        let links = self.links();
        let m_s = self.params.total_mass_kg();
        let r_oc = com_offset(&self.params, links.iter().map(|l| l.com * l.mass));
        let c_h = self.params.hex_com_offset();
        let inertia = links.iter().fold(
            self.params.hex_inertia() + parallel_axis(self.params.hex_mass_kg, &(c_h - r_oc)),
            |acc, l| acc + l.inertia + parallel_axis(l.mass, &(l.com - r_oc)),
        );
        MassProperties {
            total_mass_kg: m_s,
            r_oc_body_m: r_oc,
            inertia_about_c_kgm2: inertia,
        }
    }

    /// r_oc: from O to the system CoM, body frame. The same bits as
    /// `mass_properties().r_oc_body_m`, from the frames kept with the state (the link CoMs
    /// as the link pass places them, summed in the same order).
    pub fn com_offset(&self) -> Vector3<f64> {
        let (arm, f) = (&self.params.arm, &self.frames);
        let link_moments = (0..ARM_DOF).map(|i| {
            let o = f.origins[i];
            let to_com = (f.origins[i + 1] - o) * arm.link_com_fraction[i];
            (o + to_com) * arm.link_mass_kg[i]
        });
        com_offset(&self.params, link_moments)
    }

    /// System CoM, world NED.
    pub fn com_position_world(&self) -> Vector3<f64> {
        self.state.p + self.rotation() * self.com_offset()
    }

    /// System CoM velocity, world NED.
    pub fn com_velocity_world(&self) -> Vector3<f64> {
        self.total_momentum().linear_world_kgmps / self.params.total_mass_kg()
    }

    /// Link CoMs, world NED.
    pub fn link_com_positions_world(&self) -> [Vector3<f64>; ARM_DOF] {
        let rot = self.rotation();
        self.links().map(|l| self.state.p + rot * l.com)
    }

    /// Link CoM velocities, world NED (for drag on the arm).
    pub fn link_com_velocities_world(&self) -> [Vector3<f64>; ARM_DOF] {
        let rot = self.rotation();
        let w = self.state.w;
        self.links()
            .map(|l| self.state.v + rot * (w.cross(&l.com) + l.v_rel))
    }

    /// Tool (frame 7) origin, world NED.
    pub fn tool_position_world(&self) -> Vector3<f64> {
        self.state.p + self.rotation() * self.tool_position_body()
    }

    /// Tool (frame 7) origin, body frame (`tool_pose_body(q).position_body_m`, the same bits).
    pub fn tool_position_body(&self) -> Vector3<f64> {
        self.frames.tool_position()
    }

    /// Momentum of the arm's motion relative to the base, body frame: (linear, angular about O). This is the
    /// base rows of the mass matrix times q̇ (H_bq q̇), the momentum the base must give up when the arm moves.
    pub fn arm_relative_momentum_body(&self) -> (Vector3<f64>, Vector3<f64>) {
        self.links()
            .iter()
            .fold((Vector3::zeros(), Vector3::zeros()), |(lin, ang), l| {
                let p = l.v_rel * l.mass;
                (lin + p, ang + l.com.cross(&p) + l.inertia * l.omega_rel)
            })
    }

    /// Total linear momentum and angular momentum about the system CoM, world frame.
    pub fn total_momentum(&self) -> SystemMomentum {
        let links = self.links();
        let rot = self.rotation();
        let w = self.state.w;
        let v_o = rot.transpose() * self.state.v;
        let c_h = self.params.hex_com_offset();
        let p_hex = (v_o + w.cross(&c_h)) * self.params.hex_mass_kg;
        let mut linear = p_hex;
        let mut angular_o = self.params.hex_inertia() * w + c_h.cross(&p_hex);
        for l in &links {
            let p = (v_o + w.cross(&l.com) + l.v_rel) * l.mass;
            linear += p;
            angular_o += l.com.cross(&p) + l.inertia * l.omega;
        }
        let r_oc = com_offset(&self.params, links.iter().map(|l| l.com * l.mass));
        SystemMomentum {
            linear_world_kgmps: rot * linear,
            angular_about_com_world_kgm2ps: rot * (angular_o - r_oc.cross(&linear)),
        }
    }
}
