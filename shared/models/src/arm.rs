//! 7-DoF arm (MODEL.md §6): DH forward kinematics, link CoMs, CoM offset r_oc(q), inertia about C, Jacobian.
//!
//! Frames: arm frame A = DH frame 0, mounted at ᴮp_A with R_BA (arm → body). Standard DH,
//! ⁱ⁻¹T_i = Rz(q_i)·Tz(d_i)·Tx(a_i)·Rx(α_i).
//!
//! Mass model: the hex-rotor's own CoM is at O with the (assumed) hex inertia about O; each link is a
//! uniform thin rod of its length |o_i − o_{i−1}| centred on its CoM (zero-length links are point masses).
//! The system inertia about C adds the rods' own inertia m L²/12·(I − uuᵀ) and the parallel-axis terms
//! m(|r|²I − rrᵀ) of the hex and of every link.

use crate::params::{ArmParams, VehicleParams, ARM_DOF};
use nalgebra::{Matrix3, SMatrix, SVector, Vector3};

/// Joint angles q (rad).
pub type JointVector = SVector<f64, ARM_DOF>;
/// Geometric Jacobian, rows [v; ω], columns joints.
pub type ArmJacobian = SMatrix<f64, 6, ARM_DOF>;

/// Frames 0..=7 (origin o_i and rotation R_0i), expressed in one parent frame (arm or body).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ArmFrames {
    pub origins: [Vector3<f64>; ARM_DOF + 1],
    pub rotations: [Matrix3<f64>; ARM_DOF + 1],
}

impl ArmFrames {
    /// Tool (frame 7) origin.
    pub fn tool_position(&self) -> Vector3<f64> {
        self.origins[ARM_DOF]
    }

    /// Tool (frame 7) orientation.
    pub fn tool_rotation(&self) -> Matrix3<f64> {
        self.rotations[ARM_DOF]
    }

    /// Joint axis z_i of frame i (joint i+1 turns about z_i).
    pub fn z_axis(&self, i: usize) -> Vector3<f64> {
        self.rotations[i].column(2).into_owned()
    }

    /// The same frames re-expressed in the body frame, given frames in the arm frame.
    pub fn to_body(&self, arm: &ArmParams) -> ArmFrames {
        let p_a = arm.mount_position();
        let r_ba = arm.mount_rotation_matrix();
        ArmFrames {
            origins: self.origins.map(|o| p_a + r_ba * o),
            rotations: self.rotations.map(|r| r_ba * r),
        }
    }
}

/// Tool pose relative to the body: ᴮp_be and ᴮR_E.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ToolPose {
    pub position_body_m: Vector3<f64>,
    pub rotation_body: Matrix3<f64>,
}

/// Whole-system mass properties at one arm posture.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MassProperties {
    /// m_s.
    pub total_mass_kg: f64,
    /// r_oc: from O to the system CoM C, body frame.
    pub r_oc_body_m: Vector3<f64>,
    /// System inertia about C, body frame.
    pub inertia_about_c_kgm2: Matrix3<f64>,
}

/// One standard-DH step: rotation and translation of frame i in frame i−1.
/// The twist α enters as (sin α, cos α), a constant of the arm ([`twist_sin_cos`]).
fn dh_transform(theta: f64, d: f64, a: f64, (sa, ca): (f64, f64)) -> (Matrix3<f64>, Vector3<f64>) {
    let (st, ct) = theta.sin_cos();
    let r = Matrix3::new(ct, -st * ca, st * sa, st, ct * ca, -ct * sa, 0.0, sa, ca);
    (r, Vector3::new(a * ct, a * st, d))
}

/// sin α and cos α of each joint's DH twist, for [`forward_kinematics_with_twists`].
pub fn twist_sin_cos(arm: &ArmParams) -> [(f64, f64); ARM_DOF] {
    core::array::from_fn(|i| arm.link_alpha_rad[i].sin_cos())
}

/// All frames 0..=7 in the arm frame.
pub fn forward_kinematics(q: &JointVector, arm: &ArmParams) -> ArmFrames {
    forward_kinematics_with_twists(q, arm, &twist_sin_cos(arm))
}

