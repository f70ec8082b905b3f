//! The control laws at each cycle: attitude law + feedback linearisation (13) + allocation
//! (attitude-ctl, 500 Hz); position law + the corrected (12) (position-ctl, 100 Hz).
//! `cargo bench -p aerograsp-control`.

use aerograsp_control::{
    attitude_law, com_acceleration_term, feedback_linearisation, position_law, thrust_and_attitude,
    AttitudeGains, PositionGains,
};
use aerograsp_models::arm::{mass_properties, JointVector};
use aerograsp_models::{Mixer, VehicleParams};
use divan::black_box;
use nalgebra::{UnitQuaternion, Vector3, Vector4};

fn main() {
    divan::main();
}

#[divan::bench]
fn attitude_law_and_allocation(bencher: divan::Bencher) {
    let params = VehicleParams::default();
    let mixer = Mixer::new(&params).expect("mixer");
    let mp = mass_properties(&JointVector::zeros(), &params);
    let gains = AttitudeGains {
        k_p: Vector3::new(36.0, 36.0, 9.0),
        k_d: Vector3::new(12.0, 12.0, 6.0),
    };
    let thrust = params.total_mass_kg() * params.gravity_mps2;
    bencher.bench_local(|| {
        let euler = black_box(Vector3::new(0.02, -0.01, 0.3));
        let euler_rate = black_box(Vector3::new(0.1, 0.05, -0.02));
        let nu2 = attitude_law(
            &euler,
            &euler_rate,
            &Vector3::new(0.0, 0.0, 0.3),
            &Vector3::zeros(),
            &Vector3::zeros(),
            &gains,
        );
        let torque = feedback_linearisation(
            &nu2,
            &euler,
            &euler_rate,
            &black_box(Vector3::new(0.1, 0.05, -0.02)),
            &mp.inertia_about_c_kgm2,
            &mp.r_oc_body_m,
            thrust,
        );
        mixer.allocate(&Vector4::new(thrust, torque.x, torque.y, torque.z))
    });
}

#[divan::bench]
fn position_law_and_12(bencher: divan::Bencher) {
    let params = VehicleParams::default();
    let gains = PositionGains {
        k_p: Vector3::new(4.0, 4.0, 6.0),
        k_d: Vector3::new(3.0, 3.0, 4.0),
    };
    let mass = params.total_mass_kg();
    bencher.bench_local(|| {
        let nu1 = position_law(
            &black_box(Vector3::new(0.01, -0.02, 0.005)),
            &black_box(Vector3::new(0.05, 0.0, -0.01)),
            &Vector3::zeros(),
            &gains,
        );
        let c = com_acceleration_term(
            &black_box(Vector3::new(0.02, 0.0, 0.05)),
            &black_box(UnitQuaternion::from_euler_angles(0.02, -0.01, 0.3)),
            &black_box(Vector3::new(0.1, 0.05, -0.02)),
            &Vector3::zeros(),
        );
        thrust_and_attitude(&nu1, 0.3, &c, mass, params.gravity_mps2, 0.6)
    });
}
