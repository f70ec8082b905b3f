//! The Newton–Euler pass (module doc, steps 1–3): link motion outward from the base, then the base
//! accelerations from the bias wrench and the composite inertia.

use super::BaseWrench;
use crate::arm::{
    forward_kinematics_with_twists, parallel_axis, rod_inertia, twist_sin_cos, ArmFrames,
    JointVector,
};
use crate::params::{ArmParams, VehicleParams, ARM_DOF};
use crate::rigid_body::DynamicsError;
use nalgebra::{Matrix3, Vector3};

/// One link at one instant, body coordinates about O.
#[derive(Debug, Clone, Copy)]
pub(super) struct LinkState {
    pub(super) mass: f64,
    /// CoM from O.
    pub(super) com: Vector3<f64>,
    /// Inertia about the CoM.
    pub(super) inertia: Matrix3<f64>,
    /// Absolute angular velocity.
    pub(super) omega: Vector3<f64>,
    /// Absolute angular acceleration with zero base acceleration.
    pub(super) alpha_bias: Vector3<f64>,
    /// Absolute CoM acceleration with zero base acceleration.
    pub(super) acc_bias: Vector3<f64>,
    /// CoM velocity relative to the body (as seen in the body frame).
    pub(super) v_rel: Vector3<f64>,
    /// Angular velocity relative to the body.
    pub(super) omega_rel: Vector3<f64>,
}

impl LinkState {
    fn zero() -> Self {
        Self {
            mass: 0.0,
            com: Vector3::zeros(),
            inertia: Matrix3::zeros(),
            omega: Vector3::zeros(),
            alpha_bias: Vector3::zeros(),
            acc_bias: Vector3::zeros(),
            v_rel: Vector3::zeros(),
            omega_rel: Vector3::zeros(),
        }
    }
}

/// What the link pass needs of the arm's posture alone: the frames in the body frame and each
/// link's inertia about its CoM. Both are pure functions of q.
#[derive(Debug, Clone, Copy)]
pub(super) struct Posture {
    frames: ArmFrames,
    inertias: [Matrix3<f64>; ARM_DOF],
}

impl Posture {
    pub(super) fn of(arm: &ArmParams, q: &JointVector) -> Self {
        let mut posture = Self::unset();
        posture.fill(arm, q, &twist_sin_cos(arm));
        posture
    }

    /// The arm's frames 0..=7 in the body frame.
    pub(super) fn frames(&self) -> &ArmFrames {
        &self.frames
    }

    /// Placeholder contents, never read before a `fill`.
    fn unset() -> Self {
        Self {
            frames: ArmFrames {
                origins: [Vector3::zeros(); ARM_DOF + 1],
                rotations: [Matrix3::identity(); ARM_DOF + 1],
            },
            inertias: [Matrix3::zeros(); ARM_DOF],
        }
    }

    /// Become the posture at q, in place.
    fn fill(&mut self, arm: &ArmParams, q: &JointVector, twists: &[(f64, f64); ARM_DOF]) {
        self.frames = forward_kinematics_with_twists(q, arm, twists).to_body(arm);
        for (i, inertia) in self.inertias.iter_mut().enumerate() {
            let seg = self.frames.origins[i + 1] - self.frames.origins[i];
            *inertia = rod_inertia(arm.link_mass_kg[i], &seg);
        }
    }
}

/// The newest posture, kept while q is the same bit for bit: a step's five evaluations (RK4's
/// four stages and the accelerations at its end) share one posture whenever the arm is still,
/// as it is through a hover, and the 14 sines and cosines and 7 frame products of the forward
/// kinematics were the largest part of plant-sim's tick. Keyed on the bits, a hit is exactly
/// what computing it again would give.
///
/// The key is q alone: the posture also depends on the arm's parameters (the payload changes the
/// last link's mass, hence its inertia), so a cache must live no longer than one step of one
/// `FloatingBase`, whose parameters cannot change while it borrows them (`step` and the
/// evaluations make a fresh one each time).
#[derive(Debug)]
pub(super) struct PostureCache {
    /// q's bits the posture is of; `None` until the first `get`.
    key: Option<[u64; ARM_DOF]>,
    posture: Posture,
    /// The arm's twist sines and cosines (constants), from the first `get` on: a moving arm's
    /// step misses four or five times.
    twists: Option<[(f64, f64); ARM_DOF]>,
}

impl Default for PostureCache {
    fn default() -> Self {
        Self {
            key: None,
            posture: Posture::unset(),
            twists: None,
        }
    }
}

impl PostureCache {
    pub(super) fn get(&mut self, arm: &ArmParams, q: &JointVector) -> &Posture {
        let bits: [u64; ARM_DOF] = core::array::from_fn(|i| q[i].to_bits());
        if self.key != Some(bits) {
            let twists = self.twists.get_or_insert_with(|| twist_sin_cos(arm));
            self.posture.fill(arm, q, twists);
            self.key = Some(bits);
        }
        &self.posture
    }
}

/// RNEA outward pass (module doc, step 1), as an array.
pub(super) fn link_pass(
    arm: &ArmParams,
    posture: &Posture,
    q_dot: &JointVector,
    q_ddot: &JointVector,
    w_base: &Vector3<f64>,
) -> [LinkState; ARM_DOF] {
    let mut links = [LinkState::zero(); ARM_DOF];
    let mut out = links.iter_mut();
    link_pass_each(arm, posture, q_dot, q_ddot, w_base, |link| {
        if let Some(slot) = out.next() {
            *slot = *link;
        }
    });
    links
}