/// [`forward_kinematics`] with the twists' sines and cosines computed once beforehand
/// ([`twist_sin_cos`]); the same frames bit for bit.
pub fn forward_kinematics_with_twists(
    q: &JointVector,
    arm: &ArmParams,
    twists: &[(f64, f64); ARM_DOF],
) -> ArmFrames {
    let mut origins = [Vector3::zeros(); ARM_DOF + 1];
    let mut rotations = [Matrix3::identity(); ARM_DOF + 1];
    for i in 0..ARM_DOF {
        let (r, p) = dh_transform(q[i], arm.link_d_m[i], arm.link_a_m[i], twists[i]);
        origins[i + 1] = origins[i] + rotations[i] * p;
        rotations[i + 1] = rotations[i] * r;
    }
    ArmFrames { origins, rotations }
}

/// Tool pose in the body frame.
pub fn tool_pose_body(q: &JointVector, arm: &ArmParams) -> ToolPose {
    let f = forward_kinematics(q, arm).to_body(arm);
    ToolPose {
        position_body_m: f.tool_position(),
        rotation_body: f.tool_rotation(),
    }
}

fn link_coms_from_frames(frames: &ArmFrames, arm: &ArmParams) -> [Vector3<f64>; ARM_DOF] {
    core::array::from_fn(|i| {
        let (a, b) = (frames.origins[i], frames.origins[i + 1]);
        a + (b - a) * arm.link_com_fraction[i]
    })
}

/// Link CoMs c_i in the body frame.
pub fn link_coms_body(q: &JointVector, arm: &ArmParams) -> [Vector3<f64>; ARM_DOF] {
    let frames = forward_kinematics(q, arm).to_body(arm);
    link_coms_from_frames(&frames, arm)
}

/// r_oc(q) = Σ m_i(ᴮp_A + R_BA c_i(q)) / m_s (the hex's own CoM is at O).
pub fn com_offset(q: &JointVector, params: &VehicleParams) -> Vector3<f64> {
    let coms = link_coms_body(q, &params.arm);
    let moment = coms.iter().zip(params.arm.link_mass_kg.iter()).fold(
        params.hex_com_offset() * params.hex_mass_kg,
        |acc, (c, m)| acc + c * *m,
    );
    moment / params.total_mass_kg()
}

/// Uniform thin rod of mass m along `segment`, about its own centre (zero for a zero-length link).
pub(crate) fn rod_inertia(mass: f64, segment: &Vector3<f64>) -> Matrix3<f64> {
    let len_sq = segment.norm_squared();
    if len_sq > 0.0 {
        let u = segment / len_sq.sqrt();
        (Matrix3::identity() - u * u.transpose()) * (mass * len_sq / 12.0)
    } else {
        Matrix3::zeros()
    }
}

pub(crate) fn parallel_axis(mass: f64, r: &Vector3<f64>) -> Matrix3<f64> {
    (Matrix3::identity() * r.norm_squared() - r * r.transpose()) * mass
}

/// m_s, r_oc and the system inertia about C (see the module doc for the mass model).
pub fn mass_properties(q: &JointVector, params: &VehicleParams) -> MassProperties {
    let arm = &params.arm;
    let frames = forward_kinematics(q, arm).to_body(arm);
    let coms = link_coms_from_frames(&frames, arm);
    let m_s = params.total_mass_kg();
    let hex_com = params.hex_com_offset();
    let r_oc = coms
        .iter()
        .zip(arm.link_mass_kg.iter())
        .fold(hex_com * params.hex_mass_kg, |acc, (c, m)| acc + c * *m)
        / m_s;

    // The hex's CoM (at O by design) sits at hex_com − r_oc from C.
    let mut inertia = params.hex_inertia() + parallel_axis(params.hex_mass_kg, &(hex_com - r_oc));
    for ((c, &m), o) in coms
        .iter()
        .zip(arm.link_mass_kg.iter())
        .zip(frames.origins.windows(2))
    {
        inertia += rod_inertia(m, &(o[1] - o[0])) + parallel_axis(m, &(c - r_oc));
    }
    MassProperties {
        total_mass_kg: m_s,
        r_oc_body_m: r_oc,
        inertia_about_c_kgm2: inertia,
    }
}

