//! Inner loop: attitude law ν2 = Φ̈_d − K e_Φ and the feedback linearisation (13), written about the CoM C.
//!
//! The rigid body rotates about C: I_C ω̇ = τ_C − ω × I_C ω. With ω = W Φ̇, ω̇ = W Φ̈ + Ẇ Φ̇, so
//! Φ̈ = ν2 needs τ_C = I_C(W ν2 + Ẇ Φ̇) + ω × I_C ω. The rotors produce their torque about O, and the thrust
//! (0, 0, −F_t) applied at O adds −r_oc × (0, 0, −F_t) about C; the rotors must therefore produce
//! τ_O = τ_C + r_oc × (0, 0, −F_t). This is the paper's −r_oc × Rᵀ m_s g e3 term of (13), with the thrust
//! instead of the weight (they agree at hover; this form is exact for the rigid body about C).

use crate::euler::{w_matrix, w_matrix_dot, wrap_angle};
use nalgebra::{Matrix3, Vector3, Vector4};

/// Per-axis PD gains (roll, pitch, yaw), u_i = −k_p e_i − k_d ė_i.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AttitudeGains {
    pub k_p: Vector3<f64>,
    pub k_d: Vector3<f64>,
}

/// e_Φ = Φ − Φ_d with the yaw error wrapped into (−π, π] (roll and pitch are used as they are).
pub fn attitude_error(euler: &Vector3<f64>, euler_d: &Vector3<f64>) -> Vector3<f64> {
    let e = euler - euler_d;
    Vector3::new(e.x, e.y, wrap_angle(e.z))
}

/// ν2 = Φ̈_d − k_p∘e_Φ − k_d∘(Φ̇ − Φ̇_d).
pub fn attitude_law(
    euler: &Vector3<f64>,
    euler_rate: &Vector3<f64>,
    euler_d: &Vector3<f64>,
    euler_rate_d: &Vector3<f64>,
    euler_acc_d: &Vector3<f64>,
    gains: &AttitudeGains,
) -> Vector3<f64> {
    let e = attitude_error(euler, euler_d);
    let e_rate = euler_rate - euler_rate_d;
    euler_acc_d - gains.k_p.component_mul(&e) - gains.k_d.component_mul(&e_rate)
}

/// (13) about C: the body torque about O the rotors must produce so that Φ̈ = ν2, given the total thrust.
pub fn feedback_linearisation(
    nu2: &Vector3<f64>,
    euler: &Vector3<f64>,
    euler_rate: &Vector3<f64>,
    body_rate: &Vector3<f64>,
    inertia_about_c: &Matrix3<f64>,
    r_oc_body: &Vector3<f64>,
    thrust_n: f64,
) -> Vector3<f64> {
    let omega_dot = w_matrix(euler) * nu2 + w_matrix_dot(euler, euler_rate) * euler_rate;
    rate_torque(&omega_dot, body_rate, inertia_about_c, r_oc_body, thrust_n)
}

/// The body torque about O the rotors must produce for the body angular acceleration
/// `omega_dot` about C: I_C ω̇ + ω × I_C ω, plus r_oc × (0, 0, −F_t) (the thrust applied at O).
pub fn rate_torque(
    omega_dot: &Vector3<f64>,
    body_rate: &Vector3<f64>,
    inertia_about_c: &Matrix3<f64>,
    r_oc_body: &Vector3<f64>,
    thrust_n: f64,
) -> Vector3<f64> {
    let tau_c = inertia_about_c * omega_dot + body_rate.cross(&(inertia_about_c * body_rate));
    tau_c + r_oc_body.cross(&Vector3::new(0.0, 0.0, -thrust_n))
}