/// RNEA outward pass (module doc, step 1): `visit` gets each link in turn, base outward. The
/// model's evaluation consumes the links as they come, without an array of them (building
/// one copied 1.5 kB per evaluation, five evaluations a physics step).
pub(super) fn link_pass_each(
    arm: &ArmParams,
    posture: &Posture,
    q_dot: &JointVector,
    q_ddot: &JointVector,
    w_base: &Vector3<f64>,
    mut visit: impl FnMut(&LinkState),
) {
    let frames = &posture.frames;
    let mut w_prev = *w_base;
    let mut alpha_prev = Vector3::zeros();
    let mut acc_prev = w_base.cross(&w_base.cross(&frames.origins[0]));
    let mut w_rel_prev = Vector3::zeros();
    let mut v_rel_prev = Vector3::zeros();
    for i in 0..ARM_DOF {
        let z = frames.z_axis(i);
        let o = frames.origins[i];
        let seg = frames.origins[i + 1] - o;
        let to_com = seg * arm.link_com_fraction[i];
        let w = w_prev + z * q_dot[i];
        let alpha = alpha_prev + z * q_ddot[i] + w_prev.cross(&z) * q_dot[i];
        let w_rel = w_rel_prev + z * q_dot[i];
        let point_acc = |d: &Vector3<f64>| acc_prev + alpha.cross(d) + w.cross(&w.cross(d));
        visit(&LinkState {
            mass: arm.link_mass_kg[i],
            com: o + to_com,
            inertia: posture.inertias[i],
            omega: w,
            alpha_bias: alpha,
            acc_bias: point_acc(&to_com),
            v_rel: v_rel_prev + w_rel.cross(&to_com),
            omega_rel: w_rel,
        });
        acc_prev = point_acc(&seg);
        v_rel_prev += w_rel.cross(&seg);
        w_prev = w;
        alpha_prev = alpha;
        w_rel_prev = w_rel;
    }
}

/// Inputs held over a step.
#[derive(Debug, Clone, Copy)]
pub(super) struct Inputs<'a> {
    pub(super) wrench: &'a BaseWrench,
    pub(super) gravity_world: Vector3<f64>,
    pub(super) link_forces_world: &'a [Vector3<f64>; ARM_DOF],
    pub(super) q_ddot: JointVector,
}

/// Base accelerations (a_O body, ω̇ body) at a state (module doc, steps 1–3).
pub(super) fn base_accelerations(
    params: &VehicleParams,
    rot: &Matrix3<f64>,
    w: &Vector3<f64>,
    posture: &Posture,
    qd: &JointVector,
    inputs: &Inputs,
) -> Result<(Vector3<f64>, Vector3<f64>), DynamicsError> {
    let hex_inertia = params.hex_inertia();
    let m_s = params.total_mass_kg();
    let g_body = rot.transpose() * inputs.gravity_world;

    // The hex as a body whose CoM sits at c_h from O (zero by design; the plant's mismatch
    // moves it): weight less the centripetal bias at c_h, its moment about O.
    let c_h = params.hex_com_offset();
    let hex_net = (g_body - w.cross(&w.cross(&c_h))) * params.hex_mass_kg;
    let mut force = inputs.wrench.force_body_n + hex_net;
    let mut torque =
        inputs.wrench.torque_about_o_nm + c_h.cross(&hex_net) - w.cross(&(hex_inertia * w));
    let mut inertia_o = hex_inertia + parallel_axis(params.hex_mass_kg, &c_h);
    // Each link's first moment of mass about O, for `com_offset`.
    let mut moments = [Vector3::zeros(); ARM_DOF];
    let mut per_link = inputs.link_forces_world.iter().zip(moments.iter_mut());
    link_pass_each(&params.arm, posture, qd, &inputs.q_ddot, w, |l| {
        let (f_world, moment) = per_link.next().expect("one force per link");
        let f_ext = g_body * l.mass + rot.transpose() * f_world;
        let f_bias = l.acc_bias * l.mass;
        let f_net = f_ext - f_bias;
        force += f_net;
        torque +=
            l.com.cross(&f_net) - l.inertia * l.alpha_bias - l.omega.cross(&(l.inertia * l.omega));
        inertia_o += l.inertia + parallel_axis(l.mass, &l.com);
        *moment = l.com * l.mass;
    });
    let r_oc = com_offset(params, moments);
    let inertia_c = inertia_o - parallel_axis(m_s, &r_oc);
    let chol = inertia_c.cholesky().ok_or(DynamicsError::SingularInertia)?;
    let w_dot = chol.solve(&(torque - r_oc.cross(&force)));
    let a_o = force / m_s - w_dot.cross(&r_oc);
    Ok((a_o, w_dot))
}

/// r_oc, O to the system CoM, from the hex's and the links' first moments.
pub(super) fn com_offset(
    params: &VehicleParams,
    link_moments: impl IntoIterator<Item = Vector3<f64>>,
) -> Vector3<f64> {
    link_moments
        .into_iter()
        .fold(params.hex_com_offset() * params.hex_mass_kg, |acc, m| {
            acc + m
        })
        / params.total_mass_kg()
}
