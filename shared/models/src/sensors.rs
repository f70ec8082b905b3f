//! Sensor models: IMU (specific force and body rate with bias and white noise) and a
//! motion-capture pose delayed by a fixed latency. Noise comes from the caller's seeded RNG so
//! runs are reproducible.

use nalgebra::{UnitQuaternion, Vector3};

/// One IMU reading.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuReading {
    pub specific_force_mps2: Vector3<f64>,
    pub body_rate_radps: Vector3<f64>,
}

/// IMU error model.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuModel {
    pub accel_bias: Vector3<f64>,
    pub gyro_bias: Vector3<f64>,
    pub accel_noise_std: f64,
    pub gyro_noise_std: f64,
}

impl ImuModel {
    /// Reading at the IMU point: f = Rᵀ(a − g_w), plus bias and noise; `noise` holds six
    /// standard-normal draws (accel xyz, gyro xyz).
    pub fn read(
        &self,
        attitude: &UnitQuaternion<f64>,
        accel_world: &Vector3<f64>,
        gravity_world: &Vector3<f64>,
        body_rate: &Vector3<f64>,
        noise: &[f64; 6],
    ) -> ImuReading {
        let f = attitude.inverse_transform_vector(&(accel_world - gravity_world));
        let na = Vector3::new(noise[0], noise[1], noise[2]) * self.accel_noise_std;
        let ng = Vector3::new(noise[3], noise[4], noise[5]) * self.gyro_noise_std;
        ImuReading {
            specific_force_mps2: f + self.accel_bias + na,
            body_rate_radps: body_rate + self.gyro_bias + ng,
        }
    }
}

/// A pose taken at `t_sample_ns`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseReading {
    pub t_sample_ns: u64,
    pub position_m: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
}

/// Motion capture: noisy pose, delivered `latency_ns` after it was taken (fixed-capacity FIFO).
#[derive(Debug, Clone)]
pub struct MocapModel {
    pub position_noise_std_m: f64,
    pub attitude_noise_std_rad: f64,
    pub latency_ns: u64,
    queue: [Option<PoseReading>; 32],
    head: usize,
    len: usize,
}

impl MocapModel {
    pub fn new(position_noise_std_m: f64, attitude_noise_std_rad: f64, latency_ns: u64) -> Self {
        Self {
            position_noise_std_m,
            attitude_noise_std_rad,
            latency_ns,
            queue: [None; 32],
            head: 0,
            len: 0,
        }
    }

    /// Take a pose now; `noise` holds six standard-normal draws (position xyz, rotation xyz).
    /// Returns false if the delay line is full (latency too long for the rate).
    pub fn take(
        &mut self,
        t_ns: u64,
        position: &Vector3<f64>,
        attitude: &UnitQuaternion<f64>,
        noise: &[f64; 6],
    ) -> bool {
        if self.len == self.queue.len() {
            return false;
        }
        let dp = Vector3::new(noise[0], noise[1], noise[2]) * self.position_noise_std_m;
        let dr = Vector3::new(noise[3], noise[4], noise[5]) * self.attitude_noise_std_rad;
        let reading = PoseReading {
            t_sample_ns: t_ns,
            position_m: position + dp,
            attitude: UnitQuaternion::from_scaled_axis(dr) * attitude,
        };
        let tail = (self.head + self.len) % self.queue.len();
        self.queue[tail] = Some(reading);
        self.len += 1;
        true
    }

