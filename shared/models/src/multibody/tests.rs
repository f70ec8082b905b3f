use super::*;
use crate::arm::{mass_properties, tool_pose_body, JointVector};
use crate::params::{VehicleParams, ARM_DOF};
use crate::rigid_body::RigidBodyState;
use nalgebra::{UnitQuaternion, Vector3};

const DT: f64 = 0.001;
const NO_FORCES: [Vector3<f64>; ARM_DOF] = [Vector3::new(0.0, 0.0, 0.0); ARM_DOF];

fn q_grasp() -> JointVector {
    JointVector::from([0.0, -0.3, 0.0, 1.5, 0.0, -0.6, 0.0])
}

fn system(base: &BaseState, q0: &JointVector) -> FloatingBase {
    FloatingBase::new(
        &VehicleParams::default(),
        &MultibodyConfig::default(),
        base,
        q0,
    )
    .expect("valid")
}

/// One DT step with no rotor wrench, no gravity and no forces on the links.
fn step_without_loads(fb: &mut FloatingBase, drive: &JointDrive) {
    fb.step(DT, &BaseWrench::default(), drive, false, &NO_FORCES)
        .expect("valid step");
}

/// Smooth velocity command: every joint swings at its own frequency (0.3–0.6 Hz), |q̇| ≤ 1.2 rad/s.
fn swing_command(t: f64) -> JointVector {
    JointVector::from_fn(|i, _| {
        let f = 0.3 + 0.05 * i as f64;
        let w = 2.0 * std::f64::consts::PI * f;
        let amp = (1.2 / w).min(0.5);
        amp * w * (w * t + 0.3 * i as f64).cos() * (1.0 - (-t / 0.2).exp())
    })
}

#[test]
fn multibody_mass_properties_match_arm_model() {
    for q in [
        JointVector::zeros(),
        q_grasp(),
        JointVector::from([0.4, -0.3, 0.7, 1.5, -0.2, -0.6, 0.3]),
    ] {
        let fb = system(&BaseState::default(), &q);
        let a = fb.mass_properties();
        let b = mass_properties(&q, fb.params());
        assert!((a.r_oc_body_m - b.r_oc_body_m).norm() < 1e-15);
        assert!(
            (a.inertia_about_c_kgm2 - b.inertia_about_c_kgm2)
                .abs()
                .max()
                < 1e-14
        );
        assert!((fb.com_offset() - crate::arm::com_offset(&q, fb.params())).norm() < 1e-15);
        let tool = tool_pose_body(&q, &fb.params().arm).position_body_m;
        assert!((fb.tool_position_world() - tool).norm() < 1e-15);
    }
}

#[test]
fn free_floating_arm_motion_conserves_momentum_and_com() {
    for use_servo in [true, false] {
        let mut fb = system(&BaseState::default(), &q_grasp());
        let c0 = fb.com_position_world();
        let tool0 = fb.tool_position_world();
        let (mut max_dp, mut max_dl, mut max_dc) = (0.0_f64, 0.0_f64, 0.0_f64);
        let (mut p_scale, mut l_scale) = (0.0_f64, 0.0_f64);
        let (mut max_tool, mut max_rate) = (0.0_f64, 0.0_f64);
        for k in 0..3000 {
            let t = k as f64 * DT;
            let drive = if use_servo {
                JointDrive::Velocity(swing_command(t))
            } else {
                // The derivative of the same smooth command, prescribed directly.
                JointDrive::Acceleration((swing_command(t + DT) - swing_command(t)) / DT)
            };
            step_without_loads(&mut fb, &drive);
            let m = fb.total_momentum();
            let (p_rel, l_rel) = fb.arm_relative_momentum_body();
            p_scale = p_scale.max(p_rel.norm());
            l_scale = l_scale.max(l_rel.norm());
            max_dp = max_dp.max(m.linear_world_kgmps.norm());
            max_dl = max_dl.max(m.angular_about_com_world_kgm2ps.norm());
            max_dc = max_dc.max((fb.com_position_world() - c0).norm());
            max_tool = max_tool.max((fb.tool_position_world() - tool0).norm());
            max_rate = max_rate.max(fb.body_rate().norm());
        }
        println!(
            "servo={use_servo}: |P| max {max_dp:.3e} (arm scale {p_scale:.3}, rel {:.3e}), \
             |L_C| max {max_dl:.3e} (arm scale {l_scale:.3}, rel {:.3e}), CoM moved {max_dc:.3e} m, \
             tool moved up to {max_tool:.3} m, base rate up to {max_rate:.3} rad/s",
            max_dp / p_scale,
            max_dl / l_scale
        );
        assert!(p_scale > 0.3 && l_scale > 0.05, "the arm really moved");
        assert!(
            max_tool > 0.1 && max_rate > 0.05,
            "and the base really reacted"
        );
        assert!(max_dp / p_scale < 1e-9, "linear momentum drift {max_dp}");
        assert!(max_dl / l_scale < 1e-6, "angular momentum drift {max_dl}");
        assert!(max_dc < 1e-9, "CoM moved {max_dc} m");
        assert!((fb.attitude().quaternion().norm() - 1.0).abs() < 1e-15);
    }
}