/// The attitude loop split as an autopilot splits it, for body-rate setpoints: the outer
/// proportional loop (ours) asks for the body rate ω_d = W(Φ)·(−k_att∘e_Φ), the autopilot's rate
/// loop flies ω̇_d = k_rate∘(ω_d − ω) ([`rate_loop`]). With k_att = k_p/k_d and k_rate = k_d
/// the cascade is the PD law ν2 = −k_p∘e_Φ − k_d∘Φ̇ wherever W(Φ) ≈ I (near hover), so the
/// same gains fly both ways.
pub fn rate_setpoint_from_attitude(
    euler: &Vector3<f64>,
    euler_d: &Vector3<f64>,
    k_att: &Vector3<f64>,
) -> Vector3<f64> {
    let euler_rate_d = -k_att.component_mul(&attitude_error(euler, euler_d));
    w_matrix(euler) * euler_rate_d
}

/// `rate` within `max` on every axis: roll and pitch scaled together (the tilt's direction
/// kept), yaw on its own, so that a large heading change does not slow the tilt the position
/// loop asks for (PX4 likewise gives roll and pitch priority over yaw). Whether it was scaled.
pub fn limit_body_rate(rate: &Vector3<f64>, max: &Vector3<f64>) -> (Vector3<f64>, bool) {
    let ratio = |i: usize| {
        if rate[i].abs() > max[i] {
            max[i] / rate[i].abs()
        } else {
            1.0
        }
    };
    let tilt = ratio(0).min(ratio(1));
    let yaw = ratio(2);
    let limited = Vector3::new(rate.x * tilt, rate.y * tilt, rate.z * yaw);
    (limited, tilt < 1.0 || yaw < 1.0)
}

/// The outer loop's gain of the cascade equal to a PD law: k_p/k_d per axis (rad/s per rad).
pub fn cascade_attitude_gain(gains: &AttitudeGains) -> Vector3<f64> {
    gains.k_p.component_div(&gains.k_d)
}

/// A rate loop's body angular acceleration: ω̇_d = k_rate∘(ω_d − ω).
pub fn rate_loop(
    body_rate: &Vector3<f64>,
    body_rate_d: &Vector3<f64>,
    k_rate: &Vector3<f64>,
) -> Vector3<f64> {
    k_rate.component_mul(&(body_rate_d - body_rate))
}

/// Below this |cos θ| (pitch within about 0.06° of ±90°) W(Φ) is taken as singular.
const EULER_SINGULAR_COS: f64 = 1e-3;

