//! Actuator fail-safe: what the vehicle does on its own when no valid rotor command arrives.
//!
//! It stands in for the flight-controller/ESC-level fail-safe of a real vehicle, which keeps its own
//! attitude and vertical-speed estimate. A short dropout is ridden out on the last command (hold); a
//! longer one becomes a level descent at a fixed down-speed, and on the ground the rotors idle. Landing is
//! final until [`Failsafe::reset`]: restarting rotors on the ground is not the fail-safe's decision.
//!
//! Conventions as in the rest of the crate: NED (z down), Euler Z-Y-X, thrust a magnitude along −z_body.

use crate::attitude::{attitude_law, feedback_linearisation, AttitudeGains};
use nalgebra::{Matrix3, Vector3};
use serde::Deserialize;

/// Below this |down-speed| on the ground the vehicle counts as landed (it has stopped, not bounced).
pub const LANDED_MAX_VERTICAL_SPEED_MPS: f64 = 0.2;
/// Descent thrust floor, as a fraction of the weight: keeps the rotors spinning and the attitude
/// controllable even when the vertical loop asks for a near free fall.
pub const MIN_THRUST_FRACTION: f64 = 0.2;
/// Descent thrust ceiling, as a fraction of the weight: bounds the braking demand on the rotors.
pub const MAX_THRUST_FRACTION: f64 = 1.5;
/// Largest descent rate [`FailsafeConfig::validate`] accepts: faster would not be a safe touchdown.
pub const MAX_DESCENT_RATE_MPS: f64 = 3.0;
/// Largest tilt limit [`FailsafeConfig::validate`] accepts, rad.
pub const MAX_TILT_LIMIT_RAD: f64 = 1.0;

/// Timing and limits of the fail-safe; also the ensemble file's `[failsafe]` section (every field
/// optional, unknown ones refused).
#[derive(Debug, Clone, Copy, PartialEq, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FailsafeConfig {
    /// How long the last valid command is kept before descending: rides out a short dropout.
    pub hold_s: f64,
    /// Down-speed of the descent, m/s (> 0).
    pub descent_rate_mps: f64,
    /// Gain of the vertical-speed loop, 1/s: a = gain·(rate − v_z).
    pub descent_accel_gain: f64,
    /// Tilt beyond which the thrust is no longer raised to compensate (1/cos of a large tilt would
    /// mostly push sideways).
    pub max_tilt_rad: f64,
    /// Height above ground (positive up) below which the vehicle counts as landed, m.
    pub ground_altitude_m: f64,
}

impl Default for FailsafeConfig {
    fn default() -> Self {
        Self {
            hold_s: 0.2,
            descent_rate_mps: 0.5,
            descent_accel_gain: 2.0,
            max_tilt_rad: 0.35,
            ground_altitude_m: 0.05,
        }
    }
}