    /// The oldest pose whose latency has elapsed at `now_ns`, if any.
    pub fn deliver(&mut self, now_ns: u64) -> Option<PoseReading> {
        if self.len == 0 {
            return None;
        }
        let r = self.queue[self.head]?;
        if now_ns < r.t_sample_ns + self.latency_ns {
            return None;
        }
        self.queue[self.head] = None;
        self.head = (self.head + 1) % self.queue.len();
        self.len -= 1;
        Some(r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn imu_reads_minus_g_at_rest() {
        let m = ImuModel {
            accel_bias: Vector3::zeros(),
            gyro_bias: Vector3::zeros(),
            accel_noise_std: 0.0,
            gyro_noise_std: 0.0,
        };
        let g = Vector3::new(0.0, 0.0, 9.80665);
        let r = m.read(
            &UnitQuaternion::identity(),
            &Vector3::zeros(),
            &g,
            &Vector3::zeros(),
            &[0.0; 6],
        );
        assert!((r.specific_force_mps2 - Vector3::new(0.0, 0.0, -9.80665)).norm() < 1e-12);
        // Rolled 90° right (FRD): the upward support force lies along body −y.
        let q = UnitQuaternion::from_euler_angles(std::f64::consts::FRAC_PI_2, 0.0, 0.0);
        let r = m.read(&q, &Vector3::zeros(), &g, &Vector3::zeros(), &[0.0; 6]);
        // Body y axis points down after a +90° roll, so the upward reaction reads −g along y.
        assert!((r.specific_force_mps2 - Vector3::new(0.0, -9.80665, 0.0)).norm() < 1e-9);
    }

    #[test]
    fn mocap_delivers_after_latency_in_order() {
        let mut m = MocapModel::new(0.0, 0.0, 30_000_000);
        let q = UnitQuaternion::identity();
        assert!(m.take(0, &Vector3::new(1.0, 0.0, 0.0), &q, &[0.0; 6]));
        assert!(m.take(10_000_000, &Vector3::new(2.0, 0.0, 0.0), &q, &[0.0; 6]));
        assert!(m.deliver(29_999_999).is_none());
        let first = m.deliver(30_000_000).expect("due");
        assert_eq!(first.t_sample_ns, 0);
        assert_eq!(first.position_m.x, 1.0);
        assert!(m.deliver(30_000_000).is_none());
        assert_eq!(m.deliver(40_000_000).expect("due").position_m.x, 2.0);
    }
}

/// Rotor vibration on the IMU (MODEL.md §8): at each rotor's shaft frequency ω_i/2π and at twice
/// it (blade pass, two-blade propellers), summed over the six rotors, each harmonic of each rotor
/// on each axis with its own random phase. The amplitudes are set so that at the hover speed the
/// sum has `accel_rms_mps2` / `gyro_rms_radps` RMS per axis, `fundamental_share` of its power at
/// the shaft frequency; away from hover each rotor's part scales with (ω_i/ω_hover)² (an
/// imbalance force grows with the square of the speed).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RotorVibration {
    /// Sinusoid amplitude per rotor and axis at hover: [fundamental, blade pass].
    accel_amplitude: [f64; 2],
    gyro_amplitude: [f64; 2],
    hover_radps: f64,
    /// Shaft angle of each rotor, rad (the integral of its speed).
    angle: [f64; crate::ROTOR_COUNT],
    speed: [f64; crate::ROTOR_COUNT],
    /// Phases [rotor][harmonic][axis]: accelerometer, then gyroscope.
    accel_phase: [[[f64; 3]; 2]; crate::ROTOR_COUNT],
    gyro_phase: [[[f64; 3]; 2]; crate::ROTOR_COUNT],
}

impl RotorVibration {
    /// `phase01()` gives independent U(0, 1) draws (the caller's seeded stream) for the phases.
    pub fn new(
        accel_rms_mps2: f64,
        gyro_rms_radps: f64,
        fundamental_share: f64,
        hover_radps: f64,
        mut phase01: impl FnMut() -> f64,
    ) -> Self {
        let n = crate::ROTOR_COUNT as f64;
        // n sinusoids of amplitude A have power n·A²/2.
        let amp = |rms: f64| {
            [fundamental_share, 1.0 - fundamental_share].map(|s| (2.0 * s * rms * rms / n).sqrt())
        };
        let mut phases = || {
            [(); crate::ROTOR_COUNT]
                .map(|_| [(); 2].map(|_| [(); 3].map(|_| std::f64::consts::TAU * phase01())))
        };
        Self {
            accel_amplitude: amp(accel_rms_mps2),
            gyro_amplitude: amp(gyro_rms_radps),
            hover_radps,
            angle: [0.0; crate::ROTOR_COUNT],
            speed: [0.0; crate::ROTOR_COUNT],
            accel_phase: phases(),
            gyro_phase: phases(),
        }
    }

