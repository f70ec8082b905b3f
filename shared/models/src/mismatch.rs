//! A plant the controllers do not know exactly (MODEL.md §8): the simulated vehicle's mass,
//! inertia, CoM, rotor constants and motor lag drawn once per flight within stated bounds, while
//! every controller keeps the nominal `[vehicle]`.
//!
//! Drawn uniformly (the draws come from the caller, so a seed fixes them): hex mass × (1 ± f_m),
//! each principal inertia × (1 ± f_I) (redrawn together until they still obey the triangle
//! inequality), the hex's CoM ± c per axis, each rotor's thrust and torque constant × (1 ± f_r)
//! independently, one motor time constant in [τ_min, τ_max] for all six motors.

use serde::{Deserialize, Serialize};

use crate::mixer::Mixer;
use crate::params::{ParamsError, VehicleParams, ROTOR_COUNT};

/// `[plant_mismatch]`; the bounds default to MODEL.md §8, the switch to off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct PlantMismatchConfig {
    /// Draw a mismatched plant (off: the plant is the controllers' model).
    pub enabled: bool,
    /// Hex mass × U(1 − f, 1 + f).
    pub mass_fraction: f64,
    /// Each principal inertia × U(1 − f, 1 + f).
    pub inertia_fraction: f64,
    /// The hex's CoM, U(−c, c) per axis from O, m.
    pub com_offset_m: f64,
    /// Each rotor's c_T and c_τ × U(1 − f, 1 + f), independently.
    pub rotor_constant_fraction: f64,
    /// The motors' time constant, U(lo, hi), s.
    pub motor_time_constant_s: [f64; 2],
}

impl Default for PlantMismatchConfig {
    fn default() -> Self {
        Self {
            enabled: false,
            mass_fraction: 0.10,
            inertia_fraction: 0.20,
            com_offset_m: 0.02,
            rotor_constant_fraction: 0.05,
            motor_time_constant_s: [0.03, 0.06],
        }
    }
}

/// The plant one flight flies: its parameters and each rotor's constants against nominal.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct DrawnPlant {
    pub params: VehicleParams,
    /// Rotor i's c_T over the nominal c_T.
    pub thrust_scale: [f64; ROTOR_COUNT],
    /// Rotor i's c_τ over the nominal c_τ.
    pub torque_scale: [f64; ROTOR_COUNT],
}

impl DrawnPlant {
    /// The nominal plant (no mismatch).
    pub fn nominal(params: &VehicleParams) -> Self {
        Self {
            params: params.clone(),
            thrust_scale: [1.0; ROTOR_COUNT],
            torque_scale: [1.0; ROTOR_COUNT],
        }
    }

    /// The mixer of this plant's rotors (the controllers keep the nominal one).
    pub fn mixer(&self) -> Result<Mixer, ParamsError> {
        Mixer::new(&self.params)?.with_rotor_scales(&self.thrust_scale, &self.torque_scale)
    }
}

impl PlantMismatchConfig {
    /// Checks the bounds; the error names the field (without the section).
    pub fn validate(&self) -> Result<(), ParamsError> {
        for (field, v, max) in [
            ("mass_fraction", self.mass_fraction, 0.5),
            ("inertia_fraction", self.inertia_fraction, 0.5),
            ("com_offset_m", self.com_offset_m, 0.1),
            ("rotor_constant_fraction", self.rotor_constant_fraction, 0.5),
        ] {
            if !(v.is_finite() && (0.0..=max).contains(&v)) {
                return Err(ParamsError::OutOfRange {
                    field: field.into(),
                    value: v,
                    expected: match field {
                        "com_offset_m" => "0 ≤ value ≤ 0.1 m",
                        _ => "0 ≤ fraction ≤ 0.5",
                    },
                });
            }
        }
        let [lo, hi] = self.motor_time_constant_s;
        for (i, v) in [lo, hi].into_iter().enumerate() {
            if !(v.is_finite() && v > 0.0 && v <= 0.5) {
                return Err(ParamsError::OutOfRange {
                    field: format!("motor_time_constant_s[{i}]"),
                    value: v,
                    expected: "0 < τ ≤ 0.5 s",
                });
            }
        }
        if lo > hi {
            return Err(ParamsError::Inconsistent {
                field: "motor_time_constant_s".into(),
                reason: format!("[{lo}, {hi}] runs backwards"),
            });
        }
        Ok(())
    }

