//! Outer loop: position law ν1 = p̈_d − K e, the corrected (12) (ν1 → thrust and desired roll/pitch), and the
//! CoM-offset acceleration term c.
//!
//! Model of the controlled point O (MODEL.md §3): a_O = g e3 − (F_t/m_s) R e3 + c, with
//! c = −R(ω̇ × r_oc + ω × (ω × r_oc)). Setting a_O = ν1 gives R e3 = −(m_s/F_t)·a with a := ν1 − g e3 − c,
//! hence F_t = m_s|a|; rotating R e3 = (cφsθcψ + sφsψ, cφsθsψ − sφcψ, cφcθ) by −ψ gives
//! sφ = (m_s/F_t)(a_y cψ − a_x sψ) and tanθ = (a_x cψ + a_y sψ)/a_z (a_z < 0: the thrust must point up).

use nalgebra::{UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Lowest upward specific force kept by (12): a_z ≤ −MIN_UPWARD_FRACTION·g. Below it the attitude would be
/// undefined (zero thrust) or inverted; holding a little thrust keeps the vehicle controllable in a dive.
pub const MIN_UPWARD_FRACTION: f64 = 0.1;
/// Largest tilt limit accepted by [`thrust_and_attitude`] (a level-flight vehicle never needs more).
pub const TILT_LIMIT_CEILING_RAD: f64 = 1.4;

/// Per-axis PD gains, u_i = −k_p e_i − k_d ė_i (x, y, z).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PositionGains {
    pub k_p: Vector3<f64>,
    pub k_d: Vector3<f64>,
}

/// Output of (12).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ThrustAttitude {
    /// F_t ≥ 0 along −z_body.
    pub thrust_n: f64,
    pub roll_d: f64,
    pub pitch_d: f64,
    /// The request was changed: tilt clamped, vertical guard hit, or non-finite input replaced by hover.
    pub limited: bool,
    /// The ν1 this thrust and attitude stand for: `nu1` itself unless a guard cut it (a
    /// non-finite request is kept as it was, so it is still refused downstream). What the
    /// translational disturbance observer must be told was applied, so that a guard's cut is not
    /// read as a disturbance and wound up (see `achieved_nu2`).
    pub nu1_achieved: Vector3<f64>,
}

/// ν1 = p̈_d − k_p∘e_p − k_d∘e_v, with e_p = p − p_d and e_v = v − v_d.
pub fn position_law(
    e_p: &Vector3<f64>,
    e_v: &Vector3<f64>,
    accel_ff: &Vector3<f64>,
    gains: &PositionGains,
) -> Vector3<f64> {
    accel_ff - gains.k_p.component_mul(e_p) - gains.k_d.component_mul(e_v)
}

/// The corrected (12): thrust and desired roll/pitch that make a_O = ν1 at yaw ψ_d, given the CoM term c.
/// Guards: a_z is kept ≤ −[`MIN_UPWARD_FRACTION`]·g; the tilt from vertical is limited to `tilt_max_rad`
/// (clamped into [0, [`TILT_LIMIT_CEILING_RAD`]]) by shrinking the horizontal part, so the vertical
/// request has priority. A non-finite request is replaced by hover.
pub fn thrust_and_attitude(
    nu1: &Vector3<f64>,
    yaw_d: f64,
    com_term_c: &Vector3<f64>,
    mass_kg: f64,
    g: f64,
    tilt_max_rad: f64,
) -> ThrustAttitude {
    let mut limited = false;
    let mut replaced = false;
    let mut a = nu1 - Vector3::new(0.0, 0.0, g) - com_term_c;
    if !a.iter().all(|x| x.is_finite()) {
        a = Vector3::new(0.0, 0.0, -g);
        limited = true;
        replaced = true;
    }
    let a_z_max = -MIN_UPWARD_FRACTION * g.abs();
    if a.z > a_z_max {
        a.z = a_z_max;
        limited = true;
    }
    let tilt_max = if tilt_max_rad.is_finite() {
        tilt_max_rad.clamp(0.0, TILT_LIMIT_CEILING_RAD)
    } else {
        0.0
    };
    let horizontal = a.xy().norm();
    let horizontal_max = -a.z * tilt_max.tan();
    if horizontal > horizontal_max {
        let k = if horizontal > 0.0 {
            horizontal_max / horizontal
        } else {
            0.0
        };
        a.x *= k;
        a.y *= k;
        limited = true;
    }

    let norm = a.norm();
    let (s_psi, c_psi) = if yaw_d.is_finite() {
        yaw_d.sin_cos()
    } else {
        (0.0, 1.0)
    };
    // (m_s/F_t) = 1/|a|; clamp guards rounding at |sφ| → 1.
    let s_phi = ((a.y * c_psi - a.x * s_psi) / norm).clamp(-1.0, 1.0);
    // a_z < 0, so atan(x / a_z) = atan2(−x, −a_z).
    let pitch = f64::atan2(-(a.x * c_psi + a.y * s_psi), -a.z);
    ThrustAttitude {
        thrust_n: mass_kg.max(0.0) * norm,
        roll_d: s_phi.asin(),
        pitch_d: pitch,
        limited,
        // A non-finite request stays what it was, so that whoever checks it (attitude-ctl, a
        // swap's trial) still refuses the fault instead of a hover that hides it.
        nu1_achieved: if limited && !replaced {
            a + Vector3::new(0.0, 0.0, g) + com_term_c
        } else {
            *nu1
        },
    }
}