/// The ν2 the rotors actually give when the mixer could not produce the wrench asked for,
/// `wrench_commanded` = [F, τx, τy, τz] about O (the thrust and (13)'s torque), and gave
/// `wrench_achieved` instead (its clamped rotor speeds through M). (13) is affine in ν2 with the
/// thrust in its offset, τ = J·W(Φ)·ν2 + c − r_oc × F e3, so
/// ν2_achieved = ν2 + (J·W)⁻¹ (τ_achieved − τ_commanded + r_oc × (F_achieved − F_commanded) e3).
///
/// What the rotational disturbance observer must be told was applied: told the commanded ν2
/// while the mixer gives up yaw, it reads the shortfall as a disturbance, its AF term asks for
/// more of what cannot be given, and the loop winds up until the vehicle is lost (seed 59,
/// README "Sweeps"). Near W's singularity (pitch ±90°, the vehicle already lost) the inverse
/// means nothing and the commanded ν2 is returned.
pub fn achieved_nu2(
    nu2_commanded: &Vector3<f64>,
    wrench_commanded: &Vector4<f64>,
    wrench_achieved: &Vector4<f64>,
    euler: &Vector3<f64>,
    inertia_about_c: &Matrix3<f64>,
    r_oc_body: &Vector3<f64>,
) -> Vector3<f64> {
    if euler.y.cos().abs() < EULER_SINGULAR_COS {
        return *nu2_commanded;
    }
    let Some(inv) = (inertia_about_c * w_matrix(euler)).try_inverse() else {
        return *nu2_commanded;
    };
    let torque_shortfall = wrench_achieved.fixed_rows::<3>(1) - wrench_commanded.fixed_rows::<3>(1);
    let thrust_change = wrench_achieved.x - wrench_commanded.x;
    nu2_commanded
        + inv * (torque_shortfall + r_oc_body.cross(&Vector3::new(0.0, 0.0, thrust_change)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::euler::{euler_rate_from_body_rate, quaternion_from_euler, t_matrix};
    use aerograsp_models::{
        mass_properties, thrust_torque_about_c, JointVector, RigidBodyState, VehicleParams,
    };
    use nalgebra::Vector4;
    use std::f64::consts::PI;

    fn gains() -> AttitudeGains {
        AttitudeGains {
            k_p: Vector3::new(228.63, 228.63, 228.63),
            k_d: Vector3::new(24.69, 24.69, 24.69),
        }
    }

    fn q_grasp() -> JointVector {
        JointVector::from([0.0, -0.3, 0.0, 1.5, 0.0, -0.6, 0.0])
    }

    #[test]
    fn the_rate_cascade_is_the_pd_law_near_hover_and_torques_agree() {
        let g = gains();
        let k_att = cascade_attitude_gain(&g);
        assert!((k_att.x - 228.63 / 24.69).abs() < 1e-12);
        // Level, at rest, a small roll/pitch/yaw error: the cascade's angular acceleration is
        // the PD law's ν2 (W = I at level attitude, Φ̇ = ω = 0).
        let z = Vector3::zeros();
        let euler = Vector3::new(0.02, -0.01, 0.0);
        let euler_d = Vector3::new(0.0, 0.0, 0.03);
        let w_d = rate_setpoint_from_attitude(&euler, &euler_d, &k_att);
        let cascade = rate_loop(&z, &w_d, &g.k_d);
        let pd = attitude_law(&euler, &z, &euler_d, &z, &z, &g);
        assert!(
            (cascade - pd).norm() < 2e-2 * pd.norm(),
            "{cascade} vs {pd}"
        );
        // Rates: the PD's −k_d Φ̇ is the rate loop's −k_rate ω at level attitude.
        let w = Vector3::new(0.1, -0.2, 0.05);
        let cascade = rate_loop(&w, &rate_setpoint_from_attitude(&z, &z, &k_att), &g.k_d);
        let pd = attitude_law(&z, &w, &z, &z, &z, &g);
        assert!((cascade - pd).norm() < 1e-12);
        // The yaw error wraps the short way, as the PD law's.
        let w_d = rate_setpoint_from_attitude(
            &Vector3::new(0.0, 0.0, 179f64.to_radians()),
            &Vector3::new(0.0, 0.0, -179f64.to_radians()),
            &k_att,
        );
        assert!(w_d.z > 0.0 && (w_d.z - k_att.z * 2f64.to_radians()).abs() < 1e-9);
        // rate_torque is (13)'s torque for the same angular acceleration.
        let p = VehicleParams::default();
        let props = mass_properties(&q_grasp(), &p);
        let euler = Vector3::new(0.1, -0.05, 0.3);
        let body_rate = Vector3::new(0.2, 0.1, -0.3);
        let euler_rate = euler_rate_from_body_rate(&euler, &body_rate).unwrap();
        let nu2 = Vector3::new(1.0, -2.0, 0.5);
        let omega_dot = w_matrix(&euler) * nu2 + w_matrix_dot(&euler, &euler_rate) * euler_rate;
        let a = feedback_linearisation(
            &nu2,
            &euler,
            &euler_rate,
            &body_rate,
            &props.inertia_about_c_kgm2,
            &props.r_oc_body_m,
            40.0,
        );
        let b = rate_torque(
            &omega_dot,
            &body_rate,
            &props.inertia_about_c_kgm2,
            &props.r_oc_body_m,
            40.0,
        );
        assert!((a - b).norm() < 1e-12);
        // Limited tilt rates keep their direction, yaw is limited apart (a heading change does
        // not slow the tilt); within the limits they pass unchanged.
        let max = Vector3::new(3.0, 3.0, 1.5);
        let (w, limited) = limit_body_rate(&Vector3::new(6.0, -1.0, 1.0), &max);
        assert!(limited && (w - Vector3::new(3.0, -0.5, 1.0)).norm() < 1e-12);
        let (w, limited) = limit_body_rate(&Vector3::new(0.3, 0.0, 3.0), &max);
        assert!(limited && (w - Vector3::new(0.3, 0.0, 1.5)).norm() < 1e-12);
        let small = Vector3::new(0.1, -0.2, 0.3);
        assert_eq!(limit_body_rate(&small, &max), (small, false));
    }

    #[test]
    fn law_wraps_yaw_error() {
        let z = Vector3::zeros();
        // Yaw 179° wanting −179°: the short way is +2°, so the error is −2° and ν2 pushes yaw up.
        let nu = attitude_law(
            &Vector3::new(0.0, 0.0, 179f64.to_radians()),
            &z,
            &Vector3::new(0.0, 0.0, -179f64.to_radians()),
            &z,
            &z,
            &gains(),
        );
        assert!((nu.z - 228.63 * 2f64.to_radians()).abs() < 1e-9);
        let e = attitude_error(&Vector3::new(0.1, -0.2, 3.0), &Vector3::new(0.0, 0.0, -3.0));
        assert!((e - Vector3::new(0.1, -0.2, 6.0 - 2.0 * PI)).norm() < 1e-12);
        let nu = attitude_law(
            &Vector3::new(0.01, 0.0, 0.0),
            &Vector3::new(0.0, 0.1, 0.0),
            &z,
            &z,
            &Vector3::new(0.0, 0.0, 0.5),
            &gains(),
        );
        assert!((nu - Vector3::new(-2.2863, -2.469, 0.5)).norm() < 1e-12);
    }

    #[test]
    fn hover_with_arm_forward_cancels_static_pitch_torque() {
        let p = VehicleParams::default();
        let props = mass_properties(&q_grasp(), &p);
        let f = props.total_mass_kg * p.gravity_mps2;
        let z = Vector3::zeros();
        let tau_o = feedback_linearisation(
            &z,
            &z,
            &z,
            &z,
            &props.inertia_about_c_kgm2,
            &props.r_oc_body_m,
            f,
        );
        assert!(tau_o.y > 4.5 && tau_o.y < 6.0, "τ_O = {tau_o:?}");
        assert!(tau_o.x.abs() < 1e-12 && tau_o.z.abs() < 1e-12);

        // Applied to the dynamics about C, this gives no angular acceleration and the state stays put.
        let bw = thrust_torque_about_c(
            &Vector4::new(f, tau_o.x, tau_o.y, tau_o.z),
            &props.r_oc_body_m,
        );
        assert!(bw.torque_about_c_nm.norm() < 1e-12);
        let mut s = RigidBodyState::default();
        let force_world = s.attitude * bw.force_body_n + Vector3::new(0.0, 0.0, f);
        let acc = s
            .accelerations(
                props.total_mass_kg,
                &force_world,
                &bw.torque_about_c_nm,
                &props.inertia_about_c_kgm2,
            )
            .expect("valid inputs");
        assert!(acc.angular_body_radps2.norm() < 1e-10 && acc.linear_c_world_mps2.norm() < 1e-12);
        for _ in 0..1000 {
            s.step_rk4(
                0.001,
                props.total_mass_kg,
                &force_world,
                &bw.torque_about_c_nm,
                &props.inertia_about_c_kgm2,
            )
            .expect("valid step");
        }
        assert!(s.body_rate_radps.norm() < 1e-9 && s.position_c_m.norm() < 1e-12);
    }

    #[test]
    fn linearisation_yields_commanded_euler_acceleration() {
        let p = VehicleParams::default();
        let props = mass_properties(
            &JointVector::from([0.3, -0.5, 0.2, 1.2, -0.1, -0.4, 0.5]),
            &p,
        );
        let inertia = props.inertia_about_c_kgm2;
        let r_oc = props.r_oc_body_m;
        let euler = Vector3::new(0.2, -0.3, 1.1);
        let body_rate = Vector3::new(0.8, -0.6, 1.4);
        let euler_rate =
            euler_rate_from_body_rate(&euler, &body_rate).expect("away from gimbal lock");
        let nu2 = Vector3::new(3.0, -2.0, 1.5);
        let f = 50.0;
        let tau_o =
            feedback_linearisation(&nu2, &euler, &euler_rate, &body_rate, &inertia, &r_oc, f);

        let bw = thrust_torque_about_c(&Vector4::new(f, tau_o.x, tau_o.y, tau_o.z), &r_oc);
        let s = RigidBodyState {
            attitude: quaternion_from_euler(&euler),
            body_rate_radps: body_rate,
            ..Default::default()
        };
        let acc = s
            .accelerations(
                props.total_mass_kg,
                &Vector3::zeros(),
                &bw.torque_about_c_nm,
                &inertia,
            )
            .expect("valid inputs");
        // Φ̈ = T(ω̇ − Ẇ Φ̇).
        let t = t_matrix(&euler).expect("away from gimbal lock");
        let euler_acc =
            t * (acc.angular_body_radps2 - w_matrix_dot(&euler, &euler_rate) * euler_rate);
        assert!((euler_acc - nu2).norm() < 1e-9, "Φ̈ = {euler_acc:?}");
    }

    #[test]
    fn the_achieved_nu2_is_what_the_achieved_wrench_linearises_back_to() {
        let euler = Vector3::new(0.2, -0.15, 1.1);
        let euler_rate = Vector3::new(0.3, -0.4, 0.8);
        let body_rate = Vector3::new(0.25, -0.35, 0.7);
        let inertia = Matrix3::new(0.3, 0.01, 0.0, 0.01, 0.32, 0.02, 0.0, 0.02, 0.5);
        let r_oc = Vector3::new(0.01, -0.005, 0.03);
        let fl = |nu2: &Vector3<f64>, thrust: f64| {
            feedback_linearisation(
                nu2,
                &euler,
                &euler_rate,
                &body_rate,
                &inertia,
                &r_oc,
                thrust,
            )
        };
        let wrench = |thrust: f64, t: Vector3<f64>| Vector4::new(thrust, t.x, t.y, t.z);
        let nu2 = Vector3::new(4.0, -3.0, 25.0);
        let asked = wrench(60.0, fl(&nu2, 60.0));
        // Unsaturated: what was commanded, exactly.
        assert_eq!(
            achieved_nu2(&nu2, &asked, &asked, &euler, &inertia, &r_oc),
            nu2
        );
        // The mixer gave up most of the yaw torque: the ν2 that torque stands for.
        let given = wrench(60.0, Vector3::new(asked.y, asked.z, 0.2 * asked.w));
        let a = achieved_nu2(&nu2, &asked, &given, &euler, &inertia, &r_oc);
        assert!(
            (fl(&a, 60.0) - given.fixed_rows::<3>(1)).norm() < 1e-12,
            "{a}"
        );
        assert!(a.z.abs() < nu2.z.abs());
        // It clamped the thrust too (stage 3): the thrust's moment about O changes with it.
        let given = wrench(45.0, Vector3::new(0.5 * asked.y, 0.5 * asked.z, 0.0));
        let a = achieved_nu2(&nu2, &asked, &given, &euler, &inertia, &r_oc);
        assert!(
            (fl(&a, 45.0) - given.fixed_rows::<3>(1)).norm() < 1e-12,
            "{a}"
        );
    }

    #[test]
    fn at_the_euler_singularity_the_commanded_nu2_is_kept() {
        let nu2 = Vector3::new(1.0, 2.0, 3.0);
        let asked = Vector4::new(50.0, 1.0, 1.0, 1.0);
        let given = Vector4::new(50.0, 0.0, 0.0, 0.0);
        for pitch in [
            std::f64::consts::FRAC_PI_2,
            -std::f64::consts::FRAC_PI_2 + 1e-5,
        ] {
            let euler = Vector3::new(0.0, pitch, 0.0);
            let a = achieved_nu2(
                &nu2,
                &asked,
                &given,
                &euler,
                &Matrix3::identity(),
                &Vector3::zeros(),
            );
            assert_eq!(a, nu2, "pitch {pitch}");
        }
    }
}
