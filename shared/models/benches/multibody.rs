//! One plant physics step: the RK4 step of the floating base with the 7-DoF arm (Newton–Euler
//! per stage), as plant-sim runs it at 1 kHz. `cargo bench -p aerograsp-models`.

use aerograsp_models::arm::JointVector;
use aerograsp_models::{
    BaseState, BaseWrench, FloatingBase, JointDrive, MultibodyConfig, VehicleParams, ARM_DOF,
};
use divan::black_box;
use nalgebra::{UnitQuaternion, Vector3};

fn main() {
    divan::main();
}

/// The arm moving slowly (every evaluation of the step at another posture).
#[divan::bench]
fn rk4_step_with_arm(bencher: divan::Bencher) {
    bench_step(bencher, JointVector::from_element(0.05));
}

/// The arm held still, as through a hover: the step's evaluations share one posture.
#[divan::bench]
fn rk4_step_arm_still(bencher: divan::Bencher) {
    bench_step(bencher, JointVector::zeros());
}

fn bench_step(bencher: divan::Bencher, joint_velocity: JointVector) {
    let params = VehicleParams::default();
    let base = BaseState {
        position_o_m: Vector3::new(0.0, 0.0, 1.5),
        velocity_o_mps: Vector3::zeros(),
        attitude: UnitQuaternion::identity(),
        body_rate_radps: Vector3::zeros(),
    };
    let posture = JointVector::from([0.0, -0.3, 0.0, 1.5, 0.0, -0.6, 0.0]);
    let mut body =
        FloatingBase::new(&params, &MultibodyConfig::default(), &base, &posture).expect("valid");
    // About hover thrust, a small torque, the arm at `joint_velocity`, gravity and drag on the links.
    let wrench = BaseWrench {
        force_body_n: Vector3::new(0.0, 0.0, -params.total_mass_kg() * params.gravity_mps2),
        torque_about_o_nm: Vector3::new(0.01, -0.02, 0.0),
    };
    let drive = JointDrive::Velocity(joint_velocity);
    let drag = [Vector3::new(0.05, 0.0, 0.0); ARM_DOF];
    bencher.bench_local(|| {
        body.step(
            black_box(0.001),
            black_box(&wrench),
            black_box(&drive),
            true,
            black_box(&drag),
        )
    });
}