#[test]
fn spinning_drifting_free_body_with_moving_arm_conserves_momentum() {
    let base = BaseState {
        position_o_m: Vector3::new(1.0, -2.0, -3.0),
        velocity_o_mps: Vector3::new(0.4, -0.2, 0.1),
        attitude: UnitQuaternion::from_euler_angles(0.2, -0.1, 0.7),
        body_rate_radps: Vector3::new(0.8, -1.1, 0.6),
    };
    let mut fb = system(&base, &q_grasp());
    let m0 = fb.total_momentum();
    let v_c0 = fb.com_velocity_world();
    let c0 = fb.com_position_world();
    let (mut dp, mut dl) = (0.0_f64, 0.0_f64);
    for k in 0..3000 {
        let cmd = swing_command(k as f64 * DT);
        step_without_loads(&mut fb, &JointDrive::Velocity(cmd));
        let m = fb.total_momentum();
        dp = dp.max((m.linear_world_kgmps - m0.linear_world_kgmps).norm());
        dl = dl.max((m.angular_about_com_world_kgm2ps - m0.angular_about_com_world_kgm2ps).norm());
    }
    let dc = (fb.com_position_world() - (c0 + v_c0 * 3.0)).norm();
    let (rp, rl) = (
        dp / m0.linear_world_kgmps.norm(),
        dl / m0.angular_about_com_world_kgm2ps.norm(),
    );
    println!(
        "spinning: rel drift |ΔP| {rp:.3e}, |ΔL_C| {rl:.3e}, CoM off straight line {dc:.3e} m"
    );
    assert!(rp < 1e-9 && rl < 1e-6 && dc < 1e-9);
}

/// The plant's imperfections: the hex's CoM off O (MODEL.md §8's ±2 cm) and a carried object.
fn offset_params() -> VehicleParams {
    VehicleParams {
        hex_com_offset_m: [0.02, -0.015, 0.01],
        ..VehicleParams::default()
    }
}

#[test]
fn an_offset_hex_com_and_a_carried_object_still_conserve_momentum() {
    let base = BaseState {
        velocity_o_mps: Vector3::new(0.4, -0.2, 0.1),
        body_rate_radps: Vector3::new(0.8, -1.1, 0.6),
        ..BaseState::default()
    };
    let mut fb = FloatingBase::new(
        &offset_params(),
        &MultibodyConfig::default(),
        &base,
        &q_grasp(),
    )
    .unwrap();
    fb.set_payload_kg(0.3).unwrap();
    assert!((fb.params().total_mass_kg() - 4.8).abs() < 1e-12);
    let m0 = fb.total_momentum();
    let c0 = fb.com_position_world();
    let v_c0 = fb.com_velocity_world();
    let (mut dp, mut dl) = (0.0_f64, 0.0_f64);
    for k in 0..3000 {
        step_without_loads(&mut fb, &JointDrive::Velocity(swing_command(k as f64 * DT)));
        let m = fb.total_momentum();
        dp = dp.max((m.linear_world_kgmps - m0.linear_world_kgmps).norm());
        dl = dl.max((m.angular_about_com_world_kgm2ps - m0.angular_about_com_world_kgm2ps).norm());
    }
    let dc = (fb.com_position_world() - (c0 + v_c0 * 3.0)).norm();
    assert!(dp / m0.linear_world_kgmps.norm() < 1e-9, "{dp}");
    assert!(dl / m0.angular_about_com_world_kgm2ps.norm() < 1e-6, "{dl}");
    assert!(dc < 1e-9, "{dc}");
}