/// A fail-safe setting it cannot fly safely with; the message names the field, e.g.
/// `failsafe hold_s must be >= 0, got -0.1`.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum FailsafeConfigError {
    #[error("failsafe {field} must be finite, got {value}")]
    NotFinite { field: &'static str, value: f64 },
    #[error("failsafe {field} must be >= 0, got {value}")]
    Negative { field: &'static str, value: f64 },
    #[error("failsafe {field} must be > 0, got {value}")]
    NotPositive { field: &'static str, value: f64 },
    #[error("failsafe {field} must be in (0, {max}], got {value}")]
    OutOfRange {
        field: &'static str,
        value: f64,
        max: f64,
    },
}

impl FailsafeConfigError {
    /// The [`FailsafeConfig`] field that was refused.
    pub fn field(&self) -> &'static str {
        match *self {
            Self::NotFinite { field, .. }
            | Self::Negative { field, .. }
            | Self::NotPositive { field, .. }
            | Self::OutOfRange { field, .. } => field,
        }
    }
}

impl FailsafeConfig {
    /// Rejects values the fail-safe cannot fly safely with.
    pub fn validate(&self) -> Result<(), FailsafeConfigError> {
        let fields = [
            ("hold_s", self.hold_s),
            ("descent_rate_mps", self.descent_rate_mps),
            ("descent_accel_gain", self.descent_accel_gain),
            ("max_tilt_rad", self.max_tilt_rad),
            ("ground_altitude_m", self.ground_altitude_m),
        ];
        if let Some(&(field, value)) = fields.iter().find(|(_, v)| !v.is_finite()) {
            return Err(FailsafeConfigError::NotFinite { field, value });
        }
        if self.hold_s < 0.0 {
            return Err(FailsafeConfigError::Negative {
                field: "hold_s",
                value: self.hold_s,
            });
        }
        if !(self.descent_rate_mps > 0.0 && self.descent_rate_mps <= MAX_DESCENT_RATE_MPS) {
            return Err(FailsafeConfigError::OutOfRange {
                field: "descent_rate_mps",
                value: self.descent_rate_mps,
                max: MAX_DESCENT_RATE_MPS,
            });
        }
        if self.descent_accel_gain <= 0.0 {
            return Err(FailsafeConfigError::NotPositive {
                field: "descent_accel_gain",
                value: self.descent_accel_gain,
            });
        }
        if !(self.max_tilt_rad > 0.0 && self.max_tilt_rad <= MAX_TILT_LIMIT_RAD) {
            return Err(FailsafeConfigError::OutOfRange {
                field: "max_tilt_rad",
                value: self.max_tilt_rad,
                max: MAX_TILT_LIMIT_RAD,
            });
        }
        Ok(())
    }
}

/// Where the fail-safe is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FailsafePhase {
    /// Commands are valid; the controllers fly.
    Inactive,
    /// Commands stopped less than `hold_s` ago; the last one is kept.
    Hold,
    /// Level descent at the configured down-speed.
    Descend,
    /// On the ground, rotors idle; only [`Failsafe::reset`] leaves it.
    Landed,
}

impl FailsafePhase {
    /// Lower-case name, for logs and telemetry.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Inactive => "inactive",
            Self::Hold => "hold",
            Self::Descend => "descend",
            Self::Landed => "landed",
        }
    }
}

/// The vehicle's own estimate, as the fail-safe sees it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FailsafeInput {
    /// (φ, θ, ψ), rad.
    pub euler_rad: Vector3<f64>,
    /// (φ̇, θ̇, ψ̇), rad/s.
    pub euler_rate_radps: Vector3<f64>,
    /// ω in body axes, rad/s.
    pub body_rate_radps: Vector3<f64>,
    /// NED velocity, m/s (z is the down-speed).
    pub velocity_ned_mps: Vector3<f64>,
    /// Height above ground, positive up, m.
    pub altitude_m: f64,
    /// Inertia about the CoM C, body axes.
    pub inertia_kgm2: Matrix3<f64>,
    /// r_oc: from the reference point O to the CoM C, body axes.
    pub com_offset_body_m: Vector3<f64>,
}

/// What the caller must apply to the rotors this step.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum FailsafeOutput {
    /// Apply the controllers' command (or, in hold, the last valid one).
    PassThrough,
    /// Apply this wrench about O through the mixer.
    Wrench {
        /// Total thrust along −z_body, N.
        thrust_n: f64,
        /// Body torque about O, N·m.
        torque_nm: Vector3<f64>,
    },
    /// Set the rotors to idle.
    Idle,
}

/// The fail-safe state machine: Inactive → Hold → Descend → Landed, back to Inactive from Hold or
/// Descend as soon as commands are valid again.
#[derive(Debug, Clone)]
pub struct Failsafe {
    cfg: FailsafeConfig,
    gains: AttitudeGains,
    mass_kg: f64,
    gravity_mps2: f64,
    phase: FailsafePhase,
    started_at_s: Option<f64>,
    descent_started_at_s: Option<f64>,
    descent_yaw_rad: f64,
}

impl Failsafe {
    /// `cfg` is expected to have passed [`FailsafeConfig::validate`].
    pub fn new(cfg: FailsafeConfig, gains: AttitudeGains, mass_kg: f64, gravity_mps2: f64) -> Self {
        Self {
            cfg,
            gains,
            mass_kg,
            gravity_mps2,
            phase: FailsafePhase::Inactive,
            started_at_s: None,
            descent_started_at_s: None,
            descent_yaw_rad: 0.0,
        }
    }