/// c = −R(ω̇ × r_oc + ω × (ω × r_oc)) in world axes: the part of a_O that the CoM offset adds to
/// a_C = g e3 − (F_t/m_s) R e3 (O is at −r_oc from C). Note the paper's (6)/(9) print +R(ω×(ω×r)) and omit ω̇×r.
pub fn com_acceleration_term(
    r_oc_body: &Vector3<f64>,
    attitude: &UnitQuaternion<f64>,
    body_rate: &Vector3<f64>,
    body_ang_acc: &Vector3<f64>,
) -> Vector3<f64> {
    -(attitude * (body_ang_acc.cross(r_oc_body) + body_rate.cross(&body_rate.cross(r_oc_body))))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::euler::rotation_from_euler;
    use aerograsp_models::RigidBodyState;

    const G: f64 = 9.80665;
    const M: f64 = 4.5;
    const TILT: f64 = 0.6;

    /// a_O = g e3 − (F_t/m) R e3 + c for the commanded angles.
    fn forward(ta: &ThrustAttitude, yaw: f64, c: &Vector3<f64>) -> Vector3<f64> {
        let r = rotation_from_euler(&Vector3::new(ta.roll_d, ta.pitch_d, yaw));
        Vector3::new(0.0, 0.0, G) - r * Vector3::z() * (ta.thrust_n / M) + c
    }

    #[test]
    fn position_law_signs() {
        let gains = PositionGains {
            k_p: Vector3::repeat(5.657),
            k_d: Vector3::repeat(4.757),
        };
        let nu = position_law(
            &Vector3::new(0.1, -0.2, 0.0),
            &Vector3::new(0.0, 0.0, 0.3),
            &Vector3::new(0.0, 0.0, 1.0),
            &gains,
        );
        assert!((nu - Vector3::new(-0.5657, 1.1314, 1.0 - 1.4271)).norm() < 1e-12);
    }

    #[test]
    fn hover() {
        let ta = thrust_and_attitude(&Vector3::zeros(), 0.7, &Vector3::zeros(), M, G, TILT);
        assert!((ta.thrust_n - M * G).abs() < 1e-12);
        assert!(ta.roll_d.abs() < 1e-15 && ta.pitch_d.abs() < 1e-15);
        assert!(!ta.limited);
    }

    #[test]
    fn positive_roll_accelerates_east_and_nose_down_accelerates_north() {
        let ta = thrust_and_attitude(
            &Vector3::new(0.0, 1.0, 0.0),
            0.0,
            &Vector3::zeros(),
            M,
            G,
            TILT,
        );
        assert!(ta.roll_d > 0.0 && ta.pitch_d.abs() < 1e-12);
        let ta = thrust_and_attitude(
            &Vector3::new(1.0, 0.0, 0.0),
            0.0,
            &Vector3::zeros(),
            M,
            G,
            TILT,
        );
        assert!(ta.pitch_d < 0.0 && ta.roll_d.abs() < 1e-12);
        // Facing east (ψ = π/2), accelerating east is nose down.
        let ta = thrust_and_attitude(
            &Vector3::new(0.0, 1.0, 0.0),
            std::f64::consts::FRAC_PI_2,
            &Vector3::zeros(),
            M,
            G,
            TILT,
        );
        assert!(ta.pitch_d < 0.0 && ta.roll_d.abs() < 1e-12);
    }

    #[test]
    fn forward_model_reproduces_nu1_for_any_yaw() {
        let requests = [
            Vector3::new(1.0, 0.0, 0.0),
            Vector3::new(0.0, -1.5, 0.0),
            Vector3::new(2.0, 1.0, -1.0),
            Vector3::new(-0.7, 2.2, 1.5),
        ];
        let c = Vector3::new(0.05, -0.03, 0.02);
        for nu1 in requests {
            for k in 0..12 {
                let yaw = -3.0 + 0.5 * k as f64;
                for com in [Vector3::zeros(), c] {
                    let ta = thrust_and_attitude(&nu1, yaw, &com, M, G, TILT);
                    assert!(!ta.limited);
                    let a = forward(&ta, yaw, &com);
                    assert!((a - nu1).norm() < 1e-12, "ν1 {nu1:?} ψ {yaw}: got {a:?}");
                }
            }
        }
    }

    #[test]
    fn tilt_and_vertical_guards() {
        let ta = thrust_and_attitude(
            &Vector3::new(30.0, 0.0, 0.0),
            0.3,
            &Vector3::zeros(),
            M,
            G,
            TILT,
        );
        assert!(ta.limited);
        let r = rotation_from_euler(&Vector3::new(ta.roll_d, ta.pitch_d, 0.3));
        let tilt = (r * Vector3::z()).z.acos();
        assert!((tilt - TILT).abs() < 1e-12);
        // Vertical kept: the commanded vertical acceleration is still reached.
        let a = forward(&ta, 0.3, &Vector3::zeros());
        assert!(a.z.abs() < 1e-12 && a.x > 0.0);

        // Free-fall-or-faster request keeps a little upward thrust and a defined attitude.
        let ta = thrust_and_attitude(
            &Vector3::new(0.0, 0.0, 2.0 * G),
            0.0,
            &Vector3::zeros(),
            M,
            G,
            TILT,
        );
        assert!(ta.limited);
        assert!((ta.thrust_n - M * MIN_UPWARD_FRACTION * G).abs() < 1e-9);
        assert!(ta.roll_d.is_finite() && ta.pitch_d.is_finite());

        let ta = thrust_and_attitude(
            &Vector3::new(f64::NAN, 0.0, 0.0),
            0.0,
            &Vector3::zeros(),
            M,
            G,
            TILT,
        );
        assert!(ta.limited && (ta.thrust_n - M * G).abs() < 1e-9 && ta.roll_d == 0.0);
    }

    #[test]
    fn com_term_matches_rigid_body_point_acceleration() {
        let r_oc = Vector3::new(0.12, 0.01, 0.04);
        let inertia = nalgebra::Matrix3::new(0.14, 0.0, -0.01, 0.0, 0.2, 0.0, -0.01, 0.0, 0.22);
        let s = RigidBodyState {
            attitude: UnitQuaternion::from_euler_angles(0.2, -0.1, 0.8),
            body_rate_radps: Vector3::new(2.0, -1.0, 4.0),
            ..Default::default()
        };
        let acc = s
            .accelerations(
                M,
                &Vector3::new(0.5, 0.0, -3.0),
                &Vector3::new(0.2, 0.4, -0.1),
                &inertia,
            )
            .expect("valid inputs");
        let a_o = s.reference_point_acceleration(
            &r_oc,
            &acc.linear_c_world_mps2,
            &acc.angular_body_radps2,
        );
        let c = com_acceleration_term(
            &r_oc,
            &s.attitude,
            &s.body_rate_radps,
            &acc.angular_body_radps2,
        );
        assert!((a_o - (acc.linear_c_world_mps2 + c)).norm() < 1e-12);
        assert!(c.norm() > 0.5, "spinning case is not trivial");
    }

    #[test]
    fn the_achieved_nu1_is_the_request_unless_a_guard_cut_it() {
        let c = Vector3::new(0.01, -0.02, 0.005);
        let free = Vector3::new(0.5, -0.4, 0.3);
        let ta = thrust_and_attitude(&free, 0.3, &c, 4.0, 9.81, 0.6);
        assert!(!ta.limited);
        assert_eq!(ta.nu1_achieved, free);
        // Far beyond the tilt limit: the horizontal part shrinks, the vertical one is kept.
        let hard = Vector3::new(40.0, 0.0, 0.0);
        let ta = thrust_and_attitude(&hard, 0.0, &c, 4.0, 9.81, 0.6);
        assert!(ta.limited);
        assert!((ta.nu1_achieved.z - hard.z).abs() < 1e-12);
        assert!(ta.nu1_achieved.x < hard.x);
        // And it is what the limited thrust and attitude give: a = ν1 − g e3 − c at that tilt.
        let a = ta.nu1_achieved - Vector3::new(0.0, 0.0, 9.81) - c;
        assert!((a.norm() * 4.0 - ta.thrust_n).abs() < 1e-9);
        assert!((f64::atan2(a.xy().norm(), -a.z) - 0.6).abs() < 1e-9);
    }

    #[test]
    fn a_non_finite_request_is_reported_as_it_was_not_as_the_hover_that_replaced_it() {
        let c = Vector3::new(0.01, -0.02, 0.005);
        let bad = Vector3::new(f64::NAN, 0.0, 0.0);
        let ta = thrust_and_attitude(&bad, 0.0, &c, 4.0, 9.81, 0.6);
        assert!(ta.limited && ta.thrust_n.is_finite());
        assert!(ta.nu1_achieved.x.is_nan());
    }
}