#[test]
fn the_hex_com_offset_and_the_object_move_the_system_com_exactly() {
    let q = q_grasp();
    let plain = system(&BaseState::default(), &q);
    let mut fb = FloatingBase::new(
        &offset_params(),
        &MultibodyConfig::default(),
        &BaseState::default(),
        &q,
    )
    .unwrap();
    let m_hex = fb.params().hex_mass_kg;
    let m_s = fb.params().total_mass_kg();
    let c_h = Vector3::from(offset_params().hex_com_offset_m);
    // r_oc = (Σ m_i c_i + m_h c_h) / m_s, the same in the multibody and the arm model.
    let expected = plain.com_offset() + c_h * (m_hex / m_s);
    assert!((fb.com_offset() - expected).norm() < 1e-15);
    assert!((fb.com_offset() - crate::arm::com_offset(&q, fb.params())).norm() < 1e-15);
    let a = fb.mass_properties();
    let b = mass_properties(&q, fb.params());
    assert!(
        (a.inertia_about_c_kgm2 - b.inertia_about_c_kgm2)
            .abs()
            .max()
            < 1e-14
    );
    // A 0.3 kg object at the tool: the CoM moves by its first moment.
    let tool = tool_pose_body(&q, &fb.params().arm).position_body_m;
    let before = fb.com_offset();
    fb.set_payload_kg(0.3).unwrap();
    let moved = (before * m_s + tool * 0.3) / (m_s + 0.3);
    assert!((fb.com_offset() - moved).norm() < 1e-12);
    assert_eq!(fb.payload_kg(), 0.3);
    // A ground restart keeps what is carried; putting it down gives the body back.
    fb.restart_at(&MultibodyConfig::default(), &BaseState::default(), &q)
        .unwrap();
    assert_eq!(fb.payload_kg(), 0.3);
    assert!((fb.com_offset() - moved).norm() < 1e-12);
    fb.set_payload_kg(0.0).unwrap();
    assert_eq!(
        fb.com_offset(),
        before,
        "exactly the body without the object"
    );
    assert!(fb.set_payload_kg(-1.0).is_err() && fb.set_payload_kg(f64::NAN).is_err());
    // Hovering with the thrust through O, the hex's weight 2 cm forward pitches the nose down.
    let fwd = VehicleParams {
        hex_com_offset_m: [0.02, 0.0, 0.0],
        ..VehicleParams::default()
    };
    let level =
        FloatingBase::new(&fwd, &MultibodyConfig::default(), &BaseState::default(), &q).unwrap();
    let nominal = system(&BaseState::default(), &q);
    let thrust = BaseWrench {
        force_body_n: Vector3::new(0.0, 0.0, -fwd.total_mass_kg() * fwd.gravity_mps2),
        torque_about_o_nm: Vector3::zeros(),
    };
    let hold = JointVector::zeros();
    let pitch = |b: &FloatingBase| {
        b.evaluate_accelerations(&thrust, &hold, true, &NO_FORCES)
            .unwrap()
            .angular_body_radps2
            .y
    };
    assert!(
        pitch(&level) < pitch(&nominal) - 0.5,
        "{} vs {}",
        pitch(&level),
        pitch(&nominal)
    );
}

