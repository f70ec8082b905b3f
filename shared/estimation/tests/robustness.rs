//! Gate, buffer limits and input handling: outliers, too-old and future poses, lock-out recovery,
//! invalid samples.

mod common;

use aerograsp_estimation::{
    Eskf, EskfConfig, FuseOutcome, GATE_LOCKOUT_REJECTIONS, MAX_IMU_STEP_NS,
};
use common::{print_stats, run, SimSpec, Trajectory, IMU_PERIOD_NS};
use nalgebra::{UnitQuaternion, Vector3};

fn level_at_rest() -> (Vector3<f64>, Vector3<f64>) {
    (Vector3::new(0.0, 0.0, -common::G), Vector3::zeros())
}

/// A filter initialised at the origin and fed `steps` noiseless at-rest IMU samples.
fn resting_filter(config: EskfConfig, steps: u64) -> Eskf {
    let mut eskf = Eskf::new(config).expect("valid config");
    eskf.initialise(0, Vector3::zeros(), UnitQuaternion::identity());
    let (f, w) = level_at_rest();
    for k in 1..=steps {
        eskf.predict(k * IMU_PERIOD_NS, f, w);
    }
    eskf
}

#[test]
fn outliers_are_rejected_by_the_gate_and_counted() {
    let spec = SimSpec {
        latency_ns: 20_000_000,
        outlier_every: 37,
        outlier_offset_m: Vector3::new(0.0, 0.15, 0.0),
        ..SimSpec::new(Trajectory::Circle)
    };
    let gated = run(&spec, EskfConfig::default());
    print_stats("circle with 15 cm outliers, gated", &gated);
    assert!(gated.outliers_injected > 40);
    assert_eq!(gated.counters.poses_gated, gated.outliers_injected);
    assert_eq!(gated.rejected_count, gated.outliers_injected);
    assert_eq!(gated.counters.gate_resets, 0);
    assert!(gated.position_rms_m < spec.mocap_position_std_m);

    let ungated = run(
        &spec,
        EskfConfig {
            innovation_gate_sigma: 1.0e6,
            ..EskfConfig::default()
        },
    );
    print_stats("circle with 15 cm outliers, no gate", &ungated);
    assert_eq!(ungated.counters.poses_gated, 0);
    assert!(ungated.position_rms_m > 2.0 * gated.position_rms_m);
}

#[test]
fn gate_reports_nis() {
    let mut eskf = resting_filter(EskfConfig::default(), 10);
    match eskf.fuse_pose(
        10 * IMU_PERIOD_NS,
        Vector3::new(1.0, 0.0, 0.0),
        UnitQuaternion::identity(),
    ) {
        FuseOutcome::RejectedByGate { nis } => assert!(nis > 36.0, "nis {nis}"),
        other => panic!("expected gate rejection, got {other:?}"),
    }
    assert_eq!(eskf.rejected_count(), 1);
    assert_eq!(eskf.state().position_m, Vector3::zeros());
}

#[test]
fn pose_older_than_the_buffer_is_too_old() {
    let config = EskfConfig::default();
    let span_ns = config.history_len as u64 * IMU_PERIOD_NS;
    let mut eskf = resting_filter(config, 200);
    let now_ns = 200 * IMU_PERIOD_NS;
    let pose = (Vector3::zeros(), UnitQuaternion::identity());
    assert_eq!(
        eskf.fuse_pose(now_ns - span_ns - IMU_PERIOD_NS, pose.0, pose.1),
        FuseOutcome::TooOld
    );
    assert_eq!(eskf.counters().poses_too_old, 1);
    assert_eq!(eskf.rejected_count(), 1);
    // Just inside the buffer (between two samples) is fine ...
    let inside_ns = now_ns - span_ns + 3 * IMU_PERIOD_NS + 700_000;
    assert_eq!(
        eskf.fuse_pose(inside_ns, pose.0, pose.1),
        FuseOutcome::Fused
    );
    // ... but an older one after it would have its correction undone: also too old.
    assert_eq!(
        eskf.fuse_pose(inside_ns - 1_000_000, pose.0, pose.1),
        FuseOutcome::TooOld
    );
    assert_eq!(
        eskf.fuse_pose(inside_ns, pose.0, pose.1),
        FuseOutcome::TooOld
    );
    assert_eq!(eskf.counters().poses_too_old, 3);
    assert_eq!(eskf.counters().poses_fused, 1);
}

#[test]
fn future_poses_are_held_until_the_imu_catches_up() {
    let mut eskf = resting_filter(EskfConfig::default(), 10);
    let now_ns = 10 * IMU_PERIOD_NS;
    let target = Vector3::new(0.003, 0.0, 0.0);
    let q = UnitQuaternion::identity();
    assert_eq!(
        eskf.fuse_pose(now_ns + 1_000_000, target, q),
        FuseOutcome::Deferred
    );
    assert_eq!(eskf.counters().poses_fused, 0);
    assert_eq!(
        eskf.fuse_pose(now_ns + 1_000_000_000, target, q),
        FuseOutcome::FromFuture
    );
    let before = eskf.state().position_m.x;
    let (f, w) = level_at_rest();
    eskf.predict(now_ns + IMU_PERIOD_NS, f, w);
    assert_eq!(eskf.counters().poses_fused, 1);
    assert!(
        eskf.state().position_m.x > before + 1e-4,
        "held pose not applied"
    );
    assert_eq!(eskf.counters().poses_from_future, 1);
}

