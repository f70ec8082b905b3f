//! The mixer's allocation at its three costs: a wrench M⁺ keeps inside the rotor limits, one
//! the null space has to move there (a loaded hex holding its arm's pitch moment), and one
//! beyond any allocation (the yaw scale searched by bisection). attitude-ctl runs it every
//! cycle at 500 Hz. `cargo bench -p aerograsp-models --bench allocation`.

use aerograsp_models::{Mixer, VehicleParams};
use divan::black_box;
use nalgebra::Vector4;

fn main() {
    divan::main();
}

const THRUST_N: f64 = 4.8 * 9.80665;

fn bench(bencher: divan::Bencher, wrench: Vector4<f64>) {
    let mixer = Mixer::new(&VehicleParams::default()).expect("mixer");
    bencher.bench_local(|| mixer.allocate(&black_box(wrench)));
}

#[divan::bench]
fn inside_the_limits(bencher: divan::Bencher) {
    bench(bencher, Vector4::new(THRUST_N, -0.5, 5.0, 0.1));
}

#[divan::bench]
fn moved_along_the_null_space(bencher: divan::Bencher) {
    bench(bencher, Vector4::new(THRUST_N, -0.5, 8.35, 0.4));
}

#[divan::bench]
fn yaw_scaled_by_bisection(bencher: divan::Bencher) {
    bench(bencher, Vector4::new(THRUST_N, -0.5, 8.35, 2.0));
}