#[test]
fn external_forces_change_momentum_as_newton_says() {
    // Gravity on, a world force on link 7: dP/dt = m_s g + f, and the CoM follows exactly.
    let mut fb = system(&BaseState::default(), &q_grasp());
    let mut forces = NO_FORCES;
    forces[ARM_DOF - 1] = Vector3::new(2.0, -1.0, 0.5);
    let p0 = fb.total_momentum().linear_world_kgmps;
    let c0 = fb.com_position_world();
    let m_s = fb.params().total_mass_kg();
    let total = Vector3::new(0.0, 0.0, m_s * fb.params().gravity_mps2) + forces[ARM_DOF - 1];
    for k in 0..1000 {
        fb.step(
            DT,
            &BaseWrench::default(),
            &JointDrive::Velocity(swing_command(k as f64 * DT)),
            true,
            &forces,
        )
        .expect("valid step");
    }
    let t = 1.0;
    let dp = (fb.total_momentum().linear_world_kgmps - (p0 + total * t)).norm();
    let dc = (fb.com_position_world() - (c0 + total / m_s * (0.5 * t * t))).norm();
    println!("external force: |ΔP − F t| {dp:.3e}, CoM error {dc:.3e} m");
    assert!(dp < 1e-9 && dc < 1e-9, "{dp} {dc}");
}

#[test]
fn link_velocities_match_finite_differences() {
    let base = BaseState {
        velocity_o_mps: Vector3::new(0.3, -0.4, 0.2),
        attitude: UnitQuaternion::from_euler_angles(0.15, -0.25, 1.2),
        body_rate_radps: Vector3::new(0.9, -1.4, 2.1),
        ..Default::default()
    };
    let mut fb = system(&base, &q_grasp());
    let cmd = JointDrive::Velocity(JointVector::from([0.5, -0.7, 0.9, 0.4, -1.1, 0.6, 1.3]));
    for _ in 0..100 {
        step_without_loads(&mut fb, &cmd);
    }
    let h = 1e-6;
    let (x0, v0) = (
        fb.link_com_positions_world(),
        fb.link_com_velocities_world(),
    );
    let mut s1 = fb.clone();
    s1.step(h, &BaseWrench::default(), &cmd, false, &NO_FORCES)
        .expect("valid step");
    let mut s2 = s1.clone();
    s2.step(h, &BaseWrench::default(), &cmd, false, &NO_FORCES)
        .expect("valid step");
    let (x1, x2) = (s1.link_com_positions_world(), s2.link_com_positions_world());
    // Second-order one-sided difference.
    let worst = (0..ARM_DOF)
        .map(|i| ((x1[i] * 4.0 - x0[i] * 3.0 - x2[i]) / (2.0 * h) - v0[i]).norm())
        .fold(0.0_f64, f64::max);
    let v_max = v0.iter().map(|v| v.norm()).fold(0.0_f64, f64::max);
    println!(
        "link CoM velocity vs finite difference: worst {worst:.3e} m/s (|v| up to {v_max:.3})"
    );
    assert!(worst < 1e-7, "{worst}");
}