    /// The plant of one flight from `nominal`, with `unit()` giving independent U(−1, 1) draws
    /// (the caller's seeded stream); the nominal plant when not enabled (nothing drawn).
    pub fn draw(
        &self,
        nominal: &VehicleParams,
        mut unit: impl FnMut() -> f64,
    ) -> Result<DrawnPlant, ParamsError> {
        self.validate()?;
        if !self.enabled {
            return Ok(DrawnPlant::nominal(nominal));
        }
        let mut p = nominal.clone();
        p.hex_mass_kg *= 1.0 + self.mass_fraction * unit();
        // Inertias that break the triangle inequality are not a body: draw the three again.
        let mut inertia = nominal.hex_inertia_kgm2;
        for _ in 0..64 {
            inertia = nominal
                .hex_inertia_kgm2
                .map(|i| i * (1.0 + self.inertia_fraction * unit()));
            let [a, b, c] = inertia;
            if a + b >= c && b + c >= a && c + a >= b {
                break;
            }
            inertia = nominal.hex_inertia_kgm2;
        }
        p.hex_inertia_kgm2 = inertia;
        p.hex_com_offset_m = [(); 3].map(|_| self.com_offset_m * unit());
        let [lo, hi] = self.motor_time_constant_s;
        p.motor_time_constant_s = lo + (hi - lo) * 0.5 * (1.0 + unit());
        let f = self.rotor_constant_fraction;
        let thrust_scale = [(); ROTOR_COUNT].map(|_| 1.0 + f * unit());
        let torque_scale = [(); ROTOR_COUNT].map(|_| 1.0 + f * unit());
        p.validate()?;
        Ok(DrawnPlant {
            params: p,
            thrust_scale,
            torque_scale,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic U(−1, 1) stream for the tests (a small LCG).
    fn stream(seed: u64) -> impl FnMut() -> f64 {
        let mut s = seed.wrapping_mul(6364136223846793005).wrapping_add(1);
        move || {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 11) as f64 / (1u64 << 53) as f64) * 2.0 - 1.0
        }
    }

    #[test]
    fn off_is_the_nominal_plant_and_draws_nothing() {
        let nominal = VehicleParams::default();
        let mut calls = 0;
        let d = PlantMismatchConfig::default()
            .draw(&nominal, || {
                calls += 1;
                0.5
            })
            .unwrap();
        assert_eq!(d, DrawnPlant::nominal(&nominal));
        assert_eq!(calls, 0);
    }

    #[test]
    fn every_draw_stays_inside_the_model_md_bounds() {
        let nominal = VehicleParams::default();
        let cfg = PlantMismatchConfig {
            enabled: true,
            ..PlantMismatchConfig::default()
        };
        let (mut lo_mass, mut hi_mass) = (f64::MAX, f64::MIN);
        for seed in 0..500 {
            let d = cfg.draw(&nominal, stream(seed)).unwrap();
            let p = &d.params;
            let m = p.hex_mass_kg / nominal.hex_mass_kg;
            (lo_mass, hi_mass) = (lo_mass.min(m), hi_mass.max(m));
            assert!((0.9..=1.1).contains(&m), "{m}");
            for (i, n) in p.hex_inertia_kgm2.iter().zip(nominal.hex_inertia_kgm2) {
                assert!((0.8..=1.2).contains(&(i / n)));
            }
            assert!(p.hex_com_offset_m.iter().all(|c| c.abs() <= 0.02));
            assert!((0.03..=0.06).contains(&p.motor_time_constant_s));
            for s in d.thrust_scale.iter().chain(&d.torque_scale) {
                assert!((0.95..=1.05).contains(s));
            }
            assert!(p.validate().is_ok());
            // The controllers' model is untouched: only the plant's copy moved.
            assert_eq!(p.c_t, nominal.c_t);
            assert_eq!(p.arm, nominal.arm);
        }
        // The bounds are used, not just respected.
        assert!(lo_mass < 0.91 && hi_mass > 1.09, "{lo_mass}..{hi_mass}");
        // A seed is a plant.
        assert_eq!(
            cfg.draw(&nominal, stream(3)).unwrap(),
            cfg.draw(&nominal, stream(3)).unwrap()
        );
    }

    #[test]
    fn the_drawn_mixer_scales_each_rotor() {
        let nominal = VehicleParams::default();
        let mut d = DrawnPlant::nominal(&nominal);
        d.thrust_scale[2] = 1.05;
        d.torque_scale[4] = 0.95;
        let m = d.mixer().unwrap();
        let n = Mixer::new(&nominal).unwrap();
        let mut w2 = [0.0; ROTOR_COUNT];
        w2[2] = 1e5;
        let (a, b) = (m.wrench(&w2), n.wrench(&w2));
        for k in 0..3 {
            assert!((a[k] - 1.05 * b[k]).abs() < 1e-12 * b[k].abs().max(1.0));
        }
        let mut w4 = [0.0; ROTOR_COUNT];
        w4[4] = 1e5;
        let (a, b) = (m.wrench(&w4), n.wrench(&w4));
        assert!((a[0] - b[0]).abs() < 1e-12);
        assert!((a[3] - 0.95 * b[3]).abs() < 1e-12);
    }

    #[test]
    fn bad_bounds_are_named() {
        let bad = PlantMismatchConfig {
            mass_fraction: 0.9,
            ..PlantMismatchConfig::default()
        };
        assert_eq!(bad.validate().unwrap_err().field(), "mass_fraction");
        let back = PlantMismatchConfig {
            motor_time_constant_s: [0.06, 0.03],
            ..PlantMismatchConfig::default()
        };
        assert_eq!(
            back.validate().unwrap_err().field(),
            "motor_time_constant_s"
        );
    }
}
