//! Vehicle parameters (MODEL.md §1 and §6): one deserialisable source of truth for hex-rotor, rotors and arm.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};
use thiserror::Error;

/// Number of rotors of the hex-rotor.
pub const ROTOR_COUNT: usize = 6;
/// Number of joints of the arm.
pub const ARM_DOF: usize = 7;

/// A parameter that fails [`VehicleParams::validate`]; `field` is the dotted path as written in a config file.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum ParamsError {
    #[error("vehicle parameter `{field}` must be finite, got {value}")]
    NotFinite { field: String, value: f64 },
    #[error("vehicle parameter `{field}` must be > 0, got {value}")]
    NotPositive { field: String, value: f64 },
    #[error("vehicle parameter `{field}` must be >= 0, got {value}")]
    Negative { field: String, value: f64 },
    #[error("vehicle parameter `{field}` = {value} is out of range: {expected}")]
    OutOfRange {
        field: String,
        value: f64,
        expected: &'static str,
    },
    #[error("vehicle parameter `{field}` is inconsistent: {reason}")]
    Inconsistent { field: String, reason: String },
}

impl ParamsError {
    /// The offending field's dotted path (e.g. `arm.link_mass_kg[3]`).
    pub fn field(&self) -> &str {
        match self {
            ParamsError::NotFinite { field, .. }
            | ParamsError::NotPositive { field, .. }
            | ParamsError::Negative { field, .. }
            | ParamsError::OutOfRange { field, .. }
            | ParamsError::Inconsistent { field, .. } => field,
        }
    }
}

/// Whole-vehicle parameters. Defaults are MODEL.md §1 / §6. The arm's mass is not a field: it is the sum of
/// `arm.link_mass_kg`, so the total mass m_s = hex + links cannot drift from the arm model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct VehicleParams {
    /// Hex-rotor (without arm) mass; its CoM is at the reference point O.
    pub hex_mass_kg: f64,
    /// Distance d from O to each rotor centre.
    pub rotor_distance_m: f64,
    /// Diagonal of the hex-only inertia about its own CoM, body FRD (*assumed*).
    pub hex_inertia_kgm2: [f64; 3],
    /// The hex's own CoM relative to O, body FRD: zero by design (the controllers' model); the
    /// plant's `[plant_mismatch]` moves it (MODEL.md §8: ±2 cm per axis).
    pub hex_com_offset_m: [f64; 3],
    /// Thrust coefficient c_T: T_i = c_T ω_i².
    pub c_t: f64,
    /// Drag-torque coefficient c_τ: Q_i = c_τ ω_i².
    pub c_tau: f64,
    /// First-order lag of each rotor's speed.
    pub motor_time_constant_s: f64,
    /// Lowest commanded rotor speed (motors stay spinning in flight).
    pub rotor_speed_min_radps: f64,
    /// Highest rotor speed, ≈ √(20.6 N / c_T).
    pub rotor_speed_max_radps: f64,
    pub gravity_mps2: f64,
    pub arm: ArmParams,
}

impl Default for VehicleParams {
    fn default() -> Self {
        Self {
            hex_mass_kg: 3.0,
            rotor_distance_m: 0.40,
            hex_inertia_kgm2: [0.09, 0.09, 0.17],
            hex_com_offset_m: [0.0; 3],
            c_t: 3.7e-5,
            c_tau: 8.8e-7,
            motor_time_constant_s: 0.04,
            rotor_speed_min_radps: 100.0,
            rotor_speed_max_radps: 746.0,
            gravity_mps2: 9.80665,
            arm: ArmParams::default(),
        }
    }
}

/// The 7-DoF arm (MODEL.md §6): standard DH with θ_i = q_i, plus mass model, joint limits and mounting.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ArmParams {
    /// DH offsets d_i along z_{i−1}.
    pub link_d_m: [f64; ARM_DOF],
    /// DH lengths a_i along x_i (zero in MODEL.md, kept general).
    pub link_a_m: [f64; ARM_DOF],
    /// DH twists α_i about x_i.
    pub link_alpha_rad: [f64; ARM_DOF],
    /// Link masses; the last includes the gripper.
    pub link_mass_kg: [f64; ARM_DOF],
    /// CoM of link i as a fraction along o_{i−1}→o_i (irrelevant for zero-length links).
    pub link_com_fraction: [f64; ARM_DOF],
    pub joint_min_rad: [f64; ARM_DOF],
    pub joint_max_rad: [f64; ARM_DOF],
    /// ᴮp_A: arm base (frame 0) origin in the body frame.
    pub mount_position_m: [f64; 3],
    /// R_BA, row-major: arm frame 0 → body frame.
    pub mount_rotation: [[f64; 3]; 3],
}