#[test]
fn frozen_arm_matches_rigid_body_model() {
    let p = VehicleParams::default();
    let q = JointVector::from([0.4, -0.3, 0.7, 1.5, -0.2, -0.6, 0.3]);
    let base = BaseState {
        position_o_m: Vector3::new(0.5, 1.0, -2.0),
        velocity_o_mps: Vector3::new(0.3, -0.4, 0.2),
        attitude: UnitQuaternion::from_euler_angles(0.15, -0.25, 1.2),
        body_rate_radps: Vector3::new(0.9, -1.4, 2.1),
    };
    let fb = system(&base, &q);
    let props = mass_properties(&q, &p);
    let r_oc = props.r_oc_body_m;
    let rb = RigidBodyState::from_reference_point(
        base.position_o_m,
        base.velocity_o_mps,
        base.attitude,
        base.body_rate_radps,
        &r_oc,
    );
    let mut worst = 0.0_f64;
    for (wrench, gravity_on) in [
        (
            BaseWrench {
                force_body_n: Vector3::new(1.5, -0.7, -46.0),
                torque_about_o_nm: Vector3::new(0.3, -5.2, 0.15),
            },
            true,
        ),
        (
            BaseWrench {
                force_body_n: Vector3::new(-3.0, 2.0, -20.0),
                torque_about_o_nm: Vector3::new(-1.0, 0.4, 0.8),
            },
            false,
        ),
    ] {
        let mb = fb
            .evaluate_accelerations(&wrench, &JointVector::zeros(), gravity_on, &NO_FORCES)
            .expect("valid");
        let g = if gravity_on { p.gravity_mps2 } else { 0.0 };
        let force_world =
            base.attitude * wrench.force_body_n + Vector3::new(0.0, 0.0, props.total_mass_kg * g);
        let torque_c = wrench.torque_about_o_nm - r_oc.cross(&wrench.force_body_n);
        let acc = rb
            .accelerations(
                props.total_mass_kg,
                &force_world,
                &torque_c,
                &props.inertia_about_c_kgm2,
            )
            .expect("valid");
        let a_o = rb.reference_point_acceleration(
            &r_oc,
            &acc.linear_c_world_mps2,
            &acc.angular_body_radps2,
        );
        let e_lin = (mb.linear_o_world_mps2 - a_o).norm();
        let e_ang = (mb.angular_body_radps2 - acc.angular_body_radps2).norm();
        println!(
            "frozen arm (gravity {gravity_on}): |Δa_O| {e_lin:.3e} m/s², |Δω̇| {e_ang:.3e} rad/s² \
             (|a_O| {:.3}, |ω̇| {:.3})",
            a_o.norm(),
            acc.angular_body_radps2.norm()
        );
        worst = worst.max(e_lin).max(e_ang);
    }
    assert!(worst < 1e-9, "{worst}");
}

#[test]
fn hover_is_still_and_moving_arm_pitches_the_base() {
    let p = VehicleParams::default();
    let mut fb = system(&BaseState::default(), &q_grasp());
    let f_t = p.total_mass_kg() * p.gravity_mps2;
    let thrust = Vector3::new(0.0, 0.0, -f_t);
    let hover = BaseWrench {
        force_body_n: thrust,
        torque_about_o_nm: fb.com_offset().cross(&thrust),
    };
    let still = fb
        .evaluate_accelerations(&hover, &JointVector::zeros(), true, &NO_FORCES)
        .expect("valid");
    println!(
        "hover, arm still: |a_O| {:.3e} m/s², |ω̇| {:.3e} rad/s² (static pitch torque {:.3} N·m)",
        still.linear_o_world_mps2.norm(),
        still.angular_body_radps2.norm(),
        hover.torque_about_o_nm.y
    );
    assert!(still.linear_o_world_mps2.norm() < 1e-12);
    assert!(still.angular_body_radps2.norm() < 1e-12);

    // Joint 2 turns about body −y: q̈_2 > 0 swings the (forward) arm down, so the base must pitch up.
    let mut qdd = JointVector::zeros();
    qdd[1] = 5.0;
    let react = fb
        .evaluate_accelerations(&hover, &qdd, true, &NO_FORCES)
        .expect("valid");
    let wd = react.angular_body_radps2;
    println!(
        "hover, q̈_2 = 5 rad/s²: ω̇ = ({:.4}, {:.4}, {:.4}) rad/s², a_O = {:?} m/s²",
        wd.x, wd.y, wd.z, react.linear_o_world_mps2
    );
    assert!(wd.y > 0.1, "base pitches up, ω̇_y = {}", wd.y);
    assert!(wd.x.abs() < 1e-12 && wd.z.abs() < 1e-12, "planar motion");
    // The hover forces balance, so the system CoM must not accelerate while the base reacts:
    // the momentum rate over a short step is zero (up to the O(h²) tilt of the thrust as the base turns).
    let mut probe = fb.clone();
    let h = 1e-6;
    probe
        .step(h, &hover, &JointDrive::Acceleration(qdd), true, &NO_FORCES)
        .expect("valid step");
    let a_c = (probe.total_momentum().linear_world_kgmps - fb.total_momentum().linear_world_kgmps)
        / (h * p.total_mass_kg());
    println!(
        "hover, q̈_2 = 5 rad/s²: system CoM acceleration {:.3e} m/s²",
        a_c.norm()
    );
    assert!(a_c.norm() < 1e-9, "CoM acceleration {a_c:?}");

    // Over time: lowering the arm with the hover wrench held makes the base pitch up.
    let mut cmd = JointVector::zeros();
    cmd[1] = 0.8;
    for _ in 0..300 {
        fb.step(DT, &hover, &JointDrive::Velocity(cmd), true, &NO_FORCES)
            .expect("valid step");
    }
    let (_, pitch, _) = fb.attitude().euler_angles();
    println!(
        "after 0.3 s of q̇_2 → 0.8 rad/s: pitch {:.4} rad, ω_y {:.4} rad/s",
        pitch,
        fb.body_rate().y
    );
    assert!(pitch > 0.01 && fb.body_rate().y > 0.0);
}