    /// Back to Inactive, forgetting any dropout (e.g. when the vehicle is re-armed).
    pub fn reset(&mut self) {
        self.phase = FailsafePhase::Inactive;
        self.started_at_s = None;
        self.descent_started_at_s = None;
        self.descent_yaw_rad = 0.0;
    }

    pub fn phase(&self) -> FailsafePhase {
        self.phase
    }

    /// When the commands stopped (None while Inactive).
    pub fn started_at_s(&self) -> Option<f64> {
        self.started_at_s
    }

    /// When the descent began (None before it).
    pub fn descent_started_at_s(&self) -> Option<f64> {
        self.descent_started_at_s
    }

    pub fn config(&self) -> &FailsafeConfig {
        &self.cfg
    }

    /// Advances the state machine at time `t_s` and says what to apply to the rotors.
    pub fn step(&mut self, t_s: f64, command_valid: bool, input: &FailsafeInput) -> FailsafeOutput {
        if self.phase == FailsafePhase::Landed {
            return FailsafeOutput::Idle;
        }
        if command_valid {
            self.reset();
            return FailsafeOutput::PassThrough;
        }
        let started_at_s = *self.started_at_s.get_or_insert(t_s);
        if self.phase == FailsafePhase::Inactive {
            self.phase = FailsafePhase::Hold;
        }
        if self.phase == FailsafePhase::Hold {
            if t_s < started_at_s + self.cfg.hold_s {
                return FailsafeOutput::PassThrough;
            }
            self.phase = FailsafePhase::Descend;
            self.descent_started_at_s = Some(t_s);
            // Hold the heading it had: turning during an emergency descent helps nothing.
            self.descent_yaw_rad = input.euler_rad.z;
        }

        if input.altitude_m <= self.cfg.ground_altitude_m
            && input.velocity_ned_mps.z.abs() < LANDED_MAX_VERTICAL_SPEED_MPS
        {
            self.phase = FailsafePhase::Landed;
            return FailsafeOutput::Idle;
        }
        let (thrust_n, torque_nm) = self.descent_wrench(input);
        FailsafeOutput::Wrench {
            thrust_n,
            torque_nm,
        }
    }