impl Default for ArmParams {
    fn default() -> Self {
        use std::f64::consts::FRAC_PI_2;
        Self {
            link_d_m: [0.080, 0.0, 0.160, 0.0, 0.160, 0.0, 0.134],
            link_a_m: [0.0; ARM_DOF],
            link_alpha_rad: [
                -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, -FRAC_PI_2, FRAC_PI_2, 0.0,
            ],
            link_mass_kg: [0.20, 0.20, 0.22, 0.18, 0.18, 0.12, 0.40],
            // "At joint" links have o_{i−1} = o_i, so 0 and 1 are the same point.
            link_com_fraction: [0.5, 0.0, 0.5, 0.0, 0.5, 0.0, 0.5],
            joint_min_rad: [-2.6, -1.75, -2.6, -2.0, -2.6, -1.75, -2.6],
            joint_max_rad: [2.6, 1.75, 2.6, 2.0, 2.6, 1.75, 2.6],
            mount_position_m: [0.12, 0.0, 0.10],
            mount_rotation: [[0.0, 0.0, 1.0], [0.0, -1.0, 0.0], [1.0, 0.0, 0.0]],
        }
    }
}

impl ArmParams {
    /// Sum of the link masses (arm + gripper).
    pub fn mass_kg(&self) -> f64 {
        self.link_mass_kg.iter().sum()
    }

    /// ᴮp_A as a vector.
    pub fn mount_position(&self) -> Vector3<f64> {
        Vector3::from(self.mount_position_m)
    }

    /// R_BA as a matrix.
    pub fn mount_rotation_matrix(&self) -> Matrix3<f64> {
        let r = &self.mount_rotation;
        Matrix3::new(
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        )
    }

    /// Checks the arm fields; field paths are prefixed with `arm.`.
    pub fn validate(&self) -> Result<(), ParamsError> {
        for i in 0..ARM_DOF {
            finite(&format!("arm.link_d_m[{i}]"), self.link_d_m[i])?;
            finite(&format!("arm.link_a_m[{i}]"), self.link_a_m[i])?;
            finite(&format!("arm.link_alpha_rad[{i}]"), self.link_alpha_rad[i])?;
            non_negative(&format!("arm.link_mass_kg[{i}]"), self.link_mass_kg[i])?;
            let f = self.link_com_fraction[i];
            let field = format!("arm.link_com_fraction[{i}]");
            finite(&field, f)?;
            if !(0.0..=1.0).contains(&f) {
                return Err(ParamsError::OutOfRange {
                    field,
                    value: f,
                    expected: "0 ≤ fraction ≤ 1",
                });
            }
            let lo = self.joint_min_rad[i];
            let hi = self.joint_max_rad[i];
            finite(&format!("arm.joint_min_rad[{i}]"), lo)?;
            finite(&format!("arm.joint_max_rad[{i}]"), hi)?;
            if lo >= hi {
                return Err(ParamsError::Inconsistent {
                    field: format!("arm.joint_max_rad[{i}]"),
                    reason: format!("must exceed joint_min_rad[{i}] = {lo}, got {hi}"),
                });
            }
        }
        for (i, p) in self.mount_position_m.iter().enumerate() {
            finite(&format!("arm.mount_position_m[{i}]"), *p)?;
        }
        for (i, row) in self.mount_rotation.iter().enumerate() {
            for (j, v) in row.iter().enumerate() {
                finite(&format!("arm.mount_rotation[{i}][{j}]"), *v)?;
            }
        }
        let r = self.mount_rotation_matrix();
        let ortho_err = (r * r.transpose() - Matrix3::identity()).abs().max();
        if ortho_err > 1e-9 || (r.determinant() - 1.0).abs() > 1e-9 {
            return Err(ParamsError::Inconsistent {
                field: "arm.mount_rotation".into(),
                reason: "must be a proper rotation (orthonormal, det = +1)".into(),
            });
        }
        Ok(())
    }
}

impl VehicleParams {
    /// Arm + gripper mass, derived from the link masses.
    pub fn arm_mass_kg(&self) -> f64 {
        self.arm.mass_kg()
    }

    /// System mass m_s = hex + arm.
    pub fn total_mass_kg(&self) -> f64 {
        self.hex_mass_kg + self.arm_mass_kg()
    }