#[test]
fn servo_respects_velocity_and_position_limits() {
    let cfg = MultibodyConfig::default();
    let p = VehicleParams::default();
    let mut fb = system(&BaseState::default(), &JointVector::zeros());

    // First-order response far from the limits: q̇(τ) = (1 − e^{−1})·command.
    let mut cmd = JointVector::zeros();
    cmd[0] = 1.0;
    let n_tau = (cfg.joint_time_constant_s / DT).round() as usize;
    for _ in 0..n_tau {
        step_without_loads(&mut fb, &JointDrive::Velocity(cmd));
    }
    let expected = 1.0 - (-1.0_f64).exp();
    println!(
        "servo: q̇_1(τ) = {:.6} (expected {expected:.6})",
        fb.joint_velocities()[0]
    );
    assert!((fb.joint_velocities()[0] - expected).abs() < 1e-12);

    for sign in [1.0, -1.0] {
        let cmd = JointVector::repeat(10.0 * sign);
        let (mut max_v, mut max_excess) = (0.0_f64, f64::NEG_INFINITY);
        for _ in 0..6000 {
            step_without_loads(&mut fb, &JointDrive::Velocity(cmd));
            let (q, qd) = (fb.joint_positions(), fb.joint_velocities());
            for i in 0..ARM_DOF {
                max_v = max_v.max(qd[i].abs());
                let excess = (q[i] - p.arm.joint_max_rad[i]).max(p.arm.joint_min_rad[i] - q[i]);
                max_excess = max_excess.max(excess);
            }
        }
        let (q, qd) = (fb.joint_positions(), fb.joint_velocities());
        let gap = (0..ARM_DOF)
            .map(|i| {
                if sign > 0.0 {
                    p.arm.joint_max_rad[i] - q[i]
                } else {
                    q[i] - p.arm.joint_min_rad[i]
                }
            })
            .fold(0.0_f64, f64::max);
        println!(
            "servo, command {:+} rad/s: max |q̇| {max_v:.6}, max excess over a limit {max_excess:.3e} rad, \
             after 6 s largest gap to the limit {gap:.3e} rad, |q̇| {:.3e}",
            10.0 * sign,
            qd.amax()
        );
        assert!(max_v <= 1.5 + 1e-12, "velocity limit, {max_v}");
        assert!(max_v > 1.49, "the joints did run at the limit");
        assert!(max_excess <= 1e-12, "position limit, {max_excess}");
        assert!(gap < 1e-3 && qd.amax() < 1e-2, "stopped at the limit");
    }
}

