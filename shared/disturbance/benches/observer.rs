//! One step of the wind-disturbance observer (Kalman acceleration estimate, delay line, model
//! and Q(s)), as wind-observer runs it at 500 Hz. `cargo bench -p aerograsp-disturbance`.

use aerograsp_disturbance::{DisturbanceObserver, ObserverConfig};
use divan::black_box;
use nalgebra::Vector3;

fn main() {
    divan::main();
}

#[divan::bench]
fn observer_step_10ms_latency(bencher: divan::Bencher) {
    let cfg = ObserverConfig {
        latency_s: 0.010,
        ..ObserverConfig::default()
    };
    let mut obs = DisturbanceObserver::new(&cfg).expect("valid");
    let mut k = 0u64;
    bencher.bench_local(|| {
        k += 1;
        let t = k as f64 * 0.002;
        obs.step(
            black_box(Vector3::new(0.1 * t.sin(), 0.05, -0.01)),
            black_box(Vector3::new(0.2, -0.1, 0.0)),
        )
    });
}