/// System inertia about C in the body frame.
pub fn system_inertia_about_c(q: &JointVector, params: &VehicleParams) -> Matrix3<f64> {
    mass_properties(q, params).inertia_about_c_kgm2
}

/// Geometric Jacobian of the tool in the arm frame: J_v,i = z_{i−1}×(p_e − o_{i−1}), J_ω,i = z_{i−1}.
pub fn jacobian_arm(q: &JointVector, arm: &ArmParams) -> ArmJacobian {
    let f = forward_kinematics(q, arm);
    let p_e = f.tool_position();
    let mut j = ArmJacobian::zeros();
    for i in 0..ARM_DOF {
        let z = f.z_axis(i);
        let v = z.cross(&(p_e - f.origins[i]));
        j.fixed_view_mut::<3, 1>(0, i).copy_from(&v);
        j.fixed_view_mut::<3, 1>(3, i).copy_from(&z);
    }
    j
}

/// ᴮJ_be = blkdiag(R_BA, R_BA)·J: maps q̇ to [ᴮv_be; ᴮω_be] (5).
pub fn jacobian_body(q: &JointVector, arm: &ArmParams) -> ArmJacobian {
    let r_ba = arm.mount_rotation_matrix();
    let j = jacobian_arm(q, arm);
    let mut jb = ArmJacobian::zeros();
    jb.fixed_view_mut::<3, ARM_DOF>(0, 0)
        .copy_from(&(r_ba * j.fixed_view::<3, ARM_DOF>(0, 0)));
    jb.fixed_view_mut::<3, ARM_DOF>(3, 0)
        .copy_from(&(r_ba * j.fixed_view::<3, ARM_DOF>(3, 0)));
    jb
}

/// q clamped into the joint limits (a non-finite angle becomes the middle of its range).
pub fn clamp_to_limits(q: &JointVector, arm: &ArmParams) -> JointVector {
    JointVector::from_fn(|i, _| {
        let (lo, hi) = (arm.joint_min_rad[i], arm.joint_max_rad[i]);
        if q[i].is_finite() {
            q[i].clamp(lo, hi)
        } else {
            0.5 * (lo + hi)
        }
    })
}