#[test]
fn gripper_opens_and_closes_at_its_rate() {
    let cfg = MultibodyConfig::default();
    let mut fb = system(&BaseState::default(), &q_grasp());
    assert_eq!(fb.gripper().opening_m(), 0.12);
    assert!(fb.gripper().is_fully_open());
    fb.servo_mut().gripper_mut().command(GripperCommand::Close);
    let hold = JointDrive::Velocity(JointVector::zeros());
    for _ in 0..500 {
        step_without_loads(&mut fb, &hold);
    }
    let half = fb.gripper().opening_m();
    println!("gripper: 0.5 s after Close: {half:.6} m");
    assert!((half - (0.12 - 0.5 * cfg.gripper_rate_mps)).abs() < 1e-9);
    for _ in 0..1000 {
        step_without_loads(&mut fb, &hold);
    }
    assert!(fb.gripper().is_closed() && fb.gripper().opening_m() == 0.0);
    fb.servo_mut().gripper_mut().command(GripperCommand::Open);
    for _ in 0..600 {
        step_without_loads(&mut fb, &hold);
    }
    let reopened = fb.gripper().opening_m();
    println!("gripper: 0.6 s after Open: {reopened:.6} m");
    assert!((reopened - 0.6 * cfg.gripper_rate_mps).abs() < 1e-9);
    let mut g = *fb.gripper();
    g.set_target_opening(0.5);
    assert_eq!(g.target_opening_m(), 0.12);
    g.set_target_opening(-1.0);
    assert_eq!(g.target_opening_m(), 0.0);
}

#[test]
fn bad_inputs_are_refused_and_state_kept() {
    let mut fb = system(&BaseState::default(), &q_grasp());
    let before = fb.clone();
    let z = JointDrive::Velocity(JointVector::zeros());
    assert!(fb
        .step(0.0, &BaseWrench::default(), &z, true, &NO_FORCES)
        .is_err());
    let bad = BaseWrench {
        force_body_n: Vector3::new(f64::NAN, 0.0, 0.0),
        ..Default::default()
    };
    assert!(fb.step(DT, &bad, &z, true, &NO_FORCES).is_err());
    let mut forces = NO_FORCES;
    forces[3].x = f64::INFINITY;
    assert!(fb
        .step(DT, &BaseWrench::default(), &z, true, &forces)
        .is_err());
    let mut nan_q = JointVector::zeros();
    nan_q[2] = f64::NAN;
    for drive in [JointDrive::Velocity(nan_q), JointDrive::Acceleration(nan_q)] {
        assert!(fb
            .step(DT, &BaseWrench::default(), &drive, true, &NO_FORCES)
            .is_err());
    }
    assert_eq!(fb, before);

    let cfg = MultibodyConfig {
        joint_limit_gain_per_s: 10.0,
        ..Default::default()
    };
    assert_eq!(
        cfg.validate().unwrap_err().field(),
        "joint_limit_gain_per_s"
    );
    let cfg = MultibodyConfig {
        gripper_rate_mps: 0.0,
        ..Default::default()
    };
    assert_eq!(cfg.validate().unwrap_err().field(), "gripper_rate_mps");
}

/// Ground contact restarts the body in place without re-checking the parameters: the state
/// afterwards is the one a new body at that base and posture has, to the bit.
#[test]
fn a_restart_in_place_equals_a_new_body_at_that_state() {
    let start = BaseState {
        position_o_m: Vector3::new(0.1, -0.2, 1.0),
        velocity_o_mps: Vector3::new(0.3, 0.0, -0.1),
        attitude: UnitQuaternion::from_euler_angles(0.05, -0.02, 0.4),
        body_rate_radps: Vector3::new(0.1, 0.2, -0.3),
    };
    let mut fb = system(&start, &q_grasp());
    let drive = JointDrive::Velocity(JointVector::from_element(0.2));
    for _ in 0..50 {
        step_without_loads(&mut fb, &drive);
    }
    let landed = BaseState {
        position_o_m: Vector3::new(0.1, -0.2, 0.0),
        velocity_o_mps: Vector3::zeros(),
        attitude: UnitQuaternion::from_euler_angles(0.0, 0.0, 0.4),
        body_rate_radps: Vector3::zeros(),
    };
    let q = fb.joint_positions();
    fb.restart_at(&MultibodyConfig::default(), &landed, &q)
        .expect("finite");
    let fresh = system(&landed, &q);
    assert_eq!(fb.base_state(), fresh.base_state());
    assert_eq!(fb.joint_positions(), fresh.joint_positions());
    assert_eq!(fb.joint_velocities(), fresh.joint_velocities());
    assert_eq!(fb.accelerations(), fresh.accelerations());
    // A state that is not finite is refused, as `new` refuses it.
    let mut bad = landed;
    bad.velocity_o_mps.x = f64::NAN;
    assert!(fb
        .restart_at(&MultibodyConfig::default(), &bad, &q)
        .is_err());
}

