//! Test harness: analytic trajectories with consistent IMU signals, a seeded IMU/mocap simulator
//! with latency, and error statistics for the estimator.
#![allow(dead_code)]

use aerograsp_estimation::{Eskf, EskfConfig, FilterCounters, FuseOutcome};
use nalgebra::{UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

pub const G: f64 = 9.80665;
pub const IMU_PERIOD_NS: u64 = 2_000_000; // 500 Hz
pub const MOCAP_PERIOD_NS: u64 = 10_000_000; // 100 Hz

/// True kinematics at one instant.
#[derive(Debug, Clone, Copy)]
pub struct Truth {
    pub position_m: Vector3<f64>,
    pub velocity_mps: Vector3<f64>,
    pub accel_mps2: Vector3<f64>,
    pub attitude: UnitQuaternion<f64>,
    pub body_rate_radps: Vector3<f64>,
}

impl Truth {
    /// What an ideal IMU reads: f_b = qᵀ (a_w − g_w) with g_w = (0, 0, +g) in NED.
    pub fn specific_force(&self) -> Vector3<f64> {
        self.attitude.inverse() * (self.accel_mps2 - Vector3::new(0.0, 0.0, G))
    }
}

/// Attitude from Z-Y-X Euler angles and their rates; body rate from the Euler-rate map.
fn euler_truth(
    (roll, pitch, yaw): (f64, f64, f64),
    (droll, dpitch, dyaw): (f64, f64, f64),
) -> (UnitQuaternion<f64>, Vector3<f64>) {
    let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
    let (sr, cr) = roll.sin_cos();
    let (sp, cp) = pitch.sin_cos();
    let w = Vector3::new(
        droll - dyaw * sp,
        dpitch * cr + dyaw * sr * cp,
        -dpitch * sr + dyaw * cr * cp,
    );
    (q, w)
}

/// Analytic flight paths.
#[derive(Debug, Clone, Copy)]
pub enum Trajectory {
    /// Hovering still with a small fixed tilt and heading.
    Static,
    /// Circle of radius 1.5 m at 1 rad/s (1.5 m/s, 1.5 m/s² centripetal) with vertical bobbing,
    /// yaw following the heading and roll/pitch oscillations.
    Circle,
}

impl Trajectory {
    pub fn truth(self, t: f64) -> Truth {
        match self {
            Trajectory::Static => {
                let (attitude, body_rate_radps) = euler_truth((0.03, -0.02, 0.7), (0.0, 0.0, 0.0));
                Truth {
                    position_m: Vector3::new(0.4, -0.3, -1.2),
                    velocity_mps: Vector3::zeros(),
                    accel_mps2: Vector3::zeros(),
                    attitude,
                    body_rate_radps,
                }
            }
            Trajectory::Circle => {
                let (r, w) = (1.5, 1.0);
                let (bz, wz) = (0.2, 2.0);
                let (s, c) = (w * t).sin_cos();
                let (sz, cz) = (wz * t).sin_cos();
                let position_m = Vector3::new(r * s, r * (1.0 - c), -1.5 + bz * sz);
                let velocity_mps = Vector3::new(r * w * c, r * w * s, bz * wz * cz);
                let accel_mps2 = Vector3::new(-r * w * w * s, r * w * w * c, -bz * wz * wz * sz);
                let (ar, fr) = (0.15, 1.3);
                let (ap, fp, php) = (0.1, 0.7, 0.5);
                let roll = ar * (fr * t).sin();
                let droll = ar * fr * (fr * t).cos();
                let pitch = ap * (fp * t + php).sin();
                let dpitch = ap * fp * (fp * t + php).cos();
                let (attitude, body_rate_radps) =
                    euler_truth((roll, pitch, w * t), (droll, dpitch, w));
                Truth {
                    position_m,
                    velocity_mps,
                    accel_mps2,
                    attitude,
                    body_rate_radps,
                }
            }
        }
    }
}

/// One simulated run.
#[derive(Debug, Clone)]
pub struct SimSpec {
    pub trajectory: Trajectory,
    pub duration_s: f64,
    /// Statistics start after this time (convergence).
    pub eval_after_s: f64,
    pub latency_ns: u64,
    /// Mocap sample instants are offset from the IMU grid by this much, so poses fall between
    /// IMU samples.
    pub mocap_offset_ns: u64,
    /// false: deliver late poses stamped as if taken now (the naive filter).
    pub compensate_latency: bool,
    pub accel_bias: Vector3<f64>,
    pub gyro_bias: Vector3<f64>,
    pub accel_noise_std: f64,
    pub gyro_noise_std: f64,
    pub mocap_position_std_m: f64,
    pub mocap_attitude_std_rad: f64,
    /// Every n-th pose is displaced by `outlier_offset_m` (0 = none).
    pub outlier_every: usize,
    pub outlier_offset_m: Vector3<f64>,
    /// Initial pose handed to `initialise` is perturbed by this much.
    pub initial_position_error_m: Vector3<f64>,
    pub initialise_with_true_velocity: bool,
    pub seed: u64,
}

impl SimSpec {
    pub fn new(trajectory: Trajectory) -> Self {
        Self {
            trajectory,
            duration_s: 20.0,
            eval_after_s: 5.0,
            latency_ns: 0,
            mocap_offset_ns: 0,
            compensate_latency: true,
            accel_bias: Vector3::zeros(),
            gyro_bias: Vector3::zeros(),
            accel_noise_std: 0.05,
            gyro_noise_std: 0.003,
            mocap_position_std_m: 0.002,
            mocap_attitude_std_rad: 0.005,
            outlier_every: 0,
            outlier_offset_m: Vector3::zeros(),
            initial_position_error_m: Vector3::zeros(),
            initialise_with_true_velocity: true,
            seed: 7,
        }
    }
}

#[derive(Debug, Clone)]
pub struct RunStats {
    pub position_rms_m: f64,
    pub velocity_rms_mps: f64,
    pub attitude_rms_rad: f64,
    /// RMS of the filter's own one-sigma position figure over the same window (per axis).
    pub reported_position_std_m: f64,
    pub final_gyro_bias_error: Vector3<f64>,
    pub final_accel_bias_error: Vector3<f64>,
    pub outliers_injected: u64,
    pub counters: FilterCounters,
    pub rejected_count: u64,
    pub samples: usize,
    /// Wall time of the whole run (filter plus simulation), for a rough cost figure.
    pub wall_time_s: f64,
    pub imu_steps: u64,
}

struct DelayedPose {
    t_sample_ns: u64,
    position_m: Vector3<f64>,
    attitude: UnitQuaternion<f64>,
}

pub fn run(spec: &SimSpec, config: EskfConfig) -> RunStats {
    let mut eskf = match Eskf::new(config) {
        Ok(f) => f,
        Err(e) => panic!("config rejected: {e}"),
    };
    let mut rng = ChaCha8Rng::seed_from_u64(spec.seed);
    let accel_noise = Normal::new(0.0, spec.accel_noise_std).expect("accel std");
    let gyro_noise = Normal::new(0.0, spec.gyro_noise_std).expect("gyro std");
    let pos_noise = Normal::new(0.0, spec.mocap_position_std_m).expect("pos std");
    let att_noise = Normal::new(0.0, spec.mocap_attitude_std_rad).expect("att std");
    let draw3 = |d: &Normal<f64>, rng: &mut ChaCha8Rng| {
        Vector3::new(d.sample(rng), d.sample(rng), d.sample(rng))
    };

    let started = std::time::Instant::now();
    let t0 = spec.trajectory.truth(0.0);
    let v0 = if spec.initialise_with_true_velocity {
        t0.velocity_mps
    } else {
        Vector3::zeros()
    };
    eskf.initialise_with_velocity(
        0,
        t0.position_m + spec.initial_position_error_m,
        v0,
        t0.attitude,
    );

    let end_ns = (spec.duration_s * 1e9) as u64;
    let eval_ns = (spec.eval_after_s * 1e9) as u64;
    let mut next_mocap_ns = MOCAP_PERIOD_NS + spec.mocap_offset_ns;
    let mut in_flight: std::collections::VecDeque<DelayedPose> = Default::default();
    let mut pose_index = 0usize;
    let mut outliers = 0u64;

    let (mut sp, mut sv, mut sa, mut sstd) = (0.0, 0.0, 0.0, 0.0);
    let mut n = 0usize;
    let mut t_ns = IMU_PERIOD_NS;
    while t_ns <= end_ns {
        // Mocap poses taken up to now enter the "network" with their latency.
        while next_mocap_ns <= t_ns {
            let truth = spec.trajectory.truth(next_mocap_ns as f64 * 1e-9);
            let mut position_m = truth.position_m + draw3(&pos_noise, &mut rng);
            pose_index += 1;
            if spec.outlier_every > 0 && pose_index.is_multiple_of(spec.outlier_every) {
                position_m += spec.outlier_offset_m;
                outliers += 1;
            }
            let attitude =
                truth.attitude * UnitQuaternion::from_scaled_axis(draw3(&att_noise, &mut rng));
            in_flight.push_back(DelayedPose {
                t_sample_ns: next_mocap_ns,
                position_m,
                attitude,
            });
            next_mocap_ns += MOCAP_PERIOD_NS;
        }

        let truth = spec.trajectory.truth(t_ns as f64 * 1e-9);
        let f = truth.specific_force() + spec.accel_bias + draw3(&accel_noise, &mut rng);
        let w = truth.body_rate_radps + spec.gyro_bias + draw3(&gyro_noise, &mut rng);
        eskf.predict(t_ns, f, w);

        while in_flight
            .front()
            .is_some_and(|p| p.t_sample_ns + spec.latency_ns <= t_ns)
        {
            let Some(pose) = in_flight.pop_front() else {
                break;
            };
            let stamp = if spec.compensate_latency {
                pose.t_sample_ns
            } else {
                eskf.state().t_ns
            };
            let outcome = eskf.fuse_pose(stamp, pose.position_m, pose.attitude);
            assert!(
                !matches!(
                    outcome,
                    FuseOutcome::InvalidInput | FuseOutcome::NotInitialised
                ),
                "unexpected outcome {outcome:?}"
            );
        }

        if t_ns > eval_ns {
            let s = eskf.state();
            assert_eq!(s.t_ns, t_ns);
            sp += (s.position_m - truth.position_m).norm_squared();
            sv += (s.velocity_mps - truth.velocity_mps).norm_squared();
            sa += (truth.attitude.inverse() * s.attitude)
                .scaled_axis()
                .norm_squared();
            sstd += s.position_std_m.norm_squared();
            n += 1;
        }
        t_ns += IMU_PERIOD_NS;
    }
    let s = eskf.state();
    let nf = n.max(1) as f64;
    RunStats {
        // Per-axis RMS, so it compares directly with the per-axis mocap σ.
        position_rms_m: (sp / nf / 3.0).sqrt(),
        velocity_rms_mps: (sv / nf / 3.0).sqrt(),
        attitude_rms_rad: (sa / nf / 3.0).sqrt(),
        reported_position_std_m: (sstd / nf / 3.0).sqrt(),
        final_gyro_bias_error: s.gyro_bias - spec.gyro_bias,
        final_accel_bias_error: s.accel_bias - spec.accel_bias,
        outliers_injected: outliers,
        counters: eskf.counters(),
        rejected_count: eskf.rejected_count(),
        samples: n,
        wall_time_s: started.elapsed().as_secs_f64(),
        imu_steps: eskf.counters().imu_steps,
    }
}

pub fn print_stats(label: &str, s: &RunStats) {
    println!(
        "{label}: position RMS {:.3} mm/axis (reported σ {:.3} mm), velocity RMS {:.2} mm/s/axis, \
         attitude RMS {:.3} mrad/axis, gyro-bias error {:.2e} rad/s, accel-bias error {:.2e} m/s², \
         fused {}, gated {}, too old {}, deferred {}, resets {}",
        s.position_rms_m * 1e3,
        s.reported_position_std_m * 1e3,
        s.velocity_rms_mps * 1e3,
        s.attitude_rms_rad * 1e3,
        s.final_gyro_bias_error.norm(),
        s.final_accel_bias_error.norm(),
        s.counters.poses_fused,
        s.counters.poses_gated,
        s.counters.poses_too_old,
        s.counters.poses_deferred,
        s.counters.gate_resets,
    );
}