    /// Level attitude at the held yaw through (13); thrust from the vertical-speed loop, raised by the
    /// tilt (capped at `max_tilt_rad`) so that its vertical part is what the loop asked for.
    fn descent_wrench(&self, input: &FailsafeInput) -> (f64, Vector3<f64>) {
        let weight_n = self.mass_kg * self.gravity_mps2;
        let down_accel_mps2 =
            self.cfg.descent_accel_gain * (self.cfg.descent_rate_mps - input.velocity_ned_mps.z);
        let tilt_cos =
            (input.euler_rad.x.cos() * input.euler_rad.y.cos()).max(self.cfg.max_tilt_rad.cos());
        let thrust_n = self.mass_kg * (self.gravity_mps2 - down_accel_mps2) / tilt_cos;
        // A non-finite estimate must not reach the rotors: fall back to the weight, then no torque.
        let thrust_n = if thrust_n.is_finite() {
            thrust_n.clamp(
                MIN_THRUST_FRACTION * weight_n,
                MAX_THRUST_FRACTION * weight_n,
            )
        } else {
            weight_n
        };

        let zero = Vector3::zeros();
        let euler_d = Vector3::new(0.0, 0.0, self.descent_yaw_rad);
        let nu2 = attitude_law(
            &input.euler_rad,
            &input.euler_rate_radps,
            &euler_d,
            &zero,
            &zero,
            &self.gains,
        );
        let torque_nm = feedback_linearisation(
            &nu2,
            &input.euler_rad,
            &input.euler_rate_radps,
            &input.body_rate_radps,
            &input.inertia_kgm2,
            &input.com_offset_body_m,
            thrust_n,
        );
        let torque_nm = if torque_nm.iter().all(|x| x.is_finite()) {
            torque_nm
        } else {
            zero
        };
        (thrust_n, torque_nm)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const M: f64 = 4.5;
    const G: f64 = 9.80665;

    fn gains() -> AttitudeGains {
        AttitudeGains {
            k_p: Vector3::repeat(228.63),
            k_d: Vector3::repeat(24.69),
        }
    }

    fn failsafe() -> Failsafe {
        Failsafe::new(FailsafeConfig::default(), gains(), M, G)
    }

    /// Level, at rest, 1.5 m up, no CoM offset.
    fn input() -> FailsafeInput {
        FailsafeInput {
            euler_rad: Vector3::zeros(),
            euler_rate_radps: Vector3::zeros(),
            body_rate_radps: Vector3::zeros(),
            velocity_ned_mps: Vector3::zeros(),
            altitude_m: 1.5,
            inertia_kgm2: Matrix3::from_diagonal(&Vector3::new(0.14, 0.16, 0.22)),
            com_offset_body_m: Vector3::zeros(),
        }
    }

    fn wrench(out: FailsafeOutput) -> (f64, Vector3<f64>) {
        match out {
            FailsafeOutput::Wrench {
                thrust_n,
                torque_nm,
            } => (thrust_n, torque_nm),
            other => panic!("expected a wrench, got {other:?}"),
        }
    }

    /// A fail-safe already descending, for the wrench tests.
    fn descending(at: &FailsafeInput) -> Failsafe {
        let mut fs = failsafe();
        fs.step(0.0, false, at);
        let _ = wrench(fs.step(1.0, false, at));
        assert_eq!(fs.phase(), FailsafePhase::Descend);
        fs
    }

    #[test]
    fn config_validation() {
        assert!(FailsafeConfig::default().validate().is_ok());
        let ok = FailsafeConfig::default();
        let bad = [
            FailsafeConfig { hold_s: -0.1, ..ok },
            FailsafeConfig {
                hold_s: f64::NAN,
                ..ok
            },
            FailsafeConfig {
                descent_rate_mps: 0.0,
                ..ok
            },
            FailsafeConfig {
                descent_rate_mps: 3.5,
                ..ok
            },
            FailsafeConfig {
                descent_accel_gain: 0.0,
                ..ok
            },
            FailsafeConfig {
                max_tilt_rad: 0.0,
                ..ok
            },
            FailsafeConfig {
                max_tilt_rad: 1.2,
                ..ok
            },
            FailsafeConfig {
                ground_altitude_m: f64::INFINITY,
                ..ok
            },
        ];
        // Each is refused naming its field, with the message it had as a String.
        let refused = [
            ("hold_s", "failsafe hold_s must be >= 0, got -0.1"),
            ("hold_s", "failsafe hold_s must be finite, got NaN"),
            (
                "descent_rate_mps",
                "failsafe descent_rate_mps must be in (0, 3], got 0",
            ),
            (
                "descent_rate_mps",
                "failsafe descent_rate_mps must be in (0, 3], got 3.5",
            ),
            (
                "descent_accel_gain",
                "failsafe descent_accel_gain must be > 0, got 0",
            ),
            (
                "max_tilt_rad",
                "failsafe max_tilt_rad must be in (0, 1], got 0",
            ),
            (
                "max_tilt_rad",
                "failsafe max_tilt_rad must be in (0, 1], got 1.2",
            ),
            (
                "ground_altitude_m",
                "failsafe ground_altitude_m must be finite, got inf",
            ),
        ];
        for (cfg, (field, message)) in bad.iter().zip(refused) {
            let e = cfg.validate().expect_err("bad config accepted");
            assert_eq!(e.field(), field, "{cfg:?}");
            assert_eq!(e.to_string(), message);
        }
        let edge = FailsafeConfig {
            hold_s: 0.0,
            descent_rate_mps: 3.0,
            max_tilt_rad: 1.0,
            ..ok
        };
        assert!(edge.validate().is_ok());
        assert_eq!(FailsafePhase::Inactive.as_str(), "inactive");
        assert_eq!(FailsafePhase::Hold.as_str(), "hold");
        assert_eq!(FailsafePhase::Descend.as_str(), "descend");
        assert_eq!(FailsafePhase::Landed.as_str(), "landed");
    }

    #[test]
    fn phase_sequence_over_time() {
        let mut fs = failsafe();
        let hold_s = fs.config().hold_s;
        let mut x = input();
        let dt = 0.01;
        let mut seen_descend = false;
        for k in 0..=400 {
            let t = k as f64 * dt;
            let valid = t < 1.0 - 1e-9;
            // Touch down (and stop) at t = 3.
            if t >= 3.0 - 1e-9 {
                x.altitude_m = 0.0;
            }
            let out = fs.step(t, valid, &x);
            if valid {
                assert_eq!(fs.phase(), FailsafePhase::Inactive, "t {t}");
                assert_eq!(out, FailsafeOutput::PassThrough);
                assert_eq!(fs.started_at_s(), None);
            } else if t < 1.0 + hold_s - 1e-9 {
                assert_eq!(fs.phase(), FailsafePhase::Hold, "t {t}");
                assert_eq!(out, FailsafeOutput::PassThrough);
                assert!((fs.started_at_s().expect("stopped") - 1.0).abs() < 1e-9);
                assert_eq!(fs.descent_started_at_s(), None);
            } else if t < 3.0 - 1e-9 {
                assert_eq!(fs.phase(), FailsafePhase::Descend, "t {t}");
                let _ = wrench(out);
                let t_descent = fs.descent_started_at_s().expect("descending");
                assert!((t_descent - (1.0 + hold_s)).abs() < 1e-9);
                seen_descend = true;
            } else {
                assert_eq!(fs.phase(), FailsafePhase::Landed, "t {t}");
                assert_eq!(out, FailsafeOutput::Idle);
            }
        }
        assert!(seen_descend);
        // Landed is final: valid commands do not restart the rotors; only reset does.
        assert_eq!(fs.step(5.0, true, &x), FailsafeOutput::Idle);
        assert_eq!(fs.phase(), FailsafePhase::Landed);
        fs.reset();
        assert_eq!(fs.phase(), FailsafePhase::Inactive);
        assert_eq!(fs.started_at_s(), None);
        assert_eq!(fs.step(5.1, true, &x), FailsafeOutput::PassThrough);
    }

    #[test]
    fn stopped_from_the_start_and_on_the_ground_lands_after_the_hold() {
        let mut fs = failsafe();
        let x = FailsafeInput {
            altitude_m: 0.0,
            ..input()
        };
        assert_eq!(fs.step(0.0, false, &x), FailsafeOutput::PassThrough);
        assert_eq!(fs.phase(), FailsafePhase::Hold);
        assert_eq!(fs.started_at_s(), Some(0.0));
        assert_eq!(fs.step(0.3, false, &x), FailsafeOutput::Idle);
        assert_eq!(fs.phase(), FailsafePhase::Landed);
        // Below ground height but still moving fast: not landed yet.
        let mut fs = failsafe();
        let moving = FailsafeInput {
            altitude_m: 0.0,
            velocity_ned_mps: Vector3::new(0.0, 0.0, 0.5),
            ..input()
        };
        fs.step(0.0, false, &moving);
        let _ = wrench(fs.step(0.3, false, &moving));
        assert_eq!(fs.phase(), FailsafePhase::Descend);
    }

    #[test]
    fn recovers_when_commands_come_back() {
        let x = input();
        // During hold.
        let mut fs = failsafe();
        fs.step(0.0, true, &x);
        fs.step(1.0, false, &x);
        assert_eq!(fs.phase(), FailsafePhase::Hold);
        assert_eq!(fs.step(1.1, true, &x), FailsafeOutput::PassThrough);
        assert_eq!(fs.phase(), FailsafePhase::Inactive);
        assert_eq!(fs.started_at_s(), None);
        // A new dropout starts a new hold from its own time.
        fs.step(2.0, false, &x);
        assert_eq!(fs.started_at_s(), Some(2.0));
        assert_eq!(fs.step(2.15, false, &x), FailsafeOutput::PassThrough);
        assert_eq!(fs.phase(), FailsafePhase::Hold);

        // During descent.
        let mut fs = failsafe();
        fs.step(1.0, false, &x);
        let _ = wrench(fs.step(1.5, false, &x));
        assert_eq!(fs.phase(), FailsafePhase::Descend);
        assert_eq!(fs.step(1.6, true, &x), FailsafeOutput::PassThrough);
        assert_eq!(fs.phase(), FailsafePhase::Inactive);
        assert_eq!(fs.started_at_s(), None);
        assert_eq!(fs.descent_started_at_s(), None);
        assert_eq!(fs.step(1.7, false, &x), FailsafeOutput::PassThrough);
        assert_eq!(fs.phase(), FailsafePhase::Hold);
    }

    #[test]
    fn thrust_compensates_tilt_at_the_descent_rate() {
        let rate = FailsafeConfig::default().descent_rate_mps;
        let (roll, pitch) = (0.1, -0.15);
        let x = FailsafeInput {
            euler_rad: Vector3::new(roll, pitch, 0.4),
            velocity_ned_mps: Vector3::new(0.3, -0.2, rate),
            ..input()
        };
        let mut fs = descending(&x);
        let (thrust, _) = wrench(fs.step(1.1, false, &x));
        let expected = M * G / (roll.cos() * pitch.cos());
        assert!((thrust - expected).abs() < 1e-9, "{thrust} vs {expected}");
        assert!(thrust > M * G);

        // Past the tilt limit the compensation stops growing.
        let tilted = FailsafeInput {
            euler_rad: Vector3::new(0.6, 0.0, 0.4),
            ..x
        };
        let (thrust, _) = wrench(fs.step(1.2, false, &tilted));
        let capped = M * G / FailsafeConfig::default().max_tilt_rad.cos();
        assert!((thrust - capped).abs() < 1e-9, "{thrust} vs {capped}");
    }

    #[test]
    fn thrust_brakes_a_fast_descent_and_is_clamped() {
        let cfg = FailsafeConfig::default();
        let at_speed = |v_down: f64| FailsafeInput {
            velocity_ned_mps: Vector3::new(0.0, 0.0, v_down),
            ..input()
        };
        let mut fs = descending(&input());
        // 1 m/s too fast: a = −gain·1, thrust m(g + gain).
        let (thrust, _) = wrench(fs.step(1.1, false, &at_speed(cfg.descent_rate_mps + 1.0)));
        assert!(thrust > M * G);
        assert!((thrust - M * (G + cfg.descent_accel_gain)).abs() < 1e-9);
        // Far too fast: clamped at 1.5 m g.
        let (thrust, _) = wrench(fs.step(1.2, false, &at_speed(10.0)));
        assert!((thrust - MAX_THRUST_FRACTION * M * G).abs() < 1e-9);
        // Climbing fast: the loop asks for less than nothing; clamped at 0.2 m g.
        let (thrust, _) = wrench(fs.step(1.3, false, &at_speed(-10.0)));
        assert!((thrust - MIN_THRUST_FRACTION * M * G).abs() < 1e-9);
        // Slower than the rate: less than the weight, to speed up.
        let (thrust, _) = wrench(fs.step(1.4, false, &at_speed(0.0)));
        assert!(thrust < M * G);
        // A broken estimate still gives finite, bounded output.
        let broken = FailsafeInput {
            velocity_ned_mps: Vector3::new(0.0, 0.0, f64::NAN),
            euler_rate_radps: Vector3::new(f64::NAN, 0.0, 0.0),
            ..input()
        };
        let (thrust, torque) = wrench(fs.step(1.5, false, &broken));
        assert!((thrust - M * G).abs() < 1e-9 && torque == Vector3::zeros());
    }

    #[test]
    fn torque_levels_the_vehicle_and_holds_the_descent_yaw() {
        let start = FailsafeInput {
            euler_rad: Vector3::new(0.0, 0.0, 0.7),
            ..input()
        };
        let mut fs = descending(&start);

        // Rolled right with roll_d = 0: roll torque must be negative (roll back left).
        let rolled = FailsafeInput {
            euler_rad: Vector3::new(0.1, 0.0, 0.7),
            ..input()
        };
        let (_, torque) = wrench(fs.step(1.1, false, &rolled));
        assert!(torque.x < 0.0, "{torque:?}");
        assert!(torque.y.abs() < 1e-12 && torque.z.abs() < 1e-12);

        // Nose up: negative pitch torque.
        let pitched = FailsafeInput {
            euler_rad: Vector3::new(0.0, 0.1, 0.7),
            ..input()
        };
        let (_, torque) = wrench(fs.step(1.2, false, &pitched));
        assert!(torque.y < 0.0, "{torque:?}");

        // Yaw drifted past the yaw the descent began with: yaw torque pulls back.
        let yawed = FailsafeInput {
            euler_rad: Vector3::new(0.0, 0.0, 0.8),
            ..input()
        };
        let (_, torque) = wrench(fs.step(1.3, false, &yawed));
        assert!(torque.z < 0.0, "{torque:?}");
        assert!(torque.x.abs() < 1e-12);

        // Level at the held yaw, with the arm's CoM forward: the static pitch torque is cancelled
        // exactly as (13) does for the controllers.
        let offset = FailsafeInput {
            euler_rad: Vector3::new(0.0, 0.0, 0.7),
            com_offset_body_m: Vector3::new(0.12, 0.0, 0.04),
            velocity_ned_mps: Vector3::new(0.0, 0.0, 0.5),
            ..input()
        };
        let (thrust, torque) = wrench(fs.step(1.4, false, &offset));
        let expected = feedback_linearisation(
            &Vector3::zeros(),
            &offset.euler_rad,
            &Vector3::zeros(),
            &Vector3::zeros(),
            &offset.inertia_kgm2,
            &offset.com_offset_body_m,
            thrust,
        );
        assert!((torque - expected).norm() < 1e-12);
        assert!((torque.y - 0.12 * M * G).abs() < 1e-9, "{torque:?}");
    }

    #[test]
    fn point_mass_descent_converges_and_lands() {
        let cfg = FailsafeConfig::default();
        let mut fs = failsafe();
        let dt = 0.001;
        // NED: z down, altitude = −z.
        let mut z = -1.5;
        let mut v_down: f64 = 0.0;
        // The last valid command before the dropout: hover.
        let last_thrust = M * G;
        let settle_s = 3.0 / cfg.descent_accel_gain;
        let mut landed_at = None;
        let mut checked_after_settling = 0;
        for k in 0..20_000 {
            let t = k as f64 * dt;
            let valid = t < 1.0;
            let x = FailsafeInput {
                velocity_ned_mps: Vector3::new(0.0, 0.0, v_down),
                altitude_m: -z,
                ..input()
            };
            let thrust = match fs.step(t, valid, &x) {
                FailsafeOutput::PassThrough => last_thrust,
                FailsafeOutput::Wrench { thrust_n, .. } => thrust_n,
                FailsafeOutput::Idle => 0.0,
            };
            if let Some(t_descent) = fs.descent_started_at_s() {
                if fs.phase() == FailsafePhase::Descend && t >= t_descent + settle_s {
                    let err = (v_down - cfg.descent_rate_mps).abs();
                    assert!(err <= 0.05 * cfg.descent_rate_mps, "t {t}: v {v_down}");
                    checked_after_settling += 1;
                }
            }
            if fs.phase() == FailsafePhase::Landed {
                landed_at = Some(t);
                break;
            }
            // z'' = g − T/m, with the ground stopping the fall.
            v_down += (G - thrust / M) * dt;
            z += v_down * dt;
            if z >= 0.0 {
                z = 0.0;
                v_down = v_down.min(0.0);
            }
        }
        assert!(
            checked_after_settling > 100,
            "converged before touching down"
        );
        let landed_at = landed_at.expect("reached Landed");
        // 1.5 m at ≈0.5 m/s after a 0.2 s hold from t = 1.
        assert!(landed_at > 4.0 && landed_at < 5.5, "landed at {landed_at}");
    }
}