    /// Hex-only inertia about its own CoM (diagonal).
    pub fn hex_inertia(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::from(self.hex_inertia_kgm2))
    }

    /// The hex's own CoM relative to O, body frame.
    pub fn hex_com_offset(&self) -> Vector3<f64> {
        Vector3::from(self.hex_com_offset_m)
    }

    /// Largest thrust of one rotor, c_T ω_max².
    pub fn max_rotor_thrust_n(&self) -> f64 {
        self.c_t * self.rotor_speed_max_radps * self.rotor_speed_max_radps
    }

    /// Rotor speed at which six equal rotors carry m_s g.
    pub fn hover_rotor_speed_radps(&self) -> f64 {
        (self.total_mass_kg() * self.gravity_mps2 / (ROTOR_COUNT as f64 * self.c_t)).sqrt()
    }

    /// Checks every field; the first bad one is named in the error.
    pub fn validate(&self) -> Result<(), ParamsError> {
        positive("hex_mass_kg", self.hex_mass_kg)?;
        positive("rotor_distance_m", self.rotor_distance_m)?;
        for (i, v) in self.hex_inertia_kgm2.iter().enumerate() {
            positive(&format!("hex_inertia_kgm2[{i}]"), *v)?;
        }
        let [ixx, iyy, izz] = self.hex_inertia_kgm2;
        // A physical inertia obeys the triangle inequality on its principal moments.
        if ixx + iyy < izz || iyy + izz < ixx || izz + ixx < iyy {
            return Err(ParamsError::Inconsistent {
                field: "hex_inertia_kgm2".into(),
                reason: "principal moments violate the triangle inequality".into(),
            });
        }
        for (i, v) in self.hex_com_offset_m.iter().enumerate() {
            let field = format!("hex_com_offset_m[{i}]");
            finite(&field, *v)?;
            if v.abs() > 0.1 {
                return Err(ParamsError::OutOfRange {
                    field,
                    value: *v,
                    expected: "|offset| ≤ 0.1 m",
                });
            }
        }
        positive("c_t", self.c_t)?;
        positive("c_tau", self.c_tau)?;
        positive("motor_time_constant_s", self.motor_time_constant_s)?;
        non_negative("rotor_speed_min_radps", self.rotor_speed_min_radps)?;
        positive("rotor_speed_max_radps", self.rotor_speed_max_radps)?;
        if self.rotor_speed_max_radps <= self.rotor_speed_min_radps {
            return Err(ParamsError::Inconsistent {
                field: "rotor_speed_max_radps".into(),
                reason: format!(
                    "must exceed rotor_speed_min_radps = {}",
                    self.rotor_speed_min_radps
                ),
            });
        }
        positive("gravity_mps2", self.gravity_mps2)?;
        self.arm.validate()?;
        let weight = self.total_mass_kg() * self.gravity_mps2;
        let max_thrust = ROTOR_COUNT as f64 * self.max_rotor_thrust_n();
        if max_thrust <= weight {
            return Err(ParamsError::Inconsistent {
                field: "rotor_speed_max_radps".into(),
                reason: format!(
                    "six rotors give {max_thrust:.2} N, not above the weight {weight:.2} N"
                ),
            });
        }
        Ok(())
    }
}

// `pub(crate)` so that every parameter check of the crate uses this one rule.
crate::field_checks!(ParamsError);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_match_model_md() {
        let p = VehicleParams::default();
        p.validate().expect("defaults are valid");
        assert!((p.arm_mass_kg() - 1.5).abs() < 1e-12);
        assert!((p.total_mass_kg() - 4.5).abs() < 1e-12);
        // ω_max ≈ √(20.6 / c_T), hover ≈ 446 rad/s.
        assert!(((20.6 / p.c_t).sqrt() - p.rotor_speed_max_radps).abs() < 1.0);
        assert!((p.hover_rotor_speed_radps() - 446.0).abs() < 1.0);
    }

    #[test]
    fn validate_names_the_bad_field() {
        let p = VehicleParams {
            c_t: -1.0,
            ..VehicleParams::default()
        };
        assert_eq!(p.validate().unwrap_err().field(), "c_t");

        let mut p = VehicleParams::default();
        p.arm.link_mass_kg[3] = f64::NAN;
        assert_eq!(p.validate().unwrap_err().field(), "arm.link_mass_kg[3]");

        let mut p = VehicleParams::default();
        p.arm.joint_min_rad[2] = 3.0;
        assert_eq!(p.validate().unwrap_err().field(), "arm.joint_max_rad[2]");

        let mut p = VehicleParams::default();
        p.arm.mount_rotation[0][0] = 1.0;
        assert_eq!(p.validate().unwrap_err().field(), "arm.mount_rotation");

        let p = VehicleParams {
            rotor_speed_min_radps: 800.0,
            ..VehicleParams::default()
        };
        assert_eq!(p.validate().unwrap_err().field(), "rotor_speed_max_radps");

        let p = VehicleParams {
            hex_mass_kg: 200.0,
            ..VehicleParams::default()
        };
        assert_eq!(p.validate().unwrap_err().field(), "rotor_speed_max_radps");
    }
}

#[cfg(test)]
mod serde_tests {
    use super::*;

    #[test]
    fn partial_config_fills_defaults_and_unknown_fields_are_refused() {
        let p: VehicleParams = serde_json::from_str(
            r#"{"hex_mass_kg": 3.2, "arm": {"link_mass_kg": [0.2,0.2,0.22,0.18,0.18,0.12,0.5]}}"#,
        )
        .expect("partial config parses");
        assert_eq!(p.hex_mass_kg, 3.2);
        assert_eq!(p.c_t, VehicleParams::default().c_t);
        assert!((p.total_mass_kg() - 4.8).abs() < 1e-12);
        assert_eq!(p.arm.link_d_m, ArmParams::default().link_d_m);
        assert!(serde_json::from_str::<VehicleParams>(r#"{"arm_mass_kg": 1.5}"#).is_err());
        assert!(serde_json::from_str::<VehicleParams>(r#"{"arm": {"bogus": 1}}"#).is_err());
    }
}