    /// Turn each shaft by its speed over `dt_s` (one physics step).
    pub fn step(&mut self, rotor_speed_radps: &[f64; crate::ROTOR_COUNT], dt_s: f64) {
        for (i, w) in rotor_speed_radps.iter().enumerate() {
            self.angle[i] = (self.angle[i] + w * dt_s) % std::f64::consts::TAU;
            self.speed[i] = *w;
        }
    }

    fn sum(
        &self,
        amplitude: &[f64; 2],
        phase: &[[[f64; 3]; 2]; crate::ROTOR_COUNT],
    ) -> Vector3<f64> {
        let mut v = Vector3::zeros();
        for ((speed, shaft), rotor_phase) in self.speed.iter().zip(&self.angle).zip(phase) {
            let scale = (speed / self.hover_radps).powi(2);
            for (h, (a, harmonic_phase)) in amplitude.iter().zip(rotor_phase).enumerate() {
                let angle = (h + 1) as f64 * shaft;
                for (axis, p) in harmonic_phase.iter().enumerate() {
                    v[axis] += scale * a * (angle + p).sin();
                }
            }
        }
        v
    }

    /// The vibration's part of the specific force now, body frame.
    pub fn accel(&self) -> Vector3<f64> {
        self.sum(&self.accel_amplitude, &self.accel_phase)
    }

    /// The vibration's part of the body rate now.
    pub fn gyro(&self) -> Vector3<f64> {
        self.sum(&self.gyro_amplitude, &self.gyro_phase)
    }
}

#[cfg(test)]
mod vibration_tests {
    use super::*;

    #[test]
    fn at_hover_the_vibration_has_the_stated_rms_and_frequencies() {
        let mut k = 0u64;
        let mut draws = || {
            k += 1;
            ((k * 2654435761) % 1000) as f64 / 1000.0
        };
        let hover = 446.0;
        let mut v = RotorVibration::new(2.0, 0.05, 0.6, hover, &mut draws);
        // Slightly different speeds, as a hovering vehicle's rotors are.
        let speeds = [440.0, 452.0, 446.0, 443.0, 449.0, 447.0];
        let dt = 1e-4;
        let n = 200_000; // 20 s
        let (mut sa, mut sg) = (Vector3::zeros(), Vector3::zeros());
        let mut x = Vec::with_capacity(n);
        for _ in 0..n {
            v.step(&speeds, dt);
            let (a, g) = (v.accel(), v.gyro());
            sa += a.component_mul(&a);
            sg += g.component_mul(&g);
            x.push(a.x);
        }
        // RMS per axis: the speeds' (ω/ω_hover)² moves it by under 2 %.
        for axis in 0..3 {
            let ra = (sa[axis] / n as f64).sqrt();
            let rg = (sg[axis] / n as f64).sqrt();
            assert!((ra - 2.0).abs() < 0.15, "accel axis {axis}: {ra}");
            assert!((rg - 0.05).abs() < 0.004, "gyro axis {axis}: {rg}");
        }
        // The power sits at the shaft (≈ 71 Hz) and blade-pass (≈ 142 Hz) frequencies:
        // projections onto a 71 Hz and a 142 Hz band hold nearly all of it, a 30 Hz one none.
        let band = |f: f64| {
            let w = std::f64::consts::TAU * f;
            let (mut c, mut s) = (0.0, 0.0);
            for (j, xi) in x.iter().enumerate() {
                let t = j as f64 * dt;
                c += xi * (w * t).cos();
                s += xi * (w * t).sin();
            }
            2.0 * (c * c + s * s).sqrt() / n as f64
        };
        let f_shaft = 446.0 / std::f64::consts::TAU;
        assert!(band(f_shaft) > 0.1 && band(2.0 * f_shaft) > 0.1);
        assert!(band(30.0) < 0.02, "{}", band(30.0));
        // Rotors at rest do not vibrate.
        v.step(&[0.0; 6], dt);
        assert_eq!(v.accel(), Vector3::zeros());
    }
}