#[test]
fn gate_lockout_reseeds_the_pose() {
    // Overconfident start 0.5 m away from the truth (tight position and velocity σ, so the
    // prediction cannot grow to meet the poses): every pose fails the gate until the lock-out
    // re-seeds position and attitude from one.
    let config = EskfConfig {
        initial_position_std_m: 0.001,
        initial_velocity_std_mps: 0.001,
        ..EskfConfig::default()
    };
    let mut eskf = resting_filter(config, 0);
    let (f, w) = level_at_rest();
    let truth = Vector3::new(0.5, 0.0, 0.0);
    let mut outcomes = Vec::new();
    for k in 1..=1000u64 {
        let t = k * IMU_PERIOD_NS;
        eskf.predict(t, f, w);
        if k % 5 == 0 {
            outcomes.push(eskf.fuse_pose(t, truth, UnitQuaternion::identity()));
        }
    }
    let lockout = GATE_LOCKOUT_REJECTIONS as usize;
    assert!(outcomes[..lockout - 1]
        .iter()
        .all(|o| matches!(o, FuseOutcome::RejectedByGate { .. })));
    assert!(outcomes[lockout - 1..]
        .iter()
        .all(|o| *o == FuseOutcome::Fused));
    assert_eq!(
        eskf.counters().poses_gated,
        GATE_LOCKOUT_REJECTIONS as u64 - 1
    );
    assert_eq!(eskf.counters().gate_resets, 1);
    let err = (eskf.state().position_m - truth).norm();
    assert!(err < 1e-3, "not recovered, error {err}");
}

#[test]
fn invalid_and_out_of_order_inputs_are_counted_not_used() {
    let mut eskf = Eskf::new(EskfConfig::default()).expect("valid config");
    let (f, w) = level_at_rest();
    let q = UnitQuaternion::identity();
    assert_eq!(
        eskf.fuse_pose(0, Vector3::zeros(), q),
        FuseOutcome::NotInitialised
    );
    assert!(!eskf.is_initialised());
    assert!(eskf.state().position_std_m.x.is_infinite());
    eskf.initialise(0, Vector3::new(f64::NAN, 0.0, 0.0), q);
    assert!(!eskf.is_initialised());
    eskf.initialise(0, Vector3::zeros(), q);
    assert!(eskf.is_initialised());
    eskf.predict(IMU_PERIOD_NS, f, w);
    eskf.predict(IMU_PERIOD_NS, f, w); // same time again
    eskf.predict(2 * IMU_PERIOD_NS, Vector3::new(f64::INFINITY, 0.0, 0.0), w);
    assert_eq!(eskf.counters().imu_steps, 1);
    assert_eq!(eskf.counters().imu_rejected, 2);
    assert_eq!(
        eskf.fuse_pose(IMU_PERIOD_NS, Vector3::new(0.0, f64::NAN, 0.0), q),
        FuseOutcome::InvalidInput
    );
    let not_unit = UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(2.0, 0.0, 0.0, 0.0));
    assert_eq!(
        eskf.fuse_pose(IMU_PERIOD_NS, Vector3::zeros(), not_unit),
        FuseOutcome::InvalidInput
    );
    assert!(eskf.state().position_m.iter().all(|c| c.is_finite()));
    // Not initialised, the NaN initialisation and the two invalid poses.
    assert_eq!(eskf.counters().poses_invalid, 3);
    assert_eq!(eskf.rejected_count(), 4);
}

#[test]
fn one_imu_sample_far_in_the_future_does_not_freeze_the_filter() {
    let steps = 100;
    let mut eskf = resting_filter(EskfConfig::default(), steps);
    let (f, w) = level_at_rest();
    let q = UnitQuaternion::identity();
    let mut t = steps * IMU_PERIOD_NS;
    // One sample stamped 10 s ahead, then the stream goes on where it was.
    eskf.predict(t + 10_000_000_000, f, w);
    let before = eskf.counters().imu_steps;
    for _ in 0..50 {
        t += IMU_PERIOD_NS;
        eskf.predict(t, f, w);
    }
    // The filter follows the honest stream again: its state is at the newest sample's time,
    // every later sample was integrated, and poses are fused.
    assert_eq!(eskf.state().t_ns, t);
    assert_eq!(eskf.counters().imu_steps - before, 49);
    assert_eq!(eskf.counters().time_jumps, 2);
    assert_eq!(
        eskf.fuse_pose(t - 10 * IMU_PERIOD_NS, Vector3::zeros(), q),
        FuseOutcome::Fused
    );
    assert!(eskf.state().position_m.norm() < 1e-6);
}

#[test]
fn a_stall_longer_than_the_step_limit_is_not_integrated_across() {
    let steps = 100;
    let mut eskf = resting_filter(EskfConfig::default(), steps);
    let (_, w) = level_at_rest();
    let t = steps * IMU_PERIOD_NS;
    // A strong specific force over a 2 s gap would carry the state metres away if integrated.
    let push = Vector3::new(20.0, 0.0, -common::G);
    eskf.predict(t + 2 * MAX_IMU_STEP_NS, push, w);
    assert_eq!(eskf.counters().time_jumps, 1);
    assert_eq!(eskf.state().t_ns, t + 2 * MAX_IMU_STEP_NS);
    assert!(eskf.state().position_m.norm() < 1e-6);
    assert!(eskf.state().velocity_mps.norm() < 1e-6);
    // Just within the limit the step is integrated as before.
    let mut eskf = resting_filter(EskfConfig::default(), steps);
    eskf.predict(t + MAX_IMU_STEP_NS, push, w);
    assert_eq!(eskf.counters().time_jumps, 0);
    assert!(eskf.state().velocity_mps.norm() > 1.0);
}
