//! ESKF steps, as state-estimator runs them: an IMU predict at 500 Hz, a mocap fuse at 100 Hz.
//! `cargo bench -p aerograsp-estimation`.

use aerograsp_estimation::{Eskf, EskfConfig};
use divan::{black_box, Bencher};
use nalgebra::{UnitQuaternion, Vector3};

fn main() {
    divan::main();
}

const IMU_NS: u64 = 2_000_000;
const G: f64 = 9.80665;

/// A filter that has run for one second at hover: its covariance and history are warm.
fn warm() -> (Eskf, u64) {
    let mut f = Eskf::new(EskfConfig::default()).expect("default config");
    let pose = UnitQuaternion::identity();
    f.initialise(0, Vector3::new(0.0, 0.0, 1.5), pose);
    let mut t = 0;
    for k in 1..=500u64 {
        t = k * IMU_NS;
        f.predict(t, Vector3::new(0.0, 0.0, -G), Vector3::zeros());
        if k % 5 == 0 {
            f.fuse_pose(t - 10_000_000, Vector3::new(0.0, 0.0, 1.5), pose);
        }
    }
    (f, t)
}

#[divan::bench]
fn predict(bencher: Bencher) {
    let (mut f, mut t) = warm();
    bencher.bench_local(|| {
        t += IMU_NS;
        f.predict(
            black_box(t),
            black_box(Vector3::new(0.01, -0.02, -G)),
            black_box(Vector3::new(0.001, 0.002, -0.001)),
        );
    });
}

/// A pose 10 ms old (the mocap latency): correct the stored state and propagate to now.
#[divan::bench]
fn fuse_pose_10ms_late(bencher: Bencher) {
    let (mut f, mut t) = warm();
    let pose = UnitQuaternion::from_euler_angles(0.001, -0.002, 0.0);
    bencher.bench_local(|| {
        // Keep the IMU moving so each fuse sees a new, later pose.
        t += IMU_NS;
        f.predict(t, Vector3::new(0.0, 0.0, -G), Vector3::zeros());
        f.fuse_pose(
            black_box(t - 10_000_000),
            black_box(Vector3::new(0.001, 0.0, 1.5)),
            black_box(pose),
        )
    });
}
