//! `[sensors]`: IMU and motion-capture rates, latency and noise.

use serde::Deserialize;

use crate::check::{self, require};
use crate::FieldError;

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SensorConfig {
    pub imu_rate_hz: f64,
    pub mocap_rate_hz: f64,
    pub mocap_latency_ms: f64,
    pub noise: bool,
    pub accel_noise_std_mps2: f64,
    pub gyro_noise_std_radps: f64,
    pub accel_bias_mps2: [f64; 3],
    pub gyro_bias_radps: [f64; 3],
    pub mocap_position_noise_std_m: f64,
    pub mocap_attitude_noise_std_rad: f64,
    pub joint_noise_std_rad: f64,
    /// Rotor vibration on the IMU (MODEL.md §8): off by default.
    pub rotor_vibration: bool,
    /// Its accelerometer RMS per axis at hover, m/s².
    pub vibration_accel_rms_mps2: f64,
    /// Its gyroscope RMS per axis at hover, rad/s.
    pub vibration_gyro_rms_radps: f64,
    /// The share of its power at the shaft frequency (the rest at blade pass, twice it).
    pub vibration_fundamental_share: f64,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            imu_rate_hz: 500.0,
            mocap_rate_hz: 100.0,
            mocap_latency_ms: 10.0,
            noise: true,
            accel_noise_std_mps2: 0.05,
            gyro_noise_std_radps: 0.003,
            accel_bias_mps2: [0.05, -0.03, 0.02],
            gyro_bias_radps: [0.002, -0.001, 0.0015],
            mocap_position_noise_std_m: 0.002,
            mocap_attitude_noise_std_rad: 0.005,
            joint_noise_std_rad: 0.001,
            rotor_vibration: false,
            vibration_accel_rms_mps2: 2.0,
            vibration_gyro_rms_radps: 0.05,
            vibration_fundamental_share: 0.6,
        }
    }
}

impl SensorConfig {
    /// Lockstep needs every sensor period to be a whole number of physics ticks.
    pub(crate) fn validate(&self, physics_ns: u64) -> Result<(), FieldError> {
        for (k, v) in [
            ("sensors.imu_rate_hz", self.imu_rate_hz),
            ("sensors.mocap_rate_hz", self.mocap_rate_hz),
        ] {
            check::positive(k, v)?;
            let period = (1e9 / v).round() as u64;
            require(period.is_multiple_of(physics_ns), k, || {
                format!("period {period} ns is not a multiple of the physics period")
            })?;
        }
        let latency = self.mocap_latency_ms;
        check::non_negative("sensors.mocap_latency_ms", latency)?;
        require(latency <= 100.0, "sensors.mocap_latency_ms", || {
            format!("at most 100 ms, got {latency}")
        })?;
        for (k, v) in [
            ("sensors.accel_noise_std_mps2", self.accel_noise_std_mps2),
            ("sensors.gyro_noise_std_radps", self.gyro_noise_std_radps),
            (
                "sensors.mocap_position_noise_std_m",
                self.mocap_position_noise_std_m,
            ),
            (
                "sensors.mocap_attitude_noise_std_rad",
                self.mocap_attitude_noise_std_rad,
            ),
            ("sensors.joint_noise_std_rad", self.joint_noise_std_rad),
        ] {
            check::non_negative(k, v)?;
        }
        check::non_negative_at_most(
            "sensors.vibration_accel_rms_mps2",
            self.vibration_accel_rms_mps2,
            50.0,
            " m/s²",
        )?;
        check::non_negative_at_most(
            "sensors.vibration_gyro_rms_radps",
            self.vibration_gyro_rms_radps,
            5.0,
            " rad/s",
        )?;
        check::non_negative_at_most(
            "sensors.vibration_fundamental_share",
            self.vibration_fundamental_share,
            1.0,
            "",
        )?;
        Ok(())
    }
}