#[test]
fn a_cached_posture_is_the_posture_of_the_newest_q_bit_for_bit() {
    use super::newton_euler::{Posture, PostureCache};
    let arm = crate::params::VehicleParams::default().arm;
    let q1 = JointVector::from_fn(|i, _| 0.1 * i as f64);
    let mut q2 = q1;
    q2[3] += 1e-9;
    let mut cache = PostureCache::default();
    for q in [q1, q1, q2, q1] {
        let fresh = Posture::of(&arm, &q);
        let cached = *cache.get(&arm, &q);
        assert_eq!(format!("{fresh:?}"), format!("{cached:?}"), "q {q:?}");
    }
}

/// The tool and the CoM come from the frames the body keeps with its state: they must be what
/// the forward kinematics and the link pass give at the state's q, bit for bit, after steps of a
/// moving arm, a payload picked up and put down, and a restart in place.
#[test]
fn the_frames_kept_with_the_state_give_the_tool_and_the_com_bit_for_bit() {
    fn check(fb: &FloatingBase, when: &str) {
        let q = fb.joint_positions();
        let tool = tool_pose_body(&q, &fb.params().arm).position_body_m;
        assert_eq!(fb.tool_position_body(), tool, "tool, {when}");
        assert_eq!(
            fb.com_offset(),
            fb.mass_properties().r_oc_body_m,
            "r_oc, {when}"
        );
        let world =
            fb.reference_point_position() + fb.attitude().to_rotation_matrix().into_inner() * tool;
        assert_eq!(fb.tool_position_world(), world, "tool in the world, {when}");
    }
    let start = BaseState {
        position_o_m: Vector3::new(0.1, -0.2, 1.0),
        attitude: UnitQuaternion::from_euler_angles(0.05, -0.02, 0.4),
        ..BaseState::default()
    };
    let mut fb = FloatingBase::new(
        &offset_params(),
        &MultibodyConfig::default(),
        &start,
        &q_grasp(),
    )
    .expect("valid");
    check(&fb, "at the start");
    for k in 0..200 {
        let drive = JointDrive::Velocity(swing_command(k as f64 * DT));
        step_without_loads(&mut fb, &drive);
        if k == 80 {
            fb.set_payload_kg(0.3).expect("a mass");
            check(&fb, "with the payload");
        }
        if k == 150 {
            fb.set_payload_kg(0.0).expect("none");
        }
    }
    check(&fb, "after 200 steps of a moving arm");
    // Restart at another posture than the one the swing left: frames kept from before would
    // give the wrong tool.
    let swung_tool = fb.tool_position_body();
    fb.restart_at(&MultibodyConfig::default(), &start, &q_grasp())
        .expect("finite");
    assert_ne!(
        fb.tool_position_body(),
        swung_tool,
        "the restart moved the arm"
    );
    check(&fb, "after a restart");
    // A refused step leaves the state, and with it the frames, as they were.
    let before = fb.tool_position_body();
    assert!(fb
        .step(
            f64::NAN,
            &BaseWrench::default(),
            &JointDrive::Velocity(JointVector::zeros()),
            false,
            &NO_FORCES
        )
        .is_err());
    assert_eq!(fb.tool_position_body(), before);
    check(&fb, "after a refused step");
}