/// True if every joint is finite and within its limits.
pub fn within_limits(q: &JointVector, arm: &ArmParams) -> bool {
    (0..ARM_DOF)
        .all(|i| q[i].is_finite() && q[i] >= arm.joint_min_rad[i] && q[i] <= arm.joint_max_rad[i])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn q_grasp() -> JointVector {
        JointVector::from([0.0, -0.3, 0.0, 1.5, 0.0, -0.6, 0.0])
    }

    #[test]
    fn straight_arm_points_forward() {
        let p = VehicleParams::default();
        let f = forward_kinematics(&JointVector::zeros(), &p.arm);
        assert!((f.tool_position() - Vector3::new(0.0, 0.0, 0.534)).norm() < 1e-12);
        let tool = tool_pose_body(&JointVector::zeros(), &p.arm);
        assert!((tool.position_body_m - Vector3::new(0.654, 0.0, 0.10)).norm() < 1e-12);
    }

    #[test]
    fn grasp_posture_tool_and_com_offset() {
        let p = VehicleParams::default();
        let tool = tool_pose_body(&q_grasp(), &p.arm);
        assert!(
            (tool.position_body_m - Vector3::new(0.521, 0.0, 0.278)).norm() < 2e-3,
            "tool at {:?}",
            tool.position_body_m
        );
        let r = com_offset(&q_grasp(), &p);
        assert!((0.11..=0.13).contains(&r.x), "r_oc = {r:?}");
        assert!(r.y.abs() < 1e-12);
        assert!((0.03..=0.05).contains(&r.z), "r_oc = {r:?}");
        let props = mass_properties(&q_grasp(), &p);
        assert!((props.r_oc_body_m - r).norm() < 1e-15);
        assert!((props.total_mass_kg - 4.5).abs() < 1e-12);
    }

    #[test]
    fn inertia_about_c_is_consistent() {
        let p = VehicleParams::default();
        let q = JointVector::from([0.4, -0.3, 0.7, 1.5, -0.2, -0.6, 0.3]);
        let props = mass_properties(&q, &p);
        let i = props.inertia_about_c_kgm2;
        assert!((i - i.transpose()).abs().max() < 1e-15);
        let eig = i.symmetric_eigen().eigenvalues;
        assert!(eig.iter().all(|&e| e > 0.0));
        // Larger than the hex alone, and the arm's forward mass adds most about y and z.
        assert!(i[(1, 1)] > p.hex_inertia_kgm2[1] && i[(2, 2)] > p.hex_inertia_kgm2[2]);

        // Parallel-axis check: inertia about O from point masses + rods equals I_C + m_s(|r|²I − rrᵀ).
        let frames = forward_kinematics(&q, &p.arm).to_body(&p.arm);
        let coms = link_coms_body(&q, &p.arm);
        let mut about_o = p.hex_inertia();
        for (k, c) in coms.iter().enumerate() {
            let m = p.arm.link_mass_kg[k];
            let seg = frames.origins[k + 1] - frames.origins[k];
            // Rod about its centre: m L²/12 across the rod, nothing along it.
            let rod = rod_inertia(m, &seg);
            if seg.norm() > 0.0 {
                let across = seg.cross(&Vector3::new(0.3, -0.7, 0.2)).normalize();
                let expected = m * seg.norm_squared() / 12.0;
                assert!((across.dot(&(rod * across)) - expected).abs() < 1e-15);
                assert!((rod * seg).norm() < 1e-15);
            } else {
                assert_eq!(rod, Matrix3::zeros());
            }
            about_o += rod + parallel_axis(m, c);
        }
        let shifted = i + parallel_axis(props.total_mass_kg, &props.r_oc_body_m);
        assert!((shifted - about_o).abs().max() < 1e-12);
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let p = VehicleParams::default();
        let h = 1e-6;
        for q in [
            q_grasp(),
            JointVector::from([0.3, 0.5, -0.8, 1.1, 0.9, -0.4, 1.2]),
        ] {
            let j = jacobian_body(&q, &p.arm);
            let base = tool_pose_body(&q, &p.arm);
            for i in 0..ARM_DOF {
                let mut qp = q;
                qp[i] += h;
                let mut qm = q;
                qm[i] -= h;
                let (tp, tm) = (tool_pose_body(&qp, &p.arm), tool_pose_body(&qm, &p.arm));
                let dv = (tp.position_body_m - tm.position_body_m) / (2.0 * h);
                // Ṙ Rᵀ = [ω]×.
                let w = (tp.rotation_body - tm.rotation_body) / (2.0 * h)
                    * base.rotation_body.transpose();
                let dw = Vector3::new(w[(2, 1)], w[(0, 2)], w[(1, 0)]);
                assert!(
                    (j.fixed_view::<3, 1>(0, i) - dv).norm() < 1e-8,
                    "J_v col {i}"
                );
                assert!(
                    (j.fixed_view::<3, 1>(3, i) - dw).norm() < 1e-8,
                    "J_ω col {i}"
                );
            }
        }
    }

    #[test]
    fn limits() {
        let p = VehicleParams::default();
        let q = JointVector::from([3.0, -2.0, 0.0, f64::NAN, 0.0, 0.0, 0.0]);
        assert!(!within_limits(&q, &p.arm));
        let c = clamp_to_limits(&q, &p.arm);
        assert!(within_limits(&c, &p.arm));
        assert_eq!(c[0], 2.6);
        assert_eq!(c[1], -1.75);
        assert_eq!(c[3], 0.0);
        assert!(within_limits(&q_grasp(), &p.arm));
    }
}
