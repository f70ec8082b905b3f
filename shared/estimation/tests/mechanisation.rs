//! Kinematic conventions and handover: noiseless dead reckoning follows the analytic trajectory,
//! and a snapshot restored through JSON continues bit-for-bit like the original.

mod common;

use aerograsp_estimation::{Eskf, EskfConfig, EskfSnapshot};
use common::{Trajectory, IMU_PERIOD_NS};
use nalgebra::Vector3;

#[test]
fn noiseless_dead_reckoning_follows_the_circle() {
    let traj = Trajectory::Circle;
    let mut eskf = Eskf::new(EskfConfig::default()).expect("valid config");
    let t0 = traj.truth(0.0);
    eskf.initialise_with_velocity(0, t0.position_m, t0.velocity_mps, t0.attitude);
    let steps = 1000; // 2 s without any pose
    for k in 1..=steps {
        let t_ns = k * IMU_PERIOD_NS;
        let truth = traj.truth(t_ns as f64 * 1e-9);
        eskf.predict(t_ns, truth.specific_force(), truth.body_rate_radps);
    }
    let truth = traj.truth(steps as f64 * IMU_PERIOD_NS as f64 * 1e-9);
    let s = eskf.state();
    let pos_err = (s.position_m - truth.position_m).norm();
    let att_err = (truth.attitude.inverse() * s.attitude).angle();
    println!("2 s noiseless dead reckoning: position error {pos_err:.2e} m, attitude error {att_err:.2e} rad");
    assert!(pos_err < 1e-3, "position error {pos_err}");
    assert!(att_err < 1e-5, "attitude error {att_err}");
    assert!((s.body_rate_radps - truth.body_rate_radps).norm() < 1e-12);
    // Reported uncertainty grows without poses.
    assert!(s.position_std_m.x > EskfConfig::default().initial_position_std_m);
}

#[test]
fn level_at_rest_stays_put() {
    let mut eskf = Eskf::new(EskfConfig::default()).expect("valid config");
    eskf.initialise(
        0,
        Vector3::new(1.0, 2.0, -3.0),
        nalgebra::UnitQuaternion::identity(),
    );
    for k in 1..=500 {
        eskf.predict(
            k * IMU_PERIOD_NS,
            Vector3::new(0.0, 0.0, -common::G),
            Vector3::zeros(),
        );
    }
    let s = eskf.state();
    assert!((s.position_m - Vector3::new(1.0, 2.0, -3.0)).norm() < 1e-12);
    assert!(s.velocity_mps.norm() < 1e-12);
}

#[test]
fn snapshot_restore_continues_identically() {
    let spec = common::SimSpec {
        duration_s: 1.0,
        ..common::SimSpec::new(Trajectory::Circle)
    };
    let traj = spec.trajectory;
    let mut a = Eskf::new(EskfConfig::default()).expect("valid config");
    let t0 = traj.truth(0.0);
    a.initialise(0, t0.position_m, t0.attitude);
    let feed = |f: &mut Eskf, k: u64| {
        let t_ns = k * IMU_PERIOD_NS;
        let truth = traj.truth(t_ns as f64 * 1e-9);
        f.predict(t_ns, truth.specific_force(), truth.body_rate_radps);
        if k.is_multiple_of(5) && k > 10 {
            let late_ns = t_ns - 10 * IMU_PERIOD_NS;
            let tl = traj.truth(late_ns as f64 * 1e-9);
            f.fuse_pose(late_ns, tl.position_m, tl.attitude);
        }
    };
    for k in 1..=300 {
        feed(&mut a, k);
    }
    let json = serde_json::to_string(&a.snapshot()).expect("serialise");
    let snap: EskfSnapshot = serde_json::from_str(&json).expect("deserialise");
    assert_eq!(snap.t_ns(), Some(300 * IMU_PERIOD_NS));
    let mut b = Eskf::restore(snap).expect("restore");
    assert_eq!(a.state(), b.state());
    for k in 301..=400 {
        feed(&mut a, k);
        feed(&mut b, k);
    }
    assert_eq!(a.state(), b.state());
    assert_eq!(a.counters(), b.counters());
    assert!(a.counters().poses_fused > 50);

    // A tampered snapshot is refused rather than trusted.
    let mut value: serde_json::Value = serde_json::from_str(&json).expect("json");
    value["history"][3]["t_ns"] = serde_json::json!(0);
    let bad: EskfSnapshot = serde_json::from_value(value).expect("still well-formed");
    assert!(Eskf::restore(bad).is_err());
}
