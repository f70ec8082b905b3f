//! What profiling adds to a cycle: the records a profiled attitude-ctl makes per cycle (the
//! cycle's wake-up, exec and period; two input hops; the input age; the end-to-end latency;
//! here also a CPU time, which the loop records on one cycle in
//! `aerograsp_runtime::service::CPU_TIME_EVERY`), with the 10-minute series room
//! `ServiceContext` reserves, and one read of the thread's CPU clock, two of which a sampled
//! cycle makes. The share of a cycle's exec (`aerograsp profile`'s exec p50) is about
//! records + 2 × read / CPU_TIME_EVERY.
//! `cargo bench -p aerograsp-profiling`.

use aerograsp_profiling::ProcessProfile;
use divan::black_box;

fn main() {
    divan::main();
}

const PERIOD_NS: u64 = 2_000_000;

#[divan::bench]
fn one_profiled_cycle(bencher: divan::Bencher) {
    let mut p = ProcessProfile::new("attitude-ctl", 500.0, 500 * 600);
    let state = p.register_hop("vehicle_state");
    let setpoint = p.register_hop("attitude_setpoint");
    let mut start = 0u64;
    bencher.bench_local(|| {
        start += PERIOD_NS;
        // Latencies spread over the histograms' range, as a loaded machine makes them.
        let jitter = (start / PERIOD_NS) % 997 * 150;
        p.record_cycle(
            black_box(start + jitter),
            black_box(jitter),
            black_box(14_000),
        );
        p.record_exec_cpu(black_box(12_000 + jitter));
        p.record_hop(state, black_box(48_000 + jitter));
        p.record_hop(setpoint, black_box(90_000 + jitter));
        p.record_input_age(black_box(60_000 + jitter));
        p.record_end_to_end(black_box(200_000 + jitter));
    });
}

/// One read of `CLOCK_THREAD_CPUTIME_ID` (a system call; a sampled cycle makes two), as
/// `aerograsp_runtime::clock::thread_cpu_ns` does it.
#[divan::bench]
fn thread_cpu_time_read() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes into the valid timespec we pass.
    unsafe {
        libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts);
    }
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}
